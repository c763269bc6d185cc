//! torchvision state_dicts into our modules: `.pth` (torch.save) or `.safetensors`, torchvision's key
//! names mapped onto our fields (`downsample.0` is `downsample.conv`, `inner_blocks.i.0` is
//! `inner_blocks.i`), every missing or misshapen tensor an error naming its key.

use std::path::Path;

use burn::store::{ApplyResult, ModuleSnapshot, PytorchStore, SafetensorsStore};

use crate::error::{Error, Result};

/// torchvision's key patterns and ours.
const REMAP: [(&str, &str); 5] = [
    (r"\.downsample\.0\.", ".downsample.conv."),
    (r"\.downsample\.1\.", ".downsample.bn."),
    (r"\.(inner_blocks|layer_blocks)\.(\d+)\.0\.", ".$1.$2."),
    (r"^rpn\.head\.conv\.0\.0\.", "rpn.head.conv."),
    (r"\.mask_head\.(\d+)\.0\.", ".mask_head.$1."),
];

fn check(path: &Path, result: ApplyResult) -> Result<()> {
    if let Some(e) = result.errors.first() {
        return Err(Error::format(
            path,
            format!("weights do not fit the model: {e:?}"),
        ));
    }
    if result.applied.is_empty() {
        return Err(Error::format(path, "no weight of the file fits the model"));
    }
    if let Some((key, _)) = result.missing.first() {
        return Err(Error::format(
            path,
            format!(
                "missing weight `{key}` ({} missing in all)",
                result.missing.len()
            ),
        ));
    }
    Ok(())
}

/// Loads the tensors under `prefix` (e.g. `backbone.`) of a torchvision checkpoint into `module`.
pub fn load_torchvision<M: ModuleSnapshot>(
    module: &mut M,
    path: &Path,
    prefix: &str,
) -> Result<()> {
    if !path.is_file() {
        return Err(Error::Missing {
            path: path.to_path_buf(),
            what: "weights".into(),
        });
    }
    let strip = format!("^{}", regex_escape(prefix));
    let result = if path.extension().is_some_and(|e| e == "safetensors") {
        let mut store = SafetensorsStore::from_file(path)
            .with_from_adapter(burn::store::PyTorchToBurnAdapter)
            .with_key_remapping(&strip, "");
        for (from, to) in REMAP {
            store = store.with_key_remapping(from, to);
        }
        module
            .load_from(&mut store)
            .map_err(|e| Error::format(path, e.to_string()))?
    } else {
        let mut store = PytorchStore::from_file(path).with_key_remapping(&strip, "");
        for (from, to) in REMAP {
            store = store.with_key_remapping(from, to);
        }
        module
            .load_from(&mut store)
            .map_err(|e| Error::format(path, e.to_string()))?
    };
    check(path, result)
}

fn regex_escape(s: &str) -> String {
    s.chars()
        .flat_map(|c| {
            if ".^$*+?()[]{}|\\".contains(c) {
                vec!['\\', c]
            } else {
                vec![c]
            }
        })
        .collect()
}

//! torchvision state_dicts into our modules: `.pth` (torch.save) or `.safetensors`, torchvision's key
//! names mapped onto our fields (`downsample.0` is `downsample.conv`, `inner_blocks.i.0` is
//! `inner_blocks.i`), every missing or misshapen tensor an error naming its key. Weights stored in
//! half precision (F16, BF16: many checkpoints are published so) are upcast to F32 as they load,
//! which is exact; a tensor of any other dtype is an error naming it.

use std::path::Path;
use std::sync::{Arc, Mutex};

use burn::store::burn_pack::Tensor as PackTensor;
use burn::store::{
    ApplyResult, FloatCastAdapter, ModuleAdapter, ModuleContext, ModuleSnapshot, ModuleStore,
    PyTorchToBurnAdapter, PytorchStore, SafetensorsStore,
};
use burn::tensor::DType;

use crate::error::{Error, Result};

/// torchvision's key patterns and ours.
const REMAP: [(&str, &str); 5] = [
    (r"\.downsample\.0\.", ".downsample.conv."),
    (r"\.downsample\.1\.", ".downsample.bn."),
    (r"\.(inner_blocks|layer_blocks)\.(\d+)\.0\.", ".$1.$2."),
    (r"^rpn\.head\.conv\.0\.0\.", "rpn.head.conv."),
    (r"\.mask_head\.(\d+)\.0\.", ".mask_head.$1."),
];

/// Upcasts the half-precision tensors the model takes to F32 and records those of another dtype
/// than F32 (the loader refuses them: nothing else converts exactly).
#[derive(Clone, Debug, Default)]
struct Upcast {
    refused: Arc<Mutex<Vec<(String, DType)>>>,
}

impl ModuleAdapter for Upcast {
    fn adapt(&self, tensor: PackTensor, ctx: ModuleContext<'_>) -> PackTensor {
        match tensor.dtype {
            DType::F32 => tensor,
            DType::F16 | DType::BF16 => FloatCastAdapter::to(DType::F32).adapt(tensor, ctx),
            other => {
                if let Ok(mut refused) = self.refused.lock() {
                    refused.push((tensor.name.clone(), other));
                }
                tensor
            }
        }
    }

    fn clone_box(&self) -> Box<dyn ModuleAdapter> {
        Box::new(self.clone())
    }
}

fn check(path: &Path, result: ApplyResult, upcast: &Upcast) -> Result<()> {
    let refused = upcast.refused.lock().map(|r| r.clone()).unwrap_or_default();
    if let Some((key, dtype)) = refused.first() {
        return Err(Error::format(
            path,
            format!(
                "weight `{key}` is stored as {dtype:?}, which does not convert exactly to the model's F32 (F32, F16 and BF16 load; {} tensor(s) of other types)",
                refused.len()
            ),
        ));
    }
    match crate::run_dir::misfit(&result) {
        Some(m) => Err(Error::format(path, m)),
        None => Ok(()),
    }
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
    let upcast = Upcast::default();
    let result = if path.extension().is_some_and(|e| e == "safetensors") {
        // Missing and misfitting tensors are reported by `check`, the first of each.
        let mut store = SafetensorsStore::from_file(path)
            .with_from_adapter(PyTorchToBurnAdapter.chain(upcast.clone()))
            .allow_partial(true)
            .validate(false)
            .with_key_remapping(&strip, "");
        for (from, to) in REMAP {
            store = store.with_key_remapping(from, to);
        }
        module
            .load_from(&mut store)
            .map_err(|e| Error::format(path, e.to_string()))?
    } else {
        // The PyTorch store applies its own adapter alone: its tensors are applied here instead,
        // through the same chain as the safetensors'.
        let mut store = PytorchStore::from_file(path).with_key_remapping(&strip, "");
        for (from, to) in REMAP {
            store = store.with_key_remapping(from, to);
        }
        let tensors: Vec<PackTensor> = store
            .get_all_tensors()
            .map_err(|e| Error::format(path, e.to_string()))?
            .values()
            .cloned()
            .collect();
        module.apply(
            tensors,
            None,
            Some(Box::new(PyTorchToBurnAdapter.chain(upcast.clone()))),
            false,
        )
    };
    check(path, result, &upcast)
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

//! Loading a detector: its configuration and weights from files (our Burnpack checkpoints, or a
//! torchvision state_dict by key), and the weights file a shipped model folder holds.

use std::path::{Path, PathBuf};

use burn::tensor::Device;

use super::{MaskRcnn, MaskRcnnConfig};
use crate::error::{Error, Result};
use crate::shipped::resolve_shipped;

/// The weight files a model folder may hold, in the order they are looked for.
pub const WEIGHT_FILES: [&str; 3] = ["model.bpk", "model.safetensors", "model.pth"];

/// The weights of a model folder: the first of [`WEIGHT_FILES`] there, else `model.bpk` (whose
/// absence the loader then reports).
pub fn weights_in(dir: &Path) -> PathBuf {
    WEIGHT_FILES
        .iter()
        .map(|f| dir.join(f))
        .find(|p| p.is_file())
        .unwrap_or_else(|| dir.join(WEIGHT_FILES[0]))
}

/// A model on `device` from its configuration file and weights: a Burnpack checkpoint (`.bpk`,
/// every tensor present) or a torchvision state_dict (`.pth`, `.safetensors`).
pub fn load_model(
    config: &Path,
    weights: &Path,
    device: &Device,
) -> Result<(MaskRcnnConfig, MaskRcnn)> {
    let cfg = MaskRcnnConfig::load(config)?;
    let loaded = if weights.extension().is_some_and(|e| e == "bpk") {
        super::training::load_bpk(&cfg, weights, device)
    } else {
        let mut model = cfg.init(device);
        super::weights::load_torchvision(&mut model, weights, "").map(|_| model)
    };
    // A misfit says what model the file holds, beside the configuration's.
    let model = loaded.map_err(|e| match e {
        Error::Format { path, message } if message.starts_with(crate::run_dir::MISFIT) => {
            let what = describe_weights(&path)
                .map(|d| {
                    format!(
                        "; the file holds {d}; {} asks for {}",
                        config.display(),
                        describe_config(&cfg)
                    )
                })
                .unwrap_or_default();
            Error::Format {
                path,
                message: format!("{message}{what}"),
            }
        }
        other => other,
    })?;
    Ok((cfg, model))
}

/// A Mask R-CNN's shape as the weights file `path` implies it, read from its tensors' shapes
/// (torchvision's names, or ours): blocks per stage, the first stage's bottleneck width
/// (`width_per_group`), the FPN's width and the classes with the background; `None` when the file
/// cannot be read or holds no ResNet body.
pub fn describe_weights(path: &Path) -> Option<String> {
    use burn::store::{BurnpackStore, ModuleStore, PytorchStore, SafetensorsStore};
    let shapes: std::collections::BTreeMap<String, Vec<usize>> = {
        let collect = |m: &std::collections::BTreeMap<String, burn::store::burn_pack::Tensor>| {
            m.iter()
                .map(|(k, t)| (k.clone(), t.shape.as_slice().to_vec()))
                .collect()
        };
        match path.extension().and_then(|e| e.to_str()) {
            Some("bpk") => collect(BurnpackStore::from_file(path).get_all_tensors().ok()?),
            Some("safetensors") => {
                collect(SafetensorsStore::from_file(path).get_all_tensors().ok()?)
            }
            _ => collect(PytorchStore::from_file(path).get_all_tensors().ok()?),
        }
    };
    let dim0 = |keys: &[&str]| keys.iter().find_map(|k| shapes.get(*k).map(|s| s[0]));
    let blocks: Vec<usize> = (1..=4)
        .map(|stage| {
            let prefix = format!("backbone.body.layer{stage}.");
            shapes
                .keys()
                .filter_map(|k| {
                    k.strip_prefix(&prefix)?
                        .split('.')
                        .next()?
                        .parse::<usize>()
                        .ok()
                })
                .max()
                .map_or(0, |i| i + 1)
        })
        .collect();
    let width = dim0(&["backbone.body.layer1.0.conv1.weight"])?;
    let fpn = dim0(&[
        "backbone.fpn.layer_blocks.0.weight",
        "backbone.fpn.layer_blocks.0.0.weight",
    ]);
    let classes = dim0(&["roi_heads.mask_predictor.mask_fcn_logits.weight"]);
    let opt = |v: Option<usize>| v.map_or("?".to_string(), |v| v.to_string());
    Some(format!(
        "layers {blocks:?}, width_per_group {width}, fpn_out_channels {}, {} classes with the background",
        opt(fpn),
        opt(classes)
    ))
}

/// The same figures of a configuration ([`describe_weights`]).
fn describe_config(cfg: &MaskRcnnConfig) -> String {
    format!(
        "layers {:?}, width_per_group {}, fpn_out_channels {}, {} classes with the background",
        cfg.backbone.layers,
        cfg.backbone.width_per_group,
        cfg.fpn_out_channels,
        cfg.class_names.len() + 1
    )
}

/// A detector loaded from files, with the weights file it came from (the mapper keys its cached
/// detections by it).
pub struct LoadedDetector {
    pub config: MaskRcnnConfig,
    pub model: MaskRcnn,
    pub weights: PathBuf,
}

/// The detector of the model folder `dir` (a shipped default found as [`resolve_shipped`] finds
/// it): its `config.json` and the weights [`weights_in`] finds, unless `config` or `weights` name
/// other files.
pub fn load_folder(
    dir: &Path,
    config: Option<&Path>,
    weights: Option<&Path>,
    device: &Device,
) -> Result<LoadedDetector> {
    let dir = resolve_shipped(dir);
    let config_path = config.map_or_else(|| dir.join("config.json"), Path::to_path_buf);
    let weights = weights.map_or_else(|| weights_in(&dir), Path::to_path_buf);
    let (config, model) = load_model(&config_path, &weights, device)?;
    Ok(LoadedDetector {
        config,
        model,
        weights,
    })
}

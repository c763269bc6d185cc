//! Loading a detector: its configuration and weights from files (our Burnpack checkpoints, or a
//! torchvision state_dict by key), and the weights file a shipped model folder holds.

use std::path::{Path, PathBuf};

use burn::tensor::Device;

use super::{MaskRcnn, MaskRcnnConfig};
use crate::error::Result;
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
    let model = if weights.extension().is_some_and(|e| e == "bpk") {
        super::training::load_bpk(&cfg, weights, device)?
    } else {
        let mut model = cfg.init(device);
        super::weights::load_torchvision(&mut model, weights, "")?;
        model
    };
    Ok((cfg, model))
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

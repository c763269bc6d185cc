//! Loading a detector: its configuration and weights from files (our Burnpack checkpoints, or a
//! torchvision state_dict by key), and the weights file a shipped model folder holds.

use std::path::{Path, PathBuf};

use burn::tensor::Device;

use super::{MaskRcnn, MaskRcnnConfig};
use crate::error::Result;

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

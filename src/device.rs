//! The compute device, chosen at run time: Burn's pure-Rust `flex` CPU backend (the default),
//! `ndarray` (inference only, behind the `ndarray` cargo feature) or `wgpu` (a GPU, or lavapipe on a
//! CPU-only machine).

use burn::tensor::{Device, DeviceKind, Tensor};
use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// The backends a user can pick with `--device`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeviceChoice {
    /// Burn's pure-Rust CPU backend (multi-threaded, SIMD).
    #[default]
    Flex,
    /// Burn's ndarray CPU backend (inference only; needs the `ndarray` feature).
    Ndarray,
    /// WebGPU through wgpu: a GPU, or Vulkan's lavapipe on the CPU.
    Wgpu,
}

impl DeviceChoice {
    /// The Burn device for this choice.
    pub fn device(self) -> Result<Device> {
        match self {
            DeviceChoice::Flex => Ok(Device::flex()),
            DeviceChoice::Wgpu => Ok(Device::wgpu(DeviceKind::DefaultDevice)),
            DeviceChoice::Ndarray => ndarray_device(),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DeviceChoice::Flex => "flex",
            DeviceChoice::Ndarray => "ndarray",
            DeviceChoice::Wgpu => "wgpu",
        }
    }
}

#[cfg(feature = "ndarray")]
#[allow(deprecated)]
fn ndarray_device() -> Result<Device> {
    Ok(Device::ndarray())
}

#[cfg(not(feature = "ndarray"))]
fn ndarray_device() -> Result<Device> {
    Err(Error::Device {
        device: "ndarray".into(),
        message: "this binary was built without the `ndarray` cargo feature (rebuild with --features ndarray)".into(),
    })
}

/// Runs a small matrix product on `choice`'s device and checks it against the exact result, so a
/// device that cannot start gives an error instead of a panic later. Returns the product's sum.
pub fn check_device(choice: DeviceChoice) -> Result<f32> {
    let device = choice.device()?;
    let run = std::panic::catch_unwind(move || {
        // a = [[1, 2], [3, 4]], b = [[5, 6], [7, 8]]: a b = [[19, 22], [43, 50]], sum 134.
        let a = Tensor::<2>::from_floats([[1.0, 2.0], [3.0, 4.0]], &device);
        let b = Tensor::<2>::from_floats([[5.0, 6.0], [7.0, 8.0]], &device);
        a.matmul(b).sum().into_scalar::<f32>()
    });
    let sum = run.map_err(|panic| Error::Device {
        device: choice.name().into(),
        message: panic
            .downcast_ref::<String>()
            .cloned()
            .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
            .unwrap_or_else(|| "the backend failed to start".into()),
    })?;
    if (sum - 134.0).abs() > 1e-3 {
        return Err(Error::Device {
            device: choice.name().into(),
            message: format!("a 2x2 matrix product summed to {sum}, expected 134"),
        });
    }
    Ok(sum)
}

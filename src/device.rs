//! The compute device, chosen at run time: Burn's pure-Rust `flex` CPU backend (the default),
//! `ndarray` (inference only, behind the `ndarray` cargo feature), `wgpu` (a GPU, or lavapipe on a
//! CPU-only machine) or `cuda` (an NVIDIA GPU through Burn's CUDA backend, behind the `cuda` cargo
//! feature; the driver is loaded at run time, so the feature builds without CUDA installed).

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
    /// An NVIDIA GPU through Burn's CUDA backend (needs the `cuda` feature): GPU
    /// `WAYFINDER_CUDA_DEVICE`, else the process's local rank under an MPI launcher (one GPU a
    /// rank), else 0.
    Cuda,
}

impl DeviceChoice {
    /// The Burn device for this choice.
    pub fn device(self) -> Result<Device> {
        match self {
            DeviceChoice::Flex => Ok(Device::flex()),
            DeviceChoice::Wgpu => Ok(Device::wgpu(DeviceKind::DefaultDevice)),
            DeviceChoice::Ndarray => ndarray_device(),
            DeviceChoice::Cuda => cuda_device(cuda_index(|v| std::env::var(v).ok())?),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            DeviceChoice::Flex => "flex",
            DeviceChoice::Ndarray => "ndarray",
            DeviceChoice::Wgpu => "wgpu",
            DeviceChoice::Cuda => "cuda",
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

/// Environment variables by which launchers give a process its rank among those of its machine
/// (Open MPI, Slurm, MPICH/PMI).
const LOCAL_RANK_VARS: [&str; 3] = [
    "OMPI_COMM_WORLD_LOCAL_RANK",
    "SLURM_LOCALID",
    "MPI_LOCALRANKID",
];

/// The CUDA device a process takes, from its environment (`var` looks a variable up):
/// `WAYFINDER_CUDA_DEVICE`, else its local rank, else 0.
pub fn cuda_index(var: impl Fn(&str) -> Option<String>) -> Result<usize> {
    for name in std::iter::once("WAYFINDER_CUDA_DEVICE").chain(LOCAL_RANK_VARS) {
        if let Some(v) = var(name) {
            return v.trim().parse().map_err(|_| Error::Device {
                device: "cuda".into(),
                message: format!("{name}={v:?} is not a device index"),
            });
        }
    }
    Ok(0)
}

#[cfg(feature = "cuda")]
fn cuda_device(index: usize) -> Result<Device> {
    Ok(Device::cuda(index))
}

#[cfg(not(feature = "cuda"))]
fn cuda_device(_index: usize) -> Result<Device> {
    Err(Error::Device {
        device: "cuda".into(),
        message:
            "this binary was built without the `cuda` cargo feature (rebuild with --features cuda)"
                .into(),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cuda_device_follows_the_override_then_the_local_rank() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |name: &str| {
                pairs
                    .iter()
                    .find(|(k, _)| *k == name)
                    .map(|(_, v)| v.to_string())
            }
        };
        assert_eq!(cuda_index(env(&[])).unwrap(), 0);
        assert_eq!(cuda_index(env(&[("SLURM_LOCALID", "3")])).unwrap(), 3);
        assert_eq!(
            cuda_index(env(&[
                ("OMPI_COMM_WORLD_LOCAL_RANK", "1"),
                ("SLURM_LOCALID", "3")
            ]))
            .unwrap(),
            1
        );
        assert_eq!(
            cuda_index(env(&[
                ("WAYFINDER_CUDA_DEVICE", "2"),
                ("SLURM_LOCALID", "3")
            ]))
            .unwrap(),
            2
        );
        let e = cuda_index(env(&[("SLURM_LOCALID", "x")]))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("SLURM_LOCALID") && e.contains("device index"),
            "{e}"
        );
    }
}

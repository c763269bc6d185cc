//! wayfinder-ops: the CPU kernels behind wayfinder's models, on Burn's `flex` backend.
//!
//! The models in `wayfinder` say what they compute; this crate is why they are fast on a CPU, in
//! the spirit of `torchvision.ops` apart from `torchvision.models`. It depends on Burn and
//! `crates/gemm`, never on wayfinder:
//! - [`adam`]: Adam's update in one pass on the host;
//! - [`dispatch`]: the one place that decides which form of an operation runs on a device;
//! - [`conv`]: the host convolution (im2col tiles, Winograd, prepared weights), its training form
//!   with its own backward, the im2col form for other autodiff devices, the deconvolution;
//! - [`pool`]: max pooling on the host and with its own backward;
//! - [`roi_align`]: RoIAlign's sampler, row-gathering, host and training forms;
//! - [`cross_entropy`]: an output layer and its softmax cross-entropy, fused, with its backward;
//! - [`gru`]: a GRU's step on the host, and a sequence's pass with its own backward;
//! - [`matmul`]: the one entry to the matrix product; [`host`]: the one tensor <-> host
//!   conversion; [`simd`]: vectorised math and runtime CPU dispatch.
//!
//! Every kernel is tested against Burn's reference operation
//! (`cargo test --release -p wayfinder-ops`).

pub mod adam;
pub mod conv;
pub mod cross_entropy;
pub mod dispatch;
pub mod gru;
pub mod host;
pub mod matmul;
pub mod pool;
pub mod roi_align;
pub mod simd;

pub use host::HostMap;

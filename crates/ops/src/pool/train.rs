//! The stem's max pool for training on `flex`, on the host, with its own backward.
//!
//! Burn's `max_pool2d` on autodiff `flex` runs its indices form through a 3-D pool and took a
//! twentieth of a demo training step. Here the pool is one backend-extension operation on
//! `Autodiff<Flex>` (as [`crate::conv::train`]): the forward is the inference path's host pool
//! ([`super::max_pool_planes`]), which also keeps where each maximum came from, and the
//! backward adds each output's gradient at that position, plane by plane (planes in parallel, each
//! summed in one order).

use std::sync::Arc;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::max_pool_planes;
use crate::host::{flex_tensor as tensor, flex_values as values};

#[backend_extension(Autodiff, Flex)]
pub trait HostMaxPoolBackend: burn::backend::Backend {
    /// `max_pool2d` of `x` `[n, c, h, w]`: kernel, stride and padding `[top, left, bottom,
    /// right]` (at most half the kernel), no dilation, floor mode.
    fn host_max_pool_train(
        x: FloatTensor<Self>,
        kernel: [usize; 2],
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FloatTensor<Self>;
}

/// `max_pool2d` on an autodiff `flex` device (see the module docs), differentiable in `x`.
pub fn max_pool2d(
    x: Tensor<4>,
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 4],
) -> Tensor<4> {
    Tensor::from_dispatch(<Dispatch as HostMaxPoolBackend>::host_max_pool_train(
        x.into_dispatch(),
        kernel,
        stride,
        pad,
    ))
}

/// The pooled map and, per output, its maximum's position in its plane.
fn pool(
    x: &FlexTensor,
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 4],
) -> (FlexTensor, Vec<u32>) {
    let dims: [usize; 4] = x.shape().dims();
    let (out, at, out_dims) = max_pool_planes(&values(x), dims, kernel, stride, pad);
    (tensor(out, out_dims), at)
}

impl HostMaxPoolBackend for Flex {
    fn host_max_pool_train(
        x: FlexTensor,
        kernel: [usize; 2],
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FlexTensor {
        pool(&x, kernel, stride, pad).0
    }
}

/// The gradient `[n, c, h, w]` of the input given the output's `dy` (`plane` outputs a plane) and
/// the maxima's positions `at`.
fn gradient(dy: &[f32], at: &[u32], plane: usize, [n, c, h, w]: [usize; 4]) -> Vec<f32> {
    assert_eq!(
        dy.len(),
        at.len(),
        "host max pool backward: output gradient"
    );
    let mut dx = vec![0f32; n * c * h * w];
    if dx.is_empty() || plane == 0 {
        return dx;
    }
    dx.par_chunks_mut(h * w)
        .zip(dy.par_chunks(plane).zip(at.par_chunks(plane)))
        .for_each(|(dst, (g, at))| {
            for (&g, &i) in g.iter().zip(at) {
                dst[i as usize] += g;
            }
        });
    dx
}

/// The backward of the pool: the input's gradient.
#[derive(Debug)]
struct MaxPoolBackward;

impl Backward<Flex, 1> for MaxPoolBackward {
    /// The maxima's positions, the input's dimensions and the outputs of a plane.
    type State = (Arc<Vec<u32>>, [usize; 4], usize);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let dy = grads.consume::<Flex>(&ops.node);
        let (at, dims, plane) = ops.state;
        if let Some(node) = &ops.parents[0] {
            let dx = gradient(&values(&dy), &at, plane, dims);
            grads.register::<Flex>(node.id, tensor(dx, dims));
        }
    }
}

impl<C: CheckpointStrategy> HostMaxPoolBackend for Autodiff<Flex, C> {
    fn host_max_pool_train(
        x: FloatTensor<Self>,
        kernel: [usize; 2],
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FloatTensor<Self> {
        let dims: [usize; 4] = x.primitive().shape().dims();
        let (out, at) = pool(x.primitive(), kernel, stride, pad);
        let [_, _, ho, wo]: [usize; 4] = out.shape().dims();
        match MaxPoolBackward
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful()
        {
            OpsKind::Tracked(prep) => prep.finish((Arc::new(at), dims, ho * wo), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::PaddingConfig2d;
    use burn::nn::pool::MaxPool2dConfig;
    use burn::tensor::{Device, Distribution};

    fn flat<const D: usize>(t: Tensor<D>) -> Vec<f32> {
        t.into_data().try_into_vec_as::<f32>().unwrap()
    }

    /// The host operation's values and input gradient equal Burn's max pool on autodiff `flex`,
    /// for the stem's pool, odd sizes, asymmetric padding and overlapping windows (where one input
    /// is the maximum of several outputs and its gradient their sum).
    #[test]
    fn host_max_pool_and_gradient_equal_burns() {
        let cpu = Device::flex();
        cpu.seed(21);
        let ad = cpu.clone().autodiff();
        // (kernel, stride, [top, left, bottom, right], height, width)
        let cases = [
            (3, 2, [1, 1, 1, 1], 9, 12),
            (3, 1, [1, 0, 0, 1], 5, 8),
            (2, 2, [0; 4], 7, 7),
        ];
        for (k, st, pad, h, w) in cases {
            let [t, l, b, r] = pad;
            let x = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &cpu);
            let dy = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &cpu);
            let reference = MaxPool2dConfig::new([k, k])
                .with_strides([st, st])
                .with_padding(PaddingConfig2d::Explicit(t, l, b, r))
                .init();
            let run = |ours: bool| {
                let xa = Tensor::<4>::from_data(x.to_data(), &ad).require_grad();
                let y = if ours {
                    max_pool2d(xa.clone(), [k, k], [st, st], pad)
                } else {
                    reference.forward(xa.clone())
                };
                let [n, c, ho, wo] = y.dims();
                let weight = Tensor::<4>::from_data(
                    dy.clone().slice([0..n, 0..c, 0..ho, 0..wo]).to_data(),
                    &ad,
                );
                let grads = (y.clone() * weight).sum().backward();
                let g = xa.grad(&grads).expect("input gradient");
                (flat(y), flat(g))
            };
            let ((y, g), (y_ref, g_ref)) = (run(true), run(false));
            assert_eq!(y, y_ref, "values, case {k} {st} {h} {w}");
            // Where windows overlap, a sum of two or four in another order.
            let diff = g
                .iter()
                .zip(&g_ref)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(diff < 1e-6, "gradient, case {k} {st} {h} {w}: {diff}");
            assert!(g.iter().any(|&v| v != 0.0));
        }
    }
}

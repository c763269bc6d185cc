//! Convolution for training on `flex`, on the host, with its own backward.
//!
//! Burn's autodiff records a convolution written as im2col in tensor ops ([`super::im2col`])
//! as nine strided slices, a stack and a product; its backward pads and scatters each slice back
//! into a zero tensor the size of the input, which made those copies, not the products, most of a
//! training step. Here the convolution is one backend-extension operation on `Autodiff<Flex>`
//! (Burn's `#[backend_extension]`): the forward is the inference path's host convolution
//! ([`super::conv_slice`]), and the backward, per tile of output positions, rebuilds the
//! im2col columns and runs two products, `dW += dY colsᵀ` and `dcols = Wᵀ dY`, the second added
//! back into the input's gradient (col2im); only the gradients asked for are computed. A 3 x 3
//! stride-1 convolution's input gradient is itself such a convolution (of the output's gradient,
//! by the kernels turned half a turn with their channels swapped) and goes to
//! [`super::winograd`] where the forward would.

use std::borrow::Cow;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::{Columns, Epilogue, Window, conv_slice, tile_width, transpose_blocks, winograd};
use crate::host::{flex_tensor as tensor, flex_values as values};
use crate::matmul::{Mat, matmul};

#[backend_extension(Autodiff, Flex)]
pub trait HostConvBackend: burn::backend::Backend {
    /// The convolution of `x` `[n, c, h, w]` with `weight` `[o, c, kh, kw]`, stride and padding
    /// `[top, left, bottom, right]`, one group, no dilation.
    fn host_conv2d_train(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FloatTensor<Self>;

    /// The same with a bias `[o]` (the extension macro does not map optional tensors).
    fn host_conv2d_train_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FloatTensor<Self>;
}

/// The convolution on an autodiff `flex` device (see the module docs); differentiable in `x`,
/// `weight` and `bias`.
pub fn conv2d(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    stride: [usize; 2],
    pad: [usize; 4],
) -> Tensor<4> {
    let (x, weight) = (x.into_dispatch(), weight.into_dispatch());
    Tensor::from_dispatch(match bias {
        Some(b) => <Dispatch as HostConvBackend>::host_conv2d_train_bias(
            x,
            weight,
            b.into_dispatch(),
            stride,
            pad,
        ),
        None => <Dispatch as HostConvBackend>::host_conv2d_train(x, weight, stride, pad),
    })
}

/// The window of `x` and `weight` and the output channels.
fn window(
    x: &FlexTensor,
    weight: &FlexTensor,
    stride: [usize; 2],
    pad: [usize; 4],
) -> (Window, usize) {
    let input: [usize; 4] = x.shape().dims();
    let [o, c, kh, kw]: [usize; 4] = weight.shape().dims();
    assert_eq!(
        input[1], c,
        "host convolution: {} input channels for a weight of {c}",
        input[1]
    );
    (Window::new(input, [kh, kw], stride, pad, "convolution"), o)
}

fn forward(
    g: &Window,
    o: usize,
    x: &FlexTensor,
    w: &FlexTensor,
    b: Option<&FlexTensor>,
) -> FlexTensor {
    let bias = b.map(values);
    let out = conv_slice(
        &values(x),
        g,
        &values(w),
        o,
        bias.as_deref(),
        Epilogue::default(),
        None,
    );
    tensor(out, g.output_dims(o))
}

impl HostConvBackend for Flex {
    fn host_conv2d_train(
        x: FlexTensor,
        weight: FlexTensor,
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FlexTensor {
        let (g, o) = window(&x, &weight, stride, pad);
        forward(&g, o, &x, &weight, None)
    }

    fn host_conv2d_train_bias(
        x: FlexTensor,
        weight: FlexTensor,
        bias: FlexTensor,
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FlexTensor {
        let (g, o) = window(&x, &weight, stride, pad);
        forward(&g, o, &x, &weight, Some(&bias))
    }
}

/// The backward of the convolution with `N` inputs: `x`, `weight` (and `bias` when `N` is 3).
#[derive(Debug)]
struct ConvBackward<const N: usize> {
    g: Window,
    o: usize,
}

impl<const N: usize> Backward<Flex, N> for ConvBackward<N> {
    /// The input and the weight.
    type State = (FlexTensor, FlexTensor);

    fn backward(self, ops: Ops<Self::State, N>, grads: &mut Gradients, _: &mut Checkpointer) {
        let dy = grads.consume::<Flex>(&ops.node);
        let (x, w) = ops.state;
        let parents = ops.parents;
        let bias_node = parents.get(2).and_then(Option::as_ref);
        let want = Wanted {
            x: parents[0].is_some(),
            weight: parents[1].is_some(),
            bias: bias_node.is_some(),
        };
        let got = gradients(
            &self.g,
            self.o,
            &values(&x),
            &values(&w),
            &values(&dy),
            want,
        );
        let [_, c, kh, kw] = w.shape().dims();
        if let (Some(node), Some(gx)) = (&parents[0], got.x) {
            grads.register::<Flex>(node.id, tensor(gx, self.g.input));
        }
        if let (Some(node), Some(gw)) = (&parents[1], got.weight) {
            grads.register::<Flex>(node.id, tensor(gw, [self.o, c, kh, kw]));
        }
        if let (Some(node), Some(gb)) = (bias_node, got.bias) {
            grads.register::<Flex>(node.id, tensor(gb, [self.o]));
        }
    }
}

impl<C: CheckpointStrategy> HostConvBackend for Autodiff<Flex, C> {
    fn host_conv2d_train(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FloatTensor<Self> {
        record::<C, 2>(&x, &weight, None, stride, pad)
    }

    fn host_conv2d_train_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        bias: FloatTensor<Self>,
        stride: [usize; 2],
        pad: [usize; 4],
    ) -> FloatTensor<Self> {
        record::<C, 3>(&x, &weight, Some(&bias), stride, pad)
    }
}

/// The forward of `x` and `weight` (and `bias` when `N` is 3), recorded with its
/// [`ConvBackward`] where the graph needs a gradient.
fn record<C: CheckpointStrategy, const N: usize>(
    x: &FloatTensor<Autodiff<Flex, C>>,
    weight: &FloatTensor<Autodiff<Flex, C>>,
    bias: Option<&FloatTensor<Autodiff<Flex, C>>>,
    stride: [usize; 2],
    pad: [usize; 4],
) -> FloatTensor<Autodiff<Flex, C>> {
    let (g, o) = window(x.primitive(), weight.primitive(), stride, pad);
    let (xp, wp) = (x.primitive().clone(), weight.primitive().clone());
    let out = forward(&g, o, &xp, &wp, bias.map(|b| b.primitive()));
    let nodes: Vec<_> = [x, weight]
        .into_iter()
        .chain(bias)
        .map(|t| t.node())
        .collect();
    let Ok(nodes) = <[_; N]>::try_from(nodes) else {
        unreachable!("a convolution of {N} inputs")
    };
    match (ConvBackward::<N> { g, o })
        .prepare::<C>(nodes)
        .compute_bound()
        .stateful()
    {
        OpsKind::Tracked(prep) => prep.finish((xp, wp), out),
        OpsKind::UnTracked(prep) => prep.finish(out),
    }
}

/// Which gradients the backward computes.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Wanted {
    pub x: bool,
    pub weight: bool,
    pub bias: bool,
}

/// The gradients asked for: of `x` (`[n, c, h, w]`), of the weight (`[o, c kh kw]`) and of the
/// bias (`[o]`), all row-major.
#[derive(Debug, Default)]
pub(crate) struct Gradients3 {
    pub x: Option<Vec<f32>>,
    pub weight: Option<Vec<f32>>,
    pub bias: Option<Vec<f32>>,
}

/// The gradients of the convolution of `xs` (laid out as `g.input`) with `ws` (`[o, c kh kw]`)
/// given the output's gradient `dy` (`[n, o, ho, wo]`).
pub(crate) fn gradients(
    g: &Window,
    o: usize,
    xs: &[f32],
    ws: &[f32],
    dy: &[f32],
    want: Wanted,
) -> Gradients3 {
    let [n, c, h, w] = g.input;
    let [ho, wo] = g.output;
    let (k, hw) = (g.depth(), ho * wo);
    let total = n * hw;
    assert_eq!(
        xs.len(),
        n * c * h * w,
        "convolution backward: input of {:?}",
        g.input
    );
    assert_eq!(ws.len(), o * k, "convolution backward: weight of {o} x {k}");
    assert_eq!(dy.len(), o * total, "convolution backward: output gradient");
    // A 3 x 3 stride-1 convolution's input gradient is the 3 x 3 convolution of the output's
    // gradient with the kernels turned half a turn and their channels swapped, padded so that it
    // comes out the input's size: by Winograd's algorithm where the forward would take it.
    let [top, left, bottom, right] = g.pad;
    let winograd_x = (want.x
        && g.kernel == [3, 3]
        && g.stride == [1, 1]
        && [top, left, bottom, right].iter().all(|&p| p <= 2))
    .then(|| winograd::plan(n, o, h, w))
    .flatten()
    .map(|plan| {
        let mut turned = vec![0f32; c * o * 9];
        for (oc, kernels) in ws.chunks_exact(c * 9).enumerate() {
            for (ci, kernel) in kernels.chunks_exact(9).enumerate() {
                let dst = &mut turned[(ci * o + oc) * 9..][..9];
                for (d, &v) in dst.iter_mut().rev().zip(kernel) {
                    *d = v;
                }
            }
        }
        let pad = [2 - top, 2 - left, 2 - bottom, 2 - right];
        winograd::conv3x3(plan, dy, [n, o, ho, wo], &turned, c, None, pad)
    });
    let want = Wanted {
        x: want.x && winograd_x.is_none(),
        ..want
    };
    // The output's gradient as [o, n hw], like the columns' positions.
    let dy = if n == 1 {
        Cow::Borrowed(dy)
    } else {
        Cow::Owned(transpose_blocks(dy.to_vec(), [n, o], hw))
    };
    let bias = want.bias.then(|| {
        (0..o)
            .into_par_iter()
            .map(|oc| {
                let row = &dy[oc * total..(oc + 1) * total];
                row.iter().map(|&v| f64::from(v)).sum::<f64>() as f32
            })
            .collect()
    });
    let mut gw = want.weight.then(|| vec![0f32; o * k]);
    // Channel-major [c, n, h, w] (see `Window::add_columns`).
    let mut gx = want.x.then(|| vec![0f32; n * c * h * w]);
    // The weight transposed: [c kh kw, o].
    let wt = Mat::transposed(ws, k, o, k);
    let dym = |t0: usize, tn: usize| Mat::rows(&dy[t0..], o, tn, total);
    if total > 0 && o > 0 && (gw.is_some() || gx.is_some()) {
        if g.pointwise() && n == 1 {
            if let Some(gw) = &mut gw {
                matmul(
                    gw,
                    k,
                    dym(0, total),
                    Mat::transposed(xs, total, k, hw),
                    false,
                    true,
                );
            }
            if let Some(gx) = &mut gx {
                matmul(gx, hw, wt, dym(0, total), false, true);
            }
        } else {
            let tile = tile_width(k).min(total);
            let mut cols = Columns::take(if gw.is_some() { k * tile } else { 0 });
            let mut dcols = Columns::take(if gx.is_some() { k * tile } else { 0 });
            for t0 in (0..total).step_by(tile) {
                let tn = tile.min(total - t0);
                if let Some(gw) = &mut gw {
                    g.fill_columns(xs, t0, tn, &mut cols);
                    let colst = Mat::transposed(&cols, tn, k, tn);
                    matmul(gw, k, dym(t0, tn), colst, t0 > 0, true);
                }
                if let Some(gx) = &mut gx {
                    matmul(&mut dcols, tn, wt, dym(t0, tn), false, true);
                    g.add_columns(&dcols, t0, tn, gx);
                }
            }
        }
    }
    Gradients3 {
        x: winograd_x.or_else(|| gx.map(|gx| transpose_blocks(gx, [c, n], h * w))),
        weight: gw,
        bias,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: Wanted = Wanted {
        x: true,
        weight: true,
        bias: true,
    };

    /// Hand-computed: a 2 x 2 kernel over a 2 x 2 image (one output), and a 3 x 3 kernel of ones
    /// over 1..9 with padding 1 and stride 2 (outputs 12 16 / 24 28; each pixel's gradient is the
    /// number of windows over it, each tap's the sum of the pixels it reads).
    #[test]
    fn small_gradients_by_hand() {
        let g = Window::new([1, 1, 2, 2], [2, 2], [1, 1], [0; 4], "test");
        let (x, w) = ([1.0, 2.0, 3.0, 4.0], [10.0, 20.0, 30.0, 40.0]);
        let y = conv_slice(&x, &g, &w, 1, Some(&[0.5]), Epilogue::default(), None);
        assert_eq!(y, [300.5]);
        let got = gradients(&g, 1, &x, &w, &[2.0], ALL);
        assert_eq!(got.x.unwrap(), [20.0, 40.0, 60.0, 80.0]);
        assert_eq!(got.weight.unwrap(), [2.0, 4.0, 6.0, 8.0]);
        assert_eq!(got.bias.unwrap(), [2.0]);

        let g = Window::new([1, 1, 3, 3], [3, 3], [2, 2], [1; 4], "test");
        let x: Vec<f32> = (1..=9).map(|v| v as f32).collect();
        let ones = [1.0; 9];
        let y = conv_slice(&x, &g, &ones, 1, None, Epilogue::default(), None);
        assert_eq!(y, [12.0, 16.0, 24.0, 28.0]);
        let got = gradients(&g, 1, &x, &ones, &[1.0; 4], ALL);
        assert_eq!(
            got.x.unwrap(),
            [1.0, 2.0, 1.0, 2.0, 4.0, 2.0, 1.0, 2.0, 1.0]
        );
        let want = [5.0, 10.0, 5.0, 10.0, 20.0, 10.0, 5.0, 10.0, 5.0];
        assert_eq!(got.weight.unwrap(), want);
        assert_eq!(got.bias.unwrap(), [4.0]);
        // Only what is asked for.
        let none = Wanted {
            x: false,
            weight: true,
            bias: false,
        };
        let got = gradients(&g, 1, &x, &ones, &[1.0; 4], none);
        assert!(got.x.is_none() && got.bias.is_none() && got.weight.is_some());
    }
}

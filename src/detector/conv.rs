//! Convolution for training as an explicit matrix product.
//!
//! Burn 0.22 computes a convolution's weight gradient as another convolution whose input channels
//! are the batch and whose kernel is the whole output map; with one image per forward (as the
//! detector trains) that falls on `flex`'s direct small-channel path, which made the backward three
//! times the forward. Written as im2col (shifted, strided slices of the padded input, stacked) times
//! the weight matrix, every gradient is a matrix product instead. [`conv2d`] takes this path on an
//! autodiff device and Burn's own convolution elsewhere; both give the same numbers.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::Conv2d;
use burn::tensor::{Tensor, s};

/// `c.forward(x)`, as a matrix product when `x` is on an autodiff device (see the module docs).
pub fn conv2d(c: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    if !x.device().is_autodiff() || c.groups != 1 || c.dilation != [1, 1] {
        return c.forward(x);
    }
    let pad = match &c.padding {
        PaddingConfig2d::Valid => [0; 4],
        PaddingConfig2d::Explicit(t, l, b, r) => [*t, *l, *b, *r],
        PaddingConfig2d::Same => return c.forward(x),
    };
    let bias = c.bias.as_ref().map(|b| b.val());
    im2col_conv(x, c.weight.val(), bias, c.stride, pad)
}

/// The convolution of `x` `[n, c, h, w]` with `weight` `[o, c, kh, kw]` as im2col and a matrix
/// product; `pad` is `[top, left, bottom, right]`.
pub fn im2col_conv(
    x: Tensor<4>,
    weight: Tensor<4>,
    bias: Option<Tensor<1>>,
    [sh, sw]: [usize; 2],
    [top, left, bottom, right]: [usize; 4],
) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let [o, _, kh, kw] = weight.dims();
    let (hp, wp) = (h + top + bottom, w + left + right);
    let (ho, wo) = ((hp - kh) / sh + 1, (wp - kw) / sw + 1);
    let x = if top + left + bottom + right > 0 {
        x.pad([(top, bottom), (left, right)], 0.0)
    } else {
        x
    };
    let cols = if kh == 1 && kw == 1 {
        let x = if sh == 1 && sw == 1 {
            x
        } else {
            x.slice(s![.., .., 0..(ho - 1) * sh + 1;sh as isize, 0..(wo - 1) * sw + 1;sw as isize])
        };
        x.reshape([n, c, ho * wo])
    } else {
        let mut shifts = Vec::with_capacity(kh * kw);
        for i in 0..kh {
            for j in 0..kw {
                shifts.push(x.clone().slice(s![
                    ..,
                    ..,
                    i..i + (ho - 1) * sh + 1;sh as isize,
                    j..j + (wo - 1) * sw + 1;sw as isize
                ]));
            }
        }
        // [n, c, kh * kw, ho, wo]: row c * kh * kw + i * kw + j, the weight's flattening.
        Tensor::stack::<5>(shifts, 2).reshape([n, c * kh * kw, ho * wo])
    };
    let wm = weight.reshape([1, o, c * kh * kw]);
    let mut y = wm.matmul(cols);
    if let Some(b) = bias {
        y = y + b.reshape([1, o, 1]);
    }
    y.reshape([n, o, ho, wo])
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Param;
    use burn::nn::conv::Conv2dConfig;
    use burn::tensor::{Device, Distribution};

    fn max_diff(a: Tensor<4>, b: Tensor<4>) -> f32 {
        (a - b).abs().max().into_scalar::<f32>()
    }

    /// Values and both gradients equal Burn's convolution, for every kind the detector uses.
    #[test]
    fn im2col_convolution_matches_burns_with_gradients() {
        let dev = Device::default().autodiff();
        dev.seed(3);
        // (in, out, kernel, stride, padding, bias, height, width)
        let cases = [
            (3, 4, 7, 2, 3, false, 13, 10),
            (4, 5, 3, 1, 1, true, 9, 8),
            (4, 5, 3, 2, 1, false, 9, 8),
            (4, 6, 1, 1, 0, true, 7, 5),
            (4, 6, 1, 2, 0, false, 7, 5),
        ];
        for (i, o, k, st, p, bias, h, w) in cases {
            let c = Conv2dConfig::new([i, o], [k, k])
                .with_stride([st, st])
                .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
                .with_bias(bias)
                .init(&dev);
            let c = Conv2d {
                bias: c.bias.clone().map(|b| {
                    Param::from_tensor(b.val().random_like(Distribution::Normal(0.0, 1.0)))
                }),
                ..c
            };
            let x = Tensor::<4>::random([2, i, h, w], Distribution::Normal(0.0, 1.0), &dev)
                .require_grad();
            let up = Tensor::<4>::random(
                c.forward(x.clone()).dims(),
                Distribution::Normal(0.0, 1.0),
                &dev,
            );
            let reference = c.forward(x.clone());
            let ours = conv2d(&c, x.clone());
            assert_eq!(ours.dims(), reference.dims(), "case {i} {o} {k} {st} {p}");
            assert!(max_diff(ours.clone(), reference.clone()) < 1e-4);
            let g_ref = (reference * up.clone()).sum().backward();
            let g_ours = (ours * up).sum().backward();
            let gx = |g| x.grad(g).unwrap();
            assert!(max_diff(gx(&g_ref), gx(&g_ours)) < 1e-4, "x grad {k} {st}");
            let gw = |g| c.weight.val().grad(g).unwrap();
            assert!(
                max_diff(gw(&g_ref), gw(&g_ours)) < 1e-3,
                "weight grad {k} {st}"
            );
            if let Some(b) = &c.bias {
                let gb = |g| b.val().grad(g).unwrap().reshape([1, 1, 1, o]);
                assert!(max_diff(gb(&g_ref), gb(&g_ours)) < 1e-3, "bias grad");
            }
        }
    }
}

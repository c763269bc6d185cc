//! Convolution as im2col (shifted, strided slices of the padded input, stacked) times the weight
//! matrix, in Burn tensor operations: every gradient is a matrix product, for training on
//! autodiff devices other than `flex`.

use burn::tensor::{Tensor, s};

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

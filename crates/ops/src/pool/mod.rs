//! Max pooling on the host (inference on `flex`), and with its own backward for training
//! ([`train`]).

pub mod train;

use rayon::prelude::*;

use crate::conv::output_size;
use crate::host::HostMap;

/// `max_pool2d` of `x` on the host (kernel, stride, padding `[top, left, bottom, right]` counted
/// as minus infinity and at most half the kernel, as PyTorch requires; no dilation, floor mode;
/// a NaN in a window is its maximum, as in PyTorch).
pub fn host_max_pool(
    x: &HostMap,
    kernel: [usize; 2],
    stride: [usize; 2],
    pad: [usize; 4],
) -> HostMap {
    x.check("max pool");
    let (data, _, dims) = max_pool_planes(&x.data, x.dims, kernel, stride, pad);
    HostMap { data, dims }
}

/// [`host_max_pool`] of the `[n, c, h, w]` values `x`, with each output's position in its plane
/// (`y * w + x`, the first maximum in row-major order, as PyTorch's indices): the values, the
/// positions and the output's dimensions.
pub fn max_pool_planes(
    x: &[f32],
    [n, c, h, w]: [usize; 4],
    [kh, kw]: [usize; 2],
    [sh, sw]: [usize; 2],
    [top, left, bottom, right]: [usize; 4],
) -> (Vec<f32>, Vec<u32>, [usize; 4]) {
    assert!(
        2 * top.max(bottom) <= kh && 2 * left.max(right) <= kw,
        "host max pool: padding over half the kernel"
    );
    assert!(
        h * w <= u32::MAX as usize,
        "host max pool: a plane of {h} x {w}"
    );
    let ho = output_size(h, top + bottom, kh, sh, "max pool");
    let wo = output_size(w, left + right, kw, sw, "max pool");
    let dims = [n, c, ho, wo];
    let mut out = vec![0f32; n * c * ho * wo];
    let mut at = vec![0u32; out.len()];
    if out.is_empty() {
        return (out, at, dims);
    }
    out.par_chunks_mut(ho * wo)
        .zip(at.par_chunks_mut(ho * wo))
        .zip(x.par_chunks(h * w))
        .for_each(|((dst, pos), src)| {
            for y in 0..ho {
                let (y0, y1) = ((y * sh).saturating_sub(top), (y * sh + kh - top).min(h));
                for xx in 0..wo {
                    let (x0, x1) = ((xx * sw).saturating_sub(left), (xx * sw + kw - left).min(w));
                    let (mut m, mut best) = (f32::NEG_INFINITY, y0 * w + x0);
                    for yy in y0..y1 {
                        for (i, &v) in src[yy * w + x0..yy * w + x1].iter().enumerate() {
                            if v > m || (v.is_nan() && !m.is_nan()) {
                                (m, best) = (v, yy * w + x0 + i);
                            }
                        }
                    }
                    dst[y * wo + xx] = m;
                    pos[y * wo + xx] = best as u32;
                }
            }
        });
    (out, at, dims)
}

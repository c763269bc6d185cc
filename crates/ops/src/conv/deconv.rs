//! The transposed convolution whose kernel tiles its output (kernel = stride, no padding: the
//! mask head's 2 x 2 deconvolution), on the host.

use burn::nn::conv::ConvTranspose2d;
use burn::tensor::Tensor;

use super::per_image;
use crate::dispatch::deconv_tiles_output;
use crate::host::{HostMap, to_vec};
use crate::matmul::{Mat, matmul};

/// `d` on a host map, then ReLU when `relu`.
///
/// # Panics
/// Unless [`deconv_tiles_output`] holds for `d`.
pub fn host_deconv_module(d: &ConvTranspose2d, x: &HostMap, relu: bool) -> HostMap {
    assert!(
        deconv_tiles_output(d),
        "host deconvolution: a kernel that does not tile its output"
    );
    let ws = to_vec(d.weight.val());
    let bias = d.bias.as_ref().map(|b| to_vec(b.val()));
    host_deconv(x, &ws, d.weight.dims(), bias.as_deref(), relu)
}

/// The transposed convolution of `x` `[n, c, h, w]` with `weight` `[c, o, kh, kw]` whose stride is
/// its kernel (each input pixel paints its own `kh x kw` block), on the host: per image, the
/// product of the transposed weight matrix and its pixels, then scattered into the blocks.
pub fn host_deconv2d(x: Tensor<4>, weight: Tensor<4>, bias: Option<Tensor<1>>) -> Tensor<4> {
    let device = x.device();
    let dims = weight.dims();
    let ws = to_vec(weight);
    let bias = bias.map(to_vec);
    host_deconv(&HostMap::from_tensor(x), &ws, dims, bias.as_deref(), false).into_tensor(&device)
}

/// [`host_deconv2d`] of a host map with the weight `[c, o, kh, kw]` given as `weight_dims`, then
/// ReLU (as PyTorch's: NaN stays NaN) when `relu`.
pub fn host_deconv(
    x: &HostMap,
    ws: &[f32],
    weight_dims: [usize; 4],
    bias: Option<&[f32]>,
    relu: bool,
) -> HostMap {
    x.check("deconvolution");
    let [n, c, h, w] = x.dims;
    let [wc, o, kh, kw] = weight_dims;
    assert_eq!(
        wc, c,
        "host deconvolution: weight for {wc} channels, input of {c}"
    );
    assert_eq!(
        ws.len(),
        c * o * kh * kw,
        "host deconvolution: weight of {weight_dims:?}"
    );
    if let Some(b) = bias {
        assert_eq!(
            b.len(),
            o,
            "host deconvolution: bias of {} for {o} channels",
            b.len()
        );
    }
    let (hw, rows) = (h * w, o * kh * kw);
    let (ho, wo) = (h * kh, w * kw);
    let dims = [n, o, ho, wo];
    if n * hw == 0 || rows == 0 {
        return HostMap {
            data: vec![0.0; n * o * ho * wo],
            dims,
        };
    }
    let xs = &x.data;
    let act = |v: f32| if relu && v < 0.0 { 0.0 } else { v };
    // z[(oc, i, j), q] = sum_ci weight[ci, (oc, i, j)] x[ci, q]: the weight read transposed, each
    // image's channels the product's rows as they are.
    let wt = Mat::transposed(ws, rows, c, rows);
    let image = |x: &[f32], planes: &mut [f32], parallel| {
        let mut z = vec![0f32; rows * hw];
        matmul(&mut z, hw, wt, Mat::rows(x, c, hw, hw), false, parallel);
        for (oc, plane) in planes.chunks_exact_mut(ho * wo).enumerate() {
            let v = bias.map_or(0.0, |bias| bias[oc]);
            for i in 0..kh {
                // The kw sources of output rows yy * kh + i, interleaved in order of writing.
                let srcs: Vec<&[f32]> = (0..kw)
                    .map(|j| &z[((oc * kh + i) * kw + j) * hw..][..hw])
                    .collect();
                for yy in 0..h {
                    let line = &mut plane[(yy * kh + i) * wo..(yy * kh + i + 1) * wo];
                    for (xx, block) in line.chunks_exact_mut(kw).enumerate() {
                        for (d, src) in block.iter_mut().zip(&srcs) {
                            *d = act(src[yy * w + xx] + v);
                        }
                    }
                }
            }
        }
    };
    let mut out = vec![0f32; n * o * ho * wo];
    // Image by image on each thread: the products stay in the cache for their scatter.
    per_image(xs, &mut out, n, image);
    HostMap { data: out, dims }
}

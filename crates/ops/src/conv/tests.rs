//! Parity tests of the host and training convolutions, the deconvolution and the max pool
//! against Burn's reference operations.

use burn::nn::PaddingConfig2d;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::tensor::Tensor;

use super::im2col::im2col_conv;
use crate::dispatch::{conv_transpose2d, conv2d, host_conv_padding};
use crate::host::{HostMap, to_vec};
use crate::pool::host_max_pool;
use burn::module::Param;
use burn::nn::conv::Conv2dConfig;
use burn::tensor::{Device, Distribution};

/// A bias of normal random values in place of the initial zeros, so that it is checked.
fn random_bias(bias: &Option<Param<Tensor<1>>>) -> Option<Param<Tensor<1>>> {
    bias.as_ref()
        .map(|b| Param::from_tensor(b.val().random_like(Distribution::Normal(0.0, 1.0))))
}

/// A `k x k` convolution `[in, out]` (stride, symmetric padding) with a random bias if any.
fn random_conv(
    channels: [usize; 2],
    k: usize,
    stride: usize,
    pad: usize,
    bias: bool,
    dev: &Device,
) -> Conv2d {
    let c = Conv2dConfig::new(channels, [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(bias)
        .init(dev);
    Conv2d {
        bias: random_bias(&c.bias),
        ..c
    }
}

fn max_diff(a: Tensor<4>, b: Tensor<4>) -> f32 {
    (a - b).abs().max().into_scalar::<f32>()
}

/// The largest difference of `ours` from `reference` in units of the reference's largest
/// magnitude (at least 1): gradients summed over thousands of positions are in the hundreds,
/// and another summation order (another CPU's kernel) moves them by a few 1e-3
/// (1e-5 of their size; the CI machine's AVX-512 kernel gave 0.0019 on 2 x 64 x 72).
fn relative_diff(ours: Tensor<4>, reference: Tensor<4>) -> f32 {
    let scale = reference.clone().abs().max().into_scalar::<f32>().max(1.0);
    max_diff(ours, reference) / scale
}

/// `ours` against Burn's convolution (`c.forward`) on an autodiff device: the values and the
/// gradients of `x` (when `x_grad`), the weight and the bias, for `n` images of `h x w`.
fn check_gradients(
    c: &Conv2d,
    [n, h, w]: [usize; 3],
    x_grad: bool,
    ours: impl Fn(&Conv2d, Tensor<4>) -> Tensor<4>,
    case: &str,
) {
    let dev = c.weight.device();
    let normal = Distribution::Normal(0.0, 1.0);
    let [o, i, _, _] = c.weight.dims();
    let x = Tensor::<4>::random([n, i, h, w], normal, &dev);
    let x = if x_grad { x.require_grad() } else { x };
    let reference = c.forward(x.clone());
    let up = Tensor::<4>::random(reference.dims(), normal, &dev);
    let y = ours(c, x.clone());
    assert_eq!(y.dims(), reference.dims(), "{case}");
    let d = max_diff(y.clone(), reference.clone());
    assert!(d < 1e-4, "{case}: values {d}");
    let g_ref = (reference * up.clone()).sum().backward();
    let g_ours = (y * up).sum().backward();
    if x_grad {
        let gx = |g| x.grad(g).unwrap();
        let d = relative_diff(gx(&g_ours), gx(&g_ref));
        assert!(d < 1e-4, "{case}: x gradient {d}");
    } else {
        assert!(x.grad(&g_ours).is_none(), "{case}: an x gradient");
    }
    let gw = |g| c.weight.val().grad(g).unwrap();
    let d = relative_diff(gw(&g_ours), gw(&g_ref));
    assert!(d < 1e-4, "{case}: weight gradient {d}");
    if let Some(b) = &c.bias {
        let gb = |g| b.val().grad(g).unwrap().reshape([1, 1, 1, o]);
        let d = relative_diff(gb(&g_ours), gb(&g_ref));
        assert!(d < 1e-4, "{case}: bias gradient {d}");
    }
}

/// Values and all gradients of both training paths (Burn tensors' im2col, the host
/// convolution with its own backward) equal Burn's convolution, for every kind the detector
/// uses: one image and several, stride 2, asymmetric padding, column tiles crossing images,
/// the Winograd forward, no gradient for the input.
#[test]
fn training_convolutions_match_burns_with_gradients() {
    let dev = Device::flex().autodiff();
    dev.seed(3);
    // (in, out, kernel, stride, padding, bias, [n, height, width], x gradient)
    let cases = [
        (3, 4, 7, 2, 3, false, [2, 13, 10], true),
        (3, 4, 7, 2, 3, true, [1, 13, 10], false),
        (4, 5, 3, 1, 1, true, [2, 9, 8], true),
        (4, 5, 3, 1, 1, false, [1, 9, 8], true),
        (4, 5, 3, 2, 1, false, [3, 9, 8], true),
        (4, 6, 1, 1, 0, true, [2, 7, 5], true),
        (4, 6, 1, 1, 0, true, [1, 7, 5], true),
        (4, 6, 1, 2, 0, false, [2, 7, 5], true),
        // More positions (2 x 128 x 136) than one column tile (32,768).
        (4, 5, 3, 1, 1, true, [2, 128, 136], true),
        // Enough 2 x 2 output tiles for the Winograd forward.
        (16, 12, 3, 1, 1, true, [3, 20, 24], true),
    ];
    for (i, o, k, st, p, bias, size, x_grad) in cases {
        let c = random_conv([i, o], k, st, p, bias, &dev);
        let case = format!("{i} {o} {k} {st} {p} {bias} {size:?}");
        check_gradients(&c, size, x_grad, conv2d, &format!("host {case}"));
        let tensors = |c: &Conv2d, x| {
            let bias = c.bias.as_ref().map(|b| b.val());
            im2col_conv(
                x,
                c.weight.val(),
                bias,
                c.stride,
                host_conv_padding(c).unwrap(),
            )
        };
        check_gradients(&c, size, x_grad, tensors, &format!("im2col {case}"));
    }
    // Asymmetric padding (top 2, left 0, bottom 1, right 2).
    let c = Conv2dConfig::new([3, 4], [3, 3])
        .with_stride([2, 1])
        .with_padding(PaddingConfig2d::Explicit(2, 0, 1, 2))
        .init(&dev);
    check_gradients(&c, [2, 8, 9], true, conv2d, "asymmetric padding");
    // The same padding at stride 1 on enough tiles for the input gradient by Winograd (the
    // larger cases above take it too: F4 at 128 x 136, F2 at 20 x 24).
    let c = Conv2dConfig::new([3, 4], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(2, 0, 1, 2))
        .init(&dev);
    check_gradients(
        &c,
        [1, 70, 70],
        true,
        conv2d,
        "asymmetric padding, stride 1",
    );
}

/// The host max pool equals Burn's on signed data, odd sizes and asymmetric padding, and a
/// NaN in a window comes out, as in PyTorch.
#[test]
fn host_max_pool_matches_burns() {
    use burn::nn::pool::MaxPool2dConfig;
    let dev = Device::flex();
    dev.seed(9);
    // (kernel, stride, [top, left, bottom, right], height, width)
    let cases = [
        (3, 2, [1, 1, 1, 1], 7, 6),
        (3, 1, [1, 0, 0, 1], 5, 8),
        (2, 2, [0; 4], 9, 9),
        (3, 2, [0, 1, 1, 0], 8, 7),
    ];
    for (k, st, [t, l, b, r], h, w) in cases {
        let pool = MaxPool2dConfig::new([k, k])
            .with_strides([st, st])
            .with_padding(PaddingConfig2d::Explicit(t, l, b, r))
            .init();
        let x = Tensor::<4>::random([2, 3, h, w], Distribution::Normal(0.0, 1.0), &dev);
        let reference = pool.forward(x.clone());
        let ours = host_max_pool(&HostMap::from_tensor(x), [k, k], [st, st], [t, l, b, r]);
        assert_eq!(ours.dims, reference.dims(), "case {k} {st} {h} {w}");
        assert_eq!(ours.data, to_vec(reference), "case {k} {st} {h} {w}");
    }
    let mut x = HostMap {
        data: vec![1.0, 2.0, 3.0, 4.0],
        dims: [1, 1, 2, 2],
    };
    x.data[1] = f32::NAN;
    let y = host_max_pool(&x, [2, 2], [1, 1], [0; 4]);
    assert!(y.data[0].is_nan());
}

/// The host convolution and deconvolution equal Burn's on `flex`, for every kind the
/// detector uses, one image and several.
#[test]
fn host_convolutions_match_burns() {
    use burn::nn::conv::ConvTranspose2dConfig;
    let dev = Device::flex();
    dev.seed(5);
    let normal = Distribution::Normal(0.0, 1.0);
    // (in, out, kernel, stride, padding, bias, batch, height, width)
    let cases = [
        (3, 4, 7, 2, 3, false, 1, 13, 10),
        (4, 5, 3, 1, 1, true, 1, 9, 8),
        (4, 5, 3, 1, 1, true, 3, 9, 8),
        (4, 5, 3, 2, 1, false, 2, 9, 8),
        (40, 33, 3, 1, 1, true, 2, 14, 14),
        // Enough output tiles for the Winograd path.
        (16, 12, 3, 1, 1, true, 3, 20, 24),
        (4, 6, 1, 1, 0, true, 1, 7, 5),
        (4, 6, 1, 1, 0, false, 3, 7, 5),
        (4, 6, 1, 2, 0, false, 1, 7, 5),
    ];
    for (i, o, k, st, p, bias, n, h, w) in cases {
        let c = random_conv([i, o], k, st, p, bias, &dev);
        let x = Tensor::<4>::random([n, i, h, w], normal, &dev);
        let reference = c.forward(x.clone());
        let ours = conv2d(&c, x);
        assert_eq!(ours.dims(), reference.dims(), "case {i} {o} {k} {st} {n}");
        let d = max_diff(ours, reference);
        assert!(d < 1e-4, "case {i} {o} {k} {st} {n}: {d}");
    }
    // No RoIs: empty outputs of the right shape.
    let c = Conv2dConfig::new([4, 5], [3, 3])
        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
        .init(&dev);
    let empty = Tensor::<4>::zeros([0, 4, 14, 14], &dev);
    assert_eq!(conv2d(&c, empty.clone()).dims(), [0, 5, 14, 14]);
    let d = ConvTranspose2dConfig::new([4, 3], [2, 2])
        .with_stride([2, 2])
        .init(&dev);
    assert_eq!(conv_transpose2d(&d, empty).dims(), [0, 3, 28, 28]);
    for (i, o, n, h, w) in [(6, 5, 1, 3, 4), (40, 7, 3, 5, 5)] {
        let d = ConvTranspose2dConfig::new([i, o], [2, 2])
            .with_stride([2, 2])
            .init(&dev);
        let d = ConvTranspose2d {
            bias: random_bias(&d.bias),
            ..d
        };
        let x = Tensor::<4>::random([n, i, h, w], normal, &dev);
        let reference = d.forward(x.clone());
        let ours = conv_transpose2d(&d, x);
        assert_eq!(ours.dims(), reference.dims());
        let diff = max_diff(ours, reference);
        assert!(diff < 1e-4, "deconv {i} {o} {n}: {diff}");
    }
}

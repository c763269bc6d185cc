//! The detector's stages against torchvision (`scripts/fixtures/make_detector_fixture.py`).

use burn::tensor::{Device, Tensor, TensorData};
use safetensors::SafeTensors;
use wayfinder::detector::backbone::{Backbone, ResNetConfig};
use wayfinder::detector::weights::load_torchvision;

use crate::common::fixture;

struct Fixture {
    bytes: Vec<u8>,
}

impl Fixture {
    fn load() -> Self {
        Self {
            bytes: std::fs::read(fixture("detector_tiny.safetensors")).unwrap(),
        }
    }

    fn tensor(&self, name: &str) -> (Vec<usize>, Vec<f32>) {
        let st = SafeTensors::deserialize(&self.bytes).unwrap();
        let t = st.tensor(name).unwrap();
        let data = t
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        (t.shape().to_vec(), data)
    }
}

fn tiny() -> ResNetConfig {
    ResNetConfig {
        layers: [1, 1, 1, 1],
        width_per_group: 8,
        expansion: 1,
        norm: Default::default(),
    }
}

fn assert_close(got: &[f32], want: &[f32], tol: f32, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: length");
    let scale = want.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
    let worst = got
        .iter()
        .zip(want)
        .map(|(a, b)| (a - b).abs() / scale)
        .fold(0f32, f32::max);
    assert!(
        worst <= tol,
        "{what}: max error {worst} of the largest value {scale}"
    );
}

fn backbone_matches_torchvision_on(device: Device) {
    let fx = Fixture::load();
    let mut model = Backbone::new(&tiny(), 16, &device);
    load_torchvision(
        &mut model,
        &fixture("detector_tiny.safetensors"),
        "backbone.",
    )
    .unwrap();
    let (shape, data) = fx.tensor("input");
    let x = Tensor::<4>::from_data(TensorData::new(data, shape), &device);
    let stages = model.body.forward(x.clone());
    for (i, s) in stages.iter().enumerate() {
        let (shape, want) = fx.tensor(&format!("body.layer{}", i + 1));
        assert_eq!(s.dims().to_vec(), shape);
        let got = s.clone().into_data().try_into_vec_as::<f32>().unwrap();
        assert_close(&got, &want, 1e-4, &format!("layer{}", i + 1));
    }
    let levels = model.fpn.forward(&stages);
    for (level, name) in levels.iter().zip(["0", "1", "2", "3", "pool"]) {
        let (shape, want) = fx.tensor(&format!("fpn.{name}"));
        assert_eq!(level.dims().to_vec(), shape, "fpn {name}");
        let got = level.clone().into_data().try_into_vec_as::<f32>().unwrap();
        assert_close(&got, &want, 1e-4, &format!("fpn {name}"));
    }
}

#[test]
fn backbone_matches_torchvision_on_flex() {
    backbone_matches_torchvision_on(Device::flex());
}

#[test]
#[ignore = "needs a Vulkan device (CI: lavapipe)"]
fn backbone_matches_torchvision_on_wgpu() {
    backbone_matches_torchvision_on(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice));
}

#[test]
fn weights_of_another_architecture_are_named() {
    // A ResNet with two blocks in layer1 wants `layer1.1.*`, which the file lacks.
    let mut model = Backbone::new(
        &ResNetConfig {
            layers: [2, 1, 1, 1],
            ..tiny()
        },
        16,
        &Device::flex(),
    );
    let err = load_torchvision(
        &mut model,
        &fixture("detector_tiny.safetensors"),
        "backbone.",
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("detector_tiny.safetensors") && err.contains("layer1.1"),
        "{err}"
    );
    // Wider FPN channels: a shape mismatch.
    let mut model = Backbone::new(&tiny(), 32, &Device::flex());
    let err = load_torchvision(
        &mut model,
        &fixture("detector_tiny.safetensors"),
        "backbone.",
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("detector_tiny.safetensors"), "{err}");
}

use wayfinder::detector::transform::{Chw, prepare};
use wayfinder::detector::{MaskRcnn, MaskRcnnConfig, roi_align};

/// The tiny Mask R-CNN of the fixture, as a configuration.
/// The fixture's tiny Mask R-CNN (classes a..d, not thesis classes) as a detector folder
/// (`config.json`, `model.safetensors`) at `dir`.
pub fn tiny_detector_folder(dir: &std::path::Path) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    std::fs::write(
        dir.join("config.json"),
        serde_json::to_string(&tiny_maskrcnn()).unwrap(),
    )
    .unwrap();
    std::fs::copy(
        crate::common::fixture("detector_tiny.safetensors"),
        dir.join("model.safetensors"),
    )
    .unwrap();
    dir.to_path_buf()
}

pub fn tiny_maskrcnn() -> MaskRcnnConfig {
    MaskRcnnConfig {
        class_names: ["a", "b", "c", "d"].map(String::from).to_vec(),
        backbone: tiny(),
        fpn_out_channels: 16,
        trainable_layers: 3,
        min_size: 64.0,
        max_size: 128.0,
        image_mean: [0.485, 0.456, 0.406],
        image_std: [0.229, 0.224, 0.225],
        anchor_sizes: vec![8.0, 16.0, 32.0, 64.0, 128.0],
        aspect_ratios: vec![0.5, 1.0, 2.0],
        rpn_pre_nms_top_n_train: 2000,
        rpn_pre_nms_top_n_test: 200,
        rpn_post_nms_top_n_train: 2000,
        rpn_post_nms_top_n_test: 50,
        rpn_nms_thresh: 0.7,
        rpn_fg_iou_thresh: 0.7,
        rpn_bg_iou_thresh: 0.3,
        rpn_batch_size_per_image: 256,
        rpn_positive_fraction: 0.5,
        rpn_score_thresh: 0.0,
        box_output_size: 7,
        box_sampling_ratio: 2,
        representation_size: 32,
        box_score_thresh: 0.0,
        box_nms_thresh: 0.5,
        box_detections_per_img: 10,
        box_fg_iou_thresh: 0.5,
        box_bg_iou_thresh: 0.5,
        box_batch_size_per_image: 512,
        box_positive_fraction: 0.25,
        bbox_reg_weights: [10.0, 10.0, 5.0, 5.0],
        mask_output_size: 14,
        mask_sampling_ratio: 2,
        mask_layers: vec![16; 4],
        mask_predictor_channels: 16,
        test_flip: false,
    }
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec_as::<f32>().unwrap()
}

fn boxes_of(v: &[f32]) -> Vec<[f32; 4]> {
    v.chunks_exact(4)
        .map(|c| [c[0], c[1], c[2], c[3]])
        .collect()
}

fn flat(b: &[[f32; 4]]) -> Vec<f32> {
    b.iter().flatten().copied().collect()
}

fn int_tensor(fx: &Fixture, name: &str) -> Vec<i64> {
    let st = SafeTensors::deserialize(&fx.bytes).unwrap();
    let t = st.tensor(name).unwrap();
    t.data()
        .chunks_exact(8)
        .map(|b| i64::from_le_bytes(b.try_into().unwrap()))
        .collect()
}

/// The fixture's tiny model with torchvision's weights, as `cfg` configures it, and its picture.
fn tiny_model_and_image(fx: &Fixture, cfg: &MaskRcnnConfig, device: &Device) -> (MaskRcnn, Chw) {
    let mut model: MaskRcnn = cfg.init(device);
    load_torchvision(&mut model, &fixture("detector_tiny.safetensors"), "").unwrap();
    let (shape, image) = fx.tensor("image");
    let img = Chw {
        data: image,
        height: shape[1],
        width: shape[2],
    };
    (model, img)
}

fn maskrcnn_matches_torchvision_on(device: Device) {
    let fx = Fixture::load();
    let cfg = tiny_maskrcnn();
    let (model, img) = tiny_model_and_image(&fx, &cfg, &device);
    // The transform: normalise, resize 60x90 -> 64x96, pad.
    let (data, padded, size) = prepare(
        &img,
        cfg.image_mean,
        cfg.image_std,
        cfg.min_size,
        cfg.max_size,
        32,
    );
    assert_eq!((padded, size), ([64, 96], [64, 96]));
    let (_, want) = fx.tensor("transform.images");
    assert_close(&data, &want, 1e-5, "transform");
    let t = model.trace(&cfg, data, padded, size);
    // The RPN's proposals.
    let (_, want) = fx.tensor("rpn.proposals");
    assert_eq!(t.proposals.len(), want.len() / 4, "proposal count");
    assert_close(&flat(&t.proposals), &want, 1e-4, "proposals");
    // RoIAlign of torchvision's own proposals, then the box head.
    let proposals = boxes_of(&want);
    let pooled = roi_align::multi_scale_roi_align(&t.levels[..4], &proposals, size, 7, 2);
    let (_, want) = fx.tensor("box.roi_features");
    assert_close(&values(pooled), &want, 1e-4, "box RoIAlign");
    assert_close(
        &values(t.box_features.clone()),
        &want,
        1e-4,
        "box RoIAlign (ours)",
    );
    let (_, want) = fx.tensor("box.class_logits");
    assert_close(&values(t.class_logits.clone()), &want, 1e-4, "class logits");
    let (_, want) = fx.tensor("box.box_regression");
    assert_close(
        &values(t.box_regression.clone()),
        &want,
        1e-4,
        "box regression",
    );
    // Detections in the resized image.
    let (_, want) = fx.tensor("det.boxes");
    assert_close(&flat(&t.boxes), &want, 1e-4, "detection boxes");
    let (_, want) = fx.tensor("det.scores");
    assert_close(&t.scores, &want, 1e-4, "detection scores");
    let want: Vec<usize> = int_tensor(&fx, "det.labels")
        .iter()
        .map(|&l| l as usize)
        .collect();
    assert_eq!(t.labels, want, "labels");
    let (_, want) = fx.tensor("mask.roi_features");
    assert_close(
        &values(t.mask_features.clone()),
        &want,
        1e-4,
        "mask RoIAlign",
    );
    let (_, want) = fx.tensor("mask.logits");
    assert_close(&values(t.mask_logits.clone()), &want, 1e-4, "mask logits");
    // The end: boxes and pasted mask probabilities in the original 60x90 image.
    let dets = model.detect(&cfg, &img);
    let (_, want) = fx.tensor("out.boxes");
    let got: Vec<[f32; 4]> = dets.iter().map(|d| d.bbox).collect();
    assert_close(&flat(&got), &want, 1e-4, "final boxes");
    let (_, want) = fx.tensor("out.masks");
    let got: Vec<f32> = dets.iter().flat_map(|d| d.mask.iter().copied()).collect();
    assert_close(&got, &want, 1e-4, "pasted masks");
}

#[test]
fn maskrcnn_matches_torchvision_stage_by_stage_on_flex() {
    maskrcnn_matches_torchvision_on(Device::flex());
}

#[test]
#[ignore = "needs a Vulkan device (CI: lavapipe)"]
fn maskrcnn_matches_torchvision_stage_by_stage_on_wgpu() {
    maskrcnn_matches_torchvision_on(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice));
}

/// With `test_flip` the detector also sees the mirror image: detecting on the mirror image gives
/// the mirror of the detections (the two passes trade places), and the merge keeps the best of
/// both passes. On the fixture's 90x60 picture (resized to 96 wide, no padding) and on its left 80
/// columns (resized to 85, padded to 96, so the mirror is of the resized width, not the padded).
#[test]
fn flip_test_time_augmentation_mirrors_and_keeps_the_best_of_both_passes() {
    let fx = Fixture::load();
    let plain = tiny_maskrcnn();
    let cfg = MaskRcnnConfig {
        test_flip: true,
        ..plain.clone()
    };
    let (model, full) = tiny_model_and_image(&fx, &cfg, &Device::flex());
    let cw = 80;
    let crop = Chw {
        data: full
            .data
            .chunks(full.width)
            .flat_map(|row| row[..cw].iter().copied())
            .collect(),
        height: full.height,
        width: cw,
    };
    for img in [full, crop] {
        let (h, w) = (img.height, img.width);
        let a = model.detect(&cfg, &img);
        let b = model.detect(&cfg, &img.flipped());
        assert!(a.len() > 1);
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.label, y.label);
            assert!((x.score - y.score).abs() < 1e-5, "{} {}", x.score, y.score);
            let back = [
                w as f32 - y.bbox[2],
                y.bbox[1],
                w as f32 - y.bbox[0],
                y.bbox[3],
            ];
            assert_close(&x.bbox, &back, 1e-4, "mirrored box");
            // The masks, mirrored back: the same but where the pasting's whole pixels fall (a
            // box grown past the left or right edge is truncated toward zero on one side only).
            if x.bbox[0] < 2.0 || x.bbox[2] > w as f32 - 2.0 {
                continue;
            }
            let far = (0..h * w)
                .filter(|&i| (x.mask[i] - y.mask[i / w * w + w - 1 - i % w]).abs() > 0.02)
                .count();
            let support = x.mask.iter().filter(|&&v| v > 0.02).count();
            assert!(far * 20 <= support, "{far} of {support} mask pixels differ");
        }
        // Every detection comes from one of the passes, and the best of each pass is kept.
        let found = |img: &Chw| -> Vec<(usize, f32)> {
            let d = model.detect(&plain, img);
            d.into_iter().map(|d| (d.label, d.score)).collect()
        };
        let (p, q) = (found(&img), found(&img.flipped()));
        let merged: Vec<(usize, f32)> = a.iter().map(|d| (d.label, d.score)).collect();
        assert_ne!(p[0].1, q[0].1);
        assert_eq!(merged[0].1, p[0].1.max(q[0].1));
        for d in &merged {
            assert!(
                p.contains(d) || q.contains(d),
                "a detection of neither pass: {d:?}"
            );
        }
        assert!(merged.contains(&p[0]) && merged.contains(&q[0]));
    }
}

/// The tiny detector's configuration file and a 90x60 picture to detect on, in `dir`.
fn tiny_detect_inputs(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let cfg = dir.join("tiny.json");
    std::fs::write(&cfg, serde_json::to_vec(&tiny_maskrcnn()).unwrap()).unwrap();
    let img = dir.join("view.png");
    image::RgbImage::from_fn(90, 60, |x, y| {
        image::Rgb([(x * 2) as u8, (y * 4) as u8, 128])
    })
    .save(&img)
    .unwrap();
    (cfg, img)
}

#[test]
fn detect_writes_rle_masks_and_an_overlay_and_names_bad_inputs() {
    use crate::common::wayfinder;
    let dir = tempfile::tempdir().unwrap();
    let (cfg, img) = tiny_detect_inputs(dir.path());
    let weights = fixture("detector_tiny.safetensors");
    let out = dir.path().join("det.json");
    let overlay = dir.path().join("overlay.png");
    // `detect`'s arguments: `config`, the tiny weights, `image`, into `out`.
    let args = |config: &std::path::Path, image: &std::path::Path, out: &std::path::Path| {
        ["detect", "--config", config.to_str().unwrap(), "--weights"]
            .map(String::from)
            .into_iter()
            .chain([weights.to_str().unwrap().to_string()])
            .chain(["--image".to_string(), image.to_str().unwrap().to_string()])
            .chain(["--out".to_string(), out.to_str().unwrap().to_string()])
            .collect::<Vec<String>>()
    };
    // `detect` on the picture into `out` with `extra`, asserting success; the JSON written.
    let detect = |out: &std::path::Path, extra: &[&str]| -> serde_json::Value {
        let mut a = args(&cfg, &img, out);
        a.extend(extra.iter().map(|x| x.to_string()));
        let o = wayfinder(&crate::common::strs(&a));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        serde_json::from_str(&std::fs::read_to_string(out).unwrap()).unwrap()
    };
    let det = detect(&out, &["--overlay", overlay.to_str().unwrap()]);
    let d = &det[0]["detections"];
    assert_eq!(
        d.as_array().unwrap().len(),
        10,
        "10 detections per image (score threshold 0)"
    );
    for k in ["label", "class_name", "score", "box", "mask"] {
        assert!(d[0].get(k).is_some(), "{k}");
    }
    assert_eq!(d[0]["mask"]["size"], serde_json::json!([60, 90]));
    assert!(d[0]["mask"]["counts"].is_string(), "compressed RLE");
    assert_eq!(image::open(&overlay).unwrap().width(), 90);
    // --score keeps the detections scoring at least it: here the upper half of the ten.
    // Scores as the f32 they are (their JSON is the shortest decimal of one).
    let score = |x: &serde_json::Value| x["score"].as_f64().unwrap() as f32;
    let mut scores: Vec<f32> = d.as_array().unwrap().iter().map(score).collect();
    scores.sort_by(f32::total_cmp);
    let min = scores[5];
    let kept = detect(
        &dir.path().join("kept.json"),
        &["--score", &format!("{min}")],
    );
    let kept: Vec<f32> = kept[0]["detections"]
        .as_array()
        .unwrap()
        .iter()
        .map(score)
        .collect();
    let expected = scores.iter().filter(|&&s| s >= min).count();
    assert_eq!(kept.len(), expected, "{kept:?} of {scores:?} at {min}");
    assert!(expected < scores.len() && kept.iter().all(|&s| s >= min));

    let fail = |a: Vec<String>, needle: &str| {
        let o = wayfinder(&crate::common::strs(&a));
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{needle}: {err}");
    };
    let bad_cfg = dir.path().join("bad.json");
    std::fs::write(&bad_cfg, "{\"class_names\": [}").unwrap();
    fail(args(&bad_cfg, &img, &out), "bad.json");
    // A ResNet-101 configuration cannot take the tiny model's weights.
    let r101 =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maskrcnn_r101_fpn.json");
    fail(args(&r101, &img, &out), "detector_tiny.safetensors");
    let corrupt = dir.path().join("corrupt.png");
    std::fs::write(&corrupt, b"not a png").unwrap();
    fail(args(&cfg, &corrupt, &out), "corrupt.png");
    // Without --image.
    let mut no_image = args(&cfg, &img, &out);
    no_image.drain(5..7);
    fail(no_image, "--image");
}

#[test]
#[ignore = "builds a full ResNet-101 FPN Mask R-CNN (slow)"]
fn full_size_resnet101_runs_on_480x640() {
    let cfg = MaskRcnnConfig::load(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/maskrcnn_r101_fpn.json"),
    )
    .unwrap();
    assert_eq!(cfg.num_classes(), 44);
    let device = Device::flex();
    let model = cfg.init(&device);
    let img = Chw {
        data: vec![0.5; 3 * 480 * 640],
        height: 480,
        width: 640,
    };
    let (data, padded, size) = prepare(
        &img,
        cfg.image_mean,
        cfg.image_std,
        cfg.min_size,
        cfg.max_size,
        32,
    );
    assert_eq!((padded, size), ([800, 1088], [800, 1066]));
    let t = model.trace(&cfg, data, padded, size);
    let dims: Vec<[usize; 4]> = t.levels.iter().map(|l| l.dims()).collect();
    assert_eq!(
        dims,
        [
            [1, 256, 200, 272],
            [1, 256, 100, 136],
            [1, 256, 50, 68],
            [1, 256, 25, 34],
            [1, 256, 13, 17]
        ]
    );
    assert!(t.proposals.len() <= 1000);
    assert_eq!(t.class_logits.dims(), [t.proposals.len(), 44]);
}

mod training {
    use super::*;
    use wayfinder::detector::losses::{Sampling, Target};

    fn train_fixture() -> Fixture {
        Fixture {
            bytes: std::fs::read(fixture("detector_train.safetensors")).unwrap(),
        }
    }

    fn ids(fx: &Fixture, name: &str) -> Vec<usize> {
        int_tensor(fx, name).iter().map(|&v| v as usize).collect()
    }

    #[test]
    fn one_training_step_matches_torchvision_losses_targets_and_gradients() {
        let fx = train_fixture();
        let mut cfg = tiny_maskrcnn();
        cfg.min_size = 60.0;
        cfg.max_size = 90.0;
        cfg.rpn_pre_nms_top_n_train = 200;
        cfg.rpn_post_nms_top_n_train = 50;
        cfg.box_batch_size_per_image = 32;
        let device = Device::flex().autodiff();
        let mut model = cfg.init(&device);
        load_torchvision(&mut model, &fixture("detector_train.safetensors"), "").unwrap();
        let (shape, image) = fx.tensor("image");
        let img = Chw {
            data: image,
            height: shape[1],
            width: shape[2],
        };
        let (data, padded, size) = prepare(
            &img,
            cfg.image_mean,
            cfg.image_std,
            cfg.min_size,
            cfg.max_size,
            32,
        );
        assert_eq!((padded, size), ([64, 96], [60, 90]));
        let (_, gt) = fx.tensor("gt.boxes");
        let (_, masks) = fx.tensor("gt.masks");
        let target = Target {
            boxes: boxes_of(&gt),
            labels: ids(&fx, "gt.labels"),
            masks: masks.chunks(60 * 90).map(|c| c.to_vec()).collect(),
            height: 60,
            width: 90,
        };
        let sampling: Sampling<'_, rand_chacha::ChaCha8Rng> = Sampling::Given {
            rpn: (ids(&fx, "rpn.sampled_pos"), ids(&fx, "rpn.sampled_neg")),
            roi: (ids(&fx, "roi.sampled_pos"), ids(&fx, "roi.sampled_neg")),
        };
        let l = model.losses(&cfg, data, padded, size, &target, sampling);
        let (_, want) = fx.tensor("train.proposals");
        assert_close(&flat(&l.proposals), &want, 1e-4, "training proposals");
        let (_, want) = fx.tensor("roi.proposals");
        assert_close(&flat(&l.rois), &want, 1e-4, "sampled RoIs");
        assert_eq!(l.roi_labels, int_tensor(&fx, "roi.labels"), "RoI labels");
        let (_, want) = fx.tensor("roi.regression_targets");
        assert_close(
            &l.roi_targets.iter().flatten().copied().collect::<Vec<_>>(),
            &want,
            1e-4,
            "regression targets",
        );
        let (_, want) = fx.tensor("mask.targets");
        assert_close(
            &l.mask_targets.iter().flatten().copied().collect::<Vec<_>>(),
            &want,
            1e-5,
            "mask targets",
        );
        for (name, got) in [
            ("loss_objectness", &l.objectness),
            ("loss_rpn_box_reg", &l.rpn_box_reg),
            ("loss_classifier", &l.classifier),
            ("loss_box_reg", &l.box_reg),
            ("loss_mask", &l.mask),
        ] {
            let (_, want) = fx.tensor(&format!("loss.{name}"));
            let got = got.clone().into_scalar::<f32>();
            assert!(
                (got - want[0]).abs() <= 1e-4 * want[0].abs().max(1e-3),
                "{name}: {got} vs {}",
                want[0]
            );
        }
        let grads = l.total().backward();
        let rh = &model.roi_heads;
        let linear_t = |t: Tensor<2>| {
            let [i, o] = t.dims();
            let v = values(t);
            let mut out = vec![0.0; v.len()];
            for a in 0..i {
                for b in 0..o {
                    out[b * i + a] = v[a * o + b];
                }
            }
            out
        };
        let checks: Vec<(&str, Vec<f32>)> = vec![
            (
                "rpn.head.cls_logits.weight",
                values(model.rpn.head.cls_logits.weight.val().grad(&grads).unwrap()),
            ),
            (
                "rpn.head.bbox_pred.weight",
                values(model.rpn.head.bbox_pred.weight.val().grad(&grads).unwrap()),
            ),
            (
                "roi_heads.box_predictor.cls_score.weight",
                linear_t(
                    rh.box_predictor
                        .cls_score
                        .weight
                        .val()
                        .grad(&grads)
                        .unwrap(),
                ),
            ),
            (
                "roi_heads.box_predictor.bbox_pred.weight",
                linear_t(
                    rh.box_predictor
                        .bbox_pred
                        .weight
                        .val()
                        .grad(&grads)
                        .unwrap(),
                ),
            ),
            (
                "roi_heads.mask_predictor.mask_fcn_logits.weight",
                values(
                    rh.mask_predictor
                        .mask_fcn_logits
                        .weight
                        .val()
                        .grad(&grads)
                        .unwrap(),
                ),
            ),
            (
                "roi_heads.box_head.fc6.weight",
                linear_t(rh.box_head.fc6.weight.val().grad(&grads).unwrap()),
            ),
            (
                "backbone.fpn.layer_blocks.0.0.weight",
                values(
                    model.backbone.fpn.layer_blocks[0]
                        .weight
                        .val()
                        .grad(&grads)
                        .unwrap(),
                ),
            ),
            (
                "backbone.body.layer4.0.conv3.weight",
                values(
                    model.backbone.body.layer4[0]
                        .conv3
                        .weight
                        .val()
                        .grad(&grads)
                        .unwrap(),
                ),
            ),
        ];
        for (key, got) in checks {
            let (_, want) = fx.tensor(&format!("grad.{key}"));
            assert_close(&got, &want, 1e-3, &format!("d {key}"));
        }
    }

    #[test]
    fn roi_align_forward_and_backward_match_torchvision() {
        let fx = train_fixture();
        let device = Device::flex().autodiff();
        let (shape, x) = fx.tensor("roialign.input");
        let x = Tensor::<4>::from_data(TensorData::new(x, shape.clone()), &device).require_grad();
        let (_, rois) = fx.tensor("roialign.boxes");
        for (name, ratio) in [("2", 2), ("adaptive", -1)] {
            let mut outs = Vec::new();
            for r in rois.chunks_exact(5) {
                let b = [r[1], r[2], r[3], r[4]];
                let img = x.clone().narrow(0, r[0] as usize, 1);
                outs.push(wayfinder_ops::roi_align::roi_align(
                    img,
                    &[b],
                    0.25,
                    7,
                    ratio,
                ));
            }
            let out = Tensor::cat(outs, 0);
            let (_, want) = fx.tensor(&format!("roialign.{name}.out"));
            assert_close(
                &values(out.clone()),
                &want,
                1e-5,
                &format!("roi_align {name}"),
            );
            let (rshape, r) = fx.tensor(&format!("roialign.{name}.r"));
            let r = Tensor::<4>::from_data(TensorData::new(r, rshape), &device);
            let grads = (out * r).sum().backward();
            let (_, want) = fx.tensor(&format!("roialign.{name}.grad"));
            assert_close(
                &values(x.grad(&grads).unwrap()),
                &want,
                1e-5,
                &format!("d roi_align {name}"),
            );
        }
    }
}

pub(crate) mod cli_training {
    use super::*;
    use crate::common::wayfinder;
    use crate::seq2seq::run_ok;

    /// A tiny house's views and a tiny 43-class detector configuration.
    pub(crate) fn setup(
        dir: &std::path::Path,
        steps: usize,
    ) -> (std::path::PathBuf, std::path::PathBuf, std::path::PathBuf) {
        run_ok(&[
            "world",
            "--out",
            dir.to_str().unwrap(),
            "--seed",
            "3",
            "--min-rooms",
            "3",
            "--max-rooms",
            "3",
            "--face-size",
            "64",
            "--view-size",
            "96x72",
        ]);
        let scan = std::fs::read_to_string(dir.join("scans.txt"))
            .unwrap()
            .trim()
            .to_string();
        let mut model = tiny_maskrcnn();
        model.class_names = wayfinder::classes::CLASSES
            .iter()
            .map(|s| s.to_string())
            .collect();
        model.min_size = 72.0;
        model.max_size = 96.0;
        model.rpn_pre_nms_top_n_train = 100;
        model.rpn_post_nms_top_n_train = 50;
        model.box_batch_size_per_image = 32;
        // Trained from scratch, as torchvision does it: batch statistics, kept as running averages.
        model.backbone.norm = wayfinder::detector::backbone::Norm::Batch;
        let run = serde_json::json!({
            "model": model,
            "train": {"batch_size": 2, "steps": steps, "lr": 0.01, "momentum": 0.9, "weight_decay": 1e-4,
                      "warmup_steps": 2, "warmup_factor": 0.001, "milestones": [3], "gamma": 0.1,
                      "grad_clip": 10.0, "hflip_prob": 0.5, "checkpoint_every": 2, "log_every": 1, "seed": 4}
        });
        let cfg = dir.join("detector.json");
        std::fs::write(&cfg, serde_json::to_vec(&run).unwrap()).unwrap();
        (
            cfg,
            dir.join(&scan).join("views_coco.json"),
            dir.join(&scan).join("views"),
        )
    }

    /// `train-detector`'s arguments for a run of `config` on `coco` over `images` into `out`.
    pub(crate) fn train_args(
        config: &std::path::Path,
        coco: &std::path::Path,
        images: &std::path::Path,
        out: &std::path::Path,
    ) -> Vec<String> {
        let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
        vec![
            "train-detector".into(),
            "--config".into(),
            s(config),
            "--coco".into(),
            s(coco),
            "--images".into(),
            s(images),
            "--out".into(),
            s(out),
        ]
    }

    /// Runs `train-detector` as [`train_args`] with `extra` arguments after them.
    fn train(
        config: &std::path::Path,
        coco: &std::path::Path,
        images: &std::path::Path,
        out: &std::path::Path,
        extra: &[&str],
    ) -> String {
        let mut a = train_args(config, coco, images, out);
        a.extend(extra.iter().map(|x| x.to_string()));
        run_ok(&crate::common::strs(&a))
    }

    /// A run's `metrics.csv`, header included, each row without its wall-clock seconds.
    fn rows(run: &std::path::Path) -> Vec<String> {
        std::fs::read_to_string(run.join("metrics.csv"))
            .unwrap()
            .lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    }

    #[test]
    fn train_detector_resumes_to_the_same_losses_and_evaluates() {
        let dir = tempfile::tempdir().unwrap();
        let (cfg, coco, images) = setup(dir.path(), 4);
        let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
        let train = |out: &std::path::Path, extra: &[&str]| train(&cfg, &coco, &images, out, extra);
        let whole = dir.path().join("whole");
        let parts = dir.path().join("parts");
        train(&whole, &[]);
        train(&parts, &["--stop-after", "2"]);
        train(&parts, &["--resume"]);
        assert_eq!(rows(&whole).len(), 5, "header and four steps");
        assert_eq!(
            rows(&whole),
            rows(&parts),
            "same seed, same losses, resumed or not"
        );
        // The weights, batch norm's running statistics among them, resume too.
        let cfg_model = MaskRcnnConfig::load(&whole.join("config.json")).unwrap();
        let load = |p: &std::path::Path| {
            let m = wayfinder::detector::training::load_bpk(
                &cfg_model,
                &p.join("model.bpk"),
                &Device::flex(),
            )
            .unwrap();
            let bn = &m.backbone.body.layer1[0].bn2;
            let v = |t: Tensor<1>| t.into_data().try_into_vec_as::<f32>().unwrap();
            (
                v(bn.running_mean.value_sync()),
                v(bn.running_var.value_sync()),
                v(bn.weight.val()),
            )
        };
        let (mean, var, weight) = load(&whole);
        assert!(
            mean.iter().any(|&m| m != 0.0) && var.iter().any(|&v| v != 1.0),
            "the running statistics moved"
        );
        assert!(
            (mean, var, weight) == load(&parts),
            "the resumed run ends with the same model"
        );
        assert!(image::open(whole.join("curves.png")).is_ok());
        // A folder holding only the finished run's last checkpoint (a next phase, as
        // train_demo_detector.sh starts one), resumed where the schedule ends: it runs no step and
        // still writes the model and the curves, the finished run's own.
        let last = std::fs::read_dir(&whole)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| {
                p.file_name()
                    .unwrap()
                    .to_str()
                    .unwrap()
                    .starts_with("checkpoint-")
            })
            .max()
            .unwrap();
        let next = dir.path().join("next");
        let copied = next.join(last.file_name().unwrap());
        std::fs::create_dir_all(&copied).unwrap();
        for f in std::fs::read_dir(&last).unwrap() {
            let f = f.unwrap().path();
            std::fs::copy(&f, copied.join(f.file_name().unwrap())).unwrap();
        }
        train(&next, &["--resume"]);
        assert!(
            load(&next) == load(&whole),
            "the model of the checkpoint, as the run wrote it"
        );
        assert_eq!(rows(&next), rows(&whole));
        assert!(image::open(next.join("curves.png")).is_ok());
        // A schedule shorter than the checkpoint is an error that names the folder and the key.
        let mut short: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&cfg).unwrap()).unwrap();
        short["train"]["steps"] = serde_json::json!(2);
        let short_cfg = dir.path().join("short.json");
        std::fs::write(&short_cfg, serde_json::to_vec(&short).unwrap()).unwrap();
        let mut a = train_args(&short_cfg, &coco, &images, &next);
        a.push("--resume".into());
        let o = wayfinder(&crate::common::strs(&a));
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{err}");
        assert!(
            err.contains("past this schedule's 2 steps") && err.contains("train.steps"),
            "{err}"
        );
        let out = run_ok(&[
            "eval-detector",
            "--config",
            &s(&whole.join("config.json")),
            "--weights",
            &s(&whole.join("model.bpk")),
            "--coco",
            &s(&coco),
            "--images",
            &s(&images),
            "--limit",
            "4",
            "--json",
        ]);
        let v: serde_json::Value = serde_json::from_str(&out).unwrap();
        assert_eq!(v["images"], 4);
        assert_eq!(v["bbox"].as_array().unwrap().len(), 12);
        assert_eq!(v["segm"].as_array().unwrap().len(), 12);
    }

    #[test]
    fn augmented_repeat_sampled_cosine_training_resumes_to_the_same_losses() {
        let dir = tempfile::tempdir().unwrap();
        let (cfg, coco, images) = setup(dir.path(), 6);
        let mut run: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&cfg).unwrap()).unwrap();
        let t = &mut run["train"];
        t["schedule"] = serde_json::json!("cosine");
        t["milestones"] = serde_json::json!([]);
        t["repeat_threshold"] = serde_json::json!(0.5);
        t["augment"] = serde_json::json!({
            "exposure_ev": 0.5, "white_balance": 0.1, "noise": 0.02, "jpeg_prob": 0.5,
            "jpeg_quality": [60, 90], "scale": [0.8, 1.2], "crop_prob": 0.5, "crop_min": 0.6
        });
        let augmented = dir.path().join("augmented.json");
        std::fs::write(&augmented, serde_json::to_vec(&run).unwrap()).unwrap();
        let s = |p: &std::path::Path| p.to_str().unwrap().to_string();
        let train = |config: &std::path::Path, out: &std::path::Path, extra: &[&str]| {
            train(config, &coco, &images, out, extra)
        };
        // The logged steps, without the header.
        let rows = |p: &std::path::Path| -> Vec<String> { rows(p).split_off(1) };
        let (plain, whole, parts) = (
            dir.path().join("plain"),
            dir.path().join("whole"),
            dir.path().join("parts"),
        );
        train(&cfg, &plain, &[]);
        train(&augmented, &whole, &[]);
        train(&augmented, &parts, &["--stop-after", "3"]);
        train(&augmented, &parts, &["--resume"]);
        assert_eq!(rows(&whole).len(), 6);
        assert_eq!(
            rows(&whole),
            rows(&parts),
            "resumed mid-epoch, the same draws"
        );
        // The augmentation changes what the model sees from the first step on.
        assert_ne!(rows(&whole)[0], rows(&plain)[0]);
        // The cosine after 2 warm-up steps: step 5 (0-based) is 3/4 of the way, lr 0.01 x
        // (1 + cos(3 pi / 4)) / 2; step 2 is the top.
        let lr = |row: &str| row.split(',').nth(1).unwrap().parse::<f64>().unwrap();
        let want = 0.01 * 0.5 * (1.0 + (0.75 * std::f64::consts::PI).cos());
        assert!(
            (lr(&rows(&whole)[5]) - want).abs() < 1e-6,
            "{}",
            rows(&whole)[5]
        );
        assert!((lr(&rows(&whole)[2]) - 0.01).abs() < 1e-6);
        let scores = dir.path().join("scores.json");
        run_ok(&[
            "eval-detector",
            "--config",
            &s(&whole.join("config.json")),
            "--weights",
            &s(&whole.join("model.bpk")),
            "--coco",
            &s(&coco),
            "--images",
            &s(&images),
            "--limit",
            "3",
            "--degrade",
            "--out",
            &s(&scores),
        ]);
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&scores).unwrap()).unwrap();
        let rows = v["per_class"].as_array().unwrap();
        assert!(!rows.is_empty());
        for r in rows {
            assert!(r["name"].as_str().is_some_and(|n| !n.is_empty()));
            assert!((0.0..=1.0).contains(&r["box_ap50"].as_f64().unwrap()));
        }
    }

    #[test]
    fn bad_coco_data_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let (cfg, coco, images) = setup(dir.path(), 1);
        let mut data: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&coco).unwrap()).unwrap();
        let fail = |data: &serde_json::Value, needle: &str| {
            let bad = dir.path().join("bad_coco.json");
            std::fs::write(&bad, serde_json::to_vec(data).unwrap()).unwrap();
            let a = train_args(&cfg, &bad, &images, &dir.path().join("run_bad"));
            let o = wayfinder(&crate::common::strs(&a));
            assert!(!o.status.success(), "{needle}");
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(err.contains(needle), "{needle}: {err}");
        };
        // An unknown category.
        let mut d = data.clone();
        d["annotations"][0]["category_id"] = serde_json::json!(999);
        fail(&d, "unknown category 999");
        // A missing image file.
        let mut d = data.clone();
        d["images"][0]["file_name"] = serde_json::json!("nope.jpg");
        fail(&d, "nope.jpg");
        // A degenerate box is skipped with a warning, and training goes on.
        data["annotations"][0]["bbox"][2] = serde_json::json!(0.0);
        let bad = dir.path().join("degenerate.json");
        std::fs::write(&bad, serde_json::to_vec(&data).unwrap()).unwrap();
        let a = train_args(&cfg, &bad, &images, &dir.path().join("run_ok"));
        let o = wayfinder(&crate::common::strs(&a));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert!(String::from_utf8_lossy(&o.stderr).contains("degenerate box"));
    }
}

/// Every parameter of a model as (name, F32 values), in module order.
fn parameters(model: &MaskRcnn) -> Vec<(String, Vec<f32>)> {
    use burn::store::ModuleSnapshot;
    model
        .collect(None, None, false)
        .iter()
        .map(|t| {
            let data = burn::store::bridge::to_data(t).unwrap();
            assert_eq!(data.dtype(), burn::tensor::DType::F32, "{}", t.name);
            (t.name.clone(), data.try_to_vec::<f32>().unwrap())
        })
        .collect()
}

#[test]
fn half_precision_weights_load_upcast_exactly_and_other_types_are_named() {
    use burn::tensor::{bf16, f16};
    // The tiny detector's weights in F16 (safetensors) and BF16 (a torch.save .pth), made by
    // scripts/fixtures/make_half_fixtures.py from detector_tiny.safetensors.
    let device = Default::default();
    let config = tiny_maskrcnn();
    let load = |file: &str| {
        let mut model = config.init(&device);
        load_torchvision(&mut model, &fixture(file), "").map(|_| model)
    };
    let full = parameters(&load("detector_tiny.safetensors").unwrap());
    // Each file with its weights rounded to its precision and back.
    type Round = fn(f32) -> f32;
    let files: [(&str, Round); 2] = [
        ("detector_tiny_f16.safetensors", |v| {
            f16::from_f32(v).to_f32()
        }),
        ("detector_tiny_bf16.pth", |v| bf16::from_f32(v).to_f32()),
    ];
    for (file, round) in files {
        let half = parameters(&load(file).unwrap());
        assert_eq!(half.len(), full.len(), "{file}");
        let mut changed = 0;
        for ((name, h), (_, f)) in half.iter().zip(&full) {
            for (a, b) in h.iter().zip(f) {
                // Exactly the F32 weight rounded to half precision and back.
                assert_eq!(a.to_bits(), round(*b).to_bits(), "{file}: {name}");
                changed += (a != b) as usize;
            }
        }
        assert!(
            changed > 0,
            "{file}: the weights should differ from F32 by the rounding"
        );
    }
    // F64 does not convert exactly: an error naming the tensor (and the file), not a panic.
    let err = load("detector_tiny_f64.safetensors")
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("backbone.body.conv1.weight"), "{err}");
    assert!(
        err.contains("F64") && err.contains("detector_tiny_f64"),
        "{err}"
    );
}

#[test]
fn detect_runs_on_half_precision_weights() {
    use crate::common::wayfinder;
    let dir = tempfile::tempdir().unwrap();
    let (cfg, img) = tiny_detect_inputs(dir.path());
    for weights in ["detector_tiny_f16.safetensors", "detector_tiny_bf16.pth"] {
        let out = dir.path().join("det.json");
        let o = wayfinder(&[
            "detect",
            "--config",
            cfg.to_str().unwrap(),
            "--weights",
            fixture(weights).to_str().unwrap(),
            "--image",
            img.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(
            o.status.success(),
            "{weights}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(out.is_file());
    }
}

#[test]
fn weights_of_another_configuration_are_a_short_error_saying_what_they_hold() {
    use crate::common::wayfinder;
    // The shipped demo detector's weights under the R101 configuration.
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let o = wayfinder(&[
        "detect",
        "--config",
        root.join("configs/maskrcnn_r101_fpn.json")
            .to_str()
            .unwrap(),
        "--weights",
        root.join("models/detector/model.bpk").to_str().unwrap(),
        "--image",
        fixture("sift_view.png").to_str().unwrap(),
        "--out",
        dir.path().join("det.json").to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    let first = err.lines().next().unwrap_or_default();
    assert!(first.len() < 1000, "{} characters: {first}", first.len());
    for part in [
        "model.bpk",
        "tensors differ",
        "`backbone.body.layer1.0.conv1.weight` is [16, 64, 1, 1] in the file, [64, 64, 1, 1] in the model",
        "the file holds layers [2, 2, 2, 2], width_per_group 16, fpn_out_channels 64",
        "asks for layers [3, 4, 23, 3], width_per_group 64, fpn_out_channels 256",
    ] {
        assert!(first.contains(part), "{part}: {first}");
    }
}

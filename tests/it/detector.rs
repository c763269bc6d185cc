//! The detector's stages against torchvision (`scripts/make_detector_fixture.py`).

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

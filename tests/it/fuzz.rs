//! Every file format we read, mutated thousands of ways from a valid example (keys dropped, values
//! of the wrong type, arrays cut or grown, duplicated keys, huge and negative numbers, NaN and
//! infinities in the text, truncation): each read gives a result or an error, never a panic.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::Value;

use crate::common::fixture;

/// Mutations of each format.
const MUTATIONS: usize = 400;

/// A random node of `v` (by a walk from the root), to mutate in place.
fn pick<'a>(v: &'a mut Value, rng: &mut ChaCha8Rng) -> &'a mut Value {
    let descend = rng.random_bool(0.8);
    let n = match &*v {
        Value::Array(a) => a.len(),
        Value::Object(o) => o.len(),
        _ => 0,
    };
    if !descend || n == 0 {
        return v;
    }
    let k = rng.random_range(0..n);
    match v {
        Value::Array(a) => pick(&mut a[k], rng),
        Value::Object(o) => {
            let key = o.keys().nth(k).cloned().unwrap();
            pick(o.get_mut(&key).unwrap(), rng)
        }
        _ => unreachable!(),
    }
}

/// One mutation of the JSON text `text`.
fn mutate(text: &str, rng: &mut ChaCha8Rng) -> String {
    let mut v: Value = serde_json::from_str(text).unwrap();
    match rng.random_range(0..10) {
        // Truncated text.
        0 => return text[..rng.random_range(0..text.len())].to_string(),
        // NaN or an infinity where a number stood (not JSON, as a writer of floats may leave it).
        1 => {
            let token = ["NaN", "Infinity", "-Infinity", "1e999"][rng.random_range(0..4)];
            return match text.find(|c: char| c.is_ascii_digit()) {
                Some(i) => {
                    let end = text[i..]
                        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e' || c == '-'))
                        .map_or(text.len(), |e| i + e);
                    format!("{}{token}{}", &text[..i], &text[end..])
                }
                None => text.to_string(),
            };
        }
        // A key written twice with another value.
        2 => {
            if let Some(i) = text.find("\":") {
                let start = text[..i].rfind('"').unwrap_or(0);
                let key = &text[start..=i];
                return text.replacen(key, &format!("{key} null, {key}"), 1);
            }
        }
        _ => {}
    }
    let node = pick(&mut v, rng);
    match rng.random_range(0..8) {
        0 => {
            // A key dropped.
            if let Value::Object(o) = node
                && !o.is_empty()
            {
                let key = o.keys().nth(rng.random_range(0..o.len())).cloned().unwrap();
                o.remove(&key);
            }
        }
        1 => *node = Value::Null,
        2 => *node = Value::String("x".into()),
        3 => *node = serde_json::json!(u64::MAX),
        4 => *node = serde_json::json!(-1),
        5 => *node = serde_json::json!(1e308),
        6 => {
            // An array cut or grown.
            if let Value::Array(a) = node {
                if rng.random_bool(0.5) {
                    a.truncate(rng.random_range(0..=a.len()));
                } else if let Some(first) = a.first().cloned() {
                    for _ in 0..rng.random_range(1..50) {
                        a.push(first.clone());
                    }
                }
            } else {
                *node = serde_json::json!([]);
            }
        }
        _ => *node = serde_json::json!({"nested": [1, 2, 3]}),
    }
    serde_json::to_string(&v).unwrap()
}

/// Reads `MUTATIONS` mutations of `example` with `read`, none of which may panic; returns how
/// many were refused.
fn fuzz(name: &str, example: &str, seed: u64, read: impl Fn(&Path) -> bool) -> usize {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    std::fs::write(&path, example).unwrap();
    assert!(read(&path), "{name}: the unmutated example must read");
    let mut refused = 0;
    for k in 0..MUTATIONS {
        let text = mutate(example, &mut rng);
        std::fs::write(&path, &text).unwrap();
        match catch_unwind(AssertUnwindSafe(|| read(&path))) {
            Ok(ok) => refused += !ok as usize,
            Err(_) => panic!(
                "{name}: mutation {k} panicked; its text: {}",
                text.chars().take(400).collect::<String>()
            ),
        }
    }
    refused
}

#[test]
fn no_mutation_of_a_file_we_read_panics() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = |p: &Path| std::fs::read_to_string(p).unwrap();
    let connectivity = text(&fixture("gZ6f7yhEvPG_connectivity.json"));
    let r2r: Value = serde_json::from_str(&text(&fixture("r2r_excerpt.json"))).unwrap();
    let r2r = serde_json::to_string(&r2r["entries"]).unwrap();
    let coco = serde_json::json!({
        "images": [
            {"id": 1, "file_name": "a_0.jpg", "width": 64, "height": 48, "viewpoint": "a", "heading_index": 0},
            {"id": 2, "file_name": "a_1.jpg", "width": 64, "height": 48, "viewpoint": "a", "heading_index": 1}
        ],
        "annotations": [
            {"id": 1, "image_id": 1, "category_id": 4, "bbox": [2.0, 3.0, 10.0, 8.0], "area": 80.0, "iscrowd": 0,
             "segmentation": {"size": [48, 64], "counts": [146, 8, 40, 8, 40, 8, 40, 8, 2774]}},
            {"id": 2, "image_id": 2, "category_id": 7, "bbox": [0.0, 0.0, 4.0, 4.0], "area": 16.0, "iscrowd": 1,
             "segmentation": {"size": [48, 64], "counts": [0, 4, 44, 4, 44, 4, 44, 4, 2924]}}
        ],
        "categories": [{"id": 4, "name": "door", "supercategory": "x"}, {"id": 7, "name": "chair", "supercategory": "x"}]
    })
    .to_string();
    let mut refused = Vec::new();
    refused.push(fuzz("c_connectivity.json", &connectivity, 1, |p| {
        wayfinder::matterport::read_connectivity(p).is_ok()
    }));
    refused.push(fuzz("r2r.json", &r2r, 2, |p| {
        wayfinder::nmt::r2r::read_split(p).is_ok()
    }));
    refused.push(fuzz("coco.json", &coco, 3, |p| {
        wayfinder::mapper::features::objects_from_annotations(p).is_ok()
    }));
    let classes: Vec<String> = ["door", "chair"].map(String::from).to_vec();
    refused.push(fuzz("coco_train.json", &coco, 4, |p| {
        // The training reader, with the two pictures beside the file.
        let images = p.parent().unwrap();
        for name in ["a_0.jpg", "a_1.jpg"] {
            if !images.join(name).exists() {
                wayfinder::io::write_image(&images.join(name), &image::RgbImage::new(64, 48))
                    .unwrap();
            }
        }
        wayfinder::detector::data::load(p, images, &classes).is_ok()
    }));
    for (k, config) in [
        "configs/mapper.json",
        "configs/mapper_ours.json",
        "configs/mapper_ours_3_5m.json",
        "configs/world.json",
        "configs/world_short_edges.json",
        "configs/maskrcnn_r101_fpn.json",
        "configs/detector_demo.json",
        "configs/nmt_thesis.json",
        "configs/nmt_attention.json",
    ]
    .into_iter()
    .enumerate()
    {
        let example = text(&root.join(config));
        let read = |p: &Path| -> bool {
            match config {
                "configs/mapper.json"
                | "configs/mapper_ours.json"
                | "configs/mapper_ours_3_5m.json" => {
                    wayfinder::mapper::MapperConfig::read(p).is_ok()
                }
                "configs/world.json" | "configs/world_short_edges.json" => {
                    wayfinder::io::read_json::<wayfinder::world::WorldConfig>(p)
                        .is_ok_and(|c| c.validate().is_ok())
                }
                "configs/maskrcnn_r101_fpn.json" => {
                    wayfinder::detector::MaskRcnnConfig::load(p).is_ok()
                }
                "configs/detector_demo.json" => {
                    wayfinder::io::read_json::<wayfinder::detector::training::DetectorRunConfig>(p)
                        .is_ok_and(|c| c.model.check().is_ok())
                }
                _ => wayfinder::nmt::train::NmtConfig::load(p).is_ok(),
            }
        };
        refused.push(fuzz("config.json", &example, 10 + k as u64, read));
    }
    // Most mutations are refused; some leave a valid file (a number changed within range).
    for (k, r) in refused.iter().enumerate() {
        assert!(
            *r > MUTATIONS / 4,
            "format {k}: only {r} of {MUTATIONS} refused"
        );
    }
}

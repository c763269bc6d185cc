//! COCO RLE against pycocotools (fixture from scripts/fixtures/make_rle_fixture.py).

use serde::Deserialize;
use wayfinder::coco::{Dataset, Rle, RleCounts, Segmentation};

use crate::common::fixture;

#[derive(Deserialize)]
struct Case {
    name: String,
    height: u32,
    width: u32,
    mask: Vec<Vec<u8>>,
    counts: String,
    uncompressed: Vec<u32>,
    area: u64,
    bbox: [f64; 4],
}

fn cases() -> Vec<Case> {
    let text = std::fs::read_to_string(fixture("rle_reference.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn encoding_matches_pycocotools() {
    let cases = cases();
    assert!(cases.len() >= 8);
    for c in cases {
        let mask: Vec<bool> = c.mask.iter().flatten().map(|&v| v != 0).collect();
        let rle = Rle::encode(&mask, c.width, c.height);
        assert_eq!(rle.counts, c.uncompressed, "{}: counts", c.name);
        assert_eq!(
            rle.to_compressed(),
            c.counts,
            "{}: compressed string",
            c.name
        );
        assert_eq!(rle.area(), c.area, "{}: area", c.name);
        assert_eq!(rle.bbox(), c.bbox, "{}: bbox", c.name);
        let parsed = Rle::from_compressed(&c.counts, c.height, c.width).expect("parses");
        assert_eq!(parsed, rle, "{}: parse", c.name);
        assert_eq!(parsed.decode(), mask, "{}: decode", c.name);
    }
}

#[test]
fn hand_computed_small_mask() {
    // 2 x 3 mask, row-major [[0, 1, 1], [0, 1, 0]]; column-major it reads 0 0 1 1 1 0: runs 2, 3, 1.
    let mask = [false, true, true, false, true, false];
    let rle = Rle::encode(&mask, 3, 2);
    assert_eq!(rle.counts, vec![2, 3, 1]);
    assert_eq!(rle.area(), 3);
    assert_eq!(rle.bbox(), [1.0, 0.0, 2.0, 2.0]);
    // Counts below 16 are one character each, offset by 48: '2', '3', '1'.
    assert_eq!(rle.to_compressed(), "231");
}

#[test]
fn malformed_strings_are_rejected() {
    // Wrong total, a character below '0', and a truncated multi-byte count.
    assert!(Rle::from_compressed("231", 3, 3).is_none());
    assert!(Rle::from_compressed("2 1", 2, 3).is_none());
    assert!(Rle::from_compressed("o", 2, 3).is_none());
}

#[test]
fn segmentation_json_forms_parse() {
    let json = r#"[{"size":[2,3],"counts":"231"},{"size":[2,3],"counts":[2,3,1]},[[0,0,1,0,1,1]]]"#;
    let segs: Vec<Segmentation> = serde_json::from_str(json).unwrap();
    assert!(
        matches!(&segs[0], Segmentation::Rle { counts: RleCounts::Compressed(s), .. } if s == "231")
    );
    assert!(
        matches!(&segs[1], Segmentation::Rle { counts: RleCounts::Plain(c), .. } if c == &[2, 3, 1])
    );
    assert!(matches!(&segs[2], Segmentation::Polygons(p) if p[0].len() == 6));
    let cats = Dataset::thesis_categories();
    assert_eq!(cats.len(), 43);
    assert_eq!((cats[0].id, cats[0].name.as_str()), (1, "bottle"));
    assert_eq!((cats[42].id, cats[42].name.as_str()), (43, "window-other"));
}

#[test]
fn coco_ap_equals_pycocotools_for_boxes_and_masks() {
    use wayfinder::coco_eval::{DetectionResult, IouType, evaluate};
    #[derive(serde::Deserialize)]
    struct Reference {
        gt: wayfinder::coco::Dataset,
        detections: Vec<DetectionResult>,
        stats: std::collections::HashMap<String, Vec<f64>>,
        per_category: std::collections::HashMap<String, Vec<CategoryRow>>,
    }
    #[derive(serde::Deserialize)]
    struct CategoryRow {
        category_id: u32,
        ap: f64,
        ap50: f64,
    }
    let r: Reference = serde_json::from_str(
        &std::fs::read_to_string(crate::common::fixture("cocoeval_reference.json")).unwrap(),
    )
    .unwrap();
    for (kind, name) in [(IouType::Bbox, "bbox"), (IouType::Segm, "segm")] {
        let dets: Vec<DetectionResult> = match kind {
            IouType::Bbox => r
                .detections
                .iter()
                .map(|d| DetectionResult {
                    segmentation: None,
                    ..d.clone()
                })
                .collect(),
            IouType::Segm => r.detections.clone(),
        };
        let s = evaluate(&r.gt, &dets, kind);
        for (i, (got, want)) in s.stats.iter().zip(&r.stats[name]).enumerate() {
            assert!(
                (got - want).abs() < 1e-9,
                "{name} stats[{i}]: {got} vs pycocotools {want}"
            );
        }
        let want = &r.per_category[name];
        assert_eq!(s.per_category.len(), want.len(), "{name}: categories");
        for (got, want) in s.per_category.iter().zip(want) {
            assert_eq!(got.category_id, want.category_id);
            for (g, w, what) in [(got.ap, want.ap, "AP"), (got.ap50, want.ap50, "AP50")] {
                assert!(
                    (g - w).abs() < 1e-9,
                    "{name} category {}: {what} {g} vs pycocotools {w}",
                    want.category_id
                );
            }
        }
    }
}

#[test]
fn polygons_rasterise_as_pycocotools() {
    #[derive(serde::Deserialize)]
    struct Case {
        polygon: Vec<f64>,
        counts: Vec<u32>,
        area: u64,
    }
    #[derive(serde::Deserialize)]
    struct Reference {
        height: u32,
        width: u32,
        cases: Vec<Case>,
    }
    let r: Reference = serde_json::from_str(
        &std::fs::read_to_string(crate::common::fixture("polygon_reference.json")).unwrap(),
    )
    .unwrap();
    for c in &r.cases {
        let rle = wayfinder::coco::Rle::from_polygon(&c.polygon, r.height, r.width);
        // Compare as masks (equal masks have equal canonical counts).
        let want = wayfinder::coco::Rle {
            height: r.height,
            width: r.width,
            counts: c.counts.clone(),
        };
        assert_eq!(rle.decode(), want.decode(), "{:?}", c.polygon);
        assert_eq!(rle.area(), c.area, "{:?}", c.polygon);
    }
}

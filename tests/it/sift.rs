//! SIFT against OpenCV (fixtures from scripts/fixtures/make_sift_fixture.py) and on hand-made
//! images.

use serde::Deserialize;
use wayfinder::sift::{self, Descriptor, Keypoint, Plane, SiftParams, matching};

use crate::common::fixture;

#[derive(Deserialize)]
struct Reference {
    images: Vec<ImageRef>,
    pair: PairRef,
}

#[derive(Deserialize)]
struct ImageRef {
    file: String,
    keypoints: Vec<Keypoint>,
    descriptors: Vec<String>,
}

#[derive(Deserialize)]
struct PairRef {
    a: String,
    b: String,
    matrix: [[f64; 3]; 2],
    matches: usize,
    correct: usize,
}

fn reference() -> Reference {
    serde_json::from_str(&std::fs::read_to_string(fixture("sift_reference.json")).unwrap()).unwrap()
}

fn hex(s: &str) -> Descriptor {
    let mut d = [0u8; 128];
    for (i, b) in d.iter_mut().enumerate() {
        *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap();
    }
    d
}

fn ours(file: &str) -> (Vec<Keypoint>, Vec<Descriptor>) {
    let plane = sift::load_plane(&fixture(file)).unwrap();
    sift::detect_and_compute(&plane, &SiftParams::default()).unwrap()
}

fn angle_diff(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

#[test]
fn keypoints_and_descriptors_match_opencv() {
    for image in reference().images {
        let (kps, descs) = ours(&image.file);
        let mut found = 0;
        let mut distances = Vec::new();
        for (r, rd) in image.keypoints.iter().zip(&image.descriptors) {
            // One of ours within 1 px, with the scale within 20% and the angle within 10 degrees.
            let best = kps.iter().enumerate().filter(|(_, k)| {
                (k.x - r.x).hypot(k.y - r.y) <= 1.0
                    && (k.size / r.size - 1.0).abs() <= 0.2
                    && angle_diff(k.angle, r.angle) <= 10.0
            });
            if let Some((i, _)) = best.min_by(|a, b| {
                let da = (a.1.x - r.x).hypot(a.1.y - r.y) + angle_diff(a.1.angle, r.angle) / 100.0;
                let db = (b.1.x - r.x).hypot(b.1.y - r.y) + angle_diff(b.1.angle, r.angle) / 100.0;
                da.total_cmp(&db)
            }) {
                found += 1;
                distances.push((matching::distance2(&descs[i], &hex(rd)) as f32).sqrt());
            }
        }
        let share = found as f32 / image.keypoints.len() as f32;
        eprintln!(
            "{}: ours {} opencv {} matched {:.3}",
            image.file,
            kps.len(),
            image.keypoints.len(),
            share
        );
        assert!(
            share >= 0.9,
            "{}: only {:.3} of OpenCV's keypoints found",
            image.file,
            share
        );
        // Descriptors are unit vectors scaled to 512: the matched pairs' distance is a small fraction.
        distances.sort_by(f32::total_cmp);
        let median = distances[distances.len() / 2];
        let p90 = distances[distances.len() * 9 / 10];
        eprintln!(
            "{}: descriptor distance median {median:.1} p90 {p90:.1}",
            image.file
        );
        assert!(
            median < 20.0 && p90 < 60.0,
            "{}: median {median}, p90 {p90}",
            image.file
        );
        // Not many more keypoints than OpenCV either.
        assert!((kps.len() as f32) < 1.1 * image.keypoints.len() as f32);
    }
}

#[test]
fn rotated_and_scaled_copy_matches_at_least_as_well_as_opencv() {
    let pair = reference().pair;
    let (ka, da) = ours(&pair.a);
    let (kb, db) = ours(&pair.b);
    let m = pair.matrix;
    let good = matching::ratio_matches(&da, &db, 0.7);
    let correct = good
        .iter()
        .filter(|g| {
            let (x, y) = (ka[g.query].x as f64, ka[g.query].y as f64);
            let px = m[0][0] * x + m[0][1] * y + m[0][2];
            let py = m[1][0] * x + m[1][1] * y + m[1][2];
            (px - kb[g.train].x as f64).hypot(py - kb[g.train].y as f64) <= 3.0
        })
        .count();
    let ours_share = correct as f64 / good.len() as f64;
    let theirs = pair.correct as f64 / pair.matches as f64;
    eprintln!(
        "ours {correct}/{} = {ours_share:.3}, opencv {}/{} = {theirs:.3}",
        good.len(),
        pair.correct,
        pair.matches
    );
    assert!(
        ours_share >= theirs,
        "ours {ours_share:.3} < opencv {theirs:.3}"
    );
    assert!(
        good.len() as f64 >= 0.9 * pair.matches as f64,
        "too few matches: {}",
        good.len()
    );
}

/// A square image with a Gaussian blob of standard deviation `s` at its centre.
fn blob(n: usize, s: f32, offset: (f32, f32)) -> Plane {
    let c = n as f32 / 2.0;
    let mut p = Plane::new(n, n);
    for y in 0..n {
        for x in 0..n {
            let (dx, dy) = (x as f32 + 0.5 - c - offset.0, y as f32 + 0.5 - c - offset.1);
            p.data[y * n + x] = 30.0 + 200.0 * (-(dx * dx + dy * dy) / (2.0 * s * s)).exp();
        }
    }
    p
}

#[test]
fn a_blob_is_found_at_its_centre_and_scale() {
    // A Gaussian blob of std s has its normalised-Laplacian peak at sigma = s: OpenCV's size (the
    // diameter, 2 sigma) is about 2 s.
    for s in [3.0f32, 5.0] {
        let (kps, _) =
            sift::detect_and_compute(&blob(96, s, (0.0, 0.0)), &SiftParams::default()).unwrap();
        let k = kps
            .iter()
            .min_by(|a, b| {
                (a.x - 48.0)
                    .hypot(a.y - 48.0)
                    .total_cmp(&(b.x - 48.0).hypot(b.y - 48.0))
            })
            .expect("the blob is detected");
        assert!(
            (k.x - 47.5).hypot(k.y - 47.5) < 0.5,
            "s {s}: at ({}, {})",
            k.x,
            k.y
        );
        assert!(
            (k.size / (2.0 * s) - 1.0).abs() < 0.25,
            "s {s}: size {}",
            k.size
        );
    }
}

#[test]
fn a_straight_edge_gives_no_keypoints() {
    // A long vertical step: every DoG extremum along it fails the edge test.
    let n = 96;
    let mut p = Plane::new(n, n);
    for y in 0..n {
        for x in 0..n {
            p.data[y * n + x] = if x < n / 2 { 40.0 } else { 200.0 };
        }
    }
    let p = sift::image::gaussian_blur(&p, 1.0);
    let (kps, _) = sift::detect_and_compute(&p, &SiftParams::default()).unwrap();
    let on_edge = kps
        .iter()
        .filter(|k| (k.x - 48.0).abs() < 4.0 && k.y > 16.0 && k.y < 80.0)
        .count();
    assert_eq!(on_edge, 0, "{kps:?}");
}

#[test]
fn a_quarter_turn_turns_every_orientation_by_90_degrees() {
    // Rotating the image 90 degrees counter-clockwise on screen, exactly (no resampling), moves a
    // point (x, y) to (y, W - 1 - x) and lowers every OpenCV angle (clockwise, y down) by 90.
    // OpenCV's upsampling puts keypoints a quarter pixel off the true centre on each axis, which the
    // turn flips on one axis (hence + 0.5). The turn maps the upsampled image's even columns to odd
    // ones, so only the first (upsampled) octave is built on exactly the same pixels: check that one.
    let plane = sift::load_plane(&fixture("sift_view.png")).unwrap();
    let (w, h) = (plane.width, plane.height);
    let mut turned = Plane::new(h, w);
    for y2 in 0..w {
        for x2 in 0..h {
            turned.data[y2 * h + x2] = plane.at(w - 1 - y2, x2);
        }
    }
    let params = SiftParams::default();
    let (a, _) = sift::detect_and_compute(&plane, &params).unwrap();
    let (b, _) = sift::detect_and_compute(&turned, &params).unwrap();
    let first: Vec<&Keypoint> = a.iter().filter(|k| k.unpack_octave().0 == -1).collect();
    assert!(
        first.len() >= 30,
        "{} keypoints in the first octave",
        first.len()
    );
    let matched = first
        .iter()
        .filter(|k| {
            let (x2, y2) = (k.y, (w - 1) as f32 - k.x + 0.5);
            b.iter().any(|m| {
                (m.x - x2).hypot(m.y - y2) < 0.05
                    && (m.size / k.size - 1.0).abs() < 0.01
                    && angle_diff(m.angle, k.angle - 90.0) < 1.0
            })
        })
        .count();
    let share = matched as f32 / first.len() as f32;
    assert!(
        share >= 0.95,
        "{matched} of {} keypoints turned with the image",
        first.len()
    );
}

#[test]
fn too_small_and_unreadable_images_are_errors() {
    let err = sift::detect_and_compute(&Plane::new(8, 40), &SiftParams::default()).unwrap_err();
    assert!(
        err.to_string()
            .contains("smaller than SIFT's smallest octave"),
        "{err}"
    );
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.png");
    std::fs::write(&bad, b"not a png").unwrap();
    let err = sift::load_plane(&bad).unwrap_err().to_string();
    assert!(
        err.contains("bad.png") && err.contains("cannot decode"),
        "{err}"
    );
}

//! Views cut from skyboxes, checked against Matterport's convention with painted faces.

use image::{Rgb, RgbImage};
use wayfinder::matterport::{self, Viewpoint};
use wayfinder::views::{self, Skybox, ViewSpec};

use crate::common::fixture;

const N: u32 = 64;

/// Faces painted so that every pixel tells its face and position: (40 k + 10, 3 col, 3 row).
fn painted_skybox() -> Skybox {
    let faces = (0..6)
        .map(|k| {
            RgbImage::from_fn(N, N, |c, r| {
                Rgb([40 * k as u8 + 10, 3 * c as u8, 3 * r as u8])
            })
        })
        .collect();
    Skybox::new(faces, std::path::Path::new("painted")).unwrap()
}

fn viewpoint(yaw_deg: f64) -> Viewpoint {
    Viewpoint {
        image_id: "v".into(),
        pose: Viewpoint::upright_pose([0.0, 0.0, 1.5], yaw_deg.to_radians()),
        included: true,
        visible: vec![false],
        unobstructed: vec![false],
        height: 1.5,
    }
}

fn square_view(heading: f64, elevation: f64) -> ViewSpec {
    ViewSpec {
        width: N,
        height: N,
        vfov_deg: 90.0,
        heading_deg: heading,
        elevation_deg: elevation,
    }
}

fn max_diff(a: &RgbImage, b: &RgbImage) -> u8 {
    a.as_raw()
        .iter()
        .zip(b.as_raw())
        .map(|(x, y)| x.abs_diff(*y))
        .max()
        .unwrap()
}

#[test]
fn a_90_degree_square_view_reproduces_each_face() {
    // The convention (connectivity README): faces 1..4 clockwise seen from above, face 3 along the
    // camera's forward axis; face 0 up and face 5 down, both with their top row towards face 1's side
    // seen from the inside of the cube, i.e. a view looking up or down with heading yaw + 180.
    let sky = painted_skybox();
    let yaw = 40.0;
    let v = viewpoint(yaw);
    let cases = [
        (3, yaw, 0.0),
        (4, yaw + 90.0, 0.0),
        (1, yaw + 180.0, 0.0),
        (2, yaw + 270.0, 0.0),
        (0, yaw + 180.0, 90.0),
        (5, yaw + 180.0, -90.0),
    ];
    for (face, heading, elevation) in cases {
        let view = sky.view(&v, &square_view(heading, elevation));
        let diff = max_diff(&view, &sky.faces[face]);
        assert!(
            diff <= 1,
            "face {face}: heading {heading} elevation {elevation}: max diff {diff}"
        );
    }
}

#[test]
fn face_coordinates_follow_the_readme_formula() {
    let n = 100.0;
    // Straight ahead: face 3, centre.
    assert_eq!(
        matterport::face_coordinates([0.0, 0.0, 1.0], n),
        (3, 50.0, 50.0)
    );
    // Camera right (+x): face 4.
    assert_eq!(
        matterport::face_coordinates([1.0, 0.0, 0.0], n),
        (4, 50.0, 50.0)
    );
    // col = N (1 + right.c / fwd.c) / 2 = 100 (1 + 0.5) / 2; row = 100 (1 + 0.25) / 2.
    assert_eq!(
        matterport::face_coordinates([0.5, 0.25, 1.0], n),
        (3, 75.0, 62.5)
    );
    // Up (-y in camera coordinates) is face 0, whose right axis is -x and down axis -z.
    let (face, col, row) = matterport::face_coordinates([0.2, -1.0, 0.1], n);
    assert_eq!(face, 0);
    assert!((col - 40.0).abs() < 1e-9 && (row - 45.0).abs() < 1e-9);
}

#[test]
fn a_real_tilted_pose_centres_its_forward_view_on_face_3() {
    let vps = matterport::read_connectivity(&fixture("gZ6f7yhEvPG_connectivity.json")).unwrap();
    for v in &vps {
        // The camera's forward axis (rotation column 2) as heading and elevation.
        let f = [v.pose[2], v.pose[6], v.pose[10]];
        let heading = f[0].atan2(f[1]).to_degrees();
        let elevation = f[2].asin().to_degrees();
        let spec = ViewSpec {
            width: 65,
            height: 65,
            vfov_deg: 60.0,
            heading_deg: heading,
            elevation_deg: elevation,
        };
        let samples = views::view_samples(&v.rotation(), 1024, &spec);
        let centre = samples[32 * 65 + 32];
        assert_eq!(centre.face, 3, "{}", v.image_id);
        assert!(
            (centre.col - 512.0).abs() < 0.05 && (centre.row - 512.0).abs() < 0.05,
            "{centre:?}"
        );
    }
}

#[test]
fn r2r_views_are_45_degrees_apart_and_640x480() {
    let spec = ViewSpec::r2r(3);
    assert_eq!(
        (spec.width, spec.height, spec.heading_deg, spec.vfov_deg),
        (640, 480, 135.0, 60.0)
    );
    // tan(hfov / 2) = tan(30 degrees) * 4 / 3.
    assert!((spec.hfov_deg() - 75.1785).abs() < 1e-3);
    // The leftmost column of a heading-0 view looks about 37.6 degrees left of +y.
    let d = spec.with_size(640, 480).pixel_direction(239.5, -0.5);
    let d0 = ViewSpec::r2r(0).pixel_direction(239.5, -0.5);
    let h = d0[0].atan2(d0[1]).to_degrees();
    assert!((h + spec.hfov_deg() / 2.0).abs() < 1e-6, "{h}");
    let h3 = d[0].atan2(d[1]).to_degrees();
    assert!((h3 - (135.0 - spec.hfov_deg() / 2.0)).abs() < 1e-6, "{h3}");
}

#[test]
fn missing_and_corrupt_faces_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let scans = matterport::ScansDir::new(dir.path());
    let faces_dir = dir.path().join("s1/matterport_skybox_images");
    std::fs::create_dir_all(&faces_dir).unwrap();
    for k in 0..5 {
        RgbImage::new(8, 8)
            .save(scans.skybox_path("s1", "vp", k))
            .unwrap();
    }
    let err = Skybox::load(&scans, "s1", "vp").unwrap_err().to_string();
    assert!(
        err.contains("vp_skybox5_sami.jpg") && err.contains("missing skybox face 5"),
        "{err}"
    );
    std::fs::write(scans.skybox_path("s1", "vp", 5), b"not a jpeg").unwrap();
    let err = Skybox::load(&scans, "s1", "vp").unwrap_err().to_string();
    assert!(
        err.contains("vp_skybox5_sami.jpg") && err.contains("cannot decode"),
        "{err}"
    );
    RgbImage::new(8, 6)
        .save(scans.skybox_path("s1", "vp", 5))
        .unwrap();
    let err = Skybox::load(&scans, "s1", "vp").unwrap_err().to_string();
    assert!(err.contains("face 5 is 8x6"), "{err}");
}

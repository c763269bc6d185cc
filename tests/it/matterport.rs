//! The connectivity format against a real Matterport3D file.

use wayfinder::Error;
use wayfinder::matterport::{self, ScansDir, Viewpoint};

use crate::common::fixture;

#[test]
fn reads_a_real_connectivity_file() {
    let vps = matterport::read_connectivity(&fixture("gZ6f7yhEvPG_connectivity.json")).unwrap();
    assert_eq!(vps.len(), 8);
    assert_eq!(vps[0].image_id, "80929af5cf234ae38ac3a2a4e60e4342");
    assert_eq!(vps[0].position(), [-2.79247, -1.38801, 1.42676]);
    assert!((vps[0].height - 1.4191402375960298).abs() < 1e-15);
    // The real graph is symmetric without self-loops.
    for (i, v) in vps.iter().enumerate() {
        assert!(!v.unobstructed[i]);
        for (j, w) in vps.iter().enumerate() {
            assert_eq!(v.unobstructed[j], w.unobstructed[i]);
        }
    }
    // 14 edges (README of the connectivity data: gZ6f7yhEvPG has 14).
    let edges: usize = vps
        .iter()
        .map(|v| v.unobstructed.iter().filter(|&&b| b).count())
        .sum();
    assert_eq!(edges / 2, 14);
}

#[test]
fn writer_round_trips_a_real_file_byte_for_byte() {
    let path = fixture("gZ6f7yhEvPG_connectivity.json");
    let original = std::fs::read_to_string(&path).unwrap();
    let vps = matterport::read_connectivity(&path).unwrap();
    assert_same_text(&matterport::format_connectivity(&vps), &original);
}

/// Equality of two long texts, reporting the first difference with its context.
fn assert_same_text(ours: &str, theirs: &str) {
    if let Some(i) = ours.bytes().zip(theirs.bytes()).position(|(a, b)| a != b) {
        let lo = i.saturating_sub(40);
        panic!(
            "differs at byte {i}: ours {:?} theirs {:?}",
            &ours[lo..(i + 40).min(ours.len())],
            &theirs[lo..(i + 40).min(theirs.len())]
        );
    }
    assert_eq!(ours.len(), theirs.len(), "same prefix, different lengths");
}

#[test]
#[ignore = "needs ../shared/data/connectivity"]
fn writer_round_trips_all_real_files() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/connectivity");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "json") {
            let text = std::fs::read_to_string(&path).unwrap();
            let vps = matterport::read_connectivity(&path).unwrap();
            assert_same_text(&matterport::format_connectivity(&vps), &text);
            n += 1;
        }
    }
    assert_eq!(n, 90);
}

#[test]
fn upright_pose_follows_the_convention() {
    // Yaw 90 degrees: forward (column 2) is +x, right (column 0) is -y, down (column 1) is -z.
    let pose = Viewpoint::upright_pose([1.0, 2.0, 1.5], std::f64::consts::FRAC_PI_2);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    assert!(close(pose[2], 1.0) && close(pose[6], 0.0) && close(pose[10], 0.0));
    assert!(close(pose[0], 0.0) && close(pose[4], -1.0) && close(pose[8], 0.0));
    assert!(close(pose[1], 0.0) && close(pose[5], 0.0) && close(pose[9], -1.0));
    assert_eq!([pose[3], pose[7], pose[11]], [1.0, 2.0, 1.5]);
}

#[test]
fn heading_between_points() {
    let h = matterport::heading_between([0.0, 0.0, 0.0], [1.0, 0.0, 0.0]);
    assert!(
        (h - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
        "+x is heading 90 degrees"
    );
    let h = matterport::heading_between([0.0, 0.0, 0.0], [0.0, -1.0, 0.0]);
    assert!(
        (h - std::f64::consts::PI).abs() < 1e-12,
        "-y is heading 180 degrees"
    );
}

fn write(dir: &std::path::Path, text: &str) -> std::path::PathBuf {
    let path = dir.join("bad_connectivity.json");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn malformed_files_name_the_file_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let path = write(dir.path(), "[{\"image_id\": \"a\", ");
    let err = matterport::read_connectivity(&path).unwrap_err();
    assert!(matches!(err, Error::Json { .. }), "{err}");
    assert!(err.to_string().contains("bad_connectivity.json"), "{err}");

    let entry = r#"{"image_id":"a","pose":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,1],"included":true,"visible":[false],"unobstructed":[false],"height":1.5}"#;
    let err = matterport::read_connectivity(&write(dir.path(), &format!("[{entry}]"))).unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.contains("bad_connectivity.json") && msg.contains("`pose`") && msg.contains("found 15"),
        "{msg}"
    );

    let entry = r#"{"image_id":"a","pose":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1],"included":true,"visible":[false,true],"unobstructed":[false],"height":1.5}"#;
    let msg = matterport::read_connectivity(&write(dir.path(), &format!("[{entry}]")))
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("`visible`") && msg.contains("expected 1 flags"),
        "{msg}"
    );
}

#[test]
fn unknown_scan_is_an_error_listing_known_ones() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("scans.txt"), "abc\ndef\n").unwrap();
    let err = ScansDir::new(dir.path()).require_scan("xyz").unwrap_err();
    let msg = err.to_string();
    assert!(msg.contains("`xyz`") && msg.contains("abc, def"), "{msg}");
    assert!(ScansDir::new(dir.path()).require_scan("def").is_ok());
}

#[test]
fn numbers_are_written_as_javascript_does() {
    use wayfinder::matterport::js_number;
    assert_eq!(js_number(0.0), "0");
    assert_eq!(js_number(1.0), "1");
    assert_eq!(js_number(-2.79247), "-2.79247");
    assert_eq!(js_number(0.0000403454), "0.0000403454");
    assert_eq!(js_number(-6.76606e-7), "-6.76606e-7");
    assert_eq!(js_number(1.5e21), "1.5e+21");
    assert_eq!(js_number(1.4191402375960298), "1.4191402375960298");
}

#[test]
fn graph_stats_reads_a_real_graph() {
    let path = fixture("gZ6f7yhEvPG_connectivity.json");
    let o = crate::common::wayfinder(&["graph-stats", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let s = &v[0]["shape"];
    assert_eq!(
        (s["scans"].as_u64(), s["viewpoints"].as_u64()),
        (Some(1), Some(8))
    );
    assert_eq!(s["edges"], 14);
    // The longest edge, horizontally, from the file itself.
    let vps = matterport::read_connectivity(&path).unwrap();
    let mut longest = 0.0f64;
    for (i, a) in vps.iter().enumerate() {
        for (j, b) in vps.iter().enumerate() {
            if a.unobstructed[j] && i < j {
                let (p, q) = (a.position(), b.position());
                longest = longest.max((p[0] - q[0]).hypot(p[1] - q[1]));
            }
        }
    }
    assert!((s["edge_length"]["max"].as_f64().unwrap() - longest).abs() < 1e-12);
    let o = crate::common::wayfinder(&["graph-stats", "no/such/folder"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such/folder"));
}

#[test]
#[ignore = "needs ../shared/data/connectivity"]
fn graph_stats_of_the_real_graphs_match_their_readme() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data/connectivity");
    let s = wayfinder::mapper::pipeline::graph_shape(&dir).unwrap();
    // The data's README: 90 scans, 10,567 included viewpoints, 21,468 edges between them; the
    // issue on storeys: 60 scans span more than 2 m of camera height, 5.2% of edges climb 0.5 m.
    assert_eq!((s.scans, s.viewpoints, s.edges), (90, 10_567, 21_468));
    assert_eq!(s.multi_storey_scans, 60);
    assert!(
        (s.climbing_share - 0.052).abs() < 0.0005,
        "{}",
        s.climbing_share
    );
    assert!(
        (s.edge_length.max - 16.80).abs() < 0.005,
        "{}",
        s.edge_length.max
    );
}

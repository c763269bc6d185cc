//! The mapper on a tiny generated house, through the CLI, and its evaluation.

use std::path::Path;

use wayfinder::mapper::eval;
use wayfinder::matterport::{self, ScansDir};

use crate::common::wayfinder;

fn tiny_house(dir: &Path) -> String {
    let o = wayfinder(&[
        "world",
        "--out",
        dir.to_str().unwrap(),
        "--seed",
        "2",
        "--min-rooms",
        "3",
        "--max-rooms",
        "3",
        "--face-size",
        "64",
        "--view-size",
        "96x72",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::read_to_string(dir.join("scans.txt"))
        .unwrap()
        .trim()
        .to_string()
}

fn config(dir: &Path, name: &str, use_objects: bool, use_sift: bool) -> String {
    let path = dir.join(name);
    let json = format!(
        r#"{{"max_distance": 2.25, "use_objects": {use_objects}, "use_sift": {use_sift}, "view_width": 96, "view_height": 72}}"#
    );
    std::fs::write(&path, json).unwrap();
    path.to_str().unwrap().to_string()
}

/// Maps `scan` of the scans folder `dir` with config `cfg` into `out` (and `png`), asserting success.
fn map(dir: &Path, scan: &str, cfg: &str, out: &Path, png: Option<&Path>) {
    let mut args = vec![
        "map",
        "--scans",
        dir.to_str().unwrap(),
        "--scan",
        scan,
        "--config",
        cfg,
        "--out",
        out.to_str().unwrap(),
    ];
    if let Some(p) = png {
        args.extend(["--png", p.to_str().unwrap()]);
    }
    let o = wayfinder(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn distance_rule_alone_links_every_pair_within_2_25_m() {
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_house(dir.path());
    let cfg = config(dir.path(), "distance.json", false, false);
    let out = dir.path().join("pred.json");
    map(dir.path(), &scan, &cfg, &out, None);
    let pred = matterport::read_connectivity(&out).unwrap();
    let truth = ScansDir::new(dir.path()).viewpoints(&scan).unwrap();
    for i in 0..truth.len() {
        for j in 0..truth.len() {
            let (p, q) = (truth[i].position(), truth[j].position());
            let near = i != j && (p[0] - q[0]).hypot(p[1] - q[1]) <= 2.25;
            assert_eq!(pred[i].unobstructed[j], near, "pair {i} {j}");
            assert_eq!(pred[i].pose, truth[i].pose);
        }
    }
}

#[test]
fn thesis_rule_keeps_a_subset_of_the_distance_rule_and_caches_sift() {
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_house(dir.path());
    let full = config(dir.path(), "full.json", true, true);
    let near = config(dir.path(), "near.json", false, false);
    let (a, b) = (dir.path().join("a.json"), dir.path().join("b.json"));
    let png = dir.path().join("map.png");
    for (cfg, out) in [(&full, &a), (&near, &b)] {
        map(dir.path(), &scan, cfg, out, Some(&png));
    }
    let (pa, pb) = (
        matterport::read_connectivity(&a).unwrap(),
        matterport::read_connectivity(&b).unwrap(),
    );
    for (x, y) in pa.iter().zip(&pb) {
        for (&e, &f) in x.unobstructed.iter().zip(&y.unobstructed) {
            assert!(
                !e || f,
                "an edge of the full rule is within the distance rule"
            );
        }
    }
    // One SIFT cache file per viewpoint, and a second run reads it to the same graph.
    let cache = dir.path().join(&scan).join("mapper_cache");
    assert_eq!(std::fs::read_dir(&cache).unwrap().count(), pa.len());
    let c = dir.path().join("c.json");
    map(dir.path(), &scan, &full, &c, None);
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&c).unwrap());
    assert!(image::open(&png).is_ok());
}

#[test]
fn the_truth_scores_perfectly_and_an_empty_graph_scores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_house(dir.path());
    let truth = ScansDir::new(dir.path()).viewpoints(&scan).unwrap();
    let s = eval::evaluate(&truth, &truth, 30, 1);
    assert_eq!(
        (s.precision, s.recall, s.f1, s.connected_pairs_kept),
        (1.0, 1.0, 1.0, 1.0)
    );
    assert_eq!((s.paths, s.paths_found, s.paths_traversable), (30, 30, 30));
    let empty: Vec<_> = truth
        .iter()
        .map(|v| matterport::Viewpoint {
            unobstructed: vec![false; truth.len()],
            ..v.clone()
        })
        .collect();
    let s = eval::evaluate(&empty, &truth, 30, 1);
    assert_eq!(
        (
            s.predicted_edges,
            s.recall,
            s.paths_found,
            s.paths_traversable
        ),
        (0, 0.0, 0, 0)
    );
}

#[test]
fn shortest_path_by_hand() {
    // 0 - 1 - 2 - 3 and a shortcut 0 - 2: the path from 0 to 3 is 0, 2, 3.
    let adj = vec![vec![1, 2], vec![0, 2], vec![1, 0, 3], vec![2]];
    assert_eq!(eval::shortest_path(&adj, 0, 3), Some(vec![0, 2, 3]));
    assert_eq!(eval::shortest_path(&[vec![], vec![]], 0, 1), None);
}

#[test]
fn mapping_a_scan_without_annotations_or_faces_fails_clearly() {
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_house(dir.path());
    let scans = dir.path().to_str().unwrap();
    let out = dir.path().join("p.json");
    std::fs::remove_file(dir.path().join(&scan).join("views_coco.json")).unwrap();
    let o = wayfinder(&[
        "map",
        "--scans",
        scans,
        "--scan",
        &scan,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("views_coco.json"));
    assert!(!out.exists());
}

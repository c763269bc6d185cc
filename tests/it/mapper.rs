//! The mapper on a tiny generated house, through the library's pipeline and the CLI, and its
//! evaluation.

use std::path::Path;

use wayfinder::mapper::MapperConfig;
use wayfinder::mapper::eval;
use wayfinder::mapper::pipeline::{MapRequest, Objects, map_picture, map_scan};
use wayfinder::matterport::{self, ScansDir};
use wayfinder::progress::Silent;
use wayfinder::world::WorldConfig;
use wayfinder::world::generate::generate_world;

use crate::common::wayfinder;

fn tiny_house(dir: &Path) -> String {
    tiny_house_of(dir, WorldConfig::default())
}

/// [`tiny_house`] drawn from other settings than the default's.
fn tiny_house_of(dir: &Path, base: WorldConfig) -> String {
    let config = WorldConfig {
        min_rooms: 3,
        max_rooms: 3,
        face_size: 64,
        view_width: 96,
        view_height: 72,
        ..base
    };
    let houses = generate_world(dir, 2, 1, &config, &Silent).unwrap();
    houses[0].scan.clone()
}

fn config(dir: &Path, name: &str, use_objects: bool, use_sift: bool) -> String {
    let path = dir.join(name);
    let json = format!(
        r#"{{"max_distance": 2.25, "use_objects": {use_objects}, "use_sift": {use_sift}, "view_width": 96, "view_height": 72}}"#
    );
    std::fs::write(&path, json).unwrap();
    path.to_str().unwrap().to_string()
}

/// Maps `scan` of the scans folder `dir` with the rule in the file `cfg` into `out` (and `png`)
/// through the library's pipeline, as `wayfinder map --objects annotations` does.
fn map(dir: &Path, scan: &str, cfg: &str, out: &Path, png: Option<&Path>) {
    let config = MapperConfig::read(Path::new(cfg)).unwrap();
    let request = MapRequest {
        scans: dir,
        scan,
        objects: Objects::Annotations,
        config: &config,
        cache: true,
    };
    let outcome = map_scan(&request, &Silent).unwrap();
    assert_eq!(outcome.graph.len(), outcome.viewpoints.len());
    matterport::write_connectivity(out, &outcome.graph).unwrap();
    if let Some(p) = png {
        let top = wayfinder::mapper::pipeline::top_down(dir, scan, &outcome.viewpoints).unwrap();
        let picture = map_picture(&outcome.graph, &outcome.viewpoints, Some(&top));
        wayfinder::io::write_image(p, &picture).unwrap();
    }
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
fn the_free_floor_rule_drops_the_blocked_pairs_of_the_distance_rule() {
    // The short-edge world's house, whose 24 true edges make the shares telling (the default
    // world's three rooms have 7), mapped by our rule at its 3.5 m.
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_house_of(
        dir.path(),
        crate::common::short_edges(WorldConfig::default()),
    );
    let write = |name: &str, json: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, json).unwrap();
        path.to_str().unwrap().to_string()
    };
    let near = write(
        "near.json",
        r#"{"max_distance": 3.5, "use_objects": false, "use_sift": false}"#,
    );
    // Our rule, and the same with the absolute colour comparison it had before real capture.
    let ours = "configs/mapper_ours_3_5m.json".to_string();
    let mut absolute = MapperConfig {
        max_distance: 3.5,
        ..MapperConfig::ours()
    };
    absolute.floor_compare = wayfinder::mapper::FloorCompare::Absolute;
    let absolute = write("absolute.json", &serde_json::to_string(&absolute).unwrap());
    let (a, b) = (
        dir.path().join("near_map.json"),
        dir.path().join("ours_map.json"),
    );
    let c = dir.path().join("absolute_map.json");
    map(dir.path(), &scan, &near, &a, None);
    map(dir.path(), &scan, &ours, &b, None);
    map(dir.path(), &scan, &absolute, &c, None);
    let truth = ScansDir::new(dir.path()).viewpoints(&scan).unwrap();
    let score =
        |p: &Path| eval::evaluate(&matterport::read_connectivity(p).unwrap(), &truth, 30, 1);
    let (sn, so, sa) = (score(&a), score(&b), score(&c));
    // Each panorama exposed on its own: comparing absolute colours loses most true walks.
    assert!(sa.recall < 0.6, "absolute colours: {sa:?}");
    // Within 3.5 m a quarter of the pairs are blocked (precision 0.75); the floor test drops them
    // and keeps most true ones (here: all 21 kept edges true, 21 of 24 true edges kept, even on
    // 64-pixel faces).
    assert!(sn.precision < 0.8, "distance alone: {sn:?}");
    assert!(so.precision > 0.95 && so.recall > 0.8, "ours: {so:?}");
    assert_eq!(so.connected_pairs_kept, 1.0);
    assert_eq!(so.paths_traversable, so.paths);
    // One floor map per viewpoint is cached, and SIFT only for the viewpoints of the joins' near
    // ties (`join_sift_window`: the rule has no SIFT condition), not for every viewpoint.
    let cache = dir.path().join(&scan).join("mapper_cache");
    let count = |ext: &str| {
        std::fs::read_dir(&cache)
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .path()
                    .extension()
                    .is_some_and(|x| x == ext)
            })
            .count()
    };
    let (floors, sifts) = (count("floor"), count("sift"));
    assert_eq!(floors, truth.len());
    assert!(sifts < truth.len(), "SIFT of {sifts} viewpoints");
    assert_eq!(std::fs::read_dir(&cache).unwrap().count(), floors + sifts);
    // `floor-pair` on the first true edge: a verdict and a picture.
    let (i, j) = (0..truth.len())
        .flat_map(|i| (0..truth.len()).map(move |j| (i, j)))
        .find(|&(i, j)| truth[i].unobstructed[j])
        .unwrap();
    let png = dir.path().join("pair.png");
    let o = wayfinder(&[
        "floor-pair",
        "--scans",
        dir.path().to_str().unwrap(),
        "--scan",
        &scan,
        &i.to_string(),
        &truth[j].image_id,
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        text.contains("% differ (pass") || text.contains("% differ (fail"),
        "{text}"
    );
    // Our rule compares colours photometrically: the pair's transfer is reported either way.
    assert!(
        text.contains("from the pair's (limit 0.4)") || text.contains("no pair's transfer"),
        "{text}"
    );
    assert!(image::open(&png).is_ok());
    // An unknown viewpoint is named.
    let o = wayfinder(&[
        "floor-pair",
        "--scans",
        dir.path().to_str().unwrap(),
        "--scan",
        &scan,
        "0",
        "nowhere",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("nowhere"));
}

#[test]
fn a_bad_mapper_setting_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_house(dir.path());
    let cfg = dir.path().join("bad.json");
    std::fs::write(&cfg, r#"{"use_floor": true, "floor_cell": 0}"#).unwrap();
    let out = dir.path().join("p.json");
    let o = wayfinder(&[
        "map",
        "--scans",
        dir.path().to_str().unwrap(),
        "--scan",
        &scan,
        "--config",
        cfg.to_str().unwrap(),
        "--objects",
        "annotations",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("floor_cell") && err.contains("bad.json"),
        "{err}"
    );
    assert!(!out.exists());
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
        "--objects",
        "annotations",
        "--config",
        "configs/mapper.json",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("views_coco.json"));
    assert!(!out.exists());
}

#[test]
fn the_detector_object_source_writes_and_reuses_its_detections() {
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_house(dir.path());
    let cfg = config(dir.path(), "objects.json", true, false);
    let det = crate::detector::tiny_detector_folder(&dir.path().join("detector"));
    let model = crate::detector::tiny_maskrcnn();
    let out = dir.path().join("map.json");
    let map_with = |det: &Path, score: &str| {
        wayfinder(&[
            "map",
            "--scans",
            dir.path().to_str().unwrap(),
            "--scan",
            &scan,
            "--config",
            &cfg,
            "--objects",
            "detector",
            "--detector",
            det.to_str().unwrap(),
            "--score",
            score,
            "--out",
            out.to_str().unwrap(),
        ])
    };
    // A configuration that does not match the weights, and a folder without a detector: named.
    let wrong = dir.path().join("wrong");
    std::fs::create_dir_all(&wrong).unwrap();
    let mut other = model.clone();
    other.fpn_out_channels = 8;
    std::fs::write(
        wrong.join("config.json"),
        serde_json::to_string(&other).unwrap(),
    )
    .unwrap();
    std::fs::copy(
        det.join("model.safetensors"),
        wrong.join("model.safetensors"),
    )
    .unwrap();
    let o = map_with(&wrong, "0");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("model.safetensors"));
    let o = map_with(&dir.path().join("nothing"), "0");
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("config.json"));
    assert!(!out.exists());
    let run = |score: &str| {
        let o = map_with(&det, score);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    run("0");
    let file = dir.path().join(&scan).join("views_detected.json");
    let read =
        || -> serde_json::Value { serde_json::from_slice(&std::fs::read(&file).unwrap()).unwrap() };
    let first = read();
    let viewpoints = ScansDir::new(dir.path()).viewpoints(&scan).unwrap();
    let included = viewpoints.iter().filter(|v| v.included).count();
    let images = first["images"].as_array().unwrap();
    assert_eq!(images.len(), 8 * included);
    assert_eq!(images[0]["width"], 96);
    let anns = first["annotations"].as_array().unwrap();
    assert!(!anns.is_empty(), "score 0 keeps the detector's boxes");
    for a in anns {
        // Classes outside the thesis's 43 get ids 1000 + label.
        let id = a["category_id"].as_u64().unwrap();
        assert!((1001..=1004).contains(&id), "{a}");
        assert!(a["score"].as_f64().unwrap() >= 0.0);
        assert!(a["image_id"].as_u64().unwrap() as usize <= images.len());
    }
    assert_eq!(first["categories"][2]["name"], "c");
    assert!(matterport::read_connectivity(&out).is_ok());
    // The same detector and scan: the file is reused as it is.
    let stamp = std::fs::metadata(&file).unwrap().modified().unwrap();
    run("0");
    assert_eq!(std::fs::metadata(&file).unwrap().modified().unwrap(), stamp);
    // Another threshold: detected again, and only the confident objects stay.
    run("0.5");
    let second = read();
    assert_ne!(second["info"]["key"], first["info"]["key"]);
    let kept = second["annotations"].as_array().unwrap();
    assert!(kept.len() < anns.len());
    assert!(kept.iter().all(|a| a["score"].as_f64().unwrap() >= 0.5));
}

#[test]
fn a_skybox_face_cut_short_is_an_error_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    // Faces large enough that a third of one ends inside its picture rows, not its headers.
    let config = WorldConfig {
        min_rooms: 2,
        max_rooms: 2,
        face_size: 256,
        views: false,
        ..WorldConfig::default()
    };
    let scan = generate_world(dir.path(), 3, 1, &config, &Silent).unwrap()[0]
        .scan
        .clone();
    let faces = dir.path().join(&scan).join("matterport_skybox_images");
    let mut names: Vec<_> = std::fs::read_dir(&faces)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    let face = &names[3];
    let bytes = std::fs::read(face).unwrap();
    std::fs::write(face, &bytes[..bytes.len() / 3]).unwrap();
    let out = dir.path().join("map.json");
    let o = wayfinder(&[
        "map",
        "--scans",
        dir.path().to_str().unwrap(),
        "--scan",
        &scan,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!o.status.success(), "a cut face mapped");
    let err = String::from_utf8_lossy(&o.stderr);
    let name = face.file_name().unwrap().to_str().unwrap();
    assert!(err.contains(name) && err.contains("cut short"), "{err}");
    assert!(!out.exists());
}

/// A camera's skybox and viewpoint.
type Camera = (wayfinder::views::Skybox, matterport::Viewpoint);

/// A camera of `house` at floor position `p` on a floor at height `floor` (its panorama rendered
/// at 128 pixels a face, developed as the viewpoint `id`'s would be).
fn camera(
    house: &wayfinder::world::House,
    id: &str,
    p: [f32; 2],
    floor: f32,
) -> (wayfinder::views::Skybox, matterport::Viewpoint) {
    camera_at(house, id, p, floor, 128)
}

/// [`camera`] with skybox faces of `face` pixels.
fn camera_at(
    house: &wayfinder::world::House,
    id: &str,
    p: [f32; 2],
    floor: f32,
    face: u32,
) -> (wayfinder::views::Skybox, matterport::Viewpoint) {
    let position = [p[0] as f64, p[1] as f64, floor as f64 + 1.5];
    let v = matterport::Viewpoint {
        image_id: id.into(),
        pose: matterport::Viewpoint::upright_pose(position, 0.7),
        included: true,
        visible: Vec::new(),
        unobstructed: Vec::new(),
        height: 1.5,
    };
    let rendered = house.render_viewpoint(&v, face);
    let sky = wayfinder::views::Skybox::new(rendered.color, Path::new(id)).unwrap();
    (sky, v)
}

#[test]
fn the_stairs_test_passes_a_walk_up_the_flight_and_fails_one_over_its_balustrade() {
    let config = WorldConfig {
        storeys: 2,
        ..crate::common::tiny_world()
    };
    let ours = MapperConfig::ours();
    let settings = ours.floor();
    let mut up = 0;
    let mut over = 0;
    for seed in 0..3 {
        let house = wayfinder::world::House::generate(seed, 0, &config);
        let stair = &house.stairs[0];
        let stops = stair.viewpoints();
        // Up the flight: from its foot to the first stop on it, and on to the second.
        let (foot, first) = (
            camera(&house, "foot", stops[0].0, stops[0].1),
            camera(&house, "first", stops[1].0, stops[1].1),
        );
        let second = camera(&house, "second", stops[2].0, stops[2].1);
        for (a, b) in [(&foot, &first), (&first, &second)] {
            let w = wayfinder::mapper::floor::test_sloped_walk(&a.0, &a.1, &b.0, &b.1, &settings);
            if w.clear(ours.stairs_max_mismatch, ours.stairs_max_run) {
                up += 1;
            }
        }
        // From the floor beside the flight's open side, over the balustrade, up to the first stop.
        let across = if stair.axis == 0 { 1 } else { 0 };
        let side = -stair.wall_side;
        let mut beside = stops[1].0;
        beside[across] += side * 1.3;
        let floor = camera(&house, "beside", beside, stair.z0);
        let w = wayfinder::mapper::floor::test_sloped_walk(
            &floor.0, &floor.1, &first.0, &first.1, &settings,
        );
        if !w.clear(ours.stairs_max_mismatch, ours.stairs_max_run) {
            over += 1;
        }
    }
    assert!(up >= 5, "{up} of 6 walks up the flight clear");
    assert_eq!(over, 3, "every walk over the balustrade fails");
}

#[test]
fn a_walk_from_the_floor_before_a_flight_onto_its_first_stop_is_judged_along_floor_then_flight() {
    // From the foot viewpoint (0.55 m before the first riser, on the floor) to the first stop on
    // the flight (0.3 of its run up): the walk goes over the floor and then up the treads. The
    // straight ramp between the two floors floats above the floor and cuts through the steps;
    // the floor-then-flight surface (`stairs_flight_slope`) lies on them. Walked the other way
    // (down from the stop), the flight is at the walk's start. The houses are the short-edge
    // world's, where the case was found.
    let config = crate::common::short_edges(WorldConfig {
        storeys: 2,
        ..WorldConfig::default()
    });
    let ours = MapperConfig::ours();
    assert!(ours.stairs_flight_slope > 0.0);
    let ramp = MapperConfig {
        stairs_flight_slope: 0.0,
        ..ours.clone()
    };
    let (mut lower, mut ramp_failed) = (0, 0);
    for seed in 0..3 {
        let house = wayfinder::world::House::generate(seed, 0, &config);
        let stops = house.stairs[0].viewpoints();
        let face = config.face_size;
        let foot = camera_at(&house, "foot", stops[0].0, stops[0].1, face);
        let first = camera_at(&house, "first", stops[1].0, stops[1].1, face);
        let test = |c: &MapperConfig, a: &Camera, b: &Camera| {
            wayfinder::mapper::floor::test_sloped_walk(&a.0, &a.1, &b.0, &b.1, &c.floor())
        };
        for (name, a, b) in [("up", &foot, &first), ("down", &first, &foot)] {
            let (flight, straight) = (test(&ours, a, b), test(&ramp, a, b));
            assert!(
                ours.stairs_clear(&flight),
                "seed {seed}, {name}: {:.3} differ (the ramp: {:.3})",
                flight.mismatch(),
                straight.mismatch()
            );
            lower += (flight.mismatch() < straight.mismatch()) as usize;
            ramp_failed += !ours.stairs_clear(&straight) as usize;
        }
    }
    assert!(
        lower >= 4,
        "the flight's surface was less mismatched on {lower} of 6 walks"
    );
    assert!(
        ramp_failed >= 1,
        "the ramp failed none of the walks the flight's surface clears"
    );
}

#[test]
fn a_walk_over_the_stairwell_railing_is_stood_across_and_one_down_the_flight_is_not() {
    // A two-storey house (seed 0) whose stairwell railing has plain faces: from the upper floor
    // 2.4 m out from the flight's centre line and 0.7 m back towards its foot, over the railing,
    // down to the second stop on the flight, both cameras see alike at the walk's points (the
    // railing's faces, the floor the walk dips through), so the surface comparison passes it; but
    // they see alike at every height above those points too: something stands across the walk.
    // Down the flight from its head they see through those heights to different things. The
    // house is the short-edge world's, where the case was found.
    let config = crate::common::short_edges(WorldConfig {
        storeys: 2,
        ..WorldConfig::default()
    });
    let ours = MapperConfig::ours();
    let settings = ours.floor();
    let house = wayfinder::world::House::generate(0, 0, &config);
    let stair = &house.stairs[0];
    let stops = stair.viewpoints();
    let face = config.face_size;
    let second = camera_at(&house, "second", stops[2].0, stops[2].1, face);
    let head = camera_at(&house, "head", stops[3].0, stops[3].1, face);
    let across = if stair.axis == 0 { 1 } else { 0 };
    let mut beside = stops[2].0;
    beside[across] += -stair.wall_side * 2.4;
    beside[stair.axis] += 0.7 * (stops[1].0[stair.axis] - stops[2].0[stair.axis]).signum();
    let upper = camera_at(&house, "beside", beside, stair.z0 + stair.rise, face);
    let test = |a: &(wayfinder::views::Skybox, matterport::Viewpoint),
                b: &(wayfinder::views::Skybox, matterport::Viewpoint)| {
        wayfinder::mapper::floor::test_sloped_walk(&a.0, &a.1, &b.0, &b.1, &settings)
    };
    let (down, over) = (test(&head, &second), test(&upper, &second));
    assert!(
        over.clear(ours.stairs_max_mismatch, ours.stairs_max_run),
        "over the railing: the surfaces differ ({:.2}), so this house no longer tests the case",
        over.mismatch()
    );
    assert!(
        over.longest_standing() >= ours.stairs_max_standing,
        "over the railing, only {} points in a row stood across",
        over.longest_standing()
    );
    assert!(!ours.stairs_clear(&over));
    assert!(
        down.longest_standing() < ours.stairs_max_standing,
        "down the flight, {} points in a row stood across",
        down.longest_standing()
    );
}

#[test]
fn a_mapped_two_storey_house_is_one_component_through_its_stairs_never_through_a_floor() {
    // Our rule maps a small two-storey house from its pictures alone: one component, and every
    // predicted edge between different floors climbs at most stairs_max_climb to or from a stop on
    // the flight (never storey to storey), at least one of them there.
    let dir = tempfile::tempdir().unwrap();
    let config = WorldConfig {
        storeys: 2,
        face_size: 128,
        ..crate::common::tiny_world()
    };
    let ours = MapperConfig::ours();
    for seed in [0, 1] {
        let out = dir.path().join(seed.to_string());
        let scan = generate_world(&out, seed, 1, &config, &Silent).unwrap()[0]
            .scan
            .clone();
        let outcome = map_scan(
            &MapRequest {
                scans: &out,
                scan: &scan,
                objects: Objects::Unused,
                config: &ours,
                cache: false,
            },
            &Silent,
        )
        .unwrap();
        let (pred, vps) = (&outcome.graph, &outcome.viewpoints);
        let adjacency: Vec<Vec<bool>> = pred.iter().map(|v| v.unobstructed.clone()).collect();
        assert!(
            wayfinder::world::nav::components(&adjacency)
                .iter()
                .all(|&c| c == 0),
            "seed {seed}: the map is in pieces"
        );
        let floor = |i: usize| vps[i].position()[2] - vps[i].height;
        // A storey's floor holds at least three viewpoints; a stop on the flight is alone at its height.
        let on_flight = |i: usize| {
            (0..vps.len())
                .filter(|&j| (floor(j) - floor(i)).abs() < 0.01)
                .count()
                < 3
        };
        let mut climbs = 0;
        for (i, v) in pred.iter().enumerate() {
            for j in i + 1..vps.len() {
                let climb = (floor(i) - floor(j)).abs();
                if !v.unobstructed[j] || climb <= ours.floor_max_step {
                    continue;
                }
                climbs += 1;
                assert!(
                    climb <= ours.stairs_max_climb && (on_flight(i) || on_flight(j)),
                    "seed {seed}: an edge from floor {:.2} to {:.2}",
                    floor(i),
                    floor(j)
                );
            }
        }
        assert!(climbs > 0, "seed {seed}: no edge climbs");
    }
}

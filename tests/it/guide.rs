//! The guide end to end through the CLI and through the library on a tiny house with a tiny
//! instruction model, and its errors.

use std::path::Path;

use wayfinder::guide::eval::{EvalScan, EvalSummary, evaluate};
use wayfinder::guide::{self, EdgeWeight, Query};
use wayfinder::matterport::{self, ScansDir};
use wayfinder::nmt::translate::Translator;
use wayfinder::progress::Silent;

use crate::common::wayfinder;
use crate::seq2seq::{run_ok, tiny_r2r};

/// A tiny house (annotations, views) and a one-epoch instruction model trained on the R2R excerpt.
fn setup(dir: &Path) -> (String, String) {
    run_ok(&[
        "world",
        "--out",
        dir.to_str().unwrap(),
        "--seed",
        "4",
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
    let (r2r, config) = tiny_r2r(dir, 1);
    let model = dir.join("nmt");
    crate::seq2seq::train_nmt(&config, &r2r, &model, &[]);
    (scan, model.to_str().unwrap().to_string())
}

#[test]
fn guide_writes_a_path_keywords_an_instruction_and_a_route_picture() {
    let dir = tempfile::tempdir().unwrap();
    let (scan, model) = setup(dir.path());
    let scans = dir.path().to_str().unwrap();
    let truth = matterport::read_connectivity(
        &dir.path()
            .join(format!("connectivity/{scan}_connectivity.json")),
    )
    .unwrap();
    // The two ends of the longest shortest path of the true graph.
    let n = truth.len();
    let adj: Vec<Vec<usize>> = truth
        .iter()
        .map(|v| (0..n).filter(|&j| v.unobstructed[j]).collect())
        .collect();
    let bfs = |a: usize, b: usize| wayfinder::graph::bfs_path(&adj, a, b);
    let (from, to) = (0..n)
        .flat_map(|a| (0..n).map(move |b| (a, b)))
        .max_by_key(|&(a, b)| bfs(a, b).map_or(0, |p| p.len()))
        .unwrap();
    let png = dir.path().join("route.png");
    let out = run_ok(&[
        "guide",
        "--scans",
        scans,
        "--scan",
        &scan,
        "--from",
        &truth[from].image_id,
        "--to",
        &truth[to].image_id,
        "--nmt",
        &model,
        "--json",
        "--png",
        png.to_str().unwrap(),
        "--seed",
        "3",
    ]);
    let g: serde_json::Value = serde_json::from_str(&out).unwrap();
    let path: Vec<&str> = g["path"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    assert_eq!(path.first(), Some(&truth[from].image_id.as_str()));
    assert_eq!(path.last(), Some(&truth[to].image_id.as_str()));
    let index = |id: &str| truth.iter().position(|v| v.image_id == id).unwrap();
    for w in path.windows(2) {
        assert!(
            truth[index(w[0])].unobstructed[index(w[1])],
            "every step is an edge"
        );
    }
    // Hops: as short as the breadth-first path.
    assert_eq!(path.len(), bfs(from, to).unwrap().len());
    let keywords = g["keywords"].as_array().unwrap();
    assert_eq!(keywords.len(), path.len());
    let phrase = g["phrase"].as_str().unwrap();
    for k in keywords.iter().filter(|k| !k.is_null()) {
        let name = k["object"]["name"].as_str().unwrap();
        assert!(phrase.contains(name), "{name} in {phrase}");
        assert!(["ahead", "left", "right", "behind"].contains(&k["direction"].as_str().unwrap()));
        assert!(k["view"].as_u64().unwrap() < 8);
    }
    assert!(!g["instruction"].as_str().unwrap().is_empty());
    assert_eq!(g["r2r"]["path"].as_array().unwrap().len(), path.len());
    assert_eq!(g["r2r"]["instructions"][0], g["instruction"]);
    assert!(image::open(&png).is_ok());
    // The same seed gives the same answer.
    let again = run_ok(&[
        "guide",
        "--scans",
        scans,
        "--scan",
        &scan,
        "--from",
        &truth[from].image_id,
        "--to",
        &truth[to].image_id,
        "--nmt",
        &model,
        "--json",
        "--seed",
        "3",
    ]);
    assert_eq!(out, again);

    // The library answers the same query as the command line.
    let translator = Translator::load(
        Path::new(&model),
        &wayfinder::device::DeviceChoice::default().device().unwrap(),
    )
    .unwrap();
    let (objects, spec) = guide::load_objects(dir.path(), &scan, None).unwrap();
    let q = Query {
        scan: &scan,
        viewpoints: &truth,
        objects: &objects,
        from,
        to,
        weight: EdgeWeight::Hops,
        keyword_score: guide::KEYWORD_SCORE,
        spec,
        seed: 3,
    };
    let answer = guide::answer(&q, &translator).unwrap();
    assert_eq!(
        serde_json::to_string_pretty(&answer).unwrap(),
        out.trim_end()
    );
    // The goal is as many hops away as the breadth-first path has edges.
    assert_eq!(
        guide::hops_from(&truth, from)[to],
        Some(bfs(from, to).unwrap().len() - 1)
    );

    // Bad queries.
    let fail = |args: &[&str], needle: &str| {
        let o = wayfinder(args);
        assert!(!o.status.success(), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{needle}: {err}");
    };
    let a = truth[from].image_id.as_str();
    fail(
        &[
            "guide", "--scans", scans, "--scan", &scan, "--from", "nope", "--to", a, "--nmt",
            &model,
        ],
        "unknown viewpoint `nope`",
    );
    fail(
        &[
            "guide", "--scans", scans, "--scan", &scan, "--from", a, "--to", a, "--nmt", &model,
        ],
        "same viewpoint",
    );
    let bad = dir.path().join("bad_graph.json");
    std::fs::write(&bad, "[{").unwrap();
    fail(
        &[
            "guide",
            "--scans",
            scans,
            "--scan",
            &scan,
            "--map",
            bad.to_str().unwrap(),
            "--from",
            a,
            "--to",
            a,
            "--nmt",
            &model,
        ],
        "bad_graph.json",
    );
    // A map without edges: no path.
    let empty: Vec<matterport::Viewpoint> = truth
        .iter()
        .map(|v| matterport::Viewpoint {
            unobstructed: vec![false; n],
            ..v.clone()
        })
        .collect();
    let empty_path = dir.path().join("empty.json");
    matterport::write_connectivity(&empty_path, &empty).unwrap();
    fail(
        &[
            "guide",
            "--scans",
            scans,
            "--scan",
            &scan,
            "--map",
            empty_path.to_str().unwrap(),
            "--from",
            a,
            "--to",
            &truth[to].image_id,
            "--nmt",
            &model,
        ],
        "no path",
    );

    // eval-guide measures the instructions and the latency.
    let eval_guide: &[&str] = &["eval-guide", "--scans", scans, "--nmt", &model];
    fail(
        &[eval_guide, &["--keyword-score", "1.5"]].concat(),
        "`--keyword-score` must be a score between 0 and 1, not 1.5",
    );
    let report = run_ok(&[eval_guide, &["--pairs", "5"]].concat());
    assert!(
        report.contains("name only objects visible") && report.contains("latency"),
        "{report}"
    );
    // The library's evaluation answers as many of the same pairs.
    let scans_dir = ScansDir::new(dir.path());
    let loaded = [EvalScan::load(&scans_dir, &scan, None, None).unwrap()];
    let run = evaluate(&loaded, 5, 0, guide::KEYWORD_SCORE, &translator, &Silent);
    let summary = EvalSummary::of(&run);
    assert_eq!(
        report.split(' ').next().unwrap().parse::<usize>().unwrap(),
        summary.queries,
        "{report}"
    );
    assert_eq!(summary.traversable, summary.queries);
    // On the scan's own graph, given as a map, every route walks true edges.
    let own = format!("{scans}/connectivity/{{scan}}_connectivity.json");
    let report = run_ok(&[eval_guide, &["--pairs", "5", "--map", &own]].concat());
    let answered: usize = report.split(' ').next().unwrap().parse().unwrap();
    assert!(
        report.contains(&format!(
            "{answered}/{answered} routes walk only true edges"
        )),
        "{report}"
    );
    // A map without edges answers nothing; keywords from detections need the detections file.
    fail(
        &[eval_guide, &["--map", empty_path.to_str().unwrap()]].concat(),
        "no query could be answered",
    );
    fail(
        &[eval_guide, &["--objects", "detector"]].concat(),
        "views_detected.json",
    );
}

#[test]
fn demo_runs_the_whole_chain_on_a_tiny_house() {
    let dir = tempfile::tempdir().unwrap();
    let (_, model) = setup(&dir.path().join("model_house"));
    // The short-edge world's house (configs/world_short_edges.json), whose routes' keywords the
    // tiny model's vocabulary holds.
    let world = dir.path().join("world.json");
    std::fs::write(
        &world,
        r#"{"min_rooms": 3, "max_rooms": 3, "face_size": 64, "view_width": 96, "view_height": 72,
            "max_edge": 3.5, "spacing": 2.25, "max_climb": null}"#,
    )
    .unwrap();
    let mapper = dir.path().join("mapper.json");
    std::fs::write(
        &mapper,
        r#"{"max_distance": 2.25, "use_objects": true, "use_sift": false, "view_width": 96, "view_height": 72}"#,
    )
    .unwrap();
    let demo = |out: &Path, objects: &[&str]| {
        let common = [
            "demo",
            "--out",
            out.to_str().unwrap(),
            "--world-config",
            world.to_str().unwrap(),
            "--map-config",
            mapper.to_str().unwrap(),
            "--nmt",
            &model,
            "--seed",
            "5",
        ];
        run_ok(&[&common[..], objects].concat())
    };
    let out = dir.path().join("demo");
    let stdout = demo(&out, &["--objects", "annotations"]);
    assert!(stdout.contains("instruction:"), "{stdout}");
    let scan = std::fs::read_to_string(out.join("scans.txt"))
        .unwrap()
        .trim()
        .to_string();
    for f in [
        format!("{scan}_map.json"),
        format!("{scan}_route_1.png"),
        format!("{scan}_route_1.json"),
    ] {
        assert!(out.join(&f).exists(), "{f}");
    }
    // A rule without the object condition and detected objects: only the views the route's
    // keywords read are detected, one per viewpoint of the path, into their own file.
    let det = crate::detector::tiny_detector_folder(&dir.path().join("detector"));
    std::fs::write(
        &mapper,
        r#"{"max_distance": 2.25, "use_objects": false, "use_sift": false, "view_width": 96, "view_height": 72}"#,
    )
    .unwrap();
    let out = dir.path().join("demo_detected");
    let stdout = demo(
        &out,
        &[
            "--objects",
            "detector",
            "--detector",
            det.to_str().unwrap(),
            "--score",
            "0",
        ],
    );
    assert!(
        stdout.contains("objects along the routes detected"),
        "{stdout}"
    );
    assert!(!out.join(&scan).join("views_detected.json").exists());
    let read = |f: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(f).unwrap()).unwrap()
    };
    let route = read(&out.join(format!("{scan}_route_1.json")));
    let path: Vec<&str> = route["path"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap())
        .collect();
    let detected = read(&out.join(&scan).join("views_detected_routes.json"));
    let images = detected["images"].as_array().unwrap();
    let mut seen: Vec<&str> = images
        .iter()
        .map(|i| i["viewpoint"].as_str().unwrap())
        .collect();
    seen.sort_unstable();
    let mut want = path.clone();
    want.sort_unstable();
    assert_eq!(seen, want);
    // Each keyword came from a detected view.
    for k in route["keywords"].as_array().unwrap() {
        if k.is_null() {
            continue;
        }
        let name = format!(
            "{}_{}.jpg",
            k["viewpoint"].as_str().unwrap(),
            k["view"].as_u64().unwrap()
        );
        assert!(
            images.iter().any(|i| i["file_name"] == name.as_str()),
            "{name}"
        );
    }
}

#[test]
fn a_route_up_the_stairs_says_stairs_up_and_back_down_says_stairs_down() {
    let dir = tempfile::tempdir().unwrap();
    let config = wayfinder::world::WorldConfig {
        storeys: 2,
        ..crate::common::tiny_world()
    };
    let scan = wayfinder::world::generate::generate_world(dir.path(), 5, 1, &config, &Silent)
        .unwrap()[0]
        .scan
        .clone();
    let truth = matterport::read_connectivity(
        &dir.path()
            .join(format!("connectivity/{scan}_connectivity.json")),
    )
    .unwrap();
    let (objects, spec) = guide::load_objects(dir.path(), &scan, None).unwrap();
    let floor = |i: usize| truth[i].position()[2] - truth[i].height;
    let ground = (0..truth.len()).find(|&i| floor(i) < 0.1).unwrap();
    let upstairs = (0..truth.len()).rev().find(|&i| floor(i) > 2.5).unwrap();
    let phrase = |from, to| {
        let q = Query {
            scan: &scan,
            viewpoints: &truth,
            objects: &objects,
            from,
            to,
            weight: EdgeWeight::Hops,
            keyword_score: guide::KEYWORD_SCORE,
            spec,
            seed: 0,
        };
        let g = guide::plan(&q).unwrap();
        // The steps on the stairs name no object: the phrase says `stairs` for them.
        let path: Vec<usize> = g
            .path
            .iter()
            .map(|id| truth.iter().position(|v| &v.image_id == id).unwrap())
            .collect();
        for (k, w) in path.windows(2).enumerate() {
            if (floor(w[1]) - floor(w[0])).abs() > guide::STAIRS_STEP {
                assert!(
                    g.keywords[k].is_none(),
                    "step {k} climbs and names {:?}",
                    g.keywords[k]
                );
            }
        }
        g.phrase
    };
    let (up, down) = (phrase(ground, upstairs), phrase(upstairs, ground));
    assert!(
        up.contains("stairs up") && !up.contains("stairs down"),
        "{up}"
    );
    assert!(
        down.contains("stairs down") && !down.contains("stairs up"),
        "{down}"
    );
    // On one floor, no stairs are named.
    let level = (0..truth.len())
        .rev()
        .find(|&i| i != ground && floor(i) < 0.1)
        .unwrap();
    let flat = phrase(ground, level);
    assert!(
        !flat.contains("stairs up") && !flat.contains("stairs down"),
        "{flat}"
    );
}

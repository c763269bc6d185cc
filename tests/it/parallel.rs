//! Work over several processes: data-parallel training under `mpirun` (built with `--features
//! mpi`; `.ci/run` installs Open MPI and runs these on loopback), and what a build without MPI
//! says when a launcher starts it; batch work split into the shards of a job array.

use std::path::Path;

use crate::common::{strs, wayfinder};

/// A launcher's variables without the `mpi` feature: a clear error, not N copies of the job.
#[cfg(not(feature = "mpi"))]
#[test]
fn a_build_without_mpi_started_by_a_launcher_says_how_to_build_it() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wayfinder"))
        .env("OMPI_COMM_WORLD_SIZE", "2")
        .arg("info")
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--features mpi") && err.contains("OMPI_COMM_WORLD_SIZE"),
        "{err}"
    );
    // One process of a one-process job runs as usual.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_wayfinder"))
        .env("OMPI_COMM_WORLD_SIZE", "1")
        .arg("info")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A world of three tiny houses in `dir`; their scan ids.
fn houses(dir: &Path) -> Vec<String> {
    let config = wayfinder::world::WorldConfig {
        min_rooms: 3,
        max_rooms: 3,
        face_size: 64,
        view_width: 96,
        view_height: 72,
        ..wayfinder::world::WorldConfig::default()
    };
    let houses = wayfinder::world::generate::generate_world(
        dir,
        5,
        3,
        &config,
        &wayfinder::progress::Silent,
    )
    .unwrap();
    houses.into_iter().map(|h| h.scan).collect()
}

/// `map --all` of `scans` with the floor rule alone (no objects, no SIFT: quick) into `out`,
/// with `extra` arguments, from `runner` (one process, a shard, or mpirun).
fn map_all_args(scans: &Path, out: &Path, rule: &Path) -> Vec<String> {
    [
        "map",
        "--all",
        "--scans",
        scans.to_str().unwrap(),
        "--objects",
        "annotations",
        "--config",
        rule.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec()
}

fn floor_rule(dir: &Path) -> std::path::PathBuf {
    let rule = dir.join("floor_rule.json");
    std::fs::write(
        &rule,
        r#"{"max_distance": 2.25, "use_objects": false, "use_sift": false, "view_width": 96, "view_height": 72}"#,
    )
    .unwrap();
    rule
}

/// Every file under `dir` with its bytes, by relative path.
fn contents(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (
                p.file_name().unwrap().to_string_lossy().to_string(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    out.sort();
    out
}

fn ok(out: std::process::Output) -> String {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

fn run(args: &[String]) -> String {
    ok(wayfinder(&strs(args)))
}

fn with(args: &[String], extra: &[&str]) -> Vec<String> {
    let mut a = args.to_vec();
    a.extend(extra.iter().map(|s| s.to_string()));
    a
}

#[test]
fn a_job_array_of_map_all_writes_what_one_process_writes() {
    let dir = tempfile::tempdir().unwrap();
    let scans = houses(dir.path());
    let rule = floor_rule(dir.path());
    let one = dir.path().join("one");
    let printed = run(&map_all_args(dir.path(), &one, &rule));
    assert!(printed.contains("3 scans mapped"), "{printed}");
    let files: Vec<String> = contents(&one).into_iter().map(|(n, _)| n).collect();
    let mut expected: Vec<String> = scans
        .iter()
        .map(|s| format!("{s}_connectivity.json"))
        .collect();
    expected.sort();
    assert_eq!(files, expected, "one connectivity file per scan");
    let sharded = dir.path().join("sharded");
    let a = run(&with(
        &map_all_args(dir.path(), &sharded, &rule),
        &["--shard", "0/2"],
    ));
    let b = run(&with(
        &map_all_args(dir.path(), &sharded, &rule),
        &["--shard", "1/2"],
    ));
    assert!(a.contains("shard 0/2: 1 scans mapped"), "{a}");
    assert!(b.contains("shard 1/2: 2 scans mapped"), "{b}");
    assert!(
        contents(&one) == contents(&sharded),
        "the shards' maps are one process's"
    );
    // A shard past the last, and --shard without --all, are refused.
    let bad = wayfinder(&[
        "map", "--all", "--scans", "x", "--out", "y", "--shard", "2/2",
    ]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("K/N"));
}

/// A tiny instruction model trained for one epoch on a tiny R2R in `dir`, and the arguments of
/// `eval-nmt` scoring it on val_seen (`--json`).
fn tiny_model_and_eval(dir: &Path) -> Vec<String> {
    let (r2r, config) = crate::seq2seq::tiny_r2r(dir, 1);
    let model = dir.join("nmt");
    crate::seq2seq::train_nmt(&config, &r2r, &model, &[]);
    let tagger = crate::seq2seq::tagger();
    let (r2r, model) = (r2r.to_str().unwrap(), model.to_str().unwrap());
    [
        "eval-nmt", "--model", model, "--r2r", r2r, "--tagger", &tagger, "--split", "val_seen",
        "--json",
    ]
    .map(String::from)
    .to_vec()
}

#[test]
fn a_job_array_of_eval_nmt_and_eval_detector_merges_to_one_process_scores() {
    let dir = tempfile::tempdir().unwrap();
    let eval_args = tiny_model_and_eval(dir.path());
    // Each run also writes what its decodings chose among (`--nbest`).
    let eval = |out: &Path| {
        let nbest = out.with_extension("nbest.json");
        with(
            &eval_args,
            &[
                "--out",
                out.to_str().unwrap(),
                "--nbest",
                nbest.to_str().unwrap(),
            ],
        )
    };
    let one = dir.path().join("one.json");
    let whole = run(&eval(&one));
    let merged = dir.path().join("merged.json");
    let first = run(&with(&eval(&merged), &["--shard", "1/3"]));
    assert!(first.contains("shard 1/3 done"), "{first}");
    assert!(
        !merged.exists(),
        "nothing merged before the set is complete"
    );
    run(&with(&eval(&merged), &["--shard", "0/3"]));
    let last = run(&with(&eval(&merged), &["--shard", "2/3"]));
    assert_eq!(last, whole, "the last shard prints one process's scores");
    assert!(std::fs::read(&one).unwrap() == std::fs::read(&merged).unwrap());
    let nbest = |p: &Path| std::fs::read(p.with_extension("nbest.json")).unwrap();
    assert!(
        nbest(&one) == nbest(&merged),
        "the shards' hypotheses are one process's"
    );
    // A shard decoded without --nbest leaves the merged file short: an error naming it.
    let mixed = dir.path().join("mixed.json");
    let plain = with(&eval_args, &["--out", mixed.to_str().unwrap()]);
    run(&with(&plain, &["--shard", "0/2"]));
    let err = crate::common::fails(&with(&eval(&mixed), &["--shard", "1/2"]));
    assert!(
        err.contains("--nbest") && err.contains("every shard"),
        "{err}"
    );
    assert!(
        !dir.path().join("merged.json.parts").exists(),
        "the parts are removed"
    );
    let no_out = wayfinder(&["eval-nmt", "--r2r", "x", "--shard", "0/2"]);
    assert!(String::from_utf8_lossy(&no_out.stderr).contains("--shard needs --out"));

    // The detector's COCO scores, from two shards.
    let scans = houses(&dir.path().join("world"));
    // The shipped demo detector (its classes are the world's).
    let det = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/detector");
    let scan = dir.path().join("world").join(&scans[0]);
    let eval = |out: &Path| -> Vec<String> {
        [
            "eval-detector",
            "--config",
            det.join("config.json").to_str().unwrap(),
            "--weights",
            det.join("model.bpk").to_str().unwrap(),
            "--coco",
            scan.join("views_coco.json").to_str().unwrap(),
            "--images",
            scan.join("views").to_str().unwrap(),
            "--limit",
            "5",
            "--json",
            "--out",
            out.to_str().unwrap(),
        ]
        .map(String::from)
        .to_vec()
    };
    let whole = run(&eval(&dir.path().join("d1.json")));
    let merged = dir.path().join("d2.json");
    run(&with(&eval(&merged), &["--shard", "0/2"]));
    let last = run(&with(&eval(&merged), &["--shard", "1/2"]));
    assert_eq!(last, whole);
    let v: serde_json::Value = serde_json::from_str(&whole).unwrap();
    assert_eq!(v["images"], 5);
}

#[cfg(feature = "mpi")]
mod data_parallel {
    use std::path::Path;

    use crate::common::strs;
    use crate::seq2seq::{run_ok, tiny_r2r};

    /// `mpirun -np <ranks> wayfinder --threads 1 <args>` over loopback TCP.
    fn mpirun(ranks: usize, args: &[&str]) -> String {
        let out = std::process::Command::new("mpirun")
            .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
            .args(["--oversubscribe", "--mca", "btl", "self,tcp"])
            .args([
                "--mca",
                "btl_tcp_if_include",
                "lo",
                "-np",
                &ranks.to_string(),
            ])
            .arg(env!("CARGO_BIN_EXE_wayfinder"))
            .args(["--threads", "1"])
            .args(args)
            .output()
            .expect("mpirun (Open MPI) is installed");
        assert!(
            out.status.success(),
            "mpirun -np {ranks} {args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8(out.stdout).unwrap()
    }

    /// metrics.csv's numbers, row by row, without the wall-clock seconds (the last column).
    fn metrics(run: &Path) -> Vec<Vec<f64>> {
        std::fs::read_to_string(run.join("metrics.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| {
                let (values, _seconds) = l.rsplit_once(',').unwrap();
                values.split(',').map(|v| v.parse().unwrap()).collect()
            })
            .collect()
    }

    fn assert_close(a: &[Vec<f64>], b: &[Vec<f64>], what: &str) {
        assert_eq!(a.len(), b.len(), "{what}: rows");
        for (ra, rb) in a.iter().zip(b) {
            for (x, y) in ra.iter().zip(rb) {
                let rel = (x - y).abs() / x.abs().max(y.abs()).max(1e-12);
                assert!(rel <= 1e-4, "{what}: {ra:?} vs {rb:?}");
            }
        }
    }

    /// The tensors of a run's `model.safetensors`, by name.
    fn tensors(run: &Path) -> Vec<(String, Vec<f32>)> {
        let bytes = std::fs::read(run.join("model.safetensors")).unwrap();
        let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut out: Vec<(String, Vec<f32>)> = st
            .tensors()
            .into_iter()
            .map(|(name, view)| {
                let values = view
                    .data()
                    .chunks_exact(4)
                    .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                    .collect();
                (name, values)
            })
            .collect();
        out.sort_by(|a, b| a.0.cmp(&b.0));
        assert!(!out.is_empty());
        out
    }

    /// The files of a run folder, sorted (seconds-free: names only).
    fn files(run: &Path) -> Vec<String> {
        let mut names: Vec<String> = walk(run)
            .into_iter()
            .map(|p| p.strip_prefix(run).unwrap().display().to_string())
            .collect();
        names.sort();
        names
    }

    fn walk(dir: &Path) -> Vec<std::path::PathBuf> {
        std::fs::read_dir(dir)
            .unwrap()
            .flat_map(|e| {
                let p = e.unwrap().path();
                if p.is_dir() { walk(&p) } else { vec![p] }
            })
            .collect()
    }

    #[test]
    fn data_parallel_train_nmt_logs_one_process_losses_and_resumes_under_mpirun() {
        let dir = tempfile::tempdir().unwrap();
        let (r2r, config) = tiny_r2r(dir.path(), 3);
        let args = |out: &Path| crate::seq2seq::train_nmt_args(&config, &r2r, out);
        let with = |out: &Path, extra: &[&str]| {
            let mut a = args(out);
            a.extend(extra.iter().map(|s| s.to_string()));
            a
        };
        let one = dir.path().join("one");
        let mut single = vec!["--threads".to_string(), "1".into()];
        single.extend(args(&one));
        run_ok(&strs(&single));
        let two = dir.path().join("two");
        let printed = mpirun(2, &strs(&args(&two)));
        assert_eq!(
            printed.matches("train-nmt: epoch 3 of 3").count(),
            1,
            "the root alone reports: {printed}"
        );
        // Batch 4 over 2 ranks: the same losses, perplexities and BLEU as one process.
        assert_close(&metrics(&one), &metrics(&two), "2 ranks vs 1 process");
        assert_eq!(
            files(&one),
            files(&two),
            "one checkpoint set, as one process writes"
        );
        // Stopped after two epochs and resumed, under mpirun: the same curve.
        let parts = dir.path().join("parts");
        mpirun(2, &strs(&with(&parts, &["--stop-after", "2"])));
        assert_eq!(metrics(&parts).len(), 2);
        mpirun(2, &strs(&with(&parts, &["--resume"])));
        assert_close(&metrics(&two), &metrics(&parts), "resumed under mpirun");
        // (The files' bytes may differ: Burn writes their metadata map in any order.)
        assert!(
            tensors(&two) == tensors(&parts),
            "resumed to the same weights"
        );
        for ((name, a), (_, b)) in tensors(&one).iter().zip(&tensors(&two)) {
            let scale = a.iter().map(|v| v.abs()).fold(1e-6, f32::max);
            let diff = a
                .iter()
                .zip(b)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0, f32::max);
            assert!(
                diff <= 1e-5 * scale,
                "{name}: 2 ranks differ from 1 process by {diff}"
            );
        }
    }

    #[test]
    fn data_parallel_train_detector_logs_one_process_losses_with_batch_statistics() {
        let dir = tempfile::tempdir().unwrap();
        let (cfg, coco, images) = crate::detector::cli_training::setup(dir.path(), 4);
        let args =
            |out: &Path| crate::detector::cli_training::train_args(&cfg, &coco, &images, out);
        let one = dir.path().join("one");
        let mut single = vec!["--threads".to_string(), "1".into()];
        single.extend(args(&one));
        run_ok(&strs(&single));
        let two = dir.path().join("two");
        mpirun(2, &strs(&args(&two)));
        // Batch 2 over 2 ranks, one image each: every step's five loss terms as one process's.
        let (a, b) = (metrics(&one), metrics(&two));
        assert_eq!(a.len(), 4, "four steps logged");
        assert_close(&a, &b, "2 ranks vs 1 process");
        assert_eq!(files(&one), files(&two), "one checkpoint set");
        // The weights and batch norm's running statistics end as one process's.
        let params = |p: &Path| {
            let cfg = wayfinder::detector::MaskRcnnConfig::load(&p.join("config.json")).unwrap();
            let m = wayfinder::detector::training::load_bpk(
                &cfg,
                &p.join("model.bpk"),
                &burn::tensor::Device::flex(),
            )
            .unwrap();
            let v = |t: burn::Tensor<1>| t.into_data().try_into_vec_as::<f32>().unwrap();
            let bn = &m.backbone.body.layer2[0].bn1;
            let [mean, var] = bn.running_stats();
            vec![v(mean), v(var), v(bn.weight.val())]
        };
        let (pa, pb) = (params(&one), params(&two));
        for (x, y) in pa.iter().zip(&pb) {
            let scale = x.iter().map(|v| v.abs()).fold(1e-6, f32::max);
            let diff = x
                .iter()
                .zip(y)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(diff <= 1e-4 * scale, "{diff} of {scale}: {x:?} vs {y:?}");
        }
        assert!(pa[0].iter().any(|&m| m != 0.0), "the running mean moved");
    }

    #[test]
    fn data_parallel_sharded_map_all_and_eval_nmt_under_mpirun_equal_one_process() {
        let dir = tempfile::tempdir().unwrap();
        super::houses(dir.path());
        let rule = super::floor_rule(dir.path());
        let one = dir.path().join("one");
        super::run(&super::map_all_args(dir.path(), &one, &rule));
        let two = dir.path().join("two");
        let printed = mpirun(2, &strs(&super::map_all_args(dir.path(), &two, &rule)));
        assert!(
            printed.contains("3 scans mapped"),
            "the root's total: {printed}"
        );
        assert!(
            super::contents(&one) == super::contents(&two),
            "ranks' maps are one process's"
        );

        let eval = super::tiny_model_and_eval(dir.path());
        let eval = strs(&eval);
        assert_eq!(mpirun(2, &eval), run_ok(&eval), "one line, from the root");
        // --shard is for job arrays, not for mpirun's ranks.
        let mut sharded = eval.to_vec();
        sharded.extend(["--out", "x.json", "--shard", "0/2"]);
        let out = std::process::Command::new("mpirun")
            .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
            .args(["--oversubscribe", "-np", "2"])
            .arg(env!("CARGO_BIN_EXE_wayfinder"))
            .args(&sharded)
            .output()
            .unwrap();
        assert!(!out.status.success());
        assert!(String::from_utf8_lossy(&out.stderr).contains("job arrays"));
    }
}

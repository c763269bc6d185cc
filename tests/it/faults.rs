//! Faults: training runs killed (SIGKILL) at every point of a checkpoint's writing, and from
//! outside at moments nobody chose, resume to what a run left alone writes; a full disk or a folder
//! that cannot be written is an error naming the path that leaves the earlier outputs as they were.

use std::collections::BTreeMap;
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use burn::tensor::Device;
use wayfinder::detector::MaskRcnnConfig;
use wayfinder::detector::training::load_bpk;
use wayfinder::run_dir::{KILL_AT, KILL_POINTS, save_weights};

use crate::common::{strs, wayfinder};
use crate::seq2seq::{run_ok, tiny_r2r};

/// Every file under `dir` (hidden ones too) by its path inside `dir`, with its bytes.
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    fn walk(root: &Path, dir: &Path, out: &mut BTreeMap<PathBuf, Vec<u8>>) {
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            if path.is_dir() {
                walk(root, &path, out);
            } else {
                let rel = path.strip_prefix(root).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&path).unwrap());
            }
        }
    }
    let mut out = BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// The tensors of a safetensors file by name, with their bytes (its header's order varies from
/// one writing to the next).
fn tensors_of(path: &Path) -> BTreeMap<String, Vec<u8>> {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    st.names()
        .into_iter()
        .map(|n| (n.to_string(), st.tensor(n).unwrap().data().to_vec()))
        .collect()
}

/// The hidden entries of `dir` (a checkpoint being staged, a file not yet renamed into place).
fn hidden(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect()
}

/// `metrics.csv` of a run without its last column (wall-clock seconds).
fn rows(run: &Path) -> Vec<String> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

/// SIGKILL's number on Linux.
const SIGKILL: i32 = 9;

fn was_killed(out: &Output) -> bool {
    out.status.signal() == Some(SIGKILL)
}

/// `wayfinder args --resume`, killed by its own hand at the `hit`-th time it reaches `point`.
fn killed_at(args: &[String], point: &str, hit: usize) -> Output {
    assert!(KILL_POINTS.contains(&point), "{point}");
    Command::new(env!("CARGO_BIN_EXE_wayfinder"))
        .args(args)
        .arg("--resume")
        .env(KILL_AT, format!("{point}:{hit}"))
        .output()
        .unwrap()
}

/// `wayfinder args --resume`, killed from outside after `ms` milliseconds (when still running).
fn killed_after(args: &[String], ms: u64) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_wayfinder"))
        .args(args)
        .arg("--resume")
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(ms));
    let _ = child.kill();
    child.wait().unwrap();
}

/// `args` run through `kills` (each a point and which hit of it, counted within that run; every
/// one must be reached), each run resuming what the one before left, then killed from outside after
/// each of `delays_ms`.
fn kill_again_and_again(args: &[String], kills: &[(&str, usize)], delays_ms: &[u64]) {
    for &(point, hit) in kills {
        let o = killed_at(args, point, hit);
        assert!(
            was_killed(&o),
            "{point}:{hit} was not reached: {:?} {}",
            o.status,
            String::from_utf8_lossy(&o.stderr)
        );
    }
    for &ms in delays_ms {
        killed_after(args, ms);
    }
}

/// `args --resume` run to the end; no hidden leftovers remain in `out`.
fn resume_to_the_end(args: &[String], out: &Path) {
    let mut all = args.to_vec();
    all.push("--resume".into());
    run_ok(&strs(&all));
    assert_eq!(hidden(out), Vec::<String>::new(), "leftovers in {out:?}");
}

/// A run with files limited to 8 KiB fails naming `names`'s file and leaves `out` as it was.
fn full_disk_changes_nothing(args: &[String], out: &Path, names: &str) {
    let before = snapshot(out);
    let mut all = args.to_vec();
    all.push("--resume".into());
    let o = with_file_limit(&all, 8);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains(names) && err.contains("too large"), "{err}");
    assert!(snapshot(out) == before, "a failed run changed {out:?}");
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

/// `wayfinder args` with files limited to `kib` KiB (SIGXFSZ ignored, so a write past it fails
/// with "File too large", as on a full disk).
fn with_file_limit(args: &[String], kib: u64) -> Output {
    Command::new("bash")
        .arg("-c")
        .arg(format!(r#"trap "" XFSZ; ulimit -f {kib}; exec "$0" "$@""#))
        .arg(env!("CARGO_BIN_EXE_wayfinder"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn train_detector_killed_anywhere_resumes_to_the_run_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, coco, images) = crate::detector::cli_training::setup(dir.path(), 8);
    // A log window (3 steps) that a checkpoint (every 2) cuts in two.
    let mut run: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&cfg).unwrap()).unwrap();
    run["train"]["log_every"] = 3.into();
    std::fs::write(&cfg, serde_json::to_vec(&run).unwrap()).unwrap();
    let args = |out: &Path| crate::detector::cli_training::train_args(&cfg, &coco, &images, out);
    let whole = dir.path().join("whole");
    run_ok(&strs(&args(&whole)));
    let killed = dir.path().join("killed");
    let a = args(&killed);
    // Checkpoints at steps 2, 4, 6, 8; each point in order, the run resuming after each.
    kill_again_and_again(
        &a,
        &[
            ("step", 1),
            // The model to use, staged.
            ("weights-staged", 1),
            // The checkpoint's model, staged.
            ("weights-staged", 2),
            ("checkpoint-model", 1),
            ("checkpoint-staged", 1),
            ("outputs-committed", 1),
            ("checkpoint-committed", 1),
            // From checkpoint 2: step 3, within the log window the checkpoint cut.
            ("step", 1),
        ],
        &[],
    );
    // Then the disk fills up: the model of the next checkpoint cannot be written.
    full_disk_changes_nothing(&a, &killed, "model.bpk");
    // From checkpoint 2: step 6's checkpoint prunes checkpoint 2; then at moments nobody chose.
    kill_again_and_again(&a, &[("prune", 1)], &[150, 400]);
    resume_to_the_end(&a, &killed);
    assert_eq!(
        rows(&whole).len(),
        4,
        "header and the rows of steps 3, 6, 8"
    );
    assert_eq!(rows(&whole), rows(&killed), "same losses, killed or not");
    // The same weights, tensor by tensor (a burnpack file also holds the parameters' random ids,
    // and safetensors' header order varies).
    let cfg_model = MaskRcnnConfig::load(&whole.join("config.json")).unwrap();
    let tensors = |run: &Path| -> BTreeMap<String, Vec<u8>> {
        let model = load_bpk(&cfg_model, &run.join("model.bpk"), &Device::flex()).unwrap();
        let path = run.join("compare.safetensors");
        save_weights(&model, &path).unwrap();
        tensors_of(&path)
    };
    let (a, b) = (tensors(&whole), tensors(&killed));
    assert!(a.len() > 100, "{} tensors", a.len());
    assert!(a == b, "the same model");
    let mut checkpoints: Vec<String> = std::fs::read_dir(&killed)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("checkpoint-"))
        .collect();
    checkpoints.sort();
    assert_eq!(checkpoints, ["checkpoint-000006", "checkpoint-000008"]);
}

#[test]
fn train_nmt_killed_anywhere_resumes_to_the_run_left_alone() {
    let dir = tempfile::tempdir().unwrap();
    let (r2r, config) = tiny_r2r(dir.path(), 5);
    let args = |out: &Path| crate::seq2seq::train_nmt_args(&config, &r2r, out);
    let whole = dir.path().join("whole");
    run_ok(&strs(&args(&whole)));
    let killed = dir.path().join("killed");
    let a = args(&killed);
    // A checkpoint per epoch, 3 steps an epoch (9 pairs, batch 4).
    kill_again_and_again(
        &a,
        &[
            ("step", 2),
            // Epoch 1's best model is staged, not yet renamed into place.
            ("weights-staged", 1),
            ("checkpoint-model", 1),
            ("checkpoint-staged", 1),
            ("outputs-committed", 1),
            ("checkpoint-committed", 1),
            // From epoch 1: within epoch 2.
            ("step", 2),
        ],
        &[],
    );
    full_disk_changes_nothing(&a, &killed, "killed");
    // From epoch 1: epoch 3's checkpoint prunes epoch 1's; then at moments nobody chose.
    kill_again_and_again(&a, &[("prune", 1)], &[150, 400]);
    resume_to_the_end(&a, &killed);
    assert_eq!(rows(&whole).len(), 6, "header and five epochs");
    assert_eq!(rows(&whole), rows(&killed), "same curve, killed or not");
    assert!(
        tensors_of(&whole.join("model.safetensors"))
            == tensors_of(&killed.join("model.safetensors")),
        "the same best model"
    );
    for f in ["vocab.json", "config.json"] {
        assert_eq!(
            std::fs::read(whole.join(f)).unwrap(),
            std::fs::read(killed.join(f)).unwrap(),
            "{f}"
        );
    }
}

#[test]
fn map_on_a_full_disk_or_into_a_file_is_an_error_that_changes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scans = dir.path().join("scans");
    run_ok(&[
        "world",
        "--out",
        &s(&scans),
        "--seed",
        "5",
        "--min-rooms",
        "3",
        "--max-rooms",
        "3",
        "--face-size",
        "48",
        "--view-size",
        "64x48",
    ]);
    let scan = std::fs::read_to_string(scans.join("scans.txt"))
        .unwrap()
        .trim()
        .to_string();
    let out = dir.path().join("out");
    let args: Vec<String> = [
        "map",
        "--scans",
        &s(&scans),
        "--scan",
        &scan,
        "--objects",
        "annotations",
        "--out",
        &s(&out.join("graph.json")),
        "--png",
        &s(&out.join("map.png")),
    ]
    .map(String::from)
    .to_vec();
    run_ok(&strs(&args));
    let (outputs, world) = (snapshot(&out), snapshot(&scans));
    let o = with_file_limit(&args, 1);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(err.contains("too large") && err.contains(&s(&out)), "{err}");
    assert!(snapshot(&out) == outputs, "the earlier map was changed");
    assert!(snapshot(&scans) == world, "the world was changed");
    // A folder without write permission (root writes anyway: then this part checks nothing).
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o555)).unwrap();
    let probe = out.join("probe");
    if std::fs::write(&probe, "x").is_ok() {
        std::fs::remove_file(&probe).unwrap();
    } else {
        let o = wayfinder(&strs(&args));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(
            err.contains("ermission denied") && err.contains(&s(&out)),
            "{err}"
        );
        assert!(snapshot(&out) == outputs, "the earlier map was changed");
    }
    std::fs::set_permissions(&out, std::fs::Permissions::from_mode(0o755)).unwrap();
    // A world that does not fit leaves no half-written scan.
    let new_world = dir.path().join("new_world");
    let o = with_file_limit(
        &[
            "world",
            "--out",
            &s(&new_world),
            "--seed",
            "5",
            "--face-size",
            "48",
        ]
        .map(String::from),
        1,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("too large"), "{err}");
    // The error names the file as it would have been, not its hidden staging path.
    let named = err.split(&format!("{}/", new_world.display())).nth(1);
    assert!(named.is_some_and(|rest| !rest.contains(".tmp")), "{err}");
    assert!(snapshot(&new_world).is_empty(), "a half-written world");
    // A folder that is a file.
    let mut into_file = args.clone();
    let file = out.join("graph.json");
    let pos = into_file.iter().position(|a| a == "--out").unwrap();
    into_file[pos + 1] = s(&file.join("graph.json"));
    let o = wayfinder(&strs(&into_file));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains(&s(&file)), "{err}");
    assert!(snapshot(&out) == outputs, "the earlier map was changed");
}

//! The binary end to end: commands, outputs and errors.

use std::path::Path;
use std::process::Output;

use crate::common::wayfinder;

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Writes a tiny world into `dir` through the CLI and returns its scan id.
fn tiny_world(dir: &Path) -> String {
    let out = dir.to_str().unwrap();
    let o = wayfinder(&[
        "world",
        "--out",
        out,
        "--seed",
        "4",
        "--min-rooms",
        "2",
        "--max-rooms",
        "3",
        "--face-size",
        "32",
        "--view-size",
        "40x30",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read_to_string(dir.join("scans.txt"))
        .unwrap()
        .trim()
        .to_string()
}

fn first_viewpoint(dir: &Path, scan: &str) -> String {
    let vps = wayfinder::matterport::ScansDir::new(dir)
        .viewpoints(scan)
        .unwrap();
    vps[0].image_id.clone()
}

#[test]
fn world_then_views() {
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_world(dir.path());
    assert_eq!(scan.len(), 11);
    let vp = first_viewpoint(dir.path(), &scan);
    let views = dir.path().join("cut");
    let o = wayfinder(&[
        "views",
        "--scans",
        dir.path().to_str().unwrap(),
        "--scan",
        &scan,
        "--viewpoint",
        &vp,
        "--out",
        views.to_str().unwrap(),
        "--width",
        "32",
        "--height",
        "24",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    for i in 0..8 {
        let img = image::open(views.join(format!("{vp}_{i}.jpg"))).unwrap();
        assert_eq!((img.width(), img.height()), (32, 24));
    }
    assert_eq!(
        std::fs::read_dir(&views).unwrap().count(),
        8,
        "only the views, no staging left"
    );
}

#[test]
fn bad_inputs_fail_with_clear_errors_and_write_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let scan = tiny_world(dir.path());
    let scans = dir.path().to_str().unwrap();
    let out = dir.path().join("out");
    let out_s = out.to_str().unwrap();

    let o = wayfinder(&["views", "--scans", scans, "--scan", "nope", "--out", out_s]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("unknown scan `nope`"), "{}", stderr(&o));

    let o = wayfinder(&[
        "views",
        "--scans",
        scans,
        "--scan",
        &scan,
        "--viewpoint",
        "feed",
        "--out",
        out_s,
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("unknown viewpoint `feed`"),
        "{}",
        stderr(&o)
    );

    // A missing face: the error names the file, and --out gets nothing.
    let vps = wayfinder::matterport::ScansDir::new(dir.path())
        .viewpoints(&scan)
        .unwrap();
    let last = &vps[vps.len() - 1].image_id;
    let face = wayfinder::matterport::ScansDir::new(dir.path()).skybox_path(&scan, last, 2);
    std::fs::remove_file(&face).unwrap();
    let o = wayfinder(&["views", "--scans", scans, "--scan", &scan, "--out", out_s]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains(&format!("{last}_skybox2_sami.jpg")),
        "{}",
        stderr(&o)
    );
    assert!(!out.exists() || std::fs::read_dir(&out).unwrap().count() == 0);

    // A corrupt face: named too, and still nothing in --out.
    std::fs::write(&face, b"garbage").unwrap();
    let o = wayfinder(&["views", "--scans", scans, "--scan", &scan, "--out", out_s]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("cannot decode"), "{}", stderr(&o));
    assert!(!out.exists() || std::fs::read_dir(&out).unwrap().count() == 0);

    // A connectivity file that is not JSON.
    let conn = wayfinder::matterport::ScansDir::new(dir.path()).connectivity_path(&scan);
    std::fs::write(&conn, b"[{").unwrap();
    let o = wayfinder(&["views", "--scans", scans, "--scan", &scan, "--out", out_s]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("_connectivity.json") && e.contains("invalid JSON"),
        "{e}"
    );
}

#[test]
fn info_checks_the_flex_device_and_rejects_missing_ndarray_and_cuda() {
    let o = wayfinder(&["info"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("device flex: ok (2x2 matmul sum 134)"));
    // The main thread computes as one of the pool's threads (no hand-off to a lone worker).
    let o = wayfinder(&["--threads", "1", "info"]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("threads: 1, the main thread one of them"),
        "{out}"
    );
    if !cfg!(feature = "ndarray") {
        let o = wayfinder(&["--device", "ndarray", "info"]);
        assert!(!o.status.success());
        assert!(stderr(&o).contains("ndarray"), "{}", stderr(&o));
    }
    // Without the feature, or on a machine without an NVIDIA driver, `cuda` is a short error.
    let o = wayfinder(&["--device", "cuda", "info"]);
    if !o.status.success() {
        let e = stderr(&o);
        assert!(
            e.contains("device `cuda`") && !e.contains("panicked"),
            "{e}"
        );
        if !cfg!(feature = "cuda") {
            assert!(e.contains("--features cuda"), "{e}");
        }
    }
}

#[test]
#[ignore = "needs a Vulkan driver (CI installs lavapipe): run with --ignored"]
fn info_runs_on_wgpu() {
    let o = wayfinder(&["--device", "wgpu", "info"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("device wgpu: ok"));
}

#[test]
fn bad_world_settings_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let o = wayfinder(&[
        "world",
        "--out",
        dir.path().to_str().unwrap(),
        "--houses",
        "0",
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("--houses"), "{}", stderr(&o));
    let cfg = dir.path().join("bad.json");
    std::fs::write(&cfg, b"{\"face_size\": \"big\"}").unwrap();
    let o = wayfinder(&[
        "world",
        "--out",
        dir.path().to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("bad.json"), "{}", stderr(&o));
    let o = wayfinder(&[
        "world",
        "--out",
        dir.path().to_str().unwrap(),
        "--spacing",
        "0.1",
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("spacing must be in 0.5..=10"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn shipped_defaults_are_found_from_any_folder() {
    // Outside the checkout: the shipped instruction model is found as `demo` finds it.
    let dir = tempfile::tempdir().unwrap();
    let o = crate::common::wayfinder_in(dir.path(), &["translate", "door ahead"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.split_whitespace().count() >= 3, "{text}");
    // A folder named by the user that exists nowhere is still an error naming it.
    let o = crate::common::wayfinder_in(
        dir.path(),
        &["translate", "--model", "no/such/model", "door ahead"],
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("no/such/model"), "{}", stderr(&o));
}

#[test]
fn an_error_is_its_message_without_a_backtrace_even_when_one_is_asked_for() {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_wayfinder"))
        .args([
            "map",
            "--scans",
            "/nonexistent",
            "--scan",
            "x",
            "--out",
            "g.json",
        ])
        .env("RUST_BACKTRACE", "1")
        .output()
        .unwrap();
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| !l.contains("XDG_RUNTIME_DIR"))
        .collect();
    assert_eq!(
        lines,
        ["Error: /nonexistent: missing scans.txt or a connectivity/ folder"]
    );
}

#[test]
fn output_into_a_pipe_closed_early_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let graph = crate::common::fixture("gZ6f7yhEvPG_connectivity.json");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_wayfinder"))
        .args(["graph-stats", graph.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The reader goes away before the first line is written (`wayfinder ... | head -0`).
    drop(child.stdout.take());
    let o = child.wait_with_output().unwrap();
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{err}");
    // Ended by SIGPIPE, as `cat` or `grep` are.
    assert_eq!(o.status.signal(), Some(13), "{:?} {err}", o.status);
}

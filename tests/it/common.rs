//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};

use wayfinder::world::WorldConfig;

/// A fixture file under `tests/fixtures/`.
pub fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(name)
}

/// A generator configuration small enough for tests: tiny faces and views.
pub fn tiny_world() -> WorldConfig {
    WorldConfig {
        min_rooms: 3,
        max_rooms: 4,
        face_size: 48,
        view_width: 64,
        view_height: 48,
        min_area: 4,
        ..WorldConfig::default()
    }
}

/// The house generator's settings of the short-edge world, the default until 2026-12-25
/// (`configs/world_short_edges.json`: edges up to 3.5 m, viewpoints 2.25 m apart, no climb
/// limit): the tests whose houses were chosen to show a case draw them so.
pub fn short_edges(config: WorldConfig) -> WorldConfig {
    WorldConfig {
        max_edge: 3.5,
        spacing: 2.25,
        max_climb: None,
        ..config
    }
}

/// Owned arguments as the `&str`s [`wayfinder`] takes.
pub fn strs(args: &[String]) -> Vec<&str> {
    args.iter().map(String::as_str).collect()
}

/// Runs the `wayfinder` binary with `args`.
pub fn wayfinder(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_wayfinder"))
        .args(args)
        .output()
        .expect("runs")
}

/// Runs the `wayfinder` binary with owned `args`, which must fail; its standard error.
pub fn fails(args: &[String]) -> String {
    let out = wayfinder(&strs(args));
    assert!(!out.status.success(), "{args:?} succeeded");
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// Runs the `wayfinder` binary with `args` from the folder `dir` (outside the checkout).
pub fn wayfinder_in(dir: &Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_wayfinder"))
        .current_dir(dir)
        .args(args)
        .output()
        .expect("runs")
}

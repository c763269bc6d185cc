//! Matterport3D's on-disk layout and conventions, as the Matterport3D Simulator and R2R use them.
//!
//! A scans folder holds `scans.txt` (one scan id a line), `connectivity/{scan}_connectivity.json`
//! (the navigation graph) and `{scan}/matterport_skybox_images/{viewpoint}_skybox{0..5}_sami.jpg`.
//! Real downloads and the synthetic world (`crate::world`) share this layout, so every stage reads
//! only what a real scan has.
//!
//! Conventions (after Matterport3DSimulator `NavGraph.cpp`/`MatterSim.cpp`): world z up, metres; a
//! pose is a row-major camera-to-world 4x4 whose rotation columns are the camera's right, down and
//! forward axes for a camera facing skybox face 3. Heading 0 looks along +y and grows turning right
//! (towards +x); elevation grows upwards.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::error::{Error, IoContext, Result};

/// Number of skybox faces per viewpoint.
pub const SKYBOX_FACES: usize = 6;

/// One viewpoint (panorama) of a connectivity file.
#[derive(Clone, Debug, PartialEq)]
pub struct Viewpoint {
    /// 32-hex id, also the skybox file prefix.
    pub image_id: String,
    /// Row-major camera-to-world 4x4 matrix.
    pub pose: [f64; 16],
    /// False when the simulator excludes this viewpoint.
    pub included: bool,
    /// Other viewpoints in line of sight, one flag per entry of the file.
    pub visible: Vec<bool>,
    /// Navigable transitions, one flag per entry of the file (symmetric).
    pub unobstructed: Vec<bool>,
    /// Estimated camera height above the floor (m).
    pub height: f64,
}

impl Viewpoint {
    /// The camera centre (x, y, z) in world metres.
    pub fn position(&self) -> [f64; 3] {
        [self.pose[3], self.pose[7], self.pose[11]]
    }

    /// The 3x3 camera-to-world rotation, `r[i][j]` = row i, column j.
    pub fn rotation(&self) -> [[f64; 3]; 3] {
        let p = &self.pose;
        [[p[0], p[1], p[2]], [p[4], p[5], p[6]], [p[8], p[9], p[10]]]
    }

    /// The pose of an upright camera at `position` whose forward axis (skybox face 3) has heading `yaw`.
    pub fn upright_pose(position: [f64; 3], yaw: f64) -> [f64; 16] {
        let (s, c) = yaw.sin_cos();
        // Columns: right = (cos, -sin, 0), down = (0, 0, -1), forward = (sin, cos, 0).
        [
            c,
            0.0,
            s,
            position[0], //
            -s,
            0.0,
            c,
            position[1], //
            0.0,
            -1.0,
            0.0,
            position[2], //
            0.0,
            0.0,
            0.0,
            1.0,
        ]
    }
}

/// A viewpoint as stored, before validation.
#[derive(Deserialize)]
struct RawViewpoint {
    image_id: String,
    pose: Vec<f64>,
    included: bool,
    visible: Vec<bool>,
    unobstructed: Vec<bool>,
    height: f64,
}

/// Reads and validates a connectivity file.
pub fn read_connectivity(path: &Path) -> Result<Vec<Viewpoint>> {
    let raw: Vec<RawViewpoint> = crate::io::read_json(path)?;
    let n = raw.len();
    raw.into_iter()
        .enumerate()
        .map(|(i, r)| {
            let at = |key: &str, problem: String| {
                Error::format(
                    path,
                    format!("entry {i} (`{}`), key `{key}`: {problem}", r.image_id),
                )
            };
            let pose: [f64; 16] = r.pose.as_slice().try_into().map_err(|_| {
                at(
                    "pose",
                    format!("expected 16 numbers, found {}", r.pose.len()),
                )
            })?;
            if pose.iter().any(|v| !v.is_finite()) {
                return Err(at("pose", "not finite".into()));
            }
            for (key, flags) in [("visible", &r.visible), ("unobstructed", &r.unobstructed)] {
                if flags.len() != n {
                    return Err(at(
                        key,
                        format!("expected {n} flags, found {}", flags.len()),
                    ));
                }
            }
            if r.image_id.is_empty() {
                return Err(at("image_id", "empty".into()));
            }
            Ok(Viewpoint {
                image_id: r.image_id.clone(),
                pose,
                included: r.included,
                visible: r.visible,
                unobstructed: r.unobstructed,
                height: r.height,
            })
        })
        .collect()
}

/// A number as JavaScript's `Number.prototype.toString` writes it (the simulator's files were written
/// that way): the shortest digits that read back exactly, in fixed notation for decimal exponents
/// -6..=20 and as `d.ddde-7` / `d.ddde+21` beyond.
pub fn js_number(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let sci = format!("{v:e}");
    let exp: i32 = sci
        .rsplit_once('e')
        .and_then(|(_, e)| e.parse().ok())
        .unwrap_or(0);
    if (-6..=20).contains(&exp) {
        format!("{v}")
    } else if exp > 0 {
        sci.replacen('e', "e+", 1)
    } else {
        sci
    }
}

/// Formats viewpoints exactly as the Matterport3D Simulator's files are written (compact JSON,
/// numbers as [`js_number`] writes them), so a real file round-trips byte for byte.
pub fn format_connectivity(viewpoints: &[Viewpoint]) -> String {
    fn flags(out: &mut String, v: &[bool]) {
        for (i, f) in v.iter().enumerate() {
            out.push_str(if i > 0 { "," } else { "" });
            out.push_str(if *f { "true" } else { "false" });
        }
    }
    let mut out = String::from("[");
    for (i, v) in viewpoints.iter().enumerate() {
        if i > 0 {
            out.push(',');
        }
        write!(out, "{{\"image_id\":\"{}\",\"pose\":[", v.image_id).unwrap();
        for (j, p) in v.pose.iter().enumerate() {
            write!(out, "{}{}", if j > 0 { "," } else { "" }, js_number(*p)).unwrap();
        }
        write!(out, "],\"included\":{},\"visible\":[", v.included).unwrap();
        flags(&mut out, &v.visible);
        out.push_str("],\"unobstructed\":[");
        flags(&mut out, &v.unobstructed);
        write!(out, "],\"height\":{}}}", js_number(v.height)).unwrap();
    }
    out.push(']');
    out
}

/// Writes a connectivity file atomically.
pub fn write_connectivity(path: &Path, viewpoints: &[Viewpoint]) -> Result<()> {
    crate::io::write_atomic(path, format_connectivity(viewpoints).as_bytes())
}

/// The world direction for a heading and an elevation (radians): `(sin h cos e, cos h cos e, sin e)`.
pub fn direction(heading: f64, elevation: f64) -> [f64; 3] {
    let (sh, ch) = heading.sin_cos();
    let (se, ce) = elevation.sin_cos();
    [sh * ce, ch * ce, se]
}

/// An angle in degrees wrapped into `(-180, 180]`.
pub fn wrap_deg(a: f64) -> f64 {
    let w = a.rem_euclid(360.0);
    if w > 180.0 { w - 360.0 } else { w }
}

/// The heading (radians, in `[0, 2pi)`) from `a` towards `b`, in the world's xy plane.
pub fn heading_between(a: [f64; 3], b: [f64; 3]) -> f64 {
    (b[0] - a[0])
        .atan2(b[1] - a[1])
        .rem_euclid(std::f64::consts::TAU)
}

/// The (forward, right, down) axes of skybox face `k` in camera coordinates.
pub const FACE_AXES: [[[f64; 3]; 3]; SKYBOX_FACES] = [
    [[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]], // 0: up
    [[0.0, 0.0, -1.0], [-1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],  // 1: behind
    [[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]],   // 2: left
    [[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],    // 3: forward
    [[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],   // 4: right
    [[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],   // 5: down
];

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// Where a camera-frame direction `c` lands: the face and the continuous pixel coordinates
/// `(col, row)` on an `n`-pixel face, pixel centres at half-integers.
pub fn face_coordinates(c: [f64; 3], n: f64) -> (usize, f64, f64) {
    let (face, axes) = FACE_AXES
        .iter()
        .enumerate()
        .max_by(|a, b| dot(a.1[0], c).total_cmp(&dot(b.1[0], c)))
        .expect("six faces");
    let f = dot(axes[0], c);
    let col = n * (1.0 + dot(axes[1], c) / f) / 2.0;
    let row = n * (1.0 + dot(axes[2], c) / f) / 2.0;
    (face, col, row)
}

/// A scans folder in Matterport's layout.
#[derive(Clone, Debug)]
pub struct ScansDir {
    root: PathBuf,
}

impl ScansDir {
    /// Wraps a folder; nothing is read yet.
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// The folder itself.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// `scans.txt`.
    pub fn scans_file(&self) -> PathBuf {
        self.root.join("scans.txt")
    }

    /// `connectivity/{scan}_connectivity.json`.
    pub fn connectivity_path(&self, scan: &str) -> PathBuf {
        self.root
            .join("connectivity")
            .join(format!("{scan}_connectivity.json"))
    }

    /// `{scan}/matterport_skybox_images/{viewpoint}_skybox{face}_sami.jpg`.
    pub fn skybox_path(&self, scan: &str, viewpoint: &str, face: usize) -> PathBuf {
        self.root
            .join(scan)
            .join("matterport_skybox_images")
            .join(format!("{viewpoint}_skybox{face}_sami.jpg"))
    }

    /// The scan ids: `scans.txt` when present, else every connectivity file's scan.
    pub fn scans(&self) -> Result<Vec<String>> {
        let list = self.scans_file();
        if list.exists() {
            let text = std::fs::read_to_string(&list).at(&list)?;
            return Ok(text
                .lines()
                .map(str::trim)
                .filter(|l| !l.is_empty())
                .map(String::from)
                .collect());
        }
        let dir = self.root.join("connectivity");
        let entries = std::fs::read_dir(&dir).map_err(|_| Error::Missing {
            path: self.root.clone(),
            what: "scans.txt or a connectivity/ folder".into(),
        })?;
        let mut scans = Vec::new();
        for entry in entries {
            let name = entry.at(&dir)?.file_name().to_string_lossy().into_owned();
            if let Some(scan) = name.strip_suffix("_connectivity.json") {
                scans.push(scan.to_string());
            }
        }
        scans.sort();
        Ok(scans)
    }

    /// Checks that `scan` is one of this folder's scans.
    pub fn require_scan(&self, scan: &str) -> Result<()> {
        let scans = self.scans()?;
        if scans.iter().any(|s| s == scan) {
            return Ok(());
        }
        let mut known = scans
            .iter()
            .take(10)
            .cloned()
            .collect::<Vec<_>>()
            .join(", ");
        if scans.len() > 10 {
            known.push_str(", ...");
        }
        Err(Error::UnknownScan {
            scan: scan.into(),
            dir: self.root.clone(),
            known,
        })
    }

    /// Reads a scan's connectivity file after checking the scan id.
    pub fn viewpoints(&self, scan: &str) -> Result<Vec<Viewpoint>> {
        self.require_scan(scan)?;
        read_connectivity(&self.connectivity_path(scan))
    }
}

/// The viewpoint `id` of a scan, or an error naming it.
pub fn find_viewpoint<'a>(
    viewpoints: &'a [Viewpoint],
    scan: &str,
    id: &str,
) -> Result<&'a Viewpoint> {
    viewpoints
        .iter()
        .find(|v| v.image_id == id)
        .ok_or_else(|| Error::UnknownViewpoint {
            scan: scan.into(),
            viewpoint: id.into(),
        })
}

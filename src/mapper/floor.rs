//! The free-floor test, our addition to the thesis's rule: a straight walk from A to B is clear when
//! the floor along it looks the same from both ends.
//!
//! Each viewpoint's skybox is projected onto its floor plane (camera height from the pose and the
//! connectivity file's `height`) as a top-down colour map on a world-aligned grid. Where nothing
//! stands on the walk, both cameras see the same floor at every point of it; where a wall, a door leaf
//! or a piece of furniture is in the way, at least one of them sees that instead, over a stretch of
//! the walk, and the two maps disagree there. The rendering (and, roughly, a real camera) shades a
//! floor point the same from every side, so a plain colour difference is enough; each point is
//! compared as the mean of the 3x3 cells around it, which evens out texture detail that the two
//! cameras resolve differently.

use std::hash::{Hash, Hasher};
use std::path::Path;

use image::RgbImage;

use crate::error::Result;
use crate::matterport::{self, Viewpoint};
use crate::views::{Sample, Skybox, sample_bilinear};

/// The free-floor settings (part of `MapperConfig`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloorSettings {
    /// Side of a floor-map cell (m).
    pub cell: f64,
    /// Distance between test points along the walk (m).
    pub step: f64,
    /// Floor left untested at each end (m): under the camera (a real scan's tripod).
    pub margin: f64,
    /// Half the width of the walking body: points on the centre line and this far either side (m).
    pub half_width: f64,
    /// A point differs when a colour channel differs by more than this fraction of 255.
    pub tolerance: f64,
}

/// A viewpoint's floor as its camera sees it: cell `(i, j)` of the world grid (covering
/// `[i cell, (i + 1) cell) x [j cell, (j + 1) cell)`) is pixel `(i - i0, j - j0)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorMap {
    pub i0: i64,
    pub j0: i64,
    pub cell: f64,
    pub rgb: RgbImage,
}

impl FloorMap {
    /// Projects `skybox` onto the floor below `viewpoint`, out to `radius` metres around it.
    pub fn project(skybox: &Skybox, viewpoint: &Viewpoint, radius: f64, cell: f64) -> Self {
        let [px, py, pz] = viewpoint.position();
        let floor = pz - viewpoint.height;
        let r = viewpoint.rotation();
        let (i0, j0) = ((px - radius) / cell, (py - radius) / cell);
        let (i0, j0) = (i0.floor() as i64, j0.floor() as i64);
        let width = ((px + radius) / cell).floor() as i64 - i0 + 1;
        let height = ((py + radius) / cell).floor() as i64 - j0 + 1;
        let n = skybox.face_size() as f64;
        let samples: Vec<Sample> = (0..height)
            .flat_map(|j| (0..width).map(move |i| (i, j)))
            .map(|(i, j)| {
                let d = [
                    (i0 + i) as f64 * cell + cell / 2.0 - px,
                    (j0 + j) as f64 * cell + cell / 2.0 - py,
                    floor - pz,
                ];
                // World to camera: c = R^T d.
                let c: [f64; 3] =
                    std::array::from_fn(|k| r[0][k] * d[0] + r[1][k] * d[1] + r[2][k] * d[2]);
                let (face, col, row) = matterport::face_coordinates(c, n);
                Sample {
                    face: face as u8,
                    col: col as f32,
                    row: row as f32,
                }
            })
            .collect();
        Self {
            i0,
            j0,
            cell,
            rgb: sample_bilinear(&skybox.faces, &samples, width as u32, height as u32),
        }
    }

    /// The mean colour of the 3x3 cells around the cell holding world point `p`, or `None` when
    /// they are not all on the map.
    pub fn patch_mean(&self, p: [f64; 2]) -> Option<[f32; 3]> {
        let i = (p[0] / self.cell).floor() as i64 - self.i0;
        let j = (p[1] / self.cell).floor() as i64 - self.j0;
        let (w, h) = (self.rgb.width() as i64, self.rgb.height() as i64);
        if i < 1 || j < 1 || i + 1 >= w || j + 1 >= h {
            return None;
        }
        let mut sum = [0.0f32; 3];
        for y in j - 1..=j + 1 {
            for x in i - 1..=i + 1 {
                let px = self.rgb.get_pixel(x as u32, y as u32).0;
                for (s, v) in sum.iter_mut().zip(px) {
                    *s += v as f32;
                }
            }
        }
        Some(sum.map(|s| s / 9.0))
    }
}

/// The test points of the walk from `a` to `b` (2D positions): every `step` from `margin` to
/// `margin` short of the end, on the centre line and `half_width` either side; none when the walk is
/// shorter than the two margins.
pub fn walk_points(a: [f64; 2], b: [f64; 2], s: &FloorSettings) -> Vec<[f64; 2]> {
    let d = (b[0] - a[0]).hypot(b[1] - a[1]);
    let span = d - 2.0 * s.margin;
    if span < 0.0 || d <= 0.0 {
        return Vec::new();
    }
    let u = [(b[0] - a[0]) / d, (b[1] - a[1]) / d];
    let normal = [-u[1], u[0]];
    let steps = (span / s.step + 1e-9).floor() as usize;
    (0..=steps)
        .flat_map(|k| {
            let t = s.margin + k as f64 * s.step;
            [-s.half_width, 0.0, s.half_width].map(|lateral| {
                [
                    a[0] + u[0] * t + normal[0] * lateral,
                    a[1] + u[1] * t + normal[1] * lateral,
                ]
            })
        })
        .collect()
}

/// True when the two maps disagree at world point `p`: a colour channel of the 3x3 means differs
/// by more than the tolerance, or the point is off either map.
pub fn differs(ma: &FloorMap, mb: &FloorMap, p: [f64; 2], s: &FloorSettings) -> bool {
    let limit = (s.tolerance * 255.0) as f32;
    match (ma.patch_mean(p), mb.patch_mean(p)) {
        (Some(x), Some(y)) => x.iter().zip(&y).any(|(x, y)| (x - y).abs() > limit),
        _ => true,
    }
}

/// The share of [`walk_points`] from `a` to `b` where the two floor maps [`differs`]; 0 when the
/// walk is shorter than the two margins.
pub fn mismatch(ma: &FloorMap, mb: &FloorMap, a: [f64; 2], b: [f64; 2], s: &FloorSettings) -> f64 {
    let points = walk_points(a, b, s);
    if points.is_empty() {
        return 0.0;
    }
    let bad = points.iter().filter(|&&p| differs(ma, mb, p, s)).count();
    bad as f64 / points.len() as f64
}

/// The two floor maps side by side (north up, 2 pixels per cell) over the area both cover, with
/// the walk's test points: green where the maps agree, red where they differ.
pub fn pair_picture(
    ma: &FloorMap,
    mb: &FloorMap,
    a: [f64; 2],
    b: [f64; 2],
    s: &FloorSettings,
) -> RgbImage {
    const SCALE: u32 = 2;
    const GAP: u32 = 8;
    let extent = |m: &FloorMap| {
        (
            m.i0,
            m.j0,
            m.i0 + m.rgb.width() as i64,
            m.j0 + m.rgb.height() as i64,
        )
    };
    let (ea, eb) = (extent(ma), extent(mb));
    let (i0, j0) = (ea.0.min(eb.0), ea.1.min(eb.1));
    let (i1, j1) = (ea.2.max(eb.2), ea.3.max(eb.3));
    let (w, h) = ((i1 - i0) as u32, (j1 - j0) as u32);
    let mut out = RgbImage::new(2 * w * SCALE + GAP, h * SCALE);
    let points = walk_points(a, b, s);
    for (k, m) in [ma, mb].into_iter().enumerate() {
        let x_off = k as u32 * (w * SCALE + GAP);
        // Cell (i, j) of the world grid lands at column i - i0 and row j1 - 1 - j (north up).
        let put = |out: &mut RgbImage, i: i64, j: i64, c: [u8; 3]| {
            if (i0..i1).contains(&i) && (j0..j1).contains(&j) {
                let (x, y) = ((i - i0) as u32 * SCALE, (j1 - 1 - j) as u32 * SCALE);
                for dy in 0..SCALE {
                    for dx in 0..SCALE {
                        out.put_pixel(x_off + x + dx, y + dy, image::Rgb(c));
                    }
                }
            }
        };
        for (x, y, px) in m.rgb.enumerate_pixels() {
            put(&mut out, m.i0 + x as i64, m.j0 + y as i64, px.0);
        }
        for &p in &points {
            let c = if differs(ma, mb, p, s) {
                [255, 0, 0]
            } else {
                [0, 255, 0]
            };
            let (i, j) = (
                (p[0] / m.cell).floor() as i64,
                (p[1] / m.cell).floor() as i64,
            );
            put(&mut out, i, j, c);
        }
    }
    out
}

const MAGIC: &[u8; 4] = b"WFF1";

/// A cache key for a floor map: the skybox files, the pose and height, and the map's extent.
pub(super) fn cache_key(
    skybox_hash: impl FnOnce(&mut std::collections::hash_map::DefaultHasher),
    viewpoint: &Viewpoint,
    radius: f64,
    cell: f64,
) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    skybox_hash(&mut h);
    for v in viewpoint
        .pose
        .iter()
        .chain([&viewpoint.height, &radius, &cell])
    {
        v.to_bits().hash(&mut h);
    }
    h.finish()
}

/// Reads a cached floor map written by [`write_cache`] with the same key.
pub(super) fn read_cache(path: &Path, key: u64, cell: f64) -> Option<FloorMap> {
    let bytes = std::fs::read(path).ok()?;
    let (head, rest) = bytes.split_at_checked(32)?;
    let word = |k: usize| -> [u8; 8] { head[k..k + 8].try_into().expect("8 bytes") };
    if &head[..4] != MAGIC || u64::from_le_bytes(word(4)) != key {
        return None;
    }
    let (i0, j0) = (i64::from_le_bytes(word(12)), i64::from_le_bytes(word(20)));
    let w = u16::from_le_bytes(head[28..30].try_into().ok()?) as u32;
    let h = u16::from_le_bytes(head[30..32].try_into().ok()?) as u32;
    if rest.len() != w as usize * h as usize * 3 {
        return None;
    }
    let rgb = RgbImage::from_raw(w, h, rest.to_vec())?;
    Some(FloorMap { i0, j0, cell, rgb })
}

/// Writes a floor map under `key`, atomically.
pub(super) fn write_cache(path: &Path, key: u64, map: &FloorMap) -> Result<()> {
    let mut bytes = MAGIC.to_vec();
    bytes.extend_from_slice(&key.to_le_bytes());
    bytes.extend_from_slice(&map.i0.to_le_bytes());
    bytes.extend_from_slice(&map.j0.to_le_bytes());
    bytes.extend_from_slice(&(map.rgb.width() as u16).to_le_bytes());
    bytes.extend_from_slice(&(map.rgb.height() as u16).to_le_bytes());
    bytes.extend_from_slice(map.rgb.as_raw());
    crate::io::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn settings() -> FloorSettings {
        FloorSettings {
            cell: 0.04,
            step: 0.05,
            margin: 0.25,
            half_width: 0.12,
            tolerance: 0.1,
        }
    }

    /// A 1 m x 1 m map of one colour with cell 0.1 m whose first cell is at the world origin.
    fn plain(color: [u8; 3]) -> FloorMap {
        FloorMap {
            i0: 0,
            j0: 0,
            cell: 0.1,
            rgb: RgbImage::from_pixel(10, 10, image::Rgb(color)),
        }
    }

    #[test]
    fn patch_mean_averages_the_nine_cells_around_a_point() {
        let mut m = plain([0, 0, 0]);
        m.rgb.put_pixel(4, 5, image::Rgb([90, 9, 0]));
        // (0.45, 0.55) is cell (4, 5); (0.35, 0.45) is cell (3, 4), still next to it.
        assert_eq!(m.patch_mean([0.45, 0.55]), Some([10.0, 1.0, 0.0]));
        assert_eq!(m.patch_mean([0.35, 0.45]), Some([10.0, 1.0, 0.0]));
        assert_eq!(m.patch_mean([0.25, 0.45]), Some([0.0, 0.0, 0.0]));
        // The border cells have no full neighbourhood; off the map there is nothing.
        assert_eq!(m.patch_mean([0.05, 0.5]), None);
        assert_eq!(m.patch_mean([-0.5, 0.5]), None);
    }

    /// A walk from `a` to `b` with test points at x = 0.45, 0.55, 0.65 (cells 4, 5, 6) on lanes
    /// y = 0.45, 0.55, 0.65, a plain map, and the same map with the cells of column 6 (x in
    /// [0.6, 0.7)) across every lane's neighbourhood 90 brighter in red: the points in cells 5 and 6
    /// have 3 of their 9 cells there (a mean difference of 30 > 25.5), those in cell 4 none.
    fn column_blocked() -> (FloorSettings, [f64; 2], [f64; 2], FloorMap, FloorMap) {
        let s = FloorSettings {
            step: 0.1,
            margin: 0.2,
            half_width: 0.1,
            ..settings()
        };
        let same = plain([100, 100, 100]);
        let mut blocked = same.clone();
        for y in 3..=7 {
            blocked.rgb.put_pixel(6, y, image::Rgb([190, 100, 100]));
        }
        (s, [0.25, 0.55], [0.85, 0.55], same, blocked)
    }

    #[test]
    fn mismatch_counts_the_points_where_the_maps_differ() {
        let (s, a, b, same, blocked) = column_blocked();
        assert_eq!(mismatch(&same, &same.clone(), a, b, &s), 0.0);
        // A difference within the tolerance (25.5) is none.
        let close = plain([120, 100, 100]);
        assert_eq!(mismatch(&same, &close, a, b, &s), 0.0);
        let m = mismatch(&same, &blocked, a, b, &s);
        assert!((m - 6.0 / 9.0).abs() < 1e-12, "{m}");
        // A walk shorter than both margins tests nothing.
        assert_eq!(mismatch(&same, &blocked, a, [0.55, 0.55], &s), 0.0);
        // Off the map counts as different: 9 of the 14 positions from x = 0.45 to 1.75.
        let off = mismatch(&same, &same, a, [2.0, 0.55], &s);
        assert!((off - 9.0 / 14.0).abs() < 1e-12, "{off}");
    }

    #[test]
    fn the_pair_picture_marks_the_differing_points() {
        let (s, a, b, same, blocked) = column_blocked();
        let pic = pair_picture(&same, &blocked, a, b, &s);
        assert_eq!(pic.dimensions(), (2 * 10 * 2 + 8, 20));
        let count = |c: [u8; 3]| pic.pixels().filter(|p| p.0 == c).count();
        // 9 points on each of the two maps, 4 pixels each: 3 agreeing and 6 differing per map.
        assert_eq!(count([0, 255, 0]), 2 * 3 * 4);
        assert_eq!(count([255, 0, 0]), 2 * 6 * 4);
        // North up: cell (4, 4) (the point (0.45, 0.45)) is at row 2 * (10 - 1 - 4) = 10.
        assert_eq!(pic.get_pixel(2 * 4, 2 * 5).0, [0, 255, 0]);
    }

    fn face_coloured_skybox() -> Skybox {
        let faces = (0..6)
            .map(|k| RgbImage::from_pixel(8, 8, image::Rgb([10 * k as u8, 0, 0])))
            .collect();
        Skybox::new(faces, Path::new("test")).unwrap()
    }

    fn camera(position: [f64; 3], yaw: f64) -> Viewpoint {
        Viewpoint {
            image_id: "v".into(),
            pose: Viewpoint::upright_pose(position, yaw),
            included: true,
            visible: vec![],
            unobstructed: vec![],
            height: 1.5,
        }
    }

    #[test]
    fn floor_points_come_from_the_faces_that_look_at_them() {
        // Heading 0 is world +y, turning right: the camera faces (sin, cos) of its yaw. 1 rad is
        // far enough that a transposed rotation (turning the other way) would pick other faces.
        let yaw = 1.0f64;
        let (p, sky) = ([2.0, 3.0], face_coloured_skybox());
        let m = FloorMap::project(&sky, &camera([p[0], p[1], 1.5], yaw), 3.5, 0.04);
        let at = |heading: f64| {
            let q = [p[0] + 3.0 * heading.sin(), p[1] + 3.0 * heading.cos()];
            m.patch_mean(q).unwrap()[0]
        };
        let half = std::f64::consts::FRAC_PI_2;
        // Faces 3 (forward), 4 (right), 1 (behind), 2 (left); 5 (down) right under the camera.
        assert_eq!(at(yaw), 30.0);
        assert_eq!(at(yaw + half), 40.0);
        assert_eq!(at(yaw + 2.0 * half), 10.0);
        assert_eq!(at(yaw - half), 20.0);
        assert_eq!(m.patch_mean([p[0] + 0.1, p[1]]).unwrap()[0], 50.0);
    }

    #[test]
    fn a_cached_map_reads_back_only_under_its_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("v.floor");
        let m = FloorMap::project(
            &face_coloured_skybox(),
            &camera([1.0, 1.0, 1.5], 0.2),
            1.0,
            0.1,
        );
        write_cache(&path, 7, &m).unwrap();
        assert_eq!(read_cache(&path, 7, 0.1), Some(m));
        assert_eq!(read_cache(&path, 8, 0.1), None);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
        assert_eq!(read_cache(&path, 7, 0.1), None);
    }

    #[test]
    fn a_plain_skybox_projects_to_a_plain_floor_whose_extent_covers_the_radius() {
        let sky = face_coloured_skybox();
        let v = camera([1.05, 2.05, 1.5], 0.3);
        let m = FloorMap::project(&sky, &v, 1.0, 0.1);
        assert_eq!((m.i0, m.j0), (0, 10));
        assert_eq!((m.rgb.width(), m.rgb.height()), (21, 21));
        // Within 1.41 m of a camera 1.5 m up, every floor point is nearer the down axis than any
        // other: all of it comes from face 5.
        assert!(m.rgb.pixels().all(|p| p.0 == [50, 0, 0]));
        let far = FloorMap::project(&sky, &v, 3.0, 0.1);
        // 3 m out the floor is 27 degrees below the horizon: side faces.
        assert!(far.rgb.pixels().any(|p| p.0 != [50, 0, 0]));
    }
}

//! The free-floor test, our addition to the thesis's rule: a straight walk from A to B is clear when
//! the floor along it looks the same from both ends.
//!
//! Each viewpoint's skybox is projected onto its floor plane (camera height from the pose and the
//! connectivity file's `height`) as a top-down colour map on a world-aligned grid. Where nothing
//! stands on the walk, both cameras see the same floor at every point of it; where a wall, a door leaf
//! or a piece of furniture is in the way, at least one of them sees that instead, over a stretch of
//! the walk, and the two maps disagree there. Each point is compared as the mean of the 3x3 cells
//! around it, which evens out texture detail that the two cameras resolve differently.
//!
//! Two ways to compare. `absolute` (the rule before real capture): a point differs where a colour
//! channel differs by more than a fraction of 255, which holds only when every panorama shows a floor
//! point in the same colour. `photometric` (ours under real capture): each panorama is exposed,
//! white-balanced and tone-mapped on its own, so the colours of one map are first carried into the
//! other's by the transfer fitted robustly on the walk's own points ([`Transfer::fit`]: per channel
//! a gain and a shared tone exponent in log space, bounded to what captures differ by); a point
//! differs where, after it, a channel's log colour is off by more than the tolerance. A walk through
//! a wall or a piece of furniture shows two different surfaces over stretches of it, which no single
//! bounded transfer carries into each other.
//!
//! Two refinements for real floors. A glossy floor mirrors the light above each camera into its own
//! panorama around the nadir, where the other camera sees no highlight: near the camera whose map
//! shows a point brighter, the point is judged more loosely (`highlight_reach`,
//! `highlight_tolerance`). And a wall's edge or a piece of furniture grazing the body shows as a few
//! differing points in a row on one lane, where noise scatters them: such a run fails the walk
//! however small the share of differing points (`max_run`).
//!
//! Pale surfaces defeat the colour test: a white refrigerator door seen by one camera and pale
//! tiles by the other differ by little more than light common to the three channels, which the
//! gloss tolerance forgives. The texture test looks at the pattern instead, as plane-sweep stereo
//! scores photo-consistency by correlation: where the floor is clear, both maps show the same
//! floor, so where both show texture (tile joints, plank edges) around a point, the two patches
//! correlate; an obstacle puts a different surface at that place in each map (each camera's view
//! of it falls onto the floor plane along its own rays), whose patterns do not. Light added by a
//! highlight or taken by a shadow leaves the correlation alone. Two plain patches are no evidence
//! (with `plain_std`, a plain patch beside a textured one differs: one floor shows its texture to
//! both cameras alike), and neither is a patch that a panorama resolves more coarsely than a cell
//! ([`FloorMap::footprint`]): there each camera's own blur decorrelates the patches
//! (`texture_std`, `texture_ncc`). Only level
//! walks are judged so ([`test_walk`]), not sloped ones nor the witness under the tripod.
//!
//! A bright floor under a camera exposed brighter clips: a yellow rug seen at (252, 250, 118) by
//! one camera and at (184, 175, 57) by the other has lost the red and green the transfer would
//! carry over. A channel whose mean reaches `clip_level` is only a lower bound of what that
//! camera would have seen ([`unclip`]), and the transfer is fitted on the points none of whose
//! channels clipped.
//!
//! A walk whose every tested point lies on an obstacle (a tall cupboard seen by one camera, the
//! wall behind it by the other) gives the transfer nothing but the obstacle to fit, and a bounded
//! transfer can carry one plain surface into another. Exposure and white balance belong to the
//! two captures, not to the walk: [`pair_transfer`] fits them on the floor both cameras see around
//! the walk, and a walk whose own transfer strays from it further than `pair_limit` fails
//! ([`PAIR_PENALTY`]).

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
    /// Half the width of the walking body (m): the lanes of test points span this far either side
    /// of the centre line.
    pub half_width: f64,
    /// Lanes of test points across the body, evenly from `-half_width` to `half_width` (1: the
    /// centre line only).
    pub lanes: usize,
    /// When positive, a walk also fails where one lane has this many differing points in a row
    /// (an edge of a wall or of furniture grazing the body, however short the walk's other
    /// differences).
    pub max_run: usize,
    /// A point differs when a colour channel differs by more than this: a fraction of 255
    /// (`absolute`), or in natural-log units after the fitted transfer (`photometric`).
    pub tolerance: f64,
    /// The photometric comparison's bounds; `None` compares absolute colours.
    pub photometric: Option<TransferLimits>,
    /// Photometric only, when positive: a change common to all three channels (a glossy
    /// highlight) is judged apart from the colour, against this relative tolerance.
    pub gloss_tolerance: f64,
    /// Photometric only, when positive: a glossy floor mirrors the light above a camera into its
    /// own panorama around the nadir, where the other camera sees no highlight. A point within
    /// this distance (m) of the camera whose map shows it brighter, and nearer to it than to the
    /// other, is judged against `highlight_tolerance` instead of `tolerance` (the tone curve's
    /// shoulder turns the added light into a change of colour too).
    pub highlight_reach: f64,
    pub highlight_tolerance: f64,
    /// When positive, the texture test of a level walk ([`test_walk`]): a point whose colours
    /// agree still differs where both maps resolve the floor to a cell ([`FloorMap::footprint`]),
    /// both show texture around it (the grey level's standard deviation over the square of
    /// cells within [`TEXTURE_HALF`] above this, in grey levels of 0 to 255), and the two squares
    /// correlate less than `texture_ncc` (normalised cross-correlation, -1 to 1).
    pub texture_std: f64,
    pub texture_ncc: f64,
    /// With `texture_std`, when positive: a point also differs where both maps resolve the floor
    /// to a cell, one shows texture (above `texture_std`) and the other is plainer than this
    /// (the grey level's standard deviation over the same square). At a cell's resolution one
    /// floor shows its texture to both cameras alike; a plain patch where the other camera sees
    /// texture is another surface, such as a door's leaf standing open against a wall, seen
    /// close up, where the other camera sees the planks of the floor.
    pub plain_std: f64,
    /// Photometric only, when positive: a point's colour channel whose mean reaches this level (of
    /// 255) clipped in that capture, and is a lower bound of its colour ([`unclip`]).
    pub clip_level: f64,
    /// Photometric only, when positive: the transfer fitted on a level walk's own points must
    /// carry its colours within this (natural-log units, the median over the walk's points of the
    /// largest channel's difference) of where the transfer fitted on the floor both cameras see
    /// around the walk carries them ([`pair_transfer`]); otherwise the walk fails and counts
    /// [`PAIR_PENALTY`] more of its points as differing. Exposure and white balance belong to the
    /// two captures, not to the walk.
    pub pair_limit: f64,
    /// The stairs test, when positive: a flight's slope (rise over run). A sloped walk flatter
    /// than that is judged along three surfaces, the straight ramp between the two floors and a
    /// flight of this slope at either end with the rest of the walk on the other floor
    /// ([`test_sloped_walk`]), and the least mismatched counts.
    pub flight_slope: f64,
}

/// How far two captures of one floor may differ: the bounds of a fitted [`Transfer`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TransferLimits {
    /// Largest |log gain| at mid-grey of the green channel (exposure).
    pub max_gain: f64,
    /// Largest |log gain| of red or blue relative to green (white balance).
    pub max_balance: f64,
    /// The tone exponent stays within [1 / (1 + s), 1 + s].
    pub max_slope: f64,
}

/// Log colours are taken of `value / 255 + LOG_FLOOR`, so black stays finite and the noise of dark
/// floors is not blown up (0.1 measured better than 0.02 and as well as 0.2 on the tuning houses).
const LOG_FLOOR: f64 = 0.1;

/// A point's colour in log units centred at mid-grey.
fn log_color(c: [f32; 3]) -> [f64; 3] {
    c.map(|v| (v as f64 / 255.0 + LOG_FLOOR).ln() - (0.5 + LOG_FLOOR).ln())
}

/// A test point's two colours (log, [`log_color`]): one map's and the other's.
pub type ColourPair = ([f64; 3], [f64; 3]);

/// The photometric transfer from one map's colours to the other's: in log units centred at
/// mid-grey, `y_c = slope * x_c + gain_c` for each channel `c`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transfer {
    pub slope: f64,
    pub gain: [f64; 3],
}

impl Transfer {
    pub const IDENTITY: Transfer = Transfer {
        slope: 1.0,
        gain: [0.0; 3],
    };

    /// A point pair's residual under the transfer (`y - T(x)` in linear light) split in two: the
    /// part common to the three channels when they all move one way (a glossy highlight adds the
    /// same light to every channel), relative to the mean brightness carried over, and the largest
    /// channel's remainder relative to that channel's brightness (a change of colour).
    pub fn split_residual(&self, x: &[f64; 3], y: &[f64; 3]) -> (f64, f64) {
        let lf = LOG_FLOOR;
        let (t, r) = self.linear_residual(x, y);
        let (lo, hi) = (
            r.iter().copied().fold(f64::MAX, f64::min),
            r.iter().copied().fold(f64::MIN, f64::max),
        );
        // Light added to (or missing from) every channel alike, in linear units.
        let common = if lo > 0.0 {
            lo
        } else if hi < 0.0 {
            hi
        } else {
            0.0
        };
        let colour = (0..3)
            .map(|c| (r[c] - common).abs() / (t[c] + lf))
            .fold(0.0, f64::max);
        let mean = t.iter().sum::<f64>() / 3.0;
        (common.abs() / (mean + lf), colour)
    }

    /// True when `y` is brighter than the transfer carries `x` to (in linear light, summed over
    /// the channels).
    pub fn brightens(&self, x: &[f64; 3], y: &[f64; 3]) -> bool {
        self.linear_residual(x, y).1.iter().sum::<f64>() > 0.0
    }

    /// In linear light (`value / 255`), the colour `x` carried over, `T(x)`, and the residual
    /// `y - T(x)`, per channel.
    fn linear_residual(&self, x: &[f64; 3], y: &[f64; 3]) -> ([f64; 3], [f64; 3]) {
        let lf = LOG_FLOOR;
        let lin = |v: f64| (v + (0.5 + lf).ln()).exp() - lf;
        let t: [f64; 3] = std::array::from_fn(|c| lin(self.slope * x[c] + self.gain[c]).max(0.0));
        (t, std::array::from_fn(|c| lin(y[c]) - t[c]))
    }

    /// The largest channel residual of a point pair under the transfer.
    pub fn residual(&self, x: &[f64; 3], y: &[f64; 3]) -> f64 {
        (0..3)
            .map(|c| (y[c] - self.slope * x[c] - self.gain[c]).abs())
            .fold(0.0, f64::max)
    }

    /// Fits the transfer from colours `x` to `y` (log, [`log_color`]) robustly: from the median
    /// gains, Tukey-weighted least squares (the weights' scale never below `tolerance`), the slope
    /// pulled towards 1 where the colours span little, everything kept within `limits`.
    pub fn fit(pairs: &[ColourPair], tolerance: f64, limits: &TransferLimits) -> Self {
        if pairs.is_empty() {
            return Self::IDENTITY;
        }
        let median = |mut v: Vec<f64>| {
            v.sort_by(f64::total_cmp);
            let n = v.len();
            if n % 2 == 1 {
                v[n / 2]
            } else {
                (v[n / 2 - 1] + v[n / 2]) / 2.0
            }
        };
        let clamp = |t: Transfer| {
            let slope = t
                .slope
                .clamp(1.0 / (1.0 + limits.max_slope), 1.0 + limits.max_slope);
            let g = t.gain[1].clamp(-limits.max_gain, limits.max_gain);
            let b = limits.max_balance;
            Transfer {
                slope,
                gain: [
                    t.gain[0].clamp(g - b, g + b),
                    g,
                    t.gain[2].clamp(g - b, g + b),
                ],
            }
        };
        let mut t = clamp(Transfer {
            slope: 1.0,
            gain: std::array::from_fn(|c| median(pairs.iter().map(|(x, y)| y[c] - x[c]).collect())),
        });
        for _ in 0..8 {
            let r: Vec<f64> = pairs.iter().map(|(x, y)| t.residual(x, y)).collect();
            let scale = (1.4826 * median(r.clone())).max(tolerance);
            let c = 2.0 * scale;
            let w: Vec<f64> = r
                .iter()
                .map(|&r| {
                    if r < c {
                        (1.0 - (r / c).powi(2)).powi(2)
                    } else {
                        0.0
                    }
                })
                .collect();
            let sw: f64 = w.iter().sum();
            if sw <= 1e-9 {
                break;
            }
            let mean = |f: &dyn Fn(&ColourPair) -> f64| {
                pairs.iter().zip(&w).map(|(p, w)| w * f(p)).sum::<f64>() / sw
            };
            let xm: [f64; 3] = std::array::from_fn(|c| mean(&|p| p.0[c]));
            let ym: [f64; 3] = std::array::from_fn(|c| mean(&|p| p.1[c]));
            let (mut sxy, mut sxx) = (0.0, 0.0);
            for ((x, y), w) in pairs.iter().zip(&w) {
                for c in 0..3 {
                    sxy += w * (x[c] - xm[c]) * (y[c] - ym[c]);
                    sxx += w * (x[c] - xm[c]).powi(2);
                }
            }
            // A ridge towards slope 1: a walk over one plain floor says nothing of the slope.
            let ridge = 0.01 * sw;
            let slope = (sxy + ridge) / (sxx + ridge);
            let slope = slope.clamp(1.0 / (1.0 + limits.max_slope), 1.0 + limits.max_slope);
            t = clamp(Transfer {
                slope,
                gain: std::array::from_fn(|c| ym[c] - slope * xm[c]),
            });
        }
        t
    }
}

/// A viewpoint's floor as its camera sees it: cell `(i, j)` of the world grid (covering
/// `[i cell, (i + 1) cell) x [j cell, (j + 1) cell)`) is pixel `(i - i0, j - j0)`.
#[derive(Clone, Debug, PartialEq)]
pub struct FloorMap {
    pub i0: i64,
    pub j0: i64,
    pub cell: f64,
    pub rgb: RgbImage,
    /// The camera the map was projected from, for how finely it resolves the floor
    /// ([`FloorMap::footprint`]); `None`: finely everywhere.
    pub camera: Option<Camera>,
}

/// A floor map's camera: where it stands, how high above the floor, and its skybox faces' side.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    pub xy: [f64; 2],
    pub height: f64,
    pub face_size: u32,
}

impl Camera {
    /// The camera of `viewpoint`, whose skybox faces are `face_size` pixels square.
    pub fn of(viewpoint: &Viewpoint, face_size: u32) -> Self {
        let [x, y, _] = viewpoint.position();
        Camera {
            xy: [x, y],
            height: viewpoint.height,
            face_size,
        }
    }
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
                sample_along(&r, d, n)
            })
            .collect();
        Self {
            i0,
            j0,
            cell,
            rgb: sample_bilinear(&skybox.faces, &samples, width as u32, height as u32),
            camera: Some(Camera::of(viewpoint, skybox.face_size())),
        }
    }

    /// How long a stretch of floor at `p` one skybox pixel covers (m), along the ray from the
    /// camera (the longer side of its footprint): a pixel spans about pi/2 / face_size radians,
    /// and the floor at horizontal distance r from a camera h above it lies at (r^2 + h^2) / h
    /// metres per radian. 0 without a camera.
    pub fn footprint(&self, p: [f64; 2]) -> f64 {
        self.camera.map_or(0.0, |c| {
            let r2 = (p[0] - c.xy[0]).powi(2) + (p[1] - c.xy[1]).powi(2);
            let h = c.height.max(1e-6);
            std::f64::consts::FRAC_PI_2 / c.face_size.max(1) as f64 * (r2 + h * h) / h
        })
    }

    /// The mean colour of the 3x3 cells around the cell holding world point `p`, or `None` when
    /// they are not all on the map.
    pub fn patch_mean(&self, p: [f64; 2]) -> Option<[f32; 3]> {
        self.window(p, 1).map(mean_colour)
    }

    /// The colours of the (2r + 1) x (2r + 1) cells around the cell holding world point `p`, row
    /// by row, or `None` when they are not all on the map.
    fn window(&self, p: [f64; 2], r: i64) -> Option<impl Iterator<Item = [u8; 3]> + '_> {
        let i = (p[0] / self.cell).floor() as i64 - self.i0;
        let j = (p[1] / self.cell).floor() as i64 - self.j0;
        let (w, h) = (self.rgb.width() as i64, self.rgb.height() as i64);
        if i < r || j < r || i + r >= w || j + r >= h {
            return None;
        }
        Some(
            (j - r..=j + r)
                .flat_map(move |y| (i - r..=i + r).map(move |x| (x as u32, y as u32)))
                .map(|(x, y)| self.rgb.get_pixel(x, y).0),
        )
    }
}

/// The skybox sample a camera with camera-to-world rotation `r` sees along the world direction
/// `d`, on faces of `n` pixels.
fn sample_along(r: &[[f64; 3]; 3], d: [f64; 3], n: f64) -> Sample {
    // World to camera: c = R^T d.
    let c: [f64; 3] = std::array::from_fn(|k| r[0][k] * d[0] + r[1][k] * d[1] + r[2][k] * d[2]);
    let (face, col, row) = matterport::face_coordinates(c, n);
    Sample {
        face: face as u8,
        col: col as f32,
        row: row as f32,
    }
}

/// The mean colour of `pixels` (summed in their order).
fn mean_colour(pixels: impl Iterator<Item = [u8; 3]>) -> [f32; 3] {
    let mut sum = [0.0f32; 3];
    let mut count = 0usize;
    for px in pixels {
        for (s, v) in sum.iter_mut().zip(px) {
            *s += v as f32;
        }
        count += 1;
    }
    sum.map(|s| s / count.max(1) as f32)
}

/// The test points of the walk from `a` to `b` (2D positions): every `step` from `margin` to
/// `margin` short of the end, on `lanes` lines from `half_width` to the left of the centre line to
/// `half_width` to its right (point `k * lanes + l` is step `k`, lane `l`); none when the walk is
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
    let lanes = s.lanes.max(1);
    let lateral = |l: usize| {
        if lanes == 1 {
            0.0
        } else {
            s.half_width * (2.0 * l as f64 / (lanes - 1) as f64 - 1.0)
        }
    };
    (0..=steps)
        .flat_map(|k| {
            let t = s.margin + k as f64 * s.step;
            (0..lanes).map(move |l| {
                let lateral = lateral(l);
                [
                    a[0] + u[0] * t + normal[0] * lateral,
                    a[1] + u[1] * t + normal[1] * lateral,
                ]
            })
        })
        .collect()
}

/// The free-floor test of one walk: its test points, which of them differ, and the transfer the
/// comparison used (the identity for `absolute`).
#[derive(Clone, Debug, PartialEq)]
pub struct WalkTest {
    pub points: Vec<[f64; 2]>,
    pub differs: Vec<bool>,
    /// Lanes across the body: point `k * lanes + l` is step `k`, lane `l` ([`walk_points`]).
    pub lanes: usize,
    pub transfer: Transfer,
    /// A sloped walk's points where something stands in the body's way: both cameras see alike
    /// at every one of [`STANDING_HEIGHTS`] above the point ([`test_sloped_walk`]); empty for a
    /// level walk.
    pub standing: Vec<bool>,
    /// Added to the share of differing points: [`PAIR_PENALTY`] where the walk's own transfer
    /// strays from the pair's (`pair_limit`), 0 otherwise. The sum stays below 1 unless every
    /// point differs, so such a walk remains a candidate to join the graph's pieces. It fails the
    /// walk where `floor_max_mismatch` is below it.
    pub penalty: f64,
}

/// The longest run of `flags` along any one of `lanes` lanes (flag `k * lanes + l` is step `k`,
/// lane `l`).
fn longest_run_of(flags: &[bool], lanes: usize) -> usize {
    let lanes = lanes.max(1);
    (0..lanes)
        .map(|l| {
            let mut run = 0;
            flags
                .iter()
                .skip(l)
                .step_by(lanes)
                .map(|&d| {
                    run = if d { run + 1 } else { 0 };
                    run
                })
                .max()
                .unwrap_or(0)
        })
        .max()
        .unwrap_or(0)
}

impl WalkTest {
    /// The share of differing points (0 for a walk without points), plus the walk's
    /// [`penalty`](Self::penalty) up to 0.999; a walk whose every point differs stays at 1 (no
    /// join candidate).
    pub fn mismatch(&self) -> f64 {
        let share = if self.points.is_empty() {
            0.0
        } else {
            self.differs.iter().filter(|&&d| d).count() as f64 / self.points.len() as f64
        };
        if self.penalty > 0.0 {
            share.max((share + self.penalty).min(0.999))
        } else {
            share
        }
    }

    /// The most differing points in a row along any one lane.
    pub fn longest_run(&self) -> usize {
        longest_run_of(&self.differs, self.lanes)
    }

    /// The most points in a row along any one lane where something stands in the way (0 for a
    /// level walk).
    pub fn longest_standing(&self) -> usize {
        longest_run_of(&self.standing, self.lanes)
    }

    /// True when the walk is clear: at most `max_mismatch` of its points differ and, when
    /// `max_run` is positive, no lane has that many differing points in a row.
    pub fn clear(&self, max_mismatch: f64, max_run: usize) -> bool {
        self.mismatch() <= max_mismatch && (max_run == 0 || self.longest_run() < max_run)
    }
}

/// Compares the two maps along the walk from `a` to `b` ([`walk_points`]): a point off either map
/// differs; the others as the settings say (see the module's notes), then, with
/// `texture_std`, by the texture test too.
pub fn test_walk(
    ma: &FloorMap,
    mb: &FloorMap,
    a: [f64; 2],
    b: [f64; 2],
    s: &FloorSettings,
) -> WalkTest {
    let mut walk = test_points(ma, mb, a, b, walk_points(a, b, s), s);
    judge_texture(&mut walk, ma, mb, s);
    if s.pair_limit > 0.0
        && pair_deviation(ma, mb, a, b, &walk, s).is_some_and(|d| d > s.pair_limit)
    {
        walk.penalty = PAIR_PENALTY;
    }
    walk
}

/// How far `walk`'s own colour transfer strays from the pair's ([`pair_transfer`],
/// [`transfer_deviation`]), which `pair_limit` bounds; `None` where the comparison is not
/// photometric or the pair has no transfer.
pub fn pair_deviation(
    ma: &FloorMap,
    mb: &FloorMap,
    a: [f64; 2],
    b: [f64; 2],
    walk: &WalkTest,
    s: &FloorSettings,
) -> Option<f64> {
    let pair = pair_transfer(ma, mb, a, b, s, s.photometric.as_ref()?)?;
    transfer_deviation(ma, mb, walk, &pair, s)
}

/// With `pair_limit`, a walk whose own transfer strays from the pair's counts as if this share
/// more of its points differed ([`WalkTest::penalty`]): it fails, and the joins rank it behind
/// every walk that differs at less than this share (0.5 measured as well on the two-storey tuning
/// houses and lost four routes on the one-storey ones, where such a walk was the true join).
pub const PAIR_PENALTY: f64 = 0.3;

/// Spacing of the points [`pair_transfer`] is fitted on (m).
const PAIR_STEP: f64 = 0.1;
/// How far from either camera [`pair_transfer`]'s points lie at most (m).
const PAIR_REACH: f64 = 2.5;
/// The fewest points [`pair_transfer`] fits on.
pub const PAIR_MIN_POINTS: usize = 40;

/// The transfer from `ma`'s colours to `mb`'s fitted as [`Transfer::fit`] fits a walk's, on the
/// points every `PAIR_STEP` within `PAIR_REACH` of both cameras (at `a` and `b`) and beyond the
/// floor under either's tripod (`margin`), neither of whose colours clipped; `None` when fewer
/// than `PAIR_MIN_POINTS` are on both maps.
pub fn pair_transfer(
    ma: &FloorMap,
    mb: &FloorMap,
    a: [f64; 2],
    b: [f64; 2],
    s: &FloorSettings,
    limits: &TransferLimits,
) -> Option<Transfer> {
    let distance = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let (x0, x1) = (a[0].max(b[0]) - PAIR_REACH, a[0].min(b[0]) + PAIR_REACH);
    let (y0, y1) = (a[1].max(b[1]) - PAIR_REACH, a[1].min(b[1]) + PAIR_REACH);
    let (nx, ny) = (
        ((x1 - x0) / PAIR_STEP).floor().max(0.0) as usize,
        ((y1 - y0) / PAIR_STEP).floor().max(0.0) as usize,
    );
    let pairs: Vec<ColourPair> = (0..=ny)
        .flat_map(|j| (0..=nx).map(move |i| [x0 + i as f64 * PAIR_STEP, y0 + j as f64 * PAIR_STEP]))
        .filter(|&p| {
            let (da, db) = (distance(p, a), distance(p, b));
            da > s.margin && db > s.margin && da <= PAIR_REACH && db <= PAIR_REACH
        })
        .filter_map(|p| unclipped_means(ma, mb, p, s.clip_level))
        .map(|(x, y)| (log_color(x), log_color(y)))
        .collect();
    (pairs.len() >= PAIR_MIN_POINTS).then(|| Transfer::fit(&pairs, s.tolerance, limits))
}

/// How far the walk's own transfer carries its points' colours from where `pair` carries them:
/// the median over the points seen on both maps and unclipped of the largest channel's
/// difference (log units); `None` without such points.
fn transfer_deviation(
    ma: &FloorMap,
    mb: &FloorMap,
    walk: &WalkTest,
    pair: &Transfer,
    s: &FloorSettings,
) -> Option<f64> {
    let t = &walk.transfer;
    let d: Vec<f64> = walk
        .points
        .iter()
        .filter_map(|&p| unclipped_means(ma, mb, p, s.clip_level))
        .map(|(x, _)| {
            let x = log_color(x);
            (0..3)
                .map(|c| ((t.slope - pair.slope) * x[c] + t.gain[c] - pair.gain[c]).abs())
                .fold(0.0, f64::max)
        })
        .collect();
    (!d.is_empty()).then(|| crate::stats::median(&d))
}

/// With `s.texture_std`, marks the points of `walk` (compared between `ma` and `mb`) whose
/// colours agree but whose texture differs ([`texture_differs`]) as differing.
fn judge_texture(walk: &mut WalkTest, ma: &FloorMap, mb: &FloorMap, s: &FloorSettings) {
    if s.texture_std > 0.0 {
        for (p, d) in walk.points.iter().zip(walk.differs.iter_mut()) {
            *d = *d || texture_differs(ma, mb, *p, s);
        }
    }
}

/// Compares the maps of the cameras at `a` and `b` at `points` (ordered as [`walk_points`] orders
/// a walk's: step by step, `s.lanes` points a step) by colour, as [`test_walk`] compares a walk's
/// before its texture test ([`judge_texture`]).
pub fn test_points(
    ma: &FloorMap,
    mb: &FloorMap,
    a: [f64; 2],
    b: [f64; 2],
    points: Vec<[f64; 2]>,
    s: &FloorSettings,
) -> WalkTest {
    let means: Vec<Option<([f32; 3], [f32; 3])>> = points
        .iter()
        .map(|&p| ma.patch_mean(p).zip(mb.patch_mean(p)))
        .collect();
    compare(points, &means, a, b, s)
}

/// How far from the centre of the texture test's square its outermost cells' centres lie (m):
/// `round(TEXTURE_HALF / cell)` cells either side, so with 0.04 m cells squares of 5 x 5 cells,
/// 0.2 m across (0.12 m, squares of 7 x 7, measured worse on the tuning houses).
pub const TEXTURE_HALF: f64 = 0.08;

/// The grey levels (the mean of the three channels) of the square of cells within
/// [`TEXTURE_HALF`] of the cell holding `p`, or `None` when it is not all on the map.
fn grey_patch(m: &FloorMap, p: [f64; 2]) -> Option<Vec<f64>> {
    let r = (TEXTURE_HALF / m.cell).round().max(1.0) as i64;
    let grey = |px: [u8; 3]| (px[0] as f64 + px[1] as f64 + px[2] as f64) / 3.0;
    m.window(p, r).map(|cells| cells.map(grey).collect())
}

/// The texture test at `p` (see [`FloorSettings::texture_std`]): true when both maps resolve
/// the floor there to a cell ([`FloorMap::footprint`]) and show texture that does not correlate,
/// or, with [`FloorSettings::plain_std`], one shows texture and the other is plainer than that.
fn texture_differs(ma: &FloorMap, mb: &FloorMap, p: [f64; 2], s: &FloorSettings) -> bool {
    // Only where both panoramas resolve the floor to a cell: coarser, the patch shows each
    // camera's own blur, which correlates no better than two different surfaces.
    if ma.footprint(p) > ma.cell || mb.footprint(p) > mb.cell {
        return false;
    }
    let (Some(x), Some(y)) = (grey_patch(ma, p), grey_patch(mb, p)) else {
        return false;
    };
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let (mut sxx, mut syy, mut sxy) = (0.0, 0.0, 0.0);
    for (u, v) in x.iter().zip(&y) {
        sxx += (u - mx) * (u - mx);
        syy += (v - my) * (v - my);
        sxy += (u - mx) * (v - my);
    }
    let min_var = s.texture_std * s.texture_std * n;
    let plain_var = s.plain_std * s.plain_std * n;
    if s.plain_std > 0.0 && (sxx > min_var && syy < plain_var || syy > min_var && sxx < plain_var) {
        return true;
    }
    sxx > min_var && syy > min_var && sxy < s.texture_ncc * (sxx * syy).sqrt()
}

/// The surfaces a sloped walk is judged along ([`test_sloped_walk`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Profile {
    /// The straight ramp from A's floor to B's.
    Ramp,
    /// A's floor, then a flight up (or down) to B at `flight_slope`.
    FlightAtB,
    /// A flight from A at `flight_slope`, then B's floor.
    FlightAtA,
}

impl Profile {
    /// How much of the climb from A's floor to B's the surface has made at share `t` of the walk
    /// from A (0 at A's floor, 1 at B's), where a flight takes share `flight` of the walk (less
    /// than 1; the ramp ignores it).
    pub fn climbed(self, t: f64, flight: f64) -> f64 {
        let t = t.clamp(0.0, 1.0);
        match self {
            Profile::Ramp => t,
            Profile::FlightAtB => ((t - (1.0 - flight)) / flight).clamp(0.0, 1.0),
            Profile::FlightAtA => (t / flight).clamp(0.0, 1.0),
        }
    }
}

/// How far below a camera a sloped walk's point must lie for the camera to judge it (m).
const SLOPE_MIN_DROP: f64 = 0.3;

/// Heights above a sloped walk's point where the body passes (m): knee to chest.
pub const STANDING_HEIGHTS: [f64; 5] = [0.4, 0.5, 0.6, 0.7, 0.8];

/// The free-floor test of a walk that climbs or descends from A's floor to B's (a flight of
/// stairs): the test points of [`walk_points`], each at the height of the walk's surface there, are
/// looked up in the two panoramas themselves, each as the mean of the 3x3 points a floor-map cell
/// apart around it, and compared by colour as a level walk's are ([`test_walk`]; no texture
/// test). The surface is the straight ramp between the floors; with `flight_slope`, a walk flatter
/// than that is also judged along a flight of that slope at either end, the rest of it on the
/// other floor ([`Profile`]), and the least mismatched surface counts (then the shortest run of
/// differing points; the ramp on a tie).
/// The standing check below looks above the surface chosen. On a flight the points lie within half
/// a riser of the treads, which both cameras see alike; a walk through a floor, a ceiling or a wall
/// shows each camera something else. A point within `SLOPE_MIN_DROP` of either camera's height
/// cannot be judged and differs.
///
/// Where the surfaces are plain, a walk over a balustrade or a railing (onto a flight from beside
/// it) can look as alike as one up the flight: the points lie on the rail's two faces. So the
/// points are looked up again at each of [`STANDING_HEIGHTS`] above the walk: over free stairs the
/// two cameras see through such a point to different things behind it; where a rail or a wall
/// stands across the walk, they see its faces at every height, and the point is `standing`.
pub fn test_sloped_walk(
    sa: &Skybox,
    va: &Viewpoint,
    sb: &Skybox,
    vb: &Viewpoint,
    s: &FloorSettings,
) -> WalkTest {
    let (pa, pb) = (va.position(), vb.position());
    let (a, b) = ([pa[0], pa[1]], [pb[0], pb[1]]);
    let (fa, fb) = (pa[2] - va.height, pb[2] - vb.height);
    let points = walk_points(a, b, s);
    let len2 = (b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2);
    // The share of the walk a flight of `flight_slope` takes to climb between the floors.
    let flight = (fb - fa).abs() / (s.flight_slope * len2.sqrt()).max(1e-12);
    let profiles: &[Profile] = if s.flight_slope > 0.0 && flight > 0.0 && flight < 1.0 {
        &[Profile::Ramp, Profile::FlightAtB, Profile::FlightAtA]
    } else {
        &[Profile::Ramp]
    };
    // The walk's surface over a point (at its share `t` of the walk from A).
    let height = |p: &[f64; 2], profile: Profile| {
        let t = ((p[0] - a[0]) * (b[0] - a[0]) + (p[1] - a[1]) * (b[1] - a[1])) / len2.max(1e-12);
        fa + profile.climbed(t, flight) * (fb - fa)
    };
    // The mean colours a camera sees around each point, `above` the walk's surface there.
    let look =
        |sky: &Skybox, v: &Viewpoint, above: f64, profile: Profile| -> Vec<Option<[f32; 3]>> {
            let cam = v.position();
            let r = v.rotation();
            let n = sky.face_size() as f64;
            let mut samples = Vec::with_capacity(points.len() * 9);
            let mut judged = Vec::with_capacity(points.len());
            for p in &points {
                let h = height(p, profile) + above;
                judged.push(above > 0.0 || cam[2] - h >= SLOPE_MIN_DROP);
                for dy in [-1.0, 0.0, 1.0] {
                    for dx in [-1.0, 0.0, 1.0] {
                        let d = [
                            p[0] + dx * s.cell - cam[0],
                            p[1] + dy * s.cell - cam[1],
                            h - cam[2],
                        ];
                        samples.push(sample_along(&r, d, n));
                    }
                }
            }
            if samples.is_empty() {
                return Vec::new();
            }
            let rgb = sample_bilinear(&sky.faces, &samples, samples.len() as u32, 1);
            judged
                .iter()
                .enumerate()
                .map(|(i, &ok)| {
                    ok.then(|| mean_colour((0..9).map(|k| rgb.get_pixel((i * 9 + k) as u32, 0).0)))
                })
                .collect()
        };
    let pairs_at = |above: f64, profile: Profile| -> Vec<Option<([f32; 3], [f32; 3])>> {
        let (ca, cb) = (look(sa, va, above, profile), look(sb, vb, above, profile));
        ca.into_iter().zip(cb).map(|(x, y)| x.zip(y)).collect()
    };
    // The least mismatched surface (then the shortest run of differing points; the ramp first).
    let (profile, mut walk) = profiles
        .iter()
        .map(|&profile| {
            let walk = compare(points.clone(), &pairs_at(0.0, profile), a, b, s);
            (profile, walk)
        })
        .min_by(|(_, x), (_, y)| {
            x.mismatch()
                .total_cmp(&y.mismatch())
                .then(x.longest_run().cmp(&y.longest_run()))
        })
        .expect("the ramp is always judged");
    let mut standing = vec![true; walk.points.len()];
    for above in STANDING_HEIGHTS {
        for (st, m) in standing.iter_mut().zip(pairs_at(above, profile)) {
            *st = *st && m.is_some_and(|(x, y)| !plain_difference(s, &walk.transfer, x, y));
        }
    }
    walk.standing = standing;
    walk
}

/// True when two mean colours differ beyond `s.tolerance`: in absolute colour (a fraction of
/// 255), or, with the photometric comparison, in log colour after `transfer` (neither gloss nor
/// a camera's own highlight forgiven).
fn plain_difference(s: &FloorSettings, transfer: &Transfer, x: [f32; 3], y: [f32; 3]) -> bool {
    if s.photometric.is_some() {
        let clipped = clipped_channels(&(x, y), s.clip_level);
        let (x, y) = unclip(transfer, (log_color(x), log_color(y)), clipped);
        transfer.residual(&x, &y) > s.tolerance
    } else {
        let limit = (s.tolerance * 255.0) as f32;
        x.iter().zip(&y).any(|(x, y)| (x - y).abs() > limit)
    }
}

/// The fewest points a walk's transfer is fitted on when it leaves out those that clipped.
const MIN_UNCLIPPED: usize = 8;

/// Judges each test point of a walk from `a` to `b` by the mean colours the two sides see there
/// (`None`: off a map or not judged, so differing), as the settings say (see the module's notes).
fn compare(
    points: Vec<[f64; 2]>,
    means: &[Option<([f32; 3], [f32; 3])>],
    a: [f64; 2],
    b: [f64; 2],
    s: &FloorSettings,
) -> WalkTest {
    let (differs, transfer) = match &s.photometric {
        None => {
            let differs = means
                .iter()
                .map(|m| m.is_none_or(|(x, y)| plain_difference(s, &Transfer::IDENTITY, x, y)))
                .collect();
            (differs, Transfer::IDENTITY)
        }
        Some(limits) => {
            let clipped: Vec<Option<[[bool; 3]; 2]>> = means
                .iter()
                .map(|m| m.as_ref().map(|m| clipped_channels(m, s.clip_level)))
                .collect();
            let seen: Vec<Option<ColourPair>> = means
                .iter()
                .map(|m| m.map(|(x, y)| (log_color(x), log_color(y))))
                .collect();
            // Fitted on the points that did not clip, unless too few of them are left.
            let whole = |k: &[[bool; 3]; 2]| !k.iter().flatten().any(|&c| c);
            let unclipped: Vec<ColourPair> = seen
                .iter()
                .zip(&clipped)
                .filter_map(|(l, k)| l.filter(|_| k.as_ref().is_some_and(whole)))
                .collect();
            let pairs: Vec<ColourPair> = seen.iter().flatten().copied().collect();
            let fit_on = if unclipped.len() >= MIN_UNCLIPPED.max(pairs.len() / 4) {
                &unclipped
            } else {
                &pairs
            };
            let t = Transfer::fit(fit_on, s.tolerance, limits);
            let logs: Vec<Option<ColourPair>> = seen
                .iter()
                .zip(&clipped)
                .map(|(l, k)| l.zip(*k).map(|(l, k)| unclip(&t, l, k)))
                .collect();
            let distance = |p: &[f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
            // The camera's own highlight: the map of the camera nearer the point (and within
            // reach of it) shows it brighter.
            let own_highlight = |p: &[f64; 2], x: &[f64; 3], y: &[f64; 3]| {
                let (da, db) = (distance(p, a), distance(p, b));
                let (near, nearer_is_brighter) = if db < da {
                    (db, t.brightens(x, y))
                } else {
                    (da, !t.brightens(x, y))
                };
                near < s.highlight_reach && nearer_is_brighter
            };
            // Which map shows a point brighter is judged on the colours as seen.
            let differs = logs
                .iter()
                .zip(&seen)
                .zip(&points)
                .map(|((l, seen), p)| {
                    l.zip(*seen).is_none_or(|((x, y), (sx, sy))| {
                        let tolerance = if s.highlight_reach > 0.0 && own_highlight(p, &sx, &sy) {
                            s.highlight_tolerance
                        } else {
                            s.tolerance
                        };
                        if s.gloss_tolerance > 0.0 {
                            let (common, colour) = t.split_residual(&x, &y);
                            colour > tolerance || common > s.gloss_tolerance
                        } else {
                            t.residual(&x, &y) > tolerance
                        }
                    })
                })
                .collect();
            (differs, t)
        }
    };
    WalkTest {
        points,
        differs,
        lanes: s.lanes.max(1),
        transfer,
        standing: Vec::new(),
        penalty: 0.0,
    }
}

/// Where a capture clipped a channel (`clipped[0]` for `x`'s, `clipped[1]` for `y`'s), the value
/// seen is only a lower bound of the colour, so the channel's residual under `t` (log colours,
/// [`log_color`]) is only bounded on one side (on neither where both clipped). Each such channel is
/// moved, within its bound, as near as it comes to the mean residual of the channels that did not
/// clip (to agreeing when all did), so that a clipped channel neither makes nor hides a change of
/// colour, and light common to the channels stays common.
pub fn unclip(t: &Transfer, (mut x, mut y): ColourPair, clipped: [[bool; 3]; 2]) -> ColourPair {
    let residual = |x: &[f64; 3], y: &[f64; 3], c: usize| y[c] - t.slope * x[c] - t.gain[c];
    let free: Vec<usize> = (0..3)
        .filter(|&c| !clipped[0][c] && !clipped[1][c])
        .collect();
    let target = if free.is_empty() {
        0.0
    } else {
        free.iter().map(|&c| residual(&x, &y, c)).sum::<f64>() / free.len() as f64
    };
    for c in 0..3 {
        let r = residual(&x, &y, c);
        // A brighter `x` lowers the residual, a brighter `y` raises it.
        let wanted = match clipped.map(|k| k[c]) {
            [false, false] => continue,
            [true, false] => target.min(r),
            [false, true] => target.max(r),
            [true, true] => target,
        };
        if wanted < r {
            x[c] = (y[c] - t.gain[c] - wanted) / t.slope;
        } else {
            y[c] += wanted - r;
        }
    }
    (x, y)
}

/// Both maps' mean colours around `p`, where both see it and no channel of either clipped
/// ([`clipped_channels`]).
fn unclipped_means(
    ma: &FloorMap,
    mb: &FloorMap,
    p: [f64; 2],
    level: f64,
) -> Option<([f32; 3], [f32; 3])> {
    ma.patch_mean(p)
        .zip(mb.patch_mean(p))
        .filter(|m| !clipped_channels(m, level).iter().flatten().any(|&c| c))
}

/// The channels of a point's two mean colours that reach `level` (none when `level` is 0).
fn clipped_channels((x, y): &([f32; 3], [f32; 3]), level: f64) -> [[bool; 3]; 2] {
    let at = |c: &[f32; 3]| c.map(|v| level > 0.0 && v as f64 >= level);
    [at(x), at(y)]
}

/// The two floor maps side by side (north up, 2 pixels per cell) over the area both cover, with
/// the test points of `walk` ([`test_walk`] of the two): green where the maps agree, red where
/// they differ.
pub fn pair_picture(ma: &FloorMap, mb: &FloorMap, walk: &WalkTest) -> RgbImage {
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
        for (&p, &differs) in walk.points.iter().zip(&walk.differs) {
            let c = if differs { [255, 0, 0] } else { [0, 255, 0] };
            let (i, j) = (
                (p[0] / m.cell).floor() as i64,
                (p[1] / m.cell).floor() as i64,
            );
            put(&mut out, i, j, c);
        }
    }
    out
}

/// A top-down picture of a house made from its viewpoints' floor maps: each floor point as the
/// nearest camera sees it, except within `skip` of a camera (its tripod), where the next nearest
/// is used when there is one.
pub struct TopDown {
    /// Each map's viewpoint, by its index among the scan's viewpoints.
    pub viewpoints: Vec<usize>,
    pub cameras: Vec<[f64; 2]>,
    pub maps: Vec<FloorMap>,
    pub skip: f64,
}

impl TopDown {
    /// The colour of world point `p`, or `None` where no map covers it.
    pub fn color_at(&self, p: [f64; 2]) -> Option<[u8; 3]> {
        self.color_among(p, |_| true)
    }

    /// The colour of world point `p` in the maps of the viewpoints `keep` says (by index among the
    /// scan's viewpoints), or `None` where none covers it.
    pub fn color_among(&self, p: [f64; 2], keep: impl Fn(usize) -> bool) -> Option<[u8; 3]> {
        // The nearest covering camera beyond `skip`, and the nearest covering one at all.
        let mut beyond: Option<(f64, [u8; 3])> = None;
        let mut any = beyond;
        for ((c, m), _) in self
            .cameras
            .iter()
            .zip(&self.maps)
            .zip(&self.viewpoints)
            .filter(|(_, v)| keep(**v))
        {
            let i = (p[0] / m.cell).floor() as i64 - m.i0;
            let j = (p[1] / m.cell).floor() as i64 - m.j0;
            if !((0..m.rgb.width() as i64).contains(&i) && (0..m.rgb.height() as i64).contains(&j))
            {
                continue;
            }
            let d = (c[0] - p[0]).hypot(c[1] - p[1]);
            let color = m.rgb.get_pixel(i as u32, j as u32).0;
            let nearer = |best: &Option<(f64, [u8; 3])>| best.is_none_or(|(b, _)| d < b);
            if d >= self.skip && nearer(&beyond) {
                beyond = Some((d, color));
            }
            if nearer(&any) {
                any = Some((d, color));
            }
        }
        beyond.or(any).map(|(_, c)| c)
    }
}

const MAGIC: &[u8; 4] = b"WFF2";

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

/// Reads a cached floor map of `viewpoint` written by [`write_cache`] with the same key.
pub(super) fn read_cache(
    path: &Path,
    key: u64,
    cell: f64,
    viewpoint: &Viewpoint,
) -> Option<FloorMap> {
    let bytes = std::fs::read(path).ok()?;
    let (head, rest) = bytes.split_at_checked(36)?;
    let word = |k: usize| -> [u8; 8] { head[k..k + 8].try_into().expect("8 bytes") };
    if &head[..4] != MAGIC || u64::from_le_bytes(word(4)) != key {
        return None;
    }
    let (i0, j0) = (i64::from_le_bytes(word(12)), i64::from_le_bytes(word(20)));
    let w = u16::from_le_bytes(head[28..30].try_into().ok()?) as u32;
    let h = u16::from_le_bytes(head[30..32].try_into().ok()?) as u32;
    let face_size = u32::from_le_bytes(head[32..36].try_into().ok()?);
    if rest.len() != w as usize * h as usize * 3 {
        return None;
    }
    let rgb = RgbImage::from_raw(w, h, rest.to_vec())?;
    let camera = (face_size > 0).then(|| Camera::of(viewpoint, face_size));
    Some(FloorMap {
        i0,
        j0,
        cell,
        rgb,
        camera,
    })
}

/// Writes a floor map under `key`, atomically.
pub(super) fn write_cache(path: &Path, key: u64, map: &FloorMap) -> Result<()> {
    let mut bytes = MAGIC.to_vec();
    bytes.extend_from_slice(&key.to_le_bytes());
    bytes.extend_from_slice(&map.i0.to_le_bytes());
    bytes.extend_from_slice(&map.j0.to_le_bytes());
    bytes.extend_from_slice(&(map.rgb.width() as u16).to_le_bytes());
    bytes.extend_from_slice(&(map.rgb.height() as u16).to_le_bytes());
    let face_size = map.camera.map_or(0, |c| c.face_size);
    bytes.extend_from_slice(&face_size.to_le_bytes());
    bytes.extend_from_slice(map.rgb.as_raw());
    crate::io::write_atomic(path, &bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The share of the walk's points where the two maps differ ([`test_walk`]).
    fn mismatch(ma: &FloorMap, mb: &FloorMap, a: [f64; 2], b: [f64; 2], s: &FloorSettings) -> f64 {
        test_walk(ma, mb, a, b, s).mismatch()
    }

    fn settings() -> FloorSettings {
        FloorSettings {
            cell: 0.04,
            step: 0.05,
            margin: 0.25,
            half_width: 0.12,
            lanes: 3,
            max_run: 0,
            tolerance: 0.1,
            photometric: None,
            gloss_tolerance: 0.0,
            highlight_reach: 0.0,
            highlight_tolerance: 0.2,
            texture_std: 0.0,
            texture_ncc: 0.0,
            plain_std: 0.0,
            clip_level: 0.0,
            pair_limit: 0.0,
            flight_slope: 0.0,
        }
    }

    /// Walks over the maps of 0.1 m cells: a test point every cell, 0.2 m left untested at each
    /// end, lanes 0.1 m either side.
    fn coarse() -> FloorSettings {
        FloorSettings {
            step: 0.1,
            margin: 0.2,
            half_width: 0.1,
            ..settings()
        }
    }

    /// [`coarse`], compared photometrically.
    fn coarse_photometric() -> FloorSettings {
        FloorSettings {
            photometric: Some(limits()),
            ..coarse()
        }
    }

    /// A 1 m x 1 m map of one colour with cell 0.1 m whose first cell is at the world origin.
    fn plain(color: [u8; 3]) -> FloorMap {
        FloorMap {
            i0: 0,
            j0: 0,
            cell: 0.1,
            rgb: RgbImage::from_pixel(10, 10, image::Rgb(color)),
            camera: None,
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
        let s = coarse();
        let same = plain([100, 100, 100]);
        let mut blocked = same.clone();
        for y in 3..=7 {
            blocked.rgb.put_pixel(6, y, image::Rgb([190, 100, 100]));
        }
        (s, [0.25, 0.55], [0.85, 0.55], same, blocked)
    }

    /// Two 6 m x 6 m maps of 0.1 m cells, camera B's floor exposed 1.3 times camera A's (grey 100
    /// and 130), cameras at (1.5, 3) and (4.5, 3), and along the walk between them (x from 1.6 to
    /// 4.5, y from 2.7 to 3.3) a brown strip that B sees `gain` times brighter.
    fn strip_pair(gain: f32) -> (FloorMap, FloorMap, [f64; 2], [f64; 2]) {
        let brown = [90.0f32, 60.0, 40.0];
        let on_strip = |x: u32, y: u32| (16..45).contains(&x) && (27..33).contains(&y);
        let map = |floor: f32, strip: [f32; 3]| FloorMap {
            i0: 0,
            j0: 0,
            cell: 0.1,
            rgb: RgbImage::from_fn(60, 60, |x, y| {
                let c = if on_strip(x, y) { strip } else { [floor; 3] };
                image::Rgb(c.map(|v| v.round() as u8))
            }),
            camera: None,
        };
        (
            map(100.0, brown),
            map(130.0, brown.map(|v| v * gain)),
            [1.5, 3.0],
            [4.5, 3.0],
        )
    }

    #[test]
    fn a_walk_whose_own_transfer_strays_from_the_pairs_fails() {
        let s = FloorSettings {
            pair_limit: 0.4,
            ..coarse_photometric()
        };
        let off = FloorSettings {
            pair_limit: 0.0,
            ..s
        };
        // The pair's transfer, fitted around the walk with the strip a quarter of its points,
        // carries A's grey 100 to B's 130.
        let (ma, mb, a, b) = strip_pair(2.4);
        let t = pair_transfer(&ma, &mb, a, b, &s, &limits()).unwrap();
        let y = t.slope * log_color([100.0; 3])[1] + t.gain[1];
        assert!((y - log_color([130.0; 3])[1]).abs() < 0.01, "{t:?}");
        // B sees the strip 2.4 times brighter, which the walk's own transfer carries over (every
        // tested point lies on the strip); the pair's says 1.3, 0.5 away in log units.
        let alone = test_walk(&ma, &mb, a, b, &off);
        assert_eq!(alone.mismatch(), 0.0);
        assert!(alone.clear(0.03, 3));
        let judged = test_walk(&ma, &mb, a, b, &s);
        assert_eq!(judged.penalty, PAIR_PENALTY);
        assert!(!judged.clear(0.03, 3));
        assert!(
            (judged.mismatch() - PAIR_PENALTY).abs() < 1e-12,
            "still a join candidate"
        );
        // Seen under the captures' own exposure, the strip passes with the limit.
        let (ma, mb, a, b) = strip_pair(1.3);
        let w = test_walk(&ma, &mb, a, b, &s);
        assert_eq!(w.penalty, 0.0);
        assert!(w.clear(0.03, 3), "{}", w.mismatch());
        // With fewer than 40 points on both maps (a strip of 3 x 20 cells: 18 patches, the walk's)
        // there is no pair's transfer to hold the walk to.
        let (ma, mb, a, b) = strip_pair(2.4);
        let strip = |m: &FloorMap| FloorMap {
            i0: 20,
            j0: 29,
            rgb: image::imageops::crop_imm(&m.rgb, 20, 29, 20, 3).to_image(),
            ..m.clone()
        };
        assert_eq!(
            pair_transfer(&strip(&ma), &strip(&mb), a, b, &s, &limits()),
            None
        );
        assert_eq!(test_walk(&strip(&ma), &strip(&mb), a, b, &s).penalty, 0.0);
        // The penalty adds to the share up to 0.999, and a walk whose every point differs stays
        // at 1.
        let of = |differing: usize| WalkTest {
            points: vec![[0.0, 0.0]; 10],
            differs: (0..10).map(|k| k < differing).collect(),
            lanes: 1,
            transfer: Transfer::IDENTITY,
            standing: Vec::new(),
            penalty: PAIR_PENALTY,
        };
        assert!((of(2).mismatch() - 0.5).abs() < 1e-12);
        assert_eq!(of(8).mismatch(), 0.999);
        assert_eq!(of(10).mismatch(), 1.0);
    }

    /// A 1.2 m square map with cell 0.04 m (30 x 30 cells) of planks: a dark joint (grey 60) in
    /// every third column, the rest grey 140; `across` turns the joints into rows.
    fn planks(across: bool) -> FloorMap {
        planks_of(
            if across {
                |_, y| y % 3 == 0
            } else {
                |x, _| x % 3 == 0
            },
            60,
        )
    }

    /// The same 30 x 30 map with joints of grey `joint` where `is_joint(x, y)`, grey 140 elsewhere.
    fn planks_of(is_joint: fn(u32, u32) -> bool, joint: u8) -> FloorMap {
        let rgb = RgbImage::from_fn(30, 30, |x, y| {
            image::Rgb(if is_joint(x, y) { [joint; 3] } else { [140; 3] })
        });
        FloorMap {
            i0: 0,
            j0: 0,
            cell: 0.04,
            rgb,
            camera: None,
        }
    }

    /// The texture test as our rule sets it, on 0.04 m cells, without `plain_std`.
    fn textured() -> FloorSettings {
        FloorSettings {
            cell: 0.04,
            texture_std: 10.0,
            texture_ncc: 0.2,
            ..settings()
        }
    }

    #[test]
    fn the_texture_test_tells_a_pattern_apart_from_its_light() {
        let s = textured();
        let p = [0.6, 0.6];
        let floor = planks(false);
        assert!(!texture_differs(&floor, &floor.clone(), p, &s));
        // The same planks under more light (a gain and light added to every channel) correlate.
        let mut lit = floor.clone();
        for px in lit.rgb.pixels_mut() {
            px.0 = px.0.map(|v| (v as f32 * 1.4 + 30.0).min(255.0) as u8);
        }
        assert!(!texture_differs(&floor, &lit, p, &s));
        // Joints across instead of along: the 5 x 5 patches' correlation is exactly 0.
        assert!(texture_differs(&floor, &planks(true), p, &s));
        // Without `plain_std`, a plain patch on either side is no evidence.
        let plain = FloorMap {
            rgb: RgbImage::from_pixel(30, 30, image::Rgb([113; 3])),
            ..floor.clone()
        };
        assert!(!texture_differs(&floor, &plain, p, &s));
        assert!(!texture_differs(&plain, &floor, p, &s));
        // Nor is a faint one: joints of grey 130, a standard deviation of 10 x 0.4 = 4, below 10,
        // against planks across (which the 0 correlation would fail).
        let faint = planks_of(|x, _| x % 3 == 0, 130);
        assert!(!texture_differs(&faint, &planks(true), p, &s));
        assert!(!texture_differs(&planks(true), &faint, p, &s));
        // Nor is a patch that runs off a map: cell 1 of 30 (x = 0.06) is 2 cells from the edge,
        // as a 5 x 5 square needs; cell 28 (x = 1.14) is not, cell 27 is.
        let across = planks(true);
        assert!(!texture_differs(&floor, &across, [0.02, 0.6], &s));
        assert!(texture_differs(&floor, &across, [0.1, 0.6], &s));
        assert!(!texture_differs(&floor, &across, [1.14, 0.6], &s));
        assert!(texture_differs(&floor, &across, [1.1, 0.6], &s));
        // The patch around cell (15, 15) has one joint in its 5 columns: a standard deviation of
        // 80 x 0.4 = 32. Asked for more, the planks are plain.
        let std = |texture_std| FloorSettings { texture_std, ..s };
        assert!(texture_differs(&floor, &planks(true), p, &std(31.9)));
        assert!(!texture_differs(&floor, &planks(true), p, &std(32.1)));
        // Joints one column over (columns 13 and 16 of the square against 15): a correlation of
        // -1 / sqrt(6) = -0.408 by hand, so they differ below a least correlation above it.
        let shifted = planks_of(|x, _| x % 3 == 1, 60);
        let ncc = |texture_ncc| FloorSettings { texture_ncc, ..s };
        assert!(texture_differs(&floor, &shifted, p, &ncc(-0.40)));
        assert!(!texture_differs(&floor, &shifted, p, &ncc(-0.42)));
    }

    #[test]
    fn a_plain_patch_where_the_other_map_shows_texture_differs() {
        let p = [0.6, 0.6];
        let floor = planks(false);
        // A patch of two greys 3 apart, 112 and 115 by column (2 and 3 of its 5 columns): its
        // standard deviation is 3 x sqrt(0.4 x 0.6) = 1.470 by hand, plainer than 1.5, against
        // the planks' 32.
        let smooth = FloorMap {
            rgb: RgbImage::from_fn(30, 30, |x, _| {
                image::Rgb([if x % 2 == 0 { 112 } else { 115 }; 3])
            }),
            ..floor.clone()
        };
        let s = FloorSettings {
            plain_std: 1.5,
            ..textured()
        };
        assert!(texture_differs(&floor, &smooth, p, &s));
        assert!(texture_differs(&smooth, &floor, p, &s));
        // Just under its standard deviation it is textured enough, and without the setting a
        // plain patch is no evidence.
        assert!(!texture_differs(
            &floor,
            &smooth,
            p,
            &FloorSettings {
                plain_std: 1.46,
                ..s
            }
        ));
        assert!(!texture_differs(&floor, &smooth, p, &textured()));
        // Two plain patches, or a faint one (standard deviation 4) against the planks: none.
        assert!(!texture_differs(&smooth, &smooth.clone(), p, &s));
        let faint = planks_of(|x, _| x % 3 == 0, 130);
        assert!(!texture_differs(&faint, &floor, p, &s));
    }

    #[test]
    fn the_texture_test_judges_only_where_both_cameras_resolve_the_floor() {
        let s = textured();
        let camera = |xy, face_size| Camera {
            xy,
            height: 1.5,
            face_size,
        };
        // By hand: 2 m from a camera 1.5 m up with 512-pixel faces, a pixel spans
        // pi/2 / 512 rad x (4 + 2.25) / 1.5 m per rad = 0.012783 m of floor; right under it,
        // 2.25 / 1.5 = 1.5 m per rad, so 0.0046019 m.
        let mut floor = planks(false);
        floor.camera = Some(camera([-1.4, 0.6], 512));
        assert!((floor.footprint([0.6, 0.6]) - 0.0127832).abs() < 1e-6);
        assert!((floor.footprint([-1.4, 0.6]) - 0.0046019).abs() < 1e-6);
        let mut across = planks(true);
        across.camera = Some(camera([2.6, 0.6], 512));
        assert!(texture_differs(&floor, &across, [0.6, 0.6], &s));
        // 64-pixel faces resolve 0.102 m there, coarser than a cell: no judgement.
        across.camera = Some(camera([2.6, 0.6], 64));
        assert!(!texture_differs(&floor, &across, [0.6, 0.6], &s));
        assert!(!texture_differs(&across, &floor, [0.6, 0.6], &s));
    }

    #[test]
    fn a_walk_whose_colours_agree_fails_on_its_texture() {
        // Over 3 x 3 cells the joints along and across have the same mean colour (one joint in
        // three cells), so only the texture test tells them apart.
        let (along, across) = (planks(false), planks(true));
        let (a, b) = ([0.2, 0.6], [1.0, 0.6]);
        let textured = FloorSettings {
            margin: 0.2,
            half_width: 0.08,
            ..textured()
        };
        let colour_only = FloorSettings {
            texture_std: 0.0,
            ..textured
        };
        assert_eq!(mismatch(&along, &across, a, b, &colour_only), 0.0);
        assert_eq!(mismatch(&along, &across, a, b, &textured), 1.0);
        assert_eq!(mismatch(&along, &along.clone(), a, b, &textured), 0.0);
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

    fn limits() -> TransferLimits {
        TransferLimits {
            max_gain: 1.0,
            max_balance: 0.15,
            max_slope: 0.3,
        }
    }

    /// Colours spread over the range a floor has, as log colours.
    fn spread(n: usize) -> Vec<[f64; 3]> {
        (0..n)
            .map(|k| {
                let t = k as f32 / n as f32;
                log_color([60.0 + 150.0 * t, 50.0 + 120.0 * t, 40.0 + 100.0 * (1.0 - t)])
            })
            .collect()
    }

    #[test]
    fn the_transfer_fit_recovers_a_capture_difference_despite_a_third_of_outliers() {
        let want = Transfer {
            slope: 1.12,
            gain: [0.35, 0.3, 0.22],
        };
        let x = spread(60);
        let mut pairs: Vec<([f64; 3], [f64; 3])> = x
            .iter()
            .map(|x| {
                (
                    *x,
                    std::array::from_fn(|c| want.slope * x[c] + want.gain[c]),
                )
            })
            .collect();
        for (k, p) in pairs.iter_mut().enumerate().filter(|(k, _)| k % 3 == 0) {
            // Another surface: far off in every channel.
            p.1 = [1.0 + k as f64 * 0.01, -1.2, 0.8];
        }
        let t = Transfer::fit(&pairs, 0.1, &limits());
        // The ridge towards slope 1 costs a little of it.
        assert!((t.slope - want.slope).abs() < 0.01, "{t:?}");
        for c in 0..3 {
            assert!((t.gain[c] - want.gain[c]).abs() < 0.01, "{t:?}");
        }
        // The inliers are left within a hundredth, the outliers keep their residual.
        assert!(
            pairs[1..]
                .iter()
                .step_by(3)
                .all(|(x, y)| t.residual(x, y) < 0.01)
        );
        assert!(pairs.iter().step_by(3).all(|(x, y)| t.residual(x, y) > 0.5));
    }

    #[test]
    fn the_transfer_stays_within_what_captures_differ_by() {
        let x = spread(20);
        // Twice the exposure range, and a colour cast far beyond white balance.
        let pairs: Vec<([f64; 3], [f64; 3])> = x
            .iter()
            .map(|x| (*x, [x[0] + 2.5, x[1] + 2.0, x[2] + 0.3]))
            .collect();
        let t = Transfer::fit(&pairs, 0.1, &limits());
        assert_eq!(t.gain[1], 1.0);
        assert!(
            (t.gain[0] - 1.15).abs() < 1e-12 && (t.gain[2] - 0.85).abs() < 1e-12,
            "{t:?}"
        );
        assert!(t.slope <= 1.3 && t.slope >= 1.0 / 1.3);
        // One plain colour says nothing of the slope: it stays 1.
        let plain = vec![(log_color([100.0; 3]), log_color([150.0; 3])); 10];
        let t = Transfer::fit(&plain, 0.1, &limits());
        assert!((t.slope - 1.0).abs() < 1e-9, "{t:?}");
    }

    #[test]
    fn a_highlight_is_light_added_to_every_channel_and_a_colour_change_is_not() {
        let t = Transfer::IDENTITY;
        let x = log_color([100.0, 60.0, 30.0]);
        // 40 of 255 added to each channel: linear t = (0.392, 0.235, 0.118), r = 0.157 each;
        // common 0.157 / (0.248 + 0.1) = 0.450, no colour change.
        let y = log_color([140.0, 100.0, 70.0]);
        let (common, colour) = t.split_residual(&x, &y);
        assert!(
            (common - 0.15686 / (0.24837 + LOG_FLOOR)).abs() < 1e-4,
            "{common}"
        );
        assert!(colour < 1e-9, "{colour}");
        // Red up, blue down: nothing common; the largest relative change is blue's
        // (40 / 255) / (30 / 255 + 0.1) = 0.1569 / 0.2176.
        let y = log_color([140.0, 60.0, 0.0]);
        let (common, colour) = t.split_residual(&x, &y);
        assert_eq!(common, 0.0);
        assert!(
            (colour - (30.0 / 255.0) / (30.0 / 255.0 + LOG_FLOOR)).abs() < 1e-4,
            "{colour}"
        );
    }

    #[test]
    fn photometric_comparison_forgives_exposure_and_not_an_obstacle() {
        // A 2 m x 1 m plain floor, a walk along y = 0.55 with test points at x = 0.45 .. 1.25
        // (cells 4 to 12, 9 positions on 3 lanes).
        let s = coarse_photometric();
        let (a, b) = ([0.25, 0.55], [1.45, 0.55]);
        let floor = FloorMap {
            i0: 0,
            j0: 0,
            cell: 0.1,
            rgb: RgbImage::from_pixel(20, 10, image::Rgb([100, 100, 100])),
            camera: None,
        };
        // The same floor one stop brighter (a gain of 2, within the limits).
        let mut brighter = floor.clone();
        brighter
            .rgb
            .pixels_mut()
            .for_each(|p| p.0 = p.0.map(|v| v * 2));
        let absolute = FloorSettings {
            photometric: None,
            ..s
        };
        assert_eq!(mismatch(&floor, &brighter, a, b, &absolute), 1.0);
        assert_eq!(mismatch(&floor, &brighter, a, b, &s), 0.0);
        // An obstacle over cells 9 and 10 in one map only: the positions in cells 8 to 11 have it
        // in their 3x3 neighbourhood, 4 of 9.
        let mut blocked = brighter.clone();
        for y in 0..10 {
            for x in 9..=10 {
                blocked.rgb.put_pixel(x, y, image::Rgb([60, 190, 40]));
            }
        }
        let m = mismatch(&floor, &blocked, a, b, &s);
        assert!((m - 4.0 / 9.0).abs() < 1e-12, "{m}");
    }

    #[test]
    fn a_clipped_channel_moves_within_its_bound_to_the_others_residual() {
        let t = Transfer {
            slope: 1.0,
            gain: [-0.3; 3],
        };
        let residuals = |(x, y): ColourPair| -> [f64; 3] {
            std::array::from_fn(|c| y[c] - t.slope * x[c] - t.gain[c])
        };
        let close = |a: [f64; 3], b: [f64; 3]| a.iter().zip(&b).all(|(a, b)| (a - b).abs() < 1e-12);
        const NONE: [bool; 3] = [false; 3];
        const RED: [bool; 3] = [true, false, false];
        const RED_GREEN: [bool; 3] = [true, true, false];
        // Residuals 0.1, 0.1 and -0.05: blue's, which did not clip, is the target.
        let seen = ([0.5, 0.5, 0.2], [0.3, 0.3, -0.15]);
        assert!(close(residuals(seen), [0.1, 0.1, -0.05]));
        // Red and green clipped in x: x may be brighter, which lowers their residuals to blue's.
        let (x, y) = unclip(&t, seen, [RED_GREEN, NONE]);
        assert!(close(x, [0.65, 0.65, 0.2]) && y == seen.1, "{x:?} {y:?}");
        // Clipped in y instead, they may only rise: nothing moves.
        assert_eq!(unclip(&t, seen, [NONE, RED_GREEN]), seen);
        // Red's residual -0.2 below the target of green's and blue's (0.025): y darker than x,
        // which could only be brighter, stays so. A clipped capture never hides a darker colour.
        let darker = ([0.5, 0.5, 0.2], [0.0, 0.3, -0.15]);
        assert_eq!(unclip(&t, darker, [RED, NONE]), darker);
        // Clipped in y, the darker red rises to the target.
        let (x, y) = unclip(&t, darker, [NONE, RED]);
        assert!(close(residuals((x, y)), [0.025, 0.1, -0.05]) && x == darker.0);
        // Clipped in both, either way.
        assert!(close(
            residuals(unclip(&t, seen, [RED_GREEN; 2])),
            [-0.05; 3]
        ));
        assert!(close(
            residuals(unclip(&t, darker, [RED_GREEN; 2])),
            [-0.05, -0.05, -0.05]
        ));
        // Every channel clipped somewhere: the target is agreement. Clipped in x, blue may only
        // fall; red and green clipped in x and blue in y, all agree.
        assert!(close(
            residuals(unclip(&t, seen, [[true; 3], NONE])),
            [0.0, 0.0, -0.05]
        ));
        let blue = [false, false, true];
        assert!(close(
            residuals(unclip(&t, seen, [RED_GREEN, blue])),
            [0.0; 3]
        ));
        assert!(close(residuals(unclip(&t, seen, [[true; 3]; 2])), [0.0; 3]));
        // A tone exponent: x moves by the residual over the slope.
        let steep = Transfer {
            slope: 1.25,
            gain: [-0.3; 3],
        };
        let r = |(x, y): ColourPair, c: usize| y[c] - steep.slope * x[c] - steep.gain[c];
        let (x, y) = unclip(&steep, seen, [RED_GREEN, NONE]);
        let target = r(seen, 2);
        assert!((r((x, y), 0) - target).abs() < 1e-12 && (r((x, y), 1) - target).abs() < 1e-12);
        assert!(x[0] > seen.0[0] && x[2] == seen.0[2] && y == seen.1);
    }

    /// A 3 m x 1 m floor (0.1 m cells) of pale planks with dark ones over columns 3 to 5 and 15
    /// to 17 (their range pins the transfer's tone exponent), a rug over columns 8 to 12 seen by a camera exposed brighter:
    /// its red and green clip at 255. The other camera's map is the same floor
    /// 0.6 times as bright in `value / 255 + 0.1` (what [`log_color`] takes the log of), with
    /// `dark` over columns 9 to 11.
    fn clipped_rug(dark: Option<[f32; 3]>) -> (FloorMap, FloorMap) {
        clipped_rug_over(8..=12, dark)
    }

    /// [`clipped_rug`] with the rug over `columns`.
    fn clipped_rug_over(
        columns: std::ops::RangeInclusive<u32>,
        dark: Option<[f32; 3]>,
    ) -> (FloorMap, FloorMap) {
        let rug = [340.0f32, 330.0, 120.0];
        let wood = |x: u32| {
            if (3..=5).contains(&x) || (15..=17).contains(&x) {
                [30.0f32, 25.0, 20.0]
            } else {
                [235.0, 205.0, 160.0]
            }
        };
        let seen = |c: [f32; 3]| image::Rgb(c.map(|v| v.min(255.0).round() as u8));
        let dimmer = |c: [f32; 3]| seen(c.map(|v| ((v / 255.0 + 0.1) * 0.6 - 0.1) * 255.0));
        let map = |colour: &dyn Fn(u32) -> image::Rgb<u8>| FloorMap {
            i0: 0,
            j0: 0,
            cell: 0.1,
            rgb: RgbImage::from_fn(30, 10, |x, _| colour(x)),
            camera: None,
        };
        let on_rug = |x: u32| columns.contains(&x);
        let bright = map(&|x| seen(if on_rug(x) { rug } else { wood(x) }));
        let dim = map(&|x| match dark {
            Some(d) if (9..=11).contains(&x) => seen(d),
            _ => dimmer(if on_rug(x) { rug } else { wood(x) }),
        });
        (bright, dim)
    }

    #[test]
    fn a_rug_that_clipped_in_one_capture_agrees_and_a_darker_patch_on_it_does_not() {
        // A walk along y = 0.55 with test points in cells 4 to 22 on 3 lanes; the rug fills the
        // neighbourhoods of cells 9 to 11, the planks alone those of 12 of the 19.
        let plain = coarse_photometric();
        let (a, b) = ([0.25, 0.55], [2.45, 0.55]);
        let on_rug = |w: &WalkTest| -> Vec<bool> {
            w.points
                .iter()
                .zip(&w.differs)
                .filter(|(p, _)| (9..=11).contains(&((p[0] / 0.1).floor() as i64)))
                .map(|(_, &d)| d)
                .collect()
        };
        for gloss_tolerance in [0.0, 1.0] {
            let s = FloorSettings {
                gloss_tolerance,
                ..plain
            };
            let clip = FloorSettings {
                clip_level: 250.0,
                ..s
            };
            let (bright, dim) = clipped_rug(None);
            let seen = test_walk(&bright, &dim, a, b, &s);
            assert_eq!(on_rug(&seen), [true; 9], "gloss {gloss_tolerance}");
            let judged = test_walk(&bright, &dim, a, b, &clip);
            assert_eq!(on_rug(&judged), [false; 9], "gloss {gloss_tolerance}");
            // The floor off the rug, fitted on, agrees either way.
            let off_rug = |w: &WalkTest| {
                w.points
                    .iter()
                    .zip(&w.differs)
                    .filter(|(p, _)| p[0] < 0.7)
                    .all(|(_, &d)| !d)
            };
            assert!(off_rug(&seen) && off_rug(&judged));
            // Either map's clipped channels: the same.
            assert_eq!(on_rug(&test_walk(&dim, &bright, b, a, &clip)), [false; 9]);
            // A patch darker in red and green only, where those clipped in the brighter map:
            // still a difference.
            let (bright, dim) = clipped_rug(Some([20.0, 20.0, 62.0]));
            assert_eq!(
                on_rug(&test_walk(&bright, &dim, a, b, &clip)),
                [true; 9],
                "gloss {gloss_tolerance}"
            );
        }
    }

    /// Where most of a walk's points clipped, a transfer fitted on all of them is pulled towards
    /// the rug's (a tone exponent of 1.23): fitted on the points that did not clip, it stays near
    /// the planks' own (1, and a gain of ln 0.6), and the rug agrees.
    #[test]
    fn a_walk_mostly_over_a_clipped_rug_is_fitted_on_its_planks() {
        let s = FloorSettings {
            gloss_tolerance: 1.0,
            clip_level: 250.0,
            ..coarse_photometric()
        };
        let (a, b) = ([0.25, 0.55], [2.45, 0.55]);
        let (bright, dim) = clipped_rug_over(8..=20, None);
        let walk = test_walk(&bright, &dim, a, b, &s);
        let t = walk.transfer;
        assert!((t.slope - 1.0).abs() < 0.1, "{t:?}");
        // Only at the rug's edges, where a patch's mean mixes clipped cells with others (and
        // reaches no clip level), may a point differ.
        let cell = |p: &[f64; 2]| (p[0] / 0.1).floor() as i64;
        let differing: Vec<i64> = walk
            .points
            .iter()
            .zip(&walk.differs)
            .filter(|(_, d)| **d)
            .map(|(p, _)| cell(p))
            .collect();
        assert!(
            differing.iter().all(|c| [7, 8, 20, 21].contains(c)),
            "{differing:?}"
        );
    }

    #[test]
    fn the_pair_picture_marks_the_differing_points() {
        let (s, a, b, same, blocked) = column_blocked();
        let pic = pair_picture(&same, &blocked, &test_walk(&same, &blocked, a, b, &s));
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
        let v = camera([1.0, 1.0, 1.5], 0.2);
        let m = FloorMap::project(&face_coloured_skybox(), &v, 1.0, 0.1);
        assert!(m.camera.is_some_and(|c| c.face_size > 0));
        write_cache(&path, 7, &m).unwrap();
        assert_eq!(read_cache(&path, 7, 0.1, &v), Some(m.clone()));
        assert_eq!(read_cache(&path, 8, 0.1, &v), None);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
        assert_eq!(read_cache(&path, 7, 0.1, &v), None);
        // A cache of the format before the camera (magic WFF1) is not read.
        let mut old = bytes.clone();
        old[..4].copy_from_slice(b"WFF1");
        std::fs::write(&path, &old).unwrap();
        assert_eq!(read_cache(&path, 7, 0.1, &v), None);
        // A map without a camera reads back without one.
        let bare = FloorMap { camera: None, ..m };
        write_cache(&path, 7, &bare).unwrap();
        assert_eq!(read_cache(&path, 7, 0.1, &v), Some(bare));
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

    #[test]
    fn walk_points_spread_the_lanes_evenly_across_the_body() {
        let s = FloorSettings {
            step: 0.5,
            margin: 0.5,
            half_width: 0.2,
            lanes: 5,
            ..settings()
        };
        // Along +x the left of the walk is +y; steps at x = 0.5, 1.0, 1.5.
        let p = walk_points([0.0, 0.0], [2.0, 0.0], &s);
        assert_eq!(p.len(), 15);
        let close = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]) < 1e-12;
        assert!(close(p[0], [0.5, -0.2]), "{:?}", p[0]);
        assert!(close(p[1], [0.5, -0.1]), "{:?}", p[1]);
        assert!(close(p[5 + 2], [1.0, 0.0]), "{:?}", p[7]);
        assert!(close(p[2 * 5 + 4], [1.5, 0.2]), "{:?}", p[14]);
        let centre = walk_points([0.0, 0.0], [2.0, 0.0], &FloorSettings { lanes: 1, ..s });
        assert_eq!(centre.len(), 3);
        assert!(centre.iter().all(|p| p[1].abs() < 1e-12));
    }

    #[test]
    fn a_run_of_differing_points_along_one_lane_fails_the_walk() {
        // 10 steps on 3 lanes; lane 2 differs at steps 4, 5 and 6, lane 0 at steps 1, 3 and 8.
        let mut differs = vec![false; 30];
        for k in [4, 5, 6] {
            differs[k * 3 + 2] = true;
        }
        for k in [1, 3, 8] {
            differs[k * 3] = true;
        }
        let walk = WalkTest {
            points: vec![[0.0, 0.0]; 30],
            differs,
            lanes: 3,
            transfer: Transfer::IDENTITY,
            standing: Vec::new(),
            penalty: 0.0,
        };
        assert!((walk.mismatch() - 0.2).abs() < 1e-12);
        assert_eq!(walk.longest_run(), 3);
        // Read as one lane, the points of a step are neighbours: no run of three there.
        let one_lane = WalkTest {
            lanes: 1,
            ..walk.clone()
        };
        assert_eq!(one_lane.longest_run(), 1);
        assert!(walk.clear(0.2, 0));
        assert!(walk.clear(0.2, 4));
        assert!(!walk.clear(0.2, 3));
        assert!(!walk.clear(0.19, 0));
    }

    #[test]
    fn a_cameras_own_highlight_is_forgiven_near_it_and_nowhere_else() {
        // A 4 m x 1 m grey floor with cells of 0.1 m; a walk along y = 0.55 from A (x = 0.25) to
        // B (x = 3.25), test points at x = 0.45 .. 3.05 on 3 lanes (27 steps).
        let s = FloorSettings {
            gloss_tolerance: 1.0,
            ..coarse_photometric()
        };
        let (a, b) = ([0.25, 0.55], [3.25, 0.55]);
        let floor = FloorMap {
            i0: 0,
            j0: 0,
            cell: 0.1,
            rgb: RgbImage::from_pixel(40, 10, image::Rgb([100, 100, 100])),
            camera: None,
        };
        // A warm highlight over the cells from x = 2.7 on. In linear units against the grey
        // (100 / 255 = 0.392) it adds (0.365, 0.314, 0.275): 0.275 to every channel and a colour
        // change of (0.365 - 0.275) / (0.392 + 0.1) = 0.183 in red. A test point's 3x3 mean holds
        // 3, 6 or 9 of its cells from cell 26, 27 and 28 on: colour changes of 0.061, 0.122 and
        // 0.183, so the points from x = 2.75 on (4 steps, all 0.8 m or nearer to B) differ under
        // the tolerance of 0.1 and not under the highlight's 0.2.
        let mut lit = floor.clone();
        for y in 0..10 {
            for x in 27..40 {
                lit.rgb.put_pixel(x, y, image::Rgb([193, 180, 170]));
            }
        }
        let differing = |ma: &FloorMap, mb: &FloorMap, s: &FloorSettings| {
            let w = test_walk(ma, mb, a, b, s);
            assert_eq!(w.points.len(), 81);
            w.differs.iter().filter(|&&d| d).count()
        };
        assert_eq!(differing(&floor, &lit, &s), 12);
        let forgiving = FloorSettings {
            highlight_reach: 0.8,
            highlight_tolerance: 0.2,
            texture_std: 0.0,
            texture_ncc: 0.0,
            ..s
        };
        // B's own map is the brighter one near B: its highlight.
        assert_eq!(differing(&floor, &lit, &forgiving), 0);
        // The brighter map near B is A's: not B's highlight, still a difference (judged against
        // the brighter colour carried over, the point at x = 2.75 with 6 of 9 cells no longer
        // differs; those from x = 2.85 on do).
        assert_eq!(differing(&lit, &floor, &forgiving), 9);
        // Within 0.35 m of B are only the steps at x = 2.95 and 3.05: those at 2.75 and 2.85
        // still differ.
        let short = FloorSettings {
            highlight_reach: 0.35,
            ..forgiving
        };
        assert_eq!(differing(&floor, &lit, &short), 6);
    }

    #[test]
    fn a_flights_surface_climbs_over_its_share_of_the_walk_at_either_end() {
        // A flight taking 0.4 of the walk: at B's end it starts at 0.6, at A's it ends at 0.4.
        let close = |x: f64, y: f64| (x - y).abs() < 1e-12;
        let f = 0.4;
        for (t, ramp, at_b, at_a) in [
            (-0.1, 0.0, 0.0, 0.0),
            (0.0, 0.0, 0.0, 0.0),
            (0.2, 0.2, 0.0, 0.5),
            (0.4, 0.4, 0.0, 1.0),
            (0.6, 0.6, 0.0, 1.0),
            (0.8, 0.8, 0.5, 1.0),
            (1.0, 1.0, 1.0, 1.0),
            (1.2, 1.0, 1.0, 1.0),
        ] {
            assert!(close(Profile::Ramp.climbed(t, f), ramp), "ramp at {t}");
            assert!(
                close(Profile::FlightAtB.climbed(t, f), at_b),
                "flight at B at {t}"
            );
            assert!(
                close(Profile::FlightAtA.climbed(t, f), at_a),
                "flight at A at {t}"
            );
        }
    }
}

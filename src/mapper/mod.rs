//! The mapper: a reachability graph from images (thesis chapter 3, Algorithms 1 and 2).
//!
//! Per viewpoint, the 8 views 45 degrees apart are cut from the skybox; each view gets its objects
//! (from an object source, sorted left to right so the 8 views read as one panorama) and its SIFT
//! descriptors. Two viewpoints are navigable when they are at most `max_distance` apart, their views
//! in the direction from one to the other (and back) share objects (Algorithm 1) and match by SIFT
//! (Algorithm 2). The graph is written in Matterport's connectivity format.

pub mod detect;
pub mod eval;
pub mod features;
pub mod floor;
pub mod pipeline;

use std::collections::HashMap;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::matterport::{self, Viewpoint};
use crate::views::VIEWS_PER_VIEWPOINT;
pub use features::{ViewFeatures, ViewpointFeatures};

/// How a condition's two directions (from A towards B, and from B towards A) combine.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Directions {
    /// Both directions must pass (the thesis's Algorithms 1 and 2).
    #[default]
    Both,
    /// One direction is enough.
    Either,
}

impl Directions {
    fn pass(self, ok: [bool; 2]) -> bool {
        match self {
            Directions::Both => ok[0] && ok[1],
            Directions::Either => ok[0] || ok[1],
        }
    }
}

/// How the free-floor test compares two floor maps (see `mapper::floor`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FloorCompare {
    /// Colours as they are.
    #[default]
    Absolute,
    /// Colours after a per-pair photometric transfer fitted on the walk.
    Photometric,
}

/// The mapper's settings (`configs/mapper.json`); the defaults are the thesis's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapperConfig {
    /// Condition 1: the largest 2D distance between navigable viewpoints (m).
    pub max_distance: f64,
    /// Condition 2 (Algorithm 1): require the object similarity.
    pub use_objects: bool,
    /// Object similarity needed (`object_directions` says in which directions).
    pub object_threshold: f64,
    pub object_directions: Directions,
    /// Condition 3 (Algorithm 2): require the SIFT similarity.
    pub use_sift: bool,
    /// Lowe's ratio for the SIFT matches.
    pub sift_ratio: f32,
    /// More than this many good matches means similar (`sift_directions` says in which).
    pub sift_min_matches: usize,
    pub sift_directions: Directions,
    /// Our condition 4 (not the thesis's): the floor along the walk looks the same from both ends
    /// (`floor::WalkTest::clear` under `floor_max_mismatch` and `floor_max_run`). See
    /// `mapper::floor`.
    pub use_floor: bool,
    /// The largest share of test points where the two floor maps may differ.
    pub floor_max_mismatch: f64,
    /// A point differs when a colour channel differs by more than this: a fraction of 255
    /// (`floor_compare` absolute) or in log units after the fitted transfer (photometric).
    pub floor_tolerance: f64,
    /// How the two floor maps are compared: `absolute` colours (every panorama exposed alike), or
    /// `photometric` (each exposed on its own: a bounded transfer fitted on the walk first).
    pub floor_compare: FloorCompare,
    /// Photometric bounds: the largest |log gain| (exposure), |log gain| of red or blue against
    /// green (white balance), and tone exponent deviation (slope in [1/(1+s), 1+s]).
    pub floor_max_gain: f64,
    pub floor_max_balance: f64,
    pub floor_max_slope: f64,
    /// Photometric only, when positive: a brightening common to all channels (a glossy highlight)
    /// is judged against this relative tolerance apart from the colour (`floor_tolerance`).
    pub floor_gloss_tolerance: f64,
    /// Photometric only, when positive: points within this distance (m) of the camera whose own
    /// map shows them brighter (its glossy highlight) are judged against
    /// `floor_highlight_tolerance` instead of `floor_tolerance`.
    pub floor_highlight_reach: f64,
    pub floor_highlight_tolerance: f64,
    /// When positive, the texture test: a point of a level walk also differs where both floor
    /// maps resolve the floor there to a cell and show texture around it (grey standard
    /// deviation above `floor_texture_std`, in grey levels of 0 to 255) that correlates less than
    /// `floor_texture_ncc` (-1 to 1; `mapper::floor::FloorSettings`).
    pub floor_texture_std: f64,
    pub floor_texture_ncc: f64,
    /// With the texture test, when positive: a point also differs where both maps resolve the
    /// floor to a cell, one shows texture and the other's grey standard deviation over the same
    /// square is below this (`mapper::floor::FloorSettings::plain_std`).
    pub floor_plain_std: f64,
    /// A floor point's colour channel whose mean reaches this level (of 255) clipped in that
    /// capture (0: none judged so; `mapper::floor::FloorSettings::clip_level`).
    pub floor_clip_level: f64,
    /// Photometric only, when positive: a level walk fails where the transfer fitted on its own
    /// points carries its colours further than this (log units) from the transfer fitted on the
    /// floor both cameras see around it; the joins then rank it as if `PAIR_PENALTY` (0.3) more of
    /// its points differed, which fails it while `floor_max_mismatch` is below that
    /// (`mapper::floor::FloorSettings::pair_limit`). Ignored by `floor_compare: absolute`.
    pub floor_pair_limit: f64,
    /// Half the width of the walking body (m): the lanes of test points span this far aside.
    pub floor_half_width: f64,
    /// Lanes of test points across the body (at least 1).
    pub floor_lanes: usize,
    /// When positive, a walk also fails where one lane has this many differing points in a row.
    pub floor_max_run: usize,
    /// Distance between test points along the walk (m).
    pub floor_step: f64,
    /// Floor left untested at each end (m), under the cameras.
    pub floor_margin: f64,
    /// Side of a floor-map cell (m); points are compared as the mean of 3x3 cells.
    pub floor_cell: f64,
    /// Two viewpoints whose floors (camera height minus `height`) differ by more than this (m)
    /// stand on different floors: the free-floor test fails them (and they are never joined),
    /// unless the stairs test below judges them.
    pub floor_max_step: f64,
    /// Ours, with the free-floor test: two viewpoints whose floors differ by more than
    /// `floor_max_step` and at most this (m), climbing at most `stairs_max_slope` (height over
    /// horizontal distance), are judged by the free-floor test along the sloped walk between
    /// their floors (a flight of stairs): the test points rise from one floor to the other (along
    /// the ramp between them, or with `stairs_flight_slope` a flight at either end), each panorama
    /// is sampled where it sees that point, and the walk is clear as a level one is (see
    /// `mapper::floor::test_sloped_walk`). 0 turns it off.
    pub stairs_max_climb: f64,
    pub stairs_max_slope: f64,
    /// The sloped walk is clear when at most this share of its points differ and, when
    /// `stairs_max_run` is positive, no lane has that many differing points in a row (a riser
    /// seen by one camera and the tread by the other scatters differences along a flight).
    pub stairs_max_mismatch: f64,
    pub stairs_max_run: usize,
    /// The sloped walk is judged only when at least this much of it (m) lies between the
    /// untested `floor_margin`s at its ends: a shorter walk is no evidence either way, and its
    /// pair is neither kept nor joined.
    pub stairs_min_judged: f64,
    /// When positive, the sloped walk also fails where one lane has this many points in a row
    /// with something standing across the walk (a rail or a wall that both cameras see at every
    /// height above the point, `floor::WalkTest::standing`), and `connect_components` takes such
    /// a climb only where no other candidate joins its pieces.
    pub stairs_max_standing: usize,
    /// Ours: a flight is entered from a floor below it at its foot, so of the climbs the stairs
    /// test keeps from a viewpoint down to one floor (partners within `floor_max_step` of each
    /// other), only the one of least mismatch (then least distance) stays navigable; the others
    /// stay joinable (`connect_components` takes one where nothing else joins the pieces). On
    /// the 90 real Matterport3D graphs, 72% of the viewpoints with a climb down have one partner
    /// below, and the rule would drop 1.8% of their edges (`docs/RESULTS.md`).
    pub stairs_one_foot: bool,
    /// Ours: the same for climbs up. A flight is left at its head onto the floor above, so of the
    /// climbs kept from a viewpoint up to one floor only the least mismatched (then shortest) stays
    /// navigable; the others stay joinable. On the real graphs 67% of the viewpoints with a climb
    /// up have one partner above (`scripts/reproduce/one_foot_real.py`).
    pub stairs_one_head: bool,
    /// Ours, with `stairs_one_foot` or `stairs_one_head`: a flight runs on through its stops, so
    /// where a viewpoint also has a judged climb the other way (the least mismatched one is the
    /// line's other side), the climb kept to a floor is the one pointing most nearly opposite it
    /// (then the least mismatched); without one, the least mismatched. On the real graphs the
    /// partner below a stop with one partner above lies at least 90 degrees from it 89% of the
    /// time (a median of 157).
    pub stairs_in_line: bool,
    /// When positive, the stairs test judges a walk flatter than this slope (rise over run) along
    /// a flight of this slope at either end, the rest of the walk on the other floor, as well as
    /// along the straight ramp between the floors, and keeps the least mismatched: a camera a few
    /// metres from a flight's foot walks on its floor before it climbs.
    pub stairs_flight_slope: f64,
    /// Ours: a scan's viewpoints were all reached on foot, so when the kept edges leave the graph in
    /// pieces, join them, Kruskal-like, by the candidate pairs of least floor mismatch (or, without
    /// the free-floor test, least distance) until no candidate pair joins two pieces.
    pub connect_components: bool,
    /// Ours, when positive: as `connect_components` joins two pieces, the candidate pairs that
    /// would join the same two pieces, of the same kind (level or judged climb, demoted or not) and
    /// within this much floor mismatch of the first, are ranked by their SIFT matches (the fewer of
    /// the two directions'), most first, then in the usual order. Where two walks are judged
    /// almost alike, the views that face each other tell the open doorway from the wall. Without
    /// `use_sift`, SIFT is computed only for the pairs of such windows ([`join_sift_viewpoints`]).
    pub join_sift_window: f64,
    /// Ours, when positive: the floor a kept level walk leaves untested near each end (within
    /// `floor_margin` of its camera, where the camera's tripod hides it) is judged by a witness,
    /// against the other end's map: the viewpoint nearest to that end among those it keeps a
    /// level edge to, at least `floor_margin` from each of those points and at most this far (m).
    /// A doorway's jamb beside a camera standing next to it shows there.
    pub floor_witness: f64,
    /// With `floor_witness`: the walk fails where the witness finds this many differing points in
    /// a row on one lane (it stays joinable for `connect_components`).
    pub floor_witness_max_run: usize,
    /// Width and height of the views the features are computed on.
    pub view_width: u32,
    pub view_height: u32,
}

impl Default for MapperConfig {
    fn default() -> Self {
        Self {
            max_distance: 2.25,
            use_objects: true,
            object_threshold: 0.5,
            object_directions: Directions::Both,
            use_sift: true,
            sift_ratio: 0.7,
            sift_min_matches: 20,
            sift_directions: Directions::Both,
            use_floor: false,
            floor_max_mismatch: 0.01,
            floor_tolerance: 0.1,
            floor_compare: FloorCompare::Absolute,
            floor_max_gain: 1.0,
            floor_max_balance: 0.15,
            floor_max_slope: 0.3,
            floor_gloss_tolerance: 0.0,
            floor_highlight_reach: 0.0,
            floor_highlight_tolerance: 0.2,
            floor_texture_std: 0.0,
            floor_texture_ncc: 0.0,
            floor_plain_std: 0.0,
            floor_clip_level: 0.0,
            floor_pair_limit: 0.0,
            floor_half_width: 0.12,
            floor_lanes: 3,
            floor_max_run: 0,
            floor_step: 0.05,
            floor_margin: 0.25,
            floor_cell: 0.04,
            floor_max_step: 0.25,
            stairs_max_climb: 0.0,
            stairs_max_slope: 0.9,
            stairs_max_mismatch: 0.25,
            stairs_max_run: 0,
            stairs_min_judged: 0.0,
            stairs_max_standing: 0,
            stairs_one_foot: false,
            stairs_one_head: false,
            stairs_in_line: false,
            stairs_flight_slope: 0.0,
            connect_components: false,
            join_sift_window: 0.0,
            floor_witness: 0.0,
            floor_witness_max_run: 0,
            view_width: 640,
            view_height: 480,
        }
    }
}

impl MapperConfig {
    /// Our rule (`configs/mapper_ours.json`): within 5 m (the world's longest edge, as the real
    /// graphs'; `configs/mapper_ours_3_5m.json` keeps the rule at the 3.5 m it was tuned at, the
    /// world's until 2026-12-25, without `floor_plain_std`) and the free-floor test passed with the
    /// photometric comparison (each panorama exposed on its own; glossy highlights judged apart, a
    /// camera's own highlight within 0.8 m of it more loosely; the tripod's 0.45 m left untested at
    /// each end; no three differing points in a row on a lane), without the object and SIFT
    /// conditions, which add nothing to it; a graph left in pieces is joined
    /// (`connect_components`), among near ties by the SIFT matches of the facing views
    /// (`join_sift_window` 0.1, chosen on seeds 100 to 900 of `storeys.sh`). Pairs whose floors
    /// differ by up to 1.2 m get the stairs test (its limits chosen on seed-100 two-storey houses,
    /// `scripts/reproduce/storeys.sh`; `stairs_max_standing` lowered to the low end of that plateau
    /// after held-out houses showed railings standing 4-7 points), a stop keeping one climb to each
    /// floor below and above (`stairs_one_foot`, `stairs_one_head`), the one in line with the
    /// flight where it can tell (`stairs_in_line`), a walk flatter than a flight judged over a
    /// floor and a flight too (`stairs_flight_slope` 0.7), and the floor under each camera's tripod
    /// judged by a witness (`floor_witness` 2.5 m, `floor_witness_max_run` 4, chosen on the
    /// seed-100 two-storey houses), and a level walk's points also judged by their texture
    /// (`floor_texture_std` 10, `floor_texture_ncc` 0.2, chosen on seeds 100 to 900 of
    /// `storeys.sh` and the one-storey seed 100; a plain patch where the other map shows texture
    /// differing too, `floor_plain_std` 1.5, chosen on the default world's seeds 100 to 900 of
    /// `real_graphs.sh` and its one-storey seed 100), a colour channel whose mean reaches 250
    /// taken as clipped (`floor_clip_level`, chosen on `storeys.sh`'s seeds 100 to 900 and the
    /// one-storey seed 100), and a level walk whose own transfer strays from the pair's failing
    /// (`floor_pair_limit` 0.4, on those houses). The
    /// floor settings were tuned on the seed-100
    /// `real` houses and scored on five held out (seed 300), `real` and `clean`
    /// (`scripts/reproduce/tune_mapper.sh`). `map` and the demo map with it.
    pub fn ours() -> Self {
        Self {
            max_distance: 5.0,
            use_objects: false,
            use_sift: false,
            use_floor: true,
            floor_max_mismatch: 0.03,
            floor_tolerance: 0.1,
            floor_compare: FloorCompare::Photometric,
            floor_gloss_tolerance: 1.0,
            floor_highlight_reach: 0.8,
            floor_highlight_tolerance: 0.2,
            floor_max_run: 3,
            floor_margin: 0.45,
            stairs_max_climb: 1.2,
            stairs_max_mismatch: 0.3,
            stairs_max_run: 5,
            stairs_min_judged: 0.5,
            stairs_max_standing: 4,
            stairs_one_foot: true,
            stairs_one_head: true,
            stairs_in_line: true,
            stairs_flight_slope: 0.7,
            connect_components: true,
            join_sift_window: 0.1,
            floor_witness: 2.5,
            floor_witness_max_run: 4,
            floor_texture_std: 10.0,
            floor_texture_ncc: 0.2,
            floor_plain_std: 1.5,
            floor_clip_level: 250.0,
            floor_pair_limit: 0.4,
            ..Self::default()
        }
    }

    /// Reads and checks a mapper config file.
    pub fn read(path: &std::path::Path) -> Result<Self> {
        let config: Self = crate::io::read_json(path)?;
        config.check(path)?;
        Ok(config)
    }

    /// Checks the settings, naming the first bad one (`what` names the file they came from).
    pub fn check(&self, what: &std::path::Path) -> Result<()> {
        let positive = [
            ("max_distance", self.max_distance),
            ("floor_step", self.floor_step),
            ("floor_cell", self.floor_cell),
        ];
        let non_negative = [
            ("object_threshold", self.object_threshold),
            ("floor_max_mismatch", self.floor_max_mismatch),
            ("floor_tolerance", self.floor_tolerance),
            ("floor_half_width", self.floor_half_width),
            ("floor_margin", self.floor_margin),
            ("floor_max_step", self.floor_max_step),
            ("stairs_max_climb", self.stairs_max_climb),
            ("stairs_max_slope", self.stairs_max_slope),
            ("stairs_flight_slope", self.stairs_flight_slope),
            ("stairs_max_mismatch", self.stairs_max_mismatch),
            ("stairs_min_judged", self.stairs_min_judged),
            ("floor_max_gain", self.floor_max_gain),
            ("floor_max_balance", self.floor_max_balance),
            ("floor_max_slope", self.floor_max_slope),
            ("floor_gloss_tolerance", self.floor_gloss_tolerance),
            ("floor_highlight_reach", self.floor_highlight_reach),
            ("floor_highlight_tolerance", self.floor_highlight_tolerance),
            ("floor_texture_std", self.floor_texture_std),
            ("floor_plain_std", self.floor_plain_std),
            ("floor_clip_level", self.floor_clip_level),
            ("floor_pair_limit", self.floor_pair_limit),
            ("floor_witness", self.floor_witness),
            ("join_sift_window", self.join_sift_window),
        ];
        for (key, v) in positive {
            if !(v > 0.0 && v.is_finite()) {
                return Err(Error::format(
                    what,
                    format!("`{key}` must be positive, not {v}"),
                ));
            }
        }
        for (key, v) in non_negative {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(Error::format(
                    what,
                    format!("`{key}` must be >= 0, not {v}"),
                ));
            }
        }
        // A floor map's side in cells (stored as 16 bits; and a sane allocation).
        let side = 2.0 * self.floor_radius() / self.floor_cell + 2.0;
        if self.use_floor && side > 16_384.0 {
            return Err(Error::format(
                what,
                format!(
                    "`floor_cell` {} makes floor maps {side:.0} cells wide (at most 16384): raise it or lower `max_distance`",
                    self.floor_cell
                ),
            ));
        }
        if self.floor_clip_level != 0.0 && !(128.0..=255.0).contains(&self.floor_clip_level) {
            return Err(Error::format(
                what,
                format!(
                    "`floor_clip_level` must be 0 (off) or a level of 128 to 255, not {}",
                    self.floor_clip_level
                ),
            ));
        }
        if !(-1.0..=1.0).contains(&self.floor_texture_ncc) {
            return Err(Error::format(
                what,
                format!(
                    "`floor_texture_ncc` must be a correlation, from -1 to 1, not {}",
                    self.floor_texture_ncc
                ),
            ));
        }
        if self.floor_lanes == 0 {
            return Err(Error::format(what, "`floor_lanes` must be at least 1"));
        }
        if self.view_width == 0 || self.view_height == 0 {
            return Err(Error::format(
                what,
                "`view_width` and `view_height` must be positive",
            ));
        }
        Ok(())
    }

    /// The free-floor test's settings.
    pub fn floor(&self) -> floor::FloorSettings {
        floor::FloorSettings {
            cell: self.floor_cell,
            step: self.floor_step,
            margin: self.floor_margin,
            half_width: self.floor_half_width,
            lanes: self.floor_lanes,
            max_run: self.floor_max_run,
            tolerance: self.floor_tolerance,
            photometric: (self.floor_compare == FloorCompare::Photometric).then_some(
                floor::TransferLimits {
                    max_gain: self.floor_max_gain,
                    max_balance: self.floor_max_balance,
                    max_slope: self.floor_max_slope,
                },
            ),
            gloss_tolerance: self.floor_gloss_tolerance,
            highlight_reach: self.floor_highlight_reach,
            highlight_tolerance: self.floor_highlight_tolerance,
            texture_std: self.floor_texture_std,
            texture_ncc: self.floor_texture_ncc,
            plain_std: self.floor_plain_std,
            clip_level: self.floor_clip_level,
            pair_limit: self.floor_pair_limit,
            flight_slope: self.stairs_flight_slope,
        }
    }

    /// What `connect_components` ranks its candidates by.
    pub fn join_limits(&self) -> JoinLimits {
        JoinLimits {
            max_step: self.floor_max_step,
            max_standing: self.stairs_max_standing,
        }
    }

    /// True when a pair `distance` apart (horizontally) whose floors differ by `climb` may be
    /// joined by a flight of stairs: it climbs more than a step, at most `stairs_max_climb` and
    /// at most `stairs_max_slope`.
    pub fn stairs_pair(&self, climb: f64, distance: f64) -> bool {
        self.use_floor
            && climb > self.floor_max_step
            && climb <= self.stairs_max_climb
            && climb <= self.stairs_max_slope * distance
    }

    /// True when the stairs test passes a sloped walk: few points differ, no long run of them,
    /// and nothing stands across it (`stairs_max_standing`).
    pub fn stairs_clear(&self, walk: &floor::WalkTest) -> bool {
        walk.clear(self.stairs_max_mismatch, self.stairs_max_run)
            && !stood_across(walk.longest_standing(), self.stairs_max_standing)
    }

    /// True when such a pair is judged by the stairs test: at least `stairs_min_judged` of its
    /// walk lies between the untested margins.
    pub fn stairs_candidate(&self, climb: f64, distance: f64) -> bool {
        self.stairs_pair(climb, distance)
            && distance - 2.0 * self.floor_margin >= self.stairs_min_judged
    }

    /// How far around its viewpoint a floor map reaches: every test point of a walk up to
    /// `max_distance` and the cells around it.
    pub fn floor_radius(&self) -> f64 {
        self.max_distance + self.floor_half_width + 2.0 * self.floor_cell
    }
}

/// True when `a` and `b` stand on one floor: their floors (camera height minus the camera's height
/// above the floor) differ by at most `floor_max_step`.
pub fn same_floor(a: &Viewpoint, b: &Viewpoint, config: &MapperConfig) -> bool {
    (floor_height(a) - floor_height(b)).abs() <= config.floor_max_step
}

/// The view index (0..8) facing `heading` (radians, 0 = +y, turning right).
pub fn view_index(heading: f64) -> usize {
    let step = std::f64::consts::TAU / VIEWS_PER_VIEWPOINT as f64;
    ((heading.rem_euclid(std::f64::consts::TAU) / step).round() as usize) % VIEWS_PER_VIEWPOINT
}

/// Algorithm 1's similarity of two object lists: the size of their (multiset) intersection over the
/// smaller list's length; 0 when either is empty.
pub fn object_similarity(a: &[u32], b: &[u32]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return 0.0;
    }
    let mut counts: HashMap<u32, usize> = HashMap::new();
    for &c in a {
        *counts.entry(c).or_default() += 1;
    }
    let mut shared = 0;
    for &c in b {
        if let Some(n) = counts.get_mut(&c).filter(|n| **n > 0) {
            *n -= 1;
            shared += 1;
        }
    }
    shared as f64 / a.len().min(b.len()) as f64
}

/// Why a candidate pair was kept or not: each condition's outcome.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct PairDecision {
    pub a: usize,
    pub b: usize,
    pub distance: f64,
    /// Object similarity from A towards B and from B towards A.
    pub objects: [f64; 2],
    /// Good SIFT matches from A towards B and from B towards A.
    pub sift: [usize; 2],
    /// The free-floor test's share of differing points (with `floor_pair_limit`'s penalty added
    /// where it applies), when the config uses it.
    pub floor: Option<f64>,
    /// The free-floor test's most differing points in a row along one lane.
    pub floor_run: Option<usize>,
    /// The stairs test's most points in a row along one lane with something standing across the
    /// walk (`None` for a level pair).
    pub standing_run: Option<usize>,
    /// How much the floors under the two differ in height (m).
    pub climb: f64,
    pub navigable: bool,
    /// `connect_components` may join it: on one floor, a climb the stairs test judged, or a climb
    /// too short to judge (joined only after every judged pair).
    pub joinable: bool,
    /// Navigable only to join the graph's pieces (`connect_components`).
    pub joined: bool,
    /// A climb that was navigable until `stairs_one_foot` or `stairs_one_head` took it back
    /// (another climb to the same floor was kept): `connect_components` joins it only after every
    /// other judged pair.
    pub demoted: bool,
    /// `floor_witness`: the largest share of differing points, and the longest run on a lane,
    /// that a witness found in the untested floor at either end (`None`: not judged).
    pub witness: Option<f64>,
    pub witness_run: Option<usize>,
}

impl PairDecision {
    /// The free-floor test's share of differing points, 0 for a pair it did not judge.
    fn mismatch(&self) -> f64 {
        self.floor.unwrap_or(0.0)
    }
}

/// Candidate pairs (index pairs within `max_distance`) found through a uniform grid, so the cost
/// grows with the number of viewpoints rather than its square.
pub fn candidate_pairs(positions: &[[f64; 2]], max_distance: f64) -> Vec<(usize, usize)> {
    let cell = max_distance.max(1e-6);
    let key = |p: &[f64; 2]| ((p[0] / cell).floor() as i64, (p[1] / cell).floor() as i64);
    let mut grid: HashMap<(i64, i64), Vec<usize>> = HashMap::new();
    for (i, p) in positions.iter().enumerate() {
        grid.entry(key(p)).or_default().push(i);
    }
    let mut pairs = Vec::new();
    for (i, p) in positions.iter().enumerate() {
        let (cx, cy) = key(p);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &j in grid.get(&(cx + dx, cy + dy)).into_iter().flatten() {
                    let q = positions[j];
                    if j > i && (p[0] - q[0]).hypot(p[1] - q[1]) <= max_distance {
                        pairs.push((i, j));
                    }
                }
            }
        }
    }
    pairs.sort_unstable();
    pairs
}

/// Decides navigability for every candidate pair (thesis section 3.4.2: all three conditions),
/// then joins the pieces left ([`judge`], then [`join`]).
pub fn decide(
    viewpoints: &[Viewpoint],
    features: &[ViewpointFeatures],
    config: &MapperConfig,
) -> Vec<PairDecision> {
    let mut decisions = judge(viewpoints, features, config);
    join(viewpoints, features, config, &mut decisions);
    decisions
}

/// The two directions of a pair: from A towards B, and from B towards A; in each, the index of
/// the views of A and of B that look that way (Algorithm 1's GETIMAGES with `angle` and
/// `reverse-angle`).
fn facing_views(pa: [f64; 3], pb: [f64; 3]) -> [usize; 2] {
    let forward = matterport::heading_between(pa, pb);
    [
        view_index(forward),
        view_index(forward + std::f64::consts::PI),
    ]
}

/// The SIFT matches (Lowe's ratio test) of the views of two viewpoints that look each way.
fn sift_matches(
    fa: &ViewpointFeatures,
    fb: &ViewpointFeatures,
    dirs: [usize; 2],
    config: &MapperConfig,
) -> [usize; 2] {
    dirs.map(|i| {
        crate::sift::matching::ratio_matches(
            &fa.views[i].descriptors,
            &fb.views[i].descriptors,
            config.sift_ratio,
        )
        .len()
    })
}

/// Joins the pieces the judged pairs leave (`connect_components`), when the config asks; with
/// `join_sift_window`, the SIFT matches of the pairs in a window ([`join_sift_viewpoints`]) are
/// counted from `features` first, where the SIFT condition has not counted them.
pub fn join(
    viewpoints: &[Viewpoint],
    features: &[ViewpointFeatures],
    config: &MapperConfig,
    decisions: &mut [PairDecision],
) {
    if !config.connect_components {
        return;
    }
    for k in uncounted_window_pairs(viewpoints.len(), decisions, config) {
        let (a, b) = (decisions[k].a, decisions[k].b);
        let dirs = facing_views(viewpoints[a].position(), viewpoints[b].position());
        decisions[k].sift = sift_matches(&features[a], &features[b], dirs, config);
    }
    connect_components(
        viewpoints.len(),
        decisions,
        config.join_limits(),
        config.join_sift_window,
    );
}

/// The pairs of the join windows whose SIFT matches [`join`] must count itself: all of them under
/// `join_sift_window` when the SIFT condition has not counted every pair's, none otherwise.
fn uncounted_window_pairs(
    n: usize,
    decisions: &[PairDecision],
    config: &MapperConfig,
) -> Vec<usize> {
    if config.connect_components && config.join_sift_window > 0.0 && !config.use_sift {
        join_windows(n, decisions, config.join_limits(), config.join_sift_window)
    } else {
        Vec::new()
    }
}

/// The viewpoints whose SIFT [`join`] reads under `join_sift_window` (without the SIFT
/// condition): the ends of the pairs in a join window.
pub fn join_sift_viewpoints(
    n: usize,
    decisions: &[PairDecision],
    config: &MapperConfig,
) -> Vec<bool> {
    let mut need = vec![false; n];
    for k in uncounted_window_pairs(n, decisions, config) {
        need[decisions[k].a] = true;
        need[decisions[k].b] = true;
    }
    need
}

/// Judges every candidate pair by the rule's conditions (all but the joins).
pub fn judge(
    viewpoints: &[Viewpoint],
    features: &[ViewpointFeatures],
    config: &MapperConfig,
) -> Vec<PairDecision> {
    use rayon::prelude::*;
    let pos: Vec<[f64; 3]> = viewpoints.iter().map(Viewpoint::position).collect();
    let xy: Vec<[f64; 2]> = pos.iter().map(|p| [p[0], p[1]]).collect();
    let settings = config.floor();
    let mut decisions = candidate_pairs(&xy, config.max_distance)
        .into_par_iter()
        .filter(|&(a, b)| viewpoints[a].included && viewpoints[b].included)
        .map(|(a, b)| {
            let distance = (xy[a][0] - xy[b][0]).hypot(xy[a][1] - xy[b][1]);
            let dirs = facing_views(pos[a], pos[b]);
            let (fa, fb) = (&features[a], &features[b]);
            let objects =
                dirs.map(|i| object_similarity(&fa.views[i].classes, &fb.views[i].classes));
            let sift = if config.use_sift {
                sift_matches(fa, fb, dirs, config)
            } else {
                [0, 0]
            };
            let objects_ok = !config.use_objects
                || config
                    .object_directions
                    .pass(objects.map(|s| s >= config.object_threshold));
            let sift_ok = !config.use_sift
                || config
                    .sift_directions
                    .pass(sift.map(|n| n > config.sift_min_matches));
            let (va, vb) = (&viewpoints[a], &viewpoints[b]);
            let climb = (floor_height(va) - floor_height(vb)).abs();
            let walk = if !config.use_floor {
                None
            } else if climb <= config.floor_max_step {
                match (&fa.floor, &fb.floor) {
                    (Some(ma), Some(mb)) => Some(floor::test_walk(ma, mb, xy[a], xy[b], &settings)),
                    _ => None,
                }
            } else if config.stairs_candidate(climb, distance) {
                match (&fa.skybox, &fb.skybox) {
                    (Some(sa), Some(sb)) => {
                        Some(floor::test_sloped_walk(sa, va, sb, vb, &settings))
                    }
                    _ => None,
                }
            } else {
                None
            };
            let floor = walk.as_ref().map(floor::WalkTest::mismatch);
            let floor_run = walk.as_ref().map(floor::WalkTest::longest_run);
            let level = climb <= config.floor_max_step;
            let standing_run = walk
                .as_ref()
                .filter(|_| !level)
                .map(floor::WalkTest::longest_standing);
            let joinable = level
                || walk.is_some()
                || !config.stairs_candidate(climb, distance) && config.stairs_pair(climb, distance);
            // Without its maps (not computed) the floor test cannot pass.
            let floor_ok = !config.use_floor
                || walk.as_ref().is_some_and(|w| {
                    if level {
                        w.clear(config.floor_max_mismatch, config.floor_max_run)
                    } else {
                        config.stairs_clear(w)
                    }
                });
            PairDecision {
                a,
                b,
                distance,
                objects,
                sift,
                floor,
                floor_run,
                standing_run,
                climb,
                navigable: distance <= config.max_distance && objects_ok && sift_ok && floor_ok,
                joinable,
                joined: false,
                demoted: false,
                witness: None,
                witness_run: None,
            }
        })
        .collect::<Vec<_>>();
    if config.floor_witness > 0.0 {
        // The witnesses of a level walk's ends: viewpoints each end keeps a level edge to.
        let kept_level = |d: &PairDecision| d.navigable && d.climb <= config.floor_max_step;
        let mut kept: Vec<Vec<usize>> = vec![Vec::new(); viewpoints.len()];
        for d in decisions.iter().filter(|d| kept_level(d)) {
            kept[d.a].push(d.b);
            kept[d.b].push(d.a);
        }
        let found: Vec<Option<(f64, usize)>> = decisions
            .par_iter()
            .map(|d| {
                kept_level(d)
                    .then(|| witness(viewpoints, &xy, features, d.a, d.b, config, &kept))
                    .flatten()
            })
            .collect();
        for (d, w) in decisions.iter_mut().zip(found) {
            if let Some((m, run)) = w {
                d.witness = Some(m);
                d.witness_run = Some(run);
                if config.floor_witness_max_run > 0 && run >= config.floor_witness_max_run {
                    d.navigable = false;
                }
            }
        }
    }
    let floors: Vec<f64> = viewpoints.iter().map(floor_height).collect();
    let line = config.stairs_in_line.then_some(xy.as_slice());
    for (on, way) in [
        (config.stairs_one_foot, Climb::Down),
        (config.stairs_one_head, Climb::Up),
    ] {
        if on {
            one_foot(&floors, &mut decisions, config.floor_max_step, way, line);
        }
    }
    decisions
}

/// Nearer a camera than this (m), a walk's floor is the camera's own standing place.
const WITNESS_FROM: f64 = 0.15;

/// `floor_witness`: the floor the level walk from `a` to `b` leaves untested near each end (from
/// `WITNESS_FROM` to `floor_margin` from it, where the tripod hides it in that end's panorama),
/// compared between the other end's map and a witness's: of the viewpoints that end keeps a level
/// edge to (`kept`, each viewpoint's such partners), the nearest to it at least `floor_margin` from
/// each of those points and at most `floor_witness` from them (and inside its floor map). The
/// largest share of differing points and the longest run on a lane over both ends; `None` where
/// neither end has a witness.
fn witness(
    viewpoints: &[Viewpoint],
    xy: &[[f64; 2]],
    features: &[ViewpointFeatures],
    a: usize,
    b: usize,
    config: &MapperConfig,
    kept: &[Vec<usize>],
) -> Option<(f64, usize)> {
    let s = config.floor();
    let near = floor::FloorSettings {
        margin: WITNESS_FROM,
        ..s
    };
    let dist = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    let all = floor::walk_points(xy[a], xy[b], &near);
    let lanes = s.lanes.max(1);
    let reach = config
        .floor_witness
        .min(config.floor_radius() - 2.0 * s.cell);
    let mut out: Option<(f64, usize)> = None;
    for (end, other) in [(a, b), (b, a)] {
        // Whole steps whose points lie within the margin of `end`.
        let points: Vec<[f64; 2]> = all
            .chunks(lanes)
            .filter(|step| step.iter().all(|&p| dist(p, xy[end]) < s.margin))
            .flatten()
            .copied()
            .collect();
        if points.is_empty() {
            continue;
        }
        let Some(mo) = features[other].floor.as_ref() else {
            continue;
        };
        let floor_of = floor_height(&viewpoints[end]);
        let chosen = kept[end]
            .iter()
            .copied()
            .filter(|&c| c != other && viewpoints[c].included)
            .filter(|&c| (floor_height(&viewpoints[c]) - floor_of).abs() <= config.floor_max_step)
            .filter(|&c| {
                points.iter().all(|&p| {
                    let d = dist(p, xy[c]);
                    d >= s.margin && d <= reach
                })
            })
            .filter_map(|c| features[c].floor.as_ref().map(|m| (c, m)))
            .min_by(|x, y| dist(xy[x.0], xy[end]).total_cmp(&dist(xy[y.0], xy[end])));
        let Some((c, mc)) = chosen else {
            continue;
        };
        let w = floor::test_points(mo, mc, xy[other], xy[c], points, &s);
        let (m, run) = (w.mismatch(), w.longest_run());
        out = Some(out.map_or((m, run), |(m0, r0)| (m0.max(m), r0.max(run))));
    }
    out
}

/// The height of the floor under a viewpoint: the camera's height less its height above the floor.
pub fn floor_height(v: &Viewpoint) -> f64 {
    v.position()[2] - v.height
}

/// Which way [`one_foot`] looks from each viewpoint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Climb {
    Down,
    Up,
}

/// `stairs_one_foot` (`Climb::Down`) and `stairs_one_head` (`Climb::Up`): for each viewpoint, its
/// navigable climbs that way (partners' `floors` more than `max_step` below, or above, its own),
/// grouped by the floor they reach (partners within `max_step` of the lowest ungrouped one), keep
/// only the least mismatched (then shortest) of each group navigable. With `line` (the
/// viewpoints' positions; `stairs_in_line`), a viewpoint that also has a judged climb the other
/// way keeps instead the climb of each group pointing most nearly opposite the least mismatched of
/// those. Run down, then up (as `decide` does), the upward pass sees only the climbs the downward
/// one kept.
pub fn one_foot(
    floors: &[f64],
    decisions: &mut [PairDecision],
    max_step: f64,
    way: Climb,
    line: Option<&[[f64; 2]]>,
) {
    let n = floors.len();
    let mut from: Vec<Vec<usize>> = vec![Vec::new(); n];
    // Each viewpoint's least mismatched judged climb the other way: (its mismatch, the partner).
    let mut back: Vec<Option<(f64, usize)>> = vec![None; n];
    for (k, d) in decisions.iter().enumerate() {
        if d.climb <= max_step {
            continue;
        }
        let higher = floors[d.a] > floors[d.b];
        let (own, other) = if higher == (way == Climb::Down) {
            (d.a, d.b)
        } else {
            (d.b, d.a)
        };
        if d.navigable {
            from[own].push(k);
        }
        // A walk judged and not walled off (every point differing) can anchor the line.
        let judged = d.floor.is_some() && d.mismatch() < 1.0;
        if judged && back[other].is_none_or(|(m, _)| d.mismatch() < m) {
            back[other] = Some((d.mismatch(), own));
        }
    }
    let heading = |p: [f64; 2], q: [f64; 2]| {
        matterport::heading_between([p[0], p[1], 0.0], [q[0], q[1], 0.0]).to_degrees()
    };
    // The floor a climb reaches from its group's viewpoint.
    let reached = |d: &PairDecision| match way {
        Climb::Down => floors[d.a].min(floors[d.b]),
        Climb::Up => floors[d.a].max(floors[d.b]),
    };
    for (own, mut group) in from.into_iter().enumerate() {
        // How far a climb turns from straight on through `own`, in degrees (0: opposite its
        // partner the other way; without a partner or without `line`, 0 for every climb).
        let turn = |d: &PairDecision| match (line, back[own]) {
            (Some(xy), Some((_, partner))) => {
                let to = if d.a == own { d.b } else { d.a };
                let a = heading(xy[own], xy[to]) - heading(xy[own], xy[partner]);
                180.0 - matterport::wrap_deg(a).abs()
            }
            _ => 0.0,
        };
        group.sort_by(|&x, &y| reached(&decisions[x]).total_cmp(&reached(&decisions[y])));
        let mut rest = &group[..];
        while let Some(&first) = rest.first() {
            let floor = reached(&decisions[first]);
            let same = rest
                .iter()
                .take_while(|&&k| reached(&decisions[k]) - floor <= max_step)
                .count();
            let keep = rest[..same]
                .iter()
                .copied()
                .min_by(|&x, &y| {
                    let (p, q) = (&decisions[x], &decisions[y]);
                    turn(p)
                        .total_cmp(&turn(q))
                        .then(p.mismatch().total_cmp(&q.mismatch()))
                        .then(p.distance.total_cmp(&q.distance))
                })
                .unwrap_or(first);
            for &k in rest[..same].iter().filter(|&&k| k != keep) {
                decisions[k].navigable = false;
                decisions[k].demoted = true;
            }
            rest = &rest[same..];
        }
    }
}

/// What [`connect_components`] needs of the config to rank its candidate pairs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JoinLimits {
    /// `floor_max_step`: a pair whose floors differ by more climbs.
    pub max_step: f64,
    /// `stairs_max_standing` (0: off): a judged climb with this many standing points in a row
    /// has something across it.
    pub max_standing: usize,
}

/// True when a sloped walk with `standing_run` standing points in a row on a lane has something
/// across it (`stairs_max_standing`, `max_standing`; 0 turns the check off).
fn stood_across(standing_run: usize, max_standing: usize) -> bool {
    max_standing > 0 && standing_run >= max_standing
}

/// The kinds of join candidates, in the order [`connect_components`] takes them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum JoinKind {
    /// Level pairs, and climbs the stairs test judged (and did not find stood across).
    Judged,
    /// Climbs the stairs test passed that `stairs_one_foot` or `stairs_one_head` took back.
    Demoted,
    /// Climbs too short to judge: no evidence either way.
    Untested,
    /// Climbs the stairs test found something standing across (a rail, a wall or the floor
    /// above, seen alike by both cameras at every height): evidence against the walk, however
    /// few of its points differ.
    Stood,
}

impl JoinLimits {
    /// The kind of a candidate pair.
    pub fn kind(&self, d: &PairDecision) -> JoinKind {
        let climbs = d.climb > self.max_step;
        if climbs && d.floor.is_none() {
            JoinKind::Untested
        } else if climbs
            && d.standing_run
                .is_some_and(|r| stood_across(r, self.max_standing))
        {
            JoinKind::Stood
        } else if d.demoted {
            JoinKind::Demoted
        } else {
            JoinKind::Judged
        }
    }
}

/// The order in which `connect_components` tries the candidate pairs (indices into
/// `decisions`), with each one's kind: by kind ([`JoinKind`]), then least mismatch, then least
/// distance.
fn join_order(decisions: &[PairDecision], limits: JoinLimits) -> Vec<(usize, JoinKind)> {
    let mut order: Vec<usize> = (0..decisions.len())
        .filter(|&k| {
            let d = &decisions[k];
            !d.navigable && d.mismatch() < 1.0 && d.joinable
        })
        .collect();
    order.sort_by(|&x, &y| {
        let (p, q) = (&decisions[x], &decisions[y]);
        limits
            .kind(p)
            .cmp(&limits.kind(q))
            .then(p.mismatch().total_cmp(&q.mismatch()))
            .then(p.distance.total_cmp(&q.distance))
    });
    order
        .into_iter()
        .map(|k| (k, limits.kind(&decisions[k])))
        .collect()
}

/// Kruskal's algorithm over `order` from the pieces of the navigable decisions: for each pair
/// that joins two pieces, `pick` chooses which of the window's pairs joins them (the window:
/// that pair and every later one of its kind, joining the same two pieces, within `window` of its
/// mismatch; only the first when `window` is 0). The pieces after each join do not depend on the
/// choice, since every pair of the window joins the same two.
fn kruskal_windows(
    n: usize,
    decisions: &[PairDecision],
    order: &[(usize, JoinKind)],
    window: f64,
    mut pick: impl FnMut(&[usize]),
) {
    let mut pieces = petgraph::unionfind::UnionFind::<usize>::new(n);
    for d in decisions.iter().filter(|d| d.navigable) {
        pieces.union(d.a, d.b);
    }
    for (i, &(first, head)) in order.iter().enumerate() {
        let (a, b) = (decisions[first].a, decisions[first].b);
        let (x, y) = (pieces.find_mut(a), pieces.find_mut(b));
        if x == y {
            continue;
        }
        let mut members = vec![first];
        if window > 0.0 {
            let limit = decisions[first].mismatch() + window;
            for &(k, kind) in &order[i + 1..] {
                let d = &decisions[k];
                if kind != head || d.mismatch() > limit {
                    break;
                }
                let ends = [pieces.find_mut(d.a), pieces.find_mut(d.b)];
                if ends == [x, y] || ends == [y, x] {
                    members.push(k);
                }
            }
        }
        pick(&members);
        pieces.union(a, b);
    }
}

/// The candidate pairs that share a join window with another ([`connect_components`] with
/// `window`): those whose SIFT matches rank the join.
pub fn join_windows(
    n: usize,
    decisions: &[PairDecision],
    limits: JoinLimits,
    window: f64,
) -> Vec<usize> {
    let order = join_order(decisions, limits);
    let mut inside = Vec::new();
    kruskal_windows(n, decisions, &order, window, |members| {
        if members.len() > 1 {
            inside.extend_from_slice(members);
        }
    });
    inside.sort_unstable();
    inside.dedup();
    inside
}

/// Joins the pieces of the graph of navigable decisions: the other `joinable` candidate pairs,
/// least floor mismatch first (then least distance; without the free-floor test, by distance
/// alone), become navigable (and `joined`) where they join two pieces, as Kruskal's algorithm
/// grows a spanning forest; climbs taken back by `stairs_one_foot` or `stairs_one_head` (`demoted`)
/// come after every other judged pair, and climbs too short to judge (untested, on different
/// floors) after those, and climbs found stood across (`stairs_max_standing`) last. Pairs where
/// every point differs (walled off) are never joined. With `sift_window` positive, the pair that
/// joins two pieces is, of the candidates of the same kind that join the same two pieces within
/// `sift_window` of the first one's mismatch, the one whose facing views share the most SIFT
/// matches (`sift`, the fewer of the two directions'), then the first.
pub fn connect_components(
    n: usize,
    decisions: &mut [PairDecision],
    limits: JoinLimits,
    sift_window: f64,
) {
    let order = join_order(decisions, limits);
    let matches = |d: &PairDecision| d.sift[0].min(d.sift[1]);
    let mut taken = Vec::new();
    kruskal_windows(n, decisions, &order, sift_window, |members| {
        let mut best = members[0];
        for &k in &members[1..] {
            if matches(&decisions[k]) > matches(&decisions[best]) {
                best = k;
            }
        }
        taken.push(best);
    });
    for k in taken {
        decisions[k].navigable = true;
        decisions[k].joined = true;
    }
}

/// The predicted graph in Matterport's format: poses and `included` copied, `unobstructed` from
/// the decisions; `visible` set to `unobstructed` (the mapper does not estimate line of sight).
pub fn to_connectivity(viewpoints: &[Viewpoint], decisions: &[PairDecision]) -> Vec<Viewpoint> {
    let n = viewpoints.len();
    let mut out: Vec<Viewpoint> = viewpoints
        .iter()
        .map(|v| Viewpoint {
            visible: vec![false; n],
            unobstructed: vec![false; n],
            ..v.clone()
        })
        .collect();
    for d in decisions.iter().filter(|d| d.navigable) {
        for (i, j) in [(d.a, d.b), (d.b, d.a)] {
            out[i].unobstructed[j] = true;
            out[i].visible[j] = true;
        }
    }
    out
}

/// Checks that a predicted graph and a ground truth describe the same viewpoints in the same order.
pub fn check_same_viewpoints(
    pred: &[Viewpoint],
    truth: &[Viewpoint],
    truth_path: &std::path::Path,
) -> Result<()> {
    if pred.len() != truth.len()
        || pred
            .iter()
            .zip(truth)
            .any(|(p, t)| p.image_id != t.image_id)
    {
        return Err(Error::format(
            truth_path,
            "the predicted graph and the ground truth have different viewpoints",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The join limits of the tests: climbs above 0.25 m, stood across from 4 standing points.
    const LIMITS: JoinLimits = JoinLimits {
        max_step: 0.25,
        max_standing: 4,
    };

    #[test]
    fn the_shipped_configs_are_the_built_in_rules() {
        let read = |name: &str| -> MapperConfig {
            let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(name);
            crate::io::read_json(&path).unwrap()
        };
        assert_eq!(read("configs/mapper.json"), MapperConfig::default());
        assert_eq!(read("configs/mapper_ours.json"), MapperConfig::ours());
        assert_ne!(MapperConfig::ours(), MapperConfig::default());
    }

    #[test]
    fn a_texture_or_clip_setting_out_of_range_is_an_error_naming_it() {
        let path = std::path::Path::new("rule.json");
        assert!(MapperConfig::ours().check(path).is_ok());
        for (ncc, std) in [(1.5, 10.0), (-1.01, 10.0), (f64::NAN, 10.0), (0.2, -1.0)] {
            let c = MapperConfig {
                floor_texture_ncc: ncc,
                floor_texture_std: std,
                ..MapperConfig::ours()
            };
            let e = c.check(path).unwrap_err().to_string();
            let key = if std < 0.0 {
                "floor_texture_std"
            } else {
                "floor_texture_ncc"
            };
            assert!(e.contains(key) && e.contains("rule.json"), "{e}");
        }
        // A clip level as a fraction of 255, past 255, negative or NaN.
        for level in [0.98, 256.0, -1.0, f64::NAN] {
            let c = MapperConfig {
                floor_clip_level: level,
                ..MapperConfig::ours()
            };
            let e = c.check(path).unwrap_err().to_string();
            assert!(
                e.contains("floor_clip_level") && e.contains("rule.json"),
                "{e}"
            );
        }
        for level in [0.0, 128.0, 255.0] {
            let c = MapperConfig {
                floor_clip_level: level,
                ..MapperConfig::ours()
            };
            assert!(c.check(path).is_ok(), "{level}");
        }
    }

    /// Viewpoints A (0, 0), B (2, 0) and C (2.5, 0.6) on one floor, with plain grey floor maps
    /// (cell 0.04 m) over x -1..4, y -2..2; C's map shows a green strip (a change of colour, not
    /// only of light, which the gloss rule forgives) across x 1.5..1.9, y -0.2..-0.05, beside B
    /// on the walk's right lane (y -0.12), where B's own tripod hides the floor.
    fn witness_scene(strip: bool) -> (Vec<Viewpoint>, Vec<[f64; 2]>, Vec<ViewpointFeatures>) {
        let cell = 0.04;
        let grey = floor::FloorMap {
            i0: -25,
            j0: -50,
            cell,
            rgb: image::RgbImage::from_pixel(125, 100, image::Rgb([150, 140, 130])),
            camera: None,
        };
        let mut dark = grey.clone();
        if strip {
            for (x, y, px) in dark.rgb.enumerate_pixels_mut() {
                let (wx, wy) = (
                    (x as i64 - 25) as f64 * cell + cell / 2.0,
                    (y as i64 - 50) as f64 * cell + cell / 2.0,
                );
                if (1.5..1.9).contains(&wx) && (-0.2..-0.05).contains(&wy) {
                    *px = image::Rgb([60, 150, 70]);
                }
            }
        }
        let xy = vec![[0.0, 0.0], [2.0, 0.0], [2.5, 0.6]];
        let viewpoints = xy
            .iter()
            .enumerate()
            .map(|(i, p)| Viewpoint {
                image_id: format!("v{i}"),
                pose: Viewpoint::upright_pose([p[0], p[1], 1.5], 0.0),
                included: true,
                visible: vec![],
                unobstructed: vec![],
                height: 1.5,
            })
            .collect();
        let features = [grey.clone(), grey, dark]
            .into_iter()
            .map(|m| ViewpointFeatures {
                views: Vec::new(),
                floor: Some(m),
                skybox: None,
            })
            .collect();
        (viewpoints, xy, features)
    }

    #[test]
    fn a_witness_judges_the_floor_under_a_cameras_tripod() {
        let config = MapperConfig::ours();
        let kept = vec![vec![], vec![2], vec![1]];
        let (vps, xy, features) = witness_scene(true);
        // Near B the walk's whole steps within 0.45 m of it and 0.15 m or more away run from x 1.6
        // to 1.85 (6 steps of 3 lanes; at x 1.55 the side lanes are 0.466 m away): the strip
        // covers the right lane's 6, so 6 in a row and a third of the points.
        let (m, run) = witness(&vps, &xy, &features, 0, 1, &config, &kept).unwrap();
        assert_eq!(run, 6);
        assert!((m - 6.0 / 18.0).abs() < 1e-9, "{m}");
        assert!(run >= config.floor_witness_max_run);
        // Without the strip the witness sees the floor as A does.
        let (vps, xy, plain) = witness_scene(false);
        assert_eq!(
            witness(&vps, &xy, &plain, 0, 1, &config, &kept),
            Some((0.0, 0))
        );
        // C is no witness unless B keeps an edge to it (it may see B's floor from another room),
        // nor beyond `floor_witness`.
        let none = vec![vec![]; 3];
        assert_eq!(witness(&vps, &xy, &features, 0, 1, &config, &none), None);
        let near = MapperConfig {
            floor_witness: 0.5,
            ..MapperConfig::ours()
        };
        assert_eq!(witness(&vps, &xy, &features, 0, 1, &near, &kept), None);
    }

    #[test]
    fn view_index_rounds_to_the_nearest_heading() {
        let deg = |d: f64| d.to_radians();
        assert_eq!(view_index(deg(0.0)), 0);
        assert_eq!(view_index(deg(22.0)), 0);
        assert_eq!(view_index(deg(23.0)), 1);
        assert_eq!(view_index(deg(90.0)), 2);
        assert_eq!(view_index(deg(350.0)), 0);
        assert_eq!(view_index(deg(-90.0)), 6);
    }

    #[test]
    fn one_direction_is_enough_when_asked() {
        // B is 1 m north of A: the forward views are 0, the reverse views 4. The objects agree
        // looking north and disagree looking south.
        let vp = |id: &str, y: f64| Viewpoint {
            image_id: id.into(),
            pose: Viewpoint::upright_pose([0.0, y, 1.5], 0.0),
            included: true,
            visible: vec![false; 2],
            unobstructed: vec![false; 2],
            height: 1.5,
        };
        let features = |south: u32| ViewpointFeatures {
            views: (0..VIEWS_PER_VIEWPOINT)
                .map(|i| ViewFeatures {
                    classes: vec![if i == 4 { south } else { 1 }],
                    boxes: vec![[0.0, 0.0, 1.0, 1.0]],
                    descriptors: Vec::new(),
                })
                .collect(),
            floor: None,
            skybox: None,
        };
        let vps = [vp("a", 0.0), vp("b", 1.0)];
        let feats = [features(1), features(2)];
        let mut config = MapperConfig {
            use_sift: false,
            ..MapperConfig::default()
        };
        let d = decide(&vps, &feats, &config);
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].objects, [1.0, 0.0]);
        assert!(!d[0].navigable, "the thesis wants both directions");
        config.object_directions = Directions::Either;
        assert!(decide(&vps, &feats, &config)[0].navigable);
        config.max_distance = 0.5;
        assert!(decide(&vps, &feats, &config).is_empty(), "1 m is too far");
    }

    #[test]
    fn object_similarity_by_hand() {
        // {chair, chair, table} and {chair, tv}: one shared chair over min(3, 2) = 0.5.
        assert_eq!(object_similarity(&[8, 8, 41], &[8, 14]), 0.5);
        assert_eq!(object_similarity(&[8, 8], &[8, 8, 8]), 1.0);
        assert_eq!(object_similarity(&[], &[8]), 0.0);
        assert_eq!(object_similarity(&[1, 2], &[3]), 0.0);
    }

    /// A level pair `1 + a` m long, judged by the floor test at `floor`.
    fn level(a: usize, b: usize, floor: f64, navigable: bool) -> PairDecision {
        PairDecision {
            a,
            b,
            distance: 1.0 + a as f64,
            objects: [0.0; 2],
            sift: [0; 2],
            floor: Some(floor),
            floor_run: Some(0),
            standing_run: None,
            climb: 0.0,
            navigable,
            joinable: true,
            joined: false,
            demoted: false,
            witness: None,
            witness_run: None,
        }
    }

    #[test]
    fn pieces_are_joined_by_the_least_mismatched_pairs_without_cycles() {
        let d = level;
        // Pieces {0, 1} and {2, 3}, and 4 alone; candidates between them.
        let mut ds = vec![
            d(0, 1, 0.0, true),
            d(2, 3, 0.0, true),
            d(1, 2, 0.3, false),
            d(0, 3, 0.2, false),
            d(0, 2, 0.5, false),
            d(3, 4, 0.9, false),
        ];
        connect_components(5, &mut ds, LIMITS, 0.0);
        assert_eq!(joined(&ds), vec![(0, 3), (3, 4)]);
        assert!(ds.iter().filter(|d| d.joined).all(|d| d.navigable));
        assert_eq!(ds.iter().filter(|d| d.navigable).count(), 4);
        // A connected graph gets nothing.
        let mut ds = vec![d(0, 1, 0.0, true), d(0, 1, 0.5, false)];
        connect_components(2, &mut ds, LIMITS, 0.0);
        assert!(!ds[1].navigable);
        // Climbs: one too short to judge (untested), one judged though poorly, one not joinable.
        // The judged one joins first, however much nearer the untested one is; the untested one
        // joins what nothing else can; the one not joinable never joins.
        let climb = |a, b, floor: Option<f64>, joinable| PairDecision {
            floor,
            climb: 1.0,
            joinable,
            ..d(a, b, 0.0, false)
        };
        let mut ds = vec![
            d(0, 1, 0.0, true),
            climb(1, 2, None, true),
            climb(0, 2, Some(0.9), true),
            climb(2, 3, None, true),
            climb(3, 4, None, false),
        ];
        connect_components(5, &mut ds, LIMITS, 0.0);
        assert_eq!(joined(&ds), vec![(0, 2), (2, 3)]);
        // A climb taken back by the one-climb rules joins after a worse level pair that joins the
        // same pieces (0-1 on the ground, 2 the stop that 1 already climbs to).
        let mut ds = vec![
            climb(1, 2, Some(0.1), false),
            PairDecision {
                demoted: true,
                ..climb(0, 2, Some(0.01), true)
            },
            d(0, 1, 0.2, false),
        ];
        ds[0].navigable = true;
        connect_components(3, &mut ds, LIMITS, 0.0);
        assert_eq!(joined(&ds), vec![(0, 1)]);
        // A climb found stood across (a rail both cameras see alike: 9 standing points in a row)
        // joins after a worse level pair, and after a climb too short to judge, that join the
        // same pieces, however few of its points differ; one standing 3 in a row is judged as
        // any other. Seed 5100's `6iANEclXn0U` joined a storey's piece to the stairs' landing
        // through the rail (35-61) instead of its level doorway (34-58, 3.7% differing).
        let stood = |a, b, floor, run| PairDecision {
            standing_run: Some(run),
            ..climb(a, b, Some(floor), true)
        };
        let ds = |run| {
            vec![
                d(0, 1, 0.0, true),
                stood(1, 2, 0.0, run),
                d(0, 2, 0.04, false),
                climb(2, 3, None, true),
                stood(0, 3, 0.0, run),
            ]
        };
        let mut railed = ds(9);
        connect_components(4, &mut railed, LIMITS, 0.0);
        assert_eq!(joined(&railed), vec![(0, 2), (2, 3)]);
        let mut clear = ds(3);
        connect_components(4, &mut clear, LIMITS, 0.0);
        assert_eq!(joined(&clear), vec![(1, 2), (0, 3)]);
        // With the standing check off, nothing is stood across.
        let mut off = ds(9);
        let limits = JoinLimits {
            max_standing: 0,
            ..LIMITS
        };
        connect_components(4, &mut off, limits, 0.0);
        assert_eq!(joined(&off), vec![(1, 2), (0, 3)]);
    }

    /// A pair judged by the floor or stairs test (`floor` its mismatch) between viewpoints on
    /// `floors`, `distance` apart.
    fn judged(floors: &[f64], a: usize, b: usize, floor: f64, distance: f64) -> PairDecision {
        PairDecision {
            a,
            b,
            distance,
            objects: [0.0; 2],
            sift: [0; 2],
            floor: Some(floor),
            floor_run: Some(0),
            standing_run: None,
            climb: (floors[a] - floors[b]).abs(),
            navigable: true,
            joinable: true,
            joined: false,
            demoted: false,
            witness: None,
            witness_run: None,
        }
    }

    /// The navigable pairs.
    fn kept(ds: &[PairDecision]) -> Vec<(usize, usize)> {
        ds.iter()
            .filter(|d| d.navigable)
            .map(|d| (d.a, d.b))
            .collect()
    }

    /// The pairs `connect_components` joined.
    fn joined(ds: &[PairDecision]) -> Vec<(usize, usize)> {
        ds.iter().filter(|d| d.joined).map(|d| (d.a, d.b)).collect()
    }

    #[test]
    fn within_the_sift_window_the_join_with_most_matches_is_taken() {
        let d = |a, b, floor, sift, navigable| PairDecision {
            sift,
            ..level(a, b, floor, navigable)
        };
        // Pieces {0, 1}, {2, 3} and {4}. Between the first two: 1-2 the least mismatched, 0-3 with
        // more matches (counted by the fewer direction: 20 against 5), 0-2 with the most but
        // beyond the window. 3-4 joins other pieces: its matches never rank the first two's pairs.
        let ds = || {
            vec![
                d(0, 1, 0.0, [0, 0], true),
                d(2, 3, 0.0, [0, 0], true),
                d(1, 2, 0.10, [5, 90], false),
                d(0, 3, 0.18, [20, 25], false),
                d(3, 4, 0.19, [99, 99], false),
                d(0, 2, 0.25, [80, 80], false),
            ]
        };
        let join = |window| {
            let mut ds = ds();
            connect_components(5, &mut ds, LIMITS, window);
            joined(&ds)
        };
        assert_eq!(join(0.0), [(1, 2), (3, 4)]);
        assert_eq!(join(0.05), [(1, 2), (3, 4)]);
        assert_eq!(join(0.1), [(0, 3), (3, 4)]);
        assert_eq!(join(0.2), [(3, 4), (0, 2)]);
        // The pairs whose SIFT the window reads: those sharing it with another, nothing without.
        assert_eq!(join_windows(5, &ds(), LIMITS, 0.1), [2, 3]);
        assert_eq!(join_windows(5, &ds(), LIMITS, 0.2), [2, 3, 5]);
        assert!(join_windows(5, &ds(), LIMITS, 0.0).is_empty());
        // A demoted climb is of another kind: however many its matches, it does not outrank a
        // level pair inside the window.
        let mut ds = vec![
            d(0, 1, 0.0, [0, 0], true),
            d(1, 2, 0.10, [5, 5], false),
            PairDecision {
                demoted: true,
                climb: 1.0,
                ..d(0, 2, 0.11, [90, 90], false)
            },
        ];
        connect_components(3, &mut ds, LIMITS, 0.1);
        assert_eq!(joined(&ds), [(1, 2)]);
    }

    #[test]
    fn in_line_a_stop_keeps_the_climb_that_carries_the_flight_on() {
        // A flight along +x: 0 its foot (ground), 1 its first stop (0.93 m), 2 the next stop
        // (1.86 m); 3 stands on the ground beside the first stop (+y), its walk less mismatched.
        let floors: [f64; 4] = [0.0, 0.93, 1.86, 0.0];
        let xy: [[f64; 2]; 4] = [[0.0, 0.0], [1.5, 0.0], [3.0, 0.0], [1.5, 1.6]];
        let d = |a: usize, b: usize, floor: f64| {
            judged(
                &floors,
                a,
                b,
                floor,
                (xy[a][0] - xy[b][0]).hypot(xy[a][1] - xy[b][1]),
            )
        };
        let pairs = || vec![d(0, 1, 0.2), d(3, 1, 0.05), d(1, 2, 0.1)];
        // By mismatch alone the stop keeps the walk from beside it.
        let mut ds = pairs();
        one_foot(&floors, &mut ds, 0.25, Climb::Down, None);
        assert_eq!(kept(&ds), vec![(3, 1), (1, 2)]);
        // In line, the one from the foot, opposite the climb on to the next stop.
        let mut ds = pairs();
        one_foot(&floors, &mut ds, 0.25, Climb::Down, Some(&xy));
        assert_eq!(kept(&ds), vec![(0, 1), (1, 2)]);
        assert_eq!(
            ds.iter().map(|d| d.demoted).collect::<Vec<_>>(),
            [false, true, false]
        );
        // A judged climb the other way counts even when not kept; without one, mismatch decides.
        let mut ds = pairs();
        ds[2].navigable = false;
        one_foot(&floors, &mut ds, 0.25, Climb::Down, Some(&xy));
        assert_eq!(kept(&ds), vec![(0, 1)]);
        let mut ds = pairs();
        ds.pop();
        one_foot(&floors, &mut ds, 0.25, Climb::Down, Some(&xy));
        assert_eq!(kept(&ds), vec![(3, 1)]);
    }

    #[test]
    fn a_stop_keeps_one_climb_to_each_floor_above() {
        // Floors: 0 a flight's top stop (2.2 m), 1 and 2 the upper floor (2.6 m; 1 beside the
        // stairwell, over its railing), 3 the stop below the top one (1.8 m).
        let floors: [f64; 4] = [2.2, 2.6, 2.6, 1.8];
        let d =
            |a: usize, b: usize, floor: f64, distance: f64| judged(&floors, a, b, floor, distance);
        let pairs = || {
            vec![
                d(0, 1, 0.2, 1.0),
                d(0, 2, 0.05, 2.0),
                d(1, 2, 0.0, 1.5),
                d(3, 0, 0.1, 0.6),
            ]
        };
        // Looking down, every viewpoint has one climb to each floor below: nothing changes.
        let mut ds = pairs();
        one_foot(&floors, &mut ds, 0.25, Climb::Down, None);
        assert_eq!(kept(&ds), kept(&pairs()));
        // Looking up, the top stop keeps the less mismatched of its two climbs to the upper floor;
        // the level pair and the climb from the stop below stay.
        let mut ds = pairs();
        one_foot(&floors, &mut ds, 0.25, Climb::Up, None);
        assert_eq!(kept(&ds), vec![(0, 2), (1, 2), (3, 0)]);
    }

    #[test]
    fn a_stop_keeps_one_climb_to_each_floor_below() {
        // Floors: 0 and 1 on the ground (0 m), 2 a stop on the treads (0.93 m), 3 a landing
        // (0.5 m), 4 the upper floor (2.6 m).
        let floors: [f64; 5] = [0.0, 0.0, 0.93, 0.5, 2.6];
        let d = |a: usize, b: usize, floor: f64, distance: f64, navigable| PairDecision {
            navigable,
            ..judged(&floors, a, b, floor, distance)
        };
        let mut ds = vec![
            d(0, 1, 0.0, 1.0, true),
            d(0, 2, 0.10, 1.6, true),
            d(1, 2, 0.05, 2.9, true),
            d(2, 3, 0.20, 1.5, true),
            d(2, 4, 0.0, 1.5, true),
        ];
        one_foot(&floors, &mut ds, 0.25, Climb::Down, None);
        let kept = kept(&ds);
        // Of the stop's two climbs to the ground the less mismatched stays; the landing is
        // another floor; the level pair and the climb to the stop from above are untouched.
        assert_eq!(kept, vec![(0, 1), (1, 2), (2, 3), (2, 4)]);
        // Equal mismatches: the shorter walk stays. A climb not kept does not count.
        let mut ds = vec![d(0, 2, 0.1, 1.6, true), d(1, 2, 0.1, 2.9, true)];
        one_foot(&floors, &mut ds, 0.25, Climb::Down, None);
        assert_eq!((ds[0].navigable, ds[1].navigable), (true, false));
        let mut ds = vec![d(0, 2, 0.1, 1.6, false), d(1, 2, 0.2, 2.9, true)];
        one_foot(&floors, &mut ds, 0.25, Climb::Down, None);
        assert_eq!((ds[0].navigable, ds[1].navigable), (false, true));
    }

    #[test]
    fn bad_settings_name_their_key() {
        let path = std::path::Path::new("mapper.json");
        assert!(MapperConfig::ours().check(path).is_ok());
        for (config, key) in [
            (
                MapperConfig {
                    floor_cell: 0.0,
                    ..MapperConfig::ours()
                },
                "floor_cell",
            ),
            (
                MapperConfig {
                    floor_tolerance: f64::NAN,
                    ..MapperConfig::ours()
                },
                "floor_tolerance",
            ),
            (
                MapperConfig {
                    max_distance: -1.0,
                    ..MapperConfig::default()
                },
                "max_distance",
            ),
        ] {
            let e = config.check(path).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("mapper.json"), "{e}");
        }
    }

    #[test]
    fn grid_candidates_equal_all_pairs_within_the_distance() {
        let pts: Vec<[f64; 2]> = (0..60)
            .map(|i| [((i * 37) % 23) as f64 * 0.7, ((i * 11) % 17) as f64 * 0.6])
            .collect();
        let mut brute = Vec::new();
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                if (pts[i][0] - pts[j][0]).hypot(pts[i][1] - pts[j][1]) <= 2.25 {
                    brute.push((i, j));
                }
            }
        }
        assert_eq!(candidate_pairs(&pts, 2.25), brute);
    }
}

//! Viewpoints and the ground-truth navigation graph: viewpoints on free floor about [`SPACING`] apart
//! (jittered) plus one in every doorway; `unobstructed` when the straight walk between two keeps a
//! round body ([`Body::Round`]) clear of walls, furniture and missing floor and is not longer than
//! the maximum edge length; `visible` by line of sight at camera height. In a house of several
//! storeys a walk that changes height (up or down a flight of stairs) is followed over the surfaces
//! under it ([`Levels::walkable`]): its feet step at most a riser and a half from one point to the
//! next, it keeps its head room, and it must arrive at the other viewpoint's floor, so it never
//! passes through a floor or a ceiling.

use rand::Rng;

use super::plan::{Plan, Rect};
use super::scene::Scene;
use super::stairs::Stair;

/// Camera height above the floor (m), as Matterport's tripod.
pub const CAMERA_HEIGHT: f32 = 1.5;
/// Viewpoint spacing (m), the default of `WorldConfig::spacing`: the grid a room's viewpoints are
/// drawn around, chosen so that the distance from each viewpoint to its nearest other one is
/// distributed as in the 90 real Matterport3D graphs (`scripts/reproduce/real_graphs.sh`).
pub const SPACING: f32 = 2.75;
/// The default of `WorldConfig::max_edge` (m): the real graphs' edge lengths, chosen with
/// [`SPACING`].
pub const MAX_EDGE: f32 = 5.0;
/// The default of `WorldConfig::max_climb` (m): the mapper's `stairs_max_climb`, so that an edge
/// along a flight joins neighbouring stops, as the real graphs' do.
pub const MAX_CLIMB: f32 = 1.2;
/// Clearance kept between a viewpoint and any obstacle (m).
const STANDOFF: f32 = 0.3;
/// Half-width of a walking body (m).
const BODY_RADIUS: f32 = 0.1;

/// How a walk keeps its body clear of an obstacle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Body {
    /// The ground truth's: a round body, `BODY_RADIUS` from every obstacle. It clears an
    /// obstacle's corner where it keeps that far from the corner itself.
    Round,
    /// Obstacles grown by `BODY_RADIUS` on every side, square corners and all: stricter than
    /// `Round` near a corner (up to 1.41 times as far out), and never looser (`Round` touches only
    /// where `Grown` does). The generator bridges a storey's viewpoints and keeps a house's
    /// largest component by it, so that a house is connected under either body and is drawn as it
    /// was before the ground truth's body was round (the shipped detector's training houses
    /// among them).
    Grown,
}

impl Body {
    /// True when the body standing at `p` touches `o`.
    fn touches(self, o: &Rect, p: [f32; 2]) -> bool {
        let grown = o.inflate(BODY_RADIUS).contains(p);
        match self {
            Body::Round => grown && o.distance_to(p) < BODY_RADIUS,
            Body::Grown => grown,
        }
    }

    /// True when the body walking straight from `a` to `b` touches `o`.
    fn sweeps(self, o: &Rect, a: [f32; 2], b: [f32; 2]) -> bool {
        let grown = o.inflate(BODY_RADIUS).hits_segment(a, b);
        match self {
            Body::Round => grown && o.distance_to_segment(a, b) < BODY_RADIUS,
            Body::Grown => grown,
        }
    }
}

/// True when `body` can walk straight from `a` to `b`.
pub fn walkable(obstacles: &[Rect], a: [f32; 2], b: [f32; 2], body: Body) -> bool {
    clear_of(obstacles, a, b, body)
}

/// True when the straight walk from `a` to `b` keeps `body` clear of every one of `rects`.
fn clear_of<'a>(
    rects: impl IntoIterator<Item = &'a Rect>,
    a: [f32; 2],
    b: [f32; 2],
    body: Body,
) -> bool {
    !rects.into_iter().any(|o| body.sweeps(o, a, b))
}

/// The symmetric `(unobstructed, visible)` flag matrices of `n` points from `pair(i, j)`, which
/// judges each pair `i < j` once.
fn pair_flags(
    n: usize,
    pair: impl Fn(usize, usize) -> (bool, bool),
) -> (Vec<Vec<bool>>, Vec<Vec<bool>>) {
    let mut unobstructed = vec![vec![false; n]; n];
    let mut visible = vec![vec![false; n]; n];
    for i in 0..n {
        for j in i + 1..n {
            let (walk, sight) = pair(i, j);
            unobstructed[i][j] = walk;
            unobstructed[j][i] = walk;
            visible[i][j] = sight;
            visible[j][i] = sight;
        }
    }
    (unobstructed, visible)
}

fn free(obstacles: &[Rect], p: [f32; 2], standoff: f32) -> bool {
    !obstacles.iter().any(|o| o.inflate(standoff).contains(p))
}

/// Places viewpoints: a grid about `spacing` apart in each room, jittered, and one in each doorway.
pub fn place_viewpoints(
    rng: &mut impl Rng,
    plan: &Plan,
    obstacles: &[Rect],
    spacing: f32,
) -> Vec<[f32; 2]> {
    let mut points = Vec::new();
    for room in &plan.rooms {
        let r = room.interior();
        let nx = (r.width() / spacing).round().max(1.0) as usize;
        let ny = (r.depth() / spacing).round().max(1.0) as usize;
        for i in 0..nx {
            for j in 0..ny {
                let cx = r.x0 + (i as f32 + 0.5) * r.width() / nx as f32;
                let cy = r.y0 + (j as f32 + 0.5) * r.depth() / ny as f32;
                // Jitter, then search outwards for free floor.
                let inner = r.inflate(-STANDOFF);
                let found = (0..40).find_map(|k| {
                    let radius = 0.25 + 0.03 * k as f32;
                    let p = [
                        cx + rng.random_range(-radius..=radius),
                        cy + rng.random_range(-radius..=radius),
                    ];
                    (inner.contains(p) && free(obstacles, p, STANDOFF)).then_some(p)
                });
                if let Some(p) = found {
                    points.push(p);
                }
            }
        }
    }
    for door in &plan.doors {
        points.push(door.center);
    }
    points
}

/// The graph over `points` for `body`: `(unobstructed, visible)` as n x n symmetric flag matrices.
pub fn ground_truth(
    points: &[[f32; 2]],
    obstacles: &[Rect],
    scene: &Scene,
    max_edge: f32,
    body: Body,
) -> (Vec<Vec<bool>>, Vec<Vec<bool>>) {
    pair_flags(points.len(), |i, j| {
        let (a, b) = (points[i], points[j]);
        let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        let walk = d <= max_edge && walkable(obstacles, a, b, body);
        let sight = walk
            || !scene.segment_blocked(
                [a[0], a[1], CAMERA_HEIGHT],
                [b[0], b[1], CAMERA_HEIGHT],
                |_| true,
            );
        (walk, sight)
    })
}

/// The tallest step a walk takes from one sampled point to the next (m).
const STEP_UP: f32 = 0.28;
/// The head room a walk needs above its feet (m).
const HEAD_ROOM: f32 = 1.9;
/// How far apart a followed walk's points are sampled (m).
const SAMPLE: f32 = 0.05;

/// A viewpoint's place in a house of storeys: floor position, the height of the floor under it,
/// its storey, and the flight of stairs it stands on, if any.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NavPoint {
    pub p: [f32; 2],
    pub floor: f32,
    pub storey: usize,
    pub stair: Option<usize>,
}

/// One storey as a walk sees it.
pub struct Level {
    /// The height of its floor.
    pub z: f32,
    /// Walls, furniture, door leaves and railings.
    pub obstacles: Vec<Rect>,
    /// Floor that is not there to walk on at this height: the flight on the storey it starts
    /// from (it is walked on its treads), the stairwell on the storey above.
    pub voids: Vec<Rect>,
}

/// The storeys and flights of a house, for the ground truth.
pub struct Levels {
    pub levels: Vec<Level>,
    pub stairs: Vec<Stair>,
}

impl Levels {
    /// The heights of the surfaces under `p`: a tread when it lies on a flight, else every
    /// storey's floor that is there.
    fn surfaces(&self, p: [f32; 2]) -> Vec<(f32, usize)> {
        if let Some(s) = self.stairs.iter().find(|s| s.rect.contains(p)) {
            return vec![(s.tread_height(p), s.from)];
        }
        self.levels
            .iter()
            .enumerate()
            .filter(|(_, l)| !l.voids.iter().any(|v| v.contains(p)))
            .map(|(k, l)| (l.z, k))
            .collect()
    }

    /// True when `body` can walk straight (in plan) from `a` to `b`: on one storey's floor, the
    /// plain test against its obstacles and voids; otherwise the walk is followed over the
    /// surfaces under it (see the module's documentation).
    pub fn walkable(&self, a: &NavPoint, b: &NavPoint, body: Body) -> bool {
        if a.storey == b.storey && a.stair.is_none() && b.stair.is_none() {
            let level = &self.levels[a.storey];
            return clear_of(level.obstacles.iter().chain(&level.voids), a.p, b.p, body);
        }
        let len = (b.p[0] - a.p[0]).hypot(b.p[1] - a.p[1]);
        let n = (len / SAMPLE).ceil().max(1.0) as usize;
        let mut feet = a.floor;
        for i in 1..=n {
            let t = i as f32 / n as f32;
            let q = [
                a.p[0] + t * (b.p[0] - a.p[0]),
                a.p[1] + t * (b.p[1] - a.p[1]),
            ];
            let Some(&(z, level)) = self
                .surfaces(q)
                .iter()
                .min_by(|x, y| (x.0 - feet).abs().total_cmp(&(y.0 - feet).abs()))
            else {
                return false;
            };
            if (z - feet).abs() > STEP_UP {
                return false;
            }
            let obstacles = &self.levels[level].obstacles;
            if obstacles.iter().any(|o| body.touches(o, q)) {
                return false;
            }
            // Head room: the lowest floor above the feet that is there over `q`.
            let above = self
                .levels
                .iter()
                .filter(|l| l.z > z + 0.1 && !l.voids.iter().any(|v| v.contains(q)))
                .map(|l| l.z)
                .fold(f32::INFINITY, f32::min);
            if above - z < HEAD_ROOM {
                return false;
            }
            feet = z;
        }
        (feet - b.floor).abs() < 0.05
    }
}

/// How long a ground-truth edge may be and how much it may climb (m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EdgeLimits {
    /// In 3D, from floor to floor.
    pub length: f32,
    /// Between the two floors.
    pub climb: f32,
}

/// The graph over `points` of a house of storeys for `body` (the ground truth with
/// [`Body::Round`]): `(unobstructed, visible)` as n x n symmetric flag matrices, every edge within
/// `limits`. `blocked` is the line-of-sight test between two camera positions.
pub fn ground_truth_levels(
    points: &[NavPoint],
    levels: &Levels,
    blocked: impl Fn([f32; 3], [f32; 3]) -> bool,
    limits: EdgeLimits,
    body: Body,
) -> (Vec<Vec<bool>>, Vec<Vec<bool>>) {
    pair_flags(points.len(), |i, j| {
        let (a, b) = (&points[i], &points[j]);
        let d =
            ((a.p[0] - b.p[0]).powi(2) + (a.p[1] - b.p[1]).powi(2) + (a.floor - b.floor).powi(2))
                .sqrt();
        let walk = d <= limits.length
            && (a.floor - b.floor).abs() <= limits.climb
            && levels.walkable(a, b, body);
        let sight = walk
            || !blocked(
                [a.p[0], a.p[1], a.floor + CAMERA_HEIGHT],
                [b.p[0], b.p[1], b.floor + CAMERA_HEIGHT],
            );
        (walk, sight)
    })
}

/// The connected components of an adjacency matrix, as a component index (0, 1, ...) per node in
/// the order of each component's first node ([`crate::graph::components`]).
pub fn components(adjacency: &[Vec<bool>]) -> Vec<usize> {
    crate::graph::components(&crate::graph::adjacency(adjacency.len(), |i, j| {
        adjacency[i][j]
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn viewpoints_stand_on_a_grid_of_the_spacing_plus_one_per_doorway() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let plan = crate::world::plan::generate(&mut rng, 6);
        for spacing in [2.25f32, 2.75, 4.0] {
            // On a free floor every grid cell finds its point: round(side / spacing) cells a side,
            // at least one.
            let cells: usize = plan
                .rooms
                .iter()
                .map(|room| {
                    let r = room.interior();
                    let n = |side: f32| (side / spacing).round().max(1.0) as usize;
                    n(r.width()) * n(r.depth())
                })
                .sum();
            let points = place_viewpoints(&mut rng, &plan, &[], spacing);
            assert_eq!(points.len(), cells + plan.doors.len(), "spacing {spacing}");
            for door in &plan.doors {
                assert!(points.contains(&door.center));
            }
        }
    }

    #[test]
    fn a_round_body_clears_a_corner_that_the_grown_rectangle_blocks() {
        let wall = [Rect::new(0.0, 0.0, 1.0, 1.0)];
        // Diagonally past the corner (1, 1), 0.12 m from it: within the grown rectangle's square
        // corner (0.1 m in x and in y), beyond the round body's 0.1 m.
        let off = 1.0 + 0.12 / 2f32.sqrt();
        let (a, b) = ([off - 1.0, off + 1.0], [off + 1.0, off - 1.0]);
        assert!(walkable(&wall, a, b, Body::Round));
        assert!(!walkable(&wall, a, b, Body::Grown));
        // Along the face 0.09 m off it, both bodies touch; 0.11 m off, neither does.
        for (y, clear) in [(1.09, false), (1.11, true)] {
            for body in [Body::Round, Body::Grown] {
                assert_eq!(
                    walkable(&wall, [-1.0, y], [2.0, y], body),
                    clear,
                    "{body:?} {y}"
                );
            }
        }
    }
}

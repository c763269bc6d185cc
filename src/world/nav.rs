//! Viewpoints and the ground-truth navigation graph: viewpoints on free floor about 2.25 m apart
//! (jittered) plus one in every doorway; `unobstructed` when the straight walk between two is clear
//! of walls and furniture and not longer than the maximum edge length; `visible` by line of sight at
//! camera height.

use rand::Rng;

use super::plan::{Plan, Rect};
use super::scene::Scene;

/// Camera height above the floor (m), as Matterport's tripod.
pub const CAMERA_HEIGHT: f32 = 1.5;
/// Viewpoint spacing (m): Matterport's average distance between 2D locations.
pub const SPACING: f32 = 2.25;
/// Clearance kept between a viewpoint and any obstacle (m).
const STANDOFF: f32 = 0.3;
/// Half-width of a walking body: obstacles are grown by this much for `unobstructed`.
const BODY_RADIUS: f32 = 0.1;

/// True when a body can walk straight from `a` to `b`.
pub fn walkable(obstacles: &[Rect], a: [f32; 2], b: [f32; 2]) -> bool {
    !obstacles
        .iter()
        .any(|o| o.inflate(BODY_RADIUS).hits_segment(a, b))
}

fn free(obstacles: &[Rect], p: [f32; 2], standoff: f32) -> bool {
    !obstacles.iter().any(|o| o.inflate(standoff).contains(p))
}

/// Places viewpoints: a jittered grid in each room and one in each doorway.
pub fn place_viewpoints(rng: &mut impl Rng, plan: &Plan, obstacles: &[Rect]) -> Vec<[f32; 2]> {
    let mut points = Vec::new();
    for room in &plan.rooms {
        let r = room.interior();
        let nx = (r.width() / SPACING).round().max(1.0) as usize;
        let ny = (r.depth() / SPACING).round().max(1.0) as usize;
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

/// The ground-truth graph over `points`: `(unobstructed, visible)` as n x n symmetric flag matrices.
pub fn ground_truth(
    points: &[[f32; 2]],
    obstacles: &[Rect],
    scene: &Scene,
    max_edge: f32,
) -> (Vec<Vec<bool>>, Vec<Vec<bool>>) {
    let n = points.len();
    let mut unobstructed = vec![vec![false; n]; n];
    let mut visible = vec![vec![false; n]; n];
    for i in 0..n {
        for j in i + 1..n {
            let (a, b) = (points[i], points[j]);
            let d = ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
            let walk = d <= max_edge && walkable(obstacles, a, b);
            let sight = walk
                || !scene.segment_blocked(
                    [a[0], a[1], CAMERA_HEIGHT],
                    [b[0], b[1], CAMERA_HEIGHT],
                    |_| true,
                );
            unobstructed[i][j] = walk;
            unobstructed[j][i] = walk;
            visible[i][j] = sight;
            visible[j][i] = sight;
        }
    }
    (unobstructed, visible)
}

/// The connected components of an adjacency matrix, as a component index (0, 1, ...) per node in
/// the order of each component's first node ([`crate::graph::components`]).
pub fn components(adjacency: &[Vec<bool>]) -> Vec<usize> {
    crate::graph::components(&crate::graph::adjacency(adjacency.len(), |i, j| {
        adjacency[i][j]
    }))
}

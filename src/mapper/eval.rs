//! Measuring a predicted graph against the ground truth: edge precision, recall and F1, the share of
//! connected pairs that stay connected, and the thesis's own measure (section 5.1): of random
//! start/goal pairs, how many predicted paths are fully traversable in the ground truth.

use rand::{Rng, SeedableRng};
use serde::Serialize;

use crate::graph::{bfs_path, components};
use crate::matterport::Viewpoint;

/// Edge sets as adjacency lists over included viewpoints (the simulator's rule).
fn adjacency(vps: &[Viewpoint]) -> Vec<Vec<usize>> {
    crate::graph::adjacency(vps.len(), |i, j| {
        j != i && vps[i].unobstructed[j] && vps[i].included && vps[j].included
    })
}

/// A predicted graph's scores against the ground truth.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct MapScores {
    pub true_edges: usize,
    pub predicted_edges: usize,
    pub correct_edges: usize,
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    /// Of the pairs connected in the ground truth, the share connected in the prediction.
    pub connected_pairs_kept: f64,
    /// Random start/goal pairs (connected in the truth) tried, those with a predicted path, and
    /// those whose predicted path uses only true edges.
    pub paths: usize,
    pub paths_found: usize,
    pub paths_traversable: usize,
    /// Pairs connected in the truth, and of those connected in the prediction (for pooling).
    pub connected_pairs: usize,
    pub connected_pairs_both: usize,
    /// Random start/goal pairs on different storeys (floors more than `STOREY_SPAN` apart; a
    /// third as many as `paths`, drawn after them), those with a predicted path, and those whose
    /// predicted path uses only true edges. None in a scan of one storey.
    pub storey_paths: usize,
    pub storey_paths_found: usize,
    pub storey_paths_traversable: usize,
}

impl MapScores {
    /// Pools another graph's counts into this one (rates are recomputed by [`MapScores::finish`]).
    pub fn add(&mut self, o: &MapScores) {
        self.true_edges += o.true_edges;
        self.predicted_edges += o.predicted_edges;
        self.correct_edges += o.correct_edges;
        self.paths += o.paths;
        self.paths_found += o.paths_found;
        self.paths_traversable += o.paths_traversable;
        self.connected_pairs += o.connected_pairs;
        self.connected_pairs_both += o.connected_pairs_both;
        self.storey_paths += o.storey_paths;
        self.storey_paths_found += o.storey_paths_found;
        self.storey_paths_traversable += o.storey_paths_traversable;
    }

    /// The rates from the pooled counts.
    pub fn finish(mut self) -> Self {
        let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
        self.precision = ratio(self.correct_edges, self.predicted_edges);
        self.recall = ratio(self.correct_edges, self.true_edges);
        self.f1 = if self.precision + self.recall > 0.0 {
            2.0 * self.precision * self.recall / (self.precision + self.recall)
        } else {
            0.0
        };
        self.connected_pairs_kept = ratio(self.connected_pairs_both, self.connected_pairs);
        self
    }
}

/// Routes between up to `wanted` random pairs of `candidates` that `accept` (at most 100 draws a
/// route): how many were tried, how many have a path in the prediction `pa` (fewest edges, the
/// thesis's unit weights), and how many of those take only edges of the truth `ta`.
fn routes(
    rng: &mut impl Rng,
    candidates: &[usize],
    wanted: usize,
    pa: &[Vec<usize>],
    ta: &[Vec<usize>],
    accept: impl Fn(usize, usize) -> bool,
) -> (usize, usize, usize) {
    let (mut tried, mut found, mut traversable) = (0, 0, 0);
    let mut draws = 0;
    while tried < wanted && draws < 100 * wanted {
        draws += 1;
        let s = candidates[rng.random_range(0..candidates.len())];
        let g = candidates[rng.random_range(0..candidates.len())];
        if !accept(s, g) {
            continue;
        }
        tried += 1;
        if let Some(path) = bfs_path(pa, s, g) {
            found += 1;
            traversable += path.windows(2).all(|w| ta[w[0]].contains(&w[1])) as usize;
        }
    }
    (tried, found, traversable)
}

/// Scores `pred` against `truth` (same viewpoints, same order) with `n_paths` seeded random pairs.
pub fn evaluate(pred: &[Viewpoint], truth: &[Viewpoint], n_paths: usize, seed: u64) -> MapScores {
    let (pa, ta) = (adjacency(pred), adjacency(truth));
    let n = truth.len();
    let edges = |a: &[Vec<usize>]| a.iter().map(|l| l.len()).sum::<usize>() / 2;
    let correct = (0..n)
        .map(|i| {
            pa[i]
                .iter()
                .filter(|&&j| j > i && ta[i].contains(&j))
                .count()
        })
        .sum::<usize>();
    let (true_edges, predicted_edges) = (edges(&ta), edges(&pa));
    let (pc, tc) = (components(&pa), components(&ta));
    let (mut connected, mut kept) = (0usize, 0usize);
    for i in 0..n {
        for j in i + 1..n {
            if tc[i] == tc[j] && truth[i].included && truth[j].included {
                connected += 1;
                kept += (pc[i] == pc[j]) as usize;
            }
        }
    }
    // The thesis's measure: random pairs, the predicted path (fewest edges, the thesis's unit
    // weights), every step a true edge.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let candidates: Vec<usize> = (0..n)
        .filter(|&i| truth[i].included && !ta[i].is_empty())
        .collect();
    let (paths, found, traversable) = if candidates.len() >= 2 {
        routes(&mut rng, &candidates, n_paths, &pa, &ta, |s, g| {
            s != g && tc[s] == tc[g]
        })
    } else {
        (0, 0, 0)
    };
    // Then pairs on different storeys, when the scan has several.
    let floor = |i: usize| truth[i].position()[2] - truth[i].height;
    let apart = |s: usize, g: usize| (floor(s) - floor(g)).abs() > STOREY_SPAN && tc[s] == tc[g];
    let spans = candidates
        .iter()
        .any(|&s| candidates.iter().any(|&g| apart(s, g)));
    let (storey_paths, storey_found, storey_traversable) = if spans {
        routes(&mut rng, &candidates, n_paths / 3, &pa, &ta, apart)
    } else {
        (0, 0, 0)
    };
    MapScores {
        true_edges,
        predicted_edges,
        correct_edges: correct,
        paths,
        paths_found: found,
        paths_traversable: traversable,
        connected_pairs: connected,
        connected_pairs_both: kept,
        storey_paths,
        storey_paths_found: storey_found,
        storey_paths_traversable: storey_traversable,
        ..MapScores::default()
    }
    .finish()
}

/// Percentiles of a sample (linear interpolation between order statistics), with its mean.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Spread {
    pub count: usize,
    pub mean: f64,
    pub p5: f64,
    pub p25: f64,
    pub median: f64,
    pub p75: f64,
    pub p90: f64,
    pub p95: f64,
    pub p99: f64,
    pub max: f64,
}

impl Spread {
    /// The quantiles a table shows, named.
    pub fn quantiles(&self) -> [(&'static str, f64); 5] {
        [
            ("p5", self.p5),
            ("median", self.median),
            ("p90", self.p90),
            ("p99", self.p99),
            ("max", self.max),
        ]
    }

    /// The spread of `values` (all zero when there are none).
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            let x = q * (v.len() - 1) as f64;
            let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
            v[lo] + (v[hi] - v[lo]) * (x - lo as f64)
        };
        Self {
            count: v.len(),
            mean: v.iter().sum::<f64>() / v.len() as f64,
            p5: at(0.05),
            p25: at(0.25),
            median: at(0.5),
            p75: at(0.75),
            p90: at(0.9),
            p95: at(0.95),
            p99: at(0.99),
            max: v[v.len() - 1],
        }
    }
}

/// The shape of navigation graphs, pooled over scans: what the world's houses are compared with
/// the real Matterport3D graphs on (edges between included viewpoints, the simulator's rule).
#[derive(Clone, Debug, Default)]
pub struct GraphShape {
    scans: usize,
    viewpoints: usize,
    /// Scans whose camera heights span more than [`STOREY_SPAN`].
    multi_storey: usize,
    lengths: Vec<f64>,
    climbs: Vec<f64>,
    spacing: Vec<f64>,
    degrees: Vec<f64>,
}

/// A scan whose cameras' heights span more than this (m) has more than one storey.
pub const STOREY_SPAN: f64 = 2.0;
/// An edge whose ends' camera heights differ by more than this (m) climbs (stairs).
pub const CLIMB: f64 = 0.5;

/// [`GraphShape`]'s figures.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ShapeSummary {
    pub scans: usize,
    pub viewpoints: usize,
    pub edges: usize,
    pub multi_storey_scans: usize,
    /// Horizontal edge length (m).
    pub edge_length: Spread,
    /// |height difference| of an edge's ends (m).
    pub edge_climb: Spread,
    /// The share of edges climbing more than [`CLIMB`].
    pub climbing_share: f64,
    /// Each viewpoint's distance to its nearest other viewpoint (3D, m).
    pub nearest_spacing: Spread,
    pub degree: Spread,
}

impl ShapeSummary {
    /// The spreads a table shows, named with their unit.
    pub fn spreads(&self) -> [(&'static str, &Spread); 3] {
        [
            ("edge length (m)", &self.edge_length),
            ("nearest viewpoint (m)", &self.nearest_spacing),
            ("edge climb (m)", &self.edge_climb),
        ]
    }
}

impl GraphShape {
    /// Adds one scan's graph.
    pub fn add(&mut self, vps: &[Viewpoint]) {
        let adj = adjacency(vps);
        let pos: Vec<[f64; 3]> = vps.iter().map(Viewpoint::position).collect();
        let included: Vec<usize> = (0..vps.len()).filter(|&i| vps[i].included).collect();
        self.scans += 1;
        self.viewpoints += included.len();
        let z: Vec<f64> = included.iter().map(|&i| pos[i][2]).collect();
        let span =
            z.iter().copied().fold(f64::MIN, f64::max) - z.iter().copied().fold(f64::MAX, f64::min);
        self.multi_storey += (span > STOREY_SPAN) as usize;
        for &i in &included {
            self.degrees.push(adj[i].len() as f64);
            for &j in adj[i].iter().filter(|&&j| j > i) {
                let (a, b) = (pos[i], pos[j]);
                self.lengths.push((a[0] - b[0]).hypot(a[1] - b[1]));
                self.climbs.push((a[2] - b[2]).abs());
            }
            let nearest = included
                .iter()
                .filter(|&&j| j != i)
                .map(|&j| {
                    let (a, b) = (pos[i], pos[j]);
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            if nearest.is_finite() {
                self.spacing.push(nearest);
            }
        }
    }

    /// The horizontal lengths of the edges added so far (m), in the order added.
    pub fn edge_lengths(&self) -> &[f64] {
        &self.lengths
    }

    /// Each included viewpoint's distance (3D, m) to its nearest other one, in the order added.
    pub fn nearest_spacings(&self) -> &[f64] {
        &self.spacing
    }

    pub fn summary(&self) -> ShapeSummary {
        let climbing = self.climbs.iter().filter(|&&c| c > CLIMB).count();
        ShapeSummary {
            scans: self.scans,
            viewpoints: self.viewpoints,
            edges: self.lengths.len(),
            multi_storey_scans: self.multi_storey,
            edge_length: Spread::of(&self.lengths),
            edge_climb: Spread::of(&self.climbs),
            climbing_share: if self.lengths.is_empty() {
                0.0
            } else {
                climbing as f64 / self.lengths.len() as f64
            },
            nearest_spacing: Spread::of(&self.spacing),
            degree: Spread::of(&self.degrees),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vp(position: [f64; 3], unobstructed: Vec<bool>) -> Viewpoint {
        Viewpoint {
            image_id: format!("{position:?}"),
            pose: Viewpoint::upright_pose(position, 0.0),
            included: true,
            visible: unobstructed.clone(),
            unobstructed,
            height: 1.5,
        }
    }

    #[test]
    fn routes_between_storeys_are_counted_apart_and_need_the_stairs() {
        // Storey 0: A, B; the flight: S (tread 1.3 m); storey 1: C, D (floor 2.6 m). The truth is
        // the chain A-B-S-C-D; a map that joins B to C directly (through the ceiling) instead of
        // over S gives routes between storeys that are not walkable.
        let at = [
            [0.0, 0.0, 1.5],
            [2.0, 0.0, 1.5],
            [3.0, 0.0, 2.8],
            [4.0, 0.0, 4.1],
            [6.0, 0.0, 4.1],
        ];
        let chain = |edges: &[(usize, usize)]| -> Vec<Viewpoint> {
            (0..5)
                .map(|i| {
                    let u = (0..5)
                        .map(|j| {
                            edges
                                .iter()
                                .any(|&(a, b)| (a, b) == (i, j) || (b, a) == (i, j))
                        })
                        .collect();
                    vp(at[i], u)
                })
                .collect()
        };
        let truth = chain(&[(0, 1), (1, 2), (2, 3), (3, 4)]);
        let s = evaluate(&truth, &truth, 30, 3);
        assert_eq!(s.storey_paths, 10);
        assert_eq!((s.storey_paths_found, s.storey_paths_traversable), (10, 10));
        let through = chain(&[(0, 1), (1, 3), (3, 4), (2, 3)]);
        let t = evaluate(&through, &truth, 30, 3);
        assert_eq!(t.storey_paths, 10);
        // Routes between storeys join A or B to C or D (S is within 2 m of every floor), and each
        // takes B-C, which is not walkable.
        assert_eq!(t.storey_paths_traversable, 0);
        // One storey: none.
        let flat = vec![
            vp([0.0, 0.0, 1.5], vec![false, true]),
            vp([1.0, 0.0, 1.5], vec![true, false]),
        ];
        assert_eq!(evaluate(&flat, &flat, 30, 3).storey_paths, 0);
    }

    #[test]
    fn spread_interpolates_between_order_statistics() {
        let s = Spread::of(&[5.0, 1.0, 4.0, 2.0, 3.0]);
        assert_eq!((s.count, s.mean, s.median, s.max), (5, 3.0, 3.0, 5.0));
        // Order statistics 1..5 at positions 0..4: q maps to 1 + 4q.
        assert!((s.p5 - 1.2).abs() < 1e-12);
        assert!((s.p25 - 2.0).abs() < 1e-12);
        assert!((s.p90 - 4.6).abs() < 1e-12);
        assert_eq!(Spread::of(&[]), Spread::default());
    }

    #[test]
    fn graph_shape_measures_lengths_climbs_spacing_and_storeys() {
        // A and B 5 m apart on one floor, C 3 m above B (a storey up), edges A-B and B-C, and D
        // excluded (its edge to A does not count, nor its position).
        let vps = vec![
            vp([0.0, 0.0, 1.5], vec![false, true, false, true]),
            vp([3.0, 4.0, 1.5], vec![true, false, true, false]),
            vp([3.0, 4.0, 4.5], vec![false, true, false, false]),
            Viewpoint {
                included: false,
                ..vp([0.1, 0.0, 1.5], vec![true, false, false, false])
            },
        ];
        let mut shape = GraphShape::default();
        shape.add(&vps);
        let s = shape.summary();
        assert_eq!(
            (s.scans, s.viewpoints, s.edges, s.multi_storey_scans),
            (1, 3, 2, 1)
        );
        assert_eq!((s.edge_length.median, s.edge_length.max), (2.5, 5.0));
        assert_eq!(s.edge_climb.max, 3.0);
        assert_eq!(s.climbing_share, 0.5);
        // Nearest others: A 5 m (B), B 3 m (C), C 3 m (B).
        assert_eq!(
            (s.nearest_spacing.median, s.nearest_spacing.max),
            (3.0, 5.0)
        );
        assert!((s.degree.mean - 4.0 / 3.0).abs() < 1e-12);
    }
}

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
    let (mut paths, mut found, mut traversable) = (0, 0, 0);
    if candidates.len() >= 2 {
        let mut tries = 0;
        while paths < n_paths && tries < 100 * n_paths {
            tries += 1;
            let s = candidates[rng.random_range(0..candidates.len())];
            let g = candidates[rng.random_range(0..candidates.len())];
            if s == g || tc[s] != tc[g] {
                continue;
            }
            paths += 1;
            if let Some(path) = bfs_path(&pa, s, g) {
                found += 1;
                traversable += path.windows(2).all(|w| ta[w[0]].contains(&w[1])) as usize;
            }
        }
    }
    MapScores {
        true_edges,
        predicted_edges,
        correct_edges: correct,
        paths,
        paths_found: found,
        paths_traversable: traversable,
        connected_pairs: connected,
        connected_pairs_both: kept,
        ..MapScores::default()
    }
    .finish()
}

//! Measuring the guide on random start/goal pairs: does an instruction name only objects that are
//! truly visible along its route (the views' annotations), does the route walk only edges of the
//! scan's own graph, and how long does a query take.

use std::collections::HashSet;
use std::path::Path;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use serde::Serialize;

use super::query::{answer, hops_from, load_objects};
use super::{EdgeWeight, Guidance, Query};
use crate::classes::named_classes;
use crate::error::Result;
use crate::mapper::features::{ObjectMap, objects_from_annotations};
use crate::matterport::{self, ScansDir, Viewpoint};
use crate::nmt::translate::Translator;
use crate::progress::Progress;
use crate::views::{VIEWS_PER_VIEWPOINT, ViewSpec};

/// One scan as the evaluation reads it: the graph walked, the scan's own graph, the objects
/// keywords are chosen from and the annotated objects instructions are checked against.
pub struct EvalScan {
    pub scan: String,
    pub graph: Vec<Viewpoint>,
    pub truth: Vec<Viewpoint>,
    pub objects: ObjectMap,
    pub annotated: ObjectMap,
    pub spec: ViewSpec,
}

impl EvalScan {
    /// Reads scan `scan` of `scans`: the graph at `map` (default: the scan's own graph), and the
    /// keyword objects from the COCO file `keyword_objects` (default: the views' annotations).
    pub fn load(
        scans: &ScansDir,
        scan: &str,
        map: Option<&Path>,
        keyword_objects: Option<&Path>,
    ) -> Result<Self> {
        let truth = scans.viewpoints(scan)?;
        let graph = match map {
            Some(path) => {
                let graph = matterport::read_connectivity(path)?;
                crate::mapper::check_same_viewpoints(&graph, &truth, path)?;
                graph
            }
            None => truth.clone(),
        };
        let (annotated, spec) = load_objects(scans.root(), scan, None)?;
        let objects = match keyword_objects {
            None => annotated.clone(),
            Some(path) => objects_from_annotations(path)?,
        };
        Ok(Self {
            scan: scan.to_string(),
            graph,
            truth,
            objects,
            annotated,
            spec,
        })
    }
}

/// One answered query and how it fared.
#[derive(Clone, Debug, Serialize)]
pub struct EvalRecord {
    pub guidance: Guidance,
    /// The classes the instruction names.
    pub named: Vec<String>,
    /// Every class named is annotated in some view of some viewpoint of the route.
    pub all_visible: bool,
    /// Every step of the route is an edge of the scan's own graph.
    pub traversable: bool,
    /// The query's time (planning and translation).
    pub seconds: f64,
}

/// Answers `pairs` random queries, pair `k` in scan `k mod scans.len()`: the start an included
/// viewpoint with an edge, the goal another viewpoint it reaches, both drawn with `seed`, keyword
/// draws seeded `seed + k`. Pairs without such a start or goal are skipped; a query that fails is
/// reported through `progress` and counted. `keyword_score` is [`Query::keyword_score`].
pub fn evaluate(
    scans: &[EvalScan],
    pairs: usize,
    seed: u64,
    keyword_score: f32,
    translator: &Translator,
    progress: &dyn Progress,
) -> EvalRun {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut run = EvalRun::default();
    if scans.is_empty() {
        return run;
    }
    progress.start("queries", pairs as u64);
    for k in 0..pairs {
        let s = &scans[k % scans.len()];
        // Starts with somewhere to go: an included viewpoint with an edge.
        let included: Vec<usize> = (0..s.graph.len())
            .filter(|&i| s.graph[i].included && s.graph[i].unobstructed.iter().any(|&e| e))
            .collect();
        if included.is_empty() {
            continue;
        }
        let from = included[rng.random_range(0..included.len())];
        let reachable: Vec<usize> = hops_from(&s.graph, from)
            .iter()
            .enumerate()
            .filter(|(i, d)| *i != from && d.is_some())
            .map(|(i, _)| i)
            .collect();
        if reachable.is_empty() {
            continue;
        }
        let to = reachable[rng.random_range(0..reachable.len())];
        let q = Query {
            scan: &s.scan,
            viewpoints: &s.graph,
            objects: &s.objects,
            from,
            to,
            weight: EdgeWeight::Hops,
            keyword_score,
            spec: s.spec,
            seed: seed.wrapping_add(k as u64),
        };
        let t = Instant::now();
        let g = match answer(&q, translator) {
            Ok(g) => g,
            Err(e) => {
                progress.info(&format!("query {k}: {e}"));
                run.failed += 1;
                progress.advance(1);
                continue;
            }
        };
        let seconds = t.elapsed().as_secs_f64();
        run.records.push(judge(s, g, seconds));
        progress.advance(1);
    }
    progress.finish();
    run
}

/// What [`evaluate`] gives: the answered queries, and how many drawn queries got no answer.
#[derive(Clone, Debug, Default)]
pub struct EvalRun {
    pub records: Vec<EvalRecord>,
    pub failed: usize,
}

/// Checks one answer against the scan's annotations and its own graph.
fn judge(s: &EvalScan, g: Guidance, seconds: f64) -> EvalRecord {
    // Everything the path's viewpoints truly see (the annotations), in any of their 8 views.
    let seen: HashSet<u32> = g
        .path
        .iter()
        .flat_map(|vp| (0..VIEWS_PER_VIEWPOINT).map(move |v| (vp.clone(), v)))
        .flat_map(|key| s.annotated.get(&key).cloned().unwrap_or_default())
        .map(|o| o.class_id)
        .collect();
    let words = crate::nmt::r2r::tokenize(&g.instruction);
    let named = named_classes(&words);
    let all_visible = named.iter().all(|c| seen.contains(c));
    let index = |id: &str| s.truth.iter().position(|v| v.image_id == id);
    let traversable = g.path.windows(2).all(|w| {
        matches!((index(&w[0]), index(&w[1])), (Some(a), Some(b)) if s.truth[a].unobstructed.get(b) == Some(&true))
    });
    EvalRecord {
        named: named
            .iter()
            .filter_map(|&c| crate::classes::spoken_name(c).map(String::from))
            .collect(),
        guidance: g,
        all_visible,
        traversable,
        seconds,
    }
}

/// The counts and latencies of an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EvalSummary {
    /// Queries answered.
    pub queries: usize,
    /// Queries drawn that got no answer (an error, e.g. nothing seen to name).
    pub failed: usize,
    /// Instructions that name only objects visible along their route.
    pub all_visible: usize,
    /// Routes that walk only edges of the scan's own graph.
    pub traversable: usize,
    /// The median and the largest query time (NaN and 0 without queries).
    pub median_seconds: f64,
    pub max_seconds: f64,
}

impl EvalSummary {
    pub fn of(run: &EvalRun) -> Self {
        let records = &run.records;
        let seconds: Vec<f64> = records.iter().map(|r| r.seconds).collect();
        Self {
            queries: records.len(),
            failed: run.failed,
            all_visible: records.iter().filter(|r| r.all_visible).count(),
            traversable: records.iter().filter(|r| r.traversable).count(),
            median_seconds: crate::stats::median(&seconds),
            max_seconds: seconds
                .iter()
                .copied()
                .max_by(f64::total_cmp)
                .unwrap_or(0.0),
        }
    }
}

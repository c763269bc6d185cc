//! The guide (thesis chapter 4): the path between two viewpoints on the reachability graph by
//! Dijkstra (Algorithm 3), a keyword object per viewpoint by a Pareto front of prominence and
//! relevance (Algorithm 4), and the keyword phrase that the encoder-decoder turns into English.
//! [`query`] answers a query from files and an instruction model, [`eval`] measures the answers,
//! [`route`] draws them.

pub mod eval;
pub mod query;
pub mod route;

pub use query::{
    answer, demo_routes, detect_along, hops_from, load_objects, view_image, viewpoint_index,
};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::mapper::features::{ObjectMap, ViewObject};
use crate::mapper::view_index;
use crate::matterport::{Viewpoint, heading_between, wrap_deg};
use crate::views::{VIEWS_PER_VIEWPOINT, ViewSpec};

/// How an edge of the graph is weighed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EdgeWeight {
    /// Every edge weighs 1 (the thesis).
    #[default]
    Hops,
    /// The edge's 2D length in metres.
    Metres,
}

/// The shortest path from `from` to `to` (indices into `viewpoints`) over the navigable edges of
/// included viewpoints (`unobstructed` read above the diagonal), by Dijkstra's algorithm
/// ([`crate::graph::dijkstra_path`], edges in row order, so ties go the same way on every run);
/// `None` when the goal cannot be reached.
pub fn shortest_path(
    viewpoints: &[Viewpoint],
    from: usize,
    to: usize,
    weight: EdgeWeight,
) -> Option<Vec<usize>> {
    let mut edges = Vec::new();
    for (i, a) in viewpoints.iter().enumerate() {
        for (j, b) in viewpoints.iter().enumerate().skip(i + 1) {
            if a.included && b.included && a.unobstructed.get(j).copied().unwrap_or(false) {
                let w = match weight {
                    EdgeWeight::Hops => 1.0,
                    EdgeWeight::Metres => {
                        let (p, q) = (a.position(), b.position());
                        (p[0] - q[0]).hypot(p[1] - q[1])
                    }
                };
                edges.push((i, j, w));
            }
        }
    }
    crate::graph::dijkstra_path(viewpoints.len(), edges, from, to)
}

/// Where an object is relative to the walking direction.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    Ahead,
    Left,
    Right,
    Behind,
}

impl Direction {
    /// From a relative bearing in degrees (positive to the right): ahead within 15 degrees, behind
    /// beyond 135, left or right in between.
    pub fn from_bearing(deg: f64) -> Self {
        let a = wrap_deg(deg);
        if a.abs() <= 15.0 {
            Direction::Ahead
        } else if a.abs() > 135.0 {
            Direction::Behind
        } else if a > 0.0 {
            Direction::Right
        } else {
            Direction::Left
        }
    }

    pub fn word(self) -> &'static str {
        match self {
            Direction::Ahead => "ahead",
            Direction::Left => "left",
            Direction::Right => "right",
            Direction::Behind => "behind",
        }
    }
}

/// One object seen from a viewpoint: its class, its box in the view, and the two criteria.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Candidate {
    pub class_id: u32,
    pub name: String,
    /// `[x, y, w, h]` in the view's pixels.
    pub bbox: [f64; 4],
    /// Prominence: the box area in pixels.
    pub area: f64,
    /// Relevance: the bearing of the box centre from the walking direction, degrees (right > 0).
    pub bearing: f64,
}

/// The indices of the Pareto front of `(area, |bearing|)`: the candidates that no other has at
/// least as large an area and at most as small an angle, one of them strictly.
pub fn pareto_front(candidates: &[Candidate]) -> Vec<usize> {
    let dominates = |a: &Candidate, b: &Candidate| {
        let (aa, ba) = (a.area, a.bearing.abs());
        let (ab, bb) = (b.area, b.bearing.abs());
        aa >= ab && ba <= bb && (aa > ab || ba < bb)
    };
    (0..candidates.len())
        .filter(|&i| {
            !candidates
                .iter()
                .enumerate()
                .any(|(j, c)| j != i && dominates(c, &candidates[i]))
        })
        .collect()
}

/// Algorithm 4's choice on a front: the extremes (the largest box, the smallest angle) are dropped
/// when something else remains, and one of the rest is drawn at random.
pub fn choose(candidates: &[Candidate], front: &[usize], rng: &mut impl Rng) -> Option<usize> {
    if front.is_empty() {
        return None;
    }
    let largest = *front
        .iter()
        .max_by(|&&a, &&b| candidates[a].area.total_cmp(&candidates[b].area))?;
    let closest = *front.iter().min_by(|&&a, &&b| {
        candidates[a]
            .bearing
            .abs()
            .total_cmp(&candidates[b].bearing.abs())
    })?;
    let inner: Vec<usize> = front
        .iter()
        .copied()
        .filter(|&i| i != largest && i != closest)
        .collect();
    let pool = if inner.is_empty() {
        front.to_vec()
    } else {
        inner
    };
    Some(pool[rng.random_range(0..pool.len())])
}

/// The chosen keyword of one viewpoint of the path.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Keyword {
    pub viewpoint: String,
    /// The view (0..8) the object was seen in: the one facing the walking direction.
    pub view: usize,
    pub object: Candidate,
    pub direction: Direction,
}

/// The least detector score of an object the guide names (annotations score 1): the lowest score
/// at which every one of 150 routes over the five seed-100 houses of the mapping table names only
/// objects that are there, with the shipped detector (eval-guide's check; 0.5, the mapper's
/// threshold, names an object that is not there in a fifth of the instructions; `docs/RESULTS.md`).
/// A leg with nothing scored this high names what the mapper's detections hold.
pub const KEYWORD_SCORE: f32 = 0.97;

/// The candidates of one view of a viewpoint scored at least `min_score`, bearings measured from
/// `heading` (radians).
pub fn view_candidates(
    objects: &ObjectMap,
    viewpoint: &str,
    view: usize,
    heading: f64,
    spec: &ViewSpec,
    min_score: f32,
) -> Vec<Candidate> {
    let focal = spec.height as f64 / 2.0 / (spec.vfov_deg.to_radians() / 2.0).tan();
    let view_heading = view as f64 * 360.0 / VIEWS_PER_VIEWPOINT as f64;
    objects
        .get(&(viewpoint.to_string(), view))
        .map(Vec::as_slice)
        .unwrap_or_default()
        .iter()
        .filter(|o| o.score >= min_score)
        .map(|&ViewObject { class_id, bbox, .. }| {
            let cx = bbox[0] + bbox[2] / 2.0 - spec.width as f64 / 2.0;
            let offset = cx.atan2(focal).to_degrees();
            Candidate {
                class_id,
                name: crate::classes::spoken_name(class_id)
                    .unwrap_or("object")
                    .to_string(),
                bbox,
                area: bbox[2] * bbox[3],
                bearing: wrap_deg(view_heading + offset - heading.to_degrees()),
            }
        })
        .collect()
}

/// Each viewpoint of `path` (indices into `viewpoints`) with the heading its keyword looks along:
/// towards the next viewpoint, and at the goal along the last step.
pub fn path_headings(viewpoints: &[Viewpoint], path: &[usize]) -> Vec<(usize, f64)> {
    let mut heading = 0.0;
    path.iter()
        .enumerate()
        .map(|(k, &i)| {
            if let Some(&next) = path.get(k + 1) {
                heading = heading_between(viewpoints[i].position(), viewpoints[next].position());
            }
            (i, heading)
        })
        .collect()
}

/// The views [`keywords`] reads along `path`: each viewpoint's view index (0 to 7) facing the way
/// on.
pub fn keyword_views(viewpoints: &[Viewpoint], path: &[usize]) -> Vec<(usize, usize)> {
    path_headings(viewpoints, path)
        .into_iter()
        .map(|(i, heading)| (i, view_index(heading)))
        .collect()
}

/// A keyword per viewpoint of `path` (indices into `viewpoints`): at each viewpoint the view facing
/// the next one; at the goal the view continuing the last step, naming what is there. Viewpoints
/// whose view shows nothing scored at least `min_score` get `None`. `rng` draws among each front.
pub fn keywords(
    viewpoints: &[Viewpoint],
    path: &[usize],
    objects: &ObjectMap,
    spec: &ViewSpec,
    min_score: f32,
    rng: &mut impl Rng,
) -> Vec<Option<Keyword>> {
    let mut out = Vec::with_capacity(path.len());
    for (i, heading) in path_headings(viewpoints, path) {
        let view = view_index(heading);
        let vp = &viewpoints[i].image_id;
        let candidates = view_candidates(objects, vp, view, heading, spec, min_score);
        let front = pareto_front(&candidates);
        out.push(choose(&candidates, &front, rng).map(|c| {
            let object = candidates[c].clone();
            Keyword {
                viewpoint: vp.clone(),
                view,
                direction: Direction::from_bearing(object.bearing),
                object,
            }
        }));
    }
    out
}

/// The translation source: each keyword's object name and direction, in path order, with repeats
/// of the same object and direction at consecutive viewpoints dropped.
pub fn phrase(keywords: &[Option<Keyword>]) -> Vec<String> {
    phrase_with_stairs(keywords, &vec![0.0; keywords.len()])
}

/// A step between viewpoints whose floors differ by more than this (m) climbs or descends stairs.
pub const STAIRS_STEP: f64 = 0.25;

/// [`phrase`] of a path whose step from viewpoint `k` to the next changes the floor's height by
/// `climbs[k]` (m): where the path starts up or down a flight, `stairs up` or `stairs down`
/// stands for the keywords of the viewpoints on it (R2R's instructions say "walk up the stairs").
pub fn phrase_with_stairs(keywords: &[Option<Keyword>], climbs: &[f64]) -> Vec<String> {
    let mut words: Vec<String> = Vec::new();
    let mut last: Option<(u32, Direction)> = None;
    let mut on_stairs: Option<bool> = None;
    for (k, keyword) in keywords.iter().enumerate() {
        let climb = climbs.get(k).copied().unwrap_or(0.0);
        if climb.abs() > STAIRS_STEP {
            let up = climb > 0.0;
            if on_stairs != Some(up) {
                words.extend(["stairs", if up { "up" } else { "down" }].map(String::from));
                on_stairs = Some(up);
                last = None;
            }
            continue;
        }
        on_stairs = None;
        let Some(k) = keyword else { continue };
        let key = (k.object.class_id, k.direction);
        if last == Some(key) {
            continue;
        }
        last = Some(key);
        words.extend(k.object.name.split_whitespace().map(String::from));
        words.push(k.direction.word().to_string());
    }
    words
}

/// The most viewpoints one instruction covers: R2R's paths have 5 to 7 (4 to 6 steps), so the
/// instruction model writes instructions for routes of that length; a longer route is told leg by
/// leg ([`legs`]).
pub const MAX_LEG: usize = 7;

/// A route of `n` viewpoints cut into legs of at most `max` viewpoints (`max` >= 2), as even as the
/// steps allow; each leg as the range of the keyword positions it speaks for: the viewpoints it
/// walks from, and the goal for the last leg. Consecutive legs share a viewpoint: one ends where
/// the next starts. One leg for a route of up to `max` viewpoints.
pub fn legs(n: usize, max: usize) -> Vec<std::ops::Range<usize>> {
    ranges_between(&leg_cuts(n, max), n)
}

/// Where [`legs`] cuts a route of `n` viewpoints: the first viewpoint of every leg but the first.
fn leg_cuts(n: usize, max: usize) -> Vec<usize> {
    let steps = n.saturating_sub(1);
    let count = steps.div_ceil(max.max(2) - 1).max(1);
    (1..count).map(|k| k * steps / count).collect()
}

/// The ranges `0..n` falls into when cut at `cuts` (increasing, inside `1..n`).
fn ranges_between(cuts: &[usize], n: usize) -> Vec<std::ops::Range<usize>> {
    std::iter::once(0)
        .chain(cuts.iter().copied())
        .zip(cuts.iter().copied().chain([n]))
        .map(|(start, end)| start..end)
        .collect()
}

/// [`legs`] of a route of `n` viewpoints with each cut between two legs moved to the nearest
/// viewpoint (earlier first, between its neighbouring cuts) where `opens_on_stairs` is false, so
/// that no leg opens on stairs; a cut with no such viewpoint stays.
pub fn legs_off_stairs(
    n: usize,
    max: usize,
    opens_on_stairs: impl Fn(usize) -> bool,
) -> Vec<std::ops::Range<usize>> {
    let mut cuts = leg_cuts(n, max);
    for i in 0..cuts.len() {
        let low = if i == 0 { 1 } else { cuts[i - 1] + 1 };
        let high = cuts.get(i + 1).copied().unwrap_or(n);
        let c = cuts[i];
        if !opens_on_stairs(c) {
            continue;
        }
        let found = (1..n)
            .flat_map(|d| [c.checked_sub(d), Some(c + d)])
            .flatten()
            .filter(|&k| k >= low && k < high)
            .find(|&k| !opens_on_stairs(k));
        if let Some(k) = found {
            cuts[i] = k;
        }
    }
    ranges_between(&cuts, n)
}

/// The phrase of each leg of a route ([`legs_off_stairs`] of [`MAX_LEG`] viewpoints) with
/// `keywords` and `climbs` ([`phrase_with_stairs`]), a leg with nothing to name left out (its steps
/// are told by the legs around it); none when nothing is named at all. No leg's phrase opens with
/// `stairs` where a cut can avoid it: the instruction model reads a phrase that begins with
/// `stairs up` or `stairs right` as a way down ("Descend the stairs and ...").
pub fn leg_phrases(keywords: &[Option<Keyword>], climbs: &[f64]) -> Vec<String> {
    let opens_on_stairs = |c: usize| {
        phrase_with_stairs(&keywords[c..], &climbs[c..])
            .first()
            .is_some_and(|w| w == "stairs")
    };
    legs_off_stairs(keywords.len(), MAX_LEG, opens_on_stairs)
        .into_iter()
        .map(|r| phrase_with_stairs(&keywords[r.clone()], &climbs[r]).join(" "))
        .filter(|p| !p.is_empty())
        .collect()
}

/// The change of floor height (m) of each step of `path`, from each viewpoint to the next (0 at
/// the goal).
pub fn path_climbs(viewpoints: &[Viewpoint], path: &[usize]) -> Vec<f64> {
    let floor = |i: usize| viewpoints[i].position()[2] - viewpoints[i].height;
    (0..path.len())
        .map(|k| {
            path.get(k + 1)
                .map_or(0.0, |&next| floor(next) - floor(path[k]))
        })
        .collect()
}

/// The guide's answer for one query.
#[derive(Clone, Debug, Serialize)]
pub struct Guidance {
    pub scan: String,
    pub from: String,
    pub to: String,
    /// Viewpoint ids from start to goal.
    pub path: Vec<String>,
    pub keywords: Vec<Option<Keyword>>,
    pub phrase: String,
    /// The phrase of each leg of the route ([`leg_phrases`]; one for a route of up to
    /// [`MAX_LEG`] viewpoints); the instruction is the legs' instructions one after the other.
    pub leg_phrases: Vec<String>,
    pub instruction: String,
    /// An R2R-format record of the route, so an R2R follower can be run on our instruction.
    pub r2r: R2rRecord,
}

/// One entry as R2R's JSON files hold them.
#[derive(Clone, Debug, Serialize)]
pub struct R2rRecord {
    pub scan: String,
    pub path_id: u64,
    pub path: Vec<String>,
    /// The first step's heading (radians).
    pub heading: f64,
    pub distance: f64,
    pub instructions: Vec<String>,
}

/// What a guide query needs.
pub struct Query<'a> {
    pub scan: &'a str,
    pub viewpoints: &'a [Viewpoint],
    pub objects: &'a ObjectMap,
    /// The least score of an object named ([`KEYWORD_SCORE`] by default); a leg with nothing
    /// scored so high names the objects of any score.
    pub keyword_score: f32,
    pub from: usize,
    pub to: usize,
    pub weight: EdgeWeight,
    pub spec: ViewSpec,
    pub seed: u64,
}

/// The path, keywords and phrase of a query (the instruction is left empty for the caller's
/// instruction model). A start equal to the goal or an unreachable goal is an error.
pub fn plan(q: &Query) -> Result<Guidance> {
    let ids = |i: usize| q.viewpoints[i].image_id.clone();
    if q.from == q.to {
        return Err(Error::Invalid(format!(
            "the start and the goal are the same viewpoint `{}`",
            ids(q.from)
        )));
    }
    let path = shortest_path(q.viewpoints, q.from, q.to, q.weight).ok_or_else(|| {
        Error::Invalid(format!(
            "no path from `{}` to `{}` in the map of scan `{}`",
            ids(q.from),
            ids(q.to),
            q.scan
        ))
    })?;
    let draw = |min_score| {
        let mut rng = ChaCha8Rng::seed_from_u64(q.seed);
        keywords(q.viewpoints, &path, q.objects, &q.spec, min_score, &mut rng)
    };
    // Confident objects; a leg (of the even cut) with none names objects of any score.
    let mut keywords = draw(q.keyword_score);
    let bare: Vec<_> = legs(path.len(), MAX_LEG)
        .into_iter()
        .filter(|leg| keywords[leg.clone()].iter().all(Option::is_none))
        .collect();
    if !bare.is_empty() {
        let loose = draw(0.0);
        for leg in bare {
            keywords[leg.clone()].clone_from_slice(&loose[leg]);
        }
    }
    let climbs = path_climbs(q.viewpoints, &path);
    // A step up or down the stairs is told as `stairs up` or `stairs down`, not by what its
    // viewpoint sees ([`phrase_with_stairs`]), so it keeps no keyword: the route's picture and
    // the keywords written show what the phrase names.
    for (keyword, climb) in keywords.iter_mut().zip(&climbs) {
        if climb.abs() > STAIRS_STEP {
            *keyword = None;
        }
    }
    let phrase = phrase_with_stairs(&keywords, &climbs).join(" ");
    let leg_phrases = leg_phrases(&keywords, &climbs);
    let distance = path
        .windows(2)
        .map(|w| {
            let (a, b) = (q.viewpoints[w[0]].position(), q.viewpoints[w[1]].position());
            (a[0] - b[0]).hypot(a[1] - b[1])
        })
        .sum();
    let heading = heading_between(
        q.viewpoints[path[0]].position(),
        q.viewpoints[path[1]].position(),
    );
    let path_ids: Vec<String> = path.iter().map(|&i| ids(i)).collect();
    Ok(Guidance {
        scan: q.scan.to_string(),
        from: ids(q.from),
        to: ids(q.to),
        r2r: R2rRecord {
            scan: q.scan.to_string(),
            path_id: q.seed,
            path: path_ids.clone(),
            heading,
            distance,
            instructions: Vec::new(),
        },
        path: path_ids,
        keywords,
        phrase,
        leg_phrases,
        instruction: String::new(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cand(area: f64, bearing: f64) -> Candidate {
        Candidate {
            class_id: 1,
            name: "chair".into(),
            bbox: [0.0; 4],
            area,
            bearing,
        }
    }

    #[test]
    fn pareto_front_keeps_the_undominated() {
        // (area, |angle|): (10, 5) and (50, 20) and (30, 10) trade off; (20, 30) is dominated by
        // (50, 20); (10, 5) and (10, -5) tie and both stay.
        let c = [
            cand(10.0, 5.0),
            cand(50.0, 20.0),
            cand(30.0, -10.0),
            cand(20.0, 30.0),
            cand(10.0, -5.0),
        ];
        assert_eq!(pareto_front(&c), [0, 1, 2, 4]);
        // The extremes (largest: 1, closest: 0) go; 2 and 4 remain to draw from.
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for _ in 0..20 {
            let pick = choose(&c, &pareto_front(&c), &mut rng).unwrap();
            assert!(pick == 2 || pick == 4);
        }
        // A front of the extremes only keeps them.
        let two = [cand(10.0, 1.0), cand(50.0, 20.0)];
        assert!(choose(&two, &[0, 1], &mut rng).is_some());
        assert_eq!(choose(&two, &[], &mut rng), None);
    }

    #[test]
    fn only_confident_objects_are_named_unless_the_route_has_none() {
        // Two viewpoints 2 m apart along +y (heading 0: view 0 of both faces the walk).
        let vp = |id: &str, y: f64, other: usize| Viewpoint {
            image_id: id.into(),
            pose: Viewpoint::upright_pose([0.0, y, 1.5], 0.0),
            included: true,
            visible: vec![true; 2],
            unobstructed: (0..2).map(|j| j == other).collect(),
            height: 1.5,
        };
        let viewpoints = [vp("a", 0.0, 1), vp("b", 2.0, 0)];
        let spec = ViewSpec::r2r(0);
        // Centred boxes (straight ahead); the weak ones larger, so the Pareto front prefers them.
        let seen = |class_id: u32, side: f64, score: f32| ViewObject {
            class_id,
            bbox: [320.0 - side / 2.0, 100.0, side, side],
            score,
        };
        let (door, chair, bed) = (
            crate::classes::class_id("door-stuff").unwrap(),
            crate::classes::class_id("chair").unwrap(),
            crate::classes::class_id("bed").unwrap(),
        );
        let mut objects = ObjectMap::new();
        objects.insert(
            ("a".into(), 0),
            vec![seen(chair, 200.0, 0.6), seen(door, 50.0, 0.95)],
        );
        objects.insert(("b".into(), 0), vec![seen(bed, 200.0, 0.6)]);
        let q = Query {
            scan: "s",
            viewpoints: &viewpoints,
            objects: &objects,
            keyword_score: 0.9,
            from: 0,
            to: 1,
            weight: EdgeWeight::Hops,
            spec,
            seed: 0,
        };
        let names = |q: &Query| -> Vec<Option<u32>> {
            plan(q)
                .unwrap()
                .keywords
                .iter()
                .map(|k| k.as_ref().map(|k| k.object.class_id))
                .collect()
        };
        // The door alone is confident; the goal's view holds nothing confident.
        assert_eq!(names(&q), [Some(door), None]);
        // Nothing confident on the whole route: every object may be named.
        let mut weak = objects.clone();
        weak.insert(("a".into(), 0), vec![seen(chair, 200.0, 0.6)]);
        let q = Query {
            objects: &weak,
            ..q
        };
        assert_eq!(names(&q), [Some(chair), Some(bed)]);
    }

    fn keyword(name: &str, class_id: u32, bearing: f64) -> Option<Keyword> {
        Some(Keyword {
            viewpoint: String::new(),
            view: 0,
            direction: Direction::from_bearing(bearing),
            object: Candidate {
                class_id,
                name: name.into(),
                bbox: [0.0; 4],
                area: 1.0,
                bearing,
            },
        })
    }

    #[test]
    fn a_path_up_a_flight_says_stairs_up_once_and_down_says_down() {
        let ks = [
            keyword("door", 1, 0.0),
            keyword("railing", 2, 0.0),
            keyword("picture", 3, 0.0),
            keyword("bed", 4, -40.0),
            None,
        ];
        // Three steps climbing 0.93, 0.93 and 0.74 m, then level.
        let up = phrase_with_stairs(&ks, &[0.0, 0.93, 0.93, 0.0, 0.0]);
        assert_eq!(up.join(" "), "door ahead stairs up bed left");
        let down = phrase_with_stairs(&ks, &[-0.93, -0.93, 0.0, 0.0, 0.0]);
        assert_eq!(down.join(" "), "stairs down picture ahead bed left");
        // Level paths are as before.
        assert_eq!(
            phrase_with_stairs(&ks, &[0.1; 5]).join(" "),
            phrase(&ks).join(" ")
        );
    }

    #[test]
    fn long_routes_are_cut_into_even_legs_that_share_their_ends() {
        let ranges = |n| legs(n, 7);
        assert_eq!(ranges(1), vec![0..1]);
        assert_eq!(ranges(7), vec![0..7]);
        // 7 steps in two legs: 3 and 4; the first speaks for viewpoints 0-2, the second for 3-7.
        assert_eq!(ranges(8), vec![0..3, 3..8]);
        assert_eq!(ranges(11), vec![0..5, 5..11]);
        assert_eq!(ranges(13), vec![0..6, 6..13]);
        assert_eq!(ranges(14), vec![0..4, 4..8, 8..14]);
        // Every leg walks at most 6 steps.
        for n in 2..40 {
            let r = ranges(n);
            assert_eq!((r[0].start, r.last().unwrap().end), (0, n));
            assert!(r.windows(2).all(|w| w[0].end == w[1].start));
            assert!(r.iter().all(|l| l.end - l.start <= 7));
        }
    }

    #[test]
    fn no_leg_opens_on_stairs() {
        // 11 viewpoints, cut at 5 by count.
        let cuts = |stairs: &[usize]| legs_off_stairs(11, 7, |k| stairs.contains(&k));
        // Stairs open the phrase from 5 and 6: the cut moves back to 4.
        assert_eq!(cuts(&[5, 6]), vec![0..4, 4..11]);
        assert_eq!(cuts(&[]), vec![0..5, 5..11]);
        // From 1 to 5: the nearest is later, 6.
        assert_eq!(cuts(&[1, 2, 3, 4, 5]), vec![0..6, 6..11]);
        // Everywhere: the cut stays.
        assert_eq!(cuts(&(0..11).collect::<Vec<_>>()), vec![0..5, 5..11]);
        // Through the phrases: a flight climbed from 5 (`stairs up`), or a `stairs` object seen
        // at 5, moves the cut to 4.
        let at = |k: usize| keyword(["door", "bed", "sink"][k % 3], 1 + k as u32, 0.0);
        let kws: Vec<Option<Keyword>> = (0..11).map(at).collect();
        let mut climbs = vec![0.0; 11];
        climbs[5] = 0.9;
        climbs[6] = 0.9;
        let legs = leg_phrases(&kws, &climbs);
        assert_eq!(legs[0], "door ahead bed ahead sink ahead door ahead");
        assert!(legs[1].starts_with("bed ahead stairs up"), "{legs:?}");
        let mut kws = kws;
        kws[5] = keyword("stairs", 40, 0.0);
        assert!(leg_phrases(&kws, &[0.0; 11])[1].starts_with("bed ahead stairs ahead"));
    }

    #[test]
    fn a_leg_with_nothing_to_name_is_left_out() {
        let at = |k: usize| keyword(["door", "bed", "sink"][k % 3], 1 + k as u32, 0.0);
        // 11 viewpoints: legs 0..5 and 5..11.
        let mut kws: Vec<Option<Keyword>> = (0..11).map(at).collect();
        let flat = vec![0.0; 11];
        let two = leg_phrases(&kws, &flat);
        assert_eq!(two.len(), 2);
        assert_eq!(
            two[0],
            "door ahead bed ahead sink ahead door ahead bed ahead"
        );
        assert_eq!(
            two[1],
            "sink ahead door ahead bed ahead sink ahead door ahead bed ahead"
        );
        // Nothing seen on the first leg: the second's phrase alone.
        for k in kws.iter_mut().take(5) {
            *k = None;
        }
        assert_eq!(leg_phrases(&kws, &flat), vec![phrase(&kws).join(" ")]);
        // Nothing seen on the last: the first's alone.
        let mut kws: Vec<Option<Keyword>> = (0..11).map(at).collect();
        for k in kws.iter_mut().skip(5) {
            *k = None;
        }
        assert_eq!(leg_phrases(&kws, &flat), vec![phrase(&kws).join(" ")]);
        assert!(leg_phrases(&vec![None; 11], &flat).is_empty());
    }

    #[test]
    fn directions_from_bearings() {
        assert_eq!(Direction::from_bearing(3.0), Direction::Ahead);
        assert_eq!(Direction::from_bearing(-40.0), Direction::Left);
        assert_eq!(Direction::from_bearing(90.0), Direction::Right);
        assert_eq!(Direction::from_bearing(200.0), Direction::Behind);
        assert_eq!(Direction::from_bearing(350.0), Direction::Ahead);
        assert_eq!(wrap_deg(-190.0), 170.0);
    }
}

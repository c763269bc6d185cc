//! The synthetic world: procedural houses written exactly as Matterport3D scans are.
//!
//! A house is a floor plan ([`plan`]) furnished with objects of the thesis's 43 classes
//! ([`furnish`]), viewpoints on free floor with a ground-truth navigation graph ([`nav`]), and a ray
//! caster ([`render`]) that draws each viewpoint's six skybox faces. [`write_house`] writes the scan in
//! Matterport's layout (`scans.txt`, `connectivity/`, `{scan}/matterport_skybox_images/`) plus the
//! object ground truth of the mapper's 8 views per viewpoint as COCO instances
//! (`{scan}/views_coco.json`, images in `{scan}/views/`) and a floor plan picture.

pub mod capture;
pub mod furnish;
pub mod nav;
pub mod plan;
pub mod render;
pub mod scene;
pub mod stairs;
pub mod texture;

pub mod generate;

use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::coco::{self, Rle, Segmentation};
use crate::error::{Error, IoContext, Result};
use crate::matterport::{self, ScansDir, Viewpoint};
use crate::progress::Progress;
use crate::views::{self, VIEWS_PER_VIEWPOINT, ViewSpec};
pub use capture::{CaptureConfig, Preset};
use furnish::Object;
use plan::{Plan, Rect};
use render::Lighting;
use scene::{Prim, Scene, Shape};
use stairs::Stair;
use texture::Material;

/// Settings of the generator (`configs/world.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// Fewest and most rooms per house (per storey).
    pub min_rooms: usize,
    pub max_rooms: usize,
    /// Storeys per house (1 to 3), stacked and joined by flights of stairs.
    pub storeys: usize,
    /// Side of each skybox face in pixels (Matterport's are 1024; the simulator uses 512).
    pub face_size: u32,
    /// Size of the mapper's views written with the object ground truth.
    pub view_width: u32,
    pub view_height: u32,
    /// Longest ground-truth edge (m, in 3D; 5.0 by default, [`nav::MAX_EDGE`]).
    pub max_edge: f32,
    /// Most a ground-truth edge climbs (m; 1.2 by default, the mapper's `stairs_max_climb`;
    /// `null` for no limit). With it an edge along a flight joins neighbouring stops (0.93 m
    /// apart), not stops two apart, however long `max_edge`. Below a stop's 0.93 m no edge
    /// reaches an upper storey, and the house keeps its largest storey alone.
    pub max_climb: Option<f32>,
    /// The grid the viewpoints of a room are drawn around (m; jittered, plus one per doorway;
    /// 2.75 by default, [`nav::SPACING`]).
    pub spacing: f32,
    /// JPEG quality of the views (the skybox faces' is drawn per panorama: `capture.jpeg_quality`).
    pub jpeg_quality: u8,
    /// Whether to write the 8 views per viewpoint and their COCO annotations.
    pub views: bool,
    /// Smallest visible area (pixels) for an object to be annotated in a view.
    pub min_area: u32,
    /// How the panoramas are captured and the rooms lit: a preset (`"real"`, the default, or
    /// `"clean"`) or an object with a `preset` and settings to override (see [`capture`]).
    pub capture: CaptureConfig,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            min_rooms: 5,
            max_rooms: 8,
            storeys: 1,
            face_size: 512,
            view_width: 640,
            view_height: 480,
            max_edge: nav::MAX_EDGE,
            max_climb: Some(nav::MAX_CLIMB),
            spacing: nav::SPACING,
            jpeg_quality: 90,
            views: true,
            min_area: 30,
            capture: CaptureConfig::default(),
        }
    }
}

impl WorldConfig {
    /// The ground truth's longest edge and largest climb.
    fn edge_limits(&self) -> nav::EdgeLimits {
        nav::EdgeLimits {
            length: self.max_edge,
            climb: self.max_climb.unwrap_or(f32::INFINITY),
        }
    }

    /// Checks the settings' ranges.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::Invalid(m.into()));
        if self.min_rooms < 2 || self.max_rooms < self.min_rooms || self.max_rooms > 12 {
            return bad("rooms: need 2 <= min_rooms <= max_rooms <= 12");
        }
        if !(1..=3).contains(&self.storeys) {
            return bad("storeys must be 1, 2 or 3");
        }
        if !(16..=4096).contains(&self.face_size) {
            return bad("face_size must be in 16..=4096");
        }
        if self.view_width < 8 || self.view_height < 8 {
            return bad("view size must be at least 8x8");
        }
        if self.max_edge.is_nan() || self.max_edge <= 0.0 {
            return bad("max_edge must be positive");
        }
        if self.max_climb.is_some_and(|c| !(c > 0.0 && c.is_finite())) {
            return bad("max_climb must be positive and finite");
        }
        if !(self.spacing >= 0.5 && self.spacing <= 10.0) {
            return bad("spacing must be in 0.5..=10 m");
        }
        if !(1..=100).contains(&self.jpeg_quality) {
            return bad("jpeg_quality must be in 1..=100");
        }
        Ok(())
    }
}

/// One storey of a house: its floor plan (the same rooms on every storey, of their own kinds),
/// furnished, at floor height `z`.
pub struct Storey {
    /// The height of its floor (m).
    pub z: f32,
    pub plan: Plan,
    /// Its primitives, bounded by its floor (`z`) and ceiling planes.
    pub scene: Scene,
    pub wall_materials: Vec<Material>,
    pub floor_materials: Vec<Material>,
    /// Walls, door leaves, furniture and railings.
    pub obstacles: Vec<Rect>,
    /// Floor not walked on at this storey's height: a flight starting here, the stairwell of the
    /// flight from below.
    pub voids: Vec<Rect>,
    /// Openings in this storey's floor that rays pass through (the stairwell).
    pub holes: Vec<Rect>,
    pub lighting: Lighting,
}

/// A generated house with everything needed to render and annotate it.
pub struct House {
    pub scan: String,
    /// From the ground floor up.
    pub storeys: Vec<Storey>,
    /// The flights joining storey `from` to `from + 1`.
    pub stairs: Vec<Stair>,
    /// Every storey's objects; instance ids are unique in the house.
    pub objects: Vec<Object>,
    pub viewpoints: Vec<Viewpoint>,
    /// The storey and room of each viewpoint (index into that storey's `plan.rooms`; doorways
    /// count for the first room).
    pub viewpoint_storeys: Vec<usize>,
    pub viewpoint_rooms: Vec<usize>,
    /// How its panoramas are captured.
    pub capture: CaptureConfig,
}

/// The random stream of house `index` of a world seeded with `seed`.
fn house_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64 + 1);
    rng
}

/// A Matterport-like scan id: 11 base-62 characters.
fn scan_id(rng: &mut impl Rng) -> String {
    const ALPHABET: &[u8] = b"0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz";
    (0..11)
        .map(|_| ALPHABET[rng.random_range(0..ALPHABET.len())] as char)
        .collect()
}

/// How many times a house of several storeys is drawn before the best drawn is kept (fewer
/// storeys walked to than asked, which `world` reports).
const STOREY_DRAWS: usize = 400;
/// Draws of a house of several storeys between taking one room off its plan.
const ROOMS_AFTER: usize = 100;

/// The stream of house `index`'s upper storeys and stairs, apart from its own, so that its ground
/// floor is the same whatever the number of storeys above it.
fn upper_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7570_7374_6169_7273);
    rng.set_stream(index as u64 + 1);
    rng
}

/// The room kinds of an upper storey: a room with a flight or stairwell keeps its kind, a hallway
/// stays one, the others become bedrooms, bathrooms and offices (at least one bedroom and one
/// bathroom when there are two such rooms).
fn upper_plan(rng: &mut impl Rng, plan: &Plan, keep: &[usize]) -> Plan {
    use plan::RoomKind::*;
    let mut upper = plan.clone();
    let free: Vec<usize> = (0..upper.rooms.len())
        .filter(|r| !keep.contains(r) && upper.rooms[*r].kind != Hallway)
        .collect();
    for (i, &r) in free.iter().enumerate() {
        upper.rooms[r].kind = match i {
            0 => Bedroom,
            1 => Bathroom,
            _ => [Bedroom, Bedroom, Office, Bathroom][rng.random_range(0..4)],
        };
    }
    upper
}

/// Moves primitives up by `dz` and their instance ids (those of objects) on by `offset`.
fn lift(prims: &mut [Prim], dz: f32, offset: u32) {
    for p in prims {
        if p.instance != 0 {
            p.instance += offset;
        }
        match &mut p.shape {
            Shape::Box { min, max } => {
                min[2] += dz;
                max[2] += dz;
            }
            Shape::Cylinder { base, .. } => base[2] += dz,
            Shape::Ellipsoid { center, .. } => center[2] += dz,
        }
    }
}

impl House {
    /// Generates house `index` of the world seeded with `seed`.
    pub fn generate(seed: u64, index: usize, config: &WorldConfig) -> Self {
        let mut rng = house_rng(seed, index);
        let scan = scan_id(&mut rng);
        let n_rooms = rng.random_range(config.min_rooms..=config.max_rooms);
        let plan = plan::generate(&mut rng, n_rooms);
        let mut upper = upper_rng(seed, index);
        if config.storeys == 1 {
            return Self::build(scan, &mut rng, &mut upper, plan, Vec::new(), config);
        }
        // A house of storeys is drawn again (plan, flights, furniture; from the upper storeys'
        // stream) until every storey is walked to through its flights. A plan of many small rooms
        // may have no room long enough for a second flight: every `ROOMS_AFTER` draws, the plans
        // drawn have one room fewer (not below `min_rooms`).
        let mut plan = plan;
        let mut best: Option<Self> = None;
        for draw in 1..=STOREY_DRAWS {
            let stairs = place_stairs(&mut upper, &plan, config.storeys);
            if stairs.len() + 1 == config.storeys {
                let house = Self::build(
                    scan.clone(),
                    &mut rng,
                    &mut upper,
                    plan.clone(),
                    stairs,
                    config,
                );
                let reached = (0..house.storeys.len())
                    .all(|k| house.viewpoint_storeys.iter().filter(|&&s| s == k).count() >= 3);
                if reached {
                    return house;
                }
                best.get_or_insert(house);
            }
            let rooms = n_rooms
                .saturating_sub(draw / ROOMS_AFTER)
                .max(config.min_rooms);
            plan = plan::generate(&mut upper, rooms);
        }
        best.unwrap_or_else(|| Self::build(scan, &mut rng, &mut upper, plan, Vec::new(), config))
    }

    /// Builds the house of `plan` (the ground floor's; every storey has its rooms) and `stairs`:
    /// furnished storeys, viewpoints and the ground truth. The ground floor draws from `rng`,
    /// the storeys above and the flights from `upper`.
    fn build(
        scan: String,
        rng: &mut ChaCha8Rng,
        upper: &mut ChaCha8Rng,
        plan: Plan,
        stairs: Vec<Stair>,
        config: &WorldConfig,
    ) -> Self {
        let n_storeys = stairs.len() + 1;
        let mut storeys = Vec::with_capacity(n_storeys);
        let mut objects: Vec<Object> = Vec::new();
        for k in 0..n_storeys {
            let z = k as f32 * plan::WALL_HEIGHT;
            let up = stairs.iter().find(|s| s.from == k);
            let down = k
                .checked_sub(1)
                .and_then(|b| stairs.iter().find(|s| s.from == b));
            let rooms_with_stairs: Vec<usize> = stairs.iter().map(|s| s.room).collect();
            let plan_k = if k == 0 {
                plan.clone()
            } else {
                upper_plan(upper, &plan, &rooms_with_stairs)
            };
            let mut keepout = Vec::new();
            if let Some(s) = up {
                keepout.extend([s.rect, s.foot_landing()]);
            }
            if let Some(s) = down {
                keepout.extend([s.rect, s.head_landing()]);
            }
            let furnished = if k == 0 {
                furnish::furnish(rng, &plan_k, &keepout)
            } else {
                furnish::furnish(upper, &plan_k, &keepout)
            };
            let offset = objects.len() as u32;
            let mut prims = furnished.prims;
            lift(&mut prims, z, offset);
            objects.extend(furnished.objects.into_iter().map(|mut o| {
                o.instance += offset;
                o.storey = k;
                o
            }));
            let mut obstacles = furnished.obstacles;
            let (mut voids, mut holes) = (Vec::new(), Vec::new());
            if let Some(s) = up {
                let instance = objects.len() as u32 + 1;
                objects.push(Object {
                    instance,
                    class: "stairs",
                    storey: k,
                    room: s.room,
                    footprint: Some(s.rect),
                    top: s.rise,
                });
                prims.extend(s.flight_prims(instance, stairs::tread_material(upper)));
                obstacles.push(s.balustrade());
                voids.push(s.rect);
            }
            if let Some(s) = down {
                let (rails, rects) = s.well_railings();
                prims.extend(rails);
                obstacles.extend(rects);
                voids.push(s.rect);
                holes.push(s.rect);
            }
            let scene = Scene::new(prims, 0.5, z, z + plan::WALL_HEIGHT);
            let lighting_key = if k == 0 {
                scan.clone()
            } else {
                format!("{scan}/{k}")
            };
            let lighting = Lighting::new(
                &config.capture,
                &lighting_key,
                &plan_k,
                &furnished.floor_materials,
                &obstacles,
            );
            storeys.push(Storey {
                z,
                plan: plan_k,
                scene,
                wall_materials: furnished.wall_materials,
                floor_materials: furnished.floor_materials,
                obstacles,
                voids,
                holes,
                lighting,
            });
        }

        // Viewpoints on each storey's free floor, each storey made connected on its own, then the
        // stops on the stairs and the ground truth over the house.
        let mut points: Vec<nav::NavPoint> = Vec::new();
        for (k, st) in storeys.iter().enumerate() {
            let blocked: Vec<Rect> = st.obstacles.iter().chain(&st.voids).copied().collect();
            let stream: &mut ChaCha8Rng = if k == 0 { &mut *rng } else { &mut *upper };
            let mut p2 = nav::place_viewpoints(stream, &st.plan, &blocked, config.spacing);
            // The stops at the foot and head of the flights on this storey, bridged to the rest
            // like any viewpoint.
            for s in &stairs {
                let stops = s.viewpoints();
                for (p, _, storey) in [stops[0], stops[stops.len() - 1]] {
                    if storey == k {
                        p2.push(p);
                    }
                }
            }
            let kept = connect(
                stream,
                &mut p2,
                &st.plan,
                &blocked,
                &st.scene,
                config.max_edge,
            );
            points.extend(kept.into_iter().map(|p| nav::NavPoint {
                p,
                floor: st.z,
                storey: k,
                stair: None,
            }));
        }
        for (i, s) in stairs.iter().enumerate() {
            let stops = s.viewpoints();
            for (p, floor, storey) in &stops[1..stops.len() - 1] {
                points.push(nav::NavPoint {
                    p: *p,
                    floor: *floor,
                    storey: *storey,
                    stair: Some(i),
                });
            }
        }
        let levels = nav::Levels {
            levels: storeys
                .iter()
                .map(|st| nav::Level {
                    z: st.z,
                    obstacles: st.obstacles.clone(),
                    voids: st.voids.clone(),
                })
                .collect(),
            stairs: stairs.clone(),
        };
        let mut house = Self {
            scan,
            storeys,
            stairs,
            objects,
            viewpoints: Vec::new(),
            viewpoint_storeys: Vec::new(),
            viewpoint_rooms: Vec::new(),
            capture: config.capture.clone(),
        };
        let (points, unobstructed, visible) = if n_storeys == 1 {
            let (un, vis) = nav::ground_truth_levels(
                &points,
                &levels,
                |a, b| house.segment_blocked(a, b),
                config.edge_limits(),
                nav::Body::Round,
            );
            (points, un, vis)
        } else {
            keep_largest(points, &levels, &house, config.edge_limits())
        };
        house.viewpoints = points
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let id = format!("{:032x}", rng.random::<u128>());
                let yaw = rng.random_range(0.0..std::f64::consts::TAU);
                let position = [
                    p.p[0] as f64,
                    p.p[1] as f64,
                    (p.floor + nav::CAMERA_HEIGHT) as f64,
                ];
                Viewpoint {
                    image_id: id,
                    pose: Viewpoint::upright_pose(position, yaw),
                    included: true,
                    visible: visible[i].clone(),
                    unobstructed: unobstructed[i].clone(),
                    height: nav::CAMERA_HEIGHT as f64,
                }
            })
            .collect();
        house.viewpoint_storeys = points.iter().map(|p| p.storey).collect();
        house.viewpoint_rooms = points
            .iter()
            .map(|p| house.storeys[p.storey].plan.room_at(p.p).unwrap_or(0))
            .collect();
        house
    }

    /// The class name of an instance id.
    pub fn class_of(&self, instance: u16) -> Option<&'static str> {
        self.objects
            .get((instance as usize).checked_sub(1)?)
            .map(|o| o.class)
    }

    /// The storey whose height range holds `z` (below the ground floor: the ground floor).
    pub fn storey_at(&self, z: f32) -> usize {
        self.storeys
            .iter()
            .rposition(|s| s.z <= z + 1e-4)
            .unwrap_or(0)
    }

    /// True when the straight segment from `a` to `b` hits a primitive of any storey it passes, or
    /// passes through a floor outside its stairwell.
    pub fn segment_blocked(&self, a: [f32; 3], b: [f32; 3]) -> bool {
        if self.storeys.len() == 1 {
            return self.storeys[0].scene.segment_blocked(a, b, |_| true);
        }
        let at = |z: f32| {
            let t = (z - a[2]) / (b[2] - a[2]);
            [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]), z]
        };
        for st in &self.storeys[1..] {
            if (a[2] - st.z) * (b[2] - st.z) < 0.0 {
                let c = at(st.z);
                if !st.holes.iter().any(|h| h.contains([c[0], c[1]])) {
                    return true;
                }
            }
        }
        let (lo_z, hi_z) = (a[2].min(b[2]), a[2].max(b[2]));
        self.storeys.iter().enumerate().any(|(k, st)| {
            let top = self.storeys.get(k + 1).map_or(f32::INFINITY, |next| next.z);
            let (z0, z1) = (lo_z.max(st.z), hi_z.min(top));
            if z0 > z1 {
                return false;
            }
            let (p, q) = if (b[2] - a[2]).abs() < 1e-6 {
                (a, b)
            } else {
                (at(z0), at(z1))
            };
            st.scene.segment_blocked(p, q, |_| true)
        })
    }
}

/// Up to `storeys - 1` flights, each from one storey to the next, placed in rooms apart from the
/// flights already placed; the house has as many storeys as flights could be placed, plus one.
fn place_stairs(rng: &mut impl Rng, plan: &Plan, storeys: usize) -> Vec<Stair> {
    let mut stairs: Vec<Stair> = Vec::new();
    for from in 0..storeys.saturating_sub(1) {
        let z0 = from as f32 * plan::WALL_HEIGHT;
        match (0..8).find_map(|_| stairs::place(rng, plan, from, z0, &stairs)) {
            Some(s) => stairs.push(s),
            None => break,
        }
    }
    stairs
}

/// The house's viewpoints with the ground truth ([`nav::Body::Round`]), keeping the largest
/// component that [`nav::Body::Grown`] walks (so the houses are drawn as before the round body).
fn keep_largest(
    points: Vec<nav::NavPoint>,
    levels: &nav::Levels,
    house: &House,
    limits: nav::EdgeLimits,
) -> (Vec<nav::NavPoint>, Vec<Vec<bool>>, Vec<Vec<bool>>) {
    let blocked = |a, b| house.segment_blocked(a, b);
    let (un, _) = nav::ground_truth_levels(&points, levels, blocked, limits, nav::Body::Grown);
    let comp = nav::components(&un);
    let (main, _) = largest_component(&comp);
    let kept: Vec<nav::NavPoint> = points
        .into_iter()
        .zip(&comp)
        .filter(|(_, c)| **c == main)
        .map(|(p, _)| p)
        .collect();
    let (un, vis) = nav::ground_truth_levels(&kept, levels, blocked, limits, nav::Body::Round);
    (kept, un, vis)
}

/// The largest of the components [`nav::components`] numbered (on a tie, the last of them)
/// and how many there are.
fn largest_component(comp: &[usize]) -> (usize, usize) {
    let n = comp.iter().max().map_or(0, |m| m + 1);
    let mut sizes = vec![0; n];
    comp.iter().for_each(|&c| sizes[c] += 1);
    ((0..n).max_by_key(|&c| sizes[c]).unwrap_or(0), n)
}

/// Makes one storey's viewpoints connected for [`nav::Body::Grown`] (so for the round body of the
/// ground truth too): a component apart from the largest is bridged by a viewpoint on free floor
/// from which both sides can be walked to; components that cannot be bridged are dropped. The
/// viewpoints kept.
fn connect(
    rng: &mut impl Rng,
    points: &mut Vec<[f32; 2]>,
    plan: &Plan,
    obstacles: &[Rect],
    scene: &Scene,
    max_edge: f32,
) -> Vec<[f32; 2]> {
    let dist = |p: [f32; 2], q: [f32; 2]| (p[0] - q[0]).hypot(p[1] - q[1]);
    for _ in 0..12 {
        let (un, _) = nav::ground_truth(points, obstacles, scene, max_edge, nav::Body::Grown);
        let comp = nav::components(&un);
        let (main, n_comp) = largest_component(&comp);
        if n_comp <= 1 {
            break;
        }
        let mut added = false;
        for c in (0..n_comp).filter(|&c| c != main) {
            let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
            for a in (0..comp.len()).filter(|&a| comp[a] == main) {
                for b in (0..comp.len()).filter(|&b| comp[b] == c) {
                    pairs.push((dist(points[a], points[b]), a, b));
                }
            }
            pairs.sort_by(|x, y| x.0.total_cmp(&y.0));
            let bridge = pairs
                .iter()
                .take(12)
                .filter(|p| p.0 <= 2.0 * max_edge)
                .find_map(|&(_, a, b)| {
                    let (pa, pb) = (points[a], points[b]);
                    (0..40).find_map(|_| {
                        let t = rng.random_range(0.2..0.8f32);
                        let m = [
                            pa[0] + t * (pb[0] - pa[0]) + rng.random_range(-0.9..0.9f32),
                            pa[1] + t * (pb[1] - pa[1]) + rng.random_range(-0.9..0.9f32),
                        ];
                        let ok = !obstacles.iter().any(|o| o.inflate(0.25).contains(m))
                            && plan.room_at(m).is_some()
                            && dist(pa, m) <= max_edge
                            && dist(m, pb) <= max_edge
                            && nav::walkable(obstacles, pa, m, nav::Body::Grown)
                            && nav::walkable(obstacles, m, pb, nav::Body::Grown);
                        ok.then_some(m)
                    })
                });
            if let Some(m) = bridge {
                points.push(m);
                added = true;
            }
        }
        if !added {
            break;
        }
    }
    let (un, _) = nav::ground_truth(points, obstacles, scene, max_edge, nav::Body::Grown);
    let comp = nav::components(&un);
    let (main, _) = largest_component(&comp);
    points
        .iter()
        .zip(&comp)
        .filter(|(_, c)| **c == main)
        .map(|(p, _)| *p)
        .collect()
}

/// What was written for one house.
#[derive(Clone, Debug, Serialize)]
pub struct HouseSummary {
    pub scan: String,
    /// Storeys with viewpoints (fewer than asked when no flights could be placed or walked to
    /// join them).
    pub storeys: usize,
    pub rooms: usize,
    pub viewpoints: usize,
    pub edges: usize,
    pub objects: usize,
    pub annotations: usize,
    pub dir: PathBuf,
}

/// One viewpoint's outputs, kept in memory until the whole scan is ready.
struct ViewpointOutput {
    files: Vec<(PathBuf, Vec<u8>)>,
    annotations: Vec<Vec<(u32, Rle)>>,
}

/// The annotations of one view: every instance with at least `min_area` pixels.
pub fn annotate_view(
    house: &House,
    ids: &[u16],
    width: u32,
    height: u32,
    min_area: u32,
) -> Vec<(u32, Rle)> {
    let mut counts = std::collections::BTreeMap::<u16, u32>::new();
    for &id in ids.iter().filter(|&&id| id != 0) {
        *counts.entry(id).or_default() += 1;
    }
    counts
        .into_iter()
        .filter(|&(_, n)| n >= min_area)
        .filter_map(|(id, _)| {
            let class = crate::classes::class_id(house.class_of(id)?)?;
            let mask: Vec<bool> = ids.iter().map(|&v| v == id).collect();
            Some((class, Rle::encode(&mask, width, height)))
        })
        .collect()
}

fn render_viewpoint(
    house: &House,
    v: &Viewpoint,
    config: &WorldConfig,
    scans: &ScansDir,
    staging: &Path,
) -> ViewpointOutput {
    let rendered = house.render_viewpoint(v, config.face_size);
    let mut files = Vec::new();
    for (k, face) in rendered.color.iter().enumerate() {
        let rel = scans.skybox_path(&house.scan, &v.image_id, k);
        let rel = rel
            .strip_prefix(scans.root().join(&house.scan))
            .expect("under the scan")
            .to_path_buf();
        files.push((
            staging.join(rel),
            crate::io::encode_jpeg(face, rendered.jpeg_quality),
        ));
    }
    let mut annotations = Vec::new();
    if config.views {
        for i in 0..VIEWS_PER_VIEWPOINT {
            let spec = ViewSpec::r2r(i).with_size(config.view_width, config.view_height);
            let samples = views::view_samples(&v.rotation(), rendered.size, &spec);
            let image = views::sample_bilinear(&rendered.color, &samples, spec.width, spec.height);
            let ids = views::sample_nearest(&rendered.ids, rendered.size, &samples);
            let path = staging
                .join("views")
                .join(views::view_file_name(&v.image_id, i));
            files.push((path, crate::io::encode_jpeg(&image, config.jpeg_quality)));
            annotations.push(annotate_view(
                house,
                &ids,
                spec.width,
                spec.height,
                config.min_area,
            ));
        }
    }
    ViewpointOutput { files, annotations }
}

/// Writes `house` into the scans folder `root` in Matterport's layout; the scan folder is staged and
/// renamed into place, so an error leaves no half-written scan. Each rendered viewpoint advances
/// `progress` by one.
pub fn write_house(
    house: &House,
    root: &Path,
    config: &WorldConfig,
    progress: &dyn Progress,
) -> Result<HouseSummary> {
    let scans = ScansDir::new(root);
    let dest = root.join(&house.scan);
    let staged = crate::io::StagedDir::new(&dest)?;
    let annotations =
        write_scan(house, config, &scans, &staged, progress).map_err(|e| staged.named(e))?;
    staged.commit()?;
    matterport::write_connectivity(&scans.connectivity_path(&house.scan), &house.viewpoints)?;
    add_to_scans_list(&scans, &house.scan)?;

    let edges = house
        .viewpoints
        .iter()
        .map(|v| v.unobstructed.iter().filter(|&&b| b).count())
        .sum::<usize>()
        / 2;
    Ok(HouseSummary {
        scan: house.scan.clone(),
        storeys: (0..house.storeys.len())
            .filter(|k| house.viewpoint_storeys.contains(k))
            .count(),
        rooms: house.storeys.iter().map(|st| st.plan.rooms.len()).sum(),
        viewpoints: house.viewpoints.len(),
        edges,
        objects: house.objects.len(),
        annotations,
        dir: dest,
    })
}

/// Writes the scan folder's files into `staged` (skyboxes, views, their annotations, the layout
/// and the floor plan); returns how many annotations the views have.
fn write_scan(
    house: &House,
    config: &WorldConfig,
    scans: &ScansDir,
    staged: &crate::io::StagedDir,
    progress: &dyn Progress,
) -> Result<usize> {
    let outputs: Vec<ViewpointOutput> = house
        .viewpoints
        .par_iter()
        .map(|v| {
            let out = render_viewpoint(house, v, config, scans, staged.path());
            progress.advance(1);
            out
        })
        .collect();

    let mut dataset = coco::Dataset {
        categories: coco::Dataset::thesis_categories(),
        ..Default::default()
    };
    for (v, out) in house.viewpoints.iter().zip(&outputs) {
        for (path, bytes) in &out.files {
            crate::io::write_atomic(path, bytes)?;
        }
        for (i, anns) in out.annotations.iter().enumerate() {
            let image_id = dataset.images.len() as u64 + 1;
            dataset.images.push(coco::Image {
                id: image_id,
                file_name: views::view_file_name(&v.image_id, i),
                width: config.view_width,
                height: config.view_height,
                viewpoint: Some(v.image_id.clone()),
                heading_index: Some(i as u32),
            });
            for (category_id, rle) in anns {
                let id = dataset.annotations.len() as u64 + 1;
                dataset.annotations.push(coco::Annotation {
                    id,
                    image_id,
                    category_id: *category_id,
                    bbox: rle.bbox(),
                    area: rle.area() as f64,
                    iscrowd: 0,
                    segmentation: Segmentation::from_rle(rle),
                    score: None,
                });
            }
        }
    }
    if config.views {
        crate::io::write_json(&staged.path().join("views_coco.json"), &dataset)?;
    }
    let ground = &house.storeys[0];
    let layout = Layout {
        scan: &house.scan,
        bounds: ground.plan.bounds,
        rooms: &ground.plan.rooms,
        doors: &ground.plan.doors,
        objects: &house.objects,
        viewpoint_rooms: house
            .viewpoints
            .iter()
            .zip(house.viewpoint_storeys.iter().zip(&house.viewpoint_rooms))
            .map(|(v, (&k, &r))| {
                (
                    v.image_id.clone(),
                    house.storeys[k].plan.rooms[r].kind.name(),
                )
            })
            .collect(),
        upper_storeys: house.storeys[1..]
            .iter()
            .map(|st| UpperStorey {
                z: st.z,
                rooms: &st.plan.rooms,
            })
            .collect(),
        stairs: &house.stairs,
        viewpoint_storeys: house
            .viewpoints
            .iter()
            .zip(&house.viewpoint_storeys)
            .filter(|(_, k)| **k > 0)
            .map(|(v, k)| (v.image_id.clone(), *k))
            .collect(),
    };
    crate::io::write_json(&staged.path().join("layout.json"), &layout)?;
    let picture = floor_plan(house);
    crate::io::write_image(&staged.path().join("floorplan.png"), &picture)?;
    Ok(dataset.annotations.len())
}

/// The house's layout as written to `layout.json` (rooms, doors, objects; for experiments): the
/// ground floor's rooms and doors, and in a house of several storeys the rooms of each upper one
/// (the doors are the same), the flights, and the storey of each viewpoint above the ground floor.
#[derive(Serialize)]
struct Layout<'a> {
    scan: &'a str,
    bounds: Rect,
    rooms: &'a [plan::Room],
    doors: &'a [plan::Door],
    objects: &'a [Object],
    viewpoint_rooms: std::collections::BTreeMap<String, &'static str>,
    #[serde(skip_serializing_if = "Vec::is_empty")]
    upper_storeys: Vec<UpperStorey<'a>>,
    #[serde(skip_serializing_if = "<[Stair]>::is_empty")]
    stairs: &'a [Stair],
    #[serde(skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    viewpoint_storeys: std::collections::BTreeMap<String, usize>,
}

#[derive(Serialize)]
struct UpperStorey<'a> {
    z: f32,
    rooms: &'a [plan::Room],
}

fn add_to_scans_list(scans: &ScansDir, scan: &str) -> Result<()> {
    let path = scans.scans_file();
    let mut list = if path.exists() {
        std::fs::read_to_string(&path)
            .at(&path)?
            .lines()
            .map(String::from)
            .filter(|l| !l.trim().is_empty())
            .collect()
    } else {
        Vec::new()
    };
    if !list.iter().any(|s| s == scan) {
        list.push(scan.to_string());
    }
    let mut text = list.join("\n");
    text.push('\n');
    crate::io::write_atomic(&path, text.as_bytes())
}

/// Colours of the room kinds in plots.
pub fn room_color(kind: plan::RoomKind) -> [u8; 3] {
    use plan::RoomKind::*;
    match kind {
        LivingRoom => [250, 236, 210],
        Kitchen => [220, 240, 220],
        Bedroom => [225, 230, 250],
        Bathroom => [210, 240, 245],
        DiningRoom => [250, 225, 225],
        Hallway => [238, 238, 238],
        Office => [245, 240, 200],
    }
}

/// How far apart the storeys are drawn, side by side (m).
const STOREY_GAP: f32 = 1.0;

/// Where storey `k` of `house` is drawn: its plan shifted east by this much.
fn storey_shift(house: &House, k: usize) -> f32 {
    k as f32 * (house.storeys[0].plan.bounds.width() + STOREY_GAP)
}

/// Draws the floor plan: rooms, walls, furniture footprints and flights, the storeys side by side
/// from the ground floor (west) up.
pub fn floor_plan_canvas(house: &House) -> crate::draw::Canvas {
    let b = house.storeys[0].plan.bounds;
    let east = b.x1 + storey_shift(house, house.storeys.len() - 1);
    let mut canvas = crate::draw::Canvas::new([b.x0, b.y0, east, b.y1], 60.0, 0.5);
    let fill = |canvas: &mut crate::draw::Canvas, r: &Rect, dx: f32, color: [u8; 3]| {
        canvas.fill_rect([r.x0 + dx, r.y0, r.x1 + dx, r.y1], color);
    };
    for (k, st) in house.storeys.iter().enumerate() {
        let dx = storey_shift(house, k);
        for room in &st.plan.rooms {
            fill(&mut canvas, &room.rect, dx, room_color(room.kind));
        }
        for hole in &st.holes {
            fill(&mut canvas, hole, dx, [90, 90, 100]);
        }
        for o in house.objects.iter().filter(|o| o.storey == k) {
            if let Some(f) = o.footprint {
                fill(&mut canvas, &f, dx, [170, 160, 150]);
            }
        }
        for w in st.plan.walls.iter().filter(|w| w.z0 == 0.0) {
            fill(&mut canvas, &w.rect, dx, [40, 40, 40]);
        }
    }
    for s in &house.stairs {
        // The treads as lines across the flight, on the storey it starts from.
        let dx = storey_shift(house, s.from);
        let r = s.rect;
        for i in 0..=s.steps {
            let f = i as f32 / s.steps as f32;
            let (a, b) = if s.axis == 0 {
                let x = r.x0 + f * r.width() + dx;
                ([x, r.y0], [x, r.y1])
            } else {
                let y = r.y0 + f * r.depth();
                ([r.x0 + dx, y], [r.x1 + dx, y])
            };
            canvas.line(a, b, 1.0, [80, 60, 40], None);
        }
    }
    canvas
}

/// The point where viewpoint `i` is drawn in [`floor_plan_canvas`].
pub fn plan_position(house: &House, i: usize) -> [f32; 2] {
    let v = &house.viewpoints[i];
    let dx = storey_shift(house, house.viewpoint_storeys[i]);
    [v.pose[3] as f32 + dx, v.pose[7] as f32]
}

/// The picture `world` writes as `{scan}/floorplan.png`: the floor plan with the ground-truth graph
/// (edges that change height in magenta).
pub fn floor_plan(house: &House) -> image::RgbImage {
    let mut canvas = floor_plan_canvas(house);
    let pos: Vec<[f32; 2]> = (0..house.viewpoints.len())
        .map(|i| plan_position(house, i))
        .collect();
    for (i, v) in house.viewpoints.iter().enumerate() {
        for j in i + 1..pos.len() {
            if v.unobstructed[j] {
                let climbs = (v.pose[11] - house.viewpoints[j].pose[11]).abs() > 0.25;
                let color = if climbs {
                    [200, 40, 160]
                } else {
                    [30, 110, 220]
                };
                canvas.line(pos[i], pos[j], 2.0, color, None);
            }
        }
    }
    for p in &pos {
        canvas.disc(*p, 5.0, [220, 60, 30]);
    }
    canvas.image
}

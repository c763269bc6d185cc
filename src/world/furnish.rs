//! Furnishing: each room kind gets the objects of the thesis's classes that belong there (a bed in a
//! bedroom, a sink and refrigerator in the kitchen, a toilet in the bathroom, ...), built from boxes,
//! cylinders and ellipsoids, placed against walls or free on the floor without blocking doorways, with
//! small objects on the tables, counters and shelves, and doors, windows, blinds, mirrors, clocks and
//! pictures on the walls.

use rand::Rng;
use serde::Serialize;

use super::plan::{DOOR_HEIGHT, Plan, Rect, RoomKind, WALL_HEIGHT, WALL_THICKNESS};
use super::scene::{Prim, Shape};
use super::texture::{Material, Pattern, Rgb, hsv};

/// One object instance: its class, room and (for floor-standing objects) footprint.
#[derive(Clone, Debug, Serialize)]
pub struct Object {
    pub instance: u32,
    pub class: &'static str,
    pub room: usize,
    /// The floor area it blocks, when it stands on the floor.
    pub footprint: Option<Rect>,
    /// Height of its top above the floor.
    pub top: f32,
}

/// Which way an object's front faces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Facing {
    North,
    East,
    South,
    West,
}

/// An object's frame: local x to the right, local y forward (out of its front), z up.
#[derive(Clone, Copy, Debug)]
struct Frame {
    c: [f32; 2],
    facing: Facing,
    z: f32,
}

impl Frame {
    fn point(&self, lx: f32, ly: f32) -> [f32; 2] {
        let [cx, cy] = self.c;
        match self.facing {
            Facing::North => [cx + lx, cy + ly],
            Facing::South => [cx - lx, cy - ly],
            Facing::East => [cx + ly, cy - lx],
            Facing::West => [cx - ly, cy + lx],
        }
    }

    /// The world footprint of the local rectangle `[-w/2, w/2] x [-d/2, d/2]`.
    fn footprint(&self, w: f32, d: f32) -> Rect {
        let a = self.point(-w / 2.0, -d / 2.0);
        let b = self.point(w / 2.0, d / 2.0);
        Rect::new(a[0], a[1], b[0], b[1])
    }

    /// The world axis (0 = x, 1 = y) of local forward.
    fn forward_axis(&self) -> usize {
        match self.facing {
            Facing::North | Facing::South => 1,
            Facing::East | Facing::West => 0,
        }
    }
}

/// Adds an object's primitives in its frame.
struct Builder<'a> {
    prims: &'a mut Vec<Prim>,
    frame: Frame,
    instance: u32,
}

impl Builder<'_> {
    fn push(&mut self, shape: Shape, material: Material) {
        self.prims.push(Prim {
            shape,
            material,
            instance: self.instance,
        });
    }

    /// A box from local `lo` to `hi` (z relative to the frame's base).
    fn cube(&mut self, lo: [f32; 3], hi: [f32; 3], m: Material) {
        let a = self.frame.point(lo[0], lo[1]);
        let b = self.frame.point(hi[0], hi[1]);
        let z = self.frame.z;
        let r = Rect::new(a[0], a[1], b[0], b[1]);
        self.push(
            Shape::Box {
                min: [r.x0, r.y0, z + lo[2].min(hi[2])],
                max: [r.x1, r.y1, z + lo[2].max(hi[2])],
            },
            m,
        );
    }

    /// A vertical cylinder standing at local `(x, y)` from height `z0`.
    fn cylinder(&mut self, x: f32, y: f32, z0: f32, radius: f32, height: f32, m: Material) {
        let p = self.frame.point(x, y);
        self.push(
            Shape::Cylinder {
                axis: 2,
                base: [p[0], p[1], self.frame.z + z0],
                radius,
                length: height,
            },
            m,
        );
    }

    /// A cylinder along local forward, a disc facing out of the front, from `y0` for `length`.
    fn disc(&mut self, x: f32, y0: f32, z: f32, radius: f32, length: f32, m: Material) {
        let a = self.frame.point(x, y0);
        let b = self.frame.point(x, y0 + length);
        let axis = self.frame.forward_axis();
        let mut base = [a[0], a[1], self.frame.z + z];
        base[axis] = a[axis].min(b[axis]);
        self.push(
            Shape::Cylinder {
                axis,
                base,
                radius,
                length,
            },
            m,
        );
    }

    fn ellipsoid(&mut self, c: [f32; 3], radii: [f32; 3], m: Material) {
        let p = self.frame.point(c[0], c[1]);
        let r = if self.frame.forward_axis() == 1 {
            [radii[0], radii[1], radii[2]]
        } else {
            [radii[1], radii[0], radii[2]]
        };
        self.push(
            Shape::Ellipsoid {
                center: [p[0], p[1], self.frame.z + c[2]],
                radii: r,
            },
            m,
        );
    }
}

/// Where small objects can stand: a rectangle at a height.
#[derive(Clone, Debug)]
struct Surface {
    rect: Rect,
    z: f32,
    facing: Facing,
    taken: Vec<Rect>,
}

/// The free space of one room while it is being furnished.
struct RoomSpace {
    room: usize,
    interior: Rect,
    taken: Vec<Rect>,
    keepout: Vec<Rect>,
    /// Wall intervals already used by decals: (side, lo, hi, z0, z1).
    decals: Vec<(Facing, f32, f32, f32, f32)>,
    /// Doorway intervals along each wall side: (side, lo, hi).
    gaps: Vec<(Facing, f32, f32)>,
    surfaces: Vec<Surface>,
}

/// The whole furnishing of a house.
pub struct Furnished {
    pub prims: Vec<Prim>,
    pub objects: Vec<Object>,
    /// Floor footprints that block walking: walls, door leaves, floor-standing furniture.
    pub obstacles: Vec<Rect>,
    /// Per room, the wall and floor materials.
    pub wall_materials: Vec<Material>,
    pub floor_materials: Vec<Material>,
}

struct Ctx<'a, R: Rng> {
    rng: &'a mut R,
    out: Furnished,
}

fn wood(rng: &mut impl Rng) -> Material {
    let choices: [(Rgb, Rgb); 4] = [
        ([0.62, 0.45, 0.28], [0.45, 0.3, 0.17]),
        ([0.4, 0.25, 0.15], [0.28, 0.16, 0.09]),
        ([0.8, 0.67, 0.48], [0.66, 0.52, 0.35]),
        ([0.55, 0.35, 0.22], [0.36, 0.2, 0.12]),
    ];
    let (c, a) = choices[rng.random_range(0..choices.len())];
    Material::new(Pattern::Wood, c, a, rng.random())
}

fn fabric(rng: &mut impl Rng) -> Material {
    let h = rng.random::<f32>();
    let c = hsv(h, rng.random_range(0.25..0.6), rng.random_range(0.35..0.8));
    let a = hsv(h + 0.08, 0.5, 0.5);
    Material::new(Pattern::Fabric, c, a, rng.random())
}

fn paint(rng: &mut impl Rng, sat: f32, val: f32) -> Material {
    Material::plain(hsv(rng.random(), sat, val))
}

const WHITE: Material = Material::plain([0.93, 0.93, 0.91]);
const CERAMIC: Material = Material::plain([0.96, 0.96, 0.95]);
const BLACK: Material = Material::plain([0.08, 0.08, 0.09]);
const STEEL: Material = Material::new(Pattern::Metal, [0.72, 0.74, 0.76], [0.72, 0.74, 0.76], 11);
const APPLIANCE: Material = Material::new(Pattern::Metal, [0.9, 0.9, 0.9], [0.9, 0.9, 0.9], 12);
const SOIL: Material = Material::plain([0.3, 0.2, 0.12]);

impl<R: Rng> Ctx<'_, R> {
    fn new_instance(
        &mut self,
        class: &'static str,
        room: usize,
        footprint: Option<Rect>,
        top: f32,
    ) -> u32 {
        let instance = self.out.objects.len() as u32 + 1;
        self.out.objects.push(Object {
            instance,
            class,
            room,
            footprint,
            top,
        });
        if let Some(f) = footprint {
            self.out.obstacles.push(f);
        }
        instance
    }

    /// Adds an object of `class` in `frame`, built by `build`; `footprint` when it stands on the floor.
    fn add(
        &mut self,
        class: &'static str,
        room: usize,
        frame: Frame,
        footprint: Option<Rect>,
        top: f32,
        build: impl FnOnce(&mut Builder, &mut R),
    ) {
        let instance = self.new_instance(class, room, footprint, top);
        let mut b = Builder {
            prims: &mut self.out.prims,
            frame,
            instance,
        };
        build(&mut b, self.rng);
    }

    /// A spot of `w` x `d` with its back against a wall (a random side, or `side`).
    fn wall_spot(
        &mut self,
        space: &mut RoomSpace,
        w: f32,
        d: f32,
        side: Option<Facing>,
    ) -> Option<Frame> {
        let r = space.interior;
        for _ in 0..60 {
            let facing = side.unwrap_or(
                [Facing::North, Facing::East, Facing::South, Facing::West]
                    [self.rng.random_range(0..4)],
            );
            // The wall behind an object facing north is the south wall (y0), and so on.
            let (len, lo) = match facing {
                Facing::North | Facing::South => (r.width(), r.x0),
                Facing::East | Facing::West => (r.depth(), r.y0),
            };
            if len < w + 0.1 {
                continue;
            }
            let along = lo + self.rng.random_range(w / 2.0 + 0.05..=len - w / 2.0 - 0.05);
            let c = match facing {
                Facing::North => [along, r.y0 + d / 2.0 + 0.01],
                Facing::South => [along, r.y1 - d / 2.0 - 0.01],
                Facing::East => [r.x0 + d / 2.0 + 0.01, along],
                Facing::West => [r.x1 - d / 2.0 - 0.01, along],
            };
            let frame = Frame { c, facing, z: 0.0 };
            if self.claim(space, frame.footprint(w, d)) {
                return Some(frame);
            }
        }
        None
    }

    /// A free spot of `w` x `d` at least `margin` from the walls, facing a random way.
    fn free_spot(&mut self, space: &mut RoomSpace, w: f32, d: f32, margin: f32) -> Option<Frame> {
        let r = space.interior.inflate(-margin);
        for _ in 0..60 {
            let facing = [Facing::North, Facing::East, Facing::South, Facing::West]
                [self.rng.random_range(0..4)];
            let (fw, fd) = match facing {
                Facing::North | Facing::South => (w, d),
                _ => (d, w),
            };
            if r.width() < fw || r.depth() < fd {
                continue;
            }
            let c = [
                self.rng.random_range(r.x0 + fw / 2.0..=r.x1 - fw / 2.0),
                self.rng.random_range(r.y0 + fd / 2.0..=r.y1 - fd / 2.0),
            ];
            let frame = Frame { c, facing, z: 0.0 };
            if self.claim(space, frame.footprint(w, d)) {
                return Some(frame);
            }
        }
        None
    }

    fn claim(&mut self, space: &mut RoomSpace, f: Rect) -> bool {
        let ok = f.inside(&space.interior)
            && !space.taken.iter().any(|t| t.overlaps(&f))
            && !space.keepout.iter().any(|k| k.overlaps(&f));
        if ok {
            space.taken.push(f);
        }
        ok
    }

    /// A spot on a wall for a flat thing `w` wide from height `z0` to `z1`.
    fn decal_spot(
        &mut self,
        space: &mut RoomSpace,
        w: f32,
        z0: f32,
        z1: f32,
        side: Option<Facing>,
    ) -> Option<Frame> {
        let r = space.interior;
        for _ in 0..40 {
            let facing = side.unwrap_or(
                [Facing::North, Facing::East, Facing::South, Facing::West]
                    [self.rng.random_range(0..4)],
            );
            let (len, lo) = match facing {
                Facing::North | Facing::South => (r.width(), r.x0),
                _ => (r.depth(), r.y0),
            };
            if len < w + 0.4 {
                continue;
            }
            let along = lo + self.rng.random_range(w / 2.0 + 0.2..=len - w / 2.0 - 0.2);
            let (a0, a1) = (along - w / 2.0, along + w / 2.0);
            let clash_gap = space
                .gaps
                .iter()
                .any(|&(s, g0, g1)| s == facing && a0 < g1 + 0.1 && g0 - 0.1 < a1);
            let clash = space.decals.iter().any(|&(s, d0, d1, zz0, zz1)| {
                s == facing && a0 < d1 + 0.1 && d0 - 0.1 < a1 && z0 < zz1 && zz0 < z1
            });
            if clash_gap || clash {
                continue;
            }
            space.decals.push((facing, a0, a1, z0, z1));
            let c = match facing {
                Facing::North => [along, r.y0],
                Facing::South => [along, r.y1],
                Facing::East => [r.x0, along],
                Facing::West => [r.x1, along],
            };
            return Some(Frame { c, facing, z: 0.0 });
        }
        None
    }

    /// A spot on one of the room's surfaces for an item `w` x `d` (optionally on surface `index`).
    fn surface_spot(
        &mut self,
        space: &mut RoomSpace,
        w: f32,
        d: f32,
        index: Option<usize>,
    ) -> Option<Frame> {
        if space.surfaces.is_empty() {
            return None;
        }
        for _ in 0..30 {
            let i = index.unwrap_or_else(|| self.rng.random_range(0..space.surfaces.len()));
            let s = &mut space.surfaces[i];
            let r = s.rect.inflate(-0.03);
            let half = w.max(d) / 2.0;
            if r.width() < 2.0 * half || r.depth() < 2.0 * half {
                return None;
            }
            let c = [
                self.rng.random_range(r.x0 + half..=r.x1 - half),
                self.rng.random_range(r.y0 + half..=r.y1 - half),
            ];
            let f = Rect::new(c[0] - half, c[1] - half, c[0] + half, c[1] + half);
            if s.taken.iter().any(|t| t.overlaps(&f)) {
                continue;
            }
            s.taken.push(f);
            return Some(Frame {
                c,
                facing: s.facing,
                z: s.z,
            });
        }
        None
    }
}

/// Records the top of an object (`w` x `d` at height `z` in `frame`) as a surface for small objects.
fn add_surface(space: &mut RoomSpace, frame: Frame, w: f32, d: f32, z: f32) {
    space.surfaces.push(Surface {
        rect: frame.footprint(w, d),
        z: frame.z + z,
        facing: frame.facing,
        taken: Vec::new(),
    });
}

// ---------------------------------------------------------------------------------------------
// Object shapes, in local coordinates (x right, y forward out of the front, z up).

fn table_shape(b: &mut Builder, w: f32, d: f32, h: f32, top: Material, legs: Material) {
    b.cube([-w / 2.0, -d / 2.0, h - 0.04], [w / 2.0, d / 2.0, h], top);
    let (lx, ly) = (w / 2.0 - 0.06, d / 2.0 - 0.06);
    for (x, y) in [(-lx, -ly), (lx, -ly), (-lx, ly), (lx, ly)] {
        b.cube(
            [x - 0.025, y - 0.025, 0.0],
            [x + 0.025, y + 0.025, h - 0.04],
            legs,
        );
    }
}

fn chair_shape(b: &mut Builder, seat: Material, frame: Material) {
    table_shape(b, 0.44, 0.44, 0.46, seat, frame);
    b.cube([-0.22, -0.22, 0.46], [0.22, -0.18, 0.92], frame);
}

fn couch_shape(b: &mut Builder, w: f32, d: f32, m: Material) {
    b.cube([-w / 2.0, -d / 2.0, 0.08], [w / 2.0, d / 2.0, 0.42], m);
    b.cube(
        [-w / 2.0, -d / 2.0, 0.42],
        [w / 2.0, -d / 2.0 + 0.22, 0.85],
        m,
    );
    for x in [-w / 2.0, w / 2.0 - 0.18] {
        b.cube([x, -d / 2.0, 0.42], [x + 0.18, d / 2.0, 0.62], m);
    }
    let cushion = Material {
        seed: m.seed ^ 7,
        ..m
    };
    let n = ((w - 0.36) / 0.6).round().max(1.0) as usize;
    let cw = (w - 0.36) / n as f32;
    for i in 0..n {
        let x = -w / 2.0 + 0.18 + i as f32 * cw;
        b.cube(
            [x + 0.01, -d / 2.0 + 0.22, 0.42],
            [x + cw - 0.01, d / 2.0 - 0.02, 0.52],
            cushion,
        );
    }
    for x in [-w / 2.0 + 0.03, w / 2.0 - 0.06] {
        b.cube(
            [x, -d / 2.0 + 0.03, 0.0],
            [x + 0.03, -d / 2.0 + 0.06, 0.08],
            BLACK,
        );
    }
}

fn bed_shape(b: &mut Builder, w: f32, d: f32, frame: Material, blanket: Material) {
    b.cube([-w / 2.0, -d / 2.0, 0.0], [w / 2.0, d / 2.0, 0.35], frame);
    b.cube(
        [-w / 2.0 + 0.03, -d / 2.0 + 0.05, 0.35],
        [w / 2.0 - 0.03, d / 2.0 - 0.03, 0.55],
        WHITE,
    );
    b.cube(
        [-w / 2.0, -d / 2.0, 0.0],
        [w / 2.0, -d / 2.0 + 0.06, 1.05],
        frame,
    );
    b.cube(
        [-w / 2.0 + 0.02, -d / 2.0 + 0.6, 0.5],
        [w / 2.0 - 0.02, d / 2.0 - 0.01, 0.6],
        blanket,
    );
    let pillow = Material::new(
        Pattern::Fabric,
        [0.92, 0.9, 0.86],
        [0.8, 0.8, 0.78],
        blanket.seed ^ 3,
    );
    let n = if w > 1.2 { 2 } else { 1 };
    let pw = (w - 0.2) / n as f32;
    for i in 0..n {
        let x = -w / 2.0 + 0.1 + i as f32 * pw;
        b.cube(
            [x + 0.03, -d / 2.0 + 0.12, 0.55],
            [x + pw - 0.03, -d / 2.0 + 0.5, 0.68],
            pillow,
        );
    }
}

fn shelf_shape(b: &mut Builder, w: f32, d: f32, h: f32, m: Material, shelves: usize) {
    let t = 0.025;
    b.cube([-w / 2.0, -d / 2.0, 0.0], [-w / 2.0 + t, d / 2.0, h], m);
    b.cube([w / 2.0 - t, -d / 2.0, 0.0], [w / 2.0, d / 2.0, h], m);
    b.cube([-w / 2.0, -d / 2.0, 0.0], [w / 2.0, -d / 2.0 + 0.01, h], m);
    for i in 0..=shelves {
        let z = i as f32 * (h - t) / shelves as f32;
        b.cube([-w / 2.0, -d / 2.0, z], [w / 2.0, d / 2.0, z + t], m);
    }
}

fn panel_box(b: &mut Builder, w: f32, d: f32, z0: f32, h: f32, body: Material, front: Material) {
    b.cube(
        [-w / 2.0, -d / 2.0, z0],
        [w / 2.0, d / 2.0 - 0.02, z0 + h],
        body,
    );
    b.cube(
        [-w / 2.0 + 0.01, d / 2.0 - 0.02, z0 + 0.01],
        [w / 2.0 - 0.01, d / 2.0, z0 + h - 0.01],
        front,
    );
}

fn panel(m: &Material, rng: &mut impl Rng) -> Material {
    Material::new(Pattern::Panel, m.color, [0.75, 0.75, 0.72], rng.random())
}

fn plant_shape(b: &mut Builder, rng: &mut impl Rng, scale: f32) {
    let pot = Material::plain(hsv(rng.random(), 0.5, 0.6));
    let r = 0.17 * scale;
    b.cylinder(0.0, 0.0, 0.0, r, 0.35 * scale, pot);
    b.cylinder(0.0, 0.0, 0.35 * scale - 0.02, r - 0.02, 0.02, SOIL);
    let leaves = Material::new(
        Pattern::Leaves,
        [0.18, 0.45, 0.15],
        [0.45, 0.7, 0.3],
        rng.random(),
    );
    let fr = 0.32 * scale;
    b.ellipsoid(
        [0.0, 0.0, 0.35 * scale + fr * 0.9],
        [fr, fr, fr * 1.2],
        leaves,
    );
    b.ellipsoid(
        [fr * 0.5, 0.0, 0.35 * scale + fr * 1.6],
        [fr * 0.6, fr * 0.6, fr * 0.7],
        leaves,
    );
}

fn tv_shape(b: &mut Builder, w: f32, h: f32, z: f32, rng: &mut impl Rng) {
    b.cube([-w / 2.0, -0.03, z], [w / 2.0, 0.03, z + h], BLACK);
    b.cube(
        [-w / 2.0 + 0.01, 0.03, z + 0.01],
        [w / 2.0 - 0.01, 0.035, z + h - 0.01],
        Material::new(Pattern::Screen, [0.0; 3], [0.0; 3], rng.random()),
    );
    b.cube([-0.08, -0.08, 0.0], [0.08, 0.08, z], BLACK);
}

fn books_row(b: &mut Builder, w: f32, d: f32, z: f32, h: f32, rng: &mut impl Rng) {
    let m = Material::new(Pattern::Books, [0.5; 3], [0.5; 3], rng.random());
    b.cube([-w / 2.0, -d / 2.0, z], [w / 2.0, d / 2.0, z + h], m);
}

fn window_shape(b: &mut Builder, w: f32, z0: f32, z1: f32, rng: &mut impl Rng) {
    let m = Material::new(Pattern::Window, [1.0; 3], [1.0; 3], rng.random());
    b.cube([-w / 2.0, 0.0, z0], [w / 2.0, 0.03, z1], m);
    b.cube(
        [-w / 2.0 - 0.05, 0.0, z0 - 0.06],
        [w / 2.0 + 0.05, 0.09, z0],
        WHITE,
    );
}

/// The two-class window: the window itself and, sometimes, a blind over its upper part.
fn add_window(
    ctx: &mut Ctx<impl Rng>,
    space: &mut RoomSpace,
    side: Facing,
    w: f32,
    z0: f32,
    z1: f32,
) {
    let Some(frame) = ctx.decal_spot(space, w + 0.1, z0 - 0.06, z1, Some(side)) else {
        return;
    };
    ctx.add("window-other", space.room, frame, None, z1, |b, rng| {
        window_shape(b, w, z0, z1, rng)
    });
    if ctx.rng.random_bool(0.45) {
        let down = ctx.rng.random_range(0.3..0.9);
        let color = hsv(ctx.rng.random(), 0.2, 0.85);
        let zb = z1 - (z1 - z0) * down;
        ctx.add("window-blind", space.room, frame, None, z1, |b, _| {
            b.cube(
                [-w / 2.0 - 0.02, 0.04, zb],
                [w / 2.0 + 0.02, 0.06, z1 + 0.04],
                Material::new(Pattern::Blind, color, color, 0),
            );
        });
    }
}

fn add_picture(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    let w = ctx.rng.random_range(0.4..1.1f32);
    let h = ctx.rng.random_range(0.35..0.8f32).min(w * 1.2);
    let z0 = ctx.rng.random_range(1.2..1.5f32);
    if let Some(frame) = ctx.decal_spot(space, w, z0, z0 + h, None) {
        // Pictures are part of the wall, not an object class.
        let seed = ctx.rng.random();
        let mut b = Builder {
            prims: &mut ctx.out.prims,
            frame,
            instance: 0,
        };
        b.cube(
            [-w / 2.0, 0.0, z0],
            [w / 2.0, 0.025, z0 + h],
            Material::new(Pattern::Picture, [1.0; 3], [1.0; 3], seed),
        );
    }
}

fn add_mirror(
    ctx: &mut Ctx<impl Rng>,
    space: &mut RoomSpace,
    side: Option<Facing>,
    w: f32,
    z0: f32,
    z1: f32,
) -> bool {
    let Some(frame) = ctx.decal_spot(space, w, z0, z1, side) else {
        return false;
    };
    let accent = if ctx.rng.random_bool(0.5) {
        [0.85, 0.75, 0.45]
    } else {
        [0.15, 0.15, 0.15]
    };
    ctx.add("mirror-stuff", space.room, frame, None, z1, |b, _| {
        b.cube(
            [-w / 2.0, 0.0, z0],
            [w / 2.0, 0.025, z1],
            Material::new(Pattern::Mirror, [0.8; 3], accent, 0),
        );
    });
    true
}

fn add_clock(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    let r = ctx.rng.random_range(0.14..0.22f32);
    let z = ctx.rng.random_range(1.7..2.1f32);
    if let Some(frame) = ctx.decal_spot(space, 2.0 * r, z - r, z + r, None) {
        ctx.add("clock", space.room, frame, None, z + r, |b, rng| {
            b.disc(
                0.0,
                0.0,
                z,
                r,
                0.04,
                Material::new(Pattern::ClockFace, [1.0; 3], [1.0; 3], rng.random()),
            );
        });
    }
}

/// A small object of `class` on one of the room's surfaces.
fn add_small(
    ctx: &mut Ctx<impl Rng>,
    space: &mut RoomSpace,
    class: &'static str,
    surface: Option<usize>,
) {
    let (w, d) = match class {
        "laptop" => (0.34, 0.26),
        "keyboard" => (0.45, 0.16),
        "book" => (0.22, 0.16),
        "microwave" => (0.5, 0.38),
        "toaster" => (0.3, 0.2),
        "bowl" => (0.22, 0.22),
        "potted plant" => (0.24, 0.24),
        "vase" | "teddy bear" => (0.2, 0.2),
        "remote" | "cell phone" | "scissors" | "knife" | "fork" | "spoon" | "toothbrush" => {
            (0.2, 0.08)
        }
        "hair drier" => (0.25, 0.12),
        _ => (0.1, 0.1),
    };
    let Some(frame) = ctx.surface_spot(space, w, d, surface) else {
        return;
    };
    let color = hsv(ctx.rng.random(), 0.7, 0.8);
    let glass = Material::plain([0.75, 0.85, 0.82]);
    let top = frame.z;
    ctx.add(
        class,
        space.room,
        frame,
        None,
        top + 0.3,
        |b, rng| match class {
            "bottle" => {
                let m = Material::plain(hsv(rng.random::<f32>() * 0.4 + 0.2, 0.6, 0.45));
                b.cylinder(0.0, 0.0, 0.0, 0.04, 0.2, m);
                b.cylinder(0.0, 0.0, 0.2, 0.015, 0.09, m);
            }
            "wine glass" => {
                b.cylinder(0.0, 0.0, 0.0, 0.035, 0.01, glass);
                b.cylinder(0.0, 0.0, 0.0, 0.006, 0.1, glass);
                b.cylinder(
                    0.0,
                    0.0,
                    0.1,
                    0.04,
                    0.09,
                    Material::plain([0.55, 0.08, 0.12]),
                );
            }
            "cup" => {
                b.cylinder(0.0, 0.0, 0.0, 0.045, 0.1, Material::plain(color));
                b.cube(
                    [0.045, -0.008, 0.03],
                    [0.07, 0.008, 0.08],
                    Material::plain(color),
                );
            }
            "bowl" => b.ellipsoid([0.0, 0.0, 0.03], [0.1, 0.1, 0.05], Material::plain(color)),
            "vase" => {
                b.ellipsoid([0.0, 0.0, 0.1], [0.08, 0.08, 0.1], Material::plain(color));
                b.cylinder(0.0, 0.0, 0.15, 0.04, 0.15, Material::plain(color));
            }
            "book" => b.cube(
                [-0.1, -0.07, 0.0],
                [0.1, 0.07, 0.04],
                Material::plain(color),
            ),
            "laptop" => {
                b.cube(
                    [-0.16, -0.12, 0.0],
                    [0.16, 0.12, 0.02],
                    Material::plain([0.6, 0.6, 0.62]),
                );
                b.cube(
                    [-0.16, -0.12, 0.02],
                    [0.16, -0.1, 0.24],
                    Material::plain([0.6, 0.6, 0.62]),
                );
                b.cube(
                    [-0.15, -0.1, 0.03],
                    [0.15, -0.095, 0.23],
                    Material::new(Pattern::Screen, [0.0; 3], [0.0; 3], rng.random()),
                );
            }
            "keyboard" => b.cube(
                [-0.22, -0.07, 0.0],
                [0.22, 0.07, 0.03],
                Material::new(Pattern::Tile, [0.2; 3], [0.05; 3], 5),
            ),
            "mouse" => b.ellipsoid(
                [0.0, 0.0, 0.015],
                [0.03, 0.05, 0.02],
                Material::plain([0.2, 0.2, 0.22]),
            ),
            "remote" | "cell phone" => b.cube([-0.03, -0.08, 0.0], [0.03, 0.08, 0.02], BLACK),
            "scissors" | "knife" | "fork" | "spoon" | "toothbrush" => {
                b.cube([-0.015, -0.09, 0.0], [0.015, 0.09, 0.012], STEEL)
            }
            "microwave" => {
                b.cube([-0.25, -0.18, 0.0], [0.25, 0.18, 0.3], APPLIANCE);
                b.cube([-0.22, 0.18, 0.04], [0.1, 0.185, 0.26], BLACK);
            }
            "toaster" => {
                b.cube([-0.14, -0.09, 0.0], [0.14, 0.09, 0.2], STEEL);
                b.cube([-0.1, -0.05, 0.2], [0.1, -0.02, 0.205], BLACK);
            }
            "hair drier" => {
                b.cylinder(0.0, 0.0, 0.0, 0.02, 0.15, BLACK);
                b.disc(0.0, -0.08, 0.17, 0.04, 0.2, BLACK);
            }
            "teddy bear" => {
                let fur = Material::new(Pattern::Fabric, [0.55, 0.38, 0.22], [0.4, 0.26, 0.14], 3);
                b.ellipsoid([0.0, 0.0, 0.1], [0.09, 0.08, 0.1], fur);
                b.ellipsoid([0.0, 0.0, 0.25], [0.07, 0.07, 0.07], fur);
                b.ellipsoid([-0.05, 0.0, 0.31], [0.025, 0.025, 0.025], fur);
                b.ellipsoid([0.05, 0.0, 0.31], [0.025, 0.025, 0.025], fur);
            }
            "potted plant" => plant_shape(b, rng, 0.55),
            _ => b.cube(
                [-0.05, -0.05, 0.0],
                [0.05, 0.05, 0.1],
                Material::plain(color),
            ),
        },
    );
}

// ---------------------------------------------------------------------------------------------
// Room recipes.

fn dining_set(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) -> bool {
    let (w, d) = (
        ctx.rng.random_range(1.2..1.8f32),
        ctx.rng.random_range(0.8..1.0f32),
    );
    // Room for the chairs around it.
    let Some(frame) = ctx.free_spot(space, w + 1.0, d + 1.0, 0.15) else {
        return false;
    };
    space.taken.pop();
    let top = wood(ctx.rng);
    let fp = frame.footprint(w, d);
    space.taken.push(fp);
    ctx.add("dining table", space.room, frame, Some(fp), 0.75, |b, _| {
        table_shape(b, w, d, 0.75, top, top)
    });
    add_surface(space, frame, w, d, 0.75);
    let seat = fabric(ctx.rng);
    let frame_m = wood(ctx.rng);
    let per_side = if w > 1.5 { 2 } else { 1 };
    for side in [1.0f32, -1.0] {
        for k in 0..per_side {
            let x = if per_side == 1 {
                0.0
            } else {
                (k as f32 - 0.5) * w / 2.0
            };
            if ctx.rng.random_bool(0.15) {
                continue;
            }
            let p = frame.point(x, side * (d / 2.0 + 0.2));
            let facing = match (frame.facing, side > 0.0) {
                (Facing::North, true) | (Facing::South, false) => Facing::South,
                (Facing::North, false) | (Facing::South, true) => Facing::North,
                (Facing::East, true) | (Facing::West, false) => Facing::West,
                _ => Facing::East,
            };
            let cf = Frame {
                c: p,
                facing,
                z: 0.0,
            };
            let fp = cf.footprint(0.44, 0.44);
            ctx.add("chair", space.room, cf, Some(fp), 0.92, |b, _| {
                chair_shape(b, seat, frame_m)
            });
        }
    }
    true
}

fn desk_set(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace, office: bool) {
    let (w, d) = (ctx.rng.random_range(1.0..1.5f32), 0.6);
    let Some(frame) = ctx.wall_spot(space, w, d + 0.7, None) else {
        return;
    };
    // The desk at the wall, the chair in front of it.
    let desk = Frame {
        c: frame.point(0.0, -0.35),
        ..frame
    };
    let m = wood(ctx.rng);
    let fp = desk.footprint(w, d);
    ctx.add("desk-stuff", space.room, desk, Some(fp), 0.75, |b, _| {
        b.cube([-w / 2.0, -d / 2.0, 0.72], [w / 2.0, d / 2.0, 0.75], m);
        b.cube(
            [-w / 2.0, -d / 2.0, 0.0],
            [-w / 2.0 + 0.03, d / 2.0, 0.72],
            m,
        );
        b.cube([w / 2.0 - 0.45, -d / 2.0, 0.0], [w / 2.0, d / 2.0, 0.72], m);
        b.cube(
            [w / 2.0 - 0.43, d / 2.0, 0.05],
            [w / 2.0 - 0.02, d / 2.0 + 0.01, 0.7],
            Material::new(Pattern::Panel, m.color, [0.7; 3], 4),
        );
    });
    let surface = space.surfaces.len();
    add_surface(space, desk, w, d, 0.75);
    let chair = Frame {
        c: frame.point(0.0, 0.3),
        facing: match frame.facing {
            Facing::North => Facing::South,
            Facing::South => Facing::North,
            Facing::East => Facing::West,
            Facing::West => Facing::East,
        },
        z: 0.0,
    };
    let seat = fabric(ctx.rng);
    let fp = chair.footprint(0.44, 0.44);
    ctx.add("chair", space.room, chair, Some(fp), 0.92, |b, _| {
        chair_shape(b, seat, BLACK)
    });
    if office && ctx.rng.random_bool(0.6) {
        let monitor = Frame {
            c: desk.point(0.0, -0.15),
            facing: desk.facing,
            z: 0.75,
        };
        ctx.add("tv", space.room, monitor, None, 1.2, |b, rng| {
            tv_shape(b, 0.6, 0.36, 0.12, rng)
        });
        add_small(ctx, space, "keyboard", Some(surface));
        add_small(ctx, space, "mouse", Some(surface));
    } else {
        add_small(ctx, space, "laptop", Some(surface));
    }
    for class in ["book", "cell phone", "cup", "scissors"] {
        if ctx.rng.random_bool(0.35) {
            add_small(ctx, space, class, Some(surface));
        }
    }
}

fn shelf_with_books(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    let (w, d, h) = (
        ctx.rng.random_range(0.7..1.2f32),
        0.32,
        ctx.rng.random_range(1.5..2.0f32),
    );
    let Some(frame) = ctx.wall_spot(space, w, d, None) else {
        return;
    };
    let m = wood(ctx.rng);
    let fp = frame.footprint(w, d);
    let shelves = 4;
    ctx.add("shelf", space.room, frame, Some(fp), h, |b, _| {
        shelf_shape(b, w, d, h, m, shelves)
    });
    let gap = (h - 0.025) / shelves as f32;
    for i in 0..shelves {
        let z = i as f32 * gap + 0.025;
        if ctx.rng.random_bool(0.8) {
            let bw = ctx.rng.random_range(0.25..(w - 0.1));
            let x0 = ctx
                .rng
                .random_range(-w / 2.0 + 0.04..=(w / 2.0 - 0.04 - bw));
            let bh = gap * ctx.rng.random_range(0.6..0.85);
            let f = Frame {
                c: frame.point(x0 + bw / 2.0, 0.0),
                ..frame
            };
            ctx.add("book", space.room, f, None, z + bh, |b, rng| {
                books_row(b, bw, d - 0.06, z, bh, rng)
            });
        }
    }
}

fn add_plant(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace, scale: f32) {
    let s = 0.75 * scale;
    let frame = if ctx.rng.random_bool(0.6) {
        ctx.wall_spot(space, s, s, None)
    } else {
        ctx.free_spot(space, s, s, 0.3)
    };
    if let Some(frame) = frame {
        let fp = frame.footprint(0.36 * scale, 0.36 * scale);
        ctx.add(
            "potted plant",
            space.room,
            frame,
            Some(fp),
            1.2 * scale,
            |b, rng| plant_shape(b, rng, scale),
        );
    }
}

fn add_cabinet(
    ctx: &mut Ctx<impl Rng>,
    space: &mut RoomSpace,
    class: &'static str,
    w: f32,
    d: f32,
    h: f32,
    side: Option<Facing>,
) -> Option<(Frame, usize)> {
    let frame = ctx.wall_spot(space, w, d, side)?;
    let m = wood(ctx.rng);
    let front = panel(&m, ctx.rng);
    let fp = frame.footprint(w, d);
    ctx.add(class, space.room, frame, Some(fp), h, |b, _| {
        panel_box(b, w, d, 0.0, h, m, front)
    });
    let s = space.surfaces.len();
    add_surface(space, frame, w, d, h);
    Some((frame, s))
}

fn living_room(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    let w = ctx
        .rng
        .random_range(1.6..2.3f32)
        .min(space.interior.width().max(space.interior.depth()) - 0.6);
    if let Some(frame) = ctx.wall_spot(space, w, 0.9, None) {
        let m = fabric(ctx.rng);
        let fp = frame.footprint(w, 0.9);
        ctx.add("couch", space.room, frame, Some(fp), 0.85, |b, _| {
            couch_shape(b, w, 0.9, m)
        });
        // A coffee table in front of the couch.
        let t = Frame {
            c: frame.point(0.0, 1.05),
            ..frame
        };
        let (tw, td) = (w * 0.55, 0.55);
        if ctx.claim(space, t.footprint(tw, td)) {
            let m = wood(ctx.rng);
            let fp = t.footprint(tw, td);
            ctx.add("table", space.room, t, Some(fp), 0.45, |b, _| {
                table_shape(b, tw, td, 0.45, m, m)
            });
            let s = space.surfaces.len();
            add_surface(space, t, tw, td, 0.45);
            for class in ["remote", "vase", "book", "cup", "bowl"] {
                if ctx.rng.random_bool(0.4) {
                    add_small(ctx, space, class, Some(s));
                }
            }
        }
    }
    if ctx.rng.random_bool(0.9)
        && let Some((frame, _)) = add_cabinet(ctx, space, "cabinet", 1.4, 0.45, 0.5, None)
    {
        let tv = Frame {
            c: frame.point(0.0, -0.05),
            z: 0.5,
            ..frame
        };
        let tw = ctx.rng.random_range(0.9..1.3f32);
        ctx.add("tv", space.room, tv, None, 1.3, |b, rng| {
            tv_shape(b, tw, tw * 0.58, 0.08, rng)
        });
    }
    if ctx.rng.random_bool(0.5) {
        let seat = fabric(ctx.rng);
        if let Some(frame) = ctx.free_spot(space, 0.6, 0.6, 0.4) {
            let fp = frame.footprint(0.6, 0.6);
            ctx.add("chair", space.room, frame, Some(fp), 0.85, |b, _| {
                b.cube([-0.3, -0.3, 0.05], [0.3, 0.3, 0.42], seat);
                b.cube([-0.3, -0.3, 0.42], [0.3, -0.15, 0.85], seat);
            });
        }
    }
    if ctx.rng.random_bool(0.4) {
        let m = fabric(ctx.rng);
        if let Some(frame) = ctx.free_spot(space, 0.6, 0.5, 0.5) {
            let fp = frame.footprint(0.6, 0.5);
            ctx.add(
                "furniture-other",
                space.room,
                frame,
                Some(fp),
                0.4,
                |b, _| b.cube([-0.3, -0.25, 0.0], [0.3, 0.25, 0.4], m),
            );
        }
    }
    if ctx.rng.random_bool(0.6) {
        shelf_with_books(ctx, space);
    }
    for _ in 0..ctx.rng.random_range(1..3) {
        let scale = ctx.rng.random_range(0.9..1.3);
        add_plant(ctx, space, scale);
    }
}

fn kitchen(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    let sides = [Facing::North, Facing::East, Facing::South, Facing::West];
    let start = ctx.rng.random_range(0..4);
    let stone = Material::new(
        Pattern::Stone,
        hsv(ctx.rng.random(), 0.1, 0.7),
        [0.15; 3],
        ctx.rng.random(),
    );
    let body = paint(ctx.rng, 0.15, 0.85);
    let front = panel(&body, ctx.rng);
    // Up to two counter runs (the first with the oven and sink) on the walls that have room, the
    // longest that fits on each, then the fridge.
    let mut placed_counter = 0;
    for k in 0..4 {
        let side = sides[(start + k) % 4];
        let len = match side {
            Facing::North | Facing::South => space.interior.width(),
            _ => space.interior.depth(),
        };
        if placed_counter >= 2 {
            break;
        }
        let longest = (len - 0.2).min(3.2);
        let Some((cw, frame)) = [longest, 2.4, 1.8, 1.4]
            .into_iter()
            .filter(|&cw| cw >= 1.4 && cw <= longest)
            .find_map(|cw| ctx.wall_spot(space, cw, 0.62, Some(side)).map(|f| (cw, f)))
        else {
            continue;
        };
        placed_counter += 1;
        let fp = frame.footprint(cw, 0.62);
        let oven_at = if placed_counter == 1 {
            Some(ctx.rng.random_range(-cw / 2.0 + 0.35..=cw / 2.0 - 0.35))
        } else {
            None
        };
        ctx.add("counter", space.room, frame, Some(fp), 0.92, |b, _| {
            b.cube([-cw / 2.0, -0.31, 0.88], [cw / 2.0, 0.31, 0.92], stone);
            b.cube([-cw / 2.0, -0.31, 0.0], [cw / 2.0, 0.27, 0.88], body);
            b.cube([-cw / 2.0, 0.27, 0.1], [cw / 2.0, 0.29, 0.86], front);
        });
        let surface = space.surfaces.len();
        add_surface(space, frame, cw, 0.62, 0.92);
        if let Some(x) = oven_at {
            // The oven takes a slot of the counter's front; the sink sits in the top elsewhere.
            let f = Frame {
                c: frame.point(x, 0.0),
                ..frame
            };
            ctx.add("oven", space.room, f, None, 0.92, |b, _| {
                b.cube(
                    [-0.3, 0.28, 0.05],
                    [0.3, 0.32, 0.86],
                    Material::plain([0.2, 0.2, 0.21]),
                );
                b.cube(
                    [-0.24, 0.32, 0.15],
                    [0.24, 0.325, 0.55],
                    Material::plain([0.05, 0.05, 0.06]),
                );
                b.cube([-0.24, 0.32, 0.62], [0.24, 0.34, 0.64], STEEL);
                b.cube(
                    [-0.28, -0.28, 0.92],
                    [0.28, 0.28, 0.93],
                    Material::plain([0.1; 3]),
                );
            });
            let sx = if x > 0.0 { x - 0.9 } else { x + 0.9 };
            if sx.abs() < cw / 2.0 - 0.3 {
                let f = Frame {
                    c: frame.point(sx, 0.0),
                    ..frame
                };
                ctx.add("sink", space.room, f, None, 1.2, |b, _| {
                    b.cube([-0.3, -0.22, 0.92], [0.3, 0.22, 0.935], STEEL);
                    b.cube(
                        [-0.25, -0.18, 0.935],
                        [0.25, 0.18, 0.94],
                        Material::plain([0.35, 0.36, 0.38]),
                    );
                    b.cylinder(0.0, -0.25, 0.92, 0.02, 0.28, STEEL);
                    b.cube([-0.015, -0.25, 1.18], [0.015, -0.08, 1.2], STEEL);
                });
            }
        }
        // Wall cupboards above the counter.
        if ctx.rng.random_bool(0.8) {
            let f = frame;
            ctx.add("cupboard", space.room, f, None, 2.2, |b, _| {
                b.cube([-cw / 2.0, -0.31, 1.5], [cw / 2.0, 0.02, 2.2], body);
                b.cube(
                    [-cw / 2.0 + 0.01, 0.02, 1.51],
                    [cw / 2.0 - 0.01, 0.04, 2.19],
                    front,
                );
            });
        }
        for class in [
            "microwave",
            "toaster",
            "bottle",
            "bowl",
            "cup",
            "knife",
            "potted plant",
        ] {
            if ctx.rng.random_bool(0.45) {
                add_small(ctx, space, class, Some(surface));
            }
        }
    }
    if let Some(frame) = ctx.wall_spot(space, 0.75, 0.7, None) {
        let fp = frame.footprint(0.75, 0.7);
        ctx.add("refrigerator", space.room, frame, Some(fp), 1.85, |b, _| {
            b.cube([-0.37, -0.35, 0.0], [0.37, 0.35, 1.85], APPLIANCE);
            b.cube(
                [-0.36, 0.35, 1.2],
                [0.36, 0.355, 1.21],
                Material::plain([0.3; 3]),
            );
            b.cube([0.28, 0.35, 1.3], [0.31, 0.39, 1.7], STEEL);
            b.cube([0.28, 0.35, 0.5], [0.31, 0.39, 1.1], STEEL);
        });
    }
    if space.interior.area() > 11.0 && ctx.rng.random_bool(0.6) {
        dining_set(ctx, space);
        for class in ["bottle", "cup", "bowl", "vase"] {
            if ctx.rng.random_bool(0.3) {
                add_small(ctx, space, class, None);
            }
        }
    }
}

fn bedroom(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    let w = if space.interior.width().min(space.interior.depth()) > 3.0 {
        1.6
    } else {
        1.0
    };
    if let Some(frame) = ctx.wall_spot(space, w, 2.05, None) {
        let m = wood(ctx.rng);
        let blanket = fabric(ctx.rng);
        let fp = frame.footprint(w, 2.05);
        ctx.add("bed", space.room, frame, Some(fp), 1.05, |b, _| {
            bed_shape(b, w, 2.05, m, blanket)
        });
        if ctx.rng.random_bool(0.35) {
            let f = Frame {
                c: frame.point(0.0, 0.4),
                z: 0.6,
                ..frame
            };
            space.surfaces.push(Surface {
                rect: f.footprint(w * 0.6, 0.5),
                z: 0.6,
                facing: frame.facing,
                taken: Vec::new(),
            });
            let s = space.surfaces.len() - 1;
            add_small(ctx, space, "teddy bear", Some(s));
        }
        // A nightstand beside the head of the bed.
        let n = Frame {
            c: frame.point(w / 2.0 + 0.3, -0.8),
            ..frame
        };
        if ctx.claim(space, n.footprint(0.45, 0.42)) {
            let m = wood(ctx.rng);
            let front = panel(&m, ctx.rng);
            let fp = n.footprint(0.45, 0.42);
            ctx.add("cabinet", space.room, n, Some(fp), 0.55, |b, _| {
                panel_box(b, 0.45, 0.42, 0.0, 0.55, m, front)
            });
            let s = space.surfaces.len();
            add_surface(space, n, 0.45, 0.42, 0.55);
            for class in ["book", "cell phone", "vase", "bottle"] {
                if ctx.rng.random_bool(0.35) {
                    add_small(ctx, space, class, Some(s));
                }
            }
        }
    }
    if ctx.rng.random_bool(0.55) {
        let ww = ctx.rng.random_range(1.0..1.8f32);
        add_cabinet(ctx, space, "cupboard", ww, 0.6, 2.0, None);
    }
    if ctx.rng.random_bool(0.4) {
        desk_set(ctx, space, false);
    }
    if ctx.rng.random_bool(0.35) {
        shelf_with_books(ctx, space);
    }
    if ctx.rng.random_bool(0.4) {
        add_mirror(ctx, space, None, 0.5, 0.8, 1.9);
    }
    if ctx.rng.random_bool(0.4) {
        add_plant(ctx, space, 1.0);
    }
}

fn bathroom(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    if let Some(frame) = ctx.wall_spot(space, 0.45, 0.7, None) {
        let fp = frame.footprint(0.45, 0.7);
        ctx.add("toilet", space.room, frame, Some(fp), 0.8, |b, _| {
            b.cube([-0.2, -0.35, 0.4], [0.2, -0.15, 0.8], CERAMIC);
            b.cylinder(0.0, 0.05, 0.0, 0.15, 0.38, CERAMIC);
            b.cylinder(
                0.0,
                0.05,
                0.38,
                0.19,
                0.04,
                Material::plain([0.9, 0.9, 0.88]),
            );
        });
    }
    if let Some(frame) = ctx.wall_spot(space, 0.7, 0.5, None) {
        let m = paint(ctx.rng, 0.2, 0.8);
        let front = panel(&m, ctx.rng);
        let fp = frame.footprint(0.7, 0.5);
        ctx.add("cabinet", space.room, frame, Some(fp), 0.8, |b, _| {
            panel_box(b, 0.7, 0.5, 0.0, 0.78, m, front)
        });
        ctx.add("sink", space.room, frame, None, 1.0, |b, _| {
            b.cube([-0.28, -0.2, 0.78], [0.28, 0.22, 0.86], CERAMIC);
            b.cube(
                [-0.22, -0.12, 0.86],
                [0.22, 0.16, 0.865],
                Material::plain([0.8, 0.82, 0.85]),
            );
            b.cylinder(0.0, -0.2, 0.86, 0.018, 0.15, STEEL);
        });
        // The sink's rim beside the basin takes the small things.
        let s = space.surfaces.len();
        let rim = Frame {
            c: frame.point(0.0, 0.08),
            ..frame
        };
        add_surface(space, rim, 0.68, 0.27, 0.86);
        let side = frame.facing;
        let w = 0.6;
        // The mirror above the sink, on the same wall.
        if ctx.rng.random_bool(0.9) {
            add_mirror(ctx, space, Some(side), w, 1.1, 1.9);
        }
        for class in ["toothbrush", "hair drier", "bottle"] {
            if ctx.rng.random_bool(0.4) {
                add_small(ctx, space, class, Some(s));
            }
        }
    }
    if ctx.rng.random_bool(0.35) {
        add_cabinet(ctx, space, "cabinet", 0.5, 0.35, 1.5, None);
    }
    if ctx.rng.random_bool(0.2) {
        add_plant(ctx, space, 0.7);
    }
}

fn dining_room(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    if dining_set(ctx, space) {
        for class in [
            "bottle",
            "wine glass",
            "wine glass",
            "cup",
            "bowl",
            "vase",
            "fork",
            "knife",
            "spoon",
        ] {
            if ctx.rng.random_bool(0.45) {
                add_small(ctx, space, class, Some(0));
            }
        }
    }
    if ctx.rng.random_bool(0.7)
        && let Some((_, s)) = add_cabinet(ctx, space, "furniture-other", 1.4, 0.45, 0.85, None)
    {
        for class in ["vase", "bottle", "bowl"] {
            if ctx.rng.random_bool(0.4) {
                add_small(ctx, space, class, Some(s));
            }
        }
    }
    if ctx.rng.random_bool(0.6) {
        add_plant(ctx, space, 1.1);
    }
    if ctx.rng.random_bool(0.25) {
        add_mirror(ctx, space, None, 0.8, 1.1, 1.9);
    }
}

fn hallway(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    if ctx.rng.random_bool(0.6)
        && let Some((_, s)) = add_cabinet(ctx, space, "furniture-other", 1.0, 0.35, 0.8, None)
    {
        for class in ["vase", "book", "potted plant"] {
            if ctx.rng.random_bool(0.45) {
                add_small(ctx, space, class, Some(s));
            }
        }
    }
    if ctx.rng.random_bool(0.5) {
        add_plant(ctx, space, 1.0);
    }
    if ctx.rng.random_bool(0.4) {
        add_mirror(ctx, space, None, 0.6, 0.9, 2.0);
    }
}

fn office(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    desk_set(ctx, space, true);
    shelf_with_books(ctx, space);
    if ctx.rng.random_bool(0.5) {
        shelf_with_books(ctx, space);
    }
    if ctx.rng.random_bool(0.6) {
        add_cabinet(ctx, space, "cabinet", 0.8, 0.45, 0.75, None);
    }
    if ctx.rng.random_bool(0.6) {
        add_plant(ctx, space, 1.0);
    }
}

/// Door frames and open door leaves, one door-stuff instance per doorway.
fn add_doors(ctx: &mut Ctx<impl Rng>, plan: &Plan) {
    let t = WALL_THICKNESS / 2.0 + 0.02;
    for door in &plan.doors {
        // Frame so that local x runs along the wall and local y across it.
        let facing = if door.vertical_wall {
            Facing::East
        } else {
            Facing::North
        };
        let frame = Frame {
            c: door.center,
            facing,
            z: 0.0,
        };
        let hw = door.width / 2.0;
        // The leaf swings into one of the two rooms and stands wide open, flat against the wall
        // beside the hinge jamb, so it never blocks the room.
        let leaf_w = door.width - 0.06;
        let leaf_at = |into: f32, hinge: f32| {
            let (xa, xb) = (hinge * (hw + 0.08), hinge * (hw + 0.08 + leaf_w));
            let (ya, yb) = (into * (t + 0.01), into * (t + 0.05));
            let local = (xa.min(xb), ya.min(yb), xa.max(xb), ya.max(yb));
            let a = frame.point(local.0, local.1);
            let b = frame.point(local.2, local.3);
            (local, Rect::new(a[0], a[1], b[0], b[1]))
        };
        // The first side and hinge (in a random order) where the open leaf stays inside a room.
        let first = (ctx.rng.random_bool(0.5), ctx.rng.random_bool(0.5));
        let leaf = [(false, false), (false, true), (true, false), (true, true)]
            .into_iter()
            .map(|(a, b)| {
                (
                    if a ^ first.0 { 1.0 } else { -1.0 },
                    if b ^ first.1 { 1.0 } else { -1.0 },
                )
            })
            .map(|(into, hinge)| leaf_at(into, hinge))
            .find(|(_, fp)| plan.rooms.iter().any(|r| fp.inside(&r.interior())));
        let (leaf, leaf_fp) = match leaf {
            Some((l, fp)) => (Some(l), Some(fp)),
            None => (None, None),
        };
        let room = plan.room_at(door.center).unwrap_or(0);
        let paint = paint(ctx.rng, 0.08, 0.9);
        let leaf_m = if ctx.rng.random_bool(0.5) {
            wood(ctx.rng)
        } else {
            Material::new(Pattern::Panel, paint.color, [0.7, 0.65, 0.4], 0)
        };
        ctx.add("door-stuff", room, frame, leaf_fp, DOOR_HEIGHT, |b, _| {
            // Jambs and head of the casing.
            b.cube([-hw - 0.07, -t, 0.0], [-hw, t, DOOR_HEIGHT + 0.07], paint);
            b.cube([hw, -t, 0.0], [hw + 0.07, t, DOOR_HEIGHT + 0.07], paint);
            b.cube(
                [-hw - 0.07, -t, DOOR_HEIGHT],
                [hw + 0.07, t, DOOR_HEIGHT + 0.07],
                paint,
            );
            if let Some(leaf) = leaf {
                b.cube(
                    [leaf.0, leaf.1, 0.01],
                    [leaf.2, leaf.3, DOOR_HEIGHT - 0.02],
                    leaf_m,
                );
            }
        });
    }
}

/// The sides of `interior` (by the facing of an object standing against them) and the doorway
/// intervals along each.
fn door_gaps(plan: &Plan, interior: &Rect) -> Vec<(Facing, f32, f32)> {
    let mut gaps = Vec::new();
    for d in &plan.doors {
        let g = d.gap().inflate(0.12);
        let (lo, hi) = if d.vertical_wall {
            (g.y0, g.y1)
        } else {
            (g.x0, g.x1)
        };
        let near = |a: f32, b: f32| (a - b).abs() < WALL_THICKNESS;
        if d.vertical_wall {
            if near(d.center[0], interior.x0) && interior.y0 < hi && lo < interior.y1 {
                gaps.push((Facing::East, lo, hi));
            }
            if near(d.center[0], interior.x1) && interior.y0 < hi && lo < interior.y1 {
                gaps.push((Facing::West, lo, hi));
            }
        } else {
            if near(d.center[1], interior.y0) && interior.x0 < hi && lo < interior.x1 {
                gaps.push((Facing::North, lo, hi));
            }
            if near(d.center[1], interior.y1) && interior.x0 < hi && lo < interior.x1 {
                gaps.push((Facing::South, lo, hi));
            }
        }
    }
    gaps
}

fn room_materials(rng: &mut impl Rng, kind: RoomKind) -> (Material, Material) {
    let h = rng.random::<f32>();
    let wall = match rng.random_range(0..3) {
        0 => Material::plain(hsv(
            h,
            rng.random_range(0.05..0.3),
            rng.random_range(0.75..0.95),
        )),
        1 => Material::new(
            Pattern::Stripes,
            hsv(h, 0.15, 0.9),
            hsv(h + 0.05, 0.35, 0.75),
            rng.random(),
        ),
        _ => Material::new(
            Pattern::Dots,
            hsv(h, 0.12, 0.92),
            hsv(h + 0.5, 0.3, 0.7),
            rng.random(),
        ),
    };
    let floor = match kind {
        RoomKind::Kitchen | RoomKind::Bathroom => Material::new(
            Pattern::Tile,
            hsv(rng.random(), 0.12, rng.random_range(0.6..0.9)),
            [0.4; 3],
            rng.random(),
        ),
        RoomKind::Bedroom | RoomKind::Office if rng.random_bool(0.5) => Material::new(
            Pattern::Carpet,
            hsv(rng.random(), 0.3, 0.55),
            [0.0; 3],
            rng.random(),
        ),
        _ => {
            let w = wood(rng);
            Material {
                pattern: Pattern::Planks,
                ..w
            }
        }
    };
    (wall, floor)
}

/// Furnishes every room of `plan`.
pub fn furnish(rng: &mut impl Rng, plan: &Plan) -> Furnished {
    let mut ctx = Ctx {
        rng,
        out: Furnished {
            prims: Vec::new(),
            objects: Vec::new(),
            obstacles: plan
                .walls
                .iter()
                .filter(|w| w.z0 == 0.0)
                .map(|w| w.rect)
                .collect(),
            wall_materials: Vec::new(),
            floor_materials: Vec::new(),
        },
    };
    for room in &plan.rooms {
        let (w, f) = room_materials(ctx.rng, room.kind);
        ctx.out.wall_materials.push(w);
        ctx.out.floor_materials.push(f);
    }
    // Walls are structure (instance 0), painted per room side.
    for wall in &plan.walls {
        ctx.out.prims.push(Prim {
            shape: Shape::Box {
                min: [wall.rect.x0, wall.rect.y0, wall.z0],
                max: [wall.rect.x1, wall.rect.y1, wall.z1],
            },
            material: Material::new(Pattern::RoomWall, [1.0; 3], [1.0; 3], 0),
            instance: 0,
        });
    }
    add_doors(&mut ctx, plan);
    for (i, room) in plan.rooms.iter().enumerate() {
        let interior = room.interior();
        let mut space = RoomSpace {
            room: i,
            interior,
            taken: Vec::new(),
            keepout: plan.doors.iter().map(|d| d.clearance(1.0)).collect(),
            decals: Vec::new(),
            gaps: door_gaps(plan, &interior),
            surfaces: Vec::new(),
        };
        // Windows first, on the outside walls.
        let window_p = match room.kind {
            RoomKind::Bathroom => 0.5,
            RoomKind::Hallway => 0.3,
            _ => 0.9,
        };
        for side in [Facing::North, Facing::East, Facing::South, Facing::West] {
            let (vertical, c) = match side {
                Facing::North => (false, room.rect.y0),
                Facing::South => (false, room.rect.y1),
                Facing::East => (true, room.rect.x0),
                Facing::West => (true, room.rect.x1),
            };
            if plan.is_exterior(vertical, c) && ctx.rng.random_bool(window_p) {
                let n = if ctx.rng.random_bool(0.3) { 2 } else { 1 };
                for _ in 0..n {
                    let w = ctx.rng.random_range(0.7..1.4f32);
                    let z0 = ctx.rng.random_range(0.8..1.0f32);
                    let z1 = (z0 + ctx.rng.random_range(1.0..1.3f32)).min(WALL_HEIGHT - 0.25);
                    add_window(&mut ctx, &mut space, side, w, z0, z1);
                }
            }
        }
        match room.kind {
            RoomKind::LivingRoom => living_room(&mut ctx, &mut space),
            RoomKind::Kitchen => kitchen(&mut ctx, &mut space),
            RoomKind::Bedroom => bedroom(&mut ctx, &mut space),
            RoomKind::Bathroom => bathroom(&mut ctx, &mut space),
            RoomKind::DiningRoom => dining_room(&mut ctx, &mut space),
            RoomKind::Hallway => hallway(&mut ctx, &mut space),
            RoomKind::Office => office(&mut ctx, &mut space),
        }
        let clock_p = if room.kind == RoomKind::Bathroom {
            0.1
        } else {
            0.45
        };
        if ctx.rng.random_bool(clock_p) {
            add_clock(&mut ctx, &mut space);
        }
        let pictures = match room.kind {
            RoomKind::Bathroom | RoomKind::Kitchen => ctx.rng.random_range(0..2),
            _ => ctx.rng.random_range(1..4),
        };
        for _ in 0..pictures {
            add_picture(&mut ctx, &mut space);
        }
    }
    ctx.out
}

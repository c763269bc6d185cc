//! Placement: an object's frame and the builder of its primitives in that frame, the free floor,
//! walls and surfaces of a room being furnished, and the search for a spot against a wall, free on
//! the floor, on a wall (flat things) or on a surface (small objects).

use rand::Rng;

use super::{Furnished, Object};
use crate::world::plan::Rect;
use crate::world::scene::{Prim, Shape};
use crate::world::texture::Material;

/// Which way an object's front faces.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Facing {
    North,
    East,
    South,
    West,
}

impl Facing {
    /// The four sides, in the order a random side is drawn from.
    pub(super) const ALL: [Facing; 4] = [Facing::North, Facing::East, Facing::South, Facing::West];
}

/// An object's frame: local x to the right, local y forward (out of its front), z up.
#[derive(Clone, Copy, Debug)]
pub(super) struct Frame {
    pub(super) c: [f32; 2],
    pub(super) facing: Facing,
    pub(super) z: f32,
}

impl Frame {
    pub(super) fn point(&self, lx: f32, ly: f32) -> [f32; 2] {
        let [cx, cy] = self.c;
        match self.facing {
            Facing::North => [cx + lx, cy + ly],
            Facing::South => [cx - lx, cy - ly],
            Facing::East => [cx + ly, cy - lx],
            Facing::West => [cx - ly, cy + lx],
        }
    }

    /// The world footprint of the local rectangle `[-w/2, w/2] x [-d/2, d/2]`.
    pub(super) fn footprint(&self, w: f32, d: f32) -> Rect {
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
pub(super) struct Builder<'a> {
    pub(super) prims: &'a mut Vec<Prim>,
    pub(super) frame: Frame,
    pub(super) instance: u32,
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
    pub(super) fn cube(&mut self, lo: [f32; 3], hi: [f32; 3], m: Material) {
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
    pub(super) fn cylinder(
        &mut self,
        x: f32,
        y: f32,
        z0: f32,
        radius: f32,
        height: f32,
        m: Material,
    ) {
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
    pub(super) fn disc(&mut self, x: f32, y0: f32, z: f32, radius: f32, length: f32, m: Material) {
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

    pub(super) fn ellipsoid(&mut self, c: [f32; 3], radii: [f32; 3], m: Material) {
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
pub(super) struct Surface {
    pub(super) rect: Rect,
    pub(super) z: f32,
    pub(super) facing: Facing,
    pub(super) taken: Vec<Rect>,
}

/// The free space of one room while it is being furnished.
pub(super) struct RoomSpace {
    pub(super) room: usize,
    pub(super) interior: Rect,
    pub(super) taken: Vec<Rect>,
    pub(super) keepout: Vec<Rect>,
    /// Wall intervals already used by decals: (side, lo, hi, z0, z1).
    pub(super) decals: Vec<(Facing, f32, f32, f32, f32)>,
    /// Doorway intervals along each wall side: (side, lo, hi).
    pub(super) gaps: Vec<(Facing, f32, f32)>,
    pub(super) surfaces: Vec<Surface>,
}

pub(super) struct Ctx<'a, R: Rng> {
    pub(super) rng: &'a mut R,
    pub(super) out: Furnished,
}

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
            storey: 0,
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
    pub(super) fn add(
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

    /// `side`, or a random side when it is `None`; the random side is drawn either way.
    fn side_or_random(&mut self, side: Option<Facing>) -> Facing {
        let random = Facing::ALL[self.rng.random_range(0..4)];
        side.unwrap_or(random)
    }

    /// A spot of `w` x `d` with its back against a wall (a random side, or `side`).
    pub(super) fn wall_spot(
        &mut self,
        space: &mut RoomSpace,
        w: f32,
        d: f32,
        side: Option<Facing>,
    ) -> Option<Frame> {
        let r = space.interior;
        for _ in 0..60 {
            let facing = self.side_or_random(side);
            let (len, lo) = wall_extent(&r, facing);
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
    pub(super) fn free_spot(
        &mut self,
        space: &mut RoomSpace,
        w: f32,
        d: f32,
        margin: f32,
    ) -> Option<Frame> {
        let r = space.interior.inflate(-margin);
        for _ in 0..60 {
            let facing = Facing::ALL[self.rng.random_range(0..4)];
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

    pub(super) fn claim(&mut self, space: &mut RoomSpace, f: Rect) -> bool {
        let ok = f.inside(&space.interior)
            && !space.taken.iter().any(|t| t.overlaps(&f))
            && !space.keepout.iter().any(|k| k.overlaps(&f));
        if ok {
            space.taken.push(f);
        }
        ok
    }

    /// A spot on a wall for a flat thing `w` wide from height `z0` to `z1`.
    pub(super) fn decal_spot(
        &mut self,
        space: &mut RoomSpace,
        w: f32,
        z0: f32,
        z1: f32,
        side: Option<Facing>,
    ) -> Option<Frame> {
        let r = space.interior;
        for _ in 0..40 {
            let facing = self.side_or_random(side);
            let (len, lo) = wall_extent(&r, facing);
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
    pub(super) fn surface_spot(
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

/// The length and start of the wall of `r` behind an object facing `facing`: the wall behind an
/// object facing north is the south wall (along x from `r.x0`), and so on.
pub(super) fn wall_extent(r: &Rect, facing: Facing) -> (f32, f32) {
    match facing {
        Facing::North | Facing::South => (r.width(), r.x0),
        Facing::East | Facing::West => (r.depth(), r.y0),
    }
}

/// Records the top of an object (`w` x `d` at height `z` in `frame`) as a surface for small objects.
pub(super) fn add_surface(space: &mut RoomSpace, frame: Frame, w: f32, d: f32, z: f32) {
    space.surfaces.push(Surface {
        rect: frame.footprint(w, d),
        z: frame.z + z,
        facing: frame.facing,
        taken: Vec::new(),
    });
}

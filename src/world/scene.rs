//! The renderable scene: axis-aligned boxes, axis-aligned cylinders and ellipsoids, each with a
//! material and an instance id, indexed by a uniform 2D grid over the floor plan and traversed with a
//! 2D DDA, so a ray tests only the few primitives of the cells it crosses.

use super::texture::Material;

/// A 3-vector of f32.
pub type V3 = [f32; 3];

#[inline]
pub fn add(a: V3, b: V3) -> V3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}
#[inline]
pub fn sub(a: V3, b: V3) -> V3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
#[inline]
pub fn scale(a: V3, s: f32) -> V3 {
    [a[0] * s, a[1] * s, a[2] * s]
}
#[inline]
pub fn dot(a: V3, b: V3) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline]
pub fn normalize(a: V3) -> V3 {
    scale(a, 1.0 / dot(a, a).sqrt())
}

/// A primitive's geometry.
#[derive(Clone, Copy, Debug)]
pub enum Shape {
    /// An axis-aligned box.
    Box { min: V3, max: V3 },
    /// A cylinder along axis `axis` (0 = x, 1 = y, 2 = z) from `base` for `length`.
    Cylinder {
        axis: usize,
        base: V3,
        radius: f32,
        length: f32,
    },
    /// An axis-aligned ellipsoid.
    Ellipsoid { center: V3, radii: V3 },
}

impl Shape {
    /// The shape's bounding box.
    pub fn bounds(&self) -> (V3, V3) {
        match *self {
            Shape::Box { min, max } => (min, max),
            Shape::Cylinder {
                axis,
                base,
                radius,
                length,
            } => {
                let mut min = sub(base, [radius; 3]);
                let mut max = add(base, [radius; 3]);
                min[axis] = base[axis];
                max[axis] = base[axis] + length;
                (min, max)
            }
            Shape::Ellipsoid { center, radii } => (sub(center, radii), add(center, radii)),
        }
    }
}

/// A shape with its material and the object instance it belongs to (0: structure, no object).
#[derive(Clone, Copy, Debug)]
pub struct Prim {
    pub shape: Shape,
    pub material: Material,
    pub instance: u32,
}

/// The nearest intersection of a ray.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Ray parameter (metres, the direction being unit length).
    pub t: f32,
    /// Unit outward normal.
    pub normal: V3,
    /// Surface coordinates in `[0, 1]` across the face that was hit.
    pub uv: [f32; 2],
    /// The face's extent in metres along u and v.
    pub size: [f32; 2],
    /// Index of the primitive in the scene.
    pub prim: usize,
}

const EPS: f32 = 1e-4;

fn intersect_box(o: V3, inv: V3, min: V3, max: V3, t_max: f32) -> Option<(f32, usize, bool)> {
    let mut t0 = EPS;
    let mut t1 = t_max;
    let mut axis = 0;
    let mut negative = false;
    for a in 0..3 {
        let mut ta = (min[a] - o[a]) * inv[a];
        let mut tb = (max[a] - o[a]) * inv[a];
        let mut neg = true;
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
            neg = false;
        }
        if ta > t0 {
            t0 = ta;
            axis = a;
            negative = neg;
        }
        t1 = t1.min(tb);
        if t0 > t1 {
            return None;
        }
    }
    // A ray starting inside the box sees nothing of it (cameras never start inside furniture).
    if t0 <= EPS {
        return None;
    }
    Some((t0, axis, negative))
}

fn box_hit(p: V3, min: V3, max: V3, axis: usize, negative: bool) -> (V3, [f32; 2], [f32; 2]) {
    let mut normal = [0.0; 3];
    normal[axis] = if negative { -1.0 } else { 1.0 };
    // The face's two other axes; vertical faces use the horizontal axis as u and z as v.
    let (ua, va) = match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let ext = |a: usize| (max[a] - min[a]).max(1e-6);
    let mut u = (p[ua] - min[ua]) / ext(ua);
    // Mirror u so textures read left to right when facing the surface.
    if (axis == 0 && !negative) || (axis == 1 && negative) {
        u = 1.0 - u;
    }
    let v = (p[va] - min[va]) / ext(va);
    (normal, [u, v], [ext(ua), ext(va)])
}

fn intersect_cylinder(
    o: V3,
    d: V3,
    axis: usize,
    base: V3,
    radius: f32,
    length: f32,
    t_max: f32,
) -> Option<(f32, V3, [f32; 2], [f32; 2])> {
    // Work in coordinates where the axis is the third one.
    let (a0, a1) = match axis {
        0 => (1, 2),
        1 => (0, 2),
        _ => (0, 1),
    };
    let ox = o[a0] - base[a0];
    let oy = o[a1] - base[a1];
    let oz = o[axis] - base[axis];
    let (dx, dy, dz) = (d[a0], d[a1], d[axis]);
    let mut best: Option<(f32, V3, [f32; 2], [f32; 2])> = None;
    let a = dx * dx + dy * dy;
    if a > 1e-12 {
        let b = ox * dx + oy * dy;
        let c = ox * ox + oy * oy - radius * radius;
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = (-b - disc.sqrt()) / a;
            if t > EPS && t < t_max {
                let z = oz + t * dz;
                if (0.0..=length).contains(&z) {
                    let px = ox + t * dx;
                    let py = oy + t * dy;
                    let mut n = [0.0; 3];
                    n[a0] = px / radius;
                    n[a1] = py / radius;
                    let angle = py.atan2(px) / std::f32::consts::TAU + 0.5;
                    let circumference = std::f32::consts::TAU * radius;
                    best = Some((t, n, [angle, z / length], [circumference, length]));
                }
            }
        }
    }
    if dz.abs() > 1e-12 {
        for (cap, sign) in [(0.0, -1.0), (length, 1.0)] {
            let t = (cap - oz) / dz;
            if t > EPS && t < best.map_or(t_max, |b| b.0) {
                let px = ox + t * dx;
                let py = oy + t * dy;
                if px * px + py * py <= radius * radius {
                    let mut n = [0.0; 3];
                    n[axis] = sign;
                    let uv = [0.5 + px / (2.0 * radius), 0.5 + py / (2.0 * radius)];
                    best = Some((t, n, uv, [2.0 * radius, 2.0 * radius]));
                }
            }
        }
    }
    best
}

fn intersect_ellipsoid(
    o: V3,
    d: V3,
    center: V3,
    radii: V3,
    t_max: f32,
) -> Option<(f32, V3, [f32; 2], [f32; 2])> {
    let oc = [
        (o[0] - center[0]) / radii[0],
        (o[1] - center[1]) / radii[1],
        (o[2] - center[2]) / radii[2],
    ];
    let ds = [d[0] / radii[0], d[1] / radii[1], d[2] / radii[2]];
    let a = dot(ds, ds);
    let b = dot(oc, ds);
    let c = dot(oc, oc) - 1.0;
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = (-b - disc.sqrt()) / a;
    if t <= EPS || t >= t_max {
        return None;
    }
    let q = add(oc, scale(ds, t));
    let n = normalize([q[0] / radii[0], q[1] / radii[1], q[2] / radii[2]]);
    let u = q[1].atan2(q[0]) / std::f32::consts::TAU + 0.5;
    let v = 0.5 + q[2].clamp(-1.0, 1.0).asin() / std::f32::consts::PI;
    let size = [
        std::f32::consts::TAU * radii[0].max(radii[1]),
        2.0 * radii[2],
    ];
    Some((t, n, [u, v], size))
}

impl Prim {
    /// The ray's intersection with this primitive nearer than `t_max`, if any.
    pub fn intersect(
        &self,
        o: V3,
        d: V3,
        inv: V3,
        t_max: f32,
    ) -> Option<(f32, V3, [f32; 2], [f32; 2])> {
        match self.shape {
            Shape::Box { min, max } => {
                let (t, axis, negative) = intersect_box(o, inv, min, max, t_max)?;
                let p = add(o, scale(d, t));
                let (n, uv, size) = box_hit(p, min, max, axis, negative);
                Some((t, n, uv, size))
            }
            Shape::Cylinder {
                axis,
                base,
                radius,
                length,
            } => intersect_cylinder(o, d, axis, base, radius, length, t_max),
            Shape::Ellipsoid { center, radii } => intersect_ellipsoid(o, d, center, radii, t_max),
        }
    }
}

/// Primitives indexed by a uniform grid of square cells over the xy plane.
pub struct Scene {
    pub prims: Vec<Prim>,
    origin: [f32; 2],
    cell: f32,
    dims: [usize; 2],
    /// Cell `i` holds `indices[offsets[i]..offsets[i + 1]]`.
    offsets: Vec<u32>,
    indices: Vec<u32>,
    /// Floor height and ceiling height (planes bounding every ray).
    pub floor_z: f32,
    pub ceiling_z: f32,
}

/// What a ray hit: a primitive, the floor, the ceiling, or nothing.
#[derive(Clone, Copy, Debug)]
pub enum Surface {
    Prim(Hit),
    Floor { t: f32 },
    Ceiling { t: f32 },
    Nothing,
}

impl Surface {
    /// The same surface seen along a ray that had already travelled `t` before this one began.
    pub fn later_by(self, t: f32) -> Self {
        match self {
            Surface::Prim(mut hit) => {
                hit.t += t;
                Surface::Prim(hit)
            }
            Surface::Floor { t: s } => Surface::Floor { t: s + t },
            Surface::Ceiling { t: s } => Surface::Ceiling { t: s + t },
            Surface::Nothing => Surface::Nothing,
        }
    }
}

impl Scene {
    /// Indexes `prims` with cells of `cell` metres.
    pub fn new(prims: Vec<Prim>, cell: f32, floor_z: f32, ceiling_z: f32) -> Self {
        let mut lo = [f32::MAX; 2];
        let mut hi = [f32::MIN; 2];
        for p in &prims {
            let (min, max) = p.shape.bounds();
            for a in 0..2 {
                lo[a] = lo[a].min(min[a]);
                hi[a] = hi[a].max(max[a]);
            }
        }
        if prims.is_empty() {
            lo = [0.0; 2];
            hi = [cell; 2];
        }
        let origin = [lo[0] - cell, lo[1] - cell];
        let dims = [
            ((hi[0] - origin[0]) / cell).ceil() as usize + 1,
            ((hi[1] - origin[1]) / cell).ceil() as usize + 1,
        ];
        let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); dims[0] * dims[1]];
        for (i, p) in prims.iter().enumerate() {
            let (min, max) = p.shape.bounds();
            let c0 = ((min[0] - origin[0]) / cell).floor().max(0.0) as usize;
            let c1 = (((max[0] - origin[0]) / cell).floor() as usize).min(dims[0] - 1);
            let r0 = ((min[1] - origin[1]) / cell).floor().max(0.0) as usize;
            let r1 = (((max[1] - origin[1]) / cell).floor() as usize).min(dims[1] - 1);
            for r in r0..=r1 {
                for c in c0..=c1 {
                    buckets[r * dims[0] + c].push(i as u32);
                }
            }
        }
        let mut offsets = Vec::with_capacity(buckets.len() + 1);
        let mut indices = Vec::new();
        offsets.push(0);
        for b in &buckets {
            indices.extend_from_slice(b);
            offsets.push(indices.len() as u32);
        }
        Self {
            prims,
            origin,
            cell,
            dims,
            offsets,
            indices,
            floor_z,
            ceiling_z,
        }
    }

    /// The nearest surface along the ray from `o` in unit direction `d`.
    pub fn trace(&self, o: V3, d: V3) -> Surface {
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        // The floor and ceiling planes bound the search.
        let mut plane = Surface::Nothing;
        let mut t_plane = f32::INFINITY;
        if d[2] < -1e-9 {
            t_plane = (self.floor_z - o[2]) / d[2];
            plane = Surface::Floor { t: t_plane };
        } else if d[2] > 1e-9 {
            t_plane = (self.ceiling_z - o[2]) / d[2];
            plane = Surface::Ceiling { t: t_plane };
        }
        let mut best: Option<Hit> = None;
        let mut t_best = t_plane;

        // 2D DDA over the grid.
        let gx = (o[0] - self.origin[0]) / self.cell;
        let gy = (o[1] - self.origin[1]) / self.cell;
        let mut cx = gx.floor() as isize;
        let mut cy = gy.floor() as isize;
        let step_x: isize = if d[0] > 0.0 { 1 } else { -1 };
        let step_y: isize = if d[1] > 0.0 { 1 } else { -1 };
        let dt_x = (self.cell * inv[0]).abs();
        let dt_y = (self.cell * inv[1]).abs();
        let next = |g: f32, c: isize, dir: f32, inv: f32| {
            if dir > 0.0 {
                ((c as f32 + 1.0) - g) * self.cell * inv
            } else if dir < 0.0 {
                (c as f32 - g) * self.cell * inv
            } else {
                f32::INFINITY
            }
        };
        let mut t_x = next(gx, cx, d[0], inv[0]);
        let mut t_y = next(gy, cy, d[1], inv[1]);
        let (w, h) = (self.dims[0] as isize, self.dims[1] as isize);
        loop {
            if cx < 0 || cy < 0 || cx >= w || cy >= h {
                break;
            }
            let t_exit = t_x.min(t_y);
            let cell = (cy * w + cx) as usize;
            let range = self.offsets[cell] as usize..self.offsets[cell + 1] as usize;
            for &pi in &self.indices[range] {
                let prim = &self.prims[pi as usize];
                if let Some((t, normal, uv, size)) = prim.intersect(o, d, inv, t_best) {
                    t_best = t;
                    best = Some(Hit {
                        t,
                        normal,
                        uv,
                        size,
                        prim: pi as usize,
                    });
                }
            }
            if t_best <= t_exit {
                break;
            }
            if t_x < t_y {
                cx += step_x;
                t_x += dt_x;
            } else {
                cy += step_y;
                t_y += dt_y;
            }
        }
        match best {
            Some(hit) => Surface::Prim(hit),
            None => plane,
        }
    }

    /// True when the straight segment from `a` to `b` hits a primitive accepted by `blocks`.
    pub fn segment_blocked(&self, a: V3, b: V3, blocks: impl Fn(&Prim) -> bool) -> bool {
        let delta = sub(b, a);
        let len = dot(delta, delta).sqrt();
        if len < 1e-6 {
            return false;
        }
        let d = scale(delta, 1.0 / len);
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        self.prims
            .iter()
            .any(|p| blocks(p) && p.intersect(a, d, inv, len).is_some())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::texture::Material;
    use rand::{Rng, SeedableRng};

    fn prim(shape: Shape) -> Prim {
        Prim {
            shape,
            material: Material::plain([1.0; 3]),
            instance: 1,
        }
    }

    #[test]
    fn box_hit_distance_and_normal() {
        // A unit box from x = 2 to 3 seen from the origin along +x: t = 2, normal -x.
        let p = prim(Shape::Box {
            min: [2.0, -0.5, -0.5],
            max: [3.0, 0.5, 0.5],
        });
        let d = [1.0, 0.0, 0.0];
        let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        let (t, n, uv, size) = p.intersect([0.0; 3], d, inv, 100.0).unwrap();
        assert!((t - 2.0).abs() < 1e-6);
        assert_eq!(n, [-1.0, 0.0, 0.0]);
        // The face's centre, a 1 x 1 face.
        assert!((uv[0] - 0.5).abs() < 1e-6 && (uv[1] - 0.5).abs() < 1e-6);
        assert_eq!(size, [1.0, 1.0]);
        // Beyond t_max: no hit.
        assert!(p.intersect([0.0; 3], d, inv, 1.5).is_none());
    }

    #[test]
    fn cylinder_and_ellipsoid_hits() {
        // Vertical cylinder of radius 1 centred at (5, 0): hit at x = 4.
        let c = prim(Shape::Cylinder {
            axis: 2,
            base: [5.0, 0.0, -1.0],
            radius: 1.0,
            length: 2.0,
        });
        let d = [1.0, 0.0, 0.0];
        let inv = [1.0, f32::INFINITY, f32::INFINITY];
        let (t, n, _, _) = c.intersect([0.0; 3], d, inv, 100.0).unwrap();
        assert!((t - 4.0).abs() < 1e-5, "t = {t}");
        assert!((n[0] + 1.0).abs() < 1e-5);
        // From above onto the top cap at z = 1, from z = 3: t = 2, normal +z.
        let down = [0.0, 0.0, -1.0];
        let (t, n, _, _) = c
            .intersect(
                [5.0, 0.0, 3.0],
                down,
                [f32::INFINITY, f32::INFINITY, -1.0],
                100.0,
            )
            .unwrap();
        assert!((t - 2.0).abs() < 1e-5 && n == [0.0, 0.0, 1.0]);
        // Ellipsoid with radii (2, 1, 1) at (10, 0, 0): hit at x = 8.
        let e = prim(Shape::Ellipsoid {
            center: [10.0, 0.0, 0.0],
            radii: [2.0, 1.0, 1.0],
        });
        let (t, _, _, _) = e.intersect([0.0; 3], d, inv, 100.0).unwrap();
        assert!((t - 8.0).abs() < 1e-4, "t = {t}");
    }

    #[test]
    fn grid_traversal_matches_brute_force() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut prims = Vec::new();
        for i in 0..120 {
            let c = [
                rng.random_range(0.0..8.0f32),
                rng.random_range(0.0..6.0f32),
                rng.random_range(0.2..2.4f32),
            ];
            let s = [
                rng.random_range(0.05..0.8f32),
                rng.random_range(0.05..0.8f32),
                rng.random_range(0.05..0.8f32),
            ];
            let shape = match i % 3 {
                0 => Shape::Box {
                    min: sub(c, s),
                    max: add(c, s),
                },
                1 => Shape::Cylinder {
                    axis: i % 2 * 2,
                    base: c,
                    radius: s[0],
                    length: s[1] * 2.0,
                },
                _ => Shape::Ellipsoid {
                    center: c,
                    radii: s,
                },
            };
            prims.push(Prim {
                shape,
                material: Material::plain([1.0; 3]),
                instance: i as u32 + 1,
            });
        }
        let scene = Scene::new(prims.clone(), 0.5, 0.0, 2.6);
        for _ in 0..3000 {
            let o = [
                rng.random_range(0.0..8.0f32),
                rng.random_range(0.0..6.0f32),
                rng.random_range(0.1..2.5f32),
            ];
            let d = normalize([
                rng.random_range(-1.0..1.0f32),
                rng.random_range(-1.0..1.0f32),
                rng.random_range(-0.5..0.5f32),
            ]);
            let inv = [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
            let brute = prims
                .iter()
                .enumerate()
                .filter_map(|(i, p)| p.intersect(o, d, inv, f32::INFINITY).map(|h| (h.0, i)))
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let t_plane = if d[2] < 0.0 {
                (0.0 - o[2]) / d[2]
            } else {
                (2.6 - o[2]) / d[2]
            };
            match scene.trace(o, d) {
                Surface::Prim(hit) => {
                    let (t, _) = brute.expect("brute force finds the hit too");
                    assert!((hit.t - t).abs() < 1e-4, "grid {} vs brute {}", hit.t, t);
                }
                Surface::Floor { t } | Surface::Ceiling { t } => {
                    assert!((t - t_plane).abs() < 1e-4);
                    assert!(brute.is_none_or(|(bt, _)| bt >= t_plane - 1e-4));
                }
                Surface::Nothing => panic!("the planes bound every ray that is not horizontal"),
            }
        }
    }
}

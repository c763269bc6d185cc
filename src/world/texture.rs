//! Procedural materials: wood, tile, carpet, fabric, wallpapers, pictures, screens, books, windows,
//! blinds, clock faces and mirrors, each a pure function of the surface coordinates and a seed, so
//! renders are deterministic and similar places look similar.

/// An RGB colour in `[0, 1]`.
pub type Rgb = [f32; 3];

/// The pattern a material paints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pattern {
    Plain,
    Wood,
    Planks,
    Tile,
    Carpet,
    Fabric,
    Stripes,
    Dots,
    Picture,
    Metal,
    Screen,
    Leaves,
    Books,
    Window,
    Blind,
    ClockFace,
    Mirror,
    Panel,
    Stone,
    /// Walls: painted with the material of the room on the side that was hit.
    RoomWall,
}

/// A surface material.
#[derive(Clone, Copy, Debug)]
pub struct Material {
    pub pattern: Pattern,
    pub color: Rgb,
    pub accent: Rgb,
    pub seed: u32,
}

impl Material {
    pub const fn new(pattern: Pattern, color: Rgb, accent: Rgb, seed: u32) -> Self {
        Self {
            pattern,
            color,
            accent,
            seed,
        }
    }

    pub const fn plain(color: Rgb) -> Self {
        Self::new(Pattern::Plain, color, color, 0)
    }
}

/// A 32-bit integer hash (after the "lowbias32" finaliser).
#[inline]
pub fn hash(mut x: u32) -> u32 {
    x ^= x >> 16;
    x = x.wrapping_mul(0x7feb_352d);
    x ^= x >> 15;
    x = x.wrapping_mul(0x846c_a68b);
    x ^= x >> 16;
    x
}

#[inline]
fn hash3(a: i32, b: i32, seed: u32) -> u32 {
    hash((a as u32).wrapping_mul(0x9e37_79b1) ^ hash((b as u32) ^ hash(seed)))
}

/// A uniform value in `[0, 1)` for a lattice point.
#[inline]
pub fn rand01(a: i32, b: i32, seed: u32) -> f32 {
    (hash3(a, b, seed) >> 8) as f32 / (1u32 << 24) as f32
}

/// Smooth value noise in `[0, 1]`.
pub fn noise(x: f32, y: f32, seed: u32) -> f32 {
    let xi = x.floor();
    let yi = y.floor();
    let (fx, fy) = (x - xi, y - yi);
    let (ix, iy) = (xi as i32, yi as i32);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let a = rand01(ix, iy, seed);
    let b = rand01(ix + 1, iy, seed);
    let c = rand01(ix, iy + 1, seed);
    let d = rand01(ix + 1, iy + 1, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

/// Three octaves of value noise, in `[0, 1]`.
pub fn fbm(x: f32, y: f32, seed: u32) -> f32 {
    (noise(x, y, seed) * 0.57
        + noise(x * 2.03, y * 2.03, seed ^ 1) * 0.29
        + noise(x * 4.1, y * 4.1, seed ^ 2) * 0.14)
        .clamp(0.0, 1.0)
}

#[inline]
fn mix(a: Rgb, b: Rgb, t: f32) -> Rgb {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

#[inline]
fn shade(c: Rgb, s: f32) -> Rgb {
    [c[0] * s, c[1] * s, c[2] * s]
}

/// A colour from a hue in `[0, 1)`, saturation and value.
pub fn hsv(h: f32, s: f32, v: f32) -> Rgb {
    let h6 = (h.rem_euclid(1.0)) * 6.0;
    let i = h6.floor();
    let f = h6 - i;
    let p = v * (1.0 - s);
    let q = v * (1.0 - s * f);
    let t = v * (1.0 - s * (1.0 - f));
    match i as i32 {
        0 => [v, t, p],
        1 => [q, v, p],
        2 => [p, v, t],
        3 => [p, q, v],
        4 => [t, p, v],
        _ => [v, p, q],
    }
}

fn seeded_color(seed: u32, k: u32, sat: f32, val: f32) -> Rgb {
    let h = rand01(seed as i32, k as i32, 77);
    let s = sat * (0.6 + 0.4 * rand01(seed as i32, k as i32, 78));
    let v = val * (0.7 + 0.3 * rand01(seed as i32, k as i32, 79));
    hsv(h, s, v)
}

/// A framed picture: one of several procedural motifs chosen by the seed.
fn picture(u: f32, v: f32, seed: u32) -> Rgb {
    let frame = 0.06;
    if u < frame || u > 1.0 - frame || v < frame || v > 1.0 - frame {
        return [0.25, 0.16, 0.09];
    }
    let (x, y) = (
        (u - frame) / (1.0 - 2.0 * frame),
        (v - frame) / (1.0 - 2.0 * frame),
    );
    match hash(seed) % 4 {
        0 => {
            // Blocks of colour split by black lines.
            let cx = (x * (2.0 + (hash(seed ^ 3) % 3) as f32)).floor() as i32;
            let cy = (y * (2.0 + (hash(seed ^ 5) % 3) as f32)).floor() as i32;
            let fx = (x * 13.0).fract();
            let fy = (y * 11.0).fract();
            if fx < 0.05 || fy < 0.05 {
                [0.05, 0.05, 0.05]
            } else {
                seeded_color(seed, (cx * 7 + cy * 3) as u32, 0.9, 0.95)
            }
        }
        1 => {
            // Landscape: sky, sun, hills.
            let sky = mix([0.55, 0.75, 0.95], [0.95, 0.85, 0.7], y);
            let sun = ((x - 0.7).powi(2) + (y - 0.75).powi(2)).sqrt();
            let hill = 0.35 + 0.12 * (x * 9.0 + seed as f32).sin() + 0.06 * (x * 23.0).sin();
            if y < hill {
                mix(
                    [0.15, 0.4, 0.12],
                    [0.35, 0.55, 0.2],
                    fbm(x * 20.0, y * 20.0, seed),
                )
            } else if sun < 0.08 {
                [1.0, 0.9, 0.4]
            } else {
                sky
            }
        }
        2 => {
            // Concentric rings and discs.
            let cx = 0.3 + 0.4 * rand01(seed as i32, 1, 9);
            let cy = 0.3 + 0.4 * rand01(seed as i32, 2, 9);
            let r = ((x - cx).powi(2) + (y - cy).powi(2)).sqrt();
            let ring = (r * 12.0).floor() as u32;
            seeded_color(seed, ring % 5, 0.8, 0.9)
        }
        _ => {
            // A portrait-like blob on a textured ground.
            let ground = mix(
                seeded_color(seed, 1, 0.5, 0.6),
                seeded_color(seed, 2, 0.5, 0.9),
                fbm(x * 6.0, y * 6.0, seed),
            );
            let head = ((x - 0.5).powi(2) / 0.04 + (y - 0.62).powi(2) / 0.06) < 1.0;
            let body = ((x - 0.5).powi(2) / 0.12 + (y - 0.1).powi(2) / 0.12) < 1.0;
            if head {
                [0.9, 0.72, 0.6]
            } else if body {
                seeded_color(seed, 3, 0.9, 0.7)
            } else {
                ground
            }
        }
    }
}

fn clock_face(u: f32, v: f32, seed: u32) -> Rgb {
    let (x, y) = (u - 0.5, v - 0.5);
    let r = (x * x + y * y).sqrt() * 2.0;
    if r > 0.9 {
        return [0.1, 0.1, 0.1];
    }
    let angle = y.atan2(x);
    let ticks = (angle * 12.0 / std::f32::consts::TAU).rem_euclid(1.0);
    if r > 0.75 && !(0.1..=0.9).contains(&ticks) {
        return [0.05, 0.05, 0.05];
    }
    // Two hands at seeded angles.
    for (k, len, width) in [(1u32, 0.45, 0.05), (2, 0.7, 0.03)] {
        let a = rand01(seed as i32, k as i32, 31) * std::f32::consts::TAU;
        let (s, c) = a.sin_cos();
        let along = x * c + y * s;
        let across = (-x * s + y * c).abs();
        if along > 0.0 && along * 2.0 < len && across * 2.0 < width {
            return [0.05, 0.05, 0.05];
        }
    }
    [0.95, 0.94, 0.9]
}

/// The colour of material `m` at face coordinates `uv` on a face of `size` metres; `p` is the world point.
pub fn albedo(m: &Material, uv: [f32; 2], size: [f32; 2], p: [f32; 3]) -> Rgb {
    let (u, v) = (uv[0], uv[1]);
    // Metric coordinates on the face.
    let (mu, mv) = (u * size[0], v * size[1]);
    let seed = m.seed;
    match m.pattern {
        Pattern::Plain => shade(m.color, 0.94 + 0.1 * noise(mu * 9.0, mv * 9.0, seed)),
        Pattern::Wood | Pattern::Planks => {
            let (along, across) = if m.pattern == Pattern::Planks {
                (p[0], p[1])
            } else {
                (mu, mv)
            };
            let plank_w = 0.14;
            let plank = (across / plank_w).floor() as i32;
            let offset = rand01(plank, 0, seed) * 3.0;
            let seam_u = ((along + offset) / 1.2).fract();
            let seam_v = (across / plank_w).fract();
            if m.pattern == Pattern::Planks && (seam_v < 0.04 || seam_u < 0.006) {
                return shade(m.color, 0.45);
            }
            let grain =
                (along * 3.0 + 6.0 * fbm(along * 0.8, across * 9.0, seed ^ plank as u32)) * 7.0;
            let g = 0.5 + 0.5 * grain.sin();
            let base = shade(m.color, 0.85 + 0.25 * rand01(plank, 1, seed));
            mix(base, shade(m.accent, 0.9), g * 0.5)
        }
        Pattern::Tile => {
            let t = 0.3;
            let (fu, fv) = ((p[0] / t).fract().abs(), (p[1] / t).fract().abs());
            if fu < 0.04 || fv < 0.04 {
                return shade(m.accent, 0.8);
            }
            let k = rand01((p[0] / t).floor() as i32, (p[1] / t).floor() as i32, seed);
            shade(
                m.color,
                0.88 + 0.14 * k + 0.04 * noise(p[0] * 20.0, p[1] * 20.0, seed),
            )
        }
        Pattern::Carpet => shade(
            m.color,
            0.8 + 0.3 * noise(p[0] * 60.0, p[1] * 60.0, seed) * fbm(p[0] * 3.0, p[1] * 3.0, seed),
        ),
        Pattern::Fabric => {
            let weave = 0.92 + 0.08 * ((mu * 250.0).sin() * (mv * 250.0).sin());
            let pattern = fbm(mu * 4.0, mv * 4.0, seed);
            shade(
                mix(m.color, m.accent, (pattern - 0.3).clamp(0.0, 1.0) * 0.6),
                weave,
            )
        }
        Pattern::Stripes => {
            let s = ((mu / 0.24).fract() < 0.5) as u8 as f32;
            let thin = ((mu / 0.24).fract() - 0.52).abs() < 0.03;
            let c = if thin {
                shade(m.accent, 0.7)
            } else {
                mix(m.color, m.accent, s * 0.55)
            };
            shade(c, 0.95 + 0.05 * noise(mu * 30.0, mv * 30.0, seed))
        }
        Pattern::Dots => {
            let (cu, cv) = (
                (mu / 0.18).fract() - 0.5,
                (mv / 0.18 + 0.5 * ((mu / 0.18).floor() % 2.0)).fract() - 0.5,
            );
            let r2 = cu * cu + cv * cv;
            if r2 < 0.06 {
                m.accent
            } else if r2 < 0.09 {
                mix(m.accent, m.color, 0.5)
            } else {
                m.color
            }
        }
        Pattern::Picture => picture(u, v, seed),
        Pattern::Metal => {
            let brushed = noise(mu * 2.0, mv * 90.0, seed);
            shade(m.color, 0.82 + 0.16 * brushed + 0.08 * v)
        }
        Pattern::Screen => {
            let border = 0.04;
            if u < border || u > 1.0 - border || v < border * 1.6 || v > 1.0 - border * 1.6 {
                [0.03, 0.03, 0.03]
            } else {
                shade(picture(u, v, seed ^ 0x5555), 0.55)
            }
        }
        Pattern::Leaves => {
            let n = noise(p[0] * 25.0 + p[2] * 7.0, p[1] * 25.0 - p[2] * 11.0, seed);
            let n2 = noise(p[0] * 70.0, p[2] * 70.0 + p[1] * 30.0, seed ^ 9);
            mix(
                shade(m.color, 0.45),
                m.accent,
                (n * 0.7 + n2 * 0.3).powf(1.5) * 1.4,
            )
        }
        Pattern::Books => {
            let mut edge = 0.0;
            let mut k = 0u32;
            // Spines of seeded widths along u (in metres).
            while edge < mu {
                edge += 0.03 + 0.04 * rand01(seed as i32, k as i32, 3);
                k += 1;
            }
            let top = 0.55 + 0.45 * rand01(seed as i32, k as i32, 4);
            if v > top {
                return [0.12, 0.1, 0.08];
            }
            let c = seeded_color(seed, k, 0.75, 0.8);
            if (v - 0.8 * top).abs() < 0.02 {
                shade(c, 1.4)
            } else {
                c
            }
        }
        Pattern::Window => {
            let frame = 0.05;
            let mullion = (u - 0.5).abs() < 0.02 || (v - 0.55).abs() < 0.02;
            if u < frame || u > 1.0 - frame || v < frame || v > 1.0 - frame || mullion {
                return [0.93, 0.93, 0.9];
            }
            let horizon = 0.35 + 0.1 * fbm(mu * 2.0, 0.0, seed);
            if v < horizon {
                mix(
                    [0.2, 0.45, 0.15],
                    [0.4, 0.6, 0.3],
                    fbm(mu * 12.0, mv * 12.0, seed),
                )
            } else {
                let cloud = fbm(mu * 3.0, mv * 5.0, seed ^ 4);
                mix(
                    [0.55, 0.75, 1.0],
                    [1.0, 1.0, 1.0],
                    ((cloud - 0.45) * 2.5).clamp(0.0, 1.0),
                )
            }
        }
        Pattern::Blind => {
            let slat = (mv / 0.05).fract();
            shade(m.color, 0.75 + 0.25 * slat)
        }
        Pattern::ClockFace => clock_face(u, v, seed),
        Pattern::Mirror => {
            let frame = 0.05;
            if u < frame || u > 1.0 - frame || v < frame || v > 1.0 - frame {
                return m.accent;
            }
            let streak = (((u + v) * 9.0).fract() < 0.08) as u8 as f32;
            mix([0.62, 0.7, 0.75], [0.85, 0.9, 0.95], 0.3 * v + 0.5 * streak)
        }
        Pattern::Panel => {
            // Cabinet doors: panels of about 0.45 m with seams, handles and bevels.
            let n_u = (size[0] / 0.45).round().max(1.0);
            let n_v = (size[1] / 0.7).round().max(1.0);
            let (pu, pv) = ((u * n_u).fract(), (v * n_v).fract());
            if !(0.03..=0.97).contains(&pu) || !(0.03..=0.97).contains(&pv) {
                return shade(m.color, 0.45);
            }
            if (pu - 0.85).abs() < 0.03 && (pv - 0.5).abs() < 0.12 {
                return m.accent;
            }
            let bevel = if !(0.1..=0.9).contains(&pu) || !(0.1..=0.9).contains(&pv) {
                0.85
            } else {
                1.0
            };
            shade(
                m.color,
                bevel * (0.95 + 0.08 * noise(mu * 12.0, mv * 12.0, seed)),
            )
        }
        Pattern::Stone => {
            let speck = noise(p[0] * 90.0, p[1] * 90.0 + p[2] * 90.0, seed);
            let cloud = fbm(p[0] * 4.0, p[1] * 4.0 + p[2] * 4.0, seed ^ 8);
            mix(
                shade(m.color, 0.8 + 0.3 * cloud),
                m.accent,
                ((speck - 0.7) * 3.0).clamp(0.0, 1.0),
            )
        }
        Pattern::RoomWall => m.color,
    }
}

//! A multi-threaded CPU ray caster for skybox faces: one ray per pixel, procedural textures, Lambert
//! shading from a light in each room, and an instance-id buffer beside the colour so that every
//! view's object masks are exact. Under real capture the rooms are lit as real ones are
//! ([`Lighting`]: soft shadows under furniture and along walls, glossy highlights on hard floors,
//! rugs), and each panorama is developed with its own exposure ([`super::capture::develop`]).

use image::RgbImage;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use super::capture::{CaptureConfig, Exposure, develop, seed_of};
use super::plan::{Plan, Rect};
use super::scene::{Surface, V3, add, dot, normalize, scale, sub};
use super::texture::{Material, Pattern, Rgb, albedo, hsv};
use super::{House, Storey};
use crate::matterport::{FACE_AXES, SKYBOX_FACES};

/// The six faces of one viewpoint: colour, and per pixel the instance id seen (0 = none).
pub struct RenderedSkybox {
    pub size: u32,
    pub color: Vec<RgbImage>,
    pub ids: Vec<Vec<u16>>,
    /// The JPEG quality the faces are to be saved at (the panorama's capture).
    pub jpeg_quality: u8,
}

/// A rug on the floor of a room.
#[derive(Clone, Debug)]
pub struct Rug {
    pub room: usize,
    pub rect: Rect,
    pub material: Material,
}

/// The room lighting of real capture; all off under `clean`.
#[derive(Clone, Debug, Default)]
pub struct Lighting {
    /// Strength of the soft shadows (0: none).
    pub shadows: f32,
    /// Per room, the floor's glossiness (0: matte).
    pub gloss: Vec<f32>,
    pub rugs: Vec<Rug>,
    /// Per room, the footprints that shade its floor (walls, door leaves, furniture).
    pub casters: Vec<Vec<Rect>>,
}

impl Lighting {
    /// The lighting of house `scan` under `capture`, drawn from a stream of its own (seeded by the
    /// scan id), so that the house itself is the same under every capture.
    pub fn new(
        capture: &CaptureConfig,
        scan: &str,
        plan: &Plan,
        floor_materials: &[Material],
        obstacles: &[Rect],
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed_of(scan) ^ 0x7275_6773);
        let mut gloss = Vec::new();
        let mut rugs = Vec::new();
        for (r, room) in plan.rooms.iter().enumerate() {
            let hard = match floor_materials.get(r).map(|m| m.pattern) {
                Some(Pattern::Planks | Pattern::Wood | Pattern::Tile | Pattern::Stone) => 1.0,
                Some(Pattern::Plain) => 0.5,
                _ => 0.0,
            };
            gloss.push(capture.gloss * hard * rng.random_range(0.6..1.0f32));
            let chance: f32 = rng.random();
            let inner = room.rect.inflate(-0.5);
            let w = rng.random_range(1.0..2.6f32).min(inner.width() - 0.2);
            let d = rng.random_range(1.0..2.2f32).min(inner.depth() - 0.2);
            let c = inner.center();
            let (jx, jy) = (
                rng.random_range(-0.3..0.3f32),
                rng.random_range(-0.3..0.3f32),
            );
            let pattern =
                [Pattern::Stripes, Pattern::Dots, Pattern::Carpet][rng.random_range(0..3)];
            let h: f32 = rng.random();
            let color = hsv(h, rng.random_range(0.3..0.7), rng.random_range(0.35..0.8));
            let accent = hsv(
                h + 0.5,
                rng.random_range(0.2..0.6),
                rng.random_range(0.5..0.9),
            );
            let seed: u32 = rng.random();
            if chance < capture.rugs && w >= 0.8 && d >= 0.8 {
                let (cx, cy) = (
                    (c[0] + jx).clamp(inner.x0 + w / 2.0, inner.x1 - w / 2.0),
                    (c[1] + jy).clamp(inner.y0 + d / 2.0, inner.y1 - d / 2.0),
                );
                rugs.push(Rug {
                    room: r,
                    rect: Rect::new(cx - w / 2.0, cy - d / 2.0, cx + w / 2.0, cy + d / 2.0),
                    material: Material::new(pattern, color, accent, seed),
                });
            }
        }
        let casters = plan
            .rooms
            .iter()
            .map(|room| {
                let near = room.rect.inflate(0.4);
                obstacles
                    .iter()
                    .filter(|o| o.overlaps(&near))
                    .copied()
                    .collect()
            })
            .collect();
        Self {
            shadows: capture.shadows,
            gloss,
            rugs,
            casters,
        }
    }

    /// How much light reaches floor point `p` of room `room`: darker under furniture and near
    /// walls, softly (1 where nothing is near).
    pub fn floor_shade(&self, p: [f32; 2], room: usize) -> f32 {
        if self.shadows <= 0.0 {
            return 1.0;
        }
        let mut shade = 1.0f32;
        for c in &self.casters[room] {
            // Signed distance to the footprint: negative inside.
            let dx = (c.x0 - p[0]).max(p[0] - c.x1);
            let dy = (c.y0 - p[1]).max(p[1] - c.y1);
            let outside = dx.max(0.0).hypot(dy.max(0.0));
            let sd = if outside > 0.0 { outside } else { dx.max(dy) };
            let t = if sd <= 0.0 {
                // Under it: darkest a little way in.
                0.75 + 0.25 * (-sd / 0.1).min(1.0)
            } else {
                0.75 * (-sd / 0.12).exp()
            };
            shade = shade.min(1.0 - 0.55 * self.shadows * t);
        }
        shade
    }
}

/// The colour of the ceiling light and of its highlights.
const LIGHT: Rgb = [1.0, 0.97, 0.9];

const CEILING: Material = Material::new(Pattern::Plain, [0.94, 0.94, 0.92], [0.94, 0.94, 0.92], 21);

impl Storey {
    fn light(&self, room: Option<usize>) -> V3 {
        let c = room.map_or(self.plan.bounds.center(), |r| {
            self.plan.rooms[r].rect.center()
        });
        [c[0], c[1], self.scene.ceiling_z - 0.3]
    }
}

impl House {
    /// The nearest surface along a ray and the storey whose scene it belongs to: the ray is traced
    /// through the storey it starts in and, where it meets a floor or ceiling in a stairwell, on
    /// into the storey below or above.
    pub fn trace(&self, o: V3, d: V3) -> (usize, Surface) {
        let mut k = self.storey_at(o[2]);
        let (mut start, mut travelled) = (o, 0.0f32);
        loop {
            let st = &self.storeys[k];
            let surface = st.scene.trace(start, d);
            let (t, next) = match surface {
                Surface::Floor { t } if k > 0 => (t, k - 1),
                Surface::Ceiling { t } if k + 1 < self.storeys.len() => (t, k + 1),
                _ => return (k, surface.later_by(travelled)),
            };
            let p = add(start, scale(d, t));
            // The opening is in the floor of the upper of the two storeys.
            let floor_of = k.max(next);
            if !self.storeys[floor_of]
                .holes
                .iter()
                .any(|h| h.contains([p[0], p[1]]))
            {
                return (k, surface.later_by(travelled));
            }
            travelled += t;
            start = p;
            k = next;
        }
    }

    /// The colour and instance id seen along a ray.
    pub fn shade_ray(&self, o: V3, d: V3) -> (Rgb, u16) {
        let (k, surface) = self.trace(o, d);
        let st = &self.storeys[k];
        // The room whose floor was hit, and whether on its rug.
        let mut floor_room: Option<(usize, bool)> = None;
        let (p, normal, material, uv, size, instance) = match surface {
            Surface::Nothing => return ([0.0; 3], 0),
            Surface::Floor { t } | Surface::Ceiling { t } => {
                let p = add(o, scale(d, t));
                let floor = d[2] < 0.0;
                let room = st.plan.room_at([p[0], p[1]]);
                let rug = room.filter(|_| floor).and_then(|r| {
                    st.lighting
                        .rugs
                        .iter()
                        .find(|g| g.room == r && g.rect.contains([p[0], p[1]]))
                });
                if floor {
                    floor_room = room.map(|r| (r, rug.is_some()));
                }
                let (m, uv) = match (floor, room, rug) {
                    (true, _, Some(g)) => (g.material, [p[0] - g.rect.x0, p[1] - g.rect.y0]),
                    (true, Some(r), None) => (st.floor_materials[r], [p[0], p[1]]),
                    _ => (CEILING, [p[0], p[1]]),
                };
                let n = if floor {
                    [0.0, 0.0, 1.0]
                } else {
                    [0.0, 0.0, -1.0]
                };
                (p, n, m, uv, [1.0, 1.0], 0u32)
            }
            Surface::Prim(hit) => {
                let prim = &st.scene.prims[hit.prim];
                let p = add(o, scale(d, hit.t));
                let mut m = prim.material;
                if m.pattern == Pattern::RoomWall {
                    // The side of the wall that was hit belongs to the room just in front of it.
                    let q = add(p, scale(hit.normal, 0.06));
                    m = st
                        .plan
                        .room_at([q[0], q[1]])
                        .map_or(CEILING, |r| st.wall_materials[r]);
                    let uv = [hit.uv[0] * hit.size[0], hit.uv[1] * hit.size[1]];
                    (p, hit.normal, m, uv, [1.0, 1.0], 0)
                } else {
                    (p, hit.normal, m, hit.uv, hit.size, prim.instance)
                }
            }
        };
        let base = albedo(&material, uv, size, p);
        let lit = match material.pattern {
            // Windows and screens give their own light.
            Pattern::Window | Pattern::Screen => 1.0,
            _ => {
                let room = st
                    .plan
                    .room_at([p[0] + normal[0] * 0.06, p[1] + normal[1] * 0.06]);
                let to_light = sub(st.light(room), p);
                let dist2 = dot(to_light, to_light);
                // The ceiling is lit indirectly, from the room below.
                let diffuse = if normal[2] < -0.99 {
                    0.5
                } else {
                    dot(normal, normalize(to_light)).max(0.0)
                };
                0.5 + 0.65 * diffuse / (1.0 + 0.04 * dist2) + 0.04 * normal[2]
            }
        };
        let mut color = [base[0] * lit, base[1] * lit, base[2] * lit];
        if let Some((r, on_rug)) = floor_room {
            let shade = st.lighting.floor_shade([p[0], p[1]], r);
            color = color.map(|c| c * shade);
            let gloss = if on_rug { 0.0 } else { st.lighting.gloss[r] };
            if gloss > 0.0 {
                // The light's reflection in the floor: where it appears depends on the camera.
                let to_light = sub(st.light(Some(r)), p);
                let falloff = 1.0 / (1.0 + 0.04 * dot(to_light, to_light));
                let c = dot([d[0], d[1], -d[2]], normalize(to_light)).max(0.0);
                let spec = gloss * shade * falloff * (0.6 * c.powi(48) + 0.1 * c.powi(6));
                for k in 0..3 {
                    color[k] += spec * LIGHT[k];
                }
            }
        } else if st.lighting.shadows > 0.0 && normal[2].abs() < 0.2 && p[2] < 0.35 {
            // Walls and furniture sides darken towards the floor (ambient occlusion).
            let t = 1.0 - p[2].max(0.0) / 0.35;
            color = color.map(|c| c * (1.0 - 0.3 * st.lighting.shadows * t * t));
        }
        (color, instance.min(u16::MAX as u32) as u16)
    }

    /// Renders the six `size` x `size` skybox faces of viewpoint `v`, developed with its capture
    /// (drawn from the house's capture settings and the viewpoint's id).
    pub fn render_viewpoint(&self, v: &crate::matterport::Viewpoint, size: u32) -> RenderedSkybox {
        let exposure = Exposure::draw(&self.capture, &v.image_id);
        self.render_skybox(v.position(), &v.rotation(), size, &exposure)
    }

    /// Renders the six `size` x `size` skybox faces of a camera at `position` with camera-to-world
    /// rotation `r` (Matterport's pose convention), developed under `exposure`.
    pub fn render_skybox(
        &self,
        position: [f64; 3],
        r: &[[f64; 3]; 3],
        size: u32,
        exposure: &Exposure,
    ) -> RenderedSkybox {
        let n = size as usize;
        let o = [position[0] as f32, position[1] as f32, position[2] as f32];
        let mut radiance = Vec::with_capacity(SKYBOX_FACES);
        let mut ids = Vec::with_capacity(SKYBOX_FACES);
        for axes in FACE_AXES.iter() {
            let mut rgb = vec![[0f32; 3]; n * n];
            let mut id = vec![0u16; n * n];
            rgb.par_chunks_mut(n)
                .zip(id.par_chunks_mut(n))
                .enumerate()
                .for_each(|(row, (rgb_row, id_row))| {
                    let v = 2.0 * (row as f64 + 0.5) / n as f64 - 1.0;
                    for col in 0..n {
                        let u = 2.0 * (col as f64 + 0.5) / n as f64 - 1.0;
                        // Camera-frame direction, then world: d = R c.
                        let c: [f64; 3] =
                            std::array::from_fn(|k| axes[0][k] + u * axes[1][k] + v * axes[2][k]);
                        let w: [f64; 3] = std::array::from_fn(|i| {
                            r[i][0] * c[0] + r[i][1] * c[1] + r[i][2] * c[2]
                        });
                        let d = normalize([w[0] as f32, w[1] as f32, w[2] as f32]);
                        let (rgb, instance) = self.shade_ray(o, d);
                        rgb_row[col] = rgb;
                        id_row[col] = instance;
                    }
                });
            radiance.push(rgb);
            ids.push(id);
        }
        RenderedSkybox {
            size,
            color: develop(radiance, n, exposure),
            ids,
            jpeg_quality: exposure.jpeg_quality,
        }
    }
}

//! A multi-threaded CPU ray caster for skybox faces: one ray per pixel, procedural textures, Lambert
//! shading from a light in each room, and an instance-id buffer beside the colour so that every
//! view's object masks are exact.

use image::RgbImage;
use rayon::prelude::*;

use super::House;
use super::scene::{Surface, V3, add, dot, normalize, scale, sub};
use super::texture::{Material, Pattern, Rgb, albedo};
use crate::matterport::{FACE_AXES, SKYBOX_FACES};

/// The six faces of one viewpoint: colour, and per pixel the instance id seen (0 = none).
pub struct RenderedSkybox {
    pub size: u32,
    pub color: Vec<RgbImage>,
    pub ids: Vec<Vec<u16>>,
}

const CEILING: Material = Material::new(Pattern::Plain, [0.94, 0.94, 0.92], [0.94, 0.94, 0.92], 21);

impl House {
    fn light(&self, room: Option<usize>) -> V3 {
        let c = room.map_or(self.plan.bounds.center(), |r| {
            self.plan.rooms[r].rect.center()
        });
        [c[0], c[1], self.scene.ceiling_z - 0.3]
    }

    /// The colour and instance id seen along a ray.
    pub fn shade_ray(&self, o: V3, d: V3) -> (Rgb, u16) {
        let (p, normal, material, uv, size, instance) = match self.scene.trace(o, d) {
            Surface::Nothing => return ([0.0; 3], 0),
            Surface::Floor { t } | Surface::Ceiling { t } => {
                let p = add(o, scale(d, t));
                let floor = d[2] < 0.0;
                let room = self.plan.room_at([p[0], p[1]]);
                let m = match (floor, room) {
                    (true, Some(r)) => self.floor_materials[r],
                    _ => CEILING,
                };
                let n = if floor {
                    [0.0, 0.0, 1.0]
                } else {
                    [0.0, 0.0, -1.0]
                };
                (p, n, m, [p[0], p[1]], [1.0, 1.0], 0u32)
            }
            Surface::Prim(hit) => {
                let prim = &self.scene.prims[hit.prim];
                let p = add(o, scale(d, hit.t));
                let mut m = prim.material;
                if m.pattern == Pattern::RoomWall {
                    // The side of the wall that was hit belongs to the room just in front of it.
                    let q = add(p, scale(hit.normal, 0.06));
                    m = self
                        .plan
                        .room_at([q[0], q[1]])
                        .map_or(CEILING, |r| self.wall_materials[r]);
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
                let room = self
                    .plan
                    .room_at([p[0] + normal[0] * 0.06, p[1] + normal[1] * 0.06]);
                let to_light = sub(self.light(room), p);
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
        (
            [base[0] * lit, base[1] * lit, base[2] * lit],
            instance.min(u16::MAX as u32) as u16,
        )
    }

    /// Renders the six `size` x `size` skybox faces of a camera at `position` with camera-to-world
    /// rotation `r` (Matterport's pose convention).
    pub fn render_skybox(
        &self,
        position: [f64; 3],
        r: &[[f64; 3]; 3],
        size: u32,
    ) -> RenderedSkybox {
        let n = size as usize;
        let o = [position[0] as f32, position[1] as f32, position[2] as f32];
        let mut color = Vec::with_capacity(SKYBOX_FACES);
        let mut ids = Vec::with_capacity(SKYBOX_FACES);
        for axes in FACE_AXES.iter() {
            let mut rgb = vec![0u8; n * n * 3];
            let mut id = vec![0u16; n * n];
            rgb.par_chunks_mut(n * 3)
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
                        for k in 0..3 {
                            rgb_row[col * 3 + k] = (rgb[k].clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                        }
                        id_row[col] = instance;
                    }
                });
            color.push(RgbImage::from_raw(size, size, rgb).expect("sized buffer"));
            ids.push(id);
        }
        RenderedSkybox { size, color, ids }
    }
}

//! Materials and object shapes, in local coordinates (x right, y forward out of the front, z up).

use rand::Rng;

use super::space::Builder;
use crate::world::texture::{Material, Pattern, Rgb, hsv};

pub(super) fn wood(rng: &mut impl Rng) -> Material {
    let choices: [(Rgb, Rgb); 4] = [
        ([0.62, 0.45, 0.28], [0.45, 0.3, 0.17]),
        ([0.4, 0.25, 0.15], [0.28, 0.16, 0.09]),
        ([0.8, 0.67, 0.48], [0.66, 0.52, 0.35]),
        ([0.55, 0.35, 0.22], [0.36, 0.2, 0.12]),
    ];
    let (c, a) = choices[rng.random_range(0..choices.len())];
    Material::new(Pattern::Wood, c, a, rng.random())
}

pub(super) fn fabric(rng: &mut impl Rng) -> Material {
    let h = rng.random::<f32>();
    let c = hsv(h, rng.random_range(0.25..0.6), rng.random_range(0.35..0.8));
    let a = hsv(h + 0.08, 0.5, 0.5);
    Material::new(Pattern::Fabric, c, a, rng.random())
}

pub(super) fn paint(rng: &mut impl Rng, sat: f32, val: f32) -> Material {
    Material::plain(hsv(rng.random(), sat, val))
}

pub(super) const WHITE: Material = Material::plain([0.93, 0.93, 0.91]);
pub(super) const CERAMIC: Material = Material::plain([0.96, 0.96, 0.95]);
pub(super) const BLACK: Material = Material::plain([0.08, 0.08, 0.09]);
pub(super) const STEEL: Material =
    Material::new(Pattern::Metal, [0.72, 0.74, 0.76], [0.72, 0.74, 0.76], 11);
pub(super) const APPLIANCE: Material =
    Material::new(Pattern::Metal, [0.9, 0.9, 0.9], [0.9, 0.9, 0.9], 12);
pub(super) const SOIL: Material = Material::plain([0.3, 0.2, 0.12]);

pub(super) fn table_shape(b: &mut Builder, w: f32, d: f32, h: f32, top: Material, legs: Material) {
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

pub(super) fn chair_shape(b: &mut Builder, seat: Material, frame: Material) {
    table_shape(b, 0.44, 0.44, 0.46, seat, frame);
    b.cube([-0.22, -0.22, 0.46], [0.22, -0.18, 0.92], frame);
}

pub(super) fn couch_shape(b: &mut Builder, w: f32, d: f32, m: Material) {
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

pub(super) fn bed_shape(b: &mut Builder, w: f32, d: f32, frame: Material, blanket: Material) {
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

pub(super) fn shelf_shape(b: &mut Builder, w: f32, d: f32, h: f32, m: Material, shelves: usize) {
    let t = 0.025;
    b.cube([-w / 2.0, -d / 2.0, 0.0], [-w / 2.0 + t, d / 2.0, h], m);
    b.cube([w / 2.0 - t, -d / 2.0, 0.0], [w / 2.0, d / 2.0, h], m);
    b.cube([-w / 2.0, -d / 2.0, 0.0], [w / 2.0, -d / 2.0 + 0.01, h], m);
    for i in 0..=shelves {
        let z = i as f32 * (h - t) / shelves as f32;
        b.cube([-w / 2.0, -d / 2.0, z], [w / 2.0, d / 2.0, z + t], m);
    }
}

pub(super) fn panel_box(
    b: &mut Builder,
    w: f32,
    d: f32,
    z0: f32,
    h: f32,
    body: Material,
    front: Material,
) {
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

pub(super) fn panel(m: &Material, rng: &mut impl Rng) -> Material {
    Material::new(Pattern::Panel, m.color, [0.75, 0.75, 0.72], rng.random())
}

pub(super) fn plant_shape(b: &mut Builder, rng: &mut impl Rng, scale: f32) {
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

pub(super) fn tv_shape(b: &mut Builder, w: f32, h: f32, z: f32, rng: &mut impl Rng) {
    b.cube([-w / 2.0, -0.03, z], [w / 2.0, 0.03, z + h], BLACK);
    b.cube(
        [-w / 2.0 + 0.01, 0.03, z + 0.01],
        [w / 2.0 - 0.01, 0.035, z + h - 0.01],
        Material::new(Pattern::Screen, [0.0; 3], [0.0; 3], rng.random()),
    );
    b.cube([-0.08, -0.08, 0.0], [0.08, 0.08, z], BLACK);
}

pub(super) fn books_row(b: &mut Builder, w: f32, d: f32, z: f32, h: f32, rng: &mut impl Rng) {
    let m = Material::new(Pattern::Books, [0.5; 3], [0.5; 3], rng.random());
    b.cube([-w / 2.0, -d / 2.0, z], [w / 2.0, d / 2.0, z + h], m);
}

pub(super) fn window_shape(b: &mut Builder, w: f32, z0: f32, z1: f32, rng: &mut impl Rng) {
    let m = Material::new(Pattern::Window, [1.0; 3], [1.0; 3], rng.random());
    b.cube([-w / 2.0, 0.0, z0], [w / 2.0, 0.03, z1], m);
    b.cube(
        [-w / 2.0 - 0.05, 0.0, z0 - 0.06],
        [w / 2.0 + 0.05, 0.09, z0],
        WHITE,
    );
}

//! Small objects on the tables, counters, shelves and rims: a cup, a laptop, a toothbrush, ...

use rand::Rng;

use super::shapes::{APPLIANCE, BLACK, STEEL, plant_shape};
use super::space::{Ctx, RoomSpace};
use crate::world::texture::{Material, Pattern, hsv};

/// A small object of `class` on one of the room's surfaces.
pub(super) fn add_small(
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

/// Each of `classes` in turn, with probability `p`, as a small object on surface `surface` (or on
/// any of the room's surfaces).
pub(super) fn add_some_small(
    ctx: &mut Ctx<impl Rng>,
    space: &mut RoomSpace,
    classes: &[&'static str],
    p: f64,
    surface: Option<usize>,
) {
    for &class in classes {
        if ctx.rng.random_bool(p) {
            add_small(ctx, space, class, surface);
        }
    }
}

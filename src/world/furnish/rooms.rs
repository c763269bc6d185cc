//! Room recipes: what each room kind holds and where it stands.

use rand::Rng;

use super::pieces::{add_cabinet, add_plant, desk_set, dining_set, shelf_with_books};
use super::shapes::{
    APPLIANCE, CERAMIC, STEEL, bed_shape, couch_shape, fabric, paint, panel, panel_box,
    table_shape, tv_shape, wood,
};
use super::small::{add_small, add_some_small};
use super::space::{Ctx, Facing, Frame, RoomSpace, Surface, add_surface, wall_extent};
use super::walls::add_mirror;
use crate::world::texture::{Material, Pattern, hsv};

pub(super) fn living_room(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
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
            add_some_small(
                ctx,
                space,
                &["remote", "vase", "book", "cup", "bowl"],
                0.4,
                Some(s),
            );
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

pub(super) fn kitchen(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    let sides = Facing::ALL;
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
        let (len, _) = wall_extent(&space.interior, side);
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
        add_some_small(
            ctx,
            space,
            &[
                "microwave",
                "toaster",
                "bottle",
                "bowl",
                "cup",
                "knife",
                "potted plant",
            ],
            0.45,
            Some(surface),
        );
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
        add_some_small(ctx, space, &["bottle", "cup", "bowl", "vase"], 0.3, None);
    }
}

pub(super) fn bedroom(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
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
            add_some_small(
                ctx,
                space,
                &["book", "cell phone", "vase", "bottle"],
                0.35,
                Some(s),
            );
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

pub(super) fn bathroom(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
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
        add_some_small(
            ctx,
            space,
            &["toothbrush", "hair drier", "bottle"],
            0.4,
            Some(s),
        );
    }
    if ctx.rng.random_bool(0.35) {
        add_cabinet(ctx, space, "cabinet", 0.5, 0.35, 1.5, None);
    }
    if ctx.rng.random_bool(0.2) {
        add_plant(ctx, space, 0.7);
    }
}

pub(super) fn dining_room(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    if dining_set(ctx, space) {
        add_some_small(
            ctx,
            space,
            &[
                "bottle",
                "wine glass",
                "wine glass",
                "cup",
                "bowl",
                "vase",
                "fork",
                "knife",
                "spoon",
            ],
            0.45,
            Some(0),
        );
    }
    if ctx.rng.random_bool(0.7)
        && let Some((_, s)) = add_cabinet(ctx, space, "furniture-other", 1.4, 0.45, 0.85, None)
    {
        add_some_small(ctx, space, &["vase", "bottle", "bowl"], 0.4, Some(s));
    }
    if ctx.rng.random_bool(0.6) {
        add_plant(ctx, space, 1.1);
    }
    if ctx.rng.random_bool(0.25) {
        add_mirror(ctx, space, None, 0.8, 1.1, 1.9);
    }
}

pub(super) fn hallway(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
    if ctx.rng.random_bool(0.6)
        && let Some((_, s)) = add_cabinet(ctx, space, "furniture-other", 1.0, 0.35, 0.8, None)
    {
        add_some_small(ctx, space, &["vase", "book", "potted plant"], 0.45, Some(s));
    }
    if ctx.rng.random_bool(0.5) {
        add_plant(ctx, space, 1.0);
    }
    if ctx.rng.random_bool(0.4) {
        add_mirror(ctx, space, None, 0.6, 0.9, 2.0);
    }
}

pub(super) fn office(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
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

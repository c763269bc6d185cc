//! Furniture that several rooms share: a dining table with chairs, a desk with its chair and
//! things, a bookshelf, a potted plant, a cabinet whose top takes small objects.

use rand::Rng;

use super::shapes::{
    BLACK, books_row, chair_shape, fabric, panel, panel_box, plant_shape, shelf_shape, table_shape,
    tv_shape, wood,
};
use super::small::{add_small, add_some_small};
use super::space::{Ctx, Facing, Frame, RoomSpace, add_surface};
use crate::world::texture::{Material, Pattern};

pub(super) fn dining_set(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) -> bool {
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

pub(super) fn desk_set(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace, office: bool) {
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
    add_some_small(
        ctx,
        space,
        &["book", "cell phone", "cup", "scissors"],
        0.35,
        Some(surface),
    );
}

pub(super) fn shelf_with_books(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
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

pub(super) fn add_plant(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace, scale: f32) {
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

pub(super) fn add_cabinet(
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

//! What hangs on or stands in the walls: door casings with their open leaves, windows and blinds,
//! pictures, mirrors and clocks.

use rand::Rng;

use super::shapes::{paint, window_shape, wood};
use super::space::{Builder, Ctx, Facing, Frame, RoomSpace};
use crate::world::plan::{DOOR_HEIGHT, Plan, Rect, WALL_THICKNESS};
use crate::world::texture::{Material, Pattern, hsv};

/// The two-class window: the window itself and, sometimes, a blind over its upper part.
pub(super) fn add_window(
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

pub(super) fn add_picture(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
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

pub(super) fn add_mirror(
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

pub(super) fn add_clock(ctx: &mut Ctx<impl Rng>, space: &mut RoomSpace) {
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

/// Door frames and open door leaves, one door-stuff instance per doorway.
pub(super) fn add_doors(ctx: &mut Ctx<impl Rng>, plan: &Plan) {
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
pub(super) fn door_gaps(plan: &Plan, interior: &Rect) -> Vec<(Facing, f32, f32)> {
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

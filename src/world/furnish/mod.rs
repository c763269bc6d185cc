//! Furnishing: each room kind gets the objects of the thesis's classes that belong there (a bed in a
//! bedroom, a sink and refrigerator in the kitchen, a toilet in the bathroom, ...), built from boxes,
//! cylinders and ellipsoids, placed against walls or free on the floor without blocking doorways, with
//! small objects on the tables, counters and shelves, and doors, windows, blinds, mirrors, clocks and
//! pictures on the walls.
//!
//! [`furnish`] runs the stages: room materials, walls, doors (`walls`), then per room the windows,
//! the room's recipe (`rooms`, built from the shared `pieces` and the `shapes` of objects, with
//! `small` objects on their surfaces), a clock and pictures; `space` finds the free spots.

mod pieces;
mod rooms;
mod shapes;
mod small;
mod space;
mod walls;

use rand::Rng;
use serde::Serialize;

use super::plan::{Plan, Rect, RoomKind, WALL_HEIGHT};
use super::scene::{Prim, Shape};
use super::texture::{Material, Pattern, hsv};
use rooms::{bathroom, bedroom, dining_room, hallway, kitchen, living_room, office};
use shapes::wood;
use space::{Ctx, Facing, RoomSpace};
use walls::{add_clock, add_doors, add_picture, add_window, door_gaps};

/// One object instance: its class, storey, room and (for floor-standing objects) footprint.
#[derive(Clone, Debug, Serialize)]
pub struct Object {
    pub instance: u32,
    pub class: &'static str,
    /// The storey (0: the ground floor; left out of `layout.json` there).
    #[serde(skip_serializing_if = "is_ground")]
    pub storey: usize,
    pub room: usize,
    /// The floor area it blocks, when it stands on the floor.
    pub footprint: Option<Rect>,
    /// Height of its top above the floor.
    pub top: f32,
}

fn is_ground(storey: &usize) -> bool {
    *storey == 0
}

/// The whole furnishing of a house.
pub struct Furnished {
    pub prims: Vec<Prim>,
    pub objects: Vec<Object>,
    /// Floor footprints that block walking: walls, door leaves, floor-standing furniture.
    pub obstacles: Vec<Rect>,
    /// Per room, the wall and floor materials.
    pub wall_materials: Vec<Material>,
    pub floor_materials: Vec<Material>,
}

fn room_materials(rng: &mut impl Rng, kind: RoomKind) -> (Material, Material) {
    let h = rng.random::<f32>();
    let wall = match rng.random_range(0..3) {
        0 => Material::plain(hsv(
            h,
            rng.random_range(0.05..0.3),
            rng.random_range(0.75..0.95),
        )),
        1 => Material::new(
            Pattern::Stripes,
            hsv(h, 0.15, 0.9),
            hsv(h + 0.05, 0.35, 0.75),
            rng.random(),
        ),
        _ => Material::new(
            Pattern::Dots,
            hsv(h, 0.12, 0.92),
            hsv(h + 0.5, 0.3, 0.7),
            rng.random(),
        ),
    };
    let floor = match kind {
        RoomKind::Kitchen | RoomKind::Bathroom => Material::new(
            Pattern::Tile,
            hsv(rng.random(), 0.12, rng.random_range(0.6..0.9)),
            [0.4; 3],
            rng.random(),
        ),
        RoomKind::Bedroom | RoomKind::Office if rng.random_bool(0.5) => Material::new(
            Pattern::Carpet,
            hsv(rng.random(), 0.3, 0.55),
            [0.0; 3],
            rng.random(),
        ),
        _ => {
            let w = wood(rng);
            Material {
                pattern: Pattern::Planks,
                ..w
            }
        }
    };
    (wall, floor)
}

/// Furnishes every room of `plan`, keeping furniture off `keepout` (a flight of stairs, a
/// stairwell and their landings).
pub fn furnish(rng: &mut impl Rng, plan: &Plan, keepout: &[Rect]) -> Furnished {
    let mut ctx = Ctx {
        rng,
        out: Furnished {
            prims: Vec::new(),
            objects: Vec::new(),
            obstacles: plan
                .walls
                .iter()
                .filter(|w| w.z0 == 0.0)
                .map(|w| w.rect)
                .collect(),
            wall_materials: Vec::new(),
            floor_materials: Vec::new(),
        },
    };
    for room in &plan.rooms {
        let (w, f) = room_materials(ctx.rng, room.kind);
        ctx.out.wall_materials.push(w);
        ctx.out.floor_materials.push(f);
    }
    // Walls are structure (instance 0), painted per room side.
    for wall in &plan.walls {
        ctx.out.prims.push(Prim {
            shape: Shape::Box {
                min: [wall.rect.x0, wall.rect.y0, wall.z0],
                max: [wall.rect.x1, wall.rect.y1, wall.z1],
            },
            material: Material::new(Pattern::RoomWall, [1.0; 3], [1.0; 3], 0),
            instance: 0,
        });
    }
    add_doors(&mut ctx, plan);
    for (i, room) in plan.rooms.iter().enumerate() {
        let interior = room.interior();
        let mut space = RoomSpace {
            room: i,
            interior,
            taken: Vec::new(),
            keepout: plan
                .doors
                .iter()
                .map(|d| d.clearance(1.0))
                .chain(keepout.iter().copied())
                .collect(),
            decals: Vec::new(),
            gaps: door_gaps(plan, &interior),
            surfaces: Vec::new(),
        };
        // Windows first, on the outside walls.
        let window_p = match room.kind {
            RoomKind::Bathroom => 0.5,
            RoomKind::Hallway => 0.3,
            _ => 0.9,
        };
        for side in Facing::ALL {
            let (vertical, c) = match side {
                Facing::North => (false, room.rect.y0),
                Facing::South => (false, room.rect.y1),
                Facing::East => (true, room.rect.x0),
                Facing::West => (true, room.rect.x1),
            };
            if plan.is_exterior(vertical, c) && ctx.rng.random_bool(window_p) {
                let n = if ctx.rng.random_bool(0.3) { 2 } else { 1 };
                for _ in 0..n {
                    let w = ctx.rng.random_range(0.7..1.4f32);
                    let z0 = ctx.rng.random_range(0.8..1.0f32);
                    let z1 = (z0 + ctx.rng.random_range(1.0..1.3f32)).min(WALL_HEIGHT - 0.25);
                    add_window(&mut ctx, &mut space, side, w, z0, z1);
                }
            }
        }
        match room.kind {
            RoomKind::LivingRoom => living_room(&mut ctx, &mut space),
            RoomKind::Kitchen => kitchen(&mut ctx, &mut space),
            RoomKind::Bedroom => bedroom(&mut ctx, &mut space),
            RoomKind::Bathroom => bathroom(&mut ctx, &mut space),
            RoomKind::DiningRoom => dining_room(&mut ctx, &mut space),
            RoomKind::Hallway => hallway(&mut ctx, &mut space),
            RoomKind::Office => office(&mut ctx, &mut space),
        }
        let clock_p = if room.kind == RoomKind::Bathroom {
            0.1
        } else {
            0.45
        };
        if ctx.rng.random_bool(clock_p) {
            add_clock(&mut ctx, &mut space);
        }
        let pictures = match room.kind {
            RoomKind::Bathroom | RoomKind::Kitchen => ctx.rng.random_range(0..2),
            _ => ctx.rng.random_range(1..4),
        };
        for _ in 0..pictures {
            add_picture(&mut ctx, &mut space);
        }
    }
    ctx.out
}

//! Staircases between storeys: a straight flight of steps along one wall of a room, from the floor
//! of its storey to the floor of the next, drawn as solid steps with a stepped balustrade on its
//! open side; above it the next storey's floor is open (the stairwell), railed on its sides but
//! the one the flight arrives at. A scanner carried up the stairs is set down at the foot, twice on
//! the flight and at its head.

use rand::Rng;
use rand::seq::SliceRandom;
use serde::Serialize;

use super::plan::{Plan, Rect, RoomKind, WALL_HEIGHT};
use super::scene::{Prim, Shape};
use super::texture::{Material, Pattern};

/// Riser height aimed at (m); the flight divides the storey height into equal risers near it.
const RISER: f32 = 0.18;
/// Tread depth (m).
const TREAD: f32 = 0.26;
/// Width of the flight (m).
const WIDTH: f32 = 1.0;
/// Floor kept clear before the foot and beyond the head of the flight (m).
const LANDING: f32 = 1.0;
/// How far before the foot and beyond the head the scanner is set down (m).
const EXIT: f32 = 0.55;
/// The least distance between the head stop of one flight and the foot stop of the next, where
/// they share a landing (m).
const MIN_STOPS_APART: f32 = 0.8;
/// Height of the balustrade and railings above the treads or floor (m).
const RAIL_HEIGHT: f32 = 0.9;
/// Thickness of the balustrade and railings (m).
const RAIL: f32 = 0.05;

/// A straight flight of stairs from storey `from` (floor at `z0`) up to the next (`z0 + rise`).
#[derive(Clone, Debug, Serialize)]
pub struct Stair {
    /// The flight's footprint: the stairwell in the floor above.
    pub rect: Rect,
    /// The axis it climbs along (0: x, 1: y) and the direction (+1 or -1).
    pub axis: usize,
    pub dir: f32,
    /// The side of the footprint that lies against a wall (across the axis: +1 or -1).
    pub wall_side: f32,
    pub from: usize,
    pub room: usize,
    pub z0: f32,
    pub rise: f32,
    pub steps: usize,
}

impl Stair {
    fn run(&self) -> f32 {
        self.steps as f32 * TREAD
    }

    fn riser(&self) -> f32 {
        self.rise / self.steps as f32
    }

    /// The (along, across) ranges of the footprint.
    fn ranges(&self) -> ([f32; 2], [f32; 2]) {
        let r = &self.rect;
        if self.axis == 0 {
            ([r.x0, r.x1], [r.y0, r.y1])
        } else {
            ([r.y0, r.y1], [r.x0, r.x1])
        }
    }

    /// The along-axis coordinate of the foot (the first riser).
    fn foot(&self) -> f32 {
        let (along, _) = self.ranges();
        if self.dir > 0.0 { along[0] } else { along[1] }
    }

    /// The distance climbed along the axis from the foot to `p` (negative before it).
    pub fn progress(&self, p: [f32; 2]) -> f32 {
        (p[self.axis] - self.foot()) * self.dir
    }

    /// The height of the tread under `p` (within the footprint).
    pub fn tread_height(&self, p: [f32; 2]) -> f32 {
        let s = self.progress(p).clamp(0.0, self.run() - 1e-4);
        self.z0 + ((s / TREAD).floor() + 1.0) * self.riser()
    }

    /// The point on the centre line at distance `s` from the foot.
    fn point(&self, s: f32) -> [f32; 2] {
        let (_, across) = self.ranges();
        let mid = 0.5 * (across[0] + across[1]);
        let along = self.foot() + self.dir * s;
        if self.axis == 0 {
            [along, mid]
        } else {
            [mid, along]
        }
    }

    /// A rectangle from along-distance `s0` to `s1` (from the foot) and across `c0..c1`.
    fn rect_along(&self, s0: f32, s1: f32, c0: f32, c1: f32) -> Rect {
        let (a0, a1) = (self.foot() + self.dir * s0, self.foot() + self.dir * s1);
        let (a0, a1) = (a0.min(a1), a0.max(a1));
        if self.axis == 0 {
            Rect::new(a0, c0, a1, c1)
        } else {
            Rect::new(c0, a0, c1, a1)
        }
    }

    /// The across range of the open side's rail.
    fn open_rail(&self) -> (f32, f32) {
        let (_, across) = self.ranges();
        if self.wall_side > 0.0 {
            (across[0], across[0] + RAIL)
        } else {
            (across[1] - RAIL, across[1])
        }
    }

    /// The floor kept clear at the foot (on storey `from`).
    pub fn foot_landing(&self) -> Rect {
        let (_, across) = self.ranges();
        self.rect_along(-LANDING, 0.0, across[0], across[1])
    }

    /// The floor kept clear at the head (on storey `from + 1`).
    pub fn head_landing(&self) -> Rect {
        let (_, across) = self.ranges();
        self.rect_along(self.run(), self.run() + LANDING, across[0], across[1])
    }

    /// The viewpoints a scanner carried up the flight is set down at: (position, floor height,
    /// storey), from the foot to the head.
    pub fn viewpoints(&self) -> Vec<([f32; 2], f32, usize)> {
        let run = self.run();
        let on = |s: f32| {
            let p = self.point(s);
            (p, self.tread_height(p), self.from)
        };
        vec![
            (self.point(-EXIT), self.z0, self.from),
            on(0.3 * run),
            on(0.7 * run),
            (self.point(run + EXIT), self.z0 + self.rise, self.from + 1),
        ]
    }

    /// The flight's primitives (on storey `from`): the steps as solid blocks, each reaching the
    /// head, and a stepped balustrade on the open side.
    pub fn flight_prims(&self, instance: u32, wood: Material) -> Vec<Prim> {
        let (_, across) = self.ranges();
        let riser = self.riser();
        let mut prims = Vec::new();
        for i in 0..self.steps {
            let r = self.rect_along(i as f32 * TREAD, self.run(), across[0], across[1]);
            prims.push(Prim {
                // The top tread a centimetre under the floor above, so that a ray entering
                // through the stairwell starts outside it.
                shape: Shape::Box {
                    min: [r.x0, r.y0, self.z0],
                    max: [
                        r.x1,
                        r.y1,
                        (self.z0 + (i + 1) as f32 * riser).min(self.z0 + self.rise - 0.01),
                    ],
                },
                material: wood,
                instance,
            });
        }
        let (c0, c1) = self.open_rail();
        let rail = Material::plain([0.93, 0.92, 0.9]);
        for i in 0..self.steps {
            let r = self.rect_along(i as f32 * TREAD, (i + 1) as f32 * TREAD, c0, c1);
            let bottom = self.z0 + (i + 1) as f32 * riser;
            let top = (bottom + RAIL_HEIGHT).min(self.z0 + self.rise);
            if top > bottom + 0.01 {
                prims.push(Prim {
                    shape: Shape::Box {
                        min: [r.x0, r.y0, bottom],
                        max: [r.x1, r.y1, top],
                    },
                    material: rail,
                    instance,
                });
            }
        }
        prims
    }

    /// The railings around the stairwell on the storey above, on its open side and at the foot's
    /// end (not on the wall side, nor at the head, where the flight arrives), with their floor
    /// footprints.
    pub fn well_railings(&self) -> (Vec<Prim>, Vec<Rect>) {
        let (_, across) = self.ranges();
        let (c0, c1) = self.open_rail();
        let z = self.z0 + self.rise;
        let rects = [
            self.rect_along(0.0, self.run(), c0, c1),
            self.rect_along(0.0, RAIL, across[0], across[1]),
        ];
        let rail = Material::plain([0.93, 0.92, 0.9]);
        let prims = rects
            .iter()
            .map(|r| Prim {
                shape: Shape::Box {
                    min: [r.x0, r.y0, z],
                    max: [r.x1, r.y1, z + RAIL_HEIGHT],
                },
                material: rail,
                instance: 0,
            })
            .collect();
        (prims, rects.to_vec())
    }

    /// True when this flight keeps clear of `below`, a flight from a lower storey, on the storey
    /// they share (this flight's first, `below`'s last): this flight and its foot's landing stay
    /// 0.3 m off `below`'s stairwell (its railings, and a way past them), and this flight off
    /// `below`'s head landing; the two landings may be one (a stair core's floor landing), when the
    /// scanner's stops on it stay `MIN_STOPS_APART` apart. Flights with no storey in common (or
    /// from the same storey: never) are clear.
    pub fn clear_of(&self, below: &Stair) -> bool {
        if below.from + 1 != self.from {
            return below.from != self.from;
        }
        let well = below.rect.inflate(0.3);
        let (head, foot) = (below.point(below.run() + EXIT), self.point(-EXIT));
        !well.overlaps(&self.rect)
            && !well.overlaps(&self.foot_landing())
            && !below.head_landing().overlaps(&self.rect)
            && (head[0] - foot[0]).hypot(head[1] - foot[1]) >= MIN_STOPS_APART
    }

    /// The balustrade's footprint on storey `from`.
    pub fn balustrade(&self) -> Rect {
        let (c0, c1) = self.open_rail();
        self.rect_along(0.0, self.run(), c0, c1)
    }
}

/// Places a flight from storey `from` (floor at `z0`) in a room of `plan` (the same rooms on both
/// storeys): along one wall of a hallway, living or dining room (any room when none of those
/// fits), with clear floor at its foot and head, no doorway's clearance touched and clear of
/// the flights `below` where they share a storey ([`Stair::clear_of`]). `None` when no room fits
/// one.
pub fn place(
    rng: &mut impl Rng,
    plan: &Plan,
    from: usize,
    z0: f32,
    below: &[Stair],
) -> Option<Stair> {
    let steps = (WALL_HEIGHT / RISER).round() as usize;
    let run = steps as f32 * TREAD;
    let preferred = |k: RoomKind| {
        matches!(
            k,
            RoomKind::Hallway | RoomKind::LivingRoom | RoomKind::DiningRoom
        )
    };
    let mut rooms: Vec<usize> = (0..plan.rooms.len()).collect();
    rooms.shuffle(rng);
    rooms.sort_by_key(|&r| !preferred(plan.rooms[r].kind));
    let doors: Vec<Rect> = plan.doors.iter().map(|d| d.clearance(1.0)).collect();
    for room in rooms {
        let inner = plan.rooms[room].interior().inflate(-0.02);
        let mut options = Vec::new();
        for axis in 0..2 {
            let (along, across) = if axis == 0 {
                ([inner.x0, inner.x1], [inner.y0, inner.y1])
            } else {
                ([inner.y0, inner.y1], [inner.x0, inner.x1])
            };
            if along[1] - along[0] < run + 2.0 * LANDING || across[1] - across[0] < WIDTH + 0.9 {
                continue;
            }
            for dir in [1.0f32, -1.0] {
                for wall_side in [1.0f32, -1.0] {
                    let (c0, c1) = if wall_side > 0.0 {
                        (across[1] - WIDTH, across[1])
                    } else {
                        (across[0], across[0] + WIDTH)
                    };
                    let lo = along[0] + LANDING;
                    let hi = along[1] - LANDING - run;
                    let a = lo + rng.random::<f32>() * (hi - lo).max(0.0);
                    let rect = if axis == 0 {
                        Rect::new(a, c0, a + run, c1)
                    } else {
                        Rect::new(c0, a, c1, a + run)
                    };
                    options.push(Stair {
                        rect,
                        axis,
                        dir,
                        wall_side,
                        from,
                        room,
                        z0,
                        rise: WALL_HEIGHT,
                        steps,
                    });
                }
            }
        }
        options.shuffle(rng);
        if let Some(s) = options.into_iter().find(|s| {
            let zones = [s.rect, s.foot_landing(), s.head_landing()];
            zones
                .iter()
                .all(|z| z.inside(&inner) && !doors.iter().any(|d| d.overlaps(z)))
                && below.iter().all(|b| s.clear_of(b))
        }) {
            return Some(s);
        }
    }
    None
}

/// The material of the treads.
pub fn tread_material(rng: &mut impl Rng) -> Material {
    let woods: [([f32; 3], [f32; 3]); 3] = [
        ([0.62, 0.45, 0.28], [0.45, 0.3, 0.17]),
        ([0.4, 0.25, 0.15], [0.28, 0.16, 0.09]),
        ([0.8, 0.67, 0.48], [0.66, 0.52, 0.35]),
    ];
    let (c, a) = woods[rng.random_range(0..woods.len())];
    Material::new(Pattern::Wood, c, a, rng.random())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flight() -> Stair {
        Stair {
            rect: Rect::new(1.0, 0.0, 1.0 + 14.0 * TREAD, WIDTH),
            axis: 0,
            dir: 1.0,
            wall_side: -1.0,
            from: 0,
            room: 0,
            z0: 0.0,
            rise: 2.6,
            steps: 14,
        }
    }

    #[test]
    fn treads_climb_one_riser_per_tread_to_the_floor_above() {
        let s = flight();
        let riser = 2.6 / 14.0;
        // Hand values: the first tread is one riser up, the last at the floor above.
        assert!((s.tread_height([1.0 + 0.1, 0.5]) - riser).abs() < 1e-5);
        assert!((s.tread_height([1.0 + TREAD + 0.1, 0.5]) - 2.0 * riser).abs() < 1e-5);
        assert!((s.tread_height([1.0 + 14.0 * TREAD - 0.01, 0.5]) - 2.6).abs() < 1e-5);
        // Climbing the other way mirrors it.
        let down = Stair {
            dir: -1.0,
            ..flight()
        };
        assert!((down.tread_height([1.0 + 0.1, 0.5]) - 2.6).abs() < 1e-5);
        assert!((down.progress([1.0 + 14.0 * TREAD, 0.5])).abs() < 1e-5);
    }

    #[test]
    fn the_scanner_stops_at_the_foot_twice_on_the_flight_and_at_the_head() {
        let s = flight();
        let v = s.viewpoints();
        assert_eq!(v.len(), 4);
        assert_eq!((v[0].1, v[0].2), (0.0, 0));
        assert!(v[0].0[0] < 1.0 && v[3].0[0] > s.rect.x1);
        assert_eq!((v[3].1, v[3].2), (2.6, 1));
        assert!(v[1].1 > 0.0 && v[1].1 < v[2].1 && v[2].1 < 2.6);
        for p in &v {
            assert!((p.0[1] - 0.5).abs() < 1e-6, "on the centre line");
        }
    }

    #[test]
    fn a_flight_from_the_storey_above_keeps_off_the_stairwell_and_may_share_its_landing() {
        // The lower flight climbs +x from x = 1 to 4.64 along y 0..1; its head landing is
        // x 4.64..5.64, on storey 1.
        let below = flight();
        let upper = |rect: Rect, dir: f32| Stair {
            rect,
            dir,
            from: 1,
            z0: 2.6,
            ..flight()
        };
        let run = 14.0 * TREAD;
        // Beside the well, 0.5 m off it, climbing back (-x): its foot landing (x 4.64..5.64, y
        // 1.5..2.5) beside the lower one's head landing.
        assert!(upper(Rect::new(1.0, 1.5, 1.0 + run, 2.5), -1.0).clear_of(&below));
        // 0.2 m off the well: too near its railing.
        assert!(!upper(Rect::new(1.0, 1.2, 1.0 + run, 2.2), -1.0).clear_of(&below));
        // On the same line, starting inside the head landing: its flight would stand on it.
        assert!(!upper(Rect::new(5.3, 0.0, 5.3 + run, 1.0), 1.0).clear_of(&below));
        // Starting just past the head landing, climbing on: the landings are one, and the two
        // stops on it (x 5.19 and 6.05) far enough apart.
        assert!(upper(Rect::new(6.6, 0.0, 6.6 + run, 1.0), 1.0).clear_of(&below));
        // Nearer, the stops (5.19 and 5.49) would stand 0.3 m apart.
        assert!(!upper(Rect::new(6.04, 0.0, 6.04 + run, 1.0), 1.0).clear_of(&below));
        // No storey in common: clear; from the same storey: never.
        let far = Stair {
            from: 2,
            ..upper(Rect::new(1.0, 0.0, 1.0 + run, 1.0), 1.0)
        };
        assert!(far.clear_of(&below));
        assert!(!flight().clear_of(&below));
    }
}

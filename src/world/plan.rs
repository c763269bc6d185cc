//! Floor plans: a rectangular house cut into rooms by binary space partitioning (with a hallway strip
//! in larger houses), rooms of distinct kinds, doorways on shared walls (a spanning tree plus a few
//! extra), and the wall boxes that remain once the doorways are cut out.

use rand::Rng;
use rand::seq::SliceRandom;
use serde::Serialize;

/// Wall thickness (m).
pub const WALL_THICKNESS: f32 = 0.1;
/// Floor-to-ceiling height (m).
pub const WALL_HEIGHT: f32 = 2.6;
/// Doorway width and height (m).
pub const DOOR_WIDTH: f32 = 0.9;
pub const DOOR_HEIGHT: f32 = 2.1;
/// The smallest side of a room (m).
const MIN_ROOM_SIDE: f32 = 2.4;
/// The width of a hallway strip (m).
const HALL_WIDTH: f32 = 1.6;

/// An axis-aligned rectangle in the floor plane.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Rect {
    pub x0: f32,
    pub y0: f32,
    pub x1: f32,
    pub y1: f32,
}

impl Rect {
    pub fn new(x0: f32, y0: f32, x1: f32, y1: f32) -> Self {
        Self {
            x0: x0.min(x1),
            y0: y0.min(y1),
            x1: x0.max(x1),
            y1: y0.max(y1),
        }
    }
    pub fn width(&self) -> f32 {
        self.x1 - self.x0
    }
    pub fn depth(&self) -> f32 {
        self.y1 - self.y0
    }
    pub fn area(&self) -> f32 {
        self.width() * self.depth()
    }
    pub fn center(&self) -> [f32; 2] {
        [(self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0]
    }
    pub fn contains(&self, p: [f32; 2]) -> bool {
        p[0] >= self.x0 && p[0] <= self.x1 && p[1] >= self.y0 && p[1] <= self.y1
    }
    /// Grown by `m` on every side (shrunk when negative).
    pub fn inflate(&self, m: f32) -> Self {
        Self {
            x0: self.x0 - m,
            y0: self.y0 - m,
            x1: self.x1 + m,
            y1: self.y1 + m,
        }
    }
    pub fn overlaps(&self, o: &Rect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
    pub fn inside(&self, o: &Rect) -> bool {
        self.x0 >= o.x0 && self.x1 <= o.x1 && self.y0 >= o.y0 && self.y1 <= o.y1
    }
    /// The distance from `p` to the rectangle (0 inside it).
    pub fn distance_to(&self, p: [f32; 2]) -> f32 {
        let dx = (self.x0 - p[0]).max(p[0] - self.x1).max(0.0);
        let dy = (self.y0 - p[1]).max(p[1] - self.y1).max(0.0);
        dx.hypot(dy)
    }
    /// The shortest distance between the segment from `a` to `b` and the rectangle (0 where it
    /// touches it): apart, the nearest points are an end of the segment, or a corner.
    pub fn distance_to_segment(&self, a: [f32; 2], b: [f32; 2]) -> f32 {
        if self.hits_segment(a, b) {
            return 0.0;
        }
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let corner = |c: [f32; 2]| {
            let t = if len2 > 0.0 {
                (((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (a[0] + t * dx - c[0]).hypot(a[1] + t * dy - c[1])
        };
        [
            [self.x0, self.y0],
            [self.x1, self.y0],
            [self.x0, self.y1],
            [self.x1, self.y1],
        ]
        .into_iter()
        .map(corner)
        .fold(self.distance_to(a).min(self.distance_to(b)), f32::min)
    }
    /// True when the segment from `a` to `b` touches the rectangle (2D slab test).
    pub fn hits_segment(&self, a: [f32; 2], b: [f32; 2]) -> bool {
        let (mut t0, mut t1) = (0.0f32, 1.0f32);
        for axis in 0..2 {
            let (lo, hi) = if axis == 0 {
                (self.x0, self.x1)
            } else {
                (self.y0, self.y1)
            };
            let d = b[axis] - a[axis];
            if d.abs() < 1e-9 {
                if a[axis] < lo || a[axis] > hi {
                    return false;
                }
            } else {
                let (mut ta, mut tb) = ((lo - a[axis]) / d, (hi - a[axis]) / d);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

/// The kinds of room a house has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RoomKind {
    LivingRoom,
    Kitchen,
    Bedroom,
    Bathroom,
    DiningRoom,
    Hallway,
    Office,
}

impl RoomKind {
    pub fn name(&self) -> &'static str {
        match self {
            RoomKind::LivingRoom => "living room",
            RoomKind::Kitchen => "kitchen",
            RoomKind::Bedroom => "bedroom",
            RoomKind::Bathroom => "bathroom",
            RoomKind::DiningRoom => "dining room",
            RoomKind::Hallway => "hallway",
            RoomKind::Office => "office",
        }
    }
}

/// A room: its rectangle between wall centre lines, and its kind.
#[derive(Clone, Debug, Serialize)]
pub struct Room {
    pub kind: RoomKind,
    pub rect: Rect,
}

impl Room {
    /// The floor inside the walls.
    pub fn interior(&self) -> Rect {
        self.rect.inflate(-WALL_THICKNESS / 2.0)
    }
}

/// A doorway in the wall between two rooms.
#[derive(Clone, Debug, Serialize)]
pub struct Door {
    /// True when the wall runs along y (at constant x).
    pub vertical_wall: bool,
    /// The doorway's centre on the wall line.
    pub center: [f32; 2],
    pub width: f32,
    pub rooms: (usize, usize),
}

impl Door {
    /// The gap in the wall (footprint), as wide as the doorway and as deep as the wall.
    pub fn gap(&self) -> Rect {
        let (h, t) = (self.width / 2.0, WALL_THICKNESS / 2.0);
        let [cx, cy] = self.center;
        if self.vertical_wall {
            Rect::new(cx - t, cy - h, cx + t, cy + h)
        } else {
            Rect::new(cx - h, cy - t, cx + h, cy + t)
        }
    }

    /// The floor kept clear in front of the doorway on both sides.
    pub fn clearance(&self, depth: f32) -> Rect {
        let (h, d) = (self.width / 2.0 + 0.15, depth);
        let [cx, cy] = self.center;
        if self.vertical_wall {
            Rect::new(cx - d, cy - h, cx + d, cy + h)
        } else {
            Rect::new(cx - h, cy - d, cx + h, cy + d)
        }
    }
}

/// A straight piece of wall (footprint), from the floor to `z1`, starting at `z0`.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Wall {
    pub rect: Rect,
    pub z0: f32,
    pub z1: f32,
}

/// A house's floor plan.
#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    pub bounds: Rect,
    pub rooms: Vec<Room>,
    pub doors: Vec<Door>,
    pub walls: Vec<Wall>,
}

fn snap(v: f32) -> f32 {
    (v * 20.0).round() / 20.0
}

/// Splits `rects` by binary space partitioning until there are `n` (or none can be split).
fn partition(rng: &mut impl Rng, mut rects: Vec<Rect>, n: usize) -> Vec<Rect> {
    while rects.len() < n {
        let splittable = |r: &Rect| r.width().max(r.depth()) >= 2.0 * MIN_ROOM_SIDE;
        let Some(i) = (0..rects.len())
            .filter(|&i| splittable(&rects[i]))
            .max_by(|&a, &b| rects[a].area().total_cmp(&rects[b].area()))
        else {
            break;
        };
        let r = rects.swap_remove(i);
        let along_x = r.width() >= r.depth();
        let len = if along_x { r.width() } else { r.depth() };
        let lo = MIN_ROOM_SIDE.max(0.35 * len);
        let hi = (len - MIN_ROOM_SIDE).min(0.65 * len);
        let cut = snap(rng.random_range(lo..=hi.max(lo)));
        if along_x {
            rects.push(Rect::new(r.x0, r.y0, r.x0 + cut, r.y1));
            rects.push(Rect::new(r.x0 + cut, r.y0, r.x1, r.y1));
        } else {
            rects.push(Rect::new(r.x0, r.y0, r.x1, r.y0 + cut));
            rects.push(Rect::new(r.x0, r.y0 + cut, r.x1, r.y1));
        }
    }
    rects
}

/// The shared wall of two rooms, if they share one of at least `min_len`: (vertical wall, coordinate, lo, hi).
fn shared_wall(a: &Rect, b: &Rect, min_len: f32) -> Option<(bool, f32, f32, f32)> {
    let near = |p: f32, q: f32| (p - q).abs() < 1e-3;
    if near(a.x1, b.x0) || near(a.x0, b.x1) {
        let x = if near(a.x1, b.x0) { a.x1 } else { a.x0 };
        let (lo, hi) = (a.y0.max(b.y0), a.y1.min(b.y1));
        if hi - lo >= min_len {
            return Some((true, x, lo, hi));
        }
    }
    if near(a.y1, b.y0) || near(a.y0, b.y1) {
        let y = if near(a.y1, b.y0) { a.y1 } else { a.y0 };
        let (lo, hi) = (a.x0.max(b.x0), a.x1.min(b.x1));
        if hi - lo >= min_len {
            return Some((false, y, lo, hi));
        }
    }
    None
}

/// Generates a floor plan of `n_rooms` rooms.
pub fn generate(rng: &mut impl Rng, n_rooms: usize) -> Plan {
    let n_rooms = n_rooms.max(2);
    let area = n_rooms as f32 * rng.random_range(13.0..18.0);
    let aspect = rng.random_range(1.0..1.6f32);
    let width = snap((area * aspect).sqrt()).max(MIN_ROOM_SIDE * 2.0);
    let depth = snap(area / width).max(MIN_ROOM_SIDE);
    let bounds = Rect::new(0.0, 0.0, width, depth);

    // Larger houses get a hallway strip across the middle of their long side.
    let with_hall = n_rooms >= 5;
    let mut rects = Vec::new();
    let mut hall = None;
    if with_hall {
        let mid = snap(depth * rng.random_range(0.42..0.58)) - HALL_WIDTH / 2.0;
        let mid = snap(mid.clamp(MIN_ROOM_SIDE, depth - MIN_ROOM_SIDE - HALL_WIDTH));
        let a = Rect::new(0.0, 0.0, width, mid);
        let h = Rect::new(0.0, mid, width, mid + HALL_WIDTH);
        let b = Rect::new(0.0, mid + HALL_WIDTH, width, depth);
        let rest = n_rooms - 1;
        let na = (rest / 2).max(1);
        let mut part = partition(rng, vec![a], na);
        part.extend(partition(rng, vec![b], rest - na));
        hall = Some(h);
        rects = part;
    } else {
        rects.extend(partition(rng, vec![bounds], n_rooms));
    }

    // Kinds: largest is the living room, smallest the bathroom, then kitchen, bedroom, and the rest.
    rects.sort_by(|a, b| b.area().total_cmp(&a.area()));
    let mut kinds = vec![RoomKind::LivingRoom];
    let mut others = vec![RoomKind::DiningRoom, RoomKind::Office];
    others.shuffle(rng);
    let mut middle = vec![RoomKind::Kitchen, RoomKind::Bedroom];
    middle.extend(others);
    middle.extend([
        RoomKind::Bedroom,
        RoomKind::Bathroom,
        RoomKind::Bedroom,
        RoomKind::Office,
    ]);
    let n_middle = rects.len().saturating_sub(2);
    kinds.extend(middle.into_iter().cycle().take(n_middle));
    if rects.len() >= 2 {
        kinds.push(RoomKind::Bathroom);
    }
    let mut rooms: Vec<Room> = rects
        .into_iter()
        .zip(kinds)
        .map(|(rect, kind)| Room { kind, rect })
        .collect();
    if let Some(h) = hall {
        rooms.push(Room {
            kind: RoomKind::Hallway,
            rect: h,
        });
    }

    let doors = place_doors(rng, &rooms);
    let walls = build_walls(&rooms, &doors);
    Plan {
        bounds,
        rooms,
        doors,
        walls,
    }
}

fn place_doors(rng: &mut impl Rng, rooms: &[Room]) -> Vec<Door> {
    let min_len = DOOR_WIDTH + 0.6;
    let mut adjacency = Vec::new();
    for i in 0..rooms.len() {
        for j in i + 1..rooms.len() {
            if let Some(w) = shared_wall(&rooms[i].rect, &rooms[j].rect, min_len) {
                adjacency.push((i, j, w));
            }
        }
    }
    // A random spanning tree grown from the hallway (or the living room), the hub rooms first.
    let hub = |k: RoomKind| matches!(k, RoomKind::Hallway | RoomKind::LivingRoom);
    let root = rooms
        .iter()
        .position(|r| r.kind == RoomKind::Hallway)
        .unwrap_or(0);
    let mut connected = vec![false; rooms.len()];
    connected[root] = true;
    let mut chosen = Vec::new();
    adjacency.shuffle(rng);
    loop {
        let frontier: Vec<usize> = (0..adjacency.len())
            .filter(|&e| connected[adjacency[e].0] != connected[adjacency[e].1])
            .collect();
        if frontier.is_empty() {
            break;
        }
        let best = frontier
            .iter()
            .copied()
            .max_by_key(|&e| {
                let (i, j, _) = adjacency[e];
                let inside = if connected[i] { i } else { j };
                let outside = if connected[i] { j } else { i };
                // Prefer leaving from hubs; never leave from a bathroom.
                (hub(rooms[inside].kind) as u8) * 2
                    + (rooms[inside].kind != RoomKind::Bathroom) as u8
                    + (rooms[outside].kind != RoomKind::Hallway) as u8
            })
            .expect("non-empty frontier");
        let (i, j, _) = adjacency[best];
        connected[i] = true;
        connected[j] = true;
        chosen.push(best);
    }
    // A few extra doors between rooms other than bathrooms.
    for (e, &(i, j, _)) in adjacency.iter().enumerate() {
        let bath = rooms[i].kind == RoomKind::Bathroom || rooms[j].kind == RoomKind::Bathroom;
        if !chosen.contains(&e) && !bath && rng.random_bool(0.25) {
            chosen.push(e);
        }
    }
    chosen.sort();
    chosen
        .into_iter()
        .map(|e| {
            let (i, j, (vertical_wall, c, lo, hi)) = adjacency[e];
            let margin = DOOR_WIDTH / 2.0 + 0.3;
            let along = snap(rng.random_range(lo + margin..=(hi - margin).max(lo + margin)));
            let center = if vertical_wall {
                [c, along]
            } else {
                [along, c]
            };
            Door {
                vertical_wall,
                center,
                width: DOOR_WIDTH,
                rooms: (i, j),
            }
        })
        .collect()
}

/// Merges room edges into wall lines and cuts the doorways out of them.
fn build_walls(rooms: &[Room], doors: &[Door]) -> Vec<Wall> {
    // Collect (vertical, coordinate) -> intervals.
    let mut lines: Vec<(bool, f32, f32, f32)> = Vec::new();
    for r in rooms {
        let q = r.rect;
        lines.push((true, q.x0, q.y0, q.y1));
        lines.push((true, q.x1, q.y0, q.y1));
        lines.push((false, q.y0, q.x0, q.x1));
        lines.push((false, q.y1, q.x0, q.x1));
    }
    lines.sort_by(|a, b| {
        (a.0, a.1, a.2)
            .partial_cmp(&(b.0, b.1, b.2))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    let mut merged: Vec<(bool, f32, f32, f32)> = Vec::new();
    for l in lines {
        if let Some(m) = merged.last_mut()
            && m.0 == l.0
            && (m.1 - l.1).abs() < 1e-3
            && l.2 <= m.3 + 1e-3
        {
            m.3 = m.3.max(l.3);
            continue;
        }
        merged.push(l);
    }
    let t = WALL_THICKNESS / 2.0;
    let mut walls = Vec::new();
    for (vertical, c, lo, hi) in merged {
        // Extend to close the corners, then subtract the doorways on this line.
        let mut pieces = vec![(lo - t, hi + t)];
        for d in doors.iter().filter(|d| d.vertical_wall == vertical) {
            let (dc, along) = if vertical {
                (d.center[0], d.center[1])
            } else {
                (d.center[1], d.center[0])
            };
            if (dc - c).abs() > 1e-3 {
                continue;
            }
            let (g0, g1) = (along - d.width / 2.0, along + d.width / 2.0);
            pieces = pieces
                .into_iter()
                .flat_map(|(a, b)| {
                    if g1 <= a || g0 >= b {
                        vec![(a, b)]
                    } else {
                        [(a, g0), (g1, b)]
                            .into_iter()
                            .filter(|(p, q)| q - p > 1e-3)
                            .collect()
                    }
                })
                .collect();
            let lintel = if vertical {
                Rect::new(c - t, g0, c + t, g1)
            } else {
                Rect::new(g0, c - t, g1, c + t)
            };
            walls.push(Wall {
                rect: lintel,
                z0: DOOR_HEIGHT,
                z1: WALL_HEIGHT,
            });
        }
        for (a, b) in pieces {
            let rect = if vertical {
                Rect::new(c - t, a, c + t, b)
            } else {
                Rect::new(a, c - t, b, c + t)
            };
            walls.push(Wall {
                rect,
                z0: 0.0,
                z1: WALL_HEIGHT,
            });
        }
    }
    walls
}

impl Plan {
    /// The room whose rectangle holds `p` (between wall centre lines).
    pub fn room_at(&self, p: [f32; 2]) -> Option<usize> {
        self.rooms.iter().position(|r| r.rect.contains(p))
    }

    /// True when the room edge (vertical, coordinate) lies on the house's outline.
    pub fn is_exterior(&self, vertical: bool, c: f32) -> bool {
        let b = &self.bounds;
        if vertical {
            (c - b.x0).abs() < 1e-3 || (c - b.x1).abs() < 1e-3
        } else {
            (c - b.y0).abs() < 1e-3 || (c - b.y1).abs() < 1e-3
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distance_to_segment_by_hand() {
        let r = Rect::new(0.0, 0.0, 1.0, 1.0);
        let close = |x: f32, y: f32| (x - y).abs() < 1e-6;
        // Through it, and touching it.
        assert_eq!(r.distance_to_segment([-1.0, 0.5], [2.0, 0.5]), 0.0);
        assert_eq!(r.distance_to_segment([-1.0, 1.0], [2.0, 1.0]), 0.0);
        // Beside a face, nearest at an end: (1.5, 0.5) is 0.5 from the face x = 1.
        assert!(close(r.distance_to_segment([1.5, 0.5], [3.0, 0.5]), 0.5));
        // Along a face, 0.25 off it.
        assert!(close(
            r.distance_to_segment([-1.0, 1.25], [2.0, 1.25]),
            0.25
        ));
        // Past the corner (1, 1) on the line x + y = 3.1: 1.1 / sqrt(2) from it, while both ends
        // are farther (hypot(0.1, 1)).
        assert!(close(
            r.distance_to_segment([1.1, 2.0], [2.0, 1.1]),
            1.1 / 2f32.sqrt()
        ));
        assert!(close(r.distance_to([1.1, 2.0]), 0.1f32.hypot(1.0)));
        assert_eq!(r.distance_to([0.5, 0.5]), 0.0);
        // Touching only at the corner (1, 1); an end inside; a walk of no length.
        assert_eq!(r.distance_to_segment([0.0, 2.0], [2.0, 0.0]), 0.0);
        assert_eq!(r.distance_to_segment([0.5, 0.5], [3.0, 3.0]), 0.0);
        assert!(close(r.distance_to_segment([1.3, 1.4], [1.3, 1.4]), 0.5));
    }
}

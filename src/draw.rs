//! A small raster canvas for top-down plots (floor plans, maps, routes): world metres to pixels with
//! y up, filled rectangles, thick and dashed lines, discs.

use image::{Rgb, RgbImage};

/// A canvas over the world rectangle `[x0, x1] x [y0, y1]` at `scale` pixels per metre.
pub struct Canvas {
    pub image: RgbImage,
    x0: f32,
    y1: f32,
    scale: f32,
}

/// One storey's panel of a [`Canvas::over_storeys`] plot.
pub struct Panel {
    /// The storey's viewpoints (indices): on its level, and on the flights below and above it.
    pub storey: Storey,
    /// Each viewpoint's position on this panel (world coordinates shifted by `shift` in x), for
    /// the members; other viewpoints are `None`.
    pub pos: Vec<Option<[f32; 2]>>,
    /// How far this panel is shifted right of the viewpoints' own positions (m), and the range
    /// of world x it covers in the canvas.
    pub shift: f32,
    pub x_range: (f32, f32),
    pub label: Option<String>,
}

impl Panel {
    fn new(storey: Storey, pos: &[[f32; 2]], shift: f32, x_range: (f32, f32)) -> Self {
        let mut shifted = vec![None; pos.len()];
        for &i in storey.level.iter().chain(&storey.flights) {
            shifted[i] = Some([pos[i][0] + shift, pos[i][1]]);
        }
        Self {
            storey,
            pos: shifted,
            shift,
            x_range,
            label: None,
        }
    }

    /// The positions of both ends of an edge when both are on this panel.
    pub fn edge(&self, i: usize, j: usize) -> Option<([f32; 2], [f32; 2])> {
        self.pos[i].zip(self.pos[j])
    }
}

/// How far apart (m) the floors of one level may lie: a step, as the mapper's `floor_max_step`.
const LEVEL_STEP: f64 = 0.25;
/// A level of at least this many viewpoints is a storey; fewer stand on a flight of stairs.
const STOREY_MIN: usize = 3;

/// One storey of [`storeys`].
#[derive(Clone, Debug, PartialEq)]
pub struct Storey {
    /// The lowest floor of its level (m).
    pub floor: f64,
    /// The viewpoints on its level.
    pub level: Vec<usize>,
    /// The viewpoints on flights of stairs below or above it.
    pub flights: Vec<usize>,
}

/// The storeys of viewpoints standing on `floors` (heights, m), lowest first: floors sorted, each
/// within [`LEVEL_STEP`] of the previous makes one level; a level of at least [`STOREY_MIN`]
/// viewpoints is a storey (all of them one storey when fewer than two are), and a viewpoint of
/// any other level, on a flight, belongs to the storeys below and above it.
pub fn storeys(floors: &[f64]) -> Vec<Storey> {
    let mut order: Vec<usize> = (0..floors.len()).collect();
    order.sort_by(|&a, &b| floors[a].total_cmp(&floors[b]));
    let mut levels: Vec<Vec<usize>> = Vec::new();
    for &i in &order {
        match levels.last_mut() {
            Some(l) if floors[i] - floors[*l.last().unwrap_or(&i)] <= LEVEL_STEP => l.push(i),
            _ => levels.push(vec![i]),
        }
    }
    let (storeys, between): (Vec<Vec<usize>>, Vec<Vec<usize>>) =
        levels.into_iter().partition(|l| l.len() >= STOREY_MIN);
    if storeys.len() <= 1 {
        return vec![Storey {
            floor: floors.iter().copied().fold(f64::INFINITY, f64::min),
            level: (0..floors.len()).collect(),
            flights: Vec::new(),
        }];
    }
    let mut out: Vec<Storey> = storeys
        .into_iter()
        .map(|mut level| {
            let floor = floors[level[0]];
            level.sort_unstable();
            Storey {
                floor,
                level,
                flights: Vec::new(),
            }
        })
        .collect();
    for i in between.into_iter().flatten() {
        let below = out.iter().rposition(|s| s.floor < floors[i]);
        let above = out.iter().position(|s| s.floor > floors[i]);
        for k in [below, above].into_iter().flatten() {
            out[k].flights.push(i);
        }
    }
    for s in &mut out {
        s.flights.sort_unstable();
    }
    out
}

/// The lowest and highest x and y of `points`.
fn extent(points: &[[f32; 2]]) -> ([f32; 2], [f32; 2]) {
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for p in points {
        for a in 0..2 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo, hi)
}

impl Canvas {
    /// A white canvas covering `bounds` (x0, y0, x1, y1) with a margin of `margin` metres.
    pub fn new(bounds: [f32; 4], scale: f32, margin: f32) -> Self {
        let [x0, y0, x1, y1] = bounds;
        let w = ((x1 - x0 + 2.0 * margin) * scale).ceil().max(1.0) as u32;
        let h = ((y1 - y0 + 2.0 * margin) * scale).ceil().max(1.0) as u32;
        Self {
            image: RgbImage::from_pixel(w, h, Rgb([255, 255, 255])),
            x0: x0 - margin,
            y1: y1 + margin,
            scale,
        }
    }

    /// A canvas over viewpoints seen from above (60 pixels a metre, 1 m margin) and their
    /// positions `[x, y]`, in order.
    pub fn over_viewpoints(viewpoints: &[crate::matterport::Viewpoint]) -> (Self, Vec<[f32; 2]>) {
        let pos: Vec<[f32; 2]> = viewpoints
            .iter()
            .map(|v| [v.pose[3] as f32, v.pose[7] as f32])
            .collect();
        let (lo, hi) = extent(&pos);
        (Self::new([lo[0], lo[1], hi[0], hi[1]], 60.0, 1.0), pos)
    }

    /// A canvas over viewpoints seen from above, one panel per storey side by side (left to
    /// right from the lowest, 1 m apart, each with a caption for [`Canvas::captions`]), and the storeys ([`storeys`]) with
    /// their members' positions in the canvas's world coordinates. One storey: the canvas of
    /// [`Canvas::over_viewpoints`], uncaptioned.
    pub fn over_storeys(viewpoints: &[crate::matterport::Viewpoint]) -> (Self, Vec<Panel>) {
        let (single, pos) = Self::over_viewpoints(viewpoints);
        let floors: Vec<f64> = viewpoints
            .iter()
            .map(|v| v.position()[2] - v.height)
            .collect();
        let levels = storeys(&floors);
        if levels.len() <= 1 {
            let all = (f32::NEG_INFINITY, f32::INFINITY);
            let panel = Panel::new(
                levels.into_iter().next().unwrap_or(Storey {
                    floor: 0.0,
                    level: Vec::new(),
                    flights: Vec::new(),
                }),
                &pos,
                0.0,
                all,
            );
            return (single, vec![panel]);
        }
        let (lo, hi) = extent(&pos);
        const GAP: f32 = 1.0;
        let (margin, width) = (1.0, hi[0] - lo[0] + 2.0);
        let n = levels.len() as f32;
        let bounds = [
            lo[0],
            lo[1],
            lo[0] + n * width - 2.0 + (n - 1.0) * GAP,
            hi[1],
        ];
        let canvas = Self::new(bounds, 60.0, margin);
        let panels: Vec<Panel> = levels
            .into_iter()
            .enumerate()
            .map(|(k, storey)| {
                let shift = k as f32 * (width + GAP);
                let start = lo[0] - margin + shift;
                let label = format!("storey {} (floor {:.1} m)", k + 1, storey.floor);
                let mut panel = Panel::new(storey, &pos, shift, (start, start + width + GAP));
                panel.label = Some(label);
                panel
            })
            .collect();
        (canvas, panels)
    }

    /// Writes each panel's caption in its top left corner, on white (last, over the plot).
    pub fn captions(&mut self, panels: &[Panel]) {
        for p in panels {
            if let Some(label) = &p.label {
                let (x, _) = self.to_px([p.x_range.0, 0.0]);
                let (x, w) = (x as i64 + 6, label.chars().count() as i64 * 12 + 8);
                for dy in 0..22 {
                    for dx in 0..w {
                        self.put(x - 4 + dx, 2 + dy, [255, 255, 255]);
                    }
                }
                crate::font::draw_text(&mut self.image, x, 6, label, [0, 0, 0], 2);
            }
        }
    }

    /// Paints every pixel whose world point (the pixel's centre) `color` gives a colour for.
    pub fn paint(&mut self, color: impl Fn([f32; 2]) -> Option<[u8; 3]> + Sync) {
        use rayon::prelude::*;
        let (w, x0, y1, scale) = (self.image.width() as usize, self.x0, self.y1, self.scale);
        let buf: &mut [u8] = &mut self.image;
        buf.par_chunks_mut(w * 3).enumerate().for_each(|(y, row)| {
            for x in 0..w {
                let p = [x0 + (x as f32 + 0.5) / scale, y1 - (y as f32 + 0.5) / scale];
                if let Some(c) = color(p) {
                    row[x * 3..x * 3 + 3].copy_from_slice(&c);
                }
            }
        });
    }

    /// Pixel coordinates of a world point.
    pub fn to_px(&self, p: [f32; 2]) -> (f32, f32) {
        ((p[0] - self.x0) * self.scale, (self.y1 - p[1]) * self.scale)
    }

    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.image.width() && (y as u32) < self.image.height() {
            self.image.put_pixel(x as u32, y as u32, Rgb(c));
        }
    }

    /// Fills the world rectangle `[x0, y0, x1, y1]`.
    pub fn fill_rect(&mut self, r: [f32; 4], c: [u8; 3]) {
        let (ax, ay) = self.to_px([r[0], r[3]]);
        let (bx, by) = self.to_px([r[2], r[1]]);
        for y in ay.floor() as i64..=by.ceil() as i64 - 1 {
            for x in ax.floor() as i64..=bx.ceil() as i64 - 1 {
                self.put(x, y, c);
            }
        }
    }

    /// A filled disc of `radius` pixels at a world point.
    pub fn disc(&mut self, p: [f32; 2], radius: f32, c: [u8; 3]) {
        let (cx, cy) = self.to_px(p);
        let r = radius.ceil() as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                if (dx * dx + dy * dy) as f32 <= radius * radius {
                    self.put(cx as i64 + dx, cy as i64 + dy, c);
                }
            }
        }
    }

    /// A line `width` pixels wide between world points; `dash` pixels on and off when given.
    pub fn line(&mut self, a: [f32; 2], b: [f32; 2], width: f32, c: [u8; 3], dash: Option<f32>) {
        let (ax, ay) = self.to_px(a);
        let (bx, by) = self.to_px(b);
        let len = ((bx - ax).powi(2) + (by - ay).powi(2)).sqrt();
        let steps = (len * 2.0).ceil().max(1.0) as usize;
        let r = (width / 2.0).max(0.5);
        for i in 0..=steps {
            let t = i as f32 / steps as f32;
            if let Some(d) = dash
                && ((t * len / d) as usize) % 2 == 1
            {
                continue;
            }
            let (x, y) = (ax + (bx - ax) * t, ay + (by - ay) * t);
            let ri = r.ceil() as i64;
            for dy in -ri..=ri {
                for dx in -ri..=ri {
                    if (dx * dx + dy * dy) as f32 <= r * r {
                        self.put(x.round() as i64 + dx, y.round() as i64 + dy, c);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn storeys_are_levels_of_three_and_a_flights_stops_belong_to_both_around_it() {
        // Ground floor 0 (one viewpoint 0.1 higher: the same level), two stops on a flight (0.93,
        // 1.86), the floor above at 2.6; two viewpoints alone at 5.2 are no storey of their own.
        let floors = [0.0, 2.6, 0.1, 0.93, 0.0, 2.6, 1.86, 2.6, 5.2, 5.2];
        let s = storeys(&floors);
        assert_eq!(s.len(), 2);
        assert_eq!((s[0].floor, s[0].level.clone()), (0.0, vec![0, 2, 4]));
        assert_eq!((s[1].floor, s[1].level.clone()), (2.6, vec![1, 5, 7]));
        assert_eq!(s[0].flights, vec![3, 6]);
        assert_eq!(s[1].flights, vec![3, 6, 8, 9]);
        // One level: one storey of everyone, as is a scan with a single level of three.
        let flat = storeys(&[0.0, 0.2, 0.35, 0.5]);
        assert_eq!(flat.len(), 1);
        assert_eq!(flat[0].level, vec![0, 1, 2, 3]);
        assert_eq!(storeys(&[0.0, 0.0, 0.0, 1.0]).len(), 1);
    }
}

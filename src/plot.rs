//! Line charts as PNG (training curves): panels side by side, each with its axes, tick labels,
//! series and legend, drawn with [`crate::font`].

use image::{Rgb, RgbImage};

use crate::font::{draw_text, text_width};

/// One panel: a y-axis label and named series of (x, y) points.
pub struct Panel {
    pub y_label: String,
    pub series: Vec<(String, Vec<f64>, Vec<f64>)>,
}

/// A figure of panels sharing an x-axis label.
pub struct Chart {
    pub title: String,
    pub x_label: String,
    pub panels: Vec<Panel>,
}

const COLORS: [[u8; 3]; 4] = [[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40]];
const PANEL_W: u32 = 460;
const PANEL_H: u32 = 340;
/// Points on the image (x, y in pixels).
type Pixels = Vec<(f64, f64)>;
/// A series of more points than this is drawn as faint dots under its moving average ...
const SMOOTH_ABOVE: usize = 200;
/// ... over the points within this fraction of the series' length of each (1 / 80 either side).
const SMOOTH_REACH: usize = 80;

/// The moving average of `v` over the points within `half` places of each (fewer at the ends,
/// where it takes what there is).
fn moving_average(v: &[f64], half: usize) -> Vec<f64> {
    (0..v.len())
        .map(|i| {
            let s = &v[i.saturating_sub(half)..(i + half + 1).min(v.len())];
            s.iter().sum::<f64>() / s.len() as f64
        })
        .collect()
}

/// Where a legend of `w` x `h` pixels goes: the corner of `area` ([x0, y0, x1, y1]) whose box
/// covers the fewest of the `drawn` pixels; top right, then top left, bottom right and bottom
/// left on a tie.
fn legend_corner(drawn: &[(f64, f64)], area: [i64; 4], w: i64, h: i64) -> (i64, i64) {
    let [x0, y0, x1, y1] = area;
    // A legend larger than the area starts at its top left and runs over.
    let (right, bottom) = ((x1 - w).max(x0), (y1 - h).max(y0));
    let corners = [(right, y0), (x0, y0), (right, bottom), (x0, bottom)];
    let covered = |&(cx, cy): &(i64, i64)| {
        drawn
            .iter()
            .filter(|&&(x, y)| {
                let (x, y) = (x.round() as i64, y.round() as i64);
                (cx..cx + w).contains(&x) && (cy..cy + h).contains(&y)
            })
            .count()
    };
    // `min_by_key` keeps the first of equal keys: the order above breaks ties.
    *corners.iter().min_by_key(|c| covered(c)).unwrap()
}

/// "Nice" tick values covering `[lo, hi]` (steps of 1, 2 or 5 times a power of ten).
pub fn ticks(lo: f64, hi: f64, target: usize) -> Vec<f64> {
    if hi <= lo || !lo.is_finite() || !hi.is_finite() {
        return vec![lo];
    }
    let raw = (hi - lo) / target.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn label(v: f64) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    // The fewest digits that still name the tick (1.5E4, not 2E4; 0.012, not 0.01): in exponent
    // form outside 0.01 to 1000, in decimals inside.
    let exponent = !(0.01..1000.0).contains(&a);
    let digits = |p: usize| {
        if exponent {
            format!("{v:.p$E}")
        } else {
            format!("{v:.p$}")
        }
    };
    (0..6)
        .map(digits)
        .find(|s| s.parse::<f64>().is_ok_and(|x| (x - v).abs() <= 1e-9 * a))
        .unwrap_or_else(|| digits(6))
}

impl Chart {
    pub fn render(&self) -> RgbImage {
        let n = self.panels.len().max(1) as u32;
        let mut img = RgbImage::from_pixel(n * PANEL_W, PANEL_H + 30, Rgb([255, 255, 255]));
        draw_text(&mut img, 10, 8, &self.title, [0, 0, 0], 2);
        for (i, p) in self.panels.iter().enumerate() {
            self.panel(&mut img, i as u32 * PANEL_W, 30, p);
        }
        img
    }

    fn panel(&self, img: &mut RgbImage, ox: u32, oy: u32, p: &Panel) {
        let (left, right, top, bottom) = (70.0, 15.0, 20.0, 45.0);
        let (w, h) = (PANEL_W as f64 - left - right, PANEL_H as f64 - top - bottom);
        let finite = |v: &&f64| v.is_finite();
        let xs: Vec<f64> = p
            .series
            .iter()
            .flat_map(|s| s.1.iter())
            .filter(finite)
            .copied()
            .collect();
        let ys: Vec<f64> = p
            .series
            .iter()
            .flat_map(|s| s.2.iter())
            .filter(finite)
            .copied()
            .collect();
        let range = |v: &[f64]| {
            let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            if !lo.is_finite() {
                (0.0, 1.0)
            } else if hi - lo < 1e-12 {
                (lo - 0.5, hi + 0.5)
            } else {
                (lo, hi)
            }
        };
        let (x0, x1) = range(&xs);
        let (y0, y1) = range(&ys);
        let pad = (y1 - y0) * 0.05;
        let (y0, y1) = (y0 - pad, y1 + pad);
        let px = |x: f64| ox as f64 + left + (x - x0) / (x1 - x0) * w;
        let py = |y: f64| oy as f64 + top + (y1 - y) / (y1 - y0) * h;
        let grey = [200, 200, 200];
        let black = [0, 0, 0];
        for t in ticks(y0, y1, 5) {
            let y = py(t);
            hline(img, px(x0), px(x1), y, grey);
            let s = label(t);
            draw_text(
                img,
                (px(x0) - 6.0) as i64 - text_width(&s, 1) as i64,
                y as i64 - 3,
                &s,
                black,
                1,
            );
        }
        for t in ticks(x0, x1, 6) {
            let x = px(t);
            vline(img, x, py(y0), py(y1), grey);
            let s = label(t);
            draw_text(
                img,
                x as i64 - text_width(&s, 1) as i64 / 2,
                py(y0) as i64 + 6,
                &s,
                black,
                1,
            );
        }
        hline(img, px(x0), px(x1), py(y0), black);
        vline(img, px(x0), py(y0), py(y1), black);
        let xl = &self.x_label;
        draw_text(
            img,
            (px((x0 + x1) / 2.0)) as i64 - text_width(xl, 1) as i64 / 2,
            py(y0) as i64 + 22,
            xl,
            black,
            1,
        );
        draw_text(img, ox as i64 + 6, oy as i64 + 4, &p.y_label, black, 1);
        // Each series' points on the panel; a dense one (a loss logged every few steps) is drawn
        // as faint dots under its moving average, so the trend shows through the noise.
        let series: Vec<(&str, [u8; 3], Pixels)> = p
            .series
            .iter()
            .enumerate()
            .map(|(k, (name, sx, sy))| {
                let pts = sx
                    .iter()
                    .zip(sy)
                    .filter(|(a, b)| a.is_finite() && b.is_finite())
                    .map(|(&a, &b)| (px(a), py(b)))
                    .collect();
                (name.as_str(), COLORS[k % COLORS.len()], pts)
            })
            .collect();
        let mut drawn = Vec::new(); // every plotted pixel, for the legend's place
        // The dense series' faint dots first, every one, so that no cloud covers a line.
        let dense = |pts: &Pixels| pts.len() > SMOOTH_ABOVE;
        for (_, c, pts) in series.iter().filter(|s| dense(&s.2)) {
            let faint = c.map(|v| (v as u16 + 2 * 255).div_ceil(3) as u8);
            for &(x, y) in pts {
                dot1(img, x, y, faint);
            }
            drawn.extend(pts.iter().copied());
        }
        for (_, c, pts) in &series {
            let line = if dense(pts) {
                let ys: Vec<f64> = pts.iter().map(|q| q.1).collect();
                let mean = moving_average(&ys, pts.len().div_ceil(SMOOTH_REACH));
                pts.iter().zip(mean).map(|(q, y)| (q.0, y)).collect()
            } else {
                for &(x, y) in pts {
                    dot(img, x, y, *c);
                }
                pts.clone()
            };
            for seg in line.windows(2) {
                drawn.extend(segment(img, seg[0], seg[1], *c));
            }
            drawn.extend(line.iter().copied());
        }
        let legend_w = 18
            + series
                .iter()
                .map(|(name, ..)| text_width(name, 1) as i64)
                .max()
                .unwrap_or(0);
        let legend_h = 12 * series.len() as i64;
        let area = [
            ox as i64 + left as i64 + 8,
            oy as i64 + top as i64 + 6,
            ox as i64 + PANEL_W as i64 - right as i64 - 8,
            oy as i64 + top as i64 + h as i64 - 6,
        ];
        let (lx, ly) = legend_corner(&drawn, area, legend_w, legend_h);
        for (k, (name, c, _)) in series.iter().enumerate() {
            let ly = ly + 12 * k as i64;
            for d in 0..14 {
                dot1(img, (lx + d) as f64, (ly + 3) as f64, *c);
            }
            draw_text(img, lx + 18, ly, name, black, 1);
        }
    }
}

fn dot1(img: &mut RgbImage, x: f64, y: f64, c: [u8; 3]) {
    let (x, y) = (x.round() as i64, y.round() as i64);
    if x >= 0 && y >= 0 && (x as u32) < img.width() && (y as u32) < img.height() {
        img.put_pixel(x as u32, y as u32, Rgb(c));
    }
}

fn dot(img: &mut RgbImage, x: f64, y: f64, c: [u8; 3]) {
    for dy in -2..=2 {
        for dx in -2..=2 {
            if dx * dx + dy * dy <= 4 {
                dot1(img, x + dx as f64, y + dy as f64, c);
            }
        }
    }
}

/// Draws a two-pixel line from `a` to `b` and returns the points it drew along.
fn segment(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), c: [u8; 3]) -> Pixels {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()) * 2.0)
        .ceil()
        .max(1.0) as usize;
    (0..=n)
        .map(|i| {
            let t = i as f64 / n as f64;
            let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
            dot1(img, x, y, c);
            dot1(img, x, y + 1.0, c);
            (x, y)
        })
        .collect()
}

fn hline(img: &mut RgbImage, x0: f64, x1: f64, y: f64, c: [u8; 3]) {
    for x in x0.round() as i64..=x1.round() as i64 {
        dot1(img, x as f64, y, c);
    }
}

fn vline(img: &mut RgbImage, x: f64, y0: f64, y1: f64, c: [u8; 3]) {
    let (a, b) = (y0.min(y1), y0.max(y1));
    for y in a.round() as i64..=b.round() as i64 {
        dot1(img, x, y as f64, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_round_and_inside() {
        let t = ticks(0.0, 1.0, 5);
        assert_eq!(t.len(), 6);
        assert!(
            t.iter()
                .enumerate()
                .all(|(i, v)| (v - 0.2 * i as f64).abs() < 1e-12)
        );
        assert_eq!(ticks(3.2, 17.9, 3), [5.0, 10.0, 15.0]);
        assert_eq!(ticks(1.0, 1.0, 5), [1.0]);
    }

    #[test]
    fn labels_keep_the_digits_a_tick_needs() {
        assert_eq!(label(5000.0), "5E3");
        assert_eq!(label(15000.0), "1.5E4");
        assert_eq!(label(0.0025), "2.5E-3");
        assert_eq!(label(2.5), "2.5");
        assert_eq!(label(0.25), "0.25");
        assert_eq!(label(0.5), "0.5");
        assert_eq!(label(0.012), "0.012");
        assert_eq!(label(0.1 * 3.0), "0.3");
        assert_eq!(label(250.0), "250");
        assert_eq!(label(0.0), "0");
    }

    #[test]
    fn moving_average_takes_what_there_is_at_the_ends() {
        let v = [1.0, 2.0, 6.0, 3.0, 8.0];
        assert_eq!(
            moving_average(&v, 1),
            [1.5, 3.0, 11.0 / 3.0, 17.0 / 3.0, 5.5]
        );
        assert_eq!(
            moving_average(&v, 2),
            [3.0, 3.0, 4.0, 19.0 / 4.0, 17.0 / 3.0]
        );
        assert_eq!(moving_average(&[4.0, 5.0], 0), [4.0, 5.0]);
        assert!(moving_average(&[], 3).is_empty());
    }

    #[test]
    fn the_legend_goes_to_the_emptiest_corner() {
        let area = [0, 0, 100, 100];
        // Nothing drawn: top right.
        assert_eq!(legend_corner(&[], area, 20, 10), (80, 0));
        // A curve through the top right and the top left: bottom right.
        let drawn = [(90.0, 5.0), (5.0, 5.0), (50.0, 50.0)];
        assert_eq!(legend_corner(&drawn, area, 20, 10), (80, 90));
        // Every corner but the bottom left taken.
        let drawn = [(90.0, 5.0), (5.0, 5.0), (90.0, 95.0), (50.0, 50.0)];
        assert_eq!(legend_corner(&drawn, area, 20, 10), (0, 90));
        // Larger than the area: from its top left, never left of or above it.
        assert_eq!(legend_corner(&[], area, 150, 120), (0, 0));
    }
}

//! The route picture: the map with the path drawn over it and, below, each keyword's view with the
//! chosen object boxed and named.

use image::{Rgb, RgbImage, imageops};

use super::Guidance;
use crate::draw::Canvas;
use crate::font::draw_text;
use crate::matterport::Viewpoint;

const THUMB_W: u32 = 240;
const THUMB_H: u32 = 180;

/// Draws the route, over the house's top-down picture when given, one panel per storey (a
/// flight's stops on the storeys below and above it). `view_image(viewpoint, view)`
/// gives a keyword's view (any size) or `None`.
pub fn render(
    viewpoints: &[Viewpoint],
    g: &Guidance,
    top: Option<&crate::mapper::floor::TopDown>,
    mut view_image: impl FnMut(&str, usize) -> Option<RgbImage>,
) -> RgbImage {
    let index = |id: &str| viewpoints.iter().position(|v| v.image_id == id);
    let (mut canvas, panels) = Canvas::over_storeys(viewpoints);
    if let Some(top) = top {
        crate::mapper::pipeline::paint_top_down(&mut canvas, top, &panels);
    }
    let path: Vec<usize> = g.path.iter().filter_map(|id| index(id)).collect();
    for panel in &panels {
        for (i, v) in viewpoints.iter().enumerate() {
            for j in i + 1..viewpoints.len() {
                if let Some((a, b)) = panel
                    .edge(i, j)
                    .filter(|_| v.unobstructed.get(j).copied().unwrap_or(false))
                {
                    canvas.line(a, b, 1.5, [190, 190, 190], None);
                }
            }
        }
        for w in path.windows(2) {
            if let Some((a, b)) = panel.edge(w[0], w[1]) {
                canvas.line(a, b, 4.0, [30, 90, 220], None);
            }
        }
        for p in panel.pos.iter().flatten() {
            canvas.disc(*p, 4.0, [120, 120, 120]);
        }
        for (k, &i) in path.iter().enumerate() {
            let Some(p) = panel.pos[i] else { continue };
            let color = if k == 0 {
                [40, 170, 60]
            } else if k + 1 == path.len() {
                [220, 40, 40]
            } else {
                [30, 90, 220]
            };
            canvas.disc(p, 7.0, color);
            let (x, y) = canvas.to_px(p);
            draw_text(
                &mut canvas.image,
                x as i64 + 9,
                y as i64 - 16,
                &(k + 1).to_string(),
                [0, 0, 0],
                2,
            );
        }
    }
    canvas.captions(&panels);
    let map = canvas.image;
    let shown: Vec<(usize, &super::Keyword)> = g
        .keywords
        .iter()
        .enumerate()
        .filter_map(|(k, kw)| kw.as_ref().map(|kw| (k, kw)))
        .collect();
    let per_row = 4u32;
    let rows = (shown.len() as u32).div_ceil(per_row);
    let width = map.width().max(per_row * (THUMB_W + 10) + 10);
    let height = map.height() + rows * (THUMB_H + 30) + 10;
    let mut out = RgbImage::from_pixel(width, height, Rgb([255, 255, 255]));
    imageops::overlay(&mut out, &map, 0, 0);
    for (n, (k, kw)) in shown.iter().enumerate() {
        let (col, row) = (n as u32 % per_row, n as u32 / per_row);
        let x = 10 + col * (THUMB_W + 10);
        let y = map.height() + 10 + row * (THUMB_H + 30);
        let label = format!("{} {} {}", k + 1, kw.object.name, kw.direction.word());
        draw_text(&mut out, x as i64, y as i64, &label, [0, 0, 0], 1);
        if let Some(img) = view_image(&kw.viewpoint, kw.view) {
            let (sx, sy) = (
                THUMB_W as f64 / img.width() as f64,
                THUMB_H as f64 / img.height() as f64,
            );
            let mut thumb =
                imageops::resize(&img, THUMB_W, THUMB_H, imageops::FilterType::Triangle);
            let b = kw.object.bbox;
            let r = [b[0] * sx, b[1] * sy, (b[0] + b[2]) * sx, (b[1] + b[3]) * sy];
            rectangle(&mut thumb, r, [255, 220, 0]);
            imageops::overlay(&mut out, &thumb, x as i64, y as i64 + 12);
        }
    }
    out
}

/// A 2-pixel rectangle outline `[x0, y0, x1, y1]`.
pub fn rectangle(img: &mut RgbImage, r: [f64; 4], c: [u8; 3]) {
    let (w, h) = (img.width() as i64, img.height() as i64);
    let (x0, y0) = (r[0].round() as i64, r[1].round() as i64);
    let (x1, y1) = (r[2].round() as i64, r[3].round() as i64);
    let mut put = |x: i64, y: i64| {
        if x >= 0 && y >= 0 && x < w && y < h {
            img.put_pixel(x as u32, y as u32, Rgb(c));
        }
    };
    for t in 0..2 {
        for x in x0..=x1 {
            put(x, y0 + t);
            put(x, y1 - t);
        }
        for y in y0..=y1 {
            put(x0 + t, y);
            put(x1 - t, y);
        }
    }
}

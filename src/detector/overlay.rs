//! A picture of detections: boxes, half-transparent masks and class names over the image.

use image::{Rgb, RgbImage};

use super::Detection;

/// The colour of class `label` in overlays.
fn color(label: usize) -> [u8; 3] {
    const P: [[u8; 3]; 8] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
    ];
    P[label % P.len()]
}

/// Boxes, half-transparent masks and class names (`names[label - 1]`) over `img`.
pub fn overlay(img: &RgbImage, dets: &[Detection], names: &[String]) -> RgbImage {
    let mut out = img.clone();
    let w = img.width() as usize;
    for d in dets {
        let c = color(d.label);
        for (i, &p) in d.mask.iter().enumerate() {
            if p > 0.5 {
                let px = out.get_pixel_mut((i % w) as u32, (i / w) as u32);
                for (v, &ck) in px.0.iter_mut().zip(&c) {
                    *v = ((*v as u16 + ck as u16) / 2) as u8;
                }
            }
        }
    }
    for d in dets {
        let c = color(d.label);
        let b = d.bbox;
        crate::guide::route::rectangle(
            &mut out,
            [b[0] as f64, b[1] as f64, b[2] as f64, b[3] as f64],
            c,
        );
        let name = names
            .get(d.label.wrapping_sub(1))
            .map(String::as_str)
            .unwrap_or("?");
        let label = format!("{name} {:.2}", d.score);
        let (x, y) = (b[0].max(0.0) as i64 + 3, (b[1] as i64 - 10).max(0));
        let tw = crate::font::text_width(&label, 1) as i64;
        for yy in y..y + 9 {
            for xx in x - 1..x + tw + 1 {
                if xx >= 0 && yy >= 0 && (xx as u32) < out.width() && (yy as u32) < out.height() {
                    out.put_pixel(xx as u32, yy as u32, Rgb([0, 0, 0]));
                }
            }
        }
        crate::font::draw_text(&mut out, x, y + 1, &label, [255, 255, 255], 1);
    }
    out
}

//! COCO instances JSON (images, annotations, categories) and COCO's run-length mask encoding, in
//! pycocotools' exact conventions: masks run in column-major order starting with a run of zeros, and
//! the compressed form stores each count as the difference from the count two before, in 5-bit
//! groups offset by 48 (pycocotools `rleToString` / `rleFrString`).

use serde::{Deserialize, Serialize};

/// A run-length encoded binary mask.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Rle {
    pub height: u32,
    pub width: u32,
    /// Alternating run lengths, zeros first, column-major.
    pub counts: Vec<u32>,
}

impl Rle {
    /// Encodes a row-major mask of `width` x `height`.
    pub fn encode(mask: &[bool], width: u32, height: u32) -> Self {
        assert_eq!(mask.len(), (width * height) as usize, "mask size");
        let mut counts = Vec::new();
        let mut current = false;
        let mut run = 0u32;
        for x in 0..width as usize {
            for y in 0..height as usize {
                let v = mask[y * width as usize + x];
                if v != current {
                    counts.push(run);
                    run = 0;
                    current = v;
                }
                run += 1;
            }
        }
        counts.push(run);
        Self {
            height,
            width,
            counts,
        }
    }

    /// pycocotools' `frPoly`: the RLE of one polygon `[x0, y0, x1, y1, ...]` on an `h x w` image,
    /// rasterised as pycocotools does (the boundary walked at 5x resolution, its crossings of pixel
    /// centres' columns taken as run boundaries).
    pub fn from_polygon(xy: &[f64], height: u32, width: u32) -> Self {
        let (h, w) = (height as i64, width as i64);
        let k = xy.len() / 2;
        let scale = 5.0;
        let mut x: Vec<i64> = (0..k).map(|j| (scale * xy[2 * j] + 0.5) as i64).collect();
        let mut y: Vec<i64> = (0..k)
            .map(|j| (scale * xy[2 * j + 1] + 0.5) as i64)
            .collect();
        if k == 0 {
            return Self {
                height,
                width,
                counts: vec![height * width],
            };
        }
        x.push(x[0]);
        y.push(y[0]);
        let (mut u, mut v) = (Vec::new(), Vec::new());
        for j in 0..k {
            let (mut xs, mut xe, mut ys, mut ye) = (x[j], x[j + 1], y[j], y[j + 1]);
            let dx = (xe - xs).abs();
            let dy = (ys - ye).abs();
            let flip = (dx >= dy && xs > xe) || (dx < dy && ys > ye);
            if flip {
                std::mem::swap(&mut xs, &mut xe);
                std::mem::swap(&mut ys, &mut ye);
            }
            let s = if dx >= dy {
                (ye - ys) as f64 / dx as f64
            } else {
                (xe - xs) as f64 / dy as f64
            };
            if dx >= dy {
                for d in 0..=dx {
                    let t = if flip { dx - d } else { d };
                    u.push(t + xs);
                    v.push((ys as f64 + s * t as f64 + 0.5) as i64);
                }
            } else {
                for d in 0..=dy {
                    let t = if flip { dy - d } else { d };
                    v.push(t + ys);
                    u.push((xs as f64 + s * t as f64 + 0.5) as i64);
                }
            }
        }
        let mut a: Vec<u64> = Vec::new();
        for j in 1..u.len() {
            if u[j] == u[j - 1] {
                continue;
            }
            let xd = if u[j] < u[j - 1] { u[j] } else { u[j] - 1 } as f64;
            let xd = (xd + 0.5) / scale - 0.5;
            if xd.floor() != xd || xd < 0.0 || xd > (w - 1) as f64 {
                continue;
            }
            let yd = if v[j] < v[j - 1] { v[j] } else { v[j - 1] } as f64;
            let yd = ((yd + 0.5) / scale - 0.5).clamp(0.0, h as f64).ceil();
            a.push((xd as i64 * h + yd as i64) as u64);
        }
        a.push((h * w) as u64);
        a.sort_unstable();
        let mut p = 0u64;
        for e in a.iter_mut() {
            let t = *e;
            *e -= p;
            p = t;
        }
        let mut b: Vec<u32> = vec![a[0] as u32];
        let mut j = 1;
        while j < a.len() {
            if a[j] > 0 {
                b.push(a[j] as u32);
                j += 1;
            } else {
                j += 1;
                if j < a.len() {
                    if let Some(last) = b.last_mut() {
                        *last += a[j] as u32;
                    }
                    j += 1;
                }
            }
        }
        Self {
            height,
            width,
            counts: b,
        }
    }

    /// The union of masks of the same size (pycocotools' `merge`).
    pub fn union(masks: &[Rle]) -> Option<Self> {
        let first = masks.first()?;
        let (w, h) = (first.width, first.height);
        let mut bits = vec![false; (w * h) as usize];
        for m in masks {
            for (b, v) in bits.iter_mut().zip(m.decode()) {
                *b |= v;
            }
        }
        Some(Rle::encode(&bits, w, h))
    }

    /// Decodes into a row-major mask.
    pub fn decode(&self) -> Vec<bool> {
        let (w, h) = (self.width as usize, self.height as usize);
        let mut mask = vec![false; w * h];
        let mut i = 0usize;
        let mut value = false;
        for &c in &self.counts {
            for _ in 0..c {
                if i >= w * h {
                    break;
                }
                let (x, y) = (i / h, i % h);
                mask[y * w + x] = value;
                i += 1;
            }
            value = !value;
        }
        mask
    }

    /// The number of foreground pixels.
    pub fn area(&self) -> u64 {
        self.counts
            .iter()
            .skip(1)
            .step_by(2)
            .map(|&c| c as u64)
            .sum()
    }

    /// The bounding box `[x, y, w, h]` as pycocotools `toBbox` computes it.
    pub fn bbox(&self) -> [f64; 4] {
        let h = self.height as u64;
        let (mut xs, mut xe, mut ys, mut ye) = (u64::MAX, 0u64, u64::MAX, 0u64);
        let mut pos = 0u64;
        let mut any = false;
        for (k, &c) in self.counts.iter().enumerate() {
            let c = c as u64;
            if k % 2 == 1 && c > 0 {
                any = true;
                let (start, end) = (pos, pos + c - 1);
                let (x0, y0) = (start / h, start % h);
                let (x1, y1) = (end / h, end % h);
                xs = xs.min(x0);
                xe = xe.max(x1);
                if x0 < x1 {
                    // The run wraps a column: it covers the full height.
                    ys = 0;
                    ye = h - 1;
                } else {
                    ys = ys.min(y0);
                    ye = ye.max(y1);
                }
            }
            pos += c;
        }
        if !any {
            return [0.0; 4];
        }
        [
            xs as f64,
            ys as f64,
            (xe - xs + 1) as f64,
            (ye - ys + 1) as f64,
        ]
    }

    /// The compressed counts string.
    pub fn to_compressed(&self) -> String {
        let mut out = Vec::new();
        for i in 0..self.counts.len() {
            let mut x = self.counts[i] as i64;
            if i > 2 {
                x -= self.counts[i - 2] as i64;
            }
            loop {
                let mut c = (x & 0x1f) as u8;
                x >>= 5;
                let more = if c & 0x10 != 0 { x != -1 } else { x != 0 };
                if more {
                    c |= 0x20;
                }
                out.push(c + 48);
                if !more {
                    break;
                }
            }
        }
        String::from_utf8(out).expect("ASCII")
    }

    /// Parses a compressed counts string; `None` when it is malformed.
    pub fn from_compressed(s: &str, height: u32, width: u32) -> Option<Self> {
        let bytes = s.as_bytes();
        let mut counts: Vec<u32> = Vec::new();
        let mut p = 0;
        while p < bytes.len() {
            let mut x: i64 = 0;
            let mut k = 0;
            loop {
                let c = bytes.get(p)?.checked_sub(48)? as i64;
                if c > 0x3f || k > 12 {
                    return None;
                }
                x |= (c & 0x1f) << (5 * k);
                let more = c & 0x20 != 0;
                p += 1;
                k += 1;
                if !more {
                    if c & 0x10 != 0 {
                        x |= -1i64 << (5 * k);
                    }
                    break;
                }
            }
            let m = counts.len();
            if m > 2 {
                x += counts[m - 2] as i64;
            }
            counts.push(u32::try_from(x).ok()?);
        }
        let total: u64 = counts.iter().map(|&c| c as u64).sum();
        (total == height as u64 * width as u64).then_some(Self {
            height,
            width,
            counts,
        })
    }
}

/// A segmentation as COCO stores it: polygons, or RLE with compressed or uncompressed counts.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum Segmentation {
    Polygons(Vec<Vec<f64>>),
    Rle { size: [u32; 2], counts: RleCounts },
}

/// RLE counts: a compressed string or a plain list.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(untagged)]
pub enum RleCounts {
    Compressed(String),
    Plain(Vec<u32>),
}

impl Segmentation {
    /// The compressed-RLE segmentation of a mask.
    pub fn from_rle(rle: &Rle) -> Self {
        Segmentation::Rle {
            size: [rle.height, rle.width],
            counts: RleCounts::Compressed(rle.to_compressed()),
        }
    }
}

/// One COCO image record (extra fields say where a view comes from).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Image {
    pub id: u64,
    pub file_name: String,
    pub width: u32,
    pub height: u32,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viewpoint: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub heading_index: Option<u32>,
}

/// One COCO instance annotation.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Annotation {
    pub id: u64,
    pub image_id: u64,
    pub category_id: u32,
    pub bbox: [f64; 4],
    pub area: f64,
    pub iscrowd: u8,
    pub segmentation: Segmentation,
    /// A detector's confidence (detections only; ground truth has none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub score: Option<f64>,
}

/// One COCO category.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Category {
    pub id: u32,
    pub name: String,
    #[serde(default)]
    pub supercategory: String,
}

/// A COCO instances file.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Dataset {
    pub images: Vec<Image>,
    pub annotations: Vec<Annotation>,
    pub categories: Vec<Category>,
}

impl Dataset {
    /// The categories of the thesis's 43 classes, ids 1..=43.
    pub fn thesis_categories() -> Vec<Category> {
        crate::classes::CLASSES
            .iter()
            .enumerate()
            .map(|(i, name)| Category {
                id: i as u32 + 1,
                name: name.to_string(),
                supercategory: crate::classes::supercategory(name).into(),
            })
            .collect()
    }
}

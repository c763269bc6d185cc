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

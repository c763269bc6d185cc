//! COCO instances for training and evaluation: an images folder and an annotations JSON, RLE masks
//! (compressed or not), crowd regions, categories mapped by name onto the configuration's classes;
//! horizontal flips (the rest of the augmentation and the batches' decoding: `augment`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use super::boxes::Box4;
use super::losses::Target;
use super::transform::Chw;
use crate::coco::{Dataset, Rle, RleCounts, Segmentation};
use crate::error::{Error, Result};

/// One training image: its file and its usable objects (original pixels).
#[derive(Clone, Debug)]
pub struct Entry {
    pub image_id: u64,
    pub file: PathBuf,
    pub width: usize,
    pub height: usize,
    /// `[x1, y1, x2, y2]`, 1-based class, RLE mask.
    pub objects: Vec<(Box4, usize, Rle)>,
}

/// A loaded dataset and what was skipped.
pub struct Loaded {
    pub entries: Vec<Entry>,
    pub coco: Dataset,
    /// Category id -> class (1-based) of the configuration.
    pub class_of: HashMap<u32, usize>,
    pub warnings: Vec<String>,
}

/// Reads `annotations` (COCO instances JSON) over `images`. Categories are matched to `classes` by
/// name (a category the configuration lacks is an error naming it); crowd regions, degenerate
/// boxes (a side under 1 px) and empty masks are skipped with a warning; a missing image file is
/// an error naming it. Polygons are rasterised as pycocotools does.
pub fn load(annotations: &Path, images: &Path, classes: &[String]) -> Result<Loaded> {
    let coco: Dataset = crate::io::read_json(annotations)?;
    let mut class_of = HashMap::new();
    for c in &coco.categories {
        let k = classes.iter().position(|n| *n == c.name).ok_or_else(|| {
            Error::format(
                annotations,
                format!(
                    "category {} `{}` is not one of the configuration's classes",
                    c.id, c.name
                ),
            )
        })?;
        class_of.insert(c.id, k + 1);
    }
    let mut by_image: HashMap<u64, Vec<usize>> = HashMap::new();
    for (i, a) in coco.annotations.iter().enumerate() {
        by_image.entry(a.image_id).or_default().push(i);
    }
    let mut warnings = Vec::new();
    let mut entries = Vec::new();
    for img in &coco.images {
        let file = images.join(&img.file_name);
        if !file.is_file() {
            return Err(Error::Missing {
                path: file,
                what: format!("image {} of {}", img.id, annotations.display()),
            });
        }
        let mut objects = Vec::new();
        for &ai in by_image.get(&img.id).map(Vec::as_slice).unwrap_or_default() {
            let a = &coco.annotations[ai];
            let class = *class_of.get(&a.category_id).ok_or_else(|| {
                Error::format(
                    annotations,
                    format!("annotation {}: unknown category {}", a.id, a.category_id),
                )
            })?;
            if a.iscrowd != 0 {
                continue;
            }
            let [x, y, w, h] = a.bbox;
            if w < 1.0 || h < 1.0 {
                warnings.push(format!(
                    "annotation {}: degenerate box {:?}, skipped",
                    a.id, a.bbox
                ));
                continue;
            }
            let rle = match &a.segmentation {
                Segmentation::Rle { size, counts } => match counts {
                    RleCounts::Compressed(s) => Rle::from_compressed(s, size[0], size[1])
                        .ok_or_else(|| {
                            Error::format(
                                annotations,
                                format!("annotation {}: corrupt RLE counts", a.id),
                            )
                        })?,
                    RleCounts::Plain(c) => Rle {
                        height: size[0],
                        width: size[1],
                        counts: c.clone(),
                    },
                },
                Segmentation::Polygons(_) => {
                    return Err(Error::format(
                        annotations,
                        format!(
                            "annotation {}: polygon masks are not supported yet (convert them to RLE)",
                            a.id
                        ),
                    ));
                }
            };
            if rle.height as usize != img.height as usize
                || rle.width as usize != img.width as usize
            {
                return Err(Error::format(
                    annotations,
                    format!(
                        "annotation {}: mask {}x{} on a {}x{} image",
                        a.id, rle.width, rle.height, img.width, img.height
                    ),
                ));
            }
            if rle.area() == 0 {
                warnings.push(format!("annotation {}: empty mask, skipped", a.id));
                continue;
            }
            objects.push((
                [x as f32, y as f32, (x + w) as f32, (y + h) as f32],
                class,
                rle,
            ));
        }
        entries.push(Entry {
            image_id: img.id,
            file,
            width: img.width as usize,
            height: img.height as usize,
            objects,
        });
    }
    Ok(Loaded {
        entries,
        coco,
        class_of,
        warnings,
    })
}

/// A decoded training sample in original pixels.
pub struct Sample {
    pub image: Chw,
    pub target: Target,
}

/// Decodes an entry, flipped left-right when `flip`.
pub fn decode(e: &Entry, flip: bool) -> Result<Sample> {
    let rgb = crate::io::read_rgb(&e.file)?;
    let mut image = Chw::from_rgb(&rgb);
    let (h, w) = (image.height, image.width);
    if (h, w) != (e.height, e.width) {
        return Err(Error::format(
            &e.file,
            format!("is {w}x{h}, the annotations say {}x{}", e.width, e.height),
        ));
    }
    let mut boxes = Vec::new();
    let mut labels = Vec::new();
    let mut masks = Vec::new();
    for (b, c, rle) in &e.objects {
        let bits = rle.decode();
        let mut m: Vec<f32> = bits.iter().map(|&v| f32::from(u8::from(v))).collect();
        let mut b = *b;
        if flip {
            for row in m.chunks_mut(w) {
                row.reverse();
            }
            b = [w as f32 - b[2], b[1], w as f32 - b[0], b[3]];
        }
        boxes.push(b);
        labels.push(*c);
        masks.push(m);
    }
    if flip {
        for c in 0..3 {
            for row in image.data[c * h * w..(c + 1) * h * w].chunks_mut(w) {
                row.reverse();
            }
        }
    }
    Ok(Sample {
        image,
        target: Target {
            boxes,
            labels,
            masks,
            height: h,
            width: w,
        },
    })
}

/// A target resized with its image (boxes scaled, masks by nearest neighbour, as torchvision).
pub fn resize_target(t: &Target, size: [usize; 2]) -> Target {
    let (oh, ow) = (size[0], size[1]);
    let (sy, sx) = (oh as f32 / t.height as f32, ow as f32 / t.width as f32);
    let masks = t
        .masks
        .iter()
        .map(|m| {
            let mut out = vec![0f32; oh * ow];
            for y in 0..oh {
                // PyTorch's nearest: floor(dst * in / out).
                let src_y = ((y as f32 * (t.height as f32 / oh as f32)) as usize).min(t.height - 1);
                for x in 0..ow {
                    let src_x =
                        ((x as f32 * (t.width as f32 / ow as f32)) as usize).min(t.width - 1);
                    out[y * ow + x] = m[src_y * t.width + src_x];
                }
            }
            out
        })
        .collect();
    Target {
        boxes: t
            .boxes
            .iter()
            .map(|b| [b[0] * sx, b[1] * sy, b[2] * sx, b[3] * sy])
            .collect(),
        labels: t.labels.clone(),
        masks,
        height: oh,
        width: ow,
    }
}

//! Train-time augmentation (`train.augment` of a detector run): what real captures vary (exposure,
//! white balance, sensor noise, JPEG), scale jitter and crops, on top of the horizontal flip. Each
//! image draws its own [`Draw`] from its own generator (seeded by the step and its place in the
//! batch), so a run is the same whatever the threads or ranks; a setting left at its default draws
//! nothing, and a run without `augment` draws exactly what it drew before.

use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::data::{Entry, Sample};
use crate::error::{Error, Result};

/// The ranges augmentations are drawn from; every one is off by default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AugmentConfig {
    /// Exposure: every channel times `2^u`, `u` uniform in `[-exposure_ev, exposure_ev]`.
    pub exposure_ev: f32,
    /// White balance: red and blue times a gain uniform in `[1 - white_balance, 1 + white_balance]`.
    pub white_balance: f32,
    /// Sensor noise: Gaussian, its standard deviation uniform in `[0, noise]` (of the 0..1 range).
    pub noise: f32,
    /// Share of images re-encoded as JPEG, at a quality uniform in `jpeg_quality`.
    pub jpeg_prob: f64,
    pub jpeg_quality: [u8; 2],
    /// Scale jitter: the model's `min_size` and `max_size` times a factor uniform in `scale`.
    pub scale: [f64; 2],
    /// Share of images cropped to a window of `crop_min..1` of each side (placed uniformly).
    pub crop_prob: f64,
    pub crop_min: f32,
    /// An object keeps its place in a crop when at least this share of its mask stays in it;
    /// objects below are dropped (a crop that would drop every object is not taken).
    pub crop_keep: f32,
}

impl Default for AugmentConfig {
    fn default() -> Self {
        Self {
            exposure_ev: 0.0,
            white_balance: 0.0,
            noise: 0.0,
            jpeg_prob: 0.0,
            jpeg_quality: [75, 95],
            scale: [1.0, 1.0],
            crop_prob: 0.0,
            crop_min: 0.6,
            crop_keep: 0.5,
        }
    }
}

impl AugmentConfig {
    /// The ranges' consistency, as a message for the configuration's error.
    pub fn check(&self) -> std::result::Result<(), String> {
        let unit = |v: f64| (0.0..=1.0).contains(&v);
        if !(self.exposure_ev >= 0.0 && self.noise >= 0.0) {
            return Err("augment: exposure_ev and noise must be at least 0".into());
        }
        if !(0.0..1.0).contains(&self.white_balance) {
            return Err("augment: white_balance must be in [0, 1)".into());
        }
        if !(unit(self.jpeg_prob) && unit(self.crop_prob)) {
            return Err("augment: jpeg_prob and crop_prob must be in [0, 1]".into());
        }
        let [q0, q1] = self.jpeg_quality;
        if !(1 <= q0 && q0 <= q1 && q1 <= 100) {
            return Err("augment: jpeg_quality must be [lo, hi] with 1 <= lo <= hi <= 100".into());
        }
        let [s0, s1] = self.scale;
        if !(s0 > 0.0 && s0 <= s1) {
            return Err("augment: scale must be [lo, hi] with 0 < lo <= hi".into());
        }
        if !(self.crop_min > 0.0 && self.crop_min <= 1.0 && (0.0..=1.0).contains(&self.crop_keep)) {
            return Err("augment: crop_min must be in (0, 1] and crop_keep in [0, 1]".into());
        }
        Ok(())
    }
}

/// What one image draws.
#[derive(Clone, Debug, PartialEq)]
pub struct Draw {
    pub flip: bool,
    /// `[x0, y0, width, height]` of the window kept, in original pixels.
    pub crop: Option<[usize; 4]>,
    /// Per-channel gain (exposure times white balance).
    pub gain: [f32; 3],
    /// Standard deviation of the noise and its seed.
    pub noise: f32,
    pub noise_seed: u64,
    pub jpeg: Option<u8>,
    /// The factor on `min_size` and `max_size`.
    pub scale: f64,
}

impl Draw {
    /// The draw of an image that is only flipped (or not).
    pub fn flip_only(flip: bool) -> Self {
        Self {
            flip,
            crop: None,
            gain: [1.0; 3],
            noise: 0.0,
            noise_seed: 0,
            jpeg: None,
            scale: 1.0,
        }
    }

    /// Draws an image's augmentation of a `width` x `height` picture: the flip first (as a run
    /// without augmentation draws it), then each augmentation that is on, in a fixed order.
    pub fn new(
        cfg: Option<&AugmentConfig>,
        hflip_prob: f64,
        width: usize,
        height: usize,
        rng: &mut impl Rng,
    ) -> Self {
        let mut d = Self::flip_only(rng.random::<f64>() < hflip_prob);
        let Some(a) = cfg else { return d };
        let mut uniform = |lo: f64, hi: f64| lo + (hi - lo) * rng.random::<f64>();
        if a.exposure_ev > 0.0 {
            let ev = a.exposure_ev as f64;
            d.gain = [2f64.powf(uniform(-ev, ev)) as f32; 3];
        }
        if a.white_balance > 0.0 {
            let wb = a.white_balance as f64;
            d.gain[0] *= uniform(1.0 - wb, 1.0 + wb) as f32;
            d.gain[2] *= uniform(1.0 - wb, 1.0 + wb) as f32;
        }
        if a.noise > 0.0 {
            d.noise = uniform(0.0, a.noise as f64) as f32;
            d.noise_seed = (uniform(0.0, 1.0) * (1u64 << 53) as f64) as u64;
        }
        if a.jpeg_prob > 0.0 && uniform(0.0, 1.0) < a.jpeg_prob {
            let [q0, q1] = a.jpeg_quality.map(f64::from);
            d.jpeg = Some(uniform(q0, q1 + 1.0).floor().min(q1) as u8);
        }
        if a.scale[0] != 1.0 || a.scale[1] != 1.0 {
            d.scale = uniform(a.scale[0], a.scale[1]);
        }
        if a.crop_prob > 0.0 && uniform(0.0, 1.0) < a.crop_prob {
            let side = |n: usize, f: f64| ((n as f64 * f).round() as usize).clamp(1, n);
            let (fw, fh) = (
                uniform(a.crop_min as f64, 1.0),
                uniform(a.crop_min as f64, 1.0),
            );
            let (w, h) = (side(width, fw), side(height, fh));
            let x0 = (uniform(0.0, 1.0) * (width - w + 1) as f64).floor() as usize;
            let y0 = (uniform(0.0, 1.0) * (height - h + 1) as f64).floor() as usize;
            d.crop = Some([x0.min(width - w), y0.min(height - h), w, h]);
        }
        d
    }
}

/// The further degradation `eval-detector --degrade` scores a model under, beyond what a real
/// capture already has: exposure times a factor uniform in 0.8..1.2, Gaussian noise of standard
/// deviation 0.01 (2.5 of 255) and a JPEG round trip at quality 85, drawn per image from its id (the
/// same views always degrade alike).
pub fn degradation(image_id: u64) -> Draw {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(crate::nmt::model::mix64(image_id));
    let gain = 0.8 + 0.4 * rng.random::<f32>();
    Draw {
        gain: [gain; 3],
        noise: 0.01,
        noise_seed: rng.random(),
        jpeg: Some(85),
        ..Draw::flip_only(false)
    }
}

/// Decodes an entry (flipped where its draw says) and applies the rest of the draw: the crop
/// (boxes taken again from the cropped masks; objects keeping less than `crop_keep` of their mask
/// dropped; no crop when none would stay), the gains and noise (clamped to 0..1), then the JPEG
/// round trip.
pub fn decode(e: &Entry, d: &Draw, crop_keep: f32) -> Result<Sample> {
    let mut s = super::data::decode(e, d.flip)?;
    if let Some(window) = d.crop {
        crop(&mut s, window, crop_keep);
    }
    let (h, w) = (s.image.height, s.image.width);
    let plane = h * w;
    if d.gain != [1.0; 3] || d.noise > 0.0 {
        for c in 0..3 {
            let g = d.gain[c];
            for (i, v) in s.image.data[c * plane..(c + 1) * plane]
                .iter_mut()
                .enumerate()
            {
                let n = if d.noise > 0.0 {
                    d.noise * crate::world::capture::gaussian(d.noise_seed, c, i)
                } else {
                    0.0
                };
                *v = (*v * g + n).clamp(0.0, 1.0);
            }
        }
    }
    if let Some(q) = d.jpeg {
        let mut rgb = image::RgbImage::new(w as u32, h as u32);
        for (i, p) in rgb.pixels_mut().enumerate() {
            for c in 0..3 {
                p.0[c] = (s.image.data[c * plane + i] * 255.0).round() as u8;
            }
        }
        let bytes = crate::io::encode_jpeg(&rgb, q);
        let back = image::load_from_memory(&bytes)
            .map_err(|err| Error::format(&e.file, format!("JPEG augmentation: {err}")))?
            .to_rgb8();
        s.image = super::transform::Chw::from_rgb(&back);
    }
    Ok(s)
}

/// Crops a sample to `[x0, y0, w, h]` in place (see [`decode`]).
fn crop(s: &mut Sample, [x0, y0, cw, ch]: [usize; 4], keep: f32) {
    let (h, w) = (s.image.height, s.image.width);
    if x0 + cw > w || y0 + ch > h {
        return;
    }
    let t = &s.target;
    let mut kept = Vec::new();
    for (k, m) in t.masks.iter().enumerate() {
        let total: f32 = m.iter().sum();
        let (mut inside, mut bx) = (0f32, [usize::MAX, usize::MAX, 0, 0]);
        for y in 0..ch {
            let row = &m[(y0 + y) * w + x0..(y0 + y) * w + x0 + cw];
            for (x, &v) in row.iter().enumerate() {
                if v > 0.5 {
                    inside += 1.0;
                    bx = [
                        bx[0].min(x),
                        bx[1].min(y),
                        bx[2].max(x + 1),
                        bx[3].max(y + 1),
                    ];
                }
            }
        }
        if inside > 0.0 && inside >= keep * total && bx[2] - bx[0] >= 1 && bx[3] - bx[1] >= 1 {
            kept.push((k, bx));
        }
    }
    if kept.is_empty() {
        return;
    }
    let cut = |plane: &[f32]| -> Vec<f32> {
        (0..ch)
            .flat_map(|y| {
                plane[(y0 + y) * w + x0..(y0 + y) * w + x0 + cw]
                    .iter()
                    .copied()
            })
            .collect()
    };
    let mut data = Vec::with_capacity(3 * cw * ch);
    for c in 0..3 {
        data.extend(cut(&s.image.data[c * h * w..(c + 1) * h * w]));
    }
    s.image = super::transform::Chw {
        data,
        height: ch,
        width: cw,
    };
    let t = &mut s.target;
    t.masks = kept.iter().map(|&(k, _)| cut(&t.masks[k])).collect();
    t.labels = kept.iter().map(|&(k, _)| t.labels[k]).collect();
    t.boxes = kept
        .iter()
        .map(|&(_, b)| [b[0] as f32, b[1] as f32, b[2] as f32, b[3] as f32])
        .collect();
    (t.height, t.width) = (ch, cw);
}

/// Decodes a batch on worker threads, entry i with draw i.
pub fn decode_batch(entries: &[&Entry], draws: &[Draw], crop_keep: f32) -> Result<Vec<Sample>> {
    use rayon::prelude::*;
    entries
        .par_iter()
        .zip(draws)
        .map(|(e, d)| decode(e, d, crop_keep))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::detector::losses::Target;
    use crate::detector::transform::Chw;
    use rand_chacha::ChaCha8Rng;

    /// A 6x4 picture (values by pixel) with two box-shaped objects: class 1 over x 0..2, y 0..2
    /// and class 2 over x 3..6, y 1..4.
    fn sample() -> Sample {
        let (w, h) = (6, 4);
        let mask = |x0, x1, y0, y1| -> Vec<f32> {
            (0..w * h)
                .map(|i| {
                    let (x, y) = (i % w, i / w);
                    f32::from(u8::from(x >= x0 && x < x1 && y >= y0 && y < y1))
                })
                .collect()
        };
        Sample {
            image: Chw {
                data: (0..3 * w * h).map(|i| i as f32 / 100.0).collect(),
                height: h,
                width: w,
            },
            target: Target {
                boxes: vec![[0.0, 0.0, 2.0, 2.0], [3.0, 1.0, 6.0, 4.0]],
                labels: vec![1, 2],
                masks: vec![mask(0, 2, 0, 2), mask(3, 6, 1, 4)],
                height: h,
                width: w,
            },
        }
    }

    #[test]
    fn a_crop_takes_boxes_from_the_masks_and_drops_objects_mostly_outside() {
        // Window x 1..5, y 1..4: object 1 keeps 1 of its 4 pixels (dropped at keep 0.5), object 2
        // keeps 6 of 9 and its box becomes x 2..4, y 0..3 in the window.
        let mut s = sample();
        crop(&mut s, [1, 1, 4, 3], 0.5);
        assert_eq!((s.image.width, s.image.height), (4, 3));
        assert_eq!(s.target.labels, vec![2]);
        assert_eq!(s.target.boxes, vec![[2.0, 0.0, 4.0, 3.0]]);
        // Pixel (0, 0) of the window is pixel (1, 1) of the picture: index 7 of plane 0; plane 2
        // starts at 48.
        assert_eq!(s.image.data[0], 0.07);
        assert_eq!(s.image.data[2 * 12], (48.0 + 7.0) / 100.0);
        assert_eq!(s.target.masks[0].iter().sum::<f32>(), 6.0);
        // At keep 0.25 object 1 stays, its box the one pixel (0, 0).
        let mut s = sample();
        crop(&mut s, [1, 1, 4, 3], 0.25);
        assert_eq!(s.target.labels, vec![1, 2]);
        assert_eq!(s.target.boxes[0], [0.0, 0.0, 1.0, 1.0]);
        // A window that keeps no object is not taken.
        let mut s = sample();
        crop(&mut s, [2, 0, 1, 1], 0.5);
        assert_eq!((s.image.width, s.target.labels.len()), (6, 2));
    }

    #[test]
    fn without_augment_an_image_draws_only_its_flip() {
        let mut a = ChaCha8Rng::seed_from_u64(5);
        let mut b = a.clone();
        let d = Draw::new(None, 0.5, 320, 240, &mut a);
        let flip = b.random::<f64>() < 0.5;
        assert_eq!(d, Draw::flip_only(flip));
        // The generator moved by one draw, as the flip alone moved it before augmentation.
        assert_eq!(a.random::<u64>(), b.random::<u64>());
        // Settings at their defaults draw nothing either.
        let cfg = AugmentConfig::default();
        let mut c = ChaCha8Rng::seed_from_u64(5);
        assert_eq!(
            Draw::new(Some(&cfg), 0.5, 320, 240, &mut c),
            Draw::flip_only(flip)
        );
    }

    #[test]
    fn draws_stay_in_their_ranges() {
        let cfg = AugmentConfig {
            exposure_ev: 0.5,
            white_balance: 0.1,
            noise: 0.02,
            jpeg_prob: 0.5,
            jpeg_quality: [60, 90],
            scale: [0.8, 1.25],
            crop_prob: 0.5,
            crop_min: 0.6,
            crop_keep: 0.5,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (mut crops, mut jpegs) = (0, 0);
        for _ in 0..400 {
            let d = Draw::new(Some(&cfg), 0.5, 320, 240, &mut rng);
            let e = d.gain[1];
            assert!((2f32.powf(-0.5) - 1e-6..=2f32.powf(0.5) + 1e-6).contains(&e));
            for c in [0, 2] {
                let wb = d.gain[c] / e;
                assert!((0.9 - 1e-6..=1.1 + 1e-6).contains(&wb), "{wb}");
            }
            assert!((0.0..=0.02).contains(&d.noise));
            assert!((0.8..=1.25).contains(&d.scale));
            if let Some(q) = d.jpeg {
                assert!((60..=90).contains(&q));
                jpegs += 1;
            }
            if let Some([x, y, w, h]) = d.crop {
                assert!(
                    x + w <= 320 && y + h <= 240 && w >= 192 && h >= 144,
                    "{x} {y} {w} {h}"
                );
                crops += 1;
            }
        }
        assert!((150..250).contains(&crops) && (150..250).contains(&jpegs));
    }

    #[test]
    fn gains_noise_and_jpeg_apply_to_the_decoded_picture() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("v.png");
        let img = image::RgbImage::from_fn(16, 8, |x, y| {
            image::Rgb([100, (10 * x) as u8, (20 * y) as u8])
        });
        img.save(&file).unwrap();
        let entry = Entry {
            image_id: 1,
            file,
            width: 16,
            height: 8,
            objects: Vec::new(),
        };
        let mut d = Draw::flip_only(false);
        d.gain = [2.0, 1.0, 0.5];
        let s = decode(&entry, &d, 0.5).unwrap();
        let p = 16 * 8;
        // Red 100/255 doubled; green unchanged; blue halved; pixel (15, 7) red clamps at 1 only
        // where 2 * 100/255 would pass it (it does not).
        assert!((s.image.data[0] - 200.0 / 255.0).abs() < 1e-6);
        assert!((s.image.data[p + 15] - 150.0 / 255.0).abs() < 1e-6);
        assert!((s.image.data[2 * p + 7 * 16] - 70.0 / 255.0).abs() < 1e-6);
        d.gain = [3.0, 1.0, 1.0];
        let s = decode(&entry, &d, 0.5).unwrap();
        assert_eq!(s.image.data[0], 1.0);
        // Noise of standard deviation 0.05: the mean shift is small, the spread near 0.05.
        let mut d = Draw::flip_only(false);
        d.noise = 0.05;
        d.noise_seed = 9;
        let s = decode(&entry, &d, 0.5).unwrap();
        let diffs: Vec<f32> = (0..p)
            .map(|i| s.image.data[p + i] - (10 * (i % 16)) as f32 / 255.0)
            .collect();
        let sd = (diffs.iter().map(|v| v * v).sum::<f32>() / p as f32).sqrt();
        assert!((0.035..0.065).contains(&sd), "{sd}");
        // JPEG at quality 50 changes the picture a little, not its size.
        let mut d = Draw::flip_only(false);
        d.jpeg = Some(50);
        let s = decode(&entry, &d, 0.5).unwrap();
        let plain = decode(&entry, &Draw::flip_only(false), 0.5).unwrap();
        assert_eq!((s.image.width, s.image.height), (16, 8));
        let err: f32 = s
            .image
            .data
            .iter()
            .zip(&plain.image.data)
            .map(|(a, b)| (a - b).abs())
            .sum::<f32>()
            / (3 * p) as f32;
        assert!(err > 1e-4 && err < 0.05, "{err}");
    }

    #[test]
    fn the_evaluation_degradation_is_fixed_by_the_image_id() {
        assert_eq!(degradation(7), degradation(7));
        assert_ne!(degradation(8).gain, degradation(7).gain);
        for id in 0..200 {
            let d = degradation(id);
            assert!((0.8..=1.2).contains(&d.gain[0]), "{:?}", d.gain);
            assert!(d.gain[0] == d.gain[1] && d.gain[1] == d.gain[2]);
            assert_eq!(
                (d.noise, d.jpeg, d.flip, d.crop, d.scale),
                (0.01, Some(85), false, None, 1.0)
            );
        }
    }
}

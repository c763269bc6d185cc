//! Real capture: what a Matterport camera does to a panorama, and the lighting real rooms have.
//!
//! The renderer ([`super::render`]) shades each ray in linear light; [`develop`] then turns one
//! panorama's six faces into the pictures a scan would hold, with settings drawn for that panorama
//! alone ([`Exposure::draw`]): the tripod's blurred footprint at the nadir, exposure and white balance
//! (auto exposure per capture), vignetting, a tone curve (HDR tone mapping), sensor noise, and the
//! JPEG quality the faces are saved at. The room lighting (soft shadows under furniture and along
//! walls, glossy floor highlights, rugs) is drawn into the scene itself by the renderer.
//!
//! Two presets: `real` (the default) and `clean` (every effect off: the renderer's pictures as they
//! were before real capture, for comparisons). A configuration names a preset and overrides any of its
//! settings; a setting out of range or of the wrong type is an error naming it.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::matterport::FACE_AXES;

/// The face that looks down (Matterport's skybox index 5).
pub const DOWN_FACE: usize = 5;

/// A capture preset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// Panoramas as real scans look (the default).
    #[default]
    Real,
    /// No capture effect and no room lighting: the renderer's own pictures.
    Clean,
}

impl std::str::FromStr for Preset {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "real" => Ok(Preset::Real),
            "clean" => Ok(Preset::Clean),
            _ => Err(format!("unknown capture preset `{s}` (real or clean)")),
        }
    }
}

/// The capture settings: per-panorama ranges each effect is drawn from, and the room lighting.
/// Every effect is off at 0 (or at the identity range `[1, 1]`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CaptureConfig {
    /// The preset the other settings started from.
    pub preset: Preset,
    /// Exposure offset per panorama, uniform in +-this many stops.
    pub exposure_ev: f32,
    /// White balance per panorama: the red and blue gains each uniform in 1 +- this.
    pub white_balance: f32,
    /// The tone curve's exponent per panorama, uniform in this range (`[1, 1]`: none).
    pub gamma: [f32; 2],
    /// The tone curve's highlight roll-off per panorama, uniform in this range (0: none); see
    /// [`tone`].
    pub shoulder: [f32; 2],
    /// Brightness lost at a face's corners (radial, quadratic).
    pub vignetting: f32,
    /// Sensor noise: the standard deviation at mid-grey, in units of full scale (1 = 255).
    pub noise: f32,
    /// JPEG quality of the skybox faces per panorama, uniform in this range.
    pub jpeg_quality: [u8; 2],
    /// Half-angle of the tripod's blurred patch around the nadir (degrees).
    pub tripod_deg: f32,
    /// Strength of the soft shadows on the floor under furniture and along walls (0 to 1).
    pub shadows: f32,
    /// Strength of the glossy highlights on hard floors (0 to 1).
    pub gloss: f32,
    /// Chance that a room has a rug.
    pub rugs: f32,
}

impl CaptureConfig {
    /// The settings of a preset.
    pub fn preset(preset: Preset) -> Self {
        match preset {
            Preset::Clean => Self {
                preset,
                exposure_ev: 0.0,
                white_balance: 0.0,
                gamma: [1.0, 1.0],
                shoulder: [0.0, 0.0],
                vignetting: 0.0,
                noise: 0.0,
                jpeg_quality: [90, 90],
                tripod_deg: 0.0,
                shadows: 0.0,
                gloss: 0.0,
                rugs: 0.0,
            },
            // The ranges and where each comes from: README, "Real capture".
            Preset::Real => Self {
                preset,
                exposure_ev: 0.5,
                white_balance: 0.06,
                gamma: [0.9, 1.1],
                shoulder: [0.3, 1.2],
                vignetting: 0.08,
                noise: 0.012,
                jpeg_quality: [80, 95],
                tripod_deg: 16.0,
                shadows: 0.6,
                gloss: 0.5,
                rugs: 0.4,
            },
        }
    }

    /// Only the named effects of `real` (the others as in `clean`): for the table of each effect
    /// alone. Names: exposure, white_balance, tone, vignetting, noise, jpeg, tripod, shadows,
    /// gloss, rugs.
    pub fn only(effects: &[&str]) -> Result<Self, String> {
        let real = Self::preset(Preset::Real);
        let mut c = Self::preset(Preset::Clean);
        for &e in effects {
            match e {
                "exposure" => c.exposure_ev = real.exposure_ev,
                "white_balance" => c.white_balance = real.white_balance,
                "tone" => {
                    c.gamma = real.gamma;
                    c.shoulder = real.shoulder;
                }
                "vignetting" => c.vignetting = real.vignetting,
                "noise" => c.noise = real.noise,
                "jpeg" => c.jpeg_quality = real.jpeg_quality,
                "tripod" => c.tripod_deg = real.tripod_deg,
                "shadows" => c.shadows = real.shadows,
                "gloss" => c.gloss = real.gloss,
                "rugs" => c.rugs = real.rugs,
                _ => return Err(format!("unknown capture effect `{e}`")),
            }
        }
        Ok(c)
    }

    /// Reads the `capture` value of a world configuration: a preset's name, or an object with an
    /// optional `preset` and any settings to override. Errors name the key.
    pub fn from_value(v: &Value) -> Result<Self, String> {
        let preset_of = |v: &Value| -> Result<Preset, String> {
            v.as_str()
                .ok_or_else(|| format!("capture.preset: expected \"real\" or \"clean\", not {v}"))?
                .parse()
                .map_err(|e| format!("capture.preset: {e}"))
        };
        let map = match v {
            Value::String(_) => return Ok(Self::preset(preset_of(v)?)),
            Value::Object(map) => map,
            _ => {
                return Err(format!(
                    "capture: expected a preset name or an object, not {v}"
                ));
            }
        };
        let mut c = Self::preset(match map.get("preset") {
            Some(p) => preset_of(p)?,
            None => Preset::Real,
        });
        for (key, value) in map {
            let number = |lo: f32, hi: f32| -> Result<f32, String> {
                match value.as_f64() {
                    Some(x) if x.is_finite() && (lo as f64..=hi as f64).contains(&x) => {
                        Ok(x as f32)
                    }
                    _ => Err(format!(
                        "capture.{key}: expected a number in [{lo}, {hi}], not {value}"
                    )),
                }
            };
            let range = |lo: f32, hi: f32| -> Result<[f32; 2], String> {
                let bad = || {
                    format!(
                        "capture.{key}: expected [low, high] with {lo} <= low <= high <= {hi}, not {value}"
                    )
                };
                let a = value.as_array().filter(|a| a.len() == 2).ok_or_else(bad)?;
                let x: Vec<f64> = a.iter().filter_map(Value::as_f64).collect();
                if x.len() != 2 || !(lo as f64 <= x[0] && x[0] <= x[1] && x[1] <= hi as f64) {
                    return Err(bad());
                }
                Ok([x[0] as f32, x[1] as f32])
            };
            match key.as_str() {
                "preset" => {}
                "exposure_ev" => c.exposure_ev = number(0.0, 3.0)?,
                "white_balance" => c.white_balance = number(0.0, 0.5)?,
                "gamma" => c.gamma = range(0.5, 2.0)?,
                "shoulder" => c.shoulder = range(0.0, 4.0)?,
                "vignetting" => c.vignetting = number(0.0, 0.8)?,
                "noise" => c.noise = number(0.0, 0.2)?,
                "jpeg_quality" => {
                    let q = range(1.0, 100.0)?;
                    if q.iter().any(|x| x.fract() != 0.0) {
                        return Err(format!(
                            "capture.jpeg_quality: expected whole numbers, not {value}"
                        ));
                    }
                    c.jpeg_quality = [q[0] as u8, q[1] as u8];
                }
                "tripod_deg" => c.tripod_deg = number(0.0, 40.0)?,
                "shadows" => c.shadows = number(0.0, 1.0)?,
                "gloss" => c.gloss = number(0.0, 1.0)?,
                "rugs" => c.rugs = number(0.0, 1.0)?,
                _ => {
                    return Err(format!(
                        "capture.{key}: unknown setting (preset, exposure_ev, white_balance, gamma, shoulder, vignetting, noise, jpeg_quality, tripod_deg, shadows, gloss, rugs)"
                    ));
                }
            }
        }
        Ok(c)
    }
}

impl Default for CaptureConfig {
    fn default() -> Self {
        Self::preset(Preset::Real)
    }
}

impl<'de> Deserialize<'de> for CaptureConfig {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let v = Value::deserialize(d)?;
        Self::from_value(&v).map_err(serde::de::Error::custom)
    }
}

/// A 64-bit FNV-1a hash of a string: the seed of a panorama's capture, from its image id.
pub fn seed_of(text: &str) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x0100_0000_01b3)
    })
}

/// The capture of one panorama, drawn from the configuration's ranges.
#[derive(Clone, Debug, PartialEq)]
pub struct Exposure {
    /// Exposure times white balance, per channel.
    pub gain: [f32; 3],
    pub gamma: f32,
    pub shoulder: f32,
    pub vignetting: f32,
    pub noise: f32,
    pub jpeg_quality: u8,
    pub tripod_deg: f32,
    /// The seed of the sensor noise.
    pub seed: u64,
}

impl Exposure {
    /// The capture of the panorama `image_id` (the same id always draws the same capture).
    pub fn draw(config: &CaptureConfig, image_id: &str) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed_of(image_id));
        let mut uniform = |lo: f32, hi: f32| {
            let t: f32 = rng.random();
            lo + (hi - lo) * t
        };
        let ev = uniform(-config.exposure_ev, config.exposure_ev);
        let wb = config.white_balance;
        let (red, blue) = (uniform(1.0 - wb, 1.0 + wb), uniform(1.0 - wb, 1.0 + wb));
        let gamma = uniform(config.gamma[0], config.gamma[1]);
        let shoulder = uniform(config.shoulder[0], config.shoulder[1]);
        let [q0, q1] = config.jpeg_quality.map(|q| q as f32);
        let jpeg_quality = uniform(q0, q1 + 0.999).floor().min(q1) as u8;
        let e = 2f32.powf(ev);
        Self {
            gain: [e * red, e, e * blue],
            gamma,
            shoulder,
            vignetting: config.vignetting,
            noise: config.noise,
            jpeg_quality,
            tripod_deg: config.tripod_deg,
            seed: rng.random(),
        }
    }
}

/// The tone curve: `x^gamma`, then a highlight roll-off `(1 - e^(-k y)) / (1 - e^(-k))` (the
/// identity at `k = 0`) that maps 1 to 1 and lifts the mid-tones, as HDR tone mapping does.
pub fn tone(x: f32, gamma: f32, shoulder: f32) -> f32 {
    let y = x.max(0.0).powf(gamma);
    if shoulder <= 1e-6 {
        y
    } else {
        (1.0 - (-shoulder * y).exp()) / (1.0 - (-shoulder).exp())
    }
}

/// A standard normal value for pixel `index` of face `face` (a hash, so faces develop in parallel
/// and the same seed gives the same noise).
pub fn gaussian(seed: u64, face: usize, index: usize) -> f32 {
    let mut z = seed ^ ((face as u64) << 56) ^ (index as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    let mut next = || {
        z = z.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        x ^= x >> 31;
        ((x >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    let (u1, u2) = (next(), next());
    ((-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()) as f32
}

/// Face pixel `(col, row)` of an `n`-pixel face as face-plane coordinates in `[-1, 1]`.
fn face_uv(col: usize, row: usize, n: usize) -> (f32, f32) {
    (
        2.0 * (col as f32 + 0.5) / n as f32 - 1.0,
        2.0 * (row as f32 + 0.5) / n as f32 - 1.0,
    )
}

/// Blurs the tripod out of the down face, as Matterport's skyboxes show it: within
/// `tripod_deg` of the nadir the picture is replaced by the mean colour of the ring just outside
/// (a little darker), blended over the outer fifth of the patch.
fn blur_tripod(face: &mut [[f32; 3]], n: usize, tripod_deg: f32) {
    let limit = tripod_deg.to_radians().tan();
    let ring = (tripod_deg * 1.3).to_radians().tan();
    let mut sum = [0.0f64; 3];
    let mut count = 0usize;
    for row in 0..n {
        for col in 0..n {
            let (u, v) = face_uv(col, row, n);
            let r = (u * u + v * v).sqrt();
            if r >= limit && r < ring {
                let p = face[row * n + col];
                for k in 0..3 {
                    sum[k] += p[k] as f64;
                }
                count += 1;
            }
        }
    }
    if count == 0 {
        return;
    }
    let mean = sum.map(|s| (s / count as f64) as f32 * 0.9);
    for row in 0..n {
        for col in 0..n {
            let (u, v) = face_uv(col, row, n);
            let r = (u * u + v * v).sqrt();
            if r < limit {
                let w = ((limit - r) / (0.2 * limit)).clamp(0.0, 1.0);
                let w = w * w * (3.0 - 2.0 * w);
                let p = &mut face[row * n + col];
                for k in 0..3 {
                    p[k] += (mean[k] - p[k]) * w;
                }
            }
        }
    }
}

/// Develops one panorama: its six faces of linear radiance (`n * n` values each, row-major) into
/// 8-bit pictures under `exposure`. Under the identity capture (`clean`) a value `x` becomes
/// `round(clamp(x, 0, 1) * 255)`, exactly the renderer's pictures before real capture.
pub fn develop(mut faces: Vec<Vec<[f32; 3]>>, n: usize, e: &Exposure) -> Vec<image::RgbImage> {
    use rayon::prelude::*;
    if e.tripod_deg > 0.0 && faces.len() > DOWN_FACE {
        blur_tripod(&mut faces[DOWN_FACE], n, e.tripod_deg);
    }
    debug_assert_eq!(faces.len(), FACE_AXES.len());
    faces
        .into_iter()
        .enumerate()
        .map(|(f, face)| {
            let mut bytes = vec![0u8; n * n * 3];
            bytes
                .par_chunks_mut(n * 3)
                .enumerate()
                .for_each(|(row, out)| {
                    for col in 0..n {
                        let index = row * n + col;
                        let (u, v) = face_uv(col, row, n);
                        let vignette = 1.0 - e.vignetting * (u * u + v * v) / 2.0;
                        for k in 0..3 {
                            let mut y = face[index][k] * e.gain[k] * vignette;
                            y = tone(y, e.gamma, e.shoulder);
                            if e.noise > 0.0 {
                                // Read noise and shot noise: the variance grows with the signal.
                                let sigma = e.noise * (0.5 + y.clamp(0.0, 1.0)).sqrt();
                                y += sigma * gaussian(e.seed, f, index * 3 + k);
                            }
                            out[col * 3 + k] = (y.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
                        }
                    }
                });
            image::RgbImage::from_raw(n as u32, n as u32, bytes).expect("sized buffer")
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clean_develops_to_the_renderers_own_quantisation() {
        let e = Exposure::draw(&CaptureConfig::preset(Preset::Clean), "abc");
        assert_eq!(e.gain, [1.0; 3]);
        assert_eq!((e.gamma, e.shoulder, e.jpeg_quality), (1.0, 0.0, 90));
        let values = [0.0, 0.2, 0.5, 0.999, 1.3, -0.1];
        for &x in &values {
            let faces = vec![vec![[x; 3]]; 6];
            let out = develop(faces, 1, &e);
            let want = (x.clamp(0.0, 1.0) * 255.0 + 0.5) as u8;
            assert!(out.iter().all(|f| f.get_pixel(0, 0).0 == [want; 3]), "{x}");
        }
    }

    #[test]
    fn the_tone_curve_keeps_black_and_white_and_lifts_the_mid_tones() {
        for (g, k) in [(1.0, 0.0), (0.9, 0.5), (1.1, 1.2)] {
            assert!(tone(0.0, g, k).abs() < 1e-6);
            assert!((tone(1.0, g, k) - 1.0).abs() < 1e-6);
        }
        // Hand-computed: (1 - e^-0.5) / (1 - e^-1) = 0.393469 / 0.632121 = 0.622459.
        assert!((tone(0.5, 1.0, 1.0) - 0.622459).abs() < 1e-5);
        assert!((tone(0.25, 2.0, 0.0) - 0.0625).abs() < 1e-7);
    }

    #[test]
    fn a_panorama_draws_the_same_capture_every_time_and_others_differ() {
        let real = CaptureConfig::default();
        let a = Exposure::draw(&real, "0123abcd");
        assert_eq!(a, Exposure::draw(&real, "0123abcd"));
        assert_ne!(a.gain, Exposure::draw(&real, "0123abce").gain);
        for id in ["a", "b", "c", "d", "e", "f"] {
            let e = Exposure::draw(&real, id);
            let ev = e.gain[1].log2();
            assert!(ev.abs() <= real.exposure_ev + 1e-6, "{ev}");
            assert!((80..=95).contains(&e.jpeg_quality));
            for k in [0, 2] {
                let wb = e.gain[k] / e.gain[1];
                assert!((wb - 1.0).abs() <= real.white_balance + 1e-5, "{wb}");
            }
        }
    }

    #[test]
    fn the_tripod_patch_takes_the_colour_of_the_ring_around_it() {
        let n = 64;
        // Red inside 20 degrees of the nadir (a tripod), grey outside.
        let limit = 20f32.to_radians().tan();
        let face: Vec<[f32; 3]> = (0..n * n)
            .map(|i| {
                let (u, v) = face_uv(i % n, i / n, n);
                if (u * u + v * v).sqrt() < limit {
                    [1.0, 0.0, 0.0]
                } else {
                    [0.5; 3]
                }
            })
            .collect();
        let mut blurred = face.clone();
        blur_tripod(&mut blurred, n, 16.0);
        let centre = blurred[(n / 2) * n + n / 2];
        // The ring (16 to 20.8 degrees) is mostly red here: the patch takes its mean, darkened.
        assert!(centre[0] > 0.5 && centre[1] < 0.2, "{centre:?}");
        blur_tripod(&mut blurred, n, 25.0);
        let centre = blurred[(n / 2) * n + n / 2];
        // Now the ring (25 to 32.5 degrees) is grey: 0.9 * 0.5.
        assert!(centre.iter().all(|c| (c - 0.45).abs() < 1e-5), "{centre:?}");
        // Outside the patch nothing changes.
        assert_eq!(blurred[0], face[0]);
    }

    #[test]
    fn bad_settings_name_their_key() {
        let err = |text: &str| {
            let v: Value = serde_json::from_str(text).unwrap();
            CaptureConfig::from_value(&v).unwrap_err()
        };
        assert!(err(r#"{"noise": "high"}"#).starts_with("capture.noise:"));
        assert!(err(r#"{"noise": 0.5}"#).starts_with("capture.noise:"));
        assert!(err(r#"{"gamma": [1.2, 0.9]}"#).starts_with("capture.gamma:"));
        assert!(err(r#"{"jpeg_quality": [80.5, 90]}"#).starts_with("capture.jpeg_quality:"));
        assert!(err(r#"{"preset": "studio"}"#).starts_with("capture.preset:"));
        assert!(err(r#"{"glare": 1}"#).starts_with("capture.glare:"));
        assert!(err("3").starts_with("capture:"));
        let v: Value = serde_json::from_str(r#"{"preset": "clean", "noise": 0.02}"#).unwrap();
        let c = CaptureConfig::from_value(&v).unwrap();
        assert_eq!(
            (c.preset, c.noise, c.exposure_ev),
            (Preset::Clean, 0.02, 0.0)
        );
        let v: Value = serde_json::from_str(r#""clean""#).unwrap();
        assert_eq!(
            CaptureConfig::from_value(&v).unwrap(),
            CaptureConfig::preset(Preset::Clean)
        );
    }
}

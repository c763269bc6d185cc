//! Lowe's SIFT, written by hand, with OpenCV's `cv::SIFT` conventions so results compare one to one.
//!
//! After D. Lowe, "Distinctive image features from scale-invariant keypoints" (IJCV 2004), the IPOL
//! "Anatomy of the SIFT method" (Rey-Otero and Delbracio, 2014) for the parameter names, and OpenCV's
//! `sift.simd.hpp` for the exact conventions of the outputs: the input is upsampled x2, octaves have
//! `n_spo + 3` Gaussian layers, extrema are refined by the quadratic fit, filtered by contrast
//! (`c_dog / n_spo`) and by the Hessian edge test (`c_edge` = r = 10), assigned every orientation peak
//! above 80% of the highest, and described by a 4x4x8 histogram clipped at 0.2 and quantised to u8.
//!
//! The pipeline reads as the stages: [`scale_space`] -> [`detect::extrema`] -> [`detect::refine`] ->
//! [`detect::orientations`] -> [`descriptor::describe`].

pub mod descriptor;
pub mod detect;
pub mod image;
pub mod matching;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
pub use image::Plane;

/// SIFT's parameters, named as in the IPOL paper, with OpenCV's defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SiftParams {
    /// Scales per octave (OpenCV `nOctaveLayers`).
    pub n_spo: usize,
    /// Blur of the first scale of the first octave (OpenCV `sigma`).
    pub sigma_min: f32,
    /// Assumed blur of the input image.
    pub sigma_in: f32,
    /// Upsample the input x2 before building the scale space (`delta_min = 0.5`).
    pub upsample: bool,
    /// DoG contrast threshold, divided by `n_spo` (OpenCV `contrastThreshold`).
    pub c_dog: f32,
    /// Edge threshold on the Hessian's ratio of principal curvatures (OpenCV `edgeThreshold`).
    pub c_edge: f32,
    /// Orientation window: Gaussian of `lambda_ori` times the keypoint's scale, radius 3 sigma.
    pub lambda_ori: f32,
    /// Descriptor: each of the `n_hist` x `n_hist` cells spans `lambda_descr` keypoint scales.
    pub lambda_descr: f32,
    /// Number of orientation-histogram bins.
    pub n_bins: usize,
    /// Secondary orientation peaks kept above this fraction of the highest.
    pub t_ori: f32,
    /// Descriptor histograms per side and orientation bins per histogram.
    pub n_hist: usize,
    pub n_ori: usize,
    /// Descriptor entries are clipped at this fraction of the norm before renormalising.
    pub descr_clip: f32,
    /// Pixels at the border of each scale where no extremum is looked for.
    pub border: usize,
    /// Most quadratic-fit steps before a candidate is dropped.
    pub max_interp_steps: usize,
}

impl Default for SiftParams {
    fn default() -> Self {
        Self {
            n_spo: 3,
            sigma_min: 1.6,
            sigma_in: 0.5,
            upsample: true,
            c_dog: 0.04,
            c_edge: 10.0,
            lambda_ori: 1.5,
            lambda_descr: 3.0,
            n_bins: 36,
            t_ori: 0.8,
            n_hist: 4,
            n_ori: 8,
            descr_clip: 0.2,
            border: 5,
            max_interp_steps: 5,
        }
    }
}

/// A keypoint with OpenCV's fields: position in input pixels, `size` (diameter), `angle` in degrees,
/// `response` (|DoG| at the extremum) and the packed `octave` (octave, layer and sub-layer).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Keypoint {
    pub x: f32,
    pub y: f32,
    pub size: f32,
    pub angle: f32,
    pub response: f32,
    pub octave: i32,
}

impl Keypoint {
    /// The octave index (relative to the input: -1 is the upsampled one), the layer and the scale of
    /// that octave relative to the input, as OpenCV's `unpackOctave`.
    pub fn unpack_octave(&self) -> (i32, usize, f32) {
        let octave = self.octave & 255;
        let layer = ((self.octave >> 8) & 255) as usize;
        let octave = if octave < 128 { octave } else { octave - 256 };
        let scale = if octave >= 0 {
            1.0 / (1 << octave) as f32
        } else {
            (1 << -octave) as f32
        };
        (octave, layer, scale)
    }
}

/// A 128-byte descriptor.
pub type Descriptor = [u8; 128];

/// The Gaussian scale space and its differences.
pub struct ScaleSpace {
    /// `octaves[o][s]`, `n_spo + 3` Gaussian layers per octave.
    pub gauss: Vec<Vec<Plane>>,
    /// `dog[o][s] = gauss[o][s + 1] - gauss[o][s]`, `n_spo + 2` per octave.
    pub dog: Vec<Vec<Plane>>,
    /// The first octave's index relative to the input (-1 when upsampled).
    pub first_octave: i32,
}

/// The smallest input side SIFT accepts: the first octave must leave room inside the border.
pub fn min_side(params: &SiftParams) -> usize {
    2 * params.border + 3
}

/// Builds the scale space of a grayscale image (values 0..255).
pub fn scale_space(input: &Plane, params: &SiftParams) -> ScaleSpace {
    let (base, first_octave) = if params.upsample {
        let sig = (params.sigma_min.powi(2) - 4.0 * params.sigma_in.powi(2))
            .max(0.01)
            .sqrt();
        (image::gaussian_blur(&input.upsample2(), sig), -1)
    } else {
        let sig = (params.sigma_min.powi(2) - params.sigma_in.powi(2))
            .max(0.01)
            .sqrt();
        (image::gaussian_blur(input, sig), 0)
    };
    // OpenCV: round(log2(min side of the base) - 2) - first_octave octaves.
    let n_octaves = ((((base.width.min(base.height) as f64).log2() - 2.0).round() as i32)
        - if params.upsample { -1 } else { 0 })
    .max(1) as usize;
    let n_layers = params.n_spo + 3;
    // Incremental blurs: layer s from layer s - 1.
    let k = 2f32.powf(1.0 / params.n_spo as f32);
    let mut sig = vec![params.sigma_min; n_layers];
    for (s, v) in sig.iter_mut().enumerate().skip(1) {
        let prev = k.powi(s as i32 - 1) * params.sigma_min;
        let total = prev * k;
        *v = (total * total - prev * prev).sqrt();
    }
    let mut gauss: Vec<Vec<Plane>> = Vec::with_capacity(n_octaves);
    let mut dog: Vec<Vec<Plane>> = Vec::with_capacity(n_octaves);
    for o in 0..n_octaves {
        let first = if o == 0 {
            base.clone()
        } else {
            gauss[o - 1][params.n_spo].downsample2()
        };
        if first.width < 2 || first.height < 2 {
            break;
        }
        let mut layers = vec![first];
        let mut diffs = Vec::with_capacity(n_layers - 1);
        for s in 1..n_layers {
            // The blur and the DoG layer `gauss[s] - gauss[s - 1]` in one pass.
            let (next, diff) = image::gaussian_blur_and_difference(&layers[s - 1], sig[s]);
            layers.push(next);
            diffs.push(diff);
        }
        gauss.push(layers);
        dog.push(diffs);
    }
    ScaleSpace {
        gauss,
        dog,
        first_octave,
    }
}

/// Detects keypoints and computes their descriptors, as `cv::SIFT::detectAndCompute` with no mask.
/// Keypoints come sorted as OpenCV's `removeDuplicatedSorted` leaves them (by x, y, size, angle).
pub fn detect_and_compute(
    input: &Plane,
    params: &SiftParams,
) -> Result<(Vec<Keypoint>, Vec<Descriptor>)> {
    if input.width < min_side(params) || input.height < min_side(params) {
        return Err(Error::Invalid(format!(
            "image of {}x{} is smaller than SIFT's smallest octave ({} pixels a side)",
            input.width,
            input.height,
            min_side(params)
        )));
    }
    if params.n_hist * params.n_hist * params.n_ori != 128
        || params.n_spo == 0
        || params.border == 0
    {
        return Err(Error::Invalid(
            "SIFT needs n_hist^2 * n_ori = 128, n_spo >= 1 and border >= 1".into(),
        ));
    }
    let space = scale_space(input, params);
    let candidates = detect::extrema(&space, params);
    let refined = detect::refine(&space, &candidates, params);
    let mut keypoints = detect::orientations(&space, &refined, params);
    keypoints.sort_by(|a, b| {
        (a.x, a.y, a.size, a.angle, a.response, a.octave)
            .partial_cmp(&(b.x, b.y, b.size, b.angle, b.response, b.octave))
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    keypoints.dedup_by(|a, b| a.x == b.x && a.y == b.y && a.size == b.size && a.angle == b.angle);
    let descriptors = descriptor::describe(&space, &keypoints, params);
    Ok((keypoints, descriptors))
}

/// Reads an image file into a SIFT plane (grayscale as OpenCV), naming the file on error.
pub fn load_plane(path: &std::path::Path) -> Result<Plane> {
    let rgb = crate::io::read_rgb(path)?;
    if rgb.width() == 0 || rgb.height() == 0 {
        return Err(Error::format(path, "empty image"));
    }
    Ok(Plane::from_rgb(&rgb))
}

/// SIFT keypoints and descriptors of an image file (an error names the file).
pub fn features_of_file(path: &std::path::Path) -> Result<(Vec<Keypoint>, Vec<Descriptor>)> {
    let plane = load_plane(path)?;
    detect_and_compute(&plane, &SiftParams::default()).map_err(|e| match e {
        crate::error::Error::Invalid(m) => crate::error::Error::format(path, m),
        other => other,
    })
}

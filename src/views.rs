//! Perspective views cut from a viewpoint's six skybox faces, with bilinear sampling, after the
//! Matterport3D Simulator's camera (heading 0 = world +y, turning right positive; elevation up positive).
//! R2R's camera is the default: 640x480, 60 degree vertical field of view.

use std::path::Path;

use image::RgbImage;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::matterport::{self, SKYBOX_FACES, ScansDir, Viewpoint};

/// The number of views per viewpoint that the mapper uses, 45 degrees apart from heading 0.
pub const VIEWS_PER_VIEWPOINT: usize = 8;

/// One perspective view: size, field of view and direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViewSpec {
    pub width: u32,
    pub height: u32,
    /// Vertical field of view in degrees.
    pub vfov_deg: f64,
    /// Heading in degrees (0 = world +y, turning right positive).
    pub heading_deg: f64,
    /// Elevation in degrees (up positive).
    pub elevation_deg: f64,
}

impl ViewSpec {
    /// R2R's camera (640x480, 60 degrees vertical) at the `index`-th of the 8 headings, elevation 0.
    pub fn r2r(index: usize) -> Self {
        Self {
            width: 640,
            height: 480,
            vfov_deg: 60.0,
            heading_deg: index as f64 * 360.0 / VIEWS_PER_VIEWPOINT as f64,
            elevation_deg: 0.0,
        }
    }

    /// The same view at another size (field of view kept).
    pub fn with_size(self, width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            ..self
        }
    }

    /// The horizontal field of view in degrees.
    pub fn hfov_deg(&self) -> f64 {
        let half =
            (self.vfov_deg.to_radians() / 2.0).tan() * self.width as f64 / self.height as f64;
        2.0 * half.atan().to_degrees()
    }

    /// The view's forward, right and up world axes and `tan(vfov / 2)`.
    fn basis(&self) -> ([f64; 3], [f64; 3], [f64; 3], f64) {
        let h = self.heading_deg.to_radians();
        let e = self.elevation_deg.to_radians();
        let (sh, ch) = h.sin_cos();
        let (se, ce) = e.sin_cos();
        let t = (self.vfov_deg.to_radians() / 2.0).tan();
        (
            matterport::direction(h, e),
            [ch, -sh, 0.0],
            [-sh * se, -ch * se, ce],
            t,
        )
    }

    /// The image-plane offsets `(x, y)` of pixel `(row, col)`: the pixel looks along
    /// `forward + x right + y up`.
    fn offsets(&self, row: f64, col: f64, t: f64) -> (f64, f64) {
        let (w, h) = (self.width as f64, self.height as f64);
        (
            (2.0 * (col + 0.5) / w - 1.0) * t * w / h,
            (1.0 - 2.0 * (row + 0.5) / h) * t,
        )
    }

    /// The world direction (unit) that pixel `(row, col)` looks along.
    pub fn pixel_direction(&self, row: f64, col: f64) -> [f64; 3] {
        let (f, right, up, t) = self.basis();
        let (x, y) = self.offsets(row, col, t);
        let d: [f64; 3] = std::array::from_fn(|k| f[k] + x * right[k] + y * up[k]);
        let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        [d[0] / n, d[1] / n, d[2] / n]
    }
}

/// Where one view pixel samples the skybox: the face and continuous coordinates (pixel centres at +0.5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub face: u8,
    pub col: f32,
    pub row: f32,
}

/// For each pixel of `spec` (row-major), where it samples `n`-pixel faces of a camera with
/// camera-to-world rotation `r`.
pub fn view_samples(r: &[[f64; 3]; 3], face_size: u32, spec: &ViewSpec) -> Vec<Sample> {
    let n = face_size as f64;
    let (f, right, up, t) = spec.basis();
    // The view's axes in camera coordinates (c = R^T d), so each pixel costs two multiply-adds; the
    // face lookup needs no normalised direction.
    let to_camera = |d: [f64; 3]| -> [f64; 3] {
        std::array::from_fn(|j| r[0][j] * d[0] + r[1][j] * d[1] + r[2][j] * d[2])
    };
    let (cf, cr, cu) = (to_camera(f), to_camera(right), to_camera(up));
    (0..spec.height as usize * spec.width as usize)
        .into_par_iter()
        .map(|i| {
            let (row, col) = (
                (i / spec.width as usize) as f64,
                (i % spec.width as usize) as f64,
            );
            let (x, y) = spec.offsets(row, col, t);
            let c: [f64; 3] = std::array::from_fn(|k| cf[k] + x * cr[k] + y * cu[k]);
            let (face, col, row) = matterport::face_coordinates(c, n);
            Sample {
                face: face as u8,
                col: col as f32,
                row: row as f32,
            }
        })
        .collect()
}

/// Bilinear sampling of the faces at `samples`, into a `width` x `height` image.
pub fn sample_bilinear(
    faces: &[RgbImage],
    samples: &[Sample],
    width: u32,
    height: u32,
) -> RgbImage {
    let n = faces[0].width() as f32;
    let mut out = vec![0u8; samples.len() * 3];
    out.par_chunks_mut(3)
        .zip(samples.par_iter())
        .for_each(|(px, s)| {
            let face = &faces[s.face as usize];
            let stride = face.width() as usize * 3;
            let raw = face.as_raw();
            // Index-space coordinates of the pixel centres, clamped to the face.
            let x = (s.col - 0.5).clamp(0.0, n - 1.0);
            let y = (s.row - 0.5).clamp(0.0, n - 1.0);
            let (x0, y0) = (x.floor() as usize, y.floor() as usize);
            let (x1, y1) = ((x0 + 1).min(n as usize - 1), (y0 + 1).min(n as usize - 1));
            let (fx, fy) = (x - x0 as f32, y - y0 as f32);
            for ch in 0..3 {
                let p = |xx: usize, yy: usize| raw[yy * stride + xx * 3 + ch] as f32;
                let top = p(x0, y0) + (p(x1, y0) - p(x0, y0)) * fx;
                let bottom = p(x0, y1) + (p(x1, y1) - p(x0, y1)) * fx;
                px[ch] = (top + (bottom - top) * fy).round().clamp(0.0, 255.0) as u8;
            }
        });
    RgbImage::from_raw(width, height, out).expect("buffer sized to the view")
}

/// Nearest-pixel sampling of per-pixel face data (e.g. instance ids) at `samples`.
pub fn sample_nearest<T: Copy + Send + Sync>(
    faces: &[Vec<T>],
    face_size: u32,
    samples: &[Sample],
) -> Vec<T> {
    let n = face_size as usize;
    samples
        .par_iter()
        .map(|s| {
            let x = (s.col.floor().max(0.0) as usize).min(n - 1);
            let y = (s.row.floor().max(0.0) as usize).min(n - 1);
            faces[s.face as usize][y * n + x]
        })
        .collect()
}

/// A viewpoint's six skybox faces, square and of one size.
#[derive(Clone, Debug)]
pub struct Skybox {
    pub faces: Vec<RgbImage>,
}

impl Skybox {
    /// Checks six square faces of one size.
    pub fn new(faces: Vec<RgbImage>, what: &Path) -> Result<Self> {
        if faces.len() != SKYBOX_FACES {
            return Err(Error::format(
                what,
                format!("expected 6 faces, found {}", faces.len()),
            ));
        }
        let n = faces[0].width();
        for (k, f) in faces.iter().enumerate() {
            if f.width() != n || f.height() != n || n == 0 {
                return Err(Error::format(
                    what,
                    format!("face {k} is {}x{}, expected {n}x{n}", f.width(), f.height()),
                ));
            }
        }
        Ok(Self { faces })
    }

    /// Loads `{viewpoint}_skybox{0..5}_sami.jpg` of a scan, naming any missing or corrupt face.
    pub fn load(scans: &ScansDir, scan: &str, viewpoint: &str) -> Result<Self> {
        let faces = (0..SKYBOX_FACES)
            .map(|k| crate::io::read_rgb(&face_path(scans, scan, viewpoint, k)?))
            .collect::<Result<Vec<_>>>()?;
        Self::new(faces, &scans.skybox_path(scan, viewpoint, 0))
    }

    /// The side of a face in pixels.
    pub fn face_size(&self) -> u32 {
        self.faces[0].width()
    }

    /// The perspective view `spec` from a camera with this skybox and pose rotation.
    pub fn view(&self, viewpoint: &Viewpoint, spec: &ViewSpec) -> RgbImage {
        let samples = view_samples(&viewpoint.rotation(), self.face_size(), spec);
        sample_bilinear(&self.faces, &samples, spec.width, spec.height)
    }
}

/// Checks that every skybox face of every listed viewpoint exists, naming the first that does not.
pub fn check_skyboxes(scans: &ScansDir, scan: &str, viewpoints: &[&Viewpoint]) -> Result<()> {
    for v in viewpoints {
        for k in 0..SKYBOX_FACES {
            face_path(scans, scan, &v.image_id, k)?;
        }
    }
    Ok(())
}

/// The path of skybox face `k` of a viewpoint, or an error naming it when the file is not there.
fn face_path(
    scans: &ScansDir,
    scan: &str,
    viewpoint: &str,
    k: usize,
) -> Result<std::path::PathBuf> {
    let path = scans.skybox_path(scan, viewpoint, k);
    if !path.is_file() {
        return Err(Error::Missing {
            path,
            what: format!("skybox face {k} of viewpoint {viewpoint}"),
        });
    }
    Ok(path)
}

/// The file name of view `index` of a viewpoint: `{viewpoint}_{index}.jpg`.
pub fn view_file_name(viewpoint: &str, index: usize) -> String {
    format!("{viewpoint}_{index}.jpg")
}

/// How `write_views` cuts a viewpoint's views: `headings` views evenly spaced from heading 0.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    pub width: u32,
    pub height: u32,
    pub vfov_deg: f64,
    pub headings: usize,
    pub elevation_deg: f64,
}

/// Cuts `camera`'s views of every viewpoint of `scan` (or only `viewpoint`) from their skyboxes
/// and writes them to `out` as `{viewpoint}_{index}.jpg`, all at once when every one is made
/// (staged in `out/.views`). Each viewpoint is a unit of `progress`. Returns the number written.
pub fn write_views(
    scans: &ScansDir,
    scan: &str,
    viewpoint: Option<&str>,
    camera: &Camera,
    out: &Path,
    progress: &dyn crate::progress::Progress,
) -> Result<usize> {
    let all = scans.viewpoints(scan)?;
    let selected: Vec<&Viewpoint> = match viewpoint {
        Some(id) => vec![crate::matterport::find_viewpoint(&all, scan, id)?],
        None => all.iter().collect(),
    };
    check_skyboxes(scans, scan, &selected)?;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out, e))?;
    let staged = crate::io::StagedDir::new(&out.join(".views"))?;
    progress.start("views", selected.len() as u64);
    selected.par_iter().try_for_each(|v| -> Result<()> {
        let skybox = Skybox::load(scans, scan, &v.image_id)?;
        for i in 0..camera.headings {
            let spec = ViewSpec {
                width: camera.width,
                height: camera.height,
                vfov_deg: camera.vfov_deg,
                heading_deg: i as f64 * 360.0 / camera.headings as f64,
                elevation_deg: camera.elevation_deg,
            };
            let image = skybox.view(v, &spec);
            crate::io::write_image(&staged.path().join(view_file_name(&v.image_id, i)), &image)?;
        }
        progress.advance(1);
        Ok(())
    })?;
    progress.finish();
    staged.move_files_into(out)
}

//! Atomic output: files are written beside their destination and renamed into place, and folders are
//! staged under a hidden name and renamed when complete, so an error never leaves anything half-written.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use image::{ImageEncoder, RgbImage};

use crate::error::{Error, IoContext, Result};

/// A temporary sibling path of `path` (same folder, so a rename is atomic).
fn temp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let unique = format!(".{name}.{}.tmp", std::process::id());
    path.with_file_name(unique)
}

/// Writes `bytes` to `path` atomically, creating the parent folders.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).at(parent)?;
    }
    let tmp = temp_sibling(path);
    let result = (|| {
        let mut file = fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.at(path)
}

/// Serialises `value` as pretty JSON and writes it atomically.
pub fn write_json<T: serde::Serialize>(path: &Path, value: &T) -> Result<()> {
    let bytes = serde_json::to_vec_pretty(value).map_err(|err| Error::Json {
        path: path.to_path_buf(),
        err,
    })?;
    write_atomic(path, &bytes)
}

/// Reads and parses a JSON file, naming the file in any error.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let bytes = fs::read(path).at(path)?;
    serde_json::from_slice(&bytes).map_err(|err| Error::Json {
        path: path.to_path_buf(),
        err,
    })
}

/// Encodes an RGB image as JPEG with the given quality.
pub fn encode_jpeg(image: &RgbImage, quality: u8) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(image.as_raw().len() / 8);
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, quality)
        .encode_image(image)
        .expect("encoding into memory cannot fail");
    bytes
}

/// Encodes an RGB image as PNG.
pub fn encode_png(image: &RgbImage) -> Vec<u8> {
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(
            image.as_raw(),
            image.width(),
            image.height(),
            image::ExtendedColorType::Rgb8,
        )
        .expect("encoding into memory cannot fail");
    bytes
}

/// Writes an image atomically, as JPEG (quality 90) or PNG by the file's extension.
pub fn write_image(path: &Path, image: &RgbImage) -> Result<()> {
    let is_png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    let bytes = if is_png {
        encode_png(image)
    } else {
        encode_jpeg(image, 90)
    };
    write_atomic(path, &bytes)
}

/// Reads an image as RGB, naming the file when it is missing or cannot be decoded. A JPEG cut
/// short (no end-of-image marker: the decoder would fill the missing rows in without a word) is an
/// error too.
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    let bytes = fs::read(path).at(path)?;
    if let Some(why) = jpeg_cut_short(&bytes) {
        return Err(Error::format(path, why));
    }
    let image = image::load_from_memory(&bytes).map_err(|err| Error::Image {
        path: path.to_path_buf(),
        err,
    })?;
    Ok(image.to_rgb8())
}

/// Why JPEG data `bytes` is incomplete, or `None` when it is not a JPEG or ends with its
/// end-of-image marker (`FF D9`; a few bytes of padding after it are allowed).
fn jpeg_cut_short(bytes: &[u8]) -> Option<String> {
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return None;
    }
    let tail = &bytes[bytes.len().saturating_sub(64)..];
    let ended = tail.windows(2).any(|w| w == [0xFF, 0xD9]);
    (!ended).then(|| {
        format!(
            "the JPEG is cut short: its {} bytes end without the end-of-image marker",
            bytes.len()
        )
    })
}

/// A folder built under a hidden staging name beside its destination and renamed into place by
/// [`StagedDir::commit`]; dropped without a commit, it is removed.
pub struct StagedDir {
    staging: PathBuf,
    dest: PathBuf,
    committed: bool,
}

impl StagedDir {
    /// Starts staging `dest` (its parent is created).
    pub fn new(dest: &Path) -> Result<Self> {
        let staging = temp_sibling(dest);
        if staging.exists() {
            fs::remove_dir_all(&staging).at(&staging)?;
        }
        fs::create_dir_all(&staging).at(&staging)?;
        Ok(Self {
            staging,
            dest: dest.to_path_buf(),
            committed: false,
        })
    }

    /// The folder to write into.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Replaces `dest` with the staged folder.
    pub fn commit(mut self) -> Result<()> {
        if self.dest.exists() {
            fs::remove_dir_all(&self.dest).at(&self.dest)?;
        }
        fs::rename(&self.staging, &self.dest).at(&self.dest)?;
        self.committed = true;
        Ok(())
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = fs::remove_dir_all(&self.staging);
        }
    }
}

impl StagedDir {
    /// Moves every file of the staged folder into `dir` (replacing files of the same name) and
    /// removes the staging folder; returns the number of files moved.
    pub fn move_files_into(mut self, dir: &Path) -> Result<usize> {
        let mut n = 0;
        for entry in fs::read_dir(&self.staging).at(&self.staging)? {
            let entry = entry.at(&self.staging)?;
            let to = dir.join(entry.file_name());
            fs::rename(entry.path(), &to).at(&to)?;
            n += 1;
        }
        fs::remove_dir_all(&self.staging).at(&self.staging)?;
        self.committed = true;
        Ok(n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Big enough that a third of its JPEG lies within the entropy-coded rows, past the headers.
    fn picture() -> RgbImage {
        RgbImage::from_fn(256, 192, |x, y| {
            image::Rgb([(x * 7 % 251) as u8, (y * 5 + x) as u8, (x ^ y) as u8])
        })
    }

    #[test]
    fn a_picture_cut_short_is_an_error_naming_its_file() {
        let dir = tempfile::tempdir().unwrap();
        for (name, bytes) in [
            ("face.jpg", encode_jpeg(&picture(), 90)),
            ("face.png", encode_png(&picture())),
        ] {
            let whole = dir.path().join(name);
            fs::write(&whole, &bytes).unwrap();
            assert_eq!(read_rgb(&whole).unwrap().dimensions(), (256, 192), "{name}");
            // A third of the bytes, as a transfer cut off would leave them.
            let cut = dir.path().join(format!("cut_{name}"));
            fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
            let Err(err) = read_rgb(&cut) else {
                panic!("{name}: a third of the picture decoded without an error");
            };
            let err = err.to_string();
            assert!(err.contains(&format!("cut_{name}")), "{err}");
        }
        // The JPEG's error says what is wrong.
        let Err(err) = read_rgb(&dir.path().join("cut_face.jpg")) else {
            panic!("the cut JPEG decoded");
        };
        assert!(err.to_string().contains("cut short"), "{err}");
    }
}

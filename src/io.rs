//! Atomic output: files are written beside their destination and renamed into place, and folders are
//! staged under a hidden name and renamed when complete, so an error never leaves anything half-written.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use image::{ImageEncoder, RgbImage};

use crate::error::{Error, IoContext, Result};

/// A temporary sibling path of `path` (same folder, so a rename is atomic): `.NAME.PID.tmp`.
pub(crate) fn temp_sibling(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let unique = format!(".{name}.{}.tmp", std::process::id());
    path.with_file_name(unique)
}

/// Writes `bytes` to `path` atomically, creating the parent folders.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut files = StagedFiles::default();
    files.write(path, bytes)?;
    files.commit()
}

/// Files written beside their destinations under hidden names ([`temp_sibling`]) and renamed into
/// place together by [`StagedFiles::commit`], so that a write that fails (a full disk) changes
/// none of them; dropped without a commit, the staged files are removed.
#[derive(Default)]
pub struct StagedFiles {
    /// (staged, destination) pairs, in the order they were staged.
    pending: Vec<(PathBuf, PathBuf)>,
}

impl StagedFiles {
    /// Stages `bytes` for `path` (its parent folders are created).
    pub fn write(&mut self, path: &Path, bytes: &[u8]) -> Result<()> {
        self.write_with(path, |tmp| {
            let written = (|| {
                let mut file = fs::File::create(tmp)?;
                file.write_all(bytes)?;
                file.sync_all()
            })();
            written.at(path)
        })
    }

    /// Stages the file `write` writes at the path it is given, for `path`. The error `write`
    /// returns should name `path`.
    pub fn write_with(
        &mut self,
        path: &Path,
        write: impl FnOnce(&Path) -> Result<()>,
    ) -> Result<()> {
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            fs::create_dir_all(parent).at(parent)?;
        }
        let tmp = temp_sibling(path);
        // Pushed first, so that a failed write's remains are removed with the rest.
        self.pending.push((tmp.clone(), path.to_path_buf()));
        write(&tmp)
    }

    /// Renames every staged file into place, in the order they were staged.
    pub fn commit(mut self) -> Result<()> {
        while !self.pending.is_empty() {
            let (tmp, dest) = self.pending.remove(0);
            if let Err(e) = fs::rename(&tmp, &dest) {
                let _ = fs::remove_file(&tmp);
                return Err(e).at(&dest);
            }
        }
        Ok(())
    }
}

impl Drop for StagedFiles {
    fn drop(&mut self) {
        for (tmp, _) in &self.pending {
            let _ = fs::remove_file(tmp);
        }
    }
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

    /// `err` naming the path a file written into the staged folder will have once committed,
    /// rather than its hidden staging path.
    pub fn named(&self, err: Error) -> Error {
        match err {
            Error::Io { path, err } => {
                let path = match path.strip_prefix(&self.staging) {
                    Ok(rest) => self.dest.join(rest),
                    Err(_) => path,
                };
                Error::Io { path, err }
            }
            other => other,
        }
    }

    /// Replaces `dest` with the staged folder. An earlier `dest` is first moved aside under a
    /// hidden name and removed only once the new one is in place.
    pub fn commit(mut self) -> Result<()> {
        let aside = self.dest.exists().then(|| {
            let mut name = temp_sibling(&self.dest).into_os_string();
            name.push(".old");
            PathBuf::from(name)
        });
        if let Some(old) = &aside {
            fs::rename(&self.dest, old).at(&self.dest)?;
        }
        if let Err(e) = fs::rename(&self.staging, &self.dest) {
            if let Some(old) = &aside {
                let _ = fs::rename(old, &self.dest);
            }
            return Err(e).at(&self.dest);
        }
        self.committed = true;
        if let Some(old) = &aside {
            fs::remove_dir_all(old).at(old)?;
        }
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

/// Removes what writers killed midway left in `dir`: the hidden `.NAME.PID.tmp` files and folders
/// (and `.old` folders moved aside) of processes other than this one, and the scratch files that
/// Burn's own atomic write puts beside such a file (`.NAME.PID.tmp.PID-N.tmp`). Returns how many
/// it removed.
pub fn remove_stale(dir: &Path) -> Result<usize> {
    let own = std::process::id().to_string();
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    let mut removed = 0;
    for entry in fs::read_dir(dir).at(dir)? {
        let entry = entry.at(dir)?;
        let name = entry.file_name().to_string_lossy().into_owned();
        let pid = name
            .strip_prefix('.')
            .map(|rest| rest.strip_suffix(".old").unwrap_or(rest))
            .and_then(|rest| rest.strip_suffix(".tmp"))
            .and_then(|rest| rest.rsplit_once('.'))
            .map(|(before, tag)| {
                // Burn's scratch file beside one of ours: `PID-N`, the writer's process and a
                // counter, after our own `.tmp`.
                match tag.split_once('-') {
                    Some((pid, n)) if digits(n) && before.ends_with(".tmp") => pid,
                    _ => tag,
                }
            })
            .filter(|pid| digits(pid));
        if pid.is_none_or(|pid| pid == own) {
            continue;
        }
        let path = entry.path();
        if path.is_dir() {
            fs::remove_dir_all(&path).at(&path)?;
        } else {
            fs::remove_file(&path).at(&path)?;
        }
        removed += 1;
    }
    Ok(removed)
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

    #[test]
    fn what_a_killed_writer_left_is_removed_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        let own = std::process::id();
        for f in [
            ".metrics.csv.123.tmp",
            ".model.bpk.45.tmp",
            ".model.bpk.45.tmp.45-0.tmp",
            ".notes.tmp",
            ".notes.tmp.x-1.tmp",
            ".foo.123-4.tmp",
            "keep.txt",
            ".hidden",
            &format!(".mine.{own}.tmp"),
            &format!(".mine.{own}.tmp.{own}-3.tmp"),
        ] {
            fs::write(d.join(f), "x").unwrap();
        }
        for folder in [
            ".checkpoint-002.77.tmp",
            ".checkpoint-001.77.tmp.old",
            "checkpoint-001",
        ] {
            fs::create_dir_all(d.join(folder).join("inner")).unwrap();
        }
        assert_eq!(remove_stale(d).unwrap(), 5);
        let mut left: Vec<String> = fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        let mut expected = vec![
            ".hidden".to_string(),
            format!(".mine.{own}.tmp"),
            format!(".mine.{own}.tmp.{own}-3.tmp"),
            ".notes.tmp".into(),
            ".notes.tmp.x-1.tmp".into(),
            ".foo.123-4.tmp".into(),
            "checkpoint-001".into(),
            "keep.txt".into(),
        ];
        expected.sort();
        assert_eq!(left, expected);
    }

    #[test]
    fn a_committed_folder_replaces_the_earlier_one_whole() {
        let dir = tempfile::tempdir().unwrap();
        let dest = dir.path().join("scan");
        fs::create_dir_all(&dest).unwrap();
        fs::write(dest.join("old.txt"), "old").unwrap();
        let staged = StagedDir::new(&dest).unwrap();
        fs::write(staged.path().join("new.txt"), "new").unwrap();
        staged.commit().unwrap();
        assert!(!dest.join("old.txt").exists());
        assert_eq!(fs::read_to_string(dest.join("new.txt")).unwrap(), "new");
        let names: Vec<_> = fs::read_dir(dir.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "nothing moved aside is left");
    }
}

//! Where the shipped defaults (the detector, the instruction model, the tagger, the
//! configurations) are found: a relative path as given when it exists from the working folder,
//! else under the crate's own folder (the checkout this binary was built from).

use std::path::{Path, PathBuf};

/// A shipped model or configuration path: as given, or under the crate's folder when run from
/// elsewhere.
pub fn resolve_shipped(path: &Path) -> PathBuf {
    if path.exists() || path.is_absolute() {
        return path.to_path_buf();
    }
    let beside = Path::new(env!("CARGO_MANIFEST_DIR")).join(path);
    if beside.exists() {
        beside
    } else {
        path.to_path_buf()
    }
}

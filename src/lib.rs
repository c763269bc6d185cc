//! wayfinder: robotic mapping and guiding users through natural language instructions.
//!
//! A pure-Rust reimplementation, on the Burn deep-learning framework, of "Robotic mapping and
//! guiding users through natural language instructions" (2019). The crate reads and writes
//! Matterport3D's on-disk layout ([`matterport`]), cuts perspective views from skyboxes ([`views`]),
//! generates synthetic houses in that layout ([`world`]) with COCO object ground truth ([`coco`]),
//! finds and matches SIFT keypoints ([`sift`]), maps a scan ([`mapper`]) and writes instructions
//! with a GRU encoder-decoder trained on R2R ([`nmt`]).

pub mod classes;
pub mod cli;
pub mod coco;
pub mod coco_eval;
pub mod detector;
pub mod device;
pub mod draw;
pub mod error;
pub mod font;
pub mod graph;
pub mod guide;
pub mod io;
pub mod mapper;
pub mod matterport;
pub mod nmt;
pub mod parallel;
pub mod plot;
pub mod progress;
pub mod run_dir;
pub mod shipped;
pub mod sift;
pub mod stats;
pub mod views;
pub mod world;

pub use error::{Error, Result};

/// Keeps freed memory in the process instead of returning it to the system (glibc's `malloc`
/// settings; nothing elsewhere). Every SIFT octave and Burn tensor is a few megabytes; by default
/// glibc gives such blocks back with `munmap` or a heap trim and the next one of the same size
/// page-faults its way back in (page faults and kernel zeroing were ~8% of a SIFT pass). Blocks now
/// come from the heaps, which are never trimmed, instead of their own mappings (the detector's
/// larger buffers, up to 80 MB for the mask head, faulted ~450 MB back in per image; only a block
/// too large for a worker thread's heap, over 64 MiB, is still mapped there), so the resident size
/// stays at its peak for the life of the process.
pub fn keep_freed_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: mallopt only changes allocator parameters; called before other threads start.
    unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
    }
}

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
pub mod guide;
pub mod io;
pub mod mapper;
pub mod matterport;
pub mod nmt;
pub mod plot;
pub mod sift;
pub mod views;
pub mod world;

pub use error::{Error, Result};

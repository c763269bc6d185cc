//! wayfinder's integration tests: one test binary with a module per area.

mod cli;
mod coco;
mod common;
mod mapper;
mod matterport;
mod nmt;
mod sift;
mod views;
mod world;

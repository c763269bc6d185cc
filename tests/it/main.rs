//! wayfinder's integration tests: one test binary with a module per area.

mod cli;
mod coco;
mod common;
mod detector;
mod faults;
mod fuzz;
mod guide;
mod mapper;
mod matterport;
mod nmt;
mod parallel;
mod seq2seq;
mod sift;
mod views;
mod world;

//! spinrate: measures how fast an object spins (RPM) from a short phone video.
//!
//! - [`engine`]: the measurement pipeline as a library (decode → track → fit → rectify →
//!   angle → estimate).
//! - [`service`]: the HTTP service around it (routes, job queue and workers, SQLite storage).
//! - [`render`]: diagnostic pictures of a measurement (overlay on a frame, plots) as PNG.
//! - [`synth`]: synthetic clips of a spinning object with exact ground truth (tests, demo).
//! - [`cli`]: the command line (`spinrate estimate`, `eval`, `bench`, `serve`).

pub mod cli;
pub mod engine;
pub mod guidance;
pub mod render;
pub mod service;
pub mod synth;

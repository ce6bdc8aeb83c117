//! The measurement pipeline: decode → track → fit → rectify → angle → estimate.
//!
//! Each stage is a module with plain data in and out; only `decode` touches files. The
//! [`Engine`] strings them together for one clip and is all the CLI and the service call.

pub mod alias;
pub mod angle;
pub mod blur;
pub mod decode;
pub mod error;
pub mod estimate;
pub mod fit;
pub mod homography;
pub mod image;
pub mod locate;
pub mod memory;
pub mod onnx_flow;
pub mod parallel;
pub mod pipeline;
pub mod polar;
pub mod radial_lines;
pub mod rectify;
pub mod refine;
pub mod shutter;
pub mod similarity;
pub mod smear;
pub mod stats;
pub mod track;
pub mod types;
pub mod veil;

pub use error::EngineError;
pub use pipeline::{Engine, JobControl};
pub use track::{Track, Tracker};
pub use types::*;

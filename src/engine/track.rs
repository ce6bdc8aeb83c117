//! Point tracking: a grid of query points followed through the analysis window.
//!
//! Trackers sit behind [`Tracker`] so a learned flow model can replace the built-in
//! pyramidal Lucas–Kanade tracker.

use super::error::EngineError;
use super::image::Frame;

/// One query point's path: `positions[i]` is where it is in frame `i` (working pixels),
/// `None` from the frame where the tracker lost it on.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub positions: Vec<Option<(f64, f64)>>,
}

impl Track {
    /// The positions up to the first loss.
    pub fn valid_prefix(&self) -> Vec<(f64, f64)> {
        self.positions.iter().map_while(|p| *p).collect()
    }
}

/// Follows query points through a run of frames.
pub trait Tracker: Send + Sync {
    /// Shown in diagnostics: which tracker ran.
    fn name(&self) -> String;

    /// Tracks every query point (given in frame 0's working pixels) through all `frames`.
    /// Returns one [`Track`] per query, in order, each with `frames.len()` entries.
    fn track(&self, frames: &[Frame], queries: &[(f64, f64)]) -> Result<Vec<Track>, EngineError>;
}

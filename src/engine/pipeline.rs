//! Strings the stages together for one clip.

use std::path::Path;
use std::sync::atomic::AtomicBool;

use super::error::EngineError;
use super::track::Tracker;
use super::types::{MeasureOptions, Measurement};

/// Lets a caller watch and stop a running measurement.
pub struct JobControl<'a> {
    /// Called with the fraction done, 0.0..=1.0.
    pub progress: &'a (dyn Fn(f32) + Sync),
    /// Checked between stages and inside long loops; set it to stop with [`EngineError::Canceled`].
    pub cancel: &'a AtomicBool,
}

/// A measurement engine with its tracker. Cheap to share between threads.
pub struct Engine {
    tracker: Box<dyn Tracker>,
}

impl Engine {
    pub fn new(tracker: Box<dyn Tracker>) -> Self {
        Self { tracker }
    }

    pub fn tracker_name(&self) -> String {
        self.tracker.name()
    }

    /// Measures one clip file.
    pub fn measure(
        &self,
        path: &Path,
        options: &MeasureOptions,
        control: &JobControl<'_>,
    ) -> Result<Measurement, EngineError> {
        let _ = (path, options, control);
        todo!("pipeline under construction")
    }
}

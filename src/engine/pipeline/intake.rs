//! Takes the decoder's frames for one measurement, as they come: an excerpt (the measurement
//! window and a little context after it) is kept and measured as soon as it is complete,
//! while decoding goes on; every later frame is folded into the whole-clip angle series and
//! dropped at once. Memory is the excerpt's frames and one series segment, whatever the
//! clip's length.

use std::time::Instant;

use super::continuation::Continuation;
use super::{Engine, JobControl, ms};
use crate::engine::decode::{FrameSink, Readout, Want};
use crate::engine::error::EngineError;
use crate::engine::image::{Frame, Plane, REPEAT_MEAN_ABS_DIFF};
use crate::engine::types::{MeasureOptions, Measurement, TimeWindow};

/// Without a window the measurement window is the clip's first this many seconds (the
/// thesis measured on about 30 frames; a hand-spun object slows down, so the whole clip's
/// mean misses the speed it was filmed at: see the README for the DGBP figures)…
const AUTO_WINDOW_S: f64 = 1.5;
/// …and any window holds at most this many frames (a high frame rate fills it sooner): the
/// tracker's and the geometry search's cost is that of this many frames at most.
pub const MAX_WINDOW_FRAMES: usize = 64;
/// The excerpt starts this long before the window and spans at least [`EXCERPT_S`]: a slow
/// object must sweep enough of its disc for its outline to be found (a card at 10 RPM sweeps
/// 60° in a 1 s window, and its outline from that alone came out wrong), and a repeat of its
/// picture must fall inside for the cross-check to see it.
const EXCERPT_BEFORE_S: f64 = 0.5;
const EXCERPT_S: f64 = 4.0;
/// Frames in the excerpt at most (its memory, about 0.35 MB each at the working size).
pub const MAX_EXCERPT_FRAMES: usize = 128;

/// What the intake made of a clip's frames.
pub(super) struct Taken {
    /// The excerpt's measurement.
    pub measurement: Measurement,
    /// The series past the excerpt, still to be finished.
    pub continuation: Option<Continuation>,
    /// Repeated frames dropped past the excerpt.
    pub repeated: usize,
    /// Time spent measuring rather than waiting for frames, ms.
    pub busy_ms: f64,
    /// The part of it spent on the series past the excerpt, ms.
    pub series_ms: f64,
}

/// The excerpt being collected, then measured with what comes after it.
enum Stage {
    Excerpt(Vec<Frame>),
    /// The excerpt is measured; later frames extend its series (when there is one to extend).
    Following(Box<Measurement>, Option<Box<Continuation>>),
}

pub(super) struct Intake<'a> {
    engine: &'a Engine,
    options: &'a MeasureOptions,
    control: &'a JobControl<'a>,
    stage: Stage,
    /// The window, and when the excerpt ends, once the first frame's time is known.
    ends_s: Option<(TimeWindow, f64)>,
    /// Grey plane of the last frame used past the excerpt, to drop a phone's repeated frames.
    last_gray: Option<Plane>,
    repeated: usize,
    busy_ms: f64,
    series_ms: f64,
    readout: Option<Readout>,
}

impl<'a> Intake<'a> {
    pub fn new(
        engine: &'a Engine,
        options: &'a MeasureOptions,
        control: &'a JobControl<'a>,
    ) -> Self {
        Self {
            engine,
            options,
            control,
            stage: Stage::Excerpt(Vec::new()),
            ends_s: None,
            last_gray: None,
            repeated: 0,
            busy_ms: 0.0,
            series_ms: 0.0,
            readout: None,
        }
    }

    /// What the decoder is asked for: with a window, its excerpt only.
    pub fn decode_window(options: &MeasureOptions) -> Option<TimeWindow> {
        options.window.map(|w| {
            let start_s = (w.start_s - EXCERPT_BEFORE_S).max(0.0);
            TimeWindow {
                start_s,
                end_s: w.end_s.max(start_s + EXCERPT_S),
            }
        })
    }

    /// The window and where the excerpt ends, from the first frame's time.
    fn ends_from(&self, first_s: f64) -> (TimeWindow, f64) {
        let window = self.options.window.unwrap_or(TimeWindow {
            start_s: first_s,
            end_s: first_s + AUTO_WINDOW_S,
        });
        (window, window.end_s.max(first_s + EXCERPT_S))
    }

    /// Measures the excerpt and moves on to following the rest.
    fn measure_excerpt(&mut self) -> Result<(), EngineError> {
        let Stage::Excerpt(frames) = &mut self.stage else {
            return Ok(());
        };
        let frames = std::mem::take(frames);
        let started = Instant::now();
        let (first, last) = match (frames.first(), frames.last()) {
            (Some(first), Some(last)) => (first.t_s, last.t_s),
            _ => (0.0, 0.0),
        };
        let window = self.ends_s.map_or(
            TimeWindow {
                start_s: first,
                end_s: last,
            },
            |(window, _)| window,
        );
        let (measurement, continuation) = self.engine.measure_excerpt(
            frames,
            window,
            self.readout,
            self.options,
            self.control,
        )?;
        self.stage = Stage::Following(Box::new(measurement), continuation.map(Box::new));
        self.busy_ms += ms(started);
        Ok(())
    }

    /// Whether a frame past the excerpt repeats the one used before it (a phone's hiccup).
    fn repeats(&self, frame: &Frame) -> bool {
        self.last_gray
            .as_ref()
            .is_some_and(|last| last.mean_abs_diff(&frame.gray) < REPEAT_MEAN_ABS_DIFF)
    }

    /// Measures the excerpt if the clip ended inside it.
    pub fn finish(mut self) -> Result<Taken, EngineError> {
        self.measure_excerpt()?;
        let Stage::Following(measurement, continuation) = self.stage else {
            unreachable!("measure_excerpt moves on")
        };
        Ok(Taken {
            measurement: *measurement,
            continuation: continuation.map(|c| *c),
            repeated: self.repeated,
            busy_ms: self.busy_ms,
            series_ms: self.series_ms,
        })
    }
}

impl FrameSink for Intake<'_> {
    fn readout(&mut self, readout: Readout) {
        self.readout = Some(readout);
    }

    fn wants(&mut self, t_s: f64) -> Result<Want, EngineError> {
        if self
            .control
            .cancel
            .load(std::sync::atomic::Ordering::Relaxed)
        {
            return Err(EngineError::Canceled);
        }
        let (_, excerpt_end) = match self.ends_s {
            Some(ends) => ends,
            None => *self.ends_s.insert(self.ends_from(t_s)),
        };
        if let Stage::Excerpt(frames) = &self.stage {
            if t_s <= excerpt_end + 1e-6 && frames.len() < MAX_EXCERPT_FRAMES {
                return Ok(Want::Take);
            }
            self.measure_excerpt()?;
        }
        match &self.stage {
            Stage::Following(_, Some(continuation)) if continuation.wants(t_s) => Ok(Want::Take),
            Stage::Following(_, Some(_)) => Ok(Want::Skip),
            _ => Ok(Want::Stop),
        }
    }

    fn take(&mut self, frame: Frame) -> Result<(), EngineError> {
        match &mut self.stage {
            Stage::Excerpt(frames) => frames.push(frame),
            Stage::Following(_, Some(_)) => {
                if self.repeats(&frame) {
                    self.repeated += 1;
                    return Ok(());
                }
                let started = Instant::now();
                if let Stage::Following(_, Some(continuation)) = &mut self.stage {
                    continuation.push(&frame);
                }
                // Kept by move: the frame is done with.
                self.last_gray = Some(frame.gray);
                self.busy_ms += ms(started);
                self.series_ms += ms(started);
            }
            Stage::Following(_, None) => {}
        }
        Ok(())
    }

    fn restart(&mut self) {
        self.stage = Stage::Excerpt(Vec::new());
        self.ends_s = None;
        self.last_gray = None;
        self.repeated = 0;
    }
}

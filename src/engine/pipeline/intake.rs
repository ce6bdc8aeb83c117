//! Takes the decoder's frames for one measurement, as they come: an excerpt (the measurement
//! window and a little context after it) is kept and measured as soon as it is complete, on
//! a thread of its own while decoding goes on; every later frame is folded into the
//! whole-clip angle series and dropped at once. Memory is the excerpt's frames, the frames
//! decoded while it is measured (at most [`MAX_QUEUED_FRAMES`]) and one series segment,
//! whatever the clip's length.

use std::thread::{Scope, ScopedJoinHandle};
use std::time::Instant;

use super::continuation::Continuation;
use super::follower::Follower;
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
/// Frames decoded ahead while the excerpt is measured, at most: when they are all waiting,
/// decoding waits for the measurement (about 1.5 s of a 30 fps clip, 0.2 s at 240 fps).
pub const MAX_QUEUED_FRAMES: usize = 48;

/// What measuring an excerpt gives.
type ExcerptOutcome = Result<(Measurement, Option<Continuation>), EngineError>;

/// What the intake made of a clip's frames.
pub(super) struct Taken {
    /// The excerpt's measurement.
    pub measurement: Measurement,
    /// The series past the excerpt, still to be finished.
    pub continuation: Option<Continuation>,
    /// Repeated frames dropped past the excerpt.
    pub repeated: usize,
    /// Time decoding was held up by the measurement, ms.
    pub busy_ms: f64,
    /// Time the follower spent on the series past the excerpt (alongside decoding), ms.
    pub series_ms: f64,
}

/// The excerpt being collected, measured, then followed by what comes after it.
enum Stage<'scope> {
    Excerpt(Vec<Frame>),
    /// The excerpt is being measured; the frames decoded meanwhile wait, in order.
    Measuring(ScopedJoinHandle<'scope, ExcerptOutcome>, Vec<Frame>),
    /// The excerpt is measured; later frames extend its series (when there is one to extend).
    Following(Box<Measurement>, Option<Follower<'scope>>),
}

pub(super) struct Intake<'scope, 'a> {
    /// Where the excerpt's measurement runs while decoding goes on.
    scope: &'scope Scope<'scope, 'a>,
    engine: &'a Engine,
    options: &'a MeasureOptions,
    control: &'a JobControl<'a>,
    stage: Stage<'scope>,
    /// The window, and when the excerpt ends, once the first frame's time is known.
    ends_s: Option<(TimeWindow, f64)>,
    /// Grey plane of the last frame used past the excerpt, to drop a phone's repeated frames.
    last_gray: Option<Plane>,
    repeated: usize,
    /// Time decoding was held up: measuring the excerpt here or waiting for it, waiting for
    /// the follower.
    busy_ms: f64,
    readout: Option<Readout>,
}

impl<'scope, 'a> Intake<'scope, 'a> {
    pub fn new(
        scope: &'scope Scope<'scope, 'a>,
        engine: &'a Engine,
        options: &'a MeasureOptions,
        control: &'a JobControl<'a>,
    ) -> Self {
        Self {
            scope,
            engine,
            options,
            control,
            stage: Stage::Excerpt(Vec::new()),
            ends_s: None,
            last_gray: None,
            repeated: 0,
            busy_ms: 0.0,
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

    /// The window the excerpt is measured over (its own span when no frame said where the
    /// window lies).
    fn excerpt_window(&self, frames: &[Frame]) -> TimeWindow {
        let (first, last) = match (frames.first(), frames.last()) {
            (Some(first), Some(last)) => (first.t_s, last.t_s),
            _ => (0.0, 0.0),
        };
        self.ends_s.map_or(
            TimeWindow {
                start_s: first,
                end_s: last,
            },
            |(window, _)| window,
        )
    }

    /// The measurement of the complete excerpt `frames`, to run here or on a thread of its own.
    fn excerpt_job(&self, frames: Vec<Frame>) -> impl FnOnce() -> ExcerptOutcome + Send + use<'a> {
        let window = self.excerpt_window(&frames);
        let (engine, readout, options, control) =
            (self.engine, self.readout, self.options, self.control);
        move || engine.measure_excerpt(frames, window, readout, options, control)
    }

    /// Starts measuring the complete excerpt on its own thread; decoding goes on meanwhile.
    fn start_measuring(&mut self) {
        let Stage::Excerpt(frames) = &mut self.stage else {
            return;
        };
        let frames = std::mem::take(frames);
        let job = self.excerpt_job(frames);
        let measuring = tracing::Span::current();
        let handle = self.scope.spawn(move || measuring.in_scope(job));
        self.stage = Stage::Measuring(handle, Vec::new());
    }

    /// Waits for the excerpt's measurement (measuring it here if it has not started), then
    /// folds the frames that waited into its series.
    fn finish_measuring(&mut self) -> Result<(), EngineError> {
        let started = Instant::now();
        let (outcome, waiting) =
            match std::mem::replace(&mut self.stage, Stage::Excerpt(Vec::new())) {
                Stage::Excerpt(frames) => (self.excerpt_job(frames)(), Vec::new()),
                Stage::Measuring(handle, waiting) => {
                    let outcome = handle
                        .join()
                        .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
                    (outcome, waiting)
                }
                following @ Stage::Following(..) => {
                    self.stage = following;
                    return Ok(());
                }
            };
        let (measurement, continuation) = outcome?;
        let follower = continuation.map(|c| Follower::start(self.scope, c));
        self.stage = Stage::Following(Box::new(measurement), follower);
        self.busy_ms += ms(started);
        for frame in waiting {
            if let Stage::Following(_, Some(follower)) = &self.stage
                && follower.wants(frame.t_s)
            {
                self.follow(frame);
            }
        }
        Ok(())
    }

    /// Hands a frame past the excerpt to the series, unless it repeats the one before.
    fn follow(&mut self, frame: Frame) {
        if self.repeats(&frame) {
            self.repeated += 1;
            return;
        }
        let Stage::Following(_, Some(follower)) = &mut self.stage else {
            return;
        };
        let gray = frame.gray.clone();
        let started = Instant::now();
        follower.push(frame);
        // Waiting for a follower that is behind holds the decoding back.
        self.busy_ms += ms(started);
        self.last_gray = Some(gray);
    }

    /// Whether a frame past the excerpt repeats the one used before it (a phone's hiccup).
    fn repeats(&self, frame: &Frame) -> bool {
        self.last_gray
            .as_ref()
            .is_some_and(|last| last.mean_abs_diff(&frame.gray) < REPEAT_MEAN_ABS_DIFF)
    }

    /// Measures the excerpt if the clip ended inside it, or waits for its measurement.
    pub fn finish(mut self) -> Result<Taken, EngineError> {
        self.finish_measuring()?;
        let Stage::Following(measurement, follower) = self.stage else {
            unreachable!("finish_measuring moves on")
        };
        let (continuation, series_ms) = match follower.map(Follower::finish) {
            Some((continuation, ms)) => (Some(continuation), ms),
            None => (None, 0.0),
        };
        Ok(Taken {
            measurement: *measurement,
            continuation,
            repeated: self.repeated,
            busy_ms: self.busy_ms,
            series_ms,
        })
    }
}

impl FrameSink for Intake<'_, '_> {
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
            self.start_measuring();
        }
        if let Stage::Measuring(_, waiting) = &self.stage {
            if waiting.len() < MAX_QUEUED_FRAMES {
                return Ok(Want::Take);
            }
            self.finish_measuring()?;
        }
        match &self.stage {
            Stage::Following(_, Some(follower)) if follower.wants(t_s) => Ok(Want::Take),
            Stage::Following(_, Some(_)) => Ok(Want::Skip),
            _ => Ok(Want::Stop),
        }
    }

    fn take(&mut self, frame: Frame) -> Result<(), EngineError> {
        match &mut self.stage {
            Stage::Excerpt(frames) | Stage::Measuring(_, frames) => frames.push(frame),
            Stage::Following(_, Some(_)) => self.follow(frame),
            Stage::Following(_, None) => {}
        }
        Ok(())
    }

    fn restart(&mut self) {
        // A measurement already running is of frames timed wrongly: it is let finish, unused.
        if let Stage::Measuring(handle, _) =
            std::mem::replace(&mut self.stage, Stage::Excerpt(Vec::new()))
        {
            let _ = handle.join();
        }
        self.ends_s = None;
        self.last_gray = None;
        self.repeated = 0;
    }
}

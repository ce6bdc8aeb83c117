//! The measurement window's frames and times as the later stages see them: repeated frames
//! dropped, and the frame differences' own times.

use std::ops::Range;

use super::MIN_FRAMES;
use crate::engine::error::EngineError;
use crate::engine::image::{Frame, REPEAT_MEAN_ABS_DIFF};
use crate::engine::stats::median;
use crate::engine::types::{MeasureOptions, TimeWindow};

/// Frames with their times, the window's indices and the consecutive differences' times.
pub(super) struct Timeline {
    pub frames: Vec<Frame>,
    pub times: Vec<f64>,
    /// Indices of the frames in the measurement window. The frames after it (the excerpt's
    /// context) help locate the object and check for a repeat.
    pub window: Range<usize>,
    /// Difference `i` of frames `i` and `i + 1` stands at their midpoint.
    pub diff_times: Vec<f64>,
    /// The differences between the window's frames.
    pub diff_window: Range<usize>,
    /// Median time between frames, seconds.
    pub frame_interval: f64,
    /// The window asked for (or chosen for the clip).
    pub asked: TimeWindow,
}

impl Timeline {
    /// An excerpt's frames, repeated ones dropped, with (up to `window_frames` of) those in
    /// `window` as the measurement window; also says how many frames were dropped.
    pub fn new(
        frames: Vec<Frame>,
        window: TimeWindow,
        window_frames: usize,
    ) -> Result<(Self, usize), EngineError> {
        let received = frames.len();
        let frames = drop_repeated_frames(frames);
        let repeated = received - frames.len();
        let times: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
        let asked = window;
        let start = times.partition_point(|t| *t < asked.start_s - 1e-6);
        let end = times.partition_point(|t| *t <= asked.end_s + 1e-6);
        let window = start..end.max(start).min(start + window_frames);
        if window.len() < MIN_FRAMES {
            return Err(EngineError::TooFewFrames {
                found: window.len(),
                needed: MIN_FRAMES,
            });
        }
        let frame_interval = median(&times.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>())
            .unwrap_or(1.0 / 30.0);
        let diff_times = times.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
        let diff_window = window.start..window.end - 1;
        let timeline = Self {
            frames,
            times,
            window,
            diff_times,
            diff_window,
            frame_interval,
            asked,
        };
        Ok((timeline, repeated))
    }

    pub fn window_frames(&self) -> &[Frame] {
        &self.frames[self.window.clone()]
    }

    /// The times of the differences between the window's frames.
    pub fn window_diff_times(&self) -> &[f64] {
        &self.diff_times[self.diff_window.clone()]
    }

    /// The window's frames with the times of their differences, as a judging takes them.
    pub fn window_with_diff_times(&self) -> (&[Frame], &[f64]) {
        (self.window_frames(), self.window_diff_times())
    }

    pub fn window_times(&self) -> &[f64] {
        &self.times[self.window.clone()]
    }

    /// Seconds from the window's first frame to its last.
    pub fn window_span_s(&self) -> f64 {
        self.times[self.window.end - 1] - self.times[self.window.start]
    }
}

/// A window that held more frames than are measured at once: the speed is measured over its
/// first frames, and the angle series carries it over the rest (see [`super::window_span`]).
#[derive(Debug, Clone, Copy)]
pub(super) struct WindowCut {
    pub asked: TimeWindow,
    pub measured: TimeWindow,
    pub frames: usize,
}

impl WindowCut {
    /// What the measurement says when the speed stays the one over the first frames.
    pub fn note(&self) -> String {
        format!(
            "the window {:.2}–{:.2} s holds more frames than are measured at once: the speed \
             is measured over its first {} frames ({:.2}–{:.2} s), and the speed profile covers \
             the rest",
            self.asked.start_s,
            self.asked.end_s,
            self.frames,
            self.measured.start_s,
            self.measured.end_s
        )
    }
}

/// The window as measured: the one asked for, unless it held more frames than a window may
/// (then the span of those measured, and the cut), or the span the intake chose.
pub(super) fn measured_window(
    timeline: &Timeline,
    options: &MeasureOptions,
) -> (TimeWindow, Option<WindowCut>) {
    let measured = TimeWindow {
        start_s: timeline.times[timeline.window.start],
        end_s: timeline.times[timeline.window.end - 1],
    };
    let asked = timeline.asked;
    let cut_short = timeline
        .times
        .get(timeline.window.end)
        .is_some_and(|t| *t <= asked.end_s + 1e-6);
    if cut_short {
        let frames = timeline.window.len();
        let cut = WindowCut {
            asked,
            measured,
            frames,
        };
        return (measured, Some(cut));
    }
    let shown = if options.window.is_some() {
        asked
    } else {
        measured
    };
    (shown, None)
}

/// A phone sometimes repeats a frame: it shows an earlier moment under a later timestamp,
/// which would read as a stall. Pixel-identical successors are dropped.
fn drop_repeated_frames(frames: Vec<Frame>) -> Vec<Frame> {
    let mut keep = vec![true; frames.len()];
    let mut last_kept = 0;
    for i in 1..frames.len() {
        if frames[last_kept].gray.mean_abs_diff(&frames[i].gray) < REPEAT_MEAN_ABS_DIFF {
            keep[i] = false;
        } else {
            last_kept = i;
        }
    }
    // A scene where most frames repeat is a still picture, not a phone's hiccup: measure it
    // as it is, and let the estimate say it does not turn.
    if keep.iter().filter(|k| **k).count() * 2 < frames.len() {
        return frames;
    }
    frames
        .into_iter()
        .zip(keep)
        .filter_map(|(frame, keep)| keep.then_some(frame))
        .collect()
}

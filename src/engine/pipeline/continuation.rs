//! The angle series carried on past the excerpt (the measurement window and its context), frame by frame as the decoder
//! delivers them, in segments: the whole clip's speed profile (a spin-down's picture) at a
//! memory cost that does not grow with the clip.
//!
//! Each segment holds [`SEGMENT`] frame differences. The chosen speed is followed through
//! every lag inside it, as over the window, and its angles are solved; the segment's first
//! [`OVERLAP`] differences are the previous segment's last, whose angles are known, so the new
//! angles continue the series without a jump. The speed each segment ends at seeds the next.

use super::timeline::WindowCut;
use crate::engine::estimate::{CorrelationCache, follow, solve_angles};
use crate::engine::image::Frame;
use crate::engine::polar::{PolarCorrelator, PolarSpectra};

/// Frame differences per segment: long lags give precision, and the solve grows with its cube.
const SEGMENT: usize = 64;
/// Differences shared by consecutive segments (their angles tie the segments together).
pub(super) const OVERLAP: usize = 8;
/// Frames are skipped while the object turns less than this share of its fold between the
/// frames used: far from the sampling limit, so a speed that doubles is still followed.
const STEP_SHARE_OF_FOLD: f64 = 0.2;
/// Frames used per second at least, whatever the motion.
const MIN_RATE_HZ: f64 = 30.0;

/// What the excerpt leaves for the rest of the clip.
pub(super) struct FollowOn {
    pub correlator: PolarCorrelator,
    /// The answer's speed, degrees per second (signed).
    pub rate_deg_s: f64,
    /// Within this period turns cannot be told apart (the polar pass's fold).
    pub fold_deg: f64,
    /// Median time between the window's frames.
    pub frame_interval: f64,
    /// The excerpt's angle series, (time s, angle deg) at each frame difference.
    pub points: Vec<(f64, f64)>,
    /// Where the window held more frames than were measured: the series gives the speed over
    /// all of it.
    pub cut: Option<WindowCut>,
}

/// Follows the speed through the frames after the excerpt.
pub(super) struct Continuation {
    correlator: PolarCorrelator,
    frame_interval: f64,
    fold_deg: f64,
    rate_deg_s: f64,
    /// Frames closer together than this are skipped (seconds, with half a frame's slack).
    min_spacing_s: f64,
    /// The last frame used: its time and spectra.
    last: (f64, PolarSpectra),
    /// The segment being filled: difference spectra and their times.
    differences: Vec<PolarSpectra>,
    times: Vec<f64>,
    /// Angles of the segment's first differences (the overlap), known from before.
    known: Vec<f64>,
    /// The series past the excerpt.
    points: Vec<(f64, f64)>,
    /// Where the speed could no longer be followed, if it could not to the end.
    lost_at_s: Option<f64>,
    cut: Option<WindowCut>,
}

impl Continuation {
    /// Starts from the excerpt's last frames (`tail`, at least [`OVERLAP`] + 1 of them, whose
    /// differences are the last of `follow_on.points`).
    pub fn new(follow_on: FollowOn, tail: &[Frame]) -> Option<Self> {
        let FollowOn {
            correlator,
            rate_deg_s,
            fold_deg,
            frame_interval,
            points,
            cut,
        } = follow_on;
        if tail.len() < OVERLAP + 1 || points.len() < OVERLAP {
            return None;
        }
        let tail = &tail[tail.len() - OVERLAP - 1..];
        let spectra: Vec<PolarSpectra> = tail.iter().map(|f| correlator.spectra(f)).collect();
        let differences: Vec<PolarSpectra> =
            spectra.windows(2).map(|w| w[1].minus(&w[0])).collect();
        let times = tail
            .windows(2)
            .map(|w| 0.5 * (w[0].t_s + w[1].t_s))
            .collect();
        let known = points[points.len() - OVERLAP..]
            .iter()
            .map(|p| p.1)
            .collect();
        let step = rate_deg_s.abs() * frame_interval;
        let by_motion = (STEP_SHARE_OF_FOLD * fold_deg / step.max(1e-9)).floor();
        let by_rate = (1.0 / (MIN_RATE_HZ * frame_interval)).floor();
        let stride = by_motion.min(by_rate).max(1.0);
        let last_frame = tail.last().expect("the tail holds frames");
        let last = (
            last_frame.t_s,
            spectra.into_iter().last().expect("one per frame"),
        );
        Some(Self {
            correlator,
            frame_interval,
            fold_deg,
            rate_deg_s,
            min_spacing_s: (stride - 0.5) * frame_interval,
            last,
            differences,
            times,
            known,
            points: Vec::new(),
            lost_at_s: None,
            cut,
        })
    }

    /// Median time between the window's frames.
    pub fn frame_interval(&self) -> f64 {
        self.frame_interval
    }

    /// Frames closer than this (seconds) to the last one used are skipped.
    pub fn min_spacing_s(&self) -> f64 {
        self.min_spacing_s
    }

    /// The time of the last frame used.
    pub fn last_s(&self) -> f64 {
        self.last.0
    }

    /// Whether the speed could no longer be followed (later frames are of no use).
    pub fn is_lost(&self) -> bool {
        self.lost_at_s.is_some()
    }

    /// Takes the next frame used.
    pub fn push(&mut self, frame: &Frame) {
        if self.lost_at_s.is_some() {
            return;
        }
        let spectra = self.correlator.spectra(frame);
        self.differences.push(spectra.minus(&self.last.1));
        self.times.push(0.5 * (self.last.0 + frame.t_s));
        self.last = (frame.t_s, spectra);
        if self.differences.len() >= SEGMENT {
            self.solve_segment();
        }
    }

    /// Where the window held more frames than were measured.
    pub fn cut(&self) -> Option<WindowCut> {
        self.cut
    }

    /// Solves what is left; returns the series past the excerpt.
    pub fn finish(mut self) -> (Vec<(f64, f64)>, Option<f64>) {
        if self.differences.len() > OVERLAP + 2 {
            self.solve_segment();
        }
        (self.points, self.lost_at_s)
    }

    fn solve_segment(&mut self) {
        let n = self.differences.len();
        let mut cache = CorrelationCache::new(&self.correlator, &self.differences);
        let followed = follow(
            &mut cache,
            &self.times,
            0..n,
            self.rate_deg_s,
            self.fold_deg,
        )
        .filter(|h| h.pairs.len() >= n);
        let Some(hypothesis) = followed else {
            self.lost_at_s = Some(self.times[0]);
            return;
        };
        let angles = solve_angles(&hypothesis.pairs, &self.times, 0..n, &hypothesis.model);
        let offset = self
            .known
            .iter()
            .zip(&angles)
            .map(|(known, solved)| known - solved)
            .sum::<f64>()
            / self.known.len() as f64;
        let placed: Vec<f64> = angles.iter().map(|a| a + offset).collect();
        self.points.extend(
            self.times[self.known.len()..]
                .iter()
                .copied()
                .zip(placed[self.known.len()..].iter().copied()),
        );
        let model = hypothesis.model;
        self.rate_deg_s = model.omega + model.alpha * (self.times[n - 1] - model.t_ref);
        self.known = placed[n - OVERLAP..].to_vec();
        self.differences.drain(..n - OVERLAP);
        self.times.drain(..n - OVERLAP);
    }
}

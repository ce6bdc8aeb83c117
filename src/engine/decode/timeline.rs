//! Interval statistics of a clip's frame times: rate, dropped and repeated frames.

use super::DROPPED_FRAME_INTERVAL_RATIO;

/// Interval statistics of a clip's frame times.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct TimelineStats {
    /// Median of the positive intervals; `None` with fewer than two distinct times.
    median_interval: Option<f64>,
    /// Mean of the regular intervals (positive, not hiding a dropped frame). Phones alternate
    /// intervals (33.0, 34.0, 33.0 ms for 30 fps), so the median alone is biased by ~1 %.
    pub(super) mean_regular_interval: Option<f64>,
    pub(super) dropped_frames: usize,
    /// Frames sharing their predecessor's time.
    pub(super) same_time_frames: usize,
    /// Last time minus first.
    pub(super) span_s: f64,
}

/// Whole-clip timing, measured from timestamps or assumed from a rate.
#[derive(Debug, Clone, PartialEq)]
pub(super) enum Timeline {
    Measured(TimelineStats),
    /// Timed by frame index at this rate (0 = unknown).
    ByIndex(f64),
}

impl Timeline {
    pub(super) fn fps(&self) -> Option<f64> {
        match self {
            Self::Measured(stats) => stats.mean_regular_interval.map(|dt| 1.0 / dt),
            Self::ByIndex(fps) => (*fps > 0.0).then_some(*fps),
        }
    }
}

/// `times` in presentation order, seconds.
pub(super) fn analyse_timeline(times: &[f64]) -> TimelineStats {
    let mut intervals = Vec::with_capacity(times.len());
    let mut same_time_frames = 0;
    for pair in times.windows(2) {
        let dt = pair[1] - pair[0];
        if dt > 0.0 {
            intervals.push(dt);
        } else {
            same_time_frames += 1;
        }
    }
    let median_interval = crate::engine::stats::median(&intervals);
    let dropped_frames = median_interval.map_or(0, |median| {
        intervals
            .iter()
            .filter(|&&dt| dt > DROPPED_FRAME_INTERVAL_RATIO * median)
            .map(|&dt| ((dt / median).round() as usize).saturating_sub(1))
            .sum()
    });
    let regular: Vec<f64> = median_interval.map_or_else(Vec::new, |median| {
        intervals
            .iter()
            .copied()
            .filter(|&dt| dt <= DROPPED_FRAME_INTERVAL_RATIO * median)
            .collect()
    });
    let mean_regular_interval = crate::engine::stats::mean(&regular);
    let span_s = match (times.first(), times.last()) {
        (Some(first), Some(last)) => last - first,
        _ => 0.0,
    };
    TimelineStats {
        median_interval,
        mean_regular_interval,
        dropped_frames,
        same_time_frames,
        span_s,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steady_timeline_has_no_drops_or_duplicates() {
        let times: Vec<f64> = (0..30).map(|i| i as f64 / 30.0).collect();
        let stats = analyse_timeline(&times);
        assert!((stats.median_interval.unwrap() - 1.0 / 30.0).abs() < 1e-12);
        assert_eq!(stats.dropped_frames, 0);
        assert_eq!(stats.same_time_frames, 0);
    }

    #[test]
    fn alternating_phone_intervals_give_the_true_rate() {
        // A 30 fps phone clip's pts in 1/90000 s: 2970, 3060, 2970, 2970, 3060, 2970, …
        let ticks = [
            0, 2970, 6030, 9000, 11970, 15030, 18000, 20970, 24030, 27000,
        ];
        let times: Vec<f64> = ticks.iter().map(|&t| t as f64 / 90_000.0).collect();
        let stats = analyse_timeline(&times);
        let fps = Timeline::Measured(stats.clone()).fps().unwrap();
        assert!((fps - 30.0).abs() < 1e-9, "{fps}");
        assert!((stats.median_interval.unwrap() - 2970.0 / 90_000.0).abs() < 1e-12);
        assert_eq!(stats.dropped_frames, 0);
    }

    #[test]
    fn gaps_count_the_frames_they_hide_and_repeats_count_as_duplicates() {
        // Frames 5 and 6 missing (one gap of 3 intervals), frame 10 missing, one repeated time.
        let mut times: Vec<f64> = (0..20)
            .filter(|i| ![5, 6, 10].contains(i))
            .map(|i| i as f64 * 0.04)
            .collect();
        times.insert(8, times[7]);
        let stats = analyse_timeline(&times);
        assert_eq!(stats.dropped_frames, 3);
        assert_eq!(stats.same_time_frames, 1);
        assert!((stats.median_interval.unwrap() - 0.04).abs() < 1e-12);
        assert!(analyse_timeline(&[0.0]).median_interval.is_none());
    }
}

//! The answer over the whole window asked for, where it held more frames than are measured
//! at once: the speed is measured over the window's first frames (at 240 fps, 64 frames span
//! 0.27 s), then the angle series, which follows that speed through the rest of the clip
//! (skipping frames where the object turns little between them), gives it over the whole
//! window. A slow fan turns only part of a fold in 0.27 s, and a mottled scene behind its
//! blades bends the angles it is seen to turn by a little over so short a span: a 5-blade
//! fan at 81 RPM slowing by 4.9 RPM/s read 0.7 % low over its first 64 frames at 240 fps,
//! and its mean over the first second to 0.01 % from the series.

use super::series::weighted_line;
use super::timeline::WindowCut;
use crate::engine::types::{Measurement, Status, TimeWindow};

/// Only a measured span shorter than this, over which the object turned less than a whole
/// turn, is carried over the window: over a longer one, or whole turns, the frames' own speed
/// is the more precise (a 3-blade fan at 120 RPM, 60 fps, read 0.05 % low over its first
/// 64 frames, 1.05 s, and 0.6 % low from the series over 1.5 s, whose steps between frames
/// alternate with its 20 ms readout; a disc at 600 RPM, 240 fps, 2.7 turns in its 64
/// frames, read exact there and 0.03 % low from the series).
const SHORT_SPAN_S: f64 = 0.6;
/// The series must span this many times the measured window for the speed over it to be
/// worth taking.
const MIN_GAIN: f64 = 1.25;

/// The speed over the window's whole span, replacing the answer when it is `ok`, was measured
/// over a short span, and the series was `followed` to the window's end (with a note saying
/// which speed is given either way).
pub(super) fn over_whole_window(measurement: &mut Measurement, cut: WindowCut, followed: bool) {
    let measured_s = cut.measured.end_s - cut.measured.start_s;
    let turned_deg = measurement.rpm.unwrap_or(0.0) * 6.0 * measured_s;
    let short = measured_s < SHORT_SPAN_S && turned_deg < 360.0;
    let refined = (measurement.status == Status::Ok && followed && short)
        .then(|| SeriesRate::over(&measurement.diagnostics.angle_series, cut.asked))
        .flatten()
        .filter(|r| r.span_s() >= MIN_GAIN * measured_s);
    let notes = &mut measurement.diagnostics.notes;
    let (Some(refined), Some(old_rpm)) = (refined, measurement.rpm) else {
        notes.push(cut.note());
        return;
    };
    let rpm = refined.rate_deg_s.abs() / 6.0;
    notes.push(format!(
        "the window {:.2}–{:.2} s holds more frames than are measured at once: the speed was \
         measured over its first {} frames ({:.2}–{:.2} s, {old_rpm:.2} RPM), and is the angle \
         series' over {:.2}–{:.2} s",
        cut.asked.start_s,
        cut.asked.end_s,
        cut.frames,
        cut.measured.start_s,
        cut.measured.end_s,
        refined.span.start_s,
        refined.span.end_s,
    ));
    // The answer's own rung leads the candidates: it moves with the answer.
    if let Some(first) = measurement.candidates.first_mut() {
        first.rpm += rpm - old_rpm;
    }
    measurement.rpm = Some(rpm);
    measurement.rpm_uncertainty = Some(refined.error_deg_s / 6.0);
    measurement.diagnostics.window = Some(refined.span);
    measurement.diagnostics.angle_fit = Some(refined.line);
}

/// A straight line through the series' points inside a window, each weighted by the time it
/// stands for (see [`time_shares`]).
struct SeriesRate {
    rate_deg_s: f64,
    error_deg_s: f64,
    /// The line: angle at t = 0 (deg), rate (deg/s).
    line: (f64, f64),
    /// From the first point inside the window to the last.
    span: TimeWindow,
}

impl SeriesRate {
    fn over(series: &[(f64, f64)], window: TimeWindow) -> Option<Self> {
        let (times, angles): (Vec<f64>, Vec<f64>) = series
            .iter()
            .copied()
            .filter(|(t, _)| (window.start_s..=window.end_s).contains(t))
            .unzip();
        let (line, error) = weighted_line(&times, &angles, &time_shares(&times))?;
        Some(Self {
            rate_deg_s: line.1,
            error_deg_s: error,
            line,
            span: TimeWindow {
                start_s: *times.first()?,
                end_s: *times.last()?,
            },
        })
    }

    fn span_s(&self) -> f64 {
        self.span.end_s - self.span.start_s
    }
}

/// The span of time each of a series' points stands for: half the gaps on either side (the
/// trapezoid rule). The series holds every frame over the measured span and fewer after it,
/// so equal weights would tilt the line towards the speed there: a slow-motion clip at 240 fps
/// slowing from 70.6 to 58.3 RPM over 1.5 s, its first 0.27 s measured, read 1.2 % fast.
fn time_shares(times: &[f64]) -> Vec<f64> {
    let gap = |i: usize, j: usize| 0.5 * (times[j] - times[i]);
    (0..times.len())
        .map(|i| {
            let before = if i > 0 { gap(i - 1, i) } else { 0.0 };
            let after = if i + 1 < times.len() {
                gap(i, i + 1)
            } else {
                0.0
            };
            before + after
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_line_through_the_points_inside_the_window_only() {
        // 600°/s, then (outside the window) twice as fast.
        let series: Vec<(f64, f64)> = (0..100)
            .map(|i| {
                let t = i as f64 / 60.0;
                (
                    t,
                    if t <= 1.0 {
                        600.0 * t
                    } else {
                        600.0 + 1200.0 * (t - 1.0)
                    },
                )
            })
            .collect();
        let window = TimeWindow {
            start_s: 0.1,
            end_s: 1.0,
        };
        let rate = SeriesRate::over(&series, window).expect("a line");
        assert!((rate.rate_deg_s - 600.0).abs() < 1e-9);
        assert!(rate.error_deg_s < 1e-9);
        assert!((0.1..0.1 + 1.0 / 60.0).contains(&rate.span.start_s));
        assert!((rate.span.end_s - 1.0).abs() < 1e-9);
        assert!(rate.line.0.abs() < 1e-9 && (rate.line.1 - 600.0).abs() < 1e-9);
    }

    #[test]
    fn a_speed_change_over_dense_then_sparse_points_gives_the_mean_speed() {
        // 420°/s slowing by 60°/s², every 1/240 s over the first 0.25 s, then every 1/24 s
        // to 1.5 s: the mean speed over it is the speed halfway, 375°/s (equal weights read
        // 380.7°/s).
        let dense = (0..60).map(|i| i as f64 / 240.0);
        let sparse = (0..=30).map(|i| 0.25 + i as f64 / 24.0);
        let series: Vec<(f64, f64)> = dense
            .chain(sparse)
            .map(|t| (t, 420.0 * t - 30.0 * t * t))
            .collect();
        let window = TimeWindow {
            start_s: 0.0,
            end_s: 1.5,
        };
        let rate = SeriesRate::over(&series, window).expect("a line");
        assert!(
            (rate.rate_deg_s - 375.0).abs() < 0.02,
            "{} deg/s",
            rate.rate_deg_s
        );
    }

    #[test]
    fn each_point_stands_for_half_the_gaps_beside_it() {
        let shares = time_shares(&[0.0, 1.0, 2.0, 4.0]);
        assert_eq!(shares, vec![0.5, 1.0, 1.5, 1.0]);
    }
}

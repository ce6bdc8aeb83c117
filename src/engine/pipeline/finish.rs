//! The measurement completed once the whole clip is read: the angle series carried past the
//! excerpt, the clip's facts and the decoder's notes, and the diagnostics in display pixels.

use std::time::Instant;

use super::continuation::Continuation;
use super::intake::Taken;
use super::series::profile_width_s;
use super::{diagnostics, ms, window_span};
use crate::engine::decode::ClipReading;
use crate::engine::estimate::speed_profile;
use crate::engine::stats::poly_fit;
use crate::engine::types::{Flag, Measurement};

pub(super) fn finish(taken: Taken, reading: ClipReading) -> Measurement {
    let Taken {
        mut measurement,
        continuation,
        repeated,
        series_ms,
        ..
    } = taken;
    if let Some(continuation) = continuation {
        let started = Instant::now();
        let cut = continuation.cut();
        let lost_at_s = extend_series(&mut measurement, continuation);
        if let Some(cut) = cut {
            let followed = lost_at_s.is_none_or(|t| t >= cut.asked.end_s);
            window_span::over_whole_window(&mut measurement, cut, followed);
        }
        let total = series_ms + ms(started);
        measurement.timings_ms.insert("series".into(), total);
    }
    let info = &reading.info;
    if repeated > 0 || info.duplicated_frames > 0 {
        measurement.flags.push(Flag::DuplicatedFrames);
    }
    if info.dropped_frames > 0 {
        measurement.flags.push(Flag::DroppedFrames);
    }
    measurement.flags.sort();
    measurement.flags.dedup();
    measurement.diagnostics = diagnostics::in_display_pixels(&reading, measurement.diagnostics);
    let ClipReading {
        info, mut notes, ..
    } = reading;
    notes.append(&mut measurement.diagnostics.notes);
    measurement.diagnostics.notes = notes;
    measurement.clip = info;
    measurement
}

/// The excerpt's series carried on through the rest of the clip, and the profile and speed
/// change over all of it; returns where the speed could no longer be followed.
fn extend_series(measurement: &mut Measurement, continuation: Continuation) -> Option<f64> {
    let width = profile_width_s(continuation.frame_interval());
    let (points, lost_at_s) = continuation.finish();
    if let Some(t) = lost_at_s {
        measurement.diagnostics.notes.push(format!(
            "the speed could not be followed past {t:.2} s: the speed profile ends there"
        ));
    }
    if points.is_empty() {
        return lost_at_s;
    }
    let series = &mut measurement.diagnostics.angle_series;
    series.extend(points);
    let (times, angles): (Vec<f64>, Vec<f64>) = series.iter().copied().unzip();
    measurement.profile = speed_profile(&times, &angles, width);
    measurement.rpm_change_per_s = rpm_change_per_s(&times, &angles);
    lost_at_s
}

/// The mean speed change over a series, RPM per second (negative: slowing down), from the
/// parabola through its angles.
fn rpm_change_per_s(times: &[f64], angles: &[f64]) -> Option<f64> {
    let weights = vec![1.0; times.len()];
    let (fit, _) = poly_fit(times, angles, &weights, 2)?;
    let (slope, curvature) = (fit.coefficients[1], fit.coefficients[2]);
    let t_mid = times.iter().sum::<f64>() / times.len() as f64;
    let rate_mid = slope + 2.0 * curvature * t_mid;
    Some(2.0 * curvature * rate_mid.signum() / 6.0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn speed_change_of_a_spin_down_is_its_deceleration() {
        // 300 RPM (1800°/s) slowing by 20 RPM per second (120°/s²), turning either way.
        let times: Vec<f64> = (0..300).map(|i| i as f64 / 30.0).collect();
        for sign in [1.0, -1.0] {
            let angles: Vec<f64> = times
                .iter()
                .map(|t| sign * (1800.0 * t - 60.0 * t * t))
                .collect();
            let change = super::rpm_change_per_s(&times, &angles).unwrap();
            assert!((change + 20.0).abs() < 1e-6, "{change}");
        }
    }
}

//! The chosen speed followed over the whole clip: the angle series, the window's fitted line,
//! the speed profile and the speed change.

use super::timeline::Timeline;
use crate::engine::estimate::{
    CorrelationCache, follow, solve_angles, speed_profile, weighted_window_rate,
};
use crate::engine::types::ProfilePoint;

/// What the whole-clip angle series gives.
#[derive(Default)]
pub(super) struct AngleSeries {
    /// (time s, angle deg) at each frame difference.
    pub points: Vec<(f64, f64)>,
    /// The window's fitted line: (angle at t = 0, deg/s).
    pub fit: Option<(f64, f64)>,
    pub profile: Vec<ProfilePoint>,
    /// RPM per second, signed so that negative is slowing down.
    pub rpm_change_per_s: Option<f64>,
}

/// Follows `rate_deg_s` through every frame difference of the clip.
pub(super) fn angle_series(
    cache: &mut CorrelationCache<'_>,
    timeline: &Timeline,
    rate_deg_s: f64,
    fold_deg: f64,
) -> AngleSeries {
    let times = &timeline.diff_times;
    let all = 0..times.len();
    let Some(whole) = follow(cache, times, all.clone(), rate_deg_s, fold_deg) else {
        return AngleSeries::default();
    };
    let angles = solve_angles(&whole.pairs, times, all, &whole.model);
    let window_times = &times[timeline.diff_window.clone()];
    let window_angles = &angles[timeline.diff_window.clone()];
    let fit = fitted_line(window_times, window_angles).map(|(line, _)| line);
    let width = profile_width_s(timeline.frame_interval);
    AngleSeries {
        points: times.iter().copied().zip(angles.iter().copied()).collect(),
        fit,
        profile: speed_profile(times, &angles, width),
        rpm_change_per_s: Some(whole.model.alpha * whole.model.omega.signum() / 6.0),
    }
}

/// The straight line through angles at times, every point alike (the rate by
/// [`crate::engine::estimate::window_rate`], through their mean point): (angle at t = 0 in
/// deg, rate in deg/s), and the rate's standard error.
pub(super) fn fitted_line(times: &[f64], angles: &[f64]) -> Option<((f64, f64), f64)> {
    weighted_line(times, angles, &vec![1.0; times.len()])
}

/// [`fitted_line`] with each point weighted by `weights` (relative), through their weighted
/// mean point.
pub(super) fn weighted_line(
    times: &[f64],
    angles: &[f64],
    weights: &[f64],
) -> Option<((f64, f64), f64)> {
    let (rate, error) = weighted_window_rate(times, angles, weights)?;
    let total: f64 = weights.iter().sum();
    let mean = |values: &[f64]| values.iter().zip(weights).map(|(v, w)| v * w).sum::<f64>() / total;
    let (t_mid, a_mid) = (mean(times), mean(angles));
    Some(((a_mid - rate * t_mid, rate), error))
}

/// The speed profile's window: seven frames, and at least 0.4 s.
pub(super) fn profile_width_s(frame_interval: f64) -> f64 {
    (0.4f64).max(7.0 * frame_interval)
}

/// Linear interpolation in a time series; `None` outside it.
pub(super) fn interpolate(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let after = series.partition_point(|(ts, _)| *ts < t);
    if after == 0 || after >= series.len() {
        return series
            .iter()
            .find(|(ts, _)| (ts - t).abs() < 1e-9)
            .map(|(_, v)| *v);
    }
    let (t0, v0) = series[after - 1];
    let (t1, v1) = series[after];
    Some(v0 + (v1 - v0) * (t - t0) / (t1 - t0).max(1e-12))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_inside_a_series_only() {
        let series = [(0.0, 0.0), (0.5, 90.0), (1.0, 150.0)];
        assert_eq!(interpolate(&series, 0.25), Some(45.0));
        assert_eq!(interpolate(&series, 0.75), Some(120.0));
        assert_eq!(interpolate(&series, 0.0), Some(0.0));
        assert_eq!(interpolate(&series, 1.0), Some(150.0));
        assert_eq!(interpolate(&series, 1.2), None);
        assert_eq!(interpolate(&series, -0.1), None);
    }
}

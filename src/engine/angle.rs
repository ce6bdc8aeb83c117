//! Per-step rotation angles of tracked points about the common centre, measured in the
//! rectified object plane, and the thesis's robust filtering of them (§3.6).

use super::rectify::Rectification;
use super::stats::{median, wrap_deg};

/// Angular velocity of one point at each step, degrees per second (signed).
pub fn step_rates(positions: &[(f64, f64)], times: &[f64], rect: &Rectification) -> Vec<f64> {
    positions
        .windows(2)
        .zip(times.windows(2))
        .filter_map(|(p, t)| {
            let dt = t[1] - t[0];
            if dt <= 0.0 {
                return None;
            }
            let a0 = rect.plane_angle(p[0].0, p[0].1).to_degrees();
            let a1 = rect.plane_angle(p[1].0, p[1].1).to_degrees();
            Some(wrap_deg(a1 - a0) / dt)
        })
        .collect()
}

/// The thesis's estimate from many points' step rates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackRate {
    /// Degrees per second, signed (positive = counter-clockwise in the plane's axes).
    pub rate_deg_s: f64,
    /// Standard error from the spread of the per-point means.
    pub standard_error: f64,
    pub points_used: usize,
}

/// Filters each point's steps (§3.6.1), averages what remains per point, and takes the
/// median over points.
///
/// The thesis dropped steps smaller than ψ·median (stalls of the tracker); steps larger than
/// (2−ψ)·median are dropped too, so the filter does not bias the speed upwards. A point
/// keeps its vote only if most of its steps survive and its median is near the others'.
pub fn robust_rate(per_point_rates: &[Vec<f64>], psi: f64) -> Option<TrackRate> {
    // All points turn the same way: settle the direction first by the median of medians.
    let medians: Vec<f64> = per_point_rates.iter().filter_map(|r| median(r)).collect();
    let overall = median(&medians)?;
    let direction = overall.signum();
    if direction == 0.0 {
        return None;
    }
    // Points that hardly move (the background, the hub) or race ahead of the rest are not
    // on the rotating object (the thesis's noisy points of the second category).
    let typical = overall.abs();
    let mut point_means = Vec::new();
    for rates in per_point_rates {
        let magnitudes: Vec<f64> = rates.iter().map(|r| r * direction).collect();
        let Some(point_median) = median(&magnitudes) else {
            continue;
        };
        if point_median < 0.5 * typical || point_median > 1.5 * typical {
            continue;
        }
        let kept: Vec<f64> = magnitudes
            .iter()
            .copied()
            .filter(|m| *m >= psi * point_median && *m <= (2.0 - psi) * point_median)
            .collect();
        if kept.len() * 2 < magnitudes.len() || kept.is_empty() {
            continue;
        }
        point_means.push(kept.iter().sum::<f64>() / kept.len() as f64);
    }
    let centre = median(&point_means)?;
    let n = point_means.len();
    let spread = super::stats::mad_sigma(&point_means).unwrap_or(0.0);
    // Standard error of a median ≈ 1.2533 σ / √n.
    let standard_error = 1.2533 * spread / (n as f64).sqrt();
    Some(TrackRate {
        rate_deg_s: centre * direction,
        standard_error,
        points_used: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_rates_of_a_point_on_a_tilted_circle() {
        // 10° per 1/30 s on an ellipse with ratio 0.5 (60° view).
        let rect = Rectification {
            cx: 50.0,
            cy: 50.0,
            theta: 0.0,
            ratio: 0.5,
        };
        let times: Vec<f64> = (0..10).map(|i| i as f64 / 30.0).collect();
        let positions: Vec<(f64, f64)> = (0..10)
            .map(|i| {
                let a = (10.0 * i as f64).to_radians();
                rect.to_image(40.0 * a.cos(), 40.0 * a.sin())
            })
            .collect();
        for rate in step_rates(&positions, &times, &rect) {
            assert!((rate - 300.0).abs() < 1e-6, "{rate}");
        }
    }

    #[test]
    fn step_rates_handle_the_wrap_at_180_degrees() {
        let rect = Rectification::circle(0.0, 0.0);
        let a = 175f64.to_radians();
        let b = (-175f64).to_radians();
        let rates = step_rates(
            &[(a.cos(), a.sin()), (b.cos(), b.sin())],
            &[0.0, 0.1],
            &rect,
        );
        assert!((rates[0] - 100.0).abs() < 1e-9);
    }

    #[test]
    fn robust_rate_ignores_stalls_and_stuck_points() {
        let mut points: Vec<Vec<f64>> = (0..9).map(|i| vec![-60.0 - 0.1 * i as f64; 20]).collect();
        // A tracker stall at one step, and a point that barely moves.
        points[0][3] = -2.0;
        points.push(vec![-0.5; 20]);
        let rate = robust_rate(&points, 0.925).unwrap();
        assert!((rate.rate_deg_s + 60.4).abs() < 0.11, "{rate:?}");
        assert_eq!(rate.points_used, 9);
    }
}

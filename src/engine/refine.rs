//! Refines the rotation centre and the ellipse shape from the clip's flicker picture.
//!
//! Over whole turns, each pixel's temporal spread depends only on its radius in the object's
//! plane: the spread picture is a set of concentric ellipses about the axis, whatever the
//! object's texture, speed or symmetry, and the static background (which does not flicker)
//! drops out. The geometry that makes this picture most concentric (the largest share of
//! its variance explained by a radial profile) is the object's. This needs no frame-to-frame matching, so it also works far beyond the speeds
//! where points can be tracked, and it is not fooled by a thick object's silhouette.

use super::image::{Frame, Plane};
use super::locate::temporal_spread;
use super::rectify::PlaneMap;
use super::types::EllipseParams;

/// The temporal spread of the frames covering a whole number of turns (all frames once
/// there are enough turns that the remainder does not matter). `None` below one turn.
fn spread_over_turns(frames: &[Frame], rate_deg_s: f64) -> Option<Plane> {
    let first = frames.first()?.t_s;
    let last = frames.last()?.t_s;
    let turn_s = 360.0 / rate_deg_s.abs().max(1e-9);
    let turns = (last - first) / turn_s;
    if turns < 0.95 {
        return None;
    }
    let end_time = if turns >= 3.0 {
        last
    } else {
        first + turns.floor() * turn_s
    };
    let used: Vec<Frame> = frames
        .iter()
        .filter(|f| f.t_s <= end_time + 1e-9)
        .cloned()
        .collect();
    Some(temporal_spread(&used, used.len()))
}

/// How finely concentricity is judged.
#[derive(Clone, Copy)]
struct Resolution {
    rings: usize,
    angles: usize,
}

const COARSE: Resolution = Resolution {
    rings: 12,
    angles: 96,
};
const FINE: Resolution = Resolution {
    rings: 32,
    angles: 256,
};

/// Share of the spread picture's variance inside the ellipse that its per-ring means explain
/// (1 = perfectly concentric). Rings are weighted by radius, like area.
fn concentricity(spread: &Plane, map: &PlaneMap, radius_px: f64, resolution: Resolution) -> f64 {
    let (mut explained, mut total) = (0.0f64, 0.0f64);
    {
        let plane = spread;
        let mut ring_stats = Vec::with_capacity(resolution.rings);
        let (mut sum, mut count) = (0.0f64, 0.0f64);
        for ring in 0..resolution.rings {
            let radius = radius_px * (0.08 + 0.87 * (ring as f64 + 0.5) / resolution.rings as f64);
            let mut values = Vec::with_capacity(resolution.angles);
            for j in 0..resolution.angles {
                let phi = std::f64::consts::TAU * j as f64 / resolution.angles as f64;
                let (x, y) = map.to_image(radius * phi.cos(), radius * phi.sin());
                if let Some(v) = plane.sample(x, y) {
                    values.push(v as f64);
                }
            }
            // A ring mostly outside the picture says nothing about this geometry.
            if values.len() * 4 < resolution.angles * 3 {
                return 0.0;
            }
            let weight = radius / values.len() as f64;
            let ring_mean = values.iter().sum::<f64>() / values.len() as f64;
            let ring_sq: f64 = values.iter().map(|v| v * v).sum();
            sum += weight * values.iter().sum::<f64>();
            count += weight * values.len() as f64;
            ring_stats.push((weight, values.len() as f64, ring_mean, ring_sq));
        }
        let grand = sum / count.max(1e-12);
        for (weight, n, ring_mean, ring_sq) in ring_stats {
            explained += weight * n * (ring_mean - grand).powi(2);
            total += weight * (ring_sq - 2.0 * grand * ring_mean * n + grand * grand * n);
        }
    }
    if total <= 1e-9 {
        0.0
    } else {
        explained / total
    }
}

/// The image of the rotation axis that makes the flicker picture most concentric under the
/// perspective map of `ellipse` (the object's outline, an imaged circle), or `None` when the
/// frames cover less than a turn.
pub fn refine_axis(
    frames: &[Frame],
    ellipse: &EllipseParams,
    rate_deg_s: f64,
) -> Option<(f64, f64)> {
    let spread = spread_over_turns(frames, rate_deg_s)?;
    let score = |axis: (f64, f64), resolution: Resolution| {
        PlaneMap::from_ellipse_and_axis(ellipse, axis)
            .map(|map| concentricity(&spread, &map, map.plane_radius(ellipse), resolution))
            .unwrap_or(0.0)
    };
    // A wide, coarse search: under perspective and for a thick object the axis can image a
    // good fraction of the radius away from the outline's centre.
    let step = 0.03 * ellipse.a;
    let cells = 10;
    let mut best_axis = (ellipse.cx, ellipse.cy);
    let mut best = score(best_axis, COARSE);
    for iy in -cells..=cells {
        for ix in -cells..=cells {
            let axis = (ellipse.cx + ix as f64 * step, ellipse.cy + iy as f64 * step);
            let value = score(axis, COARSE);
            if value > best {
                best = value;
                best_axis = axis;
            }
        }
    }
    // Then polish.
    let mut best = score(best_axis, FINE);
    let mut step = step / 2.0;
    while step > 0.05 {
        let mut improved = false;
        for (dx, dy) in [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)] {
            let axis = (best_axis.0 + dx, best_axis.1 + dy);
            let value = score(axis, FINE);
            if value > best + 1e-7 {
                best = value;
                best_axis = axis;
                improved = true;
                break;
            }
        }
        if !improved {
            step /= 2.0;
        }
    }
    Some(best_axis)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::rectify::Rectification;

    /// A textured disc on a tilted plane (ratio 0.7, major axis at 0.4 rad) turned by `angle`.
    fn frame(angle_deg: f64, rect: &Rectification) -> Frame {
        let a = angle_deg.to_radians();
        let gray = Plane::from_fn(200, 200, |x, y| {
            let (u, v) = rect.to_plane(x as f64, y as f64);
            let r = u.hypot(v);
            if r > 70.0 {
                return 60.0 + 20.0 * ((x as f64) * 0.3).sin() as f32;
            }
            let phi = v.atan2(u) - a;
            (128.0
                + 40.0 * (3.0 * phi + r * 0.1).sin()
                + 30.0 * (phi + 0.5).cos() * (r * 0.05).cos()) as f32
        });
        Frame {
            t_s: angle_deg / 600.0,
            chroma: [Plane::new(200, 200), Plane::new(200, 200)],
            gray,
        }
    }

    #[test]
    fn finds_the_axis_of_an_affine_view() {
        let truth = Rectification {
            cx: 101.3,
            cy: 97.8,
            theta: 0.4,
            ratio: 0.7,
        };
        // 20° per frame for 1.5 turns.
        let frames: Vec<Frame> = (0..28).map(|i| frame(20.0 * i as f64, &truth)).collect();
        let outline = EllipseParams {
            cx: 101.3,
            cy: 97.8,
            a: 70.0,
            b: 49.0,
            theta: 0.4,
        };
        let axis = refine_axis(&frames, &outline, 600.0).unwrap();
        assert!(
            (axis.0 - 101.3).abs() < 0.5 && (axis.1 - 97.8).abs() < 0.5,
            "{axis:?}"
        );
    }

    #[test]
    fn needs_a_whole_turn() {
        let truth = Rectification::circle(100.0, 100.0);
        let frames: Vec<Frame> = (0..10).map(|i| frame(10.0 * i as f64, &truth)).collect();
        let outline = EllipseParams {
            cx: 100.0,
            cy: 100.0,
            a: 70.0,
            b: 70.0,
            theta: 0.0,
        };
        assert_eq!(refine_axis(&frames, &outline, 600.0), None);
    }
}

/// The outline and the image of the rotation axis that make frames a good part of a turn
/// apart agree best (their difference pictures, so nothing static takes part): the axis on a
/// grid inside the outline, then axis and outline shape polished together under the
/// perspective map. Slower than [`refine_axis`] but judged by the very thing the measurement
/// relies on; `None` when the clip turns too little between frames.
pub fn geometry_by_agreement(
    frames: &[Frame],
    outline: &EllipseParams,
    rate_deg_s: f64,
) -> Option<(EllipseParams, (f64, f64))> {
    use super::polar::{PolarCorrelator, PolarGrid, frame_differences, peaks};
    if frames.len() < 8 {
        return None;
    }
    let dt = (frames[frames.len() - 1].t_s - frames[0].t_s) / (frames.len() - 1) as f64;
    let step = (rate_deg_s * dt).abs();
    if step < 1.0 {
        return None;
    }
    // Pairs about a third of a turn apart (at least a frame, at most half the frames).
    let lag = ((120.0 / step).round() as usize).clamp(1, frames.len() / 2);
    let starts: Vec<usize> = (0..frames.len() - lag - 1)
        .step_by(((frames.len() - lag) / 8).max(1))
        .take(8)
        .collect();
    // Parameters: axis x, axis y, ln(b/a), orientation.
    let shape = |p: &[f64; 4]| EllipseParams {
        b: outline.a * p[2].exp().min(1.0),
        theta: p[3],
        ..*outline
    };
    let score = |p: &[f64; 4]| -> f64 {
        let ellipse = shape(p);
        let Some(map) = PlaneMap::from_ellipse_and_axis(&ellipse, (p[0], p[1])) else {
            return 0.0;
        };
        let correlator = PolarCorrelator::new(PolarGrid {
            map,
            radius_px: map.plane_radius(&ellipse),
            ring: (0.3, 0.95),
            rings: 12,
            angles: 256,
        });
        let mut total = 0.0;
        for &s in &starts {
            let spectra: Vec<_> = [s, s + 1, s + lag, s + lag + 1]
                .iter()
                .map(|&i| correlator.spectra(&frames[i]))
                .collect();
            let differences = frame_differences(&spectra);
            let correlation = correlator.correlate(&differences[0], &differences[2]);
            total += peaks(&correlation, 1, 1.0)
                .first()
                .map(|p| p.score)
                .unwrap_or(0.0);
        }
        total / starts.len().max(1) as f64
    };
    let grid_step = 0.05 * outline.a;
    let start = [
        outline.cx,
        outline.cy,
        (outline.b / outline.a).ln(),
        outline.theta,
    ];
    let mut point = start;
    let mut best = score(&point);
    for iy in -5..=5 {
        for ix in -5..=5 {
            let trial = [
                outline.cx + ix as f64 * grid_step,
                outline.cy + iy as f64 * grid_step,
                start[2],
                start[3],
            ];
            let value = score(&trial);
            if value > best {
                best = value;
                point = trial;
            }
        }
    }
    let mut steps = [grid_step / 2.0, grid_step / 2.0, 0.04, 0.05];
    let final_steps = [0.2, 0.2, 0.004, 0.005];
    for _ in 0..60 {
        let mut improved = false;
        for axis in 0..4 {
            for direction in [1.0, -1.0] {
                let mut trial = point;
                trial[axis] += direction * steps[axis];
                let value = score(&trial);
                if value > best + 1e-6 {
                    best = value;
                    point = trial;
                    improved = true;
                    break;
                }
            }
        }
        if !improved {
            if steps.iter().zip(&final_steps).all(|(s, f)| s <= f) {
                break;
            }
            for (s, f) in steps.iter_mut().zip(&final_steps) {
                *s = (*s * 0.5).max(*f * 0.5);
            }
        }
    }
    Some((shape(&point), (point[0], point[1])))
}

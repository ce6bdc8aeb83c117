//! Finds where the rotation axis images. Under perspective, and for a thick object, it is not
//! the centre of the swept outline; rings about the wrong point do not enclose the axis and
//! under-report the rotation. Two searches propose axis points, and the pipeline keeps the
//! one whose polar measurement agrees best:
//!
//! - [`refine_axis`]: over whole turns each pixel's temporal spread depends only on its radius
//!   in the object's plane, so the spread picture is concentric about the axis whatever the
//!   texture, speed or symmetry, and the static background (which does not flicker) drops
//!   out. Cheap, but a thick object's sides can fool it.
//! - [`geometry_by_agreement`]: how well frames a good part of a turn apart agree once
//!   rectified — judged by the very thing the measurement relies on.

use super::image::{Frame, Plane};
use super::locate::temporal_spread;
use super::polar::{RowShear, directions};
use super::rectify::PlaneMap;
use super::types::EllipseParams;

/// Difference-picture pairs that judge a geometry in [`geometry_by_agreement`].
const AGREEMENT_PAIRS: usize = 8;
/// Grid points [`geometry_by_agreement`] climbs from.
const AGREEMENT_SEEDS: usize = 2;
/// Sampling of the agreement grid, and of the climb.
const AGREEMENT_GRID: Resolution = Resolution {
    rings: 8,
    angles: 128,
};
const AGREEMENT_FINE: Resolution = Resolution {
    rings: 12,
    angles: 128,
};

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
    // Frames are in time order: the whole turns are a prefix.
    let used = frames.partition_point(|f| f.t_s <= end_time + 1e-9);
    Some(temporal_spread(&frames[..used], used))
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
/// (1 = perfectly concentric). Rings are weighted by radius, like area. `directions` are the
/// (sin, cos) of the angles sampled around each ring.
fn concentricity(
    spread: &Plane,
    map: &PlaneMap,
    radius_px: f64,
    rings: usize,
    directions: &[(f64, f64)],
) -> f64 {
    let mut ring_stats = Vec::with_capacity(rings);
    let (mut sum, mut count) = (0.0f64, 0.0f64);
    for ring in 0..rings {
        let radius = radius_px * (0.08 + 0.87 * (ring as f64 + 0.5) / rings as f64);
        let mut values = Vec::with_capacity(directions.len());
        for &(sin, cos) in directions {
            let (x, y) = map.to_image(radius * cos, radius * sin);
            if let Some(v) = spread.sample(x, y) {
                values.push(v as f64);
            }
        }
        // A ring mostly outside the picture says nothing about this geometry.
        if values.len() * 4 < directions.len() * 3 {
            return 0.0;
        }
        let weight = radius / values.len() as f64;
        let ring_sum: f64 = values.iter().sum();
        let ring_mean = ring_sum / values.len() as f64;
        let ring_sq: f64 = values.iter().map(|v| v * v).sum();
        sum += weight * ring_sum;
        count += weight * values.len() as f64;
        ring_stats.push((weight, values.len() as f64, ring_mean, ring_sq));
    }
    let grand = sum / count.max(1e-12);
    let (mut explained, mut total) = (0.0f64, 0.0f64);
    for (weight, n, ring_mean, ring_sq) in ring_stats {
        explained += weight * n * (ring_mean - grand).powi(2);
        total += weight * (ring_sq - 2.0 * grand * ring_mean * n + grand * grand * n);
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
    let (coarse, fine) = (directions(COARSE.angles), directions(FINE.angles));
    let score = |axis: (f64, f64), rings: usize, directions: &[(f64, f64)]| {
        PlaneMap::from_ellipse_and_axis(ellipse, axis)
            .map(|map| concentricity(&spread, &map, map.plane_radius(ellipse), rings, directions))
            .unwrap_or(0.0)
    };
    // A wide, coarse search: under perspective and for a thick object the axis can image a
    // good fraction of the radius away from the outline's centre.
    Some(search_axis(
        (ellipse.cx, ellipse.cy),
        0.03 * ellipse.a,
        10,
        0.05,
        1,
        |axis| score(axis, COARSE.rings, &coarse),
        |axis| score(axis, FINE.rings, &fine),
    ))
}

/// The image of the rotation axis that makes frames a good part of a turn apart agree best
/// (their difference pictures, so nothing static takes part) under the perspective map of the
/// outline: on a grid inside the outline, then polished. Returns the outline (unchanged) with
/// it. Slower than [`refine_axis`] but judged by the very thing the measurement relies on; `None` when the clip turns too little between frames.
///
/// `shear`: a rolling shutter's shear to undo (see [`RowShear`]).
pub fn geometry_by_agreement(
    frames: &[Frame],
    outline: &EllipseParams,
    rate_deg_s: f64,
    shear: Option<RowShear>,
) -> Option<(EllipseParams, (f64, f64))> {
    use super::polar::{PolarCorrelator, PolarGrid, peaks};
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
    // Each pair is two difference pictures (a frame minus the one before), made once: they
    // are the same whatever the geometry tried.
    let pairs: Vec<(Frame, Frame)> = (0..frames.len() - lag - 1)
        .step_by(((frames.len() - lag) / AGREEMENT_PAIRS).max(1))
        .take(AGREEMENT_PAIRS)
        .map(|s| {
            (
                frames[s + 1].minus(&frames[s]),
                frames[s + lag + 1].minus(&frames[s + lag]),
            )
        })
        .collect();
    // The outline's shape stays as measured: polishing it too lets a symmetric object's
    // look-alike rotations agree better than the true one.
    let score = |axis: (f64, f64), detail: Resolution, pairs: &[&(Frame, Frame)]| -> f64 {
        let Some(map) = PlaneMap::from_ellipse_and_axis(outline, axis) else {
            return 0.0;
        };
        let correlator = PolarCorrelator::new(PolarGrid {
            map,
            radius_px: map.plane_radius(outline),
            ring: (0.3, 0.95),
            rings: detail.rings,
            angles: detail.angles,
            shear,
        });
        let total: f64 = pairs
            .iter()
            .map(|(earlier, later)| {
                let correlation =
                    correlator.correlate(&correlator.spectra(earlier), &correlator.spectra(later));
                peaks(&correlation, 1, 1.0)
                    .first()
                    .map(|p| p.score)
                    .unwrap_or(0.0)
            })
            .sum();
        total / pairs.len().max(1) as f64
    };
    // The grid is judged on half the pairs at a coarser sampling (enough to find the hills),
    // the best few are climbed with everything.
    let grid_pairs: Vec<&(Frame, Frame)> = pairs.iter().step_by(2).collect();
    let all_pairs: Vec<&(Frame, Frame)> = pairs.iter().collect();
    let axis = search_axis(
        (outline.cx, outline.cy),
        0.05 * outline.a,
        5,
        0.3,
        AGREEMENT_SEEDS,
        |axis| score(axis, AGREEMENT_GRID, &grid_pairs),
        |axis| score(axis, AGREEMENT_FINE, &all_pairs),
    );
    Some((*outline, axis))
}

/// Grid search (`cells` each way at `grid_step`) around `centre` with `coarse`, then a
/// halving pattern search with `fine` down to `min_step` pixels from each of the `seeds` best
/// grid points; the best climb wins.
fn search_axis(
    centre: (f64, f64),
    grid_step: f64,
    cells: i32,
    min_step: f64,
    seeds: usize,
    coarse: impl Fn((f64, f64)) -> f64 + Sync,
    fine: impl Fn((f64, f64)) -> f64 + Sync,
) -> (f64, f64) {
    let points: Vec<(f64, f64)> = (-cells..=cells)
        .flat_map(|iy| {
            (-cells..=cells).map(move |ix| {
                (
                    centre.0 + ix as f64 * grid_step,
                    centre.1 + iy as f64 * grid_step,
                )
            })
        })
        .collect();
    // Grid points and climbs are independent: spread them over the cores.
    let mut grid = super::parallel::map(&points, |&axis| (axis, coarse(axis)));
    grid.sort_by(|a, b| b.1.total_cmp(&a.1));
    let climb = |start: (f64, f64)| {
        let mut best_axis = start;
        let mut best = fine(best_axis);
        let mut step = grid_step / 2.0;
        // The move that led here: its reverse is the point just left, worse by the margin.
        let mut moved: Option<(f64, f64)> = None;
        while step > min_step {
            let improved = [(step, 0.0), (-step, 0.0), (0.0, step), (0.0, -step)]
                .into_iter()
                .filter(|&(dx, dy)| moved != Some((-dx, -dy)))
                .find_map(|(dx, dy)| {
                    let axis = (best_axis.0 + dx, best_axis.1 + dy);
                    let value = fine(axis);
                    (value > best + 1e-7).then_some((axis, value, (dx, dy)))
                });
            match improved {
                Some((axis, value, direction)) => {
                    best_axis = axis;
                    best = value;
                    moved = Some(direction);
                }
                None => {
                    step /= 2.0;
                    moved = None;
                }
            }
        }
        (best_axis, best)
    };
    let starts: Vec<(f64, f64)> = grid.iter().take(seeds.max(1)).map(|g| g.0).collect();
    super::parallel::map(&starts, |&start| climb(start))
        .into_iter()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(axis, _)| axis)
        .unwrap_or(centre)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::image::Colour;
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
            colour: Colour::Opponent([Plane::new(200, 200), Plane::new(200, 200)]),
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

    use crate::synth::{SynthSpec, render_frame};

    /// A rendered synthetic frame as the pipeline sees it (luma and opponent colours).
    fn rendered(spec: &SynthSpec, index: usize) -> Frame {
        let (t_s, rgb) = render_frame(spec, index);
        let (w, h) = (spec.width as usize, spec.height as usize);
        let channel = |f: &dyn Fn(f32, f32, f32) -> f32| {
            Plane::from_fn(w, h, |x, y| {
                let i = 3 * (y * w + x);
                f(rgb[i] as f32, rgb[i + 1] as f32, rgb[i + 2] as f32)
            })
        };
        let luma = |r: f32, g: f32, b: f32| 0.299 * r + 0.587 * g + 0.114 * b;
        Frame {
            t_s,
            gray: channel(&luma),
            colour: Colour::Opponent([
                channel(&|r, g, b| b - luma(r, g, b)),
                channel(&|r, g, b| r - luma(r, g, b)),
            ]),
        }
    }

    fn tilted(rpm: f64) -> SynthSpec {
        SynthSpec {
            width: 320,
            height: 320,
            frames: 30,
            rpm,
            view_tilt_deg: 40.0,
            tilt_axis_deg: 25.0,
            ..SynthSpec::default()
        }
    }

    #[test]
    fn finds_the_axis_from_a_displaced_guess() {
        // 85 RPM at 30 fps: 17° per frame, judging pairs 7 frames (119°) apart.
        let spec = tilted(85.0);
        let frames: Vec<Frame> = (0..spec.frames).map(|i| rendered(&spec, i)).collect();
        let truth = spec.ground_truth();
        let guess = EllipseParams {
            cx: truth.centre_px.0 + 6.0,
            cy: truth.centre_px.1 - 4.0,
            a: truth.semi_major_px,
            b: truth.semi_minor_px,
            theta: truth.major_axis_rad,
        };
        let (outline, axis) = geometry_by_agreement(&frames, &guess, 6.0 * 85.0, None).unwrap();
        assert!(
            (axis.0 - truth.centre_px.0).abs() < 1.0 && (axis.1 - truth.centre_px.1).abs() < 1.0,
            "{axis:?} vs {:?}",
            truth.centre_px
        );
        assert!((outline.b - guess.b).abs() < 1e-9 && (outline.theta - guess.theta).abs() < 1e-9);
    }

    #[test]
    fn needs_the_object_to_turn_between_frames() {
        let spec = tilted(0.0);
        let frames: Vec<Frame> = (0..spec.frames).map(|i| rendered(&spec, i)).collect();
        let truth = spec.ground_truth();
        let guess = EllipseParams {
            cx: truth.centre_px.0,
            cy: truth.centre_px.1,
            a: truth.semi_major_px,
            b: truth.semi_minor_px,
            theta: truth.major_axis_rad,
        };
        assert!(geometry_by_agreement(&frames, &guess, 0.0, None).is_none());
    }
}

//! Refines the object's geometry — its outline (an imaged circle) and where its rotation
//! axis images — by how well frames a good part of a turn apart agree once rectified.
//!
//! Under perspective, and for a thick object, the axis does not image at the centre of the
//! swept outline; rings about the wrong point do not enclose the axis and under-report the
//! rotation. The measurement itself says which geometry is right: about the true axis the
//! whole pattern turns as one and the correlation between frames is highest.

use super::image::Frame;
use super::rectify::PlaneMap;
use super::types::EllipseParams;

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
        .step_by(((frames.len() - lag) / 6).max(1))
        .take(6)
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
            rings: 10,
            angles: 128,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::image::Plane;
    use crate::synth::{SynthSpec, render_frame};

    /// A rendered synthetic frame as the pipeline sees it (luma and opponent colours).
    fn frame(spec: &SynthSpec, index: usize) -> Frame {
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
            chroma: [
                channel(&|r, g, b| b - luma(r, g, b)),
                channel(&|r, g, b| r - luma(r, g, b)),
            ],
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
    fn finds_the_axis_and_shape_from_a_displaced_guess() {
        // 85 RPM at 30 fps: 17° per frame, judging pairs 7 frames (119°) apart.
        let spec = tilted(85.0);
        let frames: Vec<Frame> = (0..spec.frames).map(|i| frame(&spec, i)).collect();
        let truth = spec.ground_truth();
        let guess = EllipseParams {
            cx: truth.centre_px.0 + 6.0,
            cy: truth.centre_px.1 - 4.0,
            a: truth.semi_major_px,
            b: truth.semi_minor_px * 1.06,
            theta: truth.major_axis_rad + 0.1,
        };
        let (outline, axis) = geometry_by_agreement(&frames, &guess, 6.0 * 85.0).unwrap();
        assert!(
            (axis.0 - truth.centre_px.0).abs() < 1.0 && (axis.1 - truth.centre_px.1).abs() < 1.0,
            "{axis:?} vs {:?}",
            truth.centre_px
        );
        let ratio = truth.semi_minor_px / truth.semi_major_px;
        assert!((outline.b / outline.a - ratio).abs() < 0.03, "{outline:?}");
    }

    #[test]
    fn needs_the_object_to_turn_between_frames() {
        let spec = tilted(0.0);
        let frames: Vec<Frame> = (0..spec.frames).map(|i| frame(&spec, i)).collect();
        let truth = spec.ground_truth();
        let guess = EllipseParams {
            cx: truth.centre_px.0,
            cy: truth.centre_px.1,
            a: truth.semi_major_px,
            b: truth.semi_minor_px,
            theta: truth.major_axis_rad,
        };
        assert!(geometry_by_agreement(&frames, &guess, 0.0).is_none());
    }
}

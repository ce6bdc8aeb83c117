//! Whether a bladed rotor is a veil: blurred so far past its fold that no angle of it ever
//! shows the scene behind uncovered.
//!
//! At each angle of the ring, the fraction of the shutter time a blade covers it, α, turns
//! with the rotor. Sharp blades (opaque or translucent alike) cover an angle fully or not at
//! all: α is 0 or some opacity τ, so its range, τ, is at least its mean, τ·duty. A blurred
//! blade spreads its cover along its circle; once the blur and the blade together reach past
//! the next blade, every angle is partly covered all the time and α's range falls below its
//! mean: a washed-out veil, with the scene seen through it everywhere. A slow fan never looks
//! like that, a fan turning many folds a frame always does, and the frames' slow apparent
//! turn cannot tell the two apart.
//!
//! Both are read in luma. What turns with the rotor, read on the frames turned back by the
//! apparent motion and averaged (the scene behind stays put, so it averages away), spans
//! `(B − s̄)·(α_max − α_min)` for blades of luma `B` over a scene of mean `s̄`; the rotor's
//! mean over the frames lies `(B − s̄)·mean α` from the scene around it. Their ratio, the
//! veil depth, is at least 1 for sharp blades and falls below it only for a veil.

use std::f64::consts::PI;

use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner};

use super::blur::{ANGLES, MIN_RINGS, RingPower};
use super::estimate::RateModel;
use super::image::Frame;
use super::polar::ring_fraction;
use super::rectify::PlaneMap;
use super::stats::{median, quantile};

/// The turning picture's span is read between these quantiles of its values: its extremes
/// less the noise the averaged frames leave.
const SPAN_QUANTILES: (f64, f64) = (0.02, 0.98);
/// The scene around the rotor is read between these fractions of its radius: clear of its
/// rim, near enough to share the scene behind it.
const AROUND_SPAN: (f64, f64) = (1.15, 1.5);
const AROUND_RINGS: usize = 4;
const AROUND_ANGLES: usize = 256;
const AROUND_FRAMES: usize = 4;
/// Below this luma difference between the rotor's mean and its surroundings the depth is
/// a ratio of noise.
const MIN_LEVEL_DIFFERENCE: f64 = 2.0;

/// The veil depth of the rotor the `rings` sample (see the module's documentation), turned
/// by `apparent`, against the mean luma `around` it; `None` when the frames cannot tell: too
/// few rings, too small a difference of levels, or an apparent turn over the sampled frames
/// of less than a fold (`fold_deg`), which would leave some angles never covered.
pub fn veil_depth(
    rings: &[RingPower],
    around: f64,
    apparent: &RateModel,
    fold_deg: f64,
) -> Option<f64> {
    let times: Vec<f64> = rings.first()?.changes.iter().map(|c| c.0).collect();
    let (first, last) = (times.first()?, times.last()?);
    if apparent.rotation_between(*first, *last).abs() < fold_deg || rings.len() < MIN_RINGS {
        return None;
    }
    let inverse = FftPlanner::new().plan_fft_inverse(ANGLES);
    let spans: Vec<f64> = rings
        .iter()
        .filter_map(|ring| {
            let profile = turning_profile(ring, apparent, inverse.as_ref());
            Some(quantile(&profile, SPAN_QUANTILES.1)? - quantile(&profile, SPAN_QUANTILES.0)?)
        })
        .collect();
    let level = rings.iter().map(|r| r.level).sum::<f64>() / rings.len() as f64;
    let difference = (level - around).abs();
    tracing::debug!(?spans, level, around, "veil");
    if difference < MIN_LEVEL_DIFFERENCE {
        return None;
    }
    Some(median(&spans)? / difference)
}

/// `ring`'s values turned back by `apparent` and averaged over its frames, less their mean.
fn turning_profile(ring: &RingPower, apparent: &RateModel, inverse: &dyn Fft<f64>) -> Vec<f64> {
    let half = ANGLES / 2;
    let mut spectrum = vec![Complex64::new(0.0, 0.0); ANGLES];
    let count = ring.changes.len().max(1) as f64;
    for (t_s, change) in &ring.changes {
        // A picture turned by φ has its harmonic m's phase moved by −m·φ.
        let turn = apparent.rotation_between(apparent.t_ref, *t_s).to_radians();
        for (m, c) in change.iter().enumerate().skip(1) {
            spectrum[m] += c * Complex64::from_polar(1.0 / count, m as f64 * turn);
        }
    }
    for m in 1..half {
        spectrum[ANGLES - m] = spectrum[m].conj();
    }
    spectrum[half].im = 0.0;
    inverse.process(&mut spectrum);
    spectrum.iter().map(|c| c.re).collect()
}

/// The mean luma of the scene around the rotor `map` places (`radius_px` in plane pixels),
/// over a few of the `frames`; `None` when too little of it is on the picture.
pub fn level_around(frames: &[Frame], map: &PlaneMap, radius_px: f64) -> Option<f64> {
    let step = frames.len().div_ceil(AROUND_FRAMES).max(1);
    let (mut sum, mut count, mut tried) = (0.0, 0usize, 0usize);
    for frame in frames.iter().step_by(step) {
        for ring in 0..AROUND_RINGS {
            let radius = ring_fraction(AROUND_SPAN, ring, AROUND_RINGS) * radius_px;
            for j in 0..AROUND_ANGLES {
                let angle = 2.0 * PI * j as f64 / AROUND_ANGLES as f64;
                let (x, y) = map.to_image(radius * angle.cos(), radius * angle.sin());
                tried += 1;
                if let Some(v) = frame.gray.sample(x, y) {
                    sum += f64::from(v);
                    count += 1;
                }
            }
        }
    }
    (2 * count >= tried && count > 0).then(|| sum / count as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::blur::ring_power;
    use crate::engine::blur::tests::{frames, true_map};
    use crate::synth::{BladeWidth, Pattern, SynthSpec};

    /// A 3-blade fan (blades 30° wide, a 120° fold) over a busy scene, 30 fps, read on the
    /// turn its frames show: `apparent_rpm`, its true speed less whole folds per frame.
    fn depth(rpm: f64, apparent_rpm: f64, exposure_frac: f64, translucent: bool) -> f64 {
        let spec = SynthSpec {
            rpm,
            fps: 30.0,
            exposure_frac,
            frames: 24,
            background_cell_frac: 0.05,
            pattern: Pattern::Fan {
                blades: 3,
                seed: 5,
                blade_width: BladeWidth::Normal,
                translucent,
                marked: false,
            },
            ..SynthSpec::default()
        };
        let frames = frames(&spec);
        let map = true_map(&spec);
        let rings = ring_power(&frames, &map, spec.radius_px());
        let around = level_around(&frames, &map, spec.radius_px()).expect("the scene around");
        let apparent = RateModel {
            t_ref: 0.0,
            omega: 6.0 * apparent_rpm,
            alpha: 0.0,
            omega_error: 0.0,
        };
        veil_depth(&rings, around, &apparent, 120.0).expect("a depth")
    }

    #[test]
    fn sharp_blades_opaque_or_translucent_leave_a_depth_of_one_or_more() {
        // 150 RPM: 30° a frame; sharp, then smeared over the whole frame interval.
        for (exposure, translucent) in [(0.0, false), (0.0, true), (1.0, false)] {
            let d = depth(150.0, 150.0, exposure, translucent);
            assert!(
                d >= 1.0,
                "exposure {exposure}, translucent {translucent}: {d}"
            );
        }
    }

    #[test]
    fn a_fan_blurred_past_its_fold_is_a_veil() {
        // 2000 RPM: 400° a frame, shown as 40° (200 RPM); the shutter open for the whole
        // interval spreads each blade over 400°, so every angle is covered 90°–120° of it:
        // a cover between 0.225 and 0.3, a depth of 0.3.
        let d = depth(2000.0, 200.0, 1.0, false);
        assert!((0.15..0.5).contains(&d), "{d}");
    }

    #[test]
    fn an_apparent_turn_of_less_than_a_fold_cannot_tell() {
        let spec = SynthSpec {
            frames: 6,
            ..SynthSpec::default()
        };
        let frames = frames(&spec);
        let rings = ring_power(&frames, &true_map(&spec), spec.radius_px());
        let slow = RateModel {
            t_ref: 0.0,
            omega: 60.0,
            alpha: 0.0,
            omega_error: 0.0,
        };
        assert_eq!(veil_depth(&rings, 0.0, &slow, 120.0), None);
    }
}

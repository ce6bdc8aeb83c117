//! The least motion blur an object's edges show: a lower bound on how far it turns in a frame
//! interval, read without the exposure time.
//!
//! While the shutter is open a sharp edge is smeared along its circle into a ramp `b` wide, so
//! on each ring the angular derivative of an edge is a box `b` wide instead of a spike, and
//! the derivative's autocorrelation has a central peak that falls linearly to zero at `b`. An
//! object made of separate edges (blades, arms, sectors `w` wide) shows `min(w, b)` there: a
//! blade narrower than the blur is smeared into a ramp as wide as itself. Either way the
//! reading never exceeds the blur, and the blur never exceeds the turn in a frame interval
//! (the shutter cannot stay open longer), so no speed turning less than it per frame made the
//! picture. That rules out the slow aliases of a blurred fan the frame rate all but freezes,
//! where the blur's own length cannot be read apart from the blades' width (see
//! [`super::blur`]).
//!
//! Texture does not give this bound, and does not fake it: its derivative stays sharp under a
//! blur (a box-blurred texture's derivative is the difference of two sharp copies), so it
//! adds a narrow spike to the central peak and only lowers the reading. Optics and the
//! resampling soften a few pixels, an angle that grows towards the centre: each ring's own
//! floor for a sharp edge is taken off its reading.
//!
//! Only what changes from frame to frame is read (each ring less its mean over the frames):
//! the sharp background, housing or grille seen through and in front of an open rotor would
//! add their own narrow spike, and where a long blur thins the blades to a faint smear they
//! outweigh it (a 3-blade fan at 620 RPM, 30 fps, half-open shutter read 2.6° with them and
//! reads 14° without). For a slow object what is left is its edges' change between frames, a
//! difference of slightly turned copies whose peak is narrower: its reading falls, it does
//! not grow.

use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner};

use super::blur::{
    ANGLES, MIN_RINGS, RingPower, cut_harmonic, moving_derivative_autocorrelation, taper,
};
use super::stats::quantile;

/// Degrees per sample of the rings.
const SAMPLE_DEG: f64 = 360.0 / ANGLES as f64;
/// The central peak's width is read where it has fallen to this height: low enough that a
/// sharp texture's narrow spike on top of the ramps' wide peak hardly shortens it, high
/// enough to stay clear of the lobes a blade's far edge leaves further out.
const LEVEL: f64 = 0.35;
/// Every ring's reading is a bound, but rings where the blades narrow (towards swept or
/// tapered tips) read their narrower width: the upper quartile over the rings, not one
/// ring's maximum, which a misread ring could push past the blur.
const RING_QUANTILE: f64 = 0.75;

/// The least blur (degrees) an object's edges show over its `rings` (see
/// [`super::blur::ring_power`]); `None` when the frames cannot tell (see
/// [`super::blur::motion_blur`]).
pub fn edge_smear_deg(rings: &[RingPower]) -> Option<f64> {
    let inverse = FftPlanner::new().plan_fft_inverse(ANGLES);
    let smears: Vec<(f64, f64)> = rings
        .iter()
        .filter_map(|ring| Some((ring.radius_px, ring_smear_deg(ring, inverse.as_ref())?)))
        .collect();
    if smears.len() < MIN_RINGS {
        return None;
    }
    tracing::debug!(?smears, "edge smear per ring");
    quantile(
        &smears.iter().map(|s| s.1).collect::<Vec<_>>(),
        RING_QUANTILE,
    )
}

/// One ring's reading: the width of its derivative's central peak less a sharp edge's.
fn ring_smear_deg(ring: &RingPower, inverse: &dyn Fft<f64>) -> Option<f64> {
    let curve = moving_derivative_autocorrelation(ring, inverse)?;
    let width = peak_width_deg(&curve)?;
    let sharp = peak_width_deg(&sharp_edge_curve(ring, inverse))?;
    Some((width - sharp).max(0.0))
}

/// The derivative autocorrelation a perfectly sharp edge leaves on `ring` after the taper:
/// the floor its readings stand on.
fn sharp_edge_curve(ring: &RingPower, inverse: &dyn Fft<f64>) -> Vec<f64> {
    let cut = cut_harmonic(ring.radius_px);
    let mut spectrum = vec![Complex64::new(0.0, 0.0); ANGLES];
    for m in (1..=ANGLES / 2).take_while(|&m| (m as f64) < cut) {
        let d = Complex64::new(taper(m, cut), 0.0);
        spectrum[m] = d;
        spectrum[ANGLES - m] = d;
    }
    inverse.process(&mut spectrum);
    let zero = spectrum[0].re;
    spectrum[..=ANGLES / 2]
        .iter()
        .map(|c| c.re / zero)
        .collect()
}

/// The base width (degrees) of a linear central peak normalised to 1 at lag 0, from where it
/// first falls to [`LEVEL`] (interpolated between samples).
fn peak_width_deg(curve: &[f64]) -> Option<f64> {
    let below = curve.iter().position(|&c| c <= LEVEL)?;
    let (before, at) = (curve[below - 1], curve[below]);
    let lag = below as f64 - 1.0 + (before - LEVEL) / (before - at);
    Some(lag * SAMPLE_DEG / (1.0 - LEVEL))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::blur::ring_power;
    use crate::engine::blur::tests::{frames, true_map};
    use crate::synth::{BladeWidth, Pattern, SynthSpec};

    fn read(spec: &SynthSpec) -> f64 {
        let rings = ring_power(&frames(spec), &true_map(spec), spec.radius_px());
        edge_smear_deg(&rings).expect("a reading")
    }

    /// A 3-blade fan (blades 30° wide) at 150 RPM, 30 fps: 30° a frame.
    fn fan(exposure_frac: f64) -> SynthSpec {
        SynthSpec {
            rpm: 150.0,
            fps: 30.0,
            exposure_frac,
            frames: 24,
            pattern: Pattern::Fan {
                blades: 3,
                seed: 11,
                blade_width: BladeWidth::Normal,
                translucent: false,
                marked: false,
            },
            ..SynthSpec::default()
        }
    }

    #[test]
    fn a_linear_peak_is_as_wide_as_its_base() {
        for base_deg in [4.0, 15.0, 42.0] {
            let curve: Vec<f64> = (0..=ANGLES / 2)
                .map(|i| (1.0 - i as f64 * SAMPLE_DEG / base_deg).max(0.0))
                .collect();
            let width = peak_width_deg(&curve).unwrap();
            assert!((width - base_deg).abs() < 1e-9, "{base_deg}: {width}");
        }
    }

    #[test]
    fn a_sharp_fans_edges_show_no_smear() {
        assert!(read(&fan(0.0)) < 2.0);
    }

    #[test]
    fn a_blurred_fans_edges_show_at_most_its_blur() {
        // Half the frame interval open: a 15° smear.
        // (The blades' mild texture keeps a sharp part: the reading falls short, never over.)
        let smear = read(&fan(0.5));
        assert!((6.0..=15.0).contains(&smear), "{smear}");
        // The whole interval: 30°, as wide as the blades.
        let smear = read(&fan(1.0));
        assert!((10.0..=30.0).contains(&smear), "{smear}");
    }

    #[test]
    fn a_static_housing_does_not_hide_a_long_smear() {
        // 620 RPM at 30 fps, half open: a 62° smear, twice the blades' width, so the blades
        // are faint ramps as wide as themselves over the sharp housing. Read with the housing
        // the edges showed 11°; without it they show at least half the ramps.
        let spec = SynthSpec {
            rpm: 620.0,
            housing: true,
            ..fan(0.5)
        };
        let smear = read(&spec);
        assert!((15.0..=62.0).contains(&smear), "{smear}");
    }

    #[test]
    fn a_texture_reads_no_more_than_its_blur() {
        // 600 RPM at 60 fps: 60° a frame.
        let texture = |exposure_frac| SynthSpec {
            rpm: 600.0,
            fps: 60.0,
            exposure_frac,
            frames: 24,
            pattern: Pattern::RandomTexture { seed: 3 },
            ..SynthSpec::default()
        };
        let sharp = read(&texture(0.0));
        assert!(sharp < 2.0, "{sharp}");
        let smear = read(&texture(1.0));
        assert!((8.0..=60.0).contains(&smear), "{smear}");
    }
}

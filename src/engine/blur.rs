//! Motion blur as a speed cue: the arc the object turns while the shutter is open.
//!
//! Past the sampling limit a spinning object's frames cannot tell its speed from its aliases;
//! the blur inside one frame can. While the shutter is open every point is smeared along its
//! circle by the same angle b at every radius, so each ring's angular signal is the sharp
//! signal convolved with a box of width b. The derivative of a box-blurred signal is the
//! difference of two sharp copies b apart, so the autocorrelation of the angular derivative
//! has a negative lobe of half its central height at a lag of ±b — at the same lag on every
//! ring. Optics, compression and texture act over a fixed number of pixels instead (an angle
//! that shrinks with radius), so their lobes fall at different lags on different rings and
//! average away, and they never reach the depth of a blur lobe.
//!
//! The ring signals are read from the frames' luma, spectra per frame, and only harmonics that
//! change from frame to frame count (static parts do not), see `ring_power`.

use std::f64::consts::PI;

use rustfft::num_complex::Complex64;
use rustfft::{Fft, FftPlanner};

use super::image::Frame;
use super::polar::ring_fraction;
use super::rectify::PlaneMap;

/// The arc the object turns while the shutter is open, read from the frames themselves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionBlur {
    /// Degrees; 0 when the frames show no blur beyond the pixel scale.
    pub arc_deg: f64,
    /// How clearly the frames decide, 0..=1: for a blur, the blur lobe's depth against the
    /// ideal one; for sharp frames, how far the deepest lobe stays from counting as blur.
    pub confidence: f64,
}

/// Most frames sampled per call: the object's texture is the same in every frame, so more
/// frames mostly average noise; rings, not frames, bring independent texture.
const MAX_FRAMES: usize = 16;
/// Samples around each ring: 0.35° apart, finer than a pixel at the rim of a 150 px object.
pub(super) const ANGLES: usize = 1024;
/// Rings, spread between these fractions of the object's radius: the hub has too little
/// angular detail, the rim risks the background.
const RINGS: usize = 12;
const RING_SPAN: (f64, f64) = (0.3, 0.9);
/// Fewest rings (on the picture, with texture above the noise) for an answer.
pub(super) const MIN_RINGS: usize = 4;
/// Smallest object radius (plane pixels) worth reading: below it a blur of a few degrees is
/// a pixel or two even at the rim.
const MIN_RADIUS_PX: f64 = 24.0;
/// Detail finer than this wavelength (pixels) is dropped: mostly noise and compression, and
/// no blur cue lives there (a blurred ring has none).
const CUT_WAVELENGTH_PX: f64 = 6.0;
/// A lobe at least this deep (of the central height) is a blur; an ideal one is
/// [`IDEAL_LOBE`]. In the tests sharp textured frames reach −0.15 at most, blurred ones
/// (20°–120°, noisy, tilted) −0.34 or deeper.
const BLUR_LOBE: f64 = -0.2;
const IDEAL_LOBE: f64 = -0.5;
/// A k-fold symmetric object's autocorrelation is even and repeats every 360°/k, so it always
/// has an extremum at 180°/k, blurred or not (a sharp three-blade pattern shows −0.3 there):
/// a lobe within [`HALF_PERIOD_TOLERANCE`] of that lag must be this deep.
const HALF_PERIOD_LOBE: f64 = -0.5;
const HALF_PERIOD_TOLERANCE: f64 = 0.1;
/// Share of the power on multiples of k that makes an object k-fold symmetric.
const SYMMETRY_SHARE: f64 = 0.8;
/// Fraction of a harmonic's power that must change from frame to frame for it to count as
/// the object's: below it the harmonic is mostly static (or the sampled frames happen to
/// show the object at orientations that leave it unchanged) and is filled in from its
/// neighbours instead.
const MOVING_FRACTION: f64 = 0.6;

/// One ring's angular power spectrum (harmonics 0..=ANGLES/2) of what turns with the object.
#[derive(Debug, Clone)]
pub struct RingPower {
    pub radius_px: f64,
    power: Vec<f64>,
    /// The power of what changes from frame to frame alone: the spectrum less that of the
    /// ring's mean over the frames.
    moving: Vec<f64>,
    /// The ring's mean value over the frames and its angles.
    pub(super) level: f64,
    /// Each sampled frame's time and its change from the frames' mean (harmonics
    /// 0..=ANGLES/2, scaled to the ring's values), from which what turns with the object is
    /// read (see [`super::veil`]).
    pub(super) changes: Vec<(f64, Vec<Complex64>)>,
}

/// The blur arc of an object `radius_px` in plane pixels, from its `rings` (see
/// [`ring_power`]); `None` when the frames cannot tell: too few frames or too small an
/// object, too little of it on the picture, or too little texture above the noise.
pub fn motion_blur(rings: &[RingPower], radius_px: f64) -> Option<MotionBlur> {
    if radius_px.is_nan() || radius_px < MIN_RADIUS_PX {
        return None;
    }
    let inverse = FftPlanner::new().plan_fft_inverse(ANGLES);
    let curves: Vec<Vec<f64>> = rings
        .iter()
        .filter_map(|ring| {
            derivative_autocorrelation(ring.radius_px, &ring.power, inverse.as_ref())
        })
        .collect();
    if curves.len() < MIN_RINGS {
        return None;
    }
    let mut mean = vec![0.0; ANGLES / 2 + 1];
    for curve in &curves {
        for (m, c) in mean.iter_mut().zip(curve) {
            *m += c / curves.len() as f64;
        }
    }
    let (lag_deg, depth) = deepest(&mean);
    let order = symmetry_order(rings);
    let needed = match order {
        Some(order) if is_half_period(lag_deg, order) => HALF_PERIOD_LOBE,
        _ => BLUR_LOBE,
    };
    let arc_deg = order.map_or(lag_deg, |order| fold(lag_deg, order));
    Some(if depth <= needed {
        MotionBlur {
            arc_deg,
            confidence: (depth / IDEAL_LOBE).clamp(0.0, 1.0),
        }
    } else {
        MotionBlur {
            arc_deg: 0.0,
            confidence: (1.0 - depth / needed).clamp(0.0, 1.0),
        }
    })
}

/// Frames spread over those passed, at most [`MAX_FRAMES`]: see [`spread_indices`].
fn spread(frames: &[Frame]) -> Vec<&Frame> {
    spread_indices(frames.len(), MAX_FRAMES)
        .into_iter()
        .map(|i| &frames[i])
        .collect()
}

/// At most `count` of `len` frame indices, spread over them with gaps of g and g + 1 frames
/// in turn (consecutive frames when there are too few for gaps).
///
/// One fixed gap g would sample an object turning a whole number of folds every g frames at
/// the same orientation in every sampled frame (a 3-blade fan at 90° a frame, every 4th
/// frame): every harmonic would look static and the blur unmeasurable. g and g + 1 have no
/// common divisor, so only a turn of whole folds per frame — which the frames do not show as
/// motion at all — looks the same across both gaps.
fn spread_indices(len: usize, count: usize) -> Vec<usize> {
    let count = len.min(count);
    let gaps = count.saturating_sub(1);
    let long_gaps = gaps / 2;
    let g = (len.saturating_sub(1) - long_gaps)
        .checked_div(gaps)
        .unwrap_or(0);
    if g == 0 {
        return (0..count).collect();
    }
    let mut at = 0;
    let mut out = vec![0];
    for i in 0..gaps {
        at += g + i % 2;
        out.push(at);
    }
    out
}

/// Each ring's power spectrum over the spread frames of the object `map` places (`radius_px`
/// in plane pixels); rings off the picture are left out. Both cues within a frame, the blur
/// and the edges' smear ([`super::smear`]), read them.
///
/// Static parts (background through the object, a housing, a grille) must not count as
/// sharp. A harmonic of a static part is the same in every frame, while the object's turns
/// its phase, so per harmonic the share of the power that changes from frame to frame tells
/// them apart. This beats subtracting the temporal mean, which also removes whatever part of
/// the object looks the same at the sampled orientations (at 120° per frame, every third
/// harmonic: a false 120° lobe), and beats frame differences, whose spectrum carries the
/// inter-frame turn's own null pattern (a difference of two turned copies is a blur lobe).
pub fn ring_power(frames: &[Frame], map: &PlaneMap, radius_px: f64) -> Vec<RingPower> {
    let chosen = spread(frames);
    if chosen.len() < 3 {
        return Vec::new();
    }
    let fft = FftPlanner::new().plan_fft_forward(ANGLES);
    let directions = super::polar::directions(ANGLES);
    (0..RINGS)
        .filter_map(|ring| {
            let radius = ring_fraction(RING_SPAN, ring, RINGS) * radius_px;
            let positions: Vec<(f64, f64)> = directions
                .iter()
                .map(|&(sin, cos)| map.to_image(radius * cos, radius * sin))
                .collect();
            let spectra = chosen
                .iter()
                .map(|frame| {
                    let mut buffer = positions
                        .iter()
                        .map(|&(x, y)| {
                            frame
                                .gray
                                .sample(x, y)
                                .map(|v| Complex64::new(v.into(), 0.0))
                        })
                        .collect::<Option<Vec<_>>>()?;
                    fft.process(&mut buffer);
                    Some(buffer)
                })
                .collect::<Option<Vec<_>>>()?;
            let (power, moving) = moving_power(&spectra);
            Some(RingPower {
                radius_px: radius,
                power,
                moving,
                level: spectra.iter().map(|s| s[0].re).sum::<f64>()
                    / (spectra.len() * ANGLES) as f64,
                changes: changes(&chosen, &spectra),
            })
        })
        .collect()
}

/// Mean power per harmonic over the frames' `spectra`, harmonics that hardly change from
/// frame to frame ([`MOVING_FRACTION`]) filled in from their neighbours; and the power of
/// the change alone (the spectra less their mean).
fn moving_power(spectra: &[Vec<Complex64>]) -> (Vec<f64>, Vec<f64>) {
    let count = spectra.len() as f64;
    let scale = 1.0 / (ANGLES * ANGLES) as f64;
    let mut known = vec![false; ANGLES / 2 + 1];
    let mut power = vec![0.0; ANGLES / 2 + 1];
    let mut moving = vec![0.0; ANGLES / 2 + 1];
    for m in 1..=ANGLES / 2 {
        let mean = spectra.iter().map(|s| s[m]).sum::<Complex64>() / count;
        let total = spectra.iter().map(|s| s[m].norm_sqr()).sum::<f64>() / count;
        let changing = total - mean.norm_sqr();
        power[m] = total * scale;
        moving[m] = changing.max(0.0) * scale;
        known[m] = total > 0.0 && changing >= MOVING_FRACTION * total;
    }
    fill_gaps(&mut power, &known);
    (power, moving)
}

/// Each frame's spectrum less the frames' mean, over harmonics 0..=ANGLES/2, scaled by
/// 1/ANGLES (the inverse transform then gives the ring's values), with the frame's time.
fn changes(frames: &[&Frame], spectra: &[Vec<Complex64>]) -> Vec<(f64, Vec<Complex64>)> {
    let scale = 1.0 / ANGLES as f64;
    let mean: Vec<Complex64> = (0..=ANGLES / 2)
        .map(|m| spectra.iter().map(|s| s[m]).sum::<Complex64>() / spectra.len() as f64)
        .collect();
    frames
        .iter()
        .zip(spectra)
        .map(|(frame, spectrum)| {
            let change = spectrum[..=ANGLES / 2]
                .iter()
                .zip(&mean)
                .map(|(x, m)| (x - m) * scale)
                .collect();
            (frame.t_s, change)
        })
        .collect()
}

/// Replaces the values not `known` by linear interpolation between the nearest known ones
/// (harmonic 0 is ignored). Zeros would not do: a gap at every k-th harmonic is itself a
/// lobe at 360°/k.
fn fill_gaps(power: &mut [f64], known: &[bool]) {
    let known_at: Vec<usize> = (1..power.len()).filter(|&m| known[m]).collect();
    for m in 1..power.len() {
        if known[m] {
            continue;
        }
        let above = known_at.partition_point(|&k| k < m);
        let below = above.checked_sub(1).map(|i| known_at[i]);
        power[m] = match (below, known_at.get(above)) {
            (Some(lo), Some(&hi)) => {
                let t = (m - lo) as f64 / (hi - lo) as f64;
                power[lo] + (power[hi] - power[lo]) * t
            }
            (Some(lo), None) => power[lo],
            (None, Some(&hi)) => power[hi],
            (None, None) => 0.0,
        };
    }
}

/// [`derivative_autocorrelation`] of what changes from frame to frame on `ring` alone.
pub(super) fn moving_derivative_autocorrelation(
    ring: &RingPower,
    inverse: &dyn Fft<f64>,
) -> Option<Vec<f64>> {
    derivative_autocorrelation(ring.radius_px, &ring.moving, inverse)
}

/// The angular derivative's autocorrelation of a ring `radius_px` with `power` per harmonic,
/// normalised to 1 at lag 0, for lags
/// 0..=ANGLES/2; `None` when the ring's texture is not above its noise.
///
/// The noise floor is read where the pixel grid's finest detail lies (60–90 % of the
/// pixel Nyquist harmonic πr), where neither texture nor blur leave power, and subtracted;
/// detail finer than [`CUT_WAVELENGTH_PX`] is tapered off, since differentiating lifts noise.
fn derivative_autocorrelation(
    radius_px: f64,
    power: &[f64],
    inverse: &dyn Fft<f64>,
) -> Option<Vec<f64>> {
    let half = ANGLES / 2;
    let nyquist = (PI * radius_px).min(half as f64);
    let band: Vec<f64> = (1..=half)
        .filter(|&m| (0.6 * nyquist..=0.9 * nyquist).contains(&(m as f64)))
        .map(|m| power[m])
        .collect();
    let floor = super::stats::median(&band).unwrap_or(0.0);
    let cut = cut_harmonic(radius_px);
    let mut spectrum = vec![Complex64::new(0.0, 0.0); ANGLES];
    let (mut signal, mut noise) = (0.0, 0.0);
    for m in (1..=half).take_while(|&m| (m as f64) < cut) {
        let taper = taper(m, cut);
        signal += (power[m] - floor).max(0.0);
        noise += floor;
        let d = (m * m) as f64 * (power[m] - floor).max(0.0) * taper;
        spectrum[m] = Complex64::new(d, 0.0);
        spectrum[ANGLES - m] = Complex64::new(d, 0.0);
    }
    if !(signal > noise && signal > 1e-9) {
        return None;
    }
    inverse.process(&mut spectrum);
    let zero = spectrum[0].re;
    Some(spectrum[..=half].iter().map(|c| c.re / zero).collect())
}

/// The harmonic at which a ring of `radius_px` reaches [`CUT_WAVELENGTH_PX`].
pub(super) fn cut_harmonic(radius_px: f64) -> f64 {
    2.0 * PI * radius_px / CUT_WAVELENGTH_PX
}

/// The raised-cosine taper on harmonic `m` below the `cut` harmonic.
pub(super) fn taper(m: usize, cut: f64) -> f64 {
    0.5 * (1.0 + (PI * m as f64 / cut).cos())
}

/// The deepest minimum of `curve` past the first two lags (degrees, depth).
fn deepest(curve: &[f64]) -> (f64, f64) {
    let (lag, depth) = curve
        .iter()
        .enumerate()
        .skip(2)
        .min_by(|a, b| a.1.total_cmp(b.1))
        .map_or((0, 0.0), |(lag, &depth)| (lag, depth));
    (lag as f64 * 360.0 / ANGLES as f64, depth)
}

/// The largest k (2..=16) whose multiples hold [`SYMMETRY_SHARE`] of the rings' power.
fn symmetry_order(rings: &[RingPower]) -> Option<u32> {
    let total: f64 = rings.iter().flat_map(|r| &r.power[1..]).sum();
    (2..=16u32).rev().find(|&k| {
        let on: f64 = rings
            .iter()
            .flat_map(|r| r.power.iter().step_by(k as usize).skip(1))
            .sum();
        total > 0.0 && on >= SYMMETRY_SHARE * total
    })
}

/// Whether `lag_deg` lies at a k-fold pattern's half period (or a whole period beyond),
/// where any such pattern has an extremum.
fn is_half_period(lag_deg: f64, order: u32) -> bool {
    let half_period = 180.0 / order as f64;
    (fold(lag_deg, order) - half_period).abs() <= HALF_PERIOD_TOLERANCE * half_period
}

/// A lag of a k-fold pattern's autocorrelation folded into 0..=180°/k: see [`fold_arc`].
fn fold(lag_deg: f64, order: u32) -> f64 {
    fold_arc(lag_deg, 360.0 / order as f64)
}

/// An arc folded into 0..=period/2. The autocorrelation of a pattern that repeats every
/// `period_deg` repeats too and is even, so a blur of b shows at b, period − b, period + b,
/// … alike (an arc beyond half the period is read as its mirror).
pub(crate) fn fold_arc(arc_deg: f64, period_deg: f64) -> f64 {
    let phase = arc_deg.rem_euclid(period_deg);
    phase.min(period_deg - phase)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::engine::image::{Colour, Plane};
    use crate::engine::rectify::Rectification;
    use crate::engine::types::EllipseParams;
    use crate::synth::{Pattern, Renderer, SynthSpec};

    /// The spec's frames as luma-only working frames (colour plays no part here).
    pub(crate) fn frames(spec: &SynthSpec) -> Vec<Frame> {
        let renderer = Renderer::new(spec).unwrap();
        let (w, h) = (spec.width as usize, spec.height as usize);
        (0..spec.frames)
            .map(|index| {
                let (t_s, rgb) = renderer.frame(index);
                let gray = Plane::from_fn(w, h, |x, y| {
                    let i = 3 * (y * w + x);
                    0.299 * rgb[i] as f32 + 0.587 * rgb[i + 1] as f32 + 0.114 * rgb[i + 2] as f32
                });
                Frame {
                    t_s,
                    colour: Colour::Opponent([Plane::new(w, h), Plane::new(w, h)]),
                    gray,
                }
            })
            .collect()
    }

    /// A 24-frame clip of a random texture.
    fn spec(rpm: f64, fps: f64, exposure_frac: f64, noise_sigma: f64) -> SynthSpec {
        SynthSpec {
            rpm,
            fps,
            exposure_frac,
            noise_sigma,
            frames: 24,
            pattern: Pattern::RandomTexture { seed: 3 },
            ..SynthSpec::default()
        }
    }

    /// The map of the spec's true outline.
    pub(crate) fn true_map(spec: &SynthSpec) -> PlaneMap {
        let truth = spec.ground_truth();
        let ellipse = EllipseParams {
            cx: truth.centre_px.0,
            cy: truth.centre_px.1,
            a: truth.semi_major_px,
            b: truth.semi_minor_px,
            theta: truth.major_axis_rad,
        };
        PlaneMap::affine(Rectification::from_ellipse(&ellipse))
    }

    /// The blur read with the true outline.
    fn measure(spec: &SynthSpec) -> Option<MotionBlur> {
        let map = true_map(spec);
        motion_blur(
            &ring_power(&frames(spec), &map, spec.radius_px()),
            spec.radius_px(),
        )
    }

    fn assert_arc(spec: &SynthSpec) {
        let truth = spec.rpm.abs() * 6.0 / spec.fps * spec.exposure_frac;
        let blur = measure(spec).expect("an answer");
        assert!(
            (blur.arc_deg - truth).abs() <= 0.25 * truth,
            "true {truth:.1}°: {blur:?}"
        );
    }

    #[test]
    fn arcs_fold_into_half_a_period() {
        let close = |a: f64, b: f64| (a - b).abs() < 1e-9;
        // A 3-blade pattern: 45°, its mirror 75° and a whole pitch more, 165°, read alike.
        assert!(close(fold_arc(45.0, 120.0), 45.0));
        assert!(close(fold_arc(75.0, 120.0), 45.0));
        assert!(close(fold_arc(165.0, 120.0), 45.0));
        assert!(close(fold_arc(240.0, 120.0), 0.0));
        // 5 blades: a 45° smear reads as 27°.
        assert!(close(fold_arc(45.0, 72.0), 27.0));
        // No symmetry: only arcs past half a turn fold.
        assert!(close(fold_arc(10.0, 360.0), 10.0));
        assert!(close(fold_arc(350.0, 360.0), 10.0));
    }

    #[test]
    fn sampled_frames_are_never_in_step_with_a_turn() {
        // 64 frames: gaps of 3 and 4 frames, within the frames.
        let picked = spread_indices(64, 16);
        assert_eq!(picked.len(), 16);
        assert!(picked.windows(2).all(|w| [3, 4].contains(&(w[1] - w[0]))));
        assert!(*picked.last().unwrap() < 64);
        // A 3-blade fan at 90° a frame (a turn every 4 frames) is seen at all four of its
        // orientations within a fold (0°, 30°, 60°, 90°), not at one.
        let mut orientations: Vec<usize> = picked.iter().map(|i| (i * 90) % 120).collect();
        orientations.sort();
        orientations.dedup();
        assert_eq!(orientations, [0, 30, 60, 90]);
        // Few frames: every one of them.
        assert_eq!(spread_indices(10, 16), (0..10).collect::<Vec<_>>());
        assert_eq!(spread_indices(20, 16), (0..16).collect::<Vec<_>>());
        assert_eq!(spread_indices(1, 16), [0]);
        assert!(spread_indices(0, 16).is_empty());
    }

    #[test]
    fn sharp_frames_show_no_blur() {
        for (rpm, fps) in [(30.0, 30.0), (200.0, 60.0), (900.0, 30.0), (1200.0, 60.0)] {
            let blur = measure(&spec(rpm, fps, 0.0, 0.0)).expect("an answer");
            assert!(blur.arc_deg < 3.0, "{rpm} RPM: {blur:?}");
        }
    }

    #[test]
    fn reads_a_sixty_degree_arc() {
        assert_arc(&spec(600.0, 60.0, 1.0, 0.0));
    }

    #[test]
    fn reads_short_and_long_arcs() {
        assert_arc(&spec(200.0, 60.0, 1.0, 0.0));
        // 150° a frame: a whole-period turn (120° at 1200 RPM) would show the texture at
        // three orientations only, which hides every third harmonic.
        assert_arc(&spec(1500.0, 60.0, 0.8, 0.0));
    }

    #[test]
    fn reads_a_three_blade_pattern_past_the_sampling_limit() {
        let blade = |exposure_frac| SynthSpec {
            pattern: Pattern::Symmetric { arms: 3, seed: 3 },
            ..spec(1240.0, 60.0, exposure_frac, 0.0)
        };
        assert_arc(&blade(0.5));
        let sharp = measure(&blade(0.0)).expect("an answer");
        assert!(sharp.arc_deg < 3.0, "{sharp:?}");
    }

    #[test]
    fn noise_does_not_break_it() {
        assert_arc(&spec(600.0, 60.0, 1.0, 4.0));
        assert_arc(&spec(200.0, 60.0, 1.0, 5.0));
        let sharp = measure(&spec(300.0, 30.0, 0.0, 5.0)).expect("an answer");
        assert!(sharp.arc_deg < 3.0, "{sharp:?}");
    }

    #[test]
    fn works_on_a_tilted_view() {
        let tilted = |exposure_frac| SynthSpec {
            view_tilt_deg: 40.0,
            tilt_axis_deg: 25.0,
            ..spec(600.0, 60.0, exposure_frac, 2.0)
        };
        assert_arc(&tilted(0.5));
        let sharp = measure(&tilted(0.0)).expect("an answer");
        assert!(sharp.arc_deg < 3.0, "{sharp:?}");
    }

    #[test]
    fn says_when_it_cannot_tell() {
        let spec = spec(600.0, 60.0, 1.0, 0.0);
        let (cx, cy) = spec.centre_px();
        let map = PlaneMap::affine(Rectification::circle(cx, cy));
        let flat: Vec<Frame> = frames(&spec)
            .into_iter()
            .map(|mut frame| {
                frame.gray.data.fill(128.0);
                frame
            })
            .collect();
        let blur = |frames: &[Frame], radius_px| {
            motion_blur(&ring_power(frames, &map, radius_px), radius_px)
        };
        assert_eq!(blur(&flat, spec.radius_px()), None);
        let textured = frames(&spec);
        assert_eq!(blur(&textured, 12.0), None);
        assert_eq!(blur(&textured[..2], spec.radius_px()), None);
    }
}

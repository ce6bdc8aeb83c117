//! Rolling shutter as a speed cue: the turn the object makes while the sensor reads a picture
//! out, with its sign.
//!
//! A phone's sensor reads its rows one after another (10–30 ms for a whole picture), so each
//! row shows the object a little later than the one above it. A spinning object is sheared:
//! at a point whose row is read `Δt` after the picture's middle, the object shows the
//! orientation it had `Δt` later, a lag of `ω·Δt` along its circle. Frames cannot tell a speed
//! from its aliases (`apparent + n·fold` per frame), but the shear follows the true ω, sign
//! included.
//!
//! The shear is read between frames. Turned back by the apparent motion (any alias turns the
//! picture alike), two frames show the same object at the same angles, each point of it
//! imaged at a different spot, so at a different time within the readout. At a point whose
//! readout fraction (its position along the readout over the whole readout's extent) is `f`
//! in one frame and `f′` in the other, the second frame shows it turned by `u·(f′ − f)` more:
//! local shifts between the frames, sector by sector round each ring, fitted against `f′ − f`,
//! give `u = ω·τ`, the turn during one whole readout `τ`. τ is not known, so the cue gives
//! the sign of ω and a range of sizes: it tells a fan turning 90° a frame forwards from one
//! turning 30° backwards, not 90° from 210°.

use super::decode::Readout;
use super::estimate::RateModel;
use super::image::{Frame, Plane};
use super::polar::ring_fraction;
use super::rectify::PlaneMap;
use super::stats::{median as median_of, parabolic_peak_offset, wrap_deg};

/// The turn the object makes while one picture is read out, signed as the polar angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shear {
    /// Degrees over one full readout (top row to bottom row of the sensor).
    pub readout_turn_deg: f64,
    /// Its standard error, degrees.
    pub error_deg: f64,
}

/// Shortest and longest time a phone takes to read out a whole picture, seconds: room on
/// either side of the 10–30 ms phones take at 30–60 fps, and slow motion reads faster. A
/// sensor cannot read slower than its frame rate, but the longest is not cut to the frame
/// interval: at 60 fps phones read 10–16 ms, and a cue that excluded the truth over a few
/// milliseconds would be worse than one that narrows less.
const READOUT_RANGE_S: (f64, f64) = (0.0015, 0.04);
/// A shear counts when it stands this many standard errors clear of none, and is at least
/// [`MIN_TURN_DEG`] over a readout: below that a global shutter or a turn too small to tell.
const MIN_SIGNIFICANCE: f64 = 6.0;
const MIN_TURN_DEG: f64 = 1.0;
/// A speed fits a shear whose readout time, taken within this many standard errors of the
/// measured turn, lands in [`READOUT_RANGE_S`].
const FIT_SIGMAS: f64 = 3.0;
/// Pairs of frames compared at most, and how many frames on a frame's partner may lie.
const MAX_PAIRS: usize = 16;
const PAIR_REACH: usize = 8;
/// Samples around each ring (1° apart; shifts are refined between them) and rings between
/// these fractions of the radius.
const ANGLES: usize = 360;
const RINGS: usize = 8;
const RING_SPAN: (f64, f64) = (0.35, 0.92);
/// Two frames are compared once turned this far apart (degrees, apparent): closer, their
/// points' readout times hardly differ; further, a sector's shift grows past what a local
/// match finds.
const PAIR_TURN_DEG: (f64, f64) = (15.0, 90.0);
/// Sectors every this many samples, matched over ± [`SECTOR_HALF_WIDTH`] samples, for
/// shifts up to [`MAX_SHIFT_DEG`] (and under half the object's fold).
const SECTOR_STEP: usize = 15;
const SECTOR_HALF_WIDTH: usize = 20;
const MAX_SHIFT_DEG: f64 = 40.0;
/// A sector's shift counts when its normalised match is at least this good, and lies further
/// than [`STATIC_MATCH_DEG`] from where the static scene matches.
const MIN_MATCH: f64 = 0.6;
const STATIC_MATCH_DEG: f64 = 2.0;
/// A window whose match at the static scene's shift reaches this share of its best match is
/// mostly static scene: its best match is a compromise between the two.
const STATIC_SCORE_SHARE: f64 = 0.8;
/// A sector this far off a pair's line (or three robust standard deviations, if more) is
/// left out of its fit.
const MIN_OUTLIER_DEG: f64 = 1.5;
/// Grey levels within which a pixel counts as showing the static scene (noise and
/// compression), judged over this many frames at most.
const STATIC_TOLERANCE: f32 = 6.0;
const STATIC_FRAMES: usize = 12;
/// Fewest matched sectors in a pair of frames, fewest pairs of frames at a ring, and fewest
/// rings read.
const MIN_SECTORS: usize = 6;
const MIN_PAIRS: usize = 4;
const MIN_RINGS: usize = 5;

impl Shear {
    /// Whether the shear is clear enough to weigh.
    pub fn is_clear(&self) -> bool {
        let turn = self.readout_turn_deg.abs();
        turn >= MIN_TURN_DEG && turn >= MIN_SIGNIFICANCE * self.error_deg
    }

    /// Whether an object turning at `rate_deg_s` (signed as the polar angles) would shear
    /// the picture this much with some readout time a phone takes.
    pub fn allows(&self, rate_deg_s: f64) -> bool {
        let (shortest, longest) = READOUT_RANGE_S;
        let slack = FIT_SIGMAS * self.error_deg;
        let measured = self.readout_turn_deg.abs();
        let same_sense = rate_deg_s * self.readout_turn_deg > 0.0;
        same_sense
            && rate_deg_s.abs() * shortest <= measured + slack
            && rate_deg_s.abs() * longest >= measured - slack
    }
}

/// One ring of one frame, sampled with the frame turned back by the apparent motion: its
/// values and each sample's readout fraction.
struct RingSamples {
    values: Vec<f64>,
    readout_fraction: Vec<f64>,
}

/// The shear of the object `map` places (`radius_px` in plane pixels, looking the same every
/// `fold_deg`), read over `frames` turned back by `apparent`; `None` when too little of the
/// object is on the picture, it turns too little between frames, or it has too little texture
/// to match.
pub fn rolling_shutter_shear(
    frames: &[Frame],
    map: &PlaneMap,
    radius_px: f64,
    apparent: &RateModel,
    fold_deg: f64,
    readout: Readout,
) -> Option<Shear> {
    if !(radius_px > 8.0 && readout.span_px > 0.0) || frames.len() < 3 {
        return None;
    }
    let turns: Vec<f64> = frames
        .iter()
        .map(|f| apparent.rotation_between(apparent.t_ref, f.t_s))
        .collect();
    let pairs = frame_pairs(&turns);
    if pairs.is_empty() {
        return None;
    }
    // Every frame that is in a pair, in order: the pairs index into this list.
    let mut used: Vec<usize> = pairs.iter().flat_map(|&(i, j)| [i, j]).collect();
    used.sort_unstable();
    used.dedup();
    let slot = |frame: usize| used.partition_point(|&u| u < frame);
    let scene = static_scene(&used.iter().map(|&i| &frames[i]).collect::<Vec<_>>());
    let max_shift = (MAX_SHIFT_DEG.min(0.45 * fold_deg) * ANGLES as f64 / 360.0) as usize;
    // The rings are independent: read on the shared pool.
    let ring_indices: Vec<usize> = (0..RINGS).collect();
    let rings: Vec<(f64, f64)> = super::parallel::map(&ring_indices, |&ring| {
        let radius = ring_fraction(RING_SPAN, ring, RINGS) * radius_px;
        let samples = used
            .iter()
            .map(|&i| sample_ring(&frames[i], &scene, map, radius, turns[i], readout))
            .collect::<Option<Vec<_>>>()?;
        let fits: Vec<(f64, f64)> = pairs
            .iter()
            .filter_map(|&(i, j)| {
                let static_shift = -wrap_deg(turns[j] - turns[i]);
                pair_shear(
                    &samples[slot(i)],
                    &samples[slot(j)],
                    max_shift,
                    static_shift,
                )
            })
            .collect();
        weighted_median(&fits).map(|u| (radius, u))
    })
    .into_iter()
    .flatten()
    .collect();
    combine(&rings)
}

/// Up to [`MAX_PAIRS`] frames spread over the window, each with the first of the next
/// [`PAIR_REACH`] frames that shows the object turned (as a picture: modulo a whole turn)
/// within [`PAIR_TURN_DEG`] of it.
fn frame_pairs(turns: &[f64]) -> Vec<(usize, usize)> {
    let apart = |i: usize, j: usize| wrap_deg(turns[j] - turns[i]).abs();
    let step = turns.len().div_ceil(MAX_PAIRS).max(1);
    (0..turns.len())
        .step_by(step)
        .filter_map(|i| {
            let j = (i + 1..turns.len().min(i + 1 + PAIR_REACH))
                .find(|&j| (PAIR_TURN_DEG.0..=PAIR_TURN_DEG.1).contains(&apart(i, j)))?;
            Some((i, j))
        })
        .collect()
}

/// The static scene: per pixel, the median over the frames where at least half of them show
/// that value (the background between a fan's blades, a housing, a grille), NaN elsewhere.
/// Subtracted before matching, a static texture no longer pulls a sector's match towards
/// its own shift; where the object covers a pixel most of the time (a disc) nothing is
/// subtracted, since the median there is an arbitrary mix of the object's texture.
fn static_scene(frames: &[&Frame]) -> Plane {
    let step = frames.len().div_ceil(STATIC_FRAMES);
    let frames: Vec<&Frame> = frames.iter().step_by(step).copied().collect();
    let (width, height) = (frames[0].gray.width, frames[0].gray.height);
    let mut values = vec![0.0f32; frames.len()];
    let mut scene = Plane::new(width, height);
    for (i, out) in scene.data.iter_mut().enumerate() {
        for (v, f) in values.iter_mut().zip(&frames) {
            *v = f.gray.data[i];
        }
        let middle = values.len() / 2;
        let median = *values.select_nth_unstable_by(middle, f32::total_cmp).1;
        let near = values
            .iter()
            .filter(|v| (**v - median).abs() <= STATIC_TOLERANCE)
            .count();
        *out = if 2 * near >= values.len() {
            median
        } else {
            f32::NAN
        };
    }
    scene
}

/// One frame's ring at `radius`, turned back by `turn_deg`; `None` where the ring leaves the
/// picture.
fn sample_ring(
    frame: &Frame,
    scene: &Plane,
    map: &PlaneMap,
    radius: f64,
    turn_deg: f64,
    readout: Readout,
) -> Option<RingSamples> {
    let (cx, cy) = map.to_image(0.0, 0.0);
    let mut values = Vec::with_capacity(ANGLES);
    let mut readout_fraction = Vec::with_capacity(ANGLES);
    for n in 0..ANGLES {
        let angle = (360.0 * n as f64 / ANGLES as f64 + turn_deg).to_radians();
        let (x, y) = map.to_image(radius * angle.cos(), radius * angle.sin());
        let behind = scene.get(x.round() as usize, y.round() as usize);
        let value = frame.gray.sample(x, y)? - if behind.is_nan() { 0.0 } else { behind };
        values.push(f64::from(value));
        readout_fraction.push(readout.fraction((cx, cy), (x, y)));
    }
    Some(RingSamples {
        values,
        readout_fraction,
    })
}

/// The shear between two frames' rings (degrees per readout) with its weight: each sector's
/// shift of `later` against `earlier`, fitted as `c + u·(f′ − f)` (c a leftover turn of the
/// pair); `None` with too few matched sectors or too little spread in `f′ − f`.
///
/// `static_shift_deg` is where whatever does not turn (background, housing, hub) matches:
/// turned back by the apparent motion, it moves by that much between the frames. Sectors
/// matched there are left out, and so are those the fit leaves far off its line.
fn pair_shear(
    earlier: &RingSamples,
    later: &RingSamples,
    max_shift: usize,
    static_shift_deg: f64,
) -> Option<(f64, f64)> {
    let degrees_per_sample = 360.0 / ANGLES as f64;
    let static_at = (static_shift_deg / degrees_per_sample).round() as isize;
    let points: Vec<(f64, f64)> = (0..ANGLES)
        .step_by(SECTOR_STEP)
        .filter_map(|centre| {
            let shift = sector_shift(&earlier.values, &later.values, centre, max_shift, static_at)?;
            let df = later.readout_fraction[centre] - earlier.readout_fraction[centre];
            Some((df, shift * degrees_per_sample))
        })
        .filter(|&(_, shift)| (shift - static_shift_deg).abs() > STATIC_MATCH_DEG)
        .collect();
    let line = sector_line(&points)?;
    let residuals: Vec<f64> = points
        .iter()
        .map(|p| (p.1 - line.intercept - line.slope * p.0).abs())
        .collect();
    let limit = (3.0 * 1.4826 * median_of(&residuals)?).max(MIN_OUTLIER_DEG);
    let kept: Vec<(f64, f64)> = points
        .iter()
        .zip(&residuals)
        .filter(|(_, r)| **r <= limit)
        .map(|(p, _)| *p)
        .collect();
    let line = sector_line(&kept)?;
    Some((line.slope, line.sxx))
}

/// A least-squares line `y = intercept + slope·x`, with what its standard errors need.
struct Line {
    slope: f64,
    intercept: f64,
    mean_x: f64,
    /// Σ(x − x̄)².
    sxx: f64,
}

/// The least-squares line through the points; `None` when their x do not spread.
fn line_fit(points: &[(f64, f64)]) -> Option<Line> {
    let n = points.len() as f64;
    let mean_x = points.iter().map(|p| p.0).sum::<f64>() / n;
    let mean_y = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mean_x).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mean_x) * (p.1 - mean_y)).sum();
    if sxx.is_nan() || sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    Some(Line {
        slope,
        intercept: mean_y - slope * mean_x,
        mean_x,
        sxx,
    })
}

/// A pair's line through its sectors' `(f′ − f, shift)`: `None` for too few sectors, or
/// readout fractions spread too little to tell a slope.
fn sector_line(points: &[(f64, f64)]) -> Option<Line> {
    if points.len() < MIN_SECTORS {
        return None;
    }
    line_fit(points).filter(|line| line.sxx > 1e-3)
}

/// Shift (samples, refined between them) that best matches `later` around `centre` to
/// `earlier` there, within ± `max_shift`; `None` when the best match is weak, at the edge,
/// or hardly better than the match at `static_at` (a window of mostly static scene).
fn sector_shift(
    earlier: &[f64],
    later: &[f64],
    centre: usize,
    max_shift: usize,
    static_at: isize,
) -> Option<f64> {
    let at = |values: &[f64], offset: isize| {
        values[(centre as isize + offset).rem_euclid(ANGLES as isize) as usize]
    };
    let half = SECTOR_HALF_WIDTH as isize;
    let window: Vec<f64> = (-half..=half).map(|k| at(earlier, k)).collect();
    let window = centred(&window)?;
    // Every sample of `later` any shift reaches, unwrapped once: `reached[k + m + reach +
    // half]` is its sample at offset `k + m` (no wrap-around worked out per product).
    let reach = max_shift as isize;
    let reached: Vec<f64> = (-(reach + half)..=reach + half)
        .map(|offset| at(later, offset))
        .collect();
    let width = window.len();
    // The window sums slide along with the shift: the match is the dot product with the
    // unit, zero-mean `window` over the other window's spread (its mean drops out).
    let count = width as f64;
    let (mut sum, mut squares) = reached[..width]
        .iter()
        .fold((0.0, 0.0), |(s, q), &v| (s + v, q + v * v));
    let mut scores = Vec::with_capacity(2 * max_shift + 1);
    for (start, under) in reached.windows(width).enumerate() {
        if start > 0 {
            let (gone, new) = (reached[start - 1], under[width - 1]);
            sum += new - gone;
            squares += new * new - gone * gone;
        }
        let spread = squares - sum * sum / count;
        let dot: f64 = window.iter().zip(under).map(|(a, v)| a * v).sum();
        scores.push(if spread > 1e-9 {
            dot / spread.sqrt()
        } else {
            0.0
        });
    }
    let (best, &score) = scores
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))?;
    let static_score = usize::try_from(static_at + max_shift as isize)
        .ok()
        .and_then(|i| scores.get(i))
        .copied()
        .unwrap_or(f64::NEG_INFINITY);
    if score < MIN_MATCH
        || best == 0
        || best + 1 == scores.len()
        || static_score >= STATIC_SCORE_SHARE * score
    {
        return None;
    }
    let offset = parabolic_peak_offset(scores[best - 1], score, scores[best + 1]);
    Some(best as f64 + offset - max_shift as f64)
}

/// The values less their mean, scaled to unit length; `None` for a flat window.
fn centred(values: &[f64]) -> Option<Vec<f64>> {
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let norm = values
        .iter()
        .map(|v| (v - mean).powi(2))
        .sum::<f64>()
        .sqrt();
    (norm > 1e-6 * values.len() as f64).then(|| values.iter().map(|v| (v - mean) / norm).collect())
}

/// The weighted median of `(value, weight)` pairs; `None` when there are too few.
fn weighted_median(fits: &[(f64, f64)]) -> Option<f64> {
    if fits.len() < MIN_PAIRS {
        return None;
    }
    let mut sorted: Vec<(f64, f64)> = fits.to_vec();
    sorted.sort_by(|a, b| a.0.total_cmp(&b.0));
    let total: f64 = sorted.iter().map(|f| f.1).sum();
    let mut acc = 0.0;
    sorted
        .iter()
        .find(|f| {
            acc += f.1;
            acc >= 0.5 * total
        })
        .map(|f| f.0)
}

/// The rings' shears combined, with a standard error from how well they fit together.
///
/// A rotation centre placed off the true one by `e` shifts the points of a ring between two
/// turned frames much as a shear does, and the geometry search itself is pulled off centre by
/// a shear: along the readout the two look alike at any one ring. They differ across rings:
/// the shear turns every ring by the same `u` over a readout (its shift grows with the
/// radius like the readout time does), while a centre error of `e` shifts a ring of radius r
/// by e/r, which reads as `e·span/r²` of shear. So each ring's reading `(r, u_r)` is fitted
/// as `u + b/r²` and `u` kept. The rings are the independent readings: a window's frames show
/// few orientations of a k-fold object, so its pairs of frames repeat one another.
fn combine(rings: &[(f64, f64)]) -> Option<Shear> {
    if rings.len() < MIN_RINGS {
        return None;
    }
    let n = rings.len() as f64;
    let points: Vec<(f64, f64)> = rings.iter().map(|&(r, u)| (r.powi(-2), u)).collect();
    let line = line_fit(&points)?;
    let rss: f64 = points
        .iter()
        .map(|(x, u)| (u - line.intercept - line.slope * x).powi(2))
        .sum();
    // The intercept's standard error: σ²·(1/n + x̄²/Sxx), σ² from the residuals.
    let variance = rss / (n - 2.0);
    let error_deg = (variance * (1.0 / n + line.mean_x * line.mean_x / line.sxx)).sqrt();
    Some(Shear {
        readout_turn_deg: line.intercept,
        error_deg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::blur::tests::{frames, true_map};
    use crate::synth::{BladeWidth, Pattern, SynthSpec};

    /// The shear read with the true outline and an apparent turn of `apparent_deg` a frame
    /// (an alias of the true speed), for a picture read top to bottom.
    fn shear(spec: &SynthSpec, apparent_deg: f64, fold_deg: f64) -> Option<Shear> {
        let map = true_map(spec);
        let apparent = RateModel {
            t_ref: 0.0,
            omega: apparent_deg * spec.fps,
            alpha: 0.0,
            omega_error: 0.0,
        };
        let readout = Readout {
            direction: (0.0, 1.0),
            span_px: f64::from(spec.height),
        };
        let frames = frames(spec);
        rolling_shutter_shear(
            &frames,
            &map,
            spec.radius_px(),
            &apparent,
            fold_deg,
            readout,
        )
    }

    fn spec(pattern: Pattern, rpm: f64, readout_ms: f64) -> SynthSpec {
        SynthSpec {
            rpm,
            fps: 60.0,
            // A second at 60 fps, like the measurement window.
            frames: 60,
            readout_s: readout_ms / 1000.0,
            pattern,
            ..SynthSpec::default()
        }
    }

    fn fan(blades: u32) -> Pattern {
        Pattern::Fan {
            blades,
            seed: 2,
            blade_width: BladeWidth::Normal,
            translucent: false,
            marked: false,
        }
    }

    #[test]
    fn reads_the_turn_during_the_readout_of_a_texture() {
        // 600 RPM = 3600°/s: 72° while a 20 ms readout runs, clockwise like the turn.
        for rpm in [600.0, -600.0] {
            let spec = spec(Pattern::RandomTexture { seed: 4 }, rpm, 20.0);
            let found = shear(&spec, rpm / 10.0, 360.0).expect("a shear");
            let truth = rpm * 6.0 * 0.02;
            // The value and its sense; whether the rings agree closely enough for the decision
            // to weigh it is tested end to end (a fan past its sampling limit).
            assert!(
                (found.readout_turn_deg - truth).abs() <= 0.15 * truth.abs(),
                "true {truth}°: {found:?}"
            );
            assert!(found.allows(rpm * 6.0));
            assert!(!found.allows(-rpm * 6.0), "the other sense");
        }
    }

    #[test]
    fn a_global_shutter_shows_no_shear() {
        for pattern in [Pattern::RandomTexture { seed: 4 }, fan(3)] {
            let spec = spec(pattern, 900.0, 0.0);
            let apparent = if matches!(pattern, Pattern::Fan { .. }) {
                -30.0
            } else {
                90.0
            };
            let fold = if apparent < 0.0 { 120.0 } else { 360.0 };
            if let Some(found) = shear(&spec, apparent, fold) {
                assert!(!found.is_clear(), "{found:?}");
            }
        }
    }
}

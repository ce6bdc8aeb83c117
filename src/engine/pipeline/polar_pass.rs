//! One pass of the image-correlation method over a geometry: the rectified object's polar
//! spectra, its symmetry, and the speed hypotheses followed through every lag.

use std::ops::Range;
use std::time::Instant;

use super::timeline::Timeline;
use super::{POLAR_RING, SYMMETRY_THRESHOLD, ms};
use crate::engine::estimate::{CorrelationCache, Hypothesis, follow, initial_rates};
use crate::engine::image::Frame;
use crate::engine::polar::{
    self, Channels, PolarCorrelator, PolarGrid, PolarSpectra, RowShear, between_copies_score,
    difference_spectra, symmetry_score,
};
use crate::engine::rectify::PlaneMap;
use crate::engine::stats::median;
use crate::engine::types::MeasureOptions;

/// What the polar method found.
pub(super) struct PolarOutcome {
    /// Best first.
    pub hypotheses: Vec<Hypothesis>,
    /// The period, degrees, within which turns cannot be told apart (360 / symmetry order).
    pub fold_deg: f64,
    pub symmetry_gray: u32,
    pub symmetry_full: u32,
    /// Median best correlation of consecutive frames: how well the texture can be followed.
    pub lag1_score: f64,
}

impl PolarOutcome {
    /// How well the frames were followed: consecutive frames' best match, and the best
    /// hypothesis's over the window. A picture a strong rolling shutter shears differently
    /// in every frame still matches its neighbour somewhere, yet no one speed explains it.
    pub fn follow_score(&self) -> f64 {
        let best = self.hypotheses.first().map_or(0.0, |h| h.score);
        self.lag1_score.min(best)
    }
}

/// How finely the polar method samples the object: (rings, samples per ring).
#[derive(Clone, Copy)]
pub(super) struct PolarDetail(pub usize, pub usize);

/// Enough to tell a good geometry from a poor one (a quarter of the work).
pub(super) const JUDGING_DETAIL: PolarDetail = PolarDetail(16, 256);
/// The measurement itself.
pub(super) const MEASURING_DETAIL: PolarDetail = PolarDetail(32, 512);

/// Rectifies every frame through `map` into polar spectra and returns the differences of
/// consecutive frames (see [`difference_spectra`]); difference `i` stands at the midpoint of
/// frames `i` and `i + 1`.
pub(super) fn polar_spectra(
    map: PlaneMap,
    radius_px: f64,
    frames: &[Frame],
    PolarDetail(rings, angles): PolarDetail,
    shear: Option<RowShear>,
) -> (PolarCorrelator, Vec<PolarSpectra>) {
    let correlator = PolarCorrelator::new(PolarGrid {
        map,
        radius_px,
        ring: POLAR_RING,
        rings,
        angles,
        shear,
    });
    let spectra = difference_spectra(&correlator, frames);
    (correlator, spectra)
}

/// One geometry judged on the window's frames (the measurement uses no others) at
/// [`JUDGING_DETAIL`], with `shear` undone: the polar pass and the time (ms) its correlations
/// took, the spectra aside.
pub(super) fn judge_on_window(
    timeline: &Timeline,
    map: PlaneMap,
    radius_px: f64,
    shear: Option<RowShear>,
    options: &MeasureOptions,
) -> (PolarOutcome, f64) {
    judge_on_frames(
        timeline.window_with_diff_times(),
        map,
        radius_px,
        shear,
        options,
    )
}

/// [`judge_on_window`] on `frames`, with `times` those of their consecutive differences.
pub(super) fn judge_on_frames(
    (frames, times): (&[Frame], &[f64]),
    map: PlaneMap,
    radius_px: f64,
    shear: Option<RowShear>,
    options: &MeasureOptions,
) -> (PolarOutcome, f64) {
    let (correlator, spectra) = polar_spectra(map, radius_px, frames, JUDGING_DETAIL, shear);
    let started = Instant::now();
    let outcome = run_polar(
        &mut CorrelationCache::new(&correlator, &spectra),
        times,
        0..times.len(),
        options,
    );
    (outcome, ms(started))
}

/// The angular resolution (degrees) at which symmetry is judged. The outline's shape is
/// known only so well (a 2 % error in its axis ratio moves parts by up to 0.6°): thin parts
/// such as spokes, a degree or two wide, would then no longer overlap their look-alikes
/// although the object is as symmetric as ever.
const SYMMETRY_RESOLUTION_DEG: f64 = 1.0;

/// Most copies a fine symmetry is judged for: a bicycle wheel's 36 spokes and more, while a
/// copy still spans several of the judging grid's samples.
const MAX_FINE_SYMMETRY: u32 = 48;
/// How far a fine symmetry's copies must stand out from what lies halfway between them (see
/// [`between_copies_score`]): a picture that matches itself at every turn (a rotor blurred
/// all round, a plain disc) would pass every fine symmetry, and the largest would win. The
/// thin spokes of the synthetic wheels read 0.7 or more.
const FINE_SYMMETRY_CONTRAST: f64 = 0.5;
/// The score a fine symmetry must pass, below [`SYMMETRY_THRESHOLD`]: thin spokes, a degree
/// wide, lose part of their match to the outline's error (an 18-spoke wheel over a busy
/// scene scored 0.6–0.7), and a copy that stands out from between the copies is already
/// more than a chance match.
const FINE_SYMMETRY_THRESHOLD: f64 = 0.6;

/// The object's symmetry judged on `correlations` (each with its best match at index 0),
/// smoothed to [`SYMMETRY_RESOLUTION_DEG`]: the largest k (2..=8) whose k-fold symmetry score
/// passes in any of them, else 1; or a finer one (up to [`MAX_FINE_SYMMETRY`]) that passes
/// [`FINE_SYMMETRY_THRESHOLD`] and stands out from between its copies, where it is a multiple
/// of that k (a wheel's 28 spokes read 7-fold among the few).
fn symmetry_order(correlations: &[Vec<f64>]) -> u32 {
    let smoothed: Vec<Vec<f64>> = correlations
        .iter()
        .filter(|c| !c.is_empty())
        .map(|correlation| smooth_circular(correlation, SYMMETRY_RESOLUTION_DEG))
        .collect();
    let passes = |c: &[f64], k: u32| symmetry_score(c, k) > SYMMETRY_THRESHOLD;
    let coarse = (2..=8)
        .rev()
        .find(|&k| smoothed.iter().any(|c| passes(c, k)))
        .unwrap_or(1);
    let passes_fine = |c: &[f64], k: u32| {
        let score = symmetry_score(c, k);
        score > FINE_SYMMETRY_THRESHOLD
            && score - between_copies_score(c, k) > FINE_SYMMETRY_CONTRAST
    };
    (9..=MAX_FINE_SYMMETRY)
        .rev()
        .filter(|k| k.is_multiple_of(coarse))
        .find(|&k| smoothed.iter().any(|c| passes_fine(c, k)))
        .unwrap_or(coarse)
}

/// A circular series, each sample summed with its neighbours within `reach_deg`.
fn smooth_circular(series: &[f64], reach_deg: f64) -> Vec<f64> {
    let len = series.len();
    let reach = (reach_deg * len as f64 / 360.0).round() as usize;
    (0..len)
        .map(|i| {
            (i + len - reach..=i + len + reach)
                .map(|j| series[j % len])
                .sum()
        })
        .collect()
}

/// A circular correlation turned so that its best match stands at index 0.
fn about_best(mut correlation: Vec<f64>) -> Vec<f64> {
    let best = (0..correlation.len())
        .max_by(|&a, &b| correlation[a].total_cmp(&correlation[b]))
        .unwrap_or(0);
    correlation.rotate_left(best);
    correlation
}

/// The correlations of `pairs` (frame indices) over `channels`, each turned about its best
/// match, summed (symmetry is read against index 0, so how many were summed does not matter).
fn mean_about_best(
    cache: &CorrelationCache<'_>,
    pairs: &[(usize, usize)],
    channels: Channels,
) -> Vec<f64> {
    let mut sum: Option<Vec<f64>> = None;
    for &(from, to) in pairs {
        let turned = about_best(cache.channel_correlation(from, to, channels));
        match sum.as_mut() {
            None => sum = Some(turned),
            Some(s) => s.iter_mut().zip(turned).for_each(|(a, b)| *a += b),
        }
    }
    sum.unwrap_or_default()
}

/// Symmetry, then the speed hypotheses over `window` (indices into `times`, the differences'
/// times), best first.
pub(super) fn run_polar(
    cache: &mut CorrelationCache<'_>,
    times: &[f64],
    window: Range<usize>,
    options: &MeasureOptions,
) -> PolarOutcome {
    // Symmetry from a few frames: each one's correlation with itself, and for the grey
    // picture with the next frame about their best match too. A rotor over a static
    // background shows its blades' edges against what lies behind them, so its own look-alike
    // turns match less well than no turn at all (a 3-blade fan over a mottled wall scored
    // 3-fold 0.62 against a threshold of 0.75), while against the next frame every look-alike
    // match is about as good as the best (0.89). The full picture is judged on itself alone:
    // the next frame's best match is weaker than a frame's with itself, and a coloured mark
    // would then cost its look-alikes too little to show (real spinners with coloured
    // markers read 3-fold).
    let sample: Vec<usize> = window.clone().step_by((window.len() / 6).max(1)).collect();
    let own: Vec<(usize, usize)> = sample.iter().map(|&i| (i, i)).collect();
    let next: Vec<(usize, usize)> = sample
        .iter()
        .filter(|&&i| i + 1 < window.end)
        .map(|&i| (i, i + 1))
        .collect();
    let symmetry_gray = symmetry_order(&[
        mean_about_best(cache, &own, Channels::Luma),
        mean_about_best(cache, &next, Channels::Luma),
    ]);
    let symmetry_full = symmetry_order(&[mean_about_best(cache, &own, Channels::All)]);
    let fold_order = options.blade_count.unwrap_or(symmetry_gray).max(1);
    let fold_deg = 360.0 / fold_order as f64;

    let starts = initial_rates(cache, times, window.clone(), fold_deg);
    let lag1: Vec<f64> = (window.start..window.end - 1)
        .map(|i| {
            polar::peaks(cache.get(i, i + 1), 1, 1.0)
                .first()
                .map(|p| p.score)
                .unwrap_or(0.0)
        })
        .collect();
    let lag1_score = median(&lag1).unwrap_or(0.0);
    let mut hypotheses: Vec<Hypothesis> = Vec::new();
    for (rate, _) in starts {
        if let Some(h) = follow(cache, times, window.clone(), rate, fold_deg) {
            // Different starts often converge on one speed: keep the best of each.
            let duplicate = hypotheses.iter_mut().find(|o| {
                (o.model.omega - h.model.omega).abs() <= 0.01 * h.model.omega.abs().max(1.0)
            });
            match duplicate {
                Some(existing) if existing.score >= h.score => {}
                Some(existing) => *existing = h,
                None => hypotheses.push(h),
            }
        }
    }
    hypotheses.sort_by(|a, b| b.score.total_cmp(&a.score));
    for h in &hypotheses {
        tracing::debug!(
            rpm = h.model.omega / 6.0,
            score = h.score,
            pairs = h.pairs.len(),
            "polar hypothesis"
        );
    }
    tracing::debug!(
        symmetry_gray,
        symmetry_full,
        fold_deg,
        lag1_score,
        "polar symmetry"
    );
    PolarOutcome {
        hypotheses,
        fold_deg,
        symmetry_gray,
        symmetry_full,
        lag1_score,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A correlation with its best match at index 0 and a peak `width_deg` wide every
    /// 360/k degrees, over 512 samples.
    fn copies(k: usize, width_deg: f64) -> Vec<f64> {
        matched_copies(k, width_deg, 1.0)
    }

    /// The same, each turned copy matching only `matched` as well as no turn.
    fn matched_copies(k: usize, width_deg: f64, matched: f64) -> Vec<f64> {
        let len = 512;
        let fold = 360.0 / k as f64;
        (0..len)
            .map(|i| {
                let deg = 360.0 * i as f64 / len as f64;
                let off = (deg % fold).min(fold - deg % fold);
                let copy = if deg < 0.5 * fold || deg > 360.0 - 0.5 * fold {
                    1.0
                } else {
                    matched
                };
                if off <= 0.5 * width_deg { copy } else { 0.0 }
            })
            .collect()
    }

    #[test]
    fn symmetry_is_judged_past_eight_copies_where_they_stand_out() {
        // Spokes 2° wide, 28 and 36 of them; 5 blades.
        assert_eq!(symmetry_order(&[copies(28, 2.0)]), 28);
        assert_eq!(symmetry_order(&[copies(36, 2.0)]), 36);
        assert_eq!(symmetry_order(&[copies(5, 10.0)]), 5);
        // Thin spokes whose copies match a little less (the outline's error) still count past
        // eight; not so among the few, whose copies stand out less.
        assert_eq!(symmetry_order(&[matched_copies(18, 2.0, 0.65)]), 18);
        assert_eq!(symmetry_order(&[matched_copies(6, 2.0, 0.65)]), 1);
        // A picture that matches itself at every turn passes every symmetry, but no fine
        // one stands out: the largest of the few.
        assert_eq!(symmetry_order(&[vec![1.0; 512]]), 8);
        // One match only: no symmetry.
        assert_eq!(symmetry_order(&[copies(1, 1.0)]), 1);
    }
}

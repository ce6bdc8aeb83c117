//! From frame-to-frame rotations to a speed: multi-lag unwrapping of the polar correlation,
//! per-frame angles, fits against the frame timestamps, the speed profile, and the
//! candidate speeds a symmetric or aliased clip allows.

use std::collections::HashMap;
use std::ops::Range;

use nalgebra::{DMatrix, DVector};

use super::polar::{
    Channels, Peak, PolarCorrelator, PolarSpectra, degrees_per_bin, peak_near, peaks,
};
use super::stats::{median, poly_fit};
use super::types::ProfilePoint;

/// A pair of frames' measured rotation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairRotation {
    pub from: usize,
    pub to: usize,
    /// Unwrapped rotation in degrees (signed).
    pub degrees: f64,
    pub score: f64,
}

/// Lazily computed correlations between frames, shared by every hypothesis.
pub struct CorrelationCache<'a> {
    correlator: &'a PolarCorrelator,
    spectra: &'a [PolarSpectra],
    cache: HashMap<(usize, usize), Vec<f64>>,
}

impl<'a> CorrelationCache<'a> {
    pub fn new(correlator: &'a PolarCorrelator, spectra: &'a [PolarSpectra]) -> Self {
        Self {
            correlator,
            spectra,
            cache: HashMap::new(),
        }
    }

    pub fn get(&mut self, from: usize, to: usize) -> &[f64] {
        let (correlator, spectra) = (self.correlator, self.spectra);
        self.cache
            .entry((from, to))
            .or_insert_with(|| correlator.correlate(&spectra[from], &spectra[to]))
    }

    /// Works out the pairs not yet known, spread over the cores.
    pub fn prefetch(&mut self, pairs: &[(usize, usize)]) {
        let missing: Vec<(usize, usize)> = pairs
            .iter()
            .copied()
            .filter(|pair| !self.cache.contains_key(pair))
            .collect();
        let (correlator, spectra) = (self.correlator, self.spectra);
        let correlations = super::parallel::map(&missing, |&(from, to)| {
            correlator.correlate(&spectra[from], &spectra[to])
        });
        self.cache.extend(missing.into_iter().zip(correlations));
    }

    /// How well luma alone and colour alone agree with a hypothesis: the mean correlations of
    /// (up to [`COLOUR_PAIRS`] of) its pairs at the rotation the hypothesis gives them. Grey
    /// look-alikes of a marked object agree equally in luma, but only the true one in colour.
    pub fn channel_agreement(&self, hypothesis: &Hypothesis) -> ChannelAgreement {
        let pairs = &hypothesis.pairs;
        if pairs.is_empty() {
            return ChannelAgreement::default();
        }
        let stride = pairs.len().div_ceil(COLOUR_PAIRS);
        let chosen: Vec<&PairRotation> = pairs.iter().step_by(stride).collect();
        let (correlator, spectra) = (self.correlator, self.spectra);
        let at_rotation = |p: &PairRotation, channels: Channels| {
            let correlation =
                correlator.correlate_channels(&spectra[p.from], &spectra[p.to], channels);
            let per_bin = degrees_per_bin(correlation.len());
            let index = (p.degrees / per_bin).round() as i64;
            correlation[index.rem_euclid(correlation.len() as i64) as usize]
        };
        let scores = super::parallel::map(&chosen, |p| {
            (
                at_rotation(p, Channels::Luma),
                at_rotation(p, Channels::Colour),
            )
        });
        let n = scores.len() as f64;
        ChannelAgreement {
            luma: scores.iter().map(|s| s.0).sum::<f64>() / n,
            colour: scores.iter().map(|s| s.1).sum::<f64>() / n,
        }
    }

    /// The correlation of frame `from` with frame `to` (itself, when they are one) over
    /// `channels` (not kept: symmetry asks once).
    pub fn channel_correlation(&self, from: usize, to: usize, channels: Channels) -> Vec<f64> {
        let spectra = self.spectra;
        self.correlator
            .correlate_channels(&spectra[from], &spectra[to], channels)
    }
}

/// How well a hypothesis's rotations match the frames in luma alone and in colour alone.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ChannelAgreement {
    pub luma: f64,
    pub colour: f64,
}

/// Angle model θ(t) = ω·(t − t_ref) + ½·α·(t − t_ref)² (+ const).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateModel {
    pub t_ref: f64,
    /// Degrees per second at `t_ref`.
    pub omega: f64,
    /// Degrees per second².
    pub alpha: f64,
    /// Standard error of ω.
    pub omega_error: f64,
}

impl RateModel {
    /// Degrees turned from `t0` to `t1`.
    pub fn rotation_between(&self, t0: f64, t1: f64) -> f64 {
        let (a, b) = (t0 - self.t_ref, t1 - self.t_ref);
        self.omega * (b - a) + 0.5 * self.alpha * (b * b - a * a)
    }
}

/// A speed the clip could be turning at, followed through every lag.
#[derive(Debug, Clone, PartialEq)]
pub struct Hypothesis {
    pub model: RateModel,
    pub pairs: Vec<PairRotation>,
    /// Mean correlation over every pair tried (missing peaks count as 0).
    pub score: f64,
}

/// Frame lags used for unwrapping: dense at first, then roughly geometric.
fn lag_schedule(frames: usize) -> Vec<usize> {
    let mut lags = vec![1, 2, 3, 4, 5, 6, 8];
    let mut lag = 8.0f64;
    loop {
        lag *= 1.3;
        let next = lag.round() as usize;
        if next >= frames {
            break;
        }
        if lags.last() != Some(&next) {
            lags.push(next);
        }
    }
    lags.retain(|l| *l < frames);
    lags
}

/// Pairs a colour agreement is judged on at most.
const COLOUR_PAIRS: usize = 32;

/// Smallest correlation that counts as the pattern seen again.
const MIN_PAIR_SCORE: f64 = 0.2;
/// Pairs examined per lag at most (long clips are subsampled evenly).
const PAIRS_PER_LAG: usize = 48;

/// Fits the rate model to pair rotations by weighted least squares.
fn fit_model(
    pairs: &[PairRotation],
    times: &[f64],
    t_ref: f64,
    with_alpha: bool,
) -> Option<RateModel> {
    let unknowns = if with_alpha { 2 } else { 1 };
    if pairs.len() < unknowns + 1 {
        return None;
    }
    let mut normal = DMatrix::<f64>::zeros(unknowns, unknowns);
    let mut rhs = DVector::<f64>::zeros(unknowns);
    let mut rows = Vec::with_capacity(pairs.len());
    for p in pairs {
        let (a, b) = (times[p.from] - t_ref, times[p.to] - t_ref);
        let row = if with_alpha {
            vec![b - a, 0.5 * (b * b - a * a)]
        } else {
            vec![b - a]
        };
        let w = p.score * p.score;
        for i in 0..unknowns {
            rhs[i] += w * row[i] * p.degrees;
            for j in 0..unknowns {
                normal[(i, j)] += w * row[i] * row[j];
            }
        }
        rows.push((row, w));
    }
    let inverse = normal.try_inverse()?;
    let solution = &inverse * rhs;
    let (mut residual, mut weight_sum) = (0.0, 0.0);
    for ((row, w), p) in rows.iter().zip(pairs) {
        let predicted: f64 = row.iter().zip(solution.iter()).map(|(r, s)| r * s).sum();
        residual += w * (p.degrees - predicted).powi(2);
        weight_sum += w;
    }
    let dof = (pairs.len() - unknowns).max(1) as f64;
    // Pairs share frames, so their errors are not independent: count each frame once.
    let variance = residual / weight_sum.max(1e-12) * (pairs.len() as f64 / dof);
    let omega_error = (inverse[(0, 0)] * variance * weight_sum / pairs.len() as f64).sqrt();
    Some(RateModel {
        t_ref,
        omega: solution[0],
        alpha: if with_alpha { solution[1] } else { 0.0 },
        omega_error,
    })
}

/// Follows a hypothesised speed through ever longer lags, re-fitting as it goes, so that
/// long lags (which give precision) are unwrapped with a prediction that is good enough.
pub fn follow(
    cache: &mut CorrelationCache<'_>,
    times: &[f64],
    frames: Range<usize>,
    initial_rate_deg_s: f64,
    fold_deg: f64,
) -> Option<Hypothesis> {
    let n = frames.len();
    if n < 3 {
        return None;
    }
    let t_ref = times[frames.start..frames.end].iter().sum::<f64>() / n as f64;
    let mut model = RateModel {
        t_ref,
        omega: initial_rate_deg_s,
        alpha: 0.0,
        omega_error: initial_rate_deg_s.abs() * 0.05 + 5.0,
    };
    let mut pairs = Vec::new();
    let (mut score_sum, mut tried) = (0.0, 0usize);
    let span = times[frames.end - 1] - times[frames.start];
    for lag in lag_schedule(n) {
        let stride = ((n - lag) / PAIRS_PER_LAG).max(1);
        let lag_pairs: Vec<(usize, usize)> = (frames.start..frames.end - lag)
            .step_by(stride)
            .map(|s| (s, s + lag))
            .collect();
        cache.prefetch(&lag_pairs);
        for (s, t) in lag_pairs {
            let dt = times[t] - times[s];
            let predicted = model.rotation_between(times[s], times[t]);
            // Uncertainty of the prediction, with a floor for the peak's own width; never
            // so wide that a neighbouring symmetric copy of the peak could be taken.
            let tolerance = (4.0 * model.omega_error * dt + 3.0).min(0.4 * fold_deg);
            tried += 1;
            let Some(Peak { shift_deg, score }) = peak_near(cache.get(s, t), predicted, tolerance)
            else {
                continue;
            };
            score_sum += score.max(0.0);
            if score >= MIN_PAIR_SCORE {
                pairs.push(PairRotation {
                    from: s,
                    to: t,
                    degrees: shift_deg,
                    score,
                });
            }
        }
        let lag_time = times[frames.start + lag] - times[frames.start];
        let with_alpha = lag_time > 0.4 * span && pairs.len() > 8;
        if let Some(updated) = fit_model(&pairs, times, t_ref, with_alpha) {
            model = updated;
        }
    }
    (tried > 0).then(|| Hypothesis {
        model,
        pairs,
        score: score_sum / tried as f64,
    })
}

/// Initial speed hypotheses from consecutive frames: the peaks of their summed correlation
/// (and, for a k-fold symmetric object, every symmetric copy of the best peak).
pub fn initial_rates(
    cache: &mut CorrelationCache<'_>,
    times: &[f64],
    frames: Range<usize>,
    fold_deg: f64,
) -> Vec<(f64, f64)> {
    let intervals: Vec<f64> = (frames.start..frames.end - 1)
        .map(|i| times[i + 1] - times[i])
        .collect();
    let Some(dt) = median(&intervals) else {
        return Vec::new();
    };
    let consecutive: Vec<(usize, usize)> =
        (frames.start..frames.end - 1).map(|i| (i, i + 1)).collect();
    cache.prefetch(&consecutive);
    let mut summed: Option<Vec<f64>> = None;
    let mut count = 0usize;
    for i in frames.start..frames.end - 1 {
        // Only regular steps add up coherently.
        if ((times[i + 1] - times[i]) - dt).abs() > 0.25 * dt {
            continue;
        }
        let correlation = cache.get(i, i + 1);
        match summed.as_mut() {
            None => summed = Some(correlation.to_vec()),
            Some(sum) => sum.iter_mut().zip(correlation).for_each(|(s, c)| *s += c),
        }
        count += 1;
    }
    let Some(mut summed) = summed else {
        return Vec::new();
    };
    summed.iter_mut().for_each(|s| *s /= count as f64);
    let found = peaks(&summed, 8, 4.0);
    let Some(best) = found.first().copied() else {
        return Vec::new();
    };
    let mut rates: Vec<(f64, f64)> = found
        .iter()
        .filter(|p| p.score >= 0.3 * best.score.max(0.0))
        .map(|p| (p.shift_deg / dt, p.score))
        .collect();
    if fold_deg < 359.0 {
        let copies = (360.0 / fold_deg).round() as usize;
        for m in 1..copies {
            let shifted = super::stats::wrap_deg(best.shift_deg + m as f64 * fold_deg);
            rates.push((shifted / dt, best.score));
        }
    }
    rates
}

/// Per-frame angles (degrees, frame `frames.start` = 0) that best agree with all the pair
/// rotations: the least-squares solution of θ_to − θ_from = rotation.
pub fn solve_angles(
    pairs: &[PairRotation],
    times: &[f64],
    frames: Range<usize>,
    model: &RateModel,
) -> Vec<f64> {
    let n = frames.len();
    if n < 2 {
        return vec![0.0; n];
    }
    let unknowns = n - 1; // θ of frames start+1 .. end−1
    let mut normal = DMatrix::<f64>::zeros(unknowns, unknowns);
    let mut rhs = DVector::<f64>::zeros(unknowns);
    let index = |frame: usize| (frame > frames.start).then(|| frame - frames.start - 1);
    for p in pairs {
        let w = p.score * p.score;
        let (i, j) = (index(p.from), index(p.to));
        if let Some(j) = j {
            normal[(j, j)] += w;
            rhs[j] += w * p.degrees;
        }
        if let Some(i) = i {
            normal[(i, i)] += w;
            rhs[i] -= w * p.degrees;
        }
        if let (Some(i), Some(j)) = (i, j) {
            normal[(i, j)] -= w;
            normal[(j, i)] -= w;
        }
    }
    // A faint pull towards the fitted model keeps frames that no pair reached defined.
    let t0 = times[frames.start];
    for k in 0..unknowns {
        let frame = frames.start + k + 1;
        let prior = 1e-6;
        normal[(k, k)] += prior;
        rhs[k] += prior * model.rotation_between(t0, times[frame]);
    }
    let solution = normal.cholesky().map(|c| c.solve(&rhs)).unwrap_or_else(|| {
        DVector::from_fn(unknowns, |k, _| {
            model.rotation_between(t0, times[frames.start + k + 1])
        })
    });
    std::iter::once(0.0)
        .chain(solution.iter().copied())
        .collect()
}

/// Mean rate (degrees/second) over a span of frames from their angles, with its standard error.
pub fn window_rate(times: &[f64], angles: &[f64]) -> Option<(f64, f64)> {
    weighted_window_rate(times, angles, &vec![1.0; times.len()])
}

/// [`window_rate`] with each point weighted (relative weights).
pub fn weighted_window_rate(times: &[f64], angles: &[f64], weights: &[f64]) -> Option<(f64, f64)> {
    let (fit, _) = poly_fit(times, angles, weights, 1)?;
    Some((fit.coefficients[1], fit.standard_errors[1]))
}

/// Speed over time from local line fits in windows of `width_s` (at least five frames).
pub fn speed_profile(times: &[f64], angles: &[f64], width_s: f64) -> Vec<ProfilePoint> {
    let n = times.len();
    if n < 5 {
        return Vec::new();
    }
    let mut profile = Vec::new();
    let (first, last) = (times[0], times[n - 1]);
    let mut centre = first + width_s / 2.0;
    while centre <= last - width_s / 2.0 + 1e-9 {
        let members: Vec<usize> = (0..n)
            .filter(|&i| (times[i] - centre).abs() <= width_s / 2.0)
            .collect();
        if members.len() >= 5 {
            let ts: Vec<f64> = members.iter().map(|&i| times[i]).collect();
            let ys: Vec<f64> = members.iter().map(|&i| angles[i]).collect();
            if let Some((rate, error)) = window_rate(&ts, &ys) {
                profile.push(ProfilePoint {
                    t_s: centre,
                    rpm: rate.abs() / 6.0,
                    rpm_uncertainty: error / 6.0,
                });
            }
        }
        centre += width_s / 2.0;
    }
    profile
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lag_schedule_is_increasing_and_bounded() {
        let lags = lag_schedule(100);
        assert_eq!(&lags[..5], &[1, 2, 3, 4, 5]);
        assert!(lags.windows(2).all(|w| w[0] < w[1]));
        assert!(*lags.last().unwrap() < 100);
        assert_eq!(lag_schedule(3), vec![1, 2]);
    }

    #[test]
    fn fit_model_recovers_rate_and_deceleration() {
        let times: Vec<f64> = (0..40).map(|i| i as f64 / 30.0).collect();
        let theta = |t: f64| 600.0 * t - 0.5 * 90.0 * t * t;
        let mut pairs = Vec::new();
        for lag in [1, 3, 10, 30] {
            for s in 0..40 - lag {
                pairs.push(PairRotation {
                    from: s,
                    to: s + lag,
                    degrees: theta(times[s + lag]) - theta(times[s]),
                    score: 0.9,
                });
            }
        }
        let model = fit_model(&pairs, &times, 0.0, true).unwrap();
        assert!((model.omega - 600.0).abs() < 1e-6, "{model:?}");
        assert!((model.alpha + 90.0).abs() < 1e-6, "{model:?}");
    }

    #[test]
    fn solve_angles_reconstructs_a_turn_from_pairs() {
        let times: Vec<f64> = (0..12).map(|i| i as f64 * 0.04).collect();
        let truth: Vec<f64> = times.iter().map(|t| 250.0 * t).collect();
        let mut pairs = Vec::new();
        for lag in [1, 2, 5] {
            for s in 0..12 - lag {
                pairs.push(PairRotation {
                    from: s,
                    to: s + lag,
                    degrees: truth[s + lag] - truth[s],
                    score: 1.0,
                });
            }
        }
        let model = RateModel {
            t_ref: 0.0,
            omega: 200.0,
            alpha: 0.0,
            omega_error: 1.0,
        };
        let angles = solve_angles(&pairs, &times, 0..12, &model);
        for (a, t) in angles.iter().zip(&truth) {
            assert!((a - t).abs() < 1e-4, "{a} vs {t}");
        }
        let (rate, error) = window_rate(&times, &angles).unwrap();
        assert!((rate - 250.0).abs() < 1e-3 && error < 1e-3);
    }

    #[test]
    fn profile_follows_a_slowing_object() {
        let times: Vec<f64> = (0..90).map(|i| i as f64 / 30.0).collect();
        // 120 RPM = 720°/s slowing by 60°/s².
        let angles: Vec<f64> = times.iter().map(|t| 720.0 * t - 30.0 * t * t).collect();
        let profile = speed_profile(&times, &angles, 0.5);
        assert!(profile.len() >= 9);
        for p in &profile {
            let expected = (720.0 - 60.0 * p.t_s) / 6.0;
            assert!((p.rpm - expected).abs() < 0.05, "{p:?} vs {expected}");
        }
    }
}

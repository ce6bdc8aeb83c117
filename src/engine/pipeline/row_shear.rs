//! The rolling shutter's shear, found by how well the frames agree once it is undone.
//!
//! A phone reads its rows one after another, so a turning object is imaged turned a little
//! further on every later row: each frame is the object sheared by the same `u = ω·τ` (the
//! turn during one readout). The frames are then not turned copies of each other, and the
//! polar match between them is pulled: thin parts (spokes, thin blades) each move by their
//! own amount, and the match follows some of them rather than their mean (a 12-spoke wheel at
//! 90 RPM with a 20 ms readout came out 2.6 % slow). Sampled along the shear instead
//! ([`RowShear`]), the frames are turned copies again and agree best.
//!
//! The search walks `u` from no shear in the sense the object turns and keeps the best, only
//! when the frames agree clearly better with it and at the same speed: undoing a shear
//! refines a speed, it never chooses one.

use super::polar_pass::{PolarOutcome, judge_on_window};
use super::timeline::Timeline;
use crate::engine::decode::Readout;
use crate::engine::polar::RowShear;
use crate::engine::rectify::PlaneMap;
use crate::engine::stats::parabolic_peak_offset;
use crate::engine::types::MeasureOptions;

/// The longest readout a phone takes (s): the shear is searched up to the turn the apparent
/// speed makes in it.
const LONGEST_READOUT_S: f64 = 0.04;
/// The first step of the walk, as a readout (s): mid-range for phones.
const PROBE_READOUT_S: f64 = 0.015;
/// Below this many degrees over the longest readout the shear moves the object's parts by
/// under a degree: nothing to undo.
const MIN_SEARCH_DEG: f64 = 2.0;
/// Searched no further: a walk from no shear finds a larger one unreliably (the frames match
/// at no nearby shear), and a wide warp finds chance agreement on a poorly followed clip.
const MAX_SEARCH_DEG: f64 = 30.0;
/// A shear is undone only when the frames agree this much better with it (relative): a
/// global shutter's frames agree best with none, and on a poorly followed clip any warp gains
/// some 10–15 % by chance, while undoing a thin-spoked wheel's shear gains 50–90 %.
const MIN_GAIN: f64 = 0.2;

/// Halvings of the step [`ShearSearch::polish`] makes from half the probe: to an eighth of
/// it, about a degree for a shear of 8°.
const POLISH_HALVINGS: usize = 3;

/// How far (relative) the speed may move when a shear is undone.
const SAME_SPEED: f64 = 0.05;

/// A shear worth undoing.
#[derive(Debug, Clone, Copy)]
pub(super) struct FoundShear {
    pub shear: RowShear,
    /// The speed (deg/s) it was found at.
    rate_deg_s: f64,
}

impl FoundShear {
    /// Whether a hypothesis's speed is the one the shear was found at: undoing a shear
    /// refines the speed, it does not choose it (on a poorly followed clip a warp, or a
    /// geometry judged through it, that happens to favour another hypothesis is no shear).
    pub(super) fn keeps_speed(&self, rate_deg_s: f64) -> bool {
        same_speed(rate_deg_s, self.rate_deg_s)
    }
}

fn same_speed(rate_deg_s: f64, reference_deg_s: f64) -> bool {
    (rate_deg_s - reference_deg_s).abs() <= SAME_SPEED * reference_deg_s.abs()
}

/// What the search judges agreement on: the chosen geometry over the window's frames.
pub(super) struct ShearSearch<'a> {
    pub timeline: &'a Timeline,
    pub options: &'a MeasureOptions,
    pub map: PlaneMap,
    pub radius_px: f64,
    pub readout: Readout,
    /// The best hypothesis's score and speed (deg/s) with no shear undone.
    pub unsheared_score: f64,
    pub rate_deg_s: f64,
}

/// One judging pass with a shear undone.
struct Trial {
    turn_deg: f64,
    /// The best hypothesis's score; 0 when it is another speed than the one the search
    /// started from (see [`FoundShear::keeps_speed`]).
    score: f64,
    outcome: PolarOutcome,
}

impl ShearSearch<'_> {
    /// The shear to undo, with the polar pass judged with it undone, when the frames agree
    /// clearly better with it.
    pub(super) fn run(&self) -> Option<(FoundShear, PolarOutcome)> {
        let reach = (self.rate_deg_s.abs() * LONGEST_READOUT_S).min(MAX_SEARCH_DEG);
        if !(reach >= MIN_SEARCH_DEG && self.unsheared_score > 0.0) {
            return None;
        }
        // The shear turns the way the object does: the frames' own sense is searched (an
        // object that turns against its apparent motion, past the sampling limit, is left to
        // the decision's shutter cue).
        let probe = (self.rate_deg_s * PROBE_READOUT_S).clamp(-reach, reach);
        let mut best = self.trial(probe);
        if best.score <= self.unsheared_score {
            return None;
        }
        let mut samples = vec![(0.0, self.unsheared_score), (best.turn_deg, best.score)];
        // Walk on in steps of the probe while the agreement grows.
        while best.turn_deg.abs() + probe.abs() <= reach + 1e-9 {
            let trial = self.trial(best.turn_deg + probe);
            samples.push((trial.turn_deg, trial.score));
            if trial.score <= best.score {
                break;
            }
            best = trial;
        }
        if let Some(u) = parabola_vertex(&samples, best.turn_deg, probe) {
            let trial = self.trial(u);
            if trial.score > best.score {
                best = trial;
            }
        }
        let worth_undoing = |t: &Trial| t.score >= self.unsheared_score * (1.0 + MIN_GAIN);
        if worth_undoing(&best) {
            best = self.polish(best, probe, reach);
        }
        tracing::debug!(
            turn_deg = best.turn_deg,
            score = best.score,
            unsheared = self.unsheared_score,
            "row shear"
        );
        let found = FoundShear {
            shear: self.shear(best.turn_deg),
            rate_deg_s: self.rate_deg_s,
        };
        worth_undoing(&best).then_some((found, best.outcome))
    }

    /// The shear placed by halving steps about `best`: thin parts make the agreement peak
    /// sharply (a spoke a degree or two wide matches its look-alikes only within about that),
    /// which the parabola through samples a probe apart places only roughly (a 12-spoke
    /// wheel's 10.8° read as the 8.1° probe, and its 12-fold look-alikes were lost).
    fn polish(&self, mut best: Trial, probe: f64, reach: f64) -> Trial {
        let mut step = probe.abs() / 2.0;
        for _ in 0..POLISH_HALVINGS {
            let tries = [best.turn_deg + step, best.turn_deg - step];
            // Within the searched range, in the sense the object turns.
            for u in tries
                .into_iter()
                .filter(|u| u * probe > 0.0 && u.abs() <= reach)
            {
                let trial = self.trial(u);
                if trial.score > best.score {
                    best = trial;
                    break;
                }
            }
            step /= 2.0;
        }
        best
    }

    fn shear(&self, turn_deg: f64) -> RowShear {
        RowShear {
            readout: self.readout,
            turn_deg,
        }
    }

    /// The window's frames judged with shear `turn_deg` undone.
    fn trial(&self, turn_deg: f64) -> Trial {
        let shear = Some(self.shear(turn_deg));
        let (outcome, _) =
            judge_on_window(self.timeline, self.map, self.radius_px, shear, self.options);
        let score = outcome
            .hypotheses
            .first()
            .filter(|h| same_speed(h.model.omega, self.rate_deg_s))
            .map_or(0.0, |h| h.score);
        Trial {
            turn_deg,
            score,
            outcome,
        }
    }
}

/// The vertex of the parabola through the best sample and its neighbours one `step` either
/// side, when all three were sampled and the best is a peak between them.
fn parabola_vertex(samples: &[(f64, f64)], best_u: f64, step: f64) -> Option<f64> {
    let step = step.abs();
    let at = |u: f64| {
        samples
            .iter()
            .find(|(v, _)| (v - u).abs() < 1e-6 * step.max(1.0))
            .map(|s| s.1)
    };
    let (below, here, above) = (at(best_u - step)?, at(best_u)?, at(best_u + step)?);
    let peaked = below - 2.0 * here + above < 0.0;
    peaked.then(|| best_u + step * parabolic_peak_offset(below, here, above))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_parabola_through_three_samples_peaks_at_its_vertex() {
        // s(u) = 1 − (u − 7)²/100 sampled at 0, 5 and 10.
        let s = |u: f64| 1.0 - (u - 7.0) * (u - 7.0) / 100.0;
        let samples = [(0.0, s(0.0)), (5.0, s(5.0)), (10.0, s(10.0))];
        let vertex = parabola_vertex(&samples, 5.0, 5.0).unwrap();
        assert!((vertex - 7.0).abs() < 1e-9, "{vertex}");
        // A neighbour missing, or no peak: nothing.
        assert_eq!(parabola_vertex(&samples[..2], 5.0, 5.0), None);
        let rising = [(0.0, 0.0), (5.0, 1.0), (10.0, 2.0)];
        assert_eq!(parabola_vertex(&rising, 5.0, 5.0), None);
    }
}

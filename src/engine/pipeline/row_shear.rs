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
//! when the frames agree clearly better with it and at the same speed (or a look-alike's,
//! which the frames cannot tell from it): undoing a shear refines a speed, it never chooses
//! one the frames tell apart. The one exception is a shear so large that the
//! unsheared frames' speed is itself far off, found on a grid ([`ShearSearch::scan`]): it is
//! kept only where the frames agree twice as well and well with it undone, and then their
//! speed with it undone is the one measured.

use super::MIN_FRAMES;
use super::decision::near_limit;
use super::polar_pass::{PolarOutcome, judge_on_frames};
use super::timeline::Timeline;
use crate::engine::alias::apparent_step;
use crate::engine::decode::Readout;
use crate::engine::image::Frame;
use crate::engine::polar::RowShear;
use crate::engine::rectify::PlaneMap;
use crate::engine::shutter::Shear;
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

/// The step (degrees over a readout) of [`ShearSearch::run_far`]'s walk, and how far it
/// goes: a fan at 1500 RPM read out over 13 ms. A walk from no shear does reach that far
/// where the shear is real: undoing part of it already makes the frames agree better.
const FAR_STEP_DEG: f64 = 12.0;
const MAX_FAR_DEG: f64 = 120.0;
/// How far [`ShearSearch::scan`] looks: a spinner at 1000 RPM read out over 30 ms.
const MAX_SCAN_DEG: f64 = 180.0;
/// Frames the scan's grid is judged on: the fewest a measurement takes.
const SCAN_FRAMES: usize = MIN_FRAMES;
/// A shear beyond the frames' own speed is undone only when the frames agree this much better
/// with it: it is the decision's evidence that the object turns faster than they show (a
/// fan at 400 RPM, 30 fps, 15 ms readout gains 110 %, one at 620 RPM and 10 ms 30 %).
const MIN_FAR_GAIN: f64 = 0.25;

/// A shear beyond the frames' own speed counts only when the frames agree at least this well
/// with it undone (0.81–0.92 on synthetic fans read out over 10–30 ms; a tissue pack filmed by
/// a phone, poorly followed at 0.43, agreed 0.46 with a chance shear the wrong way round).
const MIN_FAR_AGREEMENT: f64 = 0.6;
/// What a shear found on the scan's grid must reach: twice the unsheared agreement, and
/// 0.8 at least (textured discs read out over 10–20 ms agreed 0.97–0.98 with theirs undone).
const MIN_SCAN_GAIN: f64 = 1.0;
const MIN_SCAN_AGREEMENT: f64 = 0.8;
/// A walk's best is polished only when it agrees within this much (relative) of what it
/// needs: polishing moves a parabola-placed shear's agreement by about a per cent (0.461 to
/// 0.464 on that tissue pack), and its six trials are the far walk's dearest part.
const POLISH_REACH: f64 = 0.1;

/// Relative standard error of a shear found by agreement, as the decision's cue.
const CUE_ERROR: f64 = 0.15;

/// Halvings of the step [`ShearSearch::polish`] makes from half the probe: to an eighth of
/// it, about a degree for a shear of 8°.
const POLISH_HALVINGS: usize = 3;

/// How far (relative) the speed may move when a shear is undone: within the frames' own
/// speed, and beyond it (a heavy shear makes the frames' apparent speed itself a few per
/// cent off: a fan at 400 RPM read over 30 ms showed 46 RPM for 50 until the shear was
/// undone).
const SAME_SPEED: f64 = 0.05;
const FAR_SAME_SPEED: f64 = 0.15;

/// What a walk needs of a shear: how much better the frames must agree with it, how well at
/// least, and how far the speed may move.
#[derive(Debug, Clone, Copy)]
struct Terms {
    min_gain: f64,
    min_score: f64,
    same_speed: f64,
}

const OWN_TERMS: Terms = Terms {
    min_gain: MIN_GAIN,
    min_score: 0.0,
    same_speed: SAME_SPEED,
};
/// A shear found on the scan's grid may show the frames at another speed than unsheared
/// (see [`ShearSearch::scan`]), so it must make them agree far better, and well.
const SCAN_TERMS: Terms = Terms {
    min_gain: MIN_SCAN_GAIN,
    min_score: MIN_SCAN_AGREEMENT,
    same_speed: f64::INFINITY,
};
const FAR_TERMS: Terms = Terms {
    min_gain: MIN_FAR_GAIN,
    min_score: MIN_FAR_AGREEMENT,
    same_speed: FAR_SAME_SPEED,
};

/// A shear worth undoing.
#[derive(Debug, Clone)]
pub(super) struct FoundShear {
    pub shear: RowShear,
    /// The speed (deg/s) it was found at, with its look-alikes, and how far (relative) a
    /// speed may lie from one of them to be that speed.
    speed: SameSpeed,
    /// Found at the speed the frames show with it undone ([`ShearSearch::scan`]), which may
    /// lie far from the unsheared one.
    pub sets_speed: bool,
}

impl FoundShear {
    /// Whether a hypothesis's speed is the one the shear was found at: undoing a shear
    /// refines the speed, it does not choose it (on a poorly followed clip a warp, or a
    /// geometry judged through it, that happens to favour another hypothesis is no shear).
    pub(super) fn keeps_speed(&self, rate_deg_s: f64) -> bool {
        self.speed.holds(rate_deg_s)
    }

    /// The shear as the decision's evidence of the object's true turn, with an error whose
    /// three times cover where the frames agree best against the true shear (3–7 % over on
    /// synthetic fans read out over 10–30 ms at 640×480, 19–27 % over at 320×320).
    pub(super) fn cue(&self) -> Shear {
        Shear {
            readout_turn_deg: self.shear.turn_deg,
            error_deg: CUE_ERROR * self.shear.turn_deg.abs(),
        }
    }
}

/// The speed a shear search started from, and the speeds the frames could not tell from it
/// (its look-alikes: see [`ShearSearch::look_alike_rates`]).
#[derive(Debug, Clone)]
struct SameSpeed {
    rates_deg_s: Vec<f64>,
    /// How far (relative) a speed may lie from one of them to be that one.
    tolerance: f64,
}

impl SameSpeed {
    fn holds(&self, rate_deg_s: f64) -> bool {
        self.rates_deg_s
            .iter()
            .any(|r| (rate_deg_s - r).abs() <= self.tolerance * r.abs())
    }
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
    /// The speeds (deg/s) of the other hypotheses that scored as well as the best one, less
    /// [`super::decision::LOOK_ALIKE_MARGIN`]: a symmetric object's turned copies, a fold a
    /// frame apart, among which the polar pass ranks by little more than chance (a 3-blade
    /// fan at 469 RPM, 30 fps, read out over 33 ms, scored -731, -131 and 469 RPM within
    /// 0.05 of each other; with its shear undone 469 came first, and the shear was dropped
    /// for not keeping -731). Undoing a shear may pick among them: choosing among them is
    /// the decision's work, and the shear is one of its cues.
    pub look_alike_rates: Vec<f64>,
    /// The period (degrees) within which the frames cannot tell turns apart.
    pub fold_deg: f64,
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
        // [`Self::run_far`]).
        let probe = (self.rate_deg_s * PROBE_READOUT_S).clamp(-reach, reach);
        let best = self.walk(probe, reach, OWN_TERMS.same_speed)?;
        let (found, best) = self.settle(best, probe, reach, OWN_TERMS)?;
        Some((found, best.outcome))
    }

    /// The shear of an object turning faster than its frames show, either way round (past
    /// its sampling limit a fan's slow apparent turn may run against its true one): walked in
    /// fixed steps both ways, up to the turn of a fast object over a long readout. Only a
    /// shear the frames agree with far better counts (see [`MIN_FAR_GAIN`]).
    pub(super) fn run_far(&self) -> Option<(FoundShear, PolarOutcome)> {
        if self.unsheared_score.is_nan() || self.unsheared_score <= 0.0 {
            return None;
        }
        let walked = [FAR_STEP_DEG, -FAR_STEP_DEG]
            .into_iter()
            .filter_map(|probe| {
                let best = self.walk(probe, MAX_FAR_DEG, FAR_TERMS.same_speed)?;
                Some((probe, best))
            })
            .max_by(|a, b| a.1.score.total_cmp(&b.1.score));
        if let Some((probe, best)) = walked
            && let Some((found, best)) = self.settle(best, probe, MAX_FAR_DEG, FAR_TERMS)
        {
            return Some((found, best.outcome));
        }
        self.scan()
    }

    /// The best shear on a grid of fixed steps both ways, for where a walk from no shear
    /// finds none: a fine texture matches itself only near its true shear (a textured disc
    /// at 1080 RPM read out over 20 ms agreed 0.11 unsheared, 0.12 with 12° undone and 0.97
    /// with its 130°), so agreement does not grow on the way there. The grid is judged on the
    /// window's first few frames (the peak stands out as clearly there), its best on them all.
    /// Only where the frames' step leaves the alias open (see [`near_limit`]), which the
    /// shear then decides: elsewhere the grid's 30 judgings would cost
    /// a real clip an eighth of its time for a shear the frames already settle without.
    fn scan(&self) -> Option<(FoundShear, PolarOutcome)> {
        let step = apparent_step(self.rate_deg_s, self.timeline.frame_interval, self.fold_deg);
        if !near_limit(step, self.fold_deg)
            || self.unsheared_score * (1.0 + SCAN_TERMS.min_gain) > 1.0
        {
            return None;
        }
        let frames = self.timeline.window_frames();
        let n = SCAN_FRAMES.min(frames.len());
        let first = (&frames[..n], &self.timeline.window_diff_times()[..n - 1]);
        let steps = (MAX_SCAN_DEG / FAR_STEP_DEG).round() as i32;
        let (best_u, _) = (-steps..=steps)
            .filter(|&i| i != 0)
            .map(|i| {
                let u = f64::from(i) * FAR_STEP_DEG;
                (u, self.trial_on(first, u, SCAN_TERMS.same_speed).score)
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))?;
        let best = self.trial(best_u, SCAN_TERMS.same_speed);
        let probe = FAR_STEP_DEG.copysign(best_u);
        let (found, best) = self.settle(best, probe, MAX_SCAN_DEG, SCAN_TERMS)?;
        // The speed is the one the frames show with the shear undone: a shear this large
        // pulls their unsheared turn far (the 1080 RPM disc at 1280×720 showed 933 RPM
        // backwards for 720).
        let rate_deg_s = best.outcome.hypotheses.first()?.model.omega;
        let found = FoundShear {
            speed: SameSpeed {
                rates_deg_s: vec![rate_deg_s],
                tolerance: FAR_SAME_SPEED,
            },
            sets_speed: true,
            ..found
        };
        Some((found, best.outcome))
    }

    /// The best shear walking from none in steps of `probe` while the agreement grows (up to
    /// `reach`), placed by a parabola through its neighbours; `None` when the first step
    /// already agrees less than no shear. `same_speed`: see [`Self::trial`].
    fn walk(&self, probe: f64, reach: f64, same_speed: f64) -> Option<Trial> {
        let mut best = self.trial(probe, same_speed);
        if best.score <= self.unsheared_score {
            return None;
        }
        let mut samples = vec![(0.0, self.unsheared_score), (best.turn_deg, best.score)];
        while best.turn_deg.abs() + probe.abs() <= reach + 1e-9 {
            let trial = self.trial(best.turn_deg + probe, same_speed);
            samples.push((trial.turn_deg, trial.score));
            if trial.score <= best.score {
                break;
            }
            best = trial;
        }
        if let Some(u) = parabola_vertex(&samples, best.turn_deg, probe) {
            let trial = self.trial(u, same_speed);
            if trial.score > best.score {
                best = trial;
            }
        }
        Some(best)
    }

    /// The walk's best, polished, when the frames agree clearly better with it (and nearly as
    /// well as the terms ask at least).
    fn settle(
        &self,
        best: Trial,
        probe: f64,
        reach: f64,
        terms: Terms,
    ) -> Option<(FoundShear, Trial)> {
        let gains = |t: &Trial| t.score >= self.unsheared_score * (1.0 + terms.min_gain);
        let worth_undoing = |t: &Trial| gains(t) && t.score >= terms.min_score;
        let best = if gains(&best) && best.score >= terms.min_score * (1.0 - POLISH_REACH) {
            self.polish(best, probe, reach, terms.same_speed)
        } else {
            best
        };
        tracing::debug!(
            turn_deg = best.turn_deg,
            score = best.score,
            unsheared = self.unsheared_score,
            "row shear"
        );
        let found = FoundShear {
            shear: self.shear(best.turn_deg),
            speed: self.same_speed(terms.same_speed),
            sets_speed: false,
        };
        worth_undoing(&best).then_some((found, best))
    }

    /// The shear placed by halving steps about `best`: thin parts make the agreement peak
    /// sharply (a spoke a degree or two wide matches its look-alikes only within about that),
    /// which the parabola through samples a probe apart places only roughly (a 12-spoke
    /// wheel's 10.8° read as the 8.1° probe, and its 12-fold look-alikes were lost).
    fn polish(&self, mut best: Trial, probe: f64, reach: f64, same_speed: f64) -> Trial {
        let mut step = probe.abs() / 2.0;
        for _ in 0..POLISH_HALVINGS {
            let tries = [best.turn_deg + step, best.turn_deg - step];
            // Within the searched range, in the sense the object turns.
            for u in tries
                .into_iter()
                .filter(|u| u * probe > 0.0 && u.abs() <= reach)
            {
                let trial = self.trial(u, same_speed);
                if trial.score > best.score {
                    best = trial;
                    break;
                }
            }
            step /= 2.0;
        }
        best
    }

    /// The search's speed and its look-alikes, within `tolerance` (relative).
    fn same_speed(&self, tolerance: f64) -> SameSpeed {
        let mut rates_deg_s = vec![self.rate_deg_s];
        rates_deg_s.extend(&self.look_alike_rates);
        SameSpeed {
            rates_deg_s,
            tolerance,
        }
    }

    fn shear(&self, turn_deg: f64) -> RowShear {
        RowShear {
            readout: self.readout,
            turn_deg,
        }
    }

    /// The window's frames judged with shear `turn_deg` undone; the best hypothesis counts
    /// only within `same_speed` (relative) of the search's speed.
    fn trial(&self, turn_deg: f64, same_speed: f64) -> Trial {
        self.trial_on(self.timeline.window_with_diff_times(), turn_deg, same_speed)
    }

    /// [`Self::trial`] on `frames`, with `times` those of their differences.
    fn trial_on(&self, frames: (&[Frame], &[f64]), turn_deg: f64, same_speed: f64) -> Trial {
        let shear = Some(self.shear(turn_deg));
        let (outcome, _) = judge_on_frames(frames, self.map, self.radius_px, shear, self.options);
        let same = self.same_speed(same_speed);
        let score = outcome
            .hypotheses
            .first()
            .filter(|h| same.holds(h.model.omega))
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
    fn a_look_alike_of_the_searched_speed_counts_as_that_speed() {
        // A 3-blade fan at 30 fps searched from -731 RPM, 469 RPM scoring as well.
        let same = SameSpeed {
            rates_deg_s: vec![-731.0 * 6.0, 469.0 * 6.0],
            tolerance: 0.15,
        };
        assert!(same.holds(-700.0 * 6.0));
        assert!(same.holds(480.0 * 6.0));
        // Another copy that did not score as well, or a look-alike's speed the other way.
        assert!(!same.holds(-131.0 * 6.0));
        assert!(!same.holds(-469.0 * 6.0));
        assert!(!same.holds(600.0 * 6.0));
    }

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

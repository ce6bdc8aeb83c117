//! Which outline and axis image the polar method measures with: candidates from the swept
//! region, the trajectories and the axis searches, judged by how well the frames agree.

use std::time::Instant;

use super::decision::LOOK_ALIKE_MARGIN;
use super::polar_pass::{MEASURING_DETAIL, PolarOutcome, judge_on_window, polar_spectra};
use super::row_shear::{FoundShear, ShearSearch};
use super::timeline::Timeline;
use super::tracks::{TracksOutcome, tracks_geometry};
use super::{FACE_ON_RATIO, Timings, ms};
use crate::engine::decode::Readout;
use crate::engine::locate::SweptRegion;
use crate::engine::polar::{PolarCorrelator, PolarSpectra, RowShear};
use crate::engine::rectify::PlaneMap;
use crate::engine::refine::{geometry_by_agreement, refine_axis};
use crate::engine::shutter::Shear;
use crate::engine::types::{EllipseParams, MeasureOptions};

/// The winning geometry with its whole-clip polar spectra (measuring detail).
pub(super) struct ChosenGeometry {
    pub outline: EllipseParams,
    /// Image of the rotation axis, working pixels.
    pub axis: (f64, f64),
    pub map: PlaneMap,
    pub correlator: PolarCorrelator,
    pub spectra: Vec<PolarSpectra>,
    /// The rolling shutter's shear the spectra undo, when one was found.
    pub shear: Option<RowShear>,
    /// That shear as evidence of the true turn, when it was found beyond the frames' own
    /// speed (see [`ShearSearch::run_far`]).
    pub shear_cue: Option<Shear>,
}

/// A shear beyond the frames' own speed counts when the frames agree this much better
/// (relative) with it undone than with any geometry judged without it.
const MIN_FAR_EDGE: f64 = 0.05;

/// A shear found beyond the frames' own speed, with the geometry it was found on judged
/// with it undone.
struct FarShear {
    found: FoundShear,
    attempt: GeometryAttempt,
}

/// One geometry's polar pass.
struct GeometryAttempt {
    outline: EllipseParams,
    axis: (f64, f64),
    map: PlaneMap,
    score: f64,
    outcome: PolarOutcome,
}

impl GeometryAttempt {
    fn new(outline: EllipseParams, axis: (f64, f64), map: PlaneMap, outcome: PolarOutcome) -> Self {
        Self {
            outline,
            axis,
            map,
            score: outcome.hypotheses.first().map_or(0.0, |h| h.score),
            outcome,
        }
    }

    /// The best hypothesis's speed, deg/s: rough (judged coarsely) but enough to choose frame
    /// pairs and count turns.
    fn rough_rate(&self) -> Option<f64> {
        self.outcome.hypotheses.first().map(|h| h.model.omega)
    }

    /// The speeds (deg/s) of the hypotheses after the best that score as well as it, less
    /// [`LOOK_ALIKE_MARGIN`].
    fn look_alike_rates(&self) -> Vec<f64> {
        self.outcome
            .hypotheses
            .iter()
            .skip(1)
            .filter(|h| h.score >= self.score - LOOK_ALIKE_MARGIN)
            .map(|h| h.model.omega)
            .collect()
    }
}

/// Judges candidate geometries on the window's frames and keeps the best.
struct Judge<'a> {
    timeline: &'a Timeline,
    options: &'a MeasureOptions,
    best: Option<GeometryAttempt>,
    /// Time spent in the polar passes themselves (counted as the angle stage).
    polar_ms: f64,
    /// The rolling shutter's shear undone in every attempt, in the branch that undoes one.
    shear: Option<RowShear>,
}

impl<'a> Judge<'a> {
    /// A judge with nothing tried yet, undoing `shear` in every attempt.
    fn new(timeline: &'a Timeline, options: &'a MeasureOptions, shear: Option<RowShear>) -> Self {
        Self {
            timeline,
            options,
            best: None,
            polar_ms: 0.0,
            shear,
        }
    }

    fn attempt(&mut self, outline: EllipseParams, axis: (f64, f64)) {
        let judging = Instant::now();
        let Some(map) = PlaneMap::from_ellipse_and_axis(&outline, axis) else {
            return;
        };
        // Judged coarsely; the winner is measured finely over the whole clip afterwards.
        let radius = map.plane_radius(&outline);
        let (outcome, polar_ms) =
            judge_on_window(self.timeline, map, radius, self.shear, self.options);
        self.polar_ms += polar_ms;
        let attempt = GeometryAttempt::new(outline, axis, map, outcome);
        tracing::debug!(
            ?outline,
            ?axis,
            score = attempt.score,
            ms = ms(judging),
            "geometry tried"
        );
        self.keep_if_better(attempt);
    }

    fn keep_if_better(&mut self, attempt: GeometryAttempt) {
        if self.best.as_ref().is_none_or(|b| attempt.score > b.score) {
            self.best = Some(attempt);
        }
    }

    /// Over whole turns a slightly wrong outline shape costs nothing, but over part of a turn
    /// it bends the measured angle. A near-round outline may be a face-on view that the
    /// object's thickness or shape stretches: when the window holds less than a turn, judge
    /// the circle too.
    fn try_face_on_circle(&mut self) {
        let window_s = self.timeline.window_span_s();
        let partial_turn_outline = self.best.as_ref().and_then(|b| {
            let rate = b.rough_rate()?;
            let round = b.outline.b > FACE_ON_RATIO * b.outline.a && b.outline.b < b.outline.a;
            (rate.abs() * window_s < 360.0 && round).then_some((b.outline, b.axis))
        });
        if let Some((outline, axis)) = partial_turn_outline {
            let circle = EllipseParams {
                b: outline.a,
                theta: 0.0,
                ..outline
            };
            self.attempt(circle, axis);
        }
    }

    /// The rolling shutter's shear search on the best geometry so far.
    fn shear_search(&self, readout: Option<Readout>) -> Option<ShearSearch<'a>> {
        let best = self.best.as_ref()?;
        Some(ShearSearch {
            timeline: self.timeline,
            options: self.options,
            map: best.map,
            radius_px: best.map.plane_radius(&best.outline),
            readout: readout?,
            unsheared_score: best.score,
            rate_deg_s: best.rough_rate()?,
            look_alike_rates: best.look_alike_rates(),
            fold_deg: best.outcome.fold_deg,
        })
    }

    /// When a shear is found on the best geometry (the frames agree clearly better with it
    /// undone): that geometry with it undone, and the axis searched by agreement from it (a
    /// shear pulls the axis to where sheared frames agree best).
    fn sheared_branch(&self, readout: Option<Readout>) -> Option<(Judge<'a>, FoundShear)> {
        let (found, outcome) = self.shear_search(readout)?.run()?;
        Some(self.branch(found, self.best_undone(outcome)?))
    }

    /// The best geometry so far, judged as `outcome` with a shear undone.
    fn best_undone(&self, outcome: PolarOutcome) -> Option<GeometryAttempt> {
        let best = self.best.as_ref()?;
        Some(GeometryAttempt::new(
            best.outline,
            best.axis,
            best.map,
            outcome,
        ))
    }

    /// A shear beyond the frames' own speed on the best geometry so far (before the axis
    /// searches, which it pulls: a 4-blade fan at 400 RPM read over 15 ms pulled the axis by
    /// 11 % of its radius, and from there the shear no longer showed).
    fn far_shear(&self, readout: Option<Readout>) -> Option<FarShear> {
        let (found, outcome) = self.shear_search(readout)?.run_far()?;
        let attempt = self.best_undone(outcome)?;
        Some(FarShear { found, attempt })
    }

    /// A far shear's branch, when the frames agree well with it undone, and better than with
    /// any geometry judged without it: a warp also makes up for part of a wrong geometry,
    /// which the axis searches then find (a real card's first outline agreed 40 % better
    /// sheared), and on a poorly followed clip it gains by chance.
    fn far_branch(&self, far: Option<FarShear>) -> Option<(Judge<'a>, FoundShear)> {
        let FarShear { found, attempt } = far?;
        let unsheared = self.best.as_ref()?.score;
        let far = attempt.score;
        tracing::debug!(far, unsheared, "shear beyond the frames' speed");
        if far <= unsheared * (1.0 + MIN_FAR_EDGE) {
            return None;
        }
        Some(self.branch(found, attempt))
    }

    /// The geometry a shear was found on (`attempt`, judged with it undone), and the axis
    /// searched by agreement from there.
    fn branch(&self, found: FoundShear, attempt: GeometryAttempt) -> (Judge<'a>, FoundShear) {
        let mut branch = Judge::new(self.timeline, self.options, Some(found.shear));
        branch.keep_if_better(attempt);
        branch.try_agreement();
        (branch, found)
    }

    /// Under perspective the axis does not image at the outline's centre: search it (and
    /// polish the outline) by how well frames agree, starting from the best candidate and its
    /// speed (a rough one will do to choose frame pairs).
    fn try_axis_searches(&mut self) {
        let Some((outline, rate)) = self.best_outline_and_rate() else {
            return;
        };
        let search = Instant::now();
        let concentric = refine_axis(&self.timeline.frames, &outline, rate);
        tracing::debug!(ms = ms(search), "axis by concentricity");
        if let Some(axis) = concentric {
            self.attempt(outline, axis);
        }
        self.try_agreement();
    }

    /// The axis where the frames agree best (with the shear undone, once found: a shear pulls
    /// the axis to where sheared frames agree best).
    fn try_agreement(&mut self) {
        let Some((outline, rate)) = self.best_outline_and_rate() else {
            return;
        };
        let search = Instant::now();
        let agreeing =
            geometry_by_agreement(self.timeline.window_frames(), &outline, rate, self.shear);
        tracing::debug!(ms = ms(search), "axis by agreement");
        if let Some((outline, axis)) = agreeing {
            self.attempt(outline, axis);
        }
    }

    fn best_outline_and_rate(&self) -> Option<(EllipseParams, f64)> {
        let best = self.best.as_ref()?;
        Some((best.outline, best.rough_rate()?))
    }
}

/// The sheared branch's best geometry where it keeps the speed of the unsheared one (see
/// [`FoundShear::keeps_speed`]) or the shear sets the speed, else the unsheared one.
fn unsheared_or_sheared(
    unsheared: GeometryAttempt,
    sheared: Option<(Judge<'_>, FoundShear)>,
) -> (GeometryAttempt, Option<RowShear>) {
    let Some((branch, found)) = sheared else {
        return (unsheared, None);
    };
    let keeps_speed = |a: &GeometryAttempt| a.rough_rate().is_some_and(|r| found.keeps_speed(r));
    match branch.best {
        Some(best) if keeps_speed(&best) && (found.sets_speed || keeps_speed(&unsheared)) => {
            (best, Some(found.shear))
        }
        _ => (unsheared, None),
    }
}

/// Candidate geometries: the swept region's (any speed, but a thick or tilted object's
/// silhouette can be off-centre), its sectors' tips where it is sectors, its outline found
/// again with holes filled (where parts of it flicker faintly), the ellipse through its rim
/// (where it is patchy), the trajectories' common ellipse (exact where points could be
/// followed), and the flicker picture's most concentric one. The polar match itself
/// decides: a wrong centre leaves inner rings that do not enclose the axis, and the frames
/// then agree less. Each candidate is an outline (an imaged circle) and the image of the axis.
pub(super) fn choose_geometry(
    timeline: &Timeline,
    object: Option<EllipseParams>,
    swept: Option<&SweptRegion>,
    tracks: Option<&TracksOutcome>,
    options: &MeasureOptions,
    readout: Option<Readout>,
    timings: &mut Timings,
) -> Option<ChosenGeometry> {
    let mut candidates: Vec<(EllipseParams, (f64, f64))> = Vec::new();
    if let Some(e) = object {
        candidates.push((e, (e.cx, e.cy)));
    }
    if let Some(t) = tracks_geometry(swept, tracks) {
        candidates.push((t, (t.cx, t.cy)));
        if let Some(s) = swept {
            candidates.push((s.ellipse, (t.cx, t.cy)));
        }
    }
    if let Some(tips) = swept.and_then(|s| s.tips) {
        candidates.push((tips, (tips.cx, tips.cy)));
    }
    if let Some(filled) = swept.and_then(|s| s.filled) {
        candidates.push((filled, (filled.cx, filled.cy)));
    }
    if let Some(rim) = swept.and_then(|s| s.rim) {
        candidates.push((rim, (rim.cx, rim.cy)));
    }
    // With many agreeing tracks the object's ellipse is the tracks' own: judge it once.
    candidates.dedup();
    let stage = Instant::now();
    let mut judge = Judge::new(timeline, options, None);
    for (outline, axis) in candidates {
        judge.attempt(outline, axis);
    }
    judge.try_face_on_circle();
    // A shear found before the axis searches (which it pulls) or after them (when only the
    // searched axis shows it) is followed in a branch of its own.
    let early_geometry = judge.best.as_ref().map(|b| (b.outline, b.axis));
    let mut sheared = judge.sheared_branch(readout);
    let far = if sheared.is_none() {
        judge.far_shear(readout)
    } else {
        None
    };
    judge.try_axis_searches();
    // Searched again only where the axis search moved the geometry.
    if sheared.is_none() && judge.best.as_ref().map(|b| (b.outline, b.axis)) != early_geometry {
        sheared = judge.sheared_branch(readout);
    }
    let mut shear_cue = None;
    if sheared.is_none() {
        sheared = judge.far_branch(far);
        shear_cue = sheared.as_ref().map(|(_, found)| found.cue());
    }
    let polar_ms = judge.polar_ms + sheared.as_ref().map_or(0.0, |(b, _)| b.polar_ms);
    timings.insert("rectify", ms(stage) - polar_ms);
    timings.insert("angle", polar_ms);
    let (best, shear) = unsheared_or_sheared(judge.best?, sheared);
    let shear_cue = shear_cue.filter(|_| shear.is_some());
    let started = Instant::now();
    let (correlator, spectra) = polar_spectra(
        best.map,
        best.map.plane_radius(&best.outline),
        &timeline.frames,
        MEASURING_DETAIL,
        shear,
    );
    timings.add("angle", ms(started));
    Some(ChosenGeometry {
        outline: best.outline,
        axis: best.axis,
        map: best.map,
        correlator,
        spectra,
        shear,
        shear_cue,
    })
}

//! Fusion and candidates: which speed is the answer, which other speeds give the same
//! pictures, and whether the data (or a hint) settle it.
//!
//! The polar hypotheses are apparent speeds: a step per frame the correlation can see. For
//! an object that looks the same after `fold` degrees, every speed on the ladder
//! `apparent + n·fold/Δt` gives the same frames. Among those the frames alone settle only a
//! step well inside the sampling limit (a far slower speed than every rival on the ladder);
//! past that a hint, or the motion blur inside a frame, must decide, else the answer is
//! `ambiguous` with the whole ladder as its candidates.

use super::AMBIGUITY_MARGIN;
use super::crosscheck::copies_proven;
use super::polar_pass::PolarOutcome;
use crate::engine::alias::{
    apparent_step, copy_position, generated_order, ladder, lcm, symmetry_from_all_copies,
    symmetry_from_offsets,
};
use crate::engine::angle::TrackRate;
use crate::engine::blur::fold_arc;
use crate::engine::estimate::{ChannelAgreement, Hypothesis};
use crate::engine::shutter::Shear;
use crate::engine::similarity::RepeatPeriod;
use crate::engine::stats::wrap_period;
use crate::engine::types::{
    Candidate, CandidateOrigin, DecidedBy, Flag, MeasureOptions, RpmRange, Status,
};

/// The frames settle the slowest rung when its step is below this fraction of a fold: the
/// next rung then turns more than twice as far per frame the other way. At a third of a fold
/// it turns exactly twice as far, and the two give the same frames: a 4-blade fan at 60°/frame
/// (past its 45° limit) shows 30°/frame backwards, just as a 2-blade propeller at 60°/frame
/// (inside its limit) shows itself, so neither is settled; the slower stays first.
pub(super) const DETERMINED_FOLD_FRACTION: f64 = 0.32;

/// Whether the frames' step (within ±fold/2) is too close to the sampling limit for them to
/// settle the slowest rung (see [`DETERMINED_FOLD_FRACTION`]).
pub(super) fn near_limit(step_deg: f64, fold_deg: f64) -> bool {
    step_deg.abs() > DETERMINED_FOLD_FRACTION * fold_deg
}

/// Hypotheses this close in score to the best are weighed as its possible look-alikes when
/// the symmetry is read from their spacing, and when a rolling-shutter shear is checked for
/// keeping the speed it was found at: following a turned copy from a rougher start scores a
/// little lower.
pub(super) const LOOK_ALIKE_MARGIN: f64 = 3.0 * AMBIGUITY_MARGIN;
/// The ladder reaches this many turns per frame at least, and this speed at least: the
/// fastest speeds a phone user films (drills, model propellers) within a few times the
/// frame rate.
const LADDER_TURNS_PER_FRAME: f64 = 1.5;
const LADDER_MIN_RPM: f64 = 3000.0;
/// A hypothesis this close (degrees per frame, modulo the fold) to a rung is that rung.
const SAME_RUNG_DEG: f64 = 3.0;
/// Speeds this close (relative) are one answer: far finer than any measurement resolves.
const SAME_SPEED_FRACTION: f64 = 5e-4;
/// Colour must agree this much better with one of equally good hypotheses to pick it.
const COLOUR_MARGIN: f64 = 0.15;
/// A grey copy the frames reject, whatever colour alone says: one that misses a perfect
/// match (a correlation of 1) by this many times what the chosen hypothesis misses, and
/// correlates worse than it by more than [`LOOK_ALIKE_MARGIN`]. A symmetric object's copy
/// matches as well as the chosen turn but for what spoils both (an outline a little off, a
/// shear, noise), so it misses by about as much: the grey copies of 350 probe clips' fans,
/// wheels and arms missed by at most 1.6 times their chosen's, and by 2.1 times on a 3-arm
/// object filmed at 120 fps (turning 7° a frame, its copies 127° and 113° the other way).
/// A mark on one blade or arm spoils only the copies: a 2-arm
/// object with one coloured marker at -921 RPM, 30 fps, correlated 0.97 at its true turn and
/// 0.62 at its copy's (13.8 times the miss), though colour alone agreed about as well with
/// both; a 3-arm spinner with one coloured arm at 2354 RPM, 24 fps, 0.93 and 0.31–0.32
/// (10.4 times). Marks that spoil their copies less (a marker smeared grey by a half-open
/// shutter, 1.6 times) leave a symmetry: the answer stays open rather than wrong.
const REJECTED_COPY_MISS: f64 = 3.0;
/// A bladed rotor whose veil depth is below this is taken for a veil. Sharp blades, opaque
/// or translucent, reach 1 at least (see [`crate::engine::veil`]); the reading loses some
/// of the span to noise, to the hub and rim in its rings and to the blur a slow fan's own
/// turn leaves (the sharp rotors of the probe clips and the case matrix read 1.12 or more,
/// the real DGBP spinners 2.6 or more); veils read 0.25–0.71 (a 4-blade fan smeared 120°
/// over its 90° fold, whose cover spans 0.75 of its mean, 0.84, and the frames' near limit
/// leaves it open).
const VEIL_DEPTH: f64 = 0.8;
/// See [`shear_could_matter`].
const SHEAR_FREE_STEP: f64 = 0.1;
/// Slack on the motion-blur arc: the arc is measured to about a quarter.
const BLUR_SLACK: f64 = 0.3;
/// Slack on the edges' smear: sharp edges read up to 2.3° (case matrix; the DGBP clips up
/// to 1.1°), the pixel scale the smear's reading does not fully take off.
const SMEAR_MARGIN_DEG: f64 = 3.0;

pub(super) struct Decision {
    /// The measured hypothesis the answer's angles come from.
    pub chosen: Option<Hypothesis>,
    /// The answer's speed minus the chosen hypothesis's (deg/s): a whole number of folds
    /// per frame when the answer is an alias of what the frames show.
    pub alias_offset_deg_s: f64,
    /// The period (degrees) within which the frames cannot tell turns apart: the symmetry
    /// the decision settled on (picture, look-alikes or the blade count).
    pub fold_deg: f64,
    pub status: Status,
    pub decided_by: Option<DecidedBy>,
    pub candidates: Vec<Candidate>,
    pub flags: Vec<Flag>,
    pub notes: Vec<String>,
    /// The veil depth read for a symmetric object (see [`crate::engine::veil`]).
    pub veil_depth: Option<f64>,
}

/// What the decision weighs besides the polar hypotheses.
pub(super) struct Cues<'a> {
    pub tracks: Option<TrackRate>,
    pub frame_interval: f64,
    /// Arc turned while the shutter was open, degrees, read from the frames (weighed only
    /// with `options.exposure_s`).
    pub blur_arc_deg: Option<f64>,
    /// The least arc the object's edges are smeared over within a frame, degrees (see
    /// [`crate::engine::smear`]): no speed turning less per frame made the picture.
    pub edge_smear_deg: Option<f64>,
    /// A bladed rotor's veil depth (see [`crate::engine::veil`]), read on a hypothesis's
    /// turn for an object that looks the same every so many degrees.
    pub veil_depth: &'a dyn Fn(&Hypothesis, f64) -> Option<f64>,
    /// The rolling shutter's shear found beyond the frames' own speed (the frames agree far
    /// better with it undone): evidence of the true turn, read before `read_shear`.
    pub far_shear: Option<Shear>,
    /// The rolling shutter's shear, when clear, read against a hypothesis's turn for an
    /// object that looks the same every so many degrees (read only where it could matter).
    pub read_shear: &'a dyn Fn(&Hypothesis, f64) -> Option<Shear>,
    /// Whether the object carries colour that could tell its grey look-alikes apart.
    pub coloured: bool,
    /// Whether the motion was followed too weakly for the frames alone to settle a speed.
    pub low_texture: bool,
    /// How well luma alone and colour alone agree with a hypothesis (see
    /// [`crate::engine::estimate::CorrelationCache::channel_agreement`]).
    pub channel_agreement: &'a dyn Fn(&Hypothesis) -> ChannelAgreement,
    /// The picture's repeat period, which needs no geometry (see
    /// [`crate::engine::similarity`]).
    pub repeat: Option<&'a RepeatPeriod>,
    pub options: &'a MeasureOptions,
}

/// One speed that gives the frames the chosen hypothesis sees.
#[derive(Debug, Clone, Copy)]
struct Rung {
    rate_deg_s: f64,
    score: f64,
    origin: CandidateOrigin,
    /// Whether the blur within a frame allows it.
    blur_allows: bool,
    /// Whether it turns far enough in a frame interval to smear the edges as they are.
    smear_allows: bool,
    /// Whether the rolling shutter's shear allows it.
    shear_allows: bool,
    /// A hypothesis off the chosen one's ladder (it correlates less well, or as well).
    rival: bool,
}

impl Rung {
    /// Whether the picture within a frame (blur and shear) allows it.
    fn physics_allows(&self) -> bool {
        self.blur_allows && self.smear_allows && self.shear_allows
    }

    fn rpm(&self) -> f64 {
        self.rate_deg_s.abs() / 6.0
    }

    fn candidate(&self) -> Candidate {
        Candidate {
            rpm: self.rpm(),
            score: self.score,
            origin: self.origin,
        }
    }
}

fn rpm_of(h: &Hypothesis) -> f64 {
    h.model.omega.abs() / 6.0
}

/// Picks the speed and says how far the data settle it.
pub(super) fn decide(polar: &PolarOutcome, cues: &Cues<'_>) -> Decision {
    let mut flags = Vec::new();
    let mut notes = Vec::new();
    let pool: Vec<&Hypothesis> = polar.hypotheses.iter().filter(|h| h.score > 0.1).collect();
    let Some(chosen) = choose_hypothesis(&pool, cues.tracks) else {
        return Decision::failed(flags, notes);
    };
    let colour = ColourAgreements::new(&pool, cues);
    let (chosen, by_colour) = colour_tie_break(chosen, &pool, &colour);
    if by_colour {
        notes.push("colour on the object tells its look-alike positions apart".into());
    }
    let dt = cues.frame_interval;
    let (fold_deg, fold_source) =
        settle_symmetry(polar, chosen, &pool, &colour, cues, &mut flags, &mut notes);

    // The rungs of the chosen hypothesis, and the hypotheses off its ladder: real rivals.
    let on_ladder = |h: &Hypothesis| {
        wrap_period((h.model.omega - chosen.model.omega) * dt, fold_deg).abs() <= SAME_RUNG_DEG
    };
    let rivals: Vec<&Hypothesis> = pool
        .iter()
        .copied()
        .filter(|h| !on_ladder(h) && (rpm_of(h) - rpm_of(chosen)).abs() > 0.03 * rpm_of(chosen))
        .collect();
    let close_rivals = !by_colour
        && rivals
            .iter()
            .any(|h| h.score >= chosen.score - AMBIGUITY_MARGIN);
    let max_rpm = (LADDER_TURNS_PER_FRAME * 60.0 / dt)
        .max(LADDER_MIN_RPM)
        .max(cues.options.expected_rpm.map_or(0.0, |r| r.hi));
    let step = apparent_step(chosen.model.omega, dt, fold_deg);
    let shear = shear_could_matter(step, fold_deg)
        .then(|| {
            cues.far_shear
                .or_else(|| (cues.read_shear)(chosen, fold_deg))
        })
        .flatten();
    let mut rungs = rungs(chosen, &rivals, fold_deg, max_rpm, shear, cues);
    // A blur no speed could have left under the reported exposure is not motion blur, and a
    // shear no speed fits is not the shutter's.
    if !rungs.iter().any(|r| r.blur_allows) {
        rungs.iter_mut().for_each(|r| r.blur_allows = true);
    }
    if !rungs.iter().any(Rung::physics_allows) {
        rungs.iter_mut().for_each(|r| r.shear_allows = true);
    }
    // The ladder comes first, slowest rung first.
    let past_limit = rungs.first().filter(|r| !r.physics_allows());
    let near_limit = near_limit(step, fold_deg);
    if near_limit || past_limit.is_some() {
        notes.push(limit_note(past_limit, step, fold_deg, shear, cues));
    }
    let past_limit = past_limit.is_some();
    let veil_depth = (fold_deg < 360.0)
        .then(|| (cues.veil_depth)(chosen, fold_deg))
        .flatten();
    let veiled = veil_depth.is_some_and(|d| d < VEIL_DEPTH);
    if let Some(depth) = veil_depth.filter(|_| veiled) {
        notes.push(format!(
            "the blades cover every angle all the time (their cover spans {depth:.2} of its \
             mean): a fan blurred past its fold looks like this, so the frames' slow turn may \
             be an alias of a far faster one"
        ));
    }
    if near_limit || past_limit || veiled {
        flags.push(Flag::Aliased);
    }

    // Plausibility: what the blur allows first, then the chosen hypothesis's ladder (the
    // best correlation), then the slowest.
    rungs.sort_by(|a, b| {
        b.physics_allows()
            .cmp(&a.physics_allows())
            .then(a.rival.cmp(&b.rival))
            .then(a.rate_deg_s.abs().total_cmp(&b.rate_deg_s.abs()))
    });
    merge_equal_speeds(&mut rungs);
    let in_doubt = close_rivals || near_limit || past_limit || veiled || cues.low_texture;
    let decided_by = match settle(&mut rungs, cues, in_doubt) {
        Settled::By(by) => Some(by),
        Settled::Frames if fold_source == FoldSource::Hint => Some(DecidedBy::BladeCount),
        Settled::Frames => Some(DecidedBy::Frames),
        Settled::Open => None,
        Settled::Excluded(range) => {
            flags.push(Flag::HintExcludesAll);
            notes.push(format!(
                "no speed that fits the frames lies in the expected range {}–{} RPM",
                range.lo, range.hi
            ));
            return Decision::failed(flags, notes);
        }
    };
    let answer = rungs[0];
    Decision {
        chosen: Some(chosen.clone()),
        alias_offset_deg_s: answer.rate_deg_s - chosen.model.omega,
        fold_deg,
        status: if decided_by.is_some() {
            Status::Ok
        } else {
            Status::Ambiguous
        },
        decided_by,
        candidates: rungs.iter().map(Rung::candidate).collect(),
        flags,
        notes,
        veil_depth,
    }
}

/// Whether the rolling shutter's shear could tell the speeds that fit the frames apart: not
/// for an object with no symmetry turning under [`SHEAR_FREE_STEP`] of a turn a frame, whose
/// every other speed turns nine times as far the other way (and the time is saved).
fn shear_could_matter(step: f64, fold_deg: f64) -> bool {
    fold_deg < 360.0 || step.abs() >= SHEAR_FREE_STEP * 360.0
}

/// Why the frames alone cannot settle the speed: the blur, the edges' smear or the shear within a frame rules
/// out the slowest speed that fits them (`excluded`), or their step is close to where speeds
/// cannot be told apart.
fn limit_note(
    excluded: Option<&Rung>,
    step: f64,
    fold_deg: f64,
    shear: Option<Shear>,
    cues: &Cues<'_>,
) -> String {
    if let Some(slowest) = excluded.filter(|r| !r.blur_allows) {
        format!(
            "the blur within a frame ({:.0}°) does not fit the exposure time at {:.0} RPM, \
             the slowest speed that fits the frames: it turns faster than they show",
            cues.blur_arc_deg.unwrap_or(0.0),
            slowest.rpm()
        )
    } else if let Some(slowest) = excluded.filter(|r| !r.smear_allows) {
        format!(
            "the object's edges are smeared over {:.0}° within a frame, further than {:.0} RPM, \
             the slowest speed that fits the frames, turns in a frame interval: it turns \
             faster than they show",
            cues.edge_smear_deg.unwrap_or(0.0),
            slowest.rpm()
        )
    } else if let (Some(slowest), Some(shear)) = (excluded, shear) {
        format!(
            "the rolling shutter shears the object by {:.1}° over a readout: no phone's \
             readout fits {:.0} RPM {}, the slowest speed that fits the frames",
            shear.readout_turn_deg.abs(),
            slowest.rpm(),
            if slowest.rate_deg_s * shear.readout_turn_deg < 0.0 {
                "(the shear shows the other sense of turn)"
            } else {
                "(too slow for the shear)"
            }
        )
    } else {
        format!(
            "the frames show {:.0}° per frame, close to the {:.0}° at which speeds cannot \
             be told apart",
            step.abs(),
            fold_deg / 2.0
        )
    }
}

/// The symmetry the ladder is built on, with its flag and note: equally good hypotheses a
/// whole number of folds apart are the object's look-alikes, unless colour tells them apart.
fn settle_symmetry(
    polar: &PolarOutcome,
    chosen: &Hypothesis,
    pool: &[&Hypothesis],
    colour: &ColourAgreements<'_>,
    cues: &Cues<'_>,
    flags: &mut Vec<Flag>,
    notes: &mut Vec<String>,
) -> (f64, FoldSource) {
    let colour_alike = |h: &Hypothesis| colour.alike(chosen, h);
    let within = |margin: f64| -> Vec<&Hypothesis> {
        pool.iter()
            .copied()
            .filter(|h| {
                !std::ptr::eq(*h, chosen) && h.score >= chosen.score - margin && colour_alike(h)
            })
            .collect()
    };
    let colour_alike_copies = within(f64::INFINITY);
    // A tie proves the frames cannot tell a copy apart; the near-ties then fill in the
    // other copies.
    let look_alikes = if colour_alike_copies
        .iter()
        .any(|h| h.score >= chosen.score - AMBIGUITY_MARGIN)
    {
        within(LOOK_ALIKE_MARGIN)
    } else {
        Vec::new()
    };
    let colour_left = colour_symmetry(polar, chosen, pool, colour, cues);
    let colour_breaks = colour_left.is_some();
    // Where colour lifts the symmetry, the copies it could not tell apart are in what it
    // leaves, and the rest were told apart: none proves more.
    let copies = if colour_breaks {
        &[][..]
    } else {
        &colour_alike_copies[..]
    };
    let (fold_deg, source) = ladder_fold(polar, chosen, colour_left, &look_alikes, copies, cues);
    symmetry_note(polar, fold_deg, source, colour_breaks, flags, notes);
    (fold_deg, source)
}

impl Decision {
    fn failed(flags: Vec<Flag>, notes: Vec<String>) -> Self {
        Self {
            chosen: None,
            alias_offset_deg_s: 0.0,
            fold_deg: 360.0,
            status: Status::Failed,
            decided_by: None,
            candidates: Vec::new(),
            flags,
            notes,
            veil_depth: None,
        }
    }
}

/// How well luma alone and colour alone agree with each pooled hypothesis, worked out once,
/// and only for a coloured object (a grey one's colour planes carry nothing to agree on).
struct ColourAgreements<'h> {
    values: Vec<(&'h Hypothesis, ChannelAgreement)>,
}

impl<'h> ColourAgreements<'h> {
    fn new(pool: &[&'h Hypothesis], cues: &Cues<'_>) -> Self {
        let values = if cues.coloured {
            pool.iter()
                .map(|h| (*h, (cues.channel_agreement)(h)))
                .collect()
        } else {
            Vec::new()
        };
        Self { values }
    }

    fn channels_of(&self, h: &Hypothesis) -> Option<ChannelAgreement> {
        self.values
            .iter()
            .find(|(other, _)| std::ptr::eq(*other, h))
            .map(|(_, value)| *value)
    }

    /// How well colour alone agrees with `h`.
    fn of(&self, h: &Hypothesis) -> Option<f64> {
        self.channels_of(h).map(|a| a.colour)
    }

    /// Whether colour agrees with `h` about as well as with `chosen` (always, for a grey
    /// object), beyond what luma agrees less with it: a copy the frames follow less well (a
    /// slightly wrong outline shape leaves a tilted fan's look-alikes a little off) agrees
    /// less in luma too, while a coloured mark costs a copy its colour agreement alone.
    fn alike(&self, chosen: &Hypothesis, h: &Hypothesis) -> bool {
        match (self.channels_of(chosen), self.channels_of(h)) {
            (Some(own), Some(other)) => {
                let luma_shortfall = (own.luma - other.luma).max(0.0);
                own.colour - other.colour - luma_shortfall < COLOUR_MARGIN
            }
            _ => true,
        }
    }
}

/// Among hypotheses that correlate equally well, the one colour alone agrees with clearly
/// best (a marked blade, a coloured marker), with whether colour decided.
fn colour_tie_break<'h>(
    chosen: &'h Hypothesis,
    pool: &[&'h Hypothesis],
    colour: &ColourAgreements<'h>,
) -> (&'h Hypothesis, bool) {
    let mut agreements: Vec<(f64, &Hypothesis)> = pool
        .iter()
        .filter(|h| h.score >= chosen.score - AMBIGUITY_MARGIN)
        .filter_map(|h| Some((colour.of(h)?, *h)))
        .collect();
    if agreements.len() < 2 {
        return (chosen, false);
    }
    agreements.sort_by(|a, b| b.0.total_cmp(&a.0));
    tracing::debug!(
        agreements = ?agreements.iter().map(|(a, h)| (h.model.omega / 6.0, *a)).collect::<Vec<_>>(),
        "colour agreement"
    );
    if agreements[0].0 - agreements[1].0 >= COLOUR_MARGIN {
        (agreements[0].1, true)
    } else {
        (chosen, false)
    }
}

/// The symmetry colour leaves an object whose grey picture is symmetric, where it lifts
/// some: its full picture is less symmetric than its grey one, and some grey copy of the
/// chosen hypothesis either agrees clearly worse in colour alone (judged only where the
/// object is coloured) or is rejected by the frames over all channels ([`frames_reject`]).
/// The copies not told apart still prove their turns a symmetry, and so do those turns
/// added up: what is left is the symmetry they generate, and at least the full picture's.
/// A 6-blade fan with one marked blade at 446 RPM, 60 fps, agreed in colour 0.77 with its
/// half-turn copy against 0.89 with its true turn, and 0.62–0.67 with the other four: 2-fold
/// is left, under which its 44.6° a frame is settled, where 6-fold left it a quarter of a
/// fold back, at -154 RPM. Colour seen between the spokes of an open wheel makes the full
/// picture look less symmetric too, but agrees as well with every copy, which correlate as
/// well: nothing is lifted.
fn colour_symmetry(
    polar: &PolarOutcome,
    chosen: &Hypothesis,
    pool: &[&Hypothesis],
    colour: &ColourAgreements<'_>,
    cues: &Cues<'_>,
) -> Option<u32> {
    let k = polar.symmetry_gray;
    if polar.symmetry_full >= k {
        return None;
    }
    let copies = grey_copies(chosen, pool, k, cues.frame_interval);
    if copies.is_empty() {
        return None;
    }
    let judged: Vec<(u32, &Hypothesis, bool)> = copies
        .into_iter()
        .map(|(position, h)| {
            let told_apart = !colour.alike(chosen, h) || frames_reject(chosen, h);
            (position, h, told_apart)
        })
        .collect();
    let alike = judged
        .iter()
        .filter(|(_, _, told_apart)| !told_apart)
        .map(|(position, _, _)| *position);
    let left = lcm(polar.symmetry_full.max(1), generated_order(k, alike));
    tracing::debug!(
        copies = ?judged
            .iter()
            .map(|(position, h, told_apart)| (position, rpm_of(h), h.score, told_apart))
            .collect::<Vec<_>>(),
        chosen = chosen.score,
        left,
        "colour symmetry"
    );
    (left < k).then_some(left)
}

/// The hypotheses in `pool` at a turned copy of `chosen` under a k-fold grey symmetry, each
/// with its position (1..k, in folds).
fn grey_copies<'h>(
    chosen: &Hypothesis,
    pool: &[&'h Hypothesis],
    k: u32,
    frame_interval: f64,
) -> Vec<(u32, &'h Hypothesis)> {
    pool.iter()
        .filter_map(|h| {
            let offset = (h.model.omega - chosen.model.omega) * frame_interval;
            let position = copy_position(offset, k, SAME_RUNG_DEG)?;
            (position != 0).then_some((position, *h))
        })
        .collect()
}

/// Whether the frames reject a copy of the chosen hypothesis (see [`REJECTED_COPY_MISS`]).
fn frames_reject(chosen: &Hypothesis, copy: &Hypothesis) -> bool {
    1.0 - copy.score >= REJECTED_COPY_MISS * (1.0 - chosen.score)
        && copy.score < chosen.score - LOOK_ALIKE_MARGIN
}

/// The best correlation, unless reliable tracks agree with another hypothesis the frames
/// cannot tell from it. Tracks follow the nearest look-alike, so past the sampling limit they
/// agree with a symmetric object's slow copy, which a coloured marker leaves correlating far
/// worse: a 3-arm spinner with one coloured arm at 2354 RPM, 24 fps, correlated 0.87 at its
/// true turn per frame and 0.27 at the 47 RPM its tracks read.
fn choose_hypothesis<'a>(
    pool: &[&'a Hypothesis],
    tracks: Option<TrackRate>,
) -> Option<&'a Hypothesis> {
    let best = pool.first().copied()?;
    let Some(t) = tracks.filter(|t| t.points_used >= 10) else {
        return Some(best);
    };
    let tracks_rpm = t.rate_deg_s.abs() / 6.0;
    let agreeing = pool
        .iter()
        .copied()
        .filter(|h| h.score >= best.score - AMBIGUITY_MARGIN)
        .find(|h| (rpm_of(h) - tracks_rpm).abs() <= 0.04 * tracks_rpm);
    Some(agreeing.unwrap_or(best))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FoldSource {
    /// The object shows no symmetry (colour included).
    None,
    /// The picture's own symmetry (grey and colour alike).
    Picture,
    /// Equally good hypotheses a whole number of folds apart.
    LookAlikes,
    /// The picture coming back whole after one fold of the chosen hypothesis's turn.
    Repeat,
    /// The user's `blade_count`.
    Hint,
}

/// The period (degrees) within which the frames cannot tell turns apart.
/// `look_alikes`: hypotheses tied with the chosen one (colour cannot tell them apart);
/// `copies_colour_alike`: every hypothesis colour cannot tell apart from it.
fn ladder_fold(
    polar: &PolarOutcome,
    chosen: &Hypothesis,
    colour_left: Option<u32>,
    look_alikes: &[&Hypothesis],
    copies_colour_alike: &[&Hypothesis],
    cues: &Cues<'_>,
) -> (f64, FoldSource) {
    if let Some(k) = cues.options.blade_count {
        return (360.0 / k.max(1) as f64, FoldSource::Hint);
    }
    // Colour that tells the arms apart lifts the grey symmetry (or part of it).
    let colour_breaks = colour_left.is_some();
    let picture = colour_left.unwrap_or(polar.symmetry_gray).max(1);
    let offset = |h: &&Hypothesis| (h.model.omega - chosen.model.omega) * cues.frame_interval;
    let offsets: Vec<f64> = look_alikes.iter().map(offset).collect();
    let all_offsets: Vec<f64> = copies_colour_alike.iter().map(offset).collect();
    let look_alike = symmetry_from_offsets(&offsets, SAME_RUNG_DEG)
        .or_else(|| symmetry_from_all_copies(&all_offsets, SAME_RUNG_DEG))
        .unwrap_or(1);
    // Colour that tells the copies apart is not outweighed by a repeat that, measured over
    // the whole object, hardly sees the one mark (a 5-blade fan, one blade banded red).
    let repeat = cues
        .repeat
        .filter(|_| !colour_breaks)
        .and_then(|r| copies_proven(chosen.model.omega, 360.0 / picture as f64, r))
        .unwrap_or(1);
    // Equally good copies at a finer spacing than the picture shows prove the finer symmetry
    // (thin spokes judged at the picture's resolution can read as half their count), as
    // does the picture coming back whole after one such copy (more spokes than the picture's
    // symmetry is judged for); the finer of the two.
    let finer = [
        (look_alike, FoldSource::LookAlikes),
        (repeat, FoldSource::Repeat),
    ]
    .into_iter()
    .filter(|&(k, _)| k > picture && k.is_multiple_of(picture))
    .max_by_key(|&(k, _)| k);
    if let Some((k, source)) = finer {
        return (360.0 / k as f64, source);
    }
    match picture {
        1 => (360.0, FoldSource::None),
        k => (360.0 / k as f64, FoldSource::Picture),
    }
}

fn symmetry_note(
    polar: &PolarOutcome,
    fold_deg: f64,
    source: FoldSource,
    colour_breaks: bool,
    flags: &mut Vec<Flag>,
    notes: &mut Vec<String>,
) {
    let order = (360.0 / fold_deg).round() as u32;
    if polar.symmetry_gray > 1 || order > 1 {
        flags.push(Flag::SymmetricObject);
    }
    let shown = polar.symmetry_gray.max(order);
    if shown <= 1 {
        return;
    }
    let how = match source {
        FoldSource::Hint => "as the blade count says".to_string(),
        FoldSource::LookAlikes => "its turned copies match equally well".to_string(),
        FoldSource::Repeat => "its picture comes back whole after one copy's turn".to_string(),
        _ if colour_breaks && order > 1 => {
            format!("colour tells its copies apart but those every {fold_deg:.0}°")
        }
        _ if colour_breaks => "colour breaks it".to_string(),
        _ => "colour does not break it".to_string(),
    };
    notes.push(format!(
        "the object looks the same every {:.0}° ({shown}-fold): {how}",
        360.0 / shown as f64
    ));
}

/// The chosen hypothesis's ladder and the rival hypotheses, each marked for what the blur
/// allows.
fn rungs(
    chosen: &Hypothesis,
    rivals: &[&Hypothesis],
    fold_deg: f64,
    max_rpm: f64,
    shear: Option<Shear>,
    cues: &Cues<'_>,
) -> Vec<Rung> {
    let dt = cues.frame_interval;
    let measured_step = chosen.model.omega * dt;
    let allows = |rate: f64| blur_allows(rate, fold_deg, cues);
    let smear_allows = |rate: f64| smear_allows(rate, cues);
    let shear_allows = |rate: f64| shear.is_none_or(|s| s.allows(rate));
    // Whole turns apart, to rounding (a remainder just under 360° is a whole turn too).
    let whole_turns = |step: f64| {
        let turns = (step - measured_step) / 360.0;
        (turns - turns.round()).abs() * 360.0 < 1e-6
    };
    let mut out: Vec<Rung> = ladder(chosen.model.omega, dt, fold_deg, max_rpm)
        .into_iter()
        .map(|rate| Rung {
            rate_deg_s: rate,
            score: chosen.score,
            origin: if (rate * dt - measured_step).abs() < 1e-6 {
                CandidateOrigin::Measured
            } else if whole_turns(rate * dt) {
                CandidateOrigin::Alias
            } else {
                CandidateOrigin::Symmetry
            },
            blur_allows: allows(rate),
            smear_allows: smear_allows(rate),
            shear_allows: shear_allows(rate),
            rival: false,
        })
        .collect();
    for h in rivals {
        out.push(Rung {
            rate_deg_s: h.model.omega,
            score: h.score,
            origin: CandidateOrigin::Symmetry,
            blur_allows: allows(h.model.omega),
            smear_allows: smear_allows(h.model.omega),
            shear_allows: shear_allows(h.model.omega),
            rival: true,
        });
    }
    out
}

/// Whether a speed could have left the blur measured within a frame while the shutter was
/// open for the reported exposure time (the blur is only weighed with one: sharp texture can
/// read as a weak blur).
///
/// For an object that looks the same every `fold_deg` the arcs are compared folded into
/// 0..=fold/2: blurred by `fold − b` its picture is the negative of the one blurred by
/// `b` (a box of `fold − b` is the whole fold less a box of `b`), so bright blades smeared
/// over `b` look like dark ones smeared over `fold − b`, and a whole fold more smears every
/// point alike. Which is which would take knowing whether the blades are brighter than what
/// shows between them.
fn blur_allows(rate_deg_s: f64, fold_deg: f64, cues: &Cues<'_>) -> bool {
    let (Some(arc), Some(open_s)) = (cues.blur_arc_deg, cues.options.exposure_s) else {
        return true;
    };
    let expected = fold_arc(rate_deg_s.abs() * open_s.min(cues.frame_interval), fold_deg);
    let arc = fold_arc(arc, fold_deg);
    let tolerance = BLUR_SLACK * expected.max(arc) + 1.0;
    (arc - expected).abs() <= tolerance
}

/// Whether a speed turns far enough in a frame interval to have smeared the object's edges as
/// far as they are, the shutter open at most that long (less [`SMEAR_MARGIN_DEG`]).
fn smear_allows(rate_deg_s: f64, cues: &Cues<'_>) -> bool {
    cues.edge_smear_deg
        .is_none_or(|smear| rate_deg_s.abs() * cues.frame_interval + SMEAR_MARGIN_DEG >= smear)
}

/// Keeps the first (most plausible) of rungs with the same speed to within
/// [`SAME_SPEED_FRACTION`]: a step of half a fold is on the ladder both ways, at one speed
/// either way, and the answer reports no direction. Counted twice, a range holding that one
/// speed would not settle it.
fn merge_equal_speeds(rungs: &mut Vec<Rung>) {
    let mut kept: Vec<Rung> = Vec::with_capacity(rungs.len());
    for rung in rungs.drain(..) {
        let same = |k: &Rung| (k.rpm() - rung.rpm()).abs() <= SAME_SPEED_FRACTION * rung.rpm();
        if !kept.iter().any(same) {
            kept.push(rung);
        }
    }
    *rungs = kept;
}

/// How the answer among the rungs was settled.
enum Settled {
    /// A hint or the blur picked one rung.
    By(DecidedBy),
    Frames,
    Open,
    Excluded(RpmRange),
}

/// Settles the answer (leaving it first in `rungs`): an expected range holding one rung, the
/// blur with a known exposure allowing one (of those the shear allows), or the frames when
/// nothing is in doubt.
fn settle(rungs: &mut Vec<Rung>, cues: &Cues<'_>, in_doubt: bool) -> Settled {
    if let Some(range) = cues.options.expected_rpm {
        rungs.retain(|r| range.contains(r.rpm()));
        let allowed = rungs.iter().filter(|r| r.physics_allows()).count();
        return match (rungs.len(), allowed) {
            (0, _) => Settled::Excluded(range),
            (1, _) | (_, 1) => Settled::By(DecidedBy::ExpectedRpm),
            _ => Settled::Open,
        };
    }
    // The shear only rules rungs out: it is read on the geometry the frames gave, which a
    // strong shear itself can pull off (a sheared fan read as one blade), so it never picks
    // the answer alone.
    let allowed = rungs.iter().filter(|r| r.physics_allows()).count();
    if cues.options.exposure_s.is_some() && cues.blur_arc_deg.is_some() && allowed == 1 {
        return Settled::By(DecidedBy::MotionBlur);
    }
    if in_doubt {
        Settled::Open
    } else {
        Settled::Frames
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::estimate::RateModel;

    fn hypothesis(rpm: f64) -> Hypothesis {
        Hypothesis {
            model: RateModel {
                t_ref: 0.0,
                omega: 6.0 * rpm,
                alpha: 0.0,
                omega_error: 0.0,
            },
            pairs: Vec::new(),
            score: 0.6,
        }
    }

    #[test]
    fn colour_tells_copies_apart_only_where_it_agrees_worse_than_luma() {
        let (chosen, marked_copy, weak_copy) =
            (hypothesis(150.0), hypothesis(750.0), hypothesis(-450.0));
        let agreement = |luma, colour| ChannelAgreement { luma, colour };
        let colour = ColourAgreements {
            values: vec![
                (&chosen, agreement(0.6, 0.6)),
                // A coloured mark: the copy matches in luma as well, in colour far worse.
                (&marked_copy, agreement(0.6, 0.3)),
                // A copy followed less well: worse in luma and colour alike.
                (&weak_copy, agreement(0.4, 0.41)),
            ],
        };
        assert!(!colour.alike(&chosen, &marked_copy));
        assert!(colour.alike(&chosen, &weak_copy));
        // A grey object has no colour agreements: every copy is alike.
        let grey = ColourAgreements { values: Vec::new() };
        assert!(grey.alike(&chosen, &marked_copy));
    }
}

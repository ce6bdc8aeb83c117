//! The polar answer checked against the picture's repeat period, which needs no geometry:
//! the answer must explain it as some whole number of symmetric copies over whole turns.

use super::REPEAT_TOLERANCE;
use super::answer::Answer;
use super::decision::{DETERMINED_FOLD_FRACTION, Decision};
use super::series::interpolate;
use crate::engine::alias::apparent_step;
use crate::engine::similarity::RepeatPeriod;
use crate::engine::types::{Candidate, CandidateOrigin, DecidedBy, Status};

/// A repeat at least this deep is the picture come back whole: its dissimilarity is at most
/// a fifth of the typical one.
const WHOLE_REPEAT_DEPTH: f64 = 0.8;
/// Most copies a whole repeat can show (as many as the symmetry is judged for).
const MAX_WHOLE_COPIES: u32 = 8;
/// Most copies a whole repeat can prove before the decision (a bicycle wheel's 36 spokes
/// and more; finer folds than this are below what the polar grid resolves on thin spokes).
const MAX_PROVEN_COPIES: u32 = 48;
/// Largest distance (copies) from a whole number at which a repeat proves that many copies:
/// far below the half-copy that would make the count itself uncertain.
const PROVEN_COPIES_SLACK: f64 = 0.3;

/// What a repeat the answer cannot explain suggests instead.
pub(super) struct UnexplainedRepeat {
    /// The repeat taken as one whole turn.
    pub candidate: Candidate,
    pub note: String,
}

/// An answer judged against the picture's repeat.
#[derive(Default)]
pub(super) struct RepeatJudgement {
    /// What the repeat suggests where the answer cannot explain it.
    pub unexplained: Option<UnexplainedRepeat>,
    /// The copies past the measured symmetry that a picture coming back whole shows, where
    /// they explain an `ok` answer: the object's symmetry as its picture shows it (a slow
    /// 6-blade fan over a mottled wall read 1-fold, yet came back every sixth of its
    /// measured turn).
    pub copies_shown: Option<u32>,
}

/// An answer (with the angle series that produced it) judged against the repeat, its own
/// verdict worked out once for both findings. It is unexplained unless it explains it (an
/// ambiguous answer, when any candidate does), and never when there is no `decision`; where
/// a hint or the blur picked the answer off the ladder, only when the picture comes back
/// whole and no symmetry explains the turn the frames show. An ambiguous answer whose
/// candidates all miss the repeat gains its whole turn: a sheared propeller followed on a
/// wrong geometry listed 720 RPM and its look-alikes, while its picture repeated every 3
/// frames at 120 fps, one turn at 2400 RPM, the truth.
pub(super) fn judge_answer(
    answer: &Answer,
    decision: Option<&Decision>,
    repeat: &RepeatPeriod,
    angle_series: &[(f64, f64)],
    symmetry: u32,
) -> RepeatJudgement {
    let Some(rpm) = answer.rpm else {
        return RepeatJudgement::default();
    };
    let own = verdict_of(rpm, repeat, angle_series, symmetry);
    let unexplained = decision.and_then(|d| match d.decided_by {
        // Every rung gives the same pictures, so the repeat cannot judge the one a hint or
        // the blur picked, nor ask the frames to settle it on a finer fold; it still judges
        // the turn the frames show, which every rung shares. A picture that comes back
        // whole where no symmetry explains that turn means the turn is off: a heavy
        // rolling-shutter shear pulls it (a 2-blade fan at 1874 RPM, 60 fps, read out over
        // 15 ms, showed 6.3° a frame, while its picture came back every 24.2 frames, a half
        // turn at 7.4°; the range 1405–2342 RPM picked 1736 RPM from the pulled turn). One
        // that comes back in part can be look-alikes many turns on (a 3-blade fan with one
        // marked blade at 1264 RPM, 60 fps, came back 0.69 deep after 20/3 turns).
        Some(DecidedBy::ExpectedRpm | DecidedBy::MotionBlur) => {
            let omega = d.chosen.as_ref()?.model.omega;
            let step = apparent_step(omega, frame_interval(repeat), d.fold_deg);
            unexplained_turn(rpm, step, repeat, symmetry)
        }
        _ => unexplained_by(rpm, &own, repeat),
    });
    let unexplained = match answer.status {
        Status::Ok => unexplained,
        // The angle series is the first candidate's: the others are judged by the turn they
        // show between frames.
        Status::Ambiguous => unexplained.filter(|_| {
            answer.candidates.iter().skip(1).all(|c| {
                let turned = apparent_turn_deg(c.rpm, repeat);
                !matches!(verdict(turned, repeat, symmetry), Verdict::Explained { .. })
            })
        }),
        Status::Failed => None,
    };
    let copies_shown = (answer.status == Status::Ok)
        .then(|| copies_past(&own, repeat, symmetry))
        .flatten();
    RepeatJudgement {
        unexplained,
        copies_shown,
    }
}

/// The copies a picture that comes back whole proves, judged before the decision: the
/// chosen hypothesis (`rate_deg_s`, as the frames show it within the picture's own fold
/// `fold_deg`) turns 1/m of a turn over the repeat, m a whole number from 2 to
/// [`MAX_PROVEN_COPIES`] to within the repeat's slack. A 24-spoke wheel read 1-fold (the
/// scene behind its thin spokes outweighs them) came back every 5 frames at 3° a frame, a
/// 24th of a turn.
pub(super) fn copies_proven(rate_deg_s: f64, fold_deg: f64, repeat: &RepeatPeriod) -> Option<u32> {
    if repeat.depth < WHOLE_REPEAT_DEPTH {
        return None;
    }
    let ratio = 360.0 / turn_shown(rate_deg_s, fold_deg, repeat).max(1e-9);
    let copies = ratio.round();
    let slack = (repeat_tolerance(repeat) * copies).min(PROVEN_COPIES_SLACK);
    ((2.0..=f64::from(MAX_PROVEN_COPIES)).contains(&copies) && (ratio - copies).abs() <= slack)
        .then_some(copies as u32)
}

/// `rpm`'s own verdict against the repeat, with the angle series that produced it.
fn verdict_of(
    rpm: f64,
    repeat: &RepeatPeriod,
    angle_series: &[(f64, f64)],
    symmetry: u32,
) -> Verdict {
    verdict(
        turned_over_repeat(rpm, repeat, angle_series),
        repeat,
        symmetry,
    )
}

/// What the repeat suggests against an answer `rpm` picked off the ladder whose frames show
/// `step_deg` a frame (within half a fold), when the picture comes back whole and no symmetry
/// explains that step over the repeat's frames.
fn unexplained_turn(
    rpm: f64,
    step_deg: f64,
    repeat: &RepeatPeriod,
    symmetry: u32,
) -> Option<UnexplainedRepeat> {
    if repeat.depth < WHOLE_REPEAT_DEPTH {
        return None;
    }
    let shown = verdict(step_deg.abs() * repeat.frames, repeat, symmetry);
    matches!(shown, Verdict::NoSymmetry)
        .then(|| unexplained_by(rpm, &shown, repeat))
        .flatten()
}

/// `None` when `rpm`'s verdict (`own`) explains the repeat.
fn unexplained_by(rpm: f64, own: &Verdict, repeat: &RepeatPeriod) -> Option<UnexplainedRepeat> {
    let why = match own {
        Verdict::Explained { .. } => return None,
        Verdict::NoSymmetry => "does not explain by any symmetry".to_string(),
        Verdict::HiddenCopies { copies, step_deg } => format!(
            "explains only as copies {:.0}° apart, which the picture's symmetry did not show \
             and {step_deg:.0}° per frame is too far to settle",
            360.0 / f64::from(*copies)
        ),
    };
    // The polar angles are in doubt here, so no slow-down taken from them: the mean speed
    // over the repeat's span.
    let whole_turn = 60.0 / repeat.seconds;
    let span = repeat_span(repeat);
    Some(UnexplainedRepeat {
        candidate: Candidate {
            rpm: whole_turn,
            score: repeat.depth,
            origin: CandidateOrigin::Repeat,
        },
        note: format!(
            "the picture repeats every {:.3} s, which {rpm:.1} RPM {why}; if that repeat is \
             one whole turn the speed was {whole_turn:.1} RPM over {:.2}–{:.2} s",
            repeat.seconds, span.0, span.1
        ),
    })
}

/// The copies past the measured `symmetry` that an explaining verdict (`own`) counts, where
/// the picture came back whole.
fn copies_past(own: &Verdict, repeat: &RepeatPeriod, symmetry: u32) -> Option<u32> {
    match *own {
        Verdict::Explained { copies }
            if copies > symmetry && repeat.depth >= WHOLE_REPEAT_DEPTH =>
        {
            Some(copies)
        }
        _ => None,
    }
}

/// Where the repeat was measured: from half a repeat before its centre to half after.
fn repeat_span(repeat: &RepeatPeriod) -> (f64, f64) {
    (
        repeat.centre_s - 0.5 * repeat.seconds,
        repeat.centre_s + 0.5 * repeat.seconds,
    )
}

/// How far the answer turned over the repeat's span. The spans may reach past the window,
/// where the object has slowed: the polar angle series says how far it turned over them.
fn turned_over_repeat(rpm: f64, repeat: &RepeatPeriod, angle_series: &[(f64, f64)]) -> f64 {
    let span = repeat_span(repeat);
    match (
        interpolate(angle_series, span.0),
        interpolate(angle_series, span.1),
    ) {
        (Some(a), Some(b)) => (b - a).abs(),
        _ => rpm * 6.0 * repeat.seconds,
    }
}

/// The relative slack in a repeat's ratio: a repeat a few frames long is located to a
/// fraction of a frame only.
fn repeat_tolerance(repeat: &RepeatPeriod) -> f64 {
    REPEAT_TOLERANCE + 0.2 / repeat.frames
}

/// How far a speed is seen to turn over the repeat: its turn between frames as the frames
/// show it (within half a turn either way) over the repeat's frames. The picture repeats by
/// what the frames show, so a speed whole turns a frame faster shows the same repeat: judged
/// by its own turn over a repeat a fraction of a frame off a whole number of frames, an alias
/// several turns a frame up explained a repeat by chance (a fan at 289 RPM, 120 fps, misread
/// at 272 RPM, showed a repeat its 6928 RPM alias "explained" as 8 turns).
fn apparent_turn_deg(rpm: f64, repeat: &RepeatPeriod) -> f64 {
    turn_shown(rpm * 6.0, 360.0, repeat)
}

/// How far `rate_deg_s` is seen to turn over the repeat's frames, its step a frame taken as
/// the frames show it within `fold_deg`.
fn turn_shown(rate_deg_s: f64, fold_deg: f64, repeat: &RepeatPeriod) -> f64 {
    apparent_step(rate_deg_s, frame_interval(repeat), fold_deg).abs() * repeat.frames
}

/// The time between the frames the repeat was measured on.
fn frame_interval(repeat: &RepeatPeriod) -> f64 {
    repeat.seconds / repeat.frames.max(1e-9)
}

/// How an answer that turned `turned` degrees over the repeat stands against it.
enum Verdict {
    /// As so many copies over whole turns.
    Explained { copies: u32 },
    /// No whole number of copies over whole turns gives the repeat.
    NoSymmetry,
    /// Only copies the picture's symmetry did not show give it, and the answer's step is too
    /// large a share of their fold for the frames to settle.
    HiddenCopies { copies: u32, step_deg: f64 },
}

fn verdict(turned: f64, repeat: &RepeatPeriod, symmetry: u32) -> Verdict {
    let ratio = 360.0 / turned.max(1e-9);
    let tolerance = repeat_tolerance(repeat);
    let whole = repeat.depth >= WHOLE_REPEAT_DEPTH;
    let copies = repeat_copies(ratio, symmetry, tolerance, whole);
    tracing::debug!(
        ratio,
        ?copies,
        tolerance,
        depth = repeat.depth,
        "repeat cross-check"
    );
    let Some(copies) = copies else {
        return Verdict::NoSymmetry;
    };
    // Copies the picture's symmetry did not show, in a picture that comes back whole (a
    // rolling shutter shears a 2-blade propeller out of its own symmetry, yet its picture
    // repeats every half turn to within 0.2 % of its typical difference), put the answer's
    // look-alikes a finer fold apart: it stands only if the frames settle it on that fold too
    // (at 60°/frame of a 180° fold they do not). So do copies a multiple of the symmetry
    // beyond the few a partial repeat is judged for. Arms told apart by coloured markers
    // come back only in part (real 3-arm spinners at two thirds of a turn: 0.45–0.59).
    let step_deg = turned / repeat.frames.max(1e-9);
    let hidden = copies > symmetry && (whole || copies > symmetry.max(4));
    if hidden && step_deg >= DETERMINED_FOLD_FRACTION * 360.0 / f64::from(copies) {
        Verdict::HiddenCopies { copies, step_deg }
    } else {
        Verdict::Explained { copies }
    }
}

/// The fewest copies `m` for which a repeat `ratio` (repeat rate over rotation rate) is,
/// within the relative `tolerance`, some n/m turns of an object that looks the same after
/// 1/m turn: m up to 4 (or the measured symmetry), n up to 8 (the first clear repeat of a
/// fast clip can be several turns on, where a whole frame happens to land near it). A
/// picture that comes back `whole` after exactly 1/m turn also shows m copies up to
/// [`MAX_WHOLE_COPIES`]: a slow 6-blade fan at 240 fps over a mottled wall read 1-fold (each
/// blade's edges take the contrast of what lies behind them), yet came back every sixth of
/// its measured turn, 0.83 deep. So does one coming back after one or two copies' turn of a
/// multiple of a measured symmetry, up to [`MAX_PROVEN_COPIES`]: the picture's symmetry is
/// judged up to 8-fold, so a wheel with 28 thin spokes read 7-fold, and came back (0.50
/// deep, its spokes thin against the scene behind them) every 28th of its turn.
fn repeat_copies(ratio: f64, symmetry: u32, tolerance: f64, whole: bool) -> Option<u32> {
    let folds = symmetry.max(4);
    let near = |expected: f64| (ratio - expected).abs() <= tolerance * expected;
    let turns_of = |m: u32, turns: u32| (1..=turns).any(|n| near(f64::from(m) / f64::from(n)));
    (1..=folds)
        .find(|&m| turns_of(m, 8))
        .or_else(|| {
            let more = folds + 1..=MAX_WHOLE_COPIES;
            more.filter(|_| whole).find(|&m| near(f64::from(m)))
        })
        .or_else(|| {
            let mut multiples = (2..=MAX_PROVEN_COPIES / symmetry.max(1)).map(|j| j * symmetry);
            (symmetry >= 2)
                .then(|| multiples.find(|&m| m > folds && turns_of(m, 2)))
                .flatten()
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `None` when `rpm` (with the angle series that produced it) explains the repeat.
    fn check_repeat(
        rpm: f64,
        repeat: &RepeatPeriod,
        angle_series: &[(f64, f64)],
        symmetry: u32,
    ) -> Option<UnexplainedRepeat> {
        unexplained_by(
            rpm,
            &verdict_of(rpm, repeat, angle_series, symmetry),
            repeat,
        )
    }

    /// The copies a whole repeat shows past `symmetry`, where they explain `rpm`.
    fn copies_shown(
        rpm: f64,
        repeat: &RepeatPeriod,
        angle_series: &[(f64, f64)],
        symmetry: u32,
    ) -> Option<u32> {
        copies_past(
            &verdict_of(rpm, repeat, angle_series, symmetry),
            repeat,
            symmetry,
        )
    }

    #[test]
    fn repeats_that_symmetry_and_whole_turns_explain() {
        // One turn; a third of a turn of a 3-arm spinner; two turns (a fast clip whose
        // first clear repeat comes after two); two thirds of a turn.
        for (ratio, copies) in [(1.0, 1), (3.0, 3), (0.5, 1), (1.5, 3), (0.75, 3)] {
            assert_eq!(
                repeat_copies(ratio * 1.01, 1, 0.025, false),
                Some(copies),
                "{ratio}"
            );
        }
        // A picture that repeats 20 % sooner than the measured speed allows.
        assert_eq!(repeat_copies(1.2, 1, 0.025, false), None);
        assert_eq!(repeat_copies(1.09, 1, 0.025, false), None);
        // Five-fold symmetry only counts when it was measured, or when the picture comes
        // back whole after exactly a fifth of a turn.
        assert_eq!(repeat_copies(5.0, 1, 0.025, false), None);
        assert_eq!(repeat_copies(5.0, 5, 0.025, false), Some(5));
        assert_eq!(repeat_copies(5.0 * 1.01, 1, 0.025, true), Some(5));
        assert_eq!(repeat_copies(6.0 * 0.99, 1, 0.025, true), Some(6));
        // Not as several folds, nor past eight copies.
        assert_eq!(repeat_copies(2.5, 1, 0.025, true), None);
        assert_eq!(repeat_copies(9.0, 1, 0.025, true), None);
    }

    #[test]
    fn a_repeat_counts_copies_a_multiple_of_the_measured_symmetry() {
        // A 28-spoke wheel read 7-fold, coming back in part every 28th (or 14th) of its
        // turn; a 24-spoke one read 8-fold, every 12th: two spokes' turn.
        assert_eq!(repeat_copies(28.45, 7, 0.065, false), Some(28));
        assert_eq!(repeat_copies(14.2, 7, 0.065, false), Some(14));
        assert_eq!(repeat_copies(11.9, 8, 0.065, false), Some(24));
        // Read 1-fold, no symmetry to be a multiple of; read 7-fold, 30 copies are not one.
        assert_eq!(repeat_copies(28.45, 1, 0.065, false), None);
        assert_eq!(repeat_copies(30.0, 7, 0.02, false), None);
        // Nor past the most a repeat proves.
        assert_eq!(repeat_copies(56.0, 7, 0.02, false), None);
    }

    #[test]
    fn copies_the_symmetry_did_not_show_stand_only_where_the_frames_settle_their_fold() {
        // 28 spokes (a 12.9° fold) read 7-fold, coming back in part after 10 frames.
        let partial = RepeatPeriod {
            depth: 0.5,
            ..repeat(10.0, 60.0)
        };
        // 1.29°/frame (12.9 RPM at 60 fps) is a tenth of the fold: it stands.
        assert!(matches!(
            verdict(12.86, &partial, 7),
            Verdict::Explained { copies: 28 }
        ));
        // Coming back after 2 frames at 6.43°/frame, half the fold: the frames cannot
        // settle it.
        let fast = RepeatPeriod {
            depth: 0.5,
            ..repeat(2.0, 60.0)
        };
        assert!(matches!(
            verdict(12.86, &fast, 7),
            Verdict::HiddenCopies { copies: 28, .. }
        ));
    }

    #[test]
    fn a_whole_repeat_after_one_copy_of_the_chosen_turn_proves_the_copies() {
        // A 24-spoke wheel read 1-fold at 3°/frame, 60 fps, coming back whole after 5
        // frames: a 24th of a turn.
        let spoke = RepeatPeriod {
            depth: 0.84,
            ..repeat(5.0, 60.0)
        };
        assert_eq!(copies_proven(180.0, 360.0, &spoke), Some(24));
        // Read 8-fold, the step is judged within its fold (a 45° step on is the same).
        assert_eq!(copies_proven(180.0 + 45.0 * 60.0, 45.0, &spoke), Some(24));
        // Coming back only in part, or not after a whole number of copies, it proves none.
        let partial = RepeatPeriod {
            depth: 0.6,
            ..spoke
        };
        assert_eq!(copies_proven(180.0, 360.0, &partial), None);
        assert_eq!(copies_proven(180.0 * 1.02, 360.0, &spoke), None);
        // A whole turn proves no symmetry; nor does a step too small to follow.
        assert_eq!(copies_proven(360.0 * 60.0 / 5.0, 360.0, &spoke), None);
        assert_eq!(copies_proven(1.0, 360.0, &spoke), None);
    }

    fn repeat(frames: f64, fps: f64) -> RepeatPeriod {
        RepeatPeriod {
            frames,
            seconds: frames / fps,
            centre_s: 0.5,
            depth: 0.99,
        }
    }

    #[test]
    fn a_repeat_showing_copies_the_symmetry_did_not_must_settle_the_answer_on_their_fold() {
        // 1200 RPM at 120 fps, read 1-fold: 60°/frame. A picture repeating every 3 frames
        // (180°) shows two copies, 180° apart, and 60°/frame is a third of that fold: the
        // frames no longer settle it, and the repeat as one whole turn (2400 RPM) is offered.
        let unexplained = check_repeat(1200.0, &repeat(3.0, 120.0), &[], 1)
            .expect("a repeat the answer does not settle");
        assert!((unexplained.candidate.rpm - 2400.0).abs() < 1e-6);
        // 300 RPM at 120 fps: 15°/frame, well inside the 180° fold: it stands.
        assert!(check_repeat(300.0, &repeat(12.0, 120.0), &[], 1).is_none());
        // Copies the symmetry knew of stand as before, and so do copies that come back only
        // in part (arms told apart by colour).
        assert!(check_repeat(1200.0, &repeat(3.0, 120.0), &[], 2).is_none());
        let partial = RepeatPeriod {
            depth: 0.5,
            ..repeat(3.0, 120.0)
        };
        assert!(check_repeat(1200.0, &partial, &[], 1).is_none());
    }

    #[test]
    fn a_speed_is_judged_against_the_repeat_by_the_turn_its_frames_show() {
        // 30°/frame at 120 fps (600 RPM) over a repeat 12 frames long: a whole turn; so for
        // its aliases a whole turn a frame faster or slower (7800, 6600 RPM).
        let repeat = repeat(12.0, 120.0);
        for rpm in [600.0, 7800.0, 6600.0] {
            assert!(
                (apparent_turn_deg(rpm, &repeat) - 360.0).abs() < 1e-6,
                "{rpm}"
            );
        }
    }

    #[test]
    fn an_answer_picked_off_the_ladder_is_judged_by_the_turn_its_frames_show() {
        // A 2-blade fan at 1874 RPM, 60 fps: its picture comes back every half turn of the
        // 7.43° a frame the frames show (24.2 frames). A shear pulled the frames' turn to
        // 6.26° a frame (62.6 RPM): no symmetry explains the repeat at that turn, so the
        // 1735.7 RPM a range picked from it is in doubt, and the repeat as one whole turn is
        // offered.
        let half_turn = RepeatPeriod {
            depth: 0.82,
            ..repeat(24.23, 60.0)
        };
        let unexplained = unexplained_turn(1735.7, 6.26, &half_turn, 1)
            .expect("a pulled turn the repeat contradicts");
        assert!((unexplained.candidate.rpm - 60.0 * 60.0 / 24.23).abs() < 1e-6);
        // At the step the frames should have shown, two copies explain it, whatever rung.
        assert!(unexplained_turn(1874.0, 7.43, &half_turn, 1).is_none());
        // Coming back only in part, it may be look-alikes many turns on: the hint stands.
        let partial = RepeatPeriod {
            depth: 0.69,
            ..half_turn
        };
        assert!(unexplained_turn(1735.7, 6.26, &partial, 1).is_none());
        // A 3-fold object at 250 RPM, 30 fps, shows 50° a frame (its 170° a frame rung,
        // wrapped into its fold) and comes back after 12 frames: five folds explain it, so
        // the 250 a range picked stands.
        assert!(unexplained_turn(250.0, 50.0, &repeat(12.0, 30.0), 3).is_none());
    }

    #[test]
    fn a_whole_repeat_after_one_fold_of_many_copies_explains_the_answer() {
        // A 6-blade fan at 68 RPM, 240 fps, read 1-fold: its picture comes back whole every
        // sixth of a turn (about 35.3 frames), and 1.7°/frame settles a 60° fold.
        let sixth = repeat(240.0 * 60.0 / 68.0 / 6.0, 240.0);
        assert!(check_repeat(68.0, &sixth, &[], 1).is_none());
        assert_eq!(copies_shown(68.0, &sixth, &[], 1), Some(6));
        assert_eq!(copies_shown(68.0, &sixth, &[], 6), None);
        // Coming back only in part, it proves no such symmetry.
        let partial = RepeatPeriod {
            depth: 0.5,
            ..sixth
        };
        assert!(check_repeat(68.0, &partial, &[], 1).is_some());
        assert_eq!(copies_shown(68.0, &partial, &[], 1), None);
        // Six copies at 25°/frame (1020 RPM, the repeat 2.4 frames on) would not be settled.
        let fast = repeat(240.0 * 60.0 / 1020.0 / 6.0, 240.0);
        assert!(check_repeat(1020.0, &fast, &[], 1).is_some());
    }
}

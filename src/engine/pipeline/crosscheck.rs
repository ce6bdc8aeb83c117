//! The polar answer checked against the picture's repeat period, which needs no geometry:
//! the answer must explain it as some whole number of symmetric copies over whole turns.

use super::REPEAT_TOLERANCE;
use super::answer::Answer;
use super::decision::Decision;
use super::series::interpolate;
use crate::engine::similarity::RepeatPeriod;
use crate::engine::types::{Candidate, CandidateOrigin, DecidedBy, Status};

/// What a repeat the answer cannot explain suggests instead.
pub(super) struct UnexplainedRepeat {
    /// The repeat taken as one whole turn.
    pub candidate: Candidate,
    pub note: String,
}

/// An `ok` answer judged against the repeat: `None` when it explains it, or when a hint or
/// the blur picked the answer off the ladder (every rung gives the same pictures, so their
/// repeat cannot judge it).
pub(super) fn judge_answer(
    answer: &Answer,
    decision: &Decision,
    repeat: &RepeatPeriod,
    angle_series: &[(f64, f64)],
    symmetry: u32,
) -> Option<UnexplainedRepeat> {
    let picked_off_the_frames = matches!(
        decision.decided_by,
        Some(DecidedBy::ExpectedRpm | DecidedBy::MotionBlur)
    );
    if answer.status != Status::Ok || picked_off_the_frames {
        return None;
    }
    check_repeat(answer.rpm?, repeat, angle_series, symmetry)
}

/// `None` when `rpm` (with the angle series that produced it) explains the repeat.
fn check_repeat(
    rpm: f64,
    repeat: &RepeatPeriod,
    angle_series: &[(f64, f64)],
    symmetry: u32,
) -> Option<UnexplainedRepeat> {
    // The repeat spans may reach past the window, where the object has slowed: the polar
    // angle series says how far it turned over the same span.
    let span = (
        repeat.centre_s - 0.5 * repeat.seconds,
        repeat.centre_s + 0.5 * repeat.seconds,
    );
    let turned = match (
        interpolate(angle_series, span.0),
        interpolate(angle_series, span.1),
    ) {
        (Some(a), Some(b)) => (b - a).abs(),
        _ => rpm * 6.0 * repeat.seconds,
    };
    let ratio = 360.0 / turned.max(1e-9);
    // A repeat a few frames long is located to a fraction of a frame only.
    let tolerance = REPEAT_TOLERANCE + 0.2 / repeat.frames;
    let explained = explains_repeat(ratio, symmetry, tolerance);
    tracing::debug!(ratio, explained, tolerance, "repeat cross-check");
    if explained {
        return None;
    }
    // The polar angles are in doubt here, so no slow-down taken from them: the mean speed
    // over the repeat's span.
    let whole_turn = 60.0 / repeat.seconds;
    Some(UnexplainedRepeat {
        candidate: Candidate {
            rpm: whole_turn,
            score: repeat.depth,
            origin: CandidateOrigin::Repeat,
        },
        note: format!(
            "the picture repeats every {:.3} s, which {rpm:.1} RPM does not explain by any \
             symmetry; if that repeat is one whole turn the speed was {whole_turn:.1} RPM \
             over {:.2}–{:.2} s",
            repeat.seconds, span.0, span.1
        ),
    })
}

/// Whether a repeat `ratio` (repeat rate over rotation rate) is, within the relative
/// `tolerance`, some n/m turns of an object that looks the same after 1/m turn: m up to 4
/// (or the measured symmetry), n up to 8 (the first clear repeat of a fast clip can be
/// several turns on, where a whole frame happens to land near it).
fn explains_repeat(ratio: f64, symmetry: u32, tolerance: f64) -> bool {
    let folds = symmetry.max(4);
    (1..=folds).any(|m| {
        (1..=8).any(|n| {
            let expected = m as f64 / n as f64;
            (ratio - expected).abs() <= tolerance * expected
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeats_that_symmetry_and_whole_turns_explain() {
        // One turn; a third of a turn of a 3-arm spinner; two turns (a fast clip whose
        // first clear repeat comes after two); two thirds of a turn.
        for ratio in [1.0, 3.0, 0.5, 1.5, 0.75] {
            assert!(explains_repeat(ratio * 1.01, 1, 0.025), "{ratio}");
        }
        // A picture that repeats 20 % sooner than the measured speed allows.
        assert!(!explains_repeat(1.2, 1, 0.025));
        assert!(!explains_repeat(1.09, 1, 0.025));
        // Five-fold symmetry only counts when it was measured.
        assert!(!explains_repeat(5.0, 1, 0.025));
        assert!(explains_repeat(5.0, 5, 0.025));
    }
}

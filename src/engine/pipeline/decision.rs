//! Fusion and candidates: which polar hypothesis is the answer, which other speeds explain
//! the clip as well, and how much to believe it.

use super::AMBIGUITY_MARGIN;
use super::polar_pass::PolarOutcome;
use crate::engine::angle::TrackRate;
use crate::engine::estimate::{Hypothesis, alias_speeds};
use crate::engine::types::{Candidate, CandidateOrigin, Flag, MeasureOptions, Status};

pub(super) struct Decision {
    pub chosen: Option<Hypothesis>,
    pub status: Status,
    pub candidates: Vec<Candidate>,
    pub flags: Vec<Flag>,
    pub notes: Vec<String>,
}

fn rpm_of(h: &Hypothesis) -> f64 {
    h.model.omega.abs() / 6.0
}

/// Picks the speed: hints first (expected range), then agreement with the tracks where they
/// are reliable, then the best correlation; says `ambiguous` when the evidence cannot choose.
pub(super) fn decide(
    polar: &PolarOutcome,
    tracks: Option<TrackRate>,
    options: &MeasureOptions,
    frame_interval: f64,
) -> Decision {
    let mut flags = Vec::new();
    let mut notes = Vec::new();
    let mut pool: Vec<&Hypothesis> = polar.hypotheses.iter().filter(|h| h.score > 0.1).collect();
    if let Some(range) = options.expected_rpm {
        let before = pool.len();
        pool.retain(|h| range.contains(rpm_of(h)));
        if pool.is_empty() && before > 0 {
            flags.push(Flag::HintExcludesAll);
            notes.push(format!(
                "no measured speed lies in the expected range {}–{} RPM",
                range.lo, range.hi
            ));
        }
    }
    let Some(best) = pool.first().copied() else {
        return Decision {
            chosen: None,
            status: Status::Failed,
            candidates: Vec::new(),
            flags,
            notes,
        };
    };
    let mut chosen = best;
    if let Some(t) = tracks {
        let tracks_rpm = t.rate_deg_s.abs() / 6.0;
        if let Some(agreeing) = pool
            .iter()
            .find(|h| (rpm_of(h) - tracks_rpm).abs() <= 0.04 * tracks_rpm && t.points_used >= 10)
        {
            chosen = agreeing;
        }
    }
    let rivals: Vec<&Hypothesis> = pool
        .iter()
        .copied()
        .filter(|h| {
            !std::ptr::eq(*h, chosen) && (rpm_of(h) - rpm_of(chosen)).abs() > 0.03 * rpm_of(chosen)
        })
        .collect();
    let close_rivals = rivals
        .iter()
        .filter(|h| h.score >= chosen.score - AMBIGUITY_MARGIN)
        .count();
    if polar.symmetry_gray > 1 {
        flags.push(Flag::SymmetricObject);
        notes.push(format!(
            "the object's shape repeats every {:.0}° ({}-fold); colour {} it",
            360.0 / polar.symmetry_gray as f64,
            polar.symmetry_gray,
            if polar.symmetry_full > 1 {
                "does not break"
            } else {
                "breaks"
            }
        ));
    }
    let step = chosen.model.omega.abs() * frame_interval;
    let near_fold_limit = step > 0.8 * polar.fold_deg / 2.0;
    let mut status = Status::Ok;
    // Tracks cannot settle a symmetric ambiguity: a tracker, too, follows each patch to the
    // nearest look-alike. They only pick among hypotheses above.
    if close_rivals > 0 && options.expected_rpm.is_none() {
        status = Status::Ambiguous;
    }
    if near_fold_limit && options.expected_rpm.is_none() {
        status = Status::Ambiguous;
        flags.push(Flag::Aliased);
        notes.push(format!(
            "the object turns {step:.0}° between frames, close to the {:.0}° at which speeds cannot be told apart",
            polar.fold_deg / 2.0
        ));
    }
    let mut candidates = vec![Candidate {
        rpm: rpm_of(chosen),
        score: chosen.score,
        origin: CandidateOrigin::Measured,
    }];
    for h in &rivals {
        candidates.push(Candidate {
            rpm: rpm_of(h),
            score: h.score,
            origin: CandidateOrigin::Symmetry,
        });
    }
    // Faster speeds that would give the same pictures (beyond the sampling limit).
    let max_rpm = (360.0 / frame_interval / 6.0) * 1.5;
    for speed in alias_speeds(chosen.model.omega, frame_interval, polar.fold_deg, max_rpm) {
        if candidates
            .iter()
            .all(|c| (c.rpm - speed).abs() > 0.03 * speed.max(1.0))
        {
            candidates.push(Candidate {
                rpm: speed,
                score: 0.0,
                origin: CandidateOrigin::Alias,
            });
        }
    }
    if let Some(range) = options.expected_rpm {
        candidates.retain(|c| range.contains(c.rpm));
    }
    Decision {
        chosen: Some(chosen.clone()),
        status,
        candidates,
        flags,
        notes,
    }
}

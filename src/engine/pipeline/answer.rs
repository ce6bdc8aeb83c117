//! The answer the chosen method gives: the speed, its uncertainty, status and candidates.

use super::decision::Decision;
use crate::engine::angle::TrackRate;
use crate::engine::types::{Candidate, CandidateOrigin, Method, Status};

pub(super) struct Answer {
    pub rpm: Option<f64>,
    pub rpm_uncertainty: Option<f64>,
    pub status: Status,
    pub candidates: Vec<Candidate>,
    /// Signed deg/s of the chosen speed, for following it over the whole clip.
    pub rate_deg_s: Option<f64>,
    pub notes: Vec<String>,
}

impl Answer {
    fn none() -> Self {
        Self {
            rpm: None,
            rpm_uncertainty: None,
            status: Status::Failed,
            candidates: Vec::new(),
            rate_deg_s: None,
            notes: Vec::new(),
        }
    }

    /// No speed, no status but `failed`, and no candidates to go with it.
    pub fn fail_without_speed(&mut self) {
        if self.status == Status::Failed || self.rpm.is_none() {
            self.status = Status::Failed;
            self.rpm = None;
            self.rpm_uncertainty = None;
            self.candidates.clear();
        }
    }

    fn from_tracks(r: TrackRate) -> Self {
        let rpm = r.rate_deg_s.abs() / 6.0;
        Self {
            rpm: Some(rpm),
            rpm_uncertainty: Some(r.standard_error / 6.0),
            status: Status::Ok,
            candidates: vec![Candidate {
                rpm,
                score: 1.0,
                origin: CandidateOrigin::Measured,
            }],
            rate_deg_s: Some(r.rate_deg_s),
            notes: Vec::new(),
        }
    }
}

/// The method's answer; `fused` falls back on the tracks when the polar method found none.
pub(super) fn answer(
    method: Method,
    decision: Option<&Decision>,
    polar_window_rate: Option<(f64, f64)>,
    tracks_rate: Option<TrackRate>,
) -> Answer {
    match method {
        Method::Tracks => tracks_rate
            .map(Answer::from_tracks)
            .unwrap_or_else(Answer::none),
        Method::Polar | Method::Fused => match (decision, polar_window_rate, tracks_rate) {
            (Some(d), Some((rate, error)), _) => Answer {
                rpm: Some(rate.abs() / 6.0),
                rpm_uncertainty: Some(error / 6.0),
                status: d.status,
                candidates: d.candidates.clone(),
                rate_deg_s: Some(rate),
                notes: Vec::new(),
            },
            (_, _, Some(r)) if method == Method::Fused => {
                let mut answer = Answer::from_tracks(r);
                answer
                    .notes
                    .push("polar correlation failed; the answer is the tracks method's".into());
                answer
            }
            _ => Answer::none(),
        },
    }
}

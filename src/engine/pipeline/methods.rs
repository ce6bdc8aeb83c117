//! Each method's own figure, as reported in `methods`: the tracks (the thesis's method), the
//! tracked points' plane homography, the polar correlation and the picture's self-similarity.

use super::timeline::Timeline;
use crate::engine::angle::TrackRate;
use crate::engine::homography::PlaneRotation;
use crate::engine::rectify::Rectification;
use crate::engine::similarity::{RepeatPeriod, repeat_period};
use crate::engine::types::{EllipseParams, MethodEstimate};

/// What each method's figure is made from.
pub(super) struct Figures<'a> {
    /// (reliable trajectories, rate), when the tracks method ran.
    pub tracks: Option<(usize, Option<TrackRate>)>,
    pub plane: Option<&'a PlaneRotation>,
    pub polar_ran: bool,
    pub polar_located: bool,
    pub polar_window_rate: Option<(f64, f64)>,
    pub period: Option<&'a RepeatPeriod>,
    /// The fold one repeat of the picture stands for.
    pub fold_deg: f64,
}

/// Every method's figure, in the order `methods` reports them.
pub(super) fn figures(f: &Figures<'_>) -> Vec<MethodEstimate> {
    let ran_tracks = f.tracks.is_some();
    let (kept, rate) = f.tracks.unwrap_or((0, None));
    vec![
        tracks_estimate(ran_tracks, kept, rate),
        homography_estimate(ran_tracks, f.plane),
        polar_estimate(f.polar_ran, f.polar_located, f.polar_window_rate),
        self_similarity_estimate(f.period, f.fold_deg),
    ]
}

fn figure(method: &str, rate_deg_s: f64, error_deg_s: f64) -> MethodEstimate {
    MethodEstimate {
        method: method.into(),
        rpm: Some(rate_deg_s.abs() / 6.0),
        rpm_uncertainty: Some(error_deg_s / 6.0),
        note: None,
    }
}

fn no_figure(method: &str, why: &str) -> MethodEstimate {
    MethodEstimate {
        method: method.into(),
        rpm: None,
        rpm_uncertainty: None,
        note: Some(why.into()),
    }
}

/// `ran`: whether the tracks method ran; `kept`: its reliable trajectories.
fn tracks_estimate(ran: bool, kept: usize, rate: Option<TrackRate>) -> MethodEstimate {
    match (ran, rate) {
        (false, _) => no_figure("tracks", "not run"),
        (true, None) => no_figure("tracks", &format!("{kept} reliable trajectories: too few")),
        (true, Some(r)) => figure("tracks", r.rate_deg_s, r.standard_error),
    }
}

fn homography_estimate(ran: bool, plane: Option<&PlaneRotation>) -> MethodEstimate {
    match (ran, plane) {
        (false, _) => no_figure("homography", "not run"),
        (true, None) => no_figure("homography", "too few points followed between frames"),
        (true, Some(p)) => figure("homography", p.rate_deg_s, p.standard_error),
    }
}

/// `located`: whether a geometry was found; `rate`: the window's (deg/s, standard error).
fn polar_estimate(ran: bool, located: bool, rate: Option<(f64, f64)>) -> MethodEstimate {
    match (ran, located, rate) {
        (false, _, _) => no_figure("polar", "not run"),
        (true, false, _) => no_figure("polar", "the object could not be located"),
        (true, true, None) => no_figure("polar", "no consistent rotation between frames"),
        (true, true, Some((r, e))) => figure("polar", r, e),
    }
}

/// How soon the picture of the window's frames repeats (their partners may lie past the
/// window), with no geometry at all beyond the object's outline as a mask.
pub(super) fn self_similarity(
    timeline: &Timeline,
    object: Option<EllipseParams>,
) -> Option<RepeatPeriod> {
    let e = object?;
    let rect = Rectification::from_ellipse(&e);
    repeat_period(&timeline.frames, timeline.window.clone(), |x, y| {
        let (u, v) = rect.to_plane(x, y);
        u.hypot(v) <= e.a * 0.95
    })
}

/// The repeat as a speed: one repeat is one symmetric copy (`fold_deg`) turned.
pub(super) fn self_similarity_estimate(
    period: Option<&RepeatPeriod>,
    fold_deg: f64,
) -> MethodEstimate {
    let Some(p) = period else {
        return no_figure(
            "self_similarity",
            "the picture does not repeat within the clip",
        );
    };
    let rpm = (fold_deg / 360.0) * 60.0 / p.seconds;
    MethodEstimate {
        method: "self_similarity".into(),
        rpm: Some(rpm),
        // A tenth of a frame in where the repeat is found.
        rpm_uncertainty: Some(rpm * 0.1 / p.frames.max(1e-9)),
        note: None,
    }
}

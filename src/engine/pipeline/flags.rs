//! Quality flags: what a person should know about how far to trust the answer.

use crate::engine::locate::SweptRegion;
use crate::engine::types::Flag;

/// The facts the flags are read from.
pub(super) struct Evidence<'a> {
    pub view_angle_deg: Option<f64>,
    /// Reliable trajectories, when the tracks method ran.
    pub tracks_kept: Option<usize>,
    pub swept: Option<&'a SweptRegion>,
    /// How well the polar pass followed the frames (`PolarOutcome::follow_score`), when it ran.
    pub polar_follow_score: Option<f64>,
    /// Each method's rate, deg/s.
    pub tracks_rate: Option<f64>,
    pub homography_rate: Option<f64>,
    pub polar_rate: Option<f64>,
    pub rpm: Option<f64>,
    pub rpm_uncertainty: Option<f64>,
}

/// Whether the object shows too little texture, or its motion is followed too weakly, for
/// its frames to be trusted on their own.
pub(super) fn low_texture(swept: Option<&SweptRegion>, polar_follow_score: Option<f64>) -> bool {
    swept.is_none_or(|s| s.contrast < 2.0) || polar_follow_score.is_some_and(|s| s < 0.3)
}

/// The flags the evidence raises.
pub(super) fn quality_flags(e: &Evidence<'_>) -> Vec<Flag> {
    let mut flags = Vec::new();
    if e.view_angle_deg.is_some_and(|a| a > 75.0) {
        flags.push(Flag::ViewTooOblique);
    }
    if e.tracks_kept.is_some_and(|kept| kept < 5) {
        flags.push(Flag::TooFewReliablePoints);
    }
    if low_texture(e.swept, e.polar_follow_score) {
        flags.push(Flag::LowTexture);
    }
    if let Some(p) = e.polar_rate.map(f64::abs) {
        let differs = |other: f64| (other.abs() - p).abs() > 0.03 * p;
        if e.tracks_rate.is_some_and(differs) && e.tracks_kept.is_some_and(|k| k >= 10) {
            flags.push(Flag::MethodsDisagree);
        }
        // The tracked points' plane motion needs no geometry: where it was measured, a polar
        // answer far from it has probably misjudged the centre.
        if e.homography_rate.is_some_and(differs) {
            flags.push(Flag::MethodsDisagree);
        }
    }
    if let (Some(value), Some(error)) = (e.rpm, e.rpm_uncertainty)
        && value < 3.0 * error.max(0.05)
    {
        flags.push(Flag::NoRotation);
    }
    flags
}

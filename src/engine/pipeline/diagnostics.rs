//! What the pictures and a person checking the answer need, in display pixels.

use super::geometry::ChosenGeometry;
use super::tracks::TracksOutcome;
use crate::engine::decode::DecodedClip;
use crate::engine::types::{Diagnostics, EllipseParams, TrackSummary};

/// The parts of a measurement the diagnostics show.
pub(super) struct Shown<'a> {
    pub tracker: String,
    pub analysed_frames: usize,
    pub object: Option<EllipseParams>,
    pub geometry: Option<&'a ChosenGeometry>,
    pub tracks: Option<&'a TracksOutcome>,
    pub angle_series: Vec<(f64, f64)>,
    pub angle_fit: Option<(f64, f64)>,
    pub symmetry_order: u32,
    pub self_similarity_period_s: Option<f64>,
    pub view_angle_deg: Option<f64>,
    pub notes: Vec<String>,
}

/// Maps working-picture geometry back to display pixels.
pub(super) fn diagnostics(
    clip: &DecodedClip,
    shown: Shown<'_>,
    window: Option<crate::engine::types::TimeWindow>,
) -> Diagnostics {
    let scale = clip.scale;
    let to_display = |e: EllipseParams| {
        let (cx, cy) = clip.to_display(e.cx, e.cy);
        EllipseParams {
            cx,
            cy,
            a: e.a / scale,
            b: e.b / scale,
            theta: e.theta,
        }
    };
    let track_to_display = |s: &TrackSummary| {
        let (x, y) = clip.to_display(s.x, s.y);
        TrackSummary {
            x,
            y,
            ellipse: s.ellipse.map(to_display),
            kept: s.kept,
        }
    };
    Diagnostics {
        tracker: shown.tracker,
        analysed_frames: shown.analysed_frames,
        window,
        working_scale: scale,
        object_ellipse: shown.object.map(to_display),
        rotation_centre: shown
            .geometry
            .map(|g| g.axis)
            .or_else(|| shown.object.map(|e| (e.cx, e.cy)))
            .map(|(x, y)| clip.to_display(x, y)),
        tracks: shown
            .tracks
            .map(|t| t.summaries.iter().map(track_to_display).collect())
            .unwrap_or_default(),
        tracks_total: shown.tracks.map(|t| t.summaries.len()).unwrap_or(0),
        tracks_kept: shown.tracks.map(|t| t.kept).unwrap_or(0),
        polar_ring: shown.geometry.map(|g| g.correlator.grid.ring),
        angle_series: shown.angle_series,
        angle_fit: shown.angle_fit,
        symmetry_order: shown.symmetry_order,
        self_similarity_period_s: shown.self_similarity_period_s,
        view_angle_deg: shown.view_angle_deg,
        notes: shown.notes,
    }
}

//! What the pictures and a person checking the answer need, in display pixels.

use crate::engine::decode::ClipReading;
use crate::engine::types::{Diagnostics, EllipseParams, TrackSummary};

/// Maps the diagnostics' working-picture geometry (outline, rotation centre, tracks) back to
/// the clip's display pixels.
pub(super) fn in_display_pixels(clip: &ClipReading, working: Diagnostics) -> Diagnostics {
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
    let track_to_display = |s: TrackSummary| {
        let (x, y) = clip.to_display(s.x, s.y);
        TrackSummary {
            x,
            y,
            ellipse: s.ellipse.map(to_display),
            kept: s.kept,
        }
    };
    Diagnostics {
        working_scale: scale,
        object_ellipse: working.object_ellipse.map(to_display),
        rotation_centre: working.rotation_centre.map(|(x, y)| clip.to_display(x, y)),
        tracks: working.tracks.into_iter().map(track_to_display).collect(),
        ..working
    }
}

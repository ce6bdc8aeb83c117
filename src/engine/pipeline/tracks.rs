//! The thesis's method: a grid of tracked points → one ellipse per trajectory → the
//! reliable ellipses' common ellipse → per-step angles with its robust filtering.

use super::{MAX_TRACK_POINTS, MIN_FRAMES, PSI};
use crate::engine::angle::{TrackRate, robust_rate, step_rates};
use crate::engine::error::EngineError;
use crate::engine::fit::{SelectionParams, fit_ellipse, select_reliable};
use crate::engine::image::Frame;
use crate::engine::locate::SweptRegion;
use crate::engine::rectify::Rectification;
use crate::engine::track::{Track, Tracker, grid_points};
use crate::engine::types::{EllipseParams, TrackSummary};

/// What the tracks method found.
pub(super) struct TracksOutcome {
    pub summaries: Vec<TrackSummary>,
    pub common: Option<EllipseParams>,
    pub kept: usize,
    pub rate: Option<TrackRate>,
    /// Every query point's track through the window.
    pub tracks: Vec<Track>,
}

/// Tracks a grid of points over the swept region through `frames` (the window's).
pub(super) fn run_tracks(
    tracker: &dyn Tracker,
    frames: &[Frame],
    swept: Option<&SweptRegion>,
) -> Result<TracksOutcome, EngineError> {
    let (w, h) = (frames[0].width(), frames[0].height());
    let region: Box<dyn Fn(f64, f64) -> bool> = match swept {
        Some(s) => {
            let rect = Rectification::from_ellipse(&s.ellipse);
            let radius = s.ellipse.a * 1.05;
            Box::new(move |x, y| {
                let (u, v) = rect.to_plane(x, y);
                u.hypot(v) <= radius
            })
        }
        None => Box::new(|_, _| true),
    };
    let area = swept
        .map(|s| std::f64::consts::PI * s.ellipse.a * s.ellipse.b)
        .unwrap_or((w * h) as f64);
    let gamma = (area / MAX_TRACK_POINTS as f64).sqrt().max(3.0);
    let queries = grid_points(w, h, gamma, region);
    let tracks = tracker.track(frames, &queries)?;
    let times: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
    let min_length = (frames.len() * 2 / 3).max(MIN_FRAMES);
    let prefixes: Vec<Vec<(f64, f64)>> = tracks.iter().map(|t| t.valid_prefix()).collect();
    let ellipses: Vec<Option<EllipseParams>> = prefixes
        .iter()
        .map(|p| (p.len() >= min_length).then(|| fit_ellipse(p)).flatten())
        .collect();
    let max_axis = (w.max(h)) as f64;
    let (kept, common) = select_reliable(&ellipses, &SelectionParams::default(), max_axis);
    let rate = common.and_then(|c| {
        let rect = Rectification::from_ellipse(&c);
        let per_point: Vec<Vec<f64>> = kept
            .iter()
            .map(|&i| step_rates(&prefixes[i], &times[..prefixes[i].len()], &rect))
            .collect();
        (kept.len() >= 3)
            .then(|| robust_rate(&per_point, PSI))
            .flatten()
    });
    let summaries = queries
        .iter()
        .zip(&ellipses)
        .enumerate()
        .map(|(i, (q, e))| TrackSummary {
            x: q.0,
            y: q.1,
            ellipse: *e,
            kept: kept.contains(&i),
        })
        .collect();
    Ok(TracksOutcome {
        summaries,
        common,
        kept: kept.len(),
        rate,
        tracks,
    })
}

/// The trajectories' common ellipse (centre and shape) at the swept region's radius, when
/// a few trajectories agree on it.
pub(super) fn tracks_geometry(
    swept: Option<&SweptRegion>,
    tracks: Option<&TracksOutcome>,
) -> Option<EllipseParams> {
    let tracks = tracks.filter(|t| t.kept >= 4)?;
    let common = tracks.common?;
    let a = swept.map(|s| s.ellipse.a).unwrap_or(common.a);
    Some(EllipseParams {
        a,
        b: a * (common.b / common.a),
        ..common
    })
}

/// The object's outline: many agreeing trajectories give the shape precisely, the swept
/// region gives the size.
pub(super) fn choose_object_ellipse(
    swept: Option<&SweptRegion>,
    tracks: Option<&TracksOutcome>,
) -> Option<EllipseParams> {
    let from_tracks = tracks.filter(|t| t.kept >= 12).and_then(|t| t.common);
    match (swept, from_tracks) {
        (Some(s), Some(c)) => Some(EllipseParams {
            a: s.ellipse.a,
            b: s.ellipse.a * (c.b / c.a),
            ..c
        }),
        (Some(s), None) => Some(s.ellipse),
        (None, Some(c)) => Some(c),
        (None, None) => None,
    }
}

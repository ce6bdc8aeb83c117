//! Strings the stages together for one clip: decode → locate/track → fit → rectify →
//! angle (tracks and polar correlation) → estimate, and fuses the methods' answers.

use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use super::angle::{TrackRate, robust_rate, step_rates};
use super::decode::{self, DecodeRequest, DecodedClip};
use super::error::EngineError;
use super::estimate::{
    CorrelationCache, Hypothesis, alias_speeds, follow, initial_rates, solve_angles, speed_profile,
    window_rate,
};
use super::fit::{SelectionParams, fit_ellipse, select_reliable};
use super::homography::plane_rotation;
use super::image::Frame;
use super::locate::{SweptRegion, swept_region};
use super::polar::{
    Channels, PolarCorrelator, PolarGrid, PolarSpectra, difference_spectra, symmetry_score,
};
use super::rectify::{PlaneMap, Rectification};
use super::refine::{geometry_by_agreement, refine_axis};
use super::similarity::repeat_period;
use super::stats::median;
use super::track::{Track, Tracker, grid_points};
use super::types::{
    Candidate, CandidateOrigin, Diagnostics, EllipseParams, Flag, MeasureOptions, Measurement,
    Method, MethodEstimate, Status, TrackSummary,
};

/// Lets a caller watch and stop a running measurement.
pub struct JobControl<'a> {
    /// Called with the fraction done, 0.0..=1.0.
    pub progress: &'a (dyn Fn(f32) + Sync),
    /// Checked between stages; set it to stop with [`EngineError::Canceled`].
    pub cancel: &'a AtomicBool,
}

impl JobControl<'_> {
    fn checkpoint(&self, fraction: f32) -> Result<(), EngineError> {
        if self.cancel.load(Ordering::Relaxed) {
            return Err(EngineError::Canceled);
        }
        (self.progress)(fraction);
        Ok(())
    }
}

/// Longer side of the working picture, pixels. Rotation is measured from angles, so a few
/// hundred pixels across the object keep sub-0.1° precision while the maths stays fast.
pub const WORKING_SIDE: usize = 320;
/// The polar ring, as fractions of the object's radius. The innermost part is left out: a
/// hub or bearing cap there often does not turn with the object.
const POLAR_RING: (f64, f64) = (0.5, 0.95);
/// Fewest frames in the measurement window.
pub const MIN_FRAMES: usize = 6;
/// Query points the tracker follows at most (the grid spacing γ is chosen to fit).
const MAX_TRACK_POINTS: usize = 400;
/// The thesis's ψ for filtering per-step angles.
const PSI: f64 = 0.925;
/// Symmetry scores above this mean the object looks the same after 1/k turn.
const SYMMETRY_THRESHOLD: f64 = 0.75;
/// Relative slack when the repeat period is checked against the polar angles.
const REPEAT_TOLERANCE: f64 = 0.025;
/// Two hypotheses closer than this in mean correlation cannot be told apart.
const AMBIGUITY_MARGIN: f64 = 0.04;

/// A measurement engine with its tracker. Cheap to share between threads.
pub struct Engine {
    tracker: Box<dyn Tracker>,
}

/// What the tracks method found.
struct TracksOutcome {
    summaries: Vec<TrackSummary>,
    common: Option<EllipseParams>,
    kept: usize,
    rate: Option<TrackRate>,
    /// Every query point's track through the window.
    tracks: Vec<Track>,
}

/// What the polar method found.
struct PolarOutcome {
    hypotheses: Vec<Hypothesis>,
    fold_deg: f64,
    symmetry_gray: u32,
    symmetry_full: u32,
    lag1_score: f64,
}

impl Engine {
    pub fn new(tracker: Box<dyn Tracker>) -> Self {
        Self { tracker }
    }

    pub fn tracker_name(&self) -> String {
        self.tracker.name()
    }

    /// Measures one clip file.
    pub fn measure(
        &self,
        path: &Path,
        options: &MeasureOptions,
        control: &JobControl<'_>,
    ) -> Result<Measurement, EngineError> {
        control.checkpoint(0.0)?;
        let started = Instant::now();
        let clip = decode::decode(
            path,
            &options.limits,
            &DecodeRequest {
                window: None,
                roi: options.roi,
                max_working_side: WORKING_SIDE,
                fps_hint: options.fps_hint,
            },
        )?;
        let decode_ms = started.elapsed().as_secs_f64() * 1e3;
        let mut measurement = self.measure_decoded(clip, options, control)?;
        measurement.timings_ms.insert("decode".into(), decode_ms);
        let total: f64 = measurement.timings_ms.values().sum();
        measurement.timings_ms.insert("total".into(), total);
        Ok(measurement)
    }

    /// Measures frames that are already decoded (the stages after `decode`).
    pub fn measure_decoded(
        &self,
        mut clip: DecodedClip,
        options: &MeasureOptions,
        control: &JobControl<'_>,
    ) -> Result<Measurement, EngineError> {
        let mut timings = BTreeMap::new();
        let mut notes = Vec::new();
        let mut flags = Vec::new();
        let frames = drop_repeated_frames(std::mem::take(&mut clip.frames));
        if frames.len() < clip.info.frame_count {
            flags.push(Flag::DuplicatedFrames);
        }
        let times: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
        let window = window_range(&times, options);
        if window.len() < MIN_FRAMES {
            return Err(EngineError::TooFewFrames {
                found: window.len(),
                needed: MIN_FRAMES,
            });
        }
        if clip.info.dropped_frames > 0 {
            flags.push(Flag::DroppedFrames);
        }
        if clip.info.duplicated_frames > 0 {
            flags.push(Flag::DuplicatedFrames);
        }
        control.checkpoint(0.3)?;

        // Where is the object? The swept region works at any speed.
        let stage = Instant::now();
        let swept = swept_region(&frames);
        timings.insert("locate".to_string(), ms(stage));
        control.checkpoint(0.4)?;

        // The thesis's pipeline: tracks → ellipses → reliable ellipses → per-step angles.
        let tracks = if options.method != Method::Polar {
            let stage = Instant::now();
            let outcome = self.run_tracks(&frames[window.clone()], swept.as_ref())?;
            timings.insert("track".to_string(), ms(stage));
            Some(outcome)
        } else {
            None
        };
        // The same tracks' plane motion: no ellipse or centre needed.
        let plane = tracks.as_ref().and_then(|t| {
            let stage = Instant::now();
            let plane = plane_rotation(&t.tracks, &times[window.clone()]);
            timings.insert("homography".to_string(), ms(stage));
            plane
        });
        control.checkpoint(0.6)?;

        // The object's ellipse: the trajectories' common ellipse where enough points were
        // tracked (precise shape), with the swept region's outer radius.
        let stage = Instant::now();
        let object = choose_object_ellipse(swept.as_ref(), tracks.as_ref());
        timings.insert("fit".to_string(), ms(stage));

        let frame_interval = median(&times.windows(2).map(|w| w[1] - w[0]).collect::<Vec<_>>())
            .unwrap_or(1.0 / 30.0);
        // The polar method works on differences of consecutive frames, each at the midpoint
        // of its two frames; the window's differences are those between its frames.
        let diff_times: Vec<f64> = times.windows(2).map(|w| 0.5 * (w[0] + w[1])).collect();
        let diff_window = window.start..window.end - 1;
        let window_diff_times = &diff_times[diff_window.clone()];
        let mut polar = None;
        let mut spectra_store = None;
        let mut object = object;
        let mut plane_map: Option<PlaneMap> = None;
        let mut rotation_axis: Option<(f64, f64)> = None;
        if options.method != Method::Tracks {
            // Candidate geometries: the swept region's (any speed, but a thick or tilted
            // object's silhouette can be off-centre), the trajectories' common ellipse (exact
            // where points could be followed), and the flicker picture's most concentric
            // one. The polar match itself decides: a wrong centre leaves inner rings that
            // do not enclose the axis, and the frames then agree less.
            // Each candidate is an outline (an imaged circle) and the image of the axis.
            let mut candidates: Vec<(EllipseParams, (f64, f64))> = Vec::new();
            if let Some(e) = object {
                candidates.push((e, (e.cx, e.cy)));
            }
            if let Some(t) = tracks_geometry(swept.as_ref(), tracks.as_ref()) {
                candidates.push((t, (t.cx, t.cy)));
                if let Some(s) = &swept {
                    candidates.push((s.ellipse, (t.cx, t.cy)));
                }
            }
            // With many agreeing tracks the object's ellipse is the tracks' own: judge it once.
            candidates.dedup();
            let mut best: Option<GeometryAttempt> = None;
            let stage = Instant::now();
            let mut polar_ms = 0.0;
            let attempt = |outline: EllipseParams,
                           axis: (f64, f64),
                           best: &mut Option<GeometryAttempt>,
                           polar_ms: &mut f64| {
                let judging = Instant::now();
                let Some(map) = PlaneMap::from_ellipse_and_axis(&outline, axis) else {
                    return;
                };
                // Judged on the window's frames (the measurement uses no others) at a coarser
                // sampling; the winner is measured finely over the whole clip afterwards.
                let (correlator, spectra) = polar_spectra(
                    map,
                    map.plane_radius(&outline),
                    &frames[window.clone()],
                    JUDGING_DETAIL,
                );
                let started = Instant::now();
                let outcome = run_polar(
                    &mut CorrelationCache::new(&correlator, &spectra),
                    window_diff_times,
                    0..window_diff_times.len(),
                    options,
                );
                *polar_ms += ms(started);
                let score = outcome.hypotheses.first().map(|h| h.score).unwrap_or(0.0);
                tracing::debug!(?outline, ?axis, score, ms = ms(judging), "geometry tried");
                if best.as_ref().is_none_or(|b| score > b.score) {
                    *best = Some(GeometryAttempt {
                        outline,
                        axis,
                        map,
                        score,
                        outcome,
                    });
                }
            };
            for (outline, axis) in candidates {
                attempt(outline, axis, &mut best, &mut polar_ms);
            }
            // Over whole turns a slightly wrong outline shape costs nothing, but over part of
            // a turn it bends the measured angle. A near-round outline may be a face-on view
            // that the object's thickness or shape stretches: when the window holds less than
            // a turn, judge the circle too.
            let window_s = times[window.end - 1] - times[window.start];
            let partial_turn_outline = best.as_ref().and_then(|b| {
                let rate = b.rough_rate()?;
                let round = b.outline.b > FACE_ON_RATIO * b.outline.a && b.outline.b < b.outline.a;
                (rate.abs() * window_s < 360.0 && round).then_some((b.outline, b.axis))
            });
            if let Some((outline, axis)) = partial_turn_outline {
                let circle = EllipseParams {
                    b: outline.a,
                    theta: 0.0,
                    ..outline
                };
                attempt(circle, axis, &mut best, &mut polar_ms);
            }
            control.checkpoint(0.75)?;
            // Under perspective the axis does not image at the outline's centre: search it
            // (and polish the outline) by how well frames agree, starting from the best
            // candidate and its speed (a rough one will do to choose frame pairs).
            let rough = best
                .as_ref()
                .and_then(|b| Some((b.outline, b.rough_rate()?)));
            if let Some((outline, rate)) = rough {
                let search = Instant::now();
                let concentric = refine_axis(&frames, &outline, rate);
                tracing::debug!(ms = ms(search), "axis by concentricity");
                if let Some(axis) = concentric {
                    attempt(outline, axis, &mut best, &mut polar_ms);
                }
                let search = Instant::now();
                let agreeing = geometry_by_agreement(&frames[window.clone()], &outline, rate);
                tracing::debug!(ms = ms(search), "axis by agreement");
                if let Some((outline, axis)) = agreeing {
                    attempt(outline, axis, &mut best, &mut polar_ms);
                }
            }
            timings.insert("rectify".to_string(), ms(stage) - polar_ms);
            timings.insert("angle".to_string(), polar_ms);
            if let Some(b) = best {
                let started = Instant::now();
                spectra_store = Some(polar_spectra(
                    b.map,
                    b.map.plane_radius(&b.outline),
                    &frames,
                    MEASURING_DETAIL,
                ));
                timings.insert("angle".to_string(), polar_ms + ms(started));
                object = Some(b.outline);
                plane_map = Some(b.map);
                rotation_axis = Some(b.axis);
            }
        }
        // The measurement itself, on the winner's whole-clip spectra. Its correlations are
        // kept for the angle series below, which asks for many of the same pairs.
        let mut cache = spectra_store
            .as_ref()
            .map(|(correlator, spectra)| CorrelationCache::new(correlator, spectra));
        if let Some(cache) = cache.as_mut() {
            let started = Instant::now();
            polar = Some(run_polar(cache, &diff_times, diff_window.clone(), options));
            *timings.entry("angle".to_string()).or_default() += ms(started);
        }
        control.checkpoint(0.9)?;

        let stage = Instant::now();
        let mut methods = Vec::new();
        let tracks_rate = tracks_rate_of(&tracks);
        methods.push(MethodEstimate {
            method: "tracks".into(),
            rpm: tracks_rate.map(|r| r.rate_deg_s.abs() / 6.0),
            rpm_uncertainty: tracks_rate.map(|r| r.standard_error / 6.0),
            note: match (&tracks, tracks_rate) {
                (None, _) => Some("not run".into()),
                (Some(t), None) => Some(format!("{} reliable trajectories: too few", t.kept)),
                _ => None,
            },
        });

        methods.push(MethodEstimate {
            method: "homography".into(),
            rpm: plane.as_ref().map(|p| p.rate_deg_s.abs() / 6.0),
            rpm_uncertainty: plane.as_ref().map(|p| p.standard_error / 6.0),
            note: match (&tracks, &plane) {
                (None, _) => Some("not run".into()),
                (Some(_), None) => Some("too few points followed between frames".into()),
                _ => None,
            },
        });

        // Choose among the polar hypotheses.
        let decision = polar
            .as_ref()
            .map(|p| decide(p, tracks_rate, options, frame_interval));
        let polar_rate = decision.as_ref().and_then(|d| d.chosen.clone());
        let polar_window_rate = polar_rate
            .as_ref()
            .and_then(|h| hypothesis_window_rate(h, &diff_times, diff_window.clone()));
        methods.push(MethodEstimate {
            method: "polar".into(),
            rpm: polar_window_rate.map(|(r, _)| r.abs() / 6.0),
            rpm_uncertainty: polar_window_rate.map(|(_, e)| e / 6.0),
            note: match (&polar, &polar_window_rate) {
                (None, _) if options.method == Method::Tracks => Some("not run".into()),
                (None, _) => Some("the object could not be located".into()),
                (Some(_), None) => Some("no consistent rotation between frames".into()),
                _ => None,
            },
        });

        // Self-similarity: how soon the picture of the window's frames repeats (their
        // partners may lie past the window), with no geometry at all.
        let period = object.and_then(|e| {
            let rect = Rectification::from_ellipse(&e);
            repeat_period(&frames, window.clone(), |x, y| {
                let (u, v) = rect.to_plane(x, y);
                u.hypot(v) <= e.a * 0.95
            })
        });
        let period_s = period.map(|p| p.seconds);
        let fold_deg = polar.as_ref().map(|p| p.fold_deg).unwrap_or(360.0);
        let similarity_rpm = period_s.map(|p| (fold_deg / 360.0) * 60.0 / p);
        methods.push(MethodEstimate {
            method: "self_similarity".into(),
            rpm: similarity_rpm,
            // A tenth of a frame in where the repeat is found.
            rpm_uncertainty: period
                .map(|p| (fold_deg / 360.0) * 60.0 / p.seconds * 0.1 / p.frames.max(1e-9)),
            note: period_s
                .is_none()
                .then(|| "the picture does not repeat within the clip".into()),
        });

        // The answer.
        let tracks_answer = |r: TrackRate| {
            (
                Some(r.rate_deg_s.abs() / 6.0),
                Some(r.standard_error / 6.0),
                Status::Ok,
                vec![Candidate {
                    rpm: r.rate_deg_s.abs() / 6.0,
                    score: 1.0,
                    origin: CandidateOrigin::Measured,
                }],
                Some(r.rate_deg_s),
            )
        };
        let no_answer = (None, None, Status::Failed, Vec::new(), None);
        let (mut rpm, mut rpm_uncertainty, mut status, mut candidates, chosen_rate_deg_s) =
            match options.method {
                Method::Tracks => tracks_rate.map(tracks_answer).unwrap_or(no_answer),
                Method::Polar | Method::Fused => {
                    match (&decision, polar_window_rate, tracks_rate) {
                        (Some(d), Some((rate, error)), _) => (
                            Some(rate.abs() / 6.0),
                            Some(error / 6.0),
                            d.status,
                            d.candidates.clone(),
                            Some(rate),
                        ),
                        (_, _, Some(r)) if options.method == Method::Fused => {
                            notes.push(
                                "polar correlation failed; the answer is the tracks method's"
                                    .into(),
                            );
                            tracks_answer(r)
                        }
                        _ => no_answer,
                    }
                }
            };
        if let Some(d) = &decision {
            flags.extend(d.flags.iter().copied());
            notes.extend(d.notes.iter().cloned());
        }

        // Angle series, profile and speed change from the chosen hypothesis over the whole clip.
        let mut angle_series = Vec::new();
        let mut angle_fit = None;
        let mut profile = Vec::new();
        let mut rpm_change_per_s = None;
        if let (Some(rate), Some(cache)) = (chosen_rate_deg_s, cache.as_mut())
            && options.method != Method::Tracks
        {
            let all = 0..diff_times.len();
            if let Some(whole) = follow(cache, &diff_times, all.clone(), rate, fold_deg) {
                let angles = solve_angles(&whole.pairs, &diff_times, all.clone(), &whole.model);
                angle_series = diff_times
                    .iter()
                    .copied()
                    .zip(angles.iter().copied())
                    .collect();
                let window_times = &diff_times[diff_window.clone()];
                let window_angles = &angles[diff_window.clone()];
                if let Some((slope, _)) = window_rate(window_times, window_angles) {
                    let t_mid = window_times.iter().sum::<f64>() / window_times.len() as f64;
                    let a_mid = window_angles.iter().sum::<f64>() / window_angles.len() as f64;
                    angle_fit = Some((a_mid - slope * t_mid, slope));
                }
                let width = (0.4f64).max(7.0 * frame_interval);
                profile = speed_profile(&diff_times, &angles, width);
                rpm_change_per_s = Some(whole.model.alpha * whole.model.omega.signum() / 6.0);
            }
        } else if let Some(r) = tracks_rate {
            angle_fit = Some((0.0, r.rate_deg_s));
        }
        if let (Some(change), Some(value)) = (rpm_change_per_s, rpm) {
            let span = times[window.end - 1] - times[window.start];
            if (change * span).abs() > 0.02 * value {
                flags.push(Flag::SpeedChanging);
            }
        }

        // Cross-check with the picture's repeat period, which needs no geometry: the polar
        // answer must explain it as some whole number of symmetric copies over whole turns.
        if let (Some(value), Some(repeat), Status::Ok) = (rpm, period, status) {
            // The repeat spans may reach past the window, where the object has slowed: the
            // polar angle series says how far it turned over the same span.
            let span = (
                repeat.centre_s - 0.5 * repeat.seconds,
                repeat.centre_s + 0.5 * repeat.seconds,
            );
            let turned = match (
                interpolate(&angle_series, span.0),
                interpolate(&angle_series, span.1),
            ) {
                (Some(a), Some(b)) => (b - a).abs(),
                _ => value * 6.0 * repeat.seconds,
            };
            let ratio = 360.0 / turned.max(1e-9);
            // A repeat a few frames long is located to a fraction of a frame only.
            let tolerance = REPEAT_TOLERANCE + 0.2 / repeat.frames;
            let symmetry = polar.as_ref().map(|p| p.symmetry_gray).unwrap_or(1);
            let explained = explains_repeat(ratio, symmetry, tolerance);
            tracing::debug!(ratio, explained, tolerance, "repeat cross-check");
            if !explained {
                // The polar angles are in doubt here, so no slow-down taken from them: the
                // mean speed over the repeat's span.
                let whole_turn = 60.0 / repeat.seconds;
                flags.push(Flag::MethodsDisagree);
                notes.push(format!(
                    "the picture repeats every {:.3} s, which {value:.1} RPM does not explain \
                     by any symmetry; if that repeat is one whole turn the speed was \
                     {whole_turn:.1} RPM over {:.2}–{:.2} s",
                    repeat.seconds, span.0, span.1
                ));
                status = Status::Ambiguous;
                candidates.push(Candidate {
                    rpm: whole_turn,
                    score: repeat.depth,
                    origin: CandidateOrigin::Repeat,
                });
            }
        }

        // Quality flags.
        let view_angle = plane_map
            .map(|m| m.view_angle_deg())
            .or_else(|| object.map(|e| Rectification::from_ellipse(&e).view_angle_deg()));
        if view_angle.is_some_and(|a| a > 75.0) {
            flags.push(Flag::ViewTooOblique);
        }
        if let Some(t) = &tracks
            && t.kept < 5
        {
            flags.push(Flag::TooFewReliablePoints);
        }
        if let Some(s) = &swept {
            if s.contrast < 2.0 {
                flags.push(Flag::LowTexture);
            }
        } else {
            flags.push(Flag::LowTexture);
        }
        if let Some(p) = &polar
            && p.lag1_score < 0.3
        {
            flags.push(Flag::LowTexture);
        }
        if let (Some(t), Some((p, _))) = (tracks_rate, polar_window_rate) {
            let (t, p) = (t.rate_deg_s.abs(), p.abs());
            if (t - p).abs() > 0.03 * p && tracks.as_ref().is_some_and(|o| o.kept >= 10) {
                flags.push(Flag::MethodsDisagree);
            }
        }
        // The tracked points' plane motion needs no geometry: where it was measured, a polar
        // answer far from it has probably misjudged the centre.
        if let (Some(h), Some((p, _))) = (&plane, polar_window_rate) {
            let (h, p) = (h.rate_deg_s.abs(), p.abs());
            if (h - p).abs() > 0.03 * p {
                flags.push(Flag::MethodsDisagree);
            }
        }
        if let (Some(value), Some(error)) = (rpm, rpm_uncertainty)
            && value < 3.0 * error.max(0.05)
        {
            flags.push(Flag::NoRotation);
        }
        if options.expected_rpm.is_some() && status == Status::Failed && polar.is_some() {
            flags.push(Flag::HintExcludesAll);
        }
        if status == Status::Failed {
            rpm = None;
            rpm_uncertainty = None;
        }
        if rpm.is_none() && status != Status::Failed {
            status = Status::Failed;
            candidates.clear();
        }
        flags.sort();
        flags.dedup();
        timings.insert("estimate".to_string(), ms(stage));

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
        let diagnostics = Diagnostics {
            tracker: self.tracker.name(),
            analysed_frames: window.len(),
            window: options.window,
            working_scale: scale,
            object_ellipse: object.map(to_display),
            rotation_centre: rotation_axis
                .or_else(|| object.map(|e| (e.cx, e.cy)))
                .map(|(x, y)| clip.to_display(x, y)),
            tracks: tracks
                .as_ref()
                .map(|t| {
                    t.summaries
                        .iter()
                        .map(|s| {
                            let (x, y) = clip.to_display(s.x, s.y);
                            TrackSummary {
                                x,
                                y,
                                ellipse: s.ellipse.map(to_display),
                                kept: s.kept,
                            }
                        })
                        .collect()
                })
                .unwrap_or_default(),
            tracks_total: tracks.as_ref().map(|t| t.summaries.len()).unwrap_or(0),
            tracks_kept: tracks.as_ref().map(|t| t.kept).unwrap_or(0),
            polar_ring: spectra_store.as_ref().map(|(c, _)| c.grid.ring),
            angle_series,
            angle_fit,
            symmetry_order: polar.as_ref().map(|p| p.symmetry_gray).unwrap_or(1),
            self_similarity_period_s: period_s,
            view_angle_deg: view_angle,
            notes,
        };
        Ok(Measurement {
            rpm,
            rpm_uncertainty,
            status,
            candidates,
            methods,
            profile,
            rpm_change_per_s,
            flags,
            timings_ms: timings,
            clip: clip.info,
            diagnostics,
        })
    }

    fn run_tracks(
        &self,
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
        let tracks = self.tracker.track(frames, &queries)?;
        let times: Vec<f64> = frames.iter().map(|f| f.t_s).collect();
        let min_length = (frames.len() * 2 / 3).max(MIN_FRAMES);
        let prefixes: Vec<Vec<(f64, f64)>> = tracks.iter().map(|t| t.valid_prefix()).collect();
        let ellipses: Vec<Option<EllipseParams>> = prefixes
            .iter()
            .map(|p| {
                if p.len() >= min_length {
                    fit_ellipse(p)
                } else {
                    None
                }
            })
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
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// A phone sometimes repeats a frame: it shows an earlier moment under a later timestamp,
/// which would read as a stall. Pixel-identical successors are dropped.
fn drop_repeated_frames(frames: Vec<Frame>) -> Vec<Frame> {
    let mean_difference = |a: &Frame, b: &Frame| {
        a.gray
            .data
            .iter()
            .zip(&b.gray.data)
            .map(|(x, y)| (x - y).abs())
            .sum::<f32>()
            / a.gray.data.len().max(1) as f32
    };
    let mut keep = vec![true; frames.len()];
    let mut last_kept = 0;
    for i in 1..frames.len() {
        if mean_difference(&frames[last_kept], &frames[i]) < 0.05 {
            keep[i] = false;
        } else {
            last_kept = i;
        }
    }
    // A scene where most frames repeat is a still picture, not a phone's hiccup: measure it
    // as it is, and let the estimate say it does not turn.
    if keep.iter().filter(|k| **k).count() * 2 < frames.len() {
        return frames;
    }
    frames
        .into_iter()
        .zip(keep)
        .filter_map(|(frame, keep)| keep.then_some(frame))
        .collect()
}

/// Indices of the frames inside the requested window (all frames without one).
fn window_range(times: &[f64], options: &MeasureOptions) -> Range<usize> {
    match options.window {
        None => 0..times.len(),
        Some(w) => {
            let start = times
                .iter()
                .position(|t| *t >= w.start_s - 1e-6)
                .unwrap_or(times.len());
            let end = times
                .iter()
                .rposition(|t| *t <= w.end_s + 1e-6)
                .map(|i| i + 1)
                .unwrap_or(0);
            start..end.max(start)
        }
    }
}

/// One geometry's polar pass.
struct GeometryAttempt {
    outline: EllipseParams,
    axis: (f64, f64),
    map: PlaneMap,
    score: f64,
    outcome: PolarOutcome,
}

impl GeometryAttempt {
    /// The best hypothesis's speed, deg/s: rough (judged coarsely) but enough to choose frame
    /// pairs and count turns.
    fn rough_rate(&self) -> Option<f64> {
        self.outcome.hypotheses.first().map(|h| h.model.omega)
    }
}

/// The trajectories' common ellipse (centre and shape) at the swept region's radius, when
/// a few trajectories agree on it.
fn tracks_geometry(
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

fn choose_object_ellipse(
    swept: Option<&SweptRegion>,
    tracks: Option<&TracksOutcome>,
) -> Option<EllipseParams> {
    let from_tracks = tracks.filter(|t| t.kept >= 12).and_then(|t| t.common);
    // Many agreeing trajectories give the shape precisely; the swept region gives the size.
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

/// Tracks' rate, when the tracks method ran and gave one.
fn tracks_rate_of(tracks: &Option<TracksOutcome>) -> Option<TrackRate> {
    tracks.as_ref().and_then(|t| t.rate)
}

/// Outlines rounder than this (a view within ~30° of the axis) are also tried as circles
/// when the window holds less than a turn.
const FACE_ON_RATIO: f64 = 0.85;

/// How finely the polar method samples the object: (rings, samples per ring).
#[derive(Clone, Copy)]
struct PolarDetail(usize, usize);

/// Enough to tell a good geometry from a poor one (a quarter of the work).
const JUDGING_DETAIL: PolarDetail = PolarDetail(16, 256);
/// The measurement itself.
const MEASURING_DETAIL: PolarDetail = PolarDetail(32, 512);

/// Rectifies every frame through `map` into polar spectra and returns the differences of
/// consecutive frames (see [`difference_spectra`]); difference `i` stands at the midpoint of
/// frames `i` and `i + 1`.
fn polar_spectra(
    map: PlaneMap,
    radius_px: f64,
    frames: &[Frame],
    PolarDetail(rings, angles): PolarDetail,
) -> (PolarCorrelator, Vec<PolarSpectra>) {
    let correlator = PolarCorrelator::new(PolarGrid {
        map,
        radius_px,
        ring: POLAR_RING,
        rings,
        angles,
    });
    let spectra = difference_spectra(&correlator, frames);
    (correlator, spectra)
}

/// The largest k (2..=8) whose k-fold symmetry score passes, else 1.
fn symmetry_order(autocorrelation: &[f64]) -> u32 {
    (2..=8)
        .rev()
        .find(|&k| symmetry_score(autocorrelation, k) > SYMMETRY_THRESHOLD)
        .unwrap_or(1)
}

fn run_polar(
    cache: &mut CorrelationCache<'_>,
    times: &[f64],
    window: Range<usize>,
    options: &MeasureOptions,
) -> PolarOutcome {
    // Symmetry from a few frames' autocorrelations.
    let sample: Vec<usize> = window.clone().step_by((window.len() / 6).max(1)).collect();
    let mean_auto = |channels: Channels| {
        let mut sum: Option<Vec<f64>> = None;
        for &i in &sample {
            let auto = cache.self_correlation(i, channels);
            match sum.as_mut() {
                None => sum = Some(auto),
                Some(s) => s.iter_mut().zip(auto).for_each(|(a, b)| *a += b),
            }
        }
        sum.unwrap_or_default()
    };
    let symmetry_gray = symmetry_order(&mean_auto(Channels::Luma));
    let symmetry_full = symmetry_order(&mean_auto(Channels::All));
    let fold_order = options.blade_count.unwrap_or(symmetry_gray).max(1);
    let fold_deg = 360.0 / fold_order as f64;

    let starts = initial_rates(cache, times, window.clone(), fold_deg);
    let lag1: Vec<f64> = (window.start..window.end - 1)
        .map(|i| {
            super::polar::peaks(cache.get(i, i + 1), 1, 1.0)
                .first()
                .map(|p| p.score)
                .unwrap_or(0.0)
        })
        .collect();
    let lag1_score = median(&lag1).unwrap_or(0.0);
    let mut hypotheses: Vec<Hypothesis> = Vec::new();
    for (rate, _) in starts {
        if let Some(h) = follow(cache, times, window.clone(), rate, fold_deg) {
            // Different starts often converge on one speed: keep the best of each.
            let duplicate = hypotheses.iter_mut().find(|o| {
                (o.model.omega - h.model.omega).abs() <= 0.01 * h.model.omega.abs().max(1.0)
            });
            match duplicate {
                Some(existing) if existing.score >= h.score => {}
                Some(existing) => *existing = h,
                None => hypotheses.push(h),
            }
        }
    }
    hypotheses.sort_by(|a, b| b.score.total_cmp(&a.score));
    for h in &hypotheses {
        tracing::debug!(
            rpm = h.model.omega / 6.0,
            score = h.score,
            pairs = h.pairs.len(),
            "polar hypothesis"
        );
    }
    tracing::debug!(
        symmetry_gray,
        symmetry_full,
        fold_deg,
        lag1_score,
        "polar symmetry"
    );
    PolarOutcome {
        hypotheses,
        fold_deg,
        symmetry_gray,
        symmetry_full,
        lag1_score,
    }
}

fn hypothesis_window_rate(
    h: &Hypothesis,
    times: &[f64],
    window: Range<usize>,
) -> Option<(f64, f64)> {
    let angles = solve_angles(&h.pairs, times, window.clone(), &h.model);
    window_rate(&times[window], &angles)
}

struct Decision {
    chosen: Option<Hypothesis>,
    status: Status,
    candidates: Vec<Candidate>,
    flags: Vec<Flag>,
    notes: Vec<String>,
}

/// Linear interpolation in a time series; `None` outside it.
fn interpolate(series: &[(f64, f64)], t: f64) -> Option<f64> {
    let after = series.partition_point(|(ts, _)| *ts < t);
    if after == 0 || after >= series.len() {
        return series
            .iter()
            .find(|(ts, _)| (ts - t).abs() < 1e-9)
            .map(|(_, v)| *v);
    }
    let (t0, v0) = series[after - 1];
    let (t1, v1) = series[after];
    Some(v0 + (v1 - v0) * (t - t0) / (t1 - t0).max(1e-12))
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

/// Picks the speed: hints first (expected range), then agreement with the tracks where they
/// are reliable, then the best correlation; says `ambiguous` when the evidence cannot choose.
fn decide(
    polar: &PolarOutcome,
    tracks: Option<TrackRate>,
    options: &MeasureOptions,
    frame_interval: f64,
) -> Decision {
    let mut flags = Vec::new();
    let mut notes = Vec::new();
    let rpm_of = |h: &Hypothesis| h.model.omega.abs() / 6.0;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn interpolates_inside_a_series_only() {
        let series = [(0.0, 0.0), (0.5, 90.0), (1.0, 150.0)];
        assert_eq!(interpolate(&series, 0.25), Some(45.0));
        assert_eq!(interpolate(&series, 0.75), Some(120.0));
        assert_eq!(interpolate(&series, 0.0), Some(0.0));
        assert_eq!(interpolate(&series, 1.0), Some(150.0));
        assert_eq!(interpolate(&series, 1.2), None);
        assert_eq!(interpolate(&series, -0.1), None);
    }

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

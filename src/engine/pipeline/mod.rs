//! Strings the stages together for one clip: decode → locate/track → fit → rectify →
//! angle (tracks and polar correlation) → estimate, and fuses the methods' answers.
//!
//! Each step lives in its own file and returns plain data: [`timeline`] (frames and times),
//! [`tracks`] (the thesis's method), [`geometry`] (which outline and axis to measure with),
//! [`polar_pass`] (the image-correlation method), [`methods`] (each method's figure),
//! [`decision`] (fusion and candidates), [`answer`], [`series`] (the whole-clip angle
//! series and speed profile), [`crosscheck`] (the picture's repeat), [`flags`] and
//! [`diagnostics`].

mod answer;
mod colour;
mod continuation;
mod crosscheck;
mod decision;
mod diagnostics;
mod finish;
mod flags;
mod follower;
mod geometry;
mod intake;
mod methods;
mod polar_pass;
mod row_shear;
mod series;
mod timeline;
mod tracks;
mod window_span;

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use super::blur::{MotionBlur, RingPower, motion_blur, ring_power};
use super::decode::{self, DecodeRequest, Readout};
use super::error::EngineError;
use super::estimate::{ChannelAgreement, CorrelationCache, Hypothesis, solve_angles, window_rate};
use super::homography::{PlaneRotation, plane_rotation};
use super::image::Frame;
use super::locate::{SweptRegion, swept_region};
use super::rectify::Rectification;
use super::shutter::{Shear, rolling_shutter_shear};
use super::smear::edge_smear_deg;
use super::track::Tracker;
use super::types::{
    ClipInfo, Diagnostics, EllipseParams, Flag, MeasureOptions, Measurement, Method, Status,
    TimeWindow,
};
use super::veil::{level_around, veil_depth};
use continuation::{Continuation, FollowOn};
use geometry::{ChosenGeometry, choose_geometry};
use intake::Intake;
pub use intake::{MAX_EXCERPT_FRAMES, MAX_QUEUED_FRAMES, MAX_WINDOW_FRAMES};
use polar_pass::{PolarOutcome, run_polar};
use timeline::Timeline;
use tracks::{TracksOutcome, choose_object_ellipse, run_tracks};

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
/// With the exposure time, the motion-blur arc counts when the frames show it this clearly,
/// or when it is at least [`MIN_BLUR_ARC_DEG`] at [`MIN_LONG_BLUR_CONFIDENCE`]. Without it
/// the arc is not used: sharp texture can read as blur (real phone clips with a 1/15000 s
/// shutter read arcs of up to 12° at confidence 0.4–0.57, a sharp card filmed in 4K and
/// scaled down 25° at 0.69 to 0.9), and such a blur would rule out the true slow speed.
const MIN_BLUR_CONFIDENCE: f64 = 0.9;
const MIN_BLUR_ARC_DEG: f64 = 20.0;
const MIN_LONG_BLUR_CONFIDENCE: f64 = 0.35;
/// Outlines rounder than this (a view within ~30° of the axis) are also tried as circles
/// when the window holds less than a turn.
const FACE_ON_RATIO: f64 = 0.85;

/// A measurement engine with its tracker. Cheap to share between threads.
pub struct Engine {
    tracker: Box<dyn Tracker>,
}

/// Milliseconds per stage, as reported in `timings_ms`.
#[derive(Default)]
struct Timings(BTreeMap<String, f64>);

impl Timings {
    fn insert(&mut self, stage: &str, ms: f64) {
        self.0.insert(stage.to_string(), ms);
    }

    fn add(&mut self, stage: &str, ms: f64) {
        *self.0.entry(stage.to_string()).or_default() += ms;
    }

    /// Runs `work`, adding its time to `stage`.
    fn time<T>(&mut self, stage: &str, work: impl FnOnce() -> T) -> T {
        let started = Instant::now();
        let out = work();
        self.add(stage, ms(started));
        out
    }
}

/// What the picture says besides the frames' turn: see [`object_cues`].
#[derive(Default)]
struct ObjectCues {
    coloured: bool,
    blur: Option<MotionBlur>,
    /// The least blur the object's edges show (degrees), with or without the exposure time.
    edge_smear_deg: Option<f64>,
    /// The rings both read, kept for the veil depth the decision reads once it has settled
    /// the symmetry (see [`rotor_veil_depth`]).
    rings: Vec<RingPower>,
}

/// Whether the object carries colour, and the motion blur worth weighing: sharp texture can
/// read as blur, so the arc is only read with the exposure time, where it must match one
/// speed's own blur; the edges' smear, a bound the arc's reading cannot give, is always read.
fn object_cues(
    timeline: &Timeline,
    geometry: Option<&ChosenGeometry>,
    polar: Option<&PolarOutcome>,
    options: &MeasureOptions,
) -> ObjectCues {
    let Some(g) = geometry else {
        return ObjectCues::default();
    };
    let radius = g.map.plane_radius(&g.outline);
    let frames = timeline.window_frames();
    let chroma_spread = colour::chroma_spread(frames, &g.map, radius, POLAR_RING);
    let rings = ring_power(frames, &g.map, radius);
    let edge_smear_deg = edge_smear_deg(&rings);
    tracing::debug!(?edge_smear_deg, "edge smear");
    tracing::debug!(chroma_spread, "object colour");
    let blur = options.exposure_s.and_then(|_| {
        let blur = motion_blur(&rings, radius);
        tracing::debug!(?blur, "motion blur");
        let arms = polar.map_or(1, |p| p.symmetry_gray);
        blur.filter(|b| {
            let clear = b.confidence >= MIN_BLUR_CONFIDENCE
                || (b.arc_deg >= MIN_BLUR_ARC_DEG && b.confidence >= MIN_LONG_BLUR_CONFIDENCE);
            clear && !like_half_an_arm(b.arc_deg, arms)
        })
    });
    ObjectCues {
        coloured: colour::is_coloured(chroma_spread),
        blur,
        edge_smear_deg,
        rings,
    }
}

/// The veil depth of a rotor looking the same every `fold_deg`, turned by `apparent` (see
/// [`crate::engine::veil`]).
fn rotor_veil_depth(
    timeline: &Timeline,
    geometry: &ChosenGeometry,
    rings: &[RingPower],
    apparent: &Hypothesis,
    fold_deg: f64,
) -> Option<f64> {
    let radius = geometry.map.plane_radius(&geometry.outline);
    let around = level_around(timeline.window_frames(), &geometry.map, radius)?;
    let depth = veil_depth(rings, around, &apparent.model, fold_deg);
    tracing::debug!(?depth, "veil depth");
    depth
}

/// The answer's rate over the window (deg/s, standard error): the chosen hypothesis's angles,
/// moved onto the rung the decision picked.
fn answer_window_rate(decision: &decision::Decision, timeline: &Timeline) -> Option<(f64, f64)> {
    let h = decision.chosen.as_ref()?;
    let window = timeline.diff_window.clone();
    let angles = solve_angles(&h.pairs, &timeline.diff_times, window.clone(), &h.model);
    let (rate, error) = window_rate(&timeline.diff_times[window], &angles)?;
    Some((rate + decision.alias_offset_deg_s, error))
}

/// Whether a blur arc is half the spacing of a k-armed object's arms: its arms alone leave the
/// same mark on the angular derivative as such a blur, so the arc proves nothing.
fn like_half_an_arm(arc_deg: f64, arms: u32) -> bool {
    let half = 180.0 / arms.max(1) as f64;
    arms > 1 && (arc_deg - half).abs() <= 0.1 * half
}

fn ms(since: Instant) -> f64 {
    since.elapsed().as_secs_f64() * 1e3
}

/// What the stages before the estimate found.
struct Stages {
    timeline: Timeline,
    /// How the camera read each picture out (unknown for frames not read from a file).
    readout: Option<Readout>,
    swept: Option<SweptRegion>,
    tracks: Option<TracksOutcome>,
    plane: Option<PlaneRotation>,
    /// The object's outline (the chosen geometry's, when the polar method ran).
    object: Option<EllipseParams>,
    geometry: Option<ChosenGeometry>,
}

impl Engine {
    pub fn new(tracker: Box<dyn Tracker>) -> Self {
        Self { tracker }
    }

    pub fn tracker_name(&self) -> String {
        self.tracker.name()
    }

    /// Measures one clip file, streaming its frames: see [`intake`].
    pub fn measure(
        &self,
        path: &Path,
        options: &MeasureOptions,
        control: &JobControl<'_>,
    ) -> Result<Measurement, EngineError> {
        control.checkpoint(0.0)?;
        let started = Instant::now();
        let request = DecodeRequest {
            window: Intake::decode_window(options),
            roi: options.roi,
            max_working_side: WORKING_SIDE,
            fps_hint: options.fps_hint,
        };
        let (taken, reading) = std::thread::scope(|scope| {
            let mut intake = Intake::new(scope, self, options, control);
            let reading = decode::stream(path, &options.limits, &request, &mut intake)?;
            Ok::<_, EngineError>((intake.finish()?, reading))
        })?;
        // Decoding, less the time it waited for the excerpt's measurement or fed the series:
        // the stages after it partly ran while it went on, so the stages add up to more than
        // the total.
        let decode_ms = ms(started) - taken.busy_ms;
        let mut measurement = finish::finish(taken, reading);
        measurement.timings_ms.insert("decode".into(), decode_ms);
        measurement.timings_ms.insert("total".into(), ms(started));
        Ok(measurement)
    }

    /// Measures an excerpt's frames (the stages after `decode`); also returns what follows
    /// the chosen speed on through the rest of the clip. The measurement's clip facts and
    /// its diagnostics in display pixels are filled in once the whole clip is read.
    fn measure_excerpt(
        &self,
        frames: Vec<Frame>,
        window: TimeWindow,
        readout: Option<Readout>,
        options: &MeasureOptions,
        control: &JobControl<'_>,
    ) -> Result<(Measurement, Option<Continuation>), EngineError> {
        let mut timings = Timings::default();
        let mut flags = Vec::new();
        let (timeline, repeated) = Timeline::new(frames, window, intake::MAX_WINDOW_FRAMES)?;
        if repeated > 0 {
            flags.push(Flag::DuplicatedFrames);
        }
        control.checkpoint(0.3)?;
        // Where is the object? The swept region works at any speed.
        let swept = timings.time("locate", || swept_region(&timeline.frames));
        control.checkpoint(0.4)?;
        let tracks = if options.method != Method::Polar {
            let frames = timeline.window_frames();
            let run = || run_tracks(&*self.tracker, frames, swept.as_ref());
            Some(timings.time("track", run)?)
        } else {
            None
        };
        // The same tracks' plane motion: no ellipse or centre needed.
        let plane = tracks.as_ref().and_then(|t| {
            timings.time("homography", || {
                plane_rotation(&t.tracks, timeline.window_times())
            })
        });
        control.checkpoint(0.6)?;
        let mut object = timings.time("fit", || {
            choose_object_ellipse(swept.as_ref(), tracks.as_ref())
        });
        let geometry = if options.method != Method::Tracks {
            choose_geometry(
                &timeline,
                object,
                swept.as_ref(),
                tracks.as_ref(),
                options,
                readout,
                &mut timings,
            )
        } else {
            None
        };
        if let Some(g) = &geometry {
            object = Some(g.outline);
        }
        control.checkpoint(0.75)?;
        let stages = Stages {
            timeline,
            readout,
            swept,
            tracks,
            plane,
            object,
            geometry,
        };
        self.estimate(stages, options, timings, flags, control)
    }

    /// The estimate stage: the measurement on the chosen geometry's whole-clip spectra, each
    /// method's figure, the fused answer, its cross-checks, flags and diagnostics.
    fn estimate(
        &self,
        stages: Stages,
        options: &MeasureOptions,
        mut timings: Timings,
        mut flags: Vec<Flag>,
        control: &JobControl<'_>,
    ) -> Result<(Measurement, Option<Continuation>), EngineError> {
        let Stages {
            timeline,
            readout,
            swept,
            tracks,
            plane,
            object,
            geometry,
        } = stages;
        // Its correlations are kept for the angle series below, which asks for many of the
        // same pairs.
        let mut cache = geometry
            .as_ref()
            .map(|g| CorrelationCache::new(&g.correlator, &g.spectra));
        let polar: Option<PolarOutcome> = cache.as_mut().map(|cache| {
            timings.time("angle", || {
                let window = timeline.diff_window.clone();
                run_polar(cache, &timeline.diff_times, window, options)
            })
        });
        control.checkpoint(0.9)?;

        let stage = Instant::now();
        let tracks_rate = tracks.as_ref().and_then(|t| t.rate);
        let cues = object_cues(&timeline, geometry.as_ref(), polar.as_ref(), options);
        let read_shear = |h: &Hypothesis, fold_deg: f64| {
            let g = geometry.as_ref()?;
            let radius = g.map.plane_radius(&g.outline);
            let frames = timeline.window_frames();
            let shear = rolling_shutter_shear(frames, &g.map, radius, &h.model, fold_deg, readout?);
            tracing::debug!(?shear, "rolling shutter");
            shear.filter(Shear::is_clear)
        };
        let channel_agreement = |h: &Hypothesis| {
            cache
                .as_ref()
                .map_or(ChannelAgreement::default(), |c: &CorrelationCache<'_>| {
                    c.channel_agreement(h)
                })
        };
        let veil_depth = |apparent: &Hypothesis, fold_deg: f64| {
            let g = geometry.as_ref()?;
            rotor_veil_depth(&timeline, g, &cues.rings, apparent, fold_deg)
        };
        let period = methods::self_similarity(&timeline, object);
        let decision = polar.as_ref().map(|p| {
            let cues = decision::Cues {
                tracks: tracks_rate,
                frame_interval: timeline.frame_interval,
                blur_arc_deg: cues.blur.map(|b| b.arc_deg),
                edge_smear_deg: cues.edge_smear_deg,
                veil_depth: &veil_depth,
                far_shear: geometry.as_ref().and_then(|g| g.shear_cue),
                read_shear: &read_shear,
                coloured: cues.coloured,
                low_texture: flags::low_texture(swept.as_ref(), Some(p.follow_score())),
                channel_agreement: &channel_agreement,
                repeat: period.as_ref(),
                options,
            };
            decision::decide(p, &cues)
        });
        let polar_window_rate = decision
            .as_ref()
            .and_then(|d| answer_window_rate(d, &timeline));
        // The symmetry the decision settled on (the picture's, its look-alikes', its
        // repeat's or the blade count's); the polar pass's own where it made none.
        let fold_deg = decision
            .as_ref()
            .filter(|d| d.chosen.is_some())
            .map(|d| d.fold_deg)
            .or(polar.as_ref().map(|p| p.fold_deg))
            .unwrap_or(360.0);
        let mut method_estimates = methods::figures(&methods::Figures {
            tracks: tracks.as_ref().map(|t| (t.kept, t.rate)),
            plane: plane.as_ref(),
            polar_ran: options.method != Method::Tracks,
            polar_located: polar.is_some(),
            polar_window_rate,
            period: period.as_ref(),
            fold_deg,
        });

        let mut answer = answer::answer(
            options.method,
            decision.as_ref(),
            polar_window_rate,
            tracks_rate,
        );
        let mut notes = std::mem::take(&mut answer.notes);
        if let Some(d) = &decision {
            flags.extend(d.flags.iter().copied());
            notes.extend(d.notes.iter().cloned());
        }

        // Angle series, profile and speed change from the chosen speed over the whole clip.
        let mut series = series::AngleSeries::default();
        if let (Some(rate), Some(cache)) = (answer.rate_deg_s, cache.as_mut())
            && options.method != Method::Tracks
        {
            // Followed within the polar pass's own fold, as the hypotheses were.
            let polar_fold = polar.as_ref().map_or(360.0, |p| p.fold_deg);
            series = series::angle_series(cache, &timeline, rate, polar_fold);
        } else if let Some(r) = tracks_rate {
            series.fit = Some((0.0, r.rate_deg_s));
        }
        if let (Some(change), Some(value)) = (series.rpm_change_per_s, answer.rpm)
            && (change * timeline.window_span_s()).abs() > 0.02 * value
        {
            flags.push(Flag::SpeedChanging);
        }

        let symmetry = polar
            .as_ref()
            .map_or(1, |p| p.symmetry_gray)
            .max((360.0 / fold_deg).round() as u32);
        let judged = period
            .as_ref()
            .map(|repeat| {
                crosscheck::judge_answer(
                    &answer,
                    decision.as_ref(),
                    repeat,
                    &series.points,
                    symmetry,
                )
            })
            .unwrap_or_default();
        if let Some(unexplained) = judged.unexplained {
            flags.push(Flag::MethodsDisagree);
            notes.push(unexplained.note);
            answer.status = Status::Ambiguous;
            answer.candidates.push(unexplained.candidate);
        }
        // A symmetry the picture's repeat showed, where it explains the answer, is reported.
        let shown = judged.copies_shown;
        if let Some(copies) = shown {
            flags.push(Flag::SymmetricObject);
            // The repeat as a speed is then one copy turned.
            let repeat_figure = method_estimates
                .iter_mut()
                .find(|m| m.method == "self_similarity");
            if let Some(figure) = repeat_figure {
                let fold_deg = 360.0 / f64::from(copies);
                *figure = methods::self_similarity_estimate(period.as_ref(), fold_deg);
            }
        }
        let symmetry = shown.unwrap_or(symmetry);

        let view_angle_deg = geometry
            .as_ref()
            .map(|g| g.map.view_angle_deg())
            .or_else(|| object.map(|e| Rectification::from_ellipse(&e).view_angle_deg()));
        flags.extend(flags::quality_flags(&flags::Evidence {
            view_angle_deg,
            tracks_kept: tracks.as_ref().map(|t| t.kept),
            swept: swept.as_ref(),
            polar_follow_score: polar.as_ref().map(PolarOutcome::follow_score),
            tracks_rate: tracks_rate.map(|r| r.rate_deg_s),
            homography_rate: plane.as_ref().map(|p| p.rate_deg_s),
            polar_rate: polar_window_rate.map(|(r, _)| r),
            rpm: answer.rpm,
            rpm_uncertainty: answer.rpm_uncertainty,
        }));
        answer.fail_without_speed();
        flags.sort();
        flags.dedup();
        timings.insert("estimate", ms(stage));

        let rotation_centre = geometry
            .as_ref()
            .map(|g| g.axis)
            .or_else(|| object.map(|e| (e.cx, e.cy)));
        let polar_ring = geometry.as_ref().map(|g| g.correlator.grid.ring);
        let rolling_shutter_turn_deg = geometry
            .as_ref()
            .and_then(|g| g.shear)
            .map(|shear| shear.turn_deg);
        drop(cache);
        let (window, cut) = timeline::measured_window(&timeline, options);
        let continuation = match (geometry, answer.rate_deg_s) {
            (Some(g), Some(rate)) if options.method != Method::Tracks => Continuation::new(
                FollowOn {
                    correlator: g.correlator,
                    rate_deg_s: rate,
                    fold_deg: polar.as_ref().map_or(360.0, |p| p.fold_deg),
                    frame_interval: timeline.frame_interval,
                    points: series.points.clone(),
                    cut,
                },
                &timeline.frames,
            ),
            _ => None,
        };
        // Without a series to carry on, the speed stays the one over the first frames.
        if let (Some(cut), None) = (cut, &continuation) {
            notes.push(cut.note());
        }
        let working = Diagnostics {
            tracker: self.tracker.name(),
            analysed_frames: timeline.window.len(),
            window: Some(window),
            working_scale: 1.0,
            object_ellipse: object,
            rotation_centre,
            tracks: tracks
                .as_ref()
                .map(|t| t.summaries.clone())
                .unwrap_or_default(),
            tracks_total: tracks.as_ref().map_or(0, |t| t.summaries.len()),
            tracks_kept: tracks.as_ref().map_or(0, |t| t.kept),
            polar_ring,
            angle_series: series.points,
            angle_fit: series.fit,
            symmetry_order: symmetry,
            self_similarity_period_s: period.as_ref().map(|p| p.seconds),
            view_angle_deg,
            rolling_shutter_turn_deg,
            edge_smear_deg: cues.edge_smear_deg,
            veil_depth: decision.as_ref().and_then(|d| d.veil_depth),
            notes,
        };
        let measurement = Measurement {
            rpm: answer.rpm,
            rpm_uncertainty: answer.rpm_uncertainty,
            status: answer.status,
            decided_by: decision
                .and_then(|d| d.decided_by)
                .filter(|_| answer.status == Status::Ok),
            candidates: answer.candidates,
            methods: method_estimates,
            profile: series.profile,
            rpm_change_per_s: series.rpm_change_per_s,
            flags,
            timings_ms: timings.0,
            // Filled in once the whole clip is read (see `finish`).
            clip: ClipInfo::default(),
            diagnostics: working,
        };
        Ok((measurement, continuation))
    }
}

//! End-to-end tests of the measurement pipeline on synthetic clips with exact ground truth:
//! the clips are rendered and encoded (H.264, the `ffmpeg` CLI) by the test itself, then
//! decoded and measured exactly as a user's clip would be.

use spinrate::cli::estimate::{builtin_engine, measure_offline};
use spinrate::engine::{
    CandidateOrigin, DecidedBy, Flag, MeasureOptions, Measurement, Method, RpmRange, Status,
    TimeWindow,
};
use spinrate::synth::{BladeWidth, Pattern, SynthSpec, rpm_at, write_clip};

fn measure(spec: &SynthSpec, options: &MeasureOptions) -> Measurement {
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("clip.mp4");
    write_clip(spec, &path).expect("synthetic clip is written");
    measure_offline(&builtin_engine(), &path, options).expect("a synthetic clip is measurable")
}

/// The exact mean speed over the frames the measurement used.
fn true_rpm(spec: &SynthSpec, window: Option<TimeWindow>) -> f64 {
    let last = (spec.frames - 1) as f64 / spec.fps;
    let (start, end) = window
        .map(|w| (w.start_s, w.end_s.min(last)))
        .unwrap_or((0.0, last));
    // Speed changes linearly in time, so the mean is the speed at the middle.
    rpm_at(spec, 0.5 * (start + end)).abs()
}

fn relative_error(m: &Measurement, truth: f64) -> f64 {
    let rpm = m.rpm.expect("a speed was measured");
    (rpm - truth).abs() / truth
}

/// An ambiguous answer must still list the true speed (within 0.5 %).
fn assert_truth_among_candidates(m: &Measurement, truth: f64) {
    assert!(
        m.candidates
            .iter()
            .any(|c| (c.rpm - truth).abs() < 0.005 * truth),
        "{truth} not in {:?}",
        m.candidates
    );
}

/// With an expected range `(lo, hi)` that holds one candidate, the answer is `ok` at `rpm`
/// (to the relative `tolerance`), decided by the range.
fn assert_range_settles(spec: &SynthSpec, (lo, hi): (f64, f64), rpm: f64, tolerance: f64) {
    let hinted = measure(
        spec,
        &MeasureOptions {
            expected_rpm: Some(RpmRange::new(lo, hi).unwrap()),
            ..MeasureOptions::default()
        },
    );
    assert_eq!(hinted.status, Status::Ok, "{hinted:?}");
    assert_eq!(
        hinted.decided_by,
        Some(DecidedBy::ExpectedRpm),
        "{hinted:?}"
    );
    assert!(relative_error(&hinted, rpm) < tolerance, "{hinted:?}");
}

/// Where the candidate at `rpm` (to within 1 RPM) stands among the candidates, best first.
fn rank(m: &Measurement, rpm: f64) -> Option<usize> {
    m.candidates.iter().position(|c| (c.rpm - rpm).abs() < 1.0)
}

fn texture(seed: u64) -> Pattern {
    Pattern::RandomTexture { seed }
}

fn base(rpm: f64) -> SynthSpec {
    SynthSpec {
        width: 320,
        height: 320,
        fps: 30.0,
        frames: 45,
        rpm,
        pattern: texture(7),
        ..SynthSpec::default()
    }
}

/// Cases that must come out `ok` with a precise speed.
fn precise_cases() -> Vec<(&'static str, SynthSpec)> {
    vec![
        (
            "5 rpm",
            SynthSpec {
                frames: 60,
                ..base(5.0)
            },
        ),
        ("30 rpm", base(30.0)),
        (
            // A fifth of a turn at a mild tilt: the near-round outline must not be taken for
            // a face-on circle.
            "8 rpm, 25° view",
            SynthSpec {
                view_tilt_deg: 25.0,
                tilt_axis_deg: 30.0,
                ..base(8.0)
            },
        ),
        (
            "120 rpm, 45° view",
            SynthSpec {
                view_tilt_deg: 45.0,
                tilt_axis_deg: 20.0,
                ..base(120.0)
            },
        ),
        (
            "300 rpm counter-clockwise, 60° view",
            SynthSpec {
                view_tilt_deg: 60.0,
                ..base(-300.0)
            },
        ),
        (
            "90 rpm, 75° view",
            SynthSpec {
                view_tilt_deg: 75.0,
                width: 400,
                height: 400,
                ..base(90.0)
            },
        ),
        (
            "60 rpm, sensor noise",
            SynthSpec {
                noise_sigma: 6.0,
                ..base(60.0)
            },
        ),
        (
            "200 rpm, motion blur",
            SynthSpec {
                exposure_frac: 0.5,
                ..base(200.0)
            },
        ),
        (
            "90 rpm, camera shake",
            SynthSpec {
                shake_px: 1.5,
                ..base(90.0)
            },
        ),
        (
            "75 rpm, variable frame rate",
            SynthSpec {
                timestamp_jitter_frac: 0.3,
                ..base(75.0)
            },
        ),
        // 108°/frame, 0.3 of a turn: at a third the mirror speed turns exactly twice as far
        // the other way and the frames no longer settle it (see the thin propeller).
        ("540 rpm (108°/frame)", base(540.0)),
        (
            "off-centre, 150 rpm",
            SynthSpec {
                centre_offset: (25.0, -15.0),
                radius_frac: 0.6,
                ..base(150.0)
            },
        ),
    ]
}

#[test]
fn precise_cases_are_measured_to_a_tenth_of_a_percent() {
    let mut errors = Vec::new();
    for (name, spec) in precise_cases() {
        let m = measure(&spec, &MeasureOptions::default());
        let truth = true_rpm(&spec, None);
        assert_eq!(m.status, Status::Ok, "{name}: {m:?}");
        let error = relative_error(&m, truth);
        eprintln!(
            "{name}: truth {truth:.3}, measured {:.3} ({:.4} %)",
            m.rpm.unwrap(),
            100.0 * error
        );
        // Each case within 0.5 %; the uncertainty it reports must cover the error.
        assert!(error < 0.005, "{name}: {:?} vs {truth}", m.rpm);
        let uncertainty = m
            .rpm_uncertainty
            .expect("an uncertainty comes with the speed");
        assert!(
            (m.rpm.unwrap() - truth).abs() <= 4.0 * uncertainty + 0.001 * truth,
            "{name}: error {} beyond reported uncertainty {uncertainty}",
            m.rpm.unwrap() - truth
        );
        errors.push(error);
    }
    errors.sort_by(f64::total_cmp);
    let median = errors[errors.len() / 2];
    assert!(median <= 0.001, "median error {:.4} %", 100.0 * median);
}

#[test]
fn a_window_measures_the_speed_inside_it_while_the_object_coasts() {
    // 200 RPM slowing by 30 RPM/s over 3 s: the window's mean differs from the clip's.
    let spec = SynthSpec {
        frames: 90,
        rpm_change_per_s: -30.0,
        ..base(200.0)
    };
    let window = TimeWindow::new(0.1, 1.1).unwrap();
    let m = measure(
        &spec,
        &MeasureOptions {
            window: Some(window),
            ..MeasureOptions::default()
        },
    );
    let truth = true_rpm(&spec, Some(window));
    assert!(relative_error(&m, truth) < 0.002, "{:?} vs {truth}", m.rpm);
    let change = m.rpm_change_per_s.expect("speed change is reported");
    assert!((change + 30.0).abs() < 3.0, "change {change}");
    assert!(m.flags.contains(&Flag::SpeedChanging));
    // The profile follows the slowdown.
    let first = m.profile.first().expect("a profile");
    let last = m.profile.last().expect("a profile");
    assert!(first.rpm > last.rpm + 50.0, "{:?}", m.profile);
    for p in &m.profile {
        assert!((p.rpm - rpm_at(&spec, p.t_s)).abs() < 0.01 * p.rpm, "{p:?}");
    }
}

#[test]
fn the_profile_follows_a_spin_down_through_the_whole_clip_past_the_excerpt() {
    // 12 s, 300 → 120 RPM: the measurement keeps only its first seconds' frames; the rest
    // streams through the series in segments.
    let spec = SynthSpec {
        frames: 360,
        rpm_change_per_s: -15.0,
        ..base(300.0)
    };
    let m = measure(&spec, &MeasureOptions::default());
    let window = m
        .diagnostics
        .window
        .expect("the window measured is reported");
    assert!(window.end_s < 2.5, "{window:?}");
    assert!(m.diagnostics.analysed_frames <= 64);
    assert!(
        relative_error(&m, true_rpm(&spec, Some(window))) < 0.002,
        "{:?}",
        m.rpm
    );
    let last_t = (spec.frames - 1) as f64 / spec.fps;
    let (first, last) = (m.profile.first().unwrap(), m.profile.last().unwrap());
    assert!(
        first.t_s < 0.5 && last.t_s > last_t - 0.5,
        "{first:?} {last:?}"
    );
    for p in &m.profile {
        assert!((p.rpm - rpm_at(&spec, p.t_s)).abs() < 0.01 * p.rpm, "{p:?}");
    }
    let change = m.rpm_change_per_s.expect("speed change is reported");
    assert!((change + 15.0).abs() < 0.3, "change {change}");
    let series_end = m.diagnostics.angle_series.last().unwrap().0;
    assert!(series_end > last_t - 0.1, "series ends at {series_end}");
}

#[test]
fn slow_motion_footage_is_measured_on_a_bounded_window_and_followed_on_fewer_frames() {
    // 240 fps, 40 RPM: 1° per frame, so the series past the window needs only every few
    // frames; 1.5 s of clip is 360 frames, more than the window may hold. Its first 64
    // frames span 0.27 s and 64°: the speed is given over the whole 1.5 s from the series.
    let spec = SynthSpec {
        fps: 240.0,
        frames: 360,
        ..base(40.0)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert!(m.diagnostics.analysed_frames <= 64);
    let window = m.diagnostics.window.unwrap();
    assert!(window.end_s - window.start_s > 1.4, "{window:?}");
    assert!(
        relative_error(&m, true_rpm(&spec, Some(window))) < 0.001,
        "{:?}",
        m.rpm
    );
    assert!((m.candidates[0].rpm - m.rpm.unwrap()).abs() < 0.001 * 40.0);
    assert!(
        m.diagnostics
            .notes
            .iter()
            .any(|n| n.contains("angle series")),
        "{:?}",
        m.diagnostics.notes
    );
    let past_window: Vec<f64> = m
        .diagnostics
        .angle_series
        .iter()
        .map(|p| p.0)
        .filter(|t| *t > m.diagnostics.analysed_frames as f64 / spec.fps + 0.5)
        .collect();
    let spacing = (past_window.last().unwrap() - past_window[0]) / (past_window.len() - 1) as f64;
    assert!(
        spacing > 1.5 / spec.fps,
        "frames past the window {spacing} s apart"
    );
    let last = m.profile.last().unwrap();
    assert!(
        last.t_s > 1.2 && (last.rpm - 40.0).abs() < 0.4,
        "{:?}",
        m.profile
    );
}

#[test]
fn a_slow_motion_spin_down_is_given_as_its_mean_speed_over_the_whole_window() {
    // 240 fps, 70 RPM slowing by 8 RPM/s over 1.5 s. The first 64 frames (0.27 s) are
    // measured and the series carries the speed over the rest on every few frames only: a
    // line through its points with equal weights leant towards the densely sampled start and
    // read 1.1 % fast.
    let spec = SynthSpec {
        fps: 240.0,
        frames: 360,
        rpm_change_per_s: -8.0,
        ..base(70.0)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    let window = m.diagnostics.window.unwrap();
    assert!(window.end_s - window.start_s > 1.4, "{window:?}");
    let truth = true_rpm(&spec, Some(window));
    assert!(relative_error(&m, truth) < 0.002, "{:?} vs {truth}", m.rpm);
}

#[test]
fn a_marker_past_the_sampling_limit_keeps_the_copies_its_tracks_follow_from_settling_it() {
    // Three grey arms, one with a coloured marker, at 2353.5 RPM and 24 fps: 588°/frame.
    // The grey arms step 11.6°/frame back (47 RPM), which the tracks follow; over all
    // channels the frames correlate 0.87 at the marker's 132°/frame back and about 0.3 at
    // the arms' copies. The tracks once chose the copy, whose grey symmetry made 47 RPM `ok`
    // (−98 %). The frames' own turn is near its limit, so the answer is ambiguous.
    let spec = SynthSpec {
        fps: 24.0,
        frames: 72,
        pattern: Pattern::Markers { arms: 3, seed: 5 },
        ..base(2353.5)
    };
    let truth = true_rpm(&spec, None);
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert_truth_among_candidates(&m, truth);
    assert!(rank(&m, 46.5) > Some(0), "{:?}", m.candidates);
}

#[test]
fn a_marked_blade_leaves_a_fan_only_the_symmetry_of_the_copies_colour_cannot_tell_apart() {
    // Six blades, one marked, at 445.7 RPM and 60 fps: 44.6° a frame, which as a 6-fold
    // object looks like 15.4° back (154.3 RPM), a quarter of a fold and settled. Colour
    // tells apart four of the five copies but agrees nearly as well with the half-turn one:
    // the fan is 2-fold in colour, and under that fold 44.6° a frame is settled. Taken as
    // 6-fold whole, it came out `ok` at 154.3 RPM (−65 %).
    let spec = SynthSpec {
        background_seed: 12,
        ..rotor(fan(6, BladeWidth::Normal, false, true), 445.7, 60.0, 90)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert_eq!(m.decided_by, Some(DecidedBy::Frames), "{m:?}");
    assert!(relative_error(&m, 445.7) < 0.002, "{m:?}");
}

#[test]
fn a_marker_whose_copy_the_frames_reject_is_not_answered_as_the_copy() {
    // Two arms, one with a coloured marker, at −921.2 RPM and 30 fps: 184.2° a frame back,
    // which the grey arms show as 4.2° a frame (21.2 RPM). Colour alone agrees about as well
    // with the arms' copy, but over all channels the frames correlate far worse with it
    // than with the marker's turn: the copy is no symmetry, and the marker's turn, near half a
    // turn a frame, is open either way (878.8 or 921.2 RPM). It came out `ok` at 21.2 RPM.
    let spec = SynthSpec {
        pattern: Pattern::Markers { arms: 2, seed: 11 },
        background_seed: 12,
        ..base(-921.2)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert_truth_among_candidates(&m, 921.2);
    assert_truth_among_candidates(&m, 878.8);
    assert_ne!(rank(&m, 21.2), Some(0), "{:?}", m.candidates);
}

#[test]
fn a_symmetric_object_well_inside_the_sampling_limit_is_settled_by_the_frames() {
    // 20°/frame of a 3-fold object: every other speed giving these frames turns at least
    // 100°/frame the other way.
    let spec = SynthSpec {
        pattern: Pattern::Symmetric { arms: 3, seed: 3 },
        ..base(100.0)
    };
    let truth = true_rpm(&spec, None);
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert_eq!(m.decided_by, Some(DecidedBy::Frames));
    assert!(m.flags.contains(&Flag::SymmetricObject), "{:?}", m.flags);
    assert!(relative_error(&m, truth) < 0.001, "{m:?}");
    // The look-alike speeds are listed: 100 − 600 = −500 and 100 + 600 = 700 RPM.
    assert_truth_among_candidates(&m, 500.0);
    assert_truth_among_candidates(&m, 700.0);
}

#[test]
fn a_symmetric_object_near_its_sampling_limit_is_ambiguous_until_a_hint_decides() {
    // 50°/frame of a 3-fold object (250 RPM): −70°/frame (350 RPM the other way) gives the
    // same frames.
    let spec = SynthSpec {
        pattern: Pattern::Symmetric { arms: 3, seed: 3 },
        ..base(250.0)
    };
    let truth = true_rpm(&spec, None);
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert_eq!(m.decided_by, None);
    assert_truth_among_candidates(&m, truth);
    assert_truth_among_candidates(&m, 350.0);
    // A range that holds only the truth decides.
    assert_range_settles(&spec, (200.0, 300.0), truth, 0.001);
    // A range far past the sampling limit picks the alias it holds, never fails.
    let fast = measure(
        &spec,
        &MeasureOptions {
            expected_rpm: Some(RpmRange::new(1400.0, 1500.0).unwrap()),
            ..MeasureOptions::default()
        },
    );
    assert_eq!(fast.status, Status::Ok, "{fast:?}");
    assert!(
        (fast.rpm.unwrap() - 1450.0).abs() < 0.001 * 1450.0,
        "{fast:?}"
    );
}

#[test]
fn colour_markers_tell_symmetric_arms_apart_or_the_answer_says_it_cannot() {
    let spec = SynthSpec {
        pattern: Pattern::Markers { arms: 3, seed: 5 },
        ..base(150.0)
    };
    let truth = true_rpm(&spec, None);
    let m = measure(&spec, &MeasureOptions::default());
    match m.status {
        Status::Ok => assert!(relative_error(&m, truth) < 0.005, "{m:?}"),
        Status::Ambiguous => assert_truth_among_candidates(&m, truth),
        Status::Failed => panic!("failed: {m:?}"),
    }
}

#[test]
fn near_half_a_turn_per_frame_is_flagged_as_aliased() {
    // 0.45 turn per frame: 162°/frame at 30 fps = 810 RPM.
    let spec = base(810.0);
    let truth = true_rpm(&spec, None);
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert!(m.flags.contains(&Flag::Aliased), "{:?}", m.flags);
    assert_truth_among_candidates(&m, truth);
    // Beyond half a turn the pictures are those of a slower backward turn: 1.2 turns per
    // frame look like 0.2 — the true speed must still be listed as an alias.
    let beyond = base(2160.0);
    let m = measure(&beyond, &MeasureOptions::default());
    assert!(
        m.candidates
            .iter()
            .any(|c| c.origin == CandidateOrigin::Alias && (c.rpm - 2160.0).abs() < 0.005 * 2160.0),
        "{:?}",
        m.candidates
    );
}

#[test]
fn the_tracks_method_alone_reproduces_the_thesis_pipeline() {
    let spec = SynthSpec {
        frames: 31,
        view_tilt_deg: 30.0,
        ..base(40.0)
    };
    let truth = true_rpm(&spec, None);
    let m = measure(
        &spec,
        &MeasureOptions {
            method: Method::Tracks,
            ..MeasureOptions::default()
        },
    );
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert!(relative_error(&m, truth) < 0.01, "{:?} vs {truth}", m.rpm);
    assert!(
        m.diagnostics.tracks_kept >= 10,
        "{}",
        m.diagnostics.tracks_kept
    );
}

#[test]
fn the_homography_method_reads_a_slow_turn_with_no_geometry() {
    // 25 RPM seen at 50°: under half a turn in the clip, where the polar method depends on
    // the centre it is given and the tracked points' homography does not.
    let spec = SynthSpec {
        frames: 31,
        view_tilt_deg: 50.0,
        ..base(25.0)
    };
    let truth = true_rpm(&spec, None);
    let m = measure(&spec, &MeasureOptions::default());
    let homography = m
        .methods
        .iter()
        .find(|e| e.method == "homography")
        .and_then(|e| e.rpm)
        .unwrap_or_else(|| panic!("no homography figure: {:?}", m.methods));
    assert!(
        (homography - truth).abs() < 0.005 * truth,
        "{homography} vs {truth}"
    );
    assert!(
        !m.flags.contains(&spinrate::engine::Flag::MethodsDisagree),
        "{:?}",
        m.flags
    );
}

#[test]
fn a_still_object_is_not_given_a_speed() {
    let spec = base(0.0);
    let m = measure(&spec, &MeasureOptions::default());
    assert!(
        m.status == Status::Failed || m.flags.contains(&Flag::NoRotation),
        "{m:?}"
    );
}

fn fan(blades: u32, blade_width: BladeWidth, translucent: bool, marked: bool) -> Pattern {
    Pattern::Fan {
        blades,
        seed: 11,
        blade_width,
        translucent,
        marked,
    }
}

/// A fan of `blades` identical opaque blades, their texture seeded 1.
fn plain_fan(blades: u32) -> Pattern {
    Pattern::Fan {
        blades,
        seed: 1,
        blade_width: BladeWidth::Normal,
        translucent: false,
        marked: false,
    }
}

/// `ok` within 0.2 % of `rpm`, seen `fold`-fold.
fn assert_ok_and_folded(m: &Measurement, rpm: f64, fold: u32) {
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert!(relative_error(m, rpm) < 0.002, "{m:?}");
    assert_eq!(m.diagnostics.symmetry_order, fold, "{m:?}");
}

/// An open rotor: the static background shows between the blades.
fn rotor(pattern: Pattern, rpm: f64, fps: f64, frames: usize) -> SynthSpec {
    SynthSpec {
        fps,
        frames,
        pattern,
        ..base(rpm)
    }
}

#[test]
fn open_fans_filmed_in_step_with_their_blades_are_located_and_measured() {
    // 40°/frame of a 3-blade fan: the blades stand in only three places across the frames.
    // The marked blade tells the blades apart, so the answer is the one speed.
    let marked = rotor(fan(3, BladeWidth::Normal, false, true), 400.0, 60.0, 60);
    let m = measure(&marked, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert!(relative_error(&m, 400.0) < 0.002, "{m:?}");
    // Five identical blades at 18°/frame: the next look-alike speed turns 54°/frame the
    // other way, so the frames settle it.
    let five = rotor(fan(5, BladeWidth::Normal, false, false), 180.0, 60.0, 90);
    let m = measure(&five, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert_eq!(m.decided_by, Some(DecidedBy::Frames));
    assert!(relative_error(&m, 180.0) < 0.002, "{m:?}");
    assert_truth_among_candidates(&m, 540.0);
}

#[test]
fn a_tilted_open_fan_is_measured_about_its_axis() {
    // 30°/frame of a 3-blade fan seen 45° off its axis: the blades stand in twelve places,
    // whose swept sectors stand out against this background unequally. Their moments are
    // pulled off the axis (measured so, it came out `ambiguous` 15 % slow, read as 1-fold);
    // the point the sectors meet at and their tips are not.
    let blades = plain_fan(3);
    let spec = SynthSpec {
        width: 400,
        height: 400,
        view_tilt_deg: 45.0,
        tilt_axis_deg: 0.0,
        background_seed: 2,
        ..rotor(blades, 300.0, 60.0, 60)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_ok_and_folded(&m, 300.0, 3);
    // The outline is read from the rounded ends of the blades' sectors: close, not exact
    // (over whole turns its shape costs the speed nothing).
    let view = m.diagnostics.view_angle_deg.expect("a view angle");
    assert!((view - 45.0).abs() < 8.0, "{view}");
}

#[test]
fn a_thin_propeller_at_a_high_frame_rate_is_measured() {
    // 2400 RPM at 240 fps: 60°/frame of a 2-blade propeller, a third of its 180° fold. The
    // next look-alike turns exactly twice as far the other way (120°/frame, 4800 RPM), as a
    // 4-blade fan past its limit at 60°/frame shows 30°/frame backwards: the frames put the
    // slower first but do not settle it, and a range does.
    let spec = rotor(fan(2, BladeWidth::Thin, false, false), 2400.0, 240.0, 240);
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert!(m.flags.contains(&Flag::Aliased), "{:?}", m.flags);
    assert!(relative_error(&m, 2400.0) < 0.002, "{m:?}");
    assert_eq!(rank(&m, 4800.0), Some(1), "{:?}", m.candidates);
    assert_range_settles(&spec, (1000.0, 4000.0), 2400.0, 0.002);
}

#[test]
fn a_translucent_fan_over_a_housing_is_ambiguous_until_hints_decide() {
    // 48°/frame of a 4-blade fan (240 RPM at 30 fps) gives the frames of 42°/frame
    // backwards (210 RPM): no cue in the frames tells them apart.
    let spec = SynthSpec {
        housing: true,
        ..rotor(fan(4, BladeWidth::Normal, true, false), 240.0, 30.0, 45)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert!(m.flags.contains(&Flag::SymmetricObject), "{:?}", m.flags);
    assert_truth_among_candidates(&m, 240.0);
    assert_truth_among_candidates(&m, 210.0);
    let hinted = measure(
        &spec,
        &MeasureOptions {
            blade_count: Some(4),
            expected_rpm: Some(RpmRange::new(220.0, 500.0).unwrap()),
            ..MeasureOptions::default()
        },
    );
    assert_eq!(hinted.status, Status::Ok, "{hinted:?}");
    assert_eq!(hinted.decided_by, Some(DecidedBy::ExpectedRpm));
    assert!(relative_error(&hinted, 240.0) < 0.002, "{hinted:?}");
}

#[test]
fn with_the_exposure_time_motion_blur_rules_out_a_fans_slow_alias() {
    // 900 RPM at 60 fps: 90°/frame of a 3-blade fan looks like 30°/frame backwards (300 RPM),
    // but the shutter, open half the frame, smears the blades over 45°, which 300 RPM cannot
    // leave. 1500 RPM backwards smears them over 75°: the negative of a 45° smear on a 120°
    // pitch, so the blur cannot tell it from 900.
    let spec = half_shutter_fan_at_900(60);
    let m = measure(&spec, &MeasureOptions::default());
    assert_truth_among_candidates(&m, 900.0);
    assert_motion_blur_rules_out_300(&spec);
}

/// A 3-blade fan at 900 RPM, 60 fps, its shutter open half of each frame.
fn half_shutter_fan_at_900(frames: usize) -> SynthSpec {
    SynthSpec {
        exposure_frac: 0.5,
        ..rotor(
            fan(3, BladeWidth::Normal, false, false),
            900.0,
            60.0,
            frames,
        )
    }
}

/// Given its exposure time, the fan's blur rules out 300 RPM and puts 900 first, with the
/// 1500 RPM its blur cannot tell apart.
fn assert_motion_blur_rules_out_300(spec: &SynthSpec) {
    let timed = measure(
        spec,
        &MeasureOptions {
            exposure_s: Some(0.5 / 60.0),
            ..MeasureOptions::default()
        },
    );
    assert_eq!(timed.status, Status::Ambiguous, "{timed:?}");
    assert!(timed.flags.contains(&Flag::Aliased), "{timed:?}");
    assert!(
        relative_error(&timed, 900.0) < 0.002,
        "900 RPM leads: {timed:?}"
    );
    assert_eq!(rank(&timed, 1500.0), Some(1), "{:?}", timed.candidates);
    assert!(
        rank(&timed, 300.0) > rank(&timed, 1500.0),
        "{:?}",
        timed.candidates
    );
}

#[test]
fn the_blur_is_read_when_the_window_holds_a_whole_turn_every_four_frames() {
    // The same fan over 1.5 s: the window's 64 frames, sampled every 4th, would all show the
    // fan at one orientation (90°/frame × 4 = 360°), so no blur was read and 300 RPM came out
    // `ok` despite the exposure time.
    assert_motion_blur_rules_out_300(&half_shutter_fan_at_900(90));
}

#[test]
fn a_blur_past_half_the_blade_pitch_is_read_as_its_mirror_and_leaves_the_answer_open() {
    // 900 RPM at 60 fps, 5 blades (72° pitch), the shutter open half the frame: a 45° smear,
    // the negative of the 27° one that 540 RPM backwards would leave. The blur rules out the
    // slow 180 RPM but cannot choose between the two; it once answered `ok` 540.
    let spec = SynthSpec {
        exposure_frac: 0.5,
        ..rotor(fan(5, BladeWidth::Normal, false, false), 900.0, 60.0, 60)
    };
    let m = measure(
        &spec,
        &MeasureOptions {
            exposure_s: Some(0.5 / 60.0),
            ..MeasureOptions::default()
        },
    );
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert!(matches!(rank(&m, 900.0), Some(0 | 1)), "{:?}", m.candidates);
    assert!(matches!(rank(&m, 540.0), Some(0 | 1)), "{:?}", m.candidates);
    assert!(rank(&m, 180.0) > rank(&m, 900.0), "{:?}", m.candidates);
}

#[test]
fn a_blurred_fan_the_frame_rate_all_but_freezes_is_not_taken_for_a_slow_one() {
    // 740 RPM at 60 fps: 74°/frame of a 5-blade fan (72° pitch) looks like 2°/frame, 20 RPM.
    // With the shutter open half the frame its edges are smeared over far more than 2°, so
    // 20 RPM cannot have made the picture; without the exposure time nothing tells 740 from
    // 700 backwards or the faster look-alikes. It came out `ok` 20 RPM.
    let spec = SynthSpec {
        exposure_frac: 0.5,
        ..rotor(fan(5, BladeWidth::Normal, false, false), 740.0, 60.0, 60)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert!(m.flags.contains(&Flag::Aliased), "{m:?}");
    assert_truth_among_candidates(&m, 740.0);
    assert!(rank(&m, 20.0) > rank(&m, 740.0), "{:?}", m.candidates);
    // The same fan turning 20 RPM, the shutter open the whole frame: its own 2° smear does
    // not rule it out.
    let slow = SynthSpec {
        exposure_frac: 1.0,
        ..rotor(fan(5, BladeWidth::Normal, false, false), 20.0, 60.0, 60)
    };
    let m = measure(&slow, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert!(relative_error(&m, 20.0) < 0.01, "{m:?}");
}

#[test]
fn a_fan_blurred_past_its_blades_width_over_a_sharp_background_is_not_taken_for_a_slow_one() {
    // 620 RPM at 30 fps: 124°/frame of a 3-blade fan looks like 4°/frame, 20 RPM. Half open,
    // the shutter smears the 30° blades over 62°: faint ramps over the sharp background
    // between them, which read as sharp edges until only what moves was read. It came out
    // `ok` 20 RPM.
    let spec = SynthSpec {
        exposure_frac: 0.5,
        ..rotor(fan(3, BladeWidth::Normal, false, false), 620.0, 30.0, 60)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert_truth_among_candidates(&m, 620.0);
    let smear = m.diagnostics.edge_smear_deg.expect("a smear reading");
    assert!((7.0..=62.0).contains(&smear), "{smear}");
}

#[test]
fn a_fan_blurred_into_a_veil_is_not_taken_for_a_slow_one() {
    // 2337 RPM at 30 fps: 467°/frame of a 4-blade fan looks like 17°/frame, 87 RPM, well
    // inside its limit. The shutter, open 10.7 ms, smears each 30° blade over 150°, past the
    // next one: every angle is partly covered all the time, a veil the busy scene shows
    // through. It came out `ok` 87 RPM.
    let veil = SynthSpec {
        exposure_frac: 0.32,
        background_cell_frac: 0.05,
        ..rotor(plain_fan(4), 2337.0, 30.0, 60)
    };
    let m = measure(&veil, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert!(m.flags.contains(&Flag::Aliased), "{m:?}");
    assert_truth_among_candidates(&m, 2337.0);
    let depth = m.diagnostics.veil_depth.expect("a veil depth");
    assert!(depth < 0.8, "{depth}");
    // The same fan at the speed its frames show: sharp blades with the scene between them.
    let slow = SynthSpec { rpm: 87.0, ..veil };
    let m = measure(&slow, &MeasureOptions::default());
    assert_ok_and_folded(&m, 87.0, 4);
    let depth = m.diagnostics.veil_depth.expect("a veil depth");
    assert!(depth >= 1.0, "{depth}");
}

#[test]
fn a_picture_the_rolling_shutter_shears_past_following_is_not_answered_ok() {
    // A disc at 1080 RPM, 30 fps, read out over 20 ms: it turns 130° from the top row to the
    // bottom one, so every frame is a different spiral. Consecutive frames still match
    // somewhere, but no one speed explains the window. It came out `ok` 599 RPM.
    let spec = SynthSpec {
        readout_s: 0.02,
        frames: 60,
        ..base(1080.0)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_ne!(m.status, Status::Ok, "{m:?}");
}

#[test]
fn a_shear_no_walk_climbs_to_is_found_on_a_grid_and_picks_the_alias() {
    // A textured disc at 1080 RPM, 30 fps: 216°/frame, which the frames show as 144°/frame
    // backwards (720 RPM). Read out over 20 ms it turns 130° from the top row to the bottom
    // one. A fine texture matches itself only near that shear, so a walk from none never
    // reaches it, and the sheared frames showed 154°/frame: the candidates were 772 and 1028
    // RPM, the truth not among them. Found on a grid, the shear's sense rules out the
    // backward rungs and 1080 RPM leads (2880 RPM over a 7.5 ms readout stays listed). A
    // range holding the truth settles it: it once picked the rung nearest the pulled turn,
    // `ok` 1028 RPM (−4.8 %).
    let spec = SynthSpec {
        width: 640,
        height: 480,
        frames: 90,
        readout_s: 0.02,
        pattern: texture(1),
        background_seed: 2,
        ..base(1080.0)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert!(relative_error(&m, 1080.0) < 0.002, "1080 RPM leads: {m:?}");
    assert!(rank(&m, 720.0) > Some(0), "{:?}", m.candidates);
    let turn = m
        .diagnostics
        .rolling_shutter_turn_deg
        .expect("a shear undone");
    let truth = 1080.0 * 6.0 * 0.02;
    assert!(
        (turn.abs() - truth).abs() < 0.1 * truth,
        "{turn}° for {truth}°"
    );
    assert_range_settles(&spec, (810.0, 1350.0), 1080.0, 0.002);
}

#[test]
fn a_sheared_fan_read_as_one_blade_is_listed_on_the_fold_its_repeat_proves() {
    // A 3-blade fan at 620 RPM, 30 fps, read out over 20 ms (74° of shear): the shear breaks
    // each frame's 3-fold look, so the picture read 1-fold, and the ladder on a whole turn
    // held no speed near 620. Its picture comes back whole every third of the 4°/frame
    // turn the frames show: on that fold the shear rules out the slow rung and 620 leads.
    let spec = SynthSpec {
        width: 640,
        height: 480,
        readout_s: 0.02,
        background_seed: 2,
        ..rotor(plain_fan(3), 620.0, 30.0, 90)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert!(relative_error(&m, 620.0) < 0.002, "620 RPM leads: {m:?}");
    assert_eq!(m.diagnostics.symmetry_order, 3, "{m:?}");
    let notes = &m.diagnostics.notes;
    assert!(
        notes.iter().any(|n| n.contains("comes back whole")),
        "{notes:?}"
    );
}

#[test]
fn half_a_fold_a_frame_is_one_speed_either_way_and_a_range_holding_it_settles_it() {
    // 300 RPM at 30 fps: 60°/frame of a 3-blade fan, half its 120° pitch, which the frames
    // show as 60° forwards or backwards: one speed, listed once. With a range that holds it
    // (and no other rung) it came out ambiguous between 299.999 and 300.001.
    let spec = rotor(fan(3, BladeWidth::Normal, false, false), 300.0, 30.0, 45);
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ambiguous, "{m:?}");
    assert_truth_among_candidates(&m, 300.0);
    for (i, a) in m.candidates.iter().enumerate() {
        for b in &m.candidates[i + 1..] {
            assert!((a.rpm - b.rpm).abs() > 0.01, "{:?}", m.candidates);
        }
    }
    assert_range_settles(&spec, (270.0, 330.0), 300.0, 0.01);
}

#[test]
fn the_rolling_shutter_rules_out_a_fans_slow_backward_alias() {
    // 900 RPM at 60 fps: 90°/frame of a 5-blade fan looks like 18°/frame backwards (180 RPM).
    // Its rows, read out over 15 ms, show it turned up to 81° further from the top row to the
    // bottom one, the way it truly turns: the backward speeds are ruled out.
    let five = plain_fan(5);
    let spec = SynthSpec {
        exposure_frac: 0.5,
        readout_s: 0.015,
        background_seed: 2,
        ..rotor(five, 900.0, 60.0, 60)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_ne!(m.status, Status::Ok, "{m:?}");
    assert!(m.flags.contains(&Flag::Aliased), "{m:?}");
    assert!(relative_error(&m, 900.0) < 0.002, "900 RPM leads: {m:?}");
    // The backward speeds stay listed, after those the shear allows.
    assert!(rank(&m, 180.0) > rank(&m, 1620.0), "{:?}", m.candidates);
}

#[test]
fn wheels_with_more_spokes_than_the_few_symmetries_are_settled_by_their_frames() {
    // 16 spokes at 45 RPM, 60 fps: 4.5°/frame of a 22.5° fold. The picture's symmetry among
    // the few reads 8; its picture comes back every 5 frames, a 16th of a turn. 28 thin
    // spokes at 28 RPM: 2.8°/frame of a 12.9° fold, which the picture's symmetry read as
    // none among the few. Both were `ambiguous`, their repeat unexplained.
    let cases = [(16, 45.0, 320, 320, 60, 2), (28, 28.0, 640, 480, 120, 901)];
    for (spokes, rpm, width, height, frames, background_seed) in cases {
        let wheel = Pattern::Spokes {
            spokes,
            seed: background_seed - 1,
            valve: false,
        };
        let spec = SynthSpec {
            width,
            height,
            background_seed,
            ..rotor(wheel, rpm, 60.0, frames)
        };
        let m = measure(&spec, &MeasureOptions::default());
        assert_eq!(m.status, Status::Ok, "{spokes} spokes: {m:?}");
        assert_eq!(m.decided_by, Some(DecidedBy::Frames));
        assert_eq!(m.diagnostics.symmetry_order, spokes, "{m:?}");
        assert!(relative_error(&m, rpm) < 0.002, "{spokes} spokes: {m:?}");
    }
}

#[test]
fn a_twelve_spoke_wheel_is_settled_by_its_frames() {
    // 90 RPM at 60 fps: 9°/frame of 12 thin spokes 30° apart; the next look-alike speed
    // turns 21°/frame the other way. The picture's own symmetry reads as 6 at its angular
    // resolution, the 12 equally good turned copies say 12.
    let m = measure(&twelve_spoke_wheel(0.0, 7), &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert_eq!(m.decided_by, Some(DecidedBy::Frames));
    assert_eq!(m.diagnostics.symmetry_order, 12, "{m:?}");
    assert!(relative_error(&m, 90.0) < 0.002, "{m:?}");
    // A global shutter: no shear to undo.
    assert_eq!(m.diagnostics.rolling_shutter_turn_deg, None, "{m:?}");
}

#[test]
fn a_shear_beyond_the_frames_speed_shows_a_fan_turns_faster_than_they_show() {
    // A 4-blade fan at 400 RPM, 30 fps: 80°/frame, which the frames show as 10°/frame
    // backwards (50 RPM); read out over 15 ms its rows show it turned 36° the true way. A
    // 3-blade fan at 620 RPM: 4°/frame forwards, 37° over a 10 ms readout, far more than 20
    // RPM turns in any phone's readout. At 640×480 the first came out `ok` at 50 RPM and the
    // second listed 620 RPM fourth.
    let cases = [(4, 400.0, 50.0, 0.015), (3, 620.0, 20.0, 0.010)];
    for (blades, rpm, apparent, readout_s) in cases {
        let spec = SynthSpec {
            readout_s,
            ..rotor(fan(blades, BladeWidth::Normal, false, false), rpm, 30.0, 45)
        };
        let m = measure(&spec, &MeasureOptions::default());
        assert_eq!(m.status, Status::Ambiguous, "{blades} blades: {m:?}");
        assert!(m.flags.contains(&Flag::Aliased), "{m:?}");
        assert!(relative_error(&m, rpm) < 0.002, "{rpm} RPM leads: {m:?}");
        assert!(rank(&m, apparent) > Some(0), "{:?}", m.candidates);
        let turn = m
            .diagnostics
            .rolling_shutter_turn_deg
            .expect("a shear undone");
        let truth = rpm * 6.0 * readout_s;
        // Where the frames agree best lies well within the cue's three errors (45 %).
        assert!((turn - truth).abs() < 0.3 * truth, "{turn}° for {truth}°");
        let notes = &m.diagnostics.notes;
        assert!(
            notes.iter().any(|n| n.contains("rolling shutter")),
            "{notes:?}"
        );
    }
    // With a global shutter the same fans are settled by their frames: no shear is found.
    let spec = rotor(fan(4, BladeWidth::Normal, false, false), 50.0, 30.0, 45);
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.diagnostics.rolling_shutter_turn_deg, None, "{m:?}");
}

#[test]
fn a_shear_that_shows_the_frames_a_copy_of_their_turn_still_counts() {
    // A 3-blade fan at 469.4 RPM, 30 fps: 93.9° a frame, which its copies show as 26.1° a
    // frame back (130.6 RPM) or 146.1° back (730.6 RPM), all three scoring within 0.04 of
    // each other. Its rows, read over 33 ms, are sheared forward; with the shear undone the
    // frames agree far better and the true 469.4 RPM comes first, yet the shear was dropped
    // for not keeping the -731 RPM it was found from, and 130.6 RPM came out `ok` (−72 %).
    let spec = SynthSpec {
        width: 640,
        height: 480,
        frames: 60,
        view_tilt_deg: 42.0,
        tilt_axis_deg: 53.0,
        radius_frac: 0.53,
        exposure_frac: 0.5,
        readout_s: 0.033,
        background_seed: 916,
        ..rotor(
            Pattern::Fan {
                blades: 3,
                seed: 915,
                blade_width: BladeWidth::Normal,
                translucent: false,
                marked: false,
            },
            469.4,
            30.0,
            60,
        )
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_ne!(m.status, Status::Ok, "{m:?}");
    assert!(m.diagnostics.rolling_shutter_turn_deg.is_some(), "{m:?}");
    assert_eq!(rank(&m, 469.4), Some(0), "{:?}", m.candidates);
    assert_ne!(rank(&m, 130.6), Some(0), "{:?}", m.candidates);
}

#[test]
fn a_tilted_fan_over_a_busy_scene_is_outlined_and_its_blades_seen_alike() {
    // A 3-blade fan at 150 RPM, 60° to the axis, over a scene of medium-sized patches: the
    // pale blades flicker little over pale patches, so the swept region at Otsu's threshold
    // lost most of the disc, and the frames showed the blades' edges against what lies behind
    // them, so the fan read 1-fold. Over the first scene the outline came out a third too
    // small, at the wrong angle, and the answer ambiguous at 900 RPM with the truth not
    // listed; over the second the region was the quarter of the disc where the blades pass
    // over dark patches, 75 px off its centre, and the answer `ok` at 450 RPM. The region
    // found at a lower threshold with its holes filled is the disc, and against the next
    // frame the blades match their look-alikes as well as themselves.
    for (fan_seed, background_seed) in [(1, 2), (4, 5)] {
        let blades = Pattern::Fan {
            blades: 3,
            seed: fan_seed,
            blade_width: BladeWidth::Normal,
            translucent: false,
            marked: false,
        };
        let spec = SynthSpec {
            width: 640,
            height: 480,
            view_tilt_deg: 60.0,
            tilt_axis_deg: 30.0,
            radius_frac: 0.6,
            exposure_frac: 0.12,
            noise_sigma: 2.0,
            background_seed,
            background_cell_frac: 0.12,
            ..rotor(blades, 150.0, 30.0, 45)
        };
        let m = measure(&spec, &MeasureOptions::default());
        assert_ok_and_folded(&m, 150.0, 3);
        let outline = m.diagnostics.object_ellipse.expect("an outline");
        // 0.6 of half the shorter side: 144 px, 72 px across the tilt.
        assert!((outline.a - 144.0).abs() < 0.05 * 144.0, "{outline:?}");
        assert!((outline.b - 72.0).abs() < 0.05 * 72.0, "{outline:?}");
    }
}

#[test]
fn a_rolling_shutters_shear_is_undone_before_a_spoked_wheel_is_measured() {
    // A 20 ms readout shears the wheel by 10.8°: each thin spoke moves by its own amount,
    // and the match followed some of them (the answer came out `ok` 2.6 % slow) until the
    // shear was undone; over 30 ms, 16.2° (it came out `ok` 1.4 % slow while the shear was
    // placed only to the walk's 8.1° steps). The speed leads to a fifth of a percent and the
    // spokes' symmetry is seen once the shear is undone.
    for (readout_s, background_seed) in [(0.02, 2), (0.02, 7), (0.03, 2)] {
        let m = measure(
            &twelve_spoke_wheel(readout_s, background_seed),
            &MeasureOptions::default(),
        );
        assert!(relative_error(&m, 90.0) < 0.002, "{m:?}");
        assert_eq!(m.diagnostics.symmetry_order, 12, "{m:?}");
        // 9°/frame of spokes 30° apart is 0.3 of a fold, which the frames settle, with the
        // speeds twelve spokes look alike at (21°/frame back, 39° on) listed.
        assert_truth_among_candidates(&m, 210.0);
        assert_truth_among_candidates(&m, 390.0);
        // The shear undone: 540°/s over the readout, to within a quarter.
        let expected = 540.0 * readout_s;
        let turn = m.diagnostics.rolling_shutter_turn_deg.unwrap_or(0.0);
        assert!(
            (turn - expected).abs() <= 0.3 * expected,
            "{turn}° for {expected}°: {m:?}"
        );
    }
}

/// A 12-spoke wheel at 90 RPM filmed at 60 fps, its rows read out over `readout_s`.
fn twelve_spoke_wheel(readout_s: f64, background_seed: u64) -> SynthSpec {
    let spokes = Pattern::Spokes {
        spokes: 12,
        seed: 1,
        valve: false,
    };
    SynthSpec {
        readout_s,
        background_seed,
        ..rotor(spokes, 90.0, 60.0, 60)
    }
}

#[test]
fn a_rolling_shutter_leaves_a_slow_disc_settled_by_its_frames() {
    // 60 RPM counter-clockwise, a 30 ms readout: the shear (about 11°) agrees with the slow
    // speed, which the frames settle on their own.
    let spec = SynthSpec {
        readout_s: 0.03,
        ..base(-60.0)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert_eq!(m.status, Status::Ok, "{m:?}");
    assert_eq!(m.decided_by, Some(DecidedBy::Frames));
    assert!(relative_error(&m, 60.0) < 0.002, "{m:?}");
}

#[test]
fn a_sharp_card_in_4k_is_not_taken_for_a_blurred_fast_one() {
    // 3 RPM at a 25° view, filmed in 4K: scaled down 12 times, its texture reads as a weak
    // blur, which must not displace the slow speed the frames show.
    let spec = SynthSpec {
        width: 3840,
        height: 2160,
        frames: 31,
        view_tilt_deg: 25.0,
        radius_frac: 0.5,
        ..base(3.0)
    };
    let m = measure(&spec, &MeasureOptions::default());
    assert!((m.candidates[0].rpm - 3.0).abs() < 0.05 * 3.0, "{m:?}");
}

#[test]
fn estimate_ends_cleanly_when_its_reader_stops_early() {
    // `spinrate estimate --json clip | head -c 10`: the pipe closes before the answer is
    // written, which used to panic ("failed printing to stdout", exit 101).
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("clip.mp4");
    write_clip(&base(60.0), &path).expect("synthetic clip is written");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_spinrate"))
        .arg("estimate")
        .arg(&path)
        .arg("--json")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spinrate runs");
    drop(child.stdout.take());
    let output = child.wait_with_output().expect("spinrate finishes");
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
}

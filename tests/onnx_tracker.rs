//! The ONNX flow tracker against flow models with known output, built by the test itself.
//!
//! Needs python3 with the `onnx` package and the ONNX Runtime library (scripts/setup-onnx.sh);
//! without them each test prints why it is skipped, and under CI it fails instead.
//!
//! Benchmark (time per frame pair on a small convolutional model at 256×320, next to the
//! built-in tracker on the same frames):
//! `cargo test --release --test onnx_tracker -- --ignored --nocapture benchmark`

#[path = "support/flow_models.rs"]
mod flow_models;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

use clap::Parser;
use flow_models::*;
use spinrate::engine::image::{Colour, Frame, Plane};
use spinrate::engine::onnx_flow::{
    InputSize, OnnxFlowConfig, OnnxFlowTracker, TrackerChoice, TrackerKind, ValueRange,
    build_tracker,
};
use spinrate::engine::track::LucasKanade;
use spinrate::engine::{EngineError, Track, Tracker};

/// Positions from the tracker must match the exact ones this closely (float32 model output).
const EXACT_PX: f64 = 1e-3;

/// A textured frame whose top-left `block`×`block` pixels carry frame `k`'s time code.
fn frame(width: usize, height: usize, k: usize, block: usize) -> Frame {
    let texture = |x: usize, y: usize| {
        let h = (x as u32).wrapping_mul(73_856_093) ^ (y as u32).wrapping_mul(19_349_663);
        (h % 200) as f32 + 20.0
    };
    let in_block = |x: usize, y: usize| x < block && y < block;
    let gray = Plane::from_fn(width, height, |x, y| {
        if in_block(x, y) {
            time_code_level(k)
        } else {
            texture(x, y)
        }
    });
    let chroma = |phase: usize| {
        Plane::from_fn(width, height, move |x, y| {
            if in_block(x, y) {
                0.0
            } else {
                ((x + 3 * y + phase) % 40) as f32 - 20.0
            }
        })
    };
    Frame {
        t_s: k as f64 / 30.0,
        gray,
        colour: Colour::Opponent([chroma(0), chroma(7)]),
    }
}

fn frames(width: usize, height: usize, count: usize, block: usize) -> Vec<Frame> {
    (0..count).map(|k| frame(width, height, k, block)).collect()
}

fn time_code(size: usize) -> Option<TimeCode> {
    Some(TimeCode {
        x0: 0,
        y0: 0,
        x1: size,
        y1: size,
    })
}

/// Every model the tests use, built in one python3 run (importing `onnx` takes a second).
struct Fixture {
    runtime: PathBuf,
    /// 48×64, (1.5, −0.75) px per frame.
    shift: PathBuf,
    /// 48×64, (1, 0.5) px per frame, for 128×96 frames.
    shift_small: PathBuf,
    /// Dynamic size, (−2, 1.25) px per frame, inputs 0..1 (stated in the metadata).
    shift_dynamic: PathBuf,
    /// 32×40 NHWC, (1, 0) px per frame, inputs −1..1 (not stated in the metadata).
    shift_nhwc: PathBuf,
    /// 32×64, +3 px in x per frame; backward passes see no motion from x = 30 on.
    shift_inconsistent: PathBuf,
    /// 32×48, no time code.
    shift_fixed: PathBuf,
    /// 80×96 about (47.5, 39.5), 3° per frame.
    rotation: PathBuf,
    /// 40×48 about (23.5, 19.5), −5° per frame.
    rotation_small: PathBuf,
    /// 64×64 about (31.5, 31.5), 6° per frame, blind to frame order.
    rotation_blind: PathBuf,
    /// Contract-breaking models, by variant.
    wrong: Vec<(&'static str, PathBuf)>,
}

const WRONG_VARIANTS: [&str; 4] = [
    "one-input",
    "grey-input",
    "three-channel-flow",
    "half-size-flow",
];

/// The fixture, or `None` (after printing why) when python3/onnx or the runtime is missing.
fn fixture(test: &str) -> Option<&'static Fixture> {
    static FIXTURE: OnceLock<Fixture> = OnceLock::new();
    let runtime = prerequisites(test)?;
    Some(FIXTURE.get_or_init(|| build_fixture(runtime)))
}

fn build_fixture(runtime: PathBuf) -> Fixture {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("onnx_tracker_models");
    std::fs::create_dir_all(&dir).unwrap();
    let timed = |mut spec: ShiftModel| {
        spec.time_code = time_code(4);
        spec
    };
    let mut dynamic = timed(ShiftModel::new(0, 0, -2.0, 1.25));
    dynamic.dynamic = true;
    dynamic.value_range = "0..1";
    let mut nhwc = timed(ShiftModel::new(32, 40, 1.0, 0.0));
    nhwc.layout = "nhwc";
    nhwc.value_range = "-1..1";
    nhwc.range_metadata = false;
    let mut inconsistent = timed(ShiftModel::new(32, 64, 3.0, 0.0));
    inconsistent.inconsistent_backward_from_x = Some(30);
    let rotation = |height, width, centre, degrees_per_frame, time_code| {
        RotationModel {
            height,
            width,
            centre,
            degrees_per_frame,
            time_code,
        }
        .request()
    };
    let mut requests = vec![
        timed(ShiftModel::new(48, 64, 1.5, -0.75)).request("shift.onnx"),
        timed(ShiftModel::new(48, 64, 1.0, 0.5)).request("shift-small.onnx"),
        dynamic.request("shift-dynamic.onnx"),
        nhwc.request("shift-nhwc.onnx"),
        inconsistent.request("shift-inconsistent.onnx"),
        ShiftModel::new(32, 48, 1.0, 0.0).request("shift-fixed.onnx"),
        rotation(80, 96, (47.5, 39.5), 3.0, time_code(4)),
        rotation(40, 48, (23.5, 19.5), -5.0, time_code(4)),
        rotation(64, 64, (31.5, 31.5), 6.0, None),
    ];
    requests.extend(WRONG_VARIANTS.map(|v| wrong_model_request(v, 32, 48)));
    let mut paths = build_models(&dir, &requests).into_iter();
    let mut next = || paths.next().unwrap();
    Fixture {
        runtime,
        shift: next(),
        shift_small: next(),
        shift_dynamic: next(),
        shift_nhwc: next(),
        shift_inconsistent: next(),
        shift_fixed: next(),
        rotation: next(),
        rotation_small: next(),
        rotation_blind: next(),
        wrong: WRONG_VARIANTS.iter().map(|&v| (v, next())).collect(),
    }
}

fn load(config: OnnxFlowConfig) -> OnnxFlowTracker {
    OnnxFlowTracker::load(config).unwrap_or_else(|e| panic!("load failed: {e}"))
}

fn assert_near(got: Option<(f64, f64)>, want: (f64, f64), what: &str) {
    let got = got.unwrap_or_else(|| panic!("{what}: lost, expected {want:?}"));
    assert!(
        (got.0 - want.0).abs() < EXACT_PX && (got.1 - want.1).abs() < EXACT_PX,
        "{what}: at {got:?}, expected {want:?}"
    );
}

fn inside(width: usize, height: usize, (x, y): (f64, f64)) -> bool {
    x >= 0.0 && y >= 0.0 && x <= (width - 1) as f64 && y <= (height - 1) as f64
}

/// Every track follows `step` applied k times from its query, until the exact path first
/// leaves the picture; from there on the track is lost.
fn assert_tracks_follow(
    tracks: &[Track],
    queries: &[(f64, f64)],
    (width, height): (usize, usize),
    exact: impl Fn((f64, f64), usize) -> (f64, f64),
) {
    assert_eq!(tracks.len(), queries.len());
    for (track, &q) in tracks.iter().zip(queries) {
        let mut left = false;
        for (k, got) in track.positions.iter().enumerate() {
            let want = exact(q, k);
            left |= !inside(width, height, want);
            if left {
                assert_eq!(*got, None, "query {q:?} frame {k}: should be lost");
            } else {
                assert_near(*got, want, &format!("query {q:?} frame {k}"));
            }
        }
    }
}

fn rotate(centre: (f64, f64), degrees: f64, p: (f64, f64)) -> (f64, f64) {
    let (s, c) = degrees.to_radians().sin_cos();
    let (x, y) = (p.0 - centre.0, p.1 - centre.1);
    (centre.0 + c * x - s * y, centre.1 + s * x + c * y)
}

fn unavailable_message(result: Result<OnnxFlowTracker, EngineError>) -> String {
    match result {
        Err(e @ EngineError::TrackerUnavailable(_)) => {
            assert_eq!(e.code(), "tracker_unavailable");
            e.to_string()
        }
        Err(other) => panic!("expected tracker_unavailable, got {other:?}"),
        Ok(tracker) => panic!("expected an error, loaded {}", tracker.name()),
    }
}

#[test]
fn constant_shift_moves_tracks_by_exactly_the_shift_until_they_leave() {
    let Some(fx) = fixture("constant_shift") else {
        return;
    };
    let (w, h) = (64, 48);
    let tracker = load(OnnxFlowConfig::new(&fx.runtime, &fx.shift));
    assert!(
        tracker
            .name()
            .starts_with("onnx-flow shift.onnx (48×64, NCHW, 0..255)")
    );

    let queries = [
        (10.0, 30.0),
        (20.25, 40.5),
        (33.0, 20.0),
        (58.0, 25.0),
        (30.0, 2.0),
    ];
    let tracks = tracker.track(&frames(w, h, 6, 6), &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (w, h), |q, k| {
        (q.0 + 1.5 * k as f64, q.1 - 0.75 * k as f64)
    });
    // (58, 25) passes x = 63 between frames 3 and 4; (30, 2) passes y = 0 between 2 and 3.
    assert_eq!(tracks[3].valid_prefix().len(), 4);
    assert_eq!(tracks[4].valid_prefix().len(), 3);
}

#[test]
fn frames_of_mixed_sizes_are_refused() {
    let Some(fx) = fixture("mixed_sizes") else {
        return;
    };
    let tracker = load(OnnxFlowConfig::new(&fx.runtime, &fx.shift));
    let mut clip = frames(64, 48, 3, 6);
    clip[2] = frame(32, 48, 2, 6);
    match tracker.track(&clip, &[(10.0, 10.0)]) {
        Err(e @ EngineError::Tracker(_)) => {
            assert!(e.to_string().contains("frame 2 is 32×48"), "{e}")
        }
        other => panic!("expected a tracker error, got {other:?}"),
    }
    assert_eq!(
        tracker.track(&[], &[(1.0, 1.0)]).unwrap(),
        vec![Track { positions: vec![] }]
    );
}

#[test]
fn a_model_smaller_than_the_frames_gets_resized_frames_and_its_flow_scaled_back() {
    let Some(fx) = fixture("resized_shift") else {
        return;
    };
    // Frames 128×96 into a fixed 64×48 model: 1 model pixel = 2 working pixels.
    let tracker = load(OnnxFlowConfig::new(&fx.runtime, &fx.shift_small));
    let queries = [(40.0, 40.0), (100.5, 70.25)];
    let tracks = tracker.track(&frames(128, 96, 5, 12), &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (128, 96), |q, k| {
        (q.0 + 2.0 * k as f64, q.1 + 1.0 * k as f64)
    });
}

#[test]
fn a_dynamic_size_model_gets_padded_frames_and_its_metadata_value_range() {
    let Some(fx) = fixture("dynamic_shift") else {
        return;
    };
    // The model decodes its time code assuming 0..1 inputs: the tracks are only right if the
    // tracker reads the range from the model metadata.
    let tracker = load(OnnxFlowConfig::new(&fx.runtime, &fx.shift_dynamic));
    assert!(
        tracker.name().contains("dynamic size"),
        "{}",
        tracker.name()
    );
    assert!(tracker.name().contains("0..1"), "{}", tracker.name());
    // 70×45 is padded to 72×48 for the model.
    let queries = [(50.0, 10.0), (5.0, 20.0)];
    let tracks = tracker.track(&frames(70, 45, 5, 6), &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (70, 45), |q, k| {
        (q.0 - 2.0 * k as f64, q.1 + 1.25 * k as f64)
    });
}

#[test]
fn overrides_set_the_value_range_and_the_input_order_and_nhwc_is_read_from_the_shape() {
    let Some(fx) = fixture("overrides") else {
        return;
    };
    let (w, h) = (40, 32);
    let queries = [(10.0, 10.0)];
    let clip = frames(w, h, 4, 6);

    let mut config = OnnxFlowConfig::new(&fx.runtime, &fx.shift_nhwc);
    config.value_range = Some(ValueRange::Signed);
    let tracker = load(config.clone());
    assert!(tracker.name().contains("NHWC, -1..1"), "{}", tracker.name());
    let tracks = tracker.track(&clip, &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (w, h), |q, k| (q.0 + k as f64, q.1));

    // Swapping the inputs reverses time for the model: the points move the other way.
    config.input_names = Some(vec!["frame2".into(), "frame1".into()]);
    let tracks = load(config.clone()).track(&clip, &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (w, h), |q, k| (q.0 - k as f64, q.1));

    config.input_names = Some(vec!["frame1".into(), "image2".into()]);
    let message = unavailable_message(OnnxFlowTracker::load(config));
    assert!(message.contains("no input \"image2\""), "{message}");
}

#[test]
fn a_rotation_field_makes_tracks_follow_circles_exactly() {
    let Some(fx) = fixture("rotation") else {
        return;
    };
    let (w, h) = (96, 80);
    let centre = (47.5, 39.5);
    let tracker = load(OnnxFlowConfig::new(&fx.runtime, &fx.rotation));
    // Radii 5..39 stay inside the 96×80 picture; (90, 60) leaves through the bottom after
    // about 31° and (5, 39.5) through the top after about 68°.
    let queries = [
        (52.5, 39.5),
        (47.5, 20.0),
        (30.0, 50.0),
        (47.5, 0.5),
        (90.0, 60.0),
        (5.0, 39.5),
    ];
    let count = 40;
    let tracks = tracker.track(&frames(w, h, count, 6), &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (w, h), |q, k| {
        rotate(centre, 3.0 * k as f64, q)
    });
    for track in &tracks[..4] {
        assert_eq!(
            track.valid_prefix().len(),
            count,
            "inner points stay tracked"
        );
    }
    assert_eq!(tracks[4].valid_prefix().len(), 11);
    assert_eq!(tracks[5].valid_prefix().len(), 23);
}

#[test]
fn a_rotation_field_stays_exact_through_resizing() {
    let Some(fx) = fixture("rotation_resized") else {
        return;
    };
    // A 48×40 model of a rotation about (23.5, 19.5) is, on 96×80 frames, a rotation about
    // ((23.5 + 0.5)·2 − 0.5, (19.5 + 0.5)·2 − 0.5) = (47.5, 39.5).
    let tracker = load(OnnxFlowConfig::new(&fx.runtime, &fx.rotation_small));
    let queries = [(60.0, 39.5), (40.0, 25.0)];
    let tracks = tracker.track(&frames(96, 80, 20, 12), &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (96, 80), |q, k| {
        rotate((47.5, 39.5), -5.0 * k as f64, q)
    });
}

#[test]
fn a_model_blind_to_frame_order_fails_the_forward_backward_check_unless_it_is_off() {
    let Some(fx) = fixture("order_blind") else {
        return;
    };
    let (w, h) = (64, 64);
    let centre = (31.5, 31.5);
    let model = &fx.rotation_blind;
    // The check compares p + F(p) + F(p + F(p)) with p: about 2·r·sin 6° ≈ 0.2·r px, over
    // 1 px for both points (r = 8.5 and 21.5).
    let queries = [(40.0, 31.5), (31.5, 10.0)];
    let clip = frames(w, h, 10, 0);

    let tracks = load(OnnxFlowConfig::new(&fx.runtime, model))
        .track(&clip, &queries)
        .unwrap();
    for track in &tracks {
        assert_eq!(track.valid_prefix().len(), 1, "lost at the first step");
        assert_eq!(track.positions.len(), clip.len());
    }

    let mut config = OnnxFlowConfig::new(&fx.runtime, model);
    config.fb_threshold_px = f64::INFINITY;
    let tracks = load(config).track(&clip, &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (w, h), |q, k| {
        rotate(centre, 6.0 * k as f64, q)
    });
}

#[test]
fn a_point_is_dropped_at_the_first_step_whose_forward_backward_error_exceeds_the_threshold() {
    let Some(fx) = fixture("fb_threshold") else {
        return;
    };
    let (w, h) = (64, 32);
    // Forward flow is +3 px in x everywhere; backward flow is −3 left of x = 30 and 0 from
    // x = 30 on, so a point landing at x ≥ 30 has a forward–backward error of 3 px.
    let model = &fx.shift_inconsistent;
    let queries = [(20.0, 10.0), (21.0, 20.0)];
    let clip = frames(w, h, 8, 6);

    let tracks = load(OnnxFlowConfig::new(&fx.runtime, model))
        .track(&clip, &queries)
        .unwrap();
    // 20 → 23 → 26 → 29 | 32 dropped; 21 → 24 → 27 | 30 dropped.
    assert_eq!(
        tracks[0].valid_prefix(),
        vec![(20.0, 10.0), (23.0, 10.0), (26.0, 10.0), (29.0, 10.0)]
    );
    assert!(tracks[0].positions[4..].iter().all(Option::is_none));
    assert_eq!(tracks[1].valid_prefix().len(), 3);

    // A threshold above the 3 px error keeps them.
    let mut config = OnnxFlowConfig::new(&fx.runtime, model);
    config.fb_threshold_px = 3.5;
    let tracks = load(config).track(&clip, &queries).unwrap();
    assert_tracks_follow(&tracks, &queries, (w, h), |q, k| {
        (q.0 + 3.0 * k as f64, q.1)
    });
}

#[test]
fn models_of_the_wrong_shape_are_refused_at_load_time() {
    let Some(fx) = fixture("wrong_shape") else {
        return;
    };
    let expectations = [
        ("one-input", "the model has 1 inputs"),
        ("grey-input", "is not an RGB frame"),
        ("three-channel-flow", "no output is a flow field"),
        ("half-size-flow", "no output is a flow field"),
    ];
    for (variant, model) in &fx.wrong {
        let expected = expectations.iter().find(|(v, _)| v == variant).unwrap().1;
        let message = unavailable_message(OnnxFlowTracker::load(OnnxFlowConfig::new(
            &fx.runtime,
            model,
        )));
        assert!(message.contains(expected), "{variant}: {message}");
        assert!(
            message.contains("[1,3,H,W]"),
            "{variant} names the contract: {message}"
        );
    }

    // A size override that contradicts a fixed-size model.
    let mut config = OnnxFlowConfig::new(&fx.runtime, &fx.shift_fixed);
    config.input_size = Some(InputSize::parse("64x48").unwrap());
    let message = unavailable_message(OnnxFlowTracker::load(config));
    assert!(
        message.contains("conflicts with the model's fixed height of 32"),
        "{message}"
    );

    // A file that is not an ONNX model.
    let dir = tempfile::tempdir().unwrap();
    let garbage = dir.path().join("garbage.onnx");
    std::fs::write(&garbage, b"not a model").unwrap();
    let message = unavailable_message(OnnxFlowTracker::load(OnnxFlowConfig::new(
        &fx.runtime,
        &garbage,
    )));
    assert!(message.contains("cannot load flow model"), "{message}");
}

#[test]
fn a_missing_runtime_library_or_model_is_a_clear_error() {
    // No prerequisites needed: these fail before anything is loaded, or against a path that
    // is not a library at all.
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("model.onnx");
    std::fs::write(&model, b"placeholder").unwrap();

    let missing_library = dir.path().join("no-such-libonnxruntime.so");
    let message = unavailable_message(OnnxFlowTracker::load(OnnxFlowConfig::new(
        &missing_library,
        &model,
    )));
    assert!(
        message.contains("ONNX Runtime library not found at"),
        "{message}"
    );
    assert!(message.contains("no-such-libonnxruntime.so"), "{message}");
    assert!(message.contains("scripts/setup-onnx.sh"), "{message}");

    // A file that exists but is no shared library: refused, never a panic.
    let not_a_library = dir.path().join("libfake.so");
    std::fs::write(&not_a_library, b"not an ELF file").unwrap();
    let message = unavailable_message(OnnxFlowTracker::load(OnnxFlowConfig::new(
        &not_a_library,
        &model,
    )));
    assert!(
        message.contains("cannot load ONNX Runtime from") || message.contains("already uses"),
        "{message}"
    );

    let message = unavailable_message(OnnxFlowTracker::load(OnnxFlowConfig::new(
        runtime_library_path(),
        dir.path().join("missing.onnx"),
    )));
    assert!(message.contains("flow model not found at"), "{message}");

    let mut config = OnnxFlowConfig::new(runtime_library_path(), &model);
    config.model = None;
    let message = unavailable_message(OnnxFlowTracker::load(config));
    assert!(message.contains("--flow-model"), "{message}");
}

#[derive(Debug, Parser)]
struct Flags {
    #[command(flatten)]
    tracker: TrackerChoice,
}

#[test]
fn command_line_flags_select_and_configure_the_tracker() {
    let flags = Flags::try_parse_from(["test"]).unwrap();
    assert_eq!(flags.tracker.kind, TrackerKind::Builtin);
    let tracker = build_tracker(&flags.tracker).unwrap();
    assert_eq!(tracker.name(), "lucas-kanade");

    let flags = Flags::try_parse_from([
        "test",
        "--tracker",
        "onnx",
        "--flow-model",
        "raft.onnx",
        "--onnx-runtime",
        "/opt/ort/libonnxruntime.so",
        "--flow-inputs",
        "0,1",
        "--flow-output",
        "flow",
        "--flow-input-size",
        "360x480",
        "--flow-layout",
        "nchw",
        "--flow-value-range",
        "-1..1",
        "--flow-fb-threshold",
        "off",
        "--onnx-threads",
        "2",
    ])
    .unwrap();
    let onnx = &flags.tracker.onnx;
    assert_eq!(flags.tracker.kind, TrackerKind::Onnx);
    assert_eq!(onnx.model.as_deref(), Some(Path::new("raft.onnx")));
    assert_eq!(
        onnx.runtime_library,
        Path::new("/opt/ort/libonnxruntime.so")
    );
    assert_eq!(
        onnx.input_names,
        Some(vec!["0".to_string(), "1".to_string()])
    );
    assert_eq!(onnx.output_name.as_deref(), Some("flow"));
    assert_eq!(
        onnx.input_size.map(|s| (s.height, s.width)),
        Some((360, 480))
    );
    assert_eq!(onnx.value_range, Some(ValueRange::Signed));
    assert_eq!(onnx.fb_threshold_px, f64::INFINITY);
    assert_eq!(onnx.threads, Some(2));
    // The model does not exist here: building the tracker reports it.
    let error = match build_tracker(&flags.tracker) {
        Err(e) => e,
        Ok(t) => panic!("built {}", t.name()),
    };
    assert_eq!(error.code(), "tracker_unavailable");
    assert!(error.to_string().contains("raft.onnx"), "{error}");

    assert!(Flags::try_parse_from(["test", "--flow-fb-threshold", "-2"]).is_err());
    assert!(Flags::try_parse_from(["test", "--flow-input-size", "360"]).is_err());
    assert!(Flags::try_parse_from(["test", "--tracker", "raft"]).is_err());
}

/// A frame of smooth random-looking texture, drifting by `k` pixels, for timing.
fn bench_frame(width: usize, height: usize, k: usize) -> Frame {
    let texture = |x: usize, y: usize| {
        let (x, y) = ((x + k) as f32, y as f32);
        128.0 + 60.0 * (x * 0.21).sin() * (y * 0.17).cos() + 30.0 * ((x + y) * 0.05).sin()
    };
    Frame {
        t_s: k as f64 / 30.0,
        gray: Plane::from_fn(width, height, texture),
        colour: Colour::Opponent([Plane::new(width, height), Plane::new(width, height)]),
    }
}

#[test]
#[ignore = "benchmark: cargo test --release --test onnx_tracker -- --ignored --nocapture benchmark"]
fn benchmark_time_per_frame_pair_on_a_convolutional_model() {
    let Some(runtime) = prerequisites("benchmark") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (h, w) = (256, 320);
    let model = write_conv_model(dir.path(), h, w);
    let pairs = 20;
    let clip: Vec<Frame> = (0..=pairs).map(|k| bench_frame(w, h, k)).collect();
    let queries: Vec<(f64, f64)> = (0..100)
        .map(|i| (20.0 + (i % 10) as f64 * 28.0, 20.0 + (i / 10) as f64 * 22.0))
        .collect();
    // The random network's flow is meaningless, so a real threshold would drop every point
    // at the first step and the rest would be skipped: time the check with one that keeps
    // the points, so that every pair costs its two inferences.
    for (label, threshold) in [
        ("forward and backward inference", 1e9),
        ("forward only (check off)", f64::INFINITY),
    ] {
        let mut config = OnnxFlowConfig::new(&runtime, &model);
        config.fb_threshold_px = threshold;
        let tracker = load(config);
        tracker.track(&clip[..2], &queries).unwrap(); // warm-up
        let started = Instant::now();
        let tracks = tracker.track(&clip, &queries).unwrap();
        let elapsed = started.elapsed().as_secs_f64();
        let full = tracks
            .iter()
            .filter(|t| t.valid_prefix().len() == clip.len())
            .count();
        assert!(
            full > 0,
            "some points must survive for the timing to mean anything"
        );
        println!(
            "onnx tracker, {} at {h}×{w}, {label}: {:.1} ms per frame pair ({pairs} pairs, {} queries, {full} tracked throughout)",
            tracker.name(),
            elapsed * 1000.0 / pairs as f64,
            queries.len()
        );
    }

    let builtin = LucasKanade::default();
    builtin.track(&clip[..2], &queries).unwrap(); // warm-up
    let started = Instant::now();
    let tracks = builtin.track(&clip, &queries).unwrap();
    let elapsed = started.elapsed().as_secs_f64();
    assert_eq!(tracks.len(), queries.len());
    println!(
        "built-in tracker, {} at {h}×{w}: {:.1} ms per frame pair ({pairs} pairs, {} queries)",
        builtin.name(),
        elapsed * 1000.0 / pairs as f64,
        queries.len()
    );
}

//! The ONNX flow tracker through the whole pipeline and the service: a synthetic clip of a
//! disc turning at a known speed, measured with a flow model whose output is the same rotation
//! about the same centre, must give that speed; the job's diagnostics name the tracker; and
//! `spinrate serve` with an unusable tracker setup refuses to start.
//!
//! Needs python3 with the `onnx` package and the ONNX Runtime library (scripts/setup-onnx.sh)
//! for the model tests; without them they print why they are skipped, and under CI they fail.

#[path = "support/flow_models.rs"]
mod flow_models;
mod service_support;

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use flow_models::{RotationModel, prerequisites, write_rotation_model};
use service_support::{TestServer, submit, wait_finished};
use spinrate::cli::estimate::measure_offline;
use spinrate::engine::onnx_flow::{OnnxFlowConfig, OnnxFlowTracker};
use spinrate::engine::pipeline::WORKING_SIDE;
use spinrate::engine::{Engine, MeasureOptions, Measurement, Method};
use spinrate::service::Components;
use spinrate::synth::{SynthSpec, write_clip};

/// Clip and model side: the engine's working side, so the working picture is the clip itself
/// and the model sees it without resampling.
const SIDE: usize = WORKING_SIDE;
const FPS: f64 = 30.0;
const FRAMES: usize = 45;
const DEGREES_PER_FRAME: f64 = 3.0;
/// The speed the model's flow means: ° per frame · frames per s · 60 s / 360°.
const MODEL_RPM: f64 = DEGREES_PER_FRAME * FPS / 6.0;
/// Every tracker name of the ONNX tracker starts with this.
const ONNX_TRACKER_PREFIX: &str = "onnx-flow ";

/// A clip of a disc turning clockwise at [`MODEL_RPM`] about the picture centre.
fn clip_spec() -> SynthSpec {
    SynthSpec {
        width: SIDE as u32,
        height: SIDE as u32,
        fps: FPS,
        frames: FRAMES,
        rpm: MODEL_RPM,
        ..SynthSpec::default()
    }
}

/// The clip, and a model whose flow turns every point about the clip's disc centre by
/// [`DEGREES_PER_FRAME`] per frame step. The model is the working size, so its centre is the
/// working-pixel centre: (c_model + 0.5)·scale − 0.5 with scale 1.
fn clip_and_model(dir: &Path) -> (PathBuf, PathBuf) {
    let spec = clip_spec();
    let clip = dir.join("rotating-disc.mp4");
    write_clip(&spec, &clip).expect("synthetic clip is written");
    let model = write_rotation_model(
        dir,
        &RotationModel {
            height: SIDE,
            width: SIDE,
            centre: spec.centre_px(),
            degrees_per_frame: DEGREES_PER_FRAME,
            time_code: None,
        },
    );
    (clip, model)
}

/// The tracker for a model that ignores its inputs: its flow is the same forwards and
/// backwards, so the forward–backward check would drop every point.
fn onnx_tracker(runtime: &Path, model: &Path) -> OnnxFlowTracker {
    let mut config = OnnxFlowConfig::new(runtime, model);
    config.fb_threshold_px = f64::INFINITY;
    OnnxFlowTracker::load(config).expect("the rotation model loads")
}

fn measure(engine: &Engine, clip: &Path, options: &MeasureOptions) -> Measurement {
    measure_offline(engine, clip, options).expect("the clip is measurable")
}

#[test]
fn a_rotation_field_model_gives_its_rpm_through_the_whole_pipeline() {
    let Some(runtime) =
        prerequisites("a_rotation_field_model_gives_its_rpm_through_the_whole_pipeline")
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (clip, model) = clip_and_model(dir.path());
    let engine = Engine::new(Box::new(onnx_tracker(&runtime, &model)));
    let options = MeasureOptions {
        method: Method::Tracks,
        ..MeasureOptions::default()
    };
    let m = measure(&engine, &clip, &options);

    let d = &m.diagnostics;
    // The model's centre is in working pixels only if the working picture is the clip.
    assert!(
        (d.working_scale - 1.0).abs() < 1e-12,
        "working scale {}",
        d.working_scale
    );
    assert!(
        d.tracker.starts_with(ONNX_TRACKER_PREFIX) && d.tracker.contains(&format!("{SIDE}×{SIDE}")),
        "tracker {:?}",
        d.tracker
    );
    assert_eq!(d.tracker, engine.tracker_name());
    assert!(
        m.timings_ms.get("track").is_some_and(|&ms| ms > 0.0),
        "timings {:?}",
        m.timings_ms
    );
    assert!(
        d.tracks_kept >= 8,
        "{} of {} tracks kept",
        d.tracks_kept,
        d.tracks_total
    );
    let rpm = m
        .rpm
        .unwrap_or_else(|| panic!("no speed measured: {:?}", m.flags));
    let relative_error = (rpm.abs() - MODEL_RPM).abs() / MODEL_RPM;
    assert!(
        relative_error < 1e-3,
        "measured {rpm} rpm, the model turns {MODEL_RPM} rpm (error {:.4} %)",
        100.0 * relative_error
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_service_job_diagnostics_name_the_onnx_tracker() {
    let Some(runtime) = prerequisites("the_service_job_diagnostics_name_the_onnx_tracker") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let (clip, model) = {
        let dir = dir.path().to_owned();
        tokio::task::spawn_blocking(move || clip_and_model(&dir))
            .await
            .unwrap()
    };
    let tracker = onnx_tracker(&runtime, &model);
    let server = TestServer::start(
        |c| c.workers = 1,
        Components::standard_with_tracker(Box::new(tracker)),
    )
    .await;
    let id = submit(&server.client, &server.base, &clip).await;
    let job = wait_finished(&server.client, &server.base, &id, Duration::from_secs(120)).await;
    assert_eq!(job["status"], "succeeded", "{job}");

    let response = server
        .client
        .get(server.url(&format!("/v1/jobs/{id}/diagnostics")))
        .send()
        .await
        .unwrap();
    assert_eq!(response.status(), 200);
    let document: serde_json::Value = response.json().await.unwrap();
    let tracker = document["diagnostics"]["tracker"]
        .as_str()
        .unwrap_or_default();
    assert!(
        tracker.starts_with(ONNX_TRACKER_PREFIX) && tracker.contains(".onnx"),
        "tracker {tracker:?} in {document}"
    );
    let track_ms = document["timings_ms"]["track"].as_f64();
    assert!(
        track_ms.is_some_and(|ms| ms > 0.0),
        "{}",
        document["timings_ms"]
    );
    server.shutdown().await;
}

/// Runs `spinrate serve ARGS` with a fresh data directory and no `SPINRATE_*` settings from
/// the environment; fails the test if it is still running after `limit` (it started serving).
fn serve(args: &[&str], data_dir: &Path, limit: Duration) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_spinrate"));
    command
        .arg("serve")
        .args(["--no-auth", "--listen", "127.0.0.1:0", "--data-dir"])
        .arg(data_dir)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for (name, _) in std::env::vars_os() {
        if name.to_string_lossy().starts_with("SPINRATE_") {
            command.env_remove(name);
        }
    }
    let mut child = command.spawn().expect("spinrate runs");
    let started = Instant::now();
    while child.try_wait().expect("child status").is_none() {
        if started.elapsed() > limit {
            child.kill().expect("kill the service");
            let output = child.wait_with_output().unwrap();
            panic!(
                "spinrate serve {args:?} started instead of failing: {}",
                String::from_utf8_lossy(&output.stdout)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("output")
}

/// Checks that start-up failed cleanly and returns the error line.
fn refused_start(output: &Output, data_dir: &Path) -> String {
    let stdout = String::from_utf8_lossy(&output.stdout);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert_eq!(output.status.code(), Some(2), "stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "stderr: {stderr}");
    assert!(!stdout.contains("listening on"), "stdout: {stdout}");
    // Refused before anything was opened or bound.
    assert!(!data_dir.exists(), "the data directory was created");
    let errors: Vec<&str> = stderr
        .lines()
        .filter(|l| l.starts_with("spinrate serve: "))
        .collect();
    assert_eq!(errors.len(), 1, "stderr: {stderr}");
    errors[0].to_owned()
}

#[test]
fn serve_refuses_to_start_without_its_flow_model_or_runtime() {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = dir.path().join("data");
    let limit = Duration::from_secs(30);

    let output = serve(
        &["--tracker", "onnx", "--flow-model", "/nonexistent.onnx"],
        &data_dir,
        limit,
    );
    let error = refused_start(&output, &data_dir);
    assert!(
        error.contains("tracker_unavailable")
            && error.contains("flow model not found at /nonexistent.onnx"),
        "{error}"
    );

    // The model exists (its contents are not read before the library loads); the library does not.
    let model = dir.path().join("model.onnx");
    std::fs::write(&model, b"not read").unwrap();
    let output = serve(
        &[
            "--tracker",
            "onnx",
            "--flow-model",
            model.to_str().unwrap(),
            "--onnx-runtime",
            "/nonexistent/libonnxruntime.so",
        ],
        &data_dir,
        limit,
    );
    let error = refused_start(&output, &data_dir);
    assert!(
        error.contains("tracker_unavailable")
            && error.contains("ONNX Runtime library not found at /nonexistent/libonnxruntime.so"),
        "{error}"
    );
}

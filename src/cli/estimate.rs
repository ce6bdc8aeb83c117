//! `spinrate estimate CLIP`: measure one clip without a server.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use crate::engine::onnx_flow::{TrackerChoice, build_tracker};
use crate::engine::{
    DecidedBy, Engine, JobControl, MeasureOptions, Measurement, Method, Roi, RpmRange, Status,
    TimeWindow,
};

#[derive(Debug, clap::Args)]
pub struct EstimateArgs {
    /// The video file.
    pub clip: PathBuf,
    /// Print the whole result as one JSON object on stdout.
    #[arg(long)]
    pub json: bool,
    /// Measure only START:END seconds from the start of the clip.
    #[arg(long, value_parser = TimeWindow::parse)]
    pub window: Option<TimeWindow>,
    /// tracks (the thesis's pipeline), polar (image correlation) or fused (default).
    #[arg(long, default_value = "fused", value_parser = Method::parse)]
    pub method: Method,
    /// Expected speed range LO:HI in RPM; narrows ambiguous answers.
    #[arg(long, value_parser = RpmRange::parse)]
    pub expected_rpm: Option<RpmRange>,
    /// Number of identical arms or blades (k-fold symmetry).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=64))]
    pub blade_count: Option<u32>,
    /// Region of interest X,Y,W,H in displayed pixels.
    #[arg(long, value_parser = Roi::parse)]
    pub roi: Option<Roi>,
    /// Frame rate to assume when the clip's timestamps are missing or broken.
    #[arg(long)]
    pub fps_hint: Option<f64>,
    /// Shutter open time per frame, milliseconds, as the camera reported it: its motion blur
    /// tells the true speed past the sampling limit.
    #[arg(long)]
    pub exposure_ms: Option<f64>,
    #[command(flatten)]
    pub tracker: TrackerChoice,
    /// Also write the diagnostic pictures (overlay.png, plot.png) into this directory.
    #[arg(long, value_name = "DIR")]
    pub diagnostics: Option<PathBuf>,
}

impl EstimateArgs {
    pub fn options(&self) -> Result<MeasureOptions, String> {
        if let Some(fps) = self.fps_hint
            && !(fps.is_finite() && fps > 0.0 && fps <= 10_000.0)
        {
            return Err(format!(
                "--fps-hint {fps} must be a frame rate in (0, 10000]"
            ));
        }
        if let Some(ms) = self.exposure_ms
            && !(ms.is_finite() && ms > 0.0 && ms <= 60_000.0)
        {
            return Err(format!("--exposure-ms {ms} must lie in (0, 60000]"));
        }
        Ok(MeasureOptions {
            window: self.window,
            method: self.method,
            expected_rpm: self.expected_rpm,
            blade_count: self.blade_count,
            roi: self.roi,
            fps_hint: self.fps_hint,
            exposure_s: self.exposure_ms.map(|ms| ms * 1e-3),
            ..MeasureOptions::default()
        })
    }
}

/// Measures one clip from the command line: no progress to report, nothing cancels it.
pub fn measure_offline(
    engine: &Engine,
    clip: &std::path::Path,
    options: &MeasureOptions,
) -> Result<Measurement, crate::engine::EngineError> {
    let cancel = AtomicBool::new(false);
    let control = JobControl {
        progress: &|_| {},
        cancel: &cancel,
    };
    engine.measure(clip, options, &control)
}

/// Writes to stdout, reporting a closed pipe as an error rather than panicking as `print!`
/// does.
fn write_stdout(text: &str) -> std::io::Result<()> {
    use std::io::Write;
    let mut stdout = std::io::stdout().lock();
    stdout.write_all(text.as_bytes())?;
    stdout.flush()
}

/// The built-in engine (classical tracker).
pub fn builtin_engine() -> Engine {
    Engine::new(Box::new(crate::engine::track::LucasKanade::default()))
}

/// The built-in engine and the options `eval` and `bench` measure with: a window and a method,
/// everything else the default.
pub fn builtin_setup(window: Option<TimeWindow>, method: Method) -> (Engine, MeasureOptions) {
    let options = MeasureOptions {
        window,
        method,
        ..MeasureOptions::default()
    };
    (builtin_engine(), options)
}

pub fn run(args: EstimateArgs) -> i32 {
    let options = match args.options() {
        Ok(options) => options,
        Err(message) => {
            eprintln!("error: invalid_options: {message}");
            return 2;
        }
    };
    let engine = match build_tracker(&args.tracker) {
        Ok(tracker) => Engine::new(tracker),
        Err(error) => {
            eprintln!("error: {}: {error}", error.code());
            return 2;
        }
    };
    match measure_offline(&engine, &args.clip, &options) {
        Ok(measurement) => {
            let text = if args.json {
                let json = serde_json::to_string(&measurement).expect("measurements serialise");
                format!("{json}\n")
            } else {
                human_summary(&measurement)
            };
            if let Err(error) = write_stdout(&text) {
                // A reader that stopped early (`| head`) wanted no more: not a failure.
                if error.kind() == std::io::ErrorKind::BrokenPipe {
                    return 0;
                }
                eprintln!("error: io: cannot write the result: {error}");
                return 2;
            }
            if let Some(dir) = &args.diagnostics
                && !crate::render::write_for_cli(&args.clip, &options.limits, &measurement, dir)
            {
                return 1;
            }
            if measurement.status == Status::Failed {
                1
            } else {
                0
            }
        }
        Err(error) => {
            eprintln!("error: {}: {}: {error}", error.code(), args.clip.display());
            if error.is_bad_input() { 2 } else { 1 }
        }
    }
}

/// A few lines a person reads in a terminal.
pub fn human_summary(m: &Measurement) -> String {
    let mut out = String::new();
    match (m.rpm, m.rpm_uncertainty) {
        (Some(rpm), Some(u)) => out.push_str(&format!("{rpm:.2} ± {u:.2} RPM ({:?})\n", m.status)),
        (Some(rpm), None) => out.push_str(&format!("{rpm:.2} RPM ({:?})\n", m.status)),
        _ => out.push_str("no measurement (failed)\n"),
    }
    if m.status == Status::Ambiguous {
        let list: Vec<String> = m
            .candidates
            .iter()
            .map(|c| format!("{:.1}", c.rpm))
            .collect();
        out.push_str(&format!("candidates: {} RPM\n", list.join(", ")));
    }
    if let Some(by) = m.decided_by {
        let why = match by {
            DecidedBy::Frames => "the frames alone",
            DecidedBy::ExpectedRpm => "the expected speed range",
            DecidedBy::BladeCount => "the blade count",
            DecidedBy::MotionBlur => "the motion blur and the exposure time",
        };
        out.push_str(&format!("decided by {why}\n"));
    }
    for method in &m.methods {
        match method.rpm {
            Some(rpm) => out.push_str(&format!("  {:<16} {rpm:.2} RPM\n", method.method)),
            None => out.push_str(&format!(
                "  {:<16} —  {}\n",
                method.method,
                method.note.as_deref().unwrap_or("")
            )),
        }
    }
    if let Some(change) = m.rpm_change_per_s {
        out.push_str(&format!("speed change: {change:+.2} RPM/s\n"));
    }
    if !m.flags.is_empty() {
        let flags: Vec<&str> = m.flags.iter().map(|f| f.code()).collect();
        out.push_str(&format!("flags: {}\n", flags.join(", ")));
    }
    out.push_str(&format!(
        "clip: {}×{}, {} frames, {:.2} fps measured, {:.2} s; total {:.0} ms\n",
        m.clip.width,
        m.clip.height,
        m.clip.frame_count,
        m.clip.measured_fps,
        m.clip.duration_s,
        m.timings_ms.get("total").copied().unwrap_or(0.0)
    ));
    out
}

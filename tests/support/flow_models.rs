//! Test support for the ONNX flow tracker: finds the ONNX Runtime library and writes small
//! flow models with known output through `make_flow_models.py` (python3 + the `onnx` package,
//! both installed by `scripts/setup-onnx.sh`).
//!
//! Use it from a test file with `#[path = "support/flow_models.rs"] mod flow_models;`.
//!
//! Flow models that ignore their inputs cannot tell t → t+1 from t+1 → t, so the tracker's
//! forward–backward check drops every point. Give such models a [`TimeCode`] and paint the
//! frames with [`time_code_level`] (any block at least a few pixels larger than the rectangle
//! the model reads, so that resampling leaves it intact), or turn the check off
//! (`fb_threshold_px = f64::INFINITY`, `--flow-fb-threshold off`).
#![allow(dead_code)] // each test binary uses its own part of this module

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::OnceLock;

/// The builder script next to this file.
pub fn builder_script() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/support/make_flow_models.py")
}

/// The ONNX Runtime library the tests load: `SPINRATE_ONNX_RUNTIME` if set, else the one
/// `scripts/setup-onnx.sh` installs.
pub fn runtime_library_path() -> PathBuf {
    match std::env::var_os("SPINRATE_ONNX_RUNTIME") {
        Some(path) if !path.is_empty() => PathBuf::from(path),
        _ => Path::new(env!("CARGO_MANIFEST_DIR")).join(".tools/onnxruntime/libonnxruntime.so"),
    }
}

/// Whether python3 can build models (checked once: finding packages is quick, importing
/// `onnx` is not).
fn python_has_onnx() -> Result<(), String> {
    static CHECK: OnceLock<Result<(), String>> = OnceLock::new();
    CHECK
        .get_or_init(|| {
            let script = "import importlib.util as u, sys; \
                          sys.exit(0 if u.find_spec('onnx') and u.find_spec('numpy') else 1)";
            match Command::new("python3").args(["-c", script]).status() {
                Ok(status) if status.success() => Ok(()),
                Ok(_) => Err("python3 has no `onnx` package".into()),
                Err(e) => Err(format!("python3 cannot be run: {e}")),
            }
        })
        .clone()
}

/// The runtime library if it and the model builder are installed. Otherwise prints why the
/// test is skipped and returns `None`; under CI (`CI` set), where `scripts/setup.sh` installs
/// both, it fails the test instead.
pub fn prerequisites(test: &str) -> Option<PathBuf> {
    let library = runtime_library_path();
    let missing = if !library.is_file() {
        Some(format!("no ONNX Runtime library at {}", library.display()))
    } else {
        python_has_onnx().err()
    };
    let Some(reason) = missing else {
        return Some(library);
    };
    let in_ci = std::env::var("CI").is_ok_and(|v| !v.is_empty() && v != "false");
    if in_ci {
        panic!("{test}: {reason}; scripts/setup-onnx.sh installs it");
    }
    eprintln!("SKIPPED {test}: {reason} (run scripts/setup-onnx.sh)");
    None
}

/// One model for the builder script: `make_flow_models.py KIND --out DIR/FILE ARGS…`.
#[derive(Debug, Clone)]
pub struct ModelRequest {
    pub file: String,
    pub kind: &'static str,
    pub args: Vec<String>,
}

/// Builds all `requests` into `dir` with one python3 run (importing `onnx` alone takes about
/// a second) and returns their paths, in order.
pub fn build_models(dir: &Path, requests: &[ModelRequest]) -> Vec<PathBuf> {
    let paths: Vec<PathBuf> = requests.iter().map(|r| dir.join(&r.file)).collect();
    let mut batch = String::new();
    for (request, path) in requests.iter().zip(&paths) {
        let mut line = vec![
            request.kind.to_string(),
            "--out".into(),
            path.to_string_lossy().into_owned(),
        ];
        line.extend(request.args.iter().cloned());
        batch.push_str(&serde_json::to_string(&line).expect("strings serialise"));
        batch.push('\n');
    }
    let mut child = Command::new("python3")
        .arg(builder_script())
        .arg("--batch")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs");
    child
        .stdin
        .take()
        .expect("piped stdin")
        .write_all(batch.as_bytes())
        .expect("the builder reads its requests");
    let output = child.wait_with_output().expect("the builder finishes");
    assert!(
        output.status.success(),
        "building flow models failed: {}",
        String::from_utf8_lossy(&output.stderr)
    );
    paths
}

fn build_one(dir: &Path, request: ModelRequest) -> PathBuf {
    build_models(dir, &[request]).remove(0)
}

/// Grey levels (0..255) of the time code in frames k ≡ 0, 1, 2 (mod 3); must match
/// `TIME_CODE_LEVELS` in make_flow_models.py.
pub const TIME_CODE_LEVELS: [f32; 3] = [48.0, 128.0, 208.0];

/// The time-code grey level of frame `k`.
pub fn time_code_level(k: usize) -> f32 {
    TIME_CODE_LEVELS[k % 3]
}

/// The rectangle (model-input pixels, end exclusive) a model reads the time code from.
#[derive(Debug, Clone, Copy)]
pub struct TimeCode {
    pub x0: usize,
    pub y0: usize,
    pub x1: usize,
    pub y1: usize,
}

impl TimeCode {
    fn arg(&self) -> Vec<String> {
        vec![
            "--time-code".into(),
            format!("{},{},{},{}", self.x0, self.y0, self.x1, self.y1),
        ]
    }
}

/// A model whose flow is a rotation about `centre` by `degrees_per_frame` per frame step,
/// from a fixed coordinate grid: flow(p) = R·(p − c) + c − p, in model-input pixels of a
/// `height`×`width` input. Positive angles turn +x towards +y (clockwise on screen).
#[derive(Debug, Clone, Copy)]
pub struct RotationModel {
    pub height: usize,
    pub width: usize,
    pub centre: (f64, f64),
    pub degrees_per_frame: f64,
    /// `None`: the inputs are ignored except for their shape (the flow is the same both ways).
    pub time_code: Option<TimeCode>,
}

impl RotationModel {
    pub fn request(&self) -> ModelRequest {
        let mut args = vec![
            "--height".into(),
            self.height.to_string(),
            "--width".into(),
            self.width.to_string(),
            "--cx".into(),
            self.centre.0.to_string(),
            "--cy".into(),
            self.centre.1.to_string(),
            "--degrees-per-frame".into(),
            self.degrees_per_frame.to_string(),
        ];
        if let Some(code) = &self.time_code {
            args.extend(code.arg());
        }
        let file = format!(
            "rotation-{}x{}-c{}_{}-{}deg{}.onnx",
            self.height,
            self.width,
            self.centre.0,
            self.centre.1,
            self.degrees_per_frame,
            if self.time_code.is_some() {
                "-timed"
            } else {
                ""
            }
        );
        ModelRequest {
            file,
            kind: "rotation",
            args,
        }
    }
}

/// Writes a [`RotationModel`] into `dir` and returns its path.
pub fn write_rotation_model(dir: &Path, spec: &RotationModel) -> PathBuf {
    build_one(dir, spec.request())
}

/// A model whose flow is `(dx, dy)` model pixels per frame step everywhere.
#[derive(Debug, Clone)]
pub struct ShiftModel {
    pub height: usize,
    pub width: usize,
    pub dx: f64,
    pub dy: f64,
    pub time_code: Option<TimeCode>,
    /// Symbolic height and width (`height`/`width` then only size the time code's use).
    pub dynamic: bool,
    /// `"nchw"` or `"nhwc"`.
    pub layout: &'static str,
    /// `"0..1"`, `"0..255"` or `"-1..1"`.
    pub value_range: &'static str,
    /// Record the value range in the model metadata.
    pub range_metadata: bool,
    /// Backward passes see no motion from this x on (a known forward–backward inconsistency).
    pub inconsistent_backward_from_x: Option<usize>,
}

impl ShiftModel {
    pub fn new(height: usize, width: usize, dx: f64, dy: f64) -> Self {
        Self {
            height,
            width,
            dx,
            dy,
            time_code: None,
            dynamic: false,
            layout: "nchw",
            value_range: "0..255",
            range_metadata: true,
            inconsistent_backward_from_x: None,
        }
    }

    pub fn request(&self, file: &str) -> ModelRequest {
        let mut args = vec![
            "--height".into(),
            self.height.to_string(),
            "--width".into(),
            self.width.to_string(),
            "--dx".into(),
            self.dx.to_string(),
            "--dy".into(),
            self.dy.to_string(),
            "--layout".into(),
            self.layout.into(),
            format!("--value-range={}", self.value_range),
        ];
        if let Some(code) = &self.time_code {
            args.extend(code.arg());
        }
        if self.dynamic {
            args.push("--dynamic".into());
        }
        if !self.range_metadata {
            args.push("--no-range-metadata".into());
        }
        if let Some(x) = self.inconsistent_backward_from_x {
            args.extend(["--inconsistent-backward-from-x".into(), x.to_string()]);
        }
        ModelRequest {
            file: file.into(),
            kind: "shift",
            args,
        }
    }
}

/// One of the contract-breaking models: `one-input`, `grey-input`, `three-channel-flow`,
/// `half-size-flow`.
pub fn wrong_model_request(variant: &str, height: usize, width: usize) -> ModelRequest {
    ModelRequest {
        file: format!("wrong-{variant}.onnx"),
        kind: "wrong",
        args: vec![
            "--variant".into(),
            variant.into(),
            "--height".into(),
            height.to_string(),
            "--width".into(),
            width.to_string(),
        ],
    }
}

/// Writes the small random convolutional network used for timing.
pub fn write_conv_model(dir: &Path, height: usize, width: usize) -> PathBuf {
    build_one(
        dir,
        ModelRequest {
            file: format!("conv-{height}x{width}.onnx"),
            kind: "conv",
            args: vec![
                "--height".into(),
                height.to_string(),
                "--width".into(),
                width.to_string(),
            ],
        },
    )
}

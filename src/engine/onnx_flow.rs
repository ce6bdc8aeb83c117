//! Learned optical flow as a point tracker: a RAFT-style ONNX model run with ONNX Runtime.
//!
//! The model takes two RGB frames and returns the dense flow from the first to the second.
//! Its contract is read from the model where it can be: the two frame inputs and the flow
//! output by shape (`[1,3,H,W]` in, `[1,2,H,W]` out, or the NHWC equivalents), whether the
//! size is fixed or dynamic, and the input value range from the model metadata key
//! `spinrate.value_range` (`0..1`, `0..255` or `-1..1`). Anything else comes from
//! [`OnnxFlowConfig`]; without either the value range is 0..255, as RAFT exports expect.
//!
//! Frames are resized to a fixed model size (the flow is scaled back per axis) or, for a
//! dynamic size, padded by edge replication up to a multiple of 8, as RAFT needs. Points are
//! chained frame to frame by sampling the flow bilinearly at each point; like the built-in
//! tracker, a point is dropped at the first step whose forward–backward error (the model run
//! again from frame t+1 back to t) exceeds [`OnnxFlowConfig::fb_threshold_px`], and a point
//! that leaves the picture is lost.
//!
//! The ONNX Runtime shared library is loaded at run time from a configured path (the crate is
//! built with `ort`'s `load-dynamic`), once per process.

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use ndarray::Array4;
use ort::environment::Environment;
use ort::session::Session;
use ort::value::{Outlet, TensorElementType, TensorRef, ValueType};

use super::error::EngineError;
use super::image::Frame;
use super::track::{LucasKanade, Track, Tracker};

/// Where `scripts/setup-onnx.sh` installs the runtime library (relative to the repository).
pub const DEFAULT_RUNTIME_LIBRARY: &str = ".tools/onnxruntime/libonnxruntime.so";
/// Forward–backward error, in working pixels, above which a point is dropped.
pub const DEFAULT_FB_THRESHOLD_PX: f64 = 1.0;
/// Model metadata key that states the input value range.
pub const VALUE_RANGE_METADATA_KEY: &str = "spinrate.value_range";
/// A dynamic-size model gets frames padded up to a multiple of this (RAFT's 1/8 feature grid).
const DYNAMIC_SIZE_MULTIPLE: usize = 8;

/// Which point tracker a measurement runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum TrackerKind {
    /// The built-in pyramidal Lucas–Kanade tracker.
    Builtin,
    /// A learned optical-flow model in ONNX format (needs `--flow-model`).
    Onnx,
}

/// Tracker selection for the command line and the service; flatten it into their flags.
#[derive(Debug, Clone, clap::Args)]
pub struct TrackerChoice {
    /// Point tracker: the built-in Lucas–Kanade tracker or a learned flow model.
    #[arg(long = "tracker", value_enum, env = "SPINRATE_TRACKER", default_value_t = TrackerKind::Builtin)]
    pub kind: TrackerKind,
    #[command(flatten)]
    pub onnx: OnnxFlowConfig,
}

/// Builds the tracker a [`TrackerChoice`] names, so the CLI and the service set up trackers
/// the same way.
pub fn build_tracker(choice: &TrackerChoice) -> Result<Box<dyn Tracker>, EngineError> {
    match choice.kind {
        TrackerKind::Builtin => {
            if let Some(model) = &choice.onnx.model {
                tracing::warn!(
                    model = %model.display(),
                    "a flow model is configured but the built-in tracker was chosen; the model is not used"
                );
            }
            Ok(Box::new(LucasKanade::default()))
        }
        TrackerKind::Onnx => Ok(Box::new(OnnxFlowTracker::load(choice.onnx.clone())?)),
    }
}

/// How to run an ONNX flow model. Every override is optional: the model's own contract is
/// used where it states one.
#[derive(Debug, Clone, clap::Args)]
pub struct OnnxFlowConfig {
    /// ONNX Runtime shared library (1.31 or newer), loaded at start-up.
    #[arg(
        long = "onnx-runtime",
        env = "SPINRATE_ONNX_RUNTIME",
        value_name = "PATH",
        default_value = DEFAULT_RUNTIME_LIBRARY
    )]
    pub runtime_library: PathBuf,
    /// The flow model (.onnx): two RGB frames in, a 2-channel flow field out.
    #[arg(long = "flow-model", env = "SPINRATE_FLOW_MODEL", value_name = "PATH")]
    pub model: Option<PathBuf>,
    /// Names of the model's first- and second-frame inputs [default: the model's two inputs, in order].
    #[arg(
        long = "flow-inputs",
        env = "SPINRATE_FLOW_INPUTS",
        value_name = "FIRST,SECOND",
        value_delimiter = ','
    )]
    pub input_names: Option<Vec<String>>,
    /// Name of the flow output [default: the last full-size 2-channel output].
    #[arg(
        long = "flow-output",
        env = "SPINRATE_FLOW_OUTPUT",
        value_name = "NAME"
    )]
    pub output_name: Option<String>,
    /// Input size for a model whose size is dynamic [default: the frame size padded to a multiple of 8].
    #[arg(long = "flow-input-size", env = "SPINRATE_FLOW_INPUT_SIZE", value_name = "HxW", value_parser = InputSize::parse)]
    pub input_size: Option<InputSize>,
    /// Tensor layout [default: read from the input shape].
    #[arg(long = "flow-layout", env = "SPINRATE_FLOW_LAYOUT", value_enum)]
    pub layout: Option<Layout>,
    /// Value range the model expects: 0..1, 0..255 or -1..1 [default: the model's `spinrate.value_range` metadata, else 0..255].
    #[arg(
        long = "flow-value-range",
        env = "SPINRATE_FLOW_VALUE_RANGE",
        value_name = "RANGE",
        value_parser = ValueRange::parse,
        allow_hyphen_values = true
    )]
    pub value_range: Option<ValueRange>,
    /// Forward–backward error (working pixels) above which a point is dropped; `off` disables the check.
    #[arg(
        long = "flow-fb-threshold",
        env = "SPINRATE_FLOW_FB_THRESHOLD",
        value_name = "PX",
        default_value_t = DEFAULT_FB_THRESHOLD_PX,
        value_parser = parse_fb_threshold
    )]
    pub fb_threshold_px: f64,
    /// Threads ONNX Runtime uses inside one inference [default: ONNX Runtime's choice].
    #[arg(long = "onnx-threads", env = "SPINRATE_ONNX_THREADS", value_name = "N")]
    pub threads: Option<usize>,
}

impl OnnxFlowConfig {
    /// A configuration with the model's own contract and the default forward–backward check.
    pub fn new(runtime_library: impl Into<PathBuf>, model: impl Into<PathBuf>) -> Self {
        Self {
            runtime_library: runtime_library.into(),
            model: Some(model.into()),
            input_names: None,
            output_name: None,
            input_size: None,
            layout: None,
            value_range: None,
            fb_threshold_px: DEFAULT_FB_THRESHOLD_PX,
            threads: None,
        }
    }
}

/// Accepts a non-negative number of pixels, or `off` (no forward–backward check).
fn parse_fb_threshold(text: &str) -> Result<f64, String> {
    if text.eq_ignore_ascii_case("off") {
        return Ok(f64::INFINITY);
    }
    match text.parse::<f64>() {
        Ok(px) if px >= 0.0 => Ok(px),
        _ => Err(format!(
            "forward–backward threshold {text:?} is not a number of pixels ≥ 0 or `off`"
        )),
    }
}

/// Model input size in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InputSize {
    pub height: usize,
    pub width: usize,
}

impl InputSize {
    /// Parses `HxW`, e.g. `360x480`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (height, width) = text
            .split_once(['x', 'X', '×'])
            .ok_or_else(|| format!("input size {text:?} is not HxW"))?;
        let side = |s: &str| match s.trim().parse::<usize>() {
            Ok(n) if n >= 2 => Ok(n),
            _ => Err(format!(
                "input size {text:?}: {s:?} is not a whole number ≥ 2"
            )),
        };
        Ok(Self {
            height: side(height)?,
            width: side(width)?,
        })
    }
}

impl fmt::Display for InputSize {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}×{}", self.height, self.width)
    }
}

/// Tensor layout of the model's frames and flow.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Layout {
    /// `[1, channels, height, width]`.
    Nchw,
    /// `[1, height, width, channels]`.
    Nhwc,
}

impl Layout {
    fn channel_axis(self) -> usize {
        match self {
            Self::Nchw => 1,
            Self::Nhwc => 3,
        }
    }

    fn spatial_axes(self) -> (usize, usize) {
        match self {
            Self::Nchw => (2, 3),
            Self::Nhwc => (1, 2),
        }
    }

    fn shape(self, channels: usize, height: usize, width: usize) -> [usize; 4] {
        match self {
            Self::Nchw => [1, channels, height, width],
            Self::Nhwc => [1, height, width, channels],
        }
    }
}

impl fmt::Display for Layout {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Nchw => "NCHW",
            Self::Nhwc => "NHWC",
        })
    }
}

/// The pixel value range a model expects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ValueRange {
    /// 0..=1.
    Unit,
    /// 0..=255 (RAFT exports normalise inside the network).
    Byte,
    /// -1..=1.
    Signed,
}

impl ValueRange {
    /// Parses `0..1`, `0..255` or `-1..1`.
    pub fn parse(text: &str) -> Result<Self, String> {
        match text.trim() {
            "0..1" => Ok(Self::Unit),
            "0..255" => Ok(Self::Byte),
            "-1..1" => Ok(Self::Signed),
            other => Err(format!(
                "value range {other:?} is not one of 0..1, 0..255, -1..1"
            )),
        }
    }

    fn bounds(self) -> (f32, f32) {
        match self {
            Self::Unit => (0.0, 1.0),
            Self::Byte => (0.0, 255.0),
            Self::Signed => (-1.0, 1.0),
        }
    }
}

impl fmt::Display for ValueRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Unit => "0..1",
            Self::Byte => "0..255",
            Self::Signed => "-1..1",
        })
    }
}

/// The ONNX Runtime library this process loaded, and its environment. `ort` keeps one library
/// per process, so a second, different path is refused rather than silently ignored.
struct LoadedRuntime {
    path: PathBuf,
    environment: Option<Environment>,
}

static RUNTIME: Mutex<Option<LoadedRuntime>> = Mutex::new(None);

fn runtime_environment(library: &Path) -> Result<Environment, EngineError> {
    let unavailable = |why: String| EngineError::TrackerUnavailable(why);
    if !library.is_file() {
        return Err(unavailable(format!(
            "ONNX Runtime library not found at {} (run scripts/setup-onnx.sh, or give the path with --onnx-runtime or SPINRATE_ONNX_RUNTIME)",
            library.display()
        )));
    }
    let path = library.canonicalize().map_err(|e| {
        unavailable(format!(
            "cannot resolve ONNX Runtime library path {}: {e}",
            library.display()
        ))
    })?;
    let mut runtime = RUNTIME
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(loaded) = runtime.as_ref()
        && loaded.path != path
    {
        return Err(unavailable(format!(
            "this process already uses the ONNX Runtime library {}; it cannot also load {}",
            loaded.path.display(),
            path.display()
        )));
    }
    if let Some(environment) = runtime.as_ref().and_then(|r| r.environment.clone()) {
        return Ok(environment);
    }
    // Loading is done once per process; a retry after a failed start reuses the library.
    let builder = ort::init_from(&path).map_err(|e| {
        unavailable(format!(
            "cannot load ONNX Runtime from {}: {e}",
            path.display()
        ))
    })?;
    let loaded = runtime.insert(LoadedRuntime {
        path,
        environment: None,
    });
    let environment = builder
        .with_name("spinrate")
        .with_telemetry(false)
        .build()
        .map_err(|e| unavailable(format!("cannot start ONNX Runtime: {e}")))?;
    loaded.environment = Some(environment.clone());
    Ok(environment)
}

/// A fixed (`Some`) or dynamic (`None`) dimension as the model declares it.
type Dim = Option<usize>;

fn declared_dims(outlet: &Outlet) -> Option<Vec<Dim>> {
    match outlet.dtype() {
        ValueType::Tensor {
            ty: TensorElementType::Float32,
            shape,
            ..
        } => Some(
            shape
                .iter()
                .map(|&d| usize::try_from(d).ok().filter(|&d| d > 0))
                .collect(),
        ),
        _ => None,
    }
}

fn describe_outlet(outlet: &Outlet) -> String {
    match outlet.dtype() {
        ValueType::Tensor { ty, shape, .. } => {
            let dims: Vec<String> = shape
                .iter()
                .map(|&d| if d > 0 { d.to_string() } else { "?".into() })
                .collect();
            format!("{} {ty:?}[{}]", outlet.name(), dims.join(","))
        }
        other => format!("{} {other:?}", outlet.name()),
    }
}

/// The frame shape `dims` has in `layout`, as (height, width), if it is one `[1,3,H,W]` frame.
fn frame_dims(dims: &[Dim], layout: Layout, channels: usize) -> Option<(Dim, Dim)> {
    if dims.len() != 4 || !matches!(dims[0], None | Some(1)) {
        return None;
    }
    if dims[layout.channel_axis()] != Some(channels) {
        return None;
    }
    let (h, w) = layout.spatial_axes();
    Some((dims[h], dims[w]))
}

/// How one image axis maps from working pixels to model pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
enum AxisMap {
    /// Resampled from `from` to `to` samples (pixel centres aligned).
    Resize { from: usize, to: usize },
    /// Copied, then padded by edge replication from `from` up to `to` samples.
    Pad { from: usize, to: usize },
}

impl AxisMap {
    fn for_axis(working: usize, declared: Dim, requested: Option<usize>) -> Self {
        match declared.or(requested) {
            Some(to) => Self::Resize { from: working, to },
            None => Self::Pad {
                from: working,
                to: working.div_ceil(DYNAMIC_SIZE_MULTIPLE) * DYNAMIC_SIZE_MULTIPLE,
            },
        }
    }

    fn model_len(self) -> usize {
        match self {
            Self::Resize { to, .. } | Self::Pad { to, .. } => to,
        }
    }

    /// Model-pixel coordinate of a working-pixel coordinate.
    fn to_model(self, x: f64) -> f64 {
        match self {
            Self::Resize { from, to } => (x + 0.5) * to as f64 / from as f64 - 0.5,
            Self::Pad { .. } => x,
        }
    }

    /// A displacement in model pixels, in working pixels.
    fn displacement_to_working(self, d: f64) -> f64 {
        match self {
            Self::Resize { from, to } => d * from as f64 / to as f64,
            Self::Pad { .. } => d,
        }
    }

    /// For each model sample, the working samples and weights it is made of. Shrinking uses a
    /// triangle filter as wide as the scale so that fine texture does not alias.
    fn taps(self) -> Vec<Vec<(usize, f32)>> {
        match self {
            Self::Pad { from, to } => (0..to).map(|j| vec![(j.min(from - 1), 1.0)]).collect(),
            Self::Resize { from, to } => {
                let scale = from as f64 / to as f64;
                let support = scale.max(1.0);
                (0..to)
                    .map(|j| {
                        let centre = (j as f64 + 0.5) * scale - 0.5;
                        let lo = (centre - support).floor() as i64;
                        let hi = (centre + support).ceil() as i64;
                        let mut taps: Vec<(usize, f32)> = Vec::new();
                        for i in lo..=hi {
                            let w = 1.0 - (i as f64 - centre).abs() / support;
                            if w <= 0.0 {
                                continue;
                            }
                            let i = i.clamp(0, from as i64 - 1) as usize;
                            match taps.iter_mut().find(|(k, _)| *k == i) {
                                Some((_, sum)) => *sum += w as f32,
                                None => taps.push((i, w as f32)),
                            }
                        }
                        let total: f32 = taps.iter().map(|(_, w)| w).sum();
                        taps.iter_mut().for_each(|(_, w)| *w /= total);
                        taps
                    })
                    .collect()
            }
        }
    }
}

/// Working picture ↔ model input, for one frame size.
struct Geometry {
    x: AxisMap,
    y: AxisMap,
    x_taps: Vec<Vec<(usize, f32)>>,
    y_taps: Vec<Vec<(usize, f32)>>,
}

impl Geometry {
    fn new(x: AxisMap, y: AxisMap) -> Self {
        Self {
            x_taps: x.taps(),
            y_taps: y.taps(),
            x,
            y,
        }
    }

    fn model_width(&self) -> usize {
        self.x.model_len()
    }

    fn model_height(&self) -> usize {
        self.y.model_len()
    }
}

/// A dense flow field in model pixels.
struct FlowField {
    width: usize,
    height: usize,
    dx: Vec<f32>,
    dy: Vec<f32>,
}

impl FlowField {
    /// Bilinear sample at a model-pixel position. Up to half a pixel outside the sample grid
    /// (a resized picture's border) the nearest cell is extended linearly, which keeps smooth
    /// fields exact there.
    fn sample(&self, x: f64, y: f64) -> (f64, f64) {
        let (x0, fx) = cell(x, self.width);
        let (y0, fy) = cell(y, self.height);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let at = |plane: &[f32]| {
            let p = |xx: usize, yy: usize| f64::from(plane[yy * self.width + xx]);
            let top = p(x0, y0) + (p(x1, y0) - p(x0, y0)) * fx;
            let bottom = p(x0, y1) + (p(x1, y1) - p(x0, y1)) * fx;
            top + (bottom - top) * fy
        };
        (at(&self.dx), at(&self.dy))
    }
}

/// The grid cell holding `x` on an axis of `len` samples, and the offset in it.
fn cell(x: f64, len: usize) -> (usize, f64) {
    if len < 2 {
        return (0, 0.0);
    }
    let x = x.clamp(-0.5, len as f64 - 0.5);
    let x0 = (x.floor().max(0.0) as usize).min(len - 2);
    (x0, x - x0 as f64)
}

/// The model's contract, resolved at load time.
#[derive(Debug)]
struct Contract {
    first_input: String,
    second_input: String,
    output: String,
    layout: Layout,
    height: Dim,
    width: Dim,
    requested_size: Option<InputSize>,
    value_range: ValueRange,
}

impl Contract {
    fn read(session: &Session, config: &OnnxFlowConfig) -> Result<Self, String> {
        let inputs = session.inputs();
        let outputs = session.outputs();
        let list = |outlets: &[Outlet]| {
            outlets
                .iter()
                .map(describe_outlet)
                .collect::<Vec<_>>()
                .join("; ")
        };
        let contract_hint =
            "a flow model takes two frames [1,3,H,W] (float) and returns a flow field [1,2,H,W]";

        let (first, second) = match &config.input_names {
            Some(names) => {
                let [first, second] = names.as_slice() else {
                    return Err(format!(
                        "--flow-inputs needs exactly two names, got {}",
                        names.len()
                    ));
                };
                let find = |name: &str| {
                    inputs.iter().find(|o| o.name() == name).ok_or_else(|| {
                        format!(
                            "the model has no input {name:?}; its inputs: {}",
                            list(inputs)
                        )
                    })
                };
                (find(first)?, find(second)?)
            }
            None => match inputs {
                [first, second] => (first, second),
                _ => {
                    return Err(format!(
                        "the model has {} inputs ({}); {contract_hint}",
                        inputs.len(),
                        list(inputs)
                    ));
                }
            },
        };
        if first.name() == second.name() {
            return Err("the two frame inputs must be different inputs".into());
        }
        if let Some(extra) = inputs
            .iter()
            .find(|o| o.name() != first.name() && o.name() != second.name())
        {
            return Err(format!(
                "the model needs an input the tracker cannot feed: {}",
                describe_outlet(extra)
            ));
        }

        let first_dims = declared_dims(first);
        let second_dims = declared_dims(second);
        let layout = match (config.layout, &first_dims) {
            (Some(layout), _) => layout,
            (None, Some(dims)) if frame_dims(dims, Layout::Nchw, 3).is_some() => Layout::Nchw,
            (None, Some(dims)) if frame_dims(dims, Layout::Nhwc, 3).is_some() => Layout::Nhwc,
            _ => {
                return Err(format!(
                    "input {} is not an RGB frame; {contract_hint}",
                    describe_outlet(first)
                ));
            }
        };
        let frame = |outlet: &Outlet, dims: &Option<Vec<Dim>>| {
            dims.as_deref()
                .and_then(|d| frame_dims(d, layout, 3))
                .ok_or_else(|| {
                    format!(
                        "input {} is not an RGB frame in {layout} layout; {contract_hint}",
                        describe_outlet(outlet)
                    )
                })
        };
        let (height, width) = frame(first, &first_dims)?;
        if frame(second, &second_dims)? != (height, width) {
            return Err(format!(
                "the two frame inputs differ in size: {} and {}",
                describe_outlet(first),
                describe_outlet(second)
            ));
        }

        // Output: a [1,2,H,W] field whose size matches the input (or is dynamic).
        let fits = |outlet: &Outlet| {
            declared_dims(outlet)
                .as_deref()
                .and_then(|d| frame_dims(d, layout, 2))
                .is_some_and(|(h, w)| {
                    (h.is_none() || height.is_none() || h == height)
                        && (w.is_none() || width.is_none() || w == width)
                })
        };
        let output = match &config.output_name {
            Some(name) => {
                let outlet = outputs.iter().find(|o| o.name() == name).ok_or_else(|| {
                    format!(
                        "the model has no output {name:?}; its outputs: {}",
                        list(outputs)
                    )
                })?;
                if !fits(outlet) {
                    return Err(format!(
                        "output {} is not a flow field of the input's size; {contract_hint}",
                        describe_outlet(outlet)
                    ));
                }
                outlet
            }
            // RAFT exports list coarser or earlier estimates first: take the last that fits.
            None => outputs.iter().rev().find(|o| fits(o)).ok_or_else(|| {
                format!(
                    "no output is a flow field of the input's size (outputs: {}); {contract_hint}",
                    list(outputs)
                )
            })?,
        };

        if let Some(size) = config.input_size {
            for (declared, requested, axis) in [
                (height, size.height, "height"),
                (width, size.width, "width"),
            ] {
                if let Some(declared) = declared
                    && declared != requested
                {
                    return Err(format!(
                        "--flow-input-size {size} conflicts with the model's fixed {axis} of {declared}"
                    ));
                }
            }
        }

        let metadata_range = session
            .metadata()
            .ok()
            .and_then(|m| m.custom(VALUE_RANGE_METADATA_KEY));
        let value_range = match (config.value_range, metadata_range) {
            (Some(range), _) => range,
            (None, Some(text)) => ValueRange::parse(&text)
                .map_err(|e| format!("model metadata {VALUE_RANGE_METADATA_KEY}: {e}"))?,
            (None, None) => ValueRange::Byte,
        };

        Ok(Self {
            first_input: first.name().to_string(),
            second_input: second.name().to_string(),
            output: output.name().to_string(),
            layout,
            height,
            width,
            requested_size: config.input_size,
            value_range,
        })
    }

    fn geometry(&self, working_width: usize, working_height: usize) -> Geometry {
        let requested = self.requested_size;
        Geometry::new(
            AxisMap::for_axis(working_width, self.width, requested.map(|s| s.width)),
            AxisMap::for_axis(working_height, self.height, requested.map(|s| s.height)),
        )
    }
}

/// A point tracker that chains the dense flow of an ONNX model. See the module docs.
pub struct OnnxFlowTracker {
    session: Mutex<Session>,
    contract: Contract,
    model_path: PathBuf,
    fb_threshold_px: f64,
}

impl fmt::Debug for OnnxFlowTracker {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("OnnxFlowTracker")
            .field("model_path", &self.model_path)
            .field("contract", &self.contract)
            .field("fb_threshold_px", &self.fb_threshold_px)
            .finish()
    }
}

impl OnnxFlowTracker {
    /// Loads the runtime library and the model and checks the model's contract. Every problem
    /// is an [`EngineError::TrackerUnavailable`] that says what to fix.
    pub fn load(config: OnnxFlowConfig) -> Result<Self, EngineError> {
        let unavailable = EngineError::TrackerUnavailable;
        let model_path = config.model.clone().ok_or_else(|| {
            unavailable("the ONNX tracker needs a flow model (--flow-model PATH)".into())
        })?;
        if !model_path.is_file() {
            return Err(unavailable(format!(
                "flow model not found at {}",
                model_path.display()
            )));
        }
        if config.fb_threshold_px.is_nan() || config.fb_threshold_px < 0.0 {
            return Err(unavailable(format!(
                "the forward–backward threshold must be ≥ 0 pixels, got {}",
                config.fb_threshold_px
            )));
        }
        let environment = runtime_environment(&config.runtime_library)?;
        let mut builder = Session::builder(&environment)
            .map_err(|e| unavailable(format!("cannot create an ONNX Runtime session: {e}")))?;
        if let Some(threads) = config.threads {
            builder = builder
                .with_intra_threads(threads)
                .map_err(|e| unavailable(format!("cannot use {threads} threads: {e}")))?;
        }
        let session = builder.commit_from_file(&model_path).map_err(|e| {
            unavailable(format!(
                "cannot load flow model {}: {e}",
                model_path.display()
            ))
        })?;
        let contract = Contract::read(&session, &config).map_err(|why| {
            unavailable(format!(
                "flow model {} does not fit: {why}",
                model_path.display()
            ))
        })?;
        Ok(Self {
            session: Mutex::new(session),
            contract,
            model_path,
            fb_threshold_px: config.fb_threshold_px,
        })
    }

    /// The frame as a model input tensor: RGB from luma and opponent chroma, resampled to the
    /// model's size and scaled to its value range.
    fn input_tensor(&self, frame: &Frame, geometry: &Geometry) -> Array4<f32> {
        let (w, h) = (frame.width(), frame.height());
        let (mw, mh) = (geometry.model_width(), geometry.model_height());
        let (lo, hi) = self.contract.value_range.bounds();
        let scale = (hi - lo) / 255.0;
        let layout = self.contract.layout;
        let mut tensor = Array4::<f32>::zeros(layout.shape(3, mh, mw));
        let mut plane = vec![0.0f32; w * h];
        let mut rows = vec![0.0f32; h * mw];
        let (b_minus_y, r_minus_y) = (frame.chroma(0), frame.chroma(1));
        for channel in 0..3 {
            for (i, v) in plane.iter_mut().enumerate() {
                let y = frame.gray.data[i];
                let b = y + b_minus_y.at(i);
                let r = y + r_minus_y.at(i);
                let value = match channel {
                    0 => r,
                    1 => (y - 0.299 * r - 0.114 * b) / 0.587,
                    _ => b,
                };
                *v = value.clamp(0.0, 255.0);
            }
            for y in 0..h {
                let row = &plane[y * w..(y + 1) * w];
                for (mx, taps) in geometry.x_taps.iter().enumerate() {
                    rows[y * mw + mx] = taps.iter().map(|&(x, wt)| wt * row[x]).sum();
                }
            }
            for (my, taps) in geometry.y_taps.iter().enumerate() {
                for mx in 0..mw {
                    let v: f32 = taps.iter().map(|&(y, wt)| wt * rows[y * mw + mx]).sum();
                    let index = match layout {
                        Layout::Nchw => [0, channel, my, mx],
                        Layout::Nhwc => [0, my, mx, channel],
                    };
                    tensor[index] = lo + v * scale;
                }
            }
        }
        tensor
    }

    /// Runs the model on one ordered pair of frames.
    fn flow(
        &self,
        session: &mut Session,
        first: &Array4<f32>,
        second: &Array4<f32>,
        geometry: &Geometry,
    ) -> Result<FlowField, EngineError> {
        let failed = |what: &str, e: ort::Error| {
            EngineError::Tracker(format!("{what} ({}): {e}", self.model_path.display()))
        };
        let c = &self.contract;
        let inputs = ort::inputs! {
            c.first_input.as_str() => TensorRef::from_array_view(first).map_err(|e| failed("bad first frame", e))?,
            c.second_input.as_str() => TensorRef::from_array_view(second).map_err(|e| failed("bad second frame", e))?,
        };
        let outputs = session
            .run(inputs)
            .map_err(|e| failed("flow model inference failed", e))?;
        let output = outputs.get(&c.output).ok_or_else(|| {
            EngineError::Tracker(format!("the flow model gave no output {:?}", c.output))
        })?;
        let array = output
            .try_extract_array::<f32>()
            .map_err(|e| failed("the flow output is not a float tensor", e))?;
        let (mw, mh) = (geometry.model_width(), geometry.model_height());
        let expected = c.layout.shape(2, mh, mw);
        if array.shape() != expected {
            return Err(EngineError::Tracker(format!(
                "the flow output has shape {:?}; expected {expected:?} for a {mh}×{mw} input",
                array.shape()
            )));
        }
        let mut field = FlowField {
            width: mw,
            height: mh,
            dx: Vec::with_capacity(mw * mh),
            dy: Vec::with_capacity(mw * mh),
        };
        for y in 0..mh {
            for x in 0..mw {
                let at = |ch: usize| match c.layout {
                    Layout::Nchw => array[[0, ch, y, x]],
                    Layout::Nhwc => array[[0, y, x, ch]],
                };
                field.dx.push(at(0));
                field.dy.push(at(1));
            }
        }
        Ok(field)
    }

    fn fb_check_enabled(&self) -> bool {
        self.fb_threshold_px.is_finite()
    }
}

/// Displacement at a working-pixel position, in working pixels.
fn displacement(field: &FlowField, geometry: &Geometry, (x, y): (f64, f64)) -> (f64, f64) {
    let (dx, dy) = field.sample(geometry.x.to_model(x), geometry.y.to_model(y));
    (
        geometry.x.displacement_to_working(dx),
        geometry.y.displacement_to_working(dy),
    )
}

fn inside(width: usize, height: usize, (x, y): (f64, f64)) -> bool {
    x >= 0.0 && y >= 0.0 && x <= (width - 1) as f64 && y <= (height - 1) as f64
}

impl Tracker for OnnxFlowTracker {
    fn name(&self) -> String {
        let c = &self.contract;
        let size = match (c.height, c.width) {
            (Some(h), Some(w)) => format!("{h}×{w}"),
            _ => match c.requested_size {
                Some(size) => size.to_string(),
                None => "dynamic size".into(),
            },
        };
        let model = self.model_path.file_name().map_or_else(
            || self.model_path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        format!(
            "onnx-flow {model} ({size}, {}, {})",
            c.layout, c.value_range
        )
    }

    fn track(&self, frames: &[Frame], queries: &[(f64, f64)]) -> Result<Vec<Track>, EngineError> {
        let Some(first) = frames.first() else {
            return Ok(vec![Track { positions: vec![] }; queries.len()]);
        };
        let (width, height) = (first.width(), first.height());
        if width < 2 || height < 2 {
            return Err(EngineError::Tracker(format!(
                "frames of {width}×{height} pixels are too small to track in"
            )));
        }
        if let Some((i, f)) = frames.iter().enumerate().find(|(_, f)| {
            f.channels()
                .iter()
                .any(|channel| channel.size() != (width, height))
        }) {
            let [luma, blue, red] = f.channels().map(|channel| channel.size());
            return Err(EngineError::Tracker(format!(
                "frame {i} is {}×{} (chroma {}×{}, {}×{}), frame 0's luma is {width}×{height}",
                luma.0, luma.1, blue.0, blue.1, red.0, red.1
            )));
        }

        let geometry = self.contract.geometry(width, height);
        let mut tracks: Vec<Track> = queries
            .iter()
            .map(|&q| Track {
                positions: vec![inside(width, height, q).then_some(q)],
            })
            .collect();
        let mut session = self
            .session
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let mut current = self.input_tensor(first, &geometry);
        for next_frame in &frames[1..] {
            let alive = tracks
                .iter()
                .any(|t| t.positions.last().is_some_and(|p| p.is_some()));
            if !alive {
                tracks.iter_mut().for_each(|t| t.positions.push(None));
                continue;
            }
            let next = self.input_tensor(next_frame, &geometry);
            let forward = self.flow(&mut session, &current, &next, &geometry)?;
            let backward = if self.fb_check_enabled() {
                Some(self.flow(&mut session, &next, &current, &geometry)?)
            } else {
                None
            };
            for track in &mut tracks {
                let moved = track.positions.last().copied().flatten().and_then(|p| {
                    let (dx, dy) = displacement(&forward, &geometry, p);
                    let q = (p.0 + dx, p.1 + dy);
                    if !inside(width, height, q) {
                        return None;
                    }
                    if let Some(backward) = &backward {
                        let (bx, by) = displacement(backward, &geometry, q);
                        let error = (q.0 + bx - p.0).hypot(q.1 + by - p.1);
                        if error.is_nan() || error > self.fb_threshold_px {
                            return None;
                        }
                    }
                    Some(q)
                });
                track.positions.push(moved);
            }
            current = next;
        }
        Ok(tracks)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_resize_copies_samples() {
        let taps = AxisMap::Resize { from: 5, to: 5 }.taps();
        for (j, t) in taps.iter().enumerate() {
            assert_eq!(t.as_slice(), &[(j, 1.0)]);
        }
    }

    #[test]
    fn halving_averages_neighbours_with_unit_weight() {
        let taps = AxisMap::Resize { from: 8, to: 4 }.taps();
        for t in &taps {
            let total: f32 = t.iter().map(|(_, w)| w).sum();
            assert!((total - 1.0).abs() < 1e-6);
        }
        // Model sample 1 sits between working samples 2 and 3 and weighs them equally.
        let w = |i: usize| {
            taps[1]
                .iter()
                .find(|(k, _)| *k == i)
                .map_or(0.0, |(_, w)| *w)
        };
        assert!((w(2) - w(3)).abs() < 1e-6 && w(2) > w(1) && w(1) == w(4));
    }

    #[test]
    fn dynamic_axes_pad_to_a_multiple_of_eight() {
        let axis = AxisMap::for_axis(70, None, None);
        assert_eq!(axis, AxisMap::Pad { from: 70, to: 72 });
        let taps = axis.taps();
        assert_eq!(taps[69], vec![(69, 1.0)]);
        assert_eq!(taps[71], vec![(69, 1.0)]);
        assert_eq!(
            AxisMap::for_axis(70, None, Some(64)),
            AxisMap::Resize { from: 70, to: 64 }
        );
        assert_eq!(
            AxisMap::for_axis(70, Some(32), None),
            AxisMap::Resize { from: 70, to: 32 }
        );
    }

    #[test]
    fn resized_coordinates_and_displacements_round_trip() {
        let axis = AxisMap::Resize { from: 100, to: 50 };
        assert_eq!(axis.to_model(-0.5), -0.5);
        assert_eq!(axis.to_model(99.5), 49.5);
        assert_eq!(axis.displacement_to_working(1.5), 3.0);
    }

    #[test]
    fn flow_sampling_is_exact_for_affine_fields_up_to_the_border() {
        let (width, height) = (6, 4);
        let f = |x: f64, y: f64| (0.25 * x - 0.5 * y + 1.0, 0.125 * x + 0.75 * y - 2.0);
        let mut field = FlowField {
            width,
            height,
            dx: vec![],
            dy: vec![],
        };
        for y in 0..height {
            for x in 0..width {
                let (a, b) = f(x as f64, y as f64);
                field.dx.push(a as f32);
                field.dy.push(b as f32);
            }
        }
        for &(x, y) in &[(0.0, 0.0), (2.3, 1.7), (5.0, 3.0), (-0.5, -0.5), (5.5, 3.5)] {
            let (a, b) = field.sample(x, y);
            let (ea, eb) = f(x, y);
            assert!(
                (a - ea).abs() < 1e-6 && (b - eb).abs() < 1e-6,
                "at ({x}, {y})"
            );
        }
    }

    #[test]
    fn options_parse() {
        assert_eq!(
            InputSize::parse("360x480"),
            Ok(InputSize {
                height: 360,
                width: 480
            })
        );
        assert!(InputSize::parse("360").is_err());
        assert!(InputSize::parse("0x4").is_err());
        assert_eq!(ValueRange::parse("-1..1"), Ok(ValueRange::Signed));
        assert!(ValueRange::parse("0..2").is_err());
        assert_eq!(parse_fb_threshold("off"), Ok(f64::INFINITY));
        assert_eq!(parse_fb_threshold("0.5"), Ok(0.5));
        assert!(parse_fb_threshold("-1").is_err());
    }
}

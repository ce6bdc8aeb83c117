//! Plain data that flows between the pipeline's stages and out to its callers
//! (CLI, service, renderers). Nothing here does I/O.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;

/// Which estimator produces the reported figure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The thesis's pipeline: point tracks → ellipses → per-step angles.
    Tracks,
    /// Image correlation of the rectified object in polar coordinates.
    Polar,
    /// The product's answer: every method, cross-checked and fused.
    #[default]
    Fused,
}

impl Method {
    pub fn parse(text: &str) -> Result<Self, String> {
        match text {
            "tracks" => Ok(Self::Tracks),
            "polar" => Ok(Self::Polar),
            "fused" => Ok(Self::Fused),
            other => Err(format!(
                "unknown method {other:?}: expected tracks, polar or fused"
            )),
        }
    }
}

/// A span of the clip in seconds from its first frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeWindow {
    pub start_s: f64,
    pub end_s: f64,
}

impl TimeWindow {
    /// Parses `START:END` (seconds). Either side may be empty: `:1.5`, `0.2:`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (start, end) = text
            .split_once(':')
            .ok_or_else(|| format!("window {text:?} is not START:END in seconds"))?;
        let parse_side = |side: &str, default: f64| -> Result<f64, String> {
            if side.trim().is_empty() {
                Ok(default)
            } else {
                side.trim()
                    .parse::<f64>()
                    .map_err(|_| format!("window bound {side:?} is not a number"))
            }
        };
        Self::new(parse_side(start, 0.0)?, parse_side(end, f64::INFINITY)?)
    }

    pub fn new(start_s: f64, end_s: f64) -> Result<Self, String> {
        if !(start_s.is_finite() && start_s >= 0.0) {
            return Err(format!(
                "window start {start_s} must be a finite number ≥ 0"
            ));
        }
        if end_s.is_nan() || end_s <= start_s {
            return Err(format!(
                "window end {end_s} must be greater than its start {start_s}"
            ));
        }
        Ok(Self { start_s, end_s })
    }

    pub fn contains(&self, t: f64) -> bool {
        t >= self.start_s && t <= self.end_s
    }
}

/// An inclusive RPM range given as a hint (`LO:HI`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RpmRange {
    pub lo: f64,
    pub hi: f64,
}

impl RpmRange {
    pub fn parse(text: &str) -> Result<Self, String> {
        let (lo, hi) = text
            .split_once(':')
            .ok_or_else(|| format!("RPM range {text:?} is not LO:HI"))?;
        let lo: f64 = lo
            .trim()
            .parse()
            .map_err(|_| format!("RPM bound {lo:?} is not a number"))?;
        let hi: f64 = hi
            .trim()
            .parse()
            .map_err(|_| format!("RPM bound {hi:?} is not a number"))?;
        Self::new(lo, hi)
    }

    pub fn new(lo: f64, hi: f64) -> Result<Self, String> {
        if !(lo.is_finite() && hi.is_finite() && lo >= 0.0 && hi > lo && hi <= MAX_HINT_RPM) {
            return Err(format!(
                "RPM range {lo}:{hi} must satisfy 0 ≤ LO < HI ≤ {MAX_HINT_RPM}"
            ));
        }
        Ok(Self { lo, hi })
    }

    pub fn contains(&self, rpm: f64) -> bool {
        rpm >= self.lo && rpm <= self.hi
    }
}

/// Far above anything a phone camera can resolve; bigger hints are typos.
pub const MAX_HINT_RPM: f64 = 1_000_000.0;

/// A region of interest in display pixels (after rotation metadata is applied).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roi {
    pub x: u32,
    pub y: u32,
    pub width: u32,
    pub height: u32,
}

impl Roi {
    /// Parses `X,Y,W,H`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 4 {
            return Err(format!("ROI {text:?} is not X,Y,W,H"));
        }
        let mut values = [0u32; 4];
        for (slot, part) in values.iter_mut().zip(&parts) {
            *slot = part
                .parse()
                .map_err(|_| format!("ROI value {part:?} is not a whole number of pixels"))?;
        }
        let [x, y, width, height] = values;
        if width < 16 || height < 16 {
            return Err(format!("ROI {width}×{height} is smaller than 16×16 pixels"));
        }
        Ok(Self {
            x,
            y,
            width,
            height,
        })
    }
}

/// Caps that keep one clip's work bounded.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DecodeLimits {
    pub max_duration_s: f64,
    pub max_frames: usize,
    /// Width × height of the decoded picture.
    pub max_pixels: u64,
}

impl Default for DecodeLimits {
    fn default() -> Self {
        Self {
            max_duration_s: 60.0,
            max_frames: 4000,
            max_pixels: 4096 * 4096,
        }
    }
}

/// Everything a caller can tell the engine about one measurement.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct MeasureOptions {
    pub window: Option<TimeWindow>,
    pub method: Method,
    pub expected_rpm: Option<RpmRange>,
    /// Number of identical arms/blades (k-fold symmetry) if the user knows it.
    pub blade_count: Option<u32>,
    pub roi: Option<Roi>,
    /// Used only when the container's timestamps are missing or broken.
    pub fps_hint: Option<f64>,
    /// Shutter open time per frame, seconds, when the camera reported it: the motion blur it
    /// leaves tells the true speed past the sampling limit.
    #[serde(default)]
    pub exposure_s: Option<f64>,
    pub limits: DecodeLimits,
}

/// How much to believe the answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Status {
    /// One speed explains the clip.
    Ok,
    /// Several speeds explain the clip equally well (symmetry, aliasing): see `candidates`.
    Ambiguous,
    /// No speed could be measured: see `flags`.
    Failed,
}

/// Stable machine-readable quality warnings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Flag {
    TooFewReliablePoints,
    LowTexture,
    CameraMotion,
    DroppedFrames,
    DuplicatedFrames,
    ViewTooOblique,
    SymmetricObject,
    Aliased,
    MethodsDisagree,
    NoRotation,
    TooFewFrames,
    SpeedChanging,
    HintExcludesAll,
}

impl Flag {
    pub fn code(self) -> &'static str {
        match self {
            Self::TooFewReliablePoints => "too_few_reliable_points",
            Self::LowTexture => "low_texture",
            Self::CameraMotion => "camera_motion",
            Self::DroppedFrames => "dropped_frames",
            Self::DuplicatedFrames => "duplicated_frames",
            Self::ViewTooOblique => "view_too_oblique",
            Self::SymmetricObject => "symmetric_object",
            Self::Aliased => "aliased",
            Self::MethodsDisagree => "methods_disagree",
            Self::NoRotation => "no_rotation",
            Self::TooFewFrames => "too_few_frames",
            Self::SpeedChanging => "speed_changing",
            Self::HintExcludesAll => "hint_excludes_all",
        }
    }
}

impl fmt::Display for Flag {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

/// One speed that explains the observed motion, with a score in 0..=1
/// (1 = the image repeats perfectly at that speed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Candidate {
    pub rpm: f64,
    pub score: f64,
    /// Why this speed is a candidate: `measured`, `symmetry`, `alias`.
    pub origin: CandidateOrigin,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CandidateOrigin {
    Measured,
    Symmetry,
    Alias,
    /// The picture's repeat period taken as one whole turn (no geometry involved).
    Repeat,
}

/// One method's own figure, so a user (and the evaluation) can see what each part contributes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MethodEstimate {
    pub method: String,
    pub rpm: Option<f64>,
    pub rpm_uncertainty: Option<f64>,
    /// Why the method gave no figure, when it gave none.
    pub note: Option<String>,
}

/// Instantaneous speed at a time in the clip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ProfilePoint {
    pub t_s: f64,
    pub rpm: f64,
    pub rpm_uncertainty: f64,
}

/// An ellipse in display pixels of the original clip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EllipseParams {
    pub cx: f64,
    pub cy: f64,
    /// Semi-major axis.
    pub a: f64,
    /// Semi-minor axis.
    pub b: f64,
    /// Orientation of the major axis, radians from +x towards +y (image down).
    pub theta: f64,
}

/// A tracked point's fitted ellipse and whether the selection kept it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrackSummary {
    /// Position in the first analysed frame, display pixels.
    pub x: f64,
    pub y: f64,
    pub ellipse: Option<EllipseParams>,
    pub kept: bool,
}

/// What the clip is, as decoded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct ClipInfo {
    pub container: String,
    pub codec: String,
    /// Display size after rotation metadata is applied.
    pub width: u32,
    pub height: u32,
    /// Rotation applied to the coded picture, degrees clockwise.
    pub rotation_deg: i32,
    pub duration_s: f64,
    pub frame_count: usize,
    /// Frame rate measured from the timestamps (1 / mean regular interval).
    pub measured_fps: f64,
    pub nominal_fps: Option<f64>,
    pub dropped_frames: usize,
    pub duplicated_frames: usize,
}

/// Figures a person can look at to trust or doubt a result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Diagnostics {
    pub tracker: String,
    pub analysed_frames: usize,
    pub window: Option<TimeWindow>,
    pub working_scale: f64,
    /// The outline of the rotating object, an imaged circle (display pixels).
    pub object_ellipse: Option<EllipseParams>,
    /// Where the rotation axis images (display pixels). Under perspective this is not the
    /// outline's centre.
    pub rotation_centre: Option<(f64, f64)>,
    pub tracks: Vec<TrackSummary>,
    pub tracks_total: usize,
    pub tracks_kept: usize,
    /// Inner and outer radius of the polar ring (as fractions of the object ellipse).
    pub polar_ring: Option<(f64, f64)>,
    /// Cumulative rotation angle (degrees) at each analysed frame's time.
    pub angle_series: Vec<(f64, f64)>,
    /// Fitted line for `angle_series`: (intercept °, slope °/s).
    pub angle_fit: Option<(f64, f64)>,
    /// Detected k-fold symmetry of the object's appearance (1 = none).
    pub symmetry_order: u32,
    /// Image self-similarity period, seconds (whole-clip cross-check).
    pub self_similarity_period_s: Option<f64>,
    pub view_angle_deg: Option<f64>,
    /// The turn (degrees) the object made while a rolling shutter read one frame out, undone
    /// before the polar match; absent when none was found (a global shutter, a slow turn).
    #[serde(default)]
    pub rolling_shutter_turn_deg: Option<f64>,
    /// The least arc (degrees) the object's edges are smeared over within a frame: a lower
    /// bound on its turn per frame interval, read without the exposure time.
    #[serde(default)]
    pub edge_smear_deg: Option<f64>,
    /// How far a bladed rotor's cover spans against its mean cover: 1 or more for blades
    /// that leave the scene behind uncovered between them, less for a fan blurred into a
    /// veil past its fold; absent for an object with no symmetry or when the frames cannot
    /// tell.
    #[serde(default)]
    pub veil_depth: Option<f64>,
    pub notes: Vec<String>,
}

/// What settled an `ok` answer among the speeds that give the same pictures.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DecidedBy {
    /// The frames alone: one speed well inside the sampling limit explains them.
    Frames,
    /// The `expected_rpm` hint held one candidate.
    ExpectedRpm,
    /// The `blade_count` hint fixed the symmetry the frames could not settle.
    BladeCount,
    /// The motion blur within a frame, with the exposure time reported for the clip.
    MotionBlur,
}

/// The engine's answer for one clip.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Measurement {
    pub rpm: Option<f64>,
    pub rpm_uncertainty: Option<f64>,
    pub status: Status,
    /// Every speed that explains the clip, the answer's first, then by physical plausibility.
    pub candidates: Vec<Candidate>,
    /// What settled an `ok` answer (absent otherwise).
    #[serde(default)]
    pub decided_by: Option<DecidedBy>,
    pub methods: Vec<MethodEstimate>,
    pub profile: Vec<ProfilePoint>,
    /// Speed change over the analysed span, RPM per second (negative: slowing down).
    pub rpm_change_per_s: Option<f64>,
    pub flags: Vec<Flag>,
    /// Wall time per stage, and `total`, the whole measurement's. The stages after `decode`
    /// partly run while decoding goes on, so they can add up to more than the total.
    pub timings_ms: BTreeMap<String, f64>,
    pub clip: ClipInfo,
    pub diagnostics: Diagnostics,
}

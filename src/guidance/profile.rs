//! Capture profiles: from what the phone app knows (speed range, object size, light, the
//! camera's Camera2 capabilities) to the settings it should film with, the speeds those
//! settings can measure, and why a request cannot be met when it cannot.
//!
//! [`CaptureRequest`] is the wire form; [`parse`] checks it into a [`ValidRequest`] (errors name
//! the field) and [`plan`] turns that into a [`CaptureProfile`] or an [`Infeasible`] with reasons.
//!
//! How a profile is chosen:
//! 1. Session and frame rate: the highest frame rate whose aliasing limit covers the fastest
//!    expected speed, preferring a regular session (manual exposure possible) over a
//!    constrained high-speed one (Camera2 ignores manual sensor settings there), and the object
//!    as it is over asking the user to mark one arm of a symmetric object.
//! 2. Exposure: the longest one that keeps the rim blur at the fastest expected speed within the
//!    limit, within the sensor's range and one frame time.
//! 3. ISO: the one that keeps the brightness of the light reference at that exposure, clamped
//!    to the sensor's range; if even the lowest ISO is too bright, the exposure is shortened
//!    (which only lowers the blur).

use std::fmt;

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::physics::{
    self, ClipRequirement, aliasing_limit_rpm, apparent_rpm, balance_iso, iso_seconds_for_lux,
    lux_for_exposure, max_exposure_for_blur_s, max_rpm_for_blur, rim_blur_px,
    rotation_per_frame_deg,
};
use super::warning::{CaptureWarning, WarningCode};
use super::{CLIP_GOAL, DEFAULT_MAX_BLUR_PX, LOW_FRAME_RATE_FPS, MIN_OBJECT_AREA_FRACTION};
use crate::engine::{DecodeLimits, RpmRange};

/// The recording size assumed when the request gives none (what the thesis's app recorded).
pub const DEFAULT_VIDEO_SIZE: (u32, u32) = (1920, 1080);

/// Phone main cameras are around f/1.8; used when no aperture is reported.
pub const DEFAULT_F_NUMBER: f64 = 1.8;

/// Lamps on mains power flicker at 100 or 120 Hz; exposures shorter than one flicker half-cycle
/// (1/100 s) catch different parts of it from frame to frame.
const FLICKER_EXPOSURE_S: f64 = 0.01;

/// Illuminance above which the light is taken to be daylight rather than lamps.
const DAYLIGHT_LUX: f64 = 5000.0;

/// Brightness errors smaller than one stop do not hurt tracking and are not reported.
const BRIGHTNESS_TOLERANCE_STOPS: f64 = 1.0;

/// `REQUEST_AVAILABLE_CAPABILITIES_MANUAL_SENSOR`.
const CAPABILITY_MANUAL_SENSOR: u32 = 1;

/// Capability names accepted instead of their integer values (`CameraMetadata`
/// `REQUEST_AVAILABLE_CAPABILITIES_*`, with or without the prefix).
const CAPABILITY_NAMES: [(&str, u32); 19] = [
    ("BACKWARD_COMPATIBLE", 0),
    ("MANUAL_SENSOR", 1),
    ("MANUAL_POST_PROCESSING", 2),
    ("RAW", 3),
    ("PRIVATE_REPROCESSING", 4),
    ("READ_SENSOR_SETTINGS", 5),
    ("BURST_CAPTURE", 6),
    ("YUV_REPROCESSING", 7),
    ("DEPTH_OUTPUT", 8),
    ("CONSTRAINED_HIGH_SPEED_VIDEO", 9),
    ("MOTION_TRACKING", 10),
    ("LOGICAL_MULTI_CAMERA", 11),
    ("MONOCHROME", 12),
    ("SECURE_IMAGE_DATA", 13),
    ("SYSTEM_CAMERA", 14),
    ("OFFLINE_PROCESSING", 15),
    ("ULTRA_HIGH_RESOLUTION_SENSOR", 16),
    ("REMOSAIC_REPROCESSING", 17),
    ("DYNAMIC_RANGE_TEN_BIT", 18),
];

// ---------------------------------------------------------------------------------------------
// Wire form
// ---------------------------------------------------------------------------------------------

/// What the app sends. Camera fields are named after the Camera2 keys they come from.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CaptureRequest {
    pub expected_rpm: ExpectedRpm,
    pub object: ObjectSize,
    /// Identical arms or blades (k-fold symmetry), if known; `arm_count` is its older name.
    #[serde(alias = "arm_count")]
    pub blade_count: Option<u32>,
    pub light: Option<LightInput>,
    /// The size the video will be recorded at (default 1920×1080).
    pub video_size: Option<VideoSize>,
    /// The largest acceptable rim blur; when given it is a requirement, otherwise a 2 px target.
    pub max_blur_px: Option<f64>,
    pub camera: CameraCapabilities,
}

/// `{"min", "max"}`, or `[min, max]` as the upload metadata once spelled it.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(from = "ExpectedRpmWire")]
pub struct ExpectedRpm {
    pub min: f64,
    pub max: f64,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum ExpectedRpmWire {
    Named(NamedBounds),
    Pair([f64; 2]),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NamedBounds {
    min: f64,
    max: f64,
}

impl From<ExpectedRpmWire> for ExpectedRpm {
    fn from(wire: ExpectedRpmWire) -> Self {
        match wire {
            ExpectedRpmWire::Named(NamedBounds { min, max })
            | ExpectedRpmWire::Pair([min, max]) => Self { min, max },
        }
    }
}

/// The object's size in the picture: either its radius in pixels (at `at_width`×`at_height`,
/// default the recording size) or its diameter as a fraction of the frame's shorter side.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSize {
    pub radius_px: Option<f64>,
    pub at_width: Option<u32>,
    pub at_height: Option<u32>,
    pub diameter_fraction: Option<f64>,
}

/// One of: an illuminance, a qualitative level, or the exposure the camera's own auto-exposure
/// chose for the scene (`CaptureResult` `SENSOR_EXPOSURE_TIME` and `SENSOR_SENSITIVITY`).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightInput {
    pub lux: Option<f64>,
    pub level: Option<LightLevel>,
    pub auto_exposure_time_ns: Option<u64>,
    pub auto_sensitivity: Option<u32>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LightLevel {
    Dim,
    Indoor,
    BrightIndoor,
    Overcast,
    Daylight,
    DirectSun,
}

impl LightLevel {
    /// A typical illuminance for the level.
    pub fn typical_lux(self) -> f64 {
        match self {
            Self::Dim => 50.0,
            Self::Indoor => 300.0,
            Self::BrightIndoor => 1000.0,
            Self::Overcast => 5000.0,
            Self::Daylight => 20_000.0,
            Self::DirectSun => 100_000.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VideoSize {
    pub width: u32,
    pub height: u32,
}

/// The camera's capabilities as `CameraCharacteristics` reports them.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraCapabilities {
    /// `CONTROL_AE_AVAILABLE_TARGET_FPS_RANGES` as `[lower, upper]` pairs.
    pub control_ae_available_target_fps_ranges: Vec<[u32; 2]>,
    /// `StreamConfigurationMap.getHighSpeedVideoFpsRanges()`, for a constrained high-speed
    /// session (no manual exposure there).
    #[serde(default)]
    pub high_speed_video_fps_ranges: Vec<[u32; 2]>,
    /// `SENSOR_INFO_EXPOSURE_TIME_RANGE` in nanoseconds; needed with manual sensor control.
    pub sensor_info_exposure_time_range: Option<[u64; 2]>,
    /// `SENSOR_INFO_SENSITIVITY_RANGE` (ISO); needed with manual sensor control.
    pub sensor_info_sensitivity_range: Option<[u32; 2]>,
    /// `REQUEST_AVAILABLE_CAPABILITIES`: integer values or their names.
    pub request_available_capabilities: Vec<Capability>,
    /// `LENS_INFO_AVAILABLE_APERTURES` (f-numbers).
    pub lens_info_available_apertures: Option<Vec<f64>>,
}

/// One `REQUEST_AVAILABLE_CAPABILITIES` entry: the integer Android reports, or its name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Capability {
    Value(u32),
    Name(String),
}

impl<'de> Deserialize<'de> for Capability {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct CapabilityVisitor;

        impl serde::de::Visitor<'_> for CapabilityVisitor {
            type Value = Capability;

            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(
                    "a capability as its integer value or its name (e.g. 1 or \"MANUAL_SENSOR\")",
                )
            }

            fn visit_u64<E: serde::de::Error>(self, value: u64) -> Result<Capability, E> {
                u32::try_from(value)
                    .map(Capability::Value)
                    .map_err(|_| E::invalid_value(serde::de::Unexpected::Unsigned(value), &self))
            }

            fn visit_str<E: serde::de::Error>(self, value: &str) -> Result<Capability, E> {
                Ok(Capability::Name(value.to_owned()))
            }
        }

        deserializer.deserialize_any(CapabilityVisitor)
    }
}

// ---------------------------------------------------------------------------------------------
// Checked form
// ---------------------------------------------------------------------------------------------

/// An invalid request field.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    /// Dotted path of the field, e.g. `camera.sensor_info_exposure_time_range`.
    pub field: String,
    pub message: String,
}

fn field_error(field: impl Into<String>, message: impl Into<String>) -> FieldError {
    FieldError {
        field: field.into(),
        message: message.into(),
    }
}

/// Where the right brightness comes from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Light {
    /// ISO·seconds the camera's auto-exposure chose for the scene.
    Metered {
        iso_seconds: f64,
    },
    Lux(f64),
    Level(LightLevel),
    Unknown,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FpsRange {
    pub min: u32,
    pub max: u32,
}

/// Manual sensor control and its ranges.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ManualSensor {
    pub exposure_ns: (u64, u64),
    pub iso: (u32, u32),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    pub regular_fps: Vec<FpsRange>,
    pub high_speed_fps: Vec<FpsRange>,
    pub manual: Option<ManualSensor>,
    pub f_number: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ValidRequest {
    pub rpm: RpmRange,
    /// Object radius in pixels of the recorded video.
    pub radius_px: f64,
    pub video: (u32, u32),
    pub blade_count: Option<u32>,
    pub light: Light,
    pub max_blur_px: f64,
    /// True when the caller set the blur limit, which makes it a requirement.
    pub blur_limit_required: bool,
    pub camera: Camera,
}

/// Checks a request and converts it to domain values.
pub fn parse(request: &CaptureRequest) -> Result<ValidRequest, FieldError> {
    let ExpectedRpm { min, max } = request.expected_rpm;
    let rpm = RpmRange::new(min, max).map_err(|message| field_error("expected_rpm", message))?;

    let video = match request.video_size {
        Some(size) => {
            check_frame_size("video_size", size.width, size.height)?;
            (size.width, size.height)
        }
        None => DEFAULT_VIDEO_SIZE,
    };
    let radius_px = parse_object(&request.object, video)?;

    if let Some(arms) = request.blade_count
        && !(1..=360).contains(&arms)
    {
        return Err(field_error("blade_count", "must be between 1 and 360"));
    }

    let light = match &request.light {
        Some(light) => parse_light(light)?,
        None => Light::Unknown,
    };

    let max_blur_px = match request.max_blur_px {
        Some(px) if px.is_finite() && px > 0.0 && px <= 1000.0 => px,
        Some(_) => {
            return Err(field_error(
                "max_blur_px",
                "must be a number of pixels above 0 and at most 1000",
            ));
        }
        None => DEFAULT_MAX_BLUR_PX,
    };

    Ok(ValidRequest {
        rpm,
        radius_px,
        video,
        blade_count: request.blade_count,
        light,
        max_blur_px,
        blur_limit_required: request.max_blur_px.is_some(),
        camera: parse_camera(&request.camera)?,
    })
}

fn check_frame_size(field: &str, width: u32, height: u32) -> Result<(), FieldError> {
    for (name, value) in [("width", width), ("height", height)] {
        if !(16..=16384).contains(&value) {
            return Err(field_error(
                format!("{field}.{name}"),
                "must be between 16 and 16384 pixels",
            ));
        }
    }
    Ok(())
}

/// The object's radius in pixels of the recorded video.
fn parse_object(object: &ObjectSize, video: (u32, u32)) -> Result<f64, FieldError> {
    let video_short = f64::from(video.0.min(video.1));
    let video_long = f64::from(video.0.max(video.1));
    let radius = match (object.radius_px, object.diameter_fraction) {
        (Some(_), Some(_)) | (None, None) => {
            return Err(field_error(
                "object",
                "give exactly one of radius_px and diameter_fraction",
            ));
        }
        (None, Some(fraction)) => {
            if object.at_width.is_some() || object.at_height.is_some() {
                return Err(field_error(
                    "object",
                    "at_width and at_height go with radius_px, not diameter_fraction",
                ));
            }
            if !(fraction.is_finite() && fraction > 0.0 && fraction <= 1.0) {
                return Err(field_error(
                    "object.diameter_fraction",
                    "must be above 0 and at most 1 (the whole shorter side of the frame)",
                ));
            }
            fraction * video_short / 2.0
        }
        (Some(radius), None) => {
            if !(radius.is_finite() && radius > 0.0) {
                return Err(field_error("object.radius_px", "must be a positive number"));
            }
            // A radius measured at another resolution (say, on the preview) scales with the
            // shorter side, which is the same field of view for the same aspect ratio.
            let (at_short, at_long) = match (object.at_width, object.at_height) {
                (Some(w), Some(h)) => {
                    check_frame_size("object", w, h)?;
                    (f64::from(w.min(h)), f64::from(w.max(h)))
                }
                (None, None) => (video_short, video_long),
                _ => {
                    return Err(field_error(
                        "object",
                        "give both at_width and at_height, or neither",
                    ));
                }
            };
            if 2.0 * radius > at_long {
                return Err(field_error(
                    "object.radius_px",
                    format!(
                        "a {radius} px radius does not fit in a frame {at_long:.0} px long: the \
                         whole object must be in the picture"
                    ),
                ));
            }
            radius * video_short / at_short
        }
    };
    Ok(radius)
}

fn parse_light(light: &LightInput) -> Result<Light, FieldError> {
    let metered = match (light.auto_exposure_time_ns, light.auto_sensitivity) {
        (Some(ns), Some(iso)) => {
            if ns == 0 || ns > 10_000_000_000 {
                return Err(field_error(
                    "light.auto_exposure_time_ns",
                    "must be between 1 ns and 10 s",
                ));
            }
            if iso == 0 {
                return Err(field_error("light.auto_sensitivity", "must be positive"));
            }
            Some(Light::Metered {
                iso_seconds: f64::from(iso) * ns as f64 * 1e-9,
            })
        }
        (None, None) => None,
        _ => {
            return Err(field_error(
                "light",
                "auto_exposure_time_ns and auto_sensitivity go together",
            ));
        }
    };
    let lux = match light.lux {
        Some(lux) if lux.is_finite() && lux > 0.0 && lux <= 200_000.0 => Some(Light::Lux(lux)),
        Some(_) => {
            return Err(field_error(
                "light.lux",
                "must be above 0 and at most 200000 (direct sunlight is about 100000)",
            ));
        }
        None => None,
    };
    let given: Vec<Light> = [metered, lux, light.level.map(Light::Level)]
        .into_iter()
        .flatten()
        .collect();
    match given.as_slice() {
        [one] => Ok(*one),
        [] => Err(field_error(
            "light",
            "give one of lux, level, or auto_exposure_time_ns with auto_sensitivity",
        )),
        _ => Err(field_error(
            "light",
            "give only one of lux, level, or auto_exposure_time_ns with auto_sensitivity",
        )),
    }
}

fn parse_fps_ranges(field: &str, pairs: &[[u32; 2]]) -> Result<Vec<FpsRange>, FieldError> {
    pairs
        .iter()
        .enumerate()
        .map(|(i, &[min, max])| {
            if min == 0 || min > max || max > 1000 {
                Err(field_error(
                    format!("{field}[{i}]"),
                    format!(
                        "[{min}, {max}] is not a frame-rate range: need 1 ≤ lower ≤ upper ≤ 1000"
                    ),
                ))
            } else {
                Ok(FpsRange { min, max })
            }
        })
        .collect()
}

fn capability_value(field: &str, capability: &Capability) -> Result<u32, FieldError> {
    match capability {
        Capability::Value(value) => Ok(*value),
        Capability::Name(name) => {
            let upper = name.to_ascii_uppercase();
            let bare = upper
                .strip_prefix("REQUEST_AVAILABLE_CAPABILITIES_")
                .unwrap_or(&upper);
            CAPABILITY_NAMES
                .iter()
                .find(|(known, _)| *known == bare)
                .map(|&(_, value)| value)
                .ok_or_else(|| {
                    field_error(
                        field,
                        format!("unknown capability {name:?}: send its integer value instead"),
                    )
                })
        }
    }
}

fn parse_camera(camera: &CameraCapabilities) -> Result<Camera, FieldError> {
    const FIELD: &str = "camera";
    let regular_fps = parse_fps_ranges(
        "camera.control_ae_available_target_fps_ranges",
        &camera.control_ae_available_target_fps_ranges,
    )?;
    if regular_fps.is_empty() {
        return Err(field_error(
            "camera.control_ae_available_target_fps_ranges",
            "must list at least one range",
        ));
    }
    let high_speed_fps = parse_fps_ranges(
        "camera.high_speed_video_fps_ranges",
        &camera.high_speed_video_fps_ranges,
    )?;

    let mut manual_capable = false;
    for (i, capability) in camera.request_available_capabilities.iter().enumerate() {
        let field = format!("{FIELD}.request_available_capabilities[{i}]");
        manual_capable |= capability_value(&field, capability)? == CAPABILITY_MANUAL_SENSOR;
    }
    let manual = if manual_capable {
        let exposure = camera.sensor_info_exposure_time_range.ok_or_else(|| {
            field_error(
                "camera.sensor_info_exposure_time_range",
                "required when the camera reports MANUAL_SENSOR",
            )
        })?;
        if exposure[0] == 0 || exposure[0] > exposure[1] {
            return Err(field_error(
                "camera.sensor_info_exposure_time_range",
                "need 0 < shortest ≤ longest (nanoseconds)",
            ));
        }
        let iso = camera.sensor_info_sensitivity_range.ok_or_else(|| {
            field_error(
                "camera.sensor_info_sensitivity_range",
                "required when the camera reports MANUAL_SENSOR",
            )
        })?;
        if iso[0] == 0 || iso[0] > iso[1] {
            return Err(field_error(
                "camera.sensor_info_sensitivity_range",
                "need 0 < lowest ≤ highest ISO",
            ));
        }
        Some(ManualSensor {
            exposure_ns: (exposure[0], exposure[1]),
            iso: (iso[0], iso[1]),
        })
    } else {
        None
    };

    let f_number = match &camera.lens_info_available_apertures {
        Some(apertures) => {
            if apertures.is_empty() || apertures.iter().any(|f| !(f.is_finite() && *f >= 0.5)) {
                return Err(field_error(
                    "camera.lens_info_available_apertures",
                    "must list f-numbers of at least 0.5",
                ));
            }
            // The widest aperture lets in the most light for a short exposure.
            apertures.iter().copied().fold(f64::INFINITY, f64::min)
        }
        None => DEFAULT_F_NUMBER,
    };

    Ok(Camera {
        regular_fps,
        high_speed_fps,
        manual,
        f_number,
    })
}

// ---------------------------------------------------------------------------------------------
// Profile
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SessionKind {
    /// `CameraDevice.createCaptureSession` with `SESSION_REGULAR`.
    Regular,
    /// `SESSION_HIGH_SPEED`: only a few 3A controls are honoured, exposure stays automatic.
    ConstrainedHighSpeed,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum FocusMode {
    /// Focus once on the object (`CONTROL_AF_TRIGGER_START`), then hold the lens there.
    AutoOnceThenLocked,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SpeedLimit {
    Aliasing,
    MotionBlur,
}

/// One `CaptureRequest` key and the value to set. `value` is what the Java setter takes:
/// an integer (`Integer`/`Long`), a boolean, or `[lower, upper]` for a `Range<Integer>`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Camera2Setting {
    pub key: &'static str,
    pub value: Value,
    /// The `CameraMetadata` constant the value stands for, for enumerated keys.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub constant: Option<&'static str>,
}

fn setting(key: &'static str, value: Value, constant: Option<&'static str>) -> Camera2Setting {
    Camera2Setting {
        key,
        value,
        constant,
    }
}

/// The speeds a profile can measure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MeasurableRange {
    /// The slowest speed the recommended clip length is sized for (slower needs a longer clip).
    pub min_rpm: f64,
    /// The fastest measurable speed: the lower of the aliasing and blur limits.
    pub max_rpm: f64,
    pub limited_by: SpeedLimit,
    /// Aliasing limit at the profile's frame rate for the object as it will be filmed (with one
    /// arm marked when `mark_one_arm` is set).
    pub aliasing_max_rpm: f64,
    /// Aliasing limit if the arms stay identical; only for objects with more than one arm.
    pub symmetric_aliasing_max_rpm: Option<f64>,
    /// Speed at which the rim blur reaches the limit. With automatic exposure it is computed
    /// for the longest exposure auto-exposure may pick (one frame, or less when the light and
    /// ISO range are known), so the true limit is at least this.
    pub blur_max_rpm: f64,
}

/// What the profile does to the fastest expected speed.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AtMaxRpm {
    pub rpm: f64,
    /// Rim blur at that speed; an upper bound when exposure is automatic.
    pub rim_blur_px: f64,
    pub rim_blur_is_upper_bound: bool,
    pub rotation_per_frame_deg: f64,
}

/// The recommended way to film.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaptureProfile {
    pub session: SessionKind,
    /// The frame rate all limits are computed for: the fixed rate, or with automatic exposure
    /// over a variable range, the range's lower bound (the rate it may fall to).
    pub fps: u32,
    /// The `CONTROL_AE_TARGET_FPS_RANGE` to request.
    pub fps_range: [u32; 2],
    /// `SENSOR_FRAME_DURATION` with manual exposure.
    pub frame_duration_ns: Option<u64>,
    pub manual_exposure: bool,
    pub exposure_ns: Option<u64>,
    /// The exposure as a shutter speed, e.g. `1/4189 s`.
    pub shutter: Option<String>,
    pub iso: Option<u32>,
    /// log2(achieved / correct brightness): 0 on target, −1 half as bright. Unknown (null) with
    /// automatic exposure.
    pub brightness_stops: Option<f64>,
    pub focus_mode: FocusMode,
    pub ae_locked: bool,
    pub af_locked: bool,
    pub awb_locked: bool,
    pub video_stabilization: bool,
    /// Put a sticker on one arm so the object is no longer symmetric (raises the aliasing limit).
    pub mark_one_arm: bool,
    /// Keys for the repeating recording request.
    pub capture_request: Vec<Camera2Setting>,
    /// Keys for one request sent before recording starts (focus on the object).
    pub before_recording: Vec<Camera2Setting>,
    pub measurable: MeasurableRange,
    pub at_max_rpm: AtMaxRpm,
    pub clip: ClipRequirement,
    pub warnings: Vec<CaptureWarning>,
}

/// One reason a request cannot be met.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Reason {
    /// `frame_rate_too_low` or `motion_blur_unavoidable`.
    pub code: &'static str,
    /// The request field the reason is about.
    pub field: &'static str,
    pub message: String,
}

/// The request cannot be met by this camera.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Infeasible {
    pub reasons: Vec<Reason>,
}

impl fmt::Display for Infeasible {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let messages: Vec<&str> = self.reasons.iter().map(|r| r.message.as_str()).collect();
        f.write_str(&messages.join(" "))
    }
}

impl std::error::Error for Infeasible {}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GuidanceError {
    #[error("{0}")]
    Invalid(#[from] FieldError),
    #[error("{0}")]
    Infeasible(#[from] Infeasible),
}

impl GuidanceError {
    pub fn code(&self) -> &'static str {
        match self {
            Self::Invalid(_) => "invalid_field",
            Self::Infeasible(_) => "capture_infeasible",
        }
    }
}

/// Parses and plans in one go.
pub fn recommend(request: &CaptureRequest) -> Result<CaptureProfile, GuidanceError> {
    Ok(plan(&parse(request)?)?)
}

/// A session and frame-rate range the profile could use.
#[derive(Debug, Clone, Copy)]
struct SessionChoice {
    kind: SessionKind,
    range: FpsRange,
    /// Manual exposure: the frame rate is fixed by `SENSOR_FRAME_DURATION` at the upper bound.
    manual: Option<ManualSensor>,
    mark_one_arm: bool,
}

impl SessionChoice {
    fn fps(&self) -> u32 {
        if self.manual.is_some() {
            self.range.max
        } else {
            self.range.min
        }
    }
}

/// The best range of a session: the highest usable frame rate, then the highest upper bound,
/// then a fixed range over a variable one.
fn best_range(ranges: &[FpsRange], manual: bool) -> Option<FpsRange> {
    ranges.iter().copied().max_by_key(|r| {
        let usable = if manual { r.max } else { r.min };
        (usable, r.max, r.min)
    })
}

/// Picks the session in order of preference; `None` when nothing covers `max_rpm`.
fn choose_session(request: &ValidRequest) -> Option<SessionChoice> {
    let camera = &request.camera;
    let arms = request.blade_count.unwrap_or(1);
    let mut candidates = Vec::new();
    if let Some(range) = best_range(&camera.regular_fps, camera.manual.is_some()) {
        candidates.push((SessionKind::Regular, range, camera.manual));
    }
    if let Some(range) = best_range(&camera.high_speed_fps, false) {
        candidates.push((SessionKind::ConstrainedHighSpeed, range, None));
    }
    for (kind, range, manual) in candidates {
        let choice = |mark_one_arm| SessionChoice {
            kind,
            range,
            manual,
            mark_one_arm,
        };
        let fps = f64::from(choice(false).fps());
        if request.rpm.hi < aliasing_limit_rpm(fps, arms) {
            return Some(choice(false));
        }
        if arms > 1 && request.rpm.hi < aliasing_limit_rpm(fps, 1) {
            return Some(choice(true));
        }
    }
    None
}

/// The longest exposure auto-exposure may pick: one frame time, or when the light and the ISO
/// range are known, the exposure a correct picture needs at the lowest ISO (auto-exposure
/// lengthens the exposure only while the picture is too dark).
fn longest_auto_exposure_s(request: &ValidRequest, fps: f64) -> f64 {
    let frame_s = 1.0 / fps;
    match (request.light, request.camera.manual) {
        (Light::Unknown, _) | (_, None) => frame_s,
        (light, Some(sensor)) => {
            let (reference, _) = light_reference(light, request.camera.f_number);
            frame_s.min(reference / f64::from(sensor.iso.0))
        }
    }
}

/// The fastest frame rate the camera offers in any session (for messages).
fn fastest_fps(camera: &Camera) -> u32 {
    camera
        .regular_fps
        .iter()
        .chain(&camera.high_speed_fps)
        .map(|r| r.max)
        .max()
        .unwrap_or(0)
}

/// The ISO·seconds that expose the scene correctly, and the scene's illuminance (lux).
fn light_reference(light: Light, f_number: f64) -> (f64, f64) {
    let from_lux = |lux: f64| (iso_seconds_for_lux(lux, f_number), lux);
    match light {
        Light::Metered { iso_seconds } => {
            (iso_seconds, lux_for_exposure(1.0, iso_seconds, f_number))
        }
        Light::Lux(lux) => from_lux(lux),
        Light::Level(level) => from_lux(level.typical_lux()),
        Light::Unknown => from_lux(LightLevel::Indoor.typical_lux()),
    }
}

fn shutter_text(exposure_ns: u64) -> String {
    format!("1/{:.0} s", 1e9 / exposure_ns as f64)
}

/// Manual exposure settings and their consequences.
struct ManualExposure {
    exposure_s: f64,
    exposure_ns: u64,
    iso: u32,
    stops: f64,
}

fn choose_manual_exposure(
    request: &ValidRequest,
    sensor: ManualSensor,
    fps: f64,
    warnings: &mut Vec<CaptureWarning>,
) -> ManualExposure {
    let (shortest_ns, longest_ns) = sensor.exposure_ns;
    let shortest_s = shortest_ns as f64 * 1e-9;
    let frame_s = 1.0 / fps;
    let longest_s = (longest_ns as f64 * 1e-9).min(frame_s);
    let max_rpm = request.rpm.hi;
    let blur_exposure_s = max_exposure_for_blur_s(request.radius_px, max_rpm, request.max_blur_px);
    let mut exposure_s = blur_exposure_s.min(longest_s).max(shortest_s);

    let (reference, _) = light_reference(request.light, request.camera.f_number);
    let iso_range = (f64::from(sensor.iso.0), f64::from(sensor.iso.1));
    let mut choice = balance_iso(reference, exposure_s, iso_range);
    if choice.stops > 0.0 {
        // Too bright even at the lowest ISO: a shorter exposure fixes it and blurs less.
        exposure_s = (reference / iso_range.0).max(shortest_s);
        choice = balance_iso(reference, exposure_s, iso_range);
    }
    let exposure_ns = ((exposure_s * 1e9).floor() as u64).clamp(shortest_ns, longest_ns);
    let exposure_s = exposure_ns as f64 * 1e-9;
    let iso = (choice.iso.round() as u32).clamp(sensor.iso.0, sensor.iso.1);
    let stops = (f64::from(iso) * exposure_s / reference).log2();

    if exposure_s > blur_exposure_s * (1.0 + 1e-9) {
        let blur = rim_blur_px(request.radius_px, max_rpm, exposure_s);
        warnings.push(CaptureWarning::new(
            WarningCode::MotionBlurRisk,
            format!(
                "Even the shortest exposure this camera allows ({}) smears the rim by {blur:.1} px \
                 at {max_rpm:.0} RPM, more than the {:.1} px limit; film the object smaller in \
                 the frame or expect a less precise result at the top of the range.",
                shutter_text(shortest_ns),
                request.max_blur_px
            ),
        ));
    }
    if stops < -BRIGHTNESS_TOLERANCE_STOPS {
        let lux_needed = lux_for_exposure(f64::from(iso), exposure_s, request.camera.f_number);
        warnings.push(CaptureWarning::new(
            WarningCode::Underexposed,
            format!(
                "At {} and ISO {iso} (the highest) the picture is {:.1} stops too dark: add \
                 light (about {lux_needed:.0} lux on the object) rather than lengthening the \
                 exposure, which would blur the rim.",
                shutter_text(exposure_ns),
                -stops
            ),
        ));
    } else if stops > BRIGHTNESS_TOLERANCE_STOPS {
        warnings.push(CaptureWarning::new(
            WarningCode::Overexposed,
            format!(
                "Even at {} and ISO {iso} (the lowest) the picture is {stops:.1} stops too \
                 bright: reduce the light or use a neutral-density filter.",
                shutter_text(exposure_ns)
            ),
        ));
    }
    ManualExposure {
        exposure_s,
        exposure_ns,
        iso,
        stops,
    }
}

fn capture_settings(
    session: &SessionChoice,
    exposure: Option<&ManualExposure>,
    frame_duration_ns: Option<u64>,
) -> Vec<Camera2Setting> {
    let range = json!([session.range.min, session.range.max]);
    let mut settings = Vec::new();
    if session.kind == SessionKind::Regular {
        settings.push(setting("CONTROL_MODE", json!(1), Some("CONTROL_MODE_AUTO")));
    }
    match (exposure, frame_duration_ns) {
        (Some(exposure), Some(frame_duration_ns)) => settings.extend([
            setting("CONTROL_AE_MODE", json!(0), Some("CONTROL_AE_MODE_OFF")),
            setting("SENSOR_EXPOSURE_TIME", json!(exposure.exposure_ns), None),
            setting("SENSOR_SENSITIVITY", json!(exposure.iso), None),
            setting("SENSOR_FRAME_DURATION", json!(frame_duration_ns), None),
            setting("CONTROL_AE_TARGET_FPS_RANGE", range, None),
        ]),
        _ => {
            if session.kind == SessionKind::Regular {
                settings.push(setting(
                    "CONTROL_AE_MODE",
                    json!(1),
                    Some("CONTROL_AE_MODE_ON"),
                ));
            }
            settings.extend([
                setting("CONTROL_AE_TARGET_FPS_RANGE", range, None),
                setting("CONTROL_AE_LOCK", json!(true), None),
            ]);
        }
    }
    if session.kind == SessionKind::Regular {
        settings.extend([
            setting("CONTROL_AF_MODE", json!(1), Some("CONTROL_AF_MODE_AUTO")),
            setting("CONTROL_AWB_MODE", json!(1), Some("CONTROL_AWB_MODE_AUTO")),
        ]);
    }
    settings.push(setting("CONTROL_AWB_LOCK", json!(true), None));
    if session.kind == SessionKind::Regular {
        // Electronic stabilisation warps and crops each frame differently: the object's
        // geometry would move with the stabiliser rather than with the object.
        settings.push(setting(
            "CONTROL_VIDEO_STABILIZATION_MODE",
            json!(0),
            Some("CONTROL_VIDEO_STABILIZATION_MODE_OFF"),
        ));
    }
    settings
}

/// Turns a checked request into a profile, or the reasons it cannot be met.
pub fn plan(request: &ValidRequest) -> Result<CaptureProfile, Infeasible> {
    let max_rpm = request.rpm.hi;
    let arms = request.blade_count.unwrap_or(1);
    let radius = request.radius_px;
    let Some(session) = choose_session(request) else {
        return Err(Infeasible {
            reasons: infeasible_reasons(request),
        });
    };
    if let Some(reason) = required_blur_reason(request, Some(&session)) {
        return Err(Infeasible {
            reasons: vec![reason],
        });
    }
    let fps_u32 = session.fps();
    let fps = f64::from(fps_u32);
    let mut warnings = Vec::new();

    if request.blade_count.is_none() {
        warnings.push(CaptureWarning::new(
            WarningCode::ArmCountUnknown,
            format!(
                "The number of identical arms is not known, so the limits assume an object \
                 without symmetry. An object with k identical arms looks the same every 360°/k \
                 and aliases from {:.0}/k RPM at {fps_u32} fps: give blade_count, or mark one arm.",
                aliasing_limit_rpm(fps, 1)
            ),
        ));
    }
    if session.mark_one_arm {
        let symmetric_limit = aliasing_limit_rpm(fps, arms);
        let apparent = apparent_rpm(max_rpm, fps, arms);
        let looks_like = if apparent.abs() < 0.5 {
            "standing still".to_owned()
        } else if apparent < 0.0 {
            format!("{:.0} RPM turning backwards", -apparent)
        } else {
            format!("{apparent:.0} RPM")
        };
        warnings.push(CaptureWarning::new(
            WarningCode::AliasingRisk,
            format!(
                "A {arms}-arm object looks the same every {:.0}°, so at {fps_u32} fps speeds from \
                 {symmetric_limit:.0} RPM alias ({max_rpm:.0} RPM would look like {looks_like}). \
                 Mark one arm (a sticker) so the object is no longer symmetric: the limit is \
                 then {:.0} RPM.",
                360.0 / f64::from(arms),
                aliasing_limit_rpm(fps, 1)
            ),
        ));
    }

    let (exposure, frame_duration_ns) = match session.manual {
        Some(sensor) => {
            let exposure = choose_manual_exposure(request, sensor, fps, &mut warnings);
            (Some(exposure), Some((1e9 / fps).round() as u64))
        }
        None => {
            warnings.push(CaptureWarning::new(
                WarningCode::ManualExposureUnavailable,
                match session.kind {
                    SessionKind::Regular => "This camera does not offer manual sensor control \
                        (MANUAL_SENSOR): exposure is left to auto-exposure and locked, so the \
                        rim blur cannot be set. Light the object brightly so auto-exposure picks \
                        a short exposure."
                        .to_owned(),
                    SessionKind::ConstrainedHighSpeed => format!(
                        "Only the constrained high-speed session ({fps_u32} fps) is fast enough, \
                         and it ignores manual exposure: exposure is left to auto-exposure and \
                         locked, so the rim blur cannot be set. Light the object brightly so \
                         auto-exposure picks a short exposure."
                    ),
                },
            ));
            (None, None)
        }
    };
    if request.light == Light::Unknown {
        warnings.push(CaptureWarning::new(
            WarningCode::LightLevelUnknown,
            "No light level was given; the ISO assumes ordinary indoor light (300 lux). Send \
             the exposure the camera's auto-exposure picks for the scene for a better figure.",
        ));
    }

    let blur_exposure_s = match &exposure {
        Some(exposure) => exposure.exposure_s,
        None => longest_auto_exposure_s(request, fps),
    };
    let blur_at_max = rim_blur_px(radius, max_rpm, blur_exposure_s);
    let blur_max_rpm = max_rpm_for_blur(radius, blur_exposure_s, request.max_blur_px);
    if exposure.is_none() && blur_at_max > request.max_blur_px {
        warnings.push(CaptureWarning::new(
            WarningCode::MotionBlurRisk,
            format!(
                "Auto-exposure may expose for up to {} (one frame, or what the lowest ISO needs \
                 in this light): the rim then smears by up to {blur_at_max:.1} px at \
                 {max_rpm:.0} RPM, and the {:.1} px limit holds only up to {blur_max_rpm:.0} RPM. \
                 More light lets auto-exposure pick a shorter exposure.",
                shutter_text((blur_exposure_s * 1e9).round() as u64),
                request.max_blur_px
            ),
        ));
    }
    if let Some(exposure) = &exposure {
        let (_, scene_lux) = light_reference(request.light, request.camera.f_number);
        if exposure.exposure_s < FLICKER_EXPOSURE_S && scene_lux < DAYLIGHT_LUX {
            warnings.push(CaptureWarning::new(
                WarningCode::LightFlickerRisk,
                format!(
                    "Lamps on mains power flicker at 100 or 120 Hz; at {} frames can differ in \
                     brightness or show moving bands. Prefer daylight or flicker-free (DC) lights.",
                    shutter_text(exposure.exposure_ns)
                ),
            ));
        }
    }

    if let Some(warning) = object_too_small(radius, request.video.0, request.video.1) {
        warnings.push(warning);
    }
    if fps < LOW_FRAME_RATE_FPS {
        warnings.push(low_frame_rate_warning(fps));
    }

    let min_rpm = super::planning_rpm(request.rpm.lo);
    let clip = physics::min_clip(min_rpm, fps, &CLIP_GOAL);
    if let Some(warning) = clip_limits_warning(&clip, min_rpm) {
        warnings.push(warning);
    }

    let aliasing_max_rpm = aliasing_limit_rpm(fps, if session.mark_one_arm { 1 } else { arms });
    let (max_measurable, limited_by) = if blur_max_rpm < aliasing_max_rpm {
        (blur_max_rpm, SpeedLimit::MotionBlur)
    } else {
        (aliasing_max_rpm, SpeedLimit::Aliasing)
    };

    Ok(CaptureProfile {
        session: session.kind,
        fps: fps_u32,
        fps_range: [session.range.min, session.range.max],
        frame_duration_ns,
        manual_exposure: exposure.is_some(),
        exposure_ns: exposure.as_ref().map(|e| e.exposure_ns),
        shutter: exposure.as_ref().map(|e| shutter_text(e.exposure_ns)),
        iso: exposure.as_ref().map(|e| e.iso),
        brightness_stops: exposure.as_ref().map(|e| e.stops),
        focus_mode: FocusMode::AutoOnceThenLocked,
        ae_locked: true,
        af_locked: true,
        awb_locked: true,
        video_stabilization: false,
        mark_one_arm: session.mark_one_arm,
        capture_request: capture_settings(&session, exposure.as_ref(), frame_duration_ns),
        before_recording: vec![setting(
            "CONTROL_AF_TRIGGER",
            json!(1),
            Some("CONTROL_AF_TRIGGER_START"),
        )],
        measurable: MeasurableRange {
            min_rpm,
            max_rpm: max_measurable,
            limited_by,
            aliasing_max_rpm,
            symmetric_aliasing_max_rpm: (arms > 1).then(|| aliasing_limit_rpm(fps, arms)),
            blur_max_rpm,
        },
        at_max_rpm: AtMaxRpm {
            rpm: max_rpm,
            rim_blur_px: blur_at_max,
            rim_blur_is_upper_bound: exposure.is_none(),
            rotation_per_frame_deg: rotation_per_frame_deg(max_rpm, fps),
        },
        clip,
        warnings,
    })
}

/// Why no session covers the request (called when [`choose_session`] found none).
fn infeasible_reasons(request: &ValidRequest) -> Vec<Reason> {
    let max_rpm = request.rpm.hi;
    let arms = request.blade_count.unwrap_or(1);
    let fastest = fastest_fps(&request.camera);
    // The aliasing limit is strict: fps must exceed rpm/30 (times k for a symmetric object).
    let needed_fps = |k: u32| (max_rpm * f64::from(k) / 30.0).floor() + 1.0;
    let object = if arms > 1 {
        format!(
            "a {arms}-arm object needs at least {:.0} fps as it is, or {:.0} fps with one arm \
             marked",
            needed_fps(arms),
            needed_fps(1)
        )
    } else {
        format!("it needs at least {:.0} fps", needed_fps(1))
    };
    let mut reasons = vec![Reason {
        code: "frame_rate_too_low",
        field: "expected_rpm.max",
        message: format!(
            "{max_rpm:.0} RPM cannot be measured without aliasing: {object}, and this camera \
             offers at most {fastest} fps, where the limit is {:.0} RPM{}.",
            aliasing_limit_rpm(f64::from(fastest), 1),
            if arms > 1 {
                format!(
                    " with one arm marked ({:.0} RPM as it is)",
                    aliasing_limit_rpm(f64::from(fastest), arms)
                )
            } else {
                String::new()
            }
        ),
    }];
    reasons.extend(required_blur_reason(request, None));
    reasons
}

/// When the caller required a blur limit, the reason it cannot be met with `session` (or, with
/// no usable session, with the camera's shortest manual exposure).
fn required_blur_reason(request: &ValidRequest, session: Option<&SessionChoice>) -> Option<Reason> {
    if !request.blur_limit_required {
        return None;
    }
    let manual = match session {
        Some(session) => session.manual,
        None => request.camera.manual,
    };
    let (exposure_s, how) = match (manual, session) {
        (Some(sensor), _) => (
            sensor.exposure_ns.0 as f64 * 1e-9,
            "even at the shortest exposure",
        ),
        (None, Some(session)) => (
            longest_auto_exposure_s(request, f64::from(session.fps())),
            "with the automatic exposure the only fast enough session allows, up to",
        ),
        (None, None) => return None,
    };
    let blur = rim_blur_px(request.radius_px, request.rpm.hi, exposure_s);
    (blur > request.max_blur_px).then(|| Reason {
        code: "motion_blur_unavoidable",
        field: "max_blur_px",
        message: format!(
            "At {:.0} RPM the rim of a {:.0} px radius object smears by {blur:.1} px {how} {}, \
             more than the required {:.1} px.",
            request.rpm.hi,
            request.radius_px,
            shutter_text((exposure_s * 1e9).round() as u64),
            request.max_blur_px
        ),
    })
}

/// The warning when an object of this radius (px) covers less of a `width`×`height` frame than
/// the method needs; none for a frame without a size.
pub(super) fn object_too_small(radius: f64, width: u32, height: u32) -> Option<CaptureWarning> {
    if width == 0 || height == 0 {
        return None;
    }
    let area_fraction =
        std::f64::consts::PI * radius * radius / (f64::from(width) * f64::from(height));
    (area_fraction < MIN_OBJECT_AREA_FRACTION).then(|| object_too_small_warning(area_fraction))
}

fn object_too_small_warning(area_fraction: f64) -> CaptureWarning {
    CaptureWarning::new(
        WarningCode::ObjectTooSmall,
        format!(
            "The object covers about {:.0} % of the frame; the method needs about {:.0} %. Film \
             closer or zoom in, keeping the whole object in the picture.",
            area_fraction * 100.0,
            MIN_OBJECT_AREA_FRACTION * 100.0
        ),
    )
}

pub(super) fn low_frame_rate_warning(fps: f64) -> CaptureWarning {
    CaptureWarning::new(
        WarningCode::LowFrameRate,
        format!(
            "{fps:.1} fps is below {LOW_FRAME_RATE_FPS:.0} fps: few samples per turn, and speeds \
             from {:.0} RPM alias even for an object without symmetry.",
            aliasing_limit_rpm(fps, 1)
        ),
    )
}

/// A warning when the recommended clip is longer than the service accepts.
fn clip_limits_warning(clip: &ClipRequirement, min_rpm: f64) -> Option<CaptureWarning> {
    let limits = DecodeLimits::default();
    let too_long = clip.min_duration_s > limits.max_duration_s;
    let too_many = clip.min_frames > limits.max_frames as u64;
    (too_long || too_many).then(|| {
        CaptureWarning::new(
            WarningCode::ClipExceedsLimits,
            format!(
                "Measuring {min_rpm:.1} RPM needs {} frames ({:.1} s), more than the service \
                 accepts ({} frames, {:.0} s): raise the expected minimum speed or lower the \
                 frame rate.",
                clip.min_frames, clip.min_duration_s, limits.max_frames, limits.max_duration_s
            ),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A Camera2 description of a phone: regular ranges up to `fps`, 1/15000 s to 1/2 s
    /// exposure, ISO 50–3200, f/1.8, manual sensor control.
    fn phone(fps: u32) -> CameraCapabilities {
        CameraCapabilities {
            control_ae_available_target_fps_ranges: vec![[15, fps], [fps, fps]],
            high_speed_video_fps_ranges: vec![],
            sensor_info_exposure_time_range: Some([66_666, 500_000_000]),
            sensor_info_sensitivity_range: Some([50, 3200]),
            request_available_capabilities: vec![Capability::Value(0), Capability::Value(1)],
            lens_info_available_apertures: Some(vec![1.8]),
        }
    }

    fn request(max_rpm: f64, arms: Option<u32>, camera: CameraCapabilities) -> CaptureRequest {
        CaptureRequest {
            expected_rpm: ExpectedRpm {
                min: 0.0,
                max: max_rpm,
            },
            object: ObjectSize {
                radius_px: Some(400.0),
                at_width: None,
                at_height: None,
                diameter_fraction: None,
            },
            blade_count: arms,
            light: Some(LightInput {
                lux: Some(1000.0),
                level: None,
                auto_exposure_time_ns: None,
                auto_sensitivity: None,
            }),
            video_size: None,
            max_blur_px: None,
            camera,
        }
    }

    fn codes(profile: &CaptureProfile) -> Vec<WarningCode> {
        profile.warnings.iter().map(|w| w.code).collect()
    }

    #[test]
    fn exposure_is_the_longest_that_keeps_the_blur_limit() {
        // r = 400 px, 300 RPM (5 rev/s): rim speed 2π·400·5 = 12 566.4 px/s; 2 px takes
        // 159.155 µs → 159 154 ns (floored so the blur stays ≤ 2 px).
        let profile = recommend(&request(300.0, Some(1), phone(30))).unwrap();
        assert_eq!(profile.session, SessionKind::Regular);
        assert_eq!(profile.fps, 30);
        assert_eq!(profile.fps_range, [30, 30]);
        assert_eq!(profile.frame_duration_ns, Some(33_333_333));
        assert_eq!(profile.exposure_ns, Some(159_154));
        assert!(profile.at_max_rpm.rim_blur_px <= 2.0);
        assert!(profile.at_max_rpm.rim_blur_px > 1.9999);
        // 1000 lux at f/1.8: 250·3.24/1000 = 0.81 ISO·s; at 159.154 µs that is ISO 5089,
        // clamped to 3200: log2(3200·159.154e-6/0.81) = −0.67 stop, within tolerance.
        assert_eq!(profile.iso, Some(3200));
        let stops = profile.brightness_stops.unwrap();
        assert!((stops - (3200.0 * 159_154e-9 / 0.81f64).log2()).abs() < 1e-9);
        assert!(!codes(&profile).contains(&WarningCode::Underexposed));
        // Limits: aliasing 900 RPM at 30 fps; blur limit 300 RPM by construction (a hair above,
        // since the exposure was floored to whole nanoseconds).
        assert_eq!(profile.measurable.aliasing_max_rpm, 900.0);
        assert!((profile.measurable.blur_max_rpm - 300.0).abs() < 0.01);
        assert_eq!(profile.measurable.limited_by, SpeedLimit::MotionBlur);
        assert_eq!(profile.at_max_rpm.rotation_per_frame_deg, 60.0);
    }

    #[test]
    fn bright_light_shortens_the_exposure_at_the_lowest_iso() {
        // Direct sun: 250·3.24/100000 = 8.1e-3 ISO·s; at ISO 50 that is 162 µs, shorter than the
        // 2 px exposure for 100 RPM (r = 400 px: 2/(2π·400·100/60) = 477.5 µs).
        let mut req = request(100.0, Some(1), phone(60));
        req.light = Some(LightInput {
            lux: None,
            level: Some(LightLevel::DirectSun),
            auto_exposure_time_ns: None,
            auto_sensitivity: None,
        });
        let profile = recommend(&req).unwrap();
        assert_eq!(profile.iso, Some(50));
        // 8.1e-3 / 50 = 162 µs, give or take the floor to whole nanoseconds.
        assert!(profile.exposure_ns.unwrap().abs_diff(162_000) <= 1);
        assert!(profile.brightness_stops.unwrap().abs() < 1e-3);
        assert!(!codes(&profile).contains(&WarningCode::LightFlickerRisk));
    }

    #[test]
    fn metered_auto_exposure_sets_the_brightness_reference() {
        // The camera metered 1/100 s at ISO 100 = 1 ISO·s; at the blur exposure for 60 RPM
        // (r = 400 px: 2/(2π·400) = 795.77 µs → 795 774 ns) that needs ISO 1256.6 → 1257.
        let mut req = request(60.0, Some(1), phone(30));
        req.light = Some(LightInput {
            lux: None,
            level: None,
            auto_exposure_time_ns: Some(10_000_000),
            auto_sensitivity: Some(100),
        });
        let profile = recommend(&req).unwrap();
        assert_eq!(profile.exposure_ns, Some(795_774));
        assert_eq!(profile.iso, Some(1257));
    }

    #[test]
    fn symmetric_object_past_its_limit_is_asked_to_mark_an_arm() {
        // The bar: 30 fps, 1/15000 s, 3 arms, up to 400 RPM. As is, 3 arms alias from
        // 300 RPM at 30 fps; one arm marked raises the limit to 900 RPM.
        let profile = recommend(&request(400.0, Some(3), phone(30))).unwrap();
        assert!(profile.mark_one_arm);
        assert_eq!(profile.measurable.aliasing_max_rpm, 900.0);
        assert_eq!(profile.measurable.symmetric_aliasing_max_rpm, Some(300.0));
        let aliasing = profile
            .warnings
            .iter()
            .find(|w| w.code == WarningCode::AliasingRisk)
            .expect("an aliasing warning");
        assert!(
            aliasing.message.contains("like 200 RPM turning backwards"),
            "{}",
            aliasing.message
        );
        // 400 RPM, r = 400 px: 2 px needs 2/(2π·400·400/60) = 119.37 µs ≥ 1/15000 s.
        assert_eq!(profile.exposure_ns, Some(119_366));
        assert!(profile.at_max_rpm.rim_blur_px <= 2.0);
    }

    #[test]
    fn impossible_speed_lists_the_reasons() {
        // 3000 RPM on a 30 fps camera with a 3-arm object: marked it needs 101 fps, as is 301.
        let mut req = request(3000.0, Some(3), phone(30));
        req.max_blur_px = Some(1.0);
        let error = recommend(&req).unwrap_err();
        let GuidanceError::Infeasible(infeasible) = &error else {
            panic!("expected infeasible, got {error:?}");
        };
        assert_eq!(error.code(), "capture_infeasible");
        assert_eq!(infeasible.reasons[0].code, "frame_rate_too_low");
        assert_eq!(infeasible.reasons[0].field, "expected_rpm.max");
        let message = &infeasible.reasons[0].message;
        assert!(message.contains("301 fps"), "{message}");
        assert!(message.contains("101 fps"), "{message}");
        assert!(message.contains("at most 30 fps"), "{message}");
        // And the required 1 px: at 1/15000 s, 2π·400·50/15000 = 8.4 px.
        assert_eq!(infeasible.reasons[1].code, "motion_blur_unavoidable");
        assert!(infeasible.reasons[1].message.contains("8.4 px"));
    }

    #[test]
    fn a_required_blur_limit_out_of_reach_is_refused() {
        // 600 RPM at r = 400 px and the shortest 1/15000 s: 2π·400·10·66 666e-9 = 1.68 px.
        let mut req = request(600.0, Some(1), phone(30));
        req.max_blur_px = Some(1.0);
        let GuidanceError::Infeasible(infeasible) = recommend(&req).unwrap_err() else {
            panic!("expected infeasible");
        };
        assert_eq!(infeasible.reasons.len(), 1);
        assert_eq!(infeasible.reasons[0].code, "motion_blur_unavoidable");
        assert_eq!(infeasible.reasons[0].field, "max_blur_px");
        assert!(infeasible.reasons[0].message.contains("1.7 px"));
        // The same limit as a default target is only a warning.
        req.max_blur_px = None;
        let mut tight = parse(&req).unwrap();
        tight.max_blur_px = 1.0;
        let profile = plan(&tight).unwrap();
        assert_eq!(profile.exposure_ns, Some(66_666));
        assert!(codes(&profile).contains(&WarningCode::MotionBlurRisk));
    }

    #[test]
    fn high_speed_session_is_the_fallback_without_manual_exposure() {
        // 1500 RPM, no symmetry: regular 60 fps covers 1800 RPM → regular wins.
        let mut camera = phone(60);
        camera.high_speed_video_fps_ranges = vec![[30, 240], [240, 240]];
        let regular = recommend(&request(1500.0, Some(1), camera.clone())).unwrap();
        assert_eq!(regular.session, SessionKind::Regular);
        assert_eq!(regular.fps, 60);

        // 3000 RPM needs more than 100 fps: only the high-speed session at 240 fps does it.
        let fast = recommend(&request(3000.0, Some(1), camera)).unwrap();
        assert_eq!(fast.session, SessionKind::ConstrainedHighSpeed);
        assert_eq!(fast.fps, 240);
        assert_eq!(fast.fps_range, [240, 240]);
        assert!(!fast.manual_exposure);
        assert_eq!(fast.exposure_ns, None);
        assert!(codes(&fast).contains(&WarningCode::ManualExposureUnavailable));
        // Worst case one frame: 2π·400·50/240 = 523.6 px of blur at 3000 RPM.
        assert!((fast.at_max_rpm.rim_blur_px - 523.599).abs() < 1e-3);
        assert!(fast.at_max_rpm.rim_blur_is_upper_bound);
        let keys: Vec<&str> = fast.capture_request.iter().map(|s| s.key).collect();
        assert_eq!(
            keys,
            [
                "CONTROL_AE_TARGET_FPS_RANGE",
                "CONTROL_AE_LOCK",
                "CONTROL_AWB_LOCK"
            ]
        );
    }

    #[test]
    fn manual_profile_sets_the_camera2_keys() {
        let profile = recommend(&request(300.0, Some(1), phone(30))).unwrap();
        let json = serde_json::to_value(&profile.capture_request).unwrap();
        assert_eq!(
            json,
            json!([
                {"key": "CONTROL_MODE", "value": 1, "constant": "CONTROL_MODE_AUTO"},
                {"key": "CONTROL_AE_MODE", "value": 0, "constant": "CONTROL_AE_MODE_OFF"},
                {"key": "SENSOR_EXPOSURE_TIME", "value": 159_154},
                {"key": "SENSOR_SENSITIVITY", "value": 3200},
                {"key": "SENSOR_FRAME_DURATION", "value": 33_333_333},
                {"key": "CONTROL_AE_TARGET_FPS_RANGE", "value": [30, 30]},
                {"key": "CONTROL_AF_MODE", "value": 1, "constant": "CONTROL_AF_MODE_AUTO"},
                {"key": "CONTROL_AWB_MODE", "value": 1, "constant": "CONTROL_AWB_MODE_AUTO"},
                {"key": "CONTROL_AWB_LOCK", "value": true},
                {"key": "CONTROL_VIDEO_STABILIZATION_MODE", "value": 0,
                 "constant": "CONTROL_VIDEO_STABILIZATION_MODE_OFF"},
            ])
        );
    }

    #[test]
    fn without_manual_sensor_a_variable_range_is_judged_at_its_floor() {
        let mut camera = phone(30);
        camera.control_ae_available_target_fps_ranges = vec![[15, 30]];
        camera.request_available_capabilities =
            vec![Capability::Name("BACKWARD_COMPATIBLE".into())];
        let profile = recommend(&request(100.0, Some(1), camera)).unwrap();
        assert_eq!(profile.fps, 15);
        assert_eq!(profile.measurable.aliasing_max_rpm, 450.0);
        assert!(codes(&profile).contains(&WarningCode::LowFrameRate));
        assert!(codes(&profile).contains(&WarningCode::ManualExposureUnavailable));
    }

    #[test]
    fn dim_light_is_reported_as_underexposure() {
        // 50 lux: 250·3.24/50 = 16.2 ISO·s; at 159.154 µs and ISO 3200 that is
        // log2(3200·159.154e-6/16.2) = −4.99 stops.
        let mut req = request(300.0, Some(1), phone(30));
        req.light = Some(LightInput {
            lux: None,
            level: Some(LightLevel::Dim),
            auto_exposure_time_ns: None,
            auto_sensitivity: None,
        });
        let profile = recommend(&req).unwrap();
        assert!((profile.brightness_stops.unwrap() + 4.99).abs() < 0.01);
        assert!(codes(&profile).contains(&WarningCode::Underexposed));
        assert!(codes(&profile).contains(&WarningCode::LightFlickerRisk));
    }

    #[test]
    fn clip_is_sized_for_the_slowest_speed() {
        // Range 20–300 RPM at 30 fps: one turn at 20 RPM is 3 s = 90 intervals → 91 frames.
        let mut req = request(300.0, Some(1), phone(30));
        req.expected_rpm.min = 20.0;
        let profile = recommend(&req).unwrap();
        assert_eq!(profile.clip.min_frames, 91);
        assert_eq!(profile.measurable.min_rpm, 20.0);
        // From zero the clip is sized for the 10 RPM floor: 181 frames.
        let from_zero = recommend(&request(300.0, Some(1), phone(30))).unwrap();
        assert_eq!(from_zero.clip.min_frames, 181);
        // 0.5 RPM at 240 fps: a turn is 2 minutes, beyond the service's limits.
        let mut slow = request(1000.0, Some(1), phone(240));
        slow.expected_rpm.min = 0.5;
        let profile = recommend(&slow).unwrap();
        assert!(codes(&profile).contains(&WarningCode::ClipExceedsLimits));
    }

    #[test]
    fn object_size_converts_to_recording_pixels() {
        // 100 px measured on a 640×480 preview is 225 px on 1920×1080 (shorter sides 480 → 1080).
        let mut req = request(100.0, Some(1), phone(30));
        req.object = ObjectSize {
            radius_px: Some(100.0),
            at_width: Some(640),
            at_height: Some(480),
            diameter_fraction: None,
        };
        assert_eq!(parse(&req).unwrap().radius_px, 225.0);
        // Half the shorter side of 1080 as a diameter: radius 270 px. Area π·270²/(1920·1080)
        // = 11 %, below the 20 % the method needs.
        req.object = ObjectSize {
            radius_px: None,
            at_width: None,
            at_height: None,
            diameter_fraction: Some(0.5),
        };
        assert_eq!(parse(&req).unwrap().radius_px, 270.0);
        let profile = recommend(&req).unwrap();
        let small = profile
            .warnings
            .iter()
            .find(|w| w.code == WarningCode::ObjectTooSmall)
            .unwrap();
        assert!(small.message.contains("11 %"), "{}", small.message);
    }

    #[test]
    fn parse_errors_name_the_field() {
        let check = |mutate: &dyn Fn(&mut CaptureRequest), field: &str| {
            let mut req = request(300.0, Some(1), phone(30));
            mutate(&mut req);
            let error = parse(&req).unwrap_err();
            assert_eq!(error.field, field, "{error}");
        };
        check(&|r| r.expected_rpm.max = -1.0, "expected_rpm");
        check(
            &|r| {
                r.expected_rpm = ExpectedRpm {
                    min: 300.0,
                    max: 100.0,
                }
            },
            "expected_rpm",
        );
        check(&|r| r.object.diameter_fraction = Some(0.5), "object");
        check(&|r| r.object.radius_px = Some(-3.0), "object.radius_px");
        check(&|r| r.object.radius_px = Some(1500.0), "object.radius_px");
        check(&|r| r.blade_count = Some(0), "blade_count");
        check(&|r| r.max_blur_px = Some(0.0), "max_blur_px");
        check(
            &|r| r.light.as_mut().unwrap().level = Some(LightLevel::Dim),
            "light",
        );
        check(
            &|r| r.light.as_mut().unwrap().lux = Some(f64::NAN),
            "light.lux",
        );
        check(
            &|r| r.camera.control_ae_available_target_fps_ranges = vec![[30, 30], [60, 30]],
            "camera.control_ae_available_target_fps_ranges[1]",
        );
        check(
            &|r| r.camera.control_ae_available_target_fps_ranges.clear(),
            "camera.control_ae_available_target_fps_ranges",
        );
        check(
            &|r| r.camera.sensor_info_exposure_time_range = None,
            "camera.sensor_info_exposure_time_range",
        );
        check(
            &|r| {
                r.camera
                    .request_available_capabilities
                    .push(Capability::Name("MANUAL_SENSORS".into()))
            },
            "camera.request_available_capabilities[2]",
        );
        check(
            &|r| r.camera.lens_info_available_apertures = Some(vec![]),
            "camera.lens_info_available_apertures",
        );
    }

    #[test]
    fn capability_names_are_accepted_with_or_without_prefix() {
        let mut req = request(300.0, Some(1), phone(30));
        req.camera.request_available_capabilities = vec![Capability::Name(
            "REQUEST_AVAILABLE_CAPABILITIES_MANUAL_SENSOR".into(),
        )];
        assert!(parse(&req).unwrap().camera.manual.is_some());
        req.camera.request_available_capabilities = vec![Capability::Name("manual_sensor".into())];
        assert!(parse(&req).unwrap().camera.manual.is_some());
        req.camera.request_available_capabilities = vec![Capability::Value(9)];
        assert!(parse(&req).unwrap().camera.manual.is_none());
    }
}

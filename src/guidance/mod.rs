//! Camera guidance: how a phone should film a spinning object, and what an upload's facts say
//! about how well it can be measured.
//!
//! - [`physics`]: rim blur, aliasing limits, clip length, exposure/ISO trade-off.
//! - [`profile`]: a Camera2 capture profile for a speed range and a camera's capabilities.
//! - [`upload`]: warnings for a clip that was already filmed.
//!
//! Its HTTP route, `POST /v1/capture-profile`, is the service's (`service::capture_profile`).
//!
//! The thresholds below are shared by profiles and upload checks so that a clip filmed as
//! recommended passes the checks.

pub mod physics;
pub mod profile;
pub mod upload;
pub mod warning;

pub use profile::{CaptureProfile, CaptureRequest, FieldError, GuidanceError, Infeasible};
pub use upload::{UploadFacts, assess_upload};
pub use warning::{CaptureWarning, WarningCode};

use physics::ClipGoal;

/// Rim blur (px) a profile aims for and above which an upload is flagged. Two pixels keeps
/// texture a tracker can follow; the caller may ask for another limit.
pub const DEFAULT_MAX_BLUR_PX: f64 = 2.0;

/// The thesis found the method needs the object to cover about 20 % of the frame (§4.10, 9).
pub const MIN_OBJECT_AREA_FRACTION: f64 = 0.2;

/// Below this frame rate any rotation measurement is starved of samples.
pub const LOW_FRAME_RATE_FPS: f64 = 24.0;

/// The slowest speed a clip is sized for when the expected range starts at zero (a still object
/// never completes a turn): the thesis's method is effective from 10 RPM (§4.10, 2).
pub const PLANNING_FLOOR_RPM: f64 = 10.0;

/// What a clip must achieve at the slowest expected speed: one full turn (so the appearance
/// repeats and the self-similarity cross-check has a period), a 0.5 % standard deviation of
/// the fitted slope assuming 1° of per-frame angle noise, and at least 30 frames (the thesis
/// settled on one second at 30 fps, §4.4).
pub const CLIP_GOAL: ClipGoal = ClipGoal {
    turns: 1.0,
    relative_precision: 0.005,
    angle_noise_deg: 1.0,
    min_frames: 30,
};

/// The slowest speed a clip of an expected range must be sized for.
pub fn planning_rpm(expected_min_rpm: f64) -> f64 {
    if expected_min_rpm > 0.0 {
        expected_min_rpm
    } else {
        PLANNING_FLOOR_RPM
    }
}

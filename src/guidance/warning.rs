//! Warnings about how a clip is (or would be) filmed, with stable machine-readable codes.

use std::fmt;

use serde::{Deserialize, Serialize};

/// Stable codes for capture warnings; the JSON form is the snake_case name.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WarningCode {
    /// Speeds in the expected range alias at this frame rate and symmetry.
    AliasingRisk,
    /// The rim smears more than the blur limit during one exposure.
    MotionBlurRisk,
    /// The clip is too short for the turns or precision the measurement needs.
    ClipTooShort,
    /// The object covers less of the frame than the method needs.
    ObjectTooSmall,
    /// The frame rate is low for any rotation measurement.
    LowFrameRate,
    /// The container's nominal frame rate and the frames' timestamps disagree.
    FrameRateMismatch,
    /// The camera cannot be put under manual exposure in the chosen session.
    ManualExposureUnavailable,
    /// The picture will be darker than a correct exposure.
    Underexposed,
    /// The picture will be brighter than a correct exposure.
    Overexposed,
    /// No light level was given; the ISO is a guess for ordinary indoor light.
    LightLevelUnknown,
    /// The number of identical arms is not known; the limits assume none.
    ArmCountUnknown,
    /// Short exposures under mains-powered lamps can flicker from frame to frame.
    LightFlickerRisk,
    /// The recommended clip is longer than the service accepts.
    ClipExceedsLimits,
}

impl WarningCode {
    pub fn code(self) -> &'static str {
        match self {
            Self::AliasingRisk => "aliasing_risk",
            Self::MotionBlurRisk => "motion_blur_risk",
            Self::ClipTooShort => "clip_too_short",
            Self::ObjectTooSmall => "object_too_small",
            Self::LowFrameRate => "low_frame_rate",
            Self::FrameRateMismatch => "frame_rate_mismatch",
            Self::ManualExposureUnavailable => "manual_exposure_unavailable",
            Self::Underexposed => "underexposed",
            Self::Overexposed => "overexposed",
            Self::LightLevelUnknown => "light_level_unknown",
            Self::ArmCountUnknown => "arm_count_unknown",
            Self::LightFlickerRisk => "light_flicker_risk",
            Self::ClipExceedsLimits => "clip_exceeds_limits",
        }
    }
}

impl fmt::Display for WarningCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.code())
    }
}

/// One warning: a stable code for machines and a sentence for people.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CaptureWarning {
    pub code: WarningCode,
    pub message: String,
}

impl CaptureWarning {
    pub fn new(code: WarningCode, message: impl Into<String>) -> Self {
        Self {
            code,
            message: message.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_serialize_as_their_stable_names() {
        for code in [
            WarningCode::AliasingRisk,
            WarningCode::MotionBlurRisk,
            WarningCode::ClipTooShort,
            WarningCode::ObjectTooSmall,
            WarningCode::LowFrameRate,
            WarningCode::FrameRateMismatch,
            WarningCode::ManualExposureUnavailable,
            WarningCode::Underexposed,
            WarningCode::Overexposed,
            WarningCode::LightLevelUnknown,
            WarningCode::ArmCountUnknown,
            WarningCode::LightFlickerRisk,
            WarningCode::ClipExceedsLimits,
        ] {
            let json = serde_json::to_string(&code).unwrap();
            assert_eq!(json, format!("\"{}\"", code.code()));
            assert_eq!(serde_json::from_str::<WarningCode>(&json).unwrap(), code);
        }
        let warning = CaptureWarning::new(WarningCode::ClipTooShort, "too short");
        assert_eq!(
            serde_json::to_value(&warning).unwrap(),
            serde_json::json!({"code": "clip_too_short", "message": "too short"})
        );
    }
}

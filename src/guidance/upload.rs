//! Checks on a clip that was already filmed: from the job's metadata and what probing the clip
//! found, the reasons a good measurement is unlikely. Only known facts are judged; a missing
//! fact never produces a warning.

use serde::{Deserialize, Serialize};

use super::physics::{aliasing_limit_rpm, max_exposure_for_blur_s, min_clip, rim_blur_px};
use super::profile::{low_frame_rate_warning, object_too_small};
use super::warning::{CaptureWarning, WarningCode};
use super::{CLIP_GOAL, DEFAULT_MAX_BLUR_PX, LOW_FRAME_RATE_FPS};
use crate::engine::RpmRange;

/// Relative disagreement between nominal and measured frame rate worth reporting.
const FRAME_RATE_MISMATCH: f64 = 0.1;

/// What the job's metadata and the probed clip say about how it was filmed.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct UploadFacts {
    /// Frame rate the job metadata or the container states.
    pub nominal_fps: Option<f64>,
    /// Frame rate measured from the frames' timestamps.
    pub measured_fps: Option<f64>,
    /// Exposure time, if the app or the container recorded it.
    pub exposure_ns: Option<u64>,
    /// Display size after rotation metadata.
    pub width: u32,
    pub height: u32,
    pub duration_s: f64,
    pub frame_count: Option<u64>,
    pub expected_rpm: Option<RpmRange>,
    pub blade_count: Option<u32>,
    /// The object's radius in display pixels, if known (half the ROI's shorter side will do).
    pub object_radius_px: Option<f64>,
}

fn positive(value: Option<f64>) -> Option<f64> {
    value.filter(|v| v.is_finite() && *v > 0.0)
}

/// Warnings for an upload, in a stable order.
pub fn assess_upload(meta: &UploadFacts) -> Vec<CaptureWarning> {
    let mut warnings = Vec::new();
    let nominal = positive(meta.nominal_fps);
    let measured = positive(meta.measured_fps);
    // The timestamps are the truth; the nominal rate is only a claim.
    let fps = measured.or(nominal);
    let radius = positive(meta.object_radius_px);

    if let Some(fps) = fps {
        let arms = meta.blade_count.unwrap_or(1).max(1);
        if let Some(expected) = meta.expected_rpm {
            let limit = aliasing_limit_rpm(fps, arms);
            if expected.hi >= limit {
                let advice = if arms > 1 && expected.hi < aliasing_limit_rpm(fps, 1) {
                    format!(
                        "mark one arm when filming (the limit is then {:.0} RPM)",
                        aliasing_limit_rpm(fps, 1)
                    )
                } else {
                    format!(
                        "film at more than {:.0} fps",
                        expected.hi * f64::from(arms) / 30.0
                    )
                };
                let object = if arms > 1 {
                    format!("a {arms}-arm object")
                } else {
                    "an object".to_owned()
                };
                warnings.push(CaptureWarning::new(
                    WarningCode::AliasingRisk,
                    format!(
                        "At {fps:.1} fps {object} aliases from {limit:.0} RPM, inside the \
                         expected range up to {:.0} RPM: {advice}.",
                        expected.hi
                    ),
                ));
            }
            if let (Some(exposure_ns), Some(radius)) = (meta.exposure_ns, radius) {
                let exposure_s = exposure_ns as f64 * 1e-9;
                let blur = rim_blur_px(radius, expected.hi, exposure_s);
                if blur > DEFAULT_MAX_BLUR_PX {
                    let needed_s =
                        max_exposure_for_blur_s(radius, expected.hi, DEFAULT_MAX_BLUR_PX);
                    warnings.push(CaptureWarning::new(
                        WarningCode::MotionBlurRisk,
                        format!(
                            "At {:.0} RPM the rim smears by {blur:.1} px during the 1/{:.0} s \
                             exposure (limit {DEFAULT_MAX_BLUR_PX:.0} px): film at 1/{:.0} s or \
                             shorter.",
                            expected.hi,
                            1.0 / exposure_s,
                            (1.0 / needed_s).ceil()
                        ),
                    ));
                }
            }
        }

        let frames = meta
            .frame_count
            .unwrap_or_else(|| (meta.duration_s.max(0.0) * fps).round() as u64);
        let (needed, why) = match meta.expected_rpm {
            Some(expected) => {
                let slowest = super::planning_rpm(expected.lo);
                let need = min_clip(slowest, fps, &CLIP_GOAL);
                (
                    need.min_frames,
                    format!(
                        "one turn and a precise speed at {slowest:.0} RPM need {} frames \
                         ({:.1} s)",
                        need.min_frames, need.min_duration_s
                    ),
                )
            }
            None => (
                CLIP_GOAL.min_frames,
                format!(
                    "a measurement needs at least {} frames",
                    CLIP_GOAL.min_frames
                ),
            ),
        };
        if frames < needed {
            warnings.push(CaptureWarning::new(
                WarningCode::ClipTooShort,
                format!(
                    "The clip has {frames} frames ({:.1} s); {why}.",
                    meta.duration_s
                ),
            ));
        }

        if fps < LOW_FRAME_RATE_FPS {
            warnings.push(low_frame_rate_warning(fps));
        }
        if let (Some(nominal), Some(measured)) = (nominal, measured)
            && (nominal - measured).abs() / nominal > FRAME_RATE_MISMATCH
        {
            warnings.push(CaptureWarning::new(
                WarningCode::FrameRateMismatch,
                format!(
                    "The metadata says {nominal:.1} fps but the frames arrive at {measured:.1} \
                     fps (dropped frames or a variable frame rate); speeds are computed from the \
                     frames' timestamps."
                ),
            ));
        }
    }

    if let Some(warning) =
        radius.and_then(|radius| object_too_small(radius, meta.width, meta.height))
    {
        warnings.push(warning);
    }
    warnings
}

#[cfg(test)]
mod tests {
    use super::*;

    fn codes(warnings: &[CaptureWarning]) -> Vec<WarningCode> {
        warnings.iter().map(|w| w.code).collect()
    }

    /// A clip like the thesis's: portrait 1080×1920, 30 fps, 1/15000 s, 3.4 s.
    fn thesis_clip() -> UploadFacts {
        UploadFacts {
            nominal_fps: Some(30.0),
            measured_fps: Some(29.97),
            exposure_ns: Some(66_666),
            width: 1080,
            height: 1920,
            duration_s: 3.4,
            frame_count: Some(102),
            expected_rpm: Some(RpmRange::new(60.0, 190.0).unwrap()),
            blade_count: Some(3),
            object_radius_px: Some(400.0),
        }
    }

    #[test]
    fn a_well_filmed_clip_has_no_warnings() {
        // 190 RPM < 29.97·30/3 = 299.7 RPM; blur 2π·400·(190/60)·66 666e-9 = 0.53 px; one turn
        // at 60 RPM is 1 + ⌈60·29.97/60⌉ = 31 frames ≤ 102; area π·400²/(1080·1920) = 24 %.
        assert_eq!(assess_upload(&thesis_clip()), vec![]);
    }

    #[test]
    fn missing_facts_raise_nothing() {
        let facts = UploadFacts {
            width: 1920,
            height: 1080,
            duration_s: 2.0,
            measured_fps: Some(30.0),
            ..UploadFacts::default()
        };
        assert_eq!(assess_upload(&facts), vec![]);
    }

    #[test]
    fn a_badly_filmed_clip_gets_every_relevant_warning() {
        let facts = UploadFacts {
            nominal_fps: Some(60.0),
            measured_fps: Some(30.0),
            exposure_ns: Some(16_666_667),
            width: 1920,
            height: 1080,
            duration_s: 2.0,
            frame_count: Some(60),
            expected_rpm: Some(RpmRange::new(0.0, 400.0).unwrap()),
            blade_count: Some(3),
            object_radius_px: Some(200.0),
        };
        let warnings = assess_upload(&facts);
        assert_eq!(
            codes(&warnings),
            [
                WarningCode::AliasingRisk,
                WarningCode::MotionBlurRisk,
                WarningCode::ClipTooShort,
                WarningCode::FrameRateMismatch,
                WarningCode::ObjectTooSmall,
            ]
        );
        // Judged at the measured 30 fps: 3 arms alias from 300 RPM, 400 < 900 once marked.
        assert!(
            warnings[0].message.contains("from 300 RPM"),
            "{}",
            warnings[0].message
        );
        assert!(warnings[0].message.contains("mark one arm"));
        // 2π·200·(400/60)·(1/60 s) = 139.6 px; 2 px needs 2/(2π·200·400/60) = 238.7 µs → 1/4189 s.
        assert!(
            warnings[1].message.contains("139.6 px"),
            "{}",
            warnings[1].message
        );
        assert!(
            warnings[1].message.contains("1/4189 s"),
            "{}",
            warnings[1].message
        );
        // From 0 RPM the clip is sized for 10 RPM: 1 + 30·60/10 = 181 frames.
        assert!(
            warnings[2].message.contains("181 frames"),
            "{}",
            warnings[2].message
        );
        // π·200²/(1920·1080) = 6 %.
        assert!(
            warnings[4].message.contains("6 %"),
            "{}",
            warnings[4].message
        );
    }

    #[test]
    fn a_fast_unsymmetric_object_needs_more_frames_per_second() {
        let facts = UploadFacts {
            measured_fps: Some(30.0),
            expected_rpm: Some(RpmRange::new(100.0, 1200.0).unwrap()),
            duration_s: 5.0,
            ..UploadFacts::default()
        };
        let warnings = assess_upload(&facts);
        assert_eq!(codes(&warnings), [WarningCode::AliasingRisk]);
        // 1200 RPM needs more than 1200/30 = 40 fps.
        assert!(
            warnings[0].message.contains("more than 40 fps"),
            "{}",
            warnings[0].message
        );
    }

    #[test]
    fn low_frame_rate_and_short_clips_without_a_speed_hint() {
        // 15 fps for 1.5 s: 23 frames (from the duration) < 30.
        let facts = UploadFacts {
            nominal_fps: Some(15.0),
            duration_s: 1.5,
            ..UploadFacts::default()
        };
        let warnings = assess_upload(&facts);
        assert_eq!(
            codes(&warnings),
            [WarningCode::ClipTooShort, WarningCode::LowFrameRate]
        );
        assert!(
            warnings[0].message.contains("23 frames"),
            "{}",
            warnings[0].message
        );
    }
}

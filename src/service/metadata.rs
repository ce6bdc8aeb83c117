//! The optional `metadata` part of an upload: camera settings as the phone knows them and
//! measurement hints. [`JobMetadata::parse`] is the only way to build one, so a value of the
//! type is always valid; errors name the offending field.

use serde::Deserialize;
use serde_json::{Map, Value, json};

use super::http::serde_error_field;

use crate::engine::{ClipInfo, DecodeLimits, MeasureOptions, Method, Roi, RpmRange, TimeWindow};
use crate::guidance::UploadFacts;

/// Largest accepted `metadata` part; real ones are a few hundred bytes.
pub const MAX_METADATA_BYTES: usize = 64 * 1024;

const FIELDS: &str = "fps, iso, exposure_ns, focus_distance, device, view_angle_deg, \
                      expected_rpm, blade_count, roi, window, method";

/// Validated upload metadata.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct JobMetadata {
    /// Frame rate the camera was set to; used only when the clip's timestamps are broken.
    pub fps: Option<f64>,
    pub iso: Option<f64>,
    pub exposure_ns: Option<u64>,
    /// As the phone reports it (diopters on Android, lens position on iOS).
    pub focus_distance: Option<f64>,
    pub device: Option<String>,
    /// Angle between the camera's optical axis and the rotation axis (0 = head-on).
    pub view_angle_deg: Option<f64>,
    pub expected_rpm: Option<RpmRange>,
    pub blade_count: Option<u32>,
    pub roi: Option<Roi>,
    pub window: Option<TimeWindow>,
    pub method: Option<Method>,
}

/// Why a `metadata` part was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum MetadataError {
    NotJson(String),
    Invalid { field: String, message: String },
}

fn invalid(field: &str, message: impl Into<String>) -> MetadataError {
    MetadataError::Invalid {
        field: field.to_owned(),
        message: message.into(),
    }
}

/// The wire form: every known field, typed where a type says enough. Deserialized straight
/// from the bytes, so a repeated key is refused (`duplicate field`), not last-wins, and an
/// unknown one too (a typo in a hint must not be ignored).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WireMetadata {
    fps: Option<f64>,
    iso: Option<f64>,
    exposure_ns: Option<u64>,
    focus_distance: Option<f64>,
    device: Option<String>,
    view_angle_deg: Option<f64>,
    /// `{"min", "max"}`, or `[min, max]` as earlier clients sent it.
    expected_rpm: Option<Value>,
    /// `arm_count` is the capture profile's older name for it.
    #[serde(alias = "arm_count")]
    blade_count: Option<u64>,
    roi: Option<Value>,
    window: Option<Value>,
    method: Option<String>,
}

impl JobMetadata {
    /// Parses and validates the JSON text of a `metadata` part (also how stored metadata is
    /// read back: [`JobMetadata::to_json`] writes the same shape). `null` means absent.
    pub fn parse(bytes: &[u8]) -> Result<Self, MetadataError> {
        let mut json = serde_json::Deserializer::from_slice(bytes);
        let wire: WireMetadata = serde_path_to_error::deserialize(&mut json).map_err(|error| {
            let path = error.path().to_string();
            let inner = error.into_inner();
            if inner.is_data() {
                let message = inner.to_string();
                let field =
                    serde_error_field(&path, &message).unwrap_or_else(|| "metadata".to_owned());
                invalid(&field, with_known_fields(message))
            } else {
                MetadataError::NotJson(inner.to_string())
            }
        })?;
        json.end()
            .map_err(|e| MetadataError::NotJson(e.to_string()))?;
        Self::from_wire(wire)
    }

    fn from_wire(wire: WireMetadata) -> Result<Self, MetadataError> {
        let view_angle_deg = wire
            .view_angle_deg
            .map(|angle| {
                let angle = number_in(angle, "view_angle_deg", 0.0, true, 90.0)?;
                if angle >= 90.0 {
                    return Err(invalid(
                        "view_angle_deg",
                        "must be below 90° (90° is edge-on)",
                    ));
                }
                Ok(angle)
            })
            .transpose()?;
        Ok(Self {
            fps: wire
                .fps
                .map(|v| number_in(v, "fps", 0.0, false, 10_000.0))
                .transpose()?,
            iso: wire
                .iso
                .map(|v| number_in(v, "iso", 1.0, true, 10_000_000.0))
                .transpose()?,
            exposure_ns: wire
                .exposure_ns
                .map(|v| integer_in(v, "exposure_ns", 1, 60_000_000_000))
                .transpose()?,
            focus_distance: wire
                .focus_distance
                .map(|v| number_in(v, "focus_distance", 0.0, true, 1.0e6))
                .transpose()?,
            device: wire.device.map(device_name).transpose()?,
            view_angle_deg,
            expected_rpm: wire.expected_rpm.as_ref().map(rpm_range).transpose()?,
            blade_count: wire
                .blade_count
                .map(|v| integer_in(v, "blade_count", 1, 360).map(|v| v as u32))
                .transpose()?,
            roi: wire.roi.as_ref().map(roi).transpose()?,
            window: wire.window.as_ref().map(window).transpose()?,
            method: wire
                .method
                .map(|text| Method::parse(&text).map_err(|e| invalid("method", e)))
                .transpose()?,
        })
    }

    /// Checks the hints against what the probe found in the clip.
    pub fn check_against_clip(&self, clip: &ClipInfo) -> Result<(), MetadataError> {
        if let Some(roi) = self.roi {
            let right = u64::from(roi.x) + u64::from(roi.width);
            let bottom = u64::from(roi.y) + u64::from(roi.height);
            if right > u64::from(clip.width) || bottom > u64::from(clip.height) {
                return Err(invalid(
                    "roi",
                    format!(
                        "reaches past the {}×{} picture (after rotation)",
                        clip.width, clip.height
                    ),
                ));
            }
        }
        if let Some(window) = self.window
            && clip.duration_s > 0.0
            && window.start_s >= clip.duration_s
        {
            return Err(invalid(
                "window",
                format!(
                    "starts at {} s but the clip lasts {:.3} s",
                    window.start_s, clip.duration_s
                ),
            ));
        }
        Ok(())
    }

    /// What this metadata and the probed clip say about how the clip was filmed, for the
    /// upload checks. The clip's own timestamps give the measured rate; the metadata's `fps`
    /// is preferred as the nominal one because it is what the camera was set to.
    pub fn upload_facts(&self, clip: &ClipInfo) -> UploadFacts {
        UploadFacts {
            nominal_fps: self.fps.or(clip.nominal_fps),
            measured_fps: Some(clip.measured_fps),
            exposure_ns: self.exposure_ns,
            width: clip.width,
            height: clip.height,
            duration_s: clip.duration_s,
            frame_count: Some(clip.frame_count as u64),
            expected_rpm: self.expected_rpm,
            blade_count: self.blade_count,
            object_radius_px: self
                .roi
                .map(|roi| f64::from(roi.width.min(roi.height)) / 2.0),
        }
    }

    /// The engine options this metadata asks for, under the service's limits.
    pub fn measure_options(&self, limits: DecodeLimits) -> MeasureOptions {
        MeasureOptions {
            window: self.window,
            method: self.method.unwrap_or_default(),
            expected_rpm: self.expected_rpm,
            blade_count: self.blade_count,
            roi: self.roi,
            fps_hint: self.fps,
            exposure_s: self.exposure_ns.map(|ns| ns as f64 * 1e-9),
            limits,
        }
    }

    /// The normalised JSON form (the shape [`JobMetadata::parse`] reads): absent fields are
    /// left out, an open window end is `null`.
    pub fn to_json(&self) -> Value {
        let mut map = Map::new();
        let mut put = |key: &str, value: Option<Value>| {
            if let Some(value) = value {
                map.insert(key.to_owned(), value);
            }
        };
        put("fps", self.fps.map(Value::from));
        put("iso", self.iso.map(Value::from));
        put("exposure_ns", self.exposure_ns.map(Value::from));
        put("focus_distance", self.focus_distance.map(Value::from));
        put("device", self.device.clone().map(Value::from));
        put("view_angle_deg", self.view_angle_deg.map(Value::from));
        put(
            "expected_rpm",
            self.expected_rpm.map(|r| json!({"min": r.lo, "max": r.hi})),
        );
        put("blade_count", self.blade_count.map(Value::from));
        put(
            "roi",
            self.roi
                .map(|r| json!({"x": r.x, "y": r.y, "width": r.width, "height": r.height})),
        );
        put(
            "window",
            self.window.map(|w| {
                let end = if w.end_s.is_finite() {
                    Value::from(w.end_s)
                } else {
                    Value::Null
                };
                json!([w.start_s, end])
            }),
        );
        put(
            "method",
            self.method
                .map(|m| serde_json::to_value(m).expect("a method serialises")),
        );
        Value::Object(map)
    }
}

fn number(value: &Value, field: &str) -> Result<f64, MetadataError> {
    value
        .as_f64()
        .filter(|v| v.is_finite())
        .ok_or_else(|| invalid(field, format!("must be a number, not {value}")))
}

/// A number in `lo..=hi`, or `lo<..=hi` when `lo_inclusive` is false.
fn number_in(
    v: f64,
    field: &str,
    lo: f64,
    lo_inclusive: bool,
    hi: f64,
) -> Result<f64, MetadataError> {
    let above_lo = if lo_inclusive { v >= lo } else { v > lo };
    if v.is_finite() && above_lo && v <= hi {
        Ok(v)
    } else {
        let bracket = if lo_inclusive { '[' } else { '(' };
        Err(invalid(
            field,
            format!("{v} is out of range {bracket}{lo}, {hi}]"),
        ))
    }
}

fn integer_in(v: u64, field: &str, lo: u64, hi: u64) -> Result<u64, MetadataError> {
    if (lo..=hi).contains(&v) {
        Ok(v)
    } else {
        Err(invalid(field, format!("{v} is out of range [{lo}, {hi}]")))
    }
}

fn whole_number(value: &Value, field: &str) -> Result<u64, MetadataError> {
    value
        .as_u64()
        .ok_or_else(|| invalid(field, format!("must be a whole number ≥ 0, not {value}")))
}

/// `{"min", "max"}` (the one spelling the capture profile shares) or `[min, max]`.
fn rpm_range(value: &Value) -> Result<RpmRange, MetadataError> {
    let field = "expected_rpm";
    let (lo, hi) = match value {
        Value::Object(map) => {
            if let Some(extra) = map.keys().find(|k| !matches!(k.as_str(), "min" | "max")) {
                return Err(invalid(
                    field,
                    format!("unknown key {extra:?}; expected min, max"),
                ));
            }
            let bound = |key: &str| {
                map.get(key)
                    .filter(|v| !v.is_null())
                    .map(|v| number(v, field))
                    .transpose()
            };
            (bound("min")?, bound("max")?)
        }
        _ => {
            let [lo, hi] = number_pair(value, field)?;
            (lo, hi)
        }
    };
    let (Some(lo), Some(hi)) = (lo, hi) else {
        return Err(invalid(
            field,
            "needs both bounds: {\"min\": …, \"max\": …}",
        ));
    };
    RpmRange::new(lo, hi).map_err(|e| invalid(field, e))
}

/// `[start, end]`, `end` `null` for the clip's end.
fn window(value: &Value) -> Result<TimeWindow, MetadataError> {
    let field = "window";
    let [start, end] = number_pair(value, field)?;
    let start = start.ok_or_else(|| invalid(field, "start must be a number"))?;
    TimeWindow::new(start, end.unwrap_or(f64::INFINITY)).map_err(|e| invalid(field, e))
}

/// A serde message that names the unknown field gets the list of known ones.
fn with_known_fields(message: String) -> String {
    if message.starts_with("unknown field") {
        format!("unknown field; the known ones are {FIELDS}")
    } else {
        message
    }
}

/// `[a, b]` where either side may be `null`.
fn number_pair(value: &Value, field: &str) -> Result<[Option<f64>; 2], MetadataError> {
    let items = value
        .as_array()
        .filter(|items| items.len() == 2)
        .ok_or_else(|| invalid(field, "must be a two-element array [lo, hi]"))?;
    let side = |item: &Value| -> Result<Option<f64>, MetadataError> {
        if item.is_null() {
            Ok(None)
        } else {
            number(item, field).map(Some)
        }
    };
    Ok([side(&items[0])?, side(&items[1])?])
}

fn device_name(text: String) -> Result<String, MetadataError> {
    if text.trim().is_empty() || text.chars().count() > 200 || text.chars().any(char::is_control) {
        return Err(invalid("device", "must be 1–200 printable characters"));
    }
    Ok(text)
}

/// `{"x","y","width","height"}` or `[x, y, width, height]`, in display pixels.
fn roi(value: &Value) -> Result<Roi, MetadataError> {
    let field = "roi";
    let parts: Vec<&Value> = match value {
        Value::Object(map) => {
            if let Some(extra) = map
                .keys()
                .find(|k| !matches!(k.as_str(), "x" | "y" | "width" | "height"))
            {
                return Err(invalid(
                    field,
                    format!("unknown key {extra:?}; expected x, y, width, height"),
                ));
            }
            ["x", "y", "width", "height"]
                .iter()
                .map(|k| {
                    map.get(*k)
                        .ok_or_else(|| invalid(field, format!("is missing {k:?}")))
                })
                .collect::<Result<_, _>>()?
        }
        Value::Array(items) if items.len() == 4 => items.iter().collect(),
        _ => {
            return Err(invalid(
                field,
                "must be {\"x\",\"y\",\"width\",\"height\"} or [x, y, width, height]",
            ));
        }
    };
    let mut numbers = Vec::with_capacity(4);
    for part in parts {
        numbers.push(integer_in(
            whole_number(part, field)?,
            field,
            0,
            u64::from(u32::MAX),
        )?);
    }
    Roi::parse(&format!(
        "{},{},{},{}",
        numbers[0], numbers[1], numbers[2], numbers[3]
    ))
    .map_err(|e| invalid(field, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field_of(text: &str) -> String {
        match JobMetadata::parse(text.as_bytes()) {
            Err(MetadataError::Invalid { field, .. }) => field,
            other => panic!("expected a field error for {text}, got {other:?}"),
        }
    }

    #[test]
    fn full_metadata_round_trips_through_its_json_form() {
        let text = r#"{"fps": 240, "iso": 400, "exposure_ns": 1000000, "focus_distance": 2.5,
            "device": "Pixel 8", "view_angle_deg": 20, "expected_rpm": [100, 2000],
            "blade_count": 3, "roi": [10, 20, 300, 200], "window": [0.5, null], "method": "polar"}"#;
        let meta = JobMetadata::parse(text.as_bytes()).unwrap();
        assert_eq!(meta.fps, Some(240.0));
        assert_eq!(
            meta.expected_rpm,
            Some(RpmRange {
                lo: 100.0,
                hi: 2000.0
            })
        );
        assert_eq!(meta.window.unwrap().end_s, f64::INFINITY);
        assert_eq!(
            meta.roi,
            Some(Roi {
                x: 10,
                y: 20,
                width: 300,
                height: 200
            })
        );
        let again = JobMetadata::parse(meta.to_json().to_string().as_bytes()).unwrap();
        assert_eq!(again, meta);
        let options = meta.measure_options(DecodeLimits::default());
        assert_eq!(options.method, Method::Polar);
        assert_eq!(options.fps_hint, Some(240.0));
        assert_eq!(options.blade_count, Some(3));
    }

    #[test]
    fn errors_name_the_field() {
        assert_eq!(field_of(r#"{"fps": 0}"#), "fps");
        assert_eq!(field_of(r#"{"fps": "fast"}"#), "fps");
        assert_eq!(field_of(r#"{"expected_rpm": [500, 100]}"#), "expected_rpm");
        assert_eq!(field_of(r#"{"expected_rpm": [1, 2, 3]}"#), "expected_rpm");
        assert_eq!(field_of(r#"{"blade_count": 0}"#), "blade_count");
        assert_eq!(field_of(r#"{"blade_count": 2.5}"#), "blade_count");
        assert_eq!(field_of(r#"{"roi": [0, 0, 8, 8]}"#), "roi");
        assert_eq!(field_of(r#"{"window": [2, 1]}"#), "window");
        assert_eq!(field_of(r#"{"view_angle_deg": 90}"#), "view_angle_deg");
        assert_eq!(field_of(r#"{"exposure_ns": -5}"#), "exposure_ns");
        assert_eq!(field_of(r#"{"method": "magic"}"#), "method");
        assert_eq!(field_of(r#"{"expected_rmp": [1, 2]}"#), "expected_rmp");
        assert_eq!(field_of("[1, 2]"), "metadata");
    }

    #[test]
    fn repeated_keys_are_refused_and_both_spellings_of_the_hints_are_one() {
        assert_eq!(field_of(r#"{"fps": 30, "fps": 60}"#), "fps");
        assert_eq!(
            field_of(r#"{"blade_count": 3, "arm_count": 4}"#),
            "blade_count"
        );
        let named = JobMetadata::parse(br#"{"expected_rpm": {"min": 10, "max": 90}}"#).unwrap();
        let paired = JobMetadata::parse(br#"{"expected_rpm": [10, 90]}"#).unwrap();
        assert_eq!(named, paired);
        assert_eq!(
            named.to_json()["expected_rpm"],
            json!({"min": 10.0, "max": 90.0})
        );
        let aliased = JobMetadata::parse(br#"{"arm_count": 3}"#).unwrap();
        assert_eq!(aliased.blade_count, Some(3));
        assert_eq!(field_of(r#"{"expected_rpm": {"min": 10}}"#), "expected_rpm");
        assert_eq!(
            field_of(r#"{"expected_rpm": {"lo": 1, "max": 2}}"#),
            "expected_rpm"
        );
        assert!(matches!(
            JobMetadata::parse(br#"{"fps": 30} trailing"#),
            Err(MetadataError::NotJson(_))
        ));
    }

    #[test]
    fn text_that_is_not_json_is_its_own_error() {
        assert!(matches!(
            JobMetadata::parse(b"{fps: 30"),
            Err(MetadataError::NotJson(_))
        ));
    }

    #[test]
    fn hints_are_checked_against_the_clip() {
        let clip = ClipInfo {
            width: 320,
            height: 240,
            duration_s: 3.0,
            ..ClipInfo::default()
        };
        let inside = JobMetadata::parse(br#"{"roi": [0, 0, 320, 240], "window": [1, 2]}"#).unwrap();
        assert_eq!(inside.check_against_clip(&clip), Ok(()));
        let outside = JobMetadata::parse(br#"{"roi": [100, 0, 300, 240]}"#).unwrap();
        assert!(
            matches!(outside.check_against_clip(&clip), Err(MetadataError::Invalid { field, .. }) if field == "roi")
        );
        let late = JobMetadata::parse(br#"{"window": [3.5, null]}"#).unwrap();
        assert!(
            matches!(late.check_against_clip(&clip), Err(MetadataError::Invalid { field, .. }) if field == "window")
        );
    }
}

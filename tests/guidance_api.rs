//! `POST /v1/capture-profile` through the real router (tower `oneshot`, no socket needed: the
//! route is stateless).

use axum::body::Body;
use axum::http::{Request, StatusCode, header};
use serde_json::{Value, json};
use tower::ServiceExt;

async fn post_raw(content_type: Option<&str>, body: impl Into<Body>) -> (StatusCode, Value) {
    let mut request = Request::post("/v1/capture-profile");
    if let Some(content_type) = content_type {
        request = request.header(header::CONTENT_TYPE, content_type);
    }
    let response = spinrate::service::capture_profile::router::<()>()
        .oneshot(request.body(body.into()).unwrap())
        .await
        .unwrap();
    let status = response.status();
    let bytes = axum::body::to_bytes(response.into_body(), usize::MAX)
        .await
        .unwrap();
    let json = serde_json::from_slice(&bytes)
        .unwrap_or_else(|e| panic!("{status}: body is not JSON ({e}): {bytes:?}"));
    (status, json)
}

async fn post(body: &Value) -> (StatusCode, Value) {
    post_raw(Some("application/json"), body.to_string()).await
}

/// The thesis's phone: 30 fps, 1/15000 s shortest exposure, ISO 50–3200, manual sensor.
fn thesis_phone() -> Value {
    json!({
        "control_ae_available_target_fps_ranges": [[15, 30], [30, 30]],
        "sensor_info_exposure_time_range": [66_666, 500_000_000],
        "sensor_info_sensitivity_range": [50, 3200],
        "request_available_capabilities": [0, 1, 2, 5, 6],
        "lens_info_available_apertures": [1.8]
    })
}

/// A 3-arm fidget spinner, 200 px radius in a 1920×1080 video, under a desk lamp.
fn spinner_request(max_rpm: f64, camera: Value) -> Value {
    json!({
        "expected_rpm": {"min": 0, "max": max_rpm},
        "object": {"radius_px": 200},
        "arm_count": 3,
        "light": {"level": "bright_indoor"},
        "video_size": {"width": 1920, "height": 1080},
        "camera": camera
    })
}

fn setting<'a>(profile: &'a Value, key: &str) -> &'a Value {
    profile["capture_request"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["key"] == key)
        .map(|s| &s["value"])
        .unwrap_or_else(|| panic!("no {key} in {profile}"))
}

fn warning_codes(profile: &Value) -> Vec<&str> {
    profile["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["code"].as_str().unwrap())
        .collect()
}

#[tokio::test]
async fn thirty_fps_phone_and_a_three_arm_spinner_up_to_400_rpm() {
    let (status, profile) = post(&spinner_request(400.0, thesis_phone())).await;
    assert_eq!(status, StatusCode::OK, "{profile}");

    assert_eq!(profile["session"], "regular");
    assert_eq!(profile["fps"], 30);
    assert_eq!(profile["manual_exposure"], true);
    // The longest exposure with ≤ 2 px at the rim: 2 / (2π·200·400/60) = 238.73 µs.
    assert_eq!(profile["exposure_ns"], 238_732);
    assert_eq!(profile["shutter"], "1/4189 s");
    let blur = profile["at_max_rpm"]["rim_blur_px"].as_f64().unwrap();
    assert!(blur <= 2.0 && blur > 1.99, "rim blur {blur}");
    // Bright indoor light is 1000 lux: 250·1.8²/1000 = 0.81 ISO·s → ISO 3393 at 238.73 µs,
    // clamped to 3200 (−0.08 stop).
    assert_eq!(profile["iso"], 3200);

    // 3 arms alias from 300 RPM at 30 fps, so the profile asks for one arm to be marked,
    // which moves the limit to 900 RPM; the blur limit then caps the range at 400 RPM.
    assert_eq!(profile["mark_one_arm"], true);
    let measurable = &profile["measurable"];
    assert_eq!(measurable["symmetric_aliasing_max_rpm"], 300.0);
    assert_eq!(measurable["aliasing_max_rpm"], 900.0);
    assert_eq!(measurable["limited_by"], "motion_blur");
    let max = measurable["max_rpm"].as_f64().unwrap();
    assert!((max - 400.0).abs() < 0.01, "max {max}");
    assert_eq!(measurable["min_rpm"], 10.0);
    assert!(warning_codes(&profile).contains(&"aliasing_risk"));

    // The same settings as Camera2 keys.
    assert_eq!(setting(&profile, "CONTROL_AE_MODE"), 0);
    assert_eq!(setting(&profile, "SENSOR_EXPOSURE_TIME"), 238_732);
    assert_eq!(setting(&profile, "SENSOR_SENSITIVITY"), 3200);
    assert_eq!(setting(&profile, "SENSOR_FRAME_DURATION"), 33_333_333);
    assert_eq!(
        setting(&profile, "CONTROL_AE_TARGET_FPS_RANGE"),
        &json!([30, 30])
    );
    assert_eq!(setting(&profile, "CONTROL_AF_MODE"), 1);
    assert_eq!(setting(&profile, "CONTROL_AWB_LOCK"), true);
    assert_eq!(setting(&profile, "CONTROL_VIDEO_STABILIZATION_MODE"), 0);
    assert_eq!(
        profile["before_recording"],
        json!([{"key": "CONTROL_AF_TRIGGER", "value": 1, "constant": "CONTROL_AF_TRIGGER_START"}])
    );
    // One turn at 10 RPM: 1 + 30·60/10 = 181 frames.
    assert_eq!(profile["clip"]["min_frames"], 181);
}

#[tokio::test]
async fn three_thousand_rpm_on_a_thirty_fps_camera_is_refused_with_the_reason() {
    let (status, body) = post(&spinner_request(3000.0, thesis_phone())).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    let error = &body["error"];
    assert_eq!(error["code"], "capture_infeasible");
    assert_eq!(error["field"], "expected_rpm.max");
    assert_eq!(error["reasons"][0]["code"], "frame_rate_too_low");
    // Unmarked 3 arms need fps > 3000·3/30 = 300; marked, fps > 100.
    let message = error["message"].as_str().unwrap();
    assert!(message.contains("at least 301 fps"), "{message}");
    assert!(message.contains("101 fps with one arm marked"), "{message}");
    assert!(message.contains("at most 30 fps"), "{message}");
}

/// Camera2 descriptions of typical phones by their fastest video mode. 120 and 240 fps are only
/// reachable in a constrained high-speed session, where exposure stays automatic.
fn typical_phone(fps: u32) -> Value {
    match fps {
        30 => json!({
            "control_ae_available_target_fps_ranges": [[15, 30], [30, 30]],
            "sensor_info_exposure_time_range": [100_000, 200_000_000],
            "sensor_info_sensitivity_range": [100, 1600],
            "request_available_capabilities": [0, 1]
        }),
        60 => json!({
            "control_ae_available_target_fps_ranges": [[15, 30], [30, 30], [30, 60], [60, 60]],
            "sensor_info_exposure_time_range": [13_000, 500_000_000],
            "sensor_info_sensitivity_range": [50, 6400],
            "request_available_capabilities": ["BACKWARD_COMPATIBLE", "MANUAL_SENSOR", "RAW"]
        }),
        120 | 240 => json!({
            "control_ae_available_target_fps_ranges": [[15, 30], [30, 30], [60, 60]],
            "high_speed_video_fps_ranges": if fps == 120 {
                json!([[30, 120], [120, 120]])
            } else {
                json!([[30, 120], [120, 120], [30, 240], [240, 240]])
            },
            "sensor_info_exposure_time_range": [13_000, 500_000_000],
            "sensor_info_sensitivity_range": [50, 6400],
            "request_available_capabilities": [0, 1, 9]
        }),
        _ => unreachable!(),
    }
}

#[tokio::test]
async fn typical_phones_and_a_spinner_up_to_500_rpm() {
    // 3 arms to 500 RPM: at 30 fps they alias from 300 RPM (mark an arm: 900); at 60 fps the
    // limit is 600 RPM as is, and the regular 60 fps session (manual exposure) beats the
    // high-speed ones on the 120/240 fps phones.
    for (phone, fps, mark, aliasing_max) in [
        (30, 30, true, 900.0),
        (60, 60, false, 600.0),
        (120, 60, false, 600.0),
        (240, 60, false, 600.0),
    ] {
        let (status, profile) = post(&spinner_request(500.0, typical_phone(phone))).await;
        assert_eq!(status, StatusCode::OK, "{phone} fps phone: {profile}");
        assert_eq!(profile["session"], "regular", "{phone}");
        assert_eq!(profile["fps"], fps, "{phone}");
        assert_eq!(profile["mark_one_arm"], mark, "{phone}");
        assert_eq!(
            profile["measurable"]["aliasing_max_rpm"], aliasing_max,
            "{phone}"
        );
        // 2 px at 500 RPM, r = 200 px: 2/(2π·200·500/60) = 190.99 µs, within every range.
        assert_eq!(profile["exposure_ns"], 190_985, "{phone}");
        assert!(profile["at_max_rpm"]["rim_blur_px"].as_f64().unwrap() <= 2.0);
    }
}

#[tokio::test]
async fn typical_phones_and_a_marked_fan_up_to_2500_rpm() {
    // No symmetry, 2500 RPM needs more than 2500/30 = 83.3 fps: beyond the 30 and 60 fps
    // phones; the 120 and 240 fps phones get there in a high-speed session (limits 3600 and
    // 7200 RPM) with auto-exposure locked.
    let request = |phone| {
        json!({
            "expected_rpm": {"min": 300, "max": 2500},
            "object": {"diameter_fraction": 0.8},
            "arm_count": 1,
            "light": {"lux": 20000},
            "camera": typical_phone(phone)
        })
    };
    for phone in [30, 60] {
        let (status, body) = post(&request(phone)).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{phone}: {body}");
        let message = body["error"]["message"].as_str().unwrap();
        assert!(message.contains("at least 84 fps"), "{message}");
    }
    for (phone, aliasing_max) in [(120, 3600.0), (240, 7200.0)] {
        let (status, profile) = post(&request(phone)).await;
        assert_eq!(status, StatusCode::OK, "{phone}: {profile}");
        assert_eq!(profile["session"], "constrained_high_speed");
        assert_eq!(profile["fps"], phone);
        assert_eq!(profile["manual_exposure"], false);
        assert_eq!(profile["exposure_ns"], Value::Null);
        assert_eq!(profile["measurable"]["aliasing_max_rpm"], aliasing_max);
        assert_eq!(profile["at_max_rpm"]["rim_blur_is_upper_bound"], true);
        // 20 000 lux at f/1.8 is 250·3.24/20000 = 0.0405 ISO·s: at ISO 50 auto-exposure needs
        // 0.81 ms (less than a frame), so r = 0.8·1080/2 = 432 px smears by at most
        // 2π·432·(2500/60)·0.00081 = 91.61 px.
        let blur = profile["at_max_rpm"]["rim_blur_px"].as_f64().unwrap();
        assert!((blur - 91.609).abs() < 0.01, "{blur}");
        assert_eq!(setting(&profile, "CONTROL_AE_LOCK"), true);
        assert_eq!(
            setting(&profile, "CONTROL_AE_TARGET_FPS_RANGE"),
            &json!([phone, phone])
        );
        assert!(warning_codes(&profile).contains(&"manual_exposure_unavailable"));
    }
}

#[tokio::test]
async fn malformed_json_is_a_400() {
    let (status, body) = post_raw(Some("application/json"), "{\"expected_rpm\": ").await;
    assert_eq!(status, StatusCode::BAD_REQUEST);
    assert_eq!(body["error"]["code"], "malformed_json");
    assert_eq!(body["error"]["field"], Value::Null);

    let (status, body) = post_raw(Some("application/json"), "{} trailing").await;
    assert_eq!(status, StatusCode::BAD_REQUEST, "{body}");
    assert_eq!(body["error"]["code"], "malformed_json");
}

#[tokio::test]
async fn a_non_json_content_type_is_a_415() {
    let body = spinner_request(400.0, thesis_phone()).to_string();
    let (status, response) = post_raw(None, body.clone()).await;
    assert_eq!(status, StatusCode::UNSUPPORTED_MEDIA_TYPE);
    assert_eq!(response["error"]["code"], "unsupported_media_type");
    let (status, _) = post_raw(Some("application/json; charset=utf-8"), body).await;
    assert_eq!(status, StatusCode::OK);
}

#[tokio::test]
async fn invalid_values_are_422_naming_the_field() {
    let mut wrong_type = spinner_request(400.0, thesis_phone());
    wrong_type["camera"]["sensor_info_exposure_time_range"] = json!("fast");
    let mut missing = spinner_request(400.0, thesis_phone());
    missing["camera"]
        .as_object_mut()
        .unwrap()
        .remove("request_available_capabilities");
    let mut unknown = spinner_request(400.0, thesis_phone());
    unknown["max_blur"] = json!(3);
    let mut reversed = spinner_request(400.0, thesis_phone());
    reversed["expected_rpm"] = json!({"min": 500, "max": 100});
    let mut bad_range = spinner_request(400.0, thesis_phone());
    bad_range["camera"]["control_ae_available_target_fps_ranges"] = json!([[30, 30], [60, 0]]);
    let mut bad_level = spinner_request(400.0, thesis_phone());
    bad_level["light"] = json!({"level": "moonlight"});
    let mut bad_capability = spinner_request(400.0, thesis_phone());
    bad_capability["camera"]["request_available_capabilities"] = json!([0, true]);

    for (request, field) in [
        (wrong_type, "camera.sensor_info_exposure_time_range"),
        (missing, "camera.request_available_capabilities"),
        (unknown, "max_blur"),
        (reversed, "expected_rpm"),
        (
            bad_range,
            "camera.control_ae_available_target_fps_ranges[1]",
        ),
        (bad_level, "light.level"),
        (bad_capability, "camera.request_available_capabilities[1]"),
    ] {
        let (status, body) = post(&request).await;
        assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{field}: {body}");
        assert_eq!(body["error"]["code"], "invalid_field", "{body}");
        assert_eq!(body["error"]["field"], field, "{body}");
        assert!(!body["error"]["message"].as_str().unwrap().is_empty());
    }
}

#[tokio::test]
async fn a_body_that_is_not_an_object_is_a_422() {
    let (status, body) = post(&json!([0, 400])).await;
    assert_eq!(status, StatusCode::UNPROCESSABLE_ENTITY, "{body}");
    assert_eq!(body["error"]["code"], "invalid_field");
    assert!(body["error"].get("field").is_none(), "{body}");
}

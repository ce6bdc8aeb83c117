//! The phone capture page in Debian's headless Chromium with a fake camera that replays a
//! synthetic spinning disc (`.y4m`, made with the `ffmpeg` CLI from a clip of exact speed): the
//! page opens the camera, asks /v1/capture-profile, records with MediaRecorder, uploads, and
//! shows the answer, which must be within 1 % of the truth. Also checks the page's own
//! functions (capture request, constraints, metadata) with known inputs, and saves a
//! phone-sized screenshot of each step to `target/test-artifacts/`.

mod browser_support;
mod service_support;

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use browser_support::{Browser, Driver, artifacts_dir, driver_client, with_browser};
use serde_json::json;
use service_support::TestServer;
use spinrate::service::Components;
use spinrate::synth::{SynthSpec, write_clip};

const RESULT_LIMIT: Duration = Duration::from_secs(240);
/// The disc turns once a second at 30 fps: 90 frames are three whole turns, so the fake camera's
/// loop back to the first frame continues the motion without a jump.
const RPM: f64 = 60.0;
const FPS: f64 = 30.0;
const FRAMES: usize = 90;

fn fake_camera_file(dir: &Path) -> std::path::PathBuf {
    let mp4 = dir.join("disc.mp4");
    let spec = SynthSpec {
        rpm: RPM,
        fps: FPS,
        frames: FRAMES,
        width: 640,
        height: 480,
        ..SynthSpec::default()
    };
    write_clip(&spec, &mp4).expect("synthetic clip");
    let y4m = dir.join("disc.y4m");
    let status = Command::new("ffmpeg")
        .args(["-v", "error", "-y", "-i"])
        .arg(&mp4)
        .args(["-pix_fmt", "yuv420p"])
        .arg(&y4m)
        .status()
        .expect("ffmpeg runs");
    assert!(status.success(), "ffmpeg could not write the .y4m");
    y4m
}

async fn phone_screenshot(browser: &Browser, name: &str) {
    browser
        .full_page_screenshot(&artifacts_dir().join(name))
        .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clip_filmed_with_a_fake_camera_on_the_capture_page_is_measured_within_one_percent() {
    let http = driver_client();
    let driver = Driver::start(&http).await;
    let server = TestServer::start(|c| c.workers = 1, Components::standard()).await;
    let files = tempfile::tempdir().unwrap();
    let camera = fake_camera_file(files.path());
    let args = vec![
        "--use-fake-device-for-media-stream".to_owned(),
        "--use-fake-ui-for-media-stream".to_owned(),
        format!("--use-file-for-fake-video-capture={}", camera.display()),
        "--autoplay-policy=no-user-gesture-required".to_owned(),
    ];
    let base = server.base.clone();

    with_browser(&driver, &http, &args, |browser| async move {
        browser
            .cdp(
                "Emulation.setDeviceMetricsOverride",
                json!({"width": 390, "height": 844, "deviceScaleFactor": 2, "mobile": true}),
            )
            .await;
        browser.goto(&format!("{base}/capture")).await;
        browser
            .wait_for(
                "the capture page",
                "document.getElementById('start-camera') && typeof captureRequest === 'function'",
                Duration::from_secs(20),
            )
            .await;
        check_page_functions(&browser).await;
        let width = browser
            .script("return document.documentElement.scrollWidth;")
            .await;
        assert_eq!(width, 390, "the page is wider than the phone");
        phone_screenshot(&browser, "capture-1-setup.png").await;

        browser
            .script(
                "document.getElementById('rpm-min').value = '20'; \
                 document.getElementById('rpm-max').value = '200'; return null;",
            )
            .await;
        browser.click("#start-camera").await;
        let settings = browser
            .wait_for(
                "the live preview and the camera advice",
                "(() => { const v = document.getElementById('preview'); \
                 const s = document.getElementById('settings').textContent; \
                 return !document.getElementById('camera').hidden && v.readyState >= 2 \
                 && v.videoWidth > 0 && s.startsWith('Camera:') && s; })()",
                Duration::from_secs(30),
            )
            .await;
        assert!(
            settings.as_str().unwrap().contains("fps"),
            "{settings}"
        );
        phone_screenshot(&browser, "capture-2-camera.png").await;

        browser.click("#record").await;
        browser
            .wait_for(
                "the upload",
                "!document.getElementById('sending').hidden || !document.getElementById('result').hidden",
                Duration::from_secs(40),
            )
            .await;
        phone_screenshot(&browser, "capture-3-sending.png").await;
        let shown = browser
            .wait_for(
                "the result",
                "!document.getElementById('result').hidden \
                 && document.getElementById('rpm').textContent",
                RESULT_LIMIT,
            )
            .await;
        let status = browser
            .script("return document.getElementById('job-status').textContent;")
            .await;
        let shown = shown.as_str().unwrap();
        let rpm: f64 = shown
            .split_whitespace()
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no RPM figure on the page: {shown:?} ({status})"));
        assert!(
            (rpm - RPM).abs() <= 0.01 * RPM,
            "the page shows {rpm} RPM for a {RPM} RPM disc ({status})"
        );
        assert!(shown.contains("±"), "{shown}");
        browser
            .wait_for(
                "the plot and overlay",
                "(() => { const p = document.getElementById('plot'), o = document.getElementById('overlay'); \
                 return p.complete && o.complete && p.naturalWidth > 0 && o.naturalWidth > 0; })()",
                Duration::from_secs(30),
            )
            .await;
        phone_screenshot(&browser, "capture-4-result.png").await;
        browser
    })
    .await;
    server.shutdown().await;
}

/// The page's pure functions with known inputs: what it asks the profile, how it applies the
/// answer, and the upload's metadata from the camera's settings.
async fn check_page_functions(browser: &Browser) {
    let request = browser
        .script(
            "return captureRequest({frameRate: {min: 1, max: 60}, exposureMode: ['continuous', 'manual'], \
             exposureTime: {min: 1, max: 5000}, iso: {min: 50, max: 3200}}, \
             {width: 1280, height: 720, frameRate: 30}, {rpmMin: 20, rpmMax: 200, blades: 3}, 0.6);",
        )
        .await;
    assert_eq!(
        request,
        json!({
            "expected_rpm": {"min": 20, "max": 200},
            "object": {"diameter_fraction": 0.6},
            "camera": {
                "control_ae_available_target_fps_ranges": [[1, 60], [60, 60]],
                "request_available_capabilities": [0, 1],
                "sensor_info_exposure_time_range": [100000, 500000000],
                "sensor_info_sensitivity_range": [50, 3200],
            },
            "video_size": {"width": 1280, "height": 720},
            "blade_count": 3,
        })
    );
    let applied = browser
        .script(
            "return constraintsFromProfile({fps: 120, manual_exposure: true, exposure_ns: 250000, \
             shutter: '1/4000 s', iso: 800, focus_mode: 'auto_once_then_locked', mark_one_arm: false}, \
             {frameRate: {min: 1, max: 60}, exposureMode: ['manual'], exposureTime: {min: 1, max: 5000}, \
             iso: {min: 50, max: 3200}, focusMode: ['continuous']});",
        )
        .await;
    assert_eq!(
        applied["constraints"],
        json!({"frameRate": {"ideal": 60}, "advanced": [{"exposureMode": "manual", "exposureTime": 2.5, "iso": 800}]})
    );
    let not_applied = applied["notApplied"].as_array().unwrap();
    assert_eq!(not_applied.len(), 2, "{applied}");
    assert!(not_applied[0].as_str().unwrap().starts_with("120 fps"));
    assert!(not_applied[1].as_str().unwrap().contains("focus"));
    let metadata = browser
        .script(
            "return metadataFromSettings({frameRate: 59.94, exposureMode: 'manual', exposureTime: 2.5, \
             iso: 800, deviceLabel: 'Back camera'}, {rpmMin: 20, rpmMax: 200, blades: null});",
        )
        .await;
    assert_eq!(
        metadata,
        json!({
            "expected_rpm": {"min": 20, "max": 200},
            "fps": 59.94,
            "exposure_ns": 250000,
            "iso": 800,
            "device": "Back camera (browser)",
        })
    );
    let seconds = browser
        .script("return [recordSeconds(null), recordSeconds({clip: {min_duration_s: 5.1}}), recordSeconds({clip: {min_duration_s: 60}})];")
        .await;
    assert_eq!(seconds, json!([4, 5.6, 15]));
}

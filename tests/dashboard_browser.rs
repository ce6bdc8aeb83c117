//! The dashboard in a real headless browser: Debian's `chromium`, driven over the W3C
//! WebDriver protocol by `chromedriver` (plain JSON over HTTP with reqwest). Uploads a
//! synthetic clip through the form, watches it succeed, checks the RPM and both pictures, cancels
//! a queued job, and saves screenshots to `target/test-artifacts/`.
//!
//! Needs `chromium` and `chromedriver` on PATH (`scripts/setup.sh` installs both).

mod browser_support;
mod service_support;

use std::time::{Duration, Instant};

use browser_support::{Driver, artifacts_dir, driver_client, with_browser};
use serde_json::json;
use service_support::{TestServer, clip, metrics};
use spinrate::render::{PLOT_WIDTH, overlay_size};
use spinrate::service::Components;
use spinrate::service::access::{AuthMode, new_token, token_sha256};
use spinrate::service::job::timestamp_now;
use spinrate::service::store::{KeyLimits, KeyStore, NewKey, SqliteStore};

const JOB_LIMIT: Duration = Duration::from_secs(180);
/// The job view's final status, once it has one.
const FINISHED_STATUS: &str = "(() => { const s = document.getElementById('job-status'); \
     return s && ['succeeded', 'failed', 'canceled'].includes(s.textContent) && s.textContent; })()";
/// Both pictures' widths once both have loaded (a broken image has naturalWidth 0).
const PICTURE_WIDTHS: &str = "(() => { const o = document.getElementById('overlay-img'), \
     p = document.getElementById('plot-img'); return o && p && o.complete && p.complete \
     && o.naturalWidth > 0 && p.naturalWidth > 0 && [o.naturalWidth, p.naturalWidth]; })()";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clip_uploaded_through_the_dashboard_is_measured_and_shown() {
    let http = driver_client();
    let driver = Driver::start(&http).await;
    let server = TestServer::start(|c| c.workers = 1, Components::standard()).await;
    // Ingest only, so a job stays queued long enough to be canceled from the page.
    let idle = TestServer::start(|c| c.workers = 0, Components::standard()).await;
    // Needs an API key, which the page asks for.
    let token = new_token().unwrap();
    let keyed = TestServer::start(
        |c| {
            c.auth = AuthMode::Keys;
            c.workers = 1;
            std::fs::create_dir_all(&c.data_dir).unwrap();
            let store = SqliteStore::open(&c.data_dir.join("spinrate.db")).unwrap();
            let key = NewKey {
                name: "browser".into(),
                token_sha256: token_sha256(&token),
                admin: false,
                limits: KeyLimits {
                    uploads_per_minute: 10,
                    max_jobs_in_flight: 2,
                },
                created_at: timestamp_now(),
            };
            store.create_key(&key).unwrap().expect("a new key");
        },
        Components::standard(),
    )
    .await;
    let keyed_base = keyed.base.clone();
    let clips = tempfile::tempdir().unwrap();
    let clip_path = clip(clips.path(), "spin.mp4", 60.0, 60);
    let not_a_video = clips.path().join("notes.mp4");
    std::fs::write(&not_a_video, "these are notes, not a video").unwrap();
    let artifacts = artifacts_dir();
    let base = server.base.clone();
    let idle_base = idle.base.clone();
    let idle_http = http.clone();

    with_browser(&driver, &http, &[], |browser| async move {
        browser.goto(&format!("{base}/")).await;
        browser
            .wait_for(
                "the empty job list",
                "!document.getElementById('jobs-empty').hidden",
                Duration::from_secs(20),
            )
            .await;
        // Every form control has a label (accessible names for screen readers).
        let unlabelled = browser
            .script(
                "return [...document.querySelectorAll('input, select')] \
                 .filter(c => c.labels.length === 0).map(c => c.id);",
            )
            .await;
        assert_eq!(unlabelled, json!([]), "form controls without a label");

        // How results are summarised in the list (the page's own functions).
        let notes = browser
            .script(
                "return [resultNotes({status: 'ambiguous', candidates: [{}, {}, {}], \
                 flags: ['symmetric_object']}), rpmText({rpm: 59.987, rpm_uncertainty: 0.05})];",
            )
            .await;
        assert_eq!(
            notes,
            json!([["ambiguous — 3 candidates", "symmetric object"], "59.987 ± 0.050 RPM"])
        );
        // Without a clip the form says so at the file field and moves focus there.
        browser.click("#upload-button").await;
        browser
            .wait_for(
                "the missing-clip message",
                "!document.getElementById('video-error').hidden \
                 && document.activeElement.id === 'video' \
                 && document.getElementById('video').getAttribute('aria-invalid') === 'true'",
                Duration::from_secs(10),
            )
            .await;
        // A file that is not a video is refused by the service; the page shows its message.
        browser
            .type_into("#video", not_a_video.to_str().unwrap())
            .await;
        browser.click("#upload-button").await;
        let refusal = browser
            .wait_for(
                "the service's refusal",
                "document.getElementById('upload-status').textContent.includes('not_a_video') \
                 && document.getElementById('video-error').textContent",
                Duration::from_secs(20),
            )
            .await;
        assert!(!refusal.as_str().unwrap().is_empty());
        browser
            .full_page_screenshot(&artifacts.join("dashboard-form.png"))
            .await;

        browser
            .type_into("#video", clip_path.to_str().unwrap())
            .await;
        browser.type_into("#fps", "30").await;
        browser.type_into("#rpm-min", "20").await;
        browser.type_into("#rpm-max", "200").await;
        browser.click("#upload-button").await;

        let status = browser
            .wait_for(
                "the job to finish",
                FINISHED_STATUS,
                JOB_LIMIT,
            )
            .await;
        assert_eq!(status, "succeeded");
        let hash = browser.script("return location.hash;").await;
        assert!(hash.as_str().unwrap().starts_with("#/jobs/"), "{hash}");

        let rpm_text = browser
            .script("return document.getElementById('job-rpm').textContent;")
            .await;
        let rpm: f64 = rpm_text.as_str().unwrap().parse().expect("an RPM figure");
        assert!((rpm - 60.0).abs() < 1.5, "the page shows {rpm} RPM");

        // Both pictures loaded (a broken image has naturalWidth 0).
        let widths = browser
            .wait_for(
                "the pictures to load",
                PICTURE_WIDTHS,
                Duration::from_secs(20),
            )
            .await;
        assert_eq!(widths, json!([overlay_size(320, 320).0, PLOT_WIDTH]));

        // The list shows the job with its badge and figure, and the metadata is shown.
        let item = browser
            .wait_for(
                "the list to show the job succeeded",
                "(() => { const a = document.querySelector('.job-link'); \
                 return a && a.innerText.includes('succeeded') && a.innerText; })()",
                Duration::from_secs(20),
            )
            .await;
        let item = item.as_str().unwrap();
        assert!(item.contains("succeeded") && item.contains("RPM"), "{item}");
        let page = browser.script("return document.body.innerText;").await;
        let page = page.as_str().unwrap();
        for expected in ["20–200 RPM", "30.00 fps", "320 × 320 px", "Candidate speeds"] {
            assert!(page.contains(expected), "the job view lacks {expected:?}");
        }

        browser
            .full_page_screenshot(&artifacts.join("dashboard.png"))
            .await;

        // A phone-sized screen: one column, nothing wider than the screen.
        browser
            .cdp(
                "Emulation.setDeviceMetricsOverride",
                json!({"width": 390, "height": 844, "deviceScaleFactor": 2, "mobile": true}),
            )
            .await;
        let overflow = browser
            .wait_for(
                "the phone layout",
                "window.innerWidth === 390 && \
                 [document.documentElement.scrollWidth, window.innerWidth]",
                Duration::from_secs(10),
            )
            .await;
        assert_eq!(overflow, json!([390, 390]), "the page is wider than a phone");
        let panes = browser
            .script(
                "return ['jobs-pane', 'upload-pane', 'job-pane'].map(id => \
                 getComputedStyle(document.getElementById(id)).display);",
            )
            .await;
        assert_eq!(panes, json!(["none", "none", "block"]), "only the job on a phone");
        browser
            .full_page_screenshot(&artifacts.join("dashboard-phone.png"))
            .await;
        // Back to the list: on a phone it replaces the job view.
        browser.script("location.hash = '#/'; return null;").await;
        browser
            .wait_for(
                "the phone list",
                "getComputedStyle(document.getElementById('jobs-pane')).display === 'block' \
                 && getComputedStyle(document.getElementById('job-pane')).display === 'none'",
                Duration::from_secs(10),
            )
            .await;
        let width = browser
            .script("return document.documentElement.scrollWidth;")
            .await;
        assert_eq!(width, 390, "the phone list is wider than the screen");
        browser
            .full_page_screenshot(&artifacts.join("dashboard-phone-list.png"))
            .await;
        browser
            .cdp("Emulation.clearDeviceMetricsOverride", json!({}))
            .await;

        // Cancel: a queued job on the ingest-only server.
        browser.goto(&format!("{idle_base}/#/new")).await;
        browser
            .type_into("#video", clip_path.to_str().unwrap())
            .await;
        browser.click("#upload-button").await;
        browser
            .wait_for(
                "the queued job",
                "document.getElementById('job-status')?.textContent === 'queued' \
                 && document.getElementById('cancel-button')",
                Duration::from_secs(30),
            )
            .await;
        // While it waits, the page keeps polling; unchanged answers are empty 304s.
        let started = Instant::now();
        loop {
            let metrics = metrics(&idle_http, &idle_base).await;
            let not_modified = |route: &str| {
                metrics.contains(&format!(
                    "spinrate_http_requests_total{{route=\"{route}\",method=\"GET\",status=\"304\"}}"
                ))
            };
            if not_modified("/v1/jobs") && not_modified("/v1/jobs/{id}") {
                break;
            }
            assert!(
                started.elapsed() < Duration::from_secs(15),
                "the polls of an unchanged list and job were not answered 304:\n{metrics}"
            );
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
        browser.click("#cancel-button").await;
        browser
            .wait_for(
                "the job to be canceled",
                "document.getElementById('job-status')?.textContent === 'canceled'",
                Duration::from_secs(20),
            )
            .await;

        // A server with keys: the page asks for one, then uploads, polls and shows pictures
        // with it (sent as a header; the pictures are fetched, not linked).
        browser.goto(&format!("{keyed_base}/")).await;
        browser
            .wait_for(
                "the key prompt",
                "!document.getElementById('key-form').hidden",
                Duration::from_secs(20),
            )
            .await;
        browser.type_into("#api-key", &token).await;
        browser.click("#key-form button[type=submit]").await;
        browser
            .wait_for(
                "the signed-in empty list",
                "document.getElementById('key-form').hidden \
                 && !document.getElementById('jobs-empty').hidden \
                 && !document.getElementById('sign-out').hidden",
                Duration::from_secs(20),
            )
            .await;
        browser.script("location.hash = '#/new'; return null;").await;
        browser
            .type_into("#video", clip_path.to_str().unwrap())
            .await;
        browser.click("#upload-button").await;
        let status = browser
            .wait_for(
                "the keyed job to finish",
                FINISHED_STATUS,
                JOB_LIMIT,
            )
            .await;
        assert_eq!(status, "succeeded");
        browser
            .wait_for(
                "the keyed pictures to load",
                PICTURE_WIDTHS,
                Duration::from_secs(20),
            )
            .await;
        browser
    })
    .await;

    keyed.shutdown().await;
    idle.shutdown().await;
    server.shutdown().await;
}

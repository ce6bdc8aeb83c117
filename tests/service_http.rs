//! The service over real HTTP: a server on 127.0.0.1:0 with a fresh SQLite file and data
//! directory per test, synthetic clips, reqwest as the client.

mod service_support;

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use serde_json::Value;
use service_support::*;
use spinrate::engine::image::Frame;
use spinrate::engine::memory::measurement_memory;
use spinrate::engine::track::LucasKanade;
use spinrate::engine::{ClipInfo, Engine, EngineError, Track, Tracker};
use spinrate::service::Components;

const FINISH_LIMIT: Duration = Duration::from_secs(120);

/// Panics on its first call, then tracks normally.
struct PanicsOnce {
    fired: AtomicBool,
}

impl Tracker for PanicsOnce {
    fn name(&self) -> String {
        "panics-once".into()
    }

    fn track(&self, frames: &[Frame], queries: &[(f64, f64)]) -> Result<Vec<Track>, EngineError> {
        if !self.fired.swap(true, Ordering::SeqCst) {
            panic!("tracker exploded on purpose");
        }
        LucasKanade::default().track(frames, queries)
    }
}

fn engine_with(tracker: impl Tracker + 'static) -> Components {
    Components::with_engine(Engine::new(Box::new(tracker)))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_upload_is_measured_and_served_with_etags_diagnostics_and_metrics() {
    let server = TestServer::start(|c| c.workers = 1, Components::standard()).await;
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "spin.mp4", 60.0, 60);

    let metadata = r#"{"device": "test phone", "fps": 30, "expected_rpm": [20, 200]}"#;
    let response = upload(&server.client, &server.base, &clip, Some(metadata)).await;
    assert_eq!(response.status(), 202);
    let location = response.headers()["location"].to_str().unwrap().to_owned();
    let accepted: Value = response.json().await.unwrap();
    let id = accepted["id"].as_str().unwrap().to_owned();
    assert_eq!(location, format!("/v1/jobs/{id}"));
    assert!(matches!(
        accepted["status"].as_str(),
        Some("queued" | "running")
    ));
    // Sent in the older pair spelling, kept in the one spelling the API shares.
    assert_eq!(
        accepted["metadata"]["expected_rpm"],
        serde_json::json!({"min": 20.0, "max": 200.0})
    );
    assert_eq!(accepted["input"]["clip"]["width"], 320);
    assert!(accepted["created_at"].as_str().unwrap().ends_with('Z'));

    let job = wait_finished(&server.client, &server.base, &id, FINISH_LIMIT).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let result = &job["result"];
    let rpm = result["rpm"].as_f64().expect("an rpm");
    assert!(
        (rpm - 60.0).abs() < 1.5,
        "measured {rpm} RPM for a 60 RPM clip: {result}"
    );
    assert!(result["rpm_uncertainty"].as_f64().is_some());
    assert_eq!(result["status"], "ok");
    for key in ["candidates", "flags", "profile"] {
        assert!(result[key].is_array(), "result lacks {key}: {result}");
    }
    assert!(
        result.get("diagnostics").is_none(),
        "diagnostics belong to their own route"
    );
    assert_eq!(job["progress"], 1.0);
    assert_eq!(job["attempts"], 1);
    assert!(job["error"].is_null());

    // A polling dashboard gets 304 until the job changes.
    let first = server.get(&location).await;
    let etag = first.headers()["etag"].to_str().unwrap().to_owned();
    let again = server
        .client
        .get(server.url(&location))
        .header("If-None-Match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 304);
    assert_eq!(again.headers()["etag"].to_str().unwrap(), etag);

    let diagnostics: Value = server
        .get(&format!("{location}/diagnostics"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(diagnostics["job_id"], id.as_str());
    assert!(
        diagnostics["diagnostics"]["analysed_frames"]
            .as_u64()
            .unwrap()
            > 0
    );
    assert!(diagnostics["methods"].is_array());
    assert!(diagnostics["timings_ms"].is_object());

    let list = list_jobs(&server.client, &server.base, "?status=succeeded").await;
    assert_eq!(list["jobs"][0]["id"], id.as_str());
    assert!(list["next_cursor"].is_null());

    let metrics = metrics(&server.client, &server.base).await;
    assert!(
        metrics.contains("spinrate_jobs_finished_total{status=\"succeeded\"} 1"),
        "{metrics}"
    );
    assert!(
        metrics.contains("spinrate_job_duration_seconds_count 1"),
        "{metrics}"
    );
    assert!(
        metrics.contains(
            "spinrate_http_requests_total{route=\"/v1/jobs\",method=\"POST\",status=\"202\"} 1"
        ),
        "{metrics}"
    );
    let ready = server.get("/readyz").await;
    assert_eq!(ready.status(), 200);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_input_gets_a_clear_error_and_nothing_is_stored() {
    let clips = tempfile::tempdir().unwrap();
    let good = std::fs::read(clip(clips.path(), "good.mp4", 60.0, 30)).unwrap();
    let long = std::fs::read(clip(clips.path(), "long.mp4", 60.0, 60)).unwrap();
    // Room for the long clip, so that it is refused for its duration and not its size.
    let max_upload_bytes = long.len() as u64 + 1000;
    let server = TestServer::start(
        |c| {
            c.workers = 0;
            c.max_upload_bytes = max_upload_bytes;
            c.limits.max_duration_s = 1.5;
        },
        Components::standard(),
    )
    .await;
    let (client, base) = (&server.client, server.base.as_str());

    let not_video = upload_bytes(
        client,
        base,
        b"hello, not a video\n".repeat(50),
        "a.mp4",
        None,
        None,
    )
    .await;
    assert_eq!(expect_error(not_video, 415).await["code"], "not_a_video");

    let truncated = good[..good.len() / 2].to_vec();
    let error = expect_error(
        upload_bytes(client, base, truncated, "t.mp4", None, None).await,
        422,
    )
    .await;
    assert_eq!(error["code"], "corrupt_video", "{error}");

    let empty = upload_bytes(client, base, Vec::new(), "e.mp4", None, None).await;
    assert_eq!(expect_error(empty, 422).await["code"], "empty_file");

    let oversized = vec![7u8; max_upload_bytes as usize + 1];
    let too_large = upload_bytes(client, base, oversized, "big.mp4", None, None).await;
    assert_eq!(
        expect_error(too_large, 413).await["code"],
        "upload_too_large"
    );

    let too_long = upload_bytes(client, base, long, "long.mp4", None, None).await;
    assert_eq!(expect_error(too_long, 422).await["code"], "clip_too_long");

    let not_json = upload_bytes(client, base, good.clone(), "g.mp4", Some("{fps: 30"), None).await;
    assert_eq!(
        expect_error(not_json, 422).await["code"],
        "metadata_not_json"
    );

    let out_of_range = upload_bytes(
        client,
        base,
        good.clone(),
        "g.mp4",
        Some(r#"{"fps": 30, "expected_rpm": [500, 100]}"#),
        None,
    )
    .await;
    let error = expect_error(out_of_range, 422).await;
    assert_eq!(error["code"], "invalid_metadata");
    assert_eq!(error["field"], "expected_rpm");

    let roi_outside = upload_bytes(
        client,
        base,
        good.clone(),
        "g.mp4",
        Some(r#"{"roi": [300, 0, 100, 100]}"#),
        None,
    )
    .await;
    assert_eq!(expect_error(roi_outside, 422).await["field"], "roi");

    let no_video = server
        .client
        .post(server.url("/v1/jobs"))
        .multipart(reqwest::multipart::Form::new().text("metadata", "{}"))
        .send()
        .await
        .unwrap();
    assert_eq!(expect_error(no_video, 400).await["code"], "missing_video");

    let not_multipart = client
        .post(server.url("/v1/jobs"))
        .body("raw")
        .send()
        .await
        .unwrap();
    assert_eq!(
        expect_error(not_multipart, 400).await["code"],
        "invalid_multipart"
    );

    for id in ["0190a1b2-c3d4-7e5f-8a9b-0c1d2e3f4a5b", "not-a-uuid"] {
        for path in [
            format!("/v1/jobs/{id}"),
            format!("/v1/jobs/{id}/diagnostics"),
        ] {
            let missing = server.get(&path).await;
            assert_eq!(expect_error(missing, 404).await["code"], "job_not_found");
        }
        let cancel = server.cancel(id).await;
        assert_eq!(expect_error(cancel, 404).await["code"], "job_not_found");
    }
    let bad_query = server.get("/v1/jobs?limit=0").await;
    assert_eq!(expect_error(bad_query, 400).await["field"], "limit");
    let bad_status = server.get("/v1/jobs?status=done").await;
    assert_eq!(expect_error(bad_status, 400).await["field"], "status");

    // The server is still up, stored no job and left no file behind.
    assert_eq!(server.get("/healthz").await.status(), 200);
    assert_eq!(
        list_jobs(client, base, "").await["jobs"],
        serde_json::json!([])
    );
    assert_eq!(
        server.stored_files().await,
        Vec::<std::path::PathBuf>::new()
    );
    // And a good clip is still accepted.
    let accepted = upload_bytes(client, base, good, "good.mp4", Some(r#"{"fps": 30}"#), None).await;
    assert_eq!(accepted.status(), 202);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_clip_over_the_job_memory_budget_is_refused_and_nothing_is_stored() {
    // Just under what the shortest 320×320 clip needs, so the synthetic clip exceeds it
    // whatever frame count the probe reports; the 768 MiB default takes it (other tests).
    let smallest = ClipInfo {
        width: 320,
        height: 320,
        frame_count: 1,
        ..ClipInfo::default()
    };
    let budget = measurement_memory(&smallest).total - 1;
    let server = TestServer::start(
        |c| {
            c.workers = 0;
            c.max_job_memory = budget;
        },
        Components::standard(),
    )
    .await;
    let (client, base) = (&server.client, server.base.as_str());
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "spin.mp4", 60.0, 30);

    let error = expect_error(upload(client, base, &clip, None).await, 422).await;
    assert_eq!(error["code"], "clip_too_demanding", "{error}");
    let message = error["message"].as_str().unwrap();
    assert!(
        message.contains("MiB") && message.contains("lower resolution"),
        "{message}"
    );

    assert_eq!(
        list_jobs(client, base, "").await["jobs"],
        serde_json::json!([])
    );
    assert_eq!(
        server.stored_files().await,
        Vec::<std::path::PathBuf>::new()
    );
    let metrics = metrics(client, base).await;
    assert!(
        metrics.contains("spinrate_uploads_rejected_total{code=\"clip_too_demanding\"} 1"),
        "{metrics}"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_retried_upload_with_the_same_key_returns_the_first_job() {
    let server = TestServer::start(|c| c.workers = 0, Components::standard()).await;
    let (client, base) = (&server.client, server.base.as_str());
    let clips = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(clip(clips.path(), "a.mp4", 60.0, 30)).unwrap();
    let other = std::fs::read(clip(clips.path(), "b.mp4", 90.0, 30)).unwrap();
    let meta = Some(r#"{"fps": 30}"#);

    let first = upload_bytes(
        client,
        base,
        bytes.clone(),
        "a.mp4",
        meta,
        Some("phone-42-upload-7"),
    )
    .await;
    assert_eq!(first.status(), 202);
    assert!(first.headers().get("idempotent-replayed").is_none());
    let first: Value = first.json().await.unwrap();

    let retry = upload_bytes(
        client,
        base,
        bytes.clone(),
        "a.mp4",
        meta,
        Some("phone-42-upload-7"),
    )
    .await;
    assert_eq!(retry.status(), 202);
    assert_eq!(retry.headers()["idempotent-replayed"], "true");
    assert_eq!(
        retry.headers()["location"].to_str().unwrap(),
        format!("/v1/jobs/{}", first["id"].as_str().unwrap())
    );
    let retry: Value = retry.json().await.unwrap();
    assert_eq!(retry["id"], first["id"]);

    let misuse = upload_bytes(
        client,
        base,
        other,
        "b.mp4",
        meta,
        Some("phone-42-upload-7"),
    )
    .await;
    assert_eq!(
        expect_error(misuse, 422).await["code"],
        "idempotency_key_reused"
    );

    let bad_key = upload_bytes(client, base, bytes.clone(), "a.mp4", meta, Some("  ")).await;
    assert_eq!(
        expect_error(bad_key, 400).await["code"],
        "invalid_idempotency_key"
    );

    let list = list_jobs(client, base, "").await;
    assert_eq!(list["jobs"].as_array().unwrap().len(), 1);
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_answers_503_with_retry_after_and_keeps_what_it_accepted() {
    let server = TestServer::start(
        |c| {
            c.workers = 0;
            c.queue_capacity = 2;
        },
        Components::standard(),
    )
    .await;
    let (client, base) = (&server.client, server.base.as_str());
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 30);
    let first = submit(client, base, &clip).await;
    let second = submit(client, base, &clip).await;

    let refused = upload(client, base, &clip, None).await;
    let retry_after: u64 = refused.headers()["retry-after"]
        .to_str()
        .unwrap()
        .parse()
        .expect("Retry-After is whole seconds");
    assert!(retry_after >= 1);
    assert_eq!(expect_error(refused, 503).await["code"], "queue_full");

    let list = list_jobs(client, base, "?status=queued").await;
    let ids: Vec<&str> = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|j| j["id"].as_str().unwrap())
        .collect();
    assert_eq!(ids, vec![second.as_str(), first.as_str()], "newest first");

    // Cancelling a queued job frees its slot.
    let canceled = server.cancel(&first).await;
    assert_eq!(canceled.status(), 200);
    submit(client, base, &clip).await;

    // Pagination walks the three jobs newest first.
    let page = list_jobs(client, base, "?limit=2").await;
    assert_eq!(page["jobs"].as_array().unwrap().len(), 2);
    let cursor = page["next_cursor"]
        .as_str()
        .expect("a next page")
        .to_owned();
    let rest = list_jobs(client, base, &format!("?limit=2&cursor={cursor}")).await;
    assert_eq!(rest["jobs"][0]["id"], first.as_str());
    assert!(rest["next_cursor"].is_null());
    let ready = server.get("/readyz").await;
    assert_eq!(
        ready.status(),
        200,
        "0 of 0 workers is a healthy ingest-only service"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queued_and_running_jobs_can_be_canceled_and_finished_ones_cannot() {
    let server = TestServer::start(
        |c| c.workers = 1,
        engine_with(SlowTracker {
            delay: Duration::from_secs(3),
        }),
    )
    .await;
    let (client, base) = (&server.client, server.base.as_str());
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 30);
    let running = submit(client, base, &clip).await;
    let queued = submit(client, base, &clip).await;
    wait_running(client, base, &running, FINISH_LIMIT).await;

    let response = server.cancel(&queued).await;
    assert_eq!(response.status(), 200);
    let job: Value = response.json().await.unwrap();
    assert_eq!(job["status"], "canceled");

    let response = server.cancel(&running).await;
    assert_eq!(response.status(), 202);
    let job: Value = response.json().await.unwrap();
    assert_eq!(
        (job["status"].as_str(), job["cancel_requested"].as_bool()),
        (Some("running"), Some(true))
    );
    let job = wait_finished(client, base, &running, FINISH_LIMIT).await;
    assert_eq!(job["status"], "canceled", "{job}");
    assert!(job["result"].is_null());

    for id in [&queued, &running] {
        let again = server.cancel(id).await;
        assert_eq!(
            expect_error(again, 409).await["code"],
            "job_already_finished"
        );
        let diagnostics = server.get(&format!("/v1/jobs/{id}/diagnostics")).await;
        assert_eq!(
            expect_error(diagnostics, 404).await["code"],
            "no_diagnostics"
        );
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_over_its_time_limit_fails_with_job_timeout() {
    let server = TestServer::start(
        |c| {
            c.workers = 1;
            c.job_timeout = Duration::from_millis(500);
        },
        engine_with(SlowTracker {
            delay: Duration::from_secs(2),
        }),
    )
    .await;
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 30);
    let id = submit(&server.client, &server.base, &clip).await;
    let diagnostics = server.get(&format!("/v1/jobs/{id}/diagnostics")).await;
    assert_eq!(
        expect_error(diagnostics, 409).await["code"],
        "job_not_finished"
    );
    let job = wait_finished(&server.client, &server.base, &id, FINISH_LIMIT).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["error"]["code"], "job_timeout");
    let metrics = metrics(&server.client, &server.base).await;
    assert!(
        metrics.contains("spinrate_job_failures_total{code=\"job_timeout\"} 1"),
        "{metrics}"
    );
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_panicking_measurement_fails_only_its_own_job() {
    let server = TestServer::start(
        |c| c.workers = 1,
        engine_with(PanicsOnce {
            fired: AtomicBool::new(false),
        }),
    )
    .await;
    let (client, base) = (&server.client, server.base.as_str());
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 60);
    let doomed = submit(client, base, &clip).await;
    let fine = submit(client, base, &clip).await;

    let job = wait_finished(client, base, &doomed, FINISH_LIMIT).await;
    assert_eq!(job["status"], "failed", "{job}");
    assert_eq!(job["error"]["code"], "engine_crashed");
    assert!(
        job["error"]["message"]
            .as_str()
            .unwrap()
            .contains("exploded on purpose")
    );

    let job = wait_finished(client, base, &fine, FINISH_LIMIT).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let ready = server.get("/readyz").await;
    assert_eq!(ready.status(), 200, "the worker survived the panic");
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_api_description_is_served_and_a_stray_route_points_to_it() {
    let server = TestServer::start(|_| {}, Components::standard()).await;
    let response = server.get("/openapi.yaml").await;
    assert_eq!(response.status(), 200);
    let content_type = response.headers()[reqwest::header::CONTENT_TYPE].clone();
    assert!(
        content_type
            .to_str()
            .unwrap()
            .starts_with("application/yaml")
    );
    let served = response.text().await.unwrap();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/openapi.yaml");
    assert_eq!(served, std::fs::read_to_string(path).unwrap());
    let stray = expect_error(server.get("/v1/nowhere").await, 404).await;
    assert!(
        stray["message"].as_str().unwrap().contains("/openapi.yaml"),
        "{stray}"
    );
    server.shutdown().await;
}

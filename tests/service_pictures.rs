//! The diagnostic pictures over real HTTP: drawn by the worker for a succeeded job, served as
//! PNGs of the announced size; clear errors for unknown, unfinished, failed and canceled jobs;
//! and the job list's ETag that lets a polling dashboard get 304s.

mod service_support;

use std::time::Duration;

use serde_json::Value;
use service_support::*;
use spinrate::render::{CENTRE_COLOUR, PLOT_HEIGHT, PLOT_WIDTH, overlay_size};
use spinrate::service::Components;

const FINISH_LIMIT: Duration = Duration::from_secs(120);
const PICTURES: [&str; 2] = ["overlay.png", "plot.png"];

async fn png(server: &TestServer, path: &str) -> (reqwest::header::HeaderMap, image::RgbImage) {
    let response = server.get(path).await;
    assert_eq!(response.status(), 200, "{path}");
    let headers = response.headers().clone();
    assert_eq!(headers["content-type"], "image/png", "{path}");
    let bytes = response.bytes().await.unwrap();
    let image = image::load_from_memory(&bytes)
        .unwrap_or_else(|e| panic!("{path} is not a PNG: {e}"))
        .to_rgb8();
    (headers, image)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_succeeded_job_has_an_overlay_and_a_plot_of_the_announced_size() {
    let server = TestServer::start(|c| c.workers = 1, Components::standard()).await;
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "spin.mp4", 60.0, 60);
    let id = submit(&server.client, &server.base, &clip).await;
    let job = wait_finished(&server.client, &server.base, &id, FINISH_LIMIT).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(
        job["links"]["overlay"],
        format!("/v1/jobs/{id}/overlay.png")
    );
    assert_eq!(job["links"]["plot"], format!("/v1/jobs/{id}/plot.png"));

    // The 320×320 clip is measured at full size; its overlay is the frame enlarged to 640 px
    // above a legend.
    let (headers, overlay) = png(&server, &format!("/v1/jobs/{id}/overlay.png")).await;
    assert_eq!(overlay.dimensions(), overlay_size(320, 320));
    assert!(
        headers["cache-control"]
            .to_str()
            .unwrap()
            .contains("immutable")
    );
    let upscale = f64::from(overlay.width()) / 320.0;
    let diagnostics: Value = server
        .get(&format!("/v1/jobs/{id}/diagnostics"))
        .await
        .json()
        .await
        .unwrap();
    let centre = &diagnostics["diagnostics"]["object_ellipse"];
    let to_pixel = |v: &Value| ((v.as_f64().unwrap() + 0.5) * upscale - 0.5).round() as u32;
    let (x, y) = (to_pixel(&centre["cx"]), to_pixel(&centre["cy"]));
    assert_eq!(
        overlay.get_pixel(x, y).0,
        CENTRE_COLOUR,
        "the rotation centre is drawn at ({x}, {y})"
    );
    // The synthetic disc is centred in the picture.
    assert!((f64::from(x) - 319.5).abs() < 8.0 && (f64::from(y) - 319.5).abs() < 8.0);

    let (headers, plot) = png(&server, &format!("/v1/jobs/{id}/plot.png")).await;
    assert_eq!(plot.dimensions(), (PLOT_WIDTH, PLOT_HEIGHT));

    // Revalidation answers 304 without the picture.
    let etag = headers["etag"].to_str().unwrap().to_owned();
    let again = server
        .client
        .get(server.url(&format!("/v1/jobs/{id}/plot.png")))
        .header("If-None-Match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(again.status(), 304);
    assert!(again.bytes().await.unwrap().is_empty());

    // A job whose window holds too few frames fails: there is nothing to draw.
    let response = upload(
        &server.client,
        &server.base,
        &clip,
        Some(r#"{"window": [0, 0.1]}"#),
    )
    .await;
    assert_eq!(response.status(), 202);
    let failed: Value = response.json().await.unwrap();
    let failed_id = failed["id"].as_str().unwrap();
    let job = wait_finished(&server.client, &server.base, failed_id, FINISH_LIMIT).await;
    assert_eq!(job["status"], "failed", "{job}");
    for picture in PICTURES {
        let error = expect_error(
            server.get(&format!("/v1/jobs/{failed_id}/{picture}")).await,
            404,
        )
        .await;
        assert_eq!(error["code"], "no_diagnostics");
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pictures_of_a_running_job_answer_409() {
    let components = Components::standard_with_tracker(Box::new(SlowTracker {
        delay: Duration::from_secs(3),
    }));
    let server = TestServer::start(|c| c.workers = 1, components).await;
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "spin.mp4", 60.0, 60);
    let id = submit(&server.client, &server.base, &clip).await;
    wait_running(&server.client, &server.base, &id, FINISH_LIMIT).await;
    for picture in PICTURES {
        let error = expect_error(server.get(&format!("/v1/jobs/{id}/{picture}")).await, 409).await;
        assert_eq!(error["code"], "job_not_finished");
    }
    // Once it has finished, the pictures are there.
    let job = wait_finished(&server.client, &server.base, &id, FINISH_LIMIT).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    for picture in PICTURES {
        png(&server, &format!("/v1/jobs/{id}/{picture}")).await;
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pictures_of_unknown_queued_and_canceled_jobs_get_clear_errors() {
    // Ingest only: uploaded jobs stay queued.
    let server = TestServer::start(|c| c.workers = 0, Components::standard()).await;
    for path in [
        "/v1/jobs/0190a1b2-c3d4-7e5f-8a9b-0c1d2e3f4a5b/overlay.png",
        "/v1/jobs/not-a-uuid/plot.png",
    ] {
        let error = expect_error(server.get(path).await, 404).await;
        assert_eq!(error["code"], "job_not_found", "{path}");
    }
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "spin.mp4", 60.0, 30);
    let id = submit(&server.client, &server.base, &clip).await;
    for picture in PICTURES {
        let error = expect_error(server.get(&format!("/v1/jobs/{id}/{picture}")).await, 409).await;
        assert_eq!(error["code"], "job_not_finished");
        assert!(error["message"].as_str().unwrap().contains("queued"));
    }
    let canceled = server.cancel(&id).await;
    assert_eq!(canceled.status(), 200);
    for picture in PICTURES {
        let error = expect_error(server.get(&format!("/v1/jobs/{id}/{picture}")).await, 404).await;
        assert_eq!(error["code"], "no_diagnostics");
    }
    server.shutdown().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_job_list_answers_304_until_a_job_on_it_changes() {
    let server = TestServer::start(|c| c.workers = 0, Components::standard()).await;
    let list = |etag: Option<String>| {
        let mut request = server.client.get(server.url("/v1/jobs?limit=5"));
        if let Some(etag) = etag {
            request = request.header("If-None-Match", etag);
        }
        request.send()
    };
    let etag_of =
        |response: &reqwest::Response| response.headers()["etag"].to_str().unwrap().to_owned();
    let empty = list(None).await.unwrap();
    assert_eq!(empty.status(), 200);
    let empty_etag = etag_of(&empty);
    let unchanged = list(Some(empty_etag.clone())).await.unwrap();
    assert_eq!(unchanged.status(), 304);
    assert_eq!(etag_of(&unchanged), empty_etag);
    assert!(unchanged.bytes().await.unwrap().is_empty());

    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "spin.mp4", 60.0, 30);
    let id = submit(&server.client, &server.base, &clip).await;
    let added = list(Some(empty_etag.clone())).await.unwrap();
    assert_eq!(added.status(), 200, "a new job changes the page");
    let added_etag = etag_of(&added);
    assert_ne!(added_etag, empty_etag);
    assert_eq!(list(Some(added_etag.clone())).await.unwrap().status(), 304);

    // Canceling changes the job's revision, so the page changes too.
    let canceled = server.cancel(&id).await;
    assert_eq!(canceled.status(), 200);
    let changed = list(Some(added_etag.clone())).await.unwrap();
    assert_eq!(changed.status(), 200);
    let body: Value = changed.json().await.unwrap();
    assert_eq!(body["jobs"][0]["status"], "canceled");
    server.shutdown().await;
}

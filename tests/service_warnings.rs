//! Upload checks over real HTTP: capture warnings judged when a job is accepted, shown on the
//! job, kept in the SQLite file across a restart.

mod service_support;

use std::time::Duration;

use serde_json::Value;
use service_support::*;
use spinrate::service::{Components, Config};

const FINISH_LIMIT: Duration = Duration::from_secs(120);

fn codes(job: &Value) -> Vec<String> {
    job["warnings"]
        .as_array()
        .unwrap_or_else(|| panic!("no warnings array on {job}"))
        .iter()
        .map(|w| {
            assert!(
                w["message"].as_str().is_some_and(|m| !m.is_empty()),
                "warning without a message: {w}"
            );
            w["code"].as_str().expect("warning code").to_owned()
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_badly_filmed_upload_carries_its_warnings_through_the_job_and_a_restart() {
    let mut server = TestServer::start(|c| c.workers = 1, Components::standard()).await;
    let clips = tempfile::tempdir().unwrap();
    // 20 frames at 30 fps of a 320×320 picture.
    let short = clip(clips.path(), "short.mp4", 120.0, 20);
    // 3 arms at 30 fps alias from 300 RPM, inside 100–500 RPM; one turn at 100 RPM needs
    // 1 + 30·60/100 = 19 frames but a measurement at least 30; a 60 px ROI is a 30 px radius,
    // π·30²/320² = 2.8 % of the picture.
    let metadata = r#"{"fps": 30, "blade_count": 3, "expected_rpm": [100, 500],
                       "roi": {"x": 130, "y": 130, "width": 60, "height": 60}}"#;
    let response = upload(&server.client, &server.base, &short, Some(metadata)).await;
    assert_eq!(response.status(), 202);
    let accepted: Value = response.json().await.unwrap();
    let id = accepted["id"].as_str().unwrap().to_owned();
    let expected = ["aliasing_risk", "clip_too_short", "object_too_small"];
    assert_eq!(codes(&accepted), expected, "{accepted}");
    let aliasing = accepted["warnings"][0]["message"].as_str().unwrap();
    assert!(
        aliasing.contains("from 300 RPM") && aliasing.contains("mark one arm"),
        "{aliasing}"
    );
    let short_message = accepted["warnings"][1]["message"].as_str().unwrap();
    assert!(short_message.contains("20 frames"), "{short_message}");

    // A well-filmed clip with the same camera gets none.
    let good = clip(clips.path(), "good.mp4", 60.0, 60);
    let response = upload(&server.client, &server.base, &good, Some(r#"{"fps": 30}"#)).await;
    assert_eq!(response.status(), 202);
    let good_job: Value = response.json().await.unwrap();
    assert_eq!(good_job["warnings"], serde_json::json!([]), "{good_job}");

    // The job is still measured, and keeps its warnings once finished.
    let finished = wait_finished(&server.client, &server.base, &id, FINISH_LIMIT).await;
    assert_eq!(codes(&finished), expected, "{finished}");
    assert_eq!(finished["warnings"], accepted["warnings"]);
    let list = list_jobs(&server.client, &server.base, "").await;
    let listed = list["jobs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|job| job["id"] == id.as_str())
        .expect("the job is listed");
    assert_eq!(listed["warnings"], accepted["warnings"]);
    let good_id = good_job["id"].as_str().unwrap();
    wait_finished(&server.client, &server.base, good_id, FINISH_LIMIT).await;

    // A new process on the same data directory reads them back from the database.
    server.service.take().expect("running").shutdown().await;
    let mut config = Config::new(server.data_dir.path(), "127.0.0.1:0");
    config.backend = server.backend.clone();
    let restarted = spinrate::service::start(config, Components::standard())
        .await
        .expect("service restarts");
    let base = format!("http://{}", restarted.local_addr());
    let reread = get_job(&server.client, &base, &id).await;
    assert_eq!(reread["warnings"], accepted["warnings"], "{reread}");
    restarted.shutdown().await;
}

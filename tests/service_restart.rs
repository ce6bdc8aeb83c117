//! Restart safety with the real binary: `kill -9` mid-job and SIGTERM, then a fresh process on
//! the same data directory. Every acknowledged job must finish, exactly once.

mod service_support;

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::Value;
use service_support::*;
use spinrate::service::job::timestamp_now;

const FINISH_LIMIT: Duration = Duration::from_secs(180);
/// `spinrate serve` open on a free loopback port; the data directory follows.
const SERVE_ARGS: [&str; 5] = [
    "serve",
    "--no-auth",
    "--listen",
    "127.0.0.1:0",
    "--data-dir",
];

struct ServerProcess {
    child: Child,
    base: String,
}

impl ServerProcess {
    /// Starts `spinrate serve` on port 0 and reads the address from its first stdout line.
    fn spawn(fixture: &Fixture, extra: &[&str]) -> Self {
        let data_dir = &fixture.data_dir;
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(data_dir.with_extension("log"))
            .unwrap();
        let mut child = Command::new(env!("CARGO_BIN_EXE_spinrate"))
            .args(SERVE_ARGS)
            .arg(data_dir)
            .args(&fixture.backend)
            .args(extra)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log)
            .spawn()
            .expect("spawn spinrate serve");
        let stdout = child.stdout.take().unwrap();
        let (sender, receiver) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = sender.send(line);
        });
        let line = receiver
            .recv_timeout(Duration::from_secs(60))
            .expect("the server reports its address");
        let addr = line
            .trim()
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("unexpected first line {line:?}"))
            .to_owned();
        Self {
            child,
            base: format!("http://{addr}"),
        }
    }

    fn kill_9(mut self) {
        self.child.kill().expect("SIGKILL");
        self.child.wait().unwrap();
    }

    /// Sends SIGTERM and waits for a clean exit.
    fn terminate(mut self, limit: Duration) {
        let status = Command::new("kill")
            .args(["-TERM", &self.child.id().to_string()])
            .status()
            .unwrap();
        assert!(status.success());
        let started = std::time::Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                assert!(status.success(), "serve exited with {status}");
                return;
            }
            assert!(
                started.elapsed() < limit,
                "serve did not stop after SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for ServerProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

async fn all_jobs(client: &reqwest::Client, base: &str) -> Vec<Value> {
    list_jobs(client, base, "?limit=100").await["jobs"]
        .as_array()
        .unwrap()
        .clone()
}

/// A temporary root, its data directory, a 60 RPM clip, a client, and the flags of the
/// stores every server of the test shares (none for SQLite in the data directory; a short
/// lease with a shared store, so a killed server's job is taken back soon).
struct Fixture {
    _root: tempfile::TempDir,
    data_dir: PathBuf,
    clip: PathBuf,
    client: reqwest::Client,
    backend: Vec<String>,
}

fn fixture() -> Fixture {
    let root = tempfile::tempdir().unwrap();
    let data_dir = root.path().join("data");
    let clip = clip(root.path(), "spin.mp4", 60.0, 90);
    let mut backend = Vec::new();
    if let Some(shared) = shared_backend() {
        backend = backend_args(&shared);
        backend.extend(["--lease-secs".to_owned(), "2".to_owned()]);
    }
    Fixture {
        _root: root,
        data_dir,
        clip,
        client: client(),
        backend,
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_mid_job_then_restart_finishes_every_job_exactly_once() {
    let fx = fixture();

    let server = ServerProcess::spawn(&fx, &["--workers", "1"]);
    let mut ids = Vec::new();
    for _ in 0..3 {
        ids.push(submit(&fx.client, &server.base, &fx.clip).await);
    }
    wait_running(&fx.client, &server.base, &ids[0], FINISH_LIMIT).await;
    let killed_at = timestamp_now();
    server.kill_9();

    let server = ServerProcess::spawn(&fx, &["--workers", "1"]);
    for id in &ids {
        wait_finished(&fx.client, &server.base, id, FINISH_LIMIT).await;
    }
    let jobs = all_jobs(&fx.client, &server.base).await;
    let listed: BTreeSet<&str> = jobs.iter().map(|j| j["id"].as_str().unwrap()).collect();
    assert_eq!(
        listed,
        ids.iter().map(String::as_str).collect(),
        "exactly the acknowledged jobs"
    );
    let mut finished_before_kill = 0;
    for job in &jobs {
        assert_eq!(job["status"], "succeeded", "{job}");
        let rpm = job["result"]["rpm"].as_f64().unwrap();
        assert!((rpm - 60.0).abs() < 1.5, "{rpm} RPM: {job}");
        let attempts = job["attempts"].as_i64().unwrap();
        let before_kill = job["finished_at"].as_str().unwrap() <= killed_at.as_str();
        finished_before_kill += usize::from(before_kill);
        assert!((1..=2).contains(&attempts), "{job}");
        if job["id"] == ids[0].as_str() {
            assert!(
                before_kill || attempts == 2,
                "the job running at the kill must have run again: {job}"
            );
        }
    }
    // The second process finished each remaining job once: no job was measured twice by it.
    let metrics = metrics(&fx.client, &server.base).await;
    let expected = format!(
        "spinrate_jobs_finished_total{{status=\"succeeded\"}} {}",
        3 - finished_before_kill
    );
    assert!(metrics.contains(&expected), "want {expected} in {metrics}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_lets_the_running_job_finish_and_leaves_queued_ones_for_the_next_start() {
    let fx = fixture();

    let server = ServerProcess::spawn(&fx, &["--workers", "1", "--shutdown-grace-secs", "120"]);
    let running = submit(&fx.client, &server.base, &fx.clip).await;
    let queued = submit(&fx.client, &server.base, &fx.clip).await;
    wait_running(&fx.client, &server.base, &running, FINISH_LIMIT).await;
    server.terminate(Duration::from_secs(150));
    let stopped_at = timestamp_now();

    // Ingest-only restart: look at the stored state without running anything.
    let server = ServerProcess::spawn(&fx, &["--workers", "0"]);
    let first = get_job(&fx.client, &server.base, &running).await;
    assert_eq!(
        first["status"], "succeeded",
        "finished within the grace period: {first}"
    );
    assert_eq!(first["attempts"], 1);
    assert!(first["finished_at"].as_str().unwrap() <= stopped_at.as_str());
    let second = get_job(&fx.client, &server.base, &queued).await;
    assert_eq!(second["status"], "queued", "{second}");
    assert_eq!(second["attempts"], 0);
    server.terminate(Duration::from_secs(30));

    let server = ServerProcess::spawn(&fx, &["--workers", "1"]);
    let second = wait_finished(&fx.client, &server.base, &queued, FINISH_LIMIT).await;
    assert_eq!(second["status"], "succeeded", "{second}");
    assert_eq!(second["attempts"], 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_job_still_running_after_the_grace_period_runs_again_on_the_next_start() {
    let fx = fixture();

    let server = ServerProcess::spawn(&fx, &["--workers", "1", "--shutdown-grace-secs", "0.01"]);
    let id = submit(&fx.client, &server.base, &fx.clip).await;
    wait_running(&fx.client, &server.base, &id, FINISH_LIMIT).await;
    server.terminate(Duration::from_secs(60));
    let stopped_at = timestamp_now();

    let server = ServerProcess::spawn(&fx, &["--workers", "1"]);
    let job = wait_finished(&fx.client, &server.base, &id, FINISH_LIMIT).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    // Either the engine finished before it saw the stop request (one attempt, in the first
    // process), or it was stopped and measured again by the second.
    let finished_by_first = job["finished_at"].as_str().unwrap() <= stopped_at.as_str();
    match job["attempts"].as_i64() {
        Some(1) => assert!(finished_by_first, "{job}"),
        Some(2) => assert!(!finished_by_first, "{job}"),
        _ => panic!("unexpected attempts: {job}"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_server_on_the_same_folder_exits_at_once_and_changes_nothing() {
    let fx = fixture();

    let server = ServerProcess::spawn(&fx, &["--workers", "1"]);
    let running = submit(&fx.client, &server.base, &fx.clip).await;
    wait_running(&fx.client, &server.base, &running, FINISH_LIMIT).await;

    let second = Command::new(env!("CARGO_BIN_EXE_spinrate"))
        .args(SERVE_ARGS)
        .arg(&fx.data_dir)
        .args(&fx.backend)
        .stdin(Stdio::null())
        .output()
        .expect("run a second spinrate serve");
    assert!(!second.status.success(), "the second server must not start");
    let stderr = String::from_utf8_lossy(&second.stderr);
    assert!(
        stderr.contains("in use by another spinrate process"),
        "stderr: {stderr}"
    );
    assert!(second.stdout.is_empty(), "it never listened");

    // The live instance's running job was not put back in the queue: it finishes, once.
    let job = wait_finished(&fx.client, &server.base, &running, FINISH_LIMIT).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(job["attempts"], 1, "{job}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_log_destination_drops_lines_and_the_service_keeps_working() {
    let fx = fixture();
    let dev_full = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/full")
        .expect("/dev/full");
    let mut child = Command::new(env!("CARGO_BIN_EXE_spinrate"))
        .args(SERVE_ARGS)
        .arg(&fx.data_dir)
        .args(&fx.backend)
        .args(["--workers", "1"])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(dev_full)
        .spawn()
        .expect("spawn spinrate serve");
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let base = format!(
        "http://{}",
        line.trim()
            .strip_prefix("listening on ")
            .unwrap_or_else(|| panic!("it did not start: {line:?}"))
    );
    let id = submit(&fx.client, &base, &fx.clip).await;
    let job = wait_finished(&fx.client, &base, &id, FINISH_LIMIT).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    let ready = fx
        .client
        .get(format!("{base}/readyz"))
        .send()
        .await
        .unwrap();
    assert_eq!(ready.status(), 200);
    let metrics = metrics(&fx.client, &base).await;
    let dropped: u64 = metrics
        .lines()
        .find_map(|l| l.strip_prefix("spinrate_log_lines_dropped_total "))
        .expect("the dropped-lines counter")
        .parse()
        .unwrap();
    assert!(dropped > 0, "every log line so far was dropped: {metrics}");
    assert!(metrics.contains("spinrate_workers_alive 1\n"), "{metrics}");
    let _ = child.kill();
    let _ = child.wait();
}

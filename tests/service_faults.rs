//! Storage faults while the service runs, recovered without a restart: the database locked by
//! another connection, and the data directory's disk filling up (a small tmpfs, when the test
//! runs as root; skipped with the reason printed otherwise). Uploads get a stable 503 code with
//! Retry-After, `/readyz` says not ready within a second, and every accepted job finishes
//! once the fault clears.

mod service_support;

use std::io::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use service_support::*;
use spinrate::engine::Engine;
use spinrate::service::Components;

const FINISH_LIMIT: Duration = Duration::from_secs(120);

fn slow_engine(delay: Duration) -> Components {
    Components::with_engine(Engine::new(Box::new(SlowTracker { delay })))
}

/// `GET /readyz`: its status, its body and how long it took.
async fn readiness(server: &TestServer) -> (u16, serde_json::Value, Duration) {
    let started = Instant::now();
    let response = server.get("/readyz").await;
    let status = response.status().as_u16();
    (status, response.json().await.unwrap(), started.elapsed())
}

/// While the fault lasts: an upload gets 503 `code` with Retry-After, and `/readyz` answers
/// 503 within a second with `code` under `check`.
async fn expect_fault(server: &TestServer, clip: &Path, code: &str, check: &str) {
    let refused = upload(&server.client, &server.base, clip, None).await;
    assert!(refused.headers().contains_key("retry-after"));
    assert_eq!(expect_error(refused, 503).await["code"], code);
    let (status, body, took) = readiness(server).await;
    assert_eq!(status, 503, "{body}");
    assert_eq!(body["checks"][check], code, "{body}");
    assert!(took < Duration::from_secs(1), "/readyz took {took:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_locked_database_gets_503_database_busy_and_the_running_job_finishes_after_release() {
    let server =
        TestServer::start(|c| c.workers = 1, slow_engine(Duration::from_millis(1500))).await;
    let base = server.base.as_str();
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 30);
    let running = submit(&server.client, base, &clip).await;
    wait_running(&server.client, base, &running, FINISH_LIMIT).await;

    // Another process's connection takes the write lock and holds it.
    let database = server.data_dir.path().join("spinrate.db");
    let (release, released) = std::sync::mpsc::channel::<()>();
    let (locked, is_locked) = std::sync::mpsc::channel::<()>();
    let holder = std::thread::spawn(move || {
        let conn = rusqlite::Connection::open(database).unwrap();
        conn.execute_batch("BEGIN IMMEDIATE").unwrap();
        locked.send(()).unwrap();
        let _ = released.recv_timeout(Duration::from_secs(60));
        conn.execute_batch("COMMIT").unwrap();
    });
    is_locked.recv().unwrap();

    expect_fault(&server, &clip, "database_busy", "database").await;
    // Long enough for the job's measurement to end and its final write to fail at least once.
    tokio::time::sleep(Duration::from_secs(4)).await;
    assert_eq!(
        get_job(&server.client, base, &running).await["status"],
        "running"
    );

    release.send(()).unwrap();
    holder.join().unwrap();
    let job = wait_finished(&server.client, base, &running, FINISH_LIMIT).await;
    assert_eq!(job["status"], "succeeded", "{job}");
    assert_eq!(
        job["attempts"], 1,
        "finished by the same process, no restart"
    );
    assert_eq!(readiness(&server).await.0, 200);
    submit(&server.client, base, &clip).await;
    server.shutdown().await;
}

/// A tmpfs of `megabytes` mounted on a new folder; unmounted when dropped.
struct SmallDisk {
    mount: PathBuf,
    _parent: tempfile::TempDir,
}

impl SmallDisk {
    fn mount(megabytes: u32) -> Result<Self, String> {
        // SAFETY: geteuid only reads the process's user id.
        if unsafe { libc::geteuid() } != 0 {
            return Err("mounting a small tmpfs needs root".into());
        }
        let parent = tempfile::tempdir().map_err(|e| e.to_string())?;
        let mount = parent.path().join("disk");
        std::fs::create_dir(&mount).map_err(|e| e.to_string())?;
        let status = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={megabytes}m"), "tmpfs"])
            .arg(&mount)
            .status()
            .map_err(|e| format!("cannot run mount: {e}"))?;
        if !status.success() {
            return Err(format!(
                "mount -t tmpfs failed ({status}): no mount rights here"
            ));
        }
        Ok(Self {
            mount,
            _parent: parent,
        })
    }

    /// Writes a file until the disk refuses more.
    fn fill(&self) -> PathBuf {
        let path = self.mount.join("filler");
        let mut file = std::fs::File::create(&path).unwrap();
        let block = vec![0u8; 1 << 20];
        while file.write_all(&block).is_ok() {}
        let _ = file.flush();
        path
    }
}

impl Drop for SmallDisk {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.mount).status();
    }
}

fn remove(path: &Path) {
    std::fs::remove_file(path).unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_refuses_uploads_and_every_accepted_job_finishes_once_space_is_freed() {
    let disk = match SmallDisk::mount(160) {
        Ok(disk) => disk,
        Err(reason) => {
            println!("skipped: {reason}");
            return;
        }
    };
    let data_dir = disk.mount.join("data");
    let server = TestServer::start_in(
        &data_dir,
        |c| c.workers = 1,
        slow_engine(Duration::from_millis(1500)),
    )
    .await;
    let base = server.base.as_str();
    let clips = tempfile::tempdir().unwrap();
    let clip = clip(clips.path(), "a.mp4", 60.0, 30);
    let running = submit(&server.client, base, &clip).await;
    let waiting = submit(&server.client, base, &clip).await;
    wait_running(&server.client, base, &running, FINISH_LIMIT).await;

    let filler = disk.fill();
    expect_fault(&server, &clip, "storage_full", "storage").await;
    // The running job's result cannot be stored, and the next job is not started.
    tokio::time::sleep(Duration::from_secs(4)).await;
    assert_eq!(
        get_job(&server.client, base, &running).await["status"],
        "running"
    );
    assert_eq!(
        get_job(&server.client, base, &waiting).await["status"],
        "queued"
    );

    remove(&filler);
    for id in [&running, &waiting] {
        let job = wait_finished(&server.client, base, id, FINISH_LIMIT).await;
        assert_eq!(job["status"], "succeeded", "{job}");
        assert_eq!(job["attempts"], 1, "no restart: {job}");
    }
    assert_eq!(readiness(&server).await.0, 200);
    submit(&server.client, base, &clip).await;
    server.shutdown().await;
}

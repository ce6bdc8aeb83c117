//! Scale-out with the real binary: two API processes (`serve --workers 0`) and three
//! measurement workers (`spinrate worker`) sharing one PostgreSQL database and one S3 prefix.
//! A worker is killed with SIGKILL in the middle of a job and an API process in the middle of
//! an upload; every acknowledged job must still be measured correctly, exactly once, and
//! nothing may be left in the store that no job owns.
//!
//! Needs the backends of `scripts/test-backends.sh` (`scripts/test.sh` starts them):
//! SPINRATE_TEST_DATABASE_URL, SPINRATE_TEST_S3_ENDPOINT, SPINRATE_TEST_S3_BUCKET and
//! SPINRATE_TEST_PYTHON (a python with boto3, to list the bucket), plus `psql` on PATH.
//! Without SPINRATE_TEST_DATABASE_URL the test says so and passes without running.

mod service_support;

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use reqwest::multipart::{Form, Part};
use serde_json::Value;
use service_support::{client, get_job, list_jobs, upload_bytes};
use spinrate::synth::{SynthSpec, write_clip};

/// Uploads in all; the ones acknowledged with 202 are the jobs that must finish.
const UPLOADS: usize = 30;
/// Lease of a worker on its job: the killed worker's job is back in the queue this long after.
const LEASE_SECS: &str = "3";
/// Every acknowledged job finished within this, from the last upload.
const FINISH_LIMIT: Duration = Duration::from_secs(120);
/// A process prints its first stdout line within this.
const START_LIMIT: Duration = Duration::from_secs(60);
/// A stored clip with no job is removed once this old (an upload cut off between storing its
/// clip and its job); short, so the check below can wait for it.
const ORPHAN_GRACE_SECS: &str = "5";
/// Objects left by the killed API's unfinished upload, if any, are gone within this.
const SWEEP_LIMIT: Duration = Duration::from_secs(30);
/// A measured speed this close to the clip's own, relatively.
const RPM_TOLERANCE: f64 = 0.02;

struct Backends {
    database_url: String,
    s3_endpoint: String,
    bucket: String,
    python: String,
}

impl Backends {
    /// The shared backends from the environment, or None (the test is skipped).
    fn from_env() -> Option<Self> {
        let database_url = std::env::var("SPINRATE_TEST_DATABASE_URL").ok()?;
        let required = |name: &str| {
            std::env::var(name).unwrap_or_else(|_| {
                panic!("SPINRATE_TEST_DATABASE_URL is set but {name} is not (scripts/test-backends.sh exports both)")
            })
        };
        Some(Self {
            database_url,
            s3_endpoint: required("SPINRATE_TEST_S3_ENDPOINT"),
            bucket: required("SPINRATE_TEST_S3_BUCKET"),
            python: required("SPINRATE_TEST_PYTHON"),
        })
    }
}

/// A name unique to this run: the clock's nanoseconds and the process id, in hex.
fn unique_token() -> String {
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos();
    let pid = std::process::id();
    format!("{nanos:x}{pid:x}")
}

/// `url` with its database (the path) replaced by `database`; a query string is kept.
fn with_database(url: &str, database: &str) -> String {
    let (base, query) = match url.split_once('?') {
        Some((base, query)) => (base, Some(query)),
        None => (url, None),
    };
    let authority_start = base.find("://").map_or(0, |i| i + 3);
    let path_start = base[authority_start..]
        .find('/')
        .map_or(base.len(), |i| authority_start + i);
    let mut out = format!("{}/{database}", &base[..path_start]);
    if let Some(query) = query {
        out.push('?');
        out.push_str(query);
    }
    out
}

fn psql(url: &str, sql: &str) -> Result<(), String> {
    let output = Command::new("psql")
        .arg(url)
        .args(["-v", "ON_ERROR_STOP=1", "-qAt", "-c", sql])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("could not run psql: {e}"))?;
    if output.status.success() {
        Ok(())
    } else {
        Err(String::from_utf8_lossy(&output.stderr).into_owned())
    }
}

/// A fresh database on the shared server, dropped again when the test is done.
struct TestDatabase {
    admin_url: String,
    name: String,
    url: String,
}

impl TestDatabase {
    fn create(backends: &Backends, token: &str) -> Self {
        let name = format!("scale_{token}");
        psql(&backends.database_url, &format!("CREATE DATABASE {name}"))
            .unwrap_or_else(|e| panic!("CREATE DATABASE {name}: {e}"));
        Self {
            admin_url: backends.database_url.clone(),
            url: with_database(&backends.database_url, &name),
            name,
        }
    }
}

impl Drop for TestDatabase {
    fn drop(&mut self) {
        // After the processes (declared later, so dropped first); FORCE ends stray sessions.
        if let Err(error) = psql(
            &self.admin_url,
            &format!("DROP DATABASE IF EXISTS {} WITH (FORCE)", self.name),
        ) {
            eprintln!("scale_out: could not drop database {}: {error}", self.name);
        }
    }
}

/// One spawned `spinrate` process, its stderr in `log`.
struct Process {
    name: String,
    child: Child,
    log: PathBuf,
}

/// Every process the test started; all are killed when it ends, whatever happens. On a
/// failure the end of each log is printed.
#[derive(Default)]
struct Processes(Vec<Process>);

impl Drop for Processes {
    fn drop(&mut self) {
        for process in &mut self.0 {
            let _ = process.child.kill();
            let _ = process.child.wait();
        }
        if std::thread::panicking() {
            for process in &self.0 {
                let text = std::fs::read_to_string(&process.log).unwrap_or_default();
                let lines: Vec<&str> = text.lines().collect();
                let tail = &lines[lines.len().saturating_sub(30)..];
                eprintln!(
                    "--- {} ({}), last lines:",
                    process.name,
                    process.log.display()
                );
                for line in tail {
                    eprintln!("{line}");
                }
            }
        }
    }
}

impl Processes {
    /// Starts `spinrate ARGS` with stderr into ROOT/NAME.log and returns its index once its
    /// first stdout line has been read (returned too). The rest of stdout is drained.
    fn spawn(&mut self, root: &Path, name: &str, args: &[String]) -> (usize, String) {
        let index = self.start(root, name, args);
        let line = self.first_line(index);
        (index, line)
    }

    fn start(&mut self, root: &Path, name: &str, args: &[String]) -> usize {
        let log = root.join(format!("{name}.log"));
        let stderr = std::fs::File::create(&log).expect("log file");
        let mut command = Command::new(env!("CARGO_BIN_EXE_spinrate"));
        command
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(stderr);
        // moto accepts any credentials; a real store would need the real ones.
        for (variable, fallback) in [
            ("AWS_ACCESS_KEY_ID", "test"),
            ("AWS_SECRET_ACCESS_KEY", "test"),
            ("AWS_REGION", "us-east-1"),
        ] {
            if std::env::var_os(variable).is_none() {
                command.env(variable, fallback);
            }
        }
        let child = command
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        self.0.push(Process {
            name: name.to_owned(),
            child,
            log,
        });
        self.0.len() - 1
    }

    fn first_line(&mut self, index: usize) -> String {
        let process = &mut self.0[index];
        let stdout = process.child.stdout.take().expect("piped stdout");
        let (sender, receiver) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = BufReader::new(stdout);
            let mut line = String::new();
            let _ = reader.read_line(&mut line);
            let _ = sender.send(line);
            // Keep reading, so a later line on stdout never blocks the process.
            let mut rest = String::new();
            while matches!(reader.read_line(&mut rest), Ok(n) if n > 0) {
                rest.clear();
            }
        });
        let line = receiver.recv_timeout(START_LIMIT).unwrap_or_else(|_| {
            panic!(
                "{} printed nothing within {START_LIMIT:?}; see {}",
                process.name,
                process.log.display()
            )
        });
        assert!(
            !line.is_empty(),
            "{} exited before its first line: {:?}; see {}",
            process.name,
            process.child.try_wait(),
            process.log.display()
        );
        line.trim().to_owned()
    }

    fn kill_9(&mut self, index: usize) {
        let process = &mut self.0[index];
        process.child.kill().expect("SIGKILL");
        process.child.wait().expect("reap");
    }

    fn log(&self, index: usize) -> String {
        std::fs::read_to_string(&self.0[index].log).unwrap_or_default()
    }
}

/// The `spinrate serve` address from its first line.
fn base_from(line: &str) -> String {
    let addr = line
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("unexpected first line from serve: {line:?}"));
    format!("http://{addr}")
}

/// A worker's JSON log line about a job: (message, job id).
fn job_event(line: &str) -> Option<(String, String)> {
    let event: Value = serde_json::from_str(line).ok()?;
    let message = event["fields"]["message"].as_str()?.to_owned();
    let id = event["span"]["job_id"]
        .as_str()
        .or_else(|| event["fields"]["job_id"].as_str())?
        .to_owned();
    Some((message, id))
}

/// Jobs a worker's log shows it started measuring and has not finished.
fn jobs_in_hand(log: &str) -> BTreeSet<String> {
    let mut open = BTreeSet::new();
    for (message, id) in log.lines().filter_map(job_event) {
        match message.as_str() {
            "measuring" => {
                open.insert(id);
            }
            "succeeded" | "failed" | "canceled" => {
                open.remove(&id);
            }
            _ => {}
        }
    }
    open
}

/// Job id → how many `succeeded` lines name it, over the given logs.
fn succeeded_counts<'a>(logs: impl IntoIterator<Item = &'a str>) -> BTreeMap<String, usize> {
    let mut counts = BTreeMap::new();
    for log in logs {
        for (message, id) in log.lines().filter_map(job_event) {
            if message == "succeeded" {
                *counts.entry(id).or_default() += 1;
            }
        }
    }
    counts
}

/// A job id: the canonical hyphenated UUID form.
fn is_uuid(text: &str) -> bool {
    text.len() == 36
        && text.char_indices().all(|(i, c)| match i {
            8 | 13 | 18 | 23 => c == '-',
            _ => c.is_ascii_hexdigit(),
        })
}

/// Every object key under `prefix/` in the bucket.
fn list_objects(backends: &Backends, prefix: &str) -> Vec<String> {
    const LIST: &str = r#"
import sys, boto3
endpoint, bucket, prefix = sys.argv[1:4]
s3 = boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1")
for page in s3.get_paginator("list_objects_v2").paginate(Bucket=bucket, Prefix=prefix):
    for item in page.get("Contents", []):
        print(item["Key"])
"#;
    let output = Command::new(&backends.python)
        .args(["-c", LIST, &backends.s3_endpoint, &backends.bucket])
        .arg(format!("{prefix}/"))
        .stdin(Stdio::null())
        .output()
        .expect("run the bucket listing");
    assert!(
        output.status.success(),
        "listing s3://{}/{prefix}/ failed: {}",
        backends.bucket,
        String::from_utf8_lossy(&output.stderr)
    );
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .map(str::to_owned)
        .collect()
}

/// Keys that do not belong to an accepted job: none of their path segments is, or starts
/// with, one of their ids (`…/ID/clip.mp4` and `…/ID.mp4` both belong to job ID).
fn orphans(keys: &[String], accepted: &BTreeSet<String>) -> Vec<String> {
    let owned = |part: &str| {
        part.get(..36)
            .is_some_and(|id| is_uuid(id) && accepted.contains(id))
    };
    keys.iter()
        .filter(|key| !key.split('/').any(owned))
        .cloned()
        .collect()
}

struct TestClip {
    name: String,
    bytes: Vec<u8>,
    rpm: f64,
    /// A big picture: a measurement long enough to be killed in the middle of.
    slow: bool,
}

fn make_clip(dir: &Path, rpm: f64, slow: bool) -> TestClip {
    let (size, frames) = if slow { (1280, 150) } else { (320, 90) };
    let name = format!("spin-{rpm}-{size}.mp4");
    let path = dir.join(&name);
    let spec = SynthSpec {
        rpm,
        fps: 30.0,
        frames,
        width: size,
        height: size,
        ..SynthSpec::default()
    };
    write_clip(&spec, &path).expect("synthetic clip");
    TestClip {
        name,
        bytes: std::fs::read(&path).unwrap(),
        rpm,
        slow,
    }
}

/// Which clip the i-th upload sends: every sixth a slow one, the others 30–90 RPM.
fn clip_for(clips: &[TestClip], i: usize) -> &TestClip {
    let fast: Vec<&TestClip> = clips.iter().filter(|c| !c.slow).collect();
    let slow: Vec<&TestClip> = clips.iter().filter(|c| c.slow).collect();
    if i % 6 == 3 {
        slow[(i / 6) % slow.len()]
    } else {
        fast[i % fast.len()]
    }
}

/// Uploads `clip` to `base`, expects 202 and records the job with its clip's speed.
async fn send(
    client: &reqwest::Client,
    base: &str,
    clip: &TestClip,
    accepted: &mut BTreeMap<String, f64>,
    slow_jobs: &mut BTreeSet<String>,
) {
    let response = upload_bytes(client, base, clip.bytes.clone(), &clip.name, None, None).await;
    let status = response.status();
    let body: Value = response.json().await.expect("upload answer JSON");
    assert_eq!(status, 202, "upload to {base} refused: {body}");
    let id = body["id"].as_str().expect("job id").to_owned();
    if clip.slow {
        slow_jobs.insert(id.clone());
    }
    accepted.insert(id, clip.rpm);
}

/// The flags every process of one test's deployment shares; each process gets its own scratch
/// folder under `root`.
struct Deployment<'a> {
    root: &'a Path,
    database_url: &'a str,
    blob_store: &'a str,
    s3_endpoint: &'a str,
}

impl Deployment<'_> {
    fn backend_args(&self, data_dir: &str) -> Vec<String> {
        let data_dir = self.root.join(data_dir);
        [
            "--data-dir",
            data_dir.to_str().unwrap(),
            "--database-url",
            self.database_url,
            "--blob-store",
            self.blob_store,
            "--s3-endpoint",
            self.s3_endpoint,
            "--s3-region",
            "us-east-1",
            "--lease-secs",
            LEASE_SECS,
            "--orphan-grace-secs",
            ORPHAN_GRACE_SECS,
            "--log-format",
            "json",
        ]
        .into_iter()
        .map(str::to_owned)
        .collect()
    }

    /// An API-only `spinrate serve` on a free loopback port.
    fn serve_args(&self, data_dir: &str) -> Vec<String> {
        let mut args: Vec<String> = [
            "serve",
            "--workers",
            "0",
            "--no-auth",
            "--listen",
            "127.0.0.1:0",
        ]
        .into_iter()
        .map(str::to_owned)
        .collect();
        args.extend(self.backend_args(data_dir));
        args
    }

    /// A `spinrate worker` with one worker thread.
    fn worker_args(&self, data_dir: &str) -> Vec<String> {
        let mut args: Vec<String> = ["worker", "--workers", "1"]
            .into_iter()
            .map(str::to_owned)
            .collect();
        args.extend(self.backend_args(data_dir));
        args
    }
}

/// Uploads the clips of `uploads` (by [`clip_for`]), taking turns among `bases`.
async fn send_each(
    client: &reqwest::Client,
    bases: &[&str],
    clips: &[TestClip],
    uploads: std::ops::Range<usize>,
    accepted: &mut BTreeMap<String, f64>,
    slow_jobs: &mut BTreeSet<String>,
) {
    for i in uploads {
        let base = bases[i % bases.len()];
        send(client, base, clip_for(clips, i), accepted, slow_jobs).await;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

async fn status_of(client: &reqwest::Client, base: &str, id: &str) -> String {
    get_job(client, base, id).await["status"]
        .as_str()
        .unwrap_or_default()
        .to_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_apis_and_three_workers_lose_nothing_when_a_worker_and_an_api_are_killed() {
    let Some(backends) = Backends::from_env() else {
        eprintln!(
            "scale_out: skipped: SPINRATE_TEST_DATABASE_URL is not set (start the backends with \
             `eval \"$(scripts/test-backends.sh start DIR)\"`, as scripts/test.sh does)"
        );
        return;
    };
    let root = tempfile::tempdir().unwrap();
    let token = unique_token();
    let database = TestDatabase::create(&backends, &token);
    let prefix = format!("scale-{token}");
    let blob_store = format!("s3://{}/{prefix}", backends.bucket);

    let clip_dir = root.path().join("clips");
    std::fs::create_dir_all(&clip_dir).unwrap();
    let clips: Vec<TestClip> = {
        let dir = clip_dir.clone();
        tokio::task::spawn_blocking(move || {
            let mut clips: Vec<TestClip> = [30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0]
                .into_iter()
                .map(|rpm| make_clip(&dir, rpm, false))
                .collect();
            clips.extend(
                [45.0, 75.0]
                    .into_iter()
                    .map(|rpm| make_clip(&dir, rpm, true)),
            );
            clips
        })
        .await
        .unwrap()
    };

    let deployment = Deployment {
        root: root.path(),
        database_url: &database.url,
        blob_store: &blob_store,
        s3_endpoint: &backends.s3_endpoint,
    };
    let (serve_args, worker_args) = (
        |name: &str| deployment.serve_args(name),
        |name: &str| deployment.worker_args(name),
    );

    let mut processes = Processes::default();
    // The first API applies the schema; the others start against a ready database.
    let (_, line) = processes.spawn(root.path(), "api-a", &serve_args("api-a"));
    let api_a = base_from(&line);
    let api_b_index = processes.start(root.path(), "api-b", &serve_args("api-b"));
    let workers: Vec<usize> = (0..3)
        .map(|i| {
            let name = format!("worker-{i}");
            processes.start(root.path(), &name, &worker_args(&name))
        })
        .collect();
    let api_b = base_from(&processes.first_line(api_b_index));
    for &worker in &workers {
        let line = processes.first_line(worker);
        assert_eq!(
            line, "worker ready",
            "first line of {}",
            processes.0[worker].name
        );
    }

    let client = client();
    let mut accepted: BTreeMap<String, f64> = BTreeMap::new();
    let mut slow_jobs: BTreeSet<String> = BTreeSet::new();

    // Phase 1: a third of the uploads, alternating between the two APIs.
    let both = [api_a.as_str(), api_b.as_str()];
    send_each(&client, &both, &clips, 0..10, &mut accepted, &mut slow_jobs).await;

    // Kill a worker in the middle of a job, once at least one job has succeeded: the one
    // whose log shows it measuring a job the API reports running (a slow one if possible).
    // Should that job have finished in the instant before the kill (its `succeeded` line is
    // in the log), nothing was interrupted: another worker is killed the same way.
    let mut live_workers = workers.clone();
    let started = Instant::now();
    let interrupted_job = 'kill: loop {
        let mut succeeded = false;
        for id in accepted.keys() {
            if status_of(&client, &api_a, id).await == "succeeded" {
                succeeded = true;
                break;
            }
        }
        let mut candidates = Vec::new();
        if succeeded {
            for &worker in &live_workers {
                for id in jobs_in_hand(&processes.log(worker)) {
                    if status_of(&client, &api_a, &id).await == "running" {
                        candidates.push((worker, id));
                    }
                }
            }
        }
        let slow_wanted = started.elapsed() < Duration::from_secs(20);
        let pick = candidates
            .iter()
            .find(|(_, id)| slow_jobs.contains(id))
            .or(if slow_wanted {
                None
            } else {
                candidates.first()
            })
            .cloned();
        if let Some((worker, id)) = pick {
            processes.kill_9(worker);
            live_workers.retain(|&w| w != worker);
            let finished = succeeded_counts([processes.log(worker).as_str()]).contains_key(&id);
            if !finished {
                break 'kill id;
            }
            assert!(
                live_workers.len() >= 2,
                "each killed worker had just finished its job; nothing was interrupted"
            );
        }
        assert!(
            started.elapsed() < FINISH_LIMIT,
            "no worker was seen measuring a running job (its log must have JSON lines \
             \"measuring\" and \"succeeded\" with the job id in span.job_id)"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    };

    // Phase 2: more uploads to both while the killed worker's lease runs out.
    send_each(
        &client,
        &both,
        &clips,
        10..16,
        &mut accepted,
        &mut slow_jobs,
    )
    .await;

    // Kill API B in the middle of an upload: half the clip is sent, then the body stalls.
    // Nothing else is in flight to B, so every upload it acknowledged is in `accepted`.
    let slow_body = clip_for(&clips, 0).bytes.clone();
    let total = slow_body.len() as u64;
    let chunks_sent = Arc::new(AtomicUsize::new(0));
    let stalled_upload = {
        let chunk_size = (slow_body.len() / 16).max(1);
        let chunks: Vec<Vec<u8>> = slow_body.chunks(chunk_size).map(<[u8]>::to_vec).collect();
        let half = chunks.len() / 2;
        let counter = chunks_sent.clone();
        let stream = futures_util::stream::unfold(0usize, move |i| {
            let chunk = chunks.get(i).cloned();
            let counter = counter.clone();
            async move {
                if i >= half {
                    // Stalls: the rest of the body never comes.
                    tokio::time::sleep(Duration::from_secs(3600)).await;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
                counter.fetch_add(1, Ordering::SeqCst);
                chunk.map(|c| (Ok::<Vec<u8>, std::io::Error>(c), i + 1))
            }
        });
        let part = Part::stream_with_length(reqwest::Body::wrap_stream(stream), total)
            .file_name("stalled.mp4")
            .mime_str("video/mp4")
            .unwrap();
        let request = client
            .post(format!("{api_b}/v1/jobs"))
            .multipart(Form::new().part("video", part));
        tokio::spawn(async move { request.send().await })
    };
    let started = Instant::now();
    while chunks_sent.load(Ordering::SeqCst) < 4 {
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "the stalled upload never started"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    processes.kill_9(api_b_index);
    match tokio::time::timeout(Duration::from_secs(30), stalled_upload)
        .await
        .expect("the stalled upload ends when its server dies")
        .unwrap()
    {
        Err(_) => {}
        Ok(response) => assert_ne!(
            response.status(),
            202,
            "an upload whose body never finished was accepted"
        ),
    }

    // Phase 3: the rest, to the surviving API.
    let survivor = [api_a.as_str()];
    send_each(
        &client,
        &survivor,
        &clips,
        16..UPLOADS,
        &mut accepted,
        &mut slow_jobs,
    )
    .await;
    assert_eq!(accepted.len(), UPLOADS);

    // Every acknowledged job finishes.
    let started = Instant::now();
    let mut jobs: BTreeMap<String, Value> = BTreeMap::new();
    loop {
        for id in accepted.keys() {
            if jobs.contains_key(id) {
                continue;
            }
            let job = get_job(&client, &api_a, id).await;
            match job["status"].as_str() {
                Some("queued" | "running") => {}
                _ => {
                    jobs.insert(id.clone(), job);
                }
            }
        }
        if jobs.len() == accepted.len() {
            break;
        }
        assert!(
            started.elapsed() < FINISH_LIMIT,
            "{} of {} jobs finished after {FINISH_LIMIT:?}",
            jobs.len(),
            accepted.len()
        );
        tokio::time::sleep(Duration::from_millis(250)).await;
    }

    // Each succeeded, with the clip's speed, in one or two attempts.
    for (id, job) in &jobs {
        assert_eq!(job["status"], "succeeded", "{job}");
        let truth = accepted[id];
        let rpm = job["result"]["rpm"].as_f64().expect("result.rpm");
        assert!(
            (rpm - truth).abs() <= RPM_TOLERANCE * truth,
            "{rpm} RPM for a {truth} RPM clip: {job}"
        );
        let attempts = job["attempts"].as_i64().expect("attempts");
        assert!((1..=2).contains(&attempts), "attempts {attempts}: {job}");
    }
    // The interrupted job ran again after its lease expired.
    let interrupted = jobs.get(&interrupted_job).unwrap_or_else(|| {
        panic!("the killed worker's job {interrupted_job} is not an accepted one")
    });
    assert_eq!(
        interrupted["attempts"], 2,
        "the killed worker's job ran again: {interrupted}"
    );

    // Exactly the acknowledged jobs exist: the killed API's unfinished upload left no job.
    let listed = list_jobs(&client, &api_a, "?limit=100").await;
    let listed: BTreeSet<String> = listed["jobs"]
        .as_array()
        .expect("jobs array")
        .iter()
        .map(|job| job["id"].as_str().unwrap().to_owned())
        .collect();
    let accepted_ids: BTreeSet<String> = accepted.keys().cloned().collect();
    assert_eq!(
        listed, accepted_ids,
        "the jobs listed are exactly the acknowledged ones"
    );

    // No job measured twice to completion: each id in exactly one worker's `succeeded` line.
    let logs: Vec<String> = workers.iter().map(|&w| processes.log(w)).collect();
    let counts = succeeded_counts(logs.iter().map(String::as_str));
    for id in &accepted_ids {
        assert_eq!(
            counts.get(id).copied().unwrap_or(0),
            1,
            "job {id}: `succeeded` lines over all workers' logs"
        );
    }
    let unknown: Vec<&String> = counts
        .keys()
        .filter(|id| !accepted.contains_key(*id))
        .collect();
    assert!(
        unknown.is_empty(),
        "workers finished jobs nobody uploaded: {unknown:?}"
    );

    // Nothing in the store that no acknowledged job owns.
    let started = Instant::now();
    loop {
        let keys = list_objects(&backends, &prefix);
        assert!(
            !keys.is_empty(),
            "nothing stored under s3://{}/{prefix}/",
            backends.bucket
        );
        let orphans = orphans(&keys, &accepted_ids);
        if orphans.is_empty() {
            break;
        }
        assert!(
            started.elapsed() < SWEEP_LIMIT,
            "objects no acknowledged job owns, still there after {SWEEP_LIMIT:?}: {orphans:?}"
        );
        tokio::time::sleep(Duration::from_millis(500)).await;
    }

    // A worker stops cleanly on SIGTERM.
    let survivor = live_workers[0];
    let status = Command::new("kill")
        .args(["-TERM", &processes.0[survivor].child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let started = Instant::now();
    loop {
        if let Some(status) = processes.0[survivor].child.try_wait().unwrap() {
            assert!(status.success(), "worker exited with {status} on SIGTERM");
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(45),
            "a worker did not stop after SIGTERM"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    drop(processes);
    drop(database);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancel_through_one_process_stops_the_measurement_in_another() {
    let Some(backends) = Backends::from_env() else {
        eprintln!("scale_out: skipped: SPINRATE_TEST_DATABASE_URL is not set");
        return;
    };
    let root = tempfile::tempdir().unwrap();
    let token = unique_token();
    let database = TestDatabase::create(&backends, &token);
    let blob_store = format!("s3://{}/cancel-{token}", backends.bucket);
    let deployment = Deployment {
        root: root.path(),
        database_url: &database.url,
        blob_store: &blob_store,
        s3_endpoint: &backends.s3_endpoint,
    };
    // 15 s of a big picture: long enough to be still measuring when the cancel arrives.
    let path = root.path().join("long.mp4");
    let spec = SynthSpec {
        rpm: 45.0,
        fps: 30.0,
        frames: 450,
        width: 1280,
        height: 1280,
        ..SynthSpec::default()
    };
    let written = path.clone();
    tokio::task::spawn_blocking(move || write_clip(&spec, &written).expect("synthetic clip"))
        .await
        .unwrap();
    let bytes = std::fs::read(&path).unwrap();

    let mut processes = Processes::default();
    let (_, line) = processes.spawn(root.path(), "api", &deployment.serve_args("api"));
    let api = base_from(&line);
    let (worker, _) = processes.spawn(root.path(), "worker", &deployment.worker_args("worker"));
    let client = client();
    let response = upload_bytes(&client, &api, bytes, "long.mp4", None, None).await;
    assert_eq!(response.status(), 202);
    let id = response.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    let started = Instant::now();
    while status_of(&client, &api, &id).await != "running" {
        assert!(started.elapsed() < FINISH_LIMIT, "the job never started");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let canceled = client
        .post(format!("{api}/v1/jobs/{id}/cancel"))
        .send()
        .await
        .unwrap();
    assert_eq!(
        canceled.status(),
        202,
        "a running job's cancel is a request"
    );
    // The worker hears of it through the store: at its next lease renewal (a third of the
    // lease), or as it starts, when the cancel came between its claim and its first renewal.
    let requested = Instant::now();
    let job = loop {
        let job = get_job(&client, &api, &id).await;
        if job["status"] != "running" {
            break job;
        }
        assert!(
            requested.elapsed() < Duration::from_secs(20),
            "still running: {job}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    assert_eq!(job["status"], "canceled", "{job}");
    assert_eq!(job["attempts"], 1, "{job}");
    let log = processes.log(worker);
    assert!(log.contains("cancel requested"), "the worker's log: {log}");
}

#[test]
fn the_helpers_read_urls_ids_and_log_lines() {
    assert_eq!(
        with_database("postgres://postgres@127.0.0.1:5432/spinrate", "scale_1"),
        "postgres://postgres@127.0.0.1:5432/scale_1"
    );
    assert_eq!(
        with_database("postgres://u:p@h/db?sslmode=disable", "x"),
        "postgres://u:p@h/x?sslmode=disable"
    );
    assert_eq!(with_database("postgres://h:1", "x"), "postgres://h:1/x");
    let id = "01a28637-29b3-703c-bcef-8d78036cb319";
    assert!(is_uuid(id));
    assert!(!is_uuid("01a2863729b3703cbcef8d78036cb319"));
    let log = format!(
        "{{\"level\":\"INFO\",\"fields\":{{\"message\":\"measuring\"}},\"span\":{{\"job_id\":\"{id}\",\"name\":\"job\"}}}}\n\
         not json\n"
    );
    assert_eq!(jobs_in_hand(&log), BTreeSet::from([id.to_owned()]));
    let log = format!(
        "{log}{{\"fields\":{{\"message\":\"succeeded\",\"rpm\":60.0}},\"span\":{{\"job_id\":\"{id}\"}}}}\n"
    );
    assert!(jobs_in_hand(&log).is_empty());
    assert_eq!(succeeded_counts([log.as_str()])[id], 1);
    let accepted = BTreeSet::from([id.to_owned()]);
    let keys = [
        format!("scale-x/jobs/{id}/clip.mp4"),
        format!("scale-x/{id}.png"),
        "scale-x/tmp/upload-1".to_owned(),
        "scale-x/uploads/01a28637-29b3-703c-bcef-8d78036cb31a.part".to_owned(),
    ];
    assert_eq!(
        orphans(&keys, &accepted),
        vec![
            "scale-x/tmp/upload-1".to_owned(),
            "scale-x/uploads/01a28637-29b3-703c-bcef-8d78036cb31a.part".to_owned()
        ]
    );
}

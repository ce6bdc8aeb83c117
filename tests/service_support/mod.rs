//! Shared helpers for the service tests: synthetic clips, a server on port 0 with a fresh data
//! directory, uploads and polling over real HTTP.
//!
//! The servers use SQLite and the data directory, or, with `SPINRATE_TEST_BACKEND=shared`, a
//! fresh PostgreSQL database and S3 prefix each, on the servers `scripts/test-backends.sh`
//! started (`scripts/test.sh` runs the service tests both ways).
#![allow(dead_code)] // each test file uses its own subset

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use reqwest::multipart::{Form, Part};
use serde_json::Value;
use spinrate::engine::image::Frame;
use spinrate::engine::track::LucasKanade;
use spinrate::engine::{EngineError, Track, Tracker};
use spinrate::service::backends::Backend;
use spinrate::service::blobs::S3Location;
use spinrate::service::{Components, Config, RunningService};
use spinrate::synth::{SynthSpec, write_clip};

/// The built-in tracker, after a pause: keeps a job running long enough to act on it.
pub struct SlowTracker {
    pub delay: Duration,
}

impl Tracker for SlowTracker {
    fn name(&self) -> String {
        "slow-lucas-kanade".into()
    }

    fn track(&self, frames: &[Frame], queries: &[(f64, f64)]) -> Result<Vec<Track>, EngineError> {
        std::thread::sleep(self.delay);
        LucasKanade::default().track(frames, queries)
    }
}

/// A synthetic clip of a disc turning at `rpm`, written into `dir`.
pub fn clip(dir: &Path, name: &str, rpm: f64, frames: usize) -> PathBuf {
    let path = dir.join(name);
    let spec = SynthSpec {
        rpm,
        fps: 30.0,
        frames,
        width: 320,
        height: 320,
        ..SynthSpec::default()
    };
    write_clip(&spec, &path).expect("synthetic clip");
    path
}

/// A fresh shared backend when the tests run against one (see the module documentation).
pub fn shared_backend() -> Option<Backend> {
    if std::env::var("SPINRATE_TEST_BACKEND").as_deref() != Ok("shared") {
        return None;
    }
    let setting = |name: &str| {
        std::env::var(name).unwrap_or_else(|_| {
            panic!("SPINRATE_TEST_BACKEND=shared needs {name} (scripts/test-backends.sh start)")
        })
    };
    let server_url = setting("SPINRATE_TEST_DATABASE_URL");
    let unique = uuid::Uuid::now_v7().simple().to_string();
    let database = format!("test_{unique}");
    let create = format!("CREATE DATABASE {database}");
    let (server, _) = server_url
        .rsplit_once('/')
        .expect("a database URL with a path");
    let database_url = format!("{server}/{database}");
    // The blocking client runs its own runtime: off the test's async threads.
    std::thread::spawn(move || {
        let mut client = postgres::Client::connect(&server_url, postgres::NoTls)?;
        client.batch_execute(&create)
    })
    .join()
    .expect("database creation does not panic")
    .expect("a fresh test database");
    Some(Backend::Shared {
        database_url,
        blobs: S3Location {
            bucket: setting("SPINRATE_TEST_S3_BUCKET"),
            prefix: format!("test-{unique}"),
            endpoint: Some(setting("SPINRATE_TEST_S3_ENDPOINT")),
            region: None,
        },
    })
}

/// The `spinrate serve`/`worker`/`keys` flags that select `backend`.
pub fn backend_args(backend: &Backend) -> Vec<String> {
    match backend {
        Backend::Local => Vec::new(),
        Backend::Shared {
            database_url,
            blobs,
        } => {
            let mut args = vec![
                "--database-url".to_owned(),
                database_url.clone(),
                "--blob-store".to_owned(),
                format!("s3://{}/{}", blobs.bucket, blobs.prefix),
            ];
            if let Some(endpoint) = &blobs.endpoint {
                args.extend(["--s3-endpoint".to_owned(), endpoint.clone()]);
            }
            args
        }
    }
}

pub struct TestServer {
    pub service: Option<RunningService>,
    pub base: String,
    /// The stores it uses: a restart on the same data directory needs the same ones.
    pub backend: Backend,
    pub data_dir: DataFolder,
    pub client: reqwest::Client,
}

/// The server's data directory: a fresh temporary one, or one the test chose.
pub struct DataFolder {
    path: PathBuf,
    _temporary: Option<tempfile::TempDir>,
}

impl DataFolder {
    pub fn path(&self) -> &Path {
        &self.path
    }
}

impl TestServer {
    /// Starts the service in-process on 127.0.0.1:0 with a fresh data directory.
    pub async fn start(configure: impl FnOnce(&mut Config), components: Components) -> Self {
        let temporary = tempfile::tempdir().expect("temp dir");
        let folder = DataFolder {
            path: temporary.path().to_owned(),
            _temporary: Some(temporary),
        };
        Self::start_with(folder, configure, components).await
    }

    /// Starts the service in-process on 127.0.0.1:0 with `data_dir` as its data directory.
    pub async fn start_in(
        data_dir: &Path,
        configure: impl FnOnce(&mut Config),
        components: Components,
    ) -> Self {
        let folder = DataFolder {
            path: data_dir.to_owned(),
            _temporary: None,
        };
        Self::start_with(folder, configure, components).await
    }

    async fn start_with(
        data_dir: DataFolder,
        configure: impl FnOnce(&mut Config),
        components: Components,
    ) -> Self {
        let mut config = Config::new(data_dir.path(), "127.0.0.1:0");
        if let Some(backend) = shared_backend() {
            config.backend = backend;
        }
        configure(&mut config);
        let backend = config.backend.clone();
        let service = spinrate::service::start(config, components)
            .await
            .expect("service starts");
        let base = format!("http://{}", service.local_addr());
        Self {
            service: Some(service),
            base,
            backend,
            data_dir,
            client: client(),
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// `GET path`, without extra headers.
    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.expect("GET")
    }

    /// `POST /v1/jobs/{id}/cancel`.
    pub async fn cancel(&self, id: &str) -> reqwest::Response {
        self.client
            .post(self.url(&format!("/v1/jobs/{id}/cancel")))
            .send()
            .await
            .expect("POST cancel")
    }

    pub async fn shutdown(mut self) {
        if let Some(service) = self.service.take() {
            service.shutdown().await;
        }
    }

    /// What the server keeps of uploads: files under the data directory's `tmp/` and
    /// `work/`, and the jobs the blob store holds objects of.
    pub async fn stored_files(&self) -> Vec<PathBuf> {
        let mut files = Vec::new();
        for sub in ["tmp", "work"] {
            collect_files(&self.data_dir.path().join(sub), &mut files);
        }
        let blobs = self.service.as_ref().expect("running").state().blobs();
        let stored = tokio::task::spawn_blocking(move || blobs.stored_jobs())
            .await
            .unwrap()
            .expect("the blob store lists its jobs");
        files.extend(
            stored
                .into_iter()
                .map(|job| PathBuf::from(job.id.to_string())),
        );
        files
    }
}

fn collect_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let path = entry.path();
        if path.is_dir() {
            out.push(path.clone());
            collect_files(&path, out);
        } else {
            out.push(path);
        }
    }
}

pub fn client() -> reqwest::Client {
    reqwest::Client::builder()
        .timeout(Duration::from_secs(60))
        .build()
        .expect("HTTP client")
}

/// `POST /v1/jobs` with the bytes as the `video` part.
pub async fn upload_bytes(
    client: &reqwest::Client,
    base: &str,
    bytes: Vec<u8>,
    filename: &str,
    metadata: Option<&str>,
    idempotency_key: Option<&str>,
) -> reqwest::Response {
    let mut form = Form::new().part(
        "video",
        Part::bytes(bytes)
            .file_name(filename.to_owned())
            .mime_str("video/mp4")
            .unwrap(),
    );
    if let Some(metadata) = metadata {
        form = form.part(
            "metadata",
            Part::text(metadata.to_owned())
                .mime_str("application/json")
                .unwrap(),
        );
    }
    let mut request = client.post(format!("{base}/v1/jobs")).multipart(form);
    if let Some(key) = idempotency_key {
        request = request.header("Idempotency-Key", key);
    }
    request.send().await.expect("upload request")
}

pub async fn upload(
    client: &reqwest::Client,
    base: &str,
    clip: &Path,
    metadata: Option<&str>,
) -> reqwest::Response {
    let bytes = std::fs::read(clip).expect("clip bytes");
    let name = clip.file_name().unwrap().to_string_lossy().into_owned();
    upload_bytes(client, base, bytes, &name, metadata, None).await
}

/// Uploads and expects 202; returns the job id.
pub async fn submit(client: &reqwest::Client, base: &str, clip: &Path) -> String {
    let response = upload(client, base, clip, None).await;
    let status = response.status();
    let body: Value = response.json().await.expect("JSON body");
    assert_eq!(status, 202, "upload refused: {body}");
    body["id"].as_str().expect("job id").to_owned()
}

/// The error code of a JSON error response, checking its status.
pub async fn expect_error(response: reqwest::Response, status: u16) -> Value {
    let got = response.status().as_u16();
    let body: Value = response.json().await.expect("JSON error body");
    assert_eq!(got, status, "unexpected status, body {body}");
    assert!(body["error"]["code"].is_string(), "no error code in {body}");
    assert!(
        body["error"]["message"].is_string(),
        "no error message in {body}"
    );
    body["error"].clone()
}

pub async fn get_job(client: &reqwest::Client, base: &str, id: &str) -> Value {
    let response = client
        .get(format!("{base}/v1/jobs/{id}"))
        .send()
        .await
        .expect("GET job");
    assert_eq!(response.status(), 200);
    response.json().await.expect("job JSON")
}

/// Polls a job until it reaches a final state.
pub async fn wait_finished(
    client: &reqwest::Client,
    base: &str,
    id: &str,
    limit: Duration,
) -> Value {
    let started = Instant::now();
    loop {
        let job = get_job(client, base, id).await;
        if matches!(
            job["status"].as_str(),
            Some("succeeded" | "failed" | "canceled")
        ) {
            return job;
        }
        assert!(
            started.elapsed() < limit,
            "job {id} not finished after {limit:?}: {job}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Polls a job until it is running.
pub async fn wait_running(client: &reqwest::Client, base: &str, id: &str, limit: Duration) {
    let started = Instant::now();
    loop {
        let job = get_job(client, base, id).await;
        match job["status"].as_str() {
            Some("running") => return,
            Some("queued") => {}
            other => panic!("job {id} went {other:?} before it was seen running: {job}"),
        }
        assert!(started.elapsed() < limit, "job {id} never started: {job}");
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

pub async fn list_jobs(client: &reqwest::Client, base: &str, query: &str) -> Value {
    let response = client
        .get(format!("{base}/v1/jobs{query}"))
        .send()
        .await
        .expect("GET jobs");
    assert_eq!(response.status(), 200);
    response.json().await.expect("job list JSON")
}

/// The Prometheus text of `GET /metrics`.
pub async fn metrics(client: &reqwest::Client, base: &str) -> String {
    client
        .get(format!("{base}/metrics"))
        .send()
        .await
        .expect("GET metrics")
        .text()
        .await
        .expect("metrics text")
}

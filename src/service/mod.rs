//! The HTTP service around the engine: `spinrate serve`.
//!
//! - [`api`]: routes and handlers ([`api::endpoints`] is the one list of routes; [`app`] builds
//!   the router from it).
//! - [`upload`]: streaming multipart uploads to disk; [`metadata`]: validated upload metadata.
//! - [`queue`] and [`worker`]: the bounded queue and the worker pool that runs the engine off
//!   the async runtime, with per-job panic isolation, time limits, leases and finish hooks.
//! - [`store`]: the jobs, keys and the shared queue (SQLite, migrations in `migrations/`, or
//!   PostgreSQL, `migrations/postgres/`); [`blobs`]: clips and pictures (the data directory,
//!   or an S3-compatible store); [`backends`] picks the pair; [`files`]: the data directory.
//! - [`metrics`]: Prometheus text exposition.
//! - [`pictures`]: the overlay and plot drawn for each succeeded job, and their routes.
//! - [`dashboard`]: the web page at `/` (assets compiled in); [`capture`]: the phone capture
//!   page at `/capture`.
//!
//! Durability: an upload is written to `tmp/`, fsynced, stored in the blob store, and only
//! then is the job row committed and `202 Accepted` sent. With SQLite, jobs left `running` go
//! back to `queued` at start-up; with a shared store, when their worker's lease lapses.
//! `spinrate worker` ([`run_worker`]) runs the workers alone, for many processes sharing one
//! PostgreSQL database and one object store.

pub mod access;
pub mod api;
pub mod backends;
pub mod blobs;
pub mod capture;
pub mod capture_profile;
pub mod config;
pub mod dashboard;
pub mod error;
pub mod files;
pub mod http;
pub mod job;
pub mod logging;
pub mod metadata;
pub mod metrics;
pub mod pictures;
pub mod queue;
pub mod server;
pub mod store;
pub mod upload;
pub mod worker;

use std::io::Write as _;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

pub use api::{AppState, app};
pub use config::{Config, LogFormat, ServeArgs};
pub use worker::{FinishedJob, JobHook, JobOutcome};

use crate::engine::Engine;
use crate::engine::onnx_flow::build_tracker;
use crate::engine::track::Tracker;
use backends::{BackendError, Backends};
use files::DataDir;
use metrics::Metrics;
use queue::JobQueue;
use store::Abandoned;
use worker::{WorkerBoard, WorkerContext, WorkerPool};

/// What the service is made of besides its configuration.
pub struct Components {
    pub engine: Arc<Engine>,
    /// Called for every job a worker finishes (see [`JobHook`]); metrics are always added.
    pub hooks: Vec<Arc<dyn JobHook>>,
}

impl Components {
    /// The production set: the built-in tracker and every finished-job hook.
    pub fn standard() -> Self {
        Self::standard_with_tracker(Box::new(crate::engine::track::LucasKanade::default()))
    }

    /// The production set with the configured tracker (see [`build_tracker`]).
    pub fn standard_with_tracker(tracker: Box<dyn Tracker>) -> Self {
        let mut components = Self::with_engine(Engine::new(tracker));
        components
            .hooks
            .push(Arc::new(pictures::DiagnosticPictures::default()));
        components
    }

    pub fn with_engine(engine: Engine) -> Self {
        Self {
            engine: Arc::new(engine),
            hooks: Vec::new(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum StartError {
    #[error("data directory {dir}: {source}")]
    DataDir {
        dir: String,
        source: files::OpenError,
    },
    #[error(transparent)]
    Store(#[from] store::StoreError),
    #[error(transparent)]
    Backend(#[from] BackendError),
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: String,
        source: std::io::Error,
    },
    #[error(
        "no API key exists in {store}: create one with `spinrate keys create --name NAME \
         --admin` and this server's --data-dir or --database-url (the token is printed once), \
         or serve on a loopback address with --no-auth"
    )]
    NoApiKey { store: String },
    #[error("cannot start worker threads: {0}")]
    Workers(std::io::Error),
}

/// A started service: HTTP server, workers and watchdog.
pub struct RunningService {
    addr: SocketAddr,
    state: AppState,
    pool: WorkerPool,
    stop_server: tokio::sync::oneshot::Sender<()>,
    server: tokio::task::JoinHandle<()>,
}

/// How long in-flight HTTP requests may take to finish once the service stops.
const HTTP_DRAIN: Duration = Duration::from_secs(10);

/// Opens the data directory and database, recovers interrupted jobs, starts the workers and
/// starts serving. Must be called inside a Tokio runtime.
pub async fn start(config: Config, components: Components) -> Result<RunningService, StartError> {
    let opened = open_backends(&config).await?;
    if config.auth == access::AuthMode::Keys {
        let store = Arc::clone(&opened.backends.store);
        let keys = tokio::task::spawn_blocking(move || store.active_key_count())
            .await
            .expect("counting keys does not panic")?;
        if keys == 0 {
            return Err(StartError::NoApiKey {
                store: opened.backends.store.describe(),
            });
        }
    }
    let Opened { data, backends } = opened;
    let queue = JobQueue::new(config.queue_capacity);
    let board = Arc::new(WorkerBoard::default());
    let metrics = Arc::new(Metrics::default());
    let pool = start_workers(
        &config, components, &backends, &data, &queue, &board, &metrics,
    )?;

    let listener = match tokio::net::TcpListener::bind(&config.listen).await {
        Ok(listener) => listener,
        Err(source) => {
            pool.shutdown(Duration::ZERO).await;
            return Err(StartError::Listen {
                addr: config.listen.clone(),
                source,
            });
        }
    };
    let addr = listener.local_addr().map_err(|source| StartError::Listen {
        addr: config.listen.clone(),
        source,
    })?;
    tracing::info!(
        %addr,
        workers = config.workers,
        queue_capacity = config.queue_capacity,
        max_job_memory_bytes = config.max_job_memory,
        data_dir = %config.data_dir.display(),
        "serving"
    );
    let connections = server::Connections::new(config.http.max_connections);
    let header_timeout = config.http.header_timeout;
    let state = AppState::new(
        config,
        data,
        backends,
        queue,
        board,
        metrics,
        Arc::clone(&connections),
    );
    let router = app(state.clone());
    let (stop_server, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(server::serve(
        listener,
        router,
        connections,
        header_timeout,
        stopped,
    ));
    Ok(RunningService {
        addr,
        state,
        pool,
        stop_server,
        server,
    })
}

/// The process's data directory and stores, opened and cleaned up.
struct Opened {
    data: DataDir,
    backends: Backends,
}

/// Takes the data directory's lock, opens the stores and takes back what a stopped process
/// left: with SQLite (this process alone) every running job and every clip without a job;
/// with a shared store, only this process's scratch files (leases cover the rest).
async fn open_backends(config: &Config) -> Result<Opened, StartError> {
    let root = config.data_dir.clone();
    let backend = config.backend.clone();
    let max_attempts = i64::from(config.max_attempts);
    tokio::task::spawn_blocking(move || -> Result<_, StartError> {
        let data_dir_error = |source: files::OpenError| StartError::DataDir {
            dir: root.display().to_string(),
            source,
        };
        let data = DataDir::open(&root).map_err(data_dir_error)?;
        let backends = Backends::open(&backend, &data)?;
        let removed = data
            .remove_leftovers()
            .map_err(|error| data_dir_error(error.into()))?;
        let mut recovery = store::Recovery::default();
        let mut orphans = 0;
        if backends.exclusive {
            recovery = backends.store.requeue_abandoned(
                Abandoned::AllRunning,
                &job::timestamp_now(),
                max_attempts,
            )?;
            orphans = blobs::remove_orphans(
                backends.blobs.as_ref(),
                &backends.store.job_ids()?,
                Duration::ZERO,
            )
            .map_err(|error| data_dir_error(error.into()))?;
        }
        tracing::info!(
            store = %backends.store.describe(),
            blobs = %backends.blobs.describe(),
            requeued_interrupted = recovery.requeued,
            canceled_interrupted = recovery.canceled,
            failed_retries_exhausted = recovery.exhausted,
            removed_leftovers = removed + orphans,
            "storage ready"
        );
        Ok(Opened { data, backends })
    })
    .await
    .expect("start-up does not panic")
}

fn start_workers(
    config: &Config,
    components: Components,
    backends: &Backends,
    data: &DataDir,
    queue: &Arc<JobQueue>,
    board: &Arc<WorkerBoard>,
    metrics: &Arc<Metrics>,
) -> Result<WorkerPool, StartError> {
    let mut hooks: Vec<Arc<dyn JobHook>> = vec![Arc::clone(metrics) as Arc<dyn JobHook>];
    hooks.extend(components.hooks);
    WorkerPool::start(
        WorkerContext {
            store: Arc::clone(&backends.store),
            blobs: Arc::clone(&backends.blobs),
            exclusive: backends.exclusive,
            queue: Arc::clone(queue),
            board: Arc::clone(board),
            engine: components.engine,
            hooks,
            data: data.clone(),
            limits: config.limits,
            job_timeout: config.job_timeout,
            leases: config.leases,
            max_attempts: config.max_attempts,
        },
        config.workers,
    )
    .map_err(StartError::Workers)
}

impl RunningService {
    /// The address actually bound (useful with port 0).
    pub fn local_addr(&self) -> SocketAddr {
        self.addr
    }

    pub fn state(&self) -> &AppState {
        &self.state
    }

    /// Stops taking uploads and connections, lets running jobs finish within the configured
    /// grace period (the rest go back to the queue for the next start), then returns.
    pub async fn shutdown(self) {
        self.state.stop_accepting();
        let _ = self.stop_server.send(());
        let grace = self.state.config().shutdown_grace;
        self.pool.shutdown(grace).await;
        match tokio::time::timeout(HTTP_DRAIN, self.server).await {
            Ok(Ok(())) => {}
            Ok(Err(error)) => tracing::error!(%error, "the HTTP server task failed"),
            Err(_) => tracing::warn!("HTTP requests still open after the drain period; dropped"),
        }
        tracing::info!("stopped");
    }
}

/// `spinrate serve`: runs until SIGTERM or SIGINT; returns the exit code.
pub fn run(args: ServeArgs) -> i32 {
    let Some((config, tracker, runtime)) = prepare("serve", args) else {
        return 2;
    };
    runtime.block_on(async {
        let service = match start(config, Components::standard_with_tracker(tracker)).await {
            Ok(service) => service,
            Err(error) => return start_failed("serve", &error),
        };
        // The first stdout line, for scripts and tests that asked for port 0.
        print_ready(&format!("listening on {}", service.local_addr()));
        let signal = wait_for_stop_signal().await;
        tracing::info!(signal, "stopping: no new jobs; finishing running ones");
        service.shutdown().await;
        0
    })
}

/// `spinrate worker`: measurement workers without the HTTP API, taking jobs from the shared
/// store (`--database-url`, `--blob-store`) until SIGTERM or SIGINT; returns the exit code.
pub fn run_worker(args: ServeArgs) -> i32 {
    let Some((config, tracker, runtime)) = prepare("worker", args) else {
        return 2;
    };
    if config.backend == backends::Backend::Local {
        logging::stderr_line(
            "spinrate worker: needs --database-url and --blob-store (the store it shares with \
             `serve --workers 0`); a single machine runs `spinrate serve`, which has workers",
        );
        return 2;
    }
    runtime.block_on(async {
        let started = async {
            let Opened { data, backends } = open_backends(&config).await?;
            let queue = JobQueue::new(config.queue_capacity);
            let board = Arc::new(WorkerBoard::default());
            let metrics = Arc::new(Metrics::default());
            let components = Components::standard_with_tracker(tracker);
            start_workers(
                &config, components, &backends, &data, &queue, &board, &metrics,
            )
        };
        let pool = match started.await {
            Ok(pool) => pool,
            Err(error) => return start_failed("worker", &error),
        };
        tracing::info!(workers = config.workers, "worker ready");
        print_ready("worker ready");
        let signal = wait_for_stop_signal().await;
        tracing::info!(signal, "stopping: finishing running jobs");
        pool.shutdown(config.shutdown_grace).await;
        tracing::info!("stopped");
        0
    })
}

/// The configuration, logging, tracker and runtime both process roles start from; `None`
/// (exit code 2) after reporting a configuration error.
fn prepare(
    command: &str,
    args: ServeArgs,
) -> Option<(Config, Box<dyn Tracker>, tokio::runtime::Runtime)> {
    let tracker_choice = args.tracker.clone();
    let config = match Config::parse(args) {
        Ok(config) => config,
        Err(message) => {
            logging::stderr_line(&format!("spinrate {command}: {message}"));
            return None;
        }
    };
    logging::init(config.log_format);
    // Before the data directory and the port: a missing runtime library or model is a
    // configuration error, reported once here instead of failing every job.
    let tracker = match build_tracker(&tracker_choice) {
        Ok(tracker) => tracker,
        Err(error) => {
            tracing::error!(code = error.code(), %error, "cannot set up the tracker");
            logging::stderr_line(&format!("spinrate {command}: {}: {error}", error.code()));
            return None;
        }
    };
    tracing::info!(tracker = %tracker.name(), "tracker ready");
    match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("spinrate-http")
        .build()
    {
        Ok(runtime) => Some((config, tracker, runtime)),
        Err(error) => {
            logging::stderr_line(&format!(
                "spinrate {command}: cannot start the async runtime: {error}"
            ));
            None
        }
    }
}

fn start_failed(command: &str, error: &StartError) -> i32 {
    tracing::error!(%error, "cannot start");
    logging::stderr_line(&format!("spinrate {command}: {error}"));
    1
}

fn print_ready(line: &str) {
    let mut stdout = std::io::stdout();
    let _ = writeln!(stdout, "{line}");
    let _ = stdout.flush();
}

async fn wait_for_stop_signal() -> &'static str {
    use tokio::signal::unix::{SignalKind, signal};
    let mut terminate = match signal(SignalKind::terminate()) {
        Ok(stream) => stream,
        Err(error) => {
            tracing::warn!(%error, "cannot watch SIGTERM; only Ctrl-C stops the service");
            let _ = tokio::signal::ctrl_c().await;
            return "SIGINT";
        }
    };
    tokio::select! {
        _ = terminate.recv() => "SIGTERM",
        _ = tokio::signal::ctrl_c() => "SIGINT",
    }
}

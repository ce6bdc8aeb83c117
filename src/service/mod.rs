//! The HTTP service around the engine: `spinrate serve`.
//!
//! - [`api`]: routes and handlers ([`api::endpoints`] is the one list of routes; [`app`] builds
//!   the router from it).
//! - [`upload`]: streaming multipart uploads to disk; [`metadata`]: validated upload metadata.
//! - [`queue`] and [`worker`]: the bounded queue and the worker pool that runs the engine off
//!   the async runtime, with per-job panic isolation, time limits and finish hooks.
//! - [`store`]: SQLite (migrations in `migrations/`); [`files`]: the data directory.
//! - [`metrics`]: Prometheus text exposition.
//! - [`pictures`]: the overlay and plot drawn for each succeeded job, and their routes.
//! - [`dashboard`]: the web page at `/` (assets compiled in); [`capture`]: the phone capture
//!   page at `/capture`.
//!
//! Durability: an upload is written to `tmp/`, fsynced, moved into `jobs/{id}/`, and only then
//! is the job row committed and `202 Accepted` sent. At start-up, jobs left `running` go back
//! to `queued`, and every queued job runs.

pub mod access;
pub mod api;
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
use files::DataDir;
use metrics::Metrics;
use queue::JobQueue;
use store::Store;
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
    #[error("cannot listen on {addr}: {source}")]
    Listen {
        addr: String,
        source: std::io::Error,
    },
    #[error(
        "no API key exists in {dir}: create one with `spinrate keys create --name NAME --admin \
         --data-dir {dir}` (the token is printed once), or serve on a loopback address with \
         --no-auth"
    )]
    NoApiKey { dir: String },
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
    let root = config.data_dir.clone();
    let auth = config.auth;
    let max_attempts = i64::from(config.max_attempts);
    let startup = tokio::task::spawn_blocking(move || -> Result<_, StartError> {
        let data_dir_error = |source: files::OpenError| StartError::DataDir {
            dir: root.display().to_string(),
            source,
        };
        let data = DataDir::open(&root).map_err(data_dir_error)?;
        let store = Store::open(&data.database())?;
        if auth == access::AuthMode::Keys && store.active_key_count()? == 0 {
            return Err(StartError::NoApiKey {
                dir: root.display().to_string(),
            });
        }
        let recovery = store.recover(&job::timestamp_now(), max_attempts)?;
        let removed = data
            .remove_leftovers(&store.job_ids()?)
            .map_err(|error| data_dir_error(error.into()))?;
        tracing::info!(
            queued = recovery.queued.len(),
            requeued_interrupted = recovery.requeued,
            canceled_interrupted = recovery.canceled,
            failed_retries_exhausted = recovery.exhausted,
            removed_leftovers = removed,
            "database ready"
        );
        Ok((data, store, recovery))
    })
    .await
    .expect("start-up does not panic")?;
    let (data, store, recovery) = startup;
    let store = Arc::new(store);

    let queue = JobQueue::new(config.queue_capacity);
    for id in recovery.queued {
        queue.push_recovered(id);
    }
    let board = Arc::new(WorkerBoard::default());
    let metrics = Arc::new(Metrics::default());
    let mut hooks: Vec<Arc<dyn JobHook>> = vec![Arc::clone(&metrics) as Arc<dyn JobHook>];
    hooks.extend(components.hooks);
    let pool = WorkerPool::start(
        WorkerContext {
            store: Arc::clone(&store),
            queue: Arc::clone(&queue),
            board: Arc::clone(&board),
            engine: components.engine,
            hooks,
            data: data.clone(),
            limits: config.limits,
            job_timeout: config.job_timeout,
        },
        config.workers,
    )
    .map_err(StartError::Workers)?;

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
        store,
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
    let tracker_choice = args.tracker.clone();
    let config = match Config::parse(args) {
        Ok(config) => config,
        Err(message) => {
            logging::stderr_line(&format!("spinrate serve: {message}"));
            return 2;
        }
    };
    logging::init(config.log_format);
    // Before the data directory and the port: a missing runtime library or model is a
    // configuration error, reported once here instead of failing every job.
    let tracker = match build_tracker(&tracker_choice) {
        Ok(tracker) => tracker,
        Err(error) => {
            tracing::error!(code = error.code(), %error, "cannot set up the tracker");
            logging::stderr_line(&format!("spinrate serve: {}: {error}", error.code()));
            return 2;
        }
    };
    tracing::info!(tracker = %tracker.name(), "tracker ready");
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .thread_name("spinrate-http")
        .build()
    {
        Ok(runtime) => runtime,
        Err(error) => {
            logging::stderr_line(&format!(
                "spinrate serve: cannot start the async runtime: {error}"
            ));
            return 1;
        }
    };
    runtime.block_on(async {
        let service = match start(config, Components::standard_with_tracker(tracker)).await {
            Ok(service) => service,
            Err(error) => {
                tracing::error!(%error, "cannot start");
                logging::stderr_line(&format!("spinrate serve: {error}"));
                return 1;
            }
        };
        // The first stdout line, for scripts and tests that asked for port 0.
        let mut stdout = std::io::stdout();
        let _ = writeln!(stdout, "listening on {}", service.local_addr());
        let _ = stdout.flush();
        let signal = wait_for_stop_signal().await;
        tracing::info!(signal, "stopping: no new jobs; finishing running ones");
        service.shutdown().await;
        0
    })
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

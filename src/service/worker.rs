//! The worker pool: dedicated OS threads (never the async runtime's) that claim jobs from the
//! store and run the engine on them, one job per thread at a time.
//!
//! Isolation: each measurement runs inside `catch_unwind`, so a panic fails that job only.
//! Time limit: a watchdog thread raises the job's cancel flag at its deadline; the engine
//! checks it and stops, and the job fails with `job_timeout`. Shutdown: the queue closes,
//! running jobs get a grace period, then are stopped and put back in the queue for the next
//! start. Every final state is written with the attempt number as a guard, so a job finishes
//! exactly once.
//!
//! Leases: the watchdog renews the lease of every job this process runs (and learns of cancel
//! requests made through any API process), and puts back in the queue the jobs whose lease
//! lapsed because their worker died.

use std::collections::HashMap;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicI64, AtomicU8, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use serde_json::{Value, json};
use uuid::Uuid;

use super::backends::Leases;
use super::blobs::{self, BlobStore, WorkingCopy};
use super::files::DataDir;
use super::job::{JobError, JobRecord, timestamp_now};
use super::metadata::JobMetadata;
use super::queue::JobQueue;
use super::store::{Abandoned, Finish, JobStore, Lease, StoreError};
use crate::engine::{DecodeLimits, Engine, EngineError, JobControl, Measurement};
use crate::render::{OVERLAY_FILE, PLOT_FILE};

/// How a finished job ended, as hooks see it.
#[derive(Debug)]
pub enum JobOutcome {
    Succeeded(Box<Measurement>),
    Failed(JobError),
    Canceled,
}

/// What a [`JobHook`] learns about a job that reached its final state.
pub struct FinishedJob<'a> {
    pub id: Uuid,
    pub attempt: i64,
    /// The job's working folder: per-job artifacts (overlay, plots) go here, and are stored
    /// with the job once the hooks return.
    pub job_dir: &'a Path,
    pub clip_path: &'a Path,
    pub metadata: &'a JobMetadata,
    pub outcome: &'a JobOutcome,
    /// Wall time of the measurement.
    pub duration: Duration,
}

/// Observes every job a worker finishes (succeeded, failed or canceled while running).
///
/// Hooks run on the worker thread, inside the job's log span, after the measurement and
/// *before* the final state is stored: artifacts a hook writes into `job_dir` are stored by the
/// time a client sees the job finished. A panicking hook is logged and does not affect the job.
pub trait JobHook: Send + Sync {
    fn on_job_finished(&self, job: &FinishedJob<'_>);
}

/// Why a running job's cancel flag was raised; the first reason wins.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum StopReason {
    None = 0,
    Canceled = 1,
    TimedOut = 2,
    ShuttingDown = 3,
    /// The job's lease lapsed and it went back to the queue: another worker may have it.
    LeaseLost = 4,
}

/// A job a worker is on.
struct RunningJob {
    /// 0 until the worker has claimed the job.
    attempt: AtomicI64,
    cancel: AtomicBool,
    reason: AtomicU8,
    deadline: Instant,
    /// The watchdog gave up on an engine that ignored the cancel flag and failed the job itself.
    abandoned: AtomicBool,
}

impl RunningJob {
    fn stop(&self, reason: StopReason) {
        self.stop_announced(reason, || {});
    }

    /// Stops the measurement for `reason`; `announce` runs first, and only for the first
    /// reason given. Run before the measurement is told, what it logs precedes the job's end:
    /// logged after, a cancel's line could follow the canceled job's store (the scale-out test
    /// read the log as soon as the job showed canceled, and missed it).
    fn stop_announced(&self, reason: StopReason, announce: impl FnOnce()) {
        let first = self
            .reason
            .compare_exchange(
                StopReason::None as u8,
                reason as u8,
                Ordering::SeqCst,
                Ordering::SeqCst,
            )
            .is_ok();
        if first {
            announce();
        }
        self.cancel.store(true, Ordering::SeqCst);
    }

    fn reason(&self) -> StopReason {
        match self.reason.load(Ordering::SeqCst) {
            1 => StopReason::Canceled,
            2 => StopReason::TimedOut,
            3 => StopReason::ShuttingDown,
            4 => StopReason::LeaseLost,
            _ => StopReason::None,
        }
    }
}

/// What the workers are doing, shared with the HTTP side (cancel, readiness, metrics).
#[derive(Default)]
pub struct WorkerBoard {
    running: Mutex<HashMap<Uuid, Arc<RunningJob>>>,
    alive: AtomicUsize,
}

impl WorkerBoard {
    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<Uuid, Arc<RunningJob>>> {
        self.running.lock().expect("worker board lock")
    }

    /// Worker threads currently taking jobs.
    pub fn alive(&self) -> usize {
        self.alive.load(Ordering::SeqCst)
    }

    pub fn running(&self) -> usize {
        self.lock().len()
    }

    /// Asks the worker running `id` to stop; false when no worker has it.
    pub fn request_cancel(&self, id: Uuid) -> bool {
        match self.lock().get(&id) {
            Some(job) => {
                job.stop(StopReason::Canceled);
                true
            }
            None => false,
        }
    }

    fn register(&self, id: Uuid, attempt: i64, timeout: Duration) -> Arc<RunningJob> {
        let job = Arc::new(RunningJob {
            attempt: AtomicI64::new(attempt),
            cancel: AtomicBool::new(false),
            reason: AtomicU8::new(StopReason::None as u8),
            deadline: Instant::now() + timeout,
            abandoned: AtomicBool::new(false),
        });
        self.lock().insert(id, Arc::clone(&job));
        job
    }

    fn unregister(&self, id: Uuid) {
        self.lock().remove(&id);
    }

    fn snapshot(&self) -> Vec<(Uuid, Arc<RunningJob>)> {
        self.lock()
            .iter()
            .map(|(id, job)| (*id, Arc::clone(job)))
            .collect()
    }
}

/// Everything a worker thread needs.
pub struct WorkerContext {
    pub store: Arc<dyn JobStore>,
    pub blobs: Arc<dyn BlobStore>,
    /// True when this process alone uses the store (it recovered every job at start, and no
    /// other process can leave clips without jobs).
    pub exclusive: bool,
    pub queue: Arc<JobQueue>,
    pub board: Arc<WorkerBoard>,
    pub engine: Arc<Engine>,
    pub hooks: Vec<Arc<dyn JobHook>>,
    pub data: DataDir,
    pub limits: DecodeLimits,
    pub job_timeout: Duration,
    pub leases: Leases,
    pub max_attempts: u32,
}

/// After the deadline, how long an engine may ignore its cancel flag before the watchdog fails
/// the job without it.
const STUCK_GRACE: Duration = Duration::from_secs(10);
const WATCHDOG_TICK: Duration = Duration::from_millis(100);
/// Progress is stored at most this often, so a chatty engine does not flood the database.
const PROGRESS_INTERVAL: Duration = Duration::from_millis(500);
/// An idle worker looks at the store this often for jobs other processes stored; jobs stored
/// by this process wake it at once.
const CLAIM_POLL: Duration = Duration::from_secs(1);
/// How often stored clips without a job are looked for, in a shared store.
const ORPHAN_SWEEP: Duration = Duration::from_secs(600);

pub struct WorkerPool {
    context: Arc<WorkerContext>,
    threads: Vec<JoinHandle<()>>,
    watchdog: Option<JoinHandle<()>>,
    watchdog_stop: Arc<(Mutex<bool>, Condvar)>,
}

impl WorkerPool {
    pub fn start(context: WorkerContext, workers: usize) -> std::io::Result<Self> {
        let context = Arc::new(context);
        let mut threads = Vec::with_capacity(workers);
        for index in 0..workers {
            // Counted before the thread starts so readiness never sees a pool still booting.
            context.board.alive.fetch_add(1, Ordering::SeqCst);
            let thread_context = Arc::clone(&context);
            let name = format!("{}/worker-{index}", process_name());
            let spawned = std::thread::Builder::new()
                .name(format!("spinrate-worker-{index}"))
                .spawn(move || worker_loop(&thread_context, &name));
            match spawned {
                Ok(handle) => threads.push(handle),
                Err(error) => {
                    context.board.alive.fetch_sub(1, Ordering::SeqCst);
                    context.queue.close();
                    return Err(error);
                }
            }
        }
        let watchdog_stop = Arc::new((Mutex::new(false), Condvar::new()));
        let watchdog = {
            let context = Arc::clone(&context);
            let stop = Arc::clone(&watchdog_stop);
            std::thread::Builder::new()
                .name("spinrate-watchdog".into())
                .spawn(move || watchdog_loop(&context, &stop))?
        };
        Ok(Self {
            context,
            threads,
            watchdog: Some(watchdog),
            watchdog_stop,
        })
    }

    /// Stops taking jobs, lets running ones finish for up to `grace`, then stops them (they go
    /// back to the queue for the next start) and waits briefly for the threads.
    pub async fn shutdown(mut self, grace: Duration) {
        let board = Arc::clone(&self.context.board);
        self.context.queue.close();
        let running = board.running();
        if running > 0 {
            tracing::info!(
                running,
                grace_s = grace.as_secs_f64(),
                "waiting for running jobs"
            );
        }
        let deadline = tokio::time::Instant::now() + grace;
        while board.running() > 0 && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let left = board.snapshot();
        if !left.is_empty() {
            tracing::warn!(
                jobs = left.len(),
                "grace period over; stopping running jobs, they will run again on the next start"
            );
            for (_, job) in &left {
                job.stop(StopReason::ShuttingDown);
            }
        }
        let deadline = tokio::time::Instant::now() + STUCK_GRACE;
        while board.alive() > 0 && tokio::time::Instant::now() < deadline {
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        {
            let (stopped, wake) = &*self.watchdog_stop;
            *stopped.lock().expect("watchdog lock") = true;
            wake.notify_all();
        }
        if board.alive() > 0 {
            tracing::error!(
                workers = board.alive(),
                "worker threads did not stop; their jobs will run again on the next start"
            );
            return;
        }
        let threads: Vec<JoinHandle<()>> =
            self.threads.drain(..).chain(self.watchdog.take()).collect();
        let joined = tokio::task::spawn_blocking(move || {
            for thread in threads {
                let _ = thread.join();
            }
        });
        let _ = joined.await;
    }
}

/// Decrements the alive count however the thread ends.
struct AliveGuard<'a>(&'a WorkerBoard);

impl Drop for AliveGuard<'_> {
    fn drop(&mut self) {
        self.0.alive.fetch_sub(1, Ordering::SeqCst);
    }
}

fn worker_loop(context: &WorkerContext, name: &str) {
    let _alive = AliveGuard(&context.board);
    loop {
        let mark = context.queue.mark();
        if context.queue.is_closed() || !wait_for_storage(context) {
            break; // shutting down: queued jobs stay stored as queued
        }
        let claimed = context
            .store
            .claim_next(name, &timestamp_now(), context.leases.lease);
        let idle = match claimed {
            Ok(Some(job)) => {
                run_job(context, job);
                continue;
            }
            Ok(None) => CLAIM_POLL,
            Err(error) => {
                tracing::error!(%error, "could not claim a job; trying again shortly");
                STORAGE_POLL
            }
        };
        if !context.queue.wait_for_work(mark, idle) {
            break;
        }
    }
}

/// Where this process runs, for the lease's owner: `host/pid`.
fn process_name() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|name| name.trim().to_owned())
        .unwrap_or_else(|_| "localhost".to_owned());
    format!("{host}/{}", std::process::id())
}

/// How often a worker looks again at a full disk, or retries a failed state write (doubling
/// up to the longest).
const STORAGE_POLL: Duration = Duration::from_secs(1);
const WRITE_RETRY_FIRST: Duration = Duration::from_millis(250);
const WRITE_RETRY_LONGEST: Duration = Duration::from_secs(15);

/// Waits while the disk is too full to store a result (measuring a job whose result cannot be
/// kept only wastes it); false when the service stops meanwhile.
fn wait_for_storage(context: &WorkerContext) -> bool {
    if !context.data.storage_low() {
        return true;
    }
    tracing::warn!("the data directory's disk is full; waiting for space before the next job");
    while context.data.storage_low() {
        if context.queue.is_closed() {
            return false;
        }
        std::thread::sleep(STORAGE_POLL);
    }
    tracing::info!("disk space is back; taking jobs again");
    true
}

/// Runs a state write until it succeeds: a locked database or a full disk passes, and the job
/// must not stay `running` in a live process. Gives up only when the service stops (the next
/// start recovers the job).
fn write_with_retry<T>(
    context: &WorkerContext,
    what: &str,
    mut write: impl FnMut() -> Result<T, StoreError>,
) -> Option<T> {
    let mut delay = WRITE_RETRY_FIRST;
    loop {
        match write() {
            Ok(value) => return Some(value),
            Err(error) if context.queue.is_closed() => {
                tracing::error!(%error, what, "could not store; the next start will recover the job");
                return None;
            }
            Err(error) => {
                tracing::warn!(%error, what, retry_in_ms = delay.as_millis() as u64, "could not store; retrying");
                std::thread::sleep(delay);
                delay = (delay * 2).min(WRITE_RETRY_LONGEST);
            }
        }
    }
}

fn run_job(context: &WorkerContext, job: JobRecord) {
    let id = job.id;
    let running = context
        .board
        .register(id, job.attempts, context.job_timeout);
    let span = tracing::info_span!("job", job_id = %id, attempt = job.attempts);
    let _entered = span.enter();
    // A cancel that came between the claim and the registration was only stored.
    if let Ok(Lease::Held {
        cancel_requested: true,
    }) = context
        .store
        .renew_lease(id, job.attempts, context.leases.lease)
    {
        tracing::info!("cancel requested before the measurement began");
        running.stop(StopReason::Canceled);
    }
    tracing::info!(clip_bytes = job.upload_bytes, "measuring");

    let Some(copy) = check_out(context, &job) else {
        context.board.unregister(id);
        return;
    };
    let outcome = measure(context, &job, &running, &copy.clip);
    context.board.unregister(id);
    if running.abandoned.load(Ordering::SeqCst) {
        tracing::warn!("the measurement returned after the watchdog had failed the job");
        return;
    }
    match outcome {
        Measured::Done {
            outcome,
            metadata,
            duration,
        } => finish(context, &job, &copy, &metadata, &outcome, duration),
        Measured::Interrupted => match context.store.requeue(id, job.attempts) {
            Ok(_) => tracing::info!("stopped for shutdown; back in the queue"),
            // Shutting down: the next start (or the lease check) puts it back in the queue.
            Err(error) => {
                tracing::error!(%error, "could not requeue; it goes back once its lease lapses");
            }
        },
        Measured::LeaseLost => {
            tracing::warn!("the job's lease lapsed and it went back to the queue; result dropped");
        }
    }
}

/// The job's clip at a local path. A clip that is gone fails the job; a store out of reach
/// puts it back in the queue for a moment later.
fn check_out(context: &WorkerContext, job: &JobRecord) -> Option<WorkingCopy> {
    match context.blobs.check_out(job.id, &job.clip_file) {
        Ok(copy) => Some(copy),
        Err(error) if error.kind() == std::io::ErrorKind::NotFound => {
            tracing::error!(%error, "the job's clip is missing from the blob store");
            let failed = Finish::Failed(JobError {
                code: "clip_missing".into(),
                message: "the uploaded clip is no longer in the blob store".into(),
            });
            write_with_retry(context, "the final state", || {
                context
                    .store
                    .finish(job.id, job.attempts, &timestamp_now(), &failed)
            });
            None
        }
        Err(error) => {
            tracing::error!(%error, "could not fetch the clip; the job goes back to the queue");
            if let Err(error) = context.store.requeue(job.id, job.attempts) {
                tracing::error!(%error, "could not requeue; it goes back once its lease lapses");
            }
            std::thread::sleep(STORAGE_POLL);
            None
        }
    }
}

enum Measured {
    Done {
        outcome: JobOutcome,
        metadata: Box<JobMetadata>,
        duration: Duration,
    },
    /// Stopped because the service is shutting down: the job runs again on the next start.
    Interrupted,
    /// Stopped because the lease lapsed: the job is someone else's now.
    LeaseLost,
}

fn measure(
    context: &WorkerContext,
    job: &JobRecord,
    running: &RunningJob,
    clip: &Path,
) -> Measured {
    let metadata = match JobMetadata::parse(job.metadata.to_string().as_bytes()) {
        Ok(metadata) => metadata,
        Err(error) => {
            return Measured::Done {
                outcome: JobOutcome::Failed(JobError {
                    code: "stored_metadata_invalid".into(),
                    message: format!("the stored metadata no longer validates: {error:?}"),
                }),
                metadata: Box::default(),
                duration: Duration::ZERO,
            };
        }
    };
    let options = metadata.measure_options(context.limits);
    let progress = ProgressReporter::new(context.store.as_ref(), job.id, job.attempts);
    let report = |fraction: f32| progress.report(fraction);
    let control = JobControl {
        progress: &report,
        cancel: &running.cancel,
    };
    let started = Instant::now();
    let measured = catch_unwind(AssertUnwindSafe(|| {
        context.engine.measure(clip, &options, &control)
    }));
    let duration = started.elapsed();
    let outcome = match (measured, running.reason()) {
        (_, StopReason::Canceled) => JobOutcome::Canceled,
        (_, StopReason::LeaseLost) => return Measured::LeaseLost,
        (Ok(Ok(measurement)), _) => JobOutcome::Succeeded(Box::new(measurement)),
        (_, StopReason::ShuttingDown) => return Measured::Interrupted,
        (_, StopReason::TimedOut) => JobOutcome::Failed(timeout_error(context.job_timeout)),
        (Ok(Err(error)), StopReason::None) => JobOutcome::Failed(engine_error(&error)),
        (Err(panic), StopReason::None) => {
            let message = panic_message(panic.as_ref());
            tracing::error!(panic = %message, "the measurement panicked");
            JobOutcome::Failed(JobError {
                code: "engine_crashed".into(),
                message: format!("the measurement crashed: {message}"),
            })
        }
    };
    Measured::Done {
        outcome,
        metadata: Box::new(metadata),
        duration,
    }
}

fn finish(
    context: &WorkerContext,
    job: &JobRecord,
    copy: &WorkingCopy,
    metadata: &JobMetadata,
    outcome: &JobOutcome,
    duration: Duration,
) {
    on_job_finished(
        &context.hooks,
        &FinishedJob {
            id: job.id,
            attempt: job.attempts,
            job_dir: &copy.dir,
            clip_path: &copy.clip,
            metadata,
            outcome,
            duration,
        },
    );
    if matches!(outcome, JobOutcome::Succeeded(_))
        && let Err(error) = context
            .blobs
            .check_in(job.id, copy, &[OVERLAY_FILE, PLOT_FILE])
    {
        tracing::warn!(%error, "the diagnostic pictures could not be stored");
    }
    let final_state = match outcome {
        JobOutcome::Succeeded(measurement) => match split_measurement(measurement) {
            Ok((result, diagnostics)) => Finish::Succeeded {
                result,
                diagnostics,
            },
            Err(error) => Finish::Failed(JobError {
                code: "internal_error".into(),
                message: format!("the result could not be stored: {error}"),
            }),
        },
        JobOutcome::Failed(error) => Finish::Failed(error.clone()),
        JobOutcome::Canceled => Finish::Canceled,
    };
    let stored = write_with_retry(context, "the final state", || {
        context
            .store
            .finish(job.id, job.attempts, &timestamp_now(), &final_state)
    });
    match stored {
        Some(true) => match outcome {
            JobOutcome::Succeeded(m) => tracing::info!(
                rpm = m.rpm,
                status = ?m.status,
                duration_ms = duration.as_millis() as u64,
                "succeeded"
            ),
            JobOutcome::Failed(error) => tracing::warn!(
                code = %error.code,
                message = %error.message,
                duration_ms = duration.as_millis() as u64,
                "failed"
            ),
            JobOutcome::Canceled => tracing::info!("canceled"),
        },
        Some(false) => tracing::warn!("the job was no longer running this attempt; result dropped"),
        None => {}
    }
}

/// The hook point for everything that reacts to a finished job (metrics now; overlay and plot
/// rendering join here as further [`JobHook`]s).
fn on_job_finished(hooks: &[Arc<dyn JobHook>], job: &FinishedJob<'_>) {
    for hook in hooks {
        if let Err(panic) = catch_unwind(AssertUnwindSafe(|| hook.on_job_finished(job))) {
            tracing::error!(panic = %panic_message(panic.as_ref()), "a finished-job hook panicked");
        }
    }
}

/// The API's `result` (the measurement without diagnostics) and the diagnostics document
/// (stage figures plus per-method estimates, timings and the clip as decoded).
fn split_measurement(measurement: &Measurement) -> Result<(Value, Value), serde_json::Error> {
    let mut result = serde_json::to_value(measurement)?;
    let diagnostics = result
        .as_object_mut()
        .and_then(|fields| fields.remove("diagnostics"))
        .unwrap_or(Value::Null);
    let diagnostics = json!({
        "diagnostics": diagnostics,
        "methods": result.get("methods"),
        "timings_ms": result.get("timings_ms"),
        "clip": result.get("clip"),
    });
    Ok((result, diagnostics))
}

fn timeout_error(limit: Duration) -> JobError {
    JobError {
        code: "job_timeout".into(),
        message: format!(
            "the measurement took longer than the limit of {:.1} s",
            limit.as_secs_f64()
        ),
    }
}

fn engine_error(error: &EngineError) -> JobError {
    JobError {
        code: error.code().into(),
        message: error.to_string(),
    }
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(text) = payload.downcast_ref::<&str>() {
        (*text).to_owned()
    } else if let Some(text) = payload.downcast_ref::<String>() {
        text.clone()
    } else {
        "unknown panic".to_owned()
    }
}

/// Stores the engine's progress, throttled.
struct ProgressReporter<'a> {
    store: &'a dyn JobStore,
    id: Uuid,
    attempt: i64,
    last: Mutex<(Instant, f32)>,
}

impl<'a> ProgressReporter<'a> {
    fn new(store: &'a dyn JobStore, id: Uuid, attempt: i64) -> Self {
        Self {
            store,
            id,
            attempt,
            last: Mutex::new((Instant::now(), 0.0)),
        }
    }

    fn report(&self, fraction: f32) {
        if !fraction.is_finite() {
            return;
        }
        let fraction = fraction.clamp(0.0, 1.0);
        let Ok(mut last) = self.last.try_lock() else {
            return; // another engine thread is storing progress right now
        };
        if fraction <= last.1 + 0.01 || last.0.elapsed() < PROGRESS_INTERVAL {
            return;
        }
        *last = (Instant::now(), fraction);
        if let Err(error) = self
            .store
            .set_progress(self.id, self.attempt, f64::from(fraction))
        {
            tracing::warn!(%error, "could not store progress");
        }
    }
}

fn watchdog_loop(context: &WorkerContext, stop: &(Mutex<bool>, Condvar)) {
    let (stopped, wake) = stop;
    let mut keeper = LeaseKeeper::new(context);
    let mut guard = stopped.lock().expect("watchdog lock");
    while !*guard {
        guard = wake
            .wait_timeout(guard, WATCHDOG_TICK)
            .expect("watchdog lock")
            .0;
        let now = Instant::now();
        enforce_deadlines(context, now);
        keeper.tick(context, now);
    }
}

fn enforce_deadlines(context: &WorkerContext, now: Instant) {
    for (id, job) in context.board.snapshot() {
        if now < job.deadline {
            continue;
        }
        job.stop_announced(StopReason::TimedOut, || {
            tracing::warn!(job_id = %id, "time limit reached; stopping the measurement");
        });
        let attempt = job.attempt.load(Ordering::SeqCst);
        if job.reason() != StopReason::ShuttingDown
            && attempt > 0
            && now >= job.deadline + STUCK_GRACE
            && !job.abandoned.swap(true, Ordering::SeqCst)
        {
            tracing::error!(
                job_id = %id,
                "the measurement ignores its cancel flag; failing the job, its worker stays busy"
            );
            let failed = Finish::Failed(timeout_error(context.job_timeout));
            if let Err(error) = context.store.finish(id, attempt, &timestamp_now(), &failed) {
                tracing::error!(job_id = %id, %error, "could not fail a stuck job");
            }
        }
    }
}

/// The watchdog's store duties, each on its own period: renewing this process's leases,
/// taking back jobs whose lease lapsed, and (in a shared store) removing clips no job has.
struct LeaseKeeper {
    next_renewal: Instant,
    next_reclaim: Instant,
    next_sweep: Instant,
}

impl LeaseKeeper {
    fn new(context: &WorkerContext) -> Self {
        let now = Instant::now();
        Self {
            next_renewal: now + context.leases.lease / 3,
            next_reclaim: now,
            next_sweep: now,
        }
    }

    fn tick(&mut self, context: &WorkerContext, now: Instant) {
        let lease = context.leases.lease;
        if now >= self.next_renewal {
            renew_leases(context);
            self.next_renewal = now + lease / 3;
        }
        if now >= self.next_reclaim {
            reclaim_lapsed(context);
            self.next_reclaim = now + lease / 2;
        }
        if !context.exclusive && now >= self.next_sweep {
            sweep_orphans(context);
            self.next_sweep = now + ORPHAN_SWEEP;
        }
    }
}

/// Extends the lease of every job this process runs; a stored cancel request (made through
/// any process) or a lost lease stops the measurement.
fn renew_leases(context: &WorkerContext) {
    for (id, job) in context.board.snapshot() {
        let attempt = job.attempt.load(Ordering::SeqCst);
        match context.store.renew_lease(id, attempt, context.leases.lease) {
            Ok(Lease::Held {
                cancel_requested: true,
            }) => {
                job.stop_announced(StopReason::Canceled, || {
                    tracing::info!(job_id = %id, "cancel requested; stopping the measurement");
                });
            }
            Ok(Lease::Held { .. }) => {}
            Ok(Lease::Lost) => {
                job.stop_announced(StopReason::LeaseLost, || {
                    tracing::warn!(job_id = %id, "the job's lease was lost; stopping");
                });
            }
            Err(error) => tracing::warn!(job_id = %id, %error, "could not renew a job's lease"),
        }
    }
}

/// Puts back in the queue the jobs whose worker died (their lease lapsed); any process may
/// do it, and the store makes sure each is taken back once.
fn reclaim_lapsed(context: &WorkerContext) {
    let max_attempts = i64::from(context.max_attempts);
    match context
        .store
        .requeue_abandoned(Abandoned::LeaseExpired, &timestamp_now(), max_attempts)
    {
        Ok(recovery) if recovery != Default::default() => {
            tracing::warn!(
                requeued = recovery.requeued,
                canceled = recovery.canceled,
                failed_retries_exhausted = recovery.exhausted,
                "took back jobs whose worker stopped renewing its lease"
            );
            if recovery.requeued > 0 {
                context.queue.notify_stored();
            }
        }
        Ok(_) => {}
        Err(error) => tracing::warn!(%error, "could not look for jobs with lapsed leases"),
    }
}

fn sweep_orphans(context: &WorkerContext) {
    let removed = context
        .store
        .job_ids()
        .map_err(|e| e.to_string())
        .and_then(|known| {
            blobs::remove_orphans(context.blobs.as_ref(), &known, context.leases.orphan_grace)
                .map_err(|e| e.to_string())
        });
    match removed {
        Ok(0) => {}
        Ok(removed) => tracing::info!(removed, "removed stored clips that no job refers to"),
        Err(error) => tracing::warn!(%error, "could not look for stored clips without a job"),
    }
}

//! The job store: the record of every job and API key, and the queue the workers take jobs
//! from. Two implementations of one [`JobStore`] trait:
//!
//! - [`SqliteStore`] (the default): one file in the data directory, for one process;
//! - [`PostgresStore`]: a PostgreSQL database shared by many API and worker processes.
//!
//! The queue is the `jobs` table itself: a worker claims the oldest queued job atomically and
//! holds a lease on it, renewed while it measures ([`JobStore::renew_lease`]). A job whose lease
//! ran out (its worker died) goes back to the queue, once, by [`JobStore::requeue_abandoned`].
//! Every state write after the claim names the attempt it belongs to, so a job finishes
//! exactly once however many processes race on it.
//!
//! Every method blocks: callers on the async runtime go through `spawn_blocking`; workers call
//! them from their own threads.

use std::collections::HashSet;
use std::time::Duration;

use serde_json::Value;
use uuid::Uuid;

use super::job::{JobError, JobRecord, JobStatus};

mod keys;
mod postgres;
mod sqlite;
mod sqlite_keys;

pub use keys::{ApiKey, KeyLimits, KeyStore, NewKey};
pub use postgres::PostgresStore;
pub use sqlite::SqliteStore;

/// A migration: an SQL file, applied once, in version order.
pub struct Migration {
    pub version: i64,
    pub name: &'static str,
    pub sql: &'static str,
}

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Sqlite(#[from] rusqlite::Error),
    #[error("database error: {0}")]
    Postgres(#[from] ::postgres::Error),
    #[error(
        "the database's schema version {found} is newer than this build knows ({known}); \
         run a newer spinrate"
    )]
    SchemaTooNew { found: i64, known: i64 },
    #[error("stored job data is damaged: {0}")]
    Corrupt(String),
}

/// What a failed database call means for its caller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreFault {
    /// Another connection holds the write lock, or the database is out of reach for now:
    /// retry shortly.
    Busy,
    /// The disk is full: retry once space is freed.
    Full,
    /// Anything else.
    Other,
}

impl StoreError {
    pub fn fault(&self) -> StoreFault {
        match self {
            Self::Sqlite(error) => sqlite::fault(error),
            Self::Postgres(error) => postgres::fault(error),
            _ => StoreFault::Other,
        }
    }
}

/// What the upload handler stores for a new job.
#[derive(Debug, Clone)]
pub struct NewJob {
    pub id: Uuid,
    /// The API key that uploaded it (none on a server run open).
    pub owner: Option<Uuid>,
    pub created_at: String,
    pub idempotency_key: Option<String>,
    pub request_fingerprint: String,
    pub upload_filename: Option<String>,
    pub upload_bytes: u64,
    pub clip_file: String,
    pub clip_info: Value,
    pub metadata: Value,
    /// The capture warnings judged from the metadata and the probed clip (a JSON array).
    pub warnings: Value,
}

/// What [`JobStore::insert`] did.
#[derive(Debug)]
pub enum Inserted {
    Stored(Box<JobRecord>),
    /// Another job holds the idempotency key.
    KeyTaken,
    /// The queue holds its capacity of waiting jobs (counted across every process).
    QueueFull,
}

/// A job's final state as a worker reports it.
#[derive(Debug, Clone)]
pub enum Finish {
    Succeeded { result: Value, diagnostics: Value },
    Failed(JobError),
    Canceled,
}

#[derive(Debug)]
pub enum CancelOutcome {
    /// It was queued: it is canceled now.
    Canceled(JobRecord),
    /// It is running: its worker stops at its next lease renewal (or at once, in-process).
    Requested(JobRecord),
    AlreadyFinished(JobRecord),
    NotFound,
}

/// A running attempt's lease, as its worker renews it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lease {
    Held {
        cancel_requested: bool,
    },
    /// The attempt is no longer running (it finished, or its lease ran out and the job went
    /// back to the queue): the worker stops and stores nothing.
    Lost,
}

/// Which running jobs [`JobStore::requeue_abandoned`] takes back.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Abandoned {
    /// Every running job: at the start of the one process that owns the database (SQLite).
    AllRunning,
    /// Running jobs whose lease ran out: their worker died (a shared database).
    LeaseExpired,
}

/// What taking back abandoned jobs did.
#[derive(Debug, Default, PartialEq, Eq)]
pub struct Recovery {
    /// Jobs put back in the queue.
    pub requeued: usize,
    /// Jobs with a cancel request: finished as canceled.
    pub canceled: usize,
    /// Jobs that had been started the most times allowed: failed with `retries_exhausted`.
    pub exhausted: usize,
}

/// The queue as the store sees it, across every process.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct QueueStats {
    pub queued: usize,
    pub running: usize,
    /// When the oldest queued job was accepted (RFC 3339), if any is queued.
    pub oldest_queued_at: Option<String>,
}

/// The message of a job failed because every allowed start ended without a result.
const RETRIES_EXHAUSTED: &str = "retries_exhausted";

/// The record of jobs and keys, and the shared queue. See the module documentation.
pub trait JobStore: KeyStore + Send + Sync {
    /// What it is, for logs and `/readyz` (never a password).
    fn describe(&self) -> String;

    /// Stores a new queued job unless the idempotency key is taken or `queue_capacity` jobs
    /// are already waiting.
    fn insert(&self, job: &NewJob, queue_capacity: usize) -> Result<Inserted, StoreError>;
    fn get(&self, id: Uuid) -> Result<Option<JobRecord>, StoreError>;
    fn find_by_idempotency_key(&self, key: &str) -> Result<Option<JobRecord>, StoreError>;
    /// Newest first; `before_seq` is the cursor (the `seq` of the last job of the previous
    /// page). With an `owner`, only the jobs that key uploaded.
    fn list(
        &self,
        owner: Option<Uuid>,
        statuses: &[JobStatus],
        before_seq: Option<i64>,
        limit: usize,
    ) -> Result<Vec<JobRecord>, StoreError>;

    /// Moves the oldest queued job to running for one more attempt, leased to `worker` for
    /// `lease`; `None` when nothing is queued. Two workers never claim the same attempt.
    fn claim_next(
        &self,
        worker: &str,
        now: &str,
        lease: Duration,
    ) -> Result<Option<JobRecord>, StoreError>;
    /// Extends a running attempt's lease and says whether a cancel was requested.
    fn renew_lease(&self, id: Uuid, attempt: i64, lease: Duration) -> Result<Lease, StoreError>;
    /// Records progress of the given attempt (a stale attempt changes nothing).
    fn set_progress(&self, id: Uuid, attempt: i64, progress: f64) -> Result<(), StoreError>;
    /// Stores the final state of the given attempt. False when the job was no longer running
    /// that attempt, so a job finishes exactly once.
    fn finish(
        &self,
        id: Uuid,
        attempt: i64,
        now: &str,
        finish: &Finish,
    ) -> Result<bool, StoreError>;
    /// Puts a running attempt back in the queue (its process is stopping mid-job).
    fn requeue(&self, id: Uuid, attempt: i64) -> Result<bool, StoreError>;
    /// Cancels a queued job at once, or flags a running one for its worker.
    fn cancel(&self, id: Uuid, now: &str) -> Result<CancelOutcome, StoreError>;
    /// Takes back running jobs nobody is measuring any more: canceled if a cancel was
    /// requested, failed with `retries_exhausted` after `max_attempts` starts, otherwise
    /// queued again with their attempt count.
    fn requeue_abandoned(
        &self,
        scope: Abandoned,
        now: &str,
        max_attempts: i64,
    ) -> Result<Recovery, StoreError>;
    fn queue_stats(&self) -> Result<QueueStats, StoreError>;

    /// Every job id (to find stored clips no job refers to).
    fn job_ids(&self) -> Result<HashSet<Uuid>, StoreError>;
    /// The job's status and stored diagnostics; `None` when there is no such job.
    fn diagnostics(&self, id: Uuid) -> Result<Option<(JobStatus, Option<Value>)>, StoreError>;
    /// Proves the database takes writes (for `/readyz`).
    fn check_writable(&self, now: &str) -> Result<(), StoreError>;
}

/// The columns every job query reads, in [`JobRecord`] order; both databases name them alike.
const JOB_COLUMNS: &str = "seq, id, status, revision, progress, created_at, started_at, \
    finished_at, attempts, cancel_requested, idempotency_key, request_fingerprint, \
    upload_filename, upload_bytes, clip_file, clip_info_json, metadata_json, result_json, \
    error_code, error_message, warnings_json, owner_key_id";

const KEY_COLUMNS: &str =
    "id, name, admin, uploads_per_minute, max_jobs_in_flight, created_at, revoked_at";

/// The `AND status IN (…)` filter of a listing (the names come from [`JobStatus`], never from
/// a client).
fn status_filter(statuses: &[JobStatus]) -> String {
    if statuses.is_empty() {
        return String::new();
    }
    let names: Vec<String> = statuses.iter().map(|s| format!("'{s}'")).collect();
    format!("AND status IN ({})", names.join(", "))
}

/// The columns of a final state, as both databases store them.
struct FinishColumns<'a> {
    status: JobStatus,
    result: Option<String>,
    diagnostics: Option<String>,
    error: Option<&'a JobError>,
}

impl<'a> FinishColumns<'a> {
    fn of(finish: &'a Finish) -> Self {
        match finish {
            Finish::Succeeded {
                result,
                diagnostics,
            } => Self {
                status: JobStatus::Succeeded,
                result: Some(result.to_string()),
                diagnostics: Some(diagnostics.to_string()),
                error: None,
            },
            Finish::Failed(error) => Self {
                status: JobStatus::Failed,
                result: None,
                diagnostics: None,
                error: Some(error),
            },
            Finish::Canceled => Self {
                status: JobStatus::Canceled,
                result: None,
                diagnostics: None,
                error: None,
            },
        }
    }
}

/// A job row's columns as text and numbers, before parsing: both databases fill one.
struct RawJob {
    seq: i64,
    id: String,
    status: String,
    revision: i64,
    progress: f64,
    created_at: String,
    started_at: Option<String>,
    finished_at: Option<String>,
    attempts: i64,
    cancel_requested: bool,
    idempotency_key: Option<String>,
    request_fingerprint: String,
    upload_filename: Option<String>,
    upload_bytes: i64,
    clip_file: String,
    clip_info: String,
    metadata: String,
    result: Option<String>,
    error_code: Option<String>,
    error_message: Option<String>,
    warnings: String,
    owner: Option<String>,
}

impl RawJob {
    /// Catches data the database holds but the service cannot read.
    fn parse(self) -> Result<JobRecord, StoreError> {
        Ok(JobRecord {
            seq: self.seq,
            id: parse_id(&self.id)?,
            status: self.status.parse().map_err(StoreError::Corrupt)?,
            revision: self.revision,
            progress: self.progress,
            created_at: self.created_at,
            started_at: self.started_at,
            finished_at: self.finished_at,
            attempts: self.attempts,
            cancel_requested: self.cancel_requested,
            idempotency_key: self.idempotency_key,
            request_fingerprint: self.request_fingerprint,
            upload_filename: self.upload_filename,
            upload_bytes: self.upload_bytes,
            clip_file: self.clip_file,
            owner: self.owner.as_deref().map(parse_id).transpose()?,
            clip_info: parse_json(&self.clip_info)?,
            metadata: parse_json(&self.metadata)?,
            result: self.result.as_deref().map(parse_json).transpose()?,
            error: self.error_code.map(|code| JobError {
                code,
                message: self.error_message.unwrap_or_default(),
            }),
            warnings: parse_json(&self.warnings)?,
        })
    }
}

/// A key row's columns before parsing.
struct RawKey {
    id: String,
    name: String,
    admin: bool,
    uploads_per_minute: u32,
    max_jobs_in_flight: u32,
    created_at: String,
    revoked_at: Option<String>,
}

impl RawKey {
    fn parse(self) -> Result<ApiKey, StoreError> {
        Ok(ApiKey {
            id: parse_id(&self.id)?,
            name: self.name,
            admin: self.admin,
            limits: KeyLimits {
                uploads_per_minute: self.uploads_per_minute,
                max_jobs_in_flight: self.max_jobs_in_flight,
            },
            created_at: self.created_at,
            revoked_at: self.revoked_at,
        })
    }
}

fn require(job: Option<JobRecord>) -> Result<JobRecord, StoreError> {
    job.ok_or_else(|| StoreError::Corrupt("a job vanished inside a transaction".into()))
}

fn parse_id(text: &str) -> Result<Uuid, StoreError> {
    Uuid::parse_str(text).map_err(|e| StoreError::Corrupt(format!("id {text:?}: {e}")))
}

fn parse_json(text: &str) -> Result<Value, StoreError> {
    serde_json::from_str(text).map_err(|e| StoreError::Corrupt(format!("JSON column: {e}")))
}

/// The message stored with [`RETRIES_EXHAUSTED`], written out by each database's SQL as
/// `PREFIX || attempts || SUFFIX`.
const RETRIES_MESSAGE_PREFIX: &str = "the measurement was started ";
const RETRIES_MESSAGE_SUFFIX: &str =
    " times and never finished: the service stopped or crashed during each";

//! SQLite storage for jobs. One file in the data directory, WAL journal, `synchronous=FULL` so a
//! committed job survives power loss, short `BEGIN IMMEDIATE` write transactions, and the
//! versioned SQL files of `migrations/` applied at start-up.
//!
//! Every method blocks: callers on the async runtime go through `spawn_blocking`; workers call
//! them from their own threads.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use rusqlite::{Connection, OptionalExtension, Row, TransactionBehavior, params};
use serde_json::Value;
use uuid::Uuid;

use super::job::{JobError, JobRecord, JobStatus};

mod keys;
pub use keys::{ApiKey, KeyLimits, NewKey};

/// A migration: `migrations/{name}.sql`, applied once, in version order.
pub struct Migration {
    pub version: i64,
    pub name: &'static str,
    pub sql: &'static str,
}

/// Every migration, oldest first. A new file in `migrations/` gets a line here (a unit test
/// checks the two agree).
pub const MIGRATIONS: &[Migration] = &[
    Migration {
        version: 1,
        name: "0001_jobs",
        sql: include_str!("../../../migrations/0001_jobs.sql"),
    },
    Migration {
        version: 2,
        name: "0002_upload_warnings",
        sql: include_str!("../../../migrations/0002_upload_warnings.sql"),
    },
    Migration {
        version: 3,
        name: "0003_api_keys",
        sql: include_str!("../../../migrations/0003_api_keys.sql"),
    },
];

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("database error: {0}")]
    Sqlite(#[from] rusqlite::Error),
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
    /// Another connection holds the write lock: retry shortly.
    Busy,
    /// The disk is full: retry once space is freed.
    Full,
    /// Anything else.
    Other,
}

impl StoreError {
    pub fn fault(&self) -> StoreFault {
        let Self::Sqlite(rusqlite::Error::SqliteFailure(error, _)) = self else {
            return StoreFault::Other;
        };
        match error.code {
            rusqlite::ErrorCode::DatabaseBusy | rusqlite::ErrorCode::DatabaseLocked => {
                StoreFault::Busy
            }
            rusqlite::ErrorCode::DiskFull => StoreFault::Full,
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
    /// It is running: the worker has been asked to stop.
    Requested(JobRecord),
    AlreadyFinished(JobRecord),
    NotFound,
}

/// What start-up recovery did.
#[derive(Debug, Default)]
pub struct Recovery {
    /// Jobs found `running` (the previous process stopped mid-job) and put back in the queue.
    pub requeued: usize,
    /// Jobs found `running` with a cancel request: finished as canceled.
    pub canceled: usize,
    /// Jobs found `running` that had been started the most times allowed: failed with
    /// `retries_exhausted`.
    pub exhausted: usize,
    /// Every queued job, oldest first: the queue's content at start.
    pub queued: Vec<Uuid>,
}

/// How long a call waits for another connection's write lock before it fails as busy: short,
/// so an upload hears `database_busy` (503 + Retry-After) quickly; the workers retry their
/// writes themselves.
const BUSY_TIMEOUT: Duration = Duration::from_secs(2);
/// Idle connections kept for reuse; more are opened under load and closed after.
const IDLE_CONNECTIONS: usize = 8;

const JOB_COLUMNS: &str = "seq, id, status, revision, progress, created_at, started_at, \
    finished_at, attempts, cancel_requested, idempotency_key, request_fingerprint, \
    upload_filename, upload_bytes, clip_file, clip_info_json, metadata_json, result_json, \
    error_code, error_message, warnings_json, owner_key_id";

pub struct Store {
    path: PathBuf,
    idle: Mutex<Vec<Connection>>,
}

impl Store {
    /// Opens (creating if needed) the database and applies pending migrations.
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let store = Self {
            path: path.to_owned(),
            idle: Mutex::new(Vec::new()),
        };
        store.with_conn(migrate)?;
        Ok(store)
    }

    fn connect(&self) -> Result<Connection, StoreError> {
        let conn = Connection::open(&self.path)?;
        conn.busy_timeout(BUSY_TIMEOUT)?;
        let mode: String = conn.query_row("PRAGMA journal_mode = WAL", [], |r| r.get(0))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError::Corrupt(format!(
                "SQLite refused WAL mode (got {mode})"
            )));
        }
        conn.execute_batch("PRAGMA synchronous = FULL; PRAGMA foreign_keys = ON;")?;
        Ok(conn)
    }

    /// Runs `f` on a pooled connection.
    fn with_conn<R>(
        &self,
        f: impl FnOnce(&mut Connection) -> Result<R, StoreError>,
    ) -> Result<R, StoreError> {
        let pooled = self.idle.lock().expect("connection pool lock").pop();
        let mut conn = match pooled {
            Some(conn) => conn,
            None => self.connect()?,
        };
        let result = f(&mut conn);
        // A connection left inside a transaction by an error is not reused.
        if conn.is_autocommit() {
            let mut idle = self.idle.lock().expect("connection pool lock");
            if idle.len() < IDLE_CONNECTIONS {
                idle.push(conn);
            }
        }
        result
    }

    /// Stores a new queued job; `None` when its idempotency key is already taken.
    pub fn insert(&self, job: &NewJob) -> Result<Option<JobRecord>, StoreError> {
        self.with_conn(|conn| {
            let inserted = conn.execute(
                "INSERT INTO jobs (id, status, created_at, idempotency_key, request_fingerprint, \
                 upload_filename, upload_bytes, clip_file, clip_info_json, metadata_json, \
                 warnings_json, owner_key_id) \
                 VALUES (?1, 'queued', ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11) \
                 ON CONFLICT (idempotency_key) DO NOTHING",
                params![
                    job.id.to_string(),
                    job.created_at,
                    job.idempotency_key,
                    job.request_fingerprint,
                    job.upload_filename,
                    job.upload_bytes as i64,
                    job.clip_file,
                    job.clip_info.to_string(),
                    job.metadata.to_string(),
                    job.warnings.to_string(),
                    job.owner.map(|owner| owner.to_string()),
                ],
            )?;
            if inserted == 0 {
                return Ok(None);
            }
            get_job(conn, job.id)
        })
    }

    pub fn get(&self, id: Uuid) -> Result<Option<JobRecord>, StoreError> {
        self.with_conn(|conn| get_job(conn, id))
    }

    pub fn find_by_idempotency_key(&self, key: &str) -> Result<Option<JobRecord>, StoreError> {
        self.with_conn(|conn| {
            let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE idempotency_key = ?1");
            conn.prepare_cached(&sql)?
                .query_row([key], read_job)
                .optional()?
                .transpose()
        })
    }

    /// Newest first; `before_seq` is the cursor (the `seq` of the last job of the previous page).
    /// With an `owner`, only the jobs that key uploaded.
    pub fn list(
        &self,
        owner: Option<Uuid>,
        statuses: &[JobStatus],
        before_seq: Option<i64>,
        limit: usize,
    ) -> Result<Vec<JobRecord>, StoreError> {
        self.with_conn(|conn| {
            let status_filter = if statuses.is_empty() {
                String::new()
            } else {
                let names: Vec<String> = statuses.iter().map(|s| format!("'{s}'")).collect();
                format!("AND status IN ({})", names.join(", "))
            };
            let owner_filter = if owner.is_some() {
                "AND owner_key_id = ?3"
            } else {
                "AND ?3 IS NULL"
            };
            let sql = format!(
                "SELECT {JOB_COLUMNS} FROM jobs WHERE seq < ?1 {status_filter} {owner_filter} \
                 ORDER BY seq DESC LIMIT ?2"
            );
            let mut statement = conn.prepare_cached(&sql)?;
            let rows = statement.query_map(
                params![
                    before_seq.unwrap_or(i64::MAX),
                    limit as i64,
                    owner.map(|o| o.to_string())
                ],
                read_job,
            )?;
            let mut jobs = Vec::new();
            for row in rows {
                jobs.push(row??);
            }
            Ok(jobs)
        })
    }

    /// Moves a queued job to running for one more attempt; `None` when it is no longer queued
    /// (canceled meanwhile).
    pub fn claim(&self, id: Uuid, now: &str) -> Result<Option<JobRecord>, StoreError> {
        self.with_conn(|conn| {
            let sql = format!(
                "UPDATE jobs SET status = 'running', started_at = ?2, attempts = attempts + 1, \
                 progress = 0, revision = revision + 1 \
                 WHERE id = ?1 AND status = 'queued' RETURNING {JOB_COLUMNS}"
            );
            conn.prepare_cached(&sql)?
                .query_row(params![id.to_string(), now], read_job)
                .optional()?
                .transpose()
        })
    }

    /// Records progress of the given attempt (a stale attempt changes nothing).
    pub fn set_progress(&self, id: Uuid, attempt: i64, progress: f64) -> Result<(), StoreError> {
        self.with_conn(|conn| {
            conn.prepare_cached(
                "UPDATE jobs SET progress = ?3, revision = revision + 1 \
                 WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
            )?
            .execute(params![id.to_string(), attempt, progress])?;
            Ok(())
        })
    }

    /// Stores the final state of the given attempt. False when the job was no longer running
    /// that attempt (the watchdog already failed it), so a job finishes exactly once.
    pub fn finish(
        &self,
        id: Uuid,
        attempt: i64,
        now: &str,
        finish: &Finish,
    ) -> Result<bool, StoreError> {
        let (status, result, diagnostics, error) = match finish {
            Finish::Succeeded {
                result,
                diagnostics,
            } => (
                JobStatus::Succeeded,
                Some(result.to_string()),
                Some(diagnostics.to_string()),
                None,
            ),
            Finish::Failed(error) => (JobStatus::Failed, None, None, Some(error)),
            Finish::Canceled => (JobStatus::Canceled, None, None, None),
        };
        self.with_conn(|conn| {
            let changed = conn
                .prepare_cached(
                    "UPDATE jobs SET status = ?3, finished_at = ?4, result_json = ?5, \
                     diagnostics_json = ?6, error_code = ?7, error_message = ?8, \
                     progress = CASE WHEN ?3 = 'succeeded' THEN 1 ELSE progress END, \
                     revision = revision + 1 \
                     WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
                )?
                .execute(params![
                    id.to_string(),
                    attempt,
                    status.as_str(),
                    now,
                    result,
                    diagnostics,
                    error.map(|e| &e.code),
                    error.map(|e| &e.message),
                ])?;
            Ok(changed == 1)
        })
    }

    /// Puts a running attempt back in the queue (the service is stopping mid-job).
    pub fn requeue(&self, id: Uuid, attempt: i64) -> Result<bool, StoreError> {
        self.with_conn(|conn| {
            let changed = conn.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, revision = revision + 1 \
                 WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
                params![id.to_string(), attempt],
            )?;
            Ok(changed == 1)
        })
    }

    /// Cancels a queued job at once, or flags a running one for its worker.
    pub fn cancel(&self, id: Uuid, now: &str) -> Result<CancelOutcome, StoreError> {
        self.with_conn(|conn| {
            let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
            let Some(job) = get_job(&tx, id)? else {
                return Ok(CancelOutcome::NotFound);
            };
            let outcome = match job.status {
                JobStatus::Queued => {
                    tx.execute(
                        "UPDATE jobs SET status = 'canceled', cancel_requested = 1, \
                         finished_at = ?2, revision = revision + 1 WHERE id = ?1",
                        params![id.to_string(), now],
                    )?;
                    CancelOutcome::Canceled(require(get_job(&tx, id)?)?)
                }
                JobStatus::Running => {
                    if !job.cancel_requested {
                        tx.execute(
                            "UPDATE jobs SET cancel_requested = 1, revision = revision + 1 \
                             WHERE id = ?1",
                            [id.to_string()],
                        )?;
                    }
                    CancelOutcome::Requested(require(get_job(&tx, id)?)?)
                }
                _ => CancelOutcome::AlreadyFinished(job),
            };
            tx.commit()?;
            Ok(outcome)
        })
    }

    /// Start-up: jobs left `running` by a stopped process go back to `queued` (or to
    /// `canceled` when a cancel was requested), and the queue is every queued job.
    pub fn recover(&self, now: &str, max_attempts: i64) -> Result<Recovery, StoreError> {
        self.with_conn(|conn| {
            let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
            let canceled = tx.execute(
                "UPDATE jobs SET status = 'canceled', finished_at = ?1, revision = revision + 1 \
                 WHERE status = 'running' AND cancel_requested = 1",
                [now],
            )?;
            // Each start of a job counts; one found running again had its process die under
            // it, and a clip that takes the process down every time must not loop forever.
            let exhausted = tx.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?1, revision = revision + 1, \
                 error_code = 'retries_exhausted', \
                 error_message = 'the measurement was started ' || attempts || \
                 ' times and never finished: the service stopped or crashed during each' \
                 WHERE status = 'running' AND attempts >= ?2",
                params![now, max_attempts],
            )?;
            let requeued = tx.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, revision = revision + 1 \
                 WHERE status = 'running'",
                [],
            )?;
            let queued = {
                let mut statement =
                    tx.prepare("SELECT id FROM jobs WHERE status = 'queued' ORDER BY seq")?;
                let ids = statement.query_map([], |r| r.get::<_, String>(0))?;
                let mut queued = Vec::new();
                for id in ids {
                    queued.push(parse_id(&id?)?);
                }
                queued
            };
            tx.commit()?;
            Ok(Recovery {
                requeued,
                canceled,
                exhausted,
                queued,
            })
        })
    }

    /// Every job id (start-up uses it to remove job directories no row refers to).
    pub fn job_ids(&self) -> Result<HashSet<Uuid>, StoreError> {
        self.with_conn(|conn| {
            let mut statement = conn.prepare("SELECT id FROM jobs")?;
            let ids = statement.query_map([], |r| r.get::<_, String>(0))?;
            let mut set = HashSet::new();
            for id in ids {
                set.insert(parse_id(&id?)?);
            }
            Ok(set)
        })
    }

    /// The job's status and stored diagnostics; `None` when there is no such job.
    pub fn diagnostics(&self, id: Uuid) -> Result<Option<(JobStatus, Option<Value>)>, StoreError> {
        self.with_conn(|conn| {
            let row = conn
                .prepare_cached("SELECT status, diagnostics_json FROM jobs WHERE id = ?1")?
                .query_row([id.to_string()], |r| {
                    Ok((r.get::<_, String>(0)?, r.get::<_, Option<String>>(1)?))
                })
                .optional()?;
            let Some((status, diagnostics)) = row else {
                return Ok(None);
            };
            let status = status.parse().map_err(StoreError::Corrupt)?;
            let diagnostics = diagnostics.as_deref().map(parse_json).transpose()?;
            Ok(Some((status, diagnostics)))
        })
    }

    /// Proves the database takes writes (for `/readyz`).
    pub fn check_writable(&self, now: &str) -> Result<(), StoreError> {
        self.with_conn(|conn| {
            conn.execute(
                "INSERT INTO readiness_probe (id, checked_at) VALUES (1, ?1) \
                 ON CONFLICT (id) DO UPDATE SET checked_at = excluded.checked_at",
                [now],
            )?;
            Ok(())
        })
    }
}

fn migrate(conn: &mut Connection) -> Result<(), StoreError> {
    conn.execute_batch(
        "CREATE TABLE IF NOT EXISTS schema_migrations (\
             version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)",
    )?;
    let known = MIGRATIONS.last().map_or(0, |m| m.version);
    let found: i64 = conn.query_row(
        "SELECT COALESCE(MAX(version), 0) FROM schema_migrations",
        [],
        |r| r.get(0),
    )?;
    if found > known {
        return Err(StoreError::SchemaTooNew { found, known });
    }
    for migration in MIGRATIONS.iter().filter(|m| m.version > found) {
        let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
        // Another process may have applied it while this one waited for the lock.
        let applied: bool = tx.query_row(
            "SELECT EXISTS (SELECT 1 FROM schema_migrations WHERE version = ?1)",
            [migration.version],
            |r| r.get(0),
        )?;
        if !applied {
            tx.execute_batch(migration.sql)?;
            tx.execute(
                "INSERT INTO schema_migrations (version, name, applied_at) VALUES (?1, ?2, ?3)",
                params![
                    migration.version,
                    migration.name,
                    super::job::timestamp_now()
                ],
            )?;
            tracing::info!(
                version = migration.version,
                name = migration.name,
                "applied migration"
            );
        }
        tx.commit()?;
    }
    Ok(())
}

fn get_job(conn: &Connection, id: Uuid) -> Result<Option<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = ?1");
    conn.prepare_cached(&sql)?
        .query_row([id.to_string()], read_job)
        .optional()?
        .transpose()
}

fn require(job: Option<JobRecord>) -> Result<JobRecord, StoreError> {
    job.ok_or_else(|| StoreError::Corrupt("a job vanished inside a transaction".into()))
}

fn parse_id(text: &str) -> Result<Uuid, StoreError> {
    Uuid::parse_str(text).map_err(|e| StoreError::Corrupt(format!("job id {text:?}: {e}")))
}

fn parse_json(text: &str) -> Result<Value, StoreError> {
    serde_json::from_str(text).map_err(|e| StoreError::Corrupt(format!("JSON column: {e}")))
}

/// Maps a row of [`JOB_COLUMNS`]; the outer `Result` is SQLite's, the inner one catches data
/// that SQLite holds but the service cannot read.
fn read_job(row: &Row<'_>) -> rusqlite::Result<Result<JobRecord, StoreError>> {
    let id: String = row.get(1)?;
    let status: String = row.get(2)?;
    let clip_info: String = row.get(15)?;
    let metadata: String = row.get(16)?;
    let result: Option<String> = row.get(17)?;
    let error_code: Option<String> = row.get(18)?;
    let error_message: Option<String> = row.get(19)?;
    let warnings: String = row.get(20)?;
    let owner: Option<String> = row.get(21)?;
    let seq: i64 = row.get(0)?;
    let revision: i64 = row.get(3)?;
    let progress: f64 = row.get(4)?;
    let created_at: String = row.get(5)?;
    let started_at: Option<String> = row.get(6)?;
    let finished_at: Option<String> = row.get(7)?;
    let attempts: i64 = row.get(8)?;
    let cancel_requested: bool = row.get(9)?;
    let idempotency_key: Option<String> = row.get(10)?;
    let request_fingerprint: String = row.get(11)?;
    let upload_filename: Option<String> = row.get(12)?;
    let upload_bytes: i64 = row.get(13)?;
    let clip_file: String = row.get(14)?;
    Ok((|| {
        Ok(JobRecord {
            seq,
            id: parse_id(&id)?,
            status: status.parse().map_err(StoreError::Corrupt)?,
            revision,
            progress,
            created_at,
            started_at,
            finished_at,
            attempts,
            cancel_requested,
            idempotency_key,
            request_fingerprint,
            upload_filename,
            upload_bytes,
            clip_file,
            owner: owner.as_deref().map(parse_id).transpose()?,
            clip_info: parse_json(&clip_info)?,
            metadata: parse_json(&metadata)?,
            result: result.as_deref().map(parse_json).transpose()?,
            error: error_code.map(|code| JobError {
                code,
                message: error_message.unwrap_or_default(),
            }),
            warnings: parse_json(&warnings)?,
        })
    })())
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn new_job(key: Option<&str>) -> NewJob {
        NewJob {
            id: Uuid::now_v7(),
            owner: None,
            created_at: super::super::job::timestamp_now(),
            idempotency_key: key.map(str::to_owned),
            request_fingerprint: "f".into(),
            upload_filename: Some("spin.mp4".into()),
            upload_bytes: 1234,
            clip_file: "clip.mp4".into(),
            clip_info: json!({"width": 320}),
            metadata: json!({}),
            warnings: json!([{"code": "clip_too_short", "message": "short"}]),
        }
    }

    #[test]
    fn every_migration_file_is_registered_in_order() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations");
        let mut files: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|name| name.ends_with(".sql"))
            .collect();
        files.sort();
        let registered: Vec<String> = MIGRATIONS
            .iter()
            .map(|m| format!("{}.sql", m.name))
            .collect();
        assert_eq!(files, registered);
        for (index, migration) in MIGRATIONS.iter().enumerate() {
            assert_eq!(migration.version, index as i64 + 1);
            assert!(
                migration
                    .name
                    .starts_with(&format!("{:04}_", migration.version))
            );
        }
    }

    #[test]
    fn reopening_applies_nothing_twice_and_a_newer_schema_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sqlite");
        let store = Store::open(&path).unwrap();
        store.insert(&new_job(None)).unwrap().unwrap();
        drop(store);
        let store = Store::open(&path).unwrap();
        assert_eq!(store.job_ids().unwrap().len(), 1);
        store
            .with_conn(|c| {
                c.execute(
                    "INSERT INTO schema_migrations VALUES (99, '0099_future', 'x')",
                    [],
                )?;
                Ok(())
            })
            .unwrap();
        drop(store);
        assert!(matches!(
            Store::open(&path),
            Err(StoreError::SchemaTooNew { found: 99, .. })
        ));
    }

    #[test]
    fn jobs_stored_before_the_warnings_column_read_as_having_none() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sqlite");
        let conn = Connection::open(&path).unwrap();
        conn.execute_batch(
            "CREATE TABLE schema_migrations (\
                 version INTEGER PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL);\
             INSERT INTO schema_migrations VALUES (1, '0001_jobs', 'x');",
        )
        .unwrap();
        conn.execute_batch(MIGRATIONS[0].sql).unwrap();
        let old_id = Uuid::now_v7();
        conn.execute(
            "INSERT INTO jobs (id, status, created_at, request_fingerprint, upload_bytes, \
             clip_file, clip_info_json, metadata_json) \
             VALUES (?1, 'queued', 't', 'f', 1, 'clip.mp4', '{}', '{}')",
            [old_id.to_string()],
        )
        .unwrap();
        drop(conn);

        let store = Store::open(&path).unwrap();
        assert_eq!(store.get(old_id).unwrap().unwrap().warnings, json!([]));
        let new = new_job(None);
        let stored = store.insert(&new).unwrap().unwrap();
        assert_eq!(stored.warnings, new.warnings);
        assert_eq!(stored.to_json()["warnings"], new.warnings);
    }

    #[test]
    fn a_job_runs_through_its_states_once() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).unwrap();
        let job = store.insert(&new_job(Some("k1"))).unwrap().unwrap();
        assert_eq!(job.status, JobStatus::Queued);
        assert!(store.insert(&new_job(Some("k1"))).unwrap().is_none());

        let running = store.claim(job.id, "t1").unwrap().unwrap();
        assert_eq!((running.status, running.attempts), (JobStatus::Running, 1));
        assert!(running.revision > job.revision);
        assert!(store.claim(job.id, "t1").unwrap().is_none());

        let done = Finish::Succeeded {
            result: json!({"rpm": 5.0}),
            diagnostics: json!({"tracker": "x"}),
        };
        assert!(store.finish(job.id, 1, "t2", &done).unwrap());
        assert!(!store.finish(job.id, 1, "t3", &Finish::Canceled).unwrap());
        let stored = store.get(job.id).unwrap().unwrap();
        assert_eq!(stored.status, JobStatus::Succeeded);
        assert_eq!(stored.finished_at.as_deref(), Some("t2"));
        assert_eq!(stored.result, Some(json!({"rpm": 5.0})));
        assert!(matches!(
            store.cancel(job.id, "t4").unwrap(),
            CancelOutcome::AlreadyFinished(_)
        ));
    }

    #[test]
    fn recovery_requeues_interrupted_jobs_and_honours_cancel_requests() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).unwrap();
        let interrupted = store.insert(&new_job(None)).unwrap().unwrap();
        let doomed = store.insert(&new_job(None)).unwrap().unwrap();
        let waiting = store.insert(&new_job(None)).unwrap().unwrap();
        store.claim(interrupted.id, "t").unwrap().unwrap();
        store.claim(doomed.id, "t").unwrap().unwrap();
        assert!(matches!(
            store.cancel(doomed.id, "t").unwrap(),
            CancelOutcome::Requested(_)
        ));
        let recovery = store.recover("t", 3).unwrap();
        assert_eq!((recovery.requeued, recovery.canceled), (1, 1));
        assert_eq!(recovery.queued, vec![interrupted.id, waiting.id]);
        assert_eq!(
            store.get(doomed.id).unwrap().unwrap().status,
            JobStatus::Canceled
        );
        let again = store.claim(interrupted.id, "t").unwrap().unwrap();
        assert_eq!(again.attempts, 2);
    }

    #[test]
    fn a_job_found_running_after_its_last_allowed_start_fails_with_retries_exhausted() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).unwrap();
        let crashing = store.insert(&new_job(None)).unwrap().unwrap();
        for start in 1..=3 {
            let claimed = store.claim(crashing.id, "t").unwrap().unwrap();
            assert_eq!(claimed.attempts, start);
            // The process dies mid-job; the next start finds it running.
            let recovery = store.recover("t", 3).unwrap();
            let expect_exhausted = usize::from(start == 3);
            assert_eq!(recovery.exhausted, expect_exhausted, "start {start}");
        }
        let job = store.get(crashing.id).unwrap().unwrap();
        assert_eq!(job.status, JobStatus::Failed);
        let error = job.error.unwrap();
        assert_eq!(error.code, "retries_exhausted");
        assert!(
            error.message.contains("started 3 times"),
            "{}",
            error.message
        );
    }

    #[test]
    fn listing_is_newest_first_with_a_cursor_and_a_status_filter() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).unwrap();
        let ids: Vec<Uuid> = (0..5)
            .map(|_| store.insert(&new_job(None)).unwrap().unwrap().id)
            .collect();
        store.cancel(ids[1], "t").unwrap();
        let page = store.list(None, &[], None, 2).unwrap();
        assert_eq!(
            page.iter().map(|j| j.id).collect::<Vec<_>>(),
            vec![ids[4], ids[3]]
        );
        let next = store.list(None, &[], Some(page[1].seq), 10).unwrap();
        assert_eq!(
            next.iter().map(|j| j.id).collect::<Vec<_>>(),
            vec![ids[2], ids[1], ids[0]]
        );
        let canceled = store.list(None, &[JobStatus::Canceled], None, 10).unwrap();
        assert_eq!(canceled.len(), 1);
        assert_eq!(canceled[0].id, ids[1]);
        // A key's listing holds its own jobs only.
        let owner = Uuid::now_v7();
        let owned = store
            .insert(&NewJob {
                owner: Some(owner),
                ..new_job(None)
            })
            .unwrap()
            .unwrap();
        assert_eq!(owned.owner, Some(owner));
        let mine = store.list(Some(owner), &[], None, 10).unwrap();
        assert_eq!(
            mine.iter().map(|j| j.id).collect::<Vec<_>>(),
            vec![owned.id]
        );
        assert!(
            store
                .list(Some(Uuid::now_v7()), &[], None, 10)
                .unwrap()
                .is_empty()
        );
        assert_eq!(store.jobs_in_flight(owner).unwrap(), 1);
    }
}

//! [`JobStore`] on SQLite: one file in the data directory, for the one process that holds the
//! directory's lock. WAL journal, `synchronous=FULL` so a committed job survives power loss,
//! short `BEGIN IMMEDIATE` write transactions, and the versioned SQL files of `migrations/`
//! applied at start-up.

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Duration;

use rusqlite::{Connection, OptionalExtension, Row, TransactionBehavior, named_params, params};
use serde_json::Value;
use uuid::Uuid;

use super::super::job::{JobRecord, JobStatus, timestamp_after, timestamp_now};
use super::{
    Abandoned, CancelOutcome, Finish, FinishColumns, Inserted, JOB_COLUMNS, JobStore, Lease,
    Migration, NewJob, QueueStats, RETRIES_EXHAUSTED, RETRIES_MESSAGE_PREFIX,
    RETRIES_MESSAGE_SUFFIX, RawJob, Recovery, StoreError, StoreFault, parse_id, parse_json,
    require, status_filter,
};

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
    Migration {
        version: 4,
        name: "0004_job_leases",
        sql: include_str!("../../../migrations/0004_job_leases.sql"),
    },
];

pub(super) fn fault(error: &rusqlite::Error) -> StoreFault {
    let rusqlite::Error::SqliteFailure(error, _) = error else {
        return StoreFault::Other;
    };
    match error.code {
        rusqlite::ErrorCode::DatabaseBusy | rusqlite::ErrorCode::DatabaseLocked => StoreFault::Busy,
        rusqlite::ErrorCode::DiskFull => StoreFault::Full,
        _ => StoreFault::Other,
    }
}

/// How long a call waits for another connection's write lock before it fails as busy: short,
/// so an upload hears `database_busy` (503 + Retry-After) quickly; the workers retry their
/// writes themselves.
const BUSY_TIMEOUT: Duration = Duration::from_secs(2);
/// Idle connections kept for reuse; more are opened under load and closed after.
const IDLE_CONNECTIONS: usize = 8;

pub struct SqliteStore {
    path: PathBuf,
    idle: Mutex<Vec<Connection>>,
}

impl SqliteStore {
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
    pub(super) fn with_conn<R>(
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
}

impl JobStore for SqliteStore {
    fn describe(&self) -> String {
        format!("SQLite {}", self.path.display())
    }

    fn insert(&self, job: &NewJob, queue_capacity: usize) -> Result<Inserted, StoreError> {
        self.with_conn(|conn| {
            let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
            let queued: i64 = tx.query_row(
                "SELECT COUNT(*) FROM jobs WHERE status = 'queued'",
                [],
                |r| r.get(0),
            )?;
            if queued as usize >= queue_capacity {
                return Ok(Inserted::QueueFull);
            }
            let inserted = tx.execute(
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
                return Ok(Inserted::KeyTaken);
            }
            let stored = require(get_job(&tx, job.id)?)?;
            tx.commit()?;
            Ok(Inserted::Stored(Box::new(stored)))
        })
    }

    fn get(&self, id: Uuid) -> Result<Option<JobRecord>, StoreError> {
        self.with_conn(|conn| get_job(conn, id))
    }

    fn find_by_idempotency_key(&self, key: &str) -> Result<Option<JobRecord>, StoreError> {
        self.with_conn(|conn| {
            let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE idempotency_key = ?1");
            conn.prepare_cached(&sql)?
                .query_row([key], read_job)
                .optional()?
                .transpose()
        })
    }

    fn list(
        &self,
        owner: Option<Uuid>,
        statuses: &[JobStatus],
        before_seq: Option<i64>,
        limit: usize,
    ) -> Result<Vec<JobRecord>, StoreError> {
        self.with_conn(|conn| {
            let status_filter = status_filter(statuses);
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

    fn claim_next(
        &self,
        worker: &str,
        now: &str,
        lease: Duration,
    ) -> Result<Option<JobRecord>, StoreError> {
        self.with_conn(|conn| {
            let sql = format!(
                "UPDATE jobs SET status = 'running', started_at = ?1, attempts = attempts + 1, \
                 progress = 0, revision = revision + 1, lease_owner = ?2, lease_expires_at = ?3 \
                 WHERE id = (SELECT id FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1) \
                 RETURNING {JOB_COLUMNS}"
            );
            conn.prepare_cached(&sql)?
                .query_row(params![now, worker, timestamp_after(lease)], read_job)
                .optional()?
                .transpose()
        })
    }

    fn renew_lease(&self, id: Uuid, attempt: i64, lease: Duration) -> Result<Lease, StoreError> {
        self.with_conn(|conn| {
            let renewed = conn
                .prepare_cached(
                    "UPDATE jobs SET lease_expires_at = ?3 \
                     WHERE id = ?1 AND attempts = ?2 AND status = 'running' \
                     RETURNING cancel_requested",
                )?
                .query_row(
                    params![id.to_string(), attempt, timestamp_after(lease)],
                    |r| r.get::<_, bool>(0),
                )
                .optional()?;
            Ok(match renewed {
                Some(cancel_requested) => Lease::Held { cancel_requested },
                None => Lease::Lost,
            })
        })
    }

    fn set_progress(&self, id: Uuid, attempt: i64, progress: f64) -> Result<(), StoreError> {
        self.with_conn(|conn| {
            conn.prepare_cached(
                "UPDATE jobs SET progress = ?3, revision = revision + 1 \
                 WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
            )?
            .execute(params![id.to_string(), attempt, progress])?;
            Ok(())
        })
    }

    fn finish(
        &self,
        id: Uuid,
        attempt: i64,
        now: &str,
        finish: &Finish,
    ) -> Result<bool, StoreError> {
        let columns = FinishColumns::of(finish);
        self.with_conn(|conn| {
            let changed = conn
                .prepare_cached(
                    "UPDATE jobs SET status = ?3, finished_at = ?4, result_json = ?5, \
                     diagnostics_json = ?6, error_code = ?7, error_message = ?8, \
                     progress = CASE WHEN ?3 = 'succeeded' THEN 1 ELSE progress END, \
                     lease_owner = NULL, lease_expires_at = NULL, revision = revision + 1 \
                     WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
                )?
                .execute(params![
                    id.to_string(),
                    attempt,
                    columns.status.as_str(),
                    now,
                    columns.result,
                    columns.diagnostics,
                    columns.error.map(|e| &e.code),
                    columns.error.map(|e| &e.message),
                ])?;
            Ok(changed == 1)
        })
    }

    fn requeue(&self, id: Uuid, attempt: i64) -> Result<bool, StoreError> {
        self.with_conn(|conn| {
            let changed = conn.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, lease_owner = NULL, \
                 lease_expires_at = NULL, revision = revision + 1 \
                 WHERE id = ?1 AND attempts = ?2 AND status = 'running'",
                params![id.to_string(), attempt],
            )?;
            Ok(changed == 1)
        })
    }

    fn cancel(&self, id: Uuid, now: &str) -> Result<CancelOutcome, StoreError> {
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

    fn requeue_abandoned(
        &self,
        scope: Abandoned,
        now: &str,
        max_attempts: i64,
    ) -> Result<Recovery, StoreError> {
        // Each start of a job counts; one found abandoned had its process die under it, and a
        // clip that takes the process down every time must not loop forever.
        const ABANDONED: &str =
            "status = 'running' AND (:all OR COALESCE(lease_expires_at < :now, 1))";
        const RELEASE: &str =
            "lease_owner = NULL, lease_expires_at = NULL, revision = revision + 1";
        let all = scope == Abandoned::AllRunning;
        self.with_conn(|conn| {
            let tx = conn.transaction_with_behavior(TransactionBehavior::Immediate)?;
            let canceled = tx.execute(
                &format!(
                    "UPDATE jobs SET status = 'canceled', finished_at = :now, {RELEASE} \
                     WHERE {ABANDONED} AND cancel_requested = 1"
                ),
                named_params! {":now": now, ":all": all},
            )?;
            let exhausted = tx.execute(
                &format!(
                    "UPDATE jobs SET status = 'failed', finished_at = :now, {RELEASE}, \
                     error_code = :code, error_message = :prefix || attempts || :suffix \
                     WHERE {ABANDONED} AND attempts >= :max"
                ),
                named_params! {
                    ":now": now,
                    ":all": all,
                    ":max": max_attempts,
                    ":code": RETRIES_EXHAUSTED,
                    ":prefix": RETRIES_MESSAGE_PREFIX,
                    ":suffix": RETRIES_MESSAGE_SUFFIX,
                },
            )?;
            let requeued = tx.execute(
                &format!(
                    "UPDATE jobs SET status = 'queued', progress = 0, {RELEASE} WHERE {ABANDONED}"
                ),
                named_params! {":now": now, ":all": all},
            )?;
            tx.commit()?;
            Ok(Recovery {
                requeued,
                canceled,
                exhausted,
            })
        })
    }

    fn queue_stats(&self) -> Result<QueueStats, StoreError> {
        self.with_conn(|conn| {
            let (queued, running, oldest_queued_at) = conn
                .prepare_cached(
                    "SELECT COUNT(*) FILTER (WHERE status = 'queued'), \
                     COUNT(*) FILTER (WHERE status = 'running'), \
                     MIN(created_at) FILTER (WHERE status = 'queued') \
                     FROM jobs WHERE status IN ('queued', 'running')",
                )?
                .query_row([], |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, i64>(1)?,
                        r.get::<_, Option<String>>(2)?,
                    ))
                })?;
            Ok(QueueStats {
                queued: queued as usize,
                running: running as usize,
                oldest_queued_at,
            })
        })
    }

    fn job_ids(&self) -> Result<HashSet<Uuid>, StoreError> {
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

    fn diagnostics(&self, id: Uuid) -> Result<Option<(JobStatus, Option<Value>)>, StoreError> {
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

    fn check_writable(&self, now: &str) -> Result<(), StoreError> {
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
                params![migration.version, migration.name, timestamp_now()],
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

/// Maps a row of [`JOB_COLUMNS`]; the outer `Result` is SQLite's, the inner one catches data
/// that SQLite holds but the service cannot read.
fn read_job(row: &Row<'_>) -> rusqlite::Result<Result<JobRecord, StoreError>> {
    let raw = RawJob {
        seq: row.get(0)?,
        id: row.get(1)?,
        status: row.get(2)?,
        revision: row.get(3)?,
        progress: row.get(4)?,
        created_at: row.get(5)?,
        started_at: row.get(6)?,
        finished_at: row.get(7)?,
        attempts: row.get(8)?,
        cancel_requested: row.get(9)?,
        idempotency_key: row.get(10)?,
        request_fingerprint: row.get(11)?,
        upload_filename: row.get(12)?,
        upload_bytes: row.get(13)?,
        clip_file: row.get(14)?,
        clip_info: row.get(15)?,
        metadata: row.get(16)?,
        result: row.get(17)?,
        error_code: row.get(18)?,
        error_message: row.get(19)?,
        warnings: row.get(20)?,
        owner: row.get(21)?,
    };
    Ok(raw.parse())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::store::KeyStore;
    use serde_json::json;

    const LEASE: Duration = Duration::from_secs(30);

    fn stored(store: &SqliteStore, job: NewJob) -> JobRecord {
        match store.insert(&job, 100).unwrap() {
            Inserted::Stored(job) => *job,
            other => panic!("not stored: {other:?}"),
        }
    }

    fn new_job(key: Option<&str>) -> NewJob {
        NewJob {
            id: Uuid::now_v7(),
            owner: None,
            created_at: timestamp_now(),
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
        let store = SqliteStore::open(&path).unwrap();
        stored(&store, new_job(None));
        drop(store);
        let store = SqliteStore::open(&path).unwrap();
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
            SqliteStore::open(&path),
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

        let store = SqliteStore::open(&path).unwrap();
        assert_eq!(store.get(old_id).unwrap().unwrap().warnings, json!([]));
        let new = new_job(None);
        let stored = stored(&store, new.clone());
        assert_eq!(stored.warnings, new.warnings);
        assert_eq!(stored.to_json()["warnings"], new.warnings);
    }

    #[test]
    fn a_job_runs_through_its_states_once() {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        let job = stored(&store, new_job(Some("k1")));
        assert_eq!(job.status, JobStatus::Queued);
        assert!(matches!(
            store.insert(&new_job(Some("k1")), 100).unwrap(),
            Inserted::KeyTaken
        ));

        let running = store.claim_next("w", "t1", LEASE).unwrap().unwrap();
        assert_eq!(running.id, job.id);
        assert_eq!((running.status, running.attempts), (JobStatus::Running, 1));
        assert!(running.revision > job.revision);
        assert!(store.claim_next("w", "t1", LEASE).unwrap().is_none());
        assert_eq!(
            store.renew_lease(job.id, 1, LEASE).unwrap(),
            Lease::Held {
                cancel_requested: false
            }
        );

        let done = Finish::Succeeded {
            result: json!({"rpm": 5.0}),
            diagnostics: json!({"tracker": "x"}),
        };
        assert!(store.finish(job.id, 1, "t2", &done).unwrap());
        assert!(!store.finish(job.id, 1, "t3", &Finish::Canceled).unwrap());
        assert_eq!(store.renew_lease(job.id, 1, LEASE).unwrap(), Lease::Lost);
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
    fn jobs_are_claimed_oldest_first_and_a_full_queue_stores_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        let first = stored(&store, new_job(None));
        let second = stored(&store, new_job(None));
        assert!(matches!(
            store.insert(&new_job(None), 2).unwrap(),
            Inserted::QueueFull
        ));
        let stats = store.queue_stats().unwrap();
        assert_eq!((stats.queued, stats.running), (2, 0));
        assert_eq!(stats.oldest_queued_at, Some(first.created_at.clone()));
        let claimed = store.claim_next("w", "t", LEASE).unwrap().unwrap();
        assert_eq!(claimed.id, first.id);
        assert_eq!(store.queue_stats().unwrap().running, 1);
        // A running job frees its queue slot.
        stored(&store, new_job(None));
        assert!(matches!(
            store.insert(&new_job(None), 2).unwrap(),
            Inserted::QueueFull
        ));
        let next = store.claim_next("w", "t", LEASE).unwrap().unwrap();
        assert_eq!(next.id, second.id);
    }

    #[test]
    fn recovery_requeues_interrupted_jobs_and_honours_cancel_requests() {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        let interrupted = stored(&store, new_job(None));
        let doomed = stored(&store, new_job(None));
        let waiting = stored(&store, new_job(None));
        store.claim_next("w", "t", LEASE).unwrap().unwrap();
        store.claim_next("w", "t", LEASE).unwrap().unwrap();
        assert!(matches!(
            store.cancel(doomed.id, "t").unwrap(),
            CancelOutcome::Requested(_)
        ));
        // Leases still held: nothing has lapsed.
        let lapsed = store
            .requeue_abandoned(Abandoned::LeaseExpired, &timestamp_now(), 3)
            .unwrap();
        assert_eq!(lapsed, Recovery::default());
        let recovery = store
            .requeue_abandoned(Abandoned::AllRunning, "t", 3)
            .unwrap();
        assert_eq!((recovery.requeued, recovery.canceled), (1, 1));
        assert_eq!(
            store.get(doomed.id).unwrap().unwrap().status,
            JobStatus::Canceled
        );
        let again = store.claim_next("w", "t", LEASE).unwrap().unwrap();
        assert_eq!((again.id, again.attempts), (interrupted.id, 2));
        assert_eq!(store.queue_stats().unwrap().queued, 1);
        assert_eq!(store.get(waiting.id).unwrap().unwrap().attempts, 0);
    }

    #[test]
    fn a_lapsed_lease_puts_the_job_back_once_and_its_old_attempt_stores_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        let job = stored(&store, new_job(None));
        store
            .claim_next("w1", "t", Duration::from_millis(1))
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
        let now = timestamp_now();
        let recovery = store
            .requeue_abandoned(Abandoned::LeaseExpired, &now, 3)
            .unwrap();
        assert_eq!(recovery.requeued, 1);
        let again = store
            .requeue_abandoned(Abandoned::LeaseExpired, &now, 3)
            .unwrap();
        assert_eq!(again, Recovery::default());
        assert_eq!(store.renew_lease(job.id, 1, LEASE).unwrap(), Lease::Lost);
        assert!(!store.finish(job.id, 1, "t", &Finish::Canceled).unwrap());
        let rerun = store.claim_next("w2", "t", LEASE).unwrap().unwrap();
        assert_eq!(rerun.attempts, 2);
    }

    #[test]
    fn a_job_found_running_after_its_last_allowed_start_fails_with_retries_exhausted() {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        let crashing = stored(&store, new_job(None));
        for start in 1..=3 {
            let claimed = store.claim_next("w", "t", LEASE).unwrap().unwrap();
            assert_eq!(claimed.attempts, start);
            // The process dies mid-job; the next start finds it running.
            let recovery = store
                .requeue_abandoned(Abandoned::AllRunning, "t", 3)
                .unwrap();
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
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        let ids: Vec<Uuid> = (0..5).map(|_| stored(&store, new_job(None)).id).collect();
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
        let owned = stored(
            &store,
            NewJob {
                owner: Some(owner),
                ..new_job(None)
            },
        );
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

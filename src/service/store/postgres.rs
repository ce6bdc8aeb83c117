//! [`JobStore`] on PostgreSQL, shared by every API and worker process of a deployment.
//!
//! Workers claim with `FOR UPDATE SKIP LOCKED`, so concurrent claims never wait on each other
//! nor take the same job. Leases use the database's clock. The queue's capacity is checked
//! under a transaction-scoped advisory lock, so every API process admits against one count.
//! Migrations (`migrations/postgres/`) run under an advisory lock too: processes starting
//! together apply each once.

use std::collections::HashSet;
use std::sync::Mutex;
use std::time::Duration;

use postgres::error::SqlState;
use postgres::{Client, GenericClient, NoTls, Row};
use serde_json::Value;
use uuid::Uuid;

use super::super::job::{JobRecord, JobStatus, timestamp_now};
use super::keys::{ApiKey, KeyStore, NewKey};
use super::{
    Abandoned, CancelOutcome, Finish, FinishColumns, Inserted, JOB_COLUMNS, JobStore, KEY_COLUMNS,
    Lease, Migration, NewJob, QueueStats, RETRIES_EXHAUSTED, RETRIES_MESSAGE_PREFIX,
    RETRIES_MESSAGE_SUFFIX, RawJob, RawKey, Recovery, StoreError, StoreFault, parse_id, parse_json,
    require, status_filter,
};

/// Every migration of the PostgreSQL schema, oldest first (a unit test checks the folder).
pub const MIGRATIONS: &[Migration] = &[Migration {
    version: 1,
    name: "0001_schema",
    sql: include_str!("../../../migrations/postgres/0001_schema.sql"),
}];

/// Advisory lock keys (any fixed numbers, distinct from each other).
const MIGRATION_LOCK: i64 = 0x5350_494e_0001;
const QUEUE_LOCK: i64 = 0x5350_494e_0002;
/// Idle connections kept for reuse; more are opened under load and closed after.
const IDLE_CONNECTIONS: usize = 8;
/// How long one statement may run before the server cancels it: a stuck database is reported
/// as busy instead of holding a request or a worker.
const STATEMENT_TIMEOUT_MS: u32 = 5_000;

pub(super) fn fault(error: &postgres::Error) -> StoreFault {
    let Some(code) = error.code() else {
        // No SQLSTATE: the connection failed or closed. The database may be back shortly.
        return StoreFault::Busy;
    };
    if *code == SqlState::DISK_FULL {
        StoreFault::Full
    } else if [
        SqlState::T_R_SERIALIZATION_FAILURE,
        SqlState::T_R_DEADLOCK_DETECTED,
        SqlState::LOCK_NOT_AVAILABLE,
        SqlState::QUERY_CANCELED,
        SqlState::TOO_MANY_CONNECTIONS,
        SqlState::CANNOT_CONNECT_NOW,
        SqlState::ADMIN_SHUTDOWN,
    ]
    .contains(code)
    {
        StoreFault::Busy
    } else {
        StoreFault::Other
    }
}

pub struct PostgresStore {
    url: String,
    idle: Mutex<Vec<Client>>,
}

impl PostgresStore {
    /// Connects to the database at `url` (`postgres://user:password@host:port/database`) and
    /// applies pending migrations.
    pub fn open(url: &str) -> Result<Self, StoreError> {
        let store = Self {
            url: url.to_owned(),
            idle: Mutex::new(Vec::new()),
        };
        store.with_client(migrate)?;
        Ok(store)
    }

    fn connect(&self) -> Result<Client, StoreError> {
        let mut client = Client::connect(&self.url, NoTls)?;
        client.batch_execute(&format!(
            "SET statement_timeout = {STATEMENT_TIMEOUT_MS}; SET TIME ZONE 'UTC'"
        ))?;
        Ok(client)
    }

    /// Runs `f` on a pooled connection; a connection that broke is not reused.
    fn with_client<R>(
        &self,
        f: impl FnOnce(&mut Client) -> Result<R, StoreError>,
    ) -> Result<R, StoreError> {
        let pooled = self.idle.lock().expect("connection pool lock").pop();
        let mut client = match pooled {
            Some(client) if !client.is_closed() => client,
            _ => self.connect()?,
        };
        let result = f(&mut client);
        if !client.is_closed() {
            let mut idle = self.idle.lock().expect("connection pool lock");
            if idle.len() < IDLE_CONNECTIONS {
                idle.push(client);
            }
        }
        result
    }
}

impl Drop for PostgresStore {
    /// Each blocking client owns a small runtime, which may not be dropped on an async
    /// thread (where a service usually ends): the idle clients close on a thread of their own.
    fn drop(&mut self) {
        let idle = std::mem::take(&mut *self.idle.lock().expect("connection pool lock"));
        if !idle.is_empty() {
            let _ = std::thread::spawn(move || drop(idle)).join();
        }
    }
}

/// The URL without its password, for logs.
fn redacted(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(scheme), Some(at)) if at > scheme => {
            let credentials = &url[scheme + 3..at];
            let user = credentials.split(':').next().unwrap_or("");
            format!("{}{user}@{}", &url[..scheme + 3], &url[at + 1..])
        }
        _ => url.to_owned(),
    }
}

impl JobStore for PostgresStore {
    fn describe(&self) -> String {
        format!("PostgreSQL {}", redacted(&self.url))
    }

    fn insert(&self, job: &NewJob, queue_capacity: usize) -> Result<Inserted, StoreError> {
        self.with_client(|client| {
            let mut tx = client.transaction()?;
            tx.execute("SELECT pg_advisory_xact_lock($1)", &[&QUEUE_LOCK])?;
            let queued: i64 = tx
                .query_one("SELECT COUNT(*) FROM jobs WHERE status = 'queued'", &[])?
                .try_get(0)?;
            if queued as usize >= queue_capacity {
                return Ok(Inserted::QueueFull);
            }
            let sql = format!(
                "INSERT INTO jobs (id, status, created_at, idempotency_key, request_fingerprint, \
                 upload_filename, upload_bytes, clip_file, clip_info_json, metadata_json, \
                 warnings_json, owner_key_id) \
                 VALUES ($1, 'queued', $2, $3, $4, $5, $6, $7, $8, $9, $10, $11) \
                 ON CONFLICT (idempotency_key) DO NOTHING RETURNING {JOB_COLUMNS}"
            );
            let row = tx.query_opt(
                &sql,
                &[
                    &job.id.to_string(),
                    &job.created_at,
                    &job.idempotency_key,
                    &job.request_fingerprint,
                    &job.upload_filename,
                    &(job.upload_bytes as i64),
                    &job.clip_file,
                    &job.clip_info.to_string(),
                    &job.metadata.to_string(),
                    &job.warnings.to_string(),
                    &job.owner.map(|owner| owner.to_string()),
                ],
            )?;
            let Some(row) = row else {
                return Ok(Inserted::KeyTaken);
            };
            let stored = read_job(&row)?;
            tx.commit()?;
            Ok(Inserted::Stored(Box::new(stored)))
        })
    }

    fn get(&self, id: Uuid) -> Result<Option<JobRecord>, StoreError> {
        self.with_client(|client| get_job(client, id))
    }

    fn find_by_idempotency_key(&self, key: &str) -> Result<Option<JobRecord>, StoreError> {
        self.with_client(|client| {
            let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE idempotency_key = $1");
            client
                .query_opt(&sql, &[&key])?
                .as_ref()
                .map(read_job)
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
        self.with_client(|client| {
            let status_filter = status_filter(statuses);
            let sql = format!(
                "SELECT {JOB_COLUMNS} FROM jobs WHERE seq < $1 {status_filter} \
                 AND ($3::text IS NULL OR owner_key_id = $3) ORDER BY seq DESC LIMIT $2"
            );
            let rows = client.query(
                &sql,
                &[
                    &before_seq.unwrap_or(i64::MAX),
                    &(limit as i64),
                    &owner.map(|o| o.to_string()),
                ],
            )?;
            rows.iter().map(read_job).collect()
        })
    }

    fn claim_next(
        &self,
        worker: &str,
        now: &str,
        lease: Duration,
    ) -> Result<Option<JobRecord>, StoreError> {
        self.with_client(|client| {
            let sql = format!(
                "UPDATE jobs SET status = 'running', started_at = $1, attempts = attempts + 1, \
                 progress = 0, revision = revision + 1, lease_owner = $2, \
                 lease_expires_at = now() + make_interval(secs => $3) \
                 WHERE id = (SELECT id FROM jobs WHERE status = 'queued' ORDER BY seq \
                             LIMIT 1 FOR UPDATE SKIP LOCKED) \
                 RETURNING {JOB_COLUMNS}"
            );
            client
                .query_opt(&sql, &[&now, &worker, &lease.as_secs_f64()])?
                .as_ref()
                .map(read_job)
                .transpose()
        })
    }

    fn renew_lease(&self, id: Uuid, attempt: i64, lease: Duration) -> Result<Lease, StoreError> {
        self.with_client(|client| {
            let row = client.query_opt(
                "UPDATE jobs SET lease_expires_at = now() + make_interval(secs => $3) \
                 WHERE id = $1 AND attempts = $2 AND status = 'running' \
                 RETURNING cancel_requested",
                &[&id.to_string(), &attempt, &lease.as_secs_f64()],
            )?;
            Ok(match row {
                Some(row) => Lease::Held {
                    cancel_requested: row.try_get(0)?,
                },
                None => Lease::Lost,
            })
        })
    }

    fn set_progress(&self, id: Uuid, attempt: i64, progress: f64) -> Result<(), StoreError> {
        self.with_client(|client| {
            client.execute(
                "UPDATE jobs SET progress = $3, revision = revision + 1 \
                 WHERE id = $1 AND attempts = $2 AND status = 'running'",
                &[&id.to_string(), &attempt, &progress],
            )?;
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
        self.with_client(|client| {
            let changed = client.execute(
                "UPDATE jobs SET status = $3, finished_at = $4, result_json = $5, \
                 diagnostics_json = $6, error_code = $7, error_message = $8, \
                 progress = CASE WHEN $3 = 'succeeded' THEN 1 ELSE progress END, \
                 lease_owner = NULL, lease_expires_at = NULL, revision = revision + 1 \
                 WHERE id = $1 AND attempts = $2 AND status = 'running'",
                &[
                    &id.to_string(),
                    &attempt,
                    &columns.status.as_str(),
                    &now,
                    &columns.result,
                    &columns.diagnostics,
                    &columns.error.map(|e| e.code.as_str()),
                    &columns.error.map(|e| e.message.as_str()),
                ],
            )?;
            Ok(changed == 1)
        })
    }

    fn requeue(&self, id: Uuid, attempt: i64) -> Result<bool, StoreError> {
        self.with_client(|client| {
            let changed = client.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, lease_owner = NULL, \
                 lease_expires_at = NULL, revision = revision + 1 \
                 WHERE id = $1 AND attempts = $2 AND status = 'running'",
                &[&id.to_string(), &attempt],
            )?;
            Ok(changed == 1)
        })
    }

    fn cancel(&self, id: Uuid, now: &str) -> Result<CancelOutcome, StoreError> {
        self.with_client(|client| {
            let mut tx = client.transaction()?;
            let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1 FOR UPDATE");
            let Some(row) = tx.query_opt(&sql, &[&id.to_string()])? else {
                return Ok(CancelOutcome::NotFound);
            };
            let job = read_job(&row)?;
            let outcome = match job.status {
                JobStatus::Queued => {
                    tx.execute(
                        "UPDATE jobs SET status = 'canceled', cancel_requested = TRUE, \
                         finished_at = $2, revision = revision + 1 WHERE id = $1",
                        &[&id.to_string(), &now],
                    )?;
                    CancelOutcome::Canceled(require(get_job(&mut tx, id)?)?)
                }
                JobStatus::Running => {
                    if !job.cancel_requested {
                        tx.execute(
                            "UPDATE jobs SET cancel_requested = TRUE, revision = revision + 1 \
                             WHERE id = $1",
                            &[&id.to_string()],
                        )?;
                    }
                    CancelOutcome::Requested(require(get_job(&mut tx, id)?)?)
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
        // Row locks make each UPDATE take a job once even when several processes run this at
        // the same moment: the second re-checks the row after the first committed.
        const ABANDONED: &str =
            "status = 'running' AND ($1 OR COALESCE(lease_expires_at < now(), TRUE))";
        const RELEASE: &str =
            "lease_owner = NULL, lease_expires_at = NULL, revision = revision + 1";
        let all = scope == Abandoned::AllRunning;
        self.with_client(|client| {
            let mut tx = client.transaction()?;
            let canceled = tx.execute(
                &format!(
                    "UPDATE jobs SET status = 'canceled', finished_at = $2, {RELEASE} \
                     WHERE {ABANDONED} AND cancel_requested"
                ),
                &[&all, &now],
            )?;
            let exhausted = tx.execute(
                &format!(
                    "UPDATE jobs SET status = 'failed', finished_at = $2, {RELEASE}, \
                     error_code = $4, error_message = $5::text || attempts::text || $6::text \
                     WHERE {ABANDONED} AND attempts >= $3"
                ),
                &[
                    &all,
                    &now,
                    &max_attempts,
                    &RETRIES_EXHAUSTED,
                    &RETRIES_MESSAGE_PREFIX,
                    &RETRIES_MESSAGE_SUFFIX,
                ],
            )?;
            let requeued = tx.execute(
                &format!(
                    "UPDATE jobs SET status = 'queued', progress = 0, {RELEASE} WHERE {ABANDONED}"
                ),
                &[&all],
            )?;
            tx.commit()?;
            Ok(Recovery {
                requeued: requeued as usize,
                canceled: canceled as usize,
                exhausted: exhausted as usize,
            })
        })
    }

    fn queue_stats(&self) -> Result<QueueStats, StoreError> {
        self.with_client(|client| {
            let row = client.query_one(
                "SELECT COUNT(*) FILTER (WHERE status = 'queued'), \
                 COUNT(*) FILTER (WHERE status = 'running'), \
                 MIN(created_at) FILTER (WHERE status = 'queued') \
                 FROM jobs WHERE status IN ('queued', 'running')",
                &[],
            )?;
            Ok(QueueStats {
                queued: row.try_get::<_, i64>(0)? as usize,
                running: row.try_get::<_, i64>(1)? as usize,
                oldest_queued_at: row.try_get(2)?,
            })
        })
    }

    fn job_ids(&self) -> Result<HashSet<Uuid>, StoreError> {
        self.with_client(|client| {
            let rows = client.query("SELECT id FROM jobs", &[])?;
            rows.iter()
                .map(|row| parse_id(&row.try_get::<_, String>(0)?))
                .collect()
        })
    }

    fn diagnostics(&self, id: Uuid) -> Result<Option<(JobStatus, Option<Value>)>, StoreError> {
        self.with_client(|client| {
            let Some(row) = client.query_opt(
                "SELECT status, diagnostics_json FROM jobs WHERE id = $1",
                &[&id.to_string()],
            )?
            else {
                return Ok(None);
            };
            let status: String = row.try_get(0)?;
            let diagnostics: Option<String> = row.try_get(1)?;
            let status = status.parse().map_err(StoreError::Corrupt)?;
            let diagnostics = diagnostics.as_deref().map(parse_json).transpose()?;
            Ok(Some((status, diagnostics)))
        })
    }

    fn check_writable(&self, now: &str) -> Result<(), StoreError> {
        self.with_client(|client| {
            client.execute(
                "INSERT INTO readiness_probe (id, checked_at) VALUES (1, $1) \
                 ON CONFLICT (id) DO UPDATE SET checked_at = excluded.checked_at",
                &[&now],
            )?;
            Ok(())
        })
    }
}

impl KeyStore for PostgresStore {
    fn create_key(&self, key: &NewKey) -> Result<Option<ApiKey>, StoreError> {
        self.with_client(|client| {
            let sql = format!(
                "INSERT INTO api_keys (id, name, token_sha256, admin, uploads_per_minute, \
                 max_jobs_in_flight, created_at) VALUES ($1, $2, $3, $4, $5, $6, $7) \
                 ON CONFLICT (name) DO NOTHING RETURNING {KEY_COLUMNS}"
            );
            let row = client.query_opt(
                &sql,
                &[
                    &Uuid::now_v7().to_string(),
                    &key.name,
                    &key.token_sha256,
                    &key.admin,
                    &(key.limits.uploads_per_minute as i32),
                    &(key.limits.max_jobs_in_flight as i32),
                    &key.created_at,
                ],
            )?;
            row.as_ref().map(read_key).transpose()
        })
    }

    fn list_keys(&self) -> Result<Vec<ApiKey>, StoreError> {
        self.with_client(|client| {
            let sql = format!("SELECT {KEY_COLUMNS} FROM api_keys ORDER BY created_at, id");
            client.query(&sql, &[])?.iter().map(read_key).collect()
        })
    }

    fn revoke_key(&self, id_or_name: &str, now: &str) -> Result<Option<ApiKey>, StoreError> {
        self.with_client(|client| {
            let sql = format!(
                "UPDATE api_keys SET revoked_at = $2 \
                 WHERE (id = $1 OR name = $1) AND revoked_at IS NULL RETURNING {KEY_COLUMNS}"
            );
            client
                .query_opt(&sql, &[&id_or_name, &now])?
                .as_ref()
                .map(read_key)
                .transpose()
        })
    }

    fn active_key(&self, token_sha256: &str) -> Result<Option<ApiKey>, StoreError> {
        self.with_client(|client| {
            let sql = format!(
                "SELECT {KEY_COLUMNS} FROM api_keys WHERE token_sha256 = $1 AND revoked_at IS NULL"
            );
            client
                .query_opt(&sql, &[&token_sha256])?
                .as_ref()
                .map(read_key)
                .transpose()
        })
    }

    fn active_key_count(&self) -> Result<usize, StoreError> {
        self.with_client(|client| {
            let row = client.query_one(
                "SELECT COUNT(*) FROM api_keys WHERE revoked_at IS NULL",
                &[],
            )?;
            Ok(row.try_get::<_, i64>(0)? as usize)
        })
    }

    fn jobs_in_flight(&self, owner: Uuid) -> Result<usize, StoreError> {
        self.with_client(|client| {
            let row = client.query_one(
                "SELECT COUNT(*) FROM jobs WHERE owner_key_id = $1 \
                 AND status IN ('queued', 'running')",
                &[&owner.to_string()],
            )?;
            Ok(row.try_get::<_, i64>(0)? as usize)
        })
    }
}

fn migrate(client: &mut Client) -> Result<(), StoreError> {
    let mut tx = client.transaction()?;
    tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])?;
    tx.batch_execute(
        "CREATE TABLE IF NOT EXISTS schema_migrations (\
             version BIGINT PRIMARY KEY, name TEXT NOT NULL, applied_at TEXT NOT NULL)",
    )?;
    let known = MIGRATIONS.last().map_or(0, |m| m.version);
    let found: i64 = tx
        .query_one(
            "SELECT COALESCE(MAX(version), 0)::bigint FROM schema_migrations",
            &[],
        )?
        .try_get(0)?;
    if found > known {
        return Err(StoreError::SchemaTooNew { found, known });
    }
    for migration in MIGRATIONS.iter().filter(|m| m.version > found) {
        tx.batch_execute(migration.sql)?;
        tx.execute(
            "INSERT INTO schema_migrations (version, name, applied_at) VALUES ($1, $2, $3)",
            &[&migration.version, &migration.name, &timestamp_now()],
        )?;
        tracing::info!(
            version = migration.version,
            name = migration.name,
            "applied migration"
        );
    }
    tx.commit()?;
    Ok(())
}

fn get_job(client: &mut impl GenericClient, id: Uuid) -> Result<Option<JobRecord>, StoreError> {
    let sql = format!("SELECT {JOB_COLUMNS} FROM jobs WHERE id = $1");
    client
        .query_opt(&sql, &[&id.to_string()])?
        .as_ref()
        .map(read_job)
        .transpose()
}

fn read_job(row: &Row) -> Result<JobRecord, StoreError> {
    let raw = RawJob {
        seq: row.try_get(0)?,
        id: row.try_get(1)?,
        status: row.try_get(2)?,
        revision: row.try_get(3)?,
        progress: row.try_get(4)?,
        created_at: row.try_get(5)?,
        started_at: row.try_get(6)?,
        finished_at: row.try_get(7)?,
        attempts: row.try_get(8)?,
        cancel_requested: row.try_get(9)?,
        idempotency_key: row.try_get(10)?,
        request_fingerprint: row.try_get(11)?,
        upload_filename: row.try_get(12)?,
        upload_bytes: row.try_get(13)?,
        clip_file: row.try_get(14)?,
        clip_info: row.try_get(15)?,
        metadata: row.try_get(16)?,
        result: row.try_get(17)?,
        error_code: row.try_get(18)?,
        error_message: row.try_get(19)?,
        warnings: row.try_get(20)?,
        owner: row.try_get(21)?,
    };
    raw.parse()
}

fn read_key(row: &Row) -> Result<ApiKey, StoreError> {
    let count = |index: usize| -> Result<u32, StoreError> {
        let value: i32 = row.try_get(index)?;
        u32::try_from(value).map_err(|_| StoreError::Corrupt(format!("key limit {value}")))
    };
    RawKey {
        id: row.try_get(0)?,
        name: row.try_get(1)?,
        admin: row.try_get(2)?,
        uploads_per_minute: count(3)?,
        max_jobs_in_flight: count(4)?,
        created_at: row.try_get(5)?,
        revoked_at: row.try_get(6)?,
    }
    .parse()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_postgres_migration_file_is_registered_in_order() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations/postgres");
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
        }
    }

    #[test]
    fn a_logged_url_keeps_the_user_and_drops_the_password() {
        assert_eq!(
            redacted("postgres://app:s3cret@db.internal:5432/spinrate"),
            "postgres://app@db.internal:5432/spinrate"
        );
        assert_eq!(
            redacted("postgres://app@db:5432/spinrate"),
            "postgres://app@db:5432/spinrate"
        );
        assert_eq!(redacted("host=db user=app"), "host=db user=app");
    }
}

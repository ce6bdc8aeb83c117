-- The shared job store (PostgreSQL): the same tables and columns as the SQLite migrations
-- 0001–0004 reach, in one step, with PostgreSQL's own types where they matter (identity,
-- booleans, the lease's time taken from the database's clock, so processes on machines with
-- skewed clocks agree on it). Timestamps shown to clients stay RFC 3339 text, as in SQLite.
CREATE TABLE jobs (
    seq                 BIGINT  GENERATED ALWAYS AS IDENTITY PRIMARY KEY,  -- creation order
    id                  TEXT    NOT NULL UNIQUE,                           -- UUIDv7
    status              TEXT    NOT NULL
                        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'canceled')),
    revision            BIGINT  NOT NULL DEFAULT 1,
    progress            DOUBLE PRECISION NOT NULL DEFAULT 0,
    created_at          TEXT    NOT NULL,
    started_at          TEXT,
    finished_at         TEXT,
    attempts            BIGINT  NOT NULL DEFAULT 0,
    cancel_requested    BOOLEAN NOT NULL DEFAULT FALSE,
    idempotency_key     TEXT    UNIQUE,
    request_fingerprint TEXT    NOT NULL,
    upload_filename     TEXT,
    upload_bytes        BIGINT  NOT NULL,
    clip_file           TEXT    NOT NULL,      -- object name under the job's blob prefix
    clip_info_json      TEXT    NOT NULL,
    metadata_json       TEXT    NOT NULL,
    result_json         TEXT,
    diagnostics_json    TEXT,
    error_code          TEXT,
    error_message       TEXT,
    warnings_json       TEXT    NOT NULL DEFAULT '[]',
    owner_key_id        TEXT,
    lease_owner         TEXT,                  -- the worker measuring it
    lease_expires_at    TIMESTAMPTZ,           -- renewed while it measures
    CHECK ((status IN ('succeeded', 'failed', 'canceled')) = (finished_at IS NOT NULL))
);

CREATE INDEX jobs_by_status ON jobs (status, seq);
CREATE INDEX jobs_by_owner ON jobs (owner_key_id, seq);
CREATE INDEX jobs_by_lease ON jobs (status, lease_expires_at);

CREATE TABLE readiness_probe (
    id         INTEGER PRIMARY KEY CHECK (id = 1),
    checked_at TEXT NOT NULL
);

CREATE TABLE api_keys (
    id                 TEXT    PRIMARY KEY,
    name               TEXT    NOT NULL UNIQUE,
    token_sha256       TEXT    NOT NULL UNIQUE,
    admin              BOOLEAN NOT NULL DEFAULT FALSE,
    uploads_per_minute INTEGER NOT NULL CHECK (uploads_per_minute > 0),
    max_jobs_in_flight INTEGER NOT NULL CHECK (max_jobs_in_flight > 0),
    created_at         TEXT    NOT NULL,
    revoked_at         TEXT
);

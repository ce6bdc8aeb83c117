-- Jobs: one row per accepted upload. The clip lives in jobs/{id}/ under the data directory.
-- Every UPDATE bumps `revision`, which is the job's ETag.
CREATE TABLE jobs (
    seq                 INTEGER PRIMARY KEY AUTOINCREMENT,  -- creation order; list cursor
    id                  TEXT    NOT NULL UNIQUE,            -- UUIDv7
    status              TEXT    NOT NULL
                        CHECK (status IN ('queued', 'running', 'succeeded', 'failed', 'canceled')),
    revision            INTEGER NOT NULL DEFAULT 1,
    progress            REAL    NOT NULL DEFAULT 0,
    created_at          TEXT    NOT NULL,                   -- RFC 3339 UTC, milliseconds
    started_at          TEXT,
    finished_at         TEXT,
    attempts            INTEGER NOT NULL DEFAULT 0,         -- times a worker claimed the job
    cancel_requested    INTEGER NOT NULL DEFAULT 0 CHECK (cancel_requested IN (0, 1)),
    idempotency_key     TEXT    UNIQUE,
    request_fingerprint TEXT    NOT NULL,                   -- hash of clip + metadata bytes
    upload_filename     TEXT,
    upload_bytes        INTEGER NOT NULL,
    clip_file           TEXT    NOT NULL,                   -- file name inside jobs/{id}/
    clip_info_json      TEXT    NOT NULL,                   -- the probe's ClipInfo
    metadata_json       TEXT    NOT NULL,                   -- normalised upload metadata
    result_json         TEXT,                               -- the measurement without diagnostics
    diagnostics_json    TEXT,
    error_code          TEXT,
    error_message       TEXT,
    CHECK ((status IN ('succeeded', 'failed', 'canceled')) = (finished_at IS NOT NULL))
);

CREATE INDEX jobs_by_status ON jobs (status, seq);

-- /readyz proves the database is writable by updating this single row.
CREATE TABLE readiness_probe (
    id         INTEGER PRIMARY KEY CHECK (id = 1),
    checked_at TEXT NOT NULL
);

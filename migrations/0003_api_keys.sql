-- API keys: who may call /v1. The token itself is shown once, when the key is created; only its
-- SHA-256 is kept. A revoked key stays listed (revoked_at set) so its jobs keep their owner.
CREATE TABLE api_keys (
    id                 TEXT    PRIMARY KEY,                 -- UUIDv7
    name               TEXT    NOT NULL UNIQUE,
    token_sha256       TEXT    NOT NULL UNIQUE,             -- hex
    admin              INTEGER NOT NULL DEFAULT 0 CHECK (admin IN (0, 1)),
    uploads_per_minute INTEGER NOT NULL CHECK (uploads_per_minute > 0),
    max_jobs_in_flight INTEGER NOT NULL CHECK (max_jobs_in_flight > 0),
    created_at         TEXT    NOT NULL,
    revoked_at         TEXT
);

-- The key that uploaded each job (NULL for jobs from before keys, or from a server run with
-- --no-auth): a key sees only its own jobs, an admin key every job.
ALTER TABLE jobs ADD COLUMN owner_key_id TEXT;
CREATE INDEX jobs_by_owner ON jobs (owner_key_id, seq);

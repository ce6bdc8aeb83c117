-- The worker holding a running job, and until when: a worker renews its lease while it
-- measures; a running job whose lease ran out (its worker died) goes back to the queue.
ALTER TABLE jobs ADD COLUMN lease_owner TEXT;
ALTER TABLE jobs ADD COLUMN lease_expires_at TEXT;                -- RFC 3339 UTC, milliseconds
CREATE INDEX jobs_by_lease ON jobs (status, lease_expires_at);

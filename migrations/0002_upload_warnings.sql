-- Capture warnings judged when a job is accepted (spinrate::guidance::assess_upload): a JSON
-- array of {code, message}. Jobs accepted before this migration were never judged and read as
-- having none.
ALTER TABLE jobs ADD COLUMN warnings_json TEXT NOT NULL DEFAULT '[]';

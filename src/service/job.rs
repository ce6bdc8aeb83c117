//! A job as stored and as shown over the API.

use std::fmt;
use std::str::FromStr;

use serde_json::{Value, json};
use uuid::Uuid;

/// Where a job is in its life. `queued → running → succeeded | failed | canceled`;
/// `running → queued` only when the service stops mid-job.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum JobStatus {
    Queued,
    Running,
    Succeeded,
    Failed,
    Canceled,
}

impl JobStatus {
    pub const ALL: [Self; 5] = [
        Self::Queued,
        Self::Running,
        Self::Succeeded,
        Self::Failed,
        Self::Canceled,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::Queued => "queued",
            Self::Running => "running",
            Self::Succeeded => "succeeded",
            Self::Failed => "failed",
            Self::Canceled => "canceled",
        }
    }
}

impl fmt::Display for JobStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for JobStatus {
    type Err = String;
    fn from_str(text: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|s| s.as_str() == text)
            .ok_or_else(|| {
                format!("unknown status {text:?}: expected queued, running, succeeded, failed or canceled")
            })
    }
}

/// A stable machine-readable error with a human message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct JobError {
    pub code: String,
    pub message: String,
}

/// One row of the `jobs` table (without the diagnostics, which only their route reads).
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    pub seq: i64,
    pub id: Uuid,
    pub status: JobStatus,
    pub revision: i64,
    pub progress: f64,
    pub created_at: String,
    pub started_at: Option<String>,
    pub finished_at: Option<String>,
    pub attempts: i64,
    pub cancel_requested: bool,
    /// The API key that uploaded it; `None` for jobs uploaded to a server run open.
    pub owner: Option<Uuid>,
    pub idempotency_key: Option<String>,
    pub request_fingerprint: String,
    pub upload_filename: Option<String>,
    pub upload_bytes: i64,
    pub clip_file: String,
    pub clip_info: Value,
    pub metadata: Value,
    pub result: Option<Value>,
    pub error: Option<JobError>,
    /// Capture warnings judged at upload: a JSON array of `{code, message}`.
    pub warnings: Value,
}

impl JobRecord {
    /// The ETag of the job's representation: it changes with every stored change.
    pub fn etag(&self) -> String {
        format!("\"{}-{}\"", self.id.simple(), self.revision)
    }

    pub fn location(&self) -> String {
        format!("/v1/jobs/{}", self.id)
    }

    /// The API representation (see `Job` in openapi.yaml).
    pub fn to_json(&self) -> Value {
        let location = self.location();
        json!({
            "id": self.id,
            "status": self.status.as_str(),
            "progress": self.progress,
            "created_at": self.created_at,
            "started_at": self.started_at,
            "finished_at": self.finished_at,
            "attempts": self.attempts,
            "cancel_requested": self.cancel_requested,
            "metadata": self.metadata,
            "input": {
                "filename": self.upload_filename,
                "size_bytes": self.upload_bytes,
                "clip": self.clip_info,
            },
            "warnings": self.warnings,
            "result": self.result,
            "error": self.error.as_ref().map(|e| json!({"code": e.code, "message": e.message})),
            "links": {
                "self": location,
                "cancel": format!("{location}/cancel"),
                "diagnostics": format!("{location}/diagnostics"),
                "overlay": format!("{location}/overlay.png"),
                "plot": format!("{location}/plot.png"),
            },
        })
    }
}

/// Now as stored and shown: RFC 3339 UTC with milliseconds, e.g. `2025-01-31T12:00:00.250Z`
/// (fixed width, so text order is time order).
pub fn timestamp_now() -> String {
    timestamp_after(std::time::Duration::ZERO)
}

/// `delay` from now, in the format of [`timestamp_now`].
pub fn timestamp_after(delay: std::time::Duration) -> String {
    let format = time::macros::format_description!(
        "[year]-[month]-[day]T[hour]:[minute]:[second].[subsecond digits:3]Z"
    );
    (time::OffsetDateTime::now_utc() + delay)
        .format(&format)
        .expect("a UTC time formats")
}

/// How long ago a time in the format of [`timestamp_now`] was; `None` for text that is not one.
pub fn age_of(timestamp: &str) -> Option<std::time::Duration> {
    let then =
        time::OffsetDateTime::parse(timestamp, &time::format_description::well_known::Rfc3339)
            .ok()?;
    let age = time::OffsetDateTime::now_utc() - then;
    Some(age.try_into().unwrap_or_default())
}

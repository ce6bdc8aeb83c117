//! The HTTP boundary's one error enum: each variant maps to a status and a stable code, sent as
//! `{"error": {"code", "message", "field"?}}`.

use std::time::Duration;

use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde_json::json;

use super::job::JobStatus;
use super::metadata::MetadataError;
use super::store::{StoreError, StoreFault};
use crate::engine::EngineError;
use crate::guidance::Infeasible;

#[derive(Debug)]
pub enum ApiError {
    JobNotFound,
    RouteNotFound,
    MethodNotAllowed,
    InvalidQuery {
        param: String,
        message: String,
    },
    InvalidIdempotencyKey(String),
    /// The key was used before with a different clip or metadata.
    IdempotencyKeyReused,
    BadMultipart(String),
    MissingVideo,
    UnexpectedPart(String),
    DuplicatePart(String),
    UploadTooLarge {
        limit: u64,
    },
    MetadataTooLarge {
        limit: usize,
    },
    MetadataNotJson(String),
    InvalidMetadata {
        field: String,
        message: String,
    },
    /// The probe refused the clip.
    BadClip(EngineError),
    /// Measuring the clip would need more memory than a job may use (bytes).
    ClipTooDemanding {
        width: u32,
        height: u32,
        estimate: u64,
        budget: u64,
    },
    QueueFull {
        retry_after: Duration,
    },
    ShuttingDown,
    MissingApiKey,
    InvalidApiKey,
    AdminRequired,
    /// A state-changing request from another site's page.
    CrossOriginRefused,
    /// The key made as many uploads in the last minute as it may.
    UploadRateExceeded {
        retry_after: Duration,
    },
    /// The key has as many jobs queued or running as it may.
    TooManyJobsInFlight {
        limit: u32,
        retry_after: Duration,
    },
    /// The database is locked by another writer for longer than a request waits.
    DatabaseBusy,
    /// The data directory's disk is full.
    StorageFull,
    /// Every upload slot is taken by uploads being received.
    TooManyUploads,
    /// The client paused sending the body for longer than allowed.
    BodyTimeout(Duration),
    /// The whole request took longer than allowed.
    RequestTimeout(Duration),
    /// `POST /v1/capture-profile` without a JSON content type.
    NotJsonContent,
    BodyTooLarge(String),
    UnreadableBody(String),
    MalformedJson(String),
    /// A capture request's value that does not fit (the field when one is at fault).
    InvalidField {
        field: Option<String>,
        message: String,
    },
    /// The camera cannot meet the capture request, for these reasons.
    CaptureInfeasible(Infeasible),
    JobAlreadyFinished(JobStatus),
    JobNotFinished(JobStatus),
    NoDiagnostics(JobStatus),
    /// A succeeded job whose diagnostic picture (the file name) could not be drawn.
    PictureUnavailable(&'static str),
    /// Details go to the log, not to the client.
    Internal(String),
}

impl ApiError {
    pub fn status(&self) -> StatusCode {
        match self {
            Self::JobNotFound
            | Self::RouteNotFound
            | Self::NoDiagnostics(_)
            | Self::PictureUnavailable(_) => StatusCode::NOT_FOUND,
            Self::MethodNotAllowed => StatusCode::METHOD_NOT_ALLOWED,
            Self::MissingApiKey | Self::InvalidApiKey => StatusCode::UNAUTHORIZED,
            Self::AdminRequired | Self::CrossOriginRefused => StatusCode::FORBIDDEN,
            Self::UploadRateExceeded { .. } | Self::TooManyJobsInFlight { .. } => {
                StatusCode::TOO_MANY_REQUESTS
            }
            Self::InvalidQuery { .. }
            | Self::InvalidIdempotencyKey(_)
            | Self::BadMultipart(_)
            | Self::MissingVideo
            | Self::UnexpectedPart(_)
            | Self::DuplicatePart(_) => StatusCode::BAD_REQUEST,
            Self::UploadTooLarge { .. } | Self::MetadataTooLarge { .. } => {
                StatusCode::PAYLOAD_TOO_LARGE
            }
            Self::IdempotencyKeyReused
            | Self::MetadataNotJson(_)
            | Self::InvalidMetadata { .. }
            | Self::ClipTooDemanding { .. } => StatusCode::UNPROCESSABLE_ENTITY,
            Self::BadClip(error) => match error {
                EngineError::NotAVideo(_)
                | EngineError::NoVideoStream
                | EngineError::UnsupportedCodec(_) => StatusCode::UNSUPPORTED_MEDIA_TYPE,
                other if other.is_bad_input() => StatusCode::UNPROCESSABLE_ENTITY,
                _ => StatusCode::INTERNAL_SERVER_ERROR,
            },
            Self::QueueFull { .. }
            | Self::ShuttingDown
            | Self::TooManyUploads
            | Self::DatabaseBusy
            | Self::StorageFull => StatusCode::SERVICE_UNAVAILABLE,
            Self::BodyTimeout(_) | Self::RequestTimeout(_) => StatusCode::REQUEST_TIMEOUT,
            Self::NotJsonContent => StatusCode::UNSUPPORTED_MEDIA_TYPE,
            Self::BodyTooLarge(_) => StatusCode::PAYLOAD_TOO_LARGE,
            Self::UnreadableBody(_) | Self::MalformedJson(_) => StatusCode::BAD_REQUEST,
            Self::InvalidField { .. } | Self::CaptureInfeasible(_) => {
                StatusCode::UNPROCESSABLE_ENTITY
            }
            Self::JobAlreadyFinished(_) | Self::JobNotFinished(_) => StatusCode::CONFLICT,
            Self::Internal(_) => StatusCode::INTERNAL_SERVER_ERROR,
        }
    }

    /// The stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            Self::JobNotFound => "job_not_found",
            Self::RouteNotFound => "route_not_found",
            Self::MethodNotAllowed => "method_not_allowed",
            Self::MissingApiKey => "missing_api_key",
            Self::InvalidApiKey => "invalid_api_key",
            Self::AdminRequired => "admin_required",
            Self::CrossOriginRefused => "cross_origin_refused",
            Self::UploadRateExceeded { .. } => "upload_rate_exceeded",
            Self::TooManyJobsInFlight { .. } => "too_many_jobs_in_flight",
            Self::InvalidQuery { .. } => "invalid_query",
            Self::InvalidIdempotencyKey(_) => "invalid_idempotency_key",
            Self::IdempotencyKeyReused => "idempotency_key_reused",
            Self::BadMultipart(_) => "invalid_multipart",
            Self::MissingVideo => "missing_video",
            Self::UnexpectedPart(_) => "unexpected_part",
            Self::DuplicatePart(_) => "duplicate_part",
            Self::UploadTooLarge { .. } => "upload_too_large",
            Self::MetadataTooLarge { .. } => "metadata_too_large",
            Self::MetadataNotJson(_) => "metadata_not_json",
            Self::InvalidMetadata { .. } => "invalid_metadata",
            Self::BadClip(error) if error.is_bad_input() => error.code(),
            Self::BadClip(_) | Self::Internal(_) => "internal_error",
            Self::ClipTooDemanding { .. } => "clip_too_demanding",
            Self::QueueFull { .. } => "queue_full",
            Self::ShuttingDown => "shutting_down",
            Self::TooManyUploads => "too_many_uploads",
            Self::DatabaseBusy => "database_busy",
            Self::StorageFull => "storage_full",
            Self::BodyTimeout(_) => "body_timeout",
            Self::NotJsonContent => "unsupported_media_type",
            Self::BodyTooLarge(_) => "body_too_large",
            Self::UnreadableBody(_) => "unreadable_body",
            Self::MalformedJson(_) => "malformed_json",
            Self::InvalidField { .. } => "invalid_field",
            Self::CaptureInfeasible(_) => "capture_infeasible",
            Self::RequestTimeout(_) => "request_timeout",
            Self::JobAlreadyFinished(_) => "job_already_finished",
            Self::JobNotFinished(_) => "job_not_finished",
            Self::NoDiagnostics(_) => "no_diagnostics",
            Self::PictureUnavailable(_) => "picture_unavailable",
        }
    }

    pub fn message(&self) -> String {
        match self {
            Self::JobNotFound => "there is no job with this id".into(),
            Self::RouteNotFound => "no such route; GET /openapi.yaml lists them".into(),
            Self::MethodNotAllowed => "this route does not take this method".into(),
            Self::MissingApiKey => {
                "this route needs an API key: send `Authorization: Bearer TOKEN` (an \
                 administrator creates keys with `spinrate keys create`)"
                    .into()
            }
            Self::InvalidApiKey => "the API key is unknown or revoked".into(),
            Self::AdminRequired => "this route needs an admin API key".into(),
            Self::CrossOriginRefused => {
                "a state-changing request from another site's page is refused".into()
            }
            Self::UploadRateExceeded { .. } => {
                "this API key has made as many uploads in the last minute as it may; retry \
                 after the given delay"
                    .into()
            }
            Self::TooManyJobsInFlight { limit, .. } => format!(
                "this API key already has {limit} jobs queued or running, as many as it may; \
                 retry when one has finished"
            ),
            Self::InvalidQuery { param, message } => format!("query parameter {param}: {message}"),
            Self::InvalidIdempotencyKey(why) => format!("Idempotency-Key header: {why}"),
            Self::IdempotencyKeyReused => {
                "this Idempotency-Key was used with a different clip or metadata".into()
            }
            Self::BadMultipart(why) => format!("the multipart/form-data body is malformed: {why}"),
            Self::MissingVideo => "the form has no `video` file part".into(),
            Self::UnexpectedPart(name) => {
                format!("unexpected form part {name:?}; the parts are `video` and `metadata`")
            }
            Self::DuplicatePart(name) => format!("the form has more than one {name:?} part"),
            Self::UploadTooLarge { limit } => {
                format!("the video is larger than the limit of {limit} bytes")
            }
            Self::MetadataTooLarge { limit } => {
                format!("the metadata part is larger than {limit} bytes")
            }
            Self::MetadataNotJson(why) => format!("the metadata part is not JSON: {why}"),
            Self::InvalidMetadata { field, message } => {
                format!("metadata field {field}: {message}")
            }
            Self::BadClip(error) if error.is_bad_input() => error.to_string(),
            Self::BadClip(_) | Self::Internal(_) => {
                "internal error; the details are in the server log".into()
            }
            Self::ClipTooDemanding {
                width,
                height,
                estimate,
                budget,
            } => format!(
                "measuring a {width}×{height} clip needs about {:.1} MiB, more than this \
                 service's budget of {:.1} MiB per job; film at a lower resolution, or crop the \
                 video to the spinning object",
                mib(*estimate),
                mib(*budget)
            ),
            Self::QueueFull { .. } => "the job queue is full; retry after the given delay".into(),
            Self::ShuttingDown => "the service is shutting down; retry shortly".into(),
            Self::TooManyUploads => {
                "as many uploads as this service takes at once are being received; retry \
                 shortly"
                    .into()
            }
            Self::DatabaseBusy => "the database is busy; retry shortly".into(),
            Self::StorageFull => {
                "the service's storage is full; nothing was kept, retry later".into()
            }
            Self::NotJsonContent => {
                "send the request as JSON with Content-Type: application/json".into()
            }
            Self::BodyTooLarge(why) | Self::UnreadableBody(why) => why.clone(),
            Self::MalformedJson(why) => format!("the body is not valid JSON: {why}"),
            Self::InvalidField { message, .. } => message.clone(),
            Self::CaptureInfeasible(infeasible) => infeasible.to_string(),
            Self::BodyTimeout(limit) => format!(
                "the request body stalled for more than {} s; the upload was dropped",
                limit.as_secs_f64()
            ),
            Self::RequestTimeout(limit) => format!(
                "the request took longer than {} s and was abandoned",
                limit.as_secs_f64()
            ),
            Self::JobAlreadyFinished(status) => format!("the job has already finished ({status})"),
            Self::JobNotFinished(status) => {
                format!("the job is {status}; diagnostics exist once it has succeeded")
            }
            Self::NoDiagnostics(status) => {
                format!("the job {status} without a measurement, so it has no diagnostics")
            }
            Self::PictureUnavailable(file) => {
                format!("{file} could not be drawn for this job; the server log says why")
            }
        }
    }

    fn field(&self) -> Option<&str> {
        match self {
            Self::InvalidMetadata { field, .. } => Some(field),
            Self::InvalidQuery { param, .. } => Some(param),
            Self::InvalidField { field, .. } => field.as_deref(),
            Self::CaptureInfeasible(infeasible) => infeasible.reasons.first().map(|r| r.field),
            _ => None,
        }
    }
}

fn mib(bytes: u64) -> f64 {
    bytes as f64 / f64::from(1u32 << 20)
}

impl From<StoreError> for ApiError {
    fn from(error: StoreError) -> Self {
        match error.fault() {
            StoreFault::Busy => Self::DatabaseBusy,
            StoreFault::Full => Self::StorageFull,
            StoreFault::Other => Self::Internal(error.to_string()),
        }
    }
}

impl ApiError {
    /// A failed file write: `storage_full` when the disk is, else internal (`what` for the log).
    pub fn from_io(what: &str, error: &std::io::Error) -> Self {
        if error.kind() == std::io::ErrorKind::StorageFull {
            Self::StorageFull
        } else {
            Self::Internal(format!("{what}: {error}"))
        }
    }
}

impl From<MetadataError> for ApiError {
    fn from(error: MetadataError) -> Self {
        match error {
            MetadataError::NotJson(why) => Self::MetadataNotJson(why),
            MetadataError::Invalid { field, message } => Self::InvalidMetadata { field, message },
        }
    }
}

impl ApiError {
    /// When a retry is likely to be accepted, for the refusals that pass.
    fn retry_after(&self) -> Option<Duration> {
        match self {
            Self::QueueFull { retry_after }
            | Self::UploadRateExceeded { retry_after }
            | Self::TooManyJobsInFlight { retry_after, .. } => Some(*retry_after),
            Self::ShuttingDown => Some(Duration::from_secs(5)),
            // A slot frees as soon as one upload ends: uploads take seconds.
            Self::DatabaseBusy | Self::TooManyUploads => Some(Duration::from_secs(2)),
            Self::StorageFull => Some(Duration::from_secs(60)),
            _ => None,
        }
    }

    /// The rest of the request body is not read: the connection cannot be reused.
    fn closes_connection(&self) -> bool {
        matches!(
            self,
            Self::TooManyUploads
                | Self::UploadTooLarge { .. }
                | Self::MetadataTooLarge { .. }
                | Self::BodyTimeout(_)
                | Self::RequestTimeout(_)
        )
    }
}

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let status = self.status();
        if status.is_server_error() {
            match &self {
                Self::Internal(detail) => tracing::error!(%detail, "request failed"),
                Self::BadClip(error) => tracing::error!(%error, "probing an upload failed"),
                _ => {}
            }
        }
        let mut error = json!({"code": self.code(), "message": self.message()});
        if let Some(field) = self.field() {
            error["field"] = field.into();
        }
        if let Self::CaptureInfeasible(infeasible) = &self {
            error["reasons"] = json!(infeasible.reasons);
        }
        let mut response = (status, Json(json!({ "error": error }))).into_response();
        let headers = response.headers_mut();
        if matches!(self, Self::MissingApiKey | Self::InvalidApiKey) {
            headers.insert(header::WWW_AUTHENTICATE, HeaderValue::from_static("Bearer"));
        }
        if let Some(retry_after) = self.retry_after() {
            let seconds = (retry_after.as_secs_f64().ceil() as u64).max(1);
            headers.insert(header::RETRY_AFTER, HeaderValue::from(seconds));
        }
        if self.closes_connection() {
            headers.insert(header::CONNECTION, HeaderValue::from_static("close"));
        }
        response
    }
}

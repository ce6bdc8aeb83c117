//! Diagnostic pictures of each job: drawn by the worker when a job succeeds
//! ([`DiagnosticPictures`]), served by `GET /v1/jobs/{id}/overlay.png` and `…/plot.png`.

use std::time::Instant;

use axum::body::Body;
use axum::extract::{Path, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;

use super::access::Caller;
use super::api::AppState;
use super::error::ApiError;
use super::http::{Endpoint, blocking, if_none_match, parse_job_id, set_etag};
use super::job::JobStatus;
use super::worker::{FinishedJob, JobHook, JobOutcome};
use crate::engine::DecodeLimits;
use crate::render::{self, OVERLAY_FILE, PLOT_FILE};

/// Draws the overlay and the plot into the job's directory when a job succeeds.
pub struct DiagnosticPictures {
    limits: DecodeLimits,
}

impl Default for DiagnosticPictures {
    fn default() -> Self {
        Self {
            // The clip passed the service's limits when it was accepted and has just been
            // measured; reading its first analysed frame again needs no further cap.
            limits: DecodeLimits {
                max_duration_s: f64::INFINITY,
                max_frames: usize::MAX,
                max_pixels: u64::MAX,
            },
        }
    }
}

impl JobHook for DiagnosticPictures {
    fn on_job_finished(&self, job: &FinishedJob<'_>) {
        let JobOutcome::Succeeded(measurement) = job.outcome else {
            return;
        };
        let started = Instant::now();
        let written =
            render::write_diagnostics(job.clip_path, &self.limits, measurement, job.job_dir);
        for (picture, result) in [("overlay", &written.overlay), ("plot", &written.plot)] {
            if let Err(error) = result {
                tracing::warn!(picture, code = error.code(), %error, "a diagnostic picture could not be drawn");
            }
        }
        tracing::debug!(
            elapsed_ms = started.elapsed().as_millis() as u64,
            "diagnostic pictures drawn"
        );
    }
}

/// The picture routes, for [`super::api::endpoints`].
pub fn endpoints() -> Vec<Endpoint<AppState>> {
    vec![
        Endpoint {
            method: axum::http::Method::GET,
            path: "/v1/jobs/{id}/overlay.png",
            handler: get(
                |state: State<AppState>, caller: Caller, id: Path<String>, headers: HeaderMap| {
                    picture(state, caller, id, headers, OVERLAY_FILE)
                },
            ),
        },
        Endpoint {
            method: axum::http::Method::GET,
            path: "/v1/jobs/{id}/plot.png",
            handler: get(
                |state: State<AppState>, caller: Caller, id: Path<String>, headers: HeaderMap| {
                    picture(state, caller, id, headers, PLOT_FILE)
                },
            ),
        },
    ]
}

/// A finished job's pictures never change: browsers may keep them.
const PICTURE_CACHE: &str = "private, max-age=31536000, immutable";

async fn picture(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    headers: HeaderMap,
    file: &'static str,
) -> Result<Response, ApiError> {
    let id = parse_job_id(&id)?;
    let job = state.job(&caller, id).await?.ok_or(ApiError::JobNotFound)?;
    match job.status {
        JobStatus::Succeeded => {}
        JobStatus::Queued | JobStatus::Running => return Err(ApiError::JobNotFinished(job.status)),
        JobStatus::Failed | JobStatus::Canceled => return Err(ApiError::NoDiagnostics(job.status)),
    }
    let blobs = state.blobs();
    let artifact = blocking(move || blobs.read_artifact(id, file))
        .await?
        .map_err(|error| ApiError::Internal(format!("reading {file}: {error}")))?
        // A picture that was never drawn is the client's 404.
        .ok_or(ApiError::PictureUnavailable(file))?;
    let etag = format!("\"{}-{file}-{}\"", id.simple(), artifact.version);
    let mut response = if if_none_match(&headers, &etag) {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        let mut response = Body::from(artifact.bytes).into_response();
        response
            .headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static("image/png"));
        response
    };
    let headers = response.headers_mut();
    headers.insert(
        header::CACHE_CONTROL,
        HeaderValue::from_static(PICTURE_CACHE),
    );
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    set_etag(headers, &etag);
    Ok(response)
}

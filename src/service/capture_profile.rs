//! `POST /v1/capture-profile`: JSON in, a capture profile out (the engine-free advice of
//! [`crate::guidance`]). Stateless, so it merges into any router.
//!
//! Errors use the service's one envelope, [`ApiError`]: 400 `malformed_json` for a body that is
//! not JSON, 415 `unsupported_media_type` without a JSON content type, 413 `body_too_large`,
//! 422 `invalid_field` for a value that is wrong, and 422 `capture_infeasible` (with `reasons`)
//! when the camera cannot meet the request.

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::post;

use super::error::ApiError;
use super::http::{Endpoint, serde_error_field};
use crate::guidance::profile::{CaptureRequest, GuidanceError, recommend};

pub const CAPTURE_PROFILE_PATH: &str = "/v1/capture-profile";

/// The route, for [`super::api::endpoints`].
pub fn endpoints<S: Clone + Send + Sync + 'static>() -> Vec<Endpoint<S>> {
    vec![Endpoint::new(
        Method::POST,
        CAPTURE_PROFILE_PATH,
        post(capture_profile),
    )]
}

/// The route alone (it needs no state), for embedding and tests.
pub fn router<S: Clone + Send + Sync + 'static>() -> Router<S> {
    endpoints()
        .into_iter()
        .fold(Router::new(), |router, e| router.route(e.path, e.handler))
}

fn is_json(headers: &HeaderMap) -> bool {
    let Some(value) = headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
    else {
        return false;
    };
    let essence = value
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || (essence.starts_with("application/") && essence.ends_with("+json"))
}

async fn capture_profile(headers: HeaderMap, body: Result<Bytes, BytesRejection>) -> Response {
    match answer(&headers, body) {
        Ok(response) => response,
        Err(error) => error.into_response(),
    }
}

fn answer(headers: &HeaderMap, body: Result<Bytes, BytesRejection>) -> Result<Response, ApiError> {
    if !is_json(headers) {
        return Err(ApiError::NotJsonContent);
    }
    let body = body.map_err(|rejection| {
        if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE {
            ApiError::BodyTooLarge(rejection.body_text())
        } else {
            ApiError::UnreadableBody(rejection.body_text())
        }
    })?;
    let request = decode(&body)?;
    match recommend(&request) {
        Ok(profile) => Ok((StatusCode::OK, axum::Json(profile)).into_response()),
        Err(GuidanceError::Invalid(error)) => Err(ApiError::InvalidField {
            field: Some(error.field),
            message: error.message,
        }),
        Err(GuidanceError::Infeasible(infeasible)) => Err(ApiError::CaptureInfeasible(infeasible)),
    }
}

/// Parses the body: 400 when it is not JSON, 422 naming the field when a value does not fit.
fn decode(body: &[u8]) -> Result<CaptureRequest, ApiError> {
    let value: serde_json::Value =
        serde_json::from_slice(body).map_err(|error| ApiError::MalformedJson(error.to_string()))?;
    if !value.is_object() {
        return Err(ApiError::InvalidField {
            field: None,
            message: "the body must be a JSON object".to_owned(),
        });
    }
    serde_path_to_error::deserialize(value).map_err(|error| {
        let path = error.path().to_string();
        let message = error.into_inner().to_string();
        ApiError::InvalidField {
            field: serde_error_field(&path, &message),
            message,
        }
    })
}

//! `POST /v1/capture-profile`: JSON in, a capture profile out. Stateless, so it merges into any
//! router: `app.merge(spinrate::guidance::http::router())`.
//!
//! Errors are `{"error": {"code", "message", "field"?}}`: 400 `malformed_json` for a body that is
//! not JSON, 415 `unsupported_media_type` without a JSON content type, 413 `body_too_large`,
//! 422 `invalid_field` for a value that is wrong, and 422 `capture_infeasible` (with `reasons`)
//! when the camera cannot meet the request.

use axum::Router;
use axum::body::Bytes;
use axum::extract::rejection::BytesRejection;
use axum::http::{HeaderMap, Method, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::post;
use serde::Serialize;
use serde_json::json;

use super::profile::{CaptureRequest, GuidanceError, Reason, recommend};

pub const CAPTURE_PROFILE_PATH: &str = "/v1/capture-profile";

/// The route, for merging into the service's router.
pub fn router<S: Clone + Send + Sync + 'static>() -> Router<S> {
    Router::new().route(CAPTURE_PROFILE_PATH, post(capture_profile))
}

/// The `(method, path)` of every route [`router`] serves, for the OpenAPI consistency check.
pub fn route_list() -> Vec<(Method, &'static str)> {
    vec![(Method::POST, CAPTURE_PROFILE_PATH)]
}

#[derive(Debug, Serialize)]
struct ErrorBody<'a> {
    code: &'a str,
    message: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    field: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    reasons: Option<&'a [Reason]>,
}

fn error_response(status: StatusCode, body: ErrorBody<'_>) -> Response {
    (status, axum::Json(json!({ "error": body }))).into_response()
}

fn simple_error(
    status: StatusCode,
    code: &str,
    message: String,
    field: Option<String>,
) -> Response {
    error_response(
        status,
        ErrorBody {
            code,
            message,
            field,
            reasons: None,
        },
    )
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
    if !is_json(&headers) {
        return simple_error(
            StatusCode::UNSUPPORTED_MEDIA_TYPE,
            "unsupported_media_type",
            "send the request as JSON with Content-Type: application/json".to_owned(),
            None,
        );
    }
    let body = match body {
        Ok(body) => body,
        Err(rejection) if rejection.status() == StatusCode::PAYLOAD_TOO_LARGE => {
            return simple_error(
                StatusCode::PAYLOAD_TOO_LARGE,
                "body_too_large",
                rejection.body_text(),
                None,
            );
        }
        Err(rejection) => {
            return simple_error(
                StatusCode::BAD_REQUEST,
                "unreadable_body",
                rejection.body_text(),
                None,
            );
        }
    };

    let request = match decode(&body) {
        Ok(request) => request,
        Err(response) => return response,
    };

    match recommend(&request) {
        Ok(profile) => (StatusCode::OK, axum::Json(profile)).into_response(),
        Err(GuidanceError::Invalid(error)) => simple_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_field",
            error.message,
            Some(error.field),
        ),
        Err(GuidanceError::Infeasible(infeasible)) => error_response(
            StatusCode::UNPROCESSABLE_ENTITY,
            ErrorBody {
                code: "capture_infeasible",
                message: infeasible.to_string(),
                field: infeasible.reasons.first().map(|r| r.field.to_owned()),
                reasons: Some(&infeasible.reasons),
            },
        ),
    }
}

/// Parses the body: 400 when it is not JSON, 422 naming the field when a value does not fit.
fn decode(body: &[u8]) -> Result<CaptureRequest, Response> {
    let value: serde_json::Value = serde_json::from_slice(body).map_err(|error| {
        simple_error(
            StatusCode::BAD_REQUEST,
            "malformed_json",
            format!("the body is not valid JSON: {error}"),
            None,
        )
    })?;
    if !value.is_object() {
        return Err(simple_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_field",
            "the body must be a JSON object".to_owned(),
            None,
        ));
    }
    serde_path_to_error::deserialize(value).map_err(|error| {
        let path = error.path().to_string();
        let message = error.into_inner().to_string();
        let field = data_error_field(&path, &message);
        simple_error(
            StatusCode::UNPROCESSABLE_ENTITY,
            "invalid_field",
            message,
            field,
        )
    })
}

/// The field a serde data error is about: its path, plus the field name for missing and
/// unknown fields (whose path is the enclosing object).
fn data_error_field(path: &str, message: &str) -> Option<String> {
    let named = ["missing field `", "unknown field `"]
        .iter()
        .find_map(|prefix| message.strip_prefix(prefix))
        .and_then(|rest| rest.split('`').next());
    let parent = (path != "." && !path.is_empty()).then_some(path);
    match (parent, named) {
        (Some(parent), Some(name)) if !parent.ends_with(name) => Some(format!("{parent}.{name}")),
        (Some(parent), _) => Some(parent.to_owned()),
        (None, Some(name)) => Some(name.to_owned()),
        (None, None) => None,
    }
}

//! HTTP building blocks shared by every area of the service (API, pictures, dashboard): the
//! route record, conditional GET, job-id parsing, headers every response carries, and the
//! span-carrying bridge to blocking work. A leaf: it knows no handler and no shared state.

use axum::extract::Request;
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::MethodRouter;
use tracing::Instrument as _;
use uuid::Uuid;

use super::error::ApiError;

/// One route: method, path template (axum and OpenAPI share the `{param}` syntax), handler.
pub struct Endpoint<S> {
    pub method: Method,
    pub path: &'static str,
    pub handler: MethodRouter<S>,
}

impl<S> Endpoint<S> {
    pub fn new(method: Method, path: &'static str, handler: MethodRouter<S>) -> Self {
        Self {
            method,
            path,
            handler,
        }
    }
}

/// A job id from a path; one that is not a UUID names no job.
pub fn parse_job_id(text: &str) -> Result<Uuid, ApiError> {
    Uuid::parse_str(text).map_err(|_| ApiError::JobNotFound)
}

/// True when the client's `If-None-Match` already names this representation (weak compare).
pub fn if_none_match(headers: &HeaderMap, etag: &str) -> bool {
    headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .map(|tag| tag.trim().trim_start_matches("W/"))
        .any(|tag| tag == "*" || tag == etag)
}

/// Sets the `ETag` header (left out if the tag is not a valid header value).
pub fn set_etag(headers: &mut HeaderMap, etag: &str) {
    if let Ok(value) = HeaderValue::from_str(etag) {
        headers.insert(header::ETAG, value);
    }
}

/// An empty `304 Not Modified` carrying the representation's `ETag`.
pub fn not_modified(etag: &str) -> Response {
    let mut response = StatusCode::NOT_MODIFIED.into_response();
    set_etag(response.headers_mut(), etag);
    response
}

/// The field a serde data error is about: its path, plus the field name for missing, unknown
/// and duplicate fields (whose path is the enclosing object); `None` for the whole body.
pub fn serde_error_field(path: &str, message: &str) -> Option<String> {
    let named = ["missing field `", "unknown field `", "duplicate field `"]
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

/// Headers on every response: no content sniffing, no referrer leaking job URLs.
pub async fn security_headers(request: Request, next: Next) -> Response {
    let mut response = next.run(request).await;
    let headers = response.headers_mut();
    headers.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    headers.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    response
}

/// Runs blocking work (SQLite, file moves, probing) off the async runtime's threads, inside
/// the request's span, so its log lines carry the request id too.
pub async fn blocking<R: Send + 'static>(
    work: impl FnOnce() -> R + Send + 'static,
) -> Result<R, ApiError> {
    let span = tracing::Span::current();
    tokio::task::spawn_blocking(move || span.in_scope(work))
        .in_current_span()
        .await
        .map_err(|e| ApiError::Internal(format!("a blocking task failed: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn if_none_match_takes_lists_weak_tags_and_the_wildcard() {
        let headers = |value: &str| {
            let mut h = HeaderMap::new();
            h.insert(header::IF_NONE_MATCH, value.parse().unwrap());
            h
        };
        assert!(if_none_match(&headers("\"a\", W/\"b\""), "\"b\""));
        assert!(if_none_match(&headers("*"), "\"x\""));
        assert!(!if_none_match(&headers("\"a\""), "\"b\""));
        assert!(!if_none_match(&HeaderMap::new(), "\"b\""));
        assert!(matches!(parse_job_id("nope"), Err(ApiError::JobNotFound)));
    }
}

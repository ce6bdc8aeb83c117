//! Who may do what.
//!
//! - Every `/v1` request carries an API key (`Authorization: Bearer TOKEN`); `/metrics` needs an
//!   admin key. The dashboard page, `/openapi.yaml`, `/healthz` and `/readyz` stay open.
//! - A key sees, lists, cancels and replays only its own jobs; another's answer 404, as an
//!   unknown id does, so ids do not leak. An admin key sees every job.
//! - Per key: uploads per minute and jobs queued or running at once (429 + Retry-After).
//! - Keys travel in a header, never a cookie, so another web page cannot borrow a visitor's; and
//!   every state-changing request whose `Origin` is another site is refused, which also covers
//!   a server run open (`--no-auth`, loopback only) against pages the visitor's browser opens.

use std::collections::{HashMap, VecDeque};
use std::fmt::Write as _;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use axum::extract::{FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};
use uuid::Uuid;

use super::api::AppState;
use super::error::ApiError;
use super::job::JobRecord;
use super::store::ApiKey;

/// Whether requests need a key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuthMode {
    /// Every `/v1` request needs a valid key.
    Keys,
    /// No keys (loopback only): every caller sees every job.
    Open,
}

/// Who is calling, as established for this request.
#[derive(Debug, Clone)]
pub enum Caller {
    Open,
    Key(Arc<ApiKey>),
}

impl Caller {
    /// The key new jobs are stamped with.
    pub fn owner(&self) -> Option<Uuid> {
        match self {
            Self::Open => None,
            Self::Key(key) => Some(key.id),
        }
    }

    /// Whose jobs a listing shows: `None` for everyone's.
    pub fn list_filter(&self) -> Option<Uuid> {
        match self {
            Self::Key(key) if !key.admin => Some(key.id),
            _ => None,
        }
    }

    pub fn may_see(&self, job: &JobRecord) -> bool {
        match self.list_filter() {
            None => true,
            Some(id) => job.owner == Some(id),
        }
    }

    /// Idempotency keys are per API key: two clients choosing the same one do not collide.
    pub fn scoped_idempotency_key(&self, key: &str) -> String {
        match self {
            Self::Open => key.to_owned(),
            Self::Key(api_key) => format!("{}:{key}", api_key.id),
        }
    }
}

impl<S: Send + Sync> FromRequestParts<S> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, ApiError> {
        parts
            .extensions
            .get::<Caller>()
            .cloned()
            .ok_or_else(|| ApiError::Internal("a /v1 route outside the access layer".into()))
    }
}

/// A new token: 256 random bits, hex, with a prefix that makes a leaked one easy to spot.
pub fn new_token() -> Result<String, getrandom::Error> {
    let mut bytes = [0u8; 32];
    getrandom::fill(&mut bytes)?;
    Ok(format!("spk_{}", hex(&bytes)))
}

/// What is stored of a token. A plain hash is enough: the token has 256 random bits, so
/// there is nothing to guess from its hash (a password would need a slow one).
pub fn token_sha256(token: &str) -> String {
    hex(&Sha256::digest(token.as_bytes()))
}

fn hex(bytes: &[u8]) -> String {
    bytes
        .iter()
        .fold(String::with_capacity(2 * bytes.len()), |mut text, b| {
            let _ = write!(text, "{b:02x}");
            text
        })
}

/// The access layer around every route (see the module docs).
pub async fn authorize(
    State(state): State<AppState>,
    mut request: Request,
    next: Next,
) -> Response {
    if let Err(error) = same_origin(request.method(), request.headers()) {
        return refuse(&request, error);
    }
    let path = request.uri().path();
    let admin_only = path == "/metrics";
    if !(admin_only || path.starts_with("/v1/") || path == "/v1") {
        return next.run(request).await;
    }
    let caller = match state.config().auth {
        AuthMode::Open => Caller::Open,
        AuthMode::Keys => match identify(&state, request.headers()).await {
            Ok(key) => Caller::Key(key),
            Err(error) => return refuse(&request, error),
        },
    };
    if admin_only && matches!(&caller, Caller::Key(key) if !key.admin) {
        return refuse(&request, ApiError::AdminRequired);
    }
    request.extensions_mut().insert(caller);
    next.run(request).await
}

/// A refusal at the door: the body of a caller not let in is not read (that would let anyone
/// make the server read uploads). Its rest is still on the wire, so the connection cannot carry
/// another request: say so, or a client that reuses it (reqwest, browsers) has its next request
/// cut off when the server drops the connection.
fn refuse(request: &Request, error: ApiError) -> Response {
    let mut response = error.into_response();
    let has_body = request.headers().contains_key(header::TRANSFER_ENCODING)
        || request
            .headers()
            .get(header::CONTENT_LENGTH)
            .and_then(|v| v.to_str().ok())
            .is_some_and(|v| v.trim() != "0");
    if has_body {
        response
            .headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
    }
    response
}

async fn identify(state: &AppState, headers: &HeaderMap) -> Result<Arc<ApiKey>, ApiError> {
    let value = headers
        .get(header::AUTHORIZATION)
        .ok_or(ApiError::MissingApiKey)?;
    let token = value
        .to_str()
        .ok()
        .and_then(|v| {
            v.strip_prefix("Bearer ")
                .or_else(|| v.strip_prefix("bearer "))
        })
        .map(str::trim)
        .filter(|t| !t.is_empty())
        .ok_or(ApiError::MissingApiKey)?;
    let key = state
        .active_key(token_sha256(token))
        .await?
        .ok_or(ApiError::InvalidApiKey)?;
    Ok(Arc::new(key))
}

/// Refuses a state-changing request sent from another site's page. Requests without `Origin`
/// (curl, phone apps) are not from a browser page and pass.
fn same_origin(method: &Method, headers: &HeaderMap) -> Result<(), ApiError> {
    if matches!(*method, Method::GET | Method::HEAD | Method::OPTIONS) {
        return Ok(());
    }
    let Some(origin) = headers.get(header::ORIGIN) else {
        return Ok(());
    };
    let host = headers.get(header::HOST).and_then(|h| h.to_str().ok());
    let origin_host = origin
        .to_str()
        .ok()
        .and_then(|o| o.split_once("://"))
        .map(|(_, authority)| authority.trim_end_matches('/'));
    match (origin_host, host) {
        (Some(origin), Some(host)) if origin.eq_ignore_ascii_case(host) => Ok(()),
        _ => Err(ApiError::CrossOriginRefused),
    }
}

/// Uploads each key made in the last minute, to hold it to its `uploads_per_minute`.
#[derive(Debug, Default)]
pub struct UploadRates {
    recent: Mutex<HashMap<Uuid, VecDeque<Instant>>>,
}

const RATE_WINDOW: Duration = Duration::from_secs(60);

impl UploadRates {
    /// Counts an upload by `key` at `now`, or says how long until it may upload again.
    pub fn admit(&self, key: &ApiKey, now: Instant) -> Result<(), Duration> {
        let mut recent = self.recent.lock().expect("upload rates lock");
        // Forget keys idle for a minute, so the map does not grow with every key ever seen.
        recent.retain(|_, times| times.back().is_some_and(|t| now - *t < RATE_WINDOW));
        let times = recent.entry(key.id).or_default();
        while times.front().is_some_and(|t| now - *t >= RATE_WINDOW) {
            times.pop_front();
        }
        if times.len() >= key.limits.uploads_per_minute as usize {
            let oldest = *times.front().expect("a full window is not empty");
            return Err(RATE_WINDOW - (now - oldest));
        }
        times.push_back(now);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::store::KeyLimits;

    fn key(per_minute: u32) -> ApiKey {
        ApiKey {
            id: Uuid::now_v7(),
            name: "k".into(),
            admin: false,
            limits: KeyLimits {
                uploads_per_minute: per_minute,
                max_jobs_in_flight: 1,
            },
            created_at: String::new(),
            revoked_at: None,
        }
    }

    #[test]
    fn tokens_are_long_random_hex_and_hash_to_the_published_sha256() {
        let (a, b) = (new_token().unwrap(), new_token().unwrap());
        assert_ne!(a, b);
        assert_eq!(a.len(), 4 + 64);
        assert!(a[4..].bytes().all(|c| c.is_ascii_hexdigit()));
        assert_eq!(
            token_sha256("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn a_key_over_its_rate_waits_until_its_oldest_upload_leaves_the_minute() {
        let rates = UploadRates::default();
        let (key, other) = (key(2), key(2));
        let start = Instant::now();
        assert!(rates.admit(&key, start).is_ok());
        assert!(rates.admit(&key, start + Duration::from_secs(10)).is_ok());
        let wait = rates
            .admit(&key, start + Duration::from_secs(15))
            .unwrap_err();
        assert_eq!(wait, Duration::from_secs(45));
        assert!(rates.admit(&other, start + Duration::from_secs(15)).is_ok());
        assert!(rates.admit(&key, start + Duration::from_secs(60)).is_ok());
    }

    #[test]
    fn only_state_changing_requests_from_another_site_are_refused() {
        let headers = |origin: Option<&str>| {
            let mut h = HeaderMap::new();
            h.insert(header::HOST, "127.0.0.1:8080".parse().unwrap());
            if let Some(o) = origin {
                h.insert(header::ORIGIN, o.parse().unwrap());
            }
            h
        };
        let same = headers(Some("http://127.0.0.1:8080"));
        let foreign = headers(Some("https://evil.example"));
        assert!(same_origin(&Method::POST, &same).is_ok());
        assert!(same_origin(&Method::POST, &headers(None)).is_ok());
        assert!(same_origin(&Method::GET, &foreign).is_ok());
        assert!(same_origin(&Method::POST, &foreign).is_err());
        assert!(same_origin(&Method::POST, &headers(Some("null"))).is_err());
    }

    #[test]
    fn a_plain_key_sees_only_its_jobs_and_scopes_its_idempotency_keys() {
        let plain = Arc::new(key(1));
        let admin = Arc::new(ApiKey {
            admin: true,
            ..key(1)
        });
        let caller = Caller::Key(Arc::clone(&plain));
        assert_eq!(caller.list_filter(), Some(plain.id));
        assert_eq!(Caller::Key(admin).list_filter(), None);
        assert_eq!(Caller::Open.list_filter(), None);
        assert_ne!(
            caller.scoped_idempotency_key("k1"),
            Caller::Key(Arc::new(key(1))).scoped_idempotency_key("k1")
        );
        assert_eq!(Caller::Open.scoped_idempotency_key("k1"), "k1");
    }
}

//! Routes and handlers. [`endpoints`] is the single list of routes: the router is built from
//! it and the OpenAPI test compares it with `openapi.yaml`.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use axum::body::Body;
use axum::extract::rejection::QueryRejection;
use axum::extract::{
    DefaultBodyLimit, FromRequest, MatchedPath, Multipart, Path, Query, Request, State,
};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use futures_util::StreamExt;
use serde_json::{Value, json};
use tokio::sync::{OwnedSemaphorePermit, Semaphore};
use tower_http::compression::CompressionLayer;
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use tower_http::timeout::RequestBodyTimeoutLayer;
use tower_http::trace::TraceLayer;
use uuid::Uuid;

use super::access::{self, Caller, UploadRates};
use super::backends::{Backend, Backends};
use super::blobs::BlobStore;
use super::config::{self, Config};
use super::error::ApiError;
use super::files::{DataDir, clip_file_name};
use super::http::{
    Endpoint, blocking, if_none_match, not_modified, parse_job_id, security_headers, set_etag,
};
use super::job::{JobRecord, JobStatus, timestamp_now};
use super::metrics::{Gauges, Metrics};
use super::queue::{JobQueue, Reservation};
use super::server::Connections;
use super::store::{ApiKey, CancelOutcome, Inserted, JobStore, NewJob};
use super::upload::{self, Upload};
use super::worker::WorkerBoard;
use crate::engine::memory::measurement_memory;
use crate::engine::{ClipInfo, EngineError};
use crate::guidance::assess_upload;

/// Shared by every handler. Cheap to clone.
#[derive(Clone)]
pub struct AppState {
    inner: Arc<Shared>,
}

struct Shared {
    config: Config,
    data: DataDir,
    store: Arc<dyn JobStore>,
    blobs: Arc<dyn BlobStore>,
    queue: Arc<JobQueue>,
    board: Arc<WorkerBoard>,
    metrics: Arc<Metrics>,
    accepting: AtomicBool,
    /// Probing decodes the clip: at most one probe per core at a time.
    probe_permits: Semaphore,
    /// Uploads being received; taken before the body is read.
    upload_permits: Arc<Semaphore>,
    connections: Arc<Connections>,
    upload_rates: UploadRates,
}

impl AppState {
    pub(super) fn new(
        config: Config,
        data: DataDir,
        backends: Backends,
        queue: Arc<JobQueue>,
        board: Arc<WorkerBoard>,
        metrics: Arc<Metrics>,
        connections: Arc<Connections>,
    ) -> Self {
        let cores = config::default_workers();
        let upload_permits = Arc::new(Semaphore::new(config.http.max_concurrent_uploads));
        Self {
            inner: Arc::new(Shared {
                config,
                data,
                store: backends.store,
                blobs: backends.blobs,
                queue,
                board,
                metrics,
                accepting: AtomicBool::new(true),
                probe_permits: Semaphore::new(cores),
                upload_permits,
                connections,
                upload_rates: UploadRates::default(),
            }),
        }
    }

    pub fn config(&self) -> &Config {
        &self.inner.config
    }

    /// Where the jobs' clips and pictures are stored.
    pub fn blobs(&self) -> Arc<dyn BlobStore> {
        Arc::clone(&self.inner.blobs)
    }

    /// Looks a job up as `caller` may see it: another key's job is as absent as an unknown
    /// one (for routes of other areas that serve per-job artifacts too).
    pub async fn job(&self, caller: &Caller, id: Uuid) -> Result<Option<JobRecord>, ApiError> {
        let store = Arc::clone(&self.inner.store);
        let job = blocking(move || store.get(id)).await??;
        Ok(job.filter(|job| caller.may_see(job)))
    }

    /// Refuses, as unknown, a job `caller` may not see. Callers who see every job need no
    /// look-up: the route's own query finds an unknown id.
    async fn check_visible(&self, caller: &Caller, id: Uuid) -> Result<(), ApiError> {
        if caller.list_filter().is_none() {
            return Ok(());
        }
        self.job(caller, id).await?.ok_or(ApiError::JobNotFound)?;
        Ok(())
    }

    /// The active key with this token hash.
    pub(super) async fn active_key(
        &self,
        token_sha256: String,
    ) -> Result<Option<ApiKey>, ApiError> {
        let store = Arc::clone(&self.inner.store);
        Ok(blocking(move || store.active_key(&token_sha256)).await??)
    }

    /// From now on uploads get 503 `shutting_down`.
    pub(super) fn stop_accepting(&self) {
        self.inner.accepting.store(false, Ordering::SeqCst);
    }
}

/// Every route of the service. Other areas add theirs here, one `list.extend(...)` line each,
/// with handlers written as `MethodRouter<AppState>` (stateless handlers fit as they are).
pub fn endpoints(config: &Config) -> Vec<Endpoint<AppState>> {
    let upload_limit =
        usize::try_from(upload::body_limit(config.max_upload_bytes)).unwrap_or(usize::MAX);
    let mut list = vec![
        Endpoint::new(
            Method::POST,
            "/v1/jobs",
            post(create_job).layer(DefaultBodyLimit::max(upload_limit)),
        ),
        Endpoint::new(Method::GET, "/v1/jobs", get(list_jobs)),
        Endpoint::new(Method::GET, "/v1/jobs/{id}", get(get_job)),
        Endpoint::new(Method::POST, "/v1/jobs/{id}/cancel", post(cancel_job)),
        Endpoint::new(
            Method::GET,
            "/v1/jobs/{id}/diagnostics",
            get(job_diagnostics),
        ),
        Endpoint::new(Method::GET, "/healthz", get(healthz)),
        Endpoint::new(Method::GET, "/readyz", get(readyz)),
        Endpoint::new(Method::GET, "/metrics", get(metrics)),
    ];
    list.extend(super::pictures::endpoints());
    list.extend(super::dashboard::endpoints());
    list.extend(super::capture::endpoints());
    list.extend(super::capture_profile::endpoints());
    list.push(super::dashboard::api_description());
    list
}

/// The `(method, path)` of every route, as the OpenAPI file must list them.
pub fn route_list() -> Vec<(Method, &'static str)> {
    endpoints(&Config::new(".", "127.0.0.1:0"))
        .into_iter()
        .map(|e| (e.method, e.path))
        .collect()
}

/// The whole HTTP application: every endpoint, JSON 404/405 fallbacks, request metrics,
/// request ids and request tracing.
pub fn app(state: AppState) -> Router {
    let mut router = Router::new();
    for endpoint in endpoints(state.config()) {
        router = router.route(endpoint.path, endpoint.handler);
    }
    let body_idle = state.config().http.body_idle_timeout;
    router
        .fallback(route_not_found)
        .method_not_allowed_fallback(method_not_allowed)
        .layer(middleware::from_fn_with_state(state.clone(), limit_time))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            access::authorize,
        ))
        .layer(RequestBodyTimeoutLayer::new(body_idle))
        .layer(middleware::from_fn_with_state(
            state.clone(),
            record_request,
        ))
        .layer(middleware::from_fn(security_headers))
        // Images are already compressed, and the default predicate leaves them alone.
        .layer(CompressionLayer::new())
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(TraceLayer::new_for_http().make_span_with(request_span))
        .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
        .with_state(state)
}

async fn route_not_found() -> ApiError {
    ApiError::RouteNotFound
}

async fn method_not_allowed() -> ApiError {
    ApiError::MethodNotAllowed
}

async fn record_request(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or_else(|| "unmatched".to_owned(), |m| m.as_str().to_owned());
    let method = match *request.method() {
        Method::GET
        | Method::POST
        | Method::PUT
        | Method::DELETE
        | Method::HEAD
        | Method::PATCH
        | Method::OPTIONS => request.method().as_str().to_owned(),
        _ => "other".to_owned(),
    };
    let started = Instant::now();
    let response = next.run(request).await;
    state.inner.metrics.record_request(
        &route,
        &method,
        response.status().as_u16(),
        started.elapsed(),
    );
    response
}

/// The span of one request: every log line of the request, its blocking work included,
/// carries the request id a client or proxy sent (or the one made for it), as does the
/// `X-Request-Id` response header.
fn request_span(request: &axum::http::Request<Body>) -> tracing::Span {
    let request_id = request
        .headers()
        .get("x-request-id")
        .and_then(|v| v.to_str().ok())
        .unwrap_or("-");
    tracing::info_span!(
        "request",
        request_id,
        method = %request.method(),
        uri = %request.uri(),
    )
}

/// Every request has a deadline: an upload's covers receiving, probing and storing it.
async fn limit_time(State(state): State<AppState>, request: Request, next: Next) -> Response {
    let limits = &state.config().http;
    let is_upload = request.method() == Method::POST
        && request
            .extensions()
            .get::<MatchedPath>()
            .is_some_and(|path| path.as_str() == "/v1/jobs");
    let limit = if is_upload {
        limits.upload_timeout
    } else {
        limits.request_timeout
    };
    match tokio::time::timeout(limit, next.run(request)).await {
        Ok(response) => response,
        Err(_) => {
            let error = ApiError::RequestTimeout(limit);
            if is_upload {
                state.inner.metrics.record_rejection(error.code());
            }
            error.into_response()
        }
    }
}

fn job_response(status: StatusCode, job: &JobRecord) -> Response {
    let mut response = (status, Json(job.to_json())).into_response();
    set_etag(response.headers_mut(), &job.etag());
    response
}

// ---------------------------------------------------------------- POST /v1/jobs

async fn create_job(State(state): State<AppState>, caller: Caller, request: Request) -> Response {
    match receive_job(&state, &caller, request).await {
        Ok(response) => response,
        Err(error) => {
            state.inner.metrics.record_rejection(error.code());
            error.into_response()
        }
    }
}

const IDEMPOTENCY_KEY: &str = "idempotency-key";

async fn receive_job(
    state: &AppState,
    caller: &Caller,
    request: Request,
) -> Result<Response, ApiError> {
    let shared = &state.inner;
    let max_video = shared.config.max_upload_bytes;
    let (parts, body) = request.into_parts();
    let Admission {
        key,
        _upload_slot,
        reservation,
    } = match admit(state, caller, &parts.headers).await {
        Ok(admission) => admission,
        // A declared size over the limit is not read at all.
        Err(error @ ApiError::UploadTooLarge { .. }) => return Err(error),
        Err(error) => return Err(refused(&parts.headers, body, max_video, error).await),
    };
    let multipart = Multipart::from_request(Request::from_parts(parts, body), state)
        .await
        .map_err(|rejection| ApiError::BadMultipart(rejection.body_text()))?;
    let upload = upload::receive(
        multipart,
        &shared.data.tmp(),
        max_video,
        shared.config.http.body_idle_timeout,
    )
    .await?;

    if let Some(key) = &key
        && let Some(existing) = find_by_key(state, key).await?
    {
        return replay(&existing, &upload.fingerprint);
    }

    let clip_info = probe(state, &upload).await?;
    check_memory(&clip_info, shared.config.max_job_memory)?;
    upload.metadata.check_against_clip(&clip_info)?;
    let warnings = assess_upload(&upload.metadata.upload_facts(&clip_info));

    let id = Uuid::now_v7();
    let clip_file = clip_file_name(upload.filename.as_deref());
    let new_job = NewJob {
        id,
        owner: caller.owner(),
        created_at: timestamp_now(),
        idempotency_key: key.clone(),
        request_fingerprint: upload.fingerprint.clone(),
        upload_filename: upload.filename.clone(),
        upload_bytes: upload.bytes,
        clip_file: clip_file.clone(),
        clip_info: serde_json::to_value(&clip_info)
            .map_err(|e| ApiError::Internal(format!("serialising clip info: {e}")))?,
        metadata: upload.metadata.to_json(),
        warnings: serde_json::to_value(&warnings)
            .map_err(|e| ApiError::Internal(format!("serialising warnings: {e}")))?,
    };
    let stored = store_job(state, upload.clip, new_job).await?;
    let job = match stored {
        Inserted::Stored(job) => job,
        Inserted::QueueFull => return Err(queue_full(state)),
        Inserted::KeyTaken => {
            // A concurrent request with the same key stored its job first.
            drop(reservation);
            let key = key.expect("only keyed inserts conflict");
            let existing = find_by_key(state, &key).await?.ok_or_else(|| {
                ApiError::Internal("an idempotency key conflict without a job".into())
            })?;
            return replay(&existing, &upload.fingerprint);
        }
    };
    drop(reservation);
    shared.queue.notify_stored();
    tracing::info!(
        job_id = %id,
        bytes = upload.bytes,
        warnings = warnings.len(),
        "job accepted"
    );
    let mut response = job_response(StatusCode::ACCEPTED, &job);
    if let Ok(location) = HeaderValue::from_str(&job.location()) {
        response.headers_mut().insert(header::LOCATION, location);
    }
    Ok(response)
}

/// Stores the received clip, then the job row (only a stored clip is ever acknowledged); the
/// clip is removed again when no job was stored.
async fn store_job(
    state: &AppState,
    clip: super::files::TempFile,
    job: NewJob,
) -> Result<Inserted, ApiError> {
    let shared = &state.inner;
    let (store, blobs) = (Arc::clone(&shared.store), Arc::clone(&shared.blobs));
    let capacity = shared.config.queue_capacity;
    blocking(move || {
        let id = job.id;
        if let Err(error) = blobs.put_clip(id, &job.clip_file, clip.path()) {
            return Err(ApiError::from_io("storing the clip", &error));
        }
        clip.release();
        let inserted = store.insert(&job, capacity);
        if !matches!(inserted, Ok(Inserted::Stored(_)))
            && let Err(error) = blobs.remove_job(id)
        {
            tracing::warn!(job_id = %id, %error, "could not remove an unstored job's clip");
        }
        Ok(inserted?)
    })
    .await?
}

/// What an upload holds once admitted, before its body is read.
struct Admission {
    /// The Idempotency-Key, scoped to the caller's API key.
    key: Option<String>,
    _upload_slot: OwnedSemaphorePermit,
    reservation: Reservation,
}

/// The checks made on an upload's headers alone, so an upload refused by them never reaches
/// the disk: the service accepting, the Idempotency-Key, the caller's own limits, the
/// declared size, free space, then an upload slot and a queue slot.
async fn admit(
    state: &AppState,
    caller: &Caller,
    headers: &HeaderMap,
) -> Result<Admission, ApiError> {
    let shared = &state.inner;
    if !shared.accepting.load(Ordering::SeqCst) {
        return Err(ApiError::ShuttingDown);
    }
    let key = idempotency_key(headers)?.map(|key| caller.scoped_idempotency_key(&key));
    if let Caller::Key(api_key) = caller {
        check_key_limits(state, api_key).await?;
    }
    let max_video = shared.config.max_upload_bytes;
    let declared_length = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok());
    if declared_length.is_some_and(|length| length > upload::body_limit(max_video)) {
        return Err(ApiError::UploadTooLarge { limit: max_video });
    }
    if shared.data.lacks_room_for(declared_length.unwrap_or(0)) {
        return Err(ApiError::StorageFull);
    }
    let upload_slot = Arc::clone(&shared.upload_permits)
        .try_acquire_owned()
        .map_err(|_| ApiError::TooManyUploads)?;
    let store = Arc::clone(&shared.store);
    let waiting = blocking(move || store.queue_stats()).await??.queued;
    let reservation = shared
        .queue
        .try_reserve(waiting)
        .ok_or_else(|| queue_full(state))?;
    Ok(Admission {
        key,
        _upload_slot: upload_slot,
        reservation,
    })
}

/// A key's own limits, checked before its upload's body is read: uploads in the last minute
/// (this one counted), and jobs still queued or running.
async fn check_key_limits(state: &AppState, key: &ApiKey) -> Result<(), ApiError> {
    state
        .inner
        .upload_rates
        .admit(key, Instant::now())
        .map_err(|retry_after| ApiError::UploadRateExceeded { retry_after })?;
    let store = Arc::clone(&state.inner.store);
    let owner = key.id;
    let in_flight = blocking(move || store.jobs_in_flight(owner)).await??;
    let limit = key.limits.max_jobs_in_flight;
    if in_flight >= limit as usize {
        let retry_after = state.inner.metrics.mean_job_duration();
        return Err(ApiError::TooManyJobsInFlight { limit, retry_after });
    }
    Ok(())
}

fn idempotency_key(headers: &HeaderMap) -> Result<Option<String>, ApiError> {
    let Some(value) = headers.get(IDEMPOTENCY_KEY) else {
        return Ok(None);
    };
    let text = value
        .to_str()
        .map_err(|_| ApiError::InvalidIdempotencyKey("must be visible ASCII".into()))?
        .trim();
    if text.is_empty() || text.len() > 255 || !text.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(ApiError::InvalidIdempotencyKey(
            "must be 1–255 visible ASCII characters".into(),
        ));
    }
    Ok(Some(text.to_owned()))
}

async fn find_by_key(state: &AppState, key: &str) -> Result<Option<JobRecord>, ApiError> {
    let store = Arc::clone(&state.inner.store);
    let key = key.to_owned();
    blocking(move || store.find_by_idempotency_key(&key))
        .await?
        .map_err(ApiError::from)
}

/// The answer to a retried upload: the job the first attempt created.
fn replay(existing: &JobRecord, fingerprint: &str) -> Result<Response, ApiError> {
    if existing.request_fingerprint != fingerprint {
        return Err(ApiError::IdempotencyKeyReused);
    }
    let mut response = job_response(StatusCode::ACCEPTED, existing);
    let headers = response.headers_mut();
    if let Ok(location) = HeaderValue::from_str(&existing.location()) {
        headers.insert(header::LOCATION, location);
    }
    headers.insert("idempotent-replayed", HeaderValue::from_static("true"));
    Ok(response)
}

async fn probe(state: &AppState, upload: &Upload) -> Result<ClipInfo, ApiError> {
    if upload.bytes == 0 {
        return Err(ApiError::BadClip(EngineError::EmptyFile));
    }
    let _permit = state
        .inner
        .probe_permits
        .acquire()
        .await
        .map_err(|_| ApiError::ShuttingDown)?;
    let path = upload.clip.path().to_owned();
    let limits = state.inner.config.limits;
    blocking(move || crate::engine::decode::probe(&path, &limits))
        .await?
        .map_err(ApiError::BadClip)
}

/// Refused here, before queueing, so a clip a worker cannot afford never takes a queue slot
/// or runs the worker out of memory half-way.
fn check_memory(clip: &ClipInfo, budget: u64) -> Result<(), ApiError> {
    let estimate = measurement_memory(clip).total;
    if estimate > budget {
        return Err(ApiError::ClipTooDemanding {
            width: clip.width,
            height: clip.height,
            estimate,
            budget,
        });
    }
    Ok(())
}

fn queue_full(state: &AppState) -> ApiError {
    let shared = &state.inner;
    let workers = shared.config.workers;
    let retry_after = if workers == 0 && shared.config.backend == Backend::Local {
        // Ingest-only: nothing drains the queue until workers are started.
        Duration::from_secs(60)
    } else if workers == 0 {
        // API-only: other processes' workers drain the queue at a pace this one cannot see.
        Duration::from_secs(5)
    } else {
        let seconds = shared.metrics.time_to_free_slot(workers).as_secs_f64();
        Duration::from_secs_f64(seconds.clamp(1.0, 120.0).ceil())
    };
    ApiError::QueueFull { retry_after }
}

/// A refusal before the body is read. A client that sent `Expect: 100-continue` is waiting
/// for this answer and sends nothing more; any other is sending its body already, which is
/// read and dropped within limits so it reads the error instead of a reset connection.
async fn refused(headers: &HeaderMap, body: Body, max_video: u64, error: ApiError) -> ApiError {
    let waits_for_answer = headers
        .get(header::EXPECT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.eq_ignore_ascii_case("100-continue"));
    if waits_for_answer {
        return error;
    }
    drained(body, max_video, error).await
}

/// Reads and drops a request body that is being refused, within limits, so the client reads
/// the error instead of a reset connection; then hands back the error.
async fn drained(body: Body, max_video: u64, error: ApiError) -> ApiError {
    let budget = upload::body_limit(max_video);
    let started = Instant::now();
    let mut read = 0u64;
    let mut stream = body.into_data_stream();
    while read <= budget && started.elapsed() < upload::DRAIN_TIME {
        match tokio::time::timeout(Duration::from_secs(5), stream.next()).await {
            Ok(Some(Ok(chunk))) => read += chunk.len() as u64,
            _ => break,
        }
    }
    error
}

// ---------------------------------------------------------------- GET /v1/jobs/{id}

async fn get_job(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let id = parse_job_id(&id)?;
    let job = state.job(&caller, id).await?.ok_or(ApiError::JobNotFound)?;
    let etag = job.etag();
    if if_none_match(&headers, &etag) {
        return Ok(not_modified(&etag));
    }
    Ok(job_response(StatusCode::OK, &job))
}

// ---------------------------------------------------------------- GET /v1/jobs

const DEFAULT_PAGE: usize = 20;
const MAX_PAGE: usize = 100;

async fn list_jobs(
    State(state): State<AppState>,
    caller: Caller,
    headers: HeaderMap,
    query: Result<Query<Vec<(String, String)>>, QueryRejection>,
) -> Result<Response, ApiError> {
    let Query(pairs) = query.map_err(|rejection| ApiError::InvalidQuery {
        param: "query".into(),
        message: rejection.body_text(),
    })?;
    let mut limit = DEFAULT_PAGE;
    let mut cursor = None;
    let mut statuses = Vec::new();
    for (name, value) in pairs {
        let bad = |message: String| ApiError::InvalidQuery {
            param: name.clone(),
            message,
        };
        match name.as_str() {
            "limit" => {
                limit = value
                    .parse::<usize>()
                    .ok()
                    .filter(|n| (1..=MAX_PAGE).contains(n))
                    .ok_or_else(|| bad(format!("must be a whole number from 1 to {MAX_PAGE}")))?;
            }
            "cursor" => {
                cursor = Some(
                    value
                        .parse::<i64>()
                        .ok()
                        .filter(|n| *n > 0)
                        .ok_or_else(|| bad("is not a cursor this service handed out".into()))?,
                );
            }
            "status" => {
                for part in value.split(',').map(str::trim).filter(|p| !p.is_empty()) {
                    let status: JobStatus = part.parse().map_err(bad)?;
                    if !statuses.contains(&status) {
                        statuses.push(status);
                    }
                }
            }
            _ => {
                return Err(bad(
                    "unknown parameter; expected limit, cursor or status".into()
                ));
            }
        }
    }
    let store = Arc::clone(&state.inner.store);
    let owner = caller.list_filter();
    let mut jobs = blocking(move || store.list(owner, &statuses, cursor, limit + 1)).await??;
    let next_cursor = if jobs.len() > limit {
        jobs.truncate(limit);
        jobs.last().map(|job| job.seq.to_string())
    } else {
        None
    };
    // Polling clients (the dashboard) send the ETag back and get an empty 304 while nothing on
    // the page changed; the page's content follows from its jobs' ids and revisions.
    let etag = list_etag(&jobs, next_cursor.as_deref());
    let mut response = if if_none_match(&headers, &etag) {
        StatusCode::NOT_MODIFIED.into_response()
    } else {
        let jobs: Vec<Value> = jobs.iter().map(JobRecord::to_json).collect();
        Json(json!({"jobs": jobs, "next_cursor": next_cursor})).into_response()
    };
    let headers = response.headers_mut();
    set_etag(headers, &etag);
    headers.insert(header::CACHE_CONTROL, HeaderValue::from_static("no-cache"));
    Ok(response)
}

fn list_etag(jobs: &[JobRecord], next_cursor: Option<&str>) -> String {
    use std::hash::{DefaultHasher, Hash, Hasher};
    let mut hasher = DefaultHasher::new();
    for job in jobs {
        job.id.hash(&mut hasher);
        job.revision.hash(&mut hasher);
    }
    next_cursor.hash(&mut hasher);
    format!("\"jobs-{}-{:016x}\"", jobs.len(), hasher.finish())
}

// ---------------------------------------------------------------- POST /v1/jobs/{id}/cancel

async fn cancel_job(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_job_id(&id)?;
    // Whose job it is never changes, so checking first leaves no gap.
    state.check_visible(&caller, id).await?;
    let store = Arc::clone(&state.inner.store);
    let outcome = blocking(move || store.cancel(id, &timestamp_now())).await??;
    match outcome {
        CancelOutcome::Canceled(job) => {
            tracing::info!(job_id = %id, "canceled while queued");
            Ok(job_response(StatusCode::OK, &job))
        }
        CancelOutcome::Requested(job) => {
            state.inner.board.request_cancel(id);
            tracing::info!(job_id = %id, "cancel requested while running");
            Ok(job_response(StatusCode::ACCEPTED, &job))
        }
        CancelOutcome::AlreadyFinished(job) => Err(ApiError::JobAlreadyFinished(job.status)),
        CancelOutcome::NotFound => Err(ApiError::JobNotFound),
    }
}

// ---------------------------------------------------------------- GET /v1/jobs/{id}/diagnostics

async fn job_diagnostics(
    State(state): State<AppState>,
    caller: Caller,
    Path(id): Path<String>,
) -> Result<Response, ApiError> {
    let id = parse_job_id(&id)?;
    state.check_visible(&caller, id).await?;
    let store = Arc::clone(&state.inner.store);
    let (status, diagnostics) = blocking(move || store.diagnostics(id))
        .await??
        .ok_or(ApiError::JobNotFound)?;
    match (status, diagnostics) {
        (JobStatus::Succeeded, Some(mut document)) => {
            document["job_id"] = json!(id);
            Ok(Json(document).into_response())
        }
        (JobStatus::Queued | JobStatus::Running, _) => Err(ApiError::JobNotFinished(status)),
        (status, _) => Err(ApiError::NoDiagnostics(status)),
    }
}

// ---------------------------------------------------------------- health, readiness, metrics

async fn healthz() -> Json<Value> {
    Json(json!({"status": "ok"}))
}

async fn readyz(State(state): State<AppState>) -> Response {
    let shared = &state.inner;
    let store = Arc::clone(&shared.store);
    let write = blocking(move || store.check_writable(&timestamp_now()));
    let blobs = Arc::clone(&shared.blobs);
    let listing = blocking(move || blobs.check());
    // Within a second whatever the stores are doing: a locked or unreachable one is reported,
    // not waited on.
    let (write, listing) = tokio::join!(
        tokio::time::timeout(READINESS_LIMIT, write),
        tokio::time::timeout(READINESS_LIMIT, listing)
    );
    let database = match write {
        Ok(Ok(Ok(()))) => Ok(()),
        Ok(Ok(Err(error))) => Err(ApiError::from(error).code().to_owned()),
        Ok(Err(error)) => Err(error.code().to_owned()),
        Err(_) => Err("database_busy".to_owned()),
    };
    let blob_store = match listing {
        Ok(Ok(Ok(()))) => Ok(()),
        Ok(Ok(Err(error))) => {
            tracing::warn!(%error, "the blob store does not answer");
            Err("blob_store_unavailable")
        }
        Ok(Err(_)) | Err(_) => Err("blob_store_unavailable"),
    };
    let storage_full = shared.data.storage_low();
    let configured = shared.config.workers;
    let alive = shared.board.alive();
    let accepting = shared.accepting.load(Ordering::SeqCst);
    let ready =
        database.is_ok() && blob_store.is_ok() && !storage_full && alive == configured && accepting;
    let body = json!({
        "status": if ready { "ready" } else { "not_ready" },
        "checks": {
            "database": match &database { Ok(()) => "ok".to_owned(), Err(e) => e.clone() },
            "blob_store": blob_store.err().unwrap_or("ok"),
            "storage": if storage_full { "storage_full" } else { "ok" },
            "workers": {"configured": configured, "alive": alive},
            "accepting_jobs": accepting,
        },
    });
    let status = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(body)).into_response()
}

/// `/readyz` answers within this, whatever state the database is in.
const READINESS_LIMIT: Duration = Duration::from_millis(800);

async fn metrics(State(state): State<AppState>) -> Result<Response, ApiError> {
    let shared = &state.inner;
    let store = Arc::clone(&shared.store);
    let queue = blocking(move || store.queue_stats()).await??;
    let text = shared.metrics.render(&Gauges {
        queue_depth: queue.queued,
        queue_capacity: shared.queue.capacity(),
        jobs_running_anywhere: queue.running,
        oldest_queued_age: queue
            .oldest_queued_at
            .as_deref()
            .and_then(super::job::age_of)
            .unwrap_or_default(),
        jobs_running: shared.board.running(),
        workers_configured: shared.config.workers,
        workers_alive: shared.board.alive(),
        connections_open: shared.connections.open(),
        connections_limit: shared.connections.limit(),
        uploads_receiving: shared.config.http.max_concurrent_uploads
            - shared.upload_permits.available_permits(),
        log_lines_dropped: super::logging::dropped_lines(),
    });
    Ok((
        [(
            header::CONTENT_TYPE,
            HeaderValue::from_static("text/plain; version=0.0.4; charset=utf-8"),
        )],
        text,
    )
        .into_response())
}

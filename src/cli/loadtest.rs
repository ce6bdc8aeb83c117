//! `spinrate loadtest`: a bounded burst of concurrent uploads and status polls against a running
//! `spinrate serve` on this machine, then a wait for every accepted job. Prints accepted and
//! rejected counts, jobs completed, POST/GET latency percentiles and clips per second, and
//! checks the service's promise: nothing accepted is lost, and every refusal is a 503 with
//! Retry-After.

use std::collections::{BTreeMap, HashMap};
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use reqwest::multipart::{Form, Part};
use reqwest::{StatusCode, Url};
use serde_json::Value;
use tokio::sync::Mutex;

const MAX_UPLOADS: usize = 10_000;
const MAX_CONCURRENCY: usize = 256;
const MAX_POLLS_PER_JOB: usize = 1_000;
const POLL_INTERVAL: Duration = Duration::from_millis(100);
const DRAIN_POLL_INTERVAL: Duration = Duration::from_millis(250);

#[derive(Debug, clap::Args)]
pub struct LoadtestArgs {
    /// Base URL of the running service; loopback addresses only.
    #[arg(long, default_value = "http://127.0.0.1:8080")]
    pub url: String,
    /// The clip every upload sends (e.g. one written by `spinrate synth`).
    #[arg(long)]
    pub clip: PathBuf,
    /// Uploads to send in total (at most 10000).
    #[arg(long, default_value_t = 50)]
    pub uploads: usize,
    /// Uploads in flight at once (at most 256).
    #[arg(long, default_value_t = 8)]
    pub concurrency: usize,
    /// Status polls after each accepted upload, 100 ms apart, inside the burst (at most 1000).
    #[arg(long, default_value_t = 5)]
    pub polls_per_job: usize,
    /// Stop waiting for accepted jobs to finish after this many seconds.
    #[arg(long, default_value_t = 600.0)]
    pub timeout_secs: f64,
    /// API key sent as `Authorization: Bearer` (not needed against a `--no-auth` server).
    #[arg(long, env = "SPINRATE_API_KEY", hide_env_values = true)]
    pub api_key: Option<String>,
}

#[derive(Default)]
struct Tally {
    post_ms: Vec<f64>,
    get_ms: Vec<f64>,
    by_status: BTreeMap<u16, usize>,
    transport_errors: usize,
    rejected_without_retry_after: usize,
    accepted: Vec<String>,
}

pub fn run(args: LoadtestArgs) -> i32 {
    match check_args(&args) {
        Ok(()) => {}
        Err(message) => {
            eprintln!("spinrate loadtest: {message}");
            return 2;
        }
    }
    let clip = match std::fs::read(&args.clip) {
        Ok(bytes) => bytes::Bytes::from(bytes),
        Err(error) => {
            eprintln!("spinrate loadtest: {}: {error}", args.clip.display());
            return 2;
        }
    };
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(runtime) => runtime,
        Err(error) => {
            eprintln!("spinrate loadtest: cannot start the async runtime: {error}");
            return 1;
        }
    };
    runtime.block_on(load(args, clip))
}

fn check_args(args: &LoadtestArgs) -> Result<(), String> {
    let url = Url::parse(&args.url).map_err(|e| format!("--url {}: {e}", args.url))?;
    if url.scheme() != "http" {
        return Err("--url must be http:// (the service speaks plain HTTP)".into());
    }
    let loopback = match url.host_str() {
        Some("localhost") => true,
        Some(host) => host
            .trim_start_matches('[')
            .trim_end_matches(']')
            .parse::<IpAddr>()
            .is_ok_and(|ip| ip.is_loopback()),
        None => false,
    };
    if !loopback {
        return Err(format!(
            "--url {} is not a loopback address: the load test only targets this machine",
            args.url
        ));
    }
    if !(1..=MAX_UPLOADS).contains(&args.uploads) {
        return Err(format!("--uploads must be 1..={MAX_UPLOADS}"));
    }
    if !(1..=MAX_CONCURRENCY).contains(&args.concurrency) {
        return Err(format!("--concurrency must be 1..={MAX_CONCURRENCY}"));
    }
    if args.polls_per_job > MAX_POLLS_PER_JOB {
        return Err(format!(
            "--polls-per-job must be at most {MAX_POLLS_PER_JOB}"
        ));
    }
    if !(args.timeout_secs.is_finite() && args.timeout_secs > 0.0 && args.timeout_secs <= 3600.0) {
        return Err("--timeout-secs must be in (0, 3600]".into());
    }
    Ok(())
}

async fn load(args: LoadtestArgs, clip: bytes::Bytes) -> i32 {
    let base = args.url.trim_end_matches('/').to_owned();
    let mut headers = reqwest::header::HeaderMap::new();
    if let Some(key) = &args.api_key {
        match reqwest::header::HeaderValue::from_str(&format!("Bearer {key}")) {
            Ok(mut value) => {
                value.set_sensitive(true);
                headers.insert(reqwest::header::AUTHORIZATION, value);
            }
            Err(_) => {
                eprintln!("spinrate loadtest: --api-key is not a valid header value");
                return 2;
            }
        }
    }
    let client = match reqwest::Client::builder()
        .timeout(Duration::from_secs(120))
        .pool_max_idle_per_host(args.concurrency)
        .default_headers(headers)
        .build()
    {
        Ok(client) => client,
        Err(error) => {
            eprintln!("spinrate loadtest: {error}");
            return 1;
        }
    };
    println!(
        "spinrate loadtest: {} uploads of {} ({} bytes), concurrency {}, {} polls per job → {base}",
        args.uploads,
        args.clip.display(),
        clip.len(),
        args.concurrency,
        args.polls_per_job
    );
    let tally = Arc::new(Mutex::new(Tally::default()));
    let next = Arc::new(AtomicUsize::new(0));
    let started = Instant::now();
    let mut tasks = Vec::new();
    for _ in 0..args.concurrency {
        let (client, base, clip, tally, next) = (
            client.clone(),
            base.clone(),
            clip.clone(),
            Arc::clone(&tally),
            Arc::clone(&next),
        );
        let (uploads, polls) = (args.uploads, args.polls_per_job);
        tasks.push(tokio::spawn(async move {
            while next.fetch_add(1, Ordering::SeqCst) < uploads {
                upload_and_poll(&client, &base, &clip, polls, &tally).await;
            }
        }));
    }
    for task in tasks {
        let _ = task.await;
    }
    let burst = started.elapsed();
    let accepted = tally.lock().await.accepted.clone();
    println!(
        "burst: {} uploads in {:.2} s; waiting for {} accepted jobs…",
        args.uploads,
        burst.as_secs_f64(),
        accepted.len()
    );
    let deadline = started + Duration::from_secs_f64(args.timeout_secs);
    let finals = wait_for_jobs(&client, &base, &accepted, deadline, &tally).await;
    let elapsed = started.elapsed();
    let tally = tally.lock().await;
    report(&tally, &finals, accepted.len(), elapsed)
}

async fn upload_and_poll(
    client: &reqwest::Client,
    base: &str,
    clip: &bytes::Bytes,
    polls: usize,
    tally: &Mutex<Tally>,
) {
    let part = Part::stream_with_length(reqwest::Body::from(clip.clone()), clip.len() as u64)
        .file_name("loadtest.mp4");
    let form = Form::new().part("video", part);
    let sent = Instant::now();
    let response = client
        .post(format!("{base}/v1/jobs"))
        .multipart(form)
        .send()
        .await;
    let response = match response {
        Ok(response) => response,
        Err(_) => {
            tally.lock().await.transport_errors += 1;
            return;
        }
    };
    let status = response.status();
    let has_retry_after = response.headers().contains_key("retry-after");
    let body: Option<Value> = response.json().await.ok();
    let elapsed_ms = sent.elapsed().as_secs_f64() * 1e3;
    let id = {
        let mut tally = tally.lock().await;
        tally.post_ms.push(elapsed_ms);
        *tally.by_status.entry(status.as_u16()).or_default() += 1;
        if status == StatusCode::SERVICE_UNAVAILABLE && !has_retry_after {
            tally.rejected_without_retry_after += 1;
        }
        let id = body
            .as_ref()
            .and_then(|b| b["id"].as_str())
            .map(str::to_owned)
            .filter(|_| status == StatusCode::ACCEPTED);
        if let Some(id) = &id {
            tally.accepted.push(id.clone());
        }
        id
    };
    let Some(id) = id else {
        return;
    };
    for _ in 0..polls {
        tokio::time::sleep(POLL_INTERVAL).await;
        if timed_get(client, base, &id, None, tally).await.is_none() {
            return;
        }
    }
}

/// GET /v1/jobs/{id}, recording its latency; the job (None on 304 or failure) and the ETag.
async fn timed_get(
    client: &reqwest::Client,
    base: &str,
    id: &str,
    etag: Option<&str>,
    tally: &Mutex<Tally>,
) -> Option<(StatusCode, Option<Value>, Option<String>)> {
    let mut request = client.get(format!("{base}/v1/jobs/{id}"));
    if let Some(etag) = etag {
        request = request.header("If-None-Match", etag);
    }
    let sent = Instant::now();
    let response = match request.send().await {
        Ok(response) => response,
        Err(_) => {
            tally.lock().await.transport_errors += 1;
            return None;
        }
    };
    let status = response.status();
    let etag = response
        .headers()
        .get("etag")
        .and_then(|v| v.to_str().ok())
        .map(str::to_owned);
    let body = if status == StatusCode::OK {
        response.json::<Value>().await.ok()
    } else {
        None
    };
    tally
        .lock()
        .await
        .get_ms
        .push(sent.elapsed().as_secs_f64() * 1e3);
    Some((status, body, etag))
}

/// Final state of each accepted job: its status, `lost` (404) or `unfinished` at the deadline.
async fn wait_for_jobs(
    client: &reqwest::Client,
    base: &str,
    ids: &[String],
    deadline: Instant,
    tally: &Mutex<Tally>,
) -> HashMap<String, String> {
    let mut finals = HashMap::new();
    let mut etags: HashMap<String, String> = HashMap::new();
    while finals.len() < ids.len() && Instant::now() < deadline {
        let pending: Vec<&String> = ids.iter().filter(|id| !finals.contains_key(*id)).collect();
        for id in pending {
            let Some((status, body, etag)) =
                timed_get(client, base, id, etags.get(id).map(String::as_str), tally).await
            else {
                continue;
            };
            if status == StatusCode::NOT_FOUND {
                finals.insert(id.clone(), "lost".to_owned());
                continue;
            }
            if let Some(etag) = etag {
                etags.insert(id.clone(), etag);
            }
            let job_status = body.as_ref().and_then(|b| b["status"].as_str());
            if let Some(done @ ("succeeded" | "failed" | "canceled")) = job_status {
                finals.insert(id.clone(), done.to_owned());
            }
        }
        if finals.len() == ids.len() {
            break;
        }
        tokio::time::sleep(DRAIN_POLL_INTERVAL).await;
    }
    for id in ids {
        finals
            .entry(id.clone())
            .or_insert_with(|| "unfinished".to_owned());
    }
    finals
}

/// Nearest-rank percentile `p` in 0..=100; NaN when there are no samples.
fn percentile(sorted: &[f64], p: f64) -> f64 {
    crate::engine::stats::nearest_rank(sorted, p / 100.0).unwrap_or(f64::NAN)
}

fn latency_line(label: &str, samples: &[f64]) -> String {
    let mut sorted = samples.to_vec();
    sorted.sort_by(f64::total_cmp);
    format!(
        "{label}: p50 {:.1} ms, p99 {:.1} ms, max {:.1} ms (n={})",
        percentile(&sorted, 50.0),
        percentile(&sorted, 99.0),
        sorted.last().copied().unwrap_or(f64::NAN),
        sorted.len()
    )
}

fn report(
    tally: &Tally,
    finals: &HashMap<String, String>,
    accepted: usize,
    elapsed: Duration,
) -> i32 {
    let rejected: usize = tally
        .by_status
        .iter()
        .filter(|(status, _)| **status != 202)
        .map(|(_, n)| n)
        .sum();
    let by_status: Vec<String> = tally
        .by_status
        .iter()
        .filter(|(status, _)| **status != 202)
        .map(|(status, n)| format!("{status}×{n}"))
        .collect();
    println!(
        "uploads: {accepted} accepted (202), {rejected} rejected [{}], {} transport errors",
        by_status.join(", "),
        tally.transport_errors
    );
    let mut outcomes: BTreeMap<&str, usize> = BTreeMap::new();
    for state in finals.values() {
        *outcomes.entry(state.as_str()).or_default() += 1;
    }
    let count = |state: &str| outcomes.get(state).copied().unwrap_or(0);
    let completed = count("succeeded") + count("failed") + count("canceled");
    println!(
        "jobs: {completed} of {accepted} completed ({} succeeded, {} failed, {} canceled), {} unfinished, {} lost",
        count("succeeded"),
        count("failed"),
        count("canceled"),
        count("unfinished"),
        count("lost")
    );
    println!("{}", latency_line("POST /v1/jobs", &tally.post_ms));
    println!("{}", latency_line("GET /v1/jobs/{id}", &tally.get_ms));
    let seconds = elapsed.as_secs_f64();
    println!(
        "throughput: {completed} clips in {seconds:.2} s = {:.2} clips/s",
        completed as f64 / seconds
    );
    let non_503 = rejected - tally.by_status.get(&503).copied().unwrap_or(0);
    let mut problems = Vec::new();
    let mut check = |n: usize, what: &str| {
        if n > 0 {
            problems.push(format!("{n} {what}"));
        }
    };
    check(
        count("lost") + count("unfinished"),
        "accepted jobs lost or unfinished",
    );
    check(non_503, "rejections were not 503");
    check(
        tally.rejected_without_retry_after,
        "503s without Retry-After",
    );
    check(tally.transport_errors, "transport errors");
    if problems.is_empty() {
        println!("check: nothing accepted was lost; every rejection was a 503 with Retry-After");
        0
    } else {
        println!("check FAILED: {}", problems.join("; "));
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(url: &str) -> LoadtestArgs {
        LoadtestArgs {
            url: url.into(),
            clip: PathBuf::from("clip.mp4"),
            uploads: 10,
            concurrency: 2,
            polls_per_job: 1,
            timeout_secs: 10.0,
            api_key: None,
        }
    }

    #[test]
    fn only_loopback_targets_are_accepted() {
        for url in [
            "http://127.0.0.1:8080",
            "http://localhost:1",
            "http://[::1]:8080",
            "http://127.3.2.1",
        ] {
            assert_eq!(check_args(&args(url)), Ok(()), "{url}");
        }
        for url in [
            "http://10.0.0.1:8080",
            "http://example.com",
            "https://127.0.0.1",
            "http://192.168.1.2",
        ] {
            assert!(check_args(&args(url)).is_err(), "{url}");
        }
    }

    #[test]
    fn nearest_rank_percentiles() {
        let sorted: Vec<f64> = (1..=100).map(f64::from).collect();
        assert_eq!(percentile(&sorted, 50.0), 50.0);
        assert_eq!(percentile(&sorted, 99.0), 99.0);
        assert_eq!(percentile(&[3.0], 99.0), 3.0);
    }
}

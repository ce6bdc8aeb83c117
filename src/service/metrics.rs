//! Counters and histograms for `/metrics`, written out in the Prometheus text format
//! (version 0.0.4) by hand: a few families do not need a metrics framework.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use super::worker::{FinishedJob, JobHook, JobOutcome};

const HTTP_BUCKETS: &[f64] = &[0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 10.0];
const JOB_BUCKETS: &[f64] = &[0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0];
/// Weight of the newest job in the running mean used for Retry-After.
const MEAN_WEIGHT: f64 = 0.2;
/// Assumed job duration before any job has finished.
const INITIAL_MEAN_JOB_SECS: f64 = 2.0;

#[derive(Debug, Clone)]
struct Histogram {
    bounds: &'static [f64],
    counts: Vec<u64>,
    sum: f64,
    count: u64,
}

impl Histogram {
    fn new(bounds: &'static [f64]) -> Self {
        Self {
            bounds,
            counts: vec![0; bounds.len()],
            sum: 0.0,
            count: 0,
        }
    }

    fn observe(&mut self, value: f64) {
        for (bound, count) in self.bounds.iter().zip(&mut self.counts) {
            if value <= *bound {
                *count += 1;
            }
        }
        self.sum += value;
        self.count += 1;
    }

    fn write(&self, out: &mut String, name: &str, labels: &str) {
        let sep = if labels.is_empty() { "" } else { "," };
        for (bound, count) in self.bounds.iter().zip(&self.counts) {
            let _ = writeln!(out, "{name}_bucket{{{labels}{sep}le=\"{bound}\"}} {count}");
        }
        let _ = writeln!(
            out,
            "{name}_bucket{{{labels}{sep}le=\"+Inf\"}} {}",
            self.count
        );
        let braces = if labels.is_empty() {
            String::new()
        } else {
            format!("{{{labels}}}")
        };
        let _ = writeln!(out, "{name}_sum{braces} {}", self.sum);
        let _ = writeln!(out, "{name}_count{braces} {}", self.count);
    }
}

struct Families {
    requests: BTreeMap<(String, String, u16), u64>,
    request_seconds: BTreeMap<String, Histogram>,
    job_seconds: Histogram,
    jobs_finished: BTreeMap<&'static str, u64>,
    job_failures: BTreeMap<String, u64>,
    uploads_rejected: BTreeMap<String, u64>,
    mean_job_secs: f64,
    /// When the last job finished, and a running mean of the time between finishes.
    last_finish: Option<Instant>,
    mean_finish_gap_secs: Option<f64>,
}

/// Instantaneous values read when `/metrics` is scraped.
pub struct Gauges {
    /// Jobs queued in the store, whichever process accepted them.
    pub queue_depth: usize,
    pub queue_capacity: usize,
    /// Jobs this process measures now.
    pub jobs_running: usize,
    /// Jobs any process measures now.
    pub jobs_running_anywhere: usize,
    /// How long the oldest queued job has waited.
    pub oldest_queued_age: Duration,
    pub workers_configured: usize,
    pub workers_alive: usize,
    pub connections_open: usize,
    pub connections_limit: usize,
    pub uploads_receiving: usize,
    pub log_lines_dropped: u64,
}

pub struct Metrics {
    families: Mutex<Families>,
}

impl Default for Metrics {
    fn default() -> Self {
        Self {
            families: Mutex::new(Families {
                requests: BTreeMap::new(),
                request_seconds: BTreeMap::new(),
                job_seconds: Histogram::new(JOB_BUCKETS),
                jobs_finished: BTreeMap::new(),
                job_failures: BTreeMap::new(),
                uploads_rejected: BTreeMap::new(),
                mean_job_secs: INITIAL_MEAN_JOB_SECS,
                last_finish: None,
                mean_finish_gap_secs: None,
            }),
        }
    }
}

impl Metrics {
    fn lock(&self) -> std::sync::MutexGuard<'_, Families> {
        self.families.lock().expect("metrics lock")
    }

    /// One answered request; `route` is the matched route template (`/v1/jobs/{id}`).
    pub fn record_request(&self, route: &str, method: &str, status: u16, elapsed: Duration) {
        let mut families = self.lock();
        *families
            .requests
            .entry((route.to_owned(), method.to_owned(), status))
            .or_default() += 1;
        families
            .request_seconds
            .entry(route.to_owned())
            .or_insert_with(|| Histogram::new(HTTP_BUCKETS))
            .observe(elapsed.as_secs_f64());
    }

    /// An upload refused with this error code.
    pub fn record_rejection(&self, code: &str) {
        *self
            .lock()
            .uploads_rejected
            .entry(code.to_owned())
            .or_default() += 1;
    }

    /// A running mean of job durations.
    pub fn mean_job_duration(&self) -> Duration {
        Duration::from_secs_f64(self.lock().mean_job_secs)
    }

    /// When a full queue will likely have room again: a slot frees each time a worker takes
    /// the next job, so this is the queue's drain rate, the time between finishes (gaps longer
    /// than a job are idle time and count as one job), or before any, a job's time shared
    /// among the workers.
    pub fn time_to_free_slot(&self, workers: usize) -> Duration {
        let families = self.lock();
        let seconds = families
            .mean_finish_gap_secs
            .unwrap_or(families.mean_job_secs / workers.max(1) as f64);
        Duration::from_secs_f64(seconds)
    }

    pub fn render(&self, gauges: &Gauges) -> String {
        let families = self.lock();
        let mut out = String::new();
        family(
            &mut out,
            "spinrate_http_requests_total",
            "counter",
            "HTTP requests answered, by route template, method and status.",
        );
        for ((route, method, status), count) in &families.requests {
            let _ = writeln!(
                out,
                "spinrate_http_requests_total{{route=\"{}\",method=\"{}\",status=\"{status}\"}} {count}",
                escape(route),
                escape(method)
            );
        }
        family(
            &mut out,
            "spinrate_http_request_duration_seconds",
            "histogram",
            "Time to answer HTTP requests, by route template.",
        );
        for (route, histogram) in &families.request_seconds {
            histogram.write(
                &mut out,
                "spinrate_http_request_duration_seconds",
                &format!("route=\"{}\"", escape(route)),
            );
        }
        let gauge_lines: [(&str, &str, usize); 9] = [
            (
                "spinrate_queue_depth",
                "Jobs waiting for a worker (the shared queue: every process's uploads).",
                gauges.queue_depth,
            ),
            (
                "spinrate_jobs_running_total_processes",
                "Jobs being measured now by any worker process.",
                gauges.jobs_running_anywhere,
            ),
            (
                "spinrate_queue_capacity",
                "Jobs that may wait before uploads are refused with 503.",
                gauges.queue_capacity,
            ),
            (
                "spinrate_jobs_running",
                "Jobs being measured now by this process.",
                gauges.jobs_running,
            ),
            (
                "spinrate_workers_configured",
                "Measurement worker threads configured.",
                gauges.workers_configured,
            ),
            (
                "spinrate_workers_alive",
                "Measurement worker threads taking jobs.",
                gauges.workers_alive,
            ),
            (
                "spinrate_http_connections_open",
                "HTTP connections open now.",
                gauges.connections_open,
            ),
            (
                "spinrate_http_connections_limit",
                "HTTP connections served at once at most (--max-connections).",
                gauges.connections_limit,
            ),
            (
                "spinrate_uploads_receiving",
                "Uploads whose body is being received now.",
                gauges.uploads_receiving,
            ),
        ];
        for (name, help, value) in gauge_lines {
            family(&mut out, name, "gauge", help);
            let _ = writeln!(out, "{name} {value}");
        }
        family(
            &mut out,
            "spinrate_queue_oldest_age_seconds",
            "gauge",
            "How long the oldest queued job has waited for a worker (0 when none waits).",
        );
        let _ = writeln!(
            out,
            "spinrate_queue_oldest_age_seconds {:.3}",
            gauges.oldest_queued_age.as_secs_f64()
        );
        family(
            &mut out,
            "spinrate_log_lines_dropped_total",
            "counter",
            "Log lines that could not be written (a full or closed stderr) and were dropped.",
        );
        let _ = writeln!(
            out,
            "spinrate_log_lines_dropped_total {}",
            gauges.log_lines_dropped
        );
        family(
            &mut out,
            "spinrate_job_duration_seconds",
            "histogram",
            "Wall time of finished measurements.",
        );
        families
            .job_seconds
            .write(&mut out, "spinrate_job_duration_seconds", "");
        family(
            &mut out,
            "spinrate_jobs_finished_total",
            "counter",
            "Jobs that reached a final state, by status.",
        );
        for (status, count) in &families.jobs_finished {
            let _ = writeln!(
                out,
                "spinrate_jobs_finished_total{{status=\"{status}\"}} {count}"
            );
        }
        family(
            &mut out,
            "spinrate_job_failures_total",
            "counter",
            "Failed jobs, by error code.",
        );
        for (code, count) in &families.job_failures {
            let _ = writeln!(
                out,
                "spinrate_job_failures_total{{code=\"{}\"}} {count}",
                escape(code)
            );
        }
        family(
            &mut out,
            "spinrate_uploads_rejected_total",
            "counter",
            "Uploads refused, by error code.",
        );
        for (code, count) in &families.uploads_rejected {
            let _ = writeln!(
                out,
                "spinrate_uploads_rejected_total{{code=\"{}\"}} {count}",
                escape(code)
            );
        }
        out
    }
}

/// Job figures come from the worker's finish hook, like any other observer of finished jobs.
impl JobHook for Metrics {
    fn on_job_finished(&self, job: &FinishedJob<'_>) {
        let seconds = job.duration.as_secs_f64();
        let mut families = self.lock();
        families.job_seconds.observe(seconds);
        families.mean_job_secs =
            (1.0 - MEAN_WEIGHT) * families.mean_job_secs + MEAN_WEIGHT * seconds;
        let now = Instant::now();
        if let Some(last) = families.last_finish.replace(now) {
            let gap = (now - last).as_secs_f64().min(families.mean_job_secs);
            let mean = families
                .mean_finish_gap_secs
                .map_or(gap, |mean| (1.0 - MEAN_WEIGHT) * mean + MEAN_WEIGHT * gap);
            families.mean_finish_gap_secs = Some(mean);
        }
        let status = match job.outcome {
            JobOutcome::Succeeded(_) => "succeeded",
            JobOutcome::Failed(error) => {
                *families.job_failures.entry(error.code.clone()).or_default() += 1;
                "failed"
            }
            JobOutcome::Canceled => "canceled",
        };
        *families.jobs_finished.entry(status).or_default() += 1;
    }
}

fn family(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}");
    let _ = writeln!(out, "# TYPE {name} {kind}");
}

/// Label values escape backslash, double quote and newline.
fn escape(value: &str) -> String {
    value
        .replace('\\', "\\\\")
        .replace('"', "\\\"")
        .replace('\n', "\\n")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn before_any_job_finished_a_slot_is_expected_after_a_job_shared_among_the_workers() {
        let metrics = Metrics::default();
        let job = Duration::from_secs_f64(INITIAL_MEAN_JOB_SECS);
        assert_eq!(metrics.time_to_free_slot(2), job / 2);
        assert_eq!(metrics.time_to_free_slot(0), job);
    }

    #[test]
    fn exposition_has_counters_gauges_and_cumulative_buckets() {
        let metrics = Metrics::default();
        metrics.record_request("/v1/jobs/{id}", "GET", 200, Duration::from_millis(3));
        metrics.record_request("/v1/jobs/{id}", "GET", 200, Duration::from_millis(30));
        metrics.record_rejection("queue_full");
        let text = metrics.render(&Gauges {
            queue_depth: 3,
            queue_capacity: 8,
            jobs_running: 1,
            jobs_running_anywhere: 4,
            oldest_queued_age: Duration::from_millis(2500),
            workers_configured: 2,
            workers_alive: 2,
            connections_open: 5,
            connections_limit: 256,
            uploads_receiving: 1,
            log_lines_dropped: 4,
        });
        assert!(text.contains(
            "spinrate_http_requests_total{route=\"/v1/jobs/{id}\",method=\"GET\",status=\"200\"} 2"
        ));
        assert!(text.contains(
            "spinrate_http_request_duration_seconds_bucket{route=\"/v1/jobs/{id}\",le=\"0.005\"} 1"
        ));
        assert!(text.contains(
            "spinrate_http_request_duration_seconds_bucket{route=\"/v1/jobs/{id}\",le=\"+Inf\"} 2"
        ));
        assert!(text.contains("spinrate_queue_depth 3\n"));
        assert!(text.contains("spinrate_jobs_running_total_processes 4\n"));
        assert!(text.contains("spinrate_queue_oldest_age_seconds 2.500\n"));
        assert!(text.contains("spinrate_http_connections_open 5\n"));
        assert!(text.contains("spinrate_uploads_receiving 1\n"));
        assert!(text.contains("spinrate_log_lines_dropped_total 4\n"));
        assert!(text.contains("spinrate_uploads_rejected_total{code=\"queue_full\"} 1"));
        assert!(text.contains("# TYPE spinrate_job_duration_seconds histogram"));
        assert_eq!(escape("a\"b\\c\nd"), "a\\\"b\\\\c\\nd");
    }
}

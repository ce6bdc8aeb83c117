//! `spinrate serve` configuration: flags with environment-variable fallbacks, validated once
//! into a [`Config`] the rest of the service trusts.

use std::path::PathBuf;
use std::time::Duration;

use super::access::AuthMode;
use super::backends::{Backend, BackendArgs, Leases};
use crate::engine::memory::measurement_memory;
use crate::engine::onnx_flow::TrackerChoice;
use crate::engine::{ClipInfo, DecodeLimits};

/// Log line format on stderr.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    Text,
    Json,
}

/// `spinrate serve` flags. Every flag can also be set by the environment variable named in
/// its help; a flag wins over the variable.
#[derive(Debug, Clone, clap::Args)]
pub struct ServeArgs {
    /// Address to listen on. Port 0 picks a free port; the first line on stdout is always
    /// `listening on ADDR` with the real address.
    #[arg(long, env = "SPINRATE_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: String,

    /// Directory holding the SQLite database, uploaded clips and per-job artifacts; with
    /// --database-url, only this process's scratch space (uploads being received, clips being
    /// measured), which no other process may share.
    #[arg(long, env = "SPINRATE_DATA_DIR", default_value = "./data")]
    pub data_dir: PathBuf,

    #[command(flatten)]
    pub backend: BackendArgs,

    /// Measurement worker threads [default: number of CPU cores]. 0 accepts and stores jobs
    /// without running them: an API-only process in front of `spinrate worker` processes, or
    /// ingest-only while the machine is being serviced.
    #[arg(long, env = "SPINRATE_WORKERS")]
    pub workers: Option<usize>,

    /// Jobs that may wait for a worker; uploads beyond it get 503 with Retry-After.
    #[arg(long, env = "SPINRATE_QUEUE_CAPACITY", default_value_t = DEFAULT_QUEUE_CAPACITY)]
    pub queue_capacity: usize,

    /// Largest accepted video part, in bytes; bigger uploads get 413.
    #[arg(long, env = "SPINRATE_MAX_UPLOAD_BYTES", default_value_t = DEFAULT_MAX_UPLOAD_BYTES)]
    pub max_upload_bytes: u64,

    /// Wall-clock limit for one measurement, in seconds; past it the job fails with
    /// `job_timeout`.
    #[arg(long, env = "SPINRATE_JOB_TIMEOUT_SECS", default_value_t = DEFAULT_JOB_TIMEOUT_SECS)]
    pub job_timeout_secs: f64,

    /// On SIGTERM/SIGINT, how long running jobs may take to finish before they are stopped
    /// and put back in the queue for the next start, in seconds.
    #[arg(long, env = "SPINRATE_SHUTDOWN_GRACE_SECS", default_value_t = DEFAULT_SHUTDOWN_GRACE_SECS)]
    pub shutdown_grace_secs: f64,

    /// Starts a job may have: one abandoned after this many (its process stopped or crashed
    /// during each, found at start-up or by its lapsed lease) fails with `retries_exhausted`
    /// instead of running again.
    #[arg(long, env = "SPINRATE_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: u32,

    /// Longest accepted clip, in seconds.
    #[arg(long, env = "SPINRATE_MAX_CLIP_SECONDS", default_value_t = DecodeLimits::default().max_duration_s)]
    pub max_clip_seconds: f64,

    /// Most frames in an accepted clip.
    #[arg(long, env = "SPINRATE_MAX_FRAMES", default_value_t = DecodeLimits::default().max_frames)]
    pub max_frames: usize,

    /// Largest accepted picture, width × height in pixels.
    #[arg(long, env = "SPINRATE_MAX_PIXELS", default_value_t = DecodeLimits::default().max_pixels)]
    pub max_pixels: u64,

    /// Memory one measurement may use: a clip whose estimate (from its picture size, worked
    /// out before decoding) exceeds it is refused at upload with `clip_too_demanding`. Bytes,
    /// or with a unit: `800MB`, `512MiB`, `1GiB`.
    #[arg(long, env = "SPINRATE_MAX_JOB_MEMORY", value_name = "BYTES",
          default_value = DEFAULT_MAX_JOB_MEMORY_TEXT, value_parser = parse_bytes)]
    pub max_job_memory: u64,

    /// Log format on stderr (the level comes from RUST_LOG, default `info`).
    #[arg(long, env = "SPINRATE_LOG_FORMAT", value_enum, default_value_t = LogFormat::Text)]
    pub log_format: LogFormat,

    /// The point tracker every worker uses; built (library and model loaded) before the
    /// port is bound, so a broken setup fails start-up rather than every job.
    #[command(flatten)]
    pub tracker: TrackerChoice,

    /// Serve without API keys: every caller sees and may cancel every job. Only allowed when
    /// listening on a loopback address; otherwise create keys with `spinrate keys create`.
    #[arg(long, env = "SPINRATE_NO_AUTH")]
    pub no_auth: bool,

    #[command(flatten)]
    pub http: HttpArgs,
}

/// How long a client may take, and how many may be served at once: a slow or stalled client
/// is cut off, and never holds more than its share of sockets, files and queue slots.
#[derive(Debug, Clone, clap::Args)]
pub struct HttpArgs {
    /// Time a connection may take to send a request's headers, counted from when it opens
    /// or its previous response was sent, so it also closes connections idle between
    /// requests (keep-alive), in seconds.
    #[arg(long, env = "SPINRATE_HEADER_TIMEOUT_SECS", default_value_t = 10.0)]
    pub header_timeout_secs: f64,

    /// Longest pause while a request body is being received, in seconds; past it the upload
    /// is dropped (its partial file deleted) with 408 `body_timeout`.
    #[arg(long, env = "SPINRATE_BODY_IDLE_TIMEOUT_SECS", default_value_t = 20.0)]
    pub body_idle_timeout_secs: f64,

    /// Whole-request limit for an upload (receiving, probing, storing), in seconds.
    #[arg(long, env = "SPINRATE_UPLOAD_TIMEOUT_SECS", default_value_t = 600.0)]
    pub upload_timeout_secs: f64,

    /// Whole-request limit for every other request, in seconds.
    #[arg(long, env = "SPINRATE_REQUEST_TIMEOUT_SECS", default_value_t = 30.0)]
    pub request_timeout_secs: f64,

    /// Open connections at most; more wait in the listen backlog [default: a quarter of the
    /// process's file-descriptor limit, at most 1024].
    #[arg(long, env = "SPINRATE_MAX_CONNECTIONS")]
    pub max_connections: Option<usize>,

    /// Uploads being received at once; one more gets 503 `too_many_uploads` before its body
    /// is read.
    #[arg(long, env = "SPINRATE_MAX_CONCURRENT_UPLOADS", default_value_t = DEFAULT_CONCURRENT_UPLOADS)]
    pub max_concurrent_uploads: usize,
}

/// The validated [`HttpArgs`].
#[derive(Debug, Clone, Copy)]
pub struct HttpLimits {
    pub header_timeout: Duration,
    pub body_idle_timeout: Duration,
    pub upload_timeout: Duration,
    pub request_timeout: Duration,
    pub max_connections: usize,
    pub max_concurrent_uploads: usize,
}

impl Default for HttpLimits {
    fn default() -> Self {
        Self {
            header_timeout: Duration::from_secs(10),
            body_idle_timeout: Duration::from_secs(20),
            upload_timeout: Duration::from_secs(600),
            request_timeout: Duration::from_secs(30),
            max_connections: default_max_connections(),
            max_concurrent_uploads: DEFAULT_CONCURRENT_UPLOADS,
        }
    }
}

impl HttpLimits {
    fn parse(args: HttpArgs) -> Result<Self, String> {
        let seconds = parse_seconds;
        let max_connections = args.max_connections.unwrap_or_else(default_max_connections);
        if max_connections == 0 {
            return Err("--max-connections must be at least 1".into());
        }
        if args.max_concurrent_uploads == 0 {
            return Err("--max-concurrent-uploads must be at least 1".into());
        }
        Ok(Self {
            header_timeout: seconds(args.header_timeout_secs, "header-timeout-secs")?,
            body_idle_timeout: seconds(args.body_idle_timeout_secs, "body-idle-timeout-secs")?,
            upload_timeout: seconds(args.upload_timeout_secs, "upload-timeout-secs")?,
            request_timeout: seconds(args.request_timeout_secs, "request-timeout-secs")?,
            max_connections,
            max_concurrent_uploads: args.max_concurrent_uploads,
        })
    }
}

const DEFAULT_CONCURRENT_UPLOADS: usize = 16;

/// Keys unless `--no-auth`, which only a loopback address may have: anyone who can reach a
/// server run open can read and cancel every job.
fn auth_mode(no_auth: bool, listen: &str) -> Result<AuthMode, String> {
    if !no_auth {
        return Ok(AuthMode::Keys);
    }
    if is_loopback(listen) {
        Ok(AuthMode::Open)
    } else {
        Err(format!(
            "--no-auth is only allowed on a loopback address, not --listen {listen}; create an \
             API key with `spinrate keys create --name NAME --admin --data-dir DIR` instead"
        ))
    }
}

fn is_loopback(listen: &str) -> bool {
    if let Ok(addr) = listen.parse::<std::net::SocketAddr>() {
        return addr.ip().is_loopback();
    }
    listen
        .rsplit_once(':')
        .is_some_and(|(host, _)| host.eq_ignore_ascii_case("localhost"))
}

/// A flag's seconds: positive, finite and at most a week.
fn parse_seconds(value: f64, flag: &str) -> Result<Duration, String> {
    if value.is_finite() && value > 0.0 && value <= 7.0 * 24.0 * 3600.0 {
        Ok(Duration::from_secs_f64(value))
    } else {
        Err(format!(
            "--{flag} {value} must be a positive number of seconds (at most a week)"
        ))
    }
}

/// Each connection is a descriptor, and an upload one more (its file in `tmp/`); the database,
/// clips being measured and the runtime need the rest.
fn default_max_connections() -> usize {
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit fills the struct it is given.
    let known = unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } == 0;
    let descriptors = if known { limit.rlim_cur } else { 1024 };
    usize::try_from(descriptors / 4)
        .unwrap_or(1024)
        .clamp(16, 1024)
}

/// The validated configuration.
#[derive(Debug, Clone)]
pub struct Config {
    pub listen: String,
    pub data_dir: PathBuf,
    pub workers: usize,
    pub queue_capacity: usize,
    pub max_upload_bytes: u64,
    pub job_timeout: Duration,
    pub shutdown_grace: Duration,
    pub max_attempts: u32,
    pub limits: DecodeLimits,
    /// Bytes one measurement may use (see [`measurement_memory`]).
    pub max_job_memory: u64,
    pub log_format: LogFormat,
    pub http: HttpLimits,
    pub auth: AuthMode,
    pub backend: Backend,
    pub leases: Leases,
}

impl Config {
    /// Checks the flags; the message names the offending flag.
    pub fn parse(args: ServeArgs) -> Result<Self, String> {
        let seconds = parse_seconds;
        if args.queue_capacity == 0 {
            return Err("--queue-capacity must be at least 1".into());
        }
        if args.max_upload_bytes == 0 {
            return Err("--max-upload-bytes must be at least 1".into());
        }
        if args.max_attempts == 0 {
            return Err("--max-attempts must be at least 1".into());
        }
        if args.max_frames == 0 {
            return Err("--max-frames must be at least 1".into());
        }
        if args.max_pixels == 0 {
            return Err("--max-pixels must be at least 1".into());
        }
        check_job_memory(args.max_job_memory)?;
        let max_clip = seconds(args.max_clip_seconds, "max-clip-seconds")?;
        let workers = args.workers.unwrap_or_else(default_workers);
        let (backend, leases) = args.backend.parse()?;
        Ok(Self {
            backend,
            leases,
            data_dir: args.data_dir,
            workers,
            queue_capacity: args.queue_capacity,
            max_upload_bytes: args.max_upload_bytes,
            job_timeout: seconds(args.job_timeout_secs, "job-timeout-secs")?,
            shutdown_grace: seconds(args.shutdown_grace_secs, "shutdown-grace-secs")?,
            max_attempts: args.max_attempts,
            limits: DecodeLimits {
                max_duration_s: max_clip.as_secs_f64(),
                max_frames: args.max_frames,
                max_pixels: args.max_pixels,
            },
            max_job_memory: args.max_job_memory,
            log_format: args.log_format,
            http: HttpLimits::parse(args.http)?,
            auth: auth_mode(args.no_auth, &args.listen)?,
            listen: args.listen,
        })
    }

    /// The defaults with another data directory and listen address (what tests start from),
    /// served open ([`AuthMode::Open`]: tests listen on loopback; `spinrate serve` needs keys
    /// unless given `--no-auth`). Unlike the flags, it reads no environment variables.
    pub fn new(data_dir: impl Into<PathBuf>, listen: &str) -> Self {
        Self {
            listen: listen.to_owned(),
            data_dir: data_dir.into(),
            workers: default_workers(),
            queue_capacity: DEFAULT_QUEUE_CAPACITY,
            max_upload_bytes: DEFAULT_MAX_UPLOAD_BYTES,
            job_timeout: Duration::from_secs_f64(DEFAULT_JOB_TIMEOUT_SECS),
            shutdown_grace: Duration::from_secs_f64(DEFAULT_SHUTDOWN_GRACE_SECS),
            max_attempts: 3,
            limits: DecodeLimits::default(),
            max_job_memory: DEFAULT_MAX_JOB_MEMORY,
            log_format: LogFormat::Text,
            http: HttpLimits::default(),
            auth: AuthMode::Open,
            backend: Backend::Local,
            leases: Leases::default(),
        }
    }
}

const DEFAULT_QUEUE_CAPACITY: usize = 64;
const DEFAULT_MAX_UPLOAD_BYTES: u64 = 200 * 1024 * 1024;
const DEFAULT_JOB_TIMEOUT_SECS: f64 = 300.0;
const DEFAULT_SHUTDOWN_GRACE_SECS: f64 = 30.0;
const DEFAULT_MAX_JOB_MEMORY: u64 = 768 * MIB;
const DEFAULT_MAX_JOB_MEMORY_TEXT: &str = "768MiB";
const MIB: u64 = 1 << 20;

pub(super) fn default_workers() -> usize {
    std::thread::available_parallelism().map_or(1, std::num::NonZeroUsize::get)
}

/// A budget below what the smallest clip needs would refuse every upload: most likely a
/// unit left off (`768` is bytes, not MiB), so it is refused at start-up instead.
fn check_job_memory(budget: u64) -> Result<(), String> {
    let smallest = ClipInfo {
        width: 1,
        height: 1,
        frame_count: 1,
        ..ClipInfo::default()
    };
    let floor = measurement_memory(&smallest).total;
    if budget < floor {
        return Err(format!(
            "--max-job-memory {budget} bytes is less than any measurement needs (at least {:.1} \
             MiB); give a unit, e.g. 768MiB",
            floor as f64 / MIB as f64
        ));
    }
    Ok(())
}

/// A byte count, plain (`805306368`) or with a unit: decimal `KB`, `MB`, `GB`, `TB` or binary
/// `KiB`, `MiB`, `GiB`, `TiB` (any case, a space allowed before the unit).
fn parse_bytes(text: &str) -> Result<u64, String> {
    let text = text.trim();
    let digits = text
        .find(|c: char| !c.is_ascii_digit())
        .unwrap_or(text.len());
    let (number, unit) = text.split_at(digits);
    let number: u64 = number
        .parse()
        .map_err(|_| format!("{text:?} is not a whole number of bytes (e.g. 512MiB, 1GiB)"))?;
    let scale: u64 = match unit.trim().to_ascii_lowercase().as_str() {
        "" | "b" => 1,
        "kb" => 1_000,
        "mb" => 1_000_000,
        "gb" => 1_000_000_000,
        "tb" => 1_000_000_000_000,
        "kib" => 1 << 10,
        "mib" => 1 << 20,
        "gib" => 1 << 30,
        "tib" => 1 << 40,
        other => {
            return Err(format!(
                "{text:?}: unknown unit {other:?}; give a whole number with B, KB, MB, GB, TB, \
                 KiB, MiB, GiB or TiB"
            ));
        }
    };
    number
        .checked_mul(scale)
        .ok_or_else(|| format!("{text:?} is more bytes than fit in 64 bits"))
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Serve {
        #[command(flatten)]
        args: ServeArgs,
    }

    fn serve(flags: &[&str]) -> Result<Config, String> {
        let argv = std::iter::once("serve").chain(flags.iter().copied());
        let args = Serve::try_parse_from(argv).map_err(|e| e.to_string())?.args;
        Config::parse(args)
    }

    #[test]
    fn only_a_loopback_server_may_run_without_keys() {
        assert_eq!(serve(&[]).unwrap().auth, AuthMode::Keys);
        let open = serve(&["--no-auth", "--listen", "127.0.0.1:9000"]).unwrap();
        assert_eq!(open.auth, AuthMode::Open);
        assert_eq!(
            serve(&["--no-auth", "--listen", "[::1]:9000"])
                .unwrap()
                .auth,
            AuthMode::Open
        );
        assert_eq!(
            serve(&["--no-auth", "--listen", "localhost:9000"])
                .unwrap()
                .auth,
            AuthMode::Open
        );
        for listen in ["0.0.0.0:8080", "192.168.1.5:8080", "example.com:80"] {
            let error = serve(&["--no-auth", "--listen", listen]).unwrap_err();
            assert!(error.contains("spinrate keys create"), "{error}");
        }
        assert_eq!(
            serve(&["--listen", "0.0.0.0:8080"]).unwrap().auth,
            AuthMode::Keys
        );
    }

    #[test]
    fn byte_counts_take_decimal_and_binary_units() {
        assert_eq!(parse_bytes("805306368"), Ok(768 << 20));
        assert_eq!(parse_bytes("512MiB"), Ok(512 << 20));
        assert_eq!(parse_bytes("1GiB"), Ok(1 << 30));
        assert_eq!(parse_bytes("800MB"), Ok(800_000_000));
        assert_eq!(parse_bytes(" 2 gib "), Ok(2 << 30));
        assert_eq!(parse_bytes("10b"), Ok(10));
    }

    #[test]
    fn malformed_byte_counts_are_refused() {
        for text in ["", "MiB", "1.5GiB", "-1", "12 apples", "20000000TiB"] {
            assert!(parse_bytes(text).is_err(), "{text:?} was accepted");
        }
    }

    #[test]
    fn the_job_memory_budget_defaults_to_768_mib() {
        assert_eq!(
            parse_bytes(DEFAULT_MAX_JOB_MEMORY_TEXT),
            Ok(DEFAULT_MAX_JOB_MEMORY)
        );
        assert_eq!(serve(&[]).unwrap().max_job_memory, DEFAULT_MAX_JOB_MEMORY);
        let set = serve(&["--max-job-memory", "1GiB"]).unwrap();
        assert_eq!(set.max_job_memory, 1 << 30);
    }

    #[test]
    fn a_job_memory_budget_no_clip_fits_in_is_refused() {
        for budget in ["0", "768"] {
            let error = serve(&["--max-job-memory", budget]).unwrap_err();
            assert!(error.contains("--max-job-memory"), "{error}");
        }
        assert!(serve(&["--max-job-memory", "12 apples"]).is_err());
    }
}

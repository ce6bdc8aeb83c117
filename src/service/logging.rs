//! Log output that never takes the service down. A log line that cannot be written (stderr on
//! a full disk, a closed pipe) is dropped and counted (`spinrate_log_lines_dropped_total` in
//! `/metrics`); the standard `eprintln!`, and tracing's own report of a failed write, would
//! instead panic the thread that logged — a worker, or the server at start-up.

use std::io::{self, Write as _};
use std::sync::atomic::{AtomicU64, Ordering};

use tracing_subscriber::fmt::MakeWriter;

use super::config::LogFormat;

static DROPPED: AtomicU64 = AtomicU64::new(0);

/// Log lines dropped since the process started.
pub fn dropped_lines() -> u64 {
    DROPPED.load(Ordering::Relaxed)
}

/// Writes one line to stderr, or counts it as dropped.
pub fn stderr_line(text: &str) {
    let mut stderr = io::stderr().lock();
    if writeln!(stderr, "{text}").is_err() {
        DROPPED.fetch_add(1, Ordering::Relaxed);
    }
}

/// stderr for the log subscriber: each event arrives as one write.
struct Stderr;

impl io::Write for Stderr {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        if io::stderr().lock().write_all(buf).is_err() {
            DROPPED.fetch_add(1, Ordering::Relaxed);
        }
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        let _ = io::stderr().flush();
        Ok(())
    }
}

#[derive(Clone, Copy)]
struct MakeStderr;

impl<'a> MakeWriter<'a> for MakeStderr {
    type Writer = Stderr;

    fn make_writer(&'a self) -> Self::Writer {
        Stderr
    }
}

/// Installs the service's subscriber: level from `RUST_LOG` (default `info`), text or JSON.
pub fn init(format: LogFormat) {
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .log_internal_errors(false)
        .with_writer(MakeStderr);
    let installed = match format {
        LogFormat::Text => builder.try_init(),
        // Span fields (the job id, the request id) are on every line under "span".
        LogFormat::Json => builder
            .json()
            .with_current_span(true)
            .with_span_list(false)
            .try_init(),
    };
    if installed.is_err() {
        tracing::debug!("a log subscriber was already installed");
    }
}

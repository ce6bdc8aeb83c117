//! The HTTP service around the engine: routes, job queue and worker pool, SQLite storage.

/// `spinrate serve` flags (placeholder until the service lands).
#[derive(Debug, clap::Args)]
pub struct ServeArgs {}

pub fn run(_args: ServeArgs) -> i32 {
    eprintln!("spinrate serve: not built yet");
    2
}

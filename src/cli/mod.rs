//! The command line: `spinrate estimate`, `eval`, `bench`, `serve`, `worker`, `keys`, `loadtest`, `synth`.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod estimate;
pub mod eval;
pub mod keys;
pub mod loadtest;
pub mod scaling;
pub mod synth;

/// File extensions (lower case) taken for video files: `bench` picks them out of folders,
/// `eval` tries them after a ground-truth row's bare name.
pub(crate) const VIDEO_EXTENSIONS: [&str; 5] = ["mp4", "mov", "mkv", "webm", "avi"];

#[derive(Debug, Parser)]
#[command(
    name = "spinrate",
    version,
    about = "Measures rotation speed (RPM) from a video"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Measure one clip.
    Estimate(estimate::EstimateArgs),
    /// Measure every clip of a dataset against its ground truth.
    Eval(eval::EvalArgs),
    /// Time each stage and the bare decode of clips.
    Bench(bench::BenchArgs),
    /// Run the HTTP service.
    Serve(crate::service::ServeArgs),
    /// Run measurement workers only, taking jobs from a shared store (--database-url,
    /// --blob-store) that `serve --workers 0` processes fill; takes the same flags as serve.
    Worker(crate::service::ServeArgs),
    /// Create, list and revoke the service's API keys.
    Keys(keys::KeysArgs),
    /// Fire a bounded burst of uploads and polls at a running service on this machine.
    Loadtest(loadtest::LoadtestArgs),
    /// Write a synthetic clip of a spinning object and print its ground truth (JSON).
    Synth(synth::SynthArgs),
}

/// Runs the command line; returns the process exit code.
pub fn main() -> i32 {
    let cli = Cli::parse();
    match cli.command {
        Command::Estimate(args) => {
            init_cli_logging();
            estimate::run(args)
        }
        Command::Eval(args) => {
            init_cli_logging();
            eval::run(args)
        }
        Command::Bench(args) => {
            init_cli_logging();
            bench::run(args)
        }
        Command::Serve(args) => crate::service::run(args),
        Command::Worker(args) => crate::service::run_worker(args),
        Command::Keys(args) => keys::run(args),
        Command::Loadtest(args) => loadtest::run(args),
        Command::Synth(args) => synth::run(args),
    }
}

/// Offline commands log warnings to stderr; `RUST_LOG=spinrate=debug` shows the engine's
/// reasoning (hypotheses, scores) too. stdout stays clean for `--json`.
fn init_cli_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

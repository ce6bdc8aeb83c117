//! The command line: `spinrate estimate`, `eval`, `bench`, `serve`.

use clap::{Parser, Subcommand};

pub mod bench;
pub mod estimate;
pub mod eval;

#[derive(Debug, Parser)]
#[command(name = "spinrate", version, about = "Measures rotation speed (RPM) from a video")]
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
}

/// Runs the command line; returns the process exit code.
pub fn main() -> i32 {
    let cli = Cli::parse();
    match cli.command {
        Command::Estimate(args) => estimate::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Bench(args) => bench::run(args),
        Command::Serve(args) => crate::service::run(args),
    }
}

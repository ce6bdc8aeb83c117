//! `spinrate eval`.
#[derive(Debug, clap::Args)]
pub struct EvalArgs {}
pub fn run(_args: EvalArgs) -> i32 { 2 }

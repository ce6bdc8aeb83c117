//! `spinrate bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {}
pub fn run(_args: BenchArgs) -> i32 { 2 }

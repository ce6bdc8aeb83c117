//! `spinrate estimate`.
#[derive(Debug, clap::Args)]
pub struct EstimateArgs {}
pub fn run(_args: EstimateArgs) -> i32 { 2 }

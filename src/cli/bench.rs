//! `spinrate bench CLIP|DIR…`: wall time of each stage and of the bare decode, per clip.
//! `spinrate bench --scaling`: the synthetic scaling set against its bars (see `scaling`).
//!
//! Speed targets are checked here, by figures a person reads, never by timed tests.

use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::engine::stats::median;
use crate::engine::{Method, TimeWindow, decode};

#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("clips").required(true).args(["inputs", "scaling"])))]
pub struct BenchArgs {
    /// Clips, or folders whose video files are all benchmarked (or give --scaling).
    pub inputs: Vec<PathBuf>,
    #[arg(long, value_parser = TimeWindow::parse)]
    pub window: Option<TimeWindow>,
    #[arg(long, default_value = "fused", value_parser = Method::parse)]
    pub method: Method,
    /// Runs per clip; the fastest run is reported (the others absorb cache warm-up).
    #[arg(long, default_value_t = 1)]
    pub repeat: usize,
    /// Benchmark at most this many clips.
    #[arg(long)]
    pub limit: Option<usize>,
    /// Instead of given clips, synthesise the scaling set (720p to 2160p, 30 to 240 fps, 3 to
    /// 60 s, one spin-down) and check each measurement's time, peak memory and accuracy
    /// against the bars; exits 1 when a bar is missed.
    #[arg(long, conflicts_with_all = ["window", "method", "limit"])]
    pub scaling: bool,
    // `conflicts_with = "inputs"` rather than `requires = "scaling"`: a flag's default value
    // (false) already satisfies `requires`, and the group above leaves only --scaling.
    /// With --scaling: leave out the 60 s clip, whose synthesis alone takes minutes.
    #[arg(long, conflicts_with = "inputs")]
    pub quick: bool,
    /// With --scaling: the folder the synthetic clips are cached in
    /// [default: target/scaling-clips].
    #[arg(long, value_name = "DIR", conflicts_with = "inputs")]
    pub clips_dir: Option<PathBuf>,
}

const STAGES: [&str; 9] = [
    "decode",
    "locate",
    "track",
    "homography",
    "fit",
    "rectify",
    "angle",
    "estimate",
    "series",
];

fn collect_clips(inputs: &[PathBuf]) -> Vec<PathBuf> {
    let mut clips = Vec::new();
    for input in inputs {
        if input.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(input)
                .into_iter()
                .flatten()
                .flatten()
                .map(|e| e.path())
                .filter(|p| is_video(p))
                .collect();
            found.sort();
            clips.extend(found);
        } else {
            clips.push(input.clone());
        }
    }
    clips
}

fn is_video(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .is_some_and(|ext| super::VIDEO_EXTENSIONS.contains(&ext.as_str()))
}

/// Peak resident memory of this process so far (Linux), MiB.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

pub fn run(args: BenchArgs) -> i32 {
    if args.scaling {
        let dir = args
            .clips_dir
            .unwrap_or_else(|| PathBuf::from(super::scaling::DEFAULT_CLIPS_DIR));
        return super::scaling::run(&dir, args.quick, args.repeat);
    }
    let mut clips = collect_clips(&args.inputs);
    if let Some(limit) = args.limit {
        clips.truncate(limit);
    }
    if clips.is_empty() {
        eprintln!("error: invalid_options: no video files among the inputs");
        return 2;
    }
    let (engine, options) = super::estimate::builtin_setup(args.window, args.method);
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    println!(
        "spinrate bench: {} clips, method {:?}, {} cores, best of {}",
        clips.len(),
        args.method,
        cores,
        args.repeat.max(1)
    );
    print!("{:<16} {:>9}", "clip", "bare dec");
    for stage in STAGES {
        print!(" {stage:>10}");
    }
    println!(" {:>8} {:>7}", "total", "×decode");
    let (mut totals, mut bares, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for clip in &clips {
        let name = clip
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("?")
            .to_string();
        let mut best_bare = f64::INFINITY;
        let mut best: Option<(f64, std::collections::BTreeMap<String, f64>)> = None;
        for _ in 0..args.repeat.max(1) {
            match decode::bare_decode(clip) {
                Ok(stats) => best_bare = best_bare.min(stats.seconds * 1e3),
                Err(e) => {
                    eprintln!("{name}: bare decode failed: {}: {e}", e.code());
                    break;
                }
            }
            let started = Instant::now();
            match super::estimate::measure_offline(&engine, clip, &options) {
                Ok(m) => {
                    let wall = started.elapsed().as_secs_f64() * 1e3;
                    if best.as_ref().is_none_or(|(w, _)| wall < *w) {
                        best = Some((wall, m.timings_ms));
                    }
                }
                Err(e) => {
                    eprintln!("{name}: {}: {e}", e.code());
                    break;
                }
            }
        }
        let Some((wall, timings)) = best else {
            continue;
        };
        print!("{name:<16} {best_bare:>9.0}");
        for stage in STAGES {
            match timings.get(stage) {
                Some(ms) => print!(" {ms:>10.0}"),
                None => print!(" {:>10}", "—"),
            }
        }
        println!(" {wall:>8.0} {:>7.2}", wall / best_bare);
        totals.push(wall);
        bares.push(best_bare);
        ratios.push(wall / best_bare);
    }
    let show = |v: &[f64]| median(v).map(|m| format!("{m:.0}")).unwrap_or("—".into());
    println!(
        "\nmedian total {} ms, median bare decode {} ms, median total/decode {:.2}, max total {:.0} ms",
        show(&totals),
        show(&bares),
        median(&ratios).unwrap_or(f64::NAN),
        totals.iter().copied().fold(0.0, f64::max)
    );
    if let Some(peak) = peak_rss_mib() {
        println!("peak resident memory of this process: {peak:.0} MiB");
    }
    0
}

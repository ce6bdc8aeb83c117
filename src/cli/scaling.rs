//! `spinrate bench --scaling`: how the measurement's time, memory and accuracy scale with the
//! clip's size, frame rate and length, on synthetic clips with exact ground truth.
//!
//! Each clip is synthesised once into a cache folder and reused after. Each measurement runs
//! as a child `spinrate estimate CLIP --json`, so the peak resident memory read from `wait4`
//! is the measurement's alone, not this process's (which synthesised and decoded clips too,
//! and hands the memory back before each child starts: see [`run_estimate_child`]).
//!
//! The time bar compares the `estimate` child's wall time with the ffmpeg CLI's decode of the
//! same clip (`ffmpeg -threads 2 -i CLIP -f null -`), the issue's own "bare decode": both are
//! a process that starts, opens the file and decodes it. This binary's in-process bare decode,
//! with no process start, is printed too, and the ratio to it is reported as a stricter
//! figure that does not set the exit code.
//!
//! Exit code: 0 when every clip meets every bar, 1 when one does not, 2 when nothing could be
//! measured.

use std::collections::BTreeMap;
use std::fs;
use std::io::{self, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

use serde::Deserialize;

use crate::engine::{ProfilePoint, Status, decode};
use crate::synth::{self, Pattern, SynthSpec};

/// Where the clips are cached when `--clips-dir` is not given.
pub const DEFAULT_CLIPS_DIR: &str = "target/scaling-clips";

/// Peak resident memory one measurement may use, bytes (300 MB).
const MAX_PEAK_RSS_BYTES: f64 = 300e6;
/// Largest |measured − true| ÷ true speed, percent.
const MAX_ERROR_PCT: f64 = 0.1;

/// One clip of the scaling set: a rotating random-texture disc.
#[derive(Debug)]
struct ScalingClip {
    name: &'static str,
    width: u32,
    height: u32,
    fps: f64,
    frames: usize,
    rpm: f64,
    /// RPM per second; non-zero makes a spin-down, judged on its speed profile.
    rpm_change_per_s: f64,
    /// Left out by `--quick`: synthesising it alone takes minutes.
    slow_to_make: bool,
}

/// A steady clip that is quick to make.
const fn steady(
    name: &'static str,
    (width, height): (u32, u32),
    fps: f64,
    frames: usize,
    rpm: f64,
) -> ScalingClip {
    ScalingClip {
        name,
        width,
        height,
        fps,
        frames,
        rpm,
        rpm_change_per_s: 0.0,
        slow_to_make: false,
    }
}

/// Speeds stay well inside the sampling limit (at most 20° a frame), so every clip has one
/// right answer and the accuracy bar tests precision, not alias resolution.
const CLIPS: [ScalingClip; 8] = [
    steady("720p30-3s", (1280, 720), 30.0, 90, 100.0),
    steady("2160p30-3s", (3840, 2160), 30.0, 90, 100.0),
    steady("720p30-10s", (1280, 720), 30.0, 300, 100.0),
    steady("1080p60-10s", (1920, 1080), 60.0, 600, 300.0),
    steady("1080p30-30s", (1920, 1080), 30.0, 900, 100.0),
    steady("720p240-3s", (1280, 720), 240.0, 720, 600.0),
    ScalingClip {
        slow_to_make: true,
        ..steady("1080p60-60s", (1920, 1080), 60.0, 3600, 300.0)
    },
    ScalingClip {
        rpm_change_per_s: -6.0,
        ..steady("720p30-20s-spindown", (1280, 720), 30.0, 600, 200.0)
    },
];

impl ScalingClip {
    fn spec(&self) -> SynthSpec {
        SynthSpec {
            width: self.width,
            height: self.height,
            fps: self.fps,
            frames: self.frames,
            rpm: self.rpm,
            rpm_change_per_s: self.rpm_change_per_s,
            pattern: Pattern::RandomTexture { seed: 1 },
            ..SynthSpec::default()
        }
    }

    /// The bar on total ÷ the reference decode. A short clip's fixed costs (process start, locating
    /// the object) weigh more against its decode, so only long or high-rate clips, where the
    /// per-frame work dominates, are held to 1.5×.
    fn max_ratio(&self) -> f64 {
        if self.frames as f64 / self.fps >= 10.0 || self.fps >= 240.0 {
            1.5
        } else {
            2.0
        }
    }
}

/// The cache file's name without extension: the main parameters, to read, and a hash of the
/// whole spec, so that any other change (a seed, a default) makes a new file.
fn clip_file_stem(spec: &SynthSpec) -> String {
    let json = serde_json::to_string(spec).expect("plain data serialises");
    format!(
        "{}x{}-{}fps-{}f-{}rpm{:+}per-s-{:016x}",
        spec.width,
        spec.height,
        spec.fps,
        spec.frames,
        spec.rpm,
        spec.rpm_change_per_s,
        fnv1a(json.as_bytes())
    )
}

/// 64-bit FNV-1a: unlike std's `DefaultHasher`, stable across Rust releases, as names of
/// cached files must be.
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |hash, &byte| {
        (hash ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The clip's file in `dir`, synthesised unless a finished one is already there, and whether
/// it was synthesised.
fn prepare_clip(dir: &Path, clip: &ScalingClip) -> Result<(PathBuf, bool), String> {
    let spec = clip.spec();
    let stem = clip_file_stem(&spec);
    let video = dir.join(format!("{stem}.mp4"));
    let record = dir.join(format!("{stem}.json"));
    // The ground-truth record is written last, so its presence means the video is complete.
    if video.is_file() && record.is_file() {
        eprintln!("{}: reusing {}", clip.name, video.display());
        return Ok((video, false));
    }
    eprintln!(
        "{}: synthesising {} frames of {}x{} into {} …",
        clip.name,
        clip.frames,
        clip.width,
        clip.height,
        video.display()
    );
    let started = Instant::now();
    // Encoded under another name and renamed when complete, so an interrupted run cannot
    // leave a truncated clip under the name that is reused.
    let partial = dir.join(format!("{stem}.partial.mp4"));
    synth::write_clip(&spec, &partial).map_err(|e| format!("synthesis failed: {e}"))?;
    fs::rename(&partial, &video).map_err(|e| {
        format!(
            "cannot rename {} to {}: {e}",
            partial.display(),
            video.display()
        )
    })?;
    let truth = serde_json::json!({ "spec": &spec, "truth": spec.ground_truth() });
    let text = serde_json::to_string_pretty(&truth).expect("plain data serialises");
    fs::write(&record, text + "\n")
        .map_err(|e| format!("cannot write {}: {e}", record.display()))?;
    eprintln!(
        "{}: synthesised in {:.0} s",
        clip.name,
        started.elapsed().as_secs_f64()
    );
    Ok((video, true))
}

/// What the scaling bench reads of `spinrate estimate --json`.
#[derive(Debug, Deserialize)]
struct EstimateReport {
    rpm: Option<f64>,
    status: Status,
    profile: Vec<ProfilePoint>,
    timings_ms: BTreeMap<String, f64>,
}

fn parse_estimate_report(stdout: &str) -> Result<EstimateReport, String> {
    serde_json::from_str(stdout.trim()).map_err(|e| format!("unreadable estimate JSON: {e}"))
}

/// One measurement in a child process.
struct ChildRun {
    wall_ms: f64,
    peak_rss_bytes: f64,
    report: EstimateReport,
}

fn run_estimate_child(exe: &Path, clip: &Path) -> Result<ChildRun, String> {
    // A child's ru_maxrss starts from this process's resident memory when it is spawned (exec
    // records the peak of the address space it replaces), so memory this process freed but
    // kept (a clip synthesised or decoded here) would read as the child's: hand it back first.
    // SAFETY: malloc_trim only returns free heap pages to the system.
    unsafe { libc::malloc_trim(0) };
    let started = Instant::now();
    let mut child = Command::new(exe)
        .arg("estimate")
        .arg(clip)
        .arg("--json")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .spawn()
        .map_err(|e| format!("cannot start {}: {e}", exe.display()))?;
    // Read to the end before reaping: a child blocked on a full pipe would never exit.
    let mut stdout = Vec::new();
    let read = child
        .stdout
        .take()
        .expect("stdout is piped")
        .read_to_end(&mut stdout);
    if read.is_err() {
        let _ = child.kill();
    }
    let (status, usage) =
        wait_with_usage(child.id()).map_err(|e| format!("wait4 on the estimate child: {e}"))?;
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    read.map_err(|e| format!("cannot read the estimate's output: {e}"))?;
    let report = parse_estimate_report(&String::from_utf8_lossy(&stdout))
        .map_err(|e| format!("{e} (child {})", describe_wait_status(status)))?;
    Ok(ChildRun {
        wall_ms,
        // ru_maxrss is in KiB on Linux.
        peak_rss_bytes: usage.ru_maxrss as f64 * 1024.0,
        report,
    })
}

/// Reaps the child and returns its wait status and resource usage, whose `ru_maxrss` (its
/// peak resident memory) `Child::wait` does not give.
fn wait_with_usage(pid: u32) -> io::Result<(libc::c_int, libc::rusage)> {
    let pid = libc::pid_t::try_from(pid).map_err(|_| io::Error::other("pid out of range"))?;
    let mut status: libc::c_int = 0;
    // SAFETY: rusage holds only integers, for which all-zero bytes are a valid value.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        // SAFETY: both pointers are to live locals of the right types, and `pid` is our own
        // child, not yet reaped (std's `Child` is never waited on).
        let reaped = unsafe { libc::wait4(pid, &mut status, 0, &mut usage) };
        if reaped == pid {
            return Ok((status, usage));
        }
        let error = io::Error::last_os_error();
        if error.kind() != io::ErrorKind::Interrupted {
            return Err(error);
        }
    }
}

fn describe_wait_status(status: libc::c_int) -> String {
    if libc::WIFEXITED(status) {
        format!("exited with code {}", libc::WEXITSTATUS(status))
    } else if libc::WIFSIGNALED(status) {
        format!("killed by signal {}", libc::WTERMSIG(status))
    } else {
        format!("wait status {status}")
    }
}

/// The fastest of `repeat` child runs, carrying the highest peak memory among them.
fn measure_in_child(exe: &Path, clip: &Path, repeat: usize) -> Result<ChildRun, String> {
    let mut best = run_estimate_child(exe, clip)?;
    for _ in 1..repeat {
        let run = run_estimate_child(exe, clip)?;
        let peak_rss_bytes = best.peak_rss_bytes.max(run.peak_rss_bytes);
        if run.wall_ms < best.wall_ms {
            best = run;
        }
        best.peak_rss_bytes = peak_rss_bytes;
    }
    Ok(best)
}

/// The smallest of `repeat` timings, milliseconds.
fn best_of(repeat: usize, mut time_ms: impl FnMut() -> Result<f64, String>) -> Result<f64, String> {
    (0..repeat).try_fold(f64::INFINITY, |best, _| Ok(best.min(time_ms()?)))
}

fn bare_decode_ms(clip: &Path) -> Result<f64, String> {
    decode::bare_decode(clip)
        .map(|stats| stats.seconds * 1e3)
        .map_err(|e| format!("bare decode failed: {}: {e}", e.code()))
}

/// The ffmpeg CLI's own decode of the clip on two threads: the time bar's reference.
fn ffmpeg_decode_ms(ffmpeg: &Path, clip: &Path) -> Result<f64, String> {
    let started = Instant::now();
    let output = Command::new(ffmpeg)
        .args(["-v", "error", "-threads", "2", "-i"])
        .arg(clip)
        .args(["-f", "null", "-"])
        .stdin(Stdio::null())
        .output()
        .map_err(|e| format!("cannot run {}: {e}", ffmpeg.display()))?;
    if !output.status.success() {
        return Err(format!(
            "ffmpeg decode failed ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    Ok(started.elapsed().as_secs_f64() * 1e3)
}

fn find_on_path(name: &str) -> Option<PathBuf> {
    std::env::split_paths(&std::env::var_os("PATH")?)
        .map(|dir| dir.join(name))
        .find(|path| path.is_file())
}

/// One measured speed against the true one.
#[derive(Debug, Clone, PartialEq)]
struct SpeedCheck {
    /// What was compared: the answer, or a profile point and its time.
    what: String,
    measured: f64,
    truth: f64,
}

impl SpeedCheck {
    fn error_pct(&self) -> f64 {
        (self.measured - self.truth) / self.truth * 100.0
    }
}

/// What the accuracy bar judges: a steady clip's answer against its speed; a spin-down's first
/// and last profile points against the speed at their times (its one answer cannot match a
/// speed that changes through the clip).
fn speed_checks(spec: &SynthSpec, report: &EstimateReport) -> Vec<SpeedCheck> {
    if spec.rpm_change_per_s == 0.0 {
        let truth = spec.ground_truth().mean_rpm;
        return report
            .rpm
            .map(|measured| SpeedCheck {
                what: "answer".into(),
                measured,
                truth,
            })
            .into_iter()
            .collect();
    }
    [
        ("first", report.profile.first()),
        ("last", report.profile.last()),
    ]
    .into_iter()
    .filter_map(|(which, point)| {
        point.map(|p| SpeedCheck {
            what: format!("{which} @{:.2} s", p.t_s),
            measured: p.rpm,
            truth: synth::rpm_at(spec, p.t_s),
        })
    })
    .collect()
}

/// Whether a clip meets each bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Verdict {
    rss: bool,
    /// The total against the ffmpeg CLI's decode, as the issue's table measured it (false
    /// when there is no ffmpeg to compare with).
    speed: bool,
    /// The total against this binary's own bare decode, which pays no process start and no
    /// ffmpeg pipeline: a stricter figure, reported beside the bar.
    speed_in_process: bool,
    accuracy: bool,
}

/// The total's ratios to the reference decodes: the ffmpeg CLI's and our own bare one.
struct Ratios {
    to_ffmpeg: Option<f64>,
    to_bare: f64,
}

fn judge(peak_rss_bytes: f64, ratios: &Ratios, max_ratio: f64, checks: &[SpeedCheck]) -> Verdict {
    Verdict {
        rss: peak_rss_bytes <= MAX_PEAK_RSS_BYTES,
        speed: ratios.to_ffmpeg.is_some_and(|r| r <= max_ratio),
        speed_in_process: ratios.to_bare <= max_ratio,
        accuracy: !checks.is_empty()
            && checks
                .iter()
                .all(|check| check.error_pct().abs() <= MAX_ERROR_PCT),
    }
}

fn pass_fail(met: bool) -> &'static str {
    if met { "PASS" } else { "FAIL" }
}

fn print_header() {
    println!(
        "{:<20} {:>6} {:>8} {:>9} {:>8} {:>9} {:>7} {:>7} {:>4} {:>7} {:<9} {:>8} {:>8} {:>7} {:<14} {:<4} {:<4} {:<4}",
        "clip",
        "frames",
        "bare ms",
        "ffmpeg ms",
        "total ms",
        "engine ms",
        "×ffmpeg",
        "×bare",
        "bar",
        "peak MB",
        "status",
        "rpm",
        "truth",
        "err %",
        "compared",
        "RSS",
        "time",
        "err"
    );
}

fn check_columns(check: Option<&SpeedCheck>) -> String {
    match check {
        Some(c) => format!(
            "{:>8.3} {:>8.3} {:>+7.3} {:<14}",
            c.measured,
            c.truth,
            c.error_pct(),
            c.what
        ),
        None => format!("{:>8} {:>8} {:>7} {:<14}", "—", "—", "—", "no speed"),
    }
}

/// Everything printed for one measured clip.
struct Row<'a> {
    clip: &'a ScalingClip,
    bare_ms: f64,
    ffmpeg_ms: Option<f64>,
    ratios: &'a Ratios,
    run: &'a ChildRun,
    checks: &'a [SpeedCheck],
    verdict: Verdict,
}

/// The clip's line, then one more line for each further speed compared (a spin-down's).
fn print_row(row: &Row) {
    let show = |ms: Option<f64>| ms.map_or("—".to_string(), |ms| format!("{ms:.0}"));
    let lead = format!(
        "{:<20} {:>6} {:>8.0} {:>9} {:>8.0} {:>9} {:>7} {:>7.2} {:>4.1} {:>7.0} {:<9}",
        row.clip.name,
        row.clip.frames,
        row.bare_ms,
        show(row.ffmpeg_ms),
        row.run.wall_ms,
        show(row.run.report.timings_ms.get("total").copied()),
        row.ratios
            .to_ffmpeg
            .map_or("—".to_string(), |r| format!("{r:.2}")),
        row.ratios.to_bare,
        row.clip.max_ratio(),
        row.run.peak_rss_bytes / 1e6,
        format!("{:?}", row.run.report.status).to_lowercase(),
    );
    println!(
        "{lead} {} {:<4} {:<4} {:<4}",
        check_columns(row.checks.first()),
        pass_fail(row.verdict.rss),
        pass_fail(row.verdict.speed),
        pass_fail(row.verdict.accuracy)
    );
    let indent = " ".repeat(lead.chars().count());
    for check in row.checks.iter().skip(1) {
        println!("{indent} {}", check_columns(Some(check)));
    }
}

/// The programs a clip's benchmark runs.
struct Tools {
    /// This binary, for the `estimate` child.
    exe: PathBuf,
    /// The ffmpeg CLI, for the reference decode, when on PATH.
    ffmpeg: Option<PathBuf>,
}

/// Measures one prepared clip, prints its row and returns its verdict.
fn bench_clip(
    clip: &ScalingClip,
    path: &Path,
    tools: &Tools,
    repeat: usize,
) -> Result<Verdict, String> {
    let bare_ms = best_of(repeat, || bare_decode_ms(path))?;
    let ffmpeg_ms = tools.ffmpeg.as_deref().and_then(|ffmpeg| {
        best_of(repeat, || ffmpeg_decode_ms(ffmpeg, path))
            .inspect_err(|e| eprintln!("{}: {e}", clip.name))
            .ok()
    });
    let run = measure_in_child(&tools.exe, path, repeat)?;
    let checks = speed_checks(&clip.spec(), &run.report);
    let ratios = Ratios {
        to_ffmpeg: ffmpeg_ms.map(|ms| run.wall_ms / ms),
        to_bare: run.wall_ms / bare_ms,
    };
    let verdict = judge(run.peak_rss_bytes, &ratios, clip.max_ratio(), &checks);
    print_row(&Row {
        clip,
        bare_ms,
        ffmpeg_ms,
        ratios: &ratios,
        run: &run,
        checks: &checks,
        verdict,
    });
    Ok(verdict)
}

/// A clip's outcome: its verdict, or why it could not be measured.
struct Outcome {
    name: &'static str,
    verdict: Result<Verdict, String>,
}

/// Each figure as printed in the summary, how a verdict tells it is met, and whether it is
/// one of the issue's bars (the exit status) or a stricter figure reported beside them.
type Bar = (&'static str, fn(&Verdict) -> bool, bool);

const BARS: [Bar; 4] = [
    ("peak RSS ≤ 300 MB", |v| v.rss, true),
    (
        "total ≤ 1.5× ffmpeg's decode (≥ 10 s, 240 fps), ≤ 2× (3 s)",
        |v| v.speed,
        true,
    ),
    ("|error| ≤ 0.1 %", |v| v.accuracy, true),
    (
        "(stricter, not a bar) the same against the bare decode",
        |v| v.speed_in_process,
        false,
    ),
];

/// Prints, for each bar, how many clips meet it and which do not; true when all meet all.
fn summarise(outcomes: &[Outcome]) -> bool {
    println!("\nbars over {} clips:", outcomes.len());
    let mut all_met = true;
    for (bar, met, binding) in BARS {
        let failing: Vec<&str> = outcomes
            .iter()
            .filter(|o| !o.verdict.as_ref().is_ok_and(met))
            .map(|o| o.name)
            .collect();
        let passed = outcomes.len() - failing.len();
        if failing.is_empty() {
            println!("  {bar:<60} {passed}/{} PASS", outcomes.len());
        } else {
            println!(
                "  {bar:<60} {passed}/{} FAIL: {}",
                outcomes.len(),
                failing.join(", ")
            );
        }
        all_met &= failing.is_empty() || !binding;
    }
    println!(
        "{}",
        if all_met {
            "all bars met"
        } else {
            "some bars missed"
        }
    );
    all_met
}

/// Makes (or reuses) every clip first, so no measurement runs beside a synthesis.
/// A clip with its file, or why it could not be made.
type Prepared<'a> = (&'a ScalingClip, Result<PathBuf, String>);

/// Every clip prepared, and whether any was synthesised here.
fn prepare_all<'a>(dir: &Path, clips: &[&'a ScalingClip]) -> (Vec<Prepared<'a>>, bool) {
    let mut synthesised = false;
    let prepared = clips
        .iter()
        .map(|&clip| {
            let prepared = prepare_clip(dir, clip).map(|(video, made)| {
                synthesised |= made;
                video
            });
            if let Err(e) = &prepared {
                eprintln!("{}: {e}", clip.name);
            }
            (clip, prepared)
        })
        .collect();
    (prepared, synthesised)
}

pub fn run(clips_dir: &Path, quick: bool, repeat: usize) -> i32 {
    let repeat = repeat.max(1);
    let exe = match std::env::current_exe() {
        Ok(exe) => exe,
        Err(e) => {
            eprintln!("error: cannot locate this program to run measurements: {e}");
            return 2;
        }
    };
    if let Err(e) = fs::create_dir_all(clips_dir) {
        eprintln!("error: cannot create {}: {e}", clips_dir.display());
        return 2;
    }
    let clips: Vec<&ScalingClip> = CLIPS
        .iter()
        .filter(|c| !(quick && c.slow_to_make))
        .collect();
    let (prepared, synthesised) = prepare_all(clips_dir, &clips);
    if synthesised && std::env::var_os(FRESH_RUN).is_none() {
        return measure_in_fresh_process(&exe);
    }
    let tools = Tools {
        exe,
        ffmpeg: find_on_path("ffmpeg"),
    };
    print_intro(clips.len(), clips_dir, repeat, &tools);
    print_header();
    let outcomes: Vec<Outcome> = prepared
        .into_iter()
        .map(|(clip, path)| {
            let verdict = path.and_then(|path| bench_clip(clip, &path, &tools, repeat));
            if let Err(e) = &verdict {
                println!("{:<20} error: {e}", clip.name);
            }
            Outcome {
                name: clip.name,
                verdict,
            }
        })
        .collect();
    if outcomes.iter().all(|o| o.verdict.is_err()) {
        return 2;
    }
    if summarise(&outcomes) { 0 } else { 1 }
}

/// Set on the bench run [`measure_in_fresh_process`] starts, which never starts another.
const FRESH_RUN: &str = "SPINRATE_SCALING_FRESH_RUN";

/// Runs this same bench again in a new process, now that every clip is cached, and returns
/// its exit code. Synthesis leaves this process's memory high (every clip read 244 MB when
/// the run had made them, 113–212 MB from the cache), and each estimate child starts from it
/// (exec records the peak of the address space it replaces), which handing free memory back
/// does not undo.
fn measure_in_fresh_process(exe: &Path) -> i32 {
    eprintln!("every clip is made: measuring from a fresh process");
    match Command::new(exe)
        .args(std::env::args_os().skip(1))
        .env(FRESH_RUN, "1")
        .status()
    {
        Ok(status) => status.code().unwrap_or(2),
        Err(e) => {
            eprintln!("error: cannot start {}: {e}", exe.display());
            2
        }
    }
}

fn print_intro(clips: usize, clips_dir: &Path, repeat: usize, tools: &Tools) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    println!(
        "spinrate bench --scaling: {clips} clips from {}, {cores} cores, best of {repeat}; \
         total = wall time of `estimate --json` in a child, peak MB of that child (10^6 bytes); \
         ffmpeg reference: {}",
        clips_dir.display(),
        tools
            .ffmpeg
            .as_deref()
            .map_or("none on PATH".to_string(), |p| format!(
                "{} -threads 2",
                p.display()
            ))
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clip(name: &str) -> &'static ScalingClip {
        CLIPS
            .iter()
            .find(|c| c.name == name)
            .expect("a clip of the set")
    }

    fn check(measured: f64, truth: f64) -> SpeedCheck {
        SpeedCheck {
            what: "answer".into(),
            measured,
            truth,
        }
    }

    #[test]
    fn ratio_bars_follow_length_and_frame_rate() {
        for short in ["720p30-3s", "2160p30-3s"] {
            assert_eq!(clip(short).max_ratio(), 2.0, "{short}");
        }
        for held in [
            "720p30-10s",
            "1080p60-10s",
            "1080p30-30s",
            "720p240-3s",
            "1080p60-60s",
            "720p30-20s-spindown",
        ] {
            assert_eq!(clip(held).max_ratio(), 1.5, "{held}");
        }
    }

    #[test]
    fn quick_leaves_out_only_the_minute_clip() {
        let slow: Vec<&str> = CLIPS
            .iter()
            .filter(|c| c.slow_to_make)
            .map(|c| c.name)
            .collect();
        assert_eq!(slow, ["1080p60-60s"]);
    }

    #[test]
    fn every_clip_is_valid_and_has_its_own_file() {
        let stems: std::collections::BTreeSet<String> =
            CLIPS.iter().map(|c| clip_file_stem(&c.spec())).collect();
        assert_eq!(stems.len(), CLIPS.len());
        for c in &CLIPS {
            assert!(c.spec().validate().is_ok(), "{}", c.name);
        }
    }

    #[test]
    fn file_stem_reads_as_the_spec_and_changes_with_any_field() {
        let spec = clip("720p30-20s-spindown").spec();
        let stem = clip_file_stem(&spec);
        assert!(
            stem.starts_with("1280x720-30fps-600f-200rpm-6per-s-"),
            "{stem}"
        );
        assert_eq!(stem, clip_file_stem(&spec.clone()));
        let reseeded = SynthSpec {
            pattern: Pattern::RandomTexture { seed: 2 },
            ..spec.clone()
        };
        assert_ne!(clip_file_stem(&reseeded), stem);
        let steady = clip_file_stem(&clip("720p30-3s").spec());
        assert!(
            steady.starts_with("1280x720-30fps-90f-100rpm+0per-s-"),
            "{steady}"
        );
    }

    #[test]
    fn fnv1a_matches_the_reference_values() {
        assert_eq!(fnv1a(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a(b"a"), 0xaf63_dc4c_8601_ec8c);
    }

    #[test]
    fn bars_pass_at_their_limits_and_fail_beyond() {
        let ratios = |to_ffmpeg: Option<f64>, to_bare: f64| Ratios { to_ffmpeg, to_bare };
        let good = [check(100.1, 100.0)];
        let met = judge(300e6, &ratios(Some(1.5), 1.5), 1.5, &good);
        assert_eq!(
            met,
            Verdict {
                rss: true,
                speed: true,
                speed_in_process: true,
                accuracy: true
            }
        );
        let missed = judge(
            300.1e6,
            &ratios(Some(1.51), 1.51),
            1.5,
            &[check(99.8, 100.0)],
        );
        assert_eq!(
            missed,
            Verdict {
                rss: false,
                speed: false,
                speed_in_process: false,
                accuracy: false
            }
        );
        // Each reference is judged on its own; without ffmpeg the bar cannot be met.
        let split = judge(1e6, &ratios(Some(1.4), 1.6), 1.5, &good);
        assert!(split.speed && !split.speed_in_process);
        assert!(!judge(1e6, &ratios(None, 1.0), 1.5, &good).speed);
        assert!(!judge(1e6, &ratios(Some(f64::NAN), 1.0), 2.0, &good).speed);
        assert!(
            !judge(1e6, &ratios(Some(1.0), 1.0), 2.0, &[]).accuracy,
            "no speed is no accuracy"
        );
        let one_end_off = [check(200.0, 200.0), check(81.0, 80.0)];
        assert!(!judge(1e6, &ratios(Some(1.0), 1.0), 2.0, &one_end_off).accuracy);
    }

    const CHILD_JSON: &str = r#"{"rpm":100.02,"rpm_uncertainty":0.01,"status":"ok",
        "candidates":[],"methods":[],"flags":[],
        "profile":[{"t_s":0.5,"rpm":197.0,"rpm_uncertainty":0.1},
                   {"t_s":19.5,"rpm":83.2,"rpm_uncertainty":0.1}],
        "timings_ms":{"decode":40.0,"total":812.5}}"#;

    #[test]
    fn parses_the_estimate_json_ignoring_other_fields() {
        let report = parse_estimate_report(&format!("{CHILD_JSON}\n")).expect("parses");
        assert_eq!(report.rpm, Some(100.02));
        assert_eq!(report.status, Status::Ok);
        assert_eq!(report.profile.len(), 2);
        assert_eq!(report.timings_ms.get("total"), Some(&812.5));
        let failed = r#"{"rpm":null,"status":"failed","profile":[],"timings_ms":{}}"#;
        assert_eq!(parse_estimate_report(failed).expect("parses").rpm, None);
        assert!(parse_estimate_report("").is_err());
        assert!(parse_estimate_report(r#"{"rpm":1.0}"#).is_err());
    }

    #[test]
    fn steady_clip_is_judged_on_its_answer() {
        let report = parse_estimate_report(CHILD_JSON).expect("parses");
        let checks = speed_checks(&clip("720p30-3s").spec(), &report);
        assert_eq!(checks.len(), 1);
        assert!((checks[0].truth - 100.0).abs() < 1e-9);
        assert!((checks[0].error_pct() - 0.02).abs() < 1e-9);
    }

    #[test]
    fn spin_down_is_judged_on_its_profile_ends_at_their_times() {
        let report = parse_estimate_report(CHILD_JSON).expect("parses");
        let checks = speed_checks(&clip("720p30-20s-spindown").spec(), &report);
        let truths: Vec<f64> = checks.iter().map(|c| c.truth).collect();
        // 200 RPM − 6 RPM/s · t.
        assert_eq!(truths, [197.0, 83.0]);
        assert_eq!(checks[0].what, "first @0.50 s");
        assert_eq!(checks[1].what, "last @19.50 s");
        let no_profile = EstimateReport {
            profile: Vec::new(),
            ..report
        };
        assert!(speed_checks(&clip("720p30-20s-spindown").spec(), &no_profile).is_empty());
    }

    #[test]
    fn best_of_keeps_the_fastest_and_stops_at_an_error() {
        let mut times = [30.0, 10.0, 20.0].into_iter();
        assert_eq!(best_of(3, || Ok(times.next().expect("three"))), Ok(10.0));
        assert!(best_of(2, || Err("broken".to_string())).is_err());
    }
}

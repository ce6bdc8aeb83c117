//! `spinrate eval DIR --ground-truth CSV`: measure a whole dataset and score it.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::engine::stats::nearest_rank;
use crate::engine::{Method, TimeWindow};

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Folder with the clips (`NAME.mp4` or any extension for each CSV row's `video`).
    pub dir: PathBuf,
    /// CSV with at least the columns `video` and `gt_rpm` (as in DGBP's ground_truth.csv).
    #[arg(long)]
    pub ground_truth: PathBuf,
    /// Measure only START:END seconds of each clip.
    #[arg(long, value_parser = TimeWindow::parse)]
    pub window: Option<TimeWindow>,
    #[arg(long, default_value = "fused", value_parser = Method::parse)]
    pub method: Method,
    /// Where to write `eval.csv` and `eval.md`.
    #[arg(long, default_value = "eval-out")]
    pub out_dir: PathBuf,
    /// Speed that splits the summary (the thesis's method failed above 190 RPM).
    #[arg(long, default_value_t = 190.0)]
    pub split_rpm: f64,
}

/// One CSV row.
#[derive(Debug, Clone)]
pub struct GroundTruthRow {
    pub video: String,
    pub gt_rpm: f64,
    pub thesis_rpm: Option<f64>,
    pub note: String,
    pub object: String,
    pub view_angle_deg: Option<f64>,
}

/// Splits one CSV line, honouring double-quoted fields.
fn split_csv_line(line: &str) -> Vec<String> {
    let mut fields = Vec::new();
    let mut current = String::new();
    let mut quoted = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                current.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ',' if !quoted => fields.push(std::mem::take(&mut current)),
            other => current.push(other),
        }
    }
    fields.push(current);
    fields
}

pub fn parse_ground_truth(text: &str) -> Result<Vec<GroundTruthRow>, String> {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let header = split_csv_line(lines.next().ok_or("the ground-truth CSV is empty")?);
    let column = |name: &str| header.iter().position(|h| h.trim() == name);
    let video = column("video").ok_or("the ground-truth CSV has no `video` column")?;
    let gt = column("gt_rpm").ok_or("the ground-truth CSV has no `gt_rpm` column")?;
    let (thesis, note, object, angle) = (
        column("thesis_rpm"),
        column("note"),
        column("object"),
        column("view_angle_deg"),
    );
    lines
        .enumerate()
        .map(|(i, line)| {
            let fields = split_csv_line(line);
            let get = |index: Option<usize>| {
                index
                    .and_then(|i| fields.get(i))
                    .map(|s| s.trim().to_string())
                    .unwrap_or_default()
            };
            let gt_rpm: f64 = get(Some(gt)).parse().map_err(|_| {
                format!("row {}: gt_rpm {:?} is not a number", i + 2, get(Some(gt)))
            })?;
            Ok(GroundTruthRow {
                video: get(Some(video)),
                gt_rpm,
                thesis_rpm: get(thesis).parse().ok(),
                note: get(note),
                object: get(object),
                view_angle_deg: get(angle).parse().ok(),
            })
        })
        .collect()
}

fn find_clip(dir: &Path, video: &str) -> Option<PathBuf> {
    let direct = dir.join(video);
    if direct.is_file() {
        return Some(direct);
    }
    for folder in [dir.to_path_buf(), dir.join("videos")] {
        for ext in super::VIDEO_EXTENSIONS {
            let candidate = folder.join(format!("{video}.{ext}"));
            if candidate.is_file() {
                return Some(candidate);
            }
        }
    }
    None
}

/// One evaluated clip.
#[derive(Debug, Clone)]
pub struct EvalRow {
    pub truth: GroundTruthRow,
    pub rpm: Option<f64>,
    pub uncertainty: Option<f64>,
    pub status: String,
    pub flags: String,
    pub seconds: f64,
    pub tracks_rpm: Option<f64>,
    pub homography_rpm: Option<f64>,
    pub polar_rpm: Option<f64>,
    pub similarity_rpm: Option<f64>,
}

impl EvalRow {
    pub fn error_percent(&self) -> Option<f64> {
        self.rpm
            .map(|r| 100.0 * (r - self.truth.gt_rpm).abs() / self.truth.gt_rpm)
    }

    /// Rows with a note (known label problems) are reported but not scored.
    pub fn scored(&self) -> bool {
        self.truth.note.is_empty()
    }
}

pub fn run(args: EvalArgs) -> i32 {
    let text = match std::fs::read_to_string(&args.ground_truth) {
        Ok(text) => text,
        Err(e) => {
            eprintln!("error: io_error: {}: {e}", args.ground_truth.display());
            return 2;
        }
    };
    let rows = match parse_ground_truth(&text) {
        Ok(rows) => rows,
        Err(message) => {
            eprintln!("error: invalid_ground_truth: {message}");
            return 2;
        }
    };
    let (engine, options) = super::estimate::builtin_setup(args.window, args.method);
    let mut results = Vec::new();
    println!(
        "{:<12} {:>8} {:>9} {:>7} {:<10} {:>7}  flags",
        "clip", "GT", "estimate", "err %", "status", "time s"
    );
    for truth in rows {
        let Some(path) = find_clip(&args.dir, &truth.video) else {
            eprintln!(
                "warning: {}: no clip in {}",
                truth.video,
                args.dir.display()
            );
            continue;
        };
        let started = Instant::now();
        let outcome = super::estimate::measure_offline(&engine, &path, &options);
        let seconds = started.elapsed().as_secs_f64();
        let row = match outcome {
            Ok(m) => {
                let by = |name: &str| {
                    m.methods
                        .iter()
                        .find(|x| x.method == name)
                        .and_then(|x| x.rpm)
                };
                EvalRow {
                    rpm: m.rpm,
                    uncertainty: m.rpm_uncertainty,
                    status: format!("{:?}", m.status).to_lowercase(),
                    flags: m
                        .flags
                        .iter()
                        .map(|f| f.code())
                        .collect::<Vec<_>>()
                        .join(" "),
                    seconds,
                    tracks_rpm: by("tracks"),
                    homography_rpm: by("homography"),
                    polar_rpm: by("polar"),
                    similarity_rpm: by("self_similarity"),
                    truth,
                }
            }
            Err(e) => EvalRow {
                rpm: None,
                uncertainty: None,
                status: format!("error:{}", e.code()),
                flags: String::new(),
                seconds,
                tracks_rpm: None,
                homography_rpm: None,
                polar_rpm: None,
                similarity_rpm: None,
                truth,
            },
        };
        println!(
            "{:<12} {:>8.2} {:>9} {:>7} {:<10} {:>7.2}  {}",
            row.truth.video,
            row.truth.gt_rpm,
            row.rpm.map(|r| format!("{r:.2}")).unwrap_or("—".into()),
            row.error_percent()
                .map(|e| format!("{e:.2}"))
                .unwrap_or("—".into()),
            row.status,
            row.seconds,
            row.flags
        );
        results.push(row);
    }
    let summary = summarise(&results, args.split_rpm);
    print!("\n{summary}");
    if let Err(e) = write_reports(&args.out_dir, &results, &summary) {
        eprintln!("error: io_error: {}: {e}", args.out_dir.display());
        return 1;
    }
    println!("wrote {0}/eval.csv and {0}/eval.md", args.out_dir.display());
    0
}

/// Median and 90th-percentile error, counts within 1/2/5 %, split at `split_rpm`.
pub fn summarise(rows: &[EvalRow], split_rpm: f64) -> String {
    let mut out = String::new();
    let scored: Vec<&EvalRow> = rows.iter().filter(|r| r.scored()).collect();
    let unscored: Vec<&EvalRow> = rows.iter().filter(|r| !r.scored()).collect();
    let mut groups: Vec<(String, Vec<&EvalRow>)> = vec![
        ("all scored".to_string(), scored.clone()),
        (
            format!("GT < {split_rpm} RPM"),
            scored
                .iter()
                .copied()
                .filter(|r| r.truth.gt_rpm < split_rpm)
                .collect(),
        ),
        (
            format!("GT ≥ {split_rpm} RPM"),
            scored
                .iter()
                .copied()
                .filter(|r| r.truth.gt_rpm >= split_rpm)
                .collect(),
        ),
    ];
    if !unscored.is_empty() {
        // Reported apart: their labels are known to be unreliable.
        groups.push(("not scored (noted in the GT)".to_string(), unscored.clone()));
    }
    let _ = writeln!(
        out,
        "| group | clips | median err % | p90 err % | ≤1 % | ≤2 % | ≤5 % | >5 % unflagged | ambiguous | failed | mean time s |"
    );
    let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, group) in groups.iter() {
        let errors: Vec<f64> = group
            .iter()
            .map(|r| r.error_percent().unwrap_or(f64::INFINITY))
            .collect();
        let within = |limit: f64| errors.iter().filter(|e| **e <= limit).count();
        let unflagged_bad = group
            .iter()
            .filter(|r| r.status == "ok" && r.error_percent().is_some_and(|e| e > 5.0))
            .count();
        let ambiguous = group.iter().filter(|r| r.status == "ambiguous").count();
        let failed = group
            .iter()
            .filter(|r| r.status != "ok" && r.status != "ambiguous")
            .count();
        let times: Vec<f64> = group.iter().map(|r| r.seconds).collect();
        let finite_or_inf = |v: Option<f64>| v.map(|x| format!("{x:.2}")).unwrap_or("—".into());
        let _ = writeln!(
            out,
            "| {name} | {} | {} | {} | {} | {} | {} | {unflagged_bad} | {ambiguous} | {failed} | {} |",
            group.len(),
            finite_or_inf(nearest_rank(&errors, 0.5)),
            finite_or_inf(nearest_rank(&errors, 0.9)),
            within(1.0),
            within(2.0),
            within(5.0),
            finite_or_inf(crate::engine::stats::mean(&times)),
        );
    }
    if !unscored.is_empty() {
        let _ = writeln!(
            out,
            "\n{} clips with a note in the ground truth were measured but not scored.",
            unscored.len()
        );
    }
    out
}

fn write_reports(dir: &Path, rows: &[EvalRow], summary: &str) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    // One list of cells per clip serves both tables, so they cannot drift apart.
    const COLUMNS: [&str; 15] = [
        "video",
        "object",
        "view_angle_deg",
        "gt_rpm",
        "rpm",
        "rpm_uncertainty",
        "error_percent",
        "status",
        "tracks_rpm",
        "homography_rpm",
        "polar_rpm",
        "similarity_rpm",
        "thesis_rpm",
        "seconds",
        "flags",
    ];
    let mut csv = format!("{},scored\n", COLUMNS.join(","));
    let mut md = format!(
        "| {} |\n|{}\n",
        COLUMNS.join(" | "),
        "---|".repeat(COLUMNS.len())
    );
    let opt = |v: Option<f64>| v.map(|x| format!("{x:.3}")).unwrap_or_default();
    for r in rows {
        let cells = [
            r.truth.video.clone(),
            r.truth.object.clone(),
            opt(r.truth.view_angle_deg),
            r.truth.gt_rpm.to_string(),
            opt(r.rpm),
            opt(r.uncertainty),
            opt(r.error_percent()),
            r.status.clone(),
            opt(r.tracks_rpm),
            opt(r.homography_rpm),
            opt(r.polar_rpm),
            opt(r.similarity_rpm),
            opt(r.truth.thesis_rpm),
            format!("{:.3}", r.seconds),
            r.flags.clone(),
        ];
        let _ = writeln!(csv, "{},{}", cells.join(","), r.scored());
        let _ = writeln!(md, "| {} |", cells.join(" | "));
    }
    md.push('\n');
    md.push_str(summary);
    std::fs::write(dir.join("eval.csv"), csv)?;
    std::fs::write(dir.join("eval.md"), md)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_quoted_fields_and_optional_columns() {
        let text = "video,gt_rpm,thesis_rpm,note\nclip_a,10.5,10.1,\n\"clip,b\",20,,\"a \"\"quoted\"\" note\"\n";
        let rows = parse_ground_truth(text).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].video, "clip_a");
        assert_eq!(rows[0].thesis_rpm, Some(10.1));
        assert_eq!(rows[1].video, "clip,b");
        assert_eq!(rows[1].note, "a \"quoted\" note");
        assert!(parse_ground_truth("video\nx\n").is_err());
    }

    #[test]
    fn summary_counts_errors_by_band() {
        let row = |gt: f64, rpm: f64, status: &str| EvalRow {
            truth: GroundTruthRow {
                video: "v".into(),
                gt_rpm: gt,
                thesis_rpm: None,
                note: String::new(),
                object: String::new(),
                view_angle_deg: None,
            },
            rpm: Some(rpm),
            uncertainty: None,
            status: status.into(),
            flags: String::new(),
            seconds: 1.0,
            tracks_rpm: None,
            homography_rpm: None,
            polar_rpm: None,
            similarity_rpm: None,
        };
        let rows = vec![
            row(100.0, 100.5, "ok"),
            row(100.0, 101.5, "ok"),
            row(300.0, 330.0, "ok"),
            row(300.0, 600.0, "ambiguous"),
        ];
        let summary = summarise(&rows, 190.0);
        assert!(summary.contains("| all scored | 4 |"), "{summary}");
        // ≤1 %: one clip; ≤2 %: two; ≤5 %: two; one >5 % unflagged; one ambiguous.
        assert!(summary.contains("| 1 | 2 | 2 | 1 | 1 | 0 |"), "{summary}");
    }
}

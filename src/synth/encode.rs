//! Encoding through the `ffmpeg` CLI with exact timestamps.

use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};

use super::{Renderer, SynthError, SynthSpec, TIME_BASE_HZ, frame_pts};

/// Encodes the clip as H.264 (yuv420p, CRF 18, a key frame every half second) in an MP4 or
/// MOV file, with each frame's presentation time exactly [`frame_time`].
pub fn write_clip(spec: &SynthSpec, path: &Path) -> Result<(), SynthError> {
    let renderer = Renderer::new(spec)?;
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(extension.as_deref(), Some("mp4" | "mov" | "m4v")) {
        return Err(SynthError::InvalidSpec(format!(
            "{} must end in .mp4, .mov or .m4v (remux with ffmpeg for other containers)",
            path.display()
        )));
    }
    // The filter graph is read from a file because a jittered clip's can outgrow a
    // command-line argument.
    let graph = format!("settb=1/{TIME_BASE_HZ},setpts='{}'", pts_expression(spec));
    let script = TempFile::new("setpts")?;
    std::fs::write(&script.path, graph)?;

    let gop = (spec.fps / 2.0).round().max(1.0).to_string();
    let time_base = format!("1/{TIME_BASE_HZ}");
    let size = format!("{}x{}", spec.width, spec.height);
    let mut child = Command::new("ffmpeg")
        .args(["-hide_banner", "-nostdin", "-loglevel", "error", "-y"])
        .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-s", &size])
        .args(["-framerate", &spec.fps.to_string(), "-i", "pipe:0"])
        .arg("-filter_script:v")
        .arg(&script.path)
        // Keep every frame and its timestamp: no frame-rate conversion, encoder and MP4 track
        // in the same time base as the filter graph.
        .args(["-fps_mode", "passthrough", "-enc_time_base", &time_base])
        .args([
            "-c:v", "libx264", "-preset", "veryfast", "-crf", "18", "-g", &gop,
        ])
        .args([
            "-pix_fmt",
            "yuv420p",
            "-video_track_timescale",
            &TIME_BASE_HZ.to_string(),
        ])
        .arg(path)
        .stdin(Stdio::piped())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(SynthError::FfmpegMissing)?;
    // Drain stderr on a thread so a chatty ffmpeg cannot block while we feed it frames.
    let mut stderr = child.stderr.take().expect("stderr is piped");
    let stderr_reader = std::thread::spawn(move || {
        let mut text = String::new();
        let _ = stderr.read_to_string(&mut text);
        text
    });
    let mut stdin = child.stdin.take().expect("stdin is piped");
    let mut write_result = Ok(());
    for index in 0..spec.frames {
        let (_, rgb) = renderer.frame(index);
        if let Err(error) = stdin.write_all(&rgb) {
            write_result = Err(error);
            break;
        }
    }
    drop(stdin);
    let status = child.wait()?;
    let stderr = stderr_reader.join().unwrap_or_default();
    if !status.success() {
        return Err(SynthError::Encode {
            status: status.to_string(),
            stderr: stderr.trim().to_string(),
        });
    }
    write_result?;
    Ok(())
}

/// FFmpeg's `setpts` expression for the clip's timestamps, in ticks of [`TIME_BASE_HZ`].
///
/// Steady clips use the closed form [`frame_pts`] evaluates, written with the same IEEE
/// operations in the same order (`N / fps * TIME_BASE_HZ`, rounded half away from zero as C's
/// `round` and Rust's `f64::round` both do), and `fps` printed in Rust's shortest round-trip
/// form, which FFmpeg's `strtod` reads back to the same double: the two agree exactly for
/// every N. Jittered clips have no closed form, so the expression looks each frame's time up
/// in a balanced tree of `if(lt(N, mid), …, …)`: its depth grows as log2(frames), where a flat
/// per-frame sum overflows FFmpeg's parser beyond about 200 frames.
fn pts_expression(spec: &SynthSpec) -> String {
    if spec.timestamp_jitter_frac == 0.0 {
        return format!("round(N/{}*{TIME_BASE_HZ})", spec.fps);
    }
    let mut expression = String::new();
    push_pts_tree(spec, 0..spec.frames, &mut expression);
    expression
}

/// Appends the lookup of the timestamps of the frames `range` (not empty).
fn push_pts_tree(spec: &SynthSpec, range: std::ops::Range<usize>, out: &mut String) {
    if range.len() == 1 {
        out.push_str(&frame_pts(spec, range.start).to_string());
        return;
    }
    let mid = range.start + range.len() / 2;
    out.push_str(&format!("if(lt(N,{mid}),"));
    push_pts_tree(spec, range.start..mid, out);
    out.push(',');
    push_pts_tree(spec, mid..range.end, out);
    out.push(')');
}

/// A file in the system temp dir, removed on drop.
struct TempFile {
    path: PathBuf,
}

impl TempFile {
    fn new(tag: &str) -> io::Result<Self> {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let unique = COUNTER.fetch_add(1, Ordering::Relaxed);
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.subsec_nanos());
        let path = std::env::temp_dir().join(format!(
            "spinrate-synth-{}-{unique}-{nanos}.{tag}",
            std::process::id()
        ));
        Ok(Self { path })
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{Pattern, frame_time};

    /// Presentation timestamps of the decoded frames, in stream ticks.
    fn probed_pts(path: &Path) -> Vec<i64> {
        let output = Command::new("ffprobe")
            .args(["-v", "error", "-select_streams", "v:0"])
            .args(["-show_entries", "frame=pts", "-of", "default=nw=1:nk=1"])
            .arg(path)
            .output()
            .expect("ffprobe runs");
        assert!(output.status.success(), "ffprobe failed");
        String::from_utf8_lossy(&output.stdout)
            .lines()
            .map(|line| line.trim().parse().expect("whole-tick pts"))
            .collect()
    }

    #[test]
    fn jittered_timestamps_are_looked_up_in_a_balanced_tree() {
        let spec = SynthSpec {
            frames: 3,
            timestamp_jitter_frac: 0.2,
            ..SynthSpec::default()
        };
        let [a, b] = [1, 2].map(|i| frame_pts(&spec, i));
        assert_eq!(
            pts_expression(&spec),
            format!("if(lt(N,1),0,if(lt(N,2),{a},{b}))")
        );
        let steady = SynthSpec {
            fps: 30000.0 / 1001.0,
            ..SynthSpec::default()
        };
        assert_eq!(pts_expression(&steady), "round(N/29.97002997002997*90000)");
    }

    #[test]
    fn long_clips_keep_exact_timestamps() {
        let dir = tempfile::tempdir().unwrap();
        let ntsc = 30000.0 / 1001.0;
        for (fps, frames, jitter) in [(240.0, 720, 0.0), (ntsc, 1800, 0.0), (ntsc, 720, 0.2)] {
            let spec = SynthSpec {
                width: 64,
                height: 48,
                fps,
                frames,
                timestamp_jitter_frac: jitter,
                pattern: Pattern::parse("fan:3", 1).unwrap(),
                ..SynthSpec::default()
            };
            let path = dir.path().join(format!("long-{frames}-{jitter}.mp4"));
            write_clip(&spec, &path).unwrap();
            let pts = probed_pts(&path);
            assert_eq!(pts.len(), frames, "{fps} fps, jitter {jitter}");
            for (index, &ticks) in pts.iter().enumerate() {
                assert_eq!(ticks, frame_pts(&spec, index), "frame {index} at {fps} fps");
                assert_eq!(ticks as f64 / TIME_BASE_HZ as f64, frame_time(&spec, index));
            }
        }
    }
}

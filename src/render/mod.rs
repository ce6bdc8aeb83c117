//! Diagnostic pictures of a measurement, so a person can see what was measured and judge it:
//!
//! - [`render_overlay`]: a frame of the clip with the tracked points (kept and rejected), their
//!   fitted ellipses, the object's ellipse, the rotation centre and the polar ring.
//! - [`render_plot`]: angle against time with the fitted line and its residual, and speed
//!   against time with its uncertainty band, the measurement window and each method's figure.
//!
//! Both are pure functions of their inputs returning PNG bytes; [`write_diagnostics`] decodes the
//! frame and writes both files (the service's worker and `spinrate estimate --diagnostics` use
//! it). Text uses DejaVu Sans compiled into the binary, so no system font is needed.

mod overlay;
mod plot;

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use image::{ExtendedColorType, ImageEncoder};

use crate::engine::decode::{self, DecodeRequest, PreviewImage};
use crate::engine::{DecodeLimits, EngineError, Measurement, TimeWindow};

pub use overlay::{CENTRE_COLOUR, overlay_size, render_overlay};
pub use plot::{PLOT_HEIGHT, PLOT_WIDTH, render_plot};

/// File names of the pictures inside a job's (or `--diagnostics`) directory.
pub const OVERLAY_FILE: &str = "overlay.png";
pub const PLOT_FILE: &str = "plot.png";

/// The frame to draw on is decoded with its longer side at most this many pixels.
pub const OVERLAY_MAX_SIDE: usize = 1024;

#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    #[error("the frame is {width}×{height} but holds {bytes} bytes of RGB")]
    BadFrame {
        width: u32,
        height: u32,
        bytes: usize,
    },
    #[error("drawing failed: {0}")]
    Draw(String),
    #[error("PNG encoding failed: {0}")]
    Encode(String),
    #[error("reading the frame to draw on: {0}")]
    Frame(#[from] EngineError),
    #[error("writing {path}: {source}")]
    Write { path: PathBuf, source: io::Error },
}

impl RenderError {
    /// A stable machine-readable code.
    pub fn code(&self) -> &'static str {
        match self {
            Self::BadFrame { .. } => "bad_frame",
            Self::Draw(_) => "draw_failed",
            Self::Encode(_) => "png_encode_failed",
            Self::Frame(_) => "frame_unreadable",
            Self::Write { .. } => "write_failed",
        }
    }
}

/// The embedded font (DejaVu Sans, Bitstream Vera licence: free to embed and redistribute).
fn font_bytes() -> &'static [u8] {
    dejavu::sans::regular()
}

fn encode_png(width: u32, height: u32, rgb: &[u8]) -> Result<Vec<u8>, RenderError> {
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(rgb, width, height, ExtendedColorType::Rgb8)
        .map_err(|e| RenderError::Encode(e.to_string()))?;
    Ok(out)
}

/// Decodes the first analysed frame of the clip (the one the track positions refer to), whole
/// (no ROI, so the picture shows the object's surroundings) and upright as displayed. Returns
/// the frame and its working pixels per display pixel.
pub fn analysed_frame(
    clip: &Path,
    limits: &DecodeLimits,
    m: &Measurement,
) -> Result<(PreviewImage, f64), RenderError> {
    let start = m.diagnostics.window.map_or(0.0, |w| w.start_s);
    let interval = if m.clip.measured_fps > 0.0 {
        1.0 / m.clip.measured_fps
    } else {
        0.1
    };
    // The pipeline takes the first frame at or after the window start (within 1 µs); a few frame
    // intervals after it are enough for the decoder to find that frame (even after a dropped
    // one) and stop.
    let window = TimeWindow::new((start - 1e-6).max(0.0), start + 4.0 * interval)
        .map_err(EngineError::InvalidOptions)?;
    let decoded = decode::decode(
        clip,
        limits,
        &DecodeRequest {
            window: Some(window),
            roi: None,
            max_working_side: OVERLAY_MAX_SIDE,
            fps_hint: None,
        },
    )?;
    Ok((decoded.reading.preview_rgb, decoded.reading.scale))
}

/// What [`write_diagnostics`] wrote, per picture: one can fail while the other is written.
#[derive(Debug)]
pub struct WrittenPictures {
    pub overlay: Result<PathBuf, RenderError>,
    pub plot: Result<PathBuf, RenderError>,
}

/// Renders both pictures of a measurement of `clip` into `dir` (created if missing) as
/// [`OVERLAY_FILE`] and [`PLOT_FILE`]. Each file appears whole or not at all.
pub fn write_diagnostics(
    clip: &Path,
    limits: &DecodeLimits,
    m: &Measurement,
    dir: &Path,
) -> WrittenPictures {
    if let Err(source) = fs::create_dir_all(dir) {
        let failed = || RenderError::Write {
            path: dir.to_owned(),
            source: io::Error::new(source.kind(), source.to_string()),
        };
        return WrittenPictures {
            overlay: Err(failed()),
            plot: Err(failed()),
        };
    }
    let plot = render_plot(m).and_then(|png| write_atomically(&dir.join(PLOT_FILE), &png));
    let overlay = analysed_frame(clip, limits, m)
        .and_then(|(frame, scale)| render_overlay(&frame, scale, m))
        .and_then(|png| write_atomically(&dir.join(OVERLAY_FILE), &png));
    WrittenPictures { overlay, plot }
}

/// `spinrate estimate --diagnostics DIR`: writes both pictures and reports each on stderr
/// (stdout stays clean for `--json`). Returns whether both were written.
pub fn write_for_cli(clip: &Path, limits: &DecodeLimits, m: &Measurement, dir: &Path) -> bool {
    let written = write_diagnostics(clip, limits, m, dir);
    let mut all_written = true;
    for result in [written.overlay, written.plot] {
        match result {
            Ok(path) => eprintln!("diagnostics: wrote {}", path.display()),
            Err(error) => {
                eprintln!("error: {}: {error}", error.code());
                all_written = false;
            }
        }
    }
    all_written
}

fn write_atomically(path: &Path, bytes: &[u8]) -> Result<PathBuf, RenderError> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let temp = path.with_file_name(format!(".{name}.partial"));
    let failed = |source| RenderError::Write {
        path: path.to_owned(),
        source,
    };
    fs::write(&temp, bytes).map_err(failed)?;
    fs::rename(&temp, path).map_err(|source| {
        let _ = fs::remove_file(&temp);
        failed(source)
    })?;
    Ok(path.to_owned())
}

#[cfg(test)]
pub(crate) mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::engine::{
        Candidate, CandidateOrigin, ClipInfo, Diagnostics, EllipseParams, Flag, MethodEstimate,
        ProfilePoint, Status, TrackSummary,
    };

    /// A measurement of a disc of radius 100 display px centred at (160, 150) in a 320×300
    /// clip, turning at 60 RPM (360 °/s) for 2 s, with tracks on a ring.
    pub(crate) fn sample_measurement() -> Measurement {
        let object = EllipseParams {
            cx: 160.0,
            cy: 150.0,
            a: 100.0,
            b: 80.0,
            theta: 0.3,
        };
        let tracks = (0..24)
            .map(|i| {
                let phi = f64::from(i) * std::f64::consts::TAU / 24.0;
                let r = 40.0 + f64::from(i % 3) * 20.0;
                TrackSummary {
                    x: 160.0 + r * phi.cos(),
                    y: 150.0 + r * 0.8 * phi.sin(),
                    ellipse: Some(EllipseParams {
                        a: r,
                        b: r * 0.8,
                        ..object
                    }),
                    kept: i % 4 != 0,
                }
            })
            .collect();
        let times: Vec<f64> = (0..60).map(|i| f64::from(i) / 30.0).collect();
        Measurement {
            rpm: Some(60.02),
            rpm_uncertainty: Some(0.05),
            status: Status::Ambiguous,
            decided_by: None,
            candidates: vec![
                Candidate {
                    rpm: 60.02,
                    score: 0.97,
                    origin: CandidateOrigin::Measured,
                },
                Candidate {
                    rpm: 30.01,
                    score: 0.9,
                    origin: CandidateOrigin::Symmetry,
                },
            ],
            methods: vec![
                MethodEstimate {
                    method: "tracks".into(),
                    rpm: Some(59.8),
                    rpm_uncertainty: Some(0.3),
                    note: None,
                },
                MethodEstimate {
                    method: "polar".into(),
                    rpm: Some(60.02),
                    rpm_uncertainty: Some(0.05),
                    note: None,
                },
                MethodEstimate {
                    method: "similarity".into(),
                    rpm: None,
                    rpm_uncertainty: None,
                    note: Some("no repeat within the clip".into()),
                },
            ],
            profile: times
                .iter()
                .map(|&t| ProfilePoint {
                    t_s: t,
                    rpm: 60.0 + 0.3 * (t * 5.0).sin(),
                    rpm_uncertainty: 0.2,
                })
                .collect(),
            rpm_change_per_s: Some(0.01),
            flags: vec![Flag::SymmetricObject],
            timings_ms: BTreeMap::new(),
            clip: ClipInfo {
                width: 320,
                height: 300,
                duration_s: 2.0,
                frame_count: 60,
                measured_fps: 30.0,
                ..ClipInfo::default()
            },
            diagnostics: Diagnostics {
                object_ellipse: Some(object),
                tracks,
                tracks_total: 24,
                tracks_kept: 18,
                polar_ring: Some((0.2, 0.95)),
                angle_series: times
                    .iter()
                    .map(|&t| (t, 360.0 * t + (t * 9.0).sin()))
                    .collect(),
                angle_fit: Some((0.0, 360.1)),
                window: Some(TimeWindow {
                    start_s: 0.5,
                    end_s: 1.5,
                }),
                analysed_frames: 31,
                ..Diagnostics::default()
            },
        }
    }

    #[test]
    fn both_pictures_are_written_whole_and_a_missing_clip_fails_only_the_overlay() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("pictures");
        let written = write_diagnostics(
            &dir.path().join("no-such-clip.mp4"),
            &DecodeLimits::default(),
            &sample_measurement(),
            &out,
        );
        let plot = written.plot.expect("the plot needs no frame");
        assert_eq!(plot, out.join(PLOT_FILE));
        let decoded = image::load_from_memory(&fs::read(&plot).unwrap()).unwrap();
        assert_eq!(
            (decoded.width(), decoded.height()),
            (PLOT_WIDTH, PLOT_HEIGHT)
        );
        let error = written.overlay.expect_err("no clip, no frame");
        assert_eq!(error.code(), "frame_unreadable");
        let names: Vec<String> = fs::read_dir(&out)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, vec![PLOT_FILE.to_owned()], "no partial files left");
    }
}

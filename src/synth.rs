//! Synthetic clips of a spinning object with exact ground truth.
//!
//! Used by the engine's, the service's and the dashboard's tests, the README demo and the load
//! benchmark: no video files live in the repository, so tests render their own.
//!
//! Geometry conventions (the same as the engine's): pixel `(x, y)` has its centre at the
//! coordinates `(x, y)`, x to the right, y down; angles run from +x towards +y, so a positive
//! angle (and a positive `rpm`) is clockwise on screen.
//!
//! The scene: a static textured background, and on it a disc (radius `radius_frac` of half the
//! shorter side) whose texture turns by [`angle_at`] about the disc centre. A tilted view is an
//! affine camera: the disc's plane is compressed by `cos(tilt)` across the tilt axis, so the disc
//! shows as an ellipse whose major axis is the tilt axis. Camera shake translates the whole
//! picture (background included; one offset per frame, since the camera moves a fraction of a
//! pixel while the shutter is open); motion blur averages the turning texture over the open
//! shutter, centred on the frame time; sensor noise is added last.
//!
//! [`write_clip`] encodes with the `ffmpeg` CLI (libx264, yuv420p) and gives every frame the
//! presentation time [`frame_time`] returns, exactly: times are whole ticks of
//! [`TIME_BASE_HZ`], and the encoder, the filter graph and the MP4 track all use that time base.

use std::f64::consts::TAU;
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};

use serde::Serialize;
use thiserror::Error;

/// Ticks per second of every synthetic clip's timestamps (the usual MP4 video time base; it
/// divides evenly into 24, 25, 30, 50, 60, 120 and 240 fps and 30000/1001).
pub const TIME_BASE_HZ: u32 = 90_000;

/// Largest per-frame timestamp jitter: beyond it frames could swap order, and beyond 0.25
/// an interval can exceed 1.5 nominal intervals and look like a dropped frame.
pub const MAX_TIMESTAMP_JITTER_FRAC: f64 = 0.45;

/// What is painted on the spinning disc.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Pattern {
    /// Smooth coloured random texture with no symmetry.
    RandomTexture { seed: u64 },
    /// Grey, exactly `arms`-fold rotationally symmetric: textured arms like a fan's blades.
    Symmetric { arms: u32, seed: u64 },
    /// The `arms`-fold symmetric grey shape plus one coloured marker on the first arm. The
    /// marker changes colour but not luma, so the grey picture stays `arms`-fold symmetric and
    /// only colour tells the arms apart.
    Markers { arms: u32, seed: u64 },
}

impl Pattern {
    /// Parses `texture`, `symmetric:K` or `markers:K`.
    pub fn parse(text: &str, seed: u64) -> Result<Self, String> {
        let (kind, arms) = match text.split_once(':') {
            Some((kind, arms)) => (kind, Some(arms)),
            None => (text, None),
        };
        let parse_arms = |arms: Option<&str>| -> Result<u32, String> {
            let arms =
                arms.ok_or_else(|| format!("pattern {text:?} needs an arm count, e.g. {kind}:3"))?;
            arms.trim()
                .parse::<u32>()
                .map_err(|_| format!("arm count {arms:?} is not a whole number"))
        };
        match kind {
            "texture" if arms.is_none() => Ok(Self::RandomTexture { seed }),
            "symmetric" => Ok(Self::Symmetric {
                arms: parse_arms(arms)?,
                seed,
            }),
            "markers" => Ok(Self::Markers {
                arms: parse_arms(arms)?,
                seed,
            }),
            _ => Err(format!(
                "unknown pattern {text:?}: expected texture, symmetric:K or markers:K"
            )),
        }
    }

    /// Rotational symmetry of the grey (luma) picture: 1 = none.
    pub fn grey_symmetry_order(&self) -> u32 {
        match *self {
            Self::RandomTexture { .. } => 1,
            Self::Symmetric { arms, .. } | Self::Markers { arms, .. } => arms,
        }
    }

    /// Rotational symmetry of the full-colour picture: 1 = none.
    pub fn colour_symmetry_order(&self) -> u32 {
        match *self {
            Self::RandomTexture { .. } | Self::Markers { .. } => 1,
            Self::Symmetric { arms, .. } => arms,
        }
    }

    fn seed(&self) -> u64 {
        match *self {
            Self::RandomTexture { seed }
            | Self::Symmetric { seed, .. }
            | Self::Markers { seed, .. } => seed,
        }
    }
}

/// Everything that defines a synthetic clip. Two equal specs render identical pixels.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SynthSpec {
    /// Picture size in pixels; both even (yuv420p needs it).
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub frames: usize,
    /// Speed at t = 0; signed: + is clockwise on screen.
    pub rpm: f64,
    /// Constant angular acceleration, RPM per second. A slowing object (sign opposite to
    /// `rpm`) coasts to a stop and stays stopped; it never reverses.
    pub rpm_change_per_s: f64,
    /// Angle between the camera's axis and the rotation axis; 0 = looking straight down it.
    pub view_tilt_deg: f64,
    /// Direction of the tilt axis in the picture (degrees from +x towards +y): the disc's
    /// ellipse keeps its full radius along it and is compressed by `cos(tilt)` across it.
    pub tilt_axis_deg: f64,
    /// Disc radius as a fraction of half the shorter picture side.
    pub radius_frac: f64,
    /// Disc centre relative to the picture centre, pixels.
    pub centre_offset: (f64, f64),
    pub pattern: Pattern,
    /// Standard deviation of the sensor noise added to each channel, grey levels.
    pub noise_sigma: f64,
    /// Shutter open time as a fraction of the frame interval (0 = no motion blur).
    pub exposure_frac: f64,
    /// Amplitude of the camera shake: a smooth random translation of the whole picture.
    pub shake_px: f64,
    /// Seeds the static background, and (salted) the noise, the shake and the jitter.
    pub background_seed: u64,
    /// Variable frame rate: each frame's time moves by up to this fraction of the nominal
    /// interval (uniformly, the first frame stays at 0). Applies to the rendering time and the
    /// encoded timestamp alike. At most [`MAX_TIMESTAMP_JITTER_FRAC`]; keep it ≤ 0.25 if no
    /// interval may look like a dropped frame.
    pub timestamp_jitter_frac: f64,
}

impl Default for SynthSpec {
    fn default() -> Self {
        Self {
            width: 320,
            height: 320,
            fps: 30.0,
            frames: 60,
            rpm: 60.0,
            rpm_change_per_s: 0.0,
            view_tilt_deg: 0.0,
            tilt_axis_deg: 0.0,
            radius_frac: 0.8,
            centre_offset: (0.0, 0.0),
            pattern: Pattern::RandomTexture { seed: 1 },
            noise_sigma: 0.0,
            exposure_frac: 0.0,
            shake_px: 0.0,
            background_seed: 7,
            timestamp_jitter_frac: 0.0,
        }
    }
}

/// The facts a measurement of a synthetic clip should reproduce.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroundTruth {
    pub width: u32,
    pub height: u32,
    pub frames: usize,
    pub fps: f64,
    /// Time of the last frame, seconds.
    pub last_frame_s: f64,
    pub rpm_start: f64,
    /// Speed at the last frame's time.
    pub rpm_end: f64,
    /// Total angle turned between the first and the last frame, over that time.
    pub mean_rpm: f64,
    pub rpm_change_per_s: f64,
    /// The disc's outline: centre (pixels), semi-axes (pixels), major-axis direction (radians).
    pub centre_px: (f64, f64),
    pub semi_major_px: f64,
    pub semi_minor_px: f64,
    pub major_axis_rad: f64,
    pub view_tilt_deg: f64,
    pub grey_symmetry_order: u32,
    pub colour_symmetry_order: u32,
    pub pattern: Pattern,
}

#[derive(Debug, Error)]
pub enum SynthError {
    #[error("invalid synthetic clip: {0}")]
    InvalidSpec(String),
    #[error("could not run ffmpeg (is it installed and on PATH?): {0}")]
    FfmpegMissing(io::Error),
    #[error("ffmpeg failed ({status}): {stderr}")]
    Encode { status: String, stderr: String },
    #[error("I/O error: {0}")]
    Io(#[from] io::Error),
}

impl SynthSpec {
    pub fn validate(&self) -> Result<(), SynthError> {
        let fail = |message: String| Err(SynthError::InvalidSpec(message));
        if self.width < 16
            || self.height < 16
            || !self.width.is_multiple_of(2)
            || !self.height.is_multiple_of(2)
        {
            return fail(format!(
                "size {}×{} must be even and at least 16×16",
                self.width, self.height
            ));
        }
        if self.width > 8192 || self.height > 8192 {
            return fail(format!(
                "size {}×{} exceeds 8192×8192",
                self.width, self.height
            ));
        }
        if !(self.fps.is_finite() && self.fps > 0.0 && self.fps <= 10_000.0) {
            return fail(format!("fps {} must lie in (0, 10000]", self.fps));
        }
        if self.frames == 0 {
            return fail("a clip needs at least one frame".into());
        }
        if !(self.rpm.is_finite() && self.rpm_change_per_s.is_finite()) {
            return fail("rpm and rpm_change_per_s must be finite".into());
        }
        if !(0.0..=85.0).contains(&self.view_tilt_deg) || !self.tilt_axis_deg.is_finite() {
            return fail(format!(
                "view tilt {}° must lie in 0..=85 (and the tilt axis be finite)",
                self.view_tilt_deg
            ));
        }
        if !(self.radius_frac > 0.05 && self.radius_frac <= 1.0) {
            return fail(format!(
                "radius_frac {} must lie in (0.05, 1]",
                self.radius_frac
            ));
        }
        if !(self.centre_offset.0.is_finite() && self.centre_offset.1.is_finite()) {
            return fail("centre_offset must be finite".into());
        }
        if let Pattern::Symmetric { arms, .. } | Pattern::Markers { arms, .. } = self.pattern
            && !(1..=64).contains(&arms)
        {
            return fail(format!("arm count {arms} must lie in 1..=64"));
        }
        if !(self.noise_sigma >= 0.0 && self.noise_sigma <= 100.0) {
            return fail(format!(
                "noise sigma {} must lie in 0..=100",
                self.noise_sigma
            ));
        }
        if !(0.0..=1.0).contains(&self.exposure_frac) {
            return fail(format!("exposure {} must lie in 0..=1", self.exposure_frac));
        }
        if !(self.shake_px >= 0.0 && self.shake_px <= 0.25 * self.width.min(self.height) as f64) {
            return fail(format!(
                "shake {} px must lie between 0 and a quarter of the picture",
                self.shake_px
            ));
        }
        if !(0.0..=MAX_TIMESTAMP_JITTER_FRAC).contains(&self.timestamp_jitter_frac) {
            return fail(format!(
                "timestamp jitter {} must lie in 0..={MAX_TIMESTAMP_JITTER_FRAC}",
                self.timestamp_jitter_frac
            ));
        }
        Ok(())
    }

    /// Disc centre in pixel coordinates.
    pub fn centre_px(&self) -> (f64, f64) {
        (
            (self.width as f64 - 1.0) / 2.0 + self.centre_offset.0,
            (self.height as f64 - 1.0) / 2.0 + self.centre_offset.1,
        )
    }

    /// Disc radius in pixels (the ellipse's semi-major axis).
    pub fn radius_px(&self) -> f64 {
        self.radius_frac * self.width.min(self.height) as f64 / 2.0
    }

    pub fn ground_truth(&self) -> GroundTruth {
        let last = frame_time(self, self.frames - 1);
        let mean_rpm = if last > 0.0 {
            (angle_at(self, last) - angle_at(self, 0.0)) / last * 60.0 / TAU
        } else {
            self.rpm
        };
        GroundTruth {
            width: self.width,
            height: self.height,
            frames: self.frames,
            fps: self.fps,
            last_frame_s: last,
            rpm_start: rpm_at(self, 0.0),
            rpm_end: rpm_at(self, last),
            mean_rpm,
            rpm_change_per_s: self.rpm_change_per_s,
            centre_px: self.centre_px(),
            semi_major_px: self.radius_px(),
            semi_minor_px: self.radius_px() * self.view_tilt_deg.to_radians().cos(),
            major_axis_rad: self.tilt_axis_deg.to_radians(),
            view_tilt_deg: self.view_tilt_deg,
            grey_symmetry_order: self.pattern.grey_symmetry_order(),
            colour_symmetry_order: self.pattern.colour_symmetry_order(),
            pattern: self.pattern,
        }
    }
}

/// Time at which the object would stop, if it is slowing down.
fn stop_time(spec: &SynthSpec) -> Option<f64> {
    let (omega, alpha) = (spec.rpm, spec.rpm_change_per_s);
    (alpha != 0.0 && omega * alpha < 0.0).then(|| -omega / alpha)
}

/// Exact ground-truth rotation angle (radians, + clockwise on screen) at `t_s` seconds,
/// relative to the angle at t = 0. The renderer draws every sample with this function.
pub fn angle_at(spec: &SynthSpec, t_s: f64) -> f64 {
    let omega = spec.rpm * TAU / 60.0;
    let alpha = spec.rpm_change_per_s * TAU / 60.0;
    let t = stop_time(spec).map_or(t_s, |stop| t_s.min(stop));
    omega * t + 0.5 * alpha * t * t
}

/// Exact instantaneous speed (RPM, signed) at `t_s`.
pub fn rpm_at(spec: &SynthSpec, t_s: f64) -> f64 {
    let t = stop_time(spec).map_or(t_s, |stop| t_s.min(stop));
    spec.rpm + spec.rpm_change_per_s * t
}

/// Presentation timestamp of frame `index` in ticks of [`TIME_BASE_HZ`].
pub fn frame_pts(spec: &SynthSpec, index: usize) -> i64 {
    let jitter = if index == 0 || spec.timestamp_jitter_frac == 0.0 {
        0.0
    } else {
        let mut rng = SplitMix64::new(spec.background_seed ^ JITTER_SALT ^ index as u64);
        spec.timestamp_jitter_frac * (2.0 * rng.next_f64() - 1.0)
    };
    ((index as f64 + jitter) / spec.fps * TIME_BASE_HZ as f64).round() as i64
}

/// Presentation time of frame `index`, seconds (exactly what [`write_clip`] encodes).
pub fn frame_time(spec: &SynthSpec, index: usize) -> f64 {
    frame_pts(spec, index) as f64 / TIME_BASE_HZ as f64
}

/// Renders frame `index` as packed RGB24 rows; returns its time and the pixels.
///
/// # Panics
/// If the spec is invalid ([`SynthSpec::validate`]). Use [`Renderer`] to render many frames
/// of one spec without rebuilding its textures.
pub fn render_frame(spec: &SynthSpec, index: usize) -> (f64, Vec<u8>) {
    match Renderer::new(spec) {
        Ok(renderer) => renderer.frame(index),
        Err(error) => panic!("{error}"),
    }
}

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
    // The timestamps go in as a setpts expression: one `eq(N,i)*pts` term per frame, summed (a
    // flat sum, since FFmpeg's expression parser limits nesting depth). The filter graph is
    // read from a file because it can outgrow a command-line argument.
    let mut graph = format!("settb=1/{TIME_BASE_HZ},setpts='0");
    for index in 1..spec.frames {
        graph.push_str(&format!("+eq(N,{index})*{}", frame_pts(spec, index)));
    }
    graph.push('\'');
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

const JITTER_SALT: u64 = 0x6a09_e667_f3bc_c908;
const NOISE_SALT: u64 = 0xbb67_ae85_84ca_a73b;
const SHAKE_SALT: u64 = 0x3c6e_f372_fe94_f82b;
const COLOUR_SALT: u64 = 0xa54f_f53a_5f1d_36f1;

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

/// splitmix64: tiny, fast and good enough for textures and noise; fully deterministic.
#[derive(Debug, Clone)]
struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.state)
    }

    /// Uniform in [0, 1).
    fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Approximately standard normal: the sum of four 16-bit uniforms (Irwin–Hall), one draw.
    fn next_gaussian(&mut self) -> f64 {
        let bits = self.next_u64();
        let sum: f64 = (0..4)
            .map(|k| ((bits >> (16 * k)) & 0xffff) as f64 / 65535.0)
            .sum();
        (sum - 2.0) * 3f64.sqrt()
    }
}

fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Value noise: random values on an integer lattice, blended with a quintic fade so the field
/// and its slope are continuous. Range about ±1, standard deviation about 0.4.
fn value_noise(seed: u64, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (ix, iy) = (x0 as i64, y0 as i64);
    let lattice = |i: i64, j: i64| -> f64 {
        let h =
            mix64(seed ^ mix64((i as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ mix64(j as u64)));
        (h >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    };
    let fade = |t: f64| t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
    let (sx, sy) = (fade(fx), fade(fy));
    let top = lattice(ix, iy) + (lattice(ix + 1, iy) - lattice(ix, iy)) * sx;
    let bottom = lattice(ix, iy + 1) + (lattice(ix + 1, iy + 1) - lattice(ix, iy + 1)) * sx;
    top + (bottom - top) * sy
}

/// Sum of value-noise octaves, halving the cell each time, scaled to unit standard deviation.
/// The finest cell is `cell / 2^(octaves-1)`: the texture holds no detail finer than that, so
/// it survives resampling to the working resolution without aliasing.
fn fractal(seed: u64, x: f64, y: f64, cell: f64, octaves: u32) -> f64 {
    const WEIGHT_RATIO: f64 = 0.7;
    let mut sum = 0.0;
    let mut weight_sq = 0.0;
    let mut weight = 1.0;
    let mut cell = cell;
    for octave in 0..octaves {
        let octave_seed = mix64(seed.wrapping_add(octave as u64 + 1));
        sum += weight * value_noise(octave_seed, x / cell, y / cell);
        weight_sq += weight * weight;
        weight *= WEIGHT_RATIO;
        cell *= 0.5;
    }
    sum / weight_sq.sqrt() / 0.4
}

fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// RGB with the given luma: `chroma` = (B−Y, R−Y).
fn rgb_from_luma_chroma(luma: f64, b_minus_y: f64, r_minus_y: f64) -> [f32; 3] {
    let r = luma + r_minus_y;
    let b = luma + b_minus_y;
    let g = (luma - 0.299 * r - 0.114 * b) / 0.587;
    [r as f32, g as f32, b as f32]
}

/// A precomputed RGB image sampled bilinearly.
struct RgbTable {
    width: usize,
    height: usize,
    /// Table coordinates of the scene point (0, 0).
    origin: (f64, f64),
    /// RGB plus an unused lane: four-wide texels let the bilinear blend vectorise.
    data: Vec<[f32; 4]>,
}

impl RgbTable {
    fn build(
        width: usize,
        height: usize,
        origin: (f64, f64),
        colour: impl Fn(f64, f64) -> [f32; 3],
    ) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for j in 0..height {
            for i in 0..width {
                let [r, g, b] = colour(i as f64 - origin.0, j as f64 - origin.1);
                data.push([r, g, b, 0.0]);
            }
        }
        Self {
            width,
            height,
            origin,
            data,
        }
    }

    #[inline]
    fn sample(&self, x: f64, y: f64) -> [f32; 3] {
        let tx = (x + self.origin.0).clamp(0.0, (self.width - 2) as f64);
        let ty = (y + self.origin.1).clamp(0.0, (self.height - 2) as f64);
        let (i, j) = (tx as usize, ty as usize);
        let (fx, fy) = ((tx - i as f64) as f32, (ty - j as f64) as f32);
        let top = &self.data[j * self.width + i..][..2];
        let bottom = &self.data[(j + 1) * self.width + i..][..2];
        let weights = [
            (1.0 - fx) * (1.0 - fy),
            fx * (1.0 - fy),
            (1.0 - fx) * fy,
            fx * fy,
        ];
        let mut out = [0.0f32; 4];
        for (texel, weight) in [top[0], top[1], bottom[0], bottom[1]].iter().zip(weights) {
            for (o, t) in out.iter_mut().zip(texel) {
                *o += weight * t;
            }
        }
        [out[0], out[1], out[2]]
    }
}

/// Smooth random camera translation: three sines per axis with random frequencies (0.6–6 Hz)
/// and phases, weighted so the offset never exceeds the amplitude.
struct ShakePath {
    amplitude: f64,
    /// (weight, frequency Hz, phase x, phase y)
    components: [(f64, f64, f64, f64); 3],
}

impl ShakePath {
    fn new(amplitude: f64, seed: u64) -> Self {
        let mut rng = SplitMix64::new(seed);
        let mut component = |weight: f64, base_hz: f64| {
            (
                weight,
                base_hz * (0.75 + 0.5 * rng.next_f64()),
                TAU * rng.next_f64(),
                TAU * rng.next_f64(),
            )
        };
        let components = [
            component(0.6, 0.8),
            component(0.3, 2.1),
            component(0.1, 4.7),
        ];
        Self {
            amplitude,
            components,
        }
    }

    fn offset(&self, t: f64) -> (f64, f64) {
        if self.amplitude == 0.0 {
            return (0.0, 0.0);
        }
        let (mut x, mut y) = (0.0, 0.0);
        for &(weight, hz, phase_x, phase_y) in &self.components {
            x += weight * (TAU * hz * t + phase_x).sin();
            y += weight * (TAU * hz * t + phase_y).sin();
        }
        (self.amplitude * x, self.amplitude * y)
    }
}

/// The disc's orientation at evenly spread instants of the open shutter, for every sample
/// count up to the rim's need: `sets[n - 1]` holds n (cos, sin) pairs. A pixel at radius r
/// uses about one sample per pixel its texture travels, so the hub is cheap.
struct Shutter {
    sets: Vec<Vec<(f64, f64)>>,
    /// Samples a pixel needs per disc-plane pixel of radius.
    samples_per_radius_px: f64,
}

impl Shutter {
    fn samples_at(&self, r: f64) -> &[(f64, f64)] {
        let needed = (r * self.samples_per_radius_px).ceil() as usize;
        &self.sets[needed.clamp(1, self.sets.len()) - 1]
    }
}

/// Most shutter samples per pixel: enough for a rim travelling 64 pixels while the shutter is
/// open; faster spins get a slightly coarser blur.
const MAX_SHUTTER_SAMPLES: usize = 64;

/// Renders the frames of one spec; builds the object's and the background's textures once.
pub struct Renderer {
    spec: SynthSpec,
    centre: (f64, f64),
    radius: f64,
    /// Maps a picture offset from the disc centre to the disc's own (untilted) plane.
    to_disc: [f64; 4],
    /// Half-width, in disc units, of the band where the disc edge is anti-aliased.
    edge_band: f64,
    object: RgbTable,
    background: RgbTable,
    shake: ShakePath,
}

impl Renderer {
    pub fn new(spec: &SynthSpec) -> Result<Self, SynthError> {
        spec.validate()?;
        let radius = spec.radius_px();
        let (axis_cos, axis_sin) = (
            spec.tilt_axis_deg.to_radians().cos(),
            spec.tilt_axis_deg.to_radians().sin(),
        );
        let tilt_cos = spec.view_tilt_deg.to_radians().cos();
        // R(axis) · diag(1, 1/cos tilt) · R(axis)ᵀ: undo the compression across the tilt axis.
        let stretch = 1.0 / tilt_cos;
        let to_disc = [
            axis_cos * axis_cos + stretch * axis_sin * axis_sin,
            (1.0 - stretch) * axis_cos * axis_sin,
            (1.0 - stretch) * axis_cos * axis_sin,
            axis_sin * axis_sin + stretch * axis_cos * axis_cos,
        ];
        let side = 2 * radius.ceil() as usize + 6;
        let half = (side - 1) as f64 / 2.0;
        let pattern = spec.pattern;
        let object = RgbTable::build(side, side, (half, half), |u, v| {
            pattern_colour(pattern, radius, u, v)
        });
        let margin = spec.shake_px.ceil() as usize + 3;
        let cell = spec.width.min(spec.height) as f64 / 5.0;
        let background_seed = spec.background_seed;
        let background = RgbTable::build(
            spec.width as usize + 2 * margin,
            spec.height as usize + 2 * margin,
            (margin as f64, margin as f64),
            |x, y| {
                let luma = 100.0 + 45.0 * (0.6 * fractal(background_seed, x, y, cell, 4)).tanh();
                let tint = 12.0
                    * (0.6 * fractal(background_seed ^ COLOUR_SALT, x, y, 2.0 * cell, 2)).tanh();
                rgb_from_luma_chroma(luma, -tint - 8.0, tint + 8.0)
            },
        );
        Ok(Self {
            spec: spec.clone(),
            centre: spec.centre_px(),
            radius,
            to_disc,
            edge_band: 0.5 * stretch,
            object,
            background,
            shake: ShakePath::new(spec.shake_px, spec.background_seed ^ SHAKE_SALT),
        })
    }

    /// Renders frame `index`: its time and packed RGB24 rows.
    pub fn frame(&self, index: usize) -> (f64, Vec<u8>) {
        let spec = &self.spec;
        let t = frame_time(spec, index);
        let shutter = self.shutter(t);
        // Shake moves a fraction of a pixel while the shutter is open: one offset per frame.
        let (shake_x, shake_y) = self.shake.offset(t);
        let mut noise = SplitMix64::new(mix64(spec.background_seed ^ NOISE_SALT) ^ index as u64);
        let sigma = spec.noise_sigma as f32;
        let mut rgb = Vec::with_capacity(spec.width as usize * spec.height as usize * 3);
        for y in 0..spec.height {
            let scene_y = y as f64 - shake_y;
            for x in 0..spec.width {
                let colour = self.scene_colour(x as f64 - shake_x, scene_y, &shutter);
                for value in colour {
                    let value = if sigma > 0.0 {
                        value + sigma * noise.next_gaussian() as f32
                    } else {
                        value
                    };
                    // Round half up (the cast truncates a non-negative value).
                    rgb.push((value.clamp(0.0, 255.0) + 0.5) as u8);
                }
            }
        }
        (t, rgb)
    }

    /// Shutter samples centred on the frame time.
    fn shutter(&self, t: f64) -> Shutter {
        let spec = &self.spec;
        let open_s = spec.exposure_frac / spec.fps;
        let swept = (angle_at(spec, t + open_s / 2.0) - angle_at(spec, t - open_s / 2.0)).abs();
        let max_samples = ((swept * self.radius).ceil() as usize).clamp(1, MAX_SHUTTER_SAMPLES);
        let sets = (1..=max_samples)
            .map(|count| {
                (0..count)
                    .map(|k| {
                        let tau = t + open_s * ((k as f64 + 0.5) / count as f64 - 0.5);
                        let angle = angle_at(spec, tau);
                        (angle.cos(), angle.sin())
                    })
                    .collect()
            })
            .collect();
        Shutter {
            sets,
            samples_per_radius_px: swept,
        }
    }

    /// Colour of the scene point `(x, y)` (picture coordinates before the shake), averaged
    /// over the open shutter.
    #[inline]
    fn scene_colour(&self, x: f64, y: f64, shutter: &Shutter) -> [f32; 3] {
        let (dx, dy) = (x - self.centre.0, y - self.centre.1);
        let m = &self.to_disc;
        let (qx, qy) = (m[0] * dx + m[1] * dy, m[2] * dx + m[3] * dy);
        let r = (qx * qx + qy * qy).sqrt();
        if r >= self.radius + self.edge_band {
            return self.background.sample(x, y);
        }
        let samples = shutter.samples_at(r);
        let mut object = [0.0f32; 3];
        for &(cos, sin) in samples {
            // The texture point now at q was at R(−angle)·q when the clip began.
            let c = self
                .object
                .sample(cos * qx + sin * qy, -sin * qx + cos * qy);
            for k in 0..3 {
                object[k] += c[k];
            }
        }
        let weight = 1.0 / samples.len() as f32;
        let object = object.map(|c| c * weight);
        if r <= self.radius - self.edge_band {
            return object;
        }
        // Anti-aliased rim: coverage from the signed distance to the ellipse in picture pixels
        // (disc-plane distance over the rate it changes per picture pixel, |Mᵀ q̂|).
        let (gx, gy) = (m[0] * qx + m[2] * qy, m[1] * qx + m[3] * qy);
        let gradient = (gx * gx + gy * gy).sqrt() / r.max(1e-9);
        let coverage = (0.5 - (r - self.radius) / gradient).clamp(0.0, 1.0) as f32;
        let background = self.background.sample(x, y);
        let mut out = [0.0; 3];
        for c in 0..3 {
            out[c] = coverage * object[c] + (1.0 - coverage) * background[c];
        }
        out
    }
}

/// Colour of the disc's texture at disc-plane point `(u, v)` (pixels from the centre) at t = 0.
fn pattern_colour(pattern: Pattern, radius: f64, u: f64, v: f64) -> [f32; 3] {
    let cell = radius / 3.0;
    let seed = pattern.seed();
    match pattern {
        Pattern::RandomTexture { .. } => {
            let luma = 128.0 + 105.0 * (0.6 * fractal(seed, u, v, cell, 4)).tanh();
            let b_minus_y = 30.0 * (0.6 * fractal(seed ^ COLOUR_SALT, u, v, 1.5 * cell, 2)).tanh();
            let r_minus_y = 30.0 * (0.6 * fractal(seed ^ NOISE_SALT, u, v, 1.5 * cell, 2)).tanh();
            rgb_from_luma_chroma(luma, b_minus_y, r_minus_y)
        }
        Pattern::Symmetric { arms, .. } => {
            let luma = symmetric_luma(seed, arms, radius, u, v);
            [luma as f32; 3]
        }
        Pattern::Markers { arms, .. } => {
            // A narrower grey range leaves room for the marker's colour without clipping.
            let luma = 115.0 + 0.5 * (symmetric_luma(seed, arms, radius, u, v) - 128.0);
            let (mx, my) = (u - 0.62 * radius, v);
            let sigma = 0.09 * radius;
            let strength = 75.0 * (-(mx * mx + my * my) / (2.0 * sigma * sigma)).exp();
            // Red up, green down in the proportion that keeps luma unchanged.
            [
                (luma + strength) as f32,
                (luma - strength * 0.299 / 0.587) as f32,
                luma as f32,
            ]
        }
    }
}

/// Exactly `arms`-fold symmetric grey: the mean of the texture turned to each arm, plus arm
/// shapes that fade out towards the hub (where angular detail would be finer than a pixel).
fn symmetric_luma(seed: u64, arms: u32, radius: f64, u: f64, v: f64) -> f64 {
    let cell = radius / 3.0;
    let mut texture = 0.0;
    for arm in 0..arms {
        let a = TAU * arm as f64 / arms as f64;
        let (c, s) = (a.cos(), a.sin());
        texture += fractal(seed, c * u + s * v, -s * u + c * v, cell, 4);
    }
    texture /= (arms as f64).sqrt();
    let r = (u * u + v * v).sqrt();
    let phi = v.atan2(u);
    let arm_shape = smoothstep(-0.35, 0.35, (arms as f64 * phi).cos());
    let hub_fade = smoothstep(0.12 * radius, 0.3 * radius, r);
    (128.0 + 70.0 * (0.6 * texture).tanh() + 90.0 * (arm_shape - 0.5) * hub_fade).clamp(0.0, 255.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn luma(rgb: &[u8], width: usize, x: usize, y: usize) -> f64 {
        let i = (y * width + x) * 3;
        0.299 * rgb[i] as f64 + 0.587 * rgb[i + 1] as f64 + 0.114 * rgb[i + 2] as f64
    }

    #[test]
    fn angle_is_linear_at_constant_speed() {
        let spec = SynthSpec {
            rpm: 90.0,
            ..SynthSpec::default()
        };
        // 90 RPM = 1.5 rev/s = 3π rad/s.
        assert!((angle_at(&spec, 1.0) - 3.0 * PI).abs() < 1e-12);
        assert!((angle_at(&spec, 0.25) - 0.75 * PI).abs() < 1e-12);
        assert_eq!(angle_at(&spec, 0.0), 0.0);
        let reverse = SynthSpec { rpm: -90.0, ..spec };
        assert!((angle_at(&reverse, 1.0) + 3.0 * PI).abs() < 1e-12);
    }

    #[test]
    fn coasting_object_stops_and_stays_stopped() {
        let spec = SynthSpec {
            rpm: 60.0,
            rpm_change_per_s: -30.0,
            ..SynthSpec::default()
        };
        // Stops at t = 2 s after turning ½·60 RPM·2 s = 1 revolution.
        assert!((rpm_at(&spec, 1.0) - 30.0).abs() < 1e-12);
        assert!((angle_at(&spec, 2.0) - TAU).abs() < 1e-12);
        assert_eq!(angle_at(&spec, 5.0), angle_at(&spec, 2.0));
        assert_eq!(rpm_at(&spec, 5.0), 0.0);
        // Angle at 1 s: ω t + ½ α t² = 2π(1 − 0.25) rev.
        assert!((angle_at(&spec, 1.0) - TAU * 0.75).abs() < 1e-12);
        let truth = spec.ground_truth();
        assert!((truth.rpm_start - 60.0).abs() < 1e-12);
    }

    #[test]
    fn frame_times_are_whole_ticks_and_jitter_is_bounded() {
        let spec = SynthSpec {
            fps: 30.0,
            frames: 200,
            timestamp_jitter_frac: 0.2,
            ..SynthSpec::default()
        };
        assert_eq!(frame_pts(&spec, 0), 0);
        let mut moved = 0;
        for i in 1..spec.frames {
            let nominal = i as f64 * 3000.0;
            let pts = frame_pts(&spec, i) as f64;
            assert!((pts - nominal).abs() <= 0.2 * 3000.0 + 0.5);
            assert!(frame_pts(&spec, i) > frame_pts(&spec, i - 1));
            if (pts - nominal).abs() > 100.0 {
                moved += 1;
            }
        }
        assert!(moved > 100, "jitter moved only {moved} frames");
        let steady = SynthSpec {
            timestamp_jitter_frac: 0.0,
            fps: 25.0,
            ..spec
        };
        assert_eq!(frame_pts(&steady, 7), 7 * 3600);
        assert!((frame_time(&steady, 25) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn rendering_is_deterministic_and_textured() {
        let spec = SynthSpec {
            width: 96,
            height: 64,
            noise_sigma: 3.0,
            shake_px: 2.0,
            ..SynthSpec::default()
        };
        let renderer = Renderer::new(&spec).unwrap();
        let (t, a) = renderer.frame(5);
        let (_, b) = render_frame(&spec, 5);
        assert_eq!(a, b);
        assert_eq!(a.len(), 96 * 64 * 3);
        assert!((t - 5.0 / 30.0).abs() < 1e-12);
        let (_, other) = renderer.frame(6);
        assert_ne!(a, other);
        // Good contrast inside the disc.
        let lumas: Vec<f64> = (20..44)
            .flat_map(|y| (36..60).map(move |x| (x, y)))
            .map(|(x, y)| luma(&a, 96, x, y))
            .collect();
        let mean = lumas.iter().sum::<f64>() / lumas.len() as f64;
        let sd =
            (lumas.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / lumas.len() as f64).sqrt();
        assert!(sd > 20.0, "texture standard deviation {sd}");
    }

    #[test]
    fn texture_turns_by_the_ground_truth_angle_and_background_stays() {
        // 1/8 revolution between frames 0 and 1.
        let spec = SynthSpec {
            width: 128,
            height: 128,
            fps: 8.0,
            rpm: 60.0,
            ..SynthSpec::default()
        };
        let renderer = Renderer::new(&spec).unwrap();
        let (_, first) = renderer.frame(0);
        let (_, second) = renderer.frame(1);
        let (cx, cy) = spec.centre_px();
        let turn = angle_at(&spec, frame_time(&spec, 1));
        assert!((turn - PI / 4.0).abs() < 1e-12);
        let mut error = 0.0;
        let mut count = 0;
        for y in 0..128 {
            for x in 0..128 {
                let (dx, dy) = (x as f64 - cx, y as f64 - cy);
                let r = (dx * dx + dy * dy).sqrt();
                if r > 0.85 * spec.radius_px() {
                    continue;
                }
                // The point at angle φ+turn in frame 1 showed at φ in frame 0.
                let (c, s) = (turn.cos(), turn.sin());
                let (x0, y0) = (cx + c * dx + s * dy, cy - s * dx + c * dy);
                let (xi, yi) = (x0.round() as usize, y0.round() as usize);
                error += (luma(&second, 128, x, y) - luma(&first, 128, xi, yi)).abs();
                count += 1;
            }
        }
        let mean_error = error / count as f64;
        assert!(mean_error < 6.0, "rotated texture mismatch {mean_error}");
        // Far corners are background: identical in both frames.
        for (x, y) in [(1, 1), (126, 1), (1, 126), (126, 126)] {
            assert_eq!(luma(&first, 128, x, y), luma(&second, 128, x, y));
        }
        // Clockwise on screen: a point right of the centre moves down (towards +y).
        assert!(angle_at(&spec, 0.1) > 0.0);
    }

    #[test]
    fn blur_smears_the_rim_noise_has_its_sigma_and_shake_moves_the_background() {
        let base = SynthSpec {
            width: 128,
            height: 128,
            rpm: 300.0,
            ..SynthSpec::default()
        };
        let local_contrast = |spec: &SynthSpec, radius_frac: f64| {
            let (_, rgb) = render_frame(spec, 3);
            let (cx, cy) = spec.centre_px();
            let r = radius_frac * spec.radius_px();
            let ring: Vec<f64> = (0..360)
                .map(|deg| {
                    let a = (deg as f64).to_radians();
                    let (x, y) = ((cx + r * a.cos()).round(), (cy + r * a.sin()).round());
                    luma(&rgb, 128, x as usize, y as usize)
                })
                .collect();
            ring.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / ring.len() as f64
        };
        let blurred = SynthSpec {
            exposure_frac: 1.0,
            ..base.clone()
        };
        // 300 RPM at 30 fps: the rim sweeps 60° while the shutter is open.
        assert!(local_contrast(&blurred, 0.9) < 0.4 * local_contrast(&base, 0.9));
        // Near the hub the texture moves a few pixels at most: blur changes it far less.
        let (_, sharp) = render_frame(&base, 3);
        let (_, smeared) = render_frame(&blurred, 3);
        let (cx, cy) = base.centre_px();
        let change = |lo: f64, hi: f64| {
            let (mut sum, mut n) = (0.0, 0.0);
            for y in 0..128 {
                for x in 0..128 {
                    let r = (x as f64 - cx).hypot(y as f64 - cy) / base.radius_px();
                    if r >= lo && r < hi {
                        sum += (luma(&sharp, 128, x, y) - luma(&smeared, 128, x, y)).abs();
                        n += 1.0;
                    }
                }
            }
            sum / n
        };
        assert!(change(0.0, 0.15) < 0.5 * change(0.8, 0.95));

        let noisy = SynthSpec {
            noise_sigma: 5.0,
            ..base.clone()
        };
        let (_, clean) = render_frame(&base, 0);
        let (_, grainy) = render_frame(&noisy, 0);
        let diffs: Vec<f64> = clean
            .iter()
            .zip(&grainy)
            .filter(|&(&c, _)| c > 20 && c < 235)
            .map(|(&c, &g)| g as f64 - c as f64)
            .collect();
        let mean = diffs.iter().sum::<f64>() / diffs.len() as f64;
        let sd =
            (diffs.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / diffs.len() as f64).sqrt();
        assert!(
            mean.abs() < 0.1 && (sd - 5.0).abs() < 0.3,
            "noise mean {mean}, sd {sd}"
        );

        let shaky = SynthSpec {
            shake_px: 3.0,
            ..base
        };
        let path = ShakePath::new(3.0, 11);
        let largest = (0..500)
            .map(|i| {
                let (x, y) = path.offset(i as f64 * 0.01);
                x.abs().max(y.abs())
            })
            .fold(0.0, f64::max);
        assert!(
            largest <= 3.0 && largest > 1.0,
            "shake reaches {largest} px"
        );
        let renderer = Renderer::new(&shaky).unwrap();
        let (_, a) = renderer.frame(0);
        let (_, b) = renderer.frame(15);
        assert_ne!(luma(&a, 128, 2, 2), luma(&b, 128, 2, 2));
    }

    #[test]
    fn tilt_compresses_across_the_tilt_axis() {
        // Horizontal tilt axis, 60° tilt: the ellipse is R wide and R/2 tall.
        let spec = SynthSpec {
            width: 160,
            height: 160,
            view_tilt_deg: 60.0,
            tilt_axis_deg: 0.0,
            pattern: Pattern::Symmetric { arms: 3, seed: 2 },
            ..SynthSpec::default()
        };
        let renderer = Renderer::new(&spec).unwrap();
        let (cx, cy) = spec.centre_px();
        let radius = spec.radius_px();
        let b = radius * 0.5;
        // Inside along x at 0.95 R, outside along y at 1.1 b: compare with the background alone.
        let still = renderer.shutter(0.0);
        let on_disc = |x: f64, y: f64| {
            renderer.scene_colour(x, y, &still) != renderer.background.sample(x, y)
        };
        assert!(on_disc(cx + 0.95 * radius, cy));
        assert!(on_disc(cx, cy + 0.9 * b));
        assert!(!on_disc(cx, cy + 1.1 * b));
        assert!(!on_disc(cx + 1.05 * radius, cy));
        let truth = spec.ground_truth();
        assert!((truth.semi_minor_px - b).abs() < 1e-9);
    }

    #[test]
    fn symmetric_pattern_repeats_and_markers_break_it_only_in_colour() {
        let radius = 100.0;
        let turn = TAU / 3.0;
        let (c, s) = (turn.cos(), turn.sin());
        let mut grey_diff: f64 = 0.0;
        let mut colour_diff: f64 = 0.0;
        for &(u, v) in &[(62.0, 0.0), (40.0, 20.0), (-30.0, 55.0), (10.0, -70.0)] {
            let (ru, rv) = (c * u - s * v, s * u + c * v);
            let symmetric = Pattern::Symmetric { arms: 3, seed: 9 };
            let a = pattern_colour(symmetric, radius, u, v);
            let b = pattern_colour(symmetric, radius, ru, rv);
            grey_diff = grey_diff.max((a[0] - b[0]).abs() as f64);
            let markers = Pattern::Markers { arms: 3, seed: 9 };
            let a = pattern_colour(markers, radius, u, v);
            let b = pattern_colour(markers, radius, ru, rv);
            let luma =
                |p: [f32; 3]| 0.299 * p[0] as f64 + 0.587 * p[1] as f64 + 0.114 * p[2] as f64;
            grey_diff = grey_diff.max((luma(a) - luma(b)).abs());
            colour_diff = colour_diff.max((a[0] - b[0]).abs() as f64);
        }
        assert!(grey_diff < 1e-3, "symmetric luma differs by {grey_diff}");
        // The marker sits at (0.62 R, 0): its red excess shows there and not one arm over.
        assert!(colour_diff > 50.0, "marker colour difference {colour_diff}");
    }

    #[test]
    fn pattern_parsing_and_validation() {
        assert_eq!(
            Pattern::parse("markers:4", 3),
            Ok(Pattern::Markers { arms: 4, seed: 3 })
        );
        assert_eq!(
            Pattern::parse("texture", 3),
            Ok(Pattern::RandomTexture { seed: 3 })
        );
        assert!(Pattern::parse("symmetric", 3).is_err());
        assert!(Pattern::parse("stripes", 3).is_err());
        let odd = SynthSpec {
            width: 321,
            ..SynthSpec::default()
        };
        assert!(matches!(odd.validate(), Err(SynthError::InvalidSpec(_))));
        let jittery = SynthSpec {
            timestamp_jitter_frac: 0.6,
            ..SynthSpec::default()
        };
        assert!(jittery.validate().is_err());
        assert!(SynthSpec::default().validate().is_ok());
    }
}

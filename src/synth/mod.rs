//! Synthetic clips of a spinning object with exact ground truth.
//!
//! Used by the engine's, the service's and the dashboard's tests, the README demo and the load
//! benchmark: no video files live in the repository, so tests render their own.
//!
//! Geometry conventions (the same as the engine's): pixel `(x, y)` has its centre at the
//! coordinates `(x, y)`, x to the right, y down; angles run from +x towards +y, so a positive
//! angle (and a positive `rpm`) is clockwise on screen.
//!
//! The scene: a static textured background, and on it a rotor (radius `radius_frac` of half the
//! shorter side) that turns by [`angle_at`] about its centre: an opaque textured disc, or a fan
//! or a spoked wheel with the static scene showing between its blades or spokes. Static parts
//! can stand behind the rotor (a housing) and in front of it (a grille). A tilted view is an
//! affine camera: the rotor's plane is compressed by `cos(tilt)` across the tilt axis, so the
//! rotor's circle shows as an ellipse whose major axis is the tilt axis. Camera shake
//! translates the whole picture (background included); motion blur averages the rotor over the
//! open shutter, centred on the frame time, or with a rolling shutter on each row's own time
//! ([`row_time`]); sensor noise is added last.
//!
//! [`write_clip`] encodes with the `ffmpeg` CLI (libx264, yuv420p) and gives every frame the
//! presentation time [`frame_time`] returns, exactly: times are whole ticks of
//! [`TIME_BASE_HZ`], and the encoder, the filter graph and the MP4 track all use that time base.

mod encode;
mod noise;
mod objects;
mod pattern;
mod scene;
mod texture;

use std::f64::consts::TAU;
use std::io;

use serde::Serialize;
use thiserror::Error;

pub use encode::write_clip;
use noise::{JITTER_SALT, SplitMix64};
pub use pattern::{
    BladeWidth, Grille, MAX_FAN_BLADES, MAX_GRILLE_COUNT, MAX_SPOKES, Pattern, TRANSLUCENT_ALPHA,
};
pub use scene::Renderer;

/// Ticks per second of every synthetic clip's timestamps (the usual MP4 video time base; it
/// divides evenly into 24, 25, 30, 50, 60, 120 and 240 fps and 30000/1001).
pub const TIME_BASE_HZ: u32 = 90_000;

/// Largest per-frame timestamp jitter: beyond it frames could swap order, and beyond 0.25
/// an interval can exceed 1.5 nominal intervals and look like a dropped frame.
pub const MAX_TIMESTAMP_JITTER_FRAC: f64 = 0.45;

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
    /// Shutter open time as a fraction of the frame interval (0 = no motion blur); with a
    /// rolling shutter each row is open this long around its own time.
    pub exposure_frac: f64,
    /// Amplitude of the camera shake: a smooth random translation of the whole picture.
    pub shake_px: f64,
    /// Seeds the static background, and (salted) the noise, the shake and the jitter.
    pub background_seed: u64,
    /// Size of the background's texture patches as a fraction of the shorter picture side:
    /// 0.2 is a few soft patches, 0.03 a busy scene (foliage, a patterned wall) whose
    /// detail changes from one blade gap to the next.
    pub background_cell_frac: f64,
    /// Variable frame rate: each frame's time moves by up to this fraction of the nominal
    /// interval (uniformly, the first frame stays at 0). Applies to the rendering time and the
    /// encoded timestamp alike. At most [`MAX_TIMESTAMP_JITTER_FRAC`]; keep it ≤ 0.25 if no
    /// interval may look like a dropped frame.
    pub timestamp_jitter_frac: f64,
    /// A static guard drawn in front of the rotor (none by default).
    pub grille: Option<Grille>,
    /// A static textured back plate filling the rotor's circle behind it, so that what shows
    /// between blades or spokes is static texture rather than the scene's background.
    pub housing: bool,
    /// Rolling shutter: the rows are exposed top to bottom over this time, seconds; the middle
    /// of the picture at the frame time (see [`row_time`]). 0 = a global shutter. The
    /// motion blur and the camera shake follow each row's own time.
    pub readout_s: f64,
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
            background_cell_frac: 0.2,
            timestamp_jitter_frac: 0.0,
            grille: None,
            housing: false,
            readout_s: 0.0,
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
    /// Rotational symmetry of the moving part's luma and full-colour pictures: 1 = none (the
    /// static parts and the background do not count).
    pub grey_symmetry_order: u32,
    pub colour_symmetry_order: u32,
    /// Identical arms, blades or spokes, whether or not a mark tells them apart.
    pub arm_count: Option<u32>,
    pub pattern: Pattern,
    /// Shutter open time per row, seconds (the blur's length: `exposure_frac / fps`).
    pub exposure_s: f64,
    /// Rolling-shutter readout time from the first row to the last, seconds (0 = global).
    pub readout_s: f64,
    pub grille: Option<Grille>,
    pub housing: bool,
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
        self.validate_objects()?;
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

    /// The checks of what is in the scene and how the camera reads it out.
    fn validate_objects(&self) -> Result<(), SynthError> {
        let fail = |message: String| Err(SynthError::InvalidSpec(message));
        if let Some(arms) = self.pattern.arm_count()
            && !(1..=self.pattern.max_count()).contains(&arms)
        {
            return fail(format!(
                "arm count {arms} must lie in 1..={}",
                self.pattern.max_count()
            ));
        }
        if let Some(grille) = self.grille
            && !(1..=MAX_GRILLE_COUNT).contains(&grille.count())
        {
            return fail(format!(
                "grille count {} must lie in 1..={MAX_GRILLE_COUNT}",
                grille.count()
            ));
        }
        if !(0.0..=1.0).contains(&self.readout_s) {
            return fail(format!(
                "rolling-shutter readout {} s must lie in 0..=1",
                self.readout_s
            ));
        }
        // Patches below a hundredth of the picture would be finer than a pixel at small sizes.
        if !(0.01..=1.0).contains(&self.background_cell_frac) {
            return fail(format!(
                "background patch size {} must lie in 0.01..=1 of the picture",
                self.background_cell_frac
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
            arm_count: self.pattern.arm_count(),
            pattern: self.pattern,
            exposure_s: self.exposure_frac / self.fps,
            readout_s: self.readout_s,
            grille: self.grille,
            housing: self.housing,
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

/// Time at which row `y` of the frame presented at `frame_t` seconds is exposed (the centre
/// of its shutter): a rolling shutter reads rows top to bottom over `readout_s`, and the
/// frame's timestamp is the middle row's time, so the mean speed between frames is unchanged.
pub fn row_time(spec: &SynthSpec, frame_t: f64, y: u32) -> f64 {
    if spec.readout_s == 0.0 {
        return frame_t;
    }
    frame_t + (y as f64 / (spec.height - 1) as f64 - 0.5) * spec.readout_s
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

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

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
    fn validation() {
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
        let invalid = [
            SynthSpec {
                pattern: Pattern::parse("fan:13", 1).unwrap(),
                ..SynthSpec::default()
            },
            SynthSpec {
                pattern: Pattern::parse("spokes:0", 1).unwrap(),
                ..SynthSpec::default()
            },
            SynthSpec {
                grille: Some(Grille::Rings { count: 0 }),
                ..SynthSpec::default()
            },
            SynthSpec {
                readout_s: -0.01,
                ..SynthSpec::default()
            },
        ];
        for spec in invalid {
            assert!(spec.validate().is_err(), "{spec:?} passed");
        }
    }
}

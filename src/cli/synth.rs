//! `spinrate synth`: writes a synthetic clip of a spinning object and prints its ground truth.

use std::path::PathBuf;

use serde::Serialize;

use crate::synth::{self, Grille, GroundTruth, Pattern, SynthSpec};

#[derive(Debug, clap::Args)]
pub struct SynthArgs {
    /// Output file (.mp4, .mov or .m4v; H.264).
    pub out: PathBuf,
    /// Speed at the start, RPM; negative turns counter-clockwise on screen.
    #[arg(long, default_value_t = 60.0, allow_negative_numbers = true)]
    pub rpm: f64,
    /// Angular acceleration, RPM per second (opposite sign to --rpm: coasting to a stop).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub rpm_change: f64,
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    #[arg(long, default_value_t = 60)]
    pub frames: usize,
    /// Picture size, WxH (both even).
    #[arg(long, default_value = "320x320", value_parser = parse_size)]
    pub size: (u32, u32),
    /// Angle between the camera axis and the rotation axis, degrees.
    #[arg(long, default_value_t = 0.0)]
    pub tilt: f64,
    /// Direction of the tilt axis in the picture, degrees from +x towards +y.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub tilt_axis: f64,
    /// Disc radius as a fraction of half the shorter side.
    #[arg(long, default_value_t = 0.8)]
    pub radius: f64,
    /// What turns. An opaque disc: texture (random colour texture), symmetric:K (K identical
    /// grey arms) or markers:K (K arms, one marker differing in colour only). Open, with the
    /// static scene showing through: fan:K[:thin][:translucent][:marked] (K identical blades
    /// on a hub, 1 ≤ K ≤ 12; thin = 10° blades instead of 30°; translucent = blades at 42 %
    /// opacity; marked = a red band on one blade, differing in colour and luma) or
    /// spokes:K[:valve] (a wheel with K spokes, 1 ≤ K ≤ 36; valve = a brass valve on the rim).
    /// Modifiers in any order, e.g. fan:2:thin:marked.
    #[arg(long, default_value = "texture")]
    pub pattern: String,
    /// A static guard in front of the rotor: bars:N (N parallel bars across it) or rings:N
    /// (N concentric rings), 1 ≤ N ≤ 32.
    #[arg(long, value_parser = Grille::parse)]
    pub grille: Option<Grille>,
    /// A static textured back plate behind the rotor, filling its circle (shows between
    /// blades or spokes instead of the background).
    #[arg(long)]
    pub housing: bool,
    /// Sensor noise standard deviation, grey levels.
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Motion blur: shutter open as a fraction of the frame interval.
    #[arg(long, default_value_t = 0.0)]
    pub blur: f64,
    /// Rolling shutter: time to read the picture out from the top row to the bottom one,
    /// milliseconds (0 = global shutter). The middle row is exposed at the frame time.
    #[arg(long, default_value_t = 0.0)]
    pub rolling_shutter_ms: f64,
    /// Camera shake amplitude, pixels.
    #[arg(long, default_value_t = 0.0)]
    pub shake: f64,
    /// Per-frame timestamp jitter as a fraction of the frame interval (variable frame rate).
    #[arg(long, default_value_t = 0.0)]
    pub jitter: f64,
    /// Size of the background's texture patches, as a fraction of the shorter picture side
    /// (0.2: a few soft patches; 0.03: a busy scene).
    #[arg(long, default_value_t = 0.2)]
    pub background_cell: f64,
    /// Seeds the texture, the background, the noise, the shake and the jitter.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

fn parse_size(text: &str) -> Result<(u32, u32), String> {
    let (w, h) = text
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("size {text:?} is not WxH"))?;
    let side = |s: &str| {
        s.trim()
            .parse::<u32>()
            .map_err(|_| format!("size {text:?} is not WxH in whole pixels"))
    };
    Ok((side(w)?, side(h)?))
}

#[derive(Serialize)]
struct Report<'a> {
    path: String,
    #[serde(flatten)]
    truth: GroundTruth,
    spec: &'a SynthSpec,
}

pub fn run(args: SynthArgs) -> i32 {
    let pattern = match Pattern::parse(&args.pattern, args.seed) {
        Ok(pattern) => pattern,
        Err(message) => {
            eprintln!("spinrate synth: {message}");
            return 2;
        }
    };
    let spec = SynthSpec {
        width: args.size.0,
        height: args.size.1,
        fps: args.fps,
        frames: args.frames,
        rpm: args.rpm,
        rpm_change_per_s: args.rpm_change,
        view_tilt_deg: args.tilt,
        tilt_axis_deg: args.tilt_axis,
        radius_frac: args.radius,
        centre_offset: (0.0, 0.0),
        pattern,
        noise_sigma: args.noise,
        exposure_frac: args.blur,
        shake_px: args.shake,
        background_seed: args.seed.wrapping_add(1),
        background_cell_frac: args.background_cell,
        timestamp_jitter_frac: args.jitter,
        grille: args.grille,
        housing: args.housing,
        readout_s: args.rolling_shutter_ms / 1000.0,
    };
    match synth::write_clip(&spec, &args.out) {
        Ok(()) => {
            let report = Report {
                path: args.out.display().to_string(),
                truth: spec.ground_truth(),
                spec: &spec,
            };
            println!(
                "{}",
                serde_json::to_string(&report).expect("plain data serialises")
            );
            0
        }
        Err(error @ synth::SynthError::InvalidSpec(_)) => {
            eprintln!("spinrate synth: {error}");
            2
        }
        Err(error) => {
            eprintln!("spinrate synth: {error}");
            1
        }
    }
}

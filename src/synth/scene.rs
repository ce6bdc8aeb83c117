//! The renderer: composes the scene (background, housing, rotor, grille) for each frame,
//! averaging the rotor over the open shutter of each row.
//!
//! Layers, back to front: the static background; the static housing (if any) filling the
//! rotor's circle; the rotor (an opaque disc, or blades/spokes that let what is behind show
//! through); the static grille (if any). All but the background are drawn in the disc's own
//! plane, so they tilt with it. Only the rotor moves, so the shutter average is taken over
//! the rotor's premultiplied colour and composed once over what is behind: exact, since the
//! layers behind do not change while the shutter is open.

use std::f64::consts::TAU;

use super::noise::{
    COLOUR_SALT, HOUSING_SALT, NOISE_SALT, SHAKE_SALT, SplitMix64, fractal, mix64,
    rgb_from_luma_chroma,
};
use super::objects::{Rotor, grille_texel, housing_colour, over};
use super::texture::{RgbaTable, fill_rows_in_parallel};
use super::{SynthError, SynthSpec, angle_at, frame_time};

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

/// The rotor's orientation at evenly spread instants of the open shutter, for every sample
/// count up to the rim's need: `sets[n - 1]` holds n samples. A pixel at radius r uses about
/// one sample per pixel its texture travels, so the hub is cheap.
pub(super) struct Shutter {
    sets: Vec<Vec<ShutterSample>>,
    /// Samples a pixel needs per disc-plane pixel of radius.
    samples_per_radius_px: f64,
}

#[derive(Clone, Copy)]
pub(super) struct ShutterSample {
    angle: f64,
    cos: f64,
    sin: f64,
}

impl Shutter {
    /// Samples of the rotor's angle over an exposure of `open_s` centred on `t`.
    fn new(spec: &SynthSpec, t: f64, open_s: f64, radius: f64) -> Self {
        let swept = (angle_at(spec, t + open_s / 2.0) - angle_at(spec, t - open_s / 2.0)).abs();
        let max_samples = ((swept * radius).ceil() as usize).clamp(1, MAX_SHUTTER_SAMPLES);
        let sets = (1..=max_samples)
            .map(|count| {
                (0..count)
                    .map(|k| {
                        let tau = t + open_s * ((k as f64 + 0.5) / count as f64 - 0.5);
                        let angle = angle_at(spec, tau);
                        ShutterSample {
                            angle,
                            cos: angle.cos(),
                            sin: angle.sin(),
                        }
                    })
                    .collect()
            })
            .collect();
        Self {
            sets,
            samples_per_radius_px: swept,
        }
    }

    fn samples_at(&self, r: f64) -> &[ShutterSample] {
        let needed = (r * self.samples_per_radius_px).ceil() as usize;
        &self.sets[needed.clamp(1, self.sets.len()) - 1]
    }
}

/// Most shutter samples per pixel: enough for a rim travelling 64 pixels while the shutter is
/// open; faster spins get a slightly coarser blur.
const MAX_SHUTTER_SAMPLES: usize = 64;

/// Renders the frames of one spec; builds the textures of every layer once.
pub struct Renderer {
    spec: SynthSpec,
    centre: (f64, f64),
    radius: f64,
    /// Maps a picture offset from the disc centre to the disc's own (untilted) plane.
    to_disc: [f64; 4],
    /// Half-width, in disc units, of the band where the disc edge is anti-aliased.
    edge_band: f64,
    rotor: Rotor,
    background: RgbaTable,
    housing: Option<RgbaTable>,
    /// Premultiplied, in the disc plane.
    grille: Option<RgbaTable>,
    shake: ShakePath,
}

impl Renderer {
    pub fn new(spec: &SynthSpec) -> Result<Self, SynthError> {
        spec.validate()?;
        let radius = spec.radius_px();
        let side = 2 * radius.ceil() as usize + 6;
        let half = (side - 1) as f64 / 2.0;
        let housing = spec.housing.then(|| {
            let seed = spec.background_seed ^ HOUSING_SALT;
            RgbaTable::opaque(side, side, (half, half), |u, v| {
                housing_colour(seed, radius, u, v)
            })
        });
        let grille = spec.grille.map(|grille| {
            RgbaTable::build(side, side, (half, half), |u, v| {
                grille_texel(grille, radius, u, v)
            })
        });
        Ok(Self {
            spec: spec.clone(),
            centre: spec.centre_px(),
            radius,
            to_disc: disc_plane_map(spec),
            edge_band: 0.5 * (1.0 / spec.view_tilt_deg.to_radians().cos()),
            rotor: Rotor::new(spec.pattern, radius, side),
            background: background_table(spec),
            housing,
            grille,
            shake: ShakePath::new(spec.shake_px, spec.background_seed ^ SHAKE_SALT),
        })
    }

    /// Renders frame `index`: its time and packed RGB24 rows.
    ///
    /// Rows are rendered on all cores (each row's noise is drawn from its own place in the
    /// frame's noise sequence, so the pixels do not depend on the thread count).
    pub fn frame(&self, index: usize) -> (f64, Vec<u8>) {
        let spec = &self.spec;
        let t = frame_time(spec, index);
        // Without a rolling shutter every row shares one exposure: sample it once.
        let global = (spec.readout_s == 0.0).then(|| self.shutter(t));
        let noise = SplitMix64::new(mix64(spec.background_seed ^ NOISE_SALT) ^ index as u64);
        let row_len = spec.width as usize * 3;
        let mut rgb = vec![0u8; row_len * spec.height as usize];
        fill_rows_in_parallel(&mut rgb, row_len, |y, row| {
            let noise = noise.skipped((y * row_len) as u64);
            self.render_row(y as u32, t, global.as_ref(), noise, row);
        });
        (t, rgb)
    }

    /// Renders row `y` of the frame at `frame_t` into `out`, with sensor noise from `noise`;
    /// `global` holds the shutter samples every row shares, if they do.
    fn render_row(
        &self,
        y: u32,
        frame_t: f64,
        global: Option<&Shutter>,
        mut noise: SplitMix64,
        out: &mut [u8],
    ) {
        let t_row = super::row_time(&self.spec, frame_t, y);
        let own_shutter;
        let shutter = match global {
            Some(shutter) => shutter,
            None => {
                own_shutter = self.shutter(t_row);
                &own_shutter
            }
        };
        // The camera moves a fraction of a pixel while the shutter is open: one offset per
        // row (so per frame without a rolling shutter).
        let (shake_x, shake_y) = self.shake.offset(t_row);
        let sigma = self.spec.noise_sigma as f32;
        let scene_y = y as f64 - shake_y;
        for (x, pixel) in out.chunks_exact_mut(3).enumerate() {
            let colour = self.scene_colour(x as f64 - shake_x, scene_y, shutter);
            for (value, byte) in colour.into_iter().zip(pixel) {
                let value = if sigma > 0.0 {
                    value + sigma * noise.next_gaussian() as f32
                } else {
                    value
                };
                // Round half up (the cast truncates a non-negative value).
                *byte = (value.clamp(0.0, 255.0) + 0.5) as u8;
            }
        }
    }

    /// Shutter samples centred on `t`.
    fn shutter(&self, t: f64) -> Shutter {
        Shutter::new(
            &self.spec,
            t,
            self.spec.exposure_frac / self.spec.fps,
            self.radius,
        )
    }

    /// Colour of the scene point `(x, y)` (picture coordinates before the shake), averaged
    /// over the open shutter.
    #[inline]
    fn scene_colour(&self, x: f64, y: f64, shutter: &Shutter) -> [f32; 3] {
        let (dx, dy) = (x - self.centre.0, y - self.centre.1);
        let m = &self.to_disc;
        let q = (m[0] * dx + m[1] * dy, m[2] * dx + m[3] * dy);
        let r = (q.0 * q.0 + q.1 * q.1).sqrt();
        if r >= self.radius + self.edge_band {
            return self.background.sample(x, y);
        }
        let samples = shutter.samples_at(r);
        let moving = match &self.rotor {
            Rotor::Disc(texture) => self.disc_colour(texture, (x, y), q, r, samples),
            Rotor::Open(rotor) => {
                let angles = samples.iter().map(|s| s.angle);
                let front = rotor.average(r, q.1.atan2(q.0), angles);
                let [red, green, blue, _] = over(front, self.behind((x, y), q, r));
                [red, green, blue]
            }
        };
        match &self.grille {
            Some(grille) => {
                let [r, g, b, _] = over(grille.sample_rgba(q.0, q.1), opaque(moving));
                [r, g, b]
            }
            None => moving,
        }
    }

    /// The opaque disc at disc-plane point `q` (radius `r`), over what is behind at its rim.
    #[inline]
    fn disc_colour(
        &self,
        texture: &RgbaTable,
        (x, y): (f64, f64),
        (qx, qy): (f64, f64),
        r: f64,
        samples: &[ShutterSample],
    ) -> [f32; 3] {
        let mut object = [0.0f32; 3];
        for &ShutterSample { cos, sin, .. } in samples {
            // The texture point now at q was at R(−angle)·q when the clip began.
            let c = texture.sample(cos * qx + sin * qy, -sin * qx + cos * qy);
            for k in 0..3 {
                object[k] += c[k];
            }
        }
        let weight = 1.0 / samples.len() as f32;
        let object = object.map(|c| c * weight);
        if r <= self.radius - self.edge_band {
            return object;
        }
        let coverage = self.rim_coverage((qx, qy), r);
        let [br, bg, bb, _] = self.behind((x, y), (qx, qy), r);
        let background = [br, bg, bb];
        let mut out = [0.0; 3];
        for c in 0..3 {
            out[c] = coverage * object[c] + (1.0 - coverage) * background[c];
        }
        out
    }

    /// The static scene behind the rotor: the housing within the rotor's circle (if there is
    /// one), else the background.
    #[inline]
    fn behind(&self, (x, y): (f64, f64), q: (f64, f64), r: f64) -> [f32; 4] {
        let background = opaque(self.background.sample(x, y));
        let Some(housing) = &self.housing else {
            return background;
        };
        let plate = opaque(housing.sample(q.0, q.1));
        if r <= self.radius - self.edge_band {
            return plate;
        }
        let coverage = self.rim_coverage(q, r);
        std::array::from_fn(|c| coverage * plate[c] + (1.0 - coverage) * background[c])
    }

    /// Anti-aliased rim: coverage from the signed distance to the ellipse in picture pixels
    /// (disc-plane distance over the rate it changes per picture pixel, |Mᵀ q̂|).
    #[inline]
    fn rim_coverage(&self, (qx, qy): (f64, f64), r: f64) -> f32 {
        let m = &self.to_disc;
        let (gx, gy) = (m[0] * qx + m[2] * qy, m[1] * qx + m[3] * qy);
        let gradient = (gx * gx + gy * gy).sqrt() / r.max(1e-9);
        (0.5 - (r - self.radius) / gradient).clamp(0.0, 1.0) as f32
    }
}

fn opaque([r, g, b]: [f32; 3]) -> [f32; 4] {
    [r, g, b, 1.0]
}

/// R(axis) · diag(1, 1/cos tilt) · R(axis)ᵀ: maps a picture offset from the disc centre to the
/// disc's own plane, undoing the compression across the tilt axis.
fn disc_plane_map(spec: &SynthSpec) -> [f64; 4] {
    let (axis_sin, axis_cos) = spec.tilt_axis_deg.to_radians().sin_cos();
    let stretch = 1.0 / spec.view_tilt_deg.to_radians().cos();
    [
        axis_cos * axis_cos + stretch * axis_sin * axis_sin,
        (1.0 - stretch) * axis_cos * axis_sin,
        (1.0 - stretch) * axis_cos * axis_sin,
        axis_sin * axis_sin + stretch * axis_cos * axis_cos,
    ]
}

/// The static background, with a margin for the shake.
fn background_table(spec: &SynthSpec) -> RgbaTable {
    let margin = spec.shake_px.ceil() as usize + 3;
    let cell = spec.width.min(spec.height) as f64 * spec.background_cell_frac;
    let seed = spec.background_seed;
    RgbaTable::opaque(
        spec.width as usize + 2 * margin,
        spec.height as usize + 2 * margin,
        (margin as f64, margin as f64),
        |x, y| {
            let luma = 100.0 + 45.0 * (0.6 * fractal(seed, x, y, cell, 4)).tanh();
            let tint = 12.0 * (0.6 * fractal(seed ^ COLOUR_SALT, x, y, 2.0 * cell, 2)).tanh();
            rgb_from_luma_chroma(luma, -tint - 8.0, tint + 8.0)
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{Grille, Pattern, render_frame, row_time};
    use std::f64::consts::PI;

    fn luma(rgb: &[u8], width: usize, x: usize, y: usize) -> f64 {
        let i = (y * width + x) * 3;
        0.299 * rgb[i] as f64 + 0.587 * rgb[i + 1] as f64 + 0.114 * rgb[i + 2] as f64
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

    fn fan(blades: u32) -> Pattern {
        Pattern::parse(&format!("fan:{blades}"), 5).unwrap()
    }

    /// A spec whose frame `n` shows the rotor turned by `n · step_rad` (fps 10).
    fn stepping(pattern: Pattern, step_rad: f64) -> SynthSpec {
        SynthSpec {
            width: 160,
            height: 128,
            fps: 10.0,
            rpm: step_rad * 10.0 * 60.0 / TAU,
            pattern,
            ..SynthSpec::default()
        }
    }

    fn max_difference(a: &[u8], b: &[u8]) -> u8 {
        a.iter()
            .zip(b)
            .map(|(p, q)| p.abs_diff(*q))
            .max()
            .unwrap_or(0)
    }

    #[test]
    fn open_rotors_repeat_after_one_pitch_and_marks_break_that() {
        let cases = [
            ("fan:2:thin", false),
            ("fan:3", false),
            ("fan:5:translucent", false),
            ("spokes:7", false),
            ("fan:3:marked", true),
            ("fan:4:thin:marked", true),
            ("spokes:5:valve", true),
        ];
        for (text, marked) in cases {
            let pattern = Pattern::parse(text, 3).unwrap();
            let pitch = TAU / pattern.arm_count().unwrap() as f64;
            for (tilt, housing) in [(0.0, false), (35.0, true)] {
                let spec = SynthSpec {
                    view_tilt_deg: tilt,
                    tilt_axis_deg: 20.0,
                    housing,
                    ..stepping(pattern, pitch / 2.0)
                };
                let renderer = Renderer::new(&spec).unwrap();
                let (_, start) = renderer.frame(0);
                let (_, half_turned) = renderer.frame(1);
                let (_, turned) = renderer.frame(2);
                let after_pitch = max_difference(&start, &turned);
                assert!(
                    max_difference(&start, &half_turned) > 60,
                    "{text}: half a pitch looks the same"
                );
                if marked {
                    assert!(after_pitch > 40, "{text}: mark invisible ({after_pitch})");
                } else {
                    assert!(
                        after_pitch <= 1,
                        "{text}: one pitch on differs by {after_pitch}"
                    );
                }
            }
        }
    }

    #[test]
    fn marks_change_luma_as_well_as_colour() {
        for text in ["fan:3:marked", "spokes:6:valve"] {
            let pattern = Pattern::parse(text, 3).unwrap();
            let spec = stepping(pattern, TAU / pattern.arm_count().unwrap() as f64);
            let renderer = Renderer::new(&spec).unwrap();
            let (_, a) = renderer.frame(0);
            let (_, b) = renderer.frame(1);
            let biggest = (0..a.len() / 3)
                .map(|i| (luma(&a, 1, i, 0) - luma(&b, 1, i, 0)).abs())
                .fold(0.0, f64::max);
            assert!(biggest > 30.0, "{text}: the mark changes luma by {biggest}");
            assert_eq!(spec.ground_truth().grey_symmetry_order, 1);
        }
    }

    /// Pixel nearest the disc-plane point at `fraction` of the radius in direction `deg`
    /// (face-on view, so the disc plane is the picture).
    fn pixel_at(spec: &SynthSpec, fraction: f64, deg: f64) -> (usize, usize) {
        let (cx, cy) = spec.centre_px();
        let r = fraction * spec.radius_px();
        let a = deg.to_radians();
        (
            (cx + r * a.cos()).round() as usize,
            (cy + r * a.sin()).round() as usize,
        )
    }

    #[test]
    fn the_scene_behind_shows_between_blades_and_through_translucent_ones() {
        for housing in [false, true] {
            let spec = SynthSpec {
                housing,
                ..stepping(fan(3), 0.0)
            };
            let renderer = Renderer::new(&spec).unwrap();
            let (_, rgb) = renderer.frame(0);
            let (cx, cy) = spec.centre_px();
            let behind = |x: usize, y: usize| match &renderer.housing {
                Some(plate) => plate.sample(x as f64 - cx, y as f64 - cy),
                None => renderer.background.sample(x as f64, y as f64),
            };
            // Blades along 0°, 120° and 240° (swept ahead a little towards the tips).
            for (fraction, deg) in [(0.5, 60.0), (0.7, 180.0), (0.9, 300.0), (0.4, -60.0)] {
                let (x, y) = pixel_at(&spec, fraction, deg);
                let i = (y * spec.width as usize + x) * 3;
                for (c, expected) in behind(x, y).into_iter().enumerate() {
                    let got = rgb[i + c] as f32;
                    assert!((got - expected).abs() <= 0.5, "{got} vs {expected} behind");
                }
            }
        }
        let seen_on_blade = |pattern: &str, housing: bool| {
            let spec = SynthSpec {
                housing,
                ..stepping(Pattern::parse(pattern, 5).unwrap(), 0.0)
            };
            let (x, y) = pixel_at(&spec, 0.5, 0.0);
            luma(&render_frame(&spec, 0).1, spec.width as usize, x, y)
        };
        // An opaque blade hides the housing; a translucent one lets it show.
        assert_eq!(seen_on_blade("fan:3", false), seen_on_blade("fan:3", true));
        let change =
            seen_on_blade("fan:3:translucent", false) - seen_on_blade("fan:3:translucent", true);
        assert!(
            change.abs() > 5.0,
            "housing changes a translucent blade by {change}"
        );
        assert_ne!(
            seen_on_blade("fan:3", false),
            seen_on_blade("fan:3:translucent", false)
        );
    }

    #[test]
    fn grille_and_housing_stand_still_while_the_rotor_turns() {
        for grille in [Grille::Bars { count: 4 }, Grille::Rings { count: 3 }] {
            let spec = SynthSpec {
                grille: Some(grille),
                housing: true,
                exposure_frac: 0.5,
                ..stepping(fan(3), 0.4)
            };
            let renderer = Renderer::new(&spec).unwrap();
            let frames: Vec<Vec<u8>> = (0..4).map(|i| renderer.frame(i).1).collect();
            let (cx, cy) = spec.centre_px();
            let grille_table = renderer.grille.as_ref().unwrap();
            let (mut on_grille, mut moving) = (0, 0);
            for y in 0..spec.height as usize {
                for x in 0..spec.width as usize {
                    let i = (y * spec.width as usize + x) * 3;
                    let covered = grille_table.sample_rgba(x as f64 - cx, y as f64 - cy)[3];
                    let still = frames.iter().all(|f| f[i..i + 3] == frames[0][i..i + 3]);
                    if covered > 0.999 {
                        on_grille += 1;
                        assert!(still, "{grille:?} moved at ({x}, {y})");
                    } else if !still {
                        moving += 1;
                    }
                }
            }
            assert!(
                on_grille > 200 && moving > 2000,
                "{on_grille} on the grille, {moving} moving"
            );
        }
    }

    #[test]
    fn rolling_shutter_rows_are_exposed_at_their_own_time() {
        // Rows 16 and 79 of 96 read 0.05 s before and after the middle: with the frame at
        // 0.1 s (10 fps) they show what global-shutter frames 1 and 3 at 20 fps show. The
        // exposure (0.05 s) is the same in both.
        let (height, early, late) = (96u32, 16usize, 79usize);
        let readout_s = 0.05 / (0.5 - early as f64 / (height - 1) as f64);
        for pattern in [
            Pattern::RandomTexture { seed: 4 },
            Pattern::parse("fan:3:marked", 4).unwrap(),
        ] {
            let global = SynthSpec {
                width: 96,
                height,
                fps: 20.0,
                rpm: 150.0,
                exposure_frac: 1.0,
                pattern,
                ..SynthSpec::default()
            };
            let rolling = SynthSpec {
                fps: 10.0,
                exposure_frac: 0.5,
                readout_s,
                ..global.clone()
            };
            assert!((row_time(&rolling, 0.1, early as u32) - 0.05).abs() < 1e-12);
            let row = |rgb: &[u8], y: usize| rgb[y * 96 * 3..(y + 1) * 96 * 3].to_vec();
            let (_, frame) = render_frame(&rolling, 1);
            let shot = |index| render_frame(&global, index).1;
            assert!(max_difference(&row(&frame, early), &row(&shot(1), early)) <= 1);
            assert!(max_difference(&row(&frame, late), &row(&shot(3), late)) <= 1);
            // A global shutter at the frame's own time shows those rows elsewhere.
            assert!(max_difference(&row(&frame, early), &row(&shot(2), early)) > 30);
            assert!(max_difference(&row(&frame, late), &row(&shot(2), late)) > 30);
            let truth = rolling.ground_truth();
            assert_eq!((truth.exposure_s, truth.readout_s), (0.05, readout_s));
            assert!((truth.mean_rpm - 150.0).abs() < 1e-9);
        }
    }
}

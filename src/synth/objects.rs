//! The objects of the scene: what the rotor looks like (an opaque textured disc, a fan, a
//! spoked wheel) and the static parts around it (a housing behind, a grille in front). Every
//! shape is drawn in the disc's own plane, in pixels from the rotation centre, at t = 0.

use std::f64::consts::TAU;

use super::noise::{COLOUR_SALT, NOISE_SALT, fractal, rgb_from_luma_chroma, smoothstep};
use super::pattern::{BladeWidth, Grille, Pattern, TRANSLUCENT_ALPHA};
use super::texture::{PolarTable, RgbaTable};

/// Colour of the disc's texture at disc-plane point `(u, v)` (pixels from the centre) at t = 0.
pub(super) fn pattern_colour(pattern: Pattern, radius: f64, u: f64, v: f64) -> [f32; 3] {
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
        Pattern::Fan { .. } | Pattern::Spokes { .. } => {
            unreachable!("open rotors are drawn from polar tables (Rotor::new)")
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

/// Premultiplied `front` over premultiplied `back`.
#[inline]
pub(super) fn over(front: [f32; 4], back: [f32; 4]) -> [f32; 4] {
    let rest = 1.0 - front[3];
    [
        front[0] + rest * back[0],
        front[1] + rest * back[1],
        front[2] + rest * back[2],
        front[3] + rest * back[3],
    ]
}

/// Premultiplied RGBA from a straight colour and its coverage.
fn premultiply([r, g, b]: [f32; 3], alpha: f64) -> [f32; 4] {
    let a = alpha as f32;
    [r * a, g * a, b * a, a]
}

/// Coverage of a shape whose signed distance (pixels, + inside) is `d`: a one-pixel ramp.
fn coverage(d: f64) -> f64 {
    (d + 0.5).clamp(0.0, 1.0)
}

/// What turns.
pub(super) enum Rotor {
    /// An opaque disc: its texture at t = 0 as a Cartesian table.
    Disc(RgbaTable),
    /// Blades or spokes with the scene behind showing between them.
    Open(OpenRotor),
}

impl Rotor {
    /// `side`: the Cartesian table's width and height, centred on the rotation centre.
    pub(super) fn new(pattern: Pattern, radius: f64, side: usize) -> Self {
        let half = (side - 1) as f64 / 2.0;
        if pattern.is_opaque_disc() {
            Self::Disc(RgbaTable::opaque(side, side, (half, half), |u, v| {
                pattern_colour(pattern, radius, u, v)
            }))
        } else {
            Self::Open(OpenRotor::new(pattern, radius))
        }
    }
}

/// A rotor of `count` identical sectors, the first optionally marked.
pub(super) struct OpenRotor {
    /// Sectors per radian (1 / pitch).
    sectors_per_rad: f64,
    count: i64,
    plain: PolarTable,
    /// The first sector's own table when a mark sets it apart from the others.
    first: Option<PolarTable>,
}

impl OpenRotor {
    fn new(pattern: Pattern, radius: f64) -> Self {
        let count = pattern.arm_count().expect("open rotors have arms");
        let pitch = TAU / count as f64;
        // One column per pixel of arc at the rim, one row per pixel of radius.
        let cols = ((radius * pitch).ceil() as usize).max(16);
        let rows = radius.ceil() as usize + 3;
        let (plain, first) = match pattern {
            Pattern::Fan {
                blade_width,
                translucent,
                marked,
                seed,
                ..
            } => {
                let fan = FanShape::new(radius, count, blade_width, translucent, seed);
                let table = |marked| {
                    PolarTable::build(rows, cols, pitch, |r, psi| fan.texel(r, psi, marked))
                };
                (table(false), marked.then(|| table(true)))
            }
            Pattern::Spokes { valve, seed, .. } => {
                let wheel = WheelShape::new(radius, pitch, seed);
                let table = |valve| {
                    PolarTable::build(rows, cols, pitch, |r, psi| wheel.texel(r, psi, valve))
                };
                (table(false), valve.then(|| table(true)))
            }
            _ => unreachable!("opaque discs are drawn from a Cartesian table"),
        };
        Self {
            sectors_per_rad: 1.0 / pitch,
            count: count as i64,
            plain,
            first,
        }
    }

    /// Mean premultiplied colour at disc-plane radius `r` and direction `phi` (radians) over
    /// the rotor angles `angles` (the open shutter).
    #[inline]
    pub(super) fn average(
        &self,
        r: f64,
        phi: f64,
        angles: impl ExactSizeIterator<Item = f64>,
    ) -> [f32; 4] {
        let row = self.plain.row_pos(r);
        let cols = self.plain.cols() as f64;
        // Sector k spans blade k's axis ± half a pitch: shift by half a sector so floor() finds it.
        let at = phi * self.sectors_per_rad + 0.5;
        let n = angles.len();
        let mut sum = [0.0f32; 4];
        for angle in angles {
            let u = at - angle * self.sectors_per_rad;
            // floor(u) through the integer conversion: without SSE4.1, f64::floor is a call.
            let truncated = u as i64;
            let sector = truncated - i64::from((truncated as f64) > u);
            let table = match &self.first {
                Some(first) if sector.rem_euclid(self.count) == 0 => first,
                _ => &self.plain,
            };
            let texel = table.sample(row, (u - sector as f64) * cols);
            for (s, t) in sum.iter_mut().zip(texel) {
                *s += t;
            }
        }
        let weight = 1.0 / n as f32;
        sum.map(|s| s * weight)
    }
}

/// A fan's blade and hub, in polar coordinates about one blade's axis.
struct FanShape {
    radius: f64,
    hub: f64,
    /// Half the blade's full angular width, radians.
    half_width: f64,
    /// How far the tip's centre line leads the root's (a swept blade), radians.
    sweep: f64,
    pitch: f64,
    alpha: f64,
    seed: u64,
}

impl FanShape {
    fn new(radius: f64, blades: u32, width: BladeWidth, translucent: bool, seed: u64) -> Self {
        let full_width = width.radians(blades);
        Self {
            radius,
            hub: 0.16 * radius,
            half_width: full_width / 2.0,
            // Swept by 40 % of the width: the blade's far edge stays within 0.9 widths, less
            // than half a pitch (BladeWidth::radians), so a blade never crosses its sector.
            sweep: 0.4 * full_width,
            pitch: TAU / blades as f64,
            alpha: if translucent {
                TRANSLUCENT_ALPHA as f64
            } else {
                1.0
            },
            seed,
        }
    }

    /// Premultiplied colour at radius `r`, `psi` radians from the blade axis.
    fn texel(&self, r: f64, psi: f64, marked: bool) -> [f32; 4] {
        over(self.hub_texel(r, psi), self.blade_texel(r, psi, marked))
    }

    /// An opaque dark hub with a bright cap and one boss per blade (K-fold, like the blades).
    fn hub_texel(&self, r: f64, psi: f64) -> [f32; 4] {
        let rel = r / self.hub;
        let bosses = 8.0 * (TAU * psi / self.pitch).cos() * smoothstep(0.45, 0.75, rel);
        let luma = 70.0 + 70.0 * (1.0 - smoothstep(0.3, 0.4, rel)) + bosses;
        premultiply(rgb_from_luma_chroma(luma, 0.0, 0.0), coverage(self.hub - r))
    }

    fn blade_texel(&self, r: f64, psi: f64, marked: bool) -> [f32; 4] {
        let root = 0.8 * self.hub;
        let span = ((r - root) / (self.radius - root)).clamp(0.0, 1.0);
        // Half-width in pixels: narrow at the root, full from mid-span, rounded at the tip.
        let mut half_px = self.half_width * r * (0.55 + 0.45 * smoothstep(0.0, 0.5, span));
        let cap_start = self.radius - self.half_width * self.radius;
        if r > cap_start {
            let along = (r - cap_start) / (self.radius - cap_start);
            half_px *= (1.0 - along * along).max(0.0).sqrt();
        }
        let across = r * (psi - self.sweep * span * span);
        let inside = coverage(half_px - across.abs()) * coverage(self.radius - r);
        if r < root || inside == 0.0 {
            return [0.0; 4];
        }
        // Shading across the blade (a twisted blade catches the light on one side) and a mild
        // texture, both in blade coordinates, so every blade is the same.
        let shade = (across / half_px.max(1.0)).clamp(-1.0, 1.0);
        let grain = fractal(self.seed, r, across, self.radius / 4.0, 3);
        let luma = 172.0 + 28.0 * shade + 14.0 * (0.6 * grain).tanh();
        let mut colour = rgb_from_luma_chroma(luma, 8.0, -5.0);
        if marked {
            let band = smoothstep(0.5 * self.radius - 1.0, 0.5 * self.radius + 1.0, r)
                * (1.0 - smoothstep(0.7 * self.radius - 1.0, 0.7 * self.radius + 1.0, r));
            let red = rgb_from_luma_chroma(105.0, -35.0, 75.0);
            let band = band as f32;
            colour = std::array::from_fn(|c| colour[c] + band * (red[c] - colour[c]));
        }
        premultiply(colour, inside * self.alpha)
    }
}

/// A spoked wheel, in polar coordinates about one spoke's axis.
struct WheelShape {
    radius: f64,
    hub: f64,
    rim_inner: f64,
    tyre_inner: f64,
    spoke_half_px: f64,
    pitch: f64,
    seed: u64,
}

impl WheelShape {
    fn new(radius: f64, pitch: f64, seed: u64) -> Self {
        Self {
            radius,
            hub: 0.1 * radius,
            rim_inner: 0.8 * radius,
            tyre_inner: 0.87 * radius,
            spoke_half_px: (0.007 * radius).max(0.8),
            pitch,
            seed,
        }
    }

    fn texel(&self, r: f64, psi: f64, valve: bool) -> [f32; 4] {
        let ring = over(
            if valve {
                self.valve_texel(r, psi)
            } else {
                [0.0; 4]
            },
            self.ring_texel(r),
        );
        let hub = premultiply(
            rgb_from_luma_chroma(150.0 - 60.0 * smoothstep(0.7, 1.0, r / self.hub), 0.0, 0.0),
            coverage(self.hub - r),
        );
        over(ring, over(hub, self.spoke_texel(r, psi)))
    }

    /// Rim and tyre: a function of the radius only, so the wheel is as symmetric as its spokes.
    fn ring_texel(&self, r: f64) -> [f32; 4] {
        let rim_width = self.tyre_inner - self.rim_inner;
        let bevel = (std::f64::consts::PI * (r - self.rim_inner) / rim_width).sin();
        let rim = rgb_from_luma_chroma(140.0 + 50.0 * bevel, 4.0, -2.0);
        let tread =
            (std::f64::consts::PI * (r - self.tyre_inner) / (self.radius - self.tyre_inner)).sin();
        let tyre = rgb_from_luma_chroma(30.0 + 28.0 * tread, 0.0, 0.0);
        let t = coverage(r - self.tyre_inner) as f32;
        let colour = std::array::from_fn(|c| rim[c] + t * (tyre[c] - rim[c]));
        premultiply(
            colour,
            coverage(r - self.rim_inner) * coverage(self.radius - r),
        )
    }

    /// A straight radial spoke of constant width from the hub into the rim.
    fn spoke_texel(&self, r: f64, psi: f64) -> [f32; 4] {
        if r < 0.8 * self.hub || r > self.rim_inner + 2.0 {
            return [0.0; 4];
        }
        let distance = r * psi.sin().abs();
        let across = (distance / self.spoke_half_px).min(1.0);
        let grain = fractal(self.seed, r, 0.0, self.radius / 3.0, 2);
        let luma = 205.0 - 45.0 * across * across + 8.0 * (0.6 * grain).tanh();
        premultiply(
            rgb_from_luma_chroma(luma, 0.0, 0.0),
            coverage(self.spoke_half_px - distance),
        )
    }

    /// A brass valve on the rim, a quarter pitch after the first spoke (well inside the first
    /// sector, so the sector's edges match the unmarked ones).
    fn valve_texel(&self, r: f64, psi: f64) -> [f32; 4] {
        let at = 0.5 * (self.rim_inner + self.tyre_inner);
        // Small enough to stay a tenth of a pitch clear of the sector's edges.
        let size = (0.03 * self.radius).min(0.15 * self.pitch * at).max(1.5);
        let distance = (r - at).hypot(r * (psi - 0.25 * self.pitch));
        premultiply(
            rgb_from_luma_chroma(215.0, -70.0, 25.0),
            coverage(size - distance),
        )
    }
}

/// A static back plate filling the rotor's circle: a dark motor in the middle and machined
/// grooves around it, under a random texture so that nothing about it is symmetric.
pub(super) fn housing_colour(seed: u64, radius: f64, u: f64, v: f64) -> [f32; 3] {
    let r = u.hypot(v);
    let texture = (0.6 * fractal(seed, u, v, radius / 4.0, 4)).tanh();
    let grooves = (TAU * r / (0.09 * radius)).cos() * smoothstep(0.25 * radius, 0.3 * radius, r);
    let motor = 1.0 - smoothstep(0.24 * radius, 0.26 * radius, r);
    let luma = 70.0 + 22.0 * texture + 12.0 * grooves - 25.0 * motor;
    let tint = 8.0 * (0.6 * fractal(seed ^ COLOUR_SALT, u, v, radius / 2.0, 2)).tanh();
    rgb_from_luma_chroma(luma, tint - 4.0, 4.0 - tint)
}

/// Premultiplied colour of a static guard at disc-plane point `(u, v)`: round dark wires,
/// lit along their middle, clipped to the rotor's circle.
pub(super) fn grille_texel(grille: Grille, radius: f64, u: f64, v: f64) -> [f32; 4] {
    let n = grille.count() as f64;
    let (distance, half_px) = match grille {
        Grille::Bars { .. } => {
            let spacing = 2.0 * radius / n;
            let k = ((u + radius) / spacing - 0.5).round().clamp(0.0, n - 1.0);
            let centre = -radius + (k + 0.5) * spacing;
            ((u - centre).abs(), (0.02 * radius).max(1.0))
        }
        Grille::Rings { .. } => {
            let r = u.hypot(v);
            let nearest = (1..=grille.count())
                .map(|i| (r - radius * (0.2 + 0.75 * i as f64 / n)).abs())
                .fold(f64::INFINITY, f64::min);
            (nearest, (0.012 * radius).max(0.8))
        }
    };
    let across = (distance / half_px).min(1.0);
    let luma = 45.0 + 95.0 * (1.0 - across * across);
    let inside = coverage(half_px - distance) * coverage(radius - u.hypot(v));
    premultiply(rgb_from_luma_chroma(luma, 0.0, 0.0), inside)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}

//! Deterministic randomness and the small colour helpers the textures are made of.

pub(super) const JITTER_SALT: u64 = 0x6a09_e667_f3bc_c908;
pub(super) const NOISE_SALT: u64 = 0xbb67_ae85_84ca_a73b;
pub(super) const SHAKE_SALT: u64 = 0x3c6e_f372_fe94_f82b;
pub(super) const COLOUR_SALT: u64 = 0xa54f_f53a_5f1d_36f1;
pub(super) const HOUSING_SALT: u64 = 0x510e_527f_ade6_82d1;

/// splitmix64: tiny, fast and good enough for textures and noise; fully deterministic.
#[derive(Debug, Clone)]
pub(super) struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    pub(super) fn new(seed: u64) -> Self {
        Self { state: seed }
    }

    /// The generator `draws` draws on from `self`: the state is a counter, so it jumps
    /// there at once (which lets rows of one frame draw their noise in parallel).
    pub(super) fn skipped(&self, draws: u64) -> Self {
        Self {
            state: self
                .state
                .wrapping_add(draws.wrapping_mul(0x9e37_79b9_7f4a_7c15)),
        }
    }

    fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        mix64(self.state)
    }

    /// Uniform in [0, 1).
    pub(super) fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Approximately standard normal: the sum of four 16-bit uniforms (Irwin–Hall), one draw.
    pub(super) fn next_gaussian(&mut self) -> f64 {
        let bits = self.next_u64();
        let sum: f64 = (0..4)
            .map(|k| ((bits >> (16 * k)) & 0xffff) as f64 / 65535.0)
            .sum();
        (sum - 2.0) * 3f64.sqrt()
    }
}

pub(super) fn mix64(mut z: u64) -> u64 {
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
pub(super) fn fractal(seed: u64, x: f64, y: f64, cell: f64, octaves: u32) -> f64 {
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

pub(super) fn smoothstep(edge0: f64, edge1: f64, x: f64) -> f64 {
    let t = ((x - edge0) / (edge1 - edge0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// RGB with the given luma: `chroma` = (B−Y, R−Y).
pub(super) fn rgb_from_luma_chroma(luma: f64, b_minus_y: f64, r_minus_y: f64) -> [f32; 3] {
    let r = luma + r_minus_y;
    let b = luma + b_minus_y;
    let g = (luma - 0.299 * r - 0.114 * b) / 0.587;
    [r as f32, g as f32, b as f32]
}

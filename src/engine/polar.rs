//! The image-correlation estimate: the rectified object resampled into polar coordinates,
//! where a rotation is a circular shift along the angle axis. Shifts between frames are
//! measured by FFT cross-correlation with sub-bin peak refinement. Unlike point tracking this
//! does not care how far a point moves between frames, only how far the whole pattern turns.

use std::cell::RefCell;
use std::f64::consts::PI;
use std::sync::{Arc, Mutex, OnceLock};

use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};

use super::decode::Readout;
use super::image::{Colour, Frame};
use super::rectify::PlaneMap;
use super::stats::parabolic_peak_offset;

/// Where and how finely to sample the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PolarGrid {
    pub map: PlaneMap,
    /// Outer radius of the object in plane pixels.
    pub radius_px: f64,
    /// Inner and outer ring as fractions of `radius_px`.
    pub ring: (f64, f64),
    pub rings: usize,
    /// Samples around each ring (a power of two keeps the FFTs fast).
    pub angles: usize,
    /// A rolling shutter's shear to undo, when one was measured.
    pub shear: Option<RowShear>,
}

/// How a rolling shutter shears a turning object: each row is read a little later than the
/// one before, so a point imaged `d` pixels along the readout from the axis shows the object
/// turned a further `turn_deg · d / span` (`turn_deg` = ω·τ, the turn during one readout).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RowShear {
    pub readout: Readout,
    pub turn_deg: f64,
}

impl RowShear {
    /// Where the object's point at plane angle `angle` (radians) and `radius`, as it was when
    /// the axis's row was read, is imaged: at the angle it has turned to by the time its own
    /// row is read. The row depends on the answer, so it is found by fixed-point steps (the
    /// shear moves a point by a fraction of its own turn).
    /// `axis`: where `map` images the axis.
    fn image_of(&self, map: &PlaneMap, axis: (f64, f64), radius: f64, angle: f64) -> (f64, f64) {
        let turn = self.turn_deg.to_radians();
        let mut at = map.to_image(radius * angle.cos(), radius * angle.sin());
        for _ in 0..MAX_SHEAR_STEPS {
            let turned = angle + turn * self.readout.fraction(axis, at);
            let next = map.to_image(radius * turned.cos(), radius * turned.sin());
            let moved = (next.0 - at.0).hypot(next.1 - at.1);
            at = next;
            if moved < SHEAR_SETTLED_PX {
                break;
            }
        }
        at
    }
}

/// Fixed-point steps for [`RowShear::image_of`], until a step moves the point less than
/// [`SHEAR_SETTLED_PX`]: each shrinks the error by the shear's turn across the object's
/// share of the readout, a tenth for a 12° shear but half for a fan's 75° one (which three
/// steps left about 5° off).
const MAX_SHEAR_STEPS: usize = 24;
const SHEAR_SETTLED_PX: f64 = 1e-3;

/// Relative weight of the two colour channels against luma: coloured markers on an
/// otherwise symmetric object are what tell its arms apart.
const CHROMA_WEIGHT: f32 = 1.5;
/// Luma, B − Y and R − Y, as the rows of each ring are laid out.
const CHANNEL_WEIGHTS: [f32; 3] = [1.0, CHROMA_WEIGHT, CHROMA_WEIGHT];
/// Per-sample noise variance assumed when weighting rings, grey levels²: rings whose texture
/// is at the noise level contribute little.
const NOISE_VARIANCE: f32 = 4.0;
/// Correlations are upsampled this many times by zero-padding before peak search.
const UPSAMPLE: usize = 4;

/// Which channels a correlation uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channels {
    /// Luma alone: the object's shape and shading.
    Luma,
    /// Luma and colour.
    All,
    /// Colour alone: what tells apart the arms of an object whose grey picture is symmetric
    /// (a marked blade, a coloured marker).
    Colour,
}

/// One frame's rings as spectra, weighted and ready to correlate.
pub struct PolarSpectra {
    /// Spectrum (zero mean) for each ring and channel, at index `3·ring + channel`
    /// (channel 0 = luma, 1 and 2 = colour). The rings are real, so their spectra are
    /// Hermitian: only frequencies 0..=angles/2 are kept.
    pub spectra: Vec<Vec<Complex32>>,
    /// Σ|spectrum|² over the luma spectra, and over every channel: the correlation's
    /// normalisation, worked out once per frame rather than once per pair.
    energy: [f64; 2],
}

impl PolarSpectra {
    fn new(spectra: Vec<Vec<Complex32>>) -> Self {
        let mut energy = [0.0f64; 2];
        for (index, spectrum) in spectra.iter().enumerate() {
            // Parseval over the whole spectrum: every frequency but 0 and Nyquist stands for
            // itself and its mirror.
            let last = spectrum.len().saturating_sub(1);
            let e: f64 = spectrum
                .iter()
                .enumerate()
                .map(|(k, c)| {
                    let mirrored = if k == 0 || k == last { 1.0 } else { 2.0 };
                    mirrored * c.norm_sqr() as f64
                })
                .sum();
            if index % 3 == 0 {
                energy[0] += e;
            }
            energy[1] += e;
        }
        Self { spectra, energy }
    }

    /// This frame's spectra minus `earlier`'s: the spectra of the difference picture.
    pub fn minus(&self, earlier: &PolarSpectra) -> PolarSpectra {
        PolarSpectra::new(
            self.spectra
                .iter()
                .zip(&earlier.spectra)
                .map(|(later, earlier)| later.iter().zip(earlier).map(|(l, e)| l - e).collect())
                .collect(),
        )
    }

    fn energy(&self, channels: Channels) -> f64 {
        match channels {
            Channels::Luma => self.energy[0],
            Channels::All => self.energy[1],
            Channels::Colour => self.energy[1] - self.energy[0],
        }
    }
}

/// Plans FFTs once for a grid size.
pub struct PolarCorrelator {
    pub grid: PolarGrid,
    /// Image position of every sample, ring after ring: the grid's geometry is the same for
    /// every frame, so it is worked out once.
    positions: Vec<(f64, f64)>,
    /// The positions' pixels and bilinear weights, for the clip's frame size (made at the
    /// first frame: every frame of a clip has the same size).
    taps: OnceLock<TapTable>,
    forward: Arc<dyn Fft<f32>>,
    inverse_upsampled: Arc<dyn Fft<f32>>,
}

/// Where one sample falls among the picture's pixels: the top-left pixel's index and the
/// bilinear weights, shared by the three planes.
#[derive(Clone, Copy)]
struct Tap {
    index: usize,
    fx: f32,
    fy: f32,
}

/// Half spectra (frequencies 0..=n/2) of real signals, two per complex transform: with
/// z = a + i·b, A[k] = (Z[k] + conj Z[n−k]) / 2 and B[k] = (Z[k] − conj Z[n−k]) / 2i.
struct PairTransform<'a> {
    fft: &'a Arc<dyn Fft<f32>>,
    buffer: Vec<Complex32>,
    scratch: Vec<Complex32>,
}

impl<'a> PairTransform<'a> {
    fn new(fft: &'a Arc<dyn Fft<f32>>) -> Self {
        Self {
            fft,
            buffer: vec![Complex32::new(0.0, 0.0); fft.len()],
            scratch: vec![Complex32::new(0.0, 0.0); fft.get_inplace_scratch_len()],
        }
    }

    /// The half spectra of `a` and `b` (`b` empty: zeros, and its spectrum is zero).
    fn half_spectra(&mut self, a: &[f32], b: &[f32]) -> (Vec<Complex32>, Vec<Complex32>) {
        let n = self.buffer.len();
        assert!(
            a.len() == n && (b.is_empty() || b.len() == n),
            "a ring has n samples"
        );
        // Zipped rather than indexed, so the packing runs without a check per sample.
        if b.is_empty() {
            for (slot, &x) in self.buffer.iter_mut().zip(a) {
                *slot = Complex32::new(x, 0.0);
            }
        } else {
            for ((slot, &x), &y) in self.buffer.iter_mut().zip(a).zip(b) {
                *slot = Complex32::new(x, y);
            }
        }
        self.fft
            .process_with_scratch(&mut self.buffer, &mut self.scratch);
        let z = &self.buffer;
        let half = n / 2;
        // Frequency k and its mirror n − k (0 is its own): the mirrors, read backwards.
        let mirrors = std::iter::once(z[0]).chain(z[n - half..].iter().rev().copied());
        let (mut spectrum_a, mut spectrum_b) =
            (Vec::with_capacity(half + 1), Vec::with_capacity(half + 1));
        for (&here, mirror) in z[..=half].iter().zip(mirrors) {
            let mirror = mirror.conj();
            spectrum_a.push((here + mirror) * 0.5);
            spectrum_b.push((here - mirror) * Complex32::new(0.0, -0.5));
        }
        (spectrum_a, spectrum_b)
    }
}

/// Every sample's [`Tap`] (`None` off the picture) for one frame size, and how many of each
/// ring's samples fall on the picture.
struct TapTable {
    size: (usize, usize),
    taps: Vec<Option<Tap>>,
    valid: Vec<usize>,
}

impl TapTable {
    fn new(positions: &[(f64, f64)], angles: usize, width: usize, height: usize) -> Self {
        let taps: Vec<Option<Tap>> = positions
            .iter()
            .map(|&(x, y)| {
                let fits =
                    x >= 0.0 && y >= 0.0 && x < (width - 1) as f64 && y < (height - 1) as f64;
                fits.then(|| {
                    let (x0, y0) = (x.floor(), y.floor());
                    Tap {
                        index: y0 as usize * width + x0 as usize,
                        fx: (x - x0) as f32,
                        fy: (y - y0) as f32,
                    }
                })
            })
            .collect();
        let valid = taps
            .chunks(angles)
            .map(|ring| ring.iter().filter(|tap| tap.is_some()).count())
            .collect();
        Self {
            size: (width, height),
            taps,
            valid,
        }
    }
}

/// Bilinear samples of the three channels `read_pair(i)` gives at pixel `i` and its right
/// neighbour, at every tap, into `signals` (ring by ring, channel by channel; NaN off the
/// picture): `width` pixels a row, `n` samples a ring.
fn sample_rings(
    taps: &TapTable,
    (width, n): (usize, usize),
    signals: &mut [f32],
    read_pair: impl Fn(usize) -> [[f32; 3]; 2],
) {
    for (ring_taps, rows) in taps.taps.chunks(n).zip(signals.chunks_exact_mut(3 * n)) {
        let (luma, colour) = rows.split_at_mut(n);
        let (blue, red) = colour.split_at_mut(n);
        let outputs = luma.iter_mut().zip(blue.iter_mut()).zip(red.iter_mut());
        for (tap, ((luma, blue), red)) in ring_taps.iter().zip(outputs) {
            let values = match tap {
                Some(Tap { index, fx, fy }) => {
                    let (i, fx, fy) = (*index, *fx, *fy);
                    let ([a, b], [c, d]) = (read_pair(i), read_pair(i + width));
                    std::array::from_fn(|k| {
                        let top = a[k] + (b[k] - a[k]) * fx;
                        let bottom = c[k] + (d[k] - c[k]) * fx;
                        top + (bottom - top) * fy
                    })
                }
                None => [f32::NAN; 3],
            };
            [*luma, *blue, *red] = values;
        }
    }
}

/// [`sample_rings`] on `frame`'s luma and opponent colour, however the colour is kept.
fn sample_frame(taps: &TapTable, frame: &Frame, n: usize, signals: &mut [f32]) {
    let luma = &frame.gray.data;
    // One pass over the taps reads all three channels: matching on how the colour is
    // kept once per frame, not once per pixel read, lets the loop be compiled for each.
    match &frame.colour {
        // A pixel and its neighbour are read as one two-sample slice of each plane: one
        // bounds check a plane instead of one a pixel.
        Colour::BlueRed([blue, red]) => sample_rings(taps, (frame.width(), n), signals, |i| {
            let (y, b, r) = (&luma[i..i + 2], &blue[i..i + 2], &red[i..i + 2]);
            std::array::from_fn(|j| [y[j], f32::from(b[j]) - y[j], f32::from(r[j]) - y[j]])
        }),
        Colour::Opponent([blue, red]) => sample_rings(taps, (frame.width(), n), signals, |i| {
            let (y, b, r) = (&luma[i..i + 2], &blue.data[i..i + 2], &red.data[i..i + 2]);
            std::array::from_fn(|j| [y[j], b[j], r[j]])
        }),
    }
}

/// Centres a ring's samples (`valid` of them on the picture, the rest NaN and set to 0) and
/// scales them to `weight` over their deviation.
fn normalise(row: &mut [f32], valid: usize, weight: f32) {
    let (mut sum, mut sum_sq) = (0.0f64, 0.0f64);
    for &value in row.iter().filter(|v| v.is_finite()) {
        sum += value as f64;
        sum_sq += (value * value) as f64;
    }
    let (mean, variance) = if valid == 0 {
        (0.0, 0.0)
    } else {
        let mean = sum / valid as f64;
        (
            mean as f32,
            (sum_sq / valid as f64 - mean * mean).max(0.0) as f32,
        )
    };
    let scale = weight / (variance + NOISE_VARIANCE).sqrt();
    for v in row.iter_mut() {
        *v = if v.is_finite() {
            (*v - mean) * scale
        } else {
            0.0
        };
    }
}

thread_local! {
    /// Each thread's ring samples for [`PolarCorrelator::spectra`], kept from frame to frame:
    /// zeroing a fresh 200 kB buffer for every frame cost more than filling it.
    static SIGNALS: RefCell<Vec<f32>> = const { RefCell::new(Vec::new()) };
}

/// A peak of a circular correlation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peak {
    /// Rotation from the first frame to the second, degrees in (−180, 180].
    pub shift_deg: f64,
    /// Normalised correlation at the peak (1 = identical after the shift).
    pub score: f64,
}

impl PolarCorrelator {
    pub fn new(grid: PolarGrid) -> Self {
        // Plans are cached by size in one planner for the process: a geometry search makes
        // hundreds of correlators of the same size.
        static PLANNER: OnceLock<Mutex<FftPlanner<f32>>> = OnceLock::new();
        let mut planner = PLANNER
            .get_or_init(|| Mutex::new(FftPlanner::new()))
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let directions = directions(grid.angles);
        let axis = grid.map.to_image(0.0, 0.0);
        let positions = (0..grid.rings)
            .flat_map(|ring| {
                let radius = ring_radius(&grid, ring);
                let directions = &directions;
                (0..grid.angles).map(move |i| match grid.shear {
                    Some(shear) => {
                        let angle = std::f64::consts::TAU * i as f64 / grid.angles as f64;
                        shear.image_of(&grid.map, axis, radius, angle)
                    }
                    None => {
                        let (sin, cos) = directions[i];
                        grid.map.to_image(radius * cos, radius * sin)
                    }
                })
            })
            .collect();
        Self {
            grid,
            positions,
            taps: OnceLock::new(),
            forward: planner.plan_fft_forward(grid.angles),
            inverse_upsampled: planner.plan_fft_inverse(grid.angles * UPSAMPLE),
        }
    }

    /// Samples a frame along the rings (luma and both colour channels) and transforms them.
    pub fn spectra(&self, frame: &Frame) -> PolarSpectra {
        let (width, height) = (frame.width(), frame.height());
        let n = self.grid.angles;
        let fresh;
        let taps = match self
            .taps
            .get_or_init(|| TapTable::new(&self.positions, n, width, height))
        {
            table if table.size == (width, height) => table,
            _ => {
                fresh = TapTable::new(&self.positions, n, width, height);
                &fresh
            }
        };
        SIGNALS.with_borrow_mut(|signals| {
            // Every ring and channel, weighted and centred, at index `3·ring + channel`. Every
            // slot is written for each frame, so the thread's buffer is reused without zeroing.
            signals.resize(3 * self.grid.rings * n, 0.0);
            sample_frame(taps, frame, n, signals);
            self.normalise_rings(signals, &taps.valid);
            self.transform_rings(signals)
        })
    }

    /// Centres every ring's channels and weights them (see [`normalise`]).
    fn normalise_rings(&self, signals: &mut [f32], valid: &[usize]) {
        let n = self.grid.angles;
        for (ring, rows) in signals.chunks_exact_mut(3 * n).enumerate() {
            // Outer rings carry more angular information per degree.
            let radius_weight = (ring_radius(&self.grid, ring) / self.grid.radius_px) as f32;
            for (row, channel_weight) in rows.chunks_exact_mut(n).zip(CHANNEL_WEIGHTS) {
                normalise(row, valid[ring], channel_weight * radius_weight);
            }
        }
    }

    /// The half spectra of every row of `signals`, two rows a transform.
    fn transform_rings(&self, signals: &[f32]) -> PolarSpectra {
        let mut transform = PairTransform::new(&self.forward);
        let mut spectra = Vec::with_capacity(3 * self.grid.rings);
        let mut rows = signals.chunks_exact(self.grid.angles);
        while let Some(a) = rows.next() {
            match rows.next() {
                Some(b) => {
                    let (spectrum_a, spectrum_b) = transform.half_spectra(a, b);
                    spectra.push(spectrum_a);
                    spectra.push(spectrum_b);
                }
                None => spectra.push(transform.half_spectra(a, &[]).0),
            }
        }
        PolarSpectra::new(spectra)
    }

    /// Circular cross-correlation of two frames over rotation, upsampled; index `m` of the
    /// result is a rotation of `m · 360 / len` degrees from `a` to `b`.
    pub fn correlate(&self, a: &PolarSpectra, b: &PolarSpectra) -> Vec<f64> {
        self.correlate_channels(a, b, Channels::All)
    }

    /// [`Self::correlate`] over luma alone or over every channel.
    pub fn correlate_channels(
        &self,
        a: &PolarSpectra,
        b: &PolarSpectra,
        channels: Channels,
    ) -> Vec<f64> {
        let n = self.grid.angles;
        let half = n / 2;
        let mut cross = vec![Complex32::new(0.0, 0.0); half + 1];
        for (index, (sa, sb)) in a.spectra.iter().zip(&b.spectra).enumerate() {
            let luma = index % 3 == 0;
            if (channels == Channels::Luma && !luma) || (channels == Channels::Colour && luma) {
                continue;
            }
            for ((c, x), y) in cross.iter_mut().zip(sa).zip(sb) {
                *c += x.conj() * y;
            }
        }
        let (energy_a, energy_b) = (a.energy(channels), b.energy(channels));
        // Zero-pad the spectrum to upsample: positive frequencies first, their mirrors (the
        // negative ones) at the end, Nyquist with them.
        let long = n * UPSAMPLE;
        let mut padded = vec![Complex32::new(0.0, 0.0); long];
        padded[..half].copy_from_slice(&cross[..half]);
        padded[long - half] = cross[half];
        for k in 1..half {
            padded[long - k] = cross[k].conj();
        }
        self.inverse_upsampled.process(&mut padded);
        // By Parseval, Σ|A|²/n is the signal's energy, and the inverse transform of the
        // cross spectrum is n × the circular correlation: this makes a perfect match 1.
        let norm = (energy_a * energy_b).sqrt().max(1e-12);
        padded.iter().map(|c| c.re as f64 / norm).collect()
    }
}

/// (sin, cos) of `angles` evenly spaced angles around a turn, from 0.
pub fn directions(angles: usize) -> Vec<(f64, f64)> {
    (0..angles)
        .map(|j| (2.0 * PI * j as f64 / angles as f64).sin_cos())
        .collect()
}

/// Radius of ring `ring` in plane pixels: the rings are spaced evenly across `grid.ring`.
fn ring_radius(grid: &PolarGrid, ring: usize) -> f64 {
    ring_fraction(grid.ring, ring, grid.rings) * grid.radius_px
}

/// Where ring `ring` of `rings` spaced evenly across `span` (fractions of the object's
/// radius) lies; a single ring lies at the span's outer end.
pub fn ring_fraction((inner, outer): (f64, f64), ring: usize, rings: usize) -> f64 {
    if rings <= 1 {
        outer
    } else {
        inner + (outer - inner) * ring as f64 / (rings - 1) as f64
    }
}

/// Spectra of the differences of consecutive frames (`out[i]` = frame i+1 − frame i).
///
/// Whatever does not turn with the object — background seen around or through it, a hand,
/// the mount, a fixed reflection, slow changes of light — cancels in a difference, while the
/// object's change from one frame to the next turns with the object. Correlating differences
/// therefore measures the object's rotation with no pull towards zero, at any speed (a mean
/// background model cannot do this when the object hides changing parts of the background).
pub fn difference_spectra(correlator: &PolarCorrelator, frames: &[Frame]) -> Vec<PolarSpectra> {
    if frames.len() < 2 {
        return Vec::new();
    }
    // Split over the cores in runs of consecutive differences; each run holds one frame's
    // spectra besides its output.
    let differences = frames.len() - 1;
    let chunk = differences.div_ceil(super::parallel::threads()).max(1);
    let runs: Vec<usize> = (0..differences).step_by(chunk).collect();
    super::parallel::map(&runs, |&start| {
        let end = (start + chunk).min(differences);
        let mut earlier = correlator.spectra(&frames[start]);
        (start..end)
            .map(|i| {
                let later = correlator.spectra(&frames[i + 1]);
                let difference = later.minus(&earlier);
                earlier = later;
                difference
            })
            .collect::<Vec<_>>()
    })
    .into_iter()
    .flatten()
    .collect()
}

/// Degrees per index of an upsampled correlation.
pub fn degrees_per_bin(len: usize) -> f64 {
    360.0 / len as f64
}

/// Converts a correlation index (with sub-bin offset) into a shift in (−180, 180].
fn index_to_shift(index: f64, len: usize) -> f64 {
    super::stats::wrap_deg(index * degrees_per_bin(len))
}

/// Sub-bin refined value and position of the maximum at `index`.
fn refine(correlation: &[f64], index: usize) -> Peak {
    let len = correlation.len();
    let left = correlation[(index + len - 1) % len];
    let right = correlation[(index + 1) % len];
    let centre = correlation[index];
    let offset = parabolic_peak_offset(left, centre, right);
    let value = centre - 0.25 * (left - right) * offset;
    Peak {
        shift_deg: index_to_shift(index as f64 + offset, len),
        score: value,
    }
}

/// The strongest local maxima, best first, at least `min_separation_deg` apart.
pub fn peaks(correlation: &[f64], count: usize, min_separation_deg: f64) -> Vec<Peak> {
    let len = correlation.len();
    let mut maxima: Vec<usize> = (0..len)
        .filter(|&i| {
            let v = correlation[i];
            v >= correlation[(i + len - 1) % len] && v > correlation[(i + 1) % len]
        })
        .collect();
    maxima.sort_by(|&x, &y| correlation[y].total_cmp(&correlation[x]));
    let mut chosen: Vec<Peak> = Vec::new();
    for index in maxima {
        let peak = refine(correlation, index);
        let far = chosen.iter().all(|c| {
            super::stats::wrap_deg(c.shift_deg - peak.shift_deg).abs() >= min_separation_deg
        });
        if far {
            chosen.push(peak);
            if chosen.len() == count {
                break;
            }
        }
    }
    chosen
}

/// The best peak within `tolerance_deg` of `expected_deg` (any multiple of 360° away).
pub fn peak_near(correlation: &[f64], expected_deg: f64, tolerance_deg: f64) -> Option<Peak> {
    let len = correlation.len();
    let per_bin = degrees_per_bin(len);
    let centre = (expected_deg / per_bin).round() as isize;
    let reach = (tolerance_deg / per_bin).ceil() as isize;
    let mut best: Option<usize> = None;
    for step in -reach..=reach {
        let index = (centre + step).rem_euclid(len as isize) as usize;
        if best.is_none_or(|b| correlation[index] > correlation[b]) {
            best = Some(index);
        }
    }
    let index = best?;
    // A maximum on the edge of the search window is not a peak of this window.
    let left = correlation[(index + len - 1) % len];
    let right = correlation[(index + 1) % len];
    if correlation[index] < left || correlation[index] < right {
        return None;
    }
    let mut peak = refine(correlation, index);
    // Report the shift on the branch closest to the expectation.
    peak.shift_deg = expected_deg + super::stats::wrap_deg(peak.shift_deg - expected_deg);
    Some(peak)
}

/// Strength of k-fold rotational symmetry in an autocorrelation: the mean correlation at
/// the k−1 non-trivial symmetric rotations (1 = perfectly symmetric).
pub fn symmetry_score(autocorrelation: &[f64], order: u32) -> f64 {
    if order < 2 {
        return 1.0;
    }
    let zero = autocorrelation[0].max(1e-12);
    // Within a quarter of a fold at most: a finer symmetry would otherwise find its copies
    // at a coarser one's peaks (48 copies 7.5° apart at 36 spokes 10° apart, 2.5° off).
    let tolerance = 3.0f64.min(90.0 / f64::from(order));
    (1..order)
        .map(|m| {
            let expected = 360.0 * m as f64 / order as f64;
            peak_near(autocorrelation, expected, tolerance)
                .map(|p| p.score / zero)
                .unwrap_or_else(|| relative_at(autocorrelation, expected))
        })
        .sum::<f64>()
        / (order - 1) as f64
}

/// The mean correlation halfway between the copies of a k-fold symmetry in an
/// autocorrelation, relative to no turn: low where the copies are distinct parts (blades,
/// spokes), as high as the copies' own score where the picture matches itself at any turn.
pub fn between_copies_score(autocorrelation: &[f64], order: u32) -> f64 {
    (0..order)
        .map(|m| {
            relative_at(
                autocorrelation,
                360.0 * (f64::from(m) + 0.5) / f64::from(order),
            )
        })
        .sum::<f64>()
        / f64::from(order.max(1))
}

/// An autocorrelation's sample nearest a turn of `deg`, relative to no turn.
fn relative_at(autocorrelation: &[f64], deg: f64) -> f64 {
    let len = autocorrelation.len();
    let index = (deg / degrees_per_bin(len)).round() as usize % len;
    autocorrelation[index] / autocorrelation[0].max(1e-12)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::image::{Colour, Plane};

    #[test]
    fn ring_samples_are_bilinear_in_every_channel_and_nan_off_the_picture() {
        // Planes that are linear in x and y, which bilinear interpolation reproduces exactly;
        // the 8-bit blue and red are whole levels, so both layouts hold the same picture.
        let (width, height) = (5, 4);
        let luma = |x: f64, y: f64| 10.0 + 2.0 * x + 3.0 * y;
        let blue = |x: f64, y: f64| 40.0 + 4.0 * x + y;
        let red = |x: f64, y: f64| 90.0 - 5.0 * x + 6.0 * y;
        let plane = |f: &dyn Fn(f64, f64) -> f64| {
            Plane::from_fn(width, height, |x, y| f(x as f64, y as f64) as f32)
        };
        let gray = plane(&luma);
        let levels = |f: &dyn Fn(f64, f64) -> f64| plane(f).data.iter().map(|&v| v as u8).collect();
        let minus_luma = |f: &dyn Fn(f64, f64) -> f64| {
            let difference = move |x, y| f(x, y) - luma(x, y);
            plane(&difference)
        };
        let colours = [
            Colour::BlueRed([levels(&blue), levels(&red)]),
            Colour::Opponent([minus_luma(&blue), minus_luma(&red)]),
        ];
        // Two rings of three samples; the last of each falls off the picture.
        let positions = [
            (0.5, 0.25),
            (3.75, 2.5),
            (4.2, 1.0),
            (0.0, 0.0),
            (2.0, 2.999),
            (1.0, -0.1),
        ];
        let taps = TapTable::new(&positions, 3, width, height);
        assert_eq!(taps.valid, vec![2, 2]);
        for colour in colours {
            let frame = Frame {
                t_s: 0.0,
                gray: gray.clone(),
                colour,
            };
            let mut signals = vec![0.0f32; 2 * 3 * 3];
            sample_frame(&taps, &frame, 3, &mut signals);
            for (sample, &(x, y)) in positions.iter().enumerate() {
                let (ring, j) = (sample / 3, sample % 3);
                let read = |channel: usize| signals[(3 * ring + channel) * 3 + j];
                if j == 2 {
                    assert!(
                        (0..3).all(|c| read(c).is_nan()),
                        "sample {sample} is off the picture"
                    );
                    continue;
                }
                let expected = [luma(x, y), blue(x, y) - luma(x, y), red(x, y) - luma(x, y)];
                for (channel, want) in expected.into_iter().enumerate() {
                    let got = read(channel) as f64;
                    assert!(
                        (got - want).abs() < 1e-4,
                        "sample {sample} channel {channel}: {got} vs {want}"
                    );
                }
            }
        }
    }

    #[test]
    fn two_real_signals_share_one_transform() {
        let n = 16;
        let fft = FftPlanner::new().plan_fft_forward(n);
        let a: Vec<f32> = (0..n).map(|j| (j as f32 * 0.7).sin() + 0.3).collect();
        let b: Vec<f32> = (0..n).map(|j| ((j * j) % 5) as f32 - 2.0).collect();
        let dft = |signal: &[f32], k: usize| {
            signal
                .iter()
                .enumerate()
                .map(|(j, &v)| {
                    let phase = -2.0 * PI * (j * k) as f64 / n as f64;
                    Complex32::new(
                        (v as f64 * phase.cos()) as f32,
                        (v as f64 * phase.sin()) as f32,
                    )
                })
                .sum::<Complex32>()
        };
        let mut transform = PairTransform::new(&fft);
        let (spectrum_a, spectrum_b) = transform.half_spectra(&a, &b);
        assert_eq!(spectrum_a.len(), n / 2 + 1);
        for k in 0..=n / 2 {
            assert!((spectrum_a[k] - dft(&a, k)).norm() < 1e-4, "A[{k}]");
            assert!((spectrum_b[k] - dft(&b, k)).norm() < 1e-4, "B[{k}]");
        }
        let (alone, nothing) = transform.half_spectra(&a, &[]);
        assert!(
            alone
                .iter()
                .zip(&spectrum_a)
                .all(|(x, y)| (x - y).norm() < 1e-4)
        );
        assert!(nothing.iter().all(|c| c.norm() < 1e-4));
    }

    /// A frame whose luma is a function of (radius, angle) about (cx, cy).
    fn polar_frame(size: usize, centre: (f64, f64), f: impl Fn(f64, f64) -> f64) -> Frame {
        let gray = Plane::from_fn(size, size, |x, y| {
            let (dx, dy) = (x as f64 - centre.0, y as f64 - centre.1);
            f(dx.hypot(dy), dy.atan2(dx)) as f32
        });
        Frame {
            t_s: 0.0,
            colour: Colour::Opponent([Plane::new(size, size), Plane::new(size, size)]),
            gray,
        }
    }

    fn texture(rotation_deg: f64) -> impl Fn(f64, f64) -> f64 {
        let rotation = rotation_deg.to_radians();
        move |r: f64, phi: f64| {
            let a = phi - rotation;
            128.0
                + 40.0 * (3.0 * a + r * 0.05).sin()
                + 30.0 * (7.0 * a).cos() * (r * 0.1).sin()
                + 20.0 * (a + 1.0).sin()
        }
    }

    fn correlator(centre: (f64, f64)) -> PolarCorrelator {
        PolarCorrelator::new(PolarGrid {
            map: PlaneMap::affine(crate::engine::rectify::Rectification::circle(
                centre.0, centre.1,
            )),
            radius_px: 90.0,
            ring: (0.2, 0.95),
            rings: 24,
            angles: 512,
            shear: None,
        })
    }

    #[test]
    fn measures_a_known_rotation_to_a_hundredth_of_a_degree() {
        let centre = (100.3, 99.6);
        let correlator = correlator(centre);
        let a = correlator.spectra(&polar_frame(200, centre, texture(0.0)));
        for rotation in [0.37, 12.5, -47.25, 91.0, 178.0] {
            let b = correlator.spectra(&polar_frame(200, centre, texture(rotation)));
            let best = peaks(&correlator.correlate(&a, &b), 1, 5.0)[0];
            assert!(
                (super::super::stats::wrap_deg(best.shift_deg - rotation)).abs() < 0.05,
                "{rotation}: {best:?}"
            );
            assert!(best.score > 0.95, "{best:?}");
        }
    }

    #[test]
    fn a_rolling_shutters_shear_undone_leaves_frames_that_are_turned_copies() {
        // Rows read top to bottom over 200 px, the object turning 30° during the readout: a
        // point d px below the axis shows it turned a further 30°·d/200.
        let centre = (100.0, 100.0);
        let readout = Readout {
            direction: (0.0, 1.0),
            span_px: 200.0,
        };
        let sheared = |rotation: f64| {
            polar_frame(200, centre, move |r, phi| {
                let d = r * phi.sin();
                texture(rotation + 30.0 * d / 200.0)(r, phi)
            })
        };
        let (a, b) = (sheared(0.0), sheared(20.0));
        let shift = |correlator: &PolarCorrelator| {
            let correlation =
                correlator.correlate(&correlator.spectra(&a), &correlator.spectra(&b));
            peaks(&correlation, 1, 5.0)[0]
        };
        let plain = shift(&correlator(centre));
        let undone = shift(&PolarCorrelator::new(PolarGrid {
            shear: Some(RowShear {
                readout,
                turn_deg: 30.0,
            }),
            ..correlator(centre).grid
        }));
        assert!((undone.shift_deg - 20.0).abs() < 0.01, "{undone:?}");
        assert!(undone.score > 0.9999, "{undone:?}");
        // Sampled straight, the sheared frames are no turned copies: the match is pulled.
        assert!((plain.shift_deg - 20.0).abs() > 0.1, "{plain:?}");
        assert!(plain.score < 0.999, "{plain:?}");
    }

    #[test]
    fn peak_near_picks_the_branch_of_the_expectation() {
        let centre = (100.0, 100.0);
        let correlator = correlator(centre);
        let a = correlator.spectra(&polar_frame(200, centre, texture(0.0)));
        let b = correlator.spectra(&polar_frame(200, centre, texture(30.0)));
        let correlation = correlator.correlate(&a, &b);
        let peak = peak_near(&correlation, 750.0, 10.0).unwrap();
        assert!((peak.shift_deg - 750.0).abs() < 0.1, "{peak:?}");
        assert!(peak_near(&correlation, 120.0, 10.0).is_none_or(|p| p.score < 0.5));
    }

    #[test]
    fn three_fold_symmetry_is_detected_and_one_fold_is_not() {
        let centre = (100.0, 100.0);
        let correlator = correlator(centre);
        let symmetric = polar_frame(200, centre, |r, phi| {
            128.0 + 60.0 * (3.0 * phi).cos() * (r * 0.08).sin() + 20.0 * (6.0 * phi + r * 0.1).sin()
        });
        let spectra = correlator.spectra(&symmetric);
        let auto = correlator.correlate(&spectra, &spectra);
        assert!(symmetry_score(&auto, 3) > 0.95);
        let plain = correlator.spectra(&polar_frame(200, centre, texture(0.0)));
        let auto = correlator.correlate(&plain, &plain);
        assert!(
            symmetry_score(&auto, 3) < 0.5,
            "{}",
            symmetry_score(&auto, 3)
        );
        assert!(symmetry_score(&auto, 2) < 0.5);
    }

    #[test]
    fn distinct_copies_score_low_between_them_and_a_plain_picture_does_not() {
        // Narrow peaks every 10° (36 thin spokes): the copies match fully, halfway between
        // them nothing does.
        let spokes: Vec<f64> = (0..360)
            .map(|i| if i % 10 == 0 { 1.0 } else { 0.0 })
            .collect();
        assert!((symmetry_score(&spokes, 36) - 1.0).abs() < 1e-9);
        assert!(between_copies_score(&spokes, 36).abs() < 1e-9);
        // Half as many copies have spokes halfway between them too: the finest that stands
        // out is the spokes' own.
        assert!((between_copies_score(&spokes, 18) - 1.0).abs() < 1e-9);
        // A picture that matches itself at every turn matches between copies as well.
        let plain = vec![1.0; 360];
        assert!((between_copies_score(&plain, 36) - 1.0).abs() < 1e-9);
    }
}

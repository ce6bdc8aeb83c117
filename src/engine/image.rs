//! Small image planes the pipeline works on: grey `f32` for tracking and correlation, and
//! an opponent-colour pair so coloured markers break an object's shape symmetry.

/// A single-channel image, row-major, values roughly 0..=255.
#[derive(Debug, Clone, PartialEq)]
pub struct Plane {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

/// Mean absolute grey difference (0..255 scale) under which a frame repeats its predecessor
/// (a phone showing an earlier moment again under a later timestamp).
pub const REPEAT_MEAN_ABS_DIFF: f32 = 0.05;

impl Plane {
    /// Mean absolute difference from `other`, pixel by pixel; infinite when the sizes differ
    /// or the plane is empty (nothing to compare).
    pub fn mean_abs_diff(&self, other: &Plane) -> f32 {
        if self.width != other.width || self.height != other.height || self.data.is_empty() {
            return f32::INFINITY;
        }
        let sum: f64 = self
            .data
            .iter()
            .zip(&other.data)
            .map(|(x, y)| f64::from((x - y).abs()))
            .sum();
        (sum / self.data.len() as f64) as f32
    }

    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            data: vec![0.0; width * height],
        }
    }

    pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> f32) -> Self {
        let mut data = Vec::with_capacity(width * height);
        for y in 0..height {
            for x in 0..width {
                data.push(f(x, y));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    #[inline]
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.data[y * self.width + x]
    }

    /// Bilinear sample; `None` outside the picture.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f32> {
        bilinear(self.width, self.height, x, y, |i| self.data[i])
    }

    /// Bilinear sample with the coordinates clamped into the picture.
    #[inline]
    pub fn sample_clamped(&self, x: f64, y: f64) -> f32 {
        let x = x.clamp(0.0, (self.width - 2) as f64);
        let y = y.clamp(0.0, (self.height - 2) as f64);
        self.sample(x, y).unwrap_or(0.0)
    }

    /// Bilinear samples at `(x + dx, y + dy)` for `dy`, `dx` in `−SIDE/2..=SIDE/2`, row by
    /// row, the same values [`Self::sample_clamped`] gives. Every sample shares one
    /// fractional offset, so inside the picture the weights are worked out once, each row is
    /// interpolated across once (it is the lower row of one output row and the upper of the
    /// next), and a window of a size known when compiling is unrolled (a tracker's inner loop).
    pub fn sample_window<const SIDE: usize>(&self, x: f64, y: f64, out: &mut [[f32; SIDE]; SIDE]) {
        let half = (SIDE / 2) as f64;
        let inside = x - half >= 0.0
            && y - half >= 0.0
            && x + half < (self.width - 2) as f64
            && y + half < (self.height - 2) as f64;
        if !inside {
            for (dy, row) in out.iter_mut().enumerate() {
                for (dx, sample) in row.iter_mut().enumerate() {
                    *sample = self.sample_clamped(x + (dx as f64 - half), y + (dy as f64 - half));
                }
            }
            return;
        }
        let (x0, y0) = ((x - half).floor(), (y - half).floor());
        let (fx, fy) = ((x - half - x0) as f32, (y - half - y0) as f32);
        let top = y0 as usize * self.width + x0 as usize;
        let mut upper = self.across::<SIDE>(top, fx);
        for (row, samples) in out.iter_mut().enumerate() {
            let lower = self.across::<SIDE>(top + (row + 1) * self.width, fx);
            for ((sample, &up), &down) in samples.iter_mut().zip(&upper).zip(&lower) {
                *sample = up + (down - up) * fy;
            }
            upper = lower;
        }
    }

    /// `SIDE` samples along a row from index `start`, each `fx` of the way to the next pixel.
    fn across<const SIDE: usize>(&self, start: usize, fx: f32) -> [f32; SIDE] {
        let row = &self.data[start..=start + SIDE];
        std::array::from_fn(|i| row[i] + (row[i + 1] - row[i]) * fx)
    }

    /// Halves each side after a 5-tap binomial blur (one Gaussian pyramid level), so detail
    /// finer than the new sampling does not alias into false motion. Pixels beyond the border
    /// are taken as the border's; away from it no index is clamped, and the vertical pass runs
    /// along whole rows (a loop the compiler turns into vector instructions).
    pub fn half(&self) -> Plane {
        let (w, h) = (self.width, self.height);
        let width = (w / 2).max(1);
        let height = (h / 2).max(1);
        // Horizontal pass at the decimated columns, then the vertical pass at decimated rows.
        let mut rows = Plane::new(width, h);
        for (row, out) in self
            .data
            .chunks_exact(w)
            .zip(rows.data.chunks_exact_mut(width))
        {
            for (x, value) in out.iter_mut().enumerate() {
                let mut sum = 0.0;
                if 2 * x >= 2 && 2 * x + 2 < w {
                    for (tap, v) in HALF_TAPS.iter().zip(&row[2 * x - 2..2 * x + 3]) {
                        sum += tap * v;
                    }
                } else {
                    for (k, tap) in HALF_TAPS.iter().enumerate() {
                        sum += tap * row[clamped(2 * x + k, w)];
                    }
                }
                *value = sum;
            }
        }
        // The vertical pass adds its five products as `Iterator::sum` does, from its neutral
        // element: the pyramid's values stay what they were when it was written so.
        let neutral: f32 = std::iter::empty::<f32>().sum();
        let mut out = Plane::new(width, height);
        for (y, out_row) in out.data.chunks_exact_mut(width).enumerate() {
            let source = |k: usize| &rows.data[clamped(2 * y + k, h) * width..][..width];
            let taps = [0, 1, 2, 3, 4].map(source);
            for (x, value) in out_row.iter_mut().enumerate() {
                let mut sum = neutral;
                for (tap, row) in HALF_TAPS.iter().zip(&taps) {
                    sum += tap * row[x];
                }
                *value = sum;
            }
        }
        out
    }
}

/// The 5-tap binomial blur of [`Plane::half`].
const HALF_TAPS: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];

/// Index `shifted − 2` clamped into `0..len` (a tap two before its centre, at the border).
fn clamped(shifted: usize, len: usize) -> usize {
    shifted.saturating_sub(2).min(len - 1)
}

/// Bilinear sample at `(x, y)` of a `width × height` picture whose pixel `i` (row-major) is
/// `at(i)`; `None` outside the picture.
#[inline]
fn bilinear(width: usize, height: usize, x: f64, y: f64, at: impl Fn(usize) -> f32) -> Option<f32> {
    if !(x >= 0.0 && y >= 0.0) {
        return None;
    }
    let x0 = x.floor() as usize;
    let y0 = y.floor() as usize;
    if x0 + 1 >= width || y0 + 1 >= height {
        return None;
    }
    let fx = (x - x0 as f64) as f32;
    let fy = (y - y0 as f64) as f32;
    let row = y0 * width;
    let p00 = at(row + x0);
    let p10 = at(row + x0 + 1);
    let p01 = at(row + width + x0);
    let p11 = at(row + width + x0 + 1);
    let top = p00 + (p10 - p00) * fx;
    let bottom = p01 + (p11 - p01) * fx;
    Some(top + (bottom - top) * fy)
}

/// One decoded frame at the working resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Presentation time in seconds from the clip's first frame.
    pub t_s: f64,
    /// Luma.
    pub gray: Plane,
    /// Colour at the same size as `gray`, read as opponent channels through [`Frame::chroma`].
    pub colour: Colour,
}

/// A frame's colour, from which its opponent channels (B − Y, R − Y) are read.
#[derive(Debug, Clone, PartialEq)]
pub enum Colour {
    /// The decoded blue and red, 8-bit, row-major. B − Y and R − Y are worked out from them
    /// and the luma when read, the same `f32` values as working them out at decode time (the
    /// luma comes from these very 8-bit values), in a quarter of the memory: a frame takes 6
    /// bytes a pixel rather than 12, and an excerpt holds up to 128 frames.
    BlueRed([Vec<u8>; 2]),
    /// The opponent channels themselves, of any value: a difference of frames, a test picture.
    Opponent([Plane; 2]),
}

/// One channel of a frame read pixel by pixel (row-major), whether stored or worked out.
#[derive(Debug, Clone, Copy)]
pub enum Channel<'a> {
    /// Values kept as they are read.
    Stored(&'a Plane),
    /// A decoded colour minus the luma.
    ColourMinusLuma { colour: &'a [u8], luma: &'a Plane },
}

impl Channel<'_> {
    /// The value of pixel `index`, row-major.
    #[inline]
    pub fn at(&self, index: usize) -> f32 {
        match self {
            Channel::Stored(plane) => plane.data[index],
            Channel::ColourMinusLuma { colour, luma } => {
                f32::from(colour[index]) - luma.data[index]
            }
        }
    }

    /// The values of pixels `start..start + out.len()` (row-major) into `out`. One match for
    /// the lot, so a loop over `out` vectorises where one calling [`Self::at`] per pixel does
    /// not.
    pub fn values_into(&self, start: usize, out: &mut [f32]) {
        let range = start..start + out.len();
        match self {
            Channel::Stored(plane) => out.copy_from_slice(&plane.data[range]),
            Channel::ColourMinusLuma { colour, luma } => {
                let pixels = colour[range.clone()].iter().zip(&luma.data[range]);
                for (value, (&colour, &luma)) in out.iter_mut().zip(pixels) {
                    *value = f32::from(colour) - luma;
                }
            }
        }
    }

    /// Width and height.
    pub fn size(&self) -> (usize, usize) {
        let plane = match self {
            Channel::Stored(plane) => plane,
            Channel::ColourMinusLuma { luma, .. } => luma,
        };
        (plane.width, plane.height)
    }

    /// The value at column `x`, row `y`.
    pub fn get(&self, x: usize, y: usize) -> f32 {
        self.at(y * self.size().0 + x)
    }

    /// Bilinear sample, the same as [`Plane::sample`] gives on the channel's values; `None`
    /// outside the picture.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f32> {
        let (width, height) = self.size();
        bilinear(width, height, x, y, |i| self.at(i))
    }
}

impl Frame {
    pub fn width(&self) -> usize {
        self.gray.width
    }

    pub fn height(&self) -> usize {
        self.gray.height
    }

    /// Opponent colour channel `index`: 0 is B − Y, 1 is R − Y (0..255 scale).
    #[inline]
    pub fn chroma(&self, index: usize) -> Channel<'_> {
        match &self.colour {
            Colour::BlueRed(colour) => Channel::ColourMinusLuma {
                colour: &colour[index],
                luma: &self.gray,
            },
            Colour::Opponent(planes) => Channel::Stored(&planes[index]),
        }
    }

    /// Luma, B − Y and R − Y.
    pub fn channels(&self) -> [Channel<'_>; 3] {
        [Channel::Stored(&self.gray), self.chroma(0), self.chroma(1)]
    }

    /// This frame minus `earlier`, channel by channel: what changed between them. Each row
    /// of both is read with [`Channel::values_into`] and subtracted as a whole (loops that
    /// vectorise), not pixel by pixel through [`Channel::at`].
    pub fn minus(&self, earlier: &Frame) -> Frame {
        let subtract = |a: Channel, b: Channel| {
            let (width, height) = a.size();
            let mut data = vec![0.0; width * height];
            let mut subtrahend = vec![0.0; width];
            for (y, row) in data.chunks_exact_mut(width).enumerate() {
                a.values_into(y * width, row);
                b.values_into(y * width, &mut subtrahend);
                for (value, &earlier) in row.iter_mut().zip(&subtrahend) {
                    *value -= earlier;
                }
            }
            Plane {
                width,
                height,
                data,
            }
        };
        Frame {
            t_s: 0.5 * (self.t_s + earlier.t_s),
            gray: subtract(Channel::Stored(&self.gray), Channel::Stored(&earlier.gray)),
            colour: Colour::Opponent([
                subtract(self.chroma(0), earlier.chroma(0)),
                subtract(self.chroma(1), earlier.chroma(1)),
            ]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::{Colour, Frame, Plane};

    #[test]
    fn a_frame_minus_an_earlier_one_is_the_change_of_each_channel() {
        let (width, height) = (7, 3);
        let frame = |t_s: f64, shift: usize| {
            let level = |x: usize, y: usize, k: usize| ((x * 5 + y * 11 + shift * k) % 200) as u8;
            let plane = |k: usize| (0..width * height).map(move |i| level(i % width, i / width, k));
            Frame {
                t_s,
                gray: Plane::from_fn(width, height, |x, y| f32::from(level(x, y, 1))),
                colour: Colour::BlueRed([plane(2).collect(), plane(3).collect()]),
            }
        };
        let (earlier, later) = (frame(1.0, 0), frame(1.5, 9));
        let change = later.minus(&earlier);
        assert_eq!(change.t_s, 1.25);
        let (before, after) = (earlier.channels(), later.channels());
        for (channel, changed) in change.channels().iter().enumerate() {
            for i in 0..width * height {
                let expected = after[channel].at(i) - before[channel].at(i);
                assert_eq!(changed.at(i), expected, "channel {channel}, pixel {i}");
            }
        }
        // Opponent channels: B − Y then R − Y, changed by 9·(2 − 1) and 9·(3 − 1) here.
        assert_eq!(change.chroma(0).at(0), 9.0);
        assert_eq!(change.chroma(1).at(0), 18.0);
    }

    #[test]
    fn halving_keeps_a_flat_picture_and_a_ramp_and_clamps_at_the_border() {
        let flat = Plane::from_fn(11, 7, |_, _| 7.0).half();
        assert_eq!((flat.width, flat.height), (5, 3));
        assert!(flat.data.iter().all(|&v| v == 7.0), "{:?}", flat.data);
        // A ramp along x: pixel x of the half is the blur of 2x − 2..=2x + 2, which is 2x away
        // from the border; at x = 0 the clamped taps read 0, 0, 0, 1, 2.
        let ramp = Plane::from_fn(11, 7, |x, _| x as f32).half();
        for y in 0..3 {
            assert_eq!(ramp.get(0, y), (4.0 + 2.0) / 16.0);
            for x in 1..5 {
                assert_eq!(ramp.get(x, y), 2.0 * x as f32, "({x}, {y})");
            }
        }
    }

    #[test]
    fn a_window_holds_the_bilinear_samples_inside_and_at_the_border() {
        let plane = Plane::from_fn(23, 17, |x, y| ((x * 7 + y * 13) % 29) as f32 * 1.5);
        // Inside, half a window from the border, and hanging over each side.
        for (x, y) in [
            (10.3, 8.6),
            (2.0, 2.0),
            (0.4, 9.2),
            (21.7, 15.9),
            (11.0, -1.5),
        ] {
            let mut window = [[0.0f32; 5]; 5];
            plane.sample_window(x, y, &mut window);
            for (dy, row) in window.iter().enumerate() {
                for (dx, &sample) in row.iter().enumerate() {
                    let expected = plane.sample_clamped(x + dx as f64 - 2.0, y + dy as f64 - 2.0);
                    assert!(
                        (sample - expected).abs() < 1e-4,
                        "({x}, {y}) + ({dx}, {dy}): {sample} vs {expected}"
                    );
                }
            }
        }
    }
}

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
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let x0 = x.floor() as usize;
        let y0 = y.floor() as usize;
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let fx = (x - x0 as f64) as f32;
        let fy = (y - y0 as f64) as f32;
        let row = y0 * self.width;
        let p00 = self.data[row + x0];
        let p10 = self.data[row + x0 + 1];
        let p01 = self.data[row + self.width + x0];
        let p11 = self.data[row + self.width + x0 + 1];
        let top = p00 + (p10 - p00) * fx;
        let bottom = p01 + (p11 - p01) * fx;
        Some(top + (bottom - top) * fy)
    }

    /// Bilinear sample with the coordinates clamped into the picture.
    #[inline]
    pub fn sample_clamped(&self, x: f64, y: f64) -> f32 {
        let x = x.clamp(0.0, (self.width - 2) as f64);
        let y = y.clamp(0.0, (self.height - 2) as f64);
        self.sample(x, y).unwrap_or(0.0)
    }

    /// Bilinear samples at `(x + dx, y + dy)` for `dy`, `dx` in `−half..=half`, row by row,
    /// into `out` (cleared first), the same values [`Self::sample_clamped`] gives. Every
    /// sample shares one fractional offset, so inside the picture the weights are worked out
    /// once (a tracker's inner loop).
    pub fn sample_window(&self, x: f64, y: f64, half: usize, out: &mut Vec<f32>) {
        out.clear();
        let h = half as f64;
        let inside = x - h >= 0.0
            && y - h >= 0.0
            && x + h < (self.width - 2) as f64
            && y + h < (self.height - 2) as f64;
        if !inside {
            let half = half as isize;
            for dy in -half..=half {
                for dx in -half..=half {
                    out.push(self.sample_clamped(x + dx as f64, y + dy as f64));
                }
            }
            return;
        }
        let (x0, y0) = ((x - h).floor(), (y - h).floor());
        let (fx, fy) = ((x - h - x0) as f32, (y - h - y0) as f32);
        let (x0, y0) = (x0 as usize, y0 as usize);
        let side = 2 * half + 1;
        out.reserve(side * side);
        for row in 0..side {
            // Whole rows as slices: the inner loop then runs without bounds checks.
            let top = (y0 + row) * self.width + x0;
            let upper_row = &self.data[top..=top + side];
            let lower_row = &self.data[top + self.width..=top + self.width + side];
            out.extend(
                upper_row
                    .windows(2)
                    .zip(lower_row.windows(2))
                    .map(|(u, l)| {
                        let upper = u[0] + (u[1] - u[0]) * fx;
                        let lower = l[0] + (l[1] - l[0]) * fx;
                        upper + (lower - upper) * fy
                    }),
            );
        }
    }

    /// Halves each side after a 5-tap binomial blur (one Gaussian pyramid level), so detail
    /// finer than the new sampling does not alias into false motion.
    pub fn half(&self) -> Plane {
        const TAPS: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
        let (w, h) = (self.width, self.height);
        let width = (w / 2).max(1);
        let height = (h / 2).max(1);
        // Horizontal pass at the decimated columns, then the vertical pass at decimated rows.
        let mut rows = Plane::new(width, h);
        for y in 0..h {
            for x in 0..width {
                let mut sum = 0.0;
                for (k, tap) in TAPS.iter().enumerate() {
                    let sx = (2 * x as isize + k as isize - 2).clamp(0, w as isize - 1) as usize;
                    sum += tap * self.data[y * w + sx];
                }
                rows.data[y * width + x] = sum;
            }
        }
        Plane::from_fn(width, height, |x, y| {
            TAPS.iter()
                .enumerate()
                .map(|(k, tap)| {
                    let sy = (2 * y as isize + k as isize - 2).clamp(0, h as isize - 1) as usize;
                    tap * rows.data[sy * width + x]
                })
                .sum()
        })
    }
}

/// One decoded frame at the working resolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Presentation time in seconds from the clip's first frame.
    pub t_s: f64,
    /// Luma.
    pub gray: Plane,
    /// Opponent colour channels (B−Y, R−Y) at the same size as `gray`.
    pub chroma: [Plane; 2],
}

impl Frame {
    pub fn width(&self) -> usize {
        self.gray.width
    }

    pub fn height(&self) -> usize {
        self.gray.height
    }

    /// This frame minus `earlier`, plane by plane: what changed between them.
    pub fn minus(&self, earlier: &Frame) -> Frame {
        let subtract = |a: &Plane, b: &Plane| Plane {
            width: a.width,
            height: a.height,
            data: a.data.iter().zip(&b.data).map(|(x, y)| x - y).collect(),
        };
        Frame {
            t_s: 0.5 * (self.t_s + earlier.t_s),
            gray: subtract(&self.gray, &earlier.gray),
            chroma: [
                subtract(&self.chroma[0], &earlier.chroma[0]),
                subtract(&self.chroma[1], &earlier.chroma[1]),
            ],
        }
    }
}

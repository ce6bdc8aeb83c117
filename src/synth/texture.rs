//! Precomputed pictures sampled bilinearly: Cartesian ones for the background, the static
//! parts and the textured disc, polar ones (one blade pitch wide) for blades and spokes.

use std::sync::Mutex;

/// Calls `fill(j, row)` for every row `j` of `data` (rows of `row_len` items) on all cores.
/// Rows are handed out one at a time, so uneven rows (the rotor's, the picture's middle)
/// still share the work evenly; each row's result depends only on `j`.
pub(super) fn fill_rows_in_parallel<T: Send>(
    data: &mut [T],
    row_len: usize,
    fill: impl Fn(usize, &mut [T]) + Sync,
) {
    let count = data.len().div_ceil(row_len);
    let rows = Mutex::new(data.chunks_mut(row_len).enumerate());
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    std::thread::scope(|scope| {
        for _ in 0..threads.min(count) {
            scope.spawn(|| {
                loop {
                    let next = rows.lock().expect("no row panics").next();
                    let Some((j, row)) = next else { break };
                    fill(j, row);
                }
            });
        }
    });
}

/// A precomputed RGBA image (alpha premultiplied where it matters) sampled bilinearly.
pub(super) struct RgbaTable {
    width: usize,
    height: usize,
    /// Table coordinates of the scene point (0, 0).
    origin: (f64, f64),
    /// Four-wide texels also let the bilinear blend vectorise.
    data: Vec<[f32; 4]>,
}

impl RgbaTable {
    pub(super) fn build(
        width: usize,
        height: usize,
        origin: (f64, f64),
        texel: impl Fn(f64, f64) -> [f32; 4] + Sync,
    ) -> Self {
        let mut data = vec![[0.0; 4]; width * height];
        fill_rows_in_parallel(&mut data, width, |j, row| {
            for (i, out) in row.iter_mut().enumerate() {
                *out = texel(i as f64 - origin.0, j as f64 - origin.1);
            }
        });
        Self {
            width,
            height,
            origin,
            data,
        }
    }

    /// An opaque table from an RGB colour function.
    pub(super) fn opaque(
        width: usize,
        height: usize,
        origin: (f64, f64),
        colour: impl Fn(f64, f64) -> [f32; 3] + Sync,
    ) -> Self {
        Self::build(width, height, origin, |x, y| {
            let [r, g, b] = colour(x, y);
            [r, g, b, 1.0]
        })
    }

    #[inline]
    pub(super) fn sample(&self, x: f64, y: f64) -> [f32; 3] {
        let [r, g, b, _] = self.sample_rgba(x, y);
        [r, g, b]
    }

    #[inline]
    pub(super) fn sample_rgba(&self, x: f64, y: f64) -> [f32; 4] {
        let tx = (x + self.origin.0).clamp(0.0, (self.width - 2) as f64);
        let ty = (y + self.origin.1).clamp(0.0, (self.height - 2) as f64);
        let (i, j) = (tx as usize, ty as usize);
        let (fx, fy) = ((tx - i as f64) as f32, (ty - j as f64) as f32);
        let top = &self.data[j * self.width + i..][..2];
        let bottom = &self.data[(j + 1) * self.width + i..][..2];
        let weights = bilinear_weights(fx, fy);
        let mut out = [0.0f32; 4];
        for (texel, weight) in [top[0], top[1], bottom[0], bottom[1]].iter().zip(weights) {
            for (o, t) in out.iter_mut().zip(texel) {
                *o += weight * t;
            }
        }
        out
    }
}

/// Premultiplied RGBA over (radius, angle) for one period of a K-fold rotor: row i is the
/// radius i disc-plane pixels, column j the angle `(j / cols − ½)` periods from a blade's
/// axis. Sampling every blade from the same table makes the blades identical by construction,
/// and turning the rotor by a whole pitch then reproduces a frame to rounding error.
pub(super) struct PolarTable {
    rows: usize,
    cols: usize,
    data: Vec<[f32; 4]>,
}

/// A radius's place between two table rows, found once per pixel (the radius does not change
/// while the rotor turns under the pixel).
#[derive(Clone, Copy)]
pub(super) struct RowPos {
    offset: usize,
    weight: f32,
}

impl PolarTable {
    /// `texel(r, psi)`: colour at radius `r` pixels and `psi` radians from the blade axis
    /// (−period/2 ≤ psi < period/2).
    pub(super) fn build(
        rows: usize,
        cols: usize,
        period: f64,
        texel: impl Fn(f64, f64) -> [f32; 4] + Sync,
    ) -> Self {
        let mut data = vec![[0.0; 4]; rows * cols];
        fill_rows_in_parallel(&mut data, cols, |i, row| {
            for (j, out) in row.iter_mut().enumerate() {
                *out = texel(i as f64, (j as f64 / cols as f64 - 0.5) * period);
            }
        });
        Self { rows, cols, data }
    }

    pub(super) fn cols(&self) -> usize {
        self.cols
    }

    #[inline]
    pub(super) fn row_pos(&self, r: f64) -> RowPos {
        let t = r.clamp(0.0, (self.rows - 2) as f64);
        let i = t as usize;
        RowPos {
            offset: i * self.cols,
            weight: (t - i as f64) as f32,
        }
    }

    /// Bilinear sample at `row` and the fractional column `col` in [0, cols), wrapping round
    /// to column 0 past the last column.
    #[inline]
    pub(super) fn sample(&self, row: RowPos, col: f64) -> [f32; 4] {
        let j = (col as usize).min(self.cols - 1);
        let fx = (col - j as f64) as f32;
        let j1 = if j + 1 == self.cols { 0 } else { j + 1 };
        let (inner, outer) = (row.offset, row.offset + self.cols);
        let fy = row.weight;
        let texels = [
            self.data[inner + j],
            self.data[inner + j1],
            self.data[outer + j],
            self.data[outer + j1],
        ];
        let weights = bilinear_weights(fx, fy);
        let mut out = [0.0f32; 4];
        for (texel, weight) in texels.iter().zip(weights) {
            for (o, t) in out.iter_mut().zip(texel) {
                *o += weight * t;
            }
        }
        out
    }
}

/// Weights of the four texels around a point `(fx, fy)` past the top-left one: top-left,
/// top-right, bottom-left, bottom-right.
fn bilinear_weights(fx: f32, fy: f32) -> [f32; 4] {
    [
        (1.0 - fx) * (1.0 - fy),
        fx * (1.0 - fy),
        (1.0 - fx) * fy,
        fx * fy,
    ]
}

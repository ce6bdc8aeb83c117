//! Point tracking: a grid of query points followed through the analysis window.
//!
//! Trackers sit behind [`Tracker`] so a learned flow model can replace the built-in
//! pyramidal Lucas–Kanade tracker.

use std::borrow::Cow;

use super::error::EngineError;
use super::image::Frame;

/// One query point's path: `positions[i]` is where it is in frame `i` (working pixels),
/// `None` from the frame where the tracker lost it on.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    pub positions: Vec<Option<(f64, f64)>>,
}

impl Track {
    /// The positions up to the first loss.
    pub fn valid_prefix(&self) -> Vec<(f64, f64)> {
        self.positions.iter().map_while(|p| *p).collect()
    }
}

/// Follows query points through a run of frames.
pub trait Tracker: Send + Sync {
    /// Shown in diagnostics: which tracker ran.
    fn name(&self) -> String;

    /// Tracks every query point (given in frame 0's working pixels) through all `frames`.
    /// Returns one [`Track`] per query, in order, each with `frames.len()` entries.
    fn track(&self, frames: &[Frame], queries: &[(f64, f64)]) -> Result<Vec<Track>, EngineError>;
}

use super::image::Plane;

/// Side of the square window each point is matched over (pixels at each pyramid level): a
/// constant, so the window's arrays live on the stack and its loops are unrolled.
const WINDOW_SIDE: usize = 9;

/// One window's samples, row by row.
type Window = [[f32; WINDOW_SIDE]; WINDOW_SIDE];

/// Pyramidal Lucas–Kanade (Bouguet's formulation) with a forward–backward check.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LucasKanade {
    pub levels: usize,
    pub max_iterations: usize,
    /// A point is lost when tracking it forward then back misses its start by more (pixels).
    pub forward_backward_px: f64,
    /// Smallest eigenvalue of the window's structure tensor, per pixel, below which the
    /// window has too little texture to track.
    pub min_eigenvalue: f64,
}

impl Default for LucasKanade {
    fn default() -> Self {
        Self {
            levels: 4,
            max_iterations: 12,
            forward_backward_px: 1.0,
            min_eigenvalue: 1.0,
        }
    }
}

/// One frame's pyramid with its gradients, built once and used by every point. The full-size
/// level is the frame's own grey plane, borrowed: a copy per frame costs memory and time.
struct Level<'a> {
    image: Cow<'a, Plane>,
    grad_x: Plane,
    grad_y: Plane,
}

fn build_pyramid(gray: &Plane, levels: usize) -> Vec<Level<'_>> {
    let mut out = Vec::with_capacity(levels);
    let mut image = Cow::Borrowed(gray);
    for level in 0..levels {
        let (grad_x, grad_y) = gradients(&image);
        let next =
            (level + 1 < levels && image.width >= 16 && image.height >= 16).then(|| image.half());
        out.push(Level {
            image,
            grad_x,
            grad_y,
        });
        match next {
            Some(smaller) => image = Cow::Owned(smaller),
            None => break,
        }
    }
    out
}

/// Scharr derivatives (divided by 32 so they are per pixel), pixels beyond the border taken
/// as the border's. Rows are walked as slices: inside a row each neighbour column is a slice
/// of its own (a loop the compiler turns into vector instructions), and only the two end
/// pixels clamp their neighbours' indices.
fn gradients(image: &Plane) -> (Plane, Plane) {
    let (w, h) = (image.width, image.height);
    let (mut gx, mut gy) = (vec![0.0f32; w * h], vec![0.0f32; w * h]);
    let row = |y: usize| &image.data[y * w..(y + 1) * w];
    for (y, (gx_row, gy_row)) in gx
        .chunks_exact_mut(w)
        .zip(gy.chunks_exact_mut(w))
        .enumerate()
    {
        let rows = [row(y.saturating_sub(1)), row(y), row((y + 1).min(h - 1))];
        if w > 2 {
            scharr_inside(rows, &mut gx_row[1..w - 1], &mut gy_row[1..w - 1]);
        }
        for x in [0, w - 1] {
            let (dx, dy) = scharr_at(rows, x.saturating_sub(1), x, (x + 1).min(w - 1));
            (gx_row[x], gy_row[x]) = (dx, dy);
        }
    }
    let plane = |data| Plane {
        width: w,
        height: h,
        data,
    };
    (plane(gx), plane(gy))
}

/// The Scharr derivatives (per pixel) of a pixel from its neighbours: the rows above and
/// below at the columns left of it, at it and right of it, and its own row left and right.
#[inline(always)]
fn scharr([ul, ux, ur]: [f32; 3], [hl, hr]: [f32; 2], [dl, dx, dr]: [f32; 3]) -> (f32, f32) {
    (
        (3.0 * (ur - ul) + 10.0 * (hr - hl) + 3.0 * (dr - dl)) / 32.0,
        (3.0 * (dl - ul) + 10.0 * (dx - ux) + 3.0 * (dr - ur)) / 32.0,
    )
}

/// [`scharr`] at column `x` of the middle row of `[up, here, down]`, with `l` and `r` the
/// columns left and right of it.
fn scharr_at([up, here, down]: [&[f32]; 3], l: usize, x: usize, r: usize) -> (f32, f32) {
    scharr(
        [up[l], up[x], up[r]],
        [here[l], here[r]],
        [down[l], down[x], down[r]],
    )
}

/// [`scharr`] for every column but the two ends, into `gx` and `gy` (one shorter than the
/// row at each end): each neighbour column is a slice of its own, so the loop vectorises.
fn scharr_inside([up, here, down]: [&[f32]; 3], gx: &mut [f32], gy: &mut [f32]) {
    let n = gx.len();
    let (up_l, up_x, up_r) = (&up[..n], &up[1..=n], &up[2..n + 2]);
    let (here_l, here_r) = (&here[..n], &here[2..n + 2]);
    let (down_l, down_x, down_r) = (&down[..n], &down[1..=n], &down[2..n + 2]);
    for i in 0..n {
        (gx[i], gy[i]) = scharr(
            [up_l[i], up_x[i], up_r[i]],
            [here_l[i], here_r[i]],
            [down_l[i], down_x[i], down_r[i]],
        );
    }
}

impl LucasKanade {
    /// Tracks one point from pyramid `from` to pyramid `to`, starting from the guess `guess`
    /// (level-0 pixels). Returns the new position or `None` when lost.
    fn track_point(
        &self,
        from: &[Level],
        to: &[Level],
        point: (f64, f64),
        guess: (f64, f64),
    ) -> Option<(f64, f64)> {
        let levels = from.len().min(to.len());
        let top_scale = (1usize << (levels - 1)) as f64;
        let mut flow = (
            (guess.0 - point.0) / top_scale,
            (guess.1 - point.1) / top_scale,
        );
        for level in (0..levels).rev() {
            let scale = (1usize << level) as f64;
            let at = (point.0 / scale, point.1 / scale);
            match self.refine_flow(&from[level], &to[level], at, flow) {
                Some(refined) => flow = refined,
                // Too flat to track here. A coarse level just passes its flow on; at full
                // resolution the point is lost.
                None if level == 0 => return None,
                None => {}
            }
            if level > 0 {
                flow = (flow.0 * 2.0, flow.1 * 2.0);
            }
        }
        let result = (point.0 + flow.0, point.1 + flow.1);
        let base = &to[0].image;
        let inside = result.0 >= 0.0
            && result.1 >= 0.0
            && result.0 < (base.width - 1) as f64
            && result.1 < (base.height - 1) as f64;
        inside.then_some(result)
    }

    /// The flow of the window around `(px, py)` (this level's pixels) from `source` to
    /// `target`, refined from `flow` by Gauss–Newton steps; `None` where the window has too
    /// little texture to track. Windows may hang over the border at coarse levels: samples are
    /// clamped, and the final position check decides whether the point is still in the picture.
    fn refine_flow(
        &self,
        source: &Level,
        target: &Level,
        (px, py): (f64, f64),
        mut flow: (f64, f64),
    ) -> Option<(f64, f64)> {
        let (mut template, mut grads_x, mut grads_y, mut moved): (Window, Window, Window, Window) =
            Default::default();
        source.image.sample_window(px, py, &mut template);
        source.grad_x.sample_window(px, py, &mut grads_x);
        source.grad_y.sample_window(px, py, &mut grads_y);
        let (template, grads_x, grads_y) = (
            template.as_flattened(),
            grads_x.as_flattened(),
            grads_y.as_flattened(),
        );
        let (mut gxx, mut gxy, mut gyy) = (0.0f64, 0.0f64, 0.0f64);
        for (&ix, &iy) in grads_x.iter().zip(grads_y) {
            let (ix, iy) = (f64::from(ix), f64::from(iy));
            gxx += ix * ix;
            gxy += ix * iy;
            gyy += iy * iy;
        }
        let determinant = gxx * gyy - gxy * gxy;
        let trace = gxx + gyy;
        let min_eigen = 0.5 * (trace - ((gxx - gyy).powi(2) + 4.0 * gxy * gxy).sqrt());
        let area = (WINDOW_SIDE * WINDOW_SIDE) as f64;
        if min_eigen / area < self.min_eigenvalue || determinant <= 1e-12 {
            return None;
        }
        for _ in 0..self.max_iterations {
            target
                .image
                .sample_window(px + flow.0, py + flow.1, &mut moved);
            let (bx, by) = mismatch(template, moved.as_flattened(), grads_x, grads_y);
            let step_x = (gyy * bx - gxy * by) / determinant;
            let step_y = (gxx * by - gxy * bx) / determinant;
            flow.0 += step_x;
            flow.1 += step_y;
            if step_x * step_x + step_y * step_y < 1e-4 {
                break;
            }
        }
        Some(flow)
    }

    /// A point followed from one frame's pyramid to the next, or `None` when it fails the
    /// forward–backward check.
    fn step(&self, from: &[Level], to: &[Level], p: (f64, f64)) -> Option<(f64, f64)> {
        let forward = self.track_point(from, to, p, p)?;
        let back = self.track_point(to, from, forward, p)?;
        let miss = (back.0 - p.0).hypot(back.1 - p.1);
        (miss <= self.forward_backward_px).then_some(forward)
    }
}

/// The image mismatch vector `Σ (template − moved) · ∇template` over a window, summed in
/// `f64` in the window's order.
fn mismatch(template: &[f32], moved: &[f32], grads_x: &[f32], grads_y: &[f32]) -> (f64, f64) {
    let (mut bx, mut by) = (0.0f64, 0.0f64);
    for (((&value, &moved), &ix), &iy) in template.iter().zip(moved).zip(grads_x).zip(grads_y) {
        let difference = f64::from(value - moved);
        bx += difference * f64::from(ix);
        by += difference * f64::from(iy);
    }
    (bx, by)
}

/// Frames whose pyramids are built at once (in parallel) and dropped once every point has
/// been followed through them: memory for a batch, not for the whole window (a pyramid with
/// its gradients is about as big as its frame).
const PYRAMID_BATCH: usize = 8;

impl Tracker for LucasKanade {
    fn name(&self) -> String {
        "lucas-kanade".to_string()
    }

    /// Frame after frame, every point one step on (points are independent: split over the
    /// cores); a point is lost for good at its first failed step.
    fn track(&self, frames: &[Frame], queries: &[(f64, f64)]) -> Result<Vec<Track>, EngineError> {
        let mut tracks: Vec<Track> = queries
            .iter()
            .map(|&start| Track {
                positions: vec![Some(start)],
            })
            .collect();
        let mut current: Vec<Option<(f64, f64)>> = queries.iter().copied().map(Some).collect();
        let mut previous: Option<Vec<Level>> = None;
        for batch in frames.chunks(PYRAMID_BATCH) {
            let pyramids = super::parallel::map(batch, |f| build_pyramid(&f.gray, self.levels));
            for pyramid in pyramids {
                if let Some(from) = &previous {
                    current = super::parallel::map(&current, |p| {
                        p.and_then(|p| self.step(from, &pyramid, p))
                    });
                    for (track, position) in tracks.iter_mut().zip(&current) {
                        track.positions.push(*position);
                    }
                }
                previous = Some(pyramid);
            }
        }
        Ok(tracks)
    }
}

/// Query points on a grid of spacing `gamma` (the thesis's γ) inside `region`.
pub fn grid_points(
    width: usize,
    height: usize,
    gamma: f64,
    region: impl Fn(f64, f64) -> bool,
) -> Vec<(f64, f64)> {
    let mut points = Vec::new();
    let mut y = gamma / 2.0;
    while y < height as f64 - 1.0 {
        let mut x = gamma / 2.0;
        while x < width as f64 - 1.0 {
            if region(x, y) {
                points.push((x, y));
            }
            x += gamma;
        }
        y += gamma;
    }
    points
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::image::Colour;

    fn textured(width: usize, height: usize, shift: (f64, f64)) -> Frame {
        let pattern = |x: f64, y: f64| {
            (128.0
                + 50.0 * (x * 0.21).sin() * (y * 0.17).cos()
                + 40.0 * (x * 0.07 + y * 0.11).sin()
                + 30.0 * (x * 0.13 - y * 0.23).cos()) as f32
        };
        let gray = Plane::from_fn(width, height, |x, y| {
            pattern(x as f64 - shift.0, y as f64 - shift.1)
        });
        Frame {
            t_s: 0.0,
            colour: Colour::Opponent([Plane::new(width, height), Plane::new(width, height)]),
            gray,
        }
    }

    #[test]
    fn gradients_of_a_plane_are_its_slopes_and_half_of_them_at_the_border() {
        let (gx, gy) = gradients(&Plane::from_fn(9, 6, |x, y| {
            2.0 * x as f32 + 3.0 * y as f32
        }));
        for y in 0..6 {
            for x in 0..9 {
                // A border pixel is its own outer neighbour, so only one step of the slope shows.
                let x_span = if x == 0 || x == 8 { 0.5 } else { 1.0 };
                let y_span = if y == 0 || y == 5 { 0.5 } else { 1.0 };
                assert_eq!(gx.get(x, y), 2.0 * x_span, "gx ({x}, {y})");
                assert_eq!(gy.get(x, y), 3.0 * y_span, "gy ({x}, {y})");
            }
        }
    }

    #[test]
    fn follows_a_known_translation() {
        let frames: Vec<Frame> = (0..4)
            .map(|i| textured(160, 120, (3.3 * i as f64, -1.7 * i as f64)))
            .collect();
        let queries = grid_points(160, 120, 20.0, |x, y| {
            x > 30.0 && x < 120.0 && y > 30.0 && y < 90.0
        });
        assert!(queries.len() >= 8);
        let tracks = LucasKanade::default().track(&frames, &queries).unwrap();
        for (query, track) in queries.iter().zip(&tracks) {
            for (i, position) in track.positions.iter().enumerate() {
                let Some((x, y)) = *position else {
                    panic!("lost {query:?} at {i}: {:?}", track.positions)
                };
                assert!((x - query.0 - 3.3 * i as f64).abs() < 0.05, "x {x}");
                assert!((y - query.1 + 1.7 * i as f64).abs() < 0.05, "y {y}");
            }
        }
    }

    #[test]
    fn drops_points_on_a_flat_image() {
        let flat = Frame {
            t_s: 0.0,
            gray: Plane::from_fn(64, 64, |_, _| 100.0),
            colour: Colour::Opponent([Plane::new(64, 64), Plane::new(64, 64)]),
        };
        let frames = vec![flat.clone(), flat];
        let tracks = LucasKanade::default()
            .track(&frames, &[(32.0, 32.0)])
            .unwrap();
        assert_eq!(tracks[0].positions, vec![Some((32.0, 32.0)), None]);
    }

    #[test]
    fn grid_respects_the_region_and_spacing() {
        let points = grid_points(100, 50, 10.0, |x, _| x < 50.0);
        assert_eq!(points.len(), 5 * 5);
        assert_eq!(points[0], (5.0, 5.0));
        assert_eq!(points[1], (15.0, 5.0));
    }
}

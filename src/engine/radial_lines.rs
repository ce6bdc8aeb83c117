//! The axis and ellipse of a swept region made of thin radial lines. A spoked wheel's tyre,
//! rim and hub are uniform and do not flicker: only the spokes do, so the swept region is a
//! star of lines (at the strobe's few positions when the wheel turns in step with the
//! frames). Its pixel moments then weigh whichever lines happen to be brightest and miss
//! the centre, but every line still runs through the image of the axis (a projection keeps
//! lines straight and concurrent), so the lines' common point is the centre.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use super::fit::normalise_orientation;
use super::types::EllipseParams;

/// How far around a pixel (pixels) its line's direction is read: a 1–2 px line drawn on the
/// pixel grid is a staircase whose local gradients point along the grid, so the direction
/// comes from a stretch of the line several pixels long.
const DIRECTION_REACH: i64 = 5;

/// A line's direction at a pixel from the second moments of the region's pixels within
/// [`DIRECTION_REACH`]: the unit normal across the line and the coherence in [0, 1] (1 for a
/// straight line, 0 where lines cross or the region is a blob), or `None` at the border.
fn line_normal(mask: &[bool], width: usize, x: usize, y: usize) -> Option<(Vector2<f64>, f64)> {
    let height = mask.len() / width;
    let r = DIRECTION_REACH;
    let (x, y) = (x as i64, y as i64);
    if x < r || y < r || x + r >= width as i64 || y + r >= height as i64 {
        return None;
    }
    let (mut n, mut sum, mut sum_sq) = (0.0, Vector2::zeros(), Matrix2::zeros());
    for dy in -r..=r {
        for dx in -r..=r {
            let on = mask[((y + dy) * width as i64 + x + dx) as usize];
            if on && dx * dx + dy * dy <= r * r {
                let d = Vector2::new(dx as f64, dy as f64);
                n += 1.0;
                sum += d;
                sum_sq += d * d.transpose();
            }
        }
    }
    let mean = sum / n;
    let eigen = (sum_sq / n - mean * mean.transpose()).symmetric_eigen();
    let across = usize::from(eigen.eigenvalues[1] < eigen.eigenvalues[0]);
    let (low, high) = (eigen.eigenvalues[across], eigen.eigenvalues[1 - across]);
    let coherence = (high - low) / (high + low).max(1e-9);
    Some((eigen.eigenvectors.column(across).into_owned(), coherence))
}

/// Distance scale (pixels) below which a line is taken to pass through the centre at the
/// end; earlier rounds start wider so that a badly placed start does not reject the lines.
const FINAL_TOLERANCE_PX: f64 = 1.5;

/// The point the region's lines have in common: least squares over the lines through each
/// pixel, re-weighted round by round so that structure not pointing at the centre (the rim's
/// arc, a hub's edge) drops out. `None` when the lines do not pin a point (all parallel).
pub fn common_point(
    region: &[usize],
    width: usize,
    height: usize,
    start: (f64, f64),
    size: f64,
) -> Option<(f64, f64)> {
    let mut mask = vec![false; width * height];
    region.iter().for_each(|&i| mask[i] = true);
    let lines: Vec<(Vector2<f64>, Vector2<f64>, f64)> = region
        .iter()
        .filter_map(|&i| {
            let (x, y) = (i % width, i / width);
            let (normal, weight) = line_normal(&mask, width, x, y)?;
            Some((Vector2::new(x as f64, y as f64), normal, weight))
        })
        .collect();
    let mut centre = Vector2::new(start.0, start.1);
    let mut tolerance = (0.1 * size).max(FINAL_TOLERANCE_PX);
    for _ in 0..8 {
        let (mut normal_eq, mut rhs) = (Matrix2::zeros(), Vector2::zeros());
        for (p, n, weight) in &lines {
            let miss = n.dot(&(centre - p)) / tolerance;
            let projector = n * n.transpose() * (weight / (1.0 + miss * miss));
            normal_eq += projector;
            rhs += projector * p;
        }
        // Lines all along one direction leave the point free along it.
        let eigen = normal_eq.symmetric_eigen();
        if eigen.eigenvalues.min() < 0.05 * eigen.eigenvalues.max() {
            return None;
        }
        centre = normal_eq.try_inverse()? * rhs;
        tolerance = (tolerance * 0.6).max(FINAL_TOLERANCE_PX);
    }
    Some((centre.x, centre.y))
}

/// Angular bins (about the common point) in which the lines' far ends are read.
const TIP_BINS: usize = 180;

/// The ellipse through the lines' far ends about their common point. A wheel's spokes are
/// all as long, so their ends lie on a circle in the wheel's plane, imaged as an ellipse of
/// the wheel's tilt; the pixels' own moments would instead weigh each line by its width on
/// the pixel grid and its brightness. `None` with too few ends to fit.
pub fn tip_ellipse(region: &[usize], width: usize, centre: (f64, f64)) -> Option<EllipseParams> {
    let mut tips = [Vector2::zeros(); TIP_BINS];
    for &i in region {
        let d = Vector2::new((i % width) as f64 - centre.0, (i / width) as f64 - centre.1);
        let turn = d.y.atan2(d.x) / std::f64::consts::TAU + 0.5;
        let bin = ((turn * TIP_BINS as f64) as usize).min(TIP_BINS - 1);
        if d.norm() > tips[bin].norm() {
            tips[bin] = d;
        }
    }
    let longest = tips.iter().map(|t| t.norm()).fold(0.0, f64::max);
    // A line's pixels straddle the bins beside its own: only a bin farther out than both
    // neighbours holds an end. One that holds only the inner part of a line, or stray
    // pixels, is no end either.
    let reach = |i: usize| tips[i % TIP_BINS].norm();
    let mut ends: Vec<Vector2<f64>> = (0..TIP_BINS)
        .filter(|&i| {
            let r = reach(i);
            r > 0.5 * longest && r >= reach(i + TIP_BINS - 1) && r >= reach(i + 1)
        })
        .map(|i| tips[i])
        .collect();
    let mut conic = None;
    for _ in 0..2 {
        let fitted = centred_conic(&ends)?;
        // Ends well inside or outside the fit are broken or stray lines: fit without them.
        ends.retain(|e| ((e.transpose() * fitted * e)[0] - 1.0).abs() < 0.1);
        conic = Some(fitted);
    }
    let eigen = conic?.symmetric_eigen();
    let minor = usize::from(eigen.eigenvalues[1] > eigen.eigenvalues[0]);
    let (flat, steep) = (eigen.eigenvalues[1 - minor], eigen.eigenvalues[minor]);
    if flat <= 0.0 || steep <= 0.0 {
        return None;
    }
    let direction = eigen.eigenvectors.column(1 - minor);
    Some(EllipseParams {
        cx: centre.0,
        cy: centre.1,
        a: 1.0 / flat.sqrt(),
        b: 1.0 / steep.sqrt(),
        theta: normalise_orientation(direction[1].atan2(direction[0])),
    })
}

/// The centred conic `pᵀ M p = 1` nearest the points (least squares on M's three entries).
fn centred_conic(points: &[Vector2<f64>]) -> Option<Matrix2<f64>> {
    if points.len() < 5 {
        return None;
    }
    let (mut normal_eq, mut rhs) = (Matrix3::zeros(), Vector3::zeros());
    for p in points {
        let row = Vector3::new(p.x * p.x, 2.0 * p.x * p.y, p.y * p.y);
        normal_eq += row * row.transpose();
        rhs += row;
    }
    let m = normal_eq.try_inverse()? * rhs;
    Some(Matrix2::new(m[0], m[1], m[1], m[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A mask of `spokes` one-pixel lines from 0.15 to 1 of `radius` about `centre`, seen
    /// foreshortened to `ratio` across the direction `theta`.
    fn star(
        width: usize,
        centre: (f64, f64),
        radius: f64,
        ratio: f64,
        spokes: usize,
    ) -> Vec<usize> {
        let theta = 0.3f64;
        let mut region = Vec::new();
        for k in 0..spokes {
            let phi = std::f64::consts::TAU * (k as f64 + 0.2) / spokes as f64;
            let (u, v) = (phi.cos(), ratio * phi.sin());
            let (x, y) = (
                u * theta.cos() - v * theta.sin(),
                u * theta.sin() + v * theta.cos(),
            );
            for step in (0.15 * radius * 4.0) as usize..=(radius * 4.0) as usize {
                let s = step as f64 / 4.0;
                let (px, py) = ((centre.0 + s * x).round(), (centre.1 + s * y).round());
                region.push(py as usize * width + px as usize);
            }
        }
        region.sort_unstable();
        region.dedup();
        region
    }

    #[test]
    fn lines_meet_at_the_axis_from_a_poor_start() {
        let (w, h) = (160, 150);
        let region = star(w, (80.3, 74.6), 60.0, 0.8, 7);
        let (x, y) = common_point(&region, w, h, (86.0, 66.0), 60.0).unwrap();
        assert!((x - 80.3).hypot(y - 74.6) < 0.5, "{x} {y}");
    }

    #[test]
    fn spoke_ends_give_the_tilted_outline() {
        let w = 160;
        let region = star(w, (80.0, 75.0), 60.0, 0.8, 9);
        let e = tip_ellipse(&region, w, (80.0, 75.0)).unwrap();
        assert!(
            (e.a - 60.0).abs() < 1.5 && (e.b / e.a - 0.8).abs() < 0.03,
            "{e:?}"
        );
        assert!((e.theta - 0.3).abs() < 0.05, "{e:?}");
    }

    #[test]
    fn parallel_lines_pin_no_point() {
        let w = 100;
        let region: Vec<usize> = (0..3)
            .flat_map(|row| (10..90).map(move |x| (20 + 25 * row) * w + x))
            .collect();
        assert!(common_point(&region, w, 100, (50.0, 45.0), 40.0).is_none());
    }
}

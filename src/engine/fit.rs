//! Ellipse fitting: a direct least-squares conic fit per trajectory (Halíř & Flusser's
//! numerically stable form of Fitzgibbon's method), the thesis's selection of reliable
//! ellipses, and their common ellipse.

use nalgebra::{Matrix2, Matrix3, Vector3};

use super::stats::median;
use super::types::EllipseParams;

/// Conic coefficients of `A x² + B xy + C y² + D x + E y + F = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Conic {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
    pub e: f64,
    pub f: f64,
}

/// Fits an ellipse to at least five points. Returns `None` when the points do not determine
/// an ellipse (collinear, too few, or the best conic is a hyperbola/parabola).
pub fn fit_ellipse(points: &[(f64, f64)]) -> Option<EllipseParams> {
    if points.len() < 5 {
        return None;
    }
    // Centre and scale the points: the scatter matrices are then well conditioned.
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let spread = (points
        .iter()
        .map(|p| (p.0 - mx).powi(2) + (p.1 - my).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    if spread < 1e-9 {
        return None;
    }
    let scale = 1.0 / spread;
    let mut s1 = Matrix3::<f64>::zeros();
    let mut s2 = Matrix3::<f64>::zeros();
    let mut s3 = Matrix3::<f64>::zeros();
    for &(px, py) in points {
        let x = (px - mx) * scale;
        let y = (py - my) * scale;
        let quadratic = Vector3::new(x * x, x * y, y * y);
        let linear = Vector3::new(x, y, 1.0);
        s1 += quadratic * quadratic.transpose();
        s2 += quadratic * linear.transpose();
        s3 += linear * linear.transpose();
    }
    let t = -(s3.try_inverse()? * s2.transpose());
    let m = s1 + s2 * t;
    // Premultiply by the inverse of the ellipse constraint matrix [[0,0,2],[0,−1,0],[2,0,0]].
    let reduced = Matrix3::from_rows(&[(m.row(2) / 2.0), (-m.row(1)), (m.row(0) / 2.0)]);
    let quadratic_part = best_ellipse_eigenvector(&reduced)?;
    let linear_part = t * quadratic_part;
    let conic = Conic {
        a: quadratic_part[0],
        b: quadratic_part[1],
        c: quadratic_part[2],
        d: linear_part[0],
        e: linear_part[1],
        f: linear_part[2],
    };
    let mut ellipse = conic_to_ellipse(&conic)?;
    ellipse.cx = ellipse.cx / scale + mx;
    ellipse.cy = ellipse.cy / scale + my;
    ellipse.a /= scale;
    ellipse.b /= scale;
    Some(ellipse)
}

/// The eigenvector of the reduced scatter matrix that satisfies the ellipse condition
/// 4AC − B² > 0 (there is exactly one for noisy elliptical data).
fn best_ellipse_eigenvector(matrix: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let eigenvalues = matrix.complex_eigenvalues();
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for eigenvalue in eigenvalues.iter() {
        if eigenvalue.im.abs() > 1e-9 * (1.0 + eigenvalue.re.abs()) {
            continue;
        }
        let shifted = matrix - Matrix3::identity() * eigenvalue.re;
        let vector = null_vector(&shifted)?;
        let condition = 4.0 * vector[0] * vector[2] - vector[1] * vector[1];
        if condition > 0.0 && best.as_ref().is_none_or(|(c, _)| condition > *c) {
            best = Some((condition, vector));
        }
    }
    best.map(|(_, v)| v)
}

/// A unit vector spanning the null space of a rank-2 3×3 matrix: the longest cross product of
/// two of its rows.
fn null_vector(matrix: &Matrix3<f64>) -> Option<Vector3<f64>> {
    let rows = [
        matrix.row(0).transpose(),
        matrix.row(1).transpose(),
        matrix.row(2).transpose(),
    ];
    let candidates = [
        rows[0].cross(&rows[1]),
        rows[0].cross(&rows[2]),
        rows[1].cross(&rows[2]),
    ];
    let best = candidates
        .iter()
        .max_by(|x, y| x.norm_squared().total_cmp(&y.norm_squared()))?;
    let norm = best.norm();
    (norm > 1e-300).then(|| best / norm)
}

/// Centre, semi-axes and orientation of an elliptical conic.
pub fn conic_to_ellipse(conic: &Conic) -> Option<EllipseParams> {
    let Conic { a, b, c, d, e, f } = *conic;
    let determinant = 4.0 * a * c - b * b;
    if determinant <= 0.0 {
        return None;
    }
    let cx = (b * e - 2.0 * c * d) / determinant;
    let cy = (b * d - 2.0 * a * e) / determinant;
    let value_at_centre = a * cx * cx + b * cx * cy + c * cy * cy + d * cx + e * cy + f;
    let form = Matrix2::new(a, b / 2.0, b / 2.0, c);
    let eigen = form.symmetric_eigen();
    let (small, large) = if eigen.eigenvalues[0] <= eigen.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let lambda_major = eigen.eigenvalues[small];
    let lambda_minor = eigen.eigenvalues[large];
    let major_sq = -value_at_centre / lambda_major;
    let minor_sq = -value_at_centre / lambda_minor;
    if !(major_sq > 0.0 && minor_sq > 0.0) {
        return None;
    }
    let direction = eigen.eigenvectors.column(small);
    let theta = normalise_orientation(direction[1].atan2(direction[0]));
    Some(EllipseParams {
        cx,
        cy,
        a: major_sq.sqrt(),
        b: minor_sq.sqrt(),
        theta,
    })
}

/// An axis orientation is defined modulo π: map it into (−π/2, π/2].
pub fn normalise_orientation(theta: f64) -> f64 {
    use std::f64::consts::PI;
    let wrapped = (theta + PI / 2.0).rem_euclid(PI) - PI / 2.0;
    if wrapped == -PI / 2.0 {
        PI / 2.0
    } else {
        wrapped
    }
}

/// Thresholds for keeping an ellipse as a rotational point's trajectory.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectionParams {
    /// Centre must lie within this fraction of the median semi-major axis of the median centre.
    /// (The thesis scaled ε by the centre's pixel coordinates; a fraction of the object's size
    /// means the same at every position in the picture.)
    pub centre_tolerance: f64,
    /// Axis ratio a/b must lie within this fraction of the median ratio (the thesis's δ = 0.3).
    pub ratio_tolerance: f64,
    /// Smallest semi-major axis worth keeping, in pixels: static points fit tiny ellipses.
    pub min_semi_major_px: f64,
}

impl Default for SelectionParams {
    fn default() -> Self {
        Self {
            centre_tolerance: 0.15,
            ratio_tolerance: 0.3,
            min_semi_major_px: 3.0,
        }
    }
}

/// Picks reliable ellipses (indices into `ellipses`) and returns their common ellipse.
pub fn select_reliable(
    ellipses: &[Option<EllipseParams>],
    params: &SelectionParams,
    max_semi_major_px: f64,
) -> (Vec<usize>, Option<EllipseParams>) {
    let plausible: Vec<usize> = ellipses
        .iter()
        .enumerate()
        .filter_map(|(i, e)| {
            let e = e.as_ref()?;
            let finite = e.cx.is_finite() && e.cy.is_finite() && e.a.is_finite();
            (finite && e.a >= params.min_semi_major_px && e.a <= max_semi_major_px && e.b > 0.0)
                .then_some(i)
        })
        .collect();
    if plausible.is_empty() {
        return (Vec::new(), None);
    }
    let get = |i: usize| ellipses[i].expect("plausible ellipses exist");
    let cx: Vec<f64> = plausible.iter().map(|&i| get(i).cx).collect();
    let cy: Vec<f64> = plausible.iter().map(|&i| get(i).cy).collect();
    let axes: Vec<f64> = plausible.iter().map(|&i| get(i).a).collect();
    let (Some(mcx), Some(mcy), Some(ma)) = (median(&cx), median(&cy), median(&axes)) else {
        return (Vec::new(), None);
    };
    let radius = params.centre_tolerance * ma;
    let by_centre: Vec<usize> = plausible
        .into_iter()
        .filter(|&i| {
            let e = get(i);
            (e.cx - mcx).hypot(e.cy - mcy) <= radius
        })
        .collect();
    let ratios: Vec<f64> = by_centre.iter().map(|&i| get(i).a / get(i).b).collect();
    let Some(median_ratio) = median(&ratios) else {
        return (Vec::new(), None);
    };
    let kept: Vec<usize> = by_centre
        .into_iter()
        .filter(|&i| {
            (get(i).a / get(i).b - median_ratio).abs() <= params.ratio_tolerance * median_ratio
        })
        .collect();
    let common = common_ellipse(&kept.iter().map(|&i| get(i)).collect::<Vec<_>>());
    (kept, common)
}

/// The mean shape of concentric trajectory ellipses: median centre, median axis ratio, and the
/// eccentricity-weighted mean orientation (near-circles say little about orientation).
/// The semi-major axis is the largest kept one, i.e. the outermost tracked radius.
pub fn common_ellipse(ellipses: &[EllipseParams]) -> Option<EllipseParams> {
    if ellipses.is_empty() {
        return None;
    }
    let cx = median(&ellipses.iter().map(|e| e.cx).collect::<Vec<_>>())?;
    let cy = median(&ellipses.iter().map(|e| e.cy).collect::<Vec<_>>())?;
    let ratio = median(&ellipses.iter().map(|e| e.b / e.a).collect::<Vec<_>>())?;
    let (mut sx, mut sy) = (0.0, 0.0);
    for e in ellipses {
        let weight = 1.0 - (e.b / e.a).powi(2);
        sx += weight * (2.0 * e.theta).cos();
        sy += weight * (2.0 * e.theta).sin();
    }
    let theta = if sx.hypot(sy) > 1e-12 {
        normalise_orientation(0.5 * sy.atan2(sx))
    } else {
        0.0
    };
    let a = ellipses.iter().map(|e| e.a).fold(0.0, f64::max);
    Some(EllipseParams {
        cx,
        cy,
        a,
        b: a * ratio.min(1.0),
        theta,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn sample(e: &EllipseParams, from: f64, to: f64, n: usize) -> Vec<(f64, f64)> {
        (0..n)
            .map(|i| {
                let t = from + (to - from) * i as f64 / (n - 1) as f64;
                let (x, y) = (e.a * t.cos(), e.b * t.sin());
                let (s, c) = e.theta.sin_cos();
                (e.cx + c * x - s * y, e.cy + s * x + c * y)
            })
            .collect()
    }

    fn assert_close(got: &EllipseParams, want: &EllipseParams, tol: f64) {
        assert!((got.cx - want.cx).abs() < tol, "cx {got:?} vs {want:?}");
        assert!((got.cy - want.cy).abs() < tol, "cy {got:?} vs {want:?}");
        assert!((got.a - want.a).abs() < tol, "a {got:?} vs {want:?}");
        assert!((got.b - want.b).abs() < tol, "b {got:?} vs {want:?}");
        let dtheta = normalise_orientation(got.theta - want.theta);
        assert!(dtheta.abs() < tol, "theta {got:?} vs {want:?}");
    }

    #[test]
    fn fits_an_exact_full_ellipse() {
        let truth = EllipseParams {
            cx: 120.0,
            cy: -40.0,
            a: 50.0,
            b: 20.0,
            theta: 0.4,
        };
        let fitted = fit_ellipse(&sample(&truth, 0.0, 2.0 * PI, 40)).unwrap();
        assert_close(&fitted, &truth, 1e-6);
    }

    #[test]
    fn fits_a_short_arc_exactly() {
        // 60° of arc, as a slow clip gives in one second.
        let truth = EllipseParams {
            cx: 300.0,
            cy: 200.0,
            a: 80.0,
            b: 56.0,
            theta: -1.1,
        };
        let fitted = fit_ellipse(&sample(&truth, 0.3, 0.3 + PI / 3.0, 30)).unwrap();
        assert_close(&fitted, &truth, 1e-4);
    }

    #[test]
    fn fits_a_circle_with_noise_closely() {
        let truth = EllipseParams {
            cx: 10.0,
            cy: 10.0,
            a: 30.0,
            b: 30.0,
            theta: 0.0,
        };
        let mut points = sample(&truth, 0.0, 2.0 * PI, 64);
        for (i, p) in points.iter_mut().enumerate() {
            // Deterministic ±0.2 px jitter.
            let jitter = 0.2 * ((i * 7919 % 13) as f64 / 6.0 - 1.0);
            p.0 += jitter;
            p.1 -= jitter;
        }
        let fitted = fit_ellipse(&points).unwrap();
        assert!((fitted.cx - 10.0).abs() < 0.1 && (fitted.cy - 10.0).abs() < 0.1);
        assert!((fitted.a - 30.0).abs() < 0.2 && (fitted.b - 30.0).abs() < 0.2);
    }

    #[test]
    fn rejects_degenerate_point_sets() {
        assert!(fit_ellipse(&[(0.0, 0.0); 10]).is_none());
        let line: Vec<(f64, f64)> = (0..10).map(|i| (i as f64, 2.0 * i as f64)).collect();
        assert!(fit_ellipse(&line).is_none());
        assert!(fit_ellipse(&[(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]).is_none());
    }

    #[test]
    fn conic_of_a_rotated_ellipse_converts_back() {
        // x²/16 + y²/4 = 1 rotated by 90°: x²/4 + y²/16 = 1 → 4x² + y² − 16 = 0.
        let conic = Conic {
            a: 4.0,
            b: 0.0,
            c: 1.0,
            d: 0.0,
            e: 0.0,
            f: -16.0,
        };
        let e = conic_to_ellipse(&conic).unwrap();
        assert!((e.a - 4.0).abs() < 1e-12 && (e.b - 2.0).abs() < 1e-12);
        assert!((e.theta.abs() - PI / 2.0).abs() < 1e-12);
        assert!(e.cx.abs() < 1e-12 && e.cy.abs() < 1e-12);
    }

    #[test]
    fn selection_drops_static_and_off_centre_trajectories() {
        let good = |a: f64| {
            Some(EllipseParams {
                cx: 100.0 + a * 0.01,
                cy: 100.0,
                a,
                b: a * 0.7,
                theta: 0.2,
            })
        };
        let mut ellipses: Vec<Option<EllipseParams>> =
            (0..10).map(|i| good(20.0 + 5.0 * i as f64)).collect();
        // A static point: tiny ellipse at its own position.
        ellipses.push(Some(EllipseParams {
            cx: 10.0,
            cy: 10.0,
            a: 0.5,
            b: 0.4,
            theta: 0.0,
        }));
        // Moving but not about the common centre.
        ellipses.push(Some(EllipseParams {
            cx: 160.0,
            cy: 40.0,
            a: 30.0,
            b: 21.0,
            theta: 0.2,
        }));
        // Right centre, wrong shape.
        ellipses.push(Some(EllipseParams {
            cx: 100.0,
            cy: 100.0,
            a: 40.0,
            b: 10.0,
            theta: 0.2,
        }));
        ellipses.push(None);
        let (kept, common) = select_reliable(&ellipses, &SelectionParams::default(), 500.0);
        assert_eq!(kept, (0..10).collect::<Vec<_>>());
        let common = common.unwrap();
        assert!((common.cx - 100.0).abs() < 1.0 && (common.cy - 100.0).abs() < 1e-9);
        assert!((common.b / common.a - 0.7).abs() < 1e-9);
        assert!((common.theta - 0.2).abs() < 1e-9);
    }
}

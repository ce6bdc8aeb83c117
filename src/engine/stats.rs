//! Robust statistics and small least-squares fits used by several stages.

/// Median of the finite values; `None` when there are none.
pub fn median(values: &[f64]) -> Option<f64> {
    quantile(values, 0.5)
}

/// Linear-interpolated quantile `q` in 0..=1 of the finite values.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let position = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let lower = position.floor() as usize;
    let upper = position.ceil() as usize;
    let fraction = position - lower as f64;
    Some(sorted[lower] + (sorted[upper] - sorted[lower]) * fraction)
}

/// Nearest-rank quantile `q` in 0..=1 that keeps infinite values (a clip without an answer
/// has an unbounded error and must not silently drop out of the statistics); `None` when
/// there are no values.
pub fn nearest_rank(values: &[f64], q: f64) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let rank = ((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len());
    Some(sorted[rank - 1])
}

/// Median absolute deviation scaled to estimate a normal distribution's σ.
pub fn mad_sigma(values: &[f64]) -> Option<f64> {
    let centre = median(values)?;
    let deviations: Vec<f64> = values.iter().map(|v| (v - centre).abs()).collect();
    median(&deviations).map(|mad| 1.4826 * mad)
}

/// Mean of the finite values.
pub fn mean(values: &[f64]) -> Option<f64> {
    let finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if finite.is_empty() {
        None
    } else {
        Some(finite.iter().sum::<f64>() / finite.len() as f64)
    }
}

/// Wraps an angle in degrees into (−180, 180].
pub fn wrap_deg(angle: f64) -> f64 {
    let wrapped = (angle + 180.0).rem_euclid(360.0) - 180.0;
    if wrapped == -180.0 { 180.0 } else { wrapped }
}

/// Wraps an angle in degrees into (−period/2, period/2].
pub fn wrap_period(angle: f64, period: f64) -> f64 {
    let half = period / 2.0;
    let wrapped = (angle + half).rem_euclid(period) - half;
    if wrapped == -half { half } else { wrapped }
}

/// Unwraps a sequence of angles (degrees) so that consecutive differences lie in (−180, 180].
pub fn unwrap_deg(angles: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(angles.len());
    let mut previous: Option<(f64, f64)> = None; // (raw, unwrapped)
    for &raw in angles {
        let unwrapped = match previous {
            None => raw,
            Some((previous_raw, previous_unwrapped)) => {
                previous_unwrapped + wrap_deg(raw - previous_raw)
            }
        };
        out.push(unwrapped);
        previous = Some((raw, unwrapped));
    }
    out
}

/// A weighted polynomial least-squares fit `y = Σ c_k x^k` with standard errors.
#[derive(Debug, Clone, PartialEq)]
pub struct PolyFit {
    pub coefficients: Vec<f64>,
    pub standard_errors: Vec<f64>,
    /// Weighted residual standard deviation.
    pub residual_sigma: f64,
    pub n: usize,
}

impl PolyFit {
    pub fn eval(&self, x: f64) -> f64 {
        self.coefficients
            .iter()
            .rev()
            .fold(0.0, |acc, coefficient| acc * x + coefficient)
    }

    /// Derivative at `x`.
    pub fn slope(&self, x: f64) -> f64 {
        self.coefficients
            .iter()
            .enumerate()
            .skip(1)
            .map(|(k, c)| k as f64 * c * x.powi(k as i32 - 1))
            .sum()
    }

    /// Standard error of the derivative at `x` (from the full covariance).
    pub fn slope_error(&self, x: f64, covariance: &nalgebra::DMatrix<f64>) -> f64 {
        let gradient: Vec<f64> = (0..self.coefficients.len())
            .map(|k| {
                if k == 0 {
                    0.0
                } else {
                    k as f64 * x.powi(k as i32 - 1)
                }
            })
            .collect();
        let g = nalgebra::DVector::from_vec(gradient);
        (g.transpose() * covariance * &g)[(0, 0)].max(0.0).sqrt()
    }
}

/// Fits a polynomial of `degree` to weighted points. Returns the fit and the coefficients'
/// covariance matrix (scaled by the residual variance).
pub fn poly_fit(
    xs: &[f64],
    ys: &[f64],
    weights: &[f64],
    degree: usize,
) -> Option<(PolyFit, nalgebra::DMatrix<f64>)> {
    let terms = degree + 1;
    let n = xs.len();
    if n < terms || ys.len() != n || weights.len() != n {
        return None;
    }
    let mut normal = nalgebra::DMatrix::<f64>::zeros(terms, terms);
    let mut rhs = nalgebra::DVector::<f64>::zeros(terms);
    let mut weight_sum = 0.0;
    for ((&x, &y), &w) in xs.iter().zip(ys).zip(weights) {
        if !(w > 0.0 && x.is_finite() && y.is_finite()) {
            continue;
        }
        weight_sum += w;
        let powers: Vec<f64> = (0..terms).map(|k| x.powi(k as i32)).collect();
        for i in 0..terms {
            rhs[i] += w * powers[i] * y;
            for j in 0..terms {
                normal[(i, j)] += w * powers[i] * powers[j];
            }
        }
    }
    if weight_sum <= 0.0 {
        return None;
    }
    let inverse = normal.clone().try_inverse()?;
    let coefficients = &inverse * rhs;
    let mut residual_sum = 0.0;
    let mut used = 0usize;
    for ((&x, &y), &w) in xs.iter().zip(ys).zip(weights) {
        if !(w > 0.0 && x.is_finite() && y.is_finite()) {
            continue;
        }
        let predicted: f64 = (0..terms).map(|k| coefficients[k] * x.powi(k as i32)).sum();
        residual_sum += w * (y - predicted).powi(2);
        used += 1;
    }
    if used < terms {
        return None;
    }
    let dof = (used - terms).max(1) as f64;
    // Weights are relative: scale by the mean weight so sigma is in y units.
    let mean_weight = weight_sum / used as f64;
    let variance = residual_sum / dof;
    let covariance = &inverse * variance;
    let standard_errors = (0..terms)
        .map(|k| covariance[(k, k)].max(0.0).sqrt())
        .collect();
    Some((
        PolyFit {
            coefficients: coefficients.iter().copied().collect(),
            standard_errors,
            residual_sigma: (variance / mean_weight).sqrt(),
            n: used,
        },
        covariance,
    ))
}

/// Sub-sample position of a peak from three neighbouring values (parabola through them).
/// Returns the offset in −0.5..=0.5 from the middle sample.
pub fn parabolic_peak_offset(left: f64, centre: f64, right: f64) -> f64 {
    let denominator = left - 2.0 * centre + right;
    if denominator.abs() < 1e-12 {
        return 0.0;
    }
    (0.5 * (left - right) / denominator).clamp(-0.5, 0.5)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_and_quantiles_of_known_sets() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), Some(2.5));
        assert_eq!(median(&[]), None);
        assert_eq!(median(&[f64::NAN, 5.0]), Some(5.0));
        assert_eq!(quantile(&[0.0, 10.0], 0.9), Some(9.0));
    }

    #[test]
    fn mad_sigma_ignores_outliers() {
        let mut values = vec![10.0, 11.0, 9.0, 10.5, 9.5];
        let clean = mad_sigma(&values).unwrap();
        values.push(1000.0);
        let dirty = mad_sigma(&values).unwrap();
        assert!((clean - 0.7413).abs() < 1e-3, "{clean}");
        assert!(dirty < 1.5, "{dirty}");
    }

    #[test]
    fn wrapping_into_half_open_ranges() {
        assert_eq!(wrap_deg(190.0), -170.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(540.0), 180.0);
        assert!((wrap_deg(-361.0) - -1.0).abs() < 1e-12);
        assert!((wrap_period(70.0, 120.0) - -50.0).abs() < 1e-12);
        assert_eq!(wrap_period(-60.0, 120.0), 60.0);
    }

    #[test]
    fn unwrap_recovers_a_steady_turn() {
        // 50° per step, reported modulo 360 in (−180, 180].
        let truth: Vec<f64> = (0..20).map(|i| 50.0 * i as f64).collect();
        let wrapped: Vec<f64> = truth.iter().map(|a| wrap_deg(*a)).collect();
        let unwrapped = unwrap_deg(&wrapped);
        for (u, t) in unwrapped.iter().zip(&truth) {
            assert!((u - t).abs() < 1e-9, "{u} vs {t}");
        }
    }

    #[test]
    fn poly_fit_recovers_a_quadratic_and_its_slope() {
        let xs: Vec<f64> = (0..30).map(|i| i as f64 * 0.1).collect();
        let ys: Vec<f64> = xs.iter().map(|x| 2.0 + 3.0 * x - 0.5 * x * x).collect();
        let weights = vec![1.0; xs.len()];
        let (fit, covariance) = poly_fit(&xs, &ys, &weights, 2).unwrap();
        assert!((fit.coefficients[0] - 2.0).abs() < 1e-9);
        assert!((fit.coefficients[1] - 3.0).abs() < 1e-9);
        assert!((fit.coefficients[2] + 0.5).abs() < 1e-9);
        assert!((fit.slope(1.0) - 2.0).abs() < 1e-9);
        assert!(fit.slope_error(1.0, &covariance) < 1e-6);
        assert!((fit.eval(2.0) - 6.0).abs() < 1e-9);
    }

    #[test]
    fn poly_fit_standard_error_matches_theory_for_a_line() {
        // Alternating ±1 residuals: σ² = n/(n−2); se(slope) = σ/√Σ(x−x̄)².
        let xs: Vec<f64> = (0..10).map(f64::from).collect();
        let ys: Vec<f64> = xs
            .iter()
            .enumerate()
            .map(|(i, x)| 1.0 + 2.0 * x + if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let (fit, _) = poly_fit(&xs, &ys, &[1.0; 10], 1).unwrap();
        let x_mean = 4.5;
        let sxx: f64 = xs.iter().map(|x| (x - x_mean).powi(2)).sum();
        let residual: f64 = xs
            .iter()
            .zip(&ys)
            .map(|(x, y)| (y - fit.eval(*x)).powi(2))
            .sum();
        let expected = (residual / 8.0 / sxx).sqrt();
        assert!((fit.standard_errors[1] - expected).abs() < 1e-9);
    }

    #[test]
    fn parabolic_peak_of_a_sampled_parabola() {
        // y = −(x − 0.3)² sampled at −1, 0, 1.
        let f = |x: f64| -(x - 0.3f64).powi(2);
        let offset = parabolic_peak_offset(f(-1.0), f(0.0), f(1.0));
        assert!((offset - 0.3).abs() < 1e-12);
    }
}

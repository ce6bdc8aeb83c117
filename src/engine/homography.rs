//! The rotation read from how tracked points move, with no centre and no ellipse.
//!
//! Points on a plane that turns about its normal move, in the picture, by a homography
//! H = M·R(θ)·M⁻¹, where M maps the object's plane into the image (perspective included)
//! and R(θ) is the turn. H is conjugate to a rotation, so its eigenvalues are (up to scale)
//! 1 and e^{±iθ}: the angle comes straight from the eigenvalues of the homography fitted to
//! the point pairs, whatever the view, the centre or the object's thickness (RANSAC keeps the
//! plane most points lie on). Where point tracking works — slow turns, less than a turn in
//! the window — this needs none of the geometry the polar method must get right.

use nalgebra::{DMatrix, Matrix3, Vector3};

use super::estimate::{PairRotation, RateModel, solve_angles, window_rate};
use super::track::Track;

/// Inlier distance for RANSAC, working pixels.
const INLIER_PX: f64 = 1.5;
/// Random 4-point samples RANSAC draws per frame pair at most.
const RANSAC_SAMPLES: usize = 120;
/// RANSAC stops once an all-inlier sample would have been drawn with this confidence.
const RANSAC_CONFIDENCE: f64 = 0.999;
/// Frame pairs measured per lag at most (spread evenly over the frames).
const PAIRS_PER_LAG: usize = 12;
/// Fewest inlying point pairs that make a frame pair count.
const MIN_INLIERS: usize = 12;
/// A track that never moves farther than this from its start is background, not object.
const STATIC_PX: f64 = 1.0;
/// Frame lags the pairs use: short ones keep points, long ones give precision.
const LAGS: [usize; 8] = [1, 2, 3, 5, 8, 12, 18, 27];

/// What the plane-motion method measured over a run of frames.
#[derive(Debug, Clone, PartialEq)]
pub struct PlaneRotation {
    /// Mean rate over the frames, degrees per second (signed like the picture's rotation).
    pub rate_deg_s: f64,
    pub standard_error: f64,
    /// Frame pairs whose homography was measured.
    pub pairs: usize,
    /// Share of the frames reached by at least one measured pair.
    pub coverage: f64,
}

/// Rotation between two frames from point pairs: the homography's turn (degrees, signed like
/// the picture's rotation, in (−180, 180]) and how many pairs agreed with it.
pub fn pair_rotation(from: &[(f64, f64)], to: &[(f64, f64)]) -> Option<(f64, usize)> {
    let (h, inliers) = ransac_homography(from, to)?;
    let angle = turn_of(&h)?;
    // The sense of turning: the summed cross product of the inliers about their centroids.
    let kept: Vec<usize> = (0..from.len()).filter(|&i| inliers[i]).collect();
    let centroid = |points: &[(f64, f64)]| {
        let n = kept.len() as f64;
        let (sx, sy) = kept
            .iter()
            .fold((0.0, 0.0), |(x, y), &i| (x + points[i].0, y + points[i].1));
        (sx / n, sy / n)
    };
    let (ca, cb) = (centroid(from), centroid(to));
    let cross: f64 = kept
        .iter()
        .map(|&i| {
            let (ax, ay) = (from[i].0 - ca.0, from[i].1 - ca.1);
            let (bx, by) = (to[i].0 - cb.0, to[i].1 - cb.1);
            ax * by - ay * bx
        })
        .sum();
    Some((angle.copysign(cross), kept.len()))
}

/// The turn (degrees in [0, 180]) of a homography conjugate to a rotation; `None` when its
/// eigenvalues say it is not one (shear, scaling, a poor fit).
pub fn turn_of(h: &Matrix3<f64>) -> Option<f64> {
    let eigenvalues = h.complex_eigenvalues();
    // The real eigenvalue belongs to the plane's normal direction; the other two are
    // λ·e^{±iθ}. For tiny turns all three are nearly real: take the one farthest from the
    // other two as the axis's.
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eigenvalues[a].im.abs().total_cmp(&eigenvalues[b].im.abs()));
    let real = eigenvalues[order[0]];
    let pair = eigenvalues[order[2]];
    if real.re.abs() < 1e-12 {
        return None;
    }
    let ratio = pair / real.re;
    // A rotation keeps lengths on its plane: the pair's modulus matches the real one.
    if (ratio.norm() - 1.0).abs() > 0.05 {
        return None;
    }
    let mut angle = ratio.im.atan2(ratio.re).abs().to_degrees();
    if eigenvalues[order[1]].im.abs() < 1e-12 && eigenvalues[order[2]].im.abs() < 1e-12 {
        // Three real eigenvalues: no measurable turn.
        angle = 0.0;
    }
    Some(angle)
}

/// Homography mapping `from` onto `to` by the normalised direct linear transform.
pub fn fit_homography(from: &[(f64, f64)], to: &[(f64, f64)]) -> Option<Matrix3<f64>> {
    if from.len() < 4 || from.len() != to.len() {
        return None;
    }
    let ta = normalisation(from)?;
    let tb = normalisation(to)?;
    let mut a = DMatrix::<f64>::zeros(2 * from.len().max(5), 9);
    for (k, (p, q)) in from.iter().zip(to).enumerate() {
        let p = ta * Vector3::new(p.0, p.1, 1.0);
        let q = tb * Vector3::new(q.0, q.1, 1.0);
        let (x, y, u, v) = (p.x / p.z, p.y / p.z, q.x / q.z, q.y / q.z);
        let rows = [
            [-x, -y, -1.0, 0.0, 0.0, 0.0, u * x, u * y, u],
            [0.0, 0.0, 0.0, -x, -y, -1.0, v * x, v * y, v],
        ];
        for (r, row) in rows.iter().enumerate() {
            for (c, value) in row.iter().enumerate() {
                a[(2 * k + r, c)] = *value;
            }
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (smallest, _) = svd
        .singular_values
        .iter()
        .enumerate()
        .min_by(|x, y| x.1.total_cmp(y.1))?;
    let h = v_t.row(smallest);
    let normalised = Matrix3::new(h[0], h[1], h[2], h[3], h[4], h[5], h[6], h[7], h[8]);
    let h = tb.try_inverse()? * normalised * ta;
    (h[(2, 2)].abs() > 1e-12).then(|| h / h[(2, 2)])
}

/// Hartley's normalisation: centroid to the origin, mean distance √2.
fn normalisation(points: &[(f64, f64)]) -> Option<Matrix3<f64>> {
    let n = points.len() as f64;
    let (cx, cy) = points
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p.0 / n, y + p.1 / n));
    let spread = points
        .iter()
        .map(|p| (p.0 - cx).hypot(p.1 - cy))
        .sum::<f64>()
        / n;
    if spread < 1e-9 {
        return None;
    }
    let s = std::f64::consts::SQRT_2 / spread;
    Some(Matrix3::new(
        s,
        0.0,
        -s * cx,
        0.0,
        s,
        -s * cy,
        0.0,
        0.0,
        1.0,
    ))
}

fn transfer(h: &Matrix3<f64>, p: (f64, f64)) -> Option<(f64, f64)> {
    let q = h * Vector3::new(p.0, p.1, 1.0);
    (q.z.abs() > 1e-12).then(|| (q.x / q.z, q.y / q.z))
}

/// RANSAC over 4-point samples (a fixed pseudo-random sequence, so a clip always gives the
/// same answer), refitted on the inliers of the best sample.
fn ransac_homography(from: &[(f64, f64)], to: &[(f64, f64)]) -> Option<(Matrix3<f64>, Vec<bool>)> {
    let n = from.len();
    if n < MIN_INLIERS {
        return None;
    }
    let inliers_of = |h: &Matrix3<f64>| -> Vec<bool> {
        from.iter()
            .zip(to)
            .map(|(&p, &q)| {
                transfer(h, p).is_some_and(|m| (m.0 - q.0).hypot(m.1 - q.1) <= INLIER_PX)
            })
            .collect()
    };
    let mut state: u64 = 0x9E37_79B9_7F4A_7C15 ^ n as u64;
    let mut next = move || {
        // xorshift64*
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 33) as usize
    };
    let mut best: Option<(usize, Vec<bool>)> = None;
    let mut needed = RANSAC_SAMPLES;
    let mut drawn = 0;
    while drawn < needed {
        drawn += 1;
        let mut sample = [0usize; 4];
        for k in 0..4 {
            sample[k] = loop {
                let candidate = next() % n;
                if !sample[..k].contains(&candidate) {
                    break candidate;
                }
            };
        }
        let a: Vec<(f64, f64)> = sample.iter().map(|&i| from[i]).collect();
        let b: Vec<(f64, f64)> = sample.iter().map(|&i| to[i]).collect();
        let Some(h) = fit_homography(&a, &b) else {
            continue;
        };
        let inliers = inliers_of(&h);
        let count = inliers.iter().filter(|i| **i).count();
        if best.as_ref().is_none_or(|(c, _)| count > *c) {
            // Samples needed for an all-inlier draw at this inlier share.
            let all_inliers = (count as f64 / n as f64).powi(4);
            if all_inliers > 0.0 {
                let samples = ((1.0 - RANSAC_CONFIDENCE).ln() / (1.0 - all_inliers).ln()).ceil();
                if samples.is_finite() {
                    needed = needed.min(samples.max(1.0) as usize);
                }
            }
            best = Some((count, inliers));
        }
    }
    let (count, inliers) = best?;
    if count < MIN_INLIERS {
        return None;
    }
    let pick = |points: &[(f64, f64)], mask: &[bool]| -> Vec<(f64, f64)> {
        points
            .iter()
            .zip(mask)
            .filter_map(|(p, keep)| keep.then_some(*p))
            .collect()
    };
    let h = fit_homography(&pick(from, &inliers), &pick(to, &inliers))?;
    let refined = inliers_of(&h);
    (refined.iter().filter(|i| **i).count() >= MIN_INLIERS).then_some((h, refined))
}

/// The frame pairs `lag` apart that are measured: at most [`PAIRS_PER_LAG`], spread evenly.
fn lag_pairs(frames: usize, lag: usize) -> impl Iterator<Item = (usize, usize)> {
    let stride = (frames - lag).div_ceil(PAIRS_PER_LAG);
    (0..frames - lag)
        .step_by(stride)
        .map(move |from| (from, from + lag))
}

/// The mean rate over `tracks` (each with one entry per frame at `times`): rotations of frame
/// pairs at several lags, unwrapped against a running prediction, solved into per-frame
/// angles and fitted against the timestamps. `None` when too few pairs could be measured.
pub fn plane_rotation(tracks: &[Track], times: &[f64]) -> Option<PlaneRotation> {
    let frames = times.len();
    if frames < 4 {
        return None;
    }
    // Background seen through or around the object does not move: leave it out.
    let moving: Vec<&Track> = tracks
        .iter()
        .filter(|t| {
            let start = t.positions.first().copied().flatten();
            start.is_some_and(|s| {
                t.positions
                    .iter()
                    .flatten()
                    .any(|p| (p.0 - s.0).hypot(p.1 - s.1) > STATIC_PX)
            })
        })
        .collect();
    let measure = |from: usize, to: usize| -> Option<(f64, usize)> {
        let (a, b): (Vec<_>, Vec<_>) = moving
            .iter()
            .filter_map(|t| Some((t.positions[from]?, t.positions[to]?)))
            .unzip();
        pair_rotation(&a, &b)
    };
    // Every pair is measured up front, in parallel: each RANSAC is independent of the others
    // and of the rate they are unwrapped against below, and it is the stage's whole cost.
    let consecutive: Vec<(usize, usize)> = (0..frames - 1).map(|i| (i, i + 1)).collect();
    let longer: Vec<(usize, usize)> = LAGS
        .iter()
        .copied()
        .filter(|&lag| lag > 1 && lag < frames)
        .flat_map(|lag| lag_pairs(frames, lag))
        .collect();
    let measured = |pairs: &[(usize, usize)]| {
        super::parallel::map(pairs, |&(from, to)| ((from, to), measure(from, to)))
    };
    let consecutive: Vec<Option<(f64, usize)>> =
        measured(&consecutive).into_iter().map(|(_, m)| m).collect();
    let longer: std::collections::HashMap<(usize, usize), Option<(f64, usize)>> =
        measured(&longer).into_iter().collect();
    // A first rate from consecutive frames, then ever longer lags unwrapped against it.
    let step_rates: Vec<f64> = consecutive
        .iter()
        .enumerate()
        .filter_map(|(i, step)| step.map(|(angle, _)| angle / (times[i + 1] - times[i])))
        .collect();
    if step_rates.len() * 2 < frames - 1 {
        return None;
    }
    let mut rate = super::stats::median(&step_rates)?;
    let mut pairs = Vec::new();
    for lag in LAGS.iter().copied().filter(|&lag| lag < frames) {
        let mut lag_rates = Vec::new();
        for (from, to) in lag_pairs(frames, lag) {
            let measured = if lag == 1 {
                consecutive[from]
            } else {
                longer[&(from, to)]
            };
            let Some((angle, inliers)) = measured else {
                continue;
            };
            let predicted = rate * (times[to] - times[from]);
            // The eigenvalues give the turn modulo a full turn and up to sign.
            let degrees = [angle, -angle]
                .into_iter()
                .map(|a| a + 360.0 * ((predicted - a) / 360.0).round())
                .min_by(|x, y| (x - predicted).abs().total_cmp(&(y - predicted).abs()))
                .expect("two candidates");
            lag_rates.push(degrees / (times[to] - times[from]));
            pairs.push(PairRotation {
                from,
                to,
                degrees,
                score: (inliers as f64 / 50.0).min(1.0),
            });
        }
        if let Some(updated) = super::stats::median(&lag_rates) {
            rate = updated;
        }
    }
    let mut reached = vec![false; frames];
    for p in &pairs {
        reached[p.from] = true;
        reached[p.to] = true;
    }
    let coverage = reached.iter().filter(|r| **r).count() as f64 / frames as f64;
    if coverage < 0.6 {
        return None;
    }
    let model = RateModel {
        t_ref: times[0],
        omega: rate,
        alpha: 0.0,
        omega_error: rate.abs() * 0.05,
    };
    let angles = solve_angles(&pairs, times, 0..frames, &model);
    let (rate_deg_s, standard_error) = window_rate(times, &angles)?;
    Some(PlaneRotation {
        rate_deg_s,
        standard_error,
        pairs: pairs.len(),
        coverage,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A perspective view of a plane: plane pixels → image pixels.
    fn view() -> Matrix3<f64> {
        Matrix3::new(0.9, 0.25, 180.0, -0.1, 0.6, 140.0, 0.0006, 0.0011, 1.0)
    }

    fn rotation(deg: f64) -> Matrix3<f64> {
        let (s, c) = deg.to_radians().sin_cos();
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    fn project(m: &Matrix3<f64>, p: (f64, f64)) -> (f64, f64) {
        transfer(m, p).unwrap()
    }

    /// Points on a ring pattern in the object's plane (about its axis).
    fn plane_points() -> Vec<(f64, f64)> {
        (0..60)
            .map(|i| {
                let r = 20.0 + 1.3 * i as f64;
                let a = i as f64 * 2.4;
                (r * a.cos(), r * a.sin())
            })
            .collect()
    }

    #[test]
    fn a_conjugated_rotation_gives_its_angle() {
        let m = view();
        for deg in [0.5, 7.0, 33.0, 120.0, 179.0] {
            let h = m * rotation(deg) * m.try_inverse().unwrap();
            let turn = turn_of(&(h * 3.7)).unwrap();
            assert!((turn - deg).abs() < 1e-6, "{deg}: {turn}");
        }
    }

    #[test]
    fn a_shear_is_not_a_rotation() {
        let h = Matrix3::new(1.0, 0.4, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        assert_eq!(
            turn_of(&(Matrix3::new(1.3, 0.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0, 1.0))),
            None
        );
        // A pure shear has three equal real eigenvalues: no turn at all.
        assert_eq!(turn_of(&h), Some(0.0));
    }

    #[test]
    fn fits_a_known_homography() {
        let truth = view();
        let from = plane_points();
        let to: Vec<_> = from.iter().map(|&p| project(&truth, p)).collect();
        let h = fit_homography(&from, &to).unwrap();
        for (p, q) in from.iter().zip(&to) {
            let m = project(&h, *p);
            assert!((m.0 - q.0).abs() < 1e-6 && (m.1 - q.1).abs() < 1e-6);
        }
    }

    #[test]
    fn pair_rotation_ignores_outliers_and_keeps_the_sense() {
        let m = view();
        let plane = plane_points();
        let from: Vec<_> = plane.iter().map(|&p| project(&m, p)).collect();
        for deg in [12.0, -25.0] {
            let turned = m * rotation(deg);
            let mut to: Vec<_> = plane.iter().map(|&p| project(&turned, p)).collect();
            // A fifth of the points are mistracked.
            for (k, q) in to.iter_mut().enumerate().filter(|(k, _)| k % 5 == 0) {
                q.0 += 9.0 + k as f64;
                q.1 -= 7.0;
            }
            let (angle, inliers) = pair_rotation(&from, &to).unwrap();
            // Image y points down, so a turn that is counter-clockwise in the plane's
            // coordinates shows with the sign of the image's cross product.
            let expected = deg * (m.determinant().signum());
            assert!((angle - expected).abs() < 1e-6, "{deg}: {angle}");
            assert_eq!(inliers, 48);
        }
    }

    #[test]
    fn rate_of_tracks_on_a_tilted_plane_with_static_background() {
        let m = view();
        // 150°/s (25 RPM), frames at an uneven 30 fps.
        let times: Vec<f64> = (0..31)
            .map(|i| i as f64 / 30.0 + if i % 7 == 3 { 0.004 } else { 0.0 })
            .collect();
        let mut tracks: Vec<Track> = plane_points()
            .into_iter()
            .map(|p| Track {
                positions: times
                    .iter()
                    .map(|t| Some(project(&(m * rotation(150.0 * t)), p)))
                    .collect(),
            })
            .collect();
        // Background points that never move, and one track lost halfway.
        for k in 0..30 {
            let spot = (10.0 + 3.0 * k as f64, 12.0);
            tracks.push(Track {
                positions: vec![Some(spot); times.len()],
            });
        }
        tracks[3].positions[15..].iter_mut().for_each(|p| *p = None);
        let measured = plane_rotation(&tracks, &times).unwrap();
        assert!(
            (measured.rate_deg_s.abs() - 150.0).abs() < 1e-6,
            "{measured:?}"
        );
        assert!(measured.coverage > 0.99);
    }

    #[test]
    fn too_few_points_give_no_rate() {
        let times: Vec<f64> = (0..10).map(|i| i as f64 / 30.0).collect();
        let tracks: Vec<Track> = (0..5)
            .map(|k| Track {
                positions: times
                    .iter()
                    .map(|t| Some((k as f64 * 10.0 + 100.0 * t, 3.0)))
                    .collect(),
            })
            .collect();
        assert_eq!(plane_rotation(&tracks, &times), None);
    }
}

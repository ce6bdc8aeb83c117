//! Speeds that give the same pictures: sampled once per frame, an object that looks the same
//! after `fold` degrees cannot be told from one turning a whole number of folds more (or, in
//! the other direction, fewer) per frame.

use super::stats::wrap_period;

/// Every signed speed (deg/s) that gives the same frames as `rate_deg_s`, slowest first:
/// `base + n·fold/Δt` for all whole n with |speed| ≤ `max_rpm`, where `base` is the apparent
/// speed (the step within ±fold/2). Ties in magnitude keep the positive first.
pub fn ladder(rate_deg_s: f64, frame_interval_s: f64, fold_deg: f64, max_rpm: f64) -> Vec<f64> {
    let base = apparent_step(rate_deg_s, frame_interval_s, fold_deg) / frame_interval_s;
    let spacing = fold_deg / frame_interval_s;
    let max_rate = max_rpm * 6.0;
    let reach = (max_rate / spacing).ceil() as i64 + 1;
    let mut rungs: Vec<f64> = (-reach..=reach)
        .map(|n| base + n as f64 * spacing)
        .filter(|r| r.abs() <= max_rate)
        .collect();
    rungs.sort_by(|a, b| a.abs().total_cmp(&b.abs()).then(b.total_cmp(a)));
    rungs
}

/// The step per frame as the frames show it: within ±fold/2 (degrees).
pub fn apparent_step(rate_deg_s: f64, frame_interval_s: f64, fold_deg: f64) -> f64 {
    wrap_period(rate_deg_s * frame_interval_s, fold_deg)
}

/// How `offsets_deg` sit on the turned copies of a k-fold object: how many of the k − 1
/// copies some offset stands at (within `tolerance_deg`), and whether every offset stands at
/// one (or at no turn). `None` when the fold is too fine to tell within the tolerance.
fn copies_seen(offsets_deg: &[f64], k: u32, tolerance_deg: f64) -> Option<(usize, bool)> {
    let fold = 360.0 / k as f64;
    if fold <= 2.0 * tolerance_deg {
        return None;
    }
    let mut seen = vec![false; k as usize];
    let mut all_fit = true;
    for d in offsets_deg {
        match copy_position(*d, k, tolerance_deg) {
            Some(position) => seen[position as usize] = true,
            None => all_fit = false,
        }
    }
    Some((seen.iter().skip(1).filter(|s| **s).count(), all_fit))
}

/// Which of a k-fold object's turned copies (0 for none, 1..k in folds) an offset per frame
/// stands at, within `tolerance_deg`; `None` when it stands at none.
pub fn copy_position(offset_deg: f64, k: u32, tolerance_deg: f64) -> Option<u32> {
    let fold = 360.0 / k as f64;
    (wrap_period(offset_deg, fold).abs() <= tolerance_deg)
        .then(|| ((offset_deg / fold).round() as i64).rem_euclid(i64::from(k)) as u32)
}

/// The symmetry order that explains look-alike steps: `offsets_deg` are the per-frame steps
/// of equally good speed hypotheses relative to the best one. Returns the largest k (2..=12)
/// for which every offset is a whole number of 360/k folds within `tolerance_deg` and at
/// least half of the k − 1 look-alike positions were seen (one stray rival near some fold of
/// a large k is no evidence of k blades).
pub fn symmetry_from_offsets(offsets_deg: &[f64], tolerance_deg: f64) -> Option<u32> {
    (2..=12).rev().find(|&k| {
        copies_seen(offsets_deg, k, tolerance_deg).is_some_and(|(copies, all_fit)| {
            all_fit && copies > 0 && 2 * copies >= (k - 1) as usize
        })
    })
}

/// The symmetry order that a full set of look-alikes proves: the largest k (3..=12) for
/// which some of `offsets_deg` stand at every one of the k − 1 turned copies (within
/// `tolerance_deg`), whatever the other offsets are. Copies at every position cannot be
/// chance, even when a misjudged outline lets them correlate unequally.
pub fn symmetry_from_all_copies(offsets_deg: &[f64], tolerance_deg: f64) -> Option<u32> {
    (3..=12).rev().find(|&k| {
        copies_seen(offsets_deg, k, tolerance_deg)
            .is_some_and(|(copies, _)| copies == (k - 1) as usize)
    })
}

/// The order of the symmetry that turned copies at `positions` (in folds of a k-fold
/// picture) prove together: each copy's turn is a symmetry, and so is any sum of them, so
/// they generate the turns by multiples of their greatest common divisor with k.
pub fn generated_order(k: u32, positions: impl IntoIterator<Item = u32>) -> u32 {
    k / positions.into_iter().fold(k, gcd)
}

/// The least common multiple: the order of the symmetry that two symmetries of orders `a`
/// and `b` make together.
pub fn lcm(a: u32, b: u32) -> u32 {
    a / gcd(a, b) * b
}

fn gcd(a: u32, b: u32) -> u32 {
    if b == 0 { a } else { gcd(b, a % b) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ladder_of_a_three_fold_object() {
        // 30°/frame at 30 fps = 150 RPM; with 120° symmetry the same pictures come from
        // 30 − 120 = −90°/frame (450 RPM the other way), 150°/frame (750 RPM), −210°, …
        let rpm: Vec<f64> = ladder(900.0, 1.0 / 30.0, 120.0, 1000.0)
            .iter()
            .map(|r| r / 6.0)
            .collect();
        let expected = [150.0, -450.0, 750.0];
        assert_eq!(rpm.len(), 3, "{rpm:?}");
        for (r, e) in rpm.iter().zip(expected) {
            assert!((r - e).abs() < 1e-9, "{rpm:?}");
        }
    }

    #[test]
    fn ladder_starts_from_the_apparent_step() {
        // 216°/frame (0.6 turn) looks like −144°/frame: both are on the ladder, slowest first.
        let rungs = ladder(216.0 * 30.0, 1.0 / 30.0, 360.0, 3000.0);
        assert!((rungs[0] - -144.0 * 30.0).abs() < 1e-9, "{rungs:?}");
        assert!((rungs[1] - 216.0 * 30.0).abs() < 1e-9, "{rungs:?}");
        // 1240 RPM of a 3-blade fan at 60 fps: 124°/frame looks like 4°/frame.
        let fan = ladder(1240.0 * 6.0, 1.0 / 60.0, 120.0, 3000.0);
        let rpm: Vec<f64> = fan.iter().map(|r| r / 6.0).collect();
        assert!((rpm[0] - 40.0).abs() < 1e-9, "{rpm:?}");
        assert!(rpm.iter().any(|r| (r - 1240.0).abs() < 1e-9), "{rpm:?}");
        assert!(rpm.iter().any(|r| (r + 1160.0).abs() < 1e-9), "{rpm:?}");
        assert!(rpm.iter().all(|r| r.abs() <= 3000.0));
    }

    #[test]
    fn copies_generate_the_symmetry_of_their_common_step() {
        // A 6-fold picture whose half-turn copy alone is alike: 2-fold.
        assert_eq!(generated_order(6, [3]), 2);
        // Copies a third of a turn apart, and the two of them: 3-fold.
        assert_eq!(generated_order(6, [2]), 3);
        assert_eq!(generated_order(6, [2, 4]), 3);
        // One copy a sixth apart, or two whose steps add up to one: the whole 6-fold.
        assert_eq!(generated_order(6, [1]), 6);
        assert_eq!(generated_order(6, [2, 3]), 6);
        // No copy alike: none is left.
        assert_eq!(generated_order(6, []), 1);
        assert_eq!(generated_order(5, [2]), 5);
        assert_eq!(lcm(2, 3), 6);
        assert_eq!(lcm(2, 4), 4);
        assert_eq!(lcm(1, 1), 1);
    }

    #[test]
    fn symmetry_read_from_look_alike_steps() {
        // A 4-blade fan: hypotheses a quarter, half and three quarters of a turn apart.
        assert_eq!(symmetry_from_offsets(&[90.5, 180.0, -89.6], 3.0), Some(4));
        // Only a half-turn look-alike: two-fold.
        assert_eq!(symmetry_from_offsets(&[179.0], 3.0), Some(2));
        // An unrelated rival says nothing about symmetry.
        assert_eq!(symmetry_from_offsets(&[37.0], 3.0), None);
        assert_eq!(symmetry_from_offsets(&[], 3.0), None);
    }

    #[test]
    fn symmetry_proved_by_every_copy() {
        // Five-fold: copies at 72°, 144°, 216° and 288°, with one unrelated rival.
        let offsets = [216.0, 72.4, 287.6, 144.6, 33.0];
        assert_eq!(symmetry_from_all_copies(&offsets, 3.0), Some(5));
        // One copy missing proves nothing.
        assert_eq!(symmetry_from_all_copies(&offsets[1..], 3.0), None);
        assert_eq!(symmetry_from_all_copies(&[180.0], 3.0), None);
    }
}

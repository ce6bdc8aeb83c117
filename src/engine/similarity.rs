//! The geometry-free cross-check: how soon does the whole picture of the object repeat?
//! A spinning object looks the same again after a turn (or a 1/k turn when k-fold
//! symmetric), whatever the view, the centre or the tracker say.

use super::image::Frame;
use super::stats::parabolic_peak_offset;

/// Mean absolute difference between frames `lag` apart, inside `region`, averaged over the clip.
fn dissimilarity(frames: &[Frame], pixels: &[usize], lag: usize) -> f64 {
    let pairs = frames.len() - lag;
    // An even subsample of the pairs measures the mean as well and keeps the whole curve
    // linear in the clip's length.
    let stride = pairs.div_ceil(MAX_PAIRS_PER_LAG);
    let (mut total, mut used) = (0.0f64, 0usize);
    for s in (0..pairs).step_by(stride) {
        let (a, b) = (&frames[s], &frames[s + lag]);
        let mut sum = 0.0f32;
        for &i in pixels {
            sum += (a.gray.data[i] - b.gray.data[i]).abs()
                + (a.chroma[0].data[i] - b.chroma[0].data[i]).abs()
                + (a.chroma[1].data[i] - b.chroma[1].data[i]).abs();
        }
        total += (sum / pixels.len() as f32) as f64;
        used += 1;
    }
    total / used as f64
}

/// Frame pairs compared per lag at most.
const MAX_PAIRS_PER_LAG: usize = 24;

/// The repeat period in frames (sub-frame), if the picture clearly repeats within the clip.
///
/// `region(x, y)` selects the object's pixels. Returns the first lag whose dissimilarity is a
/// local minimum well below the typical dissimilarity, refined by a parabola.
pub fn repeat_period_frames(frames: &[Frame], region: impl Fn(f64, f64) -> bool) -> Option<f64> {
    if frames.len() < 6 {
        return None;
    }
    let (w, h) = (frames[0].width(), frames[0].height());
    // Every third pixel in each direction is plenty for a mean difference.
    let pixels: Vec<usize> = (0..h)
        .step_by(3)
        .flat_map(|y| (0..w).step_by(3).map(move |x| (x, y)))
        .filter(|&(x, y)| region(x as f64, y as f64))
        .map(|(x, y)| y * w + x)
        .collect();
    if pixels.len() < 50 {
        return None;
    }
    let max_lag = frames.len() - 3;
    let curve: Vec<f64> = (0..=max_lag)
        .map(|lag| {
            if lag == 0 {
                0.0
            } else {
                dissimilarity(frames, &pixels, lag)
            }
        })
        .collect();
    let typical = super::stats::median(&curve[1..])?;
    let floor = curve[1]; // frames one step apart differ at least by noise
    for lag in 2..max_lag {
        let v = curve[lag];
        let is_minimum = v < curve[lag - 1] && v <= curve[lag + 1];
        // Well below typical, and back near the lag-1 level: the picture came back.
        if is_minimum && v < 0.6 * typical && v < floor + 0.5 * (typical - floor) {
            let offset = parabolic_peak_offset(-curve[lag - 1], -v, -curve[lag + 1]);
            return Some(lag as f64 + offset);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::image::Plane;

    fn rotating_frame(angle: f64) -> Frame {
        let size = 64;
        let gray = Plane::from_fn(size, size, |x, y| {
            let (dx, dy) = (x as f64 - 32.0, y as f64 - 32.0);
            let phi = dy.atan2(dx) - angle;
            (128.0 + 60.0 * phi.cos() * (dx.hypot(dy) * 0.2).sin()) as f32
        });
        Frame {
            t_s: 0.0,
            chroma: [Plane::new(size, size), Plane::new(size, size)],
            gray,
        }
    }

    #[test]
    fn finds_the_period_of_a_steady_turn() {
        // 30° per frame: the picture repeats every 12 frames.
        let frames: Vec<Frame> = (0..40)
            .map(|i| rotating_frame((30.0 * i as f64).to_radians()))
            .collect();
        let period =
            repeat_period_frames(&frames, |x, y| (x - 32.0).hypot(y - 32.0) < 28.0).unwrap();
        assert!((period - 12.0).abs() < 0.2, "{period}");
    }

    #[test]
    fn no_period_when_the_clip_is_shorter_than_a_turn() {
        let frames: Vec<Frame> = (0..20)
            .map(|i| rotating_frame((5.0 * i as f64).to_radians()))
            .collect();
        assert!(repeat_period_frames(&frames, |x, y| (x - 32.0).hypot(y - 32.0) < 28.0).is_none());
    }
}

//! The geometry-free cross-check: how soon does the whole picture of the object repeat?
//! A spinning object looks the same again after a turn (or a 1/k turn when k-fold
//! symmetric), whatever the view, the centre or the tracker say.

use std::ops::Range;

use super::image::Frame;
use super::stats::parabolic_peak_offset;

/// Frames a lag's dissimilarity is averaged over, at most.
const MAX_STARTS: usize = 16;
/// Fewest start frames a lag needs for its dissimilarity to count.
const MIN_STARTS: usize = 4;

/// How soon the picture repeats.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RepeatPeriod {
    /// Repeat lag in frames (sub-frame).
    pub frames: f64,
    /// The same in seconds, from the frames' own timestamps.
    pub seconds: f64,
    /// Mean time of the spans it was measured over (between each start and its partner).
    pub centre_s: f64,
    /// How close the picture comes to itself: 1 − dissimilarity at the repeat / typical.
    pub depth: f64,
}

/// Mean absolute difference (luma and colour) between each start frame and the frame `lag`
/// later, inside the region; `None` when too few starts have a partner that late.
fn dissimilarity(frames: &[Frame], pixels: &[usize], starts: &[usize], lag: usize) -> Option<f64> {
    let used: Vec<usize> = starts
        .iter()
        .copied()
        .filter(|s| s + lag < frames.len())
        .collect();
    if used.len() < MIN_STARTS.min(starts.len()) {
        return None;
    }
    let total: f64 = used
        .iter()
        .map(|&s| {
            let (a, b) = (&frames[s], &frames[s + lag]);
            let mut sum = 0.0f32;
            let (a_blue, b_blue) = (a.chroma(0), b.chroma(0));
            let (a_red, b_red) = (a.chroma(1), b.chroma(1));
            for &i in pixels {
                sum += (a.gray.data[i] - b.gray.data[i]).abs()
                    + (a_blue.at(i) - b_blue.at(i)).abs()
                    + (a_red.at(i) - b_red.at(i)).abs();
            }
            (sum / pixels.len() as f32) as f64
        })
        .sum();
    Some(total / used.len() as f64)
}

/// The repeat period of the frames starting in `starts` (their partners may lie beyond), if
/// the picture clearly repeats within the clip.
///
/// `region(x, y)` selects the object's pixels. The period is the first lag whose
/// dissimilarity is a local minimum well below the typical one, refined by a parabola and
/// timed by the frames' timestamps.
pub fn repeat_period(
    frames: &[Frame],
    starts: Range<usize>,
    region: impl Fn(f64, f64) -> bool,
) -> Option<RepeatPeriod> {
    if frames.len() < 6 || starts.is_empty() {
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
    let stride = starts.len().div_ceil(MAX_STARTS).max(1);
    let starts: Vec<usize> = starts.step_by(stride).collect();
    // Lags are independent: spread them over the cores, and keep them in order up to the
    // first lag with too few partners.
    let lags: Vec<usize> = (1..frames.len()).collect();
    let curve: Vec<f64> = std::iter::once(0.0)
        .chain(
            super::parallel::map(&lags, |&lag| dissimilarity(frames, &pixels, &starts, lag))
                .into_iter()
                .map_while(|v| v),
        )
        .collect();
    if curve.len() < 5 {
        return None;
    }
    let max_lag = curve.len() - 2;
    let typical = super::stats::median(&curve[1..])?;
    let floor = curve[1]; // frames one step apart differ at least by noise
    for lag in 2..=max_lag {
        let v = curve[lag];
        let is_minimum = v < curve[lag - 1] && v <= curve[lag + 1];
        // Well below typical, and back near the lag-1 level: the picture came back.
        if is_minimum && v < 0.6 * typical && v < floor + 0.5 * (typical - floor) {
            let offset = parabolic_peak_offset(-curve[lag - 1], -v, -curve[lag + 1]);
            let frames_lag = lag as f64 + offset;
            // Each start's own interval to its (sub-frame) partner, from the timestamps.
            let time_at = |index: f64| {
                let below = (index.floor() as usize).min(frames.len() - 1);
                let above = (below + 1).min(frames.len() - 1);
                let fraction = index - below as f64;
                frames[below].t_s + fraction * (frames[above].t_s - frames[below].t_s)
            };
            let spans: Vec<(f64, f64)> = starts
                .iter()
                .filter(|&&s| s + lag + 1 < frames.len())
                .map(|&s| (frames[s].t_s, time_at(s as f64 + frames_lag)))
                .collect();
            let seconds =
                super::stats::mean(&spans.iter().map(|(a, b)| b - a).collect::<Vec<_>>())?;
            let centre_s =
                super::stats::mean(&spans.iter().map(|(a, b)| 0.5 * (a + b)).collect::<Vec<_>>())?;
            return Some(RepeatPeriod {
                frames: frames_lag,
                seconds,
                centre_s,
                depth: 1.0 - v / typical.max(1e-9),
            });
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::image::{Colour, Plane};

    fn rotating_frame(angle: f64, t_s: f64) -> Frame {
        let size = 64;
        let gray = Plane::from_fn(size, size, |x, y| {
            let (dx, dy) = (x as f64 - 32.0, y as f64 - 32.0);
            let phi = dy.atan2(dx) - angle;
            (128.0 + 60.0 * phi.cos() * (dx.hypot(dy) * 0.2).sin()) as f32
        });
        Frame {
            t_s,
            colour: Colour::Opponent([Plane::new(size, size), Plane::new(size, size)]),
            gray,
        }
    }

    #[test]
    fn finds_the_period_of_a_steady_turn() {
        // 30° per frame: the picture repeats every 12 frames.
        let frames: Vec<Frame> = (0..40)
            .map(|i| rotating_frame((30.0 * i as f64).to_radians(), i as f64 / 30.0))
            .collect();
        let period =
            repeat_period(&frames, 0..20, |x, y| (x - 32.0).hypot(y - 32.0) < 28.0).unwrap();
        assert!((period.frames - 12.0).abs() < 0.2, "{period:?}");
        assert!((period.seconds - 0.4).abs() < 0.2 / 30.0, "{period:?}");
    }

    #[test]
    fn no_period_when_the_clip_is_shorter_than_a_turn() {
        let frames: Vec<Frame> = (0..20)
            .map(|i| rotating_frame((5.0 * i as f64).to_radians(), i as f64 / 30.0))
            .collect();
        assert!(repeat_period(&frames, 0..20, |x, y| (x - 32.0).hypot(y - 32.0) < 28.0).is_none());
    }
}

//! Whether the object carries colour a person would see, which can tell apart the arms of an
//! object whose grey picture is symmetric (a spinner's coloured markers).

use crate::engine::image::Frame;
use crate::engine::rectify::PlaneMap;

/// Chroma spread (grey levels, both channels together) above which the object is coloured:
/// compression leaves a grey object's colour planes within a level or two.
const MIN_CHROMA_SPREAD: f64 = 4.0;
/// Sample points per ring and rings across the polar ring.
const SAMPLES: usize = 256;
const RINGS: usize = 8;

/// The object's chroma spread across the ring the polar method reads, grey levels, in the
/// frame `frame`.
pub(super) fn chroma_spread(
    frame: &Frame,
    map: &PlaneMap,
    radius_px: f64,
    ring: (f64, f64),
) -> f64 {
    let mut sums = [(0.0f64, 0.0f64); 2];
    let mut count = 0usize;
    for r in 0..RINGS {
        let fraction = ring.0 + (ring.1 - ring.0) * (r as f64 + 0.5) / RINGS as f64;
        for j in 0..SAMPLES {
            let angle = std::f64::consts::TAU * j as f64 / SAMPLES as f64;
            let (x, y) = map.to_image(
                fraction * radius_px * angle.cos(),
                fraction * radius_px * angle.sin(),
            );
            let values = [frame.chroma[0].sample(x, y), frame.chroma[1].sample(x, y)];
            let [Some(a), Some(b)] = values else { continue };
            for (sum, value) in sums.iter_mut().zip([a, b]) {
                sum.0 += value as f64;
                sum.1 += (value * value) as f64;
            }
            count += 1;
        }
    }
    if count < 16 {
        return 0.0;
    }
    let n = count as f64;
    sums.iter()
        .map(|(sum, sum_sq)| (sum_sq / n - (sum / n).powi(2)).max(0.0))
        .sum::<f64>()
        .sqrt()
}

/// Whether the spread is colour rather than compression noise.
pub(super) fn is_coloured(spread: f64) -> bool {
    spread > MIN_CHROMA_SPREAD
}

//! Whether the object carries colour a person would see, which can tell apart the arms of an
//! object whose grey picture is symmetric (a spinner's coloured markers, a marked blade).

use crate::engine::image::Frame;
use crate::engine::rectify::PlaneMap;
use crate::engine::stats::median;

/// Chroma spread (grey levels, both channels together) above which the object is coloured:
/// compression leaves a grey object's colour planes within a level or two, and the thin
/// spokes of a grey wheel, blended with the coloured scene behind them, within about six.
const MIN_CHROMA_SPREAD: f64 = 7.0;
/// Sample points per ring, rings across the polar ring, and frames looked at.
const SAMPLES: usize = 128;
const RINGS: usize = 6;
const FRAMES: usize = 9;
/// A sample this far (grey levels) from its place's median over the frames shows the moving
/// object, not what stands still behind an open rotor.
const MOVING_LUMA: f32 = 12.0;
/// Fewest moving samples to judge by; below that every sample counts.
const MIN_MOVING: usize = 64;

/// The chroma spread of what moves across the ring the polar method reads, grey levels. An
/// open rotor shows the static scene between its blades, and that scene's colour is not the
/// object's: samples that differ from their place's median luma over the frames are the
/// moving object's (a blade covers each place less than half the time).
pub(super) fn chroma_spread(
    frames: &[Frame],
    map: &PlaneMap,
    radius_px: f64,
    ring: (f64, f64),
) -> f64 {
    let places = ring_places(map, radius_px, ring);
    let step = (frames.len() / FRAMES).max(1);
    let sampled: Vec<&Frame> = frames.iter().step_by(step).take(FRAMES).collect();
    let mut moving = Vec::new();
    let mut all = Vec::new();
    for &(x, y) in &places {
        let samples: Vec<(f32, [f32; 2])> = sampled
            .iter()
            .filter_map(|f| {
                let luma = f.gray.sample(x, y)?;
                Some((luma, [f.chroma(0).sample(x, y)?, f.chroma(1).sample(x, y)?]))
            })
            .collect();
        let lumas: Vec<f64> = samples.iter().map(|(l, _)| *l as f64).collect();
        let Some(middle) = median(&lumas) else {
            continue;
        };
        for (luma, chroma) in samples {
            if (luma - middle as f32).abs() > MOVING_LUMA {
                moving.push(chroma);
            }
            all.push(chroma);
        }
    }
    let chosen = if moving.len() >= MIN_MOVING {
        &moving
    } else {
        &all
    };
    spread(chosen)
}

fn ring_places(map: &PlaneMap, radius_px: f64, ring: (f64, f64)) -> Vec<(f64, f64)> {
    let mut places = Vec::with_capacity(RINGS * SAMPLES);
    for r in 0..RINGS {
        let fraction = ring.0 + (ring.1 - ring.0) * (r as f64 + 0.5) / RINGS as f64;
        for j in 0..SAMPLES {
            let angle = std::f64::consts::TAU * j as f64 / SAMPLES as f64;
            places.push(map.to_image(
                fraction * radius_px * angle.cos(),
                fraction * radius_px * angle.sin(),
            ));
        }
    }
    places
}

/// √(var c₀ + var c₁) of the samples; 0 for too few.
fn spread(samples: &[[f32; 2]]) -> f64 {
    if samples.len() < 16 {
        return 0.0;
    }
    let n = samples.len() as f64;
    (0..2)
        .map(|c| {
            let mean = samples.iter().map(|s| s[c] as f64).sum::<f64>() / n;
            samples
                .iter()
                .map(|s| (s[c] as f64 - mean).powi(2))
                .sum::<f64>()
                / n
        })
        .sum::<f64>()
        .sqrt()
}

/// Whether the spread is colour rather than compression noise.
pub(super) fn is_coloured(spread: f64) -> bool {
    spread > MIN_CHROMA_SPREAD
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_of_two_colours() {
        // Half the samples at (+10, 0), half at (−10, 0): a spread of 10 levels.
        let samples: Vec<[f32; 2]> = (0..40)
            .map(|i| {
                if i % 2 == 0 {
                    [10.0, 0.0]
                } else {
                    [-10.0, 0.0]
                }
            })
            .collect();
        assert!((spread(&samples) - 10.0).abs() < 1e-9);
        assert_eq!(spread(&samples[..8]), 0.0);
        assert!(is_coloured(10.0) && !is_coloured(1.0));
    }
}

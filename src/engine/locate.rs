//! Finds the rotating object without tracking: the region a spinning object sweeps flickers
//! over time while the static background does not. Over a turn, the temporal spread of a
//! pixel depends only on its radius in the object's plane, so the swept region's second
//! moments give the object's ellipse (centre, axis ratio, orientation) at any speed.

use nalgebra::Matrix2;
use rayon::prelude::*;

use super::fit::{fit_ellipse, normalise_orientation};
use super::image::{Frame, Plane};
use super::radial_lines;
use super::rectify::Rectification;
use super::stats::quantile;
use super::types::EllipseParams;

/// Per-pixel temporal standard deviation of luma and colour (the root of the summed channel
/// variances) over an even sample of at most `max_samples` frames.
pub fn temporal_spread(frames: &[Frame], max_samples: usize) -> Plane {
    let (w, h) = (frames[0].width(), frames[0].height());
    let step = (frames.len() / max_samples.max(1)).max(1);
    let sampled: Vec<&Frame> = frames.iter().step_by(step).collect();
    let n = sampled.len() as f32;
    // Pixels are independent: bands of the picture go to the shared pool's threads.
    let band = (w * h).div_ceil(super::parallel::threads()).max(1);
    let mut data = vec![0.0f32; w * h];
    data.par_chunks_mut(band)
        .enumerate()
        .for_each(|(index, out)| {
            let range = index * band..index * band + out.len();
            let mut sums = [
                vec![0.0f32; out.len()],
                vec![0.0f32; out.len()],
                vec![0.0f32; out.len()],
            ];
            let mut sum_sq = vec![0.0f32; out.len()];
            let mut values = vec![0.0f32; out.len()];
            for frame in &sampled {
                for (channel, pixels) in frame.channels().into_iter().enumerate() {
                    pixels.values_into(range.start, &mut values);
                    for ((s, q), v) in sums[channel].iter_mut().zip(sum_sq.iter_mut()).zip(&values)
                    {
                        *s += v;
                        *q += v * v;
                    }
                }
            }
            for (i, value) in out.iter_mut().enumerate() {
                let mean_sq: f32 = sums.iter().map(|s| (s[i] / n).powi(2)).sum();
                *value = (sum_sq[i] / n - mean_sq).max(0.0).sqrt();
            }
        });
    Plane {
        width: w,
        height: h,
        data,
    }
}

/// Otsu's threshold of a set of values (maximises the between-class variance).
fn otsu_threshold(values: &[f32]) -> f32 {
    let max = values.iter().copied().fold(0.0f32, f32::max);
    if max <= 0.0 {
        return 0.0;
    }
    const BINS: usize = 256;
    let mut histogram = [0usize; BINS];
    for v in values {
        let bin = ((v / max) * (BINS - 1) as f32) as usize;
        histogram[bin.min(BINS - 1)] += 1;
    }
    let total = values.len() as f64;
    let sum_all: f64 = histogram
        .iter()
        .enumerate()
        .map(|(i, c)| i as f64 * *c as f64)
        .sum();
    let (mut weight_low, mut sum_low) = (0.0f64, 0.0f64);
    let (mut best, mut best_bin) = (0.0f64, 0usize);
    for (i, count) in histogram.iter().enumerate() {
        weight_low += *count as f64;
        if weight_low == 0.0 {
            continue;
        }
        let weight_high = total - weight_low;
        if weight_high == 0.0 {
            break;
        }
        sum_low += i as f64 * *count as f64;
        let mean_low = sum_low / weight_low;
        let mean_high = (sum_all - sum_low) / weight_high;
        let between = weight_low * weight_high * (mean_low - mean_high).powi(2);
        if between > best {
            best = between;
            best_bin = i;
        }
    }
    (best_bin as f32 + 0.5) / (BINS - 1) as f32 * max
}

/// Components this large against the largest belong to the object too.
const MAJOR_COMPONENT: f64 = 0.25;
/// Smaller components this large against the largest that lie within [`BRIDGE_PX`] (pixels
/// at the working size, in x and y) of the major ones are lobes of the object: a rotor over a
/// mottled scene flickers in lobes where its blades pass over dark patches, with gaps of a few
/// pixels where they pass over pale ones. Specks (a 12-spoke wheel's shows hundreds of about
/// 1 % each beside its spokes) stay out.
const LOBE_COMPONENT: f64 = 0.05;
const BRIDGE_PX: usize = 6;

/// The 4-connected components of a mask at least [`MAJOR_COMPONENT`] the size of the largest,
/// and the lobes beside them (see [`LOBE_COMPONENT`]), together, as pixel indices. An open
/// rotor filmed in step with its blades (a 3-blade fan turning 40° a frame shows its blades in
/// only three places) sweeps separate sectors around the axis, not one disc: together they
/// still have the disc's centre and moments, while specks of noise stay out. Over a mottled
/// scene the swept disc's Otsu mask falls apart into lobes: without them, a 3-blade fan's
/// largest lobe held three quarters of the disc, its next (23 % of the largest) was dropped,
/// and the outline came out 24 px off centre.
fn major_components(mask: &[bool], width: usize, height: usize) -> Vec<usize> {
    let components = components(mask, width, height);
    let largest = components.iter().map(Vec::len).max().unwrap_or(0) as f64;
    let (major, rest): (Vec<Vec<usize>>, Vec<Vec<usize>>) = components
        .into_iter()
        .partition(|c| c.len() as f64 >= MAJOR_COMPONENT * largest);
    let mut region: Vec<usize> = major.into_iter().flatten().collect();
    let mut near = vec![false; mask.len()];
    region.iter().for_each(|&i| near[i] = true);
    let near = dilated(&near, width, height, BRIDGE_PX);
    let lobes = rest
        .into_iter()
        .filter(|c| c.len() as f64 >= LOBE_COMPONENT * largest && c.iter().any(|&i| near[i]));
    region.extend(lobes.flatten());
    region
}

/// The 4-connected components of a mask, as pixel indices.
fn components(mask: &[bool], width: usize, height: usize) -> Vec<Vec<usize>> {
    let mut label = vec![false; mask.len()];
    let mut components: Vec<Vec<usize>> = Vec::new();
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if !mask[start] || label[start] {
            continue;
        }
        let mut component = Vec::new();
        label[start] = true;
        stack.push(start);
        while let Some(i) = stack.pop() {
            component.push(i);
            let (x, y) = (i % width, i / width);
            let neighbours = [
                (x > 0).then(|| i - 1),
                (x + 1 < width).then(|| i + 1),
                (y > 0).then(|| i - width),
                (y + 1 < height).then(|| i + width),
            ];
            for n in neighbours.into_iter().flatten() {
                if mask[n] && !label[n] {
                    label[n] = true;
                    stack.push(n);
                }
            }
        }
        components.push(component);
    }
    components
}

/// `mask` grown by `reach` pixels in x and y (a square), rows first, then columns.
fn dilated(mask: &[bool], width: usize, height: usize, reach: usize) -> Vec<bool> {
    let grow = |values: &[bool], stride: usize, len: usize, lines: usize, step: usize| {
        let mut out = vec![false; values.len()];
        for line in 0..lines {
            let at = |k: usize| line * step + k * stride;
            for k in (0..len).filter(|&k| values[at(k)]) {
                for j in k.saturating_sub(reach)..=(k + reach).min(len - 1) {
                    out[at(j)] = true;
                }
            }
        }
        out
    };
    let rows = grow(mask, 1, width, height, width);
    grow(&rows, width, height, width, 1)
}

/// What the swept region says about the object.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SweptRegion {
    pub ellipse: EllipseParams,
    /// For sectors (an open rotor seen in step with its blades), the ellipse through the
    /// point they meet at and their tips, a second outline for the frames to judge: against a
    /// textured background some sectors stand out less and only partly pass the threshold,
    /// which pulls the moments off the axis (a 3-blade fan at 45° came out 30 px off centre
    /// and 15° too oblique), while the meeting point and the tips stay.
    pub tips: Option<EllipseParams>,
    /// The region found again at a lower threshold with its holes filled, a further outline
    /// for the frames to judge (see [`filled_ellipse`]).
    pub filled: Option<EllipseParams>,
    /// The ellipse fitted to the region's rim, a further outline for the frames to judge (see
    /// [`rim_ellipse`]).
    pub rim: Option<EllipseParams>,
    /// Mean temporal spread inside the region over the mean outside (texture/motion contrast).
    pub contrast: f64,
}

/// Locates the swept region's ellipse.
pub fn swept_region(frames: &[Frame]) -> Option<SweptRegion> {
    if frames.len() < 3 {
        return None;
    }
    let spread = temporal_spread(frames, 48);
    let (w, h) = (spread.width, spread.height);
    let threshold = otsu_threshold(&spread.data);
    let mask: Vec<bool> = spread.data.iter().map(|v| *v > threshold).collect();
    let region = major_components(&mask, w, h);
    if region.len() < 64 {
        return None;
    }
    let (moments, trimmed) = trimmed_ellipse(region.clone(), w, |r| region_moments(r, w))?;
    let fill = trimmed.len() as f64 / (std::f64::consts::PI * moments.a * moments.b);
    let lines = (fill < SOLID_FILL)
        .then(|| thin_lines_ellipse(region, &trimmed, &moments, w, h))
        .flatten();
    tracing::debug!(fill, ?moments, lines = ?lines.as_ref().map(|l| l.0), "swept region");
    // Thin lines are measured by their common point and ends; sectors by their moments, with
    // the lines' ellipse offered beside them.
    let (tips, lines) = match lines {
        Some((ellipse, _)) if fill >= THIN_LINES_FILL => (Some(ellipse), None),
        lines => (None, lines),
    };
    let rim = (lines.is_none() && tips.is_none() && fill < PATCHY_FILL)
        .then(|| rim_ellipse(&trimmed, w, &moments))
        .flatten();
    tracing::debug!(?rim, "swept region's rim");
    let (ellipse, region) = lines.unwrap_or((moments, trimmed));
    let inside: f64 =
        region.iter().map(|&i| spread.data[i] as f64).sum::<f64>() / region.len() as f64;
    let outside_count = (w * h - region.len()).max(1);
    let outside = (spread.data.iter().map(|v| *v as f64).sum::<f64>()
        - inside * region.len() as f64)
        / outside_count as f64;
    Some(SweptRegion {
        ellipse,
        tips,
        filled: filled_ellipse(&spread, threshold)
            .filter(|f| filled_outline_is_judged(f, &ellipse)),
        rim,
        contrast: inside / outside.max(1e-6),
    })
}

/// Below this share of its ellipse's area covered, a solid swept region is patchy and its rim
/// is offered as a further outline: the moments then weigh each patch by how strongly it
/// flickered (bladed rotors over a mottled scene cover 0.4–0.84), while a region that covers
/// most of its ellipse has its moments for its shape, and its outermost pixels are the more
/// easily a hand's or a shadow's (the real spinner, card and pack clips cover 0.85–1.02).
const PATCHY_FILL: f64 = 0.8;
/// Angular bins of [`rim_ellipse`], about the moments' centre in their rectified plane.
const RIM_BINS: usize = 96;
/// A bin's outermost pixel is on the rim where it lies within this share of the bins'
/// median reach; nearer in, the rim there flickered too faintly to pass the threshold.
const RIM_SPREAD: f64 = 0.06;

/// The ellipse through a region's rim: the outermost pixel of each angular bin about the
/// moments' centre, half a pixel further out (its edge), fitted by least squares. The blade
/// tips of a fan sweep a circle whatever the scene behind them, while the region's moments
/// weigh every patch by how strongly it flickered: a 2-blade fan at 30° over a mottled scene
/// came out 2.9° off in orientation and 1 % too round by its moments, which bent the angle
/// it turned per frame by 1.4 %. `None` where too little of the rim is found.
fn rim_ellipse(region: &[usize], width: usize, moments: &EllipseParams) -> Option<EllipseParams> {
    let rect = Rectification::from_ellipse(moments);
    let mut outermost = [(0.0f64, (0.0f64, 0.0f64)); RIM_BINS];
    for &i in region {
        let (x, y) = ((i % width) as f64, (i / width) as f64);
        let (u, v) = rect.to_plane(x, y);
        let turn = v.atan2(u) / std::f64::consts::TAU + 0.5;
        let bin = ((turn * RIM_BINS as f64) as usize).min(RIM_BINS - 1);
        let reach = u.hypot(v);
        if reach > outermost[bin].0 {
            outermost[bin] = (reach, (x, y));
        }
    }
    let reaches: Vec<f64> = outermost.iter().map(|o| o.0).collect();
    let median = quantile(&reaches, 0.5)?;
    let rim: Vec<(f64, f64)> = outermost
        .iter()
        .filter(|(reach, _)| (reach / median - 1.0).abs() < RIM_SPREAD)
        .map(|&(_, (x, y))| {
            let (dx, dy) = (x - moments.cx, y - moments.cy);
            let out = 0.5 / dx.hypot(dy).max(1.0);
            (x + dx * out, y + dy * out)
        })
        .collect();
    if rim.len() * 2 < RIM_BINS {
        return None;
    }
    let fitted = fit_ellipse(&rim)?;
    let offset = (fitted.cx - moments.cx).hypot(fitted.cy - moments.cy);
    (offset < 0.1 * moments.b).then_some(fitted)
}

/// Whether the filled region's outline is offered beside the region's own: where it is no
/// larger (filled holes, a static hub or faint patches, shrink a region's moments towards the
/// disc's, while a lower threshold that lets in the scene around grows them: 8–75 % in area
/// on the real clips filmed by hand, 2.6 times on one), or where the region's own outline
/// is off its centre by more than [`PART_OFFSET`] of its minor semi-axis. The scene let in
/// around a found disc moves the centre little, since the disc anchors the moments (at most
/// 0.31 on the real clips); a region that is only the part of a disc where the blades pass
/// over dark patches of the scene sits well off it (a tilted fan: 1.04, its outline a
/// quarter of the disc's area).
fn filled_outline_is_judged(filled: &EllipseParams, own: &EllipseParams) -> bool {
    let offset = (filled.cx - own.cx).hypot(filled.cy - own.cy);
    filled.a * filled.b <= own.a * own.b || offset > PART_OFFSET * filled.b
}

/// See [`filled_outline_is_judged`].
const PART_OFFSET: f64 = 0.5;

/// Share of Otsu's threshold at which [`filled_ellipse`] finds the region again.
const LOW_THRESHOLD_SHARE: f32 = 1.0 / 3.0;

/// The swept region's ellipse at a third of the threshold, its holes filled. Otsu's threshold
/// splits the spread picture into two classes, but a rotor's own spread is broad: a pale blade
/// passing over a pale patch of background flickers far less than over a dark one, and the
/// threshold then falls inside the object. The region loses those patches, holes and bites of
/// its rim, and its moments move (a 3-blade fan over a mottled background came out 12 px off
/// centre at a radius of 182 px; at a third of the threshold, filled, within 1 px). A real
/// clip's shaking background or a hand passes the lower threshold too, so this is one more
/// outline for the frames to judge, not a replacement, and only where
/// [`filled_outline_is_judged`].
fn filled_ellipse(spread: &Plane, threshold: f32) -> Option<EllipseParams> {
    let (w, h) = (spread.width, spread.height);
    let low = threshold * LOW_THRESHOLD_SHARE;
    let mask: Vec<bool> = spread.data.iter().map(|v| *v > low).collect();
    let region = fill_spans(&major_components(&mask, w, h), w, h);
    if region.len() < 64 {
        return None;
    }
    trimmed_ellipse(region, w, |r| region_moments(r, w)).map(|(ellipse, _)| ellipse)
}

/// The pixels that lie between a region's first and last pixel both in their row and in their
/// column: a convex region with its holes filled (a notch in its edge stays where its row or
/// its column ends there).
fn fill_spans(region: &[usize], width: usize, height: usize) -> Vec<usize> {
    let mut rows = vec![(usize::MAX, 0); height];
    let mut columns = vec![(usize::MAX, 0); width];
    for &i in region {
        let (x, y) = (i % width, i / width);
        rows[y] = (rows[y].0.min(x), rows[y].1.max(x));
        columns[x] = (columns[x].0.min(y), columns[x].1.max(y));
    }
    (0..width * height)
        .filter(|&i| {
            let (x, y) = (i % width, i / width);
            let within = |(first, last): (usize, usize), at: usize| first <= at && at <= last;
            within(rows[y], x) && within(columns[x], y)
        })
        .collect()
}

/// The ellipse of a swept region of thin lines (spokes): their common point is the centre
/// and their far ends the outline. Trimmed afresh from the whole `region`: the moments'
/// ellipse may have cut off true ends.
fn thin_lines_ellipse(
    region: Vec<usize>,
    trimmed: &[usize],
    moments: &EllipseParams,
    width: usize,
    height: usize,
) -> Option<(EllipseParams, Vec<usize>)> {
    let start = (moments.cx, moments.cy);
    let centre = radial_lines::common_point(trimmed, width, height, start, moments.a)?;
    trimmed_ellipse(region, width, |r| {
        radial_lines::tip_ellipse(r, width, centre)
    })
}

/// Below this share of its ellipse's area covered, the swept region is thin lines, not a
/// disc: a solid or bladed rotor sweeps its whole disc (whatever the strobe, blades cover
/// sectors of it), while the spokes of a wheel, seen at a few positions, cover a few percent.
const THIN_LINES_FILL: f64 = 0.3;
/// Below this share a swept region is sectors, not a solid disc (a textured disc or card
/// covers 0.9 and more of its ellipse).
const SOLID_FILL: f64 = 0.65;

/// A region's ellipse from `shape` with the trimmed outer radius as its size: pixels far
/// outside the ellipse (a hand, a shadow) are dropped and the shape measured again. Returns
/// the ellipse and the pixels kept.
fn trimmed_ellipse(
    mut region: Vec<usize>,
    width: usize,
    shape: impl Fn(&[usize]) -> Option<EllipseParams>,
) -> Option<(EllipseParams, Vec<usize>)> {
    let mut ellipse = None;
    for _ in 0..3 {
        let moments = shape(&region)?;
        let rect = Rectification::from_ellipse(&moments);
        let radii: Vec<f64> = region
            .iter()
            .map(|&i| {
                let (u, v) = rect.to_plane((i % width) as f64, (i / width) as f64);
                u.hypot(v)
            })
            .collect();
        let outer = quantile(&radii, 0.97)?;
        let kept: Vec<usize> = region
            .iter()
            .zip(&radii)
            .filter(|(_, r)| **r <= outer * 1.05)
            .map(|(i, _)| *i)
            .collect();
        ellipse = Some(EllipseParams {
            a: outer,
            b: outer * rect.ratio,
            ..moments
        });
        if kept.len() == region.len() {
            break;
        }
        region = kept;
    }
    Some((ellipse?, region))
}

/// Centre, orientation and axis ratio of a pixel set from its second moments (the axes are
/// those of a uniformly filled ellipse with the same moments).
fn region_moments(region: &[usize], width: usize) -> Option<EllipseParams> {
    let n = region.len() as f64;
    if n < 5.0 {
        return None;
    }
    let (mut sx, mut sy) = (0.0, 0.0);
    for &i in region {
        sx += (i % width) as f64;
        sy += (i / width) as f64;
    }
    let (cx, cy) = (sx / n, sy / n);
    let (mut xx, mut xy, mut yy) = (0.0, 0.0, 0.0);
    for &i in region {
        let dx = (i % width) as f64 - cx;
        let dy = (i / width) as f64 - cy;
        xx += dx * dx;
        xy += dx * dy;
        yy += dy * dy;
    }
    let covariance = Matrix2::new(xx / n, xy / n, xy / n, yy / n);
    let eigen = covariance.symmetric_eigen();
    let (major, minor) = if eigen.eigenvalues[0] >= eigen.eigenvalues[1] {
        (0, 1)
    } else {
        (1, 0)
    };
    let direction = eigen.eigenvectors.column(major);
    let a = 2.0 * eigen.eigenvalues[major].max(0.0).sqrt();
    let b = 2.0 * eigen.eigenvalues[minor].max(0.0).sqrt();
    (a > 0.0 && b > 0.0).then(|| EllipseParams {
        cx,
        cy,
        a,
        b,
        theta: normalise_orientation(direction[1].atan2(direction[0])),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn otsu_splits_two_clusters() {
        let mut values = vec![1.0f32; 500];
        values.extend(vec![40.0f32; 200]);
        let t = otsu_threshold(&values);
        assert!(t > 1.0 && t < 40.0, "{t}");
    }

    /// The pixels of a `w`×`h` picture kept by `keep(radius, angle)`, both in the plane that
    /// `ellipse` images (its semi-major axis long).
    fn pixels_of(
        w: usize,
        h: usize,
        ellipse: &EllipseParams,
        keep: impl Fn(f64, f64) -> bool,
    ) -> Vec<usize> {
        let rect = Rectification::from_ellipse(ellipse);
        (0..w * h)
            .filter(|&i| {
                let (u, v) = rect.to_plane((i % w) as f64, (i / w) as f64);
                keep(u.hypot(v), v.atan2(u))
            })
            .collect()
    }

    #[test]
    fn moments_of_a_filled_tilted_ellipse() {
        let (w, h) = (200usize, 160usize);
        let truth = EllipseParams {
            cx: 97.0,
            cy: 83.0,
            a: 60.0,
            b: 30.0,
            theta: 0.5,
        };
        let region = pixels_of(w, h, &truth, |r, _| r <= 60.0);
        let e = region_moments(&region, w).unwrap();
        assert!((e.cx - 97.0).abs() < 0.1 && (e.cy - 83.0).abs() < 0.1);
        assert!(
            (e.a - 60.0).abs() < 0.8 && (e.b - 30.0).abs() < 0.8,
            "{e:?}"
        );
        assert!((e.theta - 0.5).abs() < 0.01);
    }

    #[test]
    fn the_rim_of_a_patchy_region_is_its_outline_where_its_moments_are_not() {
        // A tilted disc (ratio 0.866, as at 30°) whose inside passed the threshold in patches:
        // a wide bite of its inner half is missing on one side, and two spots of the rim.
        let (w, h) = (240usize, 200usize);
        let truth = EllipseParams {
            cx: 121.0,
            cy: 97.0,
            a: 80.0,
            b: 80.0 * 0.866,
            theta: 1.2,
        };
        let region = pixels_of(w, h, &truth, |r, angle| {
            let bite = r < 60.0 && (0.3..1.6).contains(&angle);
            let rim_gap = r > 70.0 && ((2.0..2.2).contains(&angle) || angle.abs() < 0.1);
            r <= 80.0 && !bite && !rim_gap
        });
        // The moments come out several pixels off centre, 7° off in orientation, too round.
        let moments = region_moments(&region, w).unwrap();
        assert!(
            (moments.cx - 121.0).hypot(moments.cy - 97.0) > 3.0,
            "{moments:?}"
        );
        assert!((moments.theta - 1.2).abs() > 0.1, "{moments:?}");
        assert!(moments.b / moments.a > 0.88, "{moments:?}");
        let rim = rim_ellipse(&region, w, &moments).unwrap();
        assert!(
            (rim.cx - 121.0).abs() < 0.5 && (rim.cy - 97.0).abs() < 0.5,
            "{rim:?}"
        );
        assert!((rim.a - 80.0).abs() < 1.0, "{rim:?}");
        assert!((rim.b / rim.a - 0.866).abs() < 0.005, "{rim:?}");
        assert!((rim.theta - 1.2).abs() < 0.01, "{rim:?}");
    }

    #[test]
    fn filling_spans_closes_holes_but_adds_nothing_outside() {
        let (w, h) = (9, 7);
        // A 5×5 block at (2..7, 1..6) with a hole in the middle and a notch in its top edge:
        // the hole is closed; the notch, where its column ends, stays.
        let block = |x: usize, y: usize| (2..7).contains(&x) && (1..6).contains(&y);
        let notch = |x: usize, y: usize| (x, y) == (3, 1);
        let missing = |x: usize, y: usize| (x, y) == (4, 3) || notch(x, y);
        let region: Vec<usize> = (0..w * h)
            .filter(|&i| block(i % w, i / w) && !missing(i % w, i / w))
            .collect();
        assert_eq!(region.len(), 23);
        let filled = fill_spans(&region, w, h);
        let expected: Vec<usize> = (0..w * h)
            .filter(|&i| block(i % w, i / w) && !notch(i % w, i / w))
            .collect();
        assert_eq!(filled, expected);
    }

    #[test]
    fn the_filled_outline_of_a_region_with_faint_patches_is_the_whole_disc() {
        // A swept disc of radius 30 at (50, 40) whose spread is strong (40) on its left half and
        // faint (12, as over a background the blades match) on its right.
        let (w, h) = (100, 80);
        let data = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f64 - 50.0, (i / w) as f64 - 40.0);
                match (x.hypot(y) <= 30.0, x < 0.0) {
                    (false, _) => 0.5,
                    (true, true) => 40.0,
                    (true, false) => 12.0,
                }
            })
            .collect();
        let spread = Plane {
            width: w,
            height: h,
            data,
        };
        // A threshold between the two levels, where Otsu's falls when the object's own spread
        // is broad, keeps only the strong half: its moments sit 13 px left of the centre.
        let threshold = 30.0;
        let strong: Vec<usize> = (0..w * h).filter(|&i| spread.data[i] > threshold).collect();
        let half = region_moments(&strong, w).unwrap();
        assert!(half.cx < 40.0, "{half:?}");
        let e = filled_ellipse(&spread, threshold).unwrap();
        assert!(
            (e.cx - 50.0).abs() < 0.5 && (e.cy - 40.0).abs() < 0.5,
            "{e:?}"
        );
        assert!(
            (e.a - 30.0).abs() < 1.5 && (e.b - 30.0).abs() < 1.5,
            "{e:?}"
        );
    }

    #[test]
    fn a_larger_filled_outline_is_judged_only_where_the_regions_own_is_off_its_centre() {
        let ellipse = |cx: f64, cy: f64, a: f64, b: f64| EllipseParams {
            cx,
            cy,
            a,
            b,
            theta: 0.0,
        };
        let filled = ellipse(320.0, 240.0, 144.0, 72.0);
        // The scene let in around the disc: larger, about the same centre.
        assert!(!filled_outline_is_judged(
            &filled,
            &ellipse(320.0, 240.0, 126.0, 63.0)
        ));
        assert!(!filled_outline_is_judged(
            &filled,
            &ellipse(335.0, 226.0, 120.0, 60.0)
        ));
        // The part of the disc over dark patches: a quarter of its area, 75 px off.
        assert!(filled_outline_is_judged(
            &filled,
            &ellipse(375.0, 291.0, 73.0, 43.0)
        ));
        // Holes filled: no larger than the region's own.
        assert!(filled_outline_is_judged(
            &filled,
            &ellipse(320.0, 240.0, 150.0, 75.0)
        ));
    }

    #[test]
    fn major_components_ignore_specks_and_keep_sectors_and_lobes() {
        let (w, h) = (32, 32);
        let mut mask = vec![false; w * h];
        let set = |mask: &mut [bool], xs: std::ops::Range<usize>, ys: std::ops::Range<usize>| {
            for y in ys {
                for x in xs.clone() {
                    mask[y * w + x] = true;
                }
            }
        };
        set(&mut mask, 2..10, 2..10);
        set(&mut mask, 30..31, 30..31);
        assert_eq!(major_components(&mask, w, h).len(), 64);
        // A second sector of 16 pixels (a quarter of the first) belongs to the object.
        set(&mut mask, 20..24, 20..24);
        assert_eq!(major_components(&mask, w, h).len(), 80);
        // A lobe of 4 pixels, 2 pixels off the first sector, is part of it; a speck of 2 as
        // close is not, nor one as far from everything.
        set(&mut mask, 12..13, 3..7);
        assert_eq!(major_components(&mask, w, h).len(), 84);
        set(&mut mask, 2..4, 12..13);
        assert_eq!(major_components(&mask, w, h).len(), 84);
    }
}

//! The overlay: the first analysed frame with what the measurement saw drawn on it, above a
//! legend strip.

use ab_glyph::{FontRef, PxScale};
use image::{Rgb, RgbImage, imageops};
use imageproc::drawing::{
    draw_antialiased_line_segment_mut, draw_filled_circle_mut, draw_hollow_circle_mut,
    draw_text_mut, text_size,
};
use imageproc::pixelops::interpolate;

use super::{RenderError, encode_png, font_bytes};
use crate::engine::decode::PreviewImage;
use crate::engine::{EllipseParams, Measurement};

// Okabe–Ito colours: distinguishable with the common colour-vision deficiencies. Shapes differ
// too (dot for kept, cross for rejected), so colour is never the only cue.
const KEPT: [u8; 3] = [0, 158, 115];
const REJECTED: [u8; 3] = [213, 94, 0];
const OBJECT: [u8; 3] = [86, 180, 233];
const RING: [u8; 3] = [204, 121, 167];
/// The rotation centre's fill: the pixel at the centre is exactly this colour.
pub const CENTRE_COLOUR: [u8; 3] = [240, 228, 66];
/// Drawn under every mark so it stands out on light and dark frames alike.
const HALO: [u8; 3] = [0, 0, 0];
const LEGEND_BACKGROUND: [u8; 3] = [28, 28, 30];
const LEGEND_TEXT: [u8; 3] = [245, 245, 245];

/// Small frames are enlarged by a whole factor up to this longer side, so marks and legend
/// stay legible.
const MIN_LONG_SIDE: u32 = 640;
const MAX_UPSCALE: u32 = 4;
const PER_POINT_ELLIPSE_ALPHA: f32 = 0.6;
const MAX_POINT_ELLIPSES: usize = 12;

const LEGEND_ITEMS: [(Swatch, &str); 6] = [
    (Swatch::Kept, "kept track"),
    (Swatch::Rejected, "rejected track"),
    (Swatch::PointEllipse, "fitted ellipse (kept)"),
    (Swatch::Object, "object ellipse"),
    (Swatch::Ring, "polar ring (inner, outer)"),
    (Swatch::Centre, "rotation centre"),
];

#[derive(Clone, Copy)]
enum Swatch {
    Kept,
    Rejected,
    PointEllipse,
    Object,
    Ring,
    Centre,
}

/// Sizes that depend only on the frame's size, so the picture's size is known in advance.
struct Layout {
    upscale: u32,
    frame_width: u32,
    frame_height: u32,
    /// Line width and mark size unit, pixels.
    unit: i32,
    font_px: f32,
    line_height: i32,
    padding: i32,
    /// Top-left corner of each legend item's swatch, relative to the strip.
    items: Vec<(i32, i32)>,
    legend_height: u32,
}

impl Layout {
    fn new(font: &FontRef<'_>, width: u32, height: u32) -> Self {
        let long = width.max(height).max(1);
        let upscale = MIN_LONG_SIDE.div_ceil(long).clamp(1, MAX_UPSCALE);
        let (frame_width, frame_height) = (width * upscale, height * upscale);
        let unit = ((frame_width.max(frame_height) as f32 / 600.0).round() as i32).max(1);
        let font_px = (frame_width as f32 / 46.0).clamp(13.0, 22.0);
        let line_height = (font_px * 1.5).ceil() as i32;
        let padding = (font_px * 0.6).ceil() as i32;
        let swatch = line_height;
        let gap = (font_px * 1.2) as i32;
        // The first line holds the summary; items flow over the next lines.
        let mut items = Vec::with_capacity(LEGEND_ITEMS.len());
        let (mut x, mut y) = (padding, padding + line_height);
        for (_, label) in LEGEND_ITEMS {
            let text_width = text_size(PxScale::from(font_px), font, label).0 as i32;
            let item_width = swatch + padding / 2 + text_width;
            if x > padding && x + item_width > frame_width as i32 - padding {
                x = padding;
                y += line_height;
            }
            items.push((x, y));
            x += item_width + gap;
        }
        let legend_height = (y + line_height + padding) as u32;
        Self {
            upscale,
            frame_width,
            frame_height,
            unit,
            font_px,
            line_height,
            padding,
            items,
            legend_height,
        }
    }
}

fn font() -> FontRef<'static> {
    FontRef::try_from_slice(font_bytes()).expect("the embedded DejaVu Sans parses")
}

/// Width and height of the overlay drawn on a `width`×`height` frame.
pub fn overlay_size(width: u32, height: u32) -> (u32, u32) {
    let layout = Layout::new(&font(), width, height);
    (
        layout.frame_width,
        layout.frame_height + layout.legend_height,
    )
}

/// Draws the measurement's geometry on `preview` (RGB8, `scale` working pixels per display
/// pixel) and returns a PNG of [`overlay_size`]: the frame, enlarged when small, above a legend.
pub fn render_overlay(
    preview: &PreviewImage,
    scale: f64,
    m: &Measurement,
) -> Result<Vec<u8>, RenderError> {
    let bad_frame = || RenderError::BadFrame {
        width: preview.width,
        height: preview.height,
        bytes: preview.rgb.len(),
    };
    if preview.width == 0 || preview.height == 0 || !(scale.is_finite() && scale > 0.0) {
        return Err(bad_frame());
    }
    let frame = RgbImage::from_raw(preview.width, preview.height, preview.rgb.clone())
        .ok_or_else(bad_frame)?;
    let font = font();
    let layout = Layout::new(&font, preview.width, preview.height);
    let frame = if layout.upscale > 1 {
        imageops::resize(
            &frame,
            layout.frame_width,
            layout.frame_height,
            imageops::FilterType::Triangle,
        )
    } else {
        frame
    };
    let mut canvas = RgbImage::from_pixel(
        layout.frame_width,
        layout.frame_height + layout.legend_height,
        Rgb(LEGEND_BACKGROUND),
    );
    imageops::replace(&mut canvas, &frame, 0, 0);

    let pen = Pen {
        // Display pixel → canvas pixel, pixel centres at integers (as the decoder maps them).
        scale: scale * f64::from(layout.upscale),
        unit: layout.unit,
    };
    let ellipses_drawn = draw_geometry(&mut canvas, &pen, m);
    draw_legend(&mut canvas, &layout, &font, m, ellipses_drawn);
    encode_png(canvas.width(), canvas.height(), canvas.as_raw())
}

struct Pen {
    scale: f64,
    unit: i32,
}

impl Pen {
    fn to_canvas(&self, x: f64, y: f64) -> (f64, f64) {
        ((x + 0.5) * self.scale - 0.5, (y + 0.5) * self.scale - 0.5)
    }

    /// The outline of an ellipse given in display pixels, scaled by `fraction`, in canvas pixels.
    fn ellipse(&self, e: &EllipseParams, fraction: f64) -> Vec<(f64, f64)> {
        let (a, b) = (e.a * fraction * self.scale, e.b * fraction * self.scale);
        let (cx, cy) = self.to_canvas(e.cx, e.cy);
        let steps = ((std::f64::consts::TAU * a.max(b) / 3.0).ceil() as usize).clamp(24, 720);
        let (sin_t, cos_t) = e.theta.sin_cos();
        (0..=steps)
            .map(|i| {
                let phi = std::f64::consts::TAU * i as f64 / steps as f64;
                let (x, y) = (a * phi.cos(), b * phi.sin());
                (cx + x * cos_t - y * sin_t, cy + x * sin_t + y * cos_t)
            })
            .collect()
    }
}

fn usable(e: &EllipseParams, width: u32, height: u32, scale: f64) -> bool {
    let limit = 10.0 * f64::from(width.max(height)) / scale;
    [e.cx, e.cy, e.a, e.b, e.theta]
        .iter()
        .all(|v| v.is_finite())
        && e.a > 0.0
        && e.b > 0.0
        && e.a < limit
        && e.b < limit
}

/// The kept tracks' ellipses to draw: all of them would hide the frame, so at most
/// [`MAX_POINT_ELLIPSES`], spread evenly over the range of sizes (inner to outer points).
fn shown_point_ellipses(
    m: &Measurement,
    width: u32,
    height: u32,
    scale: f64,
) -> Vec<EllipseParams> {
    let mut ellipses: Vec<EllipseParams> = m
        .diagnostics
        .tracks
        .iter()
        .filter(|t| t.kept)
        .filter_map(|t| t.ellipse)
        .filter(|e| usable(e, width, height, scale))
        .collect();
    if ellipses.len() <= MAX_POINT_ELLIPSES {
        return ellipses;
    }
    ellipses.sort_by(|p, q| p.a.total_cmp(&q.a));
    let last = ellipses.len() - 1;
    (0..MAX_POINT_ELLIPSES)
        .map(|i| ellipses[i * last / (MAX_POINT_ELLIPSES - 1)])
        .collect()
}

/// Draws the geometry; returns how many per-point ellipses it drew.
fn draw_geometry(canvas: &mut RgbImage, pen: &Pen, m: &Measurement) -> usize {
    let d = &m.diagnostics;
    let (width, height) = canvas.dimensions();
    let unit = pen.unit;
    let point_ellipses = shown_point_ellipses(m, width, height, pen.scale);
    for e in &point_ellipses {
        stroke(
            canvas,
            &pen.ellipse(e, 1.0),
            KEPT,
            unit,
            PER_POINT_ELLIPSE_ALPHA,
        );
    }
    let object = d
        .object_ellipse
        .filter(|e| usable(e, width, height, pen.scale));
    if let (Some(object), Some((inner, outer))) = (object, d.polar_ring) {
        for fraction in [inner, outer] {
            if fraction.is_finite() && fraction > 0.0 {
                let outline = pen.ellipse(&object, fraction);
                for dash in dashes(&outline, f64::from(8 * unit), f64::from(5 * unit)) {
                    stroke(canvas, &dash, HALO, unit + 2, 0.6);
                    stroke(canvas, &dash, RING, unit + 1, 1.0);
                }
            }
        }
    }
    if let Some(object) = object {
        let outline = pen.ellipse(&object, 1.0);
        stroke(canvas, &outline, HALO, 2 * unit + 2, 0.6);
        stroke(canvas, &outline, OBJECT, 2 * unit, 1.0);
    }
    for track in &d.tracks {
        if !(track.x.is_finite() && track.y.is_finite()) {
            continue;
        }
        let (x, y) = pen.to_canvas(track.x, track.y);
        let centre = (x.round() as i32, y.round() as i32);
        if track.kept {
            dot(canvas, centre, 2 * unit, KEPT);
        } else {
            cross(canvas, centre, 2 * unit + 1, REJECTED, unit);
        }
    }
    if let Some(object) = object {
        let (x, y) = pen.to_canvas(object.cx, object.cy);
        let centre = (x.round() as i32, y.round() as i32);
        let arm = 6 * unit + 4;
        for (dx, dy) in [(1, 0), (0, 1)] {
            let line = [
                (
                    f64::from(centre.0 - dx * arm),
                    f64::from(centre.1 - dy * arm),
                ),
                (
                    f64::from(centre.0 + dx * arm),
                    f64::from(centre.1 + dy * arm),
                ),
            ];
            stroke(canvas, &line, HALO, unit + 2, 1.0);
        }
        dot(canvas, centre, 3 * unit + 1, CENTRE_COLOUR);
    }
    point_ellipses.len()
}

fn draw_legend(
    canvas: &mut RgbImage,
    layout: &Layout,
    font: &FontRef<'_>,
    m: &Measurement,
    ellipses_drawn: usize,
) {
    let top = layout.frame_height as i32;
    let scale = PxScale::from(layout.font_px);
    let text_colour = Rgb(LEGEND_TEXT);
    let d = &m.diagnostics;
    let frame_time = d.window.map_or(0.0, |w| w.start_s);
    let mut summary = format!(
        "frame at {frame_time:.3} s · {} of {} tracks kept",
        d.tracks_kept, d.tracks_total
    );
    if ellipses_drawn > 0 && ellipses_drawn < d.tracks_kept {
        summary.push_str(&format!(" ({ellipses_drawn} ellipses shown)"));
    }
    if let Some(angle) = d.view_angle_deg {
        summary.push_str(&format!(" · view {angle:.0}°"));
    }
    if d.object_ellipse.is_none() {
        summary.push_str(" · object not found");
    }
    let text_top = |y: i32| top + y + (layout.line_height - layout.font_px as i32) / 2;
    draw_text_mut(
        canvas,
        text_colour,
        layout.padding,
        text_top(layout.padding),
        scale,
        font,
        &summary,
    );
    let swatch = layout.line_height;
    let unit = layout.unit;
    for ((kind, label), &(x, y)) in LEGEND_ITEMS.iter().zip(&layout.items) {
        let (sx, sy) = (x + swatch / 2, top + y + layout.line_height / 2);
        let r = f64::from(swatch) * 0.35;
        let ring = |fraction: f64| -> Vec<(f64, f64)> {
            (0..=32)
                .map(|i| {
                    let phi = std::f64::consts::TAU * f64::from(i) / 32.0;
                    (
                        f64::from(sx) + r * fraction * phi.cos(),
                        f64::from(sy) + r * fraction * 0.75 * phi.sin(),
                    )
                })
                .collect()
        };
        match kind {
            Swatch::Kept => dot(canvas, (sx, sy), 2 * unit + 1, KEPT),
            Swatch::Rejected => cross(canvas, (sx, sy), 2 * unit + 2, REJECTED, unit),
            Swatch::PointEllipse => stroke(canvas, &ring(1.0), KEPT, unit, 1.0),
            Swatch::Object => stroke(canvas, &ring(1.0), OBJECT, 2 * unit, 1.0),
            Swatch::Ring => {
                for fraction in [0.45, 1.0] {
                    for dash in dashes(&ring(fraction), 4.0, 3.0) {
                        stroke(canvas, &dash, RING, unit + 1, 1.0);
                    }
                }
            }
            Swatch::Centre => dot(canvas, (sx, sy), 3 * unit + 1, CENTRE_COLOUR),
        }
        draw_text_mut(
            canvas,
            text_colour,
            x + swatch + layout.padding / 2,
            text_top(y),
            scale,
            font,
            label,
        );
    }
}

/// A filled disc with a dark rim; the centre pixel is exactly `colour`.
fn dot(canvas: &mut RgbImage, centre: (i32, i32), radius: i32, colour: [u8; 3]) {
    draw_filled_circle_mut(canvas, centre, radius + 1, Rgb(HALO));
    draw_filled_circle_mut(canvas, centre, radius, Rgb(colour));
    draw_hollow_circle_mut(canvas, centre, radius + 1, Rgb(HALO));
}

fn cross(canvas: &mut RgbImage, centre: (i32, i32), arm: i32, colour: [u8; 3], width: i32) {
    let (x, y) = (f64::from(centre.0), f64::from(centre.1));
    let arm = f64::from(arm);
    for (dx, dy) in [(1.0, 1.0), (1.0, -1.0)] {
        let line = [(x - arm * dx, y - arm * dy), (x + arm * dx, y + arm * dy)];
        stroke(canvas, &line, HALO, width + 2, 1.0);
    }
    for (dx, dy) in [(1.0, 1.0), (1.0, -1.0)] {
        let line = [(x - arm * dx, y - arm * dy), (x + arm * dx, y + arm * dy)];
        stroke(canvas, &line, colour, width, 1.0);
    }
}

/// Splits a polyline into dashes of `on` pixels separated by `off` pixels.
fn dashes(points: &[(f64, f64)], on: f64, off: f64) -> Vec<Vec<(f64, f64)>> {
    let mut out = Vec::new();
    let mut current = vec![];
    let (mut drawing, mut left) = (true, on);
    for pair in points.windows(2) {
        let (mut from, to) = (pair[0], pair[1]);
        let mut length = (to.0 - from.0).hypot(to.1 - from.1);
        while length > 0.0 {
            let step = length.min(left);
            let t = step / length;
            let next = (from.0 + (to.0 - from.0) * t, from.1 + (to.1 - from.1) * t);
            if drawing {
                if current.is_empty() {
                    current.push(from);
                }
                current.push(next);
            }
            from = next;
            length -= step;
            left -= step;
            if left <= 1e-9 {
                if drawing && !current.is_empty() {
                    out.push(std::mem::take(&mut current));
                }
                drawing = !drawing;
                left = if drawing { on } else { off };
            }
        }
    }
    if current.len() > 1 {
        out.push(current);
    }
    out
}

/// Draws an antialiased polyline `width` pixels wide (parallel one-pixel lines), blended over
/// the picture with `alpha`.
fn stroke(canvas: &mut RgbImage, points: &[(f64, f64)], colour: [u8; 3], width: i32, alpha: f32) {
    let width = width.max(1);
    let offsets: Vec<f64> = (0..width)
        .map(|i| f64::from(i) - f64::from(width - 1) / 2.0)
        .collect();
    for pair in points.windows(2) {
        let ((x0, y0), (x1, y1)) = (pair[0], pair[1]);
        let length = (x1 - x0).hypot(y1 - y0);
        if !length.is_finite() {
            continue;
        }
        // Unit normal of the segment (any one for a zero-length segment).
        let (nx, ny) = if length > 0.0 {
            (-(y1 - y0) / length, (x1 - x0) / length)
        } else {
            (0.0, 1.0)
        };
        for offset in &offsets {
            let start = (
                (x0 + nx * offset).round() as i32,
                (y0 + ny * offset).round() as i32,
            );
            let end = (
                (x1 + nx * offset).round() as i32,
                (y1 + ny * offset).round() as i32,
            );
            draw_antialiased_line_segment_mut(canvas, start, end, Rgb(colour), |line, old, w| {
                interpolate(line, old, w * alpha)
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::tests::sample_measurement;

    fn grey_frame(width: u32, height: u32) -> PreviewImage {
        PreviewImage {
            width,
            height,
            rgb: RgbImage::from_pixel(width, height, Rgb([90, 90, 90])).into_raw(),
        }
    }

    fn decode(png: &[u8]) -> RgbImage {
        image::load_from_memory(png).expect("a PNG").to_rgb8()
    }

    #[test]
    fn the_overlay_is_a_png_of_the_announced_size_with_the_centre_drawn_in_its_colour() {
        let m = sample_measurement();
        // A 320×300 clip measured at full size: the frame is enlarged 2× to reach 640 px.
        let png = render_overlay(&grey_frame(320, 300), 1.0, &m).unwrap();
        let image = decode(&png);
        let (width, height) = overlay_size(320, 300);
        assert_eq!((image.width(), image.height()), (width, height));
        assert_eq!(width, 640);
        assert!(height > 600 && height < 600 + 160, "legend strip {height}");
        let centre = m.diagnostics.object_ellipse.unwrap();
        let (x, y) = ((centre.cx + 0.5) * 2.0 - 0.5, (centre.cy + 0.5) * 2.0 - 0.5);
        assert_eq!(
            image.get_pixel(x.round() as u32, y.round() as u32).0,
            CENTRE_COLOUR
        );
    }

    #[test]
    fn kept_and_rejected_tracks_and_the_ellipses_are_drawn_in_their_colours() {
        let m = sample_measurement();
        let scale = 0.5; // a 640×600 clip decoded at half size, then enlarged 2×
        let image = decode(&render_overlay(&grey_frame(320, 300), scale, &m).unwrap());
        let up = 2.0 * scale;
        let at = |x: f64, y: f64| {
            let p = image.get_pixel(
                ((x + 0.5) * up - 0.5).round() as u32,
                ((y + 0.5) * up - 0.5).round() as u32,
            );
            p.0
        };
        let kept = m.diagnostics.tracks.iter().find(|t| t.kept).unwrap();
        assert_eq!(at(kept.x, kept.y), KEPT);
        let rejected = m.diagnostics.tracks.iter().find(|t| !t.kept).unwrap();
        assert_eq!(at(rejected.x, rejected.y), REJECTED);
        // Antialiased outlines blend into the frame: count pixels close to each colour.
        let near = |colour: [u8; 3]| {
            image
                .pixels()
                .filter(|p| {
                    p.0.iter()
                        .zip(colour)
                        .all(|(&a, b)| (i32::from(a) - i32::from(b)).abs() <= 12)
                })
                .count()
        };
        let object = m.diagnostics.object_ellipse.unwrap();
        // Roughly one pixel per pixel of outline, two pixels wide, for each ellipse.
        let perimeter = std::f64::consts::PI * (object.a + object.b) * up;
        assert!(near(OBJECT) as f64 > perimeter, "object ellipse drawn");
        assert!(near(RING) as f64 > 0.5 * perimeter, "polar ring drawn");
    }

    #[test]
    fn large_frames_are_not_enlarged_and_bad_frames_are_refused() {
        assert_eq!(overlay_size(1024, 576).0, 1024);
        assert!(overlay_size(1024, 576).1 > 576);
        let short = PreviewImage {
            width: 10,
            height: 10,
            rgb: vec![0; 20],
        };
        let error = render_overlay(&short, 1.0, &sample_measurement()).unwrap_err();
        assert_eq!(error.code(), "bad_frame");
    }

    #[test]
    fn a_measurement_without_geometry_still_gives_a_picture() {
        let mut m = sample_measurement();
        m.diagnostics = Default::default();
        let image = decode(&render_overlay(&grey_frame(640, 480), 1.0, &m).unwrap());
        assert_eq!((image.width(), image.height()), overlay_size(640, 480));
        assert_eq!(image.get_pixel(320, 240).0, [90, 90, 90]);
    }

    #[test]
    fn dashes_alternate_on_and_off_along_the_line() {
        let line = [(0.0, 0.0), (100.0, 0.0)];
        let dashes = dashes(&line, 10.0, 5.0);
        assert_eq!(dashes.len(), 7);
        assert_eq!(dashes[0], vec![(0.0, 0.0), (10.0, 0.0)]);
        assert_eq!(dashes[1], vec![(15.0, 0.0), (25.0, 0.0)]);
    }
}

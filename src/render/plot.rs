//! The plot: three panels sharing the time axis — rotation angle with the fitted line, the
//! angle's residual from that line, and the speed profile with its uncertainty band next to
//! every method's figure. The measurement window is shaded in each.

use std::ops::Range;
use std::sync::Once;

use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use super::{RenderError, encode_png, font_bytes};
use crate::engine::{Measurement, Status};

pub const PLOT_WIDTH: u32 = 1000;
pub const PLOT_HEIGHT: u32 = 1000;
const ANGLE_PANEL: u32 = 370;
const RESIDUAL_PANEL: u32 = 230;

const FONT: &str = "sans-serif";
// Okabe–Ito colours, as in the overlay.
const DATA: RGBColor = RGBColor(0, 114, 178);
const FIT: RGBColor = RGBColor(213, 94, 0);
const BAND: RGBColor = RGBColor(86, 180, 233);
const WINDOW: RGBColor = RGBColor(120, 120, 120);
const REPORTED: RGBColor = RGBColor(0, 0, 0);
const METHOD_COLOURS: [RGBColor; 4] = [
    RGBColor(0, 158, 115),
    RGBColor(204, 121, 167),
    RGBColor(230, 159, 0),
    RGBColor(86, 86, 86),
];
const LEGEND_ROW_PX: f64 = 22.0;

type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type Area<'b> = DrawingArea<BitMapBackend<'b>, Shift>;

fn draw_error(error: impl std::fmt::Display) -> RenderError {
    RenderError::Draw(error.to_string())
}

fn register_embedded_font() {
    static REGISTER: Once = Once::new();
    REGISTER.call_once(|| {
        if register_font(FONT, FontStyle::Normal, font_bytes()).is_err() {
            tracing::error!("the embedded font does not parse; plots will fail");
        }
    });
}

/// Renders the plot of a measurement as a [`PLOT_WIDTH`]×[`PLOT_HEIGHT`] PNG.
pub fn render_plot(m: &Measurement) -> Result<Vec<u8>, RenderError> {
    register_embedded_font();
    let mut rgb = vec![255u8; (PLOT_WIDTH * PLOT_HEIGHT * 3) as usize];
    {
        let root =
            BitMapBackend::with_buffer(&mut rgb, (PLOT_WIDTH, PLOT_HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_error)?;
        let (angle, rest) = root.split_vertically(ANGLE_PANEL);
        let (residual, speed) = rest.split_vertically(RESIDUAL_PANEL);
        let times = time_range(m);
        angle_panel(&angle, m, &times)?;
        residual_panel(&residual, m, &times)?;
        speed_panel(&speed, m, &times)?;
        root.present().map_err(draw_error)?;
    }
    encode_png(PLOT_WIDTH, PLOT_HEIGHT, &rgb)
}

/// The time span shown: every analysed frame and profile point, else the clip.
fn time_range(m: &Measurement) -> Range<f64> {
    let times = m
        .diagnostics
        .angle_series
        .iter()
        .map(|(t, _)| *t)
        .chain(m.profile.iter().map(|p| p.t_s))
        .filter(|t| t.is_finite());
    let (lo, hi) = min_max(times).unwrap_or((0.0, m.clip.duration_s.max(0.0)));
    if hi - lo > 1e-6 { lo..hi } else { lo..lo + 1.0 }
}

fn min_max(values: impl Iterator<Item = f64>) -> Option<(f64, f64)> {
    values.fold(None, |acc, v| match acc {
        None => Some((v, v)),
        Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
    })
}

/// A value range with a margin, never empty; `top_free` of the height is left clear above
/// the data for the legend.
fn padded(lo: f64, hi: f64, minimum_span: f64, top_free: f64) -> Range<f64> {
    let centre = 0.5 * (lo + hi);
    let span = (hi - lo).max(minimum_span);
    let (lo, hi) = (centre - 0.5 * span, centre + 0.5 * span);
    let margin = 0.08 * span;
    let (lo, hi) = (lo - margin, hi + margin);
    let top = hi + (hi - lo) * top_free / (1.0 - top_free);
    lo..top
}

/// Tick labels without trailing zeros (`800`, `0.25`, `45.5`).
fn axis_number(value: f64) -> String {
    let text = format!("{value:.3}");
    let text = text.trim_end_matches('0').trim_end_matches('.');
    if text == "-0" {
        "0".to_owned()
    } else {
        text.to_owned()
    }
}

fn fit_at(fit: (f64, f64), t: f64) -> f64 {
    fit.0 + fit.1 * t
}

fn base_chart<'a, 'b>(
    area: &'a Area<'b>,
    caption: &str,
    times: &Range<f64>,
    values: Range<f64>,
    y_desc: &str,
) -> Result<Chart<'a, 'b>, RenderError> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 19))
        .margin(10)
        .margin_right(24)
        .x_label_area_size(44)
        .y_label_area_size(78)
        .build_cartesian_2d(times.clone(), values)
        .map_err(draw_error)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(y_desc)
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 15))
        .max_light_lines(1)
        .light_line_style(RGBColor(240, 240, 240))
        .bold_line_style(RGBColor(215, 215, 215))
        .y_labels(6)
        .y_label_formatter(&|v: &f64| axis_number(*v))
        .draw()
        .map_err(draw_error)?;
    Ok(chart)
}

/// Shades the measurement window (when one was asked for) and says so in the legend.
fn shade_window(
    chart: &mut Chart<'_, '_>,
    m: &Measurement,
    label: bool,
) -> Result<(), RenderError> {
    let Some(window) = m.diagnostics.window else {
        return Ok(());
    };
    let x = chart.x_range();
    let y = chart.y_range();
    let (start, end) = (window.start_s.max(x.start), window.end_s.min(x.end));
    if end <= start {
        return Ok(());
    }
    let fill = WINDOW.mix(0.16).filled();
    let series = chart
        .draw_series(std::iter::once(Rectangle::new(
            [(start, y.start), (end, y.end)],
            fill,
        )))
        .map_err(draw_error)?;
    if label {
        let end_text = if window.end_s.is_finite() {
            format!("{:.2}", window.end_s)
        } else {
            "end".to_owned()
        };
        series
            .label(format!(
                "measurement window {:.2}–{end_text} s",
                window.start_s
            ))
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], fill));
    }
    Ok(())
}

fn legend<'a, 'b: 'a>(
    chart: &mut Chart<'a, 'b>,
    position: SeriesLabelPosition,
) -> Result<(), RenderError> {
    chart
        .configure_series_labels()
        .position(position)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.9))
        .border_style(RGBColor(180, 180, 180))
        .margin(8)
        .draw()
        .map_err(draw_error)
}

fn note(chart: &mut Chart<'_, '_>, text: &str) -> Result<(), RenderError> {
    let (x, y) = (chart.x_range(), chart.y_range());
    let at = (
        x.start + 0.5 * (x.end - x.start),
        y.start + 0.5 * (y.end - y.start),
    );
    let style = TextStyle::from((FONT, 16))
        .color(&RGBColor(90, 90, 90))
        .pos(plotters::style::text_anchor::Pos::new(
            plotters::style::text_anchor::HPos::Center,
            plotters::style::text_anchor::VPos::Center,
        ));
    chart
        .draw_series(std::iter::once(Text::new(text.to_owned(), at, style)))
        .map_err(draw_error)?;
    Ok(())
}

fn angle_panel(area: &Area<'_>, m: &Measurement, times: &Range<f64>) -> Result<(), RenderError> {
    let series: Vec<(f64, f64)> = m
        .diagnostics
        .angle_series
        .iter()
        .copied()
        .filter(|(t, a)| t.is_finite() && a.is_finite())
        .collect();
    let fit = m
        .diagnostics
        .angle_fit
        .filter(|(c, s)| c.is_finite() && s.is_finite());
    let fit_ends = fit
        .map(|f| [fit_at(f, times.start), fit_at(f, times.end)])
        .unwrap_or_default();
    let values = series
        .iter()
        .map(|(_, a)| *a)
        .chain(fit.map_or(vec![], |_| fit_ends.to_vec()));
    let (lo, hi) = min_max(values).unwrap_or((0.0, 360.0));
    let mut chart = base_chart(
        area,
        "Rotation angle",
        times,
        padded(lo, hi, 10.0, 0.0),
        "angle (°)",
    )?;
    shade_window(&mut chart, m, true)?;
    if !series.is_empty() {
        chart
            .draw_series(
                LineSeries::new(series.iter().copied(), DATA.stroke_width(2)).point_size(2),
            )
            .map_err(draw_error)?
            .label("measured angle per frame")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], DATA.stroke_width(2)));
    }
    if let Some(fit) = fit {
        let style = FIT.stroke_width(2);
        chart
            .draw_series(DashedLineSeries::new(
                [(times.start, fit_ends[0]), (times.end, fit_ends[1])],
                10,
                6,
                style,
            ))
            .map_err(draw_error)?
            .label(format!(
                "fitted line: {:.2} °/s = {:.3} RPM",
                fit.1,
                fit.1.abs() / 6.0
            ))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
    }
    if series.is_empty() {
        note(
            &mut chart,
            if fit.is_some() {
                "no per-frame angles (this method gives a rate only)"
            } else {
                "no rotation angle was measured"
            },
        )?;
    }
    let falling = fit.is_some_and(|(_, slope)| slope < 0.0);
    legend(
        &mut chart,
        if falling {
            SeriesLabelPosition::UpperRight
        } else {
            SeriesLabelPosition::UpperLeft
        },
    )
}

fn residual_panel(area: &Area<'_>, m: &Measurement, times: &Range<f64>) -> Result<(), RenderError> {
    let residuals: Vec<(f64, f64)> = match m.diagnostics.angle_fit {
        Some(fit) => m
            .diagnostics
            .angle_series
            .iter()
            .map(|&(t, a)| (t, a - fit_at(fit, t)))
            .filter(|(t, r)| t.is_finite() && r.is_finite())
            .collect(),
        None => Vec::new(),
    };
    let largest = residuals.iter().map(|(_, r)| r.abs()).fold(0.0, f64::max);
    let limit = largest.max(0.5) * 1.15;
    let mut chart = base_chart(
        area,
        "Angle minus fitted line",
        times,
        -limit..limit,
        "residual (°)",
    )?;
    shade_window(&mut chart, m, false)?;
    chart
        .draw_series(std::iter::once(PathElement::new(
            vec![(times.start, 0.0), (times.end, 0.0)],
            FIT.stroke_width(1),
        )))
        .map_err(draw_error)?;
    if residuals.is_empty() {
        note(&mut chart, "no residual: no per-frame angles")?;
    } else {
        chart
            .draw_series(LineSeries::new(residuals, DATA.stroke_width(1)).point_size(2))
            .map_err(draw_error)?;
    }
    Ok(())
}

fn number(value: f64, uncertainty: Option<f64>) -> String {
    // As many decimals as the uncertainty supports (two significant digits of it).
    let decimals = uncertainty
        .filter(|u| u.is_finite() && *u > 0.0)
        .map_or(2, |u| (1.0 - u.log10().floor()).clamp(0.0, 4.0) as usize);
    match uncertainty {
        Some(u) if u.is_finite() => format!("{value:.decimals$} ± {u:.decimals$}"),
        _ => format!("{value:.decimals$}"),
    }
}

fn speed_panel(area: &Area<'_>, m: &Measurement, times: &Range<f64>) -> Result<(), RenderError> {
    let profile: Vec<_> = m
        .profile
        .iter()
        .filter(|p| p.t_s.is_finite() && p.rpm.is_finite())
        .collect();
    let methods: Vec<_> = m.methods.iter().collect();
    let reported = m.rpm.filter(|r| r.is_finite());
    // The band only widens the range where it is informative (not where the fit is loose).
    let values = profile
        .iter()
        .flat_map(|p| {
            let u = p.rpm_uncertainty;
            if u.is_finite() && u <= 0.25 * p.rpm.abs().max(1.0) {
                vec![p.rpm - u, p.rpm + u]
            } else {
                vec![p.rpm]
            }
        })
        .chain(
            methods
                .iter()
                .filter_map(|e| e.rpm.filter(|r| r.is_finite())),
        )
        .chain(reported);
    let extent = min_max(values);
    let others: Vec<String> = m
        .candidates
        .iter()
        .filter(|c| reported.is_none_or(|r| (c.rpm - r).abs() > 1e-6 * r.abs().max(1.0)))
        .map(|c| format!("{:.2}", c.rpm))
        .collect();
    let legend_rows = 1
        + usize::from(m.diagnostics.window.is_some())
        + usize::from(!profile.is_empty())
        + methods.len()
        + usize::from(!others.is_empty());
    let plot_height = f64::from(PLOT_HEIGHT - ANGLE_PANEL - RESIDUAL_PANEL) - 90.0;
    let top_free = ((legend_rows as f64 * LEGEND_ROW_PX + 24.0) / plot_height).min(0.6);
    let (lo, hi) = extent.unwrap_or((0.0, 1.0));
    let minimum_span = (0.02 * hi.abs()).max(1.0);
    let mut chart = base_chart(
        area,
        "Rotation speed",
        times,
        padded(lo, hi, minimum_span, top_free),
        "speed (RPM)",
    )?;
    shade_window(&mut chart, m, true)?;

    if !profile.is_empty() {
        let mut band: Vec<(f64, f64)> = profile
            .iter()
            .map(|p| (p.t_s, p.rpm + p.rpm_uncertainty))
            .collect();
        band.extend(
            profile
                .iter()
                .rev()
                .map(|p| (p.t_s, p.rpm - p.rpm_uncertainty)),
        );
        let band_fill = BAND.mix(0.35).filled();
        chart
            .draw_series(std::iter::once(Polygon::new(band, band_fill)))
            .map_err(draw_error)?;
        chart
            .draw_series(
                LineSeries::new(profile.iter().map(|p| (p.t_s, p.rpm)), DATA.stroke_width(2))
                    .point_size(3),
            )
            .map_err(draw_error)?
            .label("speed over time ± uncertainty")
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 20, y + 6)], band_fill));
    }
    for (index, estimate) in methods.iter().enumerate() {
        let colour = METHOD_COLOURS[index % METHOD_COLOURS.len()];
        let style = colour.stroke_width(2);
        match estimate.rpm.filter(|r| r.is_finite()) {
            Some(rpm) => {
                chart
                    .draw_series(DashedLineSeries::new(
                        [(times.start, rpm), (times.end, rpm)],
                        8,
                        5,
                        style,
                    ))
                    .map_err(draw_error)?
                    .label(format!(
                        "{}: {} RPM",
                        estimate.method,
                        number(rpm, estimate.rpm_uncertainty)
                    ))
                    .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
            }
            None => {
                let why: String = estimate
                    .note
                    .as_deref()
                    .unwrap_or("no figure")
                    .chars()
                    .take(60)
                    .collect();
                chart
                    .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
                    .map_err(draw_error)?
                    .label(format!("{}: — ({why})", estimate.method));
            }
        }
    }
    let verdict = match m.status {
        Status::Ok => "",
        Status::Ambiguous => ", ambiguous",
        Status::Failed => ", failed",
    };
    match reported {
        Some(rpm) => {
            let style = REPORTED.stroke_width(3);
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(times.start, rpm), (times.end, rpm)],
                    style,
                )))
                .map_err(draw_error)?
                .label(format!(
                    "reported: {} RPM{verdict}",
                    number(rpm, m.rpm_uncertainty)
                ))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], style));
        }
        None => {
            chart
                .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
                .map_err(draw_error)?
                .label("reported: no speed (failed)");
        }
    }
    if !others.is_empty() {
        chart
            .draw_series(std::iter::empty::<PathElement<(f64, f64)>>())
            .map_err(draw_error)?
            .label(format!("other candidates: {} RPM", others.join(", ")));
    }
    if extent.is_none() {
        note(&mut chart, "no speed was measured")?;
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::tests::sample_measurement;

    fn decode(png: &[u8]) -> image::RgbImage {
        image::load_from_memory(png).expect("a PNG").to_rgb8()
    }

    fn count_near(image: &image::RgbImage, colour: RGBColor, tolerance: i32) -> usize {
        let RGBColor(r, g, b) = colour;
        image
            .pixels()
            .filter(|p| {
                p.0.iter()
                    .zip([r, g, b])
                    .all(|(&a, b)| (i32::from(a) - i32::from(b)).abs() <= tolerance)
            })
            .count()
    }

    #[test]
    fn the_plot_is_a_png_of_the_announced_size_with_data_fit_and_text() {
        let image = decode(&render_plot(&sample_measurement()).unwrap());
        assert_eq!((image.width(), image.height()), (PLOT_WIDTH, PLOT_HEIGHT));
        assert!(count_near(&image, DATA, 10) > 500, "data drawn");
        assert!(count_near(&image, FIT, 10) > 300, "fitted line drawn");
        assert!(
            count_near(&image, METHOD_COLOURS[0], 10) > 100,
            "a method's line drawn"
        );
        // Text is antialiased dark grey on white: many mid-grey pixels exist only with text.
        let dark = image
            .pixels()
            .filter(|p| p.0.iter().all(|&c| c < 60))
            .count();
        assert!(
            dark > 2000,
            "labels and reported line drawn ({dark} dark pixels)"
        );
    }

    #[test]
    fn a_failed_measurement_without_series_still_plots() {
        let mut m = sample_measurement();
        m.rpm = None;
        m.rpm_uncertainty = None;
        m.status = Status::Failed;
        m.profile.clear();
        m.methods.clear();
        m.candidates.clear();
        m.diagnostics.angle_series.clear();
        m.diagnostics.angle_fit = None;
        m.diagnostics.window = None;
        let image = decode(&render_plot(&m).unwrap());
        assert_eq!((image.width(), image.height()), (PLOT_WIDTH, PLOT_HEIGHT));
        assert_eq!(count_near(&image, DATA, 10), 0);
    }

    #[test]
    fn axis_labels_drop_trailing_zeros() {
        assert_eq!(axis_number(800.0), "800");
        assert_eq!(axis_number(0.25), "0.25");
        assert_eq!(axis_number(-0.0001), "0");
    }

    #[test]
    fn numbers_carry_the_decimals_their_uncertainty_supports() {
        assert_eq!(number(60.0234, Some(0.05)), "60.023 ± 0.050");
        assert_eq!(number(1234.4, Some(12.0)), "1234 ± 12");
        assert_eq!(number(60.0, None), "60.00");
    }
}

//! One deviation of one channel in the IEEE Std 952 manner: log-log, 1-sigma intervals, the
//! fitted noise terms as labelled straight-line asymptotes (slopes −1, −½, 0, +½ for Q, N, B,
//! K) under their sum, and the legend beside the chart, never over the data.

use std::path::Path;

use plotters::prelude::*;

use super::{PlotError, SIZE, draw_err, fonts};
use crate::noise::fit::NoiseFit;
use crate::noise::report::DeviationTable;

/// Width of the legend column at the right, pixels.
const LEGEND_WIDTH: u32 = 420;

/// A fitted term's label and its `σ(τ)`.
type Asymptote = (String, Box<dyn Fn(f64) -> f64>);

/// `(label, σ(τ))` of each fitted term of `fit` that is present, for an Allan-variance plot.
fn asymptotes(fit: &NoiseFit, unit: &str) -> Vec<Asymptote> {
    let mut out: Vec<Asymptote> = Vec::new();
    let q = fit.angle_white_noise.value;
    let n = fit.angle_random_walk.value;
    let k = fit.rate_random_walk.value;
    // Gyro data have units; for phase/frequency data the coefficients are in the data's own.
    let gyro = unit == "rad/s";
    let u = |s: &'static str| if gyro { s } else { "" };
    if q > 0.0 {
        out.push((
            format!("Q = {q:.3e} {}  (τ^−1)", u("rad")),
            Box::new(move |t: f64| 3f64.sqrt() * q / t),
        ));
    }
    if n > 0.0 {
        out.push((
            format!("N = {n:.3e} {}  (τ^−½)", u("rad/√s")),
            Box::new(move |t: f64| n / t.sqrt()),
        ));
    }
    if let Some(b) = fit.bias_instability {
        let b = b.value;
        let level = (2.0 * std::f64::consts::LN_2 / std::f64::consts::PI).sqrt() * b;
        out.push((
            format!("B = {b:.3e} {}  (0.664 B)", u("rad/s")),
            Box::new(move |_| level),
        ));
    }
    if k > 0.0 {
        out.push((
            format!("K = {k:.3e} {}  (τ^+½)", u("rad/s^1.5")),
            Box::new(move |t: f64| k * (t / 3.0).sqrt()),
        ));
    }
    out
}

/// Draws `table` to `file` with `title`; `fit` (an Allan-variance fit) adds its asymptotes.
/// `unit` is the deviation's unit as printed on the y axis.
pub fn deviation_plot(
    file: &Path,
    title: &str,
    table: &DeviationTable,
    fit: Option<&NoiseFit>,
    unit: &str,
) -> Result<(), PlotError> {
    fonts();
    let err = draw_err(file);
    let rows = &table.rows;
    if rows.is_empty() {
        return Err(PlotError::NoData("no deviation (too few samples)"));
    }
    let (mut t0, mut t1, mut y0, mut y1) = (f64::MAX, 0.0_f64, f64::MAX, 0.0_f64);
    for r in rows {
        t0 = t0.min(r.tau);
        t1 = t1.max(r.tau);
        y0 = y0.min(if r.ci_low > 0.0 { r.ci_low } else { r.value });
        y1 = y1.max(r.ci_high.max(r.value));
    }
    if !(y0 > 0.0 && y1 > 0.0) {
        return Err(PlotError::NoData("the deviation is zero at every τ"));
    }
    if t1 <= t0 {
        t1 = t0 * 10.0;
    }
    let (x_range, y_range) = (t0 / 1.5..t1 * 1.5, y0 / 2.0..y1 * 2.0);
    let root = BitMapBackend::new(file, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 26))
        .map_err(|x| err(x.to_string()))?;
    let (plot, side) = root.split_horizontally(SIZE.0 - LEGEND_WIDTH);
    let mut chart = ChartBuilder::on(&plot)
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(100)
        .build_cartesian_2d(x_range.clone().log_scale(), y_range.clone().log_scale())
        .map_err(|x| err(x.to_string()))?;
    let dev = table.deviation.name().to_uppercase();
    chart
        .configure_mesh()
        .x_desc("averaging time τ, s")
        .y_desc(format!("{dev}, {unit}"))
        .label_style(("sans-serif", 18))
        .axis_desc_style(("sans-serif", 22))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(|x| err(x.to_string()))?;
    let data_color = RGBColor(20, 60, 160);
    chart
        .draw_series(rows.iter().map(|r| {
            ErrorBar::new_vertical(
                r.tau,
                r.ci_low.max(y_range.start),
                r.value,
                r.ci_high,
                data_color.filled(),
                8,
            )
        }))
        .map_err(|x| err(x.to_string()))?;
    let mut entries: Vec<(String, RGBAColor, bool)> = vec![(
        format!("{dev}, 1σ intervals ({} τ)", rows.len()),
        data_color.to_rgba(),
        false,
    )];
    if let Some(fit) = fit {
        let terms = asymptotes(fit, unit);
        let colours = [
            RGBColor(200, 60, 40),
            RGBColor(40, 150, 60),
            RGBColor(150, 60, 170),
            RGBColor(220, 140, 20),
        ];
        let samples = |f: &dyn Fn(f64) -> f64| -> Vec<(f64, f64)> {
            (0..=120)
                .map(|i| {
                    let t =
                        x_range.start * (x_range.end / x_range.start).powf(f64::from(i) / 120.0);
                    (t, f(t))
                })
                .filter(|&(_, v)| v >= y_range.start && v <= y_range.end)
                .collect()
        };
        for ((label, f), colour) in terms.iter().zip(colours) {
            let line = samples(f.as_ref());
            chart
                .draw_series(DashedLineSeries::new(
                    line.clone(),
                    10,
                    6,
                    colour.stroke_width(2),
                ))
                .map_err(|x| err(x.to_string()))?;
            // The term's letter where its line enters the plot, so the line can be named
            // without the legend.
            if let Some(&(t, v)) = line.first() {
                let letter = label.chars().next().unwrap_or('?').to_string();
                chart
                    .draw_series(std::iter::once(Text::new(
                        letter,
                        (t * 1.08, v * 1.15),
                        ("sans-serif", 26).into_font().color(&colour),
                    )))
                    .map_err(|x| err(x.to_string()))?;
            }
            entries.push((label.clone(), colour.to_rgba(), true));
        }
        if !terms.is_empty() {
            let total =
                samples(&|t: f64| terms.iter().map(|(_, f)| f(t).powi(2)).sum::<f64>().sqrt());
            chart
                .draw_series(LineSeries::new(total, BLACK.stroke_width(2)))
                .map_err(|x| err(x.to_string()))?;
            entries.push(("fit, all terms".into(), BLACK.to_rgba(), false));
        }
        if let Some(b) = fit.bias_instability_rejected {
            entries.push((
                format!("B = {:.2e}: not significant", b.value),
                RGBColor(120, 120, 120).to_rgba(),
                true,
            ));
        }
    }
    // The legend, in its own column.
    for (i, (label, colour, dashed)) in entries.iter().enumerate() {
        let y = 80 + 40 * i as i32;
        let style = ShapeStyle::from(*colour).stroke_width(3);
        if *dashed {
            for k in 0..3 {
                side.draw(&PathElement::new(
                    vec![(10 + 16 * k, y), (20 + 16 * k, y)],
                    style,
                ))
                .map_err(|x| err(x.to_string()))?;
            }
        } else {
            side.draw(&PathElement::new(vec![(10, y), (52, y)], style))
                .map_err(|x| err(x.to_string()))?;
        }
        side.draw(&Text::new(
            label.clone(),
            (62, y - 10),
            ("sans-serif", 19).into_font(),
        ))
        .map_err(|x| err(x.to_string()))?;
    }
    root.present().map_err(|x| err(x.to_string()))
}

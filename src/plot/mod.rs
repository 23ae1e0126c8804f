//! PNG plots of a run: attitude errors with their 1σ/3σ bands and the starless intervals
//! shaded, several estimates' errors together (the filters of a run side by side), and the
//! calibration estimates against the filter target M*.
//!
//! People read such runs by looking; `padstream plot` writes these pictures. Fonts are
//! embedded (DejaVu Sans), so nothing is needed from the system.

use std::path::Path;
use std::sync::Once;

use nalgebra::{Matrix3, Vector3};
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::estimators::Estimate;
use crate::metrics::errors;
use crate::sensors::gyro_model::{GyroCalibration, calibration_terms};
use crate::telemetry::{StarlessInterval, TruthSample};
use crate::units::ARCSEC;

mod deviation;
pub use deviation::deviation_plot;

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// Drawing or encoding the PNG failed.
    #[error("{file}: {reason}")]
    Draw {
        /// The output file.
        file: String,
        /// What plotters said.
        reason: String,
    },
    /// There is nothing to draw.
    #[error("{0}: nothing to plot")]
    NoData(&'static str),
}

const SIZE: (u32, u32) = (1600, 1100);
/// Series longer than this are thinned to every k-th sample for drawing.
const MAX_POINTS: usize = 6000;

fn fonts() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The embedded font is valid by construction; a failure would only lose the labels.
        let _ = register_font("sans-serif", FontStyle::Normal, dejavu::sans::regular());
    });
}

fn stride(n: usize) -> usize {
    n.div_ceil(MAX_POINTS).max(1)
}

fn draw_err(file: &Path) -> impl Fn(String) -> PlotError + '_ {
    move |reason| PlotError::Draw {
        file: file.display().to_string(),
        reason,
    }
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
type Chart<'a, 'b> =
    ChartContext<'a, BitMapBackend<'b>, Cartesian2d<RangedCoordf64, RangedCoordf64>>;
type DrawResult<T> =
    Result<T, DrawingAreaErrorKind<<BitMapBackend<'static> as DrawingBackend>::ErrorType>>;

/// One panel: mission time on x, `±y` on y, a caption and the mesh.
fn panel<'a, 'b>(
    area: &'a Area<'b>,
    caption: &str,
    (t0, t1): (f64, f64),
    y: f64,
) -> DrawResult<Chart<'a, 'b>> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 18))
        .margin(8)
        .x_label_area_size(32)
        .y_label_area_size(70)
        .build_cartesian_2d(t0..t1, -y..y)?;
    chart
        .configure_mesh()
        .x_desc("mission time, s")
        .light_line_style(WHITE)
        .draw()?;
    Ok(chart)
}

/// The starless intervals of a panel of half-height `y`, shaded.
fn shade_gaps(chart: &mut Chart<'_, '_>, gaps: &[StarlessInterval], y: f64) -> DrawResult<()> {
    let shade = RGBColor(255, 170, 60).mix(0.25).filled();
    chart.draw_series(gaps.iter().map(|g| {
        Rectangle::new(
            [(g.start.as_secs_f64(), -y), (g.end.as_secs_f64(), y)],
            shade,
        )
    }))?;
    Ok(())
}

fn legend<'a, 'b: 'a, C: plotters::coord::CoordTranslate>(
    chart: &mut ChartContext<'a, BitMapBackend<'b>, C>,
) -> DrawResult<()> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
}

/// Draws the per-axis attitude errors of `estimates` against `truth` (arcsec), with the
/// estimate's ±1σ and ±3σ bands and the `gaps` shaded, to `file`.
pub fn attitude_errors(
    file: &Path,
    title: &str,
    estimates: &[Estimate],
    truth: &[TruthSample],
    gaps: &[StarlessInterval],
) -> Result<(), PlotError> {
    fonts();
    let err = draw_err(file);
    let e = errors(estimates, truth);
    if e.is_empty() {
        return Err(PlotError::NoData(
            "no estimate has a truth sample at its epoch",
        ));
    }
    let k = stride(e.len());
    let pts: Vec<_> = e.iter().step_by(k).collect();
    let t0 = pts[0].0.as_secs_f64();
    let t1 = pts[pts.len() - 1].0.as_secs_f64().max(t0 + 1.0);
    let root = BitMapBackend::new(file, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 26))
        .map_err(|x| err(x.to_string()))?;
    let panels = root.split_evenly((3, 1));
    for (axis, (area, name)) in panels
        .iter()
        .zip(["roll (x)", "pitch (y)", "yaw (z)"])
        .enumerate()
    {
        let series: Vec<(f64, f64, f64)> = pts
            .iter()
            .map(|(t, d, s)| (t.as_secs_f64(), d[axis] / ARCSEC, s[axis] / ARCSEC))
            .collect();
        let mut extent = series
            .iter()
            .map(|&(_, d, s)| d.abs().max(3.0 * s))
            .fold(0.0_f64, f64::max);
        if !extent.is_finite() || extent <= 0.0 {
            extent = 1.0;
        }
        let y = 1.1 * extent;
        let mut chart = panel(area, &format!("{name} error, arcsec"), (t0, t1), y)
            .map_err(|x| err(x.to_string()))?;
        shade_gaps(&mut chart, gaps, y).map_err(|x| err(x.to_string()))?;
        for (n, color) in [
            (3.0, RGBColor(190, 210, 240)),
            (1.0, RGBColor(120, 160, 220)),
        ] {
            let upper = series.iter().map(|&(t, _, s)| (t, n * s));
            let lower = series.iter().rev().map(|&(t, _, s)| (t, -n * s));
            chart
                .draw_series(std::iter::once(Polygon::new(
                    upper.chain(lower).collect::<Vec<_>>(),
                    color.mix(0.6).filled(),
                )))
                .map_err(|x| err(x.to_string()))?
                .label(format!("±{n}σ"))
                .legend(move |(x, y)| {
                    Rectangle::new([(x, y - 5), (x + 16, y + 5)], color.filled())
                });
        }
        chart
            .draw_series(LineSeries::new(
                series.iter().map(|&(t, d, _)| (t, d)),
                BLACK.stroke_width(1),
            ))
            .map_err(|x| err(x.to_string()))?
            .label("error")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], BLACK));
        legend(&mut chart).map_err(|x| err(x.to_string()))?;
    }
    root.present().map_err(|x| err(x.to_string()))
}

/// Draws the scale-factor and misalignment estimates (ppm) over time with the filter target
/// `M* = I − (I + M)⁻¹` of the true calibration as dashed lines, to `file`.
pub fn calibration(
    file: &Path,
    title: &str,
    estimates: &[Estimate],
    truth: &GyroCalibration,
) -> Result<(), PlotError> {
    fonts();
    let err = draw_err(file);
    if estimates.is_empty() {
        return Err(PlotError::NoData("no estimates"));
    }
    let terms = calibration_terms(&truth.filter_target().unwrap_or_else(Matrix3::zeros));
    let k = stride(estimates.len());
    let pts: Vec<&Estimate> = estimates.iter().step_by(k).collect();
    let t0 = pts[0].time.as_secs_f64();
    let t1 = pts[pts.len() - 1].time.as_secs_f64().max(t0 + 1.0);
    let root = BitMapBackend::new(file, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 26))
        .map_err(|x| err(x.to_string()))?;
    let panels = root.split_evenly((2, 1));
    type Pick = fn(&Estimate) -> [f64; 6];
    let groups: [(&str, Vec<&str>, Pick, Vec<f64>); 2] = [
        (
            "scale factors, ppm",
            vec!["kx", "ky", "kz"],
            |e| {
                let k = e.calibration.scale_factor;
                [k.x, k.y, k.z, 0.0, 0.0, 0.0]
            },
            terms[..3].to_vec(),
        ),
        (
            "misalignments, ppm",
            vec!["mxy", "mxz", "myx", "myz", "mzx", "mzy"],
            |e| e.calibration.misalignment,
            terms[3..].to_vec(),
        ),
    ];
    for (area, (caption, names, pick, targets)) in panels.iter().zip(groups) {
        let values: Vec<(f64, [f64; 6])> = pts
            .iter()
            .map(|e| (e.time.as_secs_f64(), pick(e).map(|v| v * 1e6)))
            .collect();
        let mut extent = targets.iter().fold(0.0_f64, |a, v| a.max(v.abs() * 1e6));
        for (_, v) in &values {
            for x in v.iter().take(names.len()) {
                extent = extent.max(x.abs());
            }
        }
        let y = 1.15 * extent.max(1.0);
        let mut chart = panel(area, caption, (t0, t1), y).map_err(|x| err(x.to_string()))?;
        for (i, name) in names.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    values.iter().map(|(t, v)| (*t, v[i])),
                    color.stroke_width(2),
                ))
                .map_err(|x| err(x.to_string()))?
                .label(format!("{name} (dashed: M*)"))
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
            let target = targets[i] * 1e6;
            chart
                .draw_series(DashedLineSeries::new(
                    [(t0, target), (t1, target)],
                    8,
                    6,
                    color.stroke_width(1),
                ))
                .map_err(|x| err(x.to_string()))?;
        }
        legend(&mut chart).map_err(|x| err(x.to_string()))?;
    }
    root.present().map_err(|x| err(x.to_string()))
}

/// Draws the overlapping Allan deviations of `analyses` on log-log axes with their 1-sigma
/// confidence intervals and the fitted `σ(τ)` (dashed), to `file`.
pub fn allan_deviation(
    file: &Path,
    title: &str,
    analyses: &[crate::noise::report::AxisAnalysis],
) -> Result<(), PlotError> {
    fonts();
    let err = draw_err(file);
    let rows: Vec<_> = analyses.iter().flat_map(|a| a.allan.iter()).collect();
    if rows.is_empty() {
        return Err(PlotError::NoData("no Allan deviation (too few samples)"));
    }
    let (mut t0, mut t1, mut y0, mut y1) = (f64::MAX, 0.0_f64, f64::MAX, 0.0_f64);
    for r in &rows {
        t0 = t0.min(r.tau);
        t1 = t1.max(r.tau);
        if r.ci_low > 0.0 {
            y0 = y0.min(r.ci_low);
        }
        y1 = y1.max(r.ci_high);
    }
    if t1 <= t0 {
        t1 = t0 * 10.0;
    }
    let root = BitMapBackend::new(file, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(90)
        .build_cartesian_2d(
            (t0 / 1.5..t1 * 1.5).log_scale(),
            (y0 / 2.0..y1 * 2.0).log_scale(),
        )
        .map_err(|x| err(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("averaging time τ, s")
        .y_desc("Allan deviation of the rate, rad/s")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(|x| err(x.to_string()))?;
    for (i, a) in analyses.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        chart
            .draw_series(a.allan.iter().map(|r| {
                ErrorBar::new_vertical(
                    r.tau,
                    r.ci_low.max(y0 / 2.0),
                    r.adev,
                    r.ci_high,
                    color.filled(),
                    6,
                )
            }))
            .map_err(|x| err(x.to_string()))?
            .label(format!("{} axis", a.axis))
            .legend(move |(x, y)| Circle::new((x + 8, y), 4, color.filled()));
        let f = &a.fit;
        let model = |tau: f64| {
            (3.0 * f.angle_white_noise.value.powi(2) / (tau * tau)
                + f.angle_random_walk.value.powi(2) / tau
                + 0.4413 * f.bias_instability.map_or(0.0, |b| b.value).powi(2)
                + f.rate_random_walk.value.powi(2) * tau / 3.0)
                .sqrt()
        };
        let curve: Vec<(f64, f64)> = (0..=100)
            .map(|k| {
                let tau = t0 * (t1 / t0).powf(k as f64 / 100.0);
                (tau, model(tau))
            })
            .collect();
        chart
            .draw_series(DashedLineSeries::new(curve, 6, 4, color.stroke_width(2)))
            .map_err(|x| err(x.to_string()))?;
    }
    legend(&mut chart).map_err(|x| err(x.to_string()))?;
    root.present().map_err(|x| err(x.to_string()))
}

/// Draws the one-sided rate PSDs of `analyses` on log-log axes with the fitted levels
/// (dashed), to `file`.
pub fn power_spectrum(
    file: &Path,
    title: &str,
    analyses: &[crate::noise::report::AxisAnalysis],
    tau0: f64,
) -> Result<(), PlotError> {
    fonts();
    let err = draw_err(file);
    let (mut f0, mut f1, mut y0, mut y1) = (f64::MAX, 0.0_f64, f64::MAX, 0.0_f64);
    for a in analyses {
        for (&f, &s) in a.psd.frequency.iter().zip(&a.psd.density) {
            if s > 0.0 {
                f0 = f0.min(f);
                f1 = f1.max(f);
                y0 = y0.min(s);
                y1 = y1.max(s);
            }
        }
    }
    if f1 <= f0 {
        return Err(PlotError::NoData("no spectrum (too few samples)"));
    }
    let root = BitMapBackend::new(file, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(90)
        .build_cartesian_2d((f0..f1).log_scale(), (y0 / 2.0..y1 * 2.0).log_scale())
        .map_err(|x| err(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("frequency, Hz")
        .y_desc("one-sided PSD of the rate, (rad/s)²/Hz")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .draw()
        .map_err(|x| err(x.to_string()))?;
    for (i, a) in analyses.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let k = stride(a.psd.frequency.len());
        chart
            .draw_series(LineSeries::new(
                a.psd
                    .frequency
                    .iter()
                    .zip(&a.psd.density)
                    .step_by(k)
                    .filter(|(_, s)| **s > 0.0)
                    .map(|(&f, &s)| (f, s)),
                color.mix(0.6).stroke_width(1),
            ))
            .map_err(|x| err(x.to_string()))?
            .label(format!("{} axis", a.axis))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        let model: Vec<(f64, f64)> = (0..=200)
            .map(|j| {
                let f = f0 * (f1 / f0).powf(j as f64 / 200.0);
                let m = crate::noise::psd::psd_model(&a.psd_fit, f, tau0);
                (f, (m[0] + m[1] + m[2]).max(y0 / 2.0))
            })
            .collect();
        chart
            .draw_series(DashedLineSeries::new(model, 6, 4, color.stroke_width(2)))
            .map_err(|x| err(x.to_string()))?;
    }
    legend(&mut chart).map_err(|x| err(x.to_string()))?;
    root.present().map_err(|x| err(x.to_string()))
}

/// Mission time (s) and the attitude error about body x, y, z (arcsec) at it.
type TimedError = (f64, Vector3<f64>);

/// Draws the per-axis attitude errors (arcsec) of several estimates of one run against
/// `truth`, one line each in its own colour (named in the legend: the filters of a run side by
/// side, its quicklook against its product), with the `gaps` shaded, to `file`.
pub fn compare_errors(
    file: &Path,
    title: &str,
    runs: &[(String, Vec<Estimate>)],
    truth: &[TruthSample],
    gaps: &[StarlessInterval],
) -> Result<(), PlotError> {
    fonts();
    let err = draw_err(file);
    let series: Vec<(String, Vec<TimedError>)> = runs
        .iter()
        .map(|(name, est)| {
            let e = errors(est, truth);
            let k = stride(e.len());
            let pts = e
                .iter()
                .step_by(k)
                .map(|(t, d, _)| (t.as_secs_f64(), d / ARCSEC))
                .collect();
            (name.clone(), pts)
        })
        .collect();
    let all = || series.iter().flat_map(|(_, p)| p.iter());
    if all().next().is_none() {
        return Err(PlotError::NoData(
            "no estimate has a truth sample at its epoch",
        ));
    }
    let t0 = all().map(|p| p.0).fold(f64::INFINITY, f64::min);
    let t1 = all()
        .map(|p| p.0)
        .fold(f64::NEG_INFINITY, f64::max)
        .max(t0 + 1.0);
    let root = BitMapBackend::new(file, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 26))
        .map_err(|x| err(x.to_string()))?;
    let panels = root.split_evenly((3, 1));
    for (axis, (area, name)) in panels
        .iter()
        .zip(["roll (x)", "pitch (y)", "yaw (z)"])
        .enumerate()
    {
        let mut extent = all().map(|p| p.1[axis].abs()).fold(0.0_f64, f64::max);
        if !extent.is_finite() || extent <= 0.0 {
            extent = 1.0;
        }
        let y = 1.1 * extent;
        let mut chart = panel(area, &format!("{name} error, arcsec"), (t0, t1), y)
            .map_err(|x| err(x.to_string()))?;
        shade_gaps(&mut chart, gaps, y).map_err(|x| err(x.to_string()))?;
        for (i, (label, pts)) in series.iter().enumerate() {
            let color = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|(t, d)| (*t, d[axis])),
                    color.stroke_width(1),
                ))
                .map_err(|x| err(x.to_string()))?
                .label(label.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 16, y)], color));
        }
        legend(&mut chart).map_err(|x| err(x.to_string()))?;
    }
    root.present().map_err(|x| err(x.to_string()))
}

/// One node's resident memory over one attempt: `(mission time s, MB)`.
pub type MemorySeries = (String, u32, Vec<(f64, f64)>);

/// Draws a soak's resident memory per node (MB) over mission time, one colour per node, the
/// final attempt solid and earlier (faulted) attempts thin; the starless intervals `gaps`
/// `(start s, end s)` shaded and each fault `(mission s, label)` a red line with its label,
/// to `file`. The legend sits outside the data, on the right.
pub fn soak_memory(
    file: &Path,
    title: &str,
    series: &[MemorySeries],
    gaps: &[(f64, f64)],
    faults: &[(f64, String)],
    span_s: f64,
) -> Result<(), PlotError> {
    fonts();
    let err = draw_err(file);
    let top = series
        .iter()
        .flat_map(|(_, _, p)| p.iter().map(|q| q.1))
        .fold(0.0_f64, f64::max);
    if top <= 0.0 {
        return Err(PlotError::NoData("no memory sample"));
    }
    let last = series.iter().map(|s| s.1).max().unwrap_or(1);
    let y1 = 1.15 * top;
    let root = BitMapBackend::new(file, (1600, 900)).into_drawing_area();
    root.fill(&WHITE).map_err(|x| err(x.to_string()))?;
    let root = root
        .titled(title, ("sans-serif", 24))
        .map_err(|x| err(x.to_string()))?;
    let (plot_area, key_area) = root.split_horizontally(1360);
    let mut chart = ChartBuilder::on(&plot_area)
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..span_s.max(1.0), 0.0..y1)
        .map_err(|x| err(x.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("mission time, s")
        .y_desc("resident memory, MB")
        .light_line_style(WHITE)
        .draw()
        .map_err(|x| err(x.to_string()))?;
    let shade = RGBColor(255, 170, 60).mix(0.25).filled();
    chart
        .draw_series(
            gaps.iter()
                .map(|&(a, b)| Rectangle::new([(a, 0.0), (b, y1)], shade)),
        )
        .map_err(|x| err(x.to_string()))?;
    let mut names: Vec<&str> = series.iter().map(|s| s.0.as_str()).collect();
    names.sort_unstable();
    names.dedup();
    for (node, attempt, pts) in series {
        let i = names.iter().position(|n| n == node).unwrap_or(0);
        let color = Palette99::pick(i).to_rgba();
        let width = if *attempt == last { 2 } else { 1 };
        let k = stride(pts.len());
        chart
            .draw_series(LineSeries::new(
                pts.iter().step_by(k).copied(),
                color
                    .mix(if *attempt == last { 1.0 } else { 0.45 })
                    .stroke_width(width),
            ))
            .map_err(|x| err(x.to_string()))?;
    }
    let red = RGBColor(200, 0, 0);
    for (i, (t, label)) in faults.iter().enumerate() {
        // Staggered, so that the labels of faults close in time do not overprint.
        let y = (0.97 - 0.035 * (i % 5) as f64) * y1;
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(*t, 0.0), (*t, y1)],
                red.stroke_width(1),
            )))
            .map_err(|x| err(x.to_string()))?;
        chart
            .draw_series(std::iter::once(Text::new(
                label.clone(),
                (*t, y),
                ("sans-serif", 13).into_font().color(&red),
            )))
            .map_err(|x| err(x.to_string()))?;
    }
    // The legend on its own area, so it never covers a line.
    let mut key = ChartBuilder::on(&key_area)
        .margin(12)
        .build_cartesian_2d(0.0..1.0, 0.0..1.0)
        .map_err(|x| err(x.to_string()))?;
    for (i, n) in names.iter().enumerate() {
        let color = Palette99::pick(i).to_rgba();
        let y = 0.95 - 0.05 * i as f64;
        key.draw_series(std::iter::once(PathElement::new(
            vec![(0.02, y), (0.15, y)],
            color.stroke_width(2),
        )))
        .map_err(|x| err(x.to_string()))?;
        key.draw_series(std::iter::once(Text::new(
            n.to_string(),
            (0.2, y + 0.012),
            ("sans-serif", 16),
        )))
        .map_err(|x| err(x.to_string()))?;
    }
    let notes = [
        ("starless interval", RGBColor(255, 170, 60).mix(0.5)),
        ("fault injected", red.mix(1.0)),
    ];
    for (j, (text, color)) in notes.iter().enumerate() {
        let y = 0.90 - 0.05 * (names.len() + j) as f64;
        key.draw_series(std::iter::once(Rectangle::new(
            [(0.02, y - 0.01), (0.15, y + 0.01)],
            color.filled(),
        )))
        .map_err(|x| err(x.to_string()))?;
        key.draw_series(std::iter::once(Text::new(
            text.to_string(),
            (0.2, y + 0.012),
            ("sans-serif", 16),
        )))
        .map_err(|x| err(x.to_string()))?;
    }
    root.present().map_err(|x| err(x.to_string()))
}

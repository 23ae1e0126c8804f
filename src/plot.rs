//! PNG plots of a run: attitude errors with their 1σ/3σ bands and the starless intervals
//! shaded, and the calibration estimates against the filter target M*.
//!
//! People read such runs by looking; `padstream plot` writes these pictures. Fonts are
//! embedded (DejaVu Sans), so nothing is needed from the system.

use std::path::Path;
use std::sync::Once;

use nalgebra::Matrix3;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;
use plotters::style::{FontStyle, register_font};

use crate::estimators::Estimate;
use crate::gyro_model::{GyroCalibration, calibration_terms};
use crate::metrics::errors;
use crate::telemetry::{StarlessInterval, TruthSample};
use crate::units::ARCSEC;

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
    #[error("no estimate has a truth sample at its epoch")]
    NoData,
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

fn legend<'a, 'b: 'a>(chart: &mut Chart<'a, 'b>) -> DrawResult<()> {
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
        return Err(PlotError::NoData);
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
        let shade = RGBColor(255, 170, 60).mix(0.25).filled();
        chart
            .draw_series(gaps.iter().map(|g| {
                Rectangle::new(
                    [(g.start.as_secs_f64(), -y), (g.end.as_secs_f64(), y)],
                    shade,
                )
            }))
            .map_err(|x| err(x.to_string()))?;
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
        return Err(PlotError::NoData);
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

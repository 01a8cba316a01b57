//! SVG figures of the way people in this field read a filter: the trajectory, each parameter with
//! its +-2 sigma band against the truth, and NEES / NIS against their chi-square bounds.

use crate::lecture::Run;
use estimator_core::consistency::chi2_interval;
use plotters::prelude::*;
use std::path::Path;

/// Any plotting failure, as text.
pub type PlotResult = Result<(), Box<dyn std::error::Error>>;

const COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
];

fn color(i: usize) -> RGBColor {
    COLORS[i % COLORS.len()]
}

fn range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let span = (hi - lo).max(1e-9);
    (lo - pad * span, hi + pad * span)
}

/// A line with a legend entry.
fn legend_line(c: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
}

/// The true path, each filter's estimate and the landmarks, in the plane.
pub fn trajectory(path: &Path, truth: &[(f64, f64)], runs: &[Run], landmarks: &[(f64, f64)]) -> PlotResult {
    let root = SVGBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let all = || truth.iter().chain(landmarks.iter());
    let (x0, x1) = range(all().map(|p| p.0), 0.05);
    let (y0, y1) = range(all().map(|p| p.1), 0.05);
    let mut chart = ChartBuilder::on(&root)
        .caption("Trajectory: truth, estimates and landmarks", ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw()?;
    chart
        .draw_series(LineSeries::new(truth.iter().copied(), BLACK.stroke_width(2)))?
        .label("truth")
        .legend(legend_line(BLACK));
    for (i, run) in runs.iter().enumerate() {
        let c = color(i);
        let points = run.estimates.iter().map(|e| (e[0], e[1]));
        chart.draw_series(LineSeries::new(points, c.stroke_width(1)))?.label(run.case.label()).legend(legend_line(c));
    }
    chart
        .draw_series(landmarks.iter().map(|&p| TriangleMarker::new(p, 7, RED.filled())))?
        .label("landmarks")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 5, RED.filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// One panel per parameter: the estimate of every run that estimates it, its +-2 sigma band, and the truth.
/// `params` lists (component name, axis label, scale from SI to the axis unit).
pub fn parameters(path: &Path, runs: &[Run], params: &[(&str, &str, f64)]) -> PlotResult {
    let root = SVGBackend::new(path, (1000, 380 * params.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let panels = root.split_evenly((params.len().max(1), 1));
    for (panel, &(name, label, scale)) in panels.iter().zip(params) {
        let with: Vec<(usize, &Run, usize)> = runs
            .iter()
            .enumerate()
            .filter_map(|(i, r)| r.names.iter().position(|n| *n == name).map(|j| (i, r, j)))
            .collect();
        let t1 = runs.iter().filter_map(|r| r.times.last()).fold(1.0f64, |a, &b| a.max(b));
        // The prior band would flatten everything: scale the axis to the band after the first 5 %.
        let values = with.iter().flat_map(|&(_, r, j)| {
            r.times
                .iter()
                .zip(r.estimates.iter().zip(&r.sigmas).zip(&r.truths))
                .filter(move |(t, _)| **t > 0.05 * t1)
                .flat_map(move |(_, ((e, s), t))| {
                    [(e[j] - 2.0 * s[j]) * scale, (e[j] + 2.0 * s[j]) * scale, t[j] * scale]
                })
        });
        let (y0, y1) = range(values, 0.05);
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("Estimate of {name} with its +-2 sigma band"), ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..t1, y0..y1)?;
        chart.configure_mesh().x_desc("time [s]").y_desc(label).draw()?;
        for &(i, run, j) in &with {
            let c = color(i);
            let mut band: Vec<(f64, f64)> = run
                .times
                .iter()
                .zip(&run.estimates)
                .zip(&run.sigmas)
                .map(|((t, e), s)| (*t, (e[j] + 2.0 * s[j]) * scale))
                .collect();
            band.extend(
                run.times
                    .iter()
                    .zip(&run.estimates)
                    .zip(&run.sigmas)
                    .rev()
                    .map(|((t, e), s)| (*t, (e[j] - 2.0 * s[j]) * scale)),
            );
            chart.draw_series(std::iter::once(Polygon::new(band, c.mix(0.15).filled())))?;
            let est = run.times.iter().zip(&run.estimates).map(|(t, e)| (*t, e[j] * scale));
            chart.draw_series(LineSeries::new(est, c.stroke_width(2)))?.label(run.case.label()).legend(legend_line(c));
        }
        if let Some(&(_, run, j)) = with.first() {
            let truth = run.times.iter().zip(&run.truths).map(|(t, v)| (*t, v[j] * scale));
            chart.draw_series(LineSeries::new(truth, BLACK.stroke_width(2)))?.label("truth").legend(legend_line(BLACK));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

/// NEES of every run (each against the 95 % bounds of its own dimension) and NIS against the
/// bounds of `nis_dim` degrees of freedom, on log scales.
pub fn consistency(path: &Path, runs: &[Run], nis_dim: usize) -> PlotResult {
    let root = SVGBackend::new(path, (1000, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let (top, bottom) = root.split_vertically(400);
    let t1 = runs.iter().filter_map(|r| r.times.last()).fold(1.0f64, |a, &b| a.max(b));
    let floor = 1e-3;
    let nees_max = runs.iter().flat_map(|r| r.nees.iter().copied()).filter(|v| v.is_finite()).fold(10.0f64, f64::max);
    let mut chart = ChartBuilder::on(&top)
        .caption("NEES against the 95 % chi-square bounds of each filter's dimension", ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t1, (floor..nees_max * 2.0).log_scale())?;
    chart.configure_mesh().x_desc("time [s]").y_desc("NEES").draw()?;
    for (i, run) in runs.iter().enumerate() {
        let c = color(i);
        let pts = run.times.iter().zip(&run.nees).filter(|(_, v)| v.is_finite()).map(|(t, v)| (*t, v.max(floor)));
        chart.draw_series(LineSeries::new(pts, c.stroke_width(1)))?.label(run.case.label()).legend(legend_line(c));
        let (lo, hi) = chi2_interval(run.names.len() as f64, 1.0, 0.95);
        for bound in [lo, hi] {
            chart.draw_series(LineSeries::new([(0.0, bound), (t1, bound)], c.mix(0.6).stroke_width(1)))?;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;

    let nis_max =
        runs.iter().flat_map(|r| r.nis.iter().map(|n| n.1)).filter(|v| v.is_finite()).fold(10.0f64, f64::max).min(1e6);
    let mut chart = ChartBuilder::on(&bottom)
        .caption(
            format!("NIS of the lidar updates against the 95 % chi-square bounds ({nis_dim} dof)"),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t1, (floor..nis_max * 2.0).log_scale())?;
    chart.configure_mesh().x_desc("time [s]").y_desc("NIS").draw()?;
    for (i, run) in runs.iter().enumerate() {
        let c = color(i);
        chart
            .draw_series(
                run.nis.iter().filter(|n| n.2).map(|&(t, v, _)| Circle::new((t, v.max(floor)), 1, c.filled())),
            )?
            .label(run.case.label())
            .legend(move |(x, y)| Circle::new((x + 10, y), 3, c.filled()));
    }
    let (lo, hi) = chi2_interval(nis_dim as f64, 1.0, 0.95);
    for bound in [lo, hi] {
        chart.draw_series(LineSeries::new([(0.0, bound), (t1, bound)], BLACK.stroke_width(2)))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

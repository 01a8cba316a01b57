//! The lecture's figures: the trajectory, each parameter with its +-2 sigma band against the truth
//! (drawn by `estimator-plots`), and NEES / NIS against their chi-square bounds.

use crate::lecture::Run;
use estimator_core::consistency::chi2_interval;
pub use estimator_plots::PlotResult;
use estimator_plots::{BandSeries, Panel, PathSeries, color, legend_line};
use plotters::prelude::*;
use std::path::Path;

/// The true path, each filter's estimate and the landmarks, in the plane.
pub fn trajectory(path: &Path, truth: &[(f64, f64)], runs: &[Run], landmarks: &[(f64, f64)]) -> PlotResult {
    let mut paths = vec![PathSeries { label: "truth", points: truth.to_vec(), color: None }];
    paths.extend(runs.iter().enumerate().map(|(i, run)| PathSeries {
        label: run.case.label(),
        points: run.estimates.iter().map(|e| (e[0], e[1])).collect(),
        color: Some(i),
    }));
    estimator_plots::trajectory(path, "Trajectory: truth, estimates and landmarks", &paths, landmarks)
}

/// One panel per parameter: the estimate of every run that estimates it, its +-2 sigma band, and the truth.
/// `params` lists (component name, axis label, scale from SI to the axis unit).
pub fn parameters(path: &Path, runs: &[Run], params: &[(&str, &str, f64)]) -> PlotResult {
    let panels: Vec<Panel> = params
        .iter()
        .map(|&(name, label, scale)| {
            let with: Vec<(usize, &Run, usize)> = runs
                .iter()
                .enumerate()
                .filter_map(|(i, r)| r.names.iter().position(|n| *n == name).map(|j| (i, r, j)))
                .collect();
            let series = with
                .iter()
                .map(|&(i, run, j)| BandSeries {
                    label: run.case.label(),
                    times: &run.times,
                    estimates: run.estimates.iter().map(|e| e[j] * scale).collect(),
                    sigmas: run.sigmas.iter().map(|s| s[j] * scale).collect(),
                    color: i,
                })
                .collect();
            let reference = with.first().map(|&(_, run, j)| {
                ("truth".to_string(), run.times.iter().zip(&run.truths).map(|(t, v)| (*t, v[j] * scale)).collect())
            });
            Panel {
                title: format!("Estimate of {name} with its +-2 sigma band"),
                y_label: label.to_string(),
                series,
                reference,
            }
        })
        .collect();
    estimator_plots::bands(path, &panels)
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
    let caption = "NEES against the 95 % chi-square bounds of each filter's dimension";
    let mut chart = log_chart(&top, caption, "NEES", t1, floor, nees_max)?;
    for (i, run) in runs.iter().enumerate() {
        let c = color(i);
        let pts = run.times.iter().zip(&run.nees).filter(|(_, v)| v.is_finite()).map(|(t, v)| (*t, v.max(floor)));
        chart.draw_series(LineSeries::new(pts, c.stroke_width(1)))?.label(run.case.label()).legend(legend_line(c));
        let (lo, hi) = chi2_interval(run.names.len() as f64, 1.0, 0.95);
        for bound in [lo, hi] {
            chart.draw_series(LineSeries::new([(0.0, bound), (t1, bound)], c.mix(0.6).stroke_width(1)))?;
        }
    }
    draw_legend(&mut chart)?;

    let nis_max =
        runs.iter().flat_map(|r| r.nis.iter().map(|n| n.1)).filter(|v| v.is_finite()).fold(10.0f64, f64::max).min(1e6);
    let caption = format!("NIS of the accepted lidar updates against the 95 % chi-square bounds ({nis_dim} dof)");
    let mut chart = log_chart(&bottom, &caption, "NIS", t1, floor, nis_max)?;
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
    draw_legend(&mut chart)?;
    root.present()?;
    Ok(())
}

type LogChart<'a, 'b> =
    ChartContext<'a, SVGBackend<'b>, Cartesian2d<plotters::coord::types::RangedCoordf64, LogCoord<f64>>>;

/// Time on x, a positive quantity on a log y axis from `floor` to twice `max`.
fn log_chart<'a, 'b>(
    area: &'a DrawingArea<SVGBackend<'b>, plotters::coord::Shift>,
    caption: &str,
    y_label: &str,
    t1: f64,
    floor: f64,
    max: f64,
) -> Result<LogChart<'a, 'b>, Box<dyn std::error::Error>> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t1, (floor..max * 2.0).log_scale())?;
    chart.configure_mesh().x_desc("time [s]").y_desc(y_label).draw()?;
    Ok(chart)
}

fn draw_legend<'a, 'b: 'a>(chart: &mut LogChart<'a, 'b>) -> PlotResult {
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

//! The estimates CSV and the plots of a run.

use crate::run::RunResult;
use plotters::prelude::*;
use std::io::Write;
use std::path::Path;

/// Writes `time,event,<state>...,sigma_<state>...,landmark,nis,gate`: one `predict` row per
/// snapshot and one `update` row per measurement, with its NIS and gate decision.
pub fn write_estimates(path: &Path, r: &RunResult) -> std::io::Result<()> {
    let mut out = std::io::BufWriter::new(std::fs::File::create(path)?);
    let sigmas: Vec<String> = r.names.iter().map(|n| format!("sigma_{n}")).collect();
    writeln!(out, "time,event,{},{},landmark,nis,gate", r.names.join(","), sigmas.join(","))?;
    for row in &r.rows {
        let values: Vec<String> = row.values.iter().chain(&row.sigmas).map(|v| format!("{v:.9}")).collect();
        let (event, update) = match row.update {
            Some((landmark, nis, accepted)) => {
                ("update", format!("{landmark},{nis:.6},{}", if accepted { "accepted" } else { "rejected" }))
            }
            None => ("predict", ",,".to_string()),
        };
        writeln!(out, "{:.6},{event},{},{update}", row.t, values.join(","))?;
    }
    out.flush()
}

type PlotResult = Result<(), Box<dyn std::error::Error>>;

fn bounds(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) =
        values.filter(|v| v.is_finite()).fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = 0.05 * (hi - lo).max(1e-9);
    (lo - pad, hi + pad)
}

/// The estimated path against the ground truth, with the landmarks.
pub fn plot_trajectory(path: &Path, r: &RunResult, landmarks: &[(f64, f64)], title: &str) -> PlotResult {
    let root = SVGBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let xs = r.track.iter().flat_map(|(e, g)| [e.0, g.0]).chain(landmarks.iter().map(|l| l.0));
    let ys = r.track.iter().flat_map(|(e, g)| [e.1, g.1]).chain(landmarks.iter().map(|l| l.1));
    let ((x0, x1), (y0, y1)) = (bounds(xs), bounds(ys));
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw()?;
    let legend = |c: RGBColor| move |(x, y): (i32, i32)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2));
    chart
        .draw_series(LineSeries::new(r.track.iter().map(|t| t.1), BLACK.stroke_width(2)))?
        .label("ground truth (Vicon)")
        .legend(legend(BLACK));
    let blue = RGBColor(31, 119, 180);
    chart
        .draw_series(LineSeries::new(r.track.iter().map(|t| t.0), blue.stroke_width(1)))?
        .label(format!("{} EKF", r.filter.name()))
        .legend(legend(blue));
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

/// One panel per series: estimate with its +-2 sigma band over time, and an optional reference line.
pub struct Panel<'a> {
    pub title: String,
    pub y_label: String,
    pub times: &'a [f64],
    pub estimates: Vec<f64>,
    pub sigmas: Vec<f64>,
    pub reference: Option<(f64, String)>,
}

/// Plots parameter estimates with +-2 sigma bands, one panel each.
pub fn plot_parameters(path: &Path, panels: &[Panel]) -> PlotResult {
    let root = SVGBackend::new(path, (1000, 360 * panels.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    let areas = root.split_evenly((panels.len().max(1), 1));
    let blue = RGBColor(31, 119, 180);
    for (area, p) in areas.iter().zip(panels) {
        let (t0, t1) = (p.times.first().copied().unwrap_or(0.0), p.times.last().copied().unwrap_or(1.0).max(1e-9));
        // Skip the first 5 % (the prior's band) when scaling the axis.
        let settled = |i: &usize| p.times[*i] >= t0 + 0.05 * (t1 - t0);
        let values = (0..p.times.len())
            .filter(settled)
            .flat_map(|i| [p.estimates[i] - 2.0 * p.sigmas[i], p.estimates[i] + 2.0 * p.sigmas[i]])
            .chain(p.reference.iter().map(|r| r.0));
        let (y0, y1) = bounds(values);
        let mut chart = ChartBuilder::on(area)
            .caption(&p.title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..(t1 - t0), y0..y1)?;
        chart.configure_mesh().x_desc("time since start [s]").y_desc(&p.y_label).draw()?;
        let mut band: Vec<(f64, f64)> =
            (0..p.times.len()).map(|i| (p.times[i] - t0, p.estimates[i] + 2.0 * p.sigmas[i])).collect();
        band.extend((0..p.times.len()).rev().map(|i| (p.times[i] - t0, p.estimates[i] - 2.0 * p.sigmas[i])));
        chart
            .draw_series(std::iter::once(Polygon::new(band, blue.mix(0.2).filled())))?
            .label("+-2 sigma")
            .legend(move |(x, y)| Rectangle::new([(x, y - 4), (x + 20, y + 4)], blue.mix(0.2).filled()));
        let line = (0..p.times.len()).map(|i| (p.times[i] - t0, p.estimates[i]));
        chart
            .draw_series(LineSeries::new(line, blue.stroke_width(2)))?
            .label("estimate")
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], blue.stroke_width(2)));
        if let Some((value, label)) = &p.reference {
            chart
                .draw_series(LineSeries::new([(0.0, *value), (t1 - t0, *value)], BLACK.stroke_width(2)))?
                .label(label.as_str())
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()?;
    }
    root.present()?;
    Ok(())
}

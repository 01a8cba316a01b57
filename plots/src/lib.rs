//! SVG figures the way people in this field read a filter: paths in the plane against the truth and
//! landmarks, and estimates over time with their +-2 sigma bands against a reference. Plain data in,
//! so both the lecture's examples and the log runner draw with the same code.

use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// Any plotting failure.
pub type PlotResult = Result<(), Box<dyn std::error::Error>>;

const COLORS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
];

/// The `i`-th colour of the palette; black is the truth's.
pub fn color(i: usize) -> RGBColor {
    COLORS[i % COLORS.len()]
}

/// The largest magnitude an axis reaches: beyond it the span of two values could overflow, and
/// the plotting library would spin computing its key points.
pub const AXIS_LIMIT: f64 = 1e150;

/// The range of the finite values, clamped to +-[`AXIS_LIMIT`] and padded by `pad` of its span on
/// each side; always finite, with a nonzero span.
pub fn padded_range(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .map(|v| v.clamp(-AXIS_LIMIT, AXIS_LIMIT))
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| (l.min(v), h.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    // A span too small to show next to the values' magnitude (a constant at 1e6) still gets width.
    let span = (hi - lo).max(1e-9 * lo.abs().max(hi.abs())).max(1e-9);
    (lo - pad * span, hi + pad * span)
}

/// A legend entry drawn as a short line.
pub fn legend_line(c: RGBColor) -> impl Fn((i32, i32)) -> PathElement<(i32, i32)> {
    move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
}

/// One path in the plane.
pub struct PathSeries<'a> {
    pub label: &'a str,
    pub points: Vec<(f64, f64)>,
    /// Palette index; `None` draws the truth in black.
    pub color: Option<usize>,
}

/// Paths in the plane (the truth and each estimate) with the landmarks, axes in metres.
pub fn trajectory(path: &Path, title: &str, paths: &[PathSeries], landmarks: &[(f64, f64)]) -> PlotResult {
    let root = SVGBackend::new(path, (900, 800)).into_drawing_area();
    root.fill(&WHITE)?;
    let all = || paths.iter().flat_map(|p| p.points.iter()).chain(landmarks.iter());
    let (x0, x1) = padded_range(all().map(|p| p.0), 0.05);
    let (y0, y1) = padded_range(all().map(|p| p.1), 0.05);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(x0..x1, y0..y1)?;
    chart.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw()?;
    for p in paths {
        let (c, width) = p.color.map_or((BLACK, 2), |i| (color(i), 1));
        chart
            .draw_series(LineSeries::new(p.points.iter().copied(), c.stroke_width(width)))?
            .label(p.label)
            .legend(legend_line(c));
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

/// An estimate over time with its standard deviation.
pub struct BandSeries<'a> {
    pub label: &'a str,
    pub times: &'a [f64],
    pub estimates: Vec<f64>,
    pub sigmas: Vec<f64>,
    pub color: usize,
}

/// One panel: estimates with +-2 sigma bands and, optionally, the truth or a reference over time.
pub struct Panel<'a> {
    pub title: String,
    pub y_label: String,
    pub series: Vec<BandSeries<'a>>,
    /// Label and (time, value) points of the reference line.
    pub reference: Option<(String, Vec<(f64, f64)>)>,
}

/// Stacks the panels vertically in one SVG; times are shifted to start at zero.
pub fn bands(path: &Path, panels: &[Panel]) -> PlotResult {
    let root = SVGBackend::new(path, (1000, 380 * panels.len().max(1) as u32)).into_drawing_area();
    root.fill(&WHITE)?;
    for (area, panel) in root.split_evenly((panels.len().max(1), 1)).iter().zip(panels) {
        draw_panel(area, panel)?;
    }
    root.present()?;
    Ok(())
}

fn draw_panel(area: &DrawingArea<SVGBackend, Shift>, p: &Panel) -> PlotResult {
    let times = || p.series.iter().flat_map(|s| s.times.iter().copied());
    let t0 = times().fold(f64::INFINITY, f64::min);
    let t0 = if t0.is_finite() { t0 } else { 0.0 };
    let t1 = times().fold(t0 + 1e-9, f64::max);
    // The prior's band would flatten everything: scale the axis to the bands after the first 5 %.
    let settled = t0 + 0.05 * (t1 - t0);
    let values = p
        .series
        .iter()
        .flat_map(|s| {
            (0..s.times.len())
                .filter(move |&i| s.times[i] >= settled)
                .flat_map(move |i| [s.estimates[i] - 2.0 * s.sigmas[i], s.estimates[i] + 2.0 * s.sigmas[i]])
        })
        .chain(p.reference.iter().flat_map(|r| r.1.iter().map(|v| v.1)));
    let (y0, y1) = padded_range(values, 0.05);
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(80)
        .build_cartesian_2d(0.0..(t1 - t0), y0..y1)?;
    chart.configure_mesh().x_desc("time [s]").y_desc(&p.y_label).draw()?;
    for s in &p.series {
        let c = color(s.color);
        let n = s.times.len().min(s.estimates.len()).min(s.sigmas.len());
        let mut band: Vec<(f64, f64)> = (0..n).map(|i| (s.times[i] - t0, s.estimates[i] + 2.0 * s.sigmas[i])).collect();
        band.extend((0..n).rev().map(|i| (s.times[i] - t0, s.estimates[i] - 2.0 * s.sigmas[i])));
        chart.draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))?;
        let line = (0..n).map(|i| (s.times[i] - t0, s.estimates[i]));
        chart
            .draw_series(LineSeries::new(line, c.stroke_width(2)))?
            .label(format!("{} (band: +-2 sigma)", s.label))
            .legend(legend_line(c));
    }
    if let Some((label, points)) = &p.reference {
        let line = points.iter().map(|&(t, v)| (t - t0, v));
        chart
            .draw_series(LineSeries::new(line, BLACK.stroke_width(2)))?
            .label(label.as_str())
            .legend(legend_line(BLACK));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_are_finite_whatever_the_data() {
        assert_eq!(padded_range([f64::NAN, f64::INFINITY].into_iter(), 0.1), (0.0, 1.0));
        let (lo, hi) = padded_range([-1e308, 1e308, 0.0].into_iter(), 0.05);
        assert!(lo.is_finite() && hi.is_finite() && lo < -1e149 && hi > 1e149, "{lo} {hi}");
        let (lo, hi) = padded_range([2.0, 4.0].into_iter(), 0.5);
        assert_eq!((lo, hi), (1.0, 5.0));
        let (lo, hi) = padded_range([1e6, 1e6].into_iter(), 0.05);
        assert!(lo < 1e6 && hi > 1e6 && hi - lo < 1.0, "{lo} {hi}");
    }

    /// Landmarks at +-1e308 made the plot spin forever; now it is drawn in bounded time.
    #[test]
    fn a_trajectory_with_absurd_landmarks_is_drawn() {
        let path = std::env::temp_dir().join(format!("plots-absurd-{}.svg", std::process::id()));
        let (tx, rx) = std::sync::mpsc::channel();
        let p = path.clone();
        std::thread::spawn(move || {
            let paths = [PathSeries { label: "path", points: vec![(0.0, 0.0), (1.0, 1.0)], color: Some(0) }];
            let _ = tx.send(trajectory(&p, "absurd", &paths, &[(1e308, -1e308), (-1e308, 1e308)]).is_ok());
        });
        let drawn = rx.recv_timeout(std::time::Duration::from_secs(60)).expect("the plot hangs");
        assert!(drawn);
        std::fs::remove_file(path).ok();
    }
}

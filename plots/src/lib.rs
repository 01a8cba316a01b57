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
    /// The legend's entry.
    pub label: &'a str,
    /// The path's (x, y) points, in order.
    pub points: Vec<(f64, f64)>,
    /// Palette index; `None` draws the truth in black.
    pub color: Option<usize>,
}

/// A rectangle of the plane: `(x0, x1, y0, y1)`.
type Area = (f64, f64, f64, f64);

fn inside(a: Area, (x, y): (f64, f64)) -> bool {
    a.0 <= x && x <= a.1 && a.2 <= y && y <= a.3
}

/// The part of the segment p-q inside `a` (Liang-Barsky), or `None`.
fn clip_segment(a: Area, p: (f64, f64), q: (f64, f64)) -> Option<((f64, f64), (f64, f64))> {
    if ![p.0, p.1, q.0, q.1].iter().all(|v| v.is_finite()) {
        return None;
    }
    // Differences of huge values overflow: halve both ends into range first (the line is the same).
    let (dx, dy) = (q.0 - p.0, q.1 - p.1);
    if !(dx.is_finite() && dy.is_finite()) {
        let mid = (p.0 / 2.0 + q.0 / 2.0, p.1 / 2.0 + q.1 / 2.0);
        return match (clip_segment(a, p, mid), clip_segment(a, mid, q)) {
            (Some((s, _)), Some((_, e))) => Some((s, e)),
            (Some(s), None) | (None, Some(s)) => Some(s),
            (None, None) => None,
        };
    }
    let (mut t0, mut t1) = (0.0_f64, 1.0_f64);
    for (den, num) in [(-dx, p.0 - a.0), (dx, a.1 - p.0), (-dy, p.1 - a.2), (dy, a.3 - p.1)] {
        if den == 0.0 {
            if num < 0.0 {
                return None;
            }
        } else {
            let t = num / den;
            if den < 0.0 {
                t0 = t0.max(t);
            } else {
                t1 = t1.min(t);
            }
        }
    }
    if t0 > t1 {
        return None;
    }
    let at = |t: f64| {
        if t == 0.0 {
            p
        } else if t == 1.0 {
            q
        } else {
            (p.0 + t * dx, p.1 + t * dy)
        }
    };
    Some((at(t0), at(t1)))
}

/// The pieces of a polyline inside `a`: the line is cut at the edge, never drawn to a point far
/// outside (which the plotting library maps to pixels that overflow).
fn clip_polyline(a: Area, points: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
    let mut pieces: Vec<Vec<(f64, f64)>> = Vec::new();
    let mut current: Vec<(f64, f64)> = Vec::new();
    if let [only] = points
        && inside(a, *only)
    {
        return vec![vec![*only]];
    }
    for w in points.windows(2) {
        match clip_segment(a, w[0], w[1]) {
            Some((s, e)) => {
                if current.last() != Some(&s) {
                    if current.len() > 1 {
                        pieces.push(std::mem::take(&mut current));
                    }
                    current.clear();
                    current.push(s);
                }
                current.push(e);
            }
            None => {
                if current.len() > 1 {
                    pieces.push(std::mem::take(&mut current));
                }
                current.clear();
            }
        }
    }
    if current.len() > 1 {
        pieces.push(current);
    }
    pieces
}

/// The median of finite values (sorted in place).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// The range of the plausible values on one axis: within 100 times the 90th-percentile distance
/// from the median (so a tenth of the values may be absurd), or `floor`, of the median.
fn plausible_range(values: &[f64], floor: f64) -> Option<(f64, f64)> {
    let mut v: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let m = median(&mut v);
    let mut d: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
    d.sort_by(f64::total_cmp);
    let spread = d[(d.len() - 1) * 9 / 10];
    let allow = (100.0 * spread).max(floor);
    let kept = v.iter().filter(|x| (*x - m).abs() <= allow);
    let (lo, hi) = kept.fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &x| (l.min(x), h.max(x)));
    Some((lo, hi))
}

/// What a trajectory figure shows: its area and what lies beyond it.
struct TrajectoryArea {
    area: Area,
    landmarks_left_out: usize,
    points_left_out: usize,
}

/// The area of a trajectory figure, from finite, plausible data: the truth's path (or, without a
/// truth, the estimates' plausible points), grown to take the landmarks and estimates within five
/// times its size (at least 10 m) of it. What lies beyond is left out and counted.
fn trajectory_area(paths: &[PathSeries], landmarks: &[(f64, f64)]) -> TrajectoryArea {
    const FLOOR: f64 = 10.0;
    let truth: Vec<(f64, f64)> = paths.iter().filter(|p| p.color.is_none()).flat_map(|p| p.points.clone()).collect();
    let all: Vec<(f64, f64)> = paths.iter().flat_map(|p| p.points.iter().copied()).collect();
    let base = [&truth, &all, &landmarks.to_vec()].into_iter().find_map(|pts| {
        let finite: Vec<(f64, f64)> = pts.iter().copied().filter(|p| p.0.is_finite() && p.1.is_finite()).collect();
        let xs: Vec<f64> = finite.iter().map(|p| p.0).collect();
        let ys: Vec<f64> = finite.iter().map(|p| p.1).collect();
        Some((plausible_range(&xs, FLOOR)?, plausible_range(&ys, FLOOR)?))
    });
    let Some(((x0, x1), (y0, y1))) = base else {
        return TrajectoryArea { area: (0.0, 1.0, 0.0, 1.0), landmarks_left_out: landmarks.len(), points_left_out: 0 };
    };
    let margin = (5.0 * (x1 - x0).max(y1 - y0)).max(FLOOR);
    let grown = (x0 - margin, x1 + margin, y0 - margin, y1 + margin);
    let mut area = (x0, x1, y0, y1);
    let mut take = |p: &(f64, f64)| {
        let ok = inside(grown, *p);
        if ok {
            area = (area.0.min(p.0), area.1.max(p.0), area.2.min(p.1), area.3.max(p.1));
        }
        ok
    };
    let landmarks_left_out = landmarks.iter().filter(|p| !take(p)).count();
    let points_left_out = all.iter().filter(|p| !take(p)).count();
    let (xa, xb) = padded_range([area.0, area.1].into_iter(), 0.05);
    let (ya, yb) = padded_range([area.2, area.3].into_iter(), 0.05);
    TrajectoryArea { area: (xa, xb, ya, yb), landmarks_left_out, points_left_out }
}

/// Paths in the plane (the truth and each estimate) with the landmarks, axes in metres, as SVG
/// text. The area is chosen from plausible data; landmarks and path points far beyond it are left
/// out (paths are cut at the edge), and the caption says how many.
pub fn trajectory_svg(
    title: &str,
    paths: &[PathSeries],
    landmarks: &[(f64, f64)],
) -> Result<String, Box<dyn std::error::Error>> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (900, 800)).into_drawing_area();
        draw_trajectory(&root, title, paths, landmarks)?;
        root.present()?;
    }
    Ok(text)
}

/// [`trajectory_svg`] written to `path`.
pub fn trajectory(path: &Path, title: &str, paths: &[PathSeries], landmarks: &[(f64, f64)]) -> PlotResult {
    std::fs::write(path, trajectory_svg(title, paths, landmarks)?)?;
    Ok(())
}

fn draw_trajectory(
    root: &DrawingArea<SVGBackend, Shift>,
    title: &str,
    paths: &[PathSeries],
    landmarks: &[(f64, f64)],
) -> PlotResult {
    root.fill(&WHITE)?;
    let TrajectoryArea { area, landmarks_left_out, points_left_out } = trajectory_area(paths, landmarks);
    let mut left_out = Vec::new();
    if landmarks_left_out > 0 {
        left_out.push(format!("{landmarks_left_out} landmark(s)"));
    }
    if points_left_out > 0 {
        left_out.push(format!("{points_left_out} path point(s)"));
    }
    let caption = if left_out.is_empty() {
        title.to_string()
    } else {
        format!("{title} (left out, far beyond this area: {})", left_out.join(", "))
    };
    let mut chart = ChartBuilder::on(root)
        .caption(caption, ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(area.0..area.1, area.2..area.3)?;
    chart.configure_mesh().x_desc("x [m]").y_desc("y [m]").draw()?;
    for p in paths {
        let (c, width) = p.color.map_or((BLACK, 2), |i| (color(i), 1));
        let pieces = clip_polyline(area, &p.points);
        let series =
            chart.draw_series(pieces.into_iter().map(|piece| PathElement::new(piece, c.stroke_width(width))))?;
        series.label(p.label).legend(legend_line(c));
    }
    chart
        .draw_series(landmarks.iter().filter(|p| inside(area, **p)).map(|&p| TriangleMarker::new(p, 7, RED.filled())))?
        .label("landmarks")
        .legend(|(x, y)| TriangleMarker::new((x + 10, y), 5, RED.filled()));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

/// An estimate over time with its standard deviation.
pub struct BandSeries<'a> {
    /// The legend's entry.
    pub label: &'a str,
    /// The times \[s\], one per estimate.
    pub times: &'a [f64],
    /// The estimates, in the panel's units.
    pub estimates: Vec<f64>,
    /// Their standard deviations: the band is +-2 of them.
    pub sigmas: Vec<f64>,
    /// Palette index.
    pub color: usize,
}

/// One panel: estimates with +-2 sigma bands and, optionally, the truth or a reference over time.
pub struct Panel<'a> {
    /// The panel's title.
    pub title: String,
    /// The y axis's label, with its unit.
    pub y_label: String,
    /// The estimates drawn with their bands.
    pub series: Vec<BandSeries<'a>>,
    /// Label and (time, value) points of the reference line.
    pub reference: Option<(String, Vec<(f64, f64)>)>,
}

/// Stacks the panels vertically in one SVG, as text; times are shifted to start at zero. Lines
/// are cut at the panel's edge and bands clamped to it.
pub fn bands_svg(panels: &[Panel]) -> Result<String, Box<dyn std::error::Error>> {
    let mut text = String::new();
    {
        let root = SVGBackend::with_string(&mut text, (1000, 380 * panels.len().max(1) as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        for (area, panel) in root.split_evenly((panels.len().max(1), 1)).iter().zip(panels) {
            draw_panel(area, panel)?;
        }
        root.present()?;
    }
    Ok(text)
}

/// [`bands_svg`] written to `path`.
pub fn bands(path: &Path, panels: &[Panel]) -> PlotResult {
    std::fs::write(path, bands_svg(panels)?)?;
    Ok(())
}

fn draw_panel(area: &DrawingArea<SVGBackend, Shift>, p: &Panel) -> PlotResult {
    let times = || p.series.iter().flat_map(|s| s.times.iter().copied()).filter(|t| t.is_finite());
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
    let area: Area = (0.0, t1 - t0, y0, y1);
    // A band's vertices clamped to the panel: its part inside is the same.
    let clamp = |(t, v): (f64, f64)| {
        let v = if v.is_nan() { y0 } else { v };
        (t.clamp(area.0, area.1), v.clamp(area.2, area.3))
    };
    for s in &p.series {
        let c = color(s.color);
        let n = s.times.len().min(s.estimates.len()).min(s.sigmas.len());
        let mut band: Vec<(f64, f64)> =
            (0..n).map(|i| clamp((s.times[i] - t0, s.estimates[i] + 2.0 * s.sigmas[i]))).collect();
        band.extend((0..n).rev().map(|i| clamp((s.times[i] - t0, s.estimates[i] - 2.0 * s.sigmas[i]))));
        chart.draw_series(std::iter::once(Polygon::new(band, c.mix(0.18).filled())))?;
        let line: Vec<(f64, f64)> = (0..n).map(|i| (s.times[i] - t0, s.estimates[i])).collect();
        chart
            .draw_series(
                clip_polyline(area, &line).into_iter().map(|piece| PathElement::new(piece, c.stroke_width(2))),
            )?
            .label(format!("{} (band: +-2 sigma)", s.label))
            .legend(legend_line(c));
    }
    if let Some((label, points)) = &p.reference {
        let line: Vec<(f64, f64)> = points.iter().map(|&(t, v)| (t - t0, v)).collect();
        chart
            .draw_series(
                clip_polyline(area, &line).into_iter().map(|piece| PathElement::new(piece, BLACK.stroke_width(2))),
            )?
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

    /// Every coordinate the SVG draws at: the numbers of `points`, `x`, `y`, `x1` ... attributes.
    fn coordinates(svg: &str) -> Vec<f64> {
        let mut out = Vec::new();
        for attr in ["points=\"", " x=\"", " y=\"", " x1=\"", " y1=\"", " x2=\"", " y2=\"", " cx=\"", " cy=\""] {
            for part in svg.split(attr).skip(1) {
                let value = &part[..part.find('"').unwrap_or(0)];
                out.extend(value.split([' ', ',']).filter_map(|v| v.parse::<f64>().ok()));
            }
        }
        out
    }

    /// Landmarks at +-1e308 made the plot spin forever, then overflowed inside plotters (a panic in
    /// debug, wrapped pixels in release). Now the far landmarks are left out, said in the caption,
    /// and every drawn coordinate lies on the canvas.
    #[test]
    fn a_trajectory_with_absurd_landmarks_leaves_them_out_and_says_so() {
        let truth: Vec<(f64, f64)> = (0..50).map(|k| (0.1 * k as f64, (0.1 * k as f64).sin())).collect();
        // An estimate that runs away at its end, far beyond anything plausible.
        let mut estimate = truth.clone();
        estimate.push((1e300, -1e300));
        let paths = [
            PathSeries { label: "truth", points: truth, color: None },
            PathSeries { label: "estimate", points: estimate, color: Some(0) },
        ];
        let landmarks = [(1e308, -1e308), (-1e308, 1e308), (2.0, 3.0), (f64::NAN, 0.0)];
        let svg = trajectory_svg("absurd", &paths, &landmarks).expect("drawn");
        assert!(svg.contains("left out, far beyond this area: 3 landmark(s), 1 path point(s)"), "{}", &svg[..400]);
        let xy = coordinates(&svg);
        assert!(xy.len() > 100, "{} coordinates", xy.len());
        assert!(
            xy.iter().all(|v| (-1.0..=901.0).contains(v)),
            "a coordinate off the canvas: {:?}",
            xy.iter().find(|v| !(-1.0..=901.0).contains(*v))
        );
        // The plausible landmark is drawn (one triangle, and one in the legend).
        assert_eq!(svg.matches("<polygon").count(), 2);
    }

    /// A band whose first values are far beyond the settled ones (a prior's sigma of 1e200) is
    /// clamped to the panel; every coordinate lies on the canvas.
    #[test]
    fn bands_with_absurd_values_stay_on_the_canvas() {
        let times: Vec<f64> = (0..100).map(|k| k as f64 * 0.1).collect();
        let mut estimates: Vec<f64> = times.iter().map(|t| 0.3 + 0.01 * t).collect();
        let mut sigmas = vec![0.01; 100];
        sigmas[0] = 1e200;
        estimates[1] = -1e300;
        let panel = Panel {
            title: "k".into(),
            y_label: "k".into(),
            series: vec![BandSeries { label: "estimate", times: &times, estimates, sigmas, color: 0 }],
            reference: Some(("truth".into(), vec![(0.0, 1e300), (9.9, 0.3)])),
        };
        let svg = bands_svg(&[panel]).expect("drawn");
        let xy = coordinates(&svg);
        assert!(xy.len() > 100);
        assert!(
            xy.iter().all(|v| (-1.0..=1001.0).contains(v)),
            "{:?}",
            xy.iter().find(|v| !(-1.0..=1001.0).contains(*v))
        );
    }

    #[test]
    fn segments_are_clipped_to_the_area() {
        let a = (0.0, 1.0, 0.0, 1.0);
        assert_eq!(clip_segment(a, (-1.0, 0.5), (2.0, 0.5)), Some(((0.0, 0.5), (1.0, 0.5))));
        assert_eq!(clip_segment(a, (0.25, 0.25), (0.75, 0.75)), Some(((0.25, 0.25), (0.75, 0.75))));
        assert_eq!(clip_segment(a, (2.0, 2.0), (3.0, 3.0)), None);
        assert_eq!(clip_segment(a, (-1.0, 2.0), (2.0, 2.0)), None);
        let (s, e) = clip_segment(a, (0.5, 0.5), (1e308, 1e308)).expect("inside");
        assert_eq!(s, (0.5, 0.5));
        assert!((e.0 - 1.0).abs() < 1e-9 && (e.1 - 1.0).abs() < 1e-9, "{e:?}");
        let (s, e) = clip_segment(a, (-1e308, 0.5), (1e308, 0.5)).expect("across");
        assert!((s.0 - 0.0).abs() < 1e-9 && (e.0 - 1.0).abs() < 1e-9, "{s:?} {e:?}");
        // A polyline that leaves and comes back is two pieces, cut at the edge.
        let pieces = clip_polyline(a, &[(0.5, 0.5), (0.5, 5.0), (0.6, 0.5)]);
        assert_eq!(pieces.len(), 2, "{pieces:?}");
        assert_eq!(pieces[0], vec![(0.5, 0.5), (0.5, 1.0)]);
    }
}

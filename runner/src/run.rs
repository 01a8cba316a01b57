//! Runs a filter of `models::commanded` over a log: the asynchronous streams are merged by time,
//! the filter predicts to each event's time, updates at each measurement (chi-square gated) and is
//! scored against the ground truth at the ground-truth times.

use crate::config::{FilterKind, RunConfig};
use crate::log::Log;
use estimator_core::consistency::chi2_quantile;
use estimator_core::{Ekf, EstimatorError, Filter, NamedVector, wrap_angle};
use estimator_core::{InputNoise, ProcessNoise};
use indicatif::{ProgressBar, ProgressStyle};
use models::commanded::*;

/// One row of the estimates CSV.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateRow {
    pub t: f64,
    /// The augmented state and its sigmas, in the filter's order.
    pub values: Vec<f64>,
    pub sigmas: Vec<f64>,
    /// For an update row: landmark, NIS and whether the gate accepted it.
    pub update: Option<(u32, f64, bool)>,
}

/// The outcome of one run.
#[derive(Debug, Clone)]
pub struct RunResult {
    pub filter: FilterKind,
    /// Names of the augmented state's components.
    pub names: Vec<&'static str>,
    pub rows: Vec<EstimateRow>,
    pub updates: usize,
    pub gated: usize,
    /// Updates rejected for another reason (a landmark at the robot's position), counted.
    pub rejected: usize,
    /// Position and heading RMSE at the ground-truth times, and how many there were.
    pub position_rmse: f64,
    pub heading_rmse: f64,
    pub scored: usize,
    /// Final b and s (estimated or the fixed value) with their sigma (0 when fixed).
    pub bias: (f64, f64),
    pub scale: (f64, f64),
    /// Estimated and true (x, y) at the ground-truth times, for the trajectory plot.
    pub track: Vec<((f64, f64), (f64, f64))>,
    /// Time span of the run [s].
    pub span: (f64, f64),
}

#[derive(Clone, Copy)]
enum Event {
    Input(usize),
    Measurement(usize),
    Truth(usize),
}

fn merged_events(log: &Log) -> Vec<(f64, Event)> {
    let mut events: Vec<(f64, u8, Event)> =
        Vec::with_capacity(log.inputs.len() + log.measurements.len() + log.truth.len());
    events.extend(log.inputs.iter().enumerate().map(|(i, r)| (r.t, 0, Event::Input(i))));
    events.extend(log.measurements.iter().enumerate().map(|(i, r)| (r.t, 1, Event::Measurement(i))));
    events.extend(log.truth.iter().enumerate().map(|(i, r)| (r.t, 2, Event::Truth(i))));
    // At equal times: take the new command, then the measurement, then score.
    events.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    events.into_iter().map(|(t, _, e)| (t, e)).collect()
}

/// Runs the configured filter over the log. `progress` shows a bar on the terminal.
pub fn run(log: &Log, config: &RunConfig, progress: bool) -> Result<RunResult, EstimatorError> {
    // Start where both the commands and the ground truth exist (a log without inputs just holds still).
    let first_input = log.inputs.first().map_or(f64::NEG_INFINITY, |r| r.t);
    let start = log.truth.first().map_or(first_input.max(0.0), |g| g.t.max(first_input));
    let first = log.truth.iter().find(|g| g.t >= start).copied();
    let (x0, y0, phi0) = first.map_or((0.0, 0.0, 0.0), |g| (g.x, g.y, g.phi));
    let (p, b, s) = (config.pose_std, config.bias, config.scale);
    let input_std = CommandedUnicycleInput { v: config.input_std.v, omega: config.input_std.omega };
    let noise = CommandedUnicycleNoise {
        range_bearing: RangeBearing { range: config.measurement_std.range, bearing: config.measurement_std.bearing },
    };
    let known = CommandedUnicycleParams { b: b.mean, s: s.mean };
    match config.filter {
        FilterKind::Plain => {
            let ekf = PlainEkf::new(PlainEkfInit {
                mean: PlainEkfAugmented { x: x0, y: y0, phi: phi0 },
                std: PlainEkfAugmented { x: p.x, y: p.y, phi: p.phi },
                process_noise: ProcessNoise::Density(PlainEkfAugmented::default()),
                input_noise: InputNoise::Density(input_std),
                params: known,
                noise,
            })?;
            run_filter(ekf, log, config, start, progress)
        }
        FilterKind::Bias => {
            let ekf = BiasEkf::new(BiasEkfInit {
                mean: BiasEkfAugmented { x: x0, y: y0, phi: phi0, b: b.mean },
                std: BiasEkfAugmented { x: p.x, y: p.y, phi: p.phi, b: b.std },
                process_noise: ProcessNoise::Density(BiasEkfAugmented { b: b.drift, ..Default::default() }),
                input_noise: InputNoise::Density(input_std),
                params: known,
                noise,
            })?;
            run_filter(ekf, log, config, start, progress)
        }
        FilterKind::BiasScale => {
            let ekf = BiasScaleEkf::new(BiasScaleEkfInit {
                mean: BiasScaleEkfAugmented { x: x0, y: y0, phi: phi0, b: b.mean, s: s.mean },
                std: BiasScaleEkfAugmented { x: p.x, y: p.y, phi: p.phi, b: b.std, s: s.std },
                process_noise: ProcessNoise::Density(BiasScaleEkfAugmented {
                    b: b.drift,
                    s: s.drift,
                    ..Default::default()
                }),
                input_noise: InputNoise::Density(input_std),
                params: known,
                noise,
            })?;
            run_filter(ekf, log, config, start, progress)
        }
    }
}

fn run_filter<F, const N: usize>(
    mut ekf: Ekf<F, 3, 2, 2, N>,
    log: &Log,
    config: &RunConfig,
    start: f64,
    progress: bool,
) -> Result<RunResult, EstimatorError>
where
    F: Filter<3, 2, 2, N, Model = CommandedUnicycle>,
{
    let names = <F::Augmented as NamedVector<N>>::NAMES.to_vec();
    let gate = chi2_quantile(2.0, config.gate_probability);
    let events = merged_events(log);
    let bar = if progress { ProgressBar::new(events.len() as u64) } else { ProgressBar::hidden() };
    if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:40}] {percent}% ({eta})") {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(config.filter.name());
    let mut result = RunResult {
        filter: config.filter,
        names,
        rows: Vec::new(),
        updates: 0,
        gated: 0,
        rejected: 0,
        position_rmse: 0.0,
        heading_rmse: 0.0,
        scored: 0,
        bias: (0.0, 0.0),
        scale: (0.0, 0.0),
        track: Vec::new(),
        span: (start, start),
    };
    let row = |ekf: &Ekf<F, 3, 2, 2, N>, t: f64, update: Option<(u32, f64, bool)>| EstimateRow {
        t,
        values: ekf.mean().iter().copied().collect(),
        sigmas: ekf.std().to_vector().iter().copied().collect(),
        update,
    };
    // The command in force: the last input row at or before the current time.
    let mut command = log
        .inputs
        .iter()
        .rev()
        .find(|r| r.t <= start)
        .map_or(CommandedUnicycleInput::default(), |r| CommandedUnicycleInput { v: r.v, omega: r.omega });
    let (mut now, mut next_snapshot) = (start, start);
    let (mut sq_pos, mut sq_phi) = (0.0, 0.0);
    for (i, &(t, event)) in events.iter().enumerate() {
        if i % 4096 == 0 {
            bar.set_position(i as u64);
        }
        if t < start {
            continue;
        }
        while next_snapshot < t {
            ekf.predict(&command, next_snapshot - now)?;
            now = next_snapshot;
            result.rows.push(row(&ekf, now, None));
            next_snapshot += config.snapshot_period;
        }
        ekf.predict(&command, t - now)?;
        now = t;
        match event {
            Event::Input(j) => command = CommandedUnicycleInput { v: log.inputs[j].v, omega: log.inputs[j].omega },
            Event::Measurement(j) => {
                let m = log.measurements[j];
                let Some(&(xa, ya)) = log.landmarks.get(&m.landmark) else { continue };
                let z = RangeBearing { range: m.range, bearing: m.bearing };
                let update = match ekf.update_gated(&z, &RangeBearingData { xa, ya }, gate) {
                    Ok(innovation) => {
                        result.updates += 1;
                        Some((m.landmark, innovation.nis, true))
                    }
                    Err(EstimatorError::Gated { nis, .. }) => {
                        result.gated += 1;
                        Some((m.landmark, nis, false))
                    }
                    Err(_) => {
                        result.rejected += 1;
                        None
                    }
                };
                if update.is_some() {
                    result.rows.push(row(&ekf, t, update));
                }
            }
            Event::Truth(j) => {
                let g = log.truth[j];
                let s = ekf.state();
                sq_pos += (s.x - g.x).powi(2) + (s.y - g.y).powi(2);
                sq_phi += wrap_angle(s.phi - g.phi).powi(2);
                result.scored += 1;
                result.track.push(((s.x, s.y), (g.x, g.y)));
            }
        }
    }
    bar.finish_and_clear();
    let n = result.scored.max(1) as f64;
    result.position_rmse = (sq_pos / n).sqrt();
    result.heading_rmse = (sq_phi / n).sqrt();
    result.span.1 = now;
    let (param, std) = (ekf.param(), ekf.std().to_vector());
    let sigma = |name: &str| result.names.iter().position(|n| *n == name).map_or(0.0, |j| std[j]);
    result.bias = (param.b, sigma("b"));
    result.scale = (param.s, sigma("s"));
    Ok(result)
}

/// The one-line summary of a run.
pub fn summary(r: &RunResult, log: &Log) -> String {
    let param = |(v, s): (f64, f64), unit: &str| {
        if s > 0.0 { format!("{v:.5} +- {s:.5}{unit}") } else { format!("{v:.5}{unit} (fixed)") }
    };
    let mut text = format!(
        "{:<10} position RMSE {:.3} m, heading RMSE {:.3} rad at {} ground-truth times; b {}, s {}\n           \
         {} updates, {} gated, {} rejected; skipped {} measurements of other robots and {} of unknown barcodes",
        r.filter.name(),
        r.position_rmse,
        r.heading_rmse,
        r.scored,
        param(r.bias, " rad/s"),
        param(r.scale, ""),
        r.updates,
        r.gated,
        r.rejected,
        log.report.other_robots,
        log.report.unknown_ids,
    );
    for (path, n) in &log.report.out_of_order {
        text.push_str(&format!(
            "\n           {}: {n} rows went back in time and were merged in time order",
            path.display()
        ));
    }
    text
}

//! Noise autotuning on UTIAS MRCLAM Dataset 6 (data/mrclam6): for each robot, the command and
//! camera noises (and the yaw-rate bias and scale as constants) by batch maximum likelihood over
//! the whole log; then the online filter (`estimate mrclam`, bias + scale) rerun with the tuned
//! noises, its NEES and RMSE against the Vicon truth beside those of the hand-set defaults.
//!
//! `cargo run --release -p runner --example autotune_mrclam [-- --robots 1,2]`

use clap::Parser;
use estimator_core::consistency::chi2_quantile;
use estimator_core::offline::batch::{Batch, Event, Tune};
use estimator_replay::{Report, Table};
use models::commanded::*;
use runner::config::{InputNoise, MeasurementStd, RunConfig};
use runner::landmarks::{Layout, run, start};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicU64;

#[derive(Parser)]
struct Args {
    #[arg(long, default_value = "data/mrclam6")]
    dir: PathBuf,
    /// Robots to tune, 1 to 5.
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5")]
    robots: Vec<u32>,
}

type Log = Vec<Event<CommandedUnicycleInput, RangeBearing, RangeBearingData>>;

/// The log as the replay runs it: each command held until the next, predicts split at
/// `max_step`, each sighting of a known landmark an update at its time; from `t0` on.
fn events(layout: &Layout, t0: f64, max_step: f64) -> Result<Log, Box<dyn std::error::Error>> {
    let counter = Arc::new(AtomicU64::new(0));
    let keys = layout.landmarks()?;
    let read = |mut table: Table, columns: &[&str]| -> Result<Vec<Vec<f64>>, Box<dyn std::error::Error>> {
        let cols: Vec<usize> = table.resolve(columns, &[])?.into_iter().map(|c| c.unwrap_or_default()).collect();
        let mut rows = Vec::new();
        while table.advance()? {
            rows.push(cols.iter().map(|&c| table.number(c)).collect::<Result<Vec<f64>, _>>()?);
        }
        Ok(rows)
    };
    let commands = read(layout.inputs(&counter)?, &["time", "v", "omega"])?;
    let (sightings, key) = layout.observations(&counter)?;
    let sightings = read(sightings, &["time", key, "range", "bearing"])?;
    let mut log = Vec::new();
    let (mut t, mut u) = (t0, CommandedUnicycleInput { v: 0.0, omega: 0.0 });
    let (mut c, mut s) = (0, 0);
    let advance = |log: &mut Log, to: f64, t: &mut f64, u: CommandedUnicycleInput| {
        let gap = to - *t;
        if gap > 0.0 {
            let n = (gap / max_step).ceil() as usize;
            for _ in 0..n {
                log.push(Event::Predict { input: u, dt: gap / n as f64 });
            }
            *t = to;
        }
    };
    while c < commands.len() || s < sightings.len() {
        let next_command = commands.get(c).map_or(f64::INFINITY, |r| r[0]);
        let next_sighting = sightings.get(s).map_or(f64::INFINITY, |r| r[0]);
        if next_sighting < next_command {
            let r = &sightings[s];
            s += 1;
            if r[0] < t0 {
                continue;
            }
            advance(&mut log, r[0], &mut t, u);
            if let Some(l) = keys.get(r[1] as i64) {
                log.push(Event::Update {
                    z: RangeBearing { range: r[2], bearing: r[3] },
                    data: RangeBearingData { xa: l[0], ya: l[1] },
                });
            }
        } else {
            let r = &commands[c];
            c += 1;
            if r[0] >= t0 {
                advance(&mut log, r[0], &mut t, u);
            }
            u = CommandedUnicycleInput { v: r[1], omega: r[2] };
        }
    }
    Ok(log)
}

fn scores(report: &Report) -> String {
    match &report.score {
        Some(s) => {
            let rmse = |i: usize| s.rmse.get(i).copied().flatten().unwrap_or(f64::NAN);
            format!(
                "RMSE {:.3} m / {:.3} rad, pose NEES mean {:.2}, {:.0} % inside",
                (rmse(0).powi(2) + rmse(1).powi(2)).sqrt(),
                rmse(2),
                s.nees_mean,
                100.0 * s.nees_inside
            )
        }
        None => "no truth".into(),
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let defaults = RunConfig::default();
    println!(
        "hand-set defaults: command densities v {} m/s sqrt(s), omega {} rad/s sqrt(s); camera range {} m, bearing {} rad",
        defaults.input_noise.v,
        defaults.input_noise.omega,
        defaults.measurement_std.range,
        defaults.measurement_std.bearing
    );
    for &robot in &args.robots {
        let layout = Layout::Mrclam { dir: args.dir.clone(), robot };
        let (t0, pose) = start(&layout, &defaults)?;
        let log = events(&layout, t0.unwrap_or(0.0), defaults.max_step)?;
        // The pose filter with the hand-set noises, the biases at their nominal values: the batch
        // fits b and s and tunes the noises from there.
        let filter = PlainEkf::new(PlainEkfInit {
            mean: PlainEkfAugmented { x: pose.x, y: pose.y, phi: pose.phi },
            std: PlainEkfAugmented { x: defaults.pose_std.x, y: defaults.pose_std.y, phi: defaults.pose_std.phi },
            process_noise: estimator_core::ProcessNoise::default(),
            input_noise: estimator_core::InputNoise::Density(CommandedUnicycleInput {
                v: defaults.input_noise.v,
                omega: defaults.input_noise.omega,
            }),
            params: CommandedUnicycleParams { b: 0.0, s: 1.0 },
            measurement_noise: CommandedUnicycleNoise {
                range_bearing: RangeBearing {
                    range: defaults.measurement_std.range,
                    bearing: defaults.measurement_std.bearing,
                },
            },
        })?;
        let batch =
            Batch::new(&filter, &log, &["b", "s"]).tune(Tune { measurement: true, process: false, input: true });
        // The sightings the hand-set filter gates out stay out of the fit.
        let outliers = batch.outliers(chi2_quantile(2.0, defaults.gate_probability))?;
        let batch = batch.skip(&outliers);
        let started = std::time::Instant::now();
        let fit = batch.solve(100)?;
        let value = |name: &str| fit.estimates.iter().find(|e| e.name == name).map_or(f64::NAN, |e| e.value);
        println!(
            "\nrobot {robot}: {} events, batch in {:.1} s ({} iterations): b {:.4} rad/s, s {:.3}, v {:.4}, omega {:.4}, \
             range {:.3} m, bearing {:.4} rad ({} of the sightings fused, {} gated out at the start)",
            log.len(),
            started.elapsed().as_secs_f64(),
            fit.iterations,
            value("b"),
            value("s"),
            value("q v"),
            value("q omega"),
            value("sigma range"),
            value("sigma bearing"),
            fit.measurements,
            outliers.iter().filter(|&&o| o).count()
        );
        let tuned = RunConfig {
            input_noise: InputNoise { v: value("q v"), omega: value("q omega") },
            measurement_std: MeasurementStd { range: value("sigma range"), bearing: value("sigma bearing") },
            ..defaults
        };
        println!("  online, hand-set: {}", scores(&run(&layout, &defaults, false, None)?));
        println!("  online, autotuned: {}", scores(&run(&layout, &tuned, false, None)?));
    }
    Ok(())
}

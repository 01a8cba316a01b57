//! `estimate`: runs the models crate's filters on recorded logs and scores them.

use clap::{Args, Parser, Subcommand};
use runner::config::{FilterKind, RunConfig};
use runner::log::Log;
use runner::output::{BandSeries, Panel, plot_trajectory, write_estimates};
use runner::pendulum::{AUTHORS_K1, PendulumConfig, read_encoder, run_pendulum};
use runner::readers::{read_csv, read_mrclam};
use runner::run::{RunResult, run, summary};
use std::path::{Path, PathBuf};

/// Prints a line; a closed pipe (`estimate ... | head`) ends the output quietly instead of panicking.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

#[derive(Parser)]
#[command(name = "estimate", about = "Runs augmented EKFs on recorded logs and scores them against ground truth")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// One robot of a UTIAS MRCLAM dataset folder.
    Mrclam {
        /// The dataset folder (RobotN_*.dat, Barcodes.dat, Landmark_Groundtruth.dat; .gz accepted).
        #[arg(long, default_value = "data/mrclam6")]
        dir: PathBuf,
        /// Robot number, 1 to 5.
        #[arg(long, default_value_t = 2)]
        robot: u32,
        #[command(flatten)]
        run: RunArgs,
    },
    /// A log in the generic CSV layout (see the README).
    Csv {
        #[arg(long)]
        inputs: PathBuf,
        #[arg(long)]
        observations: PathBuf,
        #[arg(long)]
        landmarks: PathBuf,
        #[arg(long)]
        truth: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
    },
    /// The README's table: every filter on all five robots of an MRCLAM dataset.
    MrclamTable {
        #[arg(long, default_value = "data/mrclam6")]
        dir: PathBuf,
        /// A TOML file of noise and initial values.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The pendulum-friction filter on the UW single-pendulum encoder recording.
    Pendulum {
        #[arg(long, default_value = "data/pendulum_uw/single_pendulum_free_swing_1kHz.csv.gz")]
        file: PathBuf,
        /// Folder for the estimates CSV and the convergence plot.
        #[arg(long, default_value = "out/pendulum")]
        out: PathBuf,
        /// Encoder noise [rad].
        #[arg(long)]
        encoder_std: Option<f64>,
        /// Random-walk rate of the angular rate [rad/s per s], for what the viscous model misses.
        #[arg(long)]
        omega_drift: Option<f64>,
    },
}

#[derive(Args)]
struct RunArgs {
    /// Which filter to run.
    #[arg(long, value_enum)]
    filter: Option<FilterKind>,
    /// A TOML file of noise and initial values; flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Chi-square gate probability for landmark updates.
    #[arg(long)]
    gate_probability: Option<f64>,
    /// Standard deviation of the range [m] and of the bearing [rad].
    #[arg(long)]
    range_std: Option<f64>,
    #[arg(long)]
    bearing_std: Option<f64>,
    /// Standard deviation of the speed [m/s] and of the yaw rate [rad/s] inputs.
    #[arg(long)]
    v_std: Option<f64>,
    #[arg(long)]
    omega_std: Option<f64>,
    /// Folder for the estimates CSV and the plots.
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
}

impl RunArgs {
    fn config(&self) -> Result<RunConfig, Box<dyn std::error::Error>> {
        let mut c = match &self.config {
            Some(path) => RunConfig::from_file(path)?,
            None => RunConfig::default(),
        };
        c.filter = self.filter.unwrap_or(c.filter);
        c.gate_probability = self.gate_probability.unwrap_or(c.gate_probability);
        c.measurement_std.range = self.range_std.unwrap_or(c.measurement_std.range);
        c.measurement_std.bearing = self.bearing_std.unwrap_or(c.measurement_std.bearing);
        c.input_std.v = self.v_std.unwrap_or(c.input_std.v);
        c.input_std.omega = self.omega_std.unwrap_or(c.input_std.omega);
        Ok(c)
    }
}

fn write_outputs(out: &Path, result: &RunResult, log: &Log, title: &str) -> Result<(), Box<dyn std::error::Error>> {
    std::fs::create_dir_all(out)?;
    write_estimates(&out.join("estimates.csv"), result)?;
    let landmarks: Vec<(f64, f64)> = log.landmarks.values().copied().collect();
    plot_trajectory(&out.join("trajectory.svg"), result, &landmarks, title)?;
    let predict_rows: Vec<_> = result.rows.iter().filter(|r| r.update.is_none()).collect();
    let times: Vec<f64> = predict_rows.iter().map(|r| r.t).collect();
    let panels: Vec<Panel> = result
        .names
        .iter()
        .enumerate()
        .skip(3)
        .map(|(j, name)| Panel {
            title: format!("{title}: estimate of {name} with its +-2 sigma band"),
            y_label: if *name == "b" { "yaw-rate bias b [rad/s]".into() } else { "yaw-rate scale s [-]".into() },
            series: vec![BandSeries {
                label: "estimate",
                times: &times,
                estimates: predict_rows.iter().map(|r| r.values[j]).collect(),
                sigmas: predict_rows.iter().map(|r| r.sigmas[j]).collect(),
                color: 0,
            }],
            reference: None,
        })
        .collect();
    if !panels.is_empty() {
        estimator_plots::bands(&out.join("parameters.svg"), &panels)?;
    }
    say!(
        "wrote {}/estimates.csv, trajectory.svg{}",
        out.display(),
        if panels.is_empty() { "" } else { ", parameters.svg" }
    );
    Ok(())
}

fn main() {
    if let Err(e) = try_main() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn try_main() -> Result<(), Box<dyn std::error::Error>> {
    match Cli::parse().command {
        Command::Mrclam { dir, robot, run: args } => {
            let config = args.config()?;
            let log = read_mrclam(&dir, robot)?;
            let result = run(&log, &config, true)?;
            say!("{}", summary(&result, &log));
            write_outputs(&args.out, &result, &log, &format!("MRCLAM robot {robot}"))?;
        }
        Command::Csv { inputs, observations, landmarks, truth, run: args } => {
            let config = args.config()?;
            let log = read_csv(&inputs, &observations, &landmarks, truth.as_deref())?;
            let result = run(&log, &config, true)?;
            say!("{}", summary(&result, &log));
            write_outputs(&args.out, &result, &log, "CSV log")?;
        }
        Command::MrclamTable { dir, config } => {
            let base = match config {
                Some(path) => RunConfig::from_file(&path)?,
                None => RunConfig::default(),
            };
            say!(
                "| robot | plain RMSE [m] / [rad] | bias RMSE [m] / [rad] | bias+scale RMSE [m] / [rad] | b (bias) [mrad/s] | b (bias+scale) [mrad/s] | s (bias+scale) | gated (bias+scale) |"
            );
            say!("|---|---|---|---|---|---|---|---|");
            for robot in 1..=5 {
                let log = read_mrclam(&dir, robot)?;
                let results = FilterKind::ALL
                    .iter()
                    .map(|&filter| run(&log, &RunConfig { filter, ..base }, false))
                    .collect::<Result<Vec<_>, _>>()?;
                let rmse = |r: &RunResult| format!("{:.3} / {:.3}", r.position_rmse, r.heading_rmse);
                let (b, bs) = (&results[1], &results[2]);
                say!(
                    "| {robot} | {} | {} | {} | {:.2} +- {:.2} | {:.2} +- {:.2} | {:.4} +- {:.4} | {} of {} |",
                    rmse(&results[0]),
                    rmse(b),
                    rmse(bs),
                    1e3 * b.bias.0,
                    1e3 * b.bias.1,
                    1e3 * bs.bias.0,
                    1e3 * bs.bias.1,
                    bs.scale.0,
                    bs.scale.1,
                    bs.gated,
                    bs.gated + bs.updates,
                );
            }
        }
        Command::Pendulum { file, out, encoder_std, omega_drift } => {
            let samples = read_encoder(&file)?;
            let d = PendulumConfig::default();
            let config = PendulumConfig {
                encoder_std: encoder_std.unwrap_or(d.encoder_std),
                omega_drift: omega_drift.unwrap_or(d.omega_drift),
                ..d
            };
            let result = run_pendulum(&samples, &config)?;
            let (k1, sigma) =
                (result.k1.last().copied().unwrap_or(f64::NAN), result.sigma.last().copied().unwrap_or(f64::NAN));
            say!(
                "{} samples over {:.1} s; viscous friction k1 = {:.4e} +- {:.1e} N m s/rad (authors: {AUTHORS_K1:.4e}, ratio {:.3}); encoder innovation RMS {:.2e} rad",
                samples.len(),
                samples[samples.len() - 1].0 - samples[0].0,
                k1,
                sigma,
                k1 / AUTHORS_K1,
                result.innovation_rms
            );
            std::fs::create_dir_all(&out)?;
            let mut csv = String::from("time,k1,sigma_k1\n");
            for i in 0..result.times.len() {
                csv.push_str(&format!("{:.3},{:.6e},{:.6e}\n", result.times[i], result.k1[i], result.sigma[i]));
            }
            std::fs::write(out.join("friction.csv"), csv)?;
            let span = (result.times[0], result.times[result.times.len() - 1]);
            let panel = Panel {
                title: "UW pendulum: viscous friction k1 with its +-2 sigma band".into(),
                y_label: "k1 [N m s / rad]".into(),
                series: vec![BandSeries {
                    label: "estimate",
                    times: &result.times,
                    estimates: result.k1.clone(),
                    sigmas: result.sigma.clone(),
                    color: 0,
                }],
                reference: Some(("authors' identified k1".into(), vec![(span.0, AUTHORS_K1), (span.1, AUTHORS_K1)])),
            };
            estimator_plots::bands(&out.join("friction.svg"), &[panel])?;
            say!("wrote {}/friction.csv, friction.svg", out.display());
        }
    }
    Ok(())
}

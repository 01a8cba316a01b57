//! `estimate`: runs the models crate's filters on recorded logs and scores them.

use clap::{Args, Parser, Subcommand};
use estimator_replay::{Outputs, Report};
use runner::config::{FilterKind, Pose, RunConfig};
use runner::landmarks::{Layout, landmark_positions, plot_trajectory};

/// Every file a command of this runner writes: each command removes the others' stale ones.
const OUTPUTS: [&str; 4] = ["estimates.csv", "parameters.svg", "trajectory.svg", "friction.svg"];

fn outputs(dir: &std::path::Path) -> Result<Outputs, estimator_replay::ReplayError> {
    let mut o = Outputs::new(dir)?;
    for name in OUTPUTS {
        o.own(name);
    }
    Ok(o)
}
use runner::pendulum::PendulumConfig;
use std::io::Write;
use std::path::PathBuf;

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
        /// The dataset folder (RobotN_*.dat, Barcodes.dat, Landmark_Groundtruth.dat; gzip accepted).
        #[arg(long, default_value = "data/mrclam6")]
        dir: PathBuf,
        /// Robot number, 1 to 5.
        #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=5))]
        robot: u32,
        #[command(flatten)]
        run: RunArgs,
    },
    /// A landmark-robot log in the generic CSV layout (see docs/real-data.md).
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
    /// The table of docs/real-data.md: every filter on all five robots of an MRCLAM dataset.
    MrclamTable {
        #[arg(long, default_value = "data/mrclam6")]
        dir: PathBuf,
        /// A TOML file of noise and initial values.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// The pendulum-friction filter on a single-pendulum encoder recording (default: the UW one).
    Pendulum {
        /// The recording (default: the UW one, data/pendulum_uw/single_pendulum_free_swing_1kHz.csv.gz,
        /// whose authors' k1 is then the reference).
        #[arg(long)]
        file: Option<PathBuf>,
        /// Folder for the estimates CSV and the plots.
        #[arg(long, default_value = "out/pendulum")]
        out: PathBuf,
        /// A TOML file of the constants (a1, m1, i1, g under \[physical\]), noise and priors.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Encoder noise \[rad\].
        #[arg(long, allow_hyphen_values = true)]
        encoder_std: Option<f64>,
        /// Random-walk density of the rate [rad/s per sqrt(s)], for what the viscous model misses.
        #[arg(long, allow_hyphen_values = true)]
        omega_walk: Option<f64>,
        /// The constants: pivot to centre of mass \[m\], mass \[kg\], inertia [kg m^2], gravity [m/s^2].
        #[arg(long, allow_hyphen_values = true)]
        a1: Option<f64>,
        #[arg(long, allow_hyphen_values = true)]
        m1: Option<f64>,
        #[arg(long, allow_hyphen_values = true)]
        i1: Option<f64>,
        #[arg(long, allow_hyphen_values = true)]
        g: Option<f64>,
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
    /// Chi-square gate probability for landmark updates, in (0, 1]; 1 turns the gate off.
    #[arg(long, allow_hyphen_values = true)]
    gate_probability: Option<f64>,
    /// Standard deviation of the range \[m\] and of the bearing \[rad\].
    #[arg(long, allow_hyphen_values = true)]
    range_std: Option<f64>,
    #[arg(long, allow_hyphen_values = true)]
    bearing_std: Option<f64>,
    /// Noise densities of the speed [m/s sqrt(s)] and yaw-rate [rad/s sqrt(s)] commands.
    #[arg(long, allow_hyphen_values = true)]
    v_noise: Option<f64>,
    #[arg(long, allow_hyphen_values = true)]
    omega_noise: Option<f64>,
    /// The start pose `x,y,phi` [m, m, rad]; without it, the first truth pose.
    #[arg(long, value_parser = parse_pose, allow_hyphen_values = true)]
    initial_pose: Option<Pose>,
    /// Turns lockout recovery off (lockouts are still reported).
    #[arg(long)]
    no_recovery: bool,
    /// Folder for the estimates CSV and the plots.
    #[arg(long, default_value = "out/run")]
    out: PathBuf,
}

fn parse_pose(text: &str) -> Result<Pose, String> {
    let v: Vec<f64> = text
        .split(',')
        .map(|f| f.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| format!("`{text}` is not three finite numbers x,y,phi"))?;
    match v[..] {
        [x, y, phi] => Ok(Pose { x, y, phi }),
        _ => Err(format!("`{text}` is not three numbers x,y,phi")),
    }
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
        c.input_noise.v = self.v_noise.unwrap_or(c.input_noise.v);
        c.input_noise.omega = self.omega_noise.unwrap_or(c.input_noise.omega);
        c.initial_pose = self.initial_pose.or(c.initial_pose);
        if self.no_recovery {
            c.lockout.inflation = 1.0;
        }
        c.settings(false)?;
        Ok(c)
    }
}

/// Writes to stdout, naming stdout when it fails (a full disk), except for a closed pipe
/// (`estimate ... | head`), which ends the output quietly.
fn say(text: &str) -> Result<(), Box<dyn std::error::Error>> {
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|_| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => std::process::exit(0),
        Err(e) => Err(format!("cannot write to stdout: {e}").into()),
        Ok(()) => Ok(()),
    }
}

fn run_landmarks(layout: &Layout, args: &RunArgs, title: &str) -> Result<(), Box<dyn std::error::Error>> {
    use std::io::IsTerminal;
    let config = args.config()?;
    let mut outputs = outputs(&args.out)?;
    for file in layout.files() {
        outputs.refuse_input(&file)?;
    }
    let keys = layout.landmarks()?;
    let positions = landmark_positions(&keys);
    let progress = std::io::stderr().is_terminal();
    let report = runner::landmarks::run_with_landmarks(layout, &config, progress, Some(&mut outputs), keys)?;
    plot_trajectory(&mut outputs, &report, &positions, title)?;
    let written = outputs.commit()?;
    say(&format!("{report}"))?;
    let names: Vec<String> = written.iter().map(|p| estimator_replay::error::shown(p)).collect();
    say(&format!("wrote {}", names.join(", ")))
}

fn main() {
    // Ctrl-C, SIGTERM and SIGHUP end the run without its partial outputs; the previous results
    // stay. (Without a handler, the outputs' temporaries would be left in the folder.)
    let _ = ctrlc::set_handler(|| {
        let said = match estimator_replay::outputs::remove_temporaries() {
            estimator_replay::outputs::Interrupted::NothingWritten => "interrupted: nothing was written",
            estimator_replay::outputs::Interrupted::Written => {
                "interrupted after the outputs were written (they are whole); the summary was not printed"
            }
        };
        let _ = writeln!(std::io::stderr(), "{said}");
        std::process::exit(130);
    });
    // Past a file-size limit (ulimit -f) the kernel would kill the process without a word;
    // ignored, the write fails with EFBIG and the error names the file.
    #[cfg(unix)]
    // SAFETY: setting a signal's disposition to SIG_IGN at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
    }
    if let Err(e) = try_main() {
        // Even a failing stderr (a full disk) must not turn the error into a panic.
        let _ = writeln!(std::io::stderr(), "error: {e}");
        std::process::exit(1);
    }
}

fn try_main() -> Result<(), Box<dyn std::error::Error>> {
    match Cli::parse().command {
        Command::Mrclam { dir, robot, run } => {
            run_landmarks(&Layout::Mrclam { dir, robot }, &run, &format!("MRCLAM robot {robot}"))?;
        }
        Command::Csv { inputs, observations, landmarks, truth, run } => {
            run_landmarks(&Layout::Csv { inputs, observations, landmarks, truth }, &run, "CSV log")?;
        }
        Command::MrclamTable { dir, config } => {
            let base = match config {
                Some(path) => RunConfig::from_file(&path)?,
                None => RunConfig::default(),
            };
            if base.initial_pose.is_some() {
                return Err("[initial_pose] is one robot's start pose and mrclam-table runs all five: \
                            remove it, and each robot starts from its own ground truth"
                    .into());
            }
            let mut table = String::from(
                "| robot | plain RMSE [m] / [rad] | bias RMSE | bias+scale RMSE | b (bias) [mrad/s] | b (bias+scale) [mrad/s] | s (bias+scale) | pose NEES (bias+scale): mean, inside 95 % | gated (bias+scale) | lockouts |\n|---|---|---|---|---|---|---|---|---|---|",
            );
            for robot in 1..=5 {
                let layout = Layout::Mrclam { dir: dir.clone(), robot };
                let results = FilterKind::ALL
                    .iter()
                    .map(|&filter| runner::landmarks::run(&layout, &RunConfig { filter, ..base }, false, None))
                    .collect::<Result<Vec<Report>, _>>()?;
                let rmse = |r: &Report| match (r.rmse("x"), r.rmse("y"), r.rmse("phi")) {
                    (Some(x), Some(y), Some(phi)) => format!("{:.3} / {phi:.3}", (x * x + y * y).sqrt()),
                    _ => "- (no truth)".into(),
                };
                let (b, bs) = (&results[1], &results[2]);
                let param = |r: &Report, name: &str, scale: f64, digits: usize| {
                    r.get(name).map_or("-".into(), |(v, s)| format!("{:.digits$} +- {:.digits$}", scale * v, scale * s))
                };
                let nees = bs
                    .score
                    .as_ref()
                    .map_or("-".into(), |s| format!("{:.2}, {:.0} %", s.nees_mean, 100.0 * s.nees_inside));
                let (accepted, gated, _) = bs.updates();
                let lockouts: usize = results.iter().map(|r| r.lockouts.len()).sum();
                table.push_str(&format!(
                    "\n| {robot} | {} | {} | {} | {} | {} | {} | {nees} | {gated} of {} | {lockouts} |",
                    rmse(&results[0]),
                    rmse(b),
                    rmse(bs),
                    param(b, "b", 1e3, 2),
                    param(bs, "b", 1e3, 2),
                    param(bs, "s", 1.0, 4),
                    accepted + gated,
                ));
            }
            say(&table)?;
        }
        Command::Pendulum { file, out, config, encoder_std, omega_walk, a1, m1, i1, g } => {
            let mut c = match config {
                Some(path) => PendulumConfig::from_file(&path)?,
                None => PendulumConfig::default(),
            };
            c.encoder_std = encoder_std.unwrap_or(c.encoder_std);
            c.omega_walk = omega_walk.unwrap_or(c.omega_walk);
            let p = &mut c.physical;
            (p.a1, p.m1, p.i1, p.g) = (a1.unwrap_or(p.a1), m1.unwrap_or(p.m1), i1.unwrap_or(p.i1), g.unwrap_or(p.g));
            // The recording is a table of the replay, which refuses it inside the output folder.
            // The authors' k1 is a reference for their recording only: another pendulum's ratio
            // to it would mean nothing.
            let (file, reference) = match file {
                Some(file) => (file, c.reference_k1.map(|r| (r, "reference_k1"))),
                None => (
                    PathBuf::from(runner::pendulum::UW_RECORDING),
                    Some(
                        c.reference_k1
                            .map_or((runner::pendulum::AUTHORS_K1, "the UW authors' k1"), |r| (r, "reference_k1")),
                    ),
                ),
            };
            let mut outputs = outputs(&out)?;
            let report = runner::pendulum::run(&file, &c, false, Some(&mut outputs))?;
            runner::pendulum::plot_friction(&mut outputs, &report, reference.map(|r| r.0))?;
            let written = outputs.commit()?;
            say(&format!("{report}"))?;
            if let (Some((value, name)), Some((k1, _))) = (reference, report.get("k1")) {
                say(&format!("  k1 / {name} ({value:.4e}) = {:.3}", k1 / value))?;
            }
            let names: Vec<String> = written.iter().map(|p| estimator_replay::error::shown(p)).collect();
            say(&format!("wrote {}", names.join(", ")))?;
        }
    }
    Ok(())
}

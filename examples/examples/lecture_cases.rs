//! The main job: the lecture's "let us run some cases" on the embedded default scenario. Prints the
//! four-case table and writes the trajectory, parameter and consistency plots.

use clap::Parser;
use examples::lecture::{Case, Scenario, Tuning, run_case, table};
use examples::plot;
use std::path::PathBuf;

#[derive(Parser)]
#[command(about = "Runs the lecture's four cases side by side on one simulated run")]
struct Args {
    /// Folder for the plots.
    #[arg(long, default_value = "out/lecture_cases")]
    out: PathBuf,
    /// Use the slowly drifting bias variant.
    #[arg(long)]
    drifting: bool,
    /// Seed of the simulation.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = Args::parse();
    let scenario = if args.drifting { Scenario::drifting(args.seed) } else { Scenario::lecture(args.seed) };
    let started = std::time::Instant::now();
    let data = scenario.simulate();
    let tuning = Tuning::lecture();
    let runs = Case::ALL.iter().map(|&case| run_case(case, &data, &tuning)).collect::<Result<Vec<_>, _>>()?;
    println!(
        "Scenario: {} s stationary + {} s driving at {} Hz gyro/speed, lidar every {} s ({} updates), {} landmarks, seed {}",
        scenario.stationary,
        scenario.driving,
        1.0 / scenario.dt,
        scenario.lidar_period,
        data.measurements.len(),
        scenario.landmarks.len(),
        scenario.seed
    );
    println!("{}", table(&runs));
    std::fs::create_dir_all(&args.out)?;
    let truth: Vec<(f64, f64)> = data.sim.truth.iter().step_by(20).map(|s| (s.x, s.y)).collect();
    plot::trajectory(&args.out.join("trajectory.svg"), &truth, &runs, &scenario.landmarks)?;
    let to_deg = 180.0 / std::f64::consts::PI;
    plot::parameters(
        &args.out.join("parameters.svg"),
        &runs,
        &[("b", "gyro bias b [deg/s]", to_deg), ("d", "lidar offset Lx [m]", 1.0)],
    )?;
    plot::consistency(&args.out.join("consistency.svg"), &runs, 2)?;
    println!(
        "Plots written to {} (trajectory.svg, parameters.svg, consistency.svg) in {:.1} s",
        args.out.display(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

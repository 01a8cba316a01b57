//! EuRoC V1_02_medium through `estimator-replay`: the EKF rows of docs/rotations.md's attitude table,
//! from CSV files in the model's own words (the gyro as inputs, gravity and the heading reference
//! as observations, the ground truth scored by the replay), beside the EKF driven directly.
//!
//! `cargo run --release -p examples --example euroc_replay` writes the logs to `out/euroc/replay/`
//! and prints the table.

use examples::attitude::{Settings, mean_finite, replay_log, run_ekf, write_log};
use examples::euroc;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rec = euroc::load()?;
    let defaults = Settings::default();
    let rows = [
        ("datasheet densities", "1 Hz", "default", defaults),
        (
            "every accelerometer sample",
            "1 Hz",
            "every_sample",
            Settings { gravity_every: 1, gravity_window: f64::INFINITY, ..defaults },
        ),
        ("datasheet densities", "none", "no_heading", Settings { heading_rate: None, ..defaults }),
    ];
    println!(
        "| EKF | heading reference | attitude RMSE [deg] replay / direct | ANEES attitude replay / direct | ANEES bias replay / direct | final mean, largest difference |"
    );
    println!("|---|---|---|---|---|---|");
    for (name, heading, folder, settings) in rows {
        let dir = Path::new("out/euroc/replay").join(folder);
        write_log(&rec, &settings, &dir)?;
        let replayed = replay_log(&rec, &settings, &dir)?;
        let direct = run_ekf(&rec, &settings)?;
        let rmse = euroc::attitude_rmse(&rec, &direct.estimate.t, &direct.estimate.q);
        let (q, b) =
            (direct.estimate.q.last().ok_or("no estimate")?, direct.estimate.bias.last().ok_or("no estimate")?);
        let last: Vec<f64> = q.iter().chain(b).copied().collect();
        let gap = replayed.mean.iter().zip(&last).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        println!(
            "| {name} | {heading} | {:.2} / {:.2} | {:.1} / {:.1} | {:.1} / {:.1} | {gap:e} |",
            replayed.attitude_rmse.to_degrees(),
            rmse.to_degrees(),
            replayed.anees_attitude,
            mean_finite(&direct.nees_attitude),
            replayed.anees_bias,
            mean_finite(&direct.nees_bias),
        );
    }
    println!();
    println!("The replay of the first row (scored on the attitude):");
    let replayed = replay_log(&rec, &defaults, &Path::new("out/euroc/replay").join("default"))?;
    println!("{}", replayed.report);
    Ok(())
}

//! The baselines on EuRoC V1_02_medium: ahrs's Mahony and Madgwick filters over the real IMU, with and without a
//! heading reference, scored against the ground truth: attitude RMSE, split into tilt and heading, and the final gyro
//! bias against b_w.
//!
//! `cargo run --release -p examples --example euroc_baselines`

use examples::euroc::{self, Baseline, late_bias, rms_tilt_heading_deg};

fn main() -> Result<(), String> {
    let rec = euroc::load()?;
    let end = *rec.truth.last().ok_or("no ground truth")?;
    println!("ground truth b_w at its end: ({:.5}, {:.5}, {:.5}) rad/s", end.bias[0], end.bias[1], end.bias[2]);
    for heading in [None, Some(200.0), Some(10.0)] {
        println!();
        println!("heading reference: {}", heading.map_or("none".to_string(), |r| format!("{r} Hz")));
        println!("| filter | attitude RMSE [deg] | tilt | heading | bias, last 10 s mean [rad/s] | minus b_w |");
        println!("|---|---|---|---|---|---|");
        let mut runs: Vec<(String, Baseline)> = Vec::new();
        for kp in [0.2, 0.5, 1.0, 2.0] {
            for ki in [0.01, 0.02, 0.05, 0.1] {
                runs.push((format!("Mahony kp {kp} ki {ki}"), euroc::mahony(&rec, kp, ki, heading)));
            }
        }
        for beta in [0.01, 0.02, 0.05, 0.1, 0.2, 0.5] {
            runs.push((format!("Madgwick beta {beta}"), euroc::madgwick(&rec, beta, heading)));
        }
        for (name, b) in &runs {
            let bias = late_bias(&rec, b, 10.0);
            let (tilt, heading) = rms_tilt_heading_deg(&rec, b);
            println!(
                "| {name} | {:.2} | {tilt:.2} | {heading:.2} | ({:.4}, {:.4}, {:.4}) | ({:+.4}, {:+.4}, {:+.4}) |",
                euroc::attitude_rmse(&rec, &b.t, &b.q).to_degrees(),
                bias[0],
                bias[1],
                bias[2],
                bias[0] - end.bias[0],
                bias[1] - end.bias[1],
                bias[2] - end.bias[2],
            );
        }
    }
    Ok(())
}

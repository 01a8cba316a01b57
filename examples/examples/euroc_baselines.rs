//! The baselines on EuRoC V1_02_medium: ahrs's Mahony and Madgwick filters over the real IMU, with and without a
//! heading reference, scored against the ground truth: attitude RMSE, split into tilt and heading, and the final gyro
//! bias against b_w.
//!
//! `cargo run --release -p examples --example euroc_baselines`

use examples::euroc::{self, Baseline, Recording};

/// The tilt error (angle between the estimated and the true world vertical in the body frame) and the heading error
/// (the twist about the world vertical of the world-frame error q_est q_true^-1), rad. The IMU's x axis points up, so
/// body z-y-x Euler yaw sits near its pitch = 90 deg singularity here and measures heading badly.
fn tilt_heading(truth: &[f64; 4], est: &[f64; 4]) -> (f64, f64) {
    let up = [0.0, 0.0, 1.0];
    let (a, b) = (euroc::rotate(&euroc::quat_conj(truth), &up), euroc::rotate(&euroc::quat_conj(est), &up));
    let cos = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).clamp(-1.0, 1.0);
    let d = euroc::quat_mul(est, &euroc::quat_conj(truth));
    let twist = 2.0 * d[3].atan2(d[0]);
    (cos.acos(), estimator_core::wrap_angle(twist))
}

fn rms_tilt_heading_deg(rec: &Recording, b: &Baseline) -> (f64, f64) {
    let (mut tilt, mut heading, mut n) = (0.0, 0.0, 0usize);
    for (&t, q) in b.t.iter().zip(&b.q) {
        if let Some(g) = euroc::truth_at(&rec.truth, t) {
            let (e_tilt, e_heading) = tilt_heading(&g.q, q);
            tilt += e_tilt * e_tilt;
            heading += e_heading * e_heading;
            n += 1;
        }
    }
    ((tilt / n as f64).sqrt().to_degrees(), (heading / n as f64).sqrt().to_degrees())
}

/// The bias estimate averaged over the last `window` seconds of the ground truth's span, rad/s.
fn late_bias(rec: &Recording, b: &Baseline, window: f64) -> [f64; 3] {
    let end = rec.truth.last().map_or(0.0, |g| g.t);
    let late: Vec<_> = b.t.iter().zip(&b.bias).filter(|(t, _)| **t > end - window && **t <= end).collect();
    [0, 1, 2].map(|k| late.iter().map(|(_, b)| b[k]).sum::<f64>() / late.len() as f64)
}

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

//! The batch fit on the real flight: EuRoC V1_02_medium's three gyro biases, as constants of the
//! attitude filter (`models::attitude::AttitudeEkf`, which holds them known), and the
//! accelerometer's standard deviation as a gravity sensor on each axis, autotuned: maximum
//! likelihood over the whole flight's gyro and the gravity samples the online filter fuses, with
//! no heading reference (the batch takes one observation). Beside it, the online gyro-bias EKF on
//! the same measurements, and the ground truth's b_w.
//!
//! `cargo run --release -p examples --example euroc_batch`

use estimator_core::offline::batch::Solution;
use estimator_core::offline::batch::{Batch, Event, Tune};
use estimator_core::{InputNoise, ProcessNoise};
use examples::attitude::{Fusion, Settings, run_ekf};
use examples::euroc;
use models::attitude::*;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rec = euroc::load()?;
    let settings = Settings { heading_rate: None, ..Settings::default() };
    let first = rec.truth.first().ok_or("no ground truth")?;
    let q0 = first.q;
    let (d, g) = (settings.gyro_density, settings.gravity_std);
    let filter = AttitudeEkf::new(AttitudeEkfInit {
        mean: AttitudeEkfAugmented { q_w: q0[0], q_x: q0[1], q_y: q0[2], q_z: q0[3] },
        std: AttitudeEkfTangent { q_x: 0.01, q_y: 0.01, q_z: 0.01 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(AttitudeInput { w_x: d, w_y: d, w_z: d }),
        params: AttitudeParams::default(),
        measurement_noise: AttitudeNoise {
            gravity: Gravity { f_x: g, f_y: g, f_z: g },
            heading: Heading { azimuth: settings.heading_std },
        },
    })?;
    // The online filter's schedule: at each IMU sample its gravity update, if picked, then the
    // step to the next sample under this sample's rate.
    let mut fusion = Fusion::new(&rec, &settings)?;
    let mut log = Vec::new();
    for k in fusion.start..rec.imu.len() {
        if let Some(z) = fusion.at(k).gravity {
            log.push(Event::Update { z, data: GravityData {} });
        }
        let Some(next) = rec.imu.get(k + 1) else { break };
        let w = rec.imu[k].gyro;
        log.push(Event::Predict {
            input: AttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] },
            dt: next.t - rec.imu[k].t,
        });
    }
    let biases = ["b_x", "b_y", "b_z"];
    let mut fits: Vec<(Solution, f64)> = Vec::new();
    for tune in [Tune::default(), Tune { measurement: true, ..Tune::default() }] {
        let started = Instant::now();
        let fit = Batch::new(&filter, &log, &biases).tune(tune).solve(100)?;
        fits.push((fit, started.elapsed().as_secs_f64()));
    }
    let online = run_ekf(&rec, &settings)?;
    let (b, sd) = (
        online.estimate.bias.last().copied().unwrap_or([f64::NAN; 3]),
        online.bias_std.last().copied().unwrap_or([f64::NAN; 3]),
    );
    let n = rec.truth.len() as f64;
    let mean_bw: Vec<f64> = (0..3).map(|i| rec.truth.iter().map(|t| t.bias[i]).sum::<f64>() / n).collect();
    let end = rec.truth.last().ok_or("no ground truth")?;
    println!(
        "EuRoC V1_02_medium, {:.1} s of flight: {} events, {} gravity samples fused, no heading reference",
        end.t - first.t,
        log.len(),
        fits[0].0.measurements
    );
    for ((fit, seconds), name) in fits.iter().zip(["gravity sigma as set", "gravity sigma autotuned"]) {
        println!(
            "batch, {name}: {} L-BFGS iterations, {} evaluations, {seconds:.1} s; -ln L {:.1}",
            fit.iterations, fit.evaluations, fit.negative_log_likelihood
        );
    }
    println!();
    println!(
        "| quantity | batch, gravity sigma {g} m/s^2 (set) | batch, gravity sigma autotuned | online EKF at the end | ground truth b_w: mean over the flight, end |"
    );
    println!("|---|---|---|---|---|");
    let cell = |e: &estimator_core::offline::batch::Estimate, truth: f64| {
        format!(
            "{:+.5} +- {:.5} ({:+.1} sigma); robust +- {:.5} ({:+.1})",
            e.value,
            e.sigma,
            (e.value - truth) / e.sigma,
            e.robust_sigma,
            (e.value - truth) / e.robust_sigma
        )
    };
    for (i, axis) in biases.iter().enumerate() {
        println!(
            "| {axis} [rad/s] | {} | {} | {:+.5} +- {:.5} ({:+.1} sigma) | {:+.5}, {:+.5} |",
            cell(&fits[0].0.estimates[i], mean_bw[i]),
            cell(&fits[1].0.estimates[i], mean_bw[i]),
            b[i],
            sd[i],
            (b[i] - mean_bw[i]) / sd[i],
            mean_bw[i],
            end.bias[i]
        );
    }
    for e in &fits[1].0.estimates[3..] {
        println!("| {} [m/s^2] | {g} (set) | {:.3} +- {:.3} | {g} (set) | |", e.name, e.value, e.sigma);
    }
    Ok(())
}

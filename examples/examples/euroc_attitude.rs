//! The 3-D lecture case on EuRoC V1_02_medium: the attitude and gyro-bias error-state EKF
//! (datasheet noise densities, gravity from the accelerometer, a 1 Hz heading reference) beside
//! what users of the field run (ahrs's Mahony with its bias integral, Madgwick) and the lecture's
//! offline calibration (the gyro averaged at rest), scored against the ground truth.
//!
//! `cargo run --release -p examples --example euroc_attitude` prints the table and writes
//! `out/euroc/{biases,attitude_error}.svg`.

use estimator_plots::{BandSeries, Panel, bands};
use examples::attitude::{EkfRun, Settings, mean_finite, run_ekf, stationary_average};
use examples::euroc::{self, Baseline, Recording, late_bias, rms_tilt_heading_deg, rotation_angle_between, truth_at};
use std::path::Path;

/// One row of the table.
fn row(rec: &Recording, name: &str, heading: &str, b: &Baseline, nees: Option<(f64, f64)>) {
    let end = rec.truth.last().map_or([f64::NAN; 3], |g| g.bias);
    let bias = late_bias(rec, b, 10.0);
    let (tilt, head) = rms_tilt_heading_deg(rec, b);
    let rmse = euroc::attitude_rmse(rec, &b.t, &b.q).to_degrees();
    let nees = nees.map_or("-".to_string(), |(a, b)| format!("{a:.1} / {b:.1}"));
    let d = [0, 1, 2].map(|k| bias[k] - end[k]);
    println!(
        "| {name} | {heading} | {rmse:.2} | {tilt:.2} | {head:.2} | ({:+.4}, {:+.4}, {:+.4}) | {nees} |",
        d[0], d[1], d[2]
    );
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let rec = euroc::load()?;
    let settings = Settings::default();
    let ekf = run_ekf(&rec, &settings)?;
    let ekf_none = run_ekf(&rec, &Settings { heading_rate: None, ..settings })?;
    // x is the IMU's vertical axis: its bias and the turn about it are what gravity cannot see.
    let ekf_held = run_ekf(&rec, &Settings { heading_rate: None, considered_world: &["q_z"], ..settings })?;
    let ekf_held_bias =
        run_ekf(&rec, &Settings { heading_rate: None, considered: &["b_x"], considered_world: &["q_z"], ..settings })?;
    let ekf_every = run_ekf(&rec, &Settings { gravity_every: 1, gravity_window: f64::INFINITY, ..settings })?;
    let mahony = euroc::mahony(&rec, 0.5, 0.05, Some(200.0));
    let mahony_slow = euroc::mahony(&rec, 0.5, 0.05, Some(1.0));
    let mahony_none = euroc::mahony(&rec, 0.5, 0.05, None);
    let madgwick = euroc::madgwick(&rec, 0.1, Some(200.0));
    let resting = stationary_average(&rec);
    let end = rec.truth.last().ok_or("no ground truth")?;
    println!(
        "EuRoC V1_02_medium, {:.1} s of flight; ground-truth b_w at its end ({:.5}, {:.5}, {:.5}) rad/s",
        end.t - rec.truth[0].t,
        end.bias[0],
        end.bias[1],
        end.bias[2]
    );
    println!(
        "EKF: gyro {:.3e} rad/s/sqrt(Hz), bias walk {:.3e} rad/s^2/sqrt(Hz) (datasheet); gravity every {} samples within {} m/s^2 of g, {} m/s^2; heading {} rad",
        settings.gyro_density,
        settings.bias_walk,
        settings.gravity_every,
        settings.gravity_window,
        settings.gravity_std,
        settings.heading_std
    );
    println!();
    println!(
        "| filter | heading reference | attitude RMSE [deg] | tilt [deg] | heading [deg] | bias - b_w, last 10 s [rad/s] | ANEES attitude / bias (3 each) |"
    );
    println!("|---|---|---|---|---|---|---|");
    let nees = |r: &EkfRun| Some((mean_finite(&r.nees_attitude), mean_finite(&r.nees_bias)));
    row(&rec, "EKF, datasheet densities", "1 Hz", &ekf.estimate, nees(&ekf));
    row(&rec, "EKF, every accelerometer sample", "1 Hz", &ekf_every.estimate, nees(&ekf_every));
    row(&rec, "EKF, datasheet densities", "none", &ekf_none.estimate, nees(&ekf_none));
    row(&rec, "EKF, the world's yaw held", "none", &ekf_held.estimate, nees(&ekf_held));
    row(&rec, "EKF, the world's yaw and the vertical bias held", "none", &ekf_held_bias.estimate, nees(&ekf_held_bias));
    row(&rec, "Mahony kp 0.5 ki 0.05", "200 Hz", &mahony, None);
    row(&rec, "Mahony kp 0.5 ki 0.05", "1 Hz", &mahony_slow, None);
    row(&rec, "Mahony kp 0.5 ki 0.05", "none", &mahony_none, None);
    row(&rec, "Madgwick beta 0.1 (no bias)", "200 Hz", &madgwick, None);
    row(&rec, "gyro averaged at rest, integrated", "none", &resting, None);
    println!();
    for (name, r) in [
        ("EKF", &ekf),
        ("EKF without heading", &ekf_none),
        ("EKF without heading, world yaw held", &ekf_held),
        ("EKF without heading, world yaw and b_x held", &ekf_held_bias),
    ] {
        let sd = r.bias_std.last().copied().unwrap_or([f64::NAN; 3]);
        println!(
            "{name}: final bias sigma ({:.1e}, {:.1e}, {:.1e}) rad/s; {} gravity and {} heading updates",
            sd[0], sd[1], sd[2], r.gravity_updates, r.heading_updates
        );
    }

    let dir = Path::new("out/euroc");
    std::fs::create_dir_all(dir)?;
    // Every 10th sample (20 Hz) is plenty for the figures.
    let every = |v: &[f64]| v.iter().step_by(10).copied().collect::<Vec<f64>>();
    let times = every(&ekf.estimate.t);
    let mahony_times = every(&mahony.t);
    let deg = 180.0 / std::f64::consts::PI;
    let panels: Vec<Panel> = ["x", "y", "z"]
        .iter()
        .enumerate()
        .map(|(k, axis)| Panel {
            title: format!("gyro bias b_{axis} [deg/s]: EKF +-2 sigma, Mahony, ground truth b_w"),
            y_label: "deg/s".into(),
            series: vec![
                BandSeries {
                    label: "EKF",
                    times: &times,
                    estimates: ekf.estimate.bias.iter().step_by(10).map(|b| b[k] * deg).collect(),
                    sigmas: ekf.bias_std.iter().step_by(10).map(|s| s[k] * deg).collect(),
                    color: 0,
                },
                BandSeries {
                    label: "Mahony (200 Hz heading)",
                    times: &mahony_times,
                    estimates: mahony.bias.iter().step_by(10).map(|b| b[k] * deg).collect(),
                    sigmas: vec![0.0; mahony_times.len()],
                    color: 1,
                },
            ],
            reference: Some(("b_w".into(), rec.truth.iter().step_by(10).map(|g| (g.t, g.bias[k] * deg)).collect())),
        })
        .collect();
    bands(&dir.join("biases.svg"), &panels)?;
    let error = |b: &Baseline| -> Vec<f64> {
        b.t.iter()
            .zip(&b.q)
            .step_by(10)
            .map(|(&t, q)| truth_at(&rec.truth, t).map_or(f64::NAN, |g| rotation_angle_between(&g.q, q) * deg))
            .collect()
    };
    let sigma_total: Vec<f64> =
        ekf.attitude_std.iter().step_by(10).map(|s| (s[0] * s[0] + s[1] * s[1] + s[2] * s[2]).sqrt() * deg).collect();
    let panel = Panel {
        title: "attitude error against the ground truth [deg]; the EKF's band is +-2 times its total attitude sigma"
            .into(),
        y_label: "deg".into(),
        series: vec![
            BandSeries { label: "EKF", times: &times, estimates: error(&ekf.estimate), sigmas: sigma_total, color: 0 },
            BandSeries {
                label: "Mahony (200 Hz heading)",
                times: &mahony_times,
                estimates: error(&mahony),
                sigmas: vec![0.0; mahony_times.len()],
                color: 1,
            },
        ],
        reference: None,
    };
    bands(&dir.join("attitude_error.svg"), &[panel])?;
    println!("wrote out/euroc/biases.svg and out/euroc/attitude_error.svg");
    Ok(())
}

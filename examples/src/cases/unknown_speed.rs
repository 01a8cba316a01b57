//! "Suppose we do not have a speed sensor": the speed v is augmented as a random-walk state and
//! estimated from the gyro and the landmarks alone.

use super::ParamTrack;
use crate::lecture::Scenario;
use estimator_core::EstimatorError;
use estimator_core::KalmanFilter;
use estimator_core::noise::{density_from_per_step_rate, density_from_sample_std};
use estimator_core::sim;
use estimator_core::{InputNoise, ProcessNoise};
use std::f64::consts::PI;

estimator_core::model! {
    /// A unicycle with no speed sensor: the speed is a parameter, only the turn rate is measured.
    pub model NoSpeedSensor {
        states { x, y, #[angle] phi }
        inputs { omega }
        params {
            /// Forward speed [m/s].
            v = 0.0,
        }
        process(dt) {
            x = x + dt * v * phi.cos();
            y = y + dt * v * phi.sin();
            phi = phi + dt * omega;
        }
        observation RangeBearing(xa, ya) {
            range = ((xa - x).powi(2) + (ya - y).powi(2)).sqrt();
            #[angle] bearing = (ya - y).atan2(xa - x) - phi;
        }
        filter SpeedEkf estimates { v }
    }
}

/// The true speed: 1 m/s with a slow +-0.3 m/s swell, period 40 s.
pub fn true_speed(t: f64) -> f64 {
    1.0 + 0.3 * (2.0 * PI * t / 40.0).sin()
}

/// Drives the lecture's loop (without the stationary start) and estimates v from v = 0.
pub fn run(seed: u64, v_drift: f64) -> Result<ParamTrack, EstimatorError> {
    let scenario = Scenario { stationary: 0.0, ..Scenario::lecture(seed) };
    let mut rng = sim::rng(seed);
    let truth = sim::simulate::<NoSpeedSensor, 3, 1, 1>(
        NoSpeedSensorState { x: 0.0, y: 0.0, phi: 0.0 },
        scenario.steps(),
        scenario.dt,
        |t| NoSpeedSensorParams { v: true_speed(t) },
        |t, _, _| NoSpeedSensorInput {
            omega: 2.0 * PI / scenario.loop_period * (1.0 + 0.5 * (2.0 * PI * t / 17.0).sin()),
        },
        &NoSpeedSensorInput { omega: scenario.input_std.omega },
        &mut rng,
    );
    let std = RangeBearing { range: scenario.lidar_std.range, bearing: scenario.lidar_std.bearing };
    let measurements =
        sim::observe::<NoSpeedSensor, RangeBearing, 3, 1, 1, 2, 2>(&truth, &scenario.lidar(std), &mut rng);
    let mut ekf = SpeedEkf::new(SpeedEkfInit {
        mean: SpeedEkfAugmented { x: 0.0, y: 0.0, phi: 0.0, v: 0.0 },
        std: SpeedEkfAugmented { x: 0.05, y: 0.05, phi: 0.02, v: 2.0 },
        // The speed's random-walk rate and the gyro's per-sample sigma, as densities on the sample period.
        process_noise: ProcessNoise::Density(SpeedEkfAugmented {
            v: density_from_per_step_rate(v_drift, scenario.dt),
            ..Default::default()
        }),
        input_noise: InputNoise::Density(NoSpeedSensorInput {
            omega: density_from_sample_std(scenario.input_std.omega, scenario.dt),
        }),
        params: NoSpeedSensorParams::default(),
        measurement_noise: NoSpeedSensorNoise { range_bearing: std },
    })?;
    let mut track = ParamTrack::default();
    sim::replay(
        &mut ekf,
        &truth,
        &measurements,
        None,
        |_, _| {},
        |k, ekf| {
            if k % 20 == 0 {
                track.push(truth.time(k), ekf.params().v, ekf.std().v, truth.params[k].v);
            }
        },
    )?;
    Ok(track)
}

//! The lecture's "think about it": the lidar is not aligned with the chassis, by an angle alpha we
//! do not know. It enters only the bearing; the heading is pinned by the motion through the ranges,
//! so alpha separates from phi and is estimated together with the gyro bias.

use super::ParamTrack;
use crate::lecture::{Scenario, deg};
use estimator_core::EstimatorError;
use estimator_core::KalmanFilter;
use estimator_core::noise::{density_from_per_step_rate, density_from_sample_std};
use estimator_core::sim;
use estimator_core::{InputNoise, ProcessNoise};

estimator_core::model! {
    /// A unicycle whose gyro reads omega + b and whose lidar is rotated by alpha from the chassis.
    pub model MisalignedLidar {
        states { x, y, #[angle] phi }
        inputs { v, omega }
        params {
            /// Gyro bias [rad/s].
            b = 0.0,
            /// Lidar misalignment \[rad\].
            #[angle] alpha = 0.0,
        }
        process(dt) {
            x = x + dt * v * phi.cos();
            y = y + dt * v * phi.sin();
            phi = phi + dt * (omega - b);
        }
        observation RangeBearing(xa, ya) {
            range = ((xa - x).powi(2) + (ya - y).powi(2)).sqrt();
            #[angle] bearing = (ya - y).atan2(xa - x) - phi - alpha;
        }
        filter BiasAlignmentEkf estimates { b, alpha }
    }
}

/// The tracks of the bias and the misalignment over one run.
pub struct Tracks {
    /// The gyro bias's.
    pub bias: ParamTrack,
    /// The lidar misalignment's.
    pub alpha: ParamTrack,
}

/// The lecture's loop with a 0.4 deg/s bias and a lidar rotated by `alpha` \[rad\].
pub fn run(seed: u64, alpha: f64) -> Result<Tracks, EstimatorError> {
    let scenario = Scenario::lecture(seed);
    let mut rng = sim::rng(seed);
    let lecture = scenario.simulate();
    // The same motion as the lecture's scenario: its noiseless speed and gyro.
    let truth_inputs = lecture.sim.true_inputs.clone();
    let input_std = MisalignedLidarInput { v: scenario.input_std.v, omega: scenario.input_std.omega };
    let truth = sim::simulate::<MisalignedLidar, 3, 2, 2>(
        MisalignedLidarState { x: 0.0, y: 0.0, phi: 0.0 },
        scenario.steps(),
        scenario.dt,
        |_| MisalignedLidarParams { b: deg(0.4), alpha },
        |t, _, _| {
            let u = truth_inputs[((t / scenario.dt).round() as usize).min(truth_inputs.len() - 1)];
            MisalignedLidarInput { v: u.v, omega: u.omega }
        },
        &input_std,
        &mut rng,
    );
    let std = RangeBearing { range: scenario.lidar_std.range, bearing: scenario.lidar_std.bearing };
    let measurements =
        sim::observe::<MisalignedLidar, RangeBearing, 3, 2, 2, 2, 2>(&truth, &scenario.lidar(std), &mut rng);
    let mut ekf = BiasAlignmentEkf::new(BiasAlignmentEkfInit {
        mean: BiasAlignmentEkfAugmented { x: 0.0, y: 0.0, phi: 0.0, b: 0.0, alpha: 0.0 },
        std: BiasAlignmentEkfAugmented { x: 0.05, y: 0.05, phi: deg(1.0), b: deg(1.0), alpha: deg(5.0) },
        // The lecture's tuning, as densities on the scenario's sample period (same numbers per step).
        process_noise: ProcessNoise::Density(BiasAlignmentEkfAugmented {
            b: density_from_per_step_rate(deg(1.0) / 600.0, scenario.dt),
            ..Default::default()
        }),
        input_noise: InputNoise::Density(MisalignedLidarInput {
            v: density_from_sample_std(input_std.v, scenario.dt),
            omega: density_from_sample_std(input_std.omega, scenario.dt),
        }),
        params: MisalignedLidarParams::default(),
        measurement_noise: MisalignedLidarNoise { range_bearing: std },
    })?;
    let (mut bias, mut alpha_track) = (ParamTrack::default(), ParamTrack::default());
    sim::replay(
        &mut ekf,
        &truth,
        &measurements,
        None,
        |_, _| {},
        |k, ekf| {
            if k % 20 == 0 {
                let (p, s, t) = (ekf.params(), ekf.std(), truth.params[k]);
                bias.push(truth.time(k), p.b, s.b, t.b);
                alpha_track.push(truth.time(k), p.alpha, s.alpha, t.alpha);
            }
        },
    )?;
    Ok(Tracks { bias, alpha: alpha_track })
}

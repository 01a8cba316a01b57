//! The lecture's tutorial problem: a pendulum whose friction changes during operation to a value we
//! do not know. Continuous time, RK4; the friction is a random-walk parameter, so with q > 0 the
//! estimate follows the change, and with q = 0 it does not.

use super::ParamTrack;
use estimator_core::EstimatorError;
use estimator_core::KalmanFilter;
use estimator_core::noise::density_from_per_step_rate;
use estimator_core::sim::{self, Sensor};
use estimator_core::{InputNoise, ProcessNoise};

estimator_core::model! {
    /// A pendulum with viscous friction `k` per unit inertia; theta = 0 hangs down.
    pub model Pendulum {
        states { #[angle] theta, omega }
        params {
            /// Viscous friction per unit inertia [1/s].
            k = 0.0,
            /// g / l [1/s^2].
            g_over_l = 9.81,
        }
        dynamics(rk4) {
            theta = omega;
            omega = -g_over_l * theta.sin() - k * omega;
        }
        /// An encoder on the pivot.
        observation Encoder() {
            #[angle] angle = theta;
        }
        filter FrictionEkf estimates { k }
    }
}

/// The run: k steps from `k_before` to `k_after` at `switch_at`.
#[derive(Debug, Clone, Copy)]
pub struct FrictionChange {
    /// The simulation's seed.
    pub seed: u64,
    /// The step \[s\].
    pub dt: f64,
    /// The run's length \[s\].
    pub duration: f64,
    /// When the friction changes \[s\].
    pub switch_at: f64,
    /// The friction before \[1/s\].
    pub k_before: f64,
    /// The friction after \[1/s\].
    pub k_after: f64,
    /// The encoder's standard deviation \[rad\].
    pub encoder_std: f64,
    /// Random-walk rate of k in the filter [1/s per s]; 0 says "friction is constant".
    pub k_drift: f64,
}

impl Default for FrictionChange {
    fn default() -> Self {
        FrictionChange {
            seed: 1,
            dt: 0.01,
            duration: 60.0,
            switch_at: 30.0,
            k_before: 0.05,
            k_after: 0.15,
            encoder_std: 0.005,
            k_drift: 0.2,
        }
    }
}

/// Simulates the swing and runs the friction filter from k = 0; returns the track of k.
pub fn run(c: &FrictionChange) -> Result<ParamTrack, EstimatorError> {
    let mut rng = sim::rng(c.seed);
    let params =
        |t: f64| PendulumParams { k: if t < c.switch_at { c.k_before } else { c.k_after }, ..Default::default() };
    let steps = (c.duration / c.dt).round() as usize;
    let truth = sim::simulate::<Pendulum, 2, 0, 2>(
        PendulumState { theta: 2.0, omega: 0.0 },
        steps,
        c.dt,
        params,
        |_, _, _| PendulumInput {},
        &PendulumInput {},
        &mut rng,
    );
    let sensor = Sensor {
        period: c.dt,
        std: Encoder { angle: c.encoder_std },
        candidates: vec![EncoderData {}],
        visible: Box::new(|_: &PendulumState, _: &EncoderData| true),
    };
    let measurements = sim::observe::<Pendulum, Encoder, 2, 0, 2, 1, 0>(&truth, &sensor, &mut rng);
    let mut ekf = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: 2.0, omega: 0.0, k: 0.0 },
        std: FrictionEkfAugmented { theta: 0.05, omega: 0.1, k: 0.5 },
        // k_drift is a rate per second on the 100 Hz step; as a density: k_drift sqrt(dt).
        process_noise: ProcessNoise::Density(FrictionEkfAugmented {
            k: density_from_per_step_rate(c.k_drift, c.dt),
            ..Default::default()
        }),
        input_noise: InputNoise::Density(PendulumInput {}),
        params: PendulumParams::default(),
        measurement_noise: PendulumNoise { encoder: Encoder { angle: c.encoder_std } },
    })?;
    let mut track = ParamTrack::default();
    sim::replay(
        &mut ekf,
        &truth,
        &measurements,
        None,
        |_, _| {},
        |k, ekf| {
            if k % 10 == 0 {
                track.push(truth.time(k), ekf.params().k, ekf.std().k, truth.params[k].k);
            }
        },
    )?;
    Ok(track)
}

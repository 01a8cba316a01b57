//! A user's own model, declared outside the project's `models` crate with `estimator-core` alone:
//! the lecture's pendulum whose viscous friction is unknown, in continuous time with RK4.
use estimator_core::KalmanFilter;
use estimator_core::{InputNoise, ProcessNoise};

estimator_core::model! {
    /// A pendulum with viscous friction `k`; theta = 0 hangs down. An encoder measures the angle.
    pub model Pendulum {
        states {
            /// Angle from the hanging position \[rad\].
            #[angle] theta,
            /// Angular rate [rad/s].
            omega,
        }
        params {
            /// Viscous friction per unit inertia [1/s].
            k = 0.0,
            /// Gravity [m/s^2].
            g = 9.81,
            /// Length \[m\].
            l = 1.0,
        }
        dynamics(rk4) {
            theta = omega;
            omega = -(g / l) * theta.sin() - k * omega;
        }
        /// The encoder's angle.
        observation Encoder() {
            #[angle] angle = theta;
        }
        /// Angle, rate and friction.
        filter FrictionEkf estimates { k }
    }
}

/// A deterministic Gaussian sequence (xorshift64* and Box-Muller), so the example needs no other crate.
pub struct Noise(u64);

impl Noise {
    /// Starts the sequence from a non-zero seed.
    pub fn new(seed: u64) -> Self {
        Noise(seed.max(1))
    }

    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        ((self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// A standard normal sample.
    pub fn gaussian(&mut self) -> f64 {
        let (u1, u2) = (self.uniform(), self.uniform());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
}

/// The true pendulum, integrated independently of the framework with a fine RK4 step.
pub fn true_step(theta: f64, omega: f64, k: f64, g_over_l: f64, dt: f64) -> (f64, f64) {
    let f = |t: f64, w: f64| (w, -g_over_l * t.sin() - k * w);
    let n = 10;
    let h = dt / n as f64;
    let (mut t, mut w) = (theta, omega);
    for _ in 0..n {
        let (a1, b1) = f(t, w);
        let (a2, b2) = f(t + 0.5 * h * a1, w + 0.5 * h * b1);
        let (a3, b3) = f(t + 0.5 * h * a2, w + 0.5 * h * b2);
        let (a4, b4) = f(t + h * a3, w + h * b3);
        t += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4);
        w += h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4);
    }
    (t, w)
}

/// Runs the friction filter on a simulated swing and returns it, with the true friction.
pub fn run_friction_filter(seconds: f64, seed: u64) -> Result<(FrictionEkf, f64), estimator_core::EstimatorError> {
    let (k_true, dt, sigma) = (0.3, 0.01, 0.01);
    let mut noise = Noise::new(seed);
    let mut ekf = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: 1.0, omega: 0.0, k: 0.0 },
        std: FrictionEkfAugmented { theta: 0.1, omega: 0.5, k: 1.0 },
        process_noise: ProcessNoise::Density(FrictionEkfAugmented::default()),
        input_noise: InputNoise::Density(PendulumInput {}),
        params: PendulumParams::default(),
        measurement_noise: PendulumNoise { encoder: Encoder { angle: sigma } },
    })?;
    let (mut theta, mut omega) = (1.2, 0.0);
    for _ in 0..(seconds / dt) as usize {
        (theta, omega) = true_step(theta, omega, k_true, 9.81, dt);
        ekf.predict(&PendulumInput {}, dt)?;
        let z = Encoder { angle: estimator_core::wrap_angle(theta + sigma * noise.gaussian()) };
        ekf.update(&z, &EncoderData {})?;
    }
    Ok((ekf, k_true))
}

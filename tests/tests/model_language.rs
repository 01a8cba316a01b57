//! The parts of the model language that the lecture's models do not use: Euler discretisation,
//! several observation models in one model, named constants, and the less common methods.

use estimator_core::KalmanFilter;
use estimator_core::nalgebra::SMatrix;
use estimator_core::{InputNoise, ProcessNoise};
use models::unicycle as discrete;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// A constant of the user's crate, used inside a body.
const MOUNT_ANGLE: f64 = 0.1;

estimator_core::model! {
    /// The unicycle in continuous time; Euler with step T is exactly the lecture's discrete model.
    pub model ContinuousUnicycle {
        states { x, y, #[angle] phi }
        inputs { v, omega }
        params { b = 0.0 }
        dynamics(euler) {
            x = v * phi.cos();
            y = v * phi.sin();
            phi = omega - b;
        }
        /// A position fix.
        observation Gps() {
            east = x;
            north = y;
        }
        /// A compass mounted at MOUNT_ANGLE, reading in (-pi, pi].
        observation Compass() {
            #[angle] heading = phi + MOUNT_ANGLE - std::f64::consts::PI + std::f64::consts::PI;
        }
        filter BiasEkf estimates { b }
    }
}

estimator_core::model! {
    /// Every less common method, to check the macro's rewriting against finite differences.
    model Methods {
        states { p, q }
        params { c = 0.5 }
        process(dt) {
            let r = (p * p + q * q + 1.0).sqrt();
            p = p + dt * (q.tanh() + r.ln() - c.exp() * p.abs() + q.powf(2.0) + p.mul_add(q, c));
            q = q + dt * (p.atan2(q + 2.0) + (r.powd(c) - r.log(10.0)) + (-p).sin().powi(3) + q.cosh().recip());
        }
        observation Both() {
            s = p.cbrt() * q.exp2() + (p - q).asinh() + (0.1 * p).atanh();
        }
        filter Ekf estimates { c }
    }
}

fn init_continuous(x: f64, y: f64, phi: f64, b: f64) -> BiasEkf {
    BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x, y, phi, b },
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.01 },
        process_noise: ProcessNoise::Density(BiasEkfAugmented { b: 1e-4, ..Default::default() }),
        input_noise: InputNoise::Density(ContinuousUnicycleInput { v: 0.05, omega: 0.02 }),
        params: ContinuousUnicycleParams::default(),
        noise: ContinuousUnicycleNoise { gps: Gps { east: 0.5, north: 0.5 }, compass: Compass { heading: 0.02 } },
    })
    .expect("valid")
}

#[test]
fn euler_discretisation_equals_the_discrete_model() {
    let mut rng = StdRng::seed_from_u64(21);
    for _ in 0..200 {
        let (x, y, phi, b) =
            (rng.random_range(-9.0..9.0), rng.random_range(-9.0..9.0), rng.random_range(-3.0..3.0), 0.01);
        let (v, omega, dt) = (rng.random_range(-2.0..2.0), rng.random_range(-1.0..1.0), rng.random_range(0.001..0.1));
        let continuous = init_continuous(x, y, phi, b).process_jacobians(&ContinuousUnicycleInput { v, omega }, dt);
        let lecture = discrete::BiasEkf::new(discrete::BiasEkfInit {
            mean: discrete::BiasEkfAugmented { x, y, phi, b },
            std: discrete::BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 0.01 },
            process_noise: ProcessNoise::Density(discrete::BiasEkfAugmented::default()),
            input_noise: InputNoise::Density(discrete::UnicycleInput::default()),
            params: discrete::UnicycleParams::default(),
            noise: discrete::UnicycleNoise::default(),
        })
        .expect("valid")
        .process_jacobians(&discrete::UnicycleInput { v, omega }, dt);
        assert!((continuous.mean - lecture.mean).norm() < 1e-14);
        assert!((continuous.state - lecture.state).norm() < 1e-14);
        assert!((continuous.input - lecture.input).norm() < 1e-14);
    }
}

#[test]
fn several_observation_models_update_one_filter() {
    let mut ekf = init_continuous(0.0, 0.0, 0.0, 0.0);
    let gps = ekf.update(&Gps { east: 0.3, north: -0.2 }, &GpsData {}).expect("finite");
    // From (0, 0) the fix's residual is the fix itself: z - h(x) with h = (x, y).
    assert_eq!((gps.residual[0], gps.residual[1]), (0.3, -0.2));
    assert!(ekf.state().x > 0.0 && ekf.state().y < 0.0, "the fix pulled the position");
    // The compass reads phi + MOUNT_ANGLE: a reading of MOUNT_ANGLE + 0.05 says phi is near 0.05.
    let compass = ekf.update(&Compass { heading: MOUNT_ANGLE + 0.05 }, &CompassData {}).expect("finite");
    assert!((compass.residual[0] - 0.05).abs() < 1e-12, "h = phi + MOUNT_ANGLE: residual {}", compass.residual[0]);
    let (_, h) = ekf.observation_jacobian::<Compass, 1, 0>(&CompassData {});
    assert_eq!(h, SMatrix::<f64, 1, 4>::new(0.0, 0.0, 1.0, 0.0));
}

#[test]
fn less_common_methods_differentiate_correctly() {
    let mut rng = StdRng::seed_from_u64(22);
    for _ in 0..300 {
        let (p, q, c) = (rng.random_range(0.1..0.9), rng.random_range(0.1..0.9), rng.random_range(0.2..0.8));
        let ekf = Ekf::new(EkfInit {
            mean: EkfAugmented { p, q, c },
            std: EkfAugmented { p: 0.1, q: 0.1, c: 0.1 },
            process_noise: ProcessNoise::Density(EkfAugmented::default()),
            input_noise: InputNoise::Density(MethodsInput {}),
            params: MethodsParams::default(),
            noise: MethodsNoise { both: Both { s: 0.1 } },
        })
        .expect("valid");
        let (ad, fd) =
            (ekf.process_jacobians(&MethodsInput {}, 0.1), ekf.process_jacobians_fd(&MethodsInput {}, 0.1, 1e-6));
        assert!((ad.mean - fd.mean).norm() < 1e-12, "the f64 and dual evaluations agree");
        assert!((ad.state - fd.state).norm() < 1e-7, "{} vs {}", ad.state, fd.state);
        let (h, h_ad) = ekf.observation_jacobian::<Both, 1, 0>(&BothData {});
        let (_, h_fd) = ekf.observation_jacobian_fd::<Both, 1, 0>(&BothData {}, 1e-6);
        assert!((h_ad - h_fd).norm() < 1e-7, "{h_ad} vs {h_fd}");
        let expected = p.cbrt() * q.exp2() + (p - q).asinh() + (0.1 * p).atanh();
        assert!((h[0] - expected).abs() < 1e-14);
    }
}

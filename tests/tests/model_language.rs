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
        measurement_noise: ContinuousUnicycleNoise {
            gps: Gps { east: 0.5, north: 0.5 },
            compass: Compass { heading: 0.02 },
        },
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
            measurement_noise: discrete::UnicycleNoise::default(),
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
            measurement_noise: MethodsNoise { both: Both { s: 0.1 } },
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

mod vectors {
    //! Vector outputs and vector data: `f[3] = [x, y, z];` is three equations f_x, f_y, f_z, and
    //! `Heading(c[3])` the data c_x, c_y, c_z, so this model is `models::attitude` written
    //! compactly, and its filter equals that one's step for step.
    use estimator_core::KalmanFilter;
    use estimator_core::{InputNoise, ProcessNoise};

    estimator_core::model! {
        pub model CompactAttitude {
            states { #[rotation] q }
            inputs { w[3] }
            params { b[3] = 0.0, g = 9.81 }
            dynamics(rk4) {
                let wx = w_x - b_x;
                let wy = w_y - b_y;
                let wz = w_z - b_z;
                q_w = -0.5 * (q_x * wx + q_y * wy + q_z * wz);
                q_x = 0.5 * (q_w * wx + q_y * wz - q_z * wy);
                q_y = 0.5 * (q_w * wy - q_x * wz + q_z * wx);
                q_z = 0.5 * (q_w * wz + q_x * wy - q_y * wx);
            }
            observation Gravity() {
                f[3] = [
                    g * 2.0 * (q_x * q_z - q_w * q_y),
                    g * 2.0 * (q_y * q_z + q_w * q_x),
                    g * (1.0 - 2.0 * (q_x * q_x + q_y * q_y)),
                ];
            }
            observation Heading(c[3]) {
                let east = 2.0 * (q_x * q_y + q_w * q_z) * c_x + (1.0 - 2.0 * (q_x * q_x + q_z * q_z)) * c_y
                    + 2.0 * (q_y * q_z - q_w * q_x) * c_z;
                let north = (1.0 - 2.0 * (q_y * q_y + q_z * q_z)) * c_x + 2.0 * (q_x * q_y - q_w * q_z) * c_y
                    + 2.0 * (q_x * q_z + q_w * q_y) * c_z;
                #[angle] azimuth = east.atan2(north);
            }
            filter CompactEkf estimates { b }
        }
    }

    #[test]
    fn vector_outputs_and_data_are_their_components() {
        use models::attitude as scalar;
        assert_eq!(<Gravity as estimator_core::NamedVector<3>>::NAMES, ["f_x", "f_y", "f_z"]);
        assert_eq!(<HeadingData as estimator_core::NamedVector<3>>::NAMES, ["c_x", "c_y", "c_z"]);
        let q = [0.9, 0.1, -0.3, (1.0f64 - 0.81 - 0.01 - 0.09).sqrt()];
        let mut compact = CompactEkf::new(CompactEkfInit {
            mean: CompactEkfAugmented { q_w: q[0], q_x: q[1], q_y: q[2], q_z: q[3], ..Default::default() },
            std: CompactEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1, b_x: 0.01, b_y: 0.01, b_z: 0.01 },
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::Density(CompactAttitudeInput { w_x: 1e-3, w_y: 1e-3, w_z: 1e-3 }),
            params: CompactAttitudeParams::default(),
            measurement_noise: CompactAttitudeNoise {
                gravity: Gravity { f_x: 0.05, f_y: 0.05, f_z: 0.05 },
                heading: Heading { azimuth: 0.02 },
            },
        })
        .expect("valid");
        let mut reference = scalar::GyroBiasEkf::new(scalar::GyroBiasEkfInit {
            mean: scalar::GyroBiasEkfAugmented { q_w: q[0], q_x: q[1], q_y: q[2], q_z: q[3], ..Default::default() },
            std: scalar::GyroBiasEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1, b_x: 0.01, b_y: 0.01, b_z: 0.01 },
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::Density(scalar::AttitudeInput { w_x: 1e-3, w_y: 1e-3, w_z: 1e-3 }),
            params: scalar::AttitudeParams::default(),
            measurement_noise: scalar::AttitudeNoise {
                gravity: scalar::Gravity { f_x: 0.05, f_y: 0.05, f_z: 0.05 },
                heading: scalar::Heading { azimuth: 0.02 },
            },
        })
        .expect("valid");
        for k in 0..200 {
            let t = k as f64 * 0.01;
            let w = [0.3 * t.cos(), -0.2, 0.25 * t.sin()];
            compact.predict(&CompactAttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] }, 0.01).expect("predict");
            reference.predict(&scalar::AttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] }, 0.01).expect("predict");
            let f = [0.3 + 0.01 * t, -0.2, 9.7];
            compact.update(&Gravity { f_x: f[0], f_y: f[1], f_z: f[2] }, &GravityData {}).expect("gravity");
            reference
                .update(&scalar::Gravity { f_x: f[0], f_y: f[1], f_z: f[2] }, &scalar::GravityData {})
                .expect("gravity");
            if k % 20 == 19 {
                let c = HeadingData { c_x: 0.0, c_y: 1.0, c_z: 0.0 };
                compact.update(&Heading { azimuth: 0.4 }, &c).expect("heading");
                let c = scalar::HeadingData { c_x: 0.0, c_y: 1.0, c_z: 0.0 };
                reference.update(&scalar::Heading { azimuth: 0.4 }, &c).expect("heading");
            }
        }
        assert_eq!(compact.mean(), reference.mean());
        assert_eq!(compact.covariance(), reference.covariance());
    }
}

//! A `#[positive]` parameter beside a rotation, in the one filter: the gyroscope's scale factor s
//! (the true rate is s (w - b)) estimated as ln s beside the attitude and the biases. Its
//! Jacobians on the tangent space against central differences through the chart (which never use
//! the chain rule's slope), the same filter with dual-number Jacobians against the symbolic ones,
//! and a simulated swinging run in which s is found within its sigma and stays positive.

use estimator_core::nalgebra::{Vector3, Vector4};
use estimator_core::rotation::{exp, multiply};
use estimator_core::sim::rng;
use estimator_core::{InputNoise, Jacobians, ProcessNoise, Transform};
use estimator_core::{KalmanFilter, NamedVector};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::attitude_common::{BIAS_WALK, DT, FORWARD, GYRO_DENSITY, measured_force, random_unit, yaw};

estimator_core::model! {
    /// Attitude kinematics with a gyroscope of unknown scale: dq/dt = q (x) [0; s (w - b)] / 2.
    model ScaledAttitude {
        states { #[rotation] q }
        inputs { w[3] }
        params {
            b[3] = 0.0,
            #[positive] s = 1.0,
            g = 9.81,
        }
        dynamics(rk4) {
            let wx = s * (w_x - b_x);
            let wy = s * (w_y - b_y);
            let wz = s * (w_z - b_z);
            q_w = -0.5 * (q_x * wx + q_y * wy + q_z * wz);
            q_x = 0.5 * (q_w * wx + q_y * wz - q_z * wy);
            q_y = 0.5 * (q_w * wy - q_x * wz + q_z * wx);
            q_z = 0.5 * (q_w * wz + q_x * wy - q_y * wx);
        }
        observation Gravity() {
            f_x = g * 2.0 * (q_x * q_z - q_w * q_y);
            f_y = g * 2.0 * (q_y * q_z + q_w * q_x);
            f_z = g * (1.0 - 2.0 * (q_x * q_x + q_y * q_y));
        }
        observation Heading(c_x, c_y, c_z) {
            let east = 2.0 * (q_x * q_y + q_w * q_z) * c_x + (1.0 - 2.0 * (q_x * q_x + q_z * q_z)) * c_y
                + 2.0 * (q_y * q_z - q_w * q_x) * c_z;
            let north = (1.0 - 2.0 * (q_y * q_y + q_z * q_z)) * c_x + 2.0 * (q_x * q_y - q_w * q_z) * c_y
                + 2.0 * (q_x * q_z + q_w * q_y) * c_z;
            #[angle] azimuth = east.atan2(north);
        }
        filter ScaleEkf estimates { b, s }
    }
}

const PRIOR_S: f64 = 1.0;
const PRIOR_S_STD: f64 = 0.2;

fn filter(q: Vector4<f64>, b: Vector3<f64>, s: f64) -> ScaleEkf {
    ScaleEkf::new(ScaleEkfInit {
        mean: ScaleEkfAugmented { q_w: q[0], q_x: q[1], q_y: q[2], q_z: q[3], b_x: b[0], b_y: b[1], b_z: b[2], s },
        std: ScaleEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1, b_x: 0.03, b_y: 0.03, b_z: 0.03, s: PRIOR_S_STD },
        process_noise: ProcessNoise::Density(ScaleEkfTangent {
            b_x: BIAS_WALK,
            b_y: BIAS_WALK,
            b_z: BIAS_WALK,
            ..Default::default()
        }),
        input_noise: InputNoise::Density(ScaledAttitudeInput {
            w_x: GYRO_DENSITY,
            w_y: GYRO_DENSITY,
            w_z: GYRO_DENSITY,
        }),
        params: ScaledAttitudeParams::default(),
        measurement_noise: ScaledAttitudeNoise {
            gravity: Gravity { f_x: 0.05, f_y: 0.05, f_z: 0.05 },
            heading: Heading { azimuth: 0.02 },
        },
    })
    .expect("valid init")
}

/// The filter holds s as ln s, in the mean's last slot, and reports it in its own units.
#[test]
fn the_scale_is_held_as_its_logarithm_beside_the_quaternion() {
    assert_eq!(<ScaleEkfSpec as estimator_core::Filter<4, 3, 5, 8, 7>>::TRANSFORMS[7], Transform::Log);
    let ekf = filter(Vector4::new(1.0, 0.0, 0.0, 0.0), Vector3::zeros(), 1.3);
    assert_eq!(ekf.mean()[7], 1.3f64.ln());
    assert_eq!(ekf.estimate().s, 1.3);
    // The lognormal's sigma: theta's is the one whose lognormal has k's (Transform::std_to_internal).
    let theta_std = ekf.covariance()[(6, 6)].sqrt();
    assert!((theta_std - Transform::Log.std_to_internal(1.3, PRIOR_S_STD)).abs() < 1e-15);
    assert!((ekf.std().s - PRIOR_S_STD).abs() < 1e-12, "{}", ekf.std().s);
    // A scale outside its domain is refused by name, and the filter is left as it was.
    let mut moved = ekf.clone();
    let bad = ScaleEkfAugmented { s: -1.0, ..ekf.estimate() };
    let err = moved.set_estimate(&bad).expect_err("a negative scale");
    assert!(matches!(err, estimator_core::EstimatorError::InvalidInit { field: "mean", name: "s", .. }), "{err}");
    assert_eq!(moved.mean(), ekf.mean());
}

/// J, Ju and H on the tangent space against central differences through the chart, at random
/// attitudes, biases, scales and rates: the column of ln s comes from the chain rule in the
/// generated path and from differences of the step in theta in the check.
#[test]
fn jacobians_of_the_scale_beside_the_rotation_agree_with_differences() {
    let mut rng = rng(11);
    for _ in 0..20 {
        let q = random_unit(&mut rng);
        let b = Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1));
        let ekf = filter(q, b, rng.random_range(0.5..2.0));
        let w = Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0));
        let u = ScaledAttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] };
        let a = ekf.process_jacobians(&u, 0.05);
        let fd = ekf.process_jacobians_fd(&u, 0.05, 1e-6);
        assert!((a.mean - fd.mean).norm() < 1e-14);
        assert!((a.state - fd.state).norm() < 1e-8, "{}\n{}", a.state, fd.state);
        assert!((a.input - fd.input).norm() < 1e-8);
        // The scale's column is not zero: s moves the attitude.
        assert!(a.state.column(6).norm() > 1e-3);
        let (_, h) = ekf.observation_jacobian::<Gravity, 3, 0>(&GravityData {});
        let (_, h_fd) = ekf.observation_jacobian_fd::<Gravity, 3, 0>(&GravityData {}, 1e-6);
        assert!((h - h_fd).norm() < 1e-7, "{h}\n{h_fd}");
        let c = HeadingData { c_x: 0.0, c_y: 1.0, c_z: 0.0 };
        let (_, h) = ekf.observation_jacobian::<Heading, 1, 3>(&c);
        let (_, h_fd) = ekf.observation_jacobian_fd::<Heading, 1, 3>(&c, 1e-6);
        assert!((h - h_fd).norm() < 1e-7 * h.norm().max(1.0), "{h}\n{h_fd}");
    }
}

/// `with_jacobians(Jacobians::Autodiff)` on the rotation filter: dual numbers through the
/// augmented model (ln s mapped back inside), composed with the same chart, give the generated
/// J, Ju and H to rounding, and the two filters stay together over a run.
#[test]
fn dual_number_jacobians_on_the_rotation_filter_agree_with_the_generated_ones() {
    let mut rng = rng(12);
    for _ in 0..20 {
        let q = random_unit(&mut rng);
        let b = Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1));
        let generated = filter(q, b, rng.random_range(0.5..2.0));
        let dual = generated.clone().with_jacobians(Jacobians::Autodiff);
        assert_eq!(dual.jacobians(), Jacobians::Autodiff);
        let w = Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0));
        let u = ScaledAttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] };
        let (a, d) = (generated.process_jacobians(&u, 0.05), dual.process_jacobians(&u, 0.05));
        assert!((a.mean - d.mean).norm() < 1e-15);
        assert!((a.state - d.state).norm() < 1e-12 && (a.input - d.input).norm() < 1e-12, "{}\n{}", a.state, d.state);
        let (_, ha) = generated.observation_jacobian::<Gravity, 3, 0>(&GravityData {});
        let (_, hd) = dual.observation_jacobian::<Gravity, 3, 0>(&GravityData {});
        assert!((ha - hd).norm() < 1e-12);
    }
    let q = random_unit(&mut rng);
    let mut generated = filter(q, Vector3::zeros(), 1.0);
    let mut dual = generated.clone().with_jacobians(Jacobians::Autodiff);
    for k in 0..400 {
        let t = k as f64 * DT;
        let u = ScaledAttitudeInput { w_x: (1.1 * t).cos(), w_y: 0.6 * (0.7 * t).sin(), w_z: 0.3 };
        generated.predict(&u, DT).expect("predict");
        dual.predict(&u, DT).expect("predict");
        if k % 4 == 3 {
            let z = Gravity { f_x: 0.3, f_y: -0.2, f_z: 9.7 };
            generated.update(&z, &GravityData {}).expect("update");
            dual.update(&z, &GravityData {}).expect("update");
        }
    }
    assert!((generated.mean() - dual.mean()).norm() < 1e-9, "{}\n{}", generated.mean(), dual.mean());
    assert!((generated.covariance() - dual.covariance()).norm() < 1e-9);
}

/// A swinging platform whose gyroscope reads 8 % low (s = 1.08), with gravity at 50 Hz and a
/// heading reference at 1 Hz: from s = 1.0 +- 0.2 the filter finds s within 3 sigma over several
/// seeds, its sigma far below the prior's, and the scale never leaves its domain.
#[test]
fn the_scale_is_found_on_a_swinging_platform() {
    let true_s = 1.08;
    for seed in 0..6 {
        let mut rng = rng(100 + seed);
        let normal = |rng: &mut rand::rngs::StdRng| rng.sample::<f64, _>(StandardNormal);
        let mut q = exp(&Vector3::new(rng.random_range(-0.3..0.3), rng.random_range(-0.3..0.3), 1.0));
        let b = Vector3::new(0.02, -0.015, 0.03);
        let mut ekf = filter(multiply(&q, &exp(&Vector3::new(0.05, -0.05, 0.05))), Vector3::zeros(), PRIOR_S);
        let phase = rng.random_range(0.0..6.0);
        for k in 0..12_000 {
            let t = k as f64 * DT;
            let w = Vector3::new(0.8 * (1.1 * t + phase).cos(), 0.6 * (0.7 * t).sin(), 0.9 * (0.23 * t).cos());
            let noise = Vector3::from_fn(|_, _| normal(&mut rng)) * (GYRO_DENSITY / DT.sqrt());
            let reading = w / true_s + b + noise;
            ekf.predict(&ScaledAttitudeInput { w_x: reading[0], w_y: reading[1], w_z: reading[2] }, DT)
                .expect("predict");
            q = multiply(&q, &exp(&(w * DT)));
            if k % 4 == 3 {
                let f = measured_force(&q, &mut rng);
                let z = Gravity { f_x: f[0], f_y: f[1], f_z: f[2] };
                ekf.update(&z, &GravityData {}).expect("gravity");
            }
            if k % 200 == 199 {
                ekf.update(&Heading { azimuth: yaw(&q) + 0.02 * normal(&mut rng) }, &FORWARD_SCALED).expect("heading");
            }
            assert!(ekf.estimate().s > 0.0);
        }
        let (s, sigma) = (ekf.estimate().s, ekf.std().s);
        assert!((s - true_s).abs() < 3.0 * sigma, "seed {seed}: s = {s} +- {sigma}, truth {true_s}");
        assert!(sigma < PRIOR_S_STD / 20.0, "seed {seed}: sigma {sigma}");
        let names = <ScaleEkfTangent as NamedVector<7>>::NAMES;
        assert_eq!(names[6], "s");
    }
}

/// The heading reference of the body's x axis, in this model's data type.
const FORWARD_SCALED: HeadingData = HeadingData { c_x: FORWARD.c_x, c_y: FORWARD.c_y, c_z: FORWARD.c_z };

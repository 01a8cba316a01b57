//! On a linear model the generated EKF is the Kalman filter: it must match the closed-form linear
//! filter, written here with plain matrices, step for step. The model also augments a constant
//! sensor offset, which keeps the augmented system linear.

use estimator_core::KalmanFilter;
use estimator_core::nalgebra::{Matrix1, Matrix3, Matrix3x1, RowVector3, Vector3};
use estimator_core::{InputNoise, ProcessNoise};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

estimator_core::model! {
    /// A cart with position p and velocity v, pushed by a known acceleration a.
    model Cart {
        states { p, v }
        inputs { a }
        params { c = 0.0 }
        process(dt) {
            p = p + dt * v + 0.5 * dt * dt * a;
            v = v + dt * a;
        }
        /// A position sensor with an unknown constant offset c.
        observation Position() {
            pos = p + c;
        }
        filter OffsetKf estimates { c }
    }
}

/// Which noise convention the run uses, and the closed form of one step's noise under it.
#[derive(Clone, Copy)]
enum Convention {
    Density,
    PerStep,
}

#[test]
fn generated_ekf_equals_the_closed_form_kalman_filter_with_densities() {
    closed_form(Convention::Density);
}

#[test]
fn generated_ekf_equals_the_closed_form_kalman_filter_with_the_lecture_per_step_noise() {
    closed_form(Convention::PerStep);
}

fn closed_form(convention: Convention) {
    let (sigma_a, sigma_z) = (0.3, 0.5);
    let drift = Vector3::new(0.01, 0.02, 0.001);
    let mut ekf = OffsetKf::new(OffsetKfInit {
        mean: OffsetKfAugmented { p: 1.0, v: -0.5, c: 0.0 },
        std: OffsetKfAugmented { p: 2.0, v: 1.0, c: 3.0 },
        process_noise: match convention {
            Convention::Density => ProcessNoise::Density(OffsetKfAugmented { p: drift[0], v: drift[1], c: drift[2] }),
            Convention::PerStep => {
                ProcessNoise::PerStepRate(OffsetKfAugmented { p: drift[0], v: drift[1], c: drift[2] })
            }
        },
        input_noise: match convention {
            Convention::Density => InputNoise::Density(CartInput { a: sigma_a }),
            Convention::PerStep => InputNoise::PerSample(CartInput { a: sigma_a }),
        },
        params: CartParams::default(),
        measurement_noise: CartNoise { position: Position { pos: sigma_z } },
    })
    .expect("valid init");

    // The closed-form filter on X = [p, v, c].
    let mut x = Vector3::new(1.0, -0.5, 0.0);
    let mut p = Matrix3::from_diagonal(&Vector3::new(4.0, 1.0, 9.0));
    let h = RowVector3::new(1.0, 0.0, 1.0);
    let r = Matrix1::new(sigma_z * sigma_z);

    let mut rng = StdRng::seed_from_u64(11);
    for k in 0..400 {
        let dt = rng.random_range(0.01..0.2);
        let a = rng.random_range(-1.0..1.0);
        ekf.predict(&CartInput { a }, dt).expect("finite");
        let f = Matrix3::new(1.0, dt, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let g = Matrix3x1::new(0.5 * dt * dt, dt, 0.0);
        // Density: the exact discretisation of the continuous random walk (a velocity walk feeds
        // the position: q_v [dt^3/3, dt^2/2; dt^2/2, dt], as FilterPy's Q_continuous_white_noise)
        // and G S G' / dt; per step: q = (r dt)^2 and G sigma^2 G'.
        let (q, input_var) = match convention {
            Convention::Density => {
                let (qp, qv, qc) = (drift[0] * drift[0], drift[1] * drift[1], drift[2] * drift[2]);
                #[rustfmt::skip]
                let q = Matrix3::new(
                    qp * dt + qv * dt.powi(3) / 3.0, qv * dt * dt / 2.0, 0.0,
                    qv * dt * dt / 2.0,              qv * dt,            0.0,
                    0.0,                             0.0,                qc * dt,
                );
                (q, sigma_a * sigma_a / dt)
            }
            Convention::PerStep => {
                (Matrix3::from_diagonal(&(drift * dt).component_mul(&(drift * dt))), sigma_a * sigma_a)
            }
        };
        x = f * x + g * a;
        p = f * p * f.transpose() + g * input_var * g.transpose() + q;

        let z = rng.random_range(-5.0..5.0);
        let innovation = ekf.update(&Position { pos: z }, &PositionData {}).expect("finite");
        let y = z - (h * x)[0];
        let s = (h * p * h.transpose() + r)[0];
        let gain = p * h.transpose() / s;
        x += gain * y;
        p = (Matrix3::identity() - gain * h) * p;

        assert!((innovation.residual[0] - y).abs() < 1e-9, "step {k}: residual");
        assert!((innovation.covariance[(0, 0)] - s).abs() < 1e-9 * s, "step {k}: S");
        assert!((innovation.nis - y * y / s).abs() < 1e-9 * (1.0 + y * y / s), "step {k}: NIS");
        assert!((ekf.mean() - x).norm() < 1e-9, "step {k}: x {} vs {x}", ekf.mean());
        assert!((ekf.covariance() - p).norm() < 1e-9, "step {k}: P");
    }
}

/// A very precise measurement on a large P: the variance of what it measures, p + c, must drop to
/// the closed form s0 R / (s0 + R). The Joseph form keeps it (to 1 %) and P definite; the simple
/// form (I - K H) P, computed here beside it, loses it to the rounding of the large entries and
/// here makes P indefinite.
#[test]
fn a_precise_measurement_on_a_large_covariance_keeps_its_variance() {
    use estimator_core::nalgebra::SMatrix;
    for (scale, sigma, var_c) in [(1e6, 1e-8, 1e-4), (1e12, 1e-6, 1e-6), (1e8, 1e-8, 1e-2)] {
        let mut ekf = OffsetKf::new(OffsetKfInit {
            mean: OffsetKfAugmented { p: 0.0, v: 0.0, c: 0.0 },
            std: OffsetKfAugmented { p: 1.0, v: 1.0, c: 1.0 },
            process_noise: ProcessNoise::Density(OffsetKfAugmented::default()),
            input_noise: InputNoise::Density(CartInput { a: 0.0 }),
            params: CartParams::default(),
            measurement_noise: CartNoise { position: Position { pos: sigma } },
        })
        .expect("valid");
        let p0 = Matrix3::from_diagonal(&Vector3::new(scale, 1.0, var_c));
        ekf.set_covariance(p0).expect("diagonal");
        ekf.update(&Position { pos: 1.0 }, &PositionData {}).expect("finite");
        let h = RowVector3::new(1.0, 0.0, 1.0);
        let s0 = scale + var_c;
        let closed_form = s0 * sigma * sigma / (s0 + sigma * sigma);
        let measured = (h * ekf.covariance() * h.transpose())[0];
        assert!((measured / closed_form - 1.0).abs() < 0.01, "{measured:e} vs {closed_form:e}");
        assert_eq!(ekf.covariance_repairs(), 0);
        assert!(ekf.covariance().cholesky().is_some());
        // The simple form from the same gain.
        let u = p0 * h.transpose();
        let a: SMatrix<f64, 3, 3> = p0 - u / (s0 + sigma * sigma) * u.transpose();
        let simple = (h * (a + a.transpose()) * 0.5 * h.transpose())[0];
        assert!((simple / closed_form - 1.0).abs() > 100.0, "the simple form {simple:e} vs {closed_form:e}");
    }
}

/// A considered offset is the Schmidt-Kalman filter, for every kind: written here with plain
/// matrices, the gain's offset row set to zero and P by the Joseph form of that gain, the offset
/// and its variance never move while the position and velocity take the gain that accounts for
/// it. On this linear model the iterated and the unscented filter are the same filter.
#[test]
fn a_considered_offset_is_the_schmidt_kalman_filter_for_every_kind() {
    use estimator_core::{EstimatorError, FilterKind};
    let (sigma_a, sigma_z) = (0.3, 0.5);
    let start = || {
        OffsetKf::new(OffsetKfInit {
            mean: OffsetKfAugmented { p: 1.0, v: -0.5, c: 0.4 },
            std: OffsetKfAugmented { p: 2.0, v: 1.0, c: 3.0 },
            process_noise: ProcessNoise::Density(OffsetKfAugmented::default()),
            input_noise: InputNoise::PerSample(CartInput { a: sigma_a }),
            params: CartParams::default(),
            measurement_noise: CartNoise { position: Position { pos: sigma_z } },
        })
        .expect("valid init")
    };
    let err = start().with_considered(&["c", "d"]).expect_err("no component d");
    assert_eq!(err, EstimatorError::UnknownComponent { filter: "OffsetKf", name: "d" });
    assert_eq!(err.to_string(), "filter `OffsetKf` has no component `d` to consider");
    assert_eq!(start().considered(), [false; 3]);
    for kind in [FilterKind::Extended, FilterKind::ITERATED, FilterKind::UNSCENTED] {
        let mut ekf = start().with_kind(kind).and_then(|f| f.with_considered(&["c"])).expect("valid");
        assert_eq!(ekf.considered(), [false, false, true]);
        let mut x = Vector3::new(1.0, -0.5, 0.4);
        let mut p = Matrix3::from_diagonal(&Vector3::new(4.0, 1.0, 9.0));
        let h = RowVector3::new(1.0, 0.0, 1.0);
        let r = sigma_z * sigma_z;
        let mut rng = StdRng::seed_from_u64(12);
        for k in 0..200 {
            let (dt, a) = (rng.random_range(0.01..0.2), rng.random_range(-1.0..1.0));
            ekf.predict(&CartInput { a }, dt).expect("finite");
            let f = Matrix3::new(1.0, dt, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
            let g = Matrix3x1::new(0.5 * dt * dt, dt, 0.0);
            x = f * x + g * a;
            p = f * p * f.transpose() + g * (sigma_a * sigma_a) * g.transpose();
            let z = rng.random_range(-5.0..5.0);
            ekf.update(&Position { pos: z }, &PositionData {}).expect("finite");
            let s = (h * p * h.transpose())[0] + r;
            let mut gain = p * h.transpose() / s;
            gain[2] = 0.0;
            x += gain * (z - (h * x)[0]);
            let i_kh = Matrix3::identity() - gain * h;
            p = i_kh * p * i_kh.transpose() + gain * r * gain.transpose();
            // The unscented predict averages its points, which moves c by rounding only.
            assert!((ekf.mean()[2] - 0.4).abs() < 1e-12, "{kind:?} step {k}: the considered offset moved");
            assert!((ekf.covariance()[(2, 2)] - 9.0).abs() < 1e-12, "{kind:?} step {k}: its variance moved");
            assert!((ekf.mean() - x).norm() < 1e-9, "{kind:?} step {k}: x {} vs {x}", ekf.mean());
            assert!(
                (ekf.covariance() - p).norm() < 1e-9 * p.norm(),
                "{kind:?} step {k}: P {} vs {p}",
                ekf.covariance()
            );
        }
        // Nothing considered again: the ordinary filter.
        assert_eq!(ekf.with_considered(&[]).expect("none").considered(), [false; 3]);
    }
}

//! The unscented (sigma-point) filter, `FilterKind::Unscented`, against closed forms: on a linear
//! model it is the Kalman filter; through a quadratic step and a quadratic sensor its predicted
//! moments, S, the gain and the posterior are the Gaussian's exact ones (which the default points
//! reproduce), where the extended filter's miss the variance's terms.

use estimator_core::{EstimatorError, FilterKind, InputNoise, KalmanFilter, ProcessNoise, SigmaPoints, wrap_angle};

estimator_core::model! {
    /// x' = -x^2, read through its square and directly.
    pub model Quadratic {
        states { x }
        dynamics(euler) {
            x = -x * x;
        }
        observation Square() { y = x * x; }
        observation Level() { l = x; }
        filter QuadraticEkf estimates {}
    }
}

estimator_core::model! {
    /// A cart at constant velocity, its position read.
    pub model Cart {
        states { p, v }
        process(dt) {
            p = p + dt * v;
            v = v;
        }
        observation Position() { reading = p; }
        filter CartEkf estimates {}
    }
}

estimator_core::model! {
    /// A heading turned by a rate input, read directly: linear but for the wrap at pi.
    pub model Compass {
        states { #[angle] phi }
        inputs { w }
        process(dt) {
            phi = phi + dt * w;
        }
        observation Reading() { #[angle] psi = phi; }
        filter CompassEkf estimates {}
    }
}

fn quadratic(mu: f64, sigma: f64, r: f64) -> QuadraticEkf {
    QuadraticEkf::new(QuadraticEkfInit {
        mean: QuadraticEkfAugmented { x: mu },
        std: QuadraticEkfAugmented { x: sigma },
        process_noise: ProcessNoise::Density(QuadraticEkfAugmented::default()),
        input_noise: InputNoise::Density(QuadraticInput {}),
        params: QuadraticParams::default(),
        measurement_noise: QuadraticNoise { square: Square { y: r }, level: Level { l: r } },
    })
    .expect("valid")
}

/// One predict of f(x) = x - dt x^2 from N(mu, sigma^2): mean mu - dt (mu^2 + sigma^2), variance
/// sigma^2 (1 - 2 dt mu)^2 + 2 dt^2 sigma^4, both exact for a Gaussian.
#[test]
fn the_unscented_predict_of_a_quadratic_step_is_exact() {
    let (mu, sigma, dt) = (0.8, 0.3, 0.1);
    let mut ukf = quadratic(mu, sigma, 0.1).with_kind(FilterKind::UNSCENTED).expect("valid");
    let mut ekf = quadratic(mu, sigma, 0.1);
    ukf.predict(&QuadraticInput {}, dt).expect("finite");
    ekf.predict(&QuadraticInput {}, dt).expect("finite");
    let (s2, s4) = (sigma * sigma, sigma.powi(4));
    let mean = mu - dt * (mu * mu + s2);
    let variance = s2 * (1.0 - 2.0 * dt * mu).powi(2) + 2.0 * dt * dt * s4;
    assert!((ukf.mean()[0] - mean).abs() < 1e-14, "{} vs {mean}", ukf.mean()[0]);
    assert!((ukf.covariance()[(0, 0)] - variance).abs() < 1e-14, "{} vs {variance}", ukf.covariance()[(0, 0)]);
    // The extended predict misses dt sigma^2 in the mean and 2 dt^2 sigma^4 in the variance.
    assert!((ekf.mean()[0] - (mu - dt * mu * mu)).abs() < 1e-14);
    assert!((ekf.covariance()[(0, 0)] - s2 * (1.0 - 2.0 * dt * mu).powi(2)).abs() < 1e-14);
}

/// y = x^2 read from N(mu, sigma^2): E[y] = mu^2 + sigma^2, S = 4 mu^2 sigma^2 + 2 sigma^4 + r^2,
/// C = cov(x, y) = 2 mu sigma^2; the posterior mean mu + C / S (z - E[y]), variance
/// sigma^2 - C^2 / S.
#[test]
fn the_unscented_update_through_a_quadratic_sensor_is_the_exact_linear_estimate() {
    let (mu, sigma, r, z) = (1.5, 0.4, 0.05, 2.9);
    let mut ukf = quadratic(mu, sigma, r).with_kind(FilterKind::UNSCENTED).expect("valid");
    let innovation = ukf.update(&Square { y: z }, &SquareData {}).expect("finite");
    let (s2, s4) = (sigma * sigma, sigma.powi(4));
    let predicted = mu * mu + s2;
    let s = 4.0 * mu * mu * s2 + 2.0 * s4 + r * r;
    let c = 2.0 * mu * s2;
    assert!((innovation.residual[0] - (z - predicted)).abs() < 1e-14);
    assert!((innovation.covariance[(0, 0)] - s).abs() < 1e-14, "S {} vs {s}", innovation.covariance[(0, 0)]);
    assert!((innovation.nis - (z - predicted).powi(2) / s).abs() < 1e-13);
    assert!((ukf.mean()[0] - (mu + c / s * (z - predicted))).abs() < 1e-14);
    assert!((ukf.covariance()[(0, 0)] - (s2 - c * c / s)).abs() < 1e-14);
    // The gate sees the unscented NIS: a gate below it refuses the reading and changes nothing.
    let mut gated = quadratic(mu, sigma, r).with_kind(FilterKind::UNSCENTED).expect("valid");
    let before = gated.clone();
    let threshold = 0.5 * innovation.nis;
    let err = gated.update_gated(&Square { y: z }, &SquareData {}, estimator_core::Gate::nis(threshold)).unwrap_err();
    assert!(matches!(err, EstimatorError::Gated { .. }), "{err:?}");
    assert_eq!((gated.mean(), gated.covariance()), (before.mean(), before.covariance()));
}

/// On a linear model the sigma points are exact: the unscented filter is the Kalman filter, step
/// for step, predicts and updates, with a random walk on the velocity.
#[test]
fn on_a_linear_model_the_unscented_filter_is_the_kalman_filter() {
    let init = CartEkfInit {
        mean: CartEkfAugmented { p: 0.0, v: 1.0 },
        std: CartEkfAugmented { p: 1.0, v: 0.5 },
        process_noise: ProcessNoise::Density(CartEkfAugmented { v: 0.3, ..Default::default() }),
        input_noise: InputNoise::Density(CartInput {}),
        params: CartParams::default(),
        measurement_noise: CartNoise { position: Position { reading: 0.2 } },
    };
    let mut ekf = CartEkf::new(init).expect("valid");
    let points = SigmaPoints { alpha: 0.5, beta: 2.0, kappa: 1.0 };
    let mut ukf = ekf.clone().with_kind(FilterKind::Unscented(points)).expect("valid");
    for k in 0..50 {
        ekf.predict(&CartInput {}, 0.05).expect("finite");
        ukf.predict(&CartInput {}, 0.05).expect("finite");
        let z = Position { reading: (k as f64 * 0.1).sin() };
        let (a, b) =
            (ekf.update(&z, &PositionData {}).expect("finite"), ukf.update(&z, &PositionData {}).expect("finite"));
        assert!((a.nis - b.nis).abs() < 1e-10 * a.nis.max(1.0), "step {k}: NIS {} vs {}", a.nis, b.nis);
        assert!((ekf.mean() - ukf.mean()).amax() < 1e-10, "step {k}: {} vs {}", ekf.mean(), ukf.mean());
        assert!((ekf.covariance() - ukf.covariance()).amax() < 1e-10 * ekf.covariance().amax());
    }
}

#[test]
fn sigma_points_that_cannot_run_are_refused() {
    for (alpha, beta, kappa) in
        [(0.0, 2.0, 0.0), (1.5, 2.0, 0.0), (f64::NAN, 2.0, 0.0), (1.0, 2.0, -1.0), (1.0, 2.0, f64::NAN)]
    {
        let err =
            quadratic(1.0, 0.1, 0.1).with_kind(FilterKind::Unscented(SigmaPoints { alpha, beta, kappa })).unwrap_err();
        assert!(matches!(err, EstimatorError::InvalidKind { .. }), "{alpha}, {beta}, {kappa}: {err:?}");
    }
    assert_eq!(SigmaPoints::default(), SigmaPoints { alpha: 1.0, beta: 2.0, kappa: 0.0 });
    assert_eq!(FilterKind::UNSCENTED, FilterKind::Unscented(SigmaPoints::default()));
}

/// A component known exactly (zero variance at the start, which the filter accepts) has no
/// Cholesky factor: the sigma points spread along the other directions only, and the unscented
/// filter is still the Kalman filter on the linear cart. The iterated smoother, which moves a copy
/// of the filter with P = 0, runs on an unscented recording too, and gives the extended one's.
#[test]
fn a_zero_variance_component_and_the_iterated_smoother_run_on_the_unscented_filter() {
    use estimator_core::offline::record::Recorder;
    use estimator_core::offline::smoother::{Iterations, smooth_iterated};
    let init = CartEkfInit {
        mean: CartEkfAugmented { p: 0.0, v: 1.0 },
        std: CartEkfAugmented { p: 0.0, v: 0.5 },
        process_noise: ProcessNoise::Density(CartEkfAugmented { v: 0.3, ..Default::default() }),
        input_noise: InputNoise::Density(CartInput {}),
        params: CartParams::default(),
        measurement_noise: CartNoise { position: Position { reading: 0.2 } },
    };
    let ekf = CartEkf::new(init).expect("a zero sigma is accepted");
    let ukf = ekf.clone().with_kind(FilterKind::UNSCENTED).expect("valid");
    let (mut a, mut b) = (Recorder::new(ekf), Recorder::new(ukf));
    for k in 0..30 {
        let z = Position { reading: (k as f64 * 0.1).sin() };
        for r in [&mut a, &mut b] {
            r.predict(&CartInput {}, 0.05).expect("finite");
            r.update(&z, &PositionData {}).expect("finite");
        }
        let (x, y) = (a.filter(), b.filter());
        assert!((x.mean() - y.mean()).amax() < 1e-10, "step {k}: {} vs {}", x.mean(), y.mean());
        assert!((x.covariance() - y.covariance()).amax() < 1e-10 * x.covariance().amax());
    }
    let (sa, sb) = (
        smooth_iterated(&a, Iterations::default()).expect("extended"),
        smooth_iterated(&b, Iterations::default()).expect("unscented"),
    );
    for (x, y) in sa.points.iter().zip(&sb.points) {
        assert!((x.mean - y.mean).amax() < 1e-9 && (x.covariance - y.covariance).amax() < 1e-9, "{x:?} vs {y:?}");
    }
}

/// The two filters' means on the circle and covariances to 1e-12.
fn agree(ekf: &CompassEkf, ukf: &CompassEkf, stage: &str, k: usize) {
    assert!(wrap_angle(ekf.mean()[0] - ukf.mean()[0]).abs() < 1e-12, "{stage} {k}: {} vs {}", ekf.mean(), ukf.mean());
    assert!((ekf.covariance() - ukf.covariance()).amax() < 1e-12, "{stage} {k}");
}

/// Round and round past pi: the sigma points straddle the wrap at every crossing, and their
/// images, their readings and the residual are taken on the circle, so that the unscented filter
/// stays the Kalman filter of the wrapped residual (the extended filter's), step for step.
#[test]
fn across_pi_the_unscented_filter_is_the_kalman_filter_of_the_wrapped_residual() {
    let init = CompassEkfInit {
        mean: CompassEkfAugmented { phi: 3.0 },
        std: CompassEkfAugmented { phi: 0.3 },
        process_noise: ProcessNoise::Density(CompassEkfAugmented { phi: 0.05 }),
        input_noise: InputNoise::Density(CompassInput { w: 0.1 }),
        params: CompassParams::default(),
        measurement_noise: CompassNoise { reading: Reading { psi: 0.2 } },
    };
    let mut ekf = CompassEkf::new(init).expect("valid");
    let mut ukf = ekf.clone().with_kind(FilterKind::UNSCENTED).expect("valid");
    let (mut crossings, mut last) = (0, 3.0);
    for k in 0..200 {
        let u = CompassInput { w: 2.0 };
        ekf.predict(&u, 0.05).expect("finite");
        ukf.predict(&u, 0.05).expect("finite");
        agree(&ekf, &ukf, "predict", k);
        // The truth turns at 2 rad/s from 3.1; each reading is given wrapped, as a sensor gives it.
        let z = Reading { psi: wrap_angle(3.1 + 0.1 * (k + 1) as f64 + 0.05 * (k as f64).sin()) };
        let (a, b) =
            (ekf.update(&z, &ReadingData {}).expect("finite"), ukf.update(&z, &ReadingData {}).expect("finite"));
        assert!((a.residual - b.residual).amax() < 1e-12 && a.residual[0].abs() < 1.0, "update {k}: {a:?} vs {b:?}");
        assert!((a.nis - b.nis).abs() < 1e-10, "update {k}");
        agree(&ekf, &ukf, "update", k);
        assert!(ukf.mean()[0].abs() <= std::f64::consts::PI);
        crossings += usize::from(ukf.mean()[0] < last - std::f64::consts::PI);
        last = ukf.mean()[0];
    }
    assert!(crossings >= 3, "{crossings} crossings of pi");
}

estimator_core::model! {
    /// Through a logarithm and a square root: sigma points on the wrong side of zero are NaN.
    pub model Fragile {
        states { x }
        dynamics(euler) {
            x = x.ln();
        }
        observation Root() { r = x.sqrt(); }
        filter FragileEkf estimates {}
    }
}

/// Sigma points that leave the functions' domains make a non-finite predict or update: refused,
/// naming the step, the filter exactly as it was.
#[test]
fn a_non_finite_sigma_point_is_refused_and_changes_nothing() {
    let init = FragileEkfInit {
        mean: FragileEkfAugmented { x: 0.5 },
        std: FragileEkfAugmented { x: 1.0 },
        process_noise: ProcessNoise::Density(FragileEkfAugmented::default()),
        input_noise: InputNoise::Density(FragileInput {}),
        params: FragileParams::default(),
        measurement_noise: FragileNoise { root: Root { r: 0.1 } },
    };
    let mut ukf = FragileEkf::new(init).expect("valid").with_kind(FilterKind::UNSCENTED).expect("valid");
    let before = ukf.clone();
    let err = ukf.predict(&FragileInput {}, 0.1).unwrap_err();
    assert!(matches!(err, EstimatorError::NonFiniteResult { step: "predict", .. }), "{err:?}");
    let err = ukf.update(&Root { r: 0.7 }, &RootData {}).unwrap_err();
    assert!(matches!(err, EstimatorError::NonFiniteResult { step: "update", .. }), "{err:?}");
    assert_eq!((ukf.mean(), ukf.covariance()), (before.mean(), before.covariance()));
    // The extended filter, linearised at 0.5, takes both.
    let mut ekf = before.with_kind(FilterKind::Extended).expect("valid");
    ekf.update(&Root { r: 0.7 }, &RootData {}).expect("finite");
    ekf.predict(&FragileInput {}, 0.1).expect("finite");
}

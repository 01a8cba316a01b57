//! `#[positive]` and `#[bounded(lo, hi)]` parameters: the filter estimates ln k (or a logit) and
//! reports k in its own units, so the estimate never leaves its domain.

use estimator_core::KalmanFilter;
use estimator_core::nalgebra::{SVector, Vector2};
use estimator_core::{EstimatorError, InputNoise, Jacobians, Model, ProcessNoise, Transform};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

estimator_core::model! {
    /// A pendulum with viscous friction k, kept positive, and a gain g kept inside (5, 15).
    pub model Swing {
        states { #[angle] theta, omega }
        params { #[positive] k = 0.3, #[bounded(5.0, 15.0)] g = 9.81 }
        dynamics(rk4) {
            theta = omega;
            omega = -g * theta.sin() - k * omega;
        }
        observation Encoder() { #[angle] angle = theta; }
        /// A drag sensor that reads both parameters: H has columns through both maps.
        observation Drag() { drag = k * omega + 0.1 * g; }
        filter Friction estimates { k }
        filter Both estimates { k, g }
    }
}

estimator_core::model! {
    /// A tank that drains a fraction a of its level per second, a kept inside (0, 1); a flow meter
    /// reads a times the level.
    pub model Tank {
        states { level }
        params { #[bounded(0.0, 1.0)] a = 0.5 }
        dynamics(euler) {
            level = -a * level;
        }
        observation Gauge() { reading = level; }
        observation Flow() { flow = a * level; }
        filter Drain estimates { a }
    }
}

fn drain(a0: f64, sa: f64) -> Result<Drain, EstimatorError> {
    Drain::new(DrainInit {
        mean: DrainAugmented { level: 2.0, a: a0 },
        std: DrainAugmented { level: 0.1, a: sa },
        process_noise: ProcessNoise::Density(DrainAugmented { level: 1e-3, ..Default::default() }),
        input_noise: InputNoise::Density(TankInput {}),
        params: TankParams::default(),
        measurement_noise: TankNoise { gauge: Gauge { reading: 0.01 }, flow: Flow { flow: 0.01 } },
    })
}

fn swing(k: f64, seconds: f64, seed: u64) -> Vec<f64> {
    let mut rng = StdRng::seed_from_u64(seed);
    let p = SVector::<f64, 2>::new(k, 9.81);
    let mut x = Vector2::new(1.0, 0.0);
    (0..(seconds / 0.01) as usize)
        .map(|_| {
            x = <Swing as Model<2, 0, 2>>::process(&x, &SVector::zeros(), &p, 0.01);
            let n: f64 = StandardNormal.sample(&mut rng);
            x[0] + 1e-3 * n
        })
        .collect()
}

fn friction(k0: f64, sk: f64) -> Result<Friction, EstimatorError> {
    friction_walking(k0, sk, 0.0)
}

/// With a random walk of ln k of density `walk` (relative: per sqrt(s)).
fn friction_walking(k0: f64, sk: f64, walk: f64) -> Result<Friction, EstimatorError> {
    Friction::new(FrictionInit {
        mean: FrictionAugmented { theta: 1.0, omega: 0.0, k: k0 },
        std: FrictionAugmented { theta: 0.01, omega: 0.05, k: sk },
        process_noise: ProcessNoise::Density(FrictionAugmented { omega: 1e-3, k: walk, ..Default::default() }),
        input_noise: InputNoise::Density(SwingInput {}),
        params: SwingParams::default(),
        measurement_noise: SwingNoise { encoder: Encoder { angle: 1e-3 }, drag: Drag { drag: 0.1 } },
    })
}

/// From k0 = 0.01 (true 0.3, thirty times smaller) the estimate climbs and never leaves k > 0;
/// reported in k's own units. From 1e-6 the log-space EKF runs away (to k = 5e19 in one update,
/// or to a confident wrong value with a narrow prior): a limit of one linearisation per step, in
/// docs/model-language.md's "Positive and bounded parameters".
#[test]
fn a_small_prior_converges_without_going_negative() {
    let readings = swing(0.3, 30.0, 1);
    let mut ekf = friction(0.01, 0.1).expect("valid");
    assert!((ekf.mean()[2] - 0.01f64.ln()).abs() < 1e-12, "held as ln k");
    assert!((ekf.std().k - 0.1).abs() < 1e-12, "sigma given in k's units comes back in them");
    let mut lowest = f64::INFINITY;
    for z in readings {
        ekf.predict(&SwingInput {}, 0.01).expect("finite");
        ekf.update(&Encoder { angle: z }, &EncoderData {}).expect("finite");
        lowest = lowest.min(ekf.estimate().k);
    }
    let k = ekf.estimate().k;
    // The climb from thirty times too small is taken in cut-back steps, and the filter says so:
    // 343 of 3000 updates. A start at the truth has a few too (14, the first, most informative
    // updates), more than twenty times fewer.
    let mut at_truth = friction(0.3, 0.1).expect("valid");
    for z in swing(0.3, 30.0, 1) {
        at_truth.predict(&SwingInput {}, 0.01).expect("finite");
        at_truth.update(&Encoder { angle: z }, &EncoderData {}).expect("finite");
    }
    let (far, near) = (ekf.trust_region_cuts(), at_truth.trust_region_cuts());
    assert!(far > 20 * near && near > 0, "cuts: from 0.01 {far}, from the truth {near}");
    assert!(lowest > 0.0, "k went to {lowest}");
    assert!((k - 0.3).abs() < 0.03, "k = {k}");
    assert_eq!(ekf.params().k, k, "the model runs with k itself");
}

/// Over 50 seeds the truth lies inside the reported +-2 sigma (delta method) in at least 42: for
/// right sigmas that count is binomial(50, 0.954), mean 47.7, sd 1.5.
#[test]
fn the_reported_sigma_covers_the_truth() {
    let mut inside = 0;
    for seed in 0..50 {
        let mut ekf = friction(0.2, 0.1).expect("valid");
        for z in swing(0.3, 10.0, 100 + seed) {
            ekf.predict(&SwingInput {}, 0.01).expect("finite");
            ekf.update(&Encoder { angle: z }, &EncoderData {}).expect("finite");
        }
        if (ekf.estimate().k - 0.3).abs() <= 2.0 * ekf.std().k {
            inside += 1;
        }
    }
    assert!(inside >= 42, "{inside} of 50");
}

/// The chain rule through the map: the generated Jacobians equal the dual numbers' (which
/// differentiate through exp and the logistic) and central differences.
#[test]
fn jacobians_through_the_map_are_right() {
    let ekf = Both::new(BothInit {
        mean: BothAugmented { theta: 0.7, omega: -0.4, k: 0.25, g: 11.0 },
        std: BothAugmented { theta: 0.01, omega: 0.05, k: 0.1, g: 1.0 },
        process_noise: ProcessNoise::Density(BothAugmented::default()),
        input_noise: InputNoise::Density(SwingInput {}),
        params: SwingParams::default(),
        measurement_noise: SwingNoise { encoder: Encoder { angle: 1e-3 }, drag: Drag { drag: 0.1 } },
    })
    .expect("valid");
    let generated = ekf.process_jacobians(&SwingInput {}, 0.01);
    let dual = ekf.clone().with_jacobians(Jacobians::Autodiff).process_jacobians(&SwingInput {}, 0.01);
    let fd = ekf.process_jacobians_fd(&SwingInput {}, 0.01, 1e-6);
    assert!((generated.state - dual.state).norm() < 1e-13, "{} vs {}", generated.state, dual.state);
    assert!((generated.state - fd.state).norm() < 1e-7);
    assert!(generated.state[(1, 2)] != 0.0 && generated.state[(1, 3)] != 0.0);
    // H through the maps: dk/dtheta = k for the log, (k - lo)(hi - k)/(hi - lo) for the logit.
    let (_, h) = ekf.observation_jacobian::<Drag, 1, 0>(&DragData {});
    let (_, h_dual) = ekf.clone().with_jacobians(Jacobians::Autodiff).observation_jacobian::<Drag, 1, 0>(&DragData {});
    let (_, h_fd) = ekf.observation_jacobian_fd::<Drag, 1, 0>(&DragData {}, 1e-6);
    let by_hand = [0.0, 0.25, -0.4 * 0.25, 0.1 * (11.0 - 5.0) * (15.0 - 11.0) / 10.0];
    for (c, want) in by_hand.iter().enumerate() {
        assert!((h[(0, c)] - want).abs() < 1e-12, "column {c}: {h} vs {by_hand:?}");
    }
    assert!((h - h_dual).norm() < 1e-13 && (h - h_fd).norm() < 1e-7, "{h} vs {h_dual} vs {h_fd}");
    // g is held as a logit of (5, 15): the estimate reads back 11.
    assert!((ekf.estimate().g - 11.0).abs() < 1e-12);
    assert_eq!(
        <BothSpec as estimator_core::Filter<2, 0, 2, 4, 4>>::TRANSFORMS[3],
        Transform::Logit { lo: 5.0, hi: 15.0 }
    );
}

#[test]
fn starts_and_estimates_outside_the_domain_are_refused() {
    for k0 in [0.0, -0.1] {
        let err = friction(k0, 0.1).unwrap_err().to_string();
        assert!(err.contains("`k`") && err.contains("must be positive"), "{err}");
    }
    let bad = Both::new(BothInit {
        mean: BothAugmented { theta: 0.0, omega: 0.0, k: 0.1, g: 15.0 },
        std: BothAugmented { theta: 0.01, omega: 0.05, k: 0.1, g: 1.0 },
        process_noise: ProcessNoise::Density(BothAugmented::default()),
        input_noise: InputNoise::Density(SwingInput {}),
        params: SwingParams::default(),
        measurement_noise: SwingNoise { encoder: Encoder { angle: 1e-3 }, drag: Drag { drag: 0.1 } },
    });
    assert!(bad.unwrap_err().to_string().contains("strictly inside its bounds"));
    let mut ekf = friction(0.2, 0.1).expect("valid");
    let before = ekf.mean().map(f64::to_bits);
    assert!(ekf.set_estimate(&FrictionAugmented { theta: 0.0, omega: 0.0, k: -1.0 }).is_err());
    assert_eq!(ekf.mean().map(f64::to_bits), before);
    ekf.set_estimate(&FrictionAugmented { theta: 0.1, omega: 0.0, k: 0.5 }).expect("inside");
    assert!((ekf.estimate().k - 0.5).abs() < 1e-15 && (ekf.mean()[2] - 0.5f64.ln()).abs() < 1e-15);
    // NEES compares in the filter's coordinates: the truth's k goes through ln too, so a truth
    // e^0.5 times the estimate is an error of 0.5 in ln k.
    let truth = FrictionAugmented { theta: 0.1, omega: 0.0, k: 0.5 * 0.5f64.exp() };
    let nees = ekf.nees(&truth).expect("defined");
    assert!((nees - 0.25 / ekf.covariance()[(2, 2)]).abs() < 1e-9 * nees, "{nees}");
}

/// A small positive mean with a wide sigma: ln(1 + (sigma / k)^2) overflowed (to an infinite
/// variance of ln k, after which every step failed); it is 2 ln(sigma / k) to f64, 600 ln 10 for
/// k = 1e-300 with sigma 1 and 420 ln 10 for 1e-200 with 1e10. The sigma reads back in k's units,
/// and a predict and updates through the log (the drag reads k) succeed with finite results.
#[test]
fn a_tiny_positive_prior_with_a_wide_sigma_runs() {
    let ln10 = std::f64::consts::LN_10;
    for (k0, sk, variance) in [(1e-300, 1.0, 600.0 * ln10), (1e-200, 1e10, 420.0 * ln10)] {
        let mut ekf = friction(k0, sk).expect("a finite prior");
        let var = ekf.covariance()[(2, 2)];
        assert!((var - variance).abs() < 1e-13 * variance, "k0 {k0}: var(ln k) = {var} vs {variance}");
        assert!((ekf.std().k - sk).abs() < 1e-11 * sk, "k0 {k0}: sigma back {}", ekf.std().k);
        ekf.predict(&SwingInput {}, 0.01).expect("predict");
        ekf.update(&Encoder { angle: 0.99 }, &EncoderData {}).expect("update");
        ekf.update(&Drag { drag: 0.98 }, &DragData {}).expect("update through k");
        ekf.predict(&SwingInput {}, 0.01).expect("predict");
        assert!(ekf.mean().iter().chain(ekf.covariance().iter()).all(|v| v.is_finite()), "{ekf:?}");
        let k = ekf.estimate().k;
        assert!(k > 0.0 && k.is_finite(), "k0 {k0}: k = {k}");
    }
}

/// A #[bounded(0, 1)] mean of 1e-310, below exp(-709): the logit is ln(1e-310) = -713.8, where
/// 1 / (1 + exp(-theta)) gave a = 0 (outside the domain) and a slope of 0 (an infinite sigma of
/// the logit); the filter now holds it, reads it back, and steps. A sigma whose logit sigma,
/// sigma (1 / a + 1 / (1 - a)), is beyond f64, or squares beyond it, is refused naming `a`.
#[test]
fn a_bounded_prior_near_its_bound_runs_or_is_refused_by_name() {
    let mut tank = drain(1e-310, 1e-320).expect("a finite prior");
    assert!((tank.mean()[1] - 1e-310f64.ln()).abs() < 1e-13, "{}", tank.mean()[1]);
    let a = tank.estimate().a;
    assert!((a - 1e-310).abs() <= 1e-9 * 1e-310, "a read back as {a}");
    // The delta method: sigma_a / (da / dtheta) with da / dtheta = a (1 - a), of the f64 values
    // (1e-320 is a subnormal of a few bits).
    let (a0, sa) = (1e-310_f64, 1e-320_f64);
    let want = sa / (a0 * (1.0 - a0));
    let sd = tank.covariance()[(1, 1)].sqrt();
    assert!((sd - want).abs() < 1e-12 * want, "sd = {sd} vs {want}");
    tank.predict(&TankInput {}, 0.1).expect("predict");
    tank.update(&Flow { flow: 1e-300 }, &FlowData {}).expect("update through a");
    tank.update(&Gauge { reading: 1.9 }, &GaugeData {}).expect("update");
    assert!(tank.mean().iter().chain(tank.covariance().iter()).all(|v| v.is_finite()), "{tank:?}");
    assert!(tank.estimate().a > 0.0);
    // Ordinary: sigma 0.1 at a = 0.25 is 0.1 / (0.25 * 0.75) in the logit.
    let ordinary = drain(0.25, 0.1).expect("valid");
    assert!((ordinary.covariance()[(1, 1)].sqrt() - 0.1 / 0.1875).abs() < 1e-15);
    assert!((ordinary.std().a - 0.1).abs() < 1e-15);
    // 1 / 5e-324 overflows; 1 / 1e-300 squared overflows.
    for (a0, sa) in [(5e-324, 1.0), (1e-300, 1.0)] {
        let err = drain(a0, sa).unwrap_err();
        assert!(
            matches!(err, EstimatorError::InvalidInit { field: "std", name: "a", .. }),
            "a0 {a0}, sigma {sa}: {err:?}"
        );
        assert!(err.to_string().contains("overflows"), "{err}");
    }
}

/// The smoother reports a `#[positive]` parameter as the filter does, in its own units: at the
/// last point (where the smoothed moments are the filtered ones) its estimate and sigma are the
/// filter's `estimate()` and `std()`, while its `mean` stays theta = ln k.
#[test]
fn the_smoother_reports_a_transformed_parameter_in_its_own_units() {
    use estimator_core::offline::record::Recorder;
    use estimator_core::offline::smoother::smooth;
    let mut recorder = Recorder::new(friction(0.2, 0.1).expect("valid"));
    for z in swing(0.3, 10.0, 4) {
        recorder.predict(&SwingInput {}, 0.01).expect("predicts");
        recorder.update(&Encoder { angle: z }, &EncoderData {}).expect("updates");
    }
    let (filter, recording) = recorder.finish();
    let smoothed = smooth(&recording).expect("definite");
    let (last, first) = (smoothed.last().expect("points"), &smoothed[0]);
    let (k, sk) = (filter.estimate().k, filter.std().k);
    assert!((k - 0.3).abs() < 0.05, "k = {k}");
    assert_eq!((last.estimate[2], last.std()[2]), (k, sk));
    assert_eq!(last.mean[2], filter.mean()[2]);
    assert!((last.mean[2] - k.ln()).abs() < 1e-12);
    // Every point: the estimate is exp(theta), the sigma the lognormal's of theta's.
    for s in [first, last] {
        let sd = s.covariance[(2, 2)].sqrt();
        assert!((s.estimate[2] - s.mean[2].exp()).abs() < 1e-15 * s.estimate[2].max(1.0));
        assert_eq!(s.sigma[2], Transform::Log.std_to_external(s.mean[2], sd));
        assert_eq!((s.estimate[0], s.sigma[0]), (s.mean[0], s.covariance[(0, 0)].sqrt()));
    }
}

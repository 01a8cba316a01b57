//! Bad input returns a typed error naming what was wrong, and leaves the filter bit-for-bit as it was.

use estimator_core::EstimatorError;
use estimator_core::KalmanFilter;
use estimator_core::nalgebra::SMatrix;
use estimator_core::{InputNoise, ProcessNoise};
use models::unicycle::*;

fn init() -> BiasEkfInit {
    BiasEkfInit {
        mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.5, b: 0.0 },
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.05, b: 1.0_f64.to_radians() },
        process_noise: ProcessNoise::Density(BiasEkfAugmented {
            b: 1.0_f64.to_radians() / 600.0,
            ..Default::default()
        }),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.01 }),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.02 } },
    }
}

fn ekf() -> BiasEkf {
    BiasEkf::new(init()).expect("valid init")
}

fn bits(e: &BiasEkf) -> Vec<u64> {
    e.mean().iter().chain(e.covariance().iter()).map(|v| v.to_bits()).collect()
}

const LANDMARK: RangeBearingData = RangeBearingData { xa: 5.0, ya: 3.0 };
const U: UnicycleInput = UnicycleInput { v: 1.0, omega: 0.1 };

#[test]
fn rejected_predictions_change_nothing() {
    let mut e = ekf();
    e.predict(&U, 0.1).expect("valid");
    let before = bits(&e);
    let cases = [
        (UnicycleInput { v: f64::NAN, omega: 0.0 }, 0.1),
        (UnicycleInput { v: 1.0, omega: f64::INFINITY }, 0.1),
        (U, f64::NAN),
        (U, -0.01),
        (U, f64::INFINITY),
    ];
    for (u, dt) in cases {
        assert!(e.predict(&u, dt).is_err(), "{u:?} dt={dt} accepted");
        assert_eq!(bits(&e), before);
    }
    let err = e.predict(&UnicycleInput { v: f64::NAN, omega: 0.0 }, 0.1).unwrap_err();
    assert!(matches!(err, EstimatorError::NonFiniteInput { name: "v", value } if value.is_nan()), "{err}");
    assert_eq!(e.predict(&U, -0.01), Err(EstimatorError::NegativeTimeStep { dt: -0.01 }));
}

#[test]
fn rejected_updates_change_nothing() {
    let mut e = ekf();
    e.predict(&U, 0.1).expect("valid");
    let before = bits(&e);
    let z = RangeBearing { range: 5.8, bearing: 0.0 };
    let err = e.update(&RangeBearing { range: f64::NAN, bearing: 0.0 }, &LANDMARK).unwrap_err();
    assert_eq!(err.to_string(), "output `range` of observation `RangeBearing` is not finite (NaN)");
    let err = e.update(&z, &RangeBearingData { xa: 1.0, ya: f64::INFINITY }).unwrap_err();
    assert_eq!(err.to_string(), "data `ya` of observation `RangeBearing` is not finite (inf)");
    // A landmark exactly at the sensor: range and bearing have no derivative there.
    let at_sensor = RangeBearingData { xa: e.state().x, ya: e.state().y };
    let err = e.update(&z, &at_sensor).unwrap_err();
    assert!(matches!(err, EstimatorError::NonFiniteResult { step: "update", .. }), "{err}");
    // A zero measurement noise with a zero covariance makes S singular.
    let mut certain = ekf();
    certain.set_covariance(Default::default()).expect("zero is positive semi-definite");
    let frozen = bits(&certain);
    let zero = RangeBearing { range: 0.0, bearing: 0.0 };
    let err = certain.update_with_noise(&z, &LANDMARK, &zero).unwrap_err();
    assert_eq!(err, EstimatorError::SingularInnovation { observation: "RangeBearing" });
    assert_eq!(bits(&certain), frozen);
    // An outlier fails the gate.
    let err = e
        .update_gated(&RangeBearing { range: 50.0, bearing: 0.0 }, &LANDMARK, estimator_core::Gate::nis(9.21))
        .unwrap_err();
    assert!(matches!(err, EstimatorError::Gated { nis, .. } if nis > 9.21), "{err}");
    assert_eq!(bits(&e), before);
}

/// One gate vocabulary: a probability (the replay's and the command line's) or an explicit NIS
/// threshold, never a bare number. A probability gates at the chi-square quantile of the
/// observation's own output count; an invalid gate is refused and changes nothing.
#[test]
fn a_gate_is_a_probability_or_a_nis_threshold_and_an_invalid_one_is_refused() {
    use estimator_core::Gate;
    use estimator_core::consistency::chi2_quantile;
    let mut e = ekf();
    let before = bits(&e);
    for (gate, value) in [
        (Gate::probability(1.5), 1.5),
        (Gate::probability(1.0), 1.0),
        (Gate::probability(0.0), 0.0),
        (Gate::nis(0.0), 0.0),
        (Gate::nis(-3.0), -3.0),
    ] {
        let err = e.update_gated(&RangeBearing { range: 5.8, bearing: 0.0 }, &LANDMARK, gate).unwrap_err();
        assert!(matches!(err, EstimatorError::InvalidGate { value: v, .. } if v == value), "{err}");
        assert!(err.to_string().starts_with(&format!("gate {value} is invalid: a ")), "{err}");
        assert_eq!(bits(&e), before);
    }
    for gate in [Gate::probability(f64::NAN), Gate::nis(f64::NAN)] {
        let err = e.update_gated(&RangeBearing { range: 5.8, bearing: 0.0 }, &LANDMARK, gate).unwrap_err();
        assert!(matches!(err, EstimatorError::InvalidGate { .. }), "{err}");
        assert_eq!(bits(&e), before);
    }
    // The measurement's NIS, then a probability just below and just above its chi-square(2) level.
    let z = RangeBearing { range: 5.63, bearing: 0.06 };
    let nis = e.innovation(&z, &LANDMARK).expect("valid").nis;
    let level = 1.0 - (-nis / 2.0).exp(); // the chi-square(2) CDF in closed form
    assert!(level > 0.01 && level < 0.99, "{level}");
    let err = e.clone().update_gated(&z, &LANDMARK, Gate::probability(level - 1e-6)).unwrap_err();
    match err {
        EstimatorError::Gated { threshold, .. } => {
            assert!((threshold - chi2_quantile(2.0, level - 1e-6)).abs() < 1e-9, "{threshold}")
        }
        other => panic!("{other}"),
    }
    let mut passed = e.clone();
    passed.update_gated(&z, &LANDMARK, Gate::probability(level + 1e-6)).expect("inside the gate");
    let mut plain = e.clone();
    plain.update(&z, &LANDMARK).expect("valid");
    assert_eq!(bits(&passed), bits(&plain));
    // An infinite threshold passes everything.
    e.update_gated(&RangeBearing { range: 500.0, bearing: 0.0 }, &LANDMARK, Gate::nis(f64::INFINITY)).expect("no gate");
}

#[test]
fn accepted_update_returns_the_innovation_and_wraps_angles() {
    let mut e = ekf();
    // The residual of z = (1, 0) is (1 - h_range, -h_bearing).
    let predicted = e.innovation(&RangeBearing { range: 1.0, bearing: 0.0 }, &LANDMARK).expect("valid");
    let h_bearing = -predicted.residual[1];
    // A measured bearing a full turn away from the prediction is the same bearing: residual ~ 0.
    let z = RangeBearing { range: 1.0 - predicted.residual[0], bearing: h_bearing + 2.0 * std::f64::consts::PI };
    let innovation = e.update(&z, &LANDMARK).expect("valid");
    assert!(innovation.residual.norm() < 1e-9, "{}", innovation.residual);
    assert!(innovation.nis < 1e-12);
}

/// An update that carries the heading across pi comes back wrapped. The same scene turned by a
/// quarter turn needs no wrapping: the two updates must agree once turned back.
#[test]
fn an_update_across_pi_wraps_the_heading() {
    use std::f64::consts::{FRAC_PI_2, PI};
    let at = |phi: f64, landmark: RangeBearingData| {
        let mut i = init();
        i.mean.phi = phi;
        i.std = BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.3, b: 0.01 };
        let mut e = BiasEkf::new(i).expect("valid");
        // The landmark reads 0.2 rad further right than predicted: the heading turns left.
        let predicted = e.innovation(&RangeBearing { range: 1.0, bearing: 0.0 }, &landmark).expect("valid");
        let z = RangeBearing { range: 1.0 - predicted.residual[0], bearing: -predicted.residual[1] - 0.2 };
        e.update(&z, &landmark).expect("valid");
        e.state().phi
    };
    let phi0 = PI - 0.05;
    let ahead = (5.0 * (phi0 - 0.3).cos(), 5.0 * (phi0 - 0.3).sin());
    let crossed = at(phi0, RangeBearingData { xa: ahead.0, ya: ahead.1 });
    // Turned by -pi/2 about the origin: (x, y) -> (y, -x).
    let turned = at(phi0 - FRAC_PI_2, RangeBearingData { xa: ahead.1, ya: -ahead.0 });
    assert!(turned + FRAC_PI_2 > PI, "the update carries the heading past pi: {}", turned + FRAC_PI_2);
    assert!(crossed > -PI && crossed < 0.0, "wrapped to the negative side: {crossed}");
    assert!((crossed - (turned + FRAC_PI_2 - 2.0 * PI)).abs() < 1e-12, "{crossed} vs {turned}");
}

/// A predict whose covariance overflows while its mean stays finite names the state whose
/// variance overflowed, and changes nothing.
#[test]
fn an_overflowing_covariance_is_named_by_its_state() {
    let mut i = init();
    i.mean.phi = 0.0;
    i.std.phi = 1e150; // a variance of 1e300, finite
    let mut e = BiasEkf::new(i).expect("valid");
    let before = bits(&e);
    // dy/dphi = v cos(phi) dt = 1e10: P_yy = 1e320 overflows; dx/dphi = -v sin(0) dt = 0.
    let err = e.predict(&UnicycleInput { v: 1e10, omega: 0.0 }, 1.0).unwrap_err();
    assert_eq!(err, EstimatorError::NonFiniteResult { step: "predict", name: "y" });
    assert_eq!(bits(&e), before);
    // With x correlated to phi, the first entry to overflow is P_yx, below the diagonal: its row,
    // y, is named, not its column.
    let mut p = SMatrix::<f64, 4, 4>::from_diagonal(&estimator_core::nalgebra::Vector4::new(1e8, 0.01, 1e300, 1e-6));
    p[(0, 2)] = 5e153;
    p[(2, 0)] = 5e153;
    e.set_covariance(p).expect("positive definite: 2.5e307 < 1e8 * 1e300");
    let before = bits(&e);
    let err = e.predict(&UnicycleInput { v: 1e155, omega: 0.0 }, 1.0).unwrap_err();
    assert_eq!(err, EstimatorError::NonFiniteResult { step: "predict", name: "y" });
    assert_eq!(bits(&e), before);
}

/// `augment` places a model state and the estimated parameters in the filter's order.
#[test]
fn augment_builds_the_truth_in_the_filters_order() {
    let state = UnicycleState { x: 1.0, y: -2.0, phi: 0.3 };
    let params = UnicycleParams { b: 0.01, d: 0.4 };
    assert_eq!(BiasEkf::augment(&state, &params), BiasEkfAugmented { x: 1.0, y: -2.0, phi: 0.3, b: 0.01 });
    assert_eq!(
        BiasOffsetEkf::augment(&state, &params),
        BiasOffsetEkfAugmented { x: 1.0, y: -2.0, phi: 0.3, b: 0.01, d: 0.4 }
    );
}

/// An angle of exactly 1e6 rad is still taken as one; only beyond it is a row refused.
#[test]
fn an_angle_at_the_plausibility_limit_is_accepted() {
    let e = ekf();
    let z = RangeBearing { range: 5.0, bearing: 1e6 };
    e.innovation(&z, &LANDMARK).expect("1e6 rad is the limit, not beyond it");
    let beyond = RangeBearing { range: 5.0, bearing: f64::from_bits(1e6f64.to_bits() + 1) };
    assert!(matches!(e.innovation(&beyond, &LANDMARK), Err(EstimatorError::ImplausibleAngle { .. })));
}

/// `new` refuses a non-finite mean by name, and starts an angle given outside (-pi, pi] at its
/// wrapped value.
#[test]
fn new_checks_the_mean_and_wraps_its_angles() {
    let mut i = init();
    i.mean.y = f64::NAN;
    assert_eq!(BiasEkf::new(i).unwrap_err().to_string(), "initial `mean` of `y` is invalid: not finite");
    let mut i = init();
    i.mean.phi = 1.5 * std::f64::consts::PI;
    let e = BiasEkf::new(i).expect("valid");
    assert!((e.mean()[2] + 0.5 * std::f64::consts::PI).abs() < 1e-15, "{}", e.mean()[2]);
    assert_eq!(e.estimate().phi, e.mean()[2]);
}

#[test]
fn invalid_initial_values_are_named() {
    let mut init = BiasEkfInit {
        mean: BiasEkfAugmented::default(),
        std: BiasEkfAugmented { b: -1.0, ..Default::default() },
        process_noise: ProcessNoise::Density(BiasEkfAugmented::default()),
        input_noise: InputNoise::Density(UnicycleInput::default()),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise::default(),
    };
    let err = BiasEkf::new(init).unwrap_err();
    assert_eq!(err.to_string(), "initial `std` of `b` is invalid: a standard deviation must not be negative");
    // A bad measurement noise is named when it is used, and changes nothing.
    let mut e = ekf();
    let before = bits(&e);
    let err = e.update_with_noise(
        &RangeBearing { range: 5.0, bearing: 0.0 },
        &LANDMARK,
        &RangeBearing { range: f64::NAN, bearing: 0.1 },
    );
    assert_eq!(
        err.unwrap_err().to_string(),
        "noise of output `range` of observation `RangeBearing` is invalid: not finite"
    );
    assert_eq!(bits(&e), before);
    init.std.b = 0.0;
    init.params.d = f64::NAN;
    assert_eq!(BiasEkf::new(init).unwrap_err().to_string(), "initial `params` of `d` is invalid: not finite");
}

#[test]
fn lecture_drift_maps_to_q44() {
    // "The bias can change up to 1 deg/s in 10 minutes": q44 = (T * (pi/180) / 600)^2, per step.
    let rate = 1.0_f64.to_radians() / 600.0;
    let mut init = init();
    init.std.b = 1e-6; // so that the added q44 is not lost in the rounding of a large P44
    init.process_noise = ProcessNoise::PerStepRate(BiasEkfAugmented { b: rate, ..Default::default() });
    let mut e = BiasEkf::new(init).expect("valid");
    let before = e.covariance()[(3, 3)];
    let t = 0.005;
    e.predict(&U, t).expect("valid");
    let q44 = (t * (std::f64::consts::PI / 180.0) / 600.0).powi(2);
    let added = e.covariance()[(3, 3)] - before;
    assert!((added - q44).abs() < 1e-6 * q44, "{added} vs {q44}");
}

/// What `new` now refuses up front instead of failing at every later call.
#[test]
fn new_rejects_noise_that_cannot_work() {
    for (std, reason) in [(-0.1, "must not be negative"), (f64::NAN, "not finite"), (f64::INFINITY, "not finite")] {
        let mut i = init();
        i.measurement_noise.range_bearing.range = std;
        let err = BiasEkf::new(i).unwrap_err().to_string();
        assert_eq!(
            err,
            format!(
                "noise of output `range` of observation `RangeBearing` is invalid: {}",
                if reason == "not finite" { "not finite" } else { "a standard deviation must not be negative" }
            )
        );
    }
    let mut i = init();
    i.std.x = 1e200; // its square overflows: every later step would fail
    assert_eq!(
        BiasEkf::new(i).unwrap_err().to_string(),
        "initial `std` of `x` is invalid: so large that its square overflows"
    );
    let mut i = init();
    i.input_noise = InputNoise::Density(UnicycleInput { v: -1.0, omega: 0.0 });
    assert!(BiasEkf::new(i).unwrap_err().to_string().contains("`input_noise` of `v`"));
    let mut i = init();
    i.process_noise = ProcessNoise::PerStepRate(BiasEkfAugmented { b: f64::NAN, ..Default::default() });
    assert!(BiasEkf::new(i).unwrap_err().to_string().contains("`process_noise` of `b`"));
}

/// `set_covariance` takes an ordinary SPD matrix and refuses an asymmetric, an indefinite and a
/// negative-variance one, changing nothing.
#[test]
fn set_covariance_checks_symmetry_and_definiteness() {
    let mut e = ekf();
    let spd = SMatrix::<f64, 4, 4>::new(
        0.04, 0.01, 0.0, 0.0, //
        0.01, 0.09, 0.002, 0.0, //
        0.0, 0.002, 0.01, -0.001, //
        0.0, 0.0, -0.001, 0.0004,
    );
    e.set_covariance(spd).expect("symmetric positive definite");
    assert_eq!(*e.covariance(), spd);
    let before = bits(&e);
    let mut asymmetric = spd;
    asymmetric[(0, 1)] += 1e-6;
    let mut indefinite = spd;
    indefinite[(0, 1)] = 0.5;
    indefinite[(1, 0)] = 0.5;
    let negative = SMatrix::<f64, 4, 4>::from_diagonal(&estimator_core::nalgebra::Vector4::new(1e10, 1.0, 1.0, -1e-3));
    for (p, reason) in [
        (asymmetric, "`y` is invalid: not symmetric"),
        (indefinite, "not positive semi-definite"),
        (negative, "`b` is invalid: a variance must not be negative"),
    ] {
        let err = e.set_covariance(p).unwrap_err().to_string();
        assert!(err.contains(reason), "{err}");
        assert_eq!(bits(&e), before);
    }
}

/// The setters are checked, and what they set is what the filter then uses.
#[test]
fn set_estimate_and_set_known_params_validate_and_take_effect() {
    let mut e = ekf();
    let before = bits(&e);
    let mut bad = e.estimate();
    bad.y = f64::NAN;
    assert!(e.set_estimate(&bad).unwrap_err().to_string().contains("`mean` of `y`"));
    assert_eq!(bits(&e), before);
    // An angle outside (-pi, pi] is wrapped.
    e.set_estimate(&BiasEkfAugmented { x: 1.0, y: 2.0, phi: 3.0 * std::f64::consts::PI, b: 0.01 }).expect("finite");
    assert_eq!(e.estimate().x, 1.0);
    assert!((e.estimate().phi - std::f64::consts::PI).abs() < 1e-12);
    assert!(e.set_known_params(UnicycleParams { b: 0.0, d: f64::INFINITY }).is_err());
    e.set_known_params(UnicycleParams { b: 0.5, d: 0.4 }).expect("finite");
    // d is known, so it is taken; b is estimated, so the state's value stays.
    assert_eq!(e.params(), UnicycleParams { b: 0.01, d: 0.4 });
    // The initial mean is wrapped too.
    let mut i = init();
    i.mean.phi = -3.5;
    let wrapped = BiasEkf::new(i).expect("valid").estimate().phi;
    assert!((wrapped - (-3.5 + 2.0 * std::f64::consts::PI)).abs() < 1e-12, "{wrapped}");
}

#[test]
fn nees_of_a_non_finite_truth_is_none() {
    let e = ekf();
    let truth = BiasEkfAugmented { x: 0.0, y: f64::NAN, phi: 0.5, b: 0.0 };
    assert_eq!(e.nees(&truth), None);
    let exact = e.estimate();
    assert_eq!(e.nees(&exact), Some(0.0));
}

/// Inflating scales each variance by its factor and each covariance by the square root of both,
/// so the correlations stay; a bad factor is rejected and changes nothing.
#[test]
fn inflate_covariance_keeps_the_correlations() {
    let mut e = ekf();
    e.predict(&U, 0.5).expect("valid");
    let p = *e.covariance();
    e.inflate_covariance(&BiasEkfAugmented { x: 4.0, y: 1.0, phi: 9.0, b: 1.0 }).expect("valid");
    let q = e.covariance();
    let d = [2.0, 1.0, 3.0, 1.0];
    for i in 0..4 {
        for j in 0..4 {
            assert!((q[(i, j)] - d[i] * d[j] * p[(i, j)]).abs() <= 1e-15 * p[(i, j)].abs().max(1e-300), "({i}, {j})");
        }
    }
    let before = bits(&e);
    let err = e.inflate_covariance(&BiasEkfAugmented { x: -1.0, y: 1.0, phi: 1.0, b: 1.0 }).unwrap_err();
    assert!(err.to_string().contains("inflation factor"), "{err}");
    assert_eq!(bits(&e), before);
    assert_eq!(e.covariance_repairs(), 0, "an ordinary filter needs no repair");
}

/// The edges of `set_covariance`: a non-finite entry is named by its row, rounding-level asymmetry
/// of a large P and an exactly singular P are accepted.
#[test]
fn set_covariance_names_rows_and_accepts_rounding() {
    let mut e = ekf();
    let mut p = SMatrix::<f64, 4, 4>::identity();
    p[(2, 0)] = f64::NAN;
    assert!(e.set_covariance(p).unwrap_err().to_string().contains("of `phi` is invalid: not finite"));
    // A large P whose transpose differs by a rounding-level 1e-16 relative.
    let mut big = SMatrix::<f64, 4, 4>::identity() * 1e6;
    big[(0, 1)] = 1e5;
    big[(1, 0)] = f64::from_bits(1e5f64.to_bits() + 1);
    e.set_covariance(big).expect("asymmetric only by rounding");
    // Rank one: singular, positive semi-definite.
    let rank_one = SMatrix::<f64, 4, 4>::from_diagonal(&estimator_core::nalgebra::Vector4::new(1.0, 0.0, 0.0, 0.0));
    e.set_covariance(rank_one).expect("positive semi-definite");
    assert_eq!(*e.covariance(), rank_one);
    // Beside 1e6 the rounding of the eigendecomposition is 4 eps 1e6 = 8.9e-10: an eigenvalue of
    // -1e-10 is within it (accepted, and stored with none negative), one of -1e-8 beyond it.
    let (c, s) = (0.6f64, 0.8f64);
    let r = SMatrix::<f64, 4, 4>::new(c, -s, 0.0, 0.0, s, c, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let turned = |l: f64| {
        let d = SMatrix::<f64, 4, 4>::from_diagonal(&estimator_core::nalgebra::Vector4::new(1e6, l, 1.0, 1.0));
        let rounded = r * d * r.transpose();
        (rounded + rounded.transpose()) * 0.5
    };
    e.set_covariance(turned(-1e-10)).expect("indefinite only by rounding");
    assert!(smallest_eigenvalue(e.covariance()) > 0.0, "{}", e.covariance());
    let before = bits(&e);
    let err = e.set_covariance(turned(-1e-8)).unwrap_err();
    assert!(
        matches!(err, EstimatorError::NotPositiveSemiDefinite { filter: "BiasEkf", smallest, .. } if (smallest + 1e-8).abs() < 1e-9),
        "{err}"
    );
    assert_eq!(bits(&e), before);
    // An asymmetry of exactly the tolerance, 1e-12 of max(|P|, 1), is accepted; twice it is not.
    let mut edge = SMatrix::<f64, 4, 4>::identity();
    edge[(0, 1)] = 1e-12;
    e.set_covariance(edge).expect("at the tolerance");
    edge[(0, 1)] = 2e-12;
    assert!(e.set_covariance(edge).unwrap_err().to_string().contains("not symmetric"));
}

/// The smallest eigenvalue of a symmetric matrix by nalgebra's own decomposition, independent of
/// the filter's Jacobi sweeps.
fn smallest_eigenvalue<const N: usize>(p: &SMatrix<f64, N, N>) -> f64 {
    estimator_core::nalgebra::DMatrix::from_column_slice(N, N, p.as_slice()).symmetric_eigen().eigenvalues.min()
}

/// The rule for an indefinite P: an eigenvalue below zero by more than the rounding of the
/// eigendecomposition (N eps times the largest magnitude, 6.7e-16 beside 1 for the 3 states of
/// `PoseEkf`) is refused with its value, changing nothing; one within it is accepted and stored
/// with no negative eigenvalue. Q diag(1, 1, l) Q' for random rotations Q.
#[test]
fn an_indefinite_covariance_is_refused_beyond_rounding_and_repaired_within_it() {
    use estimator_core::nalgebra::{Matrix3, Rotation3, Vector3};
    use rand::{Rng, SeedableRng};
    let mut pose = PoseEkf::new(PoseEkfInit {
        mean: PoseEkfAugmented { x: 0.0, y: 0.0, phi: 0.5 },
        std: PoseEkfAugmented { x: 0.1, y: 0.1, phi: 0.05 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.01 }),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.02 } },
    })
    .expect("valid");
    let mut rng = rand::rngs::StdRng::seed_from_u64(7);
    let tolerance = 3.0 * f64::EPSILON;
    let mut repaired = 0;
    for _ in 0..20 {
        let axis = Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0));
        let q = Rotation3::from_scaled_axis(axis).into_inner();
        let turned = |l: f64| {
            let p: Matrix3<f64> = q * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, l)) * q.transpose();
            (p + p.transpose()) * 0.5
        };
        let before = pose.covariance().map(f64::to_bits);
        let err = pose.set_covariance(turned(-1e-9)).unwrap_err();
        match err {
            EstimatorError::NotPositiveSemiDefinite { filter: "PoseEkf", smallest, tolerance: t } => {
                assert!((smallest + 1e-9).abs() < 1e-14, "{smallest}");
                assert!((t - tolerance).abs() <= 4.0 * f64::EPSILON * tolerance, "{t} vs {tolerance}");
                let message = err.to_string();
                let named = format!("`PoseEkf` is not positive semi-definite: smallest eigenvalue {smallest:e}");
                assert!(message.contains(&named), "{message}");
            }
            other => panic!("{other}"),
        }
        assert_eq!(pose.covariance().map(f64::to_bits), before, "a refusal changes nothing");
        // Within the rounding: where the filter's decomposition finds an eigenvalue below zero it
        // stores P repaired, positive definite; where it finds none, P as given, which is then
        // semi-definite to that rounding (another decomposition may put it a rounding below zero).
        for l in [-1e-17, 0.0, -0.2 * tolerance] {
            pose.set_covariance(turned(l)).expect("indefinite only by rounding");
            let stored = *pose.covariance();
            if stored == turned(l) {
                assert!(smallest_eigenvalue(&stored) >= -tolerance, "{l}: {stored}");
            } else {
                repaired += 1;
                assert!(smallest_eigenvalue(&stored) > 0.0 && stored.cholesky().is_some(), "{l}: {stored}");
            }
            assert!((stored - turned(l)).abs().max() < 1e-13, "{l}: moved by {}", (stored - turned(l)).abs().max());
        }
    }
    assert!(repaired > 10, "the repair was taken {repaired} times of 60");
    // Diagonal, where the eigenvalues are exact: -1e-17 is accepted and lifted to the repair's floor,
    // 1e-14 of the largest; a variance of -1e-15, beyond 6.7e-16, is refused naming its state.
    pose.set_covariance(Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1e-17))).expect("within rounding");
    assert_eq!(*pose.covariance(), Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 1e-14)));
    let err = pose.set_covariance(Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1e-15))).unwrap_err();
    assert!(err.to_string().contains("`phi` is invalid: a variance must not be negative"), "{err}");
}

/// A step too short to move anything is taken exactly: dt = 5e-324 (the smallest subnormal,
/// where 1 / dt overflows), 1e-300 and 1e-20. The mean moves by the Euler step dt v (cos, sin)
/// from the origin, to rounding, the heading not at all, and P by dt times the densities: the
/// input noise on x and y correlates them by dt sigma_v^2 cos(phi) sin(phi), 0 where it underflows.
#[test]
fn a_step_too_short_to_move_anything_is_taken_exactly() {
    let (phi, sigma_v) = (0.5_f64, 0.05);
    for dt in [5e-324, 1e-300, 1e-20] {
        let mut i = init();
        i.mean = BiasEkfAugmented { x: 0.0, y: 0.0, phi, b: 0.0 };
        let mut e = BiasEkf::new(i).expect("valid");
        let p0 = *e.covariance();
        e.predict(&U, dt).unwrap_or_else(|err| panic!("dt {dt:e}: {err}"));
        let (x, p) = (e.mean(), e.covariance());
        let near = |got: f64, want: f64| (got - want).abs() <= 1e-15 * want.abs() + 5e-324;
        assert!(near(x[0], dt * U.v * phi.cos()) && near(x[1], dt * U.v * phi.sin()), "dt {dt:e}: {x}");
        assert_eq!((x[2], x[3]), (phi, 0.0), "dt {dt:e}");
        assert!(p.iter().all(|v| v.is_finite()) && p == &p.transpose(), "dt {dt:e}: {p}");
        assert!((p - p0).abs().max() <= 4.0 * f64::EPSILON * p0.abs().max(), "dt {dt:e}: {p}");
        let xy = dt * sigma_v * sigma_v * phi.cos() * phi.sin();
        assert!((p[(0, 1)] - xy).abs() <= 1e-12 * xy + 1e-322, "dt {dt:e}: P_xy {} vs {xy}", p[(0, 1)]);
        assert!(p.cholesky().is_some(), "dt {dt:e}");
    }
}

/// The float just above pi wraps to pi exactly (rem_euclid rounds up to 2 pi there; the guard
/// brings it back), and a just-negative zero stays in the interval.
#[test]
fn wrap_angle_rounding_guard() {
    use estimator_core::wrap_angle;
    use std::f64::consts::PI;
    assert_eq!(wrap_angle(f64::from_bits(PI.to_bits() + 1)), PI);
    let w = wrap_angle(-PI - 1e-15);
    assert!(w > 0.0 && w <= PI, "{w}");
}

/// P is exactly symmetric after every predict and update, not only to a tolerance.
#[test]
fn covariance_is_exactly_symmetric() {
    let mut e = ekf();
    for k in 0..200 {
        e.predict(&UnicycleInput { v: 1.0, omega: 0.3 * (k as f64 * 0.1).sin() }, 0.05).expect("valid");
        assert_eq!(*e.covariance(), e.covariance().transpose(), "after predict {k}");
        if k % 5 == 0 {
            let z = RangeBearing { range: 5.0, bearing: 0.3 };
            let _ = e.update_gated(&z, &LANDMARK, estimator_core::Gate::nis(1e9));
            assert_eq!(*e.covariance(), e.covariance().transpose(), "after update {k}");
        }
    }
}

/// An innovation covariance that overflows is reported as such, and changes nothing.
#[test]
fn an_overflowing_innovation_covariance_is_singular_not_a_poisoned_state() {
    let mut e = ekf();
    let p = SMatrix::<f64, 4, 4>::from_diagonal(&estimator_core::nalgebra::Vector4::new(1e307, 1e307, 1.0, 1.0));
    e.set_covariance(p).expect("finite and definite");
    let before = bits(&e);
    let std = RangeBearing { range: 1.34e154, bearing: 0.1 }; // its square, 1.7956e308, is still finite
    let err = e.update_with_noise(&RangeBearing { range: 5.0, bearing: 0.0 }, &LANDMARK, &std).unwrap_err();
    assert!(matches!(err, EstimatorError::SingularInnovation { observation: "RangeBearing" }), "{err:?}");
    assert_eq!(bits(&e), before);
}

/// The marginal NEES over (x, phi) equals e' S^-1 e with S the 2x2 sub-block of P, inverted by
/// hand; the unmarked components' truth (even NaN) does not enter.
#[test]
fn marginal_nees_is_that_of_the_sub_block() {
    let mut e = ekf();
    e.predict(&U, 0.7).expect("valid");
    let (x, p) = (*e.mean(), *e.covariance());
    let truth = BiasEkfAugmented { x: x[0] + 0.03, y: f64::NAN, phi: x[2] - 0.02, b: f64::NAN };
    let (e0, e2) = (-0.03, 0.02);
    let (a, b, d) = (p[(0, 0)], p[(0, 2)], p[(2, 2)]);
    let by_hand = (d * e0 * e0 - 2.0 * b * e0 * e2 + a * e2 * e2) / (a * d - b * b);
    let nees = e.nees_of(&truth, &[true, false, true, false]).expect("defined");
    assert!((nees - by_hand).abs() < 1e-9 * by_hand, "{nees} vs {by_hand}");
    assert_eq!(e.nees(&truth), None, "the full NEES needs every component");
}

/// The debug view names the filter and shows its mean and covariance.
#[test]
fn debug_shows_the_filter_by_name_with_its_mean_and_covariance() {
    let e = ekf();
    let shown = format!("{e:?}");
    assert!(shown.starts_with("BiasEkf { x: ") && shown.contains(", P: ") && shown.ends_with(", .. }"), "{shown}");
    assert!(shown.contains("0.5"), "the heading 0.5 is in the mean: {shown}");
}

/// A `#[positive]` output (the range) measured zero or negative is refused by name, and the filter
/// is left bit for bit as it was: a sighting "at the sensor" has no bearing to speak of, and taken
/// anyway it shrank sigma_x from 0.050 to 0.029 m.
#[test]
fn a_range_that_is_not_positive_is_refused() {
    let mut e = ekf();
    e.predict(&U, 0.1).expect("valid");
    let before = bits(&e);
    for range in [0.0, -0.0, -1.0, -1e-300] {
        let err = e.update(&RangeBearing { range, bearing: 0.3 }, &LANDMARK).unwrap_err();
        assert_eq!(
            err,
            EstimatorError::NotPositiveMeasurement { observation: "RangeBearing", name: "range", value: range },
            "{err}"
        );
        assert!(err.to_string().contains("`range` of observation `RangeBearing`"), "{err}");
        assert_eq!(bits(&e), before);
    }
    // The smallest positive range is a measurement like any other.
    assert!(e.update(&RangeBearing { range: 5.8, bearing: 0.0 }, &LANDMARK).is_ok());
    const { assert!(<RangeBearing as estimator_core::NamedVector<2>>::POSITIVE[0]) };
    const { assert!(!<RangeBearing as estimator_core::NamedVector<2>>::POSITIVE[1]) };
}

/// An estimated parameter with a zero prior sigma and no random walk can never move, and the
/// other components would absorb its error: the filter refuses it, naming it. With a walk, or a
/// prior sigma, it is a parameter like any other.
#[test]
fn an_estimated_parameter_that_cannot_move_is_refused() {
    let frozen = BiasEkfInit {
        std: BiasEkfAugmented { b: 0.0, ..init().std },
        process_noise: ProcessNoise::Density(BiasEkfAugmented::default()),
        ..init()
    };
    let err = BiasEkf::new(frozen).unwrap_err();
    assert!(
        matches!(err, EstimatorError::InvalidInit { field: "std", name: "b", reason } if reason.contains("can never move")),
        "{err}"
    );
    let walking = BiasEkfInit {
        process_noise: ProcessNoise::Density(BiasEkfAugmented { b: 1e-4, ..Default::default() }),
        ..frozen
    };
    assert!(BiasEkf::new(walking).is_ok());
    // A state with a zero prior sigma is known exactly at the start, which is allowed.
    let known_start = BiasEkfInit { std: BiasEkfAugmented { x: 0.0, ..init().std }, ..init() };
    assert!(BiasEkf::new(known_start).is_ok());
}

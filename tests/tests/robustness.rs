//! Robustness: a 10-million-step soak, property tests over random states, inputs and measurements,
//! and degenerate geometry that must give a typed error, never a poisoned state.

use estimator_core::EstimatorError;
use estimator_core::KalmanFilter;
use estimator_core::nalgebra::{SMatrix, SVector};
use estimator_core::{InputNoise, Jacobians, ProcessNoise};
use models::unicycle::*;
use proptest::prelude::*;
use std::f64::consts::PI;

const NOISE: UnicycleNoise = UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } };

fn ekf_at(x: f64, y: f64, phi: f64, b: f64, d: f64) -> BiasOffsetEkf {
    BiasOffsetEkf::new(BiasOffsetEkfInit {
        mean: BiasOffsetEkfAugmented { x, y, phi, b, d },
        std: BiasOffsetEkfAugmented { x: 0.5, y: 0.5, phi: 0.1, b: 0.02, d: 0.2 },
        process_noise: ProcessNoise::Density(BiasOffsetEkfAugmented { x: 0.01, y: 0.01, phi: 0.001, b: 1e-4, d: 0.0 }),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.02 }),
        params: UnicycleParams::default(),
        measurement_noise: NOISE,
    })
    .expect("valid init")
}

fn bits(e: &BiasOffsetEkf) -> Vec<u64> {
    e.mean().iter().chain(e.covariance().iter()).map(|v| v.to_bits()).collect()
}

fn symmetric_positive_definite<const N: usize>(p: &SMatrix<f64, N, N>) -> bool {
    *p == p.transpose() && p.cholesky().is_some()
}

/// 10 million predict/update steps on a loop among four landmarks: P stays symmetric positive
/// definite and finite throughout. A small LCG drives the noise so the loop itself costs nothing.
#[test]
fn soak_ten_million_steps() {
    let landmarks = [(15.0, 0.0), (0.0, 15.0), (-15.0, 0.0), (0.0, -15.0)];
    let mut ekf = ekf_at(0.0, 0.0, 0.0, 0.0, 0.0);
    let (mut tx, mut ty, mut tphi) = (0.0f64, 0.0f64, 0.0f64);
    let (b_true, d_true, dt) = (0.007, 0.3, 0.005);
    let mut state = 0x9E37_79B9_7F4A_7C15u64;
    let mut noise = move || {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64) - 0.5
    };
    let steps = 10_000_000;
    let (mut updates, mut gated) = (0usize, 0usize);
    for k in 0..steps {
        let (v, omega_real) = (1.0, 0.1);
        tx += dt * v * tphi.cos();
        ty += dt * v * tphi.sin();
        tphi = estimator_core::wrap_angle(tphi + dt * omega_real);
        let u = UnicycleInput { v: v + 0.05 * noise(), omega: omega_real + b_true + 0.02 * noise() };
        ekf.predict(&u, dt).expect("a finite prediction");
        // One landmark update per step, cycling through the landmarks.
        let (xa, ya) = landmarks[k % 4];
        let (xs, ys) = (tx + d_true * tphi.cos(), ty + d_true * tphi.sin());
        let z = RangeBearing {
            range: ((xa - xs).powi(2) + (ya - ys).powi(2)).sqrt() + 0.1 * noise(),
            bearing: estimator_core::wrap_angle((ya - ys).atan2(xa - xs) - tphi + 0.01 * noise()),
        };
        match ekf.update_gated(&z, &RangeBearingData { xa, ya }, estimator_core::Gate::nis(30.0)) {
            Ok(_) => updates += 1,
            Err(EstimatorError::Gated { .. }) => gated += 1,
            Err(e) => panic!("step {k}: {e}"),
        }
        if k % 100_000 == 0 || k == steps - 1 {
            assert!(ekf.mean().iter().all(|v| v.is_finite()), "step {k}: non-finite mean");
            assert!(symmetric_positive_definite(ekf.covariance()), "step {k}: P is not SPD: {}", ekf.covariance());
        }
    }
    assert!(gated < steps / 100, "{gated} gated of {steps}");
    assert_eq!(updates + gated, steps);
    // And the filter still knows where it is and what its parameters are.
    assert!((ekf.state().x - tx).abs() < 0.1 && (ekf.state().y - ty).abs() < 0.1);
    assert!((ekf.params().b - b_true).abs() < 5.0 * ekf.std().b.max(1e-4));
    assert!((ekf.params().d - d_true).abs() < 5.0 * ekf.std().d.max(1e-3));
}

#[test]
fn degenerate_geometry_gives_typed_errors() {
    let mut e = ekf_at(1.0, 2.0, 0.3, 0.0, 0.0);
    let before = bits(&e);
    // A landmark exactly at the sensor: the range Jacobian is undefined.
    let err = e.update(&RangeBearing { range: 0.5, bearing: 0.0 }, &RangeBearingData { xa: 1.0, ya: 2.0 }).unwrap_err();
    assert!(matches!(err, EstimatorError::NonFiniteResult { step: "update", name: "RangeBearing" }), "{err}");
    assert_eq!(bits(&e), before);
    // A very large dt overflows the covariance: rejected, not poisoned.
    let err = e.predict(&UnicycleInput { v: 1e300, omega: 1.0 }, 1e300).unwrap_err();
    assert!(matches!(err, EstimatorError::NonFiniteResult { step: "predict", .. }), "{err}");
    assert_eq!(bits(&e), before);
    // dt = 0 is a valid no-op: simultaneous events in a merged log.
    e.predict(&UnicycleInput { v: 1.0, omega: 1.0 }, 0.0).expect("dt = 0 is valid");
    assert_eq!(bits(&e), before);
    // A tiny but definite S (P = 1e-300 I, R subnormal) is an ordinary update: the measurement,
    // far surer than the estimate, moves it onto itself, and P stays finite and definite.
    let mut tiny = ekf_at(1.0, 2.0, 0.3, 0.0, 0.0);
    tiny.set_covariance(SMatrix::identity() * 1e-300).expect("valid");
    let z = RangeBearing { range: 5.0, bearing: 0.5 };
    let landmark = RangeBearingData { xa: 5.0, ya: 5.0 };
    let sure = RangeBearing { range: 1e-160, bearing: 1e-160 };
    let before = tiny.innovation(&z, &landmark).expect("valid").residual;
    let innovation = tiny.update_with_noise(&z, &landmark, &sure).expect("S is tiny but definite");
    assert!(innovation.nis > 1e250, "a residual of {before} against a sigma of 1e-150: NIS {}", innovation.nis);
    let after = tiny.innovation(&z, &landmark).expect("valid").residual;
    assert!(after.norm() < 0.1 * before.abs().max(), "{before} -> {after}");
    assert!(tiny.mean().iter().chain(tiny.covariance().iter()).all(|v| v.is_finite()));
    assert!(tiny.covariance().cholesky().is_some());
}

/// A call that may be valid or not, as the property tests draw them.
#[derive(Debug, Clone)]
enum Call {
    Predict { v: f64, omega: f64, dt: f64 },
    Update { range: f64, bearing: f64, xa: f64, ya: f64, gate: Option<f64> },
}

fn finite_call() -> impl Strategy<Value = Call> {
    prop_oneof![
        (-5.0..5.0, -3.0..3.0, 0.0..0.5).prop_map(|(v, omega, dt)| Call::Predict { v, omega, dt }),
        (0.0..50.0, -4.0..4.0, -30.0..30.0, -30.0..30.0, prop::option::of(1.0..50.0))
            .prop_map(|(range, bearing, xa, ya, gate)| Call::Update { range, bearing, xa, ya, gate }),
    ]
}

fn bad_value() -> impl Strategy<Value = f64> {
    prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)]
}

fn apply(e: &mut BiasOffsetEkf, call: &Call) -> Result<(), EstimatorError> {
    match *call {
        Call::Predict { v, omega, dt } => e.predict(&UnicycleInput { v, omega }, dt),
        Call::Update { range, bearing, xa, ya, gate } => {
            let (z, data) = (RangeBearing { range, bearing }, RangeBearingData { xa, ya });
            match gate {
                Some(g) => e.update_gated(&z, &data, estimator_core::Gate::nis(g)).map(drop),
                None => e.update(&z, &data).map(drop),
            }
        }
    }
}

fn start() -> impl Strategy<Value = BiasOffsetEkf> {
    (-20.0..20.0, -20.0..20.0, -PI..PI, -0.05..0.05, -0.5..0.5).prop_map(|(x, y, phi, b, d)| ekf_at(x, y, phi, b, d))
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    /// From finite input the filter never holds a non-finite value, and angles stay in (-pi, pi].
    #[test]
    fn finite_input_keeps_the_filter_finite_and_angles_wrapped(mut e in start(), calls in prop::collection::vec(finite_call(), 1..60)) {
        for call in &calls {
            let before = bits(&e);
            if apply(&mut e, call).is_err() {
                prop_assert_eq!(&bits(&e), &before, "a rejected {:?} changed the filter", call);
            }
            prop_assert!(e.mean().iter().chain(e.covariance().iter()).all(|v| v.is_finite()));
            let phi = e.state().phi;
            prop_assert!(phi > -PI && phi <= PI, "phi = {}", phi);
        }
    }

    /// A non-finite value anywhere, or a negative dt, is rejected and changes nothing.
    #[test]
    fn invalid_calls_change_nothing(mut e in start(), warmup in prop::collection::vec(finite_call(), 0..10), bad in bad_value(), slot in 0usize..7, neg_dt in -10.0..-1e-9) {
        for call in &warmup {
            let _ = apply(&mut e, call);
        }
        let before = bits(&e);
        let call = match slot {
            0 => Call::Predict { v: bad, omega: 0.1, dt: 0.01 },
            1 => Call::Predict { v: 1.0, omega: bad, dt: 0.01 },
            2 => Call::Predict { v: 1.0, omega: 0.1, dt: bad },
            3 => Call::Predict { v: 1.0, omega: 0.1, dt: neg_dt },
            4 => Call::Update { range: bad, bearing: 0.0, xa: 5.0, ya: 5.0, gate: None },
            5 => Call::Update { range: 5.0, bearing: bad, xa: 5.0, ya: 5.0, gate: None },
            _ => Call::Update { range: 5.0, bearing: 0.0, xa: bad, ya: 5.0, gate: None },
        };
        prop_assert!(apply(&mut e, &call).is_err(), "{:?} was accepted", call);
        prop_assert_eq!(bits(&e), before);
    }

    /// An outlier fails the gate and changes nothing; its NIS is reported.
    #[test]
    fn gated_outliers_change_nothing(mut e in start(), xa in -30.0..30.0, ya in -30.0..30.0, jump in 20.0..1000.0) {
        let data = RangeBearingData { xa, ya };
        let predicted = e.innovation(&RangeBearing { range: 1.0, bearing: 0.0 }, &data);
        prop_assume!(predicted.is_ok());
        let range = 1.0 - predicted.expect("checked").residual[0] + jump;
        let before = bits(&e);
        let result = e.update_gated(&RangeBearing { range, bearing: 0.0 }, &data, estimator_core::Gate::nis(9.21));
        prop_assert!(matches!(result, Err(EstimatorError::Gated { nis, .. }) if nis > 9.21), "{:?}", result);
        prop_assert_eq!(bits(&e), before);
    }

    /// A singular S (zero covariance and zero measurement noise) is rejected and changes nothing.
    #[test]
    fn singular_innovation_changes_nothing(mut e in start(), range in 0.01..50.0, bearing in -3.0..3.0) {
        e.set_covariance(SMatrix::zeros()).expect("zero is positive semi-definite");
        let before = bits(&e);
        let zero = RangeBearing { range: 0.0, bearing: 0.0 };
        let result = e.update_with_noise(&RangeBearing { range, bearing }, &RangeBearingData { xa: 40.0, ya: 40.0 }, &zero);
        prop_assert!(matches!(result, Err(EstimatorError::SingularInnovation { .. })), "{:?}", result);
        prop_assert_eq!(bits(&e), before);
    }
}

/// A landmark exactly in line with the sensor along an axis (xa == x or ya == y) is an ordinary
/// sighting: H is finite and equals central differences, and the update is accepted. Only a
/// landmark at the sensor itself is rejected.
#[test]
fn atan2_jacobian_is_right_dead_ahead_along_each_axis() {
    for (xa, ya) in [(7.0, 0.0), (-7.0, 0.0), (0.0, 7.0), (0.0, -7.0), (7.0, 7.0)] {
        for phi in [0.0, 0.3, -2.0] {
            let mut ekf = ekf_at(0.0, 0.0, phi, 0.0, 0.0);
            let data = RangeBearingData { xa, ya };
            let (h, jac) = ekf.observation_jacobian::<RangeBearing, 2, 2>(&data);
            let (h_fd, jac_fd) = ekf.observation_jacobian_fd::<RangeBearing, 2, 2>(&data, 1e-6);
            assert!(jac.iter().all(|v| v.is_finite()), "({xa}, {ya}), phi {phi}: H = {jac}");
            assert!((h - h_fd).norm() < 1e-12, "({xa}, {ya}): value {h} vs {h_fd}");
            assert!((jac - jac_fd).norm() < 1e-6, "({xa}, {ya}), phi {phi}: H {jac} vs {jac_fd}");
            // The dual numbers too: num-dual's own atan2 goes through atan(y / x), NaN at x = 0.
            let dual = ekf.clone().with_jacobians(Jacobians::Autodiff);
            let (_, jac_dual) = dual.observation_jacobian::<RangeBearing, 2, 2>(&data);
            assert!(
                jac_dual.iter().all(|v| v.is_finite()) && (jac - jac_dual).norm() < 1e-12,
                "({xa}, {ya}), phi {phi}: {jac} vs {jac_dual}"
            );
            let z = RangeBearing { range: h[0], bearing: h[1] };
            ekf.update(&z, &data).expect("an exact sighting dead ahead is accepted");
        }
    }
    let mut at_sensor = ekf_at(0.0, 0.0, 0.0, 0.0, 0.0);
    let before = bits(&at_sensor);
    let err = at_sensor.update(&RangeBearing { range: 0.5, bearing: 0.0 }, &RangeBearingData { xa: 0.0, ya: 0.0 });
    assert!(matches!(err, Err(EstimatorError::NonFiniteResult { .. })), "{err:?}");
    assert_eq!(bits(&at_sensor), before);
}

/// An angle of 1e300 rad is a corrupt row, not a measurement: wrapping it would feed noise to the
/// filter. It is rejected, named, and changes nothing.
#[test]
fn an_absurd_angle_is_rejected_not_wrapped() {
    let mut ekf = ekf_at(0.0, 0.0, 0.0, 0.0, 0.0);
    let before = bits(&ekf);
    let err = ekf.update(&RangeBearing { range: 5.0, bearing: 1e300 }, &RangeBearingData { xa: 5.0, ya: 0.0 });
    assert_eq!(
        err.unwrap_err().to_string(),
        "angle `bearing` of observation `RangeBearing` is 1e300 rad, beyond +-1e6 rad: not an angle"
    );
    assert_eq!(bits(&ekf), before);
}

estimator_core::model! {
    /// The Van der Pol oscillator with an unknown mu and no process noise at all: the information
    /// about mu grows without bound, and rounding alone could make P indefinite.
    model VanDerPol {
        states { p, q }
        params { mu = 1.0 }
        dynamics(rk4) {
            p = q;
            q = mu * (1.0 - p * p) * q - p;
        }
        observation Position() { pos = p; }
        filter MuEkf estimates { mu }
    }
}

/// No process noise on any component: P stays symmetric positive definite at every one of 6000
/// steps, so NEES is always defined.
#[test]
fn covariance_stays_positive_definite_without_any_process_noise() {
    let filter = |mean, std| {
        MuEkf::new(MuEkfInit {
            mean,
            std,
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::default(),
            params: VanDerPolParams::default(),
            measurement_noise: VanDerPolNoise { position: Position { pos: 0.01 } },
        })
        .expect("valid")
    };
    // The truth is the same model run without noise from the true mu.
    let step = |x: &SVector<f64, 2>| {
        <VanDerPol as estimator_core::Model<2, 0, 1>>::process(x, &SVector::zeros(), &SVector::from([1.5]), 0.01)
    };
    let mut truth = SVector::<f64, 2>::new(2.0, 0.0);
    let mut ekf = filter(MuEkfAugmented { p: 2.0, q: 0.0, mu: 1.0 }, MuEkfAugmented { p: 0.1, q: 0.1, mu: 1.0 });
    let mut seed = 7u64;
    let mut noise = || {
        seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.02
    };
    for k in 0..6000 {
        truth = step(&truth);
        ekf.predict(&VanDerPolInput {}, 0.01).expect("finite");
        let z = Position { pos: truth[0] + noise() };
        ekf.update(&z, &PositionData {}).expect("finite");
        assert!(symmetric_positive_definite(ekf.covariance()), "step {k}: P = {}", ekf.covariance());
        let nees = ekf.nees(&MuEkfAugmented { p: truth[0], q: truth[1], mu: 1.5 });
        assert!(nees.is_some_and(f64::is_finite), "step {k}: NEES undefined");
    }
    assert!((ekf.params().mu - 1.5).abs() < 0.01, "mu = {}", ekf.params().mu);
    assert!(ekf.covariance_repairs() > 0, "the repairs are counted");
}

estimator_core::model! {
    /// A saturating sensor: its reading is tanh of a gain times the state.
    model Saturating {
        states { x }
        inputs { v }
        params { k = 1.0 }
        process(dt) { x = x + dt * v; }
        observation Reading() { r = (k * x).tanh(); }
        filter Gain estimates { k }
    }
}

/// Far into saturation (k x = 800, where num-dual's tanh, sinh / cosh, is NaN) both Jacobian
/// paths give the derivative of tanh there: zero, not NaN.
#[test]
fn tanh_is_differentiable_far_into_saturation() {
    for x in [800.0, -800.0, 0.3] {
        let ekf = Gain::new(GainInit {
            mean: GainAugmented { x, k: 1.0 },
            std: GainAugmented { x: 1.0, k: 0.1 },
            process_noise: ProcessNoise::Density(GainAugmented::default()),
            input_noise: InputNoise::Density(SaturatingInput::default()),
            params: SaturatingParams::default(),
            measurement_noise: SaturatingNoise { reading: Reading { r: 0.01 } },
        })
        .expect("valid");
        let (_, h) = ekf.observation_jacobian::<Reading, 1, 0>(&ReadingData {});
        let (_, h_dual) =
            ekf.clone().with_jacobians(Jacobians::Autodiff).observation_jacobian::<Reading, 1, 0>(&ReadingData {});
        let slope = 1.0 - x.tanh().powi(2);
        assert!(h_dual.iter().all(|v| v.is_finite()) && (h - h_dual).norm() < 1e-15, "x = {x}: {h} vs {h_dual}");
        assert!((h[(0, 0)] - slope).abs() < 1e-15 && (h[(0, 1)] - x * slope).abs() < 1e-14, "x = {x}: {h}");
    }
}

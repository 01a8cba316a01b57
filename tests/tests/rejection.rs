//! Bad input returns a typed error naming what was wrong, and leaves the filter bit-for-bit as it was.

use estimator_core::EstimatorError;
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
        noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.02 } },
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
    let err = e.update_gated(&RangeBearing { range: 50.0, bearing: 0.0 }, &LANDMARK, 9.21).unwrap_err();
    assert!(matches!(err, EstimatorError::Gated { nis, .. } if nis > 9.21), "{err}");
    assert_eq!(bits(&e), before);
}

#[test]
fn accepted_update_returns_the_innovation_and_wraps_angles() {
    let mut e = ekf();
    let predicted = e.innovation(&RangeBearing { range: 0.0, bearing: 0.0 }, &LANDMARK).expect("valid");
    let h_bearing = -predicted.residual[1];
    // A measured bearing a full turn away from the prediction is the same bearing: residual ~ 0.
    let z = RangeBearing { range: -predicted.residual[0], bearing: h_bearing + 2.0 * std::f64::consts::PI };
    let innovation = e.update(&z, &LANDMARK).expect("valid");
    assert!(innovation.residual.abs().max() < 1e-9, "{}", innovation.residual);
    assert!(innovation.nis < 1e-12);
    assert!(e.state().phi > -std::f64::consts::PI && e.state().phi <= std::f64::consts::PI);
}

#[test]
fn invalid_initial_values_are_named() {
    let mut init = BiasEkfInit {
        mean: BiasEkfAugmented::default(),
        std: BiasEkfAugmented { b: -1.0, ..Default::default() },
        process_noise: ProcessNoise::Density(BiasEkfAugmented::default()),
        input_noise: InputNoise::Density(UnicycleInput::default()),
        params: UnicycleParams::default(),
        noise: UnicycleNoise::default(),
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

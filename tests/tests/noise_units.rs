//! Noise in physical units: under the density forms, predicting across the same second with the same
//! held input in 1, 2, 10 or 100 steps gives the same covariance; under the lecture's per-step forms
//! it does not. Also: looking ahead with `predicted` never changes the filter.

use estimator_core::KalmanFilter;
use estimator_core::nalgebra::SMatrix;
use estimator_core::{InputNoise, ProcessNoise};
use models::pendulum::*;
use models::unicycle::*;

const SLICINGS: [usize; 4] = [1, 2, 10, 100];

/// ||P_n - P_100|| / ||P_100|| (Frobenius) for every slicing n, after 1 s.
fn spread<const N: usize>(p_after: impl Fn(usize) -> SMatrix<f64, N, N>) -> Vec<f64> {
    let reference = p_after(100);
    SLICINGS.iter().map(|&n| (p_after(n) - reference).norm() / reference.norm()).collect()
}

fn unicycle(densities: bool) -> BiasEkf {
    let walk = BiasEkfAugmented { b: 1e-3, ..Default::default() };
    // A speed sensor's and a gyro's noise densities [m/s sqrt(s), rad/s sqrt(s)].
    let input = UnicycleInput { v: 0.05, omega: 2e-3 };
    BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.3, b: 0.01 },
        std: BiasEkfAugmented { x: 1e-3, y: 1e-3, phi: 1e-3, b: 1e-3 },
        process_noise: if densities { ProcessNoise::Density(walk) } else { ProcessNoise::PerStepRate(walk) },
        input_noise: if densities { InputNoise::Density(input) } else { InputNoise::PerSample(input) },
        params: UnicycleParams::default(),
        noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.05, bearing: 0.01 } },
    })
    .expect("valid init")
}

/// Straight ahead (the gyro reads the bias alone), so that the discrete model's own Euler error does
/// not enter: what is left to compare is how the noise is added.
fn unicycle_p(densities: bool, steps: usize) -> SMatrix<f64, 4, 4> {
    let mut ekf = unicycle(densities);
    for _ in 0..steps {
        ekf.predict(&UnicycleInput { v: 1.0, omega: 0.01 }, 1.0 / steps as f64).expect("finite");
    }
    *ekf.covariance()
}

/// A slow pendulum (inertia 4.9 kg m^2, period about 30 s), so that one RK4 step of 1 s is still an
/// accurate step of the dynamics.
fn pendulum(densities: bool) -> FrictionEkf {
    let walk = FrictionEkfAugmented { theta: 0.0, omega: 0.05, k1: 1e-3 };
    FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: 2.5, omega: 0.1, k1: 0.01 },
        std: FrictionEkfAugmented { theta: 1e-3, omega: 1e-3, k1: 1e-3 },
        process_noise: if densities { ProcessNoise::Density(walk) } else { ProcessNoise::PerStepRate(walk) },
        input_noise: InputNoise::default(),
        params: PendulumParams { i1: 4.9, ..Default::default() },
        noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
    })
    .expect("valid init")
}

fn pendulum_p(densities: bool, steps: usize) -> SMatrix<f64, 3, 3> {
    let mut ekf = pendulum(densities);
    for _ in 0..steps {
        ekf.predict(&PendulumInput {}, 1.0 / steps as f64).expect("finite");
    }
    *ekf.covariance()
}

/// With densities, P after one second does not depend on how the second is sliced; with the
/// lecture's per-step forms, 1 step adds 100 times the variance of 100 steps.
fn only_per_step_forms_depend_on_the_slicing<const N: usize>(
    model: &str,
    p: impl Fn(bool, usize) -> SMatrix<f64, N, N>,
) {
    let d = spread(|n| p(true, n));
    eprintln!("{model}, 1/2/10/100 steps: densities {d:?}");
    assert!(d.iter().all(|&e| e < 0.01), "{model}, density forms: relative differences {d:?}");
    let lecture = spread(|n| p(false, n));
    eprintln!("{model}, 1/2/10/100 steps: per step {lecture:?}");
    assert!(lecture[0] > 0.5, "{model}: per-step forms should depend on the slicing: {lecture:?}");
}

#[test]
fn unicycle_covariance_does_not_depend_on_how_the_second_is_sliced() {
    only_per_step_forms_depend_on_the_slicing("unicycle", unicycle_p);
}

#[test]
fn rk4_pendulum_covariance_does_not_depend_on_how_the_second_is_sliced() {
    only_per_step_forms_depend_on_the_slicing("pendulum", pendulum_p);
}

#[test]
fn random_walk_variance_grows_as_density_squared_times_time() {
    // A parameter that nothing observes: its variance after t is p0 + s^2 t, exactly.
    let (p0, s, t) = (1e-3f64, 1e-3f64, 9.0);
    let mut ekf = unicycle(true);
    let mut elapsed = 0.0;
    for k in 0..300 {
        let dt = if k % 3 == 0 { 0.01 } else { 0.04 };
        ekf.predict(&UnicycleInput { v: 1.0, omega: 0.2 }, dt).expect("finite");
        elapsed += dt;
    }
    assert!((elapsed - t).abs() < 1e-9);
    let var_b = ekf.covariance()[(BiasEkfAugmented::B, BiasEkfAugmented::B)];
    assert!((var_b - (p0 * p0 + s * s * t)).abs() < 1e-12 * var_b, "var b {var_b}");
}

#[test]
fn a_zero_step_adds_no_noise_under_densities() {
    let mut ekf = unicycle(true);
    let before = *ekf.covariance();
    ekf.predict(&UnicycleInput { v: 1.0, omega: 0.2 }, 0.0).expect("a zero step is valid");
    assert_eq!(*ekf.covariance(), before);
}

#[test]
fn looking_ahead_never_changes_the_filter() {
    let mut ekf = unicycle(true);
    ekf.predict(&UnicycleInput { v: 1.0, omega: 0.2 }, 0.1).expect("finite");
    let (mean, cov) = (*ekf.mean(), *ekf.covariance());
    let u = UnicycleInput { v: 1.0, omega: 0.2 };
    let ahead = ekf.predicted(&u, 0.3).expect("finite");
    assert_eq!((*ekf.mean(), *ekf.covariance()), (mean, cov), "predicted changed the filter");
    let mut stepped = ekf.clone();
    stepped.predict(&u, 0.3).expect("finite");
    assert_eq!((*ahead.mean(), *ahead.covariance()), (*stepped.mean(), *stepped.covariance()));
    // An invalid look-ahead is an error and leaves the filter as it was.
    assert!(ekf.predicted(&u, -1.0).is_err());
    assert_eq!((*ekf.mean(), *ekf.covariance()), (mean, cov));
}

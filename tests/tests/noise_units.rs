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
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.05, bearing: 0.01 } },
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
        measurement_noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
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

/// Which noise a run has: the random walk, the input noise, both, or none (the propagation of
/// P(0) alone, subtracted to leave what the noise added).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Sources {
    Walk,
    Input,
    Both,
    Neither,
}

impl Sources {
    fn walk(self) -> bool {
        matches!(self, Sources::Walk | Sources::Both)
    }
    fn input(self) -> bool {
        matches!(self, Sources::Input | Sources::Both)
    }
}

/// The covariance the noise adds over one second, sliced into `steps`: P with the sources less P
/// without any (P is linear in the noise, so the propagation of P(0) drops out), and the whole P.
fn noise_added<const N: usize>(
    p: impl Fn(Sources, usize) -> SMatrix<f64, N, N>,
    sources: Sources,
    steps: usize,
) -> (SMatrix<f64, N, N>, SMatrix<f64, N, N>) {
    let whole = p(sources, steps);
    (whole - p(Sources::Neither, steps), whole)
}

fn correlations<const N: usize>(p: &SMatrix<f64, N, N>) -> SMatrix<f64, N, N> {
    SMatrix::from_fn(|i, j| {
        let d = (p[(i, i)] * p[(j, j)]).sqrt();
        if d > 0.0 { p[(i, j)] / d } else { 0.0 }
    })
}

/// One 1 s step against 100 steps of 10 ms, for each noise source alone and for both: the
/// covariance each adds within 1 % (Frobenius) and every correlation of what it adds within 0.01;
/// and every correlation of the whole P within 0.01. Returns the worst figures, for docs/noise.md.
fn step_invariance<const N: usize>(
    model: &str,
    whole_p: bool,
    p: impl Fn(Sources, usize) -> SMatrix<f64, N, N>,
) -> (f64, f64, f64) {
    let (mut worst_norm, mut worst_corr, mut worst_whole) = (0.0f64, 0.0f64, 0.0f64);
    for sources in [Sources::Walk, Sources::Input, Sources::Both] {
        let (one, one_whole) = noise_added(&p, sources, 1);
        let (many, many_whole) = noise_added(&p, sources, 100);
        if many.norm() == 0.0 {
            continue;
        }
        let norm = (one - many).norm() / many.norm();
        let corr = (correlations(&one) - correlations(&many)).abs().max();
        let whole = (correlations(&one_whole) - correlations(&many_whole)).abs().max();
        eprintln!(
            "{model}, {sources:?}: noise {norm:.2e} (Frobenius), correlations {corr:.2e}, whole P correlations {whole:.2e}"
        );
        assert!(norm < 0.01, "{model}, {sources:?}: the noise differs by {norm:e}\n{one}\n{many}");
        assert!(corr < 0.01, "{model}, {sources:?}: a correlation of the noise differs by {corr}\n{one}\n{many}");
        assert!(!whole_p || whole < 0.01, "{model}, {sources:?}: a correlation of P differs by {whole}");
        worst_norm = worst_norm.max(norm);
        worst_corr = worst_corr.max(corr);
        worst_whole = worst_whole.max(whole);
    }
    (worst_norm, worst_corr, worst_whole)
}

fn unicycle_sources(sources: Sources, steps: usize) -> SMatrix<f64, 4, 4> {
    let walk = BiasEkfAugmented { b: if sources.walk() { 1e-3 } else { 0.0 }, ..Default::default() };
    let input =
        if sources.input() { UnicycleInput { v: 0.05, omega: 2e-3 } } else { UnicycleInput { v: 0.0, omega: 0.0 } };
    let mut ekf = BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.3, b: 0.01 },
        std: BiasEkfAugmented { x: 1e-3, y: 1e-3, phi: 1e-3, b: 1e-3 },
        process_noise: ProcessNoise::Density(walk),
        input_noise: InputNoise::Density(input),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.05, bearing: 0.01 } },
    })
    .expect("valid init");
    for _ in 0..steps {
        ekf.predict(&UnicycleInput { v: 1.0, omega: 0.01 }, 1.0 / steps as f64).expect("finite");
    }
    *ekf.covariance()
}

/// The lecture's unicycle declared in continuous time (`model_language`'s): the same Euler step
/// as `models::unicycle`'s discrete `process(dt)`, but the filter now knows the system it steps.
use crate::model_language::{
    BiasEkf as ContinuousBiasEkf, BiasEkfAugmented as ContinuousBiasEkfAugmented, BiasEkfInit as ContinuousBiasEkfInit,
    Compass, ContinuousUnicycleInput, ContinuousUnicycleNoise, ContinuousUnicycleParams, Gps,
};

fn continuous_unicycle_sources(sources: Sources, steps: usize) -> SMatrix<f64, 4, 4> {
    let walk = ContinuousBiasEkfAugmented { b: if sources.walk() { 1e-3 } else { 0.0 }, ..Default::default() };
    let input = if sources.input() {
        ContinuousUnicycleInput { v: 0.05, omega: 2e-3 }
    } else {
        ContinuousUnicycleInput { v: 0.0, omega: 0.0 }
    };
    let mut ekf = ContinuousBiasEkf::new(ContinuousBiasEkfInit {
        mean: ContinuousBiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.3, b: 0.01 },
        std: ContinuousBiasEkfAugmented { x: 1e-3, y: 1e-3, phi: 1e-3, b: 1e-3 },
        process_noise: ProcessNoise::Density(walk),
        input_noise: InputNoise::Density(input),
        params: ContinuousUnicycleParams::default(),
        measurement_noise: ContinuousUnicycleNoise {
            gps: Gps { east: 1.0, north: 1.0 },
            compass: Compass { heading: 0.1 },
        },
    })
    .expect("valid init");
    for _ in 0..steps {
        ekf.predict(&ContinuousUnicycleInput { v: 1.0, omega: 0.01 }, 1.0 / steps as f64).expect("finite");
    }
    *ekf.covariance()
}

fn pendulum_sources(sources: Sources, steps: usize) -> SMatrix<f64, 3, 3> {
    let walk = if sources.walk() {
        FrictionEkfAugmented { theta: 0.0, omega: 0.05, k1: 1e-3 }
    } else {
        FrictionEkfAugmented::default()
    };
    let mut ekf = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: 2.5, omega: 0.1, k1: 0.01 },
        std: FrictionEkfAugmented { theta: 1e-3, omega: 1e-3, k1: 1e-3 },
        process_noise: ProcessNoise::Density(walk),
        input_noise: InputNoise::default(),
        params: PendulumParams { i1: 4.9, ..Default::default() },
        measurement_noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
    })
    .expect("valid init");
    for _ in 0..steps {
        ekf.predict(&PendulumInput {}, 1.0 / steps as f64).expect("finite");
    }
    *ekf.covariance()
}

fn attitude_sources(sources: Sources, steps: usize) -> SMatrix<f64, 6, 6> {
    use crate::attitude_common::{BIAS_WALK, GYRO_DENSITY};
    use models::attitude::*;
    let walk = if sources.walk() { BIAS_WALK } else { 0.0 };
    let gyro = if sources.input() { GYRO_DENSITY } else { 0.0 };
    let mut ekf = GyroBiasEkf::new(GyroBiasEkfInit {
        mean: GyroBiasEkfAugmented {
            q_w: 0.9,
            q_x: 0.1,
            q_y: -0.3,
            q_z: (1.0f64 - 0.81 - 0.01 - 0.09).sqrt(),
            b_x: 0.01,
            b_y: -0.02,
            b_z: 0.005,
        },
        std: GyroBiasEkfTangent { q_x: 1e-3, q_y: 1e-3, q_z: 1e-3, b_x: 1e-4, b_y: 1e-4, b_z: 1e-4 },
        process_noise: ProcessNoise::Density(GyroBiasEkfTangent {
            b_x: walk,
            b_y: walk,
            b_z: walk,
            ..Default::default()
        }),
        input_noise: InputNoise::Density(AttitudeInput { w_x: gyro, w_y: gyro, w_z: gyro }),
        params: AttitudeParams::default(),
        measurement_noise: AttitudeNoise {
            gravity: Gravity { f_x: 0.05, f_y: 0.05, f_z: 0.05 },
            heading: Heading { azimuth: 0.02 },
        },
    })
    .expect("valid init");
    for _ in 0..steps {
        ekf.predict(&AttitudeInput { w_x: 0.3, w_y: -0.2, w_z: 0.25 }, 1.0 / steps as f64).expect("finite");
    }
    *ekf.covariance()
}

#[test]
fn one_long_step_adds_the_noise_of_many_short_ones_entry_by_entry() {
    // The unicycle's own Euler step depends on the slicing: one step's J = I + A leaves out the
    // A^2 / 2 that 100 steps build up (the bias's reach into the position), so the whole P's
    // correlations differ whatever the noise; what the noise adds does not.
    let figures = [
        ("unicycle, dynamics(euler)", step_invariance("unicycle", false, continuous_unicycle_sources)),
        ("pendulum", step_invariance("pendulum", true, pendulum_sources)),
        ("attitude", step_invariance("attitude", true, attitude_sources)),
    ];
    eprintln!("{figures:?}");
}

/// A discrete `process(dt)` does not say how it moves within the step, so its noise is the
/// first-order reading (`StepKind::Map`): the lecture's unicycle, whose bias walk reaches the
/// position through the heading, keeps the earlier form's slicing dependence of that walk (its
/// covariance off by more than 10 % between one step and 100); declared in continuous time it
/// has none (above).
#[test]
fn a_discrete_map_keeps_the_first_order_noise() {
    let (one, _) = noise_added(unicycle_sources, Sources::Walk, 1);
    let (many, _) = noise_added(unicycle_sources, Sources::Walk, 100);
    let norm = (one - many).norm() / many.norm();
    eprintln!("discrete unicycle, walk: {norm:.3}");
    assert!(norm > 0.1, "{norm}");
    // The same step, declared with its dynamics: the same mean, and P alike but for the noise.
    let (discrete, continuous) =
        (unicycle_sources(Sources::Neither, 1), continuous_unicycle_sources(Sources::Neither, 1));
    assert!((discrete - continuous).norm() < 1e-15, "{discrete}\n{continuous}");
}

/// The friction's walk over one step of the real pendulum model, against Van Loan's construction
/// on the model's own continuous Jacobian A = dg/d[theta, omega, k1] (`models::reference`): at
/// rest in its two equilibria, where A holds over the step and RK4's J is exp(A dt) to its
/// order, so the two integrals of Phi Q Phi' agree to 1e-7 of the noise, cross terms included.
#[test]
fn the_pendulums_walk_over_a_step_is_van_loans() {
    use estimator_core::nalgebra::{DMatrix, Matrix3, Vector2};
    let params = PendulumParams::default();
    let drift = 1e-3;
    for theta in [0.0, std::f64::consts::PI] {
        for dt in [0.01, 0.05, 0.2] {
            let filter = |q: f64| {
                let mut ekf = FrictionEkf::new(FrictionEkfInit {
                    mean: FrictionEkfAugmented { theta, omega: 0.0, k1: 1e-4 },
                    std: FrictionEkfAugmented { theta: 1e-3, omega: 1e-3, k1: 1e-4 },
                    process_noise: ProcessNoise::Density(FrictionEkfAugmented { k1: q, ..Default::default() }),
                    input_noise: InputNoise::default(),
                    params,
                    measurement_noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
                })
                .expect("valid init");
                ekf.predict(&PendulumInput {}, dt).expect("finite");
                *ekf.covariance()
            };
            let got = filter(drift) - filter(0.0);
            let (_, g) = models::reference::pendulum_dynamics(Vector2::new(theta, 0.0), 1e-4, &params);
            let mut a = Matrix3::zeros();
            a.fixed_view_mut::<2, 3>(0, 0).copy_from(&g);
            let mut big = DMatrix::<f64>::zeros(6, 6);
            big.view_mut((0, 0), (3, 3)).copy_from(&(-a * dt));
            big[(2, 5)] = drift * drift * dt;
            big.view_mut((3, 3), (3, 3)).copy_from(&(a.transpose() * dt));
            let f = big.exp();
            let f22 = Matrix3::from_fn(|i, j| f[(3 + i, 3 + j)]);
            let f12 = Matrix3::from_fn(|i, j| f[(i, 3 + j)]);
            let want = f22.transpose() * f12;
            let want = (want + want.transpose()) * 0.5;
            let err = (got - want).abs().max() / want.abs().max();
            assert!(err < 1e-7, "theta {theta}, dt {dt}: {err:e}\n{got}\n{want}");
        }
    }
}

/// A step as long as the model's time constants (the UW pendulum, period about 1 s, in one 5 s
/// predict) is too long for the exact series: its noise is the first-order form, computed here by
/// hand from the step's own J, and the filter counts the step (`coarse_noise_steps`); ordinary
/// steps are summed and not counted.
#[test]
fn a_step_too_long_for_the_exact_noise_is_first_order_and_counted() {
    let walk = FrictionEkfAugmented { theta: 0.0, omega: 0.05, k1: 1e-3 };
    let mut ekf = FrictionEkf::new(FrictionEkfInit {
        mean: FrictionEkfAugmented { theta: 2.5, omega: 0.1, k1: 1e-4 },
        std: FrictionEkfAugmented { theta: 1e-3, omega: 1e-3, k1: 1e-4 },
        process_noise: ProcessNoise::Density(walk),
        input_noise: InputNoise::default(),
        params: PendulumParams::default(),
        measurement_noise: PendulumNoise { encoder: Encoder { angle: 1e-3 } },
    })
    .expect("valid init");
    for _ in 0..100 {
        ekf.predict(&PendulumInput {}, 0.01).expect("finite");
    }
    assert_eq!(ekf.coarse_noise_steps(), 0);
    let (dt, p0) = (5.0, *ekf.covariance());
    let j = ekf.process_jacobians(&PendulumInput {}, dt).state;
    let mut want = j * p0 * j.transpose();
    for (k, s) in [(1, walk.omega), (2, walk.k1)] {
        // q dt [e e' + (m e' + e m') / 2 + m m' / 3], m the column k of J - I.
        let mut m = j.column(k).into_owned();
        m[k] -= 1.0;
        let mut e = SMatrix::<f64, 3, 1>::zeros();
        e[k] = 1.0;
        want += (e * e.transpose() + (m * e.transpose() + e * m.transpose()) / 2.0 + m * m.transpose() / 3.0)
            * (s * s * dt);
    }
    ekf.predict(&PendulumInput {}, dt).expect("finite");
    assert_eq!(ekf.coarse_noise_steps(), 1);
    let got = ekf.covariance();
    assert!((got - want).norm() < 1e-12 * want.norm(), "{got}\n{want}");
}

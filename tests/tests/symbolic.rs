//! The symbolic Jacobians that `model!` generates against dual numbers (num-dual, run time) and
//! finite differences: at random points on every model of the workspace's crates that the tests
//! can reach, and as whole filters over 3000 steps.

use estimator_core::KalmanFilter;
use estimator_core::autodiff::{observation_discrepancy, process_discrepancy};
use estimator_core::nalgebra::SVector;
use estimator_core::{InputNoise, Jacobians, Model, Observation, ProcessNoise};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// A model for every form the macro differentiates: discrete, Euler, RK4 per stage and unrolled,
/// inputs, parameters read only by some derivatives, every function of the language, constants.
#[allow(dead_code)]
mod forms {
    pub const K: f64 = 0.7;
    pub const E: f64 = 1.7;
    pub const BASE: f64 = 3.0;

    estimator_core::model! {
        /// Discrete, with every function and a named constant.
        pub model Discrete {
            states { #[angle] a, b, c }
            inputs { u }
            params { p = 0.5, q = 1.5, unused = 2.0 }
            process(dt) {
                let r = (a * a + b * b + 1.0).sqrt();
                a = a + dt * (u * a.cos() - p * b.sin() + c.tan() * 0.1);
                b = b + dt * (r.ln() + q.exp() * b.abs() + c.powf(2.5) + a.mul_add(q, p) + K * u);
                c = c + dt * (a.atan2(b + 3.0) + r.powd(p) - r.log(10.0) + r.powf(E) * r.log(BASE) + r.log(std::f64::consts::E) + (-a).sin().powi(3) + b.cosh().recip());
            }
            observation Everything(w) {
                let t = a.tanh() + b.sinh() + (0.3 * c).asin() + (0.2 * b).acos() + a.atan();
                first = t + c.cbrt() * b.exp2() + (a - b).asinh() + (0.1 * a).atanh() + (c + 2.0).acosh();
                second = (c.exp_m1() + (b * b + 1.0).log2() + (c + 1.0).log10() + c.ln_1p()) * w + a.signum() * q;
                third = p.powi(2).recip() * a.powi(4) - b.powi(0) + std::f64::consts::PI * c;
            }
            filter All estimates { p, q }
        }
    }

    /// A damped, driven oscillator with a parameter in one equation only.
    macro_rules! oscillator {
        ($module:ident, $how:ident, $integrator:ident) => {
            #[allow(dead_code)]
            pub mod $module {
                estimator_core::model! {
                    #[jacobians($how)]
                    pub model Oscillator {
                        states { #[angle] theta, omega, still }
                        inputs { torque }
                        params { k = 0.3, g = 9.81, l = 1.0 }
                        dynamics($integrator) {
                            let stiffness = g / l;
                            theta = omega;
                            omega = -stiffness * theta.sin() - k * omega + torque * theta.cos();
                            still = 0.0;
                        }
                        observation Tip(arm) {
                            east = arm * l * theta.sin();
                            north = -arm * l * theta.cos() + still;
                        }
                        filter Friction estimates { k }
                        filter Everything estimates { k, g, l }
                    }
                }
            }
        };
    }
    oscillator!(rk4_stages, symbolic, rk4);
    oscillator!(rk4_unrolled, unrolled, rk4);
    oscillator!(rk4_dual, autodiff, rk4);
    oscillator!(euler_stages, symbolic, euler);
}

fn uniform<const K: usize>(rng: &mut StdRng, lo: f64, hi: f64) -> SVector<f64, K> {
    SVector::from_fn(|_, _| rng.random_range(lo..hi))
}

/// Generated against dual numbers at `points` random points; points where the model is not
/// defined are skipped, but at least half must be defined.
fn check_model<M, O, const NX: usize, const NU: usize, const NP: usize, const NZ: usize, const ND: usize>(
    seed: u64,
    range: (f64, f64),
) where
    M: Model<NX, NU, NP>,
    O: Observation<NX, NP, NZ, ND>,
{
    let mut rng = StdRng::seed_from_u64(seed);
    let (mut defined, points) = (0, 400);
    for _ in 0..points {
        let x = uniform::<NX>(&mut rng, range.0, range.1);
        let u = uniform::<NU>(&mut rng, -1.0, 1.0);
        let p = uniform::<NP>(&mut rng, 0.2, 1.5);
        let d = uniform::<ND>(&mut rng, 0.5, 2.0);
        let dt = rng.random_range(0.001..0.2);
        let (fp, fo) = (
            process_discrepancy::<M, NX, NU, NP>(&x, &u, &p, dt),
            observation_discrepancy::<O, NX, NP, NZ, ND>(&x, &p, &d),
        );
        if fp.is_nan() || fo.is_nan() {
            continue;
        }
        defined += 1;
        assert!(fp < 1e-13, "{}: process differs by {fp:e} at x = {x}, u = {u}, p = {p}", M::NAME);
        assert!(fo < 1e-13, "{}: {} differs by {fo:e} at x = {x}, p = {p}", M::NAME, O::NAME);
        check_generic::<M, O, NX, NU, NP, NZ, ND>(&mut rng, &x, &u, &p, &d, dt);
    }
    assert!(defined * 2 >= points, "{}: only {defined} of {points} points defined", M::NAME);
}

/// The generated code generic over the scalar (what a batch fit runs, in dual numbers of its
/// unknowns) at x + e dx, p + e dp: its real parts are the `f64` code's, and its derivatives, the
/// second derivatives of the model, equal central differences of the `f64` code along (dx, dp).
/// The kernel takes it for dual numbers (`KernelScalar::generated_process`).
fn check_generic<M, O, const NX: usize, const NU: usize, const NP: usize, const NZ: usize, const ND: usize>(
    rng: &mut StdRng,
    x: &SVector<f64, NX>,
    u: &SVector<f64, NU>,
    p: &SVector<f64, NP>,
    d: &SVector<f64, ND>,
    dt: f64,
) where
    M: Model<NX, NU, NP>,
    O: Observation<NX, NP, NZ, ND>,
{
    use estimator_core::KernelScalar;
    use num_dual::{Derivative, DualSVec64};
    let (dx, dp) = (uniform::<NX>(rng, -1.0, 1.0), uniform::<NP>(rng, -1.0, 1.0));
    let seeded = |v: f64, e: f64| DualSVec64::<1>::new(v, Derivative::some(SVector::from([e])));
    let xd = x.zip_map(&dx, seeded);
    let pd = p.zip_map(&dp, seeded);
    let all = [true; NP];
    let generic = <DualSVec64<1> as KernelScalar>::generated_process::<M, NX, NU, NP>(&xd, u, &pd, dt, true, &all)
        .unwrap_or_else(|| panic!("{}: no generic process code", M::NAME));
    let observed = <DualSVec64<1> as KernelScalar>::generated_observation::<O, NX, NP, NZ, ND>(&xd, &pd, d, &all)
        .unwrap_or_else(|| panic!("{}: no generic code for {}", M::NAME, O::NAME));
    let h = 1e-6;
    let at = |s: f64| (x + dx * s, p + dp * s);
    let ((xu, pu), (xl, pl)) = (at(h), at(-h));
    let (fu, fl, f0) = (
        M::linearise_process(&xu, u, &pu, dt, true, &all),
        M::linearise_process(&xl, u, &pl, dt, true, &all),
        M::linearise_process(x, u, p, dt, true, &all),
    );
    let (ou, ol, o0) = (O::linearise(&xu, &pu, d, &all), O::linearise(&xl, &pl, d, &all), O::linearise(x, p, d, &all));
    // Each generic entry against the f64 code's value and its central difference.
    let check = |what: &str, g: &[DualSVec64<1>], zero: &[f64], up: &[f64], down: &[f64]| {
        for (i, g) in g.iter().enumerate() {
            let (re, de) = (g.re, g.eps.0.as_ref().map_or(0.0, |e| e[0]));
            let fd = (up[i] - down[i]) / (2.0 * h);
            let scale = zero[i].abs().max(1.0);
            assert!((re - zero[i]).abs() <= 1e-14 * scale, "{}: {what}[{i}] real part {re} vs {}", M::NAME, zero[i]);
            let fd_scale = fd.abs().max(up[i].abs()).max(1.0);
            assert!((de - fd).abs() <= 1e-5 * fd_scale, "{}: {what}[{i}] derivative {de} vs {fd}", M::NAME);
        }
    };
    check("f", generic.value.as_slice(), f0.value.as_slice(), fu.value.as_slice(), fl.value.as_slice());
    check("J", generic.state.as_slice(), f0.state.as_slice(), fu.state.as_slice(), fl.state.as_slice());
    check("Ju", generic.input.as_slice(), f0.input.as_slice(), fu.input.as_slice(), fl.input.as_slice());
    check("Jp", generic.params.as_slice(), f0.params.as_slice(), fu.params.as_slice(), fl.params.as_slice());
    check("h", observed.value.as_slice(), o0.value.as_slice(), ou.value.as_slice(), ol.value.as_slice());
    check("H", observed.state.as_slice(), o0.state.as_slice(), ou.state.as_slice(), ol.state.as_slice());
    check("Hp", observed.params.as_slice(), o0.params.as_slice(), ou.params.as_slice(), ol.params.as_slice());
}

estimator_core::model! {
    /// Defined only for x > 0: where it is not, both discrepancies are NaN, not a number that
    /// passes a threshold.
    pub model Root {
        states { x }
        dynamics(euler) { x = x.sqrt(); }
        observation Log() { y = x.ln(); }
    }
}

#[test]
fn a_discrepancy_where_the_model_is_not_defined_is_nan() {
    let (u, p, d) = (SVector::<f64, 0>::zeros(), SVector::<f64, 0>::zeros(), SVector::<f64, 0>::zeros());
    let bad = SVector::<f64, 1>::new(-1.0);
    assert!(process_discrepancy::<Root, 1, 0, 0>(&bad, &u, &p, 0.1).is_nan());
    assert!(observation_discrepancy::<Log, 1, 0, 1, 0>(&bad, &p, &d).is_nan());
    let good = SVector::<f64, 1>::new(2.0);
    assert!(process_discrepancy::<Root, 1, 0, 0>(&good, &u, &p, 0.1) < 1e-15);
    assert!(observation_discrepancy::<Log, 1, 0, 1, 0>(&good, &p, &d) < 1e-15);
}

#[test]
fn symbolic_jacobians_equal_dual_numbers_on_every_model() {
    use forms::*;
    check_model::<Discrete, Everything, 3, 1, 3, 3, 1>(1, (0.1, 0.8));
    check_model::<rk4_stages::Oscillator, rk4_stages::Tip, 3, 1, 3, 2, 1>(2, (-3.0, 3.0));
    check_model::<rk4_unrolled::Oscillator, rk4_unrolled::Tip, 3, 1, 3, 2, 1>(3, (-3.0, 3.0));
    check_model::<euler_stages::Oscillator, euler_stages::Tip, 3, 1, 3, 2, 1>(4, (-3.0, 3.0));
    // `#[jacobians(autodiff)]` has no generated code: the kernel nests dual numbers for it.
    let (x, u, p) = (SVector::<f64, 3>::zeros(), SVector::<f64, 1>::zeros(), SVector::<f64, 3>::zeros());
    let (xd, pd) = (x.map(num_dual::DualSVec64::<1>::from), p.map(num_dual::DualSVec64::<1>::from));
    assert!(
        <rk4_dual::Oscillator as Model<3, 1, 3>>::linearise_process_in(&xd, &u, &pd, 0.1, true, &[true; 3]).is_none()
    );
    check_model::<models::unicycle::Unicycle, models::unicycle::RangeBearing, 3, 2, 2, 2, 2>(5, (-5.0, 5.0));
    check_model::<models::commanded::CommandedUnicycle, models::commanded::RangeBearing, 3, 2, 2, 2, 2>(6, (-5.0, 5.0));
    check_model::<models::pendulum::Pendulum, models::pendulum::Encoder, 2, 0, 5, 1, 0>(7, (-3.0, 3.0));
    check_model::<models::motor::DcMotor, models::motor::Tachometer, 2, 1, 5, 1, 0>(9, (0.01, 2.0));
    check_model::<models::attitude::Attitude, models::attitude::Heading, 4, 3, 4, 1, 3>(14, (-1.0, 1.0));
    check_model::<models::attitude::Attitude, models::attitude::Gravity, 4, 3, 4, 3, 0>(15, (-1.0, 1.0));
    // The models declared outside the models crate, as users would: the examples' and a user crate's.
    use examples::cases::{lidar_misalignment as lidar, pendulum_friction as friction, unknown_speed as speed};
    check_model::<lidar::MisalignedLidar, lidar::RangeBearing, 3, 2, 2, 2, 2>(10, (-5.0, 5.0));
    check_model::<friction::Pendulum, friction::Encoder, 2, 0, 2, 1, 0>(11, (-3.0, 3.0));
    check_model::<speed::NoSpeedSensor, speed::RangeBearing, 3, 1, 1, 2, 2>(12, (-5.0, 5.0));
    check_model::<pendulum_user::Pendulum, pendulum_user::Encoder, 2, 0, 3, 1, 0>(13, (-3.0, 3.0));
}

/// The oscillator's three declarations are one model: the same step and Jacobians, whether the
/// stages are composed at run time, unrolled at compile time, or taken with dual numbers.
#[test]
fn per_stage_unrolled_and_dual_rk4_agree() {
    use forms::*;
    let mut rng = StdRng::seed_from_u64(8);
    for _ in 0..300 {
        let x = uniform::<3>(&mut rng, -3.0, 3.0);
        let u = uniform::<1>(&mut rng, -1.0, 1.0);
        let p = uniform::<3>(&mut rng, 0.2, 1.5);
        let dt = rng.random_range(0.001..0.2);
        let all = [true; 3];
        let stages = <rk4_stages::Oscillator as Model<3, 1, 3>>::linearise_process(&x, &u, &p, dt, true, &all);
        let unrolled = <rk4_unrolled::Oscillator as Model<3, 1, 3>>::linearise_process(&x, &u, &p, dt, true, &all);
        let dual = <rk4_dual::Oscillator as Model<3, 1, 3>>::linearise_process(&x, &u, &p, dt, true, &all);
        // The value is the generic RK4's at f64, bit for bit, for both symbolic forms (num-dual's
        // real parts may round differently in the last bit).
        let generic = <rk4_stages::Oscillator as Model<3, 1, 3>>::process(&x, &u, &p, dt);
        assert_eq!(stages.value, generic);
        assert_eq!(unrolled.value, generic);
        assert!((dual.value - generic).norm() < 1e-15 * generic.abs().max().max(1.0));
        for other in [&unrolled, &dual] {
            assert!((stages.state - other.state).norm() < 1e-13);
            assert!((stages.input - other.input).norm() < 1e-13);
            assert!((stages.params - other.params).norm() < 1e-13);
        }
        // Only the marked parameters' columns are computed.
        let some =
            <rk4_stages::Oscillator as Model<3, 1, 3>>::linearise_process(&x, &u, &p, dt, false, &[true, false, false]);
        assert_eq!(some.params.column(0), stages.params.column(0));
        assert!(some.params.column(1).iter().chain(some.params.column(2).iter()).all(|&v| v == 0.0));
        assert!(some.input.iter().all(|&v| v == 0.0));
        assert!(stages.params.column(1).iter().any(|&v| v != 0.0), "g matters");
        // The dual-number fallback skips the same blocks.
        let dual =
            <rk4_dual::Oscillator as Model<3, 1, 3>>::linearise_process(&x, &u, &p, dt, false, &[true, false, false]);
        assert!((dual.params.column(0) - stages.params.column(0)).norm() < 1e-13);
        assert!(dual.params.column(1).iter().chain(dual.params.column(2).iter()).all(|&v| v == 0.0));
        assert!(dual.input.iter().all(|&v| v == 0.0));
        let none = <rk4_dual::Oscillator as Model<3, 1, 3>>::linearise_process(&x, &u, &p, dt, true, &[false; 3]);
        assert!(none.params.iter().all(|&v| v == 0.0));
        assert!((none.input - stages.input).norm() < 1e-13 && (none.state - stages.state).norm() < 1e-13);
    }
    // `still` has dstill/dt = 0: a still state, like an estimated parameter.
    assert_eq!(<rk4_stages::Oscillator as Model<3, 1, 3>>::STILL, [false, false, true]);
    assert_eq!(<rk4_unrolled::Oscillator as Model<3, 1, 3>>::STILL, [false, false, true]);
    assert_eq!(<models::unicycle::Unicycle as Model<3, 2, 2>>::STILL, [false; 3]);
}

/// The generated and the dual-number filter over 3000 steps of a simulated run: mean and P agree
/// to 1e-12 (relative), with the structure-aware covariance algebra on both.
#[test]
fn symbolic_filters_equal_dual_number_filters_over_3000_steps() {
    use models::unicycle::*;
    let init = BiasOffsetEkfInit {
        mean: BiasOffsetEkfAugmented { x: 0.1, y: -0.1, phi: 3.0, b: 0.0, d: 0.2 },
        std: BiasOffsetEkfAugmented { x: 0.3, y: 0.3, phi: 0.1, b: 0.02, d: 0.1 },
        process_noise: ProcessNoise::Density(BiasOffsetEkfAugmented { b: 1e-3, ..Default::default() }),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.05, omega: 0.02 }),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.02 } },
    };
    let mut symbolic = BiasOffsetEkf::new(init).expect("valid");
    let mut dual = BiasOffsetEkf::new(init).expect("valid").with_jacobians(Jacobians::Autodiff);
    assert_eq!(dual.jacobians(), Jacobians::Autodiff);
    let mut rng = StdRng::seed_from_u64(9);
    let landmarks = [(5.0, 5.0), (-4.0, 6.0), (0.0, -7.0)];
    for k in 0..3000 {
        let u = UnicycleInput { v: 1.0 + 0.3 * (k as f64 * 0.01).sin(), omega: 0.2 * (k as f64 * 0.003).cos() };
        symbolic.predict(&u, 0.02).expect("finite");
        dual.predict(&u, 0.02).expect("finite");
        if k % 5 == 0 {
            let (xa, ya) = landmarks[k / 5 % 3];
            let z = RangeBearing { range: rng.random_range(5.0..9.0), bearing: rng.random_range(-3.0..3.0) };
            let data = RangeBearingData { xa, ya };
            let (a, b) = (
                symbolic.update_gated(&z, &data, estimator_core::Gate::nis(1e9)),
                dual.update_gated(&z, &data, estimator_core::Gate::nis(1e9)),
            );
            assert_eq!(a.is_ok(), b.is_ok());
        }
        let scale = symbolic.covariance().abs().max();
        assert!((symbolic.mean() - dual.mean()).norm() < 1e-12 * symbolic.mean().abs().max().max(1.0), "step {k}");
        assert!((symbolic.covariance() - dual.covariance()).norm() < 1e-12 * scale, "step {k}");
    }

    use models::pendulum::*;
    // The benchmark's pendulum filter, its Jacobians generated and from dual numbers.
    let (mut symbolic, _) = models::reference::pendulum_step::filters();
    let mut dual = symbolic.clone().with_jacobians(Jacobians::Autodiff);
    // The same model with its RK4 step unrolled into one expression, at the same start.
    use models::pendulum::unrolled as u;
    let mut unrolled = u::FrictionEkf::new(u::FrictionEkfInit {
        mean: u::FrictionEkfAugmented { theta: 2.5, omega: 0.0, k1: 1e-4 },
        std: u::FrictionEkfAugmented { theta: 0.01, omega: 0.1, k1: 1e-4 },
        process_noise: ProcessNoise::Density(u::FrictionEkfAugmented { k1: 1e-5, ..Default::default() }),
        input_noise: InputNoise::Density(u::PendulumInput {}),
        params: u::PendulumParams::default(),
        measurement_noise: u::PendulumNoise { encoder: u::Encoder { angle: 1e-3 } },
    })
    .expect("valid");
    for k in 0..3000 {
        symbolic.predict(&PendulumInput {}, 0.002).expect("finite");
        dual.predict(&PendulumInput {}, 0.002).expect("finite");
        unrolled.predict(&u::PendulumInput {}, 0.002).expect("finite");
        let angle = 2.5 * (k as f64 * 0.01).cos();
        symbolic.update(&Encoder { angle }, &EncoderData {}).expect("finite");
        dual.update(&Encoder { angle }, &EncoderData {}).expect("finite");
        unrolled.update(&u::Encoder { angle }, &u::EncoderData {}).expect("finite");
        let scale = symbolic.covariance().abs().max();
        for (mean, covariance) in [(dual.mean(), dual.covariance()), (unrolled.mean(), unrolled.covariance())] {
            assert!((symbolic.mean() - mean).norm() < 1e-12 * symbolic.mean().abs().max().max(1.0), "step {k}");
            assert!((symbolic.covariance() - covariance).norm() < 1e-12 * scale, "step {k}");
        }
    }

    // The stiff motor, driven by a square-wave voltage, estimating its torque constant with
    // input noise: every block of the per-stage RK4.
    use models::motor::*;
    let init = TorqueConstantEkfInit {
        mean: TorqueConstantEkfAugmented { w: 0.0, i: 0.0, kt: 0.04 },
        std: TorqueConstantEkfAugmented { w: 0.1, i: 0.1, kt: 0.01 },
        process_noise: ProcessNoise::Density(TorqueConstantEkfAugmented { kt: 1e-4, ..Default::default() }),
        input_noise: InputNoise::Density(DcMotorInput { v: 0.01 }),
        params: DcMotorParams::default(),
        measurement_noise: DcMotorNoise { tachometer: Tachometer { speed: 0.5 } },
    };
    let mut symbolic = TorqueConstantEkf::new(init).expect("valid");
    let mut dual = TorqueConstantEkf::new(init).expect("valid").with_jacobians(Jacobians::Autodiff);
    for k in 0..3000 {
        let u = DcMotorInput { v: if k / 500 % 2 == 0 { 6.0 } else { -3.0 } };
        symbolic.predict(&u, 0.001).expect("finite");
        dual.predict(&u, 0.001).expect("finite");
        if k % 4 == 0 {
            let z = Tachometer { speed: symbolic.mean()[0] + rng.random_range(-0.5..0.5) };
            symbolic.update(&z, &TachometerData {}).expect("finite");
            dual.update(&z, &TachometerData {}).expect("finite");
        }
        let scale = symbolic.covariance().abs().max();
        assert!((symbolic.mean() - dual.mean()).norm() < 1e-12 * symbolic.mean().abs().max().max(1.0), "step {k}");
        assert!((symbolic.covariance() - dual.covariance()).norm() < 1e-12 * scale, "step {k}");
    }
}

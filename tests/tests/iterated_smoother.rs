//! The iterated extended smoother against independent derivations: on a nonlinear model its
//! trajectory is a stationary point of the MAP cost written out by hand (where the extended
//! smoother's is not), and over seeds its sigma of a battery's initial charge covers the truth
//! where the extended smoother's, linearised at a capacity 13 % off, does not.

use estimator_core::offline::OfflineError;
use estimator_core::offline::record::Recorder;
use estimator_core::offline::smoother::{Iterations, smooth, smooth_iterated};
use estimator_core::{EstimatorError, Gate, InputNoise, ProcessNoise};
use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, StandardNormal};

estimator_core::model! {
    /// A cell's state of charge s, drawn by a current i, with an unknown capacity [Ah]; its
    /// terminal voltage is a curved open-circuit voltage less an ohmic drop.
    pub model Cell {
        states { s }
        inputs { i }
        params { #[positive] capacity = 2.0 }
        dynamics(euler) {
            s = -i / (3600.0 * capacity);
        }
        observation Terminal(current) { v = 3.0 + 0.2 * s + 0.8 * s * s * s - 0.05 * current; }
        filter Charge estimates { capacity }
    }
}

const DT: f64 = 1.0;
const S0_STD: f64 = 0.1;
/// Ten minutes: long enough to pin the capacity to a few per cent, short enough that the
/// prior's 13 % error shapes the early Jacobians.
const STEPS: usize = 600;

/// One simulated discharge: the current at every 1 s step and a voltage every 10 s.
struct Discharge {
    current: Vec<f64>,
    voltage: Vec<Option<f64>>,
}

fn discharge(s0: f64, capacity: f64, seed: u64) -> Discharge {
    let mut rng = StdRng::seed_from_u64(seed);
    let mut s = s0;
    let (mut current, mut voltage) = (Vec::new(), Vec::new());
    for k in 0..STEPS {
        // Pulses between 0.5 and 2 A, so the ohmic drop and the slope are seen apart.
        let i = if (k / 120) % 2 == 0 { 2.0 } else { 0.5 };
        let n: f64 = StandardNormal.sample(&mut rng);
        voltage.push((k % 10 == 0).then_some(3.0 + 0.2 * s + 0.8 * s * s * s - 0.05 * i + 0.01 * n));
        current.push(i);
        s -= i * DT / (3600.0 * capacity);
    }
    Discharge { current, voltage }
}

fn charge_filter(s0: f64, capacity: f64) -> Charge {
    Charge::new(ChargeInit {
        mean: ChargeAugmented { s: s0, capacity },
        std: ChargeAugmented { s: S0_STD, capacity: 0.3 },
        process_noise: ProcessNoise::Density(ChargeAugmented { s: 1e-5, capacity: 0.0 }),
        input_noise: InputNoise::Density(CellInput { i: 0.0 }),
        params: CellParams::default(),
        measurement_noise: CellNoise { terminal: Terminal { v: 0.01 } },
    })
    .expect("valid")
}

/// Over 50 seeds, a prior capacity 13 % high and an initial charge drawn from its prior: how
/// often each smoother's initial charge is within 2 sigma of the truth. Both end at the same
/// capacity; the extended smoother carries the early Jacobians of the wrong one back to t = 0.
#[test]
fn the_iterated_smoother_covers_a_battery_s_initial_charge() {
    let (mut extended, mut iterated, mut capacity) = (0, 0, 0);
    let mut passes = Vec::new();
    for seed in 0..50 {
        let mut rng = StdRng::seed_from_u64(1000 + seed);
        let n: f64 = StandardNormal.sample(&mut rng);
        let s0 = 0.9 + S0_STD * n;
        let log = discharge(s0, 2.0, seed);
        let mut recorder = Recorder::new(charge_filter(0.9, 2.26));
        for (i, v) in log.current.iter().zip(&log.voltage) {
            if let Some(v) = v {
                recorder.update(&Terminal { v: *v }, &TerminalData { current: *i }).expect("finite");
            }
            recorder.predict(&CellInput { i: *i }, DT).expect("finite");
        }
        let result = smooth_iterated(&recorder, Iterations::default()).expect("converges");
        passes.push(result.passes);
        let first = &result.points[0];
        let covered = |estimate: f64, sigma: f64| ((estimate - s0) / sigma).abs() < 2.0;
        iterated += usize::from(covered(first.estimate[0], first.sigma[0]));
        capacity += usize::from(((first.estimate[1] - 2.0) / first.sigma[1]).abs() < 2.0);
        let (_, recording) = recorder.finish();
        let plain = &smooth(&recording).expect("definite")[0];
        extended += usize::from(covered(plain.estimate[0], plain.sigma[0]));
    }
    println!(
        "within 2 sigma: initial charge extended {extended} / 50, iterated {iterated} / 50, capacity (iterated) \
         {capacity} / 50; passes {passes:?}"
    );
    // 2 sigma covers 95.4 %: 47.7 of 50, below 44 with probability under 3 %.
    assert!(iterated >= 44, "iterated {iterated} / 50");
    assert!(capacity >= 44, "capacity {capacity} / 50");
    assert!(iterated > extended, "extended {extended}, iterated {iterated}");
}

estimator_core::model! {
    /// A leaky integrator x' = -a x + u whose rate a drifts; a sensor reads x + 0.3 x^2.
    pub model Leak {
        states { x }
        inputs { u }
        params { a = 0.5 }
        dynamics(euler) {
            x = -a * x + u;
        }
        observation Curved() { y = x + 0.3 * x * x; }
        filter LeakEkf estimates { a }
    }
}

/// The leak's whitened MAP residuals at a trajectory `t` = [x_0, a_0, x_1, a_1, ...], written out
/// from the model: the prior's, every Euler step's (per-step noise (r dt)^2) and every reading's.
fn leak_residuals(t: &[f64], u: &[f64], z: &[f64]) -> Vec<f64> {
    let (dt, rx, ra, r) = (LEAK_DT, 0.2, 0.05, 0.05);
    let mut out = vec![(t[0] - 1.0) / 0.5, (t[1] - 1.5) / 1.0];
    for k in 0..u.len() {
        let (x, a) = (t[2 * k], t[2 * k + 1]);
        out.push((t[2 * k + 2] - (x + dt * (-a * x + u[k]))) / (rx * dt));
        out.push((t[2 * k + 3] - a) / (ra * dt));
    }
    for (k, z) in z.iter().enumerate() {
        let x = t[2 * k];
        out.push((z - (x + 0.3 * x * x)) / r);
    }
    out
}

const LEAK_DT: f64 = 0.1;

/// The leak's log: inputs, and a reading at every point; the truth starts at x = 1.2, a = 0.5.
fn leak_log() -> (Vec<f64>, Vec<f64>) {
    let mut rng = StdRng::seed_from_u64(7);
    let (mut x, a) = (1.2, 0.5);
    let (mut u, mut z) = (Vec::new(), Vec::new());
    for k in 0..=LEAK_STEPS {
        let n: f64 = StandardNormal.sample(&mut rng);
        z.push(x + 0.3 * x * x + 0.05 * n);
        if k < LEAK_STEPS {
            u.push((k as f64 * 0.2).sin() + 0.5);
            x += LEAK_DT * (-a * x + u[k]);
        }
    }
    (u, z)
}

const LEAK_STEPS: usize = 150;

/// The leak's filter (a far prior on its rate, 1.5 +- 1 for a truth of 0.5) recorded over the
/// log, gated at 0.999; `outlier`: a reading 100 sigma off added at that point, which the gate
/// rejects.
fn leak_recorder(u: &[f64], z: &[f64], outlier: Option<usize>) -> Recorder<LeakEkf, 1, 1, 1, 2, 2> {
    let mut recorder = Recorder::new(
        LeakEkf::new(LeakEkfInit {
            mean: LeakEkfAugmented { x: 1.0, a: 1.5 },
            std: LeakEkfAugmented { x: 0.5, a: 1.0 },
            process_noise: ProcessNoise::PerStepRate(LeakEkfAugmented { x: 0.2, a: 0.05 }),
            input_noise: InputNoise::Density(LeakInput { u: 0.0 }),
            params: LeakParams::default(),
            measurement_noise: LeakNoise { curved: Curved { y: 0.05 } },
        })
        .expect("valid"),
    );
    let gate = Gate::probability(0.999);
    for k in 0..=LEAK_STEPS {
        if outlier == Some(k) {
            let err = recorder.update_gated(&Curved { y: z[k] + 5.0 }, &CurvedData {}, gate).unwrap_err();
            assert!(matches!(err, EstimatorError::Gated { .. }), "{err:?}");
        }
        recorder.update_gated(&Curved { y: z[k] }, &CurvedData {}, gate).expect("consistent");
        if k < LEAK_STEPS {
            recorder.predict(&LeakInput { u: u[k] }, LEAK_DT).expect("finite");
        }
    }
    recorder
}

/// A measurement the gate refused stays out of every pass: the iterated smoothing of a run with
/// a gated outlier is the run's without it. A pass budget too small for the far prior is an
/// error that says how far the trajectory still moves, not an answer.
#[test]
fn the_iterated_smoother_keeps_gated_measurements_out_and_says_when_it_has_not_converged() {
    let (u, z) = leak_log();
    let clean = smooth_iterated(&leak_recorder(&u, &z, None), Iterations::default()).expect("converges");
    let with_outlier = smooth_iterated(&leak_recorder(&u, &z, Some(40)), Iterations::default()).expect("converges");
    assert_eq!(clean, with_outlier);
    let budget = Iterations { max_passes: 1, ..Iterations::default() };
    match smooth_iterated(&leak_recorder(&u, &z, None), budget) {
        Err(OfflineError::SmootherNotConverged { passes: 1, step }) => assert!(step > 1e-3, "step {step}"),
        other => panic!("{other:?}"),
    }
    assert!(clean.passes > 1 && clean.step <= 1e-6, "{} passes, step {}", clean.passes, clean.step);
}

/// On a nonlinear model with a far prior on its rate (1.5 +- 1 for a truth of 0.5), the iterated
/// smoother's trajectory is the MAP trajectory: the gradient of the cost written out by hand is
/// zero there, and its covariances are the blocks of the inverse Gauss-Newton Hessian of that
/// cost (both by central differences). The extended smoother's trajectory is not stationary.
#[test]
fn the_iterated_smoother_is_the_map_trajectory_with_its_laplace_covariance() {
    let (u, z) = leak_log();
    let recorder = leak_recorder(&u, &z, None);
    let iterated = smooth_iterated(&recorder, Iterations::default()).expect("converges");
    let (_, recording) = recorder.finish();
    let extended = smooth(&recording).expect("definite");
    let flat = |points: Vec<[f64; 2]>| points.concat();
    let t_iterated = flat(iterated.points.iter().map(|p| [p.mean[0], p.mean[1]]).collect());
    let t_extended = flat(extended.iter().map(|p| [p.mean[0], p.mean[1]]).collect());
    let sigma: Vec<f64> = iterated.points.iter().flat_map(|p| [p.sigma[0], p.sigma[1]]).collect();

    // The residuals' Jacobian by central differences, column by column.
    let jacobian = |t: &[f64]| {
        let r0 = leak_residuals(t, &u, &z);
        let mut jac = estimator_core::nalgebra::DMatrix::zeros(r0.len(), t.len());
        for j in 0..t.len() {
            let h = 1e-6 * t[j].abs().max(1.0);
            let (mut up, mut down) = (t.to_vec(), t.to_vec());
            up[j] += h;
            down[j] -= h;
            let (ru, rd) = (leak_residuals(&up, &u, &z), leak_residuals(&down, &u, &z));
            for i in 0..r0.len() {
                jac[(i, j)] = (ru[i] - rd[i]) / (2.0 * h);
            }
        }
        (estimator_core::nalgebra::DVector::from_vec(r0), jac)
    };
    // The cost's gradient, J' r, each entry times that entry's sigma: the cost's change for a
    // one-sigma move, zero at the optimum.
    let gradient = |t: &[f64]| {
        let (r, jac) = jacobian(t);
        (jac.transpose() * r).iter().zip(&sigma).map(|(g, s)| (g * s).abs()).fold(0.0, f64::max)
    };
    let (g_iterated, g_extended) = (gradient(&t_iterated), gradient(&t_extended));
    println!("largest gradient x sigma: iterated {g_iterated:.2e}, extended {g_extended:.2e}");
    assert!(g_iterated < 1e-4, "iterated {g_iterated}");
    assert!(g_extended > 1e-2, "extended {g_extended}");

    // The Laplace covariance: the inverse of J'J at the optimum, its 2 x 2 blocks.
    let (_, jac) = jacobian(&t_iterated);
    let cov = (jac.transpose() * &jac).try_inverse().expect("the posterior is proper");
    for k in [0, LEAK_STEPS / 2, LEAK_STEPS] {
        let p = &iterated.points[k].covariance;
        for (i, j) in [(0, 0), (0, 1), (1, 1)] {
            let reference = cov[(2 * k + i, 2 * k + j)];
            assert!(
                (p[(i, j)] - reference).abs() < 1e-5 * (cov[(2 * k, 2 * k)] * cov[(2 * k + 1, 2 * k + 1)]).sqrt(),
                "P({i},{j}) at point {k}: {} vs {reference}",
                p[(i, j)]
            );
        }
    }
}

estimator_core::model! {
    /// A constant seen through an arctangent, whose slope falls off on both sides: Gauss-Newton's
    /// full step from |x| beyond about 1.39 lands further out on the other side, every time.
    pub model Flat {
        states { x }
        process(dt) { x = x; }
        observation Slope() { reading = x.atan(); }
        filter FlatEkf estimates {}
    }
}

/// A prior `mean` +- `sigma` and one reading atan(x) = 0 +- 0.01: the extended update overshoots
/// to the other side with a small sigma, where the iterated smoother starts.
fn flat_recorder(mean: f64, sigma: f64) -> Recorder<FlatEkf, 1, 0, 0, 1, 1> {
    let ekf = FlatEkf::new(FlatEkfInit {
        mean: FlatEkfAugmented { x: mean },
        std: FlatEkfAugmented { x: sigma },
        process_noise: ProcessNoise::Density(FlatEkfAugmented { x: 0.0 }),
        input_noise: InputNoise::Density(FlatInput {}),
        params: FlatParams {},
        measurement_noise: FlatNoise { slope: Slope { reading: 0.01 } },
    })
    .expect("valid");
    let mut recorder = Recorder::new(ekf);
    recorder.update(&Slope { reading: 0.0 }, &SlopeData {}).expect("finite");
    recorder
}

/// The MAP point of a prior m +- s and the reading atan(x) = 0 +- 0.01: the root of
/// (x - m) / s^2 + atan(x) / (1 + x^2) / 1e-4, to first order in x (the next term is x^3).
fn flat_map(m: f64, s: f64) -> f64 {
    m / (1.0 + s * s * 1e4)
}

/// From 1.5 +- 3 the extended estimate is -1.69 and full Gauss-Newton passes bounce about
/// without converging in 50 (+2.4, -5.3, ...; written out in Python, from starts within 1e-6 of
/// it: none converges); halved where the move grew, they reach the MAP point in a handful. From
/// 2 +- 3 (the extended estimate -3.5) a step left halved for good does not converge in 50 passes;
/// doubled back after each shrinking move, it takes 11 (the same Python).
#[test]
fn the_iterated_smoother_halves_its_step_where_full_passes_diverge() {
    for (m, s, most) in [(1.5, 3.0, 10), (2.0, 3.0, 15)] {
        let recorder = flat_recorder(m, s);
        let start = smooth(recorder.recording()).expect("definite")[0].mean[0];
        assert!(start < -1.6, "the extended smoother at {start}");
        let smoothed = smooth_iterated(&recorder, Iterations::default()).expect("converges with halved steps");
        let x = smoothed.points[0].mean[0];
        assert!((x - flat_map(m, s)).abs() < 1e-12, "x = {x} after {} passes", smoothed.passes);
        assert!((3..=most).contains(&smoothed.passes), "{m} +- {s}: {} passes", smoothed.passes);
    }
}

/// The step the smoother reports is the pass's largest move in sigmas of the pass's own
/// covariance: for one pass at the extended estimate, the linear update written out by hand.
#[test]
fn the_iterated_smoother_reports_its_move_in_sigmas() {
    let recorder = flat_recorder(1.5, 10.0);
    let xn = smooth(recorder.recording()).expect("definite")[0].mean[0];
    let (d0, p0, r) = (1.5 - xn, 100.0, 1e-4);
    let (residual, h) = (-xn.atan(), 1.0 / (1.0 + xn * xn));
    let k = p0 * h / (h * h * p0 + r);
    let d = d0 + k * (residual - h * d0);
    let a = 1.0 - k * h;
    let p = a * a * p0 + k * k * r;
    let want = d.abs() / p.sqrt();
    match smooth_iterated(&recorder, Iterations { max_passes: 1, tolerance: 1e-6 }) {
        Err(OfflineError::SmootherNotConverged { passes: 1, step }) => {
            assert!((step - want).abs() < 1e-9 * want, "step {step} against {want} by hand");
            assert!(want > 10.0, "{want}");
        }
        other => panic!("expected one pass short of converging, got {other:?}"),
    }
}

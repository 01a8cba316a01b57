//! The offline tools against independent derivations: the RTS smoother against a dense
//! closed-form Kalman smoother on a linear model, the observability verdicts against the lecture's
//! known answers, and the innovation diagnostics on a right and a wrong friction model.

use estimator_core::KalmanFilter;
use estimator_core::nalgebra::{Matrix3, RowVector3, Vector3};
use estimator_core::offline::diagnostics::{whiteness, windowed_nis};
use estimator_core::offline::observability::{Verdict, gramian};
use estimator_core::offline::record::Recorder;
use estimator_core::offline::smoother::{Iterations, smooth, smooth_iterated};
use estimator_core::{InputNoise, ProcessNoise};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use rand_distr::{Distribution, StandardNormal};

estimator_core::model! {
    /// A cart at constant velocity; its position sensor reads p + b.
    pub model Cart {
        states { p, v }
        params { b = 0.0 }
        process(dt) {
            p = p + dt * v;
            v = v;
        }
        observation Position() { reading = p + b; }
        filter CartEkf estimates { b }
    }
}

/// The dense Kalman filter and RTS smoother of the same linear system, written from the
/// textbook: F, Q of white acceleration noise, explicit inverses.
fn closed_form(
    dts: &[f64],
    measured: &[Option<f64>],
    (sv, sb, sz): (f64, f64, f64),
    x0: Vector3<f64>,
    p0: Matrix3<f64>,
) -> Vec<(Vector3<f64>, Matrix3<f64>)> {
    let h = RowVector3::new(1.0, 0.0, 1.0);
    let (mut x, mut p) = (x0, p0);
    let update = |x: &mut Vector3<f64>, p: &mut Matrix3<f64>, z: f64| {
        let s = (h * *p * h.transpose())[0] + sz * sz;
        let k = *p * h.transpose() / s;
        *x += k * (z - (h * *x)[0]);
        let ikh = Matrix3::identity() - k * h;
        *p = ikh * *p * ikh.transpose() + k * k.transpose() * sz * sz;
    };
    if let Some(z) = measured[0] {
        update(&mut x, &mut p, z);
    }
    let mut filtered = vec![(x, p)];
    let mut predicted = Vec::new();
    let mut transitions = Vec::new();
    for (k, &dt) in dts.iter().enumerate() {
        let f = Matrix3::new(1.0, dt, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let q = Matrix3::new(dt.powi(3) / 3.0, dt * dt / 2.0, 0.0, dt * dt / 2.0, dt, 0.0, 0.0, 0.0, 0.0) * sv * sv
            + Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, sb * sb * dt);
        x = f * x;
        p = f * p * f.transpose() + q;
        predicted.push((x, p));
        transitions.push(f);
        if let Some(z) = measured[k + 1] {
            update(&mut x, &mut p, z);
        }
        filtered.push((x, p));
    }
    let mut smoothed = vec![filtered[filtered.len() - 1]];
    for k in (0..dts.len()).rev() {
        let (xf, pf) = filtered[k];
        let (xp, pp) = predicted[k];
        let (xs, ps) = smoothed[smoothed.len() - 1];
        let c = pf * transitions[k].transpose() * pp.try_inverse().expect("invertible");
        smoothed.push((xf + c * (xs - xp), pf + c * (ps - pp) * c.transpose()));
    }
    smoothed.reverse();
    smoothed
}

#[test]
fn the_smoother_equals_the_closed_form_rts_smoother_on_a_linear_model() {
    let mut rng = StdRng::seed_from_u64(21);
    let (sv, sb, sz) = (0.3, 0.01, 0.2);
    let steps = 400;
    let dts: Vec<f64> = (0..steps).map(|_| rng.random_range(0.01..0.1)).collect();
    let measured: Vec<Option<f64>> = (0..=steps)
        .map(|k| (k % 3 != 1).then(|| (k as f64 * 0.05).sin() * 3.0 + 0.5 + rng.random_range(-0.3..0.3)))
        .collect();
    let init = CartEkfInit {
        mean: CartEkfAugmented { p: 0.0, v: 1.0, b: 0.0 },
        std: CartEkfAugmented { p: 1.0, v: 0.5, b: 1.0 },
        process_noise: ProcessNoise::Density(CartEkfAugmented { v: sv, b: sb, ..Default::default() }),
        input_noise: InputNoise::Density(CartInput {}),
        params: CartParams::default(),
        measurement_noise: CartNoise { position: Position { reading: sz } },
    };
    let mut recorder = Recorder::new(CartEkf::new(init).expect("valid"));
    for k in 0..=steps {
        if let Some(z) = measured[k] {
            recorder.update(&Position { reading: z }, &PositionData {}).expect("finite");
        }
        if k < steps {
            recorder.predict(&CartInput {}, dts[k]).expect("finite");
        }
    }
    // The iterated smoother on a linear model: its first pass re-linearises at the same matrices
    // and moves nothing, so it is the closed form too.
    let iterated = smooth_iterated(&recorder, Iterations::default()).expect("converges");
    assert_eq!(iterated.passes, 1);
    let (_, recording) = recorder.finish();
    let smoothed = smooth(&recording).expect("definite");
    let reference = closed_form(
        &dts,
        &measured,
        (sv, sb, sz),
        Vector3::new(0.0, 1.0, 0.0),
        Matrix3::from_diagonal(&Vector3::new(1.0, 0.25, 1.0)),
    );
    assert_eq!(smoothed.len(), reference.len());
    assert_eq!(iterated.points.len(), reference.len());
    for (k, ((s, it), (x, p))) in smoothed.iter().zip(&iterated.points).zip(&reference).enumerate() {
        for s in [s, it] {
            assert!((s.mean - x).norm() < 1e-9 * x.abs().max().max(1.0), "mean at {k}: {} vs {x}", s.mean);
            assert!((s.covariance - p).norm() < 1e-9 * p.abs().max(), "P at {k}: {} vs {p}", s.covariance);
        }
    }
    // Smoothing uses the future: the first point's sigmas shrink from the prior's (only p + b is
    // measured, so b alone keeps much of its prior).
    let first = smoothed[0].std();
    assert!(first[0] < 0.8 && first[1] < 0.4 && first[2] < 0.8, "sigmas at the start {first}");
    // The last point is the filter's own.
    assert_eq!(smoothed[steps].mean, recording.points[steps].mean);
}

/// A recording whose predicted covariance has no Cholesky factor (here set to zero by hand, as a
/// predict that lost definiteness would leave it) is refused, naming the time that step ends at;
/// a recording with nothing but its start smooths to that start.
#[test]
fn the_smoother_refuses_a_singular_predicted_covariance_at_its_time() {
    let init = CartEkfInit {
        mean: CartEkfAugmented { p: 0.0, v: 1.0, b: 0.0 },
        std: CartEkfAugmented { p: 1.0, v: 0.5, b: 1.0 },
        process_noise: ProcessNoise::Density(CartEkfAugmented { v: 0.3, b: 0.01, ..Default::default() }),
        input_noise: InputNoise::Density(CartInput {}),
        params: CartParams::default(),
        measurement_noise: CartNoise { position: Position { reading: 0.2 } },
    };
    let start = Recorder::new(CartEkf::new(init).expect("valid"));
    let alone = smooth(start.recording()).expect("nothing to factor");
    assert_eq!(alone.len(), 1);
    assert_eq!(alone[0].mean, start.recording().points[0].mean);
    let mut recorder = start;
    for dt in [0.1, 0.25, 0.5, 0.125] {
        recorder.predict(&CartInput {}, dt).expect("finite");
        recorder.update(&Position { reading: 1.0 }, &PositionData {}).expect("finite");
    }
    let (_, mut recording) = recorder.finish();
    smooth(&recording).expect("definite");
    // The third step (0.25 + 0.1 + 0.5 = 0.85 s at its end).
    recording.transitions[2].covariance = estimator_core::nalgebra::Matrix3::zeros();
    match smooth(&recording) {
        Err(estimator_core::offline::OfflineError::SingularCovariance { time }) => {
            assert_eq!(time, recording.points[3].time);
            assert!((time - 0.85).abs() < 1e-12, "{time}");
        }
        other => panic!("expected the singular covariance refused, got {other:?}"),
    }
}

/// The lecture's answers: while stationary the bias is seen (the bearings drift as the heading
/// does) but the lidar offset is not (it trades against the position along the heading); while
/// turning both are; with no landmark in view, nothing is.
#[test]
fn observability_verdicts_match_the_lecture() {
    use examples::lecture::{Scenario, Tuning, bias_offset_filter, record};
    let tuning = Tuning::lecture();
    let data = Scenario::lecture(3).simulate();
    let recording = record(bias_offset_filter(&data, &tuning).expect("valid"), &data, &tuning).expect("runs");
    let names = recording.names;
    let (b, d) = (names.iter().position(|n| *n == "b").unwrap(), names.iter().position(|n| *n == "d").unwrap());

    let stationary = gramian(&recording, 0.0, 19.0).expect("points");
    assert!(stationary.updates > 50);
    let v = stationary.verdicts();
    assert_eq!(v[b], Verdict::Observable, "{}", stationary.report());
    assert_eq!(v[d], Verdict::NotObservable, "{}", stationary.report());
    // Nearly confounded, not exactly: the estimated heading wavers, and with it the trade.
    assert!(stationary.condition() > 1e6, "{}", stationary.report());
    let least = stationary.direction(0);
    assert!(least.contains(" d") && least.contains(" x"), "{least}");

    let turning = gramian(&recording, 30.0, 60.0).expect("points");
    let v = turning.verdicts();
    assert_eq!((v[b], v[d]), (Verdict::Observable, Verdict::Observable), "{}", turning.report());
    assert_eq!(turning.rank(), 5);
    assert!(turning.smallest_singular_value() > stationary.smallest_singular_value());

    let blind = Scenario::unobservable(3).simulate();
    let recording = record(bias_offset_filter(&blind, &tuning).expect("valid"), &blind, &tuning).expect("runs");
    let all = gramian(&recording, 0.0, 140.0).expect("points");
    assert_eq!(all.updates, 0);
    assert_eq!(all.rank(), 0);
    assert!(all.verdicts().iter().all(|v| *v == Verdict::NotObservable));
    assert!(
        all.report().contains("b: not observable in 0.0-140.0 s (no measurement in the window)"),
        "{}",
        all.report()
    );
    // With no information, sigma keeps its start (the runtime rule sees the same).
    assert!(all.sigma_ratio.iter().all(|&r| r == 1.0));
}

estimator_core::model! {
    /// A pendulum whose friction may be viscous (k) and Coulomb (c, smoothed at 0.02 rad/s).
    pub model Swing {
        states { #[angle] theta, omega }
        params { k = 0.1, c = 0.0 }
        dynamics(rk4) {
            theta = omega;
            omega = -9.81 * theta.sin() - k * omega - c * (omega / 0.02).tanh();
        }
        observation Encoder() { #[angle] angle = theta; }
        filter Viscous estimates { k }
        filter SwingEkf estimates {}
    }
}

/// The viscous-only filter of the swing, k started at half its truth.
fn viscous() -> Viscous {
    Viscous::new(ViscousInit {
        mean: ViscousAugmented { theta: 1.0, omega: 0.0, k: 0.05 },
        std: ViscousAugmented { theta: 0.01, omega: 0.01, k: 0.1 },
        process_noise: ProcessNoise::Density(ViscousAugmented { omega: 1e-3, ..Default::default() }),
        input_noise: InputNoise::Density(SwingInput {}),
        params: SwingParams::default(),
        measurement_noise: SwingNoise { encoder: Encoder { angle: 2e-3 } },
    })
    .expect("valid")
}

/// A swing with Coulomb friction, filtered by a viscous-only model: its innovations are not
/// white, where the right model's are.
#[test]
fn diagnostics_flag_the_wrong_friction_model() {
    use estimator_core::Model;
    use estimator_core::nalgebra::{SVector, Vector2};
    let run = |coulomb: f64, seed: u64| {
        let mut rng = StdRng::seed_from_u64(seed);
        let p = SVector::<f64, 2>::new(0.1, coulomb);
        let mut x = Vector2::new(1.0, 0.0);
        let ekf = viscous();
        let mut recorder = Recorder::new(ekf);
        for k in 0..3000 {
            x = <Swing as Model<2, 0, 2>>::process(&x, &SVector::zeros(), &p, 0.01);
            recorder.predict(&SwingInput {}, 0.01).expect("finite");
            if k % 2 == 0 {
                let noise: f64 = StandardNormal.sample(&mut rng);
                recorder.update(&Encoder { angle: x[0] + 2e-3 * noise }, &EncoderData {}).expect("finite");
            }
        }
        recorder.finish().1
    };
    for seed in 1..4 {
        let right = run(0.0, seed);
        let white = whiteness(&right.innovations, "Encoder", 20).expect("enough");
        assert!(white.white(), "seed {seed}: p = {}", white.p_value);
        let nis = windowed_nis(&right.innovations, "Encoder", 100);
        assert!(nis.outside() < 0.2, "seed {seed}: {} of windows outside", nis.outside());

        let wrong = run(0.05, seed);
        let white = whiteness(&wrong.innovations, "Encoder", 20).expect("enough");
        assert!(!white.white() && white.outside() > 0.3, "seed {seed}: p = {}, {}", white.p_value, white.outside());
    }
}

/// A simulated swing (viscous friction k, no Coulomb), its encoder read every other 10 ms step
/// with noise `sz`: the log a batch estimates from, and the truth's path.
fn swing_log(k: f64, sz: f64, steps: usize, seed: u64) -> Vec<Event<SwingInput, Encoder, EncoderData>> {
    use estimator_core::Model;
    use estimator_core::nalgebra::{SVector, Vector2};
    let mut rng = StdRng::seed_from_u64(seed);
    let p = SVector::<f64, 2>::new(k, 0.0);
    let mut x = Vector2::new(1.0, 0.0);
    let mut log = Vec::new();
    for step in 0..steps {
        x = <Swing as Model<2, 0, 2>>::process(&x, &SVector::zeros(), &p, 0.01);
        log.push(Event::Predict { input: SwingInput {}, dt: 0.01 });
        if step % 2 == 0 {
            let noise: f64 = StandardNormal.sample(&mut rng);
            log.push(Event::Update { z: Encoder { angle: x[0] + sz * noise }, data: EncoderData {} });
        }
    }
    log
}

/// The swing's filter, the parameters known (k = `k`, no Coulomb friction): the one a batch
/// fits k, and the noises, to.
fn swing_filter(k: f64) -> SwingEkf {
    SwingEkf::new(SwingEkfInit {
        mean: SwingEkfAugmented { theta: 1.0, omega: 0.0 },
        std: SwingEkfAugmented { theta: 0.01, omega: 0.01 },
        process_noise: ProcessNoise::Density(SwingEkfAugmented { theta: 0.0, omega: 1e-3 }),
        input_noise: InputNoise::Density(SwingInput {}),
        params: SwingParams { k, c: 0.0 },
        measurement_noise: SwingNoise { encoder: Encoder { angle: 5e-3 } },
    })
    .expect("valid")
}

fn swing_batch<'a>(
    log: &'a [Event<SwingInput, Encoder, EncoderData>],
    estimate: &'a [&'static str],
    tune: Tune,
    k: f64,
) -> Batch<'a, SwingEkfSpec, Encoder, 2, 0, 2, 2, 2, 1, 0> {
    Batch::new(&swing_filter(k), log, estimate).tune(tune)
}

use estimator_core::Jacobians;
use estimator_core::offline::OfflineError;
use estimator_core::offline::batch::{Batch, Event, Tune};

/// Two likelihoods and gradients equal to rounding: the batch's pass with the model's generated
/// Jacobians in dual numbers of its unknowns against the pass that nests dual numbers through the
/// model's own equations for them, an independent derivation of the same derivatives.
pub(crate) fn assert_same_gradient(generated: (f64, &[f64]), nested: (f64, Vec<f64>)) {
    assert!((generated.0 - nested.0).abs() <= 1e-12 * nested.0.abs(), "{} vs {}", generated.0, nested.0);
    assert_eq!(generated.1.len(), nested.1.len());
    let scale = nested.1.iter().fold(1.0f64, |m, g| m.max(g.abs()));
    for (i, (g, n)) in generated.1.iter().zip(&nested.1).enumerate() {
        assert!((g - n).abs() <= 1e-9 * scale, "entry {i}: {g} vs {n}");
    }
}

/// The batch's likelihood is the filter's: at theta, -ln L equals the one summed from the
/// innovations of the same filter run online with theta's values, to rounding (the batch's
/// Jacobians in f64 are the generated ones, as the online filter's).
#[test]
fn the_batch_likelihood_is_the_filters() {
    let log = swing_log(0.1, 2e-3, 1000, 5);
    let batch = swing_batch(&log, &["k"], Tune { measurement: true, process: true, input: false }, 0.05);
    assert_eq!(batch.names().expect("valid"), ["k", "sigma angle", "q omega"]);
    assert_eq!(batch.start().expect("valid"), [0.05, (5e-3f64).ln(), (1e-3f64).ln()]);
    let theta = vec![0.07, (4e-3f64).ln(), (2e-3f64).ln()];
    let (nll, fused) = batch.negative_log_likelihood(&theta).expect("runs");
    let mut ekf = SwingEkf::new(SwingEkfInit {
        mean: SwingEkfAugmented { theta: 1.0, omega: 0.0 },
        std: SwingEkfAugmented { theta: 0.01, omega: 0.01 },
        process_noise: ProcessNoise::Density(SwingEkfAugmented { theta: 0.0, omega: 2e-3 }),
        input_noise: InputNoise::Density(SwingInput {}),
        params: SwingParams { k: 0.07, c: 0.0 },
        measurement_noise: SwingNoise { encoder: Encoder { angle: 4e-3 } },
    })
    .expect("valid");
    let mut expected = 0.0;
    for event in &log {
        match event {
            Event::Predict { input, dt } => ekf.predict(input, *dt).expect("finite"),
            Event::Update { z, data } => {
                let i = ekf.update(z, data).expect("finite");
                let s = i.covariance[(0, 0)];
                expected += 0.5 * (s.ln() + i.nis + (2.0 * std::f64::consts::PI).ln());
            }
        }
    }
    assert_eq!(fused, 500);
    assert!((nll - expected).abs() < 1e-12 * expected.abs(), "{nll} vs {expected}");
    // A parameter the filter estimates online is not one a batch fits; one the model lacks neither.
    let online = Batch::new(
        &Viscous::new(ViscousInit {
            mean: ViscousAugmented { theta: 1.0, omega: 0.0, k: 0.07 },
            std: ViscousAugmented { theta: 0.01, omega: 0.01, k: 0.1 },
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::Density(SwingInput {}),
            params: SwingParams::default(),
            measurement_noise: SwingNoise { encoder: Encoder { angle: 4e-3 } },
        })
        .expect("valid"),
        &log,
        &["k"],
    );
    assert_eq!(online.start(), Err(OfflineError::EstimatedOnline { filter: "Viscous", name: "k" }));
    let c = Batch::new(&ekf, &log, &["c"]);
    assert_eq!(c.start().expect("c is known"), [0.0]);
    assert!(matches!(
        Batch::new(&ekf, &log, &["mass"]).start(),
        Err(OfflineError::UnknownParameter { name: "mass", .. })
    ));
}

#[test]
fn the_batch_gradient_matches_finite_differences() {
    let log = swing_log(0.1, 2e-3, 800, 6);
    let tune = Tune { measurement: true, process: true, input: false };
    let batch = swing_batch(&log, &["k"], tune, 0.05);
    let theta = vec![0.08, (3e-3f64).ln(), (1.5e-3f64).ln()];
    let (value, gradient) = batch.value_and_gradient(&theta).expect("runs");
    // The generated RK4 stages in dual numbers of the unknowns (tanh, sin and k's column) give
    // what nested dual numbers through the model's own equations give.
    let nested = Batch::new(&swing_filter(0.05).with_jacobians(Jacobians::Autodiff), &log, &["k"]).tune(tune);
    assert_same_gradient((value, &gradient), nested.value_and_gradient(&theta).expect("runs"));
    assert!((value - batch.negative_log_likelihood(&theta).expect("runs").0).abs() < 1e-9 * value.abs());
    for i in 0..theta.len() {
        let h = 1e-6 * theta[i].abs().max(1e-2);
        let (mut up, mut down) = (theta.clone(), theta.clone());
        up[i] += h;
        down[i] -= h;
        let fd = (batch.negative_log_likelihood(&up).unwrap().0 - batch.negative_log_likelihood(&down).unwrap().0)
            / (2.0 * h);
        assert!((gradient[i] - fd).abs() < 1e-5 * fd.abs().max(1.0), "entry {i}: {} vs {fd}", gradient[i]);
    }
}

/// Over 50 seeds the batch's k lies within 2 sigma of the truth in at least 42 runs: for a
/// correct sigma the count is binomial(50, 0.954), mean 47.7 and sd 1.5, so 42 is 3.9 sd below.
/// The noise is estimated beside it.
#[test]
fn batch_estimates_cover_the_truth() {
    let mut inside = 0;
    let mut sigma_z = Vec::new();
    for seed in 0..50 {
        let log = swing_log(0.1, 2e-3, 1500, 100 + seed);
        let batch = swing_batch(&log, &["k"], Tune { measurement: true, process: false, input: false }, 0.05);
        let solution = batch.solve(100).expect("converges");
        let k = &solution.estimates[0];
        assert_eq!(k.name, "k");
        assert!(k.sigma.is_finite() && k.sigma > 0.0, "seed {seed}: {k:?}");
        if (k.value - 0.1).abs() <= 2.0 * k.sigma {
            inside += 1;
        }
        sigma_z.push(solution.estimates[1].value);
    }
    eprintln!("{inside} of 50 inside 2 sigma");
    assert!(inside >= 42, "{inside} of 50 inside 2 sigma");
    let mean_z = sigma_z.iter().sum::<f64>() / 50.0;
    assert!((mean_z - 2e-3).abs() < 1e-4, "measurement sigma {mean_z}");
}

/// Near the optimum -ln L is quadratic, so the profile likelihood 2 sigma away (the other
/// entries re-optimised) rises by 2, and at the optimum by 0.
#[test]
fn the_batch_profile_likelihood_agrees_with_the_hessian_sigma() {
    let log = swing_log(0.1, 2e-3, 1500, 7);
    let batch = swing_batch(&log, &["k"], Tune { measurement: true, process: false, input: false }, 0.05);
    let fit = batch.solve(100).expect("converges");
    let (k, sigma) = (fit.estimates[0].value, fit.estimates[0].sigma);
    let profile = batch.profile(&fit.theta, 0, &[k - 2.0 * sigma, k, k + 2.0 * sigma]).expect("runs");
    let rise: Vec<f64> = profile.iter().map(|p| p.1 - fit.negative_log_likelihood).collect();
    assert!(rise[1].abs() < 1e-6, "{rise:?}");
    assert!((rise[0] - 2.0).abs() < 0.3 && (rise[2] - 2.0).abs() < 0.3, "{rise:?}");
    assert!(batch.profile(&fit.theta, 5, &[k]).is_err());
}

/// A wild encoder reading is found by the gate at the start and left out of the fit, which then
/// equals the fit of the clean log.
#[test]
fn batch_outliers_found_at_the_start_are_left_out_of_the_fit() {
    let clean = swing_log(0.1, 2e-3, 1000, 8);
    let mut wild = clean.clone();
    let updates: Vec<usize> = (0..wild.len()).filter(|&i| matches!(wild[i], Event::Update { .. })).collect();
    if let Event::Update { z, .. } = &mut wild[updates[200]] {
        z.angle += 0.5;
    }
    let tune = Tune { measurement: true, process: false, input: false };
    // Started near the answer, as a batch usually is (from the online filter's estimate).
    let batch = swing_batch(&wild, &["k"], tune, 0.1);
    let outliers = batch.outliers(estimator_core::consistency::chi2_quantile(1.0, 0.999_999)).expect("runs");
    assert_eq!(outliers.len(), updates.len());
    assert_eq!(outliers.iter().filter(|&&o| o).count(), 1);
    assert!(outliers[200]);
    let skipped = swing_batch(&wild, &["k"], tune, 0.1).skip(&outliers);
    let clean = swing_batch(&clean, &["k"], tune, 0.1);
    let (a, b) = (skipped.solve(100).expect("converges"), clean.solve(100).expect("converges"));
    // Leaving the reading out differs from the clean log only by that one update.
    assert_eq!(a.measurements + 1, b.measurements);
    assert!((a.estimates[0].value - b.estimates[0].value).abs() < 0.2 * b.estimates[0].sigma, "{a:?} {b:?}");
}

/// The same with inputs and their noise (the lecture's unicycle, its speed and gyro noisy): the
/// batch's -ln L equals the one summed from the pose filter's innovations.
#[test]
fn the_batch_likelihood_with_input_noise_is_the_filters() {
    use models::unicycle::*;
    let data = examples::lecture::Scenario::lecture(4).simulate();
    let mut log = Vec::new();
    let mut next = 0;
    for k in 0..=4000 {
        while next < data.measurements.len() && data.measurements[next].step == k {
            log.push(Event::Update { z: data.measurements[next].z, data: data.measurements[next].data });
            next += 1;
        }
        log.push(Event::Predict { input: data.sim.inputs[k], dt: data.sim.dt });
    }
    let x0 = data.sim.truth[0];
    let (qv, qw) = (0.02, 0.01);
    let noise = UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.02 } };
    let mut ekf = PoseEkf::new(PoseEkfInit {
        mean: PoseEkfAugmented { x: x0.x, y: x0.y, phi: x0.phi },
        std: PoseEkfAugmented { x: 0.05, y: 0.05, phi: 0.02 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(UnicycleInput { v: qv, omega: qw }),
        params: UnicycleParams { b: 0.006, d: 0.4 },
        measurement_noise: noise,
    })
    .expect("valid");
    let start = ekf.clone();
    let batch = Batch::new(&ekf, &log, &["b"]).tune(Tune { measurement: false, process: false, input: true });
    assert_eq!(batch.names().expect("valid"), ["b", "q v", "q omega"]);
    let (nll, fused) = batch.negative_log_likelihood(&[0.006, qv.ln(), qw.ln()]).expect("runs");
    let mut expected = 0.0;
    for event in &log {
        match event {
            Event::Predict { input, dt } => ekf.predict(input, *dt).expect("finite"),
            Event::Update { z, data } => {
                let i = ekf.update(z, data).expect("finite");
                expected += 0.5 * (i.covariance.determinant().ln() + i.nis + 2.0 * (2.0 * std::f64::consts::PI).ln());
            }
        }
    }
    assert!(fused > 50);
    assert!((nll - expected).abs() < 1e-9 * expected.abs(), "{nll} vs {expected}");

    // Over the whole run, whose loop takes the heading through +-pi: the dual numbers' -ln L is
    // the f64 one's, and their gradient the differences' (a heading left unwrapped in either
    // would move the bearing residuals by 2 pi).
    let mut whole = Vec::new();
    let mut next = 0;
    for k in 0..data.sim.steps() {
        while next < data.measurements.len() && data.measurements[next].step == k {
            whole.push(Event::Update { z: data.measurements[next].z, data: data.measurements[next].data });
            next += 1;
        }
        whole.push(Event::Predict { input: data.sim.inputs[k], dt: data.sim.dt });
    }
    let phi: Vec<f64> = data.sim.truth.iter().map(|t| t.phi).collect();
    assert!(phi.windows(2).any(|w| (w[1] - w[0]).abs() > 6.0), "the heading wraps");
    let tune = Tune { measurement: false, process: false, input: true };
    let batch = Batch::new(&start, &whole, &["b"]).tune(tune);
    let theta = [0.0065, (0.03f64).ln(), (0.012f64).ln()];
    let (value, gradient) = batch.value_and_gradient(&theta).expect("runs");
    // The range and bearing's generated code (atan2, the square root) and the discrete step's in
    // dual numbers: the nested passes' gradient, the heading's wraps included.
    let nested = Batch::new(&start.clone().with_jacobians(Jacobians::Autodiff), &whole, &["b"]).tune(tune);
    assert_same_gradient((value, &gradient), nested.value_and_gradient(&theta).expect("runs"));
    let nll = |t: &[f64]| batch.negative_log_likelihood(t).expect("runs").0;
    assert!((value - nll(&theta)).abs() < 1e-9 * value.abs(), "{value} vs {}", nll(&theta));
    for i in 0..3 {
        let h = 1e-6 * theta[i].abs().max(1e-2);
        let (mut up, mut down) = (theta, theta);
        up[i] += h;
        down[i] -= h;
        let fd = (nll(&up) - nll(&down)) / (2.0 * h);
        assert!((gradient[i] - fd).abs() < 1e-5 * fd.abs().max(1.0), "entry {i}: {} vs {fd}", gradient[i]);
    }
}

/// Akaike's and the Bayesian criteria from -ln L, the unknowns k and the measurements n:
/// 2 k + 2 (-ln L) and k ln n + 2 (-ln L).
#[test]
fn the_batch_criteria_are_akaikes_and_schwarzs() {
    let log = swing_log(0.1, 2e-3, 600, 13);
    let fit = swing_batch(&log, &["k"], Tune { measurement: true, process: false, input: false }, 0.1)
        .solve(100)
        .expect("converges");
    let (k, n, nll) = (2.0, fit.measurements as f64, fit.negative_log_likelihood);
    assert_eq!(fit.measurements, 300);
    assert!((fit.aic() - (2.0 * k + 2.0 * nll)).abs() < 1e-9 * nll.abs(), "{}", fit.aic());
    assert!((fit.bic() - (k * n.ln() + 2.0 * nll)).abs() < 1e-9 * nll.abs(), "{}", fit.bic());
}

/// A batch fit that stops away from the optimum says so: one iteration from a far start is an
/// error that names the iterations, the gradient and how many sigmas the optimum may be away, and
/// carries the partial result; given the iterations, the same fit converges (every Newton step
/// within 0.01 of its sigma) at a lower -ln L.
#[test]
fn a_batch_fit_stopped_early_is_an_error_with_its_partial_result() {
    let log = swing_log(0.1, 2e-3, 1500, 11);
    let batch = swing_batch(&log, &["k"], Tune { measurement: true, process: false, input: false }, 0.02);
    let Err(OfflineError::NotConverged { iterations, gradient_norm, step, partial }) = batch.solve(1) else {
        panic!("one iteration from k = 0.02 is not the optimum")
    };
    assert_eq!(iterations, 1);
    // The search's own evaluations (a cost and a gradient at least) beside the 2 n + 1 gradients
    // of the convergence test.
    assert!(partial.evaluations >= 2 + 5, "{} evaluations", partial.evaluations);
    assert!(step > 0.01 || step.is_nan(), "{step}");
    assert!(!partial.convergence.converged);
    let partial_gradient = partial.convergence.gradient_norm;
    assert_eq!(gradient_norm, partial_gradient);
    assert!(gradient_norm > 1.0, "{gradient_norm}");
    let message = batch.solve(1).unwrap_err().to_string();
    assert!(message.contains("did not converge") && message.contains("after 1 iterations"), "{message}");
    // Asked for, the partial result is returned as it is.
    let same = batch.solve_partial(1).expect("runs");
    assert_eq!(same.theta, partial.theta);

    let fit = batch.solve(100).expect("converges");
    let c = &fit.convergence;
    assert!(c.converged && c.undetermined.is_empty());
    assert!(c.newton_step.iter().all(|s| s.abs() <= 0.01), "{c:?}");
    assert!(fit.negative_log_likelihood < partial.negative_log_likelihood - 1.0, "{fit:?}");
    assert!((fit.estimates[0].value - 0.1).abs() < 3.0 * fit.estimates[0].sigma, "{fit:?}");
}

/// A search cut short is finished by Newton steps: with 4 iterations in all, 2 of L-BFGS and
/// Newton steps with the Hessian after them reach the optimum that 100 iterations
/// reach, to a hundredth of its sigma.
#[test]
fn a_batch_search_cut_short_is_finished_by_newton_steps() {
    let log = swing_log(0.1, 2e-3, 1500, 11);
    let batch = swing_batch(&log, &["k"], Tune { measurement: false, process: false, input: false }, 0.05);
    let full = batch.solve(100).expect("converges");
    let short = batch.solve(4).expect("converges with Newton steps");
    let c = &short.convergence;
    assert!(c.newton_steps >= 1 && short.iterations <= 2, "{c:?}, {} iterations", short.iterations);
    for (a, b) in short.estimates.iter().zip(&full.estimates) {
        assert!((a.value - b.value).abs() < 0.01 * b.sigma, "{a:?} against {b:?}");
    }
    assert_eq!(full.convergence.newton_steps, 0, "{:?}", full.convergence);
}

estimator_core::model! {
    /// A decay whose rate is the product of two gains: no log can tell them apart.
    pub model Gains {
        states { x }
        params { a = 1.0, b = 1.0 }
        dynamics(rk4) { x = -a * b * x + 1.0; }
        observation Level() { y = x; }
        filter GainsEkf estimates {}
    }
}

/// A direction of theta the log leaves undetermined is named, where the Hessian's inverse gave NaN
/// sigmas: two gains that enter as a product (their sigmas infinite), and a process noise the log
/// does not need (the truth has none: its estimate runs towards zero, where -ln L flattens, and
/// stops at 1e-7 with a sigma thousands of times that).
#[test]
fn a_batch_fit_names_what_the_log_does_not_determine() {
    use estimator_core::Model;
    use estimator_core::nalgebra::SVector;
    let mut rng = StdRng::seed_from_u64(12);
    let p = SVector::<f64, 2>::new(0.5, 0.4);
    let mut x = SVector::<f64, 1>::new(3.0);
    let mut log = Vec::new();
    for _ in 0..400 {
        x = <Gains as Model<1, 0, 2>>::process(&x, &SVector::zeros(), &p, 0.05);
        log.push(Event::Predict { input: GainsInput {}, dt: 0.05 });
        let noise: f64 = StandardNormal.sample(&mut rng);
        log.push(Event::Update { z: Level { y: x[0] + 0.01 * noise }, data: LevelData {} });
    }
    let filter = |walk: f64| {
        GainsEkf::new(GainsEkfInit {
            mean: GainsEkfAugmented { x: 3.0 },
            std: GainsEkfAugmented { x: 0.1 },
            process_noise: ProcessNoise::Density(GainsEkfAugmented { x: walk }),
            input_noise: InputNoise::Density(GainsInput {}),
            params: GainsParams { a: 0.6, b: 0.3 },
            measurement_noise: GainsNoise { level: Level { y: 0.01 } },
        })
        .expect("valid")
    };
    let product = Batch::new(&filter(0.0), &log, &["a", "b"]);
    let Err(OfflineError::Undetermined { directions, partial }) = product.solve(100) else {
        panic!("a and b enter only as a product")
    };
    assert_eq!(directions.len(), 1, "{directions:?}");
    assert!(directions[0].contains(" a") && directions[0].contains(" b"), "{directions:?}");
    assert!(partial.estimates.iter().all(|e| e.sigma == f64::INFINITY), "{partial:?}");
    // The product itself is pinned.
    let (a, b) = (partial.estimates[0].value, partial.estimates[1].value);
    assert!((a * b - 0.2).abs() < 0.01, "{a} {b}");
    let message = product.solve(100).unwrap_err().to_string();
    assert!(message.contains("does not determine") && message.contains(&directions[0]), "{message}");

    let walk = Batch::new(&filter(0.05), &log, &["a"]).tune(Tune { process: true, ..Tune::default() });
    let outcome = walk.solve(100);
    let Err(OfflineError::Undetermined { directions, partial }) = outcome else {
        panic!("the log needs no process noise: {outcome:?}")
    };
    assert_eq!(directions, ["q x"]);
    // Its logarithm's sigma is beyond 3; the gain's is finite, and a b = 0.2 within it (b = 0.3 known).
    let q = &partial.estimates[1];
    assert!(partial.covariance[1][1] > 9.0, "{partial:?}");
    assert!(q.sigma > 10.0 * q.value, "{q:?}");
    let a = &partial.estimates[0];
    assert!(a.sigma.is_finite() && (a.value - 0.2 / 0.3).abs() < 3.0 * a.sigma, "{a:?}");
    // Profiles, each point converged over the other entries: the gain's rises by 1/2 one sigma
    // away, with the flat noise free; the product's is flat, b following 0.2 / a.
    let rise = walk.profile(&partial.theta, 0, &[a.value, a.value + a.sigma]).expect("converges");
    assert!((rise[1].1 - rise[0].1 - 0.5).abs() < 0.05, "{rise:?}");
    let at = product.solve_partial(100).expect("partial");
    let flat = product.profile(&at.theta, 0, &[0.4, 0.8, 2.0]).expect("converges");
    assert!(flat.iter().all(|p| (p.1 - at.negative_log_likelihood).abs() < 1e-5), "{flat:?}");
}

estimator_core::model! {
    /// A sensor's constant offset m, read with noise: a batch estimates it as the readings' mean.
    pub model Offset {
        states { x }
        params { m = 0.0 }
        dynamics(euler) { x = 0.0; }
        observation Reading() { y = x + m; }
        filter OffsetEkf estimates {}
    }
}

/// The sandwich sigma against its closed form, and where the model's noise is wrong. A constant
/// offset m read n = 1000 times with noise of sigma 0.1, the state known: the batch's m is the
/// readings' mean, its sigma 0.1 / sqrt(n), and its robust sigma sqrt(B) / n with B the Newey-West
/// sum of the residuals' autocovariances up to lag ceil(n^(1/3)) = 10 (Bartlett weights). With the
/// readings' noise correlated (AR(1), rho = 0.7) where the model takes it white, over 50 seeds the
/// model's sigma covers the true m in far fewer than the nominal 95.4 % (the mean's sd is
/// sqrt((1 + rho) / (1 - rho)) = 2.4 times it), the sandwich's in about that. Where a swing's
/// model misses a term (Coulomb friction in the truth, viscous only in the filter), the sandwich
/// is several times the model's sigma: the innovations carry the missing term's pattern.
#[test]
fn the_batch_robust_sigma_is_the_sandwich_and_covers_where_the_model_is_wrong() {
    let readings = |rho: f64, seed: u64| {
        let mut rng = StdRng::seed_from_u64(seed);
        let mut e = 0.0;
        (0..1000)
            .map(|_| {
                let w: f64 = StandardNormal.sample(&mut rng);
                e = rho * e + (1.0 - rho * rho).sqrt() * 0.1 * w;
                0.5 + e
            })
            .collect::<Vec<f64>>()
    };
    let filter = OffsetEkf::new(OffsetEkfInit {
        mean: OffsetEkfAugmented { x: 0.0 },
        std: OffsetEkfAugmented { x: 1e-9 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(OffsetInput {}),
        params: OffsetParams { m: 0.4 },
        measurement_noise: OffsetNoise { reading: Reading { y: 0.1 } },
    })
    .expect("valid");
    let log_of = |y: &[f64]| -> Vec<Event<OffsetInput, Reading, ReadingData>> {
        y.iter()
            .flat_map(|&y| {
                [
                    Event::Update { z: Reading { y }, data: ReadingData {} },
                    Event::Predict { input: OffsetInput {}, dt: 0.01 },
                ]
            })
            .collect()
    };
    let fit = |y: &[f64]| Batch::new(&filter, &log_of(y), &["m"]).solve(100).expect("converges").estimates[0].clone();
    // The closed form, on correlated readings.
    let y = readings(0.7, 500);
    let n = y.len() as f64;
    let mean = y.iter().sum::<f64>() / n;
    let r: Vec<f64> = y.iter().map(|v| v - mean).collect();
    let lags = 10;
    let mut b: f64 = r.iter().map(|v| v * v).sum();
    for j in 1..=lags {
        let gamma: f64 = (j..r.len()).map(|t| r[t] * r[t - j]).sum();
        b += 2.0 * (1.0 - j as f64 / (lags as f64 + 1.0)) * gamma;
    }
    let m = fit(&y);
    assert!((m.value - mean).abs() < 1e-9, "{m:?} vs the mean {mean}");
    assert!((m.sigma / (0.1 / n.sqrt()) - 1.0).abs() < 1e-6, "{m:?}");
    assert!((m.robust_sigma / (b.sqrt() / n) - 1.0).abs() < 1e-5, "{m:?} vs {}", b.sqrt() / n);
    assert!(m.robust_sigma > 1.8 * m.sigma, "{m:?}");
    // With the noise tuned too: its estimate is the residuals' RMS, and in ln sigma the curvature
    // of n ln sigma + S / (2 sigma^2) at its minimum is 2 n, so the delta method's sigma is
    // sigma / sqrt(2 n).
    let log = log_of(&y);
    let both = Batch::new(&filter, &log, &["m"])
        .tune(Tune { measurement: true, ..Tune::default() })
        .solve(100)
        .expect("converges");
    let rms = (r.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
    let noise = &both.estimates[1];
    assert_eq!(noise.name, "sigma y");
    assert!((noise.value / rms - 1.0).abs() < 1e-6, "{noise:?} vs {rms}");
    assert!((noise.sigma / (rms / (2.0 * n).sqrt()) - 1.0).abs() < 1e-4, "{noise:?}");
    assert!((both.estimates[0].value - mean).abs() < 1e-9, "{both:?}");

    let (mut model, mut robust) = (0, 0);
    for seed in 0..50 {
        let m = fit(&readings(0.7, 600 + seed));
        model += usize::from((m.value - 0.5).abs() <= 2.0 * m.sigma);
        robust += usize::from((m.value - 0.5).abs() <= 2.0 * m.robust_sigma);
    }
    eprintln!("correlated noise: the model's sigma covers m in {model} of 50, the sandwich's in {robust}");
    assert!(model <= 40, "{model} of 50 within the model's 2 sigma");
    assert!(robust >= 42, "{robust} of 50 within the robust 2 sigma");
    // White readings: the two agree, to the estimator's own noise.
    let m = fit(&readings(0.0, 700));
    assert!((m.robust_sigma / m.sigma - 1.0).abs() < 0.2, "{m:?}");

    // The swing whose filter misses its Coulomb friction.
    use estimator_core::Model;
    use estimator_core::nalgebra::{SVector, Vector2};
    let mut rng = StdRng::seed_from_u64(401);
    let p = SVector::<f64, 2>::new(0.1, 0.05);
    let mut x = Vector2::new(1.0, 0.0);
    let mut log = Vec::new();
    for step in 0..1500 {
        x = <Swing as Model<2, 0, 2>>::process(&x, &SVector::zeros(), &p, 0.01);
        log.push(Event::Predict { input: SwingInput {}, dt: 0.01 });
        if step % 2 == 0 {
            let w: f64 = StandardNormal.sample(&mut rng);
            log.push(Event::Update { z: Encoder { angle: x[0] + 2e-3 * w }, data: EncoderData {} });
        }
    }
    let tune = Tune { measurement: true, process: false, input: false };
    let k = swing_batch(&log, &["k"], tune, 0.1).solve(100).expect("converges").estimates[0].clone();
    assert!(k.robust_sigma > 2.0 * k.sigma, "{k:?}");
}

/// Only the noises with a nonzero value are tuned (a zero one has no logarithm to start from),
/// and a batch estimates 1 to 8 unknowns: none, or nine, is refused before anything runs.
#[test]
fn a_batch_tunes_the_nonzero_noises_and_counts_its_unknowns() {
    use models::unicycle::*;
    let filter = |range: f64, omega: f64| {
        PoseEkf::new(PoseEkfInit {
            mean: PoseEkfAugmented { x: 0.0, y: 0.0, phi: 0.0 },
            std: PoseEkfAugmented { x: 0.05, y: 0.05, phi: 0.02 },
            process_noise: ProcessNoise::Density(PoseEkfAugmented { x: 0.0, y: 0.01, phi: 0.0 }),
            input_noise: InputNoise::Density(UnicycleInput { v: 0.02, omega }),
            params: UnicycleParams { b: 0.0, d: 0.4 },
            measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range, bearing: 0.02 } },
        })
        .expect("valid")
    };
    let log: Vec<Event<UnicycleInput, RangeBearing, RangeBearingData>> = Vec::new();
    let all = Tune { measurement: true, process: true, input: true };
    let f = filter(0.0, 0.0);
    let names = Batch::new(&f, &log, &["b"]).tune(all).names().expect("valid");
    assert_eq!(names, ["b", "sigma bearing", "q y", "q v"]);
    let f = filter(0.1, 0.01);
    let names = Batch::new(&f, &log, &["b", "d"]).tune(all).names().expect("valid");
    assert_eq!(names, ["b", "d", "sigma range", "sigma bearing", "q y", "q v", "q omega"]);
    use models::attitude::*;
    // Two bias walks, three gravity sigmas and three gyro densities: eight; with g, nine.
    let g = GyroBiasEkf::new(GyroBiasEkfInit {
        mean: GyroBiasEkfAugmented { q_w: 1.0, ..Default::default() },
        std: GyroBiasEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1, b_x: 0.01, b_y: 0.01, b_z: 0.01 },
        process_noise: ProcessNoise::Density(GyroBiasEkfTangent { b_x: 1e-5, b_y: 1e-5, ..Default::default() }),
        input_noise: InputNoise::Density(AttitudeInput { w_x: 1e-4, w_y: 1e-4, w_z: 1e-4 }),
        params: AttitudeParams::default(),
        measurement_noise: AttitudeNoise {
            gravity: Gravity { f_x: 0.05, f_y: 0.05, f_z: 0.05 },
            heading: Heading { azimuth: 0.02 },
        },
    })
    .expect("valid");
    let empty: Vec<Event<AttitudeInput, Gravity, GravityData>> = Vec::new();
    let eight = Batch::new(&g, &empty, &[]).tune(all);
    assert_eq!(eight.start().expect("eight unknowns").len(), 8);
    let message = Batch::new(&g, &empty, &["g"]).tune(all).start().unwrap_err().to_string();
    assert!(message.contains("9 unknowns: a batch estimates 1 to 8"), "{message}");
    let none = Batch::new(&f, &log, &[]);
    let message = none.start().unwrap_err().to_string();
    assert!(message.contains("0 unknowns"), "{message}");
    let one = Batch::new(&f, &log, &[]).tune(Tune { input: true, ..Tune::default() });
    assert_eq!(one.names().expect("valid"), ["q v", "q omega"]);
}

/// A swing with Coulomb friction (c = 0.05) filtered online by a viscous-only model: k absorbs the
/// missing term (0.139 against the true viscous 0.1, the same to 1e-4 over seeds), a bias no
/// sigma can cover, robust or not. What the user gets is the warning: the health report calls
/// the encoder's innovations not white, and its robust factor is large.
#[test]
fn a_wrong_friction_model_online_is_flagged_by_the_health_report() {
    use estimator_core::Model;
    use estimator_core::health::Health;
    use estimator_core::nalgebra::{SVector, Vector2};
    let mut rng = StdRng::seed_from_u64(3000);
    let p = SVector::<f64, 2>::new(0.1, 0.05);
    let mut x = Vector2::new(1.0, 0.0);
    let mut ekf = viscous();
    let mut health = Health::new(&ekf);
    for k in 0..3000 {
        x = <Swing as Model<2, 0, 2>>::process(&x, &SVector::zeros(), &p, 0.01);
        ekf.predict(&SwingInput {}, 0.01).expect("finite");
        if k % 2 == 0 {
            let noise: f64 = StandardNormal.sample(&mut rng);
            health.update(&mut ekf, &Encoder { angle: x[0] + 2e-3 * noise }, &EncoderData {}, None).expect("fused");
        }
    }
    let (k, sigma) = (ekf.estimate().k, ekf.std().k);
    assert!((k - 0.1).abs() > 50.0 * sigma, "k = {k} +- {sigma}: the bias of the missing term");
    let report = health.report();
    assert!(report.suspects().any(|i| i.subject == "Encoder.angle" && i.finding.starts_with("lag-one")), "{report}");
    assert!(report.robust_factor > 5.0, "{}", report.robust_factor);
}

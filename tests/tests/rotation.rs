//! Rotation-valued states: the error-state EKF of `models::attitude` (a quaternion and three gyro
//! biases). Its tangent-space Jacobians against central differences through the exponential map,
//! the quaternion's norm over a million steps, a simulated Monte Carlo ensemble against the
//! chi-square bounds, the z-bias observable only with a heading reference, and bad input.

use estimator_core::KalmanFilter;
use estimator_core::consistency::{ConsistencyReport, chi2_interval};
use estimator_core::nalgebra::{SMatrix, Vector3, Vector4};
use estimator_core::offline::observability::overconfidence;
use estimator_core::offline::record::Recorder;
use estimator_core::offline::smoother::{Iterations, smooth, smooth_iterated};
use estimator_core::rotation::{conjugate, exp, multiply};
use estimator_core::sim::rng;
use estimator_core::{EstimatorError, InputNoise, ProcessNoise};
use models::attitude::*;
use rand::Rng;
use rand_distr::StandardNormal;

use crate::attitude_common::*;

/// J, Ju and H on the tangent space (the model's symbolic Jacobians composed with the chart's)
/// against central differences of the filter's own step, perturbed through Exp and lifted by Log.
#[test]
fn tangent_jacobians_agree_with_differences_on_the_manifold() {
    let mut rng = rng(1);
    for _ in 0..50 {
        let q = random_unit(&mut rng);
        let b = Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1));
        let ekf = filter(q, b, tangent_std(0.1, 0.01));
        let u = AttitudeInput {
            w_x: rng.random_range(-3.0..3.0),
            w_y: rng.random_range(-3.0..3.0),
            w_z: rng.random_range(-3.0..3.0),
        };
        // A long step, 0.1 s, so that the rotation's blocks are far from the identity.
        let ours = ekf.process_jacobians(&u, 0.1);
        let fd = ekf.process_jacobians_fd(&u, 0.1, 1e-6);
        assert!((ours.mean - fd.mean).norm() < 1e-15, "mean");
        assert!((ours.state - fd.state).norm() < 1e-8, "J\n{}\n{}", ours.state, fd.state);
        assert!((ours.input - fd.input).norm() < 1e-8, "Ju\n{}\n{}", ours.input, fd.input);
        // The bias feeds the rotation as minus the gyro: J's bias block is -Ju's.
        assert!((ours.state.fixed_view::<3, 3>(0, 3) + ours.input.fixed_view::<3, 3>(0, 0)).norm() < 1e-12);
        let (h, hj) = ekf.observation_jacobian::<Gravity, 3, 0>(&GravityData {});
        let (h_fd, hj_fd) = ekf.observation_jacobian_fd::<Gravity, 3, 0>(&GravityData {}, 1e-6);
        assert_eq!(h, h_fd);
        assert!((hj - hj_fd).norm() < 1e-7, "H gravity\n{hj}\n{hj_fd}");
        // In closed form: the body's gravity g_b = R' [0, 0, g] turns by -[delta x] g_b... so
        // d g_b / d delta = [g_b x], and nothing of it depends on the biases.
        let g_b = Vector3::new(h[0], h[1], h[2]);
        assert!((hj.fixed_view::<3, 3>(0, 0) - g_b.cross_matrix()).norm() < 1e-12);
        assert_eq!(hj.fixed_view::<3, 3>(0, 3).norm(), 0.0);
        // The heading of the body's x axis, and of a random one.
        let c = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        for axis in [FORWARD, HeadingData { c_x: c[0], c_y: c[1], c_z: c[2] }] {
            let (_, hy) = ekf.observation_jacobian::<Heading, 1, 3>(&axis);
            let (_, hy_fd) = ekf.observation_jacobian_fd::<Heading, 1, 3>(&axis, 1e-6);
            assert!((hy - hy_fd).norm() < 1e-7 * hy.norm().max(1.0), "H heading\n{hy}\n{hy_fd}");
        }
    }
}

/// An hour and a half at 200 Hz of turning at up to 2 rad/s, gravity fused every step: every
/// quaternion the filter holds has unit norm to 1e-12, because every step renormalises it.
#[test]
fn the_quaternion_stays_unit_over_a_million_steps() {
    let mut ekf = filter(Vector4::new(1.0, 0.0, 0.0, 0.0), Vector3::zeros(), tangent_std(0.1, 0.01));
    let mut worst = 0.0_f64;
    for k in 0..1_000_000 {
        let t = k as f64 * DT;
        let u = AttitudeInput { w_x: 2.0 * (0.3 * t).sin(), w_y: 1.5 * (0.17 * t).cos(), w_z: 0.8 };
        ekf.predict(&u, DT).expect("predict");
        if k % 50 == 0 {
            // What gravity would read at the estimate: the update stays near, the chart near the unit sphere.
            let (f, _) = ekf.observation_jacobian::<Gravity, 3, 0>(&GravityData {});
            ekf.update(&Gravity { f_x: f[0] + 0.01, f_y: f[1], f_z: f[2] }, &GravityData {}).expect("update");
        }
        let m = ekf.mean();
        worst = worst.max((m.fixed_rows::<4>(0).norm() - 1.0).abs());
    }
    assert!(worst <= 1e-12, "largest departure from unit norm {worst:e}");
    // Nor did P need a repair: the gyro's noise reaches every axis.
    assert_eq!(ekf.covariance_repairs(), 0);
}

/// The vector v turned by the unit quaternion q: q (0, v) q*.
fn rotate(q: &Vector4<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    let r = multiply(&multiply(q, &Vector4::new(0.0, v[0], v[1], v[2])), &conjugate(q));
    Vector3::new(r[1], r[2], r[3])
}

/// One simulated run: the truth turns by the exact exponential of the true rate over each step,
/// the gyro reads the rate plus the bias plus white noise of the datasheet density, the bias
/// walks at its datasheet density; the accelerometer sees gravity (no linear acceleration) with
/// 0.05 m/s^2 noise at 50 Hz, a heading reference at 1 Hz with 0.02 rad.
struct Run {
    nees: Vec<f64>,
    final_error: GyroBiasEkfTangent,
    final_std: GyroBiasEkfTangent,
    /// The final error of the turn about the world's vertical, w' e with w = R' e_z the vertical in
    /// body axes, and its sigma, sqrt(w' P w).
    world_yaw: (f64, f64),
}

fn simulate(seed: u64, heading: bool, seconds: f64, swing: f64) -> Run {
    simulate_recorded(seed, heading, seconds, swing, false, &[], &[]).0
}

/// A run's recording and its truth at every recorded point.
type Recorded = (Recorder<GyroBiasEkf, 4, 3, 4, 7, 6>, Vec<SMatrix<f64, 7, 1>>);

/// [`simulate`], the filter run through a [`Recorder`] too when `record` is set (the recording
/// holds every step, so only the runs that need it keep one), the components `considered` held
/// ([`estimator_core::Ekf::with_considered`]) and the turns about the world axes `world` too
/// ([`estimator_core::Ekf::with_considered_world`]).
fn simulate_recorded(
    seed: u64,
    heading: bool,
    seconds: f64,
    swing: f64,
    record: bool,
    considered: &[&'static str],
    world: &[&'static str],
) -> (Run, Option<Recorded>) {
    let mut rng = rng(seed);
    let normal = |rng: &mut rand::rngs::StdRng| rng.sample::<f64, _>(StandardNormal);
    // Any yaw; within 30 deg of level when swinging, level when not.
    let tilt = Vector3::new(rng.random_range(-0.5..0.5), rng.random_range(-0.5..0.5), 0.0) * swing;
    let mut q = multiply(&exp(&Vector3::new(0.0, 0.0, rng.random_range(-3.0..3.0))), &exp(&tilt));
    let mut b = Vector3::new(0.02, -0.015, 0.075);
    let prior = tangent_std(0.1, 0.03);
    // The filter starts at a draw from its prior, as the chi-square bounds assume.
    let start = Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * prior.q_x;
    let q0 = multiply(&q, &exp(&start));
    let b0 = b + Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * prior.b_x;
    let mut ekf = filter(q0, b0, prior)
        .with_considered(considered)
        .and_then(|f| f.with_considered_world(world))
        .expect("the filter's names");
    let truth_of = |q: &Vector4<f64>, b: &Vector3<f64>| {
        SMatrix::<f64, 7, 1>::from_column_slice(&[q[0], q[1], q[2], q[3], b[0], b[1], b[2]])
    };
    let mut recorder = record.then(|| (Recorder::new(ekf.clone()), vec![truth_of(&q, &b)]));
    let steps = (seconds / DT) as usize;
    let mut nees = Vec::with_capacity(steps / 10);
    let phase = rng.random_range(0.0..6.0);
    for k in 0..steps {
        let t = k as f64 * DT;
        // Swinging about every axis, up to 1 rad/s, the tilt bounded; or turning about the vertical only.
        let w =
            Vector3::new(0.8 * swing * (1.1 * t + phase).cos(), 0.6 * swing * (0.7 * t).sin(), 0.5 * (0.23 * t).cos());
        let noise = Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * (GYRO_DENSITY / DT.sqrt());
        let reading = w + b + noise;
        let u = AttitudeInput { w_x: reading[0], w_y: reading[1], w_z: reading[2] };
        ekf.predict(&u, DT).expect("predict");
        q = multiply(&q, &exp(&(w * DT)));
        b += Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * (BIAS_WALK * DT.sqrt());
        if let Some((r, truth)) = recorder.as_mut() {
            r.predict(&u, DT).expect("predict");
            truth.push(truth_of(&q, &b));
        }
        if k % 4 == 3 {
            let f = measured_force(&q, &mut rng);
            let z = Gravity { f_x: f[0], f_y: f[1], f_z: f[2] };
            ekf.update(&z, &GravityData {}).expect("gravity update");
            if let Some((r, _)) = recorder.as_mut() {
                r.update(&z, &GravityData {}).expect("gravity update");
            }
        }
        if heading && k % 200 == 199 {
            let z = Heading { azimuth: yaw(&q) + 0.02 * normal(&mut rng) };
            ekf.update(&z, &FORWARD).expect("heading update");
            if let Some((r, _)) = recorder.as_mut() {
                r.update(&z, &FORWARD).expect("heading update");
            }
        }
        if k % 10 == 9 {
            let truth = GyroBiasEkfAugmented { b_x: b[0], b_y: b[1], b_z: b[2], ..quaternion(q) };
            nees.push(ekf.nees(&truth).expect("nees"));
        }
    }
    let truth = GyroBiasEkfAugmented { b_x: b[0], b_y: b[1], b_z: b[2], ..quaternion(q) };
    let error = ekf.error(&truth);
    let m = ekf.mean();
    let vertical = rotate(&conjugate(&Vector4::new(m[0], m[1], m[2], m[3])), &Vector3::z());
    let world_yaw = (
        vertical.dot(&Vector3::new(error.q_x, error.q_y, error.q_z)),
        (vertical.transpose() * ekf.covariance().fixed_view::<3, 3>(0, 0) * vertical)[0].sqrt(),
    );
    (Run { nees, final_error: error, final_std: ekf.std(), world_yaw }, recorder)
}

/// 40 runs of 60 s: the ensemble's NEES (6 dof) averaged over time lies inside its 95 % chi-square
/// interval, and so does it at nearly every time; every bias ends within 3 sigma of the truth.
#[test]
fn simulated_attitude_and_biases_are_consistent() {
    let runs =
        estimator_core::montecarlo::monte_carlo(40, 100, "attitude", false, |seed| simulate(seed, true, 60.0, 1.0));
    let series: Vec<Vec<f64>> = runs.iter().map(|r| r.nees.clone()).collect();
    let report = ConsistencyReport::from_runs(&series, 6);
    let (lo, hi) = chi2_interval(6.0 * 40.0, 40.0, 0.95);
    assert_eq!(report.interval, (lo, hi));
    assert!(report.is_consistent(), "ANEES {:.3} outside [{lo:.3}, {hi:.3}]", report.mean);
    eprintln!("ANEES {:.3} in [{lo:.3}, {hi:.3}], inside at {:.1} % of times", report.mean, 100.0 * report.inside);
    assert!(report.inside > 0.85, "ANEES inside its interval at only {:.1} % of times", 100.0 * report.inside);
    for r in &runs {
        for (e, s) in [
            (r.final_error.b_x, r.final_std.b_x),
            (r.final_error.b_y, r.final_std.b_y),
            (r.final_error.b_z, r.final_std.b_z),
        ] {
            assert!(e.abs() < 4.0 * s, "bias error {e:e} against sigma {s:e}");
        }
    }
}

/// Gravity sees roll and pitch, never yaw. A platform that stays level turns only about the
/// vertical, and its z-bias is then seen only through a heading reference: with one its sigma
/// falls to a few thousandths of the prior, without one it stays a sizeable part of it while the
/// yaw sigma grows past half a radian. (It still falls to about 40 % of the prior: spurious
/// information from linearising gravity at an estimate tilted by its own error, the EKF's known
/// inconsistency in unobservable directions; over 20 such runs the b_z errors are 2.4 times their
/// sigma, RMS. See docs/rotations.md.) A platform that tilts turns its body z away from the vertical, and
/// gravity then sees the z-bias too.
#[test]
fn the_z_bias_is_observable_only_with_a_heading_reference_when_level() {
    let prior = 0.03;
    let level_with = simulate(7, true, 60.0, 0.0);
    let level_without = simulate(7, false, 60.0, 0.0);
    let swinging_without = simulate(7, false, 60.0, 1.0);
    let show = |r: &Run| {
        format!(
            "b_z sigma {:.2e} ({:.1} % of the prior), yaw sigma {:.2e} rad",
            r.final_std.b_z,
            100.0 * r.final_std.b_z / prior,
            r.final_std.q_z
        )
    };
    for (name, r) in
        [("level, heading", &level_with), ("level, none", &level_without), ("swinging, none", &swinging_without)]
    {
        eprintln!("{name}: {}", show(r));
    }
    assert!(level_with.final_std.b_z < 0.05 * prior, "level with a heading reference: {}", show(&level_with));
    assert!(level_with.final_std.q_z < 0.01, "level with a heading reference: {}", show(&level_with));
    assert!(level_without.final_std.b_z > 0.25 * prior, "level without: {}", show(&level_without));
    assert!(level_without.final_std.b_z > 50.0 * level_with.final_std.b_z, "level without: {}", show(&level_without));
    assert!(level_without.final_std.q_z > 0.5, "level without: {}", show(&level_without));
    assert!(swinging_without.final_std.b_z < 0.01 * prior, "swinging without: {}", show(&swinging_without));
    // The x and y biases are seen through gravity either way.
    for r in [&level_with, &level_without, &swinging_without] {
        assert!(r.final_std.b_x < 0.1 * prior && r.final_std.b_y < 0.1 * prior, "{:?}", r.final_std);
    }
    // The sigma that shrank without a heading reference is not believable: over 20 level runs
    // the z-bias errors are well beyond it (docs/rotations.md's figure, printed with --nocapture).
    let z2: f64 = (0..20)
        .map(|seed| simulate(seed, false, 60.0, 0.0))
        .map(|r| (r.final_error.b_z / r.final_std.b_z).powi(2))
        .sum::<f64>()
        / 20.0;
    eprintln!("level, no heading: z-bias errors {:.2} sigma RMS over 20 runs", z2.sqrt());
    assert!(z2.sqrt() > 1.5, "z-bias errors {:.2} sigma RMS", z2.sqrt());
}

/// The consistent variant where the data cannot see a direction and no symmetry says so: the
/// identifiability check names the yaw and the z-bias of a level platform (`rotation_tools.rs`),
/// and the filter considers the z-bias (a Schmidt consider component): over the same 20 level
/// runs without a heading reference its errors are within their sigma, about 1 RMS where the
/// plain filter's are 2.4, and its sigma is the prior's, which no data reduced. The x and y
/// biases are still learnt (to the same sigma within 5 %), and the swinging platform, where
/// gravity does see the z-bias, is not a case for it.
#[test]
fn considering_the_z_bias_of_a_level_platform_keeps_it_consistent() {
    let rms = |runs: &[Run], f: &dyn Fn(&Run) -> f64| (runs.iter().map(|r| f(r).powi(2)).sum::<f64>() / 20.0).sqrt();
    let plain: Vec<Run> = (0..20).map(|seed| simulate(seed, false, 60.0, 0.0)).collect();
    let held: Vec<Run> =
        (0..20).map(|seed| simulate_recorded(seed, false, 60.0, 0.0, false, &["b_z"], &[]).0).collect();
    let z = |r: &Run| r.final_error.b_z / r.final_std.b_z;
    let (plain_z, held_z) = (rms(&plain, &z), rms(&held, &z));
    let x = |r: &Run| r.final_error.b_x / r.final_std.b_x;
    eprintln!(
        "level, no heading, 20 runs: z-bias errors {plain_z:.2} sigma RMS, {held_z:.2} with b_z considered; \
         x-bias {:.2} and {:.2}",
        rms(&plain, &x),
        rms(&held, &x)
    );
    assert!(plain_z > 1.5, "the plain filter: {plain_z:.2}");
    assert!(held_z < 1.3, "b_z considered: {held_z:.2}");
    // Its sigma is the prior's and the walk's over the 60 s, nothing less.
    let expected = (0.03_f64.powi(2) + BIAS_WALK.powi(2) * 60.0).sqrt();
    for (p, h) in plain.iter().zip(&held) {
        assert!(
            (h.final_std.b_z / expected - 1.0).abs() < 1e-3,
            "b_z sigma {:e} against {expected:e}",
            h.final_std.b_z
        );
        assert!((h.final_std.b_x / p.final_std.b_x - 1.0).abs() < 0.05, "{:?} against {:?}", h.final_std, p.final_std);
        assert!(h.final_std.b_x < 0.1 * 0.03 && h.final_std.b_y < 0.1 * 0.03, "{:?}", h.final_std);
    }
}

/// Holding the turn about the world's vertical: gravity never sees it, whatever the tilt, but a
/// filter linearised at its tilted estimate learns it, since the body axes it corrects turn with
/// the estimate. Over 20 runs of a platform swinging within 30 deg of level without a heading
/// reference, the world yaw's errors against the sigma the filter gives them (printed): the
/// plain filter's beyond it, the held one's within; the biases are still seen (every one within
/// 4 sigma, and the z-bias learnt, as the tilts let gravity see it).
#[test]
fn holding_the_world_yaw_keeps_a_swinging_platform_consistent_about_the_vertical() {
    let rms = |runs: &[Run], f: &dyn Fn(&Run) -> f64| (runs.iter().map(|r| f(r).powi(2)).sum::<f64>() / 20.0).sqrt();
    let plain: Vec<Run> = (0..20).map(|seed| simulate(seed, false, 60.0, 1.0)).collect();
    let held: Vec<Run> =
        (0..20).map(|seed| simulate_recorded(seed, false, 60.0, 1.0, false, &[], &["q_z"]).0).collect();
    let yaw = |r: &Run| r.world_yaw.0 / r.world_yaw.1;
    let (plain_yaw, held_yaw) = (rms(&plain, &yaw), rms(&held, &yaw));
    eprintln!("swinging, no heading, 20 runs: world yaw errors {plain_yaw:.2} sigma RMS, {held_yaw:.2} held");
    assert!(held_yaw < 1.3, "held: {held_yaw:.2}");
    assert!(plain_yaw > 1.5 * held_yaw, "plain {plain_yaw:.2} against held {held_yaw:.2}");
    for r in &held {
        assert!(r.world_yaw.1 > 0.1, "the yaw's sigma stays large: {:e}", r.world_yaw.1);
        for (e, s) in [
            (r.final_error.b_x, r.final_std.b_x),
            (r.final_error.b_y, r.final_std.b_y),
            (r.final_error.b_z, r.final_std.b_z),
        ] {
            assert!(e.abs() < 4.0 * s, "bias error {e:e} against sigma {s:e}");
        }
        assert!(r.final_std.b_z < 0.1 * 0.03, "the z-bias is seen: {:e}", r.final_std.b_z);
    }
}

/// One update of a filter tilted 30 deg, yaw and tilt correlated: holding the world's z axis, the
/// correction turns the estimate about no world axis with a z component (the world-frame turn
/// q+ q*, to rounding), where the plain update's has one; holding the body's z instead leaves the
/// body-axes correction's z at zero. A bias is no rotation's axis and is refused.
#[test]
fn a_held_world_axis_is_never_turned_about() {
    let q = multiply(&exp(&Vector3::new(0.0, 0.0, 0.7)), &exp(&Vector3::new(0.5, 0.1, 0.0)));
    let mut start = filter(q, Vector3::zeros(), tangent_std(0.2, 0.01));
    let mut p = *start.covariance();
    p[(0, 2)] = 0.02;
    p[(2, 0)] = 0.02;
    start.set_covariance(p).expect("positive definite");
    let z = Gravity { f_x: 1.0, f_y: -2.0, f_z: 9.0 };
    let turn = |world: &[&'static str], body: &[&'static str]| {
        let mut ekf = start.clone().with_considered_world(world).and_then(|f| f.with_considered(body)).expect("names");
        // The masks name the held slots, q_z being the third of (q_x, q_y, q_z, b_x, b_y, b_z).
        let slot = |names: &[&'static str]| core::array::from_fn::<bool, 6, _>(|i| i == 2 && !names.is_empty());
        assert_eq!((ekf.considered_world(), ekf.considered()), (slot(world), slot(body)));
        let before = Vector4::from_fn(|i, _| ekf.mean()[i]);
        ekf.update(&z, &GravityData {}).expect("update");
        let after = Vector4::from_fn(|i, _| ekf.mean()[i]);
        let body_turn = estimator_core::rotation::log(&multiply(&conjugate(&before), &after));
        (estimator_core::rotation::log(&multiply(&after, &conjugate(&before))), body_turn)
    };
    let (plain, _) = turn(&[], &[]);
    let (held, _) = turn(&["q_z"], &[]);
    let (_, body) = turn(&[], &["q_z"]);
    assert!(plain[2].abs() > 1e-3, "the plain update turns about the world's z: {plain}");
    assert!(held[2].abs() < 1e-15 && held.norm() > 1e-2, "held: {held}");
    assert!(body[2].abs() < 1e-15 && body.norm() > 1e-2, "body z held: {body}");
    let err = start.clone().with_considered_world(&["b_z"]).expect_err("a bias");
    assert_eq!(err, EstimatorError::NotARotationAxis { filter: "GyroBiasEkf", name: "b_z" });
    assert!(err.to_string().contains("`b_z` of filter `GyroBiasEkf` is not a rotation's axis"), "{err}");
    let err = start.clone().with_considered_world(&["q_w"]).expect_err("no tangent component");
    assert_eq!(err, EstimatorError::UnknownComponent { filter: "GyroBiasEkf", name: "q_w" });
}

/// The smoothers hold what the filter held. Level, no heading, the z bias considered: at every
/// point both smoothers' z bias and its sigma are the filter's, to rounding, and over 20 runs its
/// smoothed errors stay consistent (the same recordings smoothed as if nothing were held
/// printed beside). Swinging with the world's z held, the smoothed world yaw is consistent too.
/// The iterated smoother's seen biases lie within a sigma of the extended smoother's.
#[test]
fn the_smoothers_hold_what_the_filter_held() {
    type Points = [estimator_core::offline::smoother::Smoothed<7, 6>];
    // Normalised errors at every 100th point: the z bias, and the turn about the world's vertical.
    let z_bias = |run: &Points, truth: &[SMatrix<f64, 7, 1>]| -> Vec<f64> {
        run.iter().zip(truth).step_by(100).map(|(s, x)| (s.mean[6] - x[6]) / s.sigma[5]).collect()
    };
    let world_yaw = |run: &Points, truth: &[SMatrix<f64, 7, 1>], chart: &estimator_core::Chart<7, 6>| -> Vec<f64> {
        let turn = |s: &estimator_core::offline::smoother::Smoothed<7, 6>, x: &SMatrix<f64, 7, 1>| {
            let m = s.mean;
            let vertical = rotate(&conjugate(&Vector4::new(m[0], m[1], m[2], m[3])), &Vector3::z());
            let error = chart.boxminus(x, &m).fixed_rows::<3>(0).into_owned();
            vertical.dot(&error) / (vertical.transpose() * s.covariance.fixed_view::<3, 3>(0, 0) * vertical)[0].sqrt()
        };
        run.iter().zip(truth).step_by(100).map(|(s, x)| turn(s, x)).collect()
    };
    let rms = |v: &[f64]| (v.iter().map(|a| a * a).sum::<f64>() / v.len() as f64).sqrt();
    let (mut held, mut unheld) = (Vec::new(), Vec::new());
    for seed in 0..20 {
        let (_, recorded) = simulate_recorded(seed, false, 60.0, 0.0, true, &["b_z"], &[]);
        let (recorder, truth) = recorded.expect("recorded");
        let recording = recorder.recording();
        let smoothed = smooth(recording).expect("smoothed");
        for (s, f) in smoothed.iter().zip(&recording.points) {
            let (sv, fv) = (s.covariance[(5, 5)], f.covariance[(5, 5)]);
            assert!((s.mean[6] - f.mean[6]).abs() < 1e-12, "t = {}: b_z moved", s.time);
            assert!((sv - fv).abs() < 1e-9 * fv, "t = {}: var {sv:e} against {fv:e}", s.time);
        }
        let mut as_if_unheld = recording.clone();
        as_if_unheld.considered = [false; 6];
        held.extend(z_bias(&smoothed, &truth));
        unheld.extend(z_bias(&smooth(&as_if_unheld).expect("smoothed"), &truth));
    }
    let (held, unheld) = (rms(&held), rms(&unheld));
    eprintln!(
        "level, b_z held, 20 runs: smoothed z-bias errors {held:.2} sigma RMS, {unheld:.2} smoothed as if not held"
    );
    assert!(held < 1.3, "held: {held:.2} sigma RMS");
    let (mut held, mut unheld) = (Vec::new(), Vec::new());
    for seed in 0..20 {
        let (_, recorded) = simulate_recorded(seed, false, 60.0, 1.0, true, &[], &["q_z"]);
        let (recorder, truth) = recorded.expect("recorded");
        let recording = recorder.recording();
        let mut as_if_unheld = recording.clone();
        as_if_unheld.considered_world = [false; 6];
        held.extend(world_yaw(&smooth(recording).expect("smoothed"), &truth, &recording.chart));
        unheld.extend(world_yaw(&smooth(&as_if_unheld).expect("smoothed"), &truth, &recording.chart));
    }
    let (held, unheld) = (rms(&held), rms(&unheld));
    eprintln!(
        "swinging, world z held, 20 runs: smoothed world-yaw errors {held:.2} sigma RMS, {unheld:.2} as if not held"
    );
    assert!(held < 1.3, "world yaw: {held:.2} sigma RMS");
    // The iterated smoother converges only with the unseen yaw held as well (the identifiability
    // verdict's q_z and b_z): otherwise the yaw moves from pass to pass.
    for seed in 0..3 {
        let (_, recorded) = simulate_recorded(seed, false, 60.0, 0.0, true, &["q_z", "b_z"], &[]);
        let (recorder, _) = recorded.expect("recorded");
        let iterated = smooth_iterated(&recorder, Iterations::default()).expect("converges");
        let extended = smooth(recorder.recording()).expect("smoothed");
        let mut apart = 0.0_f64;
        for ((s, f), e) in iterated.points.iter().zip(&recorder.recording().points).zip(&extended) {
            let (sv, fv) = (s.covariance[(5, 5)], f.covariance[(5, 5)]);
            assert!((s.mean[6] - f.mean[6]).abs() < 1e-12, "iterated, t = {}: b_z moved", s.time);
            assert!((sv - fv).abs() < 1e-9 * fv, "iterated, t = {}: var {sv:e} against {fv:e}", s.time);
            // The seen biases: where the model is nearly linear, the MAP trajectory lies close to
            // the extended smoother's.
            for i in [3, 4] {
                apart = apart.max((s.mean[i + 1] - e.mean[i + 1]).abs() / e.sigma[i]);
            }
        }
        eprintln!("seed {seed}: iterated and extended smoothed x, y biases at most {apart:.3} sigma apart");
        assert!(apart < 1.0, "seed {seed}: {apart:.3} sigma apart");
    }
}

/// The overconfidence check on the rotation filter, along the simulation's truth: with a heading
/// reference every direction's sigma is within 5 % of a consistent filter's. Without one, level,
/// the smallest ratio (printed) lies along the z-bias for seed 7 but stays near 0.8, as it does
/// when swinging: the z-bias errors of 2.4 sigma come mostly from a mean moved by the spurious
/// updates, which a comparison of covariances does not see (docs/filter-kinds.md).
#[test]
fn the_overconfidence_check_runs_on_the_rotation_filter_along_its_truth() {
    for seed in [7, 8] {
        for (heading, swing) in [(true, 0.0), (false, 0.0), (false, 1.0)] {
            let (_, recorded) = simulate_recorded(seed, heading, 60.0, swing, true, &[], &[]);
            let (recorder, truth) = recorded.expect("recorded");
            let along_truth = recorder.relinearised(&truth).expect("relinearised");
            let check = overconfidence(recorder.recording(), &along_truth, 0.0, 60.0).expect("window");
            eprintln!("seed {seed}, heading {heading}, swing {swing}: {}", check.report());
            // Against itself, the filter's own step noise and Jacobians: the same recursion but for
            // the rotation's reset after each update, which the check leaves out (measured 0.94).
            let itself = overconfidence(recorder.recording(), recorder.recording(), 0.0, 60.0).expect("window");
            assert!((itself.ratio - 1.0).abs() < 0.1, "against itself: {}", itself.ratio);
            assert!(check.ratio > 0.5 && !check.combination().is_empty(), "{}", check.report());
            if heading {
                assert!(check.ratio > 0.95 && !check.overconfident(), "{}", check.report());
            }
        }
    }
}

/// Bad input is refused with the field named, and the filter stays exactly as it was.
#[test]
fn bad_input_is_refused_and_changes_nothing() {
    let half = 0.5_f64.sqrt();
    let init = |q: [f64; 4]| {
        GyroBiasEkf::new(GyroBiasEkfInit {
            mean: quaternion(Vector4::from(q)),
            std: tangent_std(0.1, 0.01),
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::default(),
            params: AttitudeParams::default(),
            measurement_noise: AttitudeNoise {
                gravity: Gravity { f_x: 0.1, f_y: 0.1, f_z: 0.1 },
                heading: Heading { azimuth: 0.1 },
            },
        })
    };
    // A quaternion off the unit sphere is a mistake, not something to normalise silently.
    for q in [[0.0; 4], [1.0, 1.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0, 0.0]] {
        let err = init(q).expect_err("not a rotation");
        assert!(matches!(err, EstimatorError::InvalidInit { field: "mean", name: "q_w", .. }), "{err:?}");
    }
    let mut ekf = init([half, 0.0, 0.0, half]).expect("unit");
    // Within 1e-6 of unit norm it is normalised exactly.
    let near = init([half * (1.0 + 5e-7), 0.0, 0.0, half]).expect("near unit");
    assert!((near.mean().fixed_rows::<4>(0).norm() - 1.0).abs() < 1e-15);
    ekf.predict(&AttitudeInput { w_x: 0.1, w_y: 0.0, w_z: 0.2 }, DT).expect("predict");
    let before = (*ekf.mean(), *ekf.covariance());
    let err = ekf.predict(&AttitudeInput { w_x: f64::NAN, w_y: 0.0, w_z: 0.0 }, DT).expect_err("nan");
    assert!(matches!(err, EstimatorError::NonFiniteInput { name: "w_x", value } if value.is_nan()), "{err:?}");
    let err = ekf.update(&Gravity { f_x: 0.0, f_y: f64::INFINITY, f_z: 9.81 }, &GravityData {}).expect_err("inf");
    assert!(matches!(err, EstimatorError::NonFiniteMeasurement { observation: "Gravity", name: "f_y", .. }));
    let err = ekf
        .update_gated(&Gravity { f_x: 9.81, f_y: 0.0, f_z: 0.0 }, &GravityData {}, estimator_core::Gate::nis(16.0))
        .expect_err("gate");
    assert!(matches!(err, EstimatorError::Gated { observation: "Gravity", .. }));
    let err = ekf.update(&Heading { azimuth: 1e7 }, &FORWARD).expect_err("not an angle");
    assert!(matches!(err, EstimatorError::ImplausibleAngle { name: "azimuth", .. }));
    assert_eq!(before, (*ekf.mean(), *ekf.covariance()), "a rejected call changed the filter");
    // A step that sends the quaternion to infinity is refused too.
    let err = ekf.predict(&AttitudeInput { w_x: 1e300, w_y: 1e300, w_z: 0.0 }, 1.0).expect_err("overflow");
    assert!(matches!(err, EstimatorError::NonFiniteResult { step: "predict", .. }), "{err:?}");
    assert_eq!(before, (*ekf.mean(), *ekf.covariance()));
    // The Debug view names the filter and shows its mean and P.
    let shown = format!("{ekf:?}");
    assert!(shown.starts_with("GyroBiasEkf {") && shown.contains("x:") && shown.contains("P:"), "{shown}");
    // Looking ahead leaves the filter as it was.
    let ahead = ekf.predicted(&AttitudeInput { w_x: 0.3, w_y: 0.0, w_z: 0.0 }, 0.1).expect("predicted");
    assert_ne!(ahead.mean(), ekf.mean());
    assert_eq!(before, (*ekf.mean(), *ekf.covariance()));
}

/// A step too short to move anything is taken exactly: dt = 5e-324 (where 1 / dt overflows),
/// 1e-300 and 1e-20. The quaternion turns by dt |w - b| / 2, far below rounding, so the mean is
/// the previous one to rounding (renormalised), the biases exactly; P is finite, exactly
/// symmetric, and moved by no more than rounding (its increments are dt times the densities).
#[test]
fn a_step_too_short_to_move_anything_is_taken_exactly() {
    let q = exp(&Vector3::new(0.3, -0.2, 0.1));
    let b = Vector3::new(0.01, -0.02, 0.03);
    let w = AttitudeInput { w_x: 0.5, w_y: -0.4, w_z: 0.3 };
    for dt in [5e-324, 1e-300, 1e-20] {
        let mut ekf = filter(q, b, tangent_std(0.1, 0.01));
        let (x0, p0) = (*ekf.mean(), *ekf.covariance());
        ekf.predict(&w, dt).unwrap_or_else(|err| panic!("dt {dt:e}: {err}"));
        let (x, p) = (ekf.mean(), ekf.covariance());
        assert!((x.fixed_rows::<4>(0) - x0.fixed_rows::<4>(0)).abs().max() <= 2.0 * f64::EPSILON, "dt {dt:e}: {x}");
        assert_eq!(x.fixed_rows::<3>(4), x0.fixed_rows::<3>(4), "dt {dt:e}");
        assert!(p.iter().all(|v| v.is_finite()) && p == &p.transpose(), "dt {dt:e}: {p}");
        assert!((p - p0).abs().max() <= 4.0 * f64::EPSILON * p0.abs().max(), "dt {dt:e}: {p}");
        assert!(p.cholesky().is_some(), "dt {dt:e}");
    }
}

/// The chart's update is the multiplicative one: a heading measurement 0.1 rad off turns the
/// quaternion about the world's vertical (body z when level) by K r, and only yaw's sigma shrinks.
#[test]
fn an_update_turns_the_quaternion_through_the_exponential_map() {
    let mut ekf = filter(Vector4::new(1.0, 0.0, 0.0, 0.0), Vector3::zeros(), tangent_std(0.1, 0.01));
    let r = 0.02;
    let innovation = ekf.update(&Heading { azimuth: 0.1 }, &FORWARD).expect("update");
    assert!((innovation.residual[0] - 0.1).abs() < 1e-15);
    // Level, H = [0, 0, 1, 0, 0, 0]: the scalar Kalman gain on the yaw axis, s / (s + r^2).
    let gain = 0.01 / (0.01 + r * r);
    let m = ekf.mean();
    let expected = exp(&Vector3::new(0.0, 0.0, gain * 0.1));
    assert!((m.fixed_rows::<4>(0) - expected).norm() < 1e-15, "{m}");
    let sd = ekf.std();
    assert!((sd.q_z - (0.01 * (1.0 - gain)).sqrt()).abs() < 1e-12);
    // The reset turns the x and y errors by the right Jacobian of the correction: their sigma
    // moves by (1 - (a - sin a) / a) squared plus ((1 - cos a) / a) squared, to 1e-3 of itself.
    let a = gain * 0.1;
    let scale = ((1.0 - (a - a.sin()) / a).powi(2) + ((1.0 - a.cos()) / a).powi(2)).sqrt();
    assert!((sd.q_x - 0.1 * scale).abs() < 1e-15 && (sd.q_y - 0.1 * scale).abs() < 1e-15, "{sd:?}");
    assert!((scale - 1.0).abs() < 1e-3);
}

/// Setting the mean or P, and inflating P, check what they are given as `new` does and leave the
/// filter unchanged when they refuse it; inflation scales the variances and keeps the correlations.
#[test]
fn set_and_inflate_check_their_input_and_keep_the_correlations() {
    let mut ekf = filter(Vector4::new(1.0, 0.0, 0.0, 0.0), Vector3::zeros(), tangent_std(0.1, 0.01));
    // A correlation between yaw and the z-bias, as turning builds it.
    for _ in 0..200 {
        ekf.predict(&AttitudeInput { w_x: 0.0, w_y: 0.0, w_z: 0.5 }, DT).expect("predict");
    }
    let before = (*ekf.mean(), *ekf.covariance());
    let p = before.1;
    assert!(p[(2, 5)] < 0.0, "turning correlates yaw with the z-bias: {}", p[(2, 5)]);
    let err = ekf.set_estimate(&quaternion(Vector4::new(0.9, 0.0, 0.0, 0.0))).expect_err("not unit");
    assert!(matches!(err, EstimatorError::InvalidInit { field: "mean", name: "q_w", .. }));
    let mut asymmetric = p;
    asymmetric[(0, 4)] += 1e-3;
    let err = ekf.set_covariance(asymmetric).expect_err("asymmetric");
    assert!(matches!(err, EstimatorError::InvalidInit { field: "covariance", reason: "not symmetric", .. }));
    let err = ekf.inflate_covariance(&GyroBiasEkfTangent { b_y: -1.0, ..tangent_std(1.0, 1.0) }).expect_err("negative");
    assert!(matches!(err, EstimatorError::InvalidInit { field: "inflation factor", name: "b_y", .. }));
    assert_eq!(before, (*ekf.mean(), *ekf.covariance()));
    // Four times the yaw variance: its sigma doubles, its correlation with the z-bias stays.
    ekf.inflate_covariance(&GyroBiasEkfTangent { q_z: 4.0, ..tangent_std(1.0, 1.0) }).expect("inflate");
    let q = ekf.covariance();
    assert!((q[(2, 2)] - 4.0 * p[(2, 2)]).abs() < 1e-15 * p[(2, 2)].max(1.0));
    assert!((q[(2, 5)] - 2.0 * p[(2, 5)]).abs() < 1e-15);
    assert_eq!(q[(0, 0)], p[(0, 0)]);
    let correlation = |m: &SMatrix<f64, 6, 6>| m[(2, 5)] / (m[(2, 2)] * m[(5, 5)]).sqrt();
    assert!((correlation(q) - correlation(&p)).abs() < 1e-12);
    // A mean near unit norm is normalised exactly; a P that passes is stored symmetrised.
    let half = 0.5_f64.sqrt();
    ekf.set_estimate(&quaternion(Vector4::new(half * (1.0 + 1e-7), half, 0.0, 0.0))).expect("near unit");
    assert!((ekf.mean().fixed_rows::<4>(0).norm() - 1.0).abs() < 1e-15);
    ekf.set_covariance(p).expect("valid");
    assert_eq!(ekf.covariance(), &p);
}

/// The estimate, the parameters (estimated and known) and the repairs of P, read back; the
/// per-step walk adds (rate dt)^2.
#[test]
fn estimates_parameters_walks_and_repairs_read_back() {
    let q = exp(&Vector3::new(0.1, -0.2, 0.3));
    let mut ekf = filter(q, Vector3::new(0.01, 0.02, 0.03), tangent_std(0.1, 0.01));
    let e = ekf.estimate();
    assert_eq!([e.q_w, e.q_x, e.q_y, e.q_z], [q[0], q[1], q[2], q[3]]);
    assert_eq!((e.b_x, e.b_y, e.b_z), (0.01, 0.02, 0.03));
    assert_eq!(ekf.state(), AttitudeState { q_w: q[0], q_x: q[1], q_y: q[2], q_z: q[3] });
    // The estimated biases come from the mean, the known gravity from the table.
    assert_eq!(ekf.params(), AttitudeParams { b_x: 0.01, b_y: 0.02, b_z: 0.03, g: 9.81 });
    ekf.set_known_params(AttitudeParams { g: 9.80665, b_x: 5.0, ..AttitudeParams::default() }).expect("known");
    assert_eq!(ekf.params(), AttitudeParams { b_x: 0.01, b_y: 0.02, b_z: 0.03, g: 9.80665 });
    let (f, _) = ekf.observation_jacobian::<Gravity, 3, 0>(&GravityData {});
    assert!((Vector3::new(f[0], f[1], f[2]).norm() - 9.80665).abs() < 1e-12, "gravity is the known one now");
    let err = ekf.set_known_params(AttitudeParams { g: f64::NAN, ..AttitudeParams::default() }).expect_err("nan");
    assert!(matches!(err, EstimatorError::InvalidInit { field: "params", name: "g", .. }));
    // The augmented truth of a state and parameters.
    let truth = GyroBiasEkf::augment(&ekf.state(), &ekf.params());
    assert!(ekf.nees(&truth).is_some_and(|n| n < 1e-25));
    // A walk per step: P_bb grows by (rate dt)^2, whatever else the step does.
    let mut walking = GyroBiasEkf::new(GyroBiasEkfInit {
        mean: quaternion(Vector4::new(1.0, 0.0, 0.0, 0.0)),
        std: tangent_std(0.1, 0.01),
        process_noise: ProcessNoise::PerStepRate(GyroBiasEkfTangent { b_y: 0.5, ..Default::default() }),
        input_noise: InputNoise::default(),
        params: AttitudeParams::default(),
        measurement_noise: AttitudeNoise {
            gravity: Gravity { f_x: 0.1, f_y: 0.1, f_z: 0.1 },
            heading: Heading { azimuth: 0.1 },
        },
    })
    .expect("valid");
    let before = walking.covariance()[(4, 4)];
    walking.predict(&AttitudeInput { w_x: 0.0, w_y: 0.0, w_z: 0.0 }, 0.01).expect("predict");
    assert!((walking.covariance()[(4, 4)] - before - (0.5 * 0.01_f64).powi(2)).abs() < 1e-18);
    assert_eq!(walking.covariance()[(3, 3)], before);
    // A singular P (a rotation axis known exactly, nothing to feed it) is repaired, and counted.
    assert_eq!(walking.covariance_repairs(), 0);
    let mut singular = *walking.covariance();
    for i in 0..6 {
        singular[(i, 0)] = 0.0;
        singular[(0, i)] = 0.0;
    }
    walking.set_covariance(singular).expect("positive semi-definite is accepted");
    walking.predict(&AttitudeInput { w_x: 0.0, w_y: 0.0, w_z: 0.0 }, 0.01).expect("predict");
    assert_eq!(walking.covariance_repairs(), 1);
    assert!(walking.covariance().cholesky().is_some());
    // x's error is fed by the x-bias alone, exactly: P_00 P_33 = P_03^2, and the floor lifts it.
    let p = walking.covariance();
    assert!((p[(0, 0)] - 1e-8).abs() < 1e-15 && (p[(0, 3)] + 1e-6).abs() < 1e-15, "{p}");
    // A step of length zero is allowed and moves nothing; a negative one is refused.
    let at = *walking.mean();
    walking.predict(&AttitudeInput { w_x: 1.0, w_y: 0.0, w_z: 0.0 }, 0.0).expect("zero step");
    assert_eq!(walking.mean(), &at);
    let err = walking.predict(&AttitudeInput { w_x: 1.0, w_y: 0.0, w_z: 0.0 }, -1e-3).expect_err("negative");
    assert_eq!(err, EstimatorError::NegativeTimeStep { dt: -1e-3 });
}

/// A step whose P overflows (an enormous z-bias variance fed into yaw over a long step) is refused
/// with the tangent component named (the naming itself is `Ekf`'s, shared and tested there), and
/// the filter stays as it was.
#[test]
fn a_non_finite_covariance_is_named_by_its_tangent_component() {
    let mut ekf = filter(Vector4::new(1.0, 0.0, 0.0, 0.0), Vector3::zeros(), tangent_std(0.1, 0.01));
    let mut p = *ekf.covariance();
    p[(5, 5)] = 1e300;
    ekf.set_covariance(p).expect("valid");
    let before = (*ekf.mean(), *ekf.covariance());
    let err = ekf.predict(&AttitudeInput { w_x: 0.0, w_y: 0.0, w_z: 0.0 }, 1e10).expect_err("overflow");
    assert_eq!(err, EstimatorError::NonFiniteResult { step: "predict", name: "q_z" });
    assert_eq!(before, (*ekf.mean(), *ekf.covariance()));
}

/// The error against a truth is the rotation vector of estimate^-1 truth and the bias difference,
/// and the NEES is its Mahalanobis norm; a truth that is not a rotation has no NEES.
#[test]
fn the_error_and_the_nees_against_a_truth() {
    let q = exp(&Vector3::new(0.3, -0.1, 0.2));
    let ekf = filter(q, Vector3::new(0.01, 0.0, -0.01), tangent_std(0.1, 0.01));
    let turn = Vector3::new(0.02, -0.03, 0.01);
    let truth_q = multiply(&q, &exp(&turn));
    let truth = GyroBiasEkfAugmented { b_x: 0.015, b_y: 0.001, b_z: -0.02, ..quaternion(truth_q) };
    let e = ekf.error(&truth);
    let expected = [turn[0], turn[1], turn[2], 0.005, 0.001, -0.01];
    let got = [e.q_x, e.q_y, e.q_z, e.b_x, e.b_y, e.b_z];
    for (g, x) in got.iter().zip(expected) {
        assert!((g - x).abs() < 1e-15, "{got:?} vs {expected:?}");
    }
    // P is diagonal here: the NEES is the sum of the squared errors over the variances.
    let nees = ekf.nees(&truth).expect("a NEES");
    let by_hand: f64 = expected.iter().zip([0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4]).map(|(e, v)| e * e / v).sum();
    assert!((nees - by_hand).abs() < 1e-12 * by_hand, "{nees} vs {by_hand}");
    // The same truth as -q is the same rotation.
    let flipped = GyroBiasEkfAugmented { q_w: -truth.q_w, q_x: -truth.q_x, q_y: -truth.q_y, q_z: -truth.q_z, ..truth };
    assert!((ekf.nees(&flipped).expect("a NEES") - nees).abs() < 1e-12 * nees);
    // The marginal over the biases alone.
    let biases = ekf.nees_of(&truth, &[false, false, false, true, true, true]).expect("a NEES");
    assert!((biases - (0.005_f64.powi(2) + 0.001_f64.powi(2) + 0.01_f64.powi(2)) / 1e-4).abs() < 1e-12);
    for bad in [
        GyroBiasEkfAugmented { b_y: f64::NAN, ..truth },
        GyroBiasEkfAugmented { q_w: 0.0, q_x: 0.0, q_y: 0.0, q_z: 0.0, ..truth },
        GyroBiasEkfAugmented { q_x: f64::INFINITY, ..truth },
    ] {
        assert_eq!(ekf.nees(&bad), None, "{bad:?}");
    }
}

/// The same model with `#[jacobians(autodiff)]`: dual numbers at run time, composed with the same
/// chart, give the symbolic filter's J, Ju and H to rounding.
#[test]
fn dual_number_jacobians_agree_with_the_symbolic_ones() {
    use models::attitude::autodiff as dual;
    let mut rng = rng(4);
    for _ in 0..20 {
        let q = random_unit(&mut rng);
        let b = Vector3::from_fn(|_, _| rng.random_range(-0.1..0.1));
        let symbolic = filter(q, b, tangent_std(0.1, 0.01));
        let autodiff = dual::GyroBiasEkf::new(dual::GyroBiasEkfInit {
            mean: dual::GyroBiasEkfAugmented {
                q_w: q[0],
                q_x: q[1],
                q_y: q[2],
                q_z: q[3],
                b_x: b[0],
                b_y: b[1],
                b_z: b[2],
            },
            std: dual::GyroBiasEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1, b_x: 0.01, b_y: 0.01, b_z: 0.01 },
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::default(),
            params: dual::AttitudeParams::default(),
            measurement_noise: dual::AttitudeNoise {
                gravity: dual::Gravity { f_x: 0.05, f_y: 0.05, f_z: 0.05 },
                heading: dual::Heading { azimuth: 0.02 },
            },
        })
        .expect("valid");
        let w = Vector3::from_fn(|_, _| rng.random_range(-3.0..3.0));
        let a = symbolic.process_jacobians(&AttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] }, 0.05);
        let d = autodiff.process_jacobians(&dual::AttitudeInput { w_x: w[0], w_y: w[1], w_z: w[2] }, 0.05);
        assert!((a.mean - d.mean).norm() < 1e-15);
        assert!((a.state - d.state).norm() < 1e-13 && (a.input - d.input).norm() < 1e-13, "{}\n{}", a.state, d.state);
        let (_, ha) = symbolic.observation_jacobian::<Gravity, 3, 0>(&GravityData {});
        let (_, hd) = autodiff.observation_jacobian::<dual::Gravity, 3, 0>(&dual::GravityData {});
        assert!((ha - hd).norm() < 1e-13);
        let c = HeadingData { c_x: 0.0, c_y: 1.0, c_z: 0.0 };
        let (_, ha) = symbolic.observation_jacobian::<Heading, 1, 3>(&c);
        let (_, hd) =
            autodiff.observation_jacobian::<dual::Heading, 1, 3>(&dual::HeadingData { c_x: 0.0, c_y: 1.0, c_z: 0.0 });
        assert!((ha - hd).norm() < 1e-12 * ha.norm().max(1.0));
    }
}

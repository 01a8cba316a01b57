//! Every tool on the rotation filter, through the one filter trait: the attitude and gyro biases
//! of `models::attitude` (an error-state EKF, mean of 7 components on a tangent of 6) with delayed
//! heading fixes, recorded and smoothed, checked for identifiability, and replayed from CSV files.

use estimator_core::delayed::Delayed;
use estimator_core::nalgebra::{Vector3, Vector4};
use estimator_core::offline::identifiability::identifiability;
use estimator_core::offline::observability::gramian;
use estimator_core::offline::record::Recorder;
use estimator_core::offline::smoother::{Iterations, smooth, smooth_iterated};
use estimator_core::rotation::{exp, multiply};
use estimator_core::sim::rng;
use estimator_core::{InputNoise, KalmanFilter, NamedVector, ProcessNoise};
use estimator_replay::Replay;
use models::attitude::*;
use rand::Rng;
use rand::rngs::StdRng;
use rand_distr::StandardNormal;
use std::fmt::Write as _;

use crate::attitude_common::*;

/// The attitude filter of these tests: unbiased and 0.1 rad off at the start, as `simulate` puts it.
fn start(q: Vector4<f64>) -> GyroBiasEkf {
    filter(q, Vector3::zeros(), tangent_std(0.1, 0.03))
}

/// One simulated event: a gyro reading for the step from `t`, or a measurement at `t`.
#[derive(Clone, Copy)]
enum Event {
    Gyro(AttitudeInput),
    Gravity(Gravity),
    Heading(Heading),
}

struct Log {
    /// (time, event), in time order; a step's gyro reading comes first at its time.
    events: Vec<(f64, Event)>,
    /// The true attitude and biases at every step's end.
    truth: Vec<(f64, Vector4<f64>, Vector3<f64>)>,
    start: Vector4<f64>,
}

fn normal(rng: &mut StdRng) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// A swinging IMU with biases (0.02, -0.015, 0.075) rad/s: gyro at 200 Hz, gravity at 50 Hz and a
/// heading fix every second (when `heading`), the filter started 0.1 rad off in every axis.
fn simulate(seed: u64, seconds: f64, heading: bool) -> Log {
    let mut rng = rng(seed);
    let mut q = exp(&Vector3::new(0.1, -0.2, rng.random_range(-3.0..3.0)));
    let b = Vector3::new(0.02, -0.015, 0.075);
    let start = multiply(&q, &exp(&Vector3::new(0.1, -0.1, 0.1)));
    let (mut events, mut truth) = (Vec::new(), Vec::new());
    let steps = (seconds / DT) as usize;
    for k in 0..steps {
        let t = k as f64 * DT;
        let w = Vector3::new(0.8 * (1.1 * t).cos(), 0.6 * (0.7 * t).sin(), 0.5 * (0.23 * t).cos());
        let read =
            w + b + Vector3::new(normal(&mut rng), normal(&mut rng), normal(&mut rng)) * (GYRO_DENSITY / DT.sqrt());
        events.push((t, Event::Gyro(AttitudeInput { w_x: read[0], w_y: read[1], w_z: read[2] })));
        q = multiply(&q, &exp(&(w * DT)));
        let end = (k + 1) as f64 * DT;
        truth.push((end, q, b));
        if k % 4 == 3 {
            let f = measured_force(&q, &mut rng);
            let z = Gravity { f_x: f[0], f_y: f[1], f_z: f[2] };
            events.push((end, Event::Gravity(z)));
        }
        if heading && k % 200 == 199 {
            events.push((end, Event::Heading(Heading { azimuth: yaw(&q) + 0.02 * normal(&mut rng) })));
        }
    }
    Log { events, truth, start }
}

fn truth_of(q: &Vector4<f64>, b: &Vector3<f64>) -> GyroBiasEkfAugmented {
    GyroBiasEkfAugmented { b_x: b[0], b_y: b[1], b_z: b[2], ..quaternion(*q) }
}

/// Heading fixes that arrive 0.3 s late (after 60 gyro steps), fused by `Delayed` at their own
/// time, give the time-ordered run's mean and covariance to 1e-12. Gravity is left out: `Delayed`
/// takes one observation, and the run it must reproduce is then heading and gyro alone.
#[test]
fn delayed_heading_fixes_equal_the_time_ordered_run() {
    let log = simulate(3, 20.0, true);
    let mut ordered = start(log.start);
    let mut late = Delayed::new(start(log.start), 1.0, 400).expect("valid window");
    let mut pending: Vec<(f64, Heading)> = Vec::new();
    let mut fused = 0;
    for &(t, event) in &log.events {
        // A fix is delivered once the filter is 0.3 s past it.
        while let Some(&(at, z)) = pending.first() {
            if late.time() < at + 0.3 - 1e-9 {
                break;
            }
            late.update(&z, &FORWARD, at).expect("within the window");
            pending.remove(0);
            fused += 1;
        }
        match event {
            Event::Gyro(u) => {
                ordered.predict(&u, DT).expect("predict");
                late.predict(&u, DT).expect("predict");
                assert!((late.time() - (t + DT)).abs() < 1e-9);
            }
            Event::Heading(z) => {
                ordered.update(&z, &FORWARD).expect("heading");
                pending.push((t, z));
            }
            Event::Gravity(_) => {}
        }
    }
    assert!(fused >= 18, "{fused} late fixes fused");
    // The fixes of the last 0.3 s arrive after the log's end.
    for (at, z) in pending {
        late.update(&z, &FORWARD, at).expect("within the window");
    }
    let (a, b) = (ordered.mean(), late.filter().mean());
    let (pa, pb) = (ordered.covariance(), late.filter().covariance());
    assert!((a - b).amax() < 1e-12, "mean {a} vs {b}");
    assert!((pa - pb).amax() < 1e-12 * pa.amax(), "covariance differs by {:e}", (pa - pb).amax());
}

/// The recorder, the Gramian and the RTS smoother on the rotation filter (the correction taken on
/// the tangent space and applied through Exp): the Gramian sees all six degrees of freedom; at the
/// last point the smoother is the filter; elsewhere its sigmas are no larger than the
/// filter's; and the start, which the filter knew only from its prior, is known from the whole run
/// (the smoothed attitude and biases at t = 0 far closer to the truth than the prior, and within
/// 4 of their smoothed sigmas).
#[test]
fn the_smoother_runs_on_the_rotation_filter() {
    let log = simulate(5, 30.0, true);
    let mut recorder = Recorder::new(start(log.start));
    for &(_, event) in &log.events {
        match event {
            Event::Gyro(u) => recorder.predict(&u, DT).expect("predict"),
            Event::Gravity(z) => recorder.update(&z, &GravityData {}).map(|_| ()).expect("gravity"),
            Event::Heading(z) => recorder.update(&z, &FORWARD).map(|_| ()).expect("heading"),
        }
    }
    // The iterated smoother re-linearises on the same chart: it converges in a few passes, and its
    // start is checked with the extended smoother's below.
    let iterated = smooth_iterated(&recorder, Iterations::default()).expect("converges");
    assert!(iterated.passes <= 5, "{} passes", iterated.passes);
    let (ekf, recording) = recorder.finish();
    assert_eq!(recording.names, <GyroBiasEkfTangent as NamedVector<6>>::NAMES);
    // The Gramian over the same recording: with gravity and a heading reference, all six degrees
    // of freedom are seen, named as the tangent names them.
    let seen = gramian(&recording, 0.0, 30.0).expect("a window with points");
    assert_eq!(seen.names, <GyroBiasEkfTangent as NamedVector<6>>::NAMES);
    assert_eq!(seen.rank(), 6, "{}", seen.report());
    let smoothed = smooth(&recording).expect("smoothable");
    assert_eq!(smoothed.len(), recording.points.len());
    let last = smoothed.last().expect("points");
    assert_eq!(last.mean, *ekf.mean());
    assert_eq!(last.covariance, *ekf.covariance());
    for (s, p) in smoothed.iter().zip(&recording.points) {
        let (ss, sp) = (s.std(), p.covariance.diagonal().map(f64::sqrt));
        assert!(ss.iter().zip(sp.iter()).all(|(a, b)| *a <= b * (1.0 + 1e-9)), "t = {}: {ss} above {sp}", s.time);
        assert!((s.mean.fixed_rows::<4>(0).norm() - 1.0).abs() < 1e-12, "the smoothed quaternion stays unit");
    }
    // At t = 0 the truth is the first step's start: undo the first step's rotation.
    let (_, q1, b) = log.truth[0];
    let Event::Gyro(u) = log.events[0].1 else { panic!("the log starts with a gyro reading") };
    let w = Vector3::new(u.w_x, u.w_y, u.w_z) - b;
    let q0 = multiply(&q1, &exp(&(-w * DT)));
    let first = &smoothed[0];
    let mut at_start = start(log.start);
    at_start.set_estimate(&GyroBiasEkfAugmented::from_vector(&first.mean)).expect("a unit quaternion");
    let error = at_start.tangent_error(&truth_of(&q0, &b));
    let sigma = first.std();
    let prior_error = start(log.start).tangent_error(&truth_of(&q0, &b));
    for i in 0..6 {
        assert!(error[i].abs() < 4.0 * sigma[i], "component {i}: error {:e} against sigma {:e}", error[i], sigma[i]);
    }
    assert!(error.norm() < 0.1 * prior_error.norm(), "smoothed start {error} against the prior's {prior_error}");
    // The iterated start: a unit quaternion, as near the truth, and its sigmas the extended ones
    // to within 5 % (they differ by up to 3.4 %: the filter linearised the start at its prior);
    // its move from the extended start inside one sigma (up to 0.49).
    let it = &iterated.points[0];
    assert!((it.mean.fixed_rows::<4>(0).norm() - 1.0).abs() < 1e-12);
    at_start.set_estimate(&GyroBiasEkfAugmented::from_vector(&it.mean)).expect("a unit quaternion");
    let iterated_error = at_start.tangent_error(&truth_of(&q0, &b));
    let moved = at_start.tangent_error(&GyroBiasEkfAugmented::from_vector(&first.mean));
    for i in 0..6 {
        assert!(
            iterated_error[i].abs() < 4.0 * it.sigma[i],
            "component {i}: {:e} against {:e}",
            iterated_error[i],
            it.sigma[i]
        );
        assert!(
            (it.sigma[i] / sigma[i] - 1.0).abs() < 0.05,
            "component {i}: sigma {:e} against {:e}",
            it.sigma[i],
            sigma[i]
        );
        assert!(moved[i].abs() < sigma[i], "component {i}: moved {:e} against sigma {:e}", moved[i], sigma[i]);
    }
}

/// Identifiability on the tangent space of the rotation filter: from exactly level, turning about
/// the vertical only, gravity cannot see the yaw nor the z-bias (both named, and nothing else);
/// swinging about every axis it sees the z-bias too, and only the yaw stays unseen (gravity never
/// sees a turn about itself).
#[test]
fn identifiability_names_the_yaw_and_the_vertical_bias_of_a_level_platform() {
    let level = start(Vector4::new(1.0, 0.0, 0.0, 0.0));
    let mut rng = rng(1);
    let turning = |rng: &mut StdRng| AttitudeInput { w_x: 0.0, w_y: 0.0, w_z: rng.random_range(-1.0..1.0) };
    let v = identifiability(&level, Gravity::observed(), turning, |_| GravityData {}, 50, 0.01, 1, 0.0, &mut rng);
    assert_eq!(v.rank, 4, "{}", v.verdict());
    let verdict = v.verdict();
    assert!(verdict.contains("q_z") && verdict.contains("b_z"), "{verdict}");
    for seen in ["q_x", "q_y", "b_x", "b_y"] {
        assert!(!verdict.contains(seen), "{seen} named in {verdict}");
    }
    // Each is unseen by itself, whatever basis of the plane the directions are: the names to consider.
    assert_eq!(v.unseen_components(), ["q_z", "b_z"], "{verdict}");
    assert!(verdict.contains("consider them (`with_considered(&[\"q_z\", \"b_z\"])`)"), "{verdict}");
    let swinging = |rng: &mut StdRng| AttitudeInput {
        w_x: rng.random_range(-1.0..1.0),
        w_y: rng.random_range(-1.0..1.0),
        w_z: rng.random_range(-1.0..1.0),
    };
    let v = identifiability(&level, Gravity::observed(), swinging, |_| GravityData {}, 50, 0.01, 3, 0.5, &mut rng);
    assert_eq!(v.rank, 5, "{}", v.verdict());
    assert_eq!(v.verdict().matches("not identifiable from these outputs").count(), 1, "{}", v.verdict());
    assert!(v.verdict().contains("q_z: not identifiable"), "{}", v.verdict());
    // The turn about the vertical is not one body axis at a tilted point (the verdict names its
    // largest part), so no component is unseen by itself and none is to be considered.
    assert!(v.unseen_components().is_empty(), "{}", v.verdict());
    assert!(!v.verdict().contains("consider"), "{}", v.verdict());
}

fn write(dir: &std::path::Path, name: &str, text: &str) -> std::path::PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).expect("writable");
    path
}

/// The rotation filter replayed from CSV files (the gyro as inputs, gravity and heading as
/// observations, the true quaternion and biases as truth): the replay's final mean is the one the
/// filter reaches driven by hand over the same events; its estimates file has a sigma per degree
/// of freedom; the truth is scored on all six degrees of freedom and the errors are believable.
#[test]
fn the_rotation_filter_replays_from_csv() {
    let log = simulate(9, 30.0, true);
    let dir = tempfile::tempdir().expect("temporary folder");
    let (mut inputs, mut gravity, mut heading) =
        ("time,w_x,w_y,w_z\n".to_string(), "time,f_x,f_y,f_z\n".to_string(), "time,azimuth,c_x,c_y,c_z\n".to_string());
    let mut by_hand = start(log.start);
    for &(t, event) in &log.events {
        match event {
            Event::Gyro(u) => {
                writeln!(inputs, "{t:.6},{:e},{:e},{:e}", u.w_x, u.w_y, u.w_z).unwrap();
            }
            Event::Gravity(z) => {
                writeln!(gravity, "{t:.6},{:e},{:e},{:e}", z.f_x, z.f_y, z.f_z).unwrap();
            }
            Event::Heading(z) => {
                writeln!(heading, "{t:.6},{:e},1,0,0", z.azimuth).unwrap();
            }
        }
    }
    let mut truth = "time,q_w,q_x,q_y,q_z,b_x,b_y,b_z\n".to_string();
    for (t, q, b) in log.truth.iter().step_by(20) {
        writeln!(truth, "{t:.6},{:e},{:e},{:e},{:e},{:e},{:e},{:e}", q[0], q[1], q[2], q[3], b[0], b[1], b[2]).unwrap();
    }
    let out = dir.path().join("out");
    let report = Replay::new(start(log.start))
        .inputs(write(dir.path(), "gyro.csv", &inputs))
        .and_then(|r| r.observation(Gravity::observed(), write(dir.path(), "gravity.csv", &gravity)))
        .and_then(|r| r.observation(Heading::observed(), write(dir.path(), "heading.csv", &heading)))
        .and_then(|r| r.truth(write(dir.path(), "truth.csv", &truth)))
        .and_then(|r| r.run_to(&out))
        .expect("the replay runs");
    // By hand: the replay predicts to each event's time from the last, under the input in force.
    // The written times are rounded to 1 us, so the steps are too.
    let mut now = 0.0;
    let mut command = AttitudeInput { w_x: 0.0, w_y: 0.0, w_z: 0.0 };
    for &(t, event) in &log.events {
        let t: f64 = format!("{t:.6}").parse().unwrap();
        if t > now {
            by_hand.predict(&command, t - now).expect("predict");
            now = t;
        }
        match event {
            Event::Gyro(u) => command = u,
            Event::Gravity(z) => by_hand.update(&z, &GravityData {}).map(|_| ()).expect("gravity"),
            Event::Heading(z) => by_hand.update(&z, &FORWARD).map(|_| ()).expect("heading"),
        }
    }
    // Bit for bit: no time passes between an input row and the measurements at its time, and
    // the replay leaves the filter as it is there, as the hand-driven loop does.
    let estimate: Vec<f64> = by_hand.mean().iter().copied().collect();
    assert_eq!(report.estimate, estimate, "replay against by hand");
    assert_eq!(report.sigma_names, <GyroBiasEkfTangent as NamedVector<6>>::NAMES.to_vec());
    let (b_z, sigma_b_z) = report.get("b_z").expect("b_z is estimated");
    assert!((b_z - 0.075).abs() < 4.0 * sigma_b_z, "b_z {b_z} +- {sigma_b_z}");
    let score = report.score.as_ref().expect("scored against the truth");
    assert_eq!(score.dof, 6, "the quaternion's three degrees of freedom and the three biases");
    assert!(score.nees_mean > 1.0 && score.nees_mean < 20.0, "mean NEES {}", score.nees_mean);
    let header = std::fs::read_to_string(out.join("estimates.csv")).expect("written");
    let header = header.lines().next().expect("a header");
    assert!(header.contains(",q_w,q_x,q_y,q_z,b_x,b_y,b_z,sigma_q_x,sigma_q_y,sigma_q_z,sigma_b_x,"), "{header}");
    assert_eq!(score.rotation_rmse.len(), 1);
    assert_eq!(score.rotation_rmse[0].0, "q");
    eprintln!("{report}");

    // The attitude error angle, scored at one truth row after the last event: the angle of
    // q_est^-1 q_true by hand, 2 atan2(|v|, |w|), with the sign of the truth's quaternion flipped
    // (the angle must not depend on it).
    let (t, q, b) = *log.truth.last().expect("a truth row");
    let t: f64 = format!("{:.6}", t + 0.01).parse().unwrap();
    let flipped = -q;
    let one = format!(
        "time,q_w,q_x,q_y,q_z,b_x,b_y,b_z\n{t:.6},{:e},{:e},{:e},{:e},{:e},{:e},{:e}\n",
        flipped[0], flipped[1], flipped[2], flipped[3], b[0], b[1], b[2]
    );
    let report = Replay::new(start(log.start))
        .inputs(dir.path().join("gyro.csv"))
        .and_then(|r| r.observation(Gravity::observed(), dir.path().join("gravity.csv")))
        .and_then(|r| r.observation(Heading::observed(), dir.path().join("heading.csv")))
        .and_then(|r| r.truth(write(dir.path(), "one.csv", &one)))
        .and_then(|r| r.run(None))
        .expect("the replay runs");
    let ahead = by_hand.predicted(&command, t - now).expect("look ahead");
    let e = ahead.estimate();
    let d = multiply(&Vector4::new(e.q_w, -e.q_x, -e.q_y, -e.q_z), &flipped);
    let angle = 2.0 * Vector3::new(d[1], d[2], d[3]).norm().atan2(d[0].abs());
    let score = report.score.as_ref().expect("scored");
    assert_eq!(score.count, 1);
    let (name, rmse) = score.rotation_rmse[0];
    assert_eq!(name, "q");
    assert!(angle > 1e-5, "a visible error: {angle}");
    assert!((rmse - angle).abs() < 1e-9 * angle, "replay {rmse} against by hand {angle}");
}

/// `retract` moves the mean through the chart (a rotation turned by Exp on the right, a plain
/// component added, an angle wrapped), keeps P, and refuses a result that is not finite, changing
/// nothing: on the rotation filter and on a plain one.
#[test]
fn retract_moves_the_mean_through_the_chart_and_refuses_non_finite_steps() {
    let mut ekf = start(Vector4::new(1.0, 0.0, 0.0, 0.0));
    let d = estimator_core::nalgebra::SVector::<f64, 6>::from_column_slice(&[0.0, 0.0, 0.3, 0.01, -0.02, 0.03]);
    let p = *ekf.covariance();
    ekf.retract(&d).expect("a finite step");
    let turned = exp(&Vector3::new(0.0, 0.0, 0.3));
    assert!((ekf.mean().fixed_rows::<4>(0) - turned).norm() < 1e-15, "{}", ekf.mean());
    assert_eq!((ekf.mean()[4], ekf.mean()[5], ekf.mean()[6]), (0.01, -0.02, 0.03));
    assert_eq!(*ekf.covariance(), p);
    let before = ekf.clone();
    let mut bad = d;
    bad[4] = f64::NAN;
    assert!(ekf.retract(&bad).is_err());
    assert_eq!(ekf.mean(), before.mean());

    use models::unicycle::*;
    let mut plain = BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: 1.0, y: 2.0, phi: 3.0, b: 0.0 },
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.1, b: 0.01 },
        process_noise: ProcessNoise::Density(BiasEkfAugmented::default()),
        input_noise: InputNoise::Density(UnicycleInput { v: 0.0, omega: 0.0 }),
        params: UnicycleParams::default(),
        measurement_noise: UnicycleNoise { range_bearing: RangeBearing { range: 0.1, bearing: 0.01 } },
    })
    .expect("valid");
    plain.retract(&estimator_core::nalgebra::Vector4::new(0.5, -0.5, 0.5, 0.001)).expect("finite");
    let m = plain.mean();
    assert_eq!((m[0], m[1], m[3]), (1.5, 1.5, 0.001));
    assert!((m[2] - (3.5 - 2.0 * std::f64::consts::PI)).abs() < 1e-15, "the heading wraps: {}", m[2]);
    let before = *plain.mean();
    assert!(plain.retract(&estimator_core::nalgebra::Vector4::new(f64::INFINITY, 0.0, 0.0, 0.0)).is_err());
    assert_eq!(*plain.mean(), before);
}

/// The batch fit on the rotation filter: the three gyro biases as constants of `AttitudeEkf`
/// (attitude only, the biases known to it), fitted to 10 s of the swinging IMU's gyro and gravity.
/// The likelihood is the filter's own (at the optimum, equal to the one summed from the same
/// filter's innovations run online with the fitted biases, to 1e-12); its gradient, through the
/// quaternion chart, agrees with central differences; each bias lies within 3 of its sigma of the
/// truth, and the sigmas are a small fraction of the biases.
#[test]
fn the_batch_fit_runs_on_the_rotation_filter() {
    use estimator_core::offline::batch::{Batch, Event as Logged};
    let log = simulate(9, 10.0, false);
    let filter = |b: [f64; 3]| {
        let q = log.start;
        AttitudeEkf::new(AttitudeEkfInit {
            mean: AttitudeEkfAugmented { q_w: q[0], q_x: q[1], q_y: q[2], q_z: q[3] },
            std: AttitudeEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1 },
            process_noise: ProcessNoise::default(),
            input_noise: InputNoise::Density(AttitudeInput { w_x: GYRO_DENSITY, w_y: GYRO_DENSITY, w_z: GYRO_DENSITY }),
            params: AttitudeParams { b_x: b[0], b_y: b[1], b_z: b[2], ..Default::default() },
            measurement_noise: AttitudeNoise {
                gravity: Gravity { f_x: 0.05, f_y: 0.05, f_z: 0.05 },
                heading: Heading { azimuth: 0.02 },
            },
        })
        .expect("valid init")
    };
    let events: Vec<Logged<AttitudeInput, Gravity, GravityData>> = log
        .events
        .iter()
        .filter_map(|&(_, e)| match e {
            Event::Gyro(u) => Some(Logged::Predict { input: u, dt: DT }),
            Event::Gravity(z) => Some(Logged::Update { z, data: GravityData {} }),
            Event::Heading(_) => None,
        })
        .collect();
    let batch = Batch::new(&filter([0.0; 3]), &events, &["b_x", "b_y", "b_z"]);
    let theta = [0.01, -0.01, 0.05];
    let (value, gradient) = batch.value_and_gradient(&theta).expect("runs");
    // The quaternion's RK4 stages and the gravity reading, generated, in dual numbers of the three
    // biases: the gradient of nested dual numbers through the model.
    let nested = filter([0.0; 3]).with_jacobians(estimator_core::Jacobians::Autodiff);
    let nested = Batch::new(&nested, &events, &["b_x", "b_y", "b_z"]);
    crate::offline::assert_same_gradient((value, &gradient), nested.value_and_gradient(&theta).expect("runs"));
    for i in 0..3 {
        let (mut up, mut down) = (theta, theta);
        up[i] += 1e-6;
        down[i] -= 1e-6;
        let nll = |t: &[f64; 3]| batch.negative_log_likelihood(t).expect("runs").0;
        let fd = (nll(&up) - nll(&down)) / 2e-6;
        assert!((gradient[i] - fd).abs() < 1e-5 * fd.abs().max(1.0), "b {i}: {} vs {fd}", gradient[i]);
    }
    assert!((value - batch.negative_log_likelihood(&theta).expect("runs").0).abs() < 1e-9 * value.abs());

    let fit = batch.solve(50).expect("converges");
    let truth = log.truth[0].2;
    let b: Vec<f64> = fit.estimates.iter().map(|e| e.value).collect();
    for (i, e) in fit.estimates.iter().enumerate() {
        assert!((e.value - truth[i]).abs() < 3.0 * e.sigma, "{e:?} against {}", truth[i]);
        assert!(e.sigma < 0.05 * truth.amax(), "{e:?}");
    }
    let mut online = filter([b[0], b[1], b[2]]);
    let mut expected = 0.0;
    for event in &events {
        match event {
            Logged::Predict { input, dt } => online.predict(input, *dt).expect("predict"),
            Logged::Update { z, data } => {
                let i = online.update(z, data).expect("gravity");
                expected += 0.5 * (i.covariance.determinant().ln() + i.nis + 3.0 * (2.0 * std::f64::consts::PI).ln());
            }
        }
    }
    assert!((fit.negative_log_likelihood - expected).abs() < 1e-12 * expected.abs(), "{fit:?} vs {expected}");
}

/// The unscented filter on the rotation filter (sigma points X (+) d through Exp, their spread
/// through Log): over 30 s of gravity and heading fixes, from 0.1 rad off, its final attitude and
/// biases are within 4 of its sigmas of the truth, and its sigmas within 10 % of the extended
/// filter's (the run is nearly linear once converged); the quaternion stays of unit norm.
#[test]
fn the_unscented_filter_runs_on_the_rotation_filter() {
    use estimator_core::FilterKind;
    let log = simulate(6, 30.0, true);
    let mut ekf = start(log.start);
    let mut ukf = start(log.start).with_kind(FilterKind::UNSCENTED).expect("valid");
    for &(_, event) in &log.events {
        for f in [&mut ekf, &mut ukf] {
            match event {
                Event::Gyro(u) => f.predict(&u, DT).expect("predict"),
                Event::Gravity(z) => f.update(&z, &GravityData {}).map(|_| ()).expect("gravity"),
                Event::Heading(z) => f.update(&z, &FORWARD).map(|_| ()).expect("heading"),
            }
        }
    }
    let &(_, q, b) = log.truth.last().expect("truth");
    let truth = truth_of(&q, &b);
    let (error, sigma, sigma_ekf) =
        (ukf.tangent_error(&truth), ukf.covariance().diagonal(), ekf.covariance().diagonal());
    for i in 0..6 {
        let s = sigma[i].sqrt();
        assert!(error[i].abs() < 4.0 * s, "component {i}: error {:e} against sigma {s:e}", error[i]);
        assert!(
            (s / sigma_ekf[i].sqrt() - 1.0).abs() < 0.1,
            "component {i}: sigma {s:e} against {:e}",
            sigma_ekf[i].sqrt()
        );
    }
    assert!((ukf.mean().fixed_rows::<4>(0).norm() - 1.0).abs() < 1e-12);
}

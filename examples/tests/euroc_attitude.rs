//! The attitude and gyro-bias EKF on the real EuRoC V1_02_medium flight, against the ground truth.
//! The bounds come from the data: the ground truth's b_w is itself an estimate, and how far the
//! gyro's own average over the second at rest before the flight lies from it is the measure of
//! its uncertainty used here.

use examples::attitude::{Settings, mean_finite, replay_log, run_ekf, stationary_average, write_log};
use examples::euroc::{self, late_bias};

/// Per axis, the distance between the gyro averaged at rest and the ground truth's first b_w: how
/// well the ground truth itself knows the bias (0.0005, 0.0005, 0.0020 rad/s).
fn truth_uncertainty(rec: &euroc::Recording) -> [f64; 3] {
    let rest = stationary_average(rec).bias[0];
    let first = rec.truth[0].bias;
    [0, 1, 2].map(|k| (rest[k] - first[k]).abs())
}

/// Each final bias (the mean over the last 10 s) lies within 2 sigma plus the ground truth's own
/// uncertainty of b_w, and its sigma has shrunk from the 0.05 rad/s prior by more than 50 times.
#[test]
fn the_gyro_biases_converge_to_the_ground_truth() {
    let rec = euroc::load().expect("the committed slice");
    let run = run_ekf(&rec, &Settings::default()).expect("the run");
    let u = truth_uncertainty(&rec);
    let end = rec.truth.last().expect("truth").bias;
    let bias = late_bias(&rec, &run.estimate, 10.0);
    let sd = run.bias_std.last().copied().expect("a run");
    for k in 0..3 {
        let bound = 2.0 * sd[k] + u[k];
        assert!((bias[k] - end[k]).abs() < bound, "axis {k}: {} vs b_w {} (bound {bound:e})", bias[k], end[k]);
        assert!(sd[k] < 0.05 / 50.0, "axis {k}: sigma {}", sd[k]);
    }
}

/// The attitude is better than what users of the field run on the same data (Mahony with a
/// heading reference at every sample, 200 times the EKF's) and than the lecture's offline
/// calibration (the gyro averaged at rest, then integrated); and the filter's sigma is believable:
/// the attitude's and the biases' NEES, averaged over the flight, lie within a factor of three of
/// their 3 degrees of freedom. (Not a chi-square test: successive samples of one flight are not
/// independent.)
#[test]
fn the_attitude_beats_the_baselines_with_a_believable_sigma() {
    let rec = euroc::load().expect("the committed slice");
    let run = run_ekf(&rec, &Settings::default()).expect("the run");
    let ekf = euroc::attitude_rmse(&rec, &run.estimate.t, &run.estimate.q);
    let mahony = euroc::mahony(&rec, 0.5, 0.05, Some(200.0));
    let mahony = euroc::attitude_rmse(&rec, &mahony.t, &mahony.q);
    let rest = stationary_average(&rec);
    let rest = euroc::attitude_rmse(&rec, &rest.t, &rest.q);
    assert!(ekf < 0.5 * mahony, "EKF {:.2} deg against Mahony {:.2} deg", ekf.to_degrees(), mahony.to_degrees());
    assert!(ekf < 0.75 * rest, "EKF {:.2} deg against the rest average {:.2} deg", ekf.to_degrees(), rest.to_degrees());
    for (name, nees) in [("attitude", &run.nees_attitude), ("bias", &run.nees_bias)] {
        let anees = mean_finite(nees);
        assert!((1.0..9.0).contains(&anees), "{name} ANEES {anees}");
    }
    assert_eq!(run.heading_updates, 84);
}

/// The IMU is mounted x up, so its x axis is the one gravity cannot see a rotation about. Without
/// the heading reference P says so: the x-bias sigma ends over 20 times what it is with it, while
/// a horizontal axis (y) is seen by gravity either way.
#[test]
fn without_a_heading_reference_p_shows_the_vertical_bias_unobservable() {
    let rec = euroc::load().expect("the committed slice");
    let with = run_ekf(&rec, &Settings::default()).expect("the run");
    let without = run_ekf(&rec, &Settings { heading_rate: None, ..Settings::default() }).expect("the run");
    assert_eq!(without.heading_updates, 0);
    let (a, b) = (with.bias_std.last().copied().expect("run"), without.bias_std.last().copied().expect("run"));
    assert!(b[0] > 20.0 * a[0], "x-bias sigma {:e} without against {:e} with", b[0], a[0]);
    assert!(b[1] < 2.0 * a[1], "y-bias sigma {:e} without against {:e} with", b[1], a[1]);
}

/// Without a heading reference, holding the turn about the world's vertical (gravity never sees
/// it) keeps the tilt better than with the plain filter (RMSE 1.81 against 2.55 deg) and the
/// attitude's ANEES a third of the plain filter's; the vertical bias still runs, by more than 5
/// of its sigmas (the target, every bias within 3 sigma of b_w, is not met by it).
#[test]
fn holding_the_world_yaw_keeps_the_tilt_without_a_heading_reference() {
    let rec = euroc::load().expect("the committed slice");
    let none = Settings { heading_rate: None, ..Settings::default() };
    let plain = run_ekf(&rec, &none).expect("the run");
    let held = run_ekf(&rec, &Settings { considered_world: &["q_z"], ..none }).expect("the run");
    let (plain_tilt, _) = euroc::rms_tilt_heading_deg(&rec, &plain.estimate);
    let (held_tilt, _) = euroc::rms_tilt_heading_deg(&rec, &held.estimate);
    assert!(held_tilt < 2.0 && plain_tilt > 2.4, "tilt {held_tilt:.2} deg held, {plain_tilt:.2} plain");
    let (a, b) = (mean_finite(&held.nees_attitude), mean_finite(&plain.nees_attitude));
    assert!(a < 0.5 * b, "attitude ANEES {a:.1} held, {b:.1} plain");
    let end = rec.truth.last().expect("truth").bias;
    let (bias, sd) = (late_bias(&rec, &held.estimate, 10.0), held.bias_std.last().copied().expect("a run"));
    assert!((bias[0] - end[0]).abs() > 5.0 * sd[0], "x-bias {:e} against b_w {:e}, sigma {:e}", bias[0], end[0], sd[0]);
}

/// A heading rate that is not a rate is refused before the run, not looped on.
#[test]
fn a_heading_rate_that_is_not_positive_is_refused() {
    let rec = euroc::load().expect("the committed slice");
    for rate in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let err = run_ekf(&rec, &Settings { heading_rate: Some(rate), ..Settings::default() }).expect_err("refused");
        assert!(matches!(err, estimator_core::EstimatorError::InvalidInit { field: "heading_rate", .. }), "{err:?}");
    }
}

/// The flight replayed through `estimator-replay` from the CSV files `write_log` writes (the gyro
/// as inputs, gravity and the heading reference as observations, the ground truth scored by the
/// replay) gives the EKF's own run: the same final mean bit for bit, attitude error RMS and mean NEES of the
/// attitude and of the biases, with and without the heading reference. The replay's attitude
/// error is the rotation angle, which the direct run computes by its own formula
/// (`euroc::rotation_angle_between`).
#[test]
fn the_flight_replayed_from_csv_files_is_the_ekfs_own_run() {
    let rec = euroc::load().expect("the committed slice");
    for settings in [Settings::default(), Settings { heading_rate: None, ..Settings::default() }] {
        let dir = tempfile::tempdir().expect("a temporary folder");
        write_log(&rec, &settings, dir.path()).expect("the log is written");
        let replayed = replay_log(&rec, &settings, dir.path()).expect("the replay runs");
        let direct = run_ekf(&rec, &settings).expect("the run");
        let rmse = euroc::attitude_rmse(&rec, &direct.estimate.t, &direct.estimate.q);
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * b.abs();
        assert!(close(replayed.attitude_rmse, rmse), "{} against {rmse}", replayed.attitude_rmse);
        let (a, b) = (mean_finite(&direct.nees_attitude), mean_finite(&direct.nees_bias));
        assert!(close(replayed.anees_attitude, a), "{} against {a}", replayed.anees_attitude);
        assert!(close(replayed.anees_bias, b), "{} against {b}", replayed.anees_bias);
        let (q, bias) = (direct.estimate.q.last().expect("a run"), direct.estimate.bias.last().expect("a run"));
        let last: Vec<f64> = q.iter().chain(bias).copied().collect();
        let gap = replayed.mean.iter().zip(&last).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
        assert!(gap == 0.0, "final mean {:?} against {last:?}", replayed.mean);
        assert_eq!(replayed.accepted, direct.gravity_updates + direct.heading_updates);
    }
}

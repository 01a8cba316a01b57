//! The lecture's cases and warnings, with fixed seeds: convergence, consistency, and what happens
//! where the system is over-confident, mis-tuned or not observable.

use examples::lecture::{Case, DRIFT_TRACKING, Scenario, Tuning, deg, run_case};
use examples::montecarlo::{CaseSummary, ensemble, report, unicycle_units};

const RUNS: usize = 24;

fn summary(scenario: fn(u64) -> Scenario, tuning: &Tuning, case: Case) -> CaseSummary {
    ensemble(scenario, tuning, &[case], RUNS, 500, "test", false).expect("finite runs").remove(0)
}

#[test]
fn simulator_is_deterministic_from_its_seed() {
    let (a, b, c) = (Scenario::lecture(3).simulate(), Scenario::lecture(3).simulate(), Scenario::lecture(4).simulate());
    assert_eq!(a.sim.inputs, b.sim.inputs);
    assert_eq!(a.measurements.len(), b.measurements.len());
    assert!(a.measurements.iter().zip(&b.measurements).all(|(m, n)| m.z == n.z && m.step == n.step));
    assert_ne!(a.sim.inputs, c.sim.inputs);
    // The truth follows the noiseless inputs: the stationary start stays put, and the gyro reads the bias.
    let stationary = (20.0 / a.sim.dt) as usize;
    assert_eq!(a.sim.truth[stationary].x, 0.0);
    assert!((a.sim.true_inputs[0].omega - deg(0.4)).abs() < 1e-15);
    // Landmarks drop in and out of view: not every lidar epoch sees every landmark.
    let epochs = a.measurements.last().map_or(0, |m| m.step) / 40;
    assert!(a.measurements.len() < epochs * 6 && a.measurements.len() > epochs);
}

#[test]
fn the_four_cases_on_the_default_scenario() {
    let data = Scenario::lecture(1).simulate();
    let tuning = Tuning::lecture();
    let run = |c| run_case(c, &data, &tuning).expect("finite run");
    let (simple, bias, offset, calibrated) =
        (run(Case::Simple), run(Case::Bias), run(Case::BiasOffset), run(Case::Calibrated));
    let b_true = deg(0.4);
    for r in [&bias, &offset] {
        let b = r.param("b").expect("b");
        assert!(b.sigma < deg(0.02), "{:?}: sigma of b {}", r.case, b.sigma.to_degrees());
        assert!((b.estimate - b_true).abs() < 3.0 * b.sigma, "{:?}: b {} +- {}", r.case, b.estimate, b.sigma);
        assert!(b.converged_at.is_some_and(|t| t < 60.0), "{:?}: b converged at {:?}", r.case, b.converged_at);
        assert!(r.position_rmse < 0.05, "{:?}: {}", r.case, r.position_rmse);
    }
    let d = offset.param("d").expect("d");
    assert!((d.estimate - 0.4).abs() < 3.0 * d.sigma && d.sigma < 0.02, "Lx {} +- {}", d.estimate, d.sigma);
    // Ignoring a 0.4 deg/s bias costs metres; the bias-aware filters stay at centimetres.
    assert!(simple.position_rmse > 20.0 * bias.position_rmse, "{} vs {}", simple.position_rmse, bias.position_rmse);
    assert!(simple.mean_nees() > 100.0, "the simple EKF's covariance lies: NEES {}", simple.mean_nees());
    // The calibration averages 4000 gyro samples of 1 deg/s noise: within 4 sigma = 0.063 deg/s.
    let b_cal = calibrated.param("b").expect("b").estimate;
    assert!((b_cal - b_true).abs() < 4.0 * deg(1.0) / 4000f64.sqrt(), "calibrated {}", b_cal.to_degrees());
    assert!(calibrated.position_rmse < 0.05);
}

#[test]
fn tuned_filters_are_inside_their_nees_and_nis_bounds() {
    let tuning = Tuning::lecture();
    for case in [Case::Bias, Case::BiasOffset, Case::Calibrated] {
        let s = summary(Scenario::lecture, &tuning, case);
        assert!(s.nees.is_consistent(), "{case:?}: ANEES {} outside {:?}", s.nees.mean, s.nees.interval);
        assert!(s.nees.inside > 0.6, "{case:?}: ANEES inside its bounds only {} of the time", s.nees.inside);
        let (lo, hi) = s.nis_interval;
        assert!(s.nis_mean >= lo && s.nis_mean <= hi, "{case:?}: ANIS {} outside {:?}", s.nis_mean, s.nis_interval);
        for p in &s.params {
            // The spread of the final errors matches the filter's own sigma within 30 %.
            assert!(
                (p.error_std / p.sigma_mean - 1.0).abs() < 0.3,
                "{case:?} {}: {} vs {}",
                p.name,
                p.error_std,
                p.sigma_mean
            );
            assert!(p.error_mean.abs() < 3.0 * p.sigma_mean / (RUNS as f64).sqrt() + 0.5 * p.sigma_mean);
            assert_eq!(p.converged, RUNS);
        }
    }
    let simple = summary(Scenario::lecture, &tuning, Case::Simple);
    assert!(!simple.nees.is_consistent() && simple.nees.mean > 100.0);
}

#[test]
fn overconfident_bias_prior_fails_to_track_the_bias() {
    let s = summary(Scenario::lecture, &Tuning { bias_std: 0.0, ..Tuning::lecture() }, Case::Bias);
    let b = &s.params[0];
    // p44(0) = 0: the filter trusts b = 0 and hardly moves; the whole 0.4 deg/s stays as error.
    assert!(b.error_mean < -deg(0.3), "final error {} deg/s", b.error_mean.to_degrees());
    assert!(b.error_mean.abs() > 20.0 * b.sigma_mean, "and it is confident about it");
    assert!(!s.nees.is_consistent() && s.nees.mean > 100.0);
}

#[test]
fn a_frozen_bias_model_fails_on_drift_where_a_random_walk_tracks_it() {
    let frozen = summary(Scenario::drifting, &Tuning { bias_drift: 0.0, ..Tuning::lecture() }, Case::Bias);
    let tracking = summary(Scenario::drifting, &Tuning { bias_drift: DRIFT_TRACKING, ..Tuning::lecture() }, Case::Bias);
    let (f, t) = (&frozen.params[0], &tracking.params[0]);
    assert!(f.error_mean.abs() > 10.0 * f.sigma_mean, "q44 = 0: error {} sigma {}", f.error_mean, f.sigma_mean);
    assert!(!frozen.nees.is_consistent());
    assert!(t.error_mean.abs() < t.sigma_mean, "q44 > 0: error {} sigma {}", t.error_mean, t.sigma_mean);
    assert!(t.error_std < 1.3 * t.sigma_mean);
    assert!(tracking.nees.is_consistent(), "ANEES {} outside {:?}", tracking.nees.mean, tracking.nees.interval);
}

#[test]
fn no_landmark_in_view_is_reported_as_not_observable() {
    let s = summary(Scenario::unobservable, &Tuning::lecture(), Case::Bias);
    let b = &s.params[0];
    assert!(b.not_observable() && !s.all_observable());
    assert!(b.sigma_mean > 0.9 * deg(1.0), "the bias's sigma barely moved: {}", b.sigma_mean.to_degrees());
    let text = report(&[s], &unicycle_units);
    assert!(text.contains("b: NOT OBSERVABLE"), "{text}");
    assert!(!text.contains("b: final error"), "no confident number is printed: {text}");
    // The observable case prints the estimate instead.
    let ok = summary(Scenario::lecture, &Tuning::lecture(), Case::Bias);
    assert!(ok.all_observable() && report(&[ok], &unicycle_units).contains("b: final error"));
}

#[test]
fn plots_are_written_with_labelled_axes() {
    let data = Scenario::lecture(2).simulate();
    let runs: Vec<_> = Case::ALL.iter().map(|&c| run_case(c, &data, &Tuning::lecture()).expect("finite")).collect();
    let dir = std::env::temp_dir().join(format!("lecture-plots-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let truth: Vec<(f64, f64)> = data.sim.truth.iter().map(|s| (s.x, s.y)).collect();
    examples::plot::trajectory(&dir.join("t.svg"), &truth, &runs, &data.scenario.landmarks).expect("plot");
    examples::plot::parameters(
        &dir.join("p.svg"),
        &runs,
        &[("b", "gyro bias b [deg/s]", 57.3), ("d", "lidar offset Lx [m]", 1.0)],
    )
    .expect("plot");
    examples::plot::consistency(&dir.join("c.svg"), &runs, 2).expect("plot");
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).expect("written");
    let (t, p, c) = (read("t.svg"), read("p.svg"), read("c.svg"));
    for label in ["x [m]", "y [m]", "truth", "landmarks", "2 EKF estimating b"] {
        assert!(t.contains(label), "trajectory lacks {label}");
    }
    for label in ["time [s]", "gyro bias b [deg/s]", "lidar offset Lx [m]", "+-2 sigma"] {
        assert!(p.contains(label), "parameters lack {label}");
    }
    for label in ["NEES", "NIS", "chi-square"] {
        assert!(c.contains(label), "consistency lacks {label}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn an_ensemble_of_several_cases_summarises_each_case_s_own_runs() {
    let tuning = Tuning::lecture();
    let cases = [Case::Simple, Case::Bias, Case::BiasOffset];
    let together = ensemble(Scenario::lecture, &tuning, &cases, 3, 40, "test", false).expect("finite runs");
    // Each case's summary is that of its runs made one seed after another.
    for (&case, summary) in cases.iter().zip(&together) {
        let runs: Vec<_> = (40..43)
            .map(|seed| run_case(case, &Scenario::lecture(seed).simulate(), &tuning).expect("finite"))
            .collect();
        let alone = examples::montecarlo::summarise(case, &runs);
        assert_eq!((summary.case, summary.runs, summary.dim), (case, 3, alone.dim));
        assert_eq!(summary.position_rmse, alone.position_rmse);
        assert_eq!(summary.nees.mean, alone.nees.mean);
        assert_eq!(summary.nis_mean, alone.nis_mean);
        assert_eq!(summary.params.len(), alone.params.len());
        for (p, q) in summary.params.iter().zip(&alone.params) {
            assert_eq!((p.name, p.error_mean, p.sigma_mean), (q.name, q.error_mean, q.sigma_mean));
        }
    }
    // The cases' state sizes tell their summaries apart.
    assert_eq!(together.iter().map(|s| s.dim).collect::<Vec<_>>(), [3, 4, 5]);
}

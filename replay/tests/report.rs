//! What a replay reports, checked against what it must be: the settings' bounds at their edges,
//! the report's accessors against its vectors, each line of the summary where its count is 0 and
//! where it is 1, the score in closed form (a filter that neither moves nor learns), and the run's
//! own rules (the largest gap, snapshots at event times, sub-steps, inputs that start late).

mod common;

use common::{dir, ekf, good_log, gyro_bias, replay, rewrite_lines};
use estimator_core::{InputNoise, KalmanFilter, ProcessNoise};
use estimator_replay::{LockoutSpan, Replay, ReplayError, Report, Settings, StreamReport};
use models::commanded::*;
use std::path::Path;

fn setting_error(s: Settings) -> Option<&'static str> {
    match s.validate() {
        Ok(()) => None,
        Err(ReplayError::Setting { setting, .. }) => Some(setting),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn each_setting_s_bound_is_where_its_message_says() {
    let d = Settings::default();
    let cases = [
        (Settings { gate_probability: Some(0.0), ..d }, Some("gate_probability")),
        (Settings { gate_probability: Some(1.0), ..d }, Some("gate_probability")),
        (Settings { gate_probability: Some(1e-300), ..d }, None),
        (Settings { gate_probability: Some(1.0 - 1e-16), ..d }, None),
        (Settings { max_gap: 0.0, ..d }, Some("max_gap")),
        (Settings { max_gap: 1e-300, ..d }, None),
        // Snapshots: at least 1e-6 s, and at most a million of them in one gap.
        (Settings { snapshot_period: Some(1e-6), max_gap: 1.0, ..d }, None),
        (Settings { snapshot_period: Some(0.5e-6), max_gap: 1.0, ..d }, Some("snapshot_period")),
        (Settings { snapshot_period: Some(1e-3), max_gap: 1e3, ..d }, None),
        (Settings { snapshot_period: Some(1e-3), max_gap: 1.001e3, ..d }, Some("max_gap")),
        // Sub-steps: positive, and at most 1e7 of them in one gap.
        (Settings { max_step: Some(1e-4), max_gap: 1e3, ..d }, None),
        (Settings { max_step: Some(1e-4), max_gap: 1.001e3, ..d }, Some("max_gap")),
        // Exactly at both bounds (1e-6 x 1e6 and 1e-7 x 1e7 are 1 in floating point too).
        (Settings { snapshot_period: Some(1.0), max_gap: 1e6, ..d }, None),
        (Settings { max_step: Some(1.0), max_gap: 1e7, ..d }, None),
        (Settings { max_step: Some(-1.0), ..d }, Some("max_step")),
        (Settings { max_step: Some(f64::INFINITY), ..d }, Some("max_step")),
    ];
    for (s, expected) in cases {
        assert_eq!(setting_error(s), expected, "{s:?}");
    }
    let lockout = |f: &dyn Fn(&mut estimator_replay::Lockout)| {
        let mut l = estimator_replay::Lockout::default();
        f(&mut l);
        setting_error(Settings { lockout: Some(l), ..d })
    };
    assert_eq!(lockout(&|l| l.after = 0.0), Some("lockout.after"));
    assert_eq!(lockout(&|l| l.after = f64::INFINITY), Some("lockout.after"));
    assert_eq!(lockout(&|l| l.after = 1e-300), None);
    assert_eq!(lockout(&|l| l.inflation = 1.0), None);
    assert_eq!(lockout(&|l| l.inflation = 1e6), None);
    assert_eq!(lockout(&|l| l.inflation = 0.999), Some("lockout.inflation"));
    assert_eq!(lockout(&|l| l.inflation = 1.000001e6), Some("lockout.inflation"));
    assert_eq!(lockout(&|l| l.evidence = 1), None);
    assert_eq!(lockout(&|l| l.evidence = 1000), None);
    assert_eq!(lockout(&|l| l.evidence = 0), Some("lockout.evidence"));
    assert_eq!(lockout(&|l| l.evidence = 1001), Some("lockout.evidence"));
    // The start: any finite time below 2^33 s.
    let max = estimator_replay::replay::MAX_TIME;
    assert_eq!(setting_error(Settings { start: Some(-max), ..d }), Some("start"));
    assert_eq!(setting_error(Settings { start: Some(max), ..d }), Some("start"));
    assert_eq!(setting_error(Settings { start: Some(max - 1.0), ..d }), None);
    assert_eq!(setting_error(Settings { start: Some(f64::NAN), ..d }), Some("start"));
}

/// The good log's report.
fn good() -> Report {
    let d = dir("report-good");
    good_log(&d);
    replay(&d, Settings::default()).expect("runs")
}

#[test]
fn the_report_s_accessors_read_its_vectors_by_name() {
    let r = good();
    assert_eq!(r.names, ["x", "y", "phi", "b"]);
    assert_eq!(r.sigma_names, r.names);
    // The robot drove 4.875 m: x is far from 0 and 1, and its sigma is its own.
    assert!((r.estimate[0] - 4.875).abs() < 0.1, "{:?}", r.estimate);
    assert_eq!(r.get("x"), Some((r.estimate[0], r.sigma[0])));
    assert_eq!(r.get("phi"), Some((r.estimate[2], r.sigma[2])));
    assert_eq!(r.sigma_of("y"), Some(r.sigma[1]));
    assert_eq!(r.sigma_of("b"), Some(r.sigma[3]));
    assert!(r.sigma.windows(2).all(|w| w[0] != w[1]), "distinct sigmas: {:?}", r.sigma);
    for name in ["", "q", "xa", "X"] {
        assert_eq!((r.get(name), r.sigma_of(name), r.robust_sigma_of(name), r.rmse(name)), (None, None, None, None));
    }
    // The robust sigma: the filter's times the health report's factor.
    let mut wide = r.clone();
    wide.health.robust_factor = 3.0;
    assert_eq!(wide.robust_sigma_of("x"), Some(3.0 * r.sigma[0]));
    // No truth: no RMSE.
    assert_eq!(r.rmse("x"), None);
    // The updates over every stream: accepted, gated, invalid.
    let stream = |accepted, gated, invalid| StreamReport { accepted, gated, invalid, ..StreamReport::default() };
    let mut two = r.clone();
    two.streams = vec![stream(1, 2, 3), stream(10, 20, 30)];
    assert_eq!(two.updates(), (11, 22, 33));
    assert_eq!(r.updates(), (20, 0, 0));
}

#[test]
fn each_line_of_the_summary_appears_where_its_count_is_not_zero() {
    let mut base = good();
    base.health.robust_factor = 1.05;
    base.streams[0].first_invalid = None;
    let text = base.to_string();
    for phrase in [
        "ignored ids",
        "unknown ids",
        "went back in time",
        "before the start",
        "comment lines",
        "first invalid",
        "no input row until",
        "not scored",
        "covariance repaired",
        "robust +-",
        "LOCKOUT",
    ] {
        assert!(!text.contains(phrase), "{phrase}: {text}");
    }
    assert!(text.contains("no truth: the sigmas above are the filter's own claim"), "{text}");
    assert!(text.contains("  no lockout\n"), "{text}");
    type Change = fn(&mut Report);
    let cases: [(Change, &str); 14] = [
        (|r| r.streams[0].ignored_keys = 1, ", 1 of ignored ids"),
        (|r| r.streams[0].unknown_keys = 1, ", 1 of unknown ids (e.g. [])"),
        (|r| r.streams[0].late = 1, ", 1 went back in time and were skipped\n"),
        (|r| r.streams[0].before_start = 1, ", 1 before the start skipped"),
        (|r| r.streams[0].comments = 1, ", 1 comment lines"),
        (|r| r.inputs_before_start = 1, "  1 input rows before the start skipped"),
        (|r| r.zero_input_until = Some(r.span.0 + 0.5), "no input row until +0.500 s"),
        (|r| r.inputs_late = 1, "  1 input rows went back in time and were skipped\n"),
        (|r| r.truth_late = 1, "  1 truth rows went back in time and were skipped\n"),
        (|r| r.input_comments = 1, "comment lines skipped: 1 in the inputs, 0 in the truth"),
        (|r| r.truth_comments = 1, "comment lines skipped: 0 in the inputs, 1 in the truth"),
        (|r| r.truth_before_start = 1, "  1 truth rows before the start not scored"),
        (|r| r.repairs = 1, "  covariance repaired 1 times"),
        (|r| r.health.robust_factor = 1.06, "(robust +- "),
    ];
    for (change, phrase) in cases {
        let mut r = base.clone();
        change(&mut r);
        let changed = r.to_string();
        assert!(changed.contains(phrase), "{phrase}: {changed}");
    }
    // A lockout that never ended: never recovered if candidates were tried, never ended if not.
    let lockout = |inflations| LockoutSpan {
        stream: "obs".into(),
        start: base.span.0 + 1.0,
        detected: base.span.0 + 2.0,
        inflations,
        refused: inflations,
        admitted: 0,
        jump: None,
        end: None,
    };
    for (inflations, phrase) in [(0, "NEVER ENDED"), (2, "NEVER RECOVERED")] {
        let mut r = base.clone();
        r.lockouts = vec![lockout(inflations)];
        let text = r.to_string();
        assert!(text.contains(phrase) && !text.contains("no lockout"), "{text}");
    }
}

/// The pose filter (the bias known: an estimated one would feed phi's variance) with no input
/// noise, driven by zero inputs and never updated: its mean and covariance never move, so its
/// errors against a truth are known in closed form.
fn frozen() -> PlainEkf {
    PlainEkf::new(PlainEkfInit {
        mean: PlainEkfAugmented { x: 0.0, y: 0.0, phi: 0.0 },
        std: PlainEkfAugmented { x: 0.1, y: 0.2, phi: 0.1 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(CommandedUnicycleInput { v: 0.0, omega: 0.0 }),
        params: CommandedUnicycleParams::default(),
        measurement_noise: CommandedUnicycleNoise { range_bearing: RangeBearing { range: 0.2, bearing: 0.1 } },
    })
    .expect("valid")
}

#[test]
fn the_score_of_a_frozen_filter_is_its_closed_form() {
    let d = dir("report-score");
    let inputs: String = (0..=10).map(|k| format!("{k}.0,0.0,0.0\n")).collect();
    std::fs::write(d.join("inputs.csv"), format!("time,v,omega\n{inputs}")).expect("write");
    // One measurement far beyond any gate, so that the stream exists and never moves the filter.
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n9.9,1000.0,0.0,5.0,0.0\n").expect("write");
    // Truth at 0.5, 1.5, ...: x = 0.1 j, y = 0.2, phi = 2 pi - 0.1 j (wrapped: an error of 0.1 j).
    let tau = std::f64::consts::TAU;
    let truth: String = (0..7).map(|j| format!("{}.5,{},0.2,{}\n", j, 0.1 * j as f64, tau - 0.1 * j as f64)).collect();
    std::fs::write(d.join("truth.csv"), format!("time,x,y,phi\n{truth}")).expect("write");
    let scored = |start| {
        Replay::new(frozen())
            .settings(Settings { start, gate_probability: Some(0.99), ..Settings::default() })
            .inputs(d.join("inputs.csv"))
            .and_then(|r| r.observation(RangeBearing::observed(), d.join("obs.csv")))
            .and_then(|r| r.truth(d.join("truth.csv")))
            .and_then(|r| r.run(None))
            .expect("runs")
    };
    let r = scored(None);
    assert_eq!(r.updates(), (0, 1, 0));
    assert_eq!(r.estimate, [0.0; 3]);
    let s = r.score.as_ref().expect("scored");
    assert_eq!((s.count, s.dof, s.nees_count, s.unscored), (7, 3, 7, 0));
    // Errors (-0.1 j, -0.2, 0.1 j) in sigmas (0.1, 0.2, 0.1): NEES j^2 + 1 + j^2 = 2 j^2 + 1, for
    // j = 0..6: 1, 3, 9, 19, 33, 51, 73.
    let nees: Vec<f64> = (0..7).map(|j| 2.0 * f64::from(j * j) + 1.0).collect();
    let mean = nees.iter().sum::<f64>() / 7.0;
    assert!((s.nees_mean - mean).abs() < 1e-9 * mean, "{} against {mean}", s.nees_mean);
    let (lo, hi) = s.nees_interval;
    assert!((lo - 0.2158).abs() < 1e-4 && (hi - 9.3484).abs() < 1e-4, "the 3-dof 95 % interval: {lo} {hi}");
    // Inside [0.216, 9.348]: 1, 3 and 9 (four above it).
    assert!((s.nees_inside - 3.0 / 7.0).abs() < 1e-12, "{}", s.nees_inside);
    // RMSE: x sqrt(mean (0.1 j)^2), y 0.2, phi as x (wrapped); no such component as b.
    let rms_j = (0.01 * 91.0 / 7.0_f64).sqrt();
    let rmse = [r.rmse("x"), r.rmse("y"), r.rmse("phi"), r.rmse("b")];
    assert!(rmse[0].is_some_and(|v| (v - rms_j).abs() < 1e-12), "{rmse:?}");
    assert!(rmse[1].is_some_and(|v| (v - 0.2).abs() < 1e-12), "{rmse:?}");
    assert!(rmse[2].is_some_and(|v| (v - rms_j).abs() < 1e-9), "{rmse:?}");
    assert_eq!(rmse[3], None);
    let text = r.to_string();
    assert!(text.contains(&format!("NEES (3 dof): mean {mean:.2}; 43 % of the rows inside")), "{text}");
    assert!(text.contains("  RMSE at 7 truth times: x ") && !text.contains("not scored"), "{text}");
    // The truth rows before a start at 2 s are counted, not scored.
    let late = scored(Some(2.0));
    assert_eq!((late.truth_before_start, late.score.as_ref().map(|s| s.count)), (2, Some(5)));
}

#[test]
fn a_gap_of_exactly_max_gap_is_allowed() {
    let d = dir("report-gap");
    good_log(&d);
    // Events every 0.25 s.
    assert!(replay(&d, Settings { max_gap: 0.25, ..Settings::default() }).is_ok());
    let e = replay(&d, Settings { max_gap: 0.2499, ..Settings::default() }).expect_err("too long");
    assert!(e.to_string().contains("longer than max_gap = 0.2499 s"), "{e}");
}

#[test]
fn snapshots_fall_on_event_times_too_and_sub_steps_are_the_filter_s() {
    let d = dir("report-snapshots");
    good_log(&d);
    let out = d.join("out");
    Replay::new(ekf())
        .settings(Settings { snapshot_period: Some(0.25), ..Settings::default() })
        .inputs(d.join("inputs.csv"))
        .and_then(|r| r.observation(RangeBearing::observed(), d.join("obs.csv")))
        .and_then(|r| r.run_to(&out))
        .expect("runs");
    let text = std::fs::read_to_string(out.join("estimates.csv")).expect("written");
    // Every grid time from the first event (0 s) up to the last (9.75 s), each an event time.
    let snapshots: Vec<f64> = text
        .lines()
        .filter(|l| l.split(',').nth(1) == Some("predict"))
        .map(|l| l.split(',').next().and_then(|t| t.parse().ok()).expect("time"))
        .collect();
    let grid: Vec<f64> = (0..39).map(|k| 0.25 * f64::from(k)).collect();
    assert_eq!(snapshots, grid);

    // Sub-steps of at most 0.1 s: the filter driven by hand in 3 steps of 0.25 / 3 per interval.
    let turning = dir("report-substeps");
    turning_log(&turning);
    let r = Replay::new(ekf())
        .settings(Settings { max_step: Some(0.1), ..Settings::default() })
        .inputs(turning.join("inputs.csv"))
        .and_then(|r| r.observation(RangeBearing::observed(), turning.join("obs.csv")))
        .and_then(|r| r.run(None))
        .expect("runs");
    let mut hand = ekf();
    let u = CommandedUnicycleInput { v: 0.5, omega: 0.4 };
    for _ in 0..7 {
        for _ in 0..3 {
            hand.predict(&u, 0.25 / 3.0).expect("predicts");
        }
    }
    hand.update(&RangeBearing { range: 4.2, bearing: 0.3 }, &RangeBearingData { xa: 5.0, ya: 0.0 }).expect("fuses");
    assert_eq!(r.estimate, hand.mean().iter().copied().collect::<Vec<_>>());
    assert_eq!(r.sigma, hand.covariance().diagonal().map(f64::sqrt).iter().copied().collect::<Vec<_>>());
}

#[test]
fn inputs_that_start_late_or_before_the_start_are_reported() {
    let d = dir("report-late-inputs");
    good_log(&d);
    let good = replay(&d, Settings::default()).expect("runs");
    assert_eq!((good.zero_input_until, good.inputs_before_start), (None, 0));
    // Inputs from 1 s on, measurements from 0.25 s: zero input until 1 s (0.75 s after the start).
    rewrite_lines(&d, "inputs.csv", |i, l| (i == 0 || i > 4).then(|| l.to_string()));
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!((r.zero_input_until, r.span.0, r.input_rows), (Some(1.0), 0.25, 36));
    assert!(r.to_string().contains("no input row until +0.750 s"), "{r}");
    // A start at 2 s: the inputs before it are counted, the last one held.
    good_log(&d);
    let r = replay(&d, Settings { start: Some(2.0), ..Settings::default() }).expect("runs");
    assert_eq!((r.inputs_before_start, r.input_rows, r.zero_input_until), (8, 32, None));
}

#[test]
fn a_failed_predict_names_the_input_row_in_force() {
    let d = dir("report-in-force");
    good_log(&d);
    // A speed that overflows the position at the next predict.
    rewrite_lines(&d, "inputs.csv", |i, l| Some(if i == 5 { l.replace(",0.5,", ",1e308,") } else { l.to_string() }));
    let e = replay(&d, Settings::default()).expect_err("overflows").to_string();
    assert!(e.contains("predict with the input of ") && e.contains("inputs.csv:6 in force"), "{e}");
}

/// The turning robot's log: inputs every 0.25 s to 1.75 s, a landmark sighting at 1.75 s.
fn turning_log(d: &Path) {
    let inputs: String = (0..8).map(|k| format!("{},0.5,0.4\n", 0.25 * f64::from(k))).collect();
    std::fs::write(d.join("inputs.csv"), format!("time,v,omega\n{inputs}")).expect("write");
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n1.75,4.2,0.3,5.0,0.0\n").expect("write");
}

#[test]
fn the_truth_is_scored_after_a_measurement_at_its_time_and_a_look_goes_on_from_the_last() {
    let d = dir("report-ties");
    turning_log(&d);
    // A truth row at 0.35 s between the snapshots at 0.3 and 0.4 s, and one at the sighting's
    // time: the first is the look from 0.25 s continued from the snapshot at 0.3 s, the second
    // the filter after the sighting.
    std::fs::write(d.join("truth.csv"), "time,x,y,phi\n0.35,0.0,0.0,0.0\n1.75,0.0,0.0,0.0\n").expect("write");
    let r = Replay::new(ekf())
        .settings(Settings { snapshot_period: Some(0.1), ..Settings::default() })
        .inputs(d.join("inputs.csv"))
        .and_then(|r| r.observation(RangeBearing::observed(), d.join("obs.csv")))
        .and_then(|r| r.truth(d.join("truth.csv")))
        .and_then(|r| r.run(None))
        .expect("runs");
    let u = CommandedUnicycleInput { v: 0.5, omega: 0.4 };
    let mut hand = ekf();
    hand.predict(&u, 0.25).expect("predicts");
    // The snapshot grid's third time, as the replay computes it (0.30000000000000004).
    let ts = 3.0 * 0.1;
    let mut look = hand.clone();
    look.predict(&u, ts - 0.25).expect("predicts");
    look.predict(&u, 0.35 - ts).expect("predicts");
    let mut direct = hand.clone();
    direct.predict(&u, 0.35 - 0.25).expect("predicts");
    assert_ne!(look.mean(), direct.mean(), "the two ways differ at rounding at least");
    assert_eq!(r.track[0].estimate, look.mean().iter().take(3).copied().collect::<Vec<_>>());
    for k in 2..8 {
        hand.predict(&u, 0.25 * f64::from(k) - 0.25 * f64::from(k - 1)).expect("predicts");
    }
    hand.update(&RangeBearing { range: 4.2, bearing: 0.3 }, &RangeBearingData { xa: 5.0, ya: 0.0 }).expect("fuses");
    assert_eq!(r.track[1].estimate, hand.mean().iter().take(3).copied().collect::<Vec<_>>());
}

#[test]
fn each_parameter_s_series_is_its_estimate_and_sigma_at_each_update() {
    let d = dir("report-params");
    good_log(&d);
    let out = d.join("out");
    let filter = BiasScaleEkf::new(BiasScaleEkfInit {
        mean: BiasScaleEkfAugmented { x: 0.0, y: 0.0, phi: 0.0, b: 0.0, s: 1.0 },
        std: BiasScaleEkfAugmented { x: 0.1, y: 0.1, phi: 0.1, b: 0.01, s: 0.05 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(CommandedUnicycleInput { v: 0.05, omega: 0.05 }),
        params: CommandedUnicycleParams::default(),
        measurement_noise: CommandedUnicycleNoise { range_bearing: RangeBearing { range: 0.2, bearing: 0.1 } },
    })
    .expect("valid");
    // A truth of the second parameter (and of x): its plot has the truth beside it.
    std::fs::write(d.join("truth.csv"), "time,x,s\n0.0,0.0,1.0\n5.0,2.5,1.0\n").expect("write");
    let r = Replay::new(filter)
        .inputs(d.join("inputs.csv"))
        .and_then(|r| r.observation(RangeBearing::observed(), d.join("obs.csv")))
        .and_then(|r| r.truth(d.join("truth.csv")))
        .and_then(|r| r.run_to(&out))
        .expect("runs");
    let names: Vec<&str> = r.parameters.iter().map(|p| p.name).collect();
    assert_eq!(names, ["b", "s"]);
    let svg = std::fs::read_to_string(out.join("parameters.svg")).expect("plotted");
    assert_eq!(svg.matches("truth").count(), 1, "one truth, s's");
    // The update rows of the estimates: time, then the mean (x, y, phi, b, s), then the sigmas.
    let text = std::fs::read_to_string(out.join("estimates.csv")).expect("written");
    let rows: Vec<Vec<f64>> = text
        .lines()
        .filter(|l| l.split(',').nth(1) == Some("update"))
        .map(|l| l.split(',').filter_map(|v| v.parse().ok()).collect())
        .collect();
    assert_eq!(rows.len(), 20);
    for (j, p) in r.parameters.iter().enumerate() {
        assert_eq!(p.times.len(), 20, "{}", p.name);
        for (i, row) in rows.iter().enumerate() {
            // The CSV has the row's time to 1e-6 and values to ten digits.
            let (t, value, sigma) = (row[0], row[4 + j], row[9 + j]);
            assert!((p.times[i] - t).abs() < 1e-6, "{} {i}: {} against {t}", p.name, p.times[i]);
            assert!(
                (p.values[i] - value).abs() <= 1e-9 * value.abs().max(1e-3),
                "{} {i}: {} against {value}",
                p.name,
                p.values[i]
            );
            assert!((p.sigmas[i] - sigma).abs() <= 1e-9 * sigma, "{} {i}: {} against {sigma}", p.name, p.sigmas[i]);
        }
    }
    assert_eq!(r.parameters[1].values.last(), Some(&r.estimate[4]));
    assert_eq!(r.parameters[1].sigmas.last(), Some(&r.sigma[4]));
}

#[test]
fn the_estimates_may_have_exactly_max_rows_rows() {
    let d = dir("report-rows");
    good_log(&d);
    let run = |max_rows: u64| {
        Replay::new(ekf())
            .settings(Settings { snapshot_period: Some(0.1), max_rows, ..Settings::default() })
            .inputs(d.join("inputs.csv"))
            .and_then(|r| r.observation(RangeBearing::observed(), d.join("obs.csv")))
            .and_then(|r| r.run_to(d.join("out")))
    };
    run(1_000_000).expect("runs");
    let rows = std::fs::read_to_string(d.join("out/estimates.csv")).expect("written").lines().count() as u64 - 1;
    assert!(run(rows).is_ok(), "{rows} rows within a limit of {rows}");
    let e = run(rows - 1).expect_err("one row too many").to_string();
    assert!(e.contains(&format!("the estimates would exceed {} rows", rows - 1)), "{e}");
}

/// The attitude filter with its biases known, no gyro noise and zero rates: its attitude and
/// covariance never move (a gravity reading far off is gated).
fn frozen_attitude() -> models::attitude::AttitudeEkf {
    use models::attitude::*;
    AttitudeEkf::new(AttitudeEkfInit {
        mean: AttitudeEkfAugmented { q_w: 1.0, ..Default::default() },
        std: AttitudeEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(AttitudeInput { w_x: 0.0, w_y: 0.0, w_z: 0.0 }),
        params: AttitudeParams::default(),
        measurement_noise: AttitudeNoise {
            gravity: Gravity { f_x: 0.1, f_y: 0.1, f_z: 0.1 },
            heading: Heading { azimuth: 0.05 },
        },
    })
    .expect("valid")
}

/// An IMU log at rest: zero rates every second to 10 s, one gravity reading upside down at 10 s.
fn resting_imu(d: &Path) {
    let inputs: String = (0..=10).map(|k| format!("{k}.0,0.0,0.0,0.0\n")).collect();
    std::fs::write(d.join("inputs.csv"), format!("time,w_x,w_y,w_z\n{inputs}")).expect("write");
    std::fs::write(d.join("gravity.csv"), "time,f_x,f_y,f_z\n10.0,0.0,0.0,-9.81\n").expect("write");
}

#[test]
fn a_rotation_is_scored_by_its_error_angle_whatever_the_quaternion_s_sign() {
    use models::attitude::Gravity;
    let d = dir("report-rotation");
    resting_imu(&d);
    // The truth turned 0.1 j about the axis (1, 2, 3) / sqrt(14) at 0.5 + j s, its quaternion
    // negated on odd rows.
    let n = [1.0, 2.0, 3.0].map(|c: f64| c / 14.0_f64.sqrt());
    let truth: String = (0..7)
        .map(|j| {
            let (half, sign) = (0.05 * f64::from(j), if j % 2 == 1 { -1.0 } else { 1.0 });
            let (w, v) = (sign * half.cos(), n.map(|c| sign * half.sin() * c));
            format!("{}.5,{w},{},{},{}\n", j, v[0], v[1], v[2])
        })
        .collect();
    std::fs::write(d.join("truth.csv"), format!("time,q_w,q_x,q_y,q_z\n{truth}")).expect("write");
    let scored = || {
        Replay::new(frozen_attitude())
            .settings(Settings { gate_probability: Some(0.99), ..Settings::default() })
            .inputs(d.join("inputs.csv"))
            .and_then(|r| r.observation(Gravity::observed(), d.join("gravity.csv")))
            .and_then(|r| r.truth(d.join("truth.csv")))
            .and_then(|r| r.run(None))
            .expect("runs")
    };
    let r = scored();
    assert_eq!(r.updates(), (0, 1, 0));
    let s = r.score.as_ref().expect("scored");
    assert_eq!((s.count, s.dof, s.nees_count), (7, 3, 7));
    // Error angles 0.1 j: RMS sqrt(0.01 x 91 / 7); NEES (0.1 j / 0.1)^2 = j^2, mean 13.
    let rms = (0.01 * 91.0 / 7.0_f64).sqrt();
    assert_eq!(s.rotation_rmse.len(), 1);
    assert_eq!(s.rotation_rmse[0].0, "q");
    assert!((s.rotation_rmse[0].1 - rms).abs() < 1e-12, "{:?} against {rms}", s.rotation_rmse);
    assert!((s.nees_mean - 13.0).abs() < 1e-9, "{}", s.nees_mean);
    // The quaternion's components have no RMSE of their own: theirs would depend on the sign.
    for c in ["q_w", "q_x", "q_y", "q_z"] {
        assert_eq!(r.rmse(c), None, "{c}");
    }
    // The summary gives the angle and leaves the quaternion's components out.
    let text = r.to_string();
    assert!(text.contains("  scored at 7 truth times\n"), "{text}");
    assert!(text.contains(&format!("  attitude error q: {:.4} deg RMS", rms.to_degrees())), "{text}");
    assert!(!text.contains("q_w ") && !text.contains("q_x "), "{text}");
    // A truth whose every row overflows: nothing scored, no attitude error.
    std::fs::write(d.join("truth.csv"), "time,q_w,q_x,q_y,q_z\n1.0,1e200,0.0,0.0,0.0\n").expect("write");
    let r = scored();
    let s = r.score.as_ref().expect("a score that says so");
    assert_eq!((s.count, s.unscored, s.rotation_rmse.len()), (0, 1, 0));
}

#[test]
fn a_rotation_filter_s_parameter_series_reads_their_own_sigmas() {
    use models::attitude::*;
    let d = dir("report-rotation-params");
    resting_imu(&d);
    // Three distinct bias sigmas: each series must read its own.
    let filter = gyro_bias([0.01, 0.02, 0.03]);
    let r = Replay::new(filter)
        .inputs(d.join("inputs.csv"))
        .and_then(|r| r.observation(Gravity::observed(), d.join("gravity.csv")))
        .and_then(|r| r.run(None))
        .expect("runs");
    let names: Vec<&str> = r.parameters.iter().map(|p| p.name).collect();
    assert_eq!(names, ["b_x", "b_y", "b_z"]);
    assert_eq!(r.sigma_names, ["q_x", "q_y", "q_z", "b_x", "b_y", "b_z"]);
    for (j, p) in r.parameters.iter().enumerate() {
        // The mean holds the quaternion's four components, the tangent its three axes.
        assert_eq!(p.values.last(), Some(&r.estimate[4 + j]), "{}", p.name);
        assert_eq!(p.sigmas.last(), Some(&r.sigma[3 + j]), "{}", p.name);
    }
}

#[test]
fn a_truth_whose_every_row_overflows_scores_nothing() {
    let d = dir("report-unscored");
    good_log(&d);
    let truth: String = (0..5).map(|k| format!("{k}.0,1e200,0.0,0.0\n")).collect();
    std::fs::write(d.join("truth.csv"), format!("time,x,y,phi\n{truth}")).expect("write");
    let r = Replay::new(ekf())
        .inputs(d.join("inputs.csv"))
        .and_then(|r| r.observation(RangeBearing::observed(), d.join("obs.csv")))
        .and_then(|r| r.truth(d.join("truth.csv")))
        .and_then(|r| r.run(None))
        .expect("runs");
    let s = r.score.as_ref().expect("a score that says so");
    assert_eq!((s.count, s.unscored, s.nees_count), (0, 5, 0));
    assert!(s.rmse.iter().all(Option::is_none), "{:?}", s.rmse);
    assert!(s.nees_mean.is_nan(), "{}", s.nees_mean);
    let text = r.to_string();
    assert!(
        text.contains("NEES (3 dof): not defined at any truth row") && text.contains("5 truth rows not scored"),
        "{text}"
    );
}

/// A turntable's attitude beside a parameter whose name begins with the rotation's (`q_b`, the
/// rate sensor's bias) and a state that a zero rate overflows (`s`, the time a radian takes): a
/// model written for the summary's rules on names and for a predict that fails before the inputs.
mod turntable {
    estimator_core::model! {
        /// A turntable spun about its vertical axis at the rate `w`, read with the bias `q_b`.
        pub model Turntable {
            states {
                /// Table to world.
                #[rotation] q,
                /// Seconds per radian [s/rad].
                s,
            }
            inputs { w }
            params { q_b = 0.0 }
            dynamics(rk4) {
                let r = w - q_b;
                q_w = -0.5 * q_z * r;
                q_x = 0.5 * q_y * r;
                q_y = -0.5 * q_x * r;
                q_z = 0.5 * q_w * r;
                s = 1.0 / w;
            }
            /// The bias read by a reference sensor.
            observation Reference() { o = q_b; }
            /// The attitude, the seconds per radian and the bias.
            filter TurntableEkf estimates { q_b }
        }
    }
}

fn turntable() -> turntable::TurntableEkf {
    use turntable::*;
    TurntableEkf::new(TurntableEkfInit {
        mean: TurntableEkfAugmented { q_w: 1.0, q_b: 0.1, ..Default::default() },
        std: TurntableEkfTangent { q_x: 0.1, q_y: 0.1, q_z: 0.1, s: 1.0, q_b: 0.1 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(TurntableInput { w: 0.0 }),
        params: TurntableParams::default(),
        measurement_noise: TurntableNoise { reference: Reference { o: 0.1 } },
    })
    .expect("valid")
}

/// The turntable's log: the rate 1 rad/s every 0.5 s from `first` to 3 s, references at 0.25 s and 3 s.
fn turntable_log(d: &Path, first: u32) {
    let inputs: String = (first..=6).map(|k| format!("{},1.0\n", 0.5 * f64::from(k))).collect();
    std::fs::write(d.join("inputs.csv"), format!("time,w\n{inputs}")).expect("write");
    std::fs::write(d.join("reference.csv"), "time,o\n0.25,0.0\n3.0,0.0\n").expect("write");
}

fn turntable_replay(d: &Path, truth: bool) -> Result<Report, ReplayError> {
    let r = Replay::new(turntable())
        .inputs(d.join("inputs.csv"))
        .and_then(|r| r.observation(turntable::Reference::observed(), d.join("reference.csv")))?;
    let r = if truth { r.truth(d.join("truth.csv"))? } else { r };
    r.run(None)
}

#[test]
fn a_parameter_named_like_a_rotation_s_component_is_in_the_summary() {
    let d = dir("report-turntable");
    turntable_log(&d, 0);
    // The truth: the table's attitude, and the bias at zero.
    let truth: String = (1..=6)
        .map(|k| {
            let half = 0.25 * f64::from(k);
            format!("{},{},0.0,0.0,{},0.0\n", 0.5 * f64::from(k), half.cos(), half.sin())
        })
        .collect();
    std::fs::write(d.join("truth.csv"), format!("time,q_w,q_x,q_y,q_z,q_b\n{truth}")).expect("write");
    let r = turntable_replay(&d, true).expect("runs");
    let s = r.score.as_ref().expect("scored");
    assert_eq!(s.rotation_rmse.len(), 1);
    let q_b = r.names.iter().position(|&n| n == "q_b").expect("estimated");
    let rmse = s.rmse[q_b].expect("scored");
    // The summary gives the rotation's angle and the bias's RMSE, and none of the quaternion's
    // components.
    let text = r.to_string();
    assert!(text.contains("attitude error q: "), "{text}");
    assert!(text.contains(&format!("q_b {rmse:.4}")), "{text}");
    for c in ["q_w ", "q_x ", "q_y ", "q_z "] {
        assert!(!text.contains(c), "{c} in {text}");
    }
}

#[test]
fn a_predict_that_fails_before_the_first_input_row_says_so() {
    let d = dir("report-turntable-zero");
    // The rate's first row at 1 s, the first reference at 0.25 s: until 1 s the rate is zero, and
    // a radian takes forever.
    turntable_log(&d, 2);
    let e = turntable_replay(&d, false).expect_err("overflows").to_string();
    assert!(e.contains("with the zero input before the first input row"), "{e}");
    // From the first row on, the predict goes through.
    turntable_log(&d, 0);
    assert!(turntable_replay(&d, false).is_ok());
}

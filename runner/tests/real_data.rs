//! The runner on the committed real-data slices: MRCLAM Dataset 6 (five robots, Vicon truth) and the
//! UW pendulum.

use estimator_replay::{ReplayError, Report};
use runner::config::{FilterKind, RunConfig};
use runner::landmarks::{Layout, run};
use runner::pendulum::{AUTHORS_K1, PendulumConfig};
use std::io::Write;
use std::path::{Path, PathBuf};

fn data(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("data").join(path)
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("runner-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn robot(r: u32) -> Layout {
    Layout::Mrclam { dir: data("mrclam6"), robot: r }
}

fn position_rmse(r: &Report) -> f64 {
    (r.rmse("x").expect("x scored").powi(2) + r.rmse("y").expect("y scored").powi(2)).sqrt()
}

#[test]
fn mrclam_barcodes_map_to_landmarks_and_skips_are_counted() {
    // The dataset's README: robot 1 has 1534 landmark, 407 robot and 1 unknown-barcode measurements.
    let r = run(&robot(1), &RunConfig::default(), false, None).expect("runs");
    let s = &r.streams[0];
    assert_eq!((s.accepted + s.gated + s.invalid, s.ignored_keys, s.unknown_keys), (1534, 407, 1));
    assert_eq!(robot(1).landmarks().expect("readable").len(), 15);
    let r4 = run(&robot(4), &RunConfig::default(), false, None).expect("runs");
    let s = &r4.streams[0];
    assert_eq!((s.accepted + s.gated + s.invalid, s.ignored_keys, s.unknown_keys), (2023, 373, 3));
}

/// The defaults are chosen for consistency: on every robot the mean pose NEES against the Vicon
/// truth is within a factor of two of its 3 degrees of freedom, most times fall inside the 95 %
/// interval, no lockout happens, and the bias+scale estimates are those of a 5-10 % scale error
/// (the dataset's README regression gives 0.925 for robot 2).
#[test]
fn defaults_are_consistent_on_all_five_robots() {
    for r in 1..=5 {
        let report = run(&robot(r), &RunConfig::default(), false, None).expect("finite run");
        let score = report.score.as_ref().expect("scored");
        assert!(score.count > 9_000, "robot {r}: {} truth times", score.count);
        assert_eq!(score.dof, 3);
        assert!((1.2..6.0).contains(&score.nees_mean), "robot {r}: mean NEES {}", score.nees_mean);
        assert!(score.nees_inside > 0.7, "robot {r}: {} inside", score.nees_inside);
        assert!(position_rmse(&report) < 0.35, "robot {r}: position RMSE {}", position_rmse(&report));
        assert!(report.lockouts.is_empty(), "robot {r}: {:?}", report.lockouts);
        let (s, sigma_s) = report.get("s").expect("estimated");
        assert!((0.85..1.0).contains(&s) && sigma_s < 0.06, "robot {r}: scale {s} +- {sigma_s}");
        let (b, sigma_b) = report.get("b").expect("estimated");
        assert!(b.abs() < 0.02 && sigma_b < 0.005, "robot {r}: bias {b} +- {sigma_b}");
    }
}

/// Overconfident noise (the kind of tuning that lost robot 3 after a blind spell on a recording we
/// do not have): without recovery the filter locks out for good and the report says so; with the
/// default recovery every lockout ends and the error stays at the level of the other robots.
#[test]
fn an_overconfident_filter_locks_out_and_the_recovery_brings_it_back() {
    let tight = RunConfig {
        input_noise: runner::config::InputNoise { v: 0.01, omega: 0.01 },
        measurement_std: runner::config::MeasurementStd { range: 0.1, bearing: 0.03 },
        ..RunConfig::default()
    };
    let mut off = tight;
    off.lockout.inflation = 1.0;
    let lost = run(&robot(3), &off, false, None).expect("runs");
    assert!(lost.lockouts.iter().any(|l| l.end.is_none()), "no lockout left open: {:?}", lost.lockouts);
    assert!(position_rmse(&lost) > 0.5, "RMSE {}", position_rmse(&lost));
    assert!(format!("{lost}").contains("NEVER ENDED"));
    let kept = run(&robot(3), &tight, false, None).expect("runs");
    assert!(!kept.lockouts.is_empty());
    assert!(kept.lockouts.iter().all(|l| l.end.is_some()), "{:?}", kept.lockouts);
    assert!(kept.lockouts.iter().any(|l| l.jump.is_some() && l.admitted >= 5), "{:?}", kept.lockouts);
    assert!(position_rmse(&kept) < 0.35, "RMSE {}", position_rmse(&kept));
}

/// A copy of the MRCLAM folder with robot 2's truth replaced by `truth` rows.
/// A copy of the committed MRCLAM folder, without the files named in `leave_out`.
fn mrclam_copy(name: &str, leave_out: &[&str]) -> PathBuf {
    let dir = temp_dir(name);
    for entry in std::fs::read_dir(data("mrclam6")).expect("data") {
        let path = entry.expect("entry").path();
        let file = path.file_name().expect("name").to_string_lossy().to_string();
        if !leave_out.contains(&file.as_str()) {
            std::fs::copy(&path, dir.join(&file)).expect("copy");
        }
    }
    dir
}

fn with_truth(name: &str, keep: impl Fn(usize, f64, f64) -> bool) -> PathBuf {
    let dir = mrclam_copy(name, &["Robot2_Groundtruth.dat.gz"]);
    let text = {
        use std::io::Read;
        let mut s = String::new();
        flate2::read::MultiGzDecoder::new(
            std::fs::File::open(data("mrclam6/Robot2_Groundtruth.dat.gz")).expect("open"),
        )
        .read_to_string(&mut s)
        .expect("gunzip");
        s
    };
    let mut out = std::fs::File::create(dir.join("Robot2_Groundtruth.dat")).expect("create");
    let rows: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    let t0: f64 = rows[0].split_whitespace().next().expect("time").parse().expect("number");
    let mut last = f64::NEG_INFINITY;
    for (i, row) in rows.iter().enumerate() {
        let t: f64 = row.split_whitespace().next().expect("time").parse().expect("number");
        if keep(i, t - t0, last - t0) {
            writeln!(out, "{row}").expect("write");
            last = t;
        }
    }
    dir
}

/// The update rows of estimates.csv: every measurement's estimate, sigma and NIS, as text.
fn update_rows(dir: &Path, config: &RunConfig, layout: &Layout) -> Vec<String> {
    let mut outputs = estimator_replay::Outputs::new(dir).expect("out");
    run(layout, config, false, Some(&mut outputs)).expect("runs");
    outputs.commit().expect("commit");
    let text = std::fs::read_to_string(dir.join("estimates.csv")).expect("written");
    text.lines().filter(|l| l.contains(",update,")).map(str::to_string).collect()
}

/// Looking never changes the filter: the estimates at every measurement are bit-identical whether
/// the truth comes at the committed rate, every 5th row or 1 Hz, and whatever the snapshot period.
#[test]
fn scoring_and_snapshots_never_change_the_estimates() {
    let config = RunConfig::default();
    let base = update_rows(&temp_dir("look-base"), &config, &robot(2));
    assert!(base.len() > 3000);
    // The filter starts from the first truth pose after the first command (13.8 s into robot 2's
    // truth), so every variant keeps the first 20 s whole and thins the rest.
    let fifth = with_truth("truth-fifth", |i, t, _| t < 20.0 || i % 5 == 0);
    let hertz = with_truth("truth-1hz", |_, t, last| t < 20.0 || t - last >= 1.0);
    for dir in [&fifth, &hertz] {
        let layout = Layout::Mrclam { dir: dir.clone(), robot: 2 };
        assert_eq!(update_rows(&temp_dir("look-out"), &config, &layout), base, "{}", dir.display());
    }
    for period in [0.05, 1.0] {
        let c = RunConfig { snapshot_period: period, ..config };
        assert_eq!(update_rows(&temp_dir("look-snap"), &c, &robot(2)), base, "snapshot period {period}");
    }
    // The score itself is computed at the truth's own times, so it moves only a little.
    let thin = run(&Layout::Mrclam { dir: hertz, robot: 2 }, &config, false, None).expect("runs");
    let full = run(&robot(2), &config, false, None).expect("runs");
    assert!((position_rmse(&thin) / position_rmse(&full) - 1.0).abs() < 0.1);
    assert_eq!(thin.get("s"), full.get("s"), "the final estimate moved");
}

#[test]
fn estimates_csv_has_every_component_sigma_nis_gate_and_lockout() {
    let dir = temp_dir("csv");
    let mut outputs = estimator_replay::Outputs::new(&dir).expect("out");
    let r = run(&robot(2), &RunConfig { filter: FilterKind::Bias, ..RunConfig::default() }, false, Some(&mut outputs))
        .expect("runs");
    outputs.commit().expect("commit");
    let text = std::fs::read_to_string(dir.join("estimates.csv")).expect("readable");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("time,event,source,key,x,y,phi,b,sigma_x,sigma_y,sigma_phi,sigma_b,nis,gate,lockout")
    );
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|r| r.len() == 15));
    let updates: Vec<_> = rows.iter().filter(|r| r[1] == "update").collect();
    let (accepted, gated, invalid) = r.updates();
    assert_eq!(updates.len(), accepted + gated + invalid);
    assert_eq!(updates.iter().filter(|r| r[13] == "gated").count(), gated);
    assert!(updates.iter().all(|r| r[12].parse::<f64>().is_ok_and(f64::is_finite) && r[3].parse::<i64>().is_ok()));
    assert!(rows.iter().filter(|r| r[1] == "predict").count() > 8000, "snapshots every 0.1 s over 886 s");
    std::fs::remove_dir_all(dir).ok();
}

/// The generic CSV layout, with its columns in another order, gives the same run as MRCLAM's files.
#[test]
fn generic_csv_layout_gives_the_same_run() {
    let dir = temp_dir("generic");
    let convert = |name: &str, out: &str, header: &str, order: &[usize]| {
        use std::io::Read;
        let mut s = String::new();
        flate2::read::MultiGzDecoder::new(std::fs::File::open(data(&format!("mrclam6/{name}"))).expect("open"))
            .read_to_string(&mut s)
            .expect("gunzip");
        let mut f = std::fs::File::create(dir.join(out)).expect("create");
        writeln!(f, "{header}").expect("write");
        for l in s.lines().filter(|l| !l.starts_with('#')) {
            let fields: Vec<&str> = l.split_whitespace().collect();
            let row: Vec<&str> = order.iter().map(|&i| fields[i]).collect();
            writeln!(f, "{}", row.join(",")).expect("write");
        }
    };
    convert("Robot2_Odometry.dat.gz", "inputs.csv", "omega,time,v", &[2, 0, 1]);
    convert("Robot2_Measurement.dat.gz", "obs.csv", "time,bearing,range,landmark", &[0, 3, 2, 1]);
    convert("Robot2_Groundtruth.dat.gz", "truth.csv", "time,x,y,phi", &[0, 1, 2, 3]);
    // The landmark table by barcode, as the MRCLAM reader builds it.
    let keys = robot(2).landmarks().expect("readable");
    let mut f = std::fs::File::create(dir.join("landmarks.csv")).expect("create");
    writeln!(f, "id,x,y").expect("write");
    for (k, p) in keys.iter() {
        writeln!(f, "{k},{},{}", p[0], p[1]).expect("write");
    }
    drop(f);
    let csv = Layout::Csv {
        inputs: dir.join("inputs.csv"),
        observations: dir.join("obs.csv"),
        landmarks: dir.join("landmarks.csv"),
        truth: Some(dir.join("truth.csv")),
    };
    let a = run(&csv, &RunConfig::default(), false, None).expect("runs");
    let b = run(&robot(2), &RunConfig::default(), false, None).expect("runs");
    assert_eq!(a.estimate, b.estimate);
    assert_eq!(a.score.as_ref().map(|s| s.nees_mean), b.score.as_ref().map(|s| s.nees_mean));
    // The robots' barcodes are not in this table: unknown here, ignored there; the rest the same.
    assert_eq!(a.streams[0].unknown_keys, b.streams[0].unknown_keys + b.streams[0].ignored_keys);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn errors_name_the_file_line_and_column() {
    let dir = temp_dir("bad");
    let write = |name: &str, text: &str| std::fs::write(dir.join(name), text).expect("written");
    write("inputs.csv", "time,v,omega\n0.0,1.0,0.1\n0.1,oops,0.1\n");
    write("obs.csv", "time,landmark,range,bearing\n0.05,1,2.0,0.1\n");
    write("landmarks.csv", "id,x,y\n1,3.0,0.0\n");
    let layout = |inputs: &str| Layout::Csv {
        inputs: dir.join(inputs),
        observations: dir.join("obs.csv"),
        landmarks: dir.join("landmarks.csv"),
        truth: None,
    };
    let config =
        RunConfig { initial_pose: Some(runner::config::Pose { x: 0.0, y: 0.0, phi: 0.0 }), ..Default::default() };
    let err = run(&layout("inputs.csv"), &config, false, None).unwrap_err().to_string();
    assert!(err.contains("inputs.csv:3: column `v`: `oops` is not a finite number"), "{err}");
    write("short.csv", "time,v,omega\n0.0,1.0\n");
    let err = run(&layout("short.csv"), &config, false, None).unwrap_err().to_string();
    assert!(err.contains("short.csv:2: expected 3 fields (time, v, omega), found 2"), "{err}");
    write("noheader.csv", "0.0,1.0,0.1\n0.1,1.0,0.1\n");
    let err = run(&layout("noheader.csv"), &config, false, None).unwrap_err().to_string();
    assert!(err.contains("noheader.csv: no header line"), "{err}");
    write("misspelt.csv", "time,v,omgea\n0.0,1.0,0.1\n");
    let err = run(&layout("misspelt.csv"), &config, false, None).unwrap_err().to_string();
    assert!(err.contains("misspelt.csv: unknown column `omgea`"), "{err}");
    // Without truth and without a start pose, the run says what to give instead of assuming (0, 0, 0).
    let err = run(&layout("inputs.csv"), &RunConfig::default(), false, None).unwrap_err().to_string();
    assert!(err.contains("--initial-pose"), "{err}");
    let err = run(&Layout::Mrclam { dir: dir.join("nowhere"), robot: 1 }, &config, false, None).unwrap_err();
    assert!(matches!(err, ReplayError::Io { .. }) && err.to_string().contains("nowhere/"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn configuration_files_keep_defaults_and_reject_unknown_keys_and_bad_values() {
    let dir = temp_dir("config");
    std::fs::write(dir.join("ok.toml"), "filter = \"bias\"\n[measurement_std]\nrange = 0.3\nbearing = 0.05\n")
        .expect("written");
    let c = RunConfig::from_file(&dir.join("ok.toml")).expect("valid");
    assert_eq!(c.filter, FilterKind::Bias);
    assert_eq!(c.measurement_std.range, 0.3);
    assert_eq!(c.input_noise, RunConfig::default().input_noise);
    std::fs::write(dir.join("bad.toml"), "gate = 0.9\n").expect("written");
    let err = RunConfig::from_file(&dir.join("bad.toml")).unwrap_err().to_string();
    assert!(err.contains("bad.toml") && err.contains("unknown field `gate`"), "{err}");
    for (text, setting) in [
        ("gate_probability = 1.5\n", "gate_probability"),
        ("gate_probability = nan\n", "gate_probability"),
        ("snapshot_period = 0.0\n", "snapshot_period"),
        ("snapshot_period = 1e-9\n", "snapshot_period"),
    ] {
        std::fs::write(dir.join("value.toml"), text).expect("written");
        let err = RunConfig::from_file(&dir.join("value.toml")).unwrap_err().to_string();
        assert!(err.contains("value.toml") && err.contains(setting), "{text}: {err}");
    }
    std::fs::remove_dir_all(dir).ok();
}

/// On the real swing the friction estimate settles within 5 s and stays; it lands at 0.86 of the
/// authors' k1, so the test asks for 0.7-1.3.
#[test]
fn real_pendulum_friction_is_close_to_the_authors() {
    let file = data("pendulum_uw/single_pendulum_free_swing_1kHz.csv.gz");
    let c = PendulumConfig::default();
    let r = runner::pendulum::run(&file, &c, false, None).expect("finite run");
    assert_eq!(r.streams[0].rows, 55001);
    let (k1, sigma) = r.get("k1").expect("estimated");
    assert!((0.7..1.3).contains(&(k1 / AUTHORS_K1)), "k1 = {k1:e}");
    assert!(sigma < 0.1 * c.k1_std && sigma < 0.1 * k1, "sigma {sigma:e}");
    // The health report says what the sigma cannot be trusted for: the encoder's innovations are
    // far from white (the viscous model misses part of the friction), while k1 is observed.
    let suspect = |subject: &str, text: &str| {
        r.health.suspects().any(|i| i.subject == subject && i.cause.as_deref().is_some_and(|c| c.contains(text)))
    };
    assert!(suspect("Encoder.angle", "innovations are not white"), "{}", r.health);
    assert!(r.health.items.iter().any(|i| i.subject == "k1" && !i.suspect()), "{}", r.health);
    // And the robust sigma allows for it: about 3 times the filter's (lag-one 0.81).
    let robust = r.robust_sigma_of("k1").expect("k1");
    assert!((2.0..5.0).contains(&(robust / sigma)), "{robust:e} against {sigma:e}");
    assert!(r.to_string().contains("(robust +- "), "{r}");
    let series = &r.parameters[0];
    let settled: Vec<f64> =
        series.times.iter().zip(&series.values).filter(|(t, _)| **t > 5.0).map(|(_, k)| *k).collect();
    assert!(
        settled.len() > 100 && settled.iter().all(|k| (k / k1 - 1.0).abs() < 0.1),
        "the estimate wanders after 5 s"
    );
    // Another pendulum's constants come from the configuration, not from code: a heavier arm
    // needs proportionally more friction for the same decay.
    let heavier = PendulumConfig {
        physical: runner::pendulum::Physical { m1: 2.0 * c.physical.m1, i1: 2.0 * c.physical.i1, ..c.physical },
        ..c
    };
    let (k1_heavy, _) =
        runner::pendulum::run(&file, &heavier, false, None).expect("runs").get("k1").expect("estimated");
    assert!((k1_heavy / k1 - 2.0).abs() < 0.05, "k1 {k1_heavy:e} against {k1:e}");
}

#[test]
fn the_cli_runs_and_reports_errors_without_panicking() {
    let out = temp_dir("cli");
    let exe = env!("CARGO_BIN_EXE_estimate");
    // A stale plot from an earlier run of another filter must not survive a plain run.
    std::fs::write(out.join("parameters.svg"), "stale").expect("write");
    let ok = std::process::Command::new(exe)
        .args(["mrclam", "--robot", "2", "--filter", "plain", "--out"])
        .arg(&out)
        .arg("--dir")
        .arg(data("mrclam6"))
        .output()
        .expect("runs");
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(stdout.contains("RMSE at") && stdout.contains("792 of ignored ids"), "{stdout}");
    assert!(out.join("estimates.csv").exists() && out.join("trajectory.svg").exists());
    assert!(!out.join("parameters.svg").exists(), "stale parameters.svg left beside a plain run");
    let bad = std::process::Command::new(exe).args(["mrclam", "--dir", "/nonexistent"]).output().expect("runs");
    assert_eq!(bad.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(stderr.starts_with("error: /nonexistent/") && !stderr.contains("panicked"), "{stderr}");
    let usage = std::process::Command::new(exe).args(["mrclam", "--robot", "9"]).output().expect("runs");
    assert_eq!(usage.status.code(), Some(2));
    // A full disk behind stdout is an error, not an empty table and exit 0.
    if let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") {
        let run = std::process::Command::new(exe)
            .args(["mrclam-table", "--dir"])
            .arg(data("mrclam6"))
            .stdout(full)
            .output()
            .expect("runs");
        assert_eq!(run.status.code(), Some(1));
        assert!(String::from_utf8_lossy(&run.stderr).contains("cannot write to stdout"));
    }
    // An error while stderr itself is full is still exit 1, never a panic (101).
    if let Ok(full) = std::fs::OpenOptions::new().write(true).open("/dev/full") {
        let run = std::process::Command::new(exe).args(["mrclam", "--dir", "/nonexistent"]).stderr(full).output();
        assert_eq!(run.expect("runs").status.code(), Some(1));
    }
    // Under a file-size limit the estimates cannot be written: a named error, the old ones intact.
    std::fs::write(out.join("estimates.csv"), "previous results").expect("write");
    let limited = std::process::Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -f 64 && exec {exe} mrclam --robot 2 --dir {} --out {}",
            data("mrclam6").display(),
            out.display()
        ))
        .output()
        .expect("runs");
    assert_eq!(limited.status.code(), Some(1), "{}", String::from_utf8_lossy(&limited.stderr));
    assert!(
        String::from_utf8_lossy(&limited.stderr).contains("estimates.csv"),
        "{}",
        String::from_utf8_lossy(&limited.stderr)
    );
    assert_eq!(std::fs::read_to_string(out.join("estimates.csv")).expect("read"), "previous results");
    std::fs::remove_dir_all(out).ok();
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig { cases: 200, ..Default::default() })]

    /// Generated configuration files never panic: each is accepted or rejected with the file named.
    #[test]
    fn generated_configurations_are_accepted_or_named(
        lines in proptest::collection::vec(
            proptest::prop_oneof![
                "(gate_probability|snapshot_period|max_step|max_gap|filter) = [-0-9.eE+a-z\"]{0,12}",
                "\\[(input_noise|measurement_std|pose_std|bias|scale|lockout|initial_pose)\\]",
                "(v|omega|range|bearing|x|y|phi|mean|std|walk|enabled|after|min_gated|inflation) = [-0-9.eE+a-z]{0,10}",
                "[ -~]{0,40}",
            ],
            0..12,
        ),
    ) {
        let dir = temp_dir("prop-config");
        let path = dir.join("c.toml");
        std::fs::write(&path, lines.join("\n")).expect("write");
        if let Err(e) = RunConfig::from_file(&path) {
            let m = e.to_string();
            proptest::prop_assert!(m.contains("c.toml"), "{}", m);
        }
    }
}

/// The pendulum recording with two rows swapped and one corrupt angle: the run goes on, and the
/// summary names what was skipped and why, by line.
#[test]
fn a_swapped_row_and_an_absurd_angle_are_reported_by_line() {
    let dir = temp_dir("pendulum-bad");
    let mut text = String::from("time_s,segment,theta_rad\n");
    for k in 0..2000 {
        let t = k as f64 * 1e-3;
        let theta = std::f64::consts::PI + 0.3 * (4.0 * t).cos();
        // Rows 101 and 102 (lines 102 and 103) swapped; line 501 a corrupt angle.
        let line = if k == 500 { format!("{t:.4},id1,1e300\n") } else { format!("{t:.4},id1,{theta:.8}\n") };
        text.push_str(&line);
    }
    let mut lines: Vec<&str> = text.lines().collect();
    lines.swap(102, 103);
    std::fs::write(dir.join("rec.csv"), lines.join("\n") + "\n").expect("write");
    let r = runner::pendulum::run(&dir.join("rec.csv"), &PendulumConfig::default(), false, None).expect("runs");
    let s = &r.streams[0];
    assert_eq!((s.late, s.first_late_line, s.invalid), (1, Some(104), 1));
    let reason = s.first_invalid.as_deref().expect("a reason");
    assert!(reason.starts_with("line 502:") && reason.contains("1e300 rad"), "{reason}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_barcode_defined_twice_is_an_error_naming_the_line() {
    let dir = mrclam_copy("barcodes", &[]);
    let mut barcodes = std::fs::read_to_string(dir.join("Barcodes.dat")).expect("read");
    barcodes.push_str("  99 \t  14 \n");
    std::fs::write(dir.join("Barcodes.dat"), barcodes).expect("write");
    let err = run(&Layout::Mrclam { dir: dir.clone(), robot: 1 }, &RunConfig::default(), false, None).unwrap_err();
    assert!(err.to_string().contains("Barcodes.dat:25: barcode 14 is already defined on line 6"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

/// A 2 s dropout in the UW recording is predicted in 2 ms RK4 steps and the first sample after it
/// is gated if it is off: k1 stays where the whole recording puts it (one RK4 step of 2 s threw
/// the rate to 57 rad/s and k1 13 sigma away).
#[test]
fn a_dropout_in_the_pendulum_recording_does_not_throw_the_estimate() {
    use std::io::Read;
    let dir = temp_dir("pendulum-dropout");
    let mut text = String::new();
    flate2::read::MultiGzDecoder::new(
        std::fs::File::open(data("pendulum_uw/single_pendulum_free_swing_1kHz.csv.gz")).expect("open"),
    )
    .read_to_string(&mut text)
    .expect("gunzip");
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| l.split(',').next().and_then(|t| t.parse::<f64>().ok()).is_none_or(|t| !(20.0..22.0).contains(&t)))
        .collect();
    std::fs::write(dir.join("rec.csv"), kept.join("\n") + "\n").expect("write");
    let c = PendulumConfig::default();
    let (full, _) = runner::pendulum::run(&data("pendulum_uw/single_pendulum_free_swing_1kHz.csv.gz"), &c, false, None)
        .expect("runs")
        .get("k1")
        .expect("estimated");
    let (gap, sigma) =
        runner::pendulum::run(&dir.join("rec.csv"), &c, false, None).expect("runs").get("k1").expect("k1");
    assert!((gap - full).abs() < 3.0 * sigma, "k1 {gap:e} +- {sigma:e} against {full:e} without the dropout");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_recording_both_plain_and_gzipped_is_an_error_not_a_silent_choice() {
    let dir = mrclam_copy("both", &[]);
    std::fs::write(dir.join("Robot1_Odometry.dat"), "1248444188.949 0.1 0.0\n").expect("write");
    let err = run(&Layout::Mrclam { dir: dir.clone(), robot: 1 }, &RunConfig::default(), false, None).unwrap_err();
    assert!(err.to_string().contains("Robot1_Odometry.dat.gz is there too"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

/// MRCLAM Dataset 6 copied to a temporary folder, with robot `r`'s landmark sightings between
/// `from` and `from + seconds` (from its first measurement) given another landmark's barcode.
fn wrong_id_burst(name: &str, r: u32, from: f64, seconds: f64) -> Layout {
    use std::io::Read;
    let dir = temp_dir(name);
    for entry in std::fs::read_dir(data("mrclam6")).expect("dir").flatten() {
        std::fs::copy(entry.path(), dir.join(entry.file_name())).expect("copy");
    }
    let barcodes: Vec<(u32, u32)> = std::fs::read_to_string(data("mrclam6/Barcodes.dat"))
        .expect("barcodes")
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            let mut f = l.split_whitespace().map(|v| v.parse::<u32>());
            Some((f.next()?.ok()?, f.next()?.ok()?))
        })
        .collect();
    // Landmarks are subjects 6 to 20; each burst sighting takes the barcode of the landmark five on.
    let landmarks: Vec<u32> = barcodes.iter().filter(|(s, _)| *s >= 6).map(|(_, b)| *b).collect();
    let file = format!("Robot{r}_Measurement.dat.gz");
    let mut text = String::new();
    flate2::read::GzDecoder::new(std::fs::File::open(data("mrclam6").join(&file)).expect("open"))
        .read_to_string(&mut text)
        .expect("gzip");
    let mut first = None;
    let mut out = String::new();
    for line in text.lines() {
        let mut fields: Vec<String> = line.split_whitespace().map(str::to_string).collect();
        if !line.starts_with('#') && fields.len() == 4 {
            let t: f64 = fields[0].parse().expect("time");
            let t0 = *first.get_or_insert(t);
            let barcode: u32 = fields[1].parse().expect("barcode");
            if t - t0 >= from
                && t - t0 < from + seconds
                && let Some(i) = landmarks.iter().position(|&b| b == barcode)
            {
                fields[1] = landmarks[(i + 5) % landmarks.len()].to_string();
            }
            out.push_str(&fields.join("\t"));
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    std::fs::remove_file(dir.join(&file)).expect("remove");
    std::fs::write(dir.join(format!("Robot{r}_Measurement.dat")), out).expect("write");
    Layout::Mrclam { dir, robot: r }
}

/// Ten seconds of sightings given the wrong landmark's barcode (each landmark's taken by the one
/// five on), on every robot at three times: the recovery's candidates relocalise on the burst but
/// fail the test that spans the good sightings after it, so the run ends as it would without
/// recovery (the inflate-and-admit recovery of before took robot 4 at +400 s from 0.27 m to 0.79 m).
#[test]
fn a_burst_of_wrong_ids_is_not_readmitted_by_the_recovery() {
    let mut refused = 0;
    for r in 1..=5 {
        for from in [200.0, 400.0, 600.0] {
            let layout = wrong_id_burst(&format!("burst{r}-{from}"), r, from, 10.0);
            let with = run(&layout, &RunConfig::default(), false, None).expect("runs");
            let mut off = RunConfig::default();
            off.lockout.inflation = 1.0;
            let without = run(&layout, &off, false, None).expect("runs");
            let (a, b) = (position_rmse(&with), position_rmse(&without));
            assert!(a <= 1.15 * b, "robot {r} from +{from} s: RMSE {a:.3} with recovery, {b:.3} without\n{with}");
            refused += with.lockouts.iter().map(|l| l.refused).sum::<usize>();
            if let Layout::Mrclam { dir, .. } = layout {
                std::fs::remove_dir_all(dir).ok();
            }
        }
    }
    // Candidates were tried on the bursts and refused, not merely never opened.
    assert!(refused > 0);
}

//! The runner on the committed real-data slices, and its handling of bad input.

use runner::config::{FilterKind, RunConfig};
use runner::log::LogError;
use runner::pendulum::{AUTHORS_K1, PendulumConfig, read_encoder, run_pendulum};
use runner::readers::{read_csv, read_mrclam};
use runner::run::run;
use std::path::{Path, PathBuf};

fn data(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..").join("data").join(path)
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("runner-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn mrclam_reader_maps_barcodes_and_counts_what_it_skips() {
    // The dataset's README: robot 1 has 1534 landmark, 407 robot and 1 unknown-barcode measurements.
    let log = read_mrclam(&data("mrclam6"), 1).expect("readable");
    assert_eq!(log.measurements.len(), 1534);
    assert_eq!(log.report.other_robots, 407);
    assert_eq!(log.report.unknown_ids, 1);
    assert_eq!(log.landmarks.len(), 15);
    assert_eq!(log.inputs.len(), 61785);
    assert!(log.measurements.iter().all(|m| (6..=20).contains(&m.landmark)));
    let robot4 = read_mrclam(&data("mrclam6"), 4).expect("readable");
    assert_eq!((robot4.measurements.len(), robot4.report.other_robots, robot4.report.unknown_ids), (2023, 373, 3));
}

/// Bounds measured on the committed slices with the default configuration (README table): the
/// bias+scale filter's position RMSE is 0.20-0.29 m on the five robots; 0.4 m leaves a margin for
/// platform differences in floating point yet fails a diverged run (the plain filter reached 3 m
/// on robot 3 with tighter noise). The scale estimates are 0.93-0.97; the dataset's README
/// regression gives 0.925 for robot 2; anything outside 0.85-1.02 would not be a 7 % error.
#[test]
fn bias_and_scale_on_all_five_robots_are_plausible() {
    for robot in 1..=5 {
        let log = read_mrclam(&data("mrclam6"), robot).expect("readable");
        let r =
            run(&log, &RunConfig { filter: FilterKind::BiasScale, ..RunConfig::default() }, false).expect("finite run");
        assert!(r.rows.iter().all(|row| row.values.iter().chain(&row.sigmas).all(|v| v.is_finite())), "robot {robot}");
        assert!(r.scored > 5000, "robot {robot}: scored at {} ground-truth times", r.scored);
        assert!(r.position_rmse < 0.4, "robot {robot}: position RMSE {}", r.position_rmse);
        assert!(r.heading_rmse < 0.25, "robot {robot}: heading RMSE {}", r.heading_rmse);
        let (s, sigma_s) = r.scale;
        assert!((0.85..1.02).contains(&s) && sigma_s < 0.03, "robot {robot}: scale {s} +- {sigma_s}");
        let (b, sigma_b) = r.bias;
        assert!(b.abs() < 0.02 && sigma_b < 0.005, "robot {robot}: bias {b} +- {sigma_b}");
        assert!(r.gated < r.updates / 50, "robot {robot}: {} gated of {}", r.gated, r.updates);
    }
}

#[test]
fn estimates_csv_has_every_state_sigma_and_gate_decision() {
    let log = read_mrclam(&data("mrclam6"), 2).expect("readable");
    let r = run(&log, &RunConfig { filter: FilterKind::Bias, ..RunConfig::default() }, false).expect("finite run");
    let dir = temp_dir("csv");
    let path = dir.join("estimates.csv");
    runner::output::write_estimates(&path, &r).expect("written");
    let text = std::fs::read_to_string(&path).expect("readable");
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("time,event,x,y,phi,b,sigma_x,sigma_y,sigma_phi,sigma_b,landmark,nis,gate"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(rows.iter().all(|r| r.len() == 13));
    let updates: Vec<_> = rows.iter().filter(|r| r[1] == "update").collect();
    assert_eq!(updates.len(), r.updates + r.gated);
    assert_eq!(updates.iter().filter(|r| r[12] == "rejected").count(), r.gated);
    assert!(updates.iter().all(|r| r[11].parse::<f64>().is_ok_and(f64::is_finite)));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn generic_csv_layout_gives_the_same_run_and_merges_backward_timestamps() {
    let log = read_mrclam(&data("mrclam6"), 2).expect("readable");
    let dir = temp_dir("generic");
    let end = log.inputs[0].t + 120.0;
    let mut inputs: Vec<String> =
        log.inputs.iter().filter(|r| r.t < end).map(|r| format!("{:.3},{},{}", r.t, r.v, r.omega)).collect();
    // Swap two rows: the reader must merge them back and report it.
    inputs.swap(10, 11);
    let write = |name: &str, header: &str, rows: Vec<String>| {
        std::fs::write(dir.join(name), format!("{header}\n{}\n", rows.join("\n"))).expect("written");
    };
    write("inputs.csv", "time,v,omega", inputs);
    let obs = log
        .measurements
        .iter()
        .filter(|m| m.t < end)
        .map(|m| format!("{:.3},{},{},{}", m.t, m.landmark, m.range, m.bearing));
    write(
        "observations.csv",
        "time,landmark,range,bearing",
        obs.chain(["1248444200.0,99,1.0,0.0".to_string()]).collect(),
    );
    write("landmarks.csv", "id,x,y", log.landmarks.iter().map(|(id, (x, y))| format!("{id},{x},{y}")).collect());
    let truth = log.truth.iter().filter(|g| g.t < end).map(|g| format!("{:.3},{},{},{}", g.t, g.x, g.y, g.phi));
    write("truth.csv", "time,x,y,phi", truth.collect());
    let csv = read_csv(
        &dir.join("inputs.csv"),
        &dir.join("observations.csv"),
        &dir.join("landmarks.csv"),
        Some(&dir.join("truth.csv")),
    )
    .expect("readable");
    assert_eq!(csv.report.unknown_ids, 1, "the observation of landmark 99 is counted and skipped");
    assert_eq!(csv.report.out_of_order.len(), 1);
    assert_eq!(csv.report.out_of_order[0].1, 1);
    assert!(csv.inputs.windows(2).all(|w| w[0].t <= w[1].t));

    let mut sliced = log.clone();
    sliced.inputs.retain(|r| r.t < end);
    sliced.measurements.retain(|m| m.t < end);
    sliced.truth.retain(|g| g.t < end);
    let config = RunConfig::default();
    let (a, b) = (run(&csv, &config, false).expect("finite"), run(&sliced, &config, false).expect("finite"));
    assert_eq!(a.scored, b.scored);
    assert!((a.position_rmse - b.position_rmse).abs() < 1e-9, "{} vs {}", a.position_rmse, b.position_rmse);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn malformed_lines_and_missing_files_are_named() {
    let dir = temp_dir("bad");
    std::fs::write(dir.join("inputs.csv"), "time,v,omega\n0.0,1.0,0.1\n0.1,oops,0.1\n").expect("written");
    std::fs::write(dir.join("obs.csv"), "time,landmark,range,bearing\n").expect("written");
    std::fs::write(dir.join("landmarks.csv"), "id,x,y\n1,0.0,0.0\n").expect("written");
    let err = read_csv(&dir.join("inputs.csv"), &dir.join("obs.csv"), &dir.join("landmarks.csv"), None).unwrap_err();
    assert!(matches!(err, LogError::Parse { line: 3, .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("inputs.csv:3:") && text.contains("column `v`: `oops` is not a finite number"), "{text}");

    std::fs::write(dir.join("inputs.csv"), "time,v,omega\n0.0,1.0\n").expect("written");
    let err = read_csv(&dir.join("inputs.csv"), &dir.join("obs.csv"), &dir.join("landmarks.csv"), None).unwrap_err();
    assert!(err.to_string().contains("inputs.csv:2: expected 3 columns (time, v, omega), found 2"), "{err}");

    let err = read_mrclam(&dir.join("nowhere"), 1).unwrap_err();
    assert!(
        matches!(err, LogError::Io { .. }) && err.to_string().contains("nowhere/Barcodes.dat: cannot read"),
        "{err}"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn configuration_files_keep_defaults_and_reject_unknown_keys() {
    let dir = temp_dir("config");
    std::fs::write(dir.join("ok.toml"), "filter = \"bias\"\n[measurement_std]\nrange = 0.3\nbearing = 0.05\n")
        .expect("written");
    let c = RunConfig::from_file(&dir.join("ok.toml")).expect("valid");
    assert_eq!(c.filter, FilterKind::Bias);
    assert_eq!(c.measurement_std.range, 0.3);
    assert_eq!(c.input_std, RunConfig::default().input_std);
    std::fs::write(dir.join("bad.toml"), "gate = 0.9\n").expect("written");
    let err = RunConfig::from_file(&dir.join("bad.toml")).unwrap_err().to_string();
    assert!(err.contains("bad.toml") && err.contains("unknown field `gate`"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

/// On the real swing the friction estimate settles within 5 s and stays; it lands at 0.86 of the
/// authors' k1 (1.92e-4 against 2.24e-4, for every tuning we tried), so the test asks for 0.7-1.3.
#[test]
fn real_pendulum_friction_is_close_to_the_authors() {
    let samples = read_encoder(&data("pendulum_uw/single_pendulum_free_swing_1kHz.csv.gz")).expect("readable");
    assert_eq!(samples.len(), 55001);
    let r = run_pendulum(&samples, &PendulumConfig::default()).expect("finite run");
    let (k1, sigma) = (*r.k1.last().expect("samples"), *r.sigma.last().expect("samples"));
    assert!((0.7..1.3).contains(&(k1 / AUTHORS_K1)), "k1 = {k1:e}");
    assert!(sigma < 0.1 * PendulumConfig::default().k1_std && sigma < 0.1 * k1, "sigma {sigma:e}");
    let settled: Vec<f64> = r.times.iter().zip(&r.k1).filter(|(t, _)| **t > 5.0).map(|(_, k)| *k).collect();
    assert!(settled.iter().all(|k| (k / k1 - 1.0).abs() < 0.1), "the estimate wanders after 5 s");
    assert!(r.innovation_rms < 1e-3, "the model follows the swing: innovation RMS {}", r.innovation_rms);
}

#[test]
fn the_cli_runs_and_reports_errors_without_panicking() {
    let out = temp_dir("cli");
    let exe = env!("CARGO_BIN_EXE_estimate");
    let ok = std::process::Command::new(exe)
        .args(["mrclam", "--robot", "2", "--filter", "bias-scale", "--out"])
        .arg(&out)
        .arg("--dir")
        .arg(data("mrclam6"))
        .output()
        .expect("runs");
    assert!(ok.status.success(), "{}", String::from_utf8_lossy(&ok.stderr));
    let stdout = String::from_utf8_lossy(&ok.stdout);
    assert!(
        stdout.contains("position RMSE") && stdout.contains("skipped 792 measurements of other robots"),
        "{stdout}"
    );
    for file in ["estimates.csv", "trajectory.svg", "parameters.svg"] {
        assert!(out.join(file).exists(), "{file} missing");
    }
    let bad = std::process::Command::new(exe).args(["mrclam", "--dir", "/nonexistent"]).output().expect("runs");
    assert_eq!(bad.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&bad.stderr);
    assert!(
        stderr.starts_with("error: /nonexistent/Barcodes.dat: cannot read") && !stderr.contains("panicked"),
        "{stderr}"
    );
    std::fs::remove_dir_all(out).ok();
}

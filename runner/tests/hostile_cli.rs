//! The `estimate` command on hostile input and hostile surroundings: signals in the middle of a
//! run, inputs inside the output folder, pipes, times in the wrong unit, a configuration that
//! would apply one robot's pose to five.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("runner-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

fn estimate(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_estimate")).args(args).output().expect("runs")
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A pendulum recording of `n` samples at 1 kHz in the UW layout.
fn recording(path: &Path, n: usize) {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).expect("create"));
    writeln!(f, "time_s,segment,theta_rad").expect("write");
    for k in 0..n {
        let t = k as f64 * 1e-3;
        writeln!(f, "{t:.3},id1,{:.6}", std::f64::consts::PI + 0.3 * (-0.05 * t).exp() * (4.0 * t).cos())
            .expect("write");
    }
}

fn partials(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .expect("dir")
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".partial"))
        .collect()
}

/// Ctrl-C, SIGTERM or SIGHUP in the middle of a run: the process ends with 130, its temporaries
/// (hundreds of MB on a long log) go with it, and the previous run's outputs stay as they were.
#[cfg(unix)]
#[test]
fn a_signal_mid_run_leaves_no_partial_file_and_the_old_outputs() {
    let dir = temp_dir("signal");
    let out = dir.join("out");
    recording(&dir.join("short.csv"), 2_000);
    let short =
        estimate(&["pendulum", "--file", &dir.join("short.csv").to_string_lossy(), "--out", &out.to_string_lossy()]);
    assert!(short.status.success(), "{}", stderr(&short));
    let before = std::fs::read(out.join("estimates.csv")).expect("the first run's estimates");
    recording(&dir.join("long.csv"), 1_500_000);
    for signal in [libc::SIGINT, libc::SIGTERM, libc::SIGHUP] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_estimate"))
            .args(["pendulum", "--file", &dir.join("long.csv").to_string_lossy(), "--out", &out.to_string_lossy()])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn");
        // Wait until the run is writing its temporaries.
        let t0 = std::time::Instant::now();
        while partials(&out).is_empty() && t0.elapsed().as_secs() < 30 {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(!partials(&out).is_empty(), "the run never staged its outputs");
        std::thread::sleep(std::time::Duration::from_millis(100));
        // SAFETY: a signal to the child this test spawned and still owns.
        unsafe {
            libc::kill(child.id() as libc::pid_t, signal);
        }
        let status = child.wait().expect("wait");
        assert_eq!(status.code(), Some(130), "signal {signal}: {status:?}");
        assert!(partials(&out).is_empty(), "signal {signal}: left {:?}", partials(&out));
        assert_eq!(std::fs::read(out.join("estimates.csv")).expect("kept"), before, "signal {signal}");
    }
    std::fs::remove_dir_all(dir).ok();
}

/// The generic CSV layout of a short straight drive past one landmark.
fn csv_log(dir: &Path, t0: f64) {
    let mut inputs = String::from("time,v,omega\n");
    let mut obs = String::from("time,landmark,range,bearing\n");
    let mut truth = String::from("time,x,y,phi\n");
    for k in 0..40 {
        let t = t0 + k as f64 * 0.25;
        inputs.push_str(&format!("{t},0.5,0.0\n"));
        truth.push_str(&format!("{t},{},0.0,0.0\n", 0.125 * k as f64));
        if k % 2 == 1 {
            obs.push_str(&format!("{t},7,{},0.0\n", 5.0 - 0.125 * k as f64));
        }
    }
    std::fs::write(dir.join("inputs.csv"), inputs).expect("write");
    std::fs::write(dir.join("obs.csv"), obs).expect("write");
    std::fs::write(dir.join("truth.csv"), truth).expect("write");
    std::fs::write(dir.join("landmarks.csv"), "landmark,xa,ya\n7,5.0,0.0\n").expect("write");
}

fn csv_args<'a>(dir: &'a Path, out: &'a Path) -> Vec<String> {
    let p = |n: &str| dir.join(n).to_string_lossy().into_owned();
    vec![
        "csv".into(),
        "--inputs".into(),
        p("inputs.csv"),
        "--observations".into(),
        p("obs.csv"),
        "--landmarks".into(),
        p("landmarks.csv"),
        "--truth".into(),
        p("truth.csv"),
        "--out".into(),
        out.to_string_lossy().into_owned(),
    ]
}

fn estimate_owned(args: &[String]) -> std::process::Output {
    estimate(&args.iter().map(String::as_str).collect::<Vec<_>>())
}

/// A log inside the output folder is refused before anything is written: the run would replace it.
#[test]
fn an_input_inside_the_output_folder_is_refused() {
    let dir = temp_dir("inside");
    csv_log(&dir, 0.0);
    let ok = estimate_owned(&csv_args(&dir, &dir.join("out")));
    assert!(ok.status.success(), "{}", stderr(&ok));
    let before = std::fs::read(dir.join("inputs.csv")).expect("read");
    let o = estimate_owned(&csv_args(&dir, &dir));
    assert!(!o.status.success());
    assert!(stderr(&o).contains("cannot read an input inside the output folder"), "{}", stderr(&o));
    assert_eq!(std::fs::read(dir.join("inputs.csv")).expect("read"), before);
    assert!(!dir.join("estimates.csv").exists());
    // The pendulum too.
    recording(&dir.join("rec.csv"), 100);
    let o = estimate(&["pendulum", "--file", &dir.join("rec.csv").to_string_lossy(), "--out", &dir.to_string_lossy()]);
    assert!(stderr(&o).contains("rec.csv: cannot read an input inside the output folder"), "{}", stderr(&o));
    std::fs::remove_dir_all(dir).ok();
}

/// Times of 1e17 s (nanoseconds given as seconds) are named by file and line, with the hint.
#[test]
fn times_in_nanoseconds_are_named_by_file_and_line() {
    let dir = temp_dir("nanoseconds");
    csv_log(&dir, 1e17);
    let o = estimate_owned(&csv_args(&dir, &dir.join("out")));
    let e = stderr(&o);
    assert!(e.contains("inputs.csv:2: time 1e17 s") && e.contains("microseconds or nanoseconds"), "{e}");
    std::fs::remove_dir_all(dir).ok();
}

/// A truth file in reverse order (or any file out of order) is an error naming its first row
/// out of order, not a run of 0 s with every row skipped.
#[test]
fn a_reversed_truth_file_is_an_error_not_an_empty_run() {
    let dir = temp_dir("reversed");
    csv_log(&dir, 0.0);
    let text = std::fs::read_to_string(dir.join("truth.csv")).expect("read");
    let mut lines: Vec<&str> = text.lines().collect();
    lines[1..].reverse();
    std::fs::write(dir.join("truth.csv"), lines.join("\n") + "\n").expect("write");
    let o = estimate_owned(&csv_args(&dir, &dir.join("out")));
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(e.contains("truth.csv:") && e.contains("must be in time order"), "{e}");
    std::fs::remove_dir_all(dir).ok();
}

/// Header-only inputs or landmarks are errors naming the file, not a run with zero input.
#[test]
fn header_only_inputs_or_landmarks_are_errors() {
    let dir = temp_dir("header-only");
    csv_log(&dir, 0.0);
    std::fs::write(dir.join("landmarks.csv"), "landmark,xa,ya\n").expect("write");
    let e = stderr(&estimate_owned(&csv_args(&dir, &dir.join("out"))));
    assert!(e.contains("landmarks.csv: the file has a header but no rows"), "{e}");
    csv_log(&dir, 0.0);
    std::fs::write(dir.join("inputs.csv"), "time,v,omega\n").expect("write");
    let e = stderr(&estimate_owned(&csv_args(&dir, &dir.join("out"))));
    assert!(e.contains("inputs.csv: the file has a header but no rows"), "{e}");
    std::fs::remove_dir_all(dir).ok();
}

/// `mrclam-table` runs five robots: one `[initial_pose]` cannot be all of theirs.
#[test]
fn mrclam_table_refuses_one_initial_pose_for_five_robots() {
    let dir = temp_dir("table");
    std::fs::write(dir.join("c.toml"), "[initial_pose]\nx = 1.0\ny = 2.0\nphi = 0.0\n").expect("write");
    let data = Path::new(env!("CARGO_MANIFEST_DIR")).join("../data/mrclam6");
    let o = estimate(&[
        "mrclam-table",
        "--dir",
        &data.to_string_lossy(),
        "--config",
        &dir.join("c.toml").to_string_lossy(),
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("[initial_pose] is one robot's start pose"), "{}", stderr(&o));
    std::fs::remove_dir_all(dir).ok();
}

/// The pendulum reads its recording twice (the start, then the run): a pipe is refused with a
/// clear error, not read half and reported as "unknown column".
#[cfg(unix)]
#[test]
fn the_pendulum_on_a_pipe_is_refused() {
    let dir = temp_dir("pipe");
    let fifo = dir.join("rec.csv");
    let c = std::ffi::CString::new(fifo.to_string_lossy().as_bytes()).expect("path");
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let mut child = Command::new(env!("CARGO_BIN_EXE_estimate"))
        .args(["pendulum", "--file", &fifo.to_string_lossy(), "--out", &dir.join("out").to_string_lossy()])
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let t0 = std::time::Instant::now();
    while child.try_wait().expect("wait").is_none() {
        assert!(t0.elapsed().as_secs() < 30, "the run blocks on the pipe");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let o = child.wait_with_output().expect("output");
    assert!(stderr(&o).contains("rec.csv: cannot read it twice: a pipe or device; give a file"), "{}", stderr(&o));
    std::fs::remove_dir_all(dir).ok();
}

/// `--gate-probability 1` is the whole distribution: no gate, so an outlier 100 m off is taken.
#[test]
fn a_gate_probability_of_one_turns_the_gate_off() {
    let dir = temp_dir("ungated");
    csv_log(&dir, 0.0);
    let mut obs = std::fs::read_to_string(dir.join("obs.csv")).expect("read");
    obs.push_str("10.0,7,100.0,0.0\n");
    std::fs::write(dir.join("obs.csv"), obs).expect("write");
    let mut args = csv_args(&dir, &dir.join("out"));
    let gated = estimate_owned(&args);
    assert!(
        String::from_utf8_lossy(&gated.stdout).contains("20 accepted, 1 gated"),
        "{}",
        String::from_utf8_lossy(&gated.stdout)
    );
    args.extend(["--gate-probability".into(), "1".into()]);
    let o = estimate_owned(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        String::from_utf8_lossy(&o.stdout).contains("21 accepted, 0 gated"),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    args.pop();
    args.push("1.5".into());
    assert!(stderr(&estimate_owned(&args)).contains("gate_probability"));
    std::fs::remove_dir_all(dir).ok();
}

/// A configuration's parse error quotes its line: control characters in it are escaped, never
/// written raw to the terminal.
#[test]
fn a_configuration_error_escapes_control_characters() {
    let dir = temp_dir("toml-escape");
    csv_log(&dir, 0.0);
    std::fs::write(dir.join("c.toml"), "[noise]\n\"\u{1b}[31mkey\" = 1\n").expect("write");
    let mut args = csv_args(&dir, &dir.join("out"));
    args.extend(["--config".into(), dir.join("c.toml").to_string_lossy().into_owned()]);
    let e = stderr(&estimate_owned(&args));
    assert!(e.contains("c.toml") && !e.contains('\u{1b}') && e.contains("\\u{1b}"), "{e:?}");
    std::fs::remove_dir_all(dir).ok();
}

/// Another pendulum's recording under the UW constants: the summary says the gate refused most
/// of it, lockout detection is on, and no ratio to the UW authors' friction is printed (it would
/// mean nothing); a reference from the configuration is named as such. The UW recording, run by
/// default, is divided by the authors' k1.
#[test]
fn only_the_uw_recording_is_compared_with_the_uw_authors_friction() {
    let dir = temp_dir("other-pendulum");
    recording(&dir.join("other.csv"), 20_000);
    let file = dir.join("other.csv").to_string_lossy().into_owned();
    let o = estimate(&["pendulum", "--file", &file, "--out", &dir.join("a").to_string_lossy()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(text.contains("  SUSPECT Encoder: ") && text.contains("measurements refused ("), "{text}");
    assert!(!text.contains("lockout detection off"), "{text}");
    assert!(!text.contains("k1 / "), "{text}");

    std::fs::write(dir.join("p.toml"), "reference_k1 = 1e-2\n").expect("write");
    let config = dir.join("p.toml").to_string_lossy().into_owned();
    let o = estimate(&["pendulum", "--file", &file, "--config", &config, "--out", &dir.join("b").to_string_lossy()]);
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(text.contains("  k1 / reference_k1 (1.0000e-2) = "), "{text}");

    let o = Command::new(env!("CARGO_BIN_EXE_estimate"))
        .current_dir(Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .args(["pendulum", "--out", &dir.join("uw").to_string_lossy()])
        .output()
        .expect("runs");
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(text.contains("  no lockout\n"), "{text}");
    assert!(text.contains("  k1 / the UW authors' k1 (2.2394e-4) = 0.8"), "{text}");
    std::fs::remove_dir_all(dir).ok();
}

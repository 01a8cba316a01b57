//! Hostile logs: every one ends in a clear error that names the file and the line (or a counted,
//! reported skip), in time bounded by the input's size, and never in a panic or a hang. One test per
//! class of the bad-input issue; a property test throws generated lines at the readers.

use estimator_core::{InputNoise, ProcessNoise};
use estimator_replay::{KeyTable, Replay, ReplayError, Report, Settings};
use models::commanded::*;
use proptest::prelude::*;
use std::io::Write;
use std::path::{Path, PathBuf};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("replay-hostile-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn ekf() -> BiasEkf {
    BiasEkf::new(BiasEkfInit {
        mean: BiasEkfAugmented { x: 0.0, y: 0.0, phi: 0.0, b: 0.0 },
        std: BiasEkfAugmented { x: 0.1, y: 0.1, phi: 0.1, b: 0.01 },
        process_noise: ProcessNoise::default(),
        input_noise: InputNoise::Density(CommandedUnicycleInput { v: 0.05, omega: 0.05 }),
        params: CommandedUnicycleParams::default(),
        noise: CommandedUnicycleNoise { range_bearing: RangeBearing { range: 0.2, bearing: 0.1 } },
    })
    .expect("valid")
}

/// A landmark at (5, 0); the robot drives along x at 0.5 m/s and sees it every 0.5 s.
fn good_log(d: &Path) {
    let mut inputs = String::from("time,v,omega\n");
    let mut obs = String::from("time,range,bearing,xa,ya\n");
    for k in 0..40 {
        let t = k as f64 * 0.25;
        inputs.push_str(&format!("{t},0.5,0.0\n"));
        if k % 2 == 1 {
            obs.push_str(&format!("{t},{},0.0,5.0,0.0\n", 5.0 - 0.5 * t));
        }
    }
    std::fs::write(d.join("inputs.csv"), inputs).expect("write");
    std::fs::write(d.join("obs.csv"), obs).expect("write");
}

fn replay(d: &Path, settings: Settings) -> Result<Report, ReplayError> {
    Replay::new(ekf())
        .settings(settings)
        .inputs(d.join("inputs.csv"))?
        .observation::<RangeBearing, _, _>(d.join("obs.csv"))?
        .run(None)
}

/// The good log with `truth.csv` beside it, ready to run.
fn with_truth(d: &Path) -> Result<Replay<BiasEkfSpec, 3, 2, 2, 4>, ReplayError> {
    Replay::new(ekf())
        .inputs(d.join("inputs.csv"))?
        .observation::<RangeBearing, _, _>(d.join("obs.csv"))?
        .truth(d.join("truth.csv"))
}

fn err(d: &Path, settings: Settings) -> String {
    replay(d, settings).expect_err("must be rejected").to_string()
}

#[test]
fn a_good_log_runs_and_reordered_columns_give_the_same_estimate() {
    let d = dir("good");
    good_log(&d);
    let a = replay(&d, Settings::default()).expect("runs");
    assert_eq!(a.streams[0].accepted, 20);
    assert!((a.estimate[0] - 4.875).abs() < 0.1, "x = {}", a.estimate[0]);
    // The same files with their columns in another order.
    let text = std::fs::read_to_string(d.join("obs.csv")).expect("read");
    let swapped: String = text
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            format!("{},{},{},{},{}\n", f[4], f[2], f[0], f[3], f[1])
        })
        .collect();
    std::fs::write(d.join("obs.csv"), swapped).expect("write");
    let b = replay(&d, Settings::default()).expect("runs");
    assert_eq!(a.estimate, b.estimate);
}

#[test]
fn a_gap_far_too_long_is_an_error_that_gives_the_span_not_a_hang() {
    let d = dir("gap");
    good_log(&d);
    let mut f = std::fs::OpenOptions::new().append(true).open(d.join("inputs.csv")).expect("open");
    writeln!(f, "1000000000.0,0.5,0.0").expect("write");
    let e = err(&d, Settings { snapshot_period: Some(0.1), ..Settings::default() });
    assert!(e.contains("inputs.csv:42:") && e.contains("a gap of 1.0") && e.contains("max_gap"), "{e}");
}

#[test]
fn times_in_microseconds_are_rejected_not_looped_over() {
    let d = dir("micro");
    std::fs::write(d.join("inputs.csv"), "time,v,omega\n1248444188949000,0.1,0.0\n1248444189001000,0.1,0.0\n")
        .expect("write");
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n").expect("write");
    let e = err(&d, Settings { snapshot_period: Some(0.1), ..Settings::default() });
    assert!(e.contains("inputs.csv:2:") && e.contains("microseconds or nanoseconds"), "{e}");
    // 2^50 s and beyond, where adding 0.1 s no longer changes a double.
    std::fs::write(d.join("inputs.csv"), format!("time,v,omega\n{},0.1,0.0\n", 2f64.powi(50))).expect("write");
    assert!(err(&d, Settings::default()).contains("microseconds"));
}

#[test]
fn settings_that_would_hang_or_panic_are_rejected_before_reading() {
    let d = dir("settings");
    good_log(&d);
    for (s, name) in [
        (Settings { snapshot_period: Some(0.0), ..Settings::default() }, "snapshot_period"),
        (Settings { snapshot_period: Some(1e-7), ..Settings::default() }, "snapshot_period"),
        (Settings { gate_probability: Some(1.5), ..Settings::default() }, "gate_probability"),
        (Settings { gate_probability: Some(f64::NAN), ..Settings::default() }, "gate_probability"),
        (Settings { gate_probability: Some(-0.1), ..Settings::default() }, "gate_probability"),
        (Settings { max_step: Some(0.0), ..Settings::default() }, "max_step"),
        (Settings { max_gap: f64::INFINITY, ..Settings::default() }, "max_gap"),
    ] {
        let e = err(&d, s);
        assert!(e.starts_with(&format!("invalid setting `{name}`")), "{e}");
    }
    // A snapshot grid that would write more rows than allowed stops with advice, not a full disk.
    let e = err(&d, Settings { snapshot_period: Some(0.005), max_rows: 1000, ..Settings::default() });
    assert!(e.starts_with("invalid setting `max_rows`") && e.contains("raise max_rows or the snapshot period"), "{e}");
}

#[test]
fn one_huge_line_or_a_gzip_bomb_stops_at_the_line_limit() {
    let d = dir("bomb");
    good_log(&d);
    // 64 MiB of digits on one line, compressed to a few hundred kB.
    let mut gz = flate2::write::GzEncoder::new(
        std::fs::File::create(d.join("inputs.csv")).expect("create"),
        flate2::Compression::best(),
    );
    gz.write_all(b"time,v,omega\n").expect("write");
    let chunk = vec![b'9'; 1 << 20];
    for _ in 0..64 {
        gz.write_all(&chunk).expect("write");
    }
    gz.finish().expect("finish");
    let e = err(&d, Settings::default());
    assert!(e.contains("inputs.csv") && e.contains("a line longer than"), "{e}");
}

#[test]
fn every_member_of_a_multi_member_gzip_is_read() {
    let d = dir("members");
    good_log(&d);
    let plain = replay(&d, Settings::default()).expect("runs");
    let text = std::fs::read(d.join("inputs.csv")).expect("read");
    let (head, tail) = text.split_at(text.len() / 2);
    let cut = head.iter().rposition(|&b| b == b'\n').expect("a line") + 1;
    let (first, second) = (&text[..cut], [&head[cut..], tail].concat());
    let mut out = std::fs::File::create(d.join("inputs.csv")).expect("create");
    for part in [first, &second[..]] {
        let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
        gz.write_all(part).expect("write");
        out.write_all(&gz.finish().expect("finish")).expect("write");
    }
    drop(out);
    let members = replay(&d, Settings::default()).expect("runs");
    assert_eq!(members.input_rows, plain.input_rows);
    assert_eq!(members.estimate, plain.estimate);
}

fn keyed(d: &Path, table: &str) -> Result<Report, ReplayError> {
    std::fs::write(d.join("landmarks.csv"), table).expect("write");
    let keys = KeyTable::read(
        estimator_replay::Table::csv(&d.join("landmarks.csv"), Default::default())?,
        "landmark",
        &["xa", "ya"],
    )?;
    Replay::new(ekf())
        .inputs(d.join("inputs.csv"))?
        .observation_keyed::<RangeBearing, _, _>(d.join("keyed.csv"), "landmark", keys)?
        .run(None)
}

#[test]
fn ids_are_integers_and_defined_once() {
    let d = dir("ids");
    good_log(&d);
    std::fs::write(
        d.join("keyed.csv"),
        "time,landmark,range,bearing\n0.25,7,4.9,0.0\n0.5,-1,4.8,0.0\n0.75,8,4.6,0.0\n",
    )
    .expect("write");
    let r = keyed(&d, "landmark,xa,ya\n7,5.0,0.0\n").expect("runs");
    // -1 and 8 are in no table: skipped, counted and named, not cast to another landmark.
    assert_eq!((r.streams[0].accepted, r.streams[0].unknown_keys), (1, 2));
    assert_eq!(r.streams[0].unknown_examples, vec![-1, 8]);
    let e = keyed(&d, "landmark,xa,ya\n7,5.0,0.0\n7,6.0,0.0\n").unwrap_err().to_string();
    assert!(e.contains("landmarks.csv:3: duplicate landmark 7: it is already defined on line 2"), "{e}");
    for bad in ["1.9", "1e12x", "4294967296.5"] {
        let e = keyed(&d, &format!("landmark,xa,ya\n{bad},5.0,0.0\n")).unwrap_err().to_string();
        assert!(e.contains("landmarks.csv:2: column `landmark`") && e.contains("is not an integer id"), "{e}");
    }
}

#[test]
fn an_empty_log_or_one_that_ends_before_the_start_is_an_error() {
    let d = dir("empty");
    std::fs::write(d.join("inputs.csv"), "time,v,omega\n").expect("write");
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n").expect("write");
    assert!(err(&d, Settings::default()).contains("nothing to replay"));
    good_log(&d);
    assert!(err(&d, Settings { start: Some(100.0), ..Settings::default() }).contains("nothing to replay"));
}

#[test]
fn negative_times_are_events_like_any_other() {
    let d = dir("negative");
    std::fs::write(d.join("inputs.csv"), "time,v,omega\n-2.0,0.5,0.0\n-1.0,0.5,0.0\n").expect("write");
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n-1.5,4.0,0.0,5.0,0.0\n-0.5,3.5,0.0,5.0,0.0\n")
        .expect("write");
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!((r.streams[0].accepted, r.span), (2, (-2.0, -0.5)));
}

#[test]
fn rows_before_the_start_and_rows_back_in_time_are_counted_and_reported() {
    let d = dir("order");
    good_log(&d);
    let mut f = std::fs::OpenOptions::new().append(true).open(d.join("obs.csv")).expect("open");
    writeln!(f, "1.0,4.5,0.0,5.0,0.0").expect("write");
    drop(f);
    let r = replay(&d, Settings { start: Some(2.0), ..Settings::default() }).expect("runs");
    let s = &r.streams[0];
    assert_eq!((s.before_start, s.late, s.first_late_line), (4, 1, Some(22)));
    let text = r.to_string();
    assert!(text.contains("1 went back in time") && text.contains("4 before the start skipped"), "{text}");
}

#[test]
fn long_values_are_shortened_in_messages() {
    let d = dir("long");
    good_log(&d);
    let long = "7".repeat(500_000);
    std::fs::write(d.join("inputs.csv"), format!("time,v,omega\n0.0,{long}x,0.0\n")).expect("write");
    let e = err(&d, Settings::default());
    assert!(e.len() < 200 && e.contains("inputs.csv:2: column `v`") && e.contains("(500001 bytes)"), "{e}");
}

#[test]
fn a_measurement_the_filter_rejects_is_counted_and_leaves_it_unchanged() {
    let d = dir("invalid");
    good_log(&d);
    // A landmark exactly at the robot's start: the bearing is undefined there.
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n0.0,0.0,0.0,0.0,0.0\n").expect("write");
    let with = replay(&d, Settings::default()).expect("runs");
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n").expect("write");
    let without = replay(&d, Settings::default()).expect("runs");
    assert_eq!(with.streams[0].invalid, 1);
    assert!(with.streams[0].first_invalid.as_deref().is_some_and(|r| r.starts_with("line 2:")));
    assert_eq!(with.estimate, without.estimate);
    assert_eq!(with.sigma, without.sigma);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, ..ProptestConfig::default() })]

    /// Generated lines, from plausible to garbage, never panic and never hang: the reader either
    /// runs or names the file and a line.
    #[test]
    fn generated_lines_give_ok_or_an_error_with_a_location(
        lines in proptest::collection::vec(
            prop_oneof![
                "[0-9]{1,3}\\.[0-9]{1,3},[0-9.eE+-]{1,8},[0-9.eE+-]{1,8}",
                "[-0-9.,eEnaif ]{0,30}",
                Just("1e308,1e308,-1e308".to_string()),
                Just("nan,inf,-inf".to_string()),
                Just("0.1,,".to_string()),
                Just("\"0.1\",1,1".to_string()),
            ],
            0..30,
        ),
        header in prop_oneof![Just("time,v,omega"), Just("omega,time,v"), Just("time,v"), Just("time,v,omega,extra"), Just("")],
    ) {
        let d = dir("prop");
        good_log(&d);
        let mut text = format!("{header}\n");
        for l in &lines {
            text.push_str(l);
            text.push('\n');
        }
        std::fs::write(d.join("inputs.csv"), text).expect("write");
        if let Err(e) = replay(&d, Settings { snapshot_period: Some(0.5), ..Settings::default() }) {
            let m = e.to_string();
            prop_assert!(m.contains("inputs.csv") || m.starts_with("invalid setting") || m.contains("obs.csv"), "{}", m);
        }
    }
}

/// Ten idle gaps of 599 s (each under max_gap) with 0.1 s snapshots and 0.05 s steps: each look
/// continues from the last one, so this is 60 000 snapshots of one step each, not a re-prediction
/// of the whole gap for every snapshot (which took minutes).
#[test]
fn long_idle_gaps_with_dense_snapshots_cost_one_pass() {
    let d = dir("idle");
    let inputs: String = (0..11).map(|k| format!("{},0.0,0.0\n", k as f64 * 599.0)).collect();
    std::fs::write(d.join("inputs.csv"), format!("time,v,omega\n{inputs}")).expect("write");
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n").expect("write");
    let r =
        replay(&d, Settings { snapshot_period: Some(0.1), max_step: Some(0.05), ..Settings::default() }).expect("runs");
    assert_eq!(r.input_rows, 11);
    assert!(r.path.len() > 1000, "{} snapshot points kept", r.path.len());
    // The snapshots are looks: the filter itself only moved at the inputs.
    let direct = replay(&d, Settings { max_step: Some(0.05), ..Settings::default() }).expect("runs");
    assert_eq!(r.estimate, direct.estimate);
    assert_eq!(r.sigma, direct.sigma);
}

#[test]
fn a_header_of_absurd_width_and_ambiguous_renames_are_errors() {
    let d = dir("header");
    good_log(&d);
    let wide: Vec<String> = (0..20_000).map(|i| format!("c{i}")).collect();
    std::fs::write(d.join("inputs.csv"), format!("{}\n", wide.join(","))).expect("write");
    assert!(err(&d, Settings::default()).contains("20000 columns; a log has at most 10000"));
    std::fs::write(d.join("t.csv"), "time_s,time,angle\n0,0,0\n").expect("write");
    let mut t = estimator_replay::Table::csv(&d.join("t.csv"), Default::default()).expect("opens");
    let e = t.rename("time_s", "time").unwrap_err().to_string();
    assert!(e.contains("t.csv: the header has both `time_s` and `time`"), "{e}");
}

#[test]
fn update_rows_count_against_the_row_limit_too() {
    let d = dir("rows");
    good_log(&d);
    let e = err(&d, Settings { max_rows: 10, ..Settings::default() });
    assert!(e.contains("would exceed 10 rows"), "{e}");
}

/// Comment lines are skipped but counted, so rows that start with `#` never vanish unseen; a data
/// row with the wrong number of fields is still an error naming its line.
#[test]
fn comment_lines_are_counted_and_rows_still_checked() {
    let d = dir("comments");
    good_log(&d);
    let text = std::fs::read_to_string(d.join("inputs.csv")).expect("read");
    let commented: String = text
        .lines()
        .enumerate()
        .map(|(i, l)| if i > 0 && i % 4 == 0 { format!("#{l}\n") } else { format!("{l}\n") })
        .collect();
    std::fs::write(d.join("inputs.csv"), format!("{commented}# a note, with, commas\n")).expect("write");
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!((r.input_rows, r.input_comments), (30, 11));
    assert!(r.to_string().contains("comment lines skipped: 11 in the inputs"));
    std::fs::write(d.join("inputs.csv"), "time,v,omega\n0.0,1.0,0.0\n0.5,1.0\n").expect("write");
    assert!(err(&d, Settings::default()).contains("inputs.csv:3: expected 3 fields (time, v, omega), found 2"));
}

/// A truth row so far off that its squared error overflows is not scored (it would make every RMSE
/// infinite): it is counted and its line named; the other rows are scored as usual.
#[test]
fn an_absurd_truth_row_is_not_scored_but_named() {
    let d = dir("truth");
    good_log(&d);
    let mut truth = String::from("time,x,y,phi\n");
    for k in 0..20 {
        let t = k as f64 * 0.5;
        let x = if k == 7 { 1e200 } else { 0.5 * t };
        truth.push_str(&format!("{t},{x},0.0,0.0\n"));
    }
    std::fs::write(d.join("truth.csv"), truth).expect("write");
    let r = with_truth(&d).and_then(|r| r.run(None)).expect("runs");
    let s = r.score.as_ref().expect("scored");
    assert_eq!((s.count, s.unscored, s.first_unscored), (19, 1, Some(9)));
    assert!(r.rmse("x").is_some_and(|v| v.is_finite() && v < 0.5), "{:?}", r.rmse("x"));
    assert!(r.to_string().contains("1 truth rows not scored: their error overflows (the first on line 9)"));
}

/// With a parameter in the truth, its plot shows the truth beside the estimate; without, it does not.
#[test]
fn a_parameters_truth_is_drawn_beside_its_estimate() {
    let d = dir("plot");
    good_log(&d);
    let run = |truth: &str| {
        std::fs::write(d.join("truth.csv"), truth).expect("write");
        with_truth(&d).and_then(|r| r.run_to(d.join("out"))).expect("runs");
        std::fs::read_to_string(d.join("out/parameters.svg")).expect("plot")
    };
    assert!(run("time,x,b\n0.0,0.0,0.0\n5.0,2.5,0.0\n").contains("truth"));
    assert!(!run("time,x\n0.0,0.0\n5.0,2.5\n").contains("truth"));
}

//! Hostile logs: every one ends in a clear error that names the file and the line (or a counted,
//! reported skip), in time bounded by the input's size, and never in a panic or a hang. One test per
//! class of the bad-input issue; a property test throws generated lines at the readers.

mod common;

use common::{dir, ekf, good_log, keyed_replay, landmarks, replay, rewrite_lines};
use estimator_replay::{Replay, ReplayError, Report, Settings};
use models::commanded::*;
use proptest::prelude::*;
use std::io::Write;
use std::path::Path;

/// The good log with `truth.csv` beside it, ready to run.
fn with_truth(d: &Path) -> Result<Replay<BiasEkf, 3, 2, 2, 4, 4>, ReplayError> {
    Replay::new(ekf())
        .inputs(d.join("inputs.csv"))?
        .observation(RangeBearing::observed(), d.join("obs.csv"))?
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
    assert!(
        e.contains("inputs.csv:42:")
            && e.contains("is 1.0")
            && e.contains("s after the previous event of the log")
            && e.contains("max_gap"),
        "{e}"
    );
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
    keyed_replay(d, landmarks(d, table)?)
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
    let e = err(&d, Settings::default());
    assert!(e.contains("inputs.csv: the file has a header but no rows"), "{e}");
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

/// A comment is a line whose first non-blank character is `#`, whatever it holds: an unbalanced
/// quote in one (`#exported by tool,"v2.1`) swallowed every row after it. Now every row is used,
/// in the inputs, the measurements and the truth, and the comments are counted.
#[test]
fn a_comment_with_an_unbalanced_quote_swallows_no_row() {
    let d = dir("quote-comment");
    good_log(&d);
    let quote = |text: String| -> String {
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        lines.insert(0, "#exported by tool,\"v2.1".into());
        lines.insert(5, "  # calibrated \"on site".into());
        lines.insert(9, "#,\"".into());
        lines.join("\n") + "\n"
    };
    for f in ["inputs.csv", "obs.csv"] {
        let text = std::fs::read_to_string(d.join(f)).expect("read");
        std::fs::write(d.join(f), quote(text)).expect("write");
    }
    let truth: String = (0..20).map(|k| format!("{},{},0.0,0.0\n", k as f64 * 0.5, 0.25 * k as f64)).collect();
    std::fs::write(d.join("truth.csv"), quote(format!("time,x,y,phi\n{truth}"))).expect("write");
    let r = with_truth(&d).and_then(|r| r.run(None)).expect("runs");
    assert_eq!((r.input_rows, r.input_comments, r.truth_comments), (40, 3, 3));
    assert_eq!((r.streams[0].rows, r.streams[0].accepted, r.streams[0].comments), (20, 20, 3));
    assert_eq!(r.score.as_ref().map(|s| s.count), Some(20));
    // A quoted field holding a line break that starts with `#` is a field, not a comment.
    std::fs::write(d.join("inputs.csv"), "time,v,omega\n0.0,\"0.5\n#x\",0.0\n").expect("write");
    let e = err(&d, Settings::default());
    assert!(e.contains("inputs.csv:2: column `v`"), "{e}");
}

/// A quote left open, followed by many short lines: the row is cut at the row limit (1 MiB) with
/// an error naming the line it began on, instead of growing in memory (2 GB for a 2 MB gzip).
#[test]
fn a_quote_left_open_stops_at_the_row_limit() {
    let d = dir("open-quote");
    good_log(&d);
    let mut gz = flate2::write::GzEncoder::new(
        std::fs::File::create(d.join("inputs.csv")).expect("create"),
        flate2::Compression::best(),
    );
    gz.write_all(b"time,v,omega\n0.0,0.5,0.0\n0.25,\"0.5\n").expect("write");
    let chunk = b"1\n".repeat(1 << 16);
    for _ in 0..64 {
        gz.write_all(&chunk).expect("write");
    }
    gz.finish().expect("finish");
    let e = err(&d, Settings::default());
    assert!(e.contains("inputs.csv:3: a quoted field opened in this row is still open after 1048576 bytes"), "{e}");
}

/// A file whose rows are not in time order (reversed, or sorted by another column) is an error
/// naming its first row out of order; a few swapped rows are skipped and reported.
#[test]
fn rows_out_of_time_order_are_an_error_beyond_a_few() {
    let d = dir("order-all");
    good_log(&d);
    let text = std::fs::read_to_string(d.join("inputs.csv")).expect("read");
    let mut lines: Vec<&str> = text.lines().collect();
    lines[1..].reverse();
    std::fs::write(d.join("inputs.csv"), lines.join("\n") + "\n").expect("write");
    let e = err(&d, Settings::default());
    assert!(
        e.contains("inputs.csv:3: time 9.5 s is earlier than 9.75 s on line 2") && e.contains("must be in time order"),
        "{e}"
    );
    // Sorted by range instead of time: the same error, in the measurements.
    good_log(&d);
    let text = std::fs::read_to_string(d.join("obs.csv")).expect("read");
    let mut lines: Vec<&str> = text.lines().collect();
    lines[1..].sort_by(|a, b| a.split(',').nth(1).cmp(&b.split(',').nth(1)));
    std::fs::write(d.join("obs.csv"), lines.join("\n") + "\n").expect("write");
    let e = err(&d, Settings::default());
    assert!(e.contains("obs.csv:3:") && e.contains("must be in time order"), "{e}");
    // Ten swapped pairs: skipped, counted and reported with the first line.
    good_log(&d);
    let text = std::fs::read_to_string(d.join("inputs.csv")).expect("read");
    let mut lines: Vec<&str> = text.lines().collect();
    for k in 0..10 {
        lines.swap(2 + 3 * k, 3 + 3 * k);
    }
    std::fs::write(d.join("inputs.csv"), lines.join("\n") + "\n").expect("write");
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!((r.input_rows, r.inputs_late, r.inputs_first_late), (30, 10, Some(4)));
    assert!(r.to_string().contains("10 input rows went back in time and were skipped (the first on line 4)"));
    // One more is an error.
    lines.swap(35, 36);
    std::fs::write(d.join("inputs.csv"), lines.join("\n") + "\n").expect("write");
    let e = err(&d, Settings::default());
    assert!(e.contains("inputs.csv:4:") && e.contains("10 more rows after it are out of order"), "{e}");
}

/// The start is the earliest row of every stream, whichever file holds it.
#[test]
fn the_start_is_the_earliest_row_of_any_stream() {
    let d = dir("earliest");
    good_log(&d);
    let mut f = std::fs::OpenOptions::new().write(true).truncate(true).open(d.join("obs.csv")).expect("open");
    writeln!(f, "time,range,bearing,xa,ya\n-3.0,5.0,0.0,5.0,0.0\n0.25,4.9,0.0,5.0,0.0").expect("write");
    drop(f);
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!(r.span.0, -3.0);
    assert_eq!(r.streams[0].accepted, 2);
}

/// A file that names its columns and holds no row is an error naming it: the inputs, the truth
/// and a key table.
#[test]
fn header_only_files_are_errors() {
    let d = dir("header-only");
    good_log(&d);
    std::fs::write(d.join("truth.csv"), "time,x,y\n# nothing yet\n").expect("write");
    let e = with_truth(&d).and_then(|r| r.run(None)).expect_err("no truth rows").to_string();
    assert!(e.contains("truth.csv: the file has a header but no rows"), "{e}");
    // A measurement file without rows is a run of the process alone, and says so.
    std::fs::write(d.join("obs.csv"), "time,range,bearing,xa,ya\n\n").expect("write");
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!((r.streams[0].rows, r.input_rows), (0, 40));
    assert!(r.to_string().contains("0 rows, 0 accepted"));
    good_log(&d);
    let e = keyed(&d, "landmark,xa,ya\n").expect_err("no landmarks").to_string();
    assert!(e.contains("landmarks.csv: the file has a header but no rows"), "{e}");
}

/// An input inside the output folder is refused before anything is written: the run would
/// replace it.
#[test]
fn an_input_inside_the_output_folder_is_refused() {
    let d = dir("input-in-out");
    good_log(&d);
    let before = std::fs::read(d.join("inputs.csv")).expect("read");
    let e = Replay::new(ekf())
        .inputs(d.join("inputs.csv"))
        .and_then(|r| r.observation(RangeBearing::observed(), d.join("obs.csv")))
        .and_then(|r| r.run_to(&d))
        .expect_err("refused")
        .to_string();
    assert!(e.contains("cannot read an input inside the output folder"), "{e}");
    assert_eq!(std::fs::read(d.join("inputs.csv")).expect("read"), before);
    assert!(!d.join("estimates.csv").exists());
}

/// File names reach messages with their control characters escaped: an ANSI escape in a name
/// cannot recolour or rewrite the terminal.
#[test]
fn control_characters_in_file_names_are_escaped_in_messages() {
    let d = dir("ansi");
    good_log(&d);
    let name = d.join("in\u{1b}[2Jputs.csv");
    std::fs::write(&name, "time,v\n0.0,1.0\n").expect("write");
    let e = Replay::new(ekf()).inputs(&name).err().expect("a missing column").to_string();
    assert!(!e.contains('\u{1b}') && e.contains("in\\u{1b}[2Jputs.csv"), "{e:?}");
}

/// A period or step that is fine by itself but short for max_gap blames max_gap.
#[test]
fn a_max_gap_too_long_for_the_period_is_blamed_on_max_gap() {
    let d = dir("blame");
    good_log(&d);
    let e = err(&d, Settings { max_gap: 1e12, snapshot_period: Some(0.1), ..Settings::default() });
    assert!(e.starts_with("invalid setting `max_gap`: 1e12 s is more than a million snapshot periods"), "{e}");
    let e = err(&d, Settings { max_gap: 1e12, max_step: Some(0.01), ..Settings::default() });
    assert!(e.starts_with("invalid setting `max_gap`: 1e12 s is more than 1e7 steps"), "{e}");
    let e = err(&d, Settings { snapshot_period: Some(1e-9), ..Settings::default() });
    assert!(e.starts_with("invalid setting `snapshot_period`"), "{e}");
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 120, ..ProptestConfig::default() })]

    /// Generated logs of quoted and unquoted fields, comments holding quotes and commas, blank
    /// lines, and rows swapped out of order: every row in order is used, every comment counted,
    /// and rows out of order are skipped and reported up to the limit, then an error naming the
    /// first of them.
    #[test]
    fn generated_quoting_comments_and_orders_are_read_exactly(
        rows in proptest::collection::vec((any::<bool>(), any::<bool>()), 2..40),
        comments in proptest::collection::vec((0usize..40, "[ ]{0,2}#[a-z,\" ]{0,12}"), 0..6),
        blanks in proptest::collection::vec(0usize..40, 0..3),
        swaps in proptest::collection::vec(1usize..40, 0..14),
    ) {
        let d = dir("prop-order");
        good_log(&d);
        let mut order: Vec<usize> = (0..rows.len()).collect();
        for &s in &swaps {
            let s = s % rows.len();
            if s > 0 {
                order.swap(s - 1, s);
            }
        }
        // Expected: a row is late when it is earlier than the latest row before it.
        let mut late = Vec::new();
        let mut latest: Option<usize> = None;
        for (pos, &k) in order.iter().enumerate() {
            match latest {
                Some(l) if k < l => late.push(pos),
                _ => latest = Some(k),
            }
        }
        let mut lines: Vec<String> = order
            .iter()
            .map(|&k| {
                let (qt, qv) = rows[k];
                let t = format!("{}", 0.25 * k as f64);
                let field = |q: bool, v: &str| if q { format!("\"{v}\"") } else { v.to_string() };
                format!("{},{},0.0", field(qt, &t), field(qv, "0.5"))
            })
            .collect();
        // Comments and blank lines go in from the end, so earlier positions stay right.
        let mut extra: Vec<(usize, String)> = comments.iter().map(|(p, c)| (*p, c.clone())).collect();
        extra.extend(blanks.iter().map(|p| (*p, String::new())));
        extra.sort_by_key(|e| std::cmp::Reverse(e.0));
        for (p, c) in &extra {
            lines.insert((*p).min(lines.len()), c.clone());
        }
        let text = format!("time,v,omega\n{}\n", lines.join("\n"));
        std::fs::write(d.join("inputs.csv"), &text).expect("write");
        let result = replay(&d, Settings::default());
        let line_of = |pos: usize| -> u64 {
            // The file line of the pos-th data row.
            let mut seen = 0;
            for (i, l) in text.lines().enumerate().skip(1) {
                if !l.trim().is_empty() && !l.trim_start().starts_with('#') {
                    if seen == pos {
                        return i as u64 + 1;
                    }
                    seen += 1;
                }
            }
            0
        };
        if late.len() <= 10 {
            let r = result.map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(r.input_rows, rows.len() - late.len());
            prop_assert_eq!(r.inputs_late, late.len());
            prop_assert_eq!(r.input_comments, comments.len());
            prop_assert_eq!(r.inputs_first_late, late.first().map(|&p| line_of(p)));
        } else {
            let e = result.expect_err("too many out of order").to_string();
            let expected = format!("inputs.csv:{}:", line_of(late[0]));
            prop_assert!(e.contains(&expected) && e.contains("must be in time order"), "{}", e);
        }
    }
}

/// A sighting with range 0 (the landmark "at the sensor") is refused as invalid, named by line,
/// and changes nothing: the same estimate and sigmas as without it.
#[test]
fn a_sighting_at_range_zero_is_invalid_and_changes_nothing() {
    let d = dir("range-zero");
    good_log(&d);
    let without = replay(&d, Settings::default()).expect("runs");
    let text = std::fs::read_to_string(d.join("obs.csv")).expect("read");
    let mut lines: Vec<&str> = text.lines().collect();
    // At an input's time, so that it splits no predict.
    lines.insert(3, "1.0,0.0,0.3,5.0,0.0");
    std::fs::write(d.join("obs.csv"), lines.join("\n") + "\n").expect("write");
    let with = replay(&d, Settings::default()).expect("runs");
    let s = &with.streams[0];
    assert_eq!((s.invalid, s.accepted), (1, 20));
    let reason = s.first_invalid.as_deref().expect("a reason");
    assert!(reason.starts_with("line 4:") && reason.contains("`range`") && reason.contains("#[positive]"), "{reason}");
    assert_eq!(with.estimate, without.estimate);
    assert_eq!(with.sigma, without.sigma);
}

/// A run whose gate refuses most measurements says so, and one without lockout detection does not
/// claim "no lockout": the pendulum subcommand on another pendulum's recording gated 4615 of 4760
/// samples and printed "no lockout".
#[test]
fn a_run_that_gates_most_measurements_warns_and_says_when_detection_is_off() {
    let d = dir("mostly-gated");
    good_log(&d);
    // Every range 3 m too long: 15 sigma.
    rewrite_lines(&d, "obs.csv", |i, l| {
        if i == 0 {
            return Some(l.to_string());
        }
        let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
        f[1] = format!("{}", f[1].parse::<f64>().expect("range") + 3.0);
        Some(f.join(","))
    });
    let r = replay(&d, Settings { gate_probability: Some(0.999), lockout: None, ..Settings::default() }).expect("runs");
    let s = &r.streams[0];
    assert!(s.gated >= 10 && 2 * s.gated > s.accepted + s.gated, "{} gated of {}", s.gated, s.accepted + s.gated);
    let text = r.to_string();
    assert!(
        text.contains(&format!(": {} of 20 measurements refused ({} gated, 0 invalid", s.gated, s.gated))
            && text.contains("SUSPECT ")
            && text.contains("the estimates rest on the few that passed"),
        "{text}"
    );
    assert!(text.contains("lockout detection off") && !text.contains("no lockout"), "{text}");
    // The good log: no refused share among the suspects, and "no lockout" where detection is on.
    good_log(&d);
    let good = replay(&d, Settings { gate_probability: Some(0.999), ..Settings::default() }).expect("runs");
    assert!(good.health.suspects().all(|i| !i.finding.contains("measurements refused")), "{}", good.health);
    assert!(good.to_string().contains("no lockout"), "{good}");
}

/// The line limit is exact and names the line: a line of 1 MiB is read, one byte more is an error
/// at its line.
#[test]
fn the_line_limit_is_exact_and_names_the_line() {
    let d = dir("line-limit");
    good_log(&d);
    let row = "0.25,0.5,0.0";
    let padded = |len: usize| format!("{row}{}", " ".repeat(len - row.len()));
    std::fs::write(d.join("inputs.csv"), format!("time,v,omega\n0.0,0.5,0.0\n{}\n", padded(1 << 20))).expect("write");
    let r = replay(&d, Settings::default()).expect("a line of exactly 1 MiB is read");
    assert_eq!(r.input_rows, 2);
    std::fs::write(d.join("inputs.csv"), format!("time,v,omega\n0.0,0.5,0.0\n{}\n", padded((1 << 20) + 1)))
        .expect("write");
    let e = err(&d, Settings::default());
    assert!(e.contains("inputs.csv:3: a line longer than 1048576 bytes"), "{e}");
}

/// A column renamed for the model (a layout's `x` read as `xa`) is named in messages as the file
/// names it; bidirectional overrides in values are escaped like control characters.
#[test]
fn messages_name_columns_as_the_file_does_and_escape_overrides() {
    let d = dir("labels");
    let mut t = estimator_replay::Table::csv(
        &{
            std::fs::write(d.join("lm.csv"), "id,x,y\n500,NaN,0\n").expect("write");
            d.join("lm.csv")
        },
        Default::default(),
    )
    .expect("table");
    t.rename("x", "xa").expect("rename");
    assert!(t.advance().expect("row"));
    let e = t.number(1).expect_err("NaN").to_string();
    assert!(e.contains("lm.csv:2: column `x`: `NaN` is not a finite number"), "{e}");
    assert_eq!(estimator_replay::error::escaped("a\u{202e}b\u{1b}"), "a\\u{202e}b\\u{1b}");
}

/// A run in which most measurements are invalid (a start pose far off) warns like one that gates
/// most of them.
#[test]
fn a_run_whose_measurements_are_mostly_invalid_warns() {
    let d = dir("mostly-invalid");
    good_log(&d);
    // Every sighting of a landmark at the sensor's own (predicted) position... at range zero.
    let text = std::fs::read_to_string(d.join("obs.csv")).expect("read");
    let zeroed: Vec<String> = text
        .lines()
        .enumerate()
        .map(|(i, l)| {
            if i == 0 {
                return l.to_string();
            }
            let mut f: Vec<&str> = l.split(',').collect();
            f[1] = "0.0";
            f.join(",")
        })
        .collect();
    std::fs::write(d.join("obs.csv"), zeroed.join("\n") + "\n").expect("write");
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!(r.streams[0].invalid, 20);
    let text = r.to_string();
    assert!(
        text.contains("SUSPECT ") && text.contains(": 20 of 20 measurements refused (0 gated, 20 invalid"),
        "{text}"
    );
}

/// A byte-order mark before a first-line comment does not hide the comment.
#[test]
fn a_byte_order_mark_before_a_comment_is_read_as_one() {
    let d = dir("bom-comment");
    good_log(&d);
    let text = std::fs::read_to_string(d.join("inputs.csv")).expect("read");
    std::fs::write(d.join("inputs.csv"), format!("\u{feff}# exported, \"v2\n{text}")).expect("write");
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!((r.input_rows, r.input_comments), (40, 1));
}

/// The row limit is exact: a quoted field still open after exactly 1 MiB of its row is read
/// (and closed on the next line); one byte more is an error at the row's first line.
#[test]
fn the_row_limit_is_exact() {
    let d = dir("row-limit");
    good_log(&d);
    let open = "0.25,\"0.5\n";
    let write = |spaces: usize| {
        let text = format!("time,v,omega\n0.0,0.5,0.0\n{open}{}\n\",0.0\n", " ".repeat(spaces));
        std::fs::write(d.join("inputs.csv"), text).expect("write");
    };
    // The open row's bytes at the end of its second line: the first line, the spaces, a line break.
    write((1 << 20) - open.len() - 1);
    let r = replay(&d, Settings::default()).expect("a row of exactly 1 MiB while quoted is read");
    assert_eq!(r.input_rows, 2);
    write((1 << 20) - open.len());
    let e = err(&d, Settings::default());
    assert!(e.contains("inputs.csv:3: a quoted field opened in this row is still open after 1048576 bytes"), "{e}");
}

/// Rows at the same time are in order (two landmarks seen in one frame): none is skipped.
#[test]
fn rows_at_the_same_time_are_in_order() {
    let d = dir("same-time");
    good_log(&d);
    let text = std::fs::read_to_string(d.join("obs.csv")).expect("read");
    let doubled: String =
        text.lines().enumerate().map(|(i, l)| if i == 0 { format!("{l}\n") } else { format!("{l}\n{l}\n") }).collect();
    std::fs::write(d.join("obs.csv"), doubled).expect("write");
    let r = replay(&d, Settings::default()).expect("runs");
    assert_eq!((r.streams[0].rows, r.streams[0].accepted, r.streams[0].late), (40, 40, 0));
}

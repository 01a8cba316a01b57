//! The recovery's rules on a scripted stream: the candidate's tries answer as the test says, so
//! each rule (when a lockout opens, how wide a candidate is, when it relocalises, is tested,
//! replaces the filter or is dropped) is checked at its boundary.

use super::*;
use crate::error::ReplayError;
use crate::streams::{Ahead, StreamReport};
use estimator_core::EstimatorError;
use estimator_core::health::Health;
use estimator_core::nalgebra::SMatrix;
use models::commanded::*;
use std::cell::{Cell, RefCell};
use std::collections::VecDeque;
use std::path::Path;

#[path = "../../tests/common/filters.rs"]
mod filters;
use filters::{ekf, gyro_bias};

/// A stream whose candidate tries answer from a script (`Some(true)` once it runs out), and which
/// records the gate flag of every try. `shift` moves the candidate along the tangent at its next
/// try: a relocalisation.
#[derive(Default)]
struct Script {
    answers: RefCell<VecDeque<Option<bool>>>,
    gated: RefCell<Vec<bool>>,
    shift: RefCell<Vec<f64>>,
    report: StreamReport,
}

impl Script {
    fn answering(answers: impl IntoIterator<Item = Option<bool>>) -> Self {
        Script { answers: RefCell::new(answers.into_iter().collect()), ..Script::default() }
    }
}

impl<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>
    ObservationSource<K, NX, NU, NP, M, N> for Script
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    fn ahead(&self) -> Option<Ahead> {
        None
    }
    fn key(&self) -> Option<i64> {
        None
    }
    fn path(&self) -> &Path {
        Path::new("script.csv")
    }
    fn advance(&mut self) -> Result<(), ReplayError> {
        Ok(())
    }
    fn set_gate(&mut self, _: Option<f64>) {}
    fn update(&mut self, _: &mut K, _: &mut Health<N>) -> Outcome {
        Outcome::Invalid("the recovery never updates the filter itself".into())
    }
    fn try_update(&self, ekf: &mut K, gated: bool) -> Option<bool> {
        self.gated.borrow_mut().push(gated);
        let shift = self.shift.take();
        if !shift.is_empty() {
            ekf.retract(&SVector::<f64, N>::from_iterator(shift)).ok()?;
        }
        self.answers.borrow_mut().pop_front().unwrap_or(Some(true))
    }
    fn report(&mut self) -> &mut StreamReport {
        &mut self.report
    }
    fn table_size(&self) -> u64 {
        0
    }
}

const LOCKOUT: Lockout = Lockout { after: 5.0, min_gated: 5, inflation: 25.0, evidence: 5 };

fn gated() -> Outcome {
    Outcome::Gated { nis: 100.0 }
}

fn accepted() -> Outcome {
    Outcome::Accepted { nis: 1.0 }
}

/// One measurement of stream 0 (no key) at each of `times`, with the filter's outcome at that time;
/// the times at which the candidate replaced the filter.
fn feed<
    K: KalmanFilter<NX, NU, NP, M, N>,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
>(
    recovery: &mut Recovery<K>,
    filter: &mut K,
    script: &mut Script,
    times: impl IntoIterator<Item = f64>,
    outcome: impl Fn(f64) -> Outcome,
) -> Vec<f64> {
    let mut adopted = Vec::new();
    for t in times {
        if recovery.after_update(filter, script, 0, "RangeBearing", None, t, &outcome(t)) {
            adopted.push(t);
        }
    }
    adopted
}

/// Whole seconds from `a` to `b`, both included.
fn seconds(a: u32, b: u32) -> impl Iterator<Item = f64> {
    (a..=b).map(f64::from)
}

/// The bias filter with its stream locked out at 5 s (gated every second from 0 s) and a
/// candidate opened, the script's tries still to come.
fn locked_out(script: &mut Script) -> (BiasEkf, Recovery<BiasEkf>) {
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    feed(&mut recovery, &mut filter, script, seconds(0, 5), |_| gated());
    (filter, recovery)
}

fn diagonal<const N: usize>(p: &SMatrix<f64, N, N>) -> Vec<f64> {
    p.diagonal().iter().copied().collect()
}

fn candidate_variances<
    K: KalmanFilter<NX, NU, NP, M, N>,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
>(
    recovery: &Recovery<K>,
) -> Vec<f64> {
    diagonal(recovery.candidate.as_ref().expect("a candidate on trial").filter.covariance())
}

fn close(a: &[f64], b: &[f64]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= 1e-12 * y.abs())
}

#[test]
fn a_lockout_opens_after_its_time_and_its_count_and_a_candidate_is_widened() {
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    let mut script = Script::default();
    // Gated at 0, 1, ..., 4: five gated, but only 4 s.
    feed(&mut recovery, &mut filter, &mut script, seconds(0, 4), |_| gated());
    assert!(!recovery.locked() && recovery.spans.is_empty() && recovery.candidate.is_none());
    // At 5 s, six gated over 5 s: open, and a candidate with every variance times 25.
    feed(&mut recovery, &mut filter, &mut script, seconds(5, 5), |_| gated());
    assert!(recovery.locked());
    let span = &recovery.spans[0];
    assert_eq!(
        (span.stream.as_str(), span.start, span.detected, span.inflations, span.refused, span.end),
        ("RangeBearing", 0.0, 5.0, 1, 0, None)
    );
    assert!(
        close(&candidate_variances(&recovery), &[0.25, 0.25, 0.25, 2.5e-3]),
        "{:?}",
        candidate_variances(&recovery)
    );
    // The filter itself is untouched, and the candidate's mean is the filter's.
    assert_eq!(diagonal(filter.covariance()), diagonal(ekf().covariance()));
    assert_eq!(recovery.candidate.as_ref().map(|c| *c.filter.mean()), Some(*filter.mean()));

    // Many gated measurements within less than `after`: no lockout (the time rule); 5 s with
    // fewer than `min_gated`: none either (the count rule).
    for (times, what) in [
        ((0..20).map(|i| f64::from(i) * 0.25).collect::<Vec<_>>(), "20 in 4.75 s"),
        (vec![0.0, 2.0, 4.0, 6.0], "4 in 6 s"),
    ] {
        let mut filter = ekf();
        let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
        feed(&mut recovery, &mut filter, &mut Script::default(), times, |_| gated());
        assert!(!recovery.locked(), "{what}");
    }
    // Exactly `min_gated` over exactly `after`: open.
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    feed(&mut recovery, &mut filter, &mut Script::default(), [0.0, 1.0, 2.0, 3.0, 5.0], |_| gated());
    assert!(recovery.locked());
    // No lockout detection: nothing opens, whatever is gated.
    let mut recovery = Recovery::new(&filter, None);
    feed(&mut recovery, &mut filter, &mut Script::default(), seconds(0, 60), |_| gated());
    assert!(!recovery.locked() && recovery.spans.is_empty());
    // An inflation of 1 reports the lockout and tries no candidate.
    let mut recovery = Recovery::new(&filter, Some(Lockout { inflation: 1.0, ..LOCKOUT }));
    feed(&mut recovery, &mut filter, &mut Script::default(), seconds(0, 60), |_| gated());
    assert!(recovery.locked() && recovery.candidate.is_none() && recovery.spans[0].inflations == 0);
}

#[test]
fn a_candidate_relocalises_ungated_then_passes_the_gated_test_and_replaces_the_filter() {
    let mut script = Script::default();
    let (mut filter, mut recovery) = locked_out(&mut script);
    // The candidate's first try turns its heading by 0.3 and moves its bias by 0.05 (it
    // relocalises).
    script.shift.replace(vec![0.0, 0.0, 0.3, 0.05]);
    let adopted = feed(&mut recovery, &mut filter, &mut script, seconds(6, 16), |_| gated());
    // Relocalisation from 6 s: five in a row would have passed and 5 s have gone by at 11 s; the
    // test then runs from 11 s over six measurements (5 s), and decides at 16 s.
    assert_eq!(adopted, [16.0]);
    let tries = script.gated.borrow().clone();
    assert_eq!(tries, [[false; 5].as_slice(), &[true; 6]].concat(), "ungated while relocalising, gated under test");
    let span = &recovery.spans[0];
    assert_eq!((span.admitted, span.end, span.refused, span.inflations), (6, Some(16.0), 0, 1));
    // The jump in the states' sigmas before, the parameter's left out: 0.3 / 0.1.
    let jump = span.jump.expect("adopted");
    assert!((jump - 3.0).abs() < 1e-9, "{jump}");
    // The filter is now the candidate: moved, and widened.
    assert!((filter.mean()[2] - 0.3).abs() < 1e-12 && (filter.mean()[3] - 0.05).abs() < 1e-12);
    assert!(close(&diagonal(filter.covariance()), &[0.25, 0.25, 0.25, 2.5e-3]));
    assert!(!recovery.locked() && recovery.candidate.is_none());
}

#[test]
fn the_relocalisation_needs_its_run_in_a_row_and_is_dropped_at_its_limit() {
    // Four would-pass, one would-not, then five: the run restarts, and the test begins at 16 s.
    let mut script = Script::answering([Some(true); 4].into_iter().chain([Some(false)]));
    let (mut filter, mut recovery) = locked_out(&mut script);
    let adopted = feed(&mut recovery, &mut filter, &mut script, seconds(6, 21), |_| gated());
    assert_eq!(adopted, [21.0]);
    assert_eq!(script.gated.borrow().iter().filter(|g| !**g).count(), 10);
    // An invalid try (None) neither counts nor breaks the run.
    let mut script = Script::answering([Some(true), Some(true), None, Some(true), Some(true), Some(true)]);
    let (mut filter, mut recovery) = locked_out(&mut script);
    assert_eq!(feed(&mut recovery, &mut filter, &mut script, seconds(6, 17), |_| gated()), [17.0]);
    // A candidate that never relocalises is dropped 8 `after` (40 s) after its start.
    let mut script = Script::answering([Some(false); 100]);
    let (mut filter, mut recovery) = locked_out(&mut script);
    feed(&mut recovery, &mut filter, &mut script, seconds(6, 45), |_| gated());
    assert!(recovery.candidate.is_some() && recovery.spans[0].refused == 0, "kept until 46 s");
    feed(&mut recovery, &mut filter, &mut script, seconds(46, 46), |_| gated());
    assert_eq!(recovery.spans[0].refused, 1);
    // Dropped at 46 s; the lockout's clock, restarted at every detection (every 5 s), opens the
    // next, wider candidate at 50 s: variances times 25^2 (the bias capped, below).
    assert!(recovery.candidate.is_none());
    feed(&mut recovery, &mut filter, &mut script, seconds(47, 50), |_| gated());
    assert_eq!(recovery.spans.len(), 1, "the same lockout");
    assert_eq!(recovery.spans[0].inflations, 2);
    assert!(close(&candidate_variances(&recovery)[..3], &[6.25; 3]), "{:?}", candidate_variances(&recovery));
}

/// A test phase over ten measurements (every 0.5 s for 4.5 s), whose candidate takes `taken` and
/// the filter `filter_took` of them: whether the candidate replaced the filter at the tenth, was
/// dropped, or goes on.
fn verdict(taken: usize, filter_took: usize) -> &'static str {
    let lockout = Lockout { after: 4.5, min_gated: 5, inflation: 25.0, evidence: 5 };
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(lockout));
    let halves = |a: u32, b: u32| (a..=b).map(|i| f64::from(i) * 0.5);
    // Open at 4.5 s (ten gated over 4.5 s), relocalise from 5 s to 9 s (nine would-pass: by 9.5 s
    // the run and the time are both there).
    let answers = [Some(true); 9].into_iter().chain((0..10).map(|i| Some(i < taken)));
    let mut script = Script::answering(answers);
    feed(&mut recovery, &mut filter, &mut script, halves(0, 9), |_| gated());
    assert!(recovery.candidate.is_some());
    feed(&mut recovery, &mut filter, &mut script, halves(10, 18), |_| gated());
    assert!(recovery.candidate.is_some() && script.gated.borrow().iter().all(|g| !g));
    // The test: ten measurements from 9.5 s to 14 s; the filter takes the first `filter_took`.
    let from = 9.5;
    let adopted = feed(&mut recovery, &mut filter, &mut script, halves(19, 28), |t| {
        if t < from + 0.5 * filter_took as f64 { accepted() } else { gated() }
    });
    assert_eq!(script.gated.borrow().iter().filter(|g| **g).count(), 10);
    match (adopted.as_slice(), recovery.candidate.is_some()) {
        ([t], false) if *t == 14.0 => "adopted",
        ([], false) => "dropped",
        ([], true) => "on trial",
        other => panic!("{other:?}"),
    }
}

#[test]
fn a_candidate_replaces_the_filter_at_80_percent_and_a_fifth_more_than_the_filter() {
    assert_eq!(verdict(10, 0), "adopted");
    assert_eq!(verdict(8, 0), "adopted", "exactly 80 %");
    assert_eq!(verdict(7, 0), "on trial", "70 %: neither");
    assert_eq!(verdict(5, 0), "on trial", "exactly 50 %: not contradicted");
    assert_eq!(verdict(4, 0), "dropped", "below 50 %");
    assert_eq!(verdict(10, 8), "adopted", "exactly a fifth more");
    assert_eq!(verdict(10, 9), "on trial", "a tenth more: neither");
    assert_eq!(verdict(9, 9), "dropped", "no better than the filter");
    assert_eq!(verdict(6, 7), "dropped", "worse than the filter");
}

#[test]
fn an_undecided_test_is_dropped_after_four_times_its_span() {
    // Under test from 11 s, the candidate takes 3 of every 4 and the filter 2 of every 4: at most
    // 75 % (not 80 %), above 50 % and above the filter's: undecided, and dropped 4 `after` (20 s)
    // after its test began, not before.
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    let pattern = (0..200).map(|i| Some(i % 4 != 0));
    let mut script = Script::answering([Some(true); 5].into_iter().chain(pattern));
    feed(&mut recovery, &mut filter, &mut script, seconds(0, 5), |_| gated());
    let filter_takes = |t: f64| if (t as u32) % 4 < 2 { accepted() } else { gated() };
    feed(&mut recovery, &mut filter, &mut script, seconds(6, 30), filter_takes);
    assert!(recovery.candidate.is_some(), "under test from 11 s: kept until 31 s");
    feed(&mut recovery, &mut filter, &mut script, seconds(31, 31), filter_takes);
    assert!(recovery.candidate.is_none() && recovery.spans[0].refused == 1);
}

#[test]
fn the_filter_s_accepted_measurement_ends_its_lockout_and_other_streams_do_not_count() {
    let mut script = Script::default();
    let (mut filter, mut recovery) = locked_out(&mut script);
    assert!(recovery.locked());
    // The filter takes one at 6 s: the lockout ends there, and its gated count starts again.
    feed(&mut recovery, &mut filter, &mut script, seconds(6, 6), |_| accepted());
    assert!(!recovery.locked());
    assert_eq!(recovery.spans[0].end, Some(6.0));
    feed(&mut recovery, &mut filter, &mut script, seconds(7, 11), |_| gated());
    assert!(!recovery.locked(), "gated from 7 s: not yet 5 s");
    feed(&mut recovery, &mut filter, &mut script, seconds(12, 12), |_| gated());
    assert!(recovery.locked() && recovery.spans.len() == 2 && recovery.spans[1].start == 7.0);

    // Another stream's measurements are fused into the candidate but are not its evidence.
    let mut script = Script::default();
    let (mut filter, mut recovery) = locked_out(&mut script);
    for t in seconds(6, 40) {
        assert!(!recovery.after_update(&mut filter, &mut script, 1, "Other", None, t, &accepted()));
    }
    assert_eq!(script.gated.borrow().len(), 35, "every measurement tried");
    assert!(recovery.candidate.is_some() && recovery.locked(), "no evidence from stream 1");
}

#[test]
fn a_key_s_lockout_is_its_own_and_ends_with_its_stream_s_recovery() {
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    let mut script = Script::default();
    // Landmark 7 gated throughout; landmark 3 accepted: the stream takes measurements, so only
    // the key locks out.
    for t in seconds(0, 10) {
        let (key, outcome) = if (t as u32).is_multiple_of(2) { (7, gated()) } else { (3, accepted()) };
        recovery.after_update(&mut filter, &mut script, 0, "RangeBearing", Some(key), t, &outcome);
    }
    assert_eq!(recovery.spans.len(), 1);
    assert_eq!((recovery.spans[0].stream.as_str(), recovery.spans[0].start), ("RangeBearing key 7", 0.0));
    assert_eq!(recovery.spans[0].detected, 8.0, "five gated (0, 2, ..., 8) over 8 s");
    assert!(recovery.locked());
    // Landmark 7 taken at 11 s: its lockout ends.
    recovery.after_update(&mut filter, &mut script, 0, "RangeBearing", Some(7), 11.0, &accepted());
    assert!(!recovery.locked() && recovery.spans[0].end == Some(11.0));

    // The whole stream locked out and one key with it: the candidate's adoption ends both.
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    let mut script = Script::default();
    let adopted: Vec<f64> = seconds(0, 16)
        .filter(|&t| recovery.after_update(&mut filter, &mut script, 0, "RangeBearing", Some(7), t, &gated()))
        .collect();
    assert_eq!(adopted, [16.0]);
    assert_eq!(recovery.spans.len(), 2, "{:?}", recovery.spans);
    assert!(recovery.spans.iter().all(|s| s.end == Some(16.0)), "{:?}", recovery.spans);
    assert!(!recovery.locked());
}

#[test]
fn a_parameter_is_widened_at_most_to_its_prior_times_the_inflation() {
    // The bias's variance is its prior's: a second candidate widens the pose by 25^2 and the bias
    // by 25 only.
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    let mut script = Script::answering([Some(false); 100]);
    feed(&mut recovery, &mut filter, &mut script, seconds(0, 50), |_| gated());
    assert_eq!(recovery.spans[0].inflations, 2);
    assert!(
        close(&candidate_variances(&recovery), &[6.25, 6.25, 6.25, 2.5e-3]),
        "{:?}",
        candidate_variances(&recovery)
    );
    // A bias already wider than its prior times 25 is not narrowed (a factor of 1); a bias far
    // surer than its prior is widened by 25 on the first candidate, as the pose is.
    for (b, widened) in [(0.1, 0.1), (1e-8, 25e-8)] {
        let mut filter = ekf();
        let recovery_prior = Recovery::new(&filter, Some(LOCKOUT));
        let mut p = *filter.covariance();
        p[(3, 3)] = b;
        filter.set_covariance(p).expect("positive definite");
        let mut recovery = Recovery { prior: recovery_prior.prior, ..Recovery::new(&filter, Some(LOCKOUT)) };
        feed(&mut recovery, &mut filter, &mut Script::default(), seconds(0, 5), |_| gated());
        assert!(
            close(&candidate_variances(&recovery), &[0.25, 0.25, 0.25, widened]),
            "{b}: {:?}",
            candidate_variances(&recovery)
        );
    }
}

#[test]
fn a_rotation_filter_s_states_are_its_tangent_s_rotation_axes() {
    let mut filter = gyro_bias([0.01; 3]);
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    // A second candidate: the three rotation axes times 25^2, the biases capped at 25.
    let mut script = Script::answering([Some(false); 100]);
    feed(&mut recovery, &mut filter, &mut script, seconds(0, 50), |_| gated());
    let v = candidate_variances(&recovery);
    assert!(close(&v, &[6.25, 6.25, 6.25, 2.5e-3, 2.5e-3, 2.5e-3]), "{v:?}");
    // Adopted after a 0.2 rad turn about x and a bias move of one sigma: the jump counts the three
    // axes alone, 0.2 / 0.1.
    let mut filter2 = filter.clone();
    let mut recovery = Recovery::new(&filter2, Some(LOCKOUT));
    let mut script = Script::default();
    feed(&mut recovery, &mut filter2, &mut script, seconds(0, 5), |_| gated());
    script.shift.replace(vec![0.2, 0.0, 0.0, 0.01, 0.0, 0.0]);
    assert_eq!(feed(&mut recovery, &mut filter2, &mut script, seconds(6, 16), |_| gated()), [16.0]);
    let jump = recovery.spans[0].jump.expect("adopted");
    assert!((jump - 2.0).abs() < 1e-9, "{jump}");
}

#[test]
fn a_candidate_whose_predict_fails_is_dropped() {
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    feed(&mut recovery, &mut filter, &mut Script::default(), seconds(0, 5), |_| gated());
    recovery.advance(|_: &mut BiasEkf| Ok(()));
    assert!(recovery.candidate.is_some(), "a step that succeeds keeps it");
    let moved = Cell::new(false);
    recovery.advance(|c: &mut BiasEkf| {
        moved.set(true);
        c.retract(&SVector::from([1.0, 0.0, 0.0, 0.0]))
    });
    assert!(moved.get());
    assert!(
        (recovery.candidate.as_ref().expect("kept").filter.mean()[0] - 1.0).abs() < 1e-12,
        "the step moves the candidate"
    );
    recovery.advance(|_: &mut BiasEkf| {
        Err(EstimatorError::InvalidInit { field: "dt", name: "dt", reason: "a refused step" })
    });
    assert!(recovery.candidate.is_none());
    // Without a candidate the step is not taken.
    recovery.advance(|_: &mut BiasEkf| -> Result<(), EstimatorError> { panic!("no candidate to step") });
}

#[test]
fn where_measurements_are_sparse_the_evidence_count_decides() {
    // Every 2 s: the lockout opens at 8 s (five gated), the candidate relocalises on five from
    // 10 s to 18 s, and its test from 20 s has its 5 s at 26 s but its fifth measurement only at
    // 28 s.
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    let mut script = Script::default();
    let every_2_s = |a: u32, b: u32| (a..=b).map(|i| 2.0 * f64::from(i));
    feed(&mut recovery, &mut filter, &mut script, every_2_s(0, 3), |_| gated());
    assert!(!recovery.locked());
    feed(&mut recovery, &mut filter, &mut script, every_2_s(4, 4), |_| gated());
    assert!(recovery.locked() && recovery.candidate.is_some());
    assert_eq!(feed(&mut recovery, &mut filter, &mut script, every_2_s(5, 14), |_| gated()), [28.0]);
    assert_eq!(script.gated.borrow().iter().filter(|g| **g).count(), 5);
}

#[test]
fn another_stream_s_lockout_outlives_this_stream_s_recovery() {
    // Streams 0 and 1 both gated from the start (stream 1 half a second later): both lock out;
    // the candidate is stream 0's, and its adoption at 16 s ends stream 0's lockout alone.
    let mut filter = ekf();
    let mut recovery = Recovery::new(&filter, Some(LOCKOUT));
    let mut script = Script::default();
    let mut adopted = Vec::new();
    for t in seconds(0, 16) {
        for (k, t) in [(0, t), (1, t + 0.5)] {
            if recovery.after_update(&mut filter, &mut script, k, "RangeBearing", None, t, &gated()) {
                adopted.push(t);
            }
        }
    }
    assert_eq!(adopted, [16.0]);
    assert_eq!(recovery.spans.len(), 2, "{:?}", recovery.spans);
    assert_eq!((recovery.spans[0].end, recovery.spans[1].end), (Some(16.0), None), "{:?}", recovery.spans);
    assert!(recovery.locked(), "stream 1 is still locked out");
    // Stream 1 gated on: its clock was kept, so its lockout is detected again 5 s and five gated
    // after the last detection (15.5 s), and a candidate for it opens then.
    for t in [17.5, 18.5, 19.5] {
        recovery.after_update(&mut filter, &mut script, 1, "RangeBearing", None, t, &gated());
        assert!(recovery.candidate.is_none());
    }
    recovery.after_update(&mut filter, &mut script, 1, "RangeBearing", None, 20.5, &gated());
    let c = recovery.candidate.as_ref().expect("stream 1's candidate");
    assert_eq!((c.stream, c.span), (1, 1));
}

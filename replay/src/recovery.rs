//! Lockout detection and recovery. A lockout is a stream, or one key of it (a landmark), whose
//! every measurement the gate has refused for a while: the filter is surer than it should be, or
//! the measurements are wrong (a burst of wrong ids). Inflating the covariance and letting the
//! gate take the next measurement cannot tell the two apart, and re-admits bad data. So recovery
//! is a trial: a candidate, the filter with every degree of freedom widened (parameters
//! included), runs beside it on the same inputs and measurements, and replaces it only when it
//! explains the measurements consistently, several in a row, clearly better than the filter does.
//! A candidate that the measurements contradict is dropped, and the next one is wider.

use crate::replay::{Lockout, LockoutSpan};
use crate::streams::{ObservationSource, Outcome};
use estimator_core::nalgebra::SVector;
use estimator_core::{KalmanFilter, NamedVector};
use std::collections::BTreeMap;

/// The trial's share of the stream's measurements a candidate must take to replace the filter,
/// and below which it is dropped as contradicted.
const ADOPT_SHARE: f64 = 0.8;
const DROP_SHARE: f64 = 0.5;
/// A candidate whose test decides nothing within this many times `after` is dropped, and one
/// that has not relocalised within this many.
const TRIAL_LIMIT: usize = 4;
const RELOCALISATION_LIMIT: usize = 8;

/// A widened copy of the filter on trial, for the lockout `span` of stream `stream`.
struct Candidate<K> {
    filter: K,
    stream: usize,
    span: usize,
    /// Of the test's measurements, those the candidate and the filter each accepted.
    accepted: usize,
    filter_accepted: usize,
    /// When the relocalisation and the test began, the relocalisation's run of measurements that
    /// would have passed the gate, and the measurements tested.
    started: Option<f64>,
    streak: usize,
    test_from: Option<f64>,
    tested: usize,
}

/// The bookkeeping of every stream's and key's lockouts, and the candidate on trial.
pub(crate) struct Recovery<K> {
    lockout: Option<Lockout>,
    /// Per stream and key (`None`: the whole stream): since when, and how many, measurements have
    /// all been gated, and the open lockout's index into `spans`.
    gated_since: BTreeMap<(usize, Option<i64>), (f64, usize)>,
    open: BTreeMap<(usize, Option<i64>), usize>,
    pub(crate) spans: Vec<LockoutSpan>,
    candidate: Option<Candidate<K>>,
    /// The filter's variances at the start, per degree of freedom.
    prior: Vec<f64>,
}

impl<K> Recovery<K> {
    pub(crate) fn new<const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
        filter: &K,
        lockout: Option<Lockout>,
    ) -> Self
    where
        K: KalmanFilter<NX, NU, NP, M, N>,
    {
        Recovery {
            lockout,
            gated_since: BTreeMap::new(),
            open: BTreeMap::new(),
            spans: Vec::new(),
            candidate: None,
            prior: filter.covariance().diagonal().iter().copied().collect(),
        }
    }

    /// Whether some lockout is open.
    pub(crate) fn locked(&self) -> bool {
        !self.open.is_empty()
    }

    /// Moves the candidate with the filter; one whose predict fails is dropped.
    pub(crate) fn advance<const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
        &mut self,
        step: impl FnOnce(&mut K) -> Result<(), estimator_core::EstimatorError>,
    ) where
        K: KalmanFilter<NX, NU, NP, M, N>,
    {
        if let Some(c) = self.candidate.as_mut()
            && step(&mut c.filter).is_err()
        {
            self.candidate = None;
        }
    }

    /// Books the filter's update of stream `k` (measurement key `key`) at `t`, tries the same
    /// measurement on the candidate, and decides: the candidate replaces `filter` (returns
    /// `true`), is dropped, or goes on; a new lockout opens a candidate.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn after_update<const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
        &mut self,
        filter: &mut K,
        source: &mut dyn ObservationSource<K, NX, NU, NP, M, N>,
        k: usize,
        label: &str,
        key: Option<i64>,
        t: f64,
        outcome: &Outcome,
    ) -> bool
    where
        K: KalmanFilter<NX, NU, NP, M, N>,
    {
        let adopted = self.trial(filter, source, k, outcome, t);
        let keys = [Some(None), key.map(Some)].into_iter().flatten().map(|key| (k, key));
        match outcome {
            Outcome::Accepted { .. } => {
                for id in keys {
                    self.gated_since.remove(&id);
                    // The stream's lockout ends when the stream takes a measurement; a key's,
                    // when that key does.
                    if let Some(i) = self.open.remove(&id)
                        && self.spans[i].end.is_none()
                    {
                        self.spans[i].end = Some(t);
                    }
                }
            }
            Outcome::Gated { .. } => {
                let Some(l) = self.lockout else { return adopted };
                for id in keys.collect::<Vec<_>>() {
                    let since = self.gated_since.entry(id).or_insert((t, 0));
                    since.1 += 1;
                    let (first, count) = *since;
                    if t - first < l.after || count < l.min_gated {
                        continue;
                    }
                    // Restart the clock: a lockout still open after another `after` tries again.
                    self.gated_since.insert(id, (t, 0));
                    let span = match self.open.get(&id) {
                        Some(&i) => i,
                        None => {
                            self.spans.push(LockoutSpan {
                                stream: match id.1 {
                                    Some(key) => format!("{label} key {key}"),
                                    None => label.to_string(),
                                },
                                start: first,
                                detected: t,
                                inflations: 0,
                                refused: 0,
                                admitted: 0,
                                jump: None,
                                end: None,
                            });
                            self.open.insert(id, self.spans.len() - 1);
                            self.spans.len() - 1
                        }
                    };
                    if l.inflation > 1.0 && self.candidate.is_none() {
                        self.open_candidate(filter, k, span, l.inflation);
                    }
                }
            }
            Outcome::Invalid(_) => {}
        }
        adopted
    }

    /// The candidate for lockout `span`: the filter with every variance (parameters included)
    /// widened by `inflation` to the power of the candidates tried before, plus one.
    fn open_candidate<const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
        &mut self,
        filter: &K,
        k: usize,
        span: usize,
        inflation: f64,
    ) where
        K: KalmanFilter<NX, NU, NP, M, N>,
    {
        let tries = self.spans[span].inflations as i32 + 1;
        let widest = inflation.powi(tries).min(1e12);
        // A parameter is widened at most to its prior's variance times `inflation`: a gyro bias
        // widened like the pose, 25^n, would make every step between two measurements a guess.
        let states = NX - (M - N);
        let p = filter.covariance();
        let factor = SVector::<f64, N>::from_fn(|i, _| {
            let (now, prior) = (p[(i, i)], self.prior.get(i).copied().unwrap_or(0.0));
            if i < states || now <= 0.0 { widest } else { widest.min((prior * inflation / now).max(1.0)) }
        });
        let mut candidate = filter.clone();
        if candidate.inflate_covariance(&K::Tangent::from_vector(&factor)).is_ok() {
            self.spans[span].inflations += 1;
            self.candidate = Some(Candidate {
                filter: candidate,
                stream: k,
                span,
                accepted: 0,
                filter_accepted: 0,
                started: None,
                streak: 0,
                test_from: None,
                tested: 0,
            });
        }
    }

    /// The candidate's try of the measurement every update gets, and its verdict after one of
    /// its own stream's.
    fn trial<const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
        &mut self,
        filter: &mut K,
        source: &mut dyn ObservationSource<K, NX, NU, NP, M, N>,
        k: usize,
        outcome: &Outcome,
        t: f64,
    ) -> bool
    where
        K: KalmanFilter<NX, NU, NP, M, N>,
    {
        let Some(c) = self.candidate.as_mut() else { return false };
        // The candidate relocalises on every measurement, ungated (a gate on a filter that far off
        // refuses what it needs), until `evidence` of its stream's in a row would have passed the
        // gate and `after` seconds have gone by. A wide covariance takes almost anything, so
        // these are no evidence. Then the test: the stream's next measurements through the gate,
        // for as many and as long again; measurements that disagree with each other (wrong ids)
        // fail it.
        let (evidence, after) = self.lockout.map_or((5, 0.0), |l| (l.evidence.max(1), l.after));
        let started = *c.started.get_or_insert(t);
        let testing = c.streak >= evidence && t - started >= after;
        let taken = source.try_update(&mut c.filter, testing);
        if c.stream != k || taken.is_none() {
            return false;
        }
        if !testing {
            c.streak = if taken == Some(true) { c.streak + 1 } else { 0 };
            if t - started >= RELOCALISATION_LIMIT as f64 * after {
                self.spans[c.span].refused += 1;
                self.candidate = None;
            }
            return false;
        }
        c.accepted += usize::from(taken == Some(true));
        c.filter_accepted += usize::from(matches!(outcome, Outcome::Accepted { .. }));
        // The test spans `after` seconds too: a burst of consistently wrong measurements (ids
        // permuted) can agree with each other, but not with the good ones that follow it.
        let from = *c.test_from.get_or_insert(t);
        c.tested += 1;
        if c.tested < evidence || t - from < after {
            return false;
        }
        let tested = c.tested as f64;
        let (share, filter_share) = (c.accepted as f64 / tested, c.filter_accepted as f64 / tested);
        let span = c.span;
        if share >= ADOPT_SHARE && share >= filter_share + 0.2 {
            let Some(c) = self.candidate.take() else { return false };
            // The jump the recovery caused, in the states' own sigmas before it.
            let d = K::CHART.boxminus(c.filter.mean(), filter.mean());
            let p = filter.covariance();
            let states = NX - (M - N);
            let jump = (0..states).map(|i| d[i] * d[i] / p[(i, i)].max(f64::MIN_POSITIVE)).sum::<f64>().sqrt();
            *filter = c.filter;
            let s = &mut self.spans[span];
            s.admitted += c.accepted;
            s.jump = Some(jump);
            s.end = Some(t);
            // The stream's other open lockouts (its keys') were the replaced filter's: they end too.
            let spans = &mut self.spans;
            self.open.retain(|id, i| {
                if id.0 == k {
                    spans[*i].end.get_or_insert(t);
                }
                id.0 != k
            });
            self.gated_since.retain(|id, _| id.0 != k);
            return true;
        }
        if share < DROP_SHARE || share <= filter_share || t - from >= TRIAL_LIMIT as f64 * after {
            self.spans[span].refused += 1;
            self.candidate = None;
        }
        false
    }
}

#[cfg(test)]
mod tests;

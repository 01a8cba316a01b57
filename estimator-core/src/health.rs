//! The health report: does this run's answer deserve trust? A monitor any filter carries, fed
//! with every update's innovation (fused or gated) and the filter after it, and, where there is a
//! truth, each truth row's NEES. It keeps a few sums per observation stream (fixed memory) and
//! gives one verdict per item, ok or suspect, with the likely cause in the model's names:
//!
//! - per stream, the NIS mean against its 95 % interval, and the share the gate refused;
//! - per output, the innovation's bias and its lag-one autocorrelation (whiteness);
//! - per output that is not `#[angle]`, innovations near a nonzero multiple of 2 pi (a bearing
//!   declared without `#[angle]`);
//! - per estimated parameter, whether its sigma ever shrank below its prior's (unobserved in this
//!   log otherwise);
//! - the covariance repairs;
//! - truth rows whose NEES lies beyond its 99.99 % quantile (a suspect truth when the innovations
//!   are consistent, a filter gone wrong when they are not).
//!
//! The thresholds flag what is wrong by a margin, not what a test of a long real log would call
//! significant: a real model is never exactly right, and a report that calls everything suspect
//! is not read.

use crate::consistency::{chi2_interval, chi2_quantile};
use crate::error::EstimatorError;
use crate::filter::{KalmanFilter, NoiseOf};
use crate::gate::Gate;
use crate::kernel::Innovation;
use crate::model::{NamedVector, Observation};
use core::f64::consts::{PI, TAU};
use core::fmt;
use nalgebra::SVector;

/// A parameter whose sigma never fell below this share of its prior's was not observed.
const UNSHRUNK: f64 = 0.9;
/// A stream's NIS mean is suspect outside its 95 % interval and off its dimension by this factor.
const NIS_FACTOR: f64 = 2.0;
/// A bias or a lag-one autocorrelation is suspect beyond this size and 4 of its own sigmas.
const EFFECT: f64 = 0.2;
/// The gate's share is suspect above this (a consistent filter at 0.999 refuses 0.1 %).
const GATED_SHARE: f64 = 0.05;
/// The NEES quantile a truth row may pass at random once in 10 000 rows.
const TRUTH_QUANTILE: f64 = 0.9999;
/// Truth rows beyond it are suspect above this share.
const TRUTH_SHARE: f64 = 0.01;

/// One output's running sums: the innovation normalised by its own sigma, r_i / sqrt(S_ii).
#[derive(Debug, Clone, Default)]
struct OutputSums {
    name: &'static str,
    angle: bool,
    n: usize,
    sum: f64,
    sum_sq: f64,
    /// Sum of e_k e_(k-1) over consecutive innovations, and the last one.
    lag_one: f64,
    last: Option<f64>,
    /// Innovations beyond pi, and those of them within 3 sigma of a nonzero multiple of 2 pi.
    beyond_pi: usize,
    near_turn: usize,
}

#[derive(Debug, Clone)]
struct StreamSums {
    observation: &'static str,
    outputs: Vec<OutputSums>,
    nis_sum: f64,
    nis_n: usize,
    fused: usize,
    gated: usize,
    refused: usize,
}

/// The monitor: create it from the filter at its start, feed it every update (or let it run the
/// update, [`Health::update`]), and read [`Health::report`] at any time; reading changes nothing.
#[derive(Debug, Clone)]
pub struct Health<const N: usize> {
    names: [&'static str; N],
    parameter: [bool; N],
    prior_sigma: SVector<f64, N>,
    smallest_ratio: SVector<f64, N>,
    streams: Vec<StreamSums>,
    repairs: u64,
    truth_rows: usize,
    truth_far: usize,
    truth_dof: usize,
    /// The first and last time of a truth row beyond the quantile.
    truth_far_span: Option<(f64, f64)>,
    /// The quantile for `truth_dof` (a quantile costs more than the rest of a row's bookkeeping).
    truth_threshold: f64,
}

impl<const N: usize> Health<N> {
    /// A monitor for `filter`, whose sigmas now are the priors the parameters' sigmas are
    /// compared with.
    pub fn new<K, const NX: usize, const NU: usize, const NP: usize, const M: usize>(filter: &K) -> Self
    where
        K: KalmanFilter<NX, NU, NP, M, N>,
    {
        let prior_sigma = filter.covariance().diagonal().map(f64::sqrt);
        Health {
            names: <K::Tangent as NamedVector<N>>::NAMES,
            parameter: K::CHART.tangent_mask(&core::array::from_fn(|i| i >= NX)),
            prior_sigma,
            smallest_ratio: SVector::repeat(1.0),
            streams: Vec::new(),
            repairs: filter.covariance_repairs(),
            truth_rows: 0,
            truth_far: 0,
            truth_dof: 0,
            truth_far_span: None,
            truth_threshold: f64::NAN,
        }
    }

    /// Updates `filter` with `z` (through `gate` if given) and records the outcome: the online
    /// monitor. A gated measurement's innovation is recorded too (the gate would bias the NIS
    /// low); an invalid one is counted as refused. Returns the update's own result.
    pub fn update<
        K,
        O,
        const NX: usize,
        const NU: usize,
        const NP: usize,
        const M: usize,
        const NZ: usize,
        const ND: usize,
    >(
        &mut self,
        filter: &mut K,
        z: &O,
        data: &O::Data,
        gate: Option<Gate>,
    ) -> Result<Innovation<NZ>, EstimatorError>
    where
        K: KalmanFilter<NX, NU, NP, M, N>,
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>>,
    {
        let outcome = filter.update_with_gate(z, data, gate);
        match &outcome {
            Ok(innovation) => self.innovation::<O, NX, NP, NZ, ND>(innovation, true),
            Err(EstimatorError::Gated { .. }) => match filter.innovation(z, data) {
                Ok(innovation) => self.innovation::<O, NX, NP, NZ, ND>(&innovation, false),
                Err(_) => self.refused(O::NAME),
            },
            Err(_) => self.refused(O::NAME),
        }
        self.filter(filter);
        outcome
    }

    /// Records one innovation of observation `O`, `fused` or gated.
    pub fn innovation<O, const NX: usize, const NP: usize, const NZ: usize, const ND: usize>(
        &mut self,
        innovation: &Innovation<NZ>,
        fused: bool,
    ) where
        O: Observation<NX, NP, NZ, ND>,
    {
        let stream = self.stream(O::NAME, &O::NAMES, &O::ANGLES);
        if fused {
            stream.fused += 1;
        } else {
            stream.gated += 1;
        }
        if innovation.nis.is_finite() {
            stream.nis_sum += innovation.nis;
            stream.nis_n += 1;
        }
        for (i, o) in stream.outputs.iter_mut().enumerate() {
            let (r, s) = (innovation.residual[i], innovation.covariance[(i, i)].sqrt());
            let e = r / s;
            if !e.is_finite() {
                continue;
            }
            o.n += 1;
            o.sum += e;
            o.sum_sq += e * e;
            if let Some(last) = o.last {
                o.lag_one += last * e;
            }
            o.last = Some(e);
            // Beyond pi with a sigma below a radian: a jump of a turn, or an outlier far out. One
            // turn throws the estimate, so later innovations of an unwrapped angle are beyond pi
            // without being near a turn; those near one are counted to say which it is.
            if !o.angle && r.abs() > PI && s < 1.0 {
                o.beyond_pi += 1;
                if (r - (r / TAU).round() * TAU).abs() < 3.0 * s {
                    o.near_turn += 1;
                }
            }
        }
    }

    /// Counts a measurement of `observation` the filter refused as invalid (not finite, a
    /// singular S, a non-finite result).
    pub fn refused(&mut self, observation: &'static str) {
        // Its outputs' names are filled in by the stream's first innovation.
        self.stream(observation, &[], &[]).refused += 1;
    }

    /// Looks at the filter after a step: the smallest sigma each parameter reached, the repairs.
    pub fn filter<K, const NX: usize, const NU: usize, const NP: usize, const M: usize>(&mut self, filter: &K)
    where
        K: KalmanFilter<NX, NU, NP, M, N>,
    {
        let p = filter.covariance();
        for t in (0..N).filter(|&t| self.parameter[t] && self.prior_sigma[t] > 0.0) {
            let ratio = p[(t, t)].max(0.0).sqrt() / self.prior_sigma[t];
            if ratio < self.smallest_ratio[t] {
                self.smallest_ratio[t] = ratio;
            }
        }
        self.repairs = filter.covariance_repairs();
    }

    /// Records a truth row's NEES over `dof` degrees of freedom at time `t` (not finite: not
    /// counted).
    pub fn truth(&mut self, t: f64, nees: f64, dof: usize) {
        if !nees.is_finite() || dof == 0 {
            return;
        }
        self.truth_rows += 1;
        if dof != self.truth_dof || self.truth_threshold.is_nan() {
            self.truth_dof = dof;
            self.truth_threshold = chi2_quantile(dof as f64, TRUTH_QUANTILE);
        }
        if nees > self.truth_threshold {
            self.truth_far += 1;
            let span = self.truth_far_span.get_or_insert((t, t));
            span.1 = t;
        }
    }

    fn stream(&mut self, observation: &'static str, names: &[&'static str], angles: &[bool]) -> &mut StreamSums {
        let i = match self.streams.iter().position(|s| s.observation == observation) {
            Some(i) => i,
            None => {
                self.streams.push(StreamSums {
                    observation,
                    outputs: Vec::new(),
                    nis_sum: 0.0,
                    nis_n: 0,
                    fused: 0,
                    gated: 0,
                    refused: 0,
                });
                self.streams.len() - 1
            }
        };
        let s = &mut self.streams[i];
        if s.outputs.is_empty() {
            s.outputs = names
                .iter()
                .zip(angles)
                .map(|(&name, &angle)| OutputSums { name, angle, ..OutputSums::default() })
                .collect();
        }
        s
    }

    /// The verdicts, one per item, in a fixed order: the streams and their outputs, the
    /// parameters, the repairs, the truth.
    pub fn report(&self) -> HealthReport {
        let mut items = Vec::new();
        let mut consistent = true;
        for s in &self.streams {
            let dim = s.outputs.len().max(1) as f64;
            let tried = s.fused + s.gated + s.refused;
            if s.nis_n > 0 {
                let mean = s.nis_sum / s.nis_n as f64;
                let (lo, hi) = chi2_interval(dim * s.nis_n as f64, s.nis_n as f64, 0.95);
                let outside = mean < lo || mean > hi;
                let suspect = outside && !(dim / NIS_FACTOR..=dim * NIS_FACTOR).contains(&mean);
                consistent &= !suspect;
                let cause = if !suspect {
                    None
                } else if mean > dim {
                    Some(format!(
                        "the filter is surer than {} bears out: its noise too small, a wrong unit or a wrong model",
                        s.observation
                    ))
                } else {
                    Some(format!("the noise of {} is larger than it needs to be", s.observation))
                };
                items.push(HealthItem {
                    subject: s.observation.to_string(),
                    finding: format!(
                        "NIS mean {mean:.3} over {} innovations, 95 % interval [{lo:.3}, {hi:.3}] for {dim}",
                        s.nis_n
                    ),
                    cause,
                });
            }
            if tried > 0 {
                let share = (s.gated + s.refused) as f64 / tried as f64;
                let suspect = share > GATED_SHARE;
                consistent &= !suspect;
                items.push(HealthItem {
                    subject: s.observation.to_string(),
                    finding: format!(
                        "{} of {tried} measurements refused ({} gated, {} invalid, {:.1} %)",
                        s.gated + s.refused,
                        s.gated,
                        s.refused,
                        100.0 * share
                    ),
                    cause: suspect.then(|| {
                        "the model, its noise or its start does not fit these measurements, and the estimates rest on \
                         the few that passed"
                            .to_string()
                    }),
                });
            }
            for o in &s.outputs {
                items.extend(output_items(s.observation, o));
            }
        }
        for t in (0..N).filter(|&t| self.parameter[t]) {
            let ratio = self.smallest_ratio[t];
            let suspect = self.prior_sigma[t] > 0.0 && ratio > UNSHRUNK;
            items.push(HealthItem {
                subject: self.names[t].to_string(),
                finding: format!("sigma fell to {:.0} % of its prior's at least", 100.0 * ratio),
                cause: suspect.then(|| {
                    format!(
                        "{} is not observed in this log: its estimate is its prior's, whatever the number says",
                        self.names[t]
                    )
                }),
            });
        }
        items.push(HealthItem {
            subject: "covariance".to_string(),
            finding: format!("repaired {} times", self.repairs),
            cause: (self.repairs > 0).then(|| {
                "rounding left P indefinite: a direction has no process noise at all (give it a small walk)".to_string()
            }),
        });
        if self.truth_rows > 0 {
            let share = self.truth_far as f64 / self.truth_rows as f64;
            let suspect = share > TRUTH_SHARE;
            let span = self.truth_far_span.map_or(String::new(), |(a, b)| format!(", between t = {a} s and {b} s"));
            items.push(HealthItem {
                subject: "truth".to_string(),
                finding: format!(
                    "{} of {} rows beyond the {} % NEES quantile for {} dof{span}",
                    self.truth_far,
                    self.truth_rows,
                    100.0 * TRUTH_QUANTILE,
                    self.truth_dof
                ),
                cause: suspect.then(|| {
                    if consistent {
                        "the innovations are consistent while the truth lies far outside the sigmas: the truth is \
                         suspect (a corrupt segment, another frame or unit)"
                            .to_string()
                    } else {
                        "the innovations are not consistent either: the filter, not the truth, is likely wrong"
                            .to_string()
                    }
                }),
            });
        }
        HealthReport { items, robust_factor: self.robust_factor() }
    }
}

impl<const N: usize> Health<N> {
    /// The factor that makes the filter's sigmas survive a wrong model, from the innovations
    /// alone (fixed memory, online): sqrt(max(1, NIS mean / dimension) x (1 + rho) / (1 - rho)),
    /// the worst over the streams and their outputs, with rho the lag-one autocorrelation
    /// (clamped to [0, 0.99]). A parameter's information is a sum over innovations: innovations
    /// larger than S claims scale its variance by their NIS ratio, and correlated ones by their
    /// long-run variance ratio, (1 + rho) / (1 - rho) for an AR(1) sequence (the parametric
    /// plug-in of Andrews, 1991). The batch fit's sandwich (`Estimate::robust_sigma`) is the
    /// exact counterpart for a whole log; this is the online one, and an approximation where the
    /// correlation does not decay like an AR(1)'s.
    pub fn robust_factor(&self) -> f64 {
        let mut factor: f64 = 1.0;
        for s in &self.streams {
            let dim = s.outputs.len().max(1) as f64;
            let scale = if s.nis_n > 0 { (s.nis_sum / s.nis_n as f64 / dim).max(1.0) } else { 1.0 };
            for o in s.outputs.iter().filter(|o| o.n >= 10) {
                let rho = lag_one(o).clamp(0.0, 0.99);
                factor = factor.max((scale * (1.0 + rho) / (1.0 - rho)).sqrt());
            }
        }
        factor
    }
}

/// The lag-one autocorrelation of an output's normalised innovations.
fn lag_one(o: &OutputSums) -> f64 {
    let n = o.n as f64;
    let mean = o.sum / n;
    let variance = (o.sum_sq / n - mean * mean).max(0.0);
    if variance > 0.0 { (o.lag_one / (n - 1.0).max(1.0) - mean * mean) / variance } else { 0.0 }
}

/// Bias, whiteness and the missing `#[angle]` of one output.
fn output_items(observation: &str, o: &OutputSums) -> Vec<HealthItem> {
    let mut items = Vec::new();
    if o.n < 10 {
        return items;
    }
    let n = o.n as f64;
    let subject = format!("{observation}.{}", o.name);
    let mean = o.sum / n;
    // White innovations: the mean is N(0, 1/n) and the lag-one autocorrelation N(0, 1/n).
    let biased = mean.abs() > EFFECT && mean.abs() * n.sqrt() > 4.0;
    items.push(HealthItem {
        subject: subject.clone(),
        finding: format!("innovation bias {mean:+.3} sigma"),
        cause: biased.then(|| format!("{subject} is offset: a missing bias or offset in the model, or a wrong unit")),
    });
    let rho = lag_one(o);
    let correlated = rho.abs() > EFFECT && rho.abs() * n.sqrt() > 4.0;
    items.push(HealthItem {
        subject: subject.clone(),
        finding: format!("lag-one autocorrelation {rho:+.3}"),
        cause: correlated.then(|| {
            format!(
                "{subject}'s innovations are not white: the model misses a dynamic, and its sigmas are too small \
                 (a batch fit's robust sigma allows for it)"
            )
        }),
    });
    if !o.angle {
        let suspect = o.beyond_pi >= 3 && o.beyond_pi as f64 >= 0.01 * n;
        items.push(HealthItem {
            subject: subject.clone(),
            finding: format!(
                "{} of {} innovations beyond pi with a sigma below a radian ({} within 3 sigma of a turn)",
                o.beyond_pi, o.n, o.near_turn
            ),
            cause: suspect.then(|| {
                format!(
                    "if {subject} is an angle, declare it `#[angle]` (its innovations jump by a turn); if not, these \
                     are outliers far beyond its sigma"
                )
            }),
        });
    }
    items
}

/// One item of the report.
#[derive(Debug, Clone, PartialEq)]
pub struct HealthItem {
    /// What it is about: an observation, one of its outputs (`Observation.output`), a parameter,
    /// `covariance` or `truth`.
    pub subject: String,
    /// What was measured.
    pub finding: String,
    /// `None`: ok. Otherwise suspect, with the likely cause in the model's names.
    pub cause: Option<String>,
}

impl HealthItem {
    /// Whether the item is suspect.
    pub fn suspect(&self) -> bool {
        self.cause.is_some()
    }
}

/// The verdicts of a [`Health`] monitor.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct HealthReport {
    /// One per item.
    pub items: Vec<HealthItem>,
    /// What the filter's sigmas are to be multiplied by where its model is wrong: see
    /// [`Health::robust_factor`]. 1 where the innovations are white and their NIS not too large.
    pub robust_factor: f64,
}

impl HealthReport {
    /// The suspect items.
    pub fn suspects(&self) -> impl Iterator<Item = &HealthItem> {
        self.items.iter().filter(|i| i.suspect())
    }

    /// Whether nothing is suspect.
    pub fn healthy(&self) -> bool {
        self.suspects().next().is_none()
    }
}

impl fmt::Display for HealthReport {
    /// One line per item, `ok` or `SUSPECT`, the suspect ones with their cause.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for item in &self.items {
            match &item.cause {
                None => writeln!(f, "  ok       {}: {}", item.subject, item.finding)?,
                Some(cause) => writeln!(f, "  SUSPECT  {}: {}: {cause}", item.subject, item.finding)?,
            }
        }
        Ok(())
    }
}

//! The replay loop: the streams are merged by time (at equal times: the new input first, then the
//! measurements, then the truth), the filter predicts to each input and measurement with the input
//! in force and updates at each measurement. The truth and the snapshots only look ahead, on a copy
//! of the filter: how often one scores or snapshots never changes the estimate.

use crate::error::ReplayError;
use crate::outputs::{Decimator, Outputs, finish, line};
use crate::recovery::Recovery;
use crate::source::Table;
use crate::streams::{
    Ahead, InputStream, KeyTable, ObservationSource, ObservationStream, Outcome, StreamReport, TruthStream,
};
use estimator_core::consistency::chi2_quantile;
use estimator_core::health::{Health, HealthReport};
use estimator_core::nalgebra::SVector;
use estimator_core::{InputOf, KalmanFilter, Model, NamedVector, NoiseOf, Observation, Observed, wrap_angle};
use indicatif::{ProgressBar, ProgressStyle};
use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// Above this magnitude \[s\] a double no longer resolves a microsecond: such times are almost
/// always microseconds or nanoseconds given as seconds.
pub const MAX_TIME: f64 = 8_589_934_592.0; // 2^33 s, the year 2242 in Unix time

/// What to do when a stream's measurements, or one key's (a landmark's), have all been gated for
/// a while: the filter is surer than it should be and would never take them again, or the
/// measurements are wrong. Recovery tries a candidate beside the filter and adopts it only on
/// consistent evidence (the `recovery` module's trial).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lockout {
    /// How long every measurement of a stream or key must have been gated \[s\] ...
    pub after: f64,
    /// ... and how many at least, before it counts as a lockout.
    pub min_gated: usize,
    /// The candidate's widening: the variance of every degree of freedom, parameters included,
    /// multiplied by this (keeping the correlations), and by its square, cube, ... for each
    /// further candidate of the same lockout. 1 only reports the lockout.
    pub inflation: f64,
    /// The measurements of evidence: a candidate relocalises, ungated, until this many of the
    /// stream's in a row would have passed the gate, then is tested on as many more through the
    /// gate, of which it must take at least 80 %, and a fifth of them more than the filter does,
    /// to replace the filter (both phases last `after` seconds at least).
    pub evidence: usize,
}

impl Default for Lockout {
    /// 5 s and 5 gated measurements; variances times 25 (sigmas times 5); 5 measurements of evidence.
    fn default() -> Self {
        Lockout { after: 5.0, min_gated: 5, inflation: 25.0, evidence: 5 }
    }
}

/// The settings of a replay.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Settings {
    /// Chi-square gate probability for every observation (`None`: no gate).
    pub gate_probability: Option<f64>,
    /// Period of the look-ahead rows of the estimates CSV \[s\] (`None`: only update rows).
    pub snapshot_period: Option<f64>,
    /// Lockout detection and recovery (`None`: off).
    pub lockout: Option<Lockout>,
    /// The longest step one predict may take \[s\]; longer gaps are predicted in equal sub-steps.
    pub max_step: Option<f64>,
    /// The longest gap between two events \[s\]; a longer one is an error naming the row.
    pub max_gap: f64,
    /// The most rows the estimates CSV may have (about 200 bytes each): a small compressed log
    /// cannot fill the disk.
    pub max_rows: u64,
    /// Start time: events before it are skipped and counted (`None`: the first event).
    pub start: Option<f64>,
    /// A progress bar on the terminal.
    pub progress: bool,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            gate_probability: None,
            snapshot_period: None,
            lockout: Some(Lockout::default()),
            max_step: None,
            max_gap: 3600.0,
            max_rows: 5_000_000,
            start: None,
            progress: false,
        }
    }
}

impl Settings {
    /// Rejects settings that would panic, hang or mean nothing.
    pub fn validate(&self) -> Result<(), ReplayError> {
        let bad = |setting, message: String| Err(ReplayError::Setting { setting, message });
        if let Some(p) = self.gate_probability
            && !(p > 0.0 && p < 1.0)
        {
            return bad("gate_probability", format!("{p:e} is not a probability strictly between 0 and 1"));
        }
        if !(self.max_gap.is_finite() && self.max_gap > 0.0) {
            return bad("max_gap", format!("{:e} s must be positive and finite", self.max_gap));
        }
        // A period or step that is fine by itself but too short for max_gap: max_gap is what to
        // change, and the message says so.
        if let Some(period) = self.snapshot_period {
            if !(period.is_finite() && period >= 1e-6) {
                return bad("snapshot_period", format!("{period:e} s must be finite and at least 1e-6 s"));
            }
            if period < 1e-6 * self.max_gap {
                return bad(
                    "max_gap",
                    format!(
                        "{:e} s is more than a million snapshot periods ({period} s): one gap would need more \
                         than 1e6 look-ahead rows; lower max_gap or lengthen snapshot_period",
                        self.max_gap
                    ),
                );
            }
        }
        if let Some(step) = self.max_step {
            if !(step.is_finite() && step > 0.0) {
                return bad("max_step", format!("{step:e} s must be positive and finite"));
            }
            if step < 1e-7 * self.max_gap {
                return bad(
                    "max_gap",
                    format!(
                        "{:e} s is more than 1e7 steps of max_step ({step} s): one gap would take more than 1e7 \
                         predicts; lower max_gap or lengthen max_step",
                        self.max_gap
                    ),
                );
            }
        }
        if let Some(l) = self.lockout {
            if !(l.after.is_finite() && l.after > 0.0) {
                return bad("lockout.after", format!("{:e} s must be positive and finite", l.after));
            }
            if !(1.0..=1e6).contains(&l.inflation) {
                return bad("lockout.inflation", format!("{:e} must be between 1 and 1e6", l.inflation));
            }
            if !(1..=1000).contains(&l.evidence) {
                return bad("lockout.evidence", format!("{} must be between 1 and 1000 measurements", l.evidence));
            }
        }
        if let Some(t) = self.start
            && !(t.is_finite() && t.abs() < MAX_TIME)
        {
            return bad(
                "start",
                format!(
                    "{t:e} s is not a usable time (at most {MAX_TIME:e} s: are the times in microseconds or \
                     nanoseconds? Give them in seconds)"
                ),
            );
        }
        Ok(())
    }
}

/// One lockout: of which stream (or `<stream> key <id>`), when all its measurements began to be
/// gated, when it was detected, how many candidates were tried and how many of them the
/// measurements contradicted, what the adopted one had admitted and how far it moved the
/// states (in their sigmas before), and when it ended (`None`: never).
#[derive(Debug, Clone, PartialEq)]
pub struct LockoutSpan {
    /// The stream, or `<stream> key <id>` for one key's lockout.
    pub stream: String,
    /// When all its measurements began to be gated \[s\].
    pub start: f64,
    /// When the lockout was detected \[s\].
    pub detected: f64,
    /// Candidates tried (each a filter with its covariance inflated).
    pub inflations: usize,
    /// Candidates the measurements contradicted.
    pub refused: usize,
    /// Measurements the adopted candidate admitted.
    pub admitted: usize,
    /// How far the adopted candidate moved the states, in their sigmas before (`None`: none adopted).
    pub jump: Option<f64>,
    /// When it ended \[s\] (`None`: never).
    pub end: Option<f64>,
}

/// The score against the truth, at the truth's times.
#[derive(Debug, Clone, PartialEq)]
pub struct Score {
    /// Truth rows scored.
    pub count: usize,
    /// Per component of the augmented vector: its RMSE, `None` where the truth has no column and
    /// for a rotation's four components, whose errors depend on the quaternion's sign (the
    /// rotation's error angle is in `rotation_rmse`).
    pub rmse: Vec<Option<f64>>,
    /// Per rotation whose four components the truth has (named by its q_w without the `_w`):
    /// the RMS of the angle of estimate^-1 truth \[rad\], which, unlike the components', does not
    /// depend on the quaternion's sign.
    pub rotation_rmse: Vec<(&'static str, f64)>,
    /// NEES over the components the truth has (chi-square with `dof` degrees of freedom when the
    /// filter is consistent): its mean, and the share of times inside the two-sided 95 % interval.
    pub dof: usize,
    /// Truth rows whose NEES is defined (finite); the mean and share are over these.
    pub nees_count: usize,
    /// The NEES's mean over those rows.
    pub nees_mean: f64,
    /// The share of those rows whose NEES lies inside `nees_interval`.
    pub nees_inside: f64,
    /// The two-sided 95 % chi-square interval of one NEES with `dof` degrees of freedom.
    pub nees_interval: (f64, f64),
    /// Truth rows not scored because their squared error overflows.
    pub unscored: usize,
    /// The first such row's line.
    pub first_unscored: Option<u64>,
}

/// One scored time: the estimate and the truth of the components the truth has.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackPoint {
    /// The truth row's time \[s\].
    pub t: f64,
    /// The estimate of each component the truth has.
    pub estimate: Vec<f64>,
    /// The truth of each, in the same order.
    pub truth: Vec<f64>,
}

/// A parameter's estimate over time, decimated, for its plot.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamSeries {
    /// The parameter's name in the model.
    pub name: &'static str,
    /// The snapshot times \[s\].
    pub times: Vec<f64>,
    /// Its estimate at each, in its own units.
    pub values: Vec<f64>,
    /// Its sigma at each.
    pub sigmas: Vec<f64>,
}

/// What a replay did.
#[derive(Debug, Clone)]
pub struct Report {
    /// The filter's name.
    pub filter: &'static str,
    /// Its mean's components (a rotation's four quaternion components).
    pub names: Vec<&'static str>,
    /// The degrees of freedom of its covariance (a rotation's three axes), as `sigma` lists them.
    pub sigma_names: Vec<&'static str>,
    /// Which components are parameters (not states): those of the mean from this index on.
    pub states: usize,
    /// The estimate at the end, per component of the mean.
    pub estimate: Vec<f64>,
    /// The sigma at the end, per degree of freedom.
    pub sigma: Vec<f64>,
    /// First and last event time \[s\].
    pub span: (f64, f64),
    /// Input rows read.
    pub input_rows: usize,
    /// Input rows before the start of the replay, skipped.
    pub inputs_before_start: usize,
    /// When the log starts before its first input row: the time of that row (the input was zero until then).
    pub zero_input_until: Option<f64>,
    /// Input rows that went back in time, skipped.
    pub inputs_late: usize,
    /// Truth rows that went back in time, skipped.
    pub truth_late: usize,
    /// The first late input row's line.
    pub inputs_first_late: Option<u64>,
    /// The first late truth row's line.
    pub truth_first_late: Option<u64>,
    /// Comment lines skipped in the inputs.
    pub input_comments: usize,
    /// Comment lines skipped in the truth.
    pub truth_comments: usize,
    /// Truth rows before the start of the replay, skipped.
    pub truth_before_start: usize,
    /// Each observation stream's counts.
    pub streams: Vec<StreamReport>,
    /// The components of the mean that the truth has a column for, by index.
    pub truth_columns: Vec<usize>,
    /// The score against the truth, if one was given.
    pub score: Option<Score>,
    /// Every lockout found, in the order they began.
    pub lockouts: Vec<LockoutSpan>,
    /// Whether lockouts were looked for at all (`Settings::lockout`).
    pub lockout_detection: bool,
    /// Times the covariance was repaired to stay positive definite.
    pub repairs: u64,
    /// The health report: per stream and output, the parameters, the repairs and the truth, each
    /// ok or suspect with its likely cause (the summary prints the suspect ones).
    pub health: HealthReport,
    /// Estimate against truth at the truth times (decimated), and the parameters over time.
    pub track: Vec<TrackPoint>,
    /// Each estimated parameter over time (decimated).
    pub parameters: Vec<ParamSeries>,
    /// The whole estimate at the snapshot times (decimated): the path, without truth too.
    pub path: Vec<(f64, Vec<f64>)>,
    /// Files written.
    pub outputs: Vec<PathBuf>,
}

impl Report {
    /// The estimate and sigma of a component by name: a state or parameter held as a number (a
    /// quaternion's components have no sigma of their own; see `sigma_of` for a rotation's axes).
    pub fn get(&self, name: &str) -> Option<(f64, f64)> {
        let i = self.names.iter().position(|n| *n == name)?;
        Some((self.estimate[i], self.sigma_of(name)?))
    }

    /// The sigma of a degree of freedom by name (a rotation's axes as `q_x, q_y, q_z`).
    pub fn sigma_of(&self, name: &str) -> Option<f64> {
        self.sigma_names.iter().position(|n| *n == name).map(|i| self.sigma[i])
    }

    /// The sigma of a degree of freedom that survives a wrong model: the filter's, times the
    /// health report's [`robust_factor`](estimator_core::health::Health::robust_factor).
    pub fn robust_sigma_of(&self, name: &str) -> Option<f64> {
        Some(self.sigma_of(name)? * self.health.robust_factor)
    }

    /// The RMSE of a component by name, if the truth had it.
    pub fn rmse(&self, name: &str) -> Option<f64> {
        let i = self.names.iter().position(|n| *n == name)?;
        self.score.as_ref()?.rmse[i]
    }

    /// Accepted, gated and invalid updates over every stream.
    pub fn updates(&self) -> (usize, usize, usize) {
        self.streams.iter().fold((0, 0, 0), |(a, g, i), s| (a + s.accepted, g + s.gated, i + s.invalid))
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "{} over {:.1} s from t = {} s ({} input rows)",
            self.filter,
            self.span.1 - self.span.0,
            self.span.0,
            self.input_rows
        )?;
        let factor = self.health.robust_factor;
        for (i, name) in self.names.iter().enumerate().skip(self.states) {
            let sigma = self.sigma_of(name).unwrap_or(f64::NAN);
            write!(f, "  {name} = {:.6e} +- {:.2e}", self.estimate[i], sigma)?;
            // The sigma that allows for a wrong model, where the innovations say it is wrong.
            if factor > 1.05 {
                write!(f, " (robust +- {:.2e}: the innovations' correlation and size allowed for)", sigma * factor)?;
            }
            writeln!(f)?;
        }
        for s in &self.streams {
            write!(
                f,
                "  {}: {} rows, {} accepted, {} gated, {} invalid",
                s.label, s.rows, s.accepted, s.gated, s.invalid
            )?;
            if s.ignored_keys > 0 {
                write!(f, ", {} of ignored ids", s.ignored_keys)?;
            }
            if s.unknown_keys > 0 {
                write!(f, ", {} of unknown ids (e.g. {:?}) skipped", s.unknown_keys, s.unknown_examples)?;
            }
            if s.late > 0 {
                write!(f, ", {} went back in time and were skipped", s.late)?;
                if let Some(line) = s.first_late_line {
                    write!(f, " (the first on line {line})")?;
                }
            }
            if s.before_start > 0 {
                write!(f, ", {} before the start skipped", s.before_start)?;
            }
            if s.comments > 0 {
                write!(f, ", {} comment lines", s.comments)?;
            }
            writeln!(f)?;
            if let Some(reason) = &s.first_invalid {
                writeln!(f, "    first invalid: {reason}")?;
            }
        }
        if self.inputs_before_start > 0 {
            writeln!(f, "  {} input rows before the start skipped (the last one is held)", self.inputs_before_start)?;
        }
        if let Some(t) = self.zero_input_until {
            writeln!(f, "  no input row until +{:.3} s: the input was taken as zero until then", t - self.span.0)?;
        }
        let first = |line: Option<u64>| line.map_or(String::new(), |l| format!(" (the first on line {l})"));
        if self.inputs_late > 0 {
            writeln!(
                f,
                "  {} input rows went back in time and were skipped{}",
                self.inputs_late,
                first(self.inputs_first_late)
            )?;
        }
        if self.truth_late > 0 {
            writeln!(
                f,
                "  {} truth rows went back in time and were skipped{}",
                self.truth_late,
                first(self.truth_first_late)
            )?;
        }
        if self.input_comments + self.truth_comments > 0 {
            writeln!(
                f,
                "  comment lines skipped: {} in the inputs, {} in the truth",
                self.input_comments, self.truth_comments
            )?;
        }
        if self.truth_before_start > 0 {
            writeln!(f, "  {} truth rows before the start not scored", self.truth_before_start)?;
        }
        if let Some(s) = &self.score {
            let rmse: Vec<String> =
                self.names.iter().zip(&s.rmse).filter_map(|(n, r)| r.map(|r| format!("{n} {r:.4}"))).collect();
            if rmse.is_empty() {
                writeln!(f, "  scored at {} truth times", s.count)?;
            } else {
                writeln!(f, "  RMSE at {} truth times: {}", s.count, rmse.join(", "))?;
            }
            for (name, angle) in &s.rotation_rmse {
                writeln!(f, "  attitude error {name}: {:.4} deg RMS", angle.to_degrees())?;
            }
            if s.unscored > 0 {
                writeln!(
                    f,
                    "  {} truth rows not scored: their error overflows (the first on line {})",
                    s.unscored,
                    s.first_unscored.unwrap_or(0)
                )?;
            }
            if s.nees_count == 0 {
                writeln!(f, "  NEES ({} dof): not defined at any truth row", s.dof)?;
            } else {
                writeln!(
                    f,
                    "  NEES ({} dof): mean {:.2}; {:.0} % of the rows inside its 95 % interval [{:.2}, {:.2}]{}",
                    s.dof,
                    s.nees_mean,
                    100.0 * s.nees_inside,
                    s.nees_interval.0,
                    s.nees_interval.1,
                    if s.nees_count < s.count {
                        format!(", over {} of {} truth rows (the others' NEES is not finite)", s.nees_count, s.count)
                    } else {
                        String::new()
                    }
                )?;
            }
        } else {
            writeln!(f, "  no truth: the sigmas above are the filter's own claim, unchecked")?;
        }
        if self.lockouts.is_empty() {
            writeln!(f, "  {}", if self.lockout_detection { "no lockout" } else { "lockout detection off" })?;
        }
        // The health report's suspect items: what the numbers above cannot be trusted for, and why.
        let (suspects, total) = (self.health.suspects().count(), self.health.items.len());
        writeln!(f, "  health: {} of {total} checks ok", total - suspects)?;
        for item in self.health.suspects() {
            let cause = item.cause.as_deref().unwrap_or_default();
            writeln!(f, "  SUSPECT {}: {}: {cause}", item.subject, item.finding)?;
        }
        // Times from the start: logs often carry Unix times, unreadable at a glance.
        let t0 = self.span.0;
        for l in &self.lockouts {
            // Recovered: a candidate replaced the filter. A lockout that ends by itself (a
            // measurement passed the filter's own gate) is not a recovery.
            let ended = if l.jump.is_some() { "recovered" } else { "ended" };
            let never = if l.inflations > 0 { "NEVER RECOVERED" } else { "NEVER ENDED" };
            let mut end = l.end.map_or(never.to_string(), |e| format!("{ended} at +{:.1} s", e - t0));
            if let Some(jump) = l.jump {
                end.push_str(&format!(
                    " by a candidate that took {} measurements, moving the states {jump:.1} sigma",
                    l.admitted
                ));
            }
            writeln!(
                f,
                "  LOCKOUT {}: every measurement gated from +{:.1} s, detected +{:.1} s, {} candidate(s) tried, {} \
                 refused as inconsistent with the measurements, {end}",
                l.stream,
                l.start - t0,
                l.detected - t0,
                l.inflations,
                l.refused
            )?;
        }
        if self.repairs > 0 {
            writeln!(f, "  covariance repaired {} times (directions without process noise)", self.repairs)?;
        }
        Ok(())
    }
}

/// A recorded log replayed through one filter, of any kind.
pub struct Replay<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    ekf: K,
    inputs: Option<InputStream<NU>>,
    observations: Vec<Box<dyn ObservationSource<K, NX, NU, NP, M, N>>>,
    truth: Option<TruthStream>,
    settings: Settings,
    read: Arc<AtomicU64>,
}

impl<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize> Replay<K, NX, NU, NP, M, N>
where
    K: KalmanFilter<NX, NU, NP, M, N> + 'static,
{
    /// The first degree of freedom of the estimated parameters on the tangent space: every
    /// rotation (a state) has one fewer there than in the mean.
    const TANGENT_PARAMS: usize = NX - (M - N);

    /// A replay of the filter `ekf` as initialised; add streams, then [`run`](Self::run).
    pub fn new(ekf: K) -> Self {
        Replay {
            ekf,
            inputs: None,
            observations: Vec::new(),
            truth: None,
            settings: Settings::default(),
            read: Arc::new(AtomicU64::new(0)),
        }
    }

    /// The byte counter the progress bar reads; give it to [`Table`]s built by hand.
    pub fn counter(&self) -> Arc<AtomicU64> {
        self.read.clone()
    }

    /// Opens a CSV file of this replay.
    pub fn csv(&self, path: impl AsRef<Path>) -> Result<Table, ReplayError> {
        Table::csv(path.as_ref(), self.counter())
    }

    /// The inputs, `time,<input names>`.
    pub fn inputs(self, path: impl AsRef<Path>) -> Result<Self, ReplayError> {
        let table = self.csv(path)?;
        self.inputs_from(table)
    }

    /// The inputs from a table built by hand.
    pub fn inputs_from(mut self, table: Table) -> Result<Self, ReplayError> {
        let names = <InputOf<K, NX, NU, NP, M, N> as NamedVector<NU>>::NAMES;
        self.inputs = Some(InputStream::new(table, &names)?);
        Ok(self)
    }

    /// Measurements of observation `O`, `time,<output names>,<data names>`:
    /// `.observation(RangeBearing::observed(), "sightings.csv")`.
    pub fn observation<O, const NZ: usize, const ND: usize>(
        self,
        _observation: Observed<O, NZ, ND>,
        path: impl AsRef<Path>,
    ) -> Result<Self, ReplayError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>> + 'static,
    {
        let table = self.csv(path)?;
        self.observation_from::<O, NZ, ND>(table, None)
    }

    /// Measurements of `O`, `time,<output names>,<key>`, whose data are looked up by the integer
    /// id in column `key` (a landmark's position by its number).
    pub fn observation_keyed<O, const NZ: usize, const ND: usize>(
        self,
        _observation: Observed<O, NZ, ND>,
        path: impl AsRef<Path>,
        key: &str,
        table: KeyTable<ND>,
    ) -> Result<Self, ReplayError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>> + 'static,
    {
        let rows = self.csv(path)?;
        self.observation_from::<O, NZ, ND>(rows, Some((key, table)))
    }

    /// Measurements of `O` from a table built by hand, with or without a key table.
    pub fn observation_from<O, const NZ: usize, const ND: usize>(
        mut self,
        table: Table,
        keyed: Option<(&str, KeyTable<ND>)>,
    ) -> Result<Self, ReplayError>
    where
        O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>> + 'static,
    {
        let stream = ObservationStream::<O, NZ, ND>::new::<NX, NP>(table, keyed)?;
        self.observations.push(Box::new(stream));
        Ok(self)
    }

    /// The truth, `time,<state and parameter names>` (any of them).
    pub fn truth(self, path: impl AsRef<Path>) -> Result<Self, ReplayError> {
        let table = self.csv(path)?;
        self.truth_from(table)
    }

    /// The truth from a table built by hand.
    pub fn truth_from(mut self, table: Table) -> Result<Self, ReplayError> {
        let augmented = <K::Estimate as NamedVector<M>>::NAMES;
        let mut model_names: Vec<&'static str> =
            <<K::Model as Model<NX, NU, NP>>::State as NamedVector<NX>>::NAMES.to_vec();
        model_names.extend(<<K::Model as Model<NX, NU, NP>>::Params as NamedVector<NP>>::NAMES);
        self.truth = Some(TruthStream::new(table, &augmented, &model_names)?);
        Ok(self)
    }

    /// Replaces every setting.
    pub fn settings(mut self, settings: Settings) -> Self {
        self.settings = settings;
        self
    }

    /// Gates every observation at chi-square probability `probability` (for example 0.999).
    pub fn gate(mut self, probability: f64) -> Self {
        self.settings.gate_probability = Some(probability);
        self
    }

    /// Writes a look-ahead row every `period` seconds.
    pub fn snapshots(mut self, period: f64) -> Self {
        self.settings.snapshot_period = Some(period);
        self
    }

    /// Runs the replay and writes `estimates.csv` and `parameters.svg` to `dir`, all or nothing.
    pub fn run_to(self, dir: impl AsRef<Path>) -> Result<Report, ReplayError> {
        let mut outputs = Outputs::new(dir.as_ref())?;
        let mut report = self.run(Some(&mut outputs))?;
        report.outputs = outputs.commit()?;
        Ok(report)
    }

    /// Runs the replay; with `outputs`, stages `estimates.csv` and `parameters.svg` there (the
    /// caller may stage more and commits).
    pub fn run(mut self, mut outputs: Option<&mut Outputs>) -> Result<Report, ReplayError> {
        self.settings.validate()?;
        if let Some(o) = outputs.as_deref() {
            let mut paths: Vec<&Path> = self.observations.iter().map(|o| o.path()).collect();
            paths.extend(self.inputs.iter().map(|s| s.table.path()));
            paths.extend(self.truth.iter().map(|s| s.table.path()));
            for path in paths {
                o.refuse_input(path)?;
            }
        }
        let settings = self.settings;
        let names = <K::Estimate as NamedVector<M>>::NAMES;
        let sigma_names = <K::Tangent as NamedVector<N>>::NAMES;
        let angles = <K::Estimate as NamedVector<M>>::ANGLES;
        for o in &mut self.observations {
            o.set_gate(settings.gate_probability);
        }
        // Read one row ahead in every stream.
        if let Some(s) = &mut self.inputs {
            s.advance()?;
        }
        for o in &mut self.observations {
            o.advance()?;
        }
        if let Some(s) = &mut self.truth {
            s.advance()?;
        }
        let total: u64 = self.inputs.iter().map(|s| s.table.size()).sum::<u64>()
            + self.observations.iter().map(|o| o.table_size()).sum::<u64>()
            + self.truth.iter().map(|s| s.table.size()).sum::<u64>();
        let bar = if settings.progress { ProgressBar::new(total) } else { ProgressBar::hidden() };
        if let Ok(style) = ProgressStyle::with_template("{msg} [{bar:40}] {percent}% ({eta})") {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(K::NAME);

        let mut csv = match outputs.as_deref_mut() {
            Some(o) => {
                let (path, mut w) = o.create("estimates.csv")?;
                let sigmas: Vec<String> = sigma_names.iter().map(|n| format!("sigma_{n}")).collect();
                line(
                    &path,
                    &mut w,
                    format_args!("time,event,source,key,{},{},nis,gate,lockout", names.join(","), sigmas.join(",")),
                )?;
                Some((path, w))
            }
            None => None,
        };

        let truth_columns: Vec<usize> =
            self.truth.as_ref().map_or(Vec::new(), |t| t.cols.iter().map(|c| c.0).collect());
        let health = Health::new(&self.ekf);
        let mut recovery = Recovery::new(&self.ekf, settings.lockout);
        let mut state = LoopState::<M, N>::new(&truth_columns, &K::CHART, health);
        let mut command = InputOf::<K, NX, NU, NP, M, N>::from_vector(&SVector::zeros());
        let mut input_rows = 0usize;
        // Before the first input row the input is zero; the summary says until when.
        let mut zero_input_until = None;
        let mut inputs_before_start = 0usize;
        let mut params: Vec<Decimator<(f64, f64, f64)>> = (NX..M).map(|_| Decimator::new(4000)).collect();
        let mut track = Decimator::new(5000);
        let mut path_points = Decimator::new(5000);
        let mut rows = 0u64;
        let mut events = 0u64;
        let mut started = false;
        let mut now = f64::NAN;
        let mut first_time = f64::NAN;
        let mut next_snapshot = 0u64;
        // The look-ahead filter of the last snapshot or truth row, while no event has moved the
        // filter since: the next look continues from it, so a long gap costs one pass, not one
        // per look.
        let mut looked: Option<(f64, K)> = None;
        // The line of the input row in force, for messages.
        let mut command_at: Option<u64> = None;

        loop {
            // The earliest row ahead; ties: inputs, then measurements (in stream order), then truth.
            let mut best: Option<(Source, Ahead)> = None;
            let mut offer = |source: Source, ahead: Option<Ahead>| {
                if let Some(a) = ahead
                    && best.is_none_or(|(_, b)| a.t < b.t)
                {
                    best = Some((source, a));
                }
            };
            offer(Source::Input, self.inputs.as_ref().and_then(|s| s.ahead.as_ref().map(|a| a.0)));
            for (k, o) in self.observations.iter().enumerate() {
                offer(Source::Observation(k), o.ahead());
            }
            offer(Source::Truth, self.truth.as_ref().and_then(|s| s.ahead.as_ref().map(|a| a.0)));
            let Some((source, ahead)) = best else { break };
            let t = ahead.t;
            events += 1;
            if events.is_multiple_of(4096) {
                bar.set_position(self.read.load(Ordering::Relaxed));
            }
            // Errors name the row; the path is looked up only when there is one. Every time is
            // within MAX_TIME (`Table::time`).
            let time_error = |this: &Self, message: String| ReplayError::Time {
                path: this.source_path(source),
                line: ahead.line,
                message,
            };
            if !started {
                let start = settings.start.unwrap_or(t);
                if t < start {
                    match source {
                        Source::Input => {
                            inputs_before_start += 1;
                            if let Some((_, u)) = self.inputs.as_ref().and_then(|s| s.ahead.as_ref()) {
                                command = InputOf::<K, NX, NU, NP, M, N>::from_vector(u);
                                command_at = Some(ahead.line);
                            }
                        }
                        Source::Observation(k) => self.observations[k].report().before_start += 1,
                        Source::Truth => state.truth_before_start += 1,
                    }
                    self.advance(source)?;
                    continue;
                }
                started = true;
                now = start;
                first_time = start;
            }
            // Every stream is in time order (TimeOrder), so the earliest row ahead is never
            // before `now`.
            if t - now > settings.max_gap {
                return Err(time_error(
                    &self,
                    format!(
                        "time {t} s is {:.6e} s after the previous event of the log (at {now} s, in whichever file), \
                         longer than max_gap = {} s",
                        t - now,
                        settings.max_gap
                    ),
                ));
            }
            let failed = |this: &Self, what: &str, e| {
                let context = this.in_force(what, command_at);
                ReplayError::Filter {
                    context: format!("{}:{}: {context}", crate::error::shown(&this.source_path(source)), ahead.line),
                    source: e,
                }
            };
            // Look-ahead snapshots up to this event.
            if let Some(period) = settings.snapshot_period {
                loop {
                    let ts = first_time + next_snapshot as f64 * period;
                    if ts >= t {
                        break;
                    }
                    next_snapshot += 1;
                    if ts < now {
                        continue;
                    }
                    let ahead_ekf = look(&mut looked, &self.ekf, now, &command, ts, settings.max_step)
                        .map_err(|e| failed(&self, "snapshot", e))?;
                    record_params::<K, NX, NU, NP, M, N>(&mut params, ahead_ekf, ts, Self::TANGENT_PARAMS);
                    path_points.push((ts, ahead_ekf.mean().iter().copied().collect::<Vec<f64>>()));
                    // Bounded whether or not the rows are written: each costs a look-ahead.
                    count_row(&mut rows, settings.max_rows)?;
                    if let Some((p, w)) = &mut csv {
                        write_row::<K, NX, NU, NP, M, N>(
                            p,
                            w,
                            ts,
                            "predict",
                            "",
                            None,
                            ahead_ekf,
                            None,
                            "",
                            recovery.locked(),
                        )?;
                    }
                }
            }
            if source == Source::Truth {
                let ahead_ekf = look(&mut looked, &self.ekf, now, &command, t, settings.max_step)
                    .map_err(|e| failed(&self, "scoring", e))?;
                if let Some((_, values)) = self.truth.as_ref().and_then(|s| s.ahead.as_ref()) {
                    state.score::<K, NX, NU, NP>(ahead_ekf, t, ahead.line, values, &angles, &mut track);
                }
                self.advance(source)?;
                continue;
            }
            // An input or a measurement: the filter itself moves to its time.
            looked = None;
            advance_filter(&mut self.ekf, &command, t - now, settings.max_step)
                .map_err(|e| failed(&self, "predict", e))?;
            recovery.advance(|c| advance_filter(c, &command, t - now, settings.max_step));
            now = t;
            match source {
                Source::Observation(k) => {
                    let key = self.observations[k].key();
                    let outcome = self.observations[k].update(&mut self.ekf, &mut state.health);
                    let (label, observation) = {
                        let r = self.observations[k].report();
                        (r.label.clone(), r.observation)
                    };
                    let recovered = recovery.after_update(
                        &mut self.ekf,
                        self.observations[k].as_mut(),
                        k,
                        &label,
                        key,
                        t,
                        &outcome,
                    );
                    record_params::<K, NX, NU, NP, M, N>(&mut params, &self.ekf, t, Self::TANGENT_PARAMS);
                    count_row(&mut rows, settings.max_rows)?;
                    if let Some((p, w)) = &mut csv {
                        let (nis, gate) = match &outcome {
                            Outcome::Accepted { nis } => (Some(*nis), "accepted"),
                            Outcome::Gated { nis } => (Some(*nis), "gated"),
                            Outcome::Invalid(_) => (None, "invalid"),
                        };
                        write_row::<K, NX, NU, NP, M, N>(
                            p,
                            w,
                            t,
                            "update",
                            observation,
                            key,
                            &self.ekf,
                            nis,
                            gate,
                            recovery.locked(),
                        )?;
                    }
                    if recovered {
                        count_row(&mut rows, settings.max_rows)?;
                        if let Some((p, w)) = &mut csv {
                            write_row::<K, NX, NU, NP, M, N>(
                                p,
                                w,
                                t,
                                "recover",
                                observation,
                                key,
                                &self.ekf,
                                None,
                                "",
                                recovery.locked(),
                            )?;
                        }
                    }
                }
                // The truth was scored above: this is an input.
                Source::Input | Source::Truth => {
                    if let Some((_, u)) = self.inputs.as_ref().and_then(|s| s.ahead.as_ref()) {
                        command = InputOf::<K, NX, NU, NP, M, N>::from_vector(u);
                        command_at = Some(ahead.line);
                    }
                    if input_rows == 0 && inputs_before_start == 0 && t > first_time {
                        zero_input_until = Some(t);
                    }
                    input_rows += 1;
                }
            }
            self.advance(source)?;
        }
        bar.finish_and_clear();
        if !started {
            return Err(ReplayError::Setting {
                setting: "start",
                message: "nothing to replay: every stream is empty or ends before the start".into(),
            });
        }

        let report_streams: Vec<StreamReport> = self.observations.iter_mut().map(|o| o.report().clone()).collect();
        let parameters: Vec<ParamSeries> = params
            .into_iter()
            .enumerate()
            .map(|(j, d)| {
                let items = d.into_items();
                ParamSeries {
                    name: names[NX + j],
                    times: items.iter().map(|i| i.0).collect(),
                    values: items.iter().map(|i| i.1).collect(),
                    sigmas: items.iter().map(|i| i.2).collect(),
                }
            })
            .collect();
        if let Some((p, w)) = csv {
            finish(&p, w)?;
        }
        let track = track.into_items();
        if let Some(o) = outputs {
            o.own("parameters.svg");
            if !parameters.is_empty() {
                plot_parameters(o, K::NAME, &parameters, NX, &truth_columns, &track)?;
            }
        }
        let sigma = self.ekf.covariance().diagonal().map(f64::sqrt);
        Ok(Report {
            filter: K::NAME,
            names: names.to_vec(),
            sigma_names: sigma_names.to_vec(),
            states: NX,
            estimate: self.ekf.mean().iter().copied().collect(),
            sigma: sigma.iter().copied().collect(),
            span: (first_time, now),
            input_rows,
            inputs_before_start,
            zero_input_until,
            inputs_late: self.inputs.as_ref().map_or(0, |s| s.order.late),
            truth_late: self.truth.as_ref().map_or(0, |s| s.order.late),
            inputs_first_late: self.inputs.as_ref().and_then(|s| s.order.first_line()),
            truth_first_late: self.truth.as_ref().and_then(|s| s.order.first_line()),
            input_comments: self.inputs.as_ref().map_or(0, |s| s.table.comments()),
            truth_comments: self.truth.as_ref().map_or(0, |s| s.table.comments()),
            truth_before_start: state.truth_before_start,
            streams: report_streams,
            score: state.finish(&names),
            truth_columns,
            lockouts: recovery.spans,
            lockout_detection: settings.lockout.is_some(),
            repairs: self.ekf.covariance_repairs(),
            health: state.health.report(),
            track,
            parameters,
            path: path_points.into_items(),
            outputs: Vec::new(),
        })
    }

    /// The file a source reads, for messages.
    fn source_path(&self, source: Source) -> PathBuf {
        match source {
            Source::Input => self.inputs.as_ref().map(|s| s.table.path().to_path_buf()),
            Source::Observation(k) => Some(self.observations[k].path().to_path_buf()),
            Source::Truth => self.truth.as_ref().map(|s| s.table.path().to_path_buf()),
        }
        .unwrap_or_default()
    }

    /// What a failed prediction was doing, and which input row was in force.
    fn in_force(&self, what: &str, line: Option<u64>) -> String {
        match (line, &self.inputs) {
            (Some(line), Some(s)) => {
                format!("{what} with the input of {}:{line} in force", crate::error::shown(s.table.path()))
            }
            (None, Some(_)) => format!("{what} with the zero input before the first input row"),
            _ => what.to_string(),
        }
    }

    fn advance(&mut self, source: Source) -> Result<(), ReplayError> {
        match source {
            Source::Input => self.inputs.as_mut().map_or(Ok(()), |s| s.advance()),
            Source::Observation(k) => self.observations[k].advance(),
            Source::Truth => self.truth.as_mut().map_or(Ok(()), |s| s.advance()),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Source {
    Input,
    Observation(usize),
    Truth,
}

/// Counts one more row of the estimates, failing past the limit (each row costs work, written or not).
fn count_row(rows: &mut u64, max: u64) -> Result<(), ReplayError> {
    *rows += 1;
    if *rows > max {
        return Err(ReplayError::Setting {
            setting: "max_rows",
            message: format!("the estimates would exceed {max} rows; raise max_rows or the snapshot period"),
        });
    }
    Ok(())
}

/// Predicts over `dt`, in equal sub-steps no longer than `max_step`.
fn advance_filter<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    ekf: &mut K,
    u: &InputOf<K, NX, NU, NP, M, N>,
    dt: f64,
    max_step: Option<f64>,
) -> Result<(), estimator_core::EstimatorError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    // No time passes between an input row and the measurements at its time: the filter is left
    // exactly as it is. A predict of zero length would still add a per-step noise
    // (`ProcessNoise::PerStepRate`) at every such event, and a rotation's chart would round P.
    if dt == 0.0 {
        return Ok(());
    }
    let steps = max_step.map_or(1.0, |h| (dt / h).ceil().max(1.0));
    let step = dt / steps;
    for _ in 0..steps as u64 {
        ekf.predict(u, step)?;
    }
    Ok(())
}

/// The filter as it will be at `t`: continued from the cached look if it is not later than `t`,
/// otherwise from the filter itself at `now`.
fn look<'a, K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    cache: &'a mut Option<(f64, K)>,
    ekf: &K,
    now: f64,
    u: &InputOf<K, NX, NU, NP, M, N>,
    t: f64,
    max_step: Option<f64>,
) -> Result<&'a K, estimator_core::EstimatorError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    let (from, mut ahead) = match cache.take() {
        Some((at, cached)) if at <= t => (at, cached),
        _ => (now, ekf.clone()),
    };
    advance_filter(&mut ahead, u, t - from, max_step)?;
    Ok(&cache.insert((t, ahead)).1)
}

/// Every estimated parameter's mean and sigma: parameter j is the mean's component NX + j and the
/// tangent's `tangent_params` + j.
fn record_params<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    params: &mut [Decimator<(f64, f64, f64)>],
    ekf: &K,
    t: f64,
    tangent_params: usize,
) where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    for (j, d) in params.iter_mut().enumerate() {
        let t_index = tangent_params + j;
        d.push((t, ekf.mean()[NX + j], ekf.covariance()[(t_index, t_index)].sqrt()));
    }
}

#[allow(clippy::too_many_arguments)]
fn write_row<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>(
    path: &Path,
    w: &mut impl Write,
    t: f64,
    event: &str,
    source: &str,
    key: Option<i64>,
    ekf: &K,
    nis: Option<f64>,
    gate: &str,
    locked: bool,
) -> Result<(), ReplayError>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    let mut text = String::with_capacity(16 * (M + N));
    use std::fmt::Write as _;
    let _ = write!(text, "{t:.6},{event},{source},");
    if let Some(k) = key {
        let _ = write!(text, "{k}");
    }
    for v in ekf.mean().iter() {
        let _ = write!(text, ",{v:.9e}");
    }
    for i in 0..N {
        let _ = write!(text, ",{:.9e}", ekf.covariance()[(i, i)].sqrt());
    }
    match nis {
        Some(n) => {
            let _ = write!(text, ",{n:.6},{gate}");
        }
        None => {
            let _ = write!(text, ",,{gate}");
        }
    }
    let _ = write!(text, ",{}", u8::from(locked));
    line(path, w, format_args!("{text}"))
}

/// Every estimated parameter with its band; where the truth has the parameter, the truth beside it.
fn plot_parameters(
    outputs: &mut Outputs,
    filter: &str,
    parameters: &[ParamSeries],
    states: usize,
    truth_columns: &[usize],
    track: &[TrackPoint],
) -> Result<(), ReplayError> {
    let panels: Vec<estimator_plots::Panel> = parameters
        .iter()
        .enumerate()
        .map(|(j, p)| estimator_plots::Panel {
            title: format!("{filter}: {} with its +-2 sigma band", p.name),
            y_label: p.name.to_string(),
            series: vec![estimator_plots::BandSeries {
                label: "estimate",
                times: &p.times,
                estimates: p.values.clone(),
                sigmas: p.sigmas.clone(),
                color: 0,
            }],
            reference: truth_columns
                .iter()
                .position(|&i| i == states + j)
                .map(|a| ("truth".to_string(), track.iter().map(|point| (point.t, point.truth[a])).collect())),
        })
        .collect();
    outputs.draw("parameters.svg", || estimator_plots::bands_svg(&panels))
}

/// Scoring of one run, and its health monitor.
struct LoopState<const M: usize, const N: usize> {
    truth_columns: Vec<usize>,
    /// The degrees of freedom the truth has, as a mask over the tangent space (a rotation's
    /// three when the truth has its whole quaternion).
    scored: [bool; N],
    sq: Vec<f64>,
    /// The mean's components that belong to a rotation: no RMSE of their own.
    quaternion: [bool; M],
    /// The scored rotations (tangent index of the first axis, mean index of q_w) and their sums
    /// of squared error angles.
    rotations: Vec<(usize, usize)>,
    rotation_sq: Vec<f64>,
    count: usize,
    nees_sum: f64,
    nees_inside: usize,
    nees_count: usize,
    interval: (f64, f64),
    truth_before_start: usize,
    unscored: usize,
    first_unscored: Option<u64>,
    health: Health<N>,
}

impl<const M: usize, const N: usize> LoopState<M, N> {
    fn new(truth_columns: &[usize], chart: &estimator_core::Chart<M, N>, health: Health<N>) -> Self {
        let scored = chart.tangent_mask(&std::array::from_fn(|i| truth_columns.contains(&i)));
        let dof = scored.iter().filter(|&&s| s).count().max(1) as f64;
        let rotations: Vec<(usize, usize)> = chart.rotations().filter(|&(t, _)| scored[t]).collect();
        LoopState {
            truth_columns: truth_columns.to_vec(),
            scored,
            sq: vec![0.0; M],
            quaternion: std::array::from_fn(|i| chart.rotations().any(|(_, start)| (start..start + 4).contains(&i))),
            rotation_sq: vec![0.0; rotations.len()],
            rotations,
            count: 0,
            nees_sum: 0.0,
            nees_inside: 0,
            nees_count: 0,
            interval: (chi2_quantile(dof, 0.025), chi2_quantile(dof, 0.975)),
            truth_before_start: 0,
            unscored: 0,
            first_unscored: None,
            health,
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn score<K, const NX: usize, const NU: usize, const NP: usize>(
        &mut self,
        ekf: &K,
        t: f64,
        line: u64,
        truth: &[f64],
        angles: &[bool; M],
        track: &mut Decimator<TrackPoint>,
    ) where
        K: KalmanFilter<NX, NU, NP, M, N>,
    {
        let mut e = SVector::<f64, M>::zeros();
        let mut full = *ekf.mean();
        for (a, &i) in self.truth_columns.iter().enumerate() {
            let d = ekf.mean()[i] - truth[a];
            e[i] = if angles[i] { wrap_angle(d) } else { d };
            full[i] = truth[a];
        }
        // A truth so far off that its squared error overflows (a corrupt row, a wrong unit) is
        // not scored: it would turn every RMSE into infinity. It is counted and its line named.
        if e.iter().any(|v| !(v * v).is_finite()) {
            self.unscored += 1;
            self.first_unscored.get_or_insert(line);
            self.health.truth(t, f64::MAX, self.scored.iter().filter(|&&s| s).count());
            return;
        }
        for &i in &self.truth_columns {
            self.sq[i] += e[i] * e[i];
        }
        if !self.rotations.is_empty() {
            let d = K::CHART.boxminus(&full, ekf.mean());
            for (sq, &(t, _)) in self.rotation_sq.iter_mut().zip(&self.rotations) {
                *sq += d[t] * d[t] + d[t + 1] * d[t + 1] + d[t + 2] * d[t + 2];
            }
        }
        self.count += 1;
        // The NEES of the marginal over the components the truth has.
        if let Some(nees) = ekf.nees_of(&K::Estimate::from_vector(&full), &self.scored).filter(|v| v.is_finite()) {
            self.health.truth(t, nees, self.scored.iter().filter(|&&s| s).count());
            self.nees_sum += nees;
            self.nees_count += 1;
            if nees >= self.interval.0 && nees <= self.interval.1 {
                self.nees_inside += 1;
            }
        }
        track.push(TrackPoint {
            t,
            estimate: self.truth_columns.iter().map(|&i| ekf.mean()[i]).collect(),
            truth: truth.to_vec(),
        });
    }

    fn finish(&self, names: &[&'static str; M]) -> Option<Score> {
        let n = M;
        if self.count == 0 && self.unscored == 0 {
            return None;
        }
        let mut rmse = vec![None; n];
        for &i in self.truth_columns.iter().filter(|&&i| self.count > 0 && !self.quaternion[i]) {
            rmse[i] = Some((self.sq[i] / self.count as f64).sqrt());
        }
        let k = self.nees_count.max(1) as f64;
        let rotation_rmse = self
            .rotations
            .iter()
            .zip(&self.rotation_sq)
            .filter(|_| self.count > 0)
            .map(|(&(_, start), sq)| {
                (names[start].strip_suffix("_w").unwrap_or(names[start]), (sq / self.count as f64).sqrt())
            })
            .collect();
        Some(Score {
            count: self.count,
            rmse,
            rotation_rmse,
            dof: self.scored.iter().filter(|&&s| s).count(),
            nees_count: self.nees_count,
            nees_mean: if self.nees_count > 0 { self.nees_sum / k } else { f64::NAN },
            nees_inside: self.nees_inside as f64 / k,
            nees_interval: self.interval,
            unscored: self.unscored,
            first_unscored: self.first_unscored,
        })
    }
}

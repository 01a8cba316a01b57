//! The typed streams of a log, each read one row ahead: the inputs (held until the next row), one
//! stream per observation model (its data from columns of the same file or from a table keyed by an
//! id column), and the truth. Columns are found by the model's own names.

use crate::error::{ReplayError, shorten};
use crate::source::Table;
use estimator_core::health::Health;
use estimator_core::nalgebra::SVector;
use estimator_core::{EstimatorError, KalmanFilter, NamedVector, NoiseOf, Observation};
use std::collections::{BTreeMap, BTreeSet};
use std::marker::PhantomData;
use std::path::Path;

/// The longest key table a replay loads \[rows\]; a landmark map or a sensor table is far smaller.
pub const MAX_KEYS: usize = 1_000_000;

/// The most rows of one file that may be earlier than a row above them: they are skipped and
/// reported (a row or two swapped by a logger). One more is an error naming the first: a file
/// sorted by another column, or in reverse, would otherwise lose its rows without a word.
pub const MAX_OUT_OF_ORDER: usize = 10;

/// Checks that a file's rows come in time order.
#[derive(Debug, Clone, Default)]
pub(crate) struct TimeOrder {
    /// The latest time so far, and its line.
    latest: Option<(f64, u64)>,
    /// Rows earlier than `latest`, skipped, and the first of them: (line, time, latest, its line).
    pub late: usize,
    first: Option<(u64, f64, f64, u64)>,
}

impl TimeOrder {
    /// `true` if the row at `t` on `line` is in order; `false` if it is to be skipped; an error
    /// once more than [`MAX_OUT_OF_ORDER`] rows were out of order.
    pub fn check(&mut self, table: &Table, t: f64) -> Result<bool, ReplayError> {
        let line = table.line();
        match self.latest {
            Some((latest, at)) if t < latest => {
                self.late += 1;
                let (l, t, latest, at) = *self.first.get_or_insert((line, t, latest, at));
                if self.late > MAX_OUT_OF_ORDER {
                    return Err(ReplayError::Time {
                        path: table.path().to_path_buf(),
                        line: l,
                        message: format!(
                            "time {t} s is earlier than {latest} s on line {at}, and {} more rows after it are \
                             out of order too: the rows must be in time order (sort the file by its time column)",
                            self.late - 1
                        ),
                    });
                }
                Ok(false)
            }
            _ => {
                self.latest = Some((t, line));
                Ok(true)
            }
        }
    }

    /// The line of the first row out of order.
    pub fn first_line(&self) -> Option<u64> {
        self.first.map(|f| f.0)
    }
}

/// The error of a file that names its columns and holds no row: a run on it would say nothing.
/// `why` ends the sentence "the file has a header but no rows: ...".
pub(crate) fn no_rows(table: &Table, why: &str) -> ReplayError {
    ReplayError::Columns {
        path: table.path().to_path_buf(),
        message: format!("the file has a header but no rows: {why}"),
    }
}

/// A row read ahead: its time and line.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Ahead {
    pub t: f64,
    pub line: u64,
}

/// The inputs `time,<input names>`, each row held from its time until the next.
pub(crate) struct InputStream<const NU: usize> {
    pub table: Table,
    time: usize,
    cols: [usize; NU],
    pub ahead: Option<(Ahead, SVector<f64, NU>)>,
    pub order: TimeOrder,
}

impl<const NU: usize> InputStream<NU> {
    pub fn new(table: Table, names: &[&'static str; NU]) -> Result<Self, ReplayError> {
        let mut required = vec!["time"];
        required.extend(names.iter());
        let found = table.resolve(&required, &[])?;
        let cols = std::array::from_fn(|i| found[i + 1].unwrap_or_default());
        Ok(InputStream { time: found[0].unwrap_or_default(), cols, table, ahead: None, order: TimeOrder::default() })
    }

    pub fn advance(&mut self) -> Result<(), ReplayError> {
        self.ahead = None;
        while self.table.advance()? {
            let t = self.table.time(self.time)?;
            let u = self.table.numbers(&self.cols)?;
            if self.order.check(&self.table, t)? {
                self.ahead = Some((Ahead { t, line: self.table.line() }, u));
                break;
            }
        }
        if self.table.rows() == 0 {
            return Err(no_rows(&self.table, "the inputs need at least one"));
        }
        Ok(())
    }
}

/// Per-measurement data found by an integer id (a landmark's position by its barcode): rows
/// `<key>,<data names>` from a file, or built in code. Keys in `ignored` are skipped and counted
/// apart from unknown ones (MRCLAM's sightings of the other robots).
#[derive(Debug, Clone, Default)]
pub struct KeyTable<const ND: usize> {
    rows: BTreeMap<i64, SVector<f64, ND>>,
    ignored: BTreeSet<i64>,
}

impl<const ND: usize> KeyTable<ND> {
    /// An empty table.
    pub fn new() -> Self {
        KeyTable { rows: BTreeMap::new(), ignored: BTreeSet::new() }
    }

    /// Reads `<key_column>,<data names>` from a table; a duplicate key is an error naming both lines.
    pub fn read(mut table: Table, key_column: &str, data: &[&'static str; ND]) -> Result<Self, ReplayError> {
        let mut required = vec![key_column];
        required.extend(data.iter());
        let found = table.resolve(&required, &[])?;
        let mut out = KeyTable::new();
        let mut lines = BTreeMap::new();
        let cols: [usize; ND] = std::array::from_fn(|k| found[k + 1].unwrap_or_default());
        while table.advance()? {
            let key = table.integer(found[0].unwrap_or_default())?;
            let d = table.numbers(&cols)?;
            if let Some(first) = lines.insert(key, table.line()) {
                return Err(ReplayError::Parse {
                    path: table.path().to_path_buf(),
                    line: table.line(),
                    message: format!("duplicate {key_column} {key}: it is already defined on line {first}"),
                });
            }
            if lines.len() > MAX_KEYS {
                return Err(ReplayError::Parse {
                    path: table.path().to_path_buf(),
                    line: table.line(),
                    message: format!("more than {MAX_KEYS} keys"),
                });
            }
            out.rows.insert(key, d);
        }
        if out.rows.is_empty() {
            return Err(no_rows(&table, "the measurements' data are looked up in it, so it needs at least one"));
        }
        Ok(out)
    }

    /// Adds one row; `false` (and no change) if the key is already there.
    pub fn insert(&mut self, key: i64, data: SVector<f64, ND>) -> bool {
        if self.rows.contains_key(&key) {
            return false;
        }
        self.rows.insert(key, data);
        true
    }

    /// Marks a key whose measurements are to be skipped (and counted).
    pub fn ignore(&mut self, key: i64) {
        self.ignored.insert(key);
    }

    /// The data of a key.
    pub fn get(&self, key: i64) -> Option<&SVector<f64, ND>> {
        self.rows.get(&key)
    }

    /// Every row, by key.
    pub fn iter(&self) -> impl Iterator<Item = (i64, &SVector<f64, ND>)> {
        self.rows.iter().map(|(k, v)| (*k, v))
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// No rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

enum DataSource<const ND: usize> {
    Columns([usize; ND]),
    Keyed { column: usize, table: KeyTable<ND> },
}

/// What became of one measurement.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Outcome {
    Accepted { nis: f64 },
    Gated { nis: f64 },
    Invalid(String),
}

/// Counts of one observation stream, for the summary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StreamReport {
    /// The observation's name.
    pub observation: &'static str,
    /// The observation's name with its file, as the summary shows it.
    pub label: String,
    /// Rows read.
    pub rows: usize,
    /// Updates the gate accepted.
    pub accepted: usize,
    /// Updates the gate rejected.
    pub gated: usize,
    /// Updates the filter rejected as invalid (a landmark at the sensor), with the first reason.
    pub invalid: usize,
    /// The first invalid update's reason.
    pub first_invalid: Option<String>,
    /// Rows whose key is in no table, with the first few keys.
    pub unknown_keys: usize,
    /// The first few unknown keys.
    pub unknown_examples: Vec<i64>,
    /// Rows whose key the table marks as ignored.
    pub ignored_keys: usize,
    /// Rows earlier than the filter's time when they came (the file went back in time), skipped.
    pub late: usize,
    /// The first late row's line.
    pub first_late_line: Option<u64>,
    /// Rows before the start of the replay, skipped.
    pub before_start: usize,
    /// Comment lines skipped.
    pub comments: usize,
}

/// One observation stream, with the observation's type erased so a replay can hold several.
pub(crate) trait ObservationSource<K, const NX: usize, const NU: usize, const NP: usize, const M: usize, const N: usize>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
{
    fn ahead(&self) -> Option<Ahead>;
    fn key(&self) -> Option<i64>;
    fn path(&self) -> &Path;
    fn advance(&mut self) -> Result<(), ReplayError>;
    fn set_gate(&mut self, probability: Option<f64>);
    /// Updates the filter with the measurement ahead, through `health` (which records it).
    fn update(&mut self, ekf: &mut K, health: &mut Health<N>) -> Outcome;
    /// Tries the measurement ahead on another filter (a recovery's candidate), booking nothing:
    /// through the gate if `gated` (`Some(true)`: accepted, `Some(false)`: gated), otherwise
    /// fused whatever its NIS (`Some(true)`: it would have passed the gate). `None`: invalid.
    fn try_update(&self, ekf: &mut K, gated: bool) -> Option<bool>;
    fn report(&mut self) -> &mut StreamReport;
    fn table_size(&self) -> u64;
}

/// A measurement read ahead: when, the outputs, the data and the key it was looked up by.
type Measurement<const NZ: usize, const ND: usize> = (Ahead, SVector<f64, NZ>, SVector<f64, ND>, Option<i64>);

pub(crate) struct ObservationStream<O, const NZ: usize, const ND: usize>
where
    O: NamedVector<NZ>,
{
    table: Table,
    time: usize,
    outs: [usize; NZ],
    data: DataSource<ND>,
    ahead: Option<Measurement<NZ, ND>>,
    gate: Option<estimator_core::Gate>,
    order: TimeOrder,
    report: StreamReport,
    _observation: PhantomData<O>,
}

impl<O, const NZ: usize, const ND: usize> ObservationStream<O, NZ, ND>
where
    O: NamedVector<NZ>,
{
    /// `keyed`: the id column of the file and the table it looks up; otherwise the data are columns.
    pub fn new<const NX: usize, const NP: usize>(
        table: Table,
        keyed: Option<(&str, KeyTable<ND>)>,
    ) -> Result<Self, ReplayError>
    where
        O: Observation<NX, NP, NZ, ND>,
    {
        let data_names = <O::Data as NamedVector<ND>>::NAMES;
        let mut required = vec!["time"];
        required.extend(O::NAMES.iter());
        let data_start = required.len();
        match &keyed {
            Some((key, _)) => required.push(key),
            None => required.extend(data_names.iter()),
        }
        let found = table.resolve(&required, &[])?;
        let col = |i: usize| found[i].unwrap_or_default();
        let outs = std::array::from_fn(|k| col(1 + k));
        let data = match keyed {
            Some((key, keys)) if keys.is_empty() && keys.ignored.is_empty() => {
                return Err(ReplayError::Columns {
                    path: table.path().to_path_buf(),
                    message: format!("the table its `{key}` column looks up is empty"),
                });
            }
            Some((_, keys)) => DataSource::Keyed { column: col(data_start), table: keys },
            None => DataSource::Columns(std::array::from_fn(|k| col(data_start + k))),
        };
        let label = format!("{} ({})", O::NAME, crate::error::shown(table.path()));
        Ok(ObservationStream {
            time: col(0),
            outs,
            data,
            table,
            ahead: None,
            gate: None,
            order: TimeOrder::default(),
            report: StreamReport { observation: O::NAME, label, ..Default::default() },
            _observation: PhantomData,
        })
    }
}

impl<
    K,
    O,
    const NX: usize,
    const NU: usize,
    const NP: usize,
    const M: usize,
    const N: usize,
    const NZ: usize,
    const ND: usize,
> ObservationSource<K, NX, NU, NP, M, N> for ObservationStream<O, NZ, ND>
where
    K: KalmanFilter<NX, NU, NP, M, N>,
    O: Observation<NX, NP, NZ, ND, Noise = NoiseOf<K, NX, NU, NP, M, N>>,
{
    fn ahead(&self) -> Option<Ahead> {
        self.ahead.as_ref().map(|a| a.0)
    }

    fn key(&self) -> Option<i64> {
        self.ahead.as_ref().and_then(|a| a.3)
    }

    fn path(&self) -> &Path {
        self.table.path()
    }

    fn table_size(&self) -> u64 {
        self.table.size()
    }

    fn advance(&mut self) -> Result<(), ReplayError> {
        self.ahead = None;
        // A measurement file without rows is allowed: a run of the process alone.
        self.read_ahead()
    }

    fn set_gate(&mut self, probability: Option<f64>) {
        self.gate = probability.map(estimator_core::Gate::probability);
    }

    fn update(&mut self, ekf: &mut K, health: &mut Health<N>) -> Outcome {
        let Some((_, z, d, _)) = &self.ahead else { return Outcome::Invalid("no measurement".into()) };
        let (z, d) = (O::from_vector(z), O::Data::from_vector(d));
        let result = health.update(ekf, &z, &d, self.gate);
        match result {
            Ok(innovation) => {
                self.report.accepted += 1;
                Outcome::Accepted { nis: innovation.nis }
            }
            Err(EstimatorError::Gated { nis, .. }) => {
                self.report.gated += 1;
                Outcome::Gated { nis }
            }
            Err(e) => {
                self.report.invalid += 1;
                let reason = format!("line {}: {e}", self.table.line());
                self.report.first_invalid.get_or_insert(reason.clone());
                Outcome::Invalid(reason)
            }
        }
    }

    fn try_update(&self, ekf: &mut K, gated: bool) -> Option<bool> {
        let (_, z, d, _) = self.ahead.as_ref()?;
        let (z, d) = (O::from_vector(z), O::Data::from_vector(d));
        let result = ekf.update_with_gate(&z, &d, self.gate.filter(|_| gated));
        let threshold = self.gate.and_then(|g| g.threshold(NZ).ok()).unwrap_or(f64::INFINITY);
        match result {
            Ok(innovation) => Some(innovation.nis <= threshold),
            Err(EstimatorError::Gated { .. }) => Some(false),
            Err(_) => None,
        }
    }

    fn report(&mut self) -> &mut StreamReport {
        // Counted by the reader and the time order; brought up to date when looked at.
        self.report.comments = self.table.comments();
        self.report.late = self.order.late;
        self.report.first_late_line = self.order.first_line();
        &mut self.report
    }
}

impl<O, const NZ: usize, const ND: usize> ObservationStream<O, NZ, ND>
where
    O: NamedVector<NZ>,
{
    /// Reads up to the next row in time order whose key is known.
    fn read_ahead(&mut self) -> Result<(), ReplayError> {
        while self.table.advance()? {
            self.report.rows += 1;
            let t = self.table.time(self.time)?;
            let z = self.table.numbers(&self.outs)?;
            if !self.order.check(&self.table, t)? {
                continue;
            }
            let (d, key) = match &self.data {
                DataSource::Columns(cols) => (self.table.numbers(cols)?, None),
                DataSource::Keyed { column, table } => {
                    let key = self.table.integer(*column)?;
                    match table.get(key) {
                        Some(d) => (*d, Some(key)),
                        None if table.ignored.contains(&key) => {
                            self.report.ignored_keys += 1;
                            continue;
                        }
                        None => {
                            self.report.unknown_keys += 1;
                            if self.report.unknown_examples.len() < 5 && !self.report.unknown_examples.contains(&key) {
                                self.report.unknown_examples.push(key);
                            }
                            continue;
                        }
                    }
                }
            };
            self.ahead = Some((Ahead { t, line: self.table.line() }, z, d, key));
            return Ok(());
        }
        Ok(())
    }
}

/// The truth `time,<names>`: any states and parameters of the model. Those the filter estimates
/// are scored; the other parameters' columns are allowed and ignored.
pub(crate) struct TruthStream {
    pub table: Table,
    time: usize,
    /// (index into the augmented vector, column).
    pub cols: Vec<(usize, usize)>,
    pub ahead: Option<(Ahead, Vec<f64>)>,
    pub order: TimeOrder,
}

impl TruthStream {
    pub fn new(table: Table, augmented: &[&'static str], model_names: &[&'static str]) -> Result<Self, ReplayError> {
        let mut optional: Vec<&str> = augmented.to_vec();
        optional.extend(model_names.iter().filter(|n| !augmented.contains(n)));
        let found = table.resolve(&["time"], &optional)?;
        let cols: Vec<(usize, usize)> = (0..augmented.len()).filter_map(|i| found[1 + i].map(|c| (i, c))).collect();
        if cols.is_empty() {
            return Err(ReplayError::Columns {
                path: table.path().to_path_buf(),
                message: format!(
                    "the truth names none of the filter's states and parameters ({})",
                    shorten(&augmented.join(", "))
                ),
            });
        }
        Ok(TruthStream { time: found[0].unwrap_or_default(), cols, table, ahead: None, order: TimeOrder::default() })
    }

    pub fn advance(&mut self) -> Result<(), ReplayError> {
        self.ahead = None;
        while self.table.advance()? {
            let t = self.table.time(self.time)?;
            let values = self.cols.iter().map(|&(_, c)| self.table.number(c)).collect::<Result<Vec<_>, _>>()?;
            if self.order.check(&self.table, t)? {
                self.ahead = Some((Ahead { t, line: self.table.line() }, values));
                break;
            }
        }
        if self.table.rows() == 0 {
            return Err(no_rows(&self.table, "a truth needs at least one"));
        }
        Ok(())
    }
}

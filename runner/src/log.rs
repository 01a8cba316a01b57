//! A recorded log, whatever its file layout: time-stamped inputs, time-stamped landmark
//! measurements, the landmark table and, when there is one, the ground truth. Readers fill it;
//! every malformed line is an error naming its file and line.

use flate2::read::GzDecoder;
use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Why a log could not be read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file is missing or unreadable.
    #[error("{}: cannot read: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    /// A line is malformed.
    #[error("{}:{line}: {message}", path.display())]
    Parse { path: PathBuf, line: usize, message: String },
    /// The log as a whole is unusable.
    #[error("{0}")]
    Invalid(String),
}

/// A commanded (or measured) speed and turn rate from `t` on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InputRow {
    pub t: f64,
    pub v: f64,
    pub omega: f64,
}

/// A range and bearing to landmark `landmark` at time `t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MeasurementRow {
    pub t: f64,
    pub landmark: u32,
    pub range: f64,
    pub bearing: f64,
}

/// A ground-truth pose at time `t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthRow {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub phi: f64,
}

/// What the reader skipped or repaired, for the summary.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LoadReport {
    /// Measurements of other robots (MRCLAM subjects 1-5), skipped.
    pub other_robots: usize,
    /// Measurements whose barcode or landmark id is in no table, skipped.
    pub unknown_ids: usize,
    /// Rows whose time went backwards, per file; they were merged into time order.
    pub out_of_order: Vec<(PathBuf, usize)>,
}

/// A whole log, every stream sorted by time.
#[derive(Debug, Clone, Default)]
pub struct Log {
    pub inputs: Vec<InputRow>,
    pub measurements: Vec<MeasurementRow>,
    pub landmarks: BTreeMap<u32, (f64, f64)>,
    pub truth: Vec<TruthRow>,
    pub report: LoadReport,
}

/// Reads a whole file, transparently gunzipping a `.gz` one.
pub fn read_text(path: &Path) -> Result<String, LogError> {
    let io = |source| LogError::Io { path: path.to_path_buf(), source };
    let bytes = std::fs::read(path).map_err(io)?;
    if path.extension().is_some_and(|e| e == "gz") {
        let mut text = String::new();
        GzDecoder::new(&bytes[..]).read_to_string(&mut text).map_err(io)?;
        Ok(text)
    } else {
        String::from_utf8(bytes).map_err(|e| io(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))
    }
}

/// Finds `name` or `name.gz` in `dir`.
pub fn find(dir: &Path, name: &str) -> Result<PathBuf, LogError> {
    let plain = dir.join(name);
    let gz = dir.join(format!("{name}.gz"));
    if plain.exists() {
        Ok(plain)
    } else if gz.exists() {
        Ok(gz)
    } else {
        Err(LogError::Io {
            path: plain,
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such file (nor .gz)"),
        })
    }
}

/// The numeric rows of a text table: `sep` splits fields (`None` = any whitespace), lines that are
/// empty or start with `#` are skipped, and `header` lines are skipped at the top. Each row must
/// have `columns.len()` fields, each a number; the error names the file, the line and the column.
pub fn numeric_rows(
    path: &Path,
    text: &str,
    sep: Option<char>,
    header: usize,
    columns: &[&str],
) -> Result<Vec<(usize, Vec<f64>)>, LogError> {
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate().skip(header) {
        let line_no = i + 1;
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = match sep {
            Some(c) => line.split(c).map(str::trim).collect(),
            None => line.split_whitespace().collect(),
        };
        let parse = |message: String| LogError::Parse { path: path.to_path_buf(), line: line_no, message };
        if fields.len() != columns.len() {
            return Err(parse(format!(
                "expected {} columns ({}), found {}",
                columns.len(),
                columns.join(", "),
                fields.len()
            )));
        }
        let mut values = Vec::with_capacity(columns.len());
        for (field, name) in fields.iter().zip(columns) {
            match field.parse::<f64>() {
                Ok(v) if v.is_finite() => values.push(v),
                _ => return Err(parse(format!("column `{name}`: `{field}` is not a finite number"))),
            }
        }
        rows.push((line_no, values));
    }
    Ok(rows)
}

/// Sorts rows by time (stably, so simultaneous rows keep their order) and returns how many rows
/// had a time earlier than the row before them.
pub fn sort_by_time<T>(rows: &mut [T], time: impl Fn(&T) -> f64) -> usize {
    let backwards = rows.windows(2).filter(|w| time(&w[1]) < time(&w[0])).count();
    if backwards > 0 {
        rows.sort_by(|a, b| time(a).total_cmp(&time(b)));
    }
    backwards
}

impl Log {
    /// Sorts every stream by time, recording which files went backwards.
    pub fn sort(&mut self, inputs: &Path, measurements: &Path, truth: Option<&Path>) {
        let mut note = |path: &Path, n: usize| {
            if n > 0 {
                self.report.out_of_order.push((path.to_path_buf(), n));
            }
        };
        note(inputs, sort_by_time(&mut self.inputs, |r| r.t));
        note(measurements, sort_by_time(&mut self.measurements, |r| r.t));
        if let Some(truth) = truth {
            note(truth, sort_by_time(&mut self.truth, |r| r.t));
        }
    }

    /// Checks that the log can drive a filter.
    pub fn validate(&self) -> Result<(), LogError> {
        if self.inputs.is_empty() {
            return Err(LogError::Invalid("the log has no input rows".into()));
        }
        if self.landmarks.is_empty() {
            return Err(LogError::Invalid("the log has no landmarks".into()));
        }
        Ok(())
    }
}

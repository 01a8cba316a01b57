//! Tables streamed from files: a header of column names, then rows, read one at a time so a log of
//! any length takes bounded memory. Gzip (any number of members) is recognised by its magic bytes,
//! not by the file name; a line longer than [`MAX_LINE`] is an error, not an allocation.

use crate::error::{ReplayError, shorten};
use estimator_core::nalgebra::SVector;
use flate2::read::MultiGzDecoder;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// The longest line a table may have [bytes]: no log row comes near it, and a file that is one
/// huge line (or a gzip bomb of one) stops here instead of filling memory.
pub const MAX_LINE: u64 = 1 << 20;

/// The most columns a table may have; a header of more is not a log.
pub const MAX_COLUMNS: usize = 10_000;

/// Counts the bytes read from the file itself (compressed, for gzip), for the progress bar.
struct Counting<R> {
    inner: R,
    read: Arc<AtomicU64>,
}

impl<R: Read> Read for Counting<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.read.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
    }
}

/// Fails a read as soon as a line grows past [`MAX_LINE`].
struct LineLimit<R> {
    inner: R,
    current: u64,
}

impl<R: Read> Read for LineLimit<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            if b == b'\n' {
                self.current = 0;
            } else {
                self.current += 1;
                if self.current > MAX_LINE {
                    return Err(std::io::Error::new(
                        std::io::ErrorKind::InvalidData,
                        format!("a line longer than {} bytes", MAX_LINE),
                    ));
                }
            }
        }
        Ok(n)
    }
}

/// Opens a file for streaming: gunzipped when it starts with the gzip magic bytes, limited in line
/// length, counting its bytes into `read`. Returns the reader and the file's size.
pub fn open(path: &Path, read: Arc<AtomicU64>) -> Result<(Box<dyn Read>, u64), ReplayError> {
    let io = |action, source| ReplayError::Io { path: path.to_path_buf(), action, source };
    let file = std::fs::File::open(path).map_err(|e| io("cannot open", e))?;
    let size = file.metadata().map_err(|e| io("cannot read its size", e))?.len();
    let mut buffered = BufReader::new(Counting { inner: file, read });
    let gzip = buffered.fill_buf().map_err(|e| io("cannot read", e))?.starts_with(&[0x1f, 0x8b]);
    let inner: Box<dyn Read> = if gzip { Box::new(MultiGzDecoder::new(buffered)) } else { Box::new(buffered) };
    Ok((Box::new(LineLimit { inner, current: 0 }), size))
}

enum Inner {
    Csv(Box<csv::Reader<Box<dyn Read>>>, csv::StringRecord),
    /// The line's bytes (valid UTF-8) and the byte ranges of its fields.
    Whitespace(BufReader<Box<dyn Read>>, Vec<u8>, Vec<(usize, usize)>),
}

/// A table of named columns, read row by row.
pub struct Table {
    path: PathBuf,
    columns: Vec<String>,
    ignored: Vec<String>,
    comments: usize,
    inner: Inner,
    line: u64,
    size: u64,
}

impl Table {
    /// A comma-separated file whose first line names the columns. Fields are trimmed; lines
    /// starting with `#` are comments.
    pub fn csv(path: &Path, read: Arc<AtomicU64>) -> Result<Self, ReplayError> {
        let (reader, size) = open(path, read)?;
        let mut csv = csv::ReaderBuilder::new().trim(csv::Trim::All).flexible(true).from_reader(reader);
        let header = csv.headers().map_err(|e| csv_error(path, e))?.clone();
        let columns: Vec<String> = header.iter().map(str::to_string).collect();
        if columns.iter().all(|c| c.is_empty()) {
            return Err(ReplayError::Columns {
                path: path.to_path_buf(),
                message: "the file is empty: it needs a header line naming its columns".into(),
            });
        }
        if columns.iter().all(|c| c.parse::<f64>().is_ok()) {
            return Err(ReplayError::Columns {
                path: path.to_path_buf(),
                message: format!(
                    "no header line: the first line `{}` is data; the file must start with the column names",
                    shorten(&columns.join(","))
                ),
            });
        }
        let mut table = Table {
            path: path.to_path_buf(),
            columns,
            ignored: Vec::new(),
            comments: 0,
            inner: Inner::Csv(Box::new(csv), csv::StringRecord::new()),
            line: 1,
            size,
        };
        table.check_unique()?;
        Ok(table)
    }

    /// A whitespace-separated file without a header (as the MRCLAM `.dat` files are), whose columns
    /// are `columns`. Empty lines and lines starting with `#` are skipped.
    pub fn whitespace(path: &Path, columns: &[&str], read: Arc<AtomicU64>) -> Result<Self, ReplayError> {
        let (reader, size) = open(path, read)?;
        let mut table = Table {
            path: path.to_path_buf(),
            columns: columns.iter().map(|c| c.to_string()).collect(),
            ignored: Vec::new(),
            comments: 0,
            inner: Inner::Whitespace(BufReader::new(reader), Vec::new(), Vec::new()),
            line: 0,
            size,
        };
        table.check_unique()?;
        Ok(table)
    }

    fn check_unique(&mut self) -> Result<(), ReplayError> {
        let columns = |message: String| Err(ReplayError::Columns { path: self.path.clone(), message });
        if self.columns.len() > MAX_COLUMNS {
            return columns(format!("{} columns; a log has at most {MAX_COLUMNS}", self.columns.len()));
        }
        let mut seen = std::collections::HashSet::with_capacity(self.columns.len());
        if let Some(c) = self.columns.iter().find(|c| !seen.insert(c.as_str())) {
            return columns(format!("column `{}` appears twice in the header", shorten(c)));
        }
        Ok(())
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The file's size on disk [bytes].
    pub fn size(&self) -> u64 {
        self.size
    }

    /// The column names, in file order.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// Renames a column before it is looked up (a recording's `time_s` for the model's `time`).
    /// A file that has both names is an error: which column was meant cannot be told.
    pub fn rename(&mut self, from: &str, to: &str) -> Result<(), ReplayError> {
        if from != to && self.columns.iter().any(|c| c == from) && self.columns.iter().any(|c| c == to) {
            return Err(ReplayError::Columns {
                path: self.path.clone(),
                message: format!("the header has both `{from}` and `{to}`, which mean the same column here"),
            });
        }
        for c in &mut self.columns {
            if c == from {
                *c = to.to_string();
            }
        }
        Ok(())
    }

    /// Declares a column of the file that no stream reads (a recording's segment label), so it
    /// is not reported as unknown.
    pub fn ignore(&mut self, column: &str) {
        self.ignored.push(column.to_string());
    }

    /// Comment lines (starting with `#`) skipped so far.
    pub fn comments(&self) -> usize {
        self.comments
    }

    /// The line number of the current row.
    pub fn line(&self) -> u64 {
        self.line
    }

    /// Moves to the next row; `false` at the end of the file.
    pub fn advance(&mut self) -> Result<bool, ReplayError> {
        if !self.next_row()? {
            return Ok(false);
        }
        let found = match &self.inner {
            Inner::Csv(_, record) => record.len(),
            Inner::Whitespace(_, _, fields) => fields.len(),
        };
        if found != self.columns.len() {
            return Err(ReplayError::Parse {
                path: self.path.clone(),
                line: self.line,
                message: format!("expected {} fields ({}), found {found}", self.columns.len(), self.columns.join(", ")),
            });
        }
        Ok(true)
    }

    /// Reads up to the next row that is not blank or a comment (comments are counted, and may
    /// have any number of fields).
    fn next_row(&mut self) -> Result<bool, ReplayError> {
        let path = &self.path;
        match &mut self.inner {
            Inner::Csv(reader, record) => loop {
                if !reader.read_record(record).map_err(|e| csv_error(path, e))? {
                    return Ok(false);
                }
                self.line = record.position().map_or(self.line + 1, |p| p.line());
                if record.get(0).is_some_and(|f| f.starts_with('#')) {
                    self.comments += 1;
                    continue;
                }
                return Ok(true);
            },
            Inner::Whitespace(reader, buf, fields) => loop {
                buf.clear();
                let n = reader.read_until(b'\n', buf).map_err(|e| ReplayError::Io {
                    path: path.clone(),
                    action: "cannot read",
                    source: e,
                })?;
                if n == 0 {
                    return Ok(false);
                }
                self.line += 1;
                let Ok(text) = std::str::from_utf8(buf) else {
                    return Err(ReplayError::Parse {
                        path: path.clone(),
                        line: self.line,
                        message: "the line is not valid UTF-8".into(),
                    });
                };
                // A byte-order mark at the start of the file is not part of the first field.
                let body = text.trim_start_matches('\u{feff}').trim();
                if body.is_empty() {
                    continue;
                }
                if body.starts_with('#') {
                    self.comments += 1;
                    continue;
                }
                // Byte ranges into the line rather than a String per field.
                let base = text.as_ptr() as usize;
                fields.clear();
                fields.extend(body.split_whitespace().map(|f| {
                    let start = f.as_ptr() as usize - base;
                    (start, start + f.len())
                }));
                return Ok(true);
            },
        }
    }

    /// Field `i` of the current row, as text.
    pub fn field(&self, i: usize) -> &str {
        match &self.inner {
            Inner::Csv(_, record) => record.get(i).unwrap_or(""),
            Inner::Whitespace(_, buf, fields) => {
                fields.get(i).and_then(|&(a, b)| std::str::from_utf8(&buf[a..b]).ok()).unwrap_or("")
            }
        }
    }

    fn parse_error(&self, i: usize, what: &str) -> ReplayError {
        ReplayError::Parse {
            path: self.path.clone(),
            line: self.line,
            message: format!("column `{}`: `{}` is not {what}", self.columns[i], shorten(self.field(i))),
        }
    }

    /// Field `i` as a finite number.
    pub fn number(&self, i: usize) -> Result<f64, ReplayError> {
        match self.field(i).parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.parse_error(i, "a finite number")),
        }
    }

    /// The fields at `cols` as finite numbers.
    pub fn numbers<const K: usize>(&self, cols: &[usize; K]) -> Result<SVector<f64, K>, ReplayError> {
        let mut v = SVector::<f64, K>::zeros();
        for (k, &c) in cols.iter().enumerate() {
            v[k] = self.number(c)?;
        }
        Ok(v)
    }

    /// Field `i` as an integer id: `7`, not `7.0` or `6.9`.
    pub fn integer(&self, i: usize) -> Result<i64, ReplayError> {
        self.field(i).parse::<i64>().map_err(|_| self.parse_error(i, "an integer id"))
    }

    /// Finds the columns a stream needs: `required` must all be there, `optional` may be, and any
    /// other column is an error (a misspelt name would otherwise be silently ignored).
    pub fn resolve(&self, required: &[&str], optional: &[&str]) -> Result<Vec<Option<usize>>, ReplayError> {
        let columns = |message: String| ReplayError::Columns { path: self.path.clone(), message };
        let known =
            |c: &String| required.contains(&c.as_str()) || optional.contains(&c.as_str()) || self.ignored.contains(c);
        if let Some(unknown) = self.columns.iter().find(|c| !known(c)) {
            let mut expected: Vec<&str> = required.to_vec();
            expected.extend(optional);
            return Err(columns(format!(
                "unknown column `{}`; the columns here are: {}",
                shorten(unknown),
                expected.join(", ")
            )));
        }
        let find = |name: &str| self.columns.iter().position(|c| c == name);
        let mut out = Vec::with_capacity(required.len() + optional.len());
        for name in required {
            match find(name) {
                Some(i) => out.push(Some(i)),
                None => {
                    return Err(columns(format!(
                        "missing column `{name}`; the header has: {}",
                        shorten(&self.columns.join(","))
                    )));
                }
            }
        }
        out.extend(optional.iter().map(|name| find(name)));
        Ok(out)
    }
}

fn csv_error(path: &Path, e: csv::Error) -> ReplayError {
    let line = e.position().map_or(0, |p| p.line());
    match e.into_kind() {
        csv::ErrorKind::Io(source) => ReplayError::Io { path: path.to_path_buf(), action: "cannot read", source },
        csv::ErrorKind::Utf8 { .. } => {
            ReplayError::Parse { path: path.to_path_buf(), line, message: "the line is not valid UTF-8".into() }
        }
        other => ReplayError::Parse { path: path.to_path_buf(), line, message: format!("{other:?}") },
    }
}

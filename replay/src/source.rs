//! Tables streamed from files: a header of column names, then rows, read one at a time so a log of
//! any length takes bounded memory. Gzip (any number of members) is recognised by its magic bytes,
//! not by the file name; a line longer than [`MAX_LINE`] is an error, not an allocation.

use crate::error::{ReplayError, shorten};
use estimator_core::nalgebra::SVector;
use flate2::read::MultiGzDecoder;
use std::cell::RefCell;
use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// The longest line a table may have \[bytes\]: no log row comes near it, and a file that is one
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

/// A row that cannot be read, by line: the reader's own error, carried through `std::io::Error`
/// so that the CSV parser above it passes it on and the message still names the line.
#[derive(Debug)]
struct RowError {
    line: u64,
    message: String,
}

impl std::fmt::Display for RowError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for RowError {}

fn row_error(line: u64, message: String) -> std::io::Error {
    std::io::Error::new(std::io::ErrorKind::InvalidData, RowError { line, message })
}

/// The error of a read, with the line when the reader knows it.
fn read_error(path: &Path, line: u64, source: std::io::Error) -> ReplayError {
    if source.get_ref().is_some_and(|e| e.is::<RowError>()) {
        let boxed = source.into_inner().and_then(|e| e.downcast::<RowError>().ok());
        if let Some(row) = boxed {
            return ReplayError::Parse { path: path.to_path_buf(), line: row.line, message: row.message };
        }
        return ReplayError::Parse { path: path.to_path_buf(), line, message: "unreadable row".into() };
    }
    ReplayError::Io { path: path.to_path_buf(), action: "cannot read", source }
}

/// Fails a read as soon as a line grows past [`MAX_LINE`], naming the line.
struct LineLimit<R> {
    inner: R,
    current: u64,
    line: u64,
}

impl<R: Read> Read for LineLimit<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        for &b in &buf[..n] {
            if b == b'\n' {
                self.current = 0;
                self.line += 1;
            } else {
                self.current += 1;
                if self.current > MAX_LINE {
                    return Err(row_error(self.line + 1, format!("a line longer than {MAX_LINE} bytes")));
                }
            }
        }
        Ok(n)
    }
}

/// Where the CSV grammar is between two bytes (as the `csv` crate reads it: a quote opens a
/// quoted field only as a field's first byte, `""` inside one is a quote).
#[derive(Debug, Clone, Copy, PartialEq)]
enum Quoting {
    FieldStart,
    Unquoted,
    Quoted,
    /// A quote inside a quoted field: the field's end, or the first of `""`.
    QuotedQuote,
}

/// The lines where the rows handed to the parser begin, in order: the parser's own line count
/// skips blank lines, so the rows are numbered here.
type RowStarts = Rc<RefCell<VecDeque<u64>>>;

/// The CSV text between the file and the parser, a line at a time. A line that starts a row and
/// whose first non-blank byte is `#` is a comment, whatever it holds (an unbalanced quote
/// included): it is counted and never reaches the parser, so no quote in it can swallow the rows
/// after it. Blank lines are dropped too. A row (its quoted line breaks included) longer than
/// [`MAX_LINE`] is an error, so a quote left open cannot fill memory line by line.
struct CsvLines<R> {
    inner: BufReader<R>,
    line: Vec<u8>,
    pos: usize,
    /// Physical lines read, and the line where the current row began.
    number: u64,
    row_start: u64,
    row_bytes: u64,
    state: Quoting,
    comments: Arc<AtomicU64>,
    starts: RowStarts,
}

impl<R: Read> CsvLines<R> {
    fn new(inner: R, comments: Arc<AtomicU64>, starts: RowStarts) -> Self {
        CsvLines {
            inner: BufReader::new(inner),
            line: Vec::new(),
            pos: 0,
            number: 0,
            row_start: 1,
            row_bytes: 0,
            state: Quoting::FieldStart,
            comments,
            starts,
        }
    }

    /// Reads up to the next line the parser must see into `self.line` (empty at the end).
    fn next_line(&mut self) -> std::io::Result<()> {
        self.pos = 0;
        loop {
            self.line.clear();
            if self.inner.read_until(b'\n', &mut self.line)? == 0 {
                return Ok(());
            }
            self.number += 1;
            if self.number == 1 && self.line.starts_with(b"\xef\xbb\xbf") {
                self.line.drain(..3);
            }
            let in_row = self.state == Quoting::Quoted;
            if !in_row {
                let first = self.line.iter().find(|b| !b.is_ascii_whitespace());
                match first {
                    None => continue,
                    Some(b'#') => {
                        self.comments.fetch_add(1, Ordering::Relaxed);
                        continue;
                    }
                    Some(_) => {}
                }
                self.row_start = self.number;
                self.row_bytes = 0;
                self.starts.borrow_mut().push_back(self.number);
            }
            self.row_bytes += self.line.len() as u64;
            // Most rows hold no quote: nothing to follow, and the row ends with the line.
            if !in_row && !self.line.contains(&b'"') {
                self.state = Quoting::FieldStart;
                return Ok(());
            }
            for &b in &self.line {
                self.state = match (self.state, b) {
                    (Quoting::Quoted, b'"') => Quoting::QuotedQuote,
                    (Quoting::Quoted, _) => Quoting::Quoted,
                    (Quoting::FieldStart | Quoting::QuotedQuote, b'"') => Quoting::Quoted,
                    (_, b',' | b'\n') => Quoting::FieldStart,
                    _ => Quoting::Unquoted,
                };
            }
            if self.state == Quoting::Quoted && self.row_bytes > MAX_LINE {
                return Err(row_error(
                    self.row_start,
                    format!("a quoted field opened in this row is still open after {MAX_LINE} bytes (a missing `\"`?)"),
                ));
            }
            return Ok(());
        }
    }
}

impl<R: Read> Read for CsvLines<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        if self.pos == self.line.len() {
            self.next_line()?;
        }
        let n = buf.len().min(self.line.len() - self.pos);
        buf[..n].copy_from_slice(&self.line[self.pos..self.pos + n]);
        self.pos += n;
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
    Ok((Box::new(LineLimit { inner, current: 0, line: 0 }), size))
}

enum Inner {
    /// The parser, its current record and where its rows begin.
    Csv(Box<csv::Reader<Box<dyn Read>>>, csv::StringRecord, RowStarts),
    /// The line's bytes (valid UTF-8) and the byte ranges of its fields.
    Whitespace(BufReader<Box<dyn Read>>, Vec<u8>, Vec<(usize, usize)>),
}

/// A table of named columns, read row by row.
pub struct Table {
    path: PathBuf,
    columns: Vec<String>,
    /// The columns as the file names them (before [`Table::rename`]), for messages.
    labels: Vec<String>,
    ignored: Vec<String>,
    comments: Arc<AtomicU64>,
    /// Data rows read so far.
    rows: u64,
    inner: Inner,
    line: u64,
    size: u64,
}

impl Table {
    /// A comma-separated file whose first line (after comments and blank lines) names the
    /// columns. Fields are trimmed; a line whose first non-blank character is `#` is a comment,
    /// whatever follows (see `CsvLines`).
    pub fn csv(path: &Path, read: Arc<AtomicU64>) -> Result<Self, ReplayError> {
        let (reader, size) = open(path, read)?;
        let comments = Arc::new(AtomicU64::new(0));
        let starts = RowStarts::default();
        let lines: Box<dyn Read> = Box::new(CsvLines::new(reader, comments.clone(), starts.clone()));
        // Rows end at `\n` only (a `\r` before it is trimmed), as CsvLines reads them.
        let mut csv = csv::ReaderBuilder::new()
            .trim(csv::Trim::All)
            .flexible(true)
            .terminator(csv::Terminator::Any(b'\n'))
            .from_reader(lines);
        let header = csv.headers().map_err(|e| csv_error(path, e, &starts))?.clone();
        let header_line = starts.borrow_mut().pop_front().unwrap_or(1);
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
            labels: columns.clone(),
            columns,
            ignored: Vec::new(),
            comments,
            rows: 0,
            inner: Inner::Csv(Box::new(csv), csv::StringRecord::new(), starts),
            line: header_line,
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
            labels: columns.iter().map(|c| c.to_string()).collect(),
            ignored: Vec::new(),
            comments: Arc::new(AtomicU64::new(0)),
            rows: 0,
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

    /// The file's size on disk \[bytes\].
    pub fn size(&self) -> u64 {
        self.size
    }

    /// The column names, in file order.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// Renames a column before it is looked up (a recording's `time_s` for the model's `time`);
    /// messages still name it as the file does. A file that has both names is an error: which
    /// column was meant cannot be told.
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
        self.comments.load(Ordering::Relaxed) as usize
    }

    /// Data rows read so far (not the header, blank lines or comments).
    pub fn rows(&self) -> u64 {
        self.rows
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
        self.rows += 1;
        let found = match &self.inner {
            Inner::Csv(_, record, _) => record.len(),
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
            // Comments and blank lines never reach the parser (CsvLines).
            Inner::Csv(reader, record, starts) => {
                if !reader.read_record(record).map_err(|e| csv_error(path, e, starts))? {
                    return Ok(false);
                }
                self.line = starts.borrow_mut().pop_front().unwrap_or(self.line + 1);
                Ok(true)
            }
            Inner::Whitespace(reader, buf, fields) => loop {
                buf.clear();
                let n = reader.read_until(b'\n', buf).map_err(|e| read_error(path, self.line + 1, e))?;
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
                    self.comments.fetch_add(1, Ordering::Relaxed);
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
            Inner::Csv(_, record, _) => record.get(i).unwrap_or(""),
            Inner::Whitespace(_, buf, fields) => {
                fields.get(i).and_then(|&(a, b)| std::str::from_utf8(&buf[a..b]).ok()).unwrap_or("")
            }
        }
    }

    fn parse_error(&self, i: usize, what: &str) -> ReplayError {
        ReplayError::Parse {
            path: self.path.clone(),
            line: self.line,
            message: format!("column `{}`: `{}` is not {what}", shorten(&self.labels[i]), shorten(self.field(i))),
        }
    }

    /// Field `i` as a finite number.
    pub fn number(&self, i: usize) -> Result<f64, ReplayError> {
        match self.field(i).parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.parse_error(i, "a finite number")),
        }
    }

    /// Field `i` as a time \[s\]: a finite number of magnitude below [`MAX_TIME`](crate::replay::MAX_TIME),
    /// where a double still resolves a microsecond. Every stream reads its times through this, so
    /// a log in micro- or nanoseconds is refused at its first row, naming it.
    pub fn time(&self, i: usize) -> Result<f64, ReplayError> {
        let t = self.number(i)?;
        let limit = crate::replay::MAX_TIME;
        if t.abs() >= limit {
            return Err(ReplayError::Time {
                path: self.path.clone(),
                line: self.line,
                message: format!(
                    "time {t:e} s is beyond {limit:e} s, where a double no longer resolves a microsecond; \
                     are the times in microseconds or nanoseconds? Give them in seconds"
                ),
            });
        }
        Ok(t)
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

/// A parser's error, at the row it was reading (the first not yet taken).
fn csv_error(path: &Path, e: csv::Error, starts: &RowStarts) -> ReplayError {
    let line = starts.borrow().front().copied().unwrap_or_else(|| e.position().map_or(0, |p| p.line()));
    match e.into_kind() {
        csv::ErrorKind::Io(source) => read_error(path, line, source),
        csv::ErrorKind::Utf8 { .. } => {
            ReplayError::Parse { path: path.to_path_buf(), line, message: "the line is not valid UTF-8".into() }
        }
        other => ReplayError::Parse { path: path.to_path_buf(), line, message: format!("{other:?}") },
    }
}

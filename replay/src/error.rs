//! Why a replay stopped. Every error names where: the file, the line, the column and the value
//! (shortened), so a user can find the bad row without reading the whole log.

use std::path::PathBuf;

/// A failed replay.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// A file could not be opened, read or written.
    #[error("{}: {action}: {source}", shown(path))]
    Io {
        /// The file.
        path: PathBuf,
        /// What could not be done, as the message says it ("cannot write").
        action: &'static str,
        /// The system's error.
        source: std::io::Error,
    },
    /// A row or header is malformed.
    #[error("{}:{line}: {message}", shown(path))]
    Parse {
        /// The file.
        path: PathBuf,
        /// The line, from 1.
        line: u64,
        /// What is wrong, with the column and the value.
        message: String,
    },
    /// The header of a file does not match what the model needs.
    #[error("{}: {message}", shown(path))]
    Columns {
        /// The file.
        path: PathBuf,
        /// Which columns are missing, unknown or repeated.
        message: String,
    },
    /// The log's times cannot drive a filter (a gap far too long, times too large to resolve).
    #[error("{}:{line}: {message}", shown(path))]
    Time {
        /// The file.
        path: PathBuf,
        /// The line, from 1.
        line: u64,
        /// What is wrong with the time.
        message: String,
    },
    /// A setting of the replay is invalid.
    #[error("invalid setting `{setting}`: {message}")]
    Setting {
        /// The setting's name.
        setting: &'static str,
        /// Why its value is refused.
        message: String,
    },
    /// The filter rejected something the replay cannot skip (its own predict failed).
    #[error("{context}: {source}")]
    Filter {
        /// Where in the log: the time and the step.
        context: String,
        /// The filter's error.
        source: estimator_core::EstimatorError,
    },
    /// Writing an output (a plot) failed.
    #[error("{}: {message}", shown(path))]
    Output {
        /// The file.
        path: PathBuf,
        /// Why it could not be written.
        message: String,
    },
}

/// A path as it may appear in a message: control characters escaped (a file name can hold an
/// ANSI escape), never cut.
pub fn shown(path: &std::path::Path) -> String {
    escaped(&path.display().to_string())
}

/// Whether a character would act on a terminal rather than show: a control character (an ANSI
/// escape), a byte-order mark, or a bidirectional override that reorders what follows.
fn invisible(c: char) -> bool {
    c.is_control()
        || matches!(c, '\u{feff}' | '\u{200e}' | '\u{200f}' | '\u{061c}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}')
}

/// Text as it may appear in a message, whole, with its invisible characters escaped.
pub fn escaped(text: &str) -> String {
    text.chars().map(|c| if invisible(c) { c.escape_unicode().to_string() } else { c.to_string() }).collect()
}

/// A value as it may appear in a message: at most 40 characters, with the full length said.
/// Control characters, a byte-order mark and other invisible ones are escaped (`\u{0}`, `\u{1b}`),
/// so a message never writes them raw to a terminal.
pub fn shorten(value: &str) -> String {
    const MAX: usize = 40;
    let visible = escaped;
    if value.chars().count() <= MAX {
        return visible(value);
    }
    let head: String = value.chars().take(MAX).collect();
    format!("{}... ({} bytes)", visible(&head), value.len())
}

#[cfg(test)]
mod tests {
    use super::shorten;

    #[test]
    fn long_values_are_cut_and_their_length_said() {
        assert_eq!(shorten("1.5"), "1.5");
        let long = "9".repeat(10_000_000);
        let s = shorten(&long);
        assert!(s.len() < 80, "{s}");
        assert!(s.ends_with("(10000000 bytes)"), "{s}");
        // Cutting never splits a multi-byte character.
        assert!(shorten(&"é".repeat(100)).starts_with(&"é".repeat(40)));
        // Invisible and control characters are shown escaped, never raw.
        assert_eq!(shorten("\u{feff}1.5\u{0}\u{1b}[31m"), "\\u{feff}1.5\\u{0}\\u{1b}[31m");
    }
}

//! The log layer's one error type: what is wrong and where (line, or record and byte, and the
//! column), with a stable kind for the HTTP problem `type`.

use super::compress::{Compression, SourceError, TooLarge};
use std::fmt;
use std::io;

/// What class of problem a log has; stable names (see [`LogErrorKind::slug`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LogErrorKind {
    /// Reading failed below the format (I/O).
    Io,
    /// A gzip or zstd stream is corrupt or ends early.
    Compression,
    /// Nothing at all.
    Empty,
    /// Not a recal log (first line, magic bytes).
    NotALog,
    /// A `recal-log` version this reader does not know.
    Version,
    /// A header line or value is malformed or a required key is missing or duplicated.
    Header,
    /// The column header row names unknown, duplicated or too few columns.
    Columns,
    /// A data row has the wrong number of fields or a value that is not a finite number.
    Value,
    /// A `t_s` off the sample grid, going backwards, or a gap.
    Time,
    /// A line longer than the 64 KiB cap.
    LineTooLong,
    /// A binary record cut short.
    Truncated,
    /// The header is fine but there are no samples.
    NoSamples,
    /// The decoded log exceeds the configured size cap.
    TooLarge,
    /// More samples, or a longer flight, than the configured caps.
    TooLong,
}

impl LogErrorKind {
    /// A stable, URL-friendly name.
    pub fn slug(self) -> &'static str {
        match self {
            LogErrorKind::Io => "io",
            LogErrorKind::Compression => "compression",
            LogErrorKind::Empty => "empty",
            LogErrorKind::NotALog => "not-a-log",
            LogErrorKind::Version => "version",
            LogErrorKind::Header => "header",
            LogErrorKind::Columns => "columns",
            LogErrorKind::Value => "value",
            LogErrorKind::Time => "time",
            LogErrorKind::LineTooLong => "line-too-long",
            LogErrorKind::Truncated => "truncated",
            LogErrorKind::NoSamples => "no-samples",
            LogErrorKind::TooLarge => "too-large",
            LogErrorKind::TooLong => "too-long",
        }
    }
}

/// Where in a log a problem is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Location {
    /// A 1-based line of a text log (or of a binary log's header block).
    Line(u64),
    /// A 0-based data record of a binary log and its byte offset in the decoded stream.
    Record { index: u64, byte: u64 },
}

/// A refused log: kind, place, column where there is one, and what was expected.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LogError {
    pub kind: LogErrorKind,
    pub location: Location,
    pub column: Option<String>,
    pub message: String,
}

impl LogError {
    pub fn at_line(kind: LogErrorKind, line: u64, message: impl Into<String>) -> Self {
        Self {
            kind,
            location: Location::Line(line),
            column: None,
            message: message.into(),
        }
    }

    pub fn with_column(mut self, column: impl Into<String>) -> Self {
        self.column = Some(column.into());
        self
    }

    /// The 1-based line, for text logs and binary headers.
    pub fn line(&self) -> Option<u64> {
        match self.location {
            Location::Line(l) => Some(l),
            Location::Record { .. } => None,
        }
    }
}

impl fmt::Display for LogError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.location {
            Location::Line(l) => write!(f, "line {l}")?,
            Location::Record { index, byte } => write!(f, "record {index} (byte {byte})")?,
        }
        // The column once: not again where the message itself names it.
        if let Some(c) = &self.column {
            if !self.message.contains(&format!("`{c}`")) {
                write!(f, ", column `{c}`")?;
            }
        }
        write!(f, ": {}", self.message)
    }
}

impl std::error::Error for LogError {}

/// At most 40 characters of untrusted text, for messages.
pub fn excerpt(s: &str) -> String {
    let mut out: String = s.chars().take(40).collect();
    if s.chars().count() > 40 {
        out.push('…');
    }
    out.chars()
        .map(|c| if c.is_control() { '\u{FFFD}' } else { c })
        .collect()
}

/// Classifies a read failure: the size cap, a corrupt compressed stream, or the source itself.
pub(super) fn io_error(e: io::Error, at: Location, compression: Compression) -> LogError {
    let (kind, message) = if let Some(t) = TooLarge::behind(&e) {
        (LogErrorKind::TooLarge, t.to_string())
    } else if let Some(s) = e.get_ref().and_then(|i| i.downcast_ref::<SourceError>()) {
        (LogErrorKind::Io, format!("reading the log failed: {s}"))
    } else if compression != Compression::None {
        (
            LogErrorKind::Compression,
            format!(
                "the {} stream is corrupt or ends early: {e}",
                compression.name()
            ),
        )
    } else {
        (LogErrorKind::Io, format!("reading the log failed: {e}"))
    };
    LogError {
        kind,
        location: at,
        column: None,
        message,
    }
}

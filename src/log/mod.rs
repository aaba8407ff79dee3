//! Flight-log formats (service.md, version 1): the CSV log, its compact binary variant
//! (`.rlog`), gzip/zstd by magic bytes, and the simulator's truth file. Reading streams; every
//! refusal names the line (or record and byte), the column and what was expected.

pub mod binary;
pub mod body;
pub mod columns;
pub mod compress;
pub mod error;
pub mod header;
pub mod lines;
pub mod memory;
pub mod reader;
pub mod truth;
pub mod writer;

pub use error::{Location, LogError, LogErrorKind};
pub use header::LogHeader;
pub use reader::{LogReader, ReadOptions, Row};
pub use writer::{LogFormat, LogWriter};

use crate::nav::samples::Samples;
use std::io::Read;
use std::path::Path;

/// A whole decoded log: its header and one copy of its samples.
#[derive(Clone, Debug, PartialEq)]
pub struct FlightLog {
    pub header: LogHeader,
    pub samples: Samples,
}

/// Reads a whole log from any byte stream (plain, gzip or zstd; CSV or binary).
pub fn read_log<'a, R: Read + Send + 'a>(
    r: R,
    options: ReadOptions,
) -> Result<FlightLog, LogError> {
    read_whole(LogReader::new(r, options)?)
}

/// [`read_log`] with a compressed log decoded on a second thread beside the parser (see
/// [`LogReader::new_threaded`]).
pub fn read_log_threaded<R: Read + Send + 'static>(
    r: R,
    options: ReadOptions,
) -> Result<FlightLog, LogError> {
    read_whole(LogReader::new_threaded(r, options)?)
}

fn read_whole(mut reader: LogReader<'_>) -> Result<FlightLog, LogError> {
    let samples = reader.read_samples()?;
    Ok(FlightLog {
        header: reader.header().clone(),
        samples,
    })
}

/// Errors of reading a log file: the file could not be opened, or the log was refused.
#[derive(Debug, thiserror::Error)]
pub enum LogFileError {
    #[error("cannot open {path}: {source}")]
    Open {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {source}")]
    Log { path: String, source: LogError },
}

/// Reads a whole log file.
pub fn read_log_file(path: &Path) -> Result<FlightLog, LogFileError> {
    let name = path.display().to_string();
    let file = std::fs::File::open(path).map_err(|source| LogFileError::Open {
        path: name.clone(),
        source,
    })?;
    read_log_threaded(file, ReadOptions::default())
        .map_err(|source| LogFileError::Log { path: name, source })
}

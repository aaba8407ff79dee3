//! The compact binary log (`.rlog`, compressible as `.rlog.zst` / `.rlog.gz`):
//!
//! | bytes | content |
//! |---|---|
//! | 0–7 | magic `89 52 4C 4F 47 0D 0A 1A` (`\x89RLOG\r\n\x1a`, after PNG: catches text-mode mangling) |
//! | 8–11 | header length L, u32 little-endian (at most 1 MiB) |
//! | 12 … 12+L−1 | the header as UTF-8 text, exactly the CSV log's `# key: value` lines and its column row, each ending in LF |
//! | then | records: one f64 little-endian (IEEE 754 binary64) per column, in the column row's order, until the end |
//!
//! The stream must end on a record boundary. Values obey the same rules as the CSV (finite,
//! time on the grid). Errors in records name the record (0-based) and its byte offset in the
//! decoded stream.

use super::columns::ColumnMap;
use super::compress::{Compression, read_full};
use super::error::{Location, LogError, LogErrorKind, io_error};
use super::header::{LogHeader, read_text_header};
use super::lines::LineReader;
use std::io::Read;

/// The first eight bytes of every binary log.
pub const RLOG_MAGIC: [u8; 8] = [0x89, b'R', b'L', b'O', b'G', 0x0D, 0x0A, 0x1A];
/// Largest header block accepted.
pub const MAX_HEADER_BYTES: u32 = 1 << 20;

/// Reads magic, header block and column row; gives back the stream at the first record and
/// that record's byte offset. The records are cut and parsed by [`super::body`].
pub(super) fn open<'a>(
    mut r: Box<dyn Read + Send + 'a>,
    compression: Compression,
) -> Result<(LogHeader, ColumnMap, Box<dyn Read + Send + 'a>, u64), LogError> {
    let mut fixed = [0u8; 12];
    read_full(&mut r, &mut fixed)
        .map_err(|e| io_error(e, Location::Line(1), compression))
        .and_then(|n| {
            if n < fixed.len() {
                Err(LogError::at_line(
                    LogErrorKind::Truncated,
                    1,
                    format!("binary log ends after {n} bytes, inside its 12-byte preamble"),
                ))
            } else {
                Ok(())
            }
        })?;
    let len = u32::from_le_bytes([fixed[8], fixed[9], fixed[10], fixed[11]]);
    if len > MAX_HEADER_BYTES {
        return Err(LogError::at_line(
            LogErrorKind::Header,
            1,
            format!("binary header block of {len} bytes, at most {MAX_HEADER_BYTES} allowed"),
        ));
    }
    let mut block = vec![0u8; len as usize];
    let n =
        read_full(&mut r, &mut block).map_err(|e| io_error(e, Location::Line(1), compression))?;
    if n < block.len() {
        return Err(LogError::at_line(
            LogErrorKind::Truncated,
            1,
            format!("binary log ends inside its header block ({n} of {len} bytes)"),
        ));
    }
    let mut lines = LineReader::new(block.as_slice());
    let (header, columns) = read_text_header(&mut lines, compression)?;
    if let Some((extra, _)) = lines.next_line(|e, l| io_error(e, Location::Line(l), compression))? {
        return Err(LogError::at_line(
            LogErrorKind::Header,
            extra,
            "binary header block continues after its column row",
        ));
    }
    Ok((header, columns, r, 12 + u64::from(len)))
}

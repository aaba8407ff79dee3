//! Writes logs, CSV or binary, with every value at full precision (shortest text that reads
//! back as the same f64, or the raw f64 bytes).

use super::binary::RLOG_MAGIC;
use super::columns::canonical_names;
use super::header::LogHeader;
use super::reader::Row;
use std::io::{self, Write};
use std::path::Path;

/// Text or binary.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LogFormat {
    Csv,
    Binary,
}

impl LogFormat {
    /// `.rlog`, `.rlog.gz`, `.rlog.zst` are binary; anything else is CSV.
    pub fn for_path(path: &Path) -> Self {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        let stem = name
            .strip_suffix(".gz")
            .or_else(|| name.strip_suffix(".zst"))
            .unwrap_or(name);
        if stem.ends_with(".rlog") {
            LogFormat::Binary
        } else {
            LogFormat::Csv
        }
    }
}

/// Streams rows into a log.
pub struct LogWriter<W: Write> {
    w: W,
    format: LogFormat,
    with_vs: bool,
    line: Vec<u8>,
}

impl<W: Write> LogWriter<W> {
    /// Writes the header and the column row. `with_vs` adds `baro_vs_m_s`.
    pub fn new(mut w: W, header: &LogHeader, format: LogFormat, with_vs: bool) -> io::Result<Self> {
        let mut text = String::new();
        for l in header.lines() {
            text.push_str(&l);
            text.push('\n');
        }
        text.push_str(&canonical_names(header.sample_kind, with_vs).join(","));
        text.push('\n');
        match format {
            LogFormat::Csv => w.write_all(text.as_bytes())?,
            LogFormat::Binary => {
                w.write_all(&RLOG_MAGIC)?;
                let len = u32::try_from(text.len())
                    .map_err(|_| io::Error::other("header block too large"))?;
                w.write_all(&len.to_le_bytes())?;
                w.write_all(text.as_bytes())?;
            }
        }
        Ok(Self {
            w,
            format,
            with_vs,
            line: Vec::with_capacity(256),
        })
    }

    pub fn write_row(&mut self, row: &Row) -> io::Result<()> {
        let slots = row.slots();
        let values = if self.with_vs {
            &slots[..]
        } else {
            &slots[..8]
        };
        match self.format {
            LogFormat::Csv => {
                self.line.clear();
                let mut b = ryu::Buffer::new();
                for (i, v) in values.iter().enumerate() {
                    if i > 0 {
                        self.line.push(b',');
                    }
                    self.line.extend_from_slice(b.format(*v).as_bytes());
                }
                self.line.push(b'\n');
                self.w.write_all(&self.line)
            }
            LogFormat::Binary => {
                self.line.clear();
                for v in values {
                    self.line.extend_from_slice(&v.to_le_bytes());
                }
                self.w.write_all(&self.line)
            }
        }
    }

    /// Writes every sample of a decoded flight (with `baro_vs_m_s` when both have it).
    pub fn write_samples(&mut self, s: &crate::nav::samples::Samples) -> io::Result<()> {
        for k in 0..s.len() {
            self.write_row(&Row {
                t_s: s.t_s[k],
                gyro: s.gyro[k],
                accel: s.accel[k],
                baro_alt_m: s.baro_alt_m[k],
                baro_vs_m_s: s.baro_vs_m_s.as_ref().map(|v| v[k]),
            })?;
        }
        Ok(())
    }

    /// Flushes and hands back the sink.
    pub fn finish(mut self) -> io::Result<W> {
        self.w.flush()?;
        Ok(self.w)
    }
}

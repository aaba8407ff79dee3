//! The simulator's truth file: CSV with `# key: value` header lines and one row per sample,
//! including the last, at full precision; its `t_s` is bit-identical to the log's.
//!
//! Columns: `t_s,lat_deg,lon_deg,alt_m,v_north_m_s,v_up_m_s,v_east_m_s,heading_deg,pitch_deg,roll_deg`
//! (heading in (−180°, 180°]).

use super::error::excerpt;
use super::error::{LogError, LogErrorKind};
use super::lines::LineReader;
use crate::nav::attitude::wrap_deg;
use std::io::{self, Read, Write};

pub const TRUTH_COLUMNS: [&str; 10] = [
    "t_s",
    "lat_deg",
    "lon_deg",
    "alt_m",
    "v_north_m_s",
    "v_up_m_s",
    "v_east_m_s",
    "heading_deg",
    "pitch_deg",
    "roll_deg",
];

/// One row of a truth file (boundary units: degrees).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthRow {
    pub t_s: f64,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    pub v_north_m_s: f64,
    pub v_up_m_s: f64,
    pub v_east_m_s: f64,
    pub heading_deg: f64,
    pub pitch_deg: f64,
    pub roll_deg: f64,
}

impl TruthRow {
    fn values(&self) -> [f64; 10] {
        [
            self.t_s,
            self.lat_deg,
            self.lon_deg,
            self.alt_m,
            self.v_north_m_s,
            self.v_up_m_s,
            self.v_east_m_s,
            wrap_deg(self.heading_deg),
            self.pitch_deg,
            self.roll_deg,
        ]
    }

    fn from_values(v: [f64; 10]) -> Self {
        Self {
            t_s: v[0],
            lat_deg: v[1],
            lon_deg: v[2],
            alt_m: v[3],
            v_north_m_s: v[4],
            v_up_m_s: v[5],
            v_east_m_s: v[6],
            heading_deg: v[7],
            pitch_deg: v[8],
            roll_deg: v[9],
        }
    }
}

/// Writes a truth file (also a SINS trajectory: same columns).
pub struct TruthWriter<W: Write> {
    w: W,
    line: Vec<u8>,
}

impl<W: Write> TruthWriter<W> {
    /// `meta` are `(key, value)` header lines after `# recal-truth: 1`.
    pub fn new(mut w: W, meta: &[(&str, String)]) -> io::Result<Self> {
        writeln!(w, "# recal-truth: 1")?;
        for (k, v) in meta {
            writeln!(w, "# {k}: {v}")?;
        }
        writeln!(w, "{}", TRUTH_COLUMNS.join(","))?;
        Ok(Self {
            w,
            line: Vec::with_capacity(256),
        })
    }

    pub fn write_row(&mut self, row: &TruthRow) -> io::Result<()> {
        self.line.clear();
        let mut b = ryu::Buffer::new();
        for (i, v) in row.values().iter().enumerate() {
            if i > 0 {
                self.line.push(b',');
            }
            self.line.extend_from_slice(b.format(*v).as_bytes());
        }
        self.line.push(b'\n');
        self.w.write_all(&self.line)
    }

    pub fn finish(mut self) -> io::Result<W> {
        self.w.flush()?;
        Ok(self.w)
    }
}

/// A truth file read back: its header lines and rows.
#[derive(Clone, Debug, PartialEq)]
pub struct Truth {
    pub meta: Vec<(String, String)>,
    pub rows: Vec<TruthRow>,
}

/// Reads a truth file (columns matched by name, any order).
pub fn read_truth<R: Read>(r: R) -> Result<Truth, LogError> {
    let mut lines = LineReader::new(r);
    let io = |e: io::Error, l| LogError::at_line(LogErrorKind::Io, l, e.to_string());
    let mut meta = Vec::new();
    let order: Vec<usize> = loop {
        let next = lines.next_line(io)?;
        let Some((no, line)) = next else {
            let after = lines.line_number() + 1;
            return Err(LogError::at_line(
                LogErrorKind::Columns,
                after,
                "no column row",
            ));
        };
        let text = String::from_utf8_lossy(line);
        if let Some(kv) = text.strip_prefix("# ") {
            if let Some((k, v)) = kv.split_once(':') {
                meta.push((k.trim().to_string(), v.trim().to_string()));
            }
            continue;
        }
        let names: Vec<&str> = text.split(',').map(str::trim).collect();
        let mut order = Vec::new();
        for want in TRUTH_COLUMNS {
            match names.iter().position(|n| *n == want) {
                Some(i) => order.push(i),
                None => {
                    return Err(LogError::at_line(
                        LogErrorKind::Columns,
                        no,
                        format!(
                            "missing column `{want}`; expected {}",
                            TRUTH_COLUMNS.join(",")
                        ),
                    )
                    .with_column(want));
                }
            }
        }
        if names.len() != TRUTH_COLUMNS.len() {
            return Err(LogError::at_line(
                LogErrorKind::Columns,
                no,
                format!(
                    "expected the {} columns {}",
                    TRUTH_COLUMNS.len(),
                    TRUTH_COLUMNS.join(",")
                ),
            ));
        }
        break order;
    };
    let mut rows = Vec::new();
    while let Some((no, line)) = lines.next_line(io)? {
        let text = std::str::from_utf8(line)
            .map_err(|_| LogError::at_line(LogErrorKind::Value, no, "not UTF-8 text"))?;
        let fields: Vec<&str> = text.split(',').collect();
        if fields.len() != TRUTH_COLUMNS.len() {
            return Err(LogError::at_line(
                LogErrorKind::Value,
                no,
                format!(
                    "expected {} fields, found {}",
                    TRUTH_COLUMNS.len(),
                    fields.len()
                ),
            ));
        }
        let mut v = [0.0; 10];
        for (slot, &col) in order.iter().enumerate() {
            v[slot] = fields[col]
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    LogError::at_line(
                        LogErrorKind::Value,
                        no,
                        format!("expected a finite number, found `{}`", excerpt(fields[col])),
                    )
                    .with_column(TRUTH_COLUMNS[slot])
                })?;
        }
        rows.push(TruthRow::from_values(v));
    }
    Ok(Truth { meta, rows })
}

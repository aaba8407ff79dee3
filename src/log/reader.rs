//! The streaming log reader: sniffs compression and format, parses the header first, then
//! yields one checked row at a time. The text is never held whole; every refusal says where.

use super::binary::{self, RLOG_MAGIC};
use super::columns::{ColumnMap, SLOT_BARO_VS, SLOT_T, SLOTS};
use super::compress::{self, Capped, Compression, Source};
use super::error::{Location, LogError, LogErrorKind, excerpt, io_error};
use super::header::{LogHeader, read_text_header};
use super::lines::LineReader;
use crate::nav::count::to_u64;
use crate::nav::samples::Samples;
use std::io::{self, Read};

/// How far `t_k` may be from `t_0 + k/sample_rate_hz` (service.md).
pub const TIME_TOLERANCE_S: f64 = 1e-6;

/// Limits applied while reading.
#[derive(Clone, Copy, Debug)]
pub struct ReadOptions {
    /// Cap on the decoded (decompressed) size in bytes.
    pub max_decoded_bytes: u64,
    /// Gaps up to this long are passed on for the core to bridge ([`crate::nav::recorder`]);
    /// longer ones are refused here, naming the line or record [s].
    pub max_gap_s: f64,
    /// Timestamp jitter accepted, as a fraction of the sample period.
    pub jitter_fraction: f64,
    /// Most samples a log may have (what bounds the memory of the job that reads it).
    pub max_samples: u64,
    /// Longest a log may run, first sample to last [s].
    pub max_duration_s: f64,
}

impl Default for ReadOptions {
    fn default() -> Self {
        let r = crate::nav::recorder::RecorderOptions::default();
        Self {
            max_decoded_bytes: u64::MAX,
            max_gap_s: r.max_gap_s,
            jitter_fraction: r.jitter_fraction,
            max_samples: u64::MAX,
            max_duration_s: f64::INFINITY,
        }
    }
}

/// One decoded sample row.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Row {
    pub t_s: f64,
    /// rad/s (`rate`) or rad (`increment`).
    pub gyro: [f64; 3],
    /// m/s² (`rate`) or m/s (`increment`).
    pub accel: [f64; 3],
    pub baro_alt_m: f64,
    pub baro_vs_m_s: Option<f64>,
}

impl Row {
    fn from_slots(v: &[f64; SLOTS], has_vs: bool) -> Self {
        Self {
            t_s: v[SLOT_T],
            gyro: [v[1], v[2], v[3]],
            accel: [v[4], v[5], v[6]],
            baro_alt_m: v[7],
            baro_vs_m_s: has_vs.then_some(v[SLOT_BARO_VS]),
        }
    }

    /// The values in canonical slot order (t, gyro, accel, baro, baro_vs).
    pub fn slots(&self) -> [f64; SLOTS] {
        [
            self.t_s,
            self.gyro[0],
            self.gyro[1],
            self.gyro[2],
            self.accel[0],
            self.accel[1],
            self.accel[2],
            self.baro_alt_m,
            self.baro_vs_m_s.unwrap_or(0.0),
        ]
    }
}

/// Text or binary body.
enum Body<'a> {
    Text(LineReader<Box<dyn Read + Send + 'a>>),
    Binary(binary::RecordReader<'a>),
}

/// Reads a log as a stream of checked rows.
pub struct LogReader<'a> {
    header: LogHeader,
    columns: ColumnMap,
    body: Body<'a>,
    clock: Clock,
    compression: Compression,
    rows: u64,
    first_t_s: f64,
    max_samples: u64,
    max_duration_s: f64,
    fields: Vec<(usize, usize)>,
}

impl<'a> LogReader<'a> {
    /// Opens a log: recognises gzip/zstd and the text or binary format, reads the header and
    /// the column row. Nothing of the samples is read yet.
    pub fn new<R: Read + Send + 'a>(raw: R, options: ReadOptions) -> Result<Self, LogError> {
        Self::open(raw, options, Ok)
    }

    /// Opens a log from `raw` with decoding on `decode_on` (the decompressor as it is, or
    /// moved to a thread).
    fn open<R: Read + Send + 'a>(
        raw: R,
        options: ReadOptions,
        decode_on: impl FnOnce(Box<dyn Read + Send + 'a>) -> io::Result<Box<dyn Read + Send + 'a>>,
    ) -> Result<Self, LogError> {
        let at_start = |e: io::Error| io_error(e, Location::Line(1), Compression::None);
        let (prefix, raw) = compress::peek(Source(raw), 4).map_err(at_start)?;
        let compression = Compression::sniff(&prefix);
        let decoded = compress::decoder(compression, raw)
            .and_then(|d| match compression {
                Compression::None => Ok(d),
                _ => decode_on(d),
            })
            .map_err(|e| io_error(e, Location::Line(1), compression))?;
        let capped: Box<dyn Read + Send + 'a> =
            Box::new(Capped::new(decoded, options.max_decoded_bytes));
        let (prefix, stream) = compress::peek(capped, RLOG_MAGIC.len())
            .map_err(|e| io_error(e, Location::Line(1), compression))?;
        if prefix.is_empty() {
            return Err(LogError::at_line(
                LogErrorKind::Empty,
                1,
                "empty log: expected `# recal-log: 1` on the first line",
            ));
        }
        let (header, columns, body) = if prefix == RLOG_MAGIC {
            let (h, c, r) = binary::open(stream, compression)?;
            (h, c, Body::Binary(r))
        } else {
            let mut lines = LineReader::new(stream);
            let (h, c) = read_text_header(&mut lines, compression)?;
            (h, c, Body::Text(lines))
        };
        let clock = Clock::new(header.sample_rate_hz, &options);
        Ok(Self {
            header,
            columns,
            body,
            clock,
            compression,
            rows: 0,
            first_t_s: 0.0,
            max_samples: options.max_samples,
            max_duration_s: options.max_duration_s,
            fields: Vec::with_capacity(SLOTS),
        })
    }

    /// [`Self::new`] with a compressed log's decompression on a thread of its own when a
    /// second core is there ([`compress::on_own_thread`]): the parser never waits for a
    /// block it could have had decoded meanwhile. Same rows, same errors.
    pub fn new_threaded<R: Read + Send + 'static>(
        raw: R,
        options: ReadOptions,
    ) -> Result<LogReader<'static>, LogError> {
        if !compress::second_core() {
            return LogReader::new(raw, options);
        }
        LogReader::open(raw, options, |d| Ok(compress::on_own_thread(d)))
    }

    pub fn header(&self) -> &LogHeader {
        &self.header
    }

    pub fn columns(&self) -> &ColumnMap {
        &self.columns
    }

    pub fn compression(&self) -> Compression {
        self.compression
    }

    pub fn is_binary(&self) -> bool {
        matches!(self.body, Body::Binary(_))
    }

    /// Rows read so far.
    pub fn rows_read(&self) -> u64 {
        self.rows
    }

    /// The next checked row, `None` after the last; a log without samples is an error.
    pub fn next_row(&mut self) -> Result<Option<Row>, LogError> {
        let compression = self.compression;
        let mut slots = [0.0f64; SLOTS];
        let location = match &mut self.body {
            Body::Text(lines) => {
                let next = lines.next_line(|e, l| io_error(e, Location::Line(l), compression))?;
                let Some((line_no, line)) = next else {
                    let after = lines.line_number() + 1;
                    return self.end(Location::Line(after));
                };
                parse_text_row(line, line_no, &self.columns, &mut self.fields, &mut slots)?;
                Location::Line(line_no)
            }
            Body::Binary(records) => {
                let Some(location) = records.next(&self.columns, &mut slots)? else {
                    let at = records.location();
                    return self.end(at);
                };
                location
            }
        };
        let row = Row::from_slots(&slots, self.columns.has_vs);
        self.clock.check(row.t_s, &location)?;
        self.check_caps(row.t_s, location)?;
        self.rows += 1;
        Ok(Some(row))
    }

    /// The sample and duration caps, at the first row past either.
    fn check_caps(&mut self, t_s: f64, location: Location) -> Result<(), LogError> {
        if self.rows == 0 {
            self.first_t_s = t_s;
        }
        let too_long = |column: Option<&str>, message: String| LogError {
            kind: LogErrorKind::TooLong,
            location: location.clone(),
            column: column.map(str::to_string),
            message,
        };
        if self.rows >= self.max_samples {
            return Err(too_long(
                None,
                format!(
                    "the log has more than the {} samples a log may have",
                    self.max_samples
                ),
            ));
        }
        let duration_s = t_s - self.first_t_s;
        if duration_s > self.max_duration_s {
            return Err(too_long(
                Some("t_s"),
                format!(
                    "the log runs longer than the {:.0} s a log may run ({duration_s:.0} s after its first sample)",
                    self.max_duration_s
                ),
            ));
        }
        Ok(())
    }

    fn end(&self, at: Location) -> Result<Option<Row>, LogError> {
        if self.rows == 0 {
            return Err(LogError {
                kind: LogErrorKind::NoSamples,
                location: at,
                column: None,
                message: "the log has a header but no samples".into(),
            });
        }
        Ok(None)
    }

    /// Reads every row into one decoded copy of the samples.
    pub fn read_samples(&mut self) -> Result<Samples, LogError> {
        let h = &self.header;
        let mut s = Samples::with_capacity(
            h.sample_kind,
            h.sample_rate_hz,
            1 << 16,
            self.columns.has_vs,
        );
        while let Some(row) = self.next_row()? {
            push_row(&mut s, &row);
        }
        Ok(s)
    }
}

/// Appends a row to decoded samples.
pub fn push_row(s: &mut Samples, row: &Row) {
    s.t_s.push(row.t_s);
    s.gyro.push(row.gyro);
    s.accel.push(row.accel);
    s.baro_alt_m.push(row.baro_alt_m);
    if let (Some(vs), Some(v)) = (s.baro_vs_m_s.as_mut(), row.baro_vs_m_s) {
        vs.push(v);
    }
}

/// Splits and parses one CSV data row into canonical slots.
fn parse_text_row(
    line: &[u8],
    line_no: u64,
    columns: &ColumnMap,
    fields: &mut Vec<(usize, usize)>,
    slots: &mut [f64; SLOTS],
) -> Result<(), LogError> {
    let text = std::str::from_utf8(line).map_err(|e| {
        LogError::at_line(
            LogErrorKind::Value,
            line_no,
            format!("not UTF-8 text at byte {} of the line", e.valid_up_to()),
        )
    })?;
    fields.clear();
    let mut from = 0;
    for comma in memchr::memchr_iter(b',', line) {
        fields.push((from, comma));
        from = comma + 1;
    }
    fields.push((from, line.len()));
    if fields.len() != columns.len() {
        let msg = if line.is_empty() {
            format!(
                "empty line; expected {} fields ({})",
                columns.len(),
                columns.names.join(",")
            )
        } else {
            format!(
                "expected {} fields ({}), found {}",
                columns.len(),
                columns.names.join(","),
                fields.len()
            )
        };
        return Err(LogError::at_line(LogErrorKind::Value, line_no, msg));
    }
    for (i, &(a, b)) in fields.iter().enumerate() {
        let field = &text[a..b];
        let value = parse_number(field).ok_or_else(|| {
            LogError::at_line(
                LogErrorKind::Value,
                line_no,
                format!("expected a finite number, found `{}`", excerpt(field)),
            )
            .with_column(columns.names[i].clone())
        })?;
        slots[columns.slots[i]] = value;
    }
    Ok(())
}

#[inline]
fn parse_number(field: &str) -> Option<f64> {
    let v = match field.parse::<f64>() {
        Ok(v) => v,
        Err(_) => field.trim().parse::<f64>().ok()?,
    };
    v.is_finite().then_some(v)
}

/// Checks `t_k` against the sample grid `t_0 + m/rate`: within the jitter tolerance of a
/// slot after the previous one; a skipped slot is a gap, passed on when it is short and has
/// at least [`crate::nav::recorder::BRIDGE_NEIGHBOURS`] samples since the start or the last gap
/// (what a bridge needs), refused otherwise.
pub(super) struct Clock {
    rate_hz: f64,
    t0: f64,
    /// The next expected slot, and the samples read since the last gap.
    k: u64,
    since_gap: u64,
    prev: f64,
    tolerance_s: f64,
    max_missing: u64,
}

impl Clock {
    fn new(rate_hz: f64, options: &ReadOptions) -> Self {
        Self {
            rate_hz,
            t0: f64::NAN,
            k: 0,
            since_gap: 0,
            prev: f64::NAN,
            tolerance_s: (options.jitter_fraction / rate_hz).max(TIME_TOLERANCE_S),
            max_missing: to_u64((options.max_gap_s * rate_hz + 1e-9).floor().max(0.0)),
        }
    }

    fn check(&mut self, t: f64, at: &Location) -> Result<(), LogError> {
        if self.k == 0 {
            self.t0 = t;
            self.prev = t;
            self.k = 1;
            self.since_gap = 1;
            return Ok(());
        }
        let err = |msg: String| LogError {
            kind: LogErrorKind::Time,
            location: at.clone(),
            column: Some("t_s".into()),
            message: msg,
        };
        let expected = self.t0 + self.k as f64 / self.rate_hz;
        if t <= self.prev {
            return Err(err(format!(
                "time goes backwards or repeats: t_s = {t} after {}",
                self.prev
            )));
        }
        let m = ((t - self.t0) * self.rate_hz).round();
        let on_grid = (t - (self.t0 + m / self.rate_hz)).abs() <= self.tolerance_s;
        if !on_grid || m < self.k as f64 {
            return Err(err(format!(
                "expected t_s = {expected} (t_0 + k/sample_rate_hz within {:.1e} s at {} Hz), found {t}",
                self.tolerance_s, self.rate_hz
            )));
        }
        let missing = to_u64(m) - self.k;
        if missing > 0 {
            let need = crate::nav::recorder::BRIDGE_NEIGHBOURS as u64;
            if missing > self.max_missing {
                return Err(err(format!(
                    "gap: {missing} sample(s) missing before this one (expected t_s = {expected}, found {t}): longer than the {:.3} s bridged",
                    self.max_missing as f64 / self.rate_hz
                )));
            }
            if self.since_gap < need {
                return Err(err(format!(
                    "gap: {missing} sample(s) missing before this one (expected t_s = {expected}, found {t}), only {} sample(s) after the start or the previous gap ({need} needed to bridge it; is sample_rate_hz right?)",
                    self.since_gap
                )));
            }
            self.since_gap = 0;
        }
        self.prev = t;
        self.k = to_u64(m) + 1;
        self.since_gap += 1;
        Ok(())
    }
}

//! The streaming log reader: sniffs compression and format, parses the header first, then
//! yields one checked row at a time from the body's parsed blocks ([`super::body`]). The text
//! is never held whole; every refusal says where.

use super::binary::{self, RLOG_MAGIC};
use super::body::{Blocks, Cutter, Layout, Next, Parsed, Slots, Start};
use super::columns::{ColumnMap, SLOT_BARO_VS, SLOT_T, SLOTS};
use super::compress::{self, Capped, Compression, Source};
use super::error::{Location, LogError, LogErrorKind, io_error};
use super::header::{LogHeader, read_text_header};
use super::lines::LineReader;
use super::memory::reserve_huge;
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

/// Reads a log as a stream of checked rows.
pub struct LogReader<'a> {
    header: LogHeader,
    columns: ColumnMap,
    binary: bool,
    blocks: Blocks<'a>,
    /// The block whose rows are being given, and the next of them.
    block: Parsed,
    at: usize,
    /// Once reached: where the body ended, or why it stopped.
    ended: Option<Result<Location, LogError>>,
    clock: Clock,
    compression: Compression,
    rows: u64,
    first_t_s: f64,
    max_samples: u64,
    max_duration_s: f64,
}

impl<'a> LogReader<'a> {
    /// Opens a log: recognises gzip/zstd and the text or binary format, reads the header and
    /// the column row. Nothing of the samples is read yet.
    pub fn new<R: Read + Send + 'a>(raw: R, options: ReadOptions) -> Result<Self, LogError> {
        let at_start = |e: io::Error| io_error(e, Location::Line(1), Compression::None);
        let (prefix, raw) = compress::peek(Source(raw), 4).map_err(at_start)?;
        let compression = Compression::sniff(&prefix);
        let decoded = compress::decoder(compression, raw)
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
        let binary = prefix == RLOG_MAGIC;
        let (header, columns, cutter) = if binary {
            let (h, c, records, first_byte) = binary::open(stream, compression)?;
            let len = 8 * c.len() as u64;
            let start = Start::Record {
                index: 0,
                byte: first_byte,
                len,
            };
            let layout = Layout::Records { len };
            (
                h,
                c,
                Cutter::new(records, layout, Vec::new(), start, compression),
            )
        } else {
            let mut lines = LineReader::new(stream);
            let (h, c) = read_text_header(&mut lines, compression)?;
            let start = Start::Line(lines.line_number() + 1);
            let (pending, rest) = lines.into_parts();
            (
                h,
                c,
                Cutter::new(rest, Layout::Text, pending, start, compression),
            )
        };
        let layout = cutter.layout();
        let first = cutter.start();
        let clock = Clock::new(header.sample_rate_hz, &options);
        Ok(Self {
            blocks: Blocks::inline(Box::new(cutter), layout, columns.clone()),
            header,
            columns,
            binary,
            block: Parsed {
                rows: Vec::new(),
                start: first,
                failure: None,
            },
            at: 0,
            ended: None,
            clock,
            compression,
            rows: 0,
            first_t_s: 0.0,
            max_samples: options.max_samples,
            max_duration_s: options.max_duration_s,
        })
    }

    /// [`Self::new`] with the body read and decoded on a thread of its own and parsed on one
    /// more (compressed) or two (plain) when a second core is there ([`Blocks::on_threads`]):
    /// decompression and parsing share the cores instead of taking turns on one. Same rows,
    /// same errors.
    pub fn new_threaded<R: Read + Send + 'static>(
        raw: R,
        options: ReadOptions,
    ) -> Result<LogReader<'static>, LogError> {
        let mut reader = LogReader::new(raw, options)?;
        reader.blocks = reader.blocks.on_threads();
        Ok(reader)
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
        self.binary
    }

    /// Rows read so far.
    pub fn rows_read(&self) -> u64 {
        self.rows
    }

    /// The next checked row, `None` after the last; a log without samples is an error.
    pub fn next_row(&mut self) -> Result<Option<Row>, LogError> {
        while self.at == self.block.rows.len() {
            if !self.advance()? {
                return Ok(None);
            }
        }
        let slots = self.block.rows[self.at];
        self.check(slots[SLOT_T], 0)?;
        self.at += 1;
        Ok(Some(Row::from_slots(&slots, self.columns.has_vs)))
    }

    /// Reads every row into one decoded copy of the samples, a block at a time.
    pub fn read_samples(&mut self) -> Result<Samples, LogError> {
        let h = &self.header;
        let mut s = Samples::with_capacity(h.sample_kind, h.sample_rate_hz, 0, self.columns.has_vs);
        loop {
            let rows = std::mem::take(&mut self.block.rows);
            let checked = self.push_checked(&rows[self.at..], &mut s);
            self.block.rows = rows;
            checked?;
            self.at = self.block.rows.len();
            if !self.advance()? {
                return Ok(s);
            }
        }
    }

    /// Checks and appends `rows` (the current block's from `self.at` on), up to the first
    /// that fails.
    fn push_checked(&mut self, rows: &[Slots], s: &mut Samples) -> Result<(), LogError> {
        let mut failure = None;
        let mut good = rows.len();
        for (i, v) in rows.iter().enumerate() {
            if let Err(e) = self.check(v[SLOT_T], i) {
                (good, failure) = (i, Some(e));
                break;
            }
        }
        let rows = &rows[..good];
        append_column(&mut s.t_s, rows, |v| v[SLOT_T]);
        append_column(&mut s.gyro, rows, |v| [v[1], v[2], v[3]]);
        append_column(&mut s.accel, rows, |v| [v[4], v[5], v[6]]);
        append_column(&mut s.baro_alt_m, rows, |v| v[7]);
        if let Some(vs) = s.baro_vs_m_s.as_mut() {
            append_column(vs, rows, |v| v[SLOT_BARO_VS]);
        }
        failure.map_or(Ok(()), Err)
    }

    /// The order and cap checks of the row `ahead` rows past `self.at`, counting it read;
    /// a refusal ends the reading (every later call gives it again).
    #[inline]
    fn check(&mut self, t_s: f64, ahead: usize) -> Result<(), LogError> {
        let checked = match self.clock.check(t_s) {
            Ok(()) => self.check_caps(t_s),
            Err(fault) => Err(fault),
        };
        if let Err(fault) = checked {
            return Err(self.refuse(fault, ahead));
        }
        self.rows += 1;
        Ok(())
    }

    /// Ends the reading at the row `ahead` rows past `self.at` with `fault`.
    #[cold]
    fn refuse(&mut self, fault: Fault, ahead: usize) -> LogError {
        let e = fault.at(self.block.start.nth(self.at + ahead));
        self.ended = Some(Err(e.clone()));
        self.block.failure = None;
        self.at = self.block.rows.len();
        e
    }

    /// Makes the next parsed block current; `Ok(false)` at the body's end.
    fn advance(&mut self) -> Result<bool, LogError> {
        let ended = if let Some(e) = self.block.failure.take() {
            Err(e)
        } else if let Some(ended) = self.ended.take() {
            ended
        } else {
            let here = self.block.start.nth(self.at);
            let spent = std::mem::take(&mut self.block.rows);
            self.at = 0;
            match self.blocks.next(spent, &here) {
                Next::Rows(parsed) => {
                    self.block = parsed;
                    return Ok(true);
                }
                Next::End(after) => Ok(after),
                Next::Failed(e) => Err(e),
            }
        };
        self.ended = Some(ended.clone());
        let after = ended?;
        if self.rows == 0 {
            return Err(LogError {
                kind: LogErrorKind::NoSamples,
                location: after,
                column: None,
                message: "the log has a header but no samples".into(),
            });
        }
        Ok(false)
    }

    /// The sample and duration caps, at the first row past either.
    fn check_caps(&mut self, t_s: f64) -> Result<(), Fault> {
        if self.rows == 0 {
            self.first_t_s = t_s;
        }
        if self.rows >= self.max_samples {
            return Err(Fault {
                kind: LogErrorKind::TooLong,
                column: None,
                message: format!(
                    "the log has more than the {} samples a log may have",
                    self.max_samples
                ),
            });
        }
        let duration_s = t_s - self.first_t_s;
        if duration_s > self.max_duration_s {
            return Err(Fault {
                kind: LogErrorKind::TooLong,
                column: Some("t_s"),
                message: format!(
                    "the log runs longer than the {:.0} s a log may run ({duration_s:.0} s after its first sample)",
                    self.max_duration_s
                ),
            });
        }
        Ok(())
    }
}

/// Appends one column of `rows` in one pass (no per-value capacity check).
fn append_column<T>(column: &mut Vec<T>, rows: &[Slots], value: impl Fn(&Slots) -> T) {
    reserve_huge(column, rows.len());
    column.extend(rows.iter().map(value));
}

/// A row refused by the checks that need the rows in order, before its place is known.
struct Fault {
    kind: LogErrorKind,
    column: Option<&'static str>,
    message: String,
}

impl Fault {
    fn at(self, location: Location) -> LogError {
        LogError {
            kind: self.kind,
            location,
            column: self.column.map(str::to_string),
            message: self.message,
        }
    }

    fn time(message: String) -> Self {
        Self {
            kind: LogErrorKind::Time,
            column: Some("t_s"),
            message,
        }
    }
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
    /// Whether a `t` within the tolerance of the next slot can be nothing else.
    next_slot_is_unambiguous: bool,
    max_missing: u64,
}

fn tolerance_under_quarter_period(tolerance_s: f64, rate_hz: f64) -> bool {
    tolerance_s * rate_hz < 0.25
}

impl Clock {
    fn new(rate_hz: f64, options: &ReadOptions) -> Self {
        let tolerance_s = (options.jitter_fraction / rate_hz).max(TIME_TOLERANCE_S);
        Self {
            rate_hz,
            t0: f64::NAN,
            k: 0,
            since_gap: 0,
            prev: f64::NAN,
            tolerance_s,
            next_slot_is_unambiguous: self::tolerance_under_quarter_period(tolerance_s, rate_hz),
            max_missing: to_u64((options.max_gap_s * rate_hz + 1e-9).floor().max(0.0)),
        }
    }

    /// Checks the next `t_k`.
    #[inline]
    fn check(&mut self, t: f64) -> Result<(), Fault> {
        // The common case, decided without rounding: on the very next slot. When the
        // tolerance is under a quarter period, this is exactly the slot the general check's
        // `round` picks, so the outcome is the same.
        if self.next_slot_is_unambiguous
            && t > self.prev
            && (t - (self.t0 + self.k as f64 / self.rate_hz)).abs() <= self.tolerance_s
        {
            self.prev = t;
            self.k += 1;
            self.since_gap += 1;
            return Ok(());
        }
        self.check_any(t)
    }

    /// The general check: the first sample, a gap, or a refusal.
    fn check_any(&mut self, t: f64) -> Result<(), Fault> {
        if self.k == 0 {
            self.t0 = t;
            self.prev = t;
            self.k = 1;
            self.since_gap = 1;
            return Ok(());
        }
        let err = Fault::time;
        let expected = || self.t0 + self.k as f64 / self.rate_hz;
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
                "expected t_s = {} (t_0 + k/sample_rate_hz within {:.1e} s at {} Hz), found {t}",
                expected(),
                self.tolerance_s,
                self.rate_hz
            )));
        }
        let missing = to_u64(m) - self.k;
        if missing > 0 {
            let need = crate::nav::recorder::BRIDGE_NEIGHBOURS as u64;
            if missing > self.max_missing {
                return Err(err(format!(
                    "gap: {missing} sample(s) missing before this one (expected t_s = {}, found {t}): longer than the {:.3} s bridged",
                    expected(),
                    self.max_missing as f64 / self.rate_hz
                )));
            }
            if self.since_gap < need {
                return Err(err(format!(
                    "gap: {missing} sample(s) missing before this one (expected t_s = {}, found {t}), only {} sample(s) after the start or the previous gap ({need} needed to bridge it; is sample_rate_hz right?)",
                    expected(),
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

//! A log's body in blocks: the decoded stream cut at line (CSV) or record (binary) boundaries,
//! each block parsed to rows on its own — inline, or on a pipeline of threads when a second
//! core is there (one thread reads and decodes, two parse, the caller checks the rows' order).
//!
//! Blocks come back in order and each stops at its first bad row, so every refusal is the one
//! a line-by-line reading gives, at the same place. Memory is bounded by the blocks in flight
//! (a few MiB), whatever the log's size.

use super::columns::{ColumnMap, SLOTS};
use super::compress::Compression;
use super::error::{Location, LogError, LogErrorKind, excerpt, io_error};
use super::lines::MAX_LINE_BYTES;
use std::io::{self, Read};
use std::sync::mpsc::{Receiver, Sender, SyncSender, channel, sync_channel};

/// Decoded bytes per block: a few thousand lines, so that handing a block over costs nothing
/// beside parsing it, and small enough to stay in the caches.
pub const BLOCK_BYTES: usize = 1 << 18;
/// Threads that parse blocks when a second core is there and the log is not compressed. A
/// compressed log gets one: its decoding then keeps a core to itself, and it is the slower
/// half (measured on 2 cores: CSV.zst 340 MB/s with two parsers beside the decoder).
const PARSERS: usize = 2;
/// Blocks queued per parser on either side of it: with the ones in hand, the pipeline holds
/// at most `PARSERS × (2 × QUEUED + 1) + 1` blocks (2.75 MiB) of text and their rows.
const QUEUED: usize = 2;

/// One decoded row in canonical slot order ([`super::columns`]).
pub type Slots = [f64; SLOTS];

/// How the body is laid out.
#[derive(Clone, Copy, Debug)]
pub(super) enum Layout {
    /// CSV lines, each ending in LF or CRLF (the last may end without).
    Text,
    /// Fixed records of `len` bytes.
    Records { len: u64 },
}

/// Where a block's first row is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Start {
    /// Its 1-based line.
    Line(u64),
    /// Its 0-based record, the record's byte offset in the decoded stream and the record size.
    Record { index: u64, byte: u64, len: u64 },
}

impl Start {
    /// The place of the block's `i`-th row.
    pub(super) fn nth(self, i: usize) -> Location {
        match self.advanced(i) {
            Start::Line(l) => Location::Line(l),
            Start::Record { index, byte, .. } => Location::Record { index, byte },
        }
    }

    fn advanced(self, rows: usize) -> Start {
        let rows = rows as u64;
        match self {
            Start::Line(l) => Start::Line(l + rows),
            Start::Record { index, byte, len } => Start::Record {
                index: index + rows,
                byte: byte + rows * len,
                len,
            },
        }
    }
}

/// Whole lines or whole records of the decoded stream.
pub(super) struct Block {
    pub bytes: Vec<u8>,
    pub start: Start,
}

/// What the cutter gives: a block, the end (and where a row after the last would be), or the
/// refusal that stopped the stream.
pub(super) enum Cut {
    Block(Block),
    End(Location),
    Failed(LogError),
}

/// Cuts a decoded stream into blocks of whole rows.
pub(super) struct Cutter<R> {
    r: R,
    layout: Layout,
    /// Bytes read after the last whole row.
    pending: Vec<u8>,
    next: Start,
    compression: Compression,
    /// A refusal to give after the block before it.
    failed: Option<LogError>,
}

impl<R: Read> Cutter<R> {
    /// A cutter of `r`, whose first row starts with `pending` (what the header's reading
    /// buffered beyond it) and is at `start`.
    pub(super) fn new(
        r: R,
        layout: Layout,
        pending: Vec<u8>,
        start: Start,
        compression: Compression,
    ) -> Self {
        Self {
            r,
            layout,
            pending,
            next: start,
            compression,
            failed: None,
        }
    }

    pub(super) fn layout(&self) -> Layout {
        self.layout
    }

    /// Where the next block starts.
    pub(super) fn start(&self) -> Start {
        self.next
    }

    /// The next block, in `buf` (a spent block, for its allocation).
    pub(super) fn next(&mut self, mut buf: Vec<u8>) -> Cut {
        if let Some(e) = self.failed.take() {
            return Cut::Failed(e);
        }
        buf.clear();
        buf.append(&mut self.pending);
        let read = fill(&mut self.r, &mut buf, BLOCK_BYTES);
        let at_end = matches!(read, Ok(true));
        let whole = match self.layout {
            Layout::Text if at_end => buf.len(),
            Layout::Text => memchr::memrchr(b'\n', &buf).map_or(0, |i| i + 1),
            Layout::Records { len } => buf.len() - buf.len() % to_usize(len),
        };
        let rows = self.rows_in(&buf[..whole]);
        let start = self.next;
        let after = start.advanced(rows);
        if let Err(e) = read {
            // The rows before the failure are checked first: they may hold an earlier error.
            self.failed = Some(io_error(e, after.nth(0), self.compression));
        } else if at_end && whole < buf.len() {
            let (got, len) = (buf.len() - whole, self.record_len());
            self.failed = Some(LogError {
                kind: LogErrorKind::Truncated,
                location: after.nth(0),
                column: None,
                message: format!("the log ends inside a record ({got} of {len} bytes)"),
            });
        } else if whole == 0 && !at_end {
            // A full block without a line end: the line is longer than any block, so far
            // past the cap; nothing more of it is read.
            return Cut::Failed(line_too_long(after.nth(0)));
        }
        self.pending.extend_from_slice(&buf[whole..]);
        buf.truncate(whole);
        self.next = after;
        if buf.is_empty() {
            return match self.failed.take() {
                Some(e) => Cut::Failed(e),
                None => Cut::End(after.nth(0)),
            };
        }
        Cut::Block(Block { bytes: buf, start })
    }

    fn rows_in(&self, whole: &[u8]) -> usize {
        match self.layout {
            Layout::Text => {
                let ends = memchr::memchr_iter(b'\n', whole).count();
                ends + usize::from(whole.last().is_some_and(|&b| b != b'\n'))
            }
            Layout::Records { len } => whole.len() / to_usize(len),
        }
    }

    fn record_len(&self) -> u64 {
        match self.layout {
            Layout::Text => 0,
            Layout::Records { len } => len,
        }
    }
}

/// Reads into `buf` until it holds `to` bytes or the stream ends; `true` at the end.
fn fill(r: &mut impl Read, buf: &mut Vec<u8>, to: usize) -> io::Result<bool> {
    let mut filled = buf.len();
    if filled >= to {
        return Ok(false);
    }
    buf.resize(to, 0);
    let result = loop {
        if filled == to {
            break Ok(false);
        }
        match r.read(&mut buf[filled..]) {
            Ok(0) => break Ok(true),
            Ok(n) => filled += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => break Err(e),
        }
    };
    buf.truncate(filled);
    result
}

fn to_usize(n: u64) -> usize {
    usize::try_from(n).unwrap_or(usize::MAX)
}

fn line_too_long(at: Location) -> LogError {
    LogError {
        kind: LogErrorKind::LineTooLong,
        location: at,
        column: None,
        message: format!("line longer than {MAX_LINE_BYTES} bytes"),
    }
}

/// A block's rows, and the refusal that stopped it before its end.
pub(super) struct Parsed {
    pub rows: Vec<Slots>,
    pub start: Start,
    pub failure: Option<LogError>,
}

/// Parses `block` into `rows` (emptied first), up to its first bad row.
pub(super) fn parse_block(
    block: &Block,
    layout: Layout,
    columns: &ColumnMap,
    mut rows: Vec<Slots>,
) -> Parsed {
    rows.clear();
    let failure = match layout {
        Layout::Text => parse_lines(&block.bytes, block.start, columns, &mut rows),
        Layout::Records { len } => {
            parse_records(&block.bytes, to_usize(len), block.start, columns, &mut rows)
        }
    };
    Parsed {
        rows,
        start: block.start,
        failure,
    }
}

fn parse_lines(
    bytes: &[u8],
    start: Start,
    columns: &ColumnMap,
    rows: &mut Vec<Slots>,
) -> Option<LogError> {
    let mut fields = Vec::new();
    let mut from = 0;
    while from < bytes.len() {
        let end = memchr::memchr(b'\n', &bytes[from..]).map_or(bytes.len(), |i| from + i);
        let raw = &bytes[from..end];
        from = end + 1;
        let at = start.nth(rows.len());
        let with_cr = raw.last() == Some(&b'\r');
        if raw.len() > MAX_LINE_BYTES + usize::from(with_cr) {
            return Some(line_too_long(at));
        }
        let line = if with_cr { &raw[..raw.len() - 1] } else { raw };
        let mut slots = [0.0; SLOTS];
        if !parse_row_fast(line, columns, &mut slots) {
            if let Err(e) = parse_row(line, at, columns, &mut fields, &mut slots) {
                return Some(e);
            }
        }
        rows.push(slots);
    }
    None
}

/// A CSV row of plain numbers, each followed by its comma: what a well-formed log is made of.
/// Anything else — spaces, a bad field, the wrong count — is `false`, and [`parse_row`]
/// reads the row again to accept it the slow way or to say what is wrong. What this accepts,
/// `str::parse::<f64>` reads as the same value (a property test holds them together).
fn parse_row_fast(line: &[u8], columns: &ColumnMap, slots: &mut Slots) -> bool {
    let mut rest = line;
    let last = columns.slots.len().saturating_sub(1);
    for (i, &slot) in columns.slots.iter().enumerate() {
        let Some((v, n)) = leading_number(rest) else {
            return false;
        };
        slots[slot] = v;
        rest = &rest[n..];
        if i < last {
            match rest.split_first() {
                Some((b',', tail)) => rest = tail,
                _ => return false,
            }
        }
    }
    rest.is_empty()
}

/// Splits and parses one CSV data row into canonical slots, or says what is wrong with it.
pub(super) fn parse_row(
    line: &[u8],
    at: Location,
    columns: &ColumnMap,
    fields: &mut Vec<(usize, usize)>,
    slots: &mut Slots,
) -> Result<(), LogError> {
    let refusal = |message: String| LogError {
        kind: LogErrorKind::Value,
        location: at.clone(),
        column: None,
        message,
    };
    let text = std::str::from_utf8(line).map_err(|e| {
        refusal(format!(
            "not UTF-8 text at byte {} of the line",
            e.valid_up_to()
        ))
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
        return Err(refusal(msg));
    }
    for (i, &(a, b)) in fields.iter().enumerate() {
        let field = &text[a..b];
        let value = parse_number(field).ok_or_else(|| {
            refusal(format!(
                "expected a finite number, found `{}`",
                excerpt(field)
            ))
            .with_column(columns.names[i].clone())
        })?;
        slots[columns.slots[i]] = value;
    }
    Ok(())
}

/// A field as a finite number, surrounding spaces allowed.
pub fn parse_number(field: &str) -> Option<f64> {
    let v = match field.parse::<f64>() {
        Ok(v) => v,
        Err(_) => field.trim().parse::<f64>().ok()?,
    };
    v.is_finite().then_some(v)
}

/// The finite number `bytes` start with, and its length: the fast path's reading of a field.
#[inline]
fn leading_number(bytes: &[u8]) -> Option<(f64, usize)> {
    match fast_float2::parse_partial::<f64, _>(bytes) {
        Ok((v, n)) if v.is_finite() => Some((v, n)),
        _ => None,
    }
}

/// The fast path's reading of one whole field, or `None` (for the property test that holds
/// [`leading_number`], which [`parse_row_fast`] uses, to [`parse_number`]).
pub fn parse_number_fast(field: &[u8]) -> Option<f64> {
    leading_number(field).and_then(|(v, n)| (n == field.len()).then_some(v))
}

fn parse_records(
    bytes: &[u8],
    len: usize,
    start: Start,
    columns: &ColumnMap,
    rows: &mut Vec<Slots>,
) -> Option<LogError> {
    let width = columns.slots.len().min(SLOTS);
    let mut slot_of = [0usize; SLOTS];
    slot_of[..width].copy_from_slice(&columns.slots[..width]);
    let canonical = slot_of[..width].iter().enumerate().all(|(i, &s)| i == s);
    rows.reserve(bytes.len() / len.max(1));
    for record in bytes.chunks_exact(len) {
        let mut values = [0.0; SLOTS];
        for (v, b) in values.iter_mut().zip(record.chunks_exact(8)) {
            let mut le = [0u8; 8];
            le.copy_from_slice(b);
            *v = f64::from_le_bytes(le);
        }
        if !values.iter().all(|v| v.is_finite()) {
            return Some(not_finite(&values[..width], columns, start.nth(rows.len())));
        }
        if canonical {
            rows.push(values);
        } else {
            let mut slots = [0.0; SLOTS];
            for (&v, &slot) in values[..width].iter().zip(&slot_of[..width]) {
                slots[slot] = v;
            }
            rows.push(slots);
        }
    }
    None
}

/// The refusal of a record with a value that is not finite, naming the first such column.
#[cold]
fn not_finite(values: &[f64], columns: &ColumnMap, at: Location) -> LogError {
    let (i, v) = values
        .iter()
        .enumerate()
        .find(|(_, v)| !v.is_finite())
        .map_or((0, f64::NAN), |(i, &v)| (i, v));
    LogError {
        kind: LogErrorKind::Value,
        location: at,
        column: columns.names.get(i).cloned(),
        message: format!("expected a finite number, found {v}"),
    }
}

/// What the body gives next: a parsed block, the end, or the refusal that stopped the stream.
pub(super) enum Next {
    Rows(Parsed),
    End(Location),
    Failed(LogError),
}

/// The blocks of a body, read and parsed on the caller's thread or on a pipeline.
pub(super) enum Blocks<'a> {
    Inline {
        cutter: Box<Cutter<Box<dyn Read + Send + 'a>>>,
        layout: Layout,
        columns: ColumnMap,
        spare: Vec<u8>,
    },
    Pipeline(Pipeline),
}

impl<'a> Blocks<'a> {
    pub(super) fn inline(
        cutter: Box<Cutter<Box<dyn Read + Send + 'a>>>,
        layout: Layout,
        columns: ColumnMap,
    ) -> Self {
        Blocks::Inline {
            cutter,
            layout,
            columns,
            spare: Vec::new(),
        }
    }

    /// The next parsed block; `spent` is the last one's rows, given back for reuse, and `here`
    /// where the reading stands (for a pipeline that broke).
    pub(super) fn next(&mut self, spent: Vec<Slots>, here: &Location) -> Next {
        match self {
            Blocks::Inline {
                cutter,
                layout,
                columns,
                spare,
            } => match cutter.next(std::mem::take(spare)) {
                Cut::Block(block) => {
                    let parsed = parse_block(&block, *layout, columns, spent);
                    *spare = block.bytes;
                    Next::Rows(parsed)
                }
                Cut::End(at) => Next::End(at),
                Cut::Failed(e) => Next::Failed(e),
            },
            Blocks::Pipeline(p) => p.next(spent, here),
        }
    }
}

impl Blocks<'static> {
    /// The same blocks read and decoded on a thread of their own and parsed on one or
    /// [`PARSERS`] more, when a second core is there and the threads start; as they were otherwise.
    pub(super) fn on_threads(self) -> Self {
        match self {
            Blocks::Inline {
                cutter,
                layout,
                columns,
                ..
            } if super::compress::second_core() => {
                let parsers = match cutter.compression {
                    Compression::None => PARSERS,
                    Compression::Gzip | Compression::Zstd => 1,
                };
                match Pipeline::start(cutter, layout, &columns, parsers) {
                    Ok(p) => Blocks::Pipeline(p),
                    Err(cutter) => Blocks::inline(cutter, layout, columns),
                }
            }
            other => other,
        }
    }
}

/// The reading end of the threads: block `n` comes from parser `n % parsers`, so the blocks
/// arrive in order without a reordering buffer.
pub(super) struct Pipeline {
    parsed: Vec<Receiver<Next>>,
    spent: Vec<Sender<Vec<Slots>>>,
    seq: usize,
}

type Source = Box<Cutter<Box<dyn Read + Send + 'static>>>;

impl Pipeline {
    /// Starts the parsers, then the reader; gives the cutter back when a thread cannot start
    /// (the threads started end on their own once their channels close).
    fn start(
        cutter: Source,
        layout: Layout,
        columns: &ColumnMap,
        parsers: usize,
    ) -> Result<Self, Source> {
        let (spent_bytes_tx, spent_bytes) = channel::<Vec<u8>>();
        let mut to_parsers: Vec<SyncSender<Cut>> = Vec::with_capacity(parsers);
        let mut parsed = Vec::with_capacity(parsers);
        let mut spent = Vec::with_capacity(parsers);
        for i in 0..parsers {
            let (cut_tx, cuts) = sync_channel::<Cut>(QUEUED);
            let (parsed_tx, parsed_rx) = sync_channel::<Next>(QUEUED);
            let (spent_tx, spent_rx) = channel::<Vec<Slots>>();
            let columns = columns.clone();
            let bytes_back = spent_bytes_tx.clone();
            let started = std::thread::Builder::new()
                .name(format!("recal-parse-{i}"))
                .spawn(move || {
                    parse_on(&cuts, &parsed_tx, &spent_rx, &bytes_back, layout, &columns)
                });
            if started.is_err() {
                return Err(cutter);
            }
            to_parsers.push(cut_tx);
            parsed.push(parsed_rx);
            spent.push(spent_tx);
        }
        // The cutter is handed over once its thread exists, so that a failed start keeps it.
        let (hand_over, handed) = sync_channel::<Source>(1);
        let started = std::thread::Builder::new()
            .name("recal-read".into())
            .spawn(move || {
                if let Ok(mut cutter) = handed.recv() {
                    cut_on(&mut cutter, &to_parsers, &spent_bytes);
                }
            });
        if started.is_err() {
            return Err(cutter);
        }
        if let Err(std::sync::mpsc::SendError(cutter)) = hand_over.send(cutter) {
            return Err(cutter);
        }
        Ok(Self {
            parsed,
            spent,
            seq: 0,
        })
    }

    fn next(&mut self, spent: Vec<Slots>, here: &Location) -> Next {
        let i = self.seq % self.parsed.len();
        // The parser may be done: then the rows are simply dropped.
        let _ = self.spent[i].send(spent);
        match self.parsed[i].recv() {
            Ok(next) => {
                self.seq += 1;
                next
            }
            Err(_) => Next::Failed(LogError {
                kind: LogErrorKind::Io,
                location: here.clone(),
                column: None,
                message: "a parsing thread ended before the end of the log".into(),
            }),
        }
    }
}

/// The reader thread: cuts blocks and deals them to the parsers in turn, up to the end or the
/// first refusal; stops early when a parser is gone (the reading end was dropped).
fn cut_on(
    cutter: &mut Cutter<Box<dyn Read + Send>>,
    parsers: &[SyncSender<Cut>],
    spent: &Receiver<Vec<u8>>,
) {
    for seq in 0.. {
        let cut = cutter.next(spent.try_recv().unwrap_or_default());
        let last = !matches!(cut, Cut::Block(_));
        if parsers[seq % parsers.len()].send(cut).is_err() || last {
            return;
        }
    }
}

/// A parser thread: parses each block it is dealt and passes the end or a refusal on as it
/// came.
fn parse_on(
    cuts: &Receiver<Cut>,
    parsed: &SyncSender<Next>,
    spent: &Receiver<Vec<Slots>>,
    bytes_back: &Sender<Vec<u8>>,
    layout: Layout,
    columns: &ColumnMap,
) {
    while let Ok(cut) = cuts.recv() {
        let next = match cut {
            Cut::Block(block) => {
                let rows = spent.try_recv().unwrap_or_default();
                let p = parse_block(&block, layout, columns, rows);
                let _ = bytes_back.send(block.bytes);
                Next::Rows(p)
            }
            Cut::End(at) => Next::End(at),
            Cut::Failed(e) => Next::Failed(e),
        };
        if parsed.send(next).is_err() {
            return;
        }
    }
}

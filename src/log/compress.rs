//! Compression by magic bytes on the way in, by file extension on the way out, and a cap on
//! the decoded size (a decompression bomb is refused, not inflated).

use std::fs::File;
use std::io::{self, BufWriter, Read, Write};
use std::path::Path;

pub const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];
pub const ZSTD_MAGIC: [u8; 4] = [0x28, 0xb5, 0x2f, 0xfd];

/// How a stream is compressed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Compression {
    None,
    Gzip,
    Zstd,
}

impl Compression {
    pub fn name(self) -> &'static str {
        match self {
            Compression::None => "none",
            Compression::Gzip => "gzip",
            Compression::Zstd => "zstd",
        }
    }

    /// Recognises gzip and zstd by their magic bytes.
    pub fn sniff(prefix: &[u8]) -> Self {
        if prefix.starts_with(&GZIP_MAGIC) {
            Compression::Gzip
        } else if prefix.starts_with(&ZSTD_MAGIC) {
            Compression::Zstd
        } else {
            Compression::None
        }
    }

    /// From a file name: `.gz` or `.zst` at the end.
    pub fn for_path(path: &Path) -> Self {
        match path.extension().and_then(|e| e.to_str()) {
            Some("gz") => Compression::Gzip,
            Some("zst") => Compression::Zstd,
            _ => Compression::None,
        }
    }
}

/// Reads up to `n` bytes without losing them: returns them and a reader that yields them first.
pub fn peek<'a, R: Read + Send + 'a>(
    mut r: R,
    n: usize,
) -> io::Result<(Vec<u8>, Box<dyn Read + Send + 'a>)> {
    let mut prefix = vec![0u8; n];
    let got = read_full(&mut r, &mut prefix)?;
    prefix.truncate(got);
    let head = io::Cursor::new(prefix.clone());
    Ok((prefix, Box::new(head.chain(r))))
}

/// Marks errors of the underlying source so that they are not mistaken for a corrupt stream.
#[derive(Debug)]
pub struct SourceError(pub io::Error);

impl std::fmt::Display for SourceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}
impl std::error::Error for SourceError {}

/// Wraps the raw source, tagging its errors with [`SourceError`].
pub struct Source<R>(pub R);

impl<R: Read> Read for Source<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        self.0
            .read(buf)
            .map_err(|e| io::Error::new(e.kind(), SourceError(e)))
    }
}

/// A size cap was exceeded: of the decoded log, or (`as_sent`) of the bytes as they came.
#[derive(Debug)]
pub struct TooLarge {
    pub limit: u64,
    pub as_sent: bool,
}

impl std::fmt::Display for TooLarge {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = if self.as_sent {
            "log as sent"
        } else {
            "decoded log"
        };
        write!(f, "{what} larger than the {} byte limit", self.limit)
    }
}

impl TooLarge {
    /// The cap behind `e`, directly or under the [`SourceError`] a source's error is tagged
    /// with (a cap enforced while the bytes arrive fails the source).
    pub fn behind(e: &io::Error) -> Option<&TooLarge> {
        let inner = e.get_ref()?;
        inner.downcast_ref::<TooLarge>().or_else(|| {
            let SourceError(source) = inner.downcast_ref::<SourceError>()?;
            source.get_ref()?.downcast_ref::<TooLarge>()
        })
    }
}
impl std::error::Error for TooLarge {}

/// Counts decoded bytes and fails once they pass `limit`.
pub struct Capped<R> {
    inner: R,
    limit: u64,
    seen: u64,
}

impl<R> Capped<R> {
    pub fn new(inner: R, limit: u64) -> Self {
        Self {
            inner,
            limit,
            seen: 0,
        }
    }
}

impl<R: Read> Read for Capped<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.seen += n as u64;
        if self.seen > self.limit {
            return Err(io::Error::other(TooLarge {
                limit: self.limit,
                as_sent: false,
            }));
        }
        Ok(n)
    }
}

/// Opens the decoder that `compression` needs over `r`.
pub fn decoder<'a>(
    compression: Compression,
    r: Box<dyn Read + Send + 'a>,
) -> io::Result<Box<dyn Read + Send + 'a>> {
    Ok(match compression {
        Compression::None => r,
        Compression::Gzip => Box::new(flate2::read::MultiGzDecoder::new(r)),
        Compression::Zstd => Box::new(zstd::stream::read::Decoder::new(r)?),
    })
}

/// Decoded bytes per block handed from the decoding thread to the parser (small enough to
/// stay in the caches between the two).
const BLOCK_BYTES: usize = 1 << 17;
/// Blocks decoded ahead of the parser at most: with the two in hand, the pipeline holds
/// `(BLOCKS_AHEAD + 2) × BLOCK_BYTES` (1.25 MiB) whatever the log's size.
const BLOCKS_AHEAD: usize = 8;

/// Runs `decoded` (a decompressor) on a thread of its own, `BLOCKS_AHEAD` blocks ahead of
/// whoever reads the result: decompression and parsing then share the two cores instead of
/// taking turns on one. Errors arrive in order, as the decoder raised them (their kinds and
/// the [`TooLarge`] / [`SourceError`] behind them intact); the end of the stream is an
/// explicit empty block, so a thread that died is an error, never a shorter log; dropping
/// the reader stops the thread at its next block. Consumed blocks go back to the thread for
/// reuse, so a long log costs no more allocation than a short one. When no thread can be
/// started, `decoded` is returned as it was: one thread, the same bytes.
pub fn on_own_thread(decoded: Box<dyn Read + Send + 'static>) -> Box<dyn Read + Send + 'static> {
    use std::sync::mpsc::{channel, sync_channel};
    let (blocks_tx, blocks) = sync_channel::<io::Result<Vec<u8>>>(BLOCKS_AHEAD);
    let (spent, spent_rx) = channel::<Vec<u8>>();
    // The decoder is handed over once the thread exists, so that a failed spawn keeps it.
    let (hand_over, handed) = sync_channel::<Box<dyn Read + Send + 'static>>(1);
    let spawned = std::thread::Builder::new()
        .name("recal-decode".into())
        .spawn(move || {
            let Ok(mut decoded) = handed.recv() else {
                return;
            };
            loop {
                let mut block = spent_rx.try_recv().unwrap_or_default();
                block.resize(BLOCK_BYTES, 0);
                let message = match read_full(&mut decoded, &mut block) {
                    Ok(filled) => {
                        block.truncate(filled);
                        Ok(block)
                    }
                    Err(e) => Err(e),
                };
                // A short block is the last; the end itself is an empty block (sent after a
                // short one). A failed send means the reader is gone: nothing left to do.
                let full = matches!(&message, Ok(b) if b.len() == BLOCK_BYTES);
                let short = matches!(&message, Ok(b) if !b.is_empty() && b.len() < BLOCK_BYTES);
                if blocks_tx.send(message).is_err() {
                    return;
                }
                if short {
                    let _ = blocks_tx.send(Ok(Vec::new()));
                }
                if !full {
                    return;
                }
            }
        });
    if spawned.is_err() {
        return decoded;
    }
    if let Err(std::sync::mpsc::SendError(decoded)) = hand_over.send(decoded) {
        return decoded;
    }
    Box::new(Threaded {
        blocks,
        spent,
        current: Vec::new(),
        at: 0,
        state: Flow::Open,
    })
}

/// Reads until `buf` is full or the stream ends; returns how many bytes came.
pub fn read_full(r: &mut impl Read, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

/// Where a [`Threaded`] stream stands.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Flow {
    Open,
    Ended,
    Failed,
}

/// The reading end of [`on_own_thread`].
struct Threaded {
    blocks: std::sync::mpsc::Receiver<io::Result<Vec<u8>>>,
    spent: std::sync::mpsc::Sender<Vec<u8>>,
    current: Vec<u8>,
    at: usize,
    state: Flow,
}

impl Read for Threaded {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        while self.at == self.current.len() {
            match self.state {
                Flow::Ended => return Ok(0),
                Flow::Failed => {
                    return Err(io::Error::other("the decoder stopped at an earlier error"));
                }
                Flow::Open => {}
            }
            match self.blocks.recv() {
                Ok(Ok(block)) if block.is_empty() => self.state = Flow::Ended,
                Ok(Ok(block)) => {
                    let spent = std::mem::replace(&mut self.current, block);
                    // The thread may have finished: then the block is simply dropped.
                    let _ = self.spent.send(spent);
                    self.at = 0;
                }
                Ok(Err(e)) => {
                    self.state = Flow::Failed;
                    return Err(e);
                }
                Err(_) => {
                    self.state = Flow::Failed;
                    return Err(io::Error::other(
                        "the decoding thread ended before the end of the log",
                    ));
                }
            }
        }
        let n = buf.len().min(self.current.len() - self.at);
        buf[..n].copy_from_slice(&self.current[self.at..self.at + n]);
        self.at += n;
        Ok(n)
    }
}

/// Whether a second core is there to decode on.
pub fn second_core() -> bool {
    std::thread::available_parallelism().is_ok_and(|n| n.get() >= 2)
}

/// A file being written, optionally compressed; `finish` must be called to complete it.
pub enum CompressedWriter {
    Plain(BufWriter<File>),
    Gzip(flate2::write::GzEncoder<BufWriter<File>>),
    Zstd(zstd::stream::write::Encoder<'static, BufWriter<File>>),
}

impl CompressedWriter {
    /// Creates `path`, compressed as its extension says.
    pub fn create(path: &Path) -> io::Result<Self> {
        let file = BufWriter::with_capacity(1 << 20, File::create(path)?);
        Ok(match Compression::for_path(path) {
            Compression::None => CompressedWriter::Plain(file),
            Compression::Gzip => CompressedWriter::Gzip(flate2::write::GzEncoder::new(
                file,
                flate2::Compression::default(),
            )),
            Compression::Zstd => {
                CompressedWriter::Zstd(zstd::stream::write::Encoder::new(file, 3)?)
            }
        })
    }

    /// Completes the compressed stream, flushes and syncs the file.
    pub fn finish(self) -> io::Result<()> {
        let buf = match self {
            CompressedWriter::Plain(w) => w,
            CompressedWriter::Gzip(w) => w.finish()?,
            CompressedWriter::Zstd(w) => w.finish()?,
        };
        let file = buf.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()
    }
}

impl Write for CompressedWriter {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        match self {
            CompressedWriter::Plain(w) => w.write(buf),
            CompressedWriter::Gzip(w) => w.write(buf),
            CompressedWriter::Zstd(w) => w.write(buf),
        }
    }
    fn flush(&mut self) -> io::Result<()> {
        match self {
            CompressedWriter::Plain(w) => w.flush(),
            CompressedWriter::Gzip(w) => w.flush(),
            CompressedWriter::Zstd(w) => w.flush(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Gives `data` in reads of varying length, then fails with `fail` if given.
    struct Uneven {
        data: Vec<u8>,
        at: usize,
        step: usize,
        fail: Option<io::ErrorKind>,
    }

    impl Read for Uneven {
        fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
            if self.at == self.data.len() {
                return match self.fail {
                    Some(kind) => Err(io::Error::new(kind, "the source broke")),
                    None => Ok(0),
                };
            }
            self.step = self.step % 7919 + 1;
            let n = buf.len().min(self.step).min(self.data.len() - self.at);
            buf[..n].copy_from_slice(&self.data[self.at..self.at + n]);
            self.at += n;
            Ok(n)
        }
    }

    fn pattern(n: usize) -> Vec<u8> {
        (0..n)
            .map(|i| u8::try_from(i * 31 % 251).unwrap())
            .collect()
    }

    #[test]
    fn a_stream_of_many_blocks_arrives_whole_and_in_order() {
        for n in [0, 1, BLOCK_BYTES - 1, BLOCK_BYTES, 5 * BLOCK_BYTES + 12_345] {
            let data = pattern(n);
            let source = Uneven {
                data: data.clone(),
                at: 0,
                step: 0,
                fail: None,
            };
            let mut threaded = on_own_thread(Box::new(source));
            let mut got = Vec::new();
            // Odd-sized reads on this side too.
            let mut buf = vec![0u8; 4099];
            loop {
                let k = threaded.read(&mut buf).unwrap();
                if k == 0 {
                    break;
                }
                got.extend_from_slice(&buf[..k]);
            }
            assert_eq!(got.len(), n);
            assert!(got == data, "{n} bytes differ");
            assert_eq!(threaded.read(&mut buf).unwrap(), 0, "the end stays the end");
        }
    }

    #[test]
    fn an_error_arrives_after_the_bytes_before_it_with_its_kind_and_cause() {
        let data = pattern(3 * BLOCK_BYTES / 2);
        let source = Uneven {
            data: data.clone(),
            at: 0,
            step: 0,
            fail: Some(io::ErrorKind::InvalidData),
        };
        let mut threaded = on_own_thread(Box::new(Source(source)));
        let mut got = Vec::new();
        let e = threaded.read_to_end(&mut got).unwrap_err();
        // The bytes of the full first block came before it; the partial second block was
        // lost with the error, as a failing decoder loses what it had not returned.
        assert!(
            got.len() >= BLOCK_BYTES && data.starts_with(&got),
            "{}",
            got.len()
        );
        assert_eq!(e.kind(), io::ErrorKind::InvalidData);
        assert!(e.get_ref().is_some_and(|i| i.is::<SourceError>()), "{e}");
        let again = threaded.read(&mut [0u8; 16]).unwrap_err();
        assert!(again.to_string().contains("earlier error"), "{again}");
    }

    #[test]
    fn a_decoder_that_dies_is_an_error_not_a_shorter_stream() {
        struct Dies(usize);
        impl Read for Dies {
            fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
                assert!(self.0 < 3 * BLOCK_BYTES, "decoder bug");
                let n = buf.len().min(4096);
                self.0 += n;
                Ok(n)
            }
        }
        let mut threaded = on_own_thread(Box::new(Dies(0)));
        let mut got = Vec::new();
        let e = threaded.read_to_end(&mut got).unwrap_err();
        assert!(e.to_string().contains("before the end of the log"), "{e}");
        assert!(got.len() <= 3 * BLOCK_BYTES);
    }

    #[test]
    fn dropping_the_reader_stops_the_thread() {
        // An endless source: only the dropped reader can end the thread.
        struct Endless;
        impl Read for Endless {
            fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
                buf.fill(7);
                Ok(buf.len())
            }
        }
        let (done_tx, done) = std::sync::mpsc::channel();
        struct Signal(std::sync::mpsc::Sender<()>, Endless);
        impl Read for Signal {
            fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
                self.1.read(buf)
            }
        }
        impl Drop for Signal {
            fn drop(&mut self) {
                let _ = self.0.send(());
            }
        }
        let mut threaded = on_own_thread(Box::new(Signal(done_tx, Endless)));
        let mut buf = [0u8; 1000];
        threaded.read_exact(&mut buf).unwrap();
        drop(threaded);
        done.recv_timeout(std::time::Duration::from_secs(10))
            .expect("the decoding thread ends once its reader is gone");
    }
}

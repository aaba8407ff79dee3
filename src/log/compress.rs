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

/// Whether a second core is there to decode or parse on.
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

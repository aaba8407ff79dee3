//! A line reader with a hard length cap: it never buffers more than the cap of one line, so
//! a 10 MB line is refused after 64 KiB, not read whole.

use super::error::{LogError, LogErrorKind};
use std::io::{self, Read};

/// The longest line a log may have (service.md: 64 KiB), terminator excluded.
pub const MAX_LINE_BYTES: usize = 64 * 1024;

pub struct LineReader<R> {
    inner: R,
    buf: Vec<u8>,
    start: usize,
    end: usize,
    eof: bool,
    /// 1-based number of the line last returned.
    line: u64,
    /// Decoded bytes consumed before `buf[start]`.
    consumed: u64,
}

impl<R: Read> LineReader<R> {
    pub fn new(inner: R) -> Self {
        Self {
            inner,
            buf: vec![0; 256 * 1024],
            start: 0,
            end: 0,
            eof: false,
            line: 0,
            consumed: 0,
        }
    }

    /// Number of the line last returned (0 before the first).
    pub fn line_number(&self) -> u64 {
        self.line
    }

    /// Decoded bytes consumed so far.
    pub fn bytes_consumed(&self) -> u64 {
        self.consumed
    }

    /// The next line's number and bytes without its LF or CRLF, or `None` at the end.
    /// `map_io` turns a failure of the underlying stream into the log error to report at
    /// this line.
    pub fn next_line(
        &mut self,
        map_io: impl Fn(io::Error, u64) -> LogError,
    ) -> Result<Option<(u64, &[u8])>, LogError> {
        let mut searched = 0;
        loop {
            let window = &self.buf[self.start + searched..self.end];
            if let Some(i) = memchr::memchr(b'\n', window) {
                let len = searched + i;
                if len > MAX_LINE_BYTES + 1 || (len == MAX_LINE_BYTES + 1 && !self.ends_cr(len)) {
                    return Err(self.too_long());
                }
                let from = self.start;
                self.start += len + 1;
                self.consumed += len as u64 + 1;
                self.line += 1;
                let mut line = &self.buf[from..from + len];
                if let [rest @ .., b'\r'] = line {
                    line = rest;
                }
                return Ok(Some((self.line, line)));
            }
            searched = self.end - self.start;
            if searched > MAX_LINE_BYTES + 1 {
                return Err(self.too_long());
            }
            if self.eof {
                if self.start == self.end {
                    return Ok(None);
                }
                let from = self.start;
                let len = self.end - from;
                self.start = self.end;
                self.consumed += len as u64;
                self.line += 1;
                let mut line = &self.buf[from..from + len];
                if let [rest @ .., b'\r'] = line {
                    line = rest;
                }
                return Ok(Some((self.line, line)));
            }
            self.fill().map_err(|e| map_io(e, self.line + 1))?;
        }
    }

    fn ends_cr(&self, len: usize) -> bool {
        self.buf[self.start + len - 1] == b'\r'
    }

    fn too_long(&self) -> LogError {
        LogError::at_line(
            LogErrorKind::LineTooLong,
            self.line + 1,
            format!("line longer than {MAX_LINE_BYTES} bytes"),
        )
    }

    /// Moves the unread tail to the front and reads more.
    fn fill(&mut self) -> io::Result<()> {
        if self.start > 0 {
            self.buf.copy_within(self.start..self.end, 0);
            self.end -= self.start;
            self.start = 0;
        }
        if self.end == self.buf.len() {
            let grown = self.buf.len() * 2;
            self.buf.resize(grown, 0);
        }
        loop {
            match self.inner.read(&mut self.buf[self.end..]) {
                Ok(0) => {
                    self.eof = true;
                    return Ok(());
                }
                Ok(n) => {
                    self.end += n;
                    return Ok(());
                }
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(e) => return Err(e),
            }
        }
    }

    /// Gives back the underlying reader positioned after the unread buffered bytes, which are
    /// returned too (the binary log continues after its header block).
    pub fn into_parts(self) -> (Vec<u8>, R) {
        (self.buf[self.start..self.end].to_vec(), self.inner)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn io_err(e: io::Error, line: u64) -> LogError {
        LogError::at_line(LogErrorKind::Io, line, e.to_string())
    }

    fn lines(input: &[u8]) -> Result<Vec<Vec<u8>>, LogError> {
        let mut r = LineReader::new(input);
        let mut out = Vec::new();
        while let Some((_, l)) = r.next_line(io_err)? {
            out.push(l.to_vec());
        }
        Ok(out)
    }

    #[test]
    fn lf_crlf_and_a_missing_final_newline_all_split_the_same() {
        assert_eq!(
            lines(b"a\nb\r\nc").unwrap(),
            vec![b"a".to_vec(), b"b".to_vec(), b"c".to_vec()]
        );
        assert_eq!(lines(b"a\n").unwrap(), vec![b"a".to_vec()]);
        assert!(lines(b"").unwrap().is_empty());
    }

    #[test]
    fn a_line_at_the_cap_passes_and_one_byte_more_is_refused_with_its_number() {
        let mut ok = vec![b'x'; MAX_LINE_BYTES];
        ok.extend_from_slice(b"\r\nnext\n");
        assert_eq!(lines(&ok).unwrap().len(), 2);
        let mut bad = b"first\n".to_vec();
        bad.extend(vec![b'x'; MAX_LINE_BYTES + 1]);
        bad.push(b'\n');
        let e = lines(&bad).unwrap_err();
        assert_eq!(e.kind, LogErrorKind::LineTooLong);
        assert_eq!(e.line(), Some(2));
    }

    #[test]
    fn a_huge_line_is_refused_without_reading_it_whole() {
        struct Endless(u64);
        impl Read for Endless {
            fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
                buf.fill(b'7');
                self.0 += buf.len() as u64;
                Ok(buf.len())
            }
        }
        let mut r = LineReader::new(Endless(0));
        let e = r.next_line(io_err).unwrap_err();
        assert_eq!(e.kind, LogErrorKind::LineTooLong);
        assert!(r.inner.0 < 1024 * 1024, "read {} bytes", r.inner.0);
    }
}

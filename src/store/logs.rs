//! The content-addressed log store: uploads are written to a temp file, fsynced, renamed to
//! `logs/<sha256>` and the directory fsynced — only then is a flight acknowledged.
//!
//! Before the rename a marker `tmp/<sha256>.pending` is made durable; the upload removes it
//! once its flight is stored (or refused). A marker found at start names the only logs that
//! may have no flight (a crash, a refusal): start-up checks those, never every log or flight.

use sha2::{Digest, Sha256};
use std::fs::{self, File};
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Where raw logs live.
#[derive(Clone, Debug)]
pub struct LogStore {
    dir: PathBuf,
    tmp: PathBuf,
    /// Hashes whose marker was found at open: logs that may have no flight.
    unsettled: Vec<String>,
}

/// The marker's suffix in `tmp`.
const PENDING: &str = ".pending";

/// How old a leftover in `tmp` must be before a process sharing the data directory removes
/// it: far older than any upload in progress (which the body-rate floor keeps moving).
pub const SHARED_LEFTOVER_AGE: std::time::Duration = std::time::Duration::from_secs(3600);

fn older_than(e: &fs::DirEntry, age: std::time::Duration) -> io::Result<bool> {
    let modified = e.metadata()?.modified()?;
    Ok(modified.elapsed().is_ok_and(|a| a >= age))
}

impl LogStore {
    /// Opens (creating) `data/logs` and `data/tmp`; leftovers of a crash in `tmp` are removed.
    /// With `others`, other processes share the directory and may be uploading into `tmp`
    /// right now: only what is older than [`SHARED_LEFTOVER_AGE`] is theirs no more.
    pub fn open(data_dir: &Path, others: bool) -> io::Result<Self> {
        let dir = data_dir.join("logs");
        let tmp = data_dir.join("tmp");
        fs::create_dir_all(&dir)?;
        fs::create_dir_all(&tmp)?;
        let mut unsettled = Vec::new();
        for e in fs::read_dir(&tmp)? {
            let e = e?;
            if !e.file_type()?.is_file() {
                continue;
            }
            if others && !older_than(&e, SHARED_LEFTOVER_AGE)? {
                continue;
            }
            let name = e.file_name().to_string_lossy().to_string();
            match name.strip_suffix(PENDING) {
                Some(sha) if is_sha256_hex(sha) => unsettled.push(sha.to_string()),
                _ => fs::remove_file(e.path())?,
            }
        }
        unsettled.sort();
        Ok(Self {
            dir,
            tmp,
            unsettled,
        })
    }

    /// Logs stored by uploads that had not settled when the store was opened (their flight
    /// may be missing): to be checked against the flights, then [`LogStore::settle`]d.
    pub fn unsettled(&self) -> &[String] {
        &self.unsettled
    }

    /// The upload of `sha256` is over (its flight stored, or refused): its marker goes.
    pub fn settle(&self, sha256: &str) -> io::Result<()> {
        match fs::remove_file(self.marker_of(sha256)) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// Removes the log `sha256` (no flight refers to it) and its marker.
    pub fn discard(&self, sha256: &str) -> io::Result<()> {
        match fs::remove_file(self.path_of(sha256)) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => return Err(e),
            _ => {}
        }
        self.settle(sha256)
    }

    fn marker_of(&self, sha256: &str) -> PathBuf {
        self.tmp.join(format!("{sha256}{PENDING}"))
    }

    pub fn path_of(&self, sha256: &str) -> PathBuf {
        self.dir.join(sha256)
    }

    pub fn logs_dir(&self) -> &Path {
        &self.dir
    }

    /// A new temp file for an upload.
    pub fn temp(&self) -> io::Result<TempLog> {
        let path = self.tmp.join(format!("upload-{}", uuid::Uuid::now_v7()));
        let file = File::create(&path)?;
        Ok(TempLog {
            path,
            file: Some(io::BufWriter::with_capacity(1 << 20, file)),
            hasher: Sha256::new(),
            size: 0,
        })
    }
}

/// An upload being written; removed on drop unless committed.
pub struct TempLog {
    path: PathBuf,
    file: Option<io::BufWriter<File>>,
    hasher: Sha256,
    size: u64,
}

impl TempLog {
    pub fn size(&self) -> u64 {
        self.size
    }

    /// Flushes, fsyncs, renames into the store under its hash and fsyncs the directory.
    /// Returns `(sha256, size)`.
    pub fn commit(mut self, store: &LogStore) -> io::Result<(String, u64)> {
        let file = self
            .file
            .take()
            .ok_or_else(|| io::Error::other("already committed"))?;
        let file = file.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        crate::crash::point("after-temp-fsync");
        let sha = hex::encode(std::mem::take(&mut self.hasher).finalize());
        let dest = store.path_of(&sha);
        // The marker is durable before the rename is: a crash after it leaves a log the
        // next start checks.
        File::create(store.marker_of(&sha))?.sync_all()?;
        File::open(&store.tmp)?.sync_all()?;
        fs::rename(&self.path, &dest)?;
        crate::crash::point("after-rename");
        File::open(&store.dir)?.sync_all()?;
        Ok((sha, self.size))
    }
}

fn is_sha256_hex(s: &str) -> bool {
    s.len() == 64 && s.bytes().all(|b| b.is_ascii_hexdigit())
}

impl Write for TempLog {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let f = self
            .file
            .as_mut()
            .ok_or_else(|| io::Error::other("committed"))?;
        let n = f.write(buf)?;
        self.hasher.update(&buf[..n]);
        self.size += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> io::Result<()> {
        match self.file.as_mut() {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for TempLog {
    fn drop(&mut self) {
        if self.file.is_some() {
            let _ = fs::remove_file(&self.path);
        }
    }
}

//! The log store's local backend: a directory (`--logs file://DIR`, default `<data>/logs`).
//! An upload is written to a temp file in `<data>/tmp`, fsynced, renamed to `DIR/<sha256>`
//! and the directory fsynced — only then is its flight acknowledged.

use super::Markers;
use std::fs::{self, File};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};

/// A directory of logs named by their hash.
#[derive(Clone, Debug)]
pub(super) struct Dir {
    dir: PathBuf,
}

impl Dir {
    pub(super) fn open(dir: PathBuf) -> io::Result<Self> {
        fs::create_dir_all(&dir)?;
        Ok(Self { dir })
    }

    fn path_of(&self, sha256: &str) -> PathBuf {
        self.dir.join(sha256)
    }

    /// A new temp file for an upload, in the process's `tmp`.
    pub(super) fn temp(tmp: &Path) -> io::Result<TempFile> {
        let path = tmp.join(format!("upload-{}", uuid::Uuid::now_v7()));
        let file = File::create(&path)?;
        Ok(TempFile {
            path,
            file: Some(io::BufWriter::with_capacity(1 << 20, file)),
        })
    }

    /// Flushes and fsyncs `temp`, makes the marker of `sha256` durable, renames the file into
    /// the store under its hash and fsyncs the directory.
    pub(super) fn commit(
        &self,
        mut temp: TempFile,
        sha256: &str,
        markers: &Markers,
    ) -> io::Result<()> {
        let file = temp
            .file
            .take()
            .ok_or_else(|| io::Error::other("already committed"))?;
        let file = file.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        drop(file);
        crate::crash::point("after-temp-fsync");
        // The marker is durable before the rename is: a crash after it leaves a log the
        // next start checks.
        markers.make_durable(sha256)?;
        fs::rename(&temp.path, self.path_of(sha256))?;
        crate::crash::point("after-rename");
        File::open(&self.dir)?.sync_all()?;
        Ok(())
    }

    pub(super) fn remove(&self, sha256: &str) -> io::Result<()> {
        match fs::remove_file(self.path_of(sha256)) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    pub(super) fn contains(&self, sha256: &str) -> io::Result<bool> {
        self.path_of(sha256).try_exists()
    }

    pub(super) fn reader(&self, sha256: &str) -> io::Result<Box<dyn Read + Send>> {
        let file = File::open(self.path_of(sha256))?;
        Ok(Box::new(io::BufReader::with_capacity(1 << 20, file)))
    }
}

/// An upload being written to its temp file; removed on drop unless committed.
pub(super) struct TempFile {
    path: PathBuf,
    file: Option<io::BufWriter<File>>,
}

impl TempFile {
    pub(super) fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        self.file
            .as_mut()
            .ok_or_else(|| io::Error::other("committed"))?
            .write_all(buf)
    }

    pub(super) fn flush(&mut self) -> io::Result<()> {
        match self.file.as_mut() {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }
}

impl Drop for TempFile {
    fn drop(&mut self) {
        if self.file.is_some() {
            let _ = fs::remove_file(&self.path);
        }
    }
}

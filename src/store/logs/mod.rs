//! The content-addressed log store: every raw log under its SHA-256, durable before its
//! flight is acknowledged, in one of two backends — a local directory ([`local`], the default
//! `<data>/logs`) or an S3-compatible bucket ([`object`], `--logs s3://bucket/prefix`).
//!
//! Before a log takes its content address, a marker `tmp/<sha256>.pending` in this process's
//! data directory is made durable; the upload removes it once its flight is stored (or
//! refused). A marker found at start names the only logs that may have no flight (a crash, a
//! refusal): start-up checks those, never every log or flight.

mod local;
mod object;

use sha2::{Digest, Sha256};
use std::fs::{self, File};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// How old a leftover must be before a process that shares the store removes it: far older
/// than any upload in progress (which the body-rate floor keeps moving).
pub const SHARED_LEFTOVER_AGE: Duration = Duration::from_secs(3600);

/// Where logs live, as `--logs` names it: `file://DIR` (or a plain path) or
/// `s3://bucket[/prefix]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum LogsLocation {
    Dir(PathBuf),
    S3 { bucket: String, prefix: String },
}

impl std::str::FromStr for LogsLocation {
    type Err = String;

    /// Parses `--logs`; the error says what is wrong.
    fn from_str(s: &str) -> Result<Self, String> {
        if let Some(rest) = s.strip_prefix("s3://") {
            let (bucket, prefix) = rest.split_once('/').unwrap_or((rest, ""));
            let valid = |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || "-.".contains(c);
            if bucket.len() < 3 || bucket.len() > 63 || !bucket.chars().all(valid) {
                return Err("an S3 bucket name is 3–63 characters of a–z, 0–9, `.` and `-`".into());
            }
            let prefix = prefix.trim_matches('/');
            if prefix
                .split('/')
                .any(|p| p.is_empty() && !prefix.is_empty() || p == "." || p == "..")
            {
                return Err("the prefix after the bucket has an empty, `.` or `..` part".into());
            }
            return Ok(Self::S3 {
                bucket: bucket.into(),
                prefix: prefix.into(),
            });
        }
        let path = s.strip_prefix("file://").unwrap_or(s);
        if path.is_empty() {
            return Err("an empty path".into());
        }
        if s.contains("://") && !s.starts_with("file://") {
            return Err("the scheme is not file:// or s3://".into());
        }
        Ok(Self::Dir(PathBuf::from(path)))
    }
}

impl LogsLocation {
    /// The largest log this store can take, if it has a limit: a bucket copies each upload to
    /// its content address in one request, which S3 allows up to 5 GiB.
    pub fn largest_log_bytes(&self) -> Option<u64> {
        match self {
            Self::Dir(_) => None,
            Self::S3 { .. } => Some(5 << 30),
        }
    }

    /// How it is shown (no secret is part of it).
    pub fn describe(&self) -> String {
        match self {
            Self::Dir(p) => format!("file://{}", p.display()),
            Self::S3 { bucket, prefix } if prefix.is_empty() => format!("s3://{bucket}"),
            Self::S3 { bucket, prefix } => format!("s3://{bucket}/{prefix}"),
        }
    }
}

/// Overrides of the S3 settings the `AWS_*` variables give.
#[derive(Clone, Debug, Default)]
pub struct S3Settings {
    pub endpoint: Option<String>,
    pub region: Option<String>,
}

/// The upload markers, in `<data>/tmp`: one durable file per log not yet settled.
#[derive(Clone, Debug)]
pub(crate) struct Markers {
    tmp: PathBuf,
}

/// The marker's suffix in `tmp`.
const PENDING: &str = ".pending";

impl Markers {
    fn marker_of(&self, sha256: &str) -> PathBuf {
        self.tmp.join(format!("{sha256}{PENDING}"))
    }

    /// The marker of `sha256` and the directory entry naming it, durable.
    fn make_durable(&self, sha256: &str) -> io::Result<()> {
        File::create(self.marker_of(sha256))?.sync_all()?;
        File::open(&self.tmp)?.sync_all()
    }

    fn remove(&self, sha256: &str) -> io::Result<()> {
        match fs::remove_file(self.marker_of(sha256)) {
            Err(e) if e.kind() != io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// The hashes whose marker is there, removing every other leftover (a temp file of a
    /// crash). With `others`, other processes share the directory and may be uploading into
    /// it right now: only what is older than [`SHARED_LEFTOVER_AGE`] is theirs no more.
    fn scan(&self, others: bool) -> io::Result<Vec<String>> {
        let mut unsettled = Vec::new();
        for e in fs::read_dir(&self.tmp)? {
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
        Ok(unsettled)
    }
}

fn older_than(e: &fs::DirEntry, age: Duration) -> io::Result<bool> {
    let modified = e.metadata()?.modified()?;
    Ok(modified.elapsed().is_ok_and(|a| a >= age))
}

fn is_sha256_hex(s: &str) -> bool {
    s.len() == 64 && s.bytes().all(|b| b.is_ascii_hexdigit())
}

#[derive(Clone, Debug)]
enum Backend {
    Dir(local::Dir),
    Bucket(object::Bucket),
}

/// Where raw logs live, and this process's upload markers.
#[derive(Clone, Debug)]
pub struct LogStore {
    backend: Backend,
    markers: Markers,
    location: LogsLocation,
    /// Hashes whose marker was found at open: logs that may have no flight.
    unsettled: Vec<String>,
}

impl LogStore {
    /// Opens (creating) the store at `location` and `<data>/tmp`; leftovers of a crash in
    /// `tmp` are removed (with `others`, only old ones, see [`Markers::scan`]). A bucket's
    /// complete temporaries older than an hour are removed — a listing that also makes a
    /// wrong endpoint or credentials fail here, at start, rather than at the first upload.
    pub async fn open(
        data_dir: &Path,
        location: &LogsLocation,
        s3: &S3Settings,
        others: bool,
    ) -> io::Result<Self> {
        let tmp = data_dir.join("tmp");
        fs::create_dir_all(&tmp)?;
        let backend = match location {
            LogsLocation::Dir(dir) => Backend::Dir(local::Dir::open(dir.clone())?),
            LogsLocation::S3 { bucket, prefix } => {
                let b = object::Bucket::open(
                    bucket,
                    prefix,
                    s3.endpoint.as_deref(),
                    s3.region.as_deref(),
                )?;
                Backend::Bucket(b)
            }
        };
        let markers = Markers { tmp };
        let unsettled = markers.scan(others)?;
        let store = Self {
            backend,
            markers,
            location: location.clone(),
            unsettled,
        };
        store.sweep().await?;
        Ok(store)
    }

    pub fn location(&self) -> &LogsLocation {
        &self.location
    }

    /// Logs stored by uploads that had not settled when the store was opened (their flight
    /// may be missing): to be checked against the flights, then [`LogStore::settle`]d.
    pub fn unsettled(&self) -> &[String] {
        &self.unsettled
    }

    /// The upload of `sha256` is over (its flight stored, or refused): its marker goes.
    pub fn settle(&self, sha256: &str) -> io::Result<()> {
        self.markers.remove(sha256)
    }

    /// Removes the log `sha256` (no flight refers to it) and its marker.
    pub async fn discard(&self, sha256: &str) -> io::Result<()> {
        match &self.backend {
            Backend::Dir(d) => d.remove(sha256)?,
            Backend::Bucket(b) => b.remove(sha256).await?,
        }
        self.settle(sha256)
    }

    /// A new temporary for an upload: a file, or a multipart upload.
    pub async fn temp(&self) -> io::Result<TempLog> {
        let sink = match &self.backend {
            Backend::Dir(_) => Sink::File(local::Dir::temp(&self.markers.tmp)?),
            Backend::Bucket(b) => Sink::Upload(b.temp().await?),
        };
        Ok(TempLog {
            sink,
            hasher: Sha256::new(),
            size: 0,
            failure: None,
        })
    }

    /// Makes `temp` durable under its hash (see the backends); `(sha256, size)`.
    pub async fn commit(&self, temp: TempLog) -> io::Result<(String, u64)> {
        let TempLog {
            sink, hasher, size, ..
        } = temp;
        let sha = hex::encode(hasher.finalize());
        match (sink, &self.backend) {
            (Sink::File(f), Backend::Dir(d)) => {
                let (d, m, s) = (d.clone(), self.markers.clone(), sha.clone());
                tokio::task::spawn_blocking(move || d.commit(f, &s, &m))
                    .await
                    .map_err(io::Error::other)??;
            }
            (Sink::Upload(u), Backend::Bucket(b)) => b.commit(u, &sha, &self.markers).await?,
            _ => return Err(io::Error::other("a temporary of another log store")),
        }
        Ok((sha, size))
    }

    /// Throws away an uncommitted upload, and waits until it is gone (a multipart upload
    /// aborted; a temp file removed).
    pub async fn abandon(&self, temp: TempLog) {
        match temp.sink {
            Sink::File(f) => drop(f),
            Sink::Upload(u) => u.abort().await,
        }
    }

    /// [`LogStore::abandon`] from a blocking thread (the upload's parser).
    pub fn abandon_blocking(&self, temp: TempLog) {
        match temp.sink {
            Sink::File(f) => drop(f),
            Sink::Upload(u) => tokio::runtime::Handle::current().block_on(u.abort()),
        }
    }

    /// Whether the log `sha256` is stored.
    pub async fn contains(&self, sha256: &str) -> io::Result<bool> {
        match &self.backend {
            Backend::Dir(d) => d.contains(sha256),
            Backend::Bucket(b) => b.contains(sha256).await,
        }
    }

    /// The stored log `sha256`, to be read on a blocking thread.
    pub async fn reader(&self, sha256: &str) -> io::Result<Box<dyn Read + Send>> {
        match &self.backend {
            Backend::Dir(d) => d.reader(sha256),
            Backend::Bucket(b) => b.reader(sha256).await,
        }
    }

    /// Removes what killed processes left in a bucket (complete temporaries older than an
    /// hour); how many. A directory's leftovers are in `tmp`, which open scans.
    pub async fn sweep(&self) -> io::Result<usize> {
        match &self.backend {
            Backend::Dir(_) => Ok(0),
            Backend::Bucket(b) => {
                let n = b.sweep_temporaries(SHARED_LEFTOVER_AGE).await?;
                if n > 0 {
                    tracing::warn!(
                        temporaries = n,
                        "removed uploads killed processes left in the bucket"
                    );
                }
                Ok(n)
            }
        }
    }
}

/// The SHA-256 and length of everything `r` reads (a blocking read).
pub fn hash_of(mut r: impl Read) -> io::Result<(String, u64)> {
    let mut hash = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let got = r.read(&mut buf)?;
        if got == 0 {
            return Ok((hex::encode(hash.finalize()), n));
        }
        hash.update(&buf[..got]);
        n += got as u64;
    }
}

enum Sink {
    File(local::TempFile),
    Upload(object::TempUpload),
}

/// An upload being written and hashed; what it wrote goes when it is dropped uncommitted.
pub struct TempLog {
    sink: Sink,
    hasher: Sha256,
    size: u64,
    /// Why writing to the store failed, if it did: the store's fault, not the log's.
    failure: Option<String>,
}

impl TempLog {
    /// Why the store refused a write (a full disk, an unreachable bucket), if it did.
    pub fn store_failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }
}

impl Write for TempLog {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let written = match &mut self.sink {
            Sink::File(f) => f.write_all(buf),
            Sink::Upload(u) => u.write_all(buf),
        };
        if let Err(e) = written {
            self.failure = Some(e.to_string());
            return Err(e);
        }
        self.hasher.update(buf);
        self.size += buf.len() as u64;
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        match &mut self.sink {
            Sink::File(f) => f.flush(),
            Sink::Upload(_) => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn locations_parse_and_show_back() {
        for (arg, shown) in [
            ("s3://recal-logs/fleet/a", "s3://recal-logs/fleet/a"),
            ("s3://recal-logs/", "s3://recal-logs"),
            ("s3://recal-logs", "s3://recal-logs"),
            ("file:///var/lib/recal/logs", "file:///var/lib/recal/logs"),
            ("./data/logs", "file://./data/logs"),
        ] {
            assert_eq!(
                arg.parse::<LogsLocation>().unwrap().describe(),
                shown,
                "{arg}"
            );
        }
        for bad in [
            "s3://",
            "s3://A_b",
            "s3://ab",
            "s3://bucket/a//b",
            "s3://bucket/../x",
            "gs://b/x",
            "file://",
        ] {
            assert!(bad.parse::<LogsLocation>().is_err(), "{bad} accepted");
        }
    }
}

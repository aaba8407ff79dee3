//! The log store's object-store backend (`--logs s3://bucket/prefix`, through the
//! `object_store` crate). An upload streams to a multipart upload at a temporary key
//! `prefix/tmp/upload-<uuid>` (parts of 5 MiB, one in flight: at most ~10 MiB of memory per
//! upload), because its content address is known only at its end; once complete it is
//! copied to `prefix/<sha256>` and the temporary deleted — all before the 202. A refused or
//! interrupted upload aborts its multipart upload. What a killed process leaves is either an
//! incomplete multipart upload (the bucket's lifecycle rule aborts those, README) or a
//! complete temporary, which the sweep removes once it is older than an hour — never sooner,
//! so replicas sharing the bucket never delete each other's uploads in progress.

use super::Markers;
use futures_util::TryStreamExt;
use object_store::aws::AmazonS3Builder;
use object_store::path::Path;
use object_store::{ObjectStore, ObjectStoreExt, RetryConfig, WriteMultipart};
use std::io::{self, Read};
use std::sync::Arc;
use std::time::{Duration, SystemTime};

/// S3's smallest part (but the last): the part size, and so the memory an upload buffers.
const PART_BYTES: usize = 5 * 1024 * 1024;
/// Parts sent at once per upload, beside the one being filled.
const PARTS_IN_FLIGHT: usize = 1;
/// A failed request is retried a few times, within a bound far below an upload's patience:
/// a bucket that is down answers the upload 503 in seconds, not after the crate's default
/// three minutes.
fn retries() -> RetryConfig {
    RetryConfig {
        max_retries: 4,
        retry_timeout: Duration::from_secs(20),
        ..RetryConfig::default()
    }
}

/// The temporaries' sub-prefix; no content address (64 hex digits) can be it.
const TEMP_DIR: &str = "tmp";

/// A bucket (and prefix) of logs named by their hash.
#[derive(Clone, Debug)]
pub(super) struct Bucket {
    store: Arc<dyn ObjectStore>,
    prefix: Path,
}

fn failed(doing: &str, e: object_store::Error) -> io::Error {
    match e {
        object_store::Error::NotFound { .. } => io::Error::new(io::ErrorKind::NotFound, e),
        e => io::Error::other(format!("{doing}: {e}")),
    }
}

impl Bucket {
    /// The bucket `bucket` under `prefix`; endpoint, region and credentials from the `AWS_*`
    /// variables (`AWS_ENDPOINT_URL`, `AWS_ALLOW_HTTP`, `AWS_REGION`, `AWS_ACCESS_KEY_ID`, …),
    /// the given endpoint and region overriding them. Path-style requests, as S3-compatible
    /// servers want (virtual-hosted style when `AWS_VIRTUAL_HOSTED_STYLE_REQUEST=true`).
    pub(super) fn open(
        bucket: &str,
        prefix: &str,
        endpoint: Option<&str>,
        region: Option<&str>,
    ) -> io::Result<Self> {
        let mut b = AmazonS3Builder::from_env()
            .with_bucket_name(bucket)
            .with_retry(retries());
        if let Some(e) = endpoint {
            b = b.with_endpoint(e);
        }
        if let Some(r) = region {
            b = b.with_region(r);
        }
        let store = b
            .build()
            .map_err(|e| io::Error::other(format!("the S3 configuration: {e}")))?;
        Ok(Self {
            store: Arc::new(store),
            prefix: Path::from(prefix),
        })
    }

    fn log_key(&self, sha256: &str) -> Path {
        self.prefix.clone().join(sha256)
    }

    fn temp_prefix(&self) -> Path {
        self.prefix.clone().join(TEMP_DIR)
    }

    /// Starts an upload's multipart upload at a fresh temporary key.
    pub(super) async fn temp(&self) -> io::Result<TempUpload> {
        let key = self
            .temp_prefix()
            .join(format!("upload-{}", uuid::Uuid::now_v7()));
        let upload = self
            .store
            .put_multipart(&key)
            .await
            .map_err(|e| failed("starting the upload", e))?;
        Ok(TempUpload {
            key,
            upload: Some(WriteMultipart::new_with_chunk_size(upload, PART_BYTES)),
            handle: tokio::runtime::Handle::current(),
        })
    }

    /// Completes `temp`, makes the marker of `sha256` durable, copies the object to its
    /// content address and deletes the temporary (a failed delete leaves it to the sweep).
    pub(super) async fn commit(
        &self,
        mut temp: TempUpload,
        sha256: &str,
        markers: &Markers,
    ) -> io::Result<()> {
        let upload = temp
            .upload
            .take()
            .ok_or_else(|| io::Error::other("already committed"))?;
        upload
            .finish()
            .await
            .map_err(|e| failed("completing the upload", e))?;
        crate::crash::point("after-temp-fsync");
        let m = markers.clone();
        let sha = sha256.to_string();
        tokio::task::spawn_blocking(move || m.make_durable(&sha))
            .await
            .map_err(io::Error::other)??;
        self.store
            .copy(&temp.key, &self.log_key(sha256))
            .await
            .map_err(|e| failed("copying the upload to its content address", e))?;
        if let Err(e) = self.store.delete(&temp.key).await {
            tracing::warn!(key = %temp.key, error = %e, "a complete temporary stays until the sweep");
        }
        crate::crash::point("after-rename");
        Ok(())
    }

    pub(super) async fn remove(&self, sha256: &str) -> io::Result<()> {
        match self.store.delete(&self.log_key(sha256)).await {
            Err(object_store::Error::NotFound { .. }) | Ok(()) => Ok(()),
            Err(e) => Err(failed("deleting a log", e)),
        }
    }

    pub(super) async fn contains(&self, sha256: &str) -> io::Result<bool> {
        match self.store.head(&self.log_key(sha256)).await {
            Ok(_) => Ok(true),
            Err(object_store::Error::NotFound { .. }) => Ok(false),
            Err(e) => Err(failed("looking for a log", e)),
        }
    }

    /// The log `sha256`, streamed: a reader for a blocking thread.
    pub(super) async fn reader(&self, sha256: &str) -> io::Result<Box<dyn Read + Send>> {
        let got = self
            .store
            .get(&self.log_key(sha256))
            .await
            .map_err(|e| failed("reading a log", e))?;
        let stream = got.into_stream().map_err(io::Error::other);
        let reader = tokio_util::io::SyncIoBridge::new(tokio_util::io::StreamReader::new(stream));
        Ok(Box::new(io::BufReader::with_capacity(1 << 20, reader)))
    }

    /// Deletes the complete temporaries older than `age` (a process died between completing
    /// and deleting one); how many.
    pub(super) async fn sweep_temporaries(&self, age: Duration) -> io::Result<usize> {
        let cutoff = SystemTime::now()
            .duration_since(SystemTime::UNIX_EPOCH)
            .map_err(io::Error::other)?
            .saturating_sub(age)
            .as_secs();
        let cutoff = i64::try_from(cutoff).map_err(io::Error::other)?;
        let old: Vec<Path> = self
            .store
            .list(Some(&self.temp_prefix()))
            .try_filter(|m| std::future::ready(m.last_modified.timestamp() < cutoff))
            .map_ok(|m| m.location)
            .try_collect()
            .await
            .map_err(|e| failed("listing the temporaries", e))?;
        for key in &old {
            match self.store.delete(key).await {
                Ok(()) | Err(object_store::Error::NotFound { .. }) => {}
                Err(e) => return Err(failed("deleting an old temporary", e)),
            }
        }
        Ok(old.len())
    }
}

/// An upload streaming to its multipart upload; aborted on drop unless committed. Written
/// from a blocking thread (the upload's parser), which waits for a part in flight to finish
/// before it buffers more than one more.
pub(super) struct TempUpload {
    key: Path,
    upload: Option<WriteMultipart>,
    handle: tokio::runtime::Handle,
}

impl TempUpload {
    pub(super) fn write_all(&mut self, buf: &[u8]) -> io::Result<()> {
        let upload = self
            .upload
            .as_mut()
            .ok_or_else(|| io::Error::other("committed"))?;
        let _in_runtime = self.handle.enter();
        self.handle
            .block_on(upload.wait_for_capacity(PARTS_IN_FLIGHT))
            .map_err(|e| failed("sending a part of the upload", e))?;
        upload.write(buf);
        Ok(())
    }
}

impl TempUpload {
    /// Aborts the multipart upload now (its parts deleted), from async code.
    pub(super) async fn abort(mut self) {
        if let Some(upload) = self.upload.take() {
            if let Err(e) = upload.abort().await {
                tracing::warn!(key = %self.key, error = %e, "cannot abort a refused upload; the bucket's lifecycle rule will");
            }
        }
    }
}

/// Dropped uncommitted without [`TempUpload::abort`] (a panic, a cancelled request): the
/// abort runs as a task of its own.
impl Drop for TempUpload {
    fn drop(&mut self) {
        if let Some(upload) = self.upload.take() {
            let key = self.key.clone();
            self.handle.spawn(async move {
                if let Err(e) = upload.abort().await {
                    tracing::warn!(%key, error = %e, "cannot abort a refused upload; the bucket's lifecycle rule will");
                }
            });
        }
    }
}

//! `recal backup --to DIR`: a consistent copy of an embedded deployment (SQLite file, logs,
//! signing keys) taken while the service runs. The database is one snapshot (`VACUUM INTO`,
//! a read transaction: uploads and workers go on); then every log a flight of that snapshot
//! refers to is copied and checked against its content address (logs are immutable once
//! stored, and each is durable before its flight exists); then the signing keys. The copy is
//! built in `DIR.partial` and renamed to `DIR` only when whole, so an interrupted backup never
//! looks like one (running it again starts afresh). Logs are read through the deployment's
//! log store (`--logs`: its directory or its bucket) and always land in `DIR/logs`. Restore:
//! stop the service, and serve with `--data DIR` (and no `--logs`).

use crate::service::config::StoreLocation;
use crate::store::FlightStore;
use crate::store::sqlite::SqliteStore;
use anyhow::{Context, Result, bail};
use futures_util::TryStreamExt;
use sha2::{Digest, Sha256};
use std::fs::{self, File};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct BackupArgs {
    /// The deployment to copy.
    #[command(flatten)]
    at: StoreLocation,
    /// Where the backup goes: a directory that must not exist yet (a data directory to serve).
    #[arg(long)]
    to: PathBuf,
}

pub fn run(a: BackupArgs) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(backup(a))
}

async fn backup(a: BackupArgs) -> Result<ExitCode> {
    if !a.at.database_url().starts_with("sqlite:") {
        bail!(
            "--database: `recal backup` copies an embedded (SQLite) deployment; back up a PostgreSQL database with its own tools (pg_dump, or pg_basebackup with WAL archiving) and the log bucket with the object store's versioning or replication"
        );
    }
    if a.to.exists() {
        bail!("{} exists: a backup never overwrites", a.to.display());
    }
    let partial = PathBuf::from(format!("{}.partial", a.to.display()));
    if partial.exists() {
        // An interrupted run's: never a backup (it was not renamed).
        fs::remove_dir_all(&partial)
            .with_context(|| format!("removing the unfinished {}", partial.display()))?;
    }
    fs::create_dir_all(partial.join("logs"))
        .with_context(|| format!("cannot create {}", partial.display()))?;
    let source = SqliteStore::open(&a.at.database_url())
        .await
        .context("opening the database")?;
    let db = partial.join("recal.db");
    source
        .snapshot_into(&db)
        .await
        .context("taking the database snapshot")?;
    let copy = SqliteStore::open(&format!("sqlite://{}", db.display()))
        .await
        .context("opening the snapshot")?;
    let check = copy.integrity_check().await?;
    if check != "ok" {
        bail!("the snapshot fails SQLite's integrity check: {check}");
    }
    // Beside a running service: its uploads in progress are left alone.
    let store = a.at.open_logs(true).await?;
    let (mut logs, mut bytes) = (0u64, 0u64);
    let mut referenced = copy.referenced_logs();
    while let Some(sha) = referenced.try_next().await? {
        let from = store
            .reader(&sha)
            .await
            .with_context(|| format!("log {sha}, which a flight refers to, cannot be read"))?;
        let to = partial.join("logs").join(&sha);
        bytes += tokio::task::spawn_blocking(move || copy_checked(from, &to, &sha)).await??;
        logs += 1;
    }
    drop(referenced);
    let flights: i64 = copy.status_counts().await?.iter().map(|(_, n)| n).sum();
    copy.pool().close().await;
    let keys = copy_dir(&a.at.data.join("signing"), &partial.join("signing"))?;
    sync_dir(&partial.join("logs"))?;
    sync_dir(&partial)?;
    fs::rename(&partial, &a.to)
        .with_context(|| format!("renaming {} to {}", partial.display(), a.to.display()))?;
    if let Some(parent) = a.to.parent().filter(|p| !p.as_os_str().is_empty()) {
        sync_dir(parent)?;
    }
    println!(
        "backup of {} in {}: database snapshot ({flights} flights, integrity ok), {logs} logs ({:.1} MB, each checked against its hash), {keys} signing key files",
        a.at.data.display(),
        a.to.display(),
        bytes as f64 / 1e6
    );
    Ok(ExitCode::SUCCESS)
}

/// Copies log `src` to `to`, durable, and checks that its content is the hash it is named by;
/// its size. Runs on a blocking thread.
fn copy_checked(mut src: Box<dyn Read + Send>, to: &Path, sha: &str) -> Result<u64> {
    let mut dst = File::create(to).with_context(|| format!("cannot write {}", to.display()))?;
    let mut hash = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    let mut n = 0u64;
    loop {
        let got = src.read(&mut buf)?;
        if got == 0 {
            break;
        }
        hash.update(&buf[..got]);
        dst.write_all(&buf[..got])?;
        n += got as u64;
    }
    dst.sync_all()?;
    if hex::encode(hash.finalize()) != sha {
        bail!("log {sha} does not hash to its name: the deployment's copy is damaged");
    }
    Ok(n)
}

/// Copies the files of `from` (if it exists) into `to`, permissions kept (the private keys'
/// 0600), durable; how many.
fn copy_dir(from: &Path, to: &Path) -> Result<usize> {
    if !from.exists() {
        return Ok(0);
    }
    fs::create_dir_all(to)?;
    let mut n = 0;
    for e in fs::read_dir(from)? {
        let e = e?;
        if e.file_type()?.is_file() {
            let dst = to.join(e.file_name());
            fs::copy(e.path(), &dst)?;
            File::open(&dst)?.sync_all()?;
            n += 1;
        }
    }
    sync_dir(to)?;
    Ok(n)
}

fn sync_dir(dir: &Path) -> Result<()> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("cannot sync {}", dir.display()))
}

//! `recal migrate-store --logs-to s3://BUCKET/PREFIX`: moves a stopped embedded deployment's
//! logs to another log store, losing nothing. Every log a flight refers to is streamed to the
//! destination (named there by its content), then read back from it and checked against its
//! hash; a log already at the destination is only checked — and copied again if it does not
//! hash to its name — so an interrupted run is finished by running it again. The source is
//! left as it was; a summary is printed. Moving the records to PostgreSQL (`--to`) arrives with
//! that backend (docs/scale-out.md §4, §6), and is refused by name until then.

use crate::service::config::StoreLocation;
use crate::store::Store;
use crate::store::logs::{LogStore, LogsLocation, hash_of};
use anyhow::{Context, Result, bail};
use futures_util::TryStreamExt;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct MigrateStoreArgs {
    /// The deployment to move (`--data`, `--database`, and `--logs`: where its logs are now).
    #[command(flatten)]
    from: StoreLocation,
    /// Where the logs go: `s3://BUCKET[/PREFIX]` (the `AWS_*` variables, `--s3-endpoint`,
    /// `--s3-region`) or `file://DIR`.
    #[arg(long)]
    logs_to: LogsLocation,
    /// The database the records go to (PostgreSQL): refused, not a backend of this build yet.
    #[arg(long)]
    to: Option<String>,
}

pub fn run(a: MigrateStoreArgs) -> Result<ExitCode> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    rt.block_on(migrate(a))
}

/// What a run did.
#[derive(Default)]
struct Tally {
    logs: u64,
    copied: u64,
    already: u64,
    repaired: u64,
    bytes: u64,
}

async fn migrate(a: MigrateStoreArgs) -> Result<ExitCode> {
    if a.to.is_some() {
        bail!(
            "--to: the records stay in SQLite — PostgreSQL is not a backend of this build yet (docs/scale-out.md §4); this command moves the logs (--logs-to)"
        );
    }
    let from = a.from.logs_location();
    if from == a.logs_to {
        bail!(
            "--logs-to {} is where the logs are already",
            from.describe()
        );
    }
    let db = crate::store::open(&a.from.database_url())
        .await
        .context("opening the database")?;
    // Opened as beside other processes: nothing in progress is touched, should a service
    // still be running.
    let source = a.from.open_logs(true).await?;
    let dest = a.from.open_logs_at(&a.logs_to, true).await?;
    let mut t = Tally::default();
    let mut referenced = db.referenced_logs();
    while let Some(sha) = referenced.try_next().await? {
        t.logs += 1;
        if dest.contains(&sha).await? {
            if hashes_to_its_name(&dest, &sha).await? {
                t.already += 1;
                continue;
            }
            tracing::warn!(log = %sha, "at the destination but damaged (an interrupted copy?): copied again");
            t.repaired += 1;
        }
        t.bytes += copy_log(&*db, (&source, &dest), &sha).await?;
        if !hashes_to_its_name(&dest, &sha).await? {
            bail!(
                "log {sha} does not read back whole from {}",
                a.logs_to.describe()
            );
        }
        t.copied += 1;
    }
    drop(referenced);
    let flights: i64 = db.status_counts().await?.iter().map(|(_, n)| n).sum();
    println!(
        "{} logs of {flights} flights at {}: {} copied ({:.1} MB; {} of them replacing a damaged copy), {} already there — every one read back from it and checked against its hash; the source {} is unchanged. Serve with --logs {}",
        t.logs,
        a.logs_to.describe(),
        t.copied,
        t.bytes as f64 / 1e6,
        t.repaired,
        t.already,
        from.describe(),
        a.logs_to.describe()
    );
    Ok(ExitCode::SUCCESS)
}

/// Streams log `sha` from `source` into `dest`; its size. A source that does not hash to the
/// name its flight gives it is damaged: refused, and what it wrote removed unless a flight
/// names it (it may be another flight's log, whole).
async fn copy_log(
    db: &dyn Store,
    (source, dest): (&LogStore, &LogStore),
    sha: &str,
) -> Result<u64> {
    let mut from = source
        .reader(sha)
        .await
        .with_context(|| format!("log {sha}, which a flight refers to, cannot be read"))?;
    let mut temp = dest.temp().await?;
    let temp =
        tokio::task::spawn_blocking(move || std::io::copy(&mut from, &mut temp).map(|_| temp))
            .await??;
    let (got, size) = dest.commit(temp).await?;
    dest.settle(&got)?;
    if got != sha {
        if db
            .referenced_logs_among(std::slice::from_ref(&got))
            .await?
            .is_empty()
        {
            dest.discard(&got).await?;
        }
        bail!("log {sha} in the source hashes to {got}: the source's copy is damaged");
    }
    Ok(size)
}

async fn hashes_to_its_name(store: &LogStore, sha: &str) -> Result<bool> {
    let r = store.reader(sha).await?;
    let (got, _) = tokio::task::spawn_blocking(move || hash_of(r)).await??;
    Ok(got == sha)
}

//! `recal migrate-store [--to postgres://…] [--logs-to s3://BUCKET/PREFIX]`: moves a stopped
//! embedded deployment onto the scale path, losing nothing. `--to`: every record copied into
//! an empty PostgreSQL database in one transaction, each table's rows counted on both sides
//! (`store::postgres::import`). `--logs-to`: every log a flight refers to is streamed to the
//! destination (named there by its content), then read back from it and checked against its
//! hash; a log already at the destination is only checked — and copied again if it does not
//! hash to its name. Either is finished by running it again after an interruption; the source
//! is left as it was; a summary is printed.

use crate::service::config::StoreLocation;
use crate::store::Store;
use crate::store::logs::{LogStore, LogsLocation, hash_of};
use crate::store::postgres::PgStore;
use crate::store::sqlite::SqliteStore;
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
    logs_to: Option<LogsLocation>,
    /// The database the records go to: `postgres://…`, an empty database (or one a finished
    /// run filled: checked, not copied again).
    #[arg(long)]
    to: Option<String>,
    /// The embedded database the records come from, `sqlite://PATH` (the same as
    /// `--database`; default `sqlite://<data>/recal.db`).
    #[arg(long = "from")]
    from_url: Option<String>,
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

async fn migrate(mut a: MigrateStoreArgs) -> Result<ExitCode> {
    if let Some(url) = a.from_url.take() {
        a.from.database = Some(url);
    }
    if a.to.is_none() && a.logs_to.is_none() {
        bail!(
            "nothing to move: say where the records go (--to postgres://…), the logs (--logs-to), or both"
        );
    }
    let source_url = a.from.database_url();
    if let Some(to) = &a.to {
        if !source_url.starts_with("sqlite:") {
            bail!("--from: the records move from an embedded (sqlite://) deployment");
        }
        if !(to.starts_with("postgres://") || to.starts_with("postgresql://")) {
            bail!("--to: the records move to PostgreSQL (postgres://…)");
        }
        move_records(&source_url, to).await?;
        let target = crate::store::open(to).await?;
        let keys = crate::service::compensation::signing_keys::SigningKeys::move_into(
            &a.from.data,
            &*target,
        )
        .await
        .context("moving the signing keys into the database")?;
        if keys > 0 {
            println!("{keys} signing keys moved into the database (the current one current there)");
        }
    }
    if let Some(logs_to) = &a.logs_to {
        move_logs(&a.from, logs_to).await?;
    }
    Ok(ExitCode::SUCCESS)
}

/// The records of the SQLite database at `from` into the PostgreSQL one at `to`.
async fn move_records(from: &str, to: &str) -> Result<()> {
    let path = from
        .trim_start_matches("sqlite://")
        .trim_start_matches("sqlite:")
        .split('?')
        .next()
        .unwrap_or_default();
    if !std::path::Path::new(path).exists() {
        bail!("--from: there is no database at {path}");
    }
    let source = SqliteStore::open(from)
        .await
        .context("opening the database the records come from")?;
    let target = PgStore::open(to)
        .await
        .context("opening the database the records go to (--to)")?;
    let done = target.import_sqlite(source.pool()).await?;
    let rows: i64 = done.tables.iter().map(|(_, n)| n).sum();
    let each: Vec<String> = done
        .tables
        .iter()
        .map(|(t, n)| format!("{t} {n}"))
        .collect();
    println!(
        "{} {rows} records in {} tables ({}), the row counts equal on both sides; the source is unchanged. Serve with --database {}",
        if done.already {
            "the target already held all"
        } else {
            "copied"
        },
        done.tables.len(),
        each.join(", "),
        redacted(to)
    );
    Ok(())
}

/// A database URL without its password (for a summary that may be logged).
fn redacted(url: &str) -> String {
    match (url.find("://"), url.rfind('@')) {
        (Some(s), Some(at)) if at > s => {
            let userinfo = &url[s + 3..at];
            let user = userinfo.split(':').next().unwrap_or("");
            format!("{}{user}@{}", &url[..s + 3], &url[at + 1..])
        }
        _ => url.to_string(),
    }
}

/// The deployment's logs into `logs_to`, each checked there.
async fn move_logs(at: &StoreLocation, logs_to: &LogsLocation) -> Result<()> {
    let from = at.logs_location();
    if &from == logs_to {
        bail!(
            "--logs-to {} is where the logs are already",
            from.describe()
        );
    }
    let db = crate::store::open(&at.database_url())
        .await
        .context("opening the database")?;
    // Opened as beside other processes: nothing in progress is touched, should a service
    // still be running.
    let source = at.open_logs(true).await?;
    let dest = at.open_logs_at(logs_to, true).await?;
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
                logs_to.describe()
            );
        }
        t.copied += 1;
    }
    drop(referenced);
    let flights: i64 = db.status_counts().await?.iter().map(|(_, n)| n).sum();
    println!(
        "{} logs of {flights} flights at {}: {} copied ({:.1} MB; {} of them replacing a damaged copy), {} already there — every one read back from it and checked against its hash; the source {} is unchanged. Serve with --logs {}",
        t.logs,
        logs_to.describe(),
        t.copied,
        t.bytes as f64 / 1e6,
        t.repaired,
        t.already,
        from.describe(),
        logs_to.describe()
    );
    Ok(())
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

#[cfg(test)]
mod tests {
    #[test]
    fn a_summary_names_the_database_without_its_password() {
        assert_eq!(
            super::redacted("postgres://ops:s3cret@db:5432/recal"),
            "postgres://ops@db:5432/recal"
        );
        assert_eq!(
            super::redacted("postgres://ops@db/recal"),
            "postgres://ops@db/recal"
        );
        assert_eq!(
            super::redacted("postgres://db/recal"),
            "postgres://db/recal"
        );
    }
}

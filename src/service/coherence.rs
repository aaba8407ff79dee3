//! Keeps this process's caches — the power-up sets and the key ring — in step with the
//! writes of every process on the same database (docs/scale-out.md §2). The change feed is
//! read at once when the database says a change committed (PostgreSQL `LISTEN/NOTIFY`; a lost
//! listening connection, made again, reloads the caches whole: notices may have been missed),
//! and every half second whatever it says (the fallback, and SQLite's only way): a unit's set
//! change reloads what it is served, a revoked key leaves the ring (so another replica's
//! revocation, or `recal keys revoke` at the machine, is refused here within a second). After
//! a failed read the caches are reloaded whole once the database answers again; the feed is
//! trimmed of rows older than a day.

use crate::service::compensation::cache::CompensationCache;
use crate::service::state::Shared;
use crate::store::{Change, ChangeKind, Notice, Notices, Store, StoreResult};
use futures_util::StreamExt;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// How often the feed is read: a change made elsewhere is seen here within this.
pub const POLL_EVERY: Duration = Duration::from_millis(500);
/// Changes read per query.
const BATCH: i64 = 1000;
/// How long changes are kept [s]: far longer than any process is behind.
const KEEP_S: i64 = 86_400;
const TRIM_EVERY: Duration = Duration::from_secs(3600);

/// Follows the feed from change `seen` (read before the caches were loaded, so that nothing
/// written meanwhile is missed) until `stop`.
pub fn spawn(s: &Shared, seen: i64, stop: watch::Receiver<bool>) -> tokio::task::JoinHandle<()> {
    let s = s.clone();
    tokio::spawn(async move { follow(&s, seen, stop).await })
}

async fn follow(s: &Shared, mut seen: i64, mut stop: watch::Receiver<bool>) {
    let mut resync = false;
    let mut trimmed = Instant::now();
    let mut notices = match s.store.notices().await {
        Ok(n) => n,
        Err(e) => {
            tracing::warn!(error = %e, "cannot listen for changes: reading the feed by its poll alone");
            None
        }
    };
    while !*stop.borrow() {
        let step = if resync {
            reload_all(s).await.map(|at| {
                tracing::info!(
                    at,
                    "caches reloaded whole after the change feed was unreadable"
                );
                seen = at;
                resync = false;
            })
        } else {
            catch_up(s, &mut seen).await
        };
        if let Err(e) = step {
            tracing::warn!(error = %e, "cannot read the change feed; reloading whole when it answers");
            resync = true;
        }
        if trimmed.elapsed() >= TRIM_EVERY {
            trimmed = Instant::now();
            if let Err(e) = s.store.trim_changes(KEEP_S).await {
                tracing::warn!(error = %e, "cannot trim the change feed");
            }
        }
        tokio::select! {
            _ = tokio::time::sleep(POLL_EVERY) => {}
            _ = stop.changed() => {}
            notice = next_notice(&mut notices) => {
                if notice == Some(Notice::Reconnected) {
                    resync = true;
                }
            }
        }
    }
}

/// The listener's next notice; never, where there is no listener.
async fn next_notice(notices: &mut Option<Notices>) -> Option<Notice> {
    match notices {
        Some(n) => n.next().await,
        None => std::future::pending().await,
    }
}

/// Applies every change after `seen`, advancing it past each one applied.
async fn catch_up(s: &Shared, seen: &mut i64) -> StoreResult<()> {
    loop {
        let changes = s.store.changes_after(*seen, BATCH).await?;
        for c in &changes {
            apply(s, c).await?;
            *seen = c.seq;
        }
        if i64::try_from(changes.len()).unwrap_or(i64::MAX) < BATCH {
            return Ok(());
        }
    }
}

async fn apply(s: &Shared, c: &Change) -> StoreResult<()> {
    match c.kind {
        ChangeKind::Key => s.keys.remove(&c.subject),
        ChangeKind::Set => refresh_unit(s, &c.subject).await?,
    }
    Ok(())
}

/// Reloads what unit `serial` is served from the store. A read that raced a newer publish
/// changes nothing: the cache never replaces a newer version by an older one.
pub async fn refresh_unit(s: &Shared, serial: &str) -> StoreResult<()> {
    let Some(u) = s.store.get_unit(serial).await? else {
        return Ok(());
    };
    if let Some(set) = s.store.latest_published(u.id).await? {
        if let Err(e) = s.cache.put(&set) {
            tracing::error!(error = %e, "power-up cache");
        }
    }
    Ok(())
}

/// Every unit's served set into `cache` (at start, and after the feed was unreadable).
pub async fn load_served_sets(store: &dyn Store, cache: &CompensationCache) -> StoreResult<()> {
    for set in store.all_latest_published().await? {
        if let Err(e) = cache.put(&set) {
            // Its power-up read asks the store again and answers 500 until it is republished.
            tracing::error!(error = %e, "power-up cache");
        }
    }
    Ok(())
}

/// The caches brought up to date whole; the feed position they reflect.
async fn reload_all(s: &Shared) -> StoreResult<i64> {
    let at = s.store.last_change().await?;
    load_served_sets(s.store.as_ref(), &s.cache).await?;
    for k in s.store.list_keys().await? {
        if k.revoked_at.is_some() {
            s.keys.remove(&k.id);
        }
    }
    Ok(at)
}

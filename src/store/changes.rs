//! The change feed: what other processes' caches must learn — a unit's served set changed, a
//! key was revoked — written by the database itself in the writing transaction
//! (docs/scale-out.md §2), read by each process after the last change it saw.

use super::{StoreError, StoreResult};
use async_trait::async_trait;

/// What changed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ChangeKind {
    /// The unit (its serial, `subject`) is served another set.
    Set,
    /// The key (its id, `subject`) was revoked.
    Key,
}

/// One row of the feed.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Change {
    pub seq: i64,
    pub kind: ChangeKind,
    pub subject: String,
}

impl Change {
    /// A stored row (its kind by name; one no backend writes is corrupt data).
    pub fn read(seq: i64, kind: &str, subject: String) -> StoreResult<Change> {
        let kind = match kind {
            "set" => ChangeKind::Set,
            "key" => ChangeKind::Key,
            other => {
                return Err(StoreError::Corrupt(format!(
                    "change {seq} has an unknown kind `{other}`"
                )));
            }
        };
        Ok(Change { seq, kind, subject })
    }
}

/// What a backend that pushes its changes says as they commit (PostgreSQL's `LISTEN`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Notice {
    /// A change committed: read the feed now.
    Changed,
    /// The listening connection was lost and made again: notices may have been missed in
    /// between, so the caches are reloaded whole.
    Reconnected,
}

/// The notices of one listener, for as long as it is held.
pub type Notices = futures_util::stream::BoxStream<'static, Notice>;

#[async_trait]
pub trait ChangeStore {
    /// Notices of the changes as they commit, where the backend pushes them; `None` where the
    /// poll alone reads the feed (SQLite: processes on one host, a file).
    async fn notices(&self) -> StoreResult<Option<Notices>>;

    /// The newest change's sequence number (0 before the first): where a process that has
    /// just loaded its caches whole starts reading.
    async fn last_change(&self) -> StoreResult<i64>;

    /// Up to `limit` changes after `seq`, oldest first.
    async fn changes_after(&self, seq: i64, limit: i64) -> StoreResult<Vec<Change>>;

    /// Removes changes older than `age_s` seconds of the database's clock; how many.
    async fn trim_changes(&self, age_s: i64) -> StoreResult<u64>;
}

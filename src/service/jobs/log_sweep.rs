//! The log store's hourly sweep: complete temporaries that killed processes left in a bucket
//! go once they are over an hour old (`LogStore::sweep`; docs/scale-out.md §5). Every process
//! runs it — deleting an object twice is harmless, and no role is needed for it to happen.

use crate::service::state::Shared;
use std::time::Duration;

const EVERY: Duration = Duration::from_secs(3600);

pub fn spawn(
    s: &Shared,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    let s = s.clone();
    super::every(EVERY, shutdown, move || {
        let s = s.clone();
        async move {
            if let Err(e) = s.logs.sweep().await {
                tracing::warn!(error = %e, "the log store's sweep failed; it runs again in an hour");
            }
        }
    })
}

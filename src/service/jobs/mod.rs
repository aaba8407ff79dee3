//! Background work: the workers that run the core on queued flights, and the log store's
//! sweep.

pub mod log_sweep;
pub mod worker;

use std::future::Future;
use std::time::Duration;

/// Runs `job` every `period` (the first time one period after start) until shutdown.
pub fn every<F, Fut>(
    period: Duration,
    mut shutdown: tokio::sync::watch::Receiver<bool>,
    mut job: F,
) -> tokio::task::JoinHandle<()>
where
    F: FnMut() -> Fut + Send + 'static,
    Fut: Future<Output = ()> + Send,
{
    tokio::spawn(async move {
        loop {
            tokio::select! {
                _ = tokio::time::sleep(period) => {}
                _ = shutdown.changed() => return,
            }
            if *shutdown.borrow() {
                return;
            }
            job().await;
        }
    })
}

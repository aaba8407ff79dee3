//! Shared state of the running service.

use crate::service::access::key_ring::KeyRing;
use crate::service::compensation::cache::CompensationCache;
use crate::service::config::ServeConfig;
use crate::store::Store;
use crate::store::logs::LogStore;
use std::sync::Arc;
use std::sync::atomic::AtomicUsize;
use tokio::sync::Notify;

pub struct AppState {
    pub store: Arc<dyn Store>,
    pub logs: LogStore,
    pub cache: CompensationCache,
    /// The keys that sign power-up sets.
    pub signer: Arc<crate::service::compensation::signing_keys::SigningKeys>,
    /// Active API keys, by token hash.
    pub keys: KeyRing,
    pub config: ServeConfig,
    /// Wakes a worker when a flight is queued.
    pub work: Notify,
    pub workers_running: AtomicUsize,
    /// Lanes, per-client shares, rate buckets, wrong-key lockouts, the body-rate floor.
    pub limits: crate::service::http::limits::Limits,
    /// The fleet distributions with the summary generation they were computed from.
    pub fleet_trends:
        std::sync::Mutex<Option<(i64, Arc<Vec<crate::service::fleet::views::GroupTrend>>)>>,
}

pub type Shared = Arc<AppState>;

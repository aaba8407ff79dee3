//! Storage: the calibration database and the content-addressed log file store.
//!
//! The database is one trait per aggregate, each in its own file with its records —
//! [`registry`], [`flights`] (and the work queue), [`compensation`], [`access`] (keys,
//! sessions, audit trail), [`fleet`] (ledger, unit states, summaries), [`changes`] (the feed
//! that keeps other processes' caches coherent), [`signing_keys`] (where the database holds them) — and [`Store`] over
//! them all; one implementation per backend ([`sqlite`], embedded; [`postgres`], the scale path), each
//! split into files the same way.
//! The service talks to `dyn Store` only; records here are plain data, the wire shapes live
//! in the service.

pub mod access;
pub mod changes;
pub mod closed;
pub mod compensation;
pub mod estimate_form;
pub mod fleet;
pub mod flights;
pub mod ids;
pub mod logs;
pub mod postgres;
pub mod registry;
pub mod signing_keys;
pub mod sqlite;
mod text_column;
pub mod timestamp;
pub mod tracks;

use access::Audit;
pub use access::{AccessStore, ApiKey, AuditEvent, Session};
pub use changes::{Change, ChangeKind, ChangeStore, Notice, Notices};
pub use closed::{AuditAction, FlightStatus, ResetKind, Role, SetSource, SetStatus};
use compensation::{CompRow, publishable, revocation};
pub use compensation::{
    CompensationSet, CompensationStore, HistoryScope, NewCompensation, Person, Publication,
    compensation_sha256, superseded_refusal,
};
pub use fleet::{
    AlertKey, AlertRow, AlertSort, DueRow, FleetFilter, FleetStore, FleetWatermark, FleetWrite,
    KeyValue, LedgerRow, NO_DUE, NO_FORECAST_H, ResetEvent, SmoothedUpdate, Summary,
    SummaryFigures, SummaryJob, SummarySources, UnitFleetRow, UnitKey, UnitOrder, UnitSort,
    UnitSummaryRow,
};
pub use flights::{
    ExpiredLeases, Flight, FlightStore, Inserted, Lease, LostWorker, NewEstimate, NewFlight,
};
pub use ids::{IdError, Registration, Serial, WorkOrder};
pub use registry::{Aircraft, Installation, NewUnit, RegistryStore, Unit, UnitListing};
pub use signing_keys::{SigningKeyStore, StoredSigningKey};
pub use timestamp::Timestamp;
pub use tracks::{decode_track, encode_track};

use async_trait::async_trait;

/// Errors of the storage layer.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("not found: {0}")]
    NotFound(String),
    #[error("conflict: {0}")]
    Conflict(String),
    /// A worker's final write for a flight its lease no longer holds (it expired, and the
    /// flight went back to the queue): nothing written.
    #[error("the lease on flight {0} was lost")]
    LeaseLost(String),
    #[error("database error: {0}")]
    Database(#[from] sqlx::Error),
    #[error("migration error: {0}")]
    Migrate(#[from] sqlx::migrate::MigrateError),
    #[error("stored data is inconsistent: {0}")]
    Corrupt(String),
    #[error("a value could not be encoded for the database: {0}")]
    Encode(#[from] serde_json::Error),
}

pub type StoreResult<T> = Result<T, StoreError>;

/// A unique-constraint violation becomes `Conflict(what)`; anything else stays a database
/// error (both backends).
fn conflict_if_unique(e: sqlx::Error, what: impl FnOnce() -> String) -> StoreError {
    match &e {
        sqlx::Error::Database(d) if d.is_unique_violation() => StoreError::Conflict(what()),
        _ => e.into(),
    }
}

/// The calibration database: one trait per aggregate (each in its own file), and this one
/// over them all, which the service holds as `dyn Store`.
/// Opens the database at `url` by its scheme — `sqlite://` (embedded) or `postgres://`
/// (the scale path) — and applies its migrations.
pub async fn open(url: &str) -> StoreResult<std::sync::Arc<dyn Store>> {
    let scheme = url
        .split_once(':')
        .map_or("", |(s, _)| s)
        .to_ascii_lowercase();
    Ok(match scheme.as_str() {
        "postgres" | "postgresql" => std::sync::Arc::new(postgres::PgStore::open(url).await?),
        _ => std::sync::Arc::new(sqlite::SqliteStore::open(url).await?),
    })
}

#[async_trait]
pub trait Store:
    RegistryStore
    + FlightStore
    + CompensationStore
    + AccessStore
    + FleetStore
    + ChangeStore
    + SigningKeyStore
    + Send
    + Sync
    + 'static
{
    async fn ping(&self) -> StoreResult<()>;
}

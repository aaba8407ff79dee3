//! Flights and the work queue: uploaded flights, their processing states, estimates and ground tracks.

use super::closed::FlightStatus;
use super::fleet::{FleetWrite, SummaryJob};
use super::ids::{Registration, Serial};
use super::{StoreResult, Timestamp};
use async_trait::async_trait;

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct Flight {
    pub id: String,
    pub unit_serial: Serial,
    pub aircraft_registration: Option<Registration>,
    pub started_at: Timestamp,
    pub unit_hour_meter_h: Option<f64>,
    pub compensation_version: Option<i64>,
    pub samples_sha256: String,
    pub log_sha256: String,
    pub log_size_bytes: i64,
    pub sample_count: i64,
    pub duration_s: f64,
    pub sample_kind: String,
    pub earth_model: String,
    pub status: FlightStatus,
    pub problem_type: Option<String>,
    pub reason: Option<String>,
    pub attempts: i64,
    pub overlaps_flight_id: Option<String>,
    pub received_at: Timestamp,
    pub updated_at: Timestamp,
}

/// A worker's hold on the flight it claimed (docs/scale-out.md §1): the token its final
/// write names, valid for `ttl_s` of the database's clock after the claim or the last renewal.
#[derive(Clone, Debug)]
pub struct Lease {
    pub token: String,
    pub ttl_s: i64,
}

/// When a flight whose worker keeps being lost is given up, and what it then says.
#[derive(Clone, Copy, Debug)]
pub struct LostWorker<'a> {
    pub max_lost: i64,
    pub problem_type: &'a str,
    pub reason: &'a str,
}

/// What [`FlightStore::requeue_expired`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ExpiredLeases {
    pub requeued: u64,
    pub failed: u64,
}

impl ExpiredLeases {
    /// The outcome of a re-queue from the statuses the expired claims were given.
    pub fn of(statuses: &[FlightStatus]) -> Self {
        let failed = statuses
            .iter()
            .filter(|s| **s == FlightStatus::Failed)
            .count() as u64;
        ExpiredLeases {
            requeued: statuses.len() as u64 - failed,
            failed,
        }
    }
}

/// What an upload adds (identity: unit, started_at, samples_sha256).
#[derive(Clone, Debug, PartialEq)]
pub struct NewFlight {
    pub unit_id: i64,
    pub aircraft_registration: Option<Registration>,
    pub started_at: Timestamp,
    pub unit_hour_meter_h: Option<f64>,
    pub compensation_version: Option<i64>,
    pub samples_sha256: String,
    pub log_sha256: String,
    pub log_size_bytes: i64,
    pub sample_count: i64,
    pub duration_s: f64,
    pub sample_kind: String,
    pub earth_model: String,
}

/// An insert either created the flight or found the same one already there.
#[derive(Clone, Debug, PartialEq)]
pub enum Inserted {
    New(Flight),
    Existing(Flight),
}

/// The stored estimate of a flight: key columns plus the whole estimate, which the store
/// keeps in its own versioned form ([`estimate_form`]).
#[derive(Clone, Debug, PartialEq)]
pub struct NewEstimate {
    /// The estimate as served; stored in its own form (`estimate_form`), its verdict also
    /// as a column.
    pub estimate: crate::wire::EstimateJson,
    /// The decimated ground track, (lat, lon) [deg].
    pub ground_track_deg: Vec<[f64; 2]>,
}

/// Flights, their estimates and the queue the workers claim from.
#[async_trait]
pub trait FlightStore: Send + Sync {
    async fn insert_flight(&self, flight: &NewFlight) -> StoreResult<Inserted>;

    async fn get_flight(&self, id: &str) -> StoreResult<Option<Flight>>;

    /// Newest first; `before` is the `(started_at, id)` cursor of the last row of the previous page.
    async fn list_flights(
        &self,
        unit_id: i64,
        limit: i64,
        before: Option<(Timestamp, String)>,
    ) -> StoreResult<Vec<Flight>>;

    /// The flight's estimate; `Corrupt` when its stored form cannot be read.
    async fn estimate(&self, flight_id: &str) -> StoreResult<Option<crate::wire::EstimateJson>>;

    /// Which of `hashes` a flight refers to (one scan of the flights: run only for the few
    /// logs whose upload did not settle).
    async fn referenced_logs_among(&self, hashes: &[String]) -> StoreResult<Vec<String>>;

    /// The logs the flights refer to, one by one as the database finds them (never a list of
    /// them all in memory: 10 M flights are 640 MB of hashes).
    fn referenced_logs(&self) -> futures_util::stream::BoxStream<'_, StoreResult<String>>;

    /// Rewrites up to `batch` estimates still in the legacy form (after id `after`) to the
    /// current one, in one transaction: `(rewritten, unreadable, last id seen)`, `None` as
    /// the last id when none was left.
    async fn upgrade_estimate_forms(
        &self,
        after: i64,
        batch: i64,
    ) -> StoreResult<(usize, usize, Option<i64>)>;

    /// Flights queued or processing.
    async fn queue_depth(&self) -> StoreResult<i64>;

    /// Count per status.
    async fn status_counts(&self) -> StoreResult<Vec<(String, i64)>>;

    /// At start of the process that is the only worker of its database: flights left
    /// `processing` by a crash go back to `queued` (not an attempt), whatever their lease.
    async fn requeue_processing(&self) -> StoreResult<u64>;

    /// Claims the oldest queued flight (status → processing) under `lease`.
    async fn claim_next(&self, lease: &Lease) -> StoreResult<Option<Flight>>;

    /// Extends `lease` on `flight_id` by its time to live from now (the database's clock);
    /// `false` when the flight is no longer held under it (expired and re-queued, or
    /// finished).
    async fn renew_lease(&self, flight_id: &str, lease: &Lease) -> StoreResult<bool>;

    /// Claims whose lease expired go back to `queued` — not an attempt — and a flight that
    /// lost `lost.max_lost` leases ends `failed` with `lost`'s problem type and reason.
    async fn requeue_expired(&self, lost: &LostWorker<'_>) -> StoreResult<ExpiredLeases>;

    /// Stores the estimate, marks the flight done and, with `fleet`, applies the unit's fleet
    /// write — all in one transaction; `Conflict` (nothing written) when the fleet state
    /// changed since it was read.
    /// With `summary`, the unit's summary is rewritten in the same transaction, from rows
    /// read there (the new fleet state included).
    /// `LeaseLost` (nothing written) when `lease` no longer holds the flight.
    async fn finish_done(
        &self,
        flight_id: &str,
        lease: &Lease,
        estimate: &NewEstimate,
        fleet: Option<&FleetWrite>,
        summary: Option<&SummaryJob<'_>>,
    ) -> StoreResult<()>;

    /// The flight's stored ground track, (lat, lon) [deg].
    async fn ground_track(&self, flight_id: &str) -> StoreResult<Option<Vec<[f64; 2]>>>;

    /// Bulk load of flights that were estimated elsewhere (a benchmark's synthetic fleet, a
    /// migration): each stored `done` with its estimate and track, in one transaction; the
    /// new flight ids in order. The caller writes the units' fleet state.
    async fn import_estimated(
        &self,
        flights: &[(NewFlight, NewEstimate)],
    ) -> StoreResult<Vec<String>>;

    /// The log cannot be used: `rejected` (`LeaseLost` when `lease` no longer holds it).
    async fn finish_rejected(
        &self,
        flight_id: &str,
        lease: &Lease,
        problem_type: &str,
        reason: &str,
    ) -> StoreResult<()>;

    /// An error of the core or of storage: counts an attempt; `failed` after `max_attempts`
    /// (`LeaseLost` when `lease` no longer holds the flight).
    async fn record_failure(
        &self,
        flight_id: &str,
        lease: &Lease,
        reason: &str,
        max_attempts: i64,
    ) -> StoreResult<FlightStatus>;

    /// Done flights of a unit with their stored estimate JSON, oldest first.
    async fn unit_estimates(&self, unit_id: i64) -> StoreResult<Vec<(Flight, Vec<u8>)>>;
}

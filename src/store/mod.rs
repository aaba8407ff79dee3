//! Storage: the calibration database behind one trait (one implementation per backend —
//! SQLite now, PostgreSQL later) and the content-addressed log file store.
//!
//! The service talks to `dyn Store` only; records here are plain data, the wire shapes live
//! in the service.

pub mod closed;
pub mod estimate_form;
pub mod logs;
pub mod sqlite;
pub mod timestamp;

pub use timestamp::Timestamp;

use crate::nav::count::to_i64;
use async_trait::async_trait;

/// Errors of the storage layer.
#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("not found: {0}")]
    NotFound(String),
    #[error("conflict: {0}")]
    Conflict(String),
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

#[derive(Clone, Debug, PartialEq)]
pub struct Aircraft {
    pub id: i64,
    pub registration: String,
    pub aircraft_type: String,
    pub created_at: Timestamp,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Unit {
    pub id: i64,
    pub serial: String,
    pub part_number: String,
    pub sensor_class: String,
    pub limit_gyro_deg_h: f64,
    pub limit_accel_ug: f64,
    pub created_at: Timestamp,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NewUnit {
    pub serial: String,
    pub part_number: String,
    pub sensor_class: String,
    pub limit_gyro_deg_h: f64,
    pub limit_accel_ug: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct Installation {
    pub id: i64,
    pub unit_serial: String,
    pub aircraft_registration: String,
    pub position: i64,
    pub installed_at: Timestamp,
    pub removed_at: Option<Timestamp>,
}

pub use closed::{AuditAction, FlightStatus, Role, SetSource, SetStatus};

#[derive(Clone, Debug, PartialEq)]
pub struct Flight {
    pub id: String,
    pub unit_serial: String,
    pub aircraft_registration: Option<String>,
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

/// What an upload adds (identity: unit, started_at, samples_sha256).
#[derive(Clone, Debug, PartialEq)]
pub struct NewFlight {
    pub unit_id: i64,
    pub aircraft_registration: Option<String>,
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

#[derive(Clone, Debug, PartialEq)]
pub struct CompensationSet {
    pub id: i64,
    pub unit_serial: String,
    pub version: i64,
    pub status: SetStatus,
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
    pub source: SetSource,
    pub method: String,
    pub source_flight_id: Option<String>,
    pub content_sha256: String,
    pub proposed_by: String,
    pub proposed_at: Timestamp,
    pub published_by: Option<String>,
    pub published_at: Option<Timestamp>,
    pub work_order: Option<String>,
    pub note: Option<String>,
    /// A publish above the approval bound waits here for a second person.
    pub approval_requested_by: Option<String>,
    /// The requester's identity ([`Person::id`]); `None` for a request recorded before ids.
    pub approval_requested_by_id: Option<String>,
    pub approval_requested_at: Option<Timestamp>,
    pub approval_work_order: Option<String>,
    pub approved_by: Option<String>,
    pub approved_by_id: Option<String>,
    /// The automatic-publishing gates evaluated on a fused proposal (JSON list).
    pub gates_json: Option<String>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NewCompensation {
    pub unit_id: i64,
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
    pub source: SetSource,
    pub method: String,
    pub source_flight_id: Option<String>,
    pub proposed_by: String,
    pub note: Option<String>,
}

/// A reset event (fleet.md): bench calibration or sensor replaced.
#[derive(Clone, Debug, PartialEq)]
pub struct ResetEvent {
    pub id: i64,
    pub unit_serial: String,
    pub kind: String,
    pub occurred_at: Timestamp,
    pub note: Option<String>,
    pub created_by: String,
    pub created_at: Timestamp,
}

/// A stored API key (the token itself is never stored, only its SHA-256).
#[derive(Clone, Debug, PartialEq)]
pub struct ApiKey {
    pub id: String,
    pub token_sha256: String,
    pub token_prefix: String,
    /// `admin`, `maintenance`, `viewer` or `unit`.
    pub role: Role,
    /// Set for (and only for) `unit` keys.
    pub unit_serial: Option<String>,
    /// Whose key it is: the "who" of the audit trail.
    pub name: String,
    pub created_by: String,
    pub created_at: Timestamp,
    pub revoked_at: Option<Timestamp>,
    pub revoked_by: Option<String>,
}

/// A dashboard session (the cookie's token is stored as its SHA-256).
#[derive(Clone, Debug, PartialEq)]
pub struct Session {
    pub key_id: String,
    pub csrf_token: String,
    pub expires_at: Timestamp,
}

/// A unit as `/v1/units` lists it.
#[derive(Clone, Debug)]
pub struct UnitListing {
    pub unit: Unit,
    pub installation: Option<Installation>,
    pub published: Option<CompensationSet>,
}

/// One entry of the append-only audit trail.
#[derive(Clone, Debug, PartialEq)]
pub struct AuditEvent {
    pub id: i64,
    pub at: Timestamp,
    pub actor: String,
    pub action: AuditAction,
    pub unit_serial: Option<String>,
    pub version: Option<i64>,
    pub work_order: Option<String>,
    pub reason: Option<String>,
}

/// Who publishes a set, under which work order, approved by whom (second person).
#[derive(Clone, Debug, PartialEq)]
pub struct Publication<'a> {
    pub by: &'a str,
    pub work_order: &'a str,
    /// The second person, for a publish that waited for approval.
    pub approved_by: Option<Person<'a>>,
}

/// A person as the audit trail names them (`name`) and as the four-eyes rule tells them apart
/// (`id`: `key:<key id>`, or `operator:<name>` with access control off).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Person<'a> {
    pub name: &'a str,
    pub id: &'a str,
}

/// One entry of a unit's fleet ledger as stored (the blobs in `fleet::stored`'s form).
#[derive(Clone, Debug, PartialEq)]
pub struct LedgerRow {
    pub at_ms: i64,
    /// `f:<flight id>` or `r:<reset id>`: orders entries of the same instant.
    pub source: String,
    pub flight_id: Option<String>,
    pub reset_id: Option<i64>,
    pub hours: f64,
    pub duration_h: f64,
    pub meter_h: Option<f64>,
    pub core_suspect: bool,
    pub input: Vec<u8>,
    pub nis: Option<f64>,
    pub suspect: bool,
    pub step_change: bool,
    /// The whole filter state after the entry: on checkpoints only (every
    /// [`crate::fleet::ledger::CHECKPOINT_EVERY`] entries), the others are replayed from one.
    pub state: Option<Vec<u8>>,
    /// Filtered biases and σ after the entry (`None` on rows written before migration 0008,
    /// which all have their state).
    pub filtered: Option<Vec<u8>>,
    pub smoothed: Vec<u8>,
}

/// The stored rows a unit's summary is computed from.
pub struct SummarySources {
    pub fleet: Option<UnitFleetRow>,
    pub installation: Option<Installation>,
    pub published: Option<CompensationSet>,
    pub pending_approvals: i64,
    /// The alerts stored before, whose since-when carries over while they hold.
    pub prior: Vec<AlertRow>,
}

/// A unit's summary row and the alerts it raises.
pub type Summary = (UnitSummaryRow, Vec<AlertRow>);

/// How a unit's summary is made from its rows: the store reads them inside its write
/// transaction and calls `summarize` (the service's) on them.
#[derive(Clone, Copy)]
pub struct SummaryJob<'a> {
    pub unit: &'a Unit,
    pub summarize: fn(&Unit, &SummarySources) -> StoreResult<Summary>,
}

/// A unit's latest fleet state and the facts every fleet page needs of it.
#[derive(Clone, Debug, PartialEq)]
pub struct UnitFleetRow {
    pub unit_id: i64,
    /// Bumped by every write: a write names the revision it read (compare-and-swap).
    pub revision: i64,
    /// Watermark: done flights and reset events taken in.
    pub flights_done: i64,
    pub resets: i64,
    pub entries: i64,
    pub state: Vec<u8>,
    pub last_entry_is_reset: bool,
    pub last_suspect: bool,
    pub last_core_suspect: bool,
    pub last_step_change: bool,
    pub last_nis: Option<f64>,
    pub last_flight_id: Option<String>,
    pub last_flight_at: Option<Timestamp>,
    pub last_flight_hours: Option<f64>,
    pub last_flight_version: Option<i64>,
    pub last_flight_has_meter: bool,
    pub utilisation_h_per_day: Option<f64>,
}

/// A unit as the fleet views show it (table `unit_summary`): derived from its fleet state,
/// installation and compensation sets, rewritten whenever one of them changes.
#[derive(Clone, Debug, PartialEq)]
pub struct UnitSummaryRow {
    pub unit_id: i64,
    pub serial: String,
    pub part_number: String,
    pub sensor_class: String,
    pub aircraft_registration: Option<String>,
    pub position: Option<i64>,
    pub last_flight_id: Option<String>,
    pub last_flight_at: Option<Timestamp>,
    /// 0 before the first flight.
    pub last_flight_at_ms: i64,
    /// Bit i: `fleet::alerts::AlertKind::ALL[i]` holds (the silent-unit rule is read-time).
    pub alert_mask: i64,
    /// max |b|/limit (−1 before the first fused flight).
    pub sort_worst: f64,
    /// Operating hours to the earliest forecast crossing ([`NO_FORECAST_H`] when none).
    pub sort_forecast_h: f64,
    pub forecast_date: Option<String>,
    pub published_version: Option<i64>,
    pub published_at: Option<Timestamp>,
    pub pending_approvals: i64,
    /// |b| and ḃ per 1000 h of each of the five sensors, in boundary units.
    pub abs_bias: [Option<f64>; 5],
    pub drift: [Option<f64>; 5],
    /// The sensors' current values and forecasts as served (derived; rewritten at start-up).
    pub sensors_json: String,
    pub fleet_revision: i64,
}

/// The sort key of a unit without a forecast crossing.
pub const NO_FORECAST_H: f64 = 1e300;

/// One active alert (table `unit_alerts`); the silent-unit alerts are made at read from
/// `unit_summary` and carry an empty `reason`, which the caller words.
#[derive(Clone, Debug, PartialEq)]
pub struct AlertRow {
    pub serial: String,
    pub kind: String,
    /// "" for a unit-wide alert.
    pub sensor: String,
    pub unit_id: i64,
    pub part_number: String,
    pub sensor_class: String,
    pub aircraft_registration: Option<String>,
    pub reason: String,
    /// Since when it holds (a silent unit: since its last flight plus the silent span).
    pub since: Timestamp,
}

/// What a fleet list is narrowed to; `None` fields do not narrow.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct FleetFilter {
    pub aircraft: Option<String>,
    pub part_number: Option<String>,
    pub sensor_class: Option<String>,
    /// Alert kinds; empty: any unit or alert.
    pub kinds: Vec<crate::fleet::alerts::AlertKind>,
    /// The stored kinds of `kinds` as `alert_mask` bits.
    pub kind_mask: i64,
    /// Units whose last flight is before this instant are silent...
    pub silent_before_ms: i64,
    /// ...since that flight plus this.
    pub silent_after_ms: i64,
}

/// The order of the fleet page's units; every order ends with the serial, so keys are unique.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnitSort {
    /// By serial.
    Serial,
    /// Nearest its limit first (max |b|/limit, descending).
    Worst,
    /// Soonest forecast crossing first.
    Forecast,
    /// Longest without a flight first.
    LastFlight,
}

/// The order of the fleet alert list.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlertSort {
    /// By unit serial, kind, sensor.
    Unit,
    /// Longest-standing first.
    Since,
}

/// Where a page of units continues: the sort value of the last row and its serial.
pub type UnitKey = (f64, String);
/// Where a page of alerts continues: (since in Unix ms, serial, kind, sensor) — the first unused
/// when sorting by unit.
pub type AlertKey = (i64, String, String, String);

/// The inputs of the fleet distributions: each unit's part number, class, serial and its
/// sensors' |b| and ḃ (one aggregate read of `unit_summary`).
#[derive(Clone, Debug, PartialEq)]
pub struct SummaryFigures {
    pub serial: String,
    pub part_number: String,
    pub sensor_class: String,
    pub abs_bias: [Option<f64>; 5],
    pub drift: [Option<f64>; 5],
}

/// A change of a unit's fleet state: ledger rows to upsert and the new latest state, applied
/// only if the stored revision is still the one it was computed from.
#[derive(Clone, Debug, PartialEq)]
pub struct FleetWrite {
    /// `None`: computed from no stored state (the unit's first entry, or a rebuild).
    pub expected_revision: Option<i64>,
    /// A rebuild: the unit's ledger is replaced, not amended.
    pub replace_ledger: bool,
    pub rows: Vec<LedgerRow>,
    /// Entries whose smoothed values alone changed.
    pub smoothed: Vec<SmoothedUpdate>,
    pub state: UnitFleetRow,
}

/// A ledger entry's new smoothed values (the rest of the row unchanged).
#[derive(Clone, Debug, PartialEq)]
pub struct SmoothedUpdate {
    pub at_ms: i64,
    pub source: String,
    pub smoothed: Vec<u8>,
}

/// What the start-up check compares: a unit's stored done flights and resets against the
/// watermark of its fleet state.
#[derive(Clone, Debug, PartialEq)]
pub struct FleetWatermark {
    pub unit_id: i64,
    pub flights_done: i64,
    pub resets: i64,
    /// `(flights_done, resets)` of the stored fleet state, if any.
    pub stored: Option<(i64, i64)>,
}

/// The calibration database.
#[async_trait]
pub trait Store: Send + Sync + 'static {
    async fn ping(&self) -> StoreResult<()>;

    async fn create_aircraft(
        &self,
        registration: &str,
        aircraft_type: &str,
    ) -> StoreResult<Aircraft>;
    /// A page of aircraft by registration, after `after`.
    async fn list_aircraft(&self, after: Option<&str>, limit: i64) -> StoreResult<Vec<Aircraft>>;
    async fn get_aircraft(&self, registration: &str) -> StoreResult<Option<Aircraft>>;

    async fn create_unit(&self, unit: &NewUnit) -> StoreResult<Unit>;
    /// Every unit, by serial (the start-up rebuild's whole scan; routes read pages).
    async fn list_units(&self) -> StoreResult<Vec<Unit>>;
    /// A page of units by serial, after `after`, each with its active installation and latest
    /// published set (three range reads, whatever the page size).
    async fn unit_listings(&self, after: Option<&str>, limit: i64)
    -> StoreResult<Vec<UnitListing>>;
    async fn get_unit(&self, serial: &str) -> StoreResult<Option<Unit>>;

    /// The unit's active installation.
    async fn current_installation(&self, unit_id: i64) -> StoreResult<Option<Installation>>;
    /// Every active installation (one read, for fleet pages).
    async fn current_installations(&self) -> StoreResult<Vec<Installation>>;
    async fn installation_history(&self, unit_id: i64) -> StoreResult<Vec<Installation>>;
    /// The installation that covered instant `at`, if any.
    async fn installation_at(
        &self,
        unit_id: i64,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>>;
    /// Ends the active installation (if any) at `at` and, with
    /// `Some((aircraft, position))`, starts a new one then. `Conflict` when the position is
    /// or was held by another unit since `at`, or when `at` is before the active
    /// installation began (history does not overlap).
    async fn install(
        &self,
        unit_id: i64,
        target: Option<(i64, i64)>,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>>;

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
    /// At start: flights left `processing` by a crash go back to `queued` (not an attempt).
    async fn requeue_processing(&self) -> StoreResult<u64>;
    /// Claims the oldest queued flight (status → processing).
    async fn claim_next(&self) -> StoreResult<Option<Flight>>;
    /// Stores the estimate, marks the flight done and, with `fleet`, applies the unit's fleet
    /// write — all in one transaction; `Conflict` (nothing written) when the fleet state
    /// changed since it was read.
    /// With `summary`, the unit's summary is rewritten in the same transaction, from rows
    /// read there (the new fleet state included).
    async fn finish_done(
        &self,
        flight_id: &str,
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
    /// Replaces units' summaries and their active alerts, in one transaction.
    async fn write_summaries(&self, rows: &[(UnitSummaryRow, Vec<AlertRow>)]) -> StoreResult<()>;
    /// Rewrites one unit's summary from its rows, read and written in one transaction (so
    /// that two rewrites never interleave one's reads with the other's write).
    async fn refresh_summary(&self, job: &SummaryJob<'_>) -> StoreResult<()>;
    /// A unit's stored active alerts (to keep each one's since-when); every unit's with `None`.
    async fn unit_alerts(&self, serial: Option<&str>) -> StoreResult<Vec<AlertRow>>;
    /// The stored alerts of these units (a fleet page's badges; key lookups).
    async fn alerts_of_units(&self, serials: &[&str]) -> StoreResult<Vec<AlertRow>>;
    /// A page of unit summaries in `sort` order after `after`, narrowed by `filter`.
    async fn summaries_page(
        &self,
        filter: &FleetFilter,
        sort: UnitSort,
        after: Option<UnitKey>,
        limit: i64,
    ) -> StoreResult<Vec<UnitSummaryRow>>;
    /// A page of active alerts (stored ones and silent units) in `sort` order after `after`.
    async fn alerts_page(
        &self,
        filter: &FleetFilter,
        sort: AlertSort,
        after: Option<AlertKey>,
        limit: i64,
    ) -> StoreResult<Vec<AlertRow>>;
    /// Active alerts per kind under `filter` (silent units included).
    async fn alert_counts(&self, filter: &FleetFilter) -> StoreResult<Vec<(String, i64)>>;
    /// Every unit's summary figures (the fleet distributions' one read).
    async fn summary_figures(&self) -> StoreResult<Vec<SummaryFigures>>;
    /// A number that changes with every summary write (what a derived read is valid for).
    async fn summary_generation(&self) -> StoreResult<i64>;
    /// Versions proposed and waiting for a second person's approval: `(unit_id, count)` of
    /// one unit, or of every unit that has some with `None`.
    async fn pending_approvals(&self, unit_id: Option<i64>) -> StoreResult<Vec<(i64, i64)>>;
    /// Applies a fleet write on its own (a reset, a rebuild); `Conflict` as above; with
    /// `summary` as [`Store::finish_done`].
    async fn write_fleet(
        &self,
        fleet: &FleetWrite,
        summary: Option<&SummaryJob<'_>>,
    ) -> StoreResult<()>;
    async fn fleet_state(&self, unit_id: i64) -> StoreResult<Option<UnitFleetRow>>;
    /// Every unit's fleet state (one read).
    async fn all_fleet_states(&self) -> StoreResult<Vec<UnitFleetRow>>;
    /// The `n` ledger entries before `key` and, when the first of them is not a checkpoint,
    /// the entries back to the checkpoint before it (ascending); and every entry from `key` on.
    async fn ledger_around(
        &self,
        unit_id: i64,
        key: (i64, &str),
        n: i64,
    ) -> StoreResult<(Vec<LedgerRow>, Vec<LedgerRow>)>;
    /// `(at_ms, hours, duration_h)` of a unit's flight entries at or after `from_ms` and
    /// before `before` (the utilisation's window without the entries' states).
    async fn ledger_flight_times(
        &self,
        unit_id: i64,
        from_ms: i64,
        before: (i64, &str),
    ) -> StoreResult<Vec<(i64, f64, f64)>>;
    /// A unit's ledger in order, with each flight's take-off time; only entries at or after
    /// `from_ms` and before `to_ms` when given (one range scan of the unit's rows).
    async fn ledger(
        &self,
        unit_id: i64,
        from_ms: Option<i64>,
        to_ms: Option<i64>,
    ) -> StoreResult<Vec<LedgerRow>>;
    /// Every unit's counts against its fleet state's watermark.
    async fn fleet_watermarks(&self) -> StoreResult<Vec<FleetWatermark>>;
    async fn finish_rejected(
        &self,
        flight_id: &str,
        problem_type: &str,
        reason: &str,
    ) -> StoreResult<()>;
    /// An error of the core or of storage: counts an attempt; `failed` after `max_attempts`.
    async fn record_failure(
        &self,
        flight_id: &str,
        reason: &str,
        max_attempts: i64,
    ) -> StoreResult<FlightStatus>;

    /// Done flights of a unit with their stored estimate JSON, oldest first.
    async fn unit_estimates(&self, unit_id: i64) -> StoreResult<Vec<(Flight, Vec<u8>)>>;
    async fn add_reset_event(
        &self,
        unit_id: i64,
        kind: &str,
        occurred_at: Timestamp,
        note: Option<&str>,
        by: &str,
        work_order: &str,
    ) -> StoreResult<ResetEvent>;
    async fn reset_events(&self, unit_id: i64) -> StoreResult<Vec<ResetEvent>>;

    async fn propose_compensation(&self, set: &NewCompensation) -> StoreResult<CompensationSet>;
    /// proposed → published; the previous published set becomes superseded.
    async fn publish_compensation(
        &self,
        unit_id: i64,
        version: i64,
        publication: &Publication<'_>,
    ) -> StoreResult<CompensationSet>;
    /// The latest set a second person approved that is still in force or was superseded (not
    /// revoked): what the four-eyes bound measures every change against (fleet.md).
    async fn last_approved(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>>;
    /// Records a publish request that waits for a second person (the set stays proposed).
    async fn request_approval(
        &self,
        unit_id: i64,
        version: i64,
        by: Person<'_>,
        work_order: &str,
        reason: &str,
    ) -> StoreResult<CompensationSet>;
    /// Stores the automatic-publishing gate report of a proposal.
    async fn set_gates(&self, unit_id: i64, version: i64, gates_json: &str) -> StoreResult<()>;
    /// Publishes a new, higher version with the previous good values (or zeros) and marks
    /// `version` revoked.
    async fn revoke_compensation(
        &self,
        unit_id: i64,
        version: i64,
        by: &str,
        work_order: &str,
        reason: &str,
    ) -> StoreResult<CompensationSet>;
    /// A page of the unit's versions, newest first, below version `before`.
    async fn compensation_history(
        &self,
        unit_id: i64,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<CompensationSet>>;
    async fn compensation_version(
        &self,
        unit_id: i64,
        version: i64,
    ) -> StoreResult<Option<CompensationSet>>;
    async fn latest_published(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>>;
    async fn all_latest_published(&self) -> StoreResult<Vec<CompensationSet>>;

    /// A page of the audit trail, newest first, below event id `before`; of one unit with
    /// `Some(serial)`.
    async fn audit_events(
        &self,
        unit_serial: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<AuditEvent>>;

    /// Stores a new key (and audits it).
    async fn create_key(&self, key: &ApiKey) -> StoreResult<()>;
    /// Every key (the key ring's load and the last-admin check; the route reads pages).
    async fn list_keys(&self) -> StoreResult<Vec<ApiKey>>;
    /// A page of keys by `(created_at, id)`, after `after`.
    async fn list_keys_page(
        &self,
        after: Option<(Timestamp, String)>,
        limit: i64,
    ) -> StoreResult<Vec<ApiKey>>;
    /// The key (active or revoked) with this id.
    async fn get_key(&self, id: &str) -> StoreResult<Option<ApiKey>>;
    /// The key (active or revoked) whose token hashes to `token_sha256`.
    async fn find_key(&self, token_sha256: &str) -> StoreResult<Option<ApiKey>>;
    /// Marks the key revoked and ends its sessions; `NotFound` when unknown, `Conflict`
    /// (nothing written) when it is the last active admin key — decided inside the revoking
    /// transaction, so that concurrent revokes cannot leave no admin.
    async fn revoke_key(&self, id: &str, by: &str) -> StoreResult<ApiKey>;
    async fn create_session(
        &self,
        token_sha256: &str,
        key_id: &str,
        csrf_token: &str,
        expires_at: Timestamp,
    ) -> StoreResult<()>;
    async fn get_session(&self, token_sha256: &str) -> StoreResult<Option<Session>>;
    async fn delete_session(&self, token_sha256: &str) -> StoreResult<()>;
}

/// The content hash of a compensation set's values (hex SHA-256 over their f64 bits, LE).
pub fn compensation_sha256(
    serial: &str,
    version: i64,
    gyro_deg_h: &[f64; 3],
    accel_ug: &[f64; 3],
) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(serial.as_bytes());
    h.update(version.to_le_bytes());
    for v in gyro_deg_h.iter().chain(accel_ug) {
        h.update(v.to_le_bytes());
    }
    hex::encode(h.finalize())
}

/// The version bytes of a stored ground track: 1 = (lat, lon) as little-endian f32 pairs
/// (8 bytes a point, rows written before migration 0008); 2 = the current form below.
const TRACK_F32: u8 = 1;
const TRACK_DELTA: u8 = 2;

/// A ground track point's resolution in form 2 [deg]: 11 m, far below a plotted pixel.
const TRACK_STEP_DEG: f64 = 1e-4;

/// A ground track as stored: version 2, the point count, then per coordinate (lat, lon) the
/// first value, the first difference and the second differences in steps of
/// [`TRACK_STEP_DEG`], as zigzag varints — an evenly decimated track is nearly straight
/// between two points, so its second differences take a byte or two (≈ 2 bytes a point).
pub fn encode_track(points: &[[f64; 2]]) -> Vec<u8> {
    let mut out = Vec::with_capacity(8 + 3 * points.len());
    out.push(TRACK_DELTA);
    put_varint(&mut out, points.len() as u64);
    for axis in 0..2 {
        let steps = points
            .iter()
            .map(|p| to_i64((p[axis] / TRACK_STEP_DEG).round()));
        for d in differences(differences(steps)) {
            put_varint(&mut out, ((d << 1) ^ (d >> 63)) as u64);
        }
    }
    out
}

/// Reads what [`encode_track`] wrote (either form); `Corrupt` names what is wrong.
pub fn decode_track(bytes: &[u8]) -> StoreResult<Vec<[f64; 2]>> {
    let corrupt = |what: String| StoreError::Corrupt(format!("stored ground track: {what}"));
    match bytes.split_first() {
        Some((&TRACK_F32, rest)) if rest.len() % 8 == 0 => Ok(rest
            .chunks_exact(8)
            .map(|c| {
                let f = |b: &[u8]| f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]]));
                [f(&c[0..4]), f(&c[4..8])]
            })
            .collect()),
        Some((&TRACK_F32, rest)) => Err(corrupt(format!(
            "{} bytes after the version, not whole points",
            rest.len()
        ))),
        Some((&TRACK_DELTA, rest)) => {
            let mut at = 0;
            let mut next = |what: &str| {
                take_varint(rest, &mut at)
                    .ok_or_else(|| corrupt(format!("{what} cut at byte {}", at + 1)))
            };
            let n = next("point count")?;
            if n > rest.len() as u64 {
                return Err(corrupt(format!("{n} points in {} bytes", rest.len())));
            }
            let mut axes = [Vec::new(), Vec::new()];
            for (a, axis) in axes.iter_mut().enumerate() {
                let mut diffs = Vec::with_capacity(usize::try_from(n).unwrap_or(0));
                for _ in 0..n {
                    let z = next(if a == 0 { "latitude" } else { "longitude" })?;
                    diffs.push((z >> 1) as i64 ^ -((z & 1) as i64));
                }
                *axis = sums(sums(diffs.into_iter()))
                    .map(|v| v as f64 * TRACK_STEP_DEG)
                    .collect();
            }
            if at != rest.len() {
                return Err(corrupt(format!(
                    "{} bytes after the last point",
                    rest.len() - at
                )));
            }
            Ok(axes[0]
                .iter()
                .zip(&axes[1])
                .map(|(&la, &lo)| [la, lo])
                .collect())
        }
        Some((v, _)) => Err(corrupt(format!("unknown version {v}"))),
        None => Err(corrupt("empty".into())),
    }
}

/// The first value, then each value minus the one before (wrapping: any input round-trips).
fn differences(v: impl Iterator<Item = i64>) -> impl Iterator<Item = i64> {
    v.scan(0i64, |prev, x| {
        let d = x.wrapping_sub(*prev);
        *prev = x;
        Some(d)
    })
}

/// The inverse of [`differences`]: running sums.
fn sums(v: impl Iterator<Item = i64>) -> impl Iterator<Item = i64> {
    v.scan(0i64, |acc, d| {
        *acc = acc.wrapping_add(d);
        Some(*acc)
    })
}

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push(v.to_le_bytes()[0] | 0x80);
        v >>= 7;
    }
    out.push(v.to_le_bytes()[0]);
}

fn take_varint(bytes: &[u8], at: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let b = *bytes.get(*at)?;
        *at += 1;
        v |= u64::from(b & 0x7f) << shift;
        if b & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A decimated airliner track: 96 points along a curving route across the antimeridian.
    fn route() -> Vec<[f64; 2]> {
        (0..96)
            .map(|k| {
                let t = k as f64 / 95.0;
                let lon = 170.0 + 25.0 * t;
                [
                    35.0 + 12.0 * (std::f64::consts::PI * t).sin(),
                    if lon > 180.0 { lon - 360.0 } else { lon },
                ]
            })
            .collect()
    }

    #[test]
    fn a_track_round_trips_to_its_resolution_in_about_two_bytes_a_point() {
        let points = route();
        let bytes = encode_track(&points);
        let back = decode_track(&bytes).unwrap();
        assert_eq!(back.len(), points.len());
        for (a, b) in points.iter().zip(&back) {
            for i in 0..2 {
                assert!(
                    (a[i] - b[i]).abs() <= TRACK_STEP_DEG / 2.0 + 1e-12,
                    "{a:?} {b:?}"
                );
            }
        }
        // Two jumps at the antimeridian cost a few bytes more than the rest.
        assert!(bytes.len() < 3 * points.len(), "{} bytes", bytes.len());
        assert_eq!(
            decode_track(&encode_track(&[])).unwrap(),
            Vec::<[f64; 2]>::new()
        );
    }

    #[test]
    fn the_old_f32_form_still_reads_and_damage_is_named() {
        let mut old = vec![TRACK_F32];
        for p in [[50.25f32, -3.5], [50.5, -3.25]] {
            old.extend_from_slice(&p[0].to_le_bytes());
            old.extend_from_slice(&p[1].to_le_bytes());
        }
        assert_eq!(
            decode_track(&old).unwrap(),
            vec![[50.25, -3.5], [50.5, -3.25]]
        );
        let bytes = encode_track(&route());
        let cut = decode_track(&bytes[..bytes.len() - 1]).unwrap_err();
        assert!(cut.to_string().contains("longitude cut"), "{cut}");
        let mut long = bytes.clone();
        long.push(0);
        assert!(
            decode_track(&long)
                .unwrap_err()
                .to_string()
                .contains("after the last point")
        );
        assert!(
            decode_track(&[9])
                .unwrap_err()
                .to_string()
                .contains("unknown version 9")
        );
        assert!(decode_track(&[TRACK_DELTA, 0xff, 0xff, 0x7f]).is_err());
    }
}

//! The static SQL of recal's PostgreSQL store: every statement whose text is fixed, each a
//! typed function here, checked by sqlx at compile time against the schema of
//! `migrations/postgres/` (live with `RECAL_PG_DATABASE_URL` set, else from the committed
//! offline data in `.sqlx/`, which `scripts/sqlx-prepare` makes and CI checks is fresh).
//!
//! Plain types in and out — text, integers, reals, flags, bytes — as the columns are: the
//! store (`src/store/postgres/` of the root crate) binds its records' stored forms and maps
//! these rows back to its records, refusing a stored text it cannot read. A statement
//! assembled at run time (the fleet page's order, a multi-row write) stays in the store, as
//! the SQLite backend's do.
//!
//! One module per aggregate, as the store's traits are; this file holds the row types more
//! than one of them reads and the column lists.

pub mod access;
pub mod changes;
pub mod compensation;
pub mod fleet;
pub mod flights;
pub mod registry;
pub mod signing_keys;

pub use sqlx::PgExecutor;

/// The result of every statement here.
pub type Result<T> = std::result::Result<T, sqlx::Error>;

/// A flight as its columns are (the unit's serial joined in).
#[derive(Debug)]
pub struct FlightRow {
    pub id: String,
    pub unit_serial: String,
    pub aircraft_registration: Option<String>,
    pub started_at: String,
    pub unit_hour_meter_h: Option<f64>,
    pub compensation_version: Option<i64>,
    pub samples_sha256: String,
    pub log_sha256: String,
    pub log_size_bytes: i64,
    pub sample_count: i64,
    pub duration_s: f64,
    pub sample_kind: String,
    pub earth_model: String,
    pub status: String,
    pub problem_type: Option<String>,
    pub reason: Option<String>,
    pub attempts: i64,
    pub overlaps_flight_id: Option<String>,
    pub received_at: String,
    pub updated_at: String,
}

/// A compensation set as its columns are (the unit's serial joined in).
#[derive(Debug)]
pub struct CompRow {
    pub id: i64,
    pub unit_serial: String,
    pub version: i64,
    pub status: String,
    pub gyro_x_deg_h: f64,
    pub gyro_y_deg_h: f64,
    pub gyro_z_deg_h: f64,
    pub accel_x_ug: f64,
    pub accel_y_ug: f64,
    pub accel_z_ug: f64,
    pub source: String,
    pub method: String,
    pub source_flight_id: Option<String>,
    pub content_sha256: String,
    pub proposed_by: String,
    pub proposed_at: String,
    pub published_by: Option<String>,
    pub published_at: Option<String>,
    pub work_order: Option<String>,
    pub note: Option<String>,
    pub approval_requested_by: Option<String>,
    pub approval_requested_by_id: Option<String>,
    pub approval_requested_at: Option<String>,
    pub approval_work_order: Option<String>,
    pub approved_by: Option<String>,
    pub approved_by_id: Option<String>,
    pub gates_json: Option<String>,
    pub superseded_by: Option<i64>,
    pub as_found_json: Option<String>,
}

/// An installation as its columns are (serial and registration joined in).
#[derive(Debug)]
pub struct InstallationRow {
    pub id: i64,
    pub unit_serial: String,
    pub aircraft_registration: String,
    pub position: i64,
    pub installed_at: String,
    pub removed_at: Option<String>,
}

// ---- One column list per row type: each `select_*!` is `query_as!` of its row with the
// rest of the statement (its literal, then its arguments) appended. ----

macro_rules! select_flights {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(
            $crate::FlightRow,
            "SELECT f.id, u.serial AS unit_serial, f.aircraft_registration, f.started_at, f.unit_hour_meter_h, f.compensation_version, f.samples_sha256, f.log_sha256, f.log_size_bytes, f.sample_count, f.duration_s, f.sample_kind, f.earth_model, f.status, f.problem_type, f.reason, f.attempts, f.overlaps_flight_id, f.received_at, f.updated_at FROM flights f JOIN units u ON u.id = f.unit_id "
                + $rest
            $(, $arg)*
        )
    };
}

macro_rules! select_sets {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(
            $crate::CompRow,
            "SELECT c.id, u.serial AS unit_serial, c.version, c.status, c.gyro_x_deg_h, c.gyro_y_deg_h, c.gyro_z_deg_h, c.accel_x_ug, c.accel_y_ug, c.accel_z_ug, c.source, c.method, c.source_flight_id, c.content_sha256, c.proposed_by, c.proposed_at, c.published_by, c.published_at, c.work_order, c.note, c.approval_requested_by, c.approval_requested_by_id, c.approval_requested_at, c.approval_work_order, c.approved_by, c.approved_by_id, c.gates_json, c.superseded_by, c.as_found_json FROM compensation_sets c JOIN units u ON u.id = c.unit_id "
                + $rest
            $(, $arg)*
        )
    };
}

macro_rules! select_installations {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(
            $crate::InstallationRow,
            "SELECT i.id, u.serial AS unit_serial, a.registration AS aircraft_registration, i.position, i.installed_at, i.removed_at FROM installations i JOIN units u ON u.id = i.unit_id JOIN aircraft a ON a.id = i.aircraft_id "
                + $rest
            $(, $arg)*
        )
    };
}

// Visible in the modules below (a `macro_rules!` is, in those declared after it, through `use`).
pub(crate) use {select_flights, select_installations, select_sets};

/// The advisory lock every write transaction takes first: one writer at a time, as SQLite's
/// `BEGIN IMMEDIATE` (the store's `begin_write`).
pub async fn take_write_lock(db: impl PgExecutor<'_>, lock: i64) -> Result<()> {
    sqlx::query!("SELECT pg_advisory_xact_lock($1)", lock)
        .execute(db)
        .await?;
    Ok(())
}

pub async fn ping(db: impl PgExecutor<'_>) -> Result<()> {
    sqlx::query!("SELECT 1 AS one").fetch_one(db).await?;
    Ok(())
}

/// One entry of the append-only audit trail, as the change writing it states it.
pub struct AuditEntry<'a> {
    pub at: &'a str,
    pub actor: &'a str,
    pub action: &'a str,
    pub unit_serial: Option<&'a str>,
    pub version: Option<i64>,
    pub work_order: Option<&'a str>,
    pub reason: Option<&'a str>,
}

/// Appends one entry to the audit trail (inside the caller's transaction).
pub async fn audit(db: impl PgExecutor<'_>, a: &AuditEntry<'_>) -> Result<()> {
    sqlx::query!(
        "INSERT INTO audit_events (at, actor, action, unit_serial, version, work_order, reason) VALUES ($1, $2, $3, $4, $5, $6, $7)",
        a.at,
        a.actor,
        a.action,
        a.unit_serial,
        a.version,
        a.work_order,
        a.reason,
    )
    .execute(db)
    .await?;
    Ok(())
}

/// The serial of unit `unit_id`.
pub async fn serial_of(db: impl PgExecutor<'_>, unit_id: i64) -> Result<Option<String>> {
    sqlx::query_scalar!("SELECT serial FROM units WHERE id = $1", unit_id)
        .fetch_optional(db)
        .await
}

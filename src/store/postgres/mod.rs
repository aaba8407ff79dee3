//! The PostgreSQL implementation of [`Store`](super::Store), for the scale path: many API
//! replicas and workers on one database. Migrations from `migrations/postgres/` applied at
//! open (the final schema of the SQLite ones, one table for one table); runtime queries, held
//! to the same contract by the whole API suite run against this backend
//! (`scripts/with-postgres`).
//!
//! Every write transaction first takes one transaction-scoped advisory lock ([`WRITE_LOCK`]):
//! writes are serialised as SQLite's `BEGIN IMMEDIATE` serialises them, so that every
//! read-then-write of the SQLite implementation keeps its meaning here, and the change feed's
//! sequence numbers commit in their order (a reader never skips a row committed late). The
//! work queue's claim is the exception: `FOR UPDATE SKIP LOCKED`, so that workers on many
//! hosts claim without waiting on each other.
//! One file per aggregate, as the traits are; this one holds the pool and what they share.

use super::*;
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::{PgPool, Postgres, Row};
use std::str::FromStr;
use std::time::Duration;

/// The embedded migrations of this backend.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/postgres");

/// The advisory lock every write transaction takes first (an arbitrary constant, "recal" in
/// ASCII): one writer at a time, as on SQLite.
const WRITE_LOCK: i64 = 0x0072_6563_616c;

/// The database clock as a stored time (`Timestamp::stored`'s form), `$secs` seconds on: the
/// lease times, which every process must read from one clock (docs/scale-out.md §1).
macro_rules! db_clock_plus {
    ($secs:literal) => {
        concat!(
            "to_char((clock_timestamp() AT TIME ZONE 'UTC') + make_interval(secs => ",
            $secs,
            "), 'YYYY-MM-DD\"T\"HH24:MI:SS.MS\"Z\"')"
        )
    };
}

// ---- One column list per record (its fields by name, for `query_as`). ----

/// Every [`Flight`] column.
macro_rules! select_flights {
    () => {
        "SELECT f.id, u.serial AS unit_serial, f.aircraft_registration, f.started_at, f.unit_hour_meter_h, f.compensation_version, f.samples_sha256, f.log_sha256, f.log_size_bytes, f.sample_count, f.duration_s, f.sample_kind, f.earth_model, f.status, f.problem_type, f.reason, f.attempts, f.overlaps_flight_id, f.received_at, f.updated_at FROM flights f JOIN units u ON u.id = f.unit_id "
    };
}

/// Every [`CompensationSet`] column (as a [`CompRow`]).
macro_rules! select_sets {
    () => {
        "SELECT c.id, u.serial AS unit_serial, c.version, c.status, c.gyro_x_deg_h, c.gyro_y_deg_h, c.gyro_z_deg_h, c.accel_x_ug, c.accel_y_ug, c.accel_z_ug, c.source, c.method, c.source_flight_id, c.content_sha256, c.proposed_by, c.proposed_at, c.published_by, c.published_at, c.work_order, c.note, c.approval_requested_by, c.approval_requested_by_id, c.approval_requested_at, c.approval_work_order, c.approved_by, c.approved_by_id, c.gates_json, c.superseded_by, c.as_found_json FROM compensation_sets c JOIN units u ON u.id = c.unit_id "
    };
}

/// Every [`Installation`] column.
macro_rules! select_installations {
    () => {
        "SELECT i.id, u.serial AS unit_serial, a.registration AS aircraft_registration, i.position, i.installed_at, i.removed_at FROM installations i JOIN units u ON u.id = i.unit_id JOIN aircraft a ON a.id = i.aircraft_id "
    };
}

/// Every [`Unit`] column.
macro_rules! select_units {
    () => {
        "SELECT id, serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at FROM units "
    };
}

/// Every [`Aircraft`] column.
macro_rules! select_aircraft {
    () => {
        "SELECT id, registration, aircraft_type, created_at FROM aircraft "
    };
}

/// Every [`ApiKey`] column.
macro_rules! select_keys {
    () => {
        "SELECT id, token_sha256, token_prefix, role, unit_serial, name, created_by, created_at, revoked_at, revoked_by FROM api_keys "
    };
}

pub struct PgStore {
    pool: PgPool,
}

impl PgStore {
    /// Connects to the database at `url` (`postgres://…`) and applies the migrations.
    pub async fn open(url: &str) -> StoreResult<Self> {
        let opts = PgConnectOptions::from_str(url)?.application_name("recal");
        let pool = PgPoolOptions::new()
            .max_connections(16)
            .acquire_timeout(Duration::from_secs(10))
            .connect_with(opts)
            .await?;
        MIGRATOR.run(&pool).await?;
        Ok(Self { pool })
    }

    pub fn pool(&self) -> &PgPool {
        &self.pool
    }

    /// A write transaction: begun, and holding the write lock until it ends.
    async fn begin_write(&self) -> StoreResult<sqlx::Transaction<'_, Postgres>> {
        let mut tx = self.pool.begin().await?;
        sqlx::query("SELECT pg_advisory_xact_lock($1)")
            .bind(WRITE_LOCK)
            .execute(&mut *tx)
            .await?;
        Ok(tx)
    }

    async fn flight_by_id(&self, id: &str) -> StoreResult<Option<Flight>> {
        Ok(
            sqlx::query_as(concat!(select_flights!(), "WHERE f.id = $1"))
                .bind(id)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    async fn serial_of(&self, unit_id: i64) -> StoreResult<Serial> {
        sqlx::query_scalar("SELECT serial FROM units WHERE id = $1")
            .bind(unit_id)
            .fetch_optional(&self.pool)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("unit {unit_id}")))
    }
}

/// Rows per multi-row statement (16 parameters a ledger row: far below PostgreSQL's 65 535).
const ROWS_PER_STATEMENT: usize = 500;

/// Appends one entry to the audit trail inside the caller's transaction.
async fn audit(tx: &mut sqlx::PgConnection, a: &Audit<'_>) -> StoreResult<()> {
    sqlx::query(
        "INSERT INTO audit_events (at, actor, action, unit_serial, version, work_order, reason) VALUES ($1, $2, $3, $4, $5, $6, $7)",
    )
    .bind(Timestamp::now())
    .bind(a.actor)
    .bind(a.action)
    .bind(a.unit_serial)
    .bind(a.version)
    .bind(a.work_order)
    .bind(a.reason)
    .execute(tx)
    .await?;
    Ok(())
}

#[async_trait]
impl Store for PgStore {
    async fn ping(&self) -> StoreResult<()> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }
}

// After the column lists: a `macro_rules!` is visible in the modules declared below it.
mod access;
mod changes;
mod compensation;
mod fleet;
mod flights;
pub mod import;
mod registry;
mod signing_keys;

//! The PostgreSQL implementation of [`Store`](super::Store), for the scale path: many API
//! replicas and workers on one database. Migrations from `migrations/postgres/` applied at
//! open (the final schema of the SQLite ones, one table for one table). Every statement of
//! fixed text is a function of `recal_pg_sql` (crates/pg-sql), checked by sqlx at compile time
//! against that schema; this module binds the records' stored forms and maps its rows back
//! ([`rows`]). Statements assembled at run time (the fleet page in each order, multi-row
//! writes) are built here, as on SQLite. The whole API suite holds this backend to the same
//! contract as SQLite's (`scripts/with-postgres`).
//!
//! Every write transaction first takes one transaction-scoped advisory lock ([`WRITE_LOCK`]):
//! writes are serialised as SQLite's `BEGIN IMMEDIATE` serialises them, so that every
//! read-then-write of the SQLite implementation keeps its meaning here, and the change feed's
//! sequence numbers commit in their order (a reader never skips a row committed late). The
//! work queue's claim is the exception: `FOR UPDATE SKIP LOCKED`, so that workers on many
//! hosts claim without waiting on each other.
//! One file per aggregate, as the traits are; this one holds the pool and what they share.

use super::*;
use recal_pg_sql as pg;
use sqlx::postgres::{PgConnectOptions, PgPoolOptions};
use sqlx::{PgPool, Postgres, Row};
use std::str::FromStr;
use std::time::Duration;

/// The embedded migrations of this backend.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations/postgres");

/// The advisory lock every write transaction takes first (an arbitrary constant, "recal" in
/// ASCII): one writer at a time, as on SQLite.
const WRITE_LOCK: i64 = 0x0072_6563_616c;

/// The rows of `recal_pg_sql`, read back as the store's records (a stored text a record's
/// type refuses is `StoreError::Corrupt`, naming the column).
mod rows {
    use super::*;
    use crate::store::text_column::{read, read_opt};

    pub(super) fn flight(r: pg::FlightRow) -> StoreResult<Flight> {
        Ok(Flight {
            unit_serial: read("unit serial", &r.unit_serial)?,
            aircraft_registration: read_opt(
                "aircraft registration",
                r.aircraft_registration.as_deref(),
            )?,
            started_at: read("started_at", &r.started_at)?,
            status: read("flight status", &r.status)?,
            received_at: read("received_at", &r.received_at)?,
            updated_at: read("updated_at", &r.updated_at)?,
            id: r.id,
            unit_hour_meter_h: r.unit_hour_meter_h,
            compensation_version: r.compensation_version,
            samples_sha256: r.samples_sha256,
            log_sha256: r.log_sha256,
            log_size_bytes: r.log_size_bytes,
            sample_count: r.sample_count,
            duration_s: r.duration_s,
            sample_kind: r.sample_kind,
            earth_model: r.earth_model,
            problem_type: r.problem_type,
            reason: r.reason,
            attempts: r.attempts,
            overlaps_flight_id: r.overlaps_flight_id,
        })
    }

    pub(super) fn flights(rows: Vec<pg::FlightRow>) -> StoreResult<Vec<Flight>> {
        rows.into_iter().map(flight).collect()
    }

    pub(super) fn set(r: pg::CompRow) -> StoreResult<CompensationSet> {
        Ok(CompensationSet::from(CompRow {
            unit_serial: read("unit serial", &r.unit_serial)?,
            status: read("set status", &r.status)?,
            source: read("set source", &r.source)?,
            proposed_at: read("proposed_at", &r.proposed_at)?,
            published_at: read_opt("published_at", r.published_at.as_deref())?,
            work_order: read_opt("work order", r.work_order.as_deref())?,
            approval_requested_at: read_opt(
                "approval_requested_at",
                r.approval_requested_at.as_deref(),
            )?,
            approval_work_order: read_opt("approval work order", r.approval_work_order.as_deref())?,
            id: r.id,
            version: r.version,
            gyro_x_deg_h: r.gyro_x_deg_h,
            gyro_y_deg_h: r.gyro_y_deg_h,
            gyro_z_deg_h: r.gyro_z_deg_h,
            accel_x_ug: r.accel_x_ug,
            accel_y_ug: r.accel_y_ug,
            accel_z_ug: r.accel_z_ug,
            method: r.method,
            source_flight_id: r.source_flight_id,
            content_sha256: r.content_sha256,
            proposed_by: r.proposed_by,
            published_by: r.published_by,
            note: r.note,
            approval_requested_by: r.approval_requested_by,
            approval_requested_by_id: r.approval_requested_by_id,
            approved_by: r.approved_by,
            approved_by_id: r.approved_by_id,
            gates_json: r.gates_json,
            superseded_by: r.superseded_by,
            as_found_json: r.as_found_json,
        }))
    }

    pub(super) fn sets(rows: Vec<pg::CompRow>) -> StoreResult<Vec<CompensationSet>> {
        rows.into_iter().map(set).collect()
    }

    pub(super) fn installation(r: pg::InstallationRow) -> StoreResult<Installation> {
        Ok(Installation {
            id: r.id,
            unit_serial: read("unit serial", &r.unit_serial)?,
            aircraft_registration: read("aircraft registration", &r.aircraft_registration)?,
            position: r.position,
            installed_at: read("installed_at", &r.installed_at)?,
            removed_at: read_opt("removed_at", r.removed_at.as_deref())?,
        })
    }

    pub(super) fn installations(rows: Vec<pg::InstallationRow>) -> StoreResult<Vec<Installation>> {
        rows.into_iter().map(installation).collect()
    }

    pub(super) fn unit(r: pg::registry::UnitRow) -> StoreResult<Unit> {
        Ok(Unit {
            id: r.id,
            serial: read("unit serial", &r.serial)?,
            part_number: r.part_number,
            sensor_class: read("sensor class", &r.sensor_class)?,
            limit_gyro_deg_h: r.limit_gyro_deg_h,
            limit_accel_ug: r.limit_accel_ug,
            created_at: read("created_at", &r.created_at)?,
        })
    }

    pub(super) fn units(rows: Vec<pg::registry::UnitRow>) -> StoreResult<Vec<Unit>> {
        rows.into_iter().map(unit).collect()
    }

    pub(super) fn aircraft(r: pg::registry::AircraftRow) -> StoreResult<Aircraft> {
        Ok(Aircraft {
            id: r.id,
            registration: read("aircraft registration", &r.registration)?,
            aircraft_type: r.aircraft_type,
            created_at: read("created_at", &r.created_at)?,
        })
    }

    pub(super) fn key(r: pg::access::KeyRow) -> StoreResult<ApiKey> {
        Ok(ApiKey {
            role: read("key role", &r.role)?,
            unit_serial: read_opt("unit serial", r.unit_serial.as_deref())?,
            created_at: read("created_at", &r.created_at)?,
            revoked_at: read_opt("revoked_at", r.revoked_at.as_deref())?,
            id: r.id,
            token_sha256: r.token_sha256,
            token_prefix: r.token_prefix,
            name: r.name,
            created_by: r.created_by,
            revoked_by: r.revoked_by,
        })
    }

    pub(super) fn keys(rows: Vec<pg::access::KeyRow>) -> StoreResult<Vec<ApiKey>> {
        rows.into_iter().map(key).collect()
    }

    pub(super) fn audit_event(r: pg::access::AuditRow) -> StoreResult<AuditEvent> {
        Ok(AuditEvent {
            id: r.id,
            at: read("audit time", &r.at)?,
            actor: r.actor,
            action: read("audit action", &r.action)?,
            unit_serial: r.unit_serial,
            version: r.version,
            work_order: r.work_order,
            reason: r.reason,
        })
    }

    pub(super) fn session(r: pg::access::SessionRow) -> StoreResult<Session> {
        Ok(Session {
            key_id: r.key_id,
            csrf_token: r.csrf_token,
            expires_at: read("expires_at", &r.expires_at)?,
        })
    }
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
        pg::take_write_lock(&mut *tx, WRITE_LOCK).await?;
        Ok(tx)
    }

    async fn flight_by_id(&self, id: &str) -> StoreResult<Option<Flight>> {
        pg::flights::flight(&self.pool, id)
            .await?
            .map(rows::flight)
            .transpose()
    }

    async fn serial_of(&self, unit_id: i64) -> StoreResult<Serial> {
        let serial = pg::serial_of(&self.pool, unit_id)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("unit {unit_id}")))?;
        crate::store::text_column::read("unit serial", &serial)
    }
}

/// Rows per multi-row statement (16 parameters a ledger row: far below PostgreSQL's 65 535).
const ROWS_PER_STATEMENT: usize = 500;

/// Appends one entry to the audit trail inside the caller's transaction.
async fn audit(tx: &mut sqlx::PgConnection, a: &Audit<'_>) -> StoreResult<()> {
    let at = Timestamp::now().stored();
    let entry = pg::AuditEntry {
        at: &at,
        actor: a.actor,
        action: a.action.as_str(),
        unit_serial: a.unit_serial,
        version: a.version,
        work_order: a.work_order,
        reason: a.reason,
    };
    Ok(pg::audit(tx, &entry).await?)
}

#[async_trait]
impl Store for PgStore {
    async fn ping(&self) -> StoreResult<()> {
        Ok(pg::ping(&self.pool).await?)
    }
}

mod access;
mod changes;
mod compensation;
mod fleet;
mod flights;
pub mod import;
mod registry;
mod signing_keys;

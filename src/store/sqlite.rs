//! The SQLite implementation of [`Store`]: WAL, `synchronous=FULL`, foreign keys, busy
//! timeout; migrations from `migrations/` applied at open; compile-time-checked queries
//! (offline data in `.sqlx/`).

use super::*;
use crate::fleet::alerts::AlertKind;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};
use std::collections::HashMap;
use std::str::FromStr;
use std::time::Duration;

/// The embedded migrations.
pub static MIGRATOR: sqlx::migrate::Migrator = sqlx::migrate!("./migrations");

pub struct SqliteStore {
    pool: SqlitePool,
}

impl SqliteStore {
    /// Opens (creating) the database at `url` and applies the migrations.
    pub async fn open(url: &str) -> StoreResult<Self> {
        let opts = SqliteConnectOptions::from_str(url)?
            .create_if_missing(true)
            .journal_mode(SqliteJournalMode::Wal)
            .synchronous(SqliteSynchronous::Full)
            .foreign_keys(true)
            .busy_timeout(Duration::from_secs(10));
        let pool = SqlitePoolOptions::new()
            .max_connections(8)
            .connect_with(opts)
            .await?;
        MIGRATOR.run(&pool).await?;
        Ok(Self { pool })
    }

    pub fn pool(&self) -> &SqlitePool {
        &self.pool
    }

    /// `PRAGMA integrity_check` (crash tests).
    pub async fn integrity_check(&self) -> StoreResult<String> {
        let row = sqlx::query("PRAGMA integrity_check")
            .fetch_one(&self.pool)
            .await?;
        Ok(row.try_get::<String, _>(0)?)
    }

    /// Which of `hashes` a flight refers to (one scan of the flights: run only for the few
    /// logs whose upload did not settle).
    pub async fn referenced_logs_among(&self, hashes: &[String]) -> StoreResult<Vec<String>> {
        let list = serde_json::to_string(hashes)?;
        Ok(sqlx::query_scalar(
            "SELECT DISTINCT log_sha256 FROM flights WHERE log_sha256 IN (SELECT value FROM json_each(?))",
        )
        .bind(list)
        .fetch_all(&self.pool)
        .await?)
    }

    pub async fn referenced_logs(&self) -> StoreResult<Vec<String>> {
        let rows = sqlx::query!("SELECT DISTINCT log_sha256 FROM flights")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.into_iter().map(|r| r.log_sha256).collect())
    }
}

// Every write transaction starts with `BEGIN IMMEDIATE`: a deferred one that reads first and
// writes later fails at once with SQLITE_BUSY when another connection wrote in between (WAL
// snapshot upgrade; the busy timeout does not apply). Found by `recal demo` under concurrent
// uploads and workers.

/// A unique-constraint violation becomes `Conflict(what)`; anything else stays a database error.
fn conflict_if_unique(e: sqlx::Error, what: impl FnOnce() -> String) -> StoreError {
    match &e {
        sqlx::Error::Database(d) if d.is_unique_violation() => StoreError::Conflict(what()),
        _ => e.into(),
    }
}

// ---- One column list per record: each `select_*!` is `query_as!` of its record with the
// rest of the statement (`WHERE …`, `ORDER BY …`) and its arguments. Times and closed sets
// are read as their types (`AS "col: _"`: the record's field type). ----

/// Every [`Flight`] column.
macro_rules! select_flights {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(Flight, "SELECT f.id, u.serial AS unit_serial, f.aircraft_registration, f.started_at AS \"started_at: _\", f.unit_hour_meter_h, f.compensation_version, f.samples_sha256, f.log_sha256, f.log_size_bytes, f.sample_count, f.duration_s, f.sample_kind, f.earth_model, f.status AS \"status: _\", f.problem_type, f.reason, f.attempts, f.overlaps_flight_id, f.received_at AS \"received_at: _\", f.updated_at AS \"updated_at: _\" FROM flights f JOIN units u ON u.id = f.unit_id " + $rest $(, $arg)*)
    };
}

/// Every [`CompensationSet`] column (as a [`CompRow`]).
macro_rules! select_sets {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(CompRow, "SELECT c.id, u.serial AS unit_serial, c.version, c.status AS \"status: _\", c.gyro_x_deg_h, c.gyro_y_deg_h, c.gyro_z_deg_h, c.accel_x_ug, c.accel_y_ug, c.accel_z_ug, c.source AS \"source: _\", c.method, c.source_flight_id, c.content_sha256, c.proposed_by, c.proposed_at AS \"proposed_at: _\", c.published_by, c.published_at AS \"published_at: _\", c.work_order, c.note, c.approval_requested_by, c.approval_requested_by_id, c.approval_requested_at AS \"approval_requested_at: _\", c.approval_work_order, c.approved_by, c.approved_by_id, c.gates_json FROM compensation_sets c JOIN units u ON u.id = c.unit_id " + $rest $(, $arg)*)
    };
}

/// Every [`Installation`] column.
macro_rules! select_installations {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(Installation, "SELECT i.id, u.serial AS unit_serial, a.registration AS aircraft_registration, i.position, i.installed_at AS \"installed_at: _\", i.removed_at AS \"removed_at: _\" FROM installations i JOIN units u ON u.id = i.unit_id JOIN aircraft a ON a.id = i.aircraft_id " + $rest $(, $arg)*)
    };
}

/// Every [`Unit`] column.
macro_rules! select_units {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(Unit, "SELECT id, serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at AS \"created_at: _\" FROM units " + $rest $(, $arg)*)
    };
}

/// Every [`Aircraft`] column.
macro_rules! select_aircraft {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(Aircraft, "SELECT id, registration, aircraft_type, created_at AS \"created_at: _\" FROM aircraft " + $rest $(, $arg)*)
    };
}

/// Every [`ApiKey`] column.
macro_rules! select_keys {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(ApiKey, "SELECT id, token_sha256, token_prefix, role AS \"role: _\", unit_serial, name, created_by, created_at AS \"created_at: _\", revoked_at AS \"revoked_at: _\", revoked_by FROM api_keys " + $rest $(, $arg)*)
    };
}

macro_rules! summary_columns {
    () => {
        "unit_id, serial, part_number, sensor_class, aircraft_registration, position, last_flight_id, last_flight_at, last_flight_at_ms, alert_mask, sort_worst, sort_forecast_h, forecast_date, published_version, published_at, pending_approvals, abs_bias_0, abs_bias_1, abs_bias_2, abs_bias_3, abs_bias_4, drift_0, drift_1, drift_2, drift_3, drift_4, sensors_json, fleet_revision"
    };
}

macro_rules! alert_columns {
    () => {
        "serial, kind, sensor, unit_id, part_number, sensor_class, aircraft_registration, reason, since, since_ms"
    };
}

/// Rows per multi-row statement (16 parameters a ledger row: far below SQLite's 32 766).
const ROWS_PER_STATEMENT: usize = 100;

macro_rules! ledger_columns {
    () => {
        "at_ms, source, flight_id, reset_id, hours, duration_h, meter_h, core_suspect, input, nis, suspect, step_change, state, filtered, smoothed"
    };
}

macro_rules! unit_fleet_columns {
    () => {
        "unit_id, revision, flights_done, resets, entries, state, last_entry_is_reset, last_suspect, last_core_suspect, last_step_change, last_nis, last_flight_id, last_flight_at, last_flight_hours, last_flight_version, last_flight_has_meter, utilisation_h_per_day"
    };
}

fn ledger_row(r: &sqlx::sqlite::SqliteRow) -> StoreResult<LedgerRow> {
    Ok(LedgerRow {
        at_ms: r.try_get("at_ms")?,
        source: r.try_get("source")?,
        flight_id: r.try_get("flight_id")?,
        reset_id: r.try_get("reset_id")?,
        hours: r.try_get("hours")?,
        duration_h: r.try_get("duration_h")?,
        meter_h: r.try_get("meter_h")?,
        core_suspect: r.try_get("core_suspect")?,
        input: r.try_get("input")?,
        nis: r.try_get("nis")?,
        suspect: r.try_get("suspect")?,
        step_change: r.try_get("step_change")?,
        state: r.try_get("state")?,
        filtered: r.try_get("filtered")?,
        smoothed: r.try_get("smoothed")?,
    })
}

fn unit_fleet_row(r: &sqlx::sqlite::SqliteRow) -> StoreResult<UnitFleetRow> {
    Ok(UnitFleetRow {
        unit_id: r.try_get("unit_id")?,
        revision: r.try_get("revision")?,
        flights_done: r.try_get("flights_done")?,
        resets: r.try_get("resets")?,
        entries: r.try_get("entries")?,
        state: r.try_get("state")?,
        last_entry_is_reset: r.try_get("last_entry_is_reset")?,
        last_suspect: r.try_get("last_suspect")?,
        last_core_suspect: r.try_get("last_core_suspect")?,
        last_step_change: r.try_get("last_step_change")?,
        last_nis: r.try_get("last_nis")?,
        last_flight_id: r.try_get("last_flight_id")?,
        last_flight_at: r.try_get("last_flight_at")?,
        last_flight_hours: r.try_get("last_flight_hours")?,
        last_flight_version: r.try_get("last_flight_version")?,
        last_flight_has_meter: r.try_get("last_flight_has_meter")?,
        utilisation_h_per_day: r.try_get("utilisation_h_per_day")?,
    })
}

/// A fleet write inside the caller's transaction: the revision check first (compare-and-swap:
/// a write computed from a state that another writer has since replaced is refused whole),
/// then the ledger rows and the new state.
async fn apply_fleet(tx: &mut sqlx::SqliteConnection, w: &FleetWrite) -> StoreResult<()> {
    let st = &w.state;
    let current: Option<i64> =
        sqlx::query_scalar("SELECT revision FROM unit_fleet WHERE unit_id = ?")
            .bind(st.unit_id)
            .fetch_optional(&mut *tx)
            .await?;
    if !w.replace_ledger && current != w.expected_revision {
        return Err(StoreError::Conflict(format!(
            "the fleet state of unit {} changed while this flight was fused",
            st.unit_id
        )));
    }
    if w.replace_ledger {
        sqlx::query("DELETE FROM fleet_ledger WHERE unit_id = ?")
            .bind(st.unit_id)
            .execute(&mut *tx)
            .await?;
    }
    for chunk in w.rows.chunks(ROWS_PER_STATEMENT) {
        let mut q = sqlx::QueryBuilder::<sqlx::Sqlite>::new(concat!(
            "INSERT OR REPLACE INTO fleet_ledger (unit_id, ",
            ledger_columns!(),
            ") "
        ));
        q.push_values(chunk, |mut b, r| {
            b.push_bind(st.unit_id)
                .push_bind(r.at_ms)
                .push_bind(r.source.as_str())
                .push_bind(r.flight_id.as_deref())
                .push_bind(r.reset_id)
                .push_bind(r.hours)
                .push_bind(r.duration_h)
                .push_bind(r.meter_h)
                .push_bind(r.core_suspect)
                .push_bind(r.input.as_slice())
                .push_bind(r.nis)
                .push_bind(r.suspect)
                .push_bind(r.step_change)
                .push_bind(r.state.as_deref())
                .push_bind(r.filtered.as_deref())
                .push_bind(r.smoothed.as_slice());
        });
        q.build().execute(&mut *tx).await?;
    }
    // The entries before a new one only change their smoothing: one statement per chunk.
    for chunk in w.smoothed.chunks(ROWS_PER_STATEMENT) {
        let mut q =
            sqlx::QueryBuilder::<sqlx::Sqlite>::new("WITH v (at_ms, source, smoothed) AS (");
        q.push_values(chunk, |mut b, u| {
            b.push_bind(u.at_ms)
                .push_bind(u.source.as_str())
                .push_bind(u.smoothed.as_slice());
        });
        q.push(
            ") UPDATE fleet_ledger SET smoothed = v.smoothed FROM v \
             WHERE fleet_ledger.unit_id = ",
        );
        q.push_bind(st.unit_id);
        q.push(" AND fleet_ledger.at_ms = v.at_ms AND fleet_ledger.source = v.source");
        q.build().execute(&mut *tx).await?;
    }
    let revision = current.unwrap_or(0) + 1;
    sqlx::query(concat!(
        "INSERT OR REPLACE INTO unit_fleet (",
        unit_fleet_columns!(),
        ", updated_at) \
         VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
    ))
    .bind(st.unit_id)
    .bind(revision)
    .bind(st.flights_done)
    .bind(st.resets)
    .bind(st.entries)
    .bind(&st.state)
    .bind(st.last_entry_is_reset)
    .bind(st.last_suspect)
    .bind(st.last_core_suspect)
    .bind(st.last_step_change)
    .bind(st.last_nis)
    .bind(&st.last_flight_id)
    .bind(st.last_flight_at)
    .bind(st.last_flight_hours)
    .bind(st.last_flight_version)
    .bind(st.last_flight_has_meter)
    .bind(st.utilisation_h_per_day)
    .bind(Timestamp::now())
    .execute(&mut *tx)
    .await?;
    Ok(())
}

/// Appends one entry to the audit trail inside the caller's transaction, so that the change
/// and its record commit together or not at all.
/// Inside a change's transaction: version `version` of the unit's sets exists and is in
/// status `wanted`, or the change is refused (`only …` says which sets it applies to).
async fn require_status(
    tx: &mut sqlx::SqliteConnection,
    unit_id: i64,
    version: i64,
    wanted: SetStatus,
    only: &str,
) -> StoreResult<()> {
    let status = sqlx::query_scalar!(
        "SELECT status AS \"status: SetStatus\" FROM compensation_sets WHERE unit_id = ? AND version = ?",
        unit_id,
        version
    )
    .fetch_optional(&mut *tx)
    .await?
    .ok_or_else(|| StoreError::NotFound(format!("compensation version {version}")))?;
    if status != wanted {
        return Err(StoreError::Conflict(format!(
            "version {version} is {status}, {only}"
        )));
    }
    Ok(())
}

/// One entry for the append-only audit trail, as a change writes it inside its transaction.
struct Audit<'a> {
    actor: &'a str,
    action: AuditAction,
    unit_serial: Option<&'a str>,
    version: Option<i64>,
    work_order: Option<&'a str>,
    reason: Option<&'a str>,
}

async fn audit(tx: &mut sqlx::SqliteConnection, a: &Audit<'_>) -> StoreResult<()> {
    let now = Timestamp::now();
    sqlx::query!(
        "INSERT INTO audit_events (at, actor, action, unit_serial, version, work_order, reason) VALUES (?, ?, ?, ?, ?, ?, ?)",
        now,
        a.actor,
        a.action,
        a.unit_serial,
        a.version,
        a.work_order,
        a.reason
    )
    .execute(tx)
    .await?;
    Ok(())
}

#[derive(sqlx::FromRow)]
struct CompRow {
    id: i64,
    unit_serial: String,
    version: i64,
    status: SetStatus,
    gyro_x_deg_h: f64,
    gyro_y_deg_h: f64,
    gyro_z_deg_h: f64,
    accel_x_ug: f64,
    accel_y_ug: f64,
    accel_z_ug: f64,
    source: SetSource,
    method: String,
    source_flight_id: Option<String>,
    content_sha256: String,
    proposed_by: String,
    proposed_at: Timestamp,
    published_by: Option<String>,
    published_at: Option<Timestamp>,
    work_order: Option<String>,
    note: Option<String>,
    approval_requested_by: Option<String>,
    approval_requested_by_id: Option<String>,
    approval_requested_at: Option<Timestamp>,
    approval_work_order: Option<String>,
    approved_by: Option<String>,
    approved_by_id: Option<String>,
    gates_json: Option<String>,
}

impl From<CompRow> for CompensationSet {
    fn from(r: CompRow) -> Self {
        CompensationSet {
            id: r.id,
            unit_serial: r.unit_serial,
            version: r.version,
            status: r.status,
            gyro_deg_h: [r.gyro_x_deg_h, r.gyro_y_deg_h, r.gyro_z_deg_h],
            accel_ug: [r.accel_x_ug, r.accel_y_ug, r.accel_z_ug],
            source: r.source,
            method: r.method,
            source_flight_id: r.source_flight_id,
            content_sha256: r.content_sha256,
            proposed_by: r.proposed_by,
            proposed_at: r.proposed_at,
            published_by: r.published_by,
            published_at: r.published_at,
            work_order: r.work_order,
            note: r.note,
            approval_requested_by: r.approval_requested_by,
            approval_requested_by_id: r.approval_requested_by_id,
            approval_requested_at: r.approval_requested_at,
            approval_work_order: r.approval_work_order,
            approved_by: r.approved_by,
            approved_by_id: r.approved_by_id,
            gates_json: r.gates_json,
        }
    }
}

impl SqliteStore {
    async fn flight_by_id(&self, id: &str) -> StoreResult<Option<Flight>> {
        Ok(select_flights!("WHERE f.id = ?", id)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn serial_of(&self, unit_id: i64) -> StoreResult<String> {
        let r = sqlx::query!("SELECT serial FROM units WHERE id = ?", unit_id)
            .fetch_optional(&self.pool)
            .await?;
        r.map(|r| r.serial)
            .ok_or_else(|| StoreError::NotFound(format!("unit {unit_id}")))
    }
}

#[async_trait]
impl Store for SqliteStore {
    async fn ping(&self) -> StoreResult<()> {
        sqlx::query("SELECT 1").execute(&self.pool).await?;
        Ok(())
    }

    async fn create_aircraft(
        &self,
        registration: &str,
        aircraft_type: &str,
    ) -> StoreResult<Aircraft> {
        let now = Timestamp::now();
        // One statement: the case-insensitive check and the insert cannot be interleaved.
        let r = sqlx::query!(
            "INSERT INTO aircraft (registration, aircraft_type, created_at) \
             SELECT ?1, ?2, ?3 WHERE NOT EXISTS \
               (SELECT 1 FROM aircraft WHERE registration = ?1 COLLATE NOCASE) \
             RETURNING id",
            registration,
            aircraft_type,
            now
        )
        .fetch_optional(&self.pool)
        .await
        .map_err(|e| conflict_if_unique(e, || format!("aircraft {registration} is already registered")))?
        .ok_or_else(|| {
            StoreError::Conflict(format!(
                "aircraft {registration} is already registered (registrations are unique regardless of case)"
            ))
        })?;
        Ok(Aircraft {
            id: r.id,
            registration: registration.into(),
            aircraft_type: aircraft_type.into(),
            created_at: now,
        })
    }

    async fn list_aircraft(&self, after: Option<&str>, limit: i64) -> StoreResult<Vec<Aircraft>> {
        Ok(select_aircraft!(
            "WHERE ?1 IS NULL OR registration > ?1 ORDER BY registration LIMIT ?2",
            after,
            limit
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn get_aircraft(&self, registration: &str) -> StoreResult<Option<Aircraft>> {
        Ok(
            select_aircraft!("WHERE registration = ? COLLATE NOCASE", registration)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    async fn create_unit(&self, u: &NewUnit) -> StoreResult<Unit> {
        let now = Timestamp::now();
        // One statement: the case-insensitive check and the insert cannot be interleaved.
        let r = sqlx::query!(
            "INSERT INTO units (serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at) \
             SELECT ?1, ?2, ?3, ?4, ?5, ?6 WHERE NOT EXISTS \
               (SELECT 1 FROM units WHERE serial = ?1 COLLATE NOCASE) \
             RETURNING id AS \"id!\"",
            u.serial,
            u.part_number,
            u.sensor_class,
            u.limit_gyro_deg_h,
            u.limit_accel_ug,
            now
        )
        .fetch_optional(&self.pool)
        .await
        .map_err(|e| conflict_if_unique(e, || format!("unit {} is already registered", u.serial)))?
        .ok_or_else(|| {
            StoreError::Conflict(format!(
                "unit {} is already registered (serials are unique regardless of case)",
                u.serial
            ))
        })?;
        Ok(Unit {
            id: r.id,
            serial: u.serial.clone(),
            part_number: u.part_number.clone(),
            sensor_class: u.sensor_class.clone(),
            limit_gyro_deg_h: u.limit_gyro_deg_h,
            limit_accel_ug: u.limit_accel_ug,
            created_at: now,
        })
    }

    async fn list_units(&self) -> StoreResult<Vec<Unit>> {
        Ok(select_units!("ORDER BY serial")
            .fetch_all(&self.pool)
            .await?)
    }

    async fn unit_listings(
        &self,
        after: Option<&str>,
        limit: i64,
    ) -> StoreResult<Vec<UnitListing>> {
        let units = select_units!(
            "WHERE ?1 IS NULL OR serial > ?1 ORDER BY serial LIMIT ?2",
            after,
            limit
        )
        .fetch_all(&self.pool)
        .await?;
        let Some(last) = units.last().map(|u| u.serial.clone()) else {
            return Ok(Vec::new());
        };
        // The page is a serial range: its installations and sets are two range reads.
        let mut installed: HashMap<String, Installation> = select_installations!(
            "WHERE (?1 IS NULL OR u.serial > ?1) AND u.serial <= ?2 AND i.removed_at IS NULL",
            after,
            last
        )
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|i| (i.unit_serial.clone(), i))
        .collect();
        let mut published: HashMap<String, CompensationSet> = select_sets!(
            "WHERE (?1 IS NULL OR u.serial > ?1) AND u.serial <= ?2 AND c.status = 'published' \
             AND c.version = (SELECT MAX(p.version) FROM compensation_sets p WHERE p.unit_id = u.id AND p.status = 'published')",
            after,
            last
        )
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| {
            let c = CompensationSet::from(r);
            (c.unit_serial.clone(), c)
        })
        .collect();
        Ok(units
            .into_iter()
            .map(|u| UnitListing {
                installation: installed.remove(&u.serial),
                published: published.remove(&u.serial),
                unit: u,
            })
            .collect())
    }

    async fn get_unit(&self, serial: &str) -> StoreResult<Option<Unit>> {
        Ok(select_units!("WHERE serial = ?", serial)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn current_installation(&self, unit_id: i64) -> StoreResult<Option<Installation>> {
        installation_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn current_installations(&self) -> StoreResult<Vec<Installation>> {
        Ok(select_installations!("WHERE i.removed_at IS NULL")
            .fetch_all(&self.pool)
            .await?)
    }

    async fn installation_history(&self, unit_id: i64) -> StoreResult<Vec<Installation>> {
        Ok(select_installations!(
            "WHERE i.unit_id = ? ORDER BY i.installed_at DESC, i.id DESC",
            unit_id
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn installation_at(
        &self,
        unit_id: i64,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>> {
        Ok(select_installations!(
            "WHERE i.unit_id = ? AND julianday(i.installed_at) <= julianday(?) \
             AND (i.removed_at IS NULL OR julianday(?) < julianday(i.removed_at)) \
             ORDER BY i.installed_at DESC LIMIT 1",
            unit_id,
            at,
            at
        )
        .fetch_optional(&self.pool)
        .await?)
    }

    async fn install(
        &self,
        unit_id: i64,
        target: Option<(i64, i64)>,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let began = sqlx::query!(
            "SELECT installed_at AS \"installed_at: Timestamp\" FROM installations WHERE unit_id = ? AND removed_at IS NULL \
             AND julianday(?) < julianday(installed_at)",
            unit_id,
            at
        )
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(b) = began {
            return Err(StoreError::Conflict(format!(
                "the unit's current installation began at {}, after {at}: an installation history does not overlap",
                b.installed_at
            )));
        }
        sqlx::query!(
            "UPDATE installations SET removed_at = ? WHERE unit_id = ? AND removed_at IS NULL",
            at,
            unit_id
        )
        .execute(&mut *tx)
        .await?;
        if let Some((aircraft_id, position)) = target {
            // Another unit in that position at or after `at` (now, or removed since).
            let held = sqlx::query!(
                "SELECT u.serial, i.removed_at AS \"removed_at: Timestamp\" FROM installations i JOIN units u ON u.id = i.unit_id \
                 WHERE i.aircraft_id = ? AND i.position = ? AND i.unit_id != ? \
                 AND (i.removed_at IS NULL OR julianday(?) < julianday(i.removed_at)) LIMIT 1",
                aircraft_id,
                position,
                unit_id,
                at
            )
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(h) = held {
                return Err(StoreError::Conflict(match h.removed_at {
                    None => format!(
                        "position {position} of that aircraft holds unit `{}`",
                        h.serial
                    ),
                    Some(r) => format!(
                        "position {position} of that aircraft held unit `{}` until {r}, after {at}",
                        h.serial
                    ),
                }));
            }
            sqlx::query!(
                "INSERT INTO installations (unit_id, aircraft_id, position, installed_at) VALUES (?, ?, ?, ?)",
                unit_id,
                aircraft_id,
                position,
                at
            )
            .execute(&mut *tx)
            .await
            .map_err(|e| conflict_if_unique(e, || format!("position {position} of that aircraft holds another unit")))?;
        }
        tx.commit().await?;
        self.current_installation(unit_id).await
    }

    async fn insert_flight(&self, f: &NewFlight) -> StoreResult<Inserted> {
        let id = uuid::Uuid::now_v7().to_string();
        let now = Timestamp::now();
        let end_s = f.duration_s;
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        // A different log of the same unit whose time span overlaps this one is flagged.
        let overlap = sqlx::query!(
            "SELECT id FROM flights WHERE unit_id = ? AND samples_sha256 != ? \
             AND julianday(started_at) < julianday(?) + (? / 86400.0) \
             AND julianday(?) < julianday(started_at) + (duration_s / 86400.0) LIMIT 1",
            f.unit_id,
            f.samples_sha256,
            f.started_at,
            end_s,
            f.started_at
        )
        .fetch_optional(&mut *tx)
        .await?
        .map(|r| r.id);
        let inserted = sqlx::query!(
            "INSERT INTO flights (id, unit_id, aircraft_registration, started_at, unit_hour_meter_h, compensation_version, \
             samples_sha256, log_sha256, log_size_bytes, sample_count, duration_s, sample_kind, earth_model, status, \
             attempts, overlaps_flight_id, received_at, updated_at) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'queued', 0, ?, ?, ?) \
             ON CONFLICT (unit_id, started_at, samples_sha256) DO NOTHING",
            id,
            f.unit_id,
            f.aircraft_registration,
            f.started_at,
            f.unit_hour_meter_h,
            f.compensation_version,
            f.samples_sha256,
            f.log_sha256,
            f.log_size_bytes,
            f.sample_count,
            f.duration_s,
            f.sample_kind,
            f.earth_model,
            overlap,
            now,
            now
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        crate::crash::point("before-commit");
        tx.commit().await?;
        crate::crash::point("after-commit");
        if inserted == 1 {
            let row = self.flight_by_id(&id).await?;
            return row
                .map(Inserted::New)
                .ok_or_else(|| StoreError::Corrupt("flight vanished".into()));
        }
        let existing = sqlx::query!(
            "SELECT id FROM flights WHERE unit_id = ? AND started_at = ? AND samples_sha256 = ?",
            f.unit_id,
            f.started_at,
            f.samples_sha256
        )
        .fetch_one(&self.pool)
        .await?;
        let row = self.flight_by_id(&existing.id).await?;
        row.map(Inserted::Existing)
            .ok_or_else(|| StoreError::Corrupt("flight vanished".into()))
    }

    async fn get_flight(&self, id: &str) -> StoreResult<Option<Flight>> {
        self.flight_by_id(id).await
    }

    async fn list_flights(
        &self,
        unit_id: i64,
        limit: i64,
        before: Option<(Timestamp, String)>,
    ) -> StoreResult<Vec<Flight>> {
        let rows = match before {
            None => {
                select_flights!(
                    "WHERE f.unit_id = ? ORDER BY f.started_at DESC, f.id DESC LIMIT ?",
                    unit_id,
                    limit
                )
                .fetch_all(&self.pool)
                .await?
            }
            Some((started_at, id)) => {
                select_flights!(
                    "WHERE f.unit_id = ? AND (f.started_at < ? OR (f.started_at = ? AND f.id < ?)) ORDER BY f.started_at DESC, f.id DESC LIMIT ?",
                    unit_id,
                    started_at,
                    started_at,
                    id,
                    limit
                )
                .fetch_all(&self.pool)
                .await?
            }
        };
        Ok(rows)
    }

    async fn estimate(&self, flight_id: &str) -> StoreResult<Option<crate::wire::EstimateJson>> {
        let r = sqlx::query!("SELECT form FROM estimates WHERE flight_id = ?", flight_id)
            .fetch_optional(&self.pool)
            .await?;
        r.map(|r| {
            estimate_form::decode(&r.form)
                .map_err(|e| StoreError::Corrupt(format!("flight {flight_id}: {e}")))
        })
        .transpose()
    }

    async fn upgrade_estimate_forms(
        &self,
        after: i64,
        batch: i64,
    ) -> StoreResult<(usize, usize, Option<i64>)> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let rows = sqlx::query!(
            "SELECT id AS \"id!\", form FROM estimates WHERE substr(form, 1, 1) = X'00' AND id > ? ORDER BY id LIMIT ?",
            after,
            batch
        )
        .fetch_all(&mut *tx)
        .await?;
        let (mut rewritten, mut unreadable) = (0, 0);
        for r in &rows {
            match estimate_form::decode(&r.form) {
                Ok(e) => {
                    let form = estimate_form::encode(&e).map_err(form_failed)?;
                    sqlx::query!("UPDATE estimates SET form = ? WHERE id = ?", form, r.id)
                        .execute(&mut *tx)
                        .await?;
                    rewritten += 1;
                }
                Err(err) => {
                    tracing::warn!(estimate = r.id, error = %err, "stored estimate unreadable: left in its legacy form");
                    unreadable += 1;
                }
            }
        }
        tx.commit().await?;
        Ok((rewritten, unreadable, rows.last().map(|r| r.id)))
    }

    async fn queue_depth(&self) -> StoreResult<i64> {
        let r = sqlx::query!(
            "SELECT COALESCE(SUM(n), 0) AS \"n!: i64\" FROM flight_counts WHERE status IN ('queued', 'processing')"
        )
        .fetch_one(&self.pool)
        .await?;
        Ok(r.n)
    }

    async fn status_counts(&self) -> StoreResult<Vec<(String, i64)>> {
        let rows =
            sqlx::query!("SELECT status, SUM(n) AS \"n!: i64\" FROM flight_counts GROUP BY status")
                .fetch_all(&self.pool)
                .await?;
        Ok(rows.into_iter().map(|r| (r.status, r.n)).collect())
    }

    async fn requeue_processing(&self) -> StoreResult<u64> {
        let now = Timestamp::now();
        let r = sqlx::query!(
            "UPDATE flights SET status = 'queued', updated_at = ? WHERE status = 'processing'",
            now
        )
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }

    async fn claim_next(&self) -> StoreResult<Option<Flight>> {
        let now = Timestamp::now();
        let claimed = sqlx::query!(
            "UPDATE flights SET status = 'processing', updated_at = ? \
             WHERE id = (SELECT id FROM flights WHERE status = 'queued' ORDER BY received_at, id LIMIT 1) \
             AND status = 'queued' RETURNING id",
            now
        )
        .fetch_optional(&self.pool)
        .await?;
        match claimed {
            Some(r) => self.flight_by_id(&r.id).await,
            None => Ok(None),
        }
    }

    async fn finish_done(
        &self,
        flight_id: &str,
        e: &NewEstimate,
        fleet: Option<&FleetWrite>,
        summary: Option<&SummaryJob<'_>>,
    ) -> StoreResult<()> {
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        if let Some(w) = fleet {
            apply_fleet(&mut tx, w).await?;
        }
        let form = estimate_form::encode(&e.estimate).map_err(form_failed)?;
        let verdict = &e.estimate.quality.verdict;
        sqlx::query!(
            "INSERT INTO estimates (flight_id, verdict, form, created_at) VALUES (?, ?, ?, ?) \
             ON CONFLICT (flight_id) DO NOTHING",
            flight_id,
            verdict,
            form,
            now
        )
        .execute(&mut *tx)
        .await?;
        sqlx::query("INSERT OR REPLACE INTO flight_tracks (flight_id, points) VALUES (?, ?)")
            .bind(flight_id)
            .bind(encode_track(&e.ground_track_deg))
            .execute(&mut *tx)
            .await?;
        sqlx::query!(
            "UPDATE flights SET status = 'done', problem_type = NULL, reason = NULL, updated_at = ? WHERE id = ?",
            now,
            flight_id
        )
        .execute(&mut *tx)
        .await?;
        if let Some(job) = summary {
            apply_summary(&mut tx, job).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    async fn ground_track(&self, flight_id: &str) -> StoreResult<Option<Vec<[f64; 2]>>> {
        let blob: Option<Vec<u8>> =
            sqlx::query_scalar("SELECT points FROM flight_tracks WHERE flight_id = ?")
                .bind(flight_id)
                .fetch_optional(&self.pool)
                .await?;
        blob.as_deref().map(decode_track).transpose()
    }

    async fn import_estimated(
        &self,
        flights: &[(NewFlight, NewEstimate)],
    ) -> StoreResult<Vec<String>> {
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let ids: Vec<String> = flights
            .iter()
            .map(|_| uuid::Uuid::now_v7().to_string())
            .collect();
        // Multi-row statements: a statement is a round trip to sqlx's SQLite thread, which
        // costs more than the rows it carries.
        for (chunk, chunk_ids) in flights
            .chunks(ROWS_PER_STATEMENT)
            .zip(ids.chunks(ROWS_PER_STATEMENT))
        {
            let rows: Vec<_> = chunk.iter().zip(chunk_ids).collect();
            let mut q = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO flights (id, unit_id, aircraft_registration, started_at, unit_hour_meter_h, compensation_version, \
                 samples_sha256, log_sha256, log_size_bytes, sample_count, duration_s, sample_kind, earth_model, status, \
                 attempts, received_at, updated_at) ",
            );
            q.push_values(&rows, |mut b, ((f, _), id)| {
                b.push_bind(id.as_str())
                    .push_bind(f.unit_id)
                    .push_bind(f.aircraft_registration.as_deref())
                    .push_bind(f.started_at)
                    .push_bind(f.unit_hour_meter_h)
                    .push_bind(f.compensation_version)
                    .push_bind(f.samples_sha256.as_str())
                    .push_bind(f.log_sha256.as_str())
                    .push_bind(f.log_size_bytes)
                    .push_bind(f.sample_count)
                    .push_bind(f.duration_s)
                    .push_bind(f.sample_kind.as_str())
                    .push_bind(f.earth_model.as_str())
                    .push_bind(FlightStatus::Done)
                    .push_bind(0_i64)
                    .push_bind(now)
                    .push_bind(now);
            });
            q.build().execute(&mut *tx).await.map_err(|err| {
                conflict_if_unique(err, || {
                    format!(
                        "a flight among those from {} exists",
                        chunk
                            .first()
                            .map_or(String::new(), |(f, _)| f.started_at.to_string())
                    )
                })
            })?;
            let mut q = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO estimates (flight_id, verdict, form, created_at) ",
            );
            let forms = rows
                .iter()
                .map(|((_, e), _)| estimate_form::encode(&e.estimate).map_err(form_failed))
                .collect::<StoreResult<Vec<_>>>()?;
            q.push_values(rows.iter().zip(forms), |mut b, (((_, e), id), form)| {
                b.push_bind(id.as_str())
                    .push_bind(e.estimate.quality.verdict.as_str())
                    .push_bind(form)
                    .push_bind(now);
            });
            q.build().execute(&mut *tx).await?;
            let mut q = sqlx::QueryBuilder::<sqlx::Sqlite>::new(
                "INSERT INTO flight_tracks (flight_id, points) ",
            );
            q.push_values(&rows, |mut b, ((_, e), id)| {
                b.push_bind(id.as_str())
                    .push_bind(encode_track(&e.ground_track_deg));
            });
            q.build().execute(&mut *tx).await?;
        }
        tx.commit().await?;
        Ok(ids)
    }

    async fn write_summaries(&self, rows: &[(UnitSummaryRow, Vec<AlertRow>)]) -> StoreResult<()> {
        self.write_summary_rows(rows).await
    }

    async fn unit_alerts(&self, serial: Option<&str>) -> StoreResult<Vec<AlertRow>> {
        self.unit_alert_rows(serial).await
    }

    async fn alerts_of_units(&self, serials: &[&str]) -> StoreResult<Vec<AlertRow>> {
        let ids = serde_json::to_string(serials)?;
        let rows = sqlx::query(concat!(
            "SELECT ",
            alert_columns!(),
            " FROM unit_alerts WHERE serial IN (SELECT value FROM json_each(?)) ORDER BY serial, kind, sensor"
        ))
        .bind(ids)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(alert_row).collect()
    }

    async fn summaries_page(
        &self,
        filter: &FleetFilter,
        sort: UnitSort,
        after: Option<UnitKey>,
        limit: i64,
    ) -> StoreResult<Vec<UnitSummaryRow>> {
        self.summary_rows_page(filter, sort, after, limit).await
    }

    async fn alerts_page(
        &self,
        filter: &FleetFilter,
        sort: AlertSort,
        after: Option<AlertKey>,
        limit: i64,
    ) -> StoreResult<Vec<AlertRow>> {
        self.alert_rows_page(filter, sort, after, limit).await
    }

    async fn alert_counts(&self, filter: &FleetFilter) -> StoreResult<Vec<(String, i64)>> {
        self.alert_count_rows(filter).await
    }

    async fn summary_figures(&self) -> StoreResult<Vec<SummaryFigures>> {
        self.summary_figure_rows().await
    }

    async fn summary_generation(&self) -> StoreResult<i64> {
        Ok(
            sqlx::query_scalar("SELECT n FROM summary_generation WHERE id = 1")
                .fetch_one(&self.pool)
                .await?,
        )
    }

    async fn pending_approvals(&self, unit_id: Option<i64>) -> StoreResult<Vec<(i64, i64)>> {
        pending_approvals_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn write_fleet(
        &self,
        fleet: &FleetWrite,
        summary: Option<&SummaryJob<'_>>,
    ) -> StoreResult<()> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        apply_fleet(&mut tx, fleet).await?;
        if let Some(job) = summary {
            apply_summary(&mut tx, job).await?;
        }
        tx.commit().await?;
        Ok(())
    }

    async fn refresh_summary(&self, job: &SummaryJob<'_>) -> StoreResult<()> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        apply_summary(&mut tx, job).await?;
        tx.commit().await?;
        Ok(())
    }

    async fn fleet_state(&self, unit_id: i64) -> StoreResult<Option<UnitFleetRow>> {
        fleet_state_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn all_fleet_states(&self) -> StoreResult<Vec<UnitFleetRow>> {
        let rows = sqlx::query(concat!(
            "SELECT ",
            unit_fleet_columns!(),
            " FROM unit_fleet ORDER BY unit_id"
        ))
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(unit_fleet_row).collect()
    }

    async fn ledger_around(
        &self,
        unit_id: i64,
        (at_ms, source): (i64, &str),
        n: i64,
    ) -> StoreResult<(Vec<LedgerRow>, Vec<LedgerRow>)> {
        let mut before = sqlx::query(concat!("SELECT ", ledger_columns!(), " FROM fleet_ledger \
             WHERE unit_id = ? AND (at_ms, source) < (?, ?) ORDER BY at_ms DESC, source DESC LIMIT ?"))
        .bind(unit_id)
        .bind(at_ms)
        .bind(source)
        .bind(n)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(ledger_row)
        .collect::<StoreResult<Vec<_>>>()?;
        before.reverse();
        if let Some(first) = before.first().filter(|r| r.state.is_none()) {
            // The states between checkpoints are replayed: read back to the one before.
            let mut gap = sqlx::query(concat!("SELECT ", ledger_columns!(), " FROM fleet_ledger \
                 WHERE unit_id = ? AND (at_ms, source) < (?, ?) AND (at_ms, source) >= \
                 (SELECT at_ms, source FROM fleet_ledger WHERE unit_id = ? AND (at_ms, source) < (?, ?) \
                  AND state IS NOT NULL ORDER BY at_ms DESC, source DESC LIMIT 1) \
                 ORDER BY at_ms, source"))
            .bind(unit_id)
            .bind(first.at_ms)
            .bind(&first.source)
            .bind(unit_id)
            .bind(first.at_ms)
            .bind(&first.source)
            .fetch_all(&self.pool)
            .await?
            .iter()
            .map(ledger_row)
            .collect::<StoreResult<Vec<_>>>()?;
            gap.append(&mut before);
            before = gap;
        }
        let after = sqlx::query(concat!(
            "SELECT ",
            ledger_columns!(),
            " FROM fleet_ledger \
             WHERE unit_id = ? AND (at_ms, source) >= (?, ?) ORDER BY at_ms, source"
        ))
        .bind(unit_id)
        .bind(at_ms)
        .bind(source)
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(ledger_row)
        .collect::<StoreResult<Vec<_>>>()?;
        Ok((before, after))
    }

    async fn ledger(
        &self,
        unit_id: i64,
        from_ms: Option<i64>,
        to_ms: Option<i64>,
    ) -> StoreResult<Vec<LedgerRow>> {
        // The take-off time is the entry's own `at_ms`: no join, one range scan.
        sqlx::query(concat!(
            "SELECT ",
            ledger_columns!(),
            " FROM fleet_ledger \
             WHERE unit_id = ? AND at_ms >= ? AND at_ms < ? ORDER BY at_ms, source"
        ))
        .bind(unit_id)
        .bind(from_ms.unwrap_or(i64::MIN))
        .bind(to_ms.unwrap_or(i64::MAX))
        .fetch_all(&self.pool)
        .await?
        .iter()
        .map(ledger_row)
        .collect()
    }

    async fn ledger_flight_times(
        &self,
        unit_id: i64,
        from_ms: i64,
        (at_ms, source): (i64, &str),
    ) -> StoreResult<Vec<(i64, f64, f64)>> {
        let rows = sqlx::query(
            "SELECT at_ms, hours, duration_h FROM fleet_ledger \
             WHERE unit_id = ? AND at_ms >= ? AND (at_ms, source) < (?, ?) AND flight_id IS NOT NULL \
             ORDER BY at_ms, source",
        )
        .bind(unit_id)
        .bind(from_ms)
        .bind(at_ms)
        .bind(source)
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok((
                    r.try_get("at_ms")?,
                    r.try_get("hours")?,
                    r.try_get("duration_h")?,
                ))
            })
            .collect()
    }

    async fn fleet_watermarks(&self) -> StoreResult<Vec<FleetWatermark>> {
        let rows = sqlx::query(
            "SELECT u.id AS unit_id, \
             COALESCE((SELECT c.n FROM flight_counts c WHERE c.status = 'done' AND c.unit_id = u.id), 0) AS done, \
             (SELECT COUNT(*) FROM reset_events r WHERE r.unit_id = u.id) AS resets, \
             s.flights_done AS stored_done, s.resets AS stored_resets \
             FROM units u LEFT JOIN unit_fleet s ON s.unit_id = u.id ORDER BY u.id",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let stored_done: Option<i64> = r.try_get("stored_done")?;
                let stored_resets: Option<i64> = r.try_get("stored_resets")?;
                Ok(FleetWatermark {
                    unit_id: r.try_get("unit_id")?,
                    flights_done: r.try_get("done")?,
                    resets: r.try_get("resets")?,
                    stored: stored_done.zip(stored_resets),
                })
            })
            .collect()
    }

    async fn finish_rejected(
        &self,
        flight_id: &str,
        problem_type: &str,
        reason: &str,
    ) -> StoreResult<()> {
        let now = Timestamp::now();
        sqlx::query!(
            "UPDATE flights SET status = 'rejected', problem_type = ?, reason = ?, updated_at = ? WHERE id = ?",
            problem_type,
            reason,
            now,
            flight_id
        )
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    async fn record_failure(
        &self,
        flight_id: &str,
        reason: &str,
        max_attempts: i64,
    ) -> StoreResult<FlightStatus> {
        let now = Timestamp::now();
        let r = sqlx::query!(
            "UPDATE flights SET attempts = attempts + 1, reason = ?, updated_at = ?, \
             status = CASE WHEN attempts + 1 >= ? THEN 'failed' ELSE 'queued' END \
             WHERE id = ? RETURNING status AS \"status: FlightStatus\"",
            reason,
            now,
            max_attempts,
            flight_id
        )
        .fetch_one(&self.pool)
        .await?;
        Ok(r.status)
    }

    async fn unit_estimates(&self, unit_id: i64) -> StoreResult<Vec<(Flight, Vec<u8>)>> {
        // One snapshot: the flights and their forms as of the same instant.
        let mut tx = self.pool.begin().await?;
        let flights = select_flights!(
            "WHERE f.unit_id = ? AND f.status = 'done' ORDER BY f.started_at, f.id",
            unit_id
        )
        .fetch_all(&mut *tx)
        .await?;
        let mut forms: HashMap<String, Vec<u8>> = sqlx::query!(
            "SELECT e.flight_id, e.form FROM estimates e JOIN flights f ON f.id = e.flight_id \
             WHERE f.unit_id = ? AND f.status = 'done'",
            unit_id
        )
        .fetch_all(&mut *tx)
        .await?
        .into_iter()
        .map(|r| (r.flight_id, r.form))
        .collect();
        tx.commit().await?;
        // A done flight always has its estimate (one transaction writes both); one without
        // is skipped, as the inner join of one statement would.
        Ok(flights
            .into_iter()
            .filter_map(|f| forms.remove(&f.id).map(|form| (f, form)))
            .collect())
    }

    async fn add_reset_event(
        &self,
        unit_id: i64,
        kind: &str,
        occurred_at: Timestamp,
        note: Option<&str>,
        by: &str,
        work_order: &str,
    ) -> StoreResult<ResetEvent> {
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let r = sqlx::query!(
            "INSERT INTO reset_events (unit_id, kind, occurred_at, note, created_by, created_at) VALUES (?, ?, ?, ?, ?, ?) RETURNING id AS \"id!\"",
            unit_id,
            kind,
            occurred_at,
            note,
            by,
            now
        )
        .fetch_one(&mut *tx)
        .await?;
        let reason = match note {
            Some(n) => format!("{kind} at {occurred_at}: {n}"),
            None => format!("{kind} at {occurred_at}"),
        };
        audit(
            &mut tx,
            &Audit {
                actor: by,
                action: AuditAction::Reset,
                unit_serial: Some(&serial),
                version: None,
                work_order: Some(work_order),
                reason: Some(&reason),
            },
        )
        .await?;
        tx.commit().await?;
        Ok(ResetEvent {
            id: r.id,
            unit_serial: serial,
            kind: kind.into(),
            occurred_at,
            note: note.map(Into::into),
            created_by: by.into(),
            created_at: now,
        })
    }

    async fn reset_events(&self, unit_id: i64) -> StoreResult<Vec<ResetEvent>> {
        Ok(sqlx::query_as!(
            ResetEvent,
            "SELECT r.id, u.serial AS unit_serial, r.kind, r.occurred_at AS \"occurred_at: _\", r.note, r.created_by, r.created_at AS \"created_at: _\" \
             FROM reset_events r JOIN units u ON u.id = r.unit_id WHERE r.unit_id = ? ORDER BY r.occurred_at, r.id",
            unit_id
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn propose_compensation(&self, c: &NewCompensation) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(c.unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let next = sqlx::query!(
            "SELECT COALESCE(MAX(version), 0) + 1 AS v FROM compensation_sets WHERE unit_id = ?",
            c.unit_id
        )
        .fetch_one(&mut *tx)
        .await?
        .v;
        let hash = compensation_sha256(&serial, next, &c.gyro_deg_h, &c.accel_ug);
        sqlx::query!(
            "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
             accel_x_ug, accel_y_ug, accel_z_ug, source, method, source_flight_id, content_sha256, proposed_by, proposed_at, note) \
             VALUES (?, ?, 'proposed', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            c.unit_id,
            next,
            c.gyro_deg_h[0],
            c.gyro_deg_h[1],
            c.gyro_deg_h[2],
            c.accel_ug[0],
            c.accel_ug[1],
            c.accel_ug[2],
            c.source,
            c.method,
            c.source_flight_id,
            hash,
            c.proposed_by,
            now,
            c.note
        )
        .execute(&mut *tx)
        .await?;
        let reason = format!(
            "{} ({}){}",
            c.source,
            c.method,
            c.note
                .as_deref()
                .map(|n| format!(": {n}"))
                .unwrap_or_default()
        );
        audit(
            &mut tx,
            &Audit {
                actor: &c.proposed_by,
                action: AuditAction::Propose,
                unit_serial: Some(&serial),
                version: Some(next),
                work_order: None,
                reason: Some(&reason),
            },
        )
        .await?;
        tx.commit().await?;
        self.compensation_version(c.unit_id, next)
            .await?
            .ok_or_else(|| StoreError::Corrupt("proposal vanished".into()))
    }

    async fn publish_compensation(
        &self,
        unit_id: i64,
        version: i64,
        p: &Publication<'_>,
    ) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        require_status(
            &mut tx,
            unit_id,
            version,
            SetStatus::Proposed,
            "only a proposed set can be published",
        )
        .await?;
        let newest = sqlx::query!(
            "SELECT COALESCE(MAX(version), 0) AS v FROM compensation_sets WHERE unit_id = ? AND status IN ('published', 'superseded', 'revoked')",
            unit_id
        )
        .fetch_one(&mut *tx)
        .await?
        .v;
        if newest > version {
            return Err(StoreError::Conflict(format!(
                "version {version} is older than the already published version {newest}; versions only grow"
            )));
        }
        sqlx::query!(
            "UPDATE compensation_sets SET status = 'superseded' WHERE unit_id = ? AND status = 'published'",
            unit_id
        )
        .execute(&mut *tx)
        .await?;
        let (approver_name, approver_id) = p.approved_by.map(|a| (a.name, a.id)).unzip();
        // The four-eyes rule once more inside the transaction: an approver is never the
        // person who asked (compared by identity; by name for a request older than ids).
        let done = sqlx::query!(
            "UPDATE compensation_sets SET status = 'published', published_by = ?1, published_at = ?2, work_order = ?3, approved_by = ?4, approved_by_id = ?5 \
             WHERE unit_id = ?6 AND version = ?7 \
               AND (?5 IS NULL OR (approval_requested_by_id IS NOT NULL AND approval_requested_by_id <> ?5) \
                    OR (approval_requested_by_id IS NULL AND approval_requested_by IS NOT ?4))",
            p.by,
            now,
            p.work_order,
            approver_name,
            approver_id,
            unit_id,
            version
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if done == 0 {
            return Err(StoreError::Conflict(format!(
                "version {version} was requested by its approver: a second person must approve it"
            )));
        }
        if let Some(approver) = approver_name {
            let reason = format!("second person for the publish requested by {}", p.by);
            audit(
                &mut tx,
                &Audit {
                    actor: approver,
                    action: AuditAction::Approve,
                    unit_serial: Some(&serial),
                    version: Some(version),
                    work_order: Some(p.work_order),
                    reason: Some(&reason),
                },
            )
            .await?;
        }
        audit(
            &mut tx,
            &Audit {
                actor: p.by,
                action: AuditAction::Publish,
                unit_serial: Some(&serial),
                version: Some(version),
                work_order: Some(p.work_order),
                reason: None,
            },
        )
        .await?;
        tx.commit().await?;
        self.compensation_version(unit_id, version)
            .await?
            .ok_or_else(|| StoreError::Corrupt("published set vanished".into()))
    }

    async fn request_approval(
        &self,
        unit_id: i64,
        version: i64,
        by: Person<'_>,
        work_order: &str,
        reason: &str,
    ) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let done = sqlx::query!(
            "UPDATE compensation_sets SET approval_requested_by = ?, approval_requested_by_id = ?, approval_requested_at = ?, approval_work_order = ? \
             WHERE unit_id = ? AND version = ? AND status = 'proposed'",
            by.name,
            by.id,
            now,
            work_order,
            unit_id,
            version
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if done == 0 {
            return Err(StoreError::Conflict(format!(
                "version {version} is not a proposal that can be published"
            )));
        }
        audit(
            &mut tx,
            &Audit {
                actor: by.name,
                action: AuditAction::RequestApproval,
                unit_serial: Some(&serial),
                version: Some(version),
                work_order: Some(work_order),
                reason: Some(reason),
            },
        )
        .await?;
        tx.commit().await?;
        self.compensation_version(unit_id, version)
            .await?
            .ok_or_else(|| StoreError::Corrupt("proposal vanished".into()))
    }

    async fn set_gates(&self, unit_id: i64, version: i64, gates_json: &str) -> StoreResult<()> {
        sqlx::query!(
            "UPDATE compensation_sets SET gates_json = ? WHERE unit_id = ? AND version = ?",
            gates_json,
            unit_id,
            version
        )
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    async fn revoke_compensation(
        &self,
        unit_id: i64,
        version: i64,
        by: &str,
        work_order: &str,
        reason: &str,
    ) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        require_status(
            &mut tx,
            unit_id,
            version,
            SetStatus::Published,
            "only the published set can be revoked",
        )
        .await?;
        // The previous good values: the newest set published before this one, else zeros.
        let prev = sqlx::query!(
            "SELECT gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, accel_x_ug, accel_y_ug, accel_z_ug, version FROM compensation_sets \
             WHERE unit_id = ? AND version < ? AND status = 'superseded' ORDER BY version DESC LIMIT 1",
            unit_id,
            version
        )
        .fetch_optional(&mut *tx)
        .await?;
        let (g, a, from) = match prev {
            Some(p) => (
                [p.gyro_x_deg_h, p.gyro_y_deg_h, p.gyro_z_deg_h],
                [p.accel_x_ug, p.accel_y_ug, p.accel_z_ug],
                format!("values of version {}", p.version),
            ),
            None => (
                [0.0; 3],
                [0.0; 3],
                "zero (no earlier published set)".to_string(),
            ),
        };
        let next = sqlx::query!(
            "SELECT COALESCE(MAX(version), 0) + 1 AS v FROM compensation_sets WHERE unit_id = ?",
            unit_id
        )
        .fetch_one(&mut *tx)
        .await?
        .v;
        sqlx::query!(
            "UPDATE compensation_sets SET status = 'revoked' WHERE unit_id = ? AND version = ?",
            unit_id,
            version
        )
        .execute(&mut *tx)
        .await?;
        let hash = compensation_sha256(&serial, next, &g, &a);
        let note = format!("revokes version {version}: {reason}; {from}");
        let source = "revoke".to_string();
        let method = "previous-good".to_string();
        sqlx::query!(
            "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
             accel_x_ug, accel_y_ug, accel_z_ug, source, method, content_sha256, proposed_by, proposed_at, \
             published_by, published_at, work_order, note) \
             VALUES (?, ?, 'published', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            unit_id,
            next,
            g[0],
            g[1],
            g[2],
            a[0],
            a[1],
            a[2],
            source,
            method,
            hash,
            by,
            now,
            by,
            now,
            work_order,
            note
        )
        .execute(&mut *tx)
        .await?;
        audit(
            &mut tx,
            &Audit {
                actor: by,
                action: AuditAction::Revoke,
                unit_serial: Some(&serial),
                version: Some(version),
                work_order: Some(work_order),
                reason: Some(reason),
            },
        )
        .await?;
        let why = format!("previous good values after revoking version {version}");
        audit(
            &mut tx,
            &Audit {
                actor: by,
                action: AuditAction::Publish,
                unit_serial: Some(&serial),
                version: Some(next),
                work_order: Some(work_order),
                reason: Some(&why),
            },
        )
        .await?;
        tx.commit().await?;
        self.compensation_version(unit_id, next)
            .await?
            .ok_or_else(|| StoreError::Corrupt("revocation vanished".into()))
    }

    async fn compensation_history(
        &self,
        unit_id: i64,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<CompensationSet>> {
        let rows = select_sets!("WHERE c.unit_id = ?1 AND (?2 IS NULL OR c.version < ?2) ORDER BY c.version DESC LIMIT ?3", unit_id, before, limit)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.into_iter().map(CompensationSet::from).collect())
    }

    async fn compensation_version(
        &self,
        unit_id: i64,
        version: i64,
    ) -> StoreResult<Option<CompensationSet>> {
        let row = select_sets!("WHERE c.unit_id = ? AND c.version = ?", unit_id, version)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(CompensationSet::from))
    }

    async fn latest_published(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>> {
        latest_published_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn last_approved(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>> {
        let row = select_sets!(
            "WHERE c.unit_id = ? AND c.approved_by IS NOT NULL AND c.status IN ('published', 'superseded') ORDER BY c.version DESC LIMIT 1",
            unit_id
        )
        .fetch_optional(&mut *self.pool.acquire().await?)
        .await?;
        Ok(row.map(CompensationSet::from))
    }

    async fn all_latest_published(&self) -> StoreResult<Vec<CompensationSet>> {
        let rows = select_sets!("WHERE c.status = 'published' ORDER BY c.unit_id")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.into_iter().map(CompensationSet::from).collect())
    }

    async fn audit_events(
        &self,
        unit_serial: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<AuditEvent>> {
        Ok(sqlx::query_as!(
            AuditEvent,
            "SELECT id, at AS \"at: _\", actor, action AS \"action: _\", unit_serial, version, work_order, reason FROM audit_events \
             WHERE (?1 IS NULL OR unit_serial = ?1) AND (?2 IS NULL OR id < ?2) ORDER BY id DESC LIMIT ?3",
            unit_serial,
            before,
            limit
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn create_key(&self, k: &ApiKey) -> StoreResult<()> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        sqlx::query!(
            "INSERT INTO api_keys (id, token_sha256, token_prefix, role, unit_serial, name, created_by, created_at) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            k.id,
            k.token_sha256,
            k.token_prefix,
            k.role,
            k.unit_serial,
            k.name,
            k.created_by,
            k.created_at
        )
        .execute(&mut *tx)
        .await
        .map_err(|e| conflict_if_unique(e, || "a key with this token or id exists".into()))?;
        let reason = format!(
            "key {} ({}{}) for {}",
            k.id,
            k.role,
            k.unit_serial
                .as_deref()
                .map(|s| format!(" of {s}"))
                .unwrap_or_default(),
            k.name
        );
        audit(
            &mut tx,
            &Audit {
                actor: &k.created_by,
                action: AuditAction::KeyCreate,
                unit_serial: k.unit_serial.as_deref(),
                version: None,
                work_order: None,
                reason: Some(&reason),
            },
        )
        .await?;
        tx.commit().await?;
        Ok(())
    }

    async fn list_keys(&self) -> StoreResult<Vec<ApiKey>> {
        Ok(select_keys!("ORDER BY created_at, id")
            .fetch_all(&self.pool)
            .await?)
    }

    async fn list_keys_page(
        &self,
        after: Option<(Timestamp, String)>,
        limit: i64,
    ) -> StoreResult<Vec<ApiKey>> {
        let (at, id) = after.unzip();
        Ok(select_keys!(
            "WHERE ?1 IS NULL OR (created_at, id) > (?1, ?2) ORDER BY created_at, id LIMIT ?3",
            at,
            id,
            limit
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn get_key(&self, id: &str) -> StoreResult<Option<ApiKey>> {
        Ok(select_keys!("WHERE id = ?", id)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn find_key(&self, token_sha256: &str) -> StoreResult<Option<ApiKey>> {
        Ok(select_keys!("WHERE token_sha256 = ?", token_sha256)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn revoke_key(&self, id: &str, by: &str) -> StoreResult<ApiKey> {
        let now = Timestamp::now();
        // IMMEDIATE: the write lock from the first read, so that two admins revoking each
        // other at once are serialised and the second sees the first's revoke.
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let target = sqlx::query!(
            "SELECT role AS \"role: Role\", revoked_at IS NULL AS \"active!: bool\" FROM api_keys WHERE id = ?",
            id
        )
        .fetch_optional(&mut *tx)
        .await?
        .ok_or_else(|| StoreError::NotFound(format!("no key `{id}`")))?;
        if target.role == Role::Admin && target.active {
            let admins = sqlx::query_scalar!(
                "SELECT COUNT(*) AS \"n!: i64\" FROM api_keys WHERE role = 'admin' AND revoked_at IS NULL"
            )
            .fetch_one(&mut *tx)
            .await?;
            if admins <= 1 {
                return Err(StoreError::Conflict(
                    "this is the last active admin key; create another admin key first".into(),
                ));
            }
        }
        let n = sqlx::query!(
            "UPDATE api_keys SET revoked_at = ?, revoked_by = ? WHERE id = ? AND revoked_at IS NULL",
            now,
            by,
            id
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let k = select_keys!("WHERE id = ?", id)
            .fetch_optional(&mut *tx)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("no key `{id}`")))?;
        if n == 1 {
            sqlx::query!("DELETE FROM sessions WHERE key_id = ?", id)
                .execute(&mut *tx)
                .await?;
            let reason = format!("key {} ({}) of {}", k.id, k.role, k.name);
            audit(
                &mut tx,
                &Audit {
                    actor: by,
                    action: AuditAction::KeyRevoke,
                    unit_serial: k.unit_serial.as_deref(),
                    version: None,
                    work_order: None,
                    reason: Some(&reason),
                },
            )
            .await?;
        }
        tx.commit().await?;
        Ok(k)
    }

    async fn create_session(
        &self,
        token_sha256: &str,
        key_id: &str,
        csrf_token: &str,
        expires_at: Timestamp,
    ) -> StoreResult<()> {
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        // Expired sessions are swept whenever a new one starts.
        sqlx::query!("DELETE FROM sessions WHERE expires_at < ?", now)
            .execute(&mut *tx)
            .await?;
        sqlx::query!(
            "INSERT INTO sessions (token_sha256, key_id, csrf_token, created_at, expires_at) VALUES (?, ?, ?, ?, ?)",
            token_sha256,
            key_id,
            csrf_token,
            now,
            expires_at
        )
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    async fn get_session(&self, token_sha256: &str) -> StoreResult<Option<Session>> {
        Ok(sqlx::query_as!(
            Session,
            "SELECT key_id, csrf_token, expires_at AS \"expires_at: _\" FROM sessions WHERE token_sha256 = ?",
            token_sha256
        )
        .fetch_optional(&self.pool)
        .await?)
    }

    async fn delete_session(&self, token_sha256: &str) -> StoreResult<()> {
        sqlx::query!("DELETE FROM sessions WHERE token_sha256 = ?", token_sha256)
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}

// ---- The fleet summary (migration 0005): runtime queries over the summary tables. ----

/// The filter's narrowing of table alias `t` (parameters ?1–?3). Every dynamic query below
/// is assembled from these constants and literal `match` arms only, every value is bound,
/// never formatted in — hence `AssertSqlSafe`.
const FILTER_SQL: &str = "(?1 IS NULL OR t.aircraft_registration = ?1) AND (?2 IS NULL OR t.part_number = ?2) AND (?3 IS NULL OR t.sensor_class = ?3)";

/// A unit is silent (parameters ?6 = wanted, ?7 = before).
const SILENT_SQL: &str = "(?6 AND t.last_flight_at_ms BETWEEN 1 AND ?7)";

fn kinds_csv(f: &FleetFilter) -> Option<String> {
    (!f.kinds.is_empty()).then(|| {
        let names: Vec<&str> = f.kinds.iter().map(|k| k.as_str()).collect();
        format!(",{},", names.join(","))
    })
}

fn wants_silent(f: &FleetFilter) -> bool {
    f.kinds.is_empty() || f.kinds.contains(&AlertKind::SilentUnit)
}

/// Binds ?1–?7 of a fleet filter, in order.
fn bind_filter<'q>(
    q: sqlx::query::Query<'q, sqlx::Sqlite, sqlx::sqlite::SqliteArguments>,
    f: &'q FleetFilter,
) -> sqlx::query::Query<'q, sqlx::Sqlite, sqlx::sqlite::SqliteArguments> {
    q.bind(f.aircraft.as_deref())
        .bind(f.part_number.as_deref())
        .bind(f.sensor_class.as_deref())
        .bind(kinds_csv(f))
        .bind(f.kind_mask)
        .bind(wants_silent(f))
        .bind(f.silent_before_ms)
}

fn summary_row(r: &sqlx::sqlite::SqliteRow) -> StoreResult<UnitSummaryRow> {
    let five = |prefix: &str| -> StoreResult<[Option<f64>; 5]> {
        let mut out = [None; 5];
        for (i, o) in out.iter_mut().enumerate() {
            *o = r.try_get(format!("{prefix}_{i}").as_str())?;
        }
        Ok(out)
    };
    Ok(UnitSummaryRow {
        unit_id: r.try_get("unit_id")?,
        serial: r.try_get("serial")?,
        part_number: r.try_get("part_number")?,
        sensor_class: r.try_get("sensor_class")?,
        aircraft_registration: r.try_get("aircraft_registration")?,
        position: r.try_get("position")?,
        last_flight_id: r.try_get("last_flight_id")?,
        last_flight_at: r.try_get("last_flight_at")?,
        last_flight_at_ms: r.try_get("last_flight_at_ms")?,
        alert_mask: r.try_get("alert_mask")?,
        sort_worst: r.try_get("sort_worst")?,
        sort_forecast_h: r.try_get("sort_forecast_h")?,
        forecast_date: r.try_get("forecast_date")?,
        published_version: r.try_get("published_version")?,
        published_at: r.try_get("published_at")?,
        pending_approvals: r.try_get("pending_approvals")?,
        abs_bias: five("abs_bias")?,
        drift: five("drift")?,
        sensors_json: r.try_get("sensors_json")?,
        fleet_revision: r.try_get("fleet_revision")?,
    })
}

fn alert_row(r: &sqlx::sqlite::SqliteRow) -> StoreResult<AlertRow> {
    Ok(AlertRow {
        serial: r.try_get("serial")?,
        kind: r.try_get("kind")?,
        sensor: r.try_get("sensor")?,
        unit_id: r.try_get("unit_id")?,
        part_number: r.try_get("part_number")?,
        sensor_class: r.try_get("sensor_class")?,
        aircraft_registration: r.try_get("aircraft_registration")?,
        reason: r.try_get("reason")?,
        // The instant from its millisecond column (the text one is for people reading the
        // database): a silent unit's row carries its last flight's time there.
        since: Timestamp::from_unix_ms(r.try_get("since_ms")?),
    })
}

// The reads a unit's summary is made from, on one connection (a write transaction's, or
// one from the pool).

async fn installation_on(
    c: &mut sqlx::SqliteConnection,
    unit_id: i64,
) -> StoreResult<Option<Installation>> {
    Ok(
        select_installations!("WHERE i.unit_id = ? AND i.removed_at IS NULL", unit_id)
            .fetch_optional(&mut *c)
            .await?,
    )
}

async fn latest_published_on(
    c: &mut sqlx::SqliteConnection,
    unit_id: i64,
) -> StoreResult<Option<CompensationSet>> {
    let row = select_sets!(
        "WHERE c.unit_id = ? AND c.status = 'published' ORDER BY c.version DESC LIMIT 1",
        unit_id
    )
    .fetch_optional(&mut *c)
    .await?;
    Ok(row.map(CompensationSet::from))
}

async fn pending_approvals_on(
    c: &mut sqlx::SqliteConnection,
    unit_id: Option<i64>,
) -> StoreResult<Vec<(i64, i64)>> {
    // Two statements, not `?1 IS NULL OR …`: one unit's count must use the (unit, version)
    // index, not scan every set.
    let q = match unit_id {
        Some(id) => sqlx::query_as(
            "SELECT unit_id, COUNT(*) FROM compensation_sets WHERE unit_id = ? AND status = 'proposed' \
             AND approval_requested_at IS NOT NULL AND approved_by IS NULL GROUP BY unit_id",
        )
        .bind(id),
        None => sqlx::query_as(
            "SELECT unit_id, COUNT(*) FROM compensation_sets WHERE status = 'proposed' \
             AND approval_requested_at IS NOT NULL AND approved_by IS NULL GROUP BY unit_id",
        ),
    };
    Ok(q.fetch_all(&mut *c).await?)
}

async fn fleet_state_on(
    c: &mut sqlx::SqliteConnection,
    unit_id: i64,
) -> StoreResult<Option<UnitFleetRow>> {
    let row = sqlx::query(concat!(
        "SELECT ",
        unit_fleet_columns!(),
        " FROM unit_fleet WHERE unit_id = ?"
    ))
    .bind(unit_id)
    .fetch_optional(&mut *c)
    .await?;
    row.as_ref().map(unit_fleet_row).transpose()
}

async fn unit_alerts_on(
    c: &mut sqlx::SqliteConnection,
    serial: Option<&str>,
) -> StoreResult<Vec<AlertRow>> {
    let q = match serial {
        Some(serial) => sqlx::query(concat!(
            "SELECT ",
            alert_columns!(),
            " FROM unit_alerts WHERE serial = ? ORDER BY serial, kind, sensor"
        ))
        .bind(serial),
        None => sqlx::query(concat!(
            "SELECT ",
            alert_columns!(),
            " FROM unit_alerts ORDER BY serial, kind, sensor"
        )),
    };
    let rows = q.fetch_all(&mut *c).await?;
    rows.iter().map(alert_row).collect()
}

/// A unit's summary rewritten inside the caller's write transaction from rows read there.
async fn apply_summary(tx: &mut sqlx::SqliteConnection, job: &SummaryJob<'_>) -> StoreResult<()> {
    let id = job.unit.id;
    let sources = SummarySources {
        fleet: fleet_state_on(tx, id).await?,
        installation: installation_on(tx, id).await?,
        published: latest_published_on(tx, id).await?,
        pending_approvals: pending_approvals_on(tx, Some(id))
            .await?
            .first()
            .map_or(0, |p| p.1),
        prior: unit_alerts_on(tx, Some(&job.unit.serial)).await?,
    };
    let (row, alerts) = (job.summarize)(job.unit, &sources)?;
    write_one_summary(tx, &row, &alerts).await?;
    bump_summary_generation(tx).await
}

/// Every summary write moves the generation the cached fleet trends are keyed by.
async fn bump_summary_generation(tx: &mut sqlx::SqliteConnection) -> StoreResult<()> {
    sqlx::query("UPDATE summary_generation SET n = n + 1 WHERE id = 1")
        .execute(&mut *tx)
        .await?;
    Ok(())
}

/// One unit's summary and alerts, inside the caller's transaction.
async fn write_one_summary(
    tx: &mut sqlx::SqliteConnection,
    row: &UnitSummaryRow,
    alerts: &[AlertRow],
) -> StoreResult<()> {
    let mut q = sqlx::query(concat!(
            "INSERT OR REPLACE INTO unit_summary (",
            summary_columns!(),
            ", updated_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
        ))
        .bind(row.unit_id)
        .bind(&row.serial)
        .bind(&row.part_number)
        .bind(&row.sensor_class)
        .bind(&row.aircraft_registration)
        .bind(row.position)
        .bind(&row.last_flight_id)
        .bind(row.last_flight_at)
        .bind(row.last_flight_at_ms)
        .bind(row.alert_mask)
        .bind(row.sort_worst)
        .bind(row.sort_forecast_h)
        .bind(&row.forecast_date)
        .bind(row.published_version)
        .bind(row.published_at)
        .bind(row.pending_approvals);
    for v in row.abs_bias.iter().chain(row.drift.iter()) {
        q = q.bind(*v);
    }
    q.bind(&row.sensors_json)
        .bind(row.fleet_revision)
        .bind(Timestamp::now())
        .execute(&mut *tx)
        .await?;
    sqlx::query("DELETE FROM unit_alerts WHERE serial = ?")
        .bind(&row.serial)
        .execute(&mut *tx)
        .await?;
    for a in alerts {
        sqlx::query(concat!(
            "INSERT INTO unit_alerts (",
            alert_columns!(),
            ") VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
        ))
        .bind(&a.serial)
        .bind(&a.kind)
        .bind(&a.sensor)
        .bind(a.unit_id)
        .bind(&a.part_number)
        .bind(&a.sensor_class)
        .bind(&a.aircraft_registration)
        .bind(&a.reason)
        .bind(a.since)
        .bind(a.since.unix_ms())
        .execute(&mut *tx)
        .await?;
    }
    Ok(())
}

impl SqliteStore {
    pub(crate) async fn write_summary_rows(
        &self,
        rows: &[(UnitSummaryRow, Vec<AlertRow>)],
    ) -> StoreResult<()> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        for (row, alerts) in rows {
            write_one_summary(&mut tx, row, alerts).await?;
        }
        bump_summary_generation(&mut tx).await?;
        tx.commit().await?;
        Ok(())
    }

    pub(crate) async fn unit_alert_rows(&self, serial: Option<&str>) -> StoreResult<Vec<AlertRow>> {
        unit_alerts_on(&mut *self.pool.acquire().await?, serial).await
    }

    pub(crate) async fn summary_rows_page(
        &self,
        f: &FleetFilter,
        sort: UnitSort,
        after: Option<UnitKey>,
        limit: i64,
    ) -> StoreResult<Vec<UnitSummaryRow>> {
        // ?4 (kinds) is bound for the shared binder but only ?5–?7 narrow units.
        let (keyset, order) = match sort {
            UnitSort::Serial => ("t.serial > ?9", "t.serial"),
            UnitSort::Worst => (
                "(t.sort_worst < ?8 OR (t.sort_worst = ?8 AND t.serial > ?9))",
                "t.sort_worst DESC, t.serial",
            ),
            UnitSort::Forecast => (
                "(t.sort_forecast_h, t.serial) > (?8, ?9)",
                "t.sort_forecast_h, t.serial",
            ),
            UnitSort::LastFlight => (
                "(t.last_flight_at_ms, t.serial) > (?8, ?9)",
                "t.last_flight_at_ms, t.serial",
            ),
        };
        let sql = format!(
            "SELECT {} FROM unit_summary t WHERE {FILTER_SQL} \
             AND (?4 IS NULL OR (t.alert_mask & ?5) != 0 OR {SILENT_SQL}) \
             AND (?9 IS NULL OR {keyset}) ORDER BY {order} LIMIT ?10",
            summary_columns!()
        );
        let (v, serial) = after.unzip();
        let rows = bind_filter(sqlx::query(sqlx::AssertSqlSafe(sql)), f)
            .bind(v)
            .bind(serial)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        rows.iter().map(summary_row).collect()
    }

    pub(crate) async fn alert_rows_page(
        &self,
        f: &FleetFilter,
        sort: AlertSort,
        after: Option<AlertKey>,
        limit: i64,
    ) -> StoreResult<Vec<AlertRow>> {
        // Two keyset reads, each in its own index order and each at most a page, merged here:
        // a union sorted by SQLite would sort every matching alert of the fleet for one page.
        let (stored_keyset, stored_order, silent_keyset, silent_order) = match sort {
            AlertSort::Unit => (
                "(t.serial, t.kind, t.sensor) > (?9, ?10, ?11)",
                "t.serial, t.kind, t.sensor",
                "(t.serial, 'silent_unit', '') > (?9, ?10, ?11)",
                "t.serial",
            ),
            AlertSort::Since => (
                "(t.since_ms, t.serial, t.kind, t.sensor) > (?8, ?9, ?10, ?11)",
                "t.since_ms, t.serial, t.kind, t.sensor",
                "(t.last_flight_at_ms + ?12, t.serial, 'silent_unit', '') > (?8, ?9, ?10, ?11)",
                "t.last_flight_at_ms, t.serial",
            ),
        };
        let stored = format!(
            "SELECT {} FROM unit_alerts t WHERE {FILTER_SQL} AND (?4 IS NULL OR instr(?4, ',' || t.kind || ',') > 0) \
             AND (?9 IS NULL OR {stored_keyset}) ORDER BY {stored_order} LIMIT ?13",
            alert_columns!()
        );
        let silent = format!(
            "SELECT t.serial, 'silent_unit' AS kind, '' AS sensor, t.unit_id, t.part_number, t.sensor_class, \
                    t.aircraft_registration, '' AS reason, t.last_flight_at AS since, t.last_flight_at_ms + ?12 AS since_ms \
             FROM unit_summary t WHERE {FILTER_SQL} AND {SILENT_SQL} AND (?9 IS NULL OR {silent_keyset}) \
             ORDER BY {silent_order} LIMIT ?13"
        );
        let (since_ms, serial, kind, sensor) = match after {
            Some((a, b, c, d)) => (Some(a), Some(b), Some(c), Some(d)),
            None => (None, None, None, None),
        };
        let mut out = Vec::new();
        for (sql, wanted) in [(stored, true), (silent, wants_silent(f))] {
            if !wanted {
                continue;
            }
            let rows = bind_filter(sqlx::query(sqlx::AssertSqlSafe(sql)), f)
                .bind(since_ms)
                .bind(serial.as_deref())
                .bind(kind.as_deref())
                .bind(sensor.as_deref())
                .bind(f.silent_after_ms)
                .bind(limit)
                .fetch_all(&self.pool)
                .await?;
            for r in &rows {
                out.push(alert_row(r)?);
            }
        }
        let key = |a: &AlertRow| match sort {
            AlertSort::Unit => (0, a.serial.clone(), a.kind.clone(), a.sensor.clone()),
            AlertSort::Since => (
                a.since.unix_ms(),
                a.serial.clone(),
                a.kind.clone(),
                a.sensor.clone(),
            ),
        };
        out.sort_by_key(key);
        out.truncate(usize::try_from(limit).unwrap_or(0));
        Ok(out)
    }

    pub(crate) async fn alert_count_rows(
        &self,
        f: &FleetFilter,
    ) -> StoreResult<Vec<(String, i64)>> {
        let sql = format!(
            "SELECT t.kind AS kind, COUNT(*) AS n FROM unit_alerts t WHERE {FILTER_SQL} \
               AND (?4 IS NULL OR instr(?4, ',' || t.kind || ',') > 0) GROUP BY t.kind \
             UNION ALL \
             SELECT 'silent_unit', COUNT(*) FROM unit_summary t WHERE {FILTER_SQL} AND {SILENT_SQL}"
        );
        let rows = bind_filter(sqlx::query(sqlx::AssertSqlSafe(sql)), f)
            .fetch_all(&self.pool)
            .await?;
        let mut out = Vec::new();
        for r in &rows {
            let n: i64 = r.try_get("n")?;
            if n > 0 {
                out.push((r.try_get("kind")?, n));
            }
        }
        Ok(out)
    }

    pub(crate) async fn summary_figure_rows(&self) -> StoreResult<Vec<SummaryFigures>> {
        let rows = sqlx::query(
            "SELECT serial, part_number, sensor_class, abs_bias_0, abs_bias_1, abs_bias_2, abs_bias_3, abs_bias_4, \
             drift_0, drift_1, drift_2, drift_3, drift_4 FROM unit_summary ORDER BY part_number, sensor_class, serial",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                let mut abs_bias = [None; 5];
                let mut drift = [None; 5];
                for i in 0..5 {
                    abs_bias[i] = r.try_get(format!("abs_bias_{i}").as_str())?;
                    drift[i] = r.try_get(format!("drift_{i}").as_str())?;
                }
                Ok(SummaryFigures {
                    serial: r.try_get("serial")?,
                    part_number: r.try_get("part_number")?,
                    sensor_class: r.try_get("sensor_class")?,
                    abs_bias,
                    drift,
                })
            })
            .collect()
    }
}

/// An estimate the stored form cannot hold (never one the core produces): refused whole.
fn form_failed(e: estimate_form::FormError) -> StoreError {
    StoreError::Corrupt(format!("estimate not storable: {e}"))
}

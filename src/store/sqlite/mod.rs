//! The SQLite implementation of [`Store`](super::Store): WAL, `synchronous=FULL`, foreign keys, busy
//! timeout; migrations from `migrations/` applied at open; compile-time-checked queries
//! (offline data in `.sqlx/`).
//! One file per aggregate, as the traits are; this one holds the pool, the column lists
//! (`select_*!`) and what several aggregates share.

use super::*;
use sqlx::sqlite::{SqliteConnectOptions, SqliteJournalMode, SqlitePoolOptions, SqliteSynchronous};
use sqlx::{Row, SqlitePool};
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

    /// Writes one consistent snapshot of the whole database to a new file at `path`
    /// (`VACUUM INTO`: a read transaction, so writers go on meanwhile; `recal backup`).
    pub async fn snapshot_into(&self, path: &std::path::Path) -> StoreResult<()> {
        sqlx::query("VACUUM INTO ?")
            .bind(path.to_string_lossy().into_owned())
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}

// Every write transaction starts with `BEGIN IMMEDIATE`: a deferred one that reads first and
// writes later fails at once with SQLITE_BUSY when another connection wrote in between (WAL
// snapshot upgrade; the busy timeout does not apply). Found by `recal demo` under concurrent
// uploads and workers.

// ---- One column list per record: each `select_*!` is `query_as!` of its record with the
// rest of the statement (`WHERE …`, `ORDER BY …`) and its arguments. Times and closed sets
// are read as their types (`AS "col: _"`: the record's field type). ----

/// Every [`Flight`] column.
macro_rules! select_flights {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(Flight, "SELECT f.id, u.serial AS \"unit_serial: _\", f.aircraft_registration AS \"aircraft_registration: _\", f.started_at AS \"started_at: _\", f.unit_hour_meter_h, f.compensation_version, f.samples_sha256, f.log_sha256, f.log_size_bytes, f.sample_count, f.duration_s, f.sample_kind, f.earth_model, f.status AS \"status: _\", f.problem_type, f.reason, f.attempts, f.overlaps_flight_id, f.received_at AS \"received_at: _\", f.updated_at AS \"updated_at: _\" FROM flights f JOIN units u ON u.id = f.unit_id " + $rest $(, $arg)*)
    };
}

/// Every [`CompensationSet`] column (as a [`CompRow`]).
macro_rules! select_sets {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(CompRow, "SELECT c.id, u.serial AS \"unit_serial: _\", c.version, c.status AS \"status: _\", c.gyro_x_deg_h, c.gyro_y_deg_h, c.gyro_z_deg_h, c.accel_x_ug, c.accel_y_ug, c.accel_z_ug, c.source AS \"source: _\", c.method, c.source_flight_id, c.content_sha256, c.proposed_by, c.proposed_at AS \"proposed_at: _\", c.published_by, c.published_at AS \"published_at: _\", c.work_order AS \"work_order: _\", c.note, c.approval_requested_by, c.approval_requested_by_id, c.approval_requested_at AS \"approval_requested_at: _\", c.approval_work_order AS \"approval_work_order: _\", c.approved_by, c.approved_by_id, c.gates_json, c.superseded_by, c.as_found_json FROM compensation_sets c JOIN units u ON u.id = c.unit_id " + $rest $(, $arg)*)
    };
}

/// Every [`Installation`] column.
macro_rules! select_installations {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(Installation, "SELECT i.id, u.serial AS \"unit_serial: _\", a.registration AS \"aircraft_registration: _\", i.position, i.installed_at AS \"installed_at: _\", i.removed_at AS \"removed_at: _\" FROM installations i JOIN units u ON u.id = i.unit_id JOIN aircraft a ON a.id = i.aircraft_id " + $rest $(, $arg)*)
    };
}

/// Every [`Unit`] column.
macro_rules! select_units {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(Unit, "SELECT id, serial AS \"serial: _\", part_number, sensor_class AS \"sensor_class: _\", limit_gyro_deg_h, limit_accel_ug, created_at AS \"created_at: _\" FROM units " + $rest $(, $arg)*)
    };
}

/// Every [`Aircraft`] column.
macro_rules! select_aircraft {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(Aircraft, "SELECT id, registration AS \"registration: _\", aircraft_type, created_at AS \"created_at: _\" FROM aircraft " + $rest $(, $arg)*)
    };
}

/// Every [`ApiKey`] column.
macro_rules! select_keys {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(ApiKey, "SELECT id, token_sha256, token_prefix, role AS \"role: _\", unit_serial AS \"unit_serial: _\", name, created_by, created_at AS \"created_at: _\", revoked_at AS \"revoked_at: _\", revoked_by FROM api_keys " + $rest $(, $arg)*)
    };
}

/// Rows per multi-row statement (16 parameters a ledger row: far below SQLite's 32 766).
const ROWS_PER_STATEMENT: usize = 100;

/// Appends one entry to the audit trail inside the caller's transaction, so that the change
/// and its record commit together or not at all.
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

impl SqliteStore {
    async fn flight_by_id(&self, id: &str) -> StoreResult<Option<Flight>> {
        Ok(select_flights!("WHERE f.id = ?", id)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn serial_of(&self, unit_id: i64) -> StoreResult<Serial> {
        let r = sqlx::query!(
            "SELECT serial AS \"serial: Serial\" FROM units WHERE id = ?",
            unit_id
        )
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
}

// After the column lists: a `macro_rules!` is visible in the modules declared below it.
mod access;
mod changes;
mod compensation;
mod fleet;
mod flights;
mod registry;
mod signing_keys;

#[cfg(test)]
mod tests {
    use super::*;

    /// A database written before migration 0011 (shortest forms, a log's own offset) reads
    /// after it as the same instants, listed in time order, and the forms written since match.
    #[tokio::test]
    async fn times_stored_before_migration_0011_read_back_in_time_order() {
        let dir = tempfile::tempdir().unwrap();
        let url = format!("sqlite://{}", dir.path().join("old.sqlite").display());
        let opts = <sqlx::sqlite::SqliteConnectOptions as std::str::FromStr>::from_str(&url)
            .unwrap()
            .create_if_missing(true);
        let pool = sqlx::SqlitePool::connect_with(opts).await.unwrap();
        MIGRATOR.run_to(10, &pool).await.unwrap();
        sqlx::query(
            "INSERT INTO units (id, serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at) \
             VALUES (1, 'SN-1', 'PN', 'navigation', 0.01, 50, '2026-01-01T00:00:00Z')",
        )
        .execute(&pool)
        .await
        .unwrap();
        // As text, the shortest forms sort 06:00:00.1Z < 06:00:00.12Z < 06:00:00Z < 07:59:59+02:00.
        let old = [
            "2026-03-01T06:00:00Z",
            "2026-03-01T06:00:00.1Z",
            "2026-03-01T06:00:00.12Z",
            "2026-03-01T07:59:59+02:00",
        ];
        for (k, at) in old.iter().enumerate() {
            sqlx::query(
                "INSERT INTO flights (id, unit_id, started_at, samples_sha256, log_sha256, log_size_bytes, \
                 sample_count, duration_s, sample_kind, earth_model, status, received_at, updated_at) \
                 VALUES (?, 1, ?, ?, 'l', 0, 0, 1.0, 'increments', 'wgs84', 'done', ?, ?)",
            )
            .bind(format!("f{k}"))
            .bind(at)
            .bind(format!("s{k}"))
            .bind(at)
            .bind(at)
            .execute(&pool)
            .await
            .unwrap();
        }
        pool.close().await;
        let store = SqliteStore::open(&url).await.unwrap();
        let listed = store.list_flights(1, 10, None).await.unwrap();
        let got: Vec<Timestamp> = listed.iter().map(|f| f.started_at).collect();
        let mut want: Vec<Timestamp> = old
            .into_iter()
            .map(|t| Timestamp::parse(t).unwrap())
            .collect();
        want.sort_by(|a, b| b.cmp(a));
        assert_eq!(got, want, "newest first, in time order");
        let stored: Vec<String> =
            sqlx::query_scalar("SELECT started_at FROM flights ORDER BY started_at")
                .fetch_all(store.pool())
                .await
                .unwrap();
        let mut written: Vec<String> = want.iter().map(|t| t.stored()).collect();
        written.sort();
        assert_eq!(
            stored, written,
            "the migration writes what Timestamp writes"
        );
    }
}

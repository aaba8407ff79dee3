//! The fleet ledger, unit states, resets, summaries and alerts (the fleet page's reads, whose
//! order and filter are assembled at run time, and the ledger's multi-row writes stay in the
//! store).

use crate::{PgExecutor, Result};

/// One entry of a unit's fleet ledger.
#[derive(Debug)]
pub struct LedgerRow {
    pub at_ms: i64,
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
    pub state: Option<Vec<u8>>,
    pub filtered: Option<Vec<u8>>,
    pub smoothed: Vec<u8>,
}

/// A unit's latest fleet state.
#[derive(Debug)]
pub struct UnitFleetRow {
    pub unit_id: i64,
    pub revision: i64,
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
    pub last_flight_at: Option<String>,
    pub last_flight_hours: Option<f64>,
    pub last_flight_version: Option<i64>,
    pub last_flight_has_meter: bool,
    pub utilisation_h_per_day: Option<f64>,
}

/// One stored alert.
#[derive(Debug)]
pub struct AlertRow {
    pub serial: String,
    pub kind: String,
    pub sensor: String,
    pub unit_id: i64,
    pub part_number: String,
    pub sensor_class: String,
    pub aircraft_registration: Option<String>,
    pub reason: String,
    pub since: String,
    pub since_ms: i64,
}

/// What the due-state sweep reads of a unit's summary.
#[derive(Debug)]
pub struct DueRow {
    pub serial: String,
    pub due_state: String,
    pub published_at: Option<String>,
    pub published_hours: Option<f64>,
    pub last_flight_hours: Option<f64>,
}

/// A unit's summary figures: |b| and ḃ of its five sensors.
#[derive(Debug)]
pub struct FiguresRow {
    pub serial: String,
    pub part_number: String,
    pub sensor_class: String,
    pub abs_bias_0: Option<f64>,
    pub abs_bias_1: Option<f64>,
    pub abs_bias_2: Option<f64>,
    pub abs_bias_3: Option<f64>,
    pub abs_bias_4: Option<f64>,
    pub drift_0: Option<f64>,
    pub drift_1: Option<f64>,
    pub drift_2: Option<f64>,
    pub drift_3: Option<f64>,
    pub drift_4: Option<f64>,
}

/// A unit's done flights and resets, and the watermark of its stored fleet state.
#[derive(Debug)]
pub struct WatermarkRow {
    pub unit_id: i64,
    pub done: i64,
    pub resets: i64,
    pub stored_done: Option<i64>,
    pub stored_resets: Option<i64>,
}

#[derive(Debug)]
pub struct ResetRow {
    pub id: i64,
    pub unit_serial: String,
    pub kind: String,
    pub occurred_at: String,
    pub note: Option<String>,
    pub created_by: String,
    pub created_at: String,
}

macro_rules! select_ledger {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(
            LedgerRow,
            "SELECT at_ms, source, flight_id, reset_id, hours, duration_h, meter_h, core_suspect, input, nis, suspect, step_change, state, filtered, smoothed FROM fleet_ledger "
                + $rest
            $(, $arg)*
        )
    };
}

macro_rules! select_unit_fleet {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(
            UnitFleetRow,
            "SELECT unit_id, revision, flights_done, resets, entries, state, last_entry_is_reset, last_suspect, last_core_suspect, last_step_change, last_nis, last_flight_id, last_flight_at, last_flight_hours, last_flight_version, last_flight_has_meter, utilisation_h_per_day FROM unit_fleet "
                + $rest
            $(, $arg)*
        )
    };
}

macro_rules! select_alerts {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(
            AlertRow,
            "SELECT serial, kind, sensor, unit_id, part_number, sensor_class, aircraft_registration, reason, since, since_ms FROM unit_alerts "
                + $rest
            $(, $arg)*
        )
    };
}

/// The latest summary generation (every summary write moves it).
pub async fn summary_generation(db: impl PgExecutor<'_>) -> Result<i64> {
    sqlx::query_scalar!("SELECT n FROM summary_generation WHERE id = 1")
        .fetch_one(db)
        .await
}

/// Every summary write moves the generation the cached fleet trends are keyed by.
pub async fn bump_summary_generation(db: impl PgExecutor<'_>) -> Result<()> {
    sqlx::query!("UPDATE summary_generation SET n = n + 1 WHERE id = 1")
        .execute(db)
        .await?;
    Ok(())
}

/// Vacuums (and analyses) the summary tables: dead row versions out of their indexes, the
/// visibility map set again (outside any transaction).
pub async fn vacuum_summaries(db: impl PgExecutor<'_>) -> Result<()> {
    sqlx::query!("VACUUM (ANALYZE) unit_summary, unit_alerts")
        .execute(db)
        .await?;
    Ok(())
}

/// Every unit's due facts, by serial.
pub async fn due_rows(db: impl PgExecutor<'_>) -> Result<Vec<DueRow>> {
    sqlx::query_as!(
        DueRow,
        "SELECT serial, due_state, published_at, published_hours, last_flight_hours FROM unit_summary ORDER BY serial"
    )
    .fetch_all(db)
    .await
}

/// The alerts of the units `serials`.
pub async fn alerts_of_units(db: impl PgExecutor<'_>, serials: &[String]) -> Result<Vec<AlertRow>> {
    select_alerts!(
        "WHERE serial = ANY($1) ORDER BY serial, kind, sensor",
        serials
    )
    .fetch_all(db)
    .await
}

/// The alerts of one unit.
pub async fn alerts_of_unit(db: impl PgExecutor<'_>, serial: &str) -> Result<Vec<AlertRow>> {
    select_alerts!("WHERE serial = $1 ORDER BY serial, kind, sensor", serial)
        .fetch_all(db)
        .await
}

/// Every stored alert.
pub async fn all_alerts(db: impl PgExecutor<'_>) -> Result<Vec<AlertRow>> {
    select_alerts!("ORDER BY serial, kind, sensor")
        .fetch_all(db)
        .await
}

pub async fn fleet_state(db: impl PgExecutor<'_>, unit_id: i64) -> Result<Option<UnitFleetRow>> {
    select_unit_fleet!("WHERE unit_id = $1", unit_id)
        .fetch_optional(db)
        .await
}

pub async fn all_fleet_states(db: impl PgExecutor<'_>) -> Result<Vec<UnitFleetRow>> {
    select_unit_fleet!("ORDER BY unit_id").fetch_all(db).await
}

/// A ledger entry's key: (at_ms, source).
pub type EntryKey<'a> = (i64, &'a str);

/// Up to `n` entries before `key`, newest first.
pub async fn ledger_before(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    key: EntryKey<'_>,
    n: i64,
) -> Result<Vec<LedgerRow>> {
    select_ledger!(
        "WHERE unit_id = $1 AND (at_ms, source) < ($2, $3) ORDER BY at_ms DESC, source DESC LIMIT $4",
        unit_id,
        key.0,
        key.1,
        n
    )
    .fetch_all(db)
    .await
}

/// The entries before `key` back to the newest checkpoint (an entry with its whole state)
/// before it, oldest first: the states between checkpoints are replayed from it.
pub async fn ledger_back_to_checkpoint(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    key: EntryKey<'_>,
) -> Result<Vec<LedgerRow>> {
    select_ledger!(
        "WHERE unit_id = $1 AND (at_ms, source) < ($2, $3) AND (at_ms, source) >= \
         (SELECT at_ms, source FROM fleet_ledger WHERE unit_id = $1 AND (at_ms, source) < ($2, $3) \
          AND state IS NOT NULL ORDER BY at_ms DESC, source DESC LIMIT 1) \
         ORDER BY at_ms, source",
        unit_id,
        key.0,
        key.1
    )
    .fetch_all(db)
    .await
}

/// The entries from `key` on, oldest first.
pub async fn ledger_from(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    key: EntryKey<'_>,
) -> Result<Vec<LedgerRow>> {
    select_ledger!(
        "WHERE unit_id = $1 AND (at_ms, source) >= ($2, $3) ORDER BY at_ms, source",
        unit_id,
        key.0,
        key.1
    )
    .fetch_all(db)
    .await
}

/// The entries whose take-off is in [`from_ms`, `to_ms`): one range scan.
pub async fn ledger_range(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    from_ms: i64,
    to_ms: i64,
) -> Result<Vec<LedgerRow>> {
    select_ledger!(
        "WHERE unit_id = $1 AND at_ms >= $2 AND at_ms < $3 ORDER BY at_ms, source",
        unit_id,
        from_ms,
        to_ms
    )
    .fetch_all(db)
    .await
}

/// The flights' (at_ms, hours, duration_h) from `from_ms` up to `key`, oldest first.
pub async fn ledger_flight_times(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    from_ms: i64,
    key: EntryKey<'_>,
) -> Result<Vec<(i64, f64, f64)>> {
    let rows = sqlx::query!(
        "SELECT at_ms, hours, duration_h FROM fleet_ledger \
         WHERE unit_id = $1 AND at_ms >= $2 AND (at_ms, source) < ($3, $4) AND flight_id IS NOT NULL \
         ORDER BY at_ms, source",
        unit_id,
        from_ms,
        key.0,
        key.1
    )
    .fetch_all(db)
    .await?;
    Ok(rows
        .into_iter()
        .map(|r| (r.at_ms, r.hours, r.duration_h))
        .collect())
}

/// Every unit's done flights and resets beside its stored fleet state's watermark.
pub async fn watermarks(db: impl PgExecutor<'_>) -> Result<Vec<WatermarkRow>> {
    sqlx::query_as!(
        WatermarkRow,
        r#"SELECT u.id AS unit_id,
             COALESCE((SELECT c.n FROM flight_counts c WHERE c.status = 'done' AND c.unit_id = u.id), 0) AS "done!",
             (SELECT COUNT(*) FROM reset_events r WHERE r.unit_id = u.id) AS "resets!",
             s.flights_done AS "stored_done?", s.resets AS "stored_resets?"
           FROM units u LEFT JOIN unit_fleet s ON s.unit_id = u.id ORDER BY u.id"#
    )
    .fetch_all(db)
    .await
}

/// A reset event's columns as its entry writes them.
pub struct NewResetRow<'a> {
    pub unit_id: i64,
    pub kind: &'a str,
    pub occurred_at: &'a str,
    pub note: Option<&'a str>,
    pub created_by: &'a str,
    pub created_at: &'a str,
}

/// A new reset event's id.
pub async fn insert_reset_event(db: impl PgExecutor<'_>, r: &NewResetRow<'_>) -> Result<i64> {
    sqlx::query_scalar!(
        "INSERT INTO reset_events (unit_id, kind, occurred_at, note, created_by, created_at) VALUES ($1, $2, $3, $4, $5, $6) RETURNING id",
        r.unit_id,
        r.kind,
        r.occurred_at,
        r.note,
        r.created_by,
        r.created_at
    )
    .fetch_one(db)
    .await
}

/// The unit's reset events, oldest first.
pub async fn reset_events(db: impl PgExecutor<'_>, unit_id: i64) -> Result<Vec<ResetRow>> {
    sqlx::query_as!(
        ResetRow,
        "SELECT r.id, u.serial AS unit_serial, r.kind, r.occurred_at, r.note, r.created_by, r.created_at \
         FROM reset_events r JOIN units u ON u.id = r.unit_id WHERE r.unit_id = $1 ORDER BY r.occurred_at, r.id",
        unit_id
    )
    .fetch_all(db)
    .await
}

/// The revision of the unit's stored fleet state.
pub async fn fleet_revision(db: impl PgExecutor<'_>, unit_id: i64) -> Result<Option<i64>> {
    sqlx::query_scalar!(
        "SELECT revision FROM unit_fleet WHERE unit_id = $1",
        unit_id
    )
    .fetch_optional(db)
    .await
}

pub async fn delete_ledger(db: impl PgExecutor<'_>, unit_id: i64) -> Result<()> {
    sqlx::query!("DELETE FROM fleet_ledger WHERE unit_id = $1", unit_id)
        .execute(db)
        .await?;
    Ok(())
}

/// Writes the unit's fleet state (inserted, or replacing the stored one).
pub async fn upsert_fleet_state(
    db: impl PgExecutor<'_>,
    st: &UnitFleetRow,
    updated_at: &str,
) -> Result<()> {
    sqlx::query!(
        "INSERT INTO unit_fleet (unit_id, revision, flights_done, resets, entries, state, last_entry_is_reset, last_suspect, \
         last_core_suspect, last_step_change, last_nis, last_flight_id, last_flight_at, last_flight_hours, last_flight_version, \
         last_flight_has_meter, utilisation_h_per_day, updated_at) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18) \
         ON CONFLICT (unit_id) DO UPDATE SET revision = EXCLUDED.revision, flights_done = EXCLUDED.flights_done, \
         resets = EXCLUDED.resets, entries = EXCLUDED.entries, state = EXCLUDED.state, \
         last_entry_is_reset = EXCLUDED.last_entry_is_reset, last_suspect = EXCLUDED.last_suspect, \
         last_core_suspect = EXCLUDED.last_core_suspect, last_step_change = EXCLUDED.last_step_change, \
         last_nis = EXCLUDED.last_nis, last_flight_id = EXCLUDED.last_flight_id, last_flight_at = EXCLUDED.last_flight_at, \
         last_flight_hours = EXCLUDED.last_flight_hours, last_flight_version = EXCLUDED.last_flight_version, \
         last_flight_has_meter = EXCLUDED.last_flight_has_meter, utilisation_h_per_day = EXCLUDED.utilisation_h_per_day, \
         updated_at = EXCLUDED.updated_at",
        st.unit_id,
        st.revision,
        st.flights_done,
        st.resets,
        st.entries,
        st.state,
        st.last_entry_is_reset,
        st.last_suspect,
        st.last_core_suspect,
        st.last_step_change,
        st.last_nis,
        st.last_flight_id,
        st.last_flight_at,
        st.last_flight_hours,
        st.last_flight_version,
        st.last_flight_has_meter,
        st.utilisation_h_per_day,
        updated_at
    )
    .execute(db)
    .await?;
    Ok(())
}

/// A unit's summary as it is written (`flights_rejected` is the database's own count).
#[derive(Debug)]
pub struct SummaryRow<'a> {
    pub unit_id: i64,
    pub serial: &'a str,
    pub part_number: &'a str,
    pub sensor_class: &'a str,
    pub aircraft_registration: Option<&'a str>,
    pub position: Option<i64>,
    pub last_flight_id: Option<&'a str>,
    pub last_flight_at: Option<&'a str>,
    pub last_flight_at_ms: i64,
    pub alert_mask: i64,
    pub sort_worst: f64,
    pub sort_forecast_h: f64,
    pub forecast_date: Option<&'a str>,
    pub published_version: Option<i64>,
    pub published_at: Option<&'a str>,
    pub pending_approvals: i64,
    pub abs_bias: [Option<f64>; 5],
    pub drift: [Option<f64>; 5],
    pub sensors_json: &'a str,
    pub fleet_revision: i64,
    pub due_state: &'a str,
    pub sort_due: f64,
    pub due_at: Option<&'a str>,
    pub published_hours: Option<f64>,
    pub last_flight_hours: Option<f64>,
    pub last_verdict: Option<&'a str>,
    pub flights_suspect: i64,
    pub updated_at: &'a str,
}

/// Writes the unit's summary (inserted, or replacing the stored one); its rejected flights
/// as the flights' counts say.
pub async fn upsert_summary(db: impl PgExecutor<'_>, s: &SummaryRow<'_>) -> Result<()> {
    let (b, d) = (s.abs_bias, s.drift);
    sqlx::query!(
        "INSERT INTO unit_summary (unit_id, serial, part_number, sensor_class, aircraft_registration, position, last_flight_id, \
         last_flight_at, last_flight_at_ms, alert_mask, sort_worst, sort_forecast_h, forecast_date, published_version, published_at, \
         pending_approvals, abs_bias_0, abs_bias_1, abs_bias_2, abs_bias_3, abs_bias_4, drift_0, drift_1, drift_2, drift_3, drift_4, \
         sensors_json, fleet_revision, due_state, sort_due, due_at, published_hours, last_flight_hours, last_verdict, flights_suspect, \
         flights_rejected, updated_at) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22, $23, $24, $25, $26, \
         $27, $28, $29, $30, $31, $32, $33, $34, $35, \
         COALESCE((SELECT n FROM flight_counts WHERE status = 'rejected' AND unit_id = $1), 0), $36) \
         ON CONFLICT (unit_id) DO UPDATE SET serial = EXCLUDED.serial, part_number = EXCLUDED.part_number, \
         sensor_class = EXCLUDED.sensor_class, aircraft_registration = EXCLUDED.aircraft_registration, position = EXCLUDED.position, \
         last_flight_id = EXCLUDED.last_flight_id, last_flight_at = EXCLUDED.last_flight_at, last_flight_at_ms = EXCLUDED.last_flight_at_ms, \
         alert_mask = EXCLUDED.alert_mask, sort_worst = EXCLUDED.sort_worst, sort_forecast_h = EXCLUDED.sort_forecast_h, \
         forecast_date = EXCLUDED.forecast_date, published_version = EXCLUDED.published_version, published_at = EXCLUDED.published_at, \
         pending_approvals = EXCLUDED.pending_approvals, abs_bias_0 = EXCLUDED.abs_bias_0, abs_bias_1 = EXCLUDED.abs_bias_1, \
         abs_bias_2 = EXCLUDED.abs_bias_2, abs_bias_3 = EXCLUDED.abs_bias_3, abs_bias_4 = EXCLUDED.abs_bias_4, drift_0 = EXCLUDED.drift_0, \
         drift_1 = EXCLUDED.drift_1, drift_2 = EXCLUDED.drift_2, drift_3 = EXCLUDED.drift_3, drift_4 = EXCLUDED.drift_4, \
         sensors_json = EXCLUDED.sensors_json, fleet_revision = EXCLUDED.fleet_revision, due_state = EXCLUDED.due_state, \
         sort_due = EXCLUDED.sort_due, due_at = EXCLUDED.due_at, published_hours = EXCLUDED.published_hours, \
         last_flight_hours = EXCLUDED.last_flight_hours, last_verdict = EXCLUDED.last_verdict, \
         flights_suspect = EXCLUDED.flights_suspect, flights_rejected = EXCLUDED.flights_rejected, updated_at = EXCLUDED.updated_at",
        s.unit_id,
        s.serial,
        s.part_number,
        s.sensor_class,
        s.aircraft_registration,
        s.position,
        s.last_flight_id,
        s.last_flight_at,
        s.last_flight_at_ms,
        s.alert_mask,
        s.sort_worst,
        s.sort_forecast_h,
        s.forecast_date,
        s.published_version,
        s.published_at,
        s.pending_approvals,
        b[0],
        b[1],
        b[2],
        b[3],
        b[4],
        d[0],
        d[1],
        d[2],
        d[3],
        d[4],
        s.sensors_json,
        s.fleet_revision,
        s.due_state,
        s.sort_due,
        s.due_at,
        s.published_hours,
        s.last_flight_hours,
        s.last_verdict,
        s.flights_suspect,
        s.updated_at
    )
    .execute(db)
    .await?;
    Ok(())
}

pub async fn delete_alerts_of(db: impl PgExecutor<'_>, serial: &str) -> Result<()> {
    sqlx::query!("DELETE FROM unit_alerts WHERE serial = $1", serial)
        .execute(db)
        .await?;
    Ok(())
}

pub async fn insert_alert(db: impl PgExecutor<'_>, a: &AlertRow) -> Result<()> {
    sqlx::query!(
        "INSERT INTO unit_alerts (serial, kind, sensor, unit_id, part_number, sensor_class, aircraft_registration, reason, since, since_ms) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)",
        a.serial,
        a.kind,
        a.sensor,
        a.unit_id,
        a.part_number,
        a.sensor_class,
        a.aircraft_registration,
        a.reason,
        a.since,
        a.since_ms
    )
    .execute(db)
    .await?;
    Ok(())
}

/// Every unit's summary figures, by part number, class and serial.
pub async fn figures(db: impl PgExecutor<'_>) -> Result<Vec<FiguresRow>> {
    sqlx::query_as!(
        FiguresRow,
        "SELECT serial, part_number, sensor_class, abs_bias_0, abs_bias_1, abs_bias_2, abs_bias_3, abs_bias_4, \
         drift_0, drift_1, drift_2, drift_3, drift_4 FROM unit_summary ORDER BY part_number, sensor_class, serial"
    )
    .fetch_all(db)
    .await
}

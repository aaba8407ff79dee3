//! The fleet ledger, unit states, resets, summaries and alerts in PostgreSQL.

use super::super::fleet::SummaryPageSql;
use super::compensation::{latest_published_on, pending_approvals_on};
use super::registry::installation_on;
use super::*;
use sqlx::FromRow;

// The column lists of the fleet tables (runtime queries: their rows are read by name).

macro_rules! summary_columns {
    () => {
        "unit_id, serial, part_number, sensor_class, aircraft_registration, position, last_flight_id, last_flight_at, last_flight_at_ms, alert_mask, sort_worst, sort_forecast_h, forecast_date, published_version, published_at, pending_approvals, abs_bias_0, abs_bias_1, abs_bias_2, abs_bias_3, abs_bias_4, drift_0, drift_1, drift_2, drift_3, drift_4, sensors_json, fleet_revision, due_state, sort_due, due_at, published_hours, last_flight_hours, last_verdict, flights_suspect, flights_rejected"
    };
}

/// Every summary column but the key, set from the row an insert would have written.
macro_rules! summary_updates {
    () => {
        "serial = EXCLUDED.serial, part_number = EXCLUDED.part_number, sensor_class = EXCLUDED.sensor_class, aircraft_registration = EXCLUDED.aircraft_registration, position = EXCLUDED.position, last_flight_id = EXCLUDED.last_flight_id, last_flight_at = EXCLUDED.last_flight_at, last_flight_at_ms = EXCLUDED.last_flight_at_ms, alert_mask = EXCLUDED.alert_mask, sort_worst = EXCLUDED.sort_worst, sort_forecast_h = EXCLUDED.sort_forecast_h, forecast_date = EXCLUDED.forecast_date, published_version = EXCLUDED.published_version, published_at = EXCLUDED.published_at, pending_approvals = EXCLUDED.pending_approvals, abs_bias_0 = EXCLUDED.abs_bias_0, abs_bias_1 = EXCLUDED.abs_bias_1, abs_bias_2 = EXCLUDED.abs_bias_2, abs_bias_3 = EXCLUDED.abs_bias_3, abs_bias_4 = EXCLUDED.abs_bias_4, drift_0 = EXCLUDED.drift_0, drift_1 = EXCLUDED.drift_1, drift_2 = EXCLUDED.drift_2, drift_3 = EXCLUDED.drift_3, drift_4 = EXCLUDED.drift_4, sensors_json = EXCLUDED.sensors_json, fleet_revision = EXCLUDED.fleet_revision, due_state = EXCLUDED.due_state, sort_due = EXCLUDED.sort_due, due_at = EXCLUDED.due_at, published_hours = EXCLUDED.published_hours, last_flight_hours = EXCLUDED.last_flight_hours, last_verdict = EXCLUDED.last_verdict, flights_suspect = EXCLUDED.flights_suspect, flights_rejected = EXCLUDED.flights_rejected, updated_at = EXCLUDED.updated_at"
    };
}

macro_rules! alert_columns {
    () => {
        "serial, kind, sensor, unit_id, part_number, sensor_class, aircraft_registration, reason, since, since_ms"
    };
}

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

#[async_trait]
impl FleetStore for PgStore {
    async fn due_rows(&self) -> StoreResult<Vec<DueRow>> {
        let rows = sqlx::query(
            "SELECT serial, due_state, published_at, published_hours, last_flight_hours FROM unit_summary ORDER BY serial",
        )
        .fetch_all(&self.pool)
        .await?;
        rows.iter()
            .map(|r| {
                Ok(DueRow {
                    serial: r.try_get("serial")?,
                    due_state: r.try_get("due_state")?,
                    published_at: r.try_get("published_at")?,
                    published_hours: r.try_get("published_hours")?,
                    last_flight_hours: r.try_get("last_flight_hours")?,
                })
            })
            .collect()
    }

    async fn write_summaries(&self, rows: &[(UnitSummaryRow, Vec<AlertRow>)]) -> StoreResult<()> {
        self.write_summary_rows(rows).await
    }

    async fn refresh_summary(&self, job: &SummaryJob<'_>) -> StoreResult<()> {
        let mut tx = self.begin_write().await?;
        apply_summary(&mut tx, job).await?;
        tx.commit().await?;
        Ok(())
    }

    async fn unit_alerts(&self, serial: Option<&str>) -> StoreResult<Vec<AlertRow>> {
        self.unit_alert_rows(serial).await
    }

    async fn alerts_of_units(&self, serials: &[&str]) -> StoreResult<Vec<AlertRow>> {
        let rows = sqlx::query(concat!(
            "SELECT ",
            alert_columns!(),
            " FROM unit_alerts WHERE serial = ANY($1) ORDER BY serial, kind, sensor"
        ))
        .bind(serials)
        .fetch_all(&self.pool)
        .await?;
        rows.iter().map(alert_row).collect()
    }

    async fn summaries_page(
        &self,
        filter: &FleetFilter,
        order: UnitOrder,
        after: Option<UnitKey>,
        limit: i64,
    ) -> StoreResult<Vec<(UnitSummaryRow, UnitKey)>> {
        self.summary_rows_page(filter, order, after, limit).await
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

    async fn write_fleet(
        &self,
        fleet: &FleetWrite,
        summary: Option<&SummaryJob<'_>>,
    ) -> StoreResult<()> {
        let mut tx = self.begin_write().await?;
        apply_fleet(&mut tx, fleet).await?;
        if let Some(job) = summary {
            apply_summary(&mut tx, job).await?;
        }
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
             WHERE unit_id = $1 AND (at_ms, source) < ($2, $3) ORDER BY at_ms DESC, source DESC LIMIT $4"))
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
                 WHERE unit_id = $1 AND (at_ms, source) < ($2, $3) AND (at_ms, source) >= \
                 (SELECT at_ms, source FROM fleet_ledger WHERE unit_id = $4 AND (at_ms, source) < ($5, $6) \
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
             WHERE unit_id = $1 AND (at_ms, source) >= ($2, $3) ORDER BY at_ms, source"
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

    async fn ledger_flight_times(
        &self,
        unit_id: i64,
        from_ms: i64,
        (at_ms, source): (i64, &str),
    ) -> StoreResult<Vec<(i64, f64, f64)>> {
        let rows = sqlx::query(
            "SELECT at_ms, hours, duration_h FROM fleet_ledger \
             WHERE unit_id = $1 AND at_ms >= $2 AND (at_ms, source) < ($3, $4) AND flight_id IS NOT NULL \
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
             WHERE unit_id = $1 AND at_ms >= $2 AND at_ms < $3 ORDER BY at_ms, source"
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

    async fn add_reset_event(
        &self,
        unit_id: i64,
        kind: ResetKind,
        occurred_at: Timestamp,
        note: Option<&str>,
        by: &str,
        work_order: &WorkOrder,
    ) -> StoreResult<ResetEvent> {
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.begin_write().await?;
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO reset_events (unit_id, kind, occurred_at, note, created_by, created_at) VALUES ($1, $2, $3, $4, $5, $6) RETURNING id",
        )
        .bind(unit_id)
        .bind(kind)
        .bind(occurred_at)
        .bind(note)
        .bind(by)
        .bind(now)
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
                unit_serial: Some(serial.as_str()),
                version: None,
                work_order: Some(work_order.as_str()),
                reason: Some(&reason),
            },
        )
        .await?;
        tx.commit().await?;
        Ok(ResetEvent {
            id,
            unit_serial: serial,
            kind,
            occurred_at,
            note: note.map(Into::into),
            created_by: by.into(),
            created_at: now,
        })
    }

    async fn reset_events(&self, unit_id: i64) -> StoreResult<Vec<ResetEvent>> {
        Ok(sqlx::query_as(
            "SELECT r.id, u.serial AS unit_serial, r.kind, r.occurred_at, r.note, r.created_by, r.created_at \
             FROM reset_events r JOIN units u ON u.id = r.unit_id WHERE r.unit_id = $1 ORDER BY r.occurred_at, r.id",
        )
        .bind(unit_id)
        .fetch_all(&self.pool)
        .await?)
    }
}

fn ledger_row(r: &sqlx::postgres::PgRow) -> StoreResult<LedgerRow> {
    Ok(LedgerRow::from_row(r)?)
}

fn unit_fleet_row(r: &sqlx::postgres::PgRow) -> StoreResult<UnitFleetRow> {
    Ok(UnitFleetRow::from_row(r)?)
}

/// A fleet write inside the caller's transaction: the revision check first (compare-and-swap:
/// a write computed from a state that another writer has since replaced is refused whole),
/// then the ledger rows and the new state.
pub(super) async fn apply_fleet(tx: &mut sqlx::PgConnection, w: &FleetWrite) -> StoreResult<()> {
    let st = &w.state;
    let current: Option<i64> =
        sqlx::query_scalar("SELECT revision FROM unit_fleet WHERE unit_id = $1")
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
        sqlx::query("DELETE FROM fleet_ledger WHERE unit_id = $1")
            .bind(st.unit_id)
            .execute(&mut *tx)
            .await?;
    }
    for chunk in w.rows.chunks(ROWS_PER_STATEMENT) {
        let mut q = sqlx::QueryBuilder::<Postgres>::new(concat!(
            "INSERT INTO fleet_ledger (unit_id, ",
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
        q.push(
            " ON CONFLICT (unit_id, at_ms, source) DO UPDATE SET flight_id = EXCLUDED.flight_id, \
             reset_id = EXCLUDED.reset_id, hours = EXCLUDED.hours, duration_h = EXCLUDED.duration_h, \
             meter_h = EXCLUDED.meter_h, core_suspect = EXCLUDED.core_suspect, input = EXCLUDED.input, \
             nis = EXCLUDED.nis, suspect = EXCLUDED.suspect, step_change = EXCLUDED.step_change, \
             state = EXCLUDED.state, filtered = EXCLUDED.filtered, smoothed = EXCLUDED.smoothed",
        );
        q.build().execute(&mut *tx).await?;
    }
    // The entries before a new one only change their smoothing: one statement per chunk.
    for chunk in w.smoothed.chunks(ROWS_PER_STATEMENT) {
        let mut q = sqlx::QueryBuilder::<Postgres>::new("WITH v (at_ms, source, smoothed) AS (");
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
        "INSERT INTO unit_fleet (",
        unit_fleet_columns!(),
        ", updated_at) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18) \
         ON CONFLICT (unit_id) DO UPDATE SET revision = EXCLUDED.revision, flights_done = EXCLUDED.flights_done, \
         resets = EXCLUDED.resets, entries = EXCLUDED.entries, state = EXCLUDED.state, \
         last_entry_is_reset = EXCLUDED.last_entry_is_reset, last_suspect = EXCLUDED.last_suspect, \
         last_core_suspect = EXCLUDED.last_core_suspect, last_step_change = EXCLUDED.last_step_change, \
         last_nis = EXCLUDED.last_nis, last_flight_id = EXCLUDED.last_flight_id, last_flight_at = EXCLUDED.last_flight_at, \
         last_flight_hours = EXCLUDED.last_flight_hours, last_flight_version = EXCLUDED.last_flight_version, \
         last_flight_has_meter = EXCLUDED.last_flight_has_meter, utilisation_h_per_day = EXCLUDED.utilisation_h_per_day, \
         updated_at = EXCLUDED.updated_at"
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

// ---- The fleet summary: runtime queries over the summary tables. ----

/// The key expressions of a unit order, ascending, the serial last: written exactly as the
/// expression indexes of `migrations/postgres/` are, so that the planner can read each order
/// off its index (held by the SQLite backend's plan test there; not checked on this one).
fn sort_keys(sort: UnitSort) -> &'static [&'static str] {
    const BIAS: [&[&str]; 5] = [
        &["-COALESCE(t.abs_bias_0, -1)", "t.serial"],
        &["-COALESCE(t.abs_bias_1, -1)", "t.serial"],
        &["-COALESCE(t.abs_bias_2, -1)", "t.serial"],
        &["-COALESCE(t.abs_bias_3, -1)", "t.serial"],
        &["-COALESCE(t.abs_bias_4, -1)", "t.serial"],
    ];
    match sort {
        UnitSort::Serial => &["t.serial"],
        UnitSort::Aircraft => &[
            "(t.aircraft_registration IS NULL)::int",
            "COALESCE(t.aircraft_registration, '')",
            "COALESCE(t.position, 0)",
            "t.serial",
        ],
        UnitSort::Position => &[
            "(t.position IS NULL)::int",
            "COALESCE(t.position, 0)",
            "COALESCE(t.aircraft_registration, '')",
            "t.serial",
        ],
        UnitSort::Class => &["t.sensor_class", "t.part_number", "t.serial"],
        UnitSort::Published => &["COALESCE(t.published_at, '')", "t.serial"],
        UnitSort::Due => &["t.sort_due", "t.serial"],
        UnitSort::Approvals => &["-t.pending_approvals", "t.serial"],
        UnitSort::LastFlight => &["t.last_flight_at_ms", "t.serial"],
        UnitSort::FlaggedFlights => &["-(t.flights_suspect + t.flights_rejected)", "t.serial"],
        UnitSort::Worst => &["-t.sort_worst", "t.serial"],
        UnitSort::Forecast => &["t.sort_forecast_h", "t.serial"],
        UnitSort::Bias(i) => BIAS.get(i).copied().unwrap_or(&["t.serial"]),
        UnitSort::Alerts => &[
            "-((t.alert_mask & 1) + ((t.alert_mask >> 1) & 1) + ((t.alert_mask >> 2) & 1) + ((t.alert_mask >> 3) & 1) \
              + ((t.alert_mask >> 4) & 1) + ((t.alert_mask >> 5) & 1) + ((t.alert_mask >> 6) & 1) + ((t.alert_mask >> 7) & 1))",
            "t.serial",
        ],
    }
}

/// The read of a page of summaries in `order` (parameters: 1–8 the filter, 9 the limit,
/// 10… the key to continue after, when `after`).
fn summary_page_sql(order: UnitOrder, after: bool) -> String {
    SummaryPageSql {
        columns: summary_columns!(),
        filter: FILTER_SQL,
        silent: SILENT_SQL,
        no_kinds: "$4::text IS NULL",
        param: '$',
    }
    .page(sort_keys(order.sort), order, after)
}

/// A row's sort key, read back from its `sort_key_{i}` columns as the database typed them.
fn sort_key_of(r: &sqlx::postgres::PgRow, n: usize) -> StoreResult<UnitKey> {
    use sqlx::{TypeInfo, ValueRef};
    (0..n)
        .map(|i| {
            let name = format!("sort_key_{i}");
            let kind = r.try_get_raw(name.as_str())?.type_info().name().to_string();
            Ok(match kind.as_str() {
                "INT8" => KeyValue::Int(r.try_get(name.as_str())?),
                "INT4" => KeyValue::Int(r.try_get::<i32, _>(name.as_str())?.into()),
                "FLOAT8" => KeyValue::Real(r.try_get(name.as_str())?),
                "TEXT" => KeyValue::Text(r.try_get(name.as_str())?),
                other => {
                    return Err(StoreError::Corrupt(format!(
                        "sort key {name} is {other}, not a value"
                    )));
                }
            })
        })
        .collect()
}

/// The filter's narrowing of table alias `t` (parameters $1–$3 and $8, the search prefix). Every dynamic query below
/// is assembled from these constants and literal `match` arms only, every value is bound,
/// never formatted in — hence `AssertSqlSafe`.
// ILIKE: a search matches regardless of case, as SQLite's LIKE does for ASCII.
const FILTER_SQL: &str = "($1::text IS NULL OR t.aircraft_registration = $1) AND ($2::text IS NULL OR t.part_number = $2) AND ($3::text IS NULL OR t.sensor_class = $3) \
     AND ($8::text IS NULL OR t.serial ILIKE $8 ESCAPE '\\' OR t.aircraft_registration ILIKE $8 ESCAPE '\\')";

/// A unit is silent (parameters $6 = wanted, $7 = before).
const SILENT_SQL: &str = "($6 AND t.last_flight_at_ms BETWEEN 1 AND $7)";

/// Binds $1–$8 of a fleet filter, in order.
fn bind_filter<'q>(
    q: sqlx::query::Query<'q, Postgres, sqlx::postgres::PgArguments>,
    f: &'q FleetFilter,
) -> sqlx::query::Query<'q, Postgres, sqlx::postgres::PgArguments> {
    q.bind(f.aircraft.as_deref())
        .bind(f.part_number.as_deref())
        .bind(f.sensor_class.as_deref())
        .bind(f.kinds_csv())
        .bind(f.kind_mask)
        .bind(f.wants_silent())
        .bind(f.silent_before_ms)
        .bind(f.search_pattern())
}

fn summary_row(r: &sqlx::postgres::PgRow) -> StoreResult<UnitSummaryRow> {
    super::super::fleet::summary_row_from!(r)
}

fn alert_row(r: &sqlx::postgres::PgRow) -> StoreResult<AlertRow> {
    super::super::fleet::alert_row_from!(r)
}

async fn fleet_state_on(
    c: &mut sqlx::PgConnection,
    unit_id: i64,
) -> StoreResult<Option<UnitFleetRow>> {
    let row = sqlx::query(concat!(
        "SELECT ",
        unit_fleet_columns!(),
        " FROM unit_fleet WHERE unit_id = $1"
    ))
    .bind(unit_id)
    .fetch_optional(&mut *c)
    .await?;
    row.as_ref().map(unit_fleet_row).transpose()
}

async fn unit_alerts_on(
    c: &mut sqlx::PgConnection,
    serial: Option<&str>,
) -> StoreResult<Vec<AlertRow>> {
    let q = match serial {
        Some(serial) => sqlx::query(concat!(
            "SELECT ",
            alert_columns!(),
            " FROM unit_alerts WHERE serial = $1 ORDER BY serial, kind, sensor"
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
pub(super) async fn apply_summary(
    tx: &mut sqlx::PgConnection,
    job: &SummaryJob<'_>,
) -> StoreResult<()> {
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
    let (row, alerts) = (job.summarize)(job.unit, &sources, &job.due)?;
    write_one_summary(tx, &row, &alerts).await?;
    bump_summary_generation(tx).await
}

/// Every summary write moves the generation the cached fleet trends are keyed by.
async fn bump_summary_generation(tx: &mut sqlx::PgConnection) -> StoreResult<()> {
    sqlx::query("UPDATE summary_generation SET n = n + 1 WHERE id = 1")
        .execute(&mut *tx)
        .await?;
    Ok(())
}

/// One unit's summary and alerts, inside the caller's transaction.
async fn write_one_summary(
    tx: &mut sqlx::PgConnection,
    row: &UnitSummaryRow,
    alerts: &[AlertRow],
) -> StoreResult<()> {
    let mut q = sqlx::query(concat!(
            "INSERT INTO unit_summary (",
            summary_columns!(),
            // flights_rejected as the flights say (the unit's id bound again).
            ", updated_at) VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15, $16, $17, $18, $19, $20, $21, $22, $23, $24, $25, $26, $27, $28, $29, $30, $31, $32, $33, $34, $35, \
             COALESCE((SELECT n FROM flight_counts WHERE status = 'rejected' AND unit_id = $36), 0), $37) \
             ON CONFLICT (unit_id) DO UPDATE SET ",
            summary_updates!()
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
        .bind(&row.due_state)
        .bind(row.sort_due)
        .bind(row.due_at)
        .bind(row.published_hours)
        .bind(row.last_flight_hours)
        .bind(&row.last_verdict)
        .bind(row.flights_suspect)
        .bind(row.unit_id)
        .bind(Timestamp::now())
        .execute(&mut *tx)
        .await?;
    sqlx::query("DELETE FROM unit_alerts WHERE serial = $1")
        .bind(&row.serial)
        .execute(&mut *tx)
        .await?;
    for a in alerts {
        sqlx::query(concat!(
            "INSERT INTO unit_alerts (",
            alert_columns!(),
            ") VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10)"
        ))
        .bind(&a.serial)
        .bind(a.kind)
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

impl PgStore {
    async fn write_summary_rows(
        &self,
        rows: &[(UnitSummaryRow, Vec<AlertRow>)],
    ) -> StoreResult<()> {
        let mut tx = self.begin_write().await?;
        for (row, alerts) in rows {
            write_one_summary(&mut tx, row, alerts).await?;
        }
        bump_summary_generation(&mut tx).await?;
        tx.commit().await?;
        Ok(())
    }

    async fn unit_alert_rows(&self, serial: Option<&str>) -> StoreResult<Vec<AlertRow>> {
        unit_alerts_on(&mut *self.pool.acquire().await?, serial).await
    }

    async fn summary_rows_page(
        &self,
        f: &FleetFilter,
        order: UnitOrder,
        after: Option<UnitKey>,
        limit: i64,
    ) -> StoreResult<Vec<(UnitSummaryRow, UnitKey)>> {
        let keys = sort_keys(order.sort);
        if let Some(k) = after.as_ref().filter(|k| k.len() != keys.len()) {
            return Err(StoreError::Conflict(format!(
                "a key of {} values continues no page sorted by {}",
                k.len(),
                order.sort.name()
            )));
        }
        let sql = summary_page_sql(order, after.is_some());
        let mut q = bind_filter(sqlx::query(sqlx::AssertSqlSafe(sql)), f).bind(limit);
        for v in after.into_iter().flatten() {
            q = match v {
                KeyValue::Int(i) => q.bind(i),
                KeyValue::Real(x) => q.bind(x),
                KeyValue::Text(t) => q.bind(t),
            };
        }
        let rows = q.fetch_all(&self.pool).await?;
        rows.iter()
            .map(|r| Ok((summary_row(r)?, sort_key_of(r, keys.len())?)))
            .collect()
    }

    async fn alert_rows_page(
        &self,
        f: &FleetFilter,
        sort: AlertSort,
        after: Option<AlertKey>,
        limit: i64,
    ) -> StoreResult<Vec<AlertRow>> {
        // Two keyset reads, each in its own index order and each at most a page, merged here:
        // a union sorted by the database would sort every matching alert of the fleet for one page.
        let (stored_keyset, stored_order, silent_keyset, silent_order) = match sort {
            AlertSort::Unit => (
                "(t.serial, t.kind, t.sensor) > ($10, $11, $12)",
                "t.serial, t.kind, t.sensor",
                "(t.serial, 'silent_unit', '') > ($10, $11, $12)",
                "t.serial",
            ),
            AlertSort::Since => (
                "(t.since_ms, t.serial, t.kind, t.sensor) > ($9, $10, $11, $12)",
                "t.since_ms, t.serial, t.kind, t.sensor",
                "(t.last_flight_at_ms + $13, t.serial, 'silent_unit', '') > ($9, $10, $11, $12)",
                "t.last_flight_at_ms, t.serial",
            ),
        };
        let stored = format!(
            "SELECT {} FROM unit_alerts t WHERE {FILTER_SQL} AND ($4::text IS NULL OR strpos($4, ',' || t.kind || ',') > 0) \
             AND ($10::text IS NULL OR {stored_keyset}) ORDER BY {stored_order} LIMIT $14",
            alert_columns!()
        );
        let silent = format!(
            "SELECT t.serial, 'silent_unit' AS kind, '' AS sensor, t.unit_id, t.part_number, t.sensor_class, \
                    t.aircraft_registration, '' AS reason, t.last_flight_at AS since, t.last_flight_at_ms + $13 AS since_ms \
             FROM unit_summary t WHERE {FILTER_SQL} AND {SILENT_SQL} AND ($10::text IS NULL OR {silent_keyset}) \
             ORDER BY {silent_order} LIMIT $14"
        );
        let (since_ms, serial, kind, sensor) = match after {
            Some((a, b, c, d)) => (Some(a), Some(b), Some(c), Some(d)),
            None => (None, None, None, None),
        };
        let mut out = Vec::new();
        for (sql, wanted) in [(stored, true), (silent, f.wants_silent())] {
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
        Ok(super::super::fleet::merge_alert_pages(out, sort, limit))
    }

    async fn alert_count_rows(&self, f: &FleetFilter) -> StoreResult<Vec<(String, i64)>> {
        let sql = format!(
            "SELECT t.kind AS kind, COUNT(*) AS n FROM unit_alerts t WHERE {FILTER_SQL} \
               AND ($4::text IS NULL OR strpos($4, ',' || t.kind || ',') > 0) GROUP BY t.kind \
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

    async fn summary_figure_rows(&self) -> StoreResult<Vec<SummaryFigures>> {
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

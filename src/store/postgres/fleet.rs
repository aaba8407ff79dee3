//! The fleet ledger, unit states, resets, summaries and alerts in PostgreSQL.

use super::super::fleet::SummaryPageSql;
use super::compensation::{latest_published_on, pending_approvals_on};
use super::registry::installation_on;
use super::*;
use crate::store::text_column::{read, read_opt};

// The column lists the statements assembled at run time name (their rows are read by name).

macro_rules! summary_columns {
    () => {
        "unit_id, serial, part_number, sensor_class, aircraft_registration, position, last_flight_id, last_flight_at, last_flight_at_ms, alert_mask, sort_worst, sort_forecast_h, forecast_date, published_version, published_at, pending_approvals, abs_bias_0, abs_bias_1, abs_bias_2, abs_bias_3, abs_bias_4, drift_0, drift_1, drift_2, drift_3, drift_4, sensors_json, fleet_revision, due_state, sort_due, due_at, published_hours, last_flight_hours, last_verdict, flights_suspect, flights_rejected"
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

#[async_trait]
impl FleetStore for PgStore {
    async fn due_rows(&self) -> StoreResult<Vec<DueRow>> {
        pg::fleet::due_rows(&self.pool)
            .await?
            .into_iter()
            .map(|r| {
                Ok(DueRow {
                    published_at: read_opt("published_at", r.published_at.as_deref())?,
                    serial: r.serial,
                    due_state: r.due_state,
                    published_hours: r.published_hours,
                    last_flight_hours: r.last_flight_hours,
                })
            })
            .collect()
    }

    async fn write_summaries(&self, rows: &[(UnitSummaryRow, Vec<AlertRow>)]) -> StoreResult<()> {
        self.write_summary_rows(rows).await
    }

    async fn summaries_rewritten(&self) -> StoreResult<()> {
        Ok(pg::fleet::vacuum_summaries(&self.pool).await?)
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
        let serials: Vec<String> = serials.iter().map(|s| s.to_string()).collect();
        alerts(pg::fleet::alerts_of_units(&self.pool, &serials).await?)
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
        Ok(pg::fleet::summary_generation(&self.pool).await?)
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
        pg::fleet::all_fleet_states(&self.pool)
            .await?
            .into_iter()
            .map(fleet_state)
            .collect()
    }

    async fn ledger_around(
        &self,
        unit_id: i64,
        (at_ms, source): (i64, &str),
        n: i64,
    ) -> StoreResult<(Vec<LedgerRow>, Vec<LedgerRow>)> {
        let mut before =
            ledger(pg::fleet::ledger_before(&self.pool, unit_id, (at_ms, source), n).await?);
        before.reverse();
        if let Some(first) = before.first().filter(|r| r.state.is_none()) {
            // The states between checkpoints are replayed: read back to the one before.
            let key = (first.at_ms, first.source.as_str());
            let mut gap =
                ledger(pg::fleet::ledger_back_to_checkpoint(&self.pool, unit_id, key).await?);
            gap.append(&mut before);
            before = gap;
        }
        let after = ledger(pg::fleet::ledger_from(&self.pool, unit_id, (at_ms, source)).await?);
        Ok((before, after))
    }

    async fn ledger_flight_times(
        &self,
        unit_id: i64,
        from_ms: i64,
        (at_ms, source): (i64, &str),
    ) -> StoreResult<Vec<(i64, f64, f64)>> {
        Ok(pg::fleet::ledger_flight_times(&self.pool, unit_id, from_ms, (at_ms, source)).await?)
    }

    async fn ledger(
        &self,
        unit_id: i64,
        from_ms: Option<i64>,
        to_ms: Option<i64>,
    ) -> StoreResult<Vec<LedgerRow>> {
        // The take-off time is the entry's own `at_ms`: no join, one range scan.
        let (from_ms, to_ms) = (from_ms.unwrap_or(i64::MIN), to_ms.unwrap_or(i64::MAX));
        Ok(ledger(
            pg::fleet::ledger_range(&self.pool, unit_id, from_ms, to_ms).await?,
        ))
    }

    async fn fleet_watermarks(&self) -> StoreResult<Vec<FleetWatermark>> {
        Ok(pg::fleet::watermarks(&self.pool)
            .await?
            .into_iter()
            .map(|r| FleetWatermark {
                unit_id: r.unit_id,
                flights_done: r.done,
                resets: r.resets,
                stored: r.stored_done.zip(r.stored_resets),
            })
            .collect())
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
        let (occurred, created) = (occurred_at.stored(), now.stored());
        let row = pg::fleet::NewResetRow {
            unit_id,
            kind: kind.as_str(),
            occurred_at: &occurred,
            note,
            created_by: by,
            created_at: &created,
        };
        let id = pg::fleet::insert_reset_event(&mut *tx, &row).await?;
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
        pg::fleet::reset_events(&self.pool, unit_id)
            .await?
            .into_iter()
            .map(|r| {
                Ok(ResetEvent {
                    id: r.id,
                    unit_serial: read("unit serial", &r.unit_serial)?,
                    kind: read("reset kind", &r.kind)?,
                    occurred_at: read("occurred_at", &r.occurred_at)?,
                    note: r.note,
                    created_by: r.created_by,
                    created_at: read("created_at", &r.created_at)?,
                })
            })
            .collect()
    }
}

/// Ledger rows as the store's (the same plain columns).
fn ledger(rows: Vec<pg::fleet::LedgerRow>) -> Vec<LedgerRow> {
    rows.into_iter()
        .map(|r| LedgerRow {
            at_ms: r.at_ms,
            source: r.source,
            flight_id: r.flight_id,
            reset_id: r.reset_id,
            hours: r.hours,
            duration_h: r.duration_h,
            meter_h: r.meter_h,
            core_suspect: r.core_suspect,
            input: r.input,
            nis: r.nis,
            suspect: r.suspect,
            step_change: r.step_change,
            state: r.state,
            filtered: r.filtered,
            smoothed: r.smoothed,
        })
        .collect()
}

fn fleet_state(r: pg::fleet::UnitFleetRow) -> StoreResult<UnitFleetRow> {
    Ok(UnitFleetRow {
        last_flight_at: read_opt("last_flight_at", r.last_flight_at.as_deref())?,
        unit_id: r.unit_id,
        revision: r.revision,
        flights_done: r.flights_done,
        resets: r.resets,
        entries: r.entries,
        state: r.state,
        last_entry_is_reset: r.last_entry_is_reset,
        last_suspect: r.last_suspect,
        last_core_suspect: r.last_core_suspect,
        last_step_change: r.last_step_change,
        last_nis: r.last_nis,
        last_flight_id: r.last_flight_id,
        last_flight_hours: r.last_flight_hours,
        last_flight_version: r.last_flight_version,
        last_flight_has_meter: r.last_flight_has_meter,
        utilisation_h_per_day: r.utilisation_h_per_day,
    })
}

/// Stored alerts as the store's: the instant from the millisecond column (the text one is
/// for people reading the database).
fn alerts(rows: Vec<pg::fleet::AlertRow>) -> StoreResult<Vec<AlertRow>> {
    rows.into_iter()
        .map(|r| {
            Ok(AlertRow {
                kind: read("alert kind", &r.kind)?,
                since: Timestamp::from_unix_ms(r.since_ms),
                serial: r.serial,
                sensor: r.sensor,
                unit_id: r.unit_id,
                part_number: r.part_number,
                sensor_class: r.sensor_class,
                aircraft_registration: r.aircraft_registration,
                reason: r.reason,
            })
        })
        .collect()
}

/// A fleet write inside the caller's transaction: the revision check first (compare-and-swap:
/// a write computed from a state that another writer has since replaced is refused whole),
/// then the ledger rows and the new state.
pub(super) async fn apply_fleet(tx: &mut sqlx::PgConnection, w: &FleetWrite) -> StoreResult<()> {
    let st = &w.state;
    let current = pg::fleet::fleet_revision(&mut *tx, st.unit_id).await?;
    if !w.replace_ledger && current != w.expected_revision {
        return Err(StoreError::Conflict(format!(
            "the fleet state of unit {} changed while this flight was fused",
            st.unit_id
        )));
    }
    if w.replace_ledger {
        pg::fleet::delete_ledger(&mut *tx, st.unit_id).await?;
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
    let row = pg::fleet::UnitFleetRow {
        unit_id: st.unit_id,
        revision: current.unwrap_or(0) + 1,
        flights_done: st.flights_done,
        resets: st.resets,
        entries: st.entries,
        state: st.state.clone(),
        last_entry_is_reset: st.last_entry_is_reset,
        last_suspect: st.last_suspect,
        last_core_suspect: st.last_core_suspect,
        last_step_change: st.last_step_change,
        last_nis: st.last_nis,
        last_flight_id: st.last_flight_id.clone(),
        last_flight_at: st.last_flight_at.map(Timestamp::stored),
        last_flight_hours: st.last_flight_hours,
        last_flight_version: st.last_flight_version,
        last_flight_has_meter: st.last_flight_has_meter,
        utilisation_h_per_day: st.utilisation_h_per_day,
    };
    pg::fleet::upsert_fleet_state(&mut *tx, &row, &Timestamp::now().stored()).await?;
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

/// A statement of the fleet's filter, planned for the values it is run with: never a named
/// prepared statement, whose generic plan (chosen by PostgreSQL after five runs, for its lower
/// estimate) cannot drop the `$n IS NULL OR …` arms of a filter not given, and reads every
/// unit's row where the plan for the values reads only an index (measured at 10 000 units:
/// the alert counts 25 ms generic, 4 ms planned for their values).
fn filtered_query(
    sql: String,
) -> sqlx::query::Query<'static, Postgres, sqlx::postgres::PgArguments> {
    sqlx::query(sqlx::AssertSqlSafe(sql)).persistent(false)
}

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
    pg::fleet::fleet_state(c, unit_id)
        .await?
        .map(fleet_state)
        .transpose()
}

async fn unit_alerts_on(
    c: &mut sqlx::PgConnection,
    serial: Option<&str>,
) -> StoreResult<Vec<AlertRow>> {
    alerts(match serial {
        Some(serial) => pg::fleet::alerts_of_unit(c, serial).await?,
        None => pg::fleet::all_alerts(c).await?,
    })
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
    Ok(pg::fleet::bump_summary_generation(tx).await?)
}

/// One unit's summary and alerts, inside the caller's transaction.
async fn write_one_summary(
    tx: &mut sqlx::PgConnection,
    row: &UnitSummaryRow,
    alerts: &[AlertRow],
) -> StoreResult<()> {
    let (last_flight_at, published_at, due_at) = (
        row.last_flight_at.map(Timestamp::stored),
        row.published_at.map(Timestamp::stored),
        row.due_at.map(Timestamp::stored),
    );
    let now = Timestamp::now().stored();
    let summary = pg::fleet::SummaryRow {
        unit_id: row.unit_id,
        serial: &row.serial,
        part_number: &row.part_number,
        sensor_class: &row.sensor_class,
        aircraft_registration: row.aircraft_registration.as_deref(),
        position: row.position,
        last_flight_id: row.last_flight_id.as_deref(),
        last_flight_at: last_flight_at.as_deref(),
        last_flight_at_ms: row.last_flight_at_ms,
        alert_mask: row.alert_mask,
        sort_worst: row.sort_worst,
        sort_forecast_h: row.sort_forecast_h,
        forecast_date: row.forecast_date.as_deref(),
        published_version: row.published_version,
        published_at: published_at.as_deref(),
        pending_approvals: row.pending_approvals,
        abs_bias: row.abs_bias,
        drift: row.drift,
        sensors_json: &row.sensors_json,
        fleet_revision: row.fleet_revision,
        due_state: &row.due_state,
        sort_due: row.sort_due,
        due_at: due_at.as_deref(),
        published_hours: row.published_hours,
        last_flight_hours: row.last_flight_hours,
        last_verdict: row.last_verdict.as_deref(),
        flights_suspect: row.flights_suspect,
        updated_at: &now,
    };
    pg::fleet::upsert_summary(&mut *tx, &summary).await?;
    pg::fleet::delete_alerts_of(&mut *tx, &row.serial).await?;
    for a in alerts {
        let alert = pg::fleet::AlertRow {
            serial: a.serial.clone(),
            kind: a.kind.as_str().to_string(),
            sensor: a.sensor.clone(),
            unit_id: a.unit_id,
            part_number: a.part_number.clone(),
            sensor_class: a.sensor_class.clone(),
            aircraft_registration: a.aircraft_registration.clone(),
            reason: a.reason.clone(),
            since: a.since.stored(),
            since_ms: a.since.unix_ms(),
        };
        pg::fleet::insert_alert(&mut *tx, &alert).await?;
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
        let mut q = bind_filter(filtered_query(sql), f).bind(limit);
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
            let rows = bind_filter(filtered_query(sql), f)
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
        let rows = bind_filter(filtered_query(sql), f)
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
        Ok(pg::fleet::figures(&self.pool)
            .await?
            .into_iter()
            .map(|r| SummaryFigures {
                abs_bias: [
                    r.abs_bias_0,
                    r.abs_bias_1,
                    r.abs_bias_2,
                    r.abs_bias_3,
                    r.abs_bias_4,
                ],
                drift: [r.drift_0, r.drift_1, r.drift_2, r.drift_3, r.drift_4],
                serial: r.serial,
                part_number: r.part_number,
                sensor_class: r.sensor_class,
            })
            .collect())
    }
}

//! The stored per-unit fleet summary (docs/fleet-state.md): each unit's current biases and σ,
//! drifts, forecast, active alerts with since-when, published version, pending approvals,
//! last flight and installation, rewritten whenever one of its inputs changes (a flight, a
//! reset, a publish, an approval, a revoke, an installation). The fleet page, the fleet
//! alerts and the fleet trends read these rows, never a history; the silent-unit alert,
//! the only rule that changes with the clock alone, is evaluated at read from stored times.

use crate::fleet::alerts::{AlertKind, SILENT_DAYS, SILENT_MS};
use crate::fleet::calendar::unix_ms;
use crate::fleet::due::{Due, DueFacts, DuePolicy, DueState, due as fleet_due};
use crate::service::fleet::views::{AlertJson, SensorTrend, UnitView, alerts_of, trend_of};
use crate::service::state::Shared;
use crate::service::wire::stored_as_found;
use crate::store::{
    AlertRow, CompensationSet, FleetFilter, Installation, NO_FORECAST_H, Serial, Store,
    StoreResult, SummaryJob, SummarySources, Timestamp, Unit, UnitSummaryRow,
};
use crate::store::{DueRow, NO_DUE};
use std::collections::HashMap;
use time::OffsetDateTime;

/// Everything a unit's summary is computed from (all stored rows, read by [`refresh`]).
pub struct SummaryInputs<'a> {
    pub unit: &'a Unit,
    pub view: &'a UnitView,
    pub installation: Option<Installation>,
    pub published: Option<CompensationSet>,
    pub pending_approvals: i64,
    /// The alerts stored before, whose since-when carries over while they hold.
    pub prior: &'a [AlertRow],
    /// The calibration due-date policy.
    pub due: &'a DuePolicy,
}

/// The due facts of a unit: its published set's publish (and the hours then, from the
/// publish's as-found record) and its hours at the last flight.
pub fn due_facts(published: Option<&CompensationSet>, view: &UnitView) -> DueFacts {
    DueFacts {
        published_at_ms: published
            .and_then(|p| p.published_at)
            .map(Timestamp::unix_ms),
        hours_at_publish: published
            .and_then(stored_as_found)
            .and_then(|f| f.operating_hours),
        hours_now: view.row.as_ref().and_then(|r| r.last_flight_hours),
    }
}

/// The due alert of a unit due soon or overdue: since the clock made it so (the calendar
/// interval), else since the flight that did (the hours).
fn due_alert(
    d: &Due,
    last_flight_at: Option<Timestamp>,
    now: OffsetDateTime,
) -> Option<(AlertKind, AlertJson)> {
    let kind = match d.state {
        DueState::DueSoon => AlertKind::CalibrationDueSoon,
        DueState::Overdue => AlertKind::CalibrationOverdue,
        DueState::NoSet | DueState::Current => return None,
    };
    let since = d
        .since_ms
        .map(Timestamp::from_unix_ms)
        .or(last_flight_at)
        .unwrap_or_else(|| Timestamp::from_unix_ms(unix_ms(now)));
    let when = d
        .due_at_ms
        .map(|t| format!("; due {}", Timestamp::from_unix_ms(t).time().date()))
        .unwrap_or_default();
    Some((
        kind,
        AlertJson {
            unit_serial: String::new(),
            sensor: None,
            kind: kind.as_str().to_string(),
            reason: format!("{}{when}", d.reason),
            since,
        },
    ))
}

/// The bit of a stored alert kind in `alert_mask`.
pub fn kind_bit(k: AlertKind) -> i64 {
    1 << AlertKind::ALL.iter().position(|x| *x == k).unwrap_or(0)
}

/// A unit's summary row and its active stored alerts (pure; `now` only decides which alerts
/// are time-based and left to read time).
pub fn summarize(
    i: &SummaryInputs,
    now: OffsetDateTime,
) -> Result<(UnitSummaryRow, Vec<AlertRow>), serde_json::Error> {
    let u = i.unit;
    let row = i.view.row.as_ref();
    let last_flight_at = row.and_then(|r| r.last_flight_at);
    let last_ms = last_flight_at.map_or(0, Timestamp::unix_ms);
    let trend = trend_of(u, i.view, &[], None);
    let now_h = row.and_then(|r| r.last_flight_hours).unwrap_or(0.0);
    let mut abs_bias = [None; 5];
    let mut drift = [None; 5];
    let mut worst = -1.0_f64;
    let mut forecast: Option<(f64, Option<String>)> = None;
    for (k, st) in trend.sensors.iter().enumerate().take(5) {
        abs_bias[k] = st.current.as_ref().map(|c| c.value.abs());
        drift[k] = st.drift_per_1000h.as_ref().map(|d| d.value);
        if let Some(c) = &st.current {
            worst = worst.max(c.value.abs() / st.limit);
        }
        if let Some(h) = st.forecast.crossing_operating_hours {
            let ahead = h - now_h;
            if forecast.as_ref().is_none_or(|(best, _)| ahead < *best) {
                forecast = Some((ahead, st.forecast.crossing_date.clone()));
            }
        }
    }
    let published_version = i.published.as_ref().map(|p| p.version);
    let mut stored: Vec<(AlertKind, AlertJson)> = alerts_of(u, i.view, published_version, now)
        .into_iter()
        .filter_map(|a| AlertKind::parse(&a.kind).map(|k| (k, a)))
        .filter(|(k, _)| *k != AlertKind::SilentUnit)
        .collect();
    let facts = due_facts(i.published.as_ref(), i.view);
    let due = fleet_due(i.due, &facts, unix_ms(now));
    if let Some((kind, a)) = due_alert(&due, last_flight_at, now) {
        stored.push((kind, a));
    }
    let mut mask = 0;
    let alerts = stored
        .into_iter()
        .map(|(kind, a)| {
            mask |= kind_bit(kind);
            let sensor = a.sensor.unwrap_or_default();
            let since = i
                .prior
                .iter()
                .find(|p| p.kind == kind && p.sensor == sensor)
                .map_or_else(
                    || first_seen(kind, a.since, i.published.as_ref()),
                    |p| p.since,
                );
            AlertRow {
                serial: u.serial.to_string(),
                kind,
                sensor,
                unit_id: u.id,
                part_number: u.part_number.clone(),
                sensor_class: u.sensor_class.name.to_string(),
                aircraft_registration: i
                    .installation
                    .as_ref()
                    .map(|x| x.aircraft_registration.to_string()),
                reason: a.reason,
                since,
            }
        })
        .collect();
    let sensors: Vec<SensorTrend> = trend.sensors;
    let summary = UnitSummaryRow {
        unit_id: u.id,
        serial: u.serial.to_string(),
        part_number: u.part_number.clone(),
        sensor_class: u.sensor_class.name.to_string(),
        aircraft_registration: i
            .installation
            .as_ref()
            .map(|x| x.aircraft_registration.to_string()),
        position: i.installation.as_ref().map(|x| x.position),
        last_flight_id: row.and_then(|r| r.last_flight_id.clone()),
        last_flight_at,
        last_flight_at_ms: last_ms,
        alert_mask: mask,
        sort_worst: worst,
        sort_forecast_h: forecast.as_ref().map_or(NO_FORECAST_H, |f| f.0),
        forecast_date: forecast.and_then(|f| f.1),
        published_version,
        published_at: i.published.as_ref().and_then(|p| p.published_at),
        pending_approvals: i.pending_approvals,
        abs_bias,
        drift,
        sensors_json: serde_json::to_string(&sensors)?,
        fleet_revision: row.map_or(0, |r| r.revision),
        due_state: due.state.as_str().to_string(),
        sort_due: due.fraction_left.unwrap_or(NO_DUE),
        due_at: due.due_at_ms.map(Timestamp::from_unix_ms),
        published_hours: facts.hours_at_publish,
        last_flight_hours: facts.hours_now,
        last_verdict: row.filter(|r| r.last_flight_at.is_some()).map(|r| {
            if r.last_suspect || r.last_core_suspect {
                "suspect".to_string()
            } else {
                "accepted".to_string()
            }
        }),
        flights_suspect: i
            .view
            .state
            .as_ref()
            .map_or(0, |st| i64::try_from(st.suspects).unwrap_or(i64::MAX)),
        // Kept by the database from the flights' statuses; not written from here.
        flights_rejected: 0,
    };
    Ok((summary, alerts))
}

/// When a newly raised alert began: a stale set when the newer version was published, any
/// other at the flight that raised it.
fn first_seen(
    kind: AlertKind,
    flight_at: Timestamp,
    published: Option<&CompensationSet>,
) -> Timestamp {
    if kind == AlertKind::StaleSet {
        published.and_then(|p| p.published_at).unwrap_or(flight_at)
    } else {
        flight_at
    }
}

/// A unit's summary from its stored rows, now.
fn of_sources(
    u: &Unit,
    src: &SummarySources,
    due: &DuePolicy,
) -> StoreResult<(UnitSummaryRow, Vec<AlertRow>)> {
    let view = UnitView::of(src.fleet.clone());
    let inputs = SummaryInputs {
        unit: u,
        view: &view,
        installation: src.installation.clone(),
        published: src.published.clone(),
        pending_approvals: src.pending_approvals,
        prior: &src.prior,
        due,
    };
    Ok(summarize(&inputs, OffsetDateTime::now_utc())?)
}

/// How the store rewrites `u`'s summary inside a write transaction, from rows read there.
pub fn job(u: &Unit, due: DuePolicy) -> SummaryJob<'_> {
    SummaryJob {
        unit: u,
        due,
        summarize: of_sources,
    }
}

/// Recomputes and stores one unit's summary from its stored rows (one transaction).
pub async fn refresh(store: &dyn Store, u: &Unit, due: DuePolicy) -> StoreResult<()> {
    store.refresh_summary(&job(u, due)).await
}

/// [`refresh`] after a change that is already committed: a failure is logged, not returned —
/// the change stands, and the next change of the unit or the next start-up rewrites the row.
pub async fn refresh_after_change(s: &Shared, u: &Unit) {
    if let Err(e) = refresh(s.store.as_ref(), u, s.config.policy.due()).await {
        tracing::error!(unit = %u.serial, error = %e, "the unit's fleet summary was not updated");
    }
}

/// Units per transaction when every summary is rewritten.
const REFRESH_BATCH: usize = 500;

/// Start-up: every unit's summary rewritten from bulk reads (a summary is derived, so one
/// missed by a crash after its change committed, or made by an older version, is made right
/// here); the number of units.
pub async fn refresh_all(store: &dyn Store, due: &DuePolicy) -> StoreResult<usize> {
    let units = store.list_units().await?;
    let mut states: HashMap<i64, _> = store
        .all_fleet_states()
        .await?
        .into_iter()
        .map(|r| (r.unit_id, r))
        .collect();
    let mut installed: HashMap<Serial, Installation> = store
        .current_installations()
        .await?
        .into_iter()
        .map(|i| (i.unit_serial.clone(), i))
        .collect();
    let mut published: HashMap<Serial, CompensationSet> = store
        .all_latest_published()
        .await?
        .into_iter()
        .map(|c| (c.unit_serial.clone(), c))
        .collect();
    let pending: HashMap<i64, i64> = store.pending_approvals(None).await?.into_iter().collect();
    let mut prior: HashMap<i64, Vec<AlertRow>> = HashMap::new();
    for a in store.unit_alerts(None).await? {
        prior.entry(a.unit_id).or_default().push(a);
    }
    let now = OffsetDateTime::now_utc();
    for chunk in units.chunks(REFRESH_BATCH) {
        let rows: Vec<_> = chunk
            .iter()
            .map(|u| {
                let view = UnitView::of(states.remove(&u.id));
                summarize(
                    &SummaryInputs {
                        unit: u,
                        view: &view,
                        installation: installed.remove(&u.serial),
                        published: published.remove(&u.serial),
                        pending_approvals: pending.get(&u.id).copied().unwrap_or(0),
                        prior: prior.get(&u.id).map_or(&[], Vec::as_slice),
                        due,
                    },
                    now,
                )
            })
            .collect::<Result<_, _>>()?;
        store.write_summaries(&rows).await?;
    }
    store.summaries_rewritten().await?;
    Ok(units.len())
}

/// The filter a fleet list narrows to, with `now`'s silent-unit cut.
pub fn filter_at(
    search: Option<String>,
    aircraft: Option<String>,
    part_number: Option<String>,
    sensor_class: Option<String>,
    kinds: Vec<AlertKind>,
    now: OffsetDateTime,
) -> FleetFilter {
    let now_ms = unix_ms(now);
    FleetFilter {
        search,
        aircraft,
        part_number,
        sensor_class,
        kind_mask: kinds
            .iter()
            .filter(|k| **k != AlertKind::SilentUnit)
            .map(|k| kind_bit(*k))
            .fold(0, |a, b| a | b),
        kinds,
        silent_before_ms: now_ms - SILENT_MS,
        silent_after_ms: SILENT_MS,
    }
}

/// An alert row as served; a silent unit's reason worded at `now`.
pub fn alert_json(a: AlertRow, now: OffsetDateTime) -> AlertJson {
    let silent = a.kind == AlertKind::SilentUnit;
    let reason = if silent {
        let last_ms = a.since.unix_ms() - SILENT_MS;
        let now_ms = unix_ms(now);
        let days = (now_ms - last_ms) as f64 / 86_400_000.0;
        format!("no flight for {days:.0} days (more than {SILENT_DAYS:.0})")
    } else {
        a.reason
    };
    AlertJson {
        unit_serial: a.serial,
        sensor: (!a.sensor.is_empty()).then_some(a.sensor),
        kind: a.kind.as_str().to_string(),
        reason,
        since: a.since,
    }
}

/// The sensors of a summary row as stored (an unreadable row reads as none, never a 500).
pub fn sensors_of(row: &UnitSummaryRow) -> Vec<SensorTrend> {
    serde_json::from_str(&row.sensors_json).unwrap_or_else(|e| {
        tracing::error!(unit = %row.serial, error = %e, "stored fleet summary unreadable");
        Vec::new()
    })
}

/// A silent unit's alert row, as the alert list makes it at read.
pub fn silent_alert(row: &UnitSummaryRow, f: &FleetFilter) -> AlertRow {
    AlertRow {
        serial: row.serial.clone(),
        kind: AlertKind::SilentUnit,
        sensor: String::new(),
        unit_id: row.unit_id,
        part_number: row.part_number.clone(),
        sensor_class: row.sensor_class.clone(),
        aircraft_registration: row.aircraft_registration.clone(),
        reason: String::new(),
        since: Timestamp::from_unix_ms(row.last_flight_at_ms + f.silent_after_ms),
    }
}

/// Whether the unit is silent at the filter's `now`.
pub fn is_silent(row: &UnitSummaryRow, f: &FleetFilter) -> bool {
    row.last_flight_at_ms > 0 && row.last_flight_at_ms < f.silent_before_ms
}

/// How often the due sweep looks for units the clock has made due soon or overdue.
pub const DUE_SWEEP_EVERY: std::time::Duration = std::time::Duration::from_secs(60);

/// The units whose stored due state differs from their state at `now_ms` under `due`.
pub fn due_moved<'a>(rows: &'a [DueRow], due: &DuePolicy, now_ms: i64) -> Vec<&'a str> {
    rows.iter()
        .filter(|r| fleet_due(due, &r.facts(), now_ms).state.as_str() != r.due_state)
        .map(|r| r.serial.as_str())
        .collect()
}

/// One pass of the due sweep: every unit's summary whose due state the clock has moved is
/// rewritten (its due alert raised or cleared); the number rewritten. Only the calendar
/// moves a state between flights, so this is one narrow read of every unit and, most
/// minutes, nothing else.
pub async fn sweep_due(s: &Shared) -> StoreResult<usize> {
    let due = s.config.policy.due();
    if due.after_days.is_none() {
        // Hours alone: only flights move a state, and each flight rewrites its summary.
        return Ok(0);
    }
    let rows = s.store.due_rows().await?;
    let mut n = 0;
    for serial in due_moved(&rows, &due, unix_ms(OffsetDateTime::now_utc())) {
        if let Some(u) = s.store.get_unit(serial).await? {
            refresh(s.store.as_ref(), &u, due).await?;
            n += 1;
        }
    }
    Ok(n)
}

/// The due sweep, every [`DUE_SWEEP_EVERY`] until shutdown.
pub fn spawn_due_sweep(
    s: &Shared,
    shutdown: tokio::sync::watch::Receiver<bool>,
) -> tokio::task::JoinHandle<()> {
    let s = s.clone();
    crate::service::jobs::every(DUE_SWEEP_EVERY, shutdown, move || {
        let s = s.clone();
        async move {
            match sweep_due(&s).await {
                Ok(0) => {}
                Ok(n) => tracing::info!(units = n, "due states moved by the clock"),
                Err(e) => tracing::error!(error = %e, "the due sweep failed; it runs again"),
            }
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sweep_finds_exactly_the_units_the_clock_has_moved() {
        const DAY: i64 = 86_400_000;
        let now = 1_800_000_000_000;
        let row = |serial: &str, state: &str, published_days_ago: Option<i64>| DueRow {
            serial: serial.into(),
            due_state: state.into(),
            published_at: published_days_ago.map(|d| Timestamp::from_unix_ms(now - d * DAY)),
            published_hours: Some(100.0),
            last_flight_hours: Some(150.0),
        };
        let rows = [
            row("SN-FRESH", "current", Some(10)),
            row("SN-NOW-SOON", "current", Some(170)),
            row("SN-STILL-SOON", "due_soon", Some(170)),
            row("SN-NOW-LATE", "due_soon", Some(181)),
            row("SN-NONE", "no_set", None),
            row("SN-UNKNOWN-STATE", "???", Some(10)),
        ];
        let policy = DuePolicy::default();
        assert_eq!(
            due_moved(&rows, &policy, now),
            ["SN-NOW-SOON", "SN-NOW-LATE", "SN-UNKNOWN-STATE"]
        );
    }
}

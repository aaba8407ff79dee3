//! The fleet state, stored (issue 11): each done flight and each reset advances its unit's
//! ledger once, when it arrives — from the stored state of the entry before it — and every
//! fleet read answers from the stored rows. This file loads rows, calls `fleet::ledger` and
//! stores the result; the numbers are the pure domain's.

use super::rows::{FleetStateError, entries_of_rows, rows_of_entries};
use crate::fleet::calendar::time_of_ms;
use crate::fleet::calendar::{self, FlightTime};
use crate::fleet::filter::{FilterModel, Matrix5, UnitState, symmetric};
use crate::fleet::ledger::{self, Entry, NewEntry, SMOOTH_WINDOW, Source};
use crate::fleet::stored::{self};
use crate::store::{
    FleetWrite, ResetEvent, SmoothedUpdate, Store, StoreError, Timestamp, Unit, UnitFleetRow,
};
use crate::wire::EstimateJson;

/// Milliseconds of the utilisation's trailing window, and a day's margin.
const UTILISATION_WINDOW_MS: i64 = (calendar::UTILISATION_WINDOW_DAYS + 1) * 86_400_000;

/// How often a write computed from a state that changed meanwhile is recomputed.
const WRITE_ATTEMPTS: usize = 8;

/// The reason the fleet gate adds to an estimate it did not fuse (also how a rebuild tells
/// the gate's verdict from the core's).
pub const GATE_REASON: &str = "failed the fleet filter's χ² gate";

/// The ledger entry of a flight's estimate; `None` without a covariance (nothing to fuse).
pub fn flight_entry(
    f: &crate::store::Flight,
    e: &EstimateJson,
    core_suspect: bool,
) -> Result<Option<NewEntry>, FleetStateError> {
    let Some(c) = e.covariance_si else {
        return Ok(None);
    };
    Ok(Some(NewEntry {
        at_ms: f.started_at.unix_ms(),
        source: Source::Flight {
            id: f.id.clone(),
            duration_h: f.duration_s / 3600.0,
            meter_h: f.unit_hour_meter_h,
            z: e.epsilon_si(),
            cov: symmetric(&Matrix5::from_fn(|i, j| c[i][j])),
            core_suspect,
        },
    }))
}

/// The latest-state row after a change whose newest entries are `tail` (in ledger order,
/// ending with the ledger's last entry).
fn state_row(
    model: &FilterModel,
    unit_id: i64,
    earlier: &[FlightTime],
    tail: &[Entry],
    counts: (i64, i64, i64),
    last_flight_version: Option<i64>,
) -> UnitFleetRow {
    let (flights_done, resets, entries) = counts;
    let last = tail.last();
    let last_flight = tail.iter().rev().find(|e| e.is_flight());
    let times: Vec<FlightTime> = earlier
        .iter()
        .copied()
        .chain(tail.iter().filter_map(|e| match &e.source {
            Source::Flight { duration_h, .. } => Some(FlightTime {
                started_at: time_of_ms(e.at_ms)?,
                hours: e.hours,
                duration_h: *duration_h,
            }),
            Source::Reset { .. } => None,
        }))
        .collect();
    let state = last.map_or_else(|| UnitState::new(model), |e| e.state);
    let flight_outcome = last.filter(|e| e.is_flight()).map(|e| {
        let core = matches!(
            e.source,
            Source::Flight {
                core_suspect: true,
                ..
            }
        );
        (e.outcome, core)
    });
    UnitFleetRow {
        unit_id,
        revision: 0,
        flights_done,
        resets,
        entries,
        state: stored::encode_state(&state),
        last_entry_is_reset: last.is_some_and(|e| !e.is_flight()),
        last_suspect: flight_outcome.is_some_and(|(o, _)| o.suspect),
        last_core_suspect: flight_outcome.is_some_and(|(_, core)| core),
        last_step_change: flight_outcome.is_some_and(|(o, _)| o.step_change),
        last_nis: flight_outcome.and_then(|(o, _)| o.nis),
        last_flight_id: last_flight.and_then(|e| match &e.source {
            Source::Flight { id, .. } => Some(id.clone()),
            Source::Reset { .. } => None,
        }),
        last_flight_at: last_flight.map(|e| Timestamp::from_unix_ms(e.at_ms)),
        last_flight_hours: last_flight.map(|e| e.hours),
        last_flight_version,
        last_flight_has_meter: last_flight.is_some_and(|e| {
            matches!(
                e.source,
                Source::Flight {
                    meter_h: Some(_),
                    ..
                }
            )
        }),
        utilisation_h_per_day: calendar::utilisation_h_per_day(&times),
    }
}

/// Places `entry` on the unit's stored ledger: reads the entries around its place, replays
/// the ones after it, re-smooths the newest, and returns the write (to be applied with the
/// revision it was computed from) and the new entry as placed.
pub async fn plan(
    store: &dyn Store,
    unit: &Unit,
    entry: NewEntry,
    counts_delta: (i64, i64),
    flight_version: Option<i64>,
) -> Result<(FleetWrite, Entry), FleetStateError> {
    let model = crate::service::fleet::views::model_of(unit);
    let current = store.fleet_state(unit.id).await?;
    let key = entry.order();
    let (before, after) = store
        .ledger_around(unit.id, (key.0, &key.1), SMOOTH_WINDOW as i64)
        .await?;
    // The utilisation's 30 days before the smoothing window: times only, no states.
    let newest_ms = after.last().map_or(key.0, |r| r.at_ms.max(key.0));
    let earlier: Vec<FlightTime> = match before.first() {
        Some(first) => store
            .ledger_flight_times(
                unit.id,
                newest_ms - UTILISATION_WINDOW_MS,
                (first.at_ms, &first.source),
            )
            .await?
            .into_iter()
            .filter_map(|(at_ms, hours, duration_h)| {
                Some(FlightTime {
                    started_at: time_of_ms(at_ms)?,
                    hours,
                    duration_h,
                })
            })
            .collect(),
        None => Vec::new(),
    };
    // Entries since the last checkpoint before the place (the read starts at one).
    let since_checkpoint = before
        .iter()
        .rposition(|r| r.state.is_some())
        .map(|k| before.len() - 1 - k);
    if since_checkpoint.is_none() && !before.is_empty() {
        return Err(FleetStateError::Input(format!(
            "unit {}: no ledger checkpoint before entry {}",
            unit.serial, before[0].source
        )));
    }
    let before: Vec<Entry> = entries_of_rows(&model, None, &before)?;
    let mut after: Vec<Entry> = entries_of_rows(&model, before.last().map(|e| &e.state), &after)?;
    // The same flight or reset again (a re-estimation): it replaces its entry, it does not
    // add one.
    let replaces = after.first().is_some_and(|e| e.order() == key);
    if replaces {
        after.remove(0);
    }
    let counts_delta = if replaces { (0, 0) } else { counts_delta };
    let is_latest = after.is_empty();
    let rewritten = ledger::place(&model, before.last(), &after, entry);
    let placed = rewritten[0].clone();
    let mut tail = before;
    let first_rewritten = tail.len();
    tail.extend(rewritten);
    let from = tail
        .len()
        .saturating_sub(SMOOTH_WINDOW.max(tail.len() - first_rewritten));
    ledger::smooth(&model, &mut tail[from..]);
    // Entries before the new one only changed their smoothing: their state stays as stored.
    let smoothed = tail[from.min(first_rewritten)..first_rewritten]
        .iter()
        .map(|e| SmoothedUpdate {
            at_ms: e.at_ms,
            source: e.source.key(),
            smoothed: stored::encode_biases(&e.smoothed),
        })
        .collect();
    let rows = rows_of_entries(&tail[first_rewritten..], since_checkpoint);
    let (done, resets, entries) = current
        .as_ref()
        .map_or((0, 0, 0), |c| (c.flights_done, c.resets, c.entries));
    let version = if is_latest && placed.is_flight() {
        flight_version
    } else {
        current.as_ref().and_then(|c| c.last_flight_version)
    };
    let state = state_row(
        &model,
        unit.id,
        &earlier,
        &tail,
        (
            done + counts_delta.0,
            resets + counts_delta.1,
            entries + i64::from(!replaces),
        ),
        version,
    );
    Ok((
        FleetWrite {
            expected_revision: current.map(|c| c.revision),
            replace_ledger: false,
            rows,
            smoothed,
            state,
        },
        placed,
    ))
}

/// Takes a reset event into the unit's ledger (recomputed when another write came first).
pub async fn record_reset(
    store: &dyn Store,
    unit: &Unit,
    ev: &ResetEvent,
    due: crate::fleet::due::DuePolicy,
) -> Result<(), FleetStateError> {
    for _ in 0..WRITE_ATTEMPTS {
        let entry = NewEntry {
            at_ms: ev.occurred_at.unix_ms(),
            source: Source::Reset { id: ev.id },
        };
        let (write, _) = plan(store, unit, entry, (0, 1), None).await?;
        match store
            .write_fleet(
                &write,
                Some(&crate::service::fleet::summary::job(unit, due)),
            )
            .await
        {
            Err(StoreError::Conflict(_)) => continue,
            other => return Ok(other?),
        }
    }
    Err(FleetStateError::Input(
        "the unit's fleet state kept changing; the start-up check will take the reset in".into(),
    ))
}

/// Rebuilds one unit's ledger from its stored flights and resets (start-up, when its
/// watermark differs): in time order, so no entry is replayed; one transaction.
pub async fn rebuild_unit(store: &dyn Store, unit: &Unit) -> Result<usize, FleetStateError> {
    let model = crate::service::fleet::views::model_of(unit);
    let flights = store.unit_estimates(unit.id).await?;
    let events = store.reset_events(unit.id).await?;
    let mut news: Vec<(NewEntry, Option<i64>)> = Vec::new();
    for (f, form) in &flights {
        let e = match crate::store::estimate_form::decode(form) {
            Ok(e) => e,
            Err(err) => {
                tracing::warn!(flight = %f.id, error = %err, "stored estimate unreadable: left off the fleet state");
                continue;
            }
        };
        let core_suspect =
            !e.quality.accepted() && !e.quality.reasons.iter().any(|r| r.starts_with(GATE_REASON));
        if let Some(n) = flight_entry(f, &e, core_suspect)? {
            news.push((n, f.compensation_version));
        }
    }
    for ev in &events {
        news.push((
            NewEntry {
                at_ms: ev.occurred_at.unix_ms(),
                source: Source::Reset { id: ev.id },
            },
            None,
        ));
    }
    let write = rebuilt(
        &model,
        unit.id,
        news,
        (flights.len() as i64, events.len() as i64),
    );
    let n = write.rows.len();
    // The summaries are rewritten for every unit after the rebuild (start-up).
    store.write_fleet(&write, None).await?;
    Ok(n)
}

/// A unit's whole ledger from its entries (each with its flight's compensation version), in
/// time order so that nothing is replayed, smoothed over its length: one replacing write.
/// `counts` is the watermark: the unit's done flights and resets.
pub fn rebuilt(
    model: &FilterModel,
    unit_id: i64,
    mut news: Vec<(NewEntry, Option<i64>)>,
    counts: (i64, i64),
) -> FleetWrite {
    news.sort_by_key(|(n, _)| n.order());
    let mut ledger: Vec<Entry> = Vec::with_capacity(news.len());
    let mut version = None;
    for (n, v) in news {
        if matches!(n.source, Source::Flight { .. }) {
            version = v;
        }
        let placed = ledger::place(model, ledger.last(), &[], n);
        ledger.extend(placed);
    }
    ledger::smooth(model, &mut ledger);
    let state = state_row(
        model,
        unit_id,
        &[],
        &ledger,
        (counts.0, counts.1, ledger.len() as i64),
        version,
    );
    FleetWrite {
        expected_revision: None,
        replace_ledger: true,
        rows: rows_of_entries(&ledger, None),
        smoothed: Vec::new(),
        state,
    }
}

/// At start, before the listener opens: every unit whose fleet state is missing or stale
/// (its watermark differs from its stored done flights and resets) is rebuilt, unit by unit
/// — each commits on its own, so an interrupted upgrade resumes where it stopped.
pub async fn rebuild_stale(store: &dyn Store) -> Result<(usize, usize), FleetStateError> {
    let marks = store.fleet_watermarks().await?;
    let stale: Vec<i64> = marks
        .iter()
        .filter(|m| m.stored != Some((m.flights_done, m.resets)))
        .filter(|m| m.stored.is_some() || m.flights_done + m.resets > 0)
        .map(|m| m.unit_id)
        .collect();
    if stale.is_empty() {
        return Ok((0, 0));
    }
    let units: std::collections::HashMap<i64, Unit> = store
        .list_units()
        .await?
        .into_iter()
        .map(|u| (u.id, u))
        .collect();
    let started = std::time::Instant::now();
    let mut entries = 0;
    for (k, id) in stale.iter().enumerate() {
        let Some(u) = units.get(id) else {
            continue;
        };
        entries += rebuild_unit(store, u).await?;
        if (k + 1) % 100 == 0 || k + 1 == stale.len() {
            tracing::info!(
                units = k + 1,
                of = stale.len(),
                entries,
                seconds = started.elapsed().as_secs_f64(),
                "fleet state rebuilt"
            );
        }
    }
    Ok((stale.len(), entries))
}

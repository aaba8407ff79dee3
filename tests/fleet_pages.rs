//! The stored fleet summary's keyset pages against a sort done here: over a seeded fleet of
//! summaries and alerts (silent units among them), every search, filter, order and page size,
//! pages followed to the end give exactly the sorted, filtered whole — no row skipped or
//! repeated. On SQLite, and on PostgreSQL when `RECAL_TEST_DATABASE` names a server (the test
//! command's PostgreSQL pass): each backend writes its own sort keys and keysets.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recal::store::{
    AlertKey, AlertRow, AlertSort, FleetFilter, NO_DUE, NO_FORECAST_H, NewUnit, Store, Timestamp,
    UnitKey, UnitOrder, UnitSort, UnitSummaryRow,
};

const KINDS: [&str; 5] = [
    "over_limit",
    "forecast_within_horizon",
    "suspect_estimate",
    "step_change",
    "stale_set",
];
const DAY_MS: i64 = 86_400_000;
const BY_SERIAL: UnitOrder = UnitOrder {
    sort: UnitSort::Serial,
    reverse: false,
};
const NOW_MS: i64 = 1_800_000_000_000;

struct Fleet {
    summaries: Vec<UnitSummaryRow>,
    alerts: Vec<AlertRow>,
}

async fn seeded_fleet(store: &dyn Store, units: usize, seed: u64) -> Fleet {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut summaries = Vec::new();
    let mut alerts = Vec::new();
    for i in 0..units {
        let serial = format!("SN-{:05}-{i:03}", rng.gen_range(0..100_000));
        let part = ["HG-9900", "LN-100"][rng.gen_range(0..2)].to_string();
        let class = ["navigation", "intermediate"][rng.gen_range(0..2)].to_string();
        let u = store
            .create_unit(&NewUnit {
                serial: recal::store::Serial::parse(&serial).unwrap(),
                part_number: part.clone(),
                sensor_class: recal::nav::sensor_class::SensorClass::named(&class).unwrap(),
                limit_gyro_deg_h: 0.05,
                limit_accel_ug: 100.0,
            })
            .await
            .unwrap();
        let aircraft = [None, Some("UR-A"), Some("UR-B")][rng.gen_range(0..3)].map(String::from);
        // Some never flew, some are silent, a few share a sort value (ties break on serial).
        let last_ms = match rng.gen_range(0..5) {
            0 => 0,
            1 => NOW_MS - rng.gen_range(15..60) * DAY_MS,
            2 => NOW_MS - 20 * DAY_MS,
            _ => NOW_MS - rng.gen_range(0..10) * DAY_MS,
        };
        let worst = if rng.gen_bool(0.2) {
            0.5
        } else {
            rng.gen_range(-1.0..2.0)
        };
        let mut mask = 0;
        for (k, kind) in KINDS.iter().enumerate() {
            if rng.gen_bool(0.3) {
                mask |= 1 << k;
                for sensor in if k < 2 {
                    &["gyro_x", "accel_z"][..]
                } else {
                    &[""][..]
                } {
                    if k < 2 && rng.gen_bool(0.5) {
                        continue;
                    }
                    let since_ms = last_ms - rng.gen_range(0..3) * DAY_MS;
                    alerts.push(AlertRow {
                        serial: serial.clone(),
                        kind: recal::fleet::alerts::AlertKind::parse(kind).unwrap(),
                        sensor: sensor.to_string(),
                        unit_id: u.id,
                        part_number: part.clone(),
                        sensor_class: class.clone(),
                        aircraft_registration: aircraft.clone(),
                        reason: format!("{kind} of {serial}"),
                        since: Timestamp::from_unix_ms(since_ms),
                    });
                }
            }
        }
        summaries.push(UnitSummaryRow {
            unit_id: u.id,
            serial,
            part_number: part,
            sensor_class: class,
            position: aircraft
                .is_some()
                .then(|| rng.gen_range(1..4))
                .filter(|_| rng.gen_bool(0.9)),
            aircraft_registration: aircraft,
            last_flight_id: None,
            last_flight_at: (last_ms > 0).then(|| Timestamp::from_unix_ms(last_ms)),
            last_flight_at_ms: last_ms,
            alert_mask: mask,
            sort_worst: worst,
            sort_forecast_h: if rng.gen_bool(0.5) {
                NO_FORECAST_H
            } else {
                rng.gen_range(0..5) as f64 * 100.0
            },
            forecast_date: None,
            published_version: None,
            published_at: rng
                .gen_bool(0.6)
                .then(|| Timestamp::from_unix_ms(NOW_MS - rng.gen_range(0..4) * DAY_MS)),
            pending_approvals: rng.gen_range(0..3),
            abs_bias: std::array::from_fn(|i| {
                (i > 0 || rng.gen_bool(0.8)).then(|| worst.abs() + rng.gen_range(0..3) as f64)
            }),
            drift: [None; 5],
            sensors_json: "[]".into(),
            fleet_revision: 0,
            due_state: "current".into(),
            // Overdue (negative), due soon, current, no set; a few ties.
            sort_due: match rng.gen_range(0..4) {
                0 => NO_DUE,
                1 => -0.25,
                _ => rng.gen_range(-1.0..1.0),
            },
            due_at: None,
            published_hours: None,
            last_flight_hours: None,
            last_verdict: None,
            flights_suspect: rng.gen_range(0..3),
            flights_rejected: 0,
        });
    }
    let rows: Vec<_> = summaries
        .iter()
        .map(|s| {
            let mine = alerts
                .iter()
                .filter(|a| a.serial == s.serial)
                .cloned()
                .collect();
            (s.clone(), mine)
        })
        .collect();
    store.write_summaries(&rows).await.unwrap();
    Fleet { summaries, alerts }
}

fn filter(aircraft: Option<&str>, part: Option<&str>, kinds: &[&str]) -> FleetFilter {
    FleetFilter {
        search: None,
        aircraft: aircraft.map(String::from),
        part_number: part.map(String::from),
        sensor_class: None,
        kinds: kinds
            .iter()
            .map(|k| recal::fleet::alerts::AlertKind::parse(k).unwrap())
            .collect(),
        kind_mask: KINDS
            .iter()
            .enumerate()
            .filter(|(_, k)| kinds.contains(k))
            .map(|(i, _)| 1 << i)
            .sum(),
        silent_before_ms: NOW_MS - 14 * DAY_MS,
        silent_after_ms: 14 * DAY_MS,
    }
}

/// A search: a case-insensitive prefix of the serial or the registration.
fn searched(q: &str, aircraft: Option<&str>, part: Option<&str>, kinds: &[&str]) -> FleetFilter {
    FleetFilter {
        search: Some(q.into()),
        ..filter(aircraft, part, kinds)
    }
}

fn matches_search(f: &FleetFilter, serial: &str, aircraft: &Option<String>) -> bool {
    let starts = |v: &str, q: &str| v.to_lowercase().starts_with(&q.to_lowercase());
    f.search
        .as_deref()
        .is_none_or(|q| starts(serial, q) || aircraft.as_deref().is_some_and(|a| starts(a, q)))
}

fn narrows(f: &FleetFilter, aircraft: &Option<String>, part: &str) -> bool {
    f.aircraft
        .as_ref()
        .is_none_or(|a| aircraft.as_ref() == Some(a))
        && f.part_number.as_ref().is_none_or(|p| p == part)
}

fn silent(f: &FleetFilter, s: &UnitSummaryRow) -> bool {
    s.last_flight_at_ms > 0 && s.last_flight_at_ms < f.silent_before_ms
}

fn wants_silent(f: &FleetFilter) -> bool {
    f.kinds.is_empty()
        || f.kinds
            .contains(&recal::fleet::alerts::AlertKind::SilentUnit)
}

/// The alerts a filter keeps, sorted as `sort` orders them (what the pages must add up to).
fn expected_alerts(
    fleet: &Fleet,
    f: &FleetFilter,
    sort: AlertSort,
) -> Vec<(i64, String, String, String)> {
    let mut out: Vec<(i64, String, String, String)> = fleet
        .alerts
        .iter()
        .filter(|a| narrows(f, &a.aircraft_registration, &a.part_number))
        .filter(|a| matches_search(f, &a.serial, &a.aircraft_registration))
        .filter(|a| f.kinds.is_empty() || f.kinds.contains(&a.kind))
        .map(|a| {
            (
                a.since.unix_ms(),
                a.serial.clone(),
                a.kind.as_str().to_string(),
                a.sensor.clone(),
            )
        })
        .collect();
    if wants_silent(f) {
        for s in &fleet.summaries {
            if narrows(f, &s.aircraft_registration, &s.part_number)
                && matches_search(f, &s.serial, &s.aircraft_registration)
                && silent(f, s)
            {
                out.push((
                    s.last_flight_at_ms + f.silent_after_ms,
                    s.serial.clone(),
                    "silent_unit".into(),
                    String::new(),
                ));
            }
        }
    }
    match sort {
        AlertSort::Unit => out.sort_by(|a, b| (&a.1, &a.2, &a.3).cmp(&(&b.1, &b.2, &b.3))),
        AlertSort::Since => out.sort(),
    }
    out
}

fn expected_units(fleet: &Fleet, f: &FleetFilter, order: UnitOrder) -> Vec<String> {
    use std::cmp::Ordering;
    let mut out: Vec<&UnitSummaryRow> = fleet
        .summaries
        .iter()
        .filter(|s| narrows(f, &s.aircraft_registration, &s.part_number))
        .filter(|s| matches_search(f, &s.serial, &s.aircraft_registration))
        .filter(|s| {
            f.kinds.is_empty()
                || s.alert_mask & f.kind_mask != 0
                || (wants_silent(f) && silent(f, s))
        })
        .collect();
    let reg = |s: &UnitSummaryRow| s.aircraft_registration.clone().unwrap_or_default();
    let flagged = |s: &UnitSummaryRow| s.flights_suspect + s.flights_rejected;
    out.sort_by(|a, b| {
        let by: Ordering =
            match order.sort {
                UnitSort::Serial => Ordering::Equal,
                UnitSort::Aircraft => (
                    a.aircraft_registration.is_none(),
                    reg(a),
                    a.position.unwrap_or(0),
                )
                    .cmp(&(
                        b.aircraft_registration.is_none(),
                        reg(b),
                        b.position.unwrap_or(0),
                    )),
                UnitSort::Position => (a.position.is_none(), a.position.unwrap_or(0), reg(a))
                    .cmp(&(b.position.is_none(), b.position.unwrap_or(0), reg(b))),
                UnitSort::Class => {
                    (&a.sensor_class, &a.part_number).cmp(&(&b.sensor_class, &b.part_number))
                }
                UnitSort::Published => a
                    .published_at
                    .map(|t| t.unix_ms())
                    .cmp(&b.published_at.map(|t| t.unix_ms())),
                UnitSort::Due => a.sort_due.total_cmp(&b.sort_due),
                UnitSort::Approvals => b.pending_approvals.cmp(&a.pending_approvals),
                UnitSort::LastFlight => a.last_flight_at_ms.cmp(&b.last_flight_at_ms),
                UnitSort::FlaggedFlights => flagged(b).cmp(&flagged(a)),
                UnitSort::Worst => b.sort_worst.total_cmp(&a.sort_worst),
                UnitSort::Forecast => a.sort_forecast_h.total_cmp(&b.sort_forecast_h),
                UnitSort::Bias(i) => b.abs_bias[i]
                    .unwrap_or(-1.0)
                    .total_cmp(&a.abs_bias[i].unwrap_or(-1.0)),
                UnitSort::Alerts => b.alert_mask.count_ones().cmp(&a.alert_mask.count_ones()),
            };
        by.then_with(|| a.serial.cmp(&b.serial))
    });
    if order.reverse {
        out.reverse();
    }
    out.into_iter().map(|s| s.serial.clone()).collect()
}

#[tokio::test]
async fn every_page_sequence_adds_up_to_the_sorted_filtered_whole() {
    let dir = tempfile::tempdir().unwrap();
    let url = database_url(&dir);
    let store = recal::store::open(&url).await.unwrap();
    let fleet = seeded_fleet(&*store, 120, 7).await;
    assert!(
        fleet.alerts.len() > 50
            && fleet
                .summaries
                .iter()
                .any(|s| s.last_flight_at_ms > 0 && s.last_flight_at_ms < NOW_MS - 14 * DAY_MS)
    );
    let filters = [
        filter(None, None, &[]),
        filter(Some("UR-A"), None, &[]),
        filter(None, Some("LN-100"), &["over_limit", "silent_unit"]),
        filter(None, None, &["silent_unit"]),
        filter(
            Some("UR-B"),
            Some("HG-9900"),
            &["step_change", "forecast_within_horizon"],
        ),
        searched("sn-1", None, None, &[]),
        searched("ur-b", None, None, &["silent_unit", "over_limit"]),
        searched("SN-5", Some("UR-A"), None, &[]),
        // LIKE's own wildcards are plain characters in a search.
        searched("SN-%", None, None, &[]),
        searched("SN_", None, None, &[]),
    ];
    assert!(
        !expected_units(&fleet, &filters[5], BY_SERIAL).is_empty()
            && !expected_units(&fleet, &filters[6], BY_SERIAL).is_empty(),
        "the searches find units (case-insensitively), so that their pages are tested"
    );
    for f in &filters {
        for sort in [AlertSort::Unit, AlertSort::Since] {
            let want = expected_alerts(&fleet, f, sort);
            for limit in [1, 4, 1000] {
                let mut got = Vec::new();
                let mut after: Option<AlertKey> = None;
                loop {
                    let page = store
                        .alerts_page(f, sort, after.clone(), limit)
                        .await
                        .unwrap();
                    assert!(page.len() as i64 <= limit);
                    let Some(last) = page.last() else { break };
                    after = Some((
                        last.since.unix_ms(),
                        last.serial.clone(),
                        last.kind.as_str().to_string(),
                        last.sensor.clone(),
                    ));
                    got.extend(page.iter().map(|a| {
                        (
                            a.since.unix_ms(),
                            a.serial.clone(),
                            a.kind.as_str().to_string(),
                            a.sensor.clone(),
                        )
                    }));
                }
                assert_eq!(got, want, "{f:?} {sort:?} limit {limit}");
            }
        }
        for order in UnitSort::ALL
            .into_iter()
            .flat_map(|sort| [false, true].map(|reverse| UnitOrder { sort, reverse }))
        {
            let want = expected_units(&fleet, f, order);
            for limit in [1, 7, 1000] {
                let mut got = Vec::new();
                let mut after: Option<UnitKey> = None;
                loop {
                    let page = store
                        .summaries_page(f, order, after.clone(), limit)
                        .await
                        .unwrap();
                    let Some((_, last)) = page.last() else { break };
                    after = Some(last.clone());
                    got.extend(page.iter().map(|(s, _)| s.serial.clone()));
                }
                assert_eq!(got, want, "{f:?} {order:?} limit {limit}");
            }
        }
        // The counts agree with the list.
        let counts: i64 = store
            .alert_counts(f)
            .await
            .unwrap()
            .iter()
            .map(|c| c.1)
            .sum();
        assert_eq!(
            counts as usize,
            expected_alerts(&fleet, f, AlertSort::Unit).len()
        );
    }
}

/// A fresh database: a new one on the PostgreSQL server `RECAL_TEST_DATABASE` names, else a
/// SQLite file in `dir`.
fn database_url(dir: &tempfile::TempDir) -> String {
    common::fresh_postgres_database("pages")
        .unwrap_or_else(|| format!("sqlite://{}", dir.path().join("pages.db").display()))
}

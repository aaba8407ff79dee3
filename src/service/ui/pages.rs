//! The maintenance dashboard's pages: server-rendered HTML with inline SVG and inline CSS, no
//! external assets (it must work on an offline maintenance laptop), relative links only. Fleet
//! page at `/`, unit pages at `/ui/units/{serial}`, flight pages at `/ui/flights/{id}`. Each
//! page reads stored rows only (a page never replays a history, navigates or reads a log).

use super::calibration;
use super::layout::{badge, bias_bar, csrf_field, page, spoken};
use crate::fleet::alerts::AlertKind;
use crate::fleet::unit_symbol;
use crate::plot::{HLine, PALETTE, Series, chart};
use crate::service::access::roles::{Caller, Role};
use crate::service::api::fleet::FleetQuery;
use crate::service::fleet::summary;
use crate::service::fleet::views::{
    AlertJson, SENSORS, SensorTrend, trend_of, unit_ledger, unit_view,
};
use crate::service::http::extract::{ApiPath, ApiQuery};
use crate::service::http::page::{PageQuery, encode_component};
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::service::wire::CompensationJson;
use crate::store::{
    AlertSort, AuditEvent, CompensationSet, Flight, HistoryScope, SetStatus, UnitKey, UnitSort,
    UnitSummaryRow,
};
use crate::wire::EstimateJson;
use axum::extract::State;
use maud::{Markup, html};
use std::collections::HashMap;

/// Alerts listed on the fleet page (longest-standing first; the rest through the API).
const PAGE_ALERTS: i64 = 100;

/// The fleet page's orders, as its `sort` parameter names them.
const UNIT_SORTS: [&str; 4] = ["serial", "worst", "forecast", "last_flight"];

fn sort_value(r: &UnitSummaryRow, sort: UnitSort) -> f64 {
    match sort {
        UnitSort::Serial => 0.0,
        UnitSort::Worst => r.sort_worst,
        UnitSort::Forecast => r.sort_forecast_h,
        UnitSort::LastFlight => r.last_flight_at_ms as f64,
    }
}

/// The query string of the fleet page's own filters (for its next-page links).
fn filter_query(f: &FleetQuery) -> String {
    [
        ("aircraft", &f.aircraft),
        ("part_number", &f.part_number),
        ("sensor_class", &f.sensor_class),
        ("kind", &f.kind),
        ("sort", &f.sort),
    ]
    .into_iter()
    .filter_map(|(k, v)| v.as_ref().filter(|v| !v.is_empty()).map(|v| (k, v)))
    .map(|(k, v)| format!("{k}={}&", encode_component(v)))
    .collect()
}

/// A labelled text field of the filter form.
fn text_field(name: &str, label: &str, value: &Option<String>) -> Markup {
    html! {
        label { (label) " " input name=(name) size="10" value=(value.as_deref().unwrap_or("")); } " "
    }
}

/// A labelled choice of the filter form; the empty option reads "any".
fn choice(name: &str, label: &str, options: &[&str], value: &Option<String>) -> Markup {
    let chosen = value.as_deref().unwrap_or("");
    html! {
        label {
            (label) " "
            select name=(name) {
                @for o in options {
                    option value=(o) selected[chosen == *o] {
                        @if o.is_empty() { "any" } @else { (spoken(o)) }
                    }
                }
            }
        } " "
    }
}

/// The filter form: aircraft, part number, class, alert kind, order.
fn filter_form(f: &FleetQuery) -> Markup {
    let kinds: Vec<&str> = std::iter::once("")
        .chain(AlertKind::ALL.map(AlertKind::as_str))
        .collect();
    html! {
        form method="get" action="./" aria-label="filter units" {
            (text_field("aircraft", "Aircraft", &f.aircraft))
            (text_field("part_number", "Part number", &f.part_number))
            (text_field("sensor_class", "Class", &f.sensor_class))
            (choice("kind", "Alert", &kinds, &f.kind))
            (choice("sort", "Order", &UNIT_SORTS, &f.sort))
            button type="submit" { "Show" }
        }
    }
}

/// One unit's row of the fleet table: where it is, its last flight, a bar per sensor, alerts.
fn unit_row(r: &UnitSummaryRow, alerts: &[AlertJson]) -> Markup {
    let sensors = summary::sensors_of(r);
    html! {
        tr {
            td { (r.aircraft_registration.as_deref().unwrap_or("—")) }
            td { @if let Some(p) = r.position { (p) } @else { "—" } }
            td { a href={ "ui/units/" (r.serial) } { (r.serial) } }
            td { (r.sensor_class) }
            td {
                @if let (Some(id), Some(at)) = (&r.last_flight_id, &r.last_flight_at) {
                    a href={ "ui/flights/" (id) } { (at) }
                } @else { "—" }
            }
            @for (name, unit, _) in SENSORS {
                td {
                    @if let Some(st) = sensors.iter().find(|t| t.sensor == name) {
                        (bias_bar(
                            &st.sensor,
                            st.current.as_ref().map(|c| c.value),
                            st.limit,
                            &st.unit,
                            st.drift_per_1000h.as_ref().map(|d| (d.value, d.sigma)),
                        ))
                    } @else {
                        (name) " [" (unit) "]: —"
                    }
                }
            }
            td {
                @if alerts.is_empty() {
                    span.ok { "none" }
                } @else {
                    @for (i, a) in alerts.iter().enumerate() {
                        @if i > 0 { " " }
                        (badge(a))
                    }
                }
            }
        }
    }
}

/// The fleet page's alert section: counts by kind and the longest-standing alerts.
fn alert_section(f: &FleetQuery, counts: &[(String, i64)], listed: &[AlertJson]) -> Markup {
    let total: i64 = counts.iter().map(|c| c.1).sum();
    let by_kind: Vec<String> = counts
        .iter()
        .map(|(k, n)| format!("{} {n}", spoken(k)))
        .collect();
    html! {
        section aria-labelledby="alerts" {
            h2 #alerts { "Alerts (" (total) ")" }
            @if total == 0 {
                p.ok { "No alerts." }
            } @else {
                p {
                    (by_kind.join(", ")) ". Longest-standing first"
                    @if total > PAGE_ALERTS {
                        "; the first " (PAGE_ALERTS) " shown, all of them page by page in "
                        a href={ "v1/fleet/alerts?" (filter_query(f)) "limit=1000" } { "the alert list" }
                    }
                    "."
                }
                table {
                    thead { tr {
                        th scope="col" { "Unit" } th scope="col" { "Alert" }
                        th scope="col" { "Reason" } th scope="col" { "Since" }
                    } }
                    tbody {
                        @for a in listed {
                            tr {
                                td { a href={ "ui/units/" (a.unit_serial) } { (a.unit_serial) } }
                                td { (badge(a)) }
                                td { (a.reason) }
                                td { (a.since) }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The fleet page: one page of stored unit summaries (filterable, sortable, keyset-paged)
/// and the longest-standing alerts, with their counts — never a unit's history.
pub async fn fleet_page(
    State(s): State<Shared>,
    c: Caller,
    ApiQuery(f): ApiQuery<FleetQuery>,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Markup, ApiError> {
    let now = time::OffsetDateTime::now_utc();
    let filter = f.filter(now)?;
    let sort: UnitSort = f.sort(&UNIT_SORTS)?;
    let req = q.request::<UnitKey>(match sort {
        UnitSort::Serial => "fleet-page-serial",
        UnitSort::Worst => "fleet-page-worst",
        UnitSort::Forecast => "fleet-page-forecast",
        UnitSort::LastFlight => "fleet-page-last-flight",
    })?;
    let rows = s
        .store
        .summaries_page(&filter, sort, req.after.clone(), req.fetch())
        .await?;
    let units = req.page(rows, |r| (sort_value(r, sort), r.serial.clone()), |r| r)?;
    let serials: Vec<&str> = units.items.iter().map(|r| r.serial.as_str()).collect();
    let mut badges: HashMap<i64, Vec<AlertJson>> = HashMap::new();
    for a in s.store.alerts_of_units(&serials).await? {
        badges
            .entry(a.unit_id)
            .or_default()
            .push(summary::alert_json(a, now));
    }
    let counts = s.store.alert_counts(&filter).await?;
    let listed: Vec<AlertJson> = s
        .store
        .alerts_page(&filter, AlertSort::Since, None, PAGE_ALERTS)
        .await?
        .into_iter()
        .map(|a| summary::alert_json(a, now))
        .collect();
    let rows: Vec<Markup> = units
        .items
        .iter()
        .map(|r| {
            let mut alerts = badges.remove(&r.unit_id).unwrap_or_default();
            if summary::is_silent(r, &filter) {
                alerts.push(summary::alert_json(summary::silent_alert(r, &filter), now));
            }
            unit_row(r, &alerts)
        })
        .collect();
    let body = html! {
        (filter_form(&f))
        (alert_section(&f, &counts, &listed))
        section aria-labelledby="units" {
            h2 #units { "Units" }
            p { "Each bar is the fused bias against the unit's maintenance limit (full box = 150 %, mark = 100 %); the arrow is the drift when it is significant (2σ)." }
            table {
                thead { tr {
                    th scope="col" { "Aircraft" } th scope="col" { "Position" } th scope="col" { "Unit" }
                    th scope="col" { "Class" } th scope="col" { "Last flight" }
                    @for (name, unit, _) in SENSORS {
                        th scope="col" { (spoken(name)) " [" (unit_symbol(unit)) "]" }
                    }
                    th scope="col" { "Alerts" }
                } }
                tbody {
                    @for row in rows { (row) }
                }
            }
            @if let Some(next) = &units.next_cursor {
                p { a rel="next" href={ "./?" (filter_query(&f)) "limit=" (req.limit) "&cursor=" (next) } { "Next units" } }
            }
        }
    };
    Ok(page("Fleet", "", Some(&c), body))
}

/// Points per sensor on the unit page's plots (each suspect flight and extreme kept).
const PLOT_POINTS: usize = 400;

/// How many of a unit's versions, audit entries and flights its page shows (newest first).
const UNIT_PAGE_ROWS: i64 = 100;

/// One sensor's plot on the unit page: per-flight estimates with σ, the smoothed state, the
/// fit carried forward to the limit crossing (or 200 h, at most 5000 h), the ± limits.
fn sensor_figure(st: &SensorTrend, serial: &str, as_left: &[(f64, f64)]) -> Markup {
    let unit = unit_symbol(&st.unit);
    let mut series = vec![
        Series {
            name: "per-flight estimate ± σ".into(),
            points: st
                .history
                .iter()
                .map(|p| (p.operating_hours, p.estimate.value))
                .collect(),
            color: PALETTE[0],
            errors: Some(st.history.iter().map(|p| p.estimate.sigma).collect()),
            ..Default::default()
        },
        Series {
            name: "smoothed".into(),
            points: st
                .history
                .iter()
                .map(|p| (p.operating_hours, p.smoothed.value))
                .collect(),
            color: PALETTE[1],
            ..Default::default()
        },
    ];
    let now = st.history.last().map(|p| p.operating_hours);
    if let Some(now) = now.filter(|_| !as_left.is_empty()) {
        series.push(Series {
            name: "as left (published)".into(),
            points: steps_until(as_left, now),
            color: PALETTE[4],
            ..Default::default()
        });
    }
    if let (Some(c), Some(d), Some(now)) = (&st.current, &st.drift_per_1000h, now) {
        let end = st
            .forecast
            .crossing_operating_hours
            .unwrap_or(now + 200.0)
            .min(now + 5000.0);
        series.push(Series {
            name: "fit and forecast".into(),
            points: vec![
                (now, c.value),
                (end, c.value + d.value * (end - now) / 1000.0),
            ],
            color: PALETTE[2],
            dashed: true,
            ..Default::default()
        });
    }
    let lines = [
        HLine {
            y: st.limit,
            label: format!("+limit {}", st.limit),
            color: "#b03a2e",
        },
        HLine {
            y: -st.limit,
            label: format!("−limit {}", st.limit),
            color: "#b03a2e",
        },
    ];
    let title = format!("{} of {serial}", spoken(&st.sensor));
    let y_label = format!("bias [{unit}]");
    html! {
        figure {
            (chart(&title, "operating hours", &y_label, &series, &lines))
            figcaption {
                @if let (Some(c), Some(d)) = (&st.current, &st.drift_per_1000h) {
                    (format!("Now {:.4} ± {:.4} {unit}; drift {:.4} ± {:.4} {unit} per 1000 h; forecast: ", c.value, c.sigma, d.value, d.sigma))
                    (st.forecast.status)
                    @if let Some(h) = st.forecast.crossing_operating_hours {
                        (format!(" at {h:.0} h"))
                        @if let Some(date) = &st.forecast.crossing_date { " (about " (date) ")" }
                    }
                    "."
                } @else {
                    "No fused flight yet."
                }
            }
        }
    }
}

/// Sensor `i`'s published values at the operating hours of their publishes, oldest first
/// (adjustments come newest first; one published before any flight sits at 0 h).
fn as_left_steps(adjustments: &[calibration::Adjustment], i: usize) -> Vec<(f64, f64)> {
    adjustments
        .iter()
        .rev()
        .map(|a| {
            let h = a
                .found
                .as_ref()
                .and_then(|f| f.operating_hours)
                .unwrap_or(0.0);
            (
                h,
                crate::service::compensation::as_found::as_left(&a.set, i),
            )
        })
        .collect()
}

/// A step line through `(hours, value)` changes, held to `now`.
fn steps_until(changes: &[(f64, f64)], now: f64) -> Vec<(f64, f64)> {
    let mut points = Vec::with_capacity(2 * changes.len());
    for (k, &(h, v)) in changes.iter().enumerate() {
        let end = changes.get(k + 1).map_or(now.max(h), |n| n.0);
        points.push((h, v));
        points.push((end, v));
    }
    points
}

/// Under a table cut at [`UNIT_PAGE_ROWS`]: where the older rows are (the paginated API list).
fn older_rows(cut: bool, api: &str) -> Markup {
    html! {
        @if cut {
            p { "The newest " (UNIT_PAGE_ROWS) " are shown; older ones page by page in "
                a href={ (api) "?limit=1000" } { "the API list" } "." }
        }
    }
}

/// The form a maintenance caller gets beside a proposal: publish (with a work order), or, when
/// a publish waits for a second person, approve.
fn compensation_action(c: &Caller, set: &CompensationSet, j: &CompensationJson) -> Markup {
    let action = format!("{}/compensation/{}", set.unit_serial, set.version);
    html! {
        @if set.status == SetStatus::Proposed && c.may(Role::Maintenance) {
            @if let Some(a) = &j.approval {
                form method="post" action={ (action) "/approve" } {
                    "Requested by " (a.requested_by) " (" (a.work_order) ") "
                    (csrf_field(c))
                    button type="submit" { "Approve" }
                }
            } @else {
                form method="post" action={ (action) "/publish" } {
                    label { "Work order " input name="work_order" required size="10"; } " "
                    (csrf_field(c))
                    button type="submit" { "Publish" }
                }
            }
        }
    }
}

/// One version's row of the compensation history, with its gates and the action it allows.
fn compensation_row(c: &Caller, set: &CompensationSet) -> Markup {
    let j = CompensationJson::from(set);
    let g = set.gyro_deg_h;
    let a = set.accel_ug;
    html! {
        tr {
            td { (set.version) }
            td { (set.status) }
            td { (format!("{:.4} / {:.4} / {:.4}", g[0], g[1], g[2])) }
            td { (format!("{:.1} / {:.1} / {:.1}", a[0], a[1], a[2])) }
            td { (set.source) }
            td { (set.proposed_by) ", " (set.proposed_at) }
            td {
                @if let Some(p) = &set.published_by {
                    (p) ", " (set.published_at.map(|t| t.to_string()).unwrap_or_default())
                    @if let Some(a) = &set.approved_by { "; approved by " (a) }
                } @else { "—" }
            }
            td { (set.work_order.as_deref().unwrap_or("—")) }
            td {
                @for g in &j.gates {
                    span class=(if g.passed { "ok" } else { "badge warn" }) title=(g.detail) {
                        (if g.passed { "✓" } else { "✗" }) " " (spoken(&g.gate))
                    } " "
                }
                (set.note.as_deref().unwrap_or(""))
            }
            td {
                (compensation_action(c, set, &j))
                @if set.published_at.is_some() {
                    a href={ (set.unit_serial) "/compensation/" (set.version) "/certificate" } { "Certificate" }
                }
            }
        }
    }
}

/// One entry of the unit's audit trail.
fn audit_row(e: &AuditEvent) -> Markup {
    html! {
        tr {
            td { (e.at) }
            td { (e.actor) }
            td { (e.action) }
            td { @if let Some(v) = e.version { (v) } @else { "—" } }
            td { (e.work_order.as_deref().unwrap_or("—")) }
            td { (e.reason.as_deref().unwrap_or("")) }
        }
    }
}

/// One of the unit's flights, linking to its page.
fn flight_row(fl: &Flight) -> Markup {
    html! {
        tr {
            td { a href={ "../flights/" (fl.id) } { (fl.started_at) } }
            td { (fl.status) }
            td { (fl.reason.as_deref().unwrap_or("")) }
        }
    }
}

/// The header row of a table, one column per name.
fn header_row(columns: &[&str]) -> Markup {
    html! {
        thead { tr { @for c in columns { th scope="col" { (c) } } } }
    }
}

/// The unit page: one plot per sensor, the compensation history with its audit, the flights.
pub async fn unit_page(
    State(s): State<Shared>,
    c: Caller,
    ApiPath(serial): ApiPath<String>,
) -> Result<Markup, ApiError> {
    let u = crate::service::api::common::unit_or_404(&s, &serial).await?;
    // The plots: the whole history, thinned to what a plot can show.
    let ledger = unit_ledger(s.store.as_ref(), &u, &Default::default()).await?;
    let t = trend_of(
        &u,
        &unit_view(s.store.as_ref(), &u).await?,
        &ledger,
        Some(PLOT_POINTS),
    );
    let sets = s
        .store
        .compensation_history(u.id, HistoryScope::WithoutSuperseded, None, UNIT_PAGE_ROWS)
        .await?;
    let events = s
        .store
        .audit_events(Some(&u.serial), None, UNIT_PAGE_ROWS)
        .await?;
    let flights = s.store.list_flights(u.id, UNIT_PAGE_ROWS, None).await?;
    let adjustments = calibration::adjustments(&s, &u, &sets).await?;
    let installed = s.store.current_installation(u.id).await?;
    let cut = |n: usize| n as i64 == UNIT_PAGE_ROWS;
    let api = format!("../../v1/units/{}", u.serial);
    let body = html! {
        p.installed {
            @match &installed {
                Some(i) => { "On aircraft " strong { (i.aircraft_registration) } ", position " strong { (i.position) } " since " (i.installed_at) "." }
                None => "Not installed on an aircraft.",
            }
        }
        p {
            (u.sensor_class.name) " unit, part number " (u.part_number) ", limits "
            (u.limit_gyro_deg_h) " °/h and " (u.limit_accel_ug) " µg. Time base: " (t.time_base)
            "; mean normalised innovation "
            @if let Some(v) = t.mean_nis { (format!("{v:.2}")) " (5 when the noise model holds)" } @else { "—" }
            "."
        }
        @for (i, st) in t.sensors.iter().enumerate() { (sensor_figure(st, &u.serial, &as_left_steps(&adjustments, i))) }
        (calibration::adjustments_table(&adjustments))
        h2 { "Compensation history" }
        table {
            (header_row(&["Version", "Status", "Gyro X/Y/Z [°/h]", "Accel X/Y/Z [µg]", "Source",
                "Proposed by, at", "Published by, at", "Work order", "Gates, note", "Action"]))
            tbody { @for set in &sets { (compensation_row(&c, set)) } }
        }
        (older_rows(cut(sets.len()), &format!("{api}/compensation/history")))
        p class="note" { "Proposals superseded before they were published (by a newer publish, or the fleet filter's next proposal) are left out here; "
            a href={ (api) "/compensation/history" } { "the full history" } " lists them." }
        h2 { "Audit trail" }
        table {
            (header_row(&["When", "Who", "What", "Version", "Work order", "Why"]))
            tbody { @for e in &events { (audit_row(e)) } }
        }
        (older_rows(cut(events.len()), &format!("{api}/audit")))
        h2 { "Flights" }
        table {
            (header_row(&["Started", "Status", "Reason"]))
            tbody { @for fl in &flights { (flight_row(fl)) } }
        }
        (older_rows(cut(flights.len()), &format!("{api}/flights")))
    };
    Ok(page(
        &format!("Unit {}", u.serial),
        "../../",
        Some(&c),
        body,
    ))
}

/// The estimate's table: each sensor error and the final position error with its 1σ.
fn estimate_table(e: &EstimateJson) -> Markup {
    let sg = e.sigma.as_ref();
    let rows = [
        (
            "gyro X drift",
            e.gyro_drift_deg_h.x,
            sg.map(|s| s.gyro_drift_deg_h.x),
            "°/h",
        ),
        (
            "gyro Y drift",
            e.gyro_drift_deg_h.y,
            sg.map(|s| s.gyro_drift_deg_h.y),
            "°/h",
        ),
        (
            "gyro Z drift",
            e.gyro_drift_deg_h.z,
            sg.map(|s| s.gyro_drift_deg_h.z),
            "°/h",
        ),
        (
            "accel X bias",
            e.accel_bias_ug.x,
            sg.map(|s| s.accel_bias_ug.x),
            "µg",
        ),
        (
            "accel Z bias",
            e.accel_bias_ug.z,
            sg.map(|s| s.accel_bias_ug.z),
            "µg",
        ),
        (
            "final position error north",
            e.final_position_error_m.north,
            sg.map(|s| s.final_position_error_m.north),
            "m",
        ),
        (
            "final position error east",
            e.final_position_error_m.east,
            sg.map(|s| s.final_position_error_m.east),
            "m",
        ),
    ];
    let w = &e.rest_windows_s;
    html! {
        h2 { "Estimate" }
        table {
            (header_row(&["Sensor error", "Estimate", "1σ"]))
            tbody {
                @for (name, v, s1, unit) in rows {
                    tr {
                        th scope="row" { (name) }
                        td { (format!("{v:.5} {unit}")) }
                        td { @if let Some(x) = s1 { (format!("{x:.5} {unit}")) } @else { "—" } }
                    }
                }
            }
        }
        p {
            (format!("Condition number {:.2}; {} iteration(s), stopped: ", e.condition_number, e.iterations))
            (spoken(&e.termination)) ", "
            (e.variant)
            (format!("; rest windows {:.0}–{:.0} s and {:.0}–{:.0} s; verdict ", w.initial[0], w.initial[1], w.last[0], w.last[1]))
            (e.quality.verdict)
            @if !e.quality.reasons.is_empty() { " (" (e.quality.reasons.join("; ")) ")" }
            "."
        }
    }
}

/// The flight page: the estimate table, rest windows, condition number, the ground track.
pub async fn flight_page(
    State(s): State<Shared>,
    c: Caller,
    ApiPath(id): ApiPath<String>,
) -> Result<Markup, ApiError> {
    let f = s
        .store
        .get_flight(&id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no flight `{id}`")))?;
    let estimate = crate::service::api::flights::readable_estimate(&s, &id).await?;
    // Computed once by the worker: a page never navigates or reads a log.
    let track = match &estimate {
        None => None,
        Some(_) => match s.store.ground_track(&f.id).await {
            Ok(t) => t.map(|t| t.iter().map(|p| (p[1], p[0])).collect::<Vec<_>>()),
            Err(err) => {
                tracing::error!(flight = %f.id, error = %err, "stored ground track unreadable");
                None
            }
        },
    };
    let body = html! {
        p {
            "Unit " a href={ "../units/" (f.unit_serial) } { (f.unit_serial) }
            ", aircraft " (f.aircraft_registration.as_deref().unwrap_or("—"))
            ", started " (f.started_at) ", " (format!("{:.0}", f.duration_s)) " s, "
            (f.sample_count) " samples (" (f.sample_kind) ", " (f.earth_model) "). Status "
            strong { (f.status) }
            @if let Some(r) = &f.reason { ": " (r) }
            "."
        }
        @if let Some(e) = &estimate { (estimate_table(e)) }
        @if let Some(points) = track {
            figure {
                (chart(
                    "Ground track (SINS, compensated by this estimate)",
                    "longitude [°]",
                    "latitude [°]",
                    &[Series { name: "track".into(), points, color: PALETTE[0], ..Default::default() }],
                    &[],
                ))
                figcaption { "The SINS solution of the estimator's last pass over this flight (compensated by the set it converged at), decimated by the worker when it estimated the flight." }
            }
        }
    };
    Ok(page(
        &format!("Flight {}", f.started_at),
        "../../",
        Some(&c),
        body,
    ))
}

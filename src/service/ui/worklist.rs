//! The fleet page as a maintenance worklist (`/`, issue 16): per unit where it is, its
//! published set and the signature's expiry, its calibration due state, a pending approval,
//! its last flight's verdict, its suspect and rejected flights, a bias bar per sensor and its
//! alerts; searched, filtered, sorted and paged with plain GET forms and links (no script),
//! and exported as CSV — exactly the rows shown. One page of stored summaries, never a
//! history.

use super::layout::{badge, bias_bar, page, spoken};
use crate::fleet::alerts::AlertKind;
use crate::fleet::due::DueState;
use crate::fleet::unit_symbol;
use crate::service::access::roles::{Caller, Role};
use crate::service::api::fleet::FleetQuery;
use crate::service::compensation::cache::issued_at;
use crate::service::fleet::summary;
use crate::service::fleet::views::{AlertJson, SENSORS, SensorTrend};
use crate::service::http::extract::ApiQuery;
use crate::service::http::page::{PageQuery, csv_table, encode_component};
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::store::{AlertSort, FlightStatus, Timestamp, UnitKey, UnitSort, UnitSummaryRow};
use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use maud::{Markup, html};
use std::collections::HashMap;

/// Alerts listed on the fleet page (longest-standing first; the rest through the API).
const PAGE_ALERTS: i64 = 100;

/// The fleet page's orders, as its `sort` parameter names them.
const UNIT_SORTS: [&str; 5] = ["serial", "due", "worst", "forecast", "last_flight"];

fn sort_value(r: &UnitSummaryRow, sort: UnitSort) -> f64 {
    match sort {
        UnitSort::Serial => 0.0,
        UnitSort::Worst => r.sort_worst,
        UnitSort::Forecast => r.sort_forecast_h,
        UnitSort::LastFlight => r.last_flight_at_ms as f64,
        UnitSort::Due => r.sort_due,
    }
}

fn cursor_name(sort: UnitSort) -> &'static str {
    match sort {
        UnitSort::Serial => "fleet-page-serial",
        UnitSort::Worst => "fleet-page-worst",
        UnitSort::Forecast => "fleet-page-forecast",
        UnitSort::LastFlight => "fleet-page-last-flight",
        UnitSort::Due => "fleet-page-due",
    }
}

/// The query string of the page's own search and filters, with `sort` replaced when given
/// (for its column, next-page and export links).
fn filter_query(f: &FleetQuery, sort: Option<&str>) -> String {
    [
        ("q", f.q.as_deref()),
        ("aircraft", f.aircraft.as_deref()),
        ("part_number", f.part_number.as_deref()),
        ("sensor_class", f.sensor_class.as_deref()),
        ("kind", f.kind.as_deref()),
        ("sort", sort.or(f.sort.as_deref())),
    ]
    .into_iter()
    .filter_map(|(k, v)| v.filter(|v| !v.is_empty()).map(|v| (k, v)))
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

/// The search and filter form: serial or registration, aircraft, part number, class, alert
/// kind (the due states among them), order.
fn filter_form(f: &FleetQuery) -> Markup {
    let kinds: Vec<&str> = std::iter::once("")
        .chain(AlertKind::ALL.map(AlertKind::as_str))
        .collect();
    html! {
        form method="get" action="./" role="search" aria-label="search and filter units" {
            (text_field("q", "Serial or registration", &f.q))
            (text_field("aircraft", "Aircraft", &f.aircraft))
            (text_field("part_number", "Part number", &f.part_number))
            (text_field("sensor_class", "Class", &f.sensor_class))
            (choice("kind", "Alert or due", &kinds, &f.kind))
            (choice("sort", "Order", &UNIT_SORTS, &f.sort))
            button type="submit" { "Show" }
        }
    }
}

/// The signature's expiry of the set a unit is served now (renewed every half validity).
fn signature_expiry(r: &UnitSummaryRow, validity_days: u32, now: Timestamp) -> Option<Timestamp> {
    let validity_s = i64::from(validity_days) * 86_400;
    r.published_at
        .map(|p| issued_at(p, now, validity_s) + time::Duration::seconds(validity_s))
}

/// A stored due state as read (an unknown name reads as no set: never a 500).
fn due_state(r: &UnitSummaryRow) -> DueState {
    DueState::parse(&r.due_state).unwrap_or(DueState::NoSet)
}

fn due_badge(r: &UnitSummaryRow) -> Markup {
    let due = due_state(r);
    let (class, text) = match due {
        DueState::Overdue => ("badge", "overdue"),
        DueState::DueSoon => ("badge warn", "due soon"),
        DueState::Current => ("ok", "current"),
        DueState::NoSet => ("badge info", "no set"),
    };
    html! {
        span class=(class) { (text) }
        @if let Some(at) = r.due_at.filter(|_| due != DueState::NoSet) { " " (at.time().date()) }
    }
}

/// Everything a worklist row shows beside the summary: its alerts and rejected flights.
struct RowExtras {
    alerts: Vec<AlertJson>,
    rejected: i64,
    expires: Option<Timestamp>,
}

/// One unit's row of the worklist.
fn unit_row(r: &UnitSummaryRow, x: &RowExtras) -> Markup {
    let sensors = summary::sensors_of(r);
    html! {
        tr {
            td { (r.aircraft_registration.as_deref().unwrap_or("—")) }
            td { @if let Some(p) = r.position { (p) } @else { "—" } }
            td { a href={ "ui/units/" (r.serial) } { (r.serial) } }
            td { (r.sensor_class) }
            td {
                @if let Some(v) = r.published_version {
                    "v" (v)
                    @if let Some(e) = x.expires { br; small { "signed to " (e.time().date()) } }
                } @else { "—" }
            }
            td { (due_badge(r)) }
            td { @if r.pending_approvals > 0 { span.badge.warn { (r.pending_approvals) " waiting" } } @else { "—" } }
            td {
                @if let (Some(id), Some(at)) = (&r.last_flight_id, &r.last_flight_at) {
                    a href={ "ui/flights/" (id) } { (at.time().date()) }
                    @match r.last_verdict.as_deref() {
                        Some("suspect") => { " " span.badge.warn { "suspect" } }
                        Some(v) => { " " span.ok { (v) } }
                        None => {}
                    }
                } @else { "—" }
            }
            td { (r.flights_suspect) " / " (x.rejected) }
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
                @if x.alerts.is_empty() {
                    span.ok { "none" }
                } @else {
                    @for (i, a) in x.alerts.iter().enumerate() {
                        @if i > 0 { " " }
                        (badge(a))
                    }
                }
            }
        }
    }
}

/// The page's alert section: counts by kind and the longest-standing alerts.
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
                        a href={ "v1/fleet/alerts?" (filter_query(f, Some("unit"))) "limit=1000" } { "the alert list" }
                    }
                    "."
                }
                div.scroll {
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
}

/// A column header; a sortable one links to the page in its order (`aria-sort` on the one in
/// force).
fn column(f: &FleetQuery, label: &str, sort: Option<&str>, current: &str) -> Markup {
    html! {
        @match sort {
            Some(name) => {
                th scope="col" aria-sort=[(name == current).then_some("ascending")] {
                    a href={ "./?" (filter_query(f, Some(name))) } { (label) }
                    @if name == current { " ▲" }
                }
            }
            None => { th scope="col" { (label) } }
        }
    }
}

/// The worklist's columns: label and, for the sortable ones, the order that sorts by them.
const COLUMNS: [(&str, Option<&str>); 9] = [
    ("Aircraft", None),
    ("Position", None),
    ("Unit", Some("serial")),
    ("Class", None),
    ("Published", None),
    ("Calibration due", Some("due")),
    ("Approval", None),
    ("Last flight", Some("last_flight")),
    ("Suspect / rejected", None),
];

/// The rows shown as CSV: the same units, columns and values (biases in their boundary
/// units), alerts by kind.
fn csv_of(rows: &[(UnitSummaryRow, RowExtras)]) -> Result<String, ApiError> {
    let mut head: Vec<String> = [
        "aircraft_registration",
        "position",
        "unit_serial",
        "sensor_class",
        "part_number",
        "published_version",
        "signature_expires_at",
        "due_state",
        "due_at",
        "pending_approvals",
        "last_flight_at",
        "last_verdict",
        "flights_suspect",
        "flights_rejected",
    ]
    .map(String::from)
    .to_vec();
    head.extend(SENSORS.map(|(n, u, _)| format!("{n}_{u}")));
    head.push("alerts".into());
    let opt = |v: Option<String>| v.unwrap_or_default();
    let records = rows.iter().map(|(r, x)| {
        let sensors: Vec<SensorTrend> = summary::sensors_of(r);
        let mut rec: Vec<String> = vec![
            opt(r.aircraft_registration.clone()),
            opt(r.position.map(|p| p.to_string())),
            r.serial.clone(),
            r.sensor_class.clone(),
            r.part_number.clone(),
            opt(r.published_version.map(|v| v.to_string())),
            opt(x.expires.map(|t| t.to_string())),
            due_state(r).as_str().to_string(),
            opt(r.due_at.map(|t| t.to_string())),
            r.pending_approvals.to_string(),
            opt(r.last_flight_at.map(|t| t.to_string())),
            opt(r.last_verdict.clone()),
            r.flights_suspect.to_string(),
            x.rejected.to_string(),
        ];
        for (name, _, _) in SENSORS {
            rec.push(opt(sensors
                .iter()
                .find(|t| t.sensor == name)
                .and_then(|t| t.current.as_ref())
                .map(|c| c.value.to_string())));
        }
        let kinds: Vec<&str> = x.alerts.iter().map(|a| a.kind.as_str()).collect();
        rec.push(kinds.join(";"));
        rec
    });
    csv_table(&head, records)
}

/// The fleet page: one page of stored unit summaries (searched, filtered, sorted,
/// keyset-paged) and the longest-standing alerts with their counts — or, with `format=csv`,
/// the same page's rows as CSV.
pub async fn fleet_page(
    State(s): State<Shared>,
    c: Caller,
    ApiQuery(f): ApiQuery<FleetQuery>,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Response, ApiError> {
    let f = f.without_blanks();
    let csv = q.csv_format()?;
    let now = time::OffsetDateTime::now_utc();
    let filter = f.filter(now)?;
    let sort: UnitSort = f.sort(&UNIT_SORTS)?;
    let req = q.request::<UnitKey>(cursor_name(sort))?;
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
    let ids: Vec<i64> = units.items.iter().map(|r| r.unit_id).collect();
    let rejected: HashMap<i64, i64> = s
        .store
        .status_counts_of(&ids, FlightStatus::Rejected)
        .await?
        .into_iter()
        .collect();
    let today = Timestamp::from_unix_ms(crate::fleet::calendar::unix_ms(now));
    let shown: Vec<(UnitSummaryRow, RowExtras)> = units
        .items
        .iter()
        .map(|r| {
            let mut alerts = badges.remove(&r.unit_id).unwrap_or_default();
            if summary::is_silent(r, &filter) {
                alerts.push(summary::alert_json(summary::silent_alert(r, &filter), now));
            }
            let extras = RowExtras {
                alerts,
                rejected: rejected.get(&r.unit_id).copied().unwrap_or(0),
                expires: signature_expiry(r, s.config.compensation_validity_days, today),
            };
            (r.clone(), extras)
        })
        .collect();
    if csv {
        return Ok((
            [
                (
                    header::CONTENT_TYPE,
                    HeaderValue::from_static("text/csv; charset=utf-8"),
                ),
                (
                    header::CONTENT_DISPOSITION,
                    HeaderValue::from_static("attachment; filename=\"recal-fleet.csv\""),
                ),
            ],
            csv_of(&shown)?,
        )
            .into_response());
    }
    let counts = s.store.alert_counts(&filter).await?;
    let listed: Vec<AlertJson> = s
        .store
        .alerts_page(&filter, AlertSort::Since, None, PAGE_ALERTS)
        .await?
        .into_iter()
        .map(|a| summary::alert_json(a, now))
        .collect();
    let current_sort = f.sort.as_deref().unwrap_or(UNIT_SORTS[0]);
    let here = match &q.cursor {
        Some(cur) => format!("limit={}&cursor={}&", req.limit, encode_component(cur)),
        None => format!("limit={}&", req.limit),
    };
    let body = html! {
        (filter_form(&f))
        (alert_section(&f, &counts, &listed))
        section aria-labelledby="units" {
            h2 #units { "Units" }
            p {
                "Each bar is the fused bias against the unit's maintenance limit (full box = 150 %, mark = 100 %); the arrow is the bias's drift when it is significant (2σ): ↑ rising, ↓ falling, its tooltip says towards or away from which limit. "
                a href={ "./?" (filter_query(&f, None)) (here) "format=csv" } { "Export CSV" } " (the rows shown)."
            }
            div.scroll {
                table {
                    thead { tr {
                        @for (label, order) in COLUMNS { (column(&f, label, order, current_sort)) }
                        @for (name, unit, _) in SENSORS {
                            (column(&f, &format!("{} [{}]", spoken(name), unit_symbol(unit)), None, current_sort))
                        }
                        (column(&f, "Alerts", None, current_sort))
                    } }
                    tbody {
                        @for (r, x) in &shown { (unit_row(r, x)) }
                    }
                }
            }
            p { "Order: " a href={ "./?" (filter_query(&f, Some("worst"))) } { "nearest its limit" } ", "
                a href={ "./?" (filter_query(&f, Some("forecast"))) } { "soonest forecast crossing" } "." }
            @if let Some(next) = &units.next_cursor {
                p { a rel="next" href={ "./?" (filter_query(&f, None)) "limit=" (req.limit) "&cursor=" (next) } { "Next units" } }
            }
            @if c.may(Role::Admin) {
                p { a href="v1/audit?format=csv&limit=1000" { "The fleet's audit trail (CSV)" } }
            }
        }
    };
    Ok(page("Fleet", "", Some(&c), body).into_response())
}

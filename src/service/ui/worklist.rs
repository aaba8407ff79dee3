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
use crate::store::{AlertSort, Timestamp, UnitKey, UnitOrder, UnitSort, UnitSummaryRow};
use axum::extract::State;
use axum::http::{HeaderValue, header};
use axum::response::{IntoResponse, Response};
use maud::{Markup, html};
use std::collections::HashMap;

/// Alerts listed on the fleet page (longest-standing first; the rest through the API).
const PAGE_ALERTS: i64 = 100;

/// The order the page was asked for: `sort=<name>` of any column ([`UnitSort::name`]), or
/// `sort=-<name>` for it reversed; by serial when absent.
fn unit_order(f: &FleetQuery) -> Result<UnitOrder, ApiError> {
    let asked = f.sort.as_deref().unwrap_or("serial");
    let (name, reverse) = match asked.strip_prefix('-') {
        Some(name) => (name, true),
        None => (asked, false),
    };
    let sort = UnitSort::named(name).ok_or_else(|| {
        let names: Vec<&str> = UnitSort::ALL.map(UnitSort::name).to_vec();
        ApiError::bad_request(
            "invalid-query",
            format!(
                "sort must be one of {} (a leading - reverses it), found `{}`",
                names.join(", "),
                crate::log::error::excerpt(asked)
            ),
        )
    })?;
    Ok(UnitOrder { sort, reverse })
}

/// An order as the `sort` parameter writes it.
fn order_param(o: UnitOrder) -> String {
    if o.reverse {
        format!("-{}", o.sort.name())
    } else {
        o.sort.name().to_string()
    }
}

/// Whether an order, unreversed, puts the largest values first (counts, biases, the worst).
fn largest_first(sort: UnitSort) -> bool {
    matches!(
        sort,
        UnitSort::Approvals
            | UnitSort::FlaggedFlights
            | UnitSort::Worst
            | UnitSort::Bias(_)
            | UnitSort::Alerts
    )
}

/// A page cursor's key: the order it was issued in and the last row's key in it.
type PageKey = (String, UnitKey);

/// The key to continue after, checked against the order asked for (a cursor of another order
/// or shape is refused, not misread).
fn continue_after(after: Option<PageKey>, order: UnitOrder) -> Result<Option<UnitKey>, ApiError> {
    match after {
        None => Ok(None),
        Some((issued, key))
            if issued == order_param(order) && key.len() == order.sort.key_len() =>
        {
            Ok(Some(key))
        }
        Some(_) => Err(ApiError::bad_request(
            "invalid-query",
            "cursor was issued for another order of the fleet page",
        )),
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
    // Every order by name; a reversed one (from a column's link) is offered as it stands.
    let mut orders: Vec<String> = UnitSort::ALL.map(|o| o.name().to_string()).to_vec();
    if let Some(current) = f.sort.as_deref().filter(|s| s.starts_with('-')) {
        orders.push(current.to_string());
    }
    let orders: Vec<&str> = orders.iter().map(String::as_str).collect();
    html! {
        form method="get" action="./" role="search" aria-label="search and filter units" {
            (text_field("q", "Serial or registration", &f.q))
            (text_field("aircraft", "Aircraft", &f.aircraft))
            (text_field("part_number", "Part number", &f.part_number))
            (text_field("sensor_class", "Class", &f.sensor_class))
            (choice("kind", "Alert or due", &kinds, &f.kind))
            (choice("sort", "Order", &orders, &f.sort))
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

/// Everything a worklist row shows beside the summary: its alerts and signature expiry.
struct RowExtras {
    alerts: Vec<AlertJson>,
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
            td { (r.flights_suspect) " / " (r.flights_rejected) }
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

/// A column header, linking to the page in its order — or, when that order is in force,
/// reversed (`aria-sort` and an arrow say which way the values run).
fn column(f: &FleetQuery, label: &str, sort: UnitSort, current: UnitOrder) -> Markup {
    let here = current.sort == sort;
    let next = UnitOrder {
        sort,
        reverse: here && !current.reverse,
    };
    let descending = largest_first(sort) != (here && current.reverse);
    html! {
        th scope="col" aria-sort=[here.then_some(if descending { "descending" } else { "ascending" })] {
            a href={ "./?" (filter_query(f, Some(&order_param(next)))) } { (label) }
            @if here { @if descending { " ▼" } @else { " ▲" } }
        }
    }
}

/// The worklist's columns before the sensors': label and the order that sorts by it.
const COLUMNS: [(&str, UnitSort); 9] = [
    ("Aircraft", UnitSort::Aircraft),
    ("Position", UnitSort::Position),
    ("Unit", UnitSort::Serial),
    ("Class", UnitSort::Class),
    ("Published", UnitSort::Published),
    ("Calibration due", UnitSort::Due),
    ("Approval", UnitSort::Approvals),
    ("Last flight", UnitSort::LastFlight),
    ("Suspect / rejected", UnitSort::FlaggedFlights),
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
            r.flights_rejected.to_string(),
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
    let order = unit_order(&f)?;
    let req = q.request::<PageKey>("fleet-page")?;
    let after = continue_after(req.after.clone(), order)?;
    let rows = s
        .store
        .summaries_page(&filter, order, after, req.fetch())
        .await?;
    let units = req.page(rows, |(_, k)| (order_param(order), k.clone()), |(r, _)| r)?;
    let serials: Vec<&str> = units.items.iter().map(|r| r.serial.as_str()).collect();
    let mut badges: HashMap<i64, Vec<AlertJson>> = HashMap::new();
    for a in s.store.alerts_of_units(&serials).await? {
        badges
            .entry(a.unit_id)
            .or_default()
            .push(summary::alert_json(a, now));
    }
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
                        @for (label, sort) in COLUMNS { (column(&f, label, sort, order)) }
                        @for (i, (name, unit, _)) in SENSORS.iter().enumerate() {
                            (column(&f, &format!("{} [{}]", spoken(name), unit_symbol(unit)), UnitSort::Bias(i), order))
                        }
                        (column(&f, "Alerts", UnitSort::Alerts, order))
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

//! The maintenance dashboard: server-rendered HTML with inline SVG and inline CSS, no external
//! assets (it must work on an offline maintenance laptop), relative links only. Fleet page at
//! `/`, unit pages at `/ui/units/{serial}`, flight pages at `/ui/flights/{id}`.

use crate::fleet::alerts::AlertKind;
use crate::plot::{HLine, PALETTE, Series, chart};
use crate::service::access::roles::{Caller, Role};
use crate::service::api::fleet::FleetQuery;
use crate::service::fleet::summary;
use crate::service::fleet::views::{AlertJson, SENSORS, trend_of, unit_ledger, unit_view};
use crate::service::http::extract::ApiPath;
use crate::service::http::extract::ApiQuery;
use crate::service::http::page::PageQuery;
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::store::{AlertSort, UnitKey, UnitSort, UnitSummaryRow};
use axum::Form;
use axum::extract::State;
use axum::response::{Html, IntoResponse, Redirect, Response};
use std::fmt::Write;

const STYLE: &str = "body{font-family:system-ui,sans-serif;margin:1.5rem;color:#222}table{border-collapse:collapse;margin:0.5rem 0 1.5rem}th,td{border-bottom:1px solid #ddd;padding:0.3rem 0.6rem;text-align:left;vertical-align:middle}th{background:#f3f3f3}.badge{display:inline-block;border-radius:0.6rem;padding:0.05rem 0.5rem;margin:0.1rem;font-size:0.85em;color:#fff;background:#b03a2e}.badge.warn{background:#b9770e}.badge.info{background:#566573}.ok{color:#1e8449}nav a{margin-right:1rem}figure{margin:0 0 1.5rem}figcaption{font-size:0.9em;color:#555}";

pub fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// A whole page. `root` is the relative path back to `/` ("" on the fleet page, "../../" on a
/// unit or flight page); with a signed-in session the bar names the caller and offers sign-out.
pub fn page(title: &str, root: &str, who: Option<&Caller>, body: &str) -> Html<String> {
    let session = who
        .and_then(|c| {
            c.csrf.as_ref().map(|csrf| {
                format!(
                    "<form method=\"post\" action=\"{root}ui/sign-out\" style=\"display:inline\">Signed in as {} ({}) <input type=\"hidden\" name=\"csrf\" value=\"{}\"><button type=\"submit\">Sign out</button></form>",
                    esc(&c.name),
                    c.role.as_str(),
                    esc(csrf)
                )
            })
        })
        .unwrap_or_default();
    Html(format!(
        "<!doctype html><html lang=\"en\"><head><meta charset=\"utf-8\"><meta name=\"viewport\" content=\"width=device-width,initial-scale=1\"><title>{} — recal</title><style>{STYLE}</style></head><body><nav aria-label=\"site\"><a href=\"{}\">Fleet</a> <a href=\"{root}docs/\">API docs</a> {session}</nav><main><h1>{}</h1>{body}</main></body></html>",
        esc(title),
        if root.is_empty() { "./" } else { root },
        esc(title)
    ))
}

/// The hidden CSRF field of a session's forms (none with a bearer key or auth off).
fn csrf_field(c: &Caller) -> String {
    c.csrf
        .as_ref()
        .map(|t| format!("<input type=\"hidden\" name=\"csrf\" value=\"{}\">", esc(t)))
        .unwrap_or_default()
}

fn badge(a: &AlertJson) -> String {
    let class = match a.kind.as_str() {
        "over_limit" | "step_change" => "badge",
        "forecast_within_horizon" | "suspect_estimate" | "stale_set" => "badge warn",
        _ => "badge info",
    };
    format!(
        "<span class=\"{class}\" title=\"{}\">{}{}</span>",
        esc(&a.reason),
        esc(&a.kind.replace('_', " ")),
        a.sensor
            .as_ref()
            .map(|s| format!(": {}", esc(s)))
            .unwrap_or_default()
    )
}

/// A bias-against-limit bar: |b|/limit as a bar in a box, with text alternative.
fn bias_bar(
    sensor: &str,
    value: Option<f64>,
    limit: f64,
    unit: &str,
    drift: Option<(f64, f64)>,
) -> String {
    let Some(v) = value else {
        // An empty box with its limit mark: the unit is there, nothing fused yet.
        return format!(
            "<svg width=\"110\" height=\"16\" role=\"img\" aria-label=\"{sensor}: no fused flight yet (limit {limit} {unit})\"><title>{sensor}: no fused flight yet</title><rect x=\"0\" y=\"3\" width=\"100\" height=\"10\" fill=\"#eee\"/><line x1=\"66.7\" y1=\"0\" x2=\"66.7\" y2=\"16\" stroke=\"#222\"/></svg> —"
        );
    };
    let frac = (v.abs() / limit).min(1.5);
    let color = if frac >= 1.0 {
        "#b03a2e"
    } else if frac >= 0.7 {
        "#b9770e"
    } else {
        "#1e8449"
    };
    let arrow = match drift {
        Some((d, s)) if d.abs() > 2.0 * s => {
            if d * v.signum() > 0.0 {
                "↗"
            } else {
                "↘"
            }
        }
        _ => "→",
    };
    let w = (frac / 1.5 * 100.0).round();
    format!(
        "<svg width=\"110\" height=\"16\" role=\"img\" aria-label=\"{sensor}: {v:.4} {unit}, {:.0} % of the limit {limit} {unit}\"><title>{sensor}: {v:.4} {unit} ({:.0} % of limit)</title><rect x=\"0\" y=\"3\" width=\"100\" height=\"10\" fill=\"#eee\"/><rect x=\"0\" y=\"3\" width=\"{w}\" height=\"10\" fill=\"{color}\"/><line x1=\"66.7\" y1=\"0\" x2=\"66.7\" y2=\"16\" stroke=\"#222\"/></svg> {v:.4} {arrow}",
        frac * 100.0,
        frac * 100.0
    )
}

/// Alerts listed on the fleet page (longest-standing first; the rest through the API).
const PAGE_ALERTS: i64 = 100;

fn sort_value(r: &UnitSummaryRow, sort: UnitSort) -> f64 {
    match sort {
        UnitSort::Serial => 0.0,
        UnitSort::Worst => r.sort_worst,
        UnitSort::Forecast => r.sort_forecast_h,
        UnitSort::LastFlight => r.last_flight_at_ms as f64,
    }
}

/// The query string of the fleet page's own filters (for its next-page link).
fn filter_query(f: &FleetQuery) -> String {
    let mut q = String::new();
    for (k, v) in [
        ("aircraft", &f.aircraft),
        ("part_number", &f.part_number),
        ("sensor_class", &f.sensor_class),
        ("kind", &f.kind),
        ("sort", &f.sort),
    ] {
        if let Some(v) = v.as_ref().filter(|v| !v.is_empty()) {
            let _ = write!(
                q,
                "{k}={}&",
                crate::service::http::page::encode_component(v)
            );
        }
    }
    q
}

/// The filter form: aircraft, part number, class, alert kind, order.
fn filter_form(f: &FleetQuery) -> String {
    let text = |name: &str, label: &str, v: &Option<String>| {
        format!(
            "<label>{label} <input name=\"{name}\" size=\"10\" value=\"{}\"></label> ",
            esc(v.as_deref().unwrap_or(""))
        )
    };
    let select = |name: &str, label: &str, options: &[&str], v: &Option<String>| {
        let mut out = format!("<label>{label} <select name=\"{name}\">");
        for o in options {
            let selected = if v.as_deref().unwrap_or("") == *o {
                " selected"
            } else {
                ""
            };
            let shown = if o.is_empty() { "any" } else { o };
            let _ = write!(
                out,
                "<option value=\"{o}\"{selected}>{}</option>",
                shown.replace('_', " ")
            );
        }
        out.push_str("</select></label> ");
        out
    };
    let mut kinds = vec![""];
    kinds.extend(AlertKind::ALL.map(|k| k.as_str()));
    format!(
        "<form method=\"get\" action=\"./\" aria-label=\"filter units\">{}{}{}{}{}<button type=\"submit\">Show</button></form>",
        text("aircraft", "Aircraft", &f.aircraft),
        text("part_number", "Part number", &f.part_number),
        text("sensor_class", "Class", &f.sensor_class),
        select("kind", "Alert", &kinds, &f.kind),
        select(
            "sort",
            "Order",
            &["serial", "worst", "forecast", "last_flight"],
            &f.sort
        ),
    )
}

/// The fleet page: one page of stored unit summaries (filterable, sortable, keyset-paged)
/// and the longest-standing alerts, with their counts — never a unit's history.
pub async fn fleet_page(
    State(s): State<Shared>,
    c: Caller,
    ApiQuery(f): ApiQuery<FleetQuery>,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Html<String>, ApiError> {
    let now = time::OffsetDateTime::now_utc();
    let filter = f.filter(now)?;
    let sort: UnitSort = f.sort(&["serial", "worst", "forecast", "last_flight"])?;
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
    let units = req.page(rows, |r| (sort_value(r, sort), r.serial.clone()), |r| r);
    let serials: Vec<&str> = units.items.iter().map(|r| r.serial.as_str()).collect();
    let mut badges: std::collections::HashMap<i64, Vec<AlertJson>> = Default::default();
    for a in s.store.alerts_of_units(&serials).await? {
        badges
            .entry(a.unit_id)
            .or_default()
            .push(summary::alert_json(a, now));
    }
    let mut rows = String::new();
    for r in &units.items {
        let mut alerts = badges.remove(&r.unit_id).unwrap_or_default();
        if summary::is_silent(r, &filter) {
            alerts.push(summary::alert_json(summary::silent_alert(r, &filter), now));
        }
        let last = r
            .last_flight_id
            .as_ref()
            .zip(r.last_flight_at.as_ref())
            .map(|(id, at)| format!("<a href=\"ui/flights/{}\">{}</a>", esc(id), esc(at)))
            .unwrap_or_else(|| "—".into());
        let _ = write!(
            rows,
            "<tr><td>{}</td><td>{}</td><td><a href=\"ui/units/{}\">{}</a></td><td>{}</td><td>{last}</td>",
            r.aircraft_registration
                .as_deref()
                .map(esc)
                .unwrap_or_else(|| "—".into()),
            r.position
                .map(|p| p.to_string())
                .unwrap_or_else(|| "—".into()),
            esc(&r.serial),
            esc(&r.serial),
            esc(&r.sensor_class)
        );
        let sensors = summary::sensors_of(r);
        for (name, unit, _) in SENSORS {
            let st = sensors.iter().find(|t| t.sensor == name);
            let cell = match st {
                Some(st) => bias_bar(
                    &st.sensor,
                    st.current.as_ref().map(|c| c.value),
                    st.limit,
                    &st.unit,
                    st.drift_per_1000h.as_ref().map(|d| (d.value, d.sigma)),
                ),
                None => format!("{name} [{unit}]: —"),
            };
            let _ = write!(rows, "<td>{cell}</td>");
        }
        let _ = write!(
            rows,
            "<td>{}</td></tr>",
            if alerts.is_empty() {
                "<span class=\"ok\">none</span>".to_string()
            } else {
                alerts.iter().map(badge).collect::<Vec<_>>().join(" ")
            }
        );
    }
    let counts = s.store.alert_counts(&filter).await?;
    let total: i64 = counts.iter().map(|c| c.1).sum();
    let listed = s
        .store
        .alerts_page(&filter, AlertSort::Since, None, PAGE_ALERTS)
        .await?;
    let mut body = String::new();
    body.push_str(&filter_form(&f));
    let _ = write!(
        body,
        "<section aria-labelledby=\"alerts\"><h2 id=\"alerts\">Alerts ({total})</h2>"
    );
    if total == 0 {
        body.push_str("<p class=\"ok\">No alerts.</p>");
    } else {
        let by_kind: Vec<String> = counts
            .iter()
            .map(|(k, n)| format!("{} {n}", esc(&k.replace('_', " "))))
            .collect();
        let _ = write!(
            body,
            "<p>{}. Longest-standing first{}.</p>",
            by_kind.join(", "),
            if total > PAGE_ALERTS {
                format!(
                    "; the first {PAGE_ALERTS} shown, all of them page by page in <a href=\"v1/fleet/alerts?{}limit=1000\">the alert list</a>",
                    filter_query(&f)
                )
            } else {
                String::new()
            }
        );
        body.push_str("<table><thead><tr><th scope=\"col\">Unit</th><th scope=\"col\">Alert</th><th scope=\"col\">Reason</th><th scope=\"col\">Since</th></tr></thead><tbody>");
        for a in listed.into_iter().map(|a| summary::alert_json(a, now)) {
            let _ = write!(
                body,
                "<tr><td><a href=\"ui/units/{}\">{}</a></td><td>{}</td><td>{}</td><td>{}</td></tr>",
                esc(&a.unit_serial),
                esc(&a.unit_serial),
                badge(&a),
                esc(&a.reason),
                esc(&a.since)
            );
        }
        body.push_str("</tbody></table>");
    }
    body.push_str("</section><section aria-labelledby=\"units\"><h2 id=\"units\">Units</h2><p>Each bar is the fused bias against the unit's maintenance limit (full box = 150 %, mark = 100 %); the arrow is the drift when it is significant (2σ).</p><table><thead><tr><th scope=\"col\">Aircraft</th><th scope=\"col\">Position</th><th scope=\"col\">Unit</th><th scope=\"col\">Class</th><th scope=\"col\">Last flight</th>");
    for (name, unit, _) in SENSORS {
        let _ = write!(
            body,
            "<th scope=\"col\">{} [{}]</th>",
            name.replace('_', " "),
            if unit == "deg_h" { "°/h" } else { "µg" }
        );
    }
    body.push_str("<th scope=\"col\">Alerts</th></tr></thead><tbody>");
    body.push_str(&rows);
    body.push_str("</tbody></table>");
    if let Some(next) = &units.next_cursor {
        let _ = write!(
            body,
            "<p><a rel=\"next\" href=\"./?{}limit={}&cursor={}\">Next units</a></p>",
            filter_query(&f),
            req.limit,
            esc(next)
        );
    }
    body.push_str("</section>");
    Ok(page("Fleet", "", Some(&c), &body))
}

/// Points per sensor on the unit page's plots (each suspect flight and extreme kept).
const PLOT_POINTS: usize = 400;

/// The unit page: one plot per sensor, the compensation history with its audit, the flights.
pub async fn unit_page(
    State(s): State<Shared>,
    c: Caller,
    ApiPath(serial): ApiPath<String>,
) -> Result<Html<String>, ApiError> {
    let u = crate::service::api::common::unit_or_404(&s, &serial).await?;
    // The plots: the whole history, thinned to what a plot can show.
    let ledger = unit_ledger(s.store.as_ref(), &u, &Default::default()).await?;
    let t = trend_of(
        &u,
        &unit_view(s.store.as_ref(), &u).await?,
        &ledger,
        Some(PLOT_POINTS),
    );
    let mut body = format!(
        "<p>{} unit, part number {}, limits {} °/h and {} µg. Time base: {}; mean normalised innovation {}.</p>",
        esc(&u.sensor_class),
        esc(&u.part_number),
        u.limit_gyro_deg_h,
        u.limit_accel_ug,
        esc(&t.time_base),
        t.mean_nis
            .map(|v| format!("{v:.2} (5 when the noise model holds)"))
            .unwrap_or_else(|| "—".into())
    );
    for st in &t.sensors {
        let unit = if st.unit == "deg_h" { "°/h" } else { "µg" };
        let hours: Vec<f64> = st.history.iter().map(|p| p.operating_hours).collect();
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
        if let (Some(c), Some(d), Some(&now)) = (&st.current, &st.drift_per_1000h, hours.last()) {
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
        let title = format!("{} of {}", st.sensor.replace('_', " "), u.serial);
        let svg = chart(
            &title,
            "operating hours",
            &format!("bias [{unit}]"),
            &series,
            &lines,
        );
        let caption = match (&st.current, &st.drift_per_1000h) {
            (Some(c), Some(d)) => format!(
                "Now {:.4} ± {:.4} {unit}; drift {:.4} ± {:.4} {unit} per 1000 h; forecast: {}{}.",
                c.value,
                c.sigma,
                d.value,
                d.sigma,
                esc(&st.forecast.status),
                st.forecast
                    .crossing_operating_hours
                    .map(|h| format!(
                        " at {h:.0} h{}",
                        st.forecast
                            .crossing_date
                            .as_ref()
                            .map(|d| format!(" (about {d})"))
                            .unwrap_or_default()
                    ))
                    .unwrap_or_default()
            ),
            _ => "No fused flight yet.".into(),
        };
        let _ = write!(
            body,
            "<figure>{svg}<figcaption>{caption}</figcaption></figure>"
        );
    }
    body.push_str("<h2>Compensation history</h2><table><thead><tr><th scope=\"col\">Version</th><th scope=\"col\">Status</th><th scope=\"col\">Gyro X/Y/Z [°/h]</th><th scope=\"col\">Accel X/Y/Z [µg]</th><th scope=\"col\">Source</th><th scope=\"col\">Proposed by, at</th><th scope=\"col\">Published by, at</th><th scope=\"col\">Work order</th><th scope=\"col\">Gates, note</th><th scope=\"col\">Action</th></tr></thead><tbody>");
    let sets = s
        .store
        .compensation_history(u.id, None, UNIT_PAGE_ROWS)
        .await?;
    let more_sets = sets.len() as i64 == UNIT_PAGE_ROWS;
    for set in sets {
        let j = crate::service::wire::CompensationJson::from(&set);
        let gates: String = j
            .gates
            .iter()
            .map(|g| {
                format!(
                    "<span class=\"{}\" title=\"{}\">{} {}</span> ",
                    if g.passed { "ok" } else { "badge warn" },
                    esc(&g.detail),
                    if g.passed { "✓" } else { "✗" },
                    esc(&g.gate.replace('_', " "))
                )
            })
            .collect();
        let published = set
            .published_by
            .as_ref()
            .map(|p| {
                format!(
                    "{}, {}{}",
                    esc(p),
                    esc(set.published_at.as_deref().unwrap_or("")),
                    set.approved_by
                        .as_ref()
                        .map(|a| format!("; approved by {}", esc(a)))
                        .unwrap_or_default()
                )
            })
            .unwrap_or_else(|| "—".into());
        let _ = write!(
            body,
            "<tr><td>{}</td><td>{}</td><td>{:.4} / {:.4} / {:.4}</td><td>{:.1} / {:.1} / {:.1}</td><td>{}</td><td>{}, {}</td><td>{}</td><td>{}</td><td>{gates}{}</td><td>{}</td></tr>",
            set.version,
            esc(&set.status),
            set.gyro_deg_h[0],
            set.gyro_deg_h[1],
            set.gyro_deg_h[2],
            set.accel_ug[0],
            set.accel_ug[1],
            set.accel_ug[2],
            esc(&set.source),
            esc(&set.proposed_by),
            esc(&set.proposed_at),
            published,
            esc(set.work_order.as_deref().unwrap_or("—")),
            esc(set.note.as_deref().unwrap_or("")),
            compensation_action(&c, &u.serial, &j)
        );
    }
    body.push_str("</tbody></table>");
    body.push_str(&older_rows(
        more_sets,
        &format!("../../v1/units/{}/compensation/history", esc(&u.serial)),
    ));
    body.push_str("<h2>Audit trail</h2><table><thead><tr><th scope=\"col\">When</th><th scope=\"col\">Who</th><th scope=\"col\">What</th><th scope=\"col\">Version</th><th scope=\"col\">Work order</th><th scope=\"col\">Why</th></tr></thead><tbody>");
    let events = s
        .store
        .audit_events(Some(&u.serial), None, UNIT_PAGE_ROWS)
        .await?;
    let more_events = events.len() as i64 == UNIT_PAGE_ROWS;
    for e in events {
        let _ = write!(
            body,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
            esc(&e.at),
            esc(&e.actor),
            esc(&e.action),
            e.version
                .map(|v| v.to_string())
                .unwrap_or_else(|| "—".into()),
            esc(e.work_order.as_deref().unwrap_or("—")),
            esc(e.reason.as_deref().unwrap_or(""))
        );
    }
    body.push_str("</tbody></table>");
    body.push_str(&older_rows(
        more_events,
        &format!("../../v1/units/{}/audit", esc(&u.serial)),
    ));
    body.push_str("<h2>Flights</h2><table><thead><tr><th scope=\"col\">Started</th><th scope=\"col\">Status</th><th scope=\"col\">Reason</th></tr></thead><tbody>");
    let flights = s.store.list_flights(u.id, UNIT_PAGE_ROWS, None).await?;
    let more_flights = flights.len() as i64 == UNIT_PAGE_ROWS;
    for fl in flights {
        let _ = write!(
            body,
            "<tr><td><a href=\"../flights/{}\">{}</a></td><td>{}</td><td>{}</td></tr>",
            esc(&fl.id),
            esc(&fl.started_at),
            esc(&fl.status),
            esc(fl.reason.as_deref().unwrap_or(""))
        );
    }
    body.push_str("</tbody></table>");
    body.push_str(&older_rows(
        more_flights,
        &format!("../../v1/units/{}/flights", esc(&u.serial)),
    ));
    Ok(page(
        &format!("Unit {}", u.serial),
        "../../",
        Some(&c),
        &body,
    ))
}

/// How many of a unit's versions, audit entries and flights its page shows (newest first).
const UNIT_PAGE_ROWS: i64 = 100;

/// Under a table cut at [`UNIT_PAGE_ROWS`]: where the older rows are (the paginated API list).
fn older_rows(cut: bool, api: &str) -> String {
    if cut {
        format!(
            "<p>The newest {UNIT_PAGE_ROWS} are shown; older ones page by page in <a href=\"{api}?limit=1000\">the API list</a>.</p>"
        )
    } else {
        String::new()
    }
}

/// The form a maintenance caller gets beside a proposal: publish (with a work order), or, when
/// a publish waits for a second person, approve.
fn compensation_action(
    c: &Caller,
    serial: &str,
    j: &crate::service::wire::CompensationJson,
) -> String {
    if j.status != "proposed" || !c.may(Role::Maintenance) {
        return String::new();
    }
    let action = format!("{}/compensation/{}", esc(serial), j.version);
    match &j.approval {
        Some(a) => format!(
            "<form method=\"post\" action=\"{action}/approve\">Requested by {} ({}) {}<button type=\"submit\">Approve</button></form>",
            esc(&a.requested_by),
            esc(&a.work_order),
            csrf_field(c)
        ),
        None => format!(
            "<form method=\"post\" action=\"{action}/publish\"><label>Work order <input name=\"work_order\" required size=\"10\"></label> {}<button type=\"submit\">Publish</button></form>",
            csrf_field(c)
        ),
    }
}

#[derive(Debug, serde::Deserialize)]
pub struct PublishForm {
    #[serde(default)]
    pub work_order: String,
    #[serde(default)]
    pub csrf: String,
}

/// Back to the unit page from `/ui/units/{serial}/compensation/{version}/<action>`.
fn back_to_unit(serial: &str) -> Response {
    Redirect::to(&format!("../../../{serial}")).into_response()
}

/// The dashboard's publish form (CSRF-checked); the policy decides publish or approval.
pub async fn publish_form(
    State(s): State<Shared>,
    c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
    Form(f): Form<PublishForm>,
) -> Result<Response, ApiError> {
    crate::service::access::sessions::check_csrf(&s, &c, &f.csrf)?;
    let u = crate::service::api::common::unit_or_404(&s, &serial).await?;
    let work_order = crate::service::http::extract::work_order(&f.work_order, "publishing")?;
    crate::service::compensation::policy::request_publish(&s, &u, version, &c, work_order).await?;
    Ok(back_to_unit(&serial))
}

/// The dashboard's approve form (CSRF-checked; a second person).
pub async fn approve_form(
    State(s): State<Shared>,
    c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
    Form(f): Form<crate::service::access::sessions::CsrfForm>,
) -> Result<Response, ApiError> {
    crate::service::access::sessions::check_csrf(&s, &c, &f.csrf)?;
    let u = crate::service::api::common::unit_or_404(&s, &serial).await?;
    crate::service::compensation::policy::approve(&s, &u, version, &c).await?;
    Ok(back_to_unit(&serial))
}

/// The flight page: the estimate table, rest windows, condition number, the ground track.
pub async fn flight_page(
    State(s): State<Shared>,
    c: Caller,
    ApiPath(id): ApiPath<String>,
) -> Result<Html<String>, ApiError> {
    let f = s
        .store
        .get_flight(&id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no flight `{id}`")))?;
    let estimate = crate::service::api::flights::readable_estimate(&s, &id).await?;
    let mut body = format!(
        "<p>Unit <a href=\"../units/{}\">{}</a>, aircraft {}, started {}, {:.0} s, {} samples ({}, {}). Status <strong>{}</strong>{}.</p>",
        esc(&f.unit_serial),
        esc(&f.unit_serial),
        esc(f.aircraft_registration.as_deref().unwrap_or("—")),
        esc(&f.started_at),
        f.duration_s,
        f.sample_count,
        esc(&f.sample_kind),
        esc(&f.earth_model),
        esc(&f.status),
        f.reason
            .as_ref()
            .map(|r| format!(": {}", esc(r)))
            .unwrap_or_default()
    );
    if let Some(e) = &estimate {
        let sg = e.sigma.as_ref();
        body.push_str("<h2>Estimate</h2><table><thead><tr><th scope=\"col\">Sensor error</th><th scope=\"col\">Estimate</th><th scope=\"col\">1σ</th></tr></thead><tbody>");
        for (name, v, s1, unit) in [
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
        ] {
            let _ = write!(
                body,
                "<tr><th scope=\"row\">{name}</th><td>{v:.5} {unit}</td><td>{}</td></tr>",
                s1.map(|x| format!("{x:.5} {unit}"))
                    .unwrap_or_else(|| "—".into())
            );
        }
        let _ = write!(
            body,
            "</tbody></table><p>Condition number {:.2}; {} iteration(s), {}; rest windows {:.0}–{:.0} s and {:.0}–{:.0} s; verdict {}{}.</p>",
            e.condition_number,
            e.iterations,
            esc(&e.variant),
            e.rest_windows_s.initial[0],
            e.rest_windows_s.initial[1],
            e.rest_windows_s.last[0],
            e.rest_windows_s.last[1],
            esc(&e.quality.verdict),
            if e.quality.reasons.is_empty() {
                String::new()
            } else {
                format!(" ({})", esc(&e.quality.reasons.join("; ")))
            }
        );
        // Computed once by the worker: a page never navigates or reads a log.
        let track = match s.store.ground_track(&f.id).await {
            Ok(t) => t.map(|t| t.iter().map(|p| (p[1], p[0])).collect::<Vec<_>>()),
            Err(err) => {
                tracing::error!(flight = %f.id, error = %err, "stored ground track unreadable");
                None
            }
        };
        if let Some(points) = track {
            let svg = chart(
                "Ground track (SINS, compensated by this estimate)",
                "longitude [°]",
                "latitude [°]",
                &[Series {
                    name: "track".into(),
                    points,
                    color: PALETTE[0],
                    ..Default::default()
                }],
                &[],
            );
            let _ = write!(
                body,
                "<figure>{svg}<figcaption>The SINS solution of the estimator's last pass over this flight (compensated by the set it converged at), decimated by the worker when it estimated the flight.</figcaption></figure>"
            );
        }
    }
    Ok(page(
        &format!("Flight {}", f.started_at),
        "../../",
        Some(&c),
        &body,
    ))
}

//! The maintenance dashboard's unit and flight pages: server-rendered HTML with inline SVG and
//! inline CSS, no external assets (it must work on an offline maintenance laptop), relative
//! links only. Unit pages at `/ui/units/{serial}`, flight pages at `/ui/flights/{id}` (the
//! fleet page is `worklist`'s). Each page reads stored rows only (a page never replays a
//! history, navigates or reads a log).

use super::calibration;
use super::layout::{csrf_field, page, spoken};
use crate::fleet::due::DueState;
use crate::fleet::unit_symbol;
use crate::plot::{HLine, PALETTE, Series, chart, equal_scale_chart};
use crate::service::access::roles::{Caller, Role};
use crate::service::fleet::views::{SensorTrend, trend_of, unit_ledger, unit_view};
use crate::service::http::extract::ApiPath;
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::service::wire::CompensationJson;
use crate::store::{AuditAction, AuditEvent, CompensationSet, Flight, HistoryScope, SetStatus};
use crate::wire::EstimateJson;
use axum::extract::State;
use maud::{Markup, html};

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

/// One moment of a unit's timeline: a flight (at its start) or an audited change (proposal,
/// approval request, approval, publish, revoke, reset).
enum Moment<'a> {
    Flight(&'a Flight),
    Change(&'a AuditEvent),
}

impl Moment<'_> {
    fn at(&self) -> crate::store::Timestamp {
        match self {
            Moment::Flight(f) => f.started_at,
            Moment::Change(e) => e.at,
        }
    }
}

/// The newest flights and changes as one timeline, newest first. When a list was cut at the
/// page's rows, the timeline stops at its oldest entry shown, so that nothing older from the
/// other list stands where the cut one's entries are missing.
fn timeline<'a>(flights: &'a [Flight], changes: &'a [AuditEvent]) -> Vec<Moment<'a>> {
    let cut = |n: usize| n as i64 == UNIT_PAGE_ROWS;
    let floor = [
        cut(flights.len()).then(|| flights.last().map(|f| f.started_at)),
        cut(changes.len()).then(|| changes.last().map(|e| e.at)),
    ]
    .into_iter()
    .flatten()
    .flatten()
    .max();
    let mut all: Vec<Moment> = flights
        .iter()
        .map(Moment::Flight)
        .chain(changes.iter().map(Moment::Change))
        .filter(|m| floor.is_none_or(|f| m.at() >= f))
        .collect();
    all.sort_by_key(|m| std::cmp::Reverse(m.at()));
    all
}

/// One row of the timeline, linking to the flight or to the version's certificate.
fn moment_row(m: &Moment, serial: &str) -> Markup {
    html! {
        tr {
            td { (m.at()) }
            @match m {
                Moment::Flight(f) => {
                    td { a href={ "../flights/" (f.id) } { "flight" } }
                    td { (f.status) }
                    td { "—" }
                    td { "—" }
                    td { (f.reason.as_deref().unwrap_or("")) }
                }
                Moment::Change(e) => {
                    td { (e.action) }
                    td { (e.actor) }
                    td {
                        @match e.version {
                            Some(v) if e.action == AuditAction::Publish => {
                                a href={ (serial) "/compensation/" (v) "/certificate" } { (v) }
                            }
                            Some(v) => { (v) }
                            None => "—",
                        }
                    }
                    td { (e.work_order.as_deref().unwrap_or("—")) }
                    td { (e.reason.as_deref().unwrap_or("")) }
                }
            }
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
    let view = unit_view(s.store.as_ref(), &u).await?;
    let t = trend_of(&u, &view, &ledger, Some(PLOT_POINTS));
    let published = s.store.latest_published(u.id).await?;
    let due = crate::fleet::due::due(
        &s.config.policy.due(),
        &crate::service::fleet::summary::due_facts(published.as_ref(), &view),
        crate::store::Timestamp::now().unix_ms(),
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
    let installations = s.store.installation_history(u.id).await?;
    let installed = installations.iter().find(|i| i.removed_at.is_none());
    let cut = |n: usize| n as i64 == UNIT_PAGE_ROWS;
    let api = format!("../../v1/units/{}", u.serial);
    let body = html! {
        p.installed {
            @match &installed {
                Some(i) => { "On aircraft " strong { (i.aircraft_registration) } ", position " strong { (i.position) } " since " (i.installed_at) "." }
                None => "Not installed on an aircraft.",
            }
            " Calibration: "
            @match due.state {
                DueState::Overdue => span.badge { "overdue" },
                DueState::DueSoon => span.badge.warn { "due soon" },
                DueState::Current => span.ok { "current" },
                DueState::NoSet => span.badge.info { "no set published" },
            }
            @if let Some(at) = due.due_at_ms.filter(|_| due.state != DueState::NoSet) {
                " — due " (crate::store::Timestamp::from_unix_ms(at).time().date())
            }
            " (" (due.reason) ")."
        }
        p {
            (u.sensor_class.name) " unit, part number " (u.part_number) ", limits "
            (u.limit_gyro_deg_h) " °/h and " (u.limit_accel_ug) " µg. Time base: " (t.time_base)
            "; mean normalised innovation "
            @if let Some(v) = t.mean_nis { (format!("{v:.2}")) " (5 when the noise model holds)" } @else { "—" }
            "."
        }
        @if installations.len() > 1 {
            details {
                summary { "Installation history (" (installations.len()) ")" }
                div.scroll { table {
                    (header_row(&["Aircraft", "Position", "Installed", "Removed"]))
                    tbody { @for i in &installations { tr {
                        td { (i.aircraft_registration) } td { (i.position) } td { (i.installed_at) }
                        td { @if let Some(r) = i.removed_at { (r) } @else { "—" } }
                    } } }
                } }
            }
        }
        @for (i, st) in t.sensors.iter().enumerate() { (sensor_figure(st, &u.serial, &as_left_steps(&adjustments, i))) }
        (calibration::adjustments_table(&adjustments))
        h2 { "Compensation history" }
        div.scroll {
            table {
                (header_row(&["Version", "Status", "Gyro X/Y/Z [°/h]", "Accel X/Y/Z [µg]", "Source",
                    "Proposed by, at", "Published by, at", "Work order", "Gates, note", "Action"]))
                tbody { @for set in &sets { (compensation_row(&c, set)) } }
            }
        }
        (older_rows(cut(sets.len()), &format!("{api}/compensation/history")))
        p class="note" { "Proposals superseded before they were published (by a newer publish, or the fleet filter's next proposal) are left out here; "
            a href={ (api) "/compensation/history" } { "the full history" } " lists them." }
        h2 { "Timeline" }
        p {
            "Flights, proposals, publish requests, approvals, publishes, revocations and resets, newest first. "
            a href={ (api) "/audit?format=csv&limit=1000" } { "Export the audit trail (CSV)" } ", "
            a href={ (api) "/flights?format=csv&limit=1000" } { "the flights (CSV)" } "."
        }
        div.scroll {
            table {
                (header_row(&["When", "What", "Who / status", "Version", "Work order", "Why"]))
                tbody { @for m in &timeline(&flights, &events) { (moment_row(m, &u.serial)) } }
            }
        }
        (older_rows(cut(events.len()), &format!("{api}/audit")))
        (older_rows(cut(flights.len()), &format!("{api}/flights")))
    };
    Ok(page(
        &format!("Unit {}", u.serial),
        "../../",
        Some(&c),
        body,
    ))
}

/// The ground track (longitude, latitude in degrees) on equal-scale axes, its two rest
/// windows marked: the parks at the start and at the end.
fn ground_track(points: Vec<(f64, f64)>) -> Markup {
    let mid_lat = points.iter().map(|p| p.1).sum::<f64>() / points.len() as f64;
    let park = |name: &str, p: Option<&(f64, f64)>, color| Series {
        name: name.into(),
        points: p.copied().into_iter().collect(),
        color,
        errors: Some(vec![0.0]),
        ..Default::default()
    };
    let series = [
        park(
            "rest window at the start (park)",
            points.first(),
            PALETTE[2],
        ),
        park("rest window at the end (park)", points.last(), PALETTE[1]),
        Series {
            name: "track".into(),
            points: points.clone(),
            color: PALETTE[0],
            ..Default::default()
        },
    ];
    equal_scale_chart(
        "Ground track (SINS, compensated by this estimate)",
        "longitude [°]",
        "latitude [°]",
        &series,
        1.0 / mid_lat.to_radians().cos().max(0.01),
    )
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
        @if let Some(e) = &estimate {
            p.verdict {
                @if e.quality.accepted() {
                    span.ok { "accepted" }
                } @else {
                    span.badge.warn { "suspect" }
                }
                @if !e.quality.reasons.is_empty() { " " (e.quality.reasons.join("; ")) }
            }
        } @else if f.status == crate::store::FlightStatus::Rejected {
            p.verdict { span.badge { "rejected" } " " (f.reason.as_deref().unwrap_or("")) }
        }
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
        @if let Some(points) = track.filter(|p| !p.is_empty()) {
            figure {
                (ground_track(points))
                figcaption { "The SINS solution of the estimator's last pass over this flight (compensated by the set it converged at), decimated by the worker when it estimated the flight; equal scale on both axes. The unit was parked at the start and at the end: the two rest windows." }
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

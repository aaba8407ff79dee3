//! Fleet routes (fleet.md): reset events, each unit's trend (filter, smoother, drift,
//! forecast), the fleet's distributions and the one alert list. The numbers come from the pure
//! `fleet` module; this file only gathers a unit's history and shapes the answers.

use super::auth::Caller;
use super::extract::{ApiJson, ApiPath};
use super::problem::{ApiError, Problem};
use super::routes::unit_or_404;
use super::state::Shared;
pub use crate::fleet::SENSORS;
use crate::fleet::alerts::{self, SensorStatus, UnitFacts};
use crate::fleet::calendar::{self, FlightTime};
use crate::fleet::distribution::{self, outliers};
use crate::fleet::filter::{self, FilterModel, Forecast, Input, Matrix5};
use crate::nav::units::{DEG_PER_H, MICRO_G};
use crate::sim::sensors::SensorClass;
use crate::store::{NewCompensation, Unit};
use crate::wire::EstimateJson;
use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;
use utoipa::ToSchema;

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ResetRequest {
    /// `bench_calibration` or `sensor_replaced`.
    pub kind: String,
    /// When it happened (RFC 3339); default now.
    pub occurred_at: Option<String>,
    pub note: Option<String>,
    /// Work-order reference (required: a reset publishes a new compensation version).
    pub work_order: String,
    /// Bench values to publish (default zero).
    pub values: Option<super::wire::CompensationValuesJson>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ResetJson {
    pub unit_serial: String,
    pub kind: String,
    pub occurred_at: String,
    pub note: Option<String>,
    pub created_by: String,
    pub created_at: String,
    /// The compensation version the reset published.
    pub published: super::wire::CompensationJson,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ValueSigma {
    pub value: f64,
    pub sigma: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct TrendPoint {
    pub flight_id: String,
    pub started_at: String,
    pub operating_hours: f64,
    /// The flight's own estimate and σ.
    pub estimate: ValueSigma,
    pub filtered: ValueSigma,
    pub smoothed: ValueSigma,
    /// Beyond the χ² gate: kept, not fused.
    pub suspect: bool,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ForecastJson {
    /// `crossing`, `not forecast`, `over limit` or `not crossing`.
    pub status: String,
    pub crossing_operating_hours: Option<f64>,
    pub earliest_operating_hours: Option<f64>,
    pub latest_operating_hours: Option<f64>,
    /// Calendar date through the trailing 30-day utilisation.
    pub crossing_date: Option<String>,
    pub earliest_date: Option<String>,
    pub latest_date: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct SensorTrend {
    /// `gyro_x`, `gyro_y`, `gyro_z`, `accel_x`, `accel_z`.
    pub sensor: String,
    /// `deg_h` or `ug`; drift is per 1000 operating hours in the same unit.
    pub unit: String,
    pub limit: f64,
    pub current: Option<ValueSigma>,
    pub drift_per_1000h: Option<ValueSigma>,
    pub forecast: ForecastJson,
    pub history: Vec<TrendPoint>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct TrendJson {
    pub unit_serial: String,
    /// `unit_hour_meter_h` (from the logs) or `sum of logged durations`.
    pub time_base: String,
    /// Operating hours per day over the trailing 30 days.
    pub utilisation_h_per_day: Option<f64>,
    /// Running mean of the normalised innovations since the last reset (≈ 5 when the noise model holds).
    pub mean_nis: Option<f64>,
    pub flights_fused: usize,
    pub flights_suspect: usize,
    pub resets: usize,
    pub sensors: Vec<SensorTrend>,
}

fn class_of(u: &Unit) -> SensorClass {
    SensorClass::named(&u.sensor_class).unwrap_or(crate::sim::sensors::NAVIGATION)
}

/// The filter model of a unit: its class's repeatability, its own limits.
pub fn model_of(u: &Unit) -> FilterModel {
    let c = class_of(u);
    FilterModel::for_class(
        c.repeatability_gyro_deg_h * DEG_PER_H,
        c.repeatability_accel_ug * MICRO_G,
        u.limit_gyro_deg_h * DEG_PER_H,
        u.limit_accel_ug * MICRO_G,
    )
}

fn limit_si(u: &Unit, i: usize) -> f64 {
    if i < 3 {
        u.limit_gyro_deg_h * DEG_PER_H
    } else {
        u.limit_accel_ug * MICRO_G
    }
}

fn parse_time(s: &str) -> Option<OffsetDateTime> {
    OffsetDateTime::parse(s, &Rfc3339).ok()
}

/// A unit's history run through the filter.
pub struct UnitFusion {
    pub flights: Vec<(crate::store::Flight, EstimateJson, f64)>,
    pub history: filter::History,
    pub time_base: String,
    pub utilisation_h_per_day: Option<f64>,
    pub resets: usize,
    /// Step index of each flight in `history.steps`.
    pub step_of_flight: Vec<usize>,
}

/// Gathers the unit's done flights and resets and runs the filter.
pub async fn fuse(s: &Shared, u: &Unit) -> Result<UnitFusion, ApiError> {
    fuse_with(s, u, None).await
}

/// [`fuse`], with a flight that is not stored as done yet taken in (the worker gates a new
/// estimate before it is visible, so that a gated flight never shows as accepted).
async fn fuse_with(
    s: &Shared,
    u: &Unit,
    pending: Option<(&crate::store::Flight, &EstimateJson)>,
) -> Result<UnitFusion, ApiError> {
    let mut rows = s.store.unit_estimates(u.id).await?;
    if let Some((f, e)) = pending {
        if !rows.iter().any(|(r, _)| r.id == f.id) {
            let json = serde_json::to_string(e).map_err(|e| ApiError::internal(e.to_string()))?;
            rows.push((f.clone(), json));
            rows.sort_by(|a, b| a.0.started_at.cmp(&b.0.started_at));
        }
    }
    let events = s.store.reset_events(u.id).await?;
    let meter = rows.iter().all(|(f, _)| f.unit_hour_meter_h.is_some()) && !rows.is_empty();
    let mut flights = Vec::new();
    let mut cumulative = 0.0;
    for (f, json) in rows {
        let e: EstimateJson = serde_json::from_str(&json)
            .map_err(|e| ApiError::internal(format!("stored estimate unreadable: {e}")))?;
        let hours = if meter {
            f.unit_hour_meter_h.unwrap_or(0.0)
        } else {
            cumulative
        };
        cumulative += f.duration_s / 3600.0;
        flights.push((f, e, hours));
    }
    let mut inputs = Vec::new();
    let mut kinds = Vec::new(); // true: flight index, false: reset
    for (k, (_, e, hours)) in flights.iter().enumerate() {
        let Some(c) = e.covariance_si else { continue };
        let z = e.epsilon_si();
        inputs.push(Input::Flight {
            hours: *hours,
            z,
            cov: Matrix5::from_fn(|i, j| c[i][j]),
        });
        kinds.push(Some(k));
    }
    for ev in &events {
        // A reset sits after the last flight that started before it.
        let at = parse_time(&ev.occurred_at);
        let before = flights
            .iter()
            .rev()
            .find(|(f, _, _)| parse_time(&f.started_at) < at);
        let hours = before.map_or(0.0, |(f, _, h)| h + f.duration_s / 3600.0);
        inputs.push(Input::Reset {
            hours: hours + 1e-6,
        });
        kinds.push(None);
    }
    // Sort inputs and their kinds together (the filter sorts by hours, stably).
    let mut order: Vec<usize> = (0..inputs.len()).collect();
    order.sort_by(|a, b| inputs[*a].hours().total_cmp(&inputs[*b].hours()));
    let sorted: Vec<Input> = order.iter().map(|i| inputs[*i]).collect();
    let history = filter::run(&model_of(u), &sorted);
    let mut step_of_flight = vec![usize::MAX; flights.len()];
    for (step, i) in order.iter().enumerate() {
        if let Some(k) = kinds[*i] {
            step_of_flight[k] = step;
        }
    }
    let times: Vec<FlightTime> = flights
        .iter()
        .filter_map(|(f, _, hours)| {
            Some(FlightTime {
                started_at: parse_time(&f.started_at)?,
                hours: *hours,
                duration_h: f.duration_s / 3600.0,
            })
        })
        .collect();
    let utilisation_h_per_day = calendar::utilisation_h_per_day(&times);
    Ok(UnitFusion {
        flights,
        history,
        time_base: if meter {
            "unit_hour_meter_h"
        } else {
            "sum of logged durations"
        }
        .into(),
        utilisation_h_per_day,
        resets: events.len(),
        step_of_flight,
    })
}

fn date_after(last: Option<&str>, now_h: f64, at_h: f64, util: Option<f64>) -> Option<String> {
    calendar::date_at(parse_time(last?)?, now_h, at_h, util).map(|d| d.to_string())
}

/// Each sensor's current value (boundary units) and forecast from the unit's latest state.
fn sensor_statuses(u: &Unit, f: &UnitFusion) -> Vec<SensorStatus> {
    let latest = f.history.latest().filter(|_| !f.flights.is_empty());
    let now_h = f.flights.last().map_or(0.0, |x| x.2);
    SENSORS
        .iter()
        .enumerate()
        .map(|(i, (name, unit, scale))| {
            let limit = limit_si(u, i);
            SensorStatus {
                name,
                unit,
                limit: limit / scale,
                current: latest.map(|(x, p)| (x[i] / scale, p[(i, i)].sqrt() / scale)),
                forecast: latest.map_or(Forecast::NotForecast, |(x, p)| {
                    filter::forecast(x, p, i, limit, now_h)
                }),
            }
        })
        .collect()
}

/// The trend of one unit.
pub fn trend_of(u: &Unit, f: &UnitFusion) -> TrendJson {
    let smoothed = f.history.smoothed();
    let latest = f.history.latest();
    let now_h = f.flights.last().map_or(0.0, |x| x.2);
    let last_start = f.flights.last().map(|x| x.0.started_at.as_str());
    let statuses = sensor_statuses(u, f);
    let mut sensors = Vec::new();
    for (i, (status, scale)) in statuses.iter().zip(SENSORS.map(|s| s.2)).enumerate() {
        let history = f
            .flights
            .iter()
            .enumerate()
            .filter(|(k, _)| f.step_of_flight[*k] != usize::MAX)
            .map(|(k, (fl, e, hours))| {
                let st = &f.history.steps[f.step_of_flight[k]];
                let sm = &smoothed[f.step_of_flight[k]];
                let est = e.epsilon_si()[i];
                let est_sigma = e.covariance_si.map_or(0.0, |c| c[i][i].max(0.0).sqrt());
                TrendPoint {
                    flight_id: fl.id.clone(),
                    started_at: fl.started_at.clone(),
                    operating_hours: *hours,
                    estimate: ValueSigma {
                        value: est / scale,
                        sigma: est_sigma / scale,
                    },
                    filtered: ValueSigma {
                        value: st.filtered.0[i] / scale,
                        sigma: st.filtered.1[(i, i)].sqrt() / scale,
                    },
                    smoothed: ValueSigma {
                        value: sm.0[i] / scale,
                        sigma: sm.1[(i, i)].max(0.0).sqrt() / scale,
                    },
                    suspect: st.suspect,
                }
            })
            .collect();
        let current = status
            .current
            .map(|(value, sigma)| ValueSigma { value, sigma });
        let drift = latest
            .filter(|_| !f.flights.is_empty())
            .map(|(x, p)| ValueSigma {
                value: x[5 + i] * 1000.0 / scale,
                sigma: p[(5 + i, 5 + i)].sqrt() * 1000.0 / scale,
            });
        let fc = status.forecast;
        let util = f.utilisation_h_per_day;
        let forecast = match fc {
            Forecast::Crossing {
                hours,
                earliest_hours,
                latest_hours,
            } => ForecastJson {
                status: "crossing".into(),
                crossing_operating_hours: Some(hours),
                earliest_operating_hours: Some(earliest_hours),
                latest_operating_hours: latest_hours.is_finite().then_some(latest_hours),
                crossing_date: date_after(last_start, now_h, hours, util),
                earliest_date: date_after(last_start, now_h, earliest_hours, util),
                latest_date: date_after(last_start, now_h, latest_hours, util),
            },
            other => ForecastJson {
                status: match other {
                    Forecast::OverLimit => "over limit",
                    Forecast::NotCrossing => "not crossing",
                    _ => "not forecast",
                }
                .into(),
                crossing_operating_hours: None,
                earliest_operating_hours: None,
                latest_operating_hours: None,
                crossing_date: None,
                earliest_date: None,
                latest_date: None,
            },
        };
        sensors.push(SensorTrend {
            sensor: status.name.to_string(),
            unit: status.unit.to_string(),
            limit: status.limit,
            current,
            drift_per_1000h: drift,
            forecast,
            history,
        });
    }
    let state = &f.history.state;
    TrendJson {
        unit_serial: u.serial.clone(),
        time_base: f.time_base.clone(),
        utilisation_h_per_day: f.utilisation_h_per_day,
        mean_nis: f.history.mean_nis(),
        flights_fused: state.fused as usize,
        flights_suspect: state.suspects as usize,
        resets: f.resets,
        sensors,
    }
}

fn trend_csv(t: &TrendJson) -> String {
    let mut out = String::from(
        "unit_serial,sensor,unit,flight_id,started_at,operating_hours,estimate,estimate_sigma,filtered,filtered_sigma,smoothed,smoothed_sigma,suspect\n",
    );
    for s in &t.sensors {
        for p in &s.history {
            out.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{}\n",
                csv_field(&t.unit_serial),
                s.sensor,
                s.unit,
                p.flight_id,
                p.started_at,
                p.operating_hours,
                p.estimate.value,
                p.estimate.sigma,
                p.filtered.value,
                p.filtered.sigma,
                p.smoothed.value,
                p.smoothed.sigma,
                p.suspect
            ));
        }
    }
    out
}

/// Per sensor: history, filtered and smoothed values, drift per 1000 h, forecast (JSON, or CSV by `Accept: text/csv`).
#[utoipa::path(get, path = "/v1/units/{serial}/trend", tag = "fleet", params(("serial" = String, Path)),
    responses((status = 200, description = "JSON, or CSV by `Accept: text/csv`", content((TrendJson = "application/json"), (String = "text/csv"))), (status = 404, body = Problem)))]
pub async fn trend(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let t = trend_of(&u, &fuse(&s, &u).await?);
    Ok(json_or_csv(&headers, t, trend_csv))
}

/// JSON, or CSV when the request's `Accept` asks for `text/csv`.
fn json_or_csv<T: Serialize>(
    headers: &HeaderMap,
    v: T,
    csv: impl FnOnce(&T) -> String,
) -> Response {
    let wants_csv = headers
        .get(header::ACCEPT)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.contains("text/csv"));
    if wants_csv {
        return (
            StatusCode::OK,
            [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
            csv(&v),
        )
            .into_response();
    }
    Json(v).into_response()
}

/// One CSV field (RFC 4180): quoted when it holds a comma, quote or line break.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

fn alerts_csv(alerts: &[AlertJson]) -> String {
    let mut out = String::from("unit_serial,sensor,kind,reason,since\n");
    for a in alerts {
        out.push_str(&format!(
            "{},{},{},{},{}\n",
            csv_field(&a.unit_serial),
            csv_field(a.sensor.as_deref().unwrap_or("")),
            csv_field(&a.kind),
            csv_field(&a.reason),
            csv_field(&a.since)
        ));
    }
    out
}

fn fleet_trends_csv(groups: &[GroupTrend]) -> String {
    let mut out = String::from(
        "part_number,sensor_class,sensor,unit,units,bias_abs_median,bias_abs_p90,bias_abs_max,drift_per_1000h_abs_median,drift_per_1000h_abs_p90,drift_per_1000h_abs_max,outliers\n",
    );
    for g in groups {
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            csv_field(&g.part_number),
            csv_field(&g.sensor_class),
            g.sensor,
            g.unit,
            g.units,
            g.bias_abs.median,
            g.bias_abs.p90,
            g.bias_abs.max,
            g.drift_per_1000h.median,
            g.drift_per_1000h.p90,
            g.drift_per_1000h.max,
            csv_field(&g.outliers.join(";"))
        ));
    }
    out
}

/// A reset event (bench calibration, sensor replaced): re-initialises the unit's filter and
/// publishes a new, higher compensation version (the bench values, default zero).
#[utoipa::path(post, path = "/v1/units/{serial}/events", tag = "fleet", params(("serial" = String, Path)), request_body = ResetRequest,
    responses((status = 201, body = ResetJson), (status = 400, body = Problem), (status = 404, body = Problem), (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn reset_event(
    State(s): State<Shared>,
    c: Caller,
    ApiPath(serial): ApiPath<String>,
    ApiJson(r): ApiJson<ResetRequest>,
) -> Result<(StatusCode, Json<ResetJson>), ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    if !["bench_calibration", "sensor_replaced"].contains(&r.kind.as_str()) {
        return Err(ApiError::unprocessable(
            "invalid-field",
            format!(
                "kind must be bench_calibration or sensor_replaced, found `{}`",
                crate::log::header::excerpt(&r.kind)
            ),
        ));
    }
    if r.work_order.trim().is_empty() {
        return Err(ApiError::unprocessable(
            "work-order-required",
            "a reset publishes a compensation version: give a work-order reference",
        ));
    }
    let occurred_at = match &r.occurred_at {
        Some(t) => parse_time(t).map(|_| t.clone()).ok_or_else(|| {
            ApiError::unprocessable("invalid-field", "occurred_at must be RFC 3339")
        })?,
        None => crate::store::now_rfc3339(),
    };
    let (g, a) = match &r.values {
        Some(v) => (
            [
                v.gyro_drift_deg_h.x,
                v.gyro_drift_deg_h.y,
                v.gyro_drift_deg_h.z,
            ],
            [v.accel_bias_ug.x, v.accel_bias_ug.y, v.accel_bias_ug.z],
        ),
        None => ([0.0; 3], [0.0; 3]),
    };
    super::routes::check_bounds(&u, &g, &a)?;
    let ev = s
        .store
        .add_reset_event(
            u.id,
            &r.kind,
            &occurred_at,
            r.note.as_deref(),
            &c.name,
            r.work_order.trim(),
        )
        .await?;
    let proposed = s
        .store
        .propose_compensation(&NewCompensation {
            unit_id: u.id,
            gyro_deg_h: g,
            accel_ug: a,
            source: "reset".into(),
            method: r.kind.clone(),
            source_flight_id: None,
            proposed_by: c.name.clone(),
            note: Some(format!("reset: {}", r.kind)),
        })
        .await?;
    let published = super::policy::publish(
        &s,
        &u,
        proposed.version,
        &crate::store::Publication {
            by: &c.name,
            work_order: r.work_order.trim(),
            approved_by: None,
        },
    )
    .await?;
    Ok((
        StatusCode::CREATED,
        Json(ResetJson {
            unit_serial: ev.unit_serial,
            kind: ev.kind,
            occurred_at: ev.occurred_at,
            note: ev.note,
            created_by: ev.created_by,
            created_at: ev.created_at,
            published: (&published).into(),
        }),
    ))
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct AlertJson {
    pub unit_serial: String,
    pub sensor: Option<String>,
    /// `over_limit`, `forecast_within_horizon`, `suspect_estimate`, `step_change`, `stale_set`, `silent_unit`.
    pub kind: String,
    pub reason: String,
    /// Since when (RFC 3339).
    pub since: String,
}

/// The alerts of one unit (fleet.md "one list", the rules in `fleet::alerts`) from its fused
/// history, the published version and `now`.
pub async fn alerts_of(
    s: &Shared,
    u: &Unit,
    f: &UnitFusion,
    now: OffsetDateTime,
) -> Result<Vec<AlertJson>, ApiError> {
    let Some(last) = f.flights.last() else {
        return Ok(Vec::new());
    };
    let Some(last_flight_at) = parse_time(&last.0.started_at) else {
        return Ok(Vec::new());
    };
    let steps = &f.history.steps;
    // A reset after the last flight closes that flight's suspect and step-change alerts.
    let reset_since = steps.last().is_some_and(|st| st.reset);
    let last_step = f
        .step_of_flight
        .last()
        .copied()
        .filter(|k| *k != usize::MAX && !reset_since)
        .map(|k| {
            (
                steps[k].suspect,
                steps[k].step_change,
                steps[k].nis.unwrap_or(0.0),
            )
        });
    let facts = UnitFacts {
        last_flight_at,
        now_h: last.2,
        utilisation_h_per_day: f.utilisation_h_per_day,
        last_step,
        flown_version: last.0.compensation_version,
        published_version: s.store.latest_published(u.id).await?.map(|p| p.version),
    };
    Ok(alerts::alerts(&sensor_statuses(u, f), &facts, now)
        .into_iter()
        .map(|a| AlertJson {
            unit_serial: u.serial.clone(),
            sensor: a.sensor.map(str::to_string),
            kind: a.kind.as_str().to_string(),
            reason: a.reason,
            since: last.0.started_at.clone(),
        })
        .collect())
}

/// The one alert list of the fleet.
#[utoipa::path(get, path = "/v1/fleet/alerts", tag = "fleet",
    responses((status = 200, description = "JSON, or CSV by `Accept: text/csv`", content((Vec<AlertJson> = "application/json"), (String = "text/csv")))))]
pub async fn fleet_alerts(
    State(s): State<Shared>,
    _c: Caller,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let now = OffsetDateTime::now_utc();
    let mut out = Vec::new();
    for u in s.store.list_units().await? {
        let f = fuse(&s, &u).await?;
        out.extend(alerts_of(&s, &u, &f, now).await?);
    }
    Ok(json_or_csv(&headers, out, |v| alerts_csv(v)))
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct Distribution {
    pub median: f64,
    pub p90: f64,
    pub max: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct GroupTrend {
    pub part_number: String,
    pub sensor_class: String,
    pub sensor: String,
    pub unit: String,
    pub units: usize,
    /// Of |b| now.
    pub bias_abs: Distribution,
    /// Of ḃ per 1000 h.
    pub drift_per_1000h: Distribution,
    /// Units whose drift's robust z-score within the part number exceeds 3.
    pub outliers: Vec<String>,
}

impl From<distribution::Distribution> for Distribution {
    fn from(d: distribution::Distribution) -> Self {
        Self {
            median: d.median,
            p90: d.p90,
            max: d.max,
        }
    }
}

fn dist(v: Vec<f64>) -> Distribution {
    distribution::distribution(v).into()
}

/// Distributions by part number and class, with outliers (robust z of the drift > 3).
#[utoipa::path(get, path = "/v1/fleet/trends", tag = "fleet",
    responses((status = 200, description = "JSON, or CSV by `Accept: text/csv`", content((Vec<GroupTrend> = "application/json"), (String = "text/csv")))))]
pub async fn fleet_trends(
    State(s): State<Shared>,
    _c: Caller,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let mut per_unit = Vec::new();
    for u in s.store.list_units().await? {
        let t = trend_of(&u, &fuse(&s, &u).await?);
        per_unit.push((u, t));
    }
    let mut groups: std::collections::BTreeMap<(String, String), Vec<&(Unit, TrendJson)>> =
        Default::default();
    for ut in &per_unit {
        groups
            .entry((ut.0.part_number.clone(), ut.0.sensor_class.clone()))
            .or_default()
            .push(ut);
    }
    let mut out = Vec::new();
    for ((part, class), members) in groups {
        for (i, (name, unit, _)) in SENSORS.iter().enumerate() {
            let rows: Vec<(String, f64, f64)> = members
                .iter()
                .filter_map(|(u, t)| {
                    Some((
                        u.serial.clone(),
                        t.sensors[i].current.as_ref()?.value.abs(),
                        t.sensors[i].drift_per_1000h.as_ref()?.value,
                    ))
                })
                .collect();
            if rows.is_empty() {
                continue;
            }
            let drifts: Vec<f64> = rows.iter().map(|r| r.2).collect();
            let outliers = outliers(&drifts)
                .into_iter()
                .map(|k| rows[k].0.clone())
                .collect();
            out.push(GroupTrend {
                part_number: part.clone(),
                sensor_class: class.clone(),
                sensor: name.to_string(),
                unit: unit.to_string(),
                units: rows.len(),
                bias_abs: dist(rows.iter().map(|r| r.1).collect()),
                drift_per_1000h: dist(drifts.iter().map(|d| d.abs()).collect()),
                outliers,
            });
        }
    }
    Ok(json_or_csv(&headers, out, |v| fleet_trends_csv(v)))
}

/// The fleet filter's gate on a new estimate, before it is stored: a flight beyond the χ² gate
/// is kept but marked `suspect`, with the reason. Returns the unit and its fusion with the new
/// flight in it, for [`propose_from_fusion`] once the estimate is stored (one fusion a flight).
pub async fn gate_new_estimate(
    s: &Shared,
    flight: &crate::store::Flight,
    e: &mut EstimateJson,
) -> Result<(Unit, UnitFusion), ApiError> {
    let u = unit_or_404(s, &flight.unit_serial).await?;
    let mut f = fuse_with(s, &u, Some((flight, e))).await?;
    let Some(k) = f.flights.iter().position(|x| x.0.id == flight.id) else {
        return Ok((u, f));
    };
    let suspect = f
        .history
        .steps
        .get(f.step_of_flight[k])
        .filter(|st| st.suspect);
    if let Some(step) = suspect {
        e.quality.verdict = "suspect".into();
        e.quality.reasons.push(format!(
            "failed the fleet filter's χ² gate: normalised innovation {:.1} > {:.1} (not fused)",
            step.nis.unwrap_or(0.0),
            filter::GATE_CHI2_5
        ));
        f.flights[k].1 = e.clone();
    }
    Ok((u, f))
}

/// After every fused flight, a proposal: the filter's current biases (Δa_Y = 0), fleet.md policy.
pub async fn propose_from_fusion(
    s: &Shared,
    u: &Unit,
    f: &UnitFusion,
    flight_id: &str,
) -> Result<(), ApiError> {
    let Some(k) = f.flights.iter().position(|x| x.0.id == flight_id) else {
        return Ok(());
    };
    let step = f.step_of_flight[k];
    if step == usize::MAX || f.history.steps[step].suspect {
        // Not fused (no covariance), or gated: nothing is proposed.
        return Ok(());
    }
    let (x, p) = f.history.steps[step].filtered;
    let g = [x[0] / DEG_PER_H, x[1] / DEG_PER_H, x[2] / DEG_PER_H];
    let a = [x[3] / MICRO_G, 0.0, x[4] / MICRO_G];
    if super::routes::check_bounds(u, &g, &a).is_err() {
        return Ok(());
    }
    let sigma_fraction: [f64; 5] =
        std::array::from_fn(|i| p[(i, i)].max(0.0).sqrt() / limit_si(u, i));
    let estimate = &f.flights[k].1;
    let set = s
        .store
        .propose_compensation(&NewCompensation {
            unit_id: u.id,
            gyro_deg_h: g,
            accel_ug: a,
            source: "fused".into(),
            method: "fleet-filter".into(),
            source_flight_id: Some(flight_id.to_string()),
            proposed_by: "recal (fleet filter)".into(),
            note: Some(format!(
                "fused state after {} flights",
                f.history
                    .steps
                    .iter()
                    .filter(|s| s.nis.is_some() && !s.suspect)
                    .count()
            )),
        })
        .await?;
    super::policy::after_fused_proposal(
        s,
        u,
        &set,
        &estimate.quality.verdict,
        estimate.condition_number,
        sigma_fraction,
        flight_id,
    )
    .await
}

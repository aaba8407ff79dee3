//! Fleet routes (fleet.md): reset events, each unit's trend (filter, smoother, drift,
//! forecast), the fleet's distributions and the one alert list. The numbers come from the pure
//! `fleet` module and the stored fleet state (`fleet_state`); this file loads stored rows and
//! shapes the answers — no request replays a history.

use super::auth::Caller;
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::fleet_state;
use super::openapi::*;
use super::page::{self, Page, PageQuery, csv_field};
use super::problem::{ApiError, Problem};
use super::routes::unit_or_404;
use super::state::Shared;
use super::summary;
pub use crate::fleet::SENSORS;
use crate::fleet::alerts::{self, AlertKind, SensorStatus, UnitFacts};
use crate::fleet::calendar;
use crate::fleet::distribution::{self, outliers};
use crate::fleet::filter::{self, FilterModel, Forecast, UnitState};
use crate::fleet::ledger::{Entry, Outcome, Smoothed, Source};
use crate::fleet::stored;
use crate::nav::units::{DEG_PER_H, MICRO_G};
use crate::sim::sensors::SensorClass;
use crate::store::{
    AlertKey, AlertSort, FleetFilter, LedgerRow, NewCompensation, SummaryFigures, Unit,
    UnitFleetRow,
};
use crate::wire::EstimateJson;
use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;
use utoipa::{IntoParams, ToSchema};

/// A forecast's status (`ForecastJson::status`).
pub const FORECAST_STATUSES: [&str; 4] = ["crossing", "not forecast", "over limit", "not crossing"];

/// What a trend's operating hours are counted from (`TrendJson::time_base`).
pub const TIME_BASES: [&str; 2] = ["unit_hour_meter_h", "sum of logged durations"];

/// How the alert list may be sorted (`FleetQuery::sort`).
pub const ALERT_SORTS: [&str; 2] = ["unit", "since"];

/// What a reset event may be.
pub const RESET_KINDS: [&str; 2] = ["bench_calibration", "sensor_replaced"];

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ResetRequest {
    #[schema(value_type = ResetKind)]
    pub kind: String,
    /// When it happened (RFC 3339); default now.
    #[schema(format = DateTime)]
    pub occurred_at: Option<String>,
    pub note: Option<String>,
    /// Work-order reference (required: a reset publishes a new compensation version).
    #[schema(pattern = "\\S")]
    pub work_order: String,
    /// Bench values to publish (default zero).
    pub values: Option<super::wire::CompensationValuesJson>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ResetJson {
    pub unit_serial: String,
    #[schema(value_type = ResetKind)]
    pub kind: String,
    #[schema(format = DateTime)]
    pub occurred_at: String,
    pub note: Option<String>,
    pub created_by: String,
    #[schema(format = DateTime)]
    pub created_at: String,
    /// The compensation version the reset published (`201`), or the one waiting for a
    /// second person's approval (`202`, status `proposed`).
    pub published: super::wire::CompensationJson,
}

#[derive(Clone, Copy, Debug, Serialize, Deserialize, ToSchema)]
pub struct ValueSigma {
    pub value: f64,
    pub sigma: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct TrendPoint {
    #[schema(format = Uuid)]
    pub flight_id: String,
    #[schema(format = DateTime)]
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
    #[schema(value_type = ForecastStatus)]
    pub status: String,
    pub crossing_operating_hours: Option<f64>,
    pub earliest_operating_hours: Option<f64>,
    pub latest_operating_hours: Option<f64>,
    /// Calendar date through the trailing 30-day utilisation.
    #[schema(format = Date)]
    pub crossing_date: Option<String>,
    #[schema(format = Date)]
    pub earliest_date: Option<String>,
    #[schema(format = Date)]
    pub latest_date: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct SensorTrend {
    #[schema(value_type = SensorName)]
    pub sensor: String,
    /// Drift is per 1000 operating hours in the same unit.
    #[schema(value_type = SensorUnit)]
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
    #[schema(value_type = TimeBase)]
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

/// What the fleet pages know of a unit without reading its history: its stored fleet state.
pub struct UnitView {
    pub row: Option<UnitFleetRow>,
    /// The filter state after the unit's newest entry.
    pub state: Option<UnitState>,
}

impl UnitView {
    /// From the stored row; an unreadable state is reported and treated as none, so that no
    /// stored value can make a page answer 500.
    pub fn of(row: Option<UnitFleetRow>) -> Self {
        let state = row
            .as_ref()
            .and_then(|r| match stored::decode_state(&r.state) {
                Ok(s) => Some(s),
                Err(e) => {
                    tracing::error!(unit = r.unit_id, error = %e, "stored fleet state unreadable");
                    None
                }
            });
        Self { row, state }
    }

    /// The latest filtered state, once a flight was fused.
    fn latest(&self) -> Option<&UnitState> {
        self.state
            .as_ref()
            .filter(|s| s.fused > 0 || s.suspects > 0)
    }

    fn now_h(&self) -> f64 {
        self.row
            .as_ref()
            .and_then(|r| r.last_flight_hours)
            .unwrap_or(0.0)
    }
}

/// A unit's stored fleet state.
pub async fn unit_view(s: &Shared, u: &Unit) -> Result<UnitView, ApiError> {
    Ok(UnitView::of(s.store.fleet_state(u.id).await?))
}

/// A sensor's history thinned to `max_points` for a plot (every suspect flight and every
/// bucket's extremes kept).
fn thin(history: Vec<TrendPoint>, max_points: Option<usize>) -> Vec<TrendPoint> {
    let Some(max) = max_points else {
        return history;
    };
    let values: Vec<f64> = history.iter().map(|p| p.estimate.value).collect();
    let suspect: Vec<bool> = history.iter().map(|p| p.suspect).collect();
    let keep = crate::fleet::downsample::keep(&values, &suspect, max);
    let mut keep = keep.into_iter().peekable();
    history
        .into_iter()
        .enumerate()
        .filter(|(i, _)| keep.next_if_eq(i).is_some())
        .map(|(_, p)| p)
        .collect()
}

/// Points per sensor a JSON trend is thinned to unless `max_points` says otherwise.
pub const TREND_POINTS_JSON: usize = 500;

/// The trend's query: a time range (RFC 3339), an operating-hour range, and a plot's budget.
#[derive(Debug, Default, Deserialize, utoipa::IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TrendQuery {
    /// Flights that took off at or after this instant (RFC 3339).
    #[param(format = DateTime)]
    pub from: Option<String>,
    /// Flights that took off before this instant (RFC 3339).
    #[param(format = DateTime)]
    pub to: Option<String>,
    /// Flights at or after this many operating hours.
    pub from_hours: Option<f64>,
    /// Flights before this many operating hours.
    pub to_hours: Option<f64>,
    /// Thin each sensor's history to about this many points (10–100 000), keeping every
    /// suspect flight, the first, the last and each stretch's extremes. JSON is thinned to
    /// 500 by default (a plot's worth; ask for 100000 to get every flight); CSV, an export,
    /// has every flight unless this is given.
    #[param(minimum = 10, maximum = 100000)]
    pub max_points: Option<usize>,
}

/// A validated [`TrendQuery`] range.
#[derive(Clone, Copy, Debug, Default)]
pub struct TrendRange {
    pub from_ms: Option<i64>,
    pub to_ms: Option<i64>,
    pub from_hours: Option<f64>,
    pub to_hours: Option<f64>,
}

impl TrendRange {
    fn holds_hours(&self, h: f64) -> bool {
        self.from_hours.is_none_or(|f| h >= f) && self.to_hours.is_none_or(|t| h < t)
    }
}

impl TrendQuery {
    /// The range and the budget, or a 400 naming the parameter.
    pub fn validate(&self) -> Result<(TrendRange, Option<usize>), ApiError> {
        let instant = |name: &str, v: &Option<String>| -> Result<Option<i64>, ApiError> {
            v.as_deref()
                .map(|t| {
                    parse_time(t)
                        .map(|t| (t.unix_timestamp_nanos() / 1_000_000) as i64)
                        .ok_or_else(|| {
                            ApiError::bad_request(
                                "invalid-query",
                                format!(
                                    "{name} must be an RFC 3339 instant, found `{}`",
                                    crate::log::header::excerpt(t)
                                ),
                            )
                        })
                })
                .transpose()
        };
        let hours = |name: &str, v: Option<f64>| -> Result<Option<f64>, ApiError> {
            match v {
                Some(h) if !h.is_finite() => Err(ApiError::bad_request(
                    "invalid-query",
                    format!("{name} must be a finite number of hours"),
                )),
                other => Ok(other),
            }
        };
        if let Some(m) = self.max_points {
            if !(10..=100_000).contains(&m) {
                return Err(ApiError::bad_request(
                    "invalid-query",
                    format!("max_points must be 10–100000, found {m}"),
                ));
            }
        }
        Ok((
            TrendRange {
                from_ms: instant("from", &self.from)?,
                to_ms: instant("to", &self.to)?,
                from_hours: hours("from_hours", self.from_hours)?,
                to_hours: hours("to_hours", self.to_hours)?,
            },
            self.max_points,
        ))
    }
}

fn date_after(last: Option<&str>, now_h: f64, at_h: f64, util: Option<f64>) -> Option<String> {
    calendar::date_at(parse_time(last?)?, now_h, at_h, util).map(|d| d.to_string())
}

/// Each sensor's current value (boundary units) and forecast from the unit's latest state.
fn sensor_statuses(u: &Unit, v: &UnitView) -> Vec<SensorStatus> {
    let latest = v.latest();
    let now_h = v.now_h();
    SENSORS
        .iter()
        .enumerate()
        .map(|(i, (name, unit, scale))| {
            let limit = limit_si(u, i);
            SensorStatus {
                name,
                unit,
                limit: limit / scale,
                current: latest.map(|st| (st.x[i] / scale, st.p[(i, i)].sqrt() / scale)),
                forecast: latest.map_or(Forecast::NotForecast, |st| {
                    filter::forecast(&st.x, &st.p, i, limit, now_h)
                }),
            }
        })
        .collect()
}

/// Drift per 1000 h of sensor `i` (boundary units), from the latest state.
fn drift_of(v: &UnitView, i: usize) -> Option<ValueSigma> {
    let scale = SENSORS[i].2;
    v.latest().map(|st| ValueSigma {
        value: st.x[5 + i] * 1000.0 / scale,
        sigma: st.p[(5 + i, 5 + i)].sqrt() * 1000.0 / scale,
    })
}

fn forecast_json(
    fc: Forecast,
    last_start: Option<&str>,
    now_h: f64,
    util: Option<f64>,
) -> ForecastJson {
    match fc {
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
    }
}

/// The trend of one unit: its stored state and its ledger's flights (no replay).
pub fn trend_of(
    u: &Unit,
    v: &UnitView,
    ledger: &[LedgerEntry],
    max_points: Option<usize>,
) -> TrendJson {
    let now_h = v.now_h();
    let row = v.row.as_ref();
    let last_start = row.and_then(|r| r.last_flight_at.as_deref());
    let util = row.and_then(|r| r.utilisation_h_per_day);
    let statuses = sensor_statuses(u, v);
    let mut sensors = Vec::new();
    for (i, (status, scale)) in statuses.iter().zip(SENSORS.map(|s| s.2)).enumerate() {
        let history = ledger
            .iter()
            .filter_map(|e| {
                let Source::Flight { id, z, cov, .. } = &e.source else {
                    return None;
                };
                Some(TrendPoint {
                    flight_id: id.clone(),
                    started_at: e.started_at.clone().unwrap_or_default(),
                    operating_hours: e.hours,
                    estimate: ValueSigma {
                        value: z[i] / scale,
                        sigma: cov[(i, i)].max(0.0).sqrt() / scale,
                    },
                    filtered: ValueSigma {
                        value: e.filtered.value[i] / scale,
                        sigma: e.filtered.sigma[i] / scale,
                    },
                    smoothed: ValueSigma {
                        value: e.smoothed.value[i] / scale,
                        sigma: e.smoothed.sigma[i] / scale,
                    },
                    suspect: e.outcome.suspect,
                })
            })
            .collect();
        let history = thin(history, max_points);
        sensors.push(SensorTrend {
            sensor: status.name.to_string(),
            unit: status.unit.to_string(),
            limit: status.limit,
            current: status
                .current
                .map(|(value, sigma)| ValueSigma { value, sigma }),
            drift_per_1000h: drift_of(v, i),
            forecast: forecast_json(status.forecast, last_start, now_h, util),
            history,
        });
    }
    let suspects = ledger
        .iter()
        .filter(|e| e.is_flight() && e.outcome.suspect)
        .count();
    TrendJson {
        unit_serial: u.serial.clone(),
        time_base: if row.is_some_and(|r| r.last_flight_has_meter) {
            "unit_hour_meter_h"
        } else {
            "sum of logged durations"
        }
        .into(),
        utilisation_h_per_day: util,
        mean_nis: v.state.as_ref().and_then(UnitState::mean_nis),
        flights_fused: v.state.map_or(0, |s| s.fused as usize),
        flights_suspect: suspects,
        resets: row.map_or(0, |r| r.resets as usize),
        sensors,
    }
}

/// A ledger entry as the trend shows it: read from its row alone, no state replayed.
pub struct LedgerEntry {
    pub source: Source,
    /// Operating hours at the entry.
    pub hours: f64,
    pub outcome: Outcome,
    pub filtered: Smoothed,
    pub smoothed: Smoothed,
    /// The flight's take-off time (RFC 3339).
    pub started_at: Option<String>,
}

impl LedgerEntry {
    fn of_row(r: &LedgerRow) -> Result<Self, fleet_state::FleetStateError> {
        Ok(Self {
            source: fleet_state::source_of_row(r)?,
            hours: r.hours,
            outcome: Outcome {
                nis: r.nis,
                suspect: r.suspect,
                step_change: r.step_change,
            },
            filtered: fleet_state::filtered_of_row(r)?,
            smoothed: stored::decode_biases(&r.smoothed)?,
            started_at: r
                .started_at
                .clone()
                .or_else(|| fleet_state::rfc3339_of(r.at_ms)),
        })
    }

    pub fn is_flight(&self) -> bool {
        matches!(self.source, Source::Flight { .. })
    }
}

/// A unit's ledger as stored; an unreadable row is reported and left out.
pub async fn unit_ledger(
    s: &Shared,
    u: &Unit,
    range: &TrendRange,
) -> Result<Vec<LedgerEntry>, ApiError> {
    let rows = s.store.ledger(u.id, range.from_ms, range.to_ms).await?;
    Ok(rows
        .iter()
        .filter_map(|r| match LedgerEntry::of_row(r) {
            Ok(entry) => Some(entry),
            Err(e) => {
                tracing::error!(unit = %u.serial, entry = %r.source, error = %e, "ledger entry unreadable");
                None
            }
        })
        .filter(|e| range.holds_hours(e.hours))
        .collect())
}

/// The trend as CSV: one row per flight, the five sensors side by side, every value column
/// named with its unit (`gyro_x_deg_h`, `accel_x_sigma_ug`), and each sensor's limit, drift
/// and forecast repeated on every row so that one row is self-contained. A flight a thinned
/// sensor history left out has empty cells for that sensor.
/// A CSV real that reads back as one: `1.0`, never `1` (a column of whole values would load
/// as integers), `1e-5` for small ones.
fn csv_f64(v: f64) -> String {
    format!("{v:?}")
}

fn trend_csv(t: &TrendJson) -> String {
    let mut columns: Vec<String> = [
        "unit_serial",
        "flight_id",
        "started_at",
        "operating_hours",
        "suspect",
    ]
    .map(String::from)
    .to_vec();
    for s in &t.sensors {
        let (name, unit) = (&s.sensor, &s.unit);
        for what in [
            "",
            "_sigma",
            "_filtered",
            "_filtered_sigma",
            "_smoothed",
            "_smoothed_sigma",
            "_limit",
        ] {
            columns.push(format!("{name}{what}_{unit}"));
        }
        columns.push(format!("{name}_drift_{unit}_per_1000h"));
        columns.push(format!("{name}_drift_sigma_{unit}_per_1000h"));
        for what in [
            "forecast_status",
            "crossing_operating_hours",
            "earliest_operating_hours",
            "latest_operating_hours",
            "crossing_date",
            "earliest_date",
            "latest_date",
        ] {
            columns.push(format!("{name}_{what}"));
        }
    }
    // The flights in time order, each once, from whichever sensor histories hold them.
    let mut flights: Vec<&TrendPoint> = Vec::new();
    for p in t.sensors.iter().flat_map(|s| &s.history) {
        if !flights.iter().any(|f| f.flight_id == p.flight_id) {
            flights.push(p);
        }
    }
    flights.sort_by(|a, b| {
        a.operating_hours
            .total_cmp(&b.operating_hours)
            .then(a.started_at.cmp(&b.started_at))
    });
    let opt = |v: Option<f64>| v.map(csv_f64).unwrap_or_default();
    let mut out = columns.join(",");
    out.push('\n');
    for f in flights {
        let mut row = vec![
            csv_field(&t.unit_serial),
            f.flight_id.clone(),
            f.started_at.clone(),
            csv_f64(f.operating_hours),
            f.suspect.to_string(),
        ];
        for s in &t.sensors {
            match s.history.iter().find(|p| p.flight_id == f.flight_id) {
                Some(p) => row.extend(
                    [p.estimate, p.filtered, p.smoothed]
                        .iter()
                        .flat_map(|v| [csv_f64(v.value), csv_f64(v.sigma)]),
                ),
                None => row.extend(std::iter::repeat_n(String::new(), 6)),
            }
            let fc = &s.forecast;
            row.extend([
                csv_f64(s.limit),
                opt(s.drift_per_1000h.map(|d| d.value)),
                opt(s.drift_per_1000h.map(|d| d.sigma)),
                csv_field(&fc.status),
                opt(fc.crossing_operating_hours),
                opt(fc.earliest_operating_hours),
                opt(fc.latest_operating_hours),
                fc.crossing_date.clone().unwrap_or_default(),
                fc.earliest_date.clone().unwrap_or_default(),
                fc.latest_date.clone().unwrap_or_default(),
            ]);
        }
        out.push_str(&row.join(","));
        out.push('\n');
    }
    out
}

/// Per sensor: history, filtered and smoothed values, drift per 1000 h, forecast (JSON, or CSV by `Accept: text/csv`).
#[utoipa::path(get, path = "/v1/units/{serial}/trend", tag = "fleet", params(("serial" = String, Path), TrendQuery),
    responses((status = 200, description = "JSON, or CSV by `Accept: text/csv`", content((TrendJson = "application/json"), (String = "text/csv"))), (status = 400, body = Problem), (status = 404, body = Problem)))]
pub async fn trend(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    ApiQuery(q): ApiQuery<TrendQuery>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let (range, max_points) = q.validate()?;
    let max_points = max_points.or((!page::wants_csv(&headers)).then_some(TREND_POINTS_JSON));
    let u = unit_or_404(&s, &serial).await?;
    let ledger = unit_ledger(&s, &u, &range).await?;
    let t = trend_of(&u, &unit_view(&s, &u).await?, &ledger, max_points);
    Ok(json_or_csv(&headers, t, trend_csv))
}

/// JSON, or CSV when the request's `Accept` asks for `text/csv`.
fn json_or_csv<T: Serialize>(
    headers: &HeaderMap,
    v: T,
    csv: impl FnOnce(&T) -> String,
) -> Response {
    if page::wants_csv(headers) {
        return (
            StatusCode::OK,
            [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
            csv(&v),
        )
            .into_response();
    }
    Json(v).into_response()
}

fn fleet_trends_csv(groups: &[GroupTrend]) -> String {
    let mut out = String::from(
        "part_number,sensor_class,sensor,value_unit,unit_count,bias_abs_median,bias_abs_p90,bias_abs_max,drift_per_1000h_abs_median,drift_per_1000h_abs_p90,drift_per_1000h_abs_max,outlier_serials\n",
    );
    for g in groups {
        out.push_str(&format!(
            "{},{},{},{},{},{},{},{},{},{},{},{}\n",
            csv_field(&g.part_number),
            csv_field(&g.sensor_class),
            g.sensor,
            g.unit,
            g.units,
            csv_f64(g.bias_abs.median),
            csv_f64(g.bias_abs.p90),
            csv_f64(g.bias_abs.max),
            csv_f64(g.drift_per_1000h.median),
            csv_f64(g.drift_per_1000h.p90),
            csv_f64(g.drift_per_1000h.max),
            csv_field(&g.outliers.join(";"))
        ));
    }
    out
}

/// A reset event (bench calibration, sensor replaced): re-initialises the unit's filter and
/// publishes a new, higher compensation version (the bench values, default zero).
#[utoipa::path(post, path = "/v1/units/{serial}/events", tag = "fleet", params(("serial" = String, Path)), request_body = ResetRequest,
    responses((status = 201, description = "Recorded; its set published", body = ResetJson),
        (status = 202, description = "Recorded; its set's change from the last approved set is above the bound: it waits for a second person (`published` is that waiting set)", body = ResetJson),
        (status = 400, body = Problem), (status = 404, body = Problem), (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn reset_event(
    State(s): State<Shared>,
    c: Caller,
    ApiPath(serial): ApiPath<String>,
    ApiJson(r): ApiJson<ResetRequest>,
) -> Result<super::routes::Created<ResetJson>, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    if !RESET_KINDS.contains(&r.kind.as_str()) {
        return Err(ApiError::unprocessable(
            "invalid-field",
            format!(
                "kind must be bench_calibration or sensor_replaced, found `{}`",
                crate::log::header::excerpt(&r.kind)
            ),
        ));
    }
    super::extract::work_order(
        &r.work_order,
        "a reset publishes a compensation version: it",
    )?;
    let latest = time::OffsetDateTime::now_utc() + super::extract::CLOCK_SKEW;
    let occurred_at = match &r.occurred_at {
        Some(t) => crate::store::rfc3339(super::extract::time_field("occurred_at", t, latest)?),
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
    if let Err(e) = fleet_state::record_reset(s.store.as_ref(), &u, &ev).await {
        // The event is stored: the start-up check takes it in if this write did not.
        tracing::error!(unit = %u.serial, error = %e, "the reset could not be taken into the fleet state");
    }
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
    // The reset's set goes through the same four-eyes rule as any publish.
    let (status, published) =
        match super::policy::request_publish(&s, &u, proposed.version, &c, r.work_order.trim())
            .await?
        {
            super::policy::Outcome::Published(set) => (StatusCode::CREATED, set),
            super::policy::Outcome::AwaitingApproval(set) => (StatusCode::ACCEPTED, set),
        };
    // The event's Location is the set it published (or that waits for approval).
    let mut answer = super::routes::created(
        &super::routes::compensation_path(&published),
        ResetJson {
            unit_serial: ev.unit_serial,
            kind: ev.kind,
            occurred_at: ev.occurred_at,
            note: ev.note,
            created_by: ev.created_by,
            created_at: ev.created_at,
            published: (&published).into(),
        },
    );
    answer.0 = status;
    Ok(answer)
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct AlertJson {
    pub unit_serial: String,
    #[schema(value_type = Option<SensorName>)]
    pub sensor: Option<String>,
    /// `over_limit`, `forecast_within_horizon`, `suspect_estimate`, `step_change`, `stale_set`, `silent_unit`.
    #[schema(value_type = AlertKindName)]
    pub kind: String,
    pub reason: String,
    /// Since when (RFC 3339).
    #[schema(format = DateTime)]
    pub since: String,
}

/// The alerts of one unit (fleet.md "one list", the rules in `fleet::alerts`) from its stored
/// state, the published version and `now` (the time-based rules are evaluated here, at read).
pub fn alerts_of(
    u: &Unit,
    v: &UnitView,
    published_version: Option<i64>,
    now: OffsetDateTime,
) -> Vec<AlertJson> {
    let Some(row) = v.row.as_ref() else {
        return Vec::new();
    };
    let Some(since) = row.last_flight_at.as_deref() else {
        return Vec::new();
    };
    let Some(last_flight_at) = parse_time(since) else {
        return Vec::new();
    };
    // A reset after the last flight closes that flight's suspect and step-change alerts; a
    // flight the core marked suspect was never offered to the gate.
    let last_step = (!row.last_entry_is_reset && !row.last_core_suspect).then(|| {
        (
            row.last_suspect,
            row.last_step_change,
            row.last_nis.unwrap_or(0.0),
        )
    });
    let facts = UnitFacts {
        last_flight_at,
        now_h: v.now_h(),
        utilisation_h_per_day: row.utilisation_h_per_day,
        last_step,
        flown_version: row.last_flight_version,
        published_version,
    };
    alerts::alerts(&sensor_statuses(u, v), &facts, now)
        .into_iter()
        .map(|a| AlertJson {
            unit_serial: u.serial.clone(),
            sensor: a.sensor.map(str::to_string),
            kind: a.kind.as_str().to_string(),
            reason: a.reason,
            since: since.to_string(),
        })
        .collect()
}

/// What the fleet lists (alerts, the fleet page) are narrowed to and how they are ordered.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct FleetQuery {
    /// Only units installed on this aircraft (registration).
    #[param(min_length = 1, max_length = 200)]
    pub aircraft: Option<String>,
    #[param(min_length = 1, max_length = 200)]
    pub part_number: Option<String>,
    /// The unit's sensor class.
    #[param(value_type = Option<SensorClassName>)]
    pub sensor_class: Option<String>,
    /// Alert kinds, comma-separated (`over_limit,step_change`); default any.
    #[param(value_type = Option<Vec<AlertKindName>>, style = Form, explode = false)]
    pub kind: Option<String>,
    /// Alerts: `unit` (default) or `since`; the fleet page: `serial` (default), `worst`,
    /// `forecast` or `last_flight`.
    #[param(value_type = Option<AlertSortName>)]
    pub sort: Option<String>,
}

impl FleetQuery {
    /// The store's filter at `now`; an unknown kind or sensor class, or an over-long value, is
    /// refused.
    pub fn filter(&self, now: OffsetDateTime) -> Result<FleetFilter, ApiError> {
        for (name, v) in [
            ("aircraft", &self.aircraft),
            ("part_number", &self.part_number),
            ("sensor_class", &self.sensor_class),
        ] {
            // As long as the longest stored value (a part number's 200 characters).
            let max = super::extract::MAX_NAME_CHARS;
            if v.as_ref()
                .is_some_and(|v| v.is_empty() || v.chars().count() > max)
            {
                return Err(ApiError::bad_request(
                    "invalid-query",
                    format!("{name} must be 1–{max} characters"),
                ));
            }
        }
        if let Some(class) = &self.sensor_class
            && SensorClass::named(class).is_none()
        {
            return Err(ApiError::bad_request(
                "invalid-query",
                format!(
                    "sensor_class must be one of {}, found `{}`",
                    SensorClass::NAMES.join(", "),
                    crate::log::header::excerpt(class)
                ),
            ));
        }
        let mut kinds = Vec::new();
        for k in self.kind.iter().flat_map(|k| k.split(',')) {
            let k = k.trim();
            let kind = AlertKind::parse(k).ok_or_else(|| {
                ApiError::bad_request(
                    "invalid-query",
                    format!(
                        "kind must be one of {}, found `{}`",
                        AlertKind::ALL.map(|k| k.as_str()).join(", "),
                        crate::log::header::excerpt(k)
                    ),
                )
            })?;
            if !kinds.contains(&kind) {
                kinds.push(kind);
            }
        }
        Ok(summary::filter_at(
            self.aircraft.clone(),
            self.part_number.clone(),
            self.sensor_class.clone(),
            kinds,
            now,
        ))
    }

    /// The `sort` value as one of `allowed` (the first is the default).
    pub fn sort<T: serde::de::DeserializeOwned>(&self, allowed: &[&str]) -> Result<T, ApiError> {
        let name = self.sort.as_deref().unwrap_or(allowed[0]);
        if !allowed.contains(&name) {
            return Err(ApiError::bad_request(
                "invalid-query",
                format!(
                    "sort must be one of {}, found `{}`",
                    allowed.join(", "),
                    crate::log::header::excerpt(name)
                ),
            ));
        }
        serde_json::from_value(serde_json::Value::String(name.into()))
            .map_err(|e| ApiError::internal(format!("sort `{name}`: {e}")))
    }
}

/// The fleet's one alert list, from the stored summaries (paginated, filterable, sortable; CSV
/// by `Accept: text/csv`). `since` is when the alert began: the flight that raised it (or, for
/// a stale set, the newer version's publication; for a silent unit, its last flight + 14 days).
#[utoipa::path(get, path = "/v1/fleet/alerts", tag = "fleet", params(FleetQuery, PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<AlertJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem)))]
pub async fn fleet_alerts(
    State(s): State<Shared>,
    _c: Caller,
    headers: HeaderMap,
    uri: Uri,
    ApiQuery(f): ApiQuery<FleetQuery>,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Response, ApiError> {
    let now = OffsetDateTime::now_utc();
    let filter = f.filter(now)?;
    let sort: AlertSort = f.sort(&ALERT_SORTS)?;
    let req = q.request::<AlertKey>(match sort {
        AlertSort::Unit => "alerts-by-unit",
        AlertSort::Since => "alerts-by-since",
    })?;
    let rows = s
        .store
        .alerts_page(&filter, sort, req.after.clone(), req.fetch())
        .await?;
    let page = req.page(
        rows,
        |a| {
            (
                a.since_ms,
                a.serial.clone(),
                a.kind.clone(),
                a.sensor.clone(),
            )
        },
        |a| summary::alert_json(a, now),
    );
    Ok(page::respond(&headers, &uri, page))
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
    #[schema(value_type = SensorClassName)]
    pub sensor_class: String,
    #[schema(value_type = SensorName)]
    pub sensor: String,
    #[schema(value_type = SensorUnit)]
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

/// Distributions by part number and class, with outliers (robust z of the drift > 3), from
/// one aggregate read of the stored summaries — recomputed only when a summary changed since.
#[utoipa::path(get, path = "/v1/fleet/trends", tag = "fleet",
    responses((status = 200, description = "JSON, or CSV by `Accept: text/csv`", content((Vec<GroupTrend> = "application/json"), (String = "text/csv")))))]
pub async fn fleet_trends(
    State(s): State<Shared>,
    _c: Caller,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    // The generation is read before the figures: a summary written in between makes the
    // cached entry look older than it is (one extra recompute), never newer.
    let generation = s.store.summary_generation().await?;
    let cached = s.fleet_trends.lock().ok().and_then(|c| {
        c.as_ref()
            .filter(|c| c.0 == generation)
            .map(|c| c.1.clone())
    });
    let groups = match cached {
        Some(g) => g,
        None => {
            let g = std::sync::Arc::new(group_trends(&s.store.summary_figures().await?));
            if let Ok(mut c) = s.fleet_trends.lock() {
                *c = Some((generation, g.clone()));
            }
            g
        }
    };
    Ok(json_or_csv(&headers, groups.as_ref().clone(), |v| {
        fleet_trends_csv(v)
    }))
}

/// The distributions of every (part number, class) group and sensor.
fn group_trends(figures: &[SummaryFigures]) -> Vec<GroupTrend> {
    let mut groups: std::collections::BTreeMap<(&str, &str), Vec<&SummaryFigures>> =
        Default::default();
    for f in figures {
        groups
            .entry((&f.part_number, &f.sensor_class))
            .or_default()
            .push(f);
    }
    let mut out = Vec::new();
    for ((part, class), members) in groups {
        for (i, (name, unit, _)) in SENSORS.iter().enumerate() {
            let rows: Vec<(&str, f64, f64)> = members
                .iter()
                .filter_map(|f| Some((f.serial.as_str(), f.abs_bias[i]?, f.drift[i]?)))
                .collect();
            if rows.is_empty() {
                continue;
            }
            let drifts: Vec<f64> = rows.iter().map(|r| r.2).collect();
            let outliers = outliers(&drifts)
                .into_iter()
                .map(|k| rows[k].0.to_string())
                .collect();
            out.push(GroupTrend {
                part_number: part.to_string(),
                sensor_class: class.to_string(),
                sensor: name.to_string(),
                unit: unit.to_string(),
                units: rows.len(),
                bias_abs: dist(rows.iter().map(|r| r.1).collect()),
                drift_per_1000h: dist(drifts.iter().map(|d| d.abs()).collect()),
                outliers,
            });
        }
    }
    out
}

/// The fleet filter's gate on a new estimate, before it is stored: the flight's place on its
/// unit's ledger, computed from the stored state (a flight beyond the χ² gate is kept but
/// marked `suspect`, with the reason; one the core marked suspect is never fused). Returns
/// the write to store with the estimate and the entry as placed.
pub async fn gate_new_estimate(
    s: &Shared,
    u: &Unit,
    flight: &crate::store::Flight,
    e: &mut EstimateJson,
) -> Result<Option<(crate::store::FleetWrite, Entry)>, ApiError> {
    let core_suspect = e.quality.verdict == "suspect";
    let entry = fleet_state::flight_entry(flight, e, core_suspect).map_err(fleet_error)?;
    let Some(entry) = entry else {
        return Ok(None);
    };
    let (write, placed) = fleet_state::plan(
        s.store.as_ref(),
        u,
        entry,
        (1, 0),
        flight.compensation_version,
    )
    .await
    .map_err(fleet_error)?;
    if placed.outcome.suspect && !core_suspect {
        e.quality.verdict = "suspect".into();
        e.quality.reasons.push(format!(
            "{}: normalised innovation {:.1} > {:.1} (not fused)",
            fleet_state::GATE_REASON,
            placed.outcome.nis.unwrap_or(0.0),
            filter::GATE_CHI2_5
        ));
    }
    Ok(Some((write, placed)))
}

fn fleet_error(e: fleet_state::FleetStateError) -> ApiError {
    ApiError::internal(format!("fleet state: {e}"))
}

/// After every fused flight, a proposal: the filter's current biases (Δa_Y = 0), fleet.md policy.
pub async fn propose_from_fusion(
    s: &Shared,
    u: &Unit,
    placed: &Entry,
    estimate: &EstimateJson,
    flight_id: &str,
) -> Result<(), ApiError> {
    if placed.outcome.suspect {
        // Gated, or marked suspect by the core: nothing is proposed.
        return Ok(());
    }
    let (x, p) = (placed.state.x, placed.state.p);
    let g = [x[0] / DEG_PER_H, x[1] / DEG_PER_H, x[2] / DEG_PER_H];
    let a = [x[3] / MICRO_G, 0.0, x[4] / MICRO_G];
    if super::routes::check_bounds(u, &g, &a).is_err() {
        return Ok(());
    }
    let sigma_fraction: [f64; 5] =
        std::array::from_fn(|i| p[(i, i)].max(0.0).sqrt() / limit_si(u, i));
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
            note: Some(format!("fused state after {} flights", placed.state.fused)),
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

//! Fleet routes (fleet.md): reset events, each unit's trend (filter, smoother, drift,
//! forecast), the fleet's distributions and the one alert list. The numbers come from the pure
//! `fleet` module and the stored fleet state ([`crate::service::fleet`]); this file loads
//! stored rows and shapes the answers — no request replays a history.

pub use crate::fleet::SENSORS;
use crate::fleet::alerts::AlertKind;
use crate::nav::sensor_class::SensorClass;
use crate::service::access::roles::Caller;
use crate::service::api::common::unit_or_404;
use crate::service::closed_sets::*;
use crate::service::fleet::state as fleet_state;
use crate::service::fleet::summary;
use crate::service::fleet::views::*;
use crate::service::http::extract::{ApiJson, ApiPath, ApiQuery};
use crate::service::http::page::{self, Listing, Page, PageQuery};
use crate::service::http::problem::{ApiError, Problem};
use crate::service::state::Shared;
use crate::store::{AlertKey, AlertSort, FleetFilter, NewCompensation};
use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use time::OffsetDateTime;
use utoipa::IntoParams;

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

impl TrendQuery {
    /// The range and the budget, or a 400 naming the parameter.
    pub fn validate(&self) -> Result<(TrendRange, Option<usize>), ApiError> {
        let instant = |name: &str, v: &Option<String>| -> Result<Option<i64>, ApiError> {
            v.as_deref()
                .map(|t| {
                    crate::store::Timestamp::parse(t)
                        .map(crate::store::Timestamp::unix_ms)
                        .map_err(|_| {
                            ApiError::bad_request(
                                "invalid-query",
                                format!(
                                    "{name} must be an RFC 3339 instant, found `{}`",
                                    crate::log::error::excerpt(t)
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
        let range = TrendRange {
            from_ms: instant("from", &self.from)?,
            to_ms: instant("to", &self.to)?,
            from_hours: hours("from_hours", self.from_hours)?,
            to_hours: hours("to_hours", self.to_hours)?,
        };
        // An empty range asked for is a mistake in the asking, not an empty trend.
        if reversed(range.from_ms, range.to_ms) {
            return Err(ApiError::bad_request(
                "invalid-query",
                "from must not be after to",
            ));
        }
        if reversed(range.from_hours, range.to_hours) {
            return Err(ApiError::bad_request(
                "invalid-query",
                "from_hours must not be above to_hours",
            ));
        }
        Ok((range, self.max_points))
    }
}

/// Are both ends given and the first after the second?
fn reversed<T: PartialOrd>(from: Option<T>, to: Option<T>) -> bool {
    from.zip(to).is_some_and(|(a, b)| a > b)
}

/// A CSV real that reads back as one: `1.0`, never `1` (a column of whole values would load
/// as integers), `1e-5` for small ones.
fn csv_f64(v: f64) -> String {
    format!("{v:?}")
}

/// The trend as CSV: one row per flight, the five sensors side by side, every value column
/// named with its unit (`gyro_x_deg_h`, `accel_x_sigma_ug`), and each sensor's limit, drift
/// and forecast repeated on every row so that one row is self-contained. A flight a thinned
/// sensor history left out has empty cells for that sensor.
fn trend_csv(t: &TrendJson) -> Result<String, ApiError> {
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
    let rows = flights.into_iter().map(|f| {
        let mut row = vec![
            t.unit_serial.clone(),
            f.flight_id.clone(),
            f.started_at.to_string(),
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
                fc.status.clone(),
                opt(fc.crossing_operating_hours),
                opt(fc.earliest_operating_hours),
                opt(fc.latest_operating_hours),
                fc.crossing_date.clone().unwrap_or_default(),
                fc.earliest_date.clone().unwrap_or_default(),
                fc.latest_date.clone().unwrap_or_default(),
            ]);
        }
        row
    });
    page::csv_table(&columns, rows)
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
    let ledger = unit_ledger(s.store.as_ref(), &u, &range).await?;
    let t = trend_of(
        &u,
        &unit_view(s.store.as_ref(), &u).await?,
        &ledger,
        max_points,
    );
    json_or_csv(&headers, t, trend_csv)
}

/// JSON, or CSV when the request's `Accept` asks for `text/csv`.
fn json_or_csv<T: Serialize>(
    headers: &HeaderMap,
    v: T,
    csv: impl FnOnce(&T) -> Result<String, ApiError>,
) -> Result<Response, ApiError> {
    if page::wants_csv(headers) {
        return Ok((
            StatusCode::OK,
            [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
            csv(&v)?,
        )
            .into_response());
    }
    Ok(Json(v).into_response())
}

/// One row of the fleet-trends CSV: a group's sensor, its spread, its outliers.
#[derive(Serialize)]
struct GroupTrendCsv<'a> {
    part_number: &'a str,
    sensor_class: &'a str,
    sensor: &'a str,
    value_unit: &'a str,
    unit_count: usize,
    bias_abs_median: String,
    bias_abs_p90: String,
    bias_abs_max: String,
    drift_per_1000h_abs_median: String,
    drift_per_1000h_abs_p90: String,
    drift_per_1000h_abs_max: String,
    outlier_serials: String,
}

fn fleet_trends_csv(groups: &[GroupTrend]) -> Result<String, ApiError> {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    for g in groups {
        w.serialize(GroupTrendCsv {
            part_number: &g.part_number,
            sensor_class: &g.sensor_class,
            sensor: &g.sensor,
            value_unit: &g.unit,
            unit_count: g.units,
            bias_abs_median: csv_f64(g.bias_abs.median),
            bias_abs_p90: csv_f64(g.bias_abs.p90),
            bias_abs_max: csv_f64(g.bias_abs.max),
            drift_per_1000h_abs_median: csv_f64(g.drift_per_1000h.median),
            drift_per_1000h_abs_p90: csv_f64(g.drift_per_1000h.p90),
            drift_per_1000h_abs_max: csv_f64(g.drift_per_1000h.max),
            outlier_serials: g.outliers.join(";"),
        })
        .map_err(page::csv_failed)?;
    }
    page::csv_text(w)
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
) -> Result<crate::service::api::common::Created<ResetJson>, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let Some(kind) = crate::store::ResetKind::parse(&r.kind) else {
        return Err(ApiError::unprocessable(
            "invalid-field",
            format!(
                "kind must be bench_calibration or sensor_replaced, found `{}`",
                crate::log::error::excerpt(&r.kind)
            ),
        ));
    };
    let work_order = crate::service::http::extract::work_order(
        &r.work_order,
        "a reset publishes a compensation version: it",
    )?;
    let occurred_at =
        crate::service::http::extract::past_time_or_now("occurred_at", r.occurred_at.as_deref())?;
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
    crate::service::compensation::policy::check_bounds(&u, &g, &a)?;
    let ev = s
        .store
        .add_reset_event(
            u.id,
            kind,
            occurred_at,
            r.note.as_deref(),
            &c.name,
            &work_order,
        )
        .await?;
    if let Err(e) =
        fleet_state::record_reset(s.store.as_ref(), &u, &ev, s.config.policy.due()).await
    {
        // The event is stored: the start-up check takes it in if this write did not.
        tracing::error!(unit = %u.serial, error = %e, "the reset could not be taken into the fleet state");
    }
    let proposed = s
        .store
        .propose_compensation(&NewCompensation {
            unit_id: u.id,
            gyro_deg_h: g,
            accel_ug: a,
            source: crate::store::SetSource::Reset,
            method: kind.as_str().into(),
            source_flight_id: None,
            proposed_by: c.name.clone(),
            note: Some(format!("reset: {kind}")),
        })
        .await?;
    // The reset's set goes through the same four-eyes rule as any publish.
    let (status, published) = match crate::service::compensation::policy::request_publish(
        &s,
        &u,
        proposed.version,
        &c,
        &work_order,
    )
    .await?
    {
        crate::service::compensation::policy::Outcome::Published(set) => (StatusCode::CREATED, set),
        crate::service::compensation::policy::Outcome::AwaitingApproval(set) => {
            (StatusCode::ACCEPTED, set)
        }
    };
    // The event's Location is the set it published (or that waits for approval).
    let mut answer = crate::service::api::common::created(
        &crate::service::api::compensation::compensation_path(&published),
        ResetJson {
            unit_serial: ev.unit_serial.into(),
            kind: ev.kind.as_str().into(),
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

/// What the fleet lists (alerts, the fleet page) are narrowed to and how they are ordered.
#[derive(Debug, Default, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct FleetQuery {
    /// Only units whose serial or aircraft registration starts with this (case-insensitive).
    #[param(min_length = 1, max_length = 200)]
    pub q: Option<String>,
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
    /// Alerts: `unit` (default) or `since`; the fleet page: any of its columns (`serial`,
    /// the default, `aircraft`, `due`, `worst`, `gyro_x`, …), a leading `-` reversing it.
    #[param(value_type = Option<AlertSortName>)]
    pub sort: Option<String>,
}

impl FleetQuery {
    /// The query a plain GET form sends, its blank fields read as absent (a form submits
    /// every field; the API refuses a blank one).
    pub fn without_blanks(self) -> Self {
        let keep = |v: Option<String>| v.filter(|v| !v.trim().is_empty());
        Self {
            q: keep(self.q),
            aircraft: keep(self.aircraft),
            part_number: keep(self.part_number),
            sensor_class: keep(self.sensor_class),
            kind: keep(self.kind),
            sort: keep(self.sort),
        }
    }

    /// The store's filter at `now`; an unknown kind or sensor class, or an over-long value, is
    /// refused.
    pub fn filter(&self, now: OffsetDateTime) -> Result<FleetFilter, ApiError> {
        for (name, v) in [
            ("q", &self.q),
            ("aircraft", &self.aircraft),
            ("part_number", &self.part_number),
            ("sensor_class", &self.sensor_class),
        ] {
            // As long as the longest stored value (a part number's 200 characters).
            let max = crate::service::http::extract::MAX_NAME_CHARS;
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
                    crate::log::error::excerpt(class)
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
                        crate::log::error::excerpt(k)
                    ),
                )
            })?;
            if !kinds.contains(&kind) {
                kinds.push(kind);
            }
        }
        Ok(summary::filter_at(
            self.q
                .as_deref()
                .map(str::trim)
                .filter(|q| !q.is_empty())
                .map(String::from),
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
                    crate::log::error::excerpt(name)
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
    ApiQuery(f): ApiQuery<FleetQuery>,
    list: Listing,
) -> Result<Response, ApiError> {
    let now = OffsetDateTime::now_utc();
    let filter = f.filter(now)?;
    let sort: AlertSort = f.sort(&ALERT_SORTS)?;
    let req = list.request::<AlertKey>(match sort {
        AlertSort::Unit => "alerts-by-unit",
        AlertSort::Since => "alerts-by-since",
    })?;
    let rows = s
        .store
        .alerts_page(&filter, sort, req.after.clone(), req.fetch())
        .await?;
    Ok(list.respond(req.page(
        rows,
        |a| {
            (
                a.since.unix_ms(),
                a.serial.clone(),
                a.kind.as_str().to_string(),
                a.sensor.clone(),
            )
        },
        |a| summary::alert_json(a, now),
    )?))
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
    // A poisoned lock still holds a whole entry (each change is one assignment): recovered.
    let trends = || {
        s.fleet_trends
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    };
    let cached = trends()
        .as_ref()
        .filter(|c| c.0 == generation)
        .map(|c| c.1.clone());
    let groups = match cached {
        Some(g) => g,
        None => {
            let g = std::sync::Arc::new(group_trends(&s.store.summary_figures().await?));
            *trends() = Some((generation, g.clone()));
            g
        }
    };
    json_or_csv(&headers, groups.as_ref().clone(), |v| fleet_trends_csv(v))
}

/// The routes of trends, reset events, fleet alerts and distributions, with their OpenAPI operations.
pub fn router() -> utoipa_axum::router::OpenApiRouter<Shared> {
    utoipa_axum::router::OpenApiRouter::new()
        .routes(utoipa_axum::routes!(trend))
        .routes(utoipa_axum::routes!(reset_event))
        .routes(utoipa_axum::routes!(fleet_alerts))
        .routes(utoipa_axum::routes!(fleet_trends))
}

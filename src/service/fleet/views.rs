//! What the fleet routes and pages show of a unit and of the fleet (fleet.md): the JSON shapes
//! of trends, forecasts, ledgers, alerts and distributions, and the pure computations that make
//! them from the stored fleet state — no request replays a history.

pub use crate::fleet::SENSORS;
use crate::fleet::alerts::{self, SensorStatus, UnitFacts};
use crate::fleet::calendar;
use crate::fleet::distribution::{self, outliers};
use crate::fleet::filter::{self, FilterModel, Forecast, UnitState};
use crate::fleet::ledger::{Outcome, Smoothed, Source};
use crate::fleet::stored;
use crate::nav::sensor_class::SensorClass;
use crate::nav::units::{DEG_PER_H, MICRO_G};
use crate::service::closed_sets::*;
use crate::service::http::problem::ApiError;
use crate::store::{LedgerRow, Store, SummaryFigures, Timestamp, Unit, UnitFleetRow};
use serde::{Deserialize, Serialize};
use time::OffsetDateTime;
use utoipa::ToSchema;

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
    pub values: Option<crate::service::wire::CompensationValuesJson>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ResetJson {
    pub unit_serial: String,
    #[schema(value_type = ResetKind)]
    pub kind: String,
    #[schema(value_type = String, format = DateTime)]
    pub occurred_at: Timestamp,
    pub note: Option<String>,
    pub created_by: String,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Timestamp,
    /// The compensation version the reset published (`201`), or the one waiting for a
    /// second person's approval (`202`, status `proposed`).
    pub published: crate::service::wire::CompensationJson,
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
    #[schema(value_type = String, format = DateTime)]
    pub started_at: Timestamp,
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

pub fn class_of(u: &Unit) -> SensorClass {
    u.sensor_class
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

pub fn limit_si(u: &Unit, i: usize) -> f64 {
    if i < 3 {
        u.limit_gyro_deg_h * DEG_PER_H
    } else {
        u.limit_accel_ug * MICRO_G
    }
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
pub async fn unit_view(store: &dyn Store, u: &Unit) -> Result<UnitView, ApiError> {
    Ok(UnitView::of(store.fleet_state(u.id).await?))
}

/// A sensor's history thinned to `max_points` for a plot (every suspect flight and every
/// bucket's extremes kept).
pub fn thin(history: Vec<TrendPoint>, max_points: Option<usize>) -> Vec<TrendPoint> {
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

pub fn date_after(
    last: Option<Timestamp>,
    now_h: f64,
    at_h: f64,
    util: Option<f64>,
) -> Option<String> {
    calendar::date_at(last?.time(), now_h, at_h, util).map(|d| d.to_string())
}

/// Each sensor's current value (boundary units) and forecast from the unit's latest state.
pub fn sensor_statuses(u: &Unit, v: &UnitView) -> Vec<SensorStatus> {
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
pub fn drift_of(v: &UnitView, i: usize) -> Option<ValueSigma> {
    let scale = SENSORS[i].2;
    v.latest().map(|st| ValueSigma {
        value: st.x[5 + i] * 1000.0 / scale,
        sigma: st.p[(5 + i, 5 + i)].sqrt() * 1000.0 / scale,
    })
}

pub fn forecast_json(
    fc: Forecast,
    last_start: Option<Timestamp>,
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
    let last_start = row.and_then(|r| r.last_flight_at);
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
                    started_at: e.started_at,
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
        unit_serial: u.serial.to_string(),
        time_base: if row.is_some_and(|r| r.last_flight_has_meter) {
            "unit_hour_meter_h"
        } else {
            "sum of logged durations"
        }
        .into(),
        utilisation_h_per_day: util,
        mean_nis: v.state.as_ref().and_then(UnitState::mean_nis),
        flights_fused: v.state.map_or(0, |s| usize::try_from(s.fused).unwrap_or(0)),
        flights_suspect: suspects,
        resets: row.map_or(0, |r| usize::try_from(r.resets).unwrap_or(0)),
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
    pub started_at: Timestamp,
}

impl LedgerEntry {
    fn of_row(r: &LedgerRow) -> Result<Self, crate::service::fleet::rows::FleetStateError> {
        Ok(Self {
            source: crate::service::fleet::rows::source_of_row(r)?,
            hours: r.hours,
            outcome: Outcome {
                nis: r.nis,
                suspect: r.suspect,
                step_change: r.step_change,
            },
            filtered: crate::service::fleet::rows::filtered_of_row(r)?,
            smoothed: stored::decode_biases(&r.smoothed)?,
            started_at: Timestamp::from_unix_ms(r.at_ms),
        })
    }

    pub fn is_flight(&self) -> bool {
        matches!(self.source, Source::Flight { .. })
    }
}

/// A unit's ledger as stored; an unreadable row is reported and left out.
pub async fn unit_ledger(
    store: &dyn Store,
    u: &Unit,
    range: &TrendRange,
) -> Result<Vec<LedgerEntry>, ApiError> {
    let rows = store.ledger(u.id, range.from_ms, range.to_ms).await?;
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
    #[schema(value_type = String, format = DateTime)]
    pub since: Timestamp,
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
    let Some(since) = row.last_flight_at else {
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
        last_flight_at: since.time(),
        now_h: v.now_h(),
        utilisation_h_per_day: row.utilisation_h_per_day,
        last_step,
        flown_version: row.last_flight_version,
        published_version,
    };
    alerts::alerts(&sensor_statuses(u, v), &facts, now)
        .into_iter()
        .map(|a| AlertJson {
            unit_serial: u.serial.to_string(),
            sensor: a.sensor.map(str::to_string),
            kind: a.kind.as_str().to_string(),
            reason: a.reason,
            since,
        })
        .collect()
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

pub fn dist(v: Vec<f64>) -> Distribution {
    distribution::distribution(v).into()
}

/// The distributions of every (part number, class) group and sensor.
pub fn group_trends(figures: &[SummaryFigures]) -> Vec<GroupTrend> {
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

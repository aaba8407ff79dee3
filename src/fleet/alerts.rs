//! The alert rules of fleet.md's "one list", pure: from a unit's current state, its sensors'
//! trends and a few stored facts (last flight, versions, now) to the alerts that hold. The
//! service gathers the facts and shapes the answer; the rules live here once.

use super::calendar::date_at;
use super::filter::Forecast;
use time::{Date, OffsetDateTime};

/// Operating hours ahead within which a forecast crossing is an alert.
pub const FORECAST_HORIZON_H: f64 = 1000.0;
/// Days without a flight after which a unit is reported silent.
pub const SILENT_DAYS: f64 = 14.0;

/// [`SILENT_DAYS`] in milliseconds (the summary's time key).
pub const SILENT_MS: i64 = 14 * 86_400_000;

/// What an alert is about; `as_str` is its stable wire name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum AlertKind {
    OverLimit,
    ForecastWithinHorizon,
    SuspectEstimate,
    StepChange,
    StaleSet,
    SilentUnit,
    /// The calibration due date (policy, `fleet::due`) is within its last tenth.
    CalibrationDueSoon,
    /// The calibration due date has passed.
    CalibrationOverdue,
}

impl AlertKind {
    /// In the order of their `alert_mask` bits (new kinds are added at the end).
    pub const ALL: [AlertKind; 8] = [
        AlertKind::OverLimit,
        AlertKind::ForecastWithinHorizon,
        AlertKind::SuspectEstimate,
        AlertKind::StepChange,
        AlertKind::StaleSet,
        AlertKind::SilentUnit,
        AlertKind::CalibrationDueSoon,
        AlertKind::CalibrationOverdue,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            AlertKind::OverLimit => "over_limit",
            AlertKind::ForecastWithinHorizon => "forecast_within_horizon",
            AlertKind::SuspectEstimate => "suspect_estimate",
            AlertKind::StepChange => "step_change",
            AlertKind::StaleSet => "stale_set",
            AlertKind::SilentUnit => "silent_unit",
            AlertKind::CalibrationDueSoon => "calibration_due_soon",
            AlertKind::CalibrationOverdue => "calibration_overdue",
        }
    }

    pub fn parse(s: &str) -> Option<AlertKind> {
        AlertKind::ALL.into_iter().find(|k| k.as_str() == s)
    }

    /// How urgent the alert is: a limit crossed or a step seen needs action, a forecast,
    /// suspect estimate, stale set or overdue calibration needs a look, a silent unit or a
    /// calibration due soon is a notice.
    pub fn severity(self) -> Severity {
        match self {
            AlertKind::OverLimit | AlertKind::StepChange => Severity::Alarm,
            AlertKind::ForecastWithinHorizon
            | AlertKind::SuspectEstimate
            | AlertKind::StaleSet
            | AlertKind::CalibrationOverdue => Severity::Warning,
            AlertKind::SilentUnit | AlertKind::CalibrationDueSoon => Severity::Notice,
        }
    }
}

/// How urgent an alert is (its colour on the dashboard).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Severity {
    Alarm,
    Warning,
    Notice,
}

/// One alert; every rule's cause was seen at the last flight (its start is "since").
#[derive(Clone, Debug, PartialEq)]
pub struct Alert {
    pub sensor: Option<&'static str>,
    pub kind: AlertKind,
    pub reason: String,
}

/// One sensor's current value and forecast, in its boundary unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorStatus {
    pub name: &'static str,
    pub unit: &'static str,
    pub limit: f64,
    /// Current filtered bias and its σ.
    pub current: Option<(f64, f64)>,
    pub forecast: Forecast,
}

/// The facts about a unit the rules need besides its sensors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitFacts {
    pub last_flight_at: OffsetDateTime,
    /// Operating hours at the last flight (the forecast's "now").
    pub now_h: f64,
    pub utilisation_h_per_day: Option<f64>,
    /// The last flight's filter step, when it was fused or gated and no reset came after it:
    /// `(suspect, step_change, nis)`.
    pub last_step: Option<(bool, bool, f64)>,
    /// The compensation version the last flight flew, and the latest published one.
    pub flown_version: Option<i64>,
    pub published_version: Option<i64>,
}

/// The forecast crossing's date, when there is one.
pub fn crossing_date(f: &UnitFacts, forecast_h: f64) -> Option<Date> {
    date_at(
        f.last_flight_at,
        f.now_h,
        forecast_h,
        f.utilisation_h_per_day,
    )
}

/// The alerts that hold for a unit at `now`, in a fixed order (sensors first).
pub fn alerts(sensors: &[SensorStatus], f: &UnitFacts, now: OffsetDateTime) -> Vec<Alert> {
    let mut out = Vec::new();
    let alert = |sensor, kind, reason| Alert {
        sensor,
        kind,
        reason,
    };
    for s in sensors {
        if let Some((value, sigma)) = s.current {
            if value.abs() > s.limit {
                out.push(alert(
                    Some(s.name),
                    AlertKind::OverLimit,
                    format!(
                        "{} = {value:.4} ± {sigma:.4} (1σ) {} beyond the limit {}",
                        s.name, s.unit, s.limit
                    ),
                ));
            }
        }
        if let Forecast::Crossing { hours, .. } = s.forecast {
            if hours - f.now_h <= FORECAST_HORIZON_H {
                out.push(alert(
                    Some(s.name),
                    AlertKind::ForecastWithinHorizon,
                    format!(
                        "{} forecast to reach its limit at {hours:.0} operating hours ({} h from now{})",
                        s.name,
                        (hours - f.now_h).round(),
                        crossing_date(f, hours)
                            .map(|d| format!(", about {d}"))
                            .unwrap_or_default()
                    ),
                ));
            }
        }
    }
    if let Some((suspect, step_change, nis)) = f.last_step {
        if suspect {
            out.push(alert(
                None,
                AlertKind::SuspectEstimate,
                format!(
                    "the last flight's estimate failed the χ² gate (NIS {nis:.1} > {:.1})",
                    super::filter::GATE_CHI2_5
                ),
            ));
        }
        if step_change {
            out.push(alert(
                None,
                AlertKind::StepChange,
                "two suspect estimates in a row: sensor replaced, shock or bench recalibration? Post a reset event".into(),
            ));
        }
    }
    if let (Some(flown), Some(published)) = (f.flown_version, f.published_version) {
        if flown < published {
            out.push(alert(
                None,
                AlertKind::StaleSet,
                format!(
                    "the last flight flew compensation version {flown}, version {published} is published"
                ),
            ));
        }
    }
    let days = (now - f.last_flight_at).as_seconds_f64() / 86_400.0;
    if days > SILENT_DAYS {
        out.push(alert(
            None,
            AlertKind::SilentUnit,
            format!("no flight for {days:.0} days (more than {SILENT_DAYS:.0})"),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use time::Duration;
    use time::macros::datetime;

    fn facts() -> UnitFacts {
        UnitFacts {
            last_flight_at: datetime!(2026-06-01 08:00 UTC),
            now_h: 5000.0,
            utilisation_h_per_day: Some(10.0),
            last_step: Some((false, false, 4.0)),
            flown_version: Some(3),
            published_version: Some(3),
        }
    }

    fn sensor(current: f64, forecast: Forecast) -> SensorStatus {
        SensorStatus {
            name: "gyro_x",
            unit: "deg_h",
            limit: 0.05,
            current: Some((current, 0.001)),
            forecast,
        }
    }

    fn kinds(a: &[Alert]) -> Vec<AlertKind> {
        a.iter().map(|a| a.kind).collect()
    }

    #[test]
    fn the_silent_window_is_one_length_in_days_and_in_milliseconds() {
        assert_eq!(SILENT_MS as f64, SILENT_DAYS * 86_400_000.0);
    }

    #[test]
    fn a_healthy_unit_has_no_alert() {
        let now = facts().last_flight_at + Duration::days(1);
        assert!(alerts(&[sensor(0.01, Forecast::NotForecast)], &facts(), now).is_empty());
    }

    #[test]
    fn each_rule_fires_on_its_cause() {
        let f = UnitFacts {
            last_step: Some((true, true, 31.0)),
            flown_version: Some(2),
            ..facts()
        };
        let crossing = Forecast::Crossing {
            hours: 5400.0,
            earliest_hours: 5300.0,
            latest_hours: 5600.0,
        };
        let now = f.last_flight_at + Duration::days(15);
        let a = alerts(
            &[sensor(0.06, Forecast::OverLimit), sensor(0.01, crossing)],
            &f,
            now,
        );
        assert_eq!(
            kinds(&a),
            [
                AlertKind::OverLimit,
                AlertKind::ForecastWithinHorizon,
                AlertKind::SuspectEstimate,
                AlertKind::StepChange,
                AlertKind::StaleSet,
                AlertKind::SilentUnit
            ]
        );
        // 400 h at 10 h/day: 40 days after the last flight.
        assert!(a[1].reason.contains("about 2026-07-11"), "{}", a[1].reason);
    }

    #[test]
    fn a_crossing_beyond_the_horizon_is_not_an_alert() {
        let far = Forecast::Crossing {
            hours: 6500.0,
            earliest_hours: 6000.0,
            latest_hours: 7000.0,
        };
        let now = facts().last_flight_at;
        assert!(alerts(&[sensor(0.01, far)], &facts(), now).is_empty());
    }

    #[test]
    fn kinds_round_trip_their_wire_names() {
        for k in AlertKind::ALL {
            assert_eq!(AlertKind::parse(k.as_str()), Some(k));
        }
        assert_eq!(AlertKind::parse("nope"), None);
    }
}

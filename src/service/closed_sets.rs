//! The closed sets of strings the API speaks, as OpenAPI `enum` schemas whose values come
//! from the code's own lists and the migrations' CHECKs that produce them.

use crate::wire::closed_set;

/// A forecast's status (`ForecastJson::status`).
pub const FORECAST_STATUSES: [&str; 4] = ["crossing", "not forecast", "over limit", "not crossing"];

/// What a trend's operating hours are counted from (`TrendJson::time_base`).
pub const TIME_BASES: [&str; 2] = ["unit_hour_meter_h", "sum of logged durations"];

/// How the alert list may be sorted (`FleetQuery::sort`).
pub const ALERT_SORTS: [&str; 2] = ["unit", "since"];

closed_set! {
    /// Where a flight is in its processing (migration 0001's CHECK).
    FlightStatus = crate::store::FlightStatus::ALL.map(crate::store::FlightStatus::as_str);
}
closed_set! {
    /// A compensation set's state; only `published` sets reach the units.
    CompensationStatus = crate::store::SetStatus::ALL.map(crate::store::SetStatus::as_str);
}
closed_set! {
    /// What a compensation set came from: a flight's estimate, explicit values, a revoke
    /// (the set before the revoked one), a reset event, or the fleet filter's fused state.
    CompensationSource = crate::store::SetSource::ALL.map(crate::store::SetSource::as_str);
}
closed_set! {
    /// An API key's role (migration 0002's CHECK); `unit` keys are bound to one serial.
    Role = crate::service::access::roles::Role::ALL.map(crate::service::access::roles::Role::as_str);
}
closed_set! {
    /// A unit's sensor class (method.md §12; migration 0001's CHECK).
    SensorClassName = crate::nav::sensor_class::SensorClass::NAMES;
}
closed_set! {
    /// A fleet alert's kind.
    AlertKindName = crate::fleet::alerts::AlertKind::ALL.map(crate::fleet::alerts::AlertKind::as_str);
}
closed_set! {
    /// A reset event's kind.
    ResetKind = crate::store::ResetKind::ALL.map(crate::store::ResetKind::as_str);
}
closed_set! {
    /// What an audit entry records.
    AuditAction = crate::store::AuditAction::ALL.map(crate::store::AuditAction::as_str);
}
closed_set! {
    /// How the alert list is sorted: by unit serial (default) or by when each alert began.
    AlertSortName = ALERT_SORTS;
}
closed_set! {
    /// A limit-crossing forecast's status.
    ForecastStatus = FORECAST_STATUSES;
}
closed_set! {
    /// What a trend's operating hours are counted from: the logs' hour meters, or the sum of
    /// the logged flight durations when a log lacks one.
    TimeBase = TIME_BASES;
}
closed_set! {
    /// A sensor's boundary unit: °/h for gyros, µg for accelerometers.
    SensorUnit = ["deg_h", "ug"];
}
closed_set! {
    /// One of the five observable sensor errors (method.md §6).
    SensorName = crate::fleet::SENSORS.map(|(name, _, _)| name);
}

//! As found, as left (issue 16; service.md "Estimate" is the as-found record, the published
//! set the as-left): what a publish records of the unit before it — the fleet filter's fused
//! state and the last flight's estimate, each with σ — and what is derived from it beside the
//! published values: the residual after compensation and the verification by the first
//! flight flown with the set. Everything is read from stored rows; nothing replays a history.

use crate::fleet::SENSORS;
use crate::service::fleet::views::{sensor_statuses, unit_view};
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::service::wire::{AsFoundJson, SensorValueJson};
use crate::store::{CompensationSet, Unit};
use crate::wire::EstimateJson;

/// The published value of observable sensor `i` ([`SENSORS`] order) in a set.
pub fn as_left(set: &CompensationSet, i: usize) -> f64 {
    match i {
        0..=2 => set.gyro_deg_h[i],
        3 => set.accel_ug[0],
        _ => set.accel_ug[2],
    }
}

/// The five observable errors of an estimate with their σ (σ 0 when it has none).
pub fn estimate_values(e: &EstimateJson) -> Vec<SensorValueJson> {
    let v = [
        e.gyro_drift_deg_h.x,
        e.gyro_drift_deg_h.y,
        e.gyro_drift_deg_h.z,
        e.accel_bias_ug.x,
        e.accel_bias_ug.z,
    ];
    let s = e.sigma.as_ref().map_or([0.0; 5], |s| {
        [
            s.gyro_drift_deg_h.x,
            s.gyro_drift_deg_h.y,
            s.gyro_drift_deg_h.z,
            s.accel_bias_ug.x,
            s.accel_bias_ug.z,
        ]
    });
    SENSORS
        .iter()
        .enumerate()
        .map(|(i, (name, unit, _))| SensorValueJson {
            sensor: (*name).to_string(),
            unit: (*unit).to_string(),
            value: v[i],
            sigma: s[i],
        })
        .collect()
}

/// The unit as found now, from its stored fleet state and its newest flight's estimate.
pub async fn as_found(s: &Shared, u: &Unit) -> Result<AsFoundJson, ApiError> {
    let view = unit_view(s.store.as_ref(), u).await?;
    let fused: Option<Vec<SensorValueJson>> = sensor_statuses(u, &view)
        .into_iter()
        .map(|st| {
            st.current.map(|(value, sigma)| SensorValueJson {
                sensor: st.name.to_string(),
                unit: st.unit.to_string(),
                value,
                sigma,
            })
        })
        .collect();
    let row = view.row.as_ref();
    let last_flight_id = row.and_then(|r| r.last_flight_id.clone());
    let last_flight = match &last_flight_id {
        Some(id) => s.store.estimate(id).await?.map(|e| estimate_values(&e)),
        None => None,
    };
    Ok(AsFoundJson {
        fused,
        last_flight_id,
        last_flight,
        operating_hours: row.and_then(|r| r.last_flight_hours),
    })
}

/// `found − left` per sensor, with the σ of what was found: the error left after the set is
/// applied, by the fused state (the residual) or by a flight flown with it (the verification).
pub fn residual(found: &[SensorValueJson], set: &CompensationSet) -> Vec<SensorValueJson> {
    found
        .iter()
        .enumerate()
        .map(|(i, f)| SensorValueJson {
            value: f.value - as_left(set, i),
            ..f.clone()
        })
        .collect()
}

/// The as-left verification of a published set: the first done flight flown with it (its log
/// names the version, or names none and started after the publish) and its residual.
pub struct Verification {
    pub flight_id: String,
    pub residual: Vec<SensorValueJson>,
}

/// Finds the verification flight of `set`, if one was flown yet.
pub async fn verification(
    s: &Shared,
    u: &Unit,
    set: &CompensationSet,
) -> Result<Option<Verification>, ApiError> {
    let Some(published_at) = set.published_at else {
        return Ok(None);
    };
    let Some(id) = s
        .store
        .first_flight_with(u.id, set.version, published_at)
        .await?
    else {
        return Ok(None);
    };
    Ok(s.store.estimate(&id).await?.map(|e| Verification {
        residual: residual(&estimate_values(&e), set),
        flight_id: id,
    }))
}

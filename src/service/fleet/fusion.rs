//! The fleet filter beside the worker (fleet.md): a new estimate through the χ² gate, and the
//! proposal (and, where policy allows, the publish) of the fused state.

pub use crate::fleet::SENSORS;
use crate::fleet::filter::{self};
use crate::fleet::ledger::Entry;
use crate::nav::units::{DEG_PER_H, MICRO_G};
use crate::service::fleet::state as fleet_state;
use crate::service::fleet::views::*;
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::store::{NewCompensation, Unit};
use crate::wire::EstimateJson;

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
    let core_suspect = !e.quality.accepted();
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

fn fleet_error(e: crate::service::fleet::rows::FleetStateError) -> ApiError {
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
    if crate::service::compensation::policy::check_bounds(u, &g, &a).is_err() {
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
            source: crate::store::SetSource::Fused,
            method: "fleet-filter".into(),
            source_flight_id: Some(flight_id.to_string()),
            proposed_by: "recal (fleet filter)".into(),
            note: Some(format!("fused state after {} flights", placed.state.fused)),
        })
        .await?;
    crate::service::compensation::policy::after_fused_proposal(
        s,
        u,
        &set,
        estimate.quality.verdict(),
        estimate.condition_number,
        sigma_fraction,
        flight_id,
    )
    .await
}

//! The compensation policy (fleet.md "Compensation policy", service.md "Publishing"): how a
//! publish is decided — directly, or waiting for a second person when the change exceeds the
//! bound — and the gates of automatic publishing. One four-eyes rule on every path that
//! changes what a unit receives (publish, a reset's set, automatic publishing): the change is
//! measured against the last set a second person approved (zero when none was), so that
//! steps each under the bound cannot walk past it. A revoke goes back to an earlier set and
//! is never held.

use crate::nav::estimator::Verdict;
use crate::service::access::roles::Caller;
use crate::service::api::common::version_or_404;
use crate::service::config::PolicyConfig;
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::service::wire::GateJson;
use crate::store::SetStatus;
use crate::store::{CompensationSet, Person, Publication, Unit, WorkOrder};
use axum::http::StatusCode;

/// Who publishes automatically (the "who" of the audit trail).
pub const AUTO_PUBLISHER: &str = "recal (auto-publish)";

/// The largest change of a set from `baseline` (the last second-person-approved set), as a
/// fraction of each sensor's limit, and the sensor it is in. Without a baseline the change is
/// from zero.
pub fn largest_change(
    u: &Unit,
    set: &CompensationSet,
    baseline: Option<&CompensationSet>,
) -> (f64, &'static str) {
    const NAMES: [&str; 6] = [
        "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z",
    ];
    let old = |i: usize| {
        baseline.map_or(0.0, |p| {
            if i < 3 {
                p.gyro_deg_h[i]
            } else {
                p.accel_ug[i - 3]
            }
        })
    };
    (0..6)
        .map(|i| {
            let (new, limit) = if i < 3 {
                (set.gyro_deg_h[i], u.limit_gyro_deg_h)
            } else {
                (set.accel_ug[i - 3], u.limit_accel_ug)
            };
            ((new - old(i)).abs() / limit, NAMES[i])
        })
        .fold((0.0, NAMES[0]), |a, b| if b.0 > a.0 { b } else { a })
}

/// Who publishes, under which work order, approved by whom (the second person, when one
/// was needed).
pub struct Publisher<'a> {
    pub by: &'a str,
    pub work_order: &'a WorkOrder,
    pub approved_by: Option<Person<'a>>,
}

/// The unit as found now, as the text a publish or revoke records.
pub async fn as_found_text(s: &Shared, u: &Unit) -> Result<String, ApiError> {
    let found = super::as_found::as_found(s, u).await?;
    serde_json::to_string(&found).map_err(|e| ApiError::internal(format!("as-found record: {e}")))
}

/// Publishes a set with the unit's as-found record and puts it in the power-up cache at once
/// (every publish goes here).
pub async fn publish(
    s: &Shared,
    u: &Unit,
    version: i64,
    p: &Publisher<'_>,
) -> Result<CompensationSet, ApiError> {
    let found = as_found_text(s, u).await?;
    let publication = Publication {
        by: p.by,
        work_order: p.work_order,
        approved_by: p.approved_by,
        as_found_json: Some(&found),
    };
    let set = s
        .store
        .publish_compensation(u.id, version, &publication)
        .await?;
    let cached = s.cache.put(&set);
    crate::service::fleet::summary::refresh_after_change(s, u).await;
    cached?;
    Ok(set)
}

/// What a publish request came to.
pub enum Outcome {
    Published(CompensationSet),
    /// Above the bound: recorded, waiting for a second person.
    AwaitingApproval(CompensationSet),
}

/// A person asks to publish `version`: published at once when the change is within the
/// bound, else recorded as a request that a second person must approve.
pub async fn request_publish(
    s: &Shared,
    u: &Unit,
    version: i64,
    c: &Caller,
    work_order: &WorkOrder,
) -> Result<Outcome, ApiError> {
    let set = version_or_404(s, u, version).await?;
    let baseline = s.store.last_approved(u.id).await?;
    let (change, sensor) = largest_change(u, &set, baseline.as_ref());
    let bound = s.config.policy.approval_bound;
    if set.status == SetStatus::Proposed && change > bound {
        let from = baseline
            .as_ref()
            .map_or("zero (no set was approved yet)".to_string(), |b| {
                format!("version {}, the last a second person approved", b.version)
            });
        let reason = format!(
            "change of {sensor} from {from} is {:.2}× its limit, above the bound {bound:.2}×: a second person must approve",
            change
        );
        let me = c.identity();
        let by = Person {
            name: &c.name,
            id: &me,
        };
        let set = s
            .store
            .request_approval(u.id, version, by, work_order, &reason)
            .await?;
        crate::service::fleet::summary::refresh_after_change(s, u).await;
        return Ok(Outcome::AwaitingApproval(set));
    }
    let set = publish(
        s,
        u,
        version,
        &Publisher {
            by: &c.name,
            work_order,
            approved_by: None,
        },
    )
    .await?;
    Ok(Outcome::Published(set))
}

/// A second person approves a waiting publish request, which publishes the set.
pub async fn approve(
    s: &Shared,
    u: &Unit,
    version: i64,
    c: &Caller,
) -> Result<CompensationSet, ApiError> {
    let set = version_or_404(s, u, version).await?;
    if let Some(newer) = set.superseded_by {
        return Err(ApiError::conflict(crate::store::superseded_refusal(
            version, newer,
        )));
    }
    if set.status != SetStatus::Proposed {
        return Err(ApiError::conflict(format!(
            "version {version} is {}, not waiting for approval",
            set.status
        )));
    }
    let (Some(requester), Some(work_order)) = (
        set.approval_requested_by.as_deref(),
        set.approval_work_order.as_ref(),
    ) else {
        return Err(ApiError::conflict(format!(
            "version {version} has no publish request waiting for approval"
        )));
    };
    let me = c.identity();
    // Identities, not names (issue 13): a request older than identities compares names.
    let same_person = match set.approval_requested_by_id.as_deref() {
        Some(id) => id == me,
        None => requester == c.name,
    };
    if same_person {
        return Err(ApiError::new(
            StatusCode::FORBIDDEN,
            "second-person-required",
            format!(
                "{requester} requested this publish; another person (another key) must approve it"
            ),
        ));
    }
    let set = publish(
        s,
        u,
        version,
        &Publisher {
            by: requester,
            work_order,
            approved_by: Some(Person {
                name: &c.name,
                id: &me,
            }),
        },
    )
    .await?;
    Ok(set)
}

/// What the gates look at for a fused proposal.
pub struct GateInputs {
    /// The source flight's verdict and condition number.
    pub verdict: Verdict,
    pub condition_number: f64,
    /// σ of each fused bias as a fraction of its limit (gyro x, y, z, accel x, z).
    pub sigma_fraction: [f64; 5],
    /// The largest change from the last second-person-approved set as a fraction of its
    /// limit, and where.
    pub change: (f64, &'static str),
}

/// The automatic-publishing gates (fleet.md): estimate not suspect; condition number below
/// its limit; σ of each fused bias below a fraction of its limit; change below the bound.
pub fn gates(p: &PolicyConfig, g: &GateInputs) -> Vec<GateJson> {
    const SENSORS: [&str; 5] = ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_z"];
    let (worst_sigma, worst_at) =
        g.sigma_fraction
            .iter()
            .zip(SENSORS)
            .fold(
                (0.0f64, SENSORS[0]),
                |a, (v, n)| if *v > a.0 { (*v, n) } else { a },
            );
    vec![
        GateJson {
            gate: "estimate_accepted".into(),
            passed: g.verdict == Verdict::Accepted,
            detail: format!("the flight's estimate is {}", g.verdict.as_str()),
        },
        GateJson {
            gate: "condition_number".into(),
            passed: g.condition_number < p.auto_publish_max_condition,
            detail: format!(
                "condition number {:.1} (limit {:.1})",
                g.condition_number, p.auto_publish_max_condition
            ),
        },
        GateJson {
            gate: "fused_sigma".into(),
            passed: worst_sigma < p.auto_publish_max_sigma,
            detail: format!(
                "largest fused σ is {worst_sigma:.3}× the limit ({worst_at}; gate {:.3}×)",
                p.auto_publish_max_sigma
            ),
        },
        GateJson {
            gate: "change_bound".into(),
            passed: g.change.0 <= p.approval_bound,
            detail: format!(
                "largest change from the last approved set is {:.3}× the limit ({}; bound {:.3}×)",
                g.change.0, g.change.1, p.approval_bound
            ),
        },
    ]
}

/// After a fused proposal: records its gates and, when automatic publishing is on and every
/// gate passes, publishes it.
pub async fn after_fused_proposal(
    s: &Shared,
    u: &Unit,
    set: &CompensationSet,
    verdict: Verdict,
    condition_number: f64,
    sigma_fraction: [f64; 5],
    flight_id: &str,
) -> Result<(), ApiError> {
    let baseline = s.store.last_approved(u.id).await?;
    let g = gates(
        &s.config.policy,
        &GateInputs {
            verdict,
            condition_number,
            sigma_fraction,
            change: largest_change(u, set, baseline.as_ref()),
        },
    );
    if s.config.policy.auto_publish && g.iter().all(|g| g.passed) {
        let work_order = WorkOrder::parse(&format!("auto: fused after flight {flight_id}"))
            .map_err(|e| ApiError::internal(format!("the automatic work order {e}")))?;
        publish(
            s,
            u,
            set.version,
            &Publisher {
                by: AUTO_PUBLISHER,
                work_order: &work_order,
                approved_by: None,
            },
        )
        .await?;
    }
    // Recorded last: a proposal with its gates is settled (published or waiting).
    let json = serde_json::to_string(&g).map_err(|e| ApiError::internal(e.to_string()))?;
    s.store.set_gates(u.id, set.version, &json).await?;
    Ok(())
}

/// Bounds for explicit compensation values: 10× the unit's maintenance limits.
pub fn check_bounds(u: &Unit, g: &[f64; 3], a: &[f64; 3]) -> Result<(), ApiError> {
    let gb = 10.0 * u.limit_gyro_deg_h;
    let ab = 10.0 * u.limit_accel_ug;
    for (name, v, b) in [
        ("gyro_drift_deg_h.x", g[0], gb),
        ("gyro_drift_deg_h.y", g[1], gb),
        ("gyro_drift_deg_h.z", g[2], gb),
        ("accel_bias_ug.x", a[0], ab),
        ("accel_bias_ug.y", a[1], ab),
        ("accel_bias_ug.z", a[2], ab),
    ] {
        if !v.is_finite() || v.abs() > b {
            let e = ApiError::unprocessable(
                "value-out-of-bounds",
                format!("{name} = {v} is beyond its bound ±{b} (10× the unit's maintenance limit)"),
            )
            .with_field(name);
            return Err(e);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs() -> GateInputs {
        GateInputs {
            verdict: Verdict::Accepted,
            condition_number: 20.0,
            sigma_fraction: [0.1; 5],
            change: (0.1, "gyro_x"),
        }
    }

    #[test]
    fn every_gate_passes_for_a_good_proposal_and_each_fails_alone() {
        let p = PolicyConfig::default();
        assert!(gates(&p, &inputs()).iter().all(|g| g.passed));
        let mut bad = [inputs(), inputs(), inputs(), inputs()];
        bad[0].verdict = Verdict::Suspect;
        bad[1].condition_number = 80.0;
        bad[2].sigma_fraction[4] = 0.3;
        bad[3].change = (0.7, "accel_x");
        for (k, b) in bad.iter().enumerate() {
            let g = gates(&p, b);
            let failed: Vec<usize> = (0..4).filter(|i| !g[*i].passed).collect();
            assert_eq!(failed, vec![k], "{g:?}");
        }
        assert!(gates(&p, &bad[2])[2].detail.contains("accel_z"));
    }
}

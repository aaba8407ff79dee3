//! Compensation sets: proposals, publishing (with the four-eyes approval), revocation, and what each unit is to apply.

use super::closed::{SetSource, SetStatus};
use super::ids::{Serial, WorkOrder};
use super::{StoreError, StoreResult, Timestamp};
use async_trait::async_trait;

#[derive(Clone, Debug, PartialEq)]
pub struct CompensationSet {
    pub id: i64,
    pub unit_serial: Serial,
    pub version: i64,
    pub status: SetStatus,
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
    pub source: SetSource,
    pub method: String,
    pub source_flight_id: Option<String>,
    pub content_sha256: String,
    pub proposed_by: String,
    pub proposed_at: Timestamp,
    pub published_by: Option<String>,
    pub published_at: Option<Timestamp>,
    pub work_order: Option<WorkOrder>,
    pub note: Option<String>,
    /// A publish above the approval bound waits here for a second person.
    pub approval_requested_by: Option<String>,
    /// The requester's identity ([`Person::id`]); `None` for a request recorded before ids.
    pub approval_requested_by_id: Option<String>,
    pub approval_requested_at: Option<Timestamp>,
    pub approval_work_order: Option<WorkOrder>,
    pub approved_by: Option<String>,
    pub approved_by_id: Option<String>,
    /// The automatic-publishing gates evaluated on a fused proposal (JSON list).
    pub gates_json: Option<String>,
    /// For a superseded proposal, the version that replaced it.
    pub superseded_by: Option<i64>,
    /// For a published set: the unit as found when it was published (JSON, the service's
    /// `AsFoundJson`).
    pub as_found_json: Option<String>,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NewCompensation {
    pub unit_id: i64,
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
    pub source: SetSource,
    pub method: String,
    pub source_flight_id: Option<String>,
    pub proposed_by: String,
    pub note: Option<String>,
}

/// Who publishes a set, under which work order, approved by whom (second person).
#[derive(Clone, Debug, PartialEq)]
pub struct Publication<'a> {
    pub by: &'a str,
    pub work_order: &'a WorkOrder,
    /// The second person, for a publish that waited for approval.
    pub approved_by: Option<Person<'a>>,
    /// The unit as found just before (JSON), recorded with the publish.
    pub as_found_json: Option<&'a str>,
}

/// A person as the audit trail names them (`name`) and as the four-eyes rule tells them apart
/// (`id`: `key:<key id>`, or `operator:<name>` with access control off).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Person<'a> {
    pub name: &'a str,
    pub id: &'a str,
}

/// Which versions a history page lists.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HistoryScope {
    /// Every version: the record.
    Every,
    /// Without superseded proposals (never published, no longer publishable): what a person
    /// acts on, and what was in force. The fleet filter supersedes one proposal per flight.
    WithoutSuperseded,
}

/// Compensation sets through their life: proposed → published → retired | revoked, or
/// proposed → superseded. A publish supersedes every older proposal (versions only grow); a
/// fused proposal supersedes the older fused proposals nobody asked to publish — never a
/// person's proposal, nor one waiting for approval.
#[async_trait]
pub trait CompensationStore: Send + Sync {
    async fn propose_compensation(&self, set: &NewCompensation) -> StoreResult<CompensationSet>;

    /// proposed → published; the previous published set becomes retired, older proposals
    /// superseded. Refused (conflict, naming the newer version) for a set that is not a
    /// proposal or is older than the newest published version.
    async fn publish_compensation(
        &self,
        unit_id: i64,
        version: i64,
        publication: &Publication<'_>,
    ) -> StoreResult<CompensationSet>;

    /// The latest set a second person approved that is still in force or was retired (not
    /// revoked): what the four-eyes bound measures every change against (fleet.md).
    async fn last_approved(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>>;

    /// Records a publish request that waits for a second person (the set stays proposed);
    /// refused like a publish for a set that could not be published.
    async fn request_approval(
        &self,
        unit_id: i64,
        version: i64,
        by: Person<'_>,
        work_order: &WorkOrder,
        reason: &str,
    ) -> StoreResult<CompensationSet>;

    /// Stores the automatic-publishing gate report of a proposal.
    async fn set_gates(&self, unit_id: i64, version: i64, gates_json: &str) -> StoreResult<()>;

    /// Publishes a new, higher version with the previous good values — the newest set
    /// published before `version` and retired since, never a proposal nor a revoked set — or
    /// zeros (recording `as_found_json` with it, as a publish does), and marks `version`
    /// revoked.
    async fn revoke_compensation(
        &self,
        unit_id: i64,
        version: i64,
        by: &str,
        work_order: &WorkOrder,
        reason: &str,
        as_found_json: Option<&str>,
    ) -> StoreResult<CompensationSet>;

    /// The first done flight flown with `version` of a unit, published at `published_at`:
    /// its log names the version, or names none; it started after the publish and before
    /// the next one.
    async fn first_flight_with(
        &self,
        unit_id: i64,
        version: i64,
        published_at: Timestamp,
    ) -> StoreResult<Option<String>>;

    /// A page of the unit's versions, newest first, below version `before`.
    async fn compensation_history(
        &self,
        unit_id: i64,
        scope: HistoryScope,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<CompensationSet>>;

    async fn compensation_version(
        &self,
        unit_id: i64,
        version: i64,
    ) -> StoreResult<Option<CompensationSet>>;

    async fn latest_published(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>>;

    async fn all_latest_published(&self) -> StoreResult<Vec<CompensationSet>>;

    /// Versions proposed and waiting for a second person's approval: `(unit_id, count)` of
    /// one unit, or of every unit that has some with `None`.
    async fn pending_approvals(&self, unit_id: Option<i64>) -> StoreResult<Vec<(i64, i64)>>;
}

/// Why a superseded proposal cannot be published (the one wording of the store's check and of
/// an approval's).
pub fn superseded_refusal(version: i64, newer: i64) -> String {
    format!("version {version} was superseded by version {newer}: it can no longer be published")
}

/// Whether version `version` (in `status`, `superseded_by` its replacement if superseded) can
/// be published when `newest` is the newest version ever published: the one rule of every
/// backend's publish and publish request.
pub(super) fn publishable(
    version: i64,
    status: SetStatus,
    superseded_by: Option<i64>,
    newest: i64,
) -> StoreResult<()> {
    match (status, superseded_by) {
        (SetStatus::Proposed, _) => {}
        (SetStatus::Superseded, Some(newer)) => {
            return Err(StoreError::Conflict(superseded_refusal(version, newer)));
        }
        (status, _) => {
            return Err(StoreError::Conflict(format!(
                "version {version} is {status}: only a proposed set can be published"
            )));
        }
    }
    if newest > version {
        return Err(StoreError::Conflict(format!(
            "version {version} is older than version {newest}, already published: versions only grow"
        )));
    }
    Ok(())
}

/// What revoking `version` publishes: the values of the previous good set (`prev`: its gyro
/// drifts, accel biases and version), else zeros, and the note saying which.
pub(super) fn revocation(
    version: i64,
    reason: &str,
    prev: Option<([f64; 3], [f64; 3], i64)>,
) -> ([f64; 3], [f64; 3], String) {
    let (g, a, from) = match prev {
        Some((g, a, v)) => (g, a, format!("values of version {v}")),
        None => (
            [0.0; 3],
            [0.0; 3],
            "zero (no earlier published set)".to_string(),
        ),
    };
    (g, a, format!("revokes version {version}: {reason}; {from}"))
}

impl NewCompensation {
    /// The audit trail's reason for this proposal.
    pub fn audit_reason(&self) -> String {
        let note = self
            .note
            .as_deref()
            .map(|n| format!(": {n}"))
            .unwrap_or_default();
        format!("{} ({}){note}", self.source, self.method)
    }
}

/// The content hash of a compensation set's values (hex SHA-256 over their f64 bits, LE).
pub fn compensation_sha256(
    serial: &str,
    version: i64,
    gyro_deg_h: &[f64; 3],
    accel_ug: &[f64; 3],
) -> String {
    use sha2::{Digest, Sha256};
    let mut h = Sha256::new();
    h.update(serial.as_bytes());
    h.update(version.to_le_bytes());
    for v in gyro_deg_h.iter().chain(accel_ug) {
        h.update(v.to_le_bytes());
    }
    hex::encode(h.finalize())
}

/// A [`CompensationSet`] as its columns are (each backend reads this, then converts).
#[derive(sqlx::FromRow)]
pub(super) struct CompRow {
    pub(super) id: i64,
    pub(super) unit_serial: Serial,
    pub(super) version: i64,
    pub(super) status: SetStatus,
    pub(super) gyro_x_deg_h: f64,
    pub(super) gyro_y_deg_h: f64,
    pub(super) gyro_z_deg_h: f64,
    pub(super) accel_x_ug: f64,
    pub(super) accel_y_ug: f64,
    pub(super) accel_z_ug: f64,
    pub(super) source: SetSource,
    pub(super) method: String,
    pub(super) source_flight_id: Option<String>,
    pub(super) content_sha256: String,
    pub(super) proposed_by: String,
    pub(super) proposed_at: Timestamp,
    pub(super) published_by: Option<String>,
    pub(super) published_at: Option<Timestamp>,
    pub(super) work_order: Option<WorkOrder>,
    pub(super) note: Option<String>,
    pub(super) approval_requested_by: Option<String>,
    pub(super) approval_requested_by_id: Option<String>,
    pub(super) approval_requested_at: Option<Timestamp>,
    pub(super) approval_work_order: Option<WorkOrder>,
    pub(super) approved_by: Option<String>,
    pub(super) approved_by_id: Option<String>,
    pub(super) gates_json: Option<String>,
    pub(super) superseded_by: Option<i64>,
    pub(super) as_found_json: Option<String>,
}

impl From<CompRow> for CompensationSet {
    fn from(r: CompRow) -> Self {
        CompensationSet {
            id: r.id,
            unit_serial: r.unit_serial,
            version: r.version,
            status: r.status,
            gyro_deg_h: [r.gyro_x_deg_h, r.gyro_y_deg_h, r.gyro_z_deg_h],
            accel_ug: [r.accel_x_ug, r.accel_y_ug, r.accel_z_ug],
            source: r.source,
            method: r.method,
            source_flight_id: r.source_flight_id,
            content_sha256: r.content_sha256,
            proposed_by: r.proposed_by,
            proposed_at: r.proposed_at,
            published_by: r.published_by,
            published_at: r.published_at,
            work_order: r.work_order,
            note: r.note,
            approval_requested_by: r.approval_requested_by,
            approval_requested_by_id: r.approval_requested_by_id,
            approval_requested_at: r.approval_requested_at,
            approval_work_order: r.approval_work_order,
            approved_by: r.approved_by,
            approved_by_id: r.approved_by_id,
            gates_json: r.gates_json,
            superseded_by: r.superseded_by,
            as_found_json: r.as_found_json,
        }
    }
}

//! The HTTP API's JSON shapes (requests and responses), documented by utoipa. Units are part
//! of every field name; vectors are `{x, y, z}` objects.

use crate::service::closed_sets::*;
use crate::store::{Aircraft, CompensationSet, Flight, Installation, Timestamp, Unit};
use crate::wire::{EstimateJson, Xyz};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct NewAircraftJson {
    /// Unique registration, e.g. `UR-PSA` (compared regardless of case).
    #[schema(pattern = "^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")]
    pub registration: String,
    /// Aircraft type, e.g. `B777-200ER`.
    #[schema(min_length = 1, max_length = 64, pattern = "\\S")]
    pub aircraft_type: String,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct AircraftJson {
    pub registration: String,
    pub aircraft_type: String,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Timestamp,
}

impl From<Aircraft> for AircraftJson {
    fn from(a: Aircraft) -> Self {
        Self {
            registration: a.registration.into(),
            aircraft_type: a.aircraft_type,
            created_at: a.created_at,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct NewUnitJson {
    #[schema(pattern = "^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")]
    pub serial: String,
    #[schema(max_length = 200, pattern = "\\S")]
    pub part_number: String,
    #[schema(value_type = SensorClassName)]
    pub sensor_class: String,
    /// Maintenance limit of the gyro drifts [°/h], in [1e-4, 1e3]; default from the class.
    #[serde(default)]
    #[schema(minimum = 1e-4, maximum = 1e3)]
    pub limit_gyro_deg_h: Option<f64>,
    /// Maintenance limit of the accelerometer biases [µg], in [0.1, 1e5]; default from the class.
    #[serde(default)]
    #[schema(minimum = 0.1, maximum = 1e5)]
    pub limit_accel_ug: Option<f64>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct InstallationJson {
    pub unit_serial: String,
    pub aircraft_registration: String,
    /// 1, 2 or 3.
    pub position: i64,
    #[schema(value_type = String, format = DateTime)]
    pub installed_at: Timestamp,
    #[schema(value_type = Option<String>, format = DateTime)]
    pub removed_at: Option<Timestamp>,
}

impl From<Installation> for InstallationJson {
    fn from(i: Installation) -> Self {
        Self {
            unit_serial: i.unit_serial.into(),
            aircraft_registration: i.aircraft_registration.into(),
            position: i.position,
            installed_at: i.installed_at,
            removed_at: i.removed_at,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct UnitJson {
    pub serial: String,
    pub part_number: String,
    #[schema(value_type = SensorClassName)]
    pub sensor_class: String,
    pub limit_gyro_deg_h: f64,
    pub limit_accel_ug: f64,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Timestamp,
    pub installation: Option<InstallationJson>,
    pub compensation: Option<CompensationJson>,
}

impl UnitJson {
    pub fn new(
        u: Unit,
        installation: Option<Installation>,
        compensation: Option<CompensationSet>,
    ) -> Self {
        Self {
            serial: u.serial.into(),
            part_number: u.part_number,
            sensor_class: u.sensor_class.name.into(),
            limit_gyro_deg_h: u.limit_gyro_deg_h,
            limit_accel_ug: u.limit_accel_ug,
            created_at: u.created_at,
            installation: installation.map(Into::into),
            compensation: compensation.as_ref().map(Into::into),
        }
    }
}

/// Install on an aircraft position, or remove (both fields absent or null).
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct InstallRequest {
    #[schema(pattern = "^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")]
    pub aircraft_registration: Option<String>,
    /// 1, 2 or 3.
    #[schema(minimum = 1, maximum = 3)]
    pub position: Option<i64>,
    /// When the change happened (RFC 3339, not before 2000 nor in the future, not before the
    /// current installation began); now when absent. Closes the current installation then
    /// and, for an install, opens the new one then — for paperwork entered after the fact.
    #[serde(default)]
    #[schema(format = DateTime)]
    pub installed_at: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct InstallationStateJson {
    pub unit_serial: String,
    pub current: Option<InstallationJson>,
    pub history: Vec<InstallationJson>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct FlightJson {
    #[schema(format = Uuid)]
    pub id: String,
    pub unit_serial: String,
    pub aircraft_registration: Option<String>,
    #[schema(value_type = String, format = DateTime)]
    pub started_at: Timestamp,
    pub unit_hour_meter_h: Option<f64>,
    pub compensation_version: Option<i64>,
    #[schema(value_type = FlightStatus)]
    pub status: String,
    /// Problem type when rejected.
    pub problem_type: Option<String>,
    /// Why, when not done.
    pub reason: Option<String>,
    pub attempts: i64,
    #[schema(pattern = "^[0-9a-f]{64}$")]
    pub samples_sha256: String,
    #[schema(pattern = "^[0-9a-f]{64}$")]
    pub log_sha256: String,
    pub log_size_bytes: i64,
    pub sample_count: i64,
    pub duration_s: f64,
    pub sample_kind: String,
    pub earth_model: String,
    /// Another flight of this unit whose time span overlaps this one.
    #[schema(format = Uuid)]
    pub overlaps_flight_id: Option<String>,
    #[schema(value_type = String, format = DateTime)]
    pub received_at: Timestamp,
    #[schema(value_type = String, format = DateTime)]
    pub updated_at: Timestamp,
    pub estimate: Option<EstimateJson>,
}

impl FlightJson {
    pub fn new(f: Flight, estimate: Option<EstimateJson>) -> Self {
        Self {
            id: f.id,
            unit_serial: f.unit_serial.into(),
            aircraft_registration: f.aircraft_registration.map(String::from),
            started_at: f.started_at,
            unit_hour_meter_h: f.unit_hour_meter_h,
            compensation_version: f.compensation_version,
            status: f.status.as_str().to_string(),
            problem_type: f.problem_type,
            reason: f.reason,
            attempts: f.attempts,
            samples_sha256: f.samples_sha256,
            log_sha256: f.log_sha256,
            log_size_bytes: f.log_size_bytes,
            sample_count: f.sample_count,
            duration_s: f.duration_s,
            sample_kind: f.sample_kind,
            earth_model: f.earth_model,
            overlaps_flight_id: f.overlaps_flight_id,
            received_at: f.received_at,
            updated_at: f.updated_at,
            estimate,
        }
    }
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct CompensationJson {
    pub unit_serial: String,
    /// Only ever grows for a unit.
    pub version: i64,
    #[schema(value_type = CompensationStatus)]
    pub status: String,
    /// Gyro drifts to subtract [°/h].
    pub gyro_drift_deg_h: Xyz,
    /// Accelerometer biases to subtract [µg] (Y is 0 unless known).
    pub accel_bias_ug: Xyz,
    #[schema(value_type = CompensationSource)]
    pub source: String,
    pub method: String,
    #[schema(format = Uuid)]
    pub source_flight_id: Option<String>,
    #[schema(pattern = "^[0-9a-f]{64}$")]
    pub content_sha256: String,
    pub proposed_by: String,
    #[schema(value_type = String, format = DateTime)]
    pub proposed_at: Timestamp,
    pub published_by: Option<String>,
    #[schema(value_type = Option<String>, format = DateTime)]
    pub published_at: Option<Timestamp>,
    pub work_order: Option<String>,
    pub note: Option<String>,
    /// A publish above the approval bound waiting for a second person.
    pub approval: Option<ApprovalJson>,
    /// The second person who approved the publish, when one was needed.
    pub approved_by: Option<String>,
    /// The automatic-publishing gates evaluated on a fused proposal (fleet.md policy).
    pub gates: Vec<GateJson>,
    /// For a `superseded` proposal: the version that replaced it (a newer publish, or a newer
    /// fused proposal).
    pub superseded_by: Option<i64>,
    /// For a published set: the unit as found just before the publish (not on the power-up
    /// read).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub as_found: Option<AsFoundJson>,
    /// On the power-up read: the service's Ed25519 signature over the set
    /// (`docs/compensation-signing.md`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signature: Option<SignatureJson>,
}

/// One sensor's value with its 1σ, in the sensor's boundary unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SensorValueJson {
    #[schema(value_type = crate::service::closed_sets::SensorName)]
    pub sensor: String,
    #[schema(value_type = crate::service::closed_sets::SensorUnit)]
    pub unit: String,
    pub value: f64,
    pub sigma: f64,
}

/// What a publish found: recorded in the publish's own transaction, never recomputed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AsFoundJson {
    /// The fleet filter's fused state just before the publish (none before its first fused
    /// flight), per observable sensor.
    pub fused: Option<Vec<SensorValueJson>>,
    /// The unit's newest flight on its ledger at the publish.
    #[schema(format = Uuid)]
    pub last_flight_id: Option<String>,
    /// That flight's own estimate (total errors of the raw outputs), per sensor.
    pub last_flight: Option<Vec<SensorValueJson>>,
    /// The unit's operating hours at that flight: where the publish sits on the trend plots.
    pub operating_hours: Option<f64>,
}

/// A stored as-found record; an unreadable one is reported and read as none (no stored value
/// may make a page answer 500).
pub fn stored_as_found(set: &CompensationSet) -> Option<AsFoundJson> {
    let text = set.as_found_json.as_deref()?;
    serde_json::from_str(text)
        .inspect_err(|e| {
            tracing::error!(unit = %set.unit_serial, version = set.version, error = %e, "stored as-found record unreadable");
        })
        .ok()
}

/// A detached signature over the fixed little-endian layout of a set (`src/signing.rs`).
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct SignatureJson {
    /// `ed25519`.
    pub algorithm: String,
    /// `recal-compensation-v1`.
    pub layout: String,
    /// Which service key signed (`GET /v1/signing-key`).
    pub key_id: String,
    #[schema(value_type = String, format = DateTime)]
    pub issued_at: Timestamp,
    pub issued_at_unix_s: i64,
    /// After this a unit may still use the set but flags it expired.
    #[schema(value_type = String, format = DateTime)]
    pub expires_at: Timestamp,
    pub expires_at_unix_s: i64,
    /// 64 bytes, hex.
    #[schema(pattern = "^[0-9a-f]{128}$")]
    pub signature_hex: String,
}

impl CompensationJson {
    /// The fields the signature covers, as a unit rebuilds them from this JSON.
    pub fn signed_fields(&self) -> Option<crate::signing::SignedFields> {
        let sig = self.signature.as_ref()?;
        Some(crate::signing::SignedFields {
            unit_serial: self.unit_serial.clone(),
            version: u64::try_from(self.version).ok()?,
            issued_at_unix_s: sig.issued_at_unix_s,
            expires_at_unix_s: sig.expires_at_unix_s,
            gyro_deg_h: [
                self.gyro_drift_deg_h.x,
                self.gyro_drift_deg_h.y,
                self.gyro_drift_deg_h.z,
            ],
            accel_ug: [
                self.accel_bias_ug.x,
                self.accel_bias_ug.y,
                self.accel_bias_ug.z,
            ],
            key_id: sig.key_id.clone(),
        })
    }
}

/// The public keys that sign compensation sets.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct SigningKeysJson {
    pub algorithm: String,
    /// The key signing new sets.
    pub current_key_id: String,
    /// Every key, the current one first (older ones verify what they signed).
    pub keys: Vec<PublicKeyJson>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct PublicKeyJson {
    pub key_id: String,
    /// 32 bytes, hex.
    #[schema(pattern = "^[0-9a-f]{64}$")]
    pub public_key_hex: String,
}

/// A publish request waiting for a second person's approval.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ApprovalJson {
    pub requested_by: String,
    #[schema(value_type = String, format = DateTime)]
    pub requested_at: Timestamp,
    pub work_order: String,
}

/// One gate of the automatic-publishing policy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct GateJson {
    /// `estimate_accepted`, `condition_number`, `fused_sigma`, `change_bound`.
    pub gate: String,
    pub passed: bool,
    pub detail: String,
}

impl From<&CompensationSet> for CompensationJson {
    fn from(c: &CompensationSet) -> Self {
        Self {
            unit_serial: c.unit_serial.to_string(),
            version: c.version,
            status: c.status.as_str().to_string(),
            gyro_drift_deg_h: Xyz::from(c.gyro_deg_h),
            accel_bias_ug: Xyz::from(c.accel_ug),
            source: c.source.as_str().to_string(),
            method: c.method.clone(),
            source_flight_id: c.source_flight_id.clone(),
            content_sha256: c.content_sha256.clone(),
            proposed_by: c.proposed_by.clone(),
            proposed_at: c.proposed_at,
            published_by: c.published_by.clone(),
            published_at: c.published_at,
            work_order: c.work_order.as_ref().map(ToString::to_string),
            note: c.note.clone(),
            approval: match (
                &c.approval_requested_by,
                &c.approval_requested_at,
                &c.approval_work_order,
            ) {
                (Some(by), Some(at), Some(wo)) if c.status == crate::store::SetStatus::Proposed => {
                    Some(ApprovalJson {
                        requested_by: by.clone(),
                        requested_at: *at,
                        work_order: wo.to_string(),
                    })
                }
                _ => None,
            },
            approved_by: c.approved_by.clone(),
            gates: c
                .gates_json
                .as_deref()
                .and_then(|j| serde_json::from_str(j).ok())
                .unwrap_or_default(),
            superseded_by: c.superseded_by,
            as_found: stored_as_found(c),
            signature: None,
        }
    }
}

/// One entry of the append-only audit trail.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct AuditJson {
    pub id: i64,
    #[schema(value_type = String, format = DateTime)]
    pub at: Timestamp,
    /// Who: the name of the key (or, with auth off, the operator header).
    pub actor: String,
    /// `propose`, `request-approval`, `approve`, `publish`, `revoke`, `reset`, `key-create`, `key-revoke`.
    #[schema(value_type = AuditAction)]
    pub action: String,
    pub unit_serial: Option<String>,
    pub version: Option<i64>,
    pub work_order: Option<String>,
    /// Why.
    pub reason: Option<String>,
}

impl From<crate::store::AuditEvent> for AuditJson {
    fn from(e: crate::store::AuditEvent) -> Self {
        Self {
            id: e.id,
            at: e.at,
            actor: e.actor,
            action: e.action.as_str().to_string(),
            unit_serial: e.unit_serial,
            version: e.version,
            work_order: e.work_order,
            reason: e.reason,
        }
    }
}

/// Approve a publish request (the approver must be another person than the requester).
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ApproveRequest {
    /// Why the approver agrees (recorded in the audit trail).
    pub note: Option<String>,
}

/// Create an API key.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct NewKeyJson {
    #[schema(value_type = Role)]
    pub role: String,
    /// Required for (and only for) a `unit` key: the serial it is bound to.
    pub unit_serial: Option<String>,
    /// Whose key: the person (or unit) recorded in the audit trail.
    #[schema(max_length = 128, pattern = "\\S")]
    pub name: String,
}

/// An API key as listed (the token is never shown again).
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct KeyJson {
    #[schema(pattern = "^key_[0-9a-f]{12}$")]
    pub id: String,
    /// The token's first characters, to recognise it.
    pub token_prefix: String,
    #[schema(value_type = Role)]
    pub role: String,
    pub unit_serial: Option<String>,
    pub name: String,
    pub created_by: String,
    #[schema(value_type = String, format = DateTime)]
    pub created_at: Timestamp,
    #[schema(value_type = Option<String>, format = DateTime)]
    pub revoked_at: Option<Timestamp>,
    pub revoked_by: Option<String>,
}

impl From<crate::store::ApiKey> for KeyJson {
    fn from(k: crate::store::ApiKey) -> Self {
        Self {
            id: k.id,
            token_prefix: k.token_prefix,
            role: k.role.as_str().to_string(),
            unit_serial: k.unit_serial.map(String::from),
            name: k.name,
            created_by: k.created_by,
            created_at: k.created_at,
            revoked_at: k.revoked_at,
            revoked_by: k.revoked_by,
        }
    }
}

/// A new key with its token: shown once, store it now.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct CreatedKeyJson {
    /// Bearer token (`Authorization: Bearer <token>`); only its SHA-256 is kept.
    pub token: String,
    pub key: KeyJson,
}

/// Explicit compensation values.
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct CompensationValuesJson {
    pub gyro_drift_deg_h: Xyz,
    pub accel_bias_ug: Xyz,
}

/// A proposal: from a flight's estimate, or explicit values (exactly one).
#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ProposeRequest {
    #[schema(format = Uuid)]
    pub from_flight_id: Option<String>,
    pub values: Option<CompensationValuesJson>,
    pub note: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct PublishRequest {
    /// Maintenance work-order reference (required).
    #[schema(pattern = "\\S")]
    pub work_order: String,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct RevokeRequest {
    #[schema(pattern = "\\S")]
    pub work_order: String,
    #[schema(pattern = "\\S")]
    pub reason: String,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct HealthJson {
    pub status: String,
}

#[derive(Clone, Debug, Serialize, Deserialize, ToSchema)]
pub struct ReadyJson {
    pub status: String,
    pub database: String,
    pub workers: usize,
    pub queue_depth: i64,
}

//! Access: API keys, dashboard sessions and the append-only audit trail of who changed what.

use super::closed::{AuditAction, Role};
use super::ids::Serial;
use super::{StoreResult, Timestamp};
use async_trait::async_trait;

/// A stored API key (the token itself is never stored, only its SHA-256).
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct ApiKey {
    pub id: String,
    pub token_sha256: String,
    pub token_prefix: String,
    /// `admin`, `maintenance`, `viewer` or `unit`.
    pub role: Role,
    /// Set for (and only for) `unit` keys.
    pub unit_serial: Option<Serial>,
    /// Whose key it is: the "who" of the audit trail.
    pub name: String,
    pub created_by: String,
    pub created_at: Timestamp,
    pub revoked_at: Option<Timestamp>,
    pub revoked_by: Option<String>,
}

impl ApiKey {
    /// The audit trail's reason for this key's creation.
    pub fn created_reason(&self) -> String {
        let of = self
            .unit_serial
            .as_deref()
            .map(|s| format!(" of {s}"))
            .unwrap_or_default();
        format!("key {} ({}{of}) for {}", self.id, self.role, self.name)
    }

    /// The audit trail's reason for this key's revocation.
    pub fn revoked_reason(&self) -> String {
        format!("key {} ({}) of {}", self.id, self.role, self.name)
    }
}

/// One entry for the append-only audit trail, as a change writes it inside its transaction
/// (each backend's `audit` appends it).
pub(super) struct Audit<'a> {
    pub actor: &'a str,
    pub action: AuditAction,
    pub unit_serial: Option<&'a str>,
    pub version: Option<i64>,
    pub work_order: Option<&'a str>,
    pub reason: Option<&'a str>,
}

/// A dashboard session (the cookie's token is stored as its SHA-256).
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct Session {
    pub key_id: String,
    pub csrf_token: String,
    pub expires_at: Timestamp,
}

/// One entry of the append-only audit trail.
#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct AuditEvent {
    pub id: i64,
    pub at: Timestamp,
    pub actor: String,
    pub action: AuditAction,
    pub unit_serial: Option<String>,
    pub version: Option<i64>,
    pub work_order: Option<String>,
    pub reason: Option<String>,
}

/// Keys, sessions and the audit trail.
#[async_trait]
pub trait AccessStore: Send + Sync {
    /// A page of the audit trail, newest first, below event id `before`; of one unit with
    /// `Some(serial)`.
    async fn audit_events(
        &self,
        unit_serial: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<AuditEvent>>;

    /// Stores a new key (and audits it).
    async fn create_key(&self, key: &ApiKey) -> StoreResult<()>;

    /// Every key (the key ring's load and the last-admin check; the route reads pages).
    async fn list_keys(&self) -> StoreResult<Vec<ApiKey>>;

    /// A page of keys by `(created_at, id)`, after `after`.
    async fn list_keys_page(
        &self,
        after: Option<(Timestamp, String)>,
        limit: i64,
    ) -> StoreResult<Vec<ApiKey>>;

    /// The key (active or revoked) with this id.
    async fn get_key(&self, id: &str) -> StoreResult<Option<ApiKey>>;

    /// The key (active or revoked) whose token hashes to `token_sha256`.
    async fn find_key(&self, token_sha256: &str) -> StoreResult<Option<ApiKey>>;

    /// Marks the key revoked and ends its sessions; `NotFound` when unknown, `Conflict`
    /// (nothing written) when it is the last active admin key — decided inside the revoking
    /// transaction, so that concurrent revokes cannot leave no admin.
    async fn revoke_key(&self, id: &str, by: &str) -> StoreResult<ApiKey>;

    async fn create_session(
        &self,
        token_sha256: &str,
        key_id: &str,
        csrf_token: &str,
        expires_at: Timestamp,
    ) -> StoreResult<()>;

    async fn get_session(&self, token_sha256: &str) -> StoreResult<Option<Session>>;

    async fn delete_session(&self, token_sha256: &str) -> StoreResult<()>;
}

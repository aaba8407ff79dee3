//! The service's signing keys where the database holds them: on PostgreSQL (the scale path)
//! every replica signs with the same keys, read at its start, and a rotation reaches every
//! replica at its next start. The embedded SQLite deployment keeps them in its data directory
//! instead (`service::compensation::signing_keys`), beside its database file.

use super::StoreResult;
use async_trait::async_trait;

/// One stored key: its id, its Ed25519 seed (64 hex digits), whether it signs now.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StoredSigningKey {
    pub id: String,
    pub seed_hex: String,
    pub current: bool,
}

#[async_trait]
pub trait SigningKeyStore {
    /// Whether this backend holds the signing keys (else they live in the data directory).
    fn holds_signing_keys(&self) -> bool;

    /// Every stored key, oldest first.
    async fn signing_keys(&self) -> StoreResult<Vec<StoredSigningKey>>;

    /// Adds a key and makes it the current one; with `first`, only when there is no key yet
    /// (replicas starting at once make one key between them). Whether it was added.
    async fn add_signing_key(&self, id: &str, seed_hex: &str, first: bool) -> StoreResult<bool>;
}

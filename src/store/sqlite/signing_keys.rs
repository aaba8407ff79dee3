//! The embedded deployment keeps its signing keys in its data directory, not in SQLite.

use super::*;

#[async_trait]
impl SigningKeyStore for SqliteStore {
    fn holds_signing_keys(&self) -> bool {
        false
    }

    async fn signing_keys(&self) -> StoreResult<Vec<StoredSigningKey>> {
        Ok(Vec::new())
    }

    async fn add_signing_key(&self, _: &str, _: &str, _: bool) -> StoreResult<bool> {
        Err(StoreError::Conflict(
            "the embedded deployment keeps its signing keys in its data directory".into(),
        ))
    }
}

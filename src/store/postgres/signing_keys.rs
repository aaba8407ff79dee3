//! The signing keys in PostgreSQL.

use super::*;

#[async_trait]
impl SigningKeyStore for PgStore {
    fn holds_signing_keys(&self) -> bool {
        true
    }

    async fn signing_keys(&self) -> StoreResult<Vec<StoredSigningKey>> {
        Ok(pg::signing_keys::signing_keys(&self.pool)
            .await?
            .into_iter()
            .map(|(id, seed_hex, current)| StoredSigningKey {
                id,
                seed_hex,
                current,
            })
            .collect())
    }

    async fn add_signing_key(&self, id: &str, seed_hex: &str, first: bool) -> StoreResult<bool> {
        let mut tx = self.begin_write().await?;
        if first {
            let n = pg::signing_keys::count(&mut *tx).await?;
            if n > 0 {
                return Ok(false);
            }
        }
        pg::signing_keys::retire_current(&mut *tx).await?;
        pg::signing_keys::insert_current(&mut *tx, id, seed_hex, &Timestamp::now().stored())
            .await
            .map_err(|e| conflict_if_unique(e, || format!("signing key {id} exists")))?;
        tx.commit().await?;
        Ok(true)
    }
}

//! The signing keys in PostgreSQL.

use super::*;

#[async_trait]
impl SigningKeyStore for PgStore {
    fn holds_signing_keys(&self) -> bool {
        true
    }

    async fn signing_keys(&self) -> StoreResult<Vec<StoredSigningKey>> {
        let rows: Vec<(String, String, bool)> = sqlx::query_as(
            "SELECT id, seed_hex, current FROM signing_keys ORDER BY created_at, id",
        )
        .fetch_all(&self.pool)
        .await?;
        Ok(rows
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
            let n: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM signing_keys")
                .fetch_one(&mut *tx)
                .await?;
            if n > 0 {
                return Ok(false);
            }
        }
        sqlx::query("UPDATE signing_keys SET current = false WHERE current")
            .execute(&mut *tx)
            .await?;
        sqlx::query(
            "INSERT INTO signing_keys (id, seed_hex, created_at, current) VALUES ($1, $2, $3, true)",
        )
        .bind(id)
        .bind(seed_hex)
        .bind(Timestamp::now())
        .execute(&mut *tx)
        .await
        .map_err(|e| conflict_if_unique(e, || format!("signing key {id} exists")))?;
        tx.commit().await?;
        Ok(true)
    }
}

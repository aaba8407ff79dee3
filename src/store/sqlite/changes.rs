//! The change feed in SQLite (migration 0016's table and triggers).

use super::*;

#[async_trait]
impl ChangeStore for SqliteStore {
    async fn notices(&self) -> StoreResult<Option<Notices>> {
        Ok(None)
    }

    async fn last_change(&self) -> StoreResult<i64> {
        Ok(
            sqlx::query_scalar!("SELECT COALESCE(MAX(seq), 0) AS \"seq!: i64\" FROM changes")
                .fetch_one(&self.pool)
                .await?,
        )
    }

    async fn changes_after(&self, seq: i64, limit: i64) -> StoreResult<Vec<Change>> {
        let rows = sqlx::query!(
            "SELECT seq, kind, subject FROM changes WHERE seq > ? ORDER BY seq LIMIT ?",
            seq,
            limit
        )
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(|r| Change::read(r.seq, &r.kind, r.subject))
            .collect()
    }

    async fn trim_changes(&self, age_s: i64) -> StoreResult<u64> {
        let r = sqlx::query!(
            "DELETE FROM changes WHERE at < strftime('%Y-%m-%dT%H:%M:%fZ', 'now', printf('-%d seconds', ?))",
            age_s
        )
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }
}

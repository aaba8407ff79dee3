//! The change feed in PostgreSQL (its table and triggers in the migration; each row also a
//! `NOTIFY recal_changes`).

use super::*;

#[async_trait]
impl ChangeStore for PgStore {
    async fn last_change(&self) -> StoreResult<i64> {
        Ok(
            sqlx::query_scalar("SELECT COALESCE(MAX(seq), 0)::bigint FROM changes")
                .fetch_one(&self.pool)
                .await?,
        )
    }

    async fn changes_after(&self, seq: i64, limit: i64) -> StoreResult<Vec<Change>> {
        let rows: Vec<(i64, String, String)> = sqlx::query_as(
            "SELECT seq, kind, subject FROM changes WHERE seq > $1 ORDER BY seq LIMIT $2",
        )
        .bind(seq)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        rows.into_iter()
            .map(|(seq, kind, subject)| Change::read(seq, &kind, subject))
            .collect()
    }

    async fn trim_changes(&self, age_s: i64) -> StoreResult<u64> {
        let r = sqlx::query(concat!(
            "DELETE FROM changes WHERE at < ",
            db_clock_plus!("-$1::double precision")
        ))
        .bind(age_s)
        .execute(&self.pool)
        .await?;
        Ok(r.rows_affected())
    }
}

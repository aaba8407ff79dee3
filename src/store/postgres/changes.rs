//! The change feed in PostgreSQL (its table and triggers in the migration; each row also a
//! `NOTIFY recal_changes`).

use super::*;

/// The channel the migration's trigger notifies on every change row.
const CHANNEL: &str = "recal_changes";

#[async_trait]
impl ChangeStore for PgStore {
    async fn notices(&self) -> StoreResult<Option<Notices>> {
        use futures_util::StreamExt;
        let mut listener = sqlx::postgres::PgListener::connect_with(&self.pool).await?;
        listener.listen(CHANNEL).await?;
        // `try_recv` says when the connection was lost (`None`) and makes it again, listening
        // once more, at the next call; a failed reconnect is retried a second later.
        let notices = futures_util::stream::unfold(listener, |mut l| async move {
            let notice = match l.try_recv().await {
                Ok(Some(_)) => Notice::Changed,
                Ok(None) => Notice::Reconnected,
                Err(e) => {
                    tracing::warn!(error = %e, "the change listener cannot reconnect yet");
                    tokio::time::sleep(std::time::Duration::from_secs(1)).await;
                    Notice::Reconnected
                }
            };
            Some((notice, l))
        });
        Ok(Some(notices.boxed()))
    }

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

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
        Ok(pg::changes::last_change(&self.pool).await?)
    }

    async fn changes_after(&self, seq: i64, limit: i64) -> StoreResult<Vec<Change>> {
        pg::changes::changes_after(&self.pool, seq, limit)
            .await?
            .into_iter()
            .map(|(seq, kind, subject)| Change::read(seq, &kind, subject))
            .collect()
    }

    async fn trim_changes(&self, age_s: i64) -> StoreResult<u64> {
        // The age on the database's clock, as the rows' times are (docs/scale-out.md §1).
        Ok(pg::changes::trim_changes(&self.pool, age_s).await?)
    }
}

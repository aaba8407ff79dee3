//! The change feed (its table and triggers in the migration; each row also a
//! `NOTIFY recal_changes`).

use crate::{PgExecutor, Result};

/// The newest change's sequence number (0: none yet).
pub async fn last_change(db: impl PgExecutor<'_>) -> Result<i64> {
    sqlx::query_scalar!(r#"SELECT COALESCE(MAX(seq), 0)::bigint AS "seq!" FROM changes"#)
        .fetch_one(db)
        .await
}

/// Up to `limit` changes after `seq`, in order: (seq, kind, subject).
pub async fn changes_after(
    db: impl PgExecutor<'_>,
    seq: i64,
    limit: i64,
) -> Result<Vec<(i64, String, String)>> {
    let rows = sqlx::query!(
        "SELECT seq, kind, subject FROM changes WHERE seq > $1 ORDER BY seq LIMIT $2",
        seq,
        limit
    )
    .fetch_all(db)
    .await?;
    Ok(rows
        .into_iter()
        .map(|r| (r.seq, r.kind, r.subject))
        .collect())
}

/// Deletes the changes older than `age_s` of the database's clock: how many.
pub async fn trim_changes(db: impl PgExecutor<'_>, age_s: i64) -> Result<u64> {
    let r = sqlx::query!(
        "DELETE FROM changes WHERE at < stored_clock(-$1::bigint)",
        age_s
    )
    .execute(db)
    .await?;
    Ok(r.rows_affected())
}

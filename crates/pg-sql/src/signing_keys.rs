//! The signing keys (PostgreSQL keeps them for every replica).

use crate::{PgExecutor, Result};

/// Every signing key, oldest first: (id, seed_hex, current).
pub async fn signing_keys(db: impl PgExecutor<'_>) -> Result<Vec<(String, String, bool)>> {
    let rows =
        sqlx::query!("SELECT id, seed_hex, current FROM signing_keys ORDER BY created_at, id")
            .fetch_all(db)
            .await?;
    Ok(rows
        .into_iter()
        .map(|r| (r.id, r.seed_hex, r.current))
        .collect())
}

pub async fn count(db: impl PgExecutor<'_>) -> Result<i64> {
    sqlx::query_scalar!(r#"SELECT COUNT(*) AS "n!" FROM signing_keys"#)
        .fetch_one(db)
        .await
}

/// No key current any more (a new one is about to be).
pub async fn retire_current(db: impl PgExecutor<'_>) -> Result<()> {
    sqlx::query!("UPDATE signing_keys SET current = false WHERE current")
        .execute(db)
        .await?;
    Ok(())
}

/// A new current key.
pub async fn insert_current(
    db: impl PgExecutor<'_>,
    id: &str,
    seed_hex: &str,
    now: &str,
) -> Result<()> {
    sqlx::query!(
        "INSERT INTO signing_keys (id, seed_hex, created_at, current) VALUES ($1, $2, $3, true)",
        id,
        seed_hex,
        now
    )
    .execute(db)
    .await?;
    Ok(())
}

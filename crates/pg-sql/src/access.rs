//! Keys, sessions and the audit trail.

use crate::{PgExecutor, Result};

#[derive(Debug)]
pub struct KeyRow {
    pub id: String,
    pub token_sha256: String,
    pub token_prefix: String,
    pub role: String,
    pub unit_serial: Option<String>,
    pub name: String,
    pub created_by: String,
    pub created_at: String,
    pub revoked_at: Option<String>,
    pub revoked_by: Option<String>,
}

#[derive(Debug)]
pub struct AuditRow {
    pub id: i64,
    pub at: String,
    pub actor: String,
    pub action: String,
    pub unit_serial: Option<String>,
    pub version: Option<i64>,
    pub work_order: Option<String>,
    pub reason: Option<String>,
}

#[derive(Debug)]
pub struct SessionRow {
    pub key_id: String,
    pub csrf_token: String,
    pub expires_at: String,
}

macro_rules! select_keys {
    ($rest:literal $(, $arg:expr)* $(,)?) => {
        sqlx::query_as!(
            KeyRow,
            "SELECT id, token_sha256, token_prefix, role, unit_serial, name, created_by, created_at, revoked_at, revoked_by FROM api_keys "
                + $rest
            $(, $arg)*
        )
    };
}

/// A page of the audit trail, newest first, below event id `before`; of one unit with
/// `Some(serial)`.
pub async fn audit_page(
    db: impl PgExecutor<'_>,
    unit_serial: Option<&str>,
    before: Option<i64>,
    limit: i64,
) -> Result<Vec<AuditRow>> {
    sqlx::query_as!(
        AuditRow,
        "SELECT id, at, actor, action, unit_serial, version, work_order, reason FROM audit_events \
         WHERE ($1::text IS NULL OR unit_serial = $1) AND ($2::bigint IS NULL OR id < $2) ORDER BY id DESC LIMIT $3",
        unit_serial,
        before,
        limit
    )
    .fetch_all(db)
    .await
}

/// A key's columns as its creation writes them.
pub struct NewKeyRow<'a> {
    pub id: &'a str,
    pub token_sha256: &'a str,
    pub token_prefix: &'a str,
    pub role: &'a str,
    pub unit_serial: Option<&'a str>,
    pub name: &'a str,
    pub created_by: &'a str,
    pub created_at: &'a str,
}

pub async fn insert_key(db: impl PgExecutor<'_>, k: &NewKeyRow<'_>) -> Result<()> {
    sqlx::query!(
        "INSERT INTO api_keys (id, token_sha256, token_prefix, role, unit_serial, name, created_by, created_at) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        k.id,
        k.token_sha256,
        k.token_prefix,
        k.role,
        k.unit_serial,
        k.name,
        k.created_by,
        k.created_at
    )
    .execute(db)
    .await?;
    Ok(())
}

/// Every key, oldest first.
pub async fn keys(db: impl PgExecutor<'_>) -> Result<Vec<KeyRow>> {
    select_keys!("ORDER BY created_at, id").fetch_all(db).await
}

/// A page of keys, oldest first, after (`created_at`, `id`).
pub async fn keys_page(
    db: impl PgExecutor<'_>,
    after: (Option<&str>, Option<&str>),
    limit: i64,
) -> Result<Vec<KeyRow>> {
    select_keys!(
        "WHERE $1::text IS NULL OR (created_at, id) > ($1, $2) ORDER BY created_at, id LIMIT $3",
        after.0,
        after.1,
        limit
    )
    .fetch_all(db)
    .await
}

pub async fn key(db: impl PgExecutor<'_>, id: &str) -> Result<Option<KeyRow>> {
    select_keys!("WHERE id = $1", id).fetch_optional(db).await
}

pub async fn key_by_token(db: impl PgExecutor<'_>, token_sha256: &str) -> Result<Option<KeyRow>> {
    select_keys!("WHERE token_sha256 = $1", token_sha256)
        .fetch_optional(db)
        .await
}

/// A key's role and whether it is active.
pub async fn key_standing(db: impl PgExecutor<'_>, id: &str) -> Result<Option<(String, bool)>> {
    let row = sqlx::query!(
        r#"SELECT role, revoked_at IS NULL AS "active!" FROM api_keys WHERE id = $1"#,
        id
    )
    .fetch_optional(db)
    .await?;
    Ok(row.map(|r| (r.role, r.active)))
}

pub async fn active_admins(db: impl PgExecutor<'_>) -> Result<i64> {
    sqlx::query_scalar!(
        r#"SELECT COUNT(*) AS "n!" FROM api_keys WHERE role = 'admin' AND revoked_at IS NULL"#
    )
    .fetch_one(db)
    .await
}

/// The key revoked, if active: rows changed.
pub async fn revoke_key(db: impl PgExecutor<'_>, id: &str, by: &str, at: &str) -> Result<u64> {
    let r = sqlx::query!(
        "UPDATE api_keys SET revoked_at = $1, revoked_by = $2 WHERE id = $3 AND revoked_at IS NULL",
        at,
        by,
        id
    )
    .execute(db)
    .await?;
    Ok(r.rows_affected())
}

pub async fn delete_sessions_of(db: impl PgExecutor<'_>, key_id: &str) -> Result<()> {
    sqlx::query!("DELETE FROM sessions WHERE key_id = $1", key_id)
        .execute(db)
        .await?;
    Ok(())
}

pub async fn delete_expired_sessions(db: impl PgExecutor<'_>, now: &str) -> Result<()> {
    sqlx::query!("DELETE FROM sessions WHERE expires_at < $1", now)
        .execute(db)
        .await?;
    Ok(())
}

/// A session's columns as its start writes them.
pub struct NewSessionRow<'a> {
    pub token_sha256: &'a str,
    pub key_id: &'a str,
    pub csrf_token: &'a str,
    pub created_at: &'a str,
    pub expires_at: &'a str,
}

pub async fn insert_session(db: impl PgExecutor<'_>, s: &NewSessionRow<'_>) -> Result<()> {
    sqlx::query!(
        "INSERT INTO sessions (token_sha256, key_id, csrf_token, created_at, expires_at) VALUES ($1, $2, $3, $4, $5)",
        s.token_sha256,
        s.key_id,
        s.csrf_token,
        s.created_at,
        s.expires_at
    )
    .execute(db)
    .await?;
    Ok(())
}

pub async fn session(db: impl PgExecutor<'_>, token_sha256: &str) -> Result<Option<SessionRow>> {
    sqlx::query_as!(
        SessionRow,
        "SELECT key_id, csrf_token, expires_at FROM sessions WHERE token_sha256 = $1",
        token_sha256
    )
    .fetch_optional(db)
    .await
}

pub async fn delete_session(db: impl PgExecutor<'_>, token_sha256: &str) -> Result<()> {
    sqlx::query!("DELETE FROM sessions WHERE token_sha256 = $1", token_sha256)
        .execute(db)
        .await?;
    Ok(())
}

//! Keys, sessions and the audit trail in PostgreSQL.

use super::*;

#[async_trait]
impl AccessStore for PgStore {
    async fn audit_events(
        &self,
        unit_serial: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<AuditEvent>> {
        Ok(sqlx::query_as(
            "SELECT id, at, actor, action, unit_serial, version, work_order, reason FROM audit_events \
             WHERE ($1::text IS NULL OR unit_serial = $1) AND ($2::bigint IS NULL OR id < $2) ORDER BY id DESC LIMIT $3",
        )
        .bind(unit_serial)
        .bind(before)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    async fn create_key(&self, k: &ApiKey) -> StoreResult<()> {
        let mut tx = self.begin_write().await?;
        sqlx::query(
            "INSERT INTO api_keys (id, token_sha256, token_prefix, role, unit_serial, name, created_by, created_at) \
             VALUES ($1, $2, $3, $4, $5, $6, $7, $8)",
        )
        .bind(&k.id)
        .bind(&k.token_sha256)
        .bind(&k.token_prefix)
        .bind(k.role)
        .bind(&k.unit_serial)
        .bind(&k.name)
        .bind(&k.created_by)
        .bind(k.created_at)
        .execute(&mut *tx)
        .await
        .map_err(|e| conflict_if_unique(e, || "a key with this token or id exists".into()))?;
        let reason = k.created_reason();
        audit(
            &mut tx,
            &Audit {
                actor: &k.created_by,
                action: AuditAction::KeyCreate,
                unit_serial: k.unit_serial.as_deref(),
                version: None,
                work_order: None,
                reason: Some(&reason),
            },
        )
        .await?;
        tx.commit().await?;
        Ok(())
    }

    async fn list_keys(&self) -> StoreResult<Vec<ApiKey>> {
        Ok(
            sqlx::query_as(concat!(select_keys!(), "ORDER BY created_at, id"))
                .fetch_all(&self.pool)
                .await?,
        )
    }

    async fn list_keys_page(
        &self,
        after: Option<(Timestamp, String)>,
        limit: i64,
    ) -> StoreResult<Vec<ApiKey>> {
        let (at, id) = after.unzip();
        Ok(sqlx::query_as(concat!(
            select_keys!(),
            "WHERE $1::text IS NULL OR (created_at, id) > ($1, $2) ORDER BY created_at, id LIMIT $3"
        ))
        .bind(at)
        .bind(id)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    async fn get_key(&self, id: &str) -> StoreResult<Option<ApiKey>> {
        Ok(sqlx::query_as(concat!(select_keys!(), "WHERE id = $1"))
            .bind(id)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn find_key(&self, token_sha256: &str) -> StoreResult<Option<ApiKey>> {
        Ok(
            sqlx::query_as(concat!(select_keys!(), "WHERE token_sha256 = $1"))
                .bind(token_sha256)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    async fn revoke_key(&self, id: &str, by: &str) -> StoreResult<ApiKey> {
        let now = Timestamp::now();
        // Under the write lock from the first read: two admins revoking each other at once
        // are serialised, and the second sees the first's revoke.
        let mut tx = self.begin_write().await?;
        let (role, active): (Role, bool) =
            sqlx::query_as("SELECT role, revoked_at IS NULL FROM api_keys WHERE id = $1")
                .bind(id)
                .fetch_optional(&mut *tx)
                .await?
                .ok_or_else(|| StoreError::NotFound(format!("no key `{id}`")))?;
        if role == Role::Admin && active {
            let admins: i64 = sqlx::query_scalar(
                "SELECT COUNT(*) FROM api_keys WHERE role = 'admin' AND revoked_at IS NULL",
            )
            .fetch_one(&mut *tx)
            .await?;
            if admins <= 1 {
                return Err(StoreError::Conflict(
                    "this is the last active admin key; create another admin key first".into(),
                ));
            }
        }
        let n = sqlx::query(
            "UPDATE api_keys SET revoked_at = $1, revoked_by = $2 WHERE id = $3 AND revoked_at IS NULL",
        )
        .bind(now)
        .bind(by)
        .bind(id)
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let k: ApiKey = sqlx::query_as(concat!(select_keys!(), "WHERE id = $1"))
            .bind(id)
            .fetch_optional(&mut *tx)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("no key `{id}`")))?;
        if n == 1 {
            sqlx::query("DELETE FROM sessions WHERE key_id = $1")
                .bind(id)
                .execute(&mut *tx)
                .await?;
            let reason = k.revoked_reason();
            audit(
                &mut tx,
                &Audit {
                    actor: by,
                    action: AuditAction::KeyRevoke,
                    unit_serial: k.unit_serial.as_deref(),
                    version: None,
                    work_order: None,
                    reason: Some(&reason),
                },
            )
            .await?;
        }
        tx.commit().await?;
        Ok(k)
    }

    async fn create_session(
        &self,
        token_sha256: &str,
        key_id: &str,
        csrf_token: &str,
        expires_at: Timestamp,
    ) -> StoreResult<()> {
        let now = Timestamp::now();
        let mut tx = self.begin_write().await?;
        // Expired sessions are swept whenever a new one starts.
        sqlx::query("DELETE FROM sessions WHERE expires_at < $1")
            .bind(now)
            .execute(&mut *tx)
            .await?;
        sqlx::query(
            "INSERT INTO sessions (token_sha256, key_id, csrf_token, created_at, expires_at) VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(token_sha256)
        .bind(key_id)
        .bind(csrf_token)
        .bind(now)
        .bind(expires_at)
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    async fn get_session(&self, token_sha256: &str) -> StoreResult<Option<Session>> {
        Ok(sqlx::query_as(
            "SELECT key_id, csrf_token, expires_at FROM sessions WHERE token_sha256 = $1",
        )
        .bind(token_sha256)
        .fetch_optional(&self.pool)
        .await?)
    }

    async fn delete_session(&self, token_sha256: &str) -> StoreResult<()> {
        sqlx::query("DELETE FROM sessions WHERE token_sha256 = $1")
            .bind(token_sha256)
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}

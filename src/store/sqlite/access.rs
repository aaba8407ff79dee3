//! Keys, sessions and the audit trail in SQLite.

use super::*;

#[async_trait]
impl AccessStore for SqliteStore {
    async fn audit_events(
        &self,
        unit_serial: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<AuditEvent>> {
        Ok(sqlx::query_as!(
            AuditEvent,
            "SELECT id, at AS \"at: _\", actor, action AS \"action: _\", unit_serial, version, work_order, reason FROM audit_events \
             WHERE (?1 IS NULL OR unit_serial = ?1) AND (?2 IS NULL OR id < ?2) ORDER BY id DESC LIMIT ?3",
            unit_serial,
            before,
            limit
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn create_key(&self, k: &ApiKey) -> StoreResult<()> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        sqlx::query!(
            "INSERT INTO api_keys (id, token_sha256, token_prefix, role, unit_serial, name, created_by, created_at) \
             VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            k.id,
            k.token_sha256,
            k.token_prefix,
            k.role,
            k.unit_serial,
            k.name,
            k.created_by,
            k.created_at
        )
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
        Ok(select_keys!("ORDER BY created_at, id")
            .fetch_all(&self.pool)
            .await?)
    }

    async fn list_keys_page(
        &self,
        after: Option<(Timestamp, String)>,
        limit: i64,
    ) -> StoreResult<Vec<ApiKey>> {
        let (at, id) = after.unzip();
        Ok(select_keys!(
            "WHERE ?1 IS NULL OR (created_at, id) > (?1, ?2) ORDER BY created_at, id LIMIT ?3",
            at,
            id,
            limit
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn get_key(&self, id: &str) -> StoreResult<Option<ApiKey>> {
        Ok(select_keys!("WHERE id = ?", id)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn find_key(&self, token_sha256: &str) -> StoreResult<Option<ApiKey>> {
        Ok(select_keys!("WHERE token_sha256 = ?", token_sha256)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn revoke_key(&self, id: &str, by: &str) -> StoreResult<ApiKey> {
        let now = Timestamp::now();
        // IMMEDIATE: the write lock from the first read, so that two admins revoking each
        // other at once are serialised and the second sees the first's revoke.
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let target = sqlx::query!(
            "SELECT role AS \"role: Role\", revoked_at IS NULL AS \"active!: bool\" FROM api_keys WHERE id = ?",
            id
        )
        .fetch_optional(&mut *tx)
        .await?
        .ok_or_else(|| StoreError::NotFound(format!("no key `{id}`")))?;
        if target.role == Role::Admin && target.active {
            let admins = sqlx::query_scalar!(
                "SELECT COUNT(*) AS \"n!: i64\" FROM api_keys WHERE role = 'admin' AND revoked_at IS NULL"
            )
            .fetch_one(&mut *tx)
            .await?;
            if admins <= 1 {
                return Err(StoreError::Conflict(
                    "this is the last active admin key; create another admin key first".into(),
                ));
            }
        }
        let n = sqlx::query!(
            "UPDATE api_keys SET revoked_at = ?, revoked_by = ? WHERE id = ? AND revoked_at IS NULL",
            now,
            by,
            id
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        let k = select_keys!("WHERE id = ?", id)
            .fetch_optional(&mut *tx)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("no key `{id}`")))?;
        if n == 1 {
            sqlx::query!("DELETE FROM sessions WHERE key_id = ?", id)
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
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        // Expired sessions are swept whenever a new one starts.
        sqlx::query!("DELETE FROM sessions WHERE expires_at < ?", now)
            .execute(&mut *tx)
            .await?;
        sqlx::query!(
            "INSERT INTO sessions (token_sha256, key_id, csrf_token, created_at, expires_at) VALUES (?, ?, ?, ?, ?)",
            token_sha256,
            key_id,
            csrf_token,
            now,
            expires_at
        )
        .execute(&mut *tx)
        .await?;
        tx.commit().await?;
        Ok(())
    }

    async fn get_session(&self, token_sha256: &str) -> StoreResult<Option<Session>> {
        Ok(sqlx::query_as!(
            Session,
            "SELECT key_id, csrf_token, expires_at AS \"expires_at: _\" FROM sessions WHERE token_sha256 = ?",
            token_sha256
        )
        .fetch_optional(&self.pool)
        .await?)
    }

    async fn delete_session(&self, token_sha256: &str) -> StoreResult<()> {
        sqlx::query!("DELETE FROM sessions WHERE token_sha256 = ?", token_sha256)
            .execute(&self.pool)
            .await?;
        Ok(())
    }
}

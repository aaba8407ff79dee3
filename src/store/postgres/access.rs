//! Keys, sessions and the audit trail in PostgreSQL.

use super::*;
use crate::store::text_column::read;

#[async_trait]
impl AccessStore for PgStore {
    async fn audit_events(
        &self,
        unit_serial: Option<&str>,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<AuditEvent>> {
        pg::access::audit_page(&self.pool, unit_serial, before, limit)
            .await?
            .into_iter()
            .map(rows::audit_event)
            .collect()
    }

    async fn create_key(&self, k: &ApiKey) -> StoreResult<()> {
        let created_at = k.created_at.stored();
        let row = pg::access::NewKeyRow {
            id: &k.id,
            token_sha256: &k.token_sha256,
            token_prefix: &k.token_prefix,
            role: k.role.as_str(),
            unit_serial: k.unit_serial.as_deref(),
            name: &k.name,
            created_by: &k.created_by,
            created_at: &created_at,
        };
        let mut tx = self.begin_write().await?;
        pg::access::insert_key(&mut *tx, &row)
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
        rows::keys(pg::access::keys(&self.pool).await?)
    }

    async fn list_keys_page(
        &self,
        after: Option<(Timestamp, String)>,
        limit: i64,
    ) -> StoreResult<Vec<ApiKey>> {
        let (at, id) = after.map(|(t, id)| (t.stored(), id)).unzip();
        rows::keys(pg::access::keys_page(&self.pool, (at.as_deref(), id.as_deref()), limit).await?)
    }

    async fn get_key(&self, id: &str) -> StoreResult<Option<ApiKey>> {
        pg::access::key(&self.pool, id)
            .await?
            .map(rows::key)
            .transpose()
    }

    async fn find_key(&self, token_sha256: &str) -> StoreResult<Option<ApiKey>> {
        pg::access::key_by_token(&self.pool, token_sha256)
            .await?
            .map(rows::key)
            .transpose()
    }

    async fn revoke_key(&self, id: &str, by: &str) -> StoreResult<ApiKey> {
        let now = Timestamp::now();
        // Under the write lock from the first read: two admins revoking each other at once
        // are serialised, and the second sees the first's revoke.
        let mut tx = self.begin_write().await?;
        let (role, active) = pg::access::key_standing(&mut *tx, id)
            .await?
            .ok_or_else(|| StoreError::NotFound(format!("no key `{id}`")))?;
        if read::<Role>("key role", &role)? == Role::Admin && active {
            let admins = pg::access::active_admins(&mut *tx).await?;
            if admins <= 1 {
                return Err(StoreError::Conflict(
                    "this is the last active admin key; create another admin key first".into(),
                ));
            }
        }
        let n = pg::access::revoke_key(&mut *tx, id, by, &now.stored()).await?;
        let k = pg::access::key(&mut *tx, id)
            .await?
            .map(rows::key)
            .transpose()?
            .ok_or_else(|| StoreError::NotFound(format!("no key `{id}`")))?;
        if n == 1 {
            pg::access::delete_sessions_of(&mut *tx, id).await?;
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
        let (now, expires_at) = (Timestamp::now().stored(), expires_at.stored());
        let row = pg::access::NewSessionRow {
            token_sha256,
            key_id,
            csrf_token,
            created_at: &now,
            expires_at: &expires_at,
        };
        let mut tx = self.begin_write().await?;
        // Expired sessions are swept whenever a new one starts.
        pg::access::delete_expired_sessions(&mut *tx, &now).await?;
        pg::access::insert_session(&mut *tx, &row).await?;
        tx.commit().await?;
        Ok(())
    }

    async fn get_session(&self, token_sha256: &str) -> StoreResult<Option<Session>> {
        pg::access::session(&self.pool, token_sha256)
            .await?
            .map(rows::session)
            .transpose()
    }

    async fn delete_session(&self, token_sha256: &str) -> StoreResult<()> {
        Ok(pg::access::delete_session(&self.pool, token_sha256).await?)
    }
}

//! Compensation sets in SQLite; every change audited in its own transaction.

use super::*;

#[async_trait]
impl CompensationStore for SqliteStore {
    async fn propose_compensation(&self, c: &NewCompensation) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(c.unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let next = sqlx::query!(
            "SELECT COALESCE(MAX(version), 0) + 1 AS v FROM compensation_sets WHERE unit_id = ?",
            c.unit_id
        )
        .fetch_one(&mut *tx)
        .await?
        .v;
        let hash = compensation_sha256(&serial, next, &c.gyro_deg_h, &c.accel_ug);
        sqlx::query!(
            "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
             accel_x_ug, accel_y_ug, accel_z_ug, source, method, source_flight_id, content_sha256, proposed_by, proposed_at, note) \
             VALUES (?, ?, 'proposed', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            c.unit_id,
            next,
            c.gyro_deg_h[0],
            c.gyro_deg_h[1],
            c.gyro_deg_h[2],
            c.accel_ug[0],
            c.accel_ug[1],
            c.accel_ug[2],
            c.source,
            c.method,
            c.source_flight_id,
            hash,
            c.proposed_by,
            now,
            c.note
        )
        .execute(&mut *tx)
        .await?;
        if c.source == SetSource::Fused {
            // The filter's newest state replaces its older ones — but never a person's
            // proposal, nor one somebody asked to publish (it waits for its approver).
            sqlx::query!(
                "UPDATE compensation_sets SET status = 'superseded', superseded_by = ?1 \
                 WHERE unit_id = ?2 AND status = 'proposed' AND source = 'fused' AND approval_requested_at IS NULL AND version < ?1",
                next,
                c.unit_id
            )
            .execute(&mut *tx)
            .await?;
        }
        let reason = c.audit_reason();
        audit(
            &mut tx,
            &Audit {
                actor: &c.proposed_by,
                action: AuditAction::Propose,
                unit_serial: Some(serial.as_str()),
                version: Some(next),
                work_order: None,
                reason: Some(&reason),
            },
        )
        .await?;
        tx.commit().await?;
        self.written(c.unit_id, next, "proposal").await
    }

    async fn publish_compensation(
        &self,
        unit_id: i64,
        version: i64,
        p: &Publication<'_>,
    ) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        require_publishable(&mut tx, unit_id, version).await?;
        sqlx::query!(
            "UPDATE compensation_sets SET status = 'retired' WHERE unit_id = ? AND status = 'published'",
            unit_id
        )
        .execute(&mut *tx)
        .await?;
        supersede_older_proposals(&mut tx, unit_id, version).await?;
        let (approver_name, approver_id) = p.approved_by.map(|a| (a.name, a.id)).unzip();
        // The four-eyes rule once more inside the transaction: an approver is never the
        // person who asked (compared by identity; by name for a request older than ids).
        let done = sqlx::query!(
            "UPDATE compensation_sets SET status = 'published', published_by = ?1, published_at = ?2, work_order = ?3, approved_by = ?4, approved_by_id = ?5, as_found_json = ?8 \
             WHERE unit_id = ?6 AND version = ?7 \
               AND (?5 IS NULL OR (approval_requested_by_id IS NOT NULL AND approval_requested_by_id <> ?5) \
                    OR (approval_requested_by_id IS NULL AND approval_requested_by IS NOT ?4))",
            p.by,
            now,
            p.work_order,
            approver_name,
            approver_id,
            unit_id,
            version,
            p.as_found_json
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if done == 0 {
            return Err(StoreError::Conflict(format!(
                "version {version} was requested by its approver: a second person must approve it"
            )));
        }
        if let Some(approver) = approver_name {
            let reason = format!("second person for the publish requested by {}", p.by);
            audit(
                &mut tx,
                &Audit {
                    actor: approver,
                    action: AuditAction::Approve,
                    unit_serial: Some(serial.as_str()),
                    version: Some(version),
                    work_order: Some(p.work_order.as_str()),
                    reason: Some(&reason),
                },
            )
            .await?;
        }
        audit(
            &mut tx,
            &Audit {
                actor: p.by,
                action: AuditAction::Publish,
                unit_serial: Some(serial.as_str()),
                version: Some(version),
                work_order: Some(p.work_order.as_str()),
                reason: None,
            },
        )
        .await?;
        tx.commit().await?;
        self.written(unit_id, version, "published set").await
    }

    async fn last_approved(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>> {
        let row = select_sets!(
            "WHERE c.unit_id = ? AND c.approved_by IS NOT NULL AND c.status IN ('published', 'retired') ORDER BY c.version DESC LIMIT 1",
            unit_id
        )
        .fetch_optional(&mut *self.pool.acquire().await?)
        .await?;
        Ok(row.map(CompensationSet::from))
    }

    async fn request_approval(
        &self,
        unit_id: i64,
        version: i64,
        by: Person<'_>,
        work_order: &WorkOrder,
        reason: &str,
    ) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        require_publishable(&mut tx, unit_id, version).await?;
        let done = sqlx::query!(
            "UPDATE compensation_sets SET approval_requested_by = ?, approval_requested_by_id = ?, approval_requested_at = ?, approval_work_order = ? \
             WHERE unit_id = ? AND version = ? AND status = 'proposed'",
            by.name,
            by.id,
            now,
            work_order,
            unit_id,
            version
        )
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if done == 0 {
            return Err(StoreError::Conflict(format!(
                "version {version} is not a proposal that can be published"
            )));
        }
        audit(
            &mut tx,
            &Audit {
                actor: by.name,
                action: AuditAction::RequestApproval,
                unit_serial: Some(serial.as_str()),
                version: Some(version),
                work_order: Some(work_order.as_str()),
                reason: Some(reason),
            },
        )
        .await?;
        tx.commit().await?;
        self.written(unit_id, version, "proposal").await
    }

    async fn set_gates(&self, unit_id: i64, version: i64, gates_json: &str) -> StoreResult<()> {
        sqlx::query!(
            "UPDATE compensation_sets SET gates_json = ? WHERE unit_id = ? AND version = ?",
            gates_json,
            unit_id,
            version
        )
        .execute(&self.pool)
        .await?;
        Ok(())
    }

    async fn revoke_compensation(
        &self,
        unit_id: i64,
        version: i64,
        by: &str,
        work_order: &WorkOrder,
        reason: &str,
        as_found_json: Option<&str>,
    ) -> StoreResult<CompensationSet> {
        let (serial, now, mut tx) = self
            .begin_change(
                unit_id,
                version,
                SetStatus::Published,
                "only the published set can be revoked",
            )
            .await?;
        // The previous good values: the newest set that was published before this one and
        // retired by a later publish (not revoked, and never a proposal), else zeros.
        let prev = sqlx::query!(
            "SELECT gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, accel_x_ug, accel_y_ug, accel_z_ug, version FROM compensation_sets \
             WHERE unit_id = ? AND version < ? AND status = 'retired' AND published_at IS NOT NULL ORDER BY version DESC LIMIT 1",
            unit_id,
            version
        )
        .fetch_optional(&mut *tx)
        .await?;
        let (g, a, note) = revocation(
            version,
            reason,
            prev.map(|p| {
                (
                    [p.gyro_x_deg_h, p.gyro_y_deg_h, p.gyro_z_deg_h],
                    [p.accel_x_ug, p.accel_y_ug, p.accel_z_ug],
                    p.version,
                )
            }),
        );
        let next = sqlx::query!(
            "SELECT COALESCE(MAX(version), 0) + 1 AS v FROM compensation_sets WHERE unit_id = ?",
            unit_id
        )
        .fetch_one(&mut *tx)
        .await?
        .v;
        sqlx::query!(
            "UPDATE compensation_sets SET status = 'revoked' WHERE unit_id = ? AND version = ?",
            unit_id,
            version
        )
        .execute(&mut *tx)
        .await?;
        let hash = compensation_sha256(&serial, next, &g, &a);
        let source = "revoke".to_string();
        let method = "previous-good".to_string();
        sqlx::query!(
            "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
             accel_x_ug, accel_y_ug, accel_z_ug, source, method, content_sha256, proposed_by, proposed_at, \
             published_by, published_at, work_order, note, as_found_json) \
             VALUES (?, ?, 'published', ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            unit_id,
            next,
            g[0],
            g[1],
            g[2],
            a[0],
            a[1],
            a[2],
            source,
            method,
            hash,
            by,
            now,
            by,
            now,
            work_order,
            note,
            as_found_json
        )
        .execute(&mut *tx)
        .await?;
        supersede_older_proposals(&mut tx, unit_id, next).await?;
        audit(
            &mut tx,
            &Audit {
                actor: by,
                action: AuditAction::Revoke,
                unit_serial: Some(serial.as_str()),
                version: Some(version),
                work_order: Some(work_order.as_str()),
                reason: Some(reason),
            },
        )
        .await?;
        let why = format!("previous good values after revoking version {version}");
        audit(
            &mut tx,
            &Audit {
                actor: by,
                action: AuditAction::Publish,
                unit_serial: Some(serial.as_str()),
                version: Some(next),
                work_order: Some(work_order.as_str()),
                reason: Some(&why),
            },
        )
        .await?;
        tx.commit().await?;
        self.written(unit_id, next, "revocation").await
    }

    async fn first_flight_with(
        &self,
        unit_id: i64,
        version: i64,
        published_at: Timestamp,
    ) -> StoreResult<Option<String>> {
        // Walks the unit's flights from the publish on (the (unit, started_at) index), and
        // no further than the next publish: a set never flown costs the unit's flights
        // between two publishes, not its history.
        Ok(sqlx::query_scalar!(
            "SELECT id FROM flights WHERE unit_id = ?1 AND started_at > ?2 \
             AND started_at < COALESCE((SELECT MIN(published_at) FROM compensation_sets \
                                        WHERE unit_id = ?1 AND version > ?3 AND published_at IS NOT NULL), '9999') \
             AND status = 'done' AND (compensation_version IS NULL OR compensation_version = ?3) \
             ORDER BY started_at LIMIT 1",
            unit_id,
            published_at,
            version
        )
        .fetch_optional(&self.pool)
        .await?)
    }

    async fn compensation_history(
        &self,
        unit_id: i64,
        scope: HistoryScope,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<CompensationSet>> {
        let rows = match scope {
            HistoryScope::Every => select_sets!("WHERE c.unit_id = ?1 AND (?2 IS NULL OR c.version < ?2) ORDER BY c.version DESC LIMIT ?3", unit_id, before, limit)
                .fetch_all(&self.pool)
                .await?,
            // The literal status lets SQLite use the partial index of migration 0012.
            HistoryScope::WithoutSuperseded => select_sets!("WHERE c.unit_id = ?1 AND (?2 IS NULL OR c.version < ?2) AND c.status <> 'superseded' ORDER BY c.version DESC LIMIT ?3", unit_id, before, limit)
                .fetch_all(&self.pool)
                .await?,
        };
        Ok(rows.into_iter().map(CompensationSet::from).collect())
    }

    async fn compensation_version(
        &self,
        unit_id: i64,
        version: i64,
    ) -> StoreResult<Option<CompensationSet>> {
        let row = select_sets!("WHERE c.unit_id = ? AND c.version = ?", unit_id, version)
            .fetch_optional(&self.pool)
            .await?;
        Ok(row.map(CompensationSet::from))
    }

    async fn latest_published(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>> {
        latest_published_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn all_latest_published(&self) -> StoreResult<Vec<CompensationSet>> {
        let rows = select_sets!("WHERE c.status = 'published' ORDER BY c.unit_id")
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.into_iter().map(CompensationSet::from).collect())
    }

    async fn pending_approvals(&self, unit_id: Option<i64>) -> StoreResult<Vec<(i64, i64)>> {
        pending_approvals_on(&mut *self.pool.acquire().await?, unit_id).await
    }
}

impl SqliteStore {
    /// The start of a change to version `version` of a unit's sets: the unit's serial, the
    /// change's time, and its write transaction, in which the version was found in status
    /// `wanted` (else the change is refused, `only …` saying which sets it applies to).
    async fn begin_change(
        &self,
        unit_id: i64,
        version: i64,
        wanted: SetStatus,
        only: &str,
    ) -> StoreResult<(Serial, Timestamp, sqlx::Transaction<'_, sqlx::Sqlite>)> {
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        require_status(&mut tx, unit_id, version, wanted, only).await?;
        Ok((serial, now, tx))
    }

    /// Version `version` as a change just wrote it (read back after its commit).
    async fn written(
        &self,
        unit_id: i64,
        version: i64,
        what: &str,
    ) -> StoreResult<CompensationSet> {
        self.compensation_version(unit_id, version)
            .await?
            .ok_or_else(|| StoreError::Corrupt(format!("{what} vanished")))
    }
}

/// Inside a change's transaction: version `version` of the unit's sets exists and is in
/// status `wanted`, or the change is refused (`only …` says which sets it applies to).
async fn require_status(
    tx: &mut sqlx::SqliteConnection,
    unit_id: i64,
    version: i64,
    wanted: SetStatus,
    only: &str,
) -> StoreResult<()> {
    let status = sqlx::query_scalar!(
        "SELECT status AS \"status: SetStatus\" FROM compensation_sets WHERE unit_id = ? AND version = ?",
        unit_id,
        version
    )
    .fetch_optional(&mut *tx)
    .await?
    .ok_or_else(|| StoreError::NotFound(format!("compensation version {version}")))?;
    if status != wanted {
        return Err(StoreError::Conflict(format!(
            "version {version} is {status}, {only}"
        )));
    }
    Ok(())
}

/// Inside a publish's (or a publish request's) transaction: version `version` is a proposal
/// that can still be published — not superseded, not already published, retired or revoked,
/// and not older than the newest version ever published — or the change is refused with a
/// conflict naming the newer version.
async fn require_publishable(
    tx: &mut sqlx::SqliteConnection,
    unit_id: i64,
    version: i64,
) -> StoreResult<()> {
    let set = sqlx::query!(
        "SELECT status AS \"status: SetStatus\", superseded_by FROM compensation_sets WHERE unit_id = ? AND version = ?",
        unit_id,
        version
    )
    .fetch_optional(&mut *tx)
    .await?
    .ok_or_else(|| StoreError::NotFound(format!("compensation version {version}")))?;
    let newest = sqlx::query!(
        "SELECT COALESCE(MAX(version), 0) AS v FROM compensation_sets WHERE unit_id = ? AND published_at IS NOT NULL",
        unit_id
    )
    .fetch_one(&mut *tx)
    .await?
    .v;
    publishable(version, set.status, set.superseded_by, newest)
}

/// Inside a publish's transaction: every proposal older than the version now published can
/// never be published (versions only grow), so it is superseded by it — waiting approvals too.
async fn supersede_older_proposals(
    tx: &mut sqlx::SqliteConnection,
    unit_id: i64,
    published: i64,
) -> StoreResult<()> {
    sqlx::query!(
        "UPDATE compensation_sets SET status = 'superseded', superseded_by = ?1 \
         WHERE unit_id = ?2 AND status = 'proposed' AND version < ?1",
        published,
        unit_id
    )
    .execute(&mut *tx)
    .await?;
    Ok(())
}

pub(super) async fn latest_published_on(
    c: &mut sqlx::SqliteConnection,
    unit_id: i64,
) -> StoreResult<Option<CompensationSet>> {
    let row = select_sets!(
        "WHERE c.unit_id = ? AND c.status = 'published' ORDER BY c.version DESC LIMIT 1",
        unit_id
    )
    .fetch_optional(&mut *c)
    .await?;
    Ok(row.map(CompensationSet::from))
}

pub(super) async fn pending_approvals_on(
    c: &mut sqlx::SqliteConnection,
    unit_id: Option<i64>,
) -> StoreResult<Vec<(i64, i64)>> {
    // Two statements, not `?1 IS NULL OR …`: one unit's count must use the (unit, version)
    // index, not scan every set.
    let q = match unit_id {
        Some(id) => sqlx::query_as(
            "SELECT unit_id, COUNT(*) FROM compensation_sets WHERE unit_id = ? AND status = 'proposed' \
             AND approval_requested_at IS NOT NULL AND approved_by IS NULL GROUP BY unit_id",
        )
        .bind(id),
        None => sqlx::query_as(
            "SELECT unit_id, COUNT(*) FROM compensation_sets WHERE status = 'proposed' \
             AND approval_requested_at IS NOT NULL AND approved_by IS NULL GROUP BY unit_id",
        ),
    };
    Ok(q.fetch_all(&mut *c).await?)
}

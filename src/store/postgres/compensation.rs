//! Compensation sets in PostgreSQL; every change audited in its own transaction.

use super::*;

#[async_trait]
impl CompensationStore for PgStore {
    async fn propose_compensation(&self, c: &NewCompensation) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(c.unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.begin_write().await?;
        let next = next_version(&mut tx, c.unit_id).await?;
        let hash = compensation_sha256(&serial, next, &c.gyro_deg_h, &c.accel_ug);
        sqlx::query(
            "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
             accel_x_ug, accel_y_ug, accel_z_ug, source, method, source_flight_id, content_sha256, proposed_by, proposed_at, note) \
             VALUES ($1, $2, 'proposed', $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15)",
        )
        .bind(c.unit_id)
        .bind(next)
        .bind(c.gyro_deg_h[0])
        .bind(c.gyro_deg_h[1])
        .bind(c.gyro_deg_h[2])
        .bind(c.accel_ug[0])
        .bind(c.accel_ug[1])
        .bind(c.accel_ug[2])
        .bind(c.source)
        .bind(&c.method)
        .bind(&c.source_flight_id)
        .bind(&hash)
        .bind(&c.proposed_by)
        .bind(now)
        .bind(&c.note)
        .execute(&mut *tx)
        .await?;
        if c.source == SetSource::Fused {
            // The filter's newest state replaces its older ones — but never a person's
            // proposal, nor one somebody asked to publish (it waits for its approver).
            sqlx::query(
                "UPDATE compensation_sets SET status = 'superseded', superseded_by = $1 \
                 WHERE unit_id = $2 AND status = 'proposed' AND source = 'fused' AND approval_requested_at IS NULL AND version < $1",
            )
            .bind(next)
            .bind(c.unit_id)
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
        let mut tx = self.begin_write().await?;
        require_publishable(&mut tx, unit_id, version).await?;
        sqlx::query(
            "UPDATE compensation_sets SET status = 'retired' WHERE unit_id = $1 AND status = 'published'",
        )
        .bind(unit_id)
        .execute(&mut *tx)
        .await?;
        supersede_older_proposals(&mut tx, unit_id, version).await?;
        let (approver_name, approver_id) = p.approved_by.map(|a| (a.name, a.id)).unzip();
        // The four-eyes rule once more inside the transaction: an approver is never the
        // person who asked (compared by identity; by name for a request older than ids).
        let done = sqlx::query(
            "UPDATE compensation_sets SET status = 'published', published_by = $1, published_at = $2, work_order = $3, \
             approved_by = $4, approved_by_id = $5, as_found_json = $8 \
             WHERE unit_id = $6 AND version = $7 \
               AND ($5::text IS NULL OR (approval_requested_by_id IS NOT NULL AND approval_requested_by_id <> $5) \
                    OR (approval_requested_by_id IS NULL AND approval_requested_by IS DISTINCT FROM $4))",
        )
        .bind(p.by)
        .bind(now)
        .bind(p.work_order)
        .bind(approver_name)
        .bind(approver_id)
        .bind(unit_id)
        .bind(version)
        .bind(p.as_found_json)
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
        let row: Option<CompRow> = sqlx::query_as(concat!(
            select_sets!(),
            "WHERE c.unit_id = $1 AND c.approved_by IS NOT NULL AND c.status IN ('published', 'retired') \
             ORDER BY c.version DESC LIMIT 1"
        ))
        .bind(unit_id)
        .fetch_optional(&self.pool)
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
        let mut tx = self.begin_write().await?;
        require_publishable(&mut tx, unit_id, version).await?;
        let done = sqlx::query(
            "UPDATE compensation_sets SET approval_requested_by = $1, approval_requested_by_id = $2, approval_requested_at = $3, \
             approval_work_order = $4 WHERE unit_id = $5 AND version = $6 AND status = 'proposed'",
        )
        .bind(by.name)
        .bind(by.id)
        .bind(now)
        .bind(work_order)
        .bind(unit_id)
        .bind(version)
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
        sqlx::query(
            "UPDATE compensation_sets SET gates_json = $1 WHERE unit_id = $2 AND version = $3",
        )
        .bind(gates_json)
        .bind(unit_id)
        .bind(version)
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
        let serial = self.serial_of(unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.begin_write().await?;
        require_status(
            &mut tx,
            unit_id,
            version,
            SetStatus::Published,
            "only the published set can be revoked",
        )
        .await?;
        // The previous good values: the newest set that was published before this one and
        // retired by a later publish (not revoked, and never a proposal), else zeros.
        let prev: Option<(f64, f64, f64, f64, f64, f64, i64)> = sqlx::query_as(
            "SELECT gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, accel_x_ug, accel_y_ug, accel_z_ug, version FROM compensation_sets \
             WHERE unit_id = $1 AND version < $2 AND status = 'retired' AND published_at IS NOT NULL ORDER BY version DESC LIMIT 1",
        )
        .bind(unit_id)
        .bind(version)
        .fetch_optional(&mut *tx)
        .await?;
        let (g, a, note) = revocation(
            version,
            reason,
            prev.map(|(gx, gy, gz, ax, ay, az, v)| ([gx, gy, gz], [ax, ay, az], v)),
        );
        let next = next_version(&mut tx, unit_id).await?;
        sqlx::query(
            "UPDATE compensation_sets SET status = 'revoked' WHERE unit_id = $1 AND version = $2",
        )
        .bind(unit_id)
        .bind(version)
        .execute(&mut *tx)
        .await?;
        let hash = compensation_sha256(&serial, next, &g, &a);
        sqlx::query(
            "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
             accel_x_ug, accel_y_ug, accel_z_ug, source, method, content_sha256, proposed_by, proposed_at, \
             published_by, published_at, work_order, note, as_found_json) \
             VALUES ($1, $2, 'published', $3, $4, $5, $6, $7, $8, 'revoke', 'previous-good', $9, $10, $11, $10, $11, $12, $13, $14)",
        )
        .bind(unit_id)
        .bind(next)
        .bind(g[0])
        .bind(g[1])
        .bind(g[2])
        .bind(a[0])
        .bind(a[1])
        .bind(a[2])
        .bind(&hash)
        .bind(by)
        .bind(now)
        .bind(work_order)
        .bind(&note)
        .bind(as_found_json)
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
        // The unit's flights from the publish on, no further than the next publish.
        Ok(sqlx::query_scalar(
            "SELECT id FROM flights WHERE unit_id = $1 AND started_at > $2 \
             AND started_at < COALESCE((SELECT MIN(published_at) FROM compensation_sets \
                                        WHERE unit_id = $1 AND version > $3 AND published_at IS NOT NULL), '9999') \
             AND status = 'done' AND (compensation_version IS NULL OR compensation_version = $3) \
             ORDER BY started_at LIMIT 1",
        )
        .bind(unit_id)
        .bind(published_at)
        .bind(version)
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
        let q = match scope {
            HistoryScope::Every => sqlx::query_as::<_, CompRow>(concat!(
                select_sets!(),
                "WHERE c.unit_id = $1 AND ($2::bigint IS NULL OR c.version < $2) ORDER BY c.version DESC LIMIT $3"
            )),
            // The literal status lets the planner use the partial index.
            HistoryScope::WithoutSuperseded => sqlx::query_as::<_, CompRow>(concat!(
                select_sets!(),
                "WHERE c.unit_id = $1 AND ($2::bigint IS NULL OR c.version < $2) AND c.status <> 'superseded' \
                 ORDER BY c.version DESC LIMIT $3"
            )),
        };
        let rows = q
            .bind(unit_id)
            .bind(before)
            .bind(limit)
            .fetch_all(&self.pool)
            .await?;
        Ok(rows.into_iter().map(CompensationSet::from).collect())
    }

    async fn compensation_version(
        &self,
        unit_id: i64,
        version: i64,
    ) -> StoreResult<Option<CompensationSet>> {
        let row: Option<CompRow> = sqlx::query_as(concat!(
            select_sets!(),
            "WHERE c.unit_id = $1 AND c.version = $2"
        ))
        .bind(unit_id)
        .bind(version)
        .fetch_optional(&self.pool)
        .await?;
        Ok(row.map(CompensationSet::from))
    }

    async fn latest_published(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>> {
        latest_published_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn all_latest_published(&self) -> StoreResult<Vec<CompensationSet>> {
        let rows: Vec<CompRow> = sqlx::query_as(concat!(
            select_sets!(),
            "WHERE c.status = 'published' ORDER BY c.unit_id"
        ))
        .fetch_all(&self.pool)
        .await?;
        Ok(rows.into_iter().map(CompensationSet::from).collect())
    }

    async fn pending_approvals(&self, unit_id: Option<i64>) -> StoreResult<Vec<(i64, i64)>> {
        pending_approvals_on(&mut *self.pool.acquire().await?, unit_id).await
    }
}

impl PgStore {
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

/// The unit's next version number, inside a write transaction.
async fn next_version(tx: &mut sqlx::PgConnection, unit_id: i64) -> StoreResult<i64> {
    Ok(sqlx::query_scalar(
        "SELECT COALESCE(MAX(version), 0) + 1 FROM compensation_sets WHERE unit_id = $1",
    )
    .bind(unit_id)
    .fetch_one(&mut *tx)
    .await?)
}

/// Inside a change's transaction: version `version` exists and is in status `wanted`, or the
/// change is refused (`only …` says which sets it applies to).
async fn require_status(
    tx: &mut sqlx::PgConnection,
    unit_id: i64,
    version: i64,
    wanted: SetStatus,
    only: &str,
) -> StoreResult<()> {
    let status: SetStatus = sqlx::query_scalar(
        "SELECT status FROM compensation_sets WHERE unit_id = $1 AND version = $2",
    )
    .bind(unit_id)
    .bind(version)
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
/// that can still be published, or the change is refused with a conflict saying why.
async fn require_publishable(
    tx: &mut sqlx::PgConnection,
    unit_id: i64,
    version: i64,
) -> StoreResult<()> {
    let (status, superseded_by): (SetStatus, Option<i64>) = sqlx::query_as(
        "SELECT status, superseded_by FROM compensation_sets WHERE unit_id = $1 AND version = $2",
    )
    .bind(unit_id)
    .bind(version)
    .fetch_optional(&mut *tx)
    .await?
    .ok_or_else(|| StoreError::NotFound(format!("compensation version {version}")))?;
    let newest: i64 = sqlx::query_scalar(
        "SELECT COALESCE(MAX(version), 0) FROM compensation_sets WHERE unit_id = $1 AND published_at IS NOT NULL",
    )
    .bind(unit_id)
    .fetch_one(&mut *tx)
    .await?;
    publishable(version, status, superseded_by, newest)
}

/// Inside a publish's transaction: every older proposal is superseded by the version now
/// published (versions only grow) — waiting approvals too.
async fn supersede_older_proposals(
    tx: &mut sqlx::PgConnection,
    unit_id: i64,
    published: i64,
) -> StoreResult<()> {
    sqlx::query(
        "UPDATE compensation_sets SET status = 'superseded', superseded_by = $1 \
         WHERE unit_id = $2 AND status = 'proposed' AND version < $1",
    )
    .bind(published)
    .bind(unit_id)
    .execute(&mut *tx)
    .await?;
    Ok(())
}

pub(super) async fn latest_published_on(
    c: &mut sqlx::PgConnection,
    unit_id: i64,
) -> StoreResult<Option<CompensationSet>> {
    let row: Option<CompRow> = sqlx::query_as(concat!(
        select_sets!(),
        "WHERE c.unit_id = $1 AND c.status = 'published' ORDER BY c.version DESC LIMIT 1"
    ))
    .bind(unit_id)
    .fetch_optional(&mut *c)
    .await?;
    Ok(row.map(CompensationSet::from))
}

pub(super) async fn pending_approvals_on(
    c: &mut sqlx::PgConnection,
    unit_id: Option<i64>,
) -> StoreResult<Vec<(i64, i64)>> {
    // Two statements: one unit's count must use the (unit, version) index.
    let q = match unit_id {
        Some(id) => sqlx::query_as(
            "SELECT unit_id, COUNT(*) FROM compensation_sets WHERE unit_id = $1 AND status = 'proposed' \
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

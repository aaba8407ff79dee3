//! Compensation sets in PostgreSQL; every change audited in its own transaction.

use super::*;
use crate::store::text_column::read;

#[async_trait]
impl CompensationStore for PgStore {
    async fn propose_compensation(&self, c: &NewCompensation) -> StoreResult<CompensationSet> {
        let serial = self.serial_of(c.unit_id).await?;
        let now = Timestamp::now();
        let mut tx = self.begin_write().await?;
        let next = pg::compensation::next_version(&mut *tx, c.unit_id).await?;
        let hash = compensation_sha256(&serial, next, &c.gyro_deg_h, &c.accel_ug);
        let proposed_at = now.stored();
        let row = pg::compensation::NewSetRow {
            unit_id: c.unit_id,
            version: next,
            gyro_deg_h: c.gyro_deg_h,
            accel_ug: c.accel_ug,
            source: c.source.as_str(),
            method: &c.method,
            source_flight_id: c.source_flight_id.as_deref(),
            content_sha256: &hash,
            proposed_by: &c.proposed_by,
            proposed_at: &proposed_at,
            note: c.note.as_deref(),
        };
        pg::compensation::insert_proposal(&mut *tx, &row).await?;
        if c.source == SetSource::Fused {
            // The filter's newest state replaces its older ones — but never a person's
            // proposal, nor one somebody asked to publish (it waits for its approver).
            pg::compensation::supersede_fused(&mut *tx, c.unit_id, next).await?;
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
        pg::compensation::retire_published(&mut *tx, unit_id).await?;
        supersede_older_proposals(&mut tx, unit_id, version).await?;
        let (approver_name, approver_id) = p.approved_by.map(|a| (a.name, a.id)).unzip();
        // The four-eyes rule once more inside the transaction: an approver is never the
        // person who asked (compared by identity; by name for a request older than ids).
        let at = now.stored();
        let row = pg::compensation::PublishRow {
            by: p.by,
            at: &at,
            work_order: p.work_order.as_str(),
            approver_name,
            approver_id,
            as_found_json: p.as_found_json,
        };
        let done = pg::compensation::publish(&mut *tx, unit_id, version, &row).await?;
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
        pg::compensation::last_approved(&self.pool, unit_id)
            .await?
            .map(rows::set)
            .transpose()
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
        let at = now.stored();
        let row = pg::compensation::RequestRow {
            by_name: by.name,
            by_id: by.id,
            at: &at,
            work_order: work_order.as_str(),
        };
        let done = pg::compensation::request_approval(&mut *tx, unit_id, version, &row).await?;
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
        Ok(pg::compensation::set_gates(&self.pool, unit_id, version, gates_json).await?)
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
        let prev = pg::compensation::previous_good(&mut *tx, unit_id, version).await?;
        let (g, a, note) = revocation(
            version,
            reason,
            prev.map(|p| (p.gyro_deg_h, p.accel_ug, p.version)),
        );
        let next = pg::compensation::next_version(&mut *tx, unit_id).await?;
        pg::compensation::mark_revoked(&mut *tx, unit_id, version).await?;
        let hash = compensation_sha256(&serial, next, &g, &a);
        let at = now.stored();
        let row = pg::compensation::RevertRow {
            unit_id,
            version: next,
            gyro_deg_h: g,
            accel_ug: a,
            content_sha256: &hash,
            by,
            at: &at,
            work_order: work_order.as_str(),
            note: &note,
            as_found_json,
        };
        pg::compensation::insert_revert(&mut *tx, &row).await?;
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
        Ok(pg::compensation::first_flight_with(
            &self.pool,
            unit_id,
            version,
            &published_at.stored(),
        )
        .await?)
    }

    async fn compensation_history(
        &self,
        unit_id: i64,
        scope: HistoryScope,
        before: Option<i64>,
        limit: i64,
    ) -> StoreResult<Vec<CompensationSet>> {
        let page = match scope {
            HistoryScope::Every => {
                pg::compensation::history(&self.pool, unit_id, before, limit).await?
            }
            HistoryScope::WithoutSuperseded => {
                pg::compensation::history_without_superseded(&self.pool, unit_id, before, limit)
                    .await?
            }
        };
        rows::sets(page)
    }

    async fn compensation_version(
        &self,
        unit_id: i64,
        version: i64,
    ) -> StoreResult<Option<CompensationSet>> {
        pg::compensation::version(&self.pool, unit_id, version)
            .await?
            .map(rows::set)
            .transpose()
    }

    async fn latest_published(&self, unit_id: i64) -> StoreResult<Option<CompensationSet>> {
        latest_published_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn all_latest_published(&self) -> StoreResult<Vec<CompensationSet>> {
        rows::sets(pg::compensation::all_published(&self.pool).await?)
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

/// Inside a change's transaction: version `version` exists and is in status `wanted`, or the
/// change is refused (`only …` says which sets it applies to).
async fn require_status(
    tx: &mut sqlx::PgConnection,
    unit_id: i64,
    version: i64,
    wanted: SetStatus,
    only: &str,
) -> StoreResult<()> {
    let (status, _) = set_status(tx, unit_id, version).await?;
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
    let (status, superseded_by) = set_status(tx, unit_id, version).await?;
    let newest = pg::compensation::newest_published_version(&mut *tx, unit_id).await?;
    publishable(version, status, superseded_by, newest)
}

/// Version `version`'s status and what superseded it, or `NotFound`.
async fn set_status(
    tx: &mut sqlx::PgConnection,
    unit_id: i64,
    version: i64,
) -> StoreResult<(SetStatus, Option<i64>)> {
    let (status, superseded_by) = pg::compensation::status_of(&mut *tx, unit_id, version)
        .await?
        .ok_or_else(|| StoreError::NotFound(format!("compensation version {version}")))?;
    Ok((read("set status", &status)?, superseded_by))
}

/// Inside a publish's transaction: every older proposal is superseded by the version now
/// published (versions only grow) — waiting approvals too.
async fn supersede_older_proposals(
    tx: &mut sqlx::PgConnection,
    unit_id: i64,
    published: i64,
) -> StoreResult<()> {
    Ok(pg::compensation::supersede_older(tx, unit_id, published).await?)
}

pub(super) async fn latest_published_on(
    c: &mut sqlx::PgConnection,
    unit_id: i64,
) -> StoreResult<Option<CompensationSet>> {
    pg::compensation::latest_published(c, unit_id)
        .await?
        .map(rows::set)
        .transpose()
}

pub(super) async fn pending_approvals_on(
    c: &mut sqlx::PgConnection,
    unit_id: Option<i64>,
) -> StoreResult<Vec<(i64, i64)>> {
    // Two statements: one unit's count must use the (unit, version) index.
    Ok(match unit_id {
        Some(id) => pg::compensation::pending_approvals_of(c, id).await?,
        None => pg::compensation::pending_approvals(c).await?,
    })
}

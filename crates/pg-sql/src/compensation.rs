//! Compensation sets.

use crate::{CompRow, PgExecutor, Result, select_sets};

/// A set's columns as a proposal writes them (status `proposed`).
pub struct NewSetRow<'a> {
    pub unit_id: i64,
    pub version: i64,
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
    pub source: &'a str,
    pub method: &'a str,
    pub source_flight_id: Option<&'a str>,
    pub content_sha256: &'a str,
    pub proposed_by: &'a str,
    pub proposed_at: &'a str,
    pub note: Option<&'a str>,
}

pub async fn insert_proposal(db: impl PgExecutor<'_>, c: &NewSetRow<'_>) -> Result<()> {
    sqlx::query!(
        "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
         accel_x_ug, accel_y_ug, accel_z_ug, source, method, source_flight_id, content_sha256, proposed_by, proposed_at, note) \
         VALUES ($1, $2, 'proposed', $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15)",
        c.unit_id,
        c.version,
        c.gyro_deg_h[0],
        c.gyro_deg_h[1],
        c.gyro_deg_h[2],
        c.accel_ug[0],
        c.accel_ug[1],
        c.accel_ug[2],
        c.source,
        c.method,
        c.source_flight_id,
        c.content_sha256,
        c.proposed_by,
        c.proposed_at,
        c.note
    )
    .execute(db)
    .await?;
    Ok(())
}

/// The filter's older proposals superseded by its newest, `version` — but never a person's
/// proposal, nor one somebody asked to publish (it waits for its approver).
pub async fn supersede_fused(db: impl PgExecutor<'_>, unit_id: i64, version: i64) -> Result<()> {
    sqlx::query!(
        "UPDATE compensation_sets SET status = 'superseded', superseded_by = $1 \
         WHERE unit_id = $2 AND status = 'proposed' AND source = 'fused' AND approval_requested_at IS NULL AND version < $1",
        version,
        unit_id
    )
    .execute(db)
    .await?;
    Ok(())
}

/// Every older proposal superseded by version `published` (versions only grow) — waiting
/// approvals too.
pub async fn supersede_older(db: impl PgExecutor<'_>, unit_id: i64, published: i64) -> Result<()> {
    sqlx::query!(
        "UPDATE compensation_sets SET status = 'superseded', superseded_by = $1 \
         WHERE unit_id = $2 AND status = 'proposed' AND version < $1",
        published,
        unit_id
    )
    .execute(db)
    .await?;
    Ok(())
}

/// The unit's published set retired (a publish replaces it).
pub async fn retire_published(db: impl PgExecutor<'_>, unit_id: i64) -> Result<()> {
    sqlx::query!(
        "UPDATE compensation_sets SET status = 'retired' WHERE unit_id = $1 AND status = 'published'",
        unit_id
    )
    .execute(db)
    .await?;
    Ok(())
}

/// A publish as it is written: who, when, under which work order, approved by whom.
pub struct PublishRow<'a> {
    pub by: &'a str,
    pub at: &'a str,
    pub work_order: &'a str,
    pub approver_name: Option<&'a str>,
    pub approver_id: Option<&'a str>,
    pub as_found_json: Option<&'a str>,
}

/// Version `version` published: rows changed — 0 when its approver is the person who asked
/// (the four-eyes rule once more inside the transaction: compared by identity, by name for a
/// request older than ids).
pub async fn publish(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    version: i64,
    p: &PublishRow<'_>,
) -> Result<u64> {
    let r = sqlx::query!(
        "UPDATE compensation_sets SET status = 'published', published_by = $1, published_at = $2, work_order = $3, \
         approved_by = $4, approved_by_id = $5, as_found_json = $8 \
         WHERE unit_id = $6 AND version = $7 \
           AND ($5::text IS NULL OR (approval_requested_by_id IS NOT NULL AND approval_requested_by_id <> $5) \
                OR (approval_requested_by_id IS NULL AND approval_requested_by IS DISTINCT FROM $4))",
        p.by,
        p.at,
        p.work_order,
        p.approver_name,
        p.approver_id,
        unit_id,
        version,
        p.as_found_json
    )
    .execute(db)
    .await?;
    Ok(r.rows_affected())
}

/// The newest set a second person approved that was published (now or before).
pub async fn last_approved(db: impl PgExecutor<'_>, unit_id: i64) -> Result<Option<CompRow>> {
    select_sets!(
        "WHERE c.unit_id = $1 AND c.approved_by IS NOT NULL AND c.status IN ('published', 'retired') \
         ORDER BY c.version DESC LIMIT 1",
        unit_id
    )
    .fetch_optional(db)
    .await
}

/// Who asks a second person to publish, when, and under which work order.
pub struct RequestRow<'a> {
    pub by_name: &'a str,
    pub by_id: &'a str,
    pub at: &'a str,
    pub work_order: &'a str,
}

/// The proposal marked as waiting for an approver: rows changed (0 = not a proposal).
pub async fn request_approval(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    version: i64,
    r: &RequestRow<'_>,
) -> Result<u64> {
    let done = sqlx::query!(
        "UPDATE compensation_sets SET approval_requested_by = $1, approval_requested_by_id = $2, approval_requested_at = $3, \
         approval_work_order = $4 WHERE unit_id = $5 AND version = $6 AND status = 'proposed'",
        r.by_name,
        r.by_id,
        r.at,
        r.work_order,
        unit_id,
        version
    )
    .execute(db)
    .await?;
    Ok(done.rows_affected())
}

pub async fn set_gates(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    version: i64,
    gates_json: &str,
) -> Result<()> {
    sqlx::query!(
        "UPDATE compensation_sets SET gates_json = $1 WHERE unit_id = $2 AND version = $3",
        gates_json,
        unit_id,
        version
    )
    .execute(db)
    .await?;
    Ok(())
}

/// A set's values and version.
pub struct Values {
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
    pub version: i64,
}

/// The previous good values before version `version`: the newest set published before it
/// and retired by a later publish (not revoked, and never a proposal).
pub async fn previous_good(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    version: i64,
) -> Result<Option<Values>> {
    let row = sqlx::query!(
        "SELECT gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, accel_x_ug, accel_y_ug, accel_z_ug, version FROM compensation_sets \
         WHERE unit_id = $1 AND version < $2 AND status = 'retired' AND published_at IS NOT NULL ORDER BY version DESC LIMIT 1",
        unit_id,
        version
    )
    .fetch_optional(db)
    .await?;
    Ok(row.map(|r| Values {
        gyro_deg_h: [r.gyro_x_deg_h, r.gyro_y_deg_h, r.gyro_z_deg_h],
        accel_ug: [r.accel_x_ug, r.accel_y_ug, r.accel_z_ug],
        version: r.version,
    }))
}

pub async fn mark_revoked(db: impl PgExecutor<'_>, unit_id: i64, version: i64) -> Result<()> {
    sqlx::query!(
        "UPDATE compensation_sets SET status = 'revoked' WHERE unit_id = $1 AND version = $2",
        unit_id,
        version
    )
    .execute(db)
    .await?;
    Ok(())
}

/// The set a revocation publishes: the previous good values, by whom, when, why.
pub struct RevertRow<'a> {
    pub unit_id: i64,
    pub version: i64,
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
    pub content_sha256: &'a str,
    pub by: &'a str,
    pub at: &'a str,
    pub work_order: &'a str,
    pub note: &'a str,
    pub as_found_json: Option<&'a str>,
}

pub async fn insert_revert(db: impl PgExecutor<'_>, r: &RevertRow<'_>) -> Result<()> {
    let (g, a) = (r.gyro_deg_h, r.accel_ug);
    sqlx::query!(
        "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
         accel_x_ug, accel_y_ug, accel_z_ug, source, method, content_sha256, proposed_by, proposed_at, \
         published_by, published_at, work_order, note, as_found_json) \
         VALUES ($1, $2, 'published', $3, $4, $5, $6, $7, $8, 'revoke', 'previous-good', $9, $10, $11, $10, $11, $12, $13, $14)",
        r.unit_id,
        r.version,
        g[0],
        g[1],
        g[2],
        a[0],
        a[1],
        a[2],
        r.content_sha256,
        r.by,
        r.at,
        r.work_order,
        r.note,
        r.as_found_json
    )
    .execute(db)
    .await?;
    Ok(())
}

/// The unit's first estimated flight flown with version `version`: from its publish at
/// `published_at` on, no further than the next publish.
pub async fn first_flight_with(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    version: i64,
    published_at: &str,
) -> Result<Option<String>> {
    sqlx::query_scalar!(
        "SELECT id FROM flights WHERE unit_id = $1 AND started_at > $2 \
         AND started_at < COALESCE((SELECT MIN(published_at) FROM compensation_sets \
                                    WHERE unit_id = $1 AND version > $3 AND published_at IS NOT NULL), '9999') \
         AND status = 'done' AND (compensation_version IS NULL OR compensation_version = $3) \
         ORDER BY started_at LIMIT 1",
        unit_id,
        published_at,
        version
    )
    .fetch_optional(db)
    .await
}

/// A page of the unit's sets, newest first, below version `before`.
pub async fn history(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    before: Option<i64>,
    limit: i64,
) -> Result<Vec<CompRow>> {
    select_sets!(
        "WHERE c.unit_id = $1 AND ($2::bigint IS NULL OR c.version < $2) ORDER BY c.version DESC LIMIT $3",
        unit_id,
        before,
        limit
    )
    .fetch_all(db)
    .await
}

/// As [`history`] without the superseded sets (the literal status lets the planner use the
/// partial index).
pub async fn history_without_superseded(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    before: Option<i64>,
    limit: i64,
) -> Result<Vec<CompRow>> {
    select_sets!(
        "WHERE c.unit_id = $1 AND ($2::bigint IS NULL OR c.version < $2) AND c.status <> 'superseded' \
         ORDER BY c.version DESC LIMIT $3",
        unit_id,
        before,
        limit
    )
    .fetch_all(db)
    .await
}

pub async fn version(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    version: i64,
) -> Result<Option<CompRow>> {
    select_sets!("WHERE c.unit_id = $1 AND c.version = $2", unit_id, version)
        .fetch_optional(db)
        .await
}

pub async fn latest_published(db: impl PgExecutor<'_>, unit_id: i64) -> Result<Option<CompRow>> {
    select_sets!(
        "WHERE c.unit_id = $1 AND c.status = 'published' ORDER BY c.version DESC LIMIT 1",
        unit_id
    )
    .fetch_optional(db)
    .await
}

/// Every published set, by unit.
pub async fn all_published(db: impl PgExecutor<'_>) -> Result<Vec<CompRow>> {
    select_sets!("WHERE c.status = 'published' ORDER BY c.unit_id")
        .fetch_all(db)
        .await
}

/// The number of proposals waiting for an approver: of one unit (its own statement, which
/// uses the (unit, version) index).
pub async fn pending_approvals_of(
    db: impl PgExecutor<'_>,
    unit_id: i64,
) -> Result<Vec<(i64, i64)>> {
    let rows = sqlx::query!(
        r#"SELECT unit_id, COUNT(*) AS "n!" FROM compensation_sets WHERE unit_id = $1 AND status = 'proposed' 
         AND approval_requested_at IS NOT NULL AND approved_by IS NULL GROUP BY unit_id"#,
        unit_id
    )
    .fetch_all(db)
    .await?;
    Ok(rows.into_iter().map(|r| (r.unit_id, r.n)).collect())
}

/// As [`pending_approvals_of`], of every unit.
pub async fn pending_approvals(db: impl PgExecutor<'_>) -> Result<Vec<(i64, i64)>> {
    let rows = sqlx::query!(
        r#"SELECT unit_id, COUNT(*) AS "n!" FROM compensation_sets WHERE status = 'proposed' 
         AND approval_requested_at IS NOT NULL AND approved_by IS NULL GROUP BY unit_id"#
    )
    .fetch_all(db)
    .await?;
    Ok(rows.into_iter().map(|r| (r.unit_id, r.n)).collect())
}

/// The unit's next version number (inside a write transaction).
pub async fn next_version(db: impl PgExecutor<'_>, unit_id: i64) -> Result<i64> {
    sqlx::query_scalar!(
        r#"SELECT COALESCE(MAX(version), 0) + 1 AS "v!" FROM compensation_sets WHERE unit_id = $1"#,
        unit_id
    )
    .fetch_one(db)
    .await
}

/// Version `version`'s status and what superseded it.
pub async fn status_of(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    version: i64,
) -> Result<Option<(String, Option<i64>)>> {
    let row = sqlx::query!(
        "SELECT status, superseded_by FROM compensation_sets WHERE unit_id = $1 AND version = $2",
        unit_id,
        version
    )
    .fetch_optional(db)
    .await?;
    Ok(row.map(|r| (r.status, r.superseded_by)))
}

/// The newest version ever published (0: none).
pub async fn newest_published_version(db: impl PgExecutor<'_>, unit_id: i64) -> Result<i64> {
    sqlx::query_scalar!(
        r#"SELECT COALESCE(MAX(version), 0) AS "v!" FROM compensation_sets WHERE unit_id = $1 AND published_at IS NOT NULL"#,
        unit_id
    )
    .fetch_one(db)
    .await
}

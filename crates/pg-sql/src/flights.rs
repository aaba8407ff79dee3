//! Flights, estimates, tracks and the work queue.
//!
//! Lease times are the database's clock in the stored time's fixed-width UTC form
//! (`stored_clock(secs)`, migrations/postgres/0003), so that every process reads them from one
//! clock (docs/scale-out.md §1).

use crate::{FlightRow, PgExecutor, Result, select_flights};

/// A flight's columns as its upload writes them (status `queued`, no attempt yet).
pub struct NewFlightRow<'a> {
    pub id: &'a str,
    pub unit_id: i64,
    pub aircraft_registration: Option<&'a str>,
    pub started_at: &'a str,
    pub unit_hour_meter_h: Option<f64>,
    pub compensation_version: Option<i64>,
    pub samples_sha256: &'a str,
    pub log_sha256: &'a str,
    pub log_size_bytes: i64,
    pub sample_count: i64,
    pub duration_s: f64,
    pub sample_kind: &'a str,
    pub earth_model: &'a str,
    pub overlaps_flight_id: Option<&'a str>,
    pub received_at: &'a str,
}

/// Another log of the same unit whose time span overlaps `[started_at, + duration_s)`.
pub async fn overlapping(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    samples_sha256: &str,
    (started_at, duration_s): (&str, f64),
) -> Result<Option<String>> {
    sqlx::query_scalar!(
        "SELECT id FROM flights WHERE unit_id = $1 AND samples_sha256 != $2 \
         AND started_at::timestamptz < $3::text::timestamptz + make_interval(secs => $4) \
         AND $3::text::timestamptz < started_at::timestamptz + make_interval(secs => duration_s) LIMIT 1",
        unit_id,
        samples_sha256,
        started_at,
        duration_s
    )
    .fetch_optional(db)
    .await
}

/// Inserts a queued flight: 1, or 0 when the same log of the unit is there already.
pub async fn insert_queued(db: impl PgExecutor<'_>, f: &NewFlightRow<'_>) -> Result<u64> {
    let r = sqlx::query!(
        "INSERT INTO flights (id, unit_id, aircraft_registration, started_at, unit_hour_meter_h, compensation_version, \
         samples_sha256, log_sha256, log_size_bytes, sample_count, duration_s, sample_kind, earth_model, status, \
         attempts, overlaps_flight_id, received_at, updated_at) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, 'queued', 0, $14, $15, $15) \
         ON CONFLICT (unit_id, started_at, samples_sha256) DO NOTHING",
        f.id,
        f.unit_id,
        f.aircraft_registration,
        f.started_at,
        f.unit_hour_meter_h,
        f.compensation_version,
        f.samples_sha256,
        f.log_sha256,
        f.log_size_bytes,
        f.sample_count,
        f.duration_s,
        f.sample_kind,
        f.earth_model,
        f.overlaps_flight_id,
        f.received_at
    )
    .execute(db)
    .await?;
    Ok(r.rows_affected())
}

/// The id of the unit's flight of that start and those samples.
pub async fn same_log(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    started_at: &str,
    samples_sha256: &str,
) -> Result<String> {
    sqlx::query_scalar!(
        "SELECT id FROM flights WHERE unit_id = $1 AND started_at = $2 AND samples_sha256 = $3",
        unit_id,
        started_at,
        samples_sha256
    )
    .fetch_one(db)
    .await
}

pub async fn flight(db: impl PgExecutor<'_>, id: &str) -> Result<Option<FlightRow>> {
    select_flights!("WHERE f.id = $1", id)
        .fetch_optional(db)
        .await
}

/// Those of `hashes` that some flight's log is.
pub async fn referenced_logs_among(
    db: impl PgExecutor<'_>,
    hashes: &[String],
) -> Result<Vec<String>> {
    sqlx::query_scalar!(
        "SELECT DISTINCT log_sha256 FROM flights WHERE log_sha256 = ANY($1)",
        hashes
    )
    .fetch_all(db)
    .await
}

/// A page of the unit's flights, newest first, before (`started_at`, `id`).
pub async fn flights_page(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    before: (Option<&str>, Option<&str>),
    limit: i64,
) -> Result<Vec<FlightRow>> {
    select_flights!(
        "WHERE f.unit_id = $1 AND ($2::text IS NULL OR (f.started_at, f.id) < ($2, $3)) \
         ORDER BY f.started_at DESC, f.id DESC LIMIT $4",
        unit_id,
        before.0,
        before.1,
        limit
    )
    .fetch_all(db)
    .await
}

/// The flight's estimate, in its stored form.
pub async fn estimate_form(db: impl PgExecutor<'_>, flight_id: &str) -> Result<Option<Vec<u8>>> {
    sqlx::query_scalar!("SELECT form FROM estimates WHERE flight_id = $1", flight_id)
        .fetch_optional(db)
        .await
}

/// A batch of estimates still in the legacy (JSON) form, by id after `after`.
pub async fn legacy_forms(
    db: impl PgExecutor<'_>,
    after: i64,
    batch: i64,
) -> Result<Vec<(i64, Vec<u8>)>> {
    let rows = sqlx::query!(
        "SELECT id, form FROM estimates WHERE substring(form FROM 1 FOR 1) = '\\x00'::bytea AND id > $1 ORDER BY id LIMIT $2",
        after,
        batch
    )
    .fetch_all(db)
    .await?;
    Ok(rows.into_iter().map(|r| (r.id, r.form)).collect())
}

pub async fn rewrite_form(db: impl PgExecutor<'_>, id: i64, form: &[u8]) -> Result<()> {
    sqlx::query!("UPDATE estimates SET form = $1 WHERE id = $2", form, id)
        .execute(db)
        .await?;
    Ok(())
}

/// Flights queued or being estimated.
pub async fn queue_depth(db: impl PgExecutor<'_>) -> Result<i64> {
    sqlx::query_scalar!(
        r#"SELECT COALESCE(SUM(n), 0)::bigint AS "n!" FROM flight_counts WHERE status IN ('queued', 'processing')"#
    )
    .fetch_one(db)
    .await
}

/// The number of flights in each status.
pub async fn status_counts(db: impl PgExecutor<'_>) -> Result<Vec<(String, i64)>> {
    let rows =
        sqlx::query!(r#"SELECT status, SUM(n)::bigint AS "n!" FROM flight_counts GROUP BY status"#)
            .fetch_all(db)
            .await?;
    Ok(rows.into_iter().map(|r| (r.status, r.n)).collect())
}

/// Every claim back to the queue (an embedded start: its process is the file's only worker).
pub async fn requeue_processing(db: impl PgExecutor<'_>, now: &str) -> Result<u64> {
    let r = sqlx::query!(
        "UPDATE flights SET status = 'queued', lease_token = NULL, lease_expires_at = NULL, \
         updated_at = $1 WHERE status = 'processing'",
        now
    )
    .execute(db)
    .await?;
    Ok(r.rows_affected())
}

/// Claims the oldest queued flight under lease `token` for `ttl_s` of the database's clock;
/// its id. SKIP LOCKED: a flight another worker is claiming is passed over, not waited on.
pub async fn claim_next(
    db: impl PgExecutor<'_>,
    now: &str,
    token: &str,
    ttl_s: i64,
) -> Result<Option<String>> {
    sqlx::query_scalar!(
        "UPDATE flights SET status = 'processing', updated_at = $1, lease_token = $2, \
         lease_expires_at = stored_clock($3) \
         WHERE id = (SELECT id FROM flights WHERE status = 'queued' ORDER BY received_at, id \
           LIMIT 1 FOR UPDATE SKIP LOCKED) \
         AND status = 'queued' RETURNING id",
        now,
        token,
        ttl_s
    )
    .fetch_optional(db)
    .await
}

/// Extends the lease `token` holds on the flight; false when it holds it no more.
pub async fn renew_lease(
    db: impl PgExecutor<'_>,
    flight_id: &str,
    token: &str,
    ttl_s: i64,
) -> Result<bool> {
    let r = sqlx::query!(
        "UPDATE flights SET lease_expires_at = stored_clock($3) \
         WHERE id = $1 AND lease_token = $2 AND status = 'processing'",
        flight_id,
        token,
        ttl_s
    )
    .execute(db)
    .await?;
    Ok(r.rows_affected() == 1)
}

/// What a lost worker's flights become: queued again, or failed at the `max_lost`-th loss.
pub struct LostRow<'a> {
    pub now: &'a str,
    pub max_lost: i64,
    pub problem_type: &'a str,
    pub reason: &'a str,
}

/// Expired claims back to the queue (or failed); the statuses they got.
pub async fn requeue_expired(db: impl PgExecutor<'_>, lost: &LostRow<'_>) -> Result<Vec<String>> {
    sqlx::query_scalar!(
        "UPDATE flights SET lost_leases = lost_leases + 1, lease_token = NULL, \
         lease_expires_at = NULL, updated_at = $1, \
         status = CASE WHEN lost_leases + 1 >= $2 THEN 'failed' ELSE 'queued' END, \
         problem_type = CASE WHEN lost_leases + 1 >= $2 THEN $3 ELSE problem_type END, \
         reason = CASE WHEN lost_leases + 1 >= $2 THEN $4 ELSE reason END \
         WHERE status = 'processing' AND lease_expires_at < \
         stored_clock(0) \
         RETURNING status",
        lost.now,
        lost.max_lost,
        lost.problem_type,
        lost.reason
    )
    .fetch_all(db)
    .await
}

/// Stores the flight's estimate (once: a second is ignored).
pub async fn insert_estimate(
    db: impl PgExecutor<'_>,
    flight_id: &str,
    verdict: &str,
    form: &[u8],
    now: &str,
) -> Result<()> {
    sqlx::query!(
        "INSERT INTO estimates (flight_id, verdict, form, created_at) VALUES ($1, $2, $3, $4) \
         ON CONFLICT (flight_id) DO NOTHING",
        flight_id,
        verdict,
        form,
        now
    )
    .execute(db)
    .await?;
    Ok(())
}

pub async fn upsert_track(db: impl PgExecutor<'_>, flight_id: &str, points: &[u8]) -> Result<()> {
    sqlx::query!(
        "INSERT INTO flight_tracks (flight_id, points) VALUES ($1, $2) \
         ON CONFLICT (flight_id) DO UPDATE SET points = EXCLUDED.points",
        flight_id,
        points
    )
    .execute(db)
    .await?;
    Ok(())
}

/// The flight done, if lease `token` still holds it: rows changed (0 = the lease was lost).
pub async fn mark_done(
    db: impl PgExecutor<'_>,
    flight_id: &str,
    token: &str,
    now: &str,
) -> Result<u64> {
    let r = sqlx::query!(
        "UPDATE flights SET status = 'done', problem_type = NULL, reason = NULL, updated_at = $1, \
         lease_token = NULL, lease_expires_at = NULL \
         WHERE id = $2 AND lease_token = $3 AND status = 'processing'",
        now,
        flight_id,
        token
    )
    .execute(db)
    .await?;
    Ok(r.rows_affected())
}

pub async fn track(db: impl PgExecutor<'_>, flight_id: &str) -> Result<Option<Vec<u8>>> {
    sqlx::query_scalar!(
        "SELECT points FROM flight_tracks WHERE flight_id = $1",
        flight_id
    )
    .fetch_optional(db)
    .await
}

/// Why a flight was refused.
pub struct Refusal<'a> {
    pub problem_type: &'a str,
    pub reason: &'a str,
    pub now: &'a str,
}

/// The flight rejected, if lease `token` still holds it: rows changed.
pub async fn mark_rejected(
    db: impl PgExecutor<'_>,
    flight_id: &str,
    token: &str,
    r: &Refusal<'_>,
) -> Result<u64> {
    let done = sqlx::query!(
        "UPDATE flights SET status = 'rejected', problem_type = $1, reason = $2, updated_at = $3, \
         lease_token = NULL, lease_expires_at = NULL \
         WHERE id = $4 AND lease_token = $5 AND status = 'processing'",
        r.problem_type,
        r.reason,
        r.now,
        flight_id,
        token
    )
    .execute(db)
    .await?;
    Ok(done.rows_affected())
}

/// One more failed attempt, if lease `token` still holds the flight: its new status (queued
/// again, or failed at `max_attempts`).
pub async fn record_failure(
    db: impl PgExecutor<'_>,
    (flight_id, token): (&str, &str),
    (reason, now): (&str, &str),
    max_attempts: i64,
) -> Result<Option<String>> {
    sqlx::query_scalar!(
        "UPDATE flights SET attempts = attempts + 1, reason = $1, updated_at = $2, \
         lease_token = NULL, lease_expires_at = NULL, \
         status = CASE WHEN attempts + 1 >= $3 THEN 'failed' ELSE 'queued' END \
         WHERE id = $4 AND lease_token = $5 AND status = 'processing' \
         RETURNING status",
        reason,
        now,
        max_attempts,
        flight_id,
        token
    )
    .fetch_optional(db)
    .await
}

/// Makes the caller's (fresh) transaction one read-only snapshot.
pub async fn snapshot(db: impl PgExecutor<'_>) -> Result<()> {
    sqlx::query!("SET TRANSACTION ISOLATION LEVEL REPEATABLE READ READ ONLY")
        .execute(db)
        .await?;
    Ok(())
}

/// The unit's estimated flights, oldest first.
pub async fn done_flights(db: impl PgExecutor<'_>, unit_id: i64) -> Result<Vec<FlightRow>> {
    select_flights!(
        "WHERE f.unit_id = $1 AND f.status = 'done' ORDER BY f.started_at, f.id",
        unit_id
    )
    .fetch_all(db)
    .await
}

/// The stored forms of the unit's estimates, by flight id.
pub async fn done_forms(db: impl PgExecutor<'_>, unit_id: i64) -> Result<Vec<(String, Vec<u8>)>> {
    let rows = sqlx::query!(
        "SELECT e.flight_id, e.form FROM estimates e JOIN flights f ON f.id = e.flight_id \
         WHERE f.unit_id = $1 AND f.status = 'done'",
        unit_id
    )
    .fetch_all(db)
    .await?;
    Ok(rows.into_iter().map(|r| (r.flight_id, r.form)).collect())
}

/// Every log some flight names, streamed.
pub fn referenced_logs<'e>(
    db: impl PgExecutor<'e> + 'e,
) -> futures_core::stream::BoxStream<'e, Result<String>> {
    sqlx::query_scalar!("SELECT DISTINCT log_sha256 FROM flights").fetch(db)
}

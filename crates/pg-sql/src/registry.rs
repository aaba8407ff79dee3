//! Aircraft, units and installations.

use crate::{InstallationRow, PgExecutor, Result, select_installations, select_sets};

#[derive(Debug)]
pub struct AircraftRow {
    pub id: i64,
    pub registration: String,
    pub aircraft_type: String,
    pub created_at: String,
}

#[derive(Debug)]
pub struct UnitRow {
    pub id: i64,
    pub serial: String,
    pub part_number: String,
    pub sensor_class: String,
    pub limit_gyro_deg_h: f64,
    pub limit_accel_ug: f64,
    pub created_at: String,
}

/// A new aircraft's id (a registration taken regardless of case is a unique violation).
pub async fn insert_aircraft(
    db: impl PgExecutor<'_>,
    registration: &str,
    aircraft_type: &str,
    created_at: &str,
) -> Result<i64> {
    sqlx::query_scalar!(
        "INSERT INTO aircraft (registration, aircraft_type, created_at) VALUES ($1, $2, $3) RETURNING id",
        registration,
        aircraft_type,
        created_at
    )
    .fetch_one(db)
    .await
}

/// A page of aircraft in registration order, after `after`.
pub async fn aircraft_page(
    db: impl PgExecutor<'_>,
    after: Option<&str>,
    limit: i64,
) -> Result<Vec<AircraftRow>> {
    sqlx::query_as!(
        AircraftRow,
        "SELECT id, registration, aircraft_type, created_at FROM aircraft \
         WHERE $1::text IS NULL OR registration > $1 ORDER BY registration LIMIT $2",
        after,
        limit
    )
    .fetch_all(db)
    .await
}

/// The aircraft registered as `registration`, regardless of case.
pub async fn aircraft(db: impl PgExecutor<'_>, registration: &str) -> Result<Option<AircraftRow>> {
    sqlx::query_as!(
        AircraftRow,
        "SELECT id, registration, aircraft_type, created_at FROM aircraft WHERE lower(registration) = lower($1)",
        registration
    )
    .fetch_optional(db)
    .await
}

/// A unit's columns but its id, as a registration writes them.
pub struct NewUnitRow<'a> {
    pub serial: &'a str,
    pub part_number: &'a str,
    pub sensor_class: &'a str,
    pub limit_gyro_deg_h: f64,
    pub limit_accel_ug: f64,
    pub created_at: &'a str,
}

/// A new unit's id (a serial taken regardless of case is a unique violation).
pub async fn insert_unit(db: impl PgExecutor<'_>, u: &NewUnitRow<'_>) -> Result<i64> {
    sqlx::query_scalar!(
        "INSERT INTO units (serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at) \
         VALUES ($1, $2, $3, $4, $5, $6) RETURNING id",
        u.serial,
        u.part_number,
        u.sensor_class,
        u.limit_gyro_deg_h,
        u.limit_accel_ug,
        u.created_at
    )
    .fetch_one(db)
    .await
}

/// Every unit, in serial order.
pub async fn units(db: impl PgExecutor<'_>) -> Result<Vec<UnitRow>> {
    sqlx::query_as!(
        UnitRow,
        "SELECT id, serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at FROM units ORDER BY serial"
    )
    .fetch_all(db)
    .await
}

/// A page of units in serial order, after `after`.
pub async fn units_page(
    db: impl PgExecutor<'_>,
    after: Option<&str>,
    limit: i64,
) -> Result<Vec<UnitRow>> {
    sqlx::query_as!(
        UnitRow,
        "SELECT id, serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at FROM units \
         WHERE $1::text IS NULL OR serial > $1 ORDER BY serial LIMIT $2",
        after,
        limit
    )
    .fetch_all(db)
    .await
}

pub async fn unit(db: impl PgExecutor<'_>, serial: &str) -> Result<Option<UnitRow>> {
    sqlx::query_as!(
        UnitRow,
        "SELECT id, serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at FROM units WHERE serial = $1",
        serial
    )
    .fetch_optional(db)
    .await
}

/// The active installations of the units whose serials are in (`after`, `last`].
pub async fn installations_in_range(
    db: impl PgExecutor<'_>,
    after: Option<&str>,
    last: &str,
) -> Result<Vec<InstallationRow>> {
    select_installations!(
        "WHERE ($1::text IS NULL OR u.serial > $1) AND u.serial <= $2 AND i.removed_at IS NULL",
        after,
        last
    )
    .fetch_all(db)
    .await
}

/// The published sets of the units whose serials are in (`after`, `last`].
pub async fn published_in_range(
    db: impl PgExecutor<'_>,
    after: Option<&str>,
    last: &str,
) -> Result<Vec<crate::CompRow>> {
    select_sets!(
        "WHERE ($1::text IS NULL OR u.serial > $1) AND u.serial <= $2 AND c.status = 'published' \
         AND c.version = (SELECT MAX(p.version) FROM compensation_sets p WHERE p.unit_id = u.id AND p.status = 'published')",
        after,
        last
    )
    .fetch_all(db)
    .await
}

/// The unit's active installation.
pub async fn current_installation(
    db: impl PgExecutor<'_>,
    unit_id: i64,
) -> Result<Option<InstallationRow>> {
    select_installations!("WHERE i.unit_id = $1 AND i.removed_at IS NULL", unit_id)
        .fetch_optional(db)
        .await
}

/// Every active installation.
pub async fn current_installations(db: impl PgExecutor<'_>) -> Result<Vec<InstallationRow>> {
    select_installations!("WHERE i.removed_at IS NULL")
        .fetch_all(db)
        .await
}

/// The unit's installations, newest first.
pub async fn installation_history(
    db: impl PgExecutor<'_>,
    unit_id: i64,
) -> Result<Vec<InstallationRow>> {
    select_installations!(
        "WHERE i.unit_id = $1 ORDER BY i.installed_at DESC, i.id DESC",
        unit_id
    )
    .fetch_all(db)
    .await
}

/// The unit's installation at stored time `at` (fixed-width UTC text: compared as text, in
/// time order).
pub async fn installation_at(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    at: &str,
) -> Result<Option<InstallationRow>> {
    select_installations!(
        "WHERE i.unit_id = $1 AND i.installed_at <= $2 AND (i.removed_at IS NULL OR $2 < i.removed_at) \
         ORDER BY i.installed_at DESC LIMIT 1",
        unit_id,
        at
    )
    .fetch_optional(db)
    .await
}

/// When the unit's active installation began, if after `at`.
pub async fn installed_after(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    at: &str,
) -> Result<Option<String>> {
    sqlx::query_scalar!(
        "SELECT installed_at FROM installations WHERE unit_id = $1 AND removed_at IS NULL AND $2 < installed_at",
        unit_id,
        at
    )
    .fetch_optional(db)
    .await
}

/// Ends the unit's active installation at `at`.
pub async fn remove_installed(db: impl PgExecutor<'_>, unit_id: i64, at: &str) -> Result<()> {
    sqlx::query!(
        "UPDATE installations SET removed_at = $1 WHERE unit_id = $2 AND removed_at IS NULL",
        at,
        unit_id
    )
    .execute(db)
    .await?;
    Ok(())
}

/// Another unit in that position at or after `at` (now, or removed since): its serial and
/// removal time.
pub async fn position_holder(
    db: impl PgExecutor<'_>,
    (aircraft_id, position): (i64, i64),
    unit_id: i64,
    at: &str,
) -> Result<Option<(String, Option<String>)>> {
    let row = sqlx::query!(
        "SELECT u.serial, i.removed_at FROM installations i JOIN units u ON u.id = i.unit_id \
         WHERE i.aircraft_id = $1 AND i.position = $2 AND i.unit_id != $3 \
         AND (i.removed_at IS NULL OR $4 < i.removed_at) LIMIT 1",
        aircraft_id,
        position,
        unit_id,
        at
    )
    .fetch_optional(db)
    .await?;
    Ok(row.map(|r| (r.serial, r.removed_at)))
}

pub async fn insert_installation(
    db: impl PgExecutor<'_>,
    unit_id: i64,
    (aircraft_id, position): (i64, i64),
    at: &str,
) -> Result<()> {
    sqlx::query!(
        "INSERT INTO installations (unit_id, aircraft_id, position, installed_at) VALUES ($1, $2, $3, $4)",
        unit_id,
        aircraft_id,
        position,
        at
    )
    .execute(db)
    .await?;
    Ok(())
}

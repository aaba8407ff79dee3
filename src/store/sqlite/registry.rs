//! Aircraft, units and installations in SQLite.

use super::*;
use std::collections::HashMap;

#[async_trait]
impl RegistryStore for SqliteStore {
    async fn create_aircraft(
        &self,
        registration: &Registration,
        aircraft_type: &str,
    ) -> StoreResult<Aircraft> {
        let now = Timestamp::now();
        // One statement: the case-insensitive check and the insert cannot be interleaved.
        let r = sqlx::query!(
            "INSERT INTO aircraft (registration, aircraft_type, created_at) \
             SELECT ?1, ?2, ?3 WHERE NOT EXISTS \
               (SELECT 1 FROM aircraft WHERE registration = ?1 COLLATE NOCASE) \
             RETURNING id",
            registration,
            aircraft_type,
            now
        )
        .fetch_optional(&self.pool)
        .await
        .map_err(|e| conflict_if_unique(e, || format!("aircraft {registration} is already registered")))?
        .ok_or_else(|| {
            StoreError::Conflict(format!(
                "aircraft {registration} is already registered (registrations are unique regardless of case)"
            ))
        })?;
        Ok(Aircraft {
            id: r.id,
            registration: registration.clone(),
            aircraft_type: aircraft_type.into(),
            created_at: now,
        })
    }

    async fn list_aircraft(&self, after: Option<&str>, limit: i64) -> StoreResult<Vec<Aircraft>> {
        Ok(select_aircraft!(
            "WHERE ?1 IS NULL OR registration > ?1 ORDER BY registration LIMIT ?2",
            after,
            limit
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn get_aircraft(&self, registration: &str) -> StoreResult<Option<Aircraft>> {
        Ok(
            select_aircraft!("WHERE registration = ? COLLATE NOCASE", registration)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    async fn create_unit(&self, u: &NewUnit) -> StoreResult<Unit> {
        let now = Timestamp::now();
        // One statement: the case-insensitive check and the insert cannot be interleaved.
        let r = sqlx::query!(
            "INSERT INTO units (serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at) \
             SELECT ?1, ?2, ?3, ?4, ?5, ?6 WHERE NOT EXISTS \
               (SELECT 1 FROM units WHERE serial = ?1 COLLATE NOCASE) \
             RETURNING id AS \"id!\"",
            u.serial,
            u.part_number,
            u.sensor_class,
            u.limit_gyro_deg_h,
            u.limit_accel_ug,
            now
        )
        .fetch_optional(&self.pool)
        .await
        .map_err(|e| conflict_if_unique(e, || format!("unit {} is already registered", u.serial)))?
        .ok_or_else(|| {
            StoreError::Conflict(format!(
                "unit {} is already registered (serials are unique regardless of case)",
                u.serial
            ))
        })?;
        Ok(Unit {
            id: r.id,
            serial: u.serial.clone(),
            part_number: u.part_number.clone(),
            sensor_class: u.sensor_class,
            limit_gyro_deg_h: u.limit_gyro_deg_h,
            limit_accel_ug: u.limit_accel_ug,
            created_at: now,
        })
    }

    async fn list_units(&self) -> StoreResult<Vec<Unit>> {
        Ok(select_units!("ORDER BY serial")
            .fetch_all(&self.pool)
            .await?)
    }

    async fn unit_listings(
        &self,
        after: Option<&str>,
        limit: i64,
    ) -> StoreResult<Vec<UnitListing>> {
        let units = select_units!(
            "WHERE ?1 IS NULL OR serial > ?1 ORDER BY serial LIMIT ?2",
            after,
            limit
        )
        .fetch_all(&self.pool)
        .await?;
        let Some(last) = units.last().map(|u| u.serial.clone()) else {
            return Ok(Vec::new());
        };
        // The page is a serial range: its installations and sets are two range reads.
        let mut installed: HashMap<Serial, Installation> = select_installations!(
            "WHERE (?1 IS NULL OR u.serial > ?1) AND u.serial <= ?2 AND i.removed_at IS NULL",
            after,
            last
        )
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|i| (i.unit_serial.clone(), i))
        .collect();
        let mut published: HashMap<Serial, CompensationSet> = select_sets!(
            "WHERE (?1 IS NULL OR u.serial > ?1) AND u.serial <= ?2 AND c.status = 'published' \
             AND c.version = (SELECT MAX(p.version) FROM compensation_sets p WHERE p.unit_id = u.id AND p.status = 'published')",
            after,
            last
        )
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|r| {
            let c = CompensationSet::from(r);
            (c.unit_serial.clone(), c)
        })
        .collect();
        Ok(units
            .into_iter()
            .map(|u| UnitListing {
                installation: installed.remove(&u.serial),
                published: published.remove(&u.serial),
                unit: u,
            })
            .collect())
    }

    async fn get_unit(&self, serial: &str) -> StoreResult<Option<Unit>> {
        Ok(select_units!("WHERE serial = ?", serial)
            .fetch_optional(&self.pool)
            .await?)
    }

    async fn current_installation(&self, unit_id: i64) -> StoreResult<Option<Installation>> {
        installation_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn current_installations(&self) -> StoreResult<Vec<Installation>> {
        Ok(select_installations!("WHERE i.removed_at IS NULL")
            .fetch_all(&self.pool)
            .await?)
    }

    async fn installation_history(&self, unit_id: i64) -> StoreResult<Vec<Installation>> {
        Ok(select_installations!(
            "WHERE i.unit_id = ? ORDER BY i.installed_at DESC, i.id DESC",
            unit_id
        )
        .fetch_all(&self.pool)
        .await?)
    }

    async fn installation_at(
        &self,
        unit_id: i64,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>> {
        Ok(select_installations!(
            "WHERE i.unit_id = ? AND julianday(i.installed_at) <= julianday(?) \
             AND (i.removed_at IS NULL OR julianday(?) < julianday(i.removed_at)) \
             ORDER BY i.installed_at DESC LIMIT 1",
            unit_id,
            at,
            at
        )
        .fetch_optional(&self.pool)
        .await?)
    }

    async fn install(
        &self,
        unit_id: i64,
        target: Option<(i64, i64)>,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>> {
        let mut tx = self.pool.begin_with("BEGIN IMMEDIATE").await?;
        let began = sqlx::query!(
            "SELECT installed_at AS \"installed_at: Timestamp\" FROM installations WHERE unit_id = ? AND removed_at IS NULL \
             AND julianday(?) < julianday(installed_at)",
            unit_id,
            at
        )
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(b) = began {
            return Err(StoreError::Conflict(format!(
                "the unit's current installation began at {}, after {at}: an installation history does not overlap",
                b.installed_at
            )));
        }
        sqlx::query!(
            "UPDATE installations SET removed_at = ? WHERE unit_id = ? AND removed_at IS NULL",
            at,
            unit_id
        )
        .execute(&mut *tx)
        .await?;
        if let Some((aircraft_id, position)) = target {
            // Another unit in that position at or after `at` (now, or removed since).
            let held = sqlx::query!(
                "SELECT u.serial, i.removed_at AS \"removed_at: Timestamp\" FROM installations i JOIN units u ON u.id = i.unit_id \
                 WHERE i.aircraft_id = ? AND i.position = ? AND i.unit_id != ? \
                 AND (i.removed_at IS NULL OR julianday(?) < julianday(i.removed_at)) LIMIT 1",
                aircraft_id,
                position,
                unit_id,
                at
            )
            .fetch_optional(&mut *tx)
            .await?;
            if let Some(h) = held {
                return Err(StoreError::Conflict(match h.removed_at {
                    None => format!(
                        "position {position} of that aircraft holds unit `{}`",
                        h.serial
                    ),
                    Some(r) => format!(
                        "position {position} of that aircraft held unit `{}` until {r}, after {at}",
                        h.serial
                    ),
                }));
            }
            sqlx::query!(
                "INSERT INTO installations (unit_id, aircraft_id, position, installed_at) VALUES (?, ?, ?, ?)",
                unit_id,
                aircraft_id,
                position,
                at
            )
            .execute(&mut *tx)
            .await
            .map_err(|e| conflict_if_unique(e, || format!("position {position} of that aircraft holds another unit")))?;
        }
        tx.commit().await?;
        self.current_installation(unit_id).await
    }
}

/// The unit's active installation, on one connection (a write transaction's, or one from the
/// pool).
pub(super) async fn installation_on(
    c: &mut sqlx::SqliteConnection,
    unit_id: i64,
) -> StoreResult<Option<Installation>> {
    Ok(
        select_installations!("WHERE i.unit_id = ? AND i.removed_at IS NULL", unit_id)
            .fetch_optional(&mut *c)
            .await?,
    )
}

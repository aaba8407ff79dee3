//! Aircraft, units and installations in PostgreSQL.

use super::*;
use std::collections::HashMap;

#[async_trait]
impl RegistryStore for PgStore {
    async fn create_aircraft(
        &self,
        registration: &Registration,
        aircraft_type: &str,
    ) -> StoreResult<Aircraft> {
        let now = Timestamp::now();
        // The unique index on lower(registration) makes the check and the insert one.
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO aircraft (registration, aircraft_type, created_at) VALUES ($1, $2, $3) RETURNING id",
        )
        .bind(registration)
        .bind(aircraft_type)
        .bind(now)
        .fetch_one(&self.pool)
        .await
        .map_err(|e| {
            conflict_if_unique(e, || {
                format!("aircraft {registration} is already registered (registrations are unique regardless of case)")
            })
        })?;
        Ok(Aircraft {
            id,
            registration: registration.clone(),
            aircraft_type: aircraft_type.into(),
            created_at: now,
        })
    }

    async fn list_aircraft(&self, after: Option<&str>, limit: i64) -> StoreResult<Vec<Aircraft>> {
        Ok(sqlx::query_as(concat!(
            select_aircraft!(),
            "WHERE $1::text IS NULL OR registration > $1 ORDER BY registration LIMIT $2"
        ))
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?)
    }

    async fn get_aircraft(&self, registration: &str) -> StoreResult<Option<Aircraft>> {
        Ok(sqlx::query_as(concat!(
            select_aircraft!(),
            "WHERE lower(registration) = lower($1)"
        ))
        .bind(registration)
        .fetch_optional(&self.pool)
        .await?)
    }

    async fn create_unit(&self, u: &NewUnit) -> StoreResult<Unit> {
        let now = Timestamp::now();
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO units (serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at) \
             VALUES ($1, $2, $3, $4, $5, $6) RETURNING id",
        )
        .bind(&u.serial)
        .bind(&u.part_number)
        .bind(u.sensor_class)
        .bind(u.limit_gyro_deg_h)
        .bind(u.limit_accel_ug)
        .bind(now)
        .fetch_one(&self.pool)
        .await
        .map_err(|e| {
            conflict_if_unique(e, || {
                format!(
                    "unit {} is already registered (serials are unique regardless of case)",
                    u.serial
                )
            })
        })?;
        Ok(Unit {
            id,
            serial: u.serial.clone(),
            part_number: u.part_number.clone(),
            sensor_class: u.sensor_class,
            limit_gyro_deg_h: u.limit_gyro_deg_h,
            limit_accel_ug: u.limit_accel_ug,
            created_at: now,
        })
    }

    async fn list_units(&self) -> StoreResult<Vec<Unit>> {
        Ok(sqlx::query_as(concat!(select_units!(), "ORDER BY serial"))
            .fetch_all(&self.pool)
            .await?)
    }

    async fn unit_listings(
        &self,
        after: Option<&str>,
        limit: i64,
    ) -> StoreResult<Vec<UnitListing>> {
        let units: Vec<Unit> = sqlx::query_as(concat!(
            select_units!(),
            "WHERE $1::text IS NULL OR serial > $1 ORDER BY serial LIMIT $2"
        ))
        .bind(after)
        .bind(limit)
        .fetch_all(&self.pool)
        .await?;
        let Some(last) = units.last().map(|u| u.serial.clone()) else {
            return Ok(Vec::new());
        };
        // The page is a serial range: its installations and sets are two range reads.
        let mut installed: HashMap<Serial, Installation> = sqlx::query_as::<_, Installation>(
            concat!(
                select_installations!(),
                "WHERE ($1::text IS NULL OR u.serial > $1) AND u.serial <= $2 AND i.removed_at IS NULL"
            ),
        )
        .bind(after)
        .bind(&last)
        .fetch_all(&self.pool)
        .await?
        .into_iter()
        .map(|i| (i.unit_serial.clone(), i))
        .collect();
        let mut published: HashMap<Serial, CompensationSet> = sqlx::query_as::<_, CompRow>(concat!(
            select_sets!(),
            "WHERE ($1::text IS NULL OR u.serial > $1) AND u.serial <= $2 AND c.status = 'published' \
             AND c.version = (SELECT MAX(p.version) FROM compensation_sets p WHERE p.unit_id = u.id AND p.status = 'published')"
        ))
        .bind(after)
        .bind(&last)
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
        Ok(
            sqlx::query_as(concat!(select_units!(), "WHERE serial = $1"))
                .bind(serial)
                .fetch_optional(&self.pool)
                .await?,
        )
    }

    async fn current_installation(&self, unit_id: i64) -> StoreResult<Option<Installation>> {
        installation_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn current_installations(&self) -> StoreResult<Vec<Installation>> {
        Ok(sqlx::query_as(concat!(
            select_installations!(),
            "WHERE i.removed_at IS NULL"
        ))
        .fetch_all(&self.pool)
        .await?)
    }

    async fn installation_history(&self, unit_id: i64) -> StoreResult<Vec<Installation>> {
        Ok(sqlx::query_as(concat!(
            select_installations!(),
            "WHERE i.unit_id = $1 ORDER BY i.installed_at DESC, i.id DESC"
        ))
        .bind(unit_id)
        .fetch_all(&self.pool)
        .await?)
    }

    async fn installation_at(
        &self,
        unit_id: i64,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>> {
        // Stored times are fixed-width UTC text: compared as text, in time order.
        Ok(sqlx::query_as(concat!(
            select_installations!(),
            "WHERE i.unit_id = $1 AND i.installed_at <= $2 AND (i.removed_at IS NULL OR $2 < i.removed_at) \
             ORDER BY i.installed_at DESC LIMIT 1"
        ))
        .bind(unit_id)
        .bind(at)
        .fetch_optional(&self.pool)
        .await?)
    }

    async fn install(
        &self,
        unit_id: i64,
        target: Option<(i64, i64)>,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>> {
        let mut tx = self.begin_write().await?;
        let began: Option<Timestamp> = sqlx::query_scalar(
            "SELECT installed_at FROM installations WHERE unit_id = $1 AND removed_at IS NULL AND $2 < installed_at",
        )
        .bind(unit_id)
        .bind(at)
        .fetch_optional(&mut *tx)
        .await?;
        if let Some(b) = began {
            return Err(StoreError::Conflict(format!(
                "the unit's current installation began at {b}, after {at}: an installation history does not overlap"
            )));
        }
        sqlx::query(
            "UPDATE installations SET removed_at = $1 WHERE unit_id = $2 AND removed_at IS NULL",
        )
        .bind(at)
        .bind(unit_id)
        .execute(&mut *tx)
        .await?;
        if let Some((aircraft_id, position)) = target {
            // Another unit in that position at or after `at` (now, or removed since).
            let held: Option<(String, Option<Timestamp>)> = sqlx::query_as(
                "SELECT u.serial, i.removed_at FROM installations i JOIN units u ON u.id = i.unit_id \
                 WHERE i.aircraft_id = $1 AND i.position = $2 AND i.unit_id != $3 \
                 AND (i.removed_at IS NULL OR $4 < i.removed_at) LIMIT 1",
            )
            .bind(aircraft_id)
            .bind(position)
            .bind(unit_id)
            .bind(at)
            .fetch_optional(&mut *tx)
            .await?;
            if let Some((serial, removed_at)) = held {
                return Err(StoreError::Conflict(match removed_at {
                    None => format!("position {position} of that aircraft holds unit `{serial}`"),
                    Some(r) => format!(
                        "position {position} of that aircraft held unit `{serial}` until {r}, after {at}"
                    ),
                }));
            }
            sqlx::query(
                "INSERT INTO installations (unit_id, aircraft_id, position, installed_at) VALUES ($1, $2, $3, $4)",
            )
            .bind(unit_id)
            .bind(aircraft_id)
            .bind(position)
            .bind(at)
            .execute(&mut *tx)
            .await
            .map_err(|e| {
                conflict_if_unique(e, || {
                    format!("position {position} of that aircraft holds another unit")
                })
            })?;
        }
        tx.commit().await?;
        self.current_installation(unit_id).await
    }
}

/// The unit's active installation, on one connection (a write transaction's, or the pool's).
pub(super) async fn installation_on(
    c: &mut sqlx::PgConnection,
    unit_id: i64,
) -> StoreResult<Option<Installation>> {
    Ok(sqlx::query_as(concat!(
        select_installations!(),
        "WHERE i.unit_id = $1 AND i.removed_at IS NULL"
    ))
    .bind(unit_id)
    .fetch_optional(&mut *c)
    .await?)
}

//! Aircraft, units and installations in PostgreSQL.

use super::*;
use crate::store::text_column::{StoredText, read_opt};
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
        let id = pg::registry::insert_aircraft(
            &self.pool,
            registration.as_str(),
            aircraft_type,
            &now.stored(),
        )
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
        pg::registry::aircraft_page(&self.pool, after, limit)
            .await?
            .into_iter()
            .map(rows::aircraft)
            .collect()
    }

    async fn get_aircraft(&self, registration: &str) -> StoreResult<Option<Aircraft>> {
        pg::registry::aircraft(&self.pool, registration)
            .await?
            .map(rows::aircraft)
            .transpose()
    }

    async fn create_unit(&self, u: &NewUnit) -> StoreResult<Unit> {
        let now = Timestamp::now();
        let (class, created_at) = (u.sensor_class.to_stored(), now.stored());
        let row = pg::registry::NewUnitRow {
            serial: u.serial.as_str(),
            part_number: &u.part_number,
            sensor_class: &class,
            limit_gyro_deg_h: u.limit_gyro_deg_h,
            limit_accel_ug: u.limit_accel_ug,
            created_at: &created_at,
        };
        let id = pg::registry::insert_unit(&self.pool, &row)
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
        rows::units(pg::registry::units(&self.pool).await?)
    }

    async fn unit_listings(
        &self,
        after: Option<&str>,
        limit: i64,
    ) -> StoreResult<Vec<UnitListing>> {
        let units = rows::units(pg::registry::units_page(&self.pool, after, limit).await?)?;
        let Some(last) = units.last().map(|u| u.serial.clone()) else {
            return Ok(Vec::new());
        };
        // The page is a serial range: its installations and sets are two range reads.
        let mut installed: HashMap<Serial, Installation> = rows::installations(
            pg::registry::installations_in_range(&self.pool, after, last.as_str()).await?,
        )?
        .into_iter()
        .map(|i| (i.unit_serial.clone(), i))
        .collect();
        let mut published: HashMap<Serial, CompensationSet> =
            rows::sets(pg::registry::published_in_range(&self.pool, after, last.as_str()).await?)?
                .into_iter()
                .map(|c| (c.unit_serial.clone(), c))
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
        pg::registry::unit(&self.pool, serial)
            .await?
            .map(rows::unit)
            .transpose()
    }

    async fn current_installation(&self, unit_id: i64) -> StoreResult<Option<Installation>> {
        installation_on(&mut *self.pool.acquire().await?, unit_id).await
    }

    async fn current_installations(&self) -> StoreResult<Vec<Installation>> {
        rows::installations(pg::registry::current_installations(&self.pool).await?)
    }

    async fn installation_history(&self, unit_id: i64) -> StoreResult<Vec<Installation>> {
        rows::installations(pg::registry::installation_history(&self.pool, unit_id).await?)
    }

    async fn installation_at(
        &self,
        unit_id: i64,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>> {
        pg::registry::installation_at(&self.pool, unit_id, &at.stored())
            .await?
            .map(rows::installation)
            .transpose()
    }

    async fn install(
        &self,
        unit_id: i64,
        target: Option<(i64, i64)>,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>> {
        let at_text = at.stored();
        let mut tx = self.begin_write().await?;
        let began: Option<Timestamp> = read_opt(
            "installed_at",
            pg::registry::installed_after(&mut *tx, unit_id, &at_text)
                .await?
                .as_deref(),
        )?;
        if let Some(b) = began {
            return Err(StoreError::Conflict(format!(
                "the unit's current installation began at {b}, after {at}: an installation history does not overlap"
            )));
        }
        pg::registry::remove_installed(&mut *tx, unit_id, &at_text).await?;
        if let Some((aircraft_id, position)) = target {
            // Another unit in that position at or after `at` (now, or removed since).
            let held =
                pg::registry::position_holder(&mut *tx, (aircraft_id, position), unit_id, &at_text)
                    .await?;
            if let Some((serial, removed_at)) = held {
                let removed_at: Option<Timestamp> = read_opt("removed_at", removed_at.as_deref())?;
                return Err(StoreError::Conflict(match removed_at {
                    None => format!("position {position} of that aircraft holds unit `{serial}`"),
                    Some(r) => format!(
                        "position {position} of that aircraft held unit `{serial}` until {r}, after {at}"
                    ),
                }));
            }
            pg::registry::insert_installation(&mut *tx, unit_id, (aircraft_id, position), &at_text)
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
    pg::registry::current_installation(c, unit_id)
        .await?
        .map(rows::installation)
        .transpose()
}

//! The registry: aircraft, units and each unit's installation history.

use super::compensation::CompensationSet;
use super::ids::{Registration, Serial};
use super::{StoreResult, Timestamp};
use crate::nav::sensor_class::SensorClass;
use async_trait::async_trait;

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct Aircraft {
    pub id: i64,
    pub registration: Registration,
    pub aircraft_type: String,
    pub created_at: Timestamp,
}

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct Unit {
    pub id: i64,
    pub serial: Serial,
    pub part_number: String,
    pub sensor_class: SensorClass,
    pub limit_gyro_deg_h: f64,
    pub limit_accel_ug: f64,
    pub created_at: Timestamp,
}

#[derive(Clone, Debug, PartialEq)]
pub struct NewUnit {
    pub serial: Serial,
    pub part_number: String,
    pub sensor_class: SensorClass,
    pub limit_gyro_deg_h: f64,
    pub limit_accel_ug: f64,
}

#[derive(Clone, Debug, PartialEq, sqlx::FromRow)]
pub struct Installation {
    pub id: i64,
    pub unit_serial: Serial,
    pub aircraft_registration: Registration,
    pub position: i64,
    pub installed_at: Timestamp,
    pub removed_at: Option<Timestamp>,
}

/// A unit as `/v1/units` lists it.
#[derive(Clone, Debug)]
pub struct UnitListing {
    pub unit: Unit,
    pub installation: Option<Installation>,
    pub published: Option<CompensationSet>,
}

/// The registry's reads and writes.
#[async_trait]
pub trait RegistryStore: Send + Sync {
    async fn create_aircraft(
        &self,
        registration: &Registration,
        aircraft_type: &str,
    ) -> StoreResult<Aircraft>;

    /// A page of aircraft by registration, after `after`.
    async fn list_aircraft(&self, after: Option<&str>, limit: i64) -> StoreResult<Vec<Aircraft>>;

    async fn get_aircraft(&self, registration: &str) -> StoreResult<Option<Aircraft>>;

    async fn create_unit(&self, unit: &NewUnit) -> StoreResult<Unit>;

    /// Every unit, by serial (the start-up rebuild's whole scan; routes read pages).
    async fn list_units(&self) -> StoreResult<Vec<Unit>>;

    /// A page of units by serial, after `after`, each with its active installation and latest
    /// published set (three range reads, whatever the page size).
    async fn unit_listings(&self, after: Option<&str>, limit: i64)
    -> StoreResult<Vec<UnitListing>>;

    async fn get_unit(&self, serial: &str) -> StoreResult<Option<Unit>>;

    /// The unit's active installation.
    async fn current_installation(&self, unit_id: i64) -> StoreResult<Option<Installation>>;

    /// Every active installation (one read, for fleet pages).
    async fn current_installations(&self) -> StoreResult<Vec<Installation>>;

    async fn installation_history(&self, unit_id: i64) -> StoreResult<Vec<Installation>>;

    /// The installation that covered instant `at`, if any.
    async fn installation_at(
        &self,
        unit_id: i64,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>>;

    /// Ends the active installation (if any) at `at` and, with
    /// `Some((aircraft, position))`, starts a new one then. `Conflict` when the position is
    /// or was held by another unit since `at`, or when `at` is before the active
    /// installation began (history does not overlap).
    async fn install(
        &self,
        unit_id: i64,
        target: Option<(i64, i64)>,
        at: Timestamp,
    ) -> StoreResult<Option<Installation>>;
}

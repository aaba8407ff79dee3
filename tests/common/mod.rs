//! What the store-level test files share: a fresh store on a real SQLite file with the real
//! migrations.

use recal::store::sqlite::SqliteStore;
use recal::store::{NewUnit, RegistryStore, Unit};

/// A fresh store (its own temporary directory, kept alive by the returned guard) holding one
/// navigation-class unit `serial`.
pub async fn store_with_unit(serial: &str) -> (tempfile::TempDir, SqliteStore, Unit) {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("recal.db").display());
    let store = SqliteStore::open(&url).await.unwrap();
    let unit = store
        .create_unit(&NewUnit {
            serial: recal::store::Serial::parse(serial).unwrap(),
            part_number: "HG-9900".into(),
            sensor_class: recal::nav::sensor_class::NAVIGATION,
            limit_gyro_deg_h: 0.05,
            limit_accel_ug: 100.0,
        })
        .await
        .unwrap();
    (dir, store, unit)
}

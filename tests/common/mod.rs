//! What the test files share: a fresh store on a real SQLite file with the real migrations,
//! and a fresh database on the test command's PostgreSQL server. Each test crate uses some of
//! it (hence `dead_code` allowed).

#![allow(dead_code)]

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

/// A fresh database named `{prefix}_…` on the PostgreSQL server `RECAL_TEST_DATABASE` names
/// (the test command's PostgreSQL pass, `scripts/with-postgres`): its URL, or `None` when the
/// suite runs on SQLite. Made with `psql` on `PG_ADMIN_URL` (the maintenance database).
pub fn fresh_postgres_database(prefix: &str) -> Option<String> {
    let server = std::env::var("RECAL_TEST_DATABASE").ok()?;
    let name = format!("{prefix}_{}", uuid::Uuid::now_v7().simple());
    let admin = std::env::var("PG_ADMIN_URL").unwrap_or_else(|_| format!("{server}/postgres"));
    let made = std::process::Command::new("psql")
        .args(["-qX", &admin, "-c", &format!("CREATE DATABASE {name}")])
        .status()
        .unwrap();
    assert!(made.success(), "CREATE DATABASE {name}");
    Some(format!("{server}/{name}"))
}

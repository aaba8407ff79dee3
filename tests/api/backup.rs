//! `recal backup` while uploads run: the copy is restored (served from its own data
//! directory) and every route reads back what the deployment held at the snapshot — units,
//! flights with their estimates and their logs whole, the power-up set with the same signature, audit,
//! fleet views, dashboard pages.

use super::support::*;
use recal::log::LogFormat;
use recal::store::logs::LogsLocation;
use serde_json::Value;
use std::process::Command;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_backup_taken_while_uploads_run_restores_to_the_same_reads() {
    let app = spawn_app().await;
    if crate::support::on_postgres() {
        // A PostgreSQL deployment is backed up with PostgreSQL's own tools, as the command
        // says rather than copying a part of it.
        let out = backup_of(&app.dir.path().join("data"), &app.dir.path().join("copy"));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains("pg_dump"), "{err}");
        app.stop().await;
        return;
    }
    app.unit_on_aircraft("SN-BAK", "UR-BAK").await;
    let upload = |day: u32| {
        let log = flight_log(
            "SN-BAK",
            &format!("2026-11-{day:02}T06:00:00Z"),
            "table2:10",
            None,
            LogFormat::Binary,
        );
        app.upload("SN-BAK", log, "application/octet-stream")
    };
    let first = upload(1).await;
    assert_eq!(first.status(), 202);
    let location = first.headers()["location"].to_str().unwrap().to_string();
    app.wait_done(&location).await;
    let v = app
        .propose("SN-BAK", [0.001, 0.0, 0.0], [2.0, 0.0, 1.0])
        .await;
    assert_eq!(app.publish("SN-BAK", v, "WO-BAK").await.status(), 200);
    let served_before = app.served("SN-BAK").await;

    // Uploads go on while the backup runs.
    let data = app.dir.path().join("data");
    let target = tempfile::tempdir().unwrap();
    let to = target.path().join("data");
    let backup = std::thread::spawn({
        let (data, to) = (data.clone(), to.clone());
        move || backup_of(&data, &to)
    });
    let mut acknowledged = 0;
    for day in 2..6 {
        assert_eq!(upload(day).await.status(), 202);
        acknowledged += 1;
    }
    let out = backup.join().unwrap();
    let said = succeeded(&out);
    assert!(
        said.contains("integrity ok") && said.contains("each checked against its hash"),
        "{said}"
    );
    assert!(
        !target.path().join("data.partial").exists(),
        "the partial copy was renamed"
    );
    // A second backup into the same place is refused: a backup never overwrites.
    let again = backup_of(&data, &to);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("never overwrites"));
    app.stop().await;

    // Restored: the copy served on its own, its logs in its own directory (wherever they
    // were).
    let restored = spawn_app_in(target, |c| {
        c.store.logs = Some(LogsLocation::Dir(to.join("logs")));
    })
    .await;
    let flights = restored.all_items("/v1/units/SN-BAK/flights", 2).await;
    let flights = flights.as_array().unwrap();
    assert!(
        !flights.is_empty() && flights.len() <= 1 + acknowledged,
        "{flights:?}"
    );
    for f in flights {
        let id = f["id"].as_str().unwrap();
        let done = restored.wait_done(&format!("/v1/flights/{id}")).await;
        assert_eq!(done["status"], "done", "{done}");
        assert_eq!(
            restored.get(&format!("/ui/flights/{id}")).await.status(),
            200
        );
        // Its log came along, whole (a worker of the restored service may re-read it).
        let sha = done["log_sha256"].as_str().unwrap();
        let log = std::fs::read(restored.dir.path().join("data/logs").join(sha)).unwrap();
        assert_eq!(
            hex::encode(<sha2::Sha256 as sha2::Digest>::digest(&log)),
            sha
        );
    }
    let served: Value = restored.served("SN-BAK").await;
    assert_eq!(
        served, served_before,
        "the same set, signed by the same key"
    );
    for path in [
        "/v1/units",
        "/v1/units/SN-BAK",
        "/v1/units/SN-BAK/compensation/history",
        "/v1/audit",
        "/v1/fleet/alerts",
        "/v1/fleet/trends",
        "/v1/keys",
        "/",
        "/ui/units/SN-BAK",
        "/readyz",
    ] {
        assert_eq!(restored.get(path).await.status(), 200, "{path}");
    }
    restored.stop().await;
}

/// `recal backup` of the deployment at `data` (and its log store) into `to`.
fn backup_of(data: &std::path::Path, to: &std::path::Path) -> std::process::Output {
    let logs = crate::support::logs_args(data);
    Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["backup", "--data"])
        .arg(data)
        .args(logs)
        .arg("--to")
        .arg(to)
        .output()
        .unwrap()
}

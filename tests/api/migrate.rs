//! `recal migrate-store --logs-to`: a stopped deployment's logs moved to another log store —
//! a bucket in the suite's S3 pass, another directory otherwise — every one checked; an
//! interrupted run (a log missing at the destination, one damaged there) finished by running
//! it again; the deployment served from the destination.

use super::support::*;
use recal::log::LogFormat;
use recal::store::logs::LogsLocation;
use sha2::Digest;
use std::process::Command;

/// Where the test moves the logs: a prefix of the suite's bucket, or a directory.
fn destination(scratch: &std::path::Path) -> LogsLocation {
    match test_logs_location(scratch) {
        Some(LogsLocation::S3 { bucket, prefix }) => LogsLocation::S3 {
            bucket,
            prefix: format!("{prefix}/moved"),
        },
        _ => LogsLocation::Dir(scratch.join("moved")),
    }
}

/// The logs at `dest` and what each hashes to, read straight off the disk or the bucket.
async fn stored_at(dest: &LogsLocation) -> Vec<(String, String)> {
    match dest {
        LogsLocation::Dir(d) => std::fs::read_dir(d)
            .unwrap()
            .map(|e| {
                let e = e.unwrap();
                let bytes = std::fs::read(e.path()).unwrap();
                let name = e.file_name().to_string_lossy().to_string();
                (name, hex::encode(sha2::Sha256::digest(&bytes)))
            })
            .collect(),
        LogsLocation::S3 { .. } => {
            let mut out = Vec::new();
            for (name, _) in bucket_objects(dest).await {
                let bytes = get_object(dest, &name).await;
                out.push((name, hex::encode(sha2::Sha256::digest(&bytes))));
            }
            out
        }
    }
}

/// Puts `bytes` at log `name` of `dest`, straight.
async fn overwrite(dest: &LogsLocation, name: &str, bytes: Vec<u8>) {
    match dest {
        LogsLocation::Dir(d) => std::fs::write(d.join(name), bytes).unwrap(),
        LogsLocation::S3 { .. } => put_object(dest, name, bytes).await,
    }
}

async fn remove(dest: &LogsLocation, name: &str) {
    match dest {
        LogsLocation::Dir(d) => std::fs::remove_file(d.join(name)).unwrap(),
        LogsLocation::S3 { .. } => delete_object(dest, name).await,
    }
}

fn migrate(data: &std::path::Path, dest: &LogsLocation) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["migrate-store", "--data"])
        .arg(data)
        .args(["--logs-to", &dest.describe()])
        .args(database_args(data))
        .env("RECAL_LOG", "warn")
        .output()
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn logs_move_to_another_store_checked_and_a_second_run_finishes_an_interrupted_one() {
    // The deployment keeps its logs on its directory, the embedded default.
    let app = spawn_app_with(|c| c.store.logs = None).await;
    app.unit_on_aircraft("SN-MIG", "UR-MIG").await;
    let mut ids = Vec::new();
    for day in 1..=3 {
        let log = flight_log(
            "SN-MIG",
            &format!("2026-10-{day:02}T06:00:00Z"),
            "table2:3",
            None,
            LogFormat::Binary,
        );
        let r = app.upload("SN-MIG", log, "application/octet-stream").await;
        assert_eq!(r.status(), 202);
        let location = r.headers()["location"].to_str().unwrap().to_string();
        assert_eq!(app.wait_done(&location).await["status"], "done");
        ids.push(location);
    }
    let dir = app.stop_keeping_data().await;
    let data = dir.path().join("data");
    let dest = destination(dir.path());

    let out = migrate(&data, &dest);
    let said = succeeded(&out);
    assert!(
        said.contains("3 logs of 3 flights") && said.contains("3 copied"),
        "{said}"
    );
    let mut moved = stored_at(&dest).await;
    moved.sort();
    assert_eq!(moved.len(), 3, "{moved:?}");
    assert!(moved.iter().all(|(name, hash)| name == hash), "{moved:?}");

    // Interrupted: one log never arrived, one arrived damaged. Running it again finishes.
    remove(&dest, &moved[0].0).await;
    overwrite(&dest, &moved[1].0, b"half a log".to_vec()).await;
    let out = migrate(&data, &dest);
    let said = succeeded(&out);
    assert!(
        said.contains("2 copied")
            && said.contains("1 of them replacing a damaged copy")
            && said.contains("1 already there"),
        "{said}"
    );
    let mut again = stored_at(&dest).await;
    again.sort();
    assert_eq!(again, moved, "every log whole at the destination");
    assert_eq!(
        std::fs::read_dir(data.join("logs")).unwrap().count(),
        3,
        "the source is unchanged"
    );

    // Refused by name: the same place.
    let same = Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["migrate-store", "--data"])
        .arg(&data)
        .args([
            "--logs-to",
            &format!("file://{}", data.join("logs").display()),
        ])
        .output()
        .unwrap();
    assert!(!same.status.success());
    assert!(String::from_utf8_lossy(&same.stderr).contains("where the logs are already"));

    // Served from the destination, the old directory gone: every flight reads, and the
    // logs read back through recal's own store there (a backup reads each and checks it).
    std::fs::remove_dir_all(data.join("logs")).unwrap();
    let served = spawn_app_in(dir, |c| c.store.logs = Some(dest.clone())).await;
    for id in &ids {
        assert_eq!(served.get(id).await.status(), 200);
    }
    if on_postgres() {
        // `recal backup` is the embedded deployment's (PostgreSQL has its own tools).
        served.stop().await;
        return;
    }
    let data = served.dir.path().join("data");
    let copy = served.dir.path().join("backup");
    let out = Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["backup", "--data"])
        .arg(&data)
        .args(["--logs", &dest.describe(), "--to"])
        .arg(&copy)
        .output()
        .unwrap();
    let said = succeeded(&out);
    assert!(said.contains("3 logs"), "{said}");
    served.stop().await;
}

/// `recal migrate-store --to postgres://… --logs-to …`: an embedded deployment (SQLite and
/// files) moved whole onto the scale path — every record, every log, the signing keys — and
/// served from there with the same answers, its units' sets verifying by the same key; a
/// second run finds the copy finished; a target holding other data is refused. Needs a
/// PostgreSQL server: it runs in the test command's PostgreSQL pass.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_embedded_deployment_moves_to_postgres_and_serves_the_same() {
    if !on_postgres() {
        eprintln!("skipped here: needs the PostgreSQL pass (scripts/with-postgres)");
        return;
    }
    // SQLite and the log directory, the embedded defaults.
    let app = spawn_app_with(|c| {
        c.store.database = None;
        c.store.logs = None;
    })
    .await;
    app.unit_on_aircraft("SN-PGM", "UR-PGM").await;
    for day in 1..=3 {
        let log = flight_log(
            "SN-PGM",
            &format!("2026-09-{day:02}T06:00:00Z"),
            "table2:3",
            None,
            LogFormat::Binary,
        );
        let r = app.upload("SN-PGM", log, "application/octet-stream").await;
        assert_eq!(r.status(), 202);
        let location = r.headers()["location"].to_str().unwrap().to_string();
        assert_eq!(app.wait_done(&location).await["status"], "done");
    }
    let v = app
        .propose("SN-PGM", [0.002, 0.0, 0.001], [5.0, -3.0, 0.0])
        .await;
    assert_eq!(app.publish("SN-PGM", v, "WO-PGM").await.status(), 200);
    app.key_token("viewer", None, "vera").await;
    let reads = [
        "/v1/units",
        "/v1/units/SN-PGM",
        "/v1/units/SN-PGM/flights",
        "/v1/units/SN-PGM/trend",
        "/v1/units/SN-PGM/compensation",
        "/v1/units/SN-PGM/compensation/history",
        "/v1/audit",
        "/v1/keys",
        "/v1/fleet/alerts",
        "/v1/signing-key",
    ];
    let mut before = Vec::new();
    for path in reads {
        let r = app.get(path).await;
        assert_eq!(r.status(), 200, "{path}");
        before.push(r.json::<serde_json::Value>().await.unwrap());
    }
    let dir = app.stop_keeping_data().await;
    let data = dir.path().join("data");
    // The suite made this deployment a PostgreSQL database of its own, empty: the target.
    let target = test_database_url(&data).unwrap();
    let dest = destination(dir.path());
    let move_it = |to: &str| {
        Command::new(env!("CARGO_BIN_EXE_recal"))
            .args(["migrate-store", "--data"])
            .arg(&data)
            .args([
                "--from",
                &format!("sqlite://{}", data.join("recal.db").display()),
            ])
            .args(["--to", to, "--logs-to", &dest.describe()])
            .env("RECAL_LOG", "warn")
            .output()
            .unwrap()
    };
    let said = succeeded(&move_it(&target));
    assert!(
        said.contains("copied")
            && said.contains("flights 3")
            && said.contains("3 logs of 3 flights"),
        "{said}"
    );
    assert!(said.contains("signing keys moved"), "{said}");
    // Again, as after an interruption: the records are found whole, the logs checked.
    let said = succeeded(&move_it(&target));
    assert!(
        said.contains("already held") && said.contains("3 already there"),
        "{said}"
    );
    // Served from PostgreSQL and the destination, the SQLite file and log directory gone.
    std::fs::remove_file(data.join("recal.db")).unwrap();
    std::fs::remove_dir_all(data.join("logs")).unwrap();
    std::fs::remove_dir_all(data.join("signing")).unwrap();
    let served = spawn_app_in(dir, |c| c.store.logs = Some(dest.clone())).await;
    for (path, was) in reads.iter().zip(&before) {
        let r = served.get(path).await;
        assert_eq!(r.status(), 200, "{path}");
        let now: serde_json::Value = r.json().await.unwrap();
        assert_eq!(&now, was, "{path} reads the same after the move");
    }
    // A new publish: the versions go on from the copied ones (the sequences moved too).
    let v2 = served
        .propose("SN-PGM", [0.003, 0.0, 0.0], [1.0, 0.0, 0.0])
        .await;
    assert_eq!(v2, v + 1);
    assert_eq!(served.publish("SN-PGM", v2, "WO-PGM2").await.status(), 200);
    served.stop().await;

    // A target that holds something else is refused, naming what it holds (the source here
    // another, empty, embedded deployment).
    let other = tempfile::tempdir().unwrap();
    let other_data = other.path().join("data");
    let made = Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["keys", "list", "--data"])
        .arg(&other_data)
        .output()
        .unwrap();
    succeeded(&made);
    let out = Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["migrate-store", "--data"])
        .arg(&other_data)
        .args(["--to", &target])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("not empty"), "{err}");
}

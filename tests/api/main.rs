//! The fleet service over real HTTP: a real server on a loopback port, a real SQLite file with
//! the real migrations, fresh data dirs.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

mod access;
mod bad_input;
mod browser;
mod crash;
#[cfg(feature = "demo")]
mod demo;
mod extremes;
mod fleet;
mod limits;
mod signing;
mod support;

use recal::log::LogFormat;
use recal::sim::sensors::BiasSet;
use serde_json::{Value, json};
use support::*;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_whole_flow_from_upload_to_power_up_and_revoke() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-1001", "UR-PSA").await;
    let csv = flight_log(
        "SN-1001",
        "2026-12-01T06:00:00Z",
        "table2:10",
        None,
        LogFormat::Csv,
    );
    let r = app.upload("SN-1001", gzip(&csv), "application/gzip").await;
    assert_eq!(r.status(), 202);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let flight = app.wait_done(&location).await;
    assert_eq!(flight["status"], "done", "{flight}");
    assert_eq!(flight["attempts"], 0);

    // The stored estimate is what `recal calibrate` says about the same file with the same prior.
    let path = app.dir.path().join("flight.csv.gz");
    std::fs::write(&path, gzip(&csv)).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_recal"))
        .args([
            "calibrate",
            path.to_str().unwrap(),
            "--sensor-class",
            "navigation",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let cli: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_json_close(&flight["estimate"], &cli, "estimate");
    assert!(
        (flight["estimate"]["gyro_drift_deg_h"]["x"]
            .as_f64()
            .unwrap()
            + 0.05)
            .abs()
            < 1e-5
    );

    // Propose from the flight, publish, read at power-up with an ETag, then 304.
    let id = flight["id"].as_str().unwrap();
    let r = app
        .post_json(
            "/v1/units/SN-1001/compensation",
            json!({"from_flight_id": id}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let proposed: Value = r.json().await.unwrap();
    assert_eq!(proposed["status"], "proposed");
    let v1 = proposed["version"].as_i64().unwrap();
    let r = app.get("/v1/units/SN-1001/compensation").await;
    assert_problem(r, 404, "no-compensation", "no published compensation").await;
    // 400 µg of accel X is far above the approval bound (half the 100 µg limit): the publish
    // waits for a second person; the requester cannot approve it, another person can.
    let r = app
        .post_json(
            &format!("/v1/units/SN-1001/compensation/{v1}/publish"),
            json!({"work_order": "WO-1"}),
        )
        .await;
    assert_eq!(r.status(), 202);
    let waiting: Value = r.json().await.unwrap();
    assert_eq!(waiting["status"], "proposed");
    assert_eq!(waiting["approval"]["requested_by"], "admin");
    assert_eq!(waiting["approval"]["work_order"], "WO-1");
    let r = app.get("/v1/units/SN-1001/compensation").await;
    assert_problem(r, 404, "no-compensation", "no published compensation").await;
    assert_problem(
        app.post_json(
            &format!("/v1/units/SN-1001/compensation/{v1}/approve"),
            json!({}),
        )
        .await,
        403,
        "second-person-required",
        "another person",
    )
    .await;
    let bob = app.key("maintenance", None, "bob").await;
    let approve = |v: i64| {
        bob.post(app.url(&format!("/v1/units/SN-1001/compensation/{v}/approve")))
            .json(&json!({"note": "checked against the bench report"}))
            .send()
    };
    let r = approve(v1).await.unwrap();
    assert_eq!(r.status(), 200);
    let approved: Value = r.json().await.unwrap();
    assert_eq!(approved["status"], "published");
    assert_eq!(approved["published_by"], "admin");
    assert_eq!(approved["approved_by"], "bob");
    let r = app.get("/v1/units/SN-1001/compensation").await;
    assert_eq!(r.status(), 200);
    let etag = r.headers()["etag"].to_str().unwrap().to_string();
    assert!(
        etag.starts_with('"') && etag.ends_with('"'),
        "strong ETag: {etag}"
    );
    let set: Value = r.json().await.unwrap();
    assert_eq!(set["version"], v1);
    assert_eq!(set["work_order"], "WO-1");
    assert!((set["accel_bias_ug"]["x"].as_f64().unwrap() - 400.0).abs() < 0.01);
    let r = app
        .client
        .get(app.url("/v1/units/SN-1001/compensation"))
        .header("if-none-match", &etag)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 304);
    // If-None-Match compares weakly (RFC 9110): a W/ tag, `*`, ours in a list all match.
    for tag in [
        format!("W/{etag}"),
        "*".to_string(),
        format!("\"other\", {etag}"),
    ] {
        let r = app
            .client
            .get(app.url("/v1/units/SN-1001/compensation"))
            .header("if-none-match", &tag)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 304, "If-None-Match: {tag}");
    }
    let r = app
        .client
        .get(app.url("/v1/units/SN-1001/compensation"))
        .header("if-none-match", "\"other\"")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);

    // A second, explicit set published, then revoked: a new, higher version with the values
    // of the first — served at power-up immediately (the cache follows every change).
    let v2 = app
        .propose("SN-1001", [0.01, 0.0, 0.0], [5.0, 0.0, 1.0])
        .await;
    let r = app.publish("SN-1001", v2, "WO-2").await;
    assert_eq!(r.status(), 202, "a 395 µg change needs a second person too");
    assert_eq!(approve(v2).await.unwrap().status(), 200);
    let now: Value = app.served("SN-1001").await;
    assert_eq!(now["version"], v2);
    let r = app
        .post_json(
            &format!("/v1/units/SN-1001/compensation/{v2}/revoke"),
            json!({"work_order": "WO-3", "reason": "bad bench data"}),
        )
        .await;
    assert_eq!(r.status(), 200);
    let revoked: Value = r.json().await.unwrap();
    let v3 = revoked["version"].as_i64().unwrap();
    assert!(v3 > v2);
    let r = app.get("/v1/units/SN-1001/compensation").await;
    let new_etag = r.headers()["etag"].to_str().unwrap().to_string();
    assert_ne!(new_etag, etag);
    let served: Value = r.json().await.unwrap();
    assert_eq!(served["version"], v3);
    assert_eq!(served["accel_bias_ug"], set["accel_bias_ug"]);
    assert_eq!(served["gyro_drift_deg_h"], set["gyro_drift_deg_h"]);
    let history = app
        .all_items("/v1/units/SN-1001/compensation/history", 3)
        .await;
    let statuses: Vec<_> = history
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["status"].as_str().unwrap().to_string())
        .collect();
    // Oldest last: the fleet filter's own proposal after the fused flight, still waiting.
    assert_eq!(statuses, ["published", "revoked", "superseded", "proposed"]);
    assert_eq!(history[3]["source"], "fused");
    assert_eq!(history[3]["source_flight_id"], flight["id"]);
    // The fused proposal carries its automatic-publishing gates (auto-publish is off).
    let gates: Vec<&str> = history[3]["gates"]
        .as_array()
        .unwrap()
        .iter()
        .map(|g| g["gate"].as_str().unwrap())
        .collect();
    assert_eq!(
        gates,
        [
            "estimate_accepted",
            "condition_number",
            "fused_sigma",
            "change_bound"
        ]
    );
    // Every step is in the append-only audit trail, oldest first here.
    let audit = app.all_items("/v1/units/SN-1001/audit", 2).await;
    let trail: Vec<(String, String, Option<i64>)> = audit
        .as_array()
        .unwrap()
        .iter()
        .rev()
        .map(|e| {
            (
                e["action"].as_str().unwrap().to_string(),
                e["actor"].as_str().unwrap().to_string(),
                e["version"].as_i64(),
            )
        })
        .collect();
    let want = [
        ("propose", "recal (fleet filter)", Some(1)),
        ("propose", "admin", Some(v1)),
        ("request-approval", "admin", Some(v1)),
        ("approve", "bob", Some(v1)),
        ("publish", "admin", Some(v1)),
        ("propose", "admin", Some(v2)),
        ("request-approval", "admin", Some(v2)),
        ("approve", "bob", Some(v2)),
        ("publish", "admin", Some(v2)),
        ("revoke", "admin", Some(v2)),
        ("publish", "admin", Some(v3)),
    ];
    let want: Vec<(String, String, Option<i64>)> = want
        .iter()
        .map(|(a, b, c)| (a.to_string(), b.to_string(), *c))
        .collect();
    assert_eq!(trail, want);
    assert_eq!(audit[1]["work_order"], "WO-3");
    assert_eq!(audit[1]["reason"], "bad bench data");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_log_plain_zstd_or_racing_gives_one_flight() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-2002", "UR-PSB").await;
    let csv = flight_log(
        "SN-2002",
        "2026-12-02T06:00:00Z",
        "table2:3",
        None,
        LogFormat::Csv,
    );
    let first = app.upload("SN-2002", csv.clone(), "text/csv").await;
    assert_eq!(first.status(), 202);
    let id: Value = first.json().await.unwrap();
    let again = app.upload("SN-2002", zstd(&csv), "application/zstd").await;
    assert_eq!(again.status(), 200);
    let again: Value = again.json().await.unwrap();
    assert_eq!(again["id"], id["id"]);
    // The binary encoding of the same samples is the same flight too.
    let rlog = flight_log(
        "SN-2002",
        "2026-12-02T06:00:00Z",
        "table2:3",
        None,
        LogFormat::Binary,
    );
    let bin: Value = app
        .upload("SN-2002", rlog, "application/octet-stream")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(bin["id"], id["id"]);
    // Two identical new uploads racing.
    let other = gzip(&flight_log(
        "SN-2002",
        "2026-12-03T06:00:00Z",
        "table2:3",
        None,
        LogFormat::Csv,
    ));
    let (a, b) = tokio::join!(
        app.upload("SN-2002", other.clone(), "application/gzip"),
        app.upload("SN-2002", other, "application/gzip")
    );
    let mut statuses = [a.status().as_u16(), b.status().as_u16()];
    statuses.sort();
    let (a, b): (Value, Value) = (a.json().await.unwrap(), b.json().await.unwrap());
    assert_eq!(a["id"], b["id"]);
    assert_eq!(statuses, [200, 202]);
    let page: Value = app
        .get("/v1/units/SN-2002/flights?limit=1")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(page["items"].as_array().unwrap().len(), 1);
    let cursor = page["next_cursor"].as_str().unwrap();
    let page2: Value = app
        .get(&format!(
            "/v1/units/SN-2002/flights?limit=5&cursor={cursor}"
        ))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(page2["items"].as_array().unwrap().len(), 1);
    assert!(page2["next_cursor"].is_null());
    assert_eq!(
        page["items"][0]["started_at"], "2026-12-03T06:00:00Z",
        "newest first"
    );
    // A different log whose time span overlaps an existing flight of the unit is flagged.
    let overlapping = flight_log(
        "SN-2002",
        "2026-12-02T06:30:00Z",
        "table2:4",
        None,
        LogFormat::Csv,
    );
    let r = app
        .upload("SN-2002", zstd(&overlapping), "application/zstd")
        .await;
    assert_eq!(r.status(), 202);
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["overlaps_flight_id"], id["id"], "{v}");
    // Three flights, three logs: the re-uploads in other bytes left no file, nothing pending.
    let logs = app.files_in("logs");
    assert_eq!(logs.0, 3, "{logs:?}");
    assert_eq!(app.files_in("tmp"), (0, 0));
    app.stop().await;
}

/// A refused upload leaves nothing behind: every refusal after the body was read (a wrong
/// take-off time, another aircraft) comes before the log is stored.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_log_over_the_sample_or_duration_cap_is_refused_while_read_and_leaves_no_file() {
    // Settings: at most 100 000 samples (1000 s at 100 Hz), then at most 0.1 h.
    let app = spawn_app_with(|c| c.max_samples = 100_000).await;
    app.unit_on_aircraft("SN-2011", "UR-CAP").await;
    let log = flight_log(
        "SN-2011",
        "2026-01-01T08:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    let v = assert_problem(
        app.upload("SN-2011", log.clone(), "text/csv").await,
        413,
        "log-too-long",
        "more than the 100000 samples",
    )
    .await;
    assert!(v["line"].as_u64().is_some(), "names where: {v}");
    assert_eq!(app.files_in("logs"), (0, 0), "a refused log leaves no file");
    app.stop().await;
    let app = spawn_app_with(|c| c.max_flight_h = 0.1).await;
    app.unit_on_aircraft("SN-2011", "UR-CAP").await;
    let v = assert_problem(
        app.upload("SN-2011", log, "text/csv").await,
        413,
        "log-too-long",
        "longer than the 360 s",
    )
    .await;
    assert_eq!(v["field"], "t_s", "{v}");
    assert_eq!(app.files_in("logs"), (0, 0));
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_take_off_before_2000_or_over_a_day_ahead_is_refused_and_leaves_no_file() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-2010", "UR-PSA").await;
    let at = |t: time::OffsetDateTime| {
        t.replace_nanosecond(0)
            .unwrap()
            .format(&time::format_description::well_known::Rfc3339)
            .unwrap()
    };
    let now = time::OffsetDateTime::now_utc();
    for (started, says) in [
        ("1999-12-31T23:00:00Z".to_string(), "before 2000-01-01"),
        (at(now + time::Duration::hours(25)), "more than a day ahead"),
        ("9999-12-31T23:00:00Z".to_string(), "more than a day ahead"),
    ] {
        let log = flight_log("SN-2010", &started, "table2:1", None, LogFormat::Binary);
        let v = assert_problem(
            app.upload("SN-2010", zstd(&log), "application/zstd").await,
            422,
            "invalid-started-at",
            says,
        )
        .await;
        assert_eq!(v["field"], "started_at", "{v}");
    }
    // A compensation version the unit never had: the estimate's prior would be a guess.
    let log = flight_log_of(&Flight {
        compensation_version: Some(7),
        ..Flight::new(
            "SN-2010",
            &at(now - time::Duration::HOUR),
            BiasSet::named("table2:1").unwrap(),
        )
    });
    let v = assert_problem(
        app.upload("SN-2010", log, "application/octet-stream").await,
        422,
        "unknown-compensation-version",
        "version 7",
    )
    .await;
    assert_eq!(v["field"], "compensation_version", "{v}");
    // Another aircraft than the installation's: 409, and no file either.
    let r = app
        .post_json(
            "/v1/aircraft",
            json!({"registration": "UR-PSX", "aircraft_type": "B777-200ER"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let r = app
        .client
        .put(app.url("/v1/units/SN-2010/installation"))
        .json(&json!({"aircraft_registration": "UR-PSX", "position": 2}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let log = flight_log_of(
        &Flight::new(
            "SN-2010",
            &at(now + time::Duration::HOUR),
            BiasSet::named("table2:1").unwrap(),
        )
        .on("UR-PSA"),
    );
    assert_problem(
        app.upload("SN-2010", log, "application/octet-stream").await,
        409,
        "aircraft-mismatch",
        "UR-PSX",
    )
    .await;
    assert_eq!(app.files_in("logs"), (0, 0));
    assert_eq!(app.files_in("tmp"), (0, 0));
    // Within the day ahead is accepted (a recorder's clock may run fast).
    app.client
        .put(app.url("/v1/units/SN-2010/installation"))
        .json(&json!({"aircraft_registration": "UR-PSA", "position": 3}))
        .send()
        .await
        .unwrap();
    let log = flight_log(
        "SN-2010",
        &at(now + time::Duration::hours(23)),
        "table2:1",
        None,
        LogFormat::Binary,
    );
    let r = app.upload("SN-2010", log, "application/octet-stream").await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());
    assert_eq!(app.files_in("logs").0, 1);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_decompression_bomb_is_413_at_the_decoded_cap() {
    let app = spawn_app_with(|c| c.max_decoded_mb = 1).await;
    app.unit_on_aircraft("SN-6006", "UR-PSF").await;
    let csv = flight_log(
        "SN-6006",
        "2026-12-01T06:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    let packed = zstd(&csv);
    assert!(
        packed.len() < (1 << 20) * 20 && csv.len() > 10 << 20,
        "{} {}",
        packed.len(),
        csv.len()
    );
    assert_problem(
        app.upload("SN-6006", packed, "application/zstd").await,
        413,
        "payload-too-large",
        "limit",
    )
    .await;
    let page: Value = app
        .get("/v1/units/SN-6006/flights")
        .await
        .json()
        .await
        .unwrap();
    assert!(page["items"].as_array().unwrap().is_empty());
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_error_status_is_a_problem_saying_what_is_wrong() {
    let app = spawn_app_with(|c| {
        c.max_upload_mb = 1;
    })
    .await;
    app.unit_on_aircraft("SN-3003", "UR-PSC").await;
    // 400: a malformed log, refused while streaming, naming line and field; nothing stored.
    let mut bad = flight_log(
        "SN-3003",
        "2026-12-01T06:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    bad.truncate(3000);
    let mut text = String::from_utf8(bad).unwrap();
    text.truncate(text.rfind('\n').unwrap() + 1);
    text.push_str("12.34,0,0,abc,0,9.8,0,130,0\n");
    let v = assert_problem(
        app.upload("SN-3003", text.into_bytes(), "text/csv").await,
        400,
        "log-value",
        "expected a finite number",
    )
    .await;
    assert!(v["line"].as_u64().unwrap() > 10);
    assert_eq!(v["field"], "gyro_z_rad_s");
    let page: Value = app
        .get("/v1/units/SN-3003/flights")
        .await
        .json()
        .await
        .unwrap();
    assert!(page["items"].as_array().unwrap().is_empty());
    // 400: the header's unit is another one.
    let mut other = flight_log(
        "SN-OTHER",
        "2026-12-01T06:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    other.truncate(100_000);
    assert_problem(
        app.upload("SN-3003", zstd(&other), "application/zstd")
            .await,
        400,
        "unit-mismatch",
        "SN-OTHER",
    )
    .await;
    // 404: unknown unit.
    assert_problem(
        app.upload("SN-NOPE", b"x".to_vec(), "text/csv").await,
        404,
        "not-found",
        "SN-NOPE",
    )
    .await;
    assert_problem(app.get("/v1/flights/nope").await, 404, "not-found", "nope").await;
    // 409: the position is taken.
    app.post_json(
        "/v1/units",
        json!({"serial": "SN-3004", "part_number": "P", "sensor_class": "navigation"}),
    )
    .await;
    let r = app
        .client
        .put(app.url("/v1/units/SN-3004/installation"))
        .json(&json!({"aircraft_registration": "UR-PSC", "position": 1}))
        .send()
        .await
        .unwrap();
    assert_problem(r, 409, "conflict", "position 1").await;
    assert_problem(
        app.post_json(
            "/v1/units",
            json!({"serial": "SN-3004", "part_number": "P", "sensor_class": "navigation"}),
        )
        .await,
        409,
        "conflict",
        "already registered",
    )
    .await;
    // Unique regardless of case, for units and aircraft alike.
    assert_problem(
        app.post_json(
            "/v1/units",
            json!({"serial": "sn-3004", "part_number": "P", "sensor_class": "navigation"}),
        )
        .await,
        409,
        "conflict",
        "regardless of case",
    )
    .await;
    assert_problem(
        app.post_json(
            "/v1/aircraft",
            json!({"registration": "ur-psc", "aircraft_type": "B777-200ER"}),
        )
        .await,
        409,
        "conflict",
        "regardless of case",
    )
    .await;
    // Free text is bounded at the boundary: any string over 2 KiB anywhere in a body, names
    // and work orders over 200 characters.
    let long = "x".repeat(2049);
    let v = assert_problem(
        app.post_json(
            "/v1/aircraft",
            json!({"registration": "UR-LONG", "aircraft_type": long}),
        )
        .await,
        422,
        "text-too-long",
        "aircraft_type",
    )
    .await;
    assert_eq!(v["field"], "aircraft_type");
    let v = assert_problem(
        app.post_json(
            "/v1/units/SN-3004/compensation",
            json!({"values": {"gyro_drift_deg_h": {"x": 0.0, "y": 0.0, "z": 0.0},
                   "accel_bias_ug": {"x": 0.0, "y": 0.0, "z": 0.0}, "note": long}}),
        )
        .await,
        422,
        "text-too-long",
        "values.note",
    )
    .await;
    assert_eq!(v["field"], "values.note");
    assert_problem(
        app.post_json(
            "/v1/units",
            json!({"serial": "SN-3005", "part_number": "P".repeat(201), "sensor_class": "navigation"}),
        )
        .await,
        422,
        "invalid-field",
        "part_number",
    )
    .await;
    assert_problem(
        app.post_json(
            "/v1/units/SN-3004/compensation/1/publish",
            json!({"work_order": "W".repeat(201)}),
        )
        .await,
        422,
        "invalid-field",
        "work_order",
    )
    .await;
    // Dot segments and hidden names are no serials.
    for serial in [".", "..", ".SN-1"] {
        assert_problem(
            app.post_json(
                "/v1/units",
                json!({"serial": serial, "part_number": "P", "sensor_class": "navigation"}),
            )
            .await,
            422,
            "invalid-identifier",
            "starting with a letter or digit",
        )
        .await;
    }
    // 409: the log's aircraft (UR-PSA) is not where the unit was installed at started_at
    // (an hour from now: after the installation, within the day ahead a clock may be off).
    let soon = (time::OffsetDateTime::now_utc() + time::Duration::HOUR)
        .replace_nanosecond(0)
        .unwrap()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap();
    let mut later = flight_log_of(&Flight {
        format: LogFormat::Csv,
        ..Flight::new("SN-3003", &soon, BiasSet::named("table2:1").unwrap()).on("UR-PSA")
    });
    later.truncate(200_000);
    let v = assert_problem(
        app.upload("SN-3003", zstd(&later), "application/zstd")
            .await,
        409,
        "aircraft-mismatch",
        "UR-PSC",
    )
    .await;
    assert_eq!(v["field"], "aircraft");
    // 413: over the compressed limit, refused from Content-Length before the body is sent:
    // the client waits with `Expect: 100-continue` and never gets a `100 Continue`.
    let addr = app.base.trim_start_matches("http://").to_string();
    let head = format!(
        "POST /v1/units/SN-3003/flights HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {ADMIN_TOKEN}\r\nContent-Type: text/csv\r\nContent-Length: {}\r\nExpect: 100-continue\r\n\r\n",
        2 << 20
    );
    let (status, text) = head_only(&addr, &head).await;
    assert_eq!(status, 413, "{text}");
    assert!(!text.contains("100 Continue"), "{text}");
    assert!(
        text.contains("application/problem+json")
            && text.contains("urn:recal:problem:payload-too-large"),
        "{text}"
    );
    // The same for an unknown unit: 404 before any byte of the body.
    let head = format!(
        "POST /v1/units/SN-NONE/flights HTTP/1.1\r\nHost: {addr}\r\nAuthorization: Bearer {ADMIN_TOKEN}\r\nContent-Type: text/csv\r\nContent-Length: 1000\r\nExpect: 100-continue\r\n\r\n"
    );
    let (status, text) = head_only(&addr, &head).await;
    assert_eq!(status, 404, "{text}");
    assert!(!text.contains("100 Continue"), "{text}");
    // 415: not a log's media type.
    assert_problem(
        app.upload("SN-3003", b"{}".to_vec(), "application/json")
            .await,
        415,
        "unsupported-media-type",
        "not a flight log",
    )
    .await;
    // 422: a compensation value beyond its bound; publishing without a work order.
    let r = app.post_json("/v1/units/SN-3003/compensation", json!({"values": {"gyro_drift_deg_h": {"x": 5.0, "y": 0.0, "z": 0.0}, "accel_bias_ug": {"x": 0.0, "y": 0.0, "z": 0.0}}})).await;
    let v = assert_problem(r, 422, "value-out-of-bounds", "gyro_drift_deg_h.x").await;
    assert_eq!(v["field"], "gyro_drift_deg_h.x");
    let version = app.propose("SN-3003", [0.01, 0.0, 0.0], [0.0; 3]).await;
    assert_problem(
        app.publish("SN-3003", version, " ").await,
        422,
        "work-order-required",
        "work-order",
    )
    .await;
    // axum's own rejections are problems too: bad JSON, missing field, wrong content type.
    let r = app
        .client
        .post(app.url("/v1/aircraft"))
        .header("content-type", "application/json")
        .body("{oops")
        .send()
        .await
        .unwrap();
    assert_problem(r, 400, "malformed-json", "").await;
    // One key twice is ambiguous (which was meant?): refused, naming the key, at any depth.
    for body in [
        r#"{"registration": "UR-DUP", "registration": "UR-DUQ", "aircraft_type": "A320"}"#,
        r#"{"values": {"gyro_drift_deg_h": {"x": 0.0, "x": 0.01, "y": 0.0, "z": 0.0}}}"#,
    ] {
        let r = app
            .client
            .post(app.url("/v1/aircraft"))
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap();
        let v = assert_problem(r, 422, "duplicate-json-key", "duplicate key").await;
        assert!(v["detail"].as_str().unwrap().contains("column"), "{v}");
        assert!(v["field"] == "registration" || v["field"] == "x", "{v}");
    }
    // A body is an object: serde alone would build a struct from an array of its fields
    // (`[null, null]` as an installation request, which removed the unit's installation).
    for (method, path, body) in [
        (
            reqwest::Method::PUT,
            "/v1/units/SN-3003/installation",
            "[null, null]",
        ),
        (
            reqwest::Method::POST,
            "/v1/aircraft",
            r#"["UR-ARR", "A320"]"#,
        ),
        (reqwest::Method::POST, "/v1/aircraft", "42"),
    ] {
        let r = app
            .client
            .request(method, app.url(path))
            .header("content-type", "application/json")
            .body(body)
            .send()
            .await
            .unwrap();
        assert_problem(r, 422, "invalid-json-body", "must be a JSON object").await;
    }
    let r = app
        .client
        .post(app.url("/v1/aircraft"))
        .header(
            "content-type",
            "application/merge-patch+json; charset=utf-8",
        )
        .body(r#"{"registration": "UR-PLUS", "aircraft_type": "A320"}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "a +json media type is JSON");
    assert_problem(
        app.post_json("/v1/aircraft", json!({"registration": "X"}))
            .await,
        422,
        "invalid-json-body",
        "aircraft_type",
    )
    .await;
    let r = app
        .client
        .post(app.url("/v1/aircraft"))
        .body("registration=X")
        .send()
        .await
        .unwrap();
    assert_problem(r, 415, "unsupported-media-type", "").await;
    assert_problem(
        app.get("/v1/units/SN-3003/flights?limit=0").await,
        400,
        "invalid-query",
        "limit",
    )
    .await;
    let r = app
        .client
        .delete(app.url("/v1/aircraft"))
        .send()
        .await
        .unwrap();
    assert_problem(r, 405, "method-not-allowed", "").await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_queue_answers_503_with_retry_after() {
    let app = spawn_app_with(|c| {
        c.queue_limit = 0;
    })
    .await;
    app.unit_on_aircraft("SN-4004", "UR-PSD").await;
    let r = app
        .upload("SN-4004", b"# recal-log: 1\n".to_vec(), "text/csv")
        .await;
    assert_eq!(r.headers()["retry-after"], "30");
    assert_problem(r, 503, "queue-full", "waiting").await;
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_log_without_a_final_rest_window_ends_rejected_saying_which() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-5005", "UR-PSE").await;
    let log = flight_log(
        "SN-5005",
        "2026-12-01T06:00:00Z",
        "table2:1",
        Some(47.0),
        LogFormat::Binary,
    );
    let r = app.upload("SN-5005", zstd(&log), "application/zstd").await;
    assert_eq!(r.status(), 202);
    let f = app
        .wait_done(r.headers()["location"].to_str().unwrap())
        .await;
    assert_eq!(f["status"], "rejected");
    assert_eq!(f["problem_type"], "urn:recal:problem:no-final-rest-window");
    assert!(
        f["reason"]
            .as_str()
            .unwrap()
            .contains("no final rest window: the last 4"),
        "{f}"
    );
    assert!(f["estimate"].is_null());
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_served_openapi_document_is_the_committed_one_and_matches_the_code() {
    let committed =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/openapi/openapi.json"))
            .unwrap();
    assert!(
        recal::service::app::openapi_document().unwrap() == committed,
        "openapi/openapi.json is stale: regenerate with `cargo run --release -- openapi > openapi/openapi.json`"
    );
    let app = spawn_app().await;
    let served = app.get("/openapi.json").await.text().await.unwrap();
    assert_eq!(served, committed);
    let doc: Value = serde_json::from_str(&committed).unwrap();
    // One server, relative: the document never bakes in a host, clients resolve `/` against
    // where they fetched it (redocly's `no-empty-servers` wants the entry).
    assert_eq!(
        doc["servers"].as_array().map(Vec::len),
        Some(1),
        "{}",
        doc["servers"]
    );
    assert_eq!(doc["servers"][0]["url"], "/");
    for path in [
        "/v1/units/{serial}/flights",
        "/v1/units/{serial}/compensation",
        "/healthz",
    ] {
        assert!(doc["paths"].get(path).is_some(), "{path} undocumented");
    }
    for (path, status) in [
        ("/v1/units/{serial}/flights", "413"),
        ("/v1/units/{serial}/flights", "503"),
        ("/v1/units/{serial}/flights", "415"),
    ] {
        assert!(
            doc["paths"][path]["post"]["responses"]
                .get(status)
                .is_some(),
            "{path} {status}"
        );
    }
    // The docs work offline: the page and its assets come from this server.
    for p in [
        "/docs/",
        "/docs/swagger-ui.css",
        "/docs/swagger-ui-bundle.js",
    ] {
        let r = app.get(p).await;
        assert_eq!(r.status(), 200, "{p}");
    }
    // Public, and `/docs` leads to the page (a client without a key, following redirects).
    let r = reqwest::get(app.url("/docs")).await.unwrap();
    assert_eq!(r.status(), 200, "/docs follows to the page");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readiness_health_and_metrics_answer_from_the_first_request() {
    let app = spawn_app().await;
    let r: Value = app.get("/readyz").await.json().await.unwrap();
    assert_eq!(r["status"], "ready");
    assert_eq!(r["workers"], 2);
    assert_eq!(app.get("/healthz").await.status(), 200);
    app.get("/v1/units").await;
    let m = app.get("/metrics").await.text().await.unwrap();
    for name in [
        "recal_http_requests_total",
        "recal_http_request_duration_seconds",
        "recal_queue_depth",
    ] {
        assert!(m.contains(name), "{name} missing from /metrics");
    }
    // Prometheus conventions: every family has HELP and TYPE, `_total` only on counters,
    // no two families sharing a name once `_total` is taken off, the build named.
    let families: Vec<(&str, &str)> = m
        .lines()
        .filter_map(|l| l.strip_prefix("# TYPE "))
        .filter_map(|l| l.split_once(' '))
        .collect();
    assert!(families.len() >= 4, "{m}");
    for (name, kind) in &families {
        assert!(
            m.lines().any(|l| l.starts_with(&format!("# HELP {name} "))),
            "{name} has no HELP"
        );
        assert_eq!(
            name.ends_with("_total"),
            *kind == "counter",
            "{name} is a {kind}"
        );
        let base = name.trim_end_matches("_total");
        assert_eq!(
            families
                .iter()
                .filter(|(n, _)| n.trim_end_matches("_total") == base)
                .count(),
            1,
            "{base} is two families"
        );
    }
    assert!(m.contains("recal_build_info{version=\""), "{m}");
    assert!(m.contains("le=\"0.0001\""), "buckets from 100 µs: {m}");
    assert!(
        app.get("/v1/units")
            .await
            .headers()
            .contains_key("x-request-id")
    );
    app.stop().await;
}

/// RFC 3339 of `now + h` hours, whole seconds.
fn hours_from_now(h: f64) -> String {
    let t = time::OffsetDateTime::now_utc() + time::Duration::seconds_f64(h * 3600.0);
    t.replace_nanosecond(0)
        .unwrap()
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_log_off_any_installation_needs_a_registered_aircraft_and_installations_can_be_dated_back()
 {
    let app = spawn_app().await;
    let unit = |serial: &str| {
        app.post_json(
            "/v1/units",
            json!({"serial": serial, "part_number": "HG-9900", "sensor_class": "navigation"}),
        )
    };
    assert_eq!(unit("SN-2020").await.status(), 201);
    assert_eq!(unit("SN-2021").await.status(), 201);
    let log = |started: &str, reg: &str| {
        flight_log_of(&Flight::new("SN-2020", started, BiasSet::named("table2:1").unwrap()).on(reg))
    };
    // Installed nowhere and the aircraft unknown: 409, no file.
    let v = assert_problem(
        app.upload(
            "SN-2020",
            log(&hours_from_now(-6.0), "UR-NEW"),
            "application/octet-stream",
        )
        .await,
        409,
        "aircraft-unknown",
        "UR-NEW",
    )
    .await;
    assert_eq!(v["field"], "aircraft", "{v}");
    assert_eq!(app.files_in("logs"), (0, 0));
    // Registered (in other letters: registrations are one regardless of case): accepted.
    let r = app
        .post_json(
            "/v1/aircraft",
            json!({"registration": "ur-new", "aircraft_type": "A321"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let r = app
        .upload(
            "SN-2020",
            log(&hours_from_now(-6.0), "UR-NEW"),
            "application/octet-stream",
        )
        .await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());

    // The installation entered after the fact, dated back three hours.
    let install = |serial: &str, body: Value| {
        app.client
            .put(app.url(&format!("/v1/units/{serial}/installation")))
            .json(&body)
            .send()
    };
    let three_h_ago = hours_from_now(-3.0);
    let r = install(
        "SN-2020",
        json!({"aircraft_registration": "ur-new", "position": 1, "installed_at": three_h_ago}),
    )
    .await
    .unwrap();
    assert_eq!(r.status(), 200);
    let state: Value = r.json().await.unwrap();
    assert_eq!(state["current"]["installed_at"], three_h_ago, "{state}");
    // A take-off inside it is checked against it: another aircraft is 409 even though
    // registered, the installation's own is accepted.
    let r = app
        .post_json(
            "/v1/aircraft",
            json!({"registration": "UR-OTH", "aircraft_type": "A321"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    assert_problem(
        app.upload(
            "SN-2020",
            log(&hours_from_now(-2.0), "UR-OTH"),
            "application/octet-stream",
        )
        .await,
        409,
        "aircraft-mismatch",
        "ur-new",
    )
    .await;
    let r = app
        .upload(
            "SN-2020",
            log(&hours_from_now(-2.0), "UR-NEW"),
            "application/octet-stream",
        )
        .await;
    assert_eq!(r.status(), 202, "{}", r.text().await.unwrap());

    // Times out of bounds are 422 naming the field; history never overlaps (409).
    for (t, says) in [
        (hours_from_now(1.0), "is after"),
        ("1999-12-31T00:00:00Z".to_string(), "before 2000-01-01"),
        ("yesterday".to_string(), "RFC 3339"),
    ] {
        let r = install(
            "SN-2020",
            json!({"aircraft_registration": "UR-OTH", "position": 1, "installed_at": t}),
        )
        .await
        .unwrap();
        let v = assert_problem(r, 422, "invalid-field", says).await;
        assert_eq!(v["field"], "installed_at", "{v}");
    }
    let r = install(
        "SN-2020",
        json!({"aircraft_registration": "UR-OTH", "position": 1, "installed_at": hours_from_now(-4.0)}),
    )
    .await
    .unwrap();
    assert_problem(r, 409, "conflict", "does not overlap").await;
    // Another unit cannot take the position from before SN-2020 left it.
    let r = install(
        "SN-2021",
        json!({"aircraft_registration": "UR-NEW", "position": 1, "installed_at": hours_from_now(-1.0)}),
    )
    .await
    .unwrap();
    assert_problem(r, 409, "conflict", "SN-2020").await;
    let half_h_ago = hours_from_now(-0.5);
    let r = install("SN-2020", json!({"installed_at": half_h_ago}))
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "removed, dated back");
    let state: Value = r.json().await.unwrap();
    assert!(state["current"].is_null(), "{state}");
    assert_eq!(state["history"][0]["removed_at"], half_h_ago, "{state}");
    let r = install(
        "SN-2021",
        json!({"aircraft_registration": "UR-NEW", "position": 1, "installed_at": hours_from_now(-1.0)}),
    )
    .await
    .unwrap();
    assert_problem(r, 409, "conflict", "until").await;
    let r = install(
        "SN-2021",
        json!({"aircraft_registration": "UR-NEW", "position": 1, "installed_at": hours_from_now(-0.25)}),
    )
    .await
    .unwrap();
    assert_eq!(r.status(), 200);
    // A reset dated out of bounds is refused the same way.
    let r = app
        .post_json(
            "/v1/units/SN-2021/events",
            json!({"kind": "bench_calibration", "work_order": "WO-9", "occurred_at": "9999-12-31T00:00:00Z"}),
        )
        .await;
    let v = assert_problem(r, 422, "invalid-field", "is after").await;
    assert_eq!(v["field"], "occurred_at", "{v}");
    app.stop().await;
}

/// Writes `raw` to a fresh connection and reads until the server closes it or 10 s pass.
async fn raw_exchange(addr: &str, raw: &[u8]) -> String {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    // The server may answer (and close) before it has read everything: a write error then
    // is the answer arriving early, not a failure.
    let _ = s.write_all(raw).await;
    let mut got = Vec::new();
    let _ = tokio::time::timeout(std::time::Duration::from_secs(10), s.read_to_end(&mut got)).await;
    String::from_utf8_lossy(&got).to_string()
}

fn chunked(body: &[u8]) -> Vec<u8> {
    let mut out = Vec::new();
    for c in body.chunks(64 << 10) {
        out.extend_from_slice(format!("{:x}\r\n", c.len()).as_bytes());
        out.extend_from_slice(c);
        out.extend_from_slice(b"\r\n");
    }
    out.extend_from_slice(b"0\r\n\r\n");
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_over_size_body_is_payload_too_large_chunked_or_not_and_hyper_answers_its_own_bare() {
    let app = spawn_app_with(|c| c.max_upload_mb = 1).await;
    app.unit_on_aircraft("SN-BIG", "UR-BIG").await;
    let addr = app.base.trim_start_matches("http://").to_string();
    let auth = format!("Authorization: Bearer {ADMIN_TOKEN}\r\n");
    let is_413_problem = |text: &str| {
        text.starts_with("HTTP/1.1 413")
            && text.contains("application/problem+json")
            && text.contains("urn:recal:problem:payload-too-large")
    };
    // A JSON body over the 2 MiB JSON limit, declared and chunked.
    let json = format!("{{\"note\":\"{}\"}}", "a".repeat(3 << 20));
    for framing in ["declared", "chunked"] {
        let mut raw = format!(
            "POST /v1/units/SN-BIG/compensation HTTP/1.1\r\nHost: x\r\n{auth}Content-Type: application/json\r\n"
        )
        .into_bytes();
        if framing == "declared" {
            raw.extend_from_slice(format!("Content-Length: {}\r\n\r\n", json.len()).as_bytes());
            raw.extend_from_slice(json.as_bytes());
        } else {
            raw.extend_from_slice(b"Transfer-Encoding: chunked\r\n\r\n");
            raw.extend_from_slice(&chunked(json.as_bytes()));
        }
        let text = raw_exchange(&addr, &raw).await;
        assert!(
            is_413_problem(&text),
            "JSON {framing}: {}",
            &text[..text.len().min(600)]
        );
    }
    // An upload over the 1 MiB compressed cap, chunked (no Content-Length to refuse it by).
    let log = flight_log(
        "SN-BIG",
        "2026-12-01T06:00:00Z",
        "table2:1",
        None,
        LogFormat::Csv,
    );
    assert!(log.len() > 2 << 20, "{}", log.len());
    let mut raw = format!(
        "POST /v1/units/SN-BIG/flights HTTP/1.1\r\nHost: x\r\n{auth}Content-Type: text/csv\r\nTransfer-Encoding: chunked\r\n\r\n"
    )
    .into_bytes();
    raw.extend_from_slice(&chunked(&log));
    let text = raw_exchange(&addr, &raw).await;
    assert!(
        is_413_problem(&text),
        "chunked upload: {}",
        &text[..text.len().min(600)]
    );
    // Before any handler, hyper answers alone — bare, empty, and closing (README says so):
    // a head over its limits is 431, a head that does not parse 400.
    let many = (0..200)
        .map(|i| format!("X-H{i}: v\r\n"))
        .collect::<String>();
    let text = raw_exchange(
        &addr,
        format!("GET /healthz HTTP/1.1\r\nHost: x\r\n{many}\r\n").as_bytes(),
    )
    .await;
    assert!(text.starts_with("HTTP/1.1 431"), "{text}");
    assert!(
        text.contains("content-length: 0") && text.contains("connection: close"),
        "{text}"
    );
    let text = raw_exchange(
        &addr,
        b"POST /v1/aircraft HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\nContent-Length: 7\r\n\r\nhello",
    )
    .await;
    assert!(text.starts_with("HTTP/1.1 400"), "{text}");
    assert!(
        text.contains("content-length: 0") && text.contains("connection: close"),
        "{text}"
    );
    // Nothing was stored by any of it.
    let page: Value = app
        .get("/v1/units/SN-BIG/flights")
        .await
        .json()
        .await
        .unwrap();
    assert!(page["items"].as_array().unwrap().is_empty(), "{page}");
    app.stop().await;
}

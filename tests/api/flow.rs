//! The whole flow of one unit through the service, as a maintenance engineer and the unit
//! itself live it: register, upload, estimate, propose, publish, power up, revoke.

use super::support::*;
use recal::log::LogFormat;
use serde_json::{Value, json};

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
    // The publish recorded the unit as found: the fused state and the last flight's own
    // estimate, each with σ, per observable sensor.
    let found = &approved["as_found"];
    assert_eq!(found["last_flight_id"], flight["id"]);
    let sensors: Vec<&str> = found["last_flight"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["sensor"].as_str().unwrap())
        .collect();
    assert_eq!(
        sensors,
        ["gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_z"]
    );
    let gx = &found["last_flight"][0];
    assert_eq!(gx["value"], flight["estimate"]["gyro_drift_deg_h"]["x"]);
    assert_eq!(
        gx["sigma"],
        flight["estimate"]["sigma"]["gyro_drift_deg_h"]["x"]
    );
    let fused_gx = &found["fused"][0];
    assert!(
        (fused_gx["value"].as_f64().unwrap() - gx["value"].as_f64().unwrap()).abs()
            < 3.0 * gx["sigma"].as_f64().unwrap(),
        "one fused flight: the fused state is near its estimate: {found}"
    );
    assert!(fused_gx["sigma"].as_f64().unwrap() > 0.0);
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
    assert!(
        set.get("as_found").is_none(),
        "a unit gets the values, not the record"
    );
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
    // Oldest last: the fleet filter's own proposal after the fused flight, superseded by the
    // first publish (versions only grow); the first publish retired by the second.
    assert_eq!(statuses, ["published", "revoked", "retired", "superseded"]);
    assert_eq!(history[3]["superseded_by"], v1);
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
    // A superseded proposal is refused at once — not taken as an approval request — and the
    // refusal names the version that replaced it.
    let fused = history[3]["version"].as_i64().unwrap();
    assert_problem(
        app.publish("SN-1001", fused, "WO-4").await,
        409,
        "conflict",
        &format!("superseded by version {v1}"),
    )
    .await;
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

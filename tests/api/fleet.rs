//! Fleet routes over HTTP: trend (JSON and CSV), reset events, alerts, fleet trends.

use super::support::*;
use recal::log::LogFormat;
use serde_json::{Value, json};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trend_reset_and_alerts_follow_a_units_flights() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-7007", "UR-PSG").await;
    for (day, set) in [(1, "table1:1"), (2, "table1:1"), (3, "table1:1")] {
        let log = flight_log(
            "SN-7007",
            &format!("2026-11-0{day}T06:00:00Z"),
            set,
            None,
            LogFormat::Binary,
        );
        let r = app.upload("SN-7007", zstd(&log), "application/zstd").await;
        assert_eq!(r.status(), 202);
        let f = app
            .wait_done(r.headers()["location"].to_str().unwrap())
            .await;
        assert_eq!(f["status"], "done");
    }
    let t: Value = app
        .get("/v1/units/SN-7007/trend")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(t["time_base"], "sum of logged durations");
    assert_eq!(t["flights_fused"], 3, "{t}");
    let sensors = t["sensors"].as_array().unwrap();
    assert_eq!(sensors.len(), 5);
    let gx = &sensors[0];
    assert_eq!(gx["sensor"], "gyro_x");
    assert_eq!(gx["history"].as_array().unwrap().len(), 3);
    let hours: Vec<f64> = gx["history"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["operating_hours"].as_f64().unwrap())
        .collect();
    assert!(
        hours[0] == 0.0 && (hours[1] - 1.0).abs() < 0.01 && (hours[2] - 2.0).abs() < 0.01,
        "{hours:?}"
    );
    // Noise-free flights of table1:1: the fused gyro X is its 0.03 °/h, inside 3σ.
    let cur = &gx["current"];
    assert!(
        (cur["value"].as_f64().unwrap() - 0.03).abs()
            < 3.0 * cur["sigma"].as_f64().unwrap().max(1e-4),
        "{cur}"
    );
    assert!(gx["forecast"]["status"].is_string());
    // CSV by Accept.
    let r = app
        .client
        .get(app.url("/v1/units/SN-7007/trend"))
        .header("accept", "text/csv")
        .send()
        .await
        .unwrap();
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/csv")
    );
    let csv = r.text().await.unwrap();
    assert!(csv.starts_with("unit_serial,sensor,unit,flight_id"));
    assert_eq!(csv.lines().count(), 1 + 5 * 3);
    // Accel X of table1:1 is 40 µg against a 100 µg limit: not over it; alerts name their unit.
    let alerts: Value = app.get("/v1/fleet/alerts").await.json().await.unwrap();
    for a in alerts.as_array().unwrap() {
        assert_eq!(a["unit_serial"], "SN-7007");
        assert!(a["kind"].is_string() && a["reason"].is_string() && a["since"].is_string());
    }
    // The logs are from early November: the unit is reported silent.
    assert!(
        alerts
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["kind"] == "silent_unit"),
        "{alerts}"
    );
    // A flight far from the unit's history (400 µg of accel X instead of 40) fails the gate:
    // kept, marked suspect, not fused, and alerted.
    let odd = flight_log(
        "SN-7007",
        "2026-11-03T18:00:00Z",
        "table2:10",
        None,
        LogFormat::Binary,
    );
    let r = app.upload("SN-7007", zstd(&odd), "application/zstd").await;
    let f = app
        .wait_done(r.headers()["location"].to_str().unwrap())
        .await;
    assert_eq!(f["status"], "done");
    let f: Value = app
        .get(&format!("/v1/flights/{}", f["id"].as_str().unwrap()))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(f["estimate"]["quality"]["verdict"], "suspect", "{f}");
    assert!(
        f["estimate"]["quality"]["reasons"]
            .to_string()
            .contains("χ² gate")
    );
    let t: Value = app
        .get("/v1/units/SN-7007/trend")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(t["flights_fused"], 3);
    assert_eq!(t["flights_suspect"], 1);
    let alerts: Value = app.get("/v1/fleet/alerts").await.json().await.unwrap();
    assert!(
        alerts
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["kind"] == "suspect_estimate"),
        "{alerts}"
    );
    // A reset publishes a new version and re-initialises the filter.
    let r = app.post_json("/v1/units/SN-7007/events", json!({"kind": "sensor_replaced", "occurred_at": "2026-11-04T00:00:00Z", "work_order": "WO-9"})).await;
    assert_eq!(r.status(), 201);
    let ev: Value = r.json().await.unwrap();
    assert_eq!(ev["published"]["status"], "published");
    let set: Value = app
        .get("/v1/units/SN-7007/compensation")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(set["version"], ev["published"]["version"]);
    let t: Value = app
        .get("/v1/units/SN-7007/trend")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(t["resets"], 1);
    // The reset closed the suspect alert of the flight before it.
    let alerts: Value = app.get("/v1/fleet/alerts").await.json().await.unwrap();
    assert!(
        !alerts
            .as_array()
            .unwrap()
            .iter()
            .any(|a| a["kind"] == "suspect_estimate"),
        "{alerts}"
    );
    assert!(t["mean_nis"].is_null(), "nothing fused since the reset");
    assert_problem(
        app.post_json(
            "/v1/units/SN-7007/events",
            json!({"kind": "coffee", "work_order": "WO"}),
        )
        .await,
        422,
        "invalid-field",
        "kind",
    )
    .await;
    let groups: Value = app.get("/v1/fleet/trends").await.json().await.unwrap();
    assert_eq!(groups.as_array().unwrap().len(), 5);
    assert_eq!(groups[0]["part_number"], "HG-9900");
    app.stop().await;
}

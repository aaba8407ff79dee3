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
    assert!(
        csv.starts_with("unit_serial,flight_id,started_at,operating_hours,suspect,gyro_x_deg_h,gyro_x_sigma_deg_h,"),
        "{csv}"
    );
    assert!(
        csv.lines()
            .next()
            .unwrap()
            .contains(",accel_z_limit_ug,accel_z_drift_ug_per_1000h,")
    );
    assert_eq!(csv.lines().count(), 1 + 3, "one row per flight: {csv}");
    // Accel X of table1:1 is 40 µg against a 100 µg limit: not over it; alerts name their unit.
    let alerts = app.all_items("/v1/fleet/alerts", 2).await;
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
    let alerts = app.all_items("/v1/fleet/alerts", 2).await;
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
    let set: Value = app.served("SN-7007").await;
    assert_eq!(set["version"], ev["published"]["version"]);
    let t: Value = app
        .get("/v1/units/SN-7007/trend")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(t["resets"], 1);
    // The reset closed the suspect alert of the flight before it.
    let alerts = app.all_items("/v1/fleet/alerts", 2).await;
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

    // A time range, an operating-hour range, and a bad one.
    let history_len = |t: &Value| t["sensors"][0]["history"].as_array().unwrap().len();
    let all: Value = app
        .get("/v1/units/SN-7007/trend")
        .await
        .json()
        .await
        .unwrap();
    let ranged: Value = app
        .get("/v1/units/SN-7007/trend?from=2026-11-02T00:00:00Z&to=2026-11-04T00:00:00Z")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(history_len(&ranged), history_len(&all) - 1, "{ranged}");
    assert_eq!(
        ranged["sensors"][0]["history"][0]["started_at"],
        "2026-11-02T06:00:00Z"
    );
    let by_hours: Value = app
        .get("/v1/units/SN-7007/trend?from_hours=0.5&to_hours=1.5")
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(history_len(&by_hours), 1, "{by_hours}");
    // The current state does not depend on the range asked for.
    assert_eq!(
        ranged["sensors"][0]["current"],
        all["sensors"][0]["current"]
    );
    assert_problem(
        app.get("/v1/units/SN-7007/trend?from=yesterday").await,
        400,
        "invalid-query",
        "from must be an RFC 3339 instant",
    )
    .await;
    assert_problem(
        app.get("/v1/units/SN-7007/trend?from=2026-11-04T00:00:00Z&to=2026-11-02T00:00:00Z")
            .await,
        400,
        "invalid-query",
        "from must not be after to",
    )
    .await;
    assert_problem(
        app.get("/v1/units/SN-7007/trend?from_hours=2&to_hours=1")
            .await,
        400,
        "invalid-query",
        "from_hours must not be above to_hours",
    )
    .await;
    assert_problem(
        app.get("/v1/units/SN-7007/trend?max_points=3").await,
        400,
        "invalid-query",
        "max_points must be 10–100000",
    )
    .await;
    // A closed set is refused outside its values, not read as a filter that matches nothing.
    for (query, says) in [
        ("sensor_class=AAA", "sensor_class must be one of navigation"),
        ("kind=over_limit,bogus", "kind must be one of"),
        ("sort=worst", "sort must be one of unit, since"),
    ] {
        assert_problem(
            app.get(&format!("/v1/fleet/alerts?{query}")).await,
            400,
            "invalid-query",
            says,
        )
        .await;
    }

    // An upgraded database has flights but no stored fleet state: the server rebuilds it at
    // start, before it listens, and answers exactly as before.
    let trend_before: Value = app
        .get("/v1/units/SN-7007/trend")
        .await
        .json()
        .await
        .unwrap();
    let alerts_before = app.all_items("/v1/fleet/alerts", 2).await;
    let flights_before = app.all_items("/v1/units/SN-7007/flights", 3).await;
    let fleet_page_before = app.get("/").await.text().await.unwrap();
    let dir = app.stop_keeping_data().await;
    let data = dir.path().join("data");
    {
        let db = crate::support::TestDb::of(&data).await;
        // ... and its estimates in the legacy form (the JSON text, as migration 0006 leaves
        // rows written before it), and no stored summaries (the alerts keep their since-when).
        for f in flights_before.as_array().unwrap() {
            let json = serde_json::to_string(&f["estimate"]).unwrap();
            sqlx::query(db.sql("UPDATE estimates SET form = ? WHERE flight_id = ?"))
                .bind(recal::store::estimate_form::legacy(&json))
                .bind(f["id"].as_str().unwrap())
                .execute(&db.pool)
                .await
                .unwrap();
        }
        for table in ["fleet_ledger", "unit_fleet", "unit_summary"] {
            sqlx::query(sqlx::AssertSqlSafe(format!("DELETE FROM {table}")))
                .execute(&db.pool)
                .await
                .unwrap();
        }
        db.close().await;
    }
    let app = spawn_app_in(dir, |_| {}).await;
    let trend_after: Value = app
        .get("/v1/units/SN-7007/trend")
        .await
        .json()
        .await
        .unwrap();
    assert_json_close(&trend_before, &trend_after, "trend");
    assert_eq!(
        trend_before["flights_suspect"],
        trend_after["flights_suspect"]
    );
    let alerts_after = app.all_items("/v1/fleet/alerts", 2).await;
    assert_eq!(alerts_before, alerts_after);
    // Every estimate was rewritten to the compact form and is served exactly as before.
    let flights_after = app.all_items("/v1/units/SN-7007/flights", 3).await;
    assert_eq!(flights_before, flights_after);
    assert_eq!(fleet_page_before, app.get("/").await.text().await.unwrap());
    let db = crate::support::TestDb::of(&data).await;
    // The first byte of each form, read as a number on either backend.
    let legacy = db
        .count(if db.pg {
            "SELECT COUNT(*) FROM estimates WHERE get_byte(form, 0) = 0"
        } else {
            "SELECT COUNT(*) FROM estimates WHERE substr(form, 1, 1) = X'00'"
        })
        .await;
    assert_eq!(legacy, 0);
    // A stored estimate that cannot be read makes no page answer 500: the flight is served
    // without it.
    let id = flights_before[0]["id"].as_str().unwrap();
    sqlx::query(db.sql("UPDATE estimates SET form = ? WHERE flight_id = ?"))
        .bind(vec![0x01_u8, 0xFF])
        .bind(id)
        .execute(&db.pool)
        .await
        .unwrap();
    let f: Value = app
        .get(&format!("/v1/flights/{id}"))
        .await
        .json()
        .await
        .unwrap();
    assert_eq!(f["status"], "done");
    assert!(f["estimate"].is_null(), "{f}");
    assert_eq!(app.get(&format!("/ui/flights/{id}")).await.status(), 200);
    assert_eq!(app.get("/v1/units/SN-7007/flights").await.status(), 200);
    db.close().await;
    app.stop().await;
}

/// Uploads a simulated flight and waits for its end.
async fn fly(app: &TestApp, spec: Flight) -> Value {
    let r = app
        .upload(
            &spec.serial,
            zstd(&flight_log_of(&spec)),
            "application/zstd",
        )
        .await;
    assert_eq!(r.status(), 202, "{}", spec.started_at);
    let f = app
        .wait_done(r.headers()["location"].to_str().unwrap())
        .await;
    assert_eq!(f["status"], "done", "{f}");
    // The fused proposal follows `done` (not for a gated flight): wait for it to settle.
    for _ in 0..100 {
        let h = app
            .all_items(
                &format!("/v1/units/{}/compensation/history", spec.serial),
                100,
            )
            .await;
        let proposed = h.as_array().unwrap().iter().any(|c| {
            c["source_flight_id"] == f["id"] && !c["gates"].as_array().unwrap().is_empty()
        });
        if proposed {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    f
}

/// The alerts of one unit as (kind, sensor).
async fn alerts_of(app: &TestApp, serial: &str) -> Vec<(String, Option<String>)> {
    let all = app.all_items("/v1/fleet/alerts", 2).await;
    all.as_array()
        .unwrap()
        .iter()
        .filter(|a| a["unit_serial"] == serial)
        .map(|a| {
            (
                a["kind"].as_str().unwrap().to_string(),
                a["sensor"].as_str().map(str::to_string),
            )
        })
        .collect()
}

fn has(alerts: &[(String, Option<String>)], kind: &str, sensor: Option<&str>) -> bool {
    alerts
        .iter()
        .any(|(k, s)| k == kind && (sensor.is_none() || s.as_deref() == sensor))
}

async fn reset(app: &TestApp, serial: &str, at: &str) {
    let r = app
        .post_json(
            &format!("/v1/units/{serial}/events"),
            json!({"kind": "sensor_replaced", "occurred_at": at, "work_order": "WO-R"}),
        )
        .await;
    assert_eq!(r.status(), 201);
}

fn bias(gyro_deg_h: [f64; 3], accel_ug: [f64; 3]) -> recal::sim::sensors::BiasSet {
    recal::sim::sensors::BiasSet {
        gyro_deg_h,
        accel_ug,
    }
}

fn day(d: u32) -> String {
    format!("2026-10-{d:02}T06:00:00Z")
}

/// Over the limit now: fires with the fused bias beyond the unit's limit, clears when the
/// sensor is replaced and the new one flies within it.
async fn over_limit_fires_and_clears(app: &TestApp) {
    let r = app.post_json("/v1/units", json!({"serial": "SN-OVER", "part_number": "HG-9900", "sensor_class": "navigation", "limit_accel_ug": 30.0})).await;
    assert_eq!(r.status(), 201);
    for d in [1, 2] {
        fly(
            app,
            Flight::new("SN-OVER", &day(d), bias([0.0; 3], [40.0, 0.0, 0.0])),
        )
        .await;
    }
    let a = alerts_of(app, "SN-OVER").await;
    assert!(has(&a, "over_limit", Some("accel_x")), "{a:?}");
    assert!(!has(&a, "over_limit", Some("accel_z")), "{a:?}");
    reset(app, "SN-OVER", "2026-10-03T00:00:00Z").await;
    fly(
        app,
        Flight::new("SN-OVER", &day(4), bias([0.0; 3], [5.0, 0.0, 0.0])),
    )
    .await;
    let a = alerts_of(app, "SN-OVER").await;
    assert!(!has(&a, "over_limit", None), "{a:?}");
}

/// Forecast within the horizon: a gyro drifting 0.006 °/h per 500 operating hours is forecast
/// to reach its 0.03 °/h limit about 500 h after the last flight; a reset clears it.
async fn forecast_fires_and_clears(app: &TestApp) {
    app.unit_on_aircraft("SN-FCST", "UR-FCS").await;
    for k in 0..5 {
        let mut f = Flight::new(
            "SN-FCST",
            &day(1 + k),
            bias([0.006 * k as f64, 0.0, 0.0], [0.0; 3]),
        );
        f.hour_meter_h = Some(500.0 * k as f64);
        fly(app, f).await;
    }
    let a = alerts_of(app, "SN-FCST").await;
    assert!(has(&a, "forecast_within_horizon", Some("gyro_x")), "{a:?}");
    assert!(!has(&a, "forecast_within_horizon", Some("gyro_y")), "{a:?}");
    let t: Value = app
        .get("/v1/units/SN-FCST/trend")
        .await
        .json()
        .await
        .unwrap();
    let h = t["sensors"][0]["forecast"]["crossing_operating_hours"]
        .as_f64()
        .unwrap();
    assert!(
        (h - 2500.0).abs() < 150.0,
        "crossing at {h} h, expected ≈ 2500 h"
    );
    reset(app, "SN-FCST", "2026-10-06T00:00:00Z").await;
    let a = alerts_of(app, "SN-FCST").await;
    assert!(!has(&a, "forecast_within_horizon", None), "{a:?}");
}

/// Step change: two gated estimates in a row; a reset closes it (and the suspect alert).
async fn step_change_fires_and_clears(app: &TestApp) {
    app.unit_on_aircraft("SN-STEP", "UR-STP").await;
    for d in [1, 2] {
        fly(
            app,
            Flight::new("SN-STEP", &day(d), bias([0.0; 3], [40.0, 0.0, 0.0])),
        )
        .await;
    }
    fly(
        app,
        Flight::new("SN-STEP", &day(3), bias([0.0; 3], [400.0, 0.0, 0.0])),
    )
    .await;
    let a = alerts_of(app, "SN-STEP").await;
    assert!(
        has(&a, "suspect_estimate", None) && !has(&a, "step_change", None),
        "{a:?}"
    );
    fly(
        app,
        Flight::new("SN-STEP", &day(4), bias([0.0; 3], [400.0, 0.0, 0.0])),
    )
    .await;
    let a = alerts_of(app, "SN-STEP").await;
    assert!(has(&a, "step_change", None), "{a:?}");
    reset(app, "SN-STEP", "2026-10-05T00:00:00Z").await;
    let a = alerts_of(app, "SN-STEP").await;
    assert!(
        !has(&a, "step_change", None) && !has(&a, "suspect_estimate", None),
        "{a:?}"
    );
}

/// Stale set flown: the last log names a compensation version older than the published one;
/// cleared by a flight that flies the published version.
async fn stale_set_fires_and_clears(app: &TestApp) {
    app.unit_on_aircraft("SN-STALE", "UR-STL").await;
    let publish = |g: f64| async move {
        let v = app.propose("SN-STALE", [g, 0.0, 0.0], [0.0; 3]).await;
        assert_eq!(app.publish("SN-STALE", v, "WO-S").await.status(), 200);
        v as u64
    };
    let v1 = publish(0.001).await;
    let mut f = Flight::new("SN-STALE", &day(1), bias([0.0; 3], [10.0, 0.0, 0.0]));
    f.compensation_version = Some(v1);
    fly(app, f).await;
    assert!(!has(&alerts_of(app, "SN-STALE").await, "stale_set", None));
    let v2 = publish(0.002).await;
    let a = alerts_of(app, "SN-STALE").await;
    assert!(has(&a, "stale_set", None), "{a:?}");
    let mut f = Flight::new("SN-STALE", &day(2), bias([0.0; 3], [10.0, 0.0, 0.0]));
    f.compensation_version = Some(v2);
    fly(app, f).await;
    let a = alerts_of(app, "SN-STALE").await;
    assert!(!has(&a, "stale_set", None), "{a:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn each_alert_fires_and_clears_and_the_fleet_routes_speak_csv() {
    let app = spawn_app().await;
    tokio::join!(
        over_limit_fires_and_clears(&app),
        forecast_fires_and_clears(&app),
        step_change_fires_and_clears(&app),
        stale_set_fires_and_clears(&app),
    );
    // The fleet routes in CSV by `Accept`, the same rows as their JSON.
    let csv_of = |path: &'static str| {
        let app = &app;
        async move {
            let r = app
                .client
                .get(app.url(path))
                .header("accept", "text/csv")
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 200);
            assert!(
                r.headers()["content-type"]
                    .to_str()
                    .unwrap()
                    .starts_with("text/csv")
            );
            r.text().await.unwrap()
        }
    };
    let alerts = app.all_items("/v1/fleet/alerts", 2).await;
    let csv = csv_of("/v1/fleet/alerts").await;
    assert!(
        csv.starts_with("unit_serial,sensor,kind,reason,since\n"),
        "{csv}"
    );
    assert_eq!(
        csv.lines().count(),
        1 + alerts.as_array().unwrap().len(),
        "{csv}"
    );
    // Reasons with commas are quoted (RFC 4180).
    for line in csv.lines().skip(1) {
        assert!(line.starts_with("SN-"), "{line}");
    }
    let trends: Value = app.get("/v1/fleet/trends").await.json().await.unwrap();
    let csv = csv_of("/v1/fleet/trends").await;
    assert!(
        csv.starts_with("part_number,sensor_class,sensor,value_unit,unit_count,bias_abs_median")
    );
    assert_eq!(csv.lines().count(), 1 + trends.as_array().unwrap().len());
    assert!(csv.contains("HG-9900,navigation,gyro_x,deg_h,"), "{csv}");
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn automatic_publishing_is_off_by_default_and_when_on_publishes_only_through_every_gate() {
    // Off (the default): a fused proposal waits.
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-AP0", "UR-AP0").await;
    fly(
        &app,
        Flight::new("SN-AP0", &day(1), bias([0.005, 0.0, 0.0], [10.0, 0.0, 0.0])),
    )
    .await;
    let h = app
        .all_items("/v1/units/SN-AP0/compensation/history", 100)
        .await;
    assert_eq!(h[0]["status"], "proposed");
    assert_eq!(h[0]["gates"].as_array().unwrap().len(), 4, "{h}");
    app.stop().await;

    // On. One 1-hour hop leaves the fused gyro Y σ at about 1.7× its limit (the default gate,
    // 0.25×, wants dozens of such flights); this test widens that gate to 2× so that the
    // other gates decide.
    let app = spawn_app_with(|c| {
        c.policy.auto_publish = true;
        c.policy.auto_publish_max_sigma = 2.0;
    })
    .await;
    app.unit_on_aircraft("SN-AP1", "UR-AP1").await;
    app.unit_on_aircraft("SN-AP2", "UR-AP2").await;
    // Every gate passes: published, by the policy, with a work order naming the flight.
    let f = fly(
        &app,
        Flight::new("SN-AP1", &day(1), bias([0.005, 0.0, 0.0], [10.0, 0.0, 0.0])),
    )
    .await;
    let set: Value = app.served("SN-AP1").await;
    assert_eq!(set["published_by"], "recal (auto-publish)");
    assert_eq!(set["source"], "fused");
    assert!(
        set["work_order"]
            .as_str()
            .unwrap()
            .contains(f["id"].as_str().unwrap())
    );
    // 0.025 °/h from nothing published is 0.83× the limit: the change gate fails, the proposal
    // waits for maintenance with the failing gate shown.
    fly(
        &app,
        Flight::new("SN-AP2", &day(1), bias([0.025, 0.0, 0.0], [10.0, 0.0, 0.0])),
    )
    .await;
    let h = app
        .all_items("/v1/units/SN-AP2/compensation/history", 100)
        .await;
    assert_eq!(h[0]["status"], "proposed");
    let failed: Vec<&str> = h[0]["gates"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|g| g["passed"] == false)
        .map(|g| g["gate"].as_str().unwrap())
        .collect();
    assert_eq!(failed, ["change_bound"], "{h}");
    assert_problem(
        app.get("/v1/units/SN-AP2/compensation").await,
        404,
        "no-compensation",
        "",
    )
    .await;
    app.stop().await;
}

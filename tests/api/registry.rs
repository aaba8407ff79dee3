//! The registry: aircraft, units and their dated installations, as the uploads rely on them.

use super::support::*;
use recal::sim::sensors::BiasSet;
use serde_json::{Value, json};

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
    assert_eq!(app.files_in("logs").await, (0, 0));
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

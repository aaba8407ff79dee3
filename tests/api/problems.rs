//! Every error status is an `application/problem+json` document with a stable `type` that
//! says what is wrong and where.

use super::support::*;
use recal::log::LogFormat;
use recal::sim::sensors::BiasSet;
use serde_json::{Value, json};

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

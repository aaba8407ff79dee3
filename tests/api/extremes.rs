//! Extreme but accepted values (issue 13 item 3): a seeded random fleet whose every stored
//! value sits at or near the edge of what the boundary lets in — take-offs on 2000-01-01 and
//! a day ahead, hour meters 0 and 10⁶ and running backwards, maintenance limits at both ends
//! of their range, compensation values at ±10× the limit, resets dated 2000 and in five
//! minutes, installations dated back, 200-character hostile names, logs at the poles and the
//! antimeridian with extreme position σ — and then every read route (each GET of the OpenAPI
//! document, with its query variants and CSV) and every page, for every unit, flight,
//! aircraft and version: each answers 2xx or a problem document, never a 5xx; every flight
//! ends `done` or `rejected`, never `failed`.

use super::support::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recal::log::{LogFormat, LogHeader, LogWriter};
use recal::nav::samples::Samples;
use recal::sim::profile::ProfileParams;
use recal::sim::sensors::{BiasSet, SensorErrors};
use recal::sim::{SimConfig, simulate};
use serde_json::{Value, json};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;

const UNITS: usize = 8;
const FLIGHTS_PER_UNIT: usize = 3;

fn rfc3339(t: OffsetDateTime) -> String {
    t.format(&Rfc3339).unwrap()
}

/// One of the edge values most of the time, else a draw from `between`.
fn edge<T: Copy>(
    rng: &mut ChaCha8Rng,
    edges: &[T],
    between: impl FnOnce(&mut ChaCha8Rng) -> T,
) -> T {
    if rng.gen_bool(0.75) {
        edges[rng.gen_range(0..edges.len())]
    } else {
        between(rng)
    }
}

/// A name of exactly `n` characters that HTML, CSV and JSON would each like to misread.
fn hostile(rng: &mut ChaCha8Rng, n: usize) -> String {
    const BITS: [&str; 8] = ["<script>", "\"", "'", "&amp;", ",", "\u{202e}", "é", "\\"];
    let mut s = String::new();
    while s.chars().count() < n {
        s.push_str(BITS[rng.gen_range(0..BITS.len())]);
    }
    s.chars().take(n).collect()
}

/// An identifier of `n` (1–64) characters from the allowed alphabet, starting with a letter.
fn identifier(rng: &mut ChaCha8Rng, prefix: &str, n: usize) -> String {
    const ALPHABET: &[u8] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789-_.";
    let mut s = prefix.to_string();
    while s.len() < n {
        s.push(ALPHABET[rng.gen_range(0..ALPHABET.len())] as char);
    }
    s
}

/// The samples of a simulated 1 h hop with these biases (simulated once per bias set).
fn samples_of(bias: BiasSet) -> (Samples, f64, f64) {
    let f = simulate(&SimConfig {
        profile: ProfileParams {
            seed: 4,
            ..ProfileParams::hop_1h()
        },
        sensors: SensorErrors {
            bias,
            ..Default::default()
        },
        ..SimConfig::default()
    });
    (f.samples, f.start_lat_deg, f.start_lon_deg)
}

/// Everything stored about one unit, to read back.
struct Stored {
    serial: String,
    registration: String,
    flights: Vec<String>,
    versions: Vec<i64>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn extreme_accepted_values_never_make_a_read_route_or_page_fail() {
    // Thousands of reads in a few seconds: no rate limit here (it has tests of its own).
    let app = spawn_app_with(|c| c.rate_limit_per_min = 0).await;
    let second = app.key("maintenance", None, &"m".repeat(128)).await;
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let now = OffsetDateTime::now_utc().replace_nanosecond(0).unwrap();
    let y2000 = time::macros::datetime!(2000-01-01 00:00 UTC);
    let biases = [
        samples_of(BiasSet {
            gyro_deg_h: [0.0; 3],
            accel_ug: [0.0; 3],
        }),
        samples_of(BiasSet::named("table2:10").unwrap()),
        samples_of(BiasSet {
            gyro_deg_h: [0.5, -0.5, 0.5],
            accel_ug: [900.0, 0.0, -900.0],
        }),
    ];
    // The range of a maintenance limit ends where these edges are.
    for (field, v) in [
        ("limit_gyro_deg_h", 9e-5),
        ("limit_gyro_deg_h", 1001.0),
        ("limit_accel_ug", 0.09),
        ("limit_accel_ug", 1e300),
    ] {
        let r = app
            .post_json(
                "/v1/units",
                json!({"serial": "SN-LIM", "part_number": "P", "sensor_class": "navigation", field: v}),
            )
            .await;
        let p = assert_problem(r, 422, "invalid-field", "must lie in").await;
        assert_eq!(p["field"], field);
    }
    // A part number groups the fleet's statistics: a blank one would be a group of nothing.
    for blank in ["", "  \t"] {
        let r = app
            .post_json(
                "/v1/units",
                json!({"serial": "SN-BLANK", "part_number": blank, "sensor_class": "navigation"}),
            )
            .await;
        let p = assert_problem(r, 422, "invalid-field", "`part_number` is blank").await;
        assert_eq!(p["field"], "part_number");
    }
    let mut stored = Vec::new();
    let mut uploads = Vec::new();
    for k in 0..UNITS {
        let n = edge(&mut rng, &[3, 64], |r| r.gen_range(3..64));
        let serial = identifier(&mut rng, &format!("S{k}"), n);
        let n = edge(&mut rng, &[3, 64], |r| r.gen_range(3..64));
        let registration = identifier(&mut rng, &format!("R{k}"), n);
        let class = ["navigation", "intermediate"][rng.gen_range(0..2)];
        let limit_gyro = edge(&mut rng, &[1e-4, 1e3], |r| {
            10f64.powf(r.gen_range(-4.0..3.0))
        });
        let limit_accel = edge(&mut rng, &[0.1, 1e5], |r| {
            10f64.powf(r.gen_range(-1.0..5.0))
        });
        let r = app
            .post_json(
                "/v1/aircraft",
                json!({"registration": registration, "aircraft_type": hostile(&mut rng, 64)}),
            )
            .await;
        assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
        let r = app
            .post_json(
                "/v1/units",
                json!({"serial": serial, "part_number": hostile(&mut rng, 200), "sensor_class": class,
                       "limit_gyro_deg_h": limit_gyro, "limit_accel_ug": limit_accel}),
            )
            .await;
        assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
        // Installed since 2000, since an hour ago, or not at all.
        match rng.gen_range(0..3) {
            0 => {}
            n => {
                let at = if n == 1 {
                    y2000
                } else {
                    now - time::Duration::HOUR
                };
                let r = app
                    .client
                    .put(app.url(&format!("/v1/units/{serial}/installation")))
                    .json(&json!({"aircraft_registration": registration, "position": rng.gen_range(1..=3),
                                  "installed_at": rfc3339(at)}))
                    .send()
                    .await
                    .unwrap();
                assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
            }
        }
        // Compensation sets at the bounds, published (a second key approves when held).
        let mut versions = Vec::new();
        for _ in 0..rng.gen_range(0..3) {
            let v = |r: &mut ChaCha8Rng, limit: f64| {
                edge(r, &[10.0 * limit, -10.0 * limit, 0.0, 1e-300], |r| {
                    r.gen_range(-10.0..10.0) * limit
                })
            };
            let values = json!({
                "gyro_drift_deg_h": {"x": v(&mut rng, limit_gyro), "y": v(&mut rng, limit_gyro), "z": v(&mut rng, limit_gyro)},
                "accel_bias_ug": {"x": v(&mut rng, limit_accel), "y": v(&mut rng, limit_accel), "z": v(&mut rng, limit_accel)},
                "note": hostile(&mut rng, 600),
            });
            let r = app
                .post_json(
                    &format!("/v1/units/{serial}/compensation"),
                    json!({"values": values}),
                )
                .await;
            assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
            let version = r.json::<Value>().await.unwrap()["version"]
                .as_i64()
                .unwrap();
            versions.push(version);
            let r = app
                .post_json(
                    &format!("/v1/units/{serial}/compensation/{version}/publish"),
                    json!({"work_order": hostile(&mut rng, 200)}),
                )
                .await;
            match r.status().as_u16() {
                200 => {}
                202 => {
                    let r = second
                        .post(app.url(&format!(
                            "/v1/units/{serial}/compensation/{version}/approve"
                        )))
                        .json(&json!({}))
                        .send()
                        .await
                        .unwrap();
                    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
                }
                s => panic!("publish: {s} {}", r.text().await.unwrap()),
            }
        }
        // Resets dated 2000 and five minutes ahead (less a little), with and without values.
        for _ in 0..rng.gen_range(0..3) {
            let at = edge(&mut rng, &[y2000, now + time::Duration::minutes(4)], |r| {
                y2000 + time::Duration::seconds(r.gen_range(0..(now - y2000).whole_seconds()))
            });
            let kind = ["bench_calibration", "sensor_replaced"][rng.gen_range(0..2)];
            let mut body = json!({"kind": kind,
                                  "work_order": "WO-EDGE", "occurred_at": rfc3339(at),
                                  "note": hostile(&mut rng, 680)});
            if rng.gen_bool(0.5) {
                body["values"] = json!({
                    "gyro_drift_deg_h": {"x": 10.0 * limit_gyro, "y": -10.0 * limit_gyro, "z": 0.0},
                    "accel_bias_ug": {"x": -10.0 * limit_accel, "y": 0.0, "z": 10.0 * limit_accel}});
            }
            let r = app
                .post_json(&format!("/v1/units/{serial}/events"), body)
                .await;
            assert!(
                matches!(r.status().as_u16(), 201 | 202),
                "{}",
                r.text().await.unwrap()
            );
        }
        // Flights: take-offs on the first instant of 2000 and up to a day ahead, hour meters
        // at both ends and running backwards, positions at the poles and the antimeridian.
        let mut flights = Vec::new();
        for j in 0..FLIGHTS_PER_UNIT {
            let started = edge(
                &mut rng,
                &[
                    y2000,
                    now + time::Duration::hours(23),
                    now - time::Duration::hours(2),
                ],
                |r| y2000 + time::Duration::seconds(r.gen_range(0..(now - y2000).whole_seconds())),
            ) + time::Duration::seconds(j as i64 * 7200);
            let (samples, lat, lon) = &biases[rng.gen_range(0..biases.len())];
            // Mostly where the simulated flight is (so that most flights are estimated and
            // their extreme headers reach the fleet state), else at an edge of the globe.
            let (lat, lon) = if rng.gen_bool(0.7) {
                (*lat, *lon)
            } else {
                edge(
                    &mut rng,
                    &[(90.0, 180.0), (-90.0, -180.0), (89.9999, 179.9999)],
                    |r| (r.gen_range(-90.0..=90.0), r.gen_range(-180.0..=180.0)),
                )
            };
            let mut h = LogHeader::new(
                &serial,
                started.min(now + time::Duration::hours(23)),
                100.0,
                lat,
                lon,
            );
            h.aircraft = rng.gen_bool(0.7).then(|| registration.to_lowercase());
            h.unit_hour_meter_h = edge(
                &mut rng,
                &[None, Some(0.0), Some(1e6), Some(999_999.999)],
                |r| Some(r.gen_range(0.0..1e6)),
            );
            h.compensation_version = versions
                .first()
                .filter(|_| rng.gen_bool(0.5))
                .map(|v| *v as u64);
            h.initial_position_sigma_m = edge(&mut rng, &[None, Some(0.0), Some(1e300)], |r| {
                Some(10f64.powf(r.gen_range(-3.0..6.0)))
            });
            // Each log's samples differ (one accelerometer value by an ulp), so none is a
            // duplicate of another.
            let mut s = samples.clone();
            s.accel[0][0] = f64::from_bits(s.accel[0][0].to_bits() + (k * 100 + j) as u64);
            let format = [LogFormat::Csv, LogFormat::Binary][rng.gen_range(0..2)];
            let mut w = LogWriter::new(Vec::new(), &h, format, true).unwrap();
            w.write_samples(&s).unwrap();
            let bytes = zstd(&w.finish().unwrap());
            let r = app.upload(&serial, bytes, "application/zstd").await;
            let status = r.status().as_u16();
            let body: Value = r.json().await.unwrap();
            assert!(
                status < 500 && status != 400,
                "{serial} flight {j}: {status} {body}"
            );
            if status == 202 {
                let id = body["id"].as_str().unwrap().to_string();
                uploads.push(format!("/v1/flights/{id}"));
                flights.push(id);
            } else {
                eprintln!(
                    "{serial} flight {j} refused at the boundary: {status} {}",
                    body["type"]
                );
            }
        }
        stored.push(Stored {
            serial,
            registration,
            flights,
            versions,
        });
    }
    let mut ended = std::collections::BTreeMap::<String, usize>::new();
    for f in &uploads {
        let v = app.wait_done(f).await;
        if v["status"] != "done" {
            eprintln!("{f}: {} {}", v["status"], v["reason"]);
        }
        *ended
            .entry(v["status"].as_str().unwrap().to_string())
            .or_default() += 1;
    }
    eprintln!("flights: {ended:?}");
    assert!(!ended.contains_key("failed"), "{ended:?}");
    assert!(
        ended.get("done").copied().unwrap_or(0) >= UNITS,
        "{ended:?}"
    );

    // Every GET of the API document, with each stored identifier and its query variants.
    let doc: Value = app.get("/openapi.json").await.json().await.unwrap();
    let mut paths = Vec::new();
    for (route, item) in doc["paths"].as_object().unwrap() {
        if item.get("get").is_none() {
            continue;
        }
        for u in &stored {
            let mut ids = u.flights.clone();
            ids.push("no-such-flight".into());
            let versions: Vec<String> = u
                .versions
                .iter()
                .map(|v| v.to_string())
                .chain(["999".into()])
                .collect();
            for id in &ids {
                for v in &versions {
                    paths.push(
                        route
                            .replace("{serial}", &u.serial)
                            .replace("{registration}", &u.registration)
                            .replace("{id}", id)
                            .replace("{version}", v),
                    );
                }
            }
        }
    }
    paths.sort();
    paths.dedup();
    let queries = [
        "",
        "?limit=1",
        "?limit=1000",
        "?from=2000-01-01T00:00:00Z&to=9999-12-31T23:59:59Z",
        "?from_hours=0&to_hours=1000000&max_points=10",
        "?sort=worst",
        "?sort=forecast",
        "?sort=last_flight",
        "?sort=since&kind=over_limit,forecast_crossing,step_change,suspect,stale_set,overdue",
    ];
    // The fleet page in every order, both ways.
    let mut pages: Vec<String> = std::iter::once("/".to_string())
        .chain(recal::store::UnitSort::ALL.into_iter().flat_map(|o| {
            [
                format!("/?sort={}", o.name()),
                format!("/?sort=-{}", o.name()),
            ]
        }))
        .collect();
    // The fleet's filters by each stored value (a 200-character hostile part number too).
    let units: Value = app.all_items("/v1/units", 100).await;
    for u in units.as_array().unwrap() {
        let part = urlencode(u["part_number"].as_str().unwrap());
        for p in ["/", "/v1/units", "/v1/fleet/alerts", "/v1/fleet/trends"] {
            pages.push(format!("{p}?part_number={part}"));
        }
    }
    for u in &stored {
        pages.push(format!("/v1/fleet/alerts?aircraft={}", u.registration));
        pages.push(format!("/?aircraft={}", u.registration.to_lowercase()));
    }
    for u in &stored {
        pages.push(format!("/ui/units/{}", u.serial));
        for f in &u.flights {
            pages.push(format!("/ui/flights/{f}"));
        }
    }
    let mut answered = 0;
    for p in &paths {
        for q in queries {
            for csv in [false, true] {
                answered += check_read(&app, &format!("{p}{q}"), csv).await;
            }
        }
    }
    for p in &pages {
        answered += check_read(&app, p, false).await;
    }
    // Every list, followed page by page to its end.
    for u in &stored {
        for list in ["flights", "compensation/history", "audit"] {
            app.all_items(&format!("/v1/units/{}/{list}", u.serial), 2)
                .await;
        }
    }
    app.all_items("/v1/units", 3).await;
    app.all_items("/v1/fleet/alerts", 3).await;
    eprintln!(
        "{answered} reads of {} routes and {} pages: none failed",
        paths.len(),
        pages.len()
    );
    app.stop().await;
}

/// GETs `path` (as CSV when `csv`) and asserts a 2xx or a problem document (or a 3xx to the
/// sign-in page); 1.
async fn check_read(app: &TestApp, path: &str, csv: bool) -> usize {
    let mut req = app.client.get(app.url(path));
    if csv {
        req = req.header("accept", "text/csv");
    }
    let r = req.send().await.unwrap();
    let status = r.status().as_u16();
    let ct = r
        .headers()
        .get("content-type")
        .map(|v| v.to_str().unwrap_or("").to_string())
        .unwrap_or_default();
    let body = r.text().await.unwrap();
    assert!(status < 500, "GET {path} (csv {csv}): {status} {body}");
    if status >= 400 {
        assert_eq!(
            ct, "application/problem+json",
            "GET {path}: {status} {body}"
        );
        let v: Value = serde_json::from_str(&body).unwrap();
        assert!(v["type"].as_str().is_some(), "GET {path}: {body}");
    } else if ct.starts_with("application/json") {
        let v: Result<Value, _> = serde_json::from_str(&body);
        assert!(v.is_ok(), "GET {path}: not JSON: {body:.300}");
    }
    1
}

/// `s` percent-encoded for a query value.
fn urlencode(s: &str) -> String {
    s.bytes()
        .map(|b| match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'-' | b'_' | b'.' | b'~' => {
                (b as char).to_string()
            }
            _ => format!("%{b:02X}"),
        })
        .collect()
}

//! The bad-input corpus (`tests/data/bad/`, made by `scripts/make-bad-corpus.py`): every file
//! uploaded to a fresh server gets the answer its row in `cases.tsv` says; a refused log names
//! where it is wrong and leaves nothing behind; nothing is ever `done`; the server stays
//! healthy. Settings: decoded-size cap 4 MiB (so that the corpus's bomb stays small).

use super::support::*;
use serde_json::Value;

struct Case {
    file: String,
    content_type: String,
    status: u16,
    problem: String,
    flight_status: String,
    flight_problem: String,
    what: String,
}

fn cases() -> Vec<Case> {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/bad");
    std::fs::read_to_string(format!("{dir}/cases.tsv"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let f: Vec<&str> = l.split('\t').collect();
            assert_eq!(f.len(), 7, "{l}");
            Case {
                file: f[0].into(),
                content_type: f[1].into(),
                status: f[2].parse().unwrap(),
                problem: f[3].into(),
                flight_status: f[4].into(),
                flight_problem: f[5].into(),
                what: f[6].into(),
            }
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_bad_log_gets_its_answer_and_leaves_nothing_behind() {
    let app = spawn_app_with(|c| c.max_decoded_mb = 4).await;
    let r = app
        .post_json(
            "/v1/units",
            serde_json::json!({"serial": "SN-BAD", "part_number": "P", "sensor_class": "navigation"}),
        )
        .await;
    assert_eq!(r.status(), 201);
    let cases = cases();
    assert!(cases.len() >= 30, "{} cases", cases.len());
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/bad");
    let mut accepted = 0;
    for c in &cases {
        let bytes = std::fs::read(format!("{dir}/{}", c.file)).unwrap();
        let r = app.upload("SN-BAD", bytes, &c.content_type).await;
        let status = r.status().as_u16();
        let v: Value = r.json().await.unwrap();
        eprintln!("{:<34} {status} {} {}", c.file, v["type"], v["detail"]);
        assert_eq!(status, c.status, "{} ({}): {v}", c.file, c.what);
        if status == 202 {
            accepted += 1;
            let f = app
                .wait_done(&format!("/v1/flights/{}", v["id"].as_str().unwrap()))
                .await;
            assert_eq!(f["status"], c.flight_status.as_str(), "{}: {f}", c.file);
            assert_eq!(
                f["problem_type"],
                format!("urn:recal:problem:{}", c.flight_problem).as_str(),
                "{}: {f}",
                c.file
            );
            assert!(f["reason"].as_str().is_some_and(|r| !r.is_empty()), "{f}");
            continue;
        }
        assert_eq!(
            v["type"],
            format!("urn:recal:problem:{}", c.problem).as_str(),
            "{} ({}): {v}",
            c.file,
            c.what
        );
        assert!(v["detail"].as_str().is_some_and(|d| !d.is_empty()));
        if c.problem.starts_with("log-") && c.problem != "log-compression" {
            // Says where: a line (text, binary header) or a record and byte.
            assert!(
                v["line"].is_u64() || (v["record"].is_u64() && v["byte"].is_u64()),
                "{} names no place: {v}",
                c.file
            );
        }
    }
    // Nothing done, only the accepted logs in the store, and the server healthy.
    let page: Value = app
        .get("/v1/units/SN-BAD/flights?limit=200")
        .await
        .json()
        .await
        .unwrap();
    let flights = page["items"].as_array().unwrap();
    assert_eq!(flights.len(), accepted);
    assert!(flights.iter().all(|f| f["status"] == "rejected"), "{page}");
    let stored = app.files_in("logs").await.0;
    assert_eq!(stored, accepted, "no file from a refused upload");
    let tmp = app.files_in("tmp").await.0;
    assert_eq!(tmp, 0, "no temp file or upload left");
    assert_eq!(app.get("/healthz").await.status(), 200);
    let ready: Value = app.get("/readyz").await.json().await.unwrap();
    assert_eq!(ready["status"], "ready");
    app.stop().await;
}

//! Operations: the served OpenAPI document is the committed one, and readiness, health and
//! metrics answer from the first request.

use super::support::*;
use serde_json::Value;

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

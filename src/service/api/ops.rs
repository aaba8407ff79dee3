//! Operations routes: liveness, readiness, Prometheus metrics, the OpenAPI document.

use crate::service::http::problem::Problem;
use crate::service::state::Shared;
use crate::service::wire::{HealthJson, PublicKeyJson, ReadyJson, SigningKeysJson};
use axum::Json;
use axum::extract::State;
use axum::http::{StatusCode, header};
use axum::response::{IntoResponse, Response};
use metrics_exporter_prometheus::PrometheusHandle;
use std::sync::OnceLock;
use std::sync::atomic::Ordering;

/// The committed OpenAPI document, served byte for byte.
pub const OPENAPI_JSON: &str = include_str!("../../../openapi/openapi.json");

static PROMETHEUS: OnceLock<Option<PrometheusHandle>> = OnceLock::new();

/// Installs the process-wide metrics recorder once (several servers in one test process share it).
pub fn prometheus() -> Option<&'static PrometheusHandle> {
    PROMETHEUS
        .get_or_init(|| {
            // From 100 µs: the power-up GET's median is well under a millisecond.
            let recorder = metrics_exporter_prometheus::PrometheusBuilder::new()
                .set_buckets(&[
                    0.0001, 0.00025, 0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25,
                    0.5, 1.0, 2.5, 5.0, 10.0, 30.0, 60.0,
                ])
                .ok()?
                .build_recorder();
            let handle = recorder.handle();
            metrics::set_global_recorder(recorder).ok()?;
            describe_metrics();
            Some(handle)
        })
        .as_ref()
}

/// `# HELP` (and base units) for every family the service records; the build's version.
fn describe_metrics() {
    use metrics::{Unit, describe_counter, describe_gauge, describe_histogram};
    describe_counter!(
        "recal_http_requests_total",
        "HTTP requests answered, by route, method and status"
    );
    describe_histogram!(
        "recal_http_request_duration_seconds",
        Unit::Seconds,
        "Time to answer an HTTP request, by route and method"
    );
    describe_counter!(
        "recal_flights_uploaded_total",
        "Post-flight logs stored and queued (duplicates not counted)"
    );
    describe_counter!(
        "recal_flights_total",
        "Flights the workers finished, by outcome (done, rejected, failed)"
    );
    describe_counter!(
        "recal_leases_expired_total",
        "Claims whose lease ran out unrenewed (their worker died or stalled), put back in the queue or failed"
    );
    describe_counter!(
        "recal_leases_lost_total",
        "Results this process dropped because the claim's lease had run out before they were stored"
    );
    describe_gauge!(
        "recal_flights_by_status",
        "Flights in the database, by status, when /metrics was read"
    );
    describe_gauge!(
        "recal_queue_depth",
        "Flights queued or processing, when /metrics was read"
    );
    describe_histogram!(
        "recal_core_duration_seconds",
        Unit::Seconds,
        "Time the core took on one flight's log (read, navigate, estimate), by outcome (estimated, rejected, log_too_long, error)"
    );
    describe_gauge!(
        "recal_fleet_alerts",
        "Active fleet alerts by kind (silent units included), when /metrics was read"
    );
    describe_gauge!(
        "recal_build_info",
        "Always 1; the labels name the running build"
    );
    metrics::gauge!(
        "recal_build_info",
        "version" => env!("CARGO_PKG_VERSION"),
        "commit" => env!("RECAL_COMMIT")
    )
    .set(1.0);
}

/// Liveness.
#[utoipa::path(get, path = "/healthz", tag = "operations", responses((status = 200, body = HealthJson)))]
pub async fn healthz() -> Json<HealthJson> {
    Json(HealthJson {
        status: "ok".into(),
    })
}

/// Readiness: the database answers and the workers run (in an `api` process: the database).
#[utoipa::path(get, path = "/readyz", tag = "operations", responses((status = 200, body = ReadyJson), (status = 503, body = Problem)))]
pub async fn readyz(State(s): State<Shared>) -> Response {
    let workers = s.workers_running.load(Ordering::SeqCst);
    let depth = s.store.queue_depth().await;
    match depth {
        // An `api` process is ready without workers of its own: they run elsewhere.
        Ok(d) if workers > 0 || !s.config.role.runs_workers() => Json(ReadyJson {
            status: "ready".into(),
            database: "ok".into(),
            workers,
            queue_depth: d,
        })
        .into_response(),
        Ok(_) => crate::service::http::problem::ApiError::unavailable(
            "not-ready",
            "no worker is running",
            5,
        )
        .into_response(),
        Err(e) => crate::service::http::problem::ApiError::unavailable(
            "not-ready",
            format!("the database does not answer: {e}"),
            5,
        )
        .into_response(),
    }
}

/// Prometheus metrics.
#[utoipa::path(get, path = "/metrics", tag = "operations", responses((status = 200, body = String, content_type = "text/plain")))]
pub async fn metrics_text(State(s): State<Shared>) -> Response {
    if let Ok(d) = s.store.queue_depth().await {
        metrics::gauge!("recal_queue_depth").set(d as f64);
    }
    if let Ok(counts) = s.store.status_counts().await {
        for (status, n) in counts {
            metrics::gauge!("recal_flights_by_status", "status" => status).set(n as f64);
        }
    }
    record_alert_counts(&s).await;
    let mut body = prometheus().map(|h| h.render()).unwrap_or_default();
    body.push_str(&crate::service::process_metrics::render());
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "text/plain; version=0.0.4")],
        body,
    )
        .into_response()
}

/// Every alert kind's count, zero included (a kind that stops firing must read 0, not stay
/// at its last value). From the stored summaries: one indexed count per kind.
async fn record_alert_counts(s: &Shared) {
    let Ok(filter) =
        crate::service::api::fleet::FleetQuery::default().filter(time::OffsetDateTime::now_utc())
    else {
        return;
    };
    let Ok(counts) = s.store.alert_counts(&filter).await else {
        return;
    };
    for kind in crate::fleet::alerts::AlertKind::ALL {
        let n = counts
            .iter()
            .find(|(k, _)| k == kind.as_str())
            .map_or(0, |(_, n)| *n);
        metrics::gauge!("recal_fleet_alerts", "kind" => kind.as_str()).set(n as f64);
    }
}

/// This document.
#[utoipa::path(get, path = "/openapi.json", tag = "operations", responses((status = 200, description = "The OpenAPI document", content_type = "application/json")))]
pub async fn openapi_json() -> Response {
    (
        StatusCode::OK,
        [(header::CONTENT_TYPE, "application/json")],
        OPENAPI_JSON,
    )
        .into_response()
}

/// The public keys that sign compensation sets (public: a unit fetches them to verify).
#[utoipa::path(get, path = "/v1/signing-key", tag = "compensation", responses((status = 200, body = SigningKeysJson)))]
pub async fn signing_key(State(s): State<Shared>) -> Json<SigningKeysJson> {
    Json(SigningKeysJson {
        algorithm: crate::signing::ALGORITHM.into(),
        current_key_id: s.signer.current_id().to_string(),
        keys: s
            .signer
            .public_keys()
            .into_iter()
            .map(|(key_id, k)| PublicKeyJson {
                key_id,
                public_key_hex: hex::encode(k.as_bytes()),
            })
            .collect(),
    })
}

/// The routes of health, readiness, metrics, the document and the signing key, with their OpenAPI operations.
pub fn router() -> utoipa_axum::router::OpenApiRouter<Shared> {
    utoipa_axum::router::OpenApiRouter::new()
        .routes(utoipa_axum::routes!(healthz))
        .routes(utoipa_axum::routes!(readyz))
        .routes(utoipa_axum::routes!(metrics_text))
        .routes(utoipa_axum::routes!(openapi_json))
        .routes(utoipa_axum::routes!(signing_key))
}

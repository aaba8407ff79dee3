//! The application: the API routes with their OpenAPI document, the dashboard routes, and the
//! middleware stack every request passes (request ids, tracing, metrics, admission, the
//! timeout except for uploads, security headers on pages, a catch-all that makes every error
//! a problem).

use super::http::limits;
use super::http::listener;
use super::http::problem::{ApiError, PROBLEM_JSON};
use super::http::request_id::RequestIds;
use super::state::Shared;
use super::{access, api, openapi, ui};
use axum::Router;
use axum::extract::{MatchedPath, Request};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use std::time::{Duration, Instant};
use tower_http::request_id::{PropagateRequestIdLayer, SetRequestIdLayer};
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;

/// The API routes with their OpenAPI document.
pub fn api() -> (Router<Shared>, utoipa::openapi::OpenApi) {
    let (router, mut doc) = OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .merge(api::registry::router())
        .merge(api::uploads::router())
        .merge(api::flights::router())
        .merge(api::compensation::router())
        .merge(api::audit::router())
        .merge(api::keys::router())
        .merge(api::fleet::router())
        .merge(api::ops::router())
        .split_for_parts();
    // After the routes: a modifier in the derive would run before any path exists.
    utoipa::Modify::modify(&openapi::Completion, &mut doc);
    (router, doc)
}

/// The generated OpenAPI document, pretty JSON (what `openapi/openapi.json` must equal).
pub fn openapi_document() -> Result<String, serde_json::Error> {
    let (_, api) = api();
    let mut doc = serde_json::to_value(&api)?;
    openapi::cross_field_rules(&mut doc);
    let mut s = serde_json::to_string_pretty(&doc)?;
    s.push('\n');
    Ok(s)
}

/// The whole application: routes, docs, and the middleware stack. A `worker` process serves
/// the operations routes only (health, readiness, metrics), under the same stack.
pub fn app(state: Shared) -> Router {
    if !state.config.role.serves_api() {
        let (ops, _) = OpenApiRouter::new()
            .merge(api::ops::router())
            .split_for_parts();
        return with_stack(ops, state);
    }
    let (api_router, _) = api();
    let docs = utoipa_swagger_ui::SwaggerUi::new("/docs")
        .config(utoipa_swagger_ui::Config::from("/openapi.json"));
    let ui: Router<Shared> = Router::new()
        .route("/", axum::routing::get(ui::worklist::fleet_page))
        .route(
            "/ui/units/{serial}",
            axum::routing::get(ui::pages::unit_page),
        )
        .route(
            "/ui/flights/{id}",
            axum::routing::get(ui::pages::flight_page),
        )
        .route(
            "/ui/units/{serial}/compensation/{version}/certificate",
            axum::routing::get(ui::calibration::certificate_page),
        )
        .route(
            "/ui/units/{serial}/compensation/{version}/publish",
            axum::routing::post(ui::forms::publish_form),
        )
        .route(
            "/ui/units/{serial}/compensation/{version}/approve",
            axum::routing::post(ui::forms::approve_form),
        )
        .route(
            "/ui/sign-in",
            axum::routing::get(ui::sign_in::sign_in_page).post(ui::sign_in::sign_in),
        )
        .route("/ui/sign-out", axum::routing::post(ui::sign_in::sign_out))
        .layer(middleware::from_fn(page_security_headers));
    with_stack(api_router.merge(docs).merge(ui), state)
}

/// `routes` behind the access check, the edge and the request-id and tracing layers.
fn with_stack(routes: Router<Shared>, state: Shared) -> Router {
    let timeout = Duration::from_secs(state.config.request_timeout_s.max(1));
    let router: Router<Shared> = routes
        .route_layer(middleware::from_fn_with_state(
            state.clone(),
            access::middleware::authorize,
        ))
        .fallback(|| async { ApiError::for_status(StatusCode::NOT_FOUND) });
    let state_for_edge = state.clone();
    router
        .with_state(state)
        .layer(middleware::from_fn(move |req: Request, next: Next| {
            edge(state_for_edge.clone(), req, next, timeout)
        }))
        .layer(tower_http::catch_panic::CatchPanicLayer::new())
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(tower_http::trace::TraceLayer::new_for_http().make_span_with(|req: &Request| {
            let id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("-");
            tracing::info_span!("request", method = %req.method(), uri = %req.uri(), request_id = %id)
        }))
        .layer(SetRequestIdLayer::x_request_id(RequestIds::new()))
}

/// The edge every request passes, outermost first: metrics, admission, the problem for every
/// error, the timeout. One middleware calling each in turn, because each `from_fn` layer
/// boxes a clone of the service inside it per request (measured on the power-up path).
async fn edge(s: Shared, req: Request, next: Next, timeout: Duration) -> Response {
    track_metrics(req, |req| {
        admit(s, req, |req| {
            problem_for_every_error(req, |req| timeout_except_uploads(req, next, timeout))
        })
    })
    .await
}

/// Admission (`http::limits`): the client's address and identity, a place in its lane, and the
/// body-rate floor; a body cut for coming too slowly is answered 408 whatever the handler
/// made of the broken body.
async fn admit<F: Future<Output = Response>>(
    s: Shared,
    mut req: Request,
    next: impl FnOnce(Request) -> F,
) -> Response {
    let peer = req
        .extensions()
        .get::<listener::Peer>()
        .map_or(std::net::IpAddr::from([127, 0, 0, 1]), |c| c.0.ip());
    let addr = s.limits.proxies.client_addr(peer, req.headers());
    req.extensions_mut().insert(limits::ClientAddr(addr));
    let lane = limits::Lane::of(req.method(), req.uri().path());
    let token = access::key_ring::TokenHash::of_headers(req.headers());
    let client = token
        .and_then(|hash| access::key_ring::known_key_id(&s.keys, &hash))
        .map_or(limits::Client::Address(addr), limits::Client::Key);
    if let Some(hash) = token {
        req.extensions_mut().insert(hash);
    }
    let _admitted = match s.limits.admit(lane, client) {
        Ok(a) => a,
        Err(e) => return e.into_response(),
    };
    let Some(floor) = s.limits.body_floor else {
        return next(req).await;
    };
    let (parts, body) = req.into_parts();
    if http_body::Body::is_end_stream(&body) {
        return next(Request::from_parts(parts, body)).await;
    }
    let floored = limits::FlooredBody::new(body, floor);
    let cut = floored.cut.clone();
    let response = next(Request::from_parts(parts, axum::body::Body::new(floored))).await;
    if cut.load(std::sync::atomic::Ordering::Relaxed) {
        let mut r = limits::body_too_slow(floor).into_response();
        // The rest of the body is not wanted: the connection closes after the answer.
        r.headers_mut()
            .insert(header::CONNECTION, HeaderValue::from_static("close"));
        return r;
    }
    response
}

/// The request timeout for everything but uploads (which stream for as long as they need).
async fn timeout_except_uploads(req: Request, next: Next, timeout: Duration) -> Response {
    let is_upload = req.method() == Method::POST && req.uri().path().ends_with("/flights");
    if is_upload {
        return next.run(req).await;
    }
    match tokio::time::timeout(timeout, next.run(req)).await {
        Ok(r) => r,
        Err(_) => ApiError::new(
            StatusCode::REQUEST_TIMEOUT,
            "timeout",
            format!("the request took longer than {} s", timeout.as_secs()),
        )
        .into_response(),
    }
}

/// Turns any error response that is not already a problem (axum's, tower's) into one. The
/// dashboard's own HTML answers (a failed sign-in re-shows its form) are left as they are.
async fn problem_for_every_error<F: Future<Output = Response>>(
    req: Request,
    next: impl FnOnce(Request) -> F,
) -> Response {
    let r = next(req).await;
    let status = r.status();
    let is_problem_or_page = r.headers().get(header::CONTENT_TYPE).is_some_and(|v| {
        v.as_bytes().starts_with(PROBLEM_JSON.as_bytes()) || v.as_bytes().starts_with(b"text/html")
    });
    if (status.is_client_error() || status.is_server_error()) && !is_problem_or_page {
        let mut p = ApiError::for_status(status).into_response();
        for name in [header::RETRY_AFTER, header::ALLOW] {
            if let Some(v) = r.headers().get(&name) {
                p.headers_mut().insert(name, v.clone());
            }
        }
        return p;
    }
    r
}

/// The dashboard's pages draw on nothing but themselves: no scripts at all, their own inline
/// CSS and SVG, forms posting to this origin, never framed, no referrer sent on.
async fn page_security_headers(req: Request, next: Next) -> Response {
    let mut r = next.run(req).await;
    let h = r.headers_mut();
    h.insert(
        header::CONTENT_SECURITY_POLICY,
        HeaderValue::from_static(
            "default-src 'none'; style-src 'unsafe-inline'; img-src 'self' data:; form-action 'self'; base-uri 'none'; frame-ancestors 'none'",
        ),
    );
    h.insert(
        header::X_CONTENT_TYPE_OPTIONS,
        HeaderValue::from_static("nosniff"),
    );
    h.insert(
        header::REFERRER_POLICY,
        HeaderValue::from_static("no-referrer"),
    );
    h.insert(header::X_FRAME_OPTIONS, HeaderValue::from_static("DENY"));
    r
}

/// Requests by route and status, and their latency. The labels are borrowed, never built:
/// route templates from the route table, methods and statuses from fixed names.
async fn track_metrics<F: Future<Output = Response>>(
    req: Request,
    next: impl FnOnce(Request) -> F,
) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map_or(metrics::SharedString::const_str("unmatched"), |m| {
            route_label(m.as_str())
        });
    let method = method_label(req.method());
    let started = Instant::now();
    let r = next(req).await;
    let status = status_label(r.status());
    metrics::counter!("recal_http_requests_total", "route" => route.clone(), "method" => method.clone(), "status" => status).increment(1);
    metrics::histogram!("recal_http_request_duration_seconds", "route" => route, "method" => method).record(started.elapsed().as_secs_f64());
    r
}

/// A matched route's label: its template from the route table when it is there (no copy).
fn route_label(route: &str) -> metrics::SharedString {
    match access::route_table::rule_of(route) {
        Some(rule) => metrics::SharedString::const_str(rule.route),
        None => metrics::SharedString::from(route.to_string()),
    }
}

fn method_label(m: &Method) -> metrics::SharedString {
    let name = match *m {
        Method::GET => "GET",
        Method::HEAD => "HEAD",
        Method::POST => "POST",
        Method::PUT => "PUT",
        Method::DELETE => "DELETE",
        Method::OPTIONS => "OPTIONS",
        Method::PATCH => "PATCH",
        _ => return metrics::SharedString::from(m.as_str().to_string()),
    };
    metrics::SharedString::const_str(name)
}

fn status_label(s: StatusCode) -> metrics::SharedString {
    let name = match s.as_u16() {
        200 => "200",
        201 => "201",
        202 => "202",
        204 => "204",
        303 => "303",
        304 => "304",
        400 => "400",
        401 => "401",
        403 => "403",
        404 => "404",
        405 => "405",
        408 => "408",
        409 => "409",
        413 => "413",
        415 => "415",
        422 => "422",
        429 => "429",
        500 => "500",
        503 => "503",
        _ => return metrics::SharedString::from(s.as_str().to_string()),
    };
    metrics::SharedString::const_str(name)
}

#[cfg(test)]
mod tests {
    use serde_json::Value;

    /// The bounds the document declares are written as literals in the schema attributes;
    /// this holds them to the constants the handlers check against.
    #[test]
    fn declared_bounds_are_the_handlers_own() {
        let doc: Value =
            serde_json::from_str(&crate::service::app::openapi_document().unwrap()).unwrap();
        let schema = |name: &str, field: &str| {
            doc["components"]["schemas"][name]["properties"][field].clone()
        };
        let (g, a) = (
            crate::service::api::registry::LIMIT_GYRO_DEG_H,
            crate::service::api::registry::LIMIT_ACCEL_UG,
        );
        let gyro = schema("NewUnitJson", "limit_gyro_deg_h");
        assert_eq!(
            (gyro["minimum"].as_f64(), gyro["maximum"].as_f64()),
            (Some(g.0), Some(g.1))
        );
        let accel = schema("NewUnitJson", "limit_accel_ug");
        assert_eq!(
            (accel["minimum"].as_f64(), accel["maximum"].as_f64()),
            (Some(a.0), Some(a.1))
        );
        let max_name = crate::service::http::extract::MAX_NAME_CHARS as u64;
        assert_eq!(
            schema("NewUnitJson", "part_number")["maxLength"].as_u64(),
            Some(max_name)
        );
        assert_eq!(
            schema("NewKeyJson", "name")["maxLength"].as_u64(),
            Some(crate::service::api::keys::MAX_KEY_NAME_CHARS as u64)
        );
        let alerts = &doc["paths"]["/v1/fleet/alerts"]["get"]["parameters"];
        let aircraft = alerts
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == "aircraft")
            .unwrap();
        assert_eq!(aircraft["schema"]["maxLength"].as_u64(), Some(max_name));
        // The identifier pattern says what `is_identifier` accepts: 1–64 of A–Z a–z 0–9 - _ .,
        // starting with a letter or digit.
        let pattern = schema("NewAircraftJson", "registration")["pattern"]
            .as_str()
            .unwrap()
            .to_string();
        assert_eq!(pattern, crate::log::header::IDENTIFIER_PATTERN);
        for (s, ok) in [
            ("UR-PSA", true),
            ("a", true),
            ("-A", false),
            ("", false),
            ("A B", false),
        ] {
            assert_eq!(crate::log::header::is_identifier(s), ok, "{s}");
        }
        assert!(crate::log::header::is_identifier(&"A".repeat(64)));
        assert!(!crate::log::header::is_identifier(&"A".repeat(65)));
    }

    /// The conditionals name the bodies' own fields (a renamed field would leave a rule that
    /// constrains nothing), and the unit branch is keyed on the role the handler binds.
    #[test]
    fn cross_field_rules_name_real_fields() {
        let doc: Value =
            serde_json::from_str(&crate::service::app::openapi_document().unwrap()).unwrap();
        for name in ["NewKeyJson", "ProposeRequest"] {
            let schema = &doc["components"]["schemas"][name];
            let fields = schema["properties"].as_object().unwrap();
            for part in ["if", "then", "else"] {
                let rule = &schema[part];
                assert!(rule.is_object(), "{name} has no `{part}`");
                let named = rule["properties"].as_object().into_iter().flatten();
                let required = rule["required"].as_array().into_iter().flatten();
                for field in named
                    .map(|(k, _)| k.as_str())
                    .chain(required.filter_map(Value::as_str))
                {
                    assert!(fields.contains_key(field), "{name}.{part} names `{field}`");
                }
            }
        }
        assert_eq!(
            doc["components"]["schemas"]["NewKeyJson"]["if"]["properties"]["role"]["const"],
            crate::service::access::roles::Role::Unit.as_str()
        );
    }
}

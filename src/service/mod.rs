//! The fleet service: HTTP API (axum), worker pool, compensation cache, OpenAPI.
//!
//! Data flows one way: an upload is parsed and stored (`upload`), workers run the core on it
//! (`worker`), estimates and compensation sets are read back (`routes`). The listener opens
//! only after migrations and the workers are up, so `/readyz` is 200 from its first answer.

pub mod auth;
pub mod cache;
pub mod config;
pub mod dashboard;
pub mod extract;
pub mod fleet;
pub mod fleet_state;
pub mod keys;
pub mod limits;
pub mod listener;
pub mod openapi;
pub mod ops;
pub mod page;
pub mod policy;
pub mod problem;
pub mod process_metrics;
pub mod routes;
pub mod session;
pub mod signing_keys;
pub mod state;
pub mod summary;
pub mod upload;
pub mod wire;
pub mod worker;

use crate::store::Store;
use crate::store::logs::LogStore;
use crate::store::sqlite::SqliteStore;
use anyhow::{Context, Result};
use axum::Router;
use axum::extract::{MatchedPath, Request};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use config::ServeConfig;
use problem::{ApiError, PROBLEM_JSON};
use state::{AppState, Shared};
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::AtomicUsize;
use std::time::{Duration, Instant};
use tokio::sync::{Notify, watch};
use tower_http::request_id::{MakeRequestUuid, PropagateRequestIdLayer, SetRequestIdLayer};
use utoipa::OpenApi;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

/// Estimates rewritten per transaction by the start-up form upgrade.
const FORM_UPGRADE_BATCH: i64 = 2000;

/// Start-up, after the migrations: every estimate still in the legacy form (JSON text, what
/// migration 0006 made of rows written before it) is rewritten to the current compact form,
/// in batches of [`FORM_UPGRADE_BATCH`] — each one transaction, so an interrupted upgrade
/// resumes where it stopped and loses nothing; progress goes to the log.
async fn upgrade_estimate_forms(store: &dyn crate::store::Store) -> Result<()> {
    let t0 = std::time::Instant::now();
    let (mut after, mut rewritten, mut unreadable) = (0, 0, 0);
    while let (n, bad, Some(last)) = store
        .upgrade_estimate_forms(after, FORM_UPGRADE_BATCH)
        .await
        .context("rewriting stored estimates to the current form")?
    {
        after = last;
        rewritten += n;
        unreadable += bad;
        tracing::info!(
            rewritten,
            unreadable,
            "stored estimates rewritten to the current form"
        );
    }
    if rewritten + unreadable > 0 {
        tracing::info!(
            rewritten,
            unreadable,
            seconds = t0.elapsed().as_secs_f64(),
            "stored estimate form upgrade finished"
        );
    }
    Ok(())
}

/// The API routes with their OpenAPI document.
pub fn api() -> (Router<Shared>, utoipa::openapi::OpenApi) {
    let (router, mut doc) = OpenApiRouter::with_openapi(openapi::ApiDoc::openapi())
        .routes(routes!(routes::create_aircraft, routes::list_aircraft))
        .routes(routes!(routes::get_aircraft))
        .routes(routes!(routes::create_unit, routes::list_units))
        .routes(routes!(routes::get_unit))
        .routes(routes!(routes::put_installation))
        .routes(routes!(upload::upload, routes::list_flights))
        .routes(routes!(routes::get_flight))
        .routes(routes!(routes::propose, routes::power_up))
        .routes(routes!(routes::history))
        .routes(routes!(routes::get_compensation))
        .routes(routes!(routes::publish))
        .routes(routes!(routes::approve))
        .routes(routes!(routes::revoke))
        .routes(routes!(routes::unit_audit))
        .routes(routes!(routes::audit))
        .routes(routes!(keys::create_key, keys::list_keys))
        .routes(routes!(keys::get_key, keys::revoke_key))
        .routes(routes!(fleet::trend))
        .routes(routes!(fleet::reset_event))
        .routes(routes!(fleet::fleet_alerts))
        .routes(routes!(fleet::fleet_trends))
        .routes(routes!(ops::healthz))
        .routes(routes!(ops::readyz))
        .routes(routes!(ops::metrics_text))
        .routes(routes!(ops::openapi_json))
        .routes(routes!(ops::signing_key))
        .split_for_parts();
    // After the routes: a modifier in the derive would run before any path exists.
    utoipa::Modify::modify(&openapi::Completion, &mut doc);
    (router, doc)
}

/// The generated OpenAPI document, pretty JSON (what `openapi/openapi.json` must equal).
pub fn openapi_document() -> String {
    let (_, api) = api();
    let mut doc = serde_json::to_value(&api).unwrap_or_default();
    openapi::cross_field_rules(&mut doc);
    let mut s = serde_json::to_string_pretty(&doc).unwrap_or_default();
    s.push('\n');
    s
}

/// The whole application: routes, docs, and the middleware stack.
pub fn app(state: Shared) -> Router {
    let (api_router, _) = api();
    let timeout = Duration::from_secs(state.config.request_timeout_s.max(1));
    let docs = utoipa_swagger_ui::SwaggerUi::new("/docs")
        .config(utoipa_swagger_ui::Config::from("/openapi.json"));
    let ui: Router<Shared> = Router::new()
        .route("/", axum::routing::get(dashboard::fleet_page))
        .route(
            "/ui/units/{serial}",
            axum::routing::get(dashboard::unit_page),
        )
        .route(
            "/ui/flights/{id}",
            axum::routing::get(dashboard::flight_page),
        )
        .route(
            "/ui/units/{serial}/compensation/{version}/publish",
            axum::routing::post(dashboard::publish_form),
        )
        .route(
            "/ui/units/{serial}/compensation/{version}/approve",
            axum::routing::post(dashboard::approve_form),
        )
        .route(
            "/ui/sign-in",
            axum::routing::get(session::sign_in_page).post(session::sign_in),
        )
        .route("/ui/sign-out", axum::routing::post(session::sign_out))
        .layer(middleware::from_fn(page_security_headers));
    let router: Router<Shared> = api_router
        .merge(docs)
        .merge(ui)
        .route_layer(middleware::from_fn_with_state(
            state.clone(),
            auth::authorize,
        ))
        .fallback(|| async { ApiError::for_status(StatusCode::NOT_FOUND) });
    let state_for_admission = state.clone();
    router
        .with_state(state)
        .layer(middleware::from_fn(move |req: Request, next: Next| timeout_except_uploads(req, next, timeout)))
        .layer(middleware::from_fn(problem_for_every_error))
        .layer(middleware::from_fn_with_state(state_for_admission, admit))
        .layer(middleware::from_fn(track_metrics))
        .layer(tower_http::catch_panic::CatchPanicLayer::new())
        .layer(PropagateRequestIdLayer::x_request_id())
        .layer(tower_http::trace::TraceLayer::new_for_http().make_span_with(|req: &Request| {
            let id = req.headers().get("x-request-id").and_then(|v| v.to_str().ok()).unwrap_or("-");
            tracing::info_span!("request", method = %req.method(), uri = %req.uri(), request_id = %id)
        }))
        .layer(SetRequestIdLayer::x_request_id(MakeRequestUuid))
}

/// Admission (limits.rs): the client's address and identity, a place in its lane, and the
/// body-rate floor; a body cut for coming too slowly is answered 408 whatever the handler
/// made of the broken body.
async fn admit(
    axum::extract::State(s): axum::extract::State<Shared>,
    mut req: Request,
    next: Next,
) -> Response {
    let peer = req
        .extensions()
        .get::<listener::Peer>()
        .map_or(std::net::IpAddr::from([127, 0, 0, 1]), |c| c.0.ip());
    let addr = s.limits.proxies.client_addr(peer, req.headers());
    req.extensions_mut().insert(limits::ClientAddr(addr));
    let lane = limits::Lane::of(req.method(), req.uri().path());
    let client = auth::known_key_id(&s.keys, req.headers())
        .map_or(limits::Client::Address(addr), limits::Client::Key);
    let _admitted = match s.limits.admit(lane, client) {
        Ok(a) => a,
        Err(e) => return e.into_response(),
    };
    let Some(floor) = s.limits.body_floor else {
        return next.run(req).await;
    };
    let (parts, body) = req.into_parts();
    if http_body::Body::is_end_stream(&body) {
        return next.run(Request::from_parts(parts, body)).await;
    }
    let floored = limits::FlooredBody::new(body, floor);
    let cut = floored.cut.clone();
    let response = next
        .run(Request::from_parts(parts, axum::body::Body::new(floored)))
        .await;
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
async fn problem_for_every_error(req: Request, next: Next) -> Response {
    let r = next.run(req).await;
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

/// Requests by route and status, and their latency.
async fn track_metrics(req: Request, next: Next) -> Response {
    let route = req
        .extensions()
        .get::<MatchedPath>()
        .map(|m| m.as_str().to_string())
        .unwrap_or_else(|| "unmatched".into());
    let method = req.method().to_string();
    let started = Instant::now();
    let r = next.run(req).await;
    let status = r.status().as_u16().to_string();
    metrics::counter!("recal_http_requests_total", "route" => route.clone(), "method" => method.clone(), "status" => status).increment(1);
    metrics::histogram!("recal_http_request_duration_seconds", "route" => route, "method" => method).record(started.elapsed().as_secs_f64());
    r
}

/// A running server.
pub struct Running {
    pub addr: SocketAddr,
    pub state: Shared,
    /// The one-time admin token of a first start (printed once by `serve`).
    pub admin_token: Option<String>,
    shutdown: watch::Sender<bool>,
    server: tokio::task::JoinHandle<std::io::Result<()>>,
    workers: Vec<tokio::task::JoinHandle<()>>,
}

impl Running {
    /// Stops accepting, lets in-flight requests finish, stops the workers.
    pub async fn stop(self) -> Result<()> {
        let _ = self.shutdown.send(true);
        self.server.await.context("server task")??;
        for w in self.workers {
            let _ = w.await;
        }
        Ok(())
    }
}

/// Opens storage (migrations), re-queues interrupted work, brings the fleet state up to date, removes orphaned log files, warms
/// the power-up cache, starts the workers, and only then opens the listener.
pub async fn start(config: ServeConfig) -> Result<Running> {
    ops::prometheus();
    std::fs::create_dir_all(&config.data)
        .with_context(|| format!("cannot create {}", config.data.display()))?;
    let store = SqliteStore::open(&config.database_url())
        .await
        .context("opening the database")?;
    let requeued = store.requeue_processing().await?;
    if requeued > 0 {
        tracing::warn!(
            requeued,
            "flights left processing by an earlier run are queued again"
        );
    }
    upgrade_estimate_forms(&store).await?;
    // Before any flight is fused or any fleet page read: units whose stored fleet state is
    // missing or stale (an upgraded database, an interrupted reset) are rebuilt.
    let (units, entries) = fleet_state::rebuild_stale(&store)
        .await
        .context("bringing the fleet state up to date")?;
    if units > 0 {
        tracing::info!(units, entries, "fleet state brought up to date");
    }
    // The stored summaries the fleet views read are derived rows: rewritten whole here, so
    // that none missed by a crash (after its change committed) or made by an older version
    // survives a start.
    let t0 = std::time::Instant::now();
    let summarised = summary::refresh_all(&store)
        .await
        .context("rewriting the fleet summaries")?;
    tracing::info!(
        units = summarised,
        seconds = t0.elapsed().as_secs_f64(),
        "fleet summaries rewritten"
    );
    let logs = LogStore::open(&config.data).context("opening the log store")?;
    remove_orphans(&store, &logs).await?;
    let signer = Arc::new(
        signing_keys::SigningKeys::open_or_create(&config.data)
            .context("opening the signing keys")?,
    );
    let cache = cache::CompensationCache::new(signer.clone(), config.compensation_validity_days);
    for set in store.all_latest_published().await? {
        cache.put(&set);
    }
    let admin_token = if config.auth_enabled() {
        auth::bootstrap_admin(&store, config.admin_token.as_deref()).await?
    } else {
        tracing::warn!(
            "access control is OFF (--auth off): every caller is an admin, and four-eyes approval compares X-Recal-Operator values"
        );
        None
    };
    let keys = auth::KeyRing::load(&store.list_keys().await?);
    let workers_n = config.workers();
    let bind = config.bind;
    let header_timeout = Duration::from_secs(config.header_timeout_s.max(1));
    let limits =
        limits::Limits::new(&config).map_err(|e| anyhow::anyhow!("--trusted-proxy: {e}"))?;
    let state: Shared = Arc::new(AppState {
        store: Arc::new(store),
        logs,
        cache,
        signer,
        keys,
        config,
        work: Notify::new(),
        workers_running: AtomicUsize::new(0),
        limits,
        fleet_trends: std::sync::Mutex::new(None),
    });
    let (tx, rx) = watch::channel(false);
    let workers = worker::spawn(&state, workers_n, rx.clone());
    while state
        .workers_running
        .load(std::sync::atomic::Ordering::SeqCst)
        < workers_n
    {
        tokio::task::yield_now().await;
    }
    let listener = tokio::net::TcpListener::bind(bind)
        .await
        .with_context(|| format!("cannot listen on {bind}"))?;
    let addr = listener.local_addr()?;
    let app = app(state.clone());
    let server = tokio::spawn(listener::serve(listener, app, header_timeout, rx));
    tracing::info!(%addr, workers = workers_n, "recal is listening");
    Ok(Running {
        addr,
        state,
        admin_token,
        shutdown: tx,
        server,
        workers,
    })
}

/// Logs whose upload had not settled (a crash between rename and commit, a refused upload)
/// and that no flight refers to are removed: one read for those few, never every flight.
async fn remove_orphans(store: &SqliteStore, logs: &LogStore) -> Result<()> {
    let unsettled = logs.unsettled();
    if unsettled.is_empty() {
        return Ok(());
    }
    let referenced: std::collections::HashSet<String> = store
        .referenced_logs_among(unsettled)
        .await?
        .into_iter()
        .collect();
    for sha in unsettled {
        if referenced.contains(sha) {
            logs.settle(sha)?;
        } else {
            tracing::warn!(file = %sha, "removing a log no flight refers to (interrupted or refused upload)");
            logs.discard(sha)?;
        }
    }
    Ok(())
}

/// Runs until Ctrl-C or SIGTERM, then shuts down gracefully.
pub async fn serve(config: ServeConfig) -> Result<()> {
    let running = start(config).await?;
    {
        use std::io::Write;
        let _ = writeln!(
            std::io::stdout(),
            "recal listening on http://{}",
            running.addr
        );
    }
    announce_access(&running);
    shutdown_signal().await;
    tracing::info!("shutting down");
    running.stop().await
}

/// Says on every start whether access control is on, and prints a first start's admin token.
/// (Written without panicking: a service whose stdout was closed keeps serving.)
pub fn announce_access(running: &Running) {
    use std::io::Write;
    let mut out = std::io::stdout();
    let _ = if !running.state.config.auth_enabled() {
        writeln!(
            out,
            "access control is OFF (--auth off): anyone who can reach this port is an admin; \
             four-eyes approval then rests on the X-Recal-Operator header alone: it compares the operators it names"
        )
    } else {
        match &running.admin_token {
            Some(t) => writeln!(
                out,
                "first start: admin API key (shown once, store it now): {t}\n  use it as `Authorization: Bearer {t}` or sign in at /ui/sign-in"
            ),
            None => writeln!(
                out,
                "access control is on: API keys (`recal keys create`, POST /v1/keys)"
            ),
        }
    };
    let _ = out.flush();
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        _ = ctrl_c => {}
        _ = term => {}
    }
}

//! The fleet service: HTTP API (axum), worker pool, compensation cache, OpenAPI — in rooms
//! (ARCHITECTURE.md): `http`, `access`, `compensation`, `fleet`, `jobs`, `api`, `ui`.
//!
//! Data flows one way: an upload is parsed and stored (`api::uploads`), workers run the core
//! on it (`jobs::worker`), estimates and compensation sets are read back (`api`). This file is
//! start-up: the listener opens only after migrations and the workers are up, so `/readyz` is
//! 200 from its first answer.

pub mod access;
pub mod api;
pub mod app;
pub mod closed_sets;
pub mod coherence;
pub mod compensation;
pub mod config;
pub mod fleet;
pub mod http;
pub mod jobs;
pub mod openapi;
pub mod process_metrics;
pub mod state;
pub mod ui;
pub mod wire;

use crate::store::logs::LogStore;
use anyhow::{Context, Result};
use config::ServeConfig;
use state::{AppState, Shared};
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::AtomicUsize;
use std::time::Duration;
use tokio::sync::{Notify, watch};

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

/// A running server.
pub struct Running {
    pub addr: SocketAddr,
    pub state: Shared,
    /// The one-time admin token of a first start (printed once by `serve`).
    pub admin_token: Option<String>,
    /// The power-up read's own path (what it answered, for tests and benchmarks).
    pub power_up: std::sync::Arc<api::power_up::PowerUpPath>,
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
    // Settings that cannot work together are refused before anything is opened.
    let location = config.store.logs_location();
    if let Some(largest) = location.largest_log_bytes() {
        if config.max_upload_bytes() > largest {
            anyhow::bail!(
                "--max-upload-mb {} is more than {} takes in one log ({} MiB)",
                config.max_upload_mb,
                location.describe(),
                largest >> 20
            );
        }
    }
    api::ops::prometheus();
    std::fs::create_dir_all(&config.store.data)
        .with_context(|| format!("cannot create {}", config.store.data.display()))?;
    let store = crate::store::open(&config.store.database_url())
        .await
        .context("opening the database")?;
    let role = config.role;
    // Only the sole process of its database may take every claim back at once; beside
    // others, a dead worker's claims come back when their lease runs out.
    if role.alone() {
        let requeued = store.requeue_processing().await?;
        if requeued > 0 {
            tracing::warn!(
                requeued,
                "flights left processing by an earlier run are queued again"
            );
        }
    }
    upgrade_estimate_forms(&*store).await?;
    // Before any flight is fused or any fleet page read: units whose stored fleet state is
    // missing or stale (an upgraded database, an interrupted reset) are rebuilt.
    let (units, entries) = fleet::state::rebuild_stale(&*store)
        .await
        .context("bringing the fleet state up to date")?;
    if units > 0 {
        tracing::info!(units, entries, "fleet state brought up to date");
    }
    // The stored summaries the fleet views read are derived rows: rewritten whole here, so
    // that none missed by a crash (after its change committed) or made by an older version
    // survives a start.
    let t0 = std::time::Instant::now();
    let summarised = fleet::summary::refresh_all(&*store, &config.policy.due())
        .await
        .context("rewriting the fleet summaries")?;
    tracing::info!(
        units = summarised,
        seconds = t0.elapsed().as_secs_f64(),
        "fleet summaries rewritten"
    );
    let logs = config.store.open_logs(!role.alone()).await?;
    remove_orphans(&*store, &logs).await?;
    let signer = Arc::new(
        if store.holds_signing_keys() {
            compensation::signing_keys::SigningKeys::open_or_create_in(&*store).await
        } else {
            compensation::signing_keys::SigningKeys::open_or_create(&config.store.data)
        }
        .context("opening the signing keys")?,
    );
    let cache = compensation::cache::CompensationCache::new(
        signer.clone(),
        config.compensation_validity_days,
    );
    // Read before the caches are loaded: what other processes write meanwhile is replayed.
    let feed_seen = store.last_change().await?;
    coherence::load_served_sets(&*store, &cache).await?;
    let admin_token = if config.auth_enabled() {
        access::key_ring::bootstrap_admin(&*store, config.admin_token.as_deref()).await?
    } else {
        tracing::warn!(
            "access control is OFF (--auth off): every caller is an admin, and four-eyes approval compares X-Recal-Operator values"
        );
        None
    };
    let keys = access::key_ring::KeyRing::load(&store.list_keys().await?);
    let workers_n = config.workers();
    let bind = config.bind;
    let header_timeout = Duration::from_secs(config.header_timeout_s.max(1));
    let limits =
        http::limits::Limits::new(&config).map_err(|e| anyhow::anyhow!("--trusted-proxy: {e}"))?;
    let state: Shared = Arc::new(AppState {
        store,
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
    let mut workers = jobs::worker::spawn(&state, workers_n, rx.clone());
    workers.push(fleet::summary::spawn_due_sweep(&state, rx.clone()));
    workers.push(coherence::spawn(&state, feed_seen, rx.clone()));
    workers.push(jobs::log_sweep::spawn(&state, rx.clone()));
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
    let app = app::app(state.clone());
    let fast = std::sync::Arc::new(api::power_up::PowerUpPath::new(state.clone()));
    let server = tokio::spawn(http::listener::serve(
        listener,
        app,
        fast.clone(),
        header_timeout,
        rx,
    ));
    tracing::info!(%addr, workers = workers_n, role = ?role, "recal is listening");
    Ok(Running {
        addr,
        state,
        admin_token,
        power_up: fast,
        shutdown: tx,
        server,
        workers,
    })
}

/// Logs whose upload had not settled (a crash between rename and commit, a refused upload)
/// and that no flight refers to are removed: one read for those few, never every flight.
async fn remove_orphans(store: &dyn crate::store::Store, logs: &LogStore) -> Result<()> {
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
            logs.discard(sha).await?;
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

//! The worker pool: N workers claim queued flights from the database and run the core on
//! blocking threads, never on the async runtime's. Each claim is held under a lease that the
//! worker renews while it works and that every final write names (docs/scale-out.md §1): a
//! claim whose lease expired — its process died or stalled — goes back to the queue (not an
//! attempt; `failed` after three), and a worker that lost its lease stores nothing. A claim cut
//! short by a crash of the only process is re-queued at its start. Errors of the core's I/O or
//! of storage count attempts; a log the method cannot use ends `rejected` with the core's
//! problem type.

use crate::log::read_log_threaded;
use crate::nav::estimator::{BiasSet, CalibrationError, CalibrationOptions, Estimate};
use crate::nav::units::{DEG_PER_H, MICRO_G};
use crate::service::http::problem::{calibration_problem_slug, type_uri};
use crate::service::state::Shared;
use crate::store::{Flight, Lease, LostWorker, NewEstimate, StoreError};
use crate::wire::{EstimateJson, NoiseJson};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use tokio::sync::watch;

/// How often a working worker renews its lease of `ttl_s`: three chances before it lapses.
fn renew_every(ttl_s: i64) -> Duration {
    Duration::from_millis(u64::try_from(ttl_s.max(3) * 1000 / 3).unwrap_or(10_000))
}

/// How often expired leases are looked for: every 5 s, or every half lease if shorter.
fn sweep_every(ttl_s: i64) -> Duration {
    Duration::from_millis(u64::try_from((ttl_s.max(1) * 500).min(5000)).unwrap_or(5000))
}

/// Lost leases after which a flight is `failed` (a log that kills its worker every time must
/// not take the fleet's workers down one after the other for ever).
pub const MAX_LOST_LEASES: i64 = 3;

/// A claimed flight and the lease it is held under.
struct Claim {
    flight: Flight,
    lease: Lease,
}

/// Starts `n` workers and the sweep of expired leases; they stop when `shutdown` turns true.
pub fn spawn(
    s: &Shared,
    n: usize,
    shutdown: watch::Receiver<bool>,
) -> Vec<tokio::task::JoinHandle<()>> {
    let mut tasks: Vec<_> = (0..n)
        .map(|i| {
            let s = s.clone();
            let mut stop = shutdown.clone();
            tokio::spawn(async move {
                s.workers_running.fetch_add(1, Ordering::SeqCst);
                run(&s, i, &mut stop).await;
                s.workers_running.fetch_sub(1, Ordering::SeqCst);
            })
        })
        .collect();
    let (s, mut stop) = (s.clone(), shutdown);
    tasks.push(tokio::spawn(async move { sweep(&s, &mut stop).await }));
    tasks
}

/// Re-queues the claims whose lease expired (their worker, in this process or another, is
/// gone), until `stop`.
async fn sweep(s: &Shared, stop: &mut watch::Receiver<bool>) {
    let problem = type_uri("worker-lost");
    let reason = format!(
        "its worker was lost {MAX_LOST_LEASES} times (the lease expired unrenewed each time)"
    );
    let lost = LostWorker {
        max_lost: MAX_LOST_LEASES,
        problem_type: &problem,
        reason: &reason,
    };
    let every = sweep_every(i64::from(s.config.lease_s));
    while !*stop.borrow() {
        match s.store.requeue_expired(&lost).await {
            Ok(r) if r.requeued + r.failed > 0 => {
                tracing::warn!(
                    requeued = r.requeued,
                    failed = r.failed,
                    "claims whose lease expired"
                );
                metrics::counter!("recal_leases_expired_total").increment(r.requeued + r.failed);
                metrics::counter!("recal_flights_total", "status" => "failed").increment(r.failed);
                s.work.notify_waiters();
            }
            Ok(_) => {}
            Err(e) => tracing::error!(error = %e, "cannot look for expired leases"),
        }
        tokio::select! {
            _ = tokio::time::sleep(every) => {}
            _ = stop.changed() => {}
        }
    }
}

/// A lease of `ttl_s` that no one else can guess or reuse.
fn new_lease(ttl_s: i64) -> Lease {
    Lease {
        token: hex::encode(crate::secret::random_bytes::<16>()),
        ttl_s,
    }
}

async fn run(s: &Shared, id: usize, stop: &mut watch::Receiver<bool>) {
    loop {
        if *stop.borrow() {
            return;
        }
        let lease = new_lease(i64::from(s.config.lease_s));
        match s.store.claim_next(&lease).await {
            Ok(Some(flight)) => process(s, Claim { flight, lease }).await,
            Ok(None) => {
                tokio::select! {
                    _ = s.work.notified() => {}
                    _ = tokio::time::sleep(Duration::from_secs(1)) => {}
                    _ = stop.changed() => {}
                }
            }
            Err(e) => {
                tracing::error!(worker = id, error = %e, "cannot claim work");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
        }
    }
}

/// The outcome of the core on one flight.
enum Outcome {
    Done(Box<Estimate>, crate::log::LogHeader),
    Rejected(CalibrationError),
    /// The stored log exceeds today's caps (stored before them, or under looser ones): no
    /// attempt would read it, so it is rejected once.
    OverCaps(crate::log::LogError),
    /// I/O or storage trouble: worth another attempt.
    Error(AttemptFailure),
}

/// Why an attempt failed and another may succeed; its text is what the flight records as
/// `last_error`.
#[derive(Debug, thiserror::Error)]
enum AttemptFailure {
    #[error("{doing} failed: {source}")]
    Store {
        doing: &'static str,
        source: StoreError,
    },
    #[error("the flight's unit vanished")]
    UnitVanished,
    #[error("cannot open the stored log {sha256} in {store}: {source}")]
    OpenLog {
        sha256: String,
        store: String,
        source: std::io::Error,
    },
    #[error("the stored log no longer reads: {0}")]
    LogUnreadable(crate::log::LogError),
    #[error("the core crashed: {0}")]
    CoreCrashed(tokio::task::JoinError),
    #[error("the fleet state could not be advanced: {0}")]
    FleetState(String),
    #[error("the unit's fleet state kept changing while this flight was fused")]
    FleetKeptChanging,
}

impl AttemptFailure {
    fn store(doing: &'static str) -> impl FnOnce(StoreError) -> AttemptFailure {
        move |source| AttemptFailure::Store { doing, source }
    }
}

async fn process(s: &Shared, c: Claim) {
    crate::crash::point("after-claim");
    // `instrument`, not `span.enter()`: a guard held across `.await` would leak the span
    // into whatever else runs on this thread meanwhile.
    let span = tracing::info_span!("flight", id = %c.flight.id, unit = %c.flight.unit_serial);
    // Stops renewing when the claim is over, however it ends (a panic in the job too).
    let _renewing = AbortOnDrop(tokio::spawn(renew(
        s.clone(),
        c.flight.id.clone(),
        c.lease.clone(),
    )));
    tracing::Instrument::instrument(process_in_span(s, &c), span).await;
}

/// Aborts its task when dropped.
struct AbortOnDrop(tokio::task::JoinHandle<()>);

impl Drop for AbortOnDrop {
    fn drop(&mut self) {
        self.0.abort();
    }
}

/// Renews `lease` on `flight_id` until aborted (the claim is over) or lost.
async fn renew(s: Shared, flight_id: String, lease: Lease) {
    let every = renew_every(lease.ttl_s);
    loop {
        tokio::time::sleep(every).await;
        match s.store.renew_lease(&flight_id, &lease).await {
            Ok(true) => {}
            Ok(false) => {
                // The result will be refused at its final write (`LeaseLost`).
                tracing::warn!(flight = %flight_id, "lease lost: the flight went back to the queue");
                return;
            }
            Err(e) => tracing::warn!(flight = %flight_id, error = %e, "cannot renew the lease"),
        }
    }
}

async fn process_in_span(s: &Shared, c: &Claim) {
    let f = &c.flight;
    let prepared = prepare(s, f).await;
    let (opts, noise) = match prepared {
        Ok(p) => p,
        Err(failure) => return fail(s, c, &failure).await,
    };
    let reader = match s.logs.reader(&f.log_sha256).await {
        Ok(r) => r,
        Err(source) => {
            let failure = AttemptFailure::OpenLog {
                sha256: f.log_sha256.clone(),
                store: s.logs.location().describe(),
                source,
            };
            return fail(s, c, &failure).await;
        }
    };
    // The same caps as at upload: a log stored before them (or under looser ones) is
    // refused here rather than taking more memory than a job is meant to.
    let read = s.config.read_options();
    let started = Instant::now();
    let outcome = tokio::task::spawn_blocking(move || {
        let log = match read_log_threaded(reader, read) {
            Ok(l) => l,
            Err(e) if e.kind == crate::log::LogErrorKind::TooLong => return Outcome::OverCaps(e),
            Err(e) => return Outcome::Error(AttemptFailure::LogUnreadable(e)),
        };
        match crate::calibrate_log(log, &opts) {
            Ok((e, header)) => Outcome::Done(Box::new(e), header),
            Err(e) => Outcome::Rejected(e),
        }
    })
    .await
    .unwrap_or_else(|e| Outcome::Error(AttemptFailure::CoreCrashed(e)));
    let label = match &outcome {
        Outcome::Done(..) => "estimated",
        Outcome::Rejected(_) => "rejected",
        Outcome::OverCaps(_) => "log_too_long",
        Outcome::Error(_) => "error",
    };
    metrics::histogram!("recal_core_duration_seconds", "outcome" => label)
        .record(started.elapsed().as_secs_f64());
    crate::crash::point("during-processing");
    match outcome {
        Outcome::Done(e, header) => {
            finish_estimated(s, c, &e, &header, &opts, noise, started).await
        }
        Outcome::Rejected(err) => {
            reject(s, c, calibration_problem_slug(&err), &err.to_string()).await
        }
        Outcome::OverCaps(err) => reject(s, c, "log-too-long", &err.to_string()).await,
        Outcome::Error(failure) => fail(s, c, &failure).await,
    }
}

/// Ends a flight `rejected` with the problem `slug` and `reason` (an attempt more would
/// change nothing).
async fn reject(s: &Shared, c: &Claim, slug: &str, reason: &str) {
    match s
        .store
        .finish_rejected(&c.flight.id, &c.lease, &type_uri(slug), reason)
        .await
    {
        Ok(()) => {
            metrics::counter!("recal_flights_total", "status" => "rejected").increment(1);
            tracing::info!(reason, "rejected");
        }
        Err(StoreError::LeaseLost(_)) => lease_lost(),
        Err(e) => fail(s, c, &AttemptFailure::store("storing the rejection")(e)).await,
    }
}

/// A final write refused because the claim's lease expired meanwhile: another worker has
/// (or will have) the flight, and this one's result is dropped.
fn lease_lost() {
    metrics::counter!("recal_leases_lost_total").increment(1);
    tracing::warn!("lease lost before the result was stored: the result is dropped");
}

/// The a-priori set (the log's `compensation_version`, else the latest published) and the
/// unit's class noise levels.
async fn prepare(
    s: &Shared,
    f: &Flight,
) -> Result<(CalibrationOptions, Option<NoiseJson>), AttemptFailure> {
    let unit = s
        .store
        .get_unit(&f.unit_serial)
        .await
        .map_err(AttemptFailure::store("reading the unit"))?
        .ok_or(AttemptFailure::UnitVanished)?;
    let set = match f.compensation_version {
        Some(v) => s.store.compensation_version(unit.id, v).await,
        None => s.store.latest_published(unit.id).await,
    }
    .map_err(AttemptFailure::store(
        "reading the a-priori compensation set",
    ))?;
    let prior = set.map_or(BiasSet::default(), |c| BiasSet {
        gyro_rad_s: c.gyro_deg_h.map(|g| g * DEG_PER_H),
        accel_m_s2: c.accel_ug.map(|a| a * MICRO_G),
    });
    let class = unit.sensor_class;
    let noise = NoiseJson {
        arw_deg_sqrt_h: class.arw_deg_sqrt_h,
        vrw_ug_sqrt_hz: class.vrw_ug_sqrt_hz,
    };
    let opts = CalibrationOptions {
        prior,
        noise: Some(class.noise_densities()),
        rest: crate::nav::rest::RestOptions::for_class(&class),
        ..Default::default()
    };
    Ok((opts, Some(noise)))
}

async fn fail(s: &Shared, c: &Claim, failure: &AttemptFailure) {
    let reason = failure.to_string();
    tracing::warn!(reason, "attempt failed");
    match s
        .store
        .record_failure(&c.flight.id, &c.lease, &reason, s.config.max_attempts)
        .await
    {
        Ok(crate::store::FlightStatus::Failed) => {
            metrics::counter!("recal_flights_total", "status" => "failed").increment(1);
        }
        Ok(_) => s.work.notify_one(),
        Err(StoreError::LeaseLost(_)) => lease_lost(),
        Err(e) => {
            tracing::error!(error = %e, "cannot record the failure; the flight goes back to the queue when its lease runs out")
        }
    }
}

/// Stores a done flight's estimate together with its unit's fleet-state change (one
/// transaction); when another write changed the unit's state meanwhile, the change is
/// recomputed from the new state. Then the fused proposal.
async fn finish_estimated(
    s: &Shared,
    c: &Claim,
    e: &Estimate,
    header: &crate::log::LogHeader,
    opts: &CalibrationOptions,
    noise: Option<NoiseJson>,
    started: Instant,
) {
    let f = &c.flight;
    let unit = match s.store.get_unit(&f.unit_serial).await {
        Ok(Some(u)) => u,
        Ok(None) => return fail(s, c, &AttemptFailure::UnitVanished).await,
        Err(err) => return fail(s, c, &AttemptFailure::store("reading the unit")(err)).await,
    };
    for _ in 0..FLEET_WRITE_ATTEMPTS {
        let mut json = EstimateJson::new(header, e, &opts.prior, noise);
        let fleet =
            match crate::service::fleet::fusion::gate_new_estimate(s, &unit, f, &mut json).await {
                Ok(w) => w,
                Err(err) => {
                    let failure = AttemptFailure::FleetState(err.problem.detail);
                    return fail(s, c, &failure).await;
                }
            };
        let record = NewEstimate {
            estimate: json.clone(),
            ground_track_deg: e.ground_track_deg.clone(),
        };
        match s
            .store
            .finish_done(
                &f.id,
                &c.lease,
                &record,
                fleet.as_ref().map(|(w, _)| w),
                Some(&crate::service::fleet::summary::job(
                    &unit,
                    s.config.policy.due(),
                )),
            )
            .await
        {
            Ok(()) => {
                metrics::counter!("recal_flights_total", "status" => "done").increment(1);
                tracing::info!(seconds = started.elapsed().as_secs_f64(), "estimated");
                if let Some((_, placed)) = &fleet {
                    if let Err(err) = crate::service::fleet::fusion::propose_from_fusion(
                        s, &unit, placed, &json, &f.id,
                    )
                    .await
                    {
                        tracing::warn!(error = %err.problem.detail, "no proposal from the fused state");
                    }
                }
                // The summary was rewritten with the estimate; a proposal that asks for an
                // approval or publishes rewrites it again (`policy`).
                return;
            }
            Err(StoreError::Conflict(_)) => continue,
            Err(StoreError::LeaseLost(_)) => return lease_lost(),
            Err(err) => {
                return fail(s, c, &AttemptFailure::store("storing the estimate")(err)).await;
            }
        }
    }
    fail(s, c, &AttemptFailure::FleetKeptChanging).await
}

/// How often a flight's fleet update is recomputed when another write came first.
const FLEET_WRITE_ATTEMPTS: usize = 8;

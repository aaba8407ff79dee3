//! The work queue's leases through the real store (SQLite, the real migrations;
//! docs/scale-out.md §1): a claim whose lease expired goes back to the queue without costing
//! an attempt and is `failed` after three lost leases; a worker that lost its lease can store
//! nothing — no estimate, rejection or attempt — while the worker that holds it can.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

mod common;

use recal::store::sqlite::SqliteStore;
use recal::store::{
    FlightStatus, FlightStore, Inserted, Lease, LostWorker, NewEstimate, NewFlight, StoreError,
};
use std::time::Duration;

const LOST: LostWorker<'static> = LostWorker {
    max_lost: 3,
    problem_type: "urn:recal:problem:worker-lost",
    reason: "its worker was lost 3 times",
};

/// A fresh store holding one unit and one queued flight; the flight's id.
async fn store_with_flight() -> (tempfile::TempDir, SqliteStore, String) {
    let (dir, store, unit) = common::store_with_unit("SN-LEASE").await;
    let inserted = store
        .insert_flight(&NewFlight {
            unit_id: unit.id,
            aircraft_registration: None,
            started_at: recal::store::Timestamp::from_unix_ms(1_800_000_000_000),
            unit_hour_meter_h: None,
            compensation_version: None,
            samples_sha256: format!("{:064x}", 1),
            log_sha256: format!("{:064x}", 1),
            log_size_bytes: 0,
            sample_count: 0,
            duration_s: 3600.0,
            sample_kind: "rate".into(),
            earth_model: "wgs84".into(),
        })
        .await
        .unwrap();
    let Inserted::New(f) = inserted else {
        panic!("a fresh store already had the flight")
    };
    (dir, store, f.id)
}

fn lease(token: &str, ttl_s: i64) -> Lease {
    Lease {
        token: token.into(),
        ttl_s,
    }
}

async fn lost_leases(store: &SqliteStore, id: &str) -> i64 {
    sqlx::query_scalar("SELECT lost_leases FROM flights WHERE id = ?")
        .bind(id)
        .fetch_one(store.pool())
        .await
        .unwrap()
}

/// Lets a lease of 0 s run out on the database's clock (millisecond resolution).
async fn expire() {
    tokio::time::sleep(Duration::from_millis(20)).await;
}

#[tokio::test]
async fn an_expired_claim_is_requeued_without_an_attempt_and_failed_after_three() {
    let (_dir, store, id) = store_with_flight().await;
    for lost in 1..=3 {
        let claimed = store.claim_next(&lease(&format!("t{lost}"), 0)).await;
        assert_eq!(claimed.unwrap().unwrap().id, id, "claim {lost}");
        expire().await;
        let swept = store.requeue_expired(&LOST).await.unwrap();
        let f = store.get_flight(&id).await.unwrap().unwrap();
        assert_eq!(f.attempts, 0, "a lost worker is not an attempt");
        assert_eq!(lost_leases(&store, &id).await, lost);
        if lost < 3 {
            assert_eq!((swept.requeued, swept.failed), (1, 0));
            assert_eq!(f.status, FlightStatus::Queued);
        } else {
            assert_eq!((swept.requeued, swept.failed), (0, 1));
            assert_eq!(f.status, FlightStatus::Failed);
            assert_eq!(f.problem_type.as_deref(), Some(LOST.problem_type));
            assert_eq!(f.reason.as_deref(), Some(LOST.reason));
        }
    }
    assert!(store.claim_next(&lease("t4", 30)).await.unwrap().is_none());
}

#[tokio::test]
async fn a_live_lease_is_kept_and_renewed_only_by_its_holder() {
    let (_dir, store, id) = store_with_flight().await;
    let held = lease("holder", 30);
    store.claim_next(&held).await.unwrap().unwrap();
    expire().await;
    assert_eq!(
        store.requeue_expired(&LOST).await.unwrap().requeued,
        0,
        "an unexpired claim stays with its worker"
    );
    assert!(store.renew_lease(&id, &held).await.unwrap());
    assert!(!store.renew_lease(&id, &lease("other", 30)).await.unwrap());
    // Renewal moves the expiry: a lease of 0 s renewed to 30 s is no longer expired.
    let (_dir2, store2, id2) = store_with_flight().await;
    let short = lease("short", 0);
    store2.claim_next(&short).await.unwrap().unwrap();
    assert!(store2.renew_lease(&id2, &lease("short", 30)).await.unwrap());
    expire().await;
    assert_eq!(store2.requeue_expired(&LOST).await.unwrap().requeued, 0);
}

#[tokio::test]
async fn a_worker_that_lost_its_lease_stores_nothing_and_the_new_holder_does() {
    let (_dir, store, id) = store_with_flight().await;
    let (template, track) = recal::cli::template_estimate().unwrap();
    let estimate = NewEstimate {
        estimate: template,
        ground_track_deg: track,
    };
    let stale = lease("stale", 0);
    store.claim_next(&stale).await.unwrap().unwrap();
    expire().await;
    assert_eq!(store.requeue_expired(&LOST).await.unwrap().requeued, 1);
    let holder = lease("holder", 30);
    assert_eq!(store.claim_next(&holder).await.unwrap().unwrap().id, id);

    let lost = |r: Result<(), StoreError>, what: &str| {
        assert!(matches!(r, Err(StoreError::LeaseLost(_))), "{what}: {r:?}");
    };
    lost(
        store.finish_done(&id, &stale, &estimate, None, None).await,
        "estimate",
    );
    lost(
        store
            .finish_rejected(&id, &stale, "urn:recal:problem:x", "x")
            .await,
        "rejection",
    );
    lost(
        store.record_failure(&id, &stale, "x", 3).await.map(|_| ()),
        "attempt",
    );
    assert!(!store.renew_lease(&id, &stale).await.unwrap());
    assert!(store.estimate(&id).await.unwrap().is_none(), "no estimate");
    let f = store.get_flight(&id).await.unwrap().unwrap();
    assert_eq!((f.status, f.attempts), (FlightStatus::Processing, 0));

    store
        .finish_done(&id, &holder, &estimate, None, None)
        .await
        .unwrap();
    assert!(store.estimate(&id).await.unwrap().is_some());
    assert_eq!(
        store.get_flight(&id).await.unwrap().unwrap().status,
        FlightStatus::Done
    );
    // Done is final: the holder's lease is spent too.
    lost(
        store.finish_done(&id, &holder, &estimate, None, None).await,
        "a second estimate",
    );
}

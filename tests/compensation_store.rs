//! Compensation sets through their life cycle in the real store (SQLite, the real
//! migrations): who supersedes whom, what a publish and a revoke may touch, and what
//! migration 0012 makes of the states written before it (issue 16).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

mod common;

use recal::store::sqlite::{MIGRATOR, SqliteStore};
use recal::store::{
    CompensationSet, CompensationStore, NewCompensation, Person, Publication, RegistryStore,
    SetSource, SetStatus, StoreError, Unit, WorkOrder,
};

fn wo() -> WorkOrder {
    WorkOrder::parse("WO-7").unwrap()
}

/// Proposes a set whose values name it (gyro x = `tag` / 1000 °/h).
async fn propose(store: &SqliteStore, u: &Unit, source: SetSource, tag: f64) -> i64 {
    store
        .propose_compensation(&NewCompensation {
            unit_id: u.id,
            gyro_deg_h: [tag / 1000.0, 0.0, 0.0],
            accel_ug: [tag, 0.0, 0.0],
            source,
            method: "test".into(),
            source_flight_id: None,
            proposed_by: "alice".into(),
            note: None,
        })
        .await
        .unwrap()
        .version
}

async fn publish(store: &SqliteStore, u: &Unit, version: i64) -> Result<CompensationSet, String> {
    store
        .publish_compensation(
            u.id,
            version,
            &Publication {
                by: "alice",
                work_order: &wo(),
                approved_by: None,
                as_found_json: None,
            },
        )
        .await
        .map_err(|e| match e {
            StoreError::Conflict(m) => m,
            other => panic!("not a conflict: {other}"),
        })
}

async fn ask_approval(store: &SqliteStore, u: &Unit, version: i64) -> Result<(), String> {
    store
        .request_approval(
            u.id,
            version,
            Person {
                name: "alice",
                id: "key:alice",
            },
            &wo(),
            "above the bound",
        )
        .await
        .map(|_| ())
        .map_err(|e| match e {
            StoreError::Conflict(m) => m,
            other => panic!("not a conflict: {other}"),
        })
}

async fn state(store: &SqliteStore, u: &Unit, version: i64) -> (SetStatus, Option<i64>) {
    let s = store
        .compensation_version(u.id, version)
        .await
        .unwrap()
        .unwrap();
    (s.status, s.superseded_by)
}

#[tokio::test]
async fn a_fused_proposal_supersedes_only_older_fused_ones_nobody_asked_to_publish() {
    let (_dir, store, u) = common::store_with_unit("SN-LIFE").await;
    let person = propose(&store, &u, SetSource::Explicit, 1.0).await;
    let fused_1 = propose(&store, &u, SetSource::Fused, 2.0).await;
    let fused_2 = propose(&store, &u, SetSource::Fused, 3.0).await;
    assert_eq!(
        state(&store, &u, fused_1).await,
        (SetStatus::Superseded, Some(fused_2))
    );
    assert_eq!(
        state(&store, &u, person).await,
        (SetStatus::Proposed, None),
        "a person's proposal is never superseded by the filter"
    );
    ask_approval(&store, &u, fused_2).await.unwrap();
    let fused_3 = propose(&store, &u, SetSource::Fused, 4.0).await;
    assert_eq!(
        state(&store, &u, fused_2).await,
        (SetStatus::Proposed, None),
        "a proposal waiting for its approver stays"
    );
    let fused_4 = propose(&store, &u, SetSource::Fused, 5.0).await;
    assert_eq!(
        state(&store, &u, fused_3).await,
        (SetStatus::Superseded, Some(fused_4))
    );

    // A superseded proposal is refused at once, for a publish and for an approval request.
    let why = publish(&store, &u, fused_1).await.unwrap_err();
    assert!(
        why.contains(&format!("superseded by version {fused_2}")),
        "{why}"
    );
    let why = ask_approval(&store, &u, fused_3).await.unwrap_err();
    assert!(
        why.contains(&format!("superseded by version {fused_4}")),
        "{why}"
    );

    // A publish supersedes every older proposal — the person's and the waiting one too:
    // versions only grow, so none of them could be published any more.
    publish(&store, &u, fused_4).await.unwrap();
    for v in [person, fused_2] {
        assert_eq!(
            state(&store, &u, v).await,
            (SetStatus::Superseded, Some(fused_4))
        );
    }
    assert_eq!(
        store.pending_approvals(Some(u.id)).await.unwrap(),
        vec![],
        "a superseded request waits for nobody"
    );
    let why = publish(&store, &u, fused_2).await.unwrap_err();
    assert!(
        why.contains(&format!("superseded by version {fused_4}")),
        "{why}"
    );
    let why = publish(&store, &u, fused_4).await.unwrap_err();
    assert!(why.contains("is published"), "{why}");

    // A newer proposal, published over: the old published set is retired, not superseded.
    let next = propose(&store, &u, SetSource::Explicit, 6.0).await;
    publish(&store, &u, next).await.unwrap();
    assert_eq!(state(&store, &u, fused_4).await, (SetStatus::Retired, None));
}

#[tokio::test]
async fn a_revoke_restores_the_newest_set_ever_published_never_a_proposal() {
    let (_dir, store, u) = common::store_with_unit("SN-LIFE").await;
    let first = propose(&store, &u, SetSource::Explicit, 10.0).await;
    publish(&store, &u, first).await.unwrap();
    let good = propose(&store, &u, SetSource::Explicit, 20.0).await;
    publish(&store, &u, good).await.unwrap();
    // Proposals between the good set and the bad one, never published: superseded later.
    let _fused = propose(&store, &u, SetSource::Fused, 30.0).await;
    let _person = propose(&store, &u, SetSource::Explicit, 40.0).await;
    let bad = propose(&store, &u, SetSource::Explicit, 50.0).await;
    publish(&store, &u, bad).await.unwrap();
    let restored = store
        .revoke_compensation(u.id, bad, "bob", &wo(), "bad bench data", None)
        .await
        .unwrap();
    assert!(restored.version > bad);
    assert_eq!(restored.status, SetStatus::Published);
    assert_eq!(
        restored.accel_ug[0], 20.0,
        "the values of version {good}, the newest set ever published before the revoked one"
    );
    assert_eq!(state(&store, &u, bad).await, (SetStatus::Revoked, None));
    // The revoke's new version is a publish: older proposals cannot follow it.
    let late = propose(&store, &u, SetSource::Explicit, 60.0).await;
    let older = propose(&store, &u, SetSource::Explicit, 70.0).await;
    publish(&store, &u, older).await.unwrap();
    let why = publish(&store, &u, late).await.unwrap_err();
    assert!(
        why.contains(&format!("superseded by version {older}")),
        "{why}"
    );
}

/// Migration 0012 on a database as 0011 left it: formerly published sets become `retired`,
/// proposals older than a publish and fused proposals replaced by newer fused ones become
/// `superseded` (naming by whom), and the rest is untouched.
#[tokio::test]
async fn migration_0012_gives_the_old_states_their_new_names() {
    let dir = tempfile::tempdir().unwrap();
    let url = format!("sqlite://{}", dir.path().join("recal.db").display());
    let opts = <sqlx::sqlite::SqliteConnectOptions as std::str::FromStr>::from_str(&url)
        .unwrap()
        .create_if_missing(true)
        .foreign_keys(true);
    let pool = sqlx::SqlitePool::connect_with(opts).await.unwrap();
    MIGRATOR.run_to(11, &pool).await.unwrap();
    sqlx::query(
        "INSERT INTO units (id, serial, part_number, sensor_class, limit_gyro_deg_h, limit_accel_ug, created_at) \
         VALUES (1, 'SN-OLD', 'HG-9900', 'navigation', 0.05, 100.0, '2026-01-01T00:00:00.000Z')",
    )
    .execute(&pool)
    .await
    .unwrap();
    // (version, status, source, asked to publish)
    let rows = [
        (1, "superseded", "explicit", false), // formerly published
        (2, "proposed", "fused", false),      // older than the publish of 4
        (3, "proposed", "explicit", true),    // older than 4, waiting
        (4, "published", "explicit", false),
        (5, "proposed", "fused", false), // replaced by fused 6
        (6, "proposed", "fused", true),  // waiting: stays, though 7 is newer
        (7, "proposed", "fused", false),
        (8, "proposed", "explicit", false), // a person's: stays
    ];
    for (v, status, source, asked) in rows {
        let published = (status != "proposed").then_some("2026-01-02T00:00:00.000Z");
        let asked_at = asked.then_some("2026-01-02T00:00:00.000Z");
        sqlx::query(
            "INSERT INTO compensation_sets (unit_id, version, status, gyro_x_deg_h, gyro_y_deg_h, gyro_z_deg_h, \
             accel_x_ug, accel_y_ug, accel_z_ug, source, method, content_sha256, proposed_by, proposed_at, published_at, \
             approval_requested_at) VALUES (1, ?, ?, 0, 0, 0, 0, 0, 0, ?, 'm', 'h', 'a', '2026-01-01T00:00:00.000Z', ?, ?)",
        )
        .bind(v)
        .bind(status)
        .bind(source)
        .bind(published)
        .bind(asked_at)
        .execute(&pool)
        .await
        .unwrap();
    }
    pool.close().await;

    let store = SqliteStore::open(&url).await.unwrap();
    let unit = store.get_unit("SN-OLD").await.unwrap().expect("the unit");
    let want = [
        (1, SetStatus::Retired, None),
        (2, SetStatus::Superseded, Some(4)),
        (3, SetStatus::Superseded, Some(4)),
        (4, SetStatus::Published, None),
        (5, SetStatus::Superseded, Some(6)),
        (6, SetStatus::Proposed, None),
        (7, SetStatus::Proposed, None),
        (8, SetStatus::Proposed, None),
    ];
    for (v, status, by) in want {
        assert_eq!(state(&store, &unit, v).await, (status, by), "version {v}");
    }
    assert_eq!(
        store.last_approved(unit.id).await.unwrap(),
        None,
        "nothing here was approved by a second person"
    );
}

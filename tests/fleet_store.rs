//! The fleet ledger through the real store (SQLite, the real migrations): flights and resets
//! arriving out of order are placed one by one as the worker places them — from the stored
//! rows around their place, whole states kept on checkpoints only — and the stored ledger,
//! read back with the states between checkpoints replayed, equals a full rebuild in time
//! order (1e-12 relative; the computation is the same, so in practice bit for bit).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

mod common;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use recal::fleet::filter::{Matrix5, symmetric};
use recal::fleet::ledger::{CHECKPOINT_EVERY, NewEntry, Source};
use recal::service::fleet::rows::entries_of_rows;
use recal::service::fleet::state::{plan, rebuilt};
use recal::service::fleet::views::model_of;
use recal::store::{CompensationStore, FleetStore, FlightStore, NewEstimate, NewFlight};

const HOUR_MS: i64 = 3_600_000;

fn wo() -> recal::store::WorkOrder {
    recal::store::WorkOrder::parse("WO-1").unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stored_ledger_built_out_of_order_equals_a_full_rebuild() {
    let (_dir, store, unit) = common::store_with_unit("SN-LEDGER").await;
    let model = model_of(&unit);
    let (template, _) = recal::cli::template_estimate().unwrap();
    let c = template.covariance_si.unwrap();
    // As every flight's entry has it (`fleet_state::flight_entry`).
    let cov = symmetric(&Matrix5::from_fn(|i, j| c[i][j]));
    let mut rng = ChaCha8Rng::seed_from_u64(8);

    // 70 flights 6 h apart, two of them far off (gated), one the core marked suspect, and
    // two resets; arriving mostly in time, some late by up to 20 places (past checkpoints).
    let mut arrivals: Vec<(i64, Option<usize>)> =
        (0..70).map(|k| (k as i64 * 6 * HOUR_MS, Some(k))).collect();
    arrivals.push((100 * HOUR_MS + 1, None));
    arrivals.push((300 * HOUR_MS + 1, None));
    arrivals.sort();
    for _ in 0..10 {
        let a = rng.gen_range(0..arrivals.len() - 21);
        let item = arrivals.remove(a);
        arrivals.insert(a + rng.gen_range(1..=20), item);
    }
    let mut news = Vec::new();
    let (mut flights, mut resets) = (0, 0);
    for (at_ms, flight) in arrivals {
        let started_at = recal::store::Timestamp::from_unix_ms(1_800_000_000_000 + at_ms);
        let at_ms = 1_800_000_000_000 + at_ms;
        let source = match flight {
            Some(k) => {
                let id = store
                    .import_estimated(&[(
                        NewFlight {
                            unit_id: unit.id,
                            aircraft_registration: None,
                            started_at,
                            unit_hour_meter_h: None,
                            compensation_version: Some(1),
                            samples_sha256: format!("{k:064x}"),
                            log_sha256: format!("{k:064x}"),
                            log_size_bytes: 0,
                            sample_count: 0,
                            duration_s: 5400.0,
                            sample_kind: "rate".into(),
                            earth_model: "wgs84".into(),
                        },
                        NewEstimate {
                            estimate: template.clone(),
                            ground_track_deg: Vec::new(),
                        },
                    )])
                    .await
                    .unwrap()
                    .remove(0);
                let mut z = template.epsilon_si();
                z[0] += cov[(0, 0)].sqrt() * rng.gen_range(-1.0..1.0);
                if k == 30 || k == 31 {
                    z[0] += 1e3 * cov[(0, 0)].sqrt();
                }
                flights += 1;
                Source::Flight {
                    id,
                    duration_h: 1.5,
                    meter_h: None,
                    z,
                    cov,
                    core_suspect: k == 50,
                }
            }
            None => {
                let ev = store
                    .add_reset_event(
                        unit.id,
                        recal::store::ResetKind::SensorReplaced,
                        started_at,
                        None,
                        "test",
                        &wo(),
                    )
                    .await
                    .unwrap();
                resets += 1;
                Source::Reset { id: ev.id }
            }
        };
        let entry = NewEntry { at_ms, source };
        news.push((entry.clone(), Some(1)));
        let delta = if flight.is_some() { (1, 0) } else { (0, 1) };
        let (write, _) = plan(&store, &unit, entry, delta, Some(1)).await.unwrap();
        store.write_fleet(&write, None).await.unwrap();
    }

    let stored = store.ledger(unit.id, None, None).await.unwrap();
    assert_eq!(stored.len(), 72);
    let checkpoints = stored.iter().filter(|r| r.state.is_some()).count();
    assert!(
        checkpoints < stored.len() / 4 && checkpoints >= stored.len() / CHECKPOINT_EVERY,
        "{checkpoints} checkpoints in {} entries",
        stored.len()
    );
    let got = entries_of_rows(&model, None, &stored).unwrap();
    let full = rebuilt(&model, unit.id, news, (flights, resets));
    let want = entries_of_rows(&model, None, &full.rows).unwrap();
    assert_eq!(got.len(), want.len());
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300);
    for (k, (g, w)) in got.iter().zip(&want).enumerate() {
        assert_eq!(g.order(), w.order(), "entry {k}");
        assert!(close(g.hours, w.hours), "entry {k}: hours");
        assert_eq!(g.outcome.suspect, w.outcome.suspect, "entry {k}");
        assert!(
            g.state
                .x
                .iter()
                .zip(w.state.x.iter())
                .all(|(a, b)| close(*a, *b)),
            "entry {k}: x"
        );
        assert!(
            g.state
                .p
                .iter()
                .zip(w.state.p.iter())
                .all(|(a, b)| close(*a, *b)),
            "entry {k}: P"
        );
        assert_eq!(
            (g.state.fused, g.state.suspects, g.state.resets),
            (w.state.fused, w.state.suspects, w.state.resets)
        );
    }
    let last = got.last().unwrap().state;
    assert_eq!(last.resets, 2);
    assert_eq!(last.suspects, 2, "the two jumps were gated: {last:?}");
    let not_fused = got
        .iter()
        .filter(|e| e.is_flight() && e.outcome.suspect)
        .count();
    assert_eq!(not_fused, 3, "the gated flights and the core's suspect one");
    // The latest state kept beside the ledger is the ledger's last.
    let row = store.fleet_state(unit.id).await.unwrap().unwrap();
    assert_eq!(
        recal::fleet::stored::decode_state(&row.state).unwrap(),
        last
    );
    assert_eq!(
        (row.flights_done, row.resets, row.entries),
        (flights, resets, 72)
    );
}

/// The four-eyes rule holds in the store itself, inside the publishing transaction: a request
/// cannot be approved under the requester's own identity, whatever the names say.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_store_refuses_an_approval_by_the_requesters_own_identity() {
    use recal::store::{NewCompensation, Person, Publication, StoreError};
    let (_dir, store, unit) = common::store_with_unit("SN-4EYE").await;
    let set = store
        .propose_compensation(&NewCompensation {
            unit_id: unit.id,
            gyro_deg_h: [0.0; 3],
            accel_ug: [80.0, 0.0, 0.0],
            source: recal::store::SetSource::Explicit,
            method: "manual".into(),
            source_flight_id: None,
            proposed_by: "ann".into(),
            note: None,
        })
        .await
        .unwrap();
    let ann = Person {
        name: "ann",
        id: "key:k1",
    };
    let waiting = store
        .request_approval(unit.id, set.version, ann, &wo(), "above the bound")
        .await
        .unwrap();
    assert_eq!(waiting.approval_requested_by_id.as_deref(), Some("key:k1"));
    let publish = |approver: Person<'static>| {
        let store = &store;
        async move {
            store
                .publish_compensation(
                    unit.id,
                    set.version,
                    &Publication {
                        by: "ann",
                        work_order: &wo(),
                        approved_by: Some(approver),
                        as_found_json: None,
                    },
                )
                .await
        }
    };
    let same_key_other_name = Person {
        name: "someone else",
        id: "key:k1",
    };
    assert!(matches!(
        publish(same_key_other_name).await,
        Err(StoreError::Conflict(_))
    ));
    let other_key_same_name = Person {
        name: "ann",
        id: "key:k2",
    };
    let published = publish(other_key_same_name).await.unwrap();
    assert_eq!(published.status, recal::store::SetStatus::Published);
    assert_eq!(published.approved_by_id.as_deref(), Some("key:k2"));
}

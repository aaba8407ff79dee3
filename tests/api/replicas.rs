//! Two API replicas on one database (docs/scale-out.md §2): what one writes, the other's
//! caches learn within a second — a publish is what the other serves at power-up, a revoked
//! key is refused by the other — and a unit holding a newer version than a replica has heard
//! of yet is never answered with an older one.

use super::support::*;
use serde_json::Value;
use std::time::{Duration, Instant};

/// Polls `ask` until `done` holds of its answer; how long it took (panics past 1 s, the
/// bound the service promises; the feed is read every 0.5 s).
async fn within_a_second<F, Fut>(
    what: &str,
    mut ask: F,
    done: impl Fn(u16, &Value) -> bool,
) -> Duration
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = reqwest::Response>,
{
    let t0 = Instant::now();
    loop {
        let r = ask().await;
        let status = r.status().as_u16();
        let body: Value = r.json().await.unwrap_or(Value::Null);
        if done(status, &body) {
            return t0.elapsed();
        }
        assert!(
            t0.elapsed() < Duration::from_secs(1),
            "{what}: still {status} {body} after 1 s"
        );
        tokio::time::sleep(Duration::from_millis(25)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_publish_and_a_revocation_on_one_replica_reach_the_other_within_a_second() {
    let a = spawn_app().await;
    let b = spawn_replica_of(&a).await;
    a.unit_on_aircraft("SN-REP", "UR-REP").await;
    let v1 = a
        .propose("SN-REP", [0.001, 0.0, 0.0], [1.0, 0.0, 0.0])
        .await;
    assert_eq!(a.publish("SN-REP", v1, "WO-REP-1").await.status(), 200);
    let unit = client_with_key(&a.key_token("unit", Some("SN-REP"), "SN-REP").await);
    let power_up = |app: &TestApp, etag: Option<&str>| {
        let mut r = unit.get(app.url("/v1/units/SN-REP/compensation"));
        if let Some(t) = etag {
            r = r.header("if-none-match", t);
        }
        async move { r.send().await.unwrap() }
    };
    let r = power_up(&b, None).await;
    assert_eq!(r.status(), 200);
    assert_eq!(r.json::<Value>().await.unwrap()["version"], v1);

    // v2 on A. A unit that was just served it by A and asks B at once, with v2's ETag, hears
    // 304 with v2's ETag — never v1, which B may still hold.
    let v2 = a
        .propose("SN-REP", [0.002, 0.0, 0.0], [2.0, 0.0, 0.0])
        .await;
    assert_eq!(a.publish("SN-REP", v2, "WO-REP-2").await.status(), 200);
    let from_a = power_up(&a, None).await;
    let etag2 = from_a.headers()["etag"].to_str().unwrap().to_string();
    let r = power_up(&b, Some(&etag2)).await;
    assert_eq!(r.status(), 304, "B answered a unit holding v2");
    assert_eq!(r.headers()["etag"].to_str().unwrap(), etag2);
    // A made-up newer version (no replica ever served it) gets the newest set there is, each
    // time: the store is asked, and knows none newer.
    for _ in 0..3 {
        let r = power_up(&b, Some("\"999-0000000000000000-0\"")).await;
        assert_eq!(r.status(), 200);
        assert_eq!(r.json::<Value>().await.unwrap()["version"], v2);
    }
    // And a unit with no ETag gets v2 from B within the second.
    let v3 = a
        .propose("SN-REP", [0.003, 0.0, 0.0], [3.0, 0.0, 0.0])
        .await;
    assert_eq!(a.publish("SN-REP", v3, "WO-REP-3").await.status(), 200);
    let took = within_a_second(
        "B serving v3",
        || power_up(&b, None),
        |status, body| status == 200 && body["version"] == v3,
    )
    .await;
    println!("a publish on A was served by B after {took:?}");

    // A maintenance key, used on B (so B holds it), revoked on A: B refuses it within 1 s.
    let token = a.key_token("maintenance", None, "mx-rep").await;
    let mx = client_with_key(&token);
    assert_eq!(
        mx.get(b.url("/v1/units")).send().await.unwrap().status(),
        200
    );
    let id = a.key_id(|k| k["name"] == "mx-rep").await;
    assert!(a.revoke_key(&id).await.status().is_success());
    let took = within_a_second(
        "B refusing the revoked key",
        || {
            let r = mx.get(b.url("/v1/units"));
            async move { r.send().await.unwrap() }
        },
        |status, _| status == 401 || status == 410,
    )
    .await;
    println!("a revocation on A was refused by B after {took:?}");
    // The unit's power-up read on B's fast path too.
    let id = a.key_id(|k| k["name"] == "SN-REP").await;
    assert!(a.revoke_key(&id).await.status().is_success());
    within_a_second(
        "B refusing the revoked unit key",
        || power_up(&b, None),
        |status, _| status == 401 || status == 410,
    )
    .await;
    // And one revoked at the machine, by `recal keys revoke`, while both run.
    let token = a.key_token("viewer", None, "viewer-rep").await;
    let viewer = client_with_key(&token);
    assert_eq!(
        viewer
            .get(b.url("/v1/units"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    let id = a.key_id(|k| k["name"] == "viewer-rep").await;
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["keys", "revoke", &id, "--data"])
        .arg(a.dir.path().join("data"))
        .args(crate::support::logs_args(&a.dir.path().join("data")))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for app in [&a, &b] {
        within_a_second(
            "a replica refusing the key revoked at the machine",
            || {
                let r = viewer.get(app.url("/v1/units"));
                async move { r.send().await.unwrap() }
            },
            |status, _| status == 401 || status == 410,
        )
        .await;
    }
    b.stop().await;
    a.stop().await;
}

//! The power-up read's own path (`service::api::power_up`) answers exactly as the application
//! does — status, body, ETag, 304, request id — for the reads it takes, and leaves every other
//! case (no set, another unit's key, a revoked key, auth off) to the application's answer.

use super::support::*;
use serde_json::Value;

/// A read of the power-up route, through the fast path or (with a query, which the route
/// ignores) through the application: status, ETag, content type, body, request id.
async fn read(
    client: &reqwest::Client,
    url: &str,
    headers: &[(&str, &str)],
) -> (u16, Option<String>, Option<String>, Vec<u8>, Option<String>) {
    let mut r = client.get(url);
    for (k, v) in headers {
        r = r.header(*k, *v);
    }
    let r = r.send().await.unwrap();
    let h = |name: &str| {
        r.headers()
            .get(name)
            .map(|v| v.to_str().unwrap().to_string())
    };
    let (etag, kind, id) = (h("etag"), h("content-type"), h("x-request-id"));
    (
        r.status().as_u16(),
        etag,
        kind,
        r.bytes().await.unwrap().to_vec(),
        id,
    )
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_fast_path_answers_as_the_application_and_leaves_it_the_rest() {
    let app = spawn_app().await;
    let fast_answers = || app.running.as_ref().unwrap().power_up.answered();
    app.unit_on_aircraft("SN-FAST", "UR-FST").await;
    app.unit_on_aircraft("SN-OTHER", "UR-OTH").await;
    let token = app.key_token("unit", Some("SN-FAST"), "sn-fast").await;
    let unit = client_with_key(&token);
    let fast = app.url("/v1/units/SN-FAST/compensation");
    let slow = app.url("/v1/units/SN-FAST/compensation?via=application");

    // No set yet: the application's 404 problem, for both.
    let (a, b) = (read(&unit, &fast, &[]).await, read(&unit, &slow, &[]).await);
    assert_eq!((a.0, &a.3), (404, &b.3));
    assert_eq!(fast_answers(), 0, "a set not cached is the application's");

    let v = app
        .propose("SN-FAST", [0.01, 0.0, 0.0], [5.0, 0.0, 0.0])
        .await;
    assert_eq!(app.publish("SN-FAST", v, "WO-FAST").await.status(), 200);
    // The first read caches the set (the application's), the second is the fast path's.
    let via_app = read(&unit, &slow, &[]).await;
    let before = fast_answers();
    let via_fast = read(&unit, &fast, &[]).await;
    assert_eq!(
        fast_answers(),
        before + 1,
        "the plain read is answered from memory"
    );
    assert_eq!(via_fast.0, 200);
    assert_eq!(
        (&via_fast.0, &via_fast.1, &via_fast.2, &via_fast.3),
        (&via_app.0, &via_app.1, &via_app.2, &via_app.3),
        "the same answer by either path"
    );
    let set: Value = serde_json::from_slice(&via_fast.3).unwrap();
    assert_eq!(set["version"], v);
    // Request ids: a fresh one on each answer, the client's own echoed.
    let id = via_fast.4.clone().unwrap();
    assert_eq!(id.len(), 36, "{id}");
    assert_ne!(read(&unit, &fast, &[]).await.4.unwrap(), id);
    let mine = [("x-request-id", "trace-me-42")];
    assert_eq!(
        read(&unit, &fast, &mine).await.4.as_deref(),
        Some("trace-me-42")
    );
    assert_eq!(
        read(&unit, &slow, &mine).await.4.as_deref(),
        Some("trace-me-42")
    );
    // If-None-Match: 304 with the ETag and no body, by either path (weak and lists too).
    let etag = via_fast.1.clone().unwrap();
    for tag in [
        etag.clone(),
        format!("W/{etag}"),
        format!("\"other\", {etag}"),
        "*".into(),
    ] {
        let hdr = [("if-none-match", tag.as_str())];
        let (f, s) = (
            read(&unit, &fast, &hdr).await,
            read(&unit, &slow, &hdr).await,
        );
        assert_eq!(
            (f.0, &f.1, f.3.len()),
            (304, &Some(etag.clone()), 0),
            "{tag}"
        );
        assert_eq!((f.0, &f.1, &f.3), (s.0, &s.1, &s.3), "{tag}");
    }
    let stale = [("if-none-match", "\"stale\"")];
    assert_eq!(read(&unit, &fast, &stale).await.0, 200);
    let answered = fast_answers();

    // Another unit's key, no key, a wrong key: the application's answers, not the set.
    let other = app.key("unit", Some("SN-OTHER"), "sn-other").await;
    let (f, s) = (
        read(&other, &fast, &[]).await,
        read(&other, &slow, &[]).await,
    );
    assert_eq!(
        (f.0, &f.3),
        (404, &s.3),
        "another unit's key sees no such unit"
    );
    let anonymous = reqwest::Client::new();
    assert_eq!(read(&anonymous, &fast, &[]).await.0, 401);
    let wrong = client_with_key(&format!("recal_{}", "0".repeat(64)));
    assert_eq!(read(&wrong, &fast, &[]).await.0, 401);
    // A path the router decodes: the application's.
    assert_eq!(
        read(&unit, &app.url("/v1/units/SN%2DFAST/compensation"), &[])
            .await
            .0,
        200
    );
    assert_eq!(
        fast_answers(),
        answered,
        "none of those was the fast path's"
    );

    // A revoked key is refused at once, by the fast path's ring as by the application.
    let id = app.key_id(|k| k["name"] == "sn-fast").await;
    let r = app.revoke_key(&id).await;
    assert_eq!(r.status(), 200);
    assert_eq!(read(&unit, &fast, &[]).await.0, 401);
    assert_eq!(fast_answers(), answered);

    // A publish is served at once: the cache entry is replaced, and so is the fast answer.
    let v2 = app
        .propose("SN-FAST", [0.01, 0.0, 0.0], [6.0, 0.0, 0.0])
        .await;
    let r = app.publish("SN-FAST", v2, "WO-FAST-2").await;
    assert_eq!(r.status(), 200, "{}", r.text().await.unwrap());
    let admin_read = read(&app.client, &fast, &[]).await;
    let set: Value = serde_json::from_slice(&admin_read.3).unwrap();
    assert_eq!(set["version"], v2);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_auth_off_every_power_up_read_is_the_applications() {
    let app = spawn_app_with(|c| c.auth = recal::service::config::AuthMode::Off).await;
    app.unit_on_aircraft("SN-OPEN", "UR-OPN").await;
    let v = app.propose("SN-OPEN", [0.0; 3], [1.0, 0.0, 0.0]).await;
    assert_eq!(app.publish("SN-OPEN", v, "WO-OPEN").await.status(), 200);
    for _ in 0..3 {
        assert_eq!(
            app.get("/v1/units/SN-OPEN/compensation").await.status(),
            200
        );
    }
    assert_eq!(app.running.as_ref().unwrap().power_up.answered(), 0);
    app.stop().await;
}

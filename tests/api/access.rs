//! Access control over real HTTP: the route table of service.md cell by cell, keys (shown
//! once, listed without tokens, revoked at once), 401/403/404 as problems, the dashboard's
//! session cookie and CSRF, auth off, the first start's admin token, `recal keys`.

use super::crash::start_binary_with;
use super::support::*;
use serde_json::{Value, json};

/// service.md's route table, written out independently of the code: (method, route, who).
/// `unit+` means "the unit itself, and the named role and up".
const TABLE: &[(&str, &str, &str)] = &[
    ("POST", "/v1/aircraft", "admin"),
    ("GET", "/v1/aircraft", "viewer"),
    ("GET", "/v1/aircraft/{registration}", "viewer"),
    ("POST", "/v1/units", "admin"),
    ("GET", "/v1/units", "viewer"),
    ("GET", "/v1/units/{serial}", "viewer"),
    ("PUT", "/v1/units/{serial}/installation", "maintenance"),
    ("POST", "/v1/units/{serial}/events", "maintenance"),
    ("POST", "/v1/units/{serial}/flights", "unit+maintenance"),
    ("GET", "/v1/units/{serial}/flights", "viewer"),
    ("GET", "/v1/flights/{id}", "viewer"),
    ("GET", "/v1/units/{serial}/compensation", "unit+viewer"),
    ("GET", "/v1/units/{serial}/compensation/history", "viewer"),
    ("GET", "/v1/units/{serial}/compensation/{version}", "viewer"),
    ("POST", "/v1/units/{serial}/compensation", "maintenance"),
    (
        "POST",
        "/v1/units/{serial}/compensation/{version}/publish",
        "maintenance",
    ),
    (
        "POST",
        "/v1/units/{serial}/compensation/{version}/approve",
        "maintenance",
    ),
    (
        "POST",
        "/v1/units/{serial}/compensation/{version}/revoke",
        "maintenance",
    ),
    ("GET", "/v1/units/{serial}/trend", "viewer"),
    ("GET", "/v1/units/{serial}/audit", "viewer"),
    ("GET", "/v1/fleet/trends", "viewer"),
    ("GET", "/v1/fleet/alerts", "viewer"),
    ("GET", "/v1/audit", "admin"),
    ("POST", "/v1/keys", "admin"),
    ("GET", "/v1/keys", "admin"),
    ("GET", "/v1/keys/{id}", "admin"),
    ("DELETE", "/v1/keys/{id}", "admin"),
    ("GET", "/openapi.json", "public"),
    ("GET", "/healthz", "public"),
    ("GET", "/readyz", "public"),
    ("GET", "/metrics", "public"),
];

const ROLES: [&str; 3] = ["viewer", "maintenance", "admin"];

fn rank(role: &str) -> usize {
    ROLES.iter().position(|r| *r == role).unwrap()
}

/// What a caller must get: `Ok(())` when allowed (any status but 401/403), else the status.
fn expected(who: &str, caller: &str, own_unit: bool) -> Result<(), u16> {
    if who == "public" {
        return Ok(());
    }
    let (unit_ok, role) = match who.strip_prefix("unit+") {
        Some(r) => (true, r),
        None => (false, who),
    };
    match caller {
        "none" => Err(401),
        "unit" if unit_ok && own_unit => Ok(()),
        "unit" if unit_ok => Err(404),
        "unit" => Err(403),
        c if rank(c) >= rank(role) => Ok(()),
        _ => Err(403),
    }
}

async fn send(client: &reqwest::Client, base: &str, method: &str, path: &str) -> reqwest::Response {
    let url = format!("{base}{path}");
    let req = match method {
        "GET" => client.get(url),
        "POST" if path.ends_with("/flights") => client
            .post(url)
            .header("content-type", "text/csv")
            .body("# recal-log: 1\n"),
        "POST" => client.post(url).json(&json!({})),
        "PUT" => client.put(url).json(&json!({})),
        "DELETE" => client.delete(url),
        m => panic!("{m}"),
    };
    req.send().await.unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_route_answers_each_role_as_the_route_table_says() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-A", "UR-A").await;
    app.unit_on_aircraft("SN-B", "UR-B").await;
    // Every documented operation is in the table above (and so is tested here).
    let doc: Value = app.get("/openapi.json").await.json().await.unwrap();
    let mut documented = Vec::new();
    for (path, item) in doc["paths"].as_object().unwrap() {
        for m in item.as_object().unwrap().keys() {
            documented.push((m.to_uppercase(), path.clone()));
        }
    }
    for (m, p) in &documented {
        if p == "/v1/signing-key" {
            continue;
        }
        assert!(
            TABLE.iter().any(|(tm, tp, _)| tm == m && tp == p),
            "{m} {p} is documented but not in the test's route table"
        );
    }
    let mut clients = vec![("none", reqwest::Client::new())];
    for r in ROLES {
        clients.push((r, app.key(r, None, &format!("{r}-person")).await));
    }
    clients.push(("unit", app.key("unit", Some("SN-A"), "SN-A").await));
    let mut cells = 0;
    for (method, route, who) in TABLE {
        for own in [true, false] {
            if !route.contains("{serial}") && !own {
                continue;
            }
            let serial = if own { "SN-A" } else { "SN-B" };
            let path = route
                .replace("{serial}", serial)
                .replace("{registration}", "UR-A")
                .replace("{version}", "99")
                .replace("{id}", "nope");
            for (caller, client) in &clients {
                let r = send(client, &app.base, method, &path).await;
                let status = r.status().as_u16();
                let want = expected(who, caller, own);
                match want {
                    Ok(()) => assert!(
                        status != 401 && status != 403,
                        "{caller} {method} {path}: allowed, got {status}"
                    ),
                    Err(s) => {
                        assert_eq!(status, s, "{caller} {method} {path}");
                        let ct = r.headers()["content-type"].to_str().unwrap().to_string();
                        assert_eq!(ct, "application/problem+json", "{caller} {method} {path}");
                        if s == 401 {
                            assert!(r.headers().contains_key("www-authenticate"));
                        }
                    }
                }
                cells += 1;
            }
        }
    }
    eprintln!("route table: {cells} cells checked");
    assert!(cells > 150);
    // A unit key asking for another unit's data gets the answer of a unit that does not exist.
    let unit = app.key("unit", Some("SN-A"), "SN-A again").await;
    let other: Value = unit
        .get(app.url("/v1/units/SN-B/compensation"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let missing: Value = unit
        .get(app.url("/v1/units/SN-Z/compensation"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(
        other.to_string().replace("SN-B", "SN-?"),
        missing.to_string().replace("SN-Z", "SN-?")
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn keys_are_shown_once_listed_without_tokens_and_revoked_at_once() {
    let app = spawn_app().await;
    let r = app
        .post_json("/v1/keys", json!({"role": "viewer", "name": "carol"}))
        .await;
    assert_eq!(r.status(), 201);
    let created: Value = r.json().await.unwrap();
    let token = created["token"].as_str().unwrap().to_string();
    assert!(
        token.starts_with("recal_") && token.len() == 6 + 64,
        "{token}"
    );
    let id = created["key"]["id"].as_str().unwrap().to_string();
    assert!(token.starts_with(created["key"]["token_prefix"].as_str().unwrap()));
    let listed = app.get("/v1/keys").await.text().await.unwrap();
    assert!(listed.contains(&id) && !listed.contains(&token), "{listed}");
    assert!(!listed.contains("token_sha256"));
    let carol = client_with_key(&token);
    assert_eq!(
        carol
            .get(app.url("/v1/units"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    // Revoked: refused on the very next request.
    let r = app
        .client
        .delete(app.url(&format!("/v1/keys/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    assert!(v["revoked_at"].is_string());
    // Gone from its own address (a DELETE that left it readable would be a use after free);
    // the list keeps it, revoked.
    assert_problem(
        app.get(&format!("/v1/keys/{id}")).await,
        410,
        "key-revoked",
        "was revoked at",
    )
    .await;
    let listed = app.get("/v1/keys").await.text().await.unwrap();
    assert!(
        listed.contains(&id) && listed.contains("revoked_at"),
        "{listed}"
    );
    assert_problem(
        carol.get(app.url("/v1/units")).send().await.unwrap(),
        401,
        "unauthenticated",
        "revoked",
    )
    .await;
    // A malformed or unknown token is 401 as well; a key of a unit that does not exist is 422.
    for bad in ["nope", "recal_1234", &format!("recal_{}", "f".repeat(64))] {
        assert_problem(
            client_with_key(bad)
                .get(app.url("/v1/units"))
                .send()
                .await
                .unwrap(),
            401,
            "unauthenticated",
            "",
        )
        .await;
    }
    assert_problem(
        app.post_json(
            "/v1/keys",
            json!({"role": "unit", "unit_serial": "SN-NONE", "name": "x"}),
        )
        .await,
        422,
        "unknown-unit",
        "SN-NONE",
    )
    .await;
    assert_problem(
        app.post_json("/v1/keys", json!({"role": "root", "name": "x"}))
            .await,
        422,
        "invalid-field",
        "role",
    )
    .await;
    // A key cannot revoke itself (here the last active admin key, which the store would refuse
    // too; two admins revoking each other at once is the test below).
    let admin = app.key_id(|k| k["role"] == "admin").await;
    let r = app.revoke_key(&admin).await;
    assert_problem(r, 409, "conflict", "cannot revoke itself").await;
    // Key changes are audited.
    let audit = app.all_items("/v1/audit", 2).await;
    let actions: Vec<&str> = audit
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e["action"].as_str().unwrap())
        .collect();
    assert!(
        actions.starts_with(&["key-revoke", "key-create", "key-create"]),
        "{actions:?}"
    );
    app.stop().await;
}

/// Sends a form with an optional session cookie.
async fn form(
    app: &TestApp,
    path: &str,
    cookie: Option<&str>,
    fields: &[(&str, &str)],
) -> reqwest::Response {
    let c = reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap();
    let mut r = c.post(app.url(path)).form(fields);
    if let Some(k) = cookie {
        r = r.header("cookie", k);
    }
    r.send().await.unwrap()
}

async fn page(app: &TestApp, path: &str, cookie: &str) -> reqwest::Response {
    reqwest::Client::builder()
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap()
        .get(app.url(path))
        .header("cookie", cookie)
        .send()
        .await
        .unwrap()
}

/// Signs in with `token`; returns the `name=value` of the session cookie.
async fn sign_in(app: &TestApp, token: &str) -> String {
    let r = form(app, "/ui/sign-in", None, &[("api_key", token)]).await;
    assert_eq!(r.status(), 303);
    assert_eq!(r.headers()["location"], "../");
    let set = r.headers()["set-cookie"].to_str().unwrap().to_string();
    for attr in ["HttpOnly", "SameSite=Strict", "Path=/"] {
        assert!(set.contains(attr), "{attr} missing from {set}");
    }
    set.split(';').next().unwrap().to_string()
}

fn csrf_of(html: &str) -> String {
    let at = html.find("name=\"csrf\" value=\"").expect("a CSRF field") + 19;
    html[at..at + 64].to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_dashboard_signs_in_with_a_key_and_its_forms_need_the_csrf_token() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-UI", "UR-UI").await;
    let r = app.post_json("/v1/units/SN-UI/compensation", json!({"values": {"gyro_drift_deg_h": {"x": 0.001, "y": 0.0, "z": 0.0}, "accel_bias_ug": {"x": 1.0, "y": 0.0, "z": 0.0}}})).await;
    assert_eq!(r.status(), 201);
    // Not signed in: the pages lead to the sign-in form, which is public.
    let r = page(&app, "/", "").await;
    assert_eq!(r.status(), 303);
    assert_eq!(r.headers()["location"], "/ui/sign-in");
    let r = page(&app, "/ui/sign-in", "").await;
    assert_eq!(r.status(), 200);
    assert!(r.text().await.unwrap().contains("name=\"api_key\""));
    // A wrong key, or a unit key, does not sign in (the form again, 401, no cookie).
    let unit = app.key_token("unit", Some("SN-UI"), "SN-UI").await;
    for bad in ["recal_nope", unit.as_str()] {
        let r = form(&app, "/ui/sign-in", None, &[("api_key", bad)]).await;
        assert_eq!(r.status(), 401);
        assert!(!r.headers().contains_key("set-cookie"));
    }
    // A viewer signs in and sees the fleet page itself, with its inline SVG; no publish form.
    let viewer = sign_in(&app, &app.key_token("viewer", None, "vera").await).await;
    let r = page(&app, "/", &viewer).await;
    assert_eq!(r.status(), 200);
    let html = r.text().await.unwrap();
    assert!(
        html.contains("<svg") && html.contains("Signed in as vera"),
        "{html}"
    );
    let unit_page = page(&app, "/ui/units/SN-UI", &viewer)
        .await
        .text()
        .await
        .unwrap();
    assert!(
        !unit_page.contains("/publish\""),
        "a viewer gets no publish form"
    );
    let csrf = csrf_of(&unit_page);
    let r = form(
        &app,
        "/ui/units/SN-UI/compensation/1/publish",
        Some(&viewer),
        &[("work_order", "WO-V"), ("csrf", &csrf)],
    )
    .await;
    assert_problem(r, 403, "forbidden", "maintenance").await;
    // The session cookie is for the dashboard only: the API wants a key.
    let r = page(&app, "/v1/units", &viewer).await;
    assert_eq!(r.status(), 401);
    // A maintenance person publishes from the unit page: without the session's CSRF token the
    // form is refused; with it the set is published.
    let maint = sign_in(&app, &app.key_token("maintenance", None, "max").await).await;
    let html = page(&app, "/ui/units/SN-UI", &maint)
        .await
        .text()
        .await
        .unwrap();
    assert!(html.contains("SN-UI/compensation/1/publish"), "{html}");
    let csrf = csrf_of(&html);
    for bad in ["", "0000", csrf_of(&unit_page).as_str()] {
        let r = form(
            &app,
            "/ui/units/SN-UI/compensation/1/publish",
            Some(&maint),
            &[("work_order", "WO-M"), ("csrf", bad)],
        )
        .await;
        assert_problem(r, 403, "csrf-failed", "CSRF").await;
    }
    assert_problem(
        app.get("/v1/units/SN-UI/compensation").await,
        404,
        "no-compensation",
        "",
    )
    .await;
    let r = form(
        &app,
        "/ui/units/SN-UI/compensation/1/publish",
        Some(&maint),
        &[("work_order", "WO-M"), ("csrf", &csrf)],
    )
    .await;
    assert_eq!(r.status(), 303);
    assert_eq!(r.headers()["location"], "../../../SN-UI");
    let set: Value = app.served("SN-UI").await;
    assert_eq!(set["published_by"], "max");
    assert_eq!(set["work_order"], "WO-M");
    // Signing out needs the token too, and ends the session.
    let r = form(&app, "/ui/sign-out", Some(&maint), &[("csrf", "wrong")]).await;
    assert_eq!(r.status(), 403);
    let r = form(&app, "/ui/sign-out", Some(&maint), &[("csrf", &csrf)]).await;
    assert_eq!(r.status(), 303);
    assert!(
        r.headers()["set-cookie"]
            .to_str()
            .unwrap()
            .contains("Max-Age=0")
    );
    assert_eq!(page(&app, "/", &maint).await.status(), 303);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_person_approves_from_the_dashboard() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-UJ", "UR-UJ").await;
    // 80 µg from nothing published: above half the 100 µg limit.
    app.post_json("/v1/units/SN-UJ/compensation", json!({"values": {"gyro_drift_deg_h": {"x": 0.0, "y": 0.0, "z": 0.0}, "accel_bias_ug": {"x": 80.0, "y": 0.0, "z": 0.0}}})).await;
    let ann = sign_in(&app, &app.key_token("maintenance", None, "ann").await).await;
    let html = page(&app, "/ui/units/SN-UJ", &ann)
        .await
        .text()
        .await
        .unwrap();
    let r = form(
        &app,
        "/ui/units/SN-UJ/compensation/1/publish",
        Some(&ann),
        &[("work_order", "WO-A"), ("csrf", &csrf_of(&html))],
    )
    .await;
    assert_eq!(r.status(), 303);
    let html = page(&app, "/ui/units/SN-UJ", &ann)
        .await
        .text()
        .await
        .unwrap();
    assert!(
        html.contains("Requested by ann") && html.contains("/approve\""),
        "{html}"
    );
    let r = form(
        &app,
        "/ui/units/SN-UJ/compensation/1/approve",
        Some(&ann),
        &[("csrf", &csrf_of(&html))],
    )
    .await;
    assert_problem(r, 403, "second-person-required", "another person").await;
    let ben = sign_in(&app, &app.key_token("maintenance", None, "ben").await).await;
    let html = page(&app, "/ui/units/SN-UJ", &ben)
        .await
        .text()
        .await
        .unwrap();
    let r = form(
        &app,
        "/ui/units/SN-UJ/compensation/1/approve",
        Some(&ben),
        &[("csrf", &csrf_of(&html))],
    )
    .await;
    assert_eq!(r.status(), 303);
    let set: Value = app.served("SN-UJ").await;
    assert_eq!(
        (set["published_by"].as_str(), set["approved_by"].as_str()),
        (Some("ann"), Some("ben"))
    );
    let html = page(&app, "/ui/units/SN-UJ", &ben)
        .await
        .text()
        .await
        .unwrap();
    // The approval is on the timeline, and the publish links its certificate.
    assert!(
        html.contains("approved by ben")
            && html.contains("<td>approve</td><td>ben</td>")
            && html.contains("href=\"SN-UJ/compensation/1/certificate\""),
        "{html}"
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_auth_off_everyone_is_an_admin_and_the_dashboard_needs_no_sign_in() {
    let app = spawn_app_with(|c| c.auth = recal::service::config::AuthMode::Off).await;
    let anon = reqwest::Client::new();
    let r = anon
        .post(app.url("/v1/aircraft"))
        .json(&json!({"registration": "UR-OFF", "aircraft_type": "A320"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let r = anon.get(app.url("/")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_binary_prints_a_first_admin_token_once_says_when_auth_is_off_and_finds_cli_keys() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let (mut child, base, lines) = start_binary_with(&data, None, &[], false);
    let token = lines
        .iter()
        .find_map(|l| l.split("shown once, store it now): ").nth(1))
        .unwrap_or_else(|| panic!("no admin token printed: {lines:?}"))
        .trim()
        .to_string();
    let admin = client_with_key(&token);
    assert_eq!(
        admin
            .get(format!("{base}/v1/keys"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    // A key made with `recal keys create` while the service runs works on first use.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_recal"))
        .args([
            "keys", "create", "--role", "viewer", "--name", "dora", "--data",
        ])
        .arg(&data)
        .args(crate::support::logs_args(&data))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cli_token = String::from_utf8(out.stdout).unwrap().trim().to_string();
    let dora = client_with_key(&cli_token);
    assert_eq!(
        dora.get(format!("{base}/v1/units"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    child.kill().unwrap();
    child.wait().unwrap();
    // Restarted: no new token; keys persist. Listed by the CLI without tokens.
    let (mut child, base, lines) = start_binary_with(&data, None, &[], false);
    assert!(lines.iter().all(|l| !l.contains(&token)), "{lines:?}");
    assert!(
        lines.iter().any(|l| l.contains("access control is on")),
        "{lines:?}"
    );
    assert_eq!(
        dora.get(format!("{base}/v1/units"))
            .send()
            .await
            .unwrap()
            .status(),
        200
    );
    child.kill().unwrap();
    child.wait().unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["keys", "list", "--data"])
        .arg(&data)
        .args(crate::support::logs_args(&data))
        .output()
        .unwrap();
    let listed = String::from_utf8(out.stdout).unwrap();
    assert!(
        listed.contains("dora") && !listed.contains(&cli_token),
        "{listed}"
    );
    // `--auth off` says so on every start, and what four-eyes then rests on.
    let (mut child, _, lines) = start_binary_with(&data, None, &["--auth", "off"], false);
    assert!(
        lines.iter().any(|l| l.contains("access control is OFF")),
        "{lines:?}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.contains("four-eyes approval then rests on the X-Recal-Operator header")),
        "{lines:?}"
    );
    child.kill().unwrap();
    child.wait().unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_admins_revoking_each_other_at_once_leave_one_admin() {
    for round in 0..10 {
        let app = spawn_app().await;
        // Two more admins; the first (the test client's) is revoked first, so that the two
        // left revoke each other.
        let created = |name: &'static str| {
            let app = &app;
            async move {
                let r = app
                    .post_json("/v1/keys", json!({"role": "admin", "name": name}))
                    .await;
                assert_eq!(r.status(), 201);
                let v: Value = r.json().await.unwrap();
                (
                    v["key"]["id"].as_str().unwrap().to_string(),
                    client_with_key(v["token"].as_str().unwrap()),
                )
            }
        };
        let (a_id, a) = created("alice").await;
        let (b_id, b) = created("bob").await;
        let keys = app.all_items("/v1/keys", 10).await;
        let first = keys
            .as_array()
            .unwrap()
            .iter()
            .find(|k| k["role"] == "admin" && k["name"] != "alice" && k["name"] != "bob")
            .unwrap()["id"]
            .as_str()
            .unwrap()
            .to_string();
        let r = a
            .delete(app.url(&format!("/v1/keys/{first}")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let barrier = std::sync::Arc::new(tokio::sync::Barrier::new(2));
        let revoke = |who: reqwest::Client, other: String| {
            let (url, barrier) = (app.url(&format!("/v1/keys/{other}")), barrier.clone());
            tokio::spawn(async move {
                barrier.wait().await;
                who.delete(url).send().await.unwrap().status().as_u16()
            })
        };
        let (ra, rb) = (
            revoke(a.clone(), b_id.clone()),
            revoke(b.clone(), a_id.clone()),
        );
        let mut statuses = [ra.await.unwrap(), rb.await.unwrap()];
        statuses.sort();
        // One revoke wins; the other is refused as the last admin's (409) or, when the
        // winner revoked its key first, as an unknown key (401).
        assert!(
            statuses == [200, 409] || statuses == [200, 401],
            "round {round}: {statuses:?}"
        );
        let mut listed = None;
        for who in [&a, &b] {
            let r = who.get(app.url("/v1/keys?limit=100")).send().await.unwrap();
            if r.status() == 200 {
                listed = Some(r.json::<Value>().await.unwrap());
            }
        }
        let listed = listed.expect("one of the two keys still works");
        let admins = listed["items"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|k| k["role"] == "admin" && k["revoked_at"].is_null())
            .count();
        assert_eq!(admins, 1, "round {round}: exactly one admin left");
        app.stop().await;
    }
}

/// The reason of the unit SN-4EYE's latest audit event.
async fn last_reason(app: &TestApp) -> String {
    let v: Value = app
        .get("/v1/units/SN-4EYE/audit?limit=1")
        .await
        .json()
        .await
        .unwrap();
    v["items"][0]["reason"]
        .as_str()
        .unwrap_or_default()
        .to_string()
}

/// Proposes explicit values (accel X in µg) and asks to publish them: the status and set.
async fn publish_accel_x(app: &TestApp, serial: &str, ug: f64, wo: &str) -> (u16, Value) {
    let v = app.propose(serial, [0.0; 3], [ug, 0.0, 0.0]).await;
    let r = app.publish(serial, v, wo).await;
    (r.status().as_u16(), r.json().await.unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_path_to_the_power_up_set_measures_its_change_from_the_last_approved_set() {
    // Navigation class: accel limit 100 µg, approval bound 0.5 × → 50 µg.
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-4EYE", "UR-4EY").await;
    let bob = app.key("maintenance", None, "bob").await;
    let approve = |v: &Value| {
        let url = app.url(&format!(
            "/v1/units/SN-4EYE/compensation/{}/approve",
            v["version"]
        ));
        bob.post(url).json(&json!({})).send()
    };
    // Nothing approved yet: changes are measured from zero, not from the published set.
    let (s, _) = publish_accel_x(&app, "SN-4EYE", 30.0, "WO-1").await;
    assert_eq!(s, 200, "30 µg from zero is within the bound");
    let (s, waiting) = publish_accel_x(&app, "SN-4EYE", 60.0, "WO-2").await;
    assert_eq!(
        s, 202,
        "60 µg from zero needs a second person, though 30 from the published"
    );
    assert_eq!(waiting["status"], "proposed");
    assert!(last_reason(&app).await.contains("from zero"));
    assert_eq!(approve(&waiting).await.unwrap().status(), 200);
    // Steps each under the bound from the published set cannot walk past it.
    let (s, _) = publish_accel_x(&app, "SN-4EYE", 100.0, "WO-3").await;
    assert_eq!(s, 200, "40 µg from the approved 60");
    let (s, _) = publish_accel_x(&app, "SN-4EYE", 130.0, "WO-4").await;
    assert_eq!(
        s, 202,
        "30 µg from the published 100, but 70 from the approved 60"
    );
    assert!(
        last_reason(&app)
            .await
            .contains("the last a second person approved")
    );
    let served = app.served("SN-4EYE").await;
    assert_eq!(
        served["accel_bias_ug"]["x"], 100.0,
        "the held set is not served"
    );
    // A reset with values is held the same way (maintenance key alone).
    let r = app
        .post_json(
            "/v1/units/SN-4EYE/events",
            json!({"kind": "bench_calibration", "work_order": "WO-5",
                   "values": {"gyro_drift_deg_h": {"x": 0.0, "y": 0.0, "z": 0.0},
                              "accel_bias_ug": {"x": 150.0, "y": 0.0, "z": 0.0}}}),
        )
        .await;
    assert_eq!(r.status(), 202, "90 µg from the approved 60");
    let reset: Value = r.json().await.unwrap();
    assert_eq!(reset["published"]["status"], "proposed", "{reset}");
    let served: Value = app.served("SN-4EYE").await;
    assert_eq!(served["accel_bias_ug"]["x"], 100.0);
    // A revoke goes back to an earlier set and is never held.
    let r = app
        .post_json(
            &format!(
                "/v1/units/SN-4EYE/compensation/{}/revoke",
                served["version"]
            ),
            json!({"work_order": "WO-6", "reason": "step not wanted"}),
        )
        .await;
    assert_eq!(r.status(), 200);
    let served: Value = app.served("SN-4EYE").await;
    assert_eq!(
        served["accel_bias_ug"]["x"], 60.0,
        "back to the approved set, at once"
    );
    app.stop().await;
}

/// `who` proposes accel X = `ug` for SN-4EYE and asks to publish it (above the bound, so it
/// waits): the approve URL.
async fn ask_to_publish(who: &reqwest::Client, app: &TestApp, ug: f64) -> String {
    let url = app.url("/v1/units/SN-4EYE/compensation");
    let r = who
        .post(&url)
        .json(
            &json!({"values": {"gyro_drift_deg_h": {"x": 0.0, "y": 0.0, "z": 0.0},
                                 "accel_bias_ug": {"x": ug, "y": 0.0, "z": 0.0}}}),
        )
        .send()
        .await
        .unwrap();
    let v = r.json::<Value>().await.unwrap()["version"]
        .as_i64()
        .unwrap();
    let r = who
        .post(format!("{url}/{v}/publish"))
        .json(&json!({"work_order": "WO-ANN"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 202, "{ug} µg from zero waits");
    format!("{url}/{v}/approve")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_second_person_is_another_key_not_another_name() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-4EYE", "UR-4EY").await;
    // Two keys under one name are two people to the rule; one key under any name is one.
    let ann = app.key("maintenance", None, "ann").await;
    let ann_too = app.key("maintenance", None, "ann").await;
    let approve = |who: &reqwest::Client, url: &str| who.post(url).json(&json!({})).send();
    let url = ask_to_publish(&ann, &app, 80.0).await;
    let r = approve(&ann, &url).await.unwrap();
    assert_problem(r, 403, "second-person-required", "another key").await;
    assert_eq!(
        app.get("/v1/units/SN-4EYE/compensation").await.status(),
        404
    );
    let r = approve(&ann_too, &url).await.unwrap();
    assert_eq!(
        r.status(),
        200,
        "another key id approves, whatever its name"
    );
    let served = app.served("SN-4EYE").await;
    assert_eq!(
        (
            served["accel_bias_ug"]["x"].as_f64(),
            served["approved_by"].as_str()
        ),
        (Some(80.0), Some("ann"))
    );
    app.stop().await;

    // With access control off, the operators named by X-Recal-Operator are the people.
    let app = spawn_app_with(|c| c.auth = recal::service::config::AuthMode::Off).await;
    app.unit_on_aircraft("SN-4EYE", "UR-4EY").await;
    let operator = |name: &str| {
        let mut h = reqwest::header::HeaderMap::new();
        h.insert("x-recal-operator", name.parse().unwrap());
        reqwest::Client::builder()
            .default_headers(h)
            .build()
            .unwrap()
    };
    let (olga, oleg) = (operator("olga"), operator("oleg"));
    let url = ask_to_publish(&olga, &app, 90.0).await;
    let r = approve(&olga, &url).await.unwrap();
    assert_problem(r, 403, "second-person-required", "olga requested").await;
    let r = approve(&oleg, &url).await.unwrap();
    assert_eq!(r.status(), 200);
    let served = app.served("SN-4EYE").await;
    assert_eq!(
        (
            served["published_by"].as_str(),
            served["approved_by"].as_str()
        ),
        (Some("olga"), Some("oleg"))
    );
    app.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn head_is_a_get_options_says_allow_and_a_wrong_method_is_405_never_an_auth_error() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-A", "UR-A").await;
    let anon = reqwest::Client::new();
    let viewer = app.key("viewer", None, "vera").await;
    for (method, route, _) in TABLE {
        let path = route
            .replace("{serial}", "SN-A")
            .replace("{registration}", "UR-A")
            .replace("{version}", "99")
            .replace("{id}", "nope");
        // HEAD answers as the GET does, for the same callers, without a body.
        if *method == "GET" {
            for client in [&anon, &viewer] {
                let get = client.get(app.url(&path)).send().await.unwrap();
                let head = client.head(app.url(&path)).send().await.unwrap();
                assert_eq!(head.status(), get.status(), "HEAD {path}");
                assert!(
                    head.bytes().await.unwrap().is_empty(),
                    "HEAD {path}: no body"
                );
            }
        }
        // OPTIONS: 204 with the route's methods, to anyone.
        let r = anon
            .request(reqwest::Method::OPTIONS, app.url(&path))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 204, "OPTIONS {path}");
        let allow = r.headers()["allow"].to_str().unwrap().to_string();
        assert!(
            allow.contains(method) && allow.contains("OPTIONS"),
            "{path}: {allow}"
        );
        // A method the route does not have: 405 + Allow as a problem, key or not.
        let r = anon
            .request(reqwest::Method::PATCH, app.url(&path))
            .send()
            .await
            .unwrap();
        assert_eq!(
            r.headers()["allow"].to_str().unwrap(),
            allow,
            "PATCH {path}"
        );
        assert_problem(r, 405, "method-not-allowed", "").await;
    }
    // The dashboard's pages carry their security headers; the API's JSON need not.
    for page in ["/ui/sign-in", "/"] {
        let r = anon.get(app.url(page)).send().await.unwrap();
        let h = r.headers();
        let csp = h["content-security-policy"].to_str().unwrap();
        assert!(csp.contains("default-src 'none'") && csp.contains("frame-ancestors 'none'"));
        assert_eq!(h["x-content-type-options"], "nosniff");
        assert_eq!(h["referrer-policy"], "no-referrer");
    }
    app.stop().await;
}

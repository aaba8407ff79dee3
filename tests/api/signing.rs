//! Signed compensation sets: the committed test vector (made independently in Python), and a
//! served set checked offline with `recal verify-compensation` as a unit would — valid,
//! tampered, rolled back, expired, and after a key rotation accepted by key id.

use super::support::*;
use recal::signing::{self, SignedFields};
use serde_json::{Value, json};
use std::process::Command;

fn vector() -> Value {
    serde_json::from_str(include_str!("../data/compensation_test_vector.json")).unwrap()
}

#[test]
fn the_layout_and_signature_match_the_independent_test_vector() {
    let v = vector();
    let f = &v["fields"];
    let arr = |k: &str| -> [f64; 3] {
        let a = f[k].as_array().unwrap();
        [
            a[0].as_f64().unwrap(),
            a[1].as_f64().unwrap(),
            a[2].as_f64().unwrap(),
        ]
    };
    let fields = SignedFields {
        unit_serial: f["unit_serial"].as_str().unwrap().into(),
        version: f["version"].as_u64().unwrap(),
        issued_at_unix_s: f["issued_at_unix_s"].as_i64().unwrap(),
        expires_at_unix_s: f["expires_at_unix_s"].as_i64().unwrap(),
        gyro_deg_h: arr("gyro_deg_h"),
        accel_ug: arr("accel_ug"),
        key_id: f["key_id"].as_str().unwrap().into(),
    };
    assert_eq!(hex::encode(signing::layout(&fields)), v["layout_hex"]);
    let mut seed = [0u8; 32];
    hex::decode_to_slice(v["seed_hex"].as_str().unwrap(), &mut seed).unwrap();
    let key = signing::signing_key(&seed);
    assert_eq!(
        hex::encode(key.verifying_key().as_bytes()),
        v["public_key_hex"]
    );
    assert_eq!(signing::key_id_of(&key.verifying_key()), fields.key_id);
    assert_eq!(
        hex::encode(signing::sign(&key, &fields)),
        v["signature_hex"]
    );
}

fn verify(set: &std::path::Path, keys: &std::path::Path, extra: &[&str]) -> (i32, String) {
    verify_as("SN-SIG", set, keys, extra)
}

/// `recal verify-compensation` as unit `serial` would run it.
fn verify_as(
    serial: &str,
    set: &std::path::Path,
    keys: &std::path::Path,
    extra: &[&str],
) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_recal"))
        .arg("verify-compensation")
        .arg(set)
        .args(["--unit-serial", serial])
        .arg("--public-key")
        .arg(keys)
        .args(extra)
        .output()
        .unwrap();
    (
        out.status.code().unwrap(),
        String::from_utf8_lossy(&out.stdout).to_string(),
    )
}

async fn publish(app: &TestApp, serial: &str, g: f64) -> i64 {
    let v = app.propose(serial, [g, 0.0, 0.0], [1.0, 0.0, 2.0]).await;
    assert_eq!(app.publish(serial, v, "WO-SIG").await.status(), 200);
    v
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_served_set_verifies_offline_and_tampering_rollback_expiry_and_rotation_are_caught() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-SIG", "UR-SIG").await;
    let v1 = publish(&app, "SN-SIG", 0.002).await;
    let work = app.dir.path().to_path_buf();
    // The signing key: created at first start, private (0600), public at /v1/signing-key —
    // in the database on PostgreSQL (every replica signs with it), nothing of it on disk.
    let signing_dir = work.join("data/signing");
    if on_postgres() {
        assert!(!signing_dir.exists());
        let db = TestDb::of(&work.join("data")).await;
        assert_eq!(db.count("SELECT COUNT(*) FROM signing_keys").await, 1);
        db.close().await;
    } else {
        for e in std::fs::read_dir(&signing_dir).unwrap() {
            let p = e.unwrap().path();
            #[cfg(unix)]
            {
                use std::os::unix::fs::PermissionsExt;
                let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
                assert_eq!(mode, 0o600, "{}", p.display());
            }
        }
    }
    let keys_doc = reqwest::get(app.url("/v1/signing-key"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let keys_path = work.join("signing-keys.json");
    std::fs::write(&keys_path, &keys_doc).unwrap();
    let keys: Value = serde_json::from_str(&keys_doc).unwrap();
    let first_key = keys["current_key_id"].as_str().unwrap().to_string();
    // What the unit reads at power-up verifies.
    let set_text = app
        .get("/v1/units/SN-SIG/compensation")
        .await
        .text()
        .await
        .unwrap();
    let set: Value = serde_json::from_str(&set_text).unwrap();
    assert_eq!(set["signature"]["key_id"], first_key.as_str());
    assert_eq!(
        set["signature"]["expires_at_unix_s"].as_i64().unwrap()
            - set["signature"]["issued_at_unix_s"].as_i64().unwrap(),
        30 * 86_400
    );
    let set_path = work.join("set-v1.json");
    std::fs::write(&set_path, &set_text).unwrap();
    let (code, out) = verify(&set_path, &keys_path, &[]);
    assert_eq!(code, 0, "{out}");
    // Another unit's set, signature good: refused with its own exit code.
    let (code, out) = verify_as("SN-NEIGHBOUR", &set_path, &keys_path, &[]);
    assert_eq!(code, 5, "{out}");
    assert!(out.contains("signed for unit SN-SIG"), "{out}");
    // What is printed is what is signed: an edited display time neither fails (it is not
    // signed) nor shows — the signed instant does.
    let signed_expiry = time::OffsetDateTime::from_unix_timestamp(
        set["signature"]["expires_at_unix_s"].as_i64().unwrap(),
    )
    .unwrap()
    .format(&time::format_description::well_known::Rfc3339)
    .unwrap();
    let mut edited = set.clone();
    edited["signature"]["expires_at"] = json!("2099-01-01T00:00:00Z");
    let edited_path = work.join("edited-display.json");
    std::fs::write(&edited_path, edited.to_string()).unwrap();
    let (code, out) = verify(&edited_path, &keys_path, &[]);
    assert_eq!(code, 0, "{out}");
    assert!(!out.contains("2099-01-01"), "{out}");
    assert!(out.contains(&format!("expires {signed_expiry}")), "{out}");
    // Tampered: one value changed.
    let mut t = set.clone();
    t["accel_bias_ug"]["x"] = json!(1.5);
    let tampered = work.join("tampered.json");
    std::fs::write(&tampered, t.to_string()).unwrap();
    let (code, out) = verify(&tampered, &keys_path, &[]);
    assert_eq!(code, 4, "{out}");
    assert!(out.contains("tampered"), "{out}");
    // Rolled back: older than the version the unit holds.
    let (code, out) = verify(
        &set_path,
        &keys_path,
        &["--held-version", &(v1 + 1).to_string()],
    );
    assert_eq!(code, 4, "{out}");
    assert!(out.contains("rollback"), "{out}");
    // Expired: usable, flagged.
    let after = time::OffsetDateTime::now_utc() + time::Duration::days(31);
    let after = after
        .format(&time::format_description::well_known::Rfc3339)
        .unwrap();
    let (code, out) = verify(&set_path, &keys_path, &["--now", &after]);
    assert_eq!(code, 3, "{out}");
    assert!(out.contains("expired"), "{out}");
    // Rotation: a new key signs from the next start; the old one stays listed, so the unit
    // accepts both sets by key id.
    let dir = app.stop_keeping_data().await;
    let out = Command::new(env!("CARGO_BIN_EXE_recal"))
        .args(["keys", "rotate-signing-key", "--data"])
        .arg(dir.path().join("data"))
        .args(database_args(&dir.path().join("data")))
        .output()
        .unwrap();
    assert!(out.status.success());
    let app = spawn_app_in(dir, |_| {}).await;
    let keys_doc = reqwest::get(app.url("/v1/signing-key"))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let keys: Value = serde_json::from_str(&keys_doc).unwrap();
    assert_eq!(keys["keys"].as_array().unwrap().len(), 2);
    assert_ne!(keys["current_key_id"], first_key.as_str());
    assert_eq!(keys["keys"][0]["key_id"], keys["current_key_id"]);
    std::fs::write(&keys_path, &keys_doc).unwrap();
    publish(&app, "SN-SIG", 0.003).await;
    let set2 = app
        .get("/v1/units/SN-SIG/compensation")
        .await
        .text()
        .await
        .unwrap();
    let set2_path = work.join("set-v2.json");
    std::fs::write(&set2_path, &set2).unwrap();
    let (code, out) = verify(&set2_path, &keys_path, &["--held-version", &v1.to_string()]);
    assert_eq!(code, 0, "{out}");
    assert!(
        out.contains(keys["current_key_id"].as_str().unwrap()),
        "{out}"
    );
    let (code, out) = verify(&set_path, &keys_path, &[]);
    assert_eq!(code, 0, "the old set, by the old key's id: {out}");
    app.stop().await;
}

/// The expiry is the feed's freshness, not a due date: a set published 40 days ago (validity
/// 30 days) is served with a signature renewed at the start of its current half-validity
/// period — valid offline, with more than half its validity left — and a new ETag, so that
/// a unit holding the old signature fetches the new one instead of hearing 304.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_set_published_long_ago_is_served_with_a_renewed_signature() {
    let app = spawn_app().await;
    app.unit_on_aircraft("SN-SIG", "UR-SIG").await;
    let v = publish(&app, "SN-SIG", 0.002).await;
    let old = app.get("/v1/units/SN-SIG/compensation").await;
    let old_etag = old.headers()["etag"].to_str().unwrap().to_string();
    let dir = app.stop_keeping_data().await;
    // Forty days back, as if published then.
    let db = crate::support::TestDb::of(&dir.path().join("data")).await;
    let back = recal::store::Timestamp::from_unix_ms(
        recal::store::Timestamp::now().unix_ms() - 40 * 86_400_000,
    );
    sqlx::query(db.sql("UPDATE compensation_sets SET published_at = ? WHERE version = ?"))
        .bind(back.stored())
        .bind(v)
        .execute(&db.pool)
        .await
        .unwrap();
    db.close().await;

    let app = spawn_app_in(dir, |_| {}).await;
    let r = app
        .client
        .get(app.url("/v1/units/SN-SIG/compensation"))
        .header("if-none-match", &old_etag)
        .send()
        .await
        .unwrap();
    assert_eq!(
        r.status(),
        200,
        "a renewed signature is a new representation"
    );
    assert_ne!(r.headers()["etag"].to_str().unwrap(), old_etag);
    let text = r.text().await.unwrap();
    let set: Value = serde_json::from_str(&text).unwrap();
    let now_s = recal::store::Timestamp::now().unix_s();
    let issued = set["signature"]["issued_at_unix_s"].as_i64().unwrap();
    let expires = set["signature"]["expires_at_unix_s"].as_i64().unwrap();
    assert_eq!(
        issued,
        back.unix_s() + 30 * 86_400,
        "renewed at the start of the third half-validity period"
    );
    assert!(expires - now_s > 15 * 86_400 - 60, "{set}");
    let keys = app.dir.path().join("keys.json");
    std::fs::write(
        &keys,
        reqwest::get(app.url("/v1/signing-key"))
            .await
            .unwrap()
            .text()
            .await
            .unwrap(),
    )
    .unwrap();
    let path = app.dir.path().join("renewed.json");
    std::fs::write(&path, &text).unwrap();
    let (code, out) = verify(&path, &keys, &[]);
    assert_eq!(code, 0, "valid, not expired: {out}");
    app.stop().await;
}

//! Test support: a real server on a loopback port with a fresh data dir and a real SQLite
//! file, and simulated logs.

use recal::log::{LogFormat, LogHeader, LogWriter};
use recal::service::config::ServeConfig;
use recal::service::{Running, start};
use recal::sim::profile::ProfileParams;
use recal::sim::sensors::{BiasSet, SensorErrors};
use recal::sim::{SimConfig, simulate};
use recal::store::logs::LogsLocation;
use serde_json::{Value, json};
use std::io::Write;

/// The first admin token every test server starts with (`RECAL_ADMIN_TOKEN`'s role).
pub const ADMIN_TOKEN: &str =
    "recal_00000000000000000000000000000000000000000000000000000000000000ad";

pub struct TestApp {
    pub base: String,
    /// Sends the admin key with every request (a client without it: `reqwest::Client::new()`).
    pub client: reqwest::Client,
    pub running: Option<Running>,
    pub dir: tempfile::TempDir,
}

impl TestApp {
    pub fn url(&self, path: &str) -> String {
        format!("{}{}", self.base, path)
    }

    pub async fn post_json(&self, path: &str, body: Value) -> reqwest::Response {
        self.client
            .post(self.url(path))
            .json(&body)
            .send()
            .await
            .unwrap()
    }

    pub async fn get(&self, path: &str) -> reqwest::Response {
        self.client.get(self.url(path)).send().await.unwrap()
    }

    /// Proposes explicit values (gyro drifts °/h, accel biases µg) for `serial`, as the admin:
    /// the new version.
    pub async fn propose(&self, serial: &str, gyro: [f64; 3], accel: [f64; 3]) -> i64 {
        let r = self
            .post_json(
                &format!("/v1/units/{serial}/compensation"),
                json!({"values": {
                    "gyro_drift_deg_h": {"x": gyro[0], "y": gyro[1], "z": gyro[2]},
                    "accel_bias_ug": {"x": accel[0], "y": accel[1], "z": accel[2]}}}),
            )
            .await;
        assert_eq!(r.status(), 201, "proposing for {serial}");
        r.json::<Value>().await.unwrap()["version"]
            .as_i64()
            .unwrap()
    }

    /// Asks to publish `version` of `serial` under `work_order`, as the admin.
    pub async fn publish(&self, serial: &str, version: i64, work_order: &str) -> reqwest::Response {
        self.post_json(
            &format!("/v1/units/{serial}/compensation/{version}/publish"),
            json!({"work_order": work_order}),
        )
        .await
    }

    /// The set the unit `serial` receives at power-up (asserting that it is served).
    pub async fn served(&self, serial: &str) -> Value {
        let r = self.get(&format!("/v1/units/{serial}/compensation")).await;
        assert_eq!(r.status(), 200, "{serial}: no set served");
        r.json().await.unwrap()
    }

    /// Every item of a paginated list, following `next_cursor` page by page (pages of
    /// `limit`, so that small lists still cross a page boundary when asked to).
    pub async fn all_items(&self, path: &str, limit: usize) -> Value {
        let sep = if path.contains('?') { '&' } else { '?' };
        let mut items = Vec::new();
        let mut cursor: Option<String> = None;
        for _ in 0..10_000 {
            let url = match &cursor {
                None => format!("{path}{sep}limit={limit}"),
                Some(c) => format!("{path}{sep}limit={limit}&cursor={c}"),
            };
            let r = self.get(&url).await;
            assert_eq!(r.status(), 200, "{url}");
            let page: Value = r.json().await.unwrap();
            let got = page["items"].as_array().unwrap();
            assert!(got.len() <= limit, "{url}: {} items > limit", got.len());
            items.extend(got.iter().cloned());
            match page["next_cursor"].as_str() {
                Some(c) => cursor = Some(c.to_string()),
                None => return Value::Array(items),
            }
        }
        panic!("{path}: no last page");
    }

    /// Creates an API key (as admin) and returns a client that sends it.
    pub async fn key(&self, role: &str, unit: Option<&str>, name: &str) -> reqwest::Client {
        client_with_key(&self.key_token(role, unit, name).await)
    }

    /// Creates an API key (as admin) and returns its token.
    pub async fn key_token(&self, role: &str, unit: Option<&str>, name: &str) -> String {
        let r = self
            .post_json(
                "/v1/keys",
                json!({"role": role, "unit_serial": unit, "name": name}),
            )
            .await;
        assert_eq!(r.status(), 201);
        let v: Value = r.json().await.unwrap();
        v["token"].as_str().unwrap().to_string()
    }

    /// The id of the first listed key `pick` chooses.
    pub async fn key_id(&self, pick: impl Fn(&Value) -> bool) -> String {
        let keys = self.all_items("/v1/keys", 100).await;
        let key = keys.as_array().unwrap().iter().find(|k| pick(k)).unwrap();
        key["id"].as_str().unwrap().to_string()
    }

    /// Revokes key `id`, as the admin.
    pub async fn revoke_key(&self, id: &str) -> reqwest::Response {
        self.client
            .delete(self.url(&format!("/v1/keys/{id}")))
            .send()
            .await
            .unwrap()
    }

    /// Registers aircraft `reg` and navigation-class unit `serial`, installed at position 1.
    pub async fn unit_on_aircraft(&self, serial: &str, reg: &str) {
        let r = self
            .post_json(
                "/v1/aircraft",
                json!({"registration": reg, "aircraft_type": "B777-200ER"}),
            )
            .await;
        assert!(r.status() == 201 || r.status() == 409, "{}", r.status());
        let r = self
            .post_json(
                "/v1/units",
                json!({"serial": serial, "part_number": "HG-9900", "sensor_class": "navigation"}),
            )
            .await;
        assert_eq!(r.status(), 201);
        let r = self
            .client
            .put(self.url(&format!("/v1/units/{serial}/installation")))
            .json(&json!({"aircraft_registration": reg, "position": 1}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
    }

    pub async fn upload(
        &self,
        serial: &str,
        bytes: Vec<u8>,
        content_type: &str,
    ) -> reqwest::Response {
        self.client
            .post(self.url(&format!("/v1/units/{serial}/flights")))
            .header("content-type", content_type)
            .body(bytes)
            .send()
            .await
            .unwrap()
    }

    /// Polls a flight until it leaves queued/processing (30 s at most).
    pub async fn wait_done(&self, location: &str) -> Value {
        self.wait_done_within(location, std::time::Duration::from_secs(30))
            .await
    }

    /// [`TestApp::wait_done`] with another bound (a flight whose worker died waits for its
    /// lease to run out).
    pub async fn wait_done_within(&self, location: &str, bound: std::time::Duration) -> Value {
        let t0 = std::time::Instant::now();
        loop {
            let v: Value = self.get(location).await.json().await.unwrap();
            let s = v["status"].as_str().unwrap().to_string();
            if s != "queued" && s != "processing" {
                return v;
            }
            assert!(
                t0.elapsed() < bound,
                "flight {location} never finished: {v}"
            );
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
    }

    /// The stored logs (`"logs"`) or the upload leftovers (`"tmp"`: this data directory's
    /// temp files and markers, and on a bucket its temporaries too), and their total size in
    /// bytes: read off the disk or the S3 server, not through recal.
    pub async fn files_in(&self, sub: &str) -> (usize, u64) {
        let data = self.dir.path().join("data");
        let local = |dir: std::path::PathBuf| {
            std::fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().metadata().unwrap())
                .filter(|m| m.is_file())
                .fold((0, 0), |(n, b): (usize, u64), m| (n + 1, b + m.len()))
        };
        match (test_logs_location(&data), sub) {
            (None, _) => local(data.join(sub)),
            (Some(bucket), "logs") => objects_in(&bucket, "").await,
            (Some(bucket), _) => {
                let (n, b) = local(data.join("tmp"));
                let (m, c) = objects_in(&bucket, "tmp").await;
                (n + m + multipart_uploads_in(&bucket).await, b + c)
            }
        }
    }

    /// Deletes every stored log (the directory, or the objects under the test prefix).
    pub async fn empty_log_store(&self) {
        let data = self.dir.path().join("data");
        let Some(LogsLocation::S3 { bucket, prefix }) = test_logs_location(&data) else {
            return std::fs::remove_dir_all(data.join("logs")).unwrap();
        };
        let loc = LogsLocation::S3 { bucket, prefix };
        for (name, _) in bucket_objects(&loc).await {
            delete_object(&loc, &name).await;
        }
    }

    pub async fn stop(mut self) {
        if let Some(r) = self.running.take() {
            r.stop().await.unwrap();
        }
    }

    /// Stops the server and hands back its data dir (for a restart on the same data).
    pub async fn stop_keeping_data(mut self) -> tempfile::TempDir {
        if let Some(r) = self.running.take() {
            r.stop().await.unwrap();
        }
        self.dir
    }
}

pub async fn spawn_app_with(tweak: impl FnOnce(&mut ServeConfig)) -> TestApp {
    spawn_app_in(tempfile::tempdir().unwrap(), tweak).await
}

/// A server on the data dir `dir/data` (kept: a restart on the same data).
pub async fn spawn_app_in(dir: tempfile::TempDir, tweak: impl FnOnce(&mut ServeConfig)) -> TestApp {
    let data = dir.path().join("data");
    spawn_app_on(data, dir, tweak).await
}

/// A second server on `app`'s database and data directory, as another replica is (its own
/// `dir` is empty: `app`'s data outlives it).
pub async fn spawn_replica_of(app: &TestApp) -> TestApp {
    let data = app.dir.path().join("data");
    spawn_app_on(data, tempfile::tempdir().unwrap(), |_| {}).await
}

async fn spawn_app_on(
    data: std::path::PathBuf,
    dir: tempfile::TempDir,
    tweak: impl FnOnce(&mut ServeConfig),
) -> TestApp {
    let mut cfg = ServeConfig::with_data(data.clone());
    cfg.store.logs = test_logs_location(&data);
    cfg.store.database = test_database_url(&data);
    cfg.workers = Some(2);
    cfg.admin_token = Some(ADMIN_TOKEN.into());
    tweak(&mut cfg);
    let running = start(cfg).await.unwrap();
    let base = format!("http://{}", running.addr);
    TestApp {
        base,
        client: client_with_key(ADMIN_TOKEN),
        running: Some(running),
        dir,
    }
}

/// The log store the suite runs on: a bucket when `RECAL_TEST_LOGS=s3://BUCKET` (the test
/// command's second pass, against a local S3 server), under a prefix of the data
/// directory's own (so that replicas of one deployment share it, and tests never meet);
/// else the default directory.
pub fn test_logs_location(data: &std::path::Path) -> Option<LogsLocation> {
    let base = std::env::var("RECAL_TEST_LOGS").ok()?;
    let LogsLocation::S3 { bucket, .. } = base.parse::<LogsLocation>().unwrap() else {
        panic!("RECAL_TEST_LOGS is s3://BUCKET");
    };
    std::fs::create_dir_all(data).unwrap();
    let id_file = data.join("test-logs-prefix");
    let prefix = match std::fs::read_to_string(&id_file) {
        Ok(p) => p,
        Err(_) => {
            let p = format!("t/{}", uuid::Uuid::now_v7());
            std::fs::write(&id_file, &p).unwrap();
            p
        }
    };
    Some(LogsLocation::S3 { bucket, prefix })
}

/// The database the suite runs on: when `RECAL_TEST_DATABASE=postgres://USER@HOST:PORT`
/// (the test command's PostgreSQL pass, `scripts/with-postgres`), a fresh database on that
/// server for each data directory (named in it, so that replicas and restarts of one
/// deployment share it, and tests never meet); else the default SQLite file.
pub fn test_database_url(data: &std::path::Path) -> Option<String> {
    std::env::var("RECAL_TEST_DATABASE").ok()?;
    std::fs::create_dir_all(data).unwrap();
    let named = data.join("test-database");
    if let Ok(url) = std::fs::read_to_string(&named) {
        return Some(url);
    }
    let url = crate::common::fresh_postgres_database("t")?;
    std::fs::write(&named, &url).unwrap();
    Some(url)
}

/// A deployment's database straight (not through recal), on whichever backend the suite
/// runs: to read what the API does not show, or to damage what it must survive.
pub struct TestDb {
    pub pool: sqlx::AnyPool,
    pub pg: bool,
}

impl TestDb {
    /// The database of the deployment at `data`.
    pub async fn of(data: &std::path::Path) -> TestDb {
        sqlx::any::install_default_drivers();
        let url = test_database_url(data)
            .unwrap_or_else(|| format!("sqlite://{}", data.join("recal.db").display()));
        let pool = sqlx::any::AnyPoolOptions::new()
            .max_connections(2)
            .connect(&url)
            .await
            .unwrap();
        TestDb {
            pool,
            pg: url.starts_with("postgres"),
        }
    }

    /// `sql` with its `?` placeholders as this backend numbers them (`$1`, `$2`, … on
    /// PostgreSQL).
    pub fn sql(&self, sql: &str) -> sqlx::AssertSqlSafe<String> {
        if !self.pg {
            return sqlx::AssertSqlSafe(sql.to_string());
        }
        let mut n = 0;
        let mut out = String::with_capacity(sql.len() + 8);
        for c in sql.chars() {
            if c == '?' {
                n += 1;
                out.push_str(&format!("${n}"));
            } else {
                out.push(c);
            }
        }
        sqlx::AssertSqlSafe(out)
    }

    /// One integer the statement reads.
    pub async fn count(&self, sql: &str) -> i64 {
        sqlx::query_scalar::<_, i64>(self.sql(sql))
            .fetch_one(&self.pool)
            .await
            .unwrap()
    }

    /// The logs the flights refer to.
    pub async fn referenced_logs(&self) -> std::collections::BTreeSet<String> {
        sqlx::query_scalar::<_, String>("SELECT DISTINCT log_sha256 FROM flights")
            .fetch_all(&self.pool)
            .await
            .unwrap()
            .into_iter()
            .collect()
    }

    /// The database is sound: SQLite's `integrity_check`; on PostgreSQL, every table reads
    /// whole (the server keeps its own files consistent; a crash of recal cannot tear them).
    pub async fn assert_sound(&self) {
        if self.pg {
            for table in [
                "flights",
                "estimates",
                "flight_tracks",
                "unit_fleet",
                "fleet_ledger",
                "unit_summary",
            ] {
                self.count(&format!("SELECT COUNT(*) FROM {table}")).await;
            }
            return;
        }
        let ok: String = sqlx::query_scalar("PRAGMA integrity_check")
            .fetch_one(&self.pool)
            .await
            .unwrap();
        assert_eq!(ok, "ok");
    }

    pub async fn close(self) {
        self.pool.close().await;
    }
}

/// Whether the suite runs on PostgreSQL (the tests that read or damage the SQLite file
/// itself say so and stop there).
pub fn on_postgres() -> bool {
    std::env::var_os("RECAL_TEST_DATABASE").is_some()
}

/// The `--logs` and `--database` flags a `recal` process of the deployment at `data` is
/// given (none on the defaults).
pub fn logs_args(data: &std::path::Path) -> Vec<String> {
    let mut args: Vec<String> = test_logs_location(data)
        .map(|l| vec!["--logs".to_string(), l.describe()])
        .unwrap_or_default();
    args.extend(database_args(data));
    args
}

/// The `--database` flag of the deployment at `data` (none on the default SQLite file).
pub fn database_args(data: &std::path::Path) -> Vec<String> {
    test_database_url(data)
        .map(|url| vec!["--database".to_string(), url])
        .unwrap_or_default()
}

/// The suite's bucket, straight (not through recal).
fn test_bucket(bucket: &str) -> object_store::aws::AmazonS3 {
    object_store::aws::AmazonS3Builder::from_env()
        .with_bucket_name(bucket)
        .build()
        .unwrap()
}

/// The bucket of `loc` and the key of `name` under its prefix.
fn test_key(
    loc: &LogsLocation,
    name: &str,
) -> (object_store::aws::AmazonS3, object_store::path::Path) {
    let LogsLocation::S3 { bucket, prefix } = loc else {
        panic!("not a bucket");
    };
    let key = object_store::path::Path::from(format!("{prefix}/{name}"));
    (test_bucket(bucket), key)
}

/// Writes `bytes` at `name` under the prefix of `loc`.
pub async fn put_object(loc: &LogsLocation, name: &str, bytes: impl Into<bytes::Bytes>) {
    use object_store::ObjectStoreExt;
    let (store, key) = test_key(loc, name);
    store.put(&key, bytes.into().into()).await.unwrap();
}

/// The object `name` under the prefix of `loc`.
pub async fn get_object(loc: &LogsLocation, name: &str) -> bytes::Bytes {
    use object_store::ObjectStoreExt;
    let (store, key) = test_key(loc, name);
    store.get(&key).await.unwrap().bytes().await.unwrap()
}

pub async fn delete_object(loc: &LogsLocation, name: &str) {
    use object_store::ObjectStoreExt;
    let (store, key) = test_key(loc, name);
    store.delete(&key).await.unwrap();
}

/// Every object under the suite's test prefix: its name relative to the prefix, and its
/// size, read straight from the S3 server (not through recal).
pub async fn bucket_objects(loc: &LogsLocation) -> Vec<(String, u64)> {
    use futures_util::TryStreamExt;
    use object_store::ObjectStore;
    let LogsLocation::S3 { bucket, prefix } = loc else {
        panic!("not a bucket");
    };
    let store = test_bucket(bucket);
    let under = object_store::path::Path::from(prefix.as_str());
    let all: Vec<_> = store.list(Some(&under)).try_collect().await.unwrap();
    all.iter()
        .map(|m| (m.location.as_ref()[prefix.len() + 1..].to_string(), m.size))
        .collect()
}

/// The multipart uploads in progress (not completed, not aborted) under the test prefix, as
/// the S3 server lists them (`GET /bucket?uploads`; the local test server takes unsigned
/// requests).
async fn multipart_uploads_in(loc: &LogsLocation) -> usize {
    let LogsLocation::S3 { bucket, prefix } = loc else {
        panic!("not a bucket");
    };
    let endpoint = std::env::var("AWS_ENDPOINT_URL").unwrap();
    let xml = reqwest::Client::new()
        .get(format!("{endpoint}/{bucket}?uploads&prefix={prefix}/"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(xml.contains("ListMultipartUploadsResult"), "{xml}");
    xml.matches("<Upload>").count()
}

/// The stored logs (`sub` empty) or the temporaries (`"tmp"`) in the suite's bucket, and
/// their total size.
async fn objects_in(loc: &LogsLocation, sub: &str) -> (usize, u64) {
    bucket_objects(loc)
        .await
        .iter()
        .filter(|(name, _)| name.starts_with("tmp/") == (sub == "tmp"))
        .fold((0, 0), |(n, b), (_, size)| (n + 1, b + size))
}

/// The stdout of a `recal` command that must have succeeded (its stderr shown if not).
pub fn succeeded(out: &std::process::Output) -> String {
    let said = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    said
}

/// A client that sends `Authorization: Bearer <token>` with every request.
pub fn client_with_key(token: &str) -> reqwest::Client {
    let mut h = reqwest::header::HeaderMap::new();
    h.insert(
        reqwest::header::AUTHORIZATION,
        format!("Bearer {token}").parse().unwrap(),
    );
    reqwest::Client::builder()
        .default_headers(h)
        .redirect(reqwest::redirect::Policy::none())
        .build()
        .unwrap()
}

/// A server with access control on (the default), the test client holding the admin key.
pub async fn spawn_app() -> TestApp {
    spawn_app_with(|_| {}).await
}

/// A simulated hop-1h flight (route 4, well conditioned) as a log in `format`.
pub fn flight_log(
    serial: &str,
    started_at: &str,
    set: &str,
    park_end_s: Option<f64>,
    format: LogFormat,
) -> Vec<u8> {
    flight_log_of(&Flight {
        park_end_s,
        format,
        ..Flight::new(serial, started_at, BiasSet::named(set).unwrap())
    })
}

/// What a simulated test flight is: unit, start, sensor biases, header extras.
pub struct Flight {
    pub serial: String,
    pub started_at: String,
    pub bias: BiasSet,
    pub park_end_s: Option<f64>,
    pub format: LogFormat,
    pub hour_meter_h: Option<f64>,
    pub compensation_version: Option<u64>,
    /// The header's aircraft: none unless a test is about it (the header field is optional,
    /// and a named aircraft must be the installation's or a registered one).
    pub aircraft: Option<String>,
}

impl Flight {
    pub fn new(serial: &str, started_at: &str, bias: BiasSet) -> Self {
        Self {
            serial: serial.into(),
            started_at: started_at.into(),
            bias,
            park_end_s: None,
            format: LogFormat::Binary,
            hour_meter_h: None,
            compensation_version: None,
            aircraft: None,
        }
    }

    /// The same flight, its header naming aircraft `reg`.
    pub fn on(self, reg: &str) -> Self {
        Self {
            aircraft: Some(reg.into()),
            ..self
        }
    }
}

/// The log of a simulated hop-1h flight (route 4, noise-free sensors with the given biases).
pub fn flight_log_of(spec: &Flight) -> Vec<u8> {
    let mut profile = ProfileParams {
        seed: 4,
        ..ProfileParams::hop_1h()
    };
    if let Some(p) = spec.park_end_s {
        profile.park_end_s = p;
    }
    let f = simulate(&SimConfig {
        profile,
        sensors: SensorErrors {
            bias: spec.bias,
            ..Default::default()
        },
        ..SimConfig::default()
    });
    let started = time::OffsetDateTime::parse(
        &spec.started_at,
        &time::format_description::well_known::Rfc3339,
    )
    .unwrap();
    let mut h = LogHeader::new(
        &spec.serial,
        started,
        100.0,
        f.start_lat_deg,
        f.start_lon_deg,
    );
    h.aircraft = spec.aircraft.clone();
    h.unit_hour_meter_h = spec.hour_meter_h;
    h.compensation_version = spec.compensation_version;
    let mut w = LogWriter::new(Vec::new(), &h, spec.format, true).unwrap();
    w.write_samples(&f.samples).unwrap();
    w.finish().unwrap()
}

pub fn gzip(b: &[u8]) -> Vec<u8> {
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(b).unwrap();
    e.finish().unwrap()
}

pub fn zstd(b: &[u8]) -> Vec<u8> {
    zstd::encode_all(b, 3).unwrap()
}

/// Asserts a problem document: status, content type, type slug, and words in the detail.
pub async fn assert_problem(r: reqwest::Response, status: u16, slug: &str, says: &str) -> Value {
    assert_eq!(r.status().as_u16(), status);
    let ct = r
        .headers()
        .get("content-type")
        .unwrap()
        .to_str()
        .unwrap()
        .to_string();
    assert!(ct.starts_with("application/problem+json"), "{ct}");
    let v: Value = r.json().await.unwrap();
    assert_eq!(v["type"], format!("urn:recal:problem:{slug}"), "{v}");
    assert_eq!(v["status"], status);
    assert!(
        v["detail"].as_str().unwrap().contains(says),
        "`{}` lacks `{says}`",
        v["detail"]
    );
    v
}

/// JSON equality with numbers compared to 1e-12 relative (two builds may round an SVD apart).
pub fn assert_json_close(a: &Value, b: &Value, path: &str) {
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= 1e-12 * x.abs().max(y.abs()) + 1e-300,
                "{path}: {x} vs {y}"
            );
        }
        (Value::Object(x), Value::Object(y)) => {
            let mut kx: Vec<_> = x.keys().collect();
            let mut ky: Vec<_> = y.keys().collect();
            kx.sort();
            ky.sort();
            assert_eq!(kx, ky, "{path}: keys differ");
            for k in x.keys() {
                assert_json_close(&x[k], &y[k], &format!("{path}/{k}"));
            }
        }
        (Value::Array(x), Value::Array(y)) => {
            assert_eq!(x.len(), y.len(), "{path}");
            for (i, (p, q)) in x.iter().zip(y).enumerate() {
                assert_json_close(p, q, &format!("{path}/{i}"));
            }
        }
        _ => assert_eq!(a, b, "{path}"),
    }
}

/// Sends only a request head (no body) over a raw socket and reads the answer: what a client
/// using `Expect: 100-continue` sees when the server refuses before the body.
pub async fn head_only(addr: &str, head: &str) -> (u16, String) {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
    s.write_all(head.as_bytes()).await.unwrap();
    let mut buf = vec![0u8; 8192];
    let mut got = Vec::new();
    loop {
        let n = tokio::time::timeout(std::time::Duration::from_secs(10), s.read(&mut buf))
            .await
            .unwrap()
            .unwrap();
        if n == 0 {
            break;
        }
        got.extend_from_slice(&buf[..n]);
        let text = String::from_utf8_lossy(&got).to_string();
        if let Some(end) = text.find("\r\n\r\n") {
            let len = text
                .lines()
                .find_map(|l| {
                    l.to_ascii_lowercase()
                        .strip_prefix("content-length:")
                        .map(|v| v.trim().parse::<usize>().unwrap_or(0))
                })
                .unwrap_or(0);
            if got.len() >= end + 4 + len {
                break;
            }
        }
    }
    let text = String::from_utf8_lossy(&got).to_string();
    let status = text.split_whitespace().nth(1).unwrap().parse().unwrap();
    (status, text)
}

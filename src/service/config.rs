//! `recal serve` configuration: CLI flags with `RECAL_*` environment fallbacks; the defaults
//! serve out of the box (SQLite file and log store under `./data`, workers = cores).

use crate::store::logs::{LogStore, LogsLocation, S3Settings};
use std::net::SocketAddr;
use std::path::PathBuf;

/// Where a deployment lives — `--data` and `--database` — the same flags for `serve`, `keys`
/// and `backup`.
#[derive(clap::Args, Debug, Clone)]
pub struct StoreLocation {
    /// Data directory: the SQLite file (default), the log store and the signing keys.
    #[arg(long, env = "RECAL_DATA", default_value = "./data", global = true)]
    pub data: PathBuf,
    /// Database URL: `sqlite://PATH` (default: `sqlite://<data>/recal.db`) or
    /// `postgres://USER[:PASSWORD]@HOST[:PORT]/DB` (the scale path: many processes on one
    /// database); `--database-url` is the same flag.
    #[arg(long, alias = "database-url", env = "RECAL_DATABASE_URL", value_parser = DatabaseUrl, global = true)]
    pub database: Option<String>,
    /// Where the raw logs live: `file://DIR` (default `<data>/logs`) or `s3://BUCKET[/PREFIX]`
    /// (an S3-compatible object store; endpoint, region and credentials from the `AWS_*`
    /// variables, `AWS_ENDPOINT_URL` and `AWS_ALLOW_HTTP` among them).
    #[arg(long, env = "RECAL_LOGS", global = true)]
    pub logs: Option<LogsLocation>,
    /// The S3 endpoint (overrides `AWS_ENDPOINT_URL`), e.g. `http://127.0.0.1:9000`.
    #[arg(long, env = "RECAL_S3_ENDPOINT", global = true)]
    pub s3_endpoint: Option<String>,
    /// The S3 region (overrides `AWS_REGION`).
    #[arg(long, env = "RECAL_S3_REGION", global = true)]
    pub s3_region: Option<String>,
}

impl StoreLocation {
    pub fn database_url(&self) -> String {
        self.database
            .clone()
            .unwrap_or_else(|| format!("sqlite://{}", self.data.join("recal.db").display()))
    }

    /// `--logs`, or the default `<data>/logs`.
    pub fn logs_location(&self) -> LogsLocation {
        self.logs
            .clone()
            .unwrap_or_else(|| LogsLocation::Dir(self.data.join("logs")))
    }

    pub fn s3_settings(&self) -> S3Settings {
        S3Settings {
            endpoint: self.s3_endpoint.clone(),
            region: self.s3_region.clone(),
        }
    }

    /// Opens the log store of this deployment (`others`: other processes share it).
    pub async fn open_logs(&self, others: bool) -> anyhow::Result<LogStore> {
        self.open_logs_at(&self.logs_location(), others).await
    }

    /// Opens the log store at `location` with this deployment's S3 settings and markers.
    pub async fn open_logs_at(
        &self,
        location: &LogsLocation,
        others: bool,
    ) -> anyhow::Result<LogStore> {
        use anyhow::Context;
        LogStore::open(&self.data, location, &self.s3_settings(), others)
            .await
            .with_context(|| format!("opening the log store {}", location.describe()))
    }
}

/// `--database`: checked at the flag, so that a URL this build cannot serve is refused by
/// name rather than by a driver's parse error at start. The URL itself is never echoed (it
/// may carry a password), hence a raw error rather than clap's "invalid value '…'".
#[derive(Clone)]
struct DatabaseUrl;

impl clap::builder::TypedValueParser for DatabaseUrl {
    type Value = String;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        _arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<String, clap::Error> {
        let refused = |why: String| {
            clap::Error::raw(
                clap::error::ErrorKind::ValueValidation,
                format!("--database: {why}\n"),
            )
            .with_cmd(cmd)
        };
        let url = value.to_str().ok_or_else(|| refused("not UTF-8".into()))?;
        database_url(url).map_err(refused)
    }
}

fn database_url(s: &str) -> Result<String, String> {
    let scheme = s.split_once(':').map_or("", |(scheme, _)| scheme);
    match scheme.to_ascii_lowercase().as_str() {
        "sqlite" | "postgres" | "postgresql" => Ok(s.to_string()),
        _ => Err(format!(
            "not a database URL this service can use (scheme `{}`): use sqlite://PATH or postgres://…",
            scheme.chars().take(32).collect::<String>()
        )),
    }
}

#[derive(clap::Args, Debug, Clone)]
pub struct ServeConfig {
    /// Address to listen on.
    #[arg(long, env = "RECAL_BIND", default_value = "127.0.0.1:8080")]
    pub bind: SocketAddr,
    #[command(flatten)]
    pub store: StoreLocation,
    /// What this process does (docs/scale-out.md §3): `all` (the embedded default: the API,
    /// the workers, and the only process of its database), `api` (the API only, beside other
    /// processes) or `worker` (workers only; its listener serves `/healthz`, `/readyz` and
    /// `/metrics`).
    #[arg(long, env = "RECAL_ROLE", value_enum, default_value_t = ProcessRole::All)]
    pub role: ProcessRole,
    /// How long a worker's claim holds without a renewal [s]; renewed every third of it. A
    /// worker that dies gives its flight back after this.
    #[arg(long, env = "RECAL_LEASE_S", default_value_t = 30, value_parser = clap::value_parser!(u32).range(3..=3600))]
    pub lease_s: u32,
    /// Worker threads running the core (default: the number of cores).
    #[arg(long, env = "RECAL_WORKERS")]
    pub workers: Option<usize>,
    /// Largest upload as sent (compressed) [MiB].
    #[arg(long, env = "RECAL_MAX_UPLOAD_MB", default_value_t = 1024)]
    pub max_upload_mb: u64,
    /// Largest upload once decompressed [MiB] (a decompression bomb is 413).
    #[arg(long, env = "RECAL_MAX_DECODED_MB", default_value_t = 4096)]
    pub max_decoded_mb: u64,
    /// Most samples a log may have (413 `log-too-long` above): a job's memory is bounded by
    /// it (about 80 bytes a sample).
    #[arg(long, env = "RECAL_MAX_SAMPLES", default_value_t = 8_000_000)]
    pub max_samples: u64,
    /// Longest a log may run, first sample to last [h] (413 `log-too-long` above).
    #[arg(long, env = "RECAL_MAX_FLIGHT_H", default_value_t = 24.0)]
    pub max_flight_h: f64,
    /// Most flights queued or processing before uploads get 503.
    #[arg(long, env = "RECAL_QUEUE_LIMIT", default_value_t = 1000)]
    pub queue_limit: i64,
    /// Errors of the core or storage before a flight is `failed`.
    #[arg(long, env = "RECAL_MAX_ATTEMPTS", default_value_t = 3)]
    pub max_attempts: i64,
    /// Timeout of a request other than an upload [s].
    #[arg(long, env = "RECAL_REQUEST_TIMEOUT_S", default_value_t = 30)]
    pub request_timeout_s: u64,
    /// Time a client has to send a request head [s] (slow clients get 408).
    #[arg(long, env = "RECAL_HEADER_TIMEOUT_S", default_value_t = 10)]
    pub header_timeout_s: u64,
    /// Requests served at once; more are answered 503 + Retry-After.
    #[arg(long, env = "RECAL_MAX_CONCURRENT_REQUESTS", default_value_t = 512)]
    pub max_concurrent_requests: usize,
    /// Power-up GETs, `/healthz` and `/readyz` served at once, apart from the other routes
    /// (a lane of their own that no flood of other routes can take); 0 puts them in the
    /// general lane.
    #[arg(
        long,
        env = "RECAL_RESERVED_CONCURRENT_REQUESTS",
        default_value_t = 256
    )]
    pub reserved_concurrent_requests: usize,
    /// Requests one client (API key, else address) may have in flight in each lane.
    #[arg(long, env = "RECAL_MAX_IN_FLIGHT_PER_CLIENT", default_value_t = 16)]
    pub max_in_flight_per_client: usize,
    /// Slowest request body accepted [bytes/s], averaged over each window (0 disables).
    #[arg(long, env = "RECAL_MIN_BODY_RATE_BYTES_S", default_value_t = 1024)]
    pub min_body_rate_bytes_s: u64,
    /// The window over which a body's rate is judged, the first one included [s].
    #[arg(long, env = "RECAL_BODY_RATE_WINDOW_S", default_value_t = 10)]
    pub body_rate_window_s: u64,
    /// Wrong keys per minute from one address before it is locked out of key checks (0 turns
    /// the lockout off: for a test harness that probes with wrong keys on purpose, or behind a
    /// proxy that does its own).
    #[arg(long, env = "RECAL_WRONG_KEYS_PER_MIN", default_value_t = 30)]
    pub wrong_keys_per_min: u32,
    /// Proxies (addresses or networks, comma-separated) whose client-address header is
    /// believed; from anyone else the peer address is the client.
    #[arg(
        long = "trusted-proxy",
        env = "RECAL_TRUSTED_PROXIES",
        value_delimiter = ','
    )]
    pub trusted_proxies: Vec<String>,
    /// The header a trusted proxy names the client in (rightmost untrusted hop is taken).
    #[arg(
        long,
        env = "RECAL_CLIENT_IP_HEADER",
        default_value = "X-Forwarded-For"
    )]
    pub client_ip_header: String,
    /// Requests per minute per API key (per client address without one); 0 disables.
    #[arg(long, env = "RECAL_RATE_LIMIT_PER_MIN", default_value_t = 6000)]
    pub rate_limit_per_min: u32,
    /// Requests a key may make at once before the per-minute rate applies.
    #[arg(long, env = "RECAL_RATE_LIMIT_BURST", default_value_t = 1000)]
    pub rate_limit_burst: u32,
    /// Rate-limit the power-up GET too (exempt by default: a fleet powering up is a herd).
    #[arg(long, env = "RECAL_RATE_LIMIT_POWER_UP")]
    pub rate_limit_power_up: bool,
    /// Access control: `on` (API keys and roles) or `off` (everyone is admin; said on every start).
    #[arg(long, env = "RECAL_AUTH", value_enum, default_value_t = AuthMode::On)]
    pub auth: AuthMode,
    /// The first admin token on a first start (else a fresh one is printed once).
    #[arg(long, env = "RECAL_ADMIN_TOKEN", hide_env_values = true)]
    pub admin_token: Option<String>,
    /// How long a published compensation set's signature is valid [days].
    #[arg(long, env = "RECAL_COMPENSATION_VALIDITY_DAYS", default_value_t = 30)]
    pub compensation_validity_days: u32,
    /// Mark the session cookie `Secure` (set when served over HTTPS).
    #[arg(long, env = "RECAL_SECURE_COOKIES")]
    pub secure_cookies: bool,
    #[command(flatten)]
    pub policy: PolicyConfig,
}

/// What one `recal serve` process does.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProcessRole {
    All,
    Api,
    Worker,
}

impl ProcessRole {
    pub fn serves_api(self) -> bool {
        self != ProcessRole::Worker
    }

    pub fn runs_workers(self) -> bool {
        self != ProcessRole::Api
    }

    /// Whether this is the only process of its database and data directory: its start may
    /// take back every claim and clear every leftover at once, since no one else holds any.
    pub fn alone(self) -> bool {
        self == ProcessRole::All
    }
}

/// Access control switch.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum AuthMode {
    On,
    Off,
}

/// The compensation policy (fleet.md "Compensation policy").
#[derive(clap::Args, Debug, Clone, PartialEq)]
pub struct PolicyConfig {
    /// Publish a fused proposal automatically when every gate passes (off by default).
    #[arg(long, env = "RECAL_AUTO_PUBLISH")]
    pub auto_publish: bool,
    /// A change from the published set above this fraction of a sensor's limit needs a
    /// second person's approval (and fails the automatic-publishing gate).
    #[arg(long, env = "RECAL_APPROVAL_BOUND", default_value_t = 0.5)]
    pub approval_bound: f64,
    /// Automatic publishing needs every fused bias's σ below this fraction of its limit.
    #[arg(long, env = "RECAL_AUTO_PUBLISH_MAX_SIGMA", default_value_t = 0.25)]
    pub auto_publish_max_sigma: f64,
    /// Automatic publishing needs the flight's condition number below this.
    #[arg(long, env = "RECAL_AUTO_PUBLISH_MAX_CONDITION", default_value_t = 50.0)]
    pub auto_publish_max_condition: f64,
    /// A unit's calibration is due this many operating hours after its last publish (none
    /// by default). With both intervals, the first reached counts.
    #[arg(long, env = "RECAL_DUE_AFTER_HOURS", value_parser = positive)]
    pub due_after_hours: Option<f64>,
    /// A unit's calibration is due this many days after its last publish; 0 turns the
    /// calendar interval off.
    #[arg(long, env = "RECAL_DUE_AFTER_DAYS", default_value_t = crate::fleet::due::DEFAULT_DUE_AFTER_DAYS, value_parser = non_negative)]
    pub due_after_days: f64,
}

/// A finite number above zero (an interval).
fn positive(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a number above zero")),
    }
}

/// A finite number, zero or above.
fn non_negative(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(format!("`{s}` is not a number of zero or more")),
    }
}

impl PolicyConfig {
    /// The due-date policy these flags give (`fleet::due`).
    pub fn due(&self) -> crate::fleet::due::DuePolicy {
        crate::fleet::due::DuePolicy {
            after_hours: self.due_after_hours,
            after_days: (self.due_after_days > 0.0).then_some(self.due_after_days),
        }
    }
}

impl Default for PolicyConfig {
    fn default() -> Self {
        Self {
            auto_publish: false,
            approval_bound: 0.5,
            auto_publish_max_sigma: 0.25,
            auto_publish_max_condition: 50.0,
            due_after_hours: None,
            due_after_days: crate::fleet::due::DEFAULT_DUE_AFTER_DAYS,
        }
    }
}

impl ServeConfig {
    /// The configuration `recal serve` would use with no flags, rooted at `data`.
    pub fn with_data(data: PathBuf) -> Self {
        Self {
            bind: "127.0.0.1:0"
                .parse()
                .unwrap_or(SocketAddr::from(([127, 0, 0, 1], 0))),
            store: StoreLocation {
                data,
                database: None,
                logs: None,
                s3_endpoint: None,
                s3_region: None,
            },
            role: ProcessRole::All,
            lease_s: 30,
            workers: None,
            max_upload_mb: 1024,
            max_decoded_mb: 4096,
            max_samples: 8_000_000,
            max_flight_h: 24.0,
            queue_limit: 1000,
            max_attempts: 3,
            request_timeout_s: 30,
            header_timeout_s: 10,
            max_concurrent_requests: 512,
            reserved_concurrent_requests: 256,
            max_in_flight_per_client: 16,
            min_body_rate_bytes_s: 1024,
            body_rate_window_s: 10,
            wrong_keys_per_min: 30,
            trusted_proxies: Vec::new(),
            client_ip_header: "X-Forwarded-For".into(),
            rate_limit_per_min: 6000,
            rate_limit_burst: 1000,
            rate_limit_power_up: false,
            auth: AuthMode::On,
            admin_token: None,
            compensation_validity_days: 30,
            secure_cookies: false,
            policy: PolicyConfig::default(),
        }
    }

    pub fn auth_enabled(&self) -> bool {
        self.auth == AuthMode::On
    }

    pub fn database_url(&self) -> String {
        self.store.database_url()
    }

    /// Workers this process runs: none in an `api` process.
    pub fn workers(&self) -> usize {
        if !self.role.runs_workers() {
            return 0;
        }
        self.workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
            .max(1)
    }

    pub fn max_upload_bytes(&self) -> u64 {
        self.max_upload_mb.saturating_mul(1 << 20)
    }

    pub fn max_decoded_bytes(&self) -> u64 {
        self.max_decoded_mb.saturating_mul(1 << 20)
    }

    /// How every log is read, at upload and in the worker: the size, sample and duration
    /// caps (the recorder's tolerances at their defaults).
    pub fn read_options(&self) -> crate::log::ReadOptions {
        crate::log::ReadOptions {
            max_decoded_bytes: self.max_decoded_bytes(),
            max_samples: self.max_samples,
            max_duration_s: if self.max_flight_h.is_finite() && self.max_flight_h > 0.0 {
                self.max_flight_h * 3600.0
            } else {
                f64::INFINITY
            },
            ..Default::default()
        }
    }
}

//! `POST /v1/units/{serial}/flights`: checked before read, parsed while streaming, durable
//! before acknowledged, idempotent (service.md "Nothing lost", "Idempotent", "Checked before
//! read").

use crate::log::{LogHeader, LogReader, ReadOptions};
use crate::service::access::roles::Caller;
use crate::service::api::common::unit_or_404;
use crate::service::api::flights::flight_json;
use crate::service::http::extract::ApiPath;
use crate::service::http::problem::{ApiError, Problem};
use crate::service::state::Shared;
use crate::service::wire::FlightJson;
use crate::store::logs::{LogStore, TempLog};
use crate::store::{Inserted, NewFlight, Timestamp, Unit};
use axum::body::Body;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use futures_util::TryStreamExt;
use sha2::{Digest, Sha256};
use std::io::{self, Read, Write};
use std::sync::{Arc, Mutex};

/// Media types a log may be sent as.
pub const LOG_MEDIA_TYPES: [&str; 7] = [
    "text/csv",
    "text/plain",
    "application/octet-stream",
    "application/gzip",
    "application/zstd",
    "application/x-recal-log",
    "application/vnd.recal.log",
];

/// A log's bytes in the document: binary, whatever its form (the server sniffs it).
pub struct LogBytes;

impl utoipa::PartialSchema for LogBytes {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        utoipa::openapi::ObjectBuilder::new()
            .schema_type(utoipa::openapi::schema::Type::String)
            .format(Some(utoipa::openapi::SchemaFormat::KnownFormat(
                utoipa::openapi::KnownFormat::Binary,
            )))
            .into()
    }
}

impl utoipa::ToSchema for LogBytes {}

/// What the parse of an upload found.
struct Parsed {
    header: crate::log::LogHeader,
    samples_sha256: String,
    sample_count: i64,
    duration_s: f64,
    temp: TempLog,
}

/// The request body and how much of it has been read: shared between the parser's [`Tee`]
/// and [`drain`], which reads what a refusal left unread.
struct Source<R> {
    reader: R,
    seen: u64,
}

/// Copies everything the parser reads into the temp file, enforcing the compressed-size cap.
struct Tee<R> {
    source: Arc<Mutex<Source<R>>>,
    temp: Arc<Mutex<Option<TempLog>>>,
    limit: u64,
}

impl<R: Read> Read for Tee<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let mut source = self
            .source
            .lock()
            .map_err(|_| io::Error::other("upload source lock"))?;
        let n = source.reader.read(buf)?;
        source.seen += n as u64;
        if source.seen > self.limit {
            return Err(io::Error::other(crate::log::compress::TooLarge {
                limit: self.limit,
                as_sent: true,
            }));
        }
        drop(source);
        let mut guard = self
            .temp
            .lock()
            .map_err(|_| io::Error::other("temp lock"))?;
        if let Some(t) = guard.as_mut() {
            t.write_all(&buf[..n])?;
        }
        Ok(n)
    }
}

/// After a refusal in mid-body: reads (and drops) the rest of the body, up to the upload cap,
/// so that the client — still sending — reads the refusal instead of a connection reset (a
/// socket closed with unread data is reset, and the reset can destroy the response in
/// flight). It costs no more than the upload the cap allows; the body timeout bounds its time.
fn drain<R: Read>(source: &Mutex<Source<R>>, limit: u64) {
    let Ok(mut source) = source.lock() else {
        return;
    };
    let left = limit.saturating_sub(source.seen);
    let _ = io::copy(&mut (&mut source.reader).take(left), &mut io::sink());
}

fn check_before_read(headers: &HeaderMap, max_bytes: u64) -> Result<(), ApiError> {
    if let Some(ct) = headers.get(header::CONTENT_TYPE) {
        let ct = ct
            .to_str()
            .unwrap_or("")
            .split(';')
            .next()
            .unwrap_or("")
            .trim()
            .to_ascii_lowercase();
        if !LOG_MEDIA_TYPES.contains(&ct.as_str()) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                format!(
                    "`{ct}` is not a flight log; send one of {}",
                    LOG_MEDIA_TYPES.join(", ")
                ),
            ));
        }
    }
    if let Some(enc) = headers.get(header::CONTENT_ENCODING) {
        let enc = enc.to_str().unwrap_or("").trim().to_ascii_lowercase();
        if !["identity", "gzip", "zstd", ""].contains(&enc.as_str()) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-encoding",
                format!("Content-Encoding `{enc}` is not accepted; use gzip, zstd or none"),
            ));
        }
    }
    if let Some(len) = headers
        .get(header::CONTENT_LENGTH)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.parse::<u64>().ok())
    {
        if len > max_bytes {
            return Err(ApiError::new(
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large",
                format!("the log is {len} bytes, the limit is {max_bytes} bytes (--max-upload-mb)"),
            ));
        }
    }
    Ok(())
}

/// Parses the stream (header first, then every row), hashing the decoded samples and writing
/// the raw bytes to a temp file. Runs on a blocking thread.
fn parse_stream(
    reader: impl Read + Send,
    serial: &str,
    (logs, temp): (&LogStore, TempLog),
    max_upload: u64,
    read: ReadOptions,
) -> Result<Parsed, ApiError> {
    let source = Arc::new(Mutex::new(Source { reader, seen: 0 }));
    let tee = Tee {
        source: source.clone(),
        temp: Arc::new(Mutex::new(Some(temp))),
        limit: max_upload,
    };
    let temp = tee.temp.clone();
    let parsed = parse_teed(tee, serial, read);
    if parsed.is_err() {
        drain(&source, max_upload);
        if let Some(t) = temp.lock().ok().and_then(|mut t| t.take()) {
            let failure = t.store_failure().map(str::to_string);
            // Gone before the refusal is sent: nothing of a refused upload outlives it.
            logs.abandon_blocking(t);
            // The store's own failure is not the log's: 503, not a malformed-log 400.
            if let Some(why) = failure {
                return Err(store_unavailable(io::Error::other(why)));
            }
        }
    }
    parsed
}

/// The log store failed (a full disk, an unreachable bucket): 503 `log-store-unavailable`,
/// the upload to be sent again.
fn store_unavailable(e: io::Error) -> ApiError {
    tracing::error!(error = %e, "the log store failed during an upload");
    ApiError::unavailable(
        "log-store-unavailable",
        format!("the log could not be stored ({e}); send it again later"),
        30,
    )
}

/// [`parse_stream`]'s reading, through the tee.
fn parse_teed<R: Read + Send>(
    tee: Tee<R>,
    serial: &str,
    read: ReadOptions,
) -> Result<Parsed, ApiError> {
    let shared = tee.temp.clone();
    let mut log = LogReader::new(tee, read)?;
    let header = log.header().clone();
    if header.unit_serial != serial {
        let e = ApiError::bad_request(
            "unit-mismatch",
            format!(
                "the log's unit_serial is `{}` but it was sent to unit `{serial}`",
                header.unit_serial
            ),
        )
        .with_field("unit_serial");
        return Err(e);
    }
    let mut hasher = Sha256::new();
    hasher.update(header.sample_kind.name().as_bytes());
    hasher.update(header.sample_rate_hz.to_le_bytes());
    let (mut first, mut last, mut count) = (0.0, 0.0, 0i64);
    while let Some(row) = log.next_row()? {
        let slots = row.slots();
        let used = if row.baro_vs_m_s.is_some() {
            &slots[..]
        } else {
            &slots[..8]
        };
        for v in used {
            hasher.update(v.to_le_bytes());
        }
        if count == 0 {
            first = row.t_s;
        }
        if count == 1000 {
            crate::crash::point("during-streaming");
        }
        last = row.t_s;
        count += 1;
    }
    drop(log);
    let temp = shared
        .lock()
        .ok()
        .and_then(|mut g| g.take())
        .ok_or_else(|| ApiError::internal("upload temp file lost"))?;
    Ok(Parsed {
        header,
        samples_sha256: hex::encode(hasher.finalize()),
        sample_count: count,
        duration_s: last - first,
        temp,
    })
}

/// Upload a post-flight log (CSV or binary, plain, gzip or zstd; streamed).
#[utoipa::path(post, path = "/v1/units/{serial}/flights", tag = "flights", params(("serial" = String, Path)),
    request_body(content = LogBytes, content_type = "application/octet-stream",
        description = "A flight log, format v1 (README § Log format): CSV or the binary `.rlog`, plain or gzip- or zstd-compressed. The server tells them apart by their first bytes (gzip and zstd magic numbers, the `.rlog` magic, else CSV text), so `application/octet-stream` fits every form; `text/csv`, `text/plain`, `application/gzip`, `application/zstd`, `application/x-recal-log` and `application/vnd.recal.log` are accepted too, as is `Content-Encoding: gzip` or `zstd`. Streamed: the body is parsed as it arrives, never held whole."),
    responses(
        (status = 202, description = "Stored durably and queued", body = FlightJson, headers(("Location" = String))),
        (status = 200, description = "The same log was already uploaded: the existing flight", body = FlightJson, headers(("Location" = String))),
        (status = 400, description = "Malformed log: the line and field at fault", body = Problem),
        (status = 404, body = Problem), (status = 409, description = "The log's aircraft is not the unit's installation at `started_at` (`aircraft-mismatch`), or no installation covers `started_at` and the aircraft is not registered (`aircraft-unknown`)", body = Problem),
        (status = 413, description = "Over the size as sent or decoded (`too-large`), or over the sample or duration cap (`log-too-long`)", body = Problem), (status = 415, body = Problem),
        (status = 422, description = "`started_at` before 2000 or more than a day ahead of the server's clock, or a `compensation_version` the unit never had", body = Problem),
        (status = 503, description = "Queue full (`queue-full`), overloaded (`overloaded`), or the log store failed (`log-store-unavailable`): send it again later", body = Problem)))]
pub async fn upload(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    headers: HeaderMap,
    body: Body,
) -> Result<Response, ApiError> {
    let unit = unit_or_404(&s, &serial).await?;
    check_before_read(&headers, s.config.max_upload_bytes())?;
    let depth = s.store.queue_depth().await?;
    if depth >= s.config.queue_limit {
        return Err(ApiError::unavailable(
            "queue-full",
            format!(
                "{depth} flights are waiting (limit {}); try again later",
                s.config.queue_limit
            ),
            30,
        ));
    }
    // Nothing of the body has been read so far: with `Expect: 100-continue` the client has
    // not even sent it. Reading it now makes hyper send `100 Continue`.
    let stream = body.into_data_stream().map_err(io::Error::other);
    let reader = tokio_util::io::SyncIoBridge::new(tokio_util::io::StreamReader::new(stream));
    let temp = s.logs.temp().await.map_err(store_unavailable)?;
    let (max_up, read) = (s.config.max_upload_bytes(), s.config.read_options());
    let serial2 = serial.clone();
    let logs = s.logs.clone();
    let parsed = tokio::task::spawn_blocking(move || {
        parse_stream(reader, &serial2, (&logs, temp), max_up, read)
    })
    .await
    .map_err(|e| ApiError::internal(format!("upload task failed: {e}")))??;
    crate::crash::point("after-parse");
    let Parsed {
        header,
        samples_sha256,
        sample_count,
        duration_s,
        temp,
    } = parsed;
    // Every refusal comes before the log is stored: a refused upload leaves nothing (its
    // temporary is abandoned before the refusal is sent).
    let checked = async {
        check_started_at(&header, time::OffsetDateTime::now_utc())?;
        check_aircraft(&s, &unit, &header).await?;
        check_compensation_version(&s, &unit, &header).await?;
        header
            .aircraft
            .as_deref()
            .map(|a| crate::service::http::extract::identifier("aircraft", a))
            .transpose()
    };
    let aircraft_registration = match checked.await {
        Ok(a) => a,
        Err(e) => {
            s.logs.abandon(temp).await;
            return Err(e);
        }
    };
    let (log_sha, size) = s.logs.commit(temp).await.map_err(store_unavailable)?;
    let inserted = settled(&s, &log_sha, async {
        s.store
            .insert_flight(&NewFlight {
                unit_id: unit.id,
                aircraft_registration,
                started_at: Timestamp::at(header.started_at),
                unit_hour_meter_h: header.unit_hour_meter_h,
                compensation_version: header.compensation_version.map(|v| v as i64),
                samples_sha256,
                log_sha256: log_sha.clone(),
                log_size_bytes: size as i64,
                sample_count,
                duration_s,
                sample_kind: header.sample_kind.to_string(),
                earth_model: header.earth_model.to_string(),
            })
            .await
    })
    .await?;
    let (status, flight) = match inserted {
        Inserted::New(f) => {
            metrics::counter!("recal_flights_uploaded_total").increment(1);
            s.work.notify_one();
            (StatusCode::ACCEPTED, f)
        }
        Inserted::Existing(f) => {
            // The same samples came before in other bytes (another compression, say): the
            // new file is nobody's (one flight per unit and samples, and the bytes name both).
            if f.log_sha256 != log_sha {
                if let Err(e) = s.logs.discard(&log_sha).await {
                    tracing::warn!(error = %e, file = %log_sha, "a duplicate's log stays until the next start");
                }
            }
            (StatusCode::OK, f)
        }
    };
    let location = HeaderValue::from_str(&format!("/v1/flights/{}", flight.id))
        .map_err(|_| ApiError::internal("bad id"))?;
    let body = flight_json(&s, flight).await?;
    Ok((status, [(header::LOCATION, location)], axum::Json(body)).into_response())
}

/// How far ahead of the server's clock a take-off may lie (recorder clocks drift; a far-future
/// date would drive every forecast and silence computation of the unit).
const MAX_STARTED_AHEAD: time::Duration = time::Duration::DAY;

/// `started_at` within [2000-01-01, now + 1 day], else 422 naming the field.
fn check_started_at(header: &LogHeader, now: time::OffsetDateTime) -> Result<(), ApiError> {
    let t = header.started_at;
    let detail = if t < crate::service::http::extract::EARLIEST_TIME {
        format!(
            "started_at {} is before 2000-01-01: the recorder's clock is wrong",
            header.started_at_rfc3339()
        )
    } else if t > now + MAX_STARTED_AHEAD {
        format!(
            "started_at {} is more than a day ahead of the server's clock ({})",
            header.started_at_rfc3339(),
            now.replace_nanosecond(0).unwrap_or(now)
        )
    } else {
        return Ok(());
    };
    let e = ApiError::unprocessable("invalid-started-at", detail).with_field("started_at");
    Err(e)
}

/// The log's aircraft must be the one the unit was installed on when the flight started
/// (409 `aircraft-mismatch`); with no installation covering that time, an aircraft that is
/// registered (409 `aircraft-unknown` otherwise). Registrations compare case-insensitively,
/// as they are unique.
async fn check_aircraft(s: &Shared, unit: &Unit, header: &LogHeader) -> Result<(), ApiError> {
    let Some(logged) = &header.aircraft else {
        return Ok(());
    };
    let at = Timestamp::at(header.started_at);
    let Some(inst) = s.store.installation_at(unit.id, at).await? else {
        if s.store.get_aircraft(logged).await?.is_some() {
            return Ok(());
        }
        let e = ApiError::new(
            StatusCode::CONFLICT,
            "aircraft-unknown",
            format!(
                "the log says aircraft `{}`, which is not registered, and unit `{}` was not installed on any aircraft at {at}: register it (POST /v1/aircraft) or record the installation (PUT /v1/units/{}/installation with installed_at)",
                crate::log::error::excerpt(logged),
                unit.serial,
                unit.serial
            ),
        );
        return Err(e.with_field("aircraft"));
    };
    if logged.eq_ignore_ascii_case(&inst.aircraft_registration) {
        return Ok(());
    }
    Err(ApiError::new(
        StatusCode::CONFLICT,
        "aircraft-mismatch",
        format!(
            "the log says aircraft `{}` but at {at} unit `{}` was installed on `{}` (position {})",
            crate::log::error::excerpt(logged),
            unit.serial,
            inst.aircraft_registration,
            inst.position
        ),
    )
    .with_field("aircraft"))
}

/// The compensation version a log says the unit flew with must be one of the unit's sets:
/// it is the estimate's prior, and estimating against a zero prior instead would hand back
/// a wrong correction without a word. 422 `unknown-compensation-version`.
async fn check_compensation_version(
    s: &Shared,
    unit: &Unit,
    header: &LogHeader,
) -> Result<(), ApiError> {
    let Some(v) = header.compensation_version else {
        return Ok(());
    };
    let known = match i64::try_from(v) {
        Ok(v) => s.store.compensation_version(unit.id, v).await?.is_some(),
        Err(_) => false,
    };
    if known {
        return Ok(());
    }
    let e = ApiError::unprocessable(
        "unknown-compensation-version",
        format!(
            "the log says unit `{}` flew with compensation version {v}, which it never had",
            unit.serial
        ),
    )
    .with_field("compensation_version");
    Err(e)
}

/// Runs the flight's insert, then settles the log's marker once the flight is stored (a
/// failed insert leaves it for the start-up check, which removes the log if no flight has it).
async fn settled<T>(
    s: &Shared,
    log_sha256: &str,
    insert: impl std::future::Future<Output = crate::store::StoreResult<T>>,
) -> crate::store::StoreResult<T> {
    let r = insert.await;
    if r.is_ok() {
        if let Err(e) = s.logs.settle(log_sha256) {
            tracing::warn!(error = %e, "the log's upload marker stays; the next start checks it");
        }
    }
    r
}

/// The routes of a unit's flights: the upload (POST) and the list (GET) share the path.
pub fn router() -> utoipa_axum::router::OpenApiRouter<Shared> {
    utoipa_axum::router::OpenApiRouter::new().routes(utoipa_axum::routes!(
        upload,
        crate::service::api::flights::list_flights
    ))
}

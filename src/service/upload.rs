//! `POST /v1/units/{serial}/flights`: checked before read, parsed while streaming, durable
//! before acknowledged, idempotent (service.md "Nothing lost", "Idempotent", "Checked before
//! read").

use super::auth::Caller;
use super::extract::ApiPath;
use super::problem::{ApiError, Problem};
use super::routes::{flight_json, unit_or_404};
use super::state::Shared;
use super::wire::FlightJson;
use crate::log::{LogReader, ReadOptions};
use crate::store::logs::TempLog;
use crate::store::{Inserted, NewFlight};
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

/// What the parse of an upload found.
struct Parsed {
    header: crate::log::LogHeader,
    samples_sha256: String,
    sample_count: i64,
    duration_s: f64,
    temp: TempLog,
}

/// Copies everything the parser reads into the temp file, enforcing the compressed-size cap.
struct Tee<R> {
    inner: R,
    temp: Arc<Mutex<Option<TempLog>>>,
    limit: u64,
    seen: u64,
}

impl<R: Read> Read for Tee<R> {
    fn read(&mut self, buf: &mut [u8]) -> io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.seen += n as u64;
        if self.seen > self.limit {
            return Err(io::Error::other(crate::log::compress::TooLarge(self.limit)));
        }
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
                "too-large",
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
    temp: TempLog,
    max_upload: u64,
    max_decoded: u64,
) -> Result<Parsed, ApiError> {
    let shared = Arc::new(Mutex::new(Some(temp)));
    let tee = Tee {
        inner: reader,
        temp: shared.clone(),
        limit: max_upload,
        seen: 0,
    };
    let mut log = LogReader::new(
        tee,
        ReadOptions {
            max_decoded_bytes: max_decoded,
            ..Default::default()
        },
    )?;
    let header = log.header().clone();
    if header.unit_serial != serial {
        let mut e = ApiError::bad_request(
            "unit-mismatch",
            format!(
                "the log's unit_serial is `{}` but it was sent to unit `{serial}`",
                header.unit_serial
            ),
        );
        e.problem.field = Some("unit_serial".into());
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
    request_body(content = String, description = "A flight log, format v1 (CSV or binary `.rlog`), optionally gzip- or zstd-compressed", content_type = "text/csv"),
    responses(
        (status = 202, description = "Stored durably and queued", body = FlightJson, headers(("Location" = String))),
        (status = 200, description = "The same log was already uploaded: the existing flight", body = FlightJson, headers(("Location" = String))),
        (status = 400, description = "Malformed log: the line and field at fault", body = Problem),
        (status = 404, body = Problem), (status = 409, description = "The log's aircraft is not the unit's installation at `started_at`", body = Problem),
        (status = 413, body = Problem), (status = 415, body = Problem),
        (status = 503, description = "Queue full", body = Problem, headers(("Retry-After" = String)))))]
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
    let temp = s
        .logs
        .temp()
        .map_err(|e| ApiError::internal(format!("cannot create a temp file: {e}")))?;
    let (max_up, max_dec) = (s.config.max_upload_bytes(), s.config.max_decoded_bytes());
    let serial2 = serial.clone();
    let logs = s.logs.clone();
    let (parsed, log_sha, size) = tokio::task::spawn_blocking(move || -> Result<_, ApiError> {
        let parsed = parse_stream(reader, &serial2, temp, max_up, max_dec)?;
        crate::crash::point("after-parse");
        let Parsed {
            header,
            samples_sha256,
            sample_count,
            duration_s,
            temp,
        } = parsed;
        let (sha, size) = temp
            .commit(&logs)
            .map_err(|e| ApiError::internal(format!("cannot store the log durably: {e}")))?;
        Ok((
            (header, samples_sha256, sample_count, duration_s),
            sha,
            size,
        ))
    })
    .await
    .map_err(|e| ApiError::internal(format!("upload task failed: {e}")))??;
    let (header, samples_sha256, sample_count, duration_s) = parsed;
    // The log's aircraft must be the one the unit was installed on when the flight started.
    if let (Some(logged), Some(inst)) = (
        &header.aircraft,
        s.store
            .installation_at(unit.id, &header.started_at_rfc3339())
            .await?,
    ) {
        if logged != &inst.aircraft_registration {
            let mut e = ApiError::conflict(format!(
                "the log says aircraft `{logged}` but at {} unit `{serial}` was installed on `{}` (position {})",
                header.started_at_rfc3339(),
                inst.aircraft_registration,
                inst.position
            ));
            e.problem.problem_type = super::problem::type_uri("aircraft-mismatch");
            e.problem.field = Some("aircraft".into());
            return Err(e);
        }
    }
    let inserted = settled(&s, &log_sha, async {
        s.store
            .insert_flight(&NewFlight {
                unit_id: unit.id,
                aircraft_registration: header.aircraft.clone(),
                started_at: header.started_at_rfc3339(),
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
        Inserted::Existing(f) => (StatusCode::OK, f),
    };
    let location = HeaderValue::from_str(&format!("/v1/flights/{}", flight.id))
        .map_err(|_| ApiError::internal("bad id"))?;
    let body = flight_json(&s, flight).await?;
    Ok((status, [(header::LOCATION, location)], axum::Json(body)).into_response())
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

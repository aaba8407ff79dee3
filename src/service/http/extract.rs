//! axum extractors whose rejections are problem documents (JSON body, path, query).

use crate::service::http::problem::ApiError;
use crate::store::{IdError, Timestamp, WorkOrder};
use axum::extract::rejection::{PathRejection, QueryRejection};
use axum::extract::{FromRequest, FromRequestParts, Request};
use axum::http::StatusCode;
use bytes::Bytes;
use serde::de::{DeserializeOwned, Error as _, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};
use serde_json::Value;

/// The longest string a JSON request body may hold anywhere [bytes]: reasons, notes and work
/// orders end up in audit rows that are never deleted. Names are held to [`MAX_NAME_CHARS`]
/// by the handlers that take them.
pub const MAX_TEXT_BYTES: usize = 2048;

/// The longest name (a key's, an operator's, a part number, an aircraft type) [characters].
pub const MAX_NAME_CHARS: usize = crate::store::ids::MAX_WORK_ORDER_CHARS;

/// A JSON object body, refused as a problem when it is not JSON (415 `unsupported-media-type`,
/// 400 `malformed-json`), not an object (422 `invalid-json-body`), names one key twice in an object (422 `duplicate-json-key`: which of
/// the two was meant is a guess — serde's default keeps the last), holds a string over
/// [`MAX_TEXT_BYTES`] anywhere (422 `text-too-long`, naming the field), or does not fit `T`
/// (422 `invalid-json-body`, naming the field).
pub struct ApiJson<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequest<S> for ApiJson<T> {
    type Rejection = ApiError;

    async fn from_request(req: Request, state: &S) -> Result<Self, ApiError> {
        if !is_json(req.headers()) {
            return Err(ApiError::new(
                StatusCode::UNSUPPORTED_MEDIA_TYPE,
                "unsupported-media-type",
                "Expected request with `Content-Type: application/json`",
            ));
        }
        let bytes = Bytes::from_request(req, state).await.map_err(|r| {
            let slug = if r.status() == StatusCode::PAYLOAD_TOO_LARGE {
                "payload-too-large"
            } else {
                "bad-request"
            };
            ApiError::new(r.status(), slug, r.body_text())
        })?;
        let v = strict_json(&bytes)?;
        // Every request body is an object; serde would also build a struct from an array of
        // its fields in order (`[null, null]` as an installation), which no client means.
        if !v.is_object() {
            return Err(ApiError::unprocessable(
                "invalid-json-body",
                "the body must be a JSON object",
            ));
        }
        if let Some(field) = overlong_text(&v, "") {
            let e = ApiError::unprocessable(
                "text-too-long",
                format!("`{field}` is over {MAX_TEXT_BYTES} bytes"),
            );
            return Err(if field.is_empty() {
                e
            } else {
                e.with_field(field)
            });
        }
        serde_path_to_error::deserialize(v)
            .map(ApiJson)
            .map_err(|e| {
                let field = e.path().to_string();
                let p = ApiError::unprocessable(
                    "invalid-json-body",
                    format!(
                        "Failed to deserialize the JSON body into the target type: {field}: {}",
                        e.inner()
                    ),
                );
                // "." is the body itself: no field to name.
                if field == "." { p } else { p.with_field(field) }
            })
    }
}

/// `application/json` or any `+json` type, as axum's `Json` accepts.
fn is_json(headers: &axum::http::HeaderMap) -> bool {
    let Some(ct) = headers
        .get(axum::http::header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
    else {
        return false;
    };
    let essence = ct
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_ascii_lowercase();
    essence == "application/json"
        || (essence.starts_with("application/") && essence.ends_with("+json"))
}

/// What marks a duplicate key in a serde error (the visitor's own message).
const DUPLICATE: &str = "duplicate key ";

/// Parses JSON, refusing an object that names a key twice (at any depth).
fn strict_json(bytes: &[u8]) -> Result<Value, ApiError> {
    let mut de = serde_json::Deserializer::from_slice(bytes);
    let parsed = StrictValue::deserialize(&mut de).and_then(|v| de.end().map(|()| v.0));
    parsed.map_err(|e| {
        let text = e.to_string();
        match text.strip_prefix(DUPLICATE) {
            Some(rest) => {
                let key = rest.split('`').nth(1).unwrap_or("").to_string();
                ApiError::unprocessable("duplicate-json-key", format!("{DUPLICATE}{rest}"))
                    .with_field(crate::log::error::excerpt(&key))
            }
            None => ApiError::bad_request(
                "malformed-json",
                format!("Failed to parse the request body as JSON: {text}"),
            ),
        }
    })
}

/// A JSON value whose objects have unique keys.
struct StrictValue(Value);

impl<'de> Deserialize<'de> for StrictValue {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(StrictVisitor).map(StrictValue)
    }
}

struct StrictVisitor;

impl<'de> Visitor<'de> for StrictVisitor {
    type Value = Value;

    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str("a JSON value")
    }
    fn visit_bool<E>(self, v: bool) -> Result<Value, E> {
        Ok(Value::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Value, E> {
        Ok(v.into())
    }
    fn visit_u64<E>(self, v: u64) -> Result<Value, E> {
        Ok(v.into())
    }
    fn visit_f64<E>(self, v: f64) -> Result<Value, E> {
        Ok(serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number))
    }
    fn visit_str<E>(self, v: &str) -> Result<Value, E> {
        Ok(Value::String(v.to_string()))
    }
    fn visit_string<E>(self, v: String) -> Result<Value, E> {
        Ok(Value::String(v))
    }
    fn visit_unit<E>(self) -> Result<Value, E> {
        Ok(Value::Null)
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Value, A::Error> {
        let mut items = Vec::new();
        while let Some(StrictValue(v)) = seq.next_element()? {
            items.push(v);
        }
        Ok(Value::Array(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Value, A::Error> {
        let mut m = serde_json::Map::new();
        while let Some(k) = map.next_key::<String>()? {
            let StrictValue(v) = map.next_value()?;
            if m.contains_key(&k) {
                return Err(A::Error::custom(format!(
                    "{DUPLICATE}`{}` in one object",
                    crate::log::error::excerpt(&k)
                )));
            }
            m.insert(k, v);
        }
        Ok(Value::Object(m))
    }
}

/// The path of the first string (or key) in `v` longer than [`MAX_TEXT_BYTES`].
fn overlong_text(v: &Value, at: &str) -> Option<String> {
    let join = |k: &str| crate::service::http::page::dotted(at, k);
    match v {
        Value::String(s) if s.len() > MAX_TEXT_BYTES => Some(at.to_string()),
        Value::Array(items) => items
            .iter()
            .enumerate()
            .find_map(|(i, x)| overlong_text(x, &format!("{at}[{i}]"))),
        Value::Object(m) => m.iter().find_map(|(k, x)| {
            if k.len() > MAX_TEXT_BYTES {
                Some(join(&crate::log::error::excerpt(k)))
            } else {
                overlong_text(x, &join(k))
            }
        }),
        _ => None,
    }
}

/// 422 `invalid-field` unless `value` holds something besides white space and is at most
/// [`MAX_NAME_CHARS`] characters (a blank name groups nothing and identifies no one).
pub fn check_name(field: &str, value: &str) -> Result<(), ApiError> {
    let problem = if value.trim().is_empty() {
        format!("`{field}` is blank")
    } else if value.chars().count() > MAX_NAME_CHARS {
        format!("`{field}` is over {MAX_NAME_CHARS} characters")
    } else {
        return Ok(());
    };
    Err(ApiError::unprocessable("invalid-field", problem).with_field(field))
}

#[derive(FromRequestParts)]
#[from_request(via(axum::extract::Path), rejection(ApiError))]
pub struct ApiPath<T>(pub T);

#[derive(FromRequestParts)]
#[from_request(via(axum::extract::Query), rejection(ApiError))]
pub struct ApiQuery<T>(pub T);

impl From<PathRejection> for ApiError {
    fn from(r: PathRejection) -> Self {
        ApiError::new(r.status(), "invalid-path", r.body_text())
    }
}

impl From<QueryRejection> for ApiError {
    fn from(r: QueryRejection) -> Self {
        ApiError::new(r.status(), "invalid-query", r.body_text())
    }
}

/// A work-order reference ([`WorkOrder`]: trimmed, present, at most
/// [`MAX_NAME_CHARS`] characters): 422 `work-order-required` when empty, saying what it is
/// needed for; `invalid-field` when too long.
pub fn work_order(raw: &str, needed_for: &str) -> Result<WorkOrder, ApiError> {
    if raw.trim().is_empty() {
        let e = ApiError::unprocessable(
            "work-order-required",
            format!("{needed_for} needs a work-order reference"),
        )
        .with_field("work_order");
        return Err(e);
    }
    WorkOrder::parse(raw).map_err(|e| {
        ApiError::unprocessable("invalid-field", format!("`work_order` {e}"))
            .with_field("work_order")
    })
}

/// An identifier from a request (a [`crate::store::Serial`], a [`crate::store::Registration`]),
/// else 422 `invalid-identifier` naming `what` and why.
pub fn identifier<T: std::str::FromStr<Err = IdError>>(
    what: &str,
    text: &str,
) -> Result<T, ApiError> {
    text.parse()
        .map_err(|e| ApiError::unprocessable("invalid-identifier", format!("{what} {e}")))
}

/// The earliest instant any date at the boundary may name: nothing this product handles
/// happened before it, and a year-0001 or year-9999 date would only drive date arithmetic
/// into its edges.
pub const EARLIEST_TIME: time::OffsetDateTime = time::macros::datetime!(2000-01-01 00:00 UTC);

/// How far past the server's clock a time given as "when it happened" may lie (clocks differ
/// a little; a change in the future would be in force already).
pub const CLOCK_SKEW: time::Duration = time::Duration::minutes(5);

/// When something happened, as a request gives it in `field`: an RFC 3339 time within
/// [2000-01-01, now + [`CLOCK_SKEW`]], else 422 `invalid-field` naming `field` and why; now
/// when the request gives none.
pub fn past_time_or_now(field: &str, text: Option<&str>) -> Result<Timestamp, ApiError> {
    let now = Timestamp::now();
    match text {
        Some(text) => time_field(field, text, now + CLOCK_SKEW),
        None => Ok(now),
    }
}

/// An RFC 3339 time from a request within [2000-01-01, `latest`], else 422 `invalid-field`
/// naming `field` and why.
pub fn time_field(field: &str, text: &str, latest: Timestamp) -> Result<Timestamp, ApiError> {
    let why = match Timestamp::parse(text) {
        Err(_) => format!(
            "`{field}` must be an RFC 3339 time, found `{}`",
            crate::log::error::excerpt(text)
        ),
        Ok(t) if t.time() < EARLIEST_TIME => format!("`{field}` {text} is before 2000-01-01"),
        Ok(t) if t > latest => format!("`{field}` {text} is after {latest}"),
        Ok(t) => return Ok(t),
    };
    Err(ApiError::unprocessable("invalid-field", why).with_field(field))
}

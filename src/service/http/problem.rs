//! RFC 9457 problem details: the one error type of the HTTP layer. Every error response —
//! handlers, extractors, middleware, fallbacks — is `application/problem+json` with a stable
//! `type` (`urn:recal:problem:<slug>`).

use crate::log::{Location, LogError, LogErrorKind};
use crate::store::StoreError;
use axum::http::{HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

pub const PROBLEM_JSON: &str = "application/problem+json";

/// A problem document.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Problem {
    /// Stable identifier of the problem kind, `urn:recal:problem:<slug>`.
    #[serde(rename = "type")]
    pub problem_type: String,
    pub title: String,
    pub status: u16,
    /// What is wrong, for a person.
    pub detail: String,
    /// For log errors: the 1-based line (text logs and binary headers).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub line: Option<u64>,
    /// For binary log errors: the 0-based record.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub record: Option<u64>,
    /// For binary log errors: the byte offset in the decoded stream.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub byte: Option<u64>,
    /// The column or field at fault.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub field: Option<String>,
}

/// An HTTP error: a problem plus optional `Retry-After`.
#[derive(Clone, Debug)]
pub struct ApiError {
    pub problem: Box<Problem>,
    pub retry_after_s: Option<u64>,
}

pub fn type_uri(slug: &str) -> String {
    format!("urn:recal:problem:{slug}")
}

impl ApiError {
    pub fn new(status: StatusCode, slug: &str, detail: impl Into<String>) -> Self {
        Self {
            problem: Box::new(Problem {
                problem_type: type_uri(slug),
                title: status.canonical_reason().unwrap_or("Error").to_string(),
                status: status.as_u16(),
                detail: detail.into(),
                line: None,
                record: None,
                byte: None,
                field: None,
            }),
            retry_after_s: None,
        }
    }

    pub fn not_found(what: impl Into<String>) -> Self {
        Self::new(StatusCode::NOT_FOUND, "not-found", what)
    }

    pub fn bad_request(slug: &str, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::BAD_REQUEST, slug, detail)
    }

    pub fn unprocessable(slug: &str, detail: impl Into<String>) -> Self {
        Self::new(StatusCode::UNPROCESSABLE_ENTITY, slug, detail)
    }

    pub fn conflict(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::CONFLICT, "conflict", detail)
    }

    pub fn internal(detail: impl Into<String>) -> Self {
        Self::new(StatusCode::INTERNAL_SERVER_ERROR, "internal", detail)
    }

    pub fn unavailable(slug: &str, detail: impl Into<String>, retry_after_s: u64) -> Self {
        let mut e = Self::new(StatusCode::SERVICE_UNAVAILABLE, slug, detail);
        e.retry_after_s = Some(retry_after_s);
        e
    }

    /// The same problem naming the request field at fault.
    pub fn with_field(mut self, field: impl Into<String>) -> Self {
        self.problem.field = Some(field.into());
        self
    }

    /// The generic problem for a bare status (middleware, fallbacks).
    pub fn for_status(status: StatusCode) -> Self {
        let (slug, detail) = match status {
            StatusCode::NOT_FOUND => ("not-found", "no such resource"),
            StatusCode::METHOD_NOT_ALLOWED => {
                ("method-not-allowed", "this route does not take that method")
            }
            StatusCode::PAYLOAD_TOO_LARGE => (
                "payload-too-large",
                "the request body is larger than the configured limit",
            ),
            StatusCode::REQUEST_TIMEOUT => (
                "timeout",
                "the request took longer than the configured timeout",
            ),
            StatusCode::UNSUPPORTED_MEDIA_TYPE => (
                "unsupported-media-type",
                "the request's media type is not accepted here",
            ),
            StatusCode::TOO_MANY_REQUESTS => ("rate-limited", "too many requests"),
            StatusCode::SERVICE_UNAVAILABLE => ("unavailable", "the service is overloaded"),
            s if s.is_client_error() => ("bad-request", "the request was refused"),
            _ => ("internal", "the server failed to answer the request"),
        };
        Self::new(status, slug, detail)
    }

    pub fn status(&self) -> StatusCode {
        StatusCode::from_u16(self.problem.status).unwrap_or(StatusCode::INTERNAL_SERVER_ERROR)
    }
}

/// The body sent when a problem document itself cannot be serialised (its `type` stable).
const UNSERIALISABLE_PROBLEM: &[u8] = br#"{"type":"urn:recal:problem:internal","title":"Internal Server Error","status":500,"detail":"the server failed to describe its error"}"#;

impl IntoResponse for ApiError {
    fn into_response(self) -> Response {
        let (status, body) = match serde_json::to_vec(&self.problem) {
            Ok(body) => (self.status(), body),
            Err(e) => {
                tracing::error!(error = %e, "problem document not serialisable");
                (
                    StatusCode::INTERNAL_SERVER_ERROR,
                    UNSERIALISABLE_PROBLEM.to_vec(),
                )
            }
        };
        let mut r = (status, body).into_response();
        r.headers_mut()
            .insert(header::CONTENT_TYPE, HeaderValue::from_static(PROBLEM_JSON));
        if let Some(s) = self.retry_after_s {
            if let Ok(v) = HeaderValue::from_str(&s.to_string()) {
                r.headers_mut().insert(header::RETRY_AFTER, v);
            }
        }
        r
    }
}

impl From<StoreError> for ApiError {
    fn from(e: StoreError) -> Self {
        match e {
            StoreError::NotFound(what) => ApiError::not_found(what),
            StoreError::Conflict(what) => ApiError::conflict(what),
            other => {
                tracing::error!(error = %other, "storage error");
                ApiError::internal("the calibration database failed; nothing was changed")
            }
        }
    }
}

/// A refused log: 400 with the line (or record and byte) and the field, or 413 for the
/// decoded-size cap.
impl From<LogError> for ApiError {
    fn from(e: LogError) -> Self {
        let (status, slug) = match e.kind {
            LogErrorKind::TooLarge => (
                StatusCode::PAYLOAD_TOO_LARGE,
                "payload-too-large".to_string(),
            ),
            LogErrorKind::TooLong => (StatusCode::PAYLOAD_TOO_LARGE, "log-too-long".to_string()),
            LogErrorKind::Io => (StatusCode::BAD_REQUEST, "upload-interrupted".to_string()),
            k => (StatusCode::BAD_REQUEST, format!("log-{}", k.slug())),
        };
        let mut a = ApiError::new(status, &slug, e.to_string());
        match e.location {
            Location::Line(l) => a.problem.line = Some(l),
            Location::Record { index, byte } => {
                a.problem.record = Some(index);
                a.problem.byte = Some(byte);
            }
        }
        a.problem.field = e.column;
        a
    }
}

/// The problem type of a flight the method cannot use (`rejected`).
pub fn calibration_problem_slug(e: &crate::nav::estimator::CalibrationError) -> &'static str {
    use crate::nav::estimator::CalibrationError as C;
    use crate::nav::rest::{End, RestError};
    match e {
        C::Rest(
            RestError::TooShort {
                end: End::Initial, ..
            }
            | RestError::NotAtRest {
                end: End::Initial, ..
            },
        ) => "no-initial-rest-window",
        C::Rest(
            RestError::TooShort {
                end: End::Final, ..
            }
            | RestError::NotAtRest {
                end: End::Final, ..
            },
        ) => "no-final-rest-window",
        C::Rest(RestError::GyroBeyondClass { .. }) => "gyro-beyond-class",
        C::Rest(RestError::NeverMoves { .. }) => "never-moves",
        C::Rest(RestError::TooShortLog { .. }) => "log-too-short",
        C::Align(_) => "alignment-impossible",
        C::Recorder(crate::nav::recorder::RecorderError::ZeroFilled { .. }) => {
            "zero-filled-samples"
        }
        C::Recorder(crate::nav::recorder::RecorderError::Stuck { .. }) => "stuck-sensor",
        C::Recorder(crate::nav::recorder::RecorderError::Dead { .. }) => "dead-sensor",
        C::Recorder(
            crate::nav::recorder::RecorderError::HoldTooLong { .. }
            | crate::nav::recorder::RecorderError::HoldUnbridgeable { .. },
        ) => "recorder-hold",
        C::Recorder(crate::nav::recorder::RecorderError::OutOfRange { .. }) => {
            "sensor-out-of-range"
        }
        C::Recorder(_) => "recorder-gap",
        C::GapInRest { .. } => "gap-in-rest-window",
        C::Singular { .. } => "singular-closing-system",
        C::IllConditioned { .. } => "ill-conditioned",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The body sent when a problem cannot be serialised is itself the problem an internal
    /// error is, so that a client reading `type` sees the same stable kind either way.
    #[test]
    fn the_fallback_body_is_the_internal_problem() {
        let fallback: Problem = serde_json::from_slice(UNSERIALISABLE_PROBLEM).unwrap();
        let internal = ApiError::internal("x").problem;
        assert_eq!(fallback.problem_type, internal.problem_type);
        assert_eq!(fallback.title, internal.title);
        assert_eq!(fallback.status, internal.status);
    }
}

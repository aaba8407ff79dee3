//! Dashboard sessions: the HttpOnly, SameSite=Strict cookie an API key buys at sign-in, the
//! caller it stands for while unexpired and its key active, and the CSRF token its
//! state-changing forms must send back.

use super::roles::Caller;
use super::tokens::sha256;
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use axum::http::StatusCode;
use axum_extra::extract::cookie::CookieJar;
use serde::Deserialize;
use subtle::ConstantTimeEq;

/// The dashboard's session cookie.
pub const SESSION_COOKIE: &str = "recal_session";

/// How long a dashboard session lasts [s].
pub const SESSION_TTL_S: i64 = 12 * 3600;

/// The caller of a dashboard session cookie, if valid, unexpired and its key still active.
pub async fn session_caller(s: &Shared, jar: &CookieJar) -> Result<Option<Caller>, ApiError> {
    let Some(token) = jar.get(SESSION_COOKIE) else {
        return Ok(None);
    };
    let hash = hex::encode(sha256(token.value()));
    let Some(session) = s.store.get_session(&hash).await? else {
        return Ok(None);
    };
    if session.expires_at <= crate::store::Timestamp::now() {
        return Ok(None);
    }
    Ok(s.keys
        .by_id(&session.key_id)
        .map(|k| k.caller(Some(session.csrf_token))))
}

#[derive(Debug, Deserialize)]
pub struct CsrfForm {
    #[serde(default)]
    pub csrf: String,
}

/// A state-changing form from a session must carry that session's CSRF token. (A caller with
/// a bearer key has no ambient credential to abuse, and with auth off there is no session.)
pub fn check_csrf(s: &Shared, c: &Caller, sent: &str) -> Result<(), ApiError> {
    match &c.csrf {
        Some(expected) if s.config.auth_enabled() => {
            if bool::from(expected.as_bytes().ct_eq(sent.as_bytes())) {
                Ok(())
            } else {
                Err(ApiError::new(
                    StatusCode::FORBIDDEN,
                    "csrf-failed",
                    "the form's CSRF token is missing or does not match this session; reload the page",
                ))
            }
        }
        _ => Ok(()),
    }
}

//! Dashboard sign-in and sign-out: an API key (viewer role and up) buys an HttpOnly,
//! SameSite=Strict session cookie; the session carries the CSRF token that the dashboard's
//! state-changing forms must send back.

use super::auth::{self, Caller, Role, SESSION_COOKIE, SESSION_TTL_S};
use super::dashboard;
use super::limits::{self, ClientAddr};
use super::problem::ApiError;
use super::state::Shared;
use axum::Form;
use axum::extract::{Extension, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{Html, IntoResponse, Redirect, Response};
use serde::Deserialize;
use subtle::ConstantTimeEq;

#[derive(Debug, Deserialize)]
pub struct SignInForm {
    pub api_key: String,
}

#[derive(Debug, Deserialize)]
pub struct CsrfForm {
    #[serde(default)]
    pub csrf: String,
}

fn sign_in_html(message: Option<&str>) -> Html<String> {
    let msg = message
        .map(|m| {
            format!(
                "<p role=\"alert\" class=\"badge\">{}</p>",
                dashboard::esc(m)
            )
        })
        .unwrap_or_default();
    dashboard::page(
        "Sign in",
        "../",
        None,
        &format!(
            "{msg}<form method=\"post\" action=\"sign-in\"><p><label for=\"api_key\">API key (viewer, maintenance or admin)</label><br><input id=\"api_key\" name=\"api_key\" type=\"password\" autocomplete=\"off\" size=\"72\" required></p><p><button type=\"submit\">Sign in</button></p></form>"
        ),
    )
}

/// The sign-in form (public).
pub async fn sign_in_page(State(s): State<Shared>) -> Response {
    if !s.config.auth_enabled() {
        return Redirect::to("../").into_response();
    }
    sign_in_html(None).into_response()
}

/// Checks the key and starts a session: `Set-Cookie` and a redirect to the fleet page.
pub async fn sign_in(
    State(s): State<Shared>,
    Extension(ClientAddr(addr)): Extension<ClientAddr>,
    Form(f): Form<SignInForm>,
) -> Result<Response, ApiError> {
    if !s.config.auth_enabled() {
        return Ok(Redirect::to("../").into_response());
    }
    // The form is a key check like a bearer token: the same wrong-key limit per address.
    if let Some(wait) = s.limits.locked_out(addr) {
        return Err(limits::locked_out(wait));
    }
    let key = auth::key_of_token(&s.keys, s.store.as_ref(), f.api_key.trim()).await?;
    let Some(key) = key.filter(|k| k.role.includes(Role::Viewer)) else {
        if let Some(wait) = s.limits.wrong_key(addr) {
            return Err(limits::locked_out(wait));
        }
        return Ok((
            StatusCode::UNAUTHORIZED,
            sign_in_html(Some(
                "That key is unknown, revoked, or a unit key (the dashboard needs viewer, maintenance or admin).",
            )),
        )
            .into_response());
    };
    let token = auth::random_hex32();
    let csrf = auth::random_hex32();
    let expires = time::OffsetDateTime::now_utc() + time::Duration::seconds(SESSION_TTL_S);
    let expires = expires
        .format(&time::format_description::well_known::Rfc3339)
        .map_err(|e| ApiError::internal(e.to_string()))?;
    s.store
        .create_session(&hex::encode(auth::sha256(&token)), &key.id, &csrf, &expires)
        .await?;
    let cookie = format!(
        "{SESSION_COOKIE}={token}; HttpOnly; SameSite=Strict; Path=/; Max-Age={SESSION_TTL_S}{}",
        if s.config.secure_cookies {
            "; Secure"
        } else {
            ""
        }
    );
    let mut r = Redirect::to("../").into_response();
    r.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_str(&cookie).map_err(|e| ApiError::internal(e.to_string()))?,
    );
    Ok(r)
}

/// Ends the session (its form carries the CSRF token) and clears the cookie.
pub async fn sign_out(
    State(s): State<Shared>,
    headers: HeaderMap,
    Form(f): Form<CsrfForm>,
) -> Result<Response, ApiError> {
    if let Some(c) = auth::session_caller(&s, &headers).await? {
        check_csrf(&s, &c, &f.csrf)?;
        if let Some(token) = auth::cookie(&headers, SESSION_COOKIE) {
            s.store
                .delete_session(&hex::encode(auth::sha256(token)))
                .await?;
        }
    }
    let mut r = Redirect::to("sign-in").into_response();
    r.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_static("recal_session=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0"),
    );
    Ok(r)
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

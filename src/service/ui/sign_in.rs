//! Dashboard sign-in and sign-out pages: an API key (viewer role and up) buys a session
//! ([`crate::service::access::sessions`]); sign-out ends it and clears the cookie.

use crate::service::access::key_ring::key_of_token;
use crate::service::access::roles::Role;
use crate::service::access::sessions::{
    CsrfForm, SESSION_COOKIE, SESSION_TTL_S, check_csrf, cookie, session_caller,
};
use crate::service::access::tokens::sha256;
use crate::service::http::limits::{self, ClientAddr};
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use axum::Form;
use axum::extract::{Extension, State};
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{Html, IntoResponse, Redirect, Response};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
pub struct SignInForm {
    pub api_key: String,
}

fn sign_in_html(message: Option<&str>) -> Html<String> {
    let msg = message
        .map(|m| {
            format!(
                "<p role=\"alert\" class=\"badge\">{}</p>",
                crate::service::ui::pages::esc(m)
            )
        })
        .unwrap_or_default();
    crate::service::ui::pages::page(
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
    let key = key_of_token(&s.keys, s.store.as_ref(), f.api_key.trim()).await?;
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
    let token = crate::secret::random_hex32();
    let csrf = crate::secret::random_hex32();
    let expires = time::OffsetDateTime::now_utc() + time::Duration::seconds(SESSION_TTL_S);
    let expires = expires
        .format(&time::format_description::well_known::Rfc3339)
        .map_err(|e| ApiError::internal(e.to_string()))?;
    s.store
        .create_session(&hex::encode(sha256(&token)), &key.id, &csrf, &expires)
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
    if let Some(c) = session_caller(&s, &headers).await? {
        check_csrf(&s, &c, &f.csrf)?;
        if let Some(token) = cookie(&headers, SESSION_COOKIE) {
            s.store.delete_session(&hex::encode(sha256(token))).await?;
        }
    }
    let mut r = Redirect::to("sign-in").into_response();
    r.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_static("recal_session=; HttpOnly; SameSite=Strict; Path=/; Max-Age=0"),
    );
    Ok(r)
}

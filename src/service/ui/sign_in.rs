//! Dashboard sign-in and sign-out pages: an API key (viewer role and up) buys a session
//! ([`crate::service::access::sessions`]); sign-out ends it and clears the cookie.

use crate::service::access::key_ring::key_of_token;
use crate::service::access::roles::Role;
use crate::service::access::sessions::{
    CsrfForm, SESSION_COOKIE, SESSION_TTL_S, check_csrf, session_caller,
};
use crate::service::access::tokens::sha256;
use crate::service::http::limits::{self, ClientAddr};
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::service::ui::layout::page;
use axum::Form;
use axum::extract::{Extension, State};
use axum::http::StatusCode;
use axum::response::{IntoResponse, Redirect, Response};
use axum_extra::extract::cookie::{Cookie, CookieJar, SameSite};
use maud::{Markup, html};
use serde::Deserialize;

#[derive(Debug, Deserialize)]
pub struct SignInForm {
    pub api_key: String,
}

fn sign_in_html(message: Option<&str>) -> Markup {
    let body = html! {
        @if let Some(m) = message {
            p role="alert" class="badge" { (m) }
        }
        form method="post" action="sign-in" {
            p {
                label for="api_key" { "API key (viewer, maintenance or admin)" }
                br;
                input #api_key name="api_key" type="password" autocomplete="off" size="72" required;
            }
            p { button type="submit" { "Sign in" } }
        }
    };
    page("Sign in", "../", None, body)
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
    jar: CookieJar,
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
    let expires = crate::store::Timestamp::now() + time::Duration::seconds(SESSION_TTL_S);
    s.store
        .create_session(&hex::encode(sha256(&token)), &key.id, &csrf, expires)
        .await?;
    let cookie = Cookie::build((SESSION_COOKIE, token))
        .http_only(true)
        .same_site(SameSite::Strict)
        .path("/")
        .max_age(time::Duration::seconds(SESSION_TTL_S))
        .secure(s.config.secure_cookies);
    Ok((jar.add(cookie), Redirect::to("../")).into_response())
}

/// Ends the session (its form carries the CSRF token) and clears the cookie.
pub async fn sign_out(
    State(s): State<Shared>,
    jar: CookieJar,
    Form(f): Form<CsrfForm>,
) -> Result<Response, ApiError> {
    if let Some(c) = session_caller(&s, &jar).await? {
        check_csrf(&s, &c, &f.csrf)?;
        if let Some(token) = jar.get(SESSION_COOKIE) {
            s.store
                .delete_session(&hex::encode(sha256(token.value())))
                .await?;
        }
    }
    let cleared = Cookie::build((SESSION_COOKIE, ""))
        .http_only(true)
        .same_site(SameSite::Strict)
        .path("/")
        .max_age(time::Duration::ZERO);
    Ok((jar.add(cleared), Redirect::to("sign-in")).into_response())
}

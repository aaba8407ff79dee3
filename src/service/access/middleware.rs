//! The middleware that authenticates every request (bearer key first; on dashboard pages the
//! session cookie) and enforces the route table; handlers receive the [`Caller`] it inserts.
//! It is a `route_layer`, so it sees the matched route.

use super::key_ring::{TokenHash, key_of_hash, key_of_token};
use super::roles::{Caller, Need, check};
use super::route_table::{is_always_open, is_ui, need_of, rule_of};
use super::sessions::session_caller;
use super::tokens::bearer;
use crate::service::http::limits::{self, Client, ClientAddr};
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use axum::extract::{MatchedPath, RawPathParams, Request, State};
use axum::http::{HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Redirect, Response};

fn unauthenticated(detail: &str) -> Response {
    let mut r = ApiError::new(StatusCode::UNAUTHORIZED, "unauthenticated", detail).into_response();
    r.headers_mut().insert(
        header::WWW_AUTHENTICATE,
        HeaderValue::from_static("Bearer realm=\"recal\""),
    );
    r
}

/// Authenticates the request and enforces [`super::route_table::POLICY`]; inserts the
/// [`Caller`].
pub async fn authorize(State(s): State<Shared>, req: Request, next: Next) -> Response {
    use axum::extract::FromRequestParts;
    let (mut parts, body) = req.into_parts();
    let matched = parts.extensions.get::<MatchedPath>().cloned();
    let route = matched.as_ref().map_or("", MatchedPath::as_str);
    let need = need_of(&parts.method, route);
    let power_up = parts.method == Method::GET && route == "/v1/units/{serial}/compensation";
    let rate_limited = !power_up || s.config.rate_limit_power_up;
    // Admission, the outer layer, decided the client's address; without it no limit below
    // would know whom it limits.
    let Some(ClientAddr(addr)) = parts.extensions.get::<ClientAddr>().copied() else {
        return ApiError::internal("the request passed no admission").into_response();
    };
    // A known route's methods are answered before any key is asked for: OPTIONS lists them,
    // another method is 405 with the same list.
    if let Some(rule) = rule_of(route) {
        if parts.method == Method::OPTIONS {
            return (
                StatusCode::NO_CONTENT,
                [(header::ALLOW, rule.allow.clone())],
            )
                .into_response();
        }
        if rule.need(&parts.method).is_none() {
            let mut e = ApiError::for_status(StatusCode::METHOD_NOT_ALLOWED).into_response();
            e.headers_mut().insert(header::ALLOW, rule.allow.clone());
            return e;
        }
    }
    if need == Need::Public {
        // Health and sign-in are never rate-limited: a load balancer or a person behind the
        // same address as an abuser still gets them (sign-in's key check has its own limit).
        if rate_limited && !is_always_open(route) {
            if let Err(wait) = s.limits.take(&Client::Address(addr)) {
                return limits::rate_limited(wait).into_response();
            }
        }
        return next.run(Request::from_parts(parts, body)).await;
    }
    let serial = RawPathParams::from_request_parts(&mut parts, &())
        .await
        .ok()
        .and_then(|p| {
            p.iter()
                .find(|(k, _)| *k == "serial")
                .map(|(_, v)| v.to_string())
        });
    let caller = if !s.config.auth_enabled() {
        Caller::operator(&parts.headers)
    } else {
        if let Some(wait) = s.limits.locked_out(addr) {
            return limits::locked_out(wait).into_response();
        }
        match authenticate(&s, &parts).await {
            Ok(Some(c)) => c,
            Ok(None) if is_ui(parts.uri.path()) && parts.method == Method::GET => {
                return Redirect::to("/ui/sign-in").into_response();
            }
            Ok(None) => {
                return unauthenticated(
                    "this route needs an API key: `Authorization: Bearer recal_…`",
                );
            }
            Err(e) => {
                // A wrong key is charged to the address: guessing is bounded, and a store
                // lookup per unknown token with it.
                if let Some(wait) = s.limits.wrong_key(addr) {
                    return limits::locked_out(wait).into_response();
                }
                return e.into_response();
            }
        }
    };
    if rate_limited {
        let client = caller
            .key_id
            .clone()
            .map_or(Client::Address(addr), Client::Key);
        if let Err(wait) = s.limits.take(&client) {
            return limits::rate_limited(wait).into_response();
        }
    }
    if let Err(e) = check(&caller, need, serial.as_deref()) {
        return e.into_response();
    }
    parts.extensions.insert(caller);
    next.run(Request::from_parts(parts, body)).await
}

/// Bearer key first; on dashboard pages, the session cookie.
async fn authenticate(
    s: &Shared,
    req: &axum::http::request::Parts,
) -> Result<Option<Caller>, ApiError> {
    if let Some(token) = bearer(&req.headers) {
        // Admission hashed the token already; a request that came another way hashes it here.
        let key = match req.extensions.get::<TokenHash>() {
            Some(&hash) => key_of_hash(&s.keys, s.store.as_ref(), hash).await?,
            None => key_of_token(&s.keys, s.store.as_ref(), token).await?,
        };
        return match key {
            Some(k) => Ok(Some(k.caller(None))),
            None => Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "unauthenticated",
                "the API key is unknown or revoked",
            )),
        };
    }
    if is_ui(req.uri.path()) {
        return session_caller(
            s,
            &axum_extra::extract::cookie::CookieJar::from_headers(&req.headers),
        )
        .await;
    }
    Ok(None)
}

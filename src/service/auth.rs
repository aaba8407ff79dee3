//! Access control (service.md "Access"): bearer API keys, roles, the route policy table, and
//! the middleware that authenticates every request and enforces the table.
//!
//! A token is `recal_` + 64 hex digits (256 random bits). Only its SHA-256 is stored; the
//! lookup is by that hash in an in-memory key ring (the power-up GET must stay fast), and the
//! stored hash is compared in constant time. Roles nest admin ⊃ maintenance ⊃ viewer; `unit`
//! stands apart and may only read its own compensation and upload its own logs. A unit key
//! asking for another unit's data gets the same 404 as for a unit that does not exist.

use super::limits::{Client, ClientAddr};
use super::problem::ApiError;
use super::state::Shared;
use crate::store::{ApiKey, Store, StoreResult, now_rfc3339};
use axum::extract::{MatchedPath, RawPathParams, Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Redirect, Response};
use rand::RngCore;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::sync::RwLock;
use subtle::ConstantTimeEq;

/// Every token starts with this, so that a leaked one is recognisable (secret scanners).
pub const TOKEN_PREFIX: &str = "recal_";
/// The dashboard's session cookie.
pub const SESSION_COOKIE: &str = "recal_session";
/// How long a dashboard session lasts [s].
pub const SESSION_TTL_S: i64 = 12 * 3600;

/// A role (service.md route table).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    Admin,
    Maintenance,
    Viewer,
    /// Bound to one serial: reads its own compensation, uploads its own logs.
    Unit,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Admin, Role::Maintenance, Role::Viewer, Role::Unit];

    pub fn parse(s: &str) -> Option<Role> {
        match s {
            "admin" => Some(Role::Admin),
            "maintenance" => Some(Role::Maintenance),
            "viewer" => Some(Role::Viewer),
            "unit" => Some(Role::Unit),
            _ => None,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            Role::Admin => "admin",
            Role::Maintenance => "maintenance",
            Role::Viewer => "viewer",
            Role::Unit => "unit",
        }
    }

    /// Roles nest: admin ⊃ maintenance ⊃ viewer; `unit` includes only itself.
    pub fn includes(self, need: Role) -> bool {
        let rank = |r: Role| match r {
            Role::Viewer => 1,
            Role::Maintenance => 2,
            Role::Admin => 3,
            Role::Unit => 0,
        };
        if self == Role::Unit || need == Role::Unit {
            return self == need;
        }
        rank(self) >= rank(need)
    }
}

/// Who is calling, as the middleware established it; handlers take it as an extractor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Caller {
    /// Recorded as the "who" of the audit trail (the key's name).
    pub name: String,
    pub role: Role,
    /// `None` with auth off.
    pub key_id: Option<String>,
    /// For a `unit` key: its serial.
    pub unit_serial: Option<String>,
    /// For a dashboard session: the CSRF token its forms must carry.
    pub csrf: Option<String>,
}

impl Caller {
    /// With auth off every caller is an admin, named by the optional `X-Recal-Operator` header
    /// (so that second-person approval can still be exercised in a demo).
    fn operator(headers: &HeaderMap) -> Caller {
        let name = headers
            .get("x-recal-operator")
            .and_then(|v| v.to_str().ok())
            .filter(|v| !v.is_empty() && v.len() <= 128)
            .unwrap_or("operator")
            .to_string();
        Caller {
            name,
            role: Role::Admin,
            key_id: None,
            unit_serial: None,
            csrf: None,
        }
    }

    fn of_key(k: &KeyInfo, csrf: Option<String>) -> Caller {
        Caller {
            name: k.name.clone(),
            role: k.role,
            key_id: Some(k.id.clone()),
            unit_serial: k.unit_serial.clone(),
            csrf,
        }
    }

    pub fn may(&self, need: Role) -> bool {
        self.role.includes(need)
    }

    /// Who this is to the four-eyes rule: the key id, never the free-text name (two keys may
    /// share a name); with auth off the operator named by `X-Recal-Operator`, which is then
    /// all that rule rests on (the start banner says so).
    pub fn identity(&self) -> String {
        match &self.key_id {
            Some(id) => format!("key:{id}"),
            None => format!("operator:{}", self.name),
        }
    }
}

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _state: &S,
    ) -> Result<Self, Self::Rejection> {
        parts
            .extensions
            .get::<Caller>()
            .cloned()
            .ok_or_else(|| ApiError::internal("the route has no access rule (no caller)"))
    }
}

/// A fresh token: the prefix and 256 random bits from the OS.
pub fn new_token() -> String {
    format!("{TOKEN_PREFIX}{}", random_hex32())
}

/// `N` random bytes from the OS (tokens, CSRF tokens, signing seeds).
pub fn random_bytes<const N: usize>() -> [u8; N] {
    let mut b = [0u8; N];
    rand::rngs::OsRng.fill_bytes(&mut b);
    b
}

/// 32 random bytes from the OS, hex.
pub fn random_hex32() -> String {
    hex::encode(random_bytes::<32>())
}

/// Does `s` have the shape of a token (so that `RECAL_ADMIN_TOKEN` is checked before use)?
pub fn is_token(s: &str) -> bool {
    s.strip_prefix(TOKEN_PREFIX).is_some_and(|h| {
        h.len() == 64
            && h.bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    })
}

pub fn sha256(s: &str) -> [u8; 32] {
    Sha256::digest(s.as_bytes()).into()
}

/// A key as the ring holds it.
#[derive(Clone, Debug)]
pub struct KeyInfo {
    pub id: String,
    pub hash: [u8; 32],
    pub role: Role,
    pub unit_serial: Option<String>,
    pub name: String,
}

impl KeyInfo {
    fn of(k: &ApiKey) -> Option<KeyInfo> {
        let mut hash = [0u8; 32];
        hex::decode_to_slice(&k.token_sha256, &mut hash).ok()?;
        Some(KeyInfo {
            id: k.id.clone(),
            hash,
            role: Role::parse(&k.role)?,
            unit_serial: k.unit_serial.clone(),
            name: k.name.clone(),
        })
    }
}

/// The active keys in memory, by token hash. Keys made by `recal keys create` while the
/// service runs are found in the database on first use and then kept here.
#[derive(Default)]
pub struct KeyRing {
    by_hash: RwLock<HashMap<[u8; 32], KeyInfo>>,
}

impl KeyRing {
    pub fn load(keys: &[ApiKey]) -> KeyRing {
        let ring = KeyRing::default();
        for k in keys.iter().filter(|k| k.revoked_at.is_none()) {
            ring.insert(k);
        }
        ring
    }

    pub fn insert(&self, k: &ApiKey) {
        if let Some(info) = KeyInfo::of(k) {
            if let Ok(mut m) = self.by_hash.write() {
                m.insert(info.hash, info);
            }
        }
    }

    pub fn remove(&self, id: &str) {
        if let Ok(mut m) = self.by_hash.write() {
            m.retain(|_, k| k.id != id);
        }
    }

    pub fn by_id(&self, id: &str) -> Option<KeyInfo> {
        let m = self.by_hash.read().ok()?;
        m.values().find(|k| k.id == id).cloned()
    }

    /// The key of `token`, if active. The map is keyed by the token's SHA-256 (which leaks
    /// nothing usable about a token through timing); the stored hash is then compared in
    /// constant time all the same.
    fn lookup(&self, hash: &[u8; 32]) -> Option<KeyInfo> {
        let m = self.by_hash.read().ok()?;
        let k = m.get(hash)?;
        bool::from(k.hash.ct_eq(hash)).then(|| k.clone())
    }
}

/// Finds the active key of a token: the ring first, then the database (keys made offline).
pub async fn key_of_token(
    ring: &KeyRing,
    store: &dyn Store,
    token: &str,
) -> StoreResult<Option<KeyInfo>> {
    if !is_token(token) {
        return Ok(None);
    }
    let hash = sha256(token);
    if let Some(k) = ring.lookup(&hash) {
        return Ok(Some(k));
    }
    let Some(k) = store.find_key(&hex::encode(hash)).await? else {
        return Ok(None);
    };
    if k.revoked_at.is_some() {
        return Ok(None);
    }
    ring.insert(&k);
    Ok(ring.lookup(&hash))
}

/// A new key record for `token` (its hash, prefix and a fresh id).
pub fn new_key(
    token: &str,
    role: Role,
    unit_serial: Option<String>,
    name: &str,
    by: &str,
) -> ApiKey {
    ApiKey {
        id: format!("key_{}", hex::encode(random_bytes::<6>())),
        token_sha256: hex::encode(sha256(token)),
        token_prefix: token.chars().take(TOKEN_PREFIX.len() + 6).collect(),
        role: role.as_str().into(),
        unit_serial,
        name: name.into(),
        created_by: by.into(),
        created_at: now_rfc3339(),
        revoked_at: None,
        revoked_by: None,
    }
}

/// What a route needs (service.md route table).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Need {
    Public,
    /// This role or one that includes it.
    Role(Role),
    /// This role, or a `unit` key of the route's `{serial}`.
    RoleOrOwnUnit(Role),
}

/// The route table: (method, route template, need). Anything not listed needs admin (fail
/// closed); a test checks that every route of the OpenAPI document and the dashboard is listed.
pub const POLICY: &[(&str, &str, Need)] = {
    const ADMIN: Need = Need::Role(Role::Admin);
    const MAINTENANCE: Need = Need::Role(Role::Maintenance);
    const VIEWER: Need = Need::Role(Role::Viewer);
    const PUBLIC: Need = Need::Public;
    &[
        ("POST", "/v1/aircraft", ADMIN),
        ("GET", "/v1/aircraft", VIEWER),
        ("GET", "/v1/aircraft/{registration}", VIEWER),
        ("POST", "/v1/units", ADMIN),
        ("GET", "/v1/units", VIEWER),
        ("GET", "/v1/units/{serial}", VIEWER),
        ("PUT", "/v1/units/{serial}/installation", MAINTENANCE),
        ("POST", "/v1/units/{serial}/events", MAINTENANCE),
        (
            "POST",
            "/v1/units/{serial}/flights",
            Need::RoleOrOwnUnit(Role::Maintenance),
        ),
        ("GET", "/v1/units/{serial}/flights", VIEWER),
        ("GET", "/v1/flights/{id}", VIEWER),
        (
            "GET",
            "/v1/units/{serial}/compensation",
            Need::RoleOrOwnUnit(Role::Viewer),
        ),
        ("GET", "/v1/units/{serial}/compensation/history", VIEWER),
        ("GET", "/v1/units/{serial}/compensation/{version}", VIEWER),
        ("POST", "/v1/units/{serial}/compensation", MAINTENANCE),
        (
            "POST",
            "/v1/units/{serial}/compensation/{version}/publish",
            MAINTENANCE,
        ),
        (
            "POST",
            "/v1/units/{serial}/compensation/{version}/approve",
            MAINTENANCE,
        ),
        (
            "POST",
            "/v1/units/{serial}/compensation/{version}/revoke",
            MAINTENANCE,
        ),
        ("GET", "/v1/units/{serial}/trend", VIEWER),
        ("GET", "/v1/units/{serial}/audit", VIEWER),
        ("GET", "/v1/fleet/trends", VIEWER),
        ("GET", "/v1/fleet/alerts", VIEWER),
        ("GET", "/v1/audit", ADMIN),
        ("POST", "/v1/keys", ADMIN),
        ("GET", "/v1/keys", ADMIN),
        ("GET", "/v1/keys/{id}", ADMIN),
        ("DELETE", "/v1/keys/{id}", ADMIN),
        ("GET", "/v1/signing-key", PUBLIC),
        ("GET", "/openapi.json", PUBLIC),
        ("GET", "/healthz", PUBLIC),
        ("GET", "/readyz", PUBLIC),
        ("GET", "/metrics", PUBLIC),
        ("GET", "/", VIEWER),
        ("GET", "/ui/units/{serial}", VIEWER),
        ("GET", "/ui/flights/{id}", VIEWER),
        (
            "POST",
            "/ui/units/{serial}/compensation/{version}/publish",
            MAINTENANCE,
        ),
        (
            "POST",
            "/ui/units/{serial}/compensation/{version}/approve",
            MAINTENANCE,
        ),
        ("GET", "/ui/sign-in", PUBLIC),
        ("POST", "/ui/sign-in", PUBLIC),
        ("POST", "/ui/sign-out", PUBLIC),
    ]
};

/// The need of a route; `/docs` and everything under it is public.
pub fn need_of(method: &Method, route: &str) -> Need {
    if route == "/docs" || route.starts_with("/docs/") {
        return Need::Public;
    }
    // HEAD is a GET without its body: the same rule.
    let m = if method == Method::HEAD {
        "GET"
    } else {
        method.as_str()
    };
    match POLICY.iter().find(|(pm, r, _)| *pm == m && *r == route) {
        Some((_, _, n)) => *n,
        // A known route asked with a method it does not have: `authorize` answers it (204 to
        // OPTIONS, else 405) with `Allow` — never an auth error.
        None if POLICY.iter().any(|(_, r, _)| *r == route) => Need::Public,
        None => Need::Role(Role::Admin),
    }
}

/// The methods `route` answers, for `Allow` (HEAD wherever GET, OPTIONS everywhere).
pub fn allowed_methods(route: &str) -> String {
    let mut methods: Vec<&str> = POLICY
        .iter()
        .filter(|(_, r, _)| *r == route)
        .map(|(m, _, _)| *m)
        .collect();
    if methods.contains(&"GET") {
        methods.push("HEAD");
    }
    methods.push("OPTIONS");
    methods.join(", ")
}

/// Is this a dashboard page (where a session cookie is accepted)?
pub fn is_ui(path: &str) -> bool {
    path == "/" || path.starts_with("/ui/")
}

fn unauthenticated(detail: &str) -> Response {
    let mut r = ApiError::new(StatusCode::UNAUTHORIZED, "unauthenticated", detail).into_response();
    r.headers_mut().insert(
        header::WWW_AUTHENTICATE,
        HeaderValue::from_static("Bearer realm=\"recal\""),
    );
    r
}

fn bearer(headers: &HeaderMap) -> Option<&str> {
    let v = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = v.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

/// The value of cookie `name`.
pub fn cookie<'a>(headers: &'a HeaderMap, name: &str) -> Option<&'a str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|kv| kv.trim().split_once('='))
        .find(|(k, _)| *k == name)
        .map(|(_, v)| v)
}

/// The caller of a dashboard session cookie, if valid, unexpired and its key still active.
pub async fn session_caller(s: &Shared, headers: &HeaderMap) -> Result<Option<Caller>, ApiError> {
    let Some(token) = cookie(headers, SESSION_COOKIE) else {
        return Ok(None);
    };
    let hash = hex::encode(sha256(token));
    let Some(session) = s.store.get_session(&hash).await? else {
        return Ok(None);
    };
    let rfc3339 = &time::format_description::well_known::Rfc3339;
    let expired = time::OffsetDateTime::parse(&session.expires_at, rfc3339)
        .map_or(true, |t| t <= time::OffsetDateTime::now_utc());
    if expired {
        return Ok(None);
    }
    Ok(s.keys
        .by_id(&session.key_id)
        .map(|k| Caller::of_key(&k, Some(session.csrf_token))))
}

/// The same answer as for a unit that does not exist (routes::unit_or_404).
pub fn no_such_unit(serial: &str) -> ApiError {
    ApiError::not_found(format!("no unit with serial `{serial}`"))
}

/// Authenticates the request and enforces [`POLICY`]; inserts the [`Caller`].
pub async fn authorize(State(s): State<Shared>, req: Request, next: Next) -> Response {
    use axum::extract::FromRequestParts;
    let (mut parts, body) = req.into_parts();
    let route = parts
        .extensions
        .get::<MatchedPath>()
        .map(|m| m.as_str().to_string())
        .unwrap_or_default();
    let need = need_of(&parts.method, &route);
    let power_up = parts.method == Method::GET && route == "/v1/units/{serial}/compensation";
    let rate_limited = !power_up || s.config.rate_limit_power_up;
    // Admission, the outer layer, decided the client's address; without it no limit below
    // would know whom it limits.
    let Some(ClientAddr(addr)) = parts.extensions.get::<ClientAddr>().copied() else {
        return ApiError::internal("the request passed no admission").into_response();
    };
    // A known route's methods are answered before any key is asked for: OPTIONS lists them,
    // another method is 405 with the same list.
    if POLICY.iter().any(|(_, r, _)| *r == route) {
        let allow = HeaderValue::from_str(&allowed_methods(&route))
            .unwrap_or(HeaderValue::from_static("OPTIONS"));
        let m = if parts.method == Method::HEAD {
            Method::GET
        } else {
            parts.method.clone()
        };
        if parts.method == Method::OPTIONS {
            return (StatusCode::NO_CONTENT, [(header::ALLOW, allow)]).into_response();
        }
        if !POLICY
            .iter()
            .any(|(pm, r, _)| *r == route && *pm == m.as_str())
        {
            let mut e = ApiError::for_status(StatusCode::METHOD_NOT_ALLOWED).into_response();
            e.headers_mut().insert(header::ALLOW, allow);
            return e;
        }
    }
    if need == Need::Public {
        // Health and sign-in are never rate-limited: a load balancer or a person behind the
        // same address as an abuser still gets them (sign-in's key check has its own limit).
        if rate_limited && !is_always_open(&route) {
            if let Err(wait) = s.limits.take(&Client::Address(addr)) {
                return super::limits::rate_limited(wait).into_response();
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
            return super::limits::locked_out(wait).into_response();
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
                    return super::limits::locked_out(wait).into_response();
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
            return super::limits::rate_limited(wait).into_response();
        }
    }
    if let Err(e) = check(&caller, need, serial.as_deref()) {
        return e.into_response();
    }
    parts.extensions.insert(caller);
    next.run(Request::from_parts(parts, body)).await
}

/// Public routes that no rate limit may close: health, and the sign-in page.
fn is_always_open(route: &str) -> bool {
    matches!(route, "/healthz" | "/readyz" | "/ui/sign-in")
}

/// The id of the active key a request's bearer token names, from the ring alone (admission
/// counts a request against its key before authentication; unknown tokens count against
/// the address).
pub fn known_key_id(ring: &KeyRing, headers: &HeaderMap) -> Option<String> {
    let token = bearer(headers)?;
    if !is_token(token) {
        return None;
    }
    ring.lookup(&sha256(token)).map(|k| k.id)
}

/// Bearer key first; on dashboard pages, the session cookie.
async fn authenticate(
    s: &Shared,
    req: &axum::http::request::Parts,
) -> Result<Option<Caller>, ApiError> {
    if let Some(token) = bearer(&req.headers) {
        let key = key_of_token(&s.keys, s.store.as_ref(), token).await?;
        return match key {
            Some(k) => Ok(Some(Caller::of_key(&k, None))),
            None => Err(ApiError::new(
                StatusCode::UNAUTHORIZED,
                "unauthenticated",
                "the API key is unknown or revoked",
            )),
        };
    }
    if is_ui(req.uri.path()) {
        return session_caller(s, &req.headers).await;
    }
    Ok(None)
}

/// The route table's cell for this caller.
pub fn check(caller: &Caller, need: Need, serial: Option<&str>) -> Result<(), ApiError> {
    let forbidden = |role: Role| {
        ApiError::new(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!(
                "this route needs the {} role; the key has {}",
                role.as_str(),
                caller.role.as_str()
            ),
        )
    };
    match need {
        Need::Public => Ok(()),
        Need::Role(r) if caller.may(r) => Ok(()),
        Need::Role(r) => Err(forbidden(r)),
        Need::RoleOrOwnUnit(_) if caller.role == Role::Unit => {
            match (serial, caller.unit_serial.as_deref()) {
                (Some(asked), Some(own)) if asked == own => Ok(()),
                (Some(asked), _) => Err(no_such_unit(asked)),
                (None, _) => Err(forbidden(Role::Viewer)),
            }
        }
        Need::RoleOrOwnUnit(r) if caller.may(r) => Ok(()),
        Need::RoleOrOwnUnit(r) => Err(forbidden(r)),
    }
}

/// First start with auth on and no keys at all: creates the admin key of `RECAL_ADMIN_TOKEN`,
/// or of a fresh token, and returns the fresh token (to print once).
pub async fn bootstrap_admin(
    store: &dyn Store,
    given: Option<&str>,
) -> anyhow::Result<Option<String>> {
    if !store.list_keys().await?.is_empty() {
        return Ok(None);
    }
    let (token, fresh) = match given {
        Some(t) if is_token(t) => (t.to_string(), false),
        Some(_) => anyhow::bail!(
            "RECAL_ADMIN_TOKEN must be `{TOKEN_PREFIX}` followed by 64 lowercase hex digits"
        ),
        None => (new_token(), true),
    };
    let key = new_key(&token, Role::Admin, None, "admin", "recal (first start)");
    store.create_key(&key).await?;
    Ok(fresh.then_some(token))
}

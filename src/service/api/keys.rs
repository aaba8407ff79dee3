//! API key routes (admin): create (the token is shown once), list, read, revoke.

use crate::service::access::key_ring::new_key;
use crate::service::access::roles::{Caller, Role};
use crate::service::access::tokens::new_token;
use crate::service::http::extract::{ApiJson, ApiPath};
use crate::service::http::page::{Listing, Page, PageQuery};
use crate::service::http::problem::{ApiError, Problem};
use crate::service::state::Shared;
use crate::service::wire::{CreatedKeyJson, KeyJson, NewKeyJson};
use crate::store::{ApiKey, Store, StoreError};
use axum::Json;
use axum::extract::State;
use axum::http::StatusCode;
use axum::response::Response;

/// The longest name a key may carry [characters] (the person or unit it is for).
pub const MAX_KEY_NAME_CHARS: usize = 128;

/// Checks a key request and makes the key (with its fresh token), not yet stored.
pub async fn make_key(
    store: &dyn Store,
    role: &str,
    unit_serial: Option<String>,
    name: &str,
    by: &str,
) -> Result<(String, ApiKey), ApiError> {
    let Some(role) = Role::parse(role) else {
        return Err(ApiError::unprocessable(
            "invalid-field",
            format!(
                "role must be admin, maintenance, viewer or unit, found `{}`",
                crate::log::error::excerpt(role)
            ),
        ));
    };
    let name = name.trim();
    if name.is_empty() || name.chars().count() > MAX_KEY_NAME_CHARS {
        return Err(ApiError::unprocessable(
            "invalid-field",
            "name (whose key it is) must be 1–128 characters",
        ));
    }
    let bound = match (role, &unit_serial) {
        (Role::Unit, Some(serial)) => {
            let Some(unit) = store.get_unit(serial).await? else {
                let e = ApiError::unprocessable(
                    "unknown-unit",
                    format!("no unit with serial `{serial}` to bind the key to"),
                )
                .with_field("unit_serial");
                return Err(e);
            };
            Some(unit.serial)
        }
        (Role::Unit, None) => {
            return Err(ApiError::unprocessable(
                "invalid-field",
                "a unit key needs unit_serial",
            ));
        }
        (_, Some(_)) => {
            return Err(ApiError::unprocessable(
                "invalid-field",
                "only a unit key is bound to a unit_serial",
            ));
        }
        (_, None) => None,
    };
    let token = new_token();
    let key = new_key(&token, role, bound, name, by);
    Ok((token, key))
}

/// Create an API key. Its token is in this answer only; only its SHA-256 is kept.
#[utoipa::path(post, path = "/v1/keys", tag = "access", request_body = NewKeyJson,
    responses((status = 201, body = CreatedKeyJson), (status = 400, body = Problem), (status = 415, body = Problem),
              (status = 422, body = Problem)))]
pub async fn create_key(
    State(s): State<Shared>,
    c: Caller,
    ApiJson(r): ApiJson<NewKeyJson>,
) -> Result<crate::service::api::common::Created<CreatedKeyJson>, ApiError> {
    let (token, key) = make_key(s.store.as_ref(), &r.role, r.unit_serial, &r.name, &c.name).await?;
    s.store.create_key(&key).await?;
    s.keys.insert(&key);
    let at = format!("/v1/keys/{}", key.id);
    Ok(crate::service::api::common::created(
        &at,
        CreatedKeyJson {
            token,
            key: key.into(),
        },
    ))
}

/// One active API key (never its token). A revoked key is gone (`410 key-revoked`, naming when
/// and by whom): the `DELETE` took it away; the key list and the audit trail keep its history.
#[utoipa::path(get, path = "/v1/keys/{id}", tag = "access", params(("id" = String, Path)),
    responses((status = 200, description = "The key", body = KeyJson), (status = 404, body = Problem),
              (status = 410, description = "The key was revoked (`key-revoked`)", body = Problem)))]
pub async fn get_key(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<KeyJson>, ApiError> {
    let k = s.store.get_key(&id).await?.ok_or_else(|| {
        ApiError::not_found(format!("no key `{}`", crate::log::error::excerpt(&id)))
    })?;
    if let Some(at) = &k.revoked_at {
        return Err(ApiError::new(
            StatusCode::GONE,
            "key-revoked",
            format!(
                "key `{id}` was revoked at {at} by {}",
                k.revoked_by.as_deref().unwrap_or("an admin")
            ),
        ));
    }
    Ok(Json(k.into()))
}

/// List API keys by creation (never their tokens; paginated, CSV by `Accept`).
#[utoipa::path(get, path = "/v1/keys", tag = "access", params(PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<KeyJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem)))]
pub async fn list_keys(
    State(s): State<Shared>,
    _c: Caller,
    list: Listing,
) -> Result<Response, ApiError> {
    let req = list.request::<(crate::store::Timestamp, String)>("keys")?;
    let rows = s
        .store
        .list_keys_page(req.after.clone(), req.fetch())
        .await?;
    Ok(list.respond(req.page(rows, |k| (k.created_at, k.id.clone()), KeyJson::from)?))
}

/// Revoke an API key: it stops working at once, its dashboard sessions end. The last active
/// admin key cannot be revoked (nobody could make keys any more), nor can a key revoke itself
/// (the caller would lock itself out mid-work: revoke it with another admin key).
#[utoipa::path(delete, path = "/v1/keys/{id}", tag = "access", params(("id" = String, Path)),
    responses((status = 200, body = KeyJson), (status = 404, body = Problem), (status = 409, body = Problem)))]
pub async fn revoke_key(
    State(s): State<Shared>,
    c: Caller,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<KeyJson>, ApiError> {
    if c.key_id.as_deref() == Some(id.as_str()) {
        return Err(ApiError::conflict(
            "a key cannot revoke itself: revoke it with another admin key",
        ));
    }
    let k = s
        .store
        .revoke_key(&id, &c.name)
        .await
        .map_err(|e| match e {
            StoreError::NotFound(m) => ApiError::not_found(m),
            e => e.into(),
        })?;
    s.keys.remove(&id);
    Ok(Json(k.into()))
}

/// The routes of API keys, with their OpenAPI operations.
pub fn router() -> utoipa_axum::router::OpenApiRouter<Shared> {
    utoipa_axum::router::OpenApiRouter::new()
        .routes(utoipa_axum::routes!(create_key, list_keys))
        .routes(utoipa_axum::routes!(get_key, revoke_key))
}

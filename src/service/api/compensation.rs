//! Compensation routes (service.md): propose, publish (or ask for approval), approve, revoke,
//! history, and the power-up read every unit makes at start-up.

use crate::service::access::roles::Caller;
use crate::service::api::common::{Created, created, unit_or_404, version_or_404};
use crate::service::api::flights::flight_json;
use crate::service::compensation::cache::CachedSet;
use crate::service::compensation::policy;
use crate::service::compensation::policy::check_bounds;
use crate::service::http::extract::{ApiJson, ApiPath};
use crate::service::http::page::{Listing, Page, PageQuery};
use crate::service::http::problem::{ApiError, Problem};
use crate::service::state::Shared;
use crate::service::wire::*;
use crate::store::{FlightStatus, SetSource};
use crate::store::{HistoryScope, NewCompensation};
use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};

/// Propose a compensation set from a flight's estimate or explicit values.
#[utoipa::path(post, path = "/v1/units/{serial}/compensation", tag = "compensation", params(("serial" = String, Path)),
    request_body = ProposeRequest,
    responses((status = 201, body = CompensationJson), (status = 400, body = Problem), (status = 404, body = Problem),
              (status = 409, body = Problem), (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn propose(
    State(s): State<Shared>,
    c: Caller,
    ApiPath(serial): ApiPath<String>,
    ApiJson(r): ApiJson<ProposeRequest>,
) -> Result<Created<CompensationJson>, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let (g, a, source, method, flight) = match (r.from_flight_id, r.values) {
        (Some(id), None) => {
            let f = s
                .store
                .get_flight(&id)
                .await?
                .filter(|f| f.unit_serial == *serial)
                .ok_or_else(|| {
                    ApiError::not_found(format!("no flight `{id}` of unit `{serial}`"))
                })?;
            if f.status != FlightStatus::Done {
                return Err(ApiError::conflict(format!(
                    "flight `{id}` is {}, not done: it has no estimate",
                    f.status
                )));
            }
            let e = flight_json(&s, f)
                .await?
                .estimate
                .ok_or_else(|| ApiError::internal("done flight without estimate"))?;
            let g = e.gyro_drift_deg_h;
            (
                [g.x, g.y, g.z],
                [e.accel_bias_ug.x, 0.0, e.accel_bias_ug.z],
                SetSource::Flight,
                e.variant,
                Some(id),
            )
        }
        (None, Some(v)) => {
            let g = v.gyro_drift_deg_h;
            let a = v.accel_bias_ug;
            (
                [g.x, g.y, g.z],
                [a.x, a.y, a.z],
                SetSource::Explicit,
                SetSource::Explicit.as_str().to_string(),
                None,
            )
        }
        _ => {
            return Err(ApiError::unprocessable(
                "invalid-field",
                "give exactly one of from_flight_id and values",
            ));
        }
    };
    check_bounds(&u, &g, &a)?;
    let set = s
        .store
        .propose_compensation(&NewCompensation {
            unit_id: u.id,
            gyro_deg_h: g,
            accel_ug: a,
            source,
            method,
            source_flight_id: flight,
            proposed_by: c.name,
            note: r.note,
        })
        .await?;
    Ok(created(&compensation_path(&set), (&set).into()))
}

/// Where a compensation version is read.
pub fn compensation_path(set: &crate::store::CompensationSet) -> String {
    format!("/v1/units/{}/compensation/{}", set.unit_serial, set.version)
}

/// One compensation version of a unit, whatever its status.
#[utoipa::path(get, path = "/v1/units/{serial}/compensation/{version}", tag = "compensation",
    params(("serial" = String, Path), ("version" = i64, Path, minimum = 1)),
    responses((status = 200, description = "The set", body = CompensationJson), (status = 404, body = Problem)))]
pub async fn get_compensation(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
) -> Result<Json<CompensationJson>, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let set = version_or_404(&s, &u, version).await?;
    Ok(Json((&set).into()))
}

/// Publish a proposed set (work-order reference required). A change from the published set
/// above the approval bound is not published yet: it waits for a second person (`202`).
#[utoipa::path(post, path = "/v1/units/{serial}/compensation/{version}/publish", tag = "compensation",
    params(("serial" = String, Path), ("version" = i64, Path)), request_body = PublishRequest,
    responses((status = 200, description = "Published", body = CompensationJson),
              (status = 202, description = "Above the approval bound: waiting for a second person", body = CompensationJson),
              (status = 400, body = Problem), (status = 404, body = Problem),
              (status = 409, body = Problem), (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn publish(
    State(s): State<Shared>,
    c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
    ApiJson(r): ApiJson<PublishRequest>,
) -> Result<(StatusCode, Json<CompensationJson>), ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let work_order = crate::service::http::extract::work_order(&r.work_order, "publishing")?;
    Ok(
        match policy::request_publish(&s, &u, version, &c, &work_order).await? {
            policy::Outcome::Published(set) => (StatusCode::OK, Json((&set).into())),
            policy::Outcome::AwaitingApproval(set) => (StatusCode::ACCEPTED, Json((&set).into())),
        },
    )
}

/// Approve a publish request that waits for a second person: publishes the set. The approver
/// must be another person than the requester.
#[utoipa::path(post, path = "/v1/units/{serial}/compensation/{version}/approve", tag = "compensation",
    params(("serial" = String, Path), ("version" = i64, Path)), request_body = ApproveRequest,
    responses((status = 200, description = "Approved and published", body = CompensationJson),
              (status = 400, body = Problem), (status = 403, body = Problem), (status = 404, body = Problem),
              (status = 409, body = Problem), (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn approve(
    State(s): State<Shared>,
    c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
    ApiJson(_r): ApiJson<ApproveRequest>,
) -> Result<Json<CompensationJson>, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let set = policy::approve(&s, &u, version, &c).await?;
    Ok(Json((&set).into()))
}

/// Withdraw the published set: publishes a new, higher version with the previous good values.
#[utoipa::path(post, path = "/v1/units/{serial}/compensation/{version}/revoke", tag = "compensation",
    params(("serial" = String, Path), ("version" = i64, Path)), request_body = RevokeRequest,
    responses((status = 200, body = CompensationJson), (status = 400, body = Problem), (status = 404, body = Problem),
              (status = 409, body = Problem), (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn revoke(
    State(s): State<Shared>,
    c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
    ApiJson(r): ApiJson<RevokeRequest>,
) -> Result<Json<CompensationJson>, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let work_order = crate::service::http::extract::work_order(&r.work_order, "revoking")?;
    if r.reason.trim().is_empty() {
        return Err(ApiError::unprocessable(
            "work-order-required",
            "revoking needs a work-order reference and a reason",
        ));
    }
    let found = policy::as_found_text(&s, &u).await?;
    let set = s
        .store
        .revoke_compensation(
            u.id,
            version,
            &c.name,
            &work_order,
            r.reason.trim(),
            Some(&found),
        )
        .await?;
    let cached = s.cache.put(&set);
    crate::service::fleet::summary::refresh_after_change(&s, &u).await;
    cached?;
    Ok(Json((&set).into()))
}

/// Every version with its status and audit fields, newest first (paginated; CSV by `Accept`).
#[utoipa::path(get, path = "/v1/units/{serial}/compensation/history", tag = "compensation", params(("serial" = String, Path), PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<CompensationJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem), (status = 404, body = Problem)))]
pub async fn history(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    list: Listing,
) -> Result<Response, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let req = list.request::<i64>("history")?;
    let rows = s
        .store
        .compensation_history(u.id, HistoryScope::Every, req.after, req.fetch())
        .await?;
    Ok(list.respond(req.page(rows, |c| c.version, |c| CompensationJson::from(&c))?))
}

/// The power-up read: the latest published set, with a strong ETag (`If-None-Match` → 304).
#[utoipa::path(get, path = "/v1/units/{serial}/compensation", tag = "compensation",
    params(("serial" = String, Path), ("If-None-Match" = Option<String>, Header)),
    responses((status = 200, body = CompensationJson, headers(("ETag" = String))), (status = 304), (status = 404, body = Problem)))]
pub async fn power_up(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    headers: HeaderMap,
) -> Result<Response, ApiError> {
    let cached = match s.cache.get(&serial) {
        Some(c) if !c.behind(&headers) => c,
        // Not cached, or the unit holds a newer version than this replica has heard of.
        _ => {
            let u = unit_or_404(&s, &serial).await?;
            match s.store.latest_published(u.id).await? {
                Some(set) => {
                    let served = s.cache.put(&set)?;
                    // Still older than the unit says: the store knows no newer set, and
                    // asking it again for this claim can wait.
                    if served.behind(&headers) {
                        served.mark_store_checked();
                    }
                    served
                }
                None => {
                    return Err(ApiError::new(
                        StatusCode::NOT_FOUND,
                        "no-compensation",
                        format!("unit `{serial}` has no published compensation set yet"),
                    ));
                }
            }
        }
    };
    Ok(power_up_answer(&cached, &headers))
}

/// The power-up answer from the cached set: 304 when `If-None-Match` names its ETag, else the
/// set (also what the fast path in `http::power_up` sends).
pub fn power_up_answer(cached: &CachedSet, headers: &HeaderMap) -> Response {
    let etag = cached.etag_header.clone();
    // RFC 9110 §13.1.2: If-None-Match compares weakly (a `W/` prefix on either side is
    // ignored), and `*` matches any current representation.
    fn opaque(t: &str) -> &str {
        t.trim().trim_start_matches("W/")
    }
    let ours = opaque(&cached.etag);
    let matches = headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|t| t.trim() == "*" || opaque(t) == ours);
    if matches {
        return (StatusCode::NOT_MODIFIED, [(header::ETAG, etag)]).into_response();
    }
    (
        StatusCode::OK,
        [
            (header::ETAG, etag),
            (
                header::CONTENT_TYPE,
                HeaderValue::from_static("application/json"),
            ),
        ],
        cached.body.clone(),
    )
        .into_response()
}

/// The routes of compensation sets and the power-up read, with their OpenAPI operations.
pub fn router() -> utoipa_axum::router::OpenApiRouter<Shared> {
    utoipa_axum::router::OpenApiRouter::new()
        .routes(utoipa_axum::routes!(propose, power_up))
        .routes(utoipa_axum::routes!(history))
        .routes(utoipa_axum::routes!(get_compensation))
        .routes(utoipa_axum::routes!(publish))
        .routes(utoipa_axum::routes!(approve))
        .routes(utoipa_axum::routes!(revoke))
}

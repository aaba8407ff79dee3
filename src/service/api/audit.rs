//! Audit routes: the append-only trail, per unit and for the whole service.

use crate::service::access::roles::Caller;
use crate::service::api::common::unit_or_404;
use crate::service::http::extract::ApiPath;
use crate::service::http::page::{Listing, Page, PageQuery};
use crate::service::http::problem::{ApiError, Problem};
use crate::service::state::Shared;
use crate::service::wire::*;
use axum::extract::State;
use axum::response::Response;

/// The unit's audit trail, newest first: every proposal, publish request, approval, publish,
/// revoke and reset, with who, when, why and the work order (paginated; CSV by `Accept`).
#[utoipa::path(get, path = "/v1/units/{serial}/audit", tag = "compensation", params(("serial" = String, Path), PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<AuditJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem), (status = 404, body = Problem)))]
pub async fn unit_audit(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    list: Listing,
) -> Result<Response, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let req = list.request::<i64>("unit-audit")?;
    let rows = s
        .store
        .audit_events(Some(&u.serial), req.after, req.fetch())
        .await?;
    Ok(list.respond(req.page(rows, |e| e.id, AuditJson::from)?))
}

/// The whole audit trail, newest first (also key creation and revocation; paginated).
#[utoipa::path(get, path = "/v1/audit", tag = "compensation", params(PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<AuditJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem)))]
pub async fn audit(
    State(s): State<Shared>,
    _c: Caller,
    list: Listing,
) -> Result<Response, ApiError> {
    let req = list.request::<i64>("audit")?;
    let rows = s.store.audit_events(None, req.after, req.fetch()).await?;
    Ok(list.respond(req.page(rows, |e| e.id, AuditJson::from)?))
}

/// The routes of the audit trail, with their OpenAPI operations.
pub fn router() -> utoipa_axum::router::OpenApiRouter<Shared> {
    utoipa_axum::router::OpenApiRouter::new()
        .routes(utoipa_axum::routes!(unit_audit))
        .routes(utoipa_axum::routes!(audit))
}

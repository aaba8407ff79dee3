//! Flight routes: one flight with its estimate, and a unit's flights (uploads are
//! [`super::uploads`]).

use crate::service::access::roles::Caller;
use crate::service::api::common::unit_or_404;
use crate::service::http::extract::ApiPath;
use crate::service::http::page::{Listing, Page, PageQuery};
use crate::service::http::problem::{ApiError, Problem};
use crate::service::state::Shared;
use crate::service::wire::*;
use crate::wire::EstimateJson;
use axum::Json;
use axum::extract::State;
use axum::response::Response;

/// A flight's stored estimate; one whose stored form cannot be read is reported in the log
/// and served as none (no stored value makes a page answer 500).
pub async fn readable_estimate(
    s: &Shared,
    flight_id: &str,
) -> Result<Option<EstimateJson>, ApiError> {
    match s.store.estimate(flight_id).await {
        Ok(e) => Ok(e),
        Err(crate::store::StoreError::Corrupt(why)) => {
            tracing::error!(flight = flight_id, error = %why, "stored estimate unreadable");
            Ok(None)
        }
        Err(e) => Err(e.into()),
    }
}

/// A flight with its estimate.
pub async fn flight_json(s: &Shared, f: crate::store::Flight) -> Result<FlightJson, ApiError> {
    let estimate = readable_estimate(s, &f.id).await?;
    Ok(FlightJson::new(f, estimate))
}

/// Status, reason and estimate of a flight.
#[utoipa::path(get, path = "/v1/flights/{id}", tag = "flights", params(("id" = String, Path)),
    responses((status = 200, body = FlightJson), (status = 404, body = Problem)))]
pub async fn get_flight(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(id): ApiPath<String>,
) -> Result<Json<FlightJson>, ApiError> {
    let f = s
        .store
        .get_flight(&id)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no flight `{id}`")))?;
    Ok(Json(flight_json(&s, f).await?))
}

/// A unit's flights, newest first (paginated; CSV by `Accept: text/csv`).
#[utoipa::path(get, path = "/v1/units/{serial}/flights", tag = "flights", params(("serial" = String, Path), PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<FlightJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem), (status = 404, body = Problem)))]
pub async fn list_flights(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    list: Listing,
) -> Result<Response, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let req = list.request::<(crate::store::Timestamp, String)>("flights")?;
    let rows = s
        .store
        .list_flights(u.id, req.fetch(), req.after.clone())
        .await?;
    let page = req.page(rows, |f| (f.started_at, f.id.clone()), |f| f)?;
    let mut items = Vec::with_capacity(page.items.len());
    for f in page.items {
        items.push(flight_json(&s, f).await?);
    }
    let page = Page {
        items,
        next_cursor: page.next_cursor,
    };
    Ok(list.respond(page))
}

/// The routes of the flights themselves, with their OpenAPI operations.
pub fn router() -> utoipa_axum::router::OpenApiRouter<Shared> {
    utoipa_axum::router::OpenApiRouter::new().routes(utoipa_axum::routes!(get_flight))
}

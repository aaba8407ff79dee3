//! What every resource's handlers share: the unit a path names (or the 404 a stranger gets),
//! one of its compensation versions, and the `201 Created` answer with its `Location`.

use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::store::{CompensationSet, Unit};
use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};

pub async fn unit_or_404(s: &Shared, serial: &str) -> Result<Unit, ApiError> {
    s.store
        .get_unit(serial)
        .await?
        .ok_or_else(|| crate::service::access::roles::no_such_unit(serial))
}

/// Version `version` of unit `u`'s compensation sets, or a 404 saying which is missing.
pub async fn version_or_404(
    s: &Shared,
    u: &Unit,
    version: i64,
) -> Result<CompensationSet, ApiError> {
    s.store
        .compensation_version(u.id, version)
        .await?
        .ok_or_else(|| {
            ApiError::not_found(format!(
                "unit `{}` has no compensation version {version}",
                u.serial
            ))
        })
}

/// A `201 Created` with the new resource's `Location`.
pub type Created<T> = (StatusCode, [(header::HeaderName, HeaderValue); 1], Json<T>);

/// [`Created`] at `path`: made of validated identifiers (`extract::identifier`), numbers and key
/// ids, so always a valid header value.
pub fn created<T>(path: &str, body: T) -> Created<T> {
    let v = HeaderValue::from_str(path).unwrap_or_else(|_| HeaderValue::from_static("/"));
    (StatusCode::CREATED, [(header::LOCATION, v)], Json(body))
}

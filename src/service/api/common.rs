//! What every resource's handlers share: the unit a path names (or the 404 a stranger gets) and
//! the `201 Created` answer with its `Location`.

use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::store::Unit;
use axum::Json;
use axum::http::{HeaderValue, StatusCode, header};

pub async fn unit_or_404(s: &Shared, serial: &str) -> Result<Unit, ApiError> {
    s.store
        .get_unit(serial)
        .await?
        .ok_or_else(|| crate::service::access::roles::no_such_unit(serial))
}

/// A `201 Created` with the new resource's `Location`.
pub type Created<T> = (StatusCode, [(header::HeaderName, HeaderValue); 1], Json<T>);

/// [`Created`] at `path`: made of validated identifiers (`extract::identifier`), numbers and key
/// ids, so always a valid header value.
pub fn created<T>(path: &str, body: T) -> Created<T> {
    let v = HeaderValue::from_str(path).unwrap_or_else(|_| HeaderValue::from_static("/"));
    (StatusCode::CREATED, [(header::LOCATION, v)], Json(body))
}

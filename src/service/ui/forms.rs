//! The dashboard's state-changing forms: publish a proposal (with a work order) and approve
//! a publish that waits for a second person. Each is CSRF-checked and goes through the same
//! compensation policy as the API, then back to the unit page.

use crate::service::access::roles::Caller;
use crate::service::access::sessions::{CsrfForm, check_csrf};
use crate::service::api::common::unit_or_404;
use crate::service::compensation::policy;
use crate::service::http::extract::{ApiPath, work_order};
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use axum::Form;
use axum::extract::State;
use axum::response::{IntoResponse, Redirect, Response};

#[derive(Debug, serde::Deserialize)]
pub struct PublishForm {
    #[serde(default)]
    pub work_order: String,
    #[serde(default)]
    pub csrf: String,
}

/// Back to the unit page from `/ui/units/{serial}/compensation/{version}/<action>`.
fn back_to_unit(serial: &str) -> Response {
    Redirect::to(&format!("../../../{serial}")).into_response()
}

/// The dashboard's publish form (CSRF-checked); the policy decides publish or approval.
pub async fn publish_form(
    State(s): State<Shared>,
    c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
    Form(f): Form<PublishForm>,
) -> Result<Response, ApiError> {
    check_csrf(&s, &c, &f.csrf)?;
    let u = unit_or_404(&s, &serial).await?;
    let work_order = work_order(&f.work_order, "publishing")?;
    policy::request_publish(&s, &u, version, &c, &work_order).await?;
    Ok(back_to_unit(&serial))
}

/// The dashboard's approve form (CSRF-checked; a second person).
pub async fn approve_form(
    State(s): State<Shared>,
    c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
    Form(f): Form<CsrfForm>,
) -> Result<Response, ApiError> {
    check_csrf(&s, &c, &f.csrf)?;
    let u = unit_or_404(&s, &serial).await?;
    policy::approve(&s, &u, version, &c).await?;
    Ok(back_to_unit(&serial))
}

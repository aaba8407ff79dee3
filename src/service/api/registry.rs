//! Registry routes (service.md): aircraft, units and the installation of a unit on an aircraft.

use crate::nav::sensor_class::SensorClass;
use crate::service::access::roles::Caller;
use crate::service::api::common::{Created, created, unit_or_404};
use crate::service::http::extract::identifier;
use crate::service::http::extract::{ApiJson, ApiPath};
use crate::service::http::page::{Listing, Page, PageQuery};
use crate::service::http::problem::{ApiError, Problem};
use crate::service::state::Shared;
use crate::service::wire::*;
use crate::store::{NewUnit, Registration, Serial, Unit};
use axum::Json;
use axum::extract::State;
use axum::response::Response;

/// The range a unit's maintenance limits may take: from far below a navigation-grade sensor's
/// to far above a consumer-grade one's. Every forecast and alert divides by a limit.
pub const LIMIT_GYRO_DEG_H: (f64, f64) = (1e-4, 1e3);

pub const LIMIT_ACCEL_UG: (f64, f64) = (0.1, 1e5);

/// 422 `invalid-field` unless `v` lies in `range`.
pub fn check_limit(field: &str, v: f64, (lo, hi): (f64, f64)) -> Result<(), ApiError> {
    if (lo..=hi).contains(&v) {
        return Ok(());
    }
    let e = ApiError::unprocessable(
        "invalid-field",
        format!("{field} must lie in [{lo}, {hi}], found {v}"),
    );
    Err(e.with_field(field))
}

/// Register an aircraft.
#[utoipa::path(post, path = "/v1/aircraft", tag = "registry", request_body = NewAircraftJson,
    responses((status = 201, body = AircraftJson), (status = 400, body = Problem), (status = 409, body = Problem),
              (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn create_aircraft(
    State(s): State<Shared>,
    _c: Caller,
    ApiJson(a): ApiJson<NewAircraftJson>,
) -> Result<Created<AircraftJson>, ApiError> {
    let registration: Registration = identifier("registration", &a.registration)?;
    if a.aircraft_type.trim().is_empty() || a.aircraft_type.chars().count() > 64 {
        return Err(ApiError::unprocessable(
            "invalid-field",
            "aircraft_type must be 1–64 characters",
        ));
    }
    let aircraft = s
        .store
        .create_aircraft(&registration, a.aircraft_type.trim())
        .await?;
    let at = format!("/v1/aircraft/{}", aircraft.registration);
    Ok(created(&at, aircraft.into()))
}

/// List aircraft by registration (paginated; CSV by `Accept: text/csv`).
#[utoipa::path(get, path = "/v1/aircraft", tag = "registry", params(PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<AircraftJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem)))]
pub async fn list_aircraft(
    State(s): State<Shared>,
    _c: Caller,
    list: Listing,
) -> Result<Response, ApiError> {
    let req = list.request::<String>("aircraft")?;
    let rows = s
        .store
        .list_aircraft(req.after.as_deref(), req.fetch())
        .await?;
    Ok(list.respond(req.page(rows, |a| a.registration.to_string(), AircraftJson::from)?))
}

/// One aircraft.
#[utoipa::path(get, path = "/v1/aircraft/{registration}", tag = "registry",
    params(("registration" = String, Path)), responses((status = 200, body = AircraftJson), (status = 404, body = Problem)))]
pub async fn get_aircraft(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(reg): ApiPath<String>,
) -> Result<Json<AircraftJson>, ApiError> {
    let a = s
        .store
        .get_aircraft(&reg)
        .await?
        .ok_or_else(|| ApiError::not_found(format!("no aircraft `{reg}`")))?;
    Ok(Json(a.into()))
}

async fn unit_json(s: &Shared, u: Unit) -> Result<UnitJson, ApiError> {
    let inst = s.store.current_installation(u.id).await?;
    let comp = s.store.latest_published(u.id).await?;
    Ok(UnitJson::new(u, inst, comp))
}

/// Register a unit (limits default from its sensor class).
#[utoipa::path(post, path = "/v1/units", tag = "registry", request_body = NewUnitJson,
    responses((status = 201, body = UnitJson), (status = 400, body = Problem), (status = 409, body = Problem),
              (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn create_unit(
    State(s): State<Shared>,
    _c: Caller,
    ApiJson(u): ApiJson<NewUnitJson>,
) -> Result<Created<UnitJson>, ApiError> {
    let serial: Serial = identifier("serial", &u.serial)?;
    crate::service::http::extract::check_name("part_number", &u.part_number)?;
    let Some(class) = SensorClass::named(&u.sensor_class) else {
        return Err(ApiError::unprocessable(
            "invalid-field",
            format!(
                "sensor_class must be navigation or intermediate, found `{}`",
                crate::log::error::excerpt(&u.sensor_class)
            ),
        ));
    };
    let lg = u.limit_gyro_deg_h.unwrap_or(class.limit_gyro_deg_h);
    let la = u.limit_accel_ug.unwrap_or(class.limit_accel_ug);
    check_limit("limit_gyro_deg_h", lg, LIMIT_GYRO_DEG_H)?;
    check_limit("limit_accel_ug", la, LIMIT_ACCEL_UG)?;
    let unit = s
        .store
        .create_unit(&NewUnit {
            serial,
            part_number: u.part_number,
            sensor_class: class,
            limit_gyro_deg_h: lg,
            limit_accel_ug: la,
        })
        .await?;
    crate::service::fleet::summary::refresh_after_change(&s, &unit).await;
    let at = format!("/v1/units/{}", unit.serial);
    Ok(created(&at, unit_json(&s, unit).await?))
}

/// List units by serial with their current installation and latest published compensation
/// (paginated; CSV by `Accept: text/csv`).
#[utoipa::path(get, path = "/v1/units", tag = "registry", params(PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<UnitJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem)))]
pub async fn list_units(
    State(s): State<Shared>,
    _c: Caller,
    list: Listing,
) -> Result<Response, ApiError> {
    let req = list.request::<String>("units")?;
    let rows = s
        .store
        .unit_listings(req.after.as_deref(), req.fetch())
        .await?;
    Ok(list.respond(req.page(
        rows,
        |l| l.unit.serial.to_string(),
        |l| UnitJson::new(l.unit, l.installation, l.published),
    )?))
}

/// One unit.
#[utoipa::path(get, path = "/v1/units/{serial}", tag = "registry", params(("serial" = String, Path)),
    responses((status = 200, body = UnitJson), (status = 404, body = Problem)))]
pub async fn get_unit(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
) -> Result<Json<UnitJson>, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    Ok(Json(unit_json(&s, u).await?))
}

/// Install the unit on an aircraft position, or remove it (history kept).
#[utoipa::path(put, path = "/v1/units/{serial}/installation", tag = "registry", params(("serial" = String, Path)),
    request_body = InstallRequest,
    responses((status = 200, body = InstallationStateJson), (status = 400, body = Problem), (status = 404, body = Problem),
              (status = 409, body = Problem), (status = 415, body = Problem), (status = 422, body = Problem)))]
pub async fn put_installation(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    ApiJson(r): ApiJson<InstallRequest>,
) -> Result<Json<InstallationStateJson>, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let target = match (r.aircraft_registration, r.position) {
        (None, None) => None,
        (Some(reg), Some(pos)) => {
            if !(1..=3).contains(&pos) {
                return Err(ApiError::unprocessable(
                    "invalid-field",
                    format!("position must be 1, 2 or 3, found {pos}"),
                ));
            }
            let a = s
                .store
                .get_aircraft(&reg)
                .await?
                .ok_or_else(|| ApiError::not_found(format!("no aircraft `{reg}`")))?;
            Some((a.id, pos))
        }
        _ => {
            return Err(ApiError::unprocessable(
                "invalid-field",
                "give both aircraft_registration and position, or neither to remove",
            ));
        }
    };
    let at =
        crate::service::http::extract::past_time_or_now("installed_at", r.installed_at.as_deref())?;
    let current = s.store.install(u.id, target, at).await?;
    crate::service::fleet::summary::refresh_after_change(&s, &u).await;
    let history = s.store.installation_history(u.id).await?;
    Ok(Json(InstallationStateJson {
        unit_serial: serial,
        current: current.map(Into::into),
        history: history.into_iter().map(Into::into).collect(),
    }))
}

/// The routes of aircraft, units and installations, with their OpenAPI operations.
pub fn router() -> utoipa_axum::router::OpenApiRouter<Shared> {
    utoipa_axum::router::OpenApiRouter::new()
        .routes(utoipa_axum::routes!(create_aircraft, list_aircraft))
        .routes(utoipa_axum::routes!(get_aircraft))
        .routes(utoipa_axum::routes!(create_unit, list_units))
        .routes(utoipa_axum::routes!(get_unit))
        .routes(utoipa_axum::routes!(put_installation))
}

//! Handlers of the registry, flight and compensation routes (service.md route table).

use super::auth::Caller;
use super::extract::{ApiJson, ApiPath, ApiQuery};
use super::page::{self, Page, PageQuery};
use super::policy;
use super::problem::{ApiError, Problem};
use super::state::Shared;
use super::wire::*;
use crate::log::header::is_identifier;
use crate::sim::sensors::SensorClass;
use crate::store::{NewCompensation, NewUnit, Unit};
use crate::wire::EstimateJson;
use axum::Json;
use axum::extract::State;
use axum::http::{HeaderMap, HeaderValue, StatusCode, Uri, header};
use axum::response::{IntoResponse, Response};

pub(super) async fn unit_or_404(s: &Shared, serial: &str) -> Result<Unit, ApiError> {
    s.store
        .get_unit(serial)
        .await?
        .ok_or_else(|| super::auth::no_such_unit(serial))
}

fn check_identifier(what: &str, v: &str) -> Result<(), ApiError> {
    if is_identifier(v) {
        Ok(())
    } else {
        Err(ApiError::unprocessable(
            "invalid-identifier",
            format!(
                "{what} must be 1–64 of A–Z a–z 0–9 - _ ., starting with a letter or digit, found `{}`",
                crate::log::header::excerpt(v)
            ),
        ))
    }
}

/// The range a unit's maintenance limits may take: from far below a navigation-grade sensor's
/// to far above a consumer-grade one's. Every forecast and alert divides by a limit.
pub const LIMIT_GYRO_DEG_H: (f64, f64) = (1e-4, 1e3);
pub const LIMIT_ACCEL_UG: (f64, f64) = (0.1, 1e5);

/// 422 `invalid-field` unless `v` lies in `range`.
fn check_limit(field: &str, v: f64, (lo, hi): (f64, f64)) -> Result<(), ApiError> {
    if (lo..=hi).contains(&v) {
        return Ok(());
    }
    let e = ApiError::unprocessable(
        "invalid-field",
        format!("{field} must lie in [{lo}, {hi}], found {v}"),
    );
    Err(e.with_field(field))
}

/// A `201 Created` with the new resource's `Location`.
pub(super) type Created<T> = (StatusCode, [(header::HeaderName, HeaderValue); 1], Json<T>);

/// [`Created`] at `path`: made of validated identifiers (`check_identifier`), numbers and key
/// ids, so always a valid header value.
pub(super) fn created<T>(path: &str, body: T) -> Created<T> {
    let v = HeaderValue::from_str(path).unwrap_or_else(|_| HeaderValue::from_static("/"));
    (StatusCode::CREATED, [(header::LOCATION, v)], Json(body))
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
    check_identifier("registration", &a.registration)?;
    if a.aircraft_type.trim().is_empty() || a.aircraft_type.chars().count() > 64 {
        return Err(ApiError::unprocessable(
            "invalid-field",
            "aircraft_type must be 1–64 characters",
        ));
    }
    let aircraft = s
        .store
        .create_aircraft(&a.registration, a.aircraft_type.trim())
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
    headers: HeaderMap,
    uri: Uri,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Response, ApiError> {
    let req = q.request::<String>("aircraft")?;
    let rows = s
        .store
        .list_aircraft(req.after.as_deref(), req.fetch())
        .await?;
    let page = req.page(rows, |a| a.registration.clone(), AircraftJson::from);
    Ok(page::respond(&headers, &uri, page))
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
    check_identifier("serial", &u.serial)?;
    super::extract::check_name("part_number", &u.part_number)?;
    let Some(class) = SensorClass::named(&u.sensor_class) else {
        return Err(ApiError::unprocessable(
            "invalid-field",
            format!(
                "sensor_class must be navigation or intermediate, found `{}`",
                crate::log::header::excerpt(&u.sensor_class)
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
            serial: u.serial,
            part_number: u.part_number,
            sensor_class: class.name.to_string(),
            limit_gyro_deg_h: lg,
            limit_accel_ug: la,
        })
        .await?;
    super::summary::refresh_after_change(s.store.as_ref(), &unit).await;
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
    headers: HeaderMap,
    uri: Uri,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Response, ApiError> {
    let req = q.request::<String>("units")?;
    let rows = s
        .store
        .unit_listings(req.after.as_deref(), req.fetch())
        .await?;
    let page = req.page(
        rows,
        |l| l.unit.serial.clone(),
        |l| UnitJson::new(l.unit, l.installation, l.published),
    );
    Ok(page::respond(&headers, &uri, page))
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
    let latest = time::OffsetDateTime::now_utc() + super::extract::CLOCK_SKEW;
    let at = match &r.installed_at {
        Some(t) => crate::store::rfc3339(super::extract::time_field("installed_at", t, latest)?),
        None => crate::store::now_rfc3339(),
    };
    let current = s.store.install(u.id, target, &at).await?;
    super::summary::refresh_after_change(s.store.as_ref(), &u).await;
    let history = s.store.installation_history(u.id).await?;
    Ok(Json(InstallationStateJson {
        unit_serial: serial,
        current: current.map(Into::into),
        history: history.into_iter().map(Into::into).collect(),
    }))
}

/// A flight's stored estimate; one whose stored form cannot be read is reported in the log
/// and served as none (no stored value makes a page answer 500).
pub(super) async fn readable_estimate(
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
pub(super) async fn flight_json(
    s: &Shared,
    f: crate::store::Flight,
) -> Result<FlightJson, ApiError> {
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
    headers: HeaderMap,
    uri: Uri,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Response, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let req = q.request::<(String, String)>("flights")?;
    let rows = s
        .store
        .list_flights(u.id, req.fetch(), req.after.clone())
        .await?;
    let page = req.page(rows, |f| (f.started_at.clone(), f.id.clone()), |f| f);
    let mut items = Vec::with_capacity(page.items.len());
    for f in page.items {
        items.push(flight_json(&s, f).await?);
    }
    let page = Page {
        items,
        next_cursor: page.next_cursor,
    };
    Ok(page::respond(&headers, &uri, page))
}

/// Bounds for explicit compensation values: 10× the unit's maintenance limits.
pub(super) fn check_bounds(u: &Unit, g: &[f64; 3], a: &[f64; 3]) -> Result<(), ApiError> {
    let gb = 10.0 * u.limit_gyro_deg_h;
    let ab = 10.0 * u.limit_accel_ug;
    for (name, v, b) in [
        ("gyro_drift_deg_h.x", g[0], gb),
        ("gyro_drift_deg_h.y", g[1], gb),
        ("gyro_drift_deg_h.z", g[2], gb),
        ("accel_bias_ug.x", a[0], ab),
        ("accel_bias_ug.y", a[1], ab),
        ("accel_bias_ug.z", a[2], ab),
    ] {
        if !v.is_finite() || v.abs() > b {
            let e = ApiError::unprocessable(
                "value-out-of-bounds",
                format!("{name} = {v} is beyond its bound ±{b} (10× the unit's maintenance limit)"),
            )
            .with_field(name);
            return Err(e);
        }
    }
    Ok(())
}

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
                .filter(|f| f.unit_serial == serial)
                .ok_or_else(|| {
                    ApiError::not_found(format!("no flight `{id}` of unit `{serial}`"))
                })?;
            if f.status != "done" {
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
                "flight",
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
                "explicit",
                "explicit".to_string(),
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
            source: source.into(),
            method,
            source_flight_id: flight,
            proposed_by: c.name,
            note: r.note,
        })
        .await?;
    Ok(created(&compensation_path(&set), (&set).into()))
}

/// Where a compensation version is read.
pub(super) fn compensation_path(set: &crate::store::CompensationSet) -> String {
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
    let set = s
        .store
        .compensation_version(u.id, version)
        .await?
        .ok_or_else(|| {
            ApiError::not_found(format!(
                "unit `{serial}` has no compensation version {version}"
            ))
        })?;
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
    let work_order = super::extract::work_order(&r.work_order, "publishing")?;
    Ok(
        match policy::request_publish(&s, &u, version, &c, work_order).await? {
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

/// The unit's audit trail, newest first: every proposal, publish request, approval, publish,
/// revoke and reset, with who, when, why and the work order (paginated; CSV by `Accept`).
#[utoipa::path(get, path = "/v1/units/{serial}/audit", tag = "compensation", params(("serial" = String, Path), PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<AuditJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem), (status = 404, body = Problem)))]
pub async fn unit_audit(
    State(s): State<Shared>,
    _c: Caller,
    ApiPath(serial): ApiPath<String>,
    headers: HeaderMap,
    uri: Uri,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Response, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let req = q.request::<i64>("unit-audit")?;
    let rows = s
        .store
        .audit_events(Some(&u.serial), req.after, req.fetch())
        .await?;
    let page = req.page(rows, |e| e.id, AuditJson::from);
    Ok(page::respond(&headers, &uri, page))
}

/// The whole audit trail, newest first (also key creation and revocation; paginated).
#[utoipa::path(get, path = "/v1/audit", tag = "compensation", params(PageQuery),
    responses((status = 200, description = "JSON, or CSV with the next page in `Link`",
        content((Page<AuditJson> = "application/json"), (String = "text/csv"))), (status = 400, body = Problem)))]
pub async fn audit(
    State(s): State<Shared>,
    _c: Caller,
    headers: HeaderMap,
    uri: Uri,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Response, ApiError> {
    let req = q.request::<i64>("audit")?;
    let rows = s.store.audit_events(None, req.after, req.fetch()).await?;
    let page = req.page(rows, |e| e.id, AuditJson::from);
    Ok(page::respond(&headers, &uri, page))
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
    let work_order = super::extract::work_order(&r.work_order, "revoking")?;
    if r.reason.trim().is_empty() {
        return Err(ApiError::unprocessable(
            "work-order-required",
            "revoking needs a work-order reference and a reason",
        ));
    }
    let set = s
        .store
        .revoke_compensation(u.id, version, &c.name, work_order, r.reason.trim())
        .await?;
    s.cache.put(&set);
    super::summary::refresh_after_change(s.store.as_ref(), &u).await;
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
    headers: HeaderMap,
    uri: Uri,
    ApiQuery(q): ApiQuery<PageQuery>,
) -> Result<Response, ApiError> {
    let u = unit_or_404(&s, &serial).await?;
    let req = q.request::<i64>("history")?;
    let rows = s
        .store
        .compensation_history(u.id, req.after, req.fetch())
        .await?;
    let page = req.page(rows, |c| c.version, |c| CompensationJson::from(&c));
    Ok(page::respond(&headers, &uri, page))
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
        Some(c) => c,
        None => {
            let u = unit_or_404(&s, &serial).await?;
            match s.store.latest_published(u.id).await? {
                Some(set) => {
                    s.cache.put(&set);
                    s.cache
                        .get(&serial)
                        .ok_or_else(|| ApiError::internal("cache refused a set"))?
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
    let etag = HeaderValue::from_str(&cached.etag).map_err(|_| ApiError::internal("bad etag"))?;
    // RFC 9110 §13.1.2: If-None-Match compares weakly (a `W/` prefix on either side is
    // ignored), and `*` matches any current representation.
    let opaque = |t: &str| t.trim().trim_start_matches("W/").to_string();
    let ours = opaque(&cached.etag);
    let matches = headers
        .get_all(header::IF_NONE_MATCH)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|t| t.trim() == "*" || opaque(t) == ours);
    if matches {
        return Ok((StatusCode::NOT_MODIFIED, [(header::ETAG, etag)]).into_response());
    }
    Ok((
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
        .into_response())
}

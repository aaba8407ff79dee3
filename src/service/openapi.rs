//! The OpenAPI document: the closed sets of strings the API speaks (their values come from the
//! code and the migrations' CHECKs that produce them), and the pass that completes every
//! operation after the routes exist — descriptions, problem responses, headers, security,
//! links from created resources to their reads, `servers`.
//!
//! The document is generated (`recal openapi`); `openapi/openapi.json` must equal it (drift
//! test), and it must pass `openapi-spec-validator` and `redocly lint` (scripts/openapi-lint).

use super::auth;
use super::problem::PROBLEM_JSON;
use axum::http::Method;
use utoipa::OpenApi;
use utoipa::openapi::header::HeaderBuilder;
use utoipa::openapi::link::LinkBuilder;
use utoipa::openapi::path::Operation;
use utoipa::openapi::schema::{ObjectBuilder, Type};
use utoipa::openapi::security::{HttpAuthScheme, HttpBuilder, SecurityRequirement, SecurityScheme};
use utoipa::openapi::{ContentBuilder, Ref, RefOr, Response, ResponseBuilder, ServerBuilder};

#[derive(OpenApi)]
#[openapi(
    info(title = "recal", description = "Post-flight recalibration of strapdown inertial navigation units: calibration database, log uploads, compensation sets at power-up.", version = "1"),
    tags(
        (name = "registry", description = "Aircraft, units, installations"),
        (name = "flights", description = "Post-flight log uploads and their estimates"),
        (name = "compensation", description = "Compensation sets: propose, publish, revoke, power-up read"),
        (name = "fleet", description = "Per-unit fusion, trends, forecasts, reset events, fleet statistics and alerts"),
        (name = "access", description = "API keys (admin)"),
        (name = "operations", description = "Health, readiness, metrics, this document")
    ),
    // The closed sets query parameters name (a parameter's `value_type` is not collected).
    components(schemas(AlertKindName, AlertSortName, SensorClassName))
)]
pub struct ApiDoc;

use crate::wire::closed_set;

closed_set! {
    /// Where a flight is in its processing (migration 0001's CHECK).
    FlightStatus = crate::store::STATUSES;
}
closed_set! {
    /// A compensation set's state; only `published` sets reach the units.
    CompensationStatus = crate::store::COMPENSATION_STATUSES;
}
closed_set! {
    /// What a compensation set came from: a flight's estimate, explicit values, a revoke
    /// (the set before the revoked one), a reset event, or the fleet filter's fused state.
    CompensationSource = crate::store::COMPENSATION_SOURCES;
}
closed_set! {
    /// An API key's role (migration 0002's CHECK); `unit` keys are bound to one serial.
    Role = auth::Role::ALL.map(auth::Role::as_str);
}
closed_set! {
    /// A unit's sensor class (method.md §12; migration 0001's CHECK).
    SensorClassName = crate::sim::sensors::SensorClass::NAMES;
}
closed_set! {
    /// A fleet alert's kind.
    AlertKindName = crate::fleet::alerts::AlertKind::ALL.map(crate::fleet::alerts::AlertKind::as_str);
}
closed_set! {
    /// A reset event's kind.
    ResetKind = super::fleet::RESET_KINDS;
}
closed_set! {
    /// What an audit entry records.
    AuditAction = crate::store::AUDIT_ACTIONS;
}
closed_set! {
    /// How the alert list is sorted: by unit serial (default) or by when each alert began.
    AlertSortName = super::fleet::ALERT_SORTS;
}
closed_set! {
    /// A limit-crossing forecast's status.
    ForecastStatus = super::fleet::FORECAST_STATUSES;
}
closed_set! {
    /// What a trend's operating hours are counted from: the logs' hour meters, or the sum of
    /// the logged flight durations when a log lacks one.
    TimeBase = super::fleet::TIME_BASES;
}
closed_set! {
    /// A sensor's boundary unit: °/h for gyros, µg for accelerometers.
    SensorUnit = ["deg_h", "ug"];
}
closed_set! {
    /// One of the five observable sensor errors (method.md §6).
    SensorName = crate::fleet::SENSORS.map(|(name, _, _)| name);
}

/// Every operation completed: the error responses every route can give, a description on every
/// response, the headers, security matching `auth::POLICY`, links, and `servers`.
pub struct Completion;

impl utoipa::Modify for Completion {
    fn modify(&self, api: &mut utoipa::openapi::OpenApi) {
        let components = api.components.get_or_insert_with(Default::default);
        components.add_security_scheme(
            "api_key",
            SecurityScheme::Http(
                HttpBuilder::new()
                    .scheme(HttpAuthScheme::Bearer)
                    .description(Some(
                        "An API key, `recal_` + 64 hex digits (`recal keys create`, POST /v1/keys)",
                    ))
                    .build(),
            ),
        );
        refer_page_items(components);
        api.servers = Some(vec![
            ServerBuilder::new()
                .url("/")
                .description(Some("The server that serves this document"))
                .build(),
        ]);
        for (path, item) in api.paths.paths.iter_mut() {
            for (method, op) in [
                (Method::GET, item.get.as_mut()),
                (Method::POST, item.post.as_mut()),
                (Method::PUT, item.put.as_mut()),
                (Method::DELETE, item.delete.as_mut()),
            ] {
                let Some(op) = op else { continue };
                complete(path, &method, op);
            }
        }
    }
}

/// utoipa inlines a generic's argument: `Page_AuditJson.items` holds a copy of `AuditJson`.
/// Each page refers to its item's component instead, so that clients get one named type.
fn refer_page_items(components: &mut utoipa::openapi::Components) {
    use utoipa::openapi::schema::{ArrayItems, Schema};
    let names: Vec<String> = components.schemas.keys().cloned().collect();
    for (name, schema) in components.schemas.iter_mut() {
        let Some(item) = name.strip_prefix("Page_") else {
            continue;
        };
        if !names.iter().any(|n| n == item) {
            continue;
        }
        let RefOr::T(Schema::Object(page)) = schema else {
            continue;
        };
        if let Some(RefOr::T(Schema::Array(items))) = page.properties.get_mut("items") {
            items.items = ArrayItems::RefOrSchema(Box::new(Ref::from_schema_name(item).into()));
        }
    }
}

/// The rules between fields that a struct's derive cannot say, written as JSON Schema
/// `if`/`then`/`else` beside the derived properties (so generated clients keep one type per
/// body — they read the properties and pass over the conditionals — and fuzzers generate only
/// what the handlers accept): a key is bound to a unit exactly when its role is `unit`
/// (`keys::make_key`), and a proposal names exactly one of a flight or explicit values
/// (`routes::propose`). Not `oneOf`: its branches would overlap on optional properties, which
/// linters refuse and generators turn into extra models.
pub fn cross_field_rules(doc: &mut serde_json::Value) {
    let rules = [
        (
            "NewKeyJson",
            serde_json::json!({
                "if": {"properties": {"role": {"const": auth::Role::Unit.as_str()}}},
                "then": {"required": ["unit_serial"], "properties": {
                    "unit_serial": {"type": "string", "pattern": crate::log::header::IDENTIFIER_PATTERN}}},
                "else": {"properties": {"unit_serial": {"type": "null"}}}
            }),
        ),
        (
            "ProposeRequest",
            serde_json::json!({
                "if": {"required": ["from_flight_id"], "properties": {"from_flight_id": {"type": "string"}}},
                "then": {"properties": {
                    "from_flight_id": {"pattern": UUID_PATTERN},
                    "values": {"type": "null"}}},
                "else": {"required": ["values"], "properties": {"values": {"type": "object"}}}
            }),
        ),
    ];
    // On the JSON: utoipa's schema types hold no conditionals.
    for (name, conditional) in rules {
        if let (Some(schema), Some(rule)) = (
            doc.pointer_mut(&format!("/components/schemas/{name}"))
                .and_then(|s| s.as_object_mut()),
            conditional.as_object(),
        ) {
            schema.extend(rule.clone());
        }
    }
}

/// A UUID as the service writes it (lower-case hex, hyphenated).
const UUID_PATTERN: &str = "^[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}$";

fn complete(path: &str, method: &Method, op: &mut Operation) {
    problems_as_problem_json(op);
    let responses = &mut op.responses.responses;
    let mut add = |code: &str, r: fn() -> Response| {
        responses
            .entry(code.into())
            .or_insert_with(|| RefOr::T(r()));
    };
    add("500", || problem("Internal error"));
    add("408", || {
        problem(
            "The request head or body came too slowly (`header-timeout`, `body-too-slow`), or the request took too long (`timeout`; not for uploads, which stream)",
        )
    });
    add("429", || {
        problem(
            "Over the key's rate limit (`rate-limited`), its share of requests in flight (`too-many-in-flight`), or the address locked out after wrong keys (`too-many-wrong-keys`)",
        )
    });
    add("503", || problem("Overloaded (`overloaded`)"));
    if op.request_body.is_some() {
        add("413", || {
            problem("The body is over its size limit (`payload-too-large`)")
        });
    }
    if op.parameters.as_ref().is_some_and(|p| !p.is_empty()) {
        add("400", || {
            problem("A path or query parameter does not parse (`invalid-path`, `invalid-query`)")
        });
    }
    if auth::need_of(method, path) == auth::Need::Public {
        // Declared, not implied: anonymous callers are welcome here.
        op.security = Some(Vec::new());
    } else {
        op.security = Some(vec![SecurityRequirement::new(
            "api_key",
            Vec::<String>::new(),
        )]);
        add("401", || {
            problem("No API key, or an unknown or revoked one (`unauthorized`)")
        });
        add("403", || {
            problem("The key's role may not call this (`forbidden`)")
        });
    }
    let paged = op
        .parameters
        .iter()
        .flatten()
        .any(|p| matches!(p, RefOr::T(p) if p.name == "cursor"));
    let op_id = op.operation_id.clone().unwrap_or_default();
    for (code, r) in op.responses.responses.iter_mut() {
        let RefOr::T(r) = r else { continue };
        if r.description.is_empty() {
            r.description = default_description(code).to_string();
        }
        r.headers
            .insert("X-Request-Id".into(), RefOr::T(request_id_header()));
        if code == "429" || code == "503" {
            r.headers
                .insert("Retry-After".into(), RefOr::T(retry_after_header()));
        }
        if code == "201" {
            r.headers.insert(
                "Location".into(),
                RefOr::T(string_header("The created resource's URL")),
            );
        }
        if paged && code == "200" {
            r.headers.insert(
                "Link".into(),
                RefOr::T(string_header(
                    "`<…>; rel=\"next\"` on every page but the last",
                )),
            );
        }
        if paged && code == "200" {
            r.links
                .insert("NextPage".into(), RefOr::T(next_page_link(path, &op_id)));
        }
        if code.starts_with('2') {
            for (name, link) in links_of(&op_id) {
                r.links.insert(name.to_string(), RefOr::T(link));
            }
        }
    }
}

/// utoipa writes `body = Problem` as `application/json`; every error is a problem document.
fn problems_as_problem_json(op: &mut Operation) {
    for (code, r) in op.responses.responses.iter_mut() {
        if !(code.starts_with('4') || code.starts_with('5')) {
            continue;
        }
        if let RefOr::T(r) = r {
            if let Some(c) = r.content.shift_remove("application/json") {
                r.content.insert(PROBLEM_JSON.to_string(), c);
            }
        }
    }
}

fn problem(description: &str) -> Response {
    ResponseBuilder::new()
        .description(description)
        .content(
            PROBLEM_JSON,
            ContentBuilder::new()
                .schema(Some(Ref::from_schema_name("Problem")))
                .build(),
        )
        .build()
}

/// `Retry-After` in whole seconds (the server never sends the HTTP-date form).
pub fn retry_after_header() -> utoipa::openapi::header::Header {
    HeaderBuilder::new()
        .schema(Some(
            ObjectBuilder::new()
                .schema_type(Type::Integer)
                .minimum(Some(0)),
        ))
        .description(Some("Seconds to wait before trying again"))
        .build()
}

fn string_header(description: &str) -> utoipa::openapi::header::Header {
    HeaderBuilder::new()
        .schema(Some(ObjectBuilder::new().schema_type(Type::String)))
        .description(Some(description))
        .build()
}

fn request_id_header() -> utoipa::openapi::header::Header {
    HeaderBuilder::new()
        .schema(Some(ObjectBuilder::new().schema_type(Type::String).format(
            Some(utoipa::openapi::SchemaFormat::KnownFormat(
                utoipa::openapi::KnownFormat::Uuid,
            )),
        )))
        .description(Some(
            "The request's id (the caller's `X-Request-Id`, else a new UUID); in the server's log",
        ))
        .build()
}

fn default_description(code: &str) -> &'static str {
    match code {
        "200" => "OK",
        "201" => "Created",
        "202" => "Accepted",
        "204" => "No content",
        "304" => "Not modified: the caller's `If-None-Match` matches the current `ETag`",
        "400" => {
            "Malformed request: JSON, path or query (`invalid-json`, `invalid-path`, `invalid-query`, …)"
        }
        "404" => "No such resource (`not-found`)",
        "409" => "Conflicts with the stored state (`conflict`, …)",
        "413" => "The body is over its size limit (`payload-too-large`)",
        "415" => "The body is not JSON (`unsupported-media-type`)",
        "422" => "Well-formed but invalid: the problem's `field` says which",
        _ => "See the problem document",
    }
}

/// A page's link to the next: the same list (its path parameters as asked), `cursor` from the
/// page's `next_cursor`.
fn next_page_link(path: &str, operation_id: &str) -> utoipa::openapi::link::Link {
    let path_params = path
        .split('/')
        .filter_map(|seg| seg.strip_prefix('{')?.strip_suffix('}'));
    path_params
        .fold(LinkBuilder::new().operation_id(operation_id), |b, name| {
            b.parameter(name, format!("$request.path.{name}"))
        })
        .parameter("cursor", "$response.body#/next_cursor")
        .description("The next page (while `next_cursor` is not null)")
        .build()
}

/// OpenAPI links: from each created (or returned) resource to the operations that read or
/// act on it, so stateful clients can chain them.
fn links_of(operation_id: &str) -> Vec<(&'static str, utoipa::openapi::link::Link)> {
    let link = |op: &str, params: &[(&str, &str)]| {
        params
            .iter()
            .fold(LinkBuilder::new().operation_id(op), |b, (n, v)| {
                b.parameter(*n, *v)
            })
            .build()
    };
    const REG: (&str, &str) = ("registration", "$response.body#/registration");
    const SERIAL: (&str, &str) = ("serial", "$response.body#/serial");
    const UNIT: (&str, &str) = ("serial", "$response.body#/unit_serial");
    const VERSION: (&str, &str) = ("version", "$response.body#/version");
    const PUBLISHED_UNIT: (&str, &str) = ("serial", "$response.body#/published/unit_serial");
    const PUBLISHED_VERSION: (&str, &str) = ("version", "$response.body#/published/version");
    match operation_id {
        "create_aircraft" => vec![("GetAircraft", link("get_aircraft", &[REG]))],
        "create_unit" => vec![
            ("GetUnit", link("get_unit", &[SERIAL])),
            ("ListFlights", link("list_flights", &[SERIAL])),
            ("PowerUp", link("power_up", &[SERIAL])),
            ("History", link("history", &[SERIAL])),
            ("Trend", link("trend", &[SERIAL])),
            ("UnitAudit", link("unit_audit", &[SERIAL])),
            ("Upload", link("upload", &[SERIAL])),
            ("Propose", link("propose", &[SERIAL])),
            ("Install", link("put_installation", &[SERIAL])),
            ("Reset", link("reset_event", &[SERIAL])),
        ],
        "upload" => vec![
            (
                "GetFlight",
                link("get_flight", &[("id", "$response.body#/id")]),
            ),
            ("ListFlights", link("list_flights", &[UNIT])),
        ],
        "propose" => vec![
            (
                "GetCompensation",
                link("get_compensation", &[UNIT, VERSION]),
            ),
            ("Publish", link("publish", &[UNIT, VERSION])),
            ("Revoke", link("revoke", &[UNIT, VERSION])),
            ("History", link("history", &[UNIT])),
        ],
        "publish" => vec![
            (
                "GetCompensation",
                link("get_compensation", &[UNIT, VERSION]),
            ),
            ("Approve", link("approve", &[UNIT, VERSION])),
            ("Revoke", link("revoke", &[UNIT, VERSION])),
            ("PowerUp", link("power_up", &[UNIT])),
        ],
        "reset_event" => vec![
            (
                "GetCompensation",
                link("get_compensation", &[PUBLISHED_UNIT, PUBLISHED_VERSION]),
            ),
            ("Trend", link("trend", &[UNIT])),
        ],
        "create_key" => vec![(
            "GetKey",
            link("get_key", &[("id", "$response.body#/key/id")]),
        )],
        _ => Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use serde_json::Value;

    /// The bounds the document declares are written as literals in the schema attributes;
    /// this holds them to the constants the handlers check against.
    #[test]
    fn declared_bounds_are_the_handlers_own() {
        let doc: Value = serde_json::from_str(&super::super::openapi_document()).unwrap();
        let schema = |name: &str, field: &str| {
            doc["components"]["schemas"][name]["properties"][field].clone()
        };
        let (g, a) = (
            super::super::routes::LIMIT_GYRO_DEG_H,
            super::super::routes::LIMIT_ACCEL_UG,
        );
        let gyro = schema("NewUnitJson", "limit_gyro_deg_h");
        assert_eq!(
            (gyro["minimum"].as_f64(), gyro["maximum"].as_f64()),
            (Some(g.0), Some(g.1))
        );
        let accel = schema("NewUnitJson", "limit_accel_ug");
        assert_eq!(
            (accel["minimum"].as_f64(), accel["maximum"].as_f64()),
            (Some(a.0), Some(a.1))
        );
        let max_name = super::super::extract::MAX_NAME_CHARS as u64;
        assert_eq!(
            schema("NewUnitJson", "part_number")["maxLength"].as_u64(),
            Some(max_name)
        );
        assert_eq!(
            schema("NewKeyJson", "name")["maxLength"].as_u64(),
            Some(super::super::keys::MAX_KEY_NAME_CHARS as u64)
        );
        let alerts = &doc["paths"]["/v1/fleet/alerts"]["get"]["parameters"];
        let aircraft = alerts
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == "aircraft")
            .unwrap();
        assert_eq!(aircraft["schema"]["maxLength"].as_u64(), Some(max_name));
        // The identifier pattern says what `is_identifier` accepts: 1–64 of A–Z a–z 0–9 - _ .,
        // starting with a letter or digit.
        let pattern = schema("NewAircraftJson", "registration")["pattern"]
            .as_str()
            .unwrap()
            .to_string();
        assert_eq!(pattern, crate::log::header::IDENTIFIER_PATTERN);
        for (s, ok) in [
            ("UR-PSA", true),
            ("a", true),
            ("-A", false),
            ("", false),
            ("A B", false),
        ] {
            assert_eq!(crate::log::header::is_identifier(s), ok, "{s}");
        }
        assert!(crate::log::header::is_identifier(&"A".repeat(64)));
        assert!(!crate::log::header::is_identifier(&"A".repeat(65)));
    }

    /// The conditionals name the bodies' own fields (a renamed field would leave a rule that
    /// constrains nothing), and the unit branch is keyed on the role the handler binds.
    #[test]
    fn cross_field_rules_name_real_fields() {
        let doc: Value = serde_json::from_str(&super::super::openapi_document()).unwrap();
        for name in ["NewKeyJson", "ProposeRequest"] {
            let schema = &doc["components"]["schemas"][name];
            let fields = schema["properties"].as_object().unwrap();
            for part in ["if", "then", "else"] {
                let rule = &schema[part];
                assert!(rule.is_object(), "{name} has no `{part}`");
                let named = rule["properties"].as_object().into_iter().flatten();
                let required = rule["required"].as_array().into_iter().flatten();
                for field in named
                    .map(|(k, _)| k.as_str())
                    .chain(required.filter_map(Value::as_str))
                {
                    assert!(fields.contains_key(field), "{name}.{part} names `{field}`");
                }
            }
        }
        assert_eq!(
            doc["components"]["schemas"]["NewKeyJson"]["if"]["properties"]["role"]["const"],
            super::super::auth::Role::Unit.as_str()
        );
    }
}

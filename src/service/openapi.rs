//! The OpenAPI document: the closed sets of strings the API speaks (their values come from the
//! code and the migrations' CHECKs that produce them), and the pass that completes every
//! operation after the routes exist — descriptions, problem responses, headers, security,
//! links from created resources to their reads, `servers`.
//!
//! The document is generated (`recal openapi`); `openapi/openapi.json` must equal it (drift
//! test), and it must pass `openapi-spec-validator` and `redocly lint` (scripts/openapi-lint).

use crate::service::access::roles::{self, Need};
use crate::service::access::route_table::need_of;
use crate::service::closed_sets::*;
use crate::service::http::problem::PROBLEM_JSON;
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

/// Every operation completed: the error responses every route can give, a description on every
/// response, the headers, security matching `access::route_table::POLICY`, links, and `servers`.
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
/// (`api::compensation::propose`). Not `oneOf`: its branches would overlap on optional properties, which
/// linters refuse and generators turn into extra models.
pub fn cross_field_rules(doc: &mut serde_json::Value) {
    let rules = [
        (
            "NewKeyJson",
            serde_json::json!({
                "if": {"properties": {"role": {"const": roles::Role::Unit.as_str()}}},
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
    if need_of(method, path) == Need::Public {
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

//! The one route table (service.md): which role each method and route needs. A route not
//! in it needs admin (fail closed); a test checks that every documented operation is in it.

use super::roles::{Need, Role};
use axum::http::{HeaderValue, Method};
use std::collections::HashMap;

/// The route table: (method, route template, need). Anything not listed needs admin (fail
/// closed); a test checks that every route of the OpenAPI document and the dashboard is listed.
pub const POLICY: &[(&str, &str, Need)] = {
    const ADMIN: Need = Need::Role(Role::Admin);
    const MAINTENANCE: Need = Need::Role(Role::Maintenance);
    const VIEWER: Need = Need::Role(Role::Viewer);
    const PUBLIC: Need = Need::Public;
    &[
        ("POST", "/v1/aircraft", ADMIN),
        ("GET", "/v1/aircraft", VIEWER),
        ("GET", "/v1/aircraft/{registration}", VIEWER),
        ("POST", "/v1/units", ADMIN),
        ("GET", "/v1/units", VIEWER),
        ("GET", "/v1/units/{serial}", VIEWER),
        ("PUT", "/v1/units/{serial}/installation", MAINTENANCE),
        ("POST", "/v1/units/{serial}/events", MAINTENANCE),
        (
            "POST",
            "/v1/units/{serial}/flights",
            Need::RoleOrOwnUnit(Role::Maintenance),
        ),
        ("GET", "/v1/units/{serial}/flights", VIEWER),
        ("GET", "/v1/flights/{id}", VIEWER),
        (
            "GET",
            "/v1/units/{serial}/compensation",
            Need::RoleOrOwnUnit(Role::Viewer),
        ),
        ("GET", "/v1/units/{serial}/compensation/history", VIEWER),
        ("GET", "/v1/units/{serial}/compensation/{version}", VIEWER),
        ("POST", "/v1/units/{serial}/compensation", MAINTENANCE),
        (
            "POST",
            "/v1/units/{serial}/compensation/{version}/publish",
            MAINTENANCE,
        ),
        (
            "POST",
            "/v1/units/{serial}/compensation/{version}/approve",
            MAINTENANCE,
        ),
        (
            "POST",
            "/v1/units/{serial}/compensation/{version}/revoke",
            MAINTENANCE,
        ),
        ("GET", "/v1/units/{serial}/trend", VIEWER),
        ("GET", "/v1/units/{serial}/audit", VIEWER),
        ("GET", "/v1/fleet/trends", VIEWER),
        ("GET", "/v1/fleet/alerts", VIEWER),
        ("GET", "/v1/audit", ADMIN),
        ("POST", "/v1/keys", ADMIN),
        ("GET", "/v1/keys", ADMIN),
        ("GET", "/v1/keys/{id}", ADMIN),
        ("DELETE", "/v1/keys/{id}", ADMIN),
        ("GET", "/v1/signing-key", PUBLIC),
        ("GET", "/openapi.json", PUBLIC),
        ("GET", "/healthz", PUBLIC),
        ("GET", "/readyz", PUBLIC),
        ("GET", "/metrics", PUBLIC),
        ("GET", "/", VIEWER),
        ("GET", "/ui/units/{serial}", VIEWER),
        ("GET", "/ui/flights/{id}", VIEWER),
        (
            "GET",
            "/ui/units/{serial}/compensation/{version}/certificate",
            VIEWER,
        ),
        (
            "POST",
            "/ui/units/{serial}/compensation/{version}/publish",
            MAINTENANCE,
        ),
        (
            "POST",
            "/ui/units/{serial}/compensation/{version}/approve",
            MAINTENANCE,
        ),
        ("GET", "/ui/sign-in", PUBLIC),
        ("POST", "/ui/sign-in", PUBLIC),
        ("POST", "/ui/sign-out", PUBLIC),
    ]
};

/// One route template of [`POLICY`]: its methods with their needs, and its `Allow` header.
pub struct RouteRule {
    pub route: &'static str,
    methods: Vec<(&'static str, Need)>,
    pub allow: HeaderValue,
}

impl RouteRule {
    /// The methods the route answers, for `Allow` (HEAD wherever GET, OPTIONS everywhere).
    fn allowed_methods(&self) -> String {
        let mut methods: Vec<&str> = self.methods.iter().map(|(m, _)| *m).collect();
        if methods.contains(&"GET") {
            methods.push("HEAD");
        }
        methods.push("OPTIONS");
        methods.join(", ")
    }

    /// The need of `method` here (HEAD is a GET without its body: the same rule); `None`
    /// when the route does not have the method.
    pub fn need(&self, method: &Method) -> Option<Need> {
        let m = if method == Method::HEAD {
            "GET"
        } else {
            method.as_str()
        };
        self.methods
            .iter()
            .find(|(pm, _)| *pm == m)
            .map(|(_, n)| *n)
    }
}

/// [`POLICY`] by route template, built once: every request looks its route up here (a hash
/// lookup, where a scan of the table per question cost a microsecond on the power-up path).
pub fn rule_of(route: &str) -> Option<&'static RouteRule> {
    static RULES: std::sync::LazyLock<HashMap<&'static str, RouteRule>> =
        std::sync::LazyLock::new(|| {
            let mut rules: HashMap<&'static str, RouteRule> = HashMap::new();
            for &(method, route, need) in POLICY {
                rules
                    .entry(route)
                    .or_insert_with(|| RouteRule {
                        route,
                        methods: Vec::new(),
                        allow: HeaderValue::from_static("OPTIONS"),
                    })
                    .methods
                    .push((method, need));
            }
            for rule in rules.values_mut() {
                rule.allow = HeaderValue::from_str(&rule.allowed_methods())
                    .unwrap_or(HeaderValue::from_static("OPTIONS"));
            }
            rules
        });
    RULES.get(route)
}

/// The need of a route; `/docs` and everything under it is public.
pub fn need_of(method: &Method, route: &str) -> Need {
    if route == "/docs" || route.starts_with("/docs/") {
        return Need::Public;
    }
    match rule_of(route).map(|r| r.need(method)) {
        Some(Some(n)) => n,
        // A known route asked with a method it does not have: `authorize` answers it (204 to
        // OPTIONS, else 405) with `Allow` — never an auth error.
        Some(None) => Need::Public,
        None => Need::Role(Role::Admin),
    }
}

/// Is this a dashboard page (where a session cookie is accepted)?
pub fn is_ui(path: &str) -> bool {
    path == "/" || path.starts_with("/ui/")
}

/// Public routes that no rate limit may close: health, and the sign-in page.
pub fn is_always_open(route: &str) -> bool {
    matches!(route, "/healthz" | "/readyz" | "/ui/sign-in")
}

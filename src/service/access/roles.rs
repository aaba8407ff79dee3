//! Who may do what: the roles (admin ⊃ maintenance ⊃ viewer; `unit` apart), the caller a
//! request carries once the middleware has established it, what a route needs, and the check
//! of the one against the other.

use crate::service::http::problem::ApiError;
use axum::http::{HeaderMap, StatusCode};

/// A role (service.md route table), as the store keeps it with each key.
pub use crate::store::Role;

impl Role {
    /// Roles nest: admin ⊃ maintenance ⊃ viewer; `unit` includes only itself.
    pub fn includes(self, need: Role) -> bool {
        let rank = |r: Role| match r {
            Role::Viewer => 1,
            Role::Maintenance => 2,
            Role::Admin => 3,
            Role::Unit => 0,
        };
        if self == Role::Unit || need == Role::Unit {
            return self == need;
        }
        rank(self) >= rank(need)
    }
}

/// Who is calling, as the middleware established it; handlers take it as an extractor.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Caller {
    /// Recorded as the "who" of the audit trail (the key's name).
    pub name: String,
    pub role: Role,
    /// `None` with auth off.
    pub key_id: Option<String>,
    /// For a `unit` key: its serial.
    pub unit_serial: Option<String>,
    /// For a dashboard session: the CSRF token its forms must carry.
    pub csrf: Option<String>,
}

impl Caller {
    /// With auth off every caller is an admin, named by the optional `X-Recal-Operator` header
    /// (so that second-person approval can still be exercised in a demo).
    pub fn operator(headers: &HeaderMap) -> Caller {
        let name = headers
            .get("x-recal-operator")
            .and_then(|v| v.to_str().ok())
            .filter(|v| !v.is_empty() && v.len() <= 128)
            .unwrap_or("operator")
            .to_string();
        Caller {
            name,
            role: Role::Admin,
            key_id: None,
            unit_serial: None,
            csrf: None,
        }
    }

    pub fn may(&self, need: Role) -> bool {
        self.role.includes(need)
    }

    /// Who this is to the four-eyes rule: the key id, never the free-text name (two keys may
    /// share a name); with auth off the operator named by `X-Recal-Operator`, which is then
    /// all that rule rests on (the start banner says so).
    pub fn identity(&self) -> String {
        match &self.key_id {
            Some(id) => format!("key:{id}"),
            None => format!("operator:{}", self.name),
        }
    }
}

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _state: &S,
    ) -> Result<Self, Self::Rejection> {
        parts
            .extensions
            .get::<Caller>()
            .cloned()
            .ok_or_else(|| ApiError::internal("the route has no access rule (no caller)"))
    }
}

/// What a route needs (service.md route table).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Need {
    Public,
    /// This role or one that includes it.
    Role(Role),
    /// This role, or a `unit` key of the route's `{serial}`.
    RoleOrOwnUnit(Role),
}

/// The route table's cell for this caller.
pub fn check(caller: &Caller, need: Need, serial: Option<&str>) -> Result<(), ApiError> {
    check_role(caller.role, caller.unit_serial.as_deref(), need, serial)
}

/// The route table's cell for a key of `role` (a `unit` key: of unit `own`), asking for the
/// route's `{serial}` when it has one.
pub fn check_role(
    role: Role,
    own: Option<&str>,
    need: Need,
    serial: Option<&str>,
) -> Result<(), ApiError> {
    let forbidden = |needed: Role| {
        ApiError::new(
            StatusCode::FORBIDDEN,
            "forbidden",
            format!(
                "this route needs the {} role; the key has {}",
                needed.as_str(),
                role.as_str()
            ),
        )
    };
    match need {
        Need::Public => Ok(()),
        Need::Role(r) if role.includes(r) => Ok(()),
        Need::Role(r) => Err(forbidden(r)),
        Need::RoleOrOwnUnit(_) if role == Role::Unit => match (serial, own) {
            (Some(asked), Some(own)) if asked == own => Ok(()),
            (Some(asked), _) => Err(no_such_unit(asked)),
            (None, _) => Err(forbidden(Role::Viewer)),
        },
        Need::RoleOrOwnUnit(r) if role.includes(r) => Ok(()),
        Need::RoleOrOwnUnit(r) => Err(forbidden(r)),
    }
}

/// The same answer as for a unit that does not exist (`api::common::unit_or_404`).
pub fn no_such_unit(serial: &str) -> ApiError {
    ApiError::not_found(format!("no unit with serial `{serial}`"))
}

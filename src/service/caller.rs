//! Who is calling: the one seam access control plugs into (hardening issue). Today every
//! caller is the anonymous operator; handlers take a [`Caller`] so that adding keys and roles
//! changes this extractor, not their logic.

use super::problem::ApiError;
use axum::extract::FromRequestParts;
use axum::http::request::Parts;

#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Caller {
    /// Recorded as proposer/publisher in the audit fields.
    pub name: String,
}

impl<S: Send + Sync> FromRequestParts<S> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, Self::Rejection> {
        // Until API keys exist, an optional `X-Recal-Operator` header names the person.
        let name = parts
            .headers
            .get("x-recal-operator")
            .and_then(|v| v.to_str().ok())
            .filter(|v| !v.is_empty() && v.len() <= 128)
            .unwrap_or("anonymous")
            .to_string();
        Ok(Caller { name })
    }
}

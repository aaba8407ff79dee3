//! API tokens: `recal_` + 64 hex digits (256 random bits from the OS), recognised by shape,
//! stored only as their SHA-256, read from `Authorization: Bearer`.

use axum::http::{HeaderMap, header};
use sha2::{Digest, Sha256};

/// Every token starts with this, so that a leaked one is recognisable (secret scanners).
pub const TOKEN_PREFIX: &str = "recal_";

/// A fresh token: the prefix and 256 random bits from the OS.
pub fn new_token() -> String {
    format!("{TOKEN_PREFIX}{}", crate::secret::random_hex32())
}

/// Does `s` have the shape of a token (so that `RECAL_ADMIN_TOKEN` is checked before use)?
pub fn is_token(s: &str) -> bool {
    s.strip_prefix(TOKEN_PREFIX).is_some_and(|h| {
        h.len() == 64
            && h.bytes()
                .all(|b| b.is_ascii_digit() || (b'a'..=b'f').contains(&b))
    })
}

pub fn sha256(s: &str) -> [u8; 32] {
    Sha256::digest(s.as_bytes()).into()
}

pub fn bearer(headers: &HeaderMap) -> Option<&str> {
    let v = headers.get(header::AUTHORIZATION)?.to_str().ok()?;
    let (scheme, token) = v.split_once(' ')?;
    scheme.eq_ignore_ascii_case("bearer").then(|| token.trim())
}

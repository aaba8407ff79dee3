//! The active keys: in memory by token hash (the power-up GET must stay fast), found in the
//! database on first use when made offline, compared in constant time; new key records and
//! the first start's admin key.

use super::roles::{Caller, Role};
use super::tokens::{TOKEN_PREFIX, bearer, is_token, new_token, sha256};
use crate::store::{ApiKey, Store, StoreResult, Timestamp};
use axum::http::HeaderMap;
use std::collections::HashMap;
use std::sync::{Arc, PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};
use subtle::ConstantTimeEq;

/// A key as the ring holds it (shared: a lookup per request copies a pointer, not strings).
#[derive(Clone, Debug)]
pub struct KeyInfo {
    pub id: String,
    pub hash: [u8; 32],
    pub role: Role,
    pub unit_serial: Option<String>,
    pub name: String,
}

impl KeyInfo {
    /// The caller this key stands for (`csrf`: a dashboard session's token).
    pub fn caller(&self, csrf: Option<String>) -> Caller {
        Caller {
            name: self.name.clone(),
            role: self.role,
            key_id: Some(self.id.clone()),
            unit_serial: self.unit_serial.clone(),
            csrf,
        }
    }

    fn of(k: &ApiKey) -> Option<KeyInfo> {
        let mut hash = [0u8; 32];
        hex::decode_to_slice(&k.token_sha256, &mut hash).ok()?;
        Some(KeyInfo {
            id: k.id.clone(),
            hash,
            role: k.role,
            unit_serial: k.unit_serial.as_ref().map(ToString::to_string),
            name: k.name.clone(),
        })
    }
}

/// The active keys in memory, by token hash. Keys made by `recal keys create` while the
/// service runs are found in the database on first use and then kept here.
#[derive(Default)]
pub struct KeyRing {
    by_hash: RwLock<HashMap<[u8; 32], Arc<KeyInfo>>>,
}

impl KeyRing {
    /// The map, even after a panic elsewhere poisoned the lock: no operation here can leave
    /// it half-changed (an insert, a retain, a read), and a key ring that stopped taking
    /// revocations on a poisoned lock would keep a revoked key working — the one failure
    /// it must never have.
    fn read(&self) -> RwLockReadGuard<'_, HashMap<[u8; 32], Arc<KeyInfo>>> {
        self.by_hash.read().unwrap_or_else(PoisonError::into_inner)
    }

    fn write(&self) -> RwLockWriteGuard<'_, HashMap<[u8; 32], Arc<KeyInfo>>> {
        self.by_hash.write().unwrap_or_else(PoisonError::into_inner)
    }

    pub fn load(keys: &[ApiKey]) -> KeyRing {
        let ring = KeyRing::default();
        for k in keys.iter().filter(|k| k.revoked_at.is_none()) {
            ring.insert(k);
        }
        ring
    }

    pub fn insert(&self, k: &ApiKey) {
        if let Some(info) = KeyInfo::of(k) {
            self.write().insert(info.hash, Arc::new(info));
        }
    }

    pub fn remove(&self, id: &str) {
        self.write().retain(|_, k| k.id != id);
    }

    pub fn by_id(&self, id: &str) -> Option<Arc<KeyInfo>> {
        self.read().values().find(|k| k.id == id).cloned()
    }

    /// The key of `token`, if active. The map is keyed by the token's SHA-256 (which leaks
    /// nothing usable about a token through timing); the stored hash is then compared in
    /// constant time all the same.
    fn lookup(&self, hash: &[u8; 32]) -> Option<Arc<KeyInfo>> {
        let m = self.read();
        let k = m.get(hash)?;
        bool::from(k.hash.ct_eq(hash)).then(|| k.clone())
    }
}

/// A well-formed bearer token's SHA-256, taken once per request at admission (the extension
/// `authorize` then finds) rather than once per layer that asks who is calling.
#[derive(Clone, Copy, Debug)]
pub struct TokenHash(pub [u8; 32]);

impl TokenHash {
    /// The hash of the request's bearer token, if it has a well-formed one.
    pub fn of_headers(headers: &HeaderMap) -> Option<TokenHash> {
        Self::of_token(bearer(headers)?)
    }

    pub fn of_token(token: &str) -> Option<TokenHash> {
        is_token(token).then(|| TokenHash(sha256(token)))
    }
}

/// Finds the active key of a token: the ring first, then the database (keys made offline).
pub async fn key_of_token(
    ring: &KeyRing,
    store: &dyn Store,
    token: &str,
) -> StoreResult<Option<Arc<KeyInfo>>> {
    match TokenHash::of_token(token) {
        Some(hash) => key_of_hash(ring, store, hash).await,
        None => Ok(None),
    }
}

/// [`key_of_token`] from the token's hash.
pub async fn key_of_hash(
    ring: &KeyRing,
    store: &dyn Store,
    TokenHash(hash): TokenHash,
) -> StoreResult<Option<Arc<KeyInfo>>> {
    if let Some(k) = ring.lookup(&hash) {
        return Ok(Some(k));
    }
    let Some(k) = store.find_key(&hex::encode(hash)).await? else {
        return Ok(None);
    };
    if k.revoked_at.is_some() {
        return Ok(None);
    }
    ring.insert(&k);
    Ok(ring.lookup(&hash))
}

/// A new key record for `token` (its hash, prefix and a fresh id).
pub fn new_key(
    token: &str,
    role: Role,
    unit_serial: Option<crate::store::Serial>,
    name: &str,
    by: &str,
) -> ApiKey {
    ApiKey {
        id: format!("key_{}", hex::encode(crate::secret::random_bytes::<6>())),
        token_sha256: hex::encode(sha256(token)),
        token_prefix: token.chars().take(TOKEN_PREFIX.len() + 6).collect(),
        role,
        unit_serial,
        name: name.into(),
        created_by: by.into(),
        created_at: Timestamp::now(),
        revoked_at: None,
        revoked_by: None,
    }
}

/// The id of the active key a request's bearer token names, from the ring alone (admission
/// counts a request against its key before authentication; unknown tokens count against
/// the address).
pub fn known_key_id(ring: &KeyRing, hash: &TokenHash) -> Option<String> {
    known_key(ring, hash).map(|k| k.id.clone())
}

/// The key of a token hash when the ring holds it (no database read).
pub fn known_key(ring: &KeyRing, hash: &TokenHash) -> Option<Arc<KeyInfo>> {
    ring.lookup(&hash.0)
}

/// First start with auth on and no keys at all: creates the admin key of `RECAL_ADMIN_TOKEN`,
/// or of a fresh token, and returns the fresh token (to print once).
pub async fn bootstrap_admin(
    store: &dyn Store,
    given: Option<&str>,
) -> anyhow::Result<Option<String>> {
    if !store.list_keys().await?.is_empty() {
        return Ok(None);
    }
    let (token, fresh) = match given {
        Some(t) if is_token(t) => (t.to_string(), false),
        Some(_) => anyhow::bail!(
            "RECAL_ADMIN_TOKEN must be `{TOKEN_PREFIX}` followed by 64 lowercase hex digits"
        ),
        None => (new_token(), true),
    };
    let key = new_key(&token, Role::Admin, None, "admin", "recal (first start)");
    store.create_key(&key).await?;
    Ok(fresh.then_some(token))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn key(id: &str, token: &str) -> ApiKey {
        let mut k = new_key(token, Role::Viewer, None, id, "test");
        k.id = id.into();
        k
    }

    /// A panic while the lock was held (elsewhere, any time) does not stop the ring: a revoked
    /// key is still removed and a live one still found.
    #[test]
    fn a_poisoned_ring_still_revokes_and_finds_keys() {
        let (t1, t2) = (new_token(), new_token());
        let ring = std::sync::Arc::new(KeyRing::load(&[key("k1", &t1), key("k2", &t2)]));
        let poisoner = ring.clone();
        let _ = std::thread::spawn(move || {
            let _guard = poisoner.by_hash.write();
            panic!("poisons the lock");
        })
        .join();
        assert!(ring.by_hash.is_poisoned());
        ring.remove("k1");
        assert!(ring.by_id("k1").is_none());
        assert!(ring.lookup(&sha256(&t1)).is_none());
        assert_eq!(
            ring.lookup(&sha256(&t2)).map(|k| k.id.clone()),
            Some("k2".into())
        );
    }
}

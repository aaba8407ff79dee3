//! The power-up read path: each unit's latest published compensation set, signed and
//! serialised once, with its strong ETag, held in memory and replaced right after every
//! publish and revoke.

use crate::service::compensation::signing_keys::SigningKeys;
use crate::service::http::problem::ApiError;
use crate::service::wire::{CompensationJson, SignatureJson};
use crate::signing::SignedFields;
use crate::store::{CompensationSet, Timestamp};
use axum::http::HeaderValue;
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::sync::{Arc, PoisonError, RwLock, RwLockReadGuard, RwLockWriteGuard};

/// A ready-to-send compensation set.
#[derive(Debug)]
pub struct CachedSet {
    pub version: i64,
    /// When its signature is renewed (Unix s): half its validity after it was issued.
    pub renew_at_unix_s: i64,
    /// The set it was made from, to sign it again.
    set: CompensationSet,
    /// Strong ETag, quoted, and as the header it is sent in (made once, not per read).
    pub etag: String,
    pub etag_header: HeaderValue,
    pub body: bytes::Bytes,
    /// When a request naming a newer version last made this replica ask the store and the
    /// store knew none (Unix ms; 0: never): until [`STORE_ASKED_AT_MOST_EVERY_MS`] has passed,
    /// such a claim is not worth another read — the change feed brings a real one sooner.
    store_checked_ms: std::sync::atomic::AtomicI64,
}

/// How often a claim of a newer version than cached (`If-None-Match`) may send one unit's
/// power-up read to the store: a caller repeating a made-up version costs one read per this,
/// not one per request.
pub const STORE_ASKED_AT_MOST_EVERY_MS: i64 = 500;

impl CachedSet {
    /// Whether the request's `If-None-Match` names a version newer than this one: the unit
    /// was served it by a replica whose cache is ahead of this one's, so that this one asks
    /// the store before answering rather than send a unit an older version.
    pub fn behind(&self, headers: &axum::http::HeaderMap) -> bool {
        headers
            .get_all(axum::http::header::IF_NONE_MATCH)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(','))
            .filter_map(etag_version)
            .any(|v| v > self.version)
            && Timestamp::now().unix_ms() - self.store_checked_ms.load(Ordering::Relaxed)
                >= STORE_ASKED_AT_MOST_EVERY_MS
    }

    /// The store was asked for this unit's newest set and answered this one.
    pub fn mark_store_checked(&self) {
        self.store_checked_ms
            .store(Timestamp::now().unix_ms(), Ordering::Relaxed);
    }
}

/// The version an ETag of ours names (`"<version>-<content>-<issued>"`, `W/` ignored).
fn etag_version(tag: &str) -> Option<i64> {
    let opaque = tag.trim().trim_start_matches("W/").strip_prefix('"')?;
    opaque.split('-').next()?.parse().ok()
}

/// A published set that could not be made ready to send (serialising it failed). Its unit
/// has no entry then, so that its power-up read asks the store again and reports the failure
/// instead of serving an older set.
#[derive(Debug, thiserror::Error)]
#[error("compensation set {serial} version {version} could not be serialised: {source}")]
pub struct CacheError {
    serial: String,
    version: i64,
    #[source]
    source: serde_json::Error,
}

impl From<CacheError> for ApiError {
    fn from(e: CacheError) -> Self {
        tracing::error!(error = %e, "power-up cache");
        ApiError::internal(e.to_string())
    }
}

pub struct CompensationCache {
    by_serial: RwLock<HashMap<String, Arc<CachedSet>>>,
    signer: Arc<SigningKeys>,
    validity_s: i64,
}

impl CompensationCache {
    pub fn new(signer: Arc<SigningKeys>, validity_days: u32) -> Self {
        Self {
            by_serial: RwLock::default(),
            signer,
            validity_s: i64::from(validity_days) * 86_400,
        }
    }

    /// The map, also after a panic elsewhere while it was held: every change to it is one
    /// `insert` or `remove`, so a poisoned lock still guards a whole map — and refusing it
    /// would serve no unit its set.
    fn map(&self) -> RwLockReadGuard<'_, HashMap<String, Arc<CachedSet>>> {
        self.by_serial
            .read()
            .unwrap_or_else(PoisonError::into_inner)
    }

    fn map_mut(&self) -> RwLockWriteGuard<'_, HashMap<String, Arc<CachedSet>>> {
        self.by_serial
            .write()
            .unwrap_or_else(PoisonError::into_inner)
    }

    /// What unit `serial` is served now; a signature past half its validity is renewed
    /// first, so that a set served is never within half a validity of its expiry.
    pub fn get(&self, serial: &str) -> Option<Arc<CachedSet>> {
        let cached = self.map().get(serial).cloned()?;
        if Timestamp::now().unix_s() < cached.renew_at_unix_s {
            return Some(cached);
        }
        // Only a serialisation failure can refuse it, and that set was serialised before.
        Some(self.put(&cached.set).unwrap_or(cached))
    }

    /// The signature of a published set: issued at the publish, or at the start of the
    /// current renewal period after it, expiring `validity` later (deterministic for a given
    /// period, so that every replica and every read in it carries the same signature).
    fn signature(&self, json: &CompensationJson, set: &CompensationSet) -> Option<SignatureJson> {
        let published = set.published_at?;
        let issued = issued_at(published, Timestamp::now(), self.validity_s);
        let expires = issued + time::Duration::seconds(self.validity_s);
        let mut f = SignedFields {
            unit_serial: json.unit_serial.clone(),
            version: u64::try_from(json.version).ok()?,
            issued_at_unix_s: issued.unix_s(),
            expires_at_unix_s: expires.unix_s(),
            gyro_deg_h: set.gyro_deg_h,
            accel_ug: set.accel_ug,
            key_id: String::new(),
        };
        let sig = self.signer.sign(&mut f);
        Some(SignatureJson {
            algorithm: crate::signing::ALGORITHM.into(),
            layout: "recal-compensation-v1".into(),
            key_id: f.key_id,
            issued_at: issued,
            issued_at_unix_s: f.issued_at_unix_s,
            expires_at: expires,
            expires_at_unix_s: f.expires_at_unix_s,
            signature_hex: hex::encode(sig),
        })
    }

    /// Puts the unit's latest published set (never replaces a newer version by an older one)
    /// and returns what the unit is now served.
    pub fn put(&self, set: &CompensationSet) -> Result<Arc<CachedSet>, CacheError> {
        let mut json = CompensationJson::from(set);
        // A unit applies the values; the as-found record is for people (the set's own read).
        json.as_found = None;
        json.signature = self.signature(&json, set);
        let body = match serde_json::to_vec(&json) {
            Ok(b) => bytes::Bytes::from(b),
            Err(source) => {
                self.map_mut().remove(set.unit_serial.as_str());
                return Err(CacheError {
                    serial: set.unit_serial.to_string(),
                    version: set.version,
                    source,
                });
            }
        };
        // Hex digits only, whatever the stored hash holds: the ETag is always a valid header.
        let content: String = set
            .content_sha256
            .chars()
            .filter(char::is_ascii_alphanumeric)
            .take(16)
            .collect();
        // The issue time is in the tag: a renewed signature is a new representation, which a
        // unit holding the old one fetches instead of hearing 304.
        let issued = json.signature.as_ref().map_or(0, |g| g.issued_at_unix_s);
        let etag = format!("\"{}-{content}-{issued:x}\"", set.version);
        let cached = Arc::new(CachedSet {
            version: set.version,
            renew_at_unix_s: json
                .signature
                .as_ref()
                .map_or(i64::MAX, |g| g.issued_at_unix_s + self.validity_s / 2),
            set: set.clone(),
            etag_header: HeaderValue::from_str(&etag)
                .unwrap_or_else(|_| HeaderValue::from_static("\"\"")),
            etag,
            body,
            store_checked_ms: std::sync::atomic::AtomicI64::new(0),
        });
        let mut m = self.map_mut();
        match m.get(set.unit_serial.as_str()) {
            Some(old) if old.version > set.version => Ok(old.clone()),
            _ => {
                m.insert(set.unit_serial.to_string(), cached.clone());
                Ok(cached)
            }
        }
    }
}

/// When a set published at `published` is signed as of `now`: at the publish, then anew every
/// half validity (a validity of `validity_s` seconds).
pub fn issued_at(published: Timestamp, now: Timestamp, validity_s: i64) -> Timestamp {
    let period = (validity_s / 2).max(1);
    let periods = (now.unix_s() - published.unix_s()).max(0) / period;
    published + time::Duration::seconds(periods * period)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_signature_is_renewed_every_half_validity_and_never_served_near_expiry() {
        let published = Timestamp::from_unix_ms(1_800_000_000_000);
        let validity = 30 * 86_400;
        let at = |s: i64| Timestamp::from_unix_ms(1_800_000_000_000 + s * 1000);
        assert_eq!(issued_at(published, published, validity), published);
        assert_eq!(
            issued_at(published, at(15 * 86_400 - 1), validity),
            published
        );
        assert_eq!(
            issued_at(published, at(15 * 86_400), validity),
            at(15 * 86_400)
        );
        for days in [0, 1, 14, 15, 29, 31, 100, 365] {
            let now = at(days * 86_400 + 3_600);
            let issued = issued_at(published, now, validity);
            let left = issued.unix_s() + validity - now.unix_s();
            assert!(
                left > validity / 2 && issued <= now,
                "{days} days after the publish: {left} s of validity left"
            );
        }
        // A clock behind the publish signs as of the publish.
        assert_eq!(issued_at(published, at(-60), validity), published);
    }

    #[test]
    fn only_our_etags_name_a_version_and_foreign_ones_never_do() {
        assert_eq!(etag_version("\"12-abcdef0123456789-65f0\""), Some(12));
        assert_eq!(etag_version(" W/\"3-ab-0\" "), Some(3));
        for foreign in ["*", "\"\"", "\"abc\"", "12-ab-0", "\"-1x\"", ""] {
            assert_eq!(etag_version(foreign), None, "{foreign}");
        }
    }
}

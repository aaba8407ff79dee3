//! The power-up read path: each unit's latest published compensation set, signed and
//! serialised once, with its strong ETag, held in memory and replaced right after every
//! publish and revoke.

use crate::service::compensation::signing_keys::SigningKeys;
use crate::service::wire::{CompensationJson, SignatureJson};
use crate::signing::SignedFields;
use crate::store::CompensationSet;
use std::collections::HashMap;
use std::sync::{Arc, RwLock};
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;

/// A ready-to-send compensation set.
#[derive(Clone, Debug)]
pub struct CachedSet {
    pub version: i64,
    /// Strong ETag, quoted.
    pub etag: String,
    pub body: bytes::Bytes,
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

    pub fn get(&self, serial: &str) -> Option<Arc<CachedSet>> {
        self.by_serial.read().ok()?.get(serial).cloned()
    }

    /// The signature of a published set: issued when it was published, expiring `validity`
    /// later (deterministic, so the same set always carries the same signature).
    fn signature(&self, json: &CompensationJson, set: &CompensationSet) -> Option<SignatureJson> {
        let issued = OffsetDateTime::parse(set.published_at.as_deref()?, &Rfc3339).ok()?;
        let expires = issued + time::Duration::seconds(self.validity_s);
        let mut f = SignedFields {
            unit_serial: json.unit_serial.clone(),
            version: u64::try_from(json.version).ok()?,
            issued_at_unix_s: issued.unix_timestamp(),
            expires_at_unix_s: expires.unix_timestamp(),
            gyro_deg_h: set.gyro_deg_h,
            accel_ug: set.accel_ug,
            key_id: String::new(),
        };
        let sig = self.signer.sign(&mut f);
        Some(SignatureJson {
            algorithm: crate::signing::ALGORITHM.into(),
            layout: "recal-compensation-v1".into(),
            key_id: f.key_id,
            issued_at: issued.format(&Rfc3339).ok()?,
            issued_at_unix_s: f.issued_at_unix_s,
            expires_at: expires.format(&Rfc3339).ok()?,
            expires_at_unix_s: f.expires_at_unix_s,
            signature_hex: hex::encode(sig),
        })
    }

    /// Puts the unit's latest published set (never replaces a newer version by an older one).
    pub fn put(&self, set: &CompensationSet) {
        let mut json = CompensationJson::from(set);
        json.signature = self.signature(&json, set);
        let body = bytes::Bytes::from(serde_json::to_vec(&json).unwrap_or_default());
        let cached = Arc::new(CachedSet {
            version: set.version,
            etag: format!(
                "\"{}-{}\"",
                set.version,
                &set.content_sha256[..16.min(set.content_sha256.len())]
            ),
            body,
        });
        if let Ok(mut m) = self.by_serial.write() {
            match m.get(&set.unit_serial) {
                Some(old) if old.version > set.version => {}
                _ => {
                    m.insert(set.unit_serial.clone(), cached);
                }
            }
        }
    }
}

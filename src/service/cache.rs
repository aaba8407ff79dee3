//! The power-up read path: each unit's latest published compensation set, serialised once,
//! with its strong ETag, held in memory and replaced right after every publish and revoke.

use crate::store::CompensationSet;
use std::collections::HashMap;
use std::sync::{Arc, RwLock};

/// A ready-to-send compensation set.
#[derive(Clone, Debug)]
pub struct CachedSet {
    pub version: i64,
    /// Strong ETag, quoted.
    pub etag: String,
    pub body: bytes::Bytes,
}

#[derive(Default)]
pub struct CompensationCache {
    by_serial: RwLock<HashMap<String, Arc<CachedSet>>>,
}

impl CompensationCache {
    pub fn get(&self, serial: &str) -> Option<Arc<CachedSet>> {
        self.by_serial.read().ok()?.get(serial).cloned()
    }

    /// Puts the unit's latest published set (never replaces a newer version by an older one).
    pub fn put(&self, set: &CompensationSet) {
        let json = super::wire::CompensationJson::from(set);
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

//! Signed compensation sets (TUF-style: signed, versioned, expiring): the fixed little-endian
//! layout that is signed, Ed25519 signing and the check a unit makes at power-up. Pure: no I/O
//! (the service keeps the key files; `docs/compensation-signing.md` documents the layout).
//!
//! Layout, version 1, all integers little-endian:
//!
//! | bytes | field |
//! |---|---|
//! | 8 | magic `RCALCOMP` |
//! | 2 | layout version `1` (u16) |
//! | 2 + n | unit serial: length n (u16), then n bytes UTF-8 |
//! | 8 | compensation version (u64) |
//! | 8 | issued at, Unix seconds (i64) |
//! | 8 | expires at, Unix seconds (i64) |
//! | 48 | gyro X, Y, Z [°/h], accel X, Y, Z [µg] (6 × f64, IEEE 754) |
//! | 1 + k | key id: length k (u8), then k bytes ASCII |

use ed25519_dalek::{Signature, Signer, SigningKey, Verifier, VerifyingKey};
use sha2::{Digest, Sha256};

pub const MAGIC: &[u8; 8] = b"RCALCOMP";
pub const LAYOUT_VERSION: u16 = 1;
pub const ALGORITHM: &str = "ed25519";

/// Everything a signature covers.
#[derive(Clone, Debug, PartialEq)]
pub struct SignedFields {
    pub unit_serial: String,
    pub version: u64,
    pub issued_at_unix_s: i64,
    pub expires_at_unix_s: i64,
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
    pub key_id: String,
}

/// The bytes that are signed (layout version 1, see the module table).
pub fn layout(f: &SignedFields) -> Vec<u8> {
    let serial = f.unit_serial.as_bytes();
    let key_id = f.key_id.as_bytes();
    let mut b = Vec::with_capacity(8 + 2 + 2 + serial.len() + 24 + 48 + 1 + key_id.len());
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&LAYOUT_VERSION.to_le_bytes());
    let serial_len = u16::try_from(serial.len()).unwrap_or(u16::MAX);
    b.extend_from_slice(&serial_len.to_le_bytes());
    b.extend_from_slice(&serial[..usize::from(serial_len)]);
    b.extend_from_slice(&f.version.to_le_bytes());
    b.extend_from_slice(&f.issued_at_unix_s.to_le_bytes());
    b.extend_from_slice(&f.expires_at_unix_s.to_le_bytes());
    for v in f.gyro_deg_h.iter().chain(&f.accel_ug) {
        b.extend_from_slice(&v.to_le_bytes());
    }
    let key_id_len = u8::try_from(key_id.len()).unwrap_or(u8::MAX);
    b.push(key_id_len);
    b.extend_from_slice(&key_id[..usize::from(key_id_len)]);
    b
}

/// A key's id: the first 16 hex digits of the SHA-256 of its public key.
pub fn key_id_of(public: &VerifyingKey) -> String {
    hex::encode(Sha256::digest(public.as_bytes()))[..16].to_string()
}

/// A signing key from its 32-byte seed.
pub fn signing_key(seed: &[u8; 32]) -> SigningKey {
    SigningKey::from_bytes(seed)
}

/// The detached signature of `f` (whose `key_id` must be that of `key`).
pub fn sign(key: &SigningKey, f: &SignedFields) -> [u8; 64] {
    key.sign(&layout(f)).to_bytes()
}

/// What a unit concludes about a set.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Signature good, not expired, not older than what the unit holds.
    Valid,
    /// Signature good but past its expiry: usable, flagged (a frozen feed shows up here).
    Expired { expired_at_unix_s: i64 },
    /// Signature good but signed for another unit (a set copied from a neighbour).
    OtherUnit { serial: String, expected: String },
    /// Signature good but its version is older than the one the unit already has.
    Rollback { version: u64, held: u64 },
    /// No trusted key has this id.
    UnknownKey { key_id: String },
    /// The signature does not match the fields: tampered (or not ours).
    BadSignature,
}

/// What the unit checking a set knows of itself.
#[derive(Clone, Debug, PartialEq)]
pub struct Holder<'a> {
    /// Its own serial: a set signed for another unit is refused.
    pub unit_serial: &'a str,
    /// The version it holds now: an older set is a rollback.
    pub held_version: Option<u64>,
    pub now_unix_s: i64,
}

/// Verifies `f` against the trusted keys (by id) for the unit `holder`: signature, then the
/// unit it was signed for, then rollback, then expiry.
pub fn verify(
    f: &SignedFields,
    signature: &[u8; 64],
    trusted: &[VerifyingKey],
    holder: &Holder<'_>,
) -> Verdict {
    let Some(key) = trusted.iter().find(|k| key_id_of(k) == f.key_id) else {
        return Verdict::UnknownKey {
            key_id: f.key_id.clone(),
        };
    };
    if key
        .verify(&layout(f), &Signature::from_bytes(signature))
        .is_err()
    {
        return Verdict::BadSignature;
    }
    if f.unit_serial != holder.unit_serial {
        return Verdict::OtherUnit {
            serial: f.unit_serial.clone(),
            expected: holder.unit_serial.to_string(),
        };
    }
    if let Some(held) = holder.held_version.filter(|h| f.version < *h) {
        return Verdict::Rollback {
            version: f.version,
            held,
        };
    }
    if holder.now_unix_s >= f.expires_at_unix_s {
        return Verdict::Expired {
            expired_at_unix_s: f.expires_at_unix_s,
        };
    }
    Verdict::Valid
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fields(key: &SigningKey) -> SignedFields {
        SignedFields {
            unit_serial: "SN-000123".into(),
            version: 7,
            issued_at_unix_s: 1_800_000_000,
            expires_at_unix_s: 1_800_000_000 + 30 * 86_400,
            gyro_deg_h: [0.01, -0.007, 0.005],
            accel_ug: [-30.0, 0.0, 50.0],
            key_id: key_id_of(&key.verifying_key()),
        }
    }

    #[test]
    fn the_layout_has_the_documented_size_and_fields_in_order() {
        let k = signing_key(&[7; 32]);
        let f = fields(&k);
        let b = layout(&f);
        assert_eq!(b.len(), 8 + 2 + 2 + 9 + 8 + 8 + 8 + 48 + 1 + 16);
        assert_eq!(&b[..8], MAGIC);
        assert_eq!(&b[12..21], b"SN-000123");
        assert_eq!(u64::from_le_bytes(b[21..29].try_into().unwrap()), 7);
        assert_eq!(f64::from_le_bytes(b[45..53].try_into().unwrap()), 0.01);
    }

    #[test]
    fn tampering_another_unit_rollback_expiry_and_rotation_are_each_told_apart() {
        let old = signing_key(&[1; 32]);
        let new = signing_key(&[2; 32]);
        let trusted = [old.verifying_key(), new.verifying_key()];
        let f = fields(&old);
        let sig = sign(&old, &f);
        let now = f.issued_at_unix_s + 10;
        let holder = |held_version: Option<u64>, now_unix_s: i64| Holder {
            unit_serial: "SN-000123",
            held_version,
            now_unix_s,
        };
        assert_eq!(
            verify(&f, &sig, &trusted, &holder(Some(6), now)),
            Verdict::Valid
        );
        let mut t = f.clone();
        t.accel_ug[0] += 1e-9;
        assert_eq!(
            verify(&t, &sig, &trusted, &holder(None, now)),
            Verdict::BadSignature
        );
        // A good signature for another unit: refused by the unit that checks it.
        let neighbour = Holder {
            unit_serial: "SN-000124",
            ..holder(None, now)
        };
        assert_eq!(
            verify(&f, &sig, &trusted, &neighbour),
            Verdict::OtherUnit {
                serial: "SN-000123".into(),
                expected: "SN-000124".into()
            }
        );
        assert_eq!(
            verify(&f, &sig, &trusted, &holder(Some(8), now)),
            Verdict::Rollback {
                version: 7,
                held: 8
            }
        );
        assert!(matches!(
            verify(&f, &sig, &trusted, &holder(None, f.expires_at_unix_s)),
            Verdict::Expired { .. }
        ));
        // Rotated: a set signed with the new key is accepted by its id, the old still too.
        let mut g = fields(&new);
        g.version = 8;
        assert_eq!(
            verify(&g, &sign(&new, &g), &trusted, &holder(Some(7), now)),
            Verdict::Valid
        );
        assert!(matches!(
            verify(&g, &sign(&new, &g), &trusted[..1], &holder(None, now)),
            Verdict::UnknownKey { .. }
        ));
        // A signature by another key under this key's id is refused.
        assert_eq!(
            verify(&f, &sign(&new, &f), &trusted, &holder(None, now)),
            Verdict::BadSignature
        );
    }
}

//! `recal verify-compensation FILE --unit-serial SN --public-key KEY`: checks a compensation
//! set as served at power-up, offline, as the unit `SN` would — signature by key id, the unit
//! it was signed for, rollback against the version the unit holds, expiry — and prints only
//! what the signature covers (times from the signed `*_unix_s` fields, never the display
//! strings beside them). Exit 0 valid, 3 valid but expired (usable, flagged), 4 refused
//! (tampered, unknown key, rollback), 5 signed for another unit.

use crate::service::wire::{CompensationJson, SigningKeysJson};
use crate::signing::{self, Verdict};
use anyhow::{Context, Result, bail};
use ed25519_dalek::VerifyingKey;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct VerifyArgs {
    /// The set as `GET /v1/units/{serial}/compensation` served it (JSON).
    file: PathBuf,
    /// A trusted public key: 64 hex digits, or a file holding them or the JSON of
    /// `GET /v1/signing-key` (every key in it). Repeat for several.
    #[arg(long = "public-key", required = true)]
    public_key: Vec<String>,
    /// The serial of the unit that would apply the set: a set signed for another is refused.
    #[arg(long, required = true)]
    unit_serial: String,
    /// The version the unit holds now: an older set is refused as a rollback.
    #[arg(long)]
    held_version: Option<u64>,
    /// Check as of this instant (RFC 3339; default now).
    #[arg(long)]
    now: Option<String>,
}

fn parse_key(hex_key: &str) -> Result<VerifyingKey> {
    let mut b = [0u8; 32];
    hex::decode_to_slice(hex_key.trim(), &mut b).context("a public key is 64 hex digits")?;
    VerifyingKey::from_bytes(&b).context("not an Ed25519 public key")
}

/// The keys one `--public-key` names.
fn keys_of(arg: &str) -> Result<Vec<VerifyingKey>> {
    let path = std::path::Path::new(arg);
    if !path.exists() {
        return Ok(vec![parse_key(arg)?]);
    }
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {arg}"))?;
    match serde_json::from_str::<SigningKeysJson>(&text) {
        Ok(doc) => doc
            .keys
            .iter()
            .map(|k| parse_key(&k.public_key_hex))
            .collect(),
        Err(_) => Ok(vec![parse_key(&text)?]),
    }
}

pub fn run(a: VerifyArgs) -> Result<ExitCode> {
    let text = std::fs::read_to_string(&a.file)
        .with_context(|| format!("cannot read {}", a.file.display()))?;
    let set: CompensationJson = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a compensation set", a.file.display()))?;
    let Some(fields) = set.signed_fields() else {
        bail!("{} carries no signature", a.file.display());
    };
    let sig = set
        .signature
        .as_ref()
        .map(|s| s.signature_hex.clone())
        .unwrap_or_default();
    let mut sig_bytes = [0u8; 64];
    hex::decode_to_slice(sig.trim(), &mut sig_bytes).context("signature_hex is 128 hex digits")?;
    let mut trusted = Vec::new();
    for k in &a.public_key {
        trusted.extend(keys_of(k)?);
    }
    let now = match &a.now {
        Some(t) => time::OffsetDateTime::parse(t, &time::format_description::well_known::Rfc3339)
            .context("--now must be RFC 3339")?,
        None => time::OffsetDateTime::now_utc(),
    };
    let verdict = signing::verify(
        &fields,
        &sig_bytes,
        &trusted,
        &signing::Holder {
            unit_serial: &a.unit_serial,
            held_version: a.held_version,
            now_unix_s: now.unix_timestamp(),
        },
    );
    let who = format!(
        "{} version {} (key {})",
        fields.unit_serial, fields.version, fields.key_id
    );
    let signed = signed_summary(&fields);
    Ok(match verdict {
        Verdict::Valid => {
            println!("valid: {who}, {signed}");
            ExitCode::SUCCESS
        }
        Verdict::Expired { .. } => {
            println!("expired: {who} — usable, flag it; {signed}");
            ExitCode::from(3)
        }
        Verdict::OtherUnit { serial, expected } => {
            println!(
                "refused: signed for unit {serial}, not for {expected} — another unit's set ({who})"
            );
            ExitCode::from(5)
        }
        Verdict::Rollback { version, held } => {
            println!(
                "refused: rollback — {who} is older than the held version {held} ({version} < {held})"
            );
            ExitCode::from(4)
        }
        Verdict::UnknownKey { key_id } => {
            println!("refused: no trusted key has id {key_id} ({who})");
            ExitCode::from(4)
        }
        Verdict::BadSignature => {
            println!("refused: the signature does not match the set — tampered ({who})");
            ExitCode::from(4)
        }
    })
}

/// The signed times and values, as the signature covers them.
fn signed_summary(f: &signing::SignedFields) -> String {
    let at = |unix_s: i64| {
        time::OffsetDateTime::from_unix_timestamp(unix_s)
            .ok()
            .and_then(|t| {
                t.format(&time::format_description::well_known::Rfc3339)
                    .ok()
            })
            .unwrap_or_else(|| format!("{unix_s} (Unix s, off the calendar)"))
    };
    format!(
        "issued {}, expires {}, gyro_drift_deg_h {:?}, accel_bias_ug {:?}",
        at(f.issued_at_unix_s),
        at(f.expires_at_unix_s),
        f.gyro_deg_h,
        f.accel_ug
    )
}

//! As found / as left on the dashboard (issue 16): the unit page's table of adjustments and
//! the printable calibration certificate of each published version. Both read stored rows
//! only: the as-found record a publish wrote, the set, and one verification flight each.

use super::layout::{page, spoken};
use crate::fleet::{SENSORS, unit_symbol};
use crate::service::access::roles::Caller;
use crate::service::compensation::as_found::{self, Verification, as_left};
use crate::service::http::extract::ApiPath;
use crate::service::http::problem::ApiError;
use crate::service::state::Shared;
use crate::service::wire::{
    AsFoundJson, CompensationJson, SensorValueJson, SignatureJson, stored_as_found,
};
use crate::store::{CompensationSet, Unit};
use axum::extract::State;
use maud::{Markup, html};
use sha2::{Digest, Sha256};

/// Adjustments on a unit page, newest first: each reads its verification flight.
pub const PAGE_ADJUSTMENTS: usize = 20;

/// The coverage factor of the certificate's expanded uncertainties (≈ 95 %).
const K: f64 = 2.0;

/// One publish with what it found and, once flown, its verification.
pub struct Adjustment {
    pub set: CompensationSet,
    pub found: Option<AsFoundJson>,
    pub verification: Option<Verification>,
}

impl Adjustment {
    async fn of(s: &Shared, u: &Unit, set: CompensationSet) -> Result<Self, ApiError> {
        let verification = as_found::verification(s, u, &set).await?;
        Ok(Self {
            found: stored_as_found(&set),
            verification,
            set,
        })
    }

    /// Fused state − as left, with the fused σ.
    fn residual(&self) -> Option<Vec<SensorValueJson>> {
        let fused = self.found.as_ref()?.fused.as_ref()?;
        Some(as_found::residual(fused, &self.set))
    }
}

/// The published versions among `sets` (newest first), at most [`PAGE_ADJUSTMENTS`].
pub async fn adjustments(
    s: &Shared,
    u: &Unit,
    sets: &[CompensationSet],
) -> Result<Vec<Adjustment>, ApiError> {
    let mut out = Vec::new();
    for set in sets
        .iter()
        .filter(|c| c.published_at.is_some())
        .take(PAGE_ADJUSTMENTS)
    {
        out.push(Adjustment::of(s, u, set.clone()).await?);
    }
    Ok(out)
}

/// `value ± k·σ` of sensor `i` in a list, or a dash.
fn with_sigma(list: Option<&Vec<SensorValueJson>>, i: usize, k: f64) -> Markup {
    let digits = if i < 3 { 4 } else { 1 };
    html! {
        @match list.and_then(|l| l.get(i)) {
            Some(v) => (format!("{:.digits$} ± {:.digits$}", v.value, k * v.sigma)),
            None => "—",
        }
    }
}

/// One row per sensor of an adjustment: found (fused, last flight), left, residual, verified.
fn sensor_rows(a: &Adjustment, k: f64) -> Vec<Markup> {
    let fused = a.found.as_ref().and_then(|f| f.fused.as_ref());
    let flight = a.found.as_ref().and_then(|f| f.last_flight.as_ref());
    let residual = a.residual();
    let verified = a.verification.as_ref().map(|v| &v.residual);
    SENSORS
        .iter()
        .enumerate()
        .map(|(i, (name, unit, _))| {
            let digits = if i < 3 { 4 } else { 1 };
            html! {
                th scope="row" { (spoken(name)) " [" (unit_symbol(unit)) "]" }
                td { (with_sigma(fused, i, k)) }
                td { (with_sigma(flight, i, k)) }
                td { (format!("{:.digits$}", as_left(&a.set, i))) }
                td { (with_sigma(residual.as_ref(), i, k)) }
                td { (with_sigma(verified, i, k)) }
            }
        })
        .collect()
}

/// The unit page's adjustments: per publish, as found beside as left, the residual after
/// compensation and the as-left verification (±1σ), with a link to the certificate.
pub fn adjustments_table(adjustments: &[Adjustment]) -> Markup {
    html! {
        h2 #adjustments { "Adjustments: as found, as left" }
        @if adjustments.is_empty() {
            p { "No set was published yet." }
        } @else {
            p { "As found: the fleet filter's fused state and the last flight's estimate when the set was published. Residual: fused state − as left. Verified: the first flight flown with the set, its estimate − as left. Values ± 1σ." }
            div.scroll {
                table {
                    thead { tr {
                        th scope="col" { "Version" } th scope="col" { "Published" } th scope="col" { "Sensor" }
                        th scope="col" { "As found (fused)" } th scope="col" { "As found (last flight)" }
                        th scope="col" { "As left" } th scope="col" { "Residual" } th scope="col" { "Verified" }
                    } }
                    @for a in adjustments {
                        tbody {
                            @for (i, row) in sensor_rows(a, 1.0).into_iter().enumerate() {
                                tr {
                                    @if i == 0 {
                                        td rowspan="5" {
                                            (a.set.version) " (" (a.set.status) ") "
                                            a href={ (a.set.unit_serial) "/compensation/" (a.set.version) "/certificate" } { "Certificate" }
                                        }
                                        td rowspan="5" {
                                            (a.set.published_by.as_deref().unwrap_or("—")) ", "
                                            (a.set.published_at.map(|t| t.to_string()).unwrap_or_default())
                                            @if let Some(w) = &a.set.work_order { br; (w) }
                                            @if let Some(v) = &a.verification {
                                                br; "verified by " a href={ "../flights/" (v.flight_id) } { "flight" }
                                            }
                                        }
                                    }
                                    (row)
                                }
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The signature the power-up read carries now, when `set` is the one served.
fn served_signature(s: &Shared, set: &CompensationSet) -> Option<SignatureJson> {
    let cached = s.cache.get(set.unit_serial.as_str())?;
    if cached.version != set.version {
        return None;
    }
    serde_json::from_slice::<CompensationJson>(&cached.body)
        .ok()?
        .signature
}

/// A key id's public key (hex) and fingerprint (SHA-256 of the public key, hex).
fn key_facts(s: &Shared, key_id: &str) -> Option<(String, String)> {
    s.signer
        .public_keys()
        .into_iter()
        .find(|(id, _)| id == key_id)
        .map(|(_, k)| {
            (
                hex::encode(k.as_bytes()),
                hex::encode(Sha256::digest(k.as_bytes())),
            )
        })
}

/// Printing leaves the site bar and the forms out.
const PRINT_STYLE: &str = "@media print{nav,form{display:none}body{margin:0}}";

/// The calibration certificate of a published version: printable HTML, one per version.
pub async fn certificate_page(
    State(s): State<Shared>,
    c: Caller,
    ApiPath((serial, version)): ApiPath<(String, i64)>,
) -> Result<Markup, ApiError> {
    let u = crate::service::api::common::unit_or_404(&s, &serial).await?;
    let set = crate::service::api::common::version_or_404(&s, &u, version).await?;
    let Some(published_at) = set.published_at else {
        return Err(ApiError::not_found(format!(
            "version {version} of unit `{serial}` was never published: it has no certificate"
        )));
    };
    let installed = s.store.installation_at(u.id, published_at).await?;
    let a = Adjustment::of(&s, &u, set).await?;
    let set = &a.set;
    let signature = served_signature(&s, set);
    let key = signature.as_ref().and_then(|g| key_facts(&s, &g.key_id));
    let flights: Vec<&str> = [
        set.source_flight_id.as_deref(),
        a.found.as_ref().and_then(|f| f.last_flight_id.as_deref()),
    ]
    .into_iter()
    .flatten()
    .fold(Vec::new(), |mut v, id| {
        if !v.contains(&id) {
            v.push(id);
        }
        v
    });
    let root = "../../../../../";
    let body = html! {
        style { (maud::PreEscaped(PRINT_STYLE)) }
        div.scroll {
            table {
                tbody {
                    tr { th scope="row" { "Unit" } td { (set.unit_serial) ", part number " (u.part_number) ", " (u.sensor_class.name) " class" } }
                    tr { th scope="row" { "Aircraft, position" } td {
                        @match &installed {
                            Some(i) => { (i.aircraft_registration) ", position " (i.position) }
                            None => "not installed when published",
                        }
                    } }
                    tr { th scope="row" { "Version" } td { (set.version) " — now " (set.status) } }
                    tr { th scope="row" { "Work order" } td { (set.work_order.as_deref().unwrap_or("—")) } }
                    tr { th scope="row" { "Published by" } td { (set.published_by.as_deref().unwrap_or("—")) ", " (published_at) } }
                    tr { th scope="row" { "Approved by" } td {
                        @match &set.approved_by {
                            Some(p) => { (p) " (second person)" }
                            None => "no second person needed (within the approval bound, or a revoke)",
                        }
                    } }
                    tr { th scope="row" { "Method" } td {
                        (set.source) " (" (set.method) "): post-flight gyrocompass estimation of the five observable sensor errors (recal method, method.md §5–§7), fused across flights by the fleet filter (fleet.md); recal " (env!("CARGO_PKG_VERSION"))
                    } }
                    tr { th scope="row" { "Flights used" } td {
                        @if flights.is_empty() { "—" }
                        @for (i, id) in flights.iter().enumerate() {
                            @if i > 0 { ", " }
                            a href={ (root) "ui/flights/" (id) } { (id) }
                        }
                        @if let Some(n) = &set.note { br; (n) }
                    } }
                    tr { th scope="row" { "Content SHA-256" } td { code { (set.content_sha256) } } }
                }
            }
        }
        h2 { "As found and as left" }
        p { "Expanded uncertainties U = kσ with k = 2 (about 95 %). Residual: fused state − as left; verified: the first flight flown with this set, its estimate − as left." }
        div.scroll {
            table {
                thead { tr {
                    th scope="col" { "Sensor" } th scope="col" { "As found (fused)" } th scope="col" { "As found (last flight)" }
                    th scope="col" { "As left" } th scope="col" { "Residual" } th scope="col" { "Verified" }
                } }
                tbody { @for row in sensor_rows(&a, K) { tr { (row) } } }
            }
        }
        @if let Some(v) = &a.verification {
            p { "Verification flight: " a href={ (root) "ui/flights/" (v.flight_id) } { (v.flight_id) } "." }
        } @else {
            p { "No flight was flown with this set yet: the as-left verification follows the next one." }
        }
        h2 { "Signature" }
        @match (&signature, &key) {
            (Some(g), Some((public, fingerprint))) => {
                p {
                    "Served at power-up signed with Ed25519 key " code { (g.key_id) } ", fingerprint (SHA-256 of the public key) "
                    code { (fingerprint) } "; this signature expires " (g.expires_at) " and is renewed before."
                }
                p { "To verify the set a unit receives:" }
                pre { (format!(
                    "curl -s -H 'Authorization: Bearer $UNIT_KEY' $RECAL/v1/units/{serial}/compensation > set.json\nrecal verify-compensation set.json --unit-serial {serial} --public-key {public}"
                )) }
            }
            _ => {
                p { "This version is " (set.status) " and no longer served; units verify the set they receive with "
                    code { "recal verify-compensation" } " against " a href={ (root) "v1/signing-key" } { "the service's signing keys" } "." }
            }
        }
    };
    Ok(page(
        &format!("Calibration certificate — {serial} version {version}"),
        root,
        Some(&c),
        body,
    ))
}

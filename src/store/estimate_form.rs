//! The stored form of a flight's estimate (issue 11 item 5): versioned little-endian bytes of
//! its own layout, not the API's JSON shape, so that changing the API never makes a stored
//! row unreadable — and a third of the JSON's size.
//!
//! Form 0 is the JSON text rows held before migration 0006 (its first byte is `0`, then the
//! text); start-up rewrites every form-0 row to the current form, in batches, resumably.
//! Form 1 stores each quantity once, in SI or as served where the API derives nothing from
//! it; the API's derived fields (°/h from rad/s, µg from m/s²) are recomputed on reading
//! exactly as the estimator's mapping computes them, so a round trip is bit-exact.

use crate::nav::estimator::Termination;
use crate::nav::units::{DEG_PER_H, MICRO_G};
use crate::wire::{
    BiasSetJson, EstimateJson, HoldJson, LatLon, NoiseJson, NorthEast, ParkConsistencyJson,
    ParkResidualJson, QualityJson, RecorderGapsJson, RestWindowsS, Sigma, StepJson, Xyz, Xz,
    legacy_termination,
};

/// The form new rows are written in.
pub const FORM_VERSION: u8 = 1;
/// The legacy form: the JSON text as served when the row was written.
pub const FORM_JSON: u8 = 0;

/// Why a stored estimate could not be read.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FormError {
    #[error("stored estimate: empty")]
    Empty,
    #[error("stored estimate: unknown form {0} (this build reads 0 and {FORM_VERSION})")]
    Version(u8),
    #[error("stored estimate: ends at byte {at}, {need} more expected ({field})")]
    Truncated {
        at: usize,
        need: usize,
        field: &'static str,
    },
    #[error("stored estimate: {0}")]
    Invalid(String),
}

/// The termination byte: 0 the iteration limit and 1 converged (the flag forms before the
/// termination was recorded wrote the same two), 2 no measurable change, 3 a single pass,
/// 4 the next step negligible.
const TERMINATIONS: [(u8, Termination); 5] = [
    (0, Termination::MaxIterations),
    (1, Termination::Converged),
    (2, Termination::NoMeasurableChange),
    (3, Termination::SinglePass),
    (4, Termination::NextStepNegligible),
];

fn termination_byte(termination: &str, converged: bool, variant: &str) -> u8 {
    let t =
        Termination::parse(termination).unwrap_or_else(|| legacy_termination(converged, variant));
    TERMINATIONS
        .iter()
        .find(|(_, u)| *u == t)
        .map_or(0, |(b, _)| *b)
}

/// A stored termination byte; a `1` of the paper variant (a form before the termination
/// was recorded, whose flag said "converged") is its single pass.
fn termination_of_byte(b: u8, variant: &str) -> Result<Termination, FormError> {
    let t = TERMINATIONS
        .iter()
        .find(|(v, _)| *v == b)
        .map(|(_, t)| *t)
        .ok_or_else(|| FormError::Invalid(format!("termination: byte {b}")))?;
    Ok(match t {
        Termination::Converged => legacy_termination(true, variant),
        t => t,
    })
}

/// The stored form being written; `overlong` remembers a length a `u32` cannot hold (no
/// estimate comes near: its texts and lists are tens of entries).
struct Writer {
    out: Vec<u8>,
    overlong: bool,
}

impl Writer {
    /// A length or count, as the form's `u32`.
    fn len(&mut self, n: usize) {
        match u32::try_from(n) {
            Ok(n) => self.u32(n),
            Err(_) => {
                self.overlong = true;
                self.u32(u32::MAX);
            }
        }
    }
    fn u8(&mut self, v: u8) {
        self.out.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.out.extend_from_slice(&v.to_le_bytes());
    }
    fn f64s(&mut self, v: &[f64]) {
        for x in v {
            self.f64(*x);
        }
    }
    fn str(&mut self, s: &str) {
        self.len(s.len());
        self.out.extend_from_slice(s.as_bytes());
    }
    /// A square matrix: its upper triangle when exactly symmetric (flag 1), else whole.
    fn square<const N: usize>(&mut self, m: &[[f64; N]; N]) {
        let symmetric = (0..N).all(|i| (0..N).all(|j| m[i][j].to_bits() == m[j][i].to_bits()));
        self.u8(symmetric as u8);
        for (i, row) in m.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                if !symmetric || j >= i {
                    self.f64(*v);
                }
            }
        }
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize, field: &'static str) -> Result<&[u8], FormError> {
        if self.bytes.len() - self.at < n {
            return Err(FormError::Truncated {
                at: self.bytes.len(),
                need: n - (self.bytes.len() - self.at),
                field,
            });
        }
        let out = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(out)
    }
    fn u8(&mut self, field: &'static str) -> Result<u8, FormError> {
        Ok(self.take(1, field)?[0])
    }
    fn u32(&mut self, field: &'static str) -> Result<u32, FormError> {
        let b = self.take(4, field)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
    fn f64(&mut self, field: &'static str) -> Result<f64, FormError> {
        let b = self.take(8, field)?;
        let mut a = [0u8; 8];
        a.copy_from_slice(b);
        Ok(f64::from_le_bytes(a))
    }
    fn f64s<const N: usize>(&mut self, field: &'static str) -> Result<[f64; N], FormError> {
        let mut out = [0.0; N];
        for v in &mut out {
            *v = self.f64(field)?;
        }
        Ok(out)
    }
    fn str(&mut self, field: &'static str) -> Result<String, FormError> {
        let n = self.u32(field)? as usize;
        let b = self.take(n, field)?;
        String::from_utf8(b.to_vec()).map_err(|_| FormError::Invalid(format!("{field}: not UTF-8")))
    }
    fn flag(&mut self, field: &'static str) -> Result<bool, FormError> {
        match self.u8(field)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(FormError::Invalid(format!("{field}: flag {v}"))),
        }
    }
    // Both indices: the lower triangle mirrors the upper one.
    #[allow(clippy::needless_range_loop)]
    fn square<const N: usize>(&mut self, field: &'static str) -> Result<[[f64; N]; N], FormError> {
        let symmetric = self.flag(field)?;
        let mut m = [[0.0; N]; N];
        for i in 0..N {
            for j in 0..N {
                if !symmetric || j >= i {
                    m[i][j] = self.f64(field)?;
                } else {
                    m[i][j] = m[j][i];
                }
            }
        }
        Ok(m)
    }
}

/// Presence bits of the optional parts.
const HAS_SIGMA: u8 = 1;
const HAS_COVARIANCE: u8 = 2;
const HAS_POSITION_COVARIANCE: u8 = 4;
const HAS_NOISE: u8 = 8;
const HAS_PARK: u8 = 16;
/// The °/h and µg fields are stored too: they are not exactly what the mapping derives from
/// the SI values (an estimate written by an older mapping).
const HAS_EXPLICIT_DERIVED: u8 = 32;
/// Recorder holds are listed (after the park consistency, the form's last part).
const HAS_HOLDS: u8 = 64;

/// The boundary-unit biases the estimator's mapping derives from the SI ones.
fn derived(g: [f64; 3], a: [f64; 2]) -> ([f64; 3], [f64; 2]) {
    (g.map(|v| v / DEG_PER_H), a.map(|v| v / MICRO_G))
}

fn same_bits(a: &[f64], b: &[f64]) -> bool {
    a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

/// An estimate in the current stored form.
pub fn encode(e: &EstimateJson) -> Result<Vec<u8>, FormError> {
    let mut w = Writer {
        out: Vec::with_capacity(900),
        overlong: false,
    };
    w.u8(FORM_VERSION);
    w.str(&e.unit_serial);
    w.str(&e.started_at);
    w.str(&e.variant);
    let (g, a) = (&e.gyro_drift_rad_s, &e.accel_bias_m_s2);
    w.f64s(&[g.x, g.y, g.z, a.x, a.z]);
    let (dg, da) = derived([g.x, g.y, g.z], [a.x, a.z]);
    let (sg, sa) = (&e.gyro_drift_deg_h, &e.accel_bias_ug);
    let (served_g, served_a) = ([sg.x, sg.y, sg.z], [sa.x, sa.z]);
    let explicit = !(same_bits(&dg, &served_g) && same_bits(&da, &served_a));
    w.f64s(&[
        e.final_position_error_m.north,
        e.final_position_error_m.east,
        e.final_position_error_rad.lat,
        e.final_position_error_rad.lon,
        e.corrected_final_position_deg.lat,
        e.corrected_final_position_deg.lon,
        e.sins_final_position_deg.lat,
        e.sins_final_position_deg.lon,
        e.condition_number,
    ]);
    w.len(e.iterations);
    w.u8(termination_byte(&e.termination, e.converged, &e.variant));
    w.len(e.steps.len());
    for s in &e.steps {
        w.f64s(&[s.gyro_max_deg_h, s.accel_max_ug]);
    }
    let r = &e.rest_windows_s;
    w.f64s(&[r.initial[0], r.initial[1], r.last[0], r.last[1]]);
    let mut flags = 0;
    for (present, bit) in [
        (e.sigma.is_some(), HAS_SIGMA),
        (e.covariance_si.is_some(), HAS_COVARIANCE),
        (
            e.final_position_covariance_m2.is_some(),
            HAS_POSITION_COVARIANCE,
        ),
        (e.noise.is_some(), HAS_NOISE),
        (e.park_consistency.is_some(), HAS_PARK),
        (explicit, HAS_EXPLICIT_DERIVED),
        (!e.recorder_gaps.holds.is_empty(), HAS_HOLDS),
    ] {
        if present {
            flags |= bit;
        }
    }
    w.u8(flags);
    if explicit {
        w.f64s(&served_g);
        w.f64s(&served_a);
    }
    if let Some(s) = &e.sigma {
        let (g, a, p) = (
            &s.gyro_drift_deg_h,
            &s.accel_bias_ug,
            &s.final_position_error_m,
        );
        w.f64s(&[g.x, g.y, g.z, a.x, a.z, p.north, p.east]);
    }
    if let Some(c) = &e.covariance_si {
        w.square(c);
    }
    if let Some(c) = &e.final_position_covariance_m2 {
        w.square(c);
    }
    w.str(&e.quality.verdict);
    w.len(e.quality.reasons.len());
    for r in &e.quality.reasons {
        w.str(r);
    }
    let (pg, pa) = (&e.prior.gyro_drift_deg_h, &e.prior.accel_bias_ug);
    w.f64s(&[pg.x, pg.y, pg.z, pa.x, pa.y, pa.z]);
    if let Some(n) = &e.noise {
        w.f64s(&[n.arw_deg_sqrt_h, n.vrw_ug_sqrt_hz]);
    }
    let gaps = &e.recorder_gaps;
    w.len(gaps.gaps);
    w.f64(gaps.longest_s);
    w.len(gaps.bridged_samples);
    if let Some(p) = &e.park_consistency {
        for r in [&p.initial, &p.last] {
            w.f64(r.chi2);
            w.len(r.measurements);
            w.u8(r.halves_z.is_some() as u8 | (r.halves_chi2.is_some() as u8) << 1);
            if let Some(z) = r.halves_z {
                w.f64s(&[z[0][0], z[0][1], z[1][0], z[1][1]]);
            }
            if let Some(c) = r.halves_chi2 {
                w.f64(c);
            }
        }
    }
    if !gaps.holds.is_empty() {
        w.len(gaps.holds.len());
        for h in &gaps.holds {
            w.f64s(&[h.t_s, h.duration_s]);
            w.len(h.samples);
        }
    }
    if w.overlong {
        return Err(FormError::Invalid(
            "a text or list longer than the form's u32 can count".into(),
        ));
    }
    Ok(w.out)
}

/// A stored estimate, whichever form it is in.
pub fn decode(bytes: &[u8]) -> Result<EstimateJson, FormError> {
    match bytes.first() {
        None => Err(FormError::Empty),
        Some(&FORM_JSON) => {
            let mut e: EstimateJson = serde_json::from_slice(&bytes[1..])
                .map_err(|e| FormError::Invalid(format!("form 0 (JSON): {e}")))?;
            if Termination::parse(&e.termination).is_none() {
                e.termination = legacy_termination(e.converged, &e.variant)
                    .as_str()
                    .to_string();
            }
            Ok(e)
        }
        Some(&FORM_VERSION) => decode_v1(bytes),
        Some(&v) => Err(FormError::Version(v)),
    }
}

/// Whether bytes are in the current form (the start-up rewrite's test).
pub fn is_current(bytes: &[u8]) -> bool {
    bytes.first() == Some(&FORM_VERSION)
}

fn decode_v1(bytes: &[u8]) -> Result<EstimateJson, FormError> {
    let mut r = Reader { bytes, at: 1 };
    let unit_serial = r.str("unit_serial")?;
    let started_at = r.str("started_at")?;
    let variant = r.str("variant")?;
    let [gx, gy, gz, ax, az] = r.f64s::<5>("biases")?;
    let [pn, pe, plat, plon, clat, clon, slat, slon, condition_number] =
        r.f64s::<9>("final position")?;
    let iterations = r.u32("iterations")? as usize;
    let termination = termination_of_byte(r.u8("termination")?, &variant)?;
    let n_steps = r.u32("steps")? as usize;
    if n_steps > bytes.len() / 16 {
        return Err(FormError::Invalid(format!(
            "{n_steps} steps in {} bytes",
            bytes.len()
        )));
    }
    let mut steps = Vec::with_capacity(n_steps);
    for _ in 0..n_steps {
        let [g, a] = r.f64s::<2>("steps")?;
        steps.push(StepJson {
            gyro_max_deg_h: g,
            accel_max_ug: a,
        });
    }
    let [i0, i1, l0, l1] = r.f64s::<4>("rest_windows_s")?;
    let flags = r.u8("flags")?;
    let (gyro_deg_h, accel_ug) = if flags & HAS_EXPLICIT_DERIVED != 0 {
        (
            r.f64s::<3>("gyro_drift_deg_h")?,
            r.f64s::<2>("accel_bias_ug")?,
        )
    } else {
        derived([gx, gy, gz], [ax, az])
    };
    let sigma = if flags & HAS_SIGMA != 0 {
        let [g0, g1, g2, a0, a1, n, e] = r.f64s::<7>("sigma")?;
        Some(Sigma {
            gyro_drift_deg_h: Xyz::from([g0, g1, g2]),
            accel_bias_ug: Xz { x: a0, z: a1 },
            final_position_error_m: NorthEast { north: n, east: e },
        })
    } else {
        None
    };
    let covariance_si = if flags & HAS_COVARIANCE != 0 {
        Some(r.square::<5>("covariance_si")?)
    } else {
        None
    };
    let final_position_covariance_m2 = if flags & HAS_POSITION_COVARIANCE != 0 {
        Some(r.square::<2>("final_position_covariance_m2")?)
    } else {
        None
    };
    let verdict = r.str("verdict")?;
    let n_reasons = r.u32("reasons")? as usize;
    if n_reasons > bytes.len() / 4 {
        return Err(FormError::Invalid(format!(
            "{n_reasons} reasons in {} bytes",
            bytes.len()
        )));
    }
    let mut reasons = Vec::with_capacity(n_reasons);
    for _ in 0..n_reasons {
        reasons.push(r.str("reasons")?);
    }
    let [pgx, pgy, pgz, pax, pay, paz] = r.f64s::<6>("prior")?;
    let noise = if flags & HAS_NOISE != 0 {
        let [arw, vrw] = r.f64s::<2>("noise")?;
        Some(NoiseJson {
            arw_deg_sqrt_h: arw,
            vrw_ug_sqrt_hz: vrw,
        })
    } else {
        None
    };
    let recorder_gaps = RecorderGapsJson {
        gaps: r.u32("recorder_gaps")? as usize,
        longest_s: r.f64("recorder_gaps")?,
        bridged_samples: r.u32("recorder_gaps")? as usize,
        holds: Vec::new(),
    };
    let park_consistency = if flags & HAS_PARK != 0 {
        let mut park = |_: u8| -> Result<ParkResidualJson, FormError> {
            let chi2 = r.f64("park_consistency")?;
            let measurements = r.u32("park_consistency")? as usize;
            let has = r.u8("park_consistency")?;
            let halves_z = if has & 1 != 0 {
                let [a, b, c, d] = r.f64s::<4>("park_consistency")?;
                Some([[a, b], [c, d]])
            } else {
                None
            };
            let halves_chi2 = if has & 2 != 0 {
                Some(r.f64("park_consistency")?)
            } else {
                None
            };
            Ok(ParkResidualJson {
                chi2,
                measurements,
                halves_z,
                halves_chi2,
            })
        };
        let initial = park(0)?;
        let last = park(1)?;
        Some(ParkConsistencyJson { initial, last })
    } else {
        None
    };
    let mut recorder_gaps = recorder_gaps;
    if flags & HAS_HOLDS != 0 {
        let count = r.u32("recorder_gaps.holds")? as usize;
        // Each hold is 20 bytes: a count the rest of the row cannot hold is damage.
        if count > (bytes.len() - r.at) / 20 {
            return Err(FormError::Invalid(format!(
                "recorder_gaps.holds: {count} holds in {} bytes",
                bytes.len() - r.at
            )));
        }
        for _ in 0..count {
            let [t_s, duration_s] = r.f64s::<2>("recorder_gaps.holds")?;
            let samples = r.u32("recorder_gaps.holds")? as usize;
            recorder_gaps.holds.push(HoldJson {
                t_s,
                duration_s,
                samples,
            });
        }
    }
    if r.at != bytes.len() {
        return Err(FormError::Invalid(format!(
            "{} bytes after the end at byte {}",
            bytes.len() - r.at,
            r.at
        )));
    }
    Ok(EstimateJson {
        unit_serial,
        started_at,
        variant,
        // Derived exactly as `EstimateJson::new` derives them, unless stored.
        gyro_drift_deg_h: Xyz::from(gyro_deg_h),
        accel_bias_ug: Xz {
            x: accel_ug[0],
            z: accel_ug[1],
        },
        gyro_drift_rad_s: Xyz::from([gx, gy, gz]),
        accel_bias_m_s2: Xz { x: ax, z: az },
        final_position_error_m: NorthEast {
            north: pn,
            east: pe,
        },
        final_position_error_rad: LatLon {
            lat: plat,
            lon: plon,
        },
        corrected_final_position_deg: LatLon {
            lat: clat,
            lon: clon,
        },
        sins_final_position_deg: LatLon {
            lat: slat,
            lon: slon,
        },
        condition_number,
        iterations,
        converged: termination.converged(),
        termination: termination.as_str().to_string(),
        steps,
        rest_windows_s: RestWindowsS {
            initial: [i0, i1],
            last: [l0, l1],
        },
        sigma,
        covariance_si,
        final_position_covariance_m2,
        quality: QualityJson { verdict, reasons },
        prior: BiasSetJson {
            gyro_drift_deg_h: Xyz::from([pgx, pgy, pgz]),
            accel_bias_ug: Xyz::from([pax, pay, paz]),
        },
        noise,
        recorder_gaps,
        park_consistency,
    })
}

/// The form-0 bytes of a JSON text (what migration 0006 made of every existing row).
pub fn legacy(json: &str) -> Vec<u8> {
    let mut out = Vec::with_capacity(json.len() + 1);
    out.push(FORM_JSON);
    out.extend_from_slice(json.as_bytes());
    out
}

/// An estimate the stored form cannot hold (never one the core produces): refused whole.
pub(super) fn not_storable(e: FormError) -> super::StoreError {
    super::StoreError::Corrupt(format!("estimate not storable: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn a_termination_is_stored_and_the_old_forms_flag_read_as_one() {
        for t in Termination::ALL {
            let variant = if t == Termination::SinglePass {
                "paper"
            } else {
                "iterated"
            };
            let b = termination_byte(t.as_str(), t.converged(), variant);
            assert_eq!(termination_of_byte(b, variant).unwrap(), t);
        }
        // Before the termination was recorded the byte was the `converged` flag, which the
        // paper variant always set.
        assert_eq!(
            termination_of_byte(1, "paper").unwrap(),
            Termination::SinglePass
        );
        assert_eq!(
            termination_of_byte(1, "iterated").unwrap(),
            Termination::Converged
        );
        assert_eq!(
            termination_of_byte(0, "iterated").unwrap(),
            Termination::MaxIterations
        );
        assert!(termination_of_byte(5, "iterated").is_err());
    }

    #[test]
    fn a_json_estimate_from_before_the_termination_reads_it_from_its_flag() {
        for (converged, variant, expected) in [
            (false, "iterated", "max_iterations"),
            (true, "iterated", "converged"),
            (true, "paper", "single_pass"),
        ] {
            let mut v = serde_json::to_value(estimate(2, 0)).unwrap();
            v.as_object_mut().unwrap().remove("termination");
            v["converged"] = converged.into();
            v["variant"] = variant.into();
            let e = decode(&legacy(&v.to_string())).unwrap();
            assert_eq!(e.termination, expected);
        }
    }

    #[allow(clippy::needless_range_loop)]
    fn estimate(seed: u64, optional: u8) -> EstimateJson {
        let mut x = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut f = move || {
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1e-3
        };
        let g = [f(), f(), f()].map(|v| v * 1e-3);
        let (ax, az) = (f() * 1e-2, f() * 1e-2);
        let mut cov = [[0.0; 5]; 5];
        for i in 0..5 {
            for j in i..5 {
                cov[i][j] = f();
                cov[j][i] = if optional & 64 != 0 { f() } else { cov[i][j] };
            }
        }
        EstimateJson {
            unit_serial: format!("SN-{seed}"),
            started_at: "2026-12-01T06:00:00Z".into(),
            variant: "iterated".into(),
            // Sometimes not what the mapping derives (an older mapping's row).
            gyro_drift_deg_h: Xyz::from(
                g.map(|v| v / DEG_PER_H * if seed % 5 == 0 { 1.0 + 1e-15 } else { 1.0 }),
            ),
            accel_bias_ug: Xz {
                x: ax / MICRO_G,
                z: az / MICRO_G,
            },
            gyro_drift_rad_s: Xyz::from(g),
            accel_bias_m_s2: Xz { x: ax, z: az },
            final_position_error_m: NorthEast {
                north: f() * 1e6,
                east: f(),
            },
            final_position_error_rad: LatLon { lat: f(), lon: f() },
            corrected_final_position_deg: LatLon { lat: f(), lon: f() },
            sins_final_position_deg: LatLon { lat: f(), lon: f() },
            condition_number: f().abs() * 1e5,
            iterations: (seed % 7) as usize,
            converged: seed % 2 == 0,
            termination: if seed % 2 == 0 {
                "no_measurable_change"
            } else {
                "max_iterations"
            }
            .into(),
            steps: (0..seed % 4)
                .map(|_| StepJson {
                    gyro_max_deg_h: f(),
                    accel_max_ug: f(),
                })
                .collect(),
            rest_windows_s: RestWindowsS {
                initial: [0.0, f().abs() * 1e6],
                last: [f().abs() * 1e7, f().abs() * 1e7],
            },
            sigma: (optional & HAS_SIGMA != 0).then(|| Sigma {
                gyro_drift_deg_h: Xyz::from([f(), f(), f()]),
                accel_bias_ug: Xz { x: f(), z: f() },
                final_position_error_m: NorthEast {
                    north: f(),
                    east: f(),
                },
            }),
            covariance_si: (optional & HAS_COVARIANCE != 0).then_some(cov),
            final_position_covariance_m2: (optional & HAS_POSITION_COVARIANCE != 0)
                .then(|| [[f(), 0.5], [0.5, f()]]),
            quality: QualityJson {
                verdict: "suspect".into(),
                reasons: (0..seed % 3)
                    .map(|k| format!("reason {k}, with “unicode”"))
                    .collect(),
            },
            prior: BiasSetJson {
                gyro_drift_deg_h: Xyz::from([f(), f(), f()]),
                accel_bias_ug: Xyz::from([f(), f(), f()]),
            },
            noise: (optional & HAS_NOISE != 0).then(|| NoiseJson {
                arw_deg_sqrt_h: f(),
                vrw_ug_sqrt_hz: f(),
            }),
            recorder_gaps: RecorderGapsJson {
                gaps: (seed % 5) as usize,
                longest_s: f().abs(),
                bridged_samples: (seed % 11) as usize,
                holds: (0..(optional & HAS_HOLDS != 0) as u64 * (1 + seed % 3))
                    .map(|k| HoldJson {
                        t_s: f(),
                        duration_s: f().abs(),
                        samples: usize::try_from(k + seed % 90).unwrap(),
                    })
                    .collect(),
            },
            park_consistency: (optional & HAS_PARK != 0).then(|| ParkConsistencyJson {
                initial: ParkResidualJson {
                    chi2: f(),
                    measurements: 40,
                    halves_z: (optional & 32 != 0).then(|| [[f(), f()], [f(), f()]]),
                    halves_chi2: (optional & 32 != 0).then(&mut f),
                },
                last: ParkResidualJson {
                    chi2: f(),
                    measurements: 41,
                    halves_z: None,
                    halves_chi2: (optional & 128 != 0).then(&mut f),
                },
            }),
        }
    }

    proptest! {
        #[test]
        fn every_estimate_round_trips_bit_exactly(seed in 0u64..10_000, optional in 0u8..=255) {
            let e = estimate(seed, optional);
            let bytes = encode(&e).unwrap();
            prop_assert!(is_current(&bytes));
            prop_assert_eq!(decode(&bytes).unwrap(), e.clone());
            // The served JSON is the same text either way.
            prop_assert_eq!(
                serde_json::to_string(&decode(&bytes).unwrap()).unwrap(),
                serde_json::to_string(&e).unwrap()
            );
            // Every truncation is an error that names a field, never a panic.
            for n in [0, 1, bytes.len() / 2, bytes.len() - 1] {
                prop_assert!(decode(&bytes[..n]).is_err());
            }
        }
    }

    #[test]
    fn the_legacy_json_form_reads_and_is_not_current() {
        let e = estimate(3, 255);
        let bytes = legacy(&serde_json::to_string(&e).unwrap());
        assert!(!is_current(&bytes));
        assert_eq!(decode(&bytes).unwrap(), e);
    }

    #[test]
    fn the_compact_form_is_a_third_of_the_json() {
        let e = estimate(
            3,
            HAS_SIGMA | HAS_COVARIANCE | HAS_POSITION_COVARIANCE | HAS_NOISE | HAS_PARK | 32,
        );
        let json = serde_json::to_string(&e).unwrap().len();
        let compact = encode(&e).unwrap().len();
        assert!(compact * 3 < json, "{compact} B against {json} B of JSON");
    }

    #[test]
    fn unknown_forms_and_trailing_bytes_are_refused() {
        assert_eq!(decode(&[9, 1, 2]), Err(FormError::Version(9)));
        let mut bytes = encode(&estimate(1, 0)).unwrap();
        bytes.push(0);
        assert!(matches!(decode(&bytes), Err(FormError::Invalid(_))));
    }
}

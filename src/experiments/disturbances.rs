//! Real gates, not a bench (issue 10): seeded noisy flights with the parks disturbed —
//! rocking with the IMU on a lever arm, jolts, slow settling — and with recorder faults;
//! per case the refusal and suspect rates and, over the accepted flights, whether the
//! reported σ is honest (mean NEES, share of |z| > 3, largest |z|). Nothing may be
//! accepted and wrong.

use super::Report;
use super::noise::{Outcome, Trial, noisy_trial, on_all_cores};
use crate::sim::disturbance::{Axis, DisturbanceSpec, Park, RecorderFaults};
use crate::sim::profile::ProfileParams;
use std::fmt::Write;

/// One disturbance case.
#[derive(Clone, Debug)]
pub struct Case {
    pub name: &'static str,
    pub disturbances: DisturbanceSpec,
    pub faults: RecorderFaults,
    /// Whether the case must be estimated (not refused) on a good route.
    pub must_estimate: bool,
}

/// The acceptance cases of issue 10 and a clean reference.
pub fn cases() -> Vec<Case> {
    let quiet = DisturbanceSpec::default();
    let case = |name, disturbances, faults, must_estimate| Case {
        name,
        disturbances,
        faults,
        must_estimate,
    };
    vec![
        case("clean", quiet.clone(), RecorderFaults::default(), true),
        case(
            "rocking 0.05° 0.3–1 Hz, both parks, 3 m lever arm",
            DisturbanceSpec {
                rocking_deg: 0.05,
                rocking_band_hz: (0.3, 1.0),
                rocking_park: Park::Both,
                ..quiet.clone()
            },
            RecorderFaults::default(),
            true,
        ),
        case(
            "6 jolts of 0.01 g in each park",
            DisturbanceSpec {
                jolts: 6,
                jolt_g: 0.01,
                ..quiet.clone()
            },
            RecorderFaults::default(),
            true,
        ),
        case(
            "settling 0.05° (pitch) in the final park",
            DisturbanceSpec {
                settling_deg: 0.05,
                settling_park: Park::Final,
                ..quiet.clone()
            },
            RecorderFaults::default(),
            true,
        ),
        case(
            "settling 0.3° (roll) in the final park",
            DisturbanceSpec {
                settling_deg: 0.3,
                settling_axis: Axis::Roll,
                settling_park: Park::Final,
                ..quiet.clone()
            },
            RecorderFaults::default(),
            false,
        ),
        case(
            "settling 0.05° (pitch) in the initial park",
            DisturbanceSpec {
                settling_deg: 0.05,
                settling_park: Park::Initial,
                ..quiet.clone()
            },
            RecorderFaults::default(),
            true,
        ),
        case(
            "one dropped sample in flight",
            quiet.clone(),
            RecorderFaults {
                dropped_samples: 1,
                ..Default::default()
            },
            true,
        ),
        case(
            "a 0.5 s dropout in flight",
            quiet.clone(),
            RecorderFaults {
                dropout: Some((2400.0, 0.5)),
                ..Default::default()
            },
            false,
        ),
        case(
            "a 0.1 s zero-filled block in flight",
            quiet,
            RecorderFaults {
                zero_block: Some((2400.0, 0.1)),
                ..Default::default()
            },
            false,
        ),
    ]
}

/// One case's figures.
#[derive(Clone, Debug)]
pub struct CaseResult {
    pub name: String,
    pub flights: usize,
    pub refused: usize,
    pub suspect: usize,
    pub accepted: usize,
    /// Over the accepted flights.
    pub mean_nees: f64,
    pub share_z_above_3: f64,
    pub max_abs_z: f64,
    /// The first refusal's or suspect verdict's reason, for the report.
    pub example_reason: Option<String>,
    pub must_estimate: bool,
}

impl CaseResult {
    /// Three standard errors of the mean of χ²₅ over the accepted flights.
    pub fn nees_band(&self) -> f64 {
        3.0 * (10.0 / self.accepted.max(1) as f64).sqrt()
    }
}

/// Runs every case on `flights` noisy flights of `profile` (seeds from `first_seed`).
pub fn disturbance_study(
    profile: &ProfileParams,
    flights: usize,
    first_seed: u64,
) -> anyhow::Result<(Vec<CaseResult>, Report)> {
    let results = cases()
        .iter()
        .map(|case| run_case(profile, case, flights, first_seed))
        .collect::<anyhow::Result<Vec<CaseResult>>>()?;
    let report = report(profile, flights, first_seed, &results);
    Ok((results, report))
}

/// One case on `flights` noisy flights (seeds from `first_seed`, also seeding the
/// disturbances and the faults), on all cores.
pub fn run_case(
    profile: &ProfileParams,
    case: &Case,
    flights: usize,
    first_seed: u64,
) -> anyhow::Result<CaseResult> {
    let seeds: Vec<u64> = (first_seed..first_seed + flights as u64).collect();
    let outcomes = on_all_cores(&seeds, |seed| {
        let p = ProfileParams {
            disturbances: DisturbanceSpec {
                seed,
                ..case.disturbances.clone()
            },
            ..profile.clone()
        };
        let faults = RecorderFaults {
            seed,
            ..case.faults
        };
        noisy_trial(&p, &faults, seed)
    })
    .into_iter()
    .collect::<anyhow::Result<Vec<Outcome>>>()?;
    Ok(summarise(case, &outcomes))
}

fn summarise(case: &Case, outcomes: &[Outcome]) -> CaseResult {
    let mut example_reason = None;
    let mut accepted: Vec<&Trial> = Vec::new();
    let (mut refused, mut suspect) = (0, 0);
    for o in outcomes {
        match o {
            Outcome::Refused(why) => {
                refused += 1;
                example_reason.get_or_insert_with(|| why.clone());
            }
            Outcome::Estimated(t) if t.suspect => {
                suspect += 1;
                example_reason.get_or_insert_with(|| t.reasons.join("; "));
            }
            Outcome::Estimated(t) => accepted.push(t),
        }
    }
    let n = accepted.len().max(1) as f64;
    let zs: Vec<f64> = accepted.iter().flat_map(|t| t.z).map(f64::abs).collect();
    CaseResult {
        name: case.name.into(),
        flights: outcomes.len(),
        refused,
        suspect,
        accepted: accepted.len(),
        mean_nees: accepted.iter().map(|t| t.nees).sum::<f64>() / n,
        share_z_above_3: zs.iter().filter(|z| **z > 3.0).count() as f64 / zs.len().max(1) as f64,
        max_abs_z: zs.iter().copied().fold(0.0, f64::max),
        example_reason,
        must_estimate: case.must_estimate,
    }
}

fn report(profile: &ProfileParams, flights: usize, first_seed: u64, r: &[CaseResult]) -> Report {
    let mut md = String::new();
    let _ = writeln!(md, "# Disturbed parks and recorder faults\n");
    let _ = writeln!(
        md,
        "{flights} flights per case of `{}` (route seed {}), navigation-class noise and turn-on repeatability, Table 1 set 1; iterated estimator (fine alignment over both parks) with the class's noise levels. Seeds {first_seed}..={} (noise, disturbances and faults). Generated by `recal experiment disturbances`.\n",
        profile.name,
        profile.seed,
        first_seed + flights as u64 - 1
    );
    let _ = writeln!(
        md,
        "NEES, |z| over the **accepted** flights — what a unit would apply. Expected mean NEES 5 within ± three standard errors; |z| > 3 in ≤ 1 % of flight × axis pairs, none above 5.\n"
    );
    let _ = writeln!(
        md,
        "| case | refused | suspect | accepted | mean NEES (band) | share \\|z\\| > 3 | max \\|z\\| | a reason given |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    for c in r {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {:.2} (5 ± {:.2}) | {:.1} % | {:.2} | {} |",
            c.name,
            c.refused,
            c.suspect,
            c.accepted,
            c.mean_nees,
            c.nees_band(),
            100.0 * c.share_z_above_3,
            c.max_abs_z,
            c.example_reason
                .as_deref()
                .unwrap_or("—")
                .replace('|', "\\|")
        );
    }
    Report {
        name: "disturbances".into(),
        markdown: md,
        files: Vec::new(),
    }
}

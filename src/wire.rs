//! Wire types: the JSON shapes of results at the boundaries (`recal calibrate --json`, and
//! the HTTP API). Units are part of every field name; vectors are `{x, y, z}` objects so that
//! generated clients are exact. The core's types stay plain; this module maps them.

use crate::log::LogHeader;
use crate::nav::estimator::{Estimate, Termination, Variant, Verdict};
use crate::nav::units::{DEG_PER_H, MICRO_G};
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// A closed set of strings as a schema: `enum` with the given values. The values are the
/// code's own list (or the migration's CHECK), so the document cannot drift from the server.
macro_rules! closed_set {
    ($(#[doc = $doc:literal])+ $name:ident = $values:expr;) => {
        $(#[doc = $doc])+
        pub struct $name;
        impl utoipa::PartialSchema for $name {
            fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
                $crate::wire::closed_set_schema(concat!($($doc),+).trim(), $values.iter().map(|v| v.to_string()))
            }
        }
        impl utoipa::ToSchema for $name {}
    };
}
pub(crate) use closed_set;

pub fn closed_set_schema(
    description: &str,
    values: impl Iterator<Item = String>,
) -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
    utoipa::openapi::ObjectBuilder::new()
        .schema_type(utoipa::openapi::schema::Type::String)
        .description(Some(description))
        .enum_values(Some(values.collect::<Vec<_>>()))
        .into()
}

closed_set! {
    /// Why the estimator stopped iterating.
    TerminationName = crate::nav::estimator::Termination::ALL.map(crate::nav::estimator::Termination::as_str);
}

/// The termination of an estimate stored before it was recorded: the paper variant's single
/// pass, or — from its `converged` flag — converged or the iteration limit.
pub fn legacy_termination(converged: bool, variant: &str) -> Termination {
    if variant.parse::<Variant>() == Ok(Variant::Paper) {
        Termination::SinglePass
    } else if converged {
        Termination::Converged
    } else {
        Termination::MaxIterations
    }
}

closed_set! {
    /// The estimator's verdict: `suspect` estimates carry their reasons and are never
    /// published automatically.
    VerdictName = Verdict::ALL.map(Verdict::as_str);
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Xyz {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<[f64; 3]> for Xyz {
    fn from(a: [f64; 3]) -> Self {
        Self {
            x: a[0],
            y: a[1],
            z: a[2],
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Xz {
    pub x: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct NorthEast {
    pub north: f64,
    pub east: f64,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct LatLon {
    pub lat: f64,
    pub lon: f64,
}

/// One-sigma uncertainties, in boundary units.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Sigma {
    pub gyro_drift_deg_h: Xyz,
    pub accel_bias_ug: Xz,
    pub final_position_error_m: NorthEast,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RestWindowsS {
    pub initial: [f64; 2],
    #[serde(rename = "final")]
    pub last: [f64; 2],
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct StepJson {
    pub gyro_max_deg_h: f64,
    pub accel_max_ug: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct QualityJson {
    #[schema(value_type = VerdictName)]
    pub verdict: String,
    pub reasons: Vec<String>,
}

impl QualityJson {
    /// The estimator's verdict; one it does not know reads as suspect.
    pub fn verdict(&self) -> Verdict {
        Verdict::parse(&self.verdict).unwrap_or(Verdict::Suspect)
    }

    /// Whether the estimator accepted the estimate.
    pub fn accepted(&self) -> bool {
        self.verdict() == Verdict::Accepted
    }
}

/// A full bias set (the a-priori compensation).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct BiasSetJson {
    pub gyro_drift_deg_h: Xyz,
    pub accel_bias_ug: Xyz,
}

/// Gaps the recorder left in the log, bridged by interpolation (none inside a rest window):
/// skipped time stamps and recorder holds alike; `holds` names the holds among them.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RecorderGapsJson {
    pub gaps: usize,
    pub longest_s: f64,
    pub bridged_samples: usize,
    /// The recorder holds among the gaps: all six channels repeating the last record, whose
    /// copies were replaced by the bridge. Absent when there were none.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub holds: Vec<HoldJson>,
}

/// One recorder hold that was bridged.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct HoldJson {
    /// The log's time of the first replaced copy [s].
    pub t_s: f64,
    pub duration_s: f64,
    pub samples: usize,
}

/// The fine alignment's zero-displacement residual in one park: χ² over its measurements.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ParkResidualJson {
    pub chi2: f64,
    pub measurements: usize,
    /// Each half's (first, second) whitened zero-displacement innovations at the solution,
    /// summed over √(count), north and east: N(0, 1) each when the park is consistent
    /// (absent in estimates stored before this check existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub halves_z: Option<[[f64; 2]; 2]>,
    /// `|z₂ − z₁|² / 2`, χ² with 2 degrees of freedom; above 13.8 the flight is `suspect`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub halves_chi2: Option<f64>,
}

/// Both parks' residuals (a park where the IMU travelled fails its χ² test: `suspect`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ParkConsistencyJson {
    pub initial: ParkResidualJson,
    #[serde(rename = "final")]
    pub last: ParkResidualJson,
}

/// Noise levels the covariance was computed with.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct NoiseJson {
    pub arw_deg_sqrt_h: f64,
    pub vrw_ug_sqrt_hz: f64,
}

/// The estimate of one flight (method.md §7 definitions).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct EstimateJson {
    pub unit_serial: String,
    #[schema(format = DateTime)]
    pub started_at: String,
    pub variant: String,
    /// Total errors of the raw outputs (measured − true), a-priori included.
    pub gyro_drift_deg_h: Xyz,
    pub accel_bias_ug: Xz,
    pub gyro_drift_rad_s: Xyz,
    pub accel_bias_m_s2: Xz,
    /// SINS final position (a-priori compensation) minus the corrected final position.
    pub final_position_error_m: NorthEast,
    pub final_position_error_rad: LatLon,
    pub corrected_final_position_deg: LatLon,
    pub sins_final_position_deg: LatLon,
    pub condition_number: f64,
    pub iterations: usize,
    /// Whether the answer is final: every `termination` but `max_iterations`.
    pub converged: bool,
    /// Why the estimator stopped: `converged` (the last step below the absolute tolerances),
    /// `no_measurable_change` (below its own σ fraction), `next_step_negligible` (the steps
    /// contract so fast that every further pass together would change less than that
    /// fraction: the confirming pass was not run), `max_iterations` (the limit, the step
    /// still above all three) or `single_pass` (the paper variant's one linearisation).
    // Absent from the JSON form of estimates stored before it was recorded: the store reads
    // it from `converged` then (`legacy_termination`).
    #[serde(default)]
    #[schema(value_type = TerminationName, required = true)]
    pub termination: String,
    pub steps: Vec<StepJson>,
    pub rest_windows_s: RestWindowsS,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sigma: Option<Sigma>,
    /// Covariance of (Δω_X, Δω_Y, Δω_Z, Δa_X, Δa_Z) in SI units (rad/s, m/s²), row-major.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub covariance_si: Option<[[f64; 5]; 5]>,
    /// Covariance of the final position error, north/east [m²].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_position_covariance_m2: Option<[[f64; 2]; 2]>,
    pub quality: QualityJson,
    pub prior: BiasSetJson,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseJson>,
    /// Absent in estimates stored before recorder gaps were bridged: none.
    #[serde(default)]
    pub recorder_gaps: RecorderGapsJson,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub park_consistency: Option<ParkConsistencyJson>,
}

impl EstimateJson {
    /// ε = (Δω_X, Δω_Y, Δω_Z, Δa_X, Δa_Z) in SI, as the core's `Estimate::epsilon`.
    pub fn epsilon_si(&self) -> crate::nav::estimator::Epsilon {
        let (g, a) = (&self.gyro_drift_rad_s, &self.accel_bias_m_s2);
        crate::nav::estimator::Epsilon::from([g.x, g.y, g.z, a.x, a.z])
    }

    /// Maps an estimate; `prior` and `noise` are what the estimator was run with.
    pub fn new(
        header: &LogHeader,
        e: &Estimate,
        prior: &crate::nav::estimator::BiasSet,
        noise: Option<NoiseJson>,
    ) -> Self {
        let g = e.gyro_drift_rad_s();
        let a = e.accel_bias_m_s2();
        let sigma = e
            .sigma()
            .zip(e.final_position_sigma_m())
            .map(|(s, p)| Sigma {
                gyro_drift_deg_h: Xyz::from([s[0], s[1], s[2]].map(|v| v / DEG_PER_H)),
                accel_bias_ug: Xz {
                    x: s[3] / MICRO_G,
                    z: s[4] / MICRO_G,
                },
                final_position_error_m: NorthEast {
                    north: p[0],
                    east: p[1],
                },
            });
        Self {
            unit_serial: header.unit_serial.clone(),
            started_at: header.started_at_rfc3339(),
            variant: match e.variant {
                Variant::Paper => "paper",
                Variant::Iterated => "iterated",
            }
            .into(),
            gyro_drift_deg_h: Xyz::from(g.map(|v| v / DEG_PER_H)),
            accel_bias_ug: Xz {
                x: a[0] / MICRO_G,
                z: a[1] / MICRO_G,
            },
            gyro_drift_rad_s: Xyz::from(g),
            accel_bias_m_s2: Xz { x: a[0], z: a[1] },
            final_position_error_m: NorthEast {
                north: e.final_position_error_m[0],
                east: e.final_position_error_m[1],
            },
            final_position_error_rad: LatLon {
                lat: e.final_position_error_rad[0],
                lon: e.final_position_error_rad[1],
            },
            corrected_final_position_deg: LatLon {
                lat: e.corrected_final_lat_rad.to_degrees(),
                lon: e.corrected_final_lon_rad.to_degrees(),
            },
            sins_final_position_deg: LatLon {
                lat: e.sins_final_lat_rad.to_degrees(),
                lon: e.sins_final_lon_rad.to_degrees(),
            },
            condition_number: e.condition_number,
            iterations: e.iterations,
            converged: e.termination.converged(),
            termination: e.termination.as_str().to_string(),
            steps: e
                .steps
                .iter()
                .map(|s| StepJson {
                    gyro_max_deg_h: s.gyro_max_deg_h,
                    accel_max_ug: s.accel_max_ug,
                })
                .collect(),
            rest_windows_s: RestWindowsS {
                initial: [e.rest.initial.start_s, e.rest.initial.end_s],
                last: [e.rest.last.start_s, e.rest.last.end_s],
            },
            sigma,
            covariance_si: e
                .covariance
                .map(|c| std::array::from_fn(|i| std::array::from_fn(|j| c[(i, j)]))),
            final_position_covariance_m2: e
                .final_position_covariance_m2
                .map(|c| std::array::from_fn(|i| std::array::from_fn(|j| c[(i, j)]))),
            quality: QualityJson {
                verdict: e.quality.verdict.as_str().into(),
                reasons: e.quality.reasons.clone(),
            },
            prior: BiasSetJson {
                gyro_drift_deg_h: Xyz::from(prior.gyro_rad_s.map(|v| v / DEG_PER_H)),
                accel_bias_ug: Xyz::from(prior.accel_m_s2.map(|v| v / MICRO_G)),
            },
            noise,
            recorder_gaps: RecorderGapsJson {
                gaps: e.gaps.len(),
                longest_s: e
                    .gaps
                    .iter()
                    .map(|g| g.duration_s(header.sample_rate_hz))
                    .fold(0.0, f64::max),
                bridged_samples: e.gaps.iter().map(|g| g.missing).sum(),
                holds: e
                    .gaps
                    .iter()
                    .filter(|g| g.cause == crate::nav::recorder::GapCause::Hold)
                    .map(|g| HoldJson {
                        t_s: g.t_s,
                        duration_s: g.duration_s(header.sample_rate_hz),
                        samples: g.missing,
                    })
                    .collect(),
            },
            park_consistency: e.park_chi2.map(|chi2| {
                let park = |p: usize| ParkResidualJson {
                    chi2: chi2[p].0,
                    measurements: chi2[p].1,
                    halves_z: e.park_halves.map(|h| h[p].z),
                    halves_chi2: e.park_halves.map(|h| h[p].chi2),
                };
                ParkConsistencyJson {
                    initial: park(0),
                    last: park(1),
                }
            }),
        }
    }
}

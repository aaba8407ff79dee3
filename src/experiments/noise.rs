//! The noise Monte Carlo (method.md §9.3): many noisy flights of one route, navigation-class
//! noise and turn-on repeatability; the estimation errors against the predicted covariance.

use super::{Report, to_metres};
use crate::nav::earth::EarthModel;
use crate::nav::estimator::{CalibrationOptions, calibrate};
use crate::nav::sensor_class::NAVIGATION;
use crate::nav::units::{DEG_PER_H, MICRO_G};
use crate::sim::disturbance::RecorderFaults;
use crate::sim::profile::ProfileParams;
use crate::sim::sensors::{BiasSet, SensorErrors};
use crate::sim::{SimConfig, simulate_recorded};
use anyhow::Context;
use nalgebra::SVector;
use std::fmt::Write;

/// The study's figures.
pub struct NoiseStudy {
    pub report: Report,
    pub mean_nees: f64,
    pub mean_position_nees: f64,
    pub flights: usize,
}

/// One noisy flight's estimate against its truth.
pub(super) struct Trial {
    /// ε̂ − ε in boundary units (°/h, µg) and in σ.
    pub err: [f64; 5],
    pub z: [f64; 5],
    pub suspect: bool,
    pub reasons: Vec<String>,
    pub sigma: [f64; 5],
    pub nees: f64,
    pub pos: (f64, f64),
    pub pos_sigma: [f64; 2],
    pub pos_nees: f64,
    pub final_park_s: f64,
}

/// What the estimator made of one flight.
pub(super) enum Outcome {
    Refused(String),
    Estimated(Trial),
}

fn trial(profile: &ProfileParams, seed: u64) -> anyhow::Result<Trial> {
    match noisy_trial(profile, &RecorderFaults::default(), seed)? {
        Outcome::Estimated(t) => Ok(t),
        Outcome::Refused(why) => {
            anyhow::bail!("a noisy reference flight (seed {seed}) was refused: {why}")
        }
    }
}

/// One flight of `profile` with navigation-class noise, turn-on repeatability and Table 1
/// set 1, recorded with `faults`, calibrated with the class's noise levels.
pub(super) fn noisy_trial(
    profile: &ProfileParams,
    faults: &RecorderFaults,
    seed: u64,
) -> anyhow::Result<Outcome> {
    let c = NAVIGATION;
    let f = simulate_recorded(
        &SimConfig {
            profile: profile.clone(),
            sensors: SensorErrors {
                bias: BiasSet::named("table1:1").unwrap_or_default(),
                arw_deg_sqrt_h: c.arw_deg_sqrt_h,
                vrw_ug_sqrt_hz: c.vrw_ug_sqrt_hz,
                repeatability_gyro_deg_h: c.repeatability_gyro_deg_h,
                repeatability_accel_ug: c.repeatability_accel_ug,
                ..Default::default()
            },
            seed,
            ..SimConfig::default()
        },
        faults,
    );
    let earth = EarthModel::Wgs84;
    let flight = f.estimator_view(earth);
    let noise = c.noise_densities();
    let e = match calibrate(
        &flight,
        &CalibrationOptions {
            noise: Some(noise),
            ..Default::default()
        },
    ) {
        Ok(e) => e,
        Err(why) => return Ok(Outcome::Refused(why.to_string())),
    };
    let truth = [
        f.gyro_bias_rad_s[0],
        f.gyro_bias_rad_s[1],
        f.gyro_bias_rad_s[2],
        f.accel_bias_m_s2[0],
        f.accel_bias_m_s2[2],
    ];
    let d = SVector::<f64, 5>::from_fn(|i, _| e.epsilon[i] - truth[i]);
    let no_sigma = || anyhow::anyhow!("calibrated with noise levels, yet no covariance");
    let cov = e.covariance.ok_or_else(no_sigma)?;
    let nees = (d.transpose() * cov.try_inverse().unwrap_or_default() * d)[0];
    let t = f.truth.last().context("a simulated flight without truth")?;
    let pos = to_metres(
        earth,
        t.lat_rad,
        t.alt_m,
        e.corrected_final_lat_rad - t.lat_rad,
        e.corrected_final_lon_rad - t.lon_rad,
    );
    let pc = e.final_position_covariance_m2.ok_or_else(no_sigma)?;
    let pv = nalgebra::Vector2::new(pos.0, pos.1);
    let pos_nees = (pv.transpose() * pc.try_inverse().unwrap_or_default() * pv)[0];
    let unit = |i: usize| if i < 3 { DEG_PER_H } else { MICRO_G };
    let s = e.sigma().ok_or_else(no_sigma)?;
    Ok(Outcome::Estimated(Trial {
        err: std::array::from_fn(|i| d[i] / unit(i)),
        z: std::array::from_fn(|i| d[i] / s[i]),
        suspect: e.quality.verdict != crate::nav::estimator::Verdict::Accepted,
        reasons: e.quality.reasons.clone(),
        sigma: std::array::from_fn(|i| s[i] / unit(i)),
        nees,
        pos,
        pos_sigma: e.final_position_sigma_m().ok_or_else(no_sigma)?,
        pos_nees,
        final_park_s: e.rest.last.duration_s(),
    }))
}

/// `run(seed)` for every seed, spread over all cores; results in seed order.
pub(super) fn on_all_cores<T: Send>(seeds: &[u64], run: impl Fn(u64) -> T + Sync) -> Vec<T> {
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .max(1);
    let run = &run;
    let mut lanes: Vec<Vec<(usize, T)>> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads)
            .map(|lane| {
                s.spawn(move || {
                    seeds
                        .iter()
                        .enumerate()
                        .skip(lane)
                        .step_by(threads)
                        .map(|(i, seed)| (i, run(*seed)))
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().unwrap_or_default())
            .collect()
    });
    let mut all: Vec<(usize, T)> = lanes.iter_mut().flat_map(std::mem::take).collect();
    all.sort_by_key(|(i, _)| *i);
    all.into_iter().map(|(_, t)| t).collect()
}

/// Runs `flights` noisy flights of `profile` (seeds `first_seed..`) on all cores.
pub fn noise_study(
    profile: &ProfileParams,
    flights: usize,
    first_seed: u64,
) -> anyhow::Result<NoiseStudy> {
    let seeds: Vec<u64> = (first_seed..first_seed + flights as u64).collect();
    let trials = on_all_cores(&seeds, |seed| trial(profile, seed))
        .into_iter()
        .collect::<anyhow::Result<Vec<Trial>>>()?;
    let n = trials.len().max(1) as f64;
    let mean = |f: &dyn Fn(&Trial) -> f64| trials.iter().map(f).sum::<f64>() / n;
    let rms =
        |f: &dyn Fn(&Trial) -> f64| (trials.iter().map(|t| f(t).powi(2)).sum::<f64>() / n).sqrt();
    let mean_nees = mean(&|t| t.nees);
    let mean_position_nees = mean(&|t| t.pos_nees);
    let band5 = 3.0 * (10.0 / n).sqrt();
    let band2 = 3.0 * (4.0 / n).sqrt();
    let mut md = String::new();
    let _ = writeln!(md, "# Noise Monte Carlo\n");
    let _ = writeln!(
        md,
        "{} flights of `{}` (route seed {}, final park {:.0} s after trimming), navigation-class noise (ARW {} °/√h, VRW {} µg/√Hz) and turn-on repeatability ({} °/h, {} µg), biases of Table 1 set 1; iterated estimator with the class's noise levels. Noise seeds {}..={}. Generated by `recal experiment noise`.\n",
        trials.len(),
        profile.name,
        profile.seed,
        mean(&|t| t.final_park_s),
        NAVIGATION.arw_deg_sqrt_h,
        NAVIGATION.vrw_ug_sqrt_hz,
        NAVIGATION.repeatability_gyro_deg_h,
        NAVIGATION.repeatability_accel_ug,
        first_seed,
        first_seed + flights as u64 - 1
    );
    let _ = writeln!(
        md,
        "| quantity | RMS error | mean predicted σ | RMS of error/σ (1 when σ is honest) |"
    );
    let _ = writeln!(md, "|---|---|---|---|");
    for (i, name) in [
        "gyro X [°/h]",
        "gyro Y [°/h]",
        "gyro Z [°/h]",
        "accel X [µg]",
        "accel Z [µg]",
    ]
    .iter()
    .enumerate()
    {
        let _ = writeln!(
            md,
            "| {name} | {:.4} | {:.4} | {:.2} |",
            rms(&|t| t.err[i]),
            mean(&|t| t.sigma[i]),
            rms(&|t| t.z[i])
        );
    }
    let _ = writeln!(
        md,
        "| final position north [m] | {:.0} | {:.0} | {:.2} |",
        rms(&|t| t.pos.0),
        mean(&|t| t.pos_sigma[0]),
        rms(&|t| t.pos.0 / t.pos_sigma[0])
    );
    let _ = writeln!(
        md,
        "| final position east [m] | {:.0} | {:.0} | {:.2} |",
        rms(&|t| t.pos.1),
        mean(&|t| t.pos_sigma[1]),
        rms(&|t| t.pos.1 / t.pos_sigma[1])
    );
    let _ = writeln!(
        md,
        "\nMean NEES of ε̂: {mean_nees:.2} (χ²₅ expectation 5, 99.7 % band ± {band5:.2}); of the corrected final position: {mean_position_nees:.2} (χ²₂: 2 ± {band2:.2})."
    );
    let z_pairs = trials.iter().flat_map(|t| t.z).collect::<Vec<_>>();
    let _ = writeln!(
        md,
        "\n|z| > 3 in {} of {} flight × axis pairs, largest {:.2}.",
        z_pairs.iter().filter(|z| z.abs() > 3.0).count(),
        z_pairs.len(),
        z_pairs.iter().fold(0.0f64, |m, z| m.max(z.abs()))
    );
    let alarms: Vec<&Trial> = trials.iter().filter(|t| t.suspect).collect();
    let _ = writeln!(
        md,
        "\nFalse alarms (every flight is clean, the checks are designed for 0.1 %): {} of {} marked `suspect`.",
        alarms.len(),
        trials.len()
    );
    for t in alarms {
        let _ = writeln!(md, "- {}", t.reasons.join("; "));
    }
    Ok(NoiseStudy {
        report: Report {
            name: "noise".into(),
            markdown: md,
            files: Vec::new(),
        },
        mean_nees,
        mean_position_nees,
        flights: trials.len(),
    })
}

//! `recal calibrate`: estimates one flight's sensor errors and final position error; a
//! readable table by default, exactly one JSON document on stdout with `--json`. Exit 0
//! whenever an estimate is produced (a suspect one too); non-zero when the log is refused or
//! an error occurs.

use super::args::{self, Noise};
use crate::log::read_log_file;
use crate::nav::count::to_usize;
use crate::nav::estimator::{BiasSet, CalibrationOptions, Variant};
use crate::nav::sensor_class::SensorClass;
use crate::nav::transition::{NoiseDensities, Scheme};
use crate::nav::units::{DEG_PER_H, DEG_PER_SQRT_H, MICRO_G};
use crate::wire::{EstimateJson, NoiseJson};
use anyhow::Result;
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct CalibrateArgs {
    /// The flight log (CSV or binary, plain, gzip or zstd).
    log: PathBuf,
    /// Estimator: `paper` (one linearisation, Euler at τ) or `iterated` (Gauss–Newton).
    #[arg(long, default_value = "iterated")]
    variant: Variant,
    /// The gyro drifts X,Y,Z the unit flew compensated with [°/h] (the a-priori set).
    #[arg(long, value_parser = args::vec3, allow_hyphen_values = true)]
    prior_gyro_deg_h: Option<[f64; 3]>,
    /// The accelerometer biases X,Y,Z the unit flew compensated with [µg].
    #[arg(long, value_parser = args::vec3, allow_hyphen_values = true)]
    prior_accel_ug: Option<[f64; 3]>,
    /// Sensor class whose noise levels give the covariance: navigation or intermediate.
    #[arg(long)]
    sensor_class: Option<String>,
    /// Noise levels for the covariance instead of a class: ARW,VRW in °/√h and µg/√Hz.
    #[arg(long, value_parser = args::noise, conflicts_with = "sensor_class")]
    noise: Option<Noise>,
    /// Step of the transition [s]: Euler when equal to the sample period, RK4 otherwise
    /// (default: the variant's — paper: Euler at τ, iterated: RK4 at 1 s).
    #[arg(long)]
    transition_step_s: Option<f64>,
    /// Refuse above this scaled condition number.
    #[arg(long, default_value_t = 100.0)]
    max_condition: f64,
    /// Minimum rest window length after trimming [s].
    #[arg(long, default_value_t = 120.0)]
    min_rest_s: f64,
    /// Print one JSON document instead of the table.
    #[arg(long)]
    json: bool,
}

/// The `--sensor-class` named, if any.
fn class_of(a: &CalibrateArgs) -> Result<Option<SensorClass>> {
    a.sensor_class
        .as_deref()
        .map(|name| {
            SensorClass::named(name).ok_or_else(|| {
                anyhow::anyhow!(
                    "unknown sensor class `{name}`; expected navigation or intermediate"
                )
            })
        })
        .transpose()
}

fn noise_of(a: &CalibrateArgs, class: Option<&SensorClass>) -> Option<Noise> {
    match class {
        Some(c) => Some(Noise {
            arw_deg_sqrt_h: c.arw_deg_sqrt_h,
            vrw_ug_sqrt_hz: c.vrw_ug_sqrt_hz,
        }),
        None => a.noise,
    }
}

pub fn run(a: CalibrateArgs) -> Result<ExitCode> {
    let log = read_log_file(&a.log)?;
    let prior = BiasSet {
        gyro_rad_s: a
            .prior_gyro_deg_h
            .unwrap_or_default()
            .map(|v| v * DEG_PER_H),
        accel_m_s2: a.prior_accel_ug.unwrap_or_default().map(|v| v * MICRO_G),
    };
    let class = class_of(&a)?;
    let noise = noise_of(&a, class.as_ref());
    let rate = log.samples.rate_hz;
    let scheme = a.transition_step_s.map(|s| {
        let n = to_usize((s * rate).round().max(1.0));
        if n <= 1 {
            Scheme::Euler
        } else {
            Scheme::Rk4 { step_samples: n }
        }
    });
    let mut opts = CalibrationOptions {
        variant: a.variant,
        prior,
        scheme,
        noise: noise.map(|n| NoiseDensities {
            gyro_rad_sqrt_s: n.arw_deg_sqrt_h * DEG_PER_SQRT_H,
            accel_m_s2_sqrt_hz: n.vrw_ug_sqrt_hz * MICRO_G,
        }),
        max_condition: a.max_condition,
        ..Default::default()
    };
    if let Some(c) = &class {
        opts.rest = crate::nav::rest::RestOptions::for_class(c);
    }
    opts.rest.min_s = a.min_rest_s;
    let started = std::time::Instant::now();
    let estimate = crate::calibrate(&log, &opts)?;
    tracing::info!(
        variant = a.variant.name(),
        iterations = estimate.iterations,
        seconds = started.elapsed().as_secs_f64(),
        "calibrated"
    );
    let json = EstimateJson::new(
        &log.header,
        &estimate,
        &prior,
        noise.map(|n| NoiseJson {
            arw_deg_sqrt_h: n.arw_deg_sqrt_h,
            vrw_ug_sqrt_hz: n.vrw_ug_sqrt_hz,
        }),
    );
    let mut o = std::io::stdout().lock();
    if a.json {
        serde_json::to_writer_pretty(&mut o, &json)?;
        writeln!(o)?;
    } else {
        print_table(&mut o, &json)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn print_table(o: &mut impl Write, e: &EstimateJson) -> std::io::Result<()> {
    let s = e.sigma.as_ref();
    let pm = |v: Option<f64>, digits: usize| match v {
        Some(v) => format!(" ± {v:.digits$}"),
        None => String::new(),
    };
    writeln!(
        o,
        "unit {} flight {} — {} estimator, {} iterations, stopped: {}",
        e.unit_serial,
        e.started_at,
        e.variant,
        e.iterations,
        e.termination.replace('_', " ")
    )?;
    writeln!(o)?;
    writeln!(o, "sensor error (measured − true)          estimate")?;
    let g = &e.gyro_drift_deg_h;
    writeln!(
        o,
        "  gyro X drift        [°/h]   {:>12.6}{}",
        g.x,
        pm(s.map(|s| s.gyro_drift_deg_h.x), 6)
    )?;
    writeln!(
        o,
        "  gyro Y drift        [°/h]   {:>12.6}{}",
        g.y,
        pm(s.map(|s| s.gyro_drift_deg_h.y), 6)
    )?;
    writeln!(
        o,
        "  gyro Z drift        [°/h]   {:>12.6}{}",
        g.z,
        pm(s.map(|s| s.gyro_drift_deg_h.z), 6)
    )?;
    writeln!(
        o,
        "  accel X bias        [µg]    {:>12.3}{}",
        e.accel_bias_ug.x,
        pm(s.map(|s| s.accel_bias_ug.x), 3)
    )?;
    writeln!(
        o,
        "  accel Z bias        [µg]    {:>12.3}{}",
        e.accel_bias_ug.z,
        pm(s.map(|s| s.accel_bias_ug.z), 3)
    )?;
    writeln!(o)?;
    let p = &e.final_position_error_m;
    writeln!(
        o,
        "final position error  [m]     north {:.1}{}, east {:.1}{}",
        p.north,
        pm(s.map(|s| s.final_position_error_m.north), 1),
        p.east,
        pm(s.map(|s| s.final_position_error_m.east), 1)
    )?;
    writeln!(
        o,
        "corrected final position      {:.7}°, {:.7}°",
        e.corrected_final_position_deg.lat, e.corrected_final_position_deg.lon
    )?;
    writeln!(o, "condition number              {:.2}", e.condition_number)?;
    let r = &e.rest_windows_s;
    writeln!(
        o,
        "rest windows [s]              initial {:.1}–{:.1}, final {:.1}–{:.1}",
        r.initial[0], r.initial[1], r.last[0], r.last[1]
    )?;
    let g = &e.recorder_gaps;
    if g.gaps > 0 {
        writeln!(
            o,
            "recorder gaps                 {} bridged ({} samples, longest {:.3} s; σ includes them)",
            g.gaps, g.bridged_samples, g.longest_s
        )?;
        for h in &g.holds {
            writeln!(
                o,
                "  of which a recorder hold    at t = {:.2} s: {} copies of the last record ({:.3} s) replaced",
                h.t_s, h.samples, h.duration_s
            )?;
        }
    }
    if let Some(p) = &e.park_consistency {
        writeln!(
            o,
            "park residual χ²              initial {:.0} / {}, final {:.0} / {}",
            p.initial.chi2, p.initial.measurements, p.last.chi2, p.last.measurements
        )?;
        let halves = |r: &crate::wire::ParkResidualJson| match (r.halves_z, r.halves_chi2) {
            (Some([a, b]), Some(c)) => format!(
                "({:.1}, {:.1}) then ({:.1}, {:.1}) σ, χ² {c:.1}",
                a[0], a[1], b[0], b[1]
            ),
            _ => "—".to_string(),
        };
        writeln!(
            o,
            "park halves (N, E)            initial {}, final {}",
            halves(&p.initial),
            halves(&p.last)
        )?;
    }
    writeln!(
        o,
        "quality                       {}{}",
        e.quality.verdict,
        if e.quality.reasons.is_empty() {
            String::new()
        } else {
            format!(": {}", e.quality.reasons.join("; "))
        }
    )?;
    Ok(())
}

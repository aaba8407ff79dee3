//! `recal simulate`: a reference flight with chosen sensor errors, streamed to a log file
//! (CSV or binary, compressed by extension) and optionally a truth file.

use super::args::{self, Noise};
use super::progress;
use crate::log::compress::CompressedWriter;
use crate::log::truth::{TruthRow, TruthWriter};
use crate::log::{LogFormat, LogHeader, LogWriter, Row};
use crate::nav::earth::EarthModel;
use crate::nav::samples::SampleKind;
use crate::nav::units::{m_s2_to_ug, rad_s_to_deg_h};
use crate::sim::disturbance::{Axis, DisturbanceSpec, Park, Recorder, RecorderFaults};
use crate::sim::profile::ProfileParams;
use crate::sim::sensors::{BiasSet, SensorErrors};
use crate::sim::{SimConfig, Simulator};
use anyhow::{Context, Result, bail};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;
use time::OffsetDateTime;
use time::format_description::well_known::Rfc3339;

#[derive(clap::Args, Debug)]
pub struct SimulateArgs {
    /// Flight profile: heavy-5h, short-2h, hop-1h, parked.
    #[arg(long, default_value = "heavy-5h")]
    profile: String,
    /// A named constant-bias set: table1:1..2, table2:1..11 (method.md §10).
    #[arg(long)]
    sensors: Option<String>,
    /// Gyro drifts X,Y,Z [°/h] (overrides --sensors).
    #[arg(long, value_parser = args::vec3, allow_hyphen_values = true)]
    gyro_drift_deg_h: Option<[f64; 3]>,
    /// Accelerometer biases X,Y,Z [µg] (overrides --sensors).
    #[arg(long, value_parser = args::vec3, allow_hyphen_values = true)]
    accel_bias_ug: Option<[f64; 3]>,
    /// White noise: navigation, intermediate, none, or ARW,VRW in °/√h and µg/√Hz.
    #[arg(long, default_value = "none", value_parser = args::noise)]
    noise: Noise,
    /// Turn-on repeatability (1σ): navigation, intermediate, none, or GYRO,ACCEL in °/h and µg.
    #[arg(long, default_value = "none", value_parser = args::repeatability)]
    repeatability: (f64, f64),
    /// Scale-factor errors of the gyros X,Y,Z [ppm].
    #[arg(long, value_parser = args::vec3, allow_hyphen_values = true)]
    gyro_scale_ppm: Option<[f64; 3]>,
    /// Scale-factor errors of the accelerometers X,Y,Z [ppm].
    #[arg(long, value_parser = args::vec3, allow_hyphen_values = true)]
    accel_scale_ppm: Option<[f64; 3]>,
    /// Earth model the flight is flown on (and the log declares).
    #[arg(long, default_value = "wgs84")]
    earth: EarthModel,
    /// Sample kind written: rate or increment.
    #[arg(long, default_value = "rate")]
    sample_kind: SampleKind,
    /// Seed of the turn-on biases and the noise.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Seed of the route (turn angles, banks and placements).
    #[arg(long, default_value_t = 1)]
    route_seed: u64,
    /// Length of the initial park [s] (profile default otherwise).
    #[arg(long)]
    park_start_s: Option<f64>,
    /// Length of the final park [s] (profile default otherwise).
    #[arg(long)]
    park_end_s: Option<f64>,
    #[arg(long, default_value = "SN-SIM-0001")]
    unit_serial: String,
    #[arg(long)]
    aircraft: Option<String>,
    /// Power-on time (RFC 3339, UTC).
    #[arg(long, default_value = "2026-12-01T06:00:00Z")]
    started_at: String,
    /// The unit's operating hours at power-on (written as `unit_hour_meter_h`).
    #[arg(long)]
    unit_hour_meter_h: Option<f64>,
    /// IMU rate [Hz].
    #[arg(long, default_value_t = 100.0)]
    rate_hz: f64,
    /// Wind rocking in roll and pitch while parked: peak angle [deg].
    #[arg(long, default_value_t = 0.0)]
    rock_deg: f64,
    /// Rocking frequency band LOW,HIGH [Hz].
    #[arg(long, value_parser = args::pair, default_value = "0.3,1")]
    rock_hz: (f64, f64),
    /// Which park rocks: initial, final or both.
    #[arg(long, default_value = "both")]
    rock_park: Park,
    /// Rock only during the first this many seconds of each park.
    #[arg(long)]
    rock_first_s: Option<f64>,
    /// Jolts (baggage, doors) per park.
    #[arg(long, default_value_t = 0)]
    jolts: usize,
    /// Peak acceleration of a jolt [g].
    #[arg(long, default_value_t = 0.01)]
    jolt_g: f64,
    /// Which park is jolted: initial, final or both.
    #[arg(long, default_value = "both")]
    jolt_park: Park,
    /// Slow settling while parked (deplaning, fuel) [deg].
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    settle_deg: f64,
    /// Duration of the settling [s].
    #[arg(long, default_value_t = 120.0)]
    settle_s: f64,
    /// Axis of the settling: pitch or roll.
    #[arg(long, default_value = "pitch")]
    settle_axis: Axis,
    /// Which park settles: initial, final or both.
    #[arg(long, default_value = "final")]
    settle_park: Park,
    /// Height of the IMU above the rocking axis [m].
    #[arg(long, default_value_t = 3.0)]
    lever_arm_m: f64,
    /// Recorder: single samples dropped at random in flight.
    #[arg(long, default_value_t = 0)]
    drop_samples: usize,
    /// Recorder: a dropout in flight, START,LENGTH [s].
    #[arg(long, value_parser = args::pair)]
    dropout_s: Option<(f64, f64)>,
    /// Recorder: a zero-filled block in flight, START,LENGTH [s].
    #[arg(long, value_parser = args::pair)]
    zero_block_s: Option<(f64, f64)>,
    /// Recorder: timestamp jitter, uniform in ± this [µs].
    #[arg(long, default_value_t = 0.0)]
    jitter_us: f64,
    /// Recorder: a hold in flight, START,LENGTH [s]: all six channels repeat the last record.
    #[arg(long, value_parser = args::pair)]
    hold_s: Option<(f64, f64)>,
    /// Recorder: quantisation steps GYRO,ACCEL as rates [rad/s, m/s²] (a 16-bit ±400 °/s
    /// gyro: 2.13e-4; a 16-bit ±8 g accelerometer: 2.39e-3).
    #[arg(long, value_parser = args::pair)]
    lsb: Option<(f64, f64)>,
    /// Log to write: .csv, .rlog, optionally .gz or .zst.
    #[arg(short = 'o', long = "out")]
    out: PathBuf,
    /// Truth file to write (CSV).
    #[arg(long)]
    truth: Option<PathBuf>,
}

/// The simulation configuration the arguments describe.
fn config(a: &SimulateArgs) -> Result<SimConfig> {
    let mut profile =
        ProfileParams::named_with_route(&a.profile, a.route_seed).map_err(anyhow::Error::msg)?;
    if let Some(p) = a.park_start_s {
        profile.park_start_s = p;
    }
    if let Some(p) = a.park_end_s {
        profile.park_end_s = p;
    }
    profile.disturbances = DisturbanceSpec {
        rocking_deg: a.rock_deg,
        rocking_band_hz: a.rock_hz,
        rocking_park: a.rock_park,
        rocking_first_s: a.rock_first_s,
        jolts: a.jolts,
        jolt_g: a.jolt_g,
        jolt_park: a.jolt_park,
        settling_deg: a.settle_deg,
        settling_s: a.settle_s,
        settling_axis: a.settle_axis,
        settling_park: a.settle_park,
        lever_arm_m: a.lever_arm_m,
        seed: a.seed,
    };
    let mut bias = match &a.sensors {
        Some(name) => BiasSet::named(name).with_context(|| {
            format!("unknown sensor set `{name}`; known: table1:1..2, table2:1..11")
        })?,
        None => BiasSet::default(),
    };
    if let Some(g) = a.gyro_drift_deg_h {
        bias.gyro_deg_h = g;
    }
    if let Some(b) = a.accel_bias_ug {
        bias.accel_ug = b;
    }
    if a.rate_hz.is_nan() || a.rate_hz <= 0.0 {
        bail!("--rate-hz must be positive");
    }
    Ok(SimConfig {
        profile,
        earth: a.earth,
        sample_kind: a.sample_kind,
        rate_hz: a.rate_hz,
        sensors: SensorErrors {
            bias,
            gyro_scale_ppm: a.gyro_scale_ppm.unwrap_or_default(),
            accel_scale_ppm: a.accel_scale_ppm.unwrap_or_default(),
            arw_deg_sqrt_h: a.noise.arw_deg_sqrt_h,
            vrw_ug_sqrt_hz: a.noise.vrw_ug_sqrt_hz,
            repeatability_gyro_deg_h: a.repeatability.0,
            repeatability_accel_ug: a.repeatability.1,
        },
        seed: a.seed,
    })
}

pub fn run(a: SimulateArgs) -> Result<ExitCode> {
    let cfg = config(&a)?;
    let started_at = OffsetDateTime::parse(&a.started_at, &Rfc3339)
        .with_context(|| format!("--started-at `{}` is not RFC 3339", a.started_at))?;
    if !crate::log::header::is_identifier(&a.unit_serial) {
        bail!("--unit-serial must be 1–64 letters, digits, `-`, `_` or `.`");
    }
    let mut header = LogHeader::new(
        &a.unit_serial,
        started_at,
        cfg.rate_hz,
        cfg.profile.start_lat_deg,
        cfg.profile.start_lon_deg,
    );
    header.aircraft = a.aircraft.clone();
    header.earth_model = cfg.earth;
    header.sample_kind = cfg.sample_kind;
    header.unit_hour_meter_h = a.unit_hour_meter_h;

    let sim = Simulator::new(cfg.clone());
    let n = sim.len();
    tracing::info!(
        profile = %cfg.profile.name, samples = n, duration_s = sim.trajectory.plan.end_s,
        earth = %cfg.earth, kind = %cfg.sample_kind, "simulating"
    );
    let gyro = sim.sensors.gyro_bias_rad_s.map(rad_s_to_deg_h);
    let accel = sim.sensors.accel_bias_m_s2.map(m_s2_to_ug);
    header
        .extra
        .push(("simulated_profile".into(), cfg.profile.name.clone()));
    header.extra.push((
        "simulated_gyro_drift_deg_h".into(),
        format!("{},{},{}", gyro[0], gyro[1], gyro[2]),
    ));
    header.extra.push((
        "simulated_accel_bias_ug".into(),
        format!("{},{},{}", accel[0], accel[1], accel[2]),
    ));

    let sink = CompressedWriter::create(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let mut log = LogWriter::new(sink, &header, LogFormat::for_path(&a.out), true)?;
    let mut truth = match &a.truth {
        Some(p) => {
            let f = std::fs::File::create(p)
                .with_context(|| format!("cannot create {}", p.display()))?;
            let meta = [
                ("earth_model", cfg.earth.to_string()),
                ("profile", cfg.profile.name.clone()),
                ("route_seed", cfg.profile.seed.to_string()),
                ("seed", cfg.seed.to_string()),
            ];
            Some(TruthWriter::new(
                std::io::BufWriter::with_capacity(1 << 20, f),
                &meta,
            )?)
        }
        None => None,
    };
    let faults = RecorderFaults {
        dropped_samples: a.drop_samples,
        dropout: a.dropout_s,
        zero_block: a.zero_block_s,
        jitter_s: a.jitter_us * 1e-6,
        hold: a.hold_s,
        freeze: None,
        lsb: a.lsb.map(|(g, acc)| [g, acc]),
        seed: a.seed,
    };
    let plan = &sim.trajectory.plan;
    let mut recorder = Recorder::new(
        faults,
        cfg.sample_kind,
        cfg.rate_hz,
        plan.phases.get(1).map_or(0.0, |p| p.1),
        plan.phases.last().map_or(plan.end_s, |p| p.1),
    );
    let pb = progress::bar(n as u64, "simulating");
    for (k, mut s) in sim.enumerate() {
        let Some(t_s) = recorder.record(k, s.truth.t_s, &mut s.gyro, &mut s.accel) else {
            continue;
        };
        log.write_row(&Row {
            t_s,
            gyro: s.gyro,
            accel: s.accel,
            baro_alt_m: s.baro_alt_m,
            baro_vs_m_s: Some(s.baro_vs_m_s),
        })?;
        if let Some(t) = truth.as_mut() {
            t.write_row(&truth_row(&s.truth))?;
        }
        if k % 10_000 == 0 {
            pb.set_position(k as u64);
        }
    }
    pb.finish_and_clear();
    log.finish()?.finish()?;
    if let Some(t) = truth {
        t.finish()?
            .into_inner()
            .map_err(|e| e.into_error())?
            .sync_all()?;
    }
    let mut out = std::io::stdout().lock();
    writeln!(
        out,
        "wrote {} ({n} samples, {:.0} s)",
        a.out.display(),
        (n - 1) as f64 / cfg.rate_hz
    )?;
    writeln!(
        out,
        "gyro drift of this power-up [°/h]: {:.6} {:.6} {:.6}",
        gyro[0], gyro[1], gyro[2]
    )?;
    writeln!(
        out,
        "accel bias of this power-up [µg]:  {:.3} {:.3} {:.3}",
        accel[0], accel[1], accel[2]
    )?;
    if let Some(p) = &a.truth {
        writeln!(out, "wrote truth {}", p.display())?;
    }
    Ok(ExitCode::SUCCESS)
}

/// A true state in the truth file's units.
pub fn truth_row(t: &crate::sim::trajectory::TruthState) -> TruthRow {
    TruthRow {
        t_s: t.t_s,
        lat_deg: t.lat_rad.to_degrees(),
        lon_deg: t.lon_rad.to_degrees(),
        alt_m: t.alt_m,
        v_north_m_s: t.velocity.n(),
        v_up_m_s: t.velocity.h(),
        v_east_m_s: t.velocity.e(),
        heading_deg: t.attitude.heading_rad.to_degrees(),
        pitch_deg: t.attitude.pitch_rad.to_degrees(),
        roll_deg: t.attitude.roll_rad.to_degrees(),
    }
}

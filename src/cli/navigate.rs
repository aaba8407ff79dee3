//! `recal navigate`: runs the SINS over a log, from the true initial state when a truth file
//! is given (else from a gyrocompass alignment over the initial rest window), prints the final
//! state and, with a truth file, the errors along the way.

use super::progress;
use crate::log::compress::CompressedWriter;
use crate::log::read_log_file;
use crate::log::truth::{Truth, TruthRow, TruthWriter, read_truth};
use crate::nav::attitude::{Euler, wrap_angle};
use crate::nav::earth::Earth;
use crate::nav::equations::{HEADING, LAT, LON, PITCH, ROLL, State, V_EAST, V_NORTH};
use crate::nav::inputs::{Correction, InputSource};
use crate::nav::sins::{self, Start, attitude_of};
use anyhow::{Context, Result, bail};
use std::io::Write;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args, Debug)]
pub struct NavigateArgs {
    /// The flight log (CSV or binary, plain, gzip or zstd).
    log: PathBuf,
    /// Truth file of a simulated flight: start from its first state and report errors.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Write the SINS trajectory (truth-file columns).
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Largest errors against the truth.
#[derive(Default)]
struct Worst {
    position_m: f64,
    velocity_m_s: f64,
    attitude_rad: f64,
}

pub fn run(a: NavigateArgs) -> Result<ExitCode> {
    let log = read_log_file(&a.log)?;
    let h = &log.header;
    let samples = &log.samples;
    let truth = match &a.truth {
        Some(p) => {
            let f =
                std::fs::File::open(p).with_context(|| format!("cannot open {}", p.display()))?;
            let t =
                read_truth(std::io::BufReader::new(f)).with_context(|| p.display().to_string())?;
            check_truth_matches(&t, &samples.t_s)?;
            Some(t)
        }
        None => None,
    };
    let start = match &truth {
        Some(t) => start_from_truth(&t.rows[0]),
        None => super::align::initial_start(&log)?,
    };
    let earth = h.earth_model;
    let src = InputSource::new(samples, &Correction::default(), 0.5);
    let mut writer = match &a.out {
        Some(p) => Some(TruthWriter::new(
            CompressedWriter::create(p)
                .with_context(|| format!("cannot create {}", p.display()))?,
            &[
                ("source", "recal navigate".to_string()),
                ("earth_model", earth.to_string()),
            ],
        )?),
        None => None,
    };
    let mut worst = Worst::default();
    let mut write_error = None;
    let pb = progress::bar(samples.len() as u64, "navigating");
    let last = sins::navigate(&earth, &src, &start, |k, x, inputs| {
        if let Some(t) = &truth {
            record_errors(&earth, x, &t.rows[k], &mut worst);
        }
        if let Some(w) = writer.as_mut() {
            if let Err(e) = w.write_row(&state_row(
                samples.t_s[k],
                x,
                inputs.vertical.alt_m,
                inputs.vertical.v_up_m_s,
            )) {
                write_error.get_or_insert(e);
            }
        }
        if k % 100_000 == 0 {
            pb.set_position(k as u64);
        }
    });
    pb.finish_and_clear();
    if let Some(e) = write_error {
        return Err(e).context("writing the trajectory");
    }
    if let Some(w) = writer {
        w.finish()?.finish()?;
    }
    print_final(
        &last,
        samples.t_s[samples.len() - 1],
        truth.as_ref(),
        &worst,
        &earth,
    )?;
    Ok(ExitCode::SUCCESS)
}

fn check_truth_matches(t: &Truth, t_s: &[f64]) -> Result<()> {
    if t.rows.len() != t_s.len() {
        bail!(
            "the truth has {} rows but the log {} samples",
            t.rows.len(),
            t_s.len()
        );
    }
    if let Some(k) = t
        .rows
        .iter()
        .zip(t_s)
        .position(|(r, s)| r.t_s.to_bits() != s.to_bits())
    {
        bail!(
            "truth row {k} has t_s = {} but the log's sample has {}",
            t.rows[k].t_s,
            t_s[k]
        );
    }
    Ok(())
}

fn start_from_truth(r: &TruthRow) -> Start {
    Start {
        index: 0,
        lat_rad: r.lat_deg.to_radians(),
        lon_rad: r.lon_deg.to_radians(),
        v_north_m_s: r.v_north_m_s,
        v_east_m_s: r.v_east_m_s,
        attitude: Euler::new(
            r.heading_deg.to_radians(),
            r.pitch_deg.to_radians(),
            r.roll_deg.to_radians(),
        ),
    }
}

fn record_errors<E: Earth>(earth: &E, x: &State<f64>, t: &TruthRow, w: &mut Worst) {
    let (lat, alt) = (t.lat_deg.to_radians(), t.alt_m);
    let r = earth.radii(lat.sin(), alt);
    let dn = (x[LAT] - lat) * r.north_m;
    let de = (x[LON] - t.lon_deg.to_radians()) * r.east_m * lat.cos();
    w.position_m = w.position_m.max(dn.hypot(de));
    w.velocity_m_s = w
        .velocity_m_s
        .max((x[V_NORTH] - t.v_north_m_s).hypot(x[V_EAST] - t.v_east_m_s));
    for (s, tr) in [
        (x[HEADING], t.heading_deg),
        (x[PITCH], t.pitch_deg),
        (x[ROLL], t.roll_deg),
    ] {
        w.attitude_rad = w.attitude_rad.max(wrap_angle(s - tr.to_radians()).abs());
    }
}

fn state_row(t_s: f64, x: &State<f64>, alt_m: f64, v_up: f64) -> TruthRow {
    let att = attitude_of(x);
    TruthRow {
        t_s,
        lat_deg: x[LAT].to_degrees(),
        lon_deg: x[LON].to_degrees(),
        alt_m,
        v_north_m_s: x[V_NORTH],
        v_up_m_s: v_up,
        v_east_m_s: x[V_EAST],
        heading_deg: att.heading_rad.to_degrees(),
        pitch_deg: att.pitch_rad.to_degrees(),
        roll_deg: att.roll_rad.to_degrees(),
    }
}

fn print_final<E: Earth>(
    x: &State<f64>,
    t_end: f64,
    truth: Option<&Truth>,
    w: &Worst,
    earth: &E,
) -> Result<()> {
    let att = attitude_of(x);
    let mut o = std::io::stdout().lock();
    writeln!(o, "final state at t = {t_end} s")?;
    writeln!(
        o,
        "  lat, lon       {:.9}°, {:.9}°",
        x[LAT].to_degrees(),
        x[LON].to_degrees()
    )?;
    writeln!(
        o,
        "  v north, east  {:.6} m/s, {:.6} m/s",
        x[V_NORTH], x[V_EAST]
    )?;
    writeln!(
        o,
        "  heading, pitch, roll  {:.6}°, {:.6}°, {:.6}°",
        att.heading_rad.to_degrees(),
        att.pitch_rad.to_degrees(),
        att.roll_rad.to_degrees()
    )?;
    if let Some(t) = truth {
        let last = t.rows[t.rows.len() - 1];
        let lat = last.lat_deg.to_radians();
        let r = earth.radii(lat.sin(), last.alt_m);
        let dn = (x[LAT] - lat) * r.north_m;
        let de = (x[LON] - last.lon_deg.to_radians()) * r.east_m * lat.cos();
        writeln!(o, "final position error  north {dn:.4} m, east {de:.4} m")?;
        writeln!(o, "largest errors over the flight:")?;
        writeln!(o, "  position  {:.6e} m", w.position_m)?;
        writeln!(o, "  velocity  {:.6e} m/s", w.velocity_m_s)?;
        writeln!(o, "  attitude  {:.6e} rad", w.attitude_rad)?;
    }
    Ok(())
}

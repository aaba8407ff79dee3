//! The paper's experiments (method.md §10), reproduced and then beaten: E1 model adequacy,
//! E2 Table 2, E3 next power-up, and the noise Monte Carlo. Each returns a report — Markdown
//! plus CSV and SVG files — that the CLI writes to disk; nothing here does I/O. A reference
//! flight the core refuses is an error of the experiment, reported, never a panic.

mod adequacy;
mod disturbances;
mod next_power_up;
mod noise;
mod table2;

pub use adequacy::{AdequacyCase, adequacy, adequacy_case};
pub use disturbances::{Case, CaseResult, cases, disturbance_study, run_case};
pub use next_power_up::{NextPowerUp, next_power_up};
pub use noise::{NoiseStudy, noise_study};
pub use table2::table2;

use crate::nav::alignment::{gyrocompass, window_means};
use crate::nav::earth::{Earth, EarthModel};
use crate::nav::equations::{LAT, LON, State};
use crate::nav::inputs::{Correction, InputSource, Inputs};
use crate::nav::rest::{RestOptions, RestWindows, find_rest_windows};
use crate::nav::sins::{self, Start};
use crate::sim::SimulatedFlight;
use crate::sim::sensors::{BiasSet, SensorErrors};
use anyhow::{Context, Result};

/// A generated report: Markdown and the files it links to.
#[derive(Clone, Debug, Default)]
pub struct Report {
    pub name: String,
    pub markdown: String,
    /// `(file name, contents)`.
    pub files: Vec<(String, String)>,
}

/// Sensor errors with only constant biases from a named set.
pub fn biases(set: &str) -> SensorErrors {
    SensorErrors {
        bias: BiasSet::named(set).unwrap_or_default(),
        ..Default::default()
    }
}

/// Rest windows of a simulated flight.
pub fn windows_of(f: &SimulatedFlight, earth: EarthModel) -> Result<RestWindows> {
    find_rest_windows(
        &f.samples,
        earth,
        f.start_lat_deg.to_radians(),
        &RestOptions::default(),
    )
    .context("a simulated reference flight without both rest windows")
}

/// Aligns over the initial window (with `correction` applied) and runs the SINS, calling
/// `observe` at every sample. Returns the start used.
pub fn aligned_run(
    f: &SimulatedFlight,
    earth: EarthModel,
    windows: &RestWindows,
    correction: &Correction,
    mut observe: impl FnMut(usize, &State<f64>, &Inputs),
) -> Result<Start> {
    let src = InputSource::new(&f.samples, correction, 0.5);
    let w = windows.initial;
    let attitude = gyrocompass(&window_means(&src, w.start, w.end))
        .context("gyrocompassing a simulated flight's initial park")?;
    let start = Start {
        index: w.end,
        lat_rad: f.start_lat_deg.to_radians(),
        lon_rad: f.start_lon_deg.to_radians(),
        v_north_m_s: 0.0,
        v_east_m_s: 0.0,
        attitude,
    };
    sins::navigate(&earth, &src, &start, &mut observe);
    Ok(start)
}

/// (north, east) metres of a (δφ, δλ) difference at latitude `lat`, height `alt`.
pub fn to_metres(earth: EarthModel, lat: f64, alt: f64, dlat: f64, dlon: f64) -> (f64, f64) {
    let r = earth.radii(lat.sin(), alt);
    (dlat * r.north_m, dlon * r.east_m * lat.cos())
}

/// Position error of a state against the truth at sample `k`, metres north/east.
pub fn position_error_m(
    f: &SimulatedFlight,
    earth: EarthModel,
    k: usize,
    x: &State<f64>,
) -> (f64, f64) {
    let t = &f.truth[k];
    to_metres(
        earth,
        t.lat_rad,
        t.alt_m,
        x[LAT] - t.lat_rad,
        x[LON] - t.lon_rad,
    )
}

/// A CSV document from a header and rows.
pub fn csv(header: &[&str], rows: &[Vec<f64>]) -> String {
    let mut s = header.join(",");
    s.push('\n');
    let mut b = ryu::Buffer::new();
    for r in rows {
        let mut first = true;
        for v in r {
            if !first {
                s.push(',');
            }
            first = false;
            s.push_str(b.format(*v));
        }
        s.push('\n');
    }
    s
}

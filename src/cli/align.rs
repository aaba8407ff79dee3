//! The initial state of a log without a truth file: gyrocompass over the initial rest window,
//! zero velocity, the header's position, at the window's end (method.md §5).

use crate::log::FlightLog;
use crate::nav::alignment::{gyrocompass, window_means};
use crate::nav::inputs::{Correction, InputSource};
use crate::nav::rest::{RestOptions, find_rest_windows};
use crate::nav::sins::Start;
use anyhow::Result;

pub fn initial_start(log: &FlightLog) -> Result<Start> {
    let h = &log.header;
    let lat = h.initial_lat_deg.to_radians();
    let windows = find_rest_windows(&log.samples, h.earth_model, lat, &RestOptions::default())?;
    let src = InputSource::new(&log.samples, &Correction::default(), 0.5);
    let w = windows.initial;
    let attitude = gyrocompass(&window_means(&src, w.start, w.end))?;
    tracing::info!(
        from_s = w.start_s,
        to_s = w.end_s,
        heading_deg = attitude.heading_rad.to_degrees(),
        "aligned over the initial rest window"
    );
    Ok(Start {
        index: w.end,
        lat_rad: lat,
        lon_rad: h.initial_lon_deg.to_radians(),
        v_north_m_s: 0.0,
        v_east_m_s: 0.0,
        attitude,
    })
}

//! recal — post-flight recalibration of strapdown inertial navigation units.
//!
//! Data flows one way: a log's bytes are parsed by [`log`] into [`nav::samples::Samples`];
//! the pure core in [`nav`] aligns, navigates and (estimator issue) estimates; [`sim`]
//! produces flights whose truth is known. See `ARCHITECTURE.md` for the code map.

pub mod cli;
pub mod log;
pub mod nav;
pub mod sim;
pub mod wire;

use nav::estimator::{CalibrationError, CalibrationOptions, Estimate, Flight};

/// The estimator on a decoded log: its samples, initial position and Earth model.
pub fn flight_of(log: &log::FlightLog) -> Flight<'_> {
    Flight {
        samples: &log.samples,
        initial_lat_rad: log.header.initial_lat_deg.to_radians(),
        initial_lon_rad: log.header.initial_lon_deg.to_radians(),
        earth: log.header.earth_model,
    }
}

/// Calibrates one flight from its log (method.md §7, §9).
pub fn calibrate(
    log: &log::FlightLog,
    options: &CalibrationOptions,
) -> Result<Estimate, CalibrationError> {
    nav::estimator::calibrate(&flight_of(log), options)
}

/// [`calibrate`] on a log the caller gives up: its gaps are bridged in place, so that the
/// job never holds a second copy of the samples (what bounds a worker's memory by the log's
/// size, issue 13). The same estimate as [`calibrate`].
pub fn calibrate_log(
    mut log: log::FlightLog,
    options: &CalibrationOptions,
) -> Result<(Estimate, log::LogHeader), CalibrationError> {
    let gaps = nav::recorder::regularise_in_place(&mut log.samples, &options.recorder)?;
    let estimate = nav::estimator::calibrate_regular(&flight_of(&log), gaps, options)?;
    Ok((estimate, log.header))
}
pub mod experiments;
pub mod fleet;
pub mod plot;
pub mod secret;
pub mod service;
pub mod signing;
pub mod store;

/// Where navigation of a logged flight starts without a truth file: gyrocompass over the
/// initial rest window, zero velocity, the header's position, at the window's end
/// (method.md §4, §5, §8).
pub fn aligned_start(log: &log::FlightLog) -> Result<nav::sins::Start, CalibrationError> {
    use nav::alignment::{gyrocompass, window_means};
    use nav::inputs::{Correction, InputSource};
    let h = &log.header;
    let lat = h.initial_lat_deg.to_radians();
    let windows = nav::rest::find_rest_windows(
        &log.samples,
        h.earth_model,
        lat,
        &nav::rest::RestOptions::default(),
    )?;
    let src = InputSource::new(&log.samples, &Correction::default(), 0.5);
    let w = windows.initial;
    let attitude = gyrocompass(&window_means(&src, w.start, w.end))?;
    Ok(nav::sins::Start {
        index: w.end,
        lat_rad: lat,
        lon_rad: h.initial_lon_deg.to_radians(),
        v_north_m_s: 0.0,
        v_east_m_s: 0.0,
        attitude,
    })
}
pub mod crash;

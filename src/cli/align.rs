//! The initial state of a log without a truth file (see [`crate::aligned_start`]).

use crate::log::FlightLog;
use crate::nav::sins::Start;
use anyhow::Result;

pub fn initial_start(log: &FlightLog) -> Result<Start> {
    let start = crate::aligned_start(log)?;
    tracing::info!(
        to_s = log.samples.t_s[start.index],
        heading_deg = start.attitude.heading_rad.to_degrees(),
        "aligned over the initial rest window"
    );
    Ok(start)
}

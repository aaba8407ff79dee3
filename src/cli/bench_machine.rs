//! What every benchmark shares: the description of the machine it ran on and the header of
//! its simulated flight's log.

use crate::log::LogHeader;
use crate::sim::SimulatedFlight;

/// The header of a benchmark's simulated flight, for unit `serial`.
pub fn bench_header(serial: &str, flight: &SimulatedFlight) -> LogHeader {
    LogHeader::new(
        serial,
        time::macros::datetime!(2026-12-01 06:00:00 UTC),
        flight.samples.rate_hz,
        flight.start_lat_deg,
        flight.start_lon_deg,
    )
}

/// CPU model and core count, for the report.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|s| s.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    format!("{cpu}, {cores} cores")
}

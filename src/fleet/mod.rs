//! The fleet domain (fleet.md), pure — no SQL, no HTTP, no clock: the per-unit joint filter
//! over flights as an incremental state, its RTS smoother, drift rates and limit-crossing
//! forecasts (`filter`), operating hours against the calendar (`calendar`), the alert rules
//! (`alerts`), when a calibration is due by policy (`due`), the fleet's distributions and
//! robust z-scores (`distribution`), thinning a
//! trend for plots (`downsample`), and the
//! versioned stored form of states and inputs (`stored`), a unit's ledger of entries with the
//! state after each (`ledger`). Time is
//! operating hours; every "now" is an argument.

pub mod alerts;
pub mod calendar;
pub mod distribution;
pub mod downsample;
pub mod due;
pub mod filter;
pub mod ledger;
pub mod stored;

use crate::nav::units::{DEG_PER_H, MICRO_G};

/// The five estimated sensors: wire name, boundary unit and its scale from SI.
pub const SENSORS: [(&str, &str, f64); 5] = [
    ("gyro_x", "deg_h", DEG_PER_H),
    ("gyro_y", "deg_h", DEG_PER_H),
    ("gyro_z", "deg_h", DEG_PER_H),
    ("accel_x", "ug", MICRO_G),
    ("accel_z", "ug", MICRO_G),
];

/// How a reader writes each boundary unit of [`SENSORS`].
const UNIT_SYMBOLS: [(&str, &str); 2] = [("deg_h", "°/h"), ("ug", "µg")];

/// The symbol of a boundary unit (`deg_h` → `°/h`); an unknown unit is shown as it is named.
pub fn unit_symbol(unit: &str) -> &str {
    UNIT_SYMBOLS
        .iter()
        .find(|(name, _)| *name == unit)
        .map_or(unit, |(_, symbol)| symbol)
}

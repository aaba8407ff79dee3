//! The HTTP API: one file per resource with its handlers and its `router()`.

pub mod audit;
pub mod common;
pub mod compensation;
pub mod fleet;
pub mod flights;
pub mod keys;
pub mod ops;
pub mod power_up;
pub mod registry;
pub mod uploads;

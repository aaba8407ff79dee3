//! Background work: the workers that run the core on queued flights, and the log store's
//! sweep.

pub mod log_sweep;
pub mod worker;

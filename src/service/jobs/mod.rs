//! Background work: the workers that run the core on queued flights.

pub mod worker;

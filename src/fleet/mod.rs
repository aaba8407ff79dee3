//! Fleet fusion (fleet.md), pure: the per-unit joint filter over flights, its RTS smoother,
//! drift rates and limit-crossing forecasts. No I/O, no clocks: time is operating hours.

pub mod filter;

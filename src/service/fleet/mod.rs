//! The service's fleet state (fleet.md): what the fleet pages show ([`views`]), the per-unit
//! summaries and alerts kept beside the estimates ([`summary`]), the stored filter and
//! smoother state updated once per flight ([`state`]), and the fused proposals ([`fusion`]).

pub mod fusion;
pub mod rows;
pub mod state;
pub mod summary;
pub mod views;

//! The fleet service over real HTTP: a real server on a loopback port, a real SQLite file with
//! the real migrations, fresh data dirs.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

mod access;
mod backup;
mod bad_input;
mod browser;
#[path = "../common/mod.rs"]
mod common;
mod crash;
#[cfg(feature = "demo")]
mod demo;
mod extremes;
mod fleet;
mod flow;
mod limits;
mod migrate;
mod ops;
mod power_up;
mod problems;
mod registry;
mod replicas;
mod scale_out;
mod signing;
mod support;
mod uploads;

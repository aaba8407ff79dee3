//! The fleet service: HTTP API (axum), worker pool, compensation cache.

pub mod crash;

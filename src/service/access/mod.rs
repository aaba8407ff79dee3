//! Access control (service.md "Access"): bearer API keys, roles, the route table, dashboard
//! sessions, and the middleware that authenticates every request and enforces the table.
//!
//! A token is `recal_` + 64 hex digits (256 random bits). Only its SHA-256 is stored; the
//! lookup is by that hash in an in-memory key ring (the power-up GET must stay fast), and the
//! stored hash is compared in constant time. Roles nest admin ⊃ maintenance ⊃ viewer; `unit`
//! stands apart and may only read its own compensation and upload its own logs. A unit key
//! asking for another unit's data gets the same 404 as for a unit that does not exist.

pub mod key_ring;
pub mod middleware;
pub mod roles;
pub mod route_table;
pub mod sessions;
pub mod tokens;

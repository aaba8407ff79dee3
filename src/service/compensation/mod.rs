//! Compensation sets after the estimate: the publishing policy (bounds, second-person
//! approval, automatic-publishing gates), the as-found record of each publish, the signed
//! power-up cache, and the signing keys.

pub mod as_found;
pub mod cache;
pub mod policy;
pub mod signing_keys;

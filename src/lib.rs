//! recal — post-flight recalibration of strapdown inertial navigation units.
//!
//! Data flows one way: a log's bytes are parsed by [`log`] into [`nav::samples::Samples`];
//! the pure core in [`nav`] aligns, navigates and (estimator issue) estimates; [`sim`]
//! produces flights whose truth is known. See `ARCHITECTURE.md` for the code map.

pub mod cli;
pub mod log;
pub mod nav;
pub mod sim;

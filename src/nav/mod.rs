//! The pure navigation core: Earth models, typed frames, attitude, the navigation equations
//! of method.md §3 and the strapdown integrator (SINS). No I/O, no clocks, no allocation in
//! hot loops; SI units throughout.

pub mod alignment;
pub mod attitude;
pub mod count;
pub mod dual;
pub mod earth;
pub mod equations;
pub mod error_model;
pub mod estimator;
pub mod frames;
pub mod inputs;
pub mod park_filter;
pub mod recorder;
pub mod rest;
pub mod samples;
pub mod scalar;
pub mod sensor_class;
pub mod sins;
pub mod stuck;
pub mod transition;
pub mod units;

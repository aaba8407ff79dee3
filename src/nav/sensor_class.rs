//! The sensor classes of method.md §12: noise levels, turn-on repeatability and the limits a
//! published bias must stay within. The core's own vocabulary: the estimator weighs by a
//! class's noise, the simulator draws from it, the service names it per unit.

use super::transition::NoiseDensities;
use super::units::{DEG_PER_SQRT_H, MICRO_G};

/// A sensor class (method.md §12); every value is a default, configurable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorClass {
    pub name: &'static str,
    pub arw_deg_sqrt_h: f64,
    pub vrw_ug_sqrt_hz: f64,
    pub repeatability_gyro_deg_h: f64,
    pub repeatability_accel_ug: f64,
    pub limit_gyro_deg_h: f64,
    pub limit_accel_ug: f64,
    /// The largest gyro bias a working unit of the class shows, far beyond its maintenance
    /// limit [°/h]: a parked reading beyond it is a fault or a unit of another grade.
    pub gyro_bias_range_deg_h: f64,
}

pub const NAVIGATION: SensorClass = SensorClass {
    name: "navigation",
    arw_deg_sqrt_h: 0.002,
    vrw_ug_sqrt_hz: 10.0,
    repeatability_gyro_deg_h: 0.003,
    repeatability_accel_ug: 20.0,
    limit_gyro_deg_h: 0.03,
    limit_accel_ug: 100.0,
    gyro_bias_range_deg_h: 1.0,
};

pub const INTERMEDIATE: SensorClass = SensorClass {
    name: "intermediate",
    arw_deg_sqrt_h: 0.02,
    vrw_ug_sqrt_hz: 50.0,
    repeatability_gyro_deg_h: 0.05,
    repeatability_accel_ug: 200.0,
    limit_gyro_deg_h: 0.5,
    limit_accel_ug: 1000.0,
    gyro_bias_range_deg_h: 20.0,
};

impl SensorClass {
    /// Every class [`SensorClass::named`] knows (migration 0001's CHECK on `units`).
    pub const NAMES: [&str; 2] = ["navigation", "intermediate"];

    pub fn named(name: &str) -> Option<SensorClass> {
        match name {
            "navigation" => Some(NAVIGATION),
            "intermediate" => Some(INTERMEDIATE),
            _ => None,
        }
    }
}

impl SensorClass {
    /// The class's white-noise densities in SI, as the estimator weighs by them.
    pub fn noise_densities(&self) -> NoiseDensities {
        NoiseDensities {
            gyro_rad_sqrt_s: self.arw_deg_sqrt_h * DEG_PER_SQRT_H,
            accel_m_s2_sqrt_hz: self.vrw_ug_sqrt_hz * MICRO_G,
        }
    }
}

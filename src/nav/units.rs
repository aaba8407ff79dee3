//! Unit conversions used at every boundary (method.md §2). Inside the core everything is SI;
//! these are the only places where °/h, µg and degrees meet radians and m/s².

/// One degree per hour in rad/s.
pub const DEG_PER_H: f64 = std::f64::consts::PI / 180.0 / 3600.0;
/// One micro-g in m/s², with the paper's g = 9.81 (not 9.80665), method.md §2.
pub const MICRO_G: f64 = 9.81e-6;
/// One degree per √hour (angle random walk) in rad/√s.
pub const DEG_PER_SQRT_H: f64 = std::f64::consts::PI / 180.0 / 60.0;

pub fn deg_h_to_rad_s(x: f64) -> f64 {
    x * DEG_PER_H
}
pub fn rad_s_to_deg_h(x: f64) -> f64 {
    x / DEG_PER_H
}
pub fn ug_to_m_s2(x: f64) -> f64 {
    x * MICRO_G
}
pub fn m_s2_to_ug(x: f64) -> f64 {
    x / MICRO_G
}

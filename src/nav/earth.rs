//! Earth models behind one interface (method.md §2): the paper's `sphere` and `wgs84`.
//!
//! Every physical constant of the core lives here. An Earth model answers three questions:
//! its rotation rate, the radii of curvature (plus height) that turn velocity into latitude
//! and longitude rates, and the magnitude of normal gravity (pointing down the local vertical).

use super::scalar::Scalar;
use std::fmt;
use std::str::FromStr;

/// Earth rotation rate Ω [rad/s] (the same in both models).
pub const EARTH_RATE_RAD_S: f64 = 7.292115e-5;
/// The paper's round gravity, in its closed-form alignment Jacobian and its µg (method.md §2).
pub const PAPER_G_M_S2: f64 = 9.81;
/// Standard gravity (ISO 80000-3): the g of sensor ranges and of jolts stated in g.
pub const STANDARD_GRAVITY_M_S2: f64 = 9.80665;
/// The paper's sphere radius R [m].
pub const SPHERE_RADIUS_M: f64 = 6_370_000.0;
/// The paper's gravity at the surface g0 [m/s²].
pub const SPHERE_G0_M_S2: f64 = 9.78049;
/// WGS84 semi-major axis a [m].
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening f.
pub const WGS84_F: f64 = 1.0 / 298.257223563;
/// WGS84 first eccentricity squared e² = f(2 − f).
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);
/// Somigliana's normal gravity at the equator [m/s²].
pub const WGS84_GAMMA_E_M_S2: f64 = 9.7803253359;
/// Somigliana's constant k.
pub const WGS84_SOMIGLIANA_K: f64 = 0.00193185265241;
/// m = ω²a²b/GM.
pub const WGS84_M: f64 = 0.00344978650684;

/// Radii of curvature *plus height*: `north` divides v_N (φ', ω_E), `east` divides v_E
/// (λ', ω_N, ω_H) — method.md §2–§3.
#[derive(Clone, Copy, Debug)]
pub struct Radii<S> {
    pub north_m: S,
    pub east_m: S,
}

/// An Earth model as the navigation equations see it.
pub trait Earth {
    /// Ω [rad/s].
    fn rate_rad_s(&self) -> f64;
    /// Radii of curvature plus height at `sin φ` and height `alt_m` [m].
    fn radii<S: Scalar>(&self, sin_lat: S, alt_m: S) -> Radii<S>;
    /// Magnitude of normal gravity [m/s²]; the navigation-frame vector is `(0, −g, 0)`.
    fn gravity<S: Scalar>(&self, sin_lat: S, alt_m: S) -> S;
}

/// The paper's sphere: R = 6 370 000 m, g = g0 (R/(R+H))².
#[derive(Clone, Copy, Debug, Default)]
pub struct Sphere;

impl Earth for Sphere {
    #[inline(always)]
    fn rate_rad_s(&self) -> f64 {
        EARTH_RATE_RAD_S
    }
    #[inline(always)]
    fn radii<S: Scalar>(&self, _sin_lat: S, alt_m: S) -> Radii<S> {
        let r = alt_m + SPHERE_RADIUS_M;
        Radii {
            north_m: r,
            east_m: r,
        }
    }
    #[inline(always)]
    fn gravity<S: Scalar>(&self, _sin_lat: S, alt_m: S) -> S {
        let ratio = S::constant(SPHERE_RADIUS_M) / (alt_m + SPHERE_RADIUS_M);
        ratio * ratio * SPHERE_G0_M_S2
    }
}

/// WGS84 ellipsoid: meridian radius M, prime-vertical radius N, Somigliana normal gravity with
/// its height term. The north component of normal gravity (≈ 8e-9·H·sin2φ m/s²) is left out,
/// as most toolkits do (method.md §2).
#[derive(Clone, Copy, Debug, Default)]
pub struct Wgs84;

impl Earth for Wgs84 {
    #[inline(always)]
    fn rate_rad_s(&self) -> f64 {
        EARTH_RATE_RAD_S
    }
    #[inline(always)]
    fn radii<S: Scalar>(&self, sin_lat: S, alt_m: S) -> Radii<S> {
        let w2 = S::constant(1.0) - sin_lat * sin_lat * WGS84_E2;
        // One division: N = a/w, M = a(1 − e²)/w³.
        let inv_w = S::constant(1.0) / w2.sqrt();
        let n = inv_w * WGS84_A_M;
        let m = inv_w * inv_w * inv_w * (WGS84_A_M * (1.0 - WGS84_E2));
        Radii {
            north_m: m + alt_m,
            east_m: n + alt_m,
        }
    }
    #[inline(always)]
    fn gravity<S: Scalar>(&self, sin_lat: S, alt_m: S) -> S {
        let s2 = sin_lat * sin_lat;
        let gamma0 = (s2 * WGS84_SOMIGLIANA_K + 1.0) * WGS84_GAMMA_E_M_S2
            / (S::constant(1.0) - s2 * WGS84_E2).sqrt();
        let h = alt_m / WGS84_A_M;
        let height_term = S::constant(1.0)
            - h * 2.0 * (S::constant(1.0 + WGS84_F + WGS84_M) - s2 * (2.0 * WGS84_F))
            + h * h * 3.0;
        gamma0 * height_term
    }
}

/// The Earth model chosen at run time (a log's `earth_model`, a CLI flag).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum EarthModel {
    Sphere,
    #[default]
    Wgs84,
}

impl EarthModel {
    pub fn name(self) -> &'static str {
        match self {
            EarthModel::Sphere => "sphere",
            EarthModel::Wgs84 => "wgs84",
        }
    }
}

impl fmt::Display for EarthModel {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for EarthModel {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "sphere" => Ok(EarthModel::Sphere),
            "wgs84" => Ok(EarthModel::Wgs84),
            other => Err(format!(
                "unknown earth model `{other}`, expected `wgs84` or `sphere`"
            )),
        }
    }
}

impl Earth for EarthModel {
    #[inline(always)]
    fn rate_rad_s(&self) -> f64 {
        EARTH_RATE_RAD_S
    }
    #[inline(always)]
    fn radii<S: Scalar>(&self, sin_lat: S, alt_m: S) -> Radii<S> {
        match self {
            EarthModel::Sphere => Sphere.radii(sin_lat, alt_m),
            EarthModel::Wgs84 => Wgs84.radii(sin_lat, alt_m),
        }
    }
    #[inline(always)]
    fn gravity<S: Scalar>(&self, sin_lat: S, alt_m: S) -> S {
        match self {
            EarthModel::Sphere => Sphere.gravity(sin_lat, alt_m),
            EarthModel::Wgs84 => Wgs84.gravity(sin_lat, alt_m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wgs84_radii_match_known_values_at_equator_and_pole() {
        let eq = Wgs84.radii(0.0, 0.0);
        assert!((eq.east_m - WGS84_A_M).abs() < 1e-6);
        assert!((eq.north_m - 6_335_439.327).abs() < 1e-3);
        let pole = Wgs84.radii(1.0, 0.0);
        assert!((pole.north_m - pole.east_m).abs() < 1e-6);
        assert!((pole.east_m - 6_399_593.626).abs() < 1e-3);
    }

    #[test]
    fn somigliana_gravity_matches_published_equator_and_pole_values() {
        assert!((Wgs84.gravity(0.0, 0.0) - 9.7803253359).abs() < 1e-10);
        assert!((Wgs84.gravity(1.0, 0.0) - 9.8321849378).abs() < 1e-9);
        // Free-air gradient ≈ −3.086e-6 s⁻² near the surface.
        let grad = (Wgs84.gravity(0.7f64.sin(), 100.0) - Wgs84.gravity(0.7f64.sin(), 0.0)) / 100.0;
        assert!((grad + 3.086e-6).abs() < 1e-8, "{grad}");
    }

    #[test]
    fn sphere_gravity_falls_with_the_square_of_distance() {
        let g = Sphere.gravity(0.3, SPHERE_RADIUS_M);
        assert!((g - SPHERE_G0_M_S2 / 4.0).abs() < 1e-12);
    }
}

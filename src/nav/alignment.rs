//! Gyrocompass alignment at rest and its exact error Jacobian (method.md §4).
//!
//! From the mean specific force f̄ and mean angular rate ω̄ over a rest window:
//! `H_b = f̄/|f̄|`, `E_b = (ω̄ × f̄)/|ω̄ × f̄|`, `N_b = H_b × E_b`, `A = [N_b H_b E_b]`; the
//! angles follow from A as in §2. No latitude is needed. `D = ∂(ψ, θ, γ)/∂ε` comes from
//! evaluating the same function on dual numbers.

use super::attitude::Euler;
use super::dual::Dual;
use super::frames::{Body, Vector};
use super::inputs::InputSource;
use super::scalar::Scalar;
use nalgebra::SMatrix;

/// The alignment's error Jacobian: rows (ψ, θ, γ), columns ε = (Δω_X, Δω_Y, Δω_Z, Δa_X, Δa_Z).
pub type AlignJacobian = SMatrix<f64, 3, 5>;
/// The same with respect to all six means (ω̄_X, ω̄_Y, ω̄_Z, f̄_X, f̄_Y, f̄_Z), for noise.
pub type AlignJacobian6 = SMatrix<f64, 3, 6>;

/// Sensor means over a rest window.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestMeans {
    pub gyro_rad_s: Vector<Body>,
    pub accel_m_s2: Vector<Body>,
    /// Length of the window [s].
    pub duration_s: f64,
}

/// Why an alignment is impossible.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum AlignError {
    #[error(
        "cannot align: the mean specific force is {0:.3e} m/s², not gravity (free fall or no accelerometer data?)"
    )]
    NoGravity(f64),
    #[error(
        "cannot align: the mean angular rate is parallel to gravity (|ω̄ × f̄| = {0:.3e}); gyrocompassing fails at the poles"
    )]
    NoNorth(f64),
}

/// Means of the (corrected) sensor outputs over samples `from..=to`.
pub fn window_means(src: &InputSource<'_>, from: usize, to: usize) -> RestMeans {
    let mut g = [0.0; 3];
    let mut a = [0.0; 3];
    for k in from..=to {
        let i = src.at(k);
        for j in 0..3 {
            g[j] += i.gyro_rad_s[j];
            a[j] += i.accel_m_s2[j];
        }
    }
    let n = (to - from + 1) as f64;
    let t = &src.samples().t_s;
    RestMeans {
        gyro_rad_s: Vector::body(g[0] / n, g[1] / n, g[2] / n),
        accel_m_s2: Vector::body(a[0] / n, a[1] / n, a[2] / n),
        duration_s: t[to] - t[from],
    }
}

/// The gyrocompass on any scalar: (ψ, θ, γ) from ω̄ and f̄ (body axes).
pub fn gyrocompass_angles<S: Scalar>(w: [S; 3], f: [S; 3]) -> [S; 3] {
    let norm = |v: [S; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let cross = |a: [S; 3], b: [S; 3]| {
        [
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ]
    };
    let nf = norm(f);
    let h = [f[0] / nf, f[1] / nf, f[2] / nf];
    let e_raw = cross(w, f);
    let ne = norm(e_raw);
    let e = [e_raw[0] / ne, e_raw[1] / ne, e_raw[2] / ne];
    let n = cross(h, e);
    // A's columns are N_b, H_b, E_b, so row X of A is (N_b[0], H_b[0], E_b[0]), etc.
    let pitch = h[0].asin();
    let heading = e[0].atan2(n[0]);
    let roll = (-h[2]).atan2(h[1]);
    [heading, pitch, roll]
}

/// The gyrocompass attitude from rest means (heading in (−π, π]).
pub fn gyrocompass(m: &RestMeans) -> Result<Euler, AlignError> {
    let f = m.accel_m_s2.to_array();
    let w = m.gyro_rad_s.to_array();
    let nf = m.accel_m_s2.norm();
    if nf < 1.0 {
        return Err(AlignError::NoGravity(nf));
    }
    let ne = m.gyro_rad_s.cross(&m.accel_m_s2).norm() / nf;
    if ne < 1e-9 {
        return Err(AlignError::NoNorth(ne));
    }
    let [h, p, r] = gyrocompass_angles(w, f);
    Ok(Euler::new(h, p, r).wrapped())
}

/// `D = ∂(ψ, θ, γ)/∂(Δω_X, Δω_Y, Δω_Z, Δa_X, Δa_Z)` of the gyrocompass at the measured means,
/// exact (dual numbers). A sensor error adds to the measured means, so it moves the
/// alignment by D ε (method.md §4).
pub fn jacobian(m: &RestMeans) -> AlignJacobian {
    let full = jacobian6(m);
    AlignJacobian::from_fn(|i, j| full[(i, crate::nav::error_model::BIAS_COLUMNS[j])])
}

/// `∂(ψ, θ, γ)/∂(ω̄, f̄)` with respect to all six means (exact, dual numbers).
pub fn jacobian6(m: &RestMeans) -> AlignJacobian6 {
    let w = m.gyro_rad_s.to_array();
    let f = m.accel_m_s2.to_array();
    let wd: [Dual<6>; 3] = std::array::from_fn(|i| Dual::variable(w[i], i));
    let fd: [Dual<6>; 3] = std::array::from_fn(|i| Dual::variable(f[i], 3 + i));
    let angles = gyrocompass_angles(wd, fd);
    AlignJacobian6::from_fn(|i, j| angles[i].d[j])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::earth::{EARTH_RATE_RAD_S, Earth, Wgs84};
    use crate::nav::frames::Nav;

    /// Rest means an ideal IMU reads at latitude `lat` with attitude `e`.
    fn ideal_means(lat: f64, e: Euler) -> RestMeans {
        let a = e.nav_to_body();
        let w_n = Vector::<Nav>::nav(
            EARTH_RATE_RAD_S * lat.cos(),
            EARTH_RATE_RAD_S * lat.sin(),
            0.0,
        );
        let g = Wgs84.gravity(lat.sin(), 100.0);
        RestMeans {
            gyro_rad_s: a * w_n,
            accel_m_s2: a * Vector::nav(0.0, g, 0.0),
            duration_s: 600.0,
        }
    }

    #[test]
    fn ideal_alignment_recovers_the_true_attitude() {
        for &(lat, h, p, r) in &[
            (50.345f64, 95.0f64, 0.4f64, 0.15f64),
            (-33.9, -179.9, -1.5, 2.0),
            (10.0, 180.0, 0.0, 0.0),
            (70.0, 3.0, 3.0, -3.0),
        ] {
            let e = Euler::new(h.to_radians(), p.to_radians(), r.to_radians());
            let got = gyrocompass(&ideal_means(lat.to_radians(), e)).unwrap();
            let dh = crate::nav::attitude::wrap_angle(got.heading_rad - e.heading_rad);
            assert!(dh.abs() < 1e-9, "heading {dh}");
            assert!((got.pitch_rad - e.pitch_rad).abs() < 1e-9);
            assert!((got.roll_rad - e.roll_rad).abs() < 1e-9);
        }
    }

    #[test]
    fn the_jacobian_matches_the_papers_closed_forms_when_level() {
        let lat = 50.345f64.to_radians();
        for h in [30.0f64, 95.0, -140.0, 179.5] {
            let psi = h.to_radians();
            let m = ideal_means(lat, Euler::new(psi, 0.0, 0.0));
            let d = jacobian(&m);
            let c1 = -psi.sin() / (EARTH_RATE_RAD_S * lat.cos());
            let c3 = -psi.cos() / (EARTH_RATE_RAD_S * lat.cos());
            let scale = 1.0 / (EARTH_RATE_RAD_S * lat.cos());
            assert!(
                (d[(0, 0)] - c1).abs() < 1e-3 * scale,
                "c1 {} vs {c1}",
                d[(0, 0)]
            );
            assert!(
                (d[(0, 2)] - c3).abs() < 1e-3 * scale,
                "c3 {} vs {c3}",
                d[(0, 2)]
            );
            let fnorm = m.accel_m_s2.norm();
            assert!((d[(1, 3)] - 1.0 / fnorm).abs() < 1e-12, "d1");
            assert!((d[(2, 4)] + 1.0 / fnorm).abs() < 1e-12, "d3");
            // Accelerometer → heading coupling, tanφ·(sinψ, cosψ)/|f̄| (method.md §4).
            let kx = lat.tan() * psi.sin() / fnorm;
            let kz = lat.tan() * psi.cos() / fnorm;
            assert!(
                (d[(0, 3)] - kx).abs() <= 0.03 * kx.abs() + 1e-12,
                "{} vs {kx}",
                d[(0, 3)]
            );
            assert!(
                (d[(0, 4)] - kz).abs() <= 0.03 * kz.abs() + 1e-12,
                "{} vs {kz}",
                d[(0, 4)]
            );
        }
    }

    #[test]
    fn the_jacobian_matches_central_differences_of_the_alignment() {
        let lat = 50.345f64.to_radians();
        let m = ideal_means(lat, Euler::new(1.2, 0.01, -0.02));
        let d = jacobian(&m);
        let base = |m: &RestMeans| {
            let e = gyrocompass(m).unwrap();
            [e.heading_rad, e.pitch_rad, e.roll_rad]
        };
        let steps = [1e-9, 1e-9, 1e-9, 1e-5, 1e-5];
        for (j, h) in steps.iter().enumerate() {
            let mut p = m;
            let mut q = m;
            let mut dp = [0.0; 5];
            dp[j] = *h;
            p.gyro_rad_s += Vector::body(dp[0], dp[1], dp[2]);
            q.gyro_rad_s -= Vector::body(dp[0], dp[1], dp[2]);
            p.accel_m_s2 += Vector::body(dp[3], 0.0, dp[4]);
            q.accel_m_s2 -= Vector::body(dp[3], 0.0, dp[4]);
            let (a, b) = (base(&p), base(&q));
            for i in 0..3 {
                let fd = crate::nav::attitude::wrap_angle(a[i] - b[i]) / (2.0 * h);
                assert!(
                    (fd - d[(i, j)]).abs() <= 1e-5 * d[(i, j)].abs().max(1e-3),
                    "({i},{j}) {fd} vs {}",
                    d[(i, j)]
                );
            }
        }
    }
}

//! Attitude: heading ψ (from north towards east), pitch θ (nose up), roll γ (right wing
//! down), the navigation→body DCM `A = A_γ · A_θ · A_ψ` and the angles back from it
//! (method.md §2).

use super::frames::{Body, Nav, Rotation};
use super::scalar::Scalar;
use nalgebra::Matrix3;
use std::f64::consts::PI;

/// Euler angles in radians, method.md §2 conventions.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct Euler {
    pub heading_rad: f64,
    pub pitch_rad: f64,
    pub roll_rad: f64,
}

impl Euler {
    pub fn new(heading_rad: f64, pitch_rad: f64, roll_rad: f64) -> Self {
        Self {
            heading_rad,
            pitch_rad,
            roll_rad,
        }
    }

    /// The navigation→body rotation `A`, `x_b = A x_n`.
    pub fn nav_to_body(&self) -> Rotation<Nav, Body> {
        let rows = dcm_rows(
            self.heading_rad.sin_cos(),
            self.pitch_rad.sin_cos(),
            self.roll_rad.sin_cos(),
        );
        Rotation::from_matrix_unchecked(Matrix3::from_row_slice(&[
            rows[0][0], rows[0][1], rows[0][2], rows[1][0], rows[1][1], rows[1][2], rows[2][0],
            rows[2][1], rows[2][2],
        ]))
    }

    /// Angles back from `A`: `θ = asin A[X][H]`, `ψ = atan2(A[X][E], A[X][N])`,
    /// `γ = atan2(−A[Z][H], A[Y][H])`; heading in (−π, π].
    pub fn from_nav_to_body(a: &Rotation<Nav, Body>) -> Self {
        let m = a.matrix();
        let pitch = m[(0, 1)].clamp(-1.0, 1.0).asin();
        let heading = wrap_angle(m[(0, 2)].atan2(m[(0, 0)]));
        let roll = (-m[(2, 1)]).atan2(m[(1, 1)]);
        Self::new(heading, pitch, roll)
    }

    /// The same attitude with heading wrapped to (−π, π].
    pub fn wrapped(&self) -> Self {
        Self::new(wrap_angle(self.heading_rad), self.pitch_rad, self.roll_rad)
    }
}

/// Rows of `A = A_γ A_θ A_ψ` from (sin, cos) pairs of ψ, θ, γ — generic so that the
/// navigation equations and their exact derivatives share it.
#[inline(always)]
pub fn dcm_rows<S: Scalar>(psi: (S, S), theta: (S, S), gamma: (S, S)) -> [[S; 3]; 3] {
    let (sp, cp) = psi;
    let (st, ct) = theta;
    let (sg, cg) = gamma;
    [
        [ct * cp, st, ct * sp],
        [-(cg * st * cp) - sg * sp, cg * ct, sg * cp - cg * st * sp],
        [sg * st * cp - cg * sp, -(sg * ct), sg * st * sp + cg * cp],
    ]
}

/// Wraps an angle to (−π, π].
pub fn wrap_angle(x: f64) -> f64 {
    let mut y = x % (2.0 * PI);
    if y <= -PI {
        y += 2.0 * PI;
    } else if y > PI {
        y -= 2.0 * PI;
    }
    y
}

/// Wraps an angle in degrees to (−180°, 180°].
pub fn wrap_deg(x: f64) -> f64 {
    let mut y = x % 360.0;
    if y <= -180.0 {
        y += 360.0;
    } else if y > 180.0 {
        y -= 360.0;
    }
    y
}

#[cfg(test)]
mod tests {
    use super::*;

    fn elementary(e: &Euler) -> Matrix3<f64> {
        let (sp, cp) = e.heading_rad.sin_cos();
        let (st, ct) = e.pitch_rad.sin_cos();
        let (sg, cg) = e.roll_rad.sin_cos();
        let a_psi = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
        let a_theta = Matrix3::new(ct, st, 0.0, -st, ct, 0.0, 0.0, 0.0, 1.0);
        let a_gamma = Matrix3::new(1.0, 0.0, 0.0, 0.0, cg, sg, 0.0, -sg, cg);
        a_gamma * a_theta * a_psi
    }

    #[test]
    fn the_closed_form_dcm_is_the_product_of_the_three_elementary_rotations() {
        for &(h, p, r) in &[(0.3, 0.2, -0.1), (-2.9, -0.5, 1.2), (3.1, 0.01, -3.0)] {
            let e = Euler::new(h, p, r);
            let d = e.nav_to_body().matrix() - elementary(&e);
            assert!(d.abs().max() < 1e-15, "{d}");
        }
    }

    #[test]
    fn angles_come_back_from_the_dcm_with_heading_wrapped() {
        for &(h, p, r) in &[
            (0.3, 0.2, -0.1),
            (-2.9, -0.5, 1.2),
            (3.1, 0.01, -3.0),
            (PI, 0.1, 0.2),
        ] {
            let e = Euler::new(h, p, r);
            let back = Euler::from_nav_to_body(&e.nav_to_body());
            assert!((wrap_angle(back.heading_rad - h)).abs() < 1e-14);
            assert!((back.pitch_rad - p).abs() < 1e-14);
            assert!((wrap_angle(back.roll_rad - r)).abs() < 1e-14);
        }
        let e = Euler::new(7.0, 0.0, 0.0);
        let back = Euler::from_nav_to_body(&e.nav_to_body());
        assert!((back.heading_rad - wrap_angle(7.0)).abs() < 1e-14);
    }

    #[test]
    fn heading_wraps_into_the_half_open_interval() {
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-15);
        assert_eq!(wrap_deg(180.0), 180.0);
        assert_eq!(wrap_deg(-180.0), 180.0);
        assert_eq!(wrap_deg(-190.0), 170.0);
        assert_eq!(wrap_deg(540.0), 180.0);
    }

    #[test]
    fn a_pure_heading_is_a_negative_rotation_about_up() {
        // Heading 90°: the nose (body X) points east.
        let a = Euler::new(PI / 2.0, 0.0, 0.0).nav_to_body();
        let nose_in_nav = a.transpose() * crate::nav::frames::Vector::<Body>::body(1.0, 0.0, 0.0);
        assert!((nose_in_nav.e() - 1.0).abs() < 1e-15);
    }
}

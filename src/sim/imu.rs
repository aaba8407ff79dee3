//! Ideal IMU outputs by inverting the navigation equations (method.md §11):
//! `ω = ω_nb + A ω_n` and `a = A (v' − g_n + u × v)`, with the body rate relative to the
//! nav frame from the Euler-angle rates,
//! `ω_nb = (γ' − ψ' sinθ, −ψ' cosθ cosγ + θ' sinγ, ψ' cosθ sinγ + θ' cosγ)`.

use super::trajectory::{Trajectory, TruthState};
use crate::nav::earth::Earth;
use crate::nav::equations::frame_rates;
use crate::nav::frames::{Body, Nav, Vector};

/// Ideal gyro [rad/s] and accelerometer [m/s²] outputs, body axes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImuOutput {
    pub gyro: Vector<Body>,
    pub accel: Vector<Body>,
}

/// The body rate relative to the nav frame, in body axes (method.md §11).
pub fn body_rate_relative_to_nav(s: &TruthState) -> Vector<Body> {
    let [psi_dot, theta_dot, gamma_dot] = s.attitude_rate_rad_s;
    let (st, ct) = s.attitude.pitch_rad.sin_cos();
    let (sg, cg) = s.attitude.roll_rad.sin_cos();
    Vector::body(
        gamma_dot - psi_dot * st,
        -psi_dot * ct * cg + theta_dot * sg,
        psi_dot * ct * sg + theta_dot * cg,
    )
}

/// Ideal outputs at one true state.
pub fn ideal_output<E: Earth>(earth: &E, s: &TruthState) -> ImuOutput {
    let v = s.velocity;
    let fr = frame_rates(earth, s.lat_rad.sin_cos(), s.alt_m, v.n(), v.e());
    let omega_n = Vector::<Nav>::from_array(fr.nav_rad_s);
    let u = Vector::<Nav>::from_array(fr.earth_rad_s) + omega_n;
    let g = earth.gravity(s.lat_rad.sin(), s.alt_m);
    let g_n = Vector::nav(0.0, -g, 0.0);
    let a = s.attitude.nav_to_body();
    ImuOutput {
        gyro: body_rate_relative_to_nav(s) + a * omega_n,
        accel: a * (s.velocity_rate - g_n + u.cross(&v)),
    }
}

/// Exact increments over `(t − τ, t]`: Δθ [rad] and Δv [m/s] by 4-point Gauss–Legendre
/// quadrature of the ideal outputs (error far below f64 resolution of the result for these
/// smooth signals).
pub fn ideal_increment(traj: &Trajectory, t_s: f64) -> ImuOutput {
    const X: [f64; 2] = [0.339_981_043_584_856_3, 0.861_136_311_594_052_6];
    const W: [f64; 2] = [0.652_145_154_862_546_1, 0.347_854_845_137_453_9];
    let tau = 1.0 / traj.rate_hz;
    let (mid, half) = (t_s - 0.5 * tau, 0.5 * tau);
    let mut gyro = Vector::<Body>::zeros();
    let mut accel = Vector::<Body>::zeros();
    for (x, w) in X.iter().zip(W) {
        for node in [mid - half * x, mid + half * x] {
            let out = ideal_output(&traj.earth, &traj.at_time(node));
            gyro += out.gyro * (w * half);
            accel += out.accel * (w * half);
        }
    }
    ImuOutput { gyro, accel }
}

//! The navigation equations f(X, ω, a) of method.md §3 for the seven integrated states, with
//! the vertical channel (H, v_H) given from outside (slaved to the baro).
//!
//! Written once, generic over [`Scalar`], so that the SINS integrates exactly the function
//! whose exact derivatives form the error model (method.md §5).

use super::attitude::dcm_rows;
use super::earth::{Earth, Radii};
use super::scalar::Scalar;

/// Number of integrated states.
pub const N_STATES: usize = 7;
/// Index of latitude φ [rad] in the state, method.md §5 order `(φ, λ, v_N, v_E, ψ, θ, γ)`.
pub const LAT: usize = 0;
/// Longitude λ [rad].
pub const LON: usize = 1;
/// North velocity v_N [m/s].
pub const V_NORTH: usize = 2;
/// East velocity v_E [m/s].
pub const V_EAST: usize = 3;
/// Heading ψ [rad] (continuous while integrating; wrapped only for reports).
pub const HEADING: usize = 4;
/// Pitch θ [rad].
pub const PITCH: usize = 5;
/// Roll γ [rad].
pub const ROLL: usize = 6;

/// The seven integrated states `(φ, λ, v_N, v_E, ψ, θ, γ)`.
pub type State<S> = [S; N_STATES];

/// The vertical channel, given to the equations rather than integrated (method.md §3).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vertical<S> {
    pub alt_m: S,
    pub v_up_m_s: S,
}

/// Rates of the navigation frame at one point (method.md §3), all in nav axes (N, H, E).
#[derive(Clone, Copy, Debug)]
pub struct FrameRates<S> {
    /// Earth rate `Ω_n = (Ω cosφ, Ω sinφ, 0)`.
    pub earth_rad_s: [S; 3],
    /// Absolute rate of the nav frame `ω_n` (Earth rate + transport rate).
    pub nav_rad_s: [S; 3],
    /// `λ' = v_E / ((N + H) cos φ)`, method.md §3 (3): the transport rate about north over
    /// cos φ, which also gives the transport part of `ω_H` (`λ' sin φ`).
    pub lon_rate_rad_s: S,
    pub radii: Radii<S>,
}

/// `Ω_n`, `ω_n` and the radii at latitude (sin, cos), height and horizontal velocity.
#[inline(always)]
pub fn frame_rates<S: Scalar, E: Earth>(
    earth: &E,
    lat_sin_cos: (S, S),
    alt_m: S,
    v_north_m_s: S,
    v_east_m_s: S,
) -> FrameRates<S> {
    let (s_lat, c_lat) = lat_sin_cos;
    let radii = earth.radii(s_lat, alt_m);
    let omega = earth.rate_rad_s();
    let earth_n = c_lat * omega;
    let earth_h = s_lat * omega;
    let transport_n = v_east_m_s / radii.east_m;
    let lon_rate = transport_n * (S::constant(1.0) / c_lat);
    FrameRates {
        earth_rad_s: [earth_n, earth_h, S::constant(0.0)],
        nav_rad_s: [
            earth_n + transport_n,
            earth_h + lon_rate * s_lat,
            -(v_north_m_s / radii.north_m),
        ],
        lon_rate_rad_s: lon_rate,
        radii,
    }
}

/// (sin, cos) of the four angles the equations read — φ, ψ, θ, γ — and nothing else of them:
/// the equations take every angle through its sine and cosine only.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trig<S> {
    pub lat: (S, S),
    pub heading: (S, S),
    pub pitch: (S, S),
    pub roll: (S, S),
}

impl<S: Scalar> Trig<S> {
    /// The sines and cosines of `x`'s angles.
    #[inline(always)]
    pub fn of(x: &State<S>) -> Self {
        Self {
            lat: x[LAT].sin_cos(),
            heading: x[HEADING].sin_cos(),
            pitch: x[PITCH].sin_cos(),
            roll: x[ROLL].sin_cos(),
        }
    }
}

/// `f(X, ω, a)`: time derivatives of the seven states, method.md §3 (1)–(3).
///
/// `gyro_rad_s` is the absolute angular rate and `accel_m_s2` the specific force, both in body
/// axes (X forward, Y up, Z right).
#[inline(always)]
pub fn rates<S: Scalar, E: Earth>(
    earth: &E,
    x: &State<S>,
    vertical: &Vertical<S>,
    gyro_rad_s: &[S; 3],
    accel_m_s2: &[S; 3],
) -> State<S> {
    rates_with_trig(earth, x, &Trig::of(x), vertical, gyro_rad_s, accel_m_s2)
}

/// [`rates`] with the angles' sines and cosines given (`trig` must be [`Trig::of`] `x`, to
/// rounding): the SINS carries them through an RK4 step instead of calling `sin_cos` sixteen
/// times ([`super::sins::rk4_step`]).
#[inline(always)]
pub fn rates_with_trig<S: Scalar, E: Earth>(
    earth: &E,
    x: &State<S>,
    trig: &Trig<S>,
    vertical: &Vertical<S>,
    gyro_rad_s: &[S; 3],
    accel_m_s2: &[S; 3],
) -> State<S> {
    let lat = trig.lat;
    let (v_n, v_e, v_h) = (x[V_NORTH], x[V_EAST], vertical.v_up_m_s);
    let fr = frame_rates(earth, lat, vertical.alt_m, v_n, v_e);
    let [w_n, w_h, w_e] = fr.nav_rad_s;

    let (psi, theta, gamma) = (trig.heading, trig.pitch, trig.roll);
    let (sp, cp) = psi;
    let (st, ct) = theta;
    let (sg, cg) = gamma;
    // One division for the three uses of 1/cos θ (a division costs ten multiplications).
    let sec_theta = S::constant(1.0) / ct;
    let tan_theta = st * sec_theta;
    let [wx, wy, wz] = *gyro_rad_s;

    // Attitude (1), method.md §3.
    let wy_level = wy * cg - wz * sg;
    let nav_horizontal = w_n * cp + w_e * sp;
    let heading_rate = -(wy_level * sec_theta) - tan_theta * nav_horizontal + w_h;
    let pitch_rate = wy * sg + wz * cg + w_n * sp - w_e * cp;
    let roll_rate = wx - tan_theta * wy_level - nav_horizontal * sec_theta;

    // Velocity (2): a_n = Aᵀ a, u = Ω_n + ω_n, v' = a_n + g_n − u × v (g_N = g_E = 0).
    let a = dcm_rows(psi, theta, gamma);
    let [ax, ay, az] = *accel_m_s2;
    let a_north = a[0][0] * ax + a[1][0] * ay + a[2][0] * az;
    let a_east = a[0][2] * ax + a[1][2] * ay + a[2][2] * az;
    let u_n = fr.earth_rad_s[0] + w_n;
    let u_h = fr.earth_rad_s[1] + w_h;
    let u_e = w_e;
    let v_north_rate = a_north - u_h * v_e + u_e * v_h;
    let v_east_rate = a_east - u_n * v_h + u_h * v_n;

    // Position (3): φ' = v_N/(M + H) is the nav frame's rate about east with its sign
    // turned, λ' came with the frame rates.
    let lat_rate = -w_e;
    let lon_rate = fr.lon_rate_rad_s;

    [
        lat_rate,
        lon_rate,
        v_north_rate,
        v_east_rate,
        heading_rate,
        pitch_rate,
        roll_rate,
    ]
}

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
}

/// What §3 takes from the position alone — φ's sine and cosine, the Earth rate's two nav
/// components, the reciprocal radii (plus height) and sec φ — at one latitude and height.
///
/// Separate from the velocity-dependent rest so that the SINS can take it once per step
/// ([`super::sins::rk4_step`]): it changes by parts in 10⁹ over a step.
#[derive(Clone, Copy, Debug)]
pub struct Geometry<S> {
    pub lat_sin_cos: (S, S),
    /// `(Ω cos φ, Ω sin φ)`: the north and up Earth rate [rad/s].
    pub earth_rad_s: [S; 2],
    /// `1 / (M + H)` [1/m].
    pub inv_north_m: S,
    /// `1 / (N + H)` [1/m].
    pub inv_east_m: S,
    /// `1 / cos φ`.
    pub sec_lat: S,
}

impl<S: Scalar> Geometry<S> {
    /// The geometry at latitude (sin, cos) and height `alt_m`.
    #[inline(always)]
    pub fn at<E: Earth>(earth: &E, lat_sin_cos: (S, S), alt_m: S) -> Self {
        let (s_lat, c_lat) = lat_sin_cos;
        let radii: Radii<S> = earth.radii(s_lat, alt_m);
        let omega = earth.rate_rad_s();
        Self {
            lat_sin_cos,
            earth_rad_s: [c_lat * omega, s_lat * omega],
            inv_north_m: S::constant(1.0) / radii.north_m,
            inv_east_m: S::constant(1.0) / radii.east_m,
            sec_lat: S::constant(1.0) / c_lat,
        }
    }

    /// `Ω_n`, `ω_n` and `λ'` at this geometry and horizontal velocity.
    #[inline(always)]
    pub fn frame_rates(&self, v_north_m_s: S, v_east_m_s: S) -> FrameRates<S> {
        let [earth_n, earth_h] = self.earth_rad_s;
        let transport_n = v_east_m_s * self.inv_east_m;
        let lon_rate = transport_n * self.sec_lat;
        FrameRates {
            earth_rad_s: [earth_n, earth_h, S::constant(0.0)],
            nav_rad_s: [
                earth_n + transport_n,
                earth_h + lon_rate * self.lat_sin_cos.0,
                -(v_north_m_s * self.inv_north_m),
            ],
            lon_rate_rad_s: lon_rate,
        }
    }
}

/// `Ω_n`, `ω_n` and `λ'` at latitude (sin, cos), height and horizontal velocity.
#[inline(always)]
pub fn frame_rates<S: Scalar, E: Earth>(
    earth: &E,
    lat_sin_cos: (S, S),
    alt_m: S,
    v_north_m_s: S,
    v_east_m_s: S,
) -> FrameRates<S> {
    Geometry::at(earth, lat_sin_cos, alt_m).frame_rates(v_north_m_s, v_east_m_s)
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

    /// Heading's, pitch's and roll's, in that order.
    #[inline(always)]
    pub fn attitude(&self) -> [(S, S); 3] {
        [self.heading, self.pitch, self.roll]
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
    let trig = Trig::of(x);
    let geometry = Geometry::at(earth, trig.lat, vertical.alt_m);
    rates_at(
        &geometry,
        x,
        &trig.attitude(),
        vertical.v_up_m_s,
        gyro_rad_s,
        accel_m_s2,
    )
}

/// `f(X, ω, a)` with the position's [`Geometry`] and the attitude's sines and cosines
/// (heading, pitch, roll) given: the definition the others call. The latitude enters only
/// through `geometry`; the SINS passes the geometry of its step's middle
/// ([`super::sins::rk4_step`]), the error model that of the state itself.
#[inline(always)]
pub fn rates_at<S: Scalar>(
    geometry: &Geometry<S>,
    x: &State<S>,
    attitude: &[(S, S); 3],
    v_up_m_s: S,
    gyro_rad_s: &[S; 3],
    accel_m_s2: &[S; 3],
) -> State<S> {
    let (v_n, v_e, v_h) = (x[V_NORTH], x[V_EAST], v_up_m_s);
    let fr = geometry.frame_rates(v_n, v_e);
    let [w_n, w_h, w_e] = fr.nav_rad_s;

    let [psi, theta, gamma] = *attitude;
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

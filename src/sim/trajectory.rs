//! The true trajectory of a flight plan: kinematics from the smooth channels in closed form,
//! latitude and longitude integrated on the sample grid (RK4 on exact velocities) and
//! interpolated between samples (cubic Hermite) for exact increments.

use super::profile::FlightPlan;
use crate::nav::attitude::Euler;
use crate::nav::count::to_usize;
use crate::nav::earth::{Earth, EarthModel};
use crate::nav::frames::{Nav, Vector};

/// Gravity used by the coordinated-turn bank formula of the trajectory definition (any smooth
/// roll would do; this one makes turns look coordinated).
const G_BANK_M_S2: f64 = crate::nav::earth::PAPER_G_M_S2;

/// Everything about the true motion at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TruthState {
    pub t_s: f64,
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub alt_m: f64,
    /// Velocity relative to the Earth in nav axes (N, H, E) [m/s].
    pub velocity: Vector<Nav>,
    /// Time derivative of the nav-frame velocity components [m/s²].
    pub velocity_rate: Vector<Nav>,
    /// Attitude (heading continuous, not wrapped).
    pub attitude: Euler,
    /// (ψ', θ', γ') [rad/s].
    pub attitude_rate_rad_s: [f64; 3],
}

/// Kinematics that do not depend on position.
#[derive(Clone, Copy, Debug)]
struct Kinematics {
    alt_m: f64,
    velocity: Vector<Nav>,
    velocity_rate: Vector<Nav>,
    attitude: Euler,
    attitude_rate_rad_s: [f64; 3],
}

/// A flight plan flown on an Earth model, sampled at `rate_hz`.
pub struct Trajectory {
    pub plan: FlightPlan,
    pub earth: EarthModel,
    pub rate_hz: f64,
    lat: Vec<f64>,
    lon: Vec<f64>,
    lat_rate: Vec<f64>,
    lon_rate: Vec<f64>,
}

impl Trajectory {
    pub fn new(plan: FlightPlan, earth: EarthModel, rate_hz: f64) -> Self {
        let n = to_usize((plan.end_s * rate_hz).round()) + 1;
        let mut t = Self {
            lat: Vec::with_capacity(n),
            lon: Vec::with_capacity(n),
            lat_rate: Vec::with_capacity(n),
            lon_rate: Vec::with_capacity(n),
            plan,
            earth,
            rate_hz,
        };
        t.integrate_position(n);
        t
    }

    /// Number of samples (the last at `plan.end_s`).
    pub fn len(&self) -> usize {
        self.lat.len()
    }

    pub fn is_empty(&self) -> bool {
        self.lat.is_empty()
    }

    /// Time of sample `k`: `k / rate` (so that a log's `t_s` and the truth's are the same f64).
    pub fn time_of(&self, k: usize) -> f64 {
        k as f64 / self.rate_hz
    }

    fn integrate_position(&mut self, n: usize) {
        let p = &self.plan.params;
        let (mut lat, mut lon) = (p.start_lat_deg.to_radians(), p.start_lon_deg.to_radians());
        let tau = 1.0 / self.rate_hz;
        let rate = |t: f64, lat: f64| -> [f64; 2] { self.position_rate(&self.kinematics(t), lat) };
        let (mut lats, mut lons) = (Vec::with_capacity(n), Vec::with_capacity(n));
        let (mut lat_rates, mut lon_rates) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for k in 0..n {
            let t = self.time_of(k);
            let r = rate(t, lat);
            lats.push(lat);
            lons.push(lon);
            lat_rates.push(r[0]);
            lon_rates.push(r[1]);
            if k + 1 == n {
                break;
            }
            let h = self.time_of(k + 1) - t;
            debug_assert!((h - tau).abs() < 1e-9);
            let k1 = r;
            let k2 = rate(t + 0.5 * h, lat + 0.5 * h * k1[0]);
            let k3 = rate(t + 0.5 * h, lat + 0.5 * h * k2[0]);
            let k4 = rate(t + h, lat + h * k3[0]);
            lat += h / 6.0 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0]);
            lon += h / 6.0 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1]);
        }
        self.lat = lats;
        self.lon = lons;
        self.lat_rate = lat_rates;
        self.lon_rate = lon_rates;
    }

    /// (φ', λ') from method.md §3 (3).
    fn position_rate(&self, kin: &Kinematics, lat: f64) -> [f64; 2] {
        let (s, c) = lat.sin_cos();
        let radii = self.earth.radii(s, kin.alt_m);
        [
            kin.velocity.n() / radii.north_m,
            kin.velocity.e() / (radii.east_m * c),
        ]
    }

    fn kinematics(&self, t: f64) -> Kinematics {
        let plan = &self.plan;
        let speed = plan.speed_m_s.eval(t);
        let turn = plan.turn_rate_rad_s.eval(t);
        let vz = plan.v_up_m_s.eval(t);
        let pitch_off = plan.pitch_offset_rad.eval(t);
        let roll_off = plan.roll_offset_rad.eval(t);

        let heading = plan.params.initial_heading_deg.to_radians() + turn.integral;
        let (sh, ch) = heading.sin_cos();
        let (v, v_dot) = (speed.value, speed.d1);
        let (w, w_dot) = (turn.value, turn.d1);
        let velocity = Vector::nav(v * ch, vz.value, v * sh);
        let velocity_rate = Vector::nav(v_dot * ch - v * w * sh, vz.d1, v_dot * sh + v * w * ch);

        // Pitch: flight-path angle plus offset; roll: coordinated-turn bank plus offset.
        let den = v * v + vz.value * vz.value;
        // Level (vz exactly 0 on the ground and in cruise) is fpa 0 whatever the speed, so a
        // speed ramp ending at zero (rounding to ±1e-14) cannot flip the pitch by π.
        let fpa = if vz.value == 0.0 {
            0.0
        } else {
            vz.value.atan2(v)
        };
        let fpa_rate = if den > 0.0 {
            (vz.d1 * v - vz.value * v_dot) / den
        } else {
            0.0
        };
        let q = v * w / G_BANK_M_S2;
        let q_dot = (v_dot * w + v * w_dot) / G_BANK_M_S2;
        let bank = q.atan();
        let bank_rate = q_dot / (1.0 + q * q);

        let d = plan.disturbances.angles(t);
        let mut kin = Kinematics {
            alt_m: plan.params.start_alt_m + vz.integral,
            velocity,
            velocity_rate,
            attitude: Euler::new(
                heading,
                fpa + pitch_off.value + d.pitch.0,
                bank + roll_off.value + d.roll.0,
            ),
            attitude_rate_rad_s: [
                w,
                fpa_rate + pitch_off.d1 + d.pitch.1,
                bank_rate + roll_off.d1 + d.roll.1,
            ],
        };
        if !plan.disturbances.is_empty() {
            let (jv, ja) = plan.disturbances.jolt_motion(t);
            kin.velocity += Vector::nav(jv[0], 0.0, jv[1]);
            kin.velocity_rate += Vector::nav(ja[0], 0.0, ja[1]);
            if plan.disturbances.lever_arm_m != 0.0 && plan.disturbances.attitude_active(t, 1.0) {
                let (v, a) = self.lever_arm_motion(t);
                kin.velocity += v;
                kin.velocity_rate += a;
            }
        }
        kin
    }

    /// The attitude alone at `t` (for the lever arm's stencil).
    fn attitude_at(&self, t: f64) -> Euler {
        let plan = &self.plan;
        let heading =
            plan.params.initial_heading_deg.to_radians() + plan.turn_rate_rad_s.eval(t).integral;
        let (v, vz) = (plan.speed_m_s.eval(t).value, plan.v_up_m_s.eval(t).value);
        let fpa = if vz == 0.0 { 0.0 } else { vz.atan2(v) };
        let bank = (v * plan.turn_rate_rad_s.eval(t).value / G_BANK_M_S2).atan();
        let d = plan.disturbances.angles(t);
        Euler::new(
            heading,
            fpa + plan.pitch_offset_rad.eval(t).value + d.pitch.0,
            bank + plan.roll_offset_rad.eval(t).value + d.roll.0,
        )
    }

    /// Velocity and acceleration (nav axes) of an IMU `lever_arm_m` above the rocking axis,
    /// relative to that axis: the first two derivatives of `Aᵀ (0, h, 0)` by five-point
    /// stencils (h = 10 ms: truncation ~1e-9 m/s² for 2 Hz rocking, rounding ~1e-11).
    fn lever_arm_motion(&self, t: f64) -> (Vector<Nav>, Vector<Nav>) {
        const H: f64 = 0.01;
        let arm = self.plan.disturbances.lever_arm_m;
        let p = |dt: f64| -> [f64; 3] {
            let a = self.attitude_at(t + dt).nav_to_body();
            let up = a.transpose() * Vector::body(0.0, arm, 0.0);
            [up.n(), up.h(), up.e()]
        };
        let (m2, m1, z, p1, p2) = (p(-2.0 * H), p(-H), p(0.0), p(H), p(2.0 * H));
        let d1 = |i: usize| (m2[i] - 8.0 * m1[i] + 8.0 * p1[i] - p2[i]) / (12.0 * H);
        let d2 = |i: usize| {
            (-m2[i] + 16.0 * m1[i] - 30.0 * z[i] + 16.0 * p1[i] - p2[i]) / (12.0 * H * H)
        };
        (
            Vector::nav(d1(0), d1(1), d1(2)),
            Vector::nav(d2(0), d2(1), d2(2)),
        )
    }

    /// The true state at sample `k`.
    pub fn at_sample(&self, k: usize) -> TruthState {
        let t = self.time_of(k);
        self.state_with(t, self.lat[k], self.lon[k])
    }

    /// The true state at any time: position by cubic Hermite between samples (before the first
    /// sample, by the first sample's rates — the aircraft is parked there).
    pub fn at_time(&self, t: f64) -> TruthState {
        let tau = 1.0 / self.rate_hz;
        let x = t * self.rate_hz;
        if x <= 0.0 {
            let dt = t;
            return self.state_with(
                t,
                self.lat[0] + self.lat_rate[0] * dt,
                self.lon[0] + self.lon_rate[0] * dt,
            );
        }
        let k = to_usize(x.floor()).min(self.len() - 2);
        let s = (t - self.time_of(k)) / tau;
        let h = |y: &[f64], d: &[f64]| hermite(y[k], d[k] * tau, y[k + 1], d[k + 1] * tau, s);
        self.state_with(
            t,
            h(&self.lat, &self.lat_rate),
            h(&self.lon, &self.lon_rate),
        )
    }

    fn state_with(&self, t: f64, lat: f64, lon: f64) -> TruthState {
        let kin = self.kinematics(t);
        TruthState {
            t_s: t,
            lat_rad: lat,
            lon_rad: lon,
            alt_m: kin.alt_m,
            velocity: kin.velocity,
            velocity_rate: kin.velocity_rate,
            attitude: kin.attitude,
            attitude_rate_rad_s: kin.attitude_rate_rad_s,
        }
    }
}

/// Cubic Hermite on [0, 1] from values and (scaled) slopes at both ends.
fn hermite(y0: f64, m0: f64, y1: f64, m1: f64, s: f64) -> f64 {
    let s2 = s * s;
    let s3 = s2 * s;
    (2.0 * s3 - 3.0 * s2 + 1.0) * y0
        + (s3 - 2.0 * s2 + s) * m0
        + (-2.0 * s3 + 3.0 * s2) * y1
        + (s3 - s2) * m1
}

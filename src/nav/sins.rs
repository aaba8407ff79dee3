//! The strapdown INS: integrates the seven states of method.md §3 through a flight with
//! classical RK4 at the sample period τ, taking inputs at the sample points and half-way
//! between them (see [`super::inputs`]). The vertical channel is slaved to the baro.

use super::attitude::Euler;
use super::earth::Earth;
use super::equations::{self, HEADING, LAT, LON, PITCH, ROLL, State, V_EAST, V_NORTH};
use super::inputs::{InputSource, Inputs};

/// Where and how navigation starts: at sample `index`, with this position, velocity and
/// attitude (method.md §5: at the end of the initial alignment window, zero velocity).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Start {
    pub index: usize,
    pub lat_rad: f64,
    pub lon_rad: f64,
    pub v_north_m_s: f64,
    pub v_east_m_s: f64,
    pub attitude: Euler,
}

impl Start {
    pub fn state(&self) -> State<f64> {
        let mut x = [0.0; 7];
        x[LAT] = self.lat_rad;
        x[LON] = self.lon_rad;
        x[V_NORTH] = self.v_north_m_s;
        x[V_EAST] = self.v_east_m_s;
        x[HEADING] = self.attitude.heading_rad;
        x[PITCH] = self.attitude.pitch_rad;
        x[ROLL] = self.attitude.roll_rad;
        x
    }
}

/// Attitude of a state vector, heading wrapped to (−π, π].
pub fn attitude_of(x: &State<f64>) -> Euler {
    Euler::new(x[HEADING], x[PITCH], x[ROLL]).wrapped()
}

/// One RK4 step of length `tau` from the inputs at the step's start, middle and end.
#[inline(always)]
pub fn rk4_step<E: Earth>(
    earth: &E,
    x: &State<f64>,
    tau: f64,
    start: &Inputs,
    mid: &Inputs,
    end: &Inputs,
) -> State<f64> {
    let f = |x: &State<f64>, i: &Inputs| {
        equations::rates(earth, x, &i.vertical, &i.gyro_rad_s, &i.accel_m_s2)
    };
    let k1 = f(x, start);
    let k2 = f(&axpy(x, 0.5 * tau, &k1), mid);
    let k3 = f(&axpy(x, 0.5 * tau, &k2), mid);
    let k4 = f(&axpy(x, tau, &k3), end);
    let mut out = *x;
    let w = tau / 6.0;
    for i in 0..7 {
        out[i] += w * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]);
    }
    out
}

#[inline(always)]
fn axpy(x: &State<f64>, a: f64, d: &State<f64>) -> State<f64> {
    let mut out = *x;
    for i in 0..7 {
        out[i] += a * d[i];
    }
    out
}

/// Runs the SINS from `start` to the last sample. `observe(k, x, inputs_k)` sees the state at
/// every sample from `start.index` on (the start state first) with that sample's inputs.
/// Returns the state at the last sample.
pub fn navigate<E: Earth>(
    earth: &E,
    src: &InputSource<'_>,
    start: &Start,
    mut observe: impl FnMut(usize, &State<f64>, &Inputs),
) -> State<f64> {
    let n = src.len();
    let tau = src.period_s();
    let mut x = start.state();
    if start.index >= n {
        return x;
    }
    let mut here = src.at(start.index);
    observe(start.index, &x, &here);
    for k in start.index..n - 1 {
        let mid = src.midpoint(k);
        let next = src.at(k + 1);
        x = rk4_step(earth, &x, tau, &here, &mid, &next);
        observe(k + 1, &x, &next);
        here = next;
    }
    x
}

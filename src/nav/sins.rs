//! The strapdown INS: integrates the seven states of method.md §3 through a flight with
//! classical RK4 at the sample period τ, taking inputs at the sample points and half-way
//! between them (see [`super::inputs`]). The vertical channel is slaved to the baro.

use super::attitude::Euler;
use super::earth::Earth;
use super::equations::{self, HEADING, LAT, LON, PITCH, ROLL, State, Trig, V_EAST, V_NORTH};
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
///
/// The four stages read the angles through their sines and cosines only; those of the stage
/// states `x + c·k` are the start's turned by the small angle `c·k` (angle addition, the
/// small angle's own sine and cosine by series) — 4 `sin_cos` calls a step instead of 16, the
/// same values to rounding (tests/navigation.rs bounds it against the textbook step).
#[inline(always)]
pub fn rk4_step<E: Earth>(
    earth: &E,
    x: &State<f64>,
    tau: f64,
    start: &Inputs,
    mid: &Inputs,
    end: &Inputs,
) -> State<f64> {
    rk4_step_with_trig(earth, x, &Trig::of(x), tau, start, mid, end).0
}

/// [`rk4_step`] from the start's sines and cosines `t0` (`Trig::of(x)` to rounding), also
/// returning those of the step's end — the start's turned by the step's own angle increment,
/// so that a run of steps calls no `sin_cos` at all ([`navigate`] re-anchors them now and
/// then).
#[inline(always)]
pub fn rk4_step_with_trig<E: Earth>(
    earth: &E,
    x: &State<f64>,
    t0: &Trig<f64>,
    tau: f64,
    start: &Inputs,
    mid: &Inputs,
    end: &Inputs,
) -> (State<f64>, Trig<f64>) {
    let f = |x: &State<f64>, t: &Trig<f64>, i: &Inputs| {
        equations::rates_with_trig(earth, x, t, &i.vertical, &i.gyro_rad_s, &i.accel_m_s2)
    };
    let k1 = f(x, t0, start);
    let k2 = f(
        &axpy(x, 0.5 * tau, &k1),
        &turned(x, t0, 0.5 * tau, &k1),
        mid,
    );
    let k3 = f(
        &axpy(x, 0.5 * tau, &k2),
        &turned(x, t0, 0.5 * tau, &k2),
        mid,
    );
    let k4 = f(&axpy(x, tau, &k3), &turned(x, t0, tau, &k3), end);
    let end_state = axpy(x, 1.0, &combine(tau, [&k1, &k2, &k3, &k4]));
    // Turned by the increment the angles actually took (exact: Sterbenz), so that the carried
    // values follow the stored angles and not the rounding of their sum.
    let taken: State<f64> = std::array::from_fn(|i| end_state[i] - x[i]);
    (end_state, turned(x, t0, 1.0, &taken))
}

/// The step's increment `τ/6 (k1 + 2 k2 + 2 k3 + k4)`.
#[inline(always)]
fn combine(tau: f64, [k1, k2, k3, k4]: [&State<f64>; 4]) -> State<f64> {
    let w = tau / 6.0;
    std::array::from_fn(|i| w * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i]))
}

/// Above this a stage's angle step takes `sin_cos` itself [rad] (an RK4 stage at 100 Hz turns
/// by ~1e-3 rad at 10 °/s; the series below is exact to rounding up to 1e-2).
const SERIES_LIMIT_RAD: f64 = 1e-2;

/// The trig of `x + c·k` from that of `x`.
#[inline(always)]
fn turned(x: &State<f64>, t: &Trig<f64>, c: f64, k: &State<f64>) -> Trig<f64> {
    let turn = |i: usize, sc: (f64, f64)| {
        let d = c * k[i];
        if d.abs() > SERIES_LIMIT_RAD {
            return (x[i] + d).sin_cos();
        }
        // sin d, cos d by their series in Horner form, with the reciprocal factorials as
        // constants (multiplications, not divisions): the first omitted terms are d⁹/9! and
        // d⁸/8!, below 1e-16 of the result up to the limit.
        const S3: f64 = 1.0 / 6.0;
        const S5: f64 = 1.0 / 120.0;
        const S7: f64 = 1.0 / 5040.0;
        const C4: f64 = 1.0 / 24.0;
        const C6: f64 = 1.0 / 720.0;
        // cos d is kept as 1 − h: rounding `cd` itself next to 1 would err the same way at
        // every step of a steady turn, and carried values would drift linearly.
        let d2 = d * d;
        let sd = d - d * d2 * (S3 - d2 * (S5 - d2 * S7));
        let h = d2 * (0.5 - d2 * (C4 - d2 * C6));
        let (s, co) = sc;
        (s + (co * sd - s * h), co - (co * h + s * sd))
    };
    Trig {
        lat: turn(LAT, t.lat),
        heading: turn(HEADING, t.heading),
        pitch: turn(PITCH, t.pitch),
        roll: turn(ROLL, t.roll),
    }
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
    let mut trig = Trig::of(&x);
    for k in start.index..n - 1 {
        let mid = src.midpoint(k);
        let next = src.at(k + 1);
        (x, trig) = rk4_step_with_trig(earth, &x, &trig, tau, &here, &mid, &next);
        if (k + 1 - start.index) % TRIG_ANCHOR_STEPS == 0 {
            trig = Trig::of(&x);
        }
        observe(k + 1, &x, &next);
        here = next;
    }
    x
}

/// Steps between fresh `sin_cos` of the angles in [`navigate`]: carried sines and cosines
/// gather an ulp of rounding a step at most, so re-anchoring every 256 steps holds them within
/// a few hundred ulps of `Trig::of(x)` (≈ 1e-14 rad) at 4 `sin_cos` per 256 steps.
pub const TRIG_ANCHOR_STEPS: usize = 256;

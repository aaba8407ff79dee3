//! The strapdown INS: integrates the seven states of method.md §3 through a flight with
//! classical RK4 at the sample period τ, taking inputs at the sample points and half-way
//! between them (see [`super::inputs`]). The vertical channel is slaved to the baro.

use super::attitude::Euler;
use super::earth::Earth;
use super::equations::{
    self, Geometry, HEADING, LAT, LON, PITCH, ROLL, State, Trig, V_EAST, V_NORTH,
};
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

/// One RK4 step of length `tau` from the inputs at the step's start, middle and end, with
/// everything taken at `x` itself ([`Carried::of`]).
#[inline(always)]
pub fn rk4_step<E: Earth>(
    earth: &E,
    x: &State<f64>,
    tau: f64,
    start: &Inputs,
    mid: &Inputs,
    end: &Inputs,
) -> State<f64> {
    let carried = Carried::of(earth, x, start.vertical.alt_m, tau);
    rk4_step_carried(earth, x, &carried, tau, start, mid, end).0
}

/// What one step hands the next so that a run of steps calls neither `sin_cos` nor the
/// radii at the stages: the sines and cosines of the step's end (the start's turned by the
/// step's own increment), `1/(M + H)` of its geometry and its latitude increment, which
/// together place the next step's geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Carried {
    pub trig: Trig<f64>,
    pub inv_north_m: f64,
    /// The last step's latitude increment [rad].
    pub lat_step_rad: f64,
}

impl Carried {
    /// The carried values of `x` at height `alt_m` before a first step of `tau`, computed
    /// afresh (the latitude's last increment taken as its rate's, i.e. no curvature).
    pub fn of<E: Earth>(earth: &E, x: &State<f64>, alt_m: f64, tau: f64) -> Self {
        let trig = Trig::of(x);
        let inv_north_m = Geometry::at(earth, trig.lat, alt_m).inv_north_m;
        Self {
            trig,
            inv_north_m,
            lat_step_rad: tau * x[V_NORTH] * inv_north_m,
        }
    }
}

/// [`rk4_step`] from the start's carried values (`Carried::of(x)` to rounding), also returning
/// those of the step's end and the four stage rates `k1 … k4` (for [`halfway`]).
///
/// Two things make it cheap, both exact to rounding (tests/navigation.rs bounds each against
/// the textbook step, where every stage takes its own `sin_cos` and radii):
/// - The stages read the attitude through sines and cosines only; those of the stage states
///   `x + c·k` are the start's turned by the small angle `c·k` (angle addition, the small
///   angle's own sine and cosine by series).
/// - The position's [`Geometry`] (radii, sec φ, Earth rate: one `sqrt` and four divisions) is
///   taken once a step instead of at each stage. It changes by parts in 10⁹ over a step, and
///   to first order RK4 sees it at the stages' weighted mean latitude, `φ + τφ'/2 + τ²φ''/6`
///   (which is also where the integral over the step puts it), so that is where it is taken:
///   φ' from the start's velocity, φ'' from the last step's increment, at the middle input's
///   height. What is left is second order in the half step's latitude change (~2e-7 rad).
#[inline(always)]
pub fn rk4_step_carried<E: Earth>(
    earth: &E,
    x: &State<f64>,
    c0: &Carried,
    tau: f64,
    start: &Inputs,
    mid: &Inputs,
    end: &Inputs,
) -> (State<f64>, Carried, [State<f64>; 4]) {
    let half = 0.5 * tau;
    // φ + τφ'/2 + τ²φ''/6 with τ²φ'' = 2(τφ' − Δφ_last): φ + 5/6 τφ' − 1/3 Δφ_last.
    let lat_step = tau * x[V_NORTH] * c0.inv_north_m;
    let to_mean = (5.0 / 6.0) * lat_step - (1.0 / 3.0) * c0.lat_step_rad;
    let geometry = Geometry::at(
        earth,
        turn(x[LAT], c0.trig.lat, to_mean),
        mid.vertical.alt_m,
    );
    let f = |x: &State<f64>, t: &[(f64, f64); 3], i: &Inputs| {
        equations::rates_at(
            &geometry,
            x,
            t,
            i.vertical.v_up_m_s,
            &i.gyro_rad_s,
            &i.accel_m_s2,
        )
    };
    let t0 = c0.trig.attitude();
    let k1 = f(x, &t0, start);
    let k2 = f(&axpy(x, half, &k1), &turned(x, &t0, half, &k1), mid);
    let k3 = f(&axpy(x, half, &k2), &turned(x, &t0, half, &k2), mid);
    let k4 = f(&axpy(x, tau, &k3), &turned(x, &t0, tau, &k3), end);
    let end_state = axpy(x, 1.0, &combine(tau, [&k1, &k2, &k3, &k4]));
    // Turned by the increment the angles actually took (exact: Sterbenz), so that the carried
    // values follow the stored angles and not the rounding of their sum.
    let taken: State<f64> = std::array::from_fn(|i| end_state[i] - x[i]);
    let [heading, pitch, roll] = turned(x, &t0, 1.0, &taken);
    let carried = Carried {
        trig: Trig {
            lat: turn(x[LAT], c0.trig.lat, taken[LAT]),
            heading,
            pitch,
            roll,
        },
        inv_north_m: geometry.inv_north_m,
        lat_step_rad: taken[LAT],
    };
    (end_state, carried, [k1, k2, k3, k4])
}

/// The state half-way through an RK4 step of length `h` from `x` with stage rates `k`: the
/// method's Hermite dense output at θ = ½, `x + h (5 k1 + 4 k2 + 4 k3 − k4) / 24`, third order
/// (the ideal 5 h flight holds within 0.1 mm and 1e-10 rad of the truth at every sample,
/// these middles included: tests/navigation.rs).
#[inline(always)]
fn halfway(x: &State<f64>, h: f64, [k1, k2, k3, k4]: &[State<f64>; 4]) -> State<f64> {
    let w = h / 24.0;
    std::array::from_fn(|i| x[i] + w * (5.0 * k1[i] + 4.0 * (k2[i] + k3[i]) - k4[i]))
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

/// (sin, cos) of `angle + d` from those of `angle`.
#[inline(always)]
fn turn(angle: f64, (s, co): (f64, f64), d: f64) -> (f64, f64) {
    if d.abs() > SERIES_LIMIT_RAD {
        return (angle + d).sin_cos();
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
    (s + (co * sd - s * h), co - (co * h + s * sd))
}

/// The attitude's (sin, cos) at `x + c·k` from those at `x`.
#[inline(always)]
fn turned(x: &State<f64>, t: &[(f64, f64); 3], c: f64, k: &State<f64>) -> [(f64, f64); 3] {
    let [heading, pitch, roll] = *t;
    [
        turn(x[HEADING], heading, c * k[HEADING]),
        turn(x[PITCH], pitch, c * k[PITCH]),
        turn(x[ROLL], roll, c * k[ROLL]),
    ]
}

#[inline(always)]
fn axpy(x: &State<f64>, a: f64, d: &State<f64>) -> State<f64> {
    let mut out = *x;
    for i in 0..7 {
        out[i] += a * d[i];
    }
    out
}

/// RK4 over method.md §3 as the textbook writes it: every stage takes its own `sin_cos` and
/// radii ([`equations::rates`]). The reference the fast step is tested against, and the
/// baseline `recal bench` times beside [`navigate`].
pub fn textbook_rk4_step<E: Earth>(
    earth: &E,
    x: &State<f64>,
    tau: f64,
    [start, mid, end]: [&Inputs; 3],
) -> State<f64> {
    let f = |x: &State<f64>, i: &Inputs| {
        equations::rates(earth, x, &i.vertical, &i.gyro_rad_s, &i.accel_m_s2)
    };
    let k1 = f(x, start);
    let k2 = f(&axpy(x, 0.5 * tau, &k1), mid);
    let k3 = f(&axpy(x, 0.5 * tau, &k2), mid);
    let k4 = f(&axpy(x, tau, &k3), end);
    axpy(x, 1.0, &combine(tau, [&k1, &k2, &k3, &k4]))
}

/// Runs the SINS from `start` to the last sample. `observe(k, x, inputs_k)` sees the state at
/// every sample from `start.index` on (the start state first) with that sample's inputs.
/// Returns the state at the last sample.
///
/// At [`DOUBLE_STEP_MIN_RATE_HZ`] and above one RK4 step spans two sample periods: its middle
/// is a sample itself, so no input is interpolated, and half the stages run. The state at that
/// middle sample comes from the step's dense output ([`halfway`]). Its inputs are
/// [`InputSource::double_step_middle`], which keeps every sample's weight in the integral
/// what it is at single steps (the same noise, the same σ); a leftover last period takes a
/// single step.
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
    let double = src.rate_hz() >= DOUBLE_STEP_MIN_RATE_HZ;
    let mut here = src.at(start.index);
    observe(start.index, &x, &here);
    let mut carried = Carried::of(
        earth,
        &x,
        here.vertical.alt_m,
        if double { 2.0 } else { 1.0 } * tau,
    );
    let (mut k, mut steps) = (start.index, 0usize);
    while k + 1 < n {
        if double && k + 2 < n {
            let middle = src.at(k + 1);
            let next = src.at(k + 2);
            let (end, c, stages) = rk4_step_carried(
                earth,
                &x,
                &carried,
                2.0 * tau,
                &here,
                &src.double_step_middle(k + 1, &middle),
                &next,
            );
            observe(k + 1, &halfway(&x, 2.0 * tau, &stages), &middle);
            (x, carried) = (end, c);
            observe(k + 2, &x, &next);
            (here, k) = (next, k + 2);
        } else {
            if double {
                // The last increment spanned two periods; this step spans one.
                carried.lat_step_rad *= 0.5;
            }
            let mid = src.midpoint(k);
            let next = src.at(k + 1);
            (x, carried, _) = rk4_step_carried(earth, &x, &carried, tau, &here, &mid, &next);
            observe(k + 1, &x, &next);
            (here, k) = (next, k + 1);
        }
        steps += 1;
        if steps % TRIG_ANCHOR_STEPS == 0 {
            carried.trig = Trig::of(&x);
        }
    }
    x
}

/// From this sample rate on [`navigate`] steps over two sample periods (h ≤ 20 ms: RK4's own
/// error at 20 ms stays below the reference flight's interpolation error at 10 ms).
pub const DOUBLE_STEP_MIN_RATE_HZ: f64 = 90.0;

/// Steps between fresh `sin_cos` of the angles in [`navigate`]: carried sines and cosines
/// gather an ulp of rounding a step at most, so re-anchoring every 256 steps holds them within
/// a few hundred ulps of `Trig::of(x)` (≈ 1e-14 rad) at 4 `sin_cos` per 256 steps.
pub const TRIG_ANCHOR_STEPS: usize = 256;

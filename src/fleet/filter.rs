//! The per-unit joint filter of fleet.md: state `x = (b, ḃ)` — the five biases (SI) and their
//! drift rates per operating hour — over flights; measurement of a flight `z = b + r + v` with
//! the core's full 5×5 covariance for v and the class's turn-on repeatability for r; a χ²₅
//! gate at 0.999; resets; a Rauch–Tung–Striebel smoother for plots; forecasts of the limit
//! crossing.

use nalgebra::{SMatrix, SVector};

pub type Vector5 = SVector<f64, 5>;
pub type Matrix5 = SMatrix<f64, 5, 5>;

/// A covariance made exactly symmetric: the stored input keeps the upper triangle only, so
/// every path into the filter (live, replayed, rebuilt) must see the same symmetric matrix to
/// compute the same state bit for bit.
pub fn symmetric(c: &Matrix5) -> Matrix5 {
    (c + c.transpose()) * 0.5
}
pub type Vector10 = SVector<f64, 10>;
pub type Matrix10 = SMatrix<f64, 10, 10>;

/// χ²₅ at 0.999.
pub const GATE_CHI2_5: f64 = 20.515;

/// The filter's model; every value configurable (per sensor class).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterModel {
    /// Turn-on repeatability 1σ per axis (SI): random per power-up, constant within one.
    pub repeat_sigma: Vector5,
    /// Random-walk density of the biases, SI per √h.
    pub bias_walk: Vector5,
    /// Random-walk density of the drift rates, SI per h per √h.
    pub rate_walk: Vector5,
    /// Wide prior at start and after a reset: biases and rates (1σ).
    pub prior_bias_sigma: Vector5,
    pub prior_rate_sigma: Vector5,
    pub gate: f64,
}

impl FilterModel {
    /// Defaults for a class: repeatability from method.md §12, walks small against the limits,
    /// a prior of ten limits on the biases and one limit per 1000 h on the rates.
    pub fn for_class(
        repeat_gyro_rad_s: f64,
        repeat_accel_m_s2: f64,
        limit_gyro_rad_s: f64,
        limit_accel_m_s2: f64,
    ) -> Self {
        let five = |g: f64, a: f64| Vector5::from([g, g, g, a, a]);
        Self {
            repeat_sigma: five(repeat_gyro_rad_s, repeat_accel_m_s2),
            bias_walk: five(limit_gyro_rad_s * 1e-3, limit_accel_m_s2 * 1e-3),
            rate_walk: five(limit_gyro_rad_s * 1e-6, limit_accel_m_s2 * 1e-6),
            prior_bias_sigma: five(10.0 * limit_gyro_rad_s, 10.0 * limit_accel_m_s2),
            prior_rate_sigma: five(limit_gyro_rad_s / 1000.0, limit_accel_m_s2 / 1000.0),
            gate: GATE_CHI2_5,
        }
    }

    fn prior(&self) -> (Vector10, Matrix10) {
        let mut p = Matrix10::zeros();
        for i in 0..5 {
            p[(i, i)] = self.prior_bias_sigma[i].powi(2);
            p[(5 + i, 5 + i)] = self.prior_rate_sigma[i].powi(2);
        }
        (Vector10::zeros(), p)
    }

    /// Transition and process noise over `dt` operating hours (integrated random walk).
    fn transition(&self, dt: f64) -> (Matrix10, Matrix10) {
        let dt = dt.max(0.0);
        let mut f = Matrix10::identity();
        let mut q = Matrix10::zeros();
        for i in 0..5 {
            f[(i, 5 + i)] = dt;
            let (qb, qr) = (self.bias_walk[i].powi(2), self.rate_walk[i].powi(2));
            q[(i, i)] = qb * dt + qr * dt.powi(3) / 3.0;
            q[(i, 5 + i)] = qr * dt * dt / 2.0;
            q[(5 + i, i)] = q[(i, 5 + i)];
            q[(5 + i, 5 + i)] = qr * dt;
        }
        (f, q)
    }
}

/// One input to the filter, in time order.
// Nearly every input is a flight; boxing the covariance would only add an indirection.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Input {
    /// A flight's estimate at `hours` with its covariance (SI).
    Flight {
        hours: f64,
        z: Vector5,
        cov: Matrix5,
    },
    /// A reset (bench calibration, sensor replaced) at `hours`.
    Reset { hours: f64 },
}

impl Input {
    pub fn hours(&self) -> f64 {
        match self {
            Input::Flight { hours, .. } | Input::Reset { hours } => *hours,
        }
    }
}

/// What the filter made of one input.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub hours: f64,
    pub reset: bool,
    /// Normalised innovation squared (flights only).
    pub nis: Option<f64>,
    /// Beyond the gate: kept, not fused.
    pub suspect: bool,
    /// Two suspects in a row ending here.
    pub step_change: bool,
    /// Predicted (before the flight) and filtered (after) state and covariance.
    pub predicted: (Vector10, Matrix10),
    pub filtered: (Vector10, Matrix10),
    /// The transition from the previous step to this one (for the smoother).
    transition: Matrix10,
}

/// The filter run over a unit's history.
#[derive(Clone, Debug, PartialEq)]
pub struct History {
    pub steps: Vec<Step>,
    /// The state after the last step (what a stored unit state holds).
    pub state: UnitState,
}

/// Everything the next input needs of a unit's past (fleet.md): the filtered state, its time
/// base and the running statistics. Advancing it by one input is O(1) in the history length;
/// [`run`] is the fold of [`UnitState::advance`] over the inputs, so a stored state advanced
/// flight by flight and a full replay are the same computation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnitState {
    pub x: Vector10,
    pub p: Matrix10,
    /// Operating hours of the latest input (the time the state refers to); `None` before the
    /// first input (the first input's time then starts the time base).
    pub hours: Option<f64>,
    /// The latest flight was beyond the gate (two in a row are a step change).
    pub last_suspect: bool,
    /// Σ NIS and the number of fused flights since the last reset (mean ≈ 5 when the noise
    /// model holds).
    pub nis_sum: f64,
    pub nis_count: u64,
    /// Over the whole history.
    pub fused: u64,
    pub suspects: u64,
    pub resets: u64,
}

impl UnitState {
    /// The state before any input: the model's wide prior.
    pub fn new(model: &FilterModel) -> Self {
        let (x, p) = model.prior();
        Self {
            x,
            p,
            hours: None,
            last_suspect: false,
            nis_sum: 0.0,
            nis_count: 0,
            fused: 0,
            suspects: 0,
            resets: 0,
        }
    }

    /// Mean normalised innovation squared of the fused flights since the last reset.
    pub fn mean_nis(&self) -> Option<f64> {
        (self.nis_count > 0).then(|| self.nis_sum / self.nis_count as f64)
    }

    /// Takes one input (at or after [`UnitState::hours`]; an earlier one is a late arrival,
    /// which the caller replays from the state before it): the new state and what happened.
    pub fn advance(&self, model: &FilterModel, input: &Input) -> (UnitState, Step) {
        let (f, q) = model.transition(input.hours() - self.hours.unwrap_or(input.hours()));
        let xp = f * self.x;
        let pp = f * self.p * f.transpose() + q;
        let mut next = UnitState {
            hours: Some(input.hours()),
            ..*self
        };
        let step = match *input {
            Input::Reset { hours } => {
                let (x0, p0) = model.prior();
                next.x = x0;
                next.p = p0;
                next.last_suspect = false;
                next.nis_sum = 0.0;
                next.nis_count = 0;
                next.resets += 1;
                Step {
                    hours,
                    reset: true,
                    nis: None,
                    suspect: false,
                    step_change: false,
                    predicted: (xp, pp),
                    filtered: (x0, p0),
                    transition: f,
                }
            }
            Input::Flight { hours, z, cov } => {
                let r = cov + Matrix5::from_diagonal(&model.repeat_sigma.map(|s| s * s));
                let h = SMatrix::<f64, 5, 10>::from_fn(|i, j| if i == j { 1.0 } else { 0.0 });
                let nu = z - h * xp;
                let s = h * pp * h.transpose() + r;
                let s_inv = s.try_inverse().unwrap_or_else(Matrix5::zeros);
                let nis = (nu.transpose() * s_inv * nu)[0];
                // A NaN innovation (a broken estimate) must never be fused.
                let suspect = nis.is_nan() || nis > model.gate;
                if suspect {
                    next.x = xp;
                    next.p = pp;
                    next.suspects += 1;
                } else {
                    let k = pp * h.transpose() * s_inv;
                    next.x = xp + k * nu;
                    // Joseph form keeps P symmetric and positive.
                    let ikh = Matrix10::identity() - k * h;
                    next.p = ikh * pp * ikh.transpose() + k * r * k.transpose();
                    next.fused += 1;
                    next.nis_sum += nis;
                    next.nis_count += 1;
                }
                // Exactly symmetric, so that the stored upper triangle is the whole state.
                next.p = (next.p + next.p.transpose()) * 0.5;
                let step_change = suspect && self.last_suspect;
                next.last_suspect = suspect;
                Step {
                    hours,
                    reset: false,
                    nis: Some(nis),
                    suspect,
                    step_change,
                    predicted: (xp, pp),
                    filtered: (next.x, next.p),
                    transition: f,
                }
            }
        };
        (next, step)
    }
}

impl UnitState {
    /// Takes `inputs` in the order given (a replay from a stored state: after a late flight
    /// or a reset, from the state before the affected point).
    pub fn advance_all(&self, model: &FilterModel, inputs: &[Input]) -> History {
        let mut state = *self;
        let steps = inputs
            .iter()
            .map(|input| {
                let (next, step) = state.advance(model, input);
                state = next;
                step
            })
            .collect();
        History { steps, state }
    }
}

/// Runs the filter over inputs (sorted by hours here, stably): the fold of
/// [`UnitState::advance`] from the prior.
pub fn run(model: &FilterModel, inputs: &[Input]) -> History {
    let mut inputs = inputs.to_vec();
    inputs.sort_by(|a, b| a.hours().total_cmp(&b.hours()));
    UnitState::new(model).advance_all(model, &inputs)
}

impl History {
    /// The latest filtered state (compensation uses it).
    pub fn latest(&self) -> Option<&(Vector10, Matrix10)> {
        self.steps.last().map(|s| &s.filtered)
    }

    /// Mean normalised innovation squared of the fused flights since the last reset (≈ 5 when
    /// the noise model is right).
    pub fn mean_nis(&self) -> Option<f64> {
        self.state.mean_nis()
    }

    /// Rauch–Tung–Striebel smoothed states, one per step (segments split at resets).
    pub fn smoothed(&self) -> Vec<(Vector10, Matrix10)> {
        let n = self.steps.len();
        let mut out: Vec<(Vector10, Matrix10)> = self.steps.iter().map(|s| s.filtered).collect();
        for k in (0..n.saturating_sub(1)).rev() {
            let next = &self.steps[k + 1];
            if next.reset {
                continue; // a reset cuts the history: nothing after it informs before it
            }
            let (xf, pf) = &self.steps[k].filtered;
            let (xs, ps) = out[k + 1];
            if let Some(s) = rts_from(xf, pf, &next.predicted, &next.transition, (&xs, &ps)) {
                out[k] = s;
            }
        }
        out
    }
}

/// One backward step of the Rauch–Tung–Striebel smoother from a filtered state `(xf, pf)`
/// to the next input `dt` operating hours later, whose smoothed state is `next`: the
/// smoothed state here (`None` when the prediction cannot be inverted).
pub fn rts_step(
    model: &FilterModel,
    (xf, pf): (&Vector10, &Matrix10),
    dt: f64,
    next: (&Vector10, &Matrix10),
) -> Option<(Vector10, Matrix10)> {
    let (f, q) = model.transition(dt);
    let predicted = (f * xf, f * pf * f.transpose() + q);
    rts_from(xf, pf, &predicted, &f, next)
}

fn rts_from(
    xf: &Vector10,
    pf: &Matrix10,
    (xp, pp): &(Vector10, Matrix10),
    f: &Matrix10,
    (xs, ps): (&Vector10, &Matrix10),
) -> Option<(Vector10, Matrix10)> {
    let c = pf * f.transpose() * pp.try_inverse()?;
    Some((xf + c * (xs - xp), pf + c * (ps - pp) * c.transpose()))
}

/// When a sensor's bias reaches its limit, from a state at `now_h`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Forecast {
    /// Already beyond the limit.
    OverLimit,
    /// |ḃ| < 2σ: no trend worth extrapolating.
    NotForecast,
    /// Moving away from the limit it is closest to (or towards zero).
    NotCrossing,
    /// The operating hour of the crossing, with a band from ḃ ± 2σ.
    Crossing {
        hours: f64,
        earliest_hours: f64,
        latest_hours: f64,
    },
}

/// Forecast for sensor `i` (0–4) against `limit` (SI), from state `(x, p)` at `now_h`.
pub fn forecast(x: &Vector10, p: &Matrix10, i: usize, limit: f64, now_h: f64) -> Forecast {
    let (b, rate) = (x[i], x[5 + i]);
    let sigma = p[(5 + i, 5 + i)].max(0.0).sqrt();
    if b.abs() >= limit {
        return Forecast::OverLimit;
    }
    if rate.abs() < 2.0 * sigma || rate == 0.0 {
        return Forecast::NotForecast;
    }
    let target = limit.copysign(rate);
    let time_at = |r: f64| {
        if r.signum() == rate.signum() && r != 0.0 {
            (target - b) / r
        } else {
            f64::INFINITY
        }
    };
    let t = time_at(rate);
    if !t.is_finite() || t < 0.0 {
        return Forecast::NotCrossing;
    }
    let fast = time_at(rate + 2.0 * sigma * rate.signum());
    let slow = time_at(rate - 2.0 * sigma * rate.signum());
    Forecast::Crossing {
        hours: now_h + t,
        earliest_hours: now_h + fast,
        latest_hours: now_h + slow,
    }
}

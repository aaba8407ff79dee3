//! Accumulating the error model along the flight (method.md §6, §9.3, §9.4).
//!
//! `F` (7×5) maps the unknowns to the error state: `x_n = F_n ε`, `F_0 = C0` (the initial
//! alignment's D in the attitude rows). Two schemes: Euler at the IMU step (the paper's),
//! `F ← (I + τA)F + τB`; or RK4 on `[Φ | Γ]' = A[Φ | Γ] + [0 | B]` over longer steps (e.g.
//! 1 s) with A, B at the step's start, middle and end — 100× fewer Jacobians. The same pass
//! propagates the 7×7 covariance P of the noise-driven part of x.

use super::earth::Earth;
use super::equations::State;
use super::error_model::{
    ATTITUDE_ROWS, BiasJacobian, InputJacobian, Jacobians, StateJacobian, VELOCITY_ROWS, jacobians,
};
use super::inputs::Inputs;
use crate::nav::count::to_usize;
use nalgebra::{SMatrix, SVector};

/// F (7×5).
pub type Transition = SMatrix<f64, 7, 5>;
/// P (7×7).
pub type Covariance7 = SMatrix<f64, 7, 7>;

/// How F is integrated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Scheme {
    /// Euler at every sample (the paper's).
    Euler,
    /// RK4 over `step_samples` samples (even), Euler for the remainder at the end.
    Rk4 { step_samples: usize },
    /// Euler over `step_samples` samples (the paper's failed 1 s trial), Euler at τ for the
    /// remainder at the end.
    EulerStep { step_samples: usize },
}

/// White-noise densities of the sensors: gyro [rad/√s], accel [m/s²/√Hz].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseDensities {
    pub gyro_rad_sqrt_s: f64,
    pub accel_m_s2_sqrt_hz: f64,
}

impl NoiseDensities {
    /// Continuous-time spectral density matrix of the six sensor noises.
    pub fn q(&self) -> SMatrix<f64, 6, 6> {
        let g = self.gyro_rad_sqrt_s.powi(2);
        let a = self.accel_m_s2_sqrt_hz.powi(2);
        SMatrix::<f64, 6, 6>::from_diagonal(&SVector::<f64, 6>::from([g, g, g, a, a, a]))
    }

    /// The square roots of [`Self::q`]'s diagonal (the densities per channel): `Q = L Lᵀ` with
    /// `L = diag(roots)`.
    pub fn roots(&self) -> SVector<f64, 6> {
        let (g, a) = (self.gyro_rad_sqrt_s, self.accel_m_s2_sqrt_hz);
        SVector::<f64, 6>::from([g, g, g, a, a, a])
    }
}

/// Propagates F (and P) while the SINS runs: feed it every sample with [`Propagator::observe`].
pub struct Propagator<'e, E: Earth> {
    earth: &'e E,
    scheme: Scheme,
    tau: f64,
    start: usize,
    last: usize,
    /// Samples from which the tail is integrated by Euler (RK4 mode).
    euler_from: usize,
    f: Transition,
    p: Option<Covariance7>,
    q: SMatrix<f64, 6, 6>,
    q_roots: SVector<f64, 6>,
    pending: Vec<Jacobians>,
    /// `(sample, F)` every `record_every` samples, when asked.
    pub recorded: Vec<(usize, Transition)>,
    record_every: Option<usize>,
    /// The final alignment window `(first sample, length [s])`: its mean noise is correlated
    /// with the SINS errors it drives there, tracked as `C = Cov(x, n̄)` (7×6).
    final_window: Option<(usize, f64)>,
    cross: SMatrix<f64, 7, 6>,
    /// The sample the propagation has reached (for RK4 node times).
    at: usize,
}

/// Cross-covariance of the state error with a window's mean sensor noise.
pub type CrossCovariance = SMatrix<f64, 7, 6>;

impl<'e, E: Earth> Propagator<'e, E> {
    /// Starts at sample `start` with `F = f0` (and `P = p0` when noise is known); the last
    /// sample is `last`.
    pub fn new(
        earth: &'e E,
        scheme: Scheme,
        tau: f64,
        start: usize,
        last: usize,
        f0: Transition,
        noise: Option<(NoiseDensities, Covariance7)>,
    ) -> Self {
        let euler_from = match scheme {
            Scheme::Euler => start,
            Scheme::Rk4 { step_samples } => {
                let m = 2 * (step_samples / 2).max(1);
                start + (last - start) / m * m
            }
            Scheme::EulerStep { step_samples } => {
                let m = step_samples.max(1);
                start + (last - start) / m * m
            }
        };
        Self {
            earth,
            scheme,
            tau,
            start,
            last,
            euler_from,
            f: f0,
            p: noise.map(|n| n.1),
            q: noise.map(|n| n.0.q()).unwrap_or_else(SMatrix::zeros),
            q_roots: noise.map(|n| n.0.roots()).unwrap_or_else(SVector::zeros),
            pending: Vec::with_capacity(3),
            recorded: Vec::new(),
            record_every: None,
            final_window: None,
            cross: CrossCovariance::zeros(),
            at: start,
        }
    }

    /// Tracks the correlation between the SINS errors and the mean noise of the final
    /// alignment window starting at sample `first`, `duration_s` long.
    pub fn with_final_window(mut self, first: usize, duration_s: f64) -> Self {
        self.final_window = Some((first, duration_s.max(1e-9)));
        self
    }

    /// 1/T where sample `k` lies in the final window (its noise feeds the window mean), else 0.
    fn window_weight(&self, k: usize) -> f64 {
        match self.final_window {
            Some((first, t)) if k >= first => 1.0 / t,
            _ => 0.0,
        }
    }

    /// Keep `(k, F_k)` every `every` samples (for the adequacy experiment).
    pub fn record_every(mut self, every: usize) -> Self {
        self.record_every = Some(every.max(1));
        self
    }

    /// Feeds sample `k` (in order, from `start` to `last`) with the SINS state and inputs there.
    pub fn observe(&mut self, k: usize, x: &State<f64>, inputs: &Inputs) {
        if let Some(every) = self.record_every {
            if (k - self.start) % every == 0 || k == self.last {
                self.recorded.push((k, self.f));
            }
        }
        match self.scheme {
            Scheme::EulerStep { step_samples } if k < self.euler_from => {
                let m = step_samples.max(1);
                if (k - self.start) % m == 0 {
                    let j = jacobians(self.earth, x, inputs);
                    self.euler_step(&j, m);
                }
            }
            Scheme::Rk4 { step_samples } if k <= self.euler_from => {
                let half = (step_samples / 2).max(1);
                if (k - self.start) % half != 0 {
                    return;
                }
                let j = jacobians(self.earth, x, inputs);
                self.pending.push(j);
                if self.pending.len() == 3 {
                    let h = self.tau * (2 * half) as f64;
                    self.rk4_step(h);
                    let end = self.pending[2];
                    self.pending.clear();
                    self.pending.push(end);
                }
                if k == self.euler_from && k < self.last {
                    // The tail: Euler from here, starting with this sample's Jacobians.
                    let j = self.pending[0];
                    self.pending.clear();
                    self.euler_step(&j, 1);
                }
            }
            _ if k < self.last => {
                let j = jacobians(self.earth, x, inputs);
                self.euler_step(&j, 1);
            }
            _ => {}
        }
    }

    /// One Euler step over `steps` samples with the Jacobians at its start.
    fn euler_step(&mut self, j: &Jacobians, steps: usize) {
        let tau = self.tau * steps as f64;
        let a_tilde = StateJacobian::identity() + j.a * tau;
        self.f = a_tilde * self.f + j.b() * tau;
        if let Some(p) = self.p.as_mut() {
            *p = a_tilde * *p * a_tilde.transpose() + j.g * self.q * j.g.transpose() * tau;
            let w = self.window_weight(self.at);
            self.cross = a_tilde * self.cross + j.g * self.q * (tau * w);
        }
        self.at += steps;
    }

    /// RK4 over `h` with Jacobians at the start, middle and end (`pending`).
    fn rk4_step(&mut self, h: f64) {
        let (j0, jm, j1) = (self.pending[0], self.pending[1], self.pending[2]);
        let step = rk4_discrete(&j0, &jm, &j1, h);
        self.f = step.phi * self.f + step.gamma;
        if let Some(p) = self.p.as_mut() {
            *p = step.phi * *p * step.phi.transpose()
                + step.process_noise(&j0, &jm, &j1, &self.q_roots);
            let steps = to_usize((h / self.tau).round());
            let (w0, wm, w1) = (
                self.window_weight(self.at),
                self.window_weight(self.at + steps / 2),
                self.window_weight(self.at + steps),
            );
            let cd = (step.phi * j0.g * (w0 / 6.0)
                + step.half * jm.g * (4.0 * wm / 6.0)
                + j1.g * (w1 / 6.0))
                * self.q
                * h;
            self.cross = step.phi * self.cross + cd;
        }
        self.at += to_usize((h / self.tau).round());
    }

    /// F at the last sample.
    pub fn transition(&self) -> Transition {
        self.f
    }

    /// P at the last sample, when noise was given.
    pub fn covariance(&self) -> Option<Covariance7> {
        self.p
    }

    /// `Cov(x_N, n̄)` with the final window's mean noise (zero without a final window).
    pub fn cross_covariance(&self) -> CrossCovariance {
        self.cross
    }
}

/// One discretised step of the error model over `h`: `x⁺ = Φ x + Γ ε`.
#[derive(Clone, Copy, Debug)]
pub struct DiscreteStep {
    pub phi: StateJacobian,
    pub gamma: BiasJacobian,
    /// Φ over the second half of the step (start of the Simpson node at mid-step).
    pub half: StateJacobian,
    pub h: f64,
}

impl DiscreteStep {
    /// `Q_d = ∫ Φ(h, s) G Q Gᵀ Φ(h, s)ᵀ ds` by Simpson's rule over the step's three nodes,
    /// with `Q = diag(roots)²` ([`NoiseDensities::roots`]): each node's term is `N Nᵀ` with
    /// `N = Φ G diag(roots)` — a third of the products of forming `G Q Gᵀ` and sandwiching it.
    pub fn process_noise(
        &self,
        j0: &Jacobians,
        jm: &Jacobians,
        j1: &Jacobians,
        roots: &SVector<f64, 6>,
    ) -> Covariance7 {
        let w = self.h / 6.0;
        let mut q = Covariance7::zeros();
        add_node_noise(&mut q, Some(&self.phi), &j0.g, roots, w);
        add_node_noise(&mut q, Some(&self.half), &jm.g, roots, 4.0 * w);
        add_node_noise(&mut q, None, &j1.g, roots, w);
        q
    }
}

/// Adds one Simpson node's `weight · N Nᵀ` to `q`, with
/// `N = Φ G diag(roots)` (`Φ = I` when `phi` is `None`) formed over G's two non-zero blocks
/// only ([`ATTITUDE_ROWS`] × gyros, [`VELOCITY_ROWS`] × accelerometers): a third of the
/// multiplications of the dense product, the same sums.
fn add_node_noise(
    q: &mut Covariance7,
    phi: Option<&StateJacobian>,
    g: &InputJacobian,
    roots: &SVector<f64, 6>,
    weight: f64,
) {
    let (att, vel) = (ATTITUDE_ROWS.start, VELOCITY_ROWS.start);
    let mut gyro = g.fixed_view::<3, 3>(att, 0).into_owned();
    let mut accel = g.fixed_view::<2, 3>(vel, 3).into_owned();
    for c in 0..3 {
        gyro.column_mut(c).scale_mut(roots[c]);
        accel.column_mut(c).scale_mut(roots[3 + c]);
    }
    match phi {
        Some(phi) => {
            let n_gyro = phi.fixed_columns::<3>(att) * gyro;
            let n_accel = phi.fixed_columns::<2>(vel) * accel;
            *q += (n_gyro * n_gyro.transpose() + n_accel * n_accel.transpose()) * weight;
        }
        None => {
            let mut block = q.fixed_view_mut::<3, 3>(att, att);
            block += gyro * gyro.transpose() * weight;
            let mut block = q.fixed_view_mut::<2, 2>(vel, vel);
            block += accel * accel.transpose() * weight;
        }
    }
}

/// RK4 on `[Φ | Γ]' = A[Φ | Γ] + [0 | B]`, `[Φ | Γ](0) = [I | 0]`, over `h` with the
/// Jacobians at the step's start, middle and end (method.md §9.4).
pub fn rk4_discrete(j0: &Jacobians, jm: &Jacobians, j1: &Jacobians, h: f64) -> DiscreteStep {
    type Z = SMatrix<f64, 7, 12>;
    let rhs = |a: &StateJacobian, b: &BiasJacobian, z: &Z| -> Z {
        let mut d = a * z;
        let mut gamma = d.fixed_view_mut::<7, 5>(0, 7);
        gamma += b;
        d
    };
    let (b0, bm, b1) = (j0.b(), jm.b(), j1.b());
    let mut z0 = Z::zeros();
    z0.fixed_view_mut::<7, 7>(0, 0)
        .copy_from(&StateJacobian::identity());
    let k1 = rhs(&j0.a, &b0, &z0);
    let k2 = rhs(&jm.a, &bm, &(z0 + k1 * (0.5 * h)));
    let k3 = rhs(&jm.a, &bm, &(z0 + k2 * (0.5 * h)));
    let k4 = rhs(&j1.a, &b1, &(z0 + k3 * h));
    let z = z0 + (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
    DiscreteStep {
        phi: z.fixed_view::<7, 7>(0, 0).into(),
        gamma: z.fixed_view::<7, 5>(0, 7).into(),
        half: StateJacobian::identity() + jm.a * (0.5 * h) + jm.a * jm.a * (h * h / 8.0),
        h,
    }
}

/// One Euler step over `h` with the Jacobians at its start (the paper's scheme).
pub fn euler_discrete(j: &Jacobians, h: f64) -> DiscreteStep {
    DiscreteStep {
        phi: StateJacobian::identity() + j.a * h,
        gamma: j.b() * h,
        half: StateJacobian::identity(),
        h,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::error_model::GYRO_COLUMNS;

    /// The factored Simpson sum equals the textbook one, `Φ G Q Gᵀ Φᵀ` at each node with the
    /// full `Q`, to rounding, for any G of the error model's pattern (that the real G has it
    /// is `error_model`'s test).
    #[test]
    fn the_factored_process_noise_is_the_sandwiched_one() {
        let m = |seed: f64| Jacobians {
            a: StateJacobian::from_fn(|i, k| ((i * 7 + k) as f64 * seed).sin() * 1e-3),
            g: InputJacobian::from_fn(|i, k| {
                let rows = if GYRO_COLUMNS.contains(&k) {
                    ATTITUDE_ROWS
                } else {
                    VELOCITY_ROWS
                };
                if rows.contains(&i) {
                    ((i * 6 + k) as f64 * seed).cos()
                } else {
                    0.0
                }
            }),
        };
        let (j0, jm, j1) = (m(0.37), m(1.91), m(2.53));
        let d = rk4_discrete(&j0, &jm, &j1, 1.0);
        let noise = NoiseDensities {
            gyro_rad_sqrt_s: 1e-6,
            accel_m_s2_sqrt_hz: 1e-4,
        };
        let q = noise.q();
        let gq = |g: &InputJacobian| g * q * g.transpose();
        let textbook = (d.phi * gq(&j0.g) * d.phi.transpose()
            + d.half * gq(&jm.g) * d.half.transpose() * 4.0
            + gq(&j1.g))
            * (d.h / 6.0);
        let factored = d.process_noise(&j0, &jm, &j1, &noise.roots());
        let scale = textbook.amax();
        assert!(scale > 0.0);
        assert!(
            (factored - textbook).amax() <= 1e-14 * scale,
            "{}",
            (factored - textbook).amax() / scale
        );
    }
}

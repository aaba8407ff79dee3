//! Fine alignment over both parks (docs/robust-alignment.md): the error model of method.md §5
//! run from the first sample of the initial park to the last sample of the log, constrained
//! by *zero position change while parked*, solved for the unknowns `u = (ε, δΘ₀)` by
//! generalised least squares with the sensor noise as process noise.
//!
//! Why: a gyrocompass on window means reads any attitude change inside the park (settling
//! while passengers leave, rocking in the wind, a jolt at the cargo door) as Earth rate or
//! gravity. Here the SINS carries the attitude through the park with the gyros, so every
//! motion the gyros measure is compensated, and the information about tilt and heading comes
//! from what a real stop guarantees: the IMU does not travel. A rocking IMU on a 3 m lever
//! arm moves by millimetres; that is the measurement noise `σ_p`.
//!
//! The model, with `x = (δφ, δλ, δv_N, δv_E, δψ, δθ, δγ)` as in §5 and `u = (ε, δΘ₀)`, `δΘ₀`
//! the error of the start attitude the SINS was given:
//!
//!   x_k = X_k u + w_k,  X_0 = [0 | E_Θ],  X_{k+1} = Φ_k X_k + [Γ_k | 0]   (§6, RK4 at 1 s)
//!   w_{k+1} = Φ_k w_k + noise,  Cov = Q_d (ARW, VRW; §9.3)
//!   z_k = H_k (x_r,k − c) + v_k,  c = x_r at the park's first node,  Cov v = σ_p² I
//!
//! where z_k is the SINS position at node k minus its position at the park's first node, in
//! metres (H = diag(M + h, (N + h) cos φ)). The true position is the same at both instants,
//! so z is pure navigation error. In the initial park c = 0 (the position is given).
//!
//! Solution (de Jong's augmented Kalman filter): one filter on w — gains from Q_d and σ_p
//! only — applied to the data and to each column of H X; its innovations satisfy
//! `ν^y = E^u u + ν`, ν white with covariance S_k, so `û = (Σ Eᵀ S⁻¹ E)⁻¹ Σ Eᵀ S⁻¹ ν^y`
//! (no prior on u: diffuse, exact least squares), `Cov û = (Σ Eᵀ S⁻¹ E)⁻¹`, and the final
//! error state `x̂_N = X_N û + m^y_N − M^u_N û` with covariance
//! `P_N + (X_N − M^u_N) Cov û (X_N − M^u_N)ᵀ`. The weighted residual
//! `Σ ν^yᵀ S⁻¹ ν^y − ûᵀ (Σ Eᵀ S⁻¹ ν^y)` is χ² with (measurements − 8) degrees of freedom when
//! the park really was a park: the consistency check. Its targeted companion compares the two
//! halves of each park: the whitened innovations `L⁻¹(ν^y − E^u û)` summed over each half
//! (`HalvesCheck`, χ² with 2 degrees of freedom) — a level shift half-way through a park.
//!
//! Noise-free, w ≡ 0 and the data are exactly H X u: û is exact whatever the weights, so the
//! Gauss–Newton fixed point of §9.1 is the truth.

use super::earth::Earth;
use super::equations::{HEADING, LAT, LON, State};
use super::error_model::{InputJacobian, Jacobians, jacobians};
use super::inputs::Inputs;
use super::transition::{DiscreteStep, NoiseDensities, euler_discrete, rk4_discrete};
use super::units::{DEG_PER_H, MICRO_G};
use nalgebra::{SMatrix, SVector};

/// u = (Δω_X, Δω_Y, Δω_Z, Δa_X, Δa_Z, δψ₀, δθ₀, δγ₀), SI.
pub type Unknowns = SVector<f64, 8>;
/// Cov u.
pub type Matrix8 = SMatrix<f64, 8, 8>;
/// Error state with the park clone: x (7) and c (2).
type P9 = SMatrix<f64, 9, 9>;
/// Sensitivity of the augmented state to u.
type X9 = SMatrix<f64, 9, 8>;
/// Filter estimates for the data (column 0) and each regressor column (1..=8).
type M9 = SMatrix<f64, 9, 9>;
/// H: the two position rows of the augmented state, in metres.
type H29 = SMatrix<f64, 2, 9>;

const CLONE: usize = 7;

/// Scales of u for a well-conditioned solve: 0.01 °/h, 10 µg (method.md §7) and 10 µrad.
fn unknown_scales() -> Unknowns {
    let g = 0.01 * DEG_PER_H;
    let a = 10.0 * MICRO_G;
    let t = 1e-5;
    Unknowns::from([g, g, g, a, a, t, t, t])
}

/// How the filter discretises and where the aircraft stands.
#[derive(Clone, Copy, Debug)]
pub struct ParkFilterConfig {
    /// First and last sample of the initial and the final park.
    pub parks: [(usize, usize); 2],
    /// Samples per RK4 step (even; 1 means Euler at every sample).
    pub step_samples: usize,
    /// A position measurement every this many samples inside a park.
    pub measure_every: usize,
    /// 1σ of the IMU's true displacement while parked [m] (lever-arm rocking, settling).
    pub sigma_position_m: f64,
    pub noise: NoiseDensities,
}

/// What the filter found.
#[derive(Clone, Copy, Debug)]
pub struct ParkSolution {
    /// The step û = (δε, δΘ₀) about the pass's linearisation.
    pub u: Unknowns,
    pub cov_u: Matrix8,
    /// x̂ at the last sample and its covariance.
    pub x_final: SVector<f64, 7>,
    pub cov_x_final: SMatrix<f64, 7, 7>,
    /// X at the last sample (7×8): ∂x_N/∂u.
    pub sensitivity: SMatrix<f64, 7, 8>,
    /// Weighted residual sum of squares and its degrees of freedom, per park.
    pub chi2: [f64; 2],
    pub dof: [usize; 2],
    /// Whether each park's two halves agree (docs/robust-alignment.md §9.6).
    pub halves: [HalvesCheck; 2],
}

/// One-sided 0.1 % point of χ² with 2 degrees of freedom (−2 ln 0.001).
pub const HALVES_CHI2_BOUND: f64 = 13.815510557964274;

/// The two halves of one park compared: each half's whitened zero-displacement innovations at
/// û, summed and divided by √(their count) — N(0, 1) per axis (north, east) when the park is
/// consistent — and `χ² = |z₂ − z₁|² / 2`, χ² with 2 degrees of freedom (conservative: the
/// fit of û only lowers it).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalvesCheck {
    /// Per half (first, second): north and east.
    pub z: [[f64; 2]; 2],
    pub chi2: f64,
}

impl HalvesCheck {
    pub fn agrees(&self) -> bool {
        self.chi2 <= HALVES_CHI2_BOUND
    }
}

/// Per park and half: Σ L⁻¹ν^y, Σ L⁻¹E^u (S = L Lᵀ) and the number of measurements.
#[derive(Clone, Copy, Debug, Default)]
struct HalfSums {
    y: SVector<f64, 2>,
    u: SMatrix<f64, 2, 8>,
    n: usize,
}

/// Why the solve failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ParkFilterError {
    /// The parks do not determine u (information matrix not positive definite).
    Unobservable,
}

/// Runs alongside the SINS: feed it every sample with [`ParkFilter::observe`].
pub struct ParkFilter<'e, E: Earth> {
    earth: &'e E,
    cfg: ParkFilterConfig,
    tau: f64,
    start: usize,
    last: usize,
    /// Samples from which the tail is integrated by Euler at τ.
    euler_from: usize,
    q: SMatrix<f64, 6, 6>,
    q_roots: SVector<f64, 6>,
    p: P9,
    xu: X9,
    m: M9,
    info: Matrix8,
    rhs: Unknowns,
    yy: [f64; 2],
    info_by_park: [Matrix8; 2],
    rhs_by_park: [Unknowns; 2],
    count: [usize; 2],
    halves: [[HalfSums; 2]; 2],
    /// Which park the clone belongs to, its sample and the SINS position there [rad].
    clone: Option<(usize, usize, [f64; 2])>,
    pending: Vec<Jacobians>,
    /// The sample the filter's state refers to.
    at: usize,
    /// Bridged gaps: `(first sample, count, interpolation error bound gyro/accel)`.
    bridged: Vec<(usize, usize, [f64; 2])>,
}

impl<'e, E: Earth> ParkFilter<'e, E> {
    /// Starts at sample `start` (the SINS's first sample, the initial park's first) with the
    /// start attitude's error as the unknowns δΘ₀; the last sample is `last`.
    pub fn new(earth: &'e E, cfg: ParkFilterConfig, tau: f64, start: usize, last: usize) -> Self {
        let step = if cfg.step_samples <= 1 {
            1
        } else {
            2 * (cfg.step_samples / 2)
        };
        let cfg = ParkFilterConfig {
            step_samples: step,
            measure_every: cfg.measure_every.max(1),
            ..cfg
        };
        let mut xu = X9::zeros();
        for i in 0..3 {
            xu[(HEADING + i, 5 + i)] = 1.0;
        }
        Self {
            earth,
            euler_from: start + (last - start) / step * step,
            cfg,
            tau,
            start,
            last,
            q: cfg.noise.q(),
            q_roots: cfg.noise.roots(),
            p: P9::zeros(),
            xu,
            m: M9::zeros(),
            info: Matrix8::zeros(),
            rhs: Unknowns::zeros(),
            yy: [0.0; 2],
            info_by_park: [Matrix8::zeros(); 2],
            rhs_by_park: [Unknowns::zeros(); 2],
            count: [0; 2],
            halves: Default::default(),
            clone: None,
            pending: Vec::with_capacity(3),
            at: start,
            bridged: Vec::new(),
        }
    }

    /// Interpolated samples carry an unknown error up to their bound: over a bridge of
    /// duration T it acts as a constant rate error e, `Δx = G e T`, added as process noise
    /// `G diag(bound²) Gᵀ T²` in the step that covers it.
    pub fn with_bridged_gaps(mut self, gaps: &[(usize, usize, [f64; 2])]) -> Self {
        self.bridged = gaps.to_vec();
        self
    }

    fn bridge_noise(&self, g: &InputJacobian, samples: usize) -> SMatrix<f64, 7, 7> {
        let mut q = SMatrix::<f64, 7, 7>::zeros();
        let (a, b) = (self.at, self.at + samples);
        for &(first, count, bound) in &self.bridged {
            let overlap = (first + count).min(b).saturating_sub(first.max(a));
            if overlap == 0 {
                continue;
            }
            let t = overlap as f64 * self.tau;
            let d = SVector::<f64, 6>::from_fn(|i, _| bound[i / 3].powi(2));
            q += g * SMatrix::<f64, 6, 6>::from_diagonal(&d) * g.transpose() * (t * t);
        }
        q
    }

    /// Feeds sample `k` (in order, from `start` to `last`) with the SINS state and inputs.
    pub fn observe(&mut self, k: usize, x: &State<f64>, inputs: &Inputs) {
        let step = self.cfg.step_samples;
        let rk4 = step > 1;
        let half = (step / 2).max(1);
        let mut here = None;
        if rk4 && k <= self.euler_from && (k - self.start) % half == 0 {
            let j = jacobians(self.earth, x, inputs);
            here = Some(j);
            self.pending.push(j);
            if self.pending.len() == 3 {
                let (j0, jm, j1) = (self.pending[0], self.pending[1], self.pending[2]);
                let d = rk4_discrete(&j0, &jm, &j1, self.tau * step as f64);
                let qd = d.process_noise(&j0, &jm, &j1, &self.q_roots)
                    + d.phi * self.bridge_noise(&jm.g, step) * d.phi.transpose();
                self.propagate(&d, &qd, step);
                self.pending.clear();
                self.pending.push(j1);
            }
        }
        if self.at == k {
            self.measure_or_clone(k, x, inputs);
        }
        let tail = !rk4 || k >= self.euler_from;
        if tail && k < self.last {
            let j = here.unwrap_or_else(|| jacobians(self.earth, x, inputs));
            let d = euler_discrete(&j, self.tau);
            let qd = j.g * self.q * j.g.transpose() * self.tau + self.bridge_noise(&j.g, 1);
            self.propagate(&d, &qd, 1);
        }
    }

    /// Advances P, X and the filter estimates over one discrete step of `samples` samples.
    /// The augmented transition is `diag(Φ, I₂)` (the clone does not move), so only the
    /// error-state rows change: `P₇₇ ← Φ P₇₇ Φᵀ + Q`, `P₇c ← Φ P₇c`, and the first seven rows
    /// of X and M — a tenth of the work of the full 9×9 products.
    fn propagate(&mut self, d: &DiscreteStep, qd: &SMatrix<f64, 7, 7>, samples: usize) {
        let phi = &d.phi;
        let p77 = phi * self.p.fixed_view::<7, 7>(0, 0) * phi.transpose() + qd;
        let p7c = phi * self.p.fixed_view::<7, 2>(0, CLONE);
        self.p
            .fixed_view_mut::<7, 7>(0, 0)
            .copy_from(&((p77 + p77.transpose()) * 0.5));
        self.p.fixed_view_mut::<7, 2>(0, CLONE).copy_from(&p7c);
        self.p
            .fixed_view_mut::<2, 7>(CLONE, 0)
            .copy_from(&p7c.transpose());
        let xu7 = phi * self.xu.fixed_view::<7, 8>(0, 0);
        self.xu.fixed_view_mut::<7, 8>(0, 0).copy_from(&xu7);
        let mut g = self.xu.fixed_view_mut::<7, 5>(0, 0);
        g += d.gamma;
        let m7 = phi * self.m.fixed_view::<7, 9>(0, 0);
        self.m.fixed_view_mut::<7, 9>(0, 0).copy_from(&m7);
        self.at += samples;
    }

    fn park_of(&self, k: usize) -> Option<usize> {
        self.cfg
            .parks
            .iter()
            .position(|&(a, b)| k >= a && k <= b.min(self.last))
    }

    fn measure_or_clone(&mut self, k: usize, x: &State<f64>, inputs: &Inputs) {
        let Some(park) = self.park_of(k) else {
            return;
        };
        match self.clone {
            Some((p, at, pos)) if p == park => {
                let due = (k - at) % self.cfg.measure_every == 0 || k == self.last;
                if due {
                    let (a, b) = self.cfg.parks[park];
                    let half = usize::from(2 * k >= a + b.min(self.last));
                    self.measure(park, half, x, inputs.vertical.alt_m, pos);
                }
            }
            _ => self.clone_position(park, k, x),
        }
    }

    /// c ← x_r: the park's reference position enters the state (stochastic cloning).
    fn clone_position(&mut self, park: usize, k: usize, x: &State<f64>) {
        for (c, r) in [(CLONE, LAT), (CLONE + 1, LON)] {
            for j in 0..9 {
                self.p[(c, j)] = self.p[(r, j)];
            }
            for j in 0..9 {
                self.p[(j, c)] = self.p[(j, r)];
            }
            self.p[(c, c)] = self.p[(r, r)];
            for j in 0..8 {
                self.xu[(c, j)] = self.xu[(r, j)];
            }
            for j in 0..9 {
                self.m[(c, j)] = self.m[(r, j)];
            }
        }
        self.p[(CLONE, CLONE + 1)] = self.p[(LAT, LON)];
        self.p[(CLONE + 1, CLONE)] = self.p[(LON, LAT)];
        self.clone = Some((park, k, [x[LAT], x[LON]]));
    }

    /// One zero-displacement measurement: Kalman update of the filter and GLS accumulation.
    fn measure(
        &mut self,
        park: usize,
        half: usize,
        x: &State<f64>,
        alt_m: f64,
        reference: [f64; 2],
    ) {
        let radii = self.earth.radii(x[LAT].sin(), alt_m);
        let scale = [radii.north_m, radii.east_m * x[LAT].cos()];
        let mut h = H29::zeros();
        h[(0, LAT)] = scale[0];
        h[(0, CLONE)] = -scale[0];
        h[(1, LON)] = scale[1];
        h[(1, CLONE + 1)] = -scale[1];
        let z = nalgebra::Vector2::new(
            scale[0] * (x[LAT] - reference[0]),
            scale[1] * (x[LON] - reference[1]),
        );
        let hx = h * self.xu;
        let mut data = SMatrix::<f64, 2, 9>::zeros();
        data.set_column(0, &z);
        data.fixed_view_mut::<2, 8>(0, 1).copy_from(&hx);
        let nu = data - h * self.m;
        let r = self.cfg.sigma_position_m.powi(2);
        let s = h * self.p * h.transpose() + SMatrix::<f64, 2, 2>::identity() * r;
        let Some(s_inv) = s.try_inverse() else {
            return;
        };
        let k_gain = self.p * h.transpose() * s_inv;
        self.m += k_gain * nu;
        let i_kh = P9::identity() - k_gain * h;
        self.p = i_kh * self.p * i_kh.transpose() + k_gain * k_gain.transpose() * r;
        self.p = (self.p + self.p.transpose()) * 0.5;

        let d = SMatrix::<f64, 8, 8>::from_diagonal(&unknown_scales());
        let e_y = nu.column(0).into_owned();
        let e_u = nu.fixed_view::<2, 8>(0, 1) * d;
        let info = e_u.transpose() * s_inv * e_u;
        let rhs = e_u.transpose() * s_inv * e_y;
        self.info += info;
        self.rhs += rhs;
        self.info_by_park[park] += info;
        self.rhs_by_park[park] += rhs;
        self.yy[park] += (e_y.transpose() * s_inv * e_y)[(0, 0)];
        self.count[park] += 2;
        if let Some(l_inv) = s.cholesky().and_then(|c| c.l().try_inverse()) {
            let sums = &mut self.halves[park][half];
            sums.y += l_inv * e_y;
            sums.u += l_inv * e_u;
            sums.n += 1;
        }
    }

    /// The solution after the last sample.
    pub fn solve(&self) -> Result<ParkSolution, ParkFilterError> {
        let d = Matrix8::from_diagonal(&unknown_scales());
        let chol = self.info.cholesky().ok_or(ParkFilterError::Unobservable)?;
        let u_scaled = chol.solve(&self.rhs);
        let cov_scaled = chol.inverse();
        let u = d * u_scaled;
        let cov_u = d * cov_scaled * d;
        let xn = self.xu.fixed_view::<7, 8>(0, 0).into_owned();
        let mn = self.m.fixed_view::<7, 8>(0, 1).into_owned();
        let my = self.m.fixed_view::<7, 1>(0, 0).into_owned();
        let x_final = xn * u + my - mn * u;
        let lever = xn - mn;
        let cov_x_final =
            self.p.fixed_view::<7, 7>(0, 0).into_owned() + lever * cov_u * lever.transpose();
        // Each park's weighted residual at the joint solution (the χ² of its own data).
        let chi2 = std::array::from_fn(|p| {
            let ui = &u_scaled;
            (self.yy[p] - 2.0 * ui.dot(&self.rhs_by_park[p])
                + (ui.transpose() * self.info_by_park[p] * ui)[(0, 0)])
                .max(0.0)
        });
        let dof = self.count;
        let halves = self.halves.map(|park| {
            let z = park.map(|h| {
                let s = (h.y - h.u * u_scaled) / (h.n.max(1) as f64).sqrt();
                [s[0], s[1]]
            });
            let chi2 = ((z[1][0] - z[0][0]).powi(2) + (z[1][1] - z[0][1]).powi(2)) / 2.0;
            HalvesCheck { z, chi2 }
        });
        Ok(ParkSolution {
            u,
            cov_u,
            x_final,
            cov_x_final: (cov_x_final + cov_x_final.transpose()) * 0.5,
            sensitivity: xn,
            chi2,
            dof,
            halves,
        })
    }
}

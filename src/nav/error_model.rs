//! The linearised error model (method.md §5): `x' = A(t) x + B(t) ε` for the reduced error
//! state `x = (δφ, δλ, δv_N, δv_E, δψ, δθ, δγ)` and the unknowns
//! `ε = (Δω_X, Δω_Y, Δω_Z, Δa_X, Δa_Z)`.
//!
//! A and B are the exact derivatives of the *same* `f` the SINS integrates
//! ([`super::equations::rates`]), taken by forward-mode dual numbers at the SINS state and the
//! (compensated) measured outputs. `G` is the full 7×6 input Jacobian (all six sensors), which
//! drives the noise covariance.

use super::dual::Dual;
use super::earth::Earth;
use super::equations::{self, N_STATES, State, Vertical};
use super::inputs::Inputs;
use super::scalar::Scalar;
use nalgebra::SMatrix;

/// A (7×7): ∂f/∂x.
pub type StateJacobian = SMatrix<f64, 7, 7>;
/// B (7×5): ∂f/∂ε.
pub type BiasJacobian = SMatrix<f64, 7, 5>;
/// G (7×6): ∂f/∂(ω_X, ω_Y, ω_Z, a_X, a_Y, a_Z).
pub type InputJacobian = SMatrix<f64, 7, 6>;

/// Columns of G that form B: the three gyros and accelerometers X and Z.
pub const BIAS_COLUMNS: [usize; 5] = [0, 1, 2, 3, 5];

/// A and G at one point.
#[derive(Clone, Copy, Debug)]
pub struct Jacobians {
    pub a: StateJacobian,
    pub g: InputJacobian,
}

impl Jacobians {
    pub fn b(&self) -> BiasJacobian {
        BiasJacobian::from_fn(|i, j| self.g[(i, BIAS_COLUMNS[j])])
    }
}

/// Exact A and G of `f` at state `x` and inputs `inputs`.
pub fn jacobians<E: Earth>(earth: &E, x: &State<f64>, inputs: &Inputs) -> Jacobians {
    type D = Dual<13>;
    let xd: [D; N_STATES] = std::array::from_fn(|i| D::variable(x[i], i));
    let g = inputs.gyro_rad_s;
    let a = inputs.accel_m_s2;
    let gd: [D; 3] = std::array::from_fn(|i| D::variable(g[i], 7 + i));
    let ad: [D; 3] = std::array::from_fn(|i| D::variable(a[i], 10 + i));
    let vertical = Vertical {
        alt_m: D::constant(inputs.vertical.alt_m),
        v_up_m_s: D::constant(inputs.vertical.v_up_m_s),
    };
    let f = equations::rates(earth, &xd, &vertical, &gd, &ad);
    Jacobians {
        a: StateJacobian::from_fn(|i, j| f[i].d[j]),
        g: InputJacobian::from_fn(|i, j| f[i].d[7 + j]),
    }
}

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

/// Where G can be non-zero (method.md §3): the gyros drive only the attitude rows
/// (ψ, θ, γ) and the accelerometers only the horizontal velocity rows; no sensor enters the
/// position rates directly. The process noise is formed over these blocks alone.
pub const ATTITUDE_ROWS: std::ops::Range<usize> = 4..7;
pub const VELOCITY_ROWS: std::ops::Range<usize> = 2..4;
pub const GYRO_COLUMNS: std::ops::Range<usize> = 0..3;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nav::earth::EarthModel;
    use crate::nav::equations::Vertical;

    /// G is exactly zero outside [`ATTITUDE_ROWS`] × gyros and [`VELOCITY_ROWS`] ×
    /// accelerometers, on both Earth models, parked and in a banked climbing turn — what
    /// [`crate::nav::transition::DiscreteStep::process_noise`] relies on.
    #[test]
    fn the_input_jacobian_is_zero_outside_its_two_blocks() {
        let states: [State<f64>; 3] = [
            [0.87, 0.54, 0.0, 0.0, 1.2, 0.01, -0.02],
            [-0.6, 3.1, 180.0, -95.0, -2.9, 0.12, 0.4],
            [1.35, -1.0, -20.0, 240.0, 0.3, -0.05, -0.43],
        ];
        let inputs = Inputs {
            gyro_rad_s: [1e-4, -2e-3, 5e-2],
            accel_m_s2: [0.3, -1.1, 9.9],
            vertical: Vertical {
                alt_m: 10_500.0,
                v_up_m_s: 7.5,
            },
        };
        for earth in [EarthModel::Sphere, EarthModel::Wgs84] {
            for x in &states {
                let g = jacobians(&earth, x, &inputs).g;
                for r in 0..7 {
                    for c in 0..6 {
                        let rows = if GYRO_COLUMNS.contains(&c) {
                            ATTITUDE_ROWS
                        } else {
                            VELOCITY_ROWS
                        };
                        if !rows.contains(&r) {
                            assert_eq!(g[(r, c)], 0.0, "G[{r}][{c}] at {x:?}");
                        }
                    }
                }
                // Both blocks are really there (the test is not passing on a zero G).
                assert!(g.fixed_view::<3, 3>(4, 0).amax() > 0.0);
                assert!(g.fixed_view::<2, 3>(2, 3).amax() > 0.0);
            }
        }
    }
}

//! Forward-mode automatic differentiation: a dual number carrying N partial derivatives.
//! Evaluating the *same* generic equations on duals gives their exact Jacobians
//! (method.md §4, §5) — no hand derivation to drift out of step with the code.

use super::scalar::Scalar;
use std::ops::{Add, Div, Mul, Neg, Sub};

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    pub v: f64,
    pub d: [f64; N],
}

// Every operation is `#[inline(always)]`: the duals are 13 wide, and one of them left as a
// call (it happened to `constant` and `sin_cos` when an unrelated module changed the
// crate's code-generation units) makes every Jacobian pass its operands through memory — a
// `paper` calibrate, a Jacobian per sample, took 1.7× as long.
impl<const N: usize> Dual<N> {
    /// The `i`-th independent variable with value `v`.
    #[inline(always)]
    pub fn variable(v: f64, i: usize) -> Self {
        let mut d = [0.0; N];
        d[i] = 1.0;
        Self { v, d }
    }

    #[inline(always)]
    fn chain(self, v: f64, dv: f64) -> Self {
        let mut d = self.d;
        for x in d.iter_mut() {
            *x *= dv;
        }
        Self { v, d }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        let mut d = self.d;
        for (x, y) in d.iter_mut().zip(o.d) {
            *x += y;
        }
        Self { v: self.v + o.v, d }
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        let mut d = self.d;
        for (x, y) in d.iter_mut().zip(o.d) {
            *x -= y;
        }
        Self { v: self.v - o.v, d }
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        let mut d = [0.0; N];
        for (i, x) in d.iter_mut().enumerate() {
            *x = self.d[i] * o.v + self.v * o.d[i];
        }
        Self { v: self.v * o.v, d }
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        let inv = 1.0 / o.v;
        let q = self.v * inv;
        let mut d = [0.0; N];
        for (i, x) in d.iter_mut().enumerate() {
            *x = (self.d[i] - q * o.d[i]) * inv;
        }
        Self { v: q, d }
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self {
            v: -self.v,
            d: self.d.map(|x| -x),
        }
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, o: f64) -> Self {
        Self {
            v: self.v + o,
            d: self.d,
        }
    }
}

impl<const N: usize> Sub<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, o: f64) -> Self {
        Self {
            v: self.v - o,
            d: self.d,
        }
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, o: f64) -> Self {
        Self {
            v: self.v * o,
            d: self.d.map(|x| x * o),
        }
    }
}

impl<const N: usize> Div<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, o: f64) -> Self {
        Self {
            v: self.v / o,
            d: self.d.map(|x| x / o),
        }
    }
}

impl<const N: usize> Scalar for Dual<N> {
    #[inline(always)]
    fn constant(x: f64) -> Self {
        Self { v: x, d: [0.0; N] }
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self.v
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, 0.5 / r)
    }
    #[inline(always)]
    fn asin(self) -> Self {
        self.chain(self.v.asin(), 1.0 / (1.0 - self.v * self.v).sqrt())
    }
    #[inline(always)]
    fn atan2(self, x: Self) -> Self {
        // d atan2(y, x) = (x dy − y dx)/(x² + y²)
        let (y, xv) = (self.v, x.v);
        let r2 = y * y + xv * xv;
        let mut d = [0.0; N];
        for (i, o) in d.iter_mut().enumerate() {
            *o = (xv * self.d[i] - y * x.d[i]) / r2;
        }
        Self { v: y.atan2(xv), d }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_of_a_composite_function_match_the_analytic_ones() {
        // f(x, y) = atan2(sin x · y, sqrt(x)) + asin(y/3)
        let (x0, y0) = (0.7, 1.3);
        let x = Dual::<2>::variable(x0, 0);
        let y = Dual::<2>::variable(y0, 1);
        let f = (x.sin_cos().0 * y).atan2(x.sqrt()) + (y / 3.0).asin();
        let num = |x: f64, y: f64| (x.sin() * y).atan2(x.sqrt()) + (y / 3.0).asin();
        let h = 1e-6;
        let dx = (num(x0 + h, y0) - num(x0 - h, y0)) / (2.0 * h);
        let dy = (num(x0, y0 + h) - num(x0, y0 - h)) / (2.0 * h);
        assert!((f.v - num(x0, y0)).abs() < 1e-15);
        assert!((f.d[0] - dx).abs() < 1e-9);
        assert!((f.d[1] - dy).abs() < 1e-9);
    }
}

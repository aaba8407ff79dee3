//! Frames as types (after helsing-ai/sguaba, kept light): a vector carries its frame in its
//! type, and a rotation says which frame it maps from and to, so a body-frame vector cannot be
//! added to a navigation-frame vector, nor rotated by the wrong matrix, by accident.
//!
//! Navigation frame n: axes N (north), H (up), E (east). Body frame b: X forward, Y up
//! (normal), Z right wing. Both right-handed (method.md §2).

use nalgebra::{Matrix3, Vector3};
use std::marker::PhantomData;
use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// A coordinate frame marker.
pub trait Frame: Copy + Clone + std::fmt::Debug + 'static {
    const NAME: &'static str;
}

/// Local geographic frame, axes (N, H, E).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Nav;
/// Body frame, axes (X forward, Y up, Z right).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Body;

impl Frame for Nav {
    const NAME: &'static str = "nav (N, H, E)";
}
impl Frame for Body {
    const NAME: &'static str = "body (X, Y, Z)";
}

/// A 3-vector resolved in frame `F`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vector<F: Frame> {
    v: Vector3<f64>,
    frame: PhantomData<F>,
}

impl<F: Frame> Vector<F> {
    pub const fn from_array(a: [f64; 3]) -> Self {
        Self {
            v: Vector3::new(a[0], a[1], a[2]),
            frame: PhantomData,
        }
    }
    pub fn from_raw(v: Vector3<f64>) -> Self {
        Self {
            v,
            frame: PhantomData,
        }
    }
    pub fn zeros() -> Self {
        Self::from_array([0.0; 3])
    }
    pub fn raw(&self) -> &Vector3<f64> {
        &self.v
    }
    pub fn to_array(&self) -> [f64; 3] {
        [self.v[0], self.v[1], self.v[2]]
    }
    pub fn dot(&self, other: &Self) -> f64 {
        self.v.dot(&other.v)
    }
    pub fn cross(&self, other: &Self) -> Self {
        Self::from_raw(self.v.cross(&other.v))
    }
    pub fn norm(&self) -> f64 {
        self.v.norm()
    }
    pub fn normalize(&self) -> Self {
        Self::from_raw(self.v.normalize())
    }
}

impl Vector<Nav> {
    pub const fn nav(n: f64, h: f64, e: f64) -> Self {
        Self::from_array([n, h, e])
    }
    pub fn n(&self) -> f64 {
        self.v[0]
    }
    pub fn h(&self) -> f64 {
        self.v[1]
    }
    pub fn e(&self) -> f64 {
        self.v[2]
    }
}

impl Vector<Body> {
    pub const fn body(x: f64, y: f64, z: f64) -> Self {
        Self::from_array([x, y, z])
    }
    pub fn x(&self) -> f64 {
        self.v[0]
    }
    pub fn y(&self) -> f64 {
        self.v[1]
    }
    pub fn z(&self) -> f64 {
        self.v[2]
    }
}

impl<F: Frame> Add for Vector<F> {
    type Output = Self;
    fn add(self, o: Self) -> Self {
        Self::from_raw(self.v + o.v)
    }
}
impl<F: Frame> AddAssign for Vector<F> {
    fn add_assign(&mut self, o: Self) {
        self.v += o.v;
    }
}
impl<F: Frame> SubAssign for Vector<F> {
    fn sub_assign(&mut self, o: Self) {
        self.v -= o.v;
    }
}
impl<F: Frame> Sub for Vector<F> {
    type Output = Self;
    fn sub(self, o: Self) -> Self {
        Self::from_raw(self.v - o.v)
    }
}
impl<F: Frame> Neg for Vector<F> {
    type Output = Self;
    fn neg(self) -> Self {
        Self::from_raw(-self.v)
    }
}
impl<F: Frame> Mul<f64> for Vector<F> {
    type Output = Self;
    fn mul(self, k: f64) -> Self {
        Self::from_raw(self.v * k)
    }
}

/// A direction cosine matrix mapping coordinates in `From` to coordinates in `To`:
/// `x_to = C · x_from`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rotation<From: Frame, To: Frame> {
    m: Matrix3<f64>,
    frames: PhantomData<(From, To)>,
}

impl<From: Frame, To: Frame> Rotation<From, To> {
    /// Wraps a matrix the caller knows to be orthonormal and to map `From` to `To`.
    pub fn from_matrix_unchecked(m: Matrix3<f64>) -> Self {
        Self {
            m,
            frames: PhantomData,
        }
    }
    pub fn matrix(&self) -> &Matrix3<f64> {
        &self.m
    }
    /// The inverse rotation, `To → From`.
    pub fn transpose(&self) -> Rotation<To, From> {
        Rotation::from_matrix_unchecked(self.m.transpose())
    }
}

impl<From: Frame, To: Frame> Mul<Vector<From>> for Rotation<From, To> {
    type Output = Vector<To>;
    fn mul(self, x: Vector<From>) -> Vector<To> {
        Vector::from_raw(self.m * x.v)
    }
}

impl<A: Frame, B: Frame, C: Frame> Mul<Rotation<A, B>> for Rotation<B, C> {
    type Output = Rotation<A, C>;
    fn mul(self, r: Rotation<A, B>) -> Rotation<A, C> {
        Rotation::from_matrix_unchecked(self.m * r.m)
    }
}

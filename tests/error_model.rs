//! The error model's Jacobians (method.md §5): exact against complex-step derivatives, against
//! central differences, against the independent golden values, and the physics of A at rest.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use recal::nav::attitude::Euler;
use recal::nav::earth::{EARTH_RATE_RAD_S, Earth, EarthModel};
use recal::nav::equations::{self, State, Vertical};
use recal::nav::error_model::{BIAS_COLUMNS, jacobians};
use recal::nav::frames::{Nav, Vector};
use recal::nav::inputs::Inputs;
use recal::nav::scalar::Scalar;
use std::ops::{Add, Div, Mul, Neg, Sub};

/// A complex number for complex-step differentiation: f(x + ih)/h has the derivative in its
/// imaginary part without cancellation, an exact derivative independent of the dual numbers.
#[derive(Clone, Copy, Debug)]
struct C {
    re: f64,
    im: f64,
}

impl Add for C {
    type Output = C;
    fn add(self, o: C) -> C {
        C {
            re: self.re + o.re,
            im: self.im + o.im,
        }
    }
}
impl Sub for C {
    type Output = C;
    fn sub(self, o: C) -> C {
        C {
            re: self.re - o.re,
            im: self.im - o.im,
        }
    }
}
impl Mul for C {
    type Output = C;
    fn mul(self, o: C) -> C {
        C {
            re: self.re * o.re - self.im * o.im,
            im: self.re * o.im + self.im * o.re,
        }
    }
}
impl Div for C {
    type Output = C;
    fn div(self, o: C) -> C {
        let d = o.re * o.re + o.im * o.im;
        C {
            re: (self.re * o.re + self.im * o.im) / d,
            im: (self.im * o.re - self.re * o.im) / d,
        }
    }
}
impl Neg for C {
    type Output = C;
    fn neg(self) -> C {
        C {
            re: -self.re,
            im: -self.im,
        }
    }
}
impl Add<f64> for C {
    type Output = C;
    fn add(self, o: f64) -> C {
        C {
            re: self.re + o,
            im: self.im,
        }
    }
}
impl Sub<f64> for C {
    type Output = C;
    fn sub(self, o: f64) -> C {
        C {
            re: self.re - o,
            im: self.im,
        }
    }
}
impl Mul<f64> for C {
    type Output = C;
    fn mul(self, o: f64) -> C {
        C {
            re: self.re * o,
            im: self.im * o,
        }
    }
}
impl Div<f64> for C {
    type Output = C;
    fn div(self, o: f64) -> C {
        C {
            re: self.re / o,
            im: self.im / o,
        }
    }
}
impl Scalar for C {
    fn constant(x: f64) -> C {
        C { re: x, im: 0.0 }
    }
    fn value(self) -> f64 {
        self.re
    }
    fn sin_cos(self) -> (C, C) {
        let (s, c) = self.re.sin_cos();
        let (sh, ch) = (self.im.sinh(), self.im.cosh());
        (
            C {
                re: s * ch,
                im: c * sh,
            },
            C {
                re: c * ch,
                im: -s * sh,
            },
        )
    }
    fn sqrt(self) -> C {
        // √(a + ib) = √a + ib/(2√a) + O(b²): exact for a complex step (b ≈ 1e-30).
        let r = self.re.sqrt();
        C {
            re: r,
            im: self.im / (2.0 * r),
        }
    }
    fn asin(self) -> C {
        C {
            re: self.re.asin(),
            im: self.im / (1.0 - self.re * self.re).sqrt(),
        }
    }
    fn atan2(self, x: C) -> C {
        let r2 = self.re * self.re + x.re * x.re;
        C {
            re: self.re.atan2(x.re),
            im: (x.re * self.im - self.re * x.im) / r2,
        }
    }
}

/// A moving, turning, climbing point with realistic inputs.
fn cruise_point() -> (State<f64>, Inputs) {
    let x = [0.83, 0.54, 180.0, -150.0, 2.1, 0.05, -0.3];
    let inputs = Inputs {
        gyro_rad_s: [1.2e-3, -0.02, 4e-3],
        accel_m_s2: [0.4, 9.6, -2.9],
        vertical: Vertical {
            alt_m: 9_500.0,
            v_up_m_s: -6.0,
        },
    };
    (x, inputs)
}

/// 13 inputs of f: the 7 states then the 6 sensor outputs.
fn f_of(earth: &EarthModel, v: &[f64; 13], h: (usize, f64)) -> [C; 7] {
    let c = |i: usize| C {
        re: v[i],
        im: if i == h.0 { h.1 } else { 0.0 },
    };
    let x: [C; 7] = std::array::from_fn(c);
    let g = [c(7), c(8), c(9)];
    let a = [c(10), c(11), c(12)];
    let vert = Vertical {
        alt_m: C::constant(9_500.0),
        v_up_m_s: C::constant(-6.0),
    };
    equations::rates(earth, &x, &vert, &g, &a)
}

fn packed(x: &State<f64>, i: &Inputs) -> [f64; 13] {
    let mut v = [0.0; 13];
    v[..7].copy_from_slice(x);
    v[7..10].copy_from_slice(&i.gyro_rad_s);
    v[10..].copy_from_slice(&i.accel_m_s2);
    v
}

/// Relative difference against the column's scale (so that structural zeros compare as zero).
fn rel(a: f64, b: f64, scale: f64) -> f64 {
    (a - b).abs() / scale.max(1e-300)
}

#[test]
fn the_jacobians_equal_complex_step_derivatives_of_f() {
    for earth in [EarthModel::Sphere, EarthModel::Wgs84] {
        let (x, inputs) = cruise_point();
        let j = jacobians(&earth, &x, &inputs);
        let v = packed(&x, &inputs);
        let h = 1e-30;
        let mut worst: f64 = 0.0;
        for col in 0..13 {
            let f = f_of(&earth, &v, (col, h));
            let exact: Vec<f64> = f.iter().map(|c| c.im / h).collect();
            for row in 0..7 {
                let got = if col < 7 {
                    j.a[(row, col)]
                } else {
                    j.g[(row, col - 7)]
                };
                let scale = exact
                    .iter()
                    .fold(0.0f64, |m, e| m.max(e.abs()))
                    .max(got.abs());
                worst = worst.max(rel(got, exact[row], scale.max(exact[row].abs())));
            }
        }
        eprintln!("{earth}: worst relative difference to complex step {worst:e}");
        assert!(worst < 1e-10, "{earth}: {worst}");
    }
}

#[test]
fn the_jacobians_match_central_differences_of_f() {
    let earth = EarthModel::Wgs84;
    let (x, inputs) = cruise_point();
    let j = jacobians(&earth, &x, &inputs);
    let v = packed(&x, &inputs);
    let steps = [
        1e-7, 1e-7, 1e-3, 1e-3, 1e-7, 1e-7, 1e-7, 1e-8, 1e-8, 1e-8, 1e-5, 1e-5, 1e-5,
    ];
    let mut worst: f64 = 0.0;
    for col in 0..13 {
        let eval = |d: f64| {
            let mut w = v;
            w[col] += d;
            f_of(&earth, &w, (99, 0.0)).map(|c| c.re)
        };
        let (p, m) = (eval(steps[col]), eval(-steps[col]));
        let scale = (0..7)
            .map(|r| {
                if col < 7 {
                    j.a[(r, col)]
                } else {
                    j.g[(r, col - 7)]
                }
                .abs()
            })
            .fold(0.0, f64::max);
        for row in 0..7 {
            let fd = (p[row] - m[row]) / (2.0 * steps[col]);
            let got = if col < 7 {
                j.a[(row, col)]
            } else {
                j.g[(row, col - 7)]
            };
            worst = worst.max(rel(got, fd, scale));
        }
    }
    eprintln!("worst relative difference to central differences {worst:e}");
    assert!(worst < 1e-4);
}

#[derive(serde::Deserialize)]
struct GoldenCase {
    state: std::collections::HashMap<String, f64>,
    gyro_rad_s: [f64; 3],
    accel_m_s2: [f64; 3],
    #[serde(rename = "jacobian_A_7x7")]
    jacobian_a: [[f64; 7]; 7],
    #[serde(rename = "jacobian_B_7x5")]
    jacobian_b: [[f64; 5]; 7],
}

#[derive(serde::Deserialize)]
struct Golden {
    cases: Vec<GoldenCase>,
}

#[test]
fn the_jacobians_agree_with_the_independent_golden_values() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/golden_navigation_equations.json"
    );
    let g: Golden = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let mut worst: f64 = 0.0;
    for c in &g.cases {
        let s = |k: &str| c.state[k];
        let x = [
            s("lat_rad"),
            s("lon_rad"),
            s("v_north_m_s"),
            s("v_east_m_s"),
            s("heading_rad"),
            s("pitch_rad"),
            s("roll_rad"),
        ];
        let inputs = Inputs {
            gyro_rad_s: c.gyro_rad_s,
            accel_m_s2: c.accel_m_s2,
            vertical: Vertical {
                alt_m: s("alt_m"),
                v_up_m_s: s("v_up_m_s"),
            },
        };
        let j = jacobians(&EarthModel::Sphere, &x, &inputs);
        let b = j.b();
        for row in 0..7 {
            let scale_a = c.jacobian_a[row].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            let scale_b = c.jacobian_b[row].iter().fold(0.0f64, |m, v| m.max(v.abs()));
            for col in 0..7 {
                worst = worst.max(rel(
                    j.a[(row, col)],
                    c.jacobian_a[row][col],
                    scale_a.max(c.jacobian_a[row][col].abs()),
                ));
            }
            for col in 0..5 {
                worst = worst.max(rel(
                    b[(row, col)],
                    c.jacobian_b[row][col],
                    scale_b.max(1e-300),
                ));
            }
        }
    }
    eprintln!("worst relative difference to the golden Jacobians {worst:e}");
    assert!(worst < 1e-10);
    assert_eq!(BIAS_COLUMNS, [0, 1, 2, 3, 5]);
}

#[test]
fn at_rest_the_eigenvalues_of_a_are_zero_earth_rate_and_foucault_split_schuler_all_imaginary() {
    let earth = EarthModel::Sphere;
    let lat = 50.345f64.to_radians();
    let alt = 130.0;
    let att = Euler::new(0.7, 0.01, -0.02);
    let a_nb = att.nav_to_body();
    let g = earth.gravity(lat.sin(), alt);
    let w_n = Vector::<Nav>::nav(
        EARTH_RATE_RAD_S * lat.cos(),
        EARTH_RATE_RAD_S * lat.sin(),
        0.0,
    );
    let inputs = Inputs {
        gyro_rad_s: (a_nb * w_n).to_array(),
        accel_m_s2: (a_nb * Vector::nav(0.0, g, 0.0)).to_array(),
        vertical: Vertical {
            alt_m: alt,
            v_up_m_s: 0.0,
        },
    };
    let x = [
        lat,
        0.5,
        0.0,
        0.0,
        att.heading_rad,
        att.pitch_rad,
        att.roll_rad,
    ];
    let a = jacobians(&earth, &x, &inputs).a;
    let mut ev: Vec<(f64, f64)> = a
        .complex_eigenvalues()
        .iter()
        .map(|c| (c.re, c.im.abs()))
        .collect();
    ev.sort_by(|p, q| p.1.total_cmp(&q.1));
    let omega = EARTH_RATE_RAD_S;
    let schuler = (g / (recal::nav::earth::SPHERE_RADIUS_M + alt)).sqrt();
    let foucault = omega * lat.sin();
    // The coupled Schuler–Foucault pair is √(ω_s² + Ω_z²) ± Ω_z, i.e. ω_s ± Ω sinφ to first
    // order (method.md §5: ≈ 16.2 Ω and 17.8 Ω at 50°); the refined form is within 1e-4 Ω.
    let centre = (schuler * schuler + foucault * foucault).sqrt();
    let expected = [
        0.0,
        omega,
        omega,
        centre - foucault,
        centre - foucault,
        centre + foucault,
        centre + foucault,
    ];
    eprintln!(
        "eigenvalues / Ω: {:?}",
        ev.iter()
            .map(|(r, i)| (r / omega, i / omega))
            .collect::<Vec<_>>()
    );
    for ((re, im), want) in ev.iter().zip(expected) {
        assert!(
            re.abs() < 1e-6 * omega,
            "real part {re:e}: unstable or damped mode"
        );
        assert!((im - want).abs() < 1e-3 * omega, "{im:e} vs {want:e}");
    }
    assert!((schuler - foucault) / omega > 16.0 && (schuler + foucault) / omega < 18.0);
}

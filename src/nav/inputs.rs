//! Sensor inputs for the integrator at sample points and half-way between them.
//!
//! `rate` samples are interpolated to the half step with the 4-point formula of method.md §3,
//! `(−y[k−1] + 9y[k] + 9y[k+1] − y[k+2])/16`. `increment` samples are turned into rates by
//! differentiating the cumulative integral with a cubic through four neighbouring points
//! (fourth-order at sample points, third-order at half steps), so one RK4 integrator serves
//! both kinds with the same accuracy; no coning or sculling algebra is needed because the
//! integrator works on the reconstructed rate signal itself. A bias correction is subtracted
//! on the fly (compensating by the a-priori set or by the estimator's current estimate).

use super::equations::Vertical;
use super::frames::{Body, Vector};
use super::samples::{SampleKind, Samples};
use crate::nav::count::to_usize;

/// A sensor correction subtracted from the raw outputs (method.md §1: compensation
/// subtracts the error).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Correction {
    pub gyro_rad_s: Vector<Body>,
    pub accel_m_s2: Vector<Body>,
}

impl Default for Correction {
    fn default() -> Self {
        Self {
            gyro_rad_s: Vector::zeros(),
            accel_m_s2: Vector::zeros(),
        }
    }
}

/// Inputs of the navigation equations at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inputs {
    pub gyro_rad_s: [f64; 3],
    pub accel_m_s2: [f64; 3],
    pub vertical: Vertical<f64>,
}

/// Interpolating view of a flight's samples with a correction applied.
pub struct InputSource<'a> {
    samples: &'a Samples,
    gyro_bias: [f64; 3],
    accel_bias: [f64; 3],
    v_up: std::borrow::Cow<'a, [f64]>,
    inv_tau: f64,
}

impl<'a> InputSource<'a> {
    /// The baro vertical speed is taken from the log when present, else from a smoothing
    /// derivative of the baro altitude over ±`smoothing_s` (method.md §3).
    pub fn new(samples: &'a Samples, correction: &Correction, smoothing_s: f64) -> Self {
        let v_up = match &samples.baro_vs_m_s {
            Some(vs) => std::borrow::Cow::Borrowed(vs.as_slice()),
            None => std::borrow::Cow::Owned(smoothed_derivative(
                &samples.baro_alt_m,
                samples.rate_hz,
                smoothing_s,
            )),
        };
        Self {
            samples,
            gyro_bias: correction.gyro_rad_s.to_array(),
            accel_bias: correction.accel_m_s2.to_array(),
            v_up,
            inv_tau: samples.rate_hz,
        }
    }

    /// The same samples under another correction, sharing this one's vertical speed (a
    /// calibrate's passes differ only in their correction: the baro derivative, a pass over
    /// every sample, is made once).
    pub fn with_correction(&self, correction: &Correction) -> InputSource<'_> {
        InputSource {
            samples: self.samples,
            gyro_bias: correction.gyro_rad_s.to_array(),
            accel_bias: correction.accel_m_s2.to_array(),
            v_up: std::borrow::Cow::Borrowed(&self.v_up),
            inv_tau: self.inv_tau,
        }
    }

    pub fn len(&self) -> usize {
        self.samples.len()
    }

    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The sample period τ [s].
    pub fn period_s(&self) -> f64 {
        1.0 / self.inv_tau
    }

    pub fn samples(&self) -> &Samples {
        self.samples
    }

    /// The sample rate [Hz].
    pub fn rate_hz(&self) -> f64 {
        self.inv_tau
    }

    /// The inputs `at_k` of sample `k` as the middle of an RK4 step over `k − 1 … k + 1`
    /// ([`super::sins::navigate`]).
    ///
    /// RK4 weighs its ends 1/6 and its middle 4/6 of the step, so over a run of double steps
    /// the samples would alternate in weight, τ·2/3 and τ·4/3 — and white noise would
    /// integrate 5 % larger than at single steps, where every sample weighs τ. Taking 1/32 of
    /// the fourth difference off each middle makes every weight τ again and changes a smooth
    /// signal by `τ⁴ y⁗/32` only. Increments need nothing: their rates at the samples
    /// (a stencil whose alternating sum is zero) already weigh every increment alike. The
    /// baro is left as it is.
    pub fn double_step_middle(&self, k: usize, at_k: &Inputs) -> Inputs {
        let s = self.samples;
        if s.kind == SampleKind::Increment || k < 2 || k + 2 >= s.len() {
            return *at_k;
        }
        let fourth = |y: &[[f64; 3]]| -> [f64; 3] {
            let y = &y[k - 2..k + 3];
            std::array::from_fn(|a| (y[0][a] + y[4][a]) - 4.0 * (y[1][a] + y[3][a]) + 6.0 * y[2][a])
        };
        const WEIGHT: f64 = 1.0 / 32.0;
        Inputs {
            gyro_rad_s: sub(at_k.gyro_rad_s, scale(&fourth(&s.gyro), WEIGHT)),
            accel_m_s2: sub(at_k.accel_m_s2, scale(&fourth(&s.accel), WEIGHT)),
            vertical: at_k.vertical,
        }
    }

    /// Inputs at sample `k`.
    pub fn at(&self, k: usize) -> Inputs {
        let s = self.samples;
        let (gyro, accel) = match s.kind {
            SampleKind::Rate => (s.gyro[k], s.accel[k]),
            SampleKind::Increment => (
                self.rate_from_increments(&s.gyro, k),
                self.rate_from_increments(&s.accel, k),
            ),
        };
        self.corrected(gyro, accel, s.baro_alt_m[k], self.v_up[k])
    }

    /// Inputs half-way between samples `k` and `k + 1`.
    pub fn midpoint(&self, k: usize) -> Inputs {
        let s = self.samples;
        // One stencil for all four signals (they share the sample grid).
        let Some((first, w)) = midpoint_stencil(k, s.len()) else {
            return self.midpoint_of_few(k);
        };
        let (gyro, accel) = match s.kind {
            SampleKind::Rate => (
                stencil_vec(&s.gyro, first, w),
                stencil_vec(&s.accel, first, w),
            ),
            SampleKind::Increment => self.midpoint_rates_from_increments(k),
        };
        let alt_m = stencil_scalar(&s.baro_alt_m, first, w);
        self.corrected(gyro, accel, alt_m, stencil_scalar(&self.v_up, first, w))
    }

    /// [`Self::midpoint`] of a log too short for a cubic: the mean of the two neighbours.
    fn midpoint_of_few(&self, k: usize) -> Inputs {
        let s = self.samples;
        let (gyro, accel) = match s.kind {
            SampleKind::Rate => (
                combine2(&s.gyro[k], &s.gyro[k + 1], 0.5),
                combine2(&s.accel[k], &s.accel[k + 1], 0.5),
            ),
            SampleKind::Increment => self.midpoint_rates_from_increments(k),
        };
        let alt_m = 0.5 * (s.baro_alt_m[k] + s.baro_alt_m[k + 1]);
        self.corrected(gyro, accel, alt_m, 0.5 * (self.v_up[k] + self.v_up[k + 1]))
    }

    /// Gyro and accelerometer rates half-way between samples `k` and `k + 1` of an
    /// increment log.
    #[inline(always)]
    fn midpoint_rates_from_increments(&self, k: usize) -> ([f64; 3], [f64; 3]) {
        let s = self.samples;
        (
            self.midpoint_rate_from_increments(&s.gyro, k),
            self.midpoint_rate_from_increments(&s.accel, k),
        )
    }

    /// Raw rates at one instant with the correction subtracted, and the vertical channel.
    #[inline(always)]
    fn corrected(&self, gyro: [f64; 3], accel: [f64; 3], alt_m: f64, v_up_m_s: f64) -> Inputs {
        Inputs {
            gyro_rad_s: sub(gyro, self.gyro_bias),
            accel_m_s2: sub(accel, self.accel_bias),
            vertical: Vertical { alt_m, v_up_m_s },
        }
    }

    /// Rate at `t_k` from increments: derivative of the cumulative integral S by the cubic
    /// through S at t_{k−2}, t_{k−1}, t_{k+1}, t_{k+2}, i.e.
    /// `(−Δ_{k−1} + 7Δ_k + 7Δ_{k+1} − Δ_{k+2})/(12τ)`; lower order at the log's edges.
    fn rate_from_increments(&self, d: &[[f64; 3]], k: usize) -> [f64; 3] {
        let n = d.len();
        let w = self.inv_tau;
        if k >= 1 && k + 2 < n {
            combine4(
                [&d[k - 1], &d[k], &d[k + 1], &d[k + 2]],
                [-1.0, 7.0, 7.0, -1.0],
                w / 12.0,
            )
        } else if k + 1 < n {
            combine2(&d[k], &d[k + 1], 0.5 * w)
        } else {
            scale(&d[k], w)
        }
    }

    /// Rate at `t_k + τ/2` from increments: derivative of the cubic through S at
    /// t_{k−1} … t_{k+2}, `(−Δ_k + 26Δ_{k+1} − Δ_{k+2})/(24τ)`.
    fn midpoint_rate_from_increments(&self, d: &[[f64; 3]], k: usize) -> [f64; 3] {
        let w = self.inv_tau;
        if k + 2 < d.len() {
            combine4(
                [&d[k], &d[k + 1], &d[k + 1], &d[k + 2]],
                [-1.0, 13.0, 13.0, -1.0],
                w / 24.0,
            )
        } else {
            scale(&d[k + 1], w)
        }
    }
}

#[inline(always)]
fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

#[inline(always)]
fn scale(a: &[f64; 3], k: f64) -> [f64; 3] {
    [a[0] * k, a[1] * k, a[2] * k]
}

#[inline(always)]
fn combine2(a: &[f64; 3], b: &[f64; 3], k: f64) -> [f64; 3] {
    [(a[0] + b[0]) * k, (a[1] + b[1]) * k, (a[2] + b[2]) * k]
}

#[inline(always)]
fn combine4(y: [&[f64; 3]; 4], w: [f64; 4], k: f64) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (i, o) in out.iter_mut().enumerate() {
        *o = (w[0] * y[0][i] + w[1] * y[1][i] + w[2] * y[2][i] + w[3] * y[3][i]) * k;
    }
    out
}

/// Weights of the cubic through four consecutive samples evaluated half-way between samples
/// `k` and `k + 1`, choosing the most centred stencil the data allows: `(start, weights)`;
/// `None` when there are fewer than four samples.
#[inline(always)]
fn midpoint_stencil(k: usize, n: usize) -> Option<(usize, [f64; 4])> {
    const CENTRED: [f64; 4] = [-1.0 / 16.0, 9.0 / 16.0, 9.0 / 16.0, -1.0 / 16.0];
    const FIRST: [f64; 4] = [5.0 / 16.0, 15.0 / 16.0, -5.0 / 16.0, 1.0 / 16.0];
    const LAST: [f64; 4] = [1.0 / 16.0, -5.0 / 16.0, 15.0 / 16.0, 5.0 / 16.0];
    if n < 4 {
        None
    } else if k == 0 {
        Some((0, FIRST))
    } else if k + 2 >= n {
        Some((n - 4, LAST))
    } else {
        Some((k - 1, CENTRED))
    }
}

/// The four samples from `first` weighted by `w` (one bounds check for the four).
#[inline(always)]
fn stencil_vec(y: &[[f64; 3]], first: usize, w: [f64; 4]) -> [f64; 3] {
    let y = &y[first..first + 4];
    combine4([&y[0], &y[1], &y[2], &y[3]], w, 1.0)
}

#[inline(always)]
fn stencil_scalar(y: &[f64], first: usize, w: [f64; 4]) -> f64 {
    let y = &y[first..first + 4];
    w[0] * y[0] + w[1] * y[1] + w[2] * y[2] + w[3] * y[3]
}

/// Least-squares slope of `y` over a centred window of ±`half_window_s` (shrunk at the edges),
/// method.md §3: a plain central difference of a quantised altitude spikes.
///
/// Inside, where the window is whole, the slope's numerator `Σ j (y[k+j] − y[k−j])` and the
/// two half-window sums it needs are carried from sample to sample (a few additions each
/// instead of a sum over the window: ±50 samples at 100 Hz made this 0.25 s a 5 h log and
/// an `InputSource`), and summed afresh every [`SLOPE_REANCHOR_SAMPLES`] so that their
/// rounding cannot wander.
pub fn smoothed_derivative(y: &[f64], rate_hz: f64, half_window_s: f64) -> Vec<f64> {
    let n = y.len();
    let m = to_usize((half_window_s * rate_hz).round().max(1.0));
    let mf = m as f64;
    let mut out = Vec::with_capacity(n);
    // (numerator, Σ y[k+1 ..= k+m], Σ y[k−m+1 ..= k]) at the current sample, when carried.
    let mut carried: Option<(f64, f64, f64)> = None;
    for k in 0..n {
        let h = m.min(k).min(n.saturating_sub(1) - k);
        if h < m {
            out.push(slope_at_edge(y, k, h, rate_hz));
            continue;
        }
        let (num, right, left) = match carried {
            Some(c) if (k - m) % SLOPE_REANCHOR_SAMPLES != 0 => c,
            _ => slope_sums(y, k, m),
        };
        out.push(num / slope_denominator(m) * rate_hz);
        carried = (k + m + 1 < n).then(|| {
            let (entering, leaving) = (y[k + m + 1], y[k - m]);
            (
                num + mf * (entering + leaving) - right - left,
                right - y[k + 1] + entering,
                left + y[k + 1] - y[k + 1 - m],
            )
        });
    }
    out
}

/// Samples between fresh sums in [`smoothed_derivative`].
pub const SLOPE_REANCHOR_SAMPLES: usize = 1024;

/// `Σ j²` over `−h..=h`.
fn slope_denominator(h: usize) -> f64 {
    let hf = h as f64;
    hf * (hf + 1.0) * (2.0 * hf + 1.0) / 3.0
}

/// The slope's numerator at `k` over ±`m`, and the two half-window sums, summed afresh.
fn slope_sums(y: &[f64], k: usize, m: usize) -> (f64, f64, f64) {
    let (mut num, mut right, mut left) = (0.0, 0.0, 0.0);
    for j in 1..=m {
        num += j as f64 * (y[k + j] - y[k - j]);
        right += y[k + j];
        left += y[k + 1 - j];
    }
    (num, right, left)
}

/// The slope at `k` over the ±`h` samples the log has there (`h` below the half window);
/// at the very first and last sample a one-sided difference.
fn slope_at_edge(y: &[f64], k: usize, h: usize, rate_hz: f64) -> f64 {
    let n = y.len();
    if h == 0 {
        return if n < 2 {
            0.0
        } else if k == 0 {
            (y[1] - y[0]) * rate_hz
        } else {
            (y[k] - y[k - 1]) * rate_hz
        };
    }
    let num: f64 = (1..=h).map(|j| j as f64 * (y[k + j] - y[k - j])).sum();
    num / slope_denominator(h) * rate_hz
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples_from(kind: SampleKind, f: impl Fn(f64) -> f64, rate_hz: f64, n: usize) -> Samples {
        let tau = 1.0 / rate_hz;
        let mut s = Samples::with_capacity(kind, rate_hz, n, false);
        for k in 0..n {
            let t = k as f64 * tau;
            let v = match kind {
                SampleKind::Rate => f(t),
                // Exact integral of f over (t − τ, t] by 5-point Gauss–Legendre.
                SampleKind::Increment => gauss5(&f, t - tau, t),
            };
            s.t_s.push(t);
            s.gyro.push([v, 0.0, 0.0]);
            s.accel.push([0.0, v, 0.0]);
            s.baro_alt_m.push(f(t));
        }
        s
    }

    fn gauss5(f: &impl Fn(f64) -> f64, a: f64, b: f64) -> f64 {
        let x = [0.0, 0.538_469_310_105_683_1, 0.906_179_845_938_664];
        let w = [
            0.568_888_888_888_888_9,
            0.478_628_670_499_366_5,
            0.236_926_885_056_189_1,
        ];
        let (m, h) = (0.5 * (a + b), 0.5 * (b - a));
        let mut s = w[0] * f(m);
        for i in 1..3 {
            s += w[i] * (f(m - h * x[i]) + f(m + h * x[i]));
        }
        s * h
    }

    #[test]
    fn half_step_rate_interpolation_is_exact_for_cubics() {
        let f = |t: f64| 1.0 + 2.0 * t - 0.5 * t * t + 0.3 * t * t * t;
        let s = samples_from(SampleKind::Rate, f, 10.0, 12);
        let src = InputSource::new(&s, &Correction::default(), 0.5);
        for k in 0..11 {
            let t = (k as f64 + 0.5) / 10.0;
            assert!(
                (src.midpoint(k).gyro_rad_s[0] - f(t)).abs() < 1e-13,
                "k={k}"
            );
            assert!(
                (src.midpoint(k).vertical.alt_m - f(t)).abs() < 1e-13,
                "k={k}"
            );
        }
    }

    #[test]
    fn increments_reconstruct_the_rate_to_fourth_order() {
        let f = |t: f64| (0.7 * t).sin() + 0.2 * t;
        for (rate, tol) in [(100.0, 2e-10), (50.0, 4e-9)] {
            let s = samples_from(SampleKind::Increment, f, rate, 400);
            let src = InputSource::new(&s, &Correction::default(), 0.5);
            for k in 2..396 {
                let t = k as f64 / rate;
                assert!((src.at(k).gyro_rad_s[0] - f(t)).abs() < tol, "k={k}");
                let tm = t + 0.5 / rate;
                assert!((src.midpoint(k).accel_m_s2[1] - f(tm)).abs() < tol, "k={k}");
            }
        }
    }

    #[test]
    fn the_correction_is_subtracted_from_rates_and_from_reconstructed_increments() {
        for kind in [SampleKind::Rate, SampleKind::Increment] {
            let s = samples_from(kind, |_| 0.0, 100.0, 10);
            let c = Correction {
                gyro_rad_s: Vector::body(1e-6, 2e-6, 3e-6),
                accel_m_s2: Vector::body(1e-3, 0.0, -1e-3),
            };
            let src = InputSource::new(&s, &c, 0.5);
            let i = src.at(4);
            assert!((i.gyro_rad_s[1] + 2e-6).abs() < 1e-18);
            assert!((i.accel_m_s2[2] - 1e-3).abs() < 1e-15);
        }
    }

    /// The weight of each sample's gyro X in the integral RK4 takes of it over a run of steps
    /// of `samples_per_step` (1: interpolated middles, 2: [`InputSource::double_step_middle`])
    /// — by linearity, from unit impulses.
    fn integral_weights(kind: SampleKind, n: usize, samples_per_step: usize) -> Vec<f64> {
        (0..n)
            .map(|j| {
                let mut s = samples_from(kind, |_| 0.0, 100.0, n);
                s.gyro[j][0] = 1.0;
                let src = InputSource::new(&s, &Correction::default(), 0.5);
                let tau = src.period_s();
                let mut sum = 0.0;
                let mut k = 0;
                while k + samples_per_step < n {
                    let middle = match samples_per_step {
                        1 => src.midpoint(k),
                        _ => src.double_step_middle(k + 1, &src.at(k + 1)),
                    };
                    let (a, m, b) = (src.at(k), middle, src.at(k + samples_per_step));
                    let h = tau * samples_per_step as f64;
                    sum += h / 6.0 * (a.gyro_rad_s[0] + 4.0 * m.gyro_rad_s[0] + b.gyro_rad_s[0]);
                    k += samples_per_step;
                }
                sum
            })
            .collect()
    }

    /// Double steps integrate every sample with the weight single steps give it — τ for a rate,
    /// 1 for an increment — so white noise integrates alike (without the fourth-difference
    /// term rates would alternate between 2τ/3 and 4τ/3).
    #[test]
    fn double_steps_weigh_every_sample_as_single_steps_do() {
        let n = 41;
        for (kind, unit) in [(SampleKind::Rate, 0.01), (SampleKind::Increment, 1.0)] {
            let single = integral_weights(kind, n, 1);
            let double = integral_weights(kind, n, 2);
            for j in 4..n - 4 {
                assert!(
                    (single[j] - unit).abs() < 1e-15 * unit,
                    "{kind} single {j}: {single:?}"
                );
                assert!(
                    (double[j] - unit).abs() < 1e-15 * unit,
                    "{kind} double {j}: {double:?}"
                );
            }
        }
    }

    /// The middle of a double step is the sample itself to `τ⁴ y⁗ / 32`: exact for cubics.
    #[test]
    fn the_double_step_middle_of_a_cubic_is_the_sample() {
        let f = |t: f64| 0.3 - 0.2 * t + 0.05 * t * t - 0.01 * t * t * t;
        let s = samples_from(SampleKind::Rate, f, 100.0, 20);
        let src = InputSource::new(&s, &Correction::default(), 0.5);
        for k in 2..18 {
            let m = src.double_step_middle(k, &src.at(k));
            assert!((m.gyro_rad_s[0] - s.gyro[k][0]).abs() < 1e-15, "{k}");
        }
    }

    #[test]
    fn the_carried_slope_is_the_windowed_sum_to_rounding() {
        // A baro altitude's size and wiggle over several re-anchor periods.
        let y: Vec<f64> = (0..5000)
            .map(|k| {
                let t = k as f64 / 100.0;
                11_000.0
                    + 8.0 * t
                    + 30.0 * (0.3 * t).sin()
                    + ((k * 7919 % 101) as f64 - 50.0) * 0.01
            })
            .collect();
        let fast = smoothed_derivative(&y, 100.0, 0.5);
        let m = 50;
        for k in 0..y.len() {
            let h = m.min(k).min(y.len() - 1 - k);
            let direct = if h == 0 {
                fast[k]
            } else {
                let num: f64 = (1..=h).map(|j| j as f64 * (y[k + j] - y[k - j])).sum();
                num / slope_denominator(h) * 100.0
            };
            assert!(
                (fast[k] - direct).abs() < 1e-9,
                "{k}: {} vs {direct}",
                fast[k]
            );
        }
    }

    #[test]
    fn the_smoothed_derivative_of_a_quadratic_is_exact_inside() {
        let y: Vec<f64> = (0..500)
            .map(|k| 3.0 + 0.02 * (k as f64) * (k as f64) / 1e4)
            .collect();
        let d = smoothed_derivative(&y, 100.0, 0.5);
        for (k, v) in d.iter().enumerate().take(450).skip(50) {
            let expect = 0.04 * k as f64 / 1e4 * 100.0;
            assert!((v - expect).abs() < 1e-10, "{k}: {v} vs {expect}");
        }
    }
}

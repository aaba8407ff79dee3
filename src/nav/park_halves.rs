//! Do the two halves of each park agree? (docs/robust-alignment.md §6.2, issue 10 §3.)
//!
//! After compensation — the converged ε applied and the attitude carried by the gyros — the
//! SINS velocity while parked is the velocity error itself, so the mean horizontal specific
//! force residual of a half is its velocity change over the half divided by its length. A
//! consistent park has the same residual in both halves within the noise; an accelerometer
//! shift or a tilt the gyros did not see (a tow bar's push, a sensor settling after power-up)
//! makes them differ. The statistic is targeted (2 degrees of freedom, the difference of two
//! means) and so has power against a change of level that the per-measurement χ² of the park
//! filter spreads over hundreds of measurements.
//!
//! The rate half of the test is implied, not separate: the attitude is integrated from these
//! gyros, so the nav-frame rate residual is zero by construction; a rate the model does not
//! carry shows up as a tilt that grows, which is a specific-force difference between halves.
//!
//! Velocities are averaged over a few seconds at each of the three nodes (start, middle, end)
//! so that rocking on a lever arm — a real oscillating velocity of the IMU — averages out.

use super::transition::NoiseDensities;

/// Averaging window at each node [s].
const NODE_WINDOW_S: f64 = 5.0;

/// One-sided 0.1 % point of χ² with 2 degrees of freedom (−2 ln 0.001).
pub const CHI2_2_BOUND: f64 = 13.815510557964274;

/// The two halves of one park compared.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HalvesCheck {
    /// Second half's mean horizontal specific-force residual minus the first's (north, east)
    /// [m/s²].
    pub difference_m_s2: [f64; 2],
    /// Its standard deviation from the sensor noise alone [m/s²].
    pub sigma_m_s2: f64,
    /// `|difference|² / σ²`, χ² with 2 degrees of freedom when the park is consistent.
    pub chi2: f64,
}

impl HalvesCheck {
    pub fn agrees(&self) -> bool {
        self.chi2 <= CHI2_2_BOUND
    }
}

/// Collects the node-averaged horizontal velocities of both parks during a SINS run.
#[derive(Clone, Debug)]
pub struct HalvesMeter {
    /// Per park, per node (start, middle, end): the sample range `[from, to)`.
    nodes: [[(usize, usize); 3]; 2],
    sums: [[[f64; 2]; 3]; 2],
}

impl HalvesMeter {
    /// `parks` as `(start, end)` sample indices (end inclusive); `rate_hz` the sample rate.
    pub fn new(parks: [(usize, usize); 2], rate_hz: f64) -> Self {
        let nodes = parks.map(|(start, end)| {
            let len = end.saturating_sub(start) + 1;
            // A few seconds, and never more than a tenth of the park.
            let w = ((NODE_WINDOW_S * rate_hz).round() as usize).clamp(1, (len / 10).max(1));
            let mid = start + len / 2;
            [
                (start, start + w),
                (mid - w / 2, mid - w / 2 + w),
                (end + 1 - w, end + 1),
            ]
        });
        Self {
            nodes,
            sums: [[[0.0; 2]; 3]; 2],
        }
    }

    /// Records sample `k`'s horizontal velocity (north, east) [m/s].
    pub fn observe(&mut self, k: usize, v_north_m_s: f64, v_east_m_s: f64) {
        for (park, nodes) in self.nodes.iter().enumerate() {
            for (node, &(from, to)) in nodes.iter().enumerate() {
                if (from..to).contains(&k) {
                    self.sums[park][node][0] += v_north_m_s;
                    self.sums[park][node][1] += v_east_m_s;
                }
            }
        }
    }

    /// Both parks' comparisons; `g_m_s2` the local gravity, `tau_s` the sample period.
    pub fn finish(&self, noise: &NoiseDensities, g_m_s2: f64, tau_s: f64) -> [HalvesCheck; 2] {
        std::array::from_fn(|park| {
            let nodes = self.nodes[park];
            let centre = |n: usize| (nodes[n].0 + nodes[n].1 - 1) as f64 / 2.0 * tau_s;
            let mean =
                |n: usize, axis: usize| self.sums[park][n][axis] / (nodes[n].1 - nodes[n].0) as f64;
            let t1 = (centre(1) - centre(0)).max(tau_s);
            let t2 = (centre(2) - centre(1)).max(tau_s);
            let difference_m_s2 = std::array::from_fn(|axis| {
                (mean(2, axis) - mean(1, axis)) / t2 - (mean(1, axis) - mean(0, axis)) / t1
            });
            let sigma_m_s2 = difference_sigma(noise, g_m_s2, t1, t2);
            let chi2 = difference_m_s2.iter().map(|d| d * d).sum::<f64>() / sigma_m_s2.powi(2);
            HalvesCheck {
                difference_m_s2,
                sigma_m_s2,
                chi2,
            }
        })
    }
}

/// Standard deviation of the difference of the halves' mean specific-force residuals, per
/// horizontal axis, from the sensor noise: the accelerometer's white noise over each half
/// (`q_a²/T`), and gravity times the tilt random walk the gyro noise drives. For a walk
/// `W` of density `q_g`, the mean over `[T₁, T₁+T₂]` minus the mean over `[0, T₁]` has
/// variance `q_g² (T₁ + T₂)/3`.
fn difference_sigma(noise: &NoiseDensities, g_m_s2: f64, t1_s: f64, t2_s: f64) -> f64 {
    let qa = noise.accel_m_s2_sqrt_hz;
    let qg = noise.gyro_rad_sqrt_s;
    (qa * qa * (1.0 / t1_s + 1.0 / t2_s) + (g_m_s2 * qg).powi(2) * (t1_s + t2_s) / 3.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOISE: NoiseDensities = NoiseDensities {
        gyro_rad_sqrt_s: 1e-6,
        accel_m_s2_sqrt_hz: 1e-4,
    };

    fn meter_over(v: impl Fn(f64) -> [f64; 2]) -> [HalvesCheck; 2] {
        let rate = 100.0;
        let parks = [(0, 59_999), (100_000, 159_999)];
        let mut m = HalvesMeter::new(parks, rate);
        for k in 0..160_000 {
            let [n, e] = v(k as f64 / rate);
            m.observe(k, n, e);
        }
        m.finish(&NOISE, 9.8, 1.0 / rate)
    }

    #[test]
    fn a_constant_residual_agrees_exactly() {
        // Constant acceleration residual: velocity linear in time, both halves equal.
        let checks = meter_over(|t| [1e-4 * t, -3e-5 * t]);
        for c in checks {
            assert!(c.difference_m_s2.iter().all(|d| d.abs() < 1e-12), "{c:?}");
            assert!(c.agrees());
        }
    }

    #[test]
    fn a_step_in_the_second_half_is_measured_at_its_size() {
        // A 1e-3 m/s² step from the middle of the final park onwards.
        let step = |t: f64| {
            let t_mid = 1300.0;
            if t > t_mid { 1e-3 * (t - t_mid) } else { 0.0 }
        };
        let checks = meter_over(|t| [step(t), 0.0]);
        assert!(checks[0].agrees());
        let d = checks[1].difference_m_s2[0];
        assert!((d - 1e-3).abs() < 2e-5, "{d}");
        assert!(!checks[1].agrees());
    }

    #[test]
    fn rocking_averages_out_over_the_node_windows() {
        // A 5 mm/s, 0.5 Hz velocity oscillation (rocking on a lever arm).
        let checks = meter_over(|t| [5e-3 * (std::f64::consts::PI * t).sin(), 0.0]);
        for c in checks {
            assert!(c.difference_m_s2[0].abs() < 0.01 * c.sigma_m_s2, "{c:?}");
        }
    }

    #[test]
    fn the_sigma_combines_white_noise_and_tilt_walk() {
        let s = difference_sigma(&NOISE, 9.8, 300.0, 300.0);
        let expect = (1e-8 * (2.0 / 300.0) + (9.8e-6f64).powi(2) * 200.0).sqrt();
        assert!((s - expect).abs() < 1e-15 * expect.max(1.0));
    }
}

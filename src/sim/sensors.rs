//! Sensor error models: constant biases on all six sensors, turn-on repeatability (a random
//! bias drawn once per power-up), white noise (ARW, VRW), scale factor; the sensor classes of
//! method.md §12 and the paper's named sets of §10 (constant biases only).

use crate::nav::samples::SampleKind;
use crate::nav::units::{DEG_PER_H, DEG_PER_SQRT_H, MICRO_G};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// A constant bias set in boundary units: gyro drifts X/Y/Z [°/h], accel biases X/Y/Z [µg].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct BiasSet {
    pub gyro_deg_h: [f64; 3],
    pub accel_ug: [f64; 3],
}

/// Table 2 of the paper (method.md §10): accel X/Z [µg], gyro X/Y/Z [°/h].
const TABLE2: [([f64; 2], [f64; 3]); 11] = [
    ([0.0, 0.0], [0.0, 0.0, 0.0]),
    ([-20.0, -20.0], [0.003, -0.007, 0.005]),
    ([-30.0, 50.0], [0.003, -0.007, 0.005]),
    ([-30.0, 50.0], [0.01, 0.0, -0.007]),
    ([-30.0, 50.0], [0.01, 0.02, -0.01]),
    ([30.0, -50.0], [-0.01, 0.02, -0.01]),
    ([40.0, -70.0], [0.02, -0.05, 0.03]),
    ([100.0, 100.0], [0.02, -0.05, 0.03]),
    ([100.0, 100.0], [0.1, -0.5, 0.08]),
    ([400.0, -200.0], [-0.05, 0.1, -0.03]),
    ([-300.0, -200.0], [0.2, -0.5, -0.3]),
];

impl BiasSet {
    /// `table1:1..2` or `table2:1..11` (method.md §10).
    pub fn named(name: &str) -> Option<BiasSet> {
        let (table, row) = name.split_once(':')?;
        let row: usize = row.parse().ok()?;
        match (table, row) {
            ("table1", 1) => Some(BiasSet {
                gyro_deg_h: [0.03, 0.02, -0.01],
                accel_ug: [40.0, 0.0, 30.0],
            }),
            ("table1", 2) => Some(BiasSet {
                gyro_deg_h: [0.3, 0.5, -0.04],
                accel_ug: [400.0, 0.0, 500.0],
            }),
            ("table2", 1..=11) => {
                let (a, g) = TABLE2[row - 1];
                Some(BiasSet {
                    gyro_deg_h: g,
                    accel_ug: [a[0], 0.0, a[1]],
                })
            }
            _ => None,
        }
    }
}

/// What is wrong with a simulated unit's sensors (all zero: ideal sensors).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct SensorErrors {
    pub bias: BiasSet,
    /// Scale-factor errors [ppm], gyros X/Y/Z and accels X/Y/Z.
    pub gyro_scale_ppm: [f64; 3],
    pub accel_scale_ppm: [f64; 3],
    /// Angle random walk [°/√h].
    pub arw_deg_sqrt_h: f64,
    /// Velocity random walk [µg/√Hz].
    pub vrw_ug_sqrt_hz: f64,
    /// Turn-on repeatability, 1σ per axis: gyro [°/h], accel [µg].
    pub repeatability_gyro_deg_h: f64,
    pub repeatability_accel_ug: f64,
}

/// Sensor errors realised for one power-up: the turn-on bias drawn, the noise stream seeded.
pub struct PoweredSensors {
    /// Total constant bias of this power-up (bias + turn-on draw), SI.
    pub gyro_bias_rad_s: [f64; 3],
    pub accel_bias_m_s2: [f64; 3],
    gyro_scale: [f64; 3],
    accel_scale: [f64; 3],
    arw_rad_sqrt_s: f64,
    vrw_m_s2_sqrt_hz: f64,
    noise: ChaCha8Rng,
}

impl PoweredSensors {
    /// Power up: turn-on biases come from their own stream so that switching noise on or off
    /// does not change them.
    pub fn power_up(e: &SensorErrors, seed: u64) -> Self {
        let mut turn_on = ChaCha8Rng::seed_from_u64(seed);
        turn_on.set_stream(1);
        let mut noise = ChaCha8Rng::seed_from_u64(seed);
        noise.set_stream(2);
        let mut draw = |sigma: f64| -> f64 {
            let z: f64 = StandardNormal.sample(&mut turn_on);
            z * sigma
        };
        let gyro = e
            .bias
            .gyro_deg_h
            .map(|b| (b + draw(e.repeatability_gyro_deg_h)) * DEG_PER_H);
        let accel = e
            .bias
            .accel_ug
            .map(|b| (b + draw(e.repeatability_accel_ug)) * MICRO_G);
        Self {
            gyro_bias_rad_s: gyro,
            accel_bias_m_s2: accel,
            gyro_scale: e.gyro_scale_ppm.map(|p| 1.0 + p * 1e-6),
            accel_scale: e.accel_scale_ppm.map(|p| 1.0 + p * 1e-6),
            arw_rad_sqrt_s: e.arw_deg_sqrt_h * DEG_PER_SQRT_H,
            vrw_m_s2_sqrt_hz: e.vrw_ug_sqrt_hz * MICRO_G,
            noise,
        }
    }

    /// Measured outputs from ideal ones. For rates, white noise of density d has per-sample
    /// σ = d·√rate; for increments, the integral over τ has σ = d·√τ (method.md §9.3).
    pub fn measure(
        &mut self,
        kind: SampleKind,
        tau_s: f64,
        gyro: [f64; 3],
        accel: [f64; 3],
    ) -> ([f64; 3], [f64; 3]) {
        let (span, noise_scale) = match kind {
            SampleKind::Rate => (1.0, 1.0 / tau_s.sqrt()),
            SampleKind::Increment => (tau_s, tau_s.sqrt()),
        };
        let mut g = [0.0; 3];
        let mut a = [0.0; 3];
        for i in 0..3 {
            g[i] = self.gyro_scale[i] * gyro[i]
                + self.gyro_bias_rad_s[i] * span
                + self.white(self.arw_rad_sqrt_s * noise_scale);
        }
        for i in 0..3 {
            a[i] = self.accel_scale[i] * accel[i]
                + self.accel_bias_m_s2[i] * span
                + self.white(self.vrw_m_s2_sqrt_hz * noise_scale);
        }
        (g, a)
    }

    fn white(&mut self, sigma: f64) -> f64 {
        if sigma == 0.0 {
            return 0.0;
        }
        let z: f64 = StandardNormal.sample(&mut self.noise);
        z * sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn named_sets_carry_the_papers_values() {
        let s = BiasSet::named("table2:10").unwrap();
        assert_eq!(s.accel_ug, [400.0, 0.0, -200.0]);
        assert_eq!(s.gyro_deg_h, [-0.05, 0.1, -0.03]);
        assert_eq!(
            BiasSet::named("table1:2").unwrap().accel_ug,
            [400.0, 0.0, 500.0]
        );
        assert!(BiasSet::named("table2:12").is_none());
        assert!(BiasSet::named("table3:1").is_none());
    }

    #[test]
    fn white_noise_has_the_density_it_was_given() {
        let e = SensorErrors {
            arw_deg_sqrt_h: 0.002,
            vrw_ug_sqrt_hz: 10.0,
            ..Default::default()
        };
        let mut p = PoweredSensors::power_up(&e, 7);
        let n = 200_000;
        let (mut sg, mut sa) = (0.0, 0.0);
        for _ in 0..n {
            let (g, a) = p.measure(SampleKind::Rate, 0.01, [0.0; 3], [0.0; 3]);
            sg += g[0] * g[0];
            sa += a[2] * a[2];
        }
        let sigma_g = (sg / n as f64).sqrt();
        let sigma_a = (sa / n as f64).sqrt();
        let expect_g = 0.002 * DEG_PER_SQRT_H * 10.0;
        let expect_a = 10.0 * MICRO_G * 10.0;
        assert!(
            (sigma_g / expect_g - 1.0).abs() < 0.01,
            "{sigma_g} vs {expect_g}"
        );
        assert!(
            (sigma_a / expect_a - 1.0).abs() < 0.01,
            "{sigma_a} vs {expect_a}"
        );
    }

    #[test]
    fn turn_on_biases_do_not_depend_on_the_noise_setting() {
        let base = SensorErrors {
            repeatability_gyro_deg_h: 0.003,
            repeatability_accel_ug: 20.0,
            ..Default::default()
        };
        let noisy = SensorErrors {
            arw_deg_sqrt_h: 0.01,
            ..base
        };
        let a = PoweredSensors::power_up(&base, 42);
        let b = PoweredSensors::power_up(&noisy, 42);
        let c = PoweredSensors::power_up(&base, 43);
        assert_eq!(a.gyro_bias_rad_s, b.gyro_bias_rad_s);
        assert_ne!(a.gyro_bias_rad_s, c.gyro_bias_rad_s);
        assert!(a.gyro_bias_rad_s.iter().all(|g| g.abs() < 0.02 * DEG_PER_H));
    }
}

//! One flight's decoded sensor samples: the raw IMU outputs and the baro, as arrays.
//!
//! This is the core's view of a log — no text, no header, no I/O. For `rate` samples the
//! gyro and accel columns are instantaneous outputs (rad/s, m/s²) at `t_s`; for `increment`
//! samples they are Δθ (rad) and Δv (m/s) integrated over the interval ending at `t_s`.

use std::fmt;
use std::str::FromStr;

/// What a sample's IMU values mean (service.md, log format).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum SampleKind {
    /// Instantaneous angular rate [rad/s] and specific force [m/s²] at `t_s`.
    #[default]
    Rate,
    /// Angle increment [rad] and velocity increment [m/s] over `(t_s − τ, t_s]`.
    Increment,
}

impl SampleKind {
    pub fn name(self) -> &'static str {
        match self {
            SampleKind::Rate => "rate",
            SampleKind::Increment => "increment",
        }
    }
}

impl fmt::Display for SampleKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SampleKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "rate" => Ok(SampleKind::Rate),
            "increment" => Ok(SampleKind::Increment),
            other => Err(format!(
                "unknown sample kind `{other}`, expected `rate` or `increment`"
            )),
        }
    }
}

/// Decoded samples of one flight, column-wise.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Samples {
    pub kind: SampleKind,
    pub rate_hz: f64,
    pub t_s: Vec<f64>,
    /// Gyro outputs, body axes: rad/s (`rate`) or rad (`increment`).
    pub gyro: Vec<[f64; 3]>,
    /// Accelerometer outputs, body axes: m/s² (`rate`) or m/s (`increment`).
    pub accel: Vec<[f64; 3]>,
    pub baro_alt_m: Vec<f64>,
    /// Baro vertical speed, when the log has it.
    pub baro_vs_m_s: Option<Vec<f64>>,
}

impl Samples {
    pub fn with_capacity(kind: SampleKind, rate_hz: f64, n: usize, with_vs: bool) -> Self {
        Self {
            kind,
            rate_hz,
            t_s: Vec::with_capacity(n),
            gyro: Vec::with_capacity(n),
            accel: Vec::with_capacity(n),
            baro_alt_m: Vec::with_capacity(n),
            baro_vs_m_s: with_vs.then(|| Vec::with_capacity(n)),
        }
    }

    pub fn len(&self) -> usize {
        self.t_s.len()
    }

    pub fn is_empty(&self) -> bool {
        self.t_s.is_empty()
    }

    /// The sample period τ [s].
    pub fn period_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    pub fn duration_s(&self) -> f64 {
        match (self.t_s.first(), self.t_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Keeps, in order, the samples whose index `keep` accepts — every column alike (a
    /// recorder that dropped them).
    pub fn retain_indices(&mut self, keep: impl FnMut(usize) -> bool) {
        let mask: Vec<bool> = (0..self.len()).map(keep).collect();
        fn by_mask<T>(v: &mut Vec<T>, mask: &[bool]) {
            let mut k = mask.iter();
            v.retain(|_| k.next().copied().unwrap_or(false));
        }
        by_mask(&mut self.t_s, &mask);
        by_mask(&mut self.gyro, &mask);
        by_mask(&mut self.accel, &mask);
        by_mask(&mut self.baro_alt_m, &mask);
        if let Some(vs) = self.baro_vs_m_s.as_mut() {
            by_mask(vs, &mask);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retained_samples_keep_their_columns_together_and_in_order() {
        let mut s = Samples::with_capacity(SampleKind::Rate, 100.0, 6, true);
        for k in 0..6 {
            let x = k as f64;
            s.t_s.push(x);
            s.gyro.push([x, x + 0.1, x + 0.2]);
            s.accel.push([-x; 3]);
            s.baro_alt_m.push(10.0 * x);
            if let Some(vs) = s.baro_vs_m_s.as_mut() {
                vs.push(100.0 * x);
            }
        }
        s.retain_indices(|k| k % 3 != 1);
        assert_eq!(s.t_s, vec![0.0, 2.0, 3.0, 5.0]);
        for (i, t) in s.t_s.iter().enumerate() {
            assert_eq!(s.gyro[i], [*t, t + 0.1, t + 0.2]);
            assert_eq!(s.accel[i], [-t; 3]);
            assert_eq!(s.baro_alt_m[i], 10.0 * t);
            assert_eq!(s.baro_vs_m_s.as_ref().map(|v| v[i]), Some(100.0 * t));
        }
    }
}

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
}

//! The flight and sensor simulator: reference flights (method.md §11) whose truth is known,
//! ideal IMU outputs by inverting the navigation equations, and sensor errors (§12). Pure and
//! deterministic: the same configuration and seed give the same bits.

pub mod channel;
pub mod disturbance;
pub mod imu;
pub mod profile;
pub mod sensors;
pub mod trajectory;

use crate::nav::earth::EarthModel;
use crate::nav::samples::{SampleKind, Samples};
use disturbance::{Recorder, RecorderFaults};
use profile::{FlightPlan, ProfileParams};
use sensors::{PoweredSensors, SensorErrors};
use trajectory::{Trajectory, TruthState};

/// What to simulate.
#[derive(Clone, Debug)]
pub struct SimConfig {
    pub profile: ProfileParams,
    pub earth: EarthModel,
    pub sample_kind: SampleKind,
    pub rate_hz: f64,
    pub sensors: SensorErrors,
    /// Seeds the turn-on biases and the noise (the route has its own seed in the profile).
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            profile: ProfileParams::heavy_5h(),
            earth: EarthModel::Wgs84,
            sample_kind: SampleKind::Rate,
            rate_hz: 100.0,
            sensors: SensorErrors::default(),
            seed: 1,
        }
    }
}

/// One simulated sample: the truth at `t_s` and what the unit logged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimSample {
    pub truth: TruthState,
    pub gyro: [f64; 3],
    pub accel: [f64; 3],
    pub baro_alt_m: f64,
    pub baro_vs_m_s: f64,
}

/// Produces a flight sample by sample (so that a 5 h flight can be streamed to a file).
pub struct Simulator {
    pub config: SimConfig,
    pub trajectory: Trajectory,
    pub sensors: PoweredSensors,
    next: usize,
}

impl Simulator {
    pub fn new(config: SimConfig) -> Self {
        let plan = FlightPlan::build(&config.profile);
        let trajectory = Trajectory::new(plan, config.earth, config.rate_hz);
        let sensors = PoweredSensors::power_up(&config.sensors, config.seed);
        Self {
            config,
            trajectory,
            sensors,
            next: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.trajectory.len()
    }

    pub fn is_empty(&self) -> bool {
        self.trajectory.is_empty()
    }

    fn sample(&mut self, k: usize) -> SimSample {
        let traj = &self.trajectory;
        let truth = traj.at_sample(k);
        let ideal = match self.config.sample_kind {
            SampleKind::Rate => imu::ideal_output(&traj.earth, &truth),
            SampleKind::Increment => imu::ideal_increment(traj, truth.t_s),
        };
        let (gyro, accel) = self.sensors.measure(
            self.config.sample_kind,
            1.0 / self.config.rate_hz,
            ideal.gyro.to_array(),
            ideal.accel.to_array(),
        );
        SimSample {
            truth,
            gyro,
            accel,
            baro_alt_m: truth.alt_m,
            baro_vs_m_s: truth.velocity.h(),
        }
    }
}

impl Iterator for Simulator {
    type Item = SimSample;
    fn next(&mut self) -> Option<SimSample> {
        if self.next >= self.len() {
            return None;
        }
        let s = self.sample(self.next);
        self.next += 1;
        Some(s)
    }
}

/// A whole simulated flight in memory.
pub struct SimulatedFlight {
    pub samples: Samples,
    pub truth: Vec<TruthState>,
    /// Total constant biases of this power-up (bias + turn-on), SI.
    pub gyro_bias_rad_s: [f64; 3],
    pub accel_bias_m_s2: [f64; 3],
    pub start_lat_deg: f64,
    pub start_lon_deg: f64,
}

impl SimulatedFlight {
    /// The flight as the estimator takes it: its samples from its start position, on `earth`
    /// (the model it was flown on).
    pub fn estimator_view(
        &self,
        earth: crate::nav::earth::EarthModel,
    ) -> crate::nav::estimator::Flight<'_> {
        crate::nav::estimator::Flight {
            samples: &self.samples,
            initial_lat_rad: self.start_lat_deg.to_radians(),
            initial_lon_rad: self.start_lon_deg.to_radians(),
            earth,
        }
    }
}

/// Simulates a whole flight into memory and passes it through a recorder with `faults`
/// (dropped samples vanish from the samples and the truth alike; see [`disturbance`]).
pub fn simulate_recorded(config: &SimConfig, faults: &RecorderFaults) -> SimulatedFlight {
    let mut f = simulate(config);
    if *faults == RecorderFaults::default() {
        return f;
    }
    let plan = FlightPlan::build(&config.profile);
    let from = plan.phases.get(1).map_or(0.0, |p| p.1);
    let to = plan.phases.last().map_or(plan.end_s, |p| p.1);
    let mut rec = Recorder::new(*faults, config.sample_kind, config.rate_hz, from, to);
    let mut out = Samples::with_capacity(f.samples.kind, f.samples.rate_hz, f.samples.len(), true);
    let mut truth = Vec::with_capacity(f.truth.len());
    let s = &f.samples;
    for k in 0..s.len() {
        let (mut g, mut a) = (s.gyro[k], s.accel[k]);
        if let Some(t) = rec.record(k, s.t_s[k], &mut g, &mut a) {
            out.t_s.push(t);
            out.gyro.push(g);
            out.accel.push(a);
            out.baro_alt_m.push(s.baro_alt_m[k]);
            if let (Some(vs), Some(v)) = (out.baro_vs_m_s.as_mut(), s.baro_vs_m_s.as_ref()) {
                vs.push(v[k]);
            }
            truth.push(f.truth[k]);
        }
    }
    f.samples = out;
    f.truth = truth;
    f
}

/// Simulates a whole flight into memory.
pub fn simulate(config: &SimConfig) -> SimulatedFlight {
    let mut sim = Simulator::new(config.clone());
    let n = sim.len();
    let mut samples = Samples::with_capacity(config.sample_kind, config.rate_hz, n, true);
    let mut truth = Vec::with_capacity(n);
    let gyro_bias_rad_s = sim.sensors.gyro_bias_rad_s;
    let accel_bias_m_s2 = sim.sensors.accel_bias_m_s2;
    for s in sim.by_ref() {
        samples.t_s.push(s.truth.t_s);
        samples.gyro.push(s.gyro);
        samples.accel.push(s.accel);
        samples.baro_alt_m.push(s.baro_alt_m);
        if let Some(vs) = samples.baro_vs_m_s.as_mut() {
            vs.push(s.baro_vs_m_s);
        }
        truth.push(s.truth);
    }
    SimulatedFlight {
        samples,
        truth,
        gyro_bias_rad_s,
        accel_bias_m_s2,
        start_lat_deg: config.profile.start_lat_deg,
        start_lon_deg: config.profile.start_lon_deg,
    }
}

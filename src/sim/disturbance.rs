//! What a parked airliner does that a test bench does not (method.md §8, issue 10): wind
//! rocking in roll and pitch (0.2–2 Hz), jolts (baggage, doors), slow settling (deplaning,
//! refuelling), all seeded and smooth, with the IMU on a lever arm above the rocking axis —
//! and what recorders do to the log: dropped samples, dropouts, zero-filled blocks, jitter.
//!
//! Disturbances are part of the truth: their angles add to the parked attitude and the IMU's
//! lever-arm and jolt motion add to the true velocity, so the ideal outputs, the true
//! position and the truth file all contain them. Each is confined to its park with C² edges.

use crate::nav::count::to_usize;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Which park a disturbance happens in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Park {
    Initial,
    Final,
    Both,
}

impl std::str::FromStr for Park {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "initial" => Ok(Park::Initial),
            "final" => Ok(Park::Final),
            "both" => Ok(Park::Both),
            o => Err(format!(
                "unknown park `{o}`, expected initial, final or both"
            )),
        }
    }
}

impl Park {
    fn includes(self, initial: bool) -> bool {
        matches!(
            (self, initial),
            (Park::Both, _) | (Park::Initial, true) | (Park::Final, false)
        )
    }
}

/// Rotation axis of a settling.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    Pitch,
    Roll,
}

impl std::str::FromStr for Axis {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "pitch" => Ok(Axis::Pitch),
            "roll" => Ok(Axis::Roll),
            o => Err(format!("unknown axis `{o}`, expected pitch or roll")),
        }
    }
}

/// What to add to the parks; every field is off by default.
#[derive(Clone, Debug, PartialEq)]
pub struct DisturbanceSpec {
    /// Peak rocking angle in roll and in pitch [deg]; 0: none.
    pub rocking_deg: f64,
    pub rocking_band_hz: (f64, f64),
    pub rocking_park: Park,
    /// Rock only during the first this many seconds of each park (None: the whole park).
    pub rocking_first_s: Option<f64>,
    /// Number of jolts per park and their peak acceleration [g].
    pub jolts: usize,
    pub jolt_g: f64,
    pub jolt_park: Park,
    /// Slow attitude change [deg] over `settling_s`, about `settling_axis`.
    pub settling_deg: f64,
    pub settling_s: f64,
    pub settling_axis: Axis,
    pub settling_park: Park,
    /// Height of the IMU above the rocking axis [m].
    pub lever_arm_m: f64,
    pub seed: u64,
}

impl Default for DisturbanceSpec {
    fn default() -> Self {
        Self {
            rocking_deg: 0.0,
            rocking_band_hz: (0.3, 1.0),
            rocking_park: Park::Both,
            rocking_first_s: None,
            jolts: 0,
            jolt_g: 0.01,
            jolt_park: Park::Both,
            settling_deg: 0.0,
            settling_s: 120.0,
            settling_axis: Axis::Pitch,
            settling_park: Park::Final,
            lever_arm_m: 3.0,
            seed: 1,
        }
    }
}

impl DisturbanceSpec {
    pub fn is_quiet(&self) -> bool {
        self.rocking_deg == 0.0 && self.jolts == 0 && self.settling_deg == 0.0
    }
}

/// Edges of every disturbance inside a park [s]: nothing in the first and last seconds, so
/// that a park still begins and ends at rest.
const MARGIN_S: f64 = 20.0;
const EDGE_S: f64 = 5.0;
const JOLT_S: f64 = 1.0;

/// One sinusoid of rocking between `t0` and `t1` with C² edges.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Sine {
    axis: Axis,
    amplitude_rad: f64,
    omega_rad_s: f64,
    phase_rad: f64,
    t0: f64,
    t1: f64,
}

/// A settling: `delta_rad` by a quintic smoothstep over `[t0, t0 + dur]`.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Ramp {
    axis: Axis,
    delta_rad: f64,
    t0: f64,
    dur: f64,
}

/// A jolt: horizontal displacement `d·sin⁴(π s)` along (north, east) and an attitude kick
/// of the same shape, s = (t − t0)/JOLT_S.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Jolt {
    t0: f64,
    displacement_m: [f64; 2],
    kick_rad: [f64; 2],
}

/// The realised disturbances of one flight plan.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Disturbances {
    sines: Vec<Sine>,
    ramps: Vec<Ramp>,
    jolts: Vec<Jolt>,
    pub lever_arm_m: f64,
    /// Times where the attitude may be disturbed (for the lever arm).
    active: Vec<(f64, f64)>,
}

/// A disturbance angle and its rate.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Angles {
    pub pitch: (f64, f64),
    pub roll: (f64, f64),
}

/// Quintic smoothstep value and derivative on [0, 1] (C²).
fn smooth(x: f64) -> (f64, f64) {
    if x <= 0.0 {
        return (0.0, 0.0);
    }
    if x >= 1.0 {
        return (1.0, 0.0);
    }
    let x2 = x * x;
    (
        x2 * x * (10.0 + x * (-15.0 + 6.0 * x)),
        30.0 * x2 * (1.0 - x) * (1.0 - x),
    )
}

/// `sin⁴(π s)` and its first two derivatives in s, zero outside [0, 1].
fn bump(s: f64) -> [f64; 3] {
    if !(0.0..=1.0).contains(&s) {
        return [0.0; 3];
    }
    let (sn, cs) = (std::f64::consts::PI * s).sin_cos();
    let p = std::f64::consts::PI;
    [
        sn.powi(4),
        4.0 * p * sn.powi(3) * cs,
        p * p * (12.0 * sn * sn * cs * cs - 4.0 * sn.powi(4)),
    ]
}

impl Disturbances {
    /// Realises `spec` in the parks `[0, initial_end]` and `[final_start, end]`.
    pub fn realise(
        spec: &DisturbanceSpec,
        initial_end_s: f64,
        final_start_s: f64,
        end_s: f64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(spec.seed ^ 0x5EED_D157);
        let mut out = Disturbances {
            lever_arm_m: spec.lever_arm_m,
            ..Default::default()
        };
        for (initial, a, b) in [(true, 0.0, initial_end_s), (false, final_start_s, end_s)] {
            let (a, b) = (a + MARGIN_S, b - MARGIN_S);
            if b - a < 4.0 * EDGE_S {
                continue;
            }
            if spec.rocking_deg > 0.0 && spec.rocking_park.includes(initial) {
                let t1 = spec
                    .rocking_first_s
                    .map_or(b, |f| (a - MARGIN_S + f).min(b));
                for axis in [Axis::Roll, Axis::Pitch] {
                    // Three incommensurate tones per axis; peak ≤ the configured angle.
                    for _ in 0..3 {
                        let f = rng.gen_range(spec.rocking_band_hz.0..=spec.rocking_band_hz.1);
                        out.sines.push(Sine {
                            axis,
                            amplitude_rad: spec.rocking_deg.to_radians() / 3.0,
                            omega_rad_s: 2.0 * std::f64::consts::PI * f,
                            phase_rad: rng.gen_range(0.0..std::f64::consts::TAU),
                            t0: a,
                            t1,
                        });
                    }
                }
                out.active.push((a, t1));
            }
            if spec.settling_deg != 0.0 && spec.settling_park.includes(initial) {
                let dur = spec.settling_s.min(b - a);
                let t0 = rng.gen_range(a..=(b - dur).max(a));
                out.ramps.push(Ramp {
                    axis: spec.settling_axis,
                    delta_rad: spec.settling_deg.to_radians(),
                    t0,
                    dur,
                });
                out.active.push((t0, t0 + dur));
            }
            if spec.jolts > 0 && spec.jolt_park.includes(initial) {
                for _ in 0..spec.jolts {
                    let t0 = rng.gen_range(a..(b - JOLT_S));
                    let dir = rng.gen_range(0.0..std::f64::consts::TAU);
                    // Peak of |d²/dt² sin⁴(πt/T)| is 4π²/T² (at the middle).
                    let peak = 4.0 * std::f64::consts::PI.powi(2) / (JOLT_S * JOLT_S);
                    let d = spec.jolt_g * crate::nav::earth::STANDARD_GRAVITY_M_S2 / peak;
                    let kick = rng.gen_range(-1.0..1.0) * 0.002f64.to_radians();
                    out.jolts.push(Jolt {
                        t0,
                        displacement_m: [d * dir.cos(), d * dir.sin()],
                        kick_rad: [kick, -0.5 * kick],
                    });
                    out.active.push((t0, t0 + JOLT_S));
                }
            }
        }
        out
    }

    pub fn is_empty(&self) -> bool {
        self.sines.is_empty() && self.ramps.is_empty() && self.jolts.is_empty()
    }

    /// Whether the attitude may change within `margin` of `t` (the lever arm matters).
    pub fn attitude_active(&self, t: f64, margin: f64) -> bool {
        self.active
            .iter()
            .any(|&(a, b)| t >= a - margin && t <= b + margin)
    }

    /// Pitch and roll added at `t`, with their rates.
    pub fn angles(&self, t: f64) -> Angles {
        let mut out = Angles::default();
        let mut add = |axis: Axis, v: f64, d: f64| {
            let slot = match axis {
                Axis::Pitch => &mut out.pitch,
                Axis::Roll => &mut out.roll,
            };
            slot.0 += v;
            slot.1 += d;
        };
        for s in &self.sines {
            if t <= s.t0 || t >= s.t1 {
                continue;
            }
            let (up, dup) = smooth((t - s.t0) / EDGE_S);
            let (down, ddown) = smooth((s.t1 - t) / EDGE_S);
            let env = up * down;
            let denv = (dup * down - up * ddown) / EDGE_S;
            let (sn, cs) = (s.omega_rad_s * t + s.phase_rad).sin_cos();
            add(
                s.axis,
                s.amplitude_rad * env * sn,
                s.amplitude_rad * (denv * sn + env * s.omega_rad_s * cs),
            );
        }
        for r in &self.ramps {
            let (v, d) = smooth((t - r.t0) / r.dur);
            add(r.axis, r.delta_rad * v, r.delta_rad * d / r.dur);
        }
        for j in &self.jolts {
            let b = bump((t - j.t0) / JOLT_S);
            add(
                Axis::Pitch,
                j.kick_rad[0] * b[0],
                j.kick_rad[0] * b[1] / JOLT_S,
            );
            add(
                Axis::Roll,
                j.kick_rad[1] * b[0],
                j.kick_rad[1] * b[1] / JOLT_S,
            );
        }
        out
    }

    /// The jolts' horizontal velocity and acceleration (north, east) at `t`.
    pub fn jolt_motion(&self, t: f64) -> ([f64; 2], [f64; 2]) {
        let (mut v, mut a) = ([0.0; 2], [0.0; 2]);
        for j in &self.jolts {
            let b = bump((t - j.t0) / JOLT_S);
            for i in 0..2 {
                v[i] += j.displacement_m[i] * b[1] / JOLT_S;
                a[i] += j.displacement_m[i] * b[2] / (JOLT_S * JOLT_S);
            }
        }
        (v, a)
    }
}

/// What a recorder does to the samples; every field off by default.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct RecorderFaults {
    /// Single samples dropped at random times in flight.
    pub dropped_samples: usize,
    /// A dropout in flight: `(start [s], length [s])` of samples missing.
    pub dropout: Option<(f64, f64)>,
    /// A block in flight whose six IMU channels read zero, timestamps intact.
    pub zero_block: Option<(f64, f64)>,
    /// Timestamp jitter, uniform in ±this [s].
    pub jitter_s: f64,
    /// A recorder hold in flight: `(start [s], length [s])` during which all six channels
    /// repeat the last record (a data-bus dropout papered over), timestamps intact.
    pub hold: Option<(f64, f64)>,
    /// One channel frozen at its last value: `(channel 0–5: gyro X, Y, Z, accel X, Y, Z,
    /// start [s], length [s])`.
    pub freeze: Option<(usize, f64, f64)>,
    /// Quantisation steps of the recorded outputs, as rates: gyro [rad/s], accel [m/s²]
    /// (increments are quantised in steps of these × the sample period). Applied first:
    /// holds and freezes repeat quantised values.
    pub lsb: Option<[f64; 2]>,
    pub seed: u64,
}

/// A recorder with faults applied sample by sample.
pub struct Recorder {
    faults: RecorderFaults,
    drops: Vec<usize>,
    rng: ChaCha8Rng,
    /// The last record written, which a hold or a freeze repeats.
    last: Option<([f64; 3], [f64; 3])>,
    /// What one quantisation step multiplies: 1 for rates, the period for increments.
    span: f64,
}

impl Recorder {
    /// Faults placed between `flight_from_s` and `flight_to_s` (taxi to taxi).
    pub fn new(
        faults: RecorderFaults,
        kind: crate::nav::samples::SampleKind,
        rate_hz: f64,
        flight_from_s: f64,
        flight_to_s: f64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(faults.seed ^ 0x0DE5_C0DE);
        let (a, b) = (
            to_usize(flight_from_s * rate_hz),
            to_usize(flight_to_s * rate_hz),
        );
        let mut drops: Vec<usize> = (0..faults.dropped_samples)
            .map(|_| rng.gen_range(a..b.max(a + 1)))
            .collect();
        drops.sort_unstable();
        Self {
            faults,
            drops,
            rng,
            last: None,
            span: match kind {
                crate::nav::samples::SampleKind::Rate => 1.0,
                crate::nav::samples::SampleKind::Increment => 1.0 / rate_hz,
            },
        }
    }

    /// Rounds the outputs to the recorder's steps.
    fn quantise(&self, gyro: &mut [f64; 3], accel: &mut [f64; 3]) {
        if let Some([g, a]) = self.faults.lsb {
            let round = |v: &mut f64, q: f64| *v = (*v / q).round() * q;
            gyro.iter_mut().for_each(|v| round(v, g * self.span));
            accel.iter_mut().for_each(|v| round(v, a * self.span));
        }
    }

    /// Applies the faults to sample `k` at `t_s`: `None` when it is not recorded.
    pub fn record(
        &mut self,
        k: usize,
        t_s: f64,
        gyro: &mut [f64; 3],
        accel: &mut [f64; 3],
    ) -> Option<f64> {
        if self.drops.binary_search(&k).is_ok() {
            return None;
        }
        let inside = |w: Option<(f64, f64)>| w.is_some_and(|(a, l)| t_s >= a && t_s < a + l);
        if inside(self.faults.dropout) {
            return None;
        }
        self.quantise(gyro, accel);
        if inside(self.faults.zero_block) {
            *gyro = [0.0; 3];
            *accel = [0.0; 3];
        }
        if let Some((g, a)) = self.last {
            if inside(self.faults.hold) {
                (*gyro, *accel) = (g, a);
            }
            if let Some((c, from, len)) = self.faults.freeze {
                if inside(Some((from, len))) {
                    match c {
                        0..=2 => gyro[c] = g[c],
                        _ => accel[c.min(5) - 3] = a[c.min(5) - 3],
                    }
                }
            }
        }
        self.last = Some((*gyro, *accel));
        let jitter = if self.faults.jitter_s > 0.0 {
            self.rng
                .gen_range(-self.faults.jitter_s..=self.faults.jitter_s)
        } else {
            0.0
        };
        Some(t_s + jitter)
    }
}

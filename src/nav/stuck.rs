//! Outputs that stopped changing, judged from each channel's own statistics
//! (docs/log-format.md, "Stuck channels, holds and dead channels").
//!
//! A run of L ≥ 10 bit-identical samples in one channel is judged only where the channel
//! has a noise floor: the white-noise density its third differences imply in the whole 1 s
//! blocks within ±10 s outside the run at least `noise_floor` — a density far beneath any inertial-grade
//! sensor's, so that a noise-free generator, whose only "noise" is float rounding, is never
//! judged (an exact repeat is no evidence there). It is **stuck** when either
//!
//! * the channel's own noise is unlikely to repeat a reading that long: `n · p̂^(L−1) ≤ α`
//!   (the expected number of such runs in an honest log of n samples), p̂ the probability that
//!   Gaussian noise of the channel's σ̂ repeats a reading of its step q̂ on a steady signal at
//!   mid-step — the most repeating case, since a moving signal only moves the reading — with
//!   σ̂ and q̂ read off the channel within ±10 s outside the run (0 for a float channel with
//!   noise, near 1 for a recorder whose step is many times its noise); or
//! * its release is a jump: the first change after the run is more than `jump_factor` times
//!   the largest change between consecutive samples within ±10 s outside it — the signal
//!   moved on while the channel held (what a coarse recorder's own repeats cannot show).
//!
//! Nothing another channel does enters the judgement.
//!
//! A **hold** is all six channels repeating together for at least `hold_samples`, judged by
//! the same rule over the six jointly (`n · (Π p̂_c)^(L−1) ≤ α`): what a recorder does when it
//! papers over a data-bus dropout with the last record. A **dead** channel is one constant over
//! the whole log while the baro altitude changes by more than `dead_baro_change_m`.

use super::samples::{SampleKind, Samples};
use crate::nav::count::to_usize;
use crate::nav::units::{DEG_PER_SQRT_H, MICRO_G};

/// The six IMU channels, in the order the checks index them.
pub const CHANNELS: [&str; 6] = [
    "gyro_x", "gyro_y", "gyro_z", "accel_x", "accel_y", "accel_z",
];

/// Tuning of the stuck, hold and dead rules; every value configurable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StuckOptions {
    /// Runs shorter than this are never judged (a float32 recorder repeats now and then).
    pub min_run_samples: usize,
    /// The rule's bound on the expected number of such runs in an honest log (α).
    pub false_alarm: f64,
    /// The neighbourhood on each side of a run that p̂ and the noise floor come from [s].
    pub window_s: f64,
    /// The blocks the neighbourhood is read in [s]: its noise, steps and repeats per block.
    pub block_s: f64,
    /// Noise densities below which a channel has no noise floor: gyro [rad/√s], accel
    /// [m/s²/√Hz]. Defaults 1e-4 °/√h and 1 µg/√Hz: 20× and 10× below the navigation class.
    pub noise_floor: [f64; 2],
    /// A channel whose step is more than this many σ of its noise is judged by the jump
    /// alone (its own repeats cannot tell a stop from a steady signal).
    pub max_step_ratio: f64,
    /// A run released by a change this many times the channel's largest nearby is stuck.
    pub jump_factor: f64,
    /// All six channels repeating together this many samples or more: judged as a hold.
    pub hold_samples: usize,
    /// A channel constant over the whole log while the baro altitude changes by more than
    /// this is dead [m].
    pub dead_baro_change_m: f64,
}

impl Default for StuckOptions {
    fn default() -> Self {
        Self {
            min_run_samples: 10,
            false_alarm: 1e-3,
            window_s: 10.0,
            block_s: 1.0,
            noise_floor: [1e-4 * DEG_PER_SQRT_H, MICRO_G],
            max_step_ratio: 1.5,
            jump_factor: 4.0,
            hold_samples: 10,
            dead_baro_change_m: 100.0,
        }
    }
}

/// A run of bit-identical samples `first..=last`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Run {
    pub first: usize,
    pub last: usize,
}

impl Run {
    pub fn len(&self) -> usize {
        self.last + 1 - self.first
    }

    pub fn is_empty(&self) -> bool {
        self.last < self.first
    }

    fn covers(&self, other: &Run) -> bool {
        self.first <= other.first && other.last <= self.last
    }
}

/// What the rules found wrong; the caller words it with the samples' times.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Finding {
    /// By its own noise's repeat probability p̂.
    Stuck {
        channel: usize,
        run: Run,
        p_hat: f64,
    },
    /// Released by a jump of `step` where the channel's largest change nearby is `max_step`
    /// (as rates).
    Released {
        channel: usize,
        run: Run,
        step: f64,
        max_step: f64,
    },
    Dead {
        channel: usize,
        baro_change_m: f64,
    },
}

/// One channel's samples as rates, with what the rule reads of them.
struct Channel<'a> {
    s: &'a Samples,
    c: usize,
    /// To rates: 1, or the sample rate for increments.
    scale: f64,
    per_block: usize,
    /// Each block's statistics, computed when first asked for.
    blocks: Vec<Option<BlockStats>>,
}

/// What the rule reads of a channel within ±window outside a run.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Neighbourhood {
    /// The channel has a noise floor there.
    noisy: bool,
    /// p̂: the chance its noise repeats a reading.
    p_hat: f64,
    /// The largest change between consecutive samples there (as rates).
    max_step: f64,
}

impl<'a> Channel<'a> {
    fn new(s: &'a Samples, c: usize, per_block: usize) -> Self {
        let scale = match s.kind {
            SampleKind::Rate => 1.0,
            SampleKind::Increment => s.rate_hz,
        };
        Self {
            s,
            c,
            scale,
            per_block,
            blocks: vec![None; s.len() / per_block.max(1)],
        }
    }

    /// Sample k as a rate.
    fn x(&self, k: usize) -> f64 {
        channel_value(self.s, k, self.c) * self.scale
    }

    /// The third difference ending at sample k ≥ 3, as a rate.
    fn third_difference(&self, k: usize) -> f64 {
        self.x(k) - 3.0 * self.x(k - 1) + 3.0 * self.x(k - 2) - self.x(k - 3)
    }

    /// What the channel shows in the whole blocks within `window` samples outside `run`.
    /// The noise floor: the white-noise density its third differences imply there
    /// (σ = E|Δ³| / (√20 · √(2/π))) at or above `floor`. p̂: the noise model's repeat
    /// probability for q̂ = the smallest change between consecutive samples and σ̂ from
    /// below (the steadiest block's E[Δ³²]/20 less q̂²/12), and at least the largest share of
    /// repeats in any block there; 1 where q̂ > `max_step_ratio` σ̂ (a coarse recorder, or a
    /// channel that never changes there, repeats at will).
    fn around(
        &mut self,
        run: &Run,
        window: usize,
        floor: f64,
        max_step_ratio: f64,
    ) -> Neighbourhood {
        let n = self.s.len();
        let lo = run.first.saturating_sub(window);
        let hi = (run.last + 1 + window).min(n);
        let b = self.per_block;
        let blocks_before = lo.div_ceil(b)..run.first / b;
        let blocks_after = (run.last + 1).div_ceil(b)..hi / b;
        let stats: Vec<BlockStats> = blocks_before
            .chain(blocks_after)
            .filter_map(|block| self.block(block))
            .collect();
        let differences = stats.len() * (b - 3);
        let sigma_mean = if differences == 0 {
            0.0
        } else {
            stats.iter().map(|t| t.d3_abs_sum).sum::<f64>() / differences as f64 / WHITE_MEAN_ABS_D3
        };
        let noisy = sigma_mean / self.s.rate_hz.sqrt() >= floor;
        let max_step = stats.iter().map(|t| t.max_step).fold(0.0, f64::max);
        let min_step = stats
            .iter()
            .map(|t| t.min_step)
            .fold(f64::INFINITY, f64::min);
        // The noise from below, so p̂ from above: the steadiest block's variance less the
        // step's own q²/12 (Sheppard; a signal sweeping a coarse recorder through its steps
        // leaves about that much and no more). A step more than
        // `max_step_ratio` σ: the recorder holds a reading honestly while its signal is
        // steady, which its own noise cannot tell from a stop — 1, only a jump tells then.
        let q = if min_step.is_finite() { min_step } else { 0.0 };
        let scatter = stats.iter().map(|t| t.d3_var).fold(f64::INFINITY, f64::min);
        let sigma = (scatter - q * q / 12.0).max(0.0).sqrt();
        let ratio = if min_step.is_finite() && sigma > 0.0 {
            min_step / sigma
        } else {
            f64::INFINITY
        };
        let model = if ratio <= max_step_ratio {
            noise_repeat_probability(ratio)
        } else {
            1.0
        };
        // Never below what the channel shows: its most repeating block.
        let shown = stats.iter().map(|t| t.repeat_rate).fold(0.0, f64::max);
        let p_hat = model.max(shown);
        Neighbourhood {
            noisy,
            p_hat,
            max_step,
        }
    }

    /// The statistics of block `block` (samples `block·b .. (block+1)·b`).
    fn block(&mut self, block: usize) -> Option<BlockStats> {
        if let Some(Some(cached)) = self.blocks.get(block) {
            return Some(*cached);
        }
        let b = self.per_block;
        let from = block * b;
        if from + b > self.s.len() {
            return None;
        }
        let x = |k: usize| self.x(k);
        let steps = (from + 1..from + b).map(|k| (x(k) - x(k - 1)).abs());
        let (min_step, max_step) = steps
            .filter(|d| *d > 0.0)
            .fold((f64::INFINITY, 0.0f64), |(lo, hi), d| {
                (lo.min(d), hi.max(d))
            });
        let repeats = (from + 1..from + b).filter(|&k| x(k) == x(k - 1)).count();
        let (d3_abs_sum, d3_square_sum) = (from + 3..from + b)
            .map(|k| self.third_difference(k))
            .fold((0.0, 0.0), |(a, q), d| (a + d.abs(), q + d * d));
        let stats = BlockStats {
            d3_abs_sum,
            d3_var: d3_square_sum / (20 * (b - 3)) as f64,
            min_step,
            max_step,
            repeat_rate: repeats as f64 / (b - 1) as f64,
        };
        if let Some(slot) = self.blocks.get_mut(block) {
            *slot = Some(stats);
        }
        Some(stats)
    }

    /// The first change after `run` (as rates), if the log goes on.
    fn release_step(&self, run: &Run) -> Option<f64> {
        (run.last + 1 < self.s.len()).then(|| (self.x(run.last + 1) - self.x(run.last)).abs())
    }
}

/// Channel `c` (0–5: gyro X, Y, Z, accel X, Y, Z, the order of [`CHANNELS`]) of sample k,
/// as recorded.
pub fn channel_value(s: &Samples, k: usize, c: usize) -> f64 {
    if c < 3 {
        s.gyro[k][c]
    } else {
        s.accel[k][c - 3]
    }
}

/// The maximal runs of bit-identical values of at least `min` samples, by `same(k)`: whether
/// sample k repeats sample k − 1.
fn runs(len: usize, min: usize, same: impl Fn(usize) -> bool) -> Vec<Run> {
    let mut out = Vec::new();
    let mut first = 0;
    for k in 1..=len {
        if k < len && same(k) {
            continue;
        }
        if k - first >= min.max(2) {
            out.push(Run { first, last: k - 1 });
        }
        first = k;
    }
    out
}

/// Whether the rule's bound is met for a run of `len` samples (`len − 1` repeats):
/// `n · p^(len−1) ≤ α`, in logarithms (the power underflows).
fn improbable(n: usize, p: f64, len: usize, alpha: f64) -> bool {
    p < 1.0 && (n as f64).ln() + len.saturating_sub(1) as f64 * p.ln() <= alpha.ln()
}

/// The expected number of runs of `len` samples in an honest log of `n`: `n · p^(len−1)`.
pub fn expected_runs(n: usize, p: f64, len: usize) -> f64 {
    n as f64 * p.powf(len.saturating_sub(1) as f64)
}

/// E|Δ³| of white noise of unit σ: √20 · √(2/π).
const WHITE_MEAN_ABS_D3: f64 = 3.568_248;

/// What the rule reads of one 1 s block of a channel (as rates): its third differences'
/// mean square, the smallest and largest nonzero |Δ¹| among its own consecutive samples, and
/// its share of repeats.
#[derive(Clone, Copy, Debug, PartialEq)]
struct BlockStats {
    /// Σ|Δ³| over its third differences (the noise floor's).
    d3_abs_sum: f64,
    /// Its noise variance and its quantisation's, from E[Δ³²] / 20 (white noise of σ has
    /// E[Δ³²] = 20σ²; a smooth signal's own Δ³ at the sample scale is far below).
    d3_var: f64,
    min_step: f64,
    max_step: f64,
    /// The share of its samples that repeat their predecessor.
    repeat_rate: f64,
}

/// The probability that Gaussian noise of σ repeats a reading quantised in steps of q on a
/// steady signal at mid-step: Σ_j P_j², P_j the chance of step j, for r = q/σ.
pub fn noise_repeat_probability(r: f64) -> f64 {
    if !r.is_finite() || r > 40.0 {
        return 1.0;
    }
    if r < 1e-3 {
        // The continuum limit: each P_j ≈ r·φ(jr), Σ P_j² ≈ r/(2√π).
        return r / (2.0 * std::f64::consts::PI.sqrt());
    }
    let half = to_usize((8.0 / r).ceil()) + 1;
    (0..=half)
        .map(|j| {
            let p = normal_cdf((j as f64 + 0.5) * r) - normal_cdf((j as f64 - 0.5) * r);
            if j == 0 { p * p } else { 2.0 * p * p }
        })
        .sum::<f64>()
        .min(1.0)
}

/// Φ(x) by the complementary error function of W. J. Cody's rational form as given in
/// Numerical Recipes (`erfcc`, relative error below 1.2e-7 everywhere).
fn normal_cdf(x: f64) -> f64 {
    let z = (x / std::f64::consts::SQRT_2).abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.26551223
        + t * (1.00002368
            + t * (0.37409196
                + t * (0.09678418
                    + t * (-0.18628806
                        + t * (0.27886807
                            + t * (-1.13520398
                                + t * (1.48851587 + t * (-0.82215223 + t * 0.17087277))))))));
    let erfc = t * poly.exp();
    if x >= 0.0 {
        1.0 - 0.5 * erfc
    } else {
        0.5 * erfc
    }
}

/// The judge of one log's samples.
pub struct Judge<'a> {
    s: &'a Samples,
    opts: StuckOptions,
    channels: Vec<Channel<'a>>,
    window: usize,
}

impl<'a> Judge<'a> {
    pub fn new(s: &'a Samples, opts: &StuckOptions) -> Self {
        let per_block = to_usize((opts.block_s * s.rate_hz).round()).max(8);
        Self {
            s,
            opts: *opts,
            channels: (0..6).map(|c| Channel::new(s, c, per_block)).collect(),
            window: to_usize((opts.window_s * s.rate_hz).round()).max(per_block),
        }
    }

    /// What channel `c` shows around `run`; `None` where it has no noise floor there.
    fn noisy_neighbourhood(&mut self, c: usize, run: &Run) -> Option<Neighbourhood> {
        let floor = self.opts.noise_floor[c / 3];
        let window = self.window;
        let ratio = self.opts.max_step_ratio;
        let around = self.channels.get_mut(c)?.around(run, window, floor, ratio);
        around.noisy.then_some(around)
    }

    /// Recorder holds: runs where all six channels repeat together that the joint rule
    /// marks (`n · (Π p̂_c)^(L−1) ≤ α`, the channels' repeats taken as independent), in log
    /// order.
    pub fn holds(&mut self) -> Vec<Run> {
        let s = self.s;
        let joint = runs(s.len(), self.opts.hold_samples, |k| {
            s.gyro[k] == s.gyro[k - 1] && s.accel[k] == s.accel[k - 1]
        });
        let mut out = Vec::new();
        for run in joint {
            let p: f64 = (0..6)
                .map(|c| self.noisy_neighbourhood(c, &run).map_or(1.0, |h| h.p_hat))
                .product();
            if improbable(s.len(), p, run.len(), self.opts.false_alarm) {
                out.push(run);
            }
        }
        out
    }

    /// The first stuck or dead channel, skipping runs that lie within one of `holds`.
    pub fn stuck_or_dead(&mut self, holds: &[Run]) -> Option<Finding> {
        let s = self.s;
        let n = s.len();
        let baro = s
            .baro_alt_m
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &h| {
                (lo.min(h), hi.max(h))
            });
        for c in 0..6 {
            let ch_runs = runs(n, self.opts.min_run_samples, |k| {
                channel_value(s, k, c) == channel_value(s, k - 1, c)
            });
            for run in ch_runs {
                if run.len() == n {
                    let change = baro.1 - baro.0;
                    if change > self.opts.dead_baro_change_m {
                        return Some(Finding::Dead {
                            channel: c,
                            baro_change_m: change,
                        });
                    }
                    continue;
                }
                if holds.iter().any(|h| h.covers(&run)) {
                    continue;
                }
                let Some(around) = self.noisy_neighbourhood(c, &run) else {
                    continue;
                };
                if improbable(n, around.p_hat, run.len(), self.opts.false_alarm) {
                    return Some(Finding::Stuck {
                        channel: c,
                        run,
                        p_hat: around.p_hat,
                    });
                }
                let step = self.channels.get(c).and_then(|ch| ch.release_step(&run));
                if let Some(step) = step {
                    if around.max_step > 0.0 && step > self.opts.jump_factor * around.max_step {
                        return Some(Finding::Released {
                            channel: c,
                            run,
                            step,
                            max_step: around.max_step,
                        });
                    }
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_noise_repeat_probability_is_the_sum_of_squared_step_chances() {
        // r → 0: r/(2√π); r = 2: P₀ = 0.6827, P±1 = 0.1573, P±2 = 0.0013.
        assert!(
            (noise_repeat_probability(1e-4) - 1e-4 / (2.0 * std::f64::consts::PI.sqrt())).abs()
                < 1e-9
        );
        let p = noise_repeat_probability(2.0);
        let expect = 0.682_689f64.powi(2) + 2.0 * 0.157_305f64.powi(2) + 2.0 * 0.001_318f64.powi(2);
        assert!((p - expect).abs() < 1e-5, "{p} vs {expect}");
        assert_eq!(noise_repeat_probability(100.0), 1.0);
    }

    #[test]
    fn runs_are_maximal_and_at_least_the_minimum() {
        let x = [1, 1, 1, 2, 3, 3, 3, 3, 4, 4];
        let r = runs(x.len(), 3, |k| x[k] == x[k - 1]);
        assert_eq!(r, [Run { first: 0, last: 2 }, Run { first: 4, last: 7 }]);
    }

    #[test]
    fn the_bound_is_n_p_to_the_l_and_a_certain_repeat_never_meets_it() {
        assert!(improbable(1_000, 0.5, 21, 1e-3)); // 1000 / 2^20 ≈ 9.5e-4
        assert!(!improbable(1_000, 0.5, 20, 1e-3)); // ≈ 1.9e-3
        assert!((expected_runs(1_000, 0.5, 21) - 1000.0 / 1048576.0).abs() < 1e-12);
        assert!(!improbable(usize::MAX, 1.0, usize::MAX, 1e-3));
        assert!(improbable(10, 0.0, 10, 1e-3));
    }
}

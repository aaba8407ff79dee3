//! Smooth scalar channels of time: a level plus non-overlapping ramps, each a C³ smoothstep,
//! so the channel, its first and second derivatives and its time integral are all exact and
//! continuous (method.md §11: accelerations, angular rates and their derivatives continuous).

/// One transition of a channel by `delta` over `[t0_s, t0_s + dur_s]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ramp {
    pub t0_s: f64,
    pub dur_s: f64,
    pub delta: f64,
}

/// A channel evaluated at one time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ChannelValue {
    pub value: f64,
    /// First time derivative.
    pub d1: f64,
    /// Second time derivative.
    pub d2: f64,
    /// Integral of the value from t = 0.
    pub integral: f64,
}

/// The C³ smoothstep `s(x) = 35x⁴ − 84x⁵ + 70x⁶ − 20x⁷` on [0, 1]: value, s', s'' and
/// ∫₀ˣ s (which reaches 1/2 at x = 1).
#[inline(always)]
fn smoothstep(x: f64) -> [f64; 4] {
    let x2 = x * x;
    let x3 = x2 * x;
    let x4 = x2 * x2;
    let s = x4 * (35.0 + x * (-84.0 + x * (70.0 - 20.0 * x)));
    let omx = 1.0 - x;
    let d1 = 140.0 * x3 * omx * omx * omx;
    let d2 = x2 * (420.0 + x * (-1680.0 + x * (2100.0 - 840.0 * x)));
    let int = x4 * x * (7.0 + x * (-14.0 + x * (10.0 - 2.5 * x)));
    [s, d1, d2, int]
}

/// A scalar channel: `initial` before its first ramp, then its ramps in time order.
#[derive(Clone, Debug, PartialEq)]
pub struct Channel {
    ramps: Vec<Ramp>,
    /// The level after ramp i − 1 (index 0: the initial level), exactly as scheduled, so that
    /// holds are exact (a hold at zero is 0.0, not a rounding residue of a sum of deltas).
    levels: Vec<f64>,
    /// Σ delta·(t0 + dur/2) of ramps before index i (integral bookkeeping).
    cum_moment: Vec<f64>,
    level: f64,
    busy_until_s: f64,
}

impl Channel {
    pub fn new(initial: f64) -> Self {
        Self {
            ramps: Vec::new(),
            levels: vec![initial],
            cum_moment: vec![0.0],
            level: initial,
            busy_until_s: f64::NEG_INFINITY,
        }
    }

    /// The level after all ramps scheduled so far.
    pub fn level(&self) -> f64 {
        self.level
    }

    /// When the last scheduled ramp ends.
    pub fn busy_until_s(&self) -> f64 {
        self.busy_until_s
    }

    /// Schedules a smooth transition to `level` over `[t0_s, t0_s + dur_s]`. Ramps of one
    /// channel never overlap (a profile-construction error otherwise, hence the panic).
    pub fn ramp_to(&mut self, t0_s: f64, dur_s: f64, level: f64) {
        assert!(dur_s > 0.0, "ramp duration must be positive");
        assert!(
            t0_s >= self.busy_until_s - 1e-9,
            "ramp at {t0_s} s overlaps the previous one ending at {} s",
            self.busy_until_s
        );
        let delta = level - self.level;
        let ramp = Ramp { t0_s, dur_s, delta };
        self.ramps.push(ramp);
        let last_m = *self.cum_moment.last().unwrap_or(&0.0);
        self.levels.push(level);
        self.cum_moment.push(last_m + delta * (t0_s + 0.5 * dur_s));
        self.level = level;
        self.busy_until_s = t0_s + dur_s;
    }

    /// Value, derivatives and integral (from t = 0) at `t_s`.
    pub fn eval(&self, t_s: f64) -> ChannelValue {
        // Ramps starting at or before t: all but possibly the last have finished.
        let i = self.ramps.partition_point(|r| r.t0_s <= t_s);
        let (done, active) = match i {
            0 => (0, None),
            _ => {
                let r = &self.ramps[i - 1];
                if t_s >= r.t0_s + r.dur_s {
                    (i, None)
                } else {
                    (i - 1, Some(r))
                }
            }
        };
        // ∫ = initial·t + Σ_done delta_j (t − t0_j − dur_j/2) = level·t − Σ_done delta_j (t0_j + dur_j/2).
        let level = self.levels[done];
        let mut out = ChannelValue {
            value: level,
            d1: 0.0,
            d2: 0.0,
            integral: level * t_s - self.cum_moment[done],
        };
        if let Some(r) = active {
            let x = (t_s - r.t0_s) / r.dur_s;
            let [s, d1, d2, int] = smoothstep(x);
            out.value += r.delta * s;
            out.d1 = r.delta * d1 / r.dur_s;
            out.d2 = r.delta * d2 / (r.dur_s * r.dur_s);
            out.integral += r.delta * r.dur_s * int;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn channel() -> Channel {
        let mut c = Channel::new(2.0);
        c.ramp_to(10.0, 5.0, 7.0);
        c.ramp_to(20.0, 8.0, -1.0);
        c.ramp_to(28.0, 2.0, 0.5);
        c
    }

    #[test]
    fn derivatives_match_central_differences() {
        let c = channel();
        let h = 1e-4;
        for i in 0..400 {
            let t = i as f64 * 0.0917;
            let v = c.eval(t);
            let d1 = (c.eval(t + h).value - c.eval(t - h).value) / (2.0 * h);
            let d2 = (c.eval(t + h).d1 - c.eval(t - h).d1) / (2.0 * h);
            let di = (c.eval(t + h).integral - c.eval(t - h).integral) / (2.0 * h);
            assert!((v.d1 - d1).abs() < 1e-6, "t={t}");
            assert!((v.d2 - d2).abs() < 1e-5, "t={t}");
            assert!((v.value - di).abs() < 1e-7, "t={t}");
        }
    }

    #[test]
    fn the_integral_matches_quadrature_and_levels_hold_between_ramps() {
        let c = channel();
        let n = 200_000;
        let t_end = 40.0;
        let h = t_end / n as f64;
        let mut sum = 0.0;
        for i in 0..n {
            sum += c.eval((i as f64 + 0.5) * h).value * h;
        }
        assert!((sum - c.eval(t_end).integral).abs() < 1e-6);
        assert_eq!(c.eval(17.0).value, 7.0);
        assert_eq!(c.eval(50.0).value, 0.5);
        assert_eq!(c.eval(-1.0).value, 2.0);
    }

    #[test]
    #[should_panic(expected = "overlaps")]
    fn overlapping_ramps_are_refused() {
        let mut c = Channel::new(0.0);
        c.ramp_to(0.0, 10.0, 1.0);
        c.ramp_to(5.0, 1.0, 2.0);
    }
}

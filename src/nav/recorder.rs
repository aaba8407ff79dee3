//! What recorders do to a log, checked before anything is estimated (docs/robust-alignment.md
//! §4): timestamps on the nominal grid within a jitter tolerance, short gaps bridged by a
//! least-squares cubic through the neighbouring samples where their fit bounds the
//! interpolation error (not through a roll-in), recorder holds (all six channels repeating
//! the last record) bridged the same way, and outputs that no working IMU produces — all six
//! channels zero, a channel stuck or dead by its own statistics ([`super::stuck`]), values
//! beyond the sensor's range — refused with the samples named.
//!
//! Samples are indexed from 0 (the first data row); `t_s` is relative to the log's clock.

use super::samples::{SampleKind, Samples};
use super::stuck::{CHANNELS, Finding, Judge, Run, StuckOptions, channel_value, expected_runs};
use crate::nav::count::to_i64;
use std::borrow::Cow;

/// Tolerances; every value configurable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecorderOptions {
    /// Longest gap bridged [s].
    pub max_gap_s: f64,
    /// Timestamp jitter accepted, as a fraction of the sample period.
    pub jitter_fraction: f64,
    /// The stuck, hold and dead rules.
    pub stuck: StuckOptions,
    /// Sensor ranges: |ω| [rad/s], |f| [m/s²] per axis.
    pub gyro_range_rad_s: f64,
    pub accel_range_m_s2: f64,
    /// Largest interpolation error bound accepted for a bridge, as rates [rad/s], [m/s²].
    pub max_bridge_error: [f64; 2],
}

impl Default for RecorderOptions {
    fn default() -> Self {
        Self {
            max_gap_s: 1.0,
            jitter_fraction: 0.01,
            stuck: StuckOptions::default(),
            gyro_range_rad_s: 400f64.to_radians(),
            accel_range_m_s2: 20.0 * super::earth::STANDARD_GRAVITY_M_S2,
            max_bridge_error: [1e-3, 0.05],
        }
    }
}

/// Why samples had to be interpolated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GapCause {
    /// Time stamps skipped slots: the samples never reached the log.
    Dropout,
    /// The recorder repeated its last record on all six channels (a data-bus dropout papered
    /// over): the copies were replaced.
    Hold,
}

/// One bridged gap: samples `first..first + missing` of the regular grid were interpolated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gap {
    pub first: usize,
    pub missing: usize,
    /// Bound of the interpolation error, as rates: gyro [rad/s], accel [m/s²].
    pub error_bound: [f64; 2],
    pub cause: GapCause,
    /// The log's time of the first interpolated sample [s].
    pub t_s: f64,
}

impl Gap {
    pub fn duration_s(&self, rate_hz: f64) -> f64 {
        self.missing as f64 / rate_hz
    }

    /// The gap in words, for messages: "a gap of 12 samples", "a recorder hold of 12 samples".
    pub fn what(&self) -> String {
        match self.cause {
            GapCause::Dropout => format!("a gap of {} samples", self.missing),
            GapCause::Hold => format!("a recorder hold of {} samples", self.missing),
        }
    }
}

/// Why a log's samples cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RecorderError {
    #[error(
        "sample {index} (t = {t_s} s) is off the {rate_hz} Hz grid by {off_s:.2e} s, more than the jitter tolerance {tolerance_s:.2e} s"
    )]
    OffGrid {
        index: usize,
        t_s: f64,
        rate_hz: f64,
        off_s: f64,
        tolerance_s: f64,
    },
    #[error(
        "{missing} samples missing in gaps against {samples} recorded: more than 1 % of the log would be invented"
    )]
    TooManyGaps { missing: usize, samples: usize },
    #[error("time goes backwards or repeats at sample {index} (t = {t_s} s)")]
    Backwards { index: usize, t_s: f64 },
    #[error(
        "gap of {missing} samples ({duration_s:.3} s) before sample {index} (t = {t_s} s): longer than the {max_s} s bridged"
    )]
    GapTooLong {
        index: usize,
        t_s: f64,
        missing: usize,
        duration_s: f64,
        max_s: f64,
    },
    #[error(
        "gap of {missing} samples before sample {index} (t = {t_s} s) cannot be bridged: {why}"
    )]
    Unbridgeable {
        index: usize,
        t_s: f64,
        missing: usize,
        why: String,
    },
    #[error(
        "samples {first}..={last} (t = {t_first_s}–{t_last_s} s) read zero on all six IMU channels: the recorder filled a dropout"
    )]
    ZeroFilled {
        first: usize,
        last: usize,
        t_first_s: f64,
        t_last_s: f64,
    },
    #[error(
        "{channel} is stuck at {value} over samples {first}..={last} (t = {t_first_s}–{t_last_s} s): {samples} identical readings {why}"
    )]
    Stuck {
        channel: &'static str,
        value: f64,
        first: usize,
        last: usize,
        t_first_s: f64,
        t_last_s: f64,
        samples: usize,
        /// What gives it away, in words: the channel's own repeat probability, or the jump
        /// that released it.
        why: String,
    },
    #[error(
        "{channel} is dead: it reads {value} over the whole log while the baro altitude changes by {baro_change_m:.0} m"
    )]
    Dead {
        channel: &'static str,
        value: f64,
        baro_change_m: f64,
    },
    #[error(
        "samples {first}..={last} (t = {t_first_s}–{t_last_s} s) repeat all six IMU channels bit for bit: a recorder hold of {duration_s:.3} s, longer than the {max_s} s bridged"
    )]
    HoldTooLong {
        first: usize,
        last: usize,
        t_first_s: f64,
        t_last_s: f64,
        duration_s: f64,
        max_s: f64,
    },
    #[error(
        "the recorder hold at samples {first}..={last} (t = {t_first_s}–{t_last_s} s) cannot be bridged: {why}"
    )]
    HoldUnbridgeable {
        first: usize,
        last: usize,
        t_first_s: f64,
        t_last_s: f64,
        why: String,
    },
    #[error(
        "{channel} reads {value} at sample {index} (t = {t_s} s), beyond the sensor's range {range}"
    )]
    OutOfRange {
        channel: &'static str,
        value: f64,
        index: usize,
        t_s: f64,
        range: f64,
    },
}

/// Checks the outputs and the time grid; bridges short gaps. Returns the samples on the
/// regular grid (borrowed when nothing was bridged) and the gaps.
pub fn regularise<'a>(
    s: &'a Samples,
    opts: &RecorderOptions,
) -> Result<(Cow<'a, Samples>, Vec<Gap>), RecorderError> {
    let bridges = plan_bridges(s, opts)?;
    if bridges.is_empty() {
        return Ok((Cow::Borrowed(s), Vec::new()));
    }
    let mut out = s.clone();
    let gaps = apply_bridges(&mut out, bridges);
    Ok((Cow::Owned(out), gaps))
}

/// [`regularise`] on samples the caller owns, without a second copy of them: the bridges
/// (at most 1 % of the log) are computed first, then the samples are moved up in place to
/// make room for them. The memory a job takes is then the log's samples and that 1 %.
pub fn regularise_in_place(
    s: &mut Samples,
    opts: &RecorderOptions,
) -> Result<Vec<Gap>, RecorderError> {
    let bridges = plan_bridges(s, opts)?;
    if bridges.is_empty() {
        return Ok(Vec::new());
    }
    Ok(apply_bridges(s, bridges))
}

/// Where a bridge's interpolated samples go in the log as read.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Place {
    /// Inserted before sample `index` (a gap in the time stamps).
    Before(usize),
    /// Written over samples `from..from + fill.len()` (a hold's copies).
    Over(usize),
}

/// One gap's or hold's interpolated samples.
struct Bridge {
    place: Place,
    /// Index of the first interpolated sample on the regular grid.
    grid_first: usize,
    fill: Samples,
    error_bound: [f64; 2],
}

/// Checks the outputs and the grid, and computes every bridge from the samples as read.
fn plan_bridges(s: &Samples, opts: &RecorderOptions) -> Result<Vec<Bridge>, RecorderError> {
    let holds = check_plausible(s, opts)?;
    let slots = grid_slots(s, opts)?;
    let mut bridges = plan_holds(s, &slots, &holds, opts)?;
    let holes: Vec<(usize, usize)> = slots
        .windows(2)
        .enumerate()
        .filter_map(|(k, w)| {
            let missing = usize::try_from(w[1] - w[0] - 1).ok()?;
            (missing > 0).then_some((k + 1, missing))
        })
        .collect();
    if holes.is_empty() {
        return Ok(bridges);
    }
    // Bridging must never multiply the work a log makes: at most 1 % of it invented.
    let tau = 1.0 / s.rate_hz;
    let within = |m: usize| within_gap_limit(m, s.rate_hz, opts);
    let held: usize = bridges.iter().map(|b| b.fill.len()).sum();
    let invented: usize = holes.iter().map(|b| b.1).sum::<usize>() + held;
    if holes.iter().all(|b| within(b.1)) && invented > (s.len() / 100).max(100) {
        return Err(RecorderError::TooManyGaps {
            missing: invented,
            samples: s.len(),
        });
    }
    for &(index, missing) in &holes {
        let t_s = s.t_s[index];
        if !within(missing) {
            return Err(RecorderError::GapTooLong {
                index,
                t_s,
                missing,
                duration_s: missing as f64 * tau,
                max_s: opts.max_gap_s,
            });
        }
        let neighbours = Neighbours {
            before: index.saturating_sub(FIT_SIDE)..index,
            after: index..index + FIT_SIDE,
        };
        let (fill, error_bound) = neighbours
            .clear_of(&holds)
            .and_then(|()| bridge(s, &slots, &neighbours, missing, opts))
            .map_err(|why| RecorderError::Unbridgeable {
                index,
                t_s,
                missing,
                why,
            })?;
        bridges.push(Bridge {
            place: Place::Before(index),
            grid_first: grid_index(slots[index - 1]) + 1,
            fill,
            error_bound,
        });
    }
    bridges.sort_by_key(|b| b.grid_first);
    Ok(bridges)
}

/// Whether `missing` samples are within the longest gap bridged.
fn within_gap_limit(missing: usize, rate_hz: f64, opts: &RecorderOptions) -> bool {
    let tau = 1.0 / rate_hz;
    missing as f64 * tau <= opts.max_gap_s + 0.5 * tau
}

/// A grid slot as an index of the regular grid (slots count from the first sample's 0).
fn grid_index(slot: i64) -> usize {
    usize::try_from(slot).unwrap_or(0)
}

/// The bridges that replace each hold's copies (every sample of the run after its first,
/// which is the last record the recorder really had): refused when longer than the gap limit.
fn plan_holds(
    s: &Samples,
    slots: &[i64],
    holds: &[Run],
    opts: &RecorderOptions,
) -> Result<Vec<Bridge>, RecorderError> {
    let mut bridges = Vec::with_capacity(holds.len());
    for h in holds {
        let copies = h.len() - 1;
        let refuse = |why: String| RecorderError::HoldUnbridgeable {
            first: h.first,
            last: h.last,
            t_first_s: s.t_s[h.first],
            t_last_s: s.t_s[h.last],
            why,
        };
        if !within_gap_limit(copies, s.rate_hz, opts) {
            return Err(RecorderError::HoldTooLong {
                first: h.first,
                last: h.last,
                t_first_s: s.t_s[h.first],
                t_last_s: s.t_s[h.last],
                duration_s: copies as f64 / s.rate_hz,
                max_s: opts.max_gap_s,
            });
        }
        if usize::try_from(slots[h.last] - slots[h.first]).ok() != Some(copies) {
            return Err(refuse("its time stamps skip slots too".into()));
        }
        let neighbours = Neighbours {
            before: (h.first + 1).saturating_sub(FIT_SIDE)..h.first + 1,
            after: h.last + 1..h.last + 1 + FIT_SIDE,
        };
        let others: Vec<Run> = holds.iter().filter(|o| *o != h).copied().collect();
        let (fill, error_bound) = neighbours
            .clear_of(&others)
            .and_then(|()| bridge(s, slots, &neighbours, copies, opts))
            .map_err(refuse)?;
        bridges.push(Bridge {
            place: Place::Over(h.first + 1),
            grid_first: grid_index(slots[h.first]) + 1,
            fill,
            error_bound,
        });
    }
    Ok(bridges)
}

/// Makes `s` the regular grid: every sample moved up past the bridges before it (from the
/// back, so nothing is overwritten before it moved), each bridge written into its hole, and
/// every time stamp put on the nominal grid (the jitter is the recorder's, not the IMU's).
fn apply_bridges(s: &mut Samples, bridges: Vec<Bridge>) -> Vec<Gap> {
    let old_len = s.len();
    let mut gaps: Vec<Gap> = bridges
        .iter()
        .map(|b| Gap {
            first: b.grid_first,
            missing: b.fill.len(),
            error_bound: b.error_bound,
            cause: match b.place {
                Place::Before(_) => GapCause::Dropout,
                Place::Over(_) => GapCause::Hold,
            },
            t_s: s.t_s.first().copied().unwrap_or(0.0) + b.grid_first as f64 / s.rate_hz,
        })
        .collect();
    gaps.sort_by_key(|g| g.first);
    // A hold's copies are overwritten where they stand, before anything moves.
    for b in &bridges {
        if let Place::Over(from) = b.place {
            write_fill(s, from, &b.fill);
        }
    }
    let inserts: Vec<(usize, &Samples)> = bridges
        .iter()
        .filter_map(|b| match b.place {
            Place::Before(index) => Some((index, &b.fill)),
            Place::Over(_) => None,
        })
        .collect();
    let invented: usize = inserts.iter().map(|(_, f)| f.len()).sum();
    let new_len = old_len + invented;
    let has_vs = s.baro_vs_m_s.is_some();
    s.t_s.resize(new_len, 0.0);
    s.gyro.resize(new_len, [0.0; 3]);
    s.accel.resize(new_len, [0.0; 3]);
    s.baro_alt_m.resize(new_len, 0.0);
    if let Some(vs) = s.baro_vs_m_s.as_mut() {
        vs.resize(new_len, 0.0);
    }
    let mut end = old_len;
    let mut shift = invented;
    for &(index, fill) in inserts.iter().rev() {
        // Samples index..end move up by the bridges up to and including this one.
        move_up(s, index..end, shift, has_vs);
        shift -= fill.len();
        write_fill(s, index + shift, fill);
        end = index;
    }
    let t0 = s.t_s.first().copied().unwrap_or(0.0);
    for (k, t) in s.t_s.iter_mut().enumerate() {
        *t = t0 + k as f64 / s.rate_hz;
    }
    gaps
}

fn move_up(s: &mut Samples, range: std::ops::Range<usize>, by: usize, has_vs: bool) {
    let to = range.start + by;
    s.t_s.copy_within(range.clone(), to);
    s.gyro.copy_within(range.clone(), to);
    s.accel.copy_within(range.clone(), to);
    s.baro_alt_m.copy_within(range.clone(), to);
    if has_vs {
        if let Some(vs) = s.baro_vs_m_s.as_mut() {
            vs.copy_within(range, to);
        }
    }
}

fn write_fill(s: &mut Samples, at: usize, fill: &Samples) {
    let n = fill.len();
    s.gyro[at..at + n].copy_from_slice(&fill.gyro);
    s.accel[at..at + n].copy_from_slice(&fill.accel);
    s.baro_alt_m[at..at + n].copy_from_slice(&fill.baro_alt_m);
    if let (Some(vs), Some(f)) = (s.baro_vs_m_s.as_mut(), fill.baro_vs_m_s.as_ref()) {
        vs[at..at + n].copy_from_slice(f);
    }
}

/// Grid slot of every sample: `round((t − t₀)/τ)`, within the jitter tolerance, increasing.
fn grid_slots(s: &Samples, opts: &RecorderOptions) -> Result<Vec<i64>, RecorderError> {
    let tau = 1.0 / s.rate_hz;
    let tolerance_s = (opts.jitter_fraction * tau).max(1e-9);
    let t0 = s.t_s.first().copied().unwrap_or(0.0);
    let mut slots = Vec::with_capacity(s.len());
    let mut prev = -1i64;
    for (index, &t_s) in s.t_s.iter().enumerate() {
        let m = to_i64(((t_s - t0) * s.rate_hz).round());
        let off_s = t_s - (t0 + m as f64 * tau);
        if m <= prev {
            return Err(RecorderError::Backwards { index, t_s });
        }
        if off_s.abs() > tolerance_s {
            return Err(RecorderError::OffGrid {
                index,
                t_s,
                rate_hz: s.rate_hz,
                off_s,
                tolerance_s,
            });
        }
        slots.push(m);
        prev = m;
    }
    Ok(slots)
}

/// Neighbours used on each side of a gap for the fit.
pub const BRIDGE_NEIGHBOURS: usize = 8;
const FIT_SIDE: usize = BRIDGE_NEIGHBOURS;

/// The recorded samples a bridge is fitted through: `before` ends with the last sample before
/// the interpolated ones, `after` starts with the first after them.
struct Neighbours {
    before: std::ops::Range<usize>,
    after: std::ops::Range<usize>,
}

impl Neighbours {
    /// Refuses neighbours that are a hold's copies (never fit through invented values).
    fn clear_of(&self, holds: &[Run]) -> Result<(), String> {
        let held = |k: usize| holds.iter().any(|h| h.first < k && k <= h.last);
        if self.before.clone().chain(self.after.clone()).any(held) {
            return Err("a recorder hold lies among its neighbours".into());
        }
        Ok(())
    }
}

/// Interpolates `missing` samples between `n.before` and `n.after` by a least-squares cubic
/// through `FIT_SIDE` samples on each side; the bound is the fit's distance from the straight
/// line through the same samples at mid-gap plus its residual scatter, as rates. The samples
/// (time stamps left for the caller to put on the grid) and that bound.
fn bridge(
    s: &Samples,
    slots: &[i64],
    n: &Neighbours,
    missing: usize,
    opts: &RecorderOptions,
) -> Result<(Samples, [f64; 2]), String> {
    if n.before.len() < FIT_SIDE || n.after.end > s.len() {
        return Err(format!("fewer than {FIT_SIDE} samples on one side of it"));
    }
    let neighbours: Vec<usize> = n.before.clone().chain(n.after.clone()).collect();
    if neighbours
        .windows(2)
        .any(|w| slots[w[1]] - slots[w[0]] > 1 && w[1] != n.after.start)
    {
        return Err("another gap lies among its neighbours".into());
    }
    let origin = slots[n.before.end - 1] as f64;
    let x: Vec<f64> = neighbours
        .iter()
        .map(|&k| slots[k] as f64 - origin)
        .collect();
    let mid = 0.5 * (missing as f64 + 1.0);
    let rate_scale = match s.kind {
        SampleKind::Rate => 1.0,
        SampleKind::Increment => s.rate_hz,
    };
    let channel = |k: usize, c: usize| channel_value(s, k, c);
    let mut fits = [[0.0; 4]; 6];
    let mut bound = [0.0f64; 2];
    for (c, fit) in fits.iter_mut().enumerate() {
        let y: Vec<f64> = neighbours.iter().map(|&k| channel(k, c)).collect();
        let cubic = polyfit::<4>(&x, &y);
        let line = polyfit::<2>(&x, &y);
        let resid = (x
            .iter()
            .zip(&y)
            .map(|(xi, yi)| (yi - poly(&cubic, *xi)).powi(2))
            .sum::<f64>()
            / (x.len() - 4) as f64)
            .sqrt();
        let b = ((poly(&cubic, mid) - poly(&line, mid)).abs() + resid) * rate_scale;
        bound[c / 3] = bound[c / 3].max(b);
        *fit = cubic;
    }
    for (i, (b, limit)) in bound.iter().zip(opts.max_bridge_error).enumerate() {
        if *b > limit {
            return Err(format!(
                "the {} change too fast around it to bound the interpolation ({b:.2e} above {limit:.2e}{}; a manoeuvre?)",
                if i == 0 { "gyros" } else { "accelerometers" },
                if i == 0 { " rad/s" } else { " m/s²" }
            ));
        }
    }
    let alt: Vec<f64> = neighbours.iter().map(|&k| s.baro_alt_m[k]).collect();
    let alt_fit = polyfit::<4>(&x, &alt);
    let vs_fit = s.baro_vs_m_s.as_ref().map(|vs| {
        let v: Vec<f64> = neighbours.iter().map(|&k| vs[k]).collect();
        polyfit::<4>(&x, &v)
    });
    let mut out = Samples::with_capacity(s.kind, s.rate_hz, missing, s.baro_vs_m_s.is_some());
    for j in 1..=missing {
        let xj = j as f64;
        out.t_s.push(0.0);
        out.gyro.push(std::array::from_fn(|c| poly(&fits[c], xj)));
        out.accel
            .push(std::array::from_fn(|c| poly(&fits[3 + c], xj)));
        out.baro_alt_m.push(poly(&alt_fit, xj));
        if let (Some(o), Some(f)) = (out.baro_vs_m_s.as_mut(), vs_fit.as_ref()) {
            o.push(poly(f, xj));
        }
    }
    Ok((out, bound))
}

/// Least-squares polynomial of `N − 1` degree (coefficients from the constant up).
fn polyfit<const N: usize>(x: &[f64], y: &[f64]) -> [f64; N] {
    let mut a = nalgebra::DMatrix::<f64>::zeros(N, N);
    let mut b = nalgebra::DVector::<f64>::zeros(N);
    for (xi, yi) in x.iter().zip(y) {
        let mut power = 1.0;
        let p: [f64; N] = std::array::from_fn(|_| {
            let p = power;
            power *= xi;
            p
        });
        for i in 0..N {
            b[i] += p[i] * yi;
            for j in 0..N {
                a[(i, j)] += p[i] * p[j];
            }
        }
    }
    match a.lu().solve(&b) {
        Some(c) => std::array::from_fn(|i| c[i]),
        None => [0.0; N],
    }
}

fn poly<const N: usize>(c: &[f64; N], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, ci| acc * x + ci)
}

/// Zero-filled blocks, values beyond the range, stuck and dead channels; the recorder holds
/// found on the way.
fn check_plausible(s: &Samples, opts: &RecorderOptions) -> Result<Vec<Run>, RecorderError> {
    let (gyro_range, accel_range) = match s.kind {
        SampleKind::Rate => (opts.gyro_range_rad_s, opts.accel_range_m_s2),
        SampleKind::Increment => (
            opts.gyro_range_rad_s / s.rate_hz,
            opts.accel_range_m_s2 / s.rate_hz,
        ),
    };
    let value = |k: usize, c: usize| channel_value(s, k, c);
    let mut zero_from: Option<usize> = None;
    for k in 0..=s.len() {
        let zero = k < s.len() && (0..6).all(|c| value(k, c) == 0.0);
        match (zero, zero_from) {
            (true, None) => zero_from = Some(k),
            (false, Some(first)) => {
                return Err(RecorderError::ZeroFilled {
                    first,
                    last: k - 1,
                    t_first_s: s.t_s[first],
                    t_last_s: s.t_s[k - 1],
                });
            }
            _ => {}
        }
        if k == s.len() {
            break;
        }
        for (c, channel) in CHANNELS.iter().enumerate() {
            let range = if c < 3 { gyro_range } else { accel_range };
            let v = value(k, c);
            if v.abs() > range {
                return Err(RecorderError::OutOfRange {
                    channel,
                    value: v,
                    index: k,
                    t_s: s.t_s[k],
                    range,
                });
            }
        }
    }
    judge_stopped_outputs(s, &opts.stuck)
}

/// Holds, stuck and dead channels by [`super::stuck`]'s rules: the holds, or the refusal.
fn judge_stopped_outputs(s: &Samples, opts: &StuckOptions) -> Result<Vec<Run>, RecorderError> {
    let mut judge = Judge::new(s, opts);
    let holds = judge.holds();
    match judge.stuck_or_dead(&holds) {
        None => Ok(holds),
        Some(Finding::Stuck {
            channel,
            run,
            p_hat,
        }) => Err(stuck(
            s,
            channel,
            run,
            format!(
                "where the channel itself repeats a reading with probability {p_hat:.3} at most within {} s of them (expected {:.1e} such runs in an honest log)",
                opts.window_s,
                expected_runs(s.len(), p_hat, run.len())
            ),
        )),
        Some(Finding::Released {
            channel,
            run,
            step,
            max_step,
        }) => Err(stuck(
            s,
            channel,
            run,
            format!(
                "released by a jump of {step:.3e}, {:.0}× the channel's largest change between samples within {} s of them (the signal moved on while the channel held)",
                step / max_step,
                opts.window_s
            ),
        )),
        Some(Finding::Dead {
            channel,
            baro_change_m,
        }) => Err(RecorderError::Dead {
            channel: CHANNELS[channel],
            value: channel_value(s, 0, channel),
            baro_change_m,
        }),
    }
}

/// A stuck channel's refusal: the run, named by sample and time, and `why`.
fn stuck(s: &Samples, channel: usize, run: Run, why: String) -> RecorderError {
    RecorderError::Stuck {
        channel: CHANNELS[channel],
        value: channel_value(s, run.first, channel),
        first: run.first,
        last: run.last,
        t_first_s: s.t_s[run.first],
        t_last_s: s.t_s[run.last],
        samples: run.len(),
        why,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 100 Hz rate samples of smooth signals (a slow manoeuvre), optionally with a small
    /// deterministic "noise".
    fn samples(n: usize, noise: f64) -> Samples {
        let mut s = Samples::with_capacity(SampleKind::Rate, 100.0, n, false);
        for k in 0..n {
            let t = k as f64 / 100.0;
            let wiggle = noise * ((k * 7919 % 101) as f64 / 50.0 - 1.0);
            s.t_s.push(t);
            s.gyro.push([
                1e-3 * (0.3 * t).sin() + wiggle,
                2e-4 * t + wiggle,
                7e-5 + 1e-9 * t - wiggle,
            ]);
            s.accel.push([
                0.1 * (0.2 * t).cos() + wiggle,
                9.81 + 1e-6 * t + wiggle,
                0.05 * t.sin(),
            ]);
            s.baro_alt_m.push(1000.0 + 3.0 * t);
        }
        s
    }

    fn without(s: &Samples, drop: std::ops::Range<usize>) -> Samples {
        let keep = |k: &usize| !drop.contains(k);
        let pick = |v: &[[f64; 3]]| (0..v.len()).filter(keep).map(|k| v[k]).collect();
        Samples {
            t_s: (0..s.len()).filter(keep).map(|k| s.t_s[k]).collect(),
            gyro: pick(&s.gyro),
            accel: pick(&s.accel),
            baro_alt_m: (0..s.len()).filter(keep).map(|k| s.baro_alt_m[k]).collect(),
            ..s.clone()
        }
    }

    #[test]
    fn a_short_gap_is_bridged_within_its_bound_and_restores_the_grid() {
        let full = samples(400, 0.0);
        let holed = without(&full, 200..230);
        let (bridged, gaps) = regularise(&holed, &RecorderOptions::default()).unwrap();
        assert_eq!(gaps.len(), 1);
        assert_eq!((gaps[0].first, gaps[0].missing), (200, 30));
        assert_eq!(bridged.len(), full.len());
        for k in 200..230 {
            assert!((bridged.t_s[k] - full.t_s[k]).abs() < 1e-12);
            for c in 0..3 {
                let e = (bridged.gyro[k][c] - full.gyro[k][c]).abs();
                assert!(e <= gaps[0].error_bound[0] + 1e-12, "gyro {c} at {k}: {e}");
                let e = (bridged.accel[k][c] - full.accel[k][c]).abs();
                assert!(e <= gaps[0].error_bound[1] + 1e-12, "accel {c} at {k}: {e}");
            }
        }
    }

    #[test]
    fn bridging_in_place_gives_the_same_samples_and_gaps_as_bridging_a_copy() {
        let full = samples(2_000, 0.0);
        // Three gaps of different lengths, the middle one close to the first.
        let keep = |k: &usize| {
            !(300..312).contains(k) && !(340..343).contains(k) && !(1500..1530).contains(k)
        };
        let holed = Samples {
            t_s: (0..full.len()).filter(keep).map(|k| full.t_s[k]).collect(),
            gyro: (0..full.len()).filter(keep).map(|k| full.gyro[k]).collect(),
            accel: (0..full.len())
                .filter(keep)
                .map(|k| full.accel[k])
                .collect(),
            baro_alt_m: (0..full.len())
                .filter(keep)
                .map(|k| full.baro_alt_m[k])
                .collect(),
            ..full.clone()
        };
        let opts = RecorderOptions::default();
        let (copied, gaps) = regularise(&holed, &opts).unwrap();
        assert_eq!(gaps.len(), 3);
        let mut in_place = holed.clone();
        let gaps_in_place = regularise_in_place(&mut in_place, &opts).unwrap();
        assert_eq!(gaps_in_place, gaps);
        assert_eq!(&in_place, copied.as_ref());
        assert_eq!(
            gaps.iter()
                .map(|g| (g.first, g.missing))
                .collect::<Vec<_>>(),
            [(300, 12), (340, 3), (1500, 30)],
            "each gap where the missing samples were"
        );
        for k in (0..full.len()).filter(keep) {
            assert_eq!(
                in_place.gyro[k], full.gyro[k],
                "recorded sample {k} kept as it was"
            );
            assert!((in_place.t_s[k] - full.t_s[k]).abs() < 1e-9);
        }
        let mut untouched = full.clone();
        assert!(
            regularise_in_place(&mut untouched, &opts)
                .unwrap()
                .is_empty()
        );
        assert_eq!(untouched, full, "nothing to bridge: nothing moved");
    }

    #[test]
    fn gaps_that_would_invent_more_than_one_percent_of_the_log_are_refused() {
        let full = samples(30_000, 0.0);
        let keep: Vec<usize> = (0..30_000).filter(|&k| k % 60 < 20 || k < 100).collect();
        let holed = Samples {
            t_s: keep.iter().map(|&k| full.t_s[k]).collect(),
            gyro: keep.iter().map(|&k| full.gyro[k]).collect(),
            accel: keep.iter().map(|&k| full.accel[k]).collect(),
            baro_alt_m: keep.iter().map(|&k| full.baro_alt_m[k]).collect(),
            ..full.clone()
        };
        let e = regularise(&holed, &RecorderOptions::default()).unwrap_err();
        assert!(matches!(e, RecorderError::TooManyGaps { .. }), "{e}");
    }

    #[test]
    fn jitter_within_the_tolerance_is_accepted_and_beyond_it_refused() {
        let mut s = samples(100, 1e-6);
        s.t_s[40] += 0.9e-4; // 0.9 % of the period
        assert!(regularise(&s, &RecorderOptions::default()).is_ok());
        s.t_s[40] += 0.2e-4;
        let e = regularise(&s, &RecorderOptions::default()).unwrap_err();
        assert!(matches!(e, RecorderError::OffGrid { index: 40, .. }), "{e}");
    }

    #[test]
    fn a_gap_longer_than_the_limit_or_through_a_fast_change_is_refused() {
        let s = samples(600, 0.0);
        let e = regularise(&without(&s, 100..250), &RecorderOptions::default()).unwrap_err();
        assert!(e.to_string().contains("longer than the 1 s bridged"), "{e}");
        let mut fast = samples(400, 0.0);
        for k in 0..400 {
            fast.gyro[k][0] = 0.05 * ((k as f64 - 200.0) / 20.0).tanh(); // a roll-in
        }
        let e = regularise(&without(&fast, 195..215), &RecorderOptions::default()).unwrap_err();
        assert!(e.to_string().contains("change too fast"), "{e}");
    }

    #[test]
    fn zero_filled_and_out_of_range_outputs_are_refused_by_sample() {
        let mut s = samples(300, 1e-6);
        for k in 120..125 {
            s.gyro[k] = [0.0; 3];
            s.accel[k] = [0.0; 3];
        }
        let e = regularise(&s, &RecorderOptions::default()).unwrap_err();
        assert!(
            matches!(
                e,
                RecorderError::ZeroFilled {
                    first: 120,
                    last: 124,
                    ..
                }
            ),
            "{e}"
        );
        let mut s = samples(300, 1e-6);
        s.gyro[77][1] = 10.0;
        let e = regularise(&s, &RecorderOptions::default()).unwrap_err();
        assert!(
            matches!(e, RecorderError::OutOfRange { index: 77, .. }),
            "{e}"
        );
    }

    /// `n` samples at 100 Hz of [`samples`]' slow manoeuvre, still (steady signals) over
    /// `still`, with seeded white noise of `sigma` per sample (gyro, accel, as rates),
    /// quantised to `lsb` (gyro, accel) when given.
    fn noisy(
        n: usize,
        still: std::ops::Range<usize>,
        sigma: [f64; 2],
        lsb: Option<[f64; 2]>,
        seed: u64,
    ) -> Samples {
        use rand::SeedableRng;
        use rand_distr::{Distribution, StandardNormal};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let base = samples(n, 0.0);
        let mut s = base.clone();
        for k in 0..n {
            // The manoeuvre pauses over `still` and resumes where it stopped (continuous).
            let j = if k < still.start {
                k
            } else if k < still.end {
                still.start
            } else {
                k - still.len()
            };
            s.gyro[k] = base.gyro[j];
            s.accel[k] = base.accel[j];
            // Level: a climb would turn a gyro that never changes at all into a dead one.
            s.baro_alt_m[k] = 1000.0;
            let mut z = || -> f64 { StandardNormal.sample(&mut rng) };
            s.gyro[k] = s.gyro[k].map(|v| v + sigma[0] * z());
            s.accel[k] = s.accel[k].map(|v| v + sigma[1] * z());
            if let Some([g, a]) = lsb {
                s.gyro[k] = s.gyro[k].map(|v| (v / g).round() * g);
                s.accel[k] = s.accel[k].map(|v| (v / a).round() * a);
            }
        }
        s
    }

    /// Per-sample σ of the navigation class at 100 Hz: 0.002 °/√h, 10 µg/√Hz.
    const NAV_SIGMA: [f64; 2] = [5.8e-6, 9.81e-4];

    fn freeze(s: &mut Samples, c: usize, range: std::ops::Range<usize>) {
        let v = s.gyro[range.start][c];
        for k in range {
            s.gyro[k][c] = v;
        }
    }

    #[test]
    fn a_channel_frozen_for_4_s_in_a_manoeuvre_is_stuck_by_its_own_noise_alone() {
        let mut s = noisy(6_000, 0..0, NAV_SIGMA, None, 1);
        freeze(&mut s, 0, 2_000..2_400);
        let e = regularise(&s, &RecorderOptions::default()).unwrap_err();
        assert!(
            matches!(
                e,
                RecorderError::Stuck {
                    channel: "gyro_x",
                    first: 2_000,
                    last: 2_399,
                    samples: 400,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("(t = 20–23.99 s)"), "{e}");
        // The same freeze on a recorder whose step is 2σ of the noise, and on one whose step
        // is 16σ while the manoeuvre sweeps the channel through many steps.
        for lsb in [2.0, 16.0] {
            let q = [lsb * NAV_SIGMA[0], lsb * NAV_SIGMA[1]];
            let mut s = noisy(6_000, 0..0, NAV_SIGMA, Some(q), 2);
            if lsb > 4.0 {
                // A roll: 0.05 rad/s over a 25 s period, several steps a sample.
                for k in 0..6_000 {
                    let w = 0.05 * (k as f64 / 100.0 * std::f64::consts::TAU / 25.0).sin();
                    s.gyro[k][0] = (w / q[0]).round() * q[0];
                }
            }
            freeze(&mut s, 0, 2_000..2_400);
            let e = regularise(&s, &RecorderOptions::default()).unwrap_err();
            assert!(
                matches!(
                    e,
                    RecorderError::Stuck {
                        channel: "gyro_x",
                        first: 2_000,
                        ..
                    }
                ),
                "LSB {lsb}σ: {e}"
            );
        }
    }

    #[test]
    fn no_channel_of_a_noisy_log_is_stuck_whatever_its_quantisation() {
        for (seed, lsb) in [0.5, 1.0, 2.0, 4.0, 16.0, 64.0].into_iter().enumerate() {
            let q = [lsb * NAV_SIGMA[0], lsb * NAV_SIGMA[1]];
            // Still from the start for 100 s (a park), then the manoeuvre at once.
            let s = noisy(30_000, 0..10_000, NAV_SIGMA, Some(q), seed as u64);
            let r = regularise(&s, &RecorderOptions::default());
            assert!(r.is_ok(), "LSB {lsb}σ: {}", r.unwrap_err());
        }
    }

    #[test]
    fn a_steady_noise_free_channel_is_never_stuck_whatever_another_channel_does() {
        // Noise-free: steady over 10–20 s between smooth changes, while gyro Z wobbles in
        // its 17th digit as an integrated attitude's rounding makes it.
        let mut s = samples(4_000, 0.0);
        for k in 1_000..2_000 {
            s.accel[k][0] = s.accel[1_000][0];
        }
        for k in 0..4_000 {
            s.gyro[k][2] = 7e-5 * (1.0 + f64::EPSILON * (k % 3) as f64);
        }
        assert!(regularise(&s, &RecorderOptions::default()).is_ok());
    }

    #[test]
    fn a_channel_constant_over_a_whole_flight_that_climbs_is_dead() {
        let mut s = noisy(3_000, 0..0, NAV_SIGMA, None, 4);
        for k in 0..3_000 {
            s.accel[k][1] = 9.81;
        }
        // Level, or climbing 90 m: not enough to say the channel should have moved.
        assert!(regularise(&s, &RecorderOptions::default()).is_ok());
        for (k, h) in s.baro_alt_m.iter_mut().enumerate() {
            *h = 1000.0 + 0.03 * k as f64;
        }
        assert!(regularise(&s, &RecorderOptions::default()).is_ok());
        for (k, h) in s.baro_alt_m.iter_mut().enumerate() {
            *h = 1000.0 + 0.05 * k as f64;
        }
        let e = regularise(&s, &RecorderOptions::default()).unwrap_err();
        assert!(
            matches!(
                e,
                RecorderError::Dead {
                    channel: "accel_y",
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("changes by 150 m"), "{e}");
    }

    /// A hold: samples `from..to` repeat sample `from − 1` on all six channels.
    fn hold(s: &mut Samples, range: std::ops::Range<usize>) {
        for k in range {
            s.gyro[k] = s.gyro[k - 1];
            s.accel[k] = s.accel[k - 1];
        }
    }

    #[test]
    fn a_short_hold_is_bridged_as_a_gap_and_a_long_one_refused_by_its_samples() {
        let mut s = noisy(6_000, 0..0, NAV_SIGMA, None, 5);
        let clean = s.clone();
        hold(&mut s, 3_001..3_050);
        let (bridged, gaps) = regularise(&s, &RecorderOptions::default()).unwrap();
        assert_eq!(gaps.len(), 1);
        let g = gaps[0];
        assert_eq!((g.first, g.missing, g.cause), (3_001, 49, GapCause::Hold));
        assert!((g.t_s - 30.01).abs() < 1e-9, "{}", g.t_s);
        assert_eq!(g.what(), "a recorder hold of 49 samples");
        // The copies are replaced by the bridge, within its bound of what was recorded
        // (the noise itself: the bound covers it), the rest untouched.
        for k in 3_001..3_050 {
            for c in 0..3 {
                let e = (bridged.gyro[k][c] - clean.gyro[k][c]).abs();
                assert!(e <= 6.0 * g.error_bound[0], "gyro {c} at {k}: {e}");
            }
        }
        assert_eq!(bridged.gyro[3_000], s.gyro[3_000]);
        assert_eq!(bridged.gyro[3_050], s.gyro[3_050]);
        // In place: the same.
        let mut in_place = s.clone();
        assert_eq!(
            regularise_in_place(&mut in_place, &RecorderOptions::default()).unwrap(),
            gaps
        );
        assert_eq!(&in_place, bridged.as_ref());
        // 4 s of holding is beyond the 1 s bridged.
        let mut s = noisy(6_000, 0..0, NAV_SIGMA, None, 6);
        hold(&mut s, 2_001..2_401);
        let e = regularise(&s, &RecorderOptions::default()).unwrap_err();
        assert!(
            matches!(
                e,
                RecorderError::HoldTooLong {
                    first: 2_000,
                    last: 2_400,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("a recorder hold of 4.000 s"), "{e}");
    }

    #[test]
    fn a_hold_beside_a_gap_is_bridged_with_it_and_fewer_than_ten_held_samples_are_noise() {
        let s = noisy(6_000, 0..0, NAV_SIGMA, None, 7);
        let mut held = s.clone();
        hold(&mut held, 1_001..1_009); // 8 copies: 9 identical records, under the 10 judged
        let holed = without(&held, 4_000..4_020);
        let (_, gaps) = regularise(&holed, &RecorderOptions::default()).unwrap();
        assert_eq!(gaps.len(), 1);
        assert_eq!((gaps[0].first, gaps[0].cause), (4_000, GapCause::Dropout));
        let mut held = s;
        hold(&mut held, 1_001..1_030);
        let holed = without(&held, 4_000..4_020);
        let (_, gaps) = regularise(&holed, &RecorderOptions::default()).unwrap();
        let found: Vec<(usize, usize, GapCause)> =
            gaps.iter().map(|g| (g.first, g.missing, g.cause)).collect();
        assert_eq!(
            found,
            [(1_001, 29, GapCause::Hold), (4_000, 20, GapCause::Dropout)]
        );
    }

    #[test]
    fn a_noise_free_log_that_stands_still_is_not_stuck() {
        let mut s = samples(300, 0.0);
        for k in 0..300 {
            s.gyro[k] = [7e-5, 5e-5, 0.0];
            s.accel[k] = [0.0, 9.81, 0.0];
        }
        assert!(regularise(&s, &RecorderOptions::default()).is_ok());
    }
}

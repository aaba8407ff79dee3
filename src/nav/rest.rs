//! Detecting the rest windows at both ends of a flight (method.md §8 and docs/robust-alignment.md),
//! from the raw outputs only. A parked airliner rocks, settles and jolts, so stillness is
//! judged on what taxiing changes and parking does not: over 1 s blocks, the mean turn rate
//! (below `turn_limit`; rocking averages out, a taxi turn does not) and the mean specific
//! force against the end's own reference (within `force_limit`; a settling tilts it by
//! g·angle, a taxi acceleration or a turn's centripetal force moves it by far more). Near each
//! end the longest still run before the first clear motion (`motion_factor` × either limit)
//! is the window — not necessarily starting at the first sample; it must also read |ω̄| ≈ Ω
//! and |f̄| ≈ g, ~5 s are trimmed from each edge that is not the log's, and it must then last
//! the minimum. The per-axis spread thresholds (from the quietest blocks, with a floor) are
//! reported beside the windows.

use super::earth::{Earth, EarthModel};
use super::samples::{SampleKind, Samples};
use super::sensor_class::{NAVIGATION, SensorClass};
use super::units::DEG_PER_H;
use crate::nav::count::to_usize;
use std::fmt;

/// Tuning of the detector; every value configurable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestOptions {
    pub block_s: f64,
    pub trim_s: f64,
    pub min_s: f64,
    /// A block is still when each axis's spread is below `factor ×` the quiet level.
    pub factor: f64,
    /// Quantile of block spreads taken as the quiet (noise) level.
    pub quiet_quantile: f64,
    /// Floors for noise-free logs [rad/s], [m/s²].
    pub gyro_floor_rad_s: f64,
    pub accel_floor_m_s2: f64,
    /// |ω̄| must be within this fraction of Ω, |f̄| within this fraction of g.
    pub earth_rate_tolerance: f64,
    pub gravity_tolerance: f64,
    /// A still block's mean turn rate stays below this [rad/s].
    pub turn_limit_rad_s: f64,
    /// A still block's mean specific force stays within this of the end's reference [m/s²].
    pub force_limit_m_s2: f64,
    /// A block beyond this many times either limit is clear motion (taxi): no window
    /// reaches past it.
    pub motion_factor: f64,
    /// The sensor class a parked gyro reading is held to when no window is found: its name
    /// and the largest bias a working unit of it shows [rad/s] (`SensorClass`).
    pub class_name: &'static str,
    pub gyro_bias_range_rad_s: f64,
}

impl Default for RestOptions {
    fn default() -> Self {
        Self {
            block_s: 1.0,
            trim_s: 5.0,
            min_s: 120.0,
            factor: 5.0,
            quiet_quantile: 0.01,
            gyro_floor_rad_s: 1e-8,
            accel_floor_m_s2: 1e-6,
            earth_rate_tolerance: 0.15,
            gravity_tolerance: 0.01,
            turn_limit_rad_s: 0.5f64.to_radians(),
            force_limit_m_s2: 0.15,
            motion_factor: 3.0,
            class_name: NAVIGATION.name,
            gyro_bias_range_rad_s: NAVIGATION.gyro_bias_range_deg_h * DEG_PER_H,
        }
    }
}

impl RestOptions {
    /// The defaults, with a parked gyro held to `class`'s bias range.
    pub fn for_class(class: &SensorClass) -> Self {
        Self {
            class_name: class.name,
            gyro_bias_range_rad_s: class.gyro_bias_range_deg_h * DEG_PER_H,
            ..Self::default()
        }
    }
}

/// A rest window: samples `start..=end`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestWindow {
    pub start: usize,
    pub end: usize,
    pub start_s: f64,
    pub end_s: f64,
}

impl RestWindow {
    pub fn duration_s(&self) -> f64 {
        self.end_s - self.start_s
    }
}

/// Both windows and the thresholds that found them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestWindows {
    pub initial: RestWindow,
    pub last: RestWindow,
    pub gyro_threshold_rad_s: [f64; 3],
    pub accel_threshold_m_s2: [f64; 3],
}

/// Which end of the flight.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    Initial,
    Final,
}

impl fmt::Display for End {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            End::Initial => "initial",
            End::Final => "final",
        })
    }
}

/// Why a log has no usable rest windows.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RestError {
    #[error("no {end} rest window: {where_still}, {needed_s:.0} s needed ({trim_s:.0} s trimmed from the inner edge){seen}", where_still = describe_still_stretch(*end, *still_s, *stretch_s))]
    TooShort {
        end: End,
        still_s: f64,
        /// Where the longest still stretch near that end lies [s from the log's start].
        stretch_s: Option<(f64, f64)>,
        needed_s: f64,
        trim_s: f64,
        /// What broke the stillness, e.g. "; then at 612 s: turn rate 2.9 °/s (taxi?)".
        seen: String,
    },
    #[error("no {end} rest window: the {which} {still_s:.0} s look still but read |ω̄| = {rate_deg_h:.2} °/h and |f̄| = {force_m_s2:.4} m/s², not the Earth rate {earth_deg_h:.2} °/h and gravity {g_m_s2:.4} m/s² (moving steadily?)", which = if *end == End::Initial { "first" } else { "last" })]
    NotAtRest {
        end: End,
        still_s: f64,
        rate_deg_h: f64,
        earth_deg_h: f64,
        force_m_s2: f64,
        g_m_s2: f64,
    },
    #[error(
        "no {end} rest window: gyro {axis} reads {reading} °/h while parked (the specific force steady at {force_m_s2:.4} m/s²) — beyond the {class} class's bias range of {range_deg_h} °/h: a sensor fault or a non-{class}-grade unit"
    , reading = grouped(*reading_deg_h), range_deg_h = grouped(*range_deg_h))]
    GyroBeyondClass {
        end: End,
        axis: char,
        reading_deg_h: f64,
        force_m_s2: f64,
        class: &'static str,
        range_deg_h: f64,
    },
    #[error(
        "no flight between the rest windows: the whole log ({duration_s:.0} s) is one still stretch"
    )]
    NeverMoves { duration_s: f64 },
    #[error("the log is too short for rest detection: {duration_s:.1} s")]
    TooShortLog { duration_s: f64 },
}

/// Where the longest still stretch near one end is, in words.
fn describe_still_stretch(end: End, still_s: f64, stretch_s: Option<(f64, f64)>) -> String {
    let near = if end == End::Initial { "start" } else { "end" };
    match stretch_s {
        None => format!("nothing near the {near} is still"),
        Some((from, to)) => format!(
            "the longest still stretch near the {near} lasts {still_s:.0} s (t = {from:.0}–{to:.0} s)"
        ),
    }
}

/// A reading for a message: whole units with spaces between thousands ("2 000") from 100 up,
/// two decimals below.
fn grouped(v: f64) -> String {
    if v.abs() < 100.0 {
        return format!("{v:.2}");
    }
    let digits = format!("{:.0}", v.abs());
    let mut out = String::new();
    for (i, ch) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i) % 3 == 0 {
            out.push(' ');
        }
        out.push(ch);
    }
    if v < 0.0 { format!("-{out}") } else { out }
}

/// Statistics of one block (as rates).
struct Block {
    from: usize,
    to: usize,
    spread: [f64; 6],
    mean: [f64; 6],
}

impl Block {
    fn turn_rate(&self) -> f64 {
        (self.mean[0].powi(2) + self.mean[1].powi(2) + self.mean[2].powi(2)).sqrt()
    }
    fn force_change(&self, reference: &[f64; 3]) -> f64 {
        ((self.mean[3] - reference[0]).powi(2)
            + (self.mean[4] - reference[1]).powi(2)
            + (self.mean[5] - reference[2]).powi(2))
        .sqrt()
    }
}

/// How one block reads against the end's reference force.
#[derive(Clone, Copy, PartialEq)]
enum Reading {
    Still,
    Disturbed,
    Moving,
}

fn classify(b: &Block, reference: &[f64; 3], opts: &RestOptions) -> Reading {
    let (w, f) = (b.turn_rate(), b.force_change(reference));
    if w > opts.motion_factor * opts.turn_limit_rad_s
        || f > opts.motion_factor * opts.force_limit_m_s2
    {
        Reading::Moving
    } else if w > opts.turn_limit_rad_s || f > opts.force_limit_m_s2 {
        Reading::Disturbed
    } else {
        Reading::Still
    }
}

/// The end's reference force: the median block mean of the outermost 10 blocks, per axis.
fn reference_force(blocks: &[&Block]) -> [f64; 3] {
    std::array::from_fn(|i| {
        let mut v: Vec<f64> = blocks.iter().take(10).map(|b| b.mean[3 + i]).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    })
}

/// The longest still run among the blocks before the first clear motion, in the order
/// given (outermost first): `(first, count)` indices into that order, and what ended the
/// stillness nearest the end.
fn longest_still_run(readings: &[Reading]) -> (usize, usize) {
    let limit = readings
        .iter()
        .position(|r| *r == Reading::Moving)
        .unwrap_or(readings.len());
    let (mut best, mut run_start, mut len) = ((0, 0), 0, 0);
    for (i, r) in readings[..limit].iter().enumerate() {
        if *r == Reading::Still {
            if len == 0 {
                run_start = i;
            }
            len += 1;
            if len > best.1 {
                best = (run_start, len);
            }
        } else {
            len = 0;
        }
    }
    best
}

/// Why the stillness at one end ended: the first block after the chosen run that was not
/// still, in words.
fn describe_end_of_stillness(
    b: Option<&Block>,
    reference: &[f64; 3],
    t0: f64,
    t: &[f64],
) -> String {
    let Some(b) = b else {
        return String::new();
    };
    let w = b.turn_rate().to_degrees();
    let f = b.force_change(reference);
    format!(
        "; then at {:.0} s: turn rate {w:.2} °/s, specific force changed by {f:.3} m/s²{}",
        t[b.from] - t0,
        if w > 1.5 || f > 0.45 {
            " (taxi?)"
        } else {
            " (the aircraft moved)"
        }
    )
}

/// Finds the initial and final rest windows.
pub fn find_rest_windows(
    samples: &Samples,
    earth: EarthModel,
    lat_rad: f64,
    opts: &RestOptions,
) -> Result<RestWindows, RestError> {
    let n = samples.len();
    let per_block = to_usize((opts.block_s * samples.rate_hz).round()).max(2);
    if n < 4 * per_block {
        return Err(RestError::TooShortLog {
            duration_s: samples.duration_s(),
        });
    }
    let scale = match samples.kind {
        SampleKind::Rate => 1.0,
        SampleKind::Increment => samples.rate_hz,
    };
    let blocks = block_spreads(samples, per_block, scale);
    let thresholds = thresholds(&blocks, opts);
    let t = &samples.t_s;
    let tau = 1.0 / samples.rate_hz;
    let trim = to_usize((opts.trim_s * samples.rate_hz).round());
    let forward: Vec<&Block> = blocks.iter().collect();
    let backward: Vec<&Block> = blocks.iter().rev().collect();
    let (ref_initial, ref_final) = (reference_force(&forward), reference_force(&backward));
    let read_initial: Vec<Reading> = forward
        .iter()
        .map(|b| classify(b, &ref_initial, opts))
        .collect();
    let read_final: Vec<Reading> = backward
        .iter()
        .map(|b| classify(b, &ref_final, opts))
        .collect();
    if read_initial.iter().all(|r| *r == Reading::Still) {
        return Err(RestError::NeverMoves {
            duration_s: samples.duration_s(),
        });
    }
    let (i0, lead) = longest_still_run(&read_initial);
    let (j0, tail) = longest_still_run(&read_final);
    let lead_why = describe_end_of_stillness(
        forward[i0 + lead..]
            .iter()
            .zip(&read_initial[i0 + lead..])
            .find(|(_, r)| **r != Reading::Still)
            .map(|(b, _)| *b),
        &ref_initial,
        t[0],
        t,
    );
    let tail_why = describe_end_of_stillness(
        backward[j0 + tail..]
            .iter()
            .zip(&read_final[j0 + tail..])
            .find(|(_, r)| **r != Reading::Still)
            .map(|(b, _)| *b),
        &ref_final,
        t[0],
        t,
    );
    let span = |first: &Block, last: &Block| t[last.to] - t[first.from] + tau;
    // Initial: blocks i0 .. i0+lead; trimmed at the inner edge, and at the outer edge when
    // it is not the log's first sample.
    let stretch = |a: &Block, b: &Block| Some((t[a.from] - t[0], t[b.to] - t[0]));
    let init_stretch = (lead > 0)
        .then(|| (forward[i0], forward[i0 + lead - 1]))
        .and_then(|(a, b)| stretch(a, b));
    let fin_stretch = (tail > 0)
        .then(|| (backward[j0 + tail - 1], backward[j0]))
        .and_then(|(a, b)| stretch(a, b));
    let (init_from, init_to, init_still_s) = if lead == 0 {
        (0, 0, 0.0)
    } else {
        let (a, b) = (forward[i0], forward[i0 + lead - 1]);
        let from = if a.from == 0 { 0 } else { a.from + trim };
        (from, b.to.saturating_sub(trim), span(a, b))
    };
    let (fin_from, fin_to, fin_still_s) = if tail == 0 {
        (n - 1, n - 1, 0.0)
    } else {
        let (a, b) = (backward[j0 + tail - 1], backward[j0]);
        let to = if b.to == n - 1 {
            n - 1
        } else {
            b.to.saturating_sub(trim)
        };
        ((a.from + trim).min(n - 1), to, span(a, b))
    };
    let check = |end: End, from: usize, to: usize, still_s: f64| -> Result<RestWindow, RestError> {
        let len = if to > from { t[to] - t[from] } else { 0.0 };
        // A gyro far beyond its class while the force says parked: those words, not motion's
        // (looked for only when the window is refused).
        let fault = || match end {
            End::Initial => gyro_fault(&forward, &ref_initial, end, earth, lat_rad, opts),
            End::Final => gyro_fault(&backward, &ref_final, end, earth, lat_rad, opts),
        };
        if lead == 0 && end == End::Initial || tail == 0 && end == End::Final || len < opts.min_s {
            if let Some(f) = fault() {
                return Err(f);
            }
            return Err(RestError::TooShort {
                end,
                still_s,
                stretch_s: if end == End::Initial {
                    init_stretch
                } else {
                    fin_stretch
                },
                needed_s: opts.min_s + opts.trim_s,
                trim_s: opts.trim_s,
                seen: if end == End::Initial {
                    lead_why.clone()
                } else {
                    tail_why.clone()
                },
            });
        }
        physically_at_rest(samples, from, to, scale, earth, lat_rad, opts).map_err(
            |(r, f, g)| {
                fault().unwrap_or(RestError::NotAtRest {
                    end,
                    still_s,
                    rate_deg_h: r / crate::nav::units::DEG_PER_H,
                    earth_deg_h: earth.rate_rad_s() / crate::nav::units::DEG_PER_H,
                    force_m_s2: f,
                    g_m_s2: g,
                })
            },
        )?;
        Ok(RestWindow {
            start: from,
            end: to,
            start_s: t[from],
            end_s: t[to],
        })
    };
    let initial = check(End::Initial, init_from, init_to, init_still_s)?;
    let last = check(End::Final, fin_from, fin_to, fin_still_s)?;
    Ok(RestWindows {
        initial,
        last,
        gyro_threshold_rad_s: [thresholds[0], thresholds[1], thresholds[2]],
        accel_threshold_m_s2: [thresholds[3], thresholds[4], thresholds[5]],
    })
}

/// A parked gyro beyond the class's bias range at one end (`blocks` outermost first): the
/// blocks before the first clear change of the specific force, when they last the minimum,
/// read |f̄| ≈ g, and hold each gyro axis steady (within a tenth of its reading, a tenth of
/// the turn limit or ten times its block mean's noise) at a reading more than the class's
/// range beyond the Earth rate (which adds at most Ω to any axis) — a fault, since no taxi
/// holds a turn rate that steady that long.
fn gyro_fault(
    blocks: &[&Block],
    reference: &[f64; 3],
    end: End,
    earth: EarthModel,
    lat_rad: f64,
    opts: &RestOptions,
) -> Option<RestError> {
    let parked: Vec<&Block> = blocks
        .iter()
        .take_while(|b| b.force_change(reference) <= opts.force_limit_m_s2)
        .copied()
        .collect();
    let duration_s = parked.len() as f64 * opts.block_s;
    if parked.is_empty() || duration_s < opts.min_s {
        return None;
    }
    let median = |i: usize| {
        let mut v: Vec<f64> = parked.iter().map(|b| b.mean[i]).collect();
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    let gyro = [median(0), median(1), median(2)];
    let force = (median(3).powi(2) + median(4).powi(2) + median(5).powi(2)).sqrt();
    let g = earth.gravity(lat_rad.sin(), 0.0);
    if (force - g).abs() > opts.gravity_tolerance * g {
        return None;
    }
    let steady = (0..3).all(|i| {
        let (lo, hi) = parked
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), b| {
                (lo.min(b.mean[i]), hi.max(b.mean[i]))
            });
        hi - lo
            <= (0.1 * gyro[i].abs())
                .max(0.1 * opts.turn_limit_rad_s)
                .max(10.0 * median_mean_noise(&parked, i))
    });
    let (axis, reading) = (0..3)
        .map(|i| (i, gyro[i]))
        .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))?;
    let beyond = reading.abs() - earth.rate_rad_s() > opts.gyro_bias_range_rad_s;
    (steady && beyond).then(|| RestError::GyroBeyondClass {
        end,
        axis: ['X', 'Y', 'Z'][axis],
        reading_deg_h: reading / DEG_PER_H,
        force_m_s2: force,
        class: opts.class_name,
        range_deg_h: opts.gyro_bias_range_rad_s / DEG_PER_H,
    })
}

/// The median over `blocks` of the noise of one block's mean on axis `i` (σ/√m).
fn median_mean_noise(blocks: &[&Block], i: usize) -> f64 {
    let mut v: Vec<f64> = blocks
        .iter()
        .map(|b| b.spread[i] / ((b.to + 1 - b.from) as f64).sqrt())
        .collect();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(0.0)
}

/// Per-block standard deviation of each of the six axes (as rates).
fn block_spreads(s: &Samples, per_block: usize, scale: f64) -> Vec<Block> {
    let n = s.len();
    let count = n / per_block;
    let mut out = Vec::with_capacity(count);
    for b in 0..count {
        let from = b * per_block;
        // The last block takes the remainder so that the final run reaches the last sample.
        let to = if b + 1 == count {
            n - 1
        } else {
            from + per_block - 1
        };
        let m = (to - from + 1) as f64;
        let mut mean = [0.0; 6];
        for k in from..=to {
            for i in 0..3 {
                mean[i] += s.gyro[k][i];
                mean[3 + i] += s.accel[k][i];
            }
        }
        mean.iter_mut().for_each(|v| *v /= m);
        let mut var = [0.0; 6];
        for k in from..=to {
            for i in 0..3 {
                var[i] += (s.gyro[k][i] - mean[i]).powi(2);
                var[3 + i] += (s.accel[k][i] - mean[3 + i]).powi(2);
            }
        }
        let spread = var.map(|v| (v / m).sqrt() * scale);
        let mean = mean.map(|v| v * scale);
        out.push(Block {
            from,
            to,
            spread,
            mean,
        });
    }
    out
}

/// Per-axis thresholds: `factor ×` the quiet quantile of block spreads, at least the floor.
fn thresholds(blocks: &[Block], opts: &RestOptions) -> [f64; 6] {
    let mut out = [0.0; 6];
    for (i, o) in out.iter_mut().enumerate() {
        let mut v: Vec<f64> = blocks.iter().map(|b| b.spread[i]).collect();
        v.sort_by(|a, b| a.total_cmp(b));
        let q = v[to_usize(v.len() as f64 * opts.quiet_quantile).min(v.len() - 1)];
        let floor = if i < 3 {
            opts.gyro_floor_rad_s
        } else {
            opts.accel_floor_m_s2
        };
        *o = (opts.factor * q).max(floor);
    }
    out
}

/// `Ok` when the window's mean rate is the Earth rate and its mean force is gravity; else the
/// measured |ω̄|, |f̄| and the expected g.
fn physically_at_rest(
    s: &Samples,
    from: usize,
    to: usize,
    scale: f64,
    earth: EarthModel,
    lat_rad: f64,
    opts: &RestOptions,
) -> Result<(), (f64, f64, f64)> {
    let m = (to - from + 1) as f64;
    let mut w = [0.0; 3];
    let mut f = [0.0; 3];
    let mut alt = 0.0;
    for k in from..=to {
        for i in 0..3 {
            w[i] += s.gyro[k][i];
            f[i] += s.accel[k][i];
        }
        alt += s.baro_alt_m[k];
    }
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt() * scale / m;
    let (rate, force) = (norm(w), norm(f));
    let g = earth.gravity(lat_rad.sin(), alt / m);
    let omega = earth.rate_rad_s();
    let ok = (rate - omega).abs() <= opts.earth_rate_tolerance * omega
        && (force - g).abs() <= opts.gravity_tolerance * g;
    if ok { Ok(()) } else { Err((rate, force, g)) }
}

//! The recalibration estimator (method.md §7, §9): from one flight, the five sensor errors,
//! the final position error, their covariance and quality flags.
//!
//! Variants: `paper` — one linearisation at the a-priori set, Euler at τ, single epoch, exact
//! D; `iterated` (default) — Gauss–Newton: re-run SINS, both alignments and both D on the
//! outputs compensated by the current estimate, solve for the step, repeat until it is below
//! tolerance (§9.1). The a-priori set is the linearisation start (§9.5).

use super::alignment::{
    self, AlignError, AlignJacobian, AlignJacobian6, RestMeans, gyrocompass, window_means,
};
use super::attitude::{Euler, wrap_angle};
use super::earth::{Earth, EarthModel};
use super::equations::{HEADING, LAT, LON, PITCH, ROLL, State, V_EAST, V_NORTH};
use super::frames::Vector;
use super::inputs::{Correction, InputSource};
use super::park_filter::{
    HALVES_CHI2_BOUND, HalvesCheck, ParkFilter, ParkFilterConfig, ParkSolution,
};
use super::recorder::{Gap, RecorderError, RecorderOptions, regularise};
use super::rest::{RestError, RestOptions, RestWindows, find_rest_windows};
use super::samples::Samples;
use super::sins::{self, Start};
use super::transition::{
    Covariance7, CrossCovariance, NoiseDensities, Propagator, Scheme, Transition,
};
use super::units::{DEG_PER_H, MICRO_G};
use crate::nav::count::to_usize;
use nalgebra::{SMatrix, SVector};

/// ε = (Δω_X, Δω_Y, Δω_Z, Δa_X, Δa_Z), SI.
pub type Epsilon = SVector<f64, 5>;
/// 5×5 matrices (M, Σ_ε).
pub type Matrix5 = SMatrix<f64, 5, 5>;

/// One flight as the estimator sees it.
#[derive(Clone, Copy, Debug)]
pub struct Flight<'a> {
    pub samples: &'a Samples,
    pub initial_lat_rad: f64,
    pub initial_lon_rad: f64,
    pub earth: EarthModel,
}

/// Which estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Variant {
    /// One linearisation, Euler at τ, single epoch, exact D (method.md §10).
    Paper,
    /// Gauss–Newton relinearisation (method.md §9.1).
    #[default]
    Iterated,
}

impl Variant {
    pub fn name(self) -> &'static str {
        match self {
            Variant::Paper => "paper",
            Variant::Iterated => "iterated",
        }
    }
}

impl std::str::FromStr for Variant {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Variant::Paper),
            "iterated" => Ok(Variant::Iterated),
            o => Err(format!(
                "unknown variant `{o}`, expected `paper` or `iterated`"
            )),
        }
    }
}

/// A full sensor bias set (the a-priori compensation): gyros X/Y/Z [rad/s], accels X/Y/Z [m/s²].
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct BiasSet {
    pub gyro_rad_s: [f64; 3],
    pub accel_m_s2: [f64; 3],
}

impl BiasSet {
    fn epsilon(&self) -> Epsilon {
        Epsilon::from([
            self.gyro_rad_s[0],
            self.gyro_rad_s[1],
            self.gyro_rad_s[2],
            self.accel_m_s2[0],
            self.accel_m_s2[2],
        ])
    }
}

/// How the estimator runs; every value configurable.
#[derive(Clone, Copy, Debug)]
pub struct CalibrationOptions {
    pub variant: Variant,
    /// The set the unit flew with; also the linearisation start.
    pub prior: BiasSet,
    /// Transition scheme; `None`: the variant's default (paper: Euler at τ; iterated: RK4 at 1 s).
    pub scheme: Option<Scheme>,
    /// Sensor noise densities for the covariance; `None`: no covariance.
    pub noise: Option<NoiseDensities>,
    pub rest: RestOptions,
    pub recorder: RecorderOptions,
    /// Refuse when the scaled condition number of M exceeds this (method.md §7).
    pub max_condition: f64,
    /// Flag as suspect above this condition number.
    pub warn_condition: f64,
    pub max_iterations: usize,
    pub tolerance_gyro_rad_s: f64,
    pub tolerance_accel_m_s2: f64,
    /// A step below this fraction of its own σ (under the weighting noise) also counts as
    /// converged: on a noisy 5 h flight Gauss–Newton's steps stall at ~1e-5 °/h and ~0.02 µg,
    /// the round-off floor of the filter, far above the absolute tolerances and far below σ.
    pub tolerance_sigma_fraction: f64,
    /// Half-width of the baro smoothing derivative when the log has no `baro_vs_m_s` [s].
    pub baro_smoothing_s: f64,
    /// Use the paper's level closed forms for D instead of the exact Jacobian (report column).
    pub closed_form_d: bool,
    /// 1σ of the IMU's true displacement while parked, for the fine alignment [m].
    pub park_sigma_position_m: f64,
}

impl Default for CalibrationOptions {
    fn default() -> Self {
        Self {
            variant: Variant::Iterated,
            prior: BiasSet::default(),
            scheme: None,
            noise: None,
            rest: RestOptions::default(),
            recorder: RecorderOptions::default(),
            max_condition: 100.0,
            warn_condition: 30.0,
            max_iterations: 10,
            tolerance_gyro_rad_s: 1e-6 * DEG_PER_H,
            tolerance_accel_m_s2: 1e-3 * MICRO_G,
            tolerance_sigma_fraction: 0.01,
            baro_smoothing_s: 0.5,
            closed_form_d: false,
            park_sigma_position_m: 0.01,
        }
    }
}

/// Why a flight cannot be calibrated.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error(transparent)]
    Recorder(#[from] RecorderError),
    #[error(
        "{what} at t = {t_s} s lies inside the {end} rest window: the alignment uses no invented samples"
    )]
    GapInRest {
        end: &'static str,
        t_s: f64,
        missing: usize,
        /// The gap in words ("a gap of 12 samples", "a recorder hold of 12 samples").
        what: String,
    },
    #[error(transparent)]
    Rest(#[from] RestError),
    #[error(transparent)]
    Align(#[from] AlignError),
    #[error(
        "the closing system is singular (scaled condition number {condition:.3e}): this flight does not make the sensor errors observable"
    )]
    Singular { condition: f64 },
    #[error(
        "the closing system is ill-conditioned: scaled condition number {condition:.1} above the limit {limit:.0}"
    )]
    IllConditioned { condition: f64, limit: f64 },
}

/// Accepted or suspect, with reasons.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Verdict {
    Accepted,
    Suspect,
}

impl Verdict {
    pub const ALL: [Verdict; 2] = [Verdict::Accepted, Verdict::Suspect];

    /// Its stable wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Accepted => "accepted",
            Verdict::Suspect => "suspect",
        }
    }

    pub fn parse(s: &str) -> Option<Verdict> {
        Verdict::ALL.into_iter().find(|v| v.as_str() == s)
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct Quality {
    pub verdict: Verdict,
    pub reasons: Vec<String>,
}

/// Why the estimator stopped (method.md §7): its iteration's own account of the answer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Termination {
    /// The last step was below the absolute tolerances (biases and attitude).
    Converged,
    /// The last step was below its own σ fraction: the round-off floor of a noisy flight,
    /// far below what the data can tell.
    NoMeasurableChange,
    /// The steps contract so fast that all further passes together would move the answer by
    /// less than the σ fraction: the last pass's step was applied and the confirming pass
    /// that would change nothing measurable was not run.
    NextStepNegligible,
    /// The iteration limit came with the step still above both tolerances.
    MaxIterations,
    /// The paper's variant: one linearisation, by definition.
    SinglePass,
}

impl Termination {
    pub const ALL: [Termination; 5] = [
        Termination::Converged,
        Termination::NoMeasurableChange,
        Termination::NextStepNegligible,
        Termination::MaxIterations,
        Termination::SinglePass,
    ];

    /// Its stable wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            Termination::Converged => "converged",
            Termination::NoMeasurableChange => "no_measurable_change",
            Termination::NextStepNegligible => "next_step_negligible",
            Termination::MaxIterations => "max_iterations",
            Termination::SinglePass => "single_pass",
        }
    }

    pub fn parse(s: &str) -> Option<Termination> {
        Termination::ALL.into_iter().find(|t| t.as_str() == s)
    }

    /// Whether the answer is final: every termination but the iteration limit.
    pub fn converged(self) -> bool {
        self != Termination::MaxIterations
    }
}

/// The size of one Gauss–Newton step, in boundary units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    pub gyro_max_deg_h: f64,
    pub accel_max_ug: f64,
}

/// The estimator's result (method.md §7 definitions).
#[derive(Clone, Debug, PartialEq)]
pub struct Estimate {
    pub variant: Variant,
    /// Total errors of the raw outputs (a-priori included), SI.
    pub epsilon: Epsilon,
    /// Final position of the SINS on the outputs compensated by the a-priori set [rad].
    pub sins_final_lat_rad: f64,
    pub sins_final_lon_rad: f64,
    /// Corrected final position [rad].
    pub corrected_final_lat_rad: f64,
    pub corrected_final_lon_rad: f64,
    /// Final position error = SINS (a-priori) − corrected: (δφ, δλ) [rad] and north/east [m].
    pub final_position_error_rad: [f64; 2],
    pub final_position_error_m: [f64; 2],
    pub condition_number: f64,
    pub iterations: usize,
    pub termination: Termination,
    pub steps: Vec<Step>,
    pub rest: RestWindows,
    /// Σ_ε (SI), when noise levels were given.
    pub covariance: Option<Matrix5>,
    /// Covariance of the final position error, north/east [m²].
    pub final_position_covariance_m2: Option<SMatrix<f64, 2, 2>>,
    pub quality: Quality,
    /// Gaps the recorder left that were bridged (none inside a rest window).
    pub gaps: Vec<Gap>,
    /// The fine alignment's weighted residual per park (initial, final) and its degrees of
    /// freedom (iterated variant).
    pub park_chi2: Option<[(f64, usize); 2]>,
    /// Whether each park's two halves agree after compensation (iterated variant).
    pub park_halves: Option<[HalvesCheck; 2]>,
    /// The last linearisation's F, D_end and M (for reports and experiments).
    pub transition: Transition,
    /// The SINS solution of the last linearisation (compensated by the set it was
    /// linearised at), decimated to at most [`TRACK_POINTS`] (lat, lon) pairs [deg]: the
    /// flight's ground track for plots, at no extra navigation.
    pub ground_track_deg: Vec<[f64; 2]>,
}

/// Points of an estimate's decimated ground track, at most.
pub const TRACK_POINTS: usize = 96;

/// Keeps every n-th SINS position of a pass so that a whole flight fits [`TRACK_POINTS`].
struct TrackRecorder {
    start: usize,
    every: usize,
    points: Vec<[f64; 2]>,
}

impl TrackRecorder {
    fn new(start: usize, last: usize) -> Self {
        Self {
            start,
            // At most TRACK_POINTS − 1 multiples of `every` in [0, last − start], and the last.
            every: (last - start) / (TRACK_POINTS - 2) + 1,
            points: Vec::with_capacity(TRACK_POINTS + 1),
        }
    }

    fn observe(&mut self, k: usize, x: &State<f64>, last: usize) {
        if (k - self.start) % self.every == 0 || k == last {
            self.points.push([x[LAT].to_degrees(), x[LON].to_degrees()]);
        }
    }
}

impl Estimate {
    pub fn gyro_drift_rad_s(&self) -> [f64; 3] {
        [self.epsilon[0], self.epsilon[1], self.epsilon[2]]
    }
    /// Accelerometer X and Z biases [m/s²].
    pub fn accel_bias_m_s2(&self) -> [f64; 2] {
        [self.epsilon[3], self.epsilon[4]]
    }
    /// 1σ of ε (SI), when the covariance is known.
    pub fn sigma(&self) -> Option<Epsilon> {
        self.covariance
            .map(|c| Epsilon::from_fn(|i, _| c[(i, i)].max(0.0).sqrt()))
    }
    /// 1σ of the final position error north/east [m].
    pub fn final_position_sigma_m(&self) -> Option<[f64; 2]> {
        self.final_position_covariance_m2
            .map(|c| [c[(0, 0)].max(0.0).sqrt(), c[(1, 1)].max(0.0).sqrt()])
    }
}

/// One linearisation: SINS, alignments, F and the closing system at one compensation.
struct Pass {
    final_state: State<f64>,
    track: Vec<[f64; 2]>,
    f: Transition,
    m: Matrix5,
    y: Epsilon,
    /// Noise covariance of y and of (r, y), when noise is known.
    noise: Option<PassNoise>,
}

struct PassNoise {
    p: Covariance7,
    /// Cov of the final window's mean noise (6×6) and the alignment's sensitivity to it.
    mean_noise: SMatrix<f64, 6, 6>,
    d6_end: AlignJacobian6,
    /// Cov(x_N, n̄_end).
    cross: CrossCovariance,
}

/// What every pass starts from: the samples on their nominal grid with the bridged gaps, and
/// the rest windows — refused when a gap falls inside a park. `regular`: the gaps of samples
/// the caller already put on the grid ([`super::recorder::regularise_in_place`]).
fn prepare<'a>(
    flight: &Flight<'a>,
    regular: Option<Vec<Gap>>,
    opts: &CalibrationOptions,
) -> Result<(std::borrow::Cow<'a, Samples>, Vec<Gap>, RestWindows), CalibrationError> {
    let (samples, gaps) = match regular {
        Some(gaps) => (std::borrow::Cow::Borrowed(flight.samples), gaps),
        None => regularise(flight.samples, &opts.recorder)?,
    };
    let windows = find_rest_windows(&samples, flight.earth, flight.initial_lat_rad, &opts.rest)?;
    for g in &gaps {
        for (end, w) in [("initial", windows.initial), ("final", windows.last)] {
            // A park is where the alignment happens: nothing there may be invented.
            if g.first <= w.end && g.first + g.missing > w.start {
                return Err(CalibrationError::GapInRest {
                    end,
                    t_s: samples.t_s[g.first],
                    missing: g.missing,
                    what: g.what(),
                });
            }
        }
    }
    Ok((samples, gaps, windows))
}

/// Calibrates one flight.
pub fn calibrate(
    flight: &Flight<'_>,
    opts: &CalibrationOptions,
) -> Result<Estimate, CalibrationError> {
    calibrate_prepared(flight, None, opts)
}

/// Calibrates one flight whose samples are already on the grid with `gaps` bridged (by
/// [`super::recorder::regularise_in_place`], which spares the copy [`calibrate`] makes of a
/// log with gaps).
pub fn calibrate_regular(
    flight: &Flight<'_>,
    gaps: Vec<Gap>,
    opts: &CalibrationOptions,
) -> Result<Estimate, CalibrationError> {
    calibrate_prepared(flight, Some(gaps), opts)
}

fn calibrate_prepared(
    flight: &Flight<'_>,
    regular: Option<Vec<Gap>>,
    opts: &CalibrationOptions,
) -> Result<Estimate, CalibrationError> {
    let (samples, gaps, windows) = prepare(flight, regular, opts)?;
    let flight = &Flight {
        samples: &samples,
        ..*flight
    };
    if opts.variant == Variant::Iterated {
        return calibrate_filtered(flight, windows, &gaps, opts);
    }
    // The paper variant (method.md §10): one linearisation at the a-priori set.
    let scheme = opts.scheme.unwrap_or(Scheme::Euler);
    let prior_y_accel = opts.prior.accel_m_s2[1];
    let prior = opts.prior.epsilon();
    let pass = linearised_pass(
        flight,
        &windows,
        &correction(&prior, prior_y_accel),
        scheme,
        opts,
    )?;
    let sins_prior_final = (pass.final_state[LAT], pass.final_state[LON]);
    let (delta, condition) = solve(&pass.m, &pass.y, opts)?;
    let eps = prior + delta;
    let steps = vec![Step {
        gyro_max_deg_h: delta.fixed_rows::<3>(0).amax() / DEG_PER_H,
        accel_max_ug: delta.fixed_rows::<2>(3).amax() / MICRO_G,
    }];
    let f1 = pass.f.fixed_rows::<2>(0);
    let dr = f1 * delta;
    let corrected = (pass.final_state[LAT] - dr[0], pass.final_state[LON] - dr[1]);
    let (covariance, position_covariance_rad2) = match &pass.noise {
        Some(n) => {
            let (sigma, pos) = covariances(&pass, n);
            (Some(sigma), Some(pos))
        }
        None => (None, None),
    };
    Ok(finish(
        flight,
        opts,
        Solved {
            track: pass.track,
            epsilon: eps,
            sins_final: sins_prior_final,
            corrected,
            condition,
            termination: Termination::SinglePass,
            steps,
            rest: windows,
            gaps: gaps.to_vec(),
            park_chi2: None,
            park_halves: None,
            covariance,
            position_covariance_rad2,
            transition: pass.f,
        },
    ))
}

/// The park filter's default error-model step: an even number of samples near 1 s (RK4's
/// midpoint must fall on a sample).
fn fine_alignment_step_samples(rate_hz: f64) -> usize {
    to_usize((2.0 * (rate_hz / 2.0).round()).max(2.0))
}

/// Noise densities that weight the park filter when the caller gave none (the navigation
/// class of method.md §12); without given noise no covariance is reported, and noise-free
/// data converge to the same fixed point whatever the weights.
const WEIGHTING_NOISE: NoiseDensities = NoiseDensities {
    gyro_rad_sqrt_s: 0.002 * super::units::DEG_PER_SQRT_H,
    accel_m_s2_sqrt_hz: 10.0 * MICRO_G,
};

/// Start-attitude steps below this count as no change [rad].
const ATTITUDE_TOLERANCE_RAD: f64 = 1e-7;

/// The iterated variant: Gauss–Newton (method.md §9.1) whose linear solve is the fine
/// alignment over both parks ([`super::park_filter`]) — the unknowns are ε and the start
/// attitude's error, the parks say "the IMU did not travel".
fn calibrate_filtered(
    flight: &Flight<'_>,
    windows: RestWindows,
    gaps: &[Gap],
    opts: &CalibrationOptions,
) -> Result<Estimate, CalibrationError> {
    let step_samples = match opts.scheme {
        Some(Scheme::Euler) => 1,
        Some(Scheme::Rk4 { step_samples }) | Some(Scheme::EulerStep { step_samples }) => {
            step_samples
        }
        None => fine_alignment_step_samples(flight.samples.rate_hz),
    };
    let prior_y_accel = opts.prior.accel_m_s2[1];
    let mut eps = opts.prior.epsilon();
    let coarse = InputSource::new(
        flight.samples,
        &correction(&eps, prior_y_accel),
        opts.baro_smoothing_s,
    );
    let mut attitude = gyrocompass(&window_means(
        &coarse,
        windows.initial.start,
        windows.initial.end,
    ))?;
    let mut steps = Vec::new();
    let mut sins_prior_final = None;
    let mut previous_scaled = None;
    let (pass, condition, termination) = loop {
        let pass = filtered_pass(
            flight,
            &coarse.with_correction(&correction(&eps, prior_y_accel)),
            &windows,
            attitude,
            step_samples,
            gaps,
            opts,
        )?;
        if sins_prior_final.is_none() {
            sins_prior_final = Some((pass.final_state[LAT], pass.final_state[LON]));
        }
        let condition = checked_condition(&pass.m, opts)?;
        let u = pass.solution.u;
        let delta = Epsilon::from_fn(|i, _| u[i]);
        eps += delta;
        attitude = Euler::new(
            attitude.heading_rad - u[5],
            attitude.pitch_rad - u[6],
            attitude.roll_rad - u[7],
        );
        let attitude_step = u.fixed_rows::<3>(5).amax();
        steps.push(Step {
            gyro_max_deg_h: delta.fixed_rows::<3>(0).amax() / DEG_PER_H,
            accel_max_ug: delta.fixed_rows::<2>(3).amax() / MICRO_G,
        });
        let absolute = delta.fixed_rows::<3>(0).amax() < opts.tolerance_gyro_rad_s
            && delta.fixed_rows::<2>(3).amax() < opts.tolerance_accel_m_s2
            && attitude_step < ATTITUDE_TOLERANCE_RAD;
        let scaled = scaled_step(&u, &pass.solution.cov_u);
        let within_sigma = scaled < opts.tolerance_sigma_fraction;
        let termination = if absolute {
            Termination::Converged
        } else if within_sigma {
            Termination::NoMeasurableChange
        } else if remainder_negligible(previous_scaled, scaled, opts.tolerance_sigma_fraction) {
            Termination::NextStepNegligible
        } else {
            Termination::MaxIterations
        };
        previous_scaled = Some(scaled);
        if termination.converged() || steps.len() >= opts.max_iterations.max(1) {
            break (pass, condition, termination);
        }
    };
    let x = pass.solution.x_final;
    let corrected = (
        pass.final_state[LAT] - x[LAT],
        pass.final_state[LON] - x[LON],
    );
    let (covariance, position_covariance_rad2) = match opts.noise {
        Some(_) => (
            Some(pass.solution.cov_u.fixed_view::<5, 5>(0, 0).into_owned()),
            Some(
                pass.solution
                    .cov_x_final
                    .fixed_view::<2, 2>(0, 0)
                    .into_owned(),
            ),
        ),
        None => (None, None),
    };
    Ok(finish(
        flight,
        opts,
        Solved {
            track: pass.track,
            epsilon: eps,
            sins_final: sins_prior_final.unwrap_or(corrected),
            corrected,
            condition,
            termination,
            steps,
            rest: windows,
            gaps: gaps.to_vec(),
            park_chi2: Some(std::array::from_fn(|i| {
                (pass.solution.chi2[i], pass.solution.dof[i])
            })),
            park_halves: Some(pass.solution.halves),
            covariance,
            position_covariance_rad2,
            transition: pass.f,
        },
    ))
}

/// The largest component of a Gauss–Newton step (ε and the start attitude) in its own σ; not
/// finite where a σ is not.
fn scaled_step(u: &SVector<f64, 8>, cov_u: &SMatrix<f64, 8, 8>) -> f64 {
    (0..8)
        .map(|i| u[i].abs() / cov_u[(i, i)].sqrt())
        .fold(0.0, |m, v| {
            if v.is_nan() || m.is_nan() {
                f64::NAN
            } else {
                m.max(v)
            }
        })
}

/// Whether the passes not yet run could together change the answer by less than `fraction`
/// of its σ, from the last two steps (in σ): at a contraction `r = last / before` below ½ the
/// steps still to come sum to at most `last · r / (1 − r)` (Gauss–Newton near its fixed point
/// contracts faster than that — quadratically — so the bound is conservative). Never after
/// the first pass, which has no rate to go by.
fn remainder_negligible(before: Option<f64>, last: f64, fraction: f64) -> bool {
    let Some(before) = before.filter(|b| b.is_finite() && *b > 0.0) else {
        return false;
    };
    let r = last / before;
    r.is_finite() && r < 0.5 && last * r / (1.0 - r) < fraction
}

/// One linearisation of the iterated variant on `src` (the samples under the pass's
/// correction): the SINS from the initial park's first sample with `attitude`, the park
/// filter beside it, and the classic M for the condition number.
fn filtered_pass(
    flight: &Flight<'_>,
    src: &InputSource<'_>,
    windows: &RestWindows,
    attitude: Euler,
    step_samples: usize,
    gaps: &[Gap],
    opts: &CalibrationOptions,
) -> Result<FilteredPass, CalibrationError> {
    let (w0, w1) = (windows.initial, windows.last);
    let last = flight.samples.len() - 1;
    let per_second = to_usize(flight.samples.rate_hz.round().max(1.0));
    let cfg = ParkFilterConfig {
        parks: [(w0.start, w0.end), (w1.start, w1.end)],
        step_samples,
        measure_every: if step_samples > 1 {
            step_samples
        } else {
            per_second
        },
        sigma_position_m: opts.park_sigma_position_m,
        noise: opts.noise.unwrap_or(WEIGHTING_NOISE),
    };
    let bridged: Vec<(usize, usize, [f64; 2])> = gaps
        .iter()
        .map(|g| (g.first, g.missing, g.error_bound))
        .collect();
    let tau = flight.samples.period_s();
    let mut filter =
        ParkFilter::new(&flight.earth, cfg, tau, w0.start, last).with_bridged_gaps(&bridged);
    let start = Start {
        index: w0.start,
        lat_rad: flight.initial_lat_rad,
        lon_rad: flight.initial_lon_rad,
        v_north_m_s: 0.0,
        v_east_m_s: 0.0,
        attitude,
    };
    let mut track = TrackRecorder::new(w0.start, last);
    let final_state = sins::navigate(&flight.earth, src, &start, |k, x, i| {
        track.observe(k, x, last);
        filter.observe(k, x, i)
    });
    let solution = filter.solve().map_err(|_| CalibrationError::Singular {
        condition: f64::INFINITY,
    })?;
    // The classic closing matrix of §7 for the observability figure: x₀ = D_start ε.
    let start_means = window_means(src, w0.start, w0.end);
    let end_means = window_means(src, w1.start, w1.end);
    gyrocompass(&end_means)?;
    let d_start = alignment::jacobian(&start_means);
    let d_end = alignment::jacobian(&end_means);
    let x_n = solution.sensitivity;
    let f: Transition =
        x_n.fixed_view::<7, 5>(0, 0).into_owned() + x_n.fixed_view::<7, 3>(0, 5) * d_start;
    Ok(FilteredPass {
        final_state,
        track: track.points,
        m: closing_matrix(&f, &d_end),
        f,
        solution,
    })
}

struct FilteredPass {
    final_state: State<f64>,
    track: Vec<[f64; 2]>,
    f: Transition,
    m: Matrix5,
    solution: ParkSolution,
}

/// `M = [F2 ; F3 − D_end]` (method.md §7).
fn closing_matrix(f: &Transition, d_end: &AlignJacobian) -> Matrix5 {
    let mut m = Matrix5::zeros();
    m.fixed_rows_mut::<2>(0)
        .copy_from(&f.fixed_rows::<2>(V_NORTH));
    m.fixed_rows_mut::<3>(2)
        .copy_from(&(f.fixed_rows::<3>(HEADING) - d_end));
    m
}

/// What both variants hand to [`finish`].
struct Solved {
    track: Vec<[f64; 2]>,
    epsilon: Epsilon,
    sins_final: (f64, f64),
    corrected: (f64, f64),
    condition: f64,
    termination: Termination,
    steps: Vec<Step>,
    rest: RestWindows,
    gaps: Vec<Gap>,
    park_chi2: Option<[(f64, usize); 2]>,
    park_halves: Option<[HalvesCheck; 2]>,
    covariance: Option<Matrix5>,
    /// Final position error covariance (δφ, δλ) [rad²].
    position_covariance_rad2: Option<SMatrix<f64, 2, 2>>,
    transition: Transition,
}

/// Final position error in metres, quality flags and the [`Estimate`].
fn finish(flight: &Flight<'_>, opts: &CalibrationOptions, s: Solved) -> Estimate {
    let final_alt = *flight.samples.baro_alt_m.last().unwrap_or(&0.0);
    let radii = flight.earth.radii(s.corrected.0.sin(), final_alt);
    let to_m = [radii.north_m, radii.east_m * s.corrected.0.cos()];
    let err_rad = [
        s.sins_final.0 - s.corrected.0,
        s.sins_final.1 - s.corrected.1,
    ];
    let j = SMatrix::<f64, 2, 2>::from_diagonal(&nalgebra::Vector2::new(to_m[0], to_m[1]));
    let mut reasons = Vec::new();
    if !s.termination.converged() {
        reasons.push(format!(
            "not converged after {} iterations (last step {:.2e} °/h, {:.2e} µg)",
            s.steps.len(),
            s.steps.last().map_or(0.0, |s| s.gyro_max_deg_h),
            s.steps.last().map_or(0.0, |s| s.accel_max_ug)
        ));
    }
    if s.condition > opts.warn_condition {
        reasons.push(format!(
            "weak observability: condition number {:.1} above {:.0}",
            s.condition, opts.warn_condition
        ));
    }
    for (end, (chi2, dof)) in ["initial", "final"]
        .iter()
        .zip(s.park_chi2.iter().flatten())
    {
        // One-sided 0.1 % bound of χ² by its normal approximation.
        let bound = *dof as f64 + 3.09 * (2.0 * *dof as f64).sqrt();
        if *chi2 > bound {
            reasons.push(format!(
                "the {end} park is not a park: its zero-displacement residual χ² = {chi2:.0} over {dof} measurements exceeds {bound:.0} (the IMU travelled while parked?)"
            ));
        }
    }
    for (end, h) in ["initial", "final"]
        .iter()
        .zip(s.park_halves.iter().flatten())
    {
        if !h.agrees() {
            reasons.push(format!(
                "the {end} park's halves disagree: their zero-displacement innovations read ({:.1}, {:.1}) then ({:.1}, {:.1}) σ north, east (χ² = {:.1} above {:.1}) — an accelerometer shift or a tilt the gyros did not see",
                h.z[0][0],
                h.z[0][1],
                h.z[1][0],
                h.z[1][1],
                h.chi2,
                HALVES_CHI2_BOUND
            ));
        }
    }
    let quality = Quality {
        verdict: if reasons.is_empty() {
            Verdict::Accepted
        } else {
            Verdict::Suspect
        },
        reasons,
    };
    Estimate {
        variant: opts.variant,
        epsilon: s.epsilon,
        sins_final_lat_rad: s.sins_final.0,
        sins_final_lon_rad: s.sins_final.1,
        corrected_final_lat_rad: s.corrected.0,
        corrected_final_lon_rad: s.corrected.1,
        final_position_error_rad: err_rad,
        final_position_error_m: [err_rad[0] * to_m[0], err_rad[1] * to_m[1]],
        condition_number: s.condition,
        iterations: s.steps.len(),
        termination: s.termination,
        steps: s.steps,
        rest: s.rest,
        covariance: s.covariance,
        final_position_covariance_m2: s.position_covariance_rad2.map(|p| j * p * j),
        quality,
        gaps: s.gaps,
        park_chi2: s.park_chi2,
        park_halves: s.park_halves,
        transition: s.transition,
        ground_track_deg: s.track,
    }
}

/// The correction that compensates the outputs by ε (and the prior's unestimated Y accel).
pub fn correction(eps: &Epsilon, accel_y_m_s2: f64) -> Correction {
    Correction {
        gyro_rad_s: Vector::body(eps[0], eps[1], eps[2]),
        accel_m_s2: Vector::body(eps[3], accel_y_m_s2, eps[4]),
    }
}

/// Alignment Jacobian, exact or the paper's level closed forms (method.md §4).
fn alignment_jacobian(
    m: &RestMeans,
    heading_rad: f64,
    lat_rad: f64,
    closed_form: bool,
) -> AlignJacobian {
    if !closed_form {
        return alignment::jacobian(m);
    }
    let omega_c = super::earth::EARTH_RATE_RAD_S * lat_rad.cos();
    let g = super::earth::PAPER_G_M_S2;
    let mut d = AlignJacobian::zeros();
    d[(0, 0)] = -heading_rad.sin() / omega_c;
    d[(0, 2)] = -heading_rad.cos() / omega_c;
    d[(1, 3)] = 1.0 / g;
    d[(2, 4)] = -1.0 / g;
    d
}

/// Covariance of an alignment's angles from the white noise averaged over its window.
fn alignment_noise(
    d6: &AlignJacobian6,
    noise: &NoiseDensities,
    duration_s: f64,
) -> SMatrix<f64, 3, 3> {
    let q = noise.q() / duration_s.max(1e-9);
    d6 * q * d6.transpose()
}

fn linearised_pass(
    flight: &Flight<'_>,
    windows: &RestWindows,
    corr: &Correction,
    scheme: Scheme,
    opts: &CalibrationOptions,
) -> Result<Pass, CalibrationError> {
    let src = InputSource::new(flight.samples, corr, opts.baro_smoothing_s);
    let (w0, w1) = (windows.initial, windows.last);
    let lat = flight.initial_lat_rad;

    let start_means = window_means(&src, w0.start, w0.end);
    let start_att = gyrocompass(&start_means)?;
    let d_start = alignment_jacobian(&start_means, start_att.heading_rad, lat, opts.closed_form_d);
    let mut f0 = Transition::zeros();
    f0.fixed_rows_mut::<3>(HEADING).copy_from(&d_start);
    let p0 = opts.noise.map(|n| {
        let mut p = Covariance7::zeros();
        let a = alignment_noise(
            &alignment::jacobian6(&start_means),
            &n,
            start_means.duration_s + flight.samples.period_s(),
        );
        p.fixed_view_mut::<3, 3>(HEADING, HEADING).copy_from(&a);
        (n, p)
    });

    let last = flight.samples.len() - 1;
    let start = Start {
        index: w0.end,
        lat_rad: lat,
        lon_rad: flight.initial_lon_rad,
        v_north_m_s: 0.0,
        v_east_m_s: 0.0,
        attitude: start_att,
    };
    let tau = flight.samples.period_s();
    let mut prop = Propagator::new(&flight.earth, scheme, tau, start.index, last, f0, p0)
        .with_final_window(w1.start, w1.duration_s() + tau);
    let mut track = TrackRecorder::new(start.index, last);
    let final_state = sins::navigate(&flight.earth, &src, &start, |k, x, i| {
        track.observe(k, x, last);
        prop.observe(k, x, i)
    });

    let end_means = window_means(&src, w1.start, w1.end);
    let end_att = gyrocompass(&end_means)?;
    let lat_end = final_state[LAT];
    let d_end = alignment_jacobian(&end_means, end_att.heading_rad, lat_end, opts.closed_form_d);
    let f = prop.transition();
    let m = closing_matrix(&f, &d_end);
    let y = Epsilon::from([
        final_state[V_NORTH],
        final_state[V_EAST],
        wrap_angle(final_state[HEADING] - end_att.heading_rad),
        final_state[PITCH] - end_att.pitch_rad,
        wrap_angle(final_state[ROLL] - end_att.roll_rad),
    ]);
    let noise = match (opts.noise, prop.covariance()) {
        (Some(n), Some(p)) => Some(PassNoise {
            p,
            mean_noise: n.q() / (end_means.duration_s + tau),
            d6_end: alignment::jacobian6(&end_means),
            cross: prop.cross_covariance(),
        }),
        _ => None,
    };
    Ok(Pass {
        final_state,
        track: track.points,
        f,
        m,
        y,
        noise,
    })
}

/// Column scales of M: 0.01 °/h for gyros, 10 µg for accels (method.md §7).
fn column_scales() -> Epsilon {
    let g = 0.01 * DEG_PER_H;
    let a = 10.0 * MICRO_G;
    Epsilon::from([g, g, g, a, a])
}

/// The unit-free condition number of method.md §7: columns to 0.01 °/h and 10 µg, rows
/// normalised, then the 2-norm condition number.
pub fn scaled_condition(m: &Matrix5) -> f64 {
    let s = column_scales();
    let mut ms = m * Matrix5::from_diagonal(&s);
    for mut row in ms.row_iter_mut() {
        let n = row.norm();
        if n > 0.0 {
            row /= n;
        }
    }
    let sv = ms.singular_values();
    let (max, min) = (sv.max(), sv.min());
    if min <= 0.0 { f64::INFINITY } else { max / min }
}

/// The scaled condition number of M, refusing singular or ill-conditioned systems.
fn checked_condition(m: &Matrix5, opts: &CalibrationOptions) -> Result<f64, CalibrationError> {
    let condition = scaled_condition(m);
    if !condition.is_finite() || condition > 1e12 {
        return Err(CalibrationError::Singular { condition });
    }
    if condition > opts.max_condition {
        return Err(CalibrationError::IllConditioned {
            condition,
            limit: opts.max_condition,
        });
    }
    Ok(condition)
}

/// Solves M δ = y after scaling, refusing singular or ill-conditioned systems.
fn solve(
    m: &Matrix5,
    y: &Epsilon,
    opts: &CalibrationOptions,
) -> Result<(Epsilon, f64), CalibrationError> {
    let condition = checked_condition(m, opts)?;
    let s = Matrix5::from_diagonal(&column_scales());
    let z = (m * s)
        .lu()
        .solve(y)
        .ok_or(CalibrationError::Singular { condition })?;
    Ok((s * z, condition))
}

/// Σ_ε = M⁻¹ S M⁻ᵀ and the final position error covariance (rad²), method.md §9.3.
///
/// `y = H x − E n̄` where H picks (v_N, v_E, ψ, θ, γ) from x and `E = [0; D6_end]` maps the
/// final window's mean noise n̄ into the alignment; x and n̄ are correlated through the noise
/// the SINS integrates inside that window (C = Cov(x, n̄)).
fn covariances(pass: &Pass, n: &PassNoise) -> (Matrix5, SMatrix<f64, 2, 2>) {
    let rows = [V_NORTH, V_EAST, HEADING, PITCH, ROLL];
    let h = SMatrix::<f64, 5, 7>::from_fn(|i, j| if rows[i] == j { 1.0 } else { 0.0 });
    let mut e = SMatrix::<f64, 5, 6>::zeros();
    e.fixed_rows_mut::<3>(2).copy_from(&n.d6_end);
    let hc_et = h * n.cross * e.transpose();
    let s = h * n.p * h.transpose() + e * n.mean_noise * e.transpose() - hc_et - hc_et.transpose();
    let m_inv = pass.m.try_inverse().unwrap_or_else(Matrix5::zeros);
    let sigma = m_inv * s * m_inv.transpose();
    let f1 = pass.f.fixed_rows::<2>(0).into_owned();
    let p_rr = n.p.fixed_view::<2, 2>(0, 0).into_owned();
    let p_ry = n.p.fixed_rows::<2>(0) * h.transpose() - n.cross.fixed_rows::<2>(0) * e.transpose();
    let k = f1 * m_inv; // corrected position error = n_r − K n_y
    let pos = p_rr + k * s * k.transpose() - p_ry * k.transpose() - k * p_ry.transpose();
    (sigma, pos)
}

/// What [`time_one_pass`] runs: the three ways of making one linearisation, for `recal bench`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PassKind {
    /// The SINS from the initial park's first sample with the park filter beside it (today).
    FineAlignment,
    /// Gyrocompass at the initial park's end, the SINS with the §6 transition propagator
    /// (RK4 at 1 s) beside it — the alignment the fine alignment replaced.
    Classic,
    /// The SINS alone from the initial park's first sample: the floor under both.
    SinsOnly,
}

/// One linearisation pass of `kind` over `flight`, at the prior, after the same
/// preparation and coarse attitude as [`calibrate`] — so that a benchmark
/// can time what the alignment itself costs per pass. The result is the final state only.
pub fn time_one_pass(
    flight: &Flight<'_>,
    opts: &CalibrationOptions,
    kind: PassKind,
) -> Result<State<f64>, CalibrationError> {
    let (samples, gaps, windows) = prepare(flight, None, opts)?;
    let flight = &Flight {
        samples: &samples,
        ..*flight
    };
    let corr = correction(&opts.prior.epsilon(), opts.prior.accel_m_s2[1]);
    let src = InputSource::new(flight.samples, &corr, opts.baro_smoothing_s);
    let attitude = gyrocompass(&window_means(
        &src,
        windows.initial.start,
        windows.initial.end,
    ))?;
    let per_second = to_usize(flight.samples.rate_hz.round().max(1.0));
    match kind {
        PassKind::FineAlignment => {
            let step = fine_alignment_step_samples(flight.samples.rate_hz);
            filtered_pass(flight, &src, &windows, attitude, step, &gaps, opts)
                .map(|p| p.final_state)
        }
        PassKind::Classic => {
            let scheme = Scheme::Rk4 {
                step_samples: per_second,
            };
            linearised_pass(flight, &windows, &corr, scheme, opts).map(|p| p.final_state)
        }
        PassKind::SinsOnly => {
            let start = Start {
                index: windows.initial.start,
                lat_rad: flight.initial_lat_rad,
                lon_rad: flight.initial_lon_rad,
                v_north_m_s: 0.0,
                v_east_m_s: 0.0,
                attitude,
            };
            Ok(sins::navigate(&flight.earth, &src, &start, |_, _, _| {}))
        }
    }
}

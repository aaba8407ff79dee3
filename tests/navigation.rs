//! Physical tests of the navigation engine and the simulator (method.md §2, §3, §11).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use nalgebra::Matrix3;
use recal::nav::attitude::{Euler, wrap_angle};
use recal::nav::earth::{Earth, EarthModel};
use recal::nav::equations::{self, HEADING, LAT, LON, PITCH, ROLL, V_EAST, V_NORTH, Vertical};
use recal::nav::frames::{Nav, Vector};
use recal::nav::inputs::{Correction, InputSource};
use recal::nav::samples::SampleKind;
use recal::nav::sins::{self, Start};
use recal::sim::imu::{body_rate_relative_to_nav, ideal_output};
use recal::sim::profile::{FlightPlan, ProfileParams};
use recal::sim::sensors::{BiasSet, SensorErrors};
use recal::sim::trajectory::{Trajectory, TruthState};
use recal::sim::{SimConfig, simulate};

fn start_from_truth(t: &TruthState, index: usize) -> Start {
    Start {
        index,
        lat_rad: t.lat_rad,
        lon_rad: t.lon_rad,
        v_north_m_s: t.velocity.n(),
        v_east_m_s: t.velocity.e(),
        attitude: t.attitude,
    }
}

/// Largest differences between the SINS and the truth over a whole flight.
#[derive(Debug, Default)]
struct MaxErrors {
    position_m: f64,
    velocity_m_s: f64,
    attitude_rad: f64,
}

fn ideal_run(earth: EarthModel, kind: SampleKind) -> MaxErrors {
    ideal_run_on(ProfileParams::heavy_5h(), earth, kind)
}

fn ideal_run_on(profile: ProfileParams, earth: EarthModel, kind: SampleKind) -> MaxErrors {
    let config = SimConfig {
        profile,
        earth,
        sample_kind: kind,
        ..SimConfig::default()
    };
    let flight = simulate(&config);
    let src = InputSource::new(&flight.samples, &Correction::default(), 0.5);
    let start = start_from_truth(&flight.truth[0], 0);
    let mut worst = MaxErrors::default();
    sins::navigate(&earth, &src, &start, |k, x, _| {
        let t = &flight.truth[k];
        let radii = earth.radii(t.lat_rad.sin(), t.alt_m);
        let dn = (x[LAT] - t.lat_rad) * radii.north_m;
        let de = (x[LON] - t.lon_rad) * radii.east_m * t.lat_rad.cos();
        worst.position_m = worst.position_m.max(dn.hypot(de));
        let dv = (x[V_NORTH] - t.velocity.n()).hypot(x[V_EAST] - t.velocity.e());
        worst.velocity_m_s = worst.velocity_m_s.max(dv);
        let da = [
            wrap_angle(x[HEADING] - t.attitude.heading_rad),
            x[PITCH] - t.attitude.pitch_rad,
            x[ROLL] - t.attitude.roll_rad,
        ];
        for d in da {
            worst.attitude_rad = worst.attitude_rad.max(d.abs());
        }
    });
    worst
}

fn assert_reproduces(earth: EarthModel, kind: SampleKind) {
    let e = ideal_run(earth, kind);
    eprintln!("{earth} {kind}: {e:?}");
    assert!(e.position_m < 2e-4, "{earth} {kind}: {e:?}");
    assert!(e.velocity_m_s < 1e-5, "{earth} {kind}: {e:?}");
    assert!(e.attitude_rad < 1e-9, "{earth} {kind}: {e:?}");
}

#[test]
fn with_ideal_sensors_the_sins_reproduces_the_whole_reference_flight_wgs84_rates() {
    assert_reproduces(EarthModel::Wgs84, SampleKind::Rate);
}

#[test]
fn with_ideal_sensors_the_sins_reproduces_the_whole_reference_flight_wgs84_increments() {
    assert_reproduces(EarthModel::Wgs84, SampleKind::Increment);
}

#[test]
fn with_ideal_sensors_the_sins_reproduces_the_whole_reference_flight_sphere_rates() {
    assert_reproduces(EarthModel::Sphere, SampleKind::Rate);
}

#[test]
fn with_ideal_sensors_the_sins_reproduces_the_whole_reference_flight_sphere_increments() {
    assert_reproduces(EarthModel::Sphere, SampleKind::Increment);
}

#[test]
fn with_ideal_sensors_the_sins_reproduces_the_shorter_profiles_too() {
    // hop-1h once caught a pitch flip by π where a speed ramp ended at −1e-14 m/s.
    for profile in [ProfileParams::hop_1h(), ProfileParams::short_2h()] {
        for kind in [SampleKind::Rate, SampleKind::Increment] {
            let name = profile.name.clone();
            let e = ideal_run_on(profile.clone(), EarthModel::Wgs84, kind);
            assert!(
                e.position_m < 0.05 && e.velocity_m_s < 1e-5 && e.attitude_rad < 1e-9,
                "{name} {kind}: {e:?}"
            );
        }
    }
}

fn reference_trajectory() -> Trajectory {
    let plan = FlightPlan::build(&ProfileParams::heavy_5h());
    Trajectory::new(plan, EarthModel::Wgs84, 100.0)
}

fn skew_to_vector(m: &Matrix3<f64>) -> [f64; 3] {
    // m = [ω×]; average the two antisymmetric entries of each component.
    [
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    ]
}

#[test]
fn the_body_rate_implied_by_the_dcm_derivative_matches_the_formula_and_the_gyro_outputs() {
    let traj = reference_trajectory();
    let earth = EarthModel::Wgs84;
    let h = 1e-3;
    let mut worst_formula: f64 = 0.0;
    let mut worst_gyro: f64 = 0.0;
    let mut t = 0.37;
    while t < traj.plan.end_s - 1.0 {
        let now = traj.at_time(t);
        let a = *now.attitude.nav_to_body().matrix();
        let a_plus = *traj.at_time(t + h).attitude.nav_to_body().matrix();
        let a_minus = *traj.at_time(t - h).attitude.nav_to_body().matrix();
        let a_dot = (a_plus - a_minus) / (2.0 * h);
        // dA/dt = −[ω_nb×] A  ⇒  [ω_nb×] = −(dA/dt) Aᵀ.
        let implied = skew_to_vector(&(-a_dot * a.transpose()));
        let formula = body_rate_relative_to_nav(&now).to_array();
        let fr = equations::frame_rates(
            &earth,
            now.lat_rad.sin_cos(),
            now.alt_m,
            now.velocity.n(),
            now.velocity.e(),
        );
        let a_omega_n = now.attitude.nav_to_body() * Vector::<Nav>::from_array(fr.nav_rad_s);
        let gyro_minus = (ideal_output(&earth, &now).gyro - a_omega_n).to_array();
        for i in 0..3 {
            worst_formula = worst_formula.max((implied[i] - formula[i]).abs());
            worst_gyro = worst_gyro.max((implied[i] - gyro_minus[i]).abs());
        }
        t += 0.731;
    }
    eprintln!(
        "worst |implied − formula| = {worst_formula:e}, |implied − (gyro − Aω_n)| = {worst_gyro:e}"
    );
    assert!(worst_formula < 1e-7);
    assert!(worst_gyro < 1e-7);
}

#[test]
fn the_reference_flight_has_the_shape_the_method_asks_for() {
    let traj = reference_trajectory();
    let p = &traj.plan.params;
    let end = traj.plan.end_s;
    assert!((end - 18_000.0).abs() < 1.0, "duration {end}");
    let (mut max_alt, mut max_speed, mut max_bank) = (0.0f64, 0.0f64, 0.0f64);
    let mut t = 0.0;
    while t <= end {
        let s = traj.at_time(t);
        max_alt = max_alt.max(s.alt_m);
        max_speed = max_speed.max(s.velocity.n().hypot(s.velocity.e()));
        max_bank = max_bank.max(s.attitude.roll_rad.abs().to_degrees());
        let moving = s.velocity.norm() > 0.0 || s.attitude_rate_rad_s.iter().any(|r| *r != 0.0);
        if t < 600.0 || t > end - 600.0 {
            assert!(!moving, "not parked at {t} s");
        }
        t += 1.0;
    }
    assert!((max_alt - p.cruise_alt_m).abs() < 1e-6, "{max_alt}");
    assert!((max_speed - 240.0).abs() < 1e-9, "{max_speed}");
    assert!(max_bank <= 25.0 + 0.5, "{max_bank}");
    let last = traj.at_sample(traj.len() - 1);
    assert!((last.alt_m - p.end_alt_m).abs() < 1e-6);
    let final_heading = last.attitude.wrapped().heading_rad.to_degrees();
    assert!((final_heading - 179.5).abs() < 1e-9, "{final_heading}");
    let names: Vec<_> = traj.plan.phases.iter().map(|p| p.0).collect();
    for phase in [
        "taxi", "take-off", "climb", "cruise", "descent", "landing", "parked",
    ] {
        assert!(names.contains(&phase), "{phase} missing in {names:?}");
    }
}

#[test]
fn the_ideal_outputs_are_smooth_through_every_phase_change() {
    // Second differences at 100 Hz estimate ω'' and a''. Where ω' (or a') is continuous they
    // stay at the profile's physical values (≈ 0.05 rad/s³, 0.65 m/s⁴); a step J in ω' would
    // read J/τ = 100·J instead — a linear ramp's 0.013 rad/s² step would show as 1.3 rad/s³.
    let traj = reference_trajectory();
    let earth = EarthModel::Wgs84;
    let out = |k: usize| ideal_output(&earth, &traj.at_sample(k));
    let (mut worst_g, mut worst_a): (f64, f64) = (0.0, 0.0);
    for k in 1..traj.len() - 1 {
        let (a, b, c) = (out(k - 1), out(k), out(k + 1));
        let dg = (a.gyro - b.gyro * 2.0 + c.gyro).norm() * 1e4;
        let da = (a.accel - b.accel * 2.0 + c.accel).norm() * 1e4;
        worst_g = worst_g.max(dg);
        worst_a = worst_a.max(da);
    }
    eprintln!("max |ω''| ≈ {worst_g:e} rad/s³, max |a''| ≈ {worst_a:e} m/s⁴");
    assert!(worst_g < 0.1 && worst_a < 2.0);
}

#[test]
fn a_constant_horizontal_accelerometer_bias_at_rest_gives_the_schuler_oscillation() {
    let b_ug = 100.0;
    let profile = ProfileParams {
        initial_heading_deg: 0.0,
        ..ProfileParams::parked(3.0 * 3600.0)
    };
    let config = SimConfig {
        profile,
        earth: EarthModel::Sphere,
        sensors: SensorErrors {
            bias: BiasSet {
                gyro_deg_h: [0.0; 3],
                accel_ug: [b_ug, 0.0, 0.0],
            },
            ..Default::default()
        },
        ..SimConfig::default()
    };
    let flight = simulate(&config);
    let src = InputSource::new(&flight.samples, &Correction::default(), 0.5);
    let earth = EarthModel::Sphere;
    let t0 = &flight.truth[0];
    let r = earth.radii(t0.lat_rad.sin(), t0.alt_m).north_m;
    let g = earth.gravity(t0.lat_rad.sin(), t0.alt_m);
    let period = 2.0 * std::f64::consts::PI * (r / g).sqrt();
    let mut north_m = Vec::new();
    let mut v_north = Vec::new();
    sins::navigate(&earth, &src, &start_from_truth(t0, 0), |k, x, _| {
        north_m.push((x[LAT] - flight.truth[k].lat_rad) * r);
        v_north.push(x[V_NORTH]);
    });
    let tau = 0.01;
    let mut crossings = Vec::new();
    for k in 1..v_north.len() {
        if v_north[k - 1] > 0.0 && v_north[k] <= 0.0 || v_north[k - 1] < 0.0 && v_north[k] >= 0.0 {
            let frac = v_north[k - 1] / (v_north[k - 1] - v_north[k]);
            crossings.push((k as f64 - 1.0 + frac) * tau);
        }
    }
    // Skip the start (v = 0 there): crossings at T/2, T, 3T/2, …
    let crossings: Vec<f64> = crossings.into_iter().filter(|t| *t > 60.0).collect();
    assert!(crossings.len() >= 3, "{crossings:?}");
    let measured =
        2.0 * (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    let first_cycle = (period / tau) as usize;
    let (lo, hi) = north_m[..first_cycle]
        .iter()
        .fold((f64::MAX, f64::MIN), |(lo, hi), v| (lo.min(*v), hi.max(*v)));
    let half_p2p = 0.5 * (hi - lo);
    let expected = b_ug * 9.81e-6 * r / g;
    eprintln!(
        "period {measured:.1} s vs {period:.1} s; half peak-to-peak {half_p2p:.1} m vs {expected:.1} m"
    );
    assert!((measured / period - 1.0).abs() < 0.01);
    assert!((half_p2p / expected - 1.0).abs() < 0.02);
}

#[derive(serde::Deserialize)]
struct GoldenState {
    lat_rad: f64,
    lon_rad: f64,
    alt_m: f64,
    v_north_m_s: f64,
    v_up_m_s: f64,
    v_east_m_s: f64,
    heading_rad: f64,
    pitch_rad: f64,
    roll_rad: f64,
}

#[derive(serde::Deserialize)]
struct GoldenRates {
    lat_rate: f64,
    lon_rate: f64,
    v_north_rate: f64,
    v_east_rate: f64,
    heading_rate: f64,
    pitch_rate: f64,
    roll_rate: f64,
}

#[derive(serde::Deserialize)]
struct GoldenCase {
    state: GoldenState,
    gyro_rad_s: [f64; 3],
    accel_m_s2: [f64; 3],
    dcm_nav_to_body: [[f64; 3]; 3],
    f: GoldenRates,
}

#[derive(serde::Deserialize)]
struct Golden {
    cases: Vec<GoldenCase>,
}

fn golden() -> Golden {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/golden_navigation_equations.json"
    );
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// Relative difference, measured against the larger of the value and `floor`.
fn rel(a: f64, b: f64, floor: f64) -> f64 {
    (a - b).abs() / b.abs().max(floor)
}

#[test]
fn the_dcm_and_f_agree_with_the_independent_golden_values() {
    let g = golden();
    assert!(g.cases.len() >= 20);
    let mut worst_dcm: f64 = 0.0;
    let mut worst_f: f64 = 0.0;
    for c in &g.cases {
        let s = &c.state;
        let e = Euler::new(s.heading_rad, s.pitch_rad, s.roll_rad);
        let a = e.nav_to_body();
        for i in 0..3 {
            for j in 0..3 {
                worst_dcm = worst_dcm.max((a.matrix()[(i, j)] - c.dcm_nav_to_body[i][j]).abs());
            }
        }
        let x = [
            s.lat_rad,
            s.lon_rad,
            s.v_north_m_s,
            s.v_east_m_s,
            s.heading_rad,
            s.pitch_rad,
            s.roll_rad,
        ];
        let v = Vertical {
            alt_m: s.alt_m,
            v_up_m_s: s.v_up_m_s,
        };
        let f = equations::rates(&EarthModel::Sphere, &x, &v, &c.gyro_rad_s, &c.accel_m_s2);
        let expect = [
            c.f.lat_rate,
            c.f.lon_rate,
            c.f.v_north_rate,
            c.f.v_east_rate,
            c.f.heading_rate,
            c.f.pitch_rate,
            c.f.roll_rate,
        ];
        // Each component against its own scale (a zero stays a zero within 1e-20).
        for i in 0..7 {
            worst_f = worst_f.max(rel(f[i], expect[i], 1e-8 * expect[i].abs().max(1e-12)));
        }
    }
    eprintln!("worst DCM difference {worst_dcm:e}, worst relative f difference {worst_f:e}");
    assert!(worst_dcm < 1e-14);
    assert!(worst_f < 1e-11);
}

/// A 1 h hop on WGS84 with turns, climbs and both parks, navigation-class white noise.
fn noisy_hop() -> (EarthModel, recal::sim::SimulatedFlight) {
    let earth = EarthModel::Wgs84;
    let config = SimConfig {
        profile: ProfileParams::hop_1h(),
        earth,
        sensors: SensorErrors {
            arw_deg_sqrt_h: 0.002,
            vrw_ug_sqrt_hz: 10.0,
            ..SensorErrors::default()
        },
        ..SimConfig::default()
    };
    (earth, simulate(&config))
}

/// The SINS's RK4 step turns the start's sines and cosines by each stage's small angle
/// instead of calling `sin_cos` per stage: the same step as the textbook form to rounding,
/// at every sample of a flight with turns, climbs and both parks, and the same flight.
#[test]
fn the_rk4_step_with_carried_trig_is_the_textbook_step_to_rounding() {
    let (earth, flight) = noisy_hop();
    let src = InputSource::new(&flight.samples, &Correction::default(), 0.5);
    let start = start_from_truth(&flight.truth[0], 0);
    let tau = src.period_s();
    let mut worst = [0.0f64; 7];
    let mut reference = start.state();
    let mut previous = reference;
    for k in 0..src.len() - 1 {
        let (here, mid, next) = (src.at(k), src.midpoint(k), src.at(k + 1));
        let mut carried = sins::Carried::of(&earth, &reference, here.vertical.alt_m, tau);
        if k > 0 {
            carried.lat_step_rad = reference[LAT] - previous[LAT];
        }
        let fast = sins::rk4_step_carried(&earth, &reference, &carried, tau, &here, &mid, &next).0;
        let plain = sins::textbook_rk4_step(&earth, &reference, tau, [&here, &mid, &next]);
        for i in 0..7 {
            // In units in the last place of the state (at least 1e-16 of unity).
            let ulp = plain[i].abs().max(1.0) * f64::EPSILON;
            worst[i] = worst[i].max((fast[i] - plain[i]).abs() / ulp);
        }
        previous = reference;
        reference = plain;
    }
    eprintln!("worst difference in ulps of the state: {worst:?}");
    assert!(worst.iter().all(|w| *w <= 4.0), "{worst:?}");
    // The same chain of carried single steps, as navigate runs them below 90 Hz.
    let mut x = start.state();
    let mut carried = sins::Carried::of(&earth, &x, src.at(0).vertical.alt_m, tau);
    for k in 0..src.len() - 1 {
        let (here, mid, next) = (src.at(k), src.midpoint(k), src.at(k + 1));
        (x, carried, _) = sins::rk4_step_carried(&earth, &x, &carried, tau, &here, &mid, &next);
        if (k + 1) % sins::TRIG_ANCHOR_STEPS == 0 {
            carried.trig = equations::Trig::of(&x);
        }
    }
    let (dp, dv, da) = differences(&earth, &flight.truth[src.len() - 1], &x, &reference);
    assert!(dp < 1e-6, "end positions differ by {dp} m");
    assert!(dv < 1e-9, "end velocities differ by {dv} m/s");
    assert!(da < 1e-12, "end angles differ by {da} rad");
}

/// Position [m], velocity [m/s] and largest angle [rad] between two states near `t`.
fn differences(earth: &EarthModel, t: &TruthState, a: &[f64; 7], b: &[f64; 7]) -> (f64, f64, f64) {
    let radii = earth.radii(t.lat_rad.sin(), t.alt_m);
    let dn = (a[LAT] - b[LAT]) * radii.north_m;
    let de = (a[LON] - b[LON]) * radii.east_m * t.lat_rad.cos();
    let dv = (a[V_NORTH] - b[V_NORTH]).hypot(a[V_EAST] - b[V_EAST]);
    let da = [HEADING, PITCH, ROLL]
        .map(|i| (a[i] - b[i]).abs())
        .into_iter()
        .fold(0.0, f64::max);
    (dn.hypot(de), dv, da)
}

/// At 100 Hz [`sins::navigate`] steps over two sample periods (the middle a sample, the state
/// there from the dense output): at every sample of a noisy hop it stays within a tenth of a
/// millimetre of the textbook chain of single steps. What differs is RK4's own error at
/// 20 ms and, at the middle samples, where within the step the noise is taken: less than half
/// of one sample's noise increment (navigation class at 100 Hz: 6e-8 rad, 1e-5 m/s).
#[test]
fn double_steps_navigate_as_the_textbook_single_steps_do() {
    let (earth, flight) = noisy_hop();
    let src = InputSource::new(&flight.samples, &Correction::default(), 0.5);
    assert!(src.rate_hz() >= sins::DOUBLE_STEP_MIN_RATE_HZ);
    let start = start_from_truth(&flight.truth[0], 0);
    let tau = src.period_s();
    let mut textbook = vec![start.state()];
    for k in 0..src.len() - 1 {
        let (here, mid, next) = (src.at(k), src.midpoint(k), src.at(k + 1));
        let x = textbook[k];
        textbook.push(sins::textbook_rk4_step(
            &earth,
            &x,
            tau,
            [&here, &mid, &next],
        ));
    }
    let mut worst = (0.0f64, 0.0f64, 0.0f64);
    let end = sins::navigate(&earth, &src, &start, |k, x, _| {
        let (dp, dv, da) = differences(&earth, &flight.truth[k], x, &textbook[k]);
        worst = (worst.0.max(dp), worst.1.max(dv), worst.2.max(da));
    });
    let last = src.len() - 1;
    let at_end = differences(&earth, &flight.truth[last], &end, &textbook[last]);
    eprintln!(
        "double vs single steps (m, m/s, rad): worst over the hop {worst:?}, at the end {at_end:?}"
    );
    let (dp, dv, da) = worst;
    assert!(dp < 1e-4, "positions differ by {dp} m");
    assert!(dv < 5e-6, "velocities differ by {dv} m/s");
    assert!(da < 3e-8, "angles differ by {da} rad");
    assert!(
        at_end.0 < 1e-4 && at_end.1 < 1e-6 && at_end.2 < 1e-9,
        "{at_end:?}"
    );
}

/// The sines and cosines [`sins::navigate`] carries from step to step (each step's end turned
/// from its start by the step's own angle increment) stay on `sin_cos` of the integrated
/// angles: over a whole hop with turns, climbs and both parks, with no re-anchoring at all,
/// and closer still with navigate's anchor every 256 steps.
#[test]
fn carried_sines_and_cosines_stay_on_the_integrated_angles() {
    let (earth, flight) = noisy_hop();
    let src = InputSource::new(&flight.samples, &Correction::default(), 0.5);
    let tau = src.period_s();
    let worst_with = |anchor_every: usize| {
        let mut x = start_from_truth(&flight.truth[0], 0).state();
        let mut carried = sins::Carried::of(&earth, &x, src.at(0).vertical.alt_m, tau);
        let mut worst = 0.0f64;
        for k in 0..src.len() - 1 {
            let (here, mid, next) = (src.at(k), src.midpoint(k), src.at(k + 1));
            (x, carried, _) = sins::rk4_step_carried(&earth, &x, &carried, tau, &here, &mid, &next);
            let (trig, exact) = (carried.trig, equations::Trig::of(&x));
            for (a, b) in [
                (trig.lat, exact.lat),
                (trig.heading, exact.heading),
                (trig.pitch, exact.pitch),
                (trig.roll, exact.roll),
            ] {
                worst = worst.max((a.0 - b.0).abs()).max((a.1 - b.1).abs());
            }
            if (k + 1) % anchor_every == 0 {
                carried.trig = exact;
            }
        }
        worst
    };
    let (never, anchored) = (worst_with(usize::MAX), worst_with(sins::TRIG_ANCHOR_STEPS));
    eprintln!(
        "carried sin/cos over {} steps, worst: {never:e} never anchored, {anchored:e} anchored every {}",
        src.len() - 1,
        sins::TRIG_ANCHOR_STEPS
    );
    assert!(never < 2e-13, "{never:e}");
    assert!(anchored < 1e-14, "{anchored:e}");
}

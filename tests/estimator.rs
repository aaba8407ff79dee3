//! The estimator against injected truth (method.md §7, §9, §10; acceptance of the estimator issue).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use recal::nav::earth::{Earth, EarthModel};
use recal::nav::estimator::{
    CalibrationError, CalibrationOptions, Estimate, Flight, Termination, Variant, Verdict,
    calibrate,
};
use recal::nav::samples::SampleKind;
use recal::nav::units::{DEG_PER_H, MICRO_G};
use recal::sim::profile::ProfileParams;
use recal::sim::sensors::{BiasSet, SensorErrors};
use recal::sim::{SimConfig, SimulatedFlight, simulate};

fn flight_with(set: &str, earth: EarthModel, kind: SampleKind) -> SimulatedFlight {
    simulate(&SimConfig {
        earth,
        sample_kind: kind,
        sensors: SensorErrors {
            bias: BiasSet::named(set).unwrap(),
            ..Default::default()
        },
        ..SimConfig::default()
    })
}

/// Errors of an estimate against the simulated truth: max gyro [°/h], max accel [µg],
/// horizontal residual of the corrected final position [m].
fn errors(f: &SimulatedFlight, e: &Estimate, earth: EarthModel) -> (f64, f64, f64) {
    let g = (0..3)
        .map(|i| (e.epsilon[i] - f.gyro_bias_rad_s[i]).abs())
        .fold(0.0, f64::max)
        / DEG_PER_H;
    let a = [
        (e.epsilon[3] - f.accel_bias_m_s2[0]).abs(),
        (e.epsilon[4] - f.accel_bias_m_s2[2]).abs(),
    ]
    .into_iter()
    .fold(0.0, f64::max)
        / MICRO_G;
    let t = f.truth.last().unwrap();
    let r = earth.radii(t.lat_rad.sin(), t.alt_m);
    let dn = (e.corrected_final_lat_rad - t.lat_rad) * r.north_m;
    let de = (e.corrected_final_lon_rad - t.lon_rad) * r.east_m * t.lat_rad.cos();
    (g, a, dn.hypot(de))
}

fn flight_of(f: &SimulatedFlight, earth: EarthModel) -> Flight<'_> {
    Flight {
        samples: &f.samples,
        initial_lat_rad: f.start_lat_deg.to_radians(),
        initial_lon_rad: f.start_lon_deg.to_radians(),
        earth,
    }
}

fn run(f: &SimulatedFlight, earth: EarthModel, variant: Variant) -> Estimate {
    calibrate(
        &flight_of(f, earth),
        &CalibrationOptions {
            variant,
            ..Default::default()
        },
    )
    .unwrap()
}

/// Table 2 row `row` on the reference flight without noise: the paper variant within its
/// bounds, the iterated variant exact.
fn table2_row(row: usize) {
    let set = format!("table2:{row}");
    let earth = EarthModel::Wgs84;
    let f = flight_with(&set, earth, SampleKind::Rate);
    let paper = run(&f, earth, Variant::Paper);
    let (g, a, r) = errors(&f, &paper, earth);
    eprintln!(
        "{set} paper: gyro {g:.2e} °/h, accel {a:.3} µg, residual {r:.1} m, condition {:.2}",
        paper.condition_number
    );
    // The bounds are issue 3's acceptance (item 9), not tuned to our figures: rows 1–8
    // ≤ 2e-4 °/h, ≤ 1 µg, ≤ 150 m; rows 9–11 ≤ 0.02 °/h, ≤ 20 µg, ≤ 5 km, row 10 ≤ 1.5 km (the
    // paper itself: 17 m–2.3 km on rows 1–8, 1.6 km on row 10, up to 32 km on 9–11). Measured
    // on this tree (docs/results/table2.md, `recal experiment table2`): largest residual
    // 4527 m, on row 11; each row's figures are printed above.
    let (gyro_max, accel_max, residual_max) = match row {
        1..=8 => (2e-4, 1.0, 150.0),
        10 => (0.02, 20.0, 1500.0),
        _ => (0.02, 20.0, 5000.0),
    };
    assert!(
        g <= gyro_max && a <= accel_max && r <= residual_max,
        "{set} paper: {g:e} °/h {a} µg {r} m"
    );
    assert_eq!(paper.iterations, 1);
    assert_eq!(paper.termination, Termination::SinglePass);

    let it = run(&f, earth, Variant::Iterated);
    let (g, a, r) = errors(&f, &it, earth);
    eprintln!(
        "{set} iterated: gyro {g:.2e} °/h, accel {a:.2e} µg, residual {r:.2e} m in {} iterations",
        it.iterations
    );
    // Issue 3's acceptance for the iterated variant: ≤ 1e-5 °/h, ≤ 0.01 µg, ≤ 0.1 m in ≤ 6
    // iterations (measured: largest residual 0.009 m, docs/results/table2.md).
    assert!(
        g <= 1e-5 && a <= 0.01 && r <= 0.1,
        "{set} iterated: {g:e} °/h {a:e} µg {r:e} m"
    );
    assert!(it.iterations <= 6 && it.termination.converged());
    // Either stop is convergence: the step fell below the absolute tolerances, or below its
    // own σ fraction (the exact solve's σ, given even without noise levels).
    assert!(
        matches!(
            it.termination,
            Termination::Converged
                | Termination::NoMeasurableChange
                | Termination::NextStepNegligible
        ),
        "{set}: {:?}",
        it.termination
    );
    assert_eq!(it.quality.verdict, Verdict::Accepted);
}

/// Stopped by the iteration limit with the step still large, the estimate says so: its
/// termination is `max_iterations`, it is not converged, and it is suspect with the reason.
#[test]
fn an_estimate_stopped_by_the_iteration_limit_says_so_and_is_suspect() {
    let earth = EarthModel::Wgs84;
    let f = flight_with("table2:10", earth, SampleKind::Rate);
    let e = calibrate(
        &flight_of(&f, earth),
        &CalibrationOptions {
            variant: Variant::Iterated,
            max_iterations: 1,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(e.iterations, 1);
    assert_eq!(e.termination, Termination::MaxIterations);
    assert!(!e.termination.converged());
    assert_eq!(e.quality.verdict, Verdict::Suspect);
    assert!(
        e.quality
            .reasons
            .iter()
            .any(|r| r.starts_with("not converged after 1 iterations")),
        "{:?}",
        e.quality.reasons
    );
}

macro_rules! rows {
    ($($name:ident: $row:expr,)*) => {$(
        #[test]
        fn $name() {
            table2_row($row);
        }
    )*};
}

rows! {
    table2_row_01_both_variants_meet_their_bounds: 1,
    table2_row_02_both_variants_meet_their_bounds: 2,
    table2_row_03_both_variants_meet_their_bounds: 3,
    table2_row_04_both_variants_meet_their_bounds: 4,
    table2_row_05_both_variants_meet_their_bounds: 5,
    table2_row_06_both_variants_meet_their_bounds: 6,
    table2_row_07_both_variants_meet_their_bounds: 7,
    table2_row_08_both_variants_meet_their_bounds: 8,
    table2_row_09_both_variants_meet_their_bounds: 9,
    table2_row_10_both_variants_meet_their_bounds: 10,
    table2_row_11_both_variants_meet_their_bounds: 11,
}

#[test]
fn the_iterated_estimator_is_exact_on_other_routes_earth_models_and_sample_kinds() {
    let cases = [
        (
            ProfileParams::heavy_5h(),
            EarthModel::Sphere,
            SampleKind::Increment,
            3,
        ),
        (
            ProfileParams::short_2h(),
            EarthModel::Wgs84,
            SampleKind::Increment,
            7,
        ),
        (
            ProfileParams::hop_1h(),
            EarthModel::Sphere,
            SampleKind::Rate,
            11,
        ),
    ];
    for (mut profile, earth, kind, route) in cases {
        profile.seed = route;
        let name = format!("{} route {route} {earth} {kind}", profile.name);
        let f = simulate(&SimConfig {
            profile,
            earth,
            sample_kind: kind,
            sensors: SensorErrors {
                bias: BiasSet {
                    gyro_deg_h: [0.02, -0.03, 0.01],
                    accel_ug: [-60.0, 0.0, 45.0],
                },
                ..Default::default()
            },
            ..SimConfig::default()
        });
        let e = run(&f, earth, Variant::Iterated);
        let (g, a, r) = errors(&f, &e, earth);
        eprintln!(
            "{name}: gyro {g:.2e} °/h, accel {a:.2e} µg, residual {r:.2e} m, {} iterations",
            e.iterations
        );
        assert!(
            g <= 1e-5 && a <= 0.01 && r <= 0.1,
            "{name}: {g:e} {a:e} {r:e}"
        );
    }
}

#[test]
fn an_unestimated_vertical_accelerometer_bias_leaks_only_a_little() {
    // method.md §3: Δa_Y is not estimated; 100 µg of it gave 5 µg in Δa_X and 330 m of
    // residual in the prototype; here 2.4e-3 °/h, 2.8 µg and 663 m. A known limit of the
    // five-state model, bounded at about twice today's figures so that a regression shows.
    let f = simulate(&SimConfig {
        sensors: SensorErrors {
            bias: BiasSet {
                gyro_deg_h: [0.02, -0.03, 0.01],
                accel_ug: [-60.0, 100.0, 45.0],
            },
            ..Default::default()
        },
        ..SimConfig::default()
    });
    let e = run(&f, EarthModel::Wgs84, Variant::Iterated);
    let (g, a, r) = errors(&f, &e, EarthModel::Wgs84);
    eprintln!("100 µg of Δa_Y: gyro {g:.2e} °/h, accel {a:.2} µg, residual {r:.0} m");
    assert!(g <= 5e-3 && a <= 6.0 && r <= 1500.0, "{g:e} {a:e} {r:e}");
}

#[test]
fn starting_from_the_true_set_as_prior_the_first_step_is_already_negligible() {
    let earth = EarthModel::Wgs84;
    let f = flight_with("table2:10", earth, SampleKind::Rate);
    let prior = recal::nav::estimator::BiasSet {
        gyro_rad_s: f.gyro_bias_rad_s,
        accel_m_s2: f.accel_bias_m_s2,
    };
    let e = calibrate(
        &flight_of(&f, earth),
        &CalibrationOptions {
            prior,
            ..Default::default()
        },
    )
    .unwrap();
    assert!(
        e.steps[0].gyro_max_deg_h < 1e-6 && e.steps[0].accel_max_ug < 1e-3,
        "{:?}",
        e.steps
    );
    // With the true set flown, the a-priori SINS is already right: no final position error.
    assert!(e.final_position_error_m[0].abs() < 0.1 && e.final_position_error_m[1].abs() < 0.1);
}

#[test]
fn too_short_a_final_stop_is_refused_saying_what_was_found() {
    let mut profile = ProfileParams::hop_1h();
    profile.park_end_s = 47.0;
    let f = simulate(&SimConfig {
        profile,
        ..SimConfig::default()
    });
    let err = calibrate(
        &flight_of(&f, EarthModel::Wgs84),
        &CalibrationOptions::default(),
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("no final rest window: the longest still stretch near the end lasts 4"),
        "{msg}"
    );
    assert!(msg.contains(" s), 125 s needed"), "{msg}");
}

#[test]
fn too_short_an_initial_stop_is_refused_saying_what_was_found() {
    let mut profile = ProfileParams::hop_1h();
    profile.park_start_s = 90.0;
    let f = simulate(&SimConfig {
        profile,
        ..SimConfig::default()
    });
    let err = calibrate(
        &flight_of(&f, EarthModel::Wgs84),
        &CalibrationOptions::default(),
    )
    .unwrap_err();
    let msg = err.to_string();
    assert!(
        msg.starts_with("no initial rest window: the longest still stretch near the start lasts 9")
            && msg.contains("(t = 0–9"),
        "{msg}"
    );
}

#[test]
fn a_condition_number_above_the_limit_is_refused_with_its_value() {
    let f = simulate(&SimConfig {
        profile: ProfileParams::hop_1h(),
        ..SimConfig::default()
    });
    let opts = CalibrationOptions {
        max_condition: 2.0,
        ..Default::default()
    };
    let err = calibrate(&flight_of(&f, EarthModel::Wgs84), &opts).unwrap_err();
    assert!(
        matches!(err, CalibrationError::IllConditioned { condition, limit } if condition > 2.0 && limit == 2.0),
        "{err}"
    );
    assert!(err.to_string().contains("above the limit 2"));
}

#[test]
fn a_log_that_never_moves_is_refused() {
    let f = simulate(&SimConfig {
        profile: ProfileParams::parked(1800.0),
        ..SimConfig::default()
    });
    let err = calibrate(
        &flight_of(&f, EarthModel::Wgs84),
        &CalibrationOptions::default(),
    )
    .unwrap_err();
    assert!(err.to_string().contains("one still stretch"), "{err}");
}

/// The estimate's ground track (issue 11: stored by the worker so that no page navigates) is
/// the flight's route: at most `TRACK_POINTS` points, starting where the aircraft started and
/// ending within the estimator's residual of where it stopped.
#[test]
fn the_estimates_ground_track_follows_the_true_route() {
    let earth = EarthModel::Wgs84;
    let f = simulate(&SimConfig {
        profile: ProfileParams::hop_1h(),
        sensors: SensorErrors {
            bias: BiasSet::named("table2:10").unwrap(),
            ..Default::default()
        },
        ..SimConfig::default()
    });
    let e = run(&f, earth, Variant::Iterated);
    let track = &e.ground_track_deg;
    assert!(
        track.len() > 50 && track.len() <= recal::nav::estimator::TRACK_POINTS,
        "{} points",
        track.len()
    );
    let first = f.truth.first().unwrap();
    let last = f.truth.last().unwrap();
    let near = |p: [f64; 2], t: &recal::sim::trajectory::TruthState| {
        let r = earth.radii(t.lat_rad.sin(), t.alt_m);
        let dn = (p[0].to_radians() - t.lat_rad) * r.north_m;
        let de = (p[1].to_radians() - t.lon_rad) * r.east_m * t.lat_rad.cos();
        dn.hypot(de)
    };
    assert!(near(track[0], first) < 1.0, "start {:?}", track[0]);
    // Compensated by the converged set: the SINS ends where the aircraft stopped, up to the
    // estimator's residual.
    assert!(
        near(*track.last().unwrap(), last) < 1500.0,
        "end {:?}",
        track.last()
    );
    let span = near(track[0], last);
    assert!(span > 50_000.0, "the route is a real flight: {span} m");
}

/// A calibrate that stops with `next_step_negligible` has not run its confirming pass: that
/// pass, run from the answer (one more iteration with the answer as the a-priori set), moves
/// no bias by as much as the σ fraction the stop promised — and reports the same σ.
#[test]
fn stopping_before_the_confirming_pass_loses_nothing_measurable() {
    let earth = EarthModel::Wgs84;
    let f = flight_with("table2:10", earth, SampleKind::Rate);
    let opts = CalibrationOptions {
        noise: Some(recal::nav::sensor_class::NAVIGATION.noise_densities()),
        ..CalibrationOptions::default()
    };
    let e = calibrate(&flight_of(&f, earth), &opts).unwrap();
    assert_eq!(
        e.termination,
        Termination::NextStepNegligible,
        "{:?}",
        e.steps
    );
    assert_eq!(e.iterations, 2);
    let prior = recal::nav::estimator::BiasSet {
        gyro_rad_s: [e.epsilon[0], e.epsilon[1], e.epsilon[2]],
        accel_m_s2: [e.epsilon[3], opts.prior.accel_m_s2[1], e.epsilon[4]],
    };
    let confirming = CalibrationOptions {
        prior,
        max_iterations: 1,
        ..opts
    };
    let again = calibrate(&flight_of(&f, earth), &confirming).unwrap();
    let (sigma, sigma_again) = (e.sigma().unwrap(), again.sigma().unwrap());
    for i in 0..5 {
        let moved = (again.epsilon[i] - e.epsilon[i]).abs() / sigma[i];
        eprintln!("component {i}: the confirming pass moves it by {moved:.2e} σ");
        assert!(
            moved < opts.tolerance_sigma_fraction,
            "component {i}: {moved:e} σ"
        );
        assert!((sigma_again[i] / sigma[i] - 1.0).abs() < 1e-3, "σ {i}");
    }
}

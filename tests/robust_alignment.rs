//! A parked airliner is not a test bench (issue 10; docs/robust-alignment.md). Noise-free
//! flights with disturbed parks — the fine alignment stays exact where a gyrocompass on window
//! means is wrong — recorder faults bridged or refused with the samples named, and a reduced,
//! seeded Monte Carlo of every disturbance case (the 5 h, 64-flight version is committed in
//! docs/results/disturbances.md, made by `recal experiment disturbances`).

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use recal::experiments::{cases, disturbance_study, run_case};
use recal::nav::earth::EarthModel;
use recal::nav::estimator::{
    CalibrationError, CalibrationOptions, Estimate, Flight, Variant, Verdict, calibrate,
};
use recal::nav::units::{DEG_PER_H, MICRO_G};
use recal::sim::disturbance::{Axis, DisturbanceSpec, Park, RecorderFaults};
use recal::sim::profile::ProfileParams;
use recal::sim::sensors::{BiasSet, SensorErrors};
use recal::sim::{SimConfig, SimulatedFlight, simulate_recorded};

/// hop-1h, route seed 4 (well conditioned), Table 1 set 1, no noise.
fn flight(disturbances: DisturbanceSpec, faults: RecorderFaults) -> SimulatedFlight {
    let mut profile = ProfileParams::named_with_route("hop-1h", 4).unwrap();
    profile.disturbances = disturbances;
    simulate_recorded(
        &SimConfig {
            profile,
            sensors: SensorErrors {
                bias: BiasSet::named("table1:1").unwrap(),
                ..Default::default()
            },
            ..SimConfig::default()
        },
        &faults,
    )
}

fn estimate(f: &SimulatedFlight, variant: Variant) -> Result<Estimate, CalibrationError> {
    calibrate(
        &Flight {
            samples: &f.samples,
            initial_lat_rad: f.start_lat_deg.to_radians(),
            initial_lon_rad: f.start_lon_deg.to_radians(),
            earth: EarthModel::Wgs84,
        },
        &CalibrationOptions {
            variant,
            ..Default::default()
        },
    )
}

/// Largest gyro error [°/h] and accel error [µg] against the simulated truth.
fn errors(f: &SimulatedFlight, e: &Estimate) -> (f64, f64) {
    let g = (0..3)
        .map(|i| (e.epsilon[i] - f.gyro_bias_rad_s[i]).abs() / DEG_PER_H)
        .fold(0.0, f64::max);
    let a = [(3, 0), (4, 2)]
        .iter()
        .map(|&(i, j)| (e.epsilon[i] - f.accel_bias_m_s2[j]).abs() / MICRO_G)
        .fold(0.0, f64::max);
    (g, a)
}

fn settling(deg: f64, park: Park, axis: Axis) -> DisturbanceSpec {
    DisturbanceSpec {
        settling_deg: deg,
        settling_park: park,
        settling_axis: axis,
        ..Default::default()
    }
}

// Navigation-class σ on this route is about 0.003 / 0.045 / 0.003 °/h and 8 µg
// (docs/results/noise.md); noise-free, a disturbance must cost a small fraction of that.
const GYRO_BOUND_DEG_H: f64 = 3e-4;
const ACCEL_BOUND_UG: f64 = 1.0;

#[test]
fn a_settling_in_the_final_park_fools_the_window_mean_gyrocompass_but_not_the_fine_alignment() {
    let f = flight(
        settling(0.05, Park::Final, Axis::Pitch),
        RecorderFaults::default(),
    );
    let fine = estimate(&f, Variant::Iterated).unwrap();
    let (g, a) = errors(&f, &fine);
    eprintln!("fine alignment: gyro {g:.2e} °/h, accel {a:.3} µg");
    assert!(g < GYRO_BOUND_DEG_H && a < ACCEL_BOUND_UG, "{g} °/h {a} µg");
    assert_eq!(fine.quality.verdict, Verdict::Accepted);
    // The paper's variant aligns on the window means: the settling rate reads as Earth rate.
    let means = estimate(&f, Variant::Paper).unwrap();
    let (g, a) = errors(&f, &means);
    eprintln!("window means: gyro {g:.2e} °/h, accel {a:.3} µg");
    assert!(g > 0.01, "the disturbance is not a disturbance: {g} °/h");
}

#[test]
fn rocking_jolts_and_settling_in_both_parks_are_estimated_not_refused() {
    let spec = DisturbanceSpec {
        rocking_deg: 0.05,
        rocking_band_hz: (0.3, 1.0),
        jolts: 6,
        jolt_g: 0.01,
        settling_deg: 0.3,
        settling_park: Park::Both,
        settling_axis: Axis::Roll,
        ..Default::default()
    };
    let f = flight(spec, RecorderFaults::default());
    let e = estimate(&f, Variant::Iterated).unwrap();
    let (g, a) = errors(&f, &e);
    eprintln!(
        "gyro {g:.2e} °/h, accel {a:.3} µg, windows {:?}",
        (e.rest.initial, e.rest.last)
    );
    assert!(
        g < GYRO_BOUND_DEG_H && a < 2.0 * ACCEL_BOUND_UG,
        "{g} °/h {a} µg"
    );
    assert_eq!(e.rest.initial.start, 0, "the rocking park starts the log");
    assert_eq!(e.rest.last.end, f.samples.len() - 1);
    assert_eq!(e.quality.verdict, Verdict::Accepted, "{:?}", e.quality);
}

#[test]
fn rocking_only_in_the_first_300_s_of_the_initial_park_is_estimated() {
    let spec = DisturbanceSpec {
        rocking_deg: 0.05,
        rocking_park: Park::Initial,
        rocking_first_s: Some(300.0),
        ..Default::default()
    };
    let f = flight(spec, RecorderFaults::default());
    let e = estimate(&f, Variant::Iterated).unwrap();
    let (g, a) = errors(&f, &e);
    assert!(g < GYRO_BOUND_DEG_H && a < ACCEL_BOUND_UG, "{g} °/h {a} µg");
}

/// An accelerometer shift half-way through the final park — a level change the gyros do not
/// see — is what the halves check targets: the same flight is accepted without it and marked
/// `suspect`, naming the final park's halves, with it.
#[test]
fn a_shift_of_level_inside_the_final_park_splits_its_halves() {
    let mut f = flight(DisturbanceSpec::default(), RecorderFaults::default());
    let clean = estimate(&f, Variant::Iterated).unwrap();
    assert_eq!(
        clean.quality.verdict,
        Verdict::Accepted,
        "{:?}",
        clean.quality
    );
    let [initial, last] = clean.park_halves.unwrap();
    assert!(initial.agrees() && last.agrees(), "{initial:?} {last:?}");
    let park = clean.rest.last;
    let middle = (park.start + park.end) / 2;
    for a in &mut f.samples.accel[middle..] {
        a[0] += 100.0 * MICRO_G;
    }
    let shifted = estimate(&f, Variant::Iterated).unwrap();
    let [_, last] = shifted.park_halves.unwrap();
    eprintln!("{last:?}");
    assert!(!last.agrees());
    assert_eq!(shifted.quality.verdict, Verdict::Suspect);
    assert!(
        shifted
            .quality
            .reasons
            .iter()
            .any(|r| r.contains("final park's halves disagree")),
        "{:?}",
        shifted.quality.reasons
    );
}

#[test]
fn a_taxi_that_leaves_too_short_a_final_stop_is_named() {
    let mut profile = ProfileParams::named_with_route("hop-1h", 4).unwrap();
    profile.park_end_s = 60.0;
    let f = recal::sim::simulate(&SimConfig {
        profile,
        ..SimConfig::default()
    });
    let err = estimate(&f, Variant::Iterated).unwrap_err().to_string();
    assert!(
        err.starts_with("no final rest window: the longest still stretch near the end lasts 6"),
        "{err}"
    );
    // The braking's tail is what ends the stillness.
    assert!(
        err.contains("then at 35") && err.contains("specific force changed by"),
        "{err}"
    );
}

#[test]
fn one_dropped_sample_is_bridged_marked_and_costs_nothing_measurable() {
    let f = flight(
        DisturbanceSpec::default(),
        RecorderFaults {
            dropped_samples: 1,
            seed: 3,
            ..Default::default()
        },
    );
    let e = estimate(&f, Variant::Iterated).unwrap();
    assert_eq!(e.gaps.len(), 1);
    assert_eq!(e.gaps[0].missing, 1);
    let (g, a) = errors(&f, &e);
    assert!(g < GYRO_BOUND_DEG_H && a < ACCEL_BOUND_UG, "{g} °/h {a} µg");
}

#[test]
fn a_half_second_dropout_in_cruise_is_bridged_and_the_sigma_grows() {
    let faults = RecorderFaults {
        dropout: Some((1800.0, 0.5)),
        ..Default::default()
    };
    // Navigation-class noise: the bridge's error bound is then the noise's, not rounding.
    let noisy = |faults: &RecorderFaults| {
        let mut profile = ProfileParams::named_with_route("hop-1h", 4).unwrap();
        profile.disturbances = DisturbanceSpec::default();
        simulate_recorded(
            &SimConfig {
                profile,
                sensors: SensorErrors {
                    bias: BiasSet::named("table1:1").unwrap(),
                    arw_deg_sqrt_h: 0.002,
                    vrw_ug_sqrt_hz: 10.0,
                    ..Default::default()
                },
                ..SimConfig::default()
            },
            faults,
        )
    };
    let with_gap = noisy(&faults);
    let clean = noisy(&RecorderFaults::default());
    let opts = CalibrationOptions {
        noise: Some(recal::nav::transition::NoiseDensities {
            gyro_rad_sqrt_s: 0.002 * recal::nav::units::DEG_PER_SQRT_H,
            accel_m_s2_sqrt_hz: 10.0 * MICRO_G,
        }),
        ..Default::default()
    };
    let run = |f: &SimulatedFlight| {
        calibrate(
            &Flight {
                samples: &f.samples,
                initial_lat_rad: f.start_lat_deg.to_radians(),
                initial_lon_rad: f.start_lon_deg.to_radians(),
                earth: EarthModel::Wgs84,
            },
            &opts,
        )
        .unwrap()
    };
    let (e, c) = (run(&with_gap), run(&clean));
    assert_eq!(e.gaps.len(), 1);
    assert_eq!(e.gaps[0].missing, 50);
    // The bridged flight's σ is above the clean flight's on every axis.
    let (s, s0) = (e.sigma().unwrap(), c.sigma().unwrap());
    assert!((0..5).all(|i| s[i] >= s0[i]), "{s:?} vs {s0:?}");
    let (g, a) = errors(&with_gap, &e);
    assert!(
        g < 3.0 * s[1] / DEG_PER_H && a < 3.0 * s[3] / MICRO_G,
        "{g} °/h {a} µg"
    );
    // The worker's path, which bridges in place instead of in a copy: the same estimate.
    let mut samples = with_gap.samples.clone();
    let gaps = recal::nav::recorder::regularise_in_place(&mut samples, &opts.recorder).unwrap();
    let in_place = recal::nav::estimator::calibrate_regular(
        &Flight {
            samples: &samples,
            initial_lat_rad: with_gap.start_lat_deg.to_radians(),
            initial_lon_rad: with_gap.start_lon_deg.to_radians(),
            earth: EarthModel::Wgs84,
        },
        gaps,
        &opts,
    )
    .unwrap();
    assert_eq!(in_place.epsilon, e.epsilon);
    assert_eq!(in_place.gaps, e.gaps);
    // The same bridged samples with the bridge's error bound left out of the covariance (as
    // if the interpolated samples had been measured): the bound's σ is nowhere smaller and
    // visibly larger somewhere (+0.9 % on gyro X here) — the inflation itself, on identical
    // samples, not the two flights' different noise.
    let unmarked = recal::nav::estimator::calibrate_regular(
        &Flight {
            samples: &samples,
            initial_lat_rad: with_gap.start_lat_deg.to_radians(),
            initial_lon_rad: with_gap.start_lon_deg.to_radians(),
            earth: EarthModel::Wgs84,
        },
        Vec::new(),
        &opts,
    )
    .unwrap();
    let s_unmarked = unmarked.sigma().unwrap();
    eprintln!(
        "bridge bound {:?}; σ with it {s:?}, without {s_unmarked:?}",
        e.gaps[0].error_bound
    );
    assert!(
        (0..5).all(|i| s[i] >= s_unmarked[i]),
        "{s:?} vs {s_unmarked:?}"
    );
    assert!(
        (0..5).any(|i| s[i] > s_unmarked[i] * 1.001),
        "{s:?} vs {s_unmarked:?}"
    );
}

/// The refusal of a clean flight recorded with `faults`.
fn refusal(faults: RecorderFaults) -> String {
    let f = flight(DisturbanceSpec::default(), faults);
    estimate(&f, Variant::Iterated).unwrap_err().to_string()
}

#[test]
fn a_gap_longer_than_bridged_is_refused() {
    let err = refusal(RecorderFaults {
        dropout: Some((1800.0, 1.5)),
        ..Default::default()
    });
    assert!(err.contains("longer than the 1 s bridged"), "{err}");
    assert!(err.contains("before sample 180000"), "{err}");
}

#[test]
fn a_gap_inside_the_final_park_is_refused() {
    let err = refusal(RecorderFaults {
        dropout: Some((3300.0, 0.2)),
        ..Default::default()
    });
    assert!(err.contains("inside the final rest window"), "{err}");
}

#[test]
fn a_zero_filled_block_is_refused_naming_its_samples() {
    let err = refusal(RecorderFaults {
        zero_block: Some((1800.0, 0.1)),
        ..Default::default()
    });
    assert!(
        err.contains("samples 180000..=180009") && err.contains("zero on all six"),
        "{err}"
    );
}

/// The CI version of `recal experiment disturbances`: 8 one-hour noisy flights per case on
/// both cores. No accepted flight may be wrong beyond 5σ, at most 2 % of accepted
/// flight × axis pairs beyond 3σ (1 % is the target over 64 5 h flights; 2 % leaves room
/// for 40 pairs), the mean NEES within three standard errors of 5, and every case that must
/// be estimated estimated.
#[test]
fn every_disturbance_case_is_estimated_with_an_honest_sigma_or_refused() {
    let profile = ProfileParams::named_with_route("hop-1h", 4).unwrap();
    let (results, report) = disturbance_study(&profile, 8, 2000).unwrap();
    eprintln!("{}", report.markdown);
    assert_eq!(results.len(), cases().len());
    for c in &results {
        assert!(c.max_abs_z <= 5.0, "{}: |z| {}", c.name, c.max_abs_z);
        assert!(
            c.share_z_above_3 <= 0.02,
            "{}: {}",
            c.name,
            c.share_z_above_3
        );
        if c.accepted > 0 {
            assert!(
                (c.mean_nees - 5.0).abs() <= c.nees_band(),
                "{}: NEES {}",
                c.name,
                c.mean_nees
            );
        }
        if c.must_estimate {
            assert_eq!(c.refused, 0, "{}: {:?}", c.name, c.example_reason);
        }
    }
    let zero = results
        .iter()
        .find(|c| c.name.contains("zero-filled"))
        .unwrap();
    assert_eq!(zero.refused, zero.flights, "zero-filled blocks are refused");
}

/// False alarms: designed for 0.1 %, so none in 40 clean noisy flights (at most 2 in 200
/// is the bar; the committed study has the 5 h figures).
#[test]
fn clean_noisy_flights_raise_no_false_alarm() {
    let profile = ProfileParams::named_with_route("hop-1h", 4).unwrap();
    let clean = cases().into_iter().next().unwrap();
    assert_eq!(clean.name, "clean");
    let r = run_case(&profile, &clean, 40, 3000).unwrap();
    assert_eq!(r.refused + r.suspect, 0, "{r:?}");
}

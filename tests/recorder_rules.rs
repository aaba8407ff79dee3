//! What recorders and failing sensors do, judged by each channel's own statistics (issue 39;
//! docs/log-format.md, "Stuck channels, holds and dead channels"): 200 seeded noisy flights,
//! recorded in floats and quantised at 0.5–16 noise σ, raise no false alarm; a channel frozen
//! in a manoeuvre, a recorder hold and a gyro far beyond its class are named as what they are.
//! (The outside generator's flights, noise-free and noisy, are scripts/outside-corpus.)

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use recal::nav::earth::EarthModel;
use recal::nav::estimator::{CalibrationError, CalibrationOptions, Flight, calibrate};
use recal::nav::recorder::{GapCause, RecorderError, RecorderOptions, regularise};
use recal::nav::samples::{SampleKind, Samples};
use recal::nav::units::{DEG_PER_SQRT_H, MICRO_G};
use recal::sim::disturbance::{DisturbanceSpec, RecorderFaults};
use recal::sim::profile::ProfileParams;
use recal::sim::sensors::{BiasSet, SensorErrors};
use recal::sim::{SimConfig, SimulatedFlight, simulate_recorded};

const ARW_DEG_SQRT_H: f64 = 0.002;
const VRW_UG_SQRT_HZ: f64 = 10.0;

/// A one-hour flight of the navigation class at `rate_hz`, route and noise seeded by `seed`;
/// every third with rocking and jolts in its parks, every fourth recorded as increments.
fn noisy_flight(seed: u64, rate_hz: f64, faults: &RecorderFaults) -> SimulatedFlight {
    let mut profile = ProfileParams::named_with_route("hop-1h", 1 + seed % 7).unwrap();
    if seed % 3 == 0 {
        profile.disturbances = DisturbanceSpec {
            rocking_deg: 0.05,
            jolts: 2,
            seed,
            ..DisturbanceSpec::default()
        };
    }
    simulate_recorded(
        &SimConfig {
            profile,
            sample_kind: if seed % 4 == 3 {
                SampleKind::Increment
            } else {
                SampleKind::Rate
            },
            rate_hz,
            sensors: SensorErrors {
                bias: BiasSet::named("table1:1").unwrap(),
                arw_deg_sqrt_h: ARW_DEG_SQRT_H,
                vrw_ug_sqrt_hz: VRW_UG_SQRT_HZ,
                repeatability_gyro_deg_h: 0.003,
                repeatability_accel_ug: 20.0,
                ..Default::default()
            },
            seed,
            ..SimConfig::default()
        },
        faults,
    )
}

/// The per-sample noise σ of the flight's channels, as rates: d·√rate.
fn sigma(rate_hz: f64) -> [f64; 2] {
    [
        ARW_DEG_SQRT_H * DEG_PER_SQRT_H * rate_hz.sqrt(),
        VRW_UG_SQRT_HZ * MICRO_G * rate_hz.sqrt(),
    ]
}

/// The samples a recorder with steps of `lsb_sigma` × each channel's σ writes.
fn quantised(s: &Samples, lsb_sigma: f64) -> Samples {
    let [g, a] = sigma(s.rate_hz).map(|v| v * lsb_sigma);
    let span = match s.kind {
        SampleKind::Rate => 1.0,
        SampleKind::Increment => 1.0 / s.rate_hz,
    };
    let mut out = s.clone();
    let round = |v: f64, q: f64| (v / q).round() * q;
    for k in 0..out.len() {
        out.gyro[k] = out.gyro[k].map(|v| round(v, g * span));
        out.accel[k] = out.accel[k].map(|v| round(v, a * span));
    }
    out
}

#[test]
fn two_hundred_noisy_flights_in_floats_and_quantised_raise_no_false_alarm() {
    let opts = RecorderOptions::default();
    // Two workers (the machine's cores), each every other seed.
    let judged: usize = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..2u64)
            .map(|w| {
                scope.spawn(move || {
                    let mut judged = 0;
                    for seed in (w..200).step_by(2) {
                        let f = noisy_flight(seed, 100.0, &RecorderFaults::default());
                        for lsb in [None, Some(0.5), Some(1.0), Some(2.0), Some(4.0), Some(16.0)] {
                            let s = match lsb {
                                None => f.samples.clone(),
                                Some(l) => quantised(&f.samples, l),
                            };
                            match regularise(&s, &opts) {
                                Ok((_, gaps)) => assert!(
                                    gaps.is_empty(),
                                    "seed {seed}, LSB {lsb:?}σ: {} gaps or holds in a clean log",
                                    gaps.len()
                                ),
                                Err(e) => panic!("seed {seed}, LSB {lsb:?}σ: {e}"),
                            }
                            judged += 1;
                        }
                    }
                    judged
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().unwrap()).sum()
    });
    assert_eq!(judged, 1_200);
}

#[test]
fn one_channel_frozen_for_4_s_in_a_turn_is_refused_naming_it() {
    // hop-1h route 4 turns in cruise around 1500 s; every channel of gyro and accel in turn.
    for (channel, name) in [(0, "gyro_x"), (1, "gyro_y"), (5, "accel_z")] {
        for lsb in [None, Some(1.0)] {
            let faults = RecorderFaults {
                freeze: Some((channel, 1500.0, 4.0)),
                ..Default::default()
            };
            let f = noisy_flight(4, 100.0, &faults);
            let s = match lsb {
                None => f.samples.clone(),
                Some(l) => quantised(&f.samples, l),
            };
            let e = regularise(&s, &RecorderOptions::default()).unwrap_err();
            assert!(
                matches!(e, RecorderError::Stuck { channel: c, .. } if c == name),
                "{name}, LSB {lsb:?}σ: {e}"
            );
            let RecorderError::Stuck { first, samples, .. } = e else {
                unreachable!()
            };
            // From the last real reading at 1499.99 s through the 4 s frozen.
            assert!(
                (149_990..=149_999).contains(&first) && samples >= 401,
                "{e}"
            );
        }
    }
}

fn flight_of(f: &SimulatedFlight) -> Flight<'_> {
    Flight {
        samples: &f.samples,
        initial_lat_rad: f.start_lat_deg.to_radians(),
        initial_lon_rad: f.start_lon_deg.to_radians(),
        earth: EarthModel::Wgs84,
    }
}

#[test]
fn a_short_hold_in_flight_is_bridged_and_named_a_long_one_or_one_in_a_park_refused() {
    let opts = CalibrationOptions::default();
    let held = noisy_flight(
        1,
        100.0,
        &RecorderFaults {
            hold: Some((1800.0, 0.5)),
            ..Default::default()
        },
    );
    let e = calibrate(&flight_of(&held), &opts).unwrap();
    assert_eq!(e.gaps.len(), 1, "{:?}", e.gaps);
    assert_eq!(
        (e.gaps[0].cause, e.gaps[0].missing),
        (GapCause::Hold, 50),
        "the 50 copies after the last real record"
    );
    assert!((e.gaps[0].t_s - 1800.0).abs() < 0.011, "{}", e.gaps[0].t_s);
    let err = calibrate(
        &flight_of(&noisy_flight(
            1,
            100.0,
            &RecorderFaults {
                hold: Some((1800.0, 4.0)),
                ..Default::default()
            },
        )),
        &opts,
    )
    .unwrap_err()
    .to_string();
    assert!(
        err.contains("repeat all six IMU channels bit for bit: a recorder hold of 4.000 s"),
        "{err}"
    );
    // A hold inside the final park (3300 s): the alignment uses no invented samples.
    let mut faults = RecorderFaults {
        hold: Some((3300.0, 0.3)),
        ..Default::default()
    };
    let f = noisy_flight(1, 100.0, &faults);
    let err = calibrate(&flight_of(&f), &opts).unwrap_err();
    assert!(
        matches!(err, CalibrationError::GapInRest { end: "final", .. }),
        "{err}"
    );
    assert!(
        err.to_string().starts_with("a recorder hold of 30 samples"),
        "{err}"
    );
    // The same faults on a noise-free flight: its parks repeat themselves anyway, so a hold
    // there is no evidence and the flight is estimated.
    faults.hold = Some((3300.0, 0.3));
    let mut profile = ProfileParams::named_with_route("hop-1h", 4).unwrap();
    profile.disturbances = DisturbanceSpec::default();
    let clean = simulate_recorded(
        &SimConfig {
            profile,
            ..SimConfig::default()
        },
        &faults,
    );
    assert!(calibrate(&flight_of(&clean), &opts).is_ok());
}

#[test]
fn a_gyro_far_beyond_its_class_is_named_as_a_fault_not_as_motion() {
    // A flight, and a unit that never leaves the stand (as the real MEMS log of issue 39).
    for profile in [
        ProfileParams::named_with_route("hop-1h", 4).unwrap(),
        ProfileParams::parked(1800.0),
    ] {
        let f = simulate_recorded(
            &SimConfig {
                profile,
                sensors: SensorErrors {
                    bias: BiasSet {
                        gyro_deg_h: [2000.0, 0.0, 0.0],
                        accel_ug: [0.0; 3],
                    },
                    arw_deg_sqrt_h: 0.2,
                    vrw_ug_sqrt_hz: 100.0,
                    ..Default::default()
                },
                ..SimConfig::default()
            },
            &RecorderFaults::default(),
        );
        let err = calibrate(&flight_of(&f), &CalibrationOptions::default())
            .unwrap_err()
            .to_string();
        // 2 000 °/h of bias and the Earth rate's share of the axis.
        assert!(
            err.starts_with("no initial rest window: gyro X reads 1 99")
                || err.starts_with("no initial rest window: gyro X reads 2 0"),
            "{err}"
        );
        assert!(
            err.contains("beyond the navigation class's bias range of 1.00 °/h: a sensor fault or a non-navigation-grade unit"),
            "{err}"
        );
    }
}

#[test]
fn a_rest_window_refusal_names_where_the_longest_still_stretch_is() {
    // The initial park cut to 40 s: still from the start for 40 s, then the taxi.
    let mut profile = ProfileParams::named_with_route("hop-1h", 4).unwrap();
    profile.park_start_s = 40.0;
    let f = simulate_recorded(
        &SimConfig {
            profile,
            ..SimConfig::default()
        },
        &RecorderFaults::default(),
    );
    let err = calibrate(&flight_of(&f), &CalibrationOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        err.starts_with("no initial rest window: the longest still stretch near the start lasts 4")
            && err.contains("(t = 0–4"),
        "{err}"
    );
}

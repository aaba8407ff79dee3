//! The estimator against injected truth (method.md §7, §9, §10; acceptance of the estimator issue).

use recal::nav::earth::{Earth, EarthModel};
use recal::nav::estimator::{CalibrationOptions, Estimate, Flight, Variant, calibrate};
use recal::nav::samples::SampleKind;
use recal::nav::units::{DEG_PER_H, MICRO_G};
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

fn run(f: &SimulatedFlight, earth: EarthModel, variant: Variant) -> Estimate {
    let flight = Flight {
        samples: &f.samples,
        initial_lat_rad: f.start_lat_deg.to_radians(),
        initial_lon_rad: f.start_lon_deg.to_radians(),
        earth,
    };
    calibrate(
        &flight,
        &CalibrationOptions {
            variant,
            ..Default::default()
        },
    )
    .unwrap()
}

#[test]
fn scratch_rows() {
    for row in [1, 2, 8, 10, 11] {
        let set = format!("table2:{row}");
        let f = flight_with(&set, EarthModel::Wgs84, SampleKind::Rate);
        for v in [Variant::Paper, Variant::Iterated] {
            let t = std::time::Instant::now();
            let e = run(&f, EarthModel::Wgs84, v);
            let (g, a, r) = errors(&f, &e, EarthModel::Wgs84);
            eprintln!(
                "{set} {v:?}: gyro {g:.2e} °/h accel {a:.3e} µg residual {r:.3} m cond {:.2} it {} {:?} {:.2}s",
                e.condition_number,
                e.iterations,
                e.steps.last(),
                t.elapsed().as_secs_f64()
            );
        }
    }
}

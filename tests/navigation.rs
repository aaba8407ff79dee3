//! Physical tests of the navigation engine and the simulator (method.md §2, §3, §11).

use recal::nav::attitude::{Euler, wrap_angle};
use recal::nav::earth::{Earth, EarthModel};
use recal::nav::equations::{self, HEADING, LAT, LON, PITCH, ROLL, V_EAST, V_NORTH, Vertical};
use recal::nav::inputs::{Correction, InputSource};
use recal::nav::samples::SampleKind;
use recal::nav::sins::{self, Start};
use recal::sim::imu::{body_rate_relative_to_nav, ideal_output};
use recal::sim::profile::{FlightPlan, ProfileParams};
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
    let config = SimConfig {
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
    assert!(e.position_m < 0.05, "{earth} {kind}: {e:?}");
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

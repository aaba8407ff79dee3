//! Acceptance of the paper's experiments (method.md §10) on the reference flight.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use recal::experiments::{adequacy_case, next_power_up};
use recal::nav::earth::EarthModel;

#[test]
fn e1_the_error_model_follows_the_actual_error_of_set_1_within_100_m_all_flight() {
    let c = adequacy_case("table1:1", EarthModel::Wgs84).unwrap();
    let d = c.max_difference_m();
    let last = c.actual.last().unwrap();
    eprintln!(
        "set 1: final actual error {:.0}/{:.0} m; max |model − actual| Euler τ {:.1} m, Euler 1 s {:.1} m, RK4 1 s {:.1} m",
        last.0, last.1, d[0], d[1], d[2]
    );
    assert!(
        last.0.hypot(last.1) > 5_000.0,
        "the errors being modelled are large"
    );
    assert!(d[0] <= 100.0, "{d:?}");
    assert!(d[2] <= 100.0, "RK4 at 1 s matches Euler at τ: {d:?}");
}

#[test]
fn e3_compensation_from_one_flight_cuts_the_next_flights_error_10x_paper_100x_iterated() {
    let e = next_power_up().unwrap();
    eprintln!(
        "next flight final error: uncompensated {:.0} m, paper {:.2} m, iterated {:.4} m",
        e.final_uncompensated_m, e.final_paper_m, e.final_iterated_m
    );
    assert!(e.final_uncompensated_m > 1_000.0);
    assert!(e.final_uncompensated_m >= 10.0 * e.final_paper_m);
    assert!(e.final_uncompensated_m >= 100.0 * e.final_iterated_m);
}

//! The estimator's covariance (method.md §9.3) against a seeded Monte Carlo: over 64 noisy
//! flights the mean normalised estimation error squared lies in its 99.7 % χ² band. The test
//! runs the same study as `recal experiment noise`, on a short, well-conditioned route
//! (hop-1h, route seed 4, condition number ≈ 13) to fit CI; the 5 h version is recorded in
//! docs/results/noise.md.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use recal::experiments::noise_study;
use recal::sim::profile::ProfileParams;

#[test]
fn on_a_well_conditioned_route_the_covariance_whitens_the_errors_of_64_noisy_flights() {
    let profile = ProfileParams::named_with_route("hop-1h", 4).unwrap();
    let s = noise_study(&profile, 64, 1000).unwrap();
    eprintln!("{}", s.report.markdown);
    assert_eq!(s.flights, 64);
    // χ²₅ mean over 64: 5 ± 3·√(10/64) ≈ 5 ± 1.2; χ²₂: 2 ± 3·√(4/64) = 2 ± 0.75.
    assert!((s.mean_nees - 5.0).abs() <= 1.2, "{}", s.mean_nees);
    assert!(
        (s.mean_position_nees - 2.0).abs() <= 0.75,
        "{}",
        s.mean_position_nees
    );
}

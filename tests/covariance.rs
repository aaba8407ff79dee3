//! The estimator's covariance (method.md §9.3) against a seeded Monte Carlo: over 64 noisy
//! flights the mean normalised estimation error squared lies in its 99.7 % χ² band.

use recal::nav::earth::{Earth, EarthModel};
use recal::nav::estimator::{CalibrationOptions, Flight, calibrate};
use recal::nav::transition::NoiseDensities;
use recal::nav::units::{DEG_PER_H, DEG_PER_SQRT_H, MICRO_G};
use recal::sim::profile::ProfileParams;
use recal::sim::sensors::{BiasSet, NAVIGATION, SensorErrors};
use recal::sim::{SimConfig, simulate};

const FLIGHTS: u64 = 64;
const FIRST_SEED: u64 = 1000;

/// (NEES of ε̂, NEES of the corrected final position, ε̂ − ε in °/h and µg, σ likewise).
type Trial = (f64, f64, [f64; 5], [f64; 5]);

fn trial(seed: u64) -> Trial {
    let c = NAVIGATION;
    let config = SimConfig {
        // A short, well-conditioned route (condition number ≈ 13), navigation-class noise and
        // turn-on repeatability, so that each flight has its own true biases.
        profile: ProfileParams {
            seed: 4,
            ..ProfileParams::hop_1h()
        },
        sensors: SensorErrors {
            bias: BiasSet::named("table1:1").unwrap(),
            arw_deg_sqrt_h: c.arw_deg_sqrt_h,
            vrw_ug_sqrt_hz: c.vrw_ug_sqrt_hz,
            repeatability_gyro_deg_h: c.repeatability_gyro_deg_h,
            repeatability_accel_ug: c.repeatability_accel_ug,
            ..Default::default()
        },
        seed,
        ..SimConfig::default()
    };
    let f = simulate(&config);
    let earth = EarthModel::Wgs84;
    let flight = Flight {
        samples: &f.samples,
        initial_lat_rad: f.start_lat_deg.to_radians(),
        initial_lon_rad: f.start_lon_deg.to_radians(),
        earth,
    };
    let noise = NoiseDensities {
        gyro_rad_sqrt_s: c.arw_deg_sqrt_h * DEG_PER_SQRT_H,
        accel_m_s2_sqrt_hz: c.vrw_ug_sqrt_hz * MICRO_G,
    };
    let e = calibrate(
        &flight,
        &CalibrationOptions {
            noise: Some(noise),
            ..Default::default()
        },
    )
    .unwrap();
    let truth = [
        f.gyro_bias_rad_s[0],
        f.gyro_bias_rad_s[1],
        f.gyro_bias_rad_s[2],
        f.accel_bias_m_s2[0],
        f.accel_bias_m_s2[2],
    ];
    let d = nalgebra::SVector::<f64, 5>::from_fn(|i, _| e.epsilon[i] - truth[i]);
    let nees = (d.transpose() * e.covariance.unwrap().try_inverse().unwrap() * d)[0];
    let t = f.truth.last().unwrap();
    let r = earth.radii(t.lat_rad.sin(), t.alt_m);
    let p = nalgebra::Vector2::new(
        (e.corrected_final_lat_rad - t.lat_rad) * r.north_m,
        (e.corrected_final_lon_rad - t.lon_rad) * r.east_m * t.lat_rad.cos(),
    );
    let pos_nees = (p.transpose()
        * e.final_position_covariance_m2
            .unwrap()
            .try_inverse()
            .unwrap()
        * p)[0];
    let unit = |i: usize| if i < 3 { DEG_PER_H } else { MICRO_G };
    let sigma = e.sigma().unwrap();
    (
        nees,
        pos_nees,
        std::array::from_fn(|i| d[i] / unit(i)),
        std::array::from_fn(|i| sigma[i] / unit(i)),
    )
}

#[test]
fn the_covariance_whitens_the_estimation_errors_of_64_noisy_flights() {
    let seeds: Vec<u64> = (FIRST_SEED..FIRST_SEED + FLIGHTS).collect();
    eprintln!(
        "Monte Carlo seeds {}..={}",
        seeds[0],
        seeds[seeds.len() - 1]
    );
    let trials: Vec<Trial> = std::thread::scope(|s| {
        let handles: Vec<_> = [0, 1]
            .map(|lane| {
                let mine: Vec<u64> = seeds.iter().copied().skip(lane).step_by(2).collect();
                s.spawn(move || mine.into_iter().map(trial).collect::<Vec<_>>())
            })
            .into_iter()
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap())
            .collect()
    });
    let n = trials.len() as f64;
    let mean_nees = trials.iter().map(|t| t.0).sum::<f64>() / n;
    let mean_pos = trials.iter().map(|t| t.1).sum::<f64>() / n;
    for i in 0..5 {
        let rms = (trials.iter().map(|t| t.2[i] * t.2[i]).sum::<f64>() / n).sqrt();
        let sigma = trials.iter().map(|t| t.3[i]).sum::<f64>() / n;
        eprintln!(
            "ε[{i}]: RMS error {rms:.4}, mean predicted σ {sigma:.4} ({})",
            if i < 3 { "°/h" } else { "µg" }
        );
    }
    eprintln!(
        "mean NEES of ε̂ {mean_nees:.3} (band 5 ± 1.2); of the corrected final position {mean_pos:.3} (band 2 ± 0.75)"
    );
    // χ²₅ mean over 64: 5 ± 3·√(10/64) ≈ 5 ± 1.2; χ²₂: 2 ± 3·√(4/64) = 2 ± 0.75.
    assert!((mean_nees - 5.0).abs() <= 1.2, "{mean_nees}");
    assert!((mean_pos - 2.0).abs() <= 0.75, "{mean_pos}");
}

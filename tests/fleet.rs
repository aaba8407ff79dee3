//! The per-unit fleet filter (fleet.md) against synthetic flight histories with known truth.

#![allow(
    clippy::unwrap_used,
    clippy::expect_used,
    clippy::panic,
    clippy::cast_possible_truncation,
    reason = "a test reports by failing; the crate's lints are for its own code"
)]

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use recal::fleet::filter::{FilterModel, Forecast, Input, Matrix5, Vector5, forecast, run};
use recal::nav::units::{DEG_PER_H, MICRO_G};

fn model() -> FilterModel {
    FilterModel::for_class(
        0.003 * DEG_PER_H,
        20.0 * MICRO_G,
        0.03 * DEG_PER_H,
        100.0 * MICRO_G,
    )
}

/// A flight covariance like the core's for a 1 h navigation-class flight, with correlations.
fn flight_cov() -> Matrix5 {
    let s = Vector5::from([
        0.0035 * DEG_PER_H,
        0.02 * DEG_PER_H,
        0.004 * DEG_PER_H,
        11.0 * MICRO_G,
        10.0 * MICRO_G,
    ]);
    let mut c = Matrix5::from_diagonal(&s.map(|v| v * v));
    let rho = 0.4;
    c[(0, 3)] = rho * s[0] * s[3];
    c[(3, 0)] = c[(0, 3)];
    c[(2, 4)] = -rho * s[2] * s[4];
    c[(4, 2)] = c[(2, 4)];
    c
}

fn gauss5(rng: &mut ChaCha8Rng) -> Vector5 {
    Vector5::from_fn(|_, _| StandardNormal.sample(rng))
}

/// `n` flights every `every_h` hours of a unit whose biases start at `b0` and drift at `rate`,
/// ageing as the model says (integrated random walk of the model's densities), seeded.
/// Returns the inputs and the true drift rates at the last flight.
fn history_and_truth(
    seed: u64,
    n: usize,
    every_h: f64,
    b0: Vector5,
    rate: Vector5,
) -> (Vec<Input>, Vector5) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let m = model();
    let cov = flight_cov();
    let chol = cov.cholesky().unwrap().l();
    let (mut b, mut r) = (b0, rate);
    let mut inputs = Vec::with_capacity(n);
    for k in 0..n {
        if k > 0 {
            // Per axis: Q = [qb·Δ + qr·Δ³/3, qr·Δ²/2; qr·Δ²/2, qr·Δ] (written out here
            // independently of the filter's own).
            for i in 0..5 {
                let (qb, qr, d) = (m.bias_walk[i].powi(2), m.rate_walk[i].powi(2), every_h);
                let q = nalgebra::Matrix2::new(
                    qb * d + qr * d.powi(3) / 3.0,
                    qr * d * d / 2.0,
                    qr * d * d / 2.0,
                    qr * d,
                );
                let l = q.cholesky().unwrap().l();
                let w = l * nalgebra::Vector2::new(
                    StandardNormal.sample(&mut rng),
                    StandardNormal.sample(&mut rng),
                );
                b[i] += r[i] * d + w[0];
                r[i] += w[1];
            }
        }
        let turn_on = m.repeat_sigma.component_mul(&gauss5(&mut rng));
        let z = b + turn_on + chol * gauss5(&mut rng);
        inputs.push(Input::Flight {
            hours: k as f64 * every_h,
            z,
            cov,
        });
    }
    (inputs, r)
}

fn history(seed: u64, n: usize, every_h: f64, b0: Vector5, rate: Vector5) -> Vec<Input> {
    history_and_truth(seed, n, every_h, b0, rate).0
}

fn per_1000h_gyro(v: f64) -> f64 {
    v * DEG_PER_H / 1000.0
}

#[test]
fn the_filter_recovers_a_known_drift_rate_within_three_sigma() {
    let rate = Vector5::from([
        per_1000h_gyro(0.02),
        per_1000h_gyro(-0.01),
        0.0,
        30.0 * MICRO_G / 1000.0,
        0.0,
    ]);
    let b0 = Vector5::from([
        0.01 * DEG_PER_H,
        0.0,
        -0.005 * DEG_PER_H,
        40.0 * MICRO_G,
        10.0 * MICRO_G,
    ]);
    let (inputs, truth) = history_and_truth(7, 300, 5.0, b0, rate);
    let h = run(&model(), &inputs);
    let (x, p) = h.latest().unwrap();
    for i in 0..5 {
        let sigma = p[(5 + i, 5 + i)].sqrt();
        let err = (x[5 + i] - truth[i]) / sigma;
        eprintln!(
            "rate {i}: estimate {:.3e}, truth {:.3e}, σ {:.3e}, error {err:.2}σ",
            x[5 + i],
            truth[i],
            sigma
        );
        assert!(err.abs() < 3.0);
    }
    let nis = h.mean_nis().unwrap();
    eprintln!("mean NIS {nis:.2}");
    assert!((nis - 5.0).abs() < 1.0, "{nis}");
    assert!(
        h.steps.iter().filter(|s| s.suspect).count() <= 2,
        "good flights are not gated"
    );
}

#[test]
fn over_200_sequences_the_drift_rate_sigma_covers_68_and_95_percent() {
    let rate = Vector5::from([
        per_1000h_gyro(0.02),
        0.0,
        per_1000h_gyro(-0.015),
        50.0 * MICRO_G / 1000.0,
        -20.0 * MICRO_G / 1000.0,
    ]);
    let b0 = Vector5::from([0.005 * DEG_PER_H, 0.0, 0.0, 20.0 * MICRO_G, 0.0]);
    let (mut in1, mut in2, mut total) = (0, 0, 0);
    for seed in 0..200u64 {
        let (inputs, truth) = history_and_truth(1000 + seed, 150, 6.0, b0, rate);
        let h = run(&model(), &inputs);
        let (x, p) = h.latest().unwrap();
        for i in [0, 2, 3] {
            let z = (x[5 + i] - truth[i]) / p[(5 + i, 5 + i)].sqrt();
            total += 1;
            in1 += (z.abs() <= 1.0) as usize;
            in2 += (z.abs() <= 2.0) as usize;
        }
    }
    let (c1, c2) = (
        100.0 * in1 as f64 / total as f64,
        100.0 * in2 as f64 / total as f64,
    );
    eprintln!(
        "coverage over {total} rate estimates (200 sequences): 1σ {c1:.1} %, 2σ {c2:.1} % (seeds 1000..1199)"
    );
    // Three standard errors of a proportion over 200 sequences: ±9.9 and ±4.6 points.
    assert!((c1 - 68.3).abs() <= 9.9, "{c1}");
    assert!((c2 - 95.4).abs() <= 4.6, "{c2}");
}

#[test]
fn an_injected_outlier_is_gated_kept_and_not_fused() {
    let b0 = Vector5::from([0.01 * DEG_PER_H, 0.0, 0.0, 40.0 * MICRO_G, 0.0]);
    let mut inputs = history(3, 60, 5.0, b0, Vector5::zeros());
    let clean = run(&model(), &inputs);
    if let Input::Flight { z, .. } = &mut inputs[40] {
        z[3] += 300.0 * MICRO_G;
    }
    let dirty = run(&model(), &inputs);
    let s = &dirty.steps[40];
    assert!(s.suspect && s.nis.unwrap() > 20.5, "{:?}", s.nis);
    assert!(!s.step_change, "one outlier is not a step change");
    assert_eq!(dirty.steps[40].filtered, dirty.steps[40].predicted);
    let (a, b) = (clean.latest().unwrap().0, dirty.latest().unwrap().0);
    assert!(
        (a[3] - b[3]).abs() < 2.0 * MICRO_G,
        "the outlier left the state alone"
    );
}

#[test]
fn a_step_change_flags_two_suspects_and_a_reset_reinitialises() {
    let b0 = Vector5::from([0.01 * DEG_PER_H, 0.0, 0.0, 40.0 * MICRO_G, 0.0]);
    let jump = Vector5::from([0.0, 0.0, 0.0, 400.0 * MICRO_G, 0.0]);
    let mut inputs = history(5, 40, 5.0, b0, Vector5::zeros());
    let after: Vec<Input> = history(6, 20, 5.0, b0 + jump, Vector5::zeros())
        .into_iter()
        .map(|i| match i {
            Input::Flight { hours, z, cov } => Input::Flight {
                hours: hours + 200.0,
                z,
                cov,
            },
            r => r,
        })
        .collect();
    inputs.extend(after.iter().take(2).copied());
    let h = run(&model(), &inputs);
    assert!(h.steps[40].suspect && h.steps[41].suspect && h.steps[41].step_change);
    // The reset (sensor replaced) re-initialises; the filter then follows the new unit.
    let mut with_reset = inputs[..40].to_vec();
    with_reset.push(Input::Reset { hours: 199.0 });
    with_reset.extend(after.iter().copied());
    let h = run(&model(), &with_reset);
    let r = &h.steps[40];
    assert!(r.reset);
    assert_eq!(r.filtered.0, nalgebra::SVector::<f64, 10>::zeros());
    assert!(h.steps[41..].iter().all(|s| !s.suspect));
    let (x, p) = h.latest().unwrap();
    assert!(((x[3] - 440.0 * MICRO_G) / p[(3, 3)].sqrt()).abs() < 3.0);
    // The smoother does not carry information back across the reset.
    let sm = h.smoothed();
    assert!(
        (sm[39].0[3] - 40.0 * MICRO_G).abs() < 15.0 * MICRO_G,
        "{}",
        sm[39].0[3] / MICRO_G
    );
}

#[test]
fn the_forecast_crosses_the_limit_at_the_right_hour_for_a_linear_drift() {
    // 0.03 °/h per 1000 h from zero: the 0.03 °/h limit is reached at 1000 h.
    let rate = Vector5::from([per_1000h_gyro(0.03), 0.0, 0.0, 0.0, 0.0]);
    let inputs: Vec<Input> = history(11, 120, 5.0, Vector5::zeros(), rate);
    let h = run(&model(), &inputs);
    let now = inputs.last().unwrap().hours();
    let (x, p) = h.latest().unwrap();
    match forecast(x, p, 0, 0.03 * DEG_PER_H, now) {
        Forecast::Crossing {
            hours,
            earliest_hours,
            latest_hours,
        } => {
            eprintln!(
                "crossing at {hours:.0} h (band {earliest_hours:.0}–{latest_hours:.0} h), truth 1000 h"
            );
            assert!(earliest_hours <= 1000.0 && 1000.0 <= latest_hours);
            assert!((hours - 1000.0).abs() < 150.0);
        }
        other => panic!("{other:?}"),
    }
    // A sensor with no drift is not forecast; one beyond its limit says so.
    assert_eq!(
        forecast(x, p, 1, 0.03 * DEG_PER_H, now),
        Forecast::NotForecast
    );
    let mut over = *x;
    over[0] = 0.031 * DEG_PER_H;
    assert_eq!(
        forecast(&over, p, 0, 0.03 * DEG_PER_H, now),
        Forecast::OverLimit
    );
}

/// The incremental state (fleet.md; issue 11): a unit's ledger filled entry by entry as
/// flights arrive — out of order, with resets, gated flights and a flight the core marked
/// suspect among them, a late arrival replayed from the entry before its place — holds at
/// every entry the state a full replay of the sorted history reaches there (to 1e-12
/// relative), and its newest entries the full history's smoothed values. Even seeds place
/// flights by an hour meter, odd seeds by the sum of logged durations (a late flight then
/// shifts every later one).
#[test]
fn the_incremental_ledger_equals_a_full_replay_with_resets_gates_and_late_arrivals() {
    use recal::fleet::ledger::{Entry, NewEntry, SMOOTH_WINDOW, Source, place, smooth};
    let m = model();
    const DURATION_H: f64 = 1.0;
    let ms = |h: f64| (h * 3.6e6) as i64;
    for seed in 0..20u64 {
        let meter = seed % 2 == 0;
        let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
        let rate = Vector5::from([3e-6, -1e-6, 2e-6, 1e-4, -2e-4]) * DEG_PER_H;
        let mut flights = history(seed, 90, 3.0, Vector5::zeros(), rate);
        // Flights beyond the gate (a 0.5 °/h jump on gyro X).
        for k in [10, 11, 40] {
            if let Input::Flight { z, .. } = &mut flights[k] {
                z[0] += 0.5 * DEG_PER_H;
            }
        }
        let mut entries: Vec<NewEntry> = flights
            .iter()
            .enumerate()
            .map(|(k, input)| {
                let Input::Flight { hours, z, cov } = *input else {
                    unreachable!()
                };
                NewEntry {
                    at_ms: ms(hours),
                    source: Source::Flight {
                        id: format!("F{k:03}"),
                        duration_h: DURATION_H,
                        meter_h: meter.then_some(hours),
                        z,
                        cov,
                        core_suspect: k == 55,
                    },
                }
            })
            .collect();
        for (id, h) in [(1, 31.5), (2, 121.5)] {
            entries.push(NewEntry {
                at_ms: ms(h),
                source: Source::Reset { id },
            });
        }
        // The expected history, built here independently of the ledger: in time order, a
        // flight at its meter reading or at the end of the flight before, a reset at the end
        // of the flight before it, the core's suspect flight left out.
        let mut sorted = entries.clone();
        sorted.sort_by_key(|e| e.order());
        let mut expected = Vec::new();
        let mut end = 0.0;
        for e in &sorted {
            match &e.source {
                Source::Flight {
                    z,
                    cov,
                    core_suspect,
                    ..
                } => {
                    let hours = if meter { e.at_ms as f64 / 3.6e6 } else { end };
                    end = hours + DURATION_H;
                    if !core_suspect {
                        expected.push(Input::Flight {
                            hours,
                            z: *z,
                            cov: *cov,
                        });
                    }
                }
                Source::Reset { .. } => expected.push(Input::Reset { hours: end }),
            }
        }
        // Arrival order: mostly in time, a few late by up to 8 places.
        for _ in 0..6 {
            let a = (rand::RngCore::next_u64(&mut rng) as usize) % (entries.len() - 9);
            let item = entries.remove(a);
            entries.insert(
                a + 1 + (rand::RngCore::next_u64(&mut rng) as usize) % 8,
                item,
            );
        }

        // The incremental side keeps what the store keeps: the ledger's entries.
        let mut ledger: Vec<Entry> = Vec::new();
        let mut replayed = 0;
        for e in entries {
            let at = ledger.partition_point(|k| k.order() < e.order());
            let rewritten = place(&m, at.checked_sub(1).map(|i| &ledger[i]), &ledger[at..], e);
            replayed += rewritten.len() - 1;
            ledger.truncate(at);
            ledger.extend(rewritten);
            let from = ledger
                .len()
                .saturating_sub(SMOOTH_WINDOW.max(ledger.len() - at));
            smooth(&m, &mut ledger[from..]);
        }
        let full = run(&m, &expected);
        let fused: Vec<&Entry> = ledger.iter().filter(|e| e.input().is_some()).collect();
        assert_eq!(full.steps.len(), fused.len(), "seed {seed}");
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300);
        for (step, e) in full.steps.iter().zip(&fused) {
            let (x, p) = step.filtered;
            assert!(close(step.hours, e.hours), "seed {seed}: hours");
            assert!(
                x.iter().zip(e.state.x.iter()).all(|(a, b)| close(*a, *b)),
                "seed {seed}"
            );
            assert!(
                p.iter().zip(e.state.p.iter()).all(|(a, b)| close(*a, *b)),
                "seed {seed}"
            );
            assert_eq!(step.suspect, e.outcome.suspect, "seed {seed}");
        }
        let smoothed = full.smoothed();
        let window = fused.len() - SMOOTH_WINDOW / 2..fused.len();
        for k in window {
            let (xs, ps) = &smoothed[k];
            let got = &fused[k].smoothed;
            for i in 0..5 {
                let tol = 1e-9 * ps[(i, i)].sqrt();
                assert!((xs[i] - got.value[i]).abs() <= tol, "seed {seed} entry {k}");
                assert!(
                    (ps[(i, i)].sqrt() - got.sigma[i]).abs() <= tol,
                    "seed {seed}"
                );
            }
        }
        let last = ledger.last().unwrap().state;
        assert_eq!(last.suspects, full.state.suspects);
        assert_eq!(last.fused, full.state.fused);
        assert_eq!(last.resets, 2);
        assert!(
            full.state.suspects >= 2,
            "the jumps were gated: {:?}",
            full.state
        );
        assert!(
            ledger
                .iter()
                .any(|e| e.outcome.suspect && e.outcome.nis.is_none())
        );
        assert!(replayed > 0, "seed {seed}: no late arrival was exercised");
        assert_eq!(last.mean_nis(), full.state.mean_nis());
    }
}

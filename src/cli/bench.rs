//! `recal bench`: the core's speed on this machine, as medians over repeated runs on one
//! core — simulation of the 5 h reference flight, one SINS pass over it, and parsing it as
//! CSV, zstd-compressed CSV and binary.

use super::bench_machine::{bench_header, machine};
use crate::log::{LogFormat, LogWriter, ReadOptions, read_log, read_log_threaded};
use crate::nav::earth::EarthModel;
use crate::nav::equations::State;
use crate::nav::estimator::{CalibrationOptions, PassKind, Variant, calibrate, time_one_pass};
use crate::nav::inputs::{Correction, InputSource};
use crate::nav::sensor_class::NAVIGATION;
use crate::nav::sins::{self, Start};
use crate::sim::{SimConfig, SimulatedFlight, simulate};
use anyhow::{Context, Result};
use std::io::Write;
use std::process::ExitCode;
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Repetitions per figure (the median is reported).
    #[arg(long, default_value_t = 5)]
    runs: usize,
    /// Instead: the peak memory of one worker job on a maximum-size log (and one with gaps).
    #[arg(long)]
    job_memory: bool,
    /// Samples of that log (the service's default cap).
    #[arg(long, default_value_t = 8_000_000, requires = "job_memory")]
    job_samples: u64,
    /// Fail when a job passes this multiple of the design bound (200 MB + 80 B a sample).
    #[arg(long, default_value_t = 1.0, requires = "job_memory")]
    job_bound_factor: f64,
    /// Instead: only the fine alignment's cost against the classic alignment (issue 10), e.g.
    /// under `valgrind --tool=callgrind` for instruction counts.
    #[arg(long)]
    alignment_only: bool,
    /// Instead: only the parsing figures (issue 17 item 2), e.g. under `perf record`.
    #[arg(long)]
    parse_only: bool,
    /// Instead: only the calibrate figures (issue 17 item 1), e.g. under `perf record`.
    #[arg(long)]
    calibrate_only: bool,
    /// The child's side of `--job-memory`: one job on this log, then its peak RSS.
    #[arg(long, hide = true)]
    job_memory_of: Option<std::path::PathBuf>,
}

/// Median wall time of `runs` calls of `f`.
fn median(runs: usize, mut f: impl FnMut()) -> Duration {
    let mut v: Vec<Duration> = (0..runs.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    v.sort();
    v[v.len() / 2]
}

fn encode(flight: &SimulatedFlight, format: LogFormat) -> Result<Vec<u8>> {
    let header = bench_header("SN-BENCH", flight);
    let mut w = LogWriter::new(Vec::with_capacity(300 << 20), &header, format, true)?;
    w.write_samples(&flight.samples)?;
    Ok(w.finish()?)
}

pub fn run(a: BenchArgs) -> Result<ExitCode> {
    let runs = a.runs;
    let mut o = std::io::stdout().lock();
    if let Some(path) = &a.job_memory_of {
        return super::bench_job::job_of(path, &mut o);
    }
    if a.job_memory {
        writeln!(o, "machine: {}", machine())?;
        return super::bench_job::run(a.job_samples, a.job_bound_factor, &mut o);
    }
    writeln!(o, "machine: {}", machine())?;
    writeln!(o, "medians of {runs} runs, one thread")?;
    if a.calibrate_only {
        bench_calibrate(&mut o, runs)?;
        return Ok(ExitCode::SUCCESS);
    }
    if a.alignment_only {
        let cfg = set10_config();
        bench_alignment(&mut o, runs, &simulate(&cfg).estimator_view(cfg.earth))?;
        return Ok(ExitCode::SUCCESS);
    }

    let config = SimConfig::default();
    let mut flight = None;
    let sim_t = median(runs.min(3), || flight = Some(simulate(&config)));
    let flight = flight.context("the simulation never ran (runs = 0)")?;
    let n = flight.samples.len();
    writeln!(
        o,
        "simulate heavy-5h ({n} samples, rate):   {:.3} s",
        sim_t.as_secs_f64()
    )?;

    if a.parse_only {
        bench_parse(&mut o, runs, &flight)?;
        return Ok(ExitCode::SUCCESS);
    }
    let t0 = &flight.truth[0];
    let start = Start {
        index: 0,
        lat_rad: t0.lat_rad,
        lon_rad: t0.lon_rad,
        v_north_m_s: 0.0,
        v_east_m_s: 0.0,
        attitude: t0.attitude,
    };
    let src = InputSource::new(&flight.samples, &Correction::default(), 0.5);
    let sins_t = median(runs, || {
        std::hint::black_box(sins::navigate(&config.earth, &src, &start, |_, _, _| {}));
    });
    writeln!(
        o,
        "SINS pass over 5 h / 100 Hz:               {:.3} s  ({:.2} M samples/s; goal ≤ 0.2 s)",
        sins_t.as_secs_f64(),
        n as f64 / sins_t.as_secs_f64() / 1e6
    )?;
    let plain_t = median(runs, || {
        std::hint::black_box(plain_sins_loop(&config.earth, &src, &start));
    });
    writeln!(
        o,
        "  baseline, a plain loop (textbook RK4 at τ: sin_cos and radii every stage): {:.3} s  (recal {:.2}× its time)",
        plain_t.as_secs_f64(),
        sins_t.as_secs_f64() / plain_t.as_secs_f64()
    )?;

    bench_parse(&mut o, runs, &flight)?;
    bench_calibrate(&mut o, runs)?;
    Ok(ExitCode::SUCCESS)
}

/// Parsing the flight as CSV, zstd-compressed CSV, binary and zstd-compressed binary, each
/// beside its goal and (for the compressed ones) the zstd command line's decoding.
fn bench_parse(o: &mut impl Write, runs: usize, flight: &SimulatedFlight) -> Result<()> {
    let csv: Arc<[u8]> = encode(flight, LogFormat::Csv)?.into();
    let bin: Arc<[u8]> = encode(flight, LogFormat::Binary)?.into();
    let zst: Arc<[u8]> = zstd::encode_all(&csv[..], 3)?.into();
    let bin_zst: Arc<[u8]> = zstd::encode_all(&bin[..], 3)?.into();
    // Goals of issue 17 item 2, in MB/s of decoded log.
    for (name, bytes, decoded, goal) in [
        ("parse CSV", &csv, csv.len(), 500),
        ("parse CSV.zst", &zst, csv.len(), 400),
        ("parse binary", &bin, bin.len(), 1500),
        ("parse .rlog.zst", &bin_zst, bin.len(), 0),
    ] {
        let one = median(runs.min(3), || {
            std::hint::black_box(read_log(&bytes[..], ReadOptions::default()).ok());
        });
        // What the worker runs: a compressed log's decoding on a second thread.
        let threaded = median(runs.min(3), || {
            let r = std::io::Cursor::new(bytes.clone());
            std::hint::black_box(read_log_threaded(r, ReadOptions::default()).ok());
        });
        let rate = |t: Duration| decoded as f64 / 1e6 / t.as_secs_f64();
        let goal = match goal {
            0 => String::new(),
            g => format!(" (goal ≥ {g})"),
        };
        writeln!(
            o,
            "{name:<16}{:>6.1} MB decoded: {:>5.0} MB/s on one thread, {:>5.0} MB/s decoding beside{goal}",
            decoded as f64 / 1e6,
            rate(one),
            rate(threaded)
        )?;
    }
    writeln!(
        o,
        "zstd-3 size of the CSV: {:.1} MB",
        zst.len() as f64 / 1e6
    )?;
    for (name, bytes, decoded) in [
        ("CSV.zst", &zst, csv.len()),
        (".rlog.zst", &bin_zst, bin.len()),
    ] {
        match zstd_cli_decode_s(runs.min(3), bytes) {
            Ok(t) => writeln!(
                o,
                "  baseline, `zstd -d | wc -c` of the {name}: {:.0} MB/s of decoded log",
                decoded as f64 / 1e6 / t.as_secs_f64()
            )?,
            Err(e) => writeln!(
                o,
                "  baseline, `zstd -d | wc -c` of the {name}: not run ({e:#})"
            )?,
        }
    }
    Ok(())
}

/// The baseline of the SINS figure: the same flight through [`sins::textbook_rk4_step`] at every
/// sample period, with nothing carried between steps and no observer.
fn plain_sins_loop(earth: &EarthModel, src: &InputSource<'_>, start: &Start) -> State<f64> {
    let tau = src.period_s();
    let mut x = start.state();
    let mut here = src.at(start.index);
    for k in start.index..src.len().saturating_sub(1) {
        let (mid, next) = (src.midpoint(k), src.at(k + 1));
        x = sins::textbook_rk4_step(earth, &x, tau, [&here, &mid, &next]);
        here = next;
    }
    x
}

/// Median wall time of `zstd -d -c | wc -c` with `bytes` on its standard input: the
/// decompression baseline, the zstd command line decoding to a pipe.
fn zstd_cli_decode_s(runs: usize, bytes: &[u8]) -> Result<Duration> {
    let mut failure = None;
    let t = median(runs, || {
        if let Err(e) = zstd_cli_decode(bytes) {
            failure = Some(e);
        }
    });
    match failure {
        Some(e) => Err(e),
        None => Ok(t),
    }
}

fn zstd_cli_decode(bytes: &[u8]) -> Result<()> {
    use std::process::{Command, Stdio};
    let mut child = Command::new("sh")
        .arg("-c")
        .arg("command -v zstd > /dev/null || exit 127; zstd -d -q -c | wc -c > /dev/null")
        .stdin(Stdio::piped())
        .spawn()?;
    let mut stdin = child.stdin.take().context("no stdin for zstd")?;
    let written = std::thread::scope(|s| {
        let feeder = s.spawn(move || stdin.write_all(bytes));
        feeder.join()
    });
    let status = child.wait()?;
    anyhow::ensure!(status.success(), "{status}; is the zstd command installed?");
    match written {
        Ok(r) => Ok(r?),
        Err(_) => anyhow::bail!("the thread feeding zstd panicked"),
    }
}

/// The 5 h reference flight with the paper's set 10 (Table 2), noise-free.
fn set10_config() -> SimConfig {
    SimConfig {
        sensors: crate::experiments::biases("table2:10"),
        ..SimConfig::default()
    }
}

/// The estimator on a 5 h flight with set 10: both variants, parse excluded and included.
fn bench_calibrate(o: &mut impl Write, runs: usize) -> Result<()> {
    let cfg = set10_config();
    let flight = simulate(&cfg);
    let view = flight.estimator_view(cfg.earth);
    bench_alignment(o, runs, &view)?;
    for variant in [Variant::Iterated, Variant::Paper] {
        let opts = CalibrationOptions {
            variant,
            ..Default::default()
        };
        let mut iterations = 0;
        let t = median(runs.min(3), || {
            iterations = calibrate(&view, &opts).map(|e| e.iterations).unwrap_or(0);
        });
        let goal = if variant == Variant::Iterated {
            " (goal ≤ 0.6 s)"
        } else {
            ""
        };
        writeln!(
            o,
            "calibrate {:<8} ({iterations} iteration(s)), parse excluded: {:.3} s{goal}",
            variant.name(),
            t.as_secs_f64()
        )?;
    }
    let csv = encode(&flight, LogFormat::Csv)?;
    let bin = encode(&flight, LogFormat::Binary)?;
    for (name, bytes) in [("CSV", &csv), ("binary", &bin)] {
        let t = median(runs.min(3), || {
            if let Ok(log) = read_log(bytes.as_slice(), ReadOptions::default()) {
                std::hint::black_box(crate::calibrate(&log, &CalibrationOptions::default()).ok());
            }
        });
        writeln!(
            o,
            "calibrate iterated, parse of the {name} log included: {:.3} s",
            t.as_secs_f64()
        )?;
    }
    Ok(())
}

/// What the fine alignment costs (issue 10's bound: ≤ 0.1 s per 5 h calibrate): one
/// linearisation pass with the park filter, with the classic gyrocompass + §6 propagator it
/// replaced, and the bare SINS under both, timed interleaved in the same run — once as the
/// service calibrates (the unit's class noise given, so both carry a covariance) and once
/// without noise (the CLI's default: the classic pass then skips its covariance, the park
/// filter still needs its weights).
fn bench_alignment(
    o: &mut impl Write,
    runs: usize,
    view: &crate::nav::estimator::Flight<'_>,
) -> Result<()> {
    let configurations = [
        (
            "with the class noise, as the service runs it",
            CalibrationOptions {
                noise: Some(NAVIGATION.noise_densities()),
                ..CalibrationOptions::default()
            },
        ),
        ("without noise", CalibrationOptions::default()),
    ];
    let kinds = [
        PassKind::FineAlignment,
        PassKind::Classic,
        PassKind::SinsOnly,
    ];
    let mut times: [[Vec<Duration>; 3]; 2] = Default::default();
    // Interleaved, so that a slow moment of the machine falls on all kinds alike.
    for _ in 0..runs.max(1) {
        for (c, (_, opts)) in configurations.iter().enumerate() {
            for (i, kind) in kinds.into_iter().enumerate() {
                let t = Instant::now();
                std::hint::black_box(time_one_pass(view, opts, kind)?);
                times[c][i].push(t.elapsed());
            }
        }
    }
    for ((name, opts), times) in configurations.iter().zip(&mut times) {
        let med: Vec<f64> = times
            .iter_mut()
            .map(|v| {
                v.sort();
                v[v.len() / 2].as_secs_f64()
            })
            .collect();
        let iterations = calibrate(view, opts)?.iterations;
        writeln!(
            o,
            "one pass {name}: fine alignment {:.3} s, classic alignment {:.3} s, SINS alone {:.3} s",
            med[0], med[1], med[2]
        )?;
        writeln!(
            o,
            "  fine alignment vs classic: {:+.3} s per pass, {:+.3} s per calibrate ({iterations} passes; goal ≤ +0.1 s)",
            med[0] - med[1],
            (med[0] - med[1]) * iterations as f64
        )?;
    }
    Ok(())
}

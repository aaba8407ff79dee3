//! `recal bench --job-memory`: the memory one worker job takes on a maximum-size log (issue
//! 13, item 2). Simulates the 5 h flight at the rate that makes `--job-samples` samples,
//! writes it as a binary log — once as recorded, once with short gaps in cruise (so that
//! the bridging runs) — and runs the worker's job on each in a child process of its own
//! (`recal bench --job-memory-of FILE`: read with the service's caps, then
//! [`crate::calibrate_log`]), which reports its peak resident set (`VmHWM`, the whole
//! process: binary, runtime and all). The bound the service is designed to: 200 MB + 80 bytes
//! a sample per concurrent job.

use crate::log::{LogFormat, LogHeader, LogWriter, read_log_threaded};
use crate::nav::estimator::CalibrationOptions;
use crate::nav::samples::Samples;
use crate::service::config::ServeConfig;
use crate::sim::{SimConfig, simulate};
use anyhow::{Context, Result, bail};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The design bound of one job: a fixed part and a part per sample.
pub const JOB_FIXED_BYTES: f64 = 200e6;
pub const JOB_BYTES_PER_SAMPLE: f64 = 80.0;

/// Missing samples per gap, and samples between gaps, in the middle half of the flight.
const GAP_MISSING: usize = 3;
const GAP_EVERY: usize = 1000;

/// Measures both logs; fails when a job passes `bound_factor` × the design bound.
pub fn run(samples: u64, bound_factor: f64, o: &mut impl Write) -> Result<ExitCode> {
    let dir = std::env::temp_dir().join(format!("recal-bench-job-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let result = measure(samples, bound_factor, &dir, o);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn measure(samples: u64, bound_factor: f64, dir: &Path, o: &mut impl Write) -> Result<ExitCode> {
    let plain = dir.join("max.rlog");
    let holed = dir.join("max-with-gaps.rlog");
    let n = write_logs(samples, &plain, &holed)?;
    let bound = JOB_FIXED_BYTES + JOB_BYTES_PER_SAMPLE * n as f64;
    writeln!(
        o,
        "one worker job (read with the service's caps + calibrate_log), peak RSS of its process:"
    )?;
    let mut ok = true;
    for (name, path) in [("as recorded", &plain), ("with gaps bridged", &holed)] {
        let (peak, outcome) = job_in_child(path)?;
        writeln!(
            o,
            "  {name:<18} {n} samples: {:.0} MB ({:.1} B a sample all told; bound {:.0} MB) — {outcome}",
            peak as f64 / 1e6,
            peak as f64 / n as f64,
            bound / 1e6
        )?;
        // A job that stopped early measured less than a whole job: not a pass.
        ok &= peak as f64 <= bound * bound_factor && outcome.starts_with("estimated");
    }
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        writeln!(
            o,
            "FAIL: a job passed {bound_factor} × its bound, or was not estimated"
        )?;
        ExitCode::from(1)
    })
}

/// The two logs; the number of samples of the one as recorded.
fn write_logs(samples: u64, plain: &Path, holed: &Path) -> Result<u64> {
    let base = SimConfig::default();
    let seconds = base.profile.duration_s;
    let cfg = SimConfig {
        rate_hz: (samples as f64 / seconds).floor().max(1.0),
        sensors: crate::experiments::biases("table2:10"),
        ..base
    };
    let flight = simulate(&cfg);
    let header = super::bench_machine::bench_header("SN-BENCH-JOB", &flight);
    let n = flight.samples.len() as u64;
    write_log(plain, &header, &flight.samples)?;
    let samples = flight.samples;
    drop(flight.truth);
    write_log(holed, &header, &with_gaps(samples))?;
    Ok(n)
}

fn write_log(path: &Path, header: &LogHeader, s: &Samples) -> Result<()> {
    let file = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(path)?);
    let mut w = LogWriter::new(file, header, LogFormat::Binary, true)?;
    w.write_samples(s)?;
    w.finish()?.flush()?;
    Ok(())
}

/// `s` with `GAP_MISSING` samples dropped every `GAP_EVERY` in the middle half (cruise).
fn with_gaps(mut s: Samples) -> Samples {
    let n = s.len();
    s.retain_indices(|k| !((n / 4..3 * n / 4).contains(&k) && k % GAP_EVERY < GAP_MISSING));
    s
}

/// Runs the job on `path` in a child process: its peak RSS [bytes] and how the job ended.
fn job_in_child(path: &Path) -> Result<(u64, String)> {
    let exe = std::env::current_exe()?;
    let out = std::process::Command::new(exe)
        .args(["bench", "--job-memory-of"])
        .arg(path)
        .env("RECAL_LOG", "warn")
        .output()?;
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    let peak = text
        .lines()
        .find_map(|l| l.strip_prefix("peak_rss_bytes "))
        .and_then(|v| v.trim().parse().ok())
        .with_context(|| format!("the job's process reported no peak: {text}"))?;
    let outcome = text
        .lines()
        .find_map(|l| l.strip_prefix("outcome "))
        .unwrap_or("?")
        .to_string();
    if !out.status.success() {
        bail!("the job's process failed: {text}");
    }
    Ok((peak, outcome))
}

/// The child's side: the worker's job on `path`, then the peak RSS and the outcome.
pub fn job_of(path: &PathBuf, o: &mut impl Write) -> Result<ExitCode> {
    let read = ServeConfig::with_data(PathBuf::from(".")).read_options();
    let file = std::fs::File::open(path)?;
    let outcome = match read_log_threaded(std::io::BufReader::with_capacity(1 << 20, file), read) {
        Err(e) => format!("refused: {e}"),
        Ok(log) => match crate::calibrate_log(log, &CalibrationOptions::default()) {
            Ok((e, _)) => format!(
                "estimated ({:?}, {} gap(s) bridged)",
                e.quality.verdict,
                e.gaps.len()
            ),
            Err(e) => format!("rejected: {e}"),
        },
    };
    writeln!(o, "outcome {outcome}")?;
    writeln!(o, "peak_rss_bytes {}", peak_rss_bytes()?)?;
    Ok(ExitCode::SUCCESS)
}

/// This process's peak resident set, from `/proc/self/status` (`VmHWM`).
fn peak_rss_bytes() -> Result<u64> {
    let status = std::fs::read_to_string("/proc/self/status")?;
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .context("no VmHWM in /proc/self/status")?;
    Ok(kb * 1024)
}

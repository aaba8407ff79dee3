//! The command line: one module per subcommand; this one parses and dispatches. The HTTP
//! client commands (`demo`, `bench-scale`, `bench-abuse`) are the `demo` feature's, so that a
//! server built without it carries no HTTP client.
//! Results go to stdout, logs and progress to stderr.

mod align;
mod args;
mod backup;
mod bare;
mod bench;
#[cfg(feature = "demo")]
mod bench_abuse;
mod bench_job;
mod bench_machine;
#[cfg(feature = "demo")]
mod bench_scale;
mod calibrate;
#[cfg(feature = "demo")]
mod demo;
mod experiment;
mod fleet_template;
pub use fleet_template::template_estimate;
mod keys;
mod migrate_store;
mod navigate;
mod progress;
mod serve;
mod simulate;
mod verify;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "recal",
    version,
    about = "Post-flight recalibration of strapdown inertial navigation units"
)]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate a reference flight and write its log (and truth).
    Simulate(Box<simulate::SimulateArgs>),
    /// Run the SINS over a log and print the final state (and errors against a truth file).
    Navigate(navigate::NavigateArgs),
    /// Estimate a flight's sensor errors and final position error from its log.
    Calibrate(Box<calibrate::CalibrateArgs>),
    /// Reproduce the paper's experiments (method.md §10) as Markdown, CSV and SVG.
    Experiment(experiment::ExperimentArgs),
    /// Run the fleet service (HTTP API, worker pool, calibration database).
    Serve(Box<crate::service::config::ServeConfig>),
    /// The service with a simulated fleet (auth off), serving until Ctrl-C.
    #[cfg(feature = "demo")]
    Demo(Box<demo::DemoArgs>),
    /// A consistent copy of the embedded deployment (database, logs, signing keys) while it runs.
    Backup(backup::BackupArgs),
    /// Move a stopped embedded deployment's logs to another log store (an S3 bucket), checked.
    MigrateStore(migrate_store::MigrateStoreArgs),
    /// Create, list and revoke API keys in the calibration database (offline).
    Keys(keys::KeysArgs),
    /// Check a served compensation set offline, as a unit would (signature, rollback, expiry).
    VerifyCompensation(verify::VerifyArgs),
    /// Print the generated OpenAPI document.
    Openapi,
    /// A bare axum handler of a fixed body size (benchmark yardstick).
    #[command(hide = true)]
    BareServer(bare::BareArgs),
    /// Measure the core's speed on this machine and print the figures.
    Bench(bench::BenchArgs),
    /// Build an N units × M flights database through the store, serve it, time every read route.
    #[cfg(feature = "demo")]
    BenchScale(bench_scale::BenchScaleArgs),
    /// The service under hundreds of slow clients: the power-up GET's p99 and health's statuses.
    #[cfg(feature = "demo")]
    BenchAbuse(bench_abuse::BenchAbuseArgs),
}

/// Entry point of the binary.
pub fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging();
    let result = match cli.command {
        Command::Simulate(a) => simulate::run(*a),
        Command::Navigate(a) => navigate::run(a),
        Command::Calibrate(a) => calibrate::run(*a),
        Command::Experiment(a) => experiment::run(a),
        Command::Serve(c) => serve::run(*c),
        Command::Backup(a) => backup::run(a),
        Command::MigrateStore(a) => migrate_store::run(a),
        Command::Keys(a) => keys::run(a),
        Command::VerifyCompensation(a) => verify::run(a),
        Command::Openapi => serve::openapi(),
        #[cfg(feature = "demo")]
        Command::Demo(a) => demo::run(*a),
        Command::BareServer(a) => bare::run(a),
        Command::Bench(a) => bench::run(a),
        #[cfg(feature = "demo")]
        Command::BenchScale(a) => bench_scale::run(a),
        #[cfg(feature = "demo")]
        Command::BenchAbuse(a) => bench_abuse::run(a),
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {}", report(&e));
            ExitCode::from(2)
        }
    }
}

/// An error and its causes on one line, each said once: a cause whose text the message
/// already holds (an error that prints its source and also names it as its source) is not
/// repeated.
pub fn report(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if text.is_empty() || out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("RECAL_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        // Colour codes only on a terminal: not in a log file, and not formatted per request.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}

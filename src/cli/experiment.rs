//! `recal experiment adequacy|table2|next-power-up|noise|disturbances|all [--out DIR]`: the paper's
//! experiments (method.md §10); writes `DIR/NAME.md` and the CSV and SVG files it links to.

use crate::experiments::{self, Report};
use crate::sim::profile::ProfileParams;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Which {
    Adequacy,
    Table2,
    NextPowerUp,
    Noise,
    Disturbances,
    All,
}

#[derive(clap::Args, Debug)]
pub struct ExperimentArgs {
    #[arg(value_enum)]
    which: Which,
    /// Where the reports go.
    #[arg(long, default_value = "docs/results")]
    out: PathBuf,
    /// Noise and disturbance studies: number of flights (per case).
    #[arg(long, default_value_t = 64)]
    flights: usize,
    /// Noise study: profile.
    #[arg(long, default_value = "heavy-5h")]
    profile: String,
    /// Noise study: route seed.
    #[arg(long, default_value_t = 1)]
    route_seed: u64,
    /// Noise study: first noise seed.
    #[arg(long, default_value_t = 1000)]
    first_seed: u64,
}

fn write(out: &Path, r: &Report) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let md = out.join(format!("{}.md", r.name));
    std::fs::write(&md, &r.markdown).with_context(|| format!("cannot write {}", md.display()))?;
    for (name, body) in &r.files {
        std::fs::write(out.join(name), body)?;
    }
    println!("wrote {} ({} files beside it)", md.display(), r.files.len());
    Ok(())
}

pub fn run(a: ExperimentArgs) -> Result<ExitCode> {
    let all = a.which == Which::All;
    if all || a.which == Which::Adequacy {
        write(&a.out, &experiments::adequacy()?)?;
    }
    if all || a.which == Which::Table2 {
        write(&a.out, &experiments::table2()?)?;
    }
    if all || a.which == Which::NextPowerUp {
        let e = experiments::next_power_up()?;
        println!(
            "next flight's final error: uncompensated {:.0} m, paper {:.1} m, iterated {:.3} m",
            e.final_uncompensated_m, e.final_paper_m, e.final_iterated_m
        );
        write(&a.out, &e.report)?;
    }
    if all || a.which == Which::Noise {
        let profile = ProfileParams::named_with_route(&a.profile, a.route_seed)
            .map_err(anyhow::Error::msg)?;
        let s = experiments::noise_study(&profile, a.flights.max(2), a.first_seed)?;
        println!(
            "mean NEES {:.2} over {} flights (position {:.2})",
            s.mean_nees, s.flights, s.mean_position_nees
        );
        write(&a.out, &s.report)?;
    }
    if all || a.which == Which::Disturbances {
        let profile = ProfileParams::named_with_route(&a.profile, a.route_seed)
            .map_err(anyhow::Error::msg)?;
        let (results, report) =
            experiments::disturbance_study(&profile, a.flights.max(2), a.first_seed)?;
        for c in &results {
            println!(
                "{}: refused {}, suspect {}, accepted {} — mean NEES {:.2}, max |z| {:.2}",
                c.name, c.refused, c.suspect, c.accepted, c.mean_nees, c.max_abs_z
            );
        }
        write(&a.out, &report)?;
    }
    Ok(ExitCode::SUCCESS)
}

//! The `dem-fit` command line: parses arguments, sets up the thread pool, calls the
//! library and reports errors with context. All the work happens in the library.

use anyhow::{Context, Result, bail};
use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

mod cli;

use cli::bench::{BenchArgs, bench_cmd};
use cli::curve::{CurveArgs, curve_cmd};
use cli::fit::{FitArgs, fit_cmd};
use cli::impact::{ImpactArgs, impact_cmd};
use cli::pack::{PackArgs, pack_cmd};
use cli::reach::{ReachArgs, reach_cmd};
use cli::study::{StudyArgs, study_cmd};

#[derive(Parser, Debug)]
#[command(
    name = "dem-fit",
    version,
    about = "Steinhauser's discrete particle model of brittle ceramics: packings, engine benchmark, quasi-static tests and calibration"
)]
struct Cli {
    /// Worker threads (default: all cores). Results are identical for any count.
    #[arg(long, global = true, value_name = "T")]
    threads: Option<usize>,
    /// The default action (`dem-fit --material M ...`, same as `dem-fit fit`).
    #[command(flatten)]
    fit: FitArgs,
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Calibrate a material (same as the default action `dem-fit --material M`).
    Fit(FitArgs),
    /// Run an impact scene (scenes/*.json): DIR/summary.json and the scene's outputs.
    Impact(ImpactArgs),
    /// Make a packing: DIR/packing.json, particles.csv, packing.svg, d0-histogram.svg.
    Pack(PackArgs),
    /// Time S dynamic steps of a relaxed bonded packing; prints one JSON line.
    Bench(BenchArgs),
    /// Quasi-static tension or compression test: DIR/curve.csv, summary.json, curve.svg.
    Curve(CurveArgs),
    /// Measured studies: `study accuracy` (error of E, σt, σc against wall time) and
    /// `study fig4` (the paper's Fig. 4b).
    Study(StudyArgs),
    /// Chart the reachable region: σt/E and σc/E over Θ, α/β and γ (2D), with the
    /// ceramics' targets marked: DIR/reach.csv, reach.svg.
    Reach(ReachArgs),
}

fn main() -> std::process::ExitCode {
    let matches = Cli::command().get_matches();
    let cli = match Cli::from_arg_matches(&matches) {
        Ok(c) => c,
        Err(e) => e.exit(),
    };
    let result = (|| -> Result<()> {
        let mut builder = rayon::ThreadPoolBuilder::new();
        if let Some(t) = cli.threads {
            if t == 0 {
                bail!("invalid --threads 0: expected at least 1");
            }
            builder = builder.num_threads(t);
        }
        let pool = builder.build().context("cannot start the thread pool")?;
        if let Some(flag) = cli.command.as_ref().and(fit_option_given(&matches)) {
            bail!(
                "--{flag} before a subcommand is an option of the default action `dem-fit --material M`: put the subcommand's options after its name"
            );
        }
        pool.install(|| match (&cli.command, &cli.fit.material) {
            (Some(Command::Fit(a)), _) => fit_cmd(a),
            (Some(Command::Impact(a)), _) => impact_cmd(a),
            (Some(Command::Pack(a)), _) => pack_cmd(a),
            (Some(Command::Bench(a)), _) => bench_cmd(a),
            (Some(Command::Curve(a)), _) => curve_cmd(a),
            (Some(Command::Study(a)), _) => study_cmd(a),
            (Some(Command::Reach(a)), _) => reach_cmd(a),
            (None, Some(_)) => fit_cmd(&cli.fit),
            (None, None) => {
                Cli::command().print_help()?;
                println!();
                Ok(())
            }
        })
    })();
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The first of the default action's options (every top-level option but the global
/// ones) given on the command line, by its long name.
fn fit_option_given(matches: &clap::ArgMatches) -> Option<String> {
    Cli::command()
        .get_arguments()
        .filter(|a| !a.is_global_set())
        .find(|a| {
            matches.value_source(a.get_id().as_str())
                == Some(clap::parser::ValueSource::CommandLine)
        })
        .map(|a| a.get_long().unwrap_or(a.get_id().as_str()).to_string())
}

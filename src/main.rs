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
use cli::schema::{SchemaArgs, schema_cmd};
use cli::study::{StudyArgs, study_cmd};

#[derive(Parser, Debug)]
#[command(
    name = "dem-fit",
    version,
    about = "Steinhauser's discrete particle model of brittle ceramics: packings, engine benchmark, quasi-static tests and calibration"
)]
struct Cli {
    /// Worker threads (default: all cores; one per rank under mpirun with several ranks).
    /// Results are identical for any count.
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
    #[command(
        after_help = "Examples:\n  dem-fit fit --material sic                      # the standard fit, card in out/fits/sic.json\n  dem-fit fit --material sic --accuracy quick --out out/quick\n  dem-fit fit --material sic --out fits                   # replace the bundled card\n  dem-fit fit --material al2o3 --model paper --out fits/paper   # Steinhauser's model"
    )]
    Fit(FitArgs),
    /// Run an impact scene (scenes/*.json): DIR/summary.json and the scene's outputs.
    #[command(
        after_help = "Examples:\n  dem-fit impact scenes/eoi-sic.json --out out/eoi-sic\n  dem-fit impact scenes/eoi-sic.json --n 5000 --out out/eoi-small\n  dem-fit impact scenes/debris-al-6.7kms.json --out out/debris\n  dem-fit impact --sweep --out out/sweep\n  dem-fit impact --sweep --scenes scenes/paper/eoi-sic.json --ns 10000 --out out/sweep-paper\n  mpirun -np 2 dem-fit impact scenes/debris-al-6.7kms.json --out out/debris   (build with --features mpi: 2 domains, the same outputs)"
    )]
    Impact(ImpactArgs),
    /// Make a packing: DIR/packing.json, particles.csv, packing.svg, d0-histogram.svg.
    #[command(
        after_help = "Examples:\n  dem-fit pack --n 2500 --out out/pack\n  dem-fit pack --dim 3 --n 4000 --packing bidisperse --out out/pack3"
    )]
    Pack(PackArgs),
    /// Time S dynamic steps of a relaxed bonded packing; prints one JSON line.
    #[command(
        after_help = "Examples:\n  dem-fit bench --dim 2 --n 100000 --steps 500 --threads 1\n  dem-fit bench --dim 2 --n 20000 --steps 200 --repulsion-onset 0.97 --tensile-strain 0.002 --angle-stiffness 0.1\n  dem-fit bench --curve tension --n 2500 --threads 1\n  dem-fit bench --scene scenes/eoi-sic.json"
    )]
    Bench(BenchArgs),
    /// Quasi-static tension or compression test: DIR/curve.csv, summary.json, curve.svg.
    #[command(
        after_help = "Examples:\n  dem-fit curve --test compression --n 2500 --out out/curve\n  dem-fit curve --card fits/sic.json --test tension --realizations 8 --out out/sic-t\n  dem-fit curve --card fits/paper/sic.json --test compression --out out/sic-paper-c"
    )]
    Curve(CurveArgs),
    /// Measured studies: `accuracy` (what accuracy costs in time), `fig4` (the paper's
    /// Fig. 4b), `size` (a card at N, 4 N, 16 N) and `paired` (one knob, the same packings).
    #[command(
        after_help = "Examples:\n  dem-fit study fig4 --out docs\n  dem-fit study accuracy --material sic --out out/levels\n  dem-fit study paired --knob f_tol_rel --values 1e-3,2e-4 --seeds 8 --out out/paired\n  dem-fit study size --card fits/sic.json --ns 800,3200 --seeds 8 --out out/size"
    )]
    Study(StudyArgs),
    /// Chart the reachable region: σt/E and σc/E over Θ, α/β and γ (2D), with the
    /// ceramics' targets marked: DIR/reach.csv, reach.svg.
    #[command(
        after_help = "Examples:\n  dem-fit reach --out out/reach\n  dem-fit reach --packing bidisperse --seeds 4 --out out/reach-bi"
    )]
    Reach(ReachArgs),
    /// Write the JSON Schemas of the material, card and scene files (for editors and
    /// validators)
    #[command(
        after_help = "Examples:\n  dem-fit schema                       # docs/schema/{material,card,scene}.schema.json\n  dem-fit schema --out /tmp/schema"
    )]
    Schema(SchemaArgs),
}

fn main() -> std::process::ExitCode {
    // Under `mpirun`, MPI starts first: ranks other than 0 are silent from here on.
    #[cfg(feature = "mpi")]
    let session = dem_fit::cluster::start();
    let parsed = Cli::command()
        .try_get_matches()
        .and_then(|m| Cli::from_arg_matches(&m).map(|c| (m, c)));
    let (matches, cli) = match parsed {
        Ok(p) => p,
        Err(e) => {
            let _ = e.print();
            return std::process::ExitCode::from(e.exit_code().clamp(0, 255) as u8);
        }
    };
    let ranks = dem_fit::cluster::ranks();
    let result = (|| -> Result<()> {
        let mut builder = rayon::ThreadPoolBuilder::new();
        if let Some(t) = cli.threads {
            if t == 0 {
                bail!("invalid --threads 0: expected at least 1");
            }
            builder = builder.num_threads(t);
        } else if ranks.size > 1 && std::env::var_os("RAYON_NUM_THREADS").is_none() {
            // One thread per rank unless asked: `mpirun -np K` on K cores.
            builder = builder.num_threads(1);
        }
        if ranks.size > 1
            && let Some(name) = match &cli.command {
                Some(Command::Pack(_)) => Some("pack"),
                Some(Command::Bench(_)) => Some("bench"),
                _ => None,
            }
        {
            bail!(
                "`dem-fit {name}` runs on one rank; under mpirun it needs -np 1 (`impact` is split into domains over the ranks; the ensembles of `dem-fit --material`, `curve --realizations`, `reach` and `study` are spread over them)"
            );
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
            (Some(Command::Schema(a)), _) => schema_cmd(a),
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
            // A run stopped by SIGINT or SIGTERM exits as an interrupted process does.
            let interrupted = e.chain().any(|c| {
                matches!(
                    c.downcast_ref::<dem_fit::DemError>(),
                    Some(dem_fit::DemError::Interrupted(_))
                )
            });
            let code = if interrupted { 130 } else { 1 };
            // In a job of several ranks an error ends every rank (MPI_Abort): none is
            // left waiting in a collective for one that stopped.
            #[cfg(feature = "mpi")]
            if let Some(s) = &session
                && ranks.size > 1
            {
                s.fail(&format!("{e:#}"), code);
            }
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(code as u8)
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every subcommand's help ends with examples, and each of them parses.
    #[test]
    fn every_command_has_examples_that_parse() {
        let cmd = Cli::command();
        for sub in cmd.get_subcommands() {
            let help = sub
                .get_after_help()
                .map(|h| h.to_string())
                .unwrap_or_default();
            let examples: Vec<&str> = help
                .lines()
                .map(|l| l.split('#').next().unwrap().trim())
                .filter(|l| l.starts_with("dem-fit "))
                .collect();
            assert!(
                !examples.is_empty(),
                "`dem-fit {} --help` has no example",
                sub.get_name()
            );
            for e in examples {
                let args: Vec<&str> = e.split_whitespace().collect();
                assert_eq!(args[1], sub.get_name(), "{e}");
                if let Err(err) = Cli::try_parse_from(&args) {
                    panic!("{e}: {err}");
                }
            }
        }
    }

    /// The main command writes outside the versioned tree unless told otherwise: a fit
    /// never replaces a bundled card by default.
    #[test]
    fn the_fit_writes_outside_fits_by_default() {
        for args in [
            &["dem-fit", "--material", "sic"][..],
            &["dem-fit", "fit", "--material", "sic"][..],
        ] {
            let cli = Cli::try_parse_from(args).unwrap();
            let out = match &cli.command {
                Some(Command::Fit(a)) => &a.out,
                _ => &cli.fit.out,
            };
            assert_eq!(out, std::path::Path::new("out/fits"), "{args:?}");
        }
    }
}

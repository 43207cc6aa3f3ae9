//! `felis`: the command-line front of Felis. This file is the table of contents: each
//! command's arguments and code live in the wing that owns it, and nothing imports main.
//!
//! - `serve`: the live server (simulation loop, HTTP API, dashboard, Rerun stream)
//! - `headless`: `run`, `record`, `export`, `sweep`, `robustness`, `params`, `diff`
//! - `study`: `report` (the study's experiments and figures) and `accept` (issue 12's checks)
//! - `tuning`: `tune` (CMA-ES over a space file, locally or on Slurm)
//! - `bench`: `bench` (real-time factor, live loop, load, convergence)
//! - `catalog` and `output`: shared by the wings (a set or protocol by name or file, and
//!   what leaves Felis: Rerun, tables, provenance)

mod bench;
mod catalog;
mod headless;
mod output;
mod serve;
mod study;
mod tuning;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use headless::{robustness, run, sets, sweep};
use study::{accept, report};

#[derive(Parser)]
#[command(
    name = "felis",
    version,
    about = "Neuromechanical cat locomotion: Maufroy et al. (2008) leg controller on a rapier2d hind-leg rig"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The live experiment server (HTTP/JSON API) with its default experiment.
    Serve(serve::server::ServeArgs),
    /// One headless run; prints gait figures.
    Run(run::RunCmd),
    /// A headless run recorded to a Rerun `.rrd` file, as fast as the machine allows.
    Record(run::RecordArgs),
    /// One run per Psi value, in parallel on all cores.
    Sweep(sweep::SweepArgs),
    /// Headless real-time factor of a walk with no logging.
    Bench(bench::BenchArgs),
    /// Run the shipped experiments (sweep, fig9, perturb, oscillator) and write the
    /// results, the comparison with the study and cat data, and the figures.
    Report(report::ReportArgs),
    /// Tune free parameters with CMA-ES against the study's results; writes a named set
    /// (an overlay, values sourced `tuned`) and its report. See docs/tuning.md.
    Tune(tuning::tune::TuneArgs),
    /// The robustness scan: pushes on the pelvis at phases of the cycle (both directions,
    /// each impulse) and abrupt Psi steps between every two of --psi-steps; prints the
    /// counts of outcomes (recovered, lost_alternation, stalled, fell) and, with --json,
    /// every case.
    Robustness(robustness::RobustnessArgs),
    /// The acceptance checks of a physiological set (issue 12): bounds, joint-limit share
    /// and forces, speed range and alternation, high Psi, pushes over the cycle, abrupt
    /// Psi steps, the swing of the foot, dt halving, the other leg first. Prints each
    /// measured figure with pass or fail; exit status 1 if any fails.
    Accept(accept::AcceptArgs),
    /// A recording's traces as a table (.parquet or .csv): the columns of `felis run
    /// --trace`, one row per step the recording traced (its --trace-hz).
    Export(run::ExportArgs),
    /// Print a parameter set (resolved) as JSON.
    Params(sets::ParamsArgs),
    /// Markdown table of the values in which set B differs from set A.
    Diff(sets::DiffArgs),
}

/// A user error is one line on stderr (the cause chain joined by `: `), never a
/// backtrace, whatever RUST_BACKTRACE says; exit status 1.
fn main() -> std::process::ExitCode {
    match run(parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("felis: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// The command line, with negative numbers read as values (`--psi -0.1` is then refused
/// by the range check that names the option, not taken for a flag).
fn parse() -> Cmd {
    let mut command = Cli::command();
    let names: Vec<String> = command
        .get_subcommands()
        .map(|c| c.get_name().to_string())
        .collect();
    for name in names {
        command = command.mut_subcommand(name, |c| c.allow_negative_numbers(true));
    }
    let matches = command.get_matches();
    Cli::from_arg_matches(&matches)
        .unwrap_or_else(|e| e.exit())
        .cmd
}

fn run(cmd: Cmd) -> anyhow::Result<()> {
    if !matches!(cmd, Cmd::Serve(_)) {
        // A printing command whose reader went away (`felis params | head`) ends quietly,
        // as Unix tools do, instead of panicking in println!. The server keeps Rust's
        // ignored SIGPIPE: a client that hangs up is an error it handles.
        // SAFETY: set once, before any thread starts.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    match cmd {
        Cmd::Serve(a) => serve::server::main(a),
        Cmd::Run(a) => run::main(a),
        Cmd::Record(a) => run::record(a),
        Cmd::Sweep(a) => sweep::main(a),
        Cmd::Bench(a) => bench::main(a),
        Cmd::Report(a) => report::main(a),
        Cmd::Tune(a) => tuning::tune::main(a),
        Cmd::Robustness(a) => robustness::main(a),
        Cmd::Accept(a) => accept::main(a),
        Cmd::Export(a) => run::export(a),
        Cmd::Params(a) => sets::params(a),
        Cmd::Diff(a) => sets::diff(a),
    }
}

#[cfg(test)]
mod tests {
    /// The files under `dir`, and under its folders (a module split into a folder).
    fn source_files(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
        let mut files = Vec::new();
        for e in std::fs::read_dir(dir).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                files.extend(source_files(&path));
            } else {
                files.push(path);
            }
        }
        files
    }

    /// Every option and argument of every command says what it is (`felis CMD --help`).
    #[test]
    fn every_option_has_help() {
        use clap::CommandFactory;
        fn walk(c: &clap::Command, at: &str, missing: &mut Vec<String>) {
            for a in c.get_arguments() {
                if a.get_help().is_none() && !["help", "version"].contains(&a.get_id().as_str()) {
                    missing.push(format!("{at} --{}", a.get_id()));
                }
            }
            for sub in c.get_subcommands() {
                walk(sub, &format!("{at} {}", sub.get_name()), missing);
            }
        }
        let mut missing = Vec::new();
        walk(&super::Cli::command(), "felis", &mut missing);
        assert!(missing.is_empty(), "no help: {missing:?}");
    }

    /// docs/architecture.md's rules, checked on the sources: the study, the search, the
    /// headless commands, the outputs and the catalog never import the live server, and no
    /// module reaches into this file's command table.
    #[test]
    fn the_wings_keep_their_import_rules() {
        let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
        let mut files = vec![src.join("catalog.rs")];
        for wing in ["study", "tuning", "headless", "output"] {
            files.extend(source_files(&src.join(wing)));
        }
        for wing in ["serve", "study", "tuning", "headless", "output"] {
            for path in source_files(&src.join(wing)) {
                let text = std::fs::read_to_string(&path).unwrap();
                assert!(
                    !text.contains("crate::Cmd") && !text.contains("crate::Cli"),
                    "{} imports main",
                    path.display()
                );
            }
        }
        assert!(files.len() > 10);
        for path in files {
            let text = std::fs::read_to_string(&path).unwrap();
            assert!(
                !text.contains("crate::serve") && !text.contains("super::serve"),
                "{} imports the live server",
                path.display()
            );
        }
    }
}

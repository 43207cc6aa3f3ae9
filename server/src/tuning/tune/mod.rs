//! `felis tune`: automatic parameter tuning with CMA-ES ([`crate::tuning::cmaes`]).
//!
//! A *space file* (`server/tune/space.json`) names the free parameters by their dotted path in a
//! base set, with bounds, and optionally the objective's settings. The search runs in
//! normalised coordinates: each free value is a coordinate in [0, 1] mapped linearly or
//! logarithmically onto [lo, hi]. Candidates are clamped into the box before they are
//! evaluated and pay a penalty on the distance. The objective is a weighted sum of named
//! parts computed from headless runs at several Psi values; it is a pure function of the
//! parameter set, so the search is a function of (space file, seed, budget).
//!
//! The space (`space`), the objective's settings and parts (`objective`) and its
//! evaluation (`evaluation`), the search loop (`search`) with its checkpoint
//! (`checkpoint`), the command's run (`driver`) and its record (`record`).

pub mod checkpoint;
pub mod driver;
pub mod evaluation;
pub mod objective;
pub mod record;
pub mod search;
pub mod space;

pub use space::Space;

use anyhow::{Context, Result};
use driver::{run, Args};
use evaluation::evaluate;

#[derive(clap::Args)]
pub struct TuneArgs {
    /// Search space (free parameters, bounds, objective): an embedded name (`space`,
    /// `space-walk`, `space-physio` and `space-physio2` to `space-physio10`, the cat-leg
    /// searches `space-catleg1` to `space-catleg3`, `space-floor1`, `space-tendons1`: the
    /// files of server/tune/) or a JSON file; default `space-physio2`.
    #[arg(long, value_name = "NAME|FILE")]
    pub space: Option<String>,
    /// Number of candidate evaluations (whole generations; the start and the result are
    /// evaluated once more each).
    #[arg(long, required_unless_present = "evaluate")]
    pub budget: Option<usize>,
    /// The search's random seed: the same space, seed and budget give the same search.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output parameter set, e.g. docs/searches/NAME.json (NAME.report.json and .md beside it,
    /// the checkpoint in NAME.checkpoint.json).
    #[arg(long, required_unless_present = "evaluate")]
    pub out: Option<std::path::PathBuf>,
    /// Instead of searching, print the objective (parts and runs) of this parameter set
    /// as JSON: one candidate's evaluation, a job for an external scheduler.
    #[arg(long, conflicts_with_all = ["budget", "out", "resume"])]
    pub evaluate: Option<String>,
    /// Continue the search from the output's checkpoint.
    #[arg(long)]
    pub resume: bool,
    /// No progress bar; one line per generation on stderr.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    pub executor: super::slurm::ExecutorArgs,
}

/// `felis tune`: one candidate's objective (`--evaluate`), or the search.
pub fn main(a: TuneArgs) -> Result<()> {
    if let Some(set) = &a.evaluate {
        let space = Space::load(a.space.as_deref())?;
        let e = evaluate(&crate::catalog::load_params(set)?, &space.objective)?;
        println!("{}", serde_json::to_string_pretty(&e)?);
        return Ok(());
    }
    run(&Args {
        space: a.space,
        budget: a.budget.context("--budget is required")?,
        seed: a.seed,
        out: a.out.context("--out is required")?,
        resume: a.resume,
        quiet: a.quiet,
        executor: a.executor,
    })
}

//! `felis sweep`: one run per point of a grid over Psi and any parameters, in parallel on
//! this machine's cores or as a job array on a Slurm cluster.

use super::run::{measurable, print_runs, protocol, timed_run, Common, Timed};
use crate::catalog::{load_params, SetArgs};
use crate::tuning::slurm;
use anyhow::{bail, Context, Result};
use clap::Args;
use felis_sim::ParamSet;
use rayon::prelude::*;

#[derive(Args)]
pub struct SweepArgs {
    /// START:END:STEP, inclusive.
    #[arg(long, default_value = "0.05:0.45:0.05")]
    pub psi: String,
    /// Sweep a parameter too, PATH=START:END:STEP (inclusive; repeatable): one run per
    /// point of the grid of every --grid and --psi, each value checked as `--set` is.
    #[arg(long = "grid", value_name = "PATH=START:END:STEP")]
    pub grid: Vec<String>,
    /// One JSON line per finished run on stdout, no progress bar (for batch logs).
    #[arg(long)]
    pub lines: bool,
    #[command(flatten)]
    pub common: Common,
    #[command(flatten)]
    pub executor: slurm::ExecutorArgs,
}

/// The values of `START:END:STEP`, inclusive (`what` names it in errors).
fn parse_steps(s: &str, what: &str) -> Result<Vec<f64>> {
    let parts: Vec<f64> = s
        .split(':')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("{what} `{s}`: expected START:END:STEP"))?;
    let [a, b, step] = parts[..] else {
        bail!("{what} `{s}`: expected START:END:STEP")
    };
    if !(a.is_finite() && b.is_finite() && step > 0.0 && step.is_finite() && b >= a) {
        bail!("{what} `{s}`: need START <= END and STEP > 0");
    }
    let n = ((b - a) / step + 1e-9).floor() as usize;
    if n > 10_000 {
        bail!("{what} `{s}`: more than 10000 values");
    }
    Ok((0..=n)
        .map(|i| ((a + i as f64 * step) * 1e6).round() / 1e6)
        .collect())
}

pub fn parse_range(s: &str) -> Result<Vec<f64>> {
    let v = parse_steps(s, "--psi")?;
    if !v.iter().all(|p| felis_sim::sim::psi_ok(*p)) {
        bail!("--psi `{s}`: Psi must be in [0, 1]");
    }
    Ok(v)
}

/// Every point of the sweep: its Psi and its `--set` overrides (the fixed ones, then one
/// per --grid), each checked before any run starts.
fn grid_points(a: &SweepArgs, base: &ParamSet) -> Result<Vec<(f64, SetArgs)>> {
    let mut points = vec![a.common.set.clone()];
    let known: std::collections::BTreeSet<String> =
        base.leaves().into_iter().map(|(p, _)| p).collect();
    for g in &a.grid {
        let (path, range) = g
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("--grid {g}: expected PATH=START:END:STEP"))?;
        if !known.contains(path.trim().trim_end_matches(".value")) {
            anyhow::bail!("--grid {path}: no such parameter (`felis params` lists them)");
        }
        let values = parse_steps(range, &format!("--grid {path}"))?;
        points = points
            .iter()
            .flat_map(|p| {
                values.iter().map(move |v| {
                    let mut p = p.clone();
                    p.set.push(format!("{path}={v}"));
                    p
                })
            })
            .collect();
    }
    for p in &points {
        p.apply(base.clone())?;
    }
    let psis = parse_range(&a.psi)?;
    Ok(psis
        .iter()
        .flat_map(|&psi| points.iter().map(move |p| (psi, p.clone())))
        .collect())
}

/// `felis sweep`: every point of the grid, in parallel on this machine's cores.
pub fn main(a: SweepArgs) -> Result<()> {
    let base = load_params(&a.common.params)?;
    let points = grid_points(&a, &base)?;
    // Up front, on either executor: the options make a protocol with steps to measure.
    measurable(protocol(&a.common, vec![(0.0, 0.0)], 0.0)?)?;
    if let Some(cluster) = slurm::Slurm::of(&a.executor, std::path::Path::new("felis-slurm"))? {
        return sweep_on_cluster(&cluster, &a, &points);
    }
    let bar = crate::output::simulated_seconds_bar(
        (points.len() as f64 * a.common.duration).floor(),
        a.lines,
    );
    let runs: Vec<Timed> = points
        .par_iter()
        .map(|(psi, set)| {
            let p = protocol(&a.common, vec![(0.0, *psi)], 0.0)?;
            let mut last = 0.0;
            let params = set.apply(base.clone())?;
            let (_, t) = timed_run(params, &set.set, a.common.dt, &p, |sim, _| {
                if sim.time() - last >= 1.0 {
                    last = sim.time();
                    bar.inc(1);
                }
            })?;
            if a.lines {
                println!("{}", serde_json::to_string(&t)?);
            }
            Ok(t)
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    if !a.lines {
        print_runs(&runs, a.common.json)?;
    }
    Ok(())
}

/// `felis sweep --executor slurm`: one `felis run` task per point; each run's JSON is
/// printed as the task wrote it (its provenance names that task's command line).
fn sweep_on_cluster(
    cluster: &slurm::Slurm,
    a: &SweepArgs,
    points: &[(f64, SetArgs)],
) -> Result<()> {
    if !(a.lines || a.common.json) {
        bail!("--executor slurm prints the runs' JSON: give --json or --lines");
    }
    let tasks: Vec<Vec<String>> = points
        .iter()
        .map(|(psi, set)| a.common.run_args(*psi, set))
        .collect();
    // The work is the task list: a folder left by the same sweep resumes.
    let dir = cluster.folder("sweep", &serde_json::to_string(&tasks)?)?;
    let runs = cluster.run(&dir, "sweep", &tasks, |text| {
        let v: serde_json::Value = serde_json::from_str(text)?;
        if !v["steps_simulated"].is_u64() {
            bail!("not a run report");
        }
        Ok(v)
    })?;
    if a.lines {
        for r in &runs {
            println!("{}", serde_json::to_string(r)?);
        }
    } else {
        println!("{}", serde_json::to_string_pretty(&runs)?);
    }
    Ok(())
}

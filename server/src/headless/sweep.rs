//! `felis sweep`: one run per point of a grid over Psi and any parameters, in parallel on
//! this machine's cores or as a job array on a Slurm cluster.

use super::run::{measurable, print_runs, protocol, timed_run, Common, Timed};
use crate::catalog::{load_params, SetArgs};
use crate::output::table::{Column, Data, Table};
use crate::tuning::slurm;
use anyhow::{bail, Context, Result};
use clap::Args;
use felis_sim::ParamSet;
use rayon::prelude::*;
use serde_json::Value;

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
    /// Also write the results table to this file, .csv or .parquet: a row per run with
    /// its Psi, a column per --grid path, and its figures (means and step-to-step SD per
    /// leg), with the sweep's provenance.
    #[arg(long, value_name = "FILE")]
    pub out: Option<std::path::PathBuf>,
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
    if let Some(out) = &a.out {
        if !matches!(
            out.extension().and_then(|e| e.to_str()),
            Some("csv" | "parquet")
        ) {
            bail!(
                "--out {}: a results table is a .csv or a .parquet file",
                out.display()
            );
        }
    }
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
            let mut seconds = crate::output::Seconds::of(&bar);
            let params = set.apply(base.clone())?;
            let (_, t) = timed_run(params, &set.set, a.common.dt, &p, |sim, _| {
                seconds.tick(sim.time())
            })?;
            if a.lines {
                println!("{}", serde_json::to_string(&with_grid(&t, set, &a.grid)?)?);
            }
            Ok(t)
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let results: Vec<Value> = runs
        .iter()
        .zip(&points)
        .map(|(t, (_, set))| with_grid(t, set, &a.grid))
        .collect::<Result<_>>()?;
    if !a.lines {
        if a.common.json {
            println!("{}", serde_json::to_string_pretty(&results)?);
        } else {
            print_runs(&runs, false)?;
        }
    }
    write_results(&a, &results)
}

/// The `--grid` paths, as the runs' `grid` objects and the table's columns name them.
fn grid_paths(grid: &[String]) -> Vec<&str> {
    grid.iter()
        .filter_map(|g| g.split_once('=').map(|(p, _)| p.trim()))
        .collect()
}

/// A run's JSON with its grid values (see [`add_grid`]).
fn with_grid(t: &Timed, set: &SetArgs, grid: &[String]) -> Result<Value> {
    let mut v = serde_json::to_value(t)?;
    add_grid(&mut v, set, grid);
    Ok(v)
}

/// `"grid": {PATH: value}` in a run's JSON, read from its point's overrides: the last of
/// them, one per --grid (`grid_points`).
fn add_grid(v: &mut Value, set: &SetArgs, grid: &[String]) {
    if grid.is_empty() {
        return;
    }
    let values = &set.set[set.set.len() - grid.len()..];
    let g: serde_json::Map<String, Value> = grid_paths(grid)
        .into_iter()
        .zip(values)
        .map(|(path, s)| {
            let x = s.rsplit_once('=').and_then(|(_, x)| x.parse::<f64>().ok());
            (path.to_string(), x.map_or(Value::Null, Value::from))
        })
        .collect();
    v["grid"] = Value::Object(g);
}

/// `--out`: the results table of the runs (JSON as `felis run --json` prints it, with
/// `grid`), one row each.
fn write_results(a: &SweepArgs, runs: &[Value]) -> Result<()> {
    let Some(path) = &a.out else {
        return Ok(());
    };
    let mut table = results_table(runs, &grid_paths(&a.grid));
    let provenance = serde_json::json!({
        "felis": crate::output::provenance::VERSION,
        "git_revision": crate::output::provenance::GIT_REVISION,
        "params": runs.first().map(|r| r["provenance"]["params"].clone()),
        "params_hash": runs.first().map(|r| r["provenance"]["params_hash"].clone()),
        "set": a.common.set.set,
        "grid": a.grid,
        "command_line": std::env::args().collect::<Vec<_>>(),
    });
    table.metadata = vec![("felis_provenance".into(), provenance.to_string())];
    table.write(path)?;
    eprintln!("felis: wrote {} runs to {}", table.rows(), path.display());
    Ok(())
}

/// The leg figures of the results table: each a mean column and an SD column.
const LEG_FIGURES: [(&str, &str); 9] = [
    ("stance_s", "s"),
    ("swing_s", "s"),
    ("period_s", "s"),
    ("duty", ""),
    ("aep_m", "m"),
    ("pep_m", "m"),
    ("support_length_m", "m"),
    ("lift_delay_s", "s"),
    ("clearance_m", "m"),
];

/// One row per run: Psi, the grid values, speed, lag, fall, and per leg its steps and
/// each figure's mean and SD (NaN where the run has none: no steps, or fewer than two).
fn results_table(runs: &[Value], grid: &[&str]) -> Table {
    let num = |v: &Value| v.as_f64().unwrap_or(f64::NAN);
    let f64s = |name: String, unit, f: &dyn Fn(&Value) -> f64| Column {
        name,
        unit,
        data: Data::F64(runs.iter().map(f).collect()),
    };
    let mut columns = vec![f64s("psi".into(), "", &|r| num(&r["psi"]))];
    for path in grid {
        columns.push(f64s(path.to_string(), "", &|r| num(&r["grid"][path])));
    }
    columns.push(f64s("speed_m_s".into(), "m/s", &|r| num(&r["speed_m_s"])));
    columns.push(f64s("phase_lag".into(), "", &|r| num(&r["phase_lag"])));
    columns.push(Column {
        name: "fallen".into(),
        unit: "",
        data: Data::Bool(
            runs.iter()
                .map(|r| r["fallen"].as_bool().unwrap_or(false))
                .collect(),
        ),
    });
    columns.push(f64s("fall_time_s".into(), "s", &|r| num(&r["fall_time_s"])));
    for leg in felis_sim::LEGS {
        columns.push(Column {
            name: format!("{leg}/steps"),
            unit: "",
            data: Data::U64(
                runs.iter()
                    .map(|r| r["legs"][leg]["steps"].as_u64().unwrap_or(0))
                    .collect(),
            ),
        });
        for (fig, unit) in LEG_FIGURES {
            columns.push(f64s(format!("{leg}/{fig}"), unit, &|r| {
                num(&r["legs"][leg][fig])
            }));
            columns.push(f64s(format!("{leg}/{fig}_sd"), unit, &|r| {
                num(&r["legs"][leg]["sd"][fig])
            }));
        }
    }
    Table {
        columns,
        metadata: Vec::new(),
    }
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
    let runs: Vec<Value> = runs
        .into_iter()
        .zip(points)
        .map(|(mut v, (_, set))| {
            add_grid(&mut v, set, &a.grid);
            v
        })
        .collect();
    if a.lines {
        for r in &runs {
            println!("{}", serde_json::to_string(r)?);
        }
    } else {
        println!("{}", serde_json::to_string_pretty(&runs)?);
    }
    write_results(a, &runs)
}

//! `felis bench --live` and `--load`: the live loop's pacing, latency and logging cost,
//! and the server under concurrent clients; `--convergence`: the integration study;
//! `--instructions`: the deterministic cost of a simulated second (callgrind). Figures for
//! the README, measured in release.
//!
//! This file: the command's arguments and its dispatch; each benchmark is a child.

mod callgrind;
mod convergence;
mod headless;
mod instructions;
mod live_loop;
mod load;
mod loopback;

use anyhow::Result;
use clap::{ArgGroup, Args};
use convergence::{convergence, convergence_table, Setting};
use headless::headless;
use instructions::{instructions, instructions_table, Window};
use live_loop::live;
use load::load;

#[derive(Args)]
#[command(group(ArgGroup::new("tabular").args(["convergence", "instructions"])))]
pub struct BenchArgs {
    /// Benchmark the live loop instead: pacing at rate 1 with Rerun streaming and
    /// recording on (for --duration wall seconds), rate-max throughput with and without
    /// logging, and command latency.
    #[arg(long)]
    pub live: bool,
    /// Benchmark the server under load instead, for --duration wall seconds at rate 1: 50
    /// clients polling /api/state and 4 changing Psi and pushing, each at 10 Hz; 10 stream
    /// clients (2 reading slowly, 1 never); a recording and the Rerun stream (the Rerun CLI
    /// connected if on the PATH): pacing, latency, memory.
    #[arg(long, conflicts_with = "live")]
    pub load: bool,
    /// With --load: 5 pollers, 1 writer and 3 stream clients (1 slow, 1 never reading)
    /// instead, as CI runs it beside its other tests.
    #[arg(long, requires = "load")]
    pub light: bool,
    /// With --load: fail (exit status 1, after the figures) if the p99 latency of state
    /// reads or of commands exceeds this (ms).
    #[arg(long, requires = "load")]
    pub max_p99_ms: Option<f64>,
    /// With --load: fail if the pacing at rate 1 is off by more than this (percent, either
    /// sign), or the walk fell.
    #[arg(long, requires = "load")]
    pub max_pacing_percent: Option<f64>,
    /// The convergence study instead: the gait figures at dt 0.25 / 0.5 / 1 ms by 1 / 2 /
    /// 4 solver substeps against a reference run (dt 0.125 ms, 8 substeps), at Psi 0.05,
    /// 0.25 and 0.45 (--duration s each, in parallel); prints JSON, or the Markdown table
    /// with --table.
    #[arg(long, conflicts_with_all = ["live", "load"])]
    pub convergence: bool,
    /// With --convergence: the tolerance on every figure (fraction).
    #[arg(long, default_value_t = 0.01, requires = "convergence")]
    pub tolerance: f64,
    /// With --convergence: the reference setting, DT_MS:SUBSTEPS.
    #[arg(long, default_value = "0.125:8", requires = "convergence")]
    pub reference: Setting,
    /// Instructions per simulated second instead (callgrind; needs valgrind on the PATH,
    /// an error if it is missing): `felis run` of the set at --psi under callgrind for the
    /// --window's two durations, the difference per simulated second (start-up cancels),
    /// split into physics (rapier), networks (the leg controllers), muscles and other;
    /// JSON, or a Markdown table row with --table. Deterministic for a given binary.
    #[arg(long, conflicts_with_all = ["live", "load", "convergence", "duration", "repeats"])]
    pub instructions: bool,
    /// With --instructions: the two run durations, T1:T2 (s); the figure is the cost of
    /// the simulated seconds between them. A set that falls needs a window before its fall.
    #[arg(long, default_value = "1:3", requires = "instructions")]
    pub window: Window,
    /// With --convergence or --instructions: print the Markdown table instead of JSON.
    #[arg(long, requires = "tabular")]
    pub table: bool,
    /// With --convergence: this many more reference runs, each with the first step 10 ms
    /// later, for the figures' sensitivity to the start alone.
    #[arg(long, default_value_t = 2, requires = "convergence")]
    pub spread: usize,
    /// The descending drive Psi of the measured runs.
    #[arg(long, default_value_t = 0.25)]
    pub psi: f64,
    /// Simulated seconds per measured run (--live, --load: wall seconds).
    #[arg(long, default_value_t = 30.0)]
    pub duration: f64,
    /// Runs per measurement; the median is reported.
    #[arg(long, default_value_t = 3)]
    pub repeats: usize,
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET, help = crate::catalog::PARAMS_HELP)]
    pub params: String,
}

/// `felis bench`: the headless real-time factor, or the live loop, the server under
/// load, the convergence study or the instructions per simulated second.
pub fn main(a: BenchArgs) -> Result<()> {
    let params = crate::catalog::load_params(&a.params)?;
    if a.instructions {
        let v = instructions(&a.params, &params, a.psi, a.window)?;
        if a.table {
            print!("{}", instructions_table(std::slice::from_ref(&v)));
        } else {
            println!("{}", serde_json::to_string_pretty(&v)?);
        }
        return Ok(());
    }
    if a.live {
        return live(&params, a.psi, a.duration);
    }
    if a.load {
        let shape = if a.light {
            load::Shape::LIGHT
        } else {
            load::Shape::FULL
        };
        let limits = load::Thresholds {
            p99_ms: a.max_p99_ms,
            pacing_percent: a.max_pacing_percent,
        };
        return load(&params, a.psi, a.duration, shape, limits);
    }
    if a.convergence {
        let psis = [0.05, 0.25, 0.45];
        let v = convergence(
            &params,
            a.reference,
            &psis,
            a.duration,
            a.tolerance,
            a.spread,
        )?;
        if a.table {
            print!("{}", convergence_table(&v));
        } else {
            println!("{}", serde_json::to_string_pretty(&v)?);
        }
        return Ok(());
    }
    println!("{}", headless(&params, a.psi, a.duration, a.repeats)?);
    Ok(())
}

//! `felis`: the command-line front of Felis: the live server, headless runs, sweeps and
//! benchmarks.

// The wings: each a folder with its own modules; main parses the command line and
// dispatches, and nothing imports it.
mod bench;
mod catalog;
mod output;
mod serve;
mod study;
mod tuning;

use output::{provenance, rerun_log, table};
use serve::{api, live};
use study::{accept, report};
use tuning::{slurm, tune};

use anyhow::{bail, Context, Result};
use catalog::{experiment_params, load_params};
use clap::{Args, Parser, Subcommand};
use felis_sim::experiment::{self, Protocol, Report};
use felis_sim::{Leg, ParamSet};
use provenance::Provenance;
use rayon::prelude::*;
use serde::Serialize;
use serde_json::json;
use std::time::Instant;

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
    Serve(ServeArgs),
    /// One headless run; prints gait figures.
    Run(RunCmd),
    /// A headless run recorded to a Rerun `.rrd` file, as fast as the machine allows.
    Record(RecordArgs),
    /// One run per Psi value, in parallel on all cores.
    Sweep(SweepArgs),
    /// Headless real-time factor of a walk with no logging.
    Bench(BenchArgs),
    /// Run the shipped experiments (sweep, fig9, perturb, oscillator) and write the
    /// results, the comparison with the study and cat data, and the figures.
    Report {
        /// Output folder.
        #[arg(long, default_value = "docs/results")]
        out: std::path::PathBuf,
        /// Parameter set (name or file) for the experiments that use the default set
        /// (sweep, fig9, perturb); the oscillator experiment keeps its own.
        #[arg(long)]
        params: Option<String>,
        /// Overrides of that set (as `felis run --set`).
        #[command(flatten)]
        set: SetArgs,
    },
    /// Tune free parameters with CMA-ES against the study's results; writes a named set
    /// (an overlay, values sourced `tuned`) and its report. See README, "Tuning".
    Tune(TuneArgs),
    /// The robustness scan: pushes on the pelvis at phases of the cycle (both directions,
    /// each impulse) and abrupt Psi steps between every two of --psi-steps; prints the
    /// counts of outcomes (recovered, lost_alternation, stalled, fell) and, with --json,
    /// every case.
    Robustness(RobustnessArgs),
    /// The acceptance checks of a physiological set (issue 12): bounds, joint-limit share
    /// and forces, speed range and alternation, high Psi, pushes over the cycle, abrupt
    /// Psi steps, the swing of the foot, dt halving, the other leg first. Prints each
    /// measured figure with pass or fail; exit status 1 if any fails.
    Accept {
        #[arg(long, default_value = felis_sim::params::DEFAULT_SET)]
        params: String,
        #[arg(long)]
        json: bool,
    },
    /// A recording's traces as a table (.parquet or .csv): the columns of `felis run
    /// --trace`, one row per step the recording traced (its --trace-hz).
    Export {
        /// The `.rrd` recording (from `felis record`, `felis serve --record` or the API).
        recording: std::path::PathBuf,
        #[arg(long)]
        out: std::path::PathBuf,
    },
    /// Print a parameter set (resolved) as JSON.
    Params {
        #[arg(long, default_value = felis_sim::params::DEFAULT_SET)]
        params: String,
        /// Instead, check the set (a name or a file) against the physiological bounds
        /// (sim/params/bounds.json): list every value outside its range; exit status 1 if any.
        #[arg(long, value_name = "NAME|FILE", conflicts_with = "params")]
        check: Option<String>,
    },
    /// Markdown table of the values in which set B differs from set A.
    Diff {
        #[arg(default_value = "spec")]
        a: String,
        #[arg(default_value = felis_sim::params::DEFAULT_SET)]
        b: String,
    },
}

/// A leg on the command line, by the sim's own names (`left`, `right`).
fn leg_arg() -> impl clap::builder::TypedValueParser<Value = Leg> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(felis_sim::body::LEGS)
        .map(|s| Leg::parse(&s).expect("a leg the sim names"))
}

#[derive(Args, Clone)]
struct Common {
    /// Parameter set: an embedded name (spec, tuned, oscillator) or a JSON file.
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET)]
    params: String,
    /// Time step (s); default: the parameter set's.
    #[arg(long)]
    dt: Option<f64>,
    /// Simulated duration (s).
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    /// Gait figures are means over steps after this time (s).
    #[arg(long, default_value_t = experiment::DEFAULT_WARMUP_S)]
    warmup: f64,
    /// Which leg's first step is evoked.
    #[arg(long, value_parser = leg_arg(), default_value = "left")]
    first_leg: Leg,
    /// When the first step is evoked (s).
    #[arg(long, default_value_t = experiment::DEFAULT_FIRST_STEP_AT)]
    first_step_at: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    set: SetArgs,
}

impl Common {
    /// The `felis run` arguments of one run at `psi` with the overrides `set` (which
    /// include this command's own `--set`): the same run as a sweep point.
    fn run_args(&self, psi: f64, set: &SetArgs) -> Vec<String> {
        let mut v: Vec<String> = [
            "run",
            "--params",
            &self.params,
            "--psi",
            &psi.to_string(),
            "--duration",
            &self.duration.to_string(),
            "--warmup",
            &self.warmup.to_string(),
            "--first-leg",
            self.first_leg.name(),
            "--first-step-at",
            &self.first_step_at.to_string(),
            "--json",
        ]
        .map(String::from)
        .to_vec();
        if let Some(dt) = self.dt {
            v.extend(["--dt".into(), dt.to_string()]);
        }
        for s in &set.set {
            v.extend(["--set".into(), s.clone()]);
        }
        v
    }
}

/// Parameter overrides from the command line.
#[derive(Args, Clone, Default)]
struct SetArgs {
    /// Override one value of the parameter set, PATH=VALUE (the dotted paths `felis params`
    /// shows, without `.value`; repeatable). The value keeps its source; its `ref` says it
    /// was set here. The set is checked as a file would be.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    set: Vec<String>,
}

impl SetArgs {
    /// `params` with the overrides.
    fn apply(&self, params: ParamSet) -> Result<ParamSet> {
        if self.set.is_empty() {
            return Ok(params);
        }
        let leaves: std::collections::BTreeMap<String, felis_sim::params::P> =
            params.leaves().into_iter().collect();
        let mut values = Vec::new();
        for s in &self.set {
            let (path, value) = s
                .split_once('=')
                .ok_or_else(|| anyhow::anyhow!("--set {s}: expected PATH=VALUE"))?;
            let path = path.trim().trim_end_matches(".value");
            let old = leaves.get(path).ok_or_else(|| {
                anyhow::anyhow!("--set {path}: no such parameter (`felis params` lists them)")
            })?;
            let value: f64 = value
                .trim()
                .parse()
                .map_err(|_| anyhow::anyhow!("--set {path}: `{value}` is not a number"))?;
            let mut p = old.clone();
            p.reference = Some(format!("--set on the command line (was {})", old.value));
            p.value = value;
            values.push((path.to_string(), p));
        }
        // Named for what it is: not the set it was made from.
        let name = format!("{}+set", params.name);
        let mut set = params.with_values(&values).map_err(|e| {
            anyhow::anyhow!("--set {}: {}", e.path.trim_end_matches(".value"), e.message)
        })?;
        set.name = name;
        Ok(set)
    }
}

#[derive(Args)]
struct RunArgs {
    /// An experiment protocol: an embedded name (fig9, sweep, perturb, oscillator) or a
    /// JSON file (see experiments/README.md). It sets Psi, duration, warm-up, first leg,
    /// perturbations and parameter set, so those options cannot be given with it.
    #[arg(long, conflicts_with_all = ["psi", "psi_schedule", "psi_ramp", "params", "dt", "duration", "warmup", "first_leg", "first_step_at"])]
    experiment: Option<String>,
    /// Constant descending drive Psi in [0, 1].
    #[arg(long, conflicts_with = "psi_schedule")]
    psi: Option<f64>,
    /// Psi changes within the run: "0:0.1,10:0.4,20:0.1" (time s : Psi).
    #[arg(long)]
    psi_schedule: Option<String>,
    /// With --psi-schedule: each change ramps linearly over this time (s); 0 = steps.
    #[arg(long, default_value_t = 0.0)]
    psi_ramp: f64,
    #[command(flatten)]
    common: Common,
}

#[derive(Args)]
struct RunCmd {
    #[command(flatten)]
    run: RunArgs,
    #[command(flatten)]
    tables: TableArgs,
}

/// The run's data as tables (README, "Traces as tables").
#[derive(Args)]
struct TableArgs {
    /// Write the run's time series to this file, .csv or .parquet: time, step, Psi, the
    /// support, and per leg the synergies, NPG phase, muscles, joints, ground force, toe.
    #[arg(long)]
    trace: Option<std::path::PathBuf>,
    /// Rows of --trace per simulated second.
    #[arg(long, default_value_t = 1000.0)]
    trace_hz: f64,
    /// With --trace: every neuron's output too.
    #[arg(long)]
    trace_neurons: bool,
    /// Write the run's steps to this file, .csv or .parquet: one row per step and leg.
    #[arg(long)]
    steps: Option<std::path::PathBuf>,
}

#[derive(Args)]
struct RecordArgs {
    #[command(flatten)]
    run: RunArgs,
    /// Output file.
    #[arg(long, default_value = "recordings/walk.rrd")]
    out: std::path::PathBuf,
    #[command(flatten)]
    tracing: rerun_log::Tracing,
}

#[derive(Args)]
struct ServeArgs {
    /// Address to listen on.
    #[arg(long, default_value = "127.0.0.1:8080")]
    bind: String,
    #[arg(long, default_value_t = 0.25)]
    psi: f64,
    /// Parameter set: an embedded name or a JSON file.
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET)]
    params: String,
    #[command(flatten)]
    set: SetArgs,
    /// Simulated seconds per wall second, or `max`.
    #[arg(long, default_value = "1")]
    rate: String,
    /// Do not evoke the first step (POST /api/first-step does it).
    #[arg(long)]
    no_auto_start: bool,
    /// Record from the start to this `.rrd` file (in the recordings folder).
    #[arg(long)]
    record: Option<String>,
    #[command(flatten)]
    rerun: rerun_log::LiveArgs,
    /// Folder of the recordings made through the API.
    #[arg(long, default_value = "recordings")]
    recordings_dir: std::path::PathBuf,
    #[command(flatten)]
    tracing: rerun_log::Tracing,
    /// Bearer token for mutating requests and the stream (at least 16 characters).
    /// Required to bind to an address other than loopback.
    #[arg(long, env = "FELIS_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// A recording does not start with less free space (MB) in the recordings folder.
    #[arg(long, default_value_t = live::DEFAULT_MIN_FREE_BYTES >> 20)]
    min_free_mb: u64,
}

/// The bind rule: loopback is open to this machine's users only; any other address
/// needs a token (of at least 16 characters).
fn check_access(bind: &str, token: Option<&str>) -> Result<()> {
    use std::net::ToSocketAddrs;
    if let Some(t) = token {
        if t.len() < 16 {
            bail!("--token / FELIS_TOKEN must be at least 16 characters");
        }
        return Ok(());
    }
    let addrs: Vec<_> = bind
        .to_socket_addrs()
        .with_context(|| format!("--bind {bind}: not an address"))?
        .collect();
    if let Some(a) = addrs.iter().find(|a| !a.ip().is_loopback()) {
        bail!("--bind {bind} ({a}) is not loopback: give --token (or FELIS_TOKEN) so that only token holders can drive the simulation");
    }
    Ok(())
}

#[derive(Args)]
struct SweepArgs {
    /// START:END:STEP, inclusive.
    #[arg(long, default_value = "0.05:0.45:0.05")]
    psi: String,
    /// Sweep a parameter too, PATH=START:END:STEP (inclusive; repeatable): one run per
    /// point of the grid of every --grid and --psi, each value checked as `--set` is.
    #[arg(long = "grid", value_name = "PATH=START:END:STEP")]
    grid: Vec<String>,
    /// One JSON line per finished run on stdout, no progress bar (for batch logs).
    #[arg(long)]
    lines: bool,
    #[command(flatten)]
    common: Common,
    #[command(flatten)]
    executor: slurm::ExecutorArgs,
}

#[derive(Args)]
struct TuneArgs {
    /// Search space file (free parameters, bounds, objective); default: the shipped
    /// tune/space.json (embedded).
    #[arg(long)]
    space: Option<std::path::PathBuf>,
    /// Number of candidate evaluations (whole generations; the start and the result are
    /// evaluated once more each).
    #[arg(long, required_unless_present = "evaluate")]
    budget: Option<usize>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output parameter set, e.g. params/NAME.json (NAME.report.json and .md beside it,
    /// the checkpoint in NAME.checkpoint.json).
    #[arg(long, required_unless_present = "evaluate")]
    out: Option<std::path::PathBuf>,
    /// Instead of searching, print the objective (parts and runs) of this parameter set
    /// as JSON: one candidate's evaluation, a job for an external scheduler.
    #[arg(long, conflicts_with_all = ["budget", "out", "resume"])]
    evaluate: Option<String>,
    /// Continue the search from the output's checkpoint.
    #[arg(long)]
    resume: bool,
    /// No progress bar; one line per generation on stderr.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    executor: slurm::ExecutorArgs,
}

#[derive(Args)]
struct RobustnessArgs {
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET)]
    params: String,
    /// Psi values of the push scan (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "0.1,0.3,0.45")]
    psi: Vec<f64>,
    /// Pushes per cycle, evenly spread.
    #[arg(long, default_value_t = 12)]
    phases: usize,
    /// Impulses (N s, horizontal on the pelvis), each forward and backward.
    #[arg(long, value_delimiter = ',', default_value = "0.5,1.0")]
    impulses: Vec<f64>,
    /// Psi values between which to step abruptly, both directions (5 s each side).
    #[arg(long, value_delimiter = ',', default_value = "0.05,0.25,0.45")]
    psi_steps: Vec<f64>,
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct BenchArgs {
    /// Benchmark the live loop instead: pacing at rate 1 with Rerun streaming and
    /// recording on (for --duration wall seconds), rate-max throughput with and without
    /// logging, and command latency.
    #[arg(long)]
    live: bool,
    /// Benchmark the server under load instead, for --duration wall seconds at rate 1: 50
    /// clients polling /api/state and 4 changing Psi and pushing, each at 10 Hz; 10 stream
    /// clients (2 reading slowly, 1 never); a recording and the Rerun stream (the Rerun CLI
    /// connected if on the PATH): pacing, latency, memory.
    #[arg(long, conflicts_with = "live")]
    load: bool,
    /// The convergence study instead: the gait figures at dt 0.25 / 0.5 / 1 ms by 1 / 2 /
    /// 4 solver substeps against a reference run (dt 0.125 ms, 8 substeps), at Psi 0.05,
    /// 0.25 and 0.45 (--duration s each, in parallel); prints JSON, or the Markdown table
    /// with --table.
    #[arg(long, conflicts_with_all = ["live", "load"])]
    convergence: bool,
    /// With --convergence: the tolerance on every figure (fraction).
    #[arg(long, default_value_t = 0.01, requires = "convergence")]
    tolerance: f64,
    /// With --convergence: the reference setting, DT_MS:SUBSTEPS.
    #[arg(long, default_value = "0.125:8", requires = "convergence")]
    reference: bench::Setting,
    /// With --convergence: print the Markdown table instead of JSON.
    #[arg(long, requires = "convergence")]
    table: bool,
    #[arg(long, default_value_t = 0.25)]
    psi: f64,
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    #[arg(long, default_value_t = 3)]
    repeats: usize,
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET)]
    params: String,
}

/// A run report with the wall-clock figures the pure library cannot know.
#[derive(Serialize)]
struct Timed {
    #[serde(flatten)]
    report: Report,
    wall_s: f64,
    realtime_factor: f64,
    provenance: Provenance,
}

fn protocol(common: &Common, schedule: Vec<(f64, f64)>) -> Result<Protocol> {
    if !(common.duration.is_finite() && common.duration > 0.0) {
        bail!("--duration must be > 0");
    }
    if !(common.warmup.is_finite() && common.warmup >= 0.0) {
        bail!("--warmup must be >= 0");
    }
    if !(common.first_step_at.is_finite() && common.first_step_at >= 0.0) {
        bail!("--first-step-at must be >= 0");
    }
    Ok(Protocol {
        psi_schedule: schedule,
        psi_ramp_s: 0.0,
        duration_s: common.duration,
        warmup_s: common.warmup,
        first_leg: common.first_leg,
        first_step_at_s: Some(common.first_step_at),
        perturbations: Vec::new(),
        inputs: Vec::new(),
    })
}

/// The protocol of `felis run` / `felis record`: constant Psi or a schedule.
fn run_protocol(a: &RunArgs) -> Result<Protocol> {
    let schedule = match (&a.psi_schedule, a.psi) {
        (Some(s), _) => {
            Protocol::parse_schedule(s).map_err(|e| anyhow::anyhow!("--psi-schedule: {e}"))?
        }
        (None, p) => {
            let psi = p.unwrap_or(0.25);
            if !felis_sim::sim::psi_ok(psi) {
                bail!("--psi must be in [0, 1]");
            }
            vec![(0.0, psi)]
        }
    };
    if !(a.psi_ramp.is_finite() && a.psi_ramp >= 0.0) {
        bail!("--psi-ramp must be >= 0");
    }
    Ok(Protocol {
        psi_ramp_s: a.psi_ramp,
        ..protocol(&a.common, schedule)?
    })
}

/// `felis run --experiment`: every run of the protocol file, in parallel.
fn run_experiment(name: &str, json: bool, set: &SetArgs) -> Result<()> {
    let mut e = report::load(name)?;
    if !set.set.is_empty() {
        let params = set.apply(experiment_params(&e.params)?)?;
        e.params = experiment::ParamsSource::Inline(Box::new(params));
    }
    let runs = report::run_all(&report::jobs(&e)?, false)?;
    let reports: Vec<&Report> = runs.iter().map(|r| &r.report).collect();
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({"experiment": &e, "runs": reports}))?
        );
    } else {
        println!("{} (version {}): {}", e.name, e.version, e.description);
        print_reports(&reports, None);
    }
    Ok(())
}

/// The one run the arguments describe: its set, protocol and time step (an experiment
/// must hold a single run).
fn single_run(a: &RunArgs) -> Result<(ParamSet, Protocol, Option<f64>)> {
    let (params, p, dt) = match &a.experiment {
        Some(name) => {
            let e = report::load(name)?;
            let mut runs = e.runs();
            if runs.len() != 1 {
                bail!(
                    "{name} is a sweep of {} runs: give one with --psi",
                    runs.len()
                );
            }
            (experiment_params(&e.params)?, runs.remove(0), e.dt_s)
        }
        None => (
            load_params(&a.common.params)?,
            run_protocol(a)?,
            a.common.dt,
        ),
    };
    Ok((a.common.set.apply(params)?, p, dt))
}

/// `felis run --trace/--steps`: one run, its tables written beside the usual output.
fn run_with_tables(a: &RunArgs, out: &TableArgs) -> Result<()> {
    if !(out.trace_hz.is_finite() && out.trace_hz > 0.0 && out.trace_hz <= 1e5) {
        bail!("--trace-hz must be in (0, 100000]");
    }
    let (params, p, dt) = single_run(a)?;
    let mut trace: Option<table::Trace> = None;
    let (sim, t) = timed_run(params, &a.common.set.set, dt, &p, |sim, _| {
        if out.trace.is_some() {
            trace
                .get_or_insert_with(|| table::Trace::new(sim, out.trace_hz, out.trace_neurons))
                .sample(sim)
        }
    })?;
    let meta = [(
        "felis_provenance".to_string(),
        serde_json::to_string(&t.provenance)?,
    )];
    if let (Some(path), Some(trace)) = (&out.trace, trace) {
        let mut table = trace.into_table();
        table.metadata = meta.to_vec();
        table.write(path)?;
        eprintln!(
            "felis: wrote {} rows of {} columns to {}",
            table.rows(),
            table.columns.len(),
            path.display()
        );
    }
    if let Some(path) = &out.steps {
        let mut table = table::steps(&sim);
        table.metadata = meta.to_vec();
        table.write(path)?;
        eprintln!("felis: wrote {} steps to {}", table.rows(), path.display());
    }
    print_run(t, a.common.json)
}

/// One run: its JSON object, or the table.
fn print_run(t: Timed, json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(&t)?);
    } else {
        print_table(&[t]);
    }
    Ok(())
}

/// Several runs: a JSON array, or the table.
fn print_runs(runs: &[Timed], json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(runs)?);
    } else {
        print_table(runs);
    }
    Ok(())
}

fn record(a: RecordArgs) -> Result<()> {
    let (params, p, dt) = single_run(&a.run)?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    // Same inputs, same recording id: two identical runs give identical files.
    let id = format!("felis-{}-{p:?}-{dt:?}", params.name);
    let rec = rerun_log::file_stream(&a.out, &id, None)
        .with_context(|| format!("opening {}", a.out.display()))?;
    let neurons = felis_sim::sim::neuron_names(&params).map_err(|e| anyhow::anyhow!("{e}"))?;
    // Named by its inputs, not by its file: the same inputs give the same recording.
    let what = a.run.experiment.clone().unwrap_or_else(|| {
        let psi: Vec<String> = p.psi_schedule.iter().map(|(_, v)| v.to_string()).collect();
        format!("Psi {}", psi.join(" -> "))
    });
    let about = rerun_log::About {
        name: format!("felis record: {what}, {} s, {}", p.duration_s, params.name),
        experiment: Some(json!({"experiment": a.run.experiment, "dt_s": dt, "protocol": p})),
    };
    let mut logger = rerun_log::Logger::new(rec, &params, &neurons, a.tracing, &about)?;
    let (_, t) = timed_run(params, &a.run.common.set.set, dt, &p, |sim, events| {
        logger.log(sim, events)
    })?;
    logger.flush();
    drop(logger);
    eprintln!(
        "felis: recorded {:.1} s of simulation to {} in {:.1} s ({:.1}x real time)",
        t.report.steps_simulated as f64 * t.report.dt_s,
        a.out.display(),
        t.wall_s,
        t.realtime_factor
    );
    if a.run.common.json {
        println!("{}", serde_json::to_string_pretty(&t)?);
    }
    Ok(())
}

fn timed_run(
    params: ParamSet,
    set: &[String],
    dt: Option<f64>,
    p: &Protocol,
    progress: impl FnMut(&felis_sim::Simulation, &[felis_sim::Event]),
) -> Result<(felis_sim::Simulation, Timed)> {
    let provenance = Provenance::of(&params, set);
    let start = Instant::now();
    let (sim, report) =
        experiment::run(params, dt, p, progress).map_err(|e| anyhow::anyhow!("{e}"))?;
    let wall_s = start.elapsed().as_secs_f64();
    let sim_s = report.steps_simulated as f64 * report.dt_s;
    Ok((
        sim,
        Timed {
            realtime_factor: sim_s / wall_s.max(1e-9),
            wall_s,
            report,
            provenance,
        },
    ))
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("-".into(), |x| format!("{x:.digits$}"))
}

fn print_table(runs: &[Timed]) {
    let rows: Vec<(&Report, Option<f64>)> = runs
        .iter()
        .map(|t| (&t.report, Some(t.realtime_factor)))
        .collect();
    print_rows(&rows);
    // Which overrides each row ran with, when they differ.
    if runs
        .iter()
        .any(|t| t.provenance.set != runs[0].provenance.set)
    {
        for (i, t) in runs.iter().enumerate() {
            let set = t.provenance.set.join(" ");
            println!("  row {}: psi {:.2}, --set {set}", i + 1, t.report.psi);
        }
    }
}

fn print_reports(reports: &[&Report], rtf: Option<f64>) {
    let rows: Vec<(&Report, Option<f64>)> = reports.iter().map(|r| (*r, rtf)).collect();
    print_rows(&rows);
}

/// The gait table: one row per run (RTF: real-time factor, when measured).
fn print_rows(runs: &[(&Report, Option<f64>)]) {
    println!(
        "{:>5} {:>7} {:>6} {:>5} | {:>4} {:>7} {:>7} {:>7} {:>5} {:>7} {:>7} | {:>4} {:>7} {:>7} {:>5} {:>7} {:>7} | {:>6}",
        "psi", "speed", "lag", "fall", "nL", "stanceL", "swingL", "periodL", "dutyL", "AEP_L", "PEP_L", "nR", "stanceR", "swingR", "dutyR", "AEP_R", "PEP_R", "RTF"
    );
    for &(r, rtf) in runs {
        let (nl, nr) = (r.figures.legs.left.steps, r.figures.legs.right.steps);
        let (l, rt) = (&r.figures.legs.left.mean, &r.figures.legs.right.mean);
        println!(
            "{:>5.2} {:>7.3} {:>6} {:>5} | {:>4} {:>7.3} {:>7.3} {:>7.3} {:>5.2} {:>7.3} {:>7.3} | {:>4} {:>7.3} {:>7.3} {:>5.2} {:>7.3} {:>7.3} | {:>6}",
            r.psi, r.figures.speed_m_s, opt(r.figures.phase_lag, 2), opt(r.fall_time_s, 1),
            nl, l.stance_s, l.swing_s, l.period_s, l.duty, l.aep_m, l.pep_m,
            nr, rt.stance_s, rt.swing_s, rt.duty, rt.aep_m, rt.pep_m, opt(rtf, 1)
        );
        for s in r.segments.iter().flatten() {
            println!(
                "  segment {:>5.1}-{:<5.1} psi {:.2}: speed {:.3} m/s, lag {}, duty L {:.2} R {:.2}, period L {:.3} s",
                s.t_start_s, s.t_end_s, s.psi, s.figures.speed_m_s, opt(s.figures.phase_lag, 2),
                s.figures.legs.left.mean.duty, s.figures.legs.right.mean.duty, s.figures.legs.left.mean.period_s
            );
        }
    }
}

/// `felis robustness`: the push scan and the Psi steps, in parallel.
fn robustness(a: RobustnessArgs) -> Result<()> {
    use felis_sim::robustness::{self as rb, Outcome};
    let params = load_params(&a.params)?;
    for &psi in a.psi.iter().chain(&a.psi_steps) {
        if !felis_sim::sim::psi_ok(psi) {
            bail!("Psi {psi} is outside [0, 1]");
        }
    }
    if let Some(j) = a
        .impulses
        .iter()
        .find(|j| j.is_nan() || j.abs() > felis_sim::sim::limits::MAX_IMPULSE)
    {
        bail!("impulse {j} N s is outside the accepted range");
    }
    let (cases, results) = accept::push_scan(&params, None, &a.psi, a.phases, &a.impulses, 5.0)?;
    let no_cycle: Vec<f64> = {
        let settled: Vec<f64> = results.iter().flatten().map(|r| r.case.psi).collect();
        a.psi
            .iter()
            .copied()
            .filter(|p| !settled.contains(p))
            .collect()
    };
    let pushes: Vec<rb::PushResult> = results.into_iter().flatten().collect();
    let steps = accept::psi_steps(&params, None, &a.psi_steps, 5.0, 5.0)?;
    let count = |outcomes: &mut dyn Iterator<Item = Outcome>| {
        let mut m = std::collections::BTreeMap::new();
        for o in outcomes {
            *m.entry(
                serde_json::to_value(o)
                    .expect("serialises")
                    .as_str()
                    .unwrap_or("")
                    .to_string(),
            )
            .or_insert(0) += 1;
        }
        m
    };
    let summary = json!({
        "params": params.name,
        "pushes": {"cases": cases.len(), "no_settled_gait_at_psi": no_cycle, "outcomes": count(&mut pushes.iter().map(|r| r.outcome))},
        "psi_steps": {"cases": steps.len(), "outcomes": count(&mut steps.iter().map(|r| r.outcome))},
    });
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"summary": summary, "pushes": pushes, "psi_steps": steps})
            )?
        );
    } else {
        println!("{}", serde_json::to_string_pretty(&summary)?);
        for s in &steps {
            println!(
                "  Psi {:.2} -> {:.2}: {:?}, lag {} -> {}, speed {:.3} -> {:.3} m/s",
                s.from,
                s.to,
                s.outcome,
                opt(s.lag_before, 2),
                opt(s.lag_after, 2),
                s.speed_before_m_s,
                s.speed_after_m_s
            );
        }
    }
    Ok(())
}

fn diff_table(a: &ParamSet, b: &ParamSet) -> String {
    let old: std::collections::BTreeMap<_, _> = a.leaves().into_iter().collect();
    let mut out = format!(
        "| parameter | {} | {} | source | note |\n|---|---|---|---|---|\n",
        a.name, b.name
    );
    for (path, p) in b.leaves() {
        let was = old.get(&path);
        if was.is_some_and(|q| q.value == p.value) {
            continue;
        }
        let was = was.map_or("none".to_string(), |q| format!("{}", q.value));
        let source = serde_json::to_value(p.source).expect("serialises");
        let note = p.reference.clone().unwrap_or_default();
        out += &format!(
            "| `{path}` | {was} | {} | {} | {note} |\n",
            p.value,
            source.as_str().unwrap_or("")
        );
    }
    out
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

fn parse_range(s: &str) -> Result<Vec<f64>> {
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
    for g in &a.grid {
        let (path, range) = g
            .split_once('=')
            .ok_or_else(|| anyhow::anyhow!("--grid {g}: expected PATH=START:END:STEP"))?;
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
fn sweep(a: SweepArgs) -> Result<()> {
    let base = load_params(&a.common.params)?;
    let points = grid_points(&a, &base)?;
    if let Some(cluster) = slurm::Slurm::of(&a.executor, std::path::Path::new("felis-slurm"))? {
        return sweep_on_cluster(&cluster, &a, &points);
    }
    let bar = if a.lines {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new((points.len() as f64 * a.common.duration) as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} simulated s ({eta} left)")
            .expect("valid template"),
    );
    let runs: Vec<Timed> = points
        .par_iter()
        .map(|(psi, set)| {
            let p = protocol(&a.common, vec![(0.0, *psi)])?;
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
    let dir = cluster.folder("sweep")?;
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

fn serve(a: ServeArgs) -> Result<()> {
    check_access(&a.bind, a.token.as_deref())?;
    let params = a.set.apply(load_params(&a.params)?)?;
    if !felis_sim::sim::psi_ok(a.psi) {
        bail!("--psi must be in [0, 1]");
    }
    let rate = match a.rate.parse::<f64>() {
        Ok(x) => api::parse_rate(&json!(x)),
        Err(_) => api::parse_rate(&json!(a.rate)),
    }
    .map_err(|e| anyhow::anyhow!("--rate: {e}"))?;
    let record = match &a.record {
        None => None,
        Some(file) => {
            let name = file.strip_suffix(".rrd").unwrap_or(file);
            api::check_recording_name(name).map_err(|e| anyhow::anyhow!("--record: {e}"))?;
            Some((
                name.to_string(),
                a.recordings_dir.join(format!("{name}.rrd")),
            ))
        }
    };
    let rerun_stream = rerun_log::live(&a.rerun)?;
    let (live, sim_thread) = live::spawn(live::Options {
        params: params.clone(),
        psi: a.psi,
        rate,
        auto_start_s: (!a.no_auto_start).then_some(live::AUTO_START_S),
        rerun: rerun_stream.as_ref().map(|l| l.rec.clone()),
        record,
        tracing: a.tracing,
        min_free_bytes: a.min_free_mb << 20,
    })?;
    let stop = live.stop.clone();
    // On a signal, stop the loop first: that ends the event streams (their snapshot
    // channel closes), which graceful shutdown would otherwise wait for forever.
    let stop_streams = stop.clone();
    let app = api::router(api::AppState {
        live,
        recordings_dir: a.recordings_dir.clone(),
        token: a.token.as_deref().map(std::sync::Arc::from),
        rerun_url: rerun_stream.as_ref().map(|l| l.url.clone()),
        rerun_into_viewer: rerun_stream.as_ref().is_some_and(|l| l.into_viewer),
        viewer_url: rerun_stream.as_ref().and_then(|l| l.viewer_url.clone()),
    });
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let served = rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(&a.bind)
            .await
            .with_context(|| format!("binding {}", a.bind))?;
        // Scripts and tests read the actual address (the port may be 0 = ephemeral).
        println!("felis: listening on http://{}", listener.local_addr()?);
        use std::io::Write;
        let _ = std::io::stdout().flush();
        axum::serve(listener, app)
            .with_graceful_shutdown(async move {
                shutdown_signal().await;
                stop_streams.store(true, std::sync::atomic::Ordering::Relaxed);
            })
            .await?;
        anyhow::Ok(())
    });
    // Stop the loop (it closes any recording), whatever connections are still open.
    stop.store(true, std::sync::atomic::Ordering::Relaxed);
    let _ = sim_thread.join();
    rt.shutdown_timeout(std::time::Duration::from_secs(1));
    served?;
    eprintln!("felis: shut down");
    Ok(())
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Serve(a) => serve(a)?,
        Cmd::Record(a) => record(a)?,
        Cmd::Run(RunCmd { run, tables }) if tables.trace.is_some() || tables.steps.is_some() => {
            run_with_tables(&run, &tables)?
        }
        Cmd::Run(RunCmd {
            run:
                RunArgs {
                    experiment: Some(name),
                    common,
                    ..
                },
            ..
        }) => run_experiment(&name, common.json, &common.set)?,
        Cmd::Report { out, params, set } => {
            let params = match (params, set.set.is_empty()) {
                (None, true) => None,
                (Some(name), true) => Some(experiment::ParamsSource::Named(name)),
                (name, false) => {
                    let base = name.as_deref().unwrap_or(felis_sim::params::DEFAULT_SET);
                    let set = set.apply(load_params(base)?)?;
                    Some(experiment::ParamsSource::Inline(Box::new(set)))
                }
            };
            let results = report::compute(false, params)?;
            let provenance = Provenance::of(&experiment_params(&results.sweep.0.params)?, &set.set);
            report::write(&results, &out, &provenance)?;
            eprintln!("felis: wrote {}", out.display());
        }
        Cmd::Run(RunCmd { run: a, .. }) => {
            let p = run_protocol(&a)?;
            let params = a.common.set.apply(load_params(&a.common.params)?)?;
            let (_, t) = timed_run(params, &a.common.set.set, a.common.dt, &p, |_, _| {})?;
            print_run(t, a.common.json)?;
        }
        Cmd::Sweep(a) => sweep(a)?,
        Cmd::Bench(a) if a.live => bench::live(&load_params(&a.params)?, a.psi, a.duration)?,
        Cmd::Bench(a) if a.load => bench::load(&load_params(&a.params)?, a.psi, a.duration)?,
        Cmd::Bench(a) if a.convergence => {
            let v = bench::convergence(
                &load_params(&a.params)?,
                a.reference,
                &[0.05, 0.25, 0.45],
                a.duration,
                a.tolerance,
            )?;
            if a.table {
                print!("{}", bench::convergence_table(&v));
            } else {
                println!("{}", serde_json::to_string_pretty(&v)?);
            }
        }
        Cmd::Bench(a) => {
            let v = bench::headless(&load_params(&a.params)?, a.psi, a.duration, a.repeats)?;
            println!("{v}");
        }
        Cmd::Tune(TuneArgs {
            space,
            evaluate: Some(set),
            ..
        }) => {
            let space = tune::Space::load(space.as_deref())?;
            let e = tune::evaluate(&load_params(&set)?, &space.objective)?;
            println!("{}", serde_json::to_string_pretty(&e)?);
        }
        Cmd::Tune(a) => tune::run(&tune::Args {
            space: a.space,
            budget: a.budget.context("--budget is required")?,
            seed: a.seed,
            out: a.out.context("--out is required")?,
            resume: a.resume,
            quiet: a.quiet,
            executor: a.executor,
        })?,
        Cmd::Robustness(a) => robustness(a)?,
        Cmd::Accept { params, json } => {
            if !accept::main(&load_params(&params)?, json)? {
                std::process::exit(1);
            }
        }
        Cmd::Params {
            check: Some(set), ..
        } => {
            let bounds =
                felis_sim::bounds::Bounds::embedded().map_err(|e| anyhow::anyhow!("{e}"))?;
            let set = load_params(&set)?;
            let v = bounds.check(&set);
            if v.is_empty() {
                println!("{}: every value inside its physiological range", set.name);
            } else {
                println!("{}: {} values outside their range\n", set.name, v.len());
                println!("| parameter | value | range | source | rule |\n|---|---|---|---|---|");
                for v in &v {
                    let source = serde_json::to_value(v.source)?;
                    println!(
                        "| `{}` | {} | [{}, {}] | {} | {} |",
                        v.path,
                        v.value,
                        v.lo,
                        v.hi,
                        source.as_str().unwrap_or(""),
                        v.rule
                    );
                }
                std::process::exit(1);
            }
        }
        Cmd::Export { recording, out } => {
            let mut table = table::from_recording(&recording)?;
            table.metadata = vec![(
                "felis_provenance".to_string(),
                serde_json::to_string(&json!({
                    "felis": provenance::VERSION,
                    "git_revision": provenance::GIT_REVISION,
                    "recording": recording.display().to_string(),
                    "command_line": std::env::args().collect::<Vec<_>>(),
                }))?,
            )];
            table.write(&out)?;
            eprintln!(
                "felis: wrote {} rows of {} columns to {}",
                table.rows(),
                table.columns.len(),
                out.display()
            );
        }
        Cmd::Params { params, .. } => println!("{}", load_params(&params)?.to_json()),
        Cmd::Diff { a, b } => print!("{}", diff_table(&load_params(&a)?, &load_params(&b)?)),
    }
    Ok(())
}

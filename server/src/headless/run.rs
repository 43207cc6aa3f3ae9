//! One run: `felis run` (a gait table or JSON, optionally its traces and steps as tables),
//! `felis record` (a Rerun recording of it) and `felis export` (a recording back to the
//! trace table). The run options shared with `felis sweep` live here (`Common`).

use crate::catalog::{self, experiment_params, load_params, SetArgs};
use crate::output::channels::Tracing;
use crate::output::{provenance, rerun_log, table};
use crate::study::report;
use anyhow::{bail, Context, Result};
use clap::Args;
use felis_sim::experiment::{self, Protocol, Report};
use felis_sim::{Leg, ParamSet};
use provenance::Provenance;
use serde::Serialize;
use serde_json::json;
use std::time::Instant;

/// A leg on the command line, by the sim's own names (`left`, `right`).
fn leg_arg() -> impl clap::builder::TypedValueParser<Value = Leg> {
    use clap::builder::TypedValueParser;
    clap::builder::PossibleValuesParser::new(felis_sim::LEGS)
        .map(|s| Leg::parse(&s).expect("a leg the sim names"))
}

#[derive(Args, Clone)]
pub struct Common {
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET, help = crate::catalog::PARAMS_HELP)]
    pub params: String,
    /// Time step (s); default: the parameter set's.
    #[arg(long)]
    pub dt: Option<f64>,
    /// Simulated duration (s).
    #[arg(long, default_value_t = 30.0)]
    pub duration: f64,
    /// Gait figures are means over steps after this time (s).
    #[arg(long, default_value_t = experiment::DEFAULT_WARMUP_S)]
    pub warmup: f64,
    /// Which leg's first step is evoked.
    #[arg(long, value_parser = leg_arg(), default_value = "left")]
    pub first_leg: Leg,
    /// When the first step is evoked (s).
    #[arg(long, default_value_t = experiment::DEFAULT_FIRST_STEP_AT)]
    pub first_step_at: f64,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub set: SetArgs,
}

impl Common {
    /// The `felis run` arguments of one run at `psi` with the overrides `set` (which
    /// include this command's own `--set`): the same run as a sweep point.
    pub fn run_args(&self, psi: f64, set: &SetArgs) -> Vec<String> {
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

#[derive(Args)]
pub struct RunArgs {
    /// An experiment protocol: an embedded name (fig9, sweep, perturb, oscillator) or a
    /// JSON file (see sim/experiments/README.md). It sets Psi, duration, warm-up, first leg,
    /// perturbations and parameter set, so those options cannot be given with it.
    #[arg(long, conflicts_with_all = ["psi", "psi_schedule", "psi_ramp", "params", "dt", "duration", "warmup", "first_leg", "first_step_at"])]
    pub experiment: Option<String>,
    /// Constant descending drive Psi in [0, 1].
    #[arg(long, conflicts_with = "psi_schedule")]
    pub psi: Option<f64>,
    /// Psi changes within the run: "0:0.1,10:0.4,20:0.1" (time s : Psi).
    #[arg(long)]
    pub psi_schedule: Option<String>,
    /// With --psi-schedule: each change ramps linearly over this time (s); 0 = steps.
    #[arg(long, default_value_t = 0.0)]
    pub psi_ramp: f64,
    #[command(flatten)]
    pub common: Common,
}

#[derive(Args)]
pub struct RunCmd {
    #[command(flatten)]
    pub run: RunArgs,
    #[command(flatten)]
    pub tables: TableArgs,
}

/// The run's data as tables (docs/cli.md, "Traces as tables"), and what its traces hold:
/// the same options in `felis run` and `felis record`.
#[derive(Args)]
pub struct TableArgs {
    /// Write the run's time series to this file, .csv or .parquet: time, step, Psi, the
    /// support, per leg the synergies, NPG phase, muscles, joints, ground force and toe,
    /// and the --neurons; a row at t = 0 and every 1/--trace-hz s after.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<std::path::PathBuf>,
    /// Write the run's steps to this file, .csv or .parquet: one row per step and leg,
    /// each marked whether it fell in the warm-up (and so is not in the run's figures).
    #[arg(long, value_name = "FILE")]
    pub steps: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub tracing: Tracing,
}

#[derive(Args)]
pub struct RecordArgs {
    #[command(flatten)]
    pub run: RunArgs,
    /// The recording to write (.rrd).
    #[arg(long, value_name = "FILE", default_value = "recordings/walk.rrd")]
    pub out: std::path::PathBuf,
    #[command(flatten)]
    pub tables: TableArgs,
}

/// The tables of one run (`--trace`, `--steps`): the trace sampled as the run goes, both
/// written at its end with the run's provenance.
struct Tables<'a> {
    args: &'a TableArgs,
    trace: Option<table::Trace>,
}

impl<'a> Tables<'a> {
    /// Checks the trace rate against the run's time step (s) before it starts.
    fn new(args: &'a TableArgs, dt: f64) -> Result<Self> {
        args.tracing.check(dt)?;
        Ok(Tables { args, trace: None })
    }

    fn sample(&mut self, sim: &felis_sim::Simulation) {
        if self.args.trace.is_some() {
            let tracing = self.args.tracing;
            self.trace
                .get_or_insert_with(|| table::Trace::new(sim, tracing))
                .sample(sim)
        }
    }

    fn write(
        self,
        sim: &felis_sim::Simulation,
        provenance: &Provenance,
        warmup_s: f64,
    ) -> Result<()> {
        let meta = vec![(
            "felis_provenance".to_string(),
            serde_json::to_string(provenance)?,
        )];
        if let (Some(path), Some(trace)) = (&self.args.trace, self.trace) {
            let mut table = trace.into_table();
            table.metadata = meta.clone();
            table.write(path)?;
            eprintln!(
                "felis: wrote {} rows of {} columns to {}",
                table.rows(),
                table.columns.len(),
                path.display()
            );
        }
        if let Some(path) = &self.args.steps {
            let mut table = table::steps(sim, warmup_s);
            table.metadata = meta;
            table.write(path)?;
            eprintln!("felis: wrote {} steps to {}", table.rows(), path.display());
        }
        Ok(())
    }
}

/// A run report with the wall-clock figures the pure library cannot know.
#[derive(Serialize)]
pub struct Timed {
    #[serde(flatten)]
    pub report: Report,
    pub wall_s: f64,
    pub realtime_factor: f64,
    pub provenance: Provenance,
}

/// `felis run`: a protocol file, a run with its tables, or one run.
pub fn main(cmd: RunCmd) -> Result<()> {
    let RunCmd { run: a, tables } = cmd;
    if tables.trace.is_some() || tables.steps.is_some() {
        return run_with_tables(&a, &tables);
    }
    if let Some(name) = &a.experiment {
        return run_experiment(name, a.common.json, &a.common.set);
    }
    let p = run_protocol(&a)?;
    let params = a.common.set.apply(load_params(&a.common.params)?)?;
    let p = measurable(p)?;
    let (_, t) = one_run(params, &a.common.set.set, a.common.dt, &p, |_, _| {})?;
    print_run(t, a.common.json)
}

/// The protocol of the common options with a Psi schedule and ramp, checked by the
/// protocol's own rules (`Protocol::validate`, as a protocol file is); errors name the
/// option.
pub fn protocol(common: &Common, schedule: Vec<(f64, f64)>, ramp_s: f64) -> Result<Protocol> {
    let p = Protocol {
        psi_schedule: schedule,
        psi_ramp_s: ramp_s,
        duration_s: common.duration,
        warmup_s: common.warmup,
        first_leg: common.first_leg,
        first_step_at_s: Some(common.first_step_at),
        perturbations: Vec::new(),
        inputs: Vec::new(),
    };
    p.validate().map_err(|e| {
        let field = e.path.split('[').next().unwrap_or_default();
        let option = match field {
            "duration_s" => "--duration",
            "warmup_s" => "--warmup",
            "first_step_at_s" => "--first-step-at",
            "psi_ramp_s" => "--psi-ramp",
            _ => "--psi-schedule",
        };
        anyhow::anyhow!("{option}: {}", e.message)
    })?;
    Ok(p)
}

/// A protocol whose figures `felis run` can measure: its warm-up ends before its duration
/// (the figures are means over the steps after the warm-up). A run that writes tables, and
/// `felis record`, take any: a trace of the first second is a trace.
pub fn measurable(p: Protocol) -> Result<Protocol> {
    if p.warmup_s >= p.duration_s {
        bail!(
            "--warmup {} s is at or past --duration {} s: the run would have no steps to measure (shorten --warmup; a --trace or felis record takes any duration)",
            p.warmup_s,
            p.duration_s
        );
    }
    Ok(p)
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
    protocol(&a.common, schedule, a.psi_ramp)
}

/// `felis run --experiment`: every run of the protocol file, in parallel.
fn run_experiment(name: &str, json: bool, set: &SetArgs) -> Result<()> {
    let mut e = catalog::load_experiment(name)?;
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
            let e = catalog::load_experiment(name)?;
            let mut runs = e.runs();
            if runs.len() != 1 {
                bail!(
                    "--experiment {name} holds {} runs, and tables and recordings are of one run: give an experiment of one run, or --psi (and the other run options) without --experiment",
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
    let (params, p, dt) = single_run(a)?;
    let mut tables = Tables::new(out, step_of(&params, dt))?;
    let (sim, t) = one_run(params, &a.common.set.set, dt, &p, |sim, _| {
        tables.sample(sim)
    })?;
    tables.write(&sim, &t.provenance, p.warmup_s)?;
    print_run(t, a.common.json)
}

/// The time step a run of `params` takes (s): `dt`, or the set's.
fn step_of(params: &ParamSet, dt: Option<f64>) -> f64 {
    dt.unwrap_or(params.sim.dt_ms.value * 1e-3)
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
pub fn print_runs(runs: &[Timed], json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(runs)?);
    } else {
        print_table(runs);
    }
    Ok(())
}

pub fn record(a: RecordArgs) -> Result<()> {
    let (params, p, dt) = single_run(&a.run)?;
    let mut tables = Tables::new(&a.tables, step_of(&params, dt))?;
    if let Some(dir) = a.out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    // Same inputs, same recording id: two identical runs give identical files.
    let id = format!("felis-{}-{p:?}-{dt:?}", params.name);
    let rec = rerun_log::file_stream(&a.out, &id, None)
        .with_context(|| format!("opening {}", a.out.display()))?;
    let neurons = felis_sim::sim::neuron_names(&params)?;
    // Named by its inputs, not by its file: the same inputs give the same recording.
    let what = a.run.experiment.clone().unwrap_or_else(|| {
        let psi: Vec<String> = p.psi_schedule.iter().map(|(_, v)| v.to_string()).collect();
        format!("Psi {}", psi.join(" -> "))
    });
    let about = rerun_log::About {
        name: format!("felis record: {what}, {} s, {}", p.duration_s, params.name),
        experiment: Some(json!({"experiment": a.run.experiment, "dt_s": dt, "protocol": p})),
    };
    let mut logger = rerun_log::Logger::new(rec, &params, &neurons, a.tables.tracing, &about)?;
    let (sim, t) = one_run(params, &a.run.common.set.set, dt, &p, |sim, events| {
        logger.log(sim, events);
        tables.sample(sim);
    })?;
    logger.flush();
    drop(logger);
    tables.write(&sim, &t.provenance, p.warmup_s)?;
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

/// [`timed_run`] of one run, with its progress in simulated seconds on stderr.
fn one_run(
    params: ParamSet,
    set: &[String],
    dt: Option<f64>,
    p: &Protocol,
    mut progress: impl FnMut(&felis_sim::Simulation, &[felis_sim::Event]),
) -> Result<(felis_sim::Simulation, Timed)> {
    let bar = crate::output::simulated_seconds_bar(p.duration_s, false);
    let mut seconds = crate::output::Seconds::of(&bar);
    let run = timed_run(params, set, dt, p, |sim, events| {
        progress(sim, events);
        seconds.tick(sim.time());
    });
    bar.finish_and_clear();
    run
}

pub fn timed_run(
    params: ParamSet,
    set: &[String],
    dt: Option<f64>,
    p: &Protocol,
    progress: impl FnMut(&felis_sim::Simulation, &[felis_sim::Event]),
) -> Result<(felis_sim::Simulation, Timed)> {
    let provenance = Provenance::of(&params, set);
    let start = Instant::now();
    let (sim, report) = experiment::run(params, dt, p, progress)?;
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

pub fn opt(v: Option<f64>, digits: usize) -> String {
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
        // A leg without steps has no figures: "-", as null in JSON.
        let (ol, or) = (
            |v: f64, d| opt((nl > 0).then_some(v), d),
            |v: f64, d| opt((nr > 0).then_some(v), d),
        );
        println!(
            "{:>5.2} {:>7} {:>6} {:>5} | {:>4} {:>7} {:>7} {:>7} {:>5} {:>7} {:>7} | {:>4} {:>7} {:>7} {:>5} {:>7} {:>7} | {:>6}",
            r.psi, opt(r.figures.stepped().then_some(r.figures.speed_m_s), 3), opt(r.figures.phase_lag, 2), opt(r.fall_time_s, 1),
            nl, ol(l.stance_s, 3), ol(l.swing_s, 3), ol(l.period_s, 3), ol(l.duty, 2), ol(l.aep_m, 3), ol(l.pep_m, 3),
            nr, or(rt.stance_s, 3), or(rt.swing_s, 3), or(rt.duty, 2), or(rt.aep_m, 3), or(rt.pep_m, 3), opt(rtf, 1)
        );
        if let Some(why) = &r.no_figures {
            println!("  no figures: {why}");
        }
        for s in r.segments.iter().flatten() {
            println!(
                "  segment {:>5.1}-{:<5.1} psi {:.2}: speed {:.3} m/s, lag {}, duty L {:.2} R {:.2}, period L {:.3} s",
                s.t_start_s, s.t_end_s, s.psi, s.figures.speed_m_s, opt(s.figures.phase_lag, 2),
                s.figures.legs.left.mean.duty, s.figures.legs.right.mean.duty, s.figures.legs.left.mean.period_s
            );
        }
    }
}

/// `felis export`: a recording's traces as a table.
#[derive(Args)]
pub struct ExportArgs {
    /// The `.rrd` recording (from `felis record`, `felis serve --record` or the API).
    pub recording: std::path::PathBuf,
    /// The trace table to write: `.csv` or `.parquet` (the columns of `felis run --trace`).
    #[arg(long)]
    pub out: std::path::PathBuf,
}

/// `felis export`: the recording's trace table, with what made it in its metadata.
pub fn export(a: ExportArgs) -> Result<()> {
    let ExportArgs { recording, out } = a;
    let rrd = table::Recording::open(&recording)?;
    let mut table = rrd.traces()?;
    let property = |entity, field| rrd.property(entity, field);
    // The provenance of a run's table, with the set as the recording names it (its
    // overrides are in the recording's command line).
    table.metadata = vec![(
        "felis_provenance".to_string(),
        serde_json::to_string(&json!({
            "felis": provenance::VERSION,
            "git_revision": provenance::GIT_REVISION,
            "params": property("params", "name")?,
            "params_hash": property("params", "hash")?,
            "recording": recording.display().to_string(),
            "recorded_by": property("felis", "command_line")?,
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
    Ok(())
}

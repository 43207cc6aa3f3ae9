//! Headless experiment protocols: a Psi schedule, the evoked first step, a warm-up, and the
//! gait report they produce. Pure: wall-clock figures are added by the caller.

use crate::gait::{LegSummary, StepFigures};
use crate::params::{parse_json, ParamError, ParamSet};
use crate::sim::{Input, Leg, Push, Simulation, Status};
use serde::{Deserialize, Serialize};

/// When the first step is evoked by default (s). Our choice: early, before the stance
/// synergy has pushed both legs towards their PEP (evoked at 0.1 s, the start fails at
/// Psi 0.40 with the tuned set; at 0.02-0.05 s it starts at every Psi tested).
pub const DEFAULT_FIRST_STEP_AT: f64 = 0.05;

/// Gait figures are means over the steps after this time by default (s): the gait has
/// settled from its evoked start by then.
pub const DEFAULT_WARMUP_S: f64 = 5.0;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Protocol {
    /// (time s, Psi) breakpoints, sorted by time; Psi is constant between them.
    pub psi_schedule: Vec<(f64, f64)>,
    /// Each change of Psi after t = 0 ramps linearly over this time (s); 0: steps.
    pub psi_ramp_s: f64,
    pub duration_s: f64,
    pub warmup_s: f64,
    pub first_leg: Leg,
    /// When the first step is evoked; None: never (but by an input).
    pub first_step_at_s: Option<f64>,
    /// Perturbations, sorted by time.
    pub perturbations: Vec<TimedPush>,
    /// Any further inputs, sorted by time (a live session's command log): applied after
    /// the schedule, perturbations and first step due at the same step, in this order.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<TimedInput>,
}

/// An input at a given time of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimedInput {
    pub t_s: f64,
    #[serde(flatten)]
    pub input: Input,
}

/// A perturbation at a given time of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimedPush {
    pub t_s: f64,
    pub body: String,
    #[serde(flatten)]
    pub push: Push,
}

impl Protocol {
    pub fn constant(psi: f64, duration_s: f64) -> Self {
        Self {
            psi_schedule: vec![(0.0, psi)],
            psi_ramp_s: 0.0,
            duration_s,
            warmup_s: DEFAULT_WARMUP_S,
            first_leg: Leg::Left,
            first_step_at_s: Some(DEFAULT_FIRST_STEP_AT),
            perturbations: Vec::new(),
            inputs: Vec::new(),
        }
    }

    /// Every input of the run in the order it applies: the Psi schedule, the
    /// perturbations, the first step, then the further inputs; sorted by time, stable.
    pub fn timeline(&self) -> Vec<TimedInput> {
        let psi = self.psi_schedule.iter().map(|&(t_s, psi)| TimedInput {
            t_s,
            input: Input::Psi {
                psi,
                ramp_s: if t_s > 0.0 { self.psi_ramp_s } else { 0.0 },
            },
        });
        let pushes = self.perturbations.iter().map(|p| TimedInput {
            t_s: p.t_s,
            input: Input::Push {
                body: p.body.clone(),
                push: p.push,
            },
        });
        let first = self.first_step_at_s.map(|t_s| TimedInput {
            t_s,
            input: Input::FirstStep {
                first_step: self.first_leg,
            },
        });
        let mut v: Vec<TimedInput> = psi
            .chain(pushes)
            .chain(first)
            .chain(self.inputs.iter().cloned())
            .collect();
        v.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
        v
    }

    /// Parse `"0:0.1,10:0.4,20:0.1"`.
    pub fn parse_schedule(s: &str) -> Result<Vec<(f64, f64)>, String> {
        let mut out: Vec<(f64, f64)> = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (t, psi) = part
                .split_once(':')
                .ok_or_else(|| format!("`{part}`: expected TIME:PSI"))?;
            let t: f64 = t
                .trim()
                .parse()
                .map_err(|_| format!("`{part}`: bad time"))?;
            let psi: f64 = psi
                .trim()
                .parse()
                .map_err(|_| format!("`{part}`: bad Psi"))?;
            out.push((t, psi));
        }
        Self::check_schedule(&out).map_err(|(i, e)| match out.get(i) {
            Some((t, psi)) => format!("`{t}:{psi}`: {e}"),
            None => e,
        })?;
        Ok(out)
    }

    /// A schedule starts at time 0, its times increase and its Psi values are in [0, 1].
    /// The error names the offending breakpoint's index.
    pub fn check_schedule(schedule: &[(f64, f64)]) -> Result<(), (usize, String)> {
        if schedule.is_empty() {
            return Err((0, "empty schedule".into()));
        }
        for (i, &(t, psi)) in schedule.iter().enumerate() {
            if !(t.is_finite() && t >= 0.0) {
                return Err((i, "time must be >= 0".into()));
            }
            if i == 0 && t != 0.0 {
                return Err((i, "the schedule must start at time 0".into()));
            }
            if !crate::sim::psi_ok(psi) {
                return Err((i, "Psi must be in [0, 1]".into()));
            }
            if i > 0 && t <= schedule[i - 1].0 {
                return Err((i, "times must increase".into()));
            }
        }
        Ok(())
    }

    /// The rules of a protocol, wherever it comes from (a file, the command line, a
    /// session's replay): the duration, warm-up, first step, ramp and schedule. Errors name
    /// the field as a protocol file spells it. A warm-up at or past the duration is allowed
    /// (a short recording, say): the run then has no steps to measure.
    pub fn validate(&self) -> Result<(), ParamError> {
        if !(self.duration_s.is_finite()
            && self.duration_s > 0.0
            && self.duration_s <= MAX_DURATION_S)
        {
            return fail(
                "duration_s".into(),
                format!("must be in (0, {MAX_DURATION_S}]"),
            );
        }
        if !(self.warmup_s.is_finite() && self.warmup_s >= 0.0) {
            return fail("warmup_s".into(), "must be >= 0".into());
        }
        if self
            .first_step_at_s
            .is_some_and(|t| !(t.is_finite() && t >= 0.0))
        {
            return fail(
                "first_step_at_s".into(),
                "must be >= 0 (or null: never)".into(),
            );
        }
        if !(self.psi_ramp_s.is_finite() && self.psi_ramp_s >= 0.0) {
            return fail("psi_ramp_s".into(), "must be >= 0".into());
        }
        Self::check_schedule(&self.psi_schedule)
            .or_else(|(i, e)| fail(format!("psi_schedule[{i}]"), e))
    }

    /// Constant-Psi segments: (start, end, Psi).
    pub fn segments(&self) -> Vec<(f64, f64, f64)> {
        let mut v = Vec::new();
        for (i, &(t0, psi)) in self.psi_schedule.iter().enumerate() {
            let t1 = self
                .psi_schedule
                .get(i + 1)
                .map_or(self.duration_s, |n| n.0.min(self.duration_s));
            if t0 < t1 {
                v.push((t0, t1, psi));
            }
        }
        v
    }
}

/// Gait figures over one window of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Figures {
    pub speed_m_s: f64,
    pub phase_lag: Option<f64>,
    pub legs: Legs<LegSummary>,
}

/// How far one run's gait figures are from a reference run's: each a fraction. Speed,
/// stance, swing, period and duty relative to the reference value; AEP and PEP relative
/// to the reference step length (AEP - PEP), since either may sit near zero; the phase
/// lag as the circular distance in cycles. Per leg, the worse leg counts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Deviation {
    pub speed: f64,
    pub stance: f64,
    pub swing: f64,
    pub period: f64,
    pub duty: f64,
    pub aep: f64,
    pub pep: f64,
    pub phase_lag: f64,
}

impl Deviation {
    /// The largest of the figures' deviations, and its name.
    pub fn worst(&self) -> (&'static str, f64) {
        [
            ("speed", self.speed),
            ("stance", self.stance),
            ("swing", self.swing),
            ("period", self.period),
            ("duty", self.duty),
            ("aep", self.aep),
            ("pep", self.pep),
            ("phase_lag", self.phase_lag),
        ]
        .into_iter()
        .fold(("speed", f64::NEG_INFINITY), |w, d| {
            if d.1.is_nan() || d.1 > w.1 {
                d
            } else {
                w
            }
        })
    }
}

impl Figures {
    /// A step figure averaged over the two legs. A leg without steps has all-zero means
    /// (`LegSummary::default`) and counts as 0 here: see [`Self::stepped_mean_of_legs`].
    pub fn mean_of_legs(&self, f: impl Fn(&StepFigures) -> f64) -> f64 {
        0.5 * (f(&self.legs.left.mean) + f(&self.legs.right.mean))
    }

    /// The same mean, or None when a leg made no steps or the figure is missing (NaN:
    /// no step had it, as a lift-off after no switch to F).
    pub fn stepped_mean_of_legs(&self, f: impl Fn(&StepFigures) -> f64) -> Option<f64> {
        let v = self.mean_of_legs(f);
        (self.legs.left.steps > 0 && self.legs.right.steps > 0 && v.is_finite()).then_some(v)
    }

    /// This run's deviation from a reference run (see [`Deviation`]). A figure missing on
    /// either side (no steps, no lag) is infinitely far.
    pub fn deviation(&self, reference: &Figures) -> Deviation {
        let rel = |a: f64, b: f64| {
            if b != 0.0 {
                ((a - b) / b).abs()
            } else {
                f64::INFINITY
            }
        };
        let legs = [
            (&self.legs.left, &reference.legs.left),
            (&self.legs.right, &reference.legs.right),
        ];
        let per_leg = |f: &dyn Fn(&StepFigures, &StepFigures) -> f64| {
            legs.iter()
                .map(|(a, b)| {
                    if a.steps == 0 || b.steps == 0 {
                        f64::INFINITY
                    } else {
                        f(&a.mean, &b.mean)
                    }
                })
                .fold(0.0, f64::max)
        };
        let by_length = |a: f64, b: f64, r: &StepFigures| (a - b).abs() / r.support_length_m.abs();
        let phase_lag = match (self.phase_lag, reference.phase_lag) {
            (Some(a), Some(b)) => {
                let d = (a - b).rem_euclid(1.0);
                d.min(1.0 - d)
            }
            _ => f64::INFINITY,
        };
        Deviation {
            speed: rel(self.speed_m_s, reference.speed_m_s),
            stance: per_leg(&|a, b| rel(a.stance_s, b.stance_s)),
            swing: per_leg(&|a, b| rel(a.swing_s, b.swing_s)),
            period: per_leg(&|a, b| rel(a.period_s, b.period_s)),
            duty: per_leg(&|a, b| rel(a.duty, b.duty)),
            aep: per_leg(&|a, b| by_length(a.aep_m, b.aep_m, b)),
            pep: per_leg(&|a, b| by_length(a.pep_m, b.pep_m, b)),
            phase_lag,
        }
    }
}

/// One value per leg.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Legs<T> {
    pub left: T,
    pub right: T,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Segment {
    pub t_start_s: f64,
    pub t_end_s: f64,
    pub psi: f64,
    #[serde(flatten)]
    pub figures: Figures,
}

/// The report of one run, in the shape `felis run --json` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    pub psi: f64,
    pub duration_s: f64,
    pub dt_s: f64,
    pub params: String,
    pub fallen: bool,
    pub fall_time_s: Option<f64>,
    pub fall_reason: Option<crate::sim::FallReason>,
    pub steps_simulated: u64,
    #[serde(flatten)]
    pub figures: Figures,
    /// Joint-limit shares and muscle loads over the same window as the figures.
    pub mechanics: crate::mechanics::MechanicsReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segments: Option<Vec<Segment>>,
}

/// Figures over [t0, t1] of a run.
pub fn figures(sim: &Simulation, t0: f64, t1: f64) -> Figures {
    let g = sim.gait();
    Figures {
        speed_m_s: g.speed(t0, t1),
        phase_lag: g.phase_lag(t0, t1),
        legs: Legs {
            left: g.summary(0, t0, t1),
            right: g.summary(1, t0, t1),
        },
    }
}

/// A protocol under way: the simulation and how far it is through its timeline. Cloning
/// one branches the run: the copies go on bit-identically until their inputs differ, so a
/// scan can share the lead-in of its cases (`robustness`).
#[derive(Clone)]
pub struct Run {
    sim: Simulation,
    timeline: Vec<TimedInput>,
    next: usize,
    warmup_s: f64,
    measuring: bool,
}

impl Run {
    pub fn start(
        params: ParamSet,
        dt: Option<f64>,
        protocol: &Protocol,
    ) -> Result<Self, ParamError> {
        let sim = match dt {
            Some(dt) => Simulation::with_dt(params, dt)?,
            None => Simulation::new(params)?,
        };
        Ok(Self {
            sim,
            timeline: protocol.timeline(),
            next: 0,
            warmup_s: protocol.warmup_s,
            measuring: false,
        })
    }

    pub fn sim(&self) -> &Simulation {
        &self.sim
    }

    /// Add an input at `t_s` (not earlier than the inputs already applied), after every
    /// input of the timeline due at or before that time.
    pub fn insert(&mut self, input: TimedInput) {
        let at = self.next + self.timeline[self.next..].partition_point(|x| x.t_s <= input.t_s);
        self.timeline.insert(at, input);
    }

    /// Step until `t_end` (or a fall): at each step first the inputs due, then the step.
    /// It stops before the inputs of the step at `t_end`, so an input inserted for that
    /// time applies as if it had been in the timeline from the start.
    pub fn advance(&mut self, t_end: f64, mut on_step: impl FnMut(&Simulation, &[crate::Event])) {
        let dt = self.sim.dt();
        while self.sim.time() < t_end - 0.5 * dt && !self.sim.fallen() {
            if !self.measuring && self.sim.time() + 0.5 * dt >= self.warmup_s {
                // The mechanics over the same window as the gait figures.
                self.sim.start_mechanics();
                self.measuring = true;
            }
            while self.next < self.timeline.len()
                && self.timeline[self.next].t_s <= self.sim.time() + 0.5 * dt
            {
                // Validated when the protocol was made; an invalid input is ignored.
                let _ = self.sim.apply(&self.timeline[self.next].input);
                self.next += 1;
            }
            let events = self.sim.step().to_vec();
            on_step(&self.sim, &events);
        }
    }
}

/// Run a protocol to its end (or a fall). `on_step` sees the simulation and the step's
/// events after every step (for progress, logging or traces).
pub fn run(
    params: ParamSet,
    dt: Option<f64>,
    protocol: &Protocol,
    on_step: impl FnMut(&Simulation, &[crate::Event]),
) -> Result<(Simulation, Report), ParamError> {
    let name = params.name.clone();
    let mut run = Run::start(params, dt, protocol)?;
    run.advance(protocol.duration_s, on_step);
    let sim = run.sim;
    let dt = sim.dt();
    let end = sim.time();
    let (fallen, fall_time_s, fall_reason) = match sim.status() {
        Status::Running => (false, None, None),
        Status::Fallen { t, reason } => (true, Some(t), Some(reason)),
    };
    let segments = (protocol.psi_schedule.len() > 1).then(|| {
        protocol
            .segments()
            .into_iter()
            .map(|(t0, t1, psi)| {
                // Skip the warm-up (first segment) or the ramp plus one second (later
                // ones) so the gait settles, but never more than half the segment.
                let settle = if t0 == 0.0 {
                    protocol.warmup_s
                } else {
                    protocol.psi_ramp_s + 1.0
                };
                let from = t0 + settle.min(0.5 * (t1 - t0));
                Segment {
                    t_start_s: t0,
                    t_end_s: t1,
                    psi,
                    figures: figures(&sim, from, t1.min(end)),
                }
            })
            .collect()
    });
    let report = Report {
        psi: protocol.psi_schedule[0].1,
        duration_s: protocol.duration_s,
        dt_s: dt,
        params: name,
        fallen,
        fall_time_s,
        fall_reason,
        steps_simulated: sim.step_count(),
        figures: figures(&sim, protocol.warmup_s.min(end), end),
        mechanics: sim.mechanics(),
        segments,
    };
    Ok((sim, report))
}

/// The shipped protocols (`sim/experiments/`), embedded so `felis` finds them by name from
/// any folder.
pub const EMBEDDED: [(&str, &str); 4] = [
    ("fig9", include_str!("../experiments/fig9.json")),
    ("sweep", include_str!("../experiments/sweep.json")),
    ("perturb", include_str!("../experiments/perturb.json")),
    ("oscillator", include_str!("../experiments/oscillator.json")),
];

/// An experiment protocol file (`sim/experiments/*.json`): a named, versioned description of
/// one run, or of a sweep (one run per Psi value).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Experiment {
    pub name: String,
    pub version: u32,
    pub description: String,
    pub params: ParamsSource,
    /// Time step (s); None: the parameter set's.
    pub dt_s: Option<f64>,
    /// The run (for a sweep: its template; Psi comes from `sweep_psi`).
    pub protocol: Protocol,
    /// One run per value at constant Psi, instead of the schedule.
    pub sweep_psi: Option<Vec<f64>>,
}

/// Where an experiment's parameter set comes from.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ParamsSource {
    /// An embedded set's name or a file path (the caller resolves it).
    Named(String),
    /// A whole set, inline (a live session's set after a reset with an object).
    Inline(Box<ParamSet>),
}

/// The set's name (a file path for a file).
impl std::fmt::Display for ParamsSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamsSource::Named(name) => f.write_str(name),
            ParamsSource::Inline(set) => f.write_str(&set.name),
        }
    }
}

impl ParamsSource {
    /// The embedded set's name if that is what `set` is, else `set` inline.
    pub fn of(set: &ParamSet) -> Self {
        match ParamSet::named(&set.name) {
            Ok(named) if named.hash() == set.hash() => ParamsSource::Named(set.name.clone()),
            _ => ParamsSource::Inline(Box::new(set.clone())),
        }
    }
}

/// The file's shape; see `sim/experiments/README.md`.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ExperimentFile {
    name: String,
    version: u32,
    description: String,
    #[serde(default = "default_params")]
    params: serde_json::Value,
    duration_s: f64,
    #[serde(default)]
    dt_s: Option<f64>,
    #[serde(default = "default_warmup")]
    warmup_s: f64,
    #[serde(default)]
    first_leg: Leg,
    #[serde(default = "default_first_step_at")]
    first_step_at_s: Option<f64>,
    #[serde(default)]
    psi_schedule: Option<Vec<(f64, f64)>>,
    #[serde(default)]
    psi_ramp_s: f64,
    #[serde(default)]
    sweep_psi: Option<Vec<f64>>,
    #[serde(default)]
    perturbations: Vec<InputFile>,
    #[serde(default)]
    inputs: Vec<InputFile>,
}

/// One of `inputs`: a Psi change (`psi`, `ramp_s`), a first step (`first_step`), or a
/// push (`body` with `impulse`, or `force` and `duration_s`); the API's request bodies.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct InputFile {
    t_s: f64,
    #[serde(default)]
    psi: Option<f64>,
    #[serde(default)]
    ramp_s: Option<f64>,
    #[serde(default)]
    first_step: Option<Leg>,
    #[serde(default)]
    body: Option<String>,
    #[serde(default)]
    impulse: Option<[f64; 2]>,
    #[serde(default)]
    force: Option<[f64; 2]>,
    #[serde(default)]
    duration_s: Option<f64>,
}

impl InputFile {
    /// The input it describes; the error names the field.
    fn input(self) -> Result<Input, crate::InputError> {
        let bad = |field, message: &str| crate::InputError {
            field,
            message: message.into(),
        };
        let push_fields =
            self.impulse.is_some() || self.force.is_some() || self.duration_s.is_some();
        let input = match (self.psi, self.first_step, self.body) {
            (Some(psi), None, None) if !push_fields => Input::Psi {
                psi,
                ramp_s: self.ramp_s.unwrap_or(0.0),
            },
            (None, Some(leg), None) if !push_fields && self.ramp_s.is_none() => {
                Input::FirstStep { first_step: leg }
            }
            (None, None, Some(body)) if self.ramp_s.is_none() => Input::Push {
                body,
                push: Push::from_fields(self.impulse, self.force, self.duration_s)?,
            },
            (None, None, None) => return Err(bad("psi", "give psi, first_step or body")),
            _ => {
                return Err(bad(
                    "psi",
                    "one input each: psi (with ramp_s), first_step, or body (with its push)",
                ))
            }
        };
        input.check()?;
        Ok(input)
    }
}

fn fail<T>(path: String, message: String) -> Result<T, ParamError> {
    Err(ParamError { path, message })
}

/// The file's own fields: its name, version and time step (the protocol's are
/// `Protocol::validate`'s).
fn check_header(f: &ExperimentFile) -> Result<(), ParamError> {
    if f.name.is_empty()
        || !f
            .name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return fail("name".into(), "must be non-empty, of A-Za-z0-9_-".into());
    }
    if f.version == 0 {
        return fail("version".into(), "must be >= 1".into());
    }
    if let Some(dt) = f.dt_s {
        crate::sim::check_dt(dt).or_else(|e| fail("dt_s".into(), e))?;
    }
    Ok(())
}

/// The file's `params`: a set's name (or file), or a whole set inline.
fn params_source(v: serde_json::Value) -> Result<ParamsSource, ParamError> {
    match v {
        serde_json::Value::String(name) => Ok(ParamsSource::Named(name)),
        v @ serde_json::Value::Object(_) => Ok(ParamsSource::Inline(Box::new(
            ParamSet::from_json(&v.to_string()).or_else(|e| {
                let path = match e.path.as_str() {
                    "" => "params".to_string(),
                    p => format!("params.{p}"),
                };
                fail(path, e.message)
            })?,
        ))),
        _ => fail(
            "params".into(),
            "a set's name, a file, or a parameter-set object".into(),
        ),
    }
}

/// The Psi schedule: `psi_schedule`, or the first value of `sweep_psi` (checked with
/// the rest of the protocol).
fn schedule(f: &ExperimentFile) -> Result<Vec<(f64, f64)>, ParamError> {
    match (&f.psi_schedule, &f.sweep_psi) {
        (Some(s), None) => Ok(s.clone()),
        (None, Some(values)) => {
            if values.is_empty() {
                return fail("sweep_psi".into(), "needs at least one value".into());
            }
            if let Some(i) = values.iter().position(|p| !crate::sim::psi_ok(*p)) {
                return fail(format!("sweep_psi[{i}]"), "Psi must be in [0, 1]".into());
            }
            Ok(vec![(0.0, values[0])])
        }
        (Some(_), Some(_)) => fail(
            "sweep_psi".into(),
            "give psi_schedule or sweep_psi, not both".into(),
        ),
        (None, None) => fail("psi_schedule".into(), "missing (or give sweep_psi)".into()),
    }
}

/// The entries of `list` (the file's field `key`: `perturbations` or `inputs`) as timed
/// inputs: each within [0, duration_s), sorted by time, and valid; errors name the entry's
/// field. A perturbation is a push: it has a `body` and no other kind of input's fields.
fn timed_inputs(
    list: Vec<InputFile>,
    key: &str,
    duration_s: f64,
) -> Result<Vec<TimedInput>, ParamError> {
    let mut out: Vec<TimedInput> = Vec::new();
    for (i, x) in list.into_iter().enumerate() {
        let at = |field: &str| format!("{key}[{i}].{field}");
        let err = |field: &str, message: &str| ParamError {
            path: at(field),
            message: message.into(),
        };
        if !(x.t_s.is_finite() && x.t_s >= 0.0 && x.t_s < duration_s) {
            return Err(err("t_s", "must be in [0, duration_s)"));
        }
        if out.last().is_some_and(|q| x.t_s < q.t_s) {
            return Err(err("t_s", &format!("{key} must be sorted by time")));
        }
        if key == "perturbations" {
            let other = [
                ("psi", x.psi.is_some()),
                ("ramp_s", x.ramp_s.is_some()),
                ("first_step", x.first_step.is_some()),
            ];
            if let Some((field, _)) = other.iter().find(|(_, given)| *given) {
                return Err(err(
                    field,
                    "not a field of a perturbation (a push; see `inputs`)",
                ));
            }
            if x.body.is_none() {
                return Err(err("body", "missing: the body to push"));
            }
        }
        let t_s = x.t_s;
        let input = x.input().map_err(|e| err(e.field, &e.message))?;
        out.push(TimedInput { t_s, input });
    }
    Ok(out)
}

fn default_params() -> serde_json::Value {
    crate::params::DEFAULT_SET.into()
}
fn default_warmup() -> f64 {
    DEFAULT_WARMUP_S
}
fn default_first_step_at() -> Option<f64> {
    Some(DEFAULT_FIRST_STEP_AT)
}

/// Longest run a protocol file may ask for (s).
pub const MAX_DURATION_S: f64 = 3600.0;

impl Experiment {
    /// Parse and check a protocol file; the error names the offending field.
    pub fn from_json(text: &str) -> Result<Self, ParamError> {
        let mut f: ExperimentFile = parse_json(text)?;
        check_header(&f)?;
        let params = params_source(std::mem::take(&mut f.params))?;
        let mut protocol = Protocol {
            psi_schedule: schedule(&f)?,
            psi_ramp_s: f.psi_ramp_s,
            duration_s: f.duration_s,
            warmup_s: f.warmup_s,
            first_leg: f.first_leg,
            first_step_at_s: f.first_step_at_s,
            perturbations: Vec::new(),
            inputs: Vec::new(),
        };
        protocol.validate()?;
        protocol.perturbations = timed_inputs(f.perturbations, "perturbations", f.duration_s)?
            .into_iter()
            .map(|x| match x.input {
                Input::Push { body, push } => TimedPush {
                    t_s: x.t_s,
                    body,
                    push,
                },
                _ => unreachable!("a perturbation is a push (checked)"),
            })
            .collect();
        protocol.inputs = timed_inputs(f.inputs, "inputs", f.duration_s)?;
        Ok(Experiment {
            name: f.name,
            version: f.version,
            description: f.description,
            params,
            dt_s: f.dt_s,
            protocol,
            sweep_psi: f.sweep_psi,
        })
    }

    /// The experiment in its file's shape: `from_json` of its text gives it back.
    pub fn to_json(&self) -> serde_json::Value {
        let p = &self.protocol;
        let mut v = serde_json::json!({
            "name": self.name,
            "version": self.version,
            "description": self.description,
            "params": self.params,
            "duration_s": p.duration_s,
            "warmup_s": p.warmup_s,
            "first_leg": p.first_leg,
            "first_step_at_s": p.first_step_at_s,
            "psi_ramp_s": p.psi_ramp_s,
            "perturbations": p.perturbations,
            "inputs": p.inputs,
        });
        let m = v.as_object_mut().expect("an object");
        if let Some(dt) = self.dt_s {
            m.insert("dt_s".into(), dt.into());
        }
        match &self.sweep_psi {
            Some(values) => m.insert("sweep_psi".into(), serde_json::json!(values)),
            None => m.insert("psi_schedule".into(), serde_json::json!(p.psi_schedule)),
        };
        v
    }

    /// The runs it describes: one, or one per swept Psi value.
    pub fn runs(&self) -> Vec<Protocol> {
        match &self.sweep_psi {
            None => vec![self.protocol.clone()],
            Some(values) => values
                .iter()
                .map(|&psi| Protocol {
                    psi_schedule: vec![(0.0, psi)],
                    ..self.protocol.clone()
                })
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A shipped protocol's text by name.
    fn embedded(name: &str) -> Option<&'static str> {
        EMBEDDED.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
    }

    fn figures_of(speed: f64, lag: f64, period: f64, aep: f64, pep: f64) -> Figures {
        let leg = LegSummary {
            steps: 10,
            mean: StepFigures {
                stance_s: 0.6 * period,
                swing_s: 0.4 * period,
                period_s: period,
                duty: 0.6,
                aep_m: aep,
                pep_m: pep,
                support_length_m: aep - pep,
                lift_delay_s: 0.01,
                clearance_m: 0.02,
            },
        };
        Figures {
            speed_m_s: speed,
            phase_lag: Some(lag),
            legs: Legs {
                left: leg,
                right: leg,
            },
        }
    }

    #[test]
    fn deviation_by_hand() {
        let r = figures_of(0.5, 0.98, 0.5, 0.04, -0.12);
        let d = figures_of(0.51, 0.02, 0.5, 0.0416, -0.12).deviation(&r);
        assert!((d.speed - 0.02).abs() < 1e-12);
        // The lag wraps: 0.02 is 0.04 cycles from 0.98.
        assert!((d.phase_lag - 0.04).abs() < 1e-12);
        // AEP relative to the 16 cm step length.
        assert!((d.aep - 0.01).abs() < 1e-12);
        assert_eq!((d.period, d.pep), (0.0, 0.0));
        assert_eq!(d.worst().0, "phase_lag");
        let mut none = r.clone();
        none.legs.right.steps = 0;
        assert_eq!(none.deviation(&r).worst().1, f64::INFINITY);
    }

    #[test]
    fn schedule_parses_and_rejects() {
        assert_eq!(
            Protocol::parse_schedule("0:0.1, 10:0.4,20:0.1").unwrap(),
            vec![(0.0, 0.1), (10.0, 0.4), (20.0, 0.1)]
        );
        assert!(Protocol::parse_schedule("5:0.1").is_err());
        assert!(Protocol::parse_schedule("0:0.1,0:0.2").is_err());
        assert!(Protocol::parse_schedule("0:1.5").is_err());
        assert!(Protocol::parse_schedule("0:x").is_err());
        assert!(Protocol::parse_schedule("").is_err());
    }

    #[test]
    fn segments_cover_the_run() {
        let p = Protocol {
            psi_schedule: vec![(0.0, 0.1), (10.0, 0.4), (20.0, 0.1)],
            ..Protocol::constant(0.1, 30.0)
        };
        assert_eq!(
            p.segments(),
            vec![(0.0, 10.0, 0.1), (10.0, 20.0, 0.4), (20.0, 30.0, 0.1)]
        );
    }

    fn parse_err(text: &str) -> ParamError {
        Experiment::from_json(text).unwrap_err()
    }

    const BASE: &str = r#""name": "t", "version": 1, "description": "d", "duration_s": 10"#;

    #[test]
    fn shipped_protocols_parse() {
        for (_, text) in EMBEDDED {
            let e = Experiment::from_json(text).unwrap();
            assert!(!e.runs().is_empty(), "{}", e.name);
        }
        let sweep = Experiment::from_json(embedded("sweep").unwrap()).unwrap();
        let runs = sweep.runs();
        assert_eq!(runs.len(), 11);
        assert_eq!(runs[0].psi_schedule, vec![(0.0, 0.05)]);
        assert_eq!(runs[10].psi_schedule, vec![(0.0, 0.55)]);
        let perturb = Experiment::from_json(embedded("perturb").unwrap()).unwrap();
        assert_eq!(
            perturb.protocol.perturbations[0],
            TimedPush {
                t_s: 15.0,
                body: "pelvis".into(),
                push: Push::Impulse {
                    impulse: [0.5, 0.0]
                }
            }
        );
    }

    #[test]
    fn defaults_fill_what_a_file_leaves_out() {
        let e =
            Experiment::from_json(&format!(r#"{{{BASE}, "psi_schedule": [[0, 0.2]]}}"#)).unwrap();
        assert_eq!(
            e.params,
            ParamsSource::Named(crate::params::DEFAULT_SET.into())
        );
        assert_eq!(e.protocol.warmup_s, 5.0);
        assert_eq!(e.protocol.first_leg, Leg::Left);
        assert_eq!(e.protocol.first_step_at_s, Some(DEFAULT_FIRST_STEP_AT));
        assert!(e.protocol.perturbations.is_empty() && e.sweep_psi.is_none());
    }

    #[test]
    fn bad_protocols_name_the_field() {
        let cases = [
            (r#"{"name": "t"}"#.to_string(), "version"),
            (format!(r#"{{{BASE}, "psi_schedule": [[0, 0.2]], "colour": 1}}"#), "colour"),
            (format!(r#"{{{BASE}, "psi_schedule": [[0, 0.2]], "first_leg": "middle"}}"#), "first_leg"),
            (format!(r#"{{{BASE}, "psi_schedule": [[0, 0.2], [0, 0.3]]}}"#), "psi_schedule[1]"),
            (format!(r#"{{{BASE}, "psi_schedule": [[1, 0.2]]}}"#), "psi_schedule[0]"),
            (format!(r#"{{{BASE}, "psi_schedule": [[0, 1.2]]}}"#), "psi_schedule[0]"),
            (format!(r#"{{{BASE}, "psi_schedule": [[0, "x"]]}}"#), "psi_schedule[0][1]"),
            (format!(r#"{{{BASE}}}"#), "psi_schedule"),
            (format!(r#"{{{BASE}, "psi_schedule": [[0, 0.2]], "sweep_psi": [0.1]}}"#), "sweep_psi"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1, -0.1]}}"#), "sweep_psi[1]"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "warmup_s": -1}}"#), "warmup_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "dt_s": 0}}"#), "dt_s"),
            (r#"{"name": "a b", "version": 1, "description": "d", "duration_s": 1, "sweep_psi": [0.1]}"#.to_string(), "name"),
            (r#"{"name": "t", "version": 1, "description": "d", "duration_s": -1, "sweep_psi": [0.1]}"#.to_string(), "duration_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "perturbations": [{{"t_s": 1, "body": "tail", "impulse": [0.1, 0]}}]}}"#), "perturbations[0].body"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "perturbations": [{{"t_s": 1, "body": "pelvis", "impulse": [9, 0]}}]}}"#), "perturbations[0].impulse"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "perturbations": [{{"t_s": 1, "body": "pelvis", "force": [1, 0]}}]}}"#), "perturbations[0].duration_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "perturbations": [{{"t_s": 11, "body": "pelvis", "impulse": [0.1, 0]}}]}}"#), "perturbations[0].t_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "perturbations": [{{"t_s": 2, "body": "pelvis", "impulse": [0.1, 0]}}, {{"t_s": 1, "body": "spine", "impulse": [0.1, 0]}}]}}"#), "perturbations[1].t_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "perturbations": [{{"t_s": 1, "body": "pelvis", "impulse": [0.1, 0], "when": 3}}]}}"#), "perturbations[0].when"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "perturbations": [{{"t_s": 1, "body": "pelvis", "psi": 0.3}}]}}"#), "perturbations[0].psi"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "perturbations": [{{"t_s": 1, "impulse": [0.1, 0]}}]}}"#), "perturbations[0].body"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 1, "psi": 2}}]}}"#), "inputs[0].psi"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 1, "psi": 0.2, "ramp_s": -1}}]}}"#), "inputs[0].ramp_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 1, "first_step": "middle"}}]}}"#), "inputs[0].first_step"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 1, "psi": 0.2, "first_step": "left"}}]}}"#), "inputs[0].psi"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 1}}]}}"#), "inputs[0].psi"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 1, "body": "tail", "impulse": [0.1, 0]}}]}}"#), "inputs[0].body"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 1, "body": "pelvis", "force": [1, 0]}}]}}"#), "inputs[0].duration_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 12, "first_step": "left"}}]}}"#), "inputs[0].t_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "inputs": [{{"t_s": 2, "psi": 0.1}}, {{"t_s": 1, "psi": 0.2}}]}}"#), "inputs[1].t_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "first_step_at_s": -1}}"#), "first_step_at_s"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "params": 3}}"#), "params"),
            (format!(r#"{{{BASE}, "sweep_psi": [0.1], "params": {{"name": "x", "base": "tuned", "colour": 1}}}}"#), "params.colour"),
        ];
        for (text, field) in cases {
            let e = parse_err(&text);
            assert_eq!(e.path, field, "{text}: {e}");
            assert!(!e.message.is_empty());
        }
        assert!(parse_err("{not json").message.contains("invalid JSON"));
    }

    #[test]
    fn perturbations_apply_at_their_time() {
        let p = Protocol {
            perturbations: vec![TimedPush {
                t_s: 0.3,
                body: "pelvis".into(),
                push: Push::Impulse {
                    impulse: [0.5, 0.0],
                },
            }],
            ..Protocol::constant(0.25, 0.5)
        };
        let mut seen = Vec::new();
        experiment_run(&p, |sim, events| {
            for e in events {
                if let crate::Event::Push { t, body, .. } = e {
                    seen.push((*t, *body, sim.time()));
                }
            }
        });
        assert_eq!(seen.len(), 1);
        assert!((seen[0].0 - 0.3).abs() < 1e-9 && seen[0].1 == "pelvis");
    }

    #[test]
    fn inputs_are_the_schedule_in_general_form() {
        // The same run written with the schedule's fields and as a command log of inputs.
        let fields = format!(
            r#"{{{BASE}, "psi_schedule": [[0, 0.2], [1.5, 0.4]], "psi_ramp_s": 0.5,
                "first_leg": "right", "first_step_at_s": 0.05,
                "perturbations": [{{"t_s": 2, "body": "pelvis", "impulse": [0.2, 0]}}]}}"#
        );
        let log = format!(
            r#"{{{BASE}, "psi_schedule": [[0, 0.2]], "first_step_at_s": null, "inputs": [
                {{"t_s": 0.05, "first_step": "right"}},
                {{"t_s": 1.5, "psi": 0.4, "ramp_s": 0.5}},
                {{"t_s": 2, "body": "pelvis", "impulse": [0.2, 0]}}]}}"#
        );
        let a = Experiment::from_json(&fields).unwrap().protocol;
        let b = Experiment::from_json(&log).unwrap().protocol;
        assert_eq!(b.first_step_at_s, None);
        assert_eq!(a.timeline(), b.timeline());
        let p = ParamSet::named("tuned").unwrap();
        let run_of = |p0: &Protocol| {
            let r = run(
                p.clone(),
                None,
                &Protocol {
                    duration_s: 4.0,
                    warmup_s: 1.0,
                    ..p0.clone()
                },
                |_, _| (),
            )
            .unwrap()
            .1;
            assert!(r.figures.legs.left.steps > 2, "{r:?}");
            (r.figures, r.mechanics, r.steps_simulated, r.fallen)
        };
        assert_eq!(run_of(&a), run_of(&b));
        // Without its first step the log's run stands: no steps at all.
        let standing = Protocol {
            inputs: b.inputs[1..].to_vec(),
            duration_s: 4.0,
            warmup_s: 1.0,
            ..b
        };
        let r = run(p, None, &standing, |_, _| ()).unwrap().1;
        assert_eq!(r.figures.legs.left.steps + r.figures.legs.right.steps, 0);
    }

    #[test]
    fn a_file_written_reads_back_the_same() {
        let inline = format!(
            r#"{{{BASE}, "psi_schedule": [[0, 0.2]], "first_step_at_s": null, "dt_s": 0.00025,
                    "inputs": [{{"t_s": 0.05, "first_step": "right"}}, {{"t_s": 1, "psi": 0.4, "ramp_s": 0.5}},
                    {{"t_s": 2, "body": "spine", "force": [1, 0], "duration_s": 0.5}}]}}"#
        );
        let texts = EMBEDDED.iter().map(|(_, t)| *t).chain([inline.as_str()]);
        for text in texts {
            let e = Experiment::from_json(text).unwrap();
            let again = Experiment::from_json(&e.to_json().to_string()).unwrap();
            assert_eq!(again, e);
        }
    }

    #[test]
    fn a_set_inline_or_by_name() {
        let tuned = ParamSet::named("tuned").unwrap();
        assert_eq!(
            ParamsSource::of(&tuned),
            ParamsSource::Named("tuned".into())
        );
        let (path, mut damping) = tuned
            .leaves()
            .into_iter()
            .find(|(k, _)| k == "body.joints.damping")
            .unwrap();
        damping.value *= 0.5;
        let changed = tuned.with_values(&[(path, damping)]).unwrap();
        assert_eq!(
            ParamsSource::of(&changed),
            ParamsSource::Inline(Box::new(changed.clone()))
        );
        let inline = format!(
            r#"{{{BASE}, "sweep_psi": [0.1], "params": {}}}"#,
            serde_json::to_string(&tuned).unwrap()
        );
        assert_eq!(
            Experiment::from_json(&inline).unwrap().params,
            ParamsSource::Inline(Box::new(tuned))
        );
    }

    fn experiment_run(p: &Protocol, on_step: impl FnMut(&Simulation, &[crate::Event])) {
        run(ParamSet::named("tuned").unwrap(), None, p, on_step).unwrap();
    }
}

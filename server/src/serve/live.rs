//! The live simulation loop: one OS thread owns the [`Simulation`], steps it at a fixed dt
//! paced to wall time, applies commands at step boundaries (so a run driven by the API is
//! reproducible from its command log), publishes the latest snapshot (watch) and
//! broadcasts events.

use felis_sim::experiment::{self, Experiment, Legs, ParamsSource, Protocol, TimedInput};
use felis_sim::sim::InputError;
use felis_sim::{
    Event, Input, Leg, LegSummary, ParamSet, Phase, Push, Simulation, Status, Step, MUSCLES,
    SYNERGIES,
};
use serde::Serialize;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc, oneshot, watch};

use crate::output::rerun_log::{self, About, Logger, Tracing};
use crate::serve::bounds;
use rerun::external::re_log;

/// When `felis serve` evokes the first step by itself (simulated s): the same early start
/// as headless runs. (After 0.5 s of standing the tuned set falls on its first step: the
/// stance synergy has pushed both legs back by then.)
pub const AUTO_START_S: f64 = felis_sim::experiment::DEFAULT_FIRST_STEP_AT;

/// Simulated seconds per wall second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    Factor(f64),
    /// As fast as the machine allows.
    Max,
}

/// A number, or the string "max".
impl Serialize for Rate {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Rate::Factor(x) => s.serialize_f64(*x),
            Rate::Max => s.serialize_str("max"),
        }
    }
}

/// A number in [`RATE_RANGE`], or "max".
impl utoipa::PartialSchema for Rate {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, Type};
        OneOfBuilder::new()
            .item(
                ObjectBuilder::new()
                    .schema_type(Type::Number)
                    .minimum(Some(RATE_RANGE.0))
                    .maximum(Some(RATE_RANGE.1)),
            )
            .item(
                ObjectBuilder::new()
                    .schema_type(Type::String)
                    .enum_values(Some(["max"])),
            )
            .description(Some("simulated seconds per wall second, or \"max\""))
            .into()
    }
}

impl utoipa::ToSchema for Rate {}

/// Bounds of `Rate::Factor`.
pub const RATE_RANGE: (f64, f64) = (0.01, 100.0);

#[derive(Debug, Clone)]
pub enum Command {
    /// Psi, a first step or a push: the inputs the session log keeps.
    Input(Input),
    Pause,
    Resume,
    /// Start again from a simulation built (and probed) off the loop: the loop only swaps
    /// it in.
    Reset(Box<Prepared>),
    SetRate(Rate),
    /// Start recording to an `.rrd` file (`name` is its validated plain name).
    StartRecording {
        name: String,
        path: std::path::PathBuf,
    },
    StopRecording,
}

/// Why a command was refused.
#[derive(Debug, Clone, PartialEq)]
pub enum CommandError {
    /// A bad value (the field is named).
    Input(InputError),
    /// Valid, but not now (a recording in progress, a name taken, nothing to stop).
    Conflict(String),
    /// The recordings folder cannot take a recording (not writable, or too little space).
    Storage(String),
    /// Too many pushes in flight (the field is named): wait for them to act.
    TooMany(InputError),
}

impl std::fmt::Display for CommandError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CommandError::Input(e) | CommandError::TooMany(e) => write!(f, "{e}"),
            CommandError::Conflict(m) | CommandError::Storage(m) => write!(f, "{m}"),
        }
    }
}

impl From<InputError> for CommandError {
    fn from(e: InputError) -> Self {
        CommandError::Input(e)
    }
}

/// What a command answers: the step at which it applied, or why it was refused.
pub type Reply = Result<u64, CommandError>;

/// A new simulation and its set, built before it reaches the loop ([`Command::Reset`]):
/// building (and probing) a set never holds up the loop.
#[derive(Clone)]
pub struct Prepared {
    sim: Simulation,
    params: ParamSet,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Prepared({})", self.params.name)
    }
}

impl Prepared {
    pub fn new(params: ParamSet) -> Result<Self, felis_sim::ParamError> {
        Ok(Prepared {
            sim: live_sim(&params)?,
            params,
        })
    }

    pub fn sim(&self) -> &Simulation {
        &self.sim
    }
}

// Built on a blocking thread of the HTTP runtime, run on the loop's.
const _: fn() = || {
    fn send<T: Send>() {}
    send::<Prepared>();
};

/// A loop that has not shown progress for this long (wall time) while it should step is
/// stuck: `/healthz` says so. The longest pause between steps of a healthy loop is a step
/// at the lowest rate (5 ms / 0.01 = 0.5 s).
pub const STALE_AFTER: Duration = Duration::from_secs(2);

/// What the loop tells `/healthz` and `/readyz`: when it last made progress (stepped, or
/// had nothing to step: paused or fallen), and whether it is stepping.
#[derive(Debug)]
pub struct Heartbeat {
    base: Instant,
    /// Milliseconds since `base` of the last progress.
    at_ms: std::sync::atomic::AtomicU64,
    stepping: std::sync::atomic::AtomicBool,
}

/// The loop as `/healthz` and `/readyz` see it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopHealth {
    /// Stepping in time.
    Stepping,
    /// Alive, with nothing to step (paused or fallen).
    Idle,
    /// No progress for longer than [`STALE_AFTER`].
    Stuck,
}

impl Heartbeat {
    fn new() -> Self {
        Heartbeat {
            base: Instant::now(),
            at_ms: 0.into(),
            stepping: true.into(),
        }
    }

    /// The loop made progress at `now`; `stepping`: it is expected to go on stepping.
    fn beat_at(&self, now: Instant, stepping: bool) {
        use std::sync::atomic::Ordering::Relaxed;
        let ms = now.saturating_duration_since(self.base).as_millis() as u64;
        self.at_ms.store(ms, Relaxed);
        self.stepping.store(stepping, Relaxed);
    }

    pub fn health_at(&self, now: Instant) -> LoopHealth {
        use std::sync::atomic::Ordering::Relaxed;
        let at = self.base + Duration::from_millis(self.at_ms.load(Relaxed));
        if now.saturating_duration_since(at) > STALE_AFTER {
            LoopHealth::Stuck
        } else if self.stepping.load(Relaxed) {
            LoopHealth::Stepping
        } else {
            LoopHealth::Idle
        }
    }

    /// Wall time since the last progress.
    pub fn age(&self) -> Duration {
        let at = self.base
            + Duration::from_millis(self.at_ms.load(std::sync::atomic::Ordering::Relaxed));
        at.elapsed()
    }

    pub fn health(&self) -> LoopHealth {
        self.health_at(Instant::now())
    }
}

/// One leg's state for the API.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct LegState {
    pub phase: Phase,
    /// Active synergies among LO, SW, TD, ST.
    pub synergies: Vec<&'static str>,
    pub contact: bool,
    /// Hip, knee, ankle (deg, the paper's angles).
    pub joints_deg: [f64; 3],
    /// Activations of IP, AB, PB, VL, Gas, TA, Sol.
    pub activations: [f64; 7],
    pub muscles: [&'static str; 7],
}

/// The latest state, as `GET /api/state` returns it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct State {
    pub t: f64,
    pub step: u64,
    pub psi: f64,
    pub rate: Rate,
    pub paused: bool,
    /// The name of the recording in progress.
    pub recording: Option<String>,
    pub fallen: bool,
    pub status: Status,
    pub support_x: f64,
    pub support_speed: f64,
    pub params: String,
    pub legs: Legs<LegState>,
    pub figure: Figure,
    /// The last perturbation applied since the start or the last reset.
    pub perturbation: Option<Perturbation>,
    /// The last recording the server stopped by itself (not a client), and why; cleared
    /// when a recording starts.
    pub recording_stopped: Option<RecordingStopped>,
}

/// A recording the server stopped by itself: the file holds everything up to `t`.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct RecordingStopped {
    pub name: String,
    pub reason: String,
    /// Simulated time and step of the last data in the file.
    pub t: f64,
    pub step: u64,
}

/// The recordings the server stopped by itself, by name.
pub type StoppedRecordings = Arc<Mutex<std::collections::BTreeMap<String, RecordingStopped>>>;

/// What the event stream carries: the simulation's events and the server's own.
#[derive(Debug, Clone, Serialize)]
#[serde(untagged)]
pub enum LiveEvent {
    Sim(Event),
    Server(ServerEvent),
}

#[derive(Debug, Clone, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ServerEvent {
    RecordingStopped(RecordingStopped),
}

/// A recording stops once its folder has less free space than this share of the space
/// needed to start one (`--min-free-mb`), so the file is closed whole before the disk
/// fills.
const STOP_RECORDING_FREE_SHARE: u64 = 2;
/// A live recording's data reaches its file at least this often (wall time): half the
/// documented bound on what a SIGKILL loses (0.5 s), the other half for the writer thread's
/// own lag on a loaded machine.
pub const RECORDING_FLUSH_EVERY: Duration = Duration::from_millis(250);
/// How often (wall time) the loop checks the recording's free space.
const STORAGE_CHECK_EVERY: Duration = Duration::from_millis(250);

/// The stick figure as the dashboard's canvas draws it (m, world: x forward, y up), the
/// same points the Rerun logger draws.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Figure {
    /// The front support's hinge, where the spine rides on its wheels.
    pub support: [f64; 2],
    /// The hip, at the back of the pelvis: the trunk is the line support -> hip.
    pub hip: [f64; 2],
    /// Hip, knee, ankle and toe of each leg.
    #[schema(value_type = Legs<Vec<Vec<f64>>>)]
    pub legs: Legs<[[f64; 2]; 4]>,
    /// The ground's height (the rig's frame puts it at y = 0).
    pub ground_y: f64,
}

/// A perturbation as applied, so clients (the dashboard's arrow, tests) can see it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Perturbation {
    pub body: String,
    /// `impulse` (N s) or `force` (N).
    pub kind: &'static str,
    pub vector: [f64; 2],
    /// A force's duration (s); none for an impulse.
    pub duration_s: Option<f64>,
    /// Simulated time and step at which it applied.
    pub t: f64,
    pub step: u64,
    /// The point it acts at (m, world) when it applied.
    pub at: [f64; 2],
}

/// Gait metrics so far, as `GET /api/metrics` returns them.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct Metrics {
    pub t: f64,
    /// Figures over the whole run after the first 2 s (from the start until the run is
    /// longer than that).
    pub since_s: f64,
    pub speed_m_s: f64,
    pub phase_lag: Option<f64>,
    pub legs: Legs<LegSummary>,
    /// The last few completed steps of each leg.
    pub recent: Legs<Vec<Step>>,
    /// Joint-limit shares and muscle loads since the run began.
    pub mechanics: felis_sim::mechanics::MechanicsReport,
}

/// What ran since the start or the last reset, replayable: the parameter set, the Psi it
/// began with and every input with the step it applied at. The log is append-only and
/// shared; a snapshot sees its first `len` inputs, so a snapshot's state and log agree.
#[derive(Debug, Clone)]
pub struct Session {
    pub params: Arc<ParamSet>,
    psi: f64,
    dt: f64,
    log: Arc<Mutex<Vec<(u64, Input)>>>,
    len: usize,
}

/// A session keeps at most this many inputs (about 10 MB); beyond, it cannot be replayed
/// (10 commands a second fill it in about 3 hours; a reset starts a new session).
pub const MAX_SESSION_INPUTS: usize = 100_000;

impl Session {
    /// A new session of `sim`, whose set is `params`.
    fn new(sim: &Simulation, params: ParamSet) -> Self {
        Session {
            params: Arc::new(params),
            psi: sim.psi(),
            dt: sim.dt(),
            log: Arc::default(),
            len: 0,
        }
    }

    fn record(&mut self, step: u64, input: Input) {
        if self.len <= MAX_SESSION_INPUTS {
            // One more than the bound marks the log as full.
            self.log.lock().expect("session log").push((step, input));
            self.len += 1;
        }
    }

    /// The session's first `steps` steps as an experiment: `felis run --experiment` of its
    /// file (`Experiment::to_json`) steps through the same states. The gait figures are
    /// taken from [`METRICS_SINCE_S`], as `GET /api/metrics` does.
    pub fn experiment(&self, steps: u64) -> Result<Experiment, String> {
        let dt = self.dt;
        if self.len > MAX_SESSION_INPUTS {
            return Err(format!(
                "the session has more than {MAX_SESSION_INPUTS} inputs; reset to start a new one"
            ));
        }
        let duration_s = steps as f64 * dt;
        let log = self.log.lock().expect("session log");
        let inputs = log[..self.len]
            .iter()
            // An input at the last step has not acted yet.
            .filter(|(step, _)| *step < steps)
            .map(|(step, input)| TimedInput {
                t_s: *step as f64 * dt,
                input: input.clone(),
            })
            .collect();
        let e = Experiment {
            name: "session".into(),
            version: 1,
            description: format!(
                "a live session of felis serve: {steps} steps of {dt} s since the start or the last reset"
            ),
            params: ParamsSource::of(&self.params),
            dt_s: None,
            protocol: Protocol {
                psi_schedule: vec![(0.0, self.psi)],
                psi_ramp_s: 0.0,
                duration_s,
                warmup_s: metrics_since(duration_s),
                first_leg: Leg::Left,
                first_step_at_s: None,
                perturbations: Vec::new(),
                inputs,
            },
            sweep_psi: None,
        };
        // A protocol's own rules, as for a file: a session too short or too long for one is
        // not replayable.
        e.protocol.validate().map_err(|err| {
            format!(
                "not replayable as an experiment: {}: {} (the session has run {duration_s} s)",
                err.path, err.message
            )
        })?;
        Ok(e)
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    pub state: State,
    pub metrics: Metrics,
    /// The session so far (`GET /api/session`, `GET /api/params`).
    #[serde(skip)]
    pub session: Session,
    /// `state` as JSON, serialised once per publication (not once per client request).
    #[serde(skip)]
    pub state_json: Arc<str>,
}

/// The handle the HTTP side holds.
#[derive(Clone)]
pub struct Live {
    /// Set to stop the loop (it closes any recording first).
    pub stop: Arc<std::sync::atomic::AtomicBool>,
    commands: mpsc::Sender<(Command, oneshot::Sender<Reply>)>,
    pub snapshot: watch::Receiver<Arc<Snapshot>>,
    /// Subscribe for gait, fall and server events.
    pub events: broadcast::Sender<LiveEvent>,
    /// The loop's progress, for `/healthz` and `/readyz`.
    pub heartbeat: Arc<Heartbeat>,
    /// The recordings the loop stopped by itself, and why.
    pub stopped: StoppedRecordings,
}

impl Live {
    /// Stop the loop and wait for its thread (it closes any recording first).
    pub fn shut_down(self, thread: std::thread::JoinHandle<()>) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        drop(self);
        let _ = thread.join();
    }

    /// Send a command and wait for the step at which it applied.
    pub async fn send(&self, cmd: Command) -> Result<Reply, &'static str> {
        let (tx, rx) = oneshot::channel();
        self.commands
            .send((cmd, tx))
            .await
            .map_err(|_| "simulation loop stopped")?;
        rx.await.map_err(|_| "simulation loop stopped")
    }
}

/// How the loop starts.
#[derive(Debug, Clone)]
pub struct Options {
    pub params: ParamSet,
    pub psi: f64,
    pub rate: Rate,
    /// Evoke the first step (left leg) after this much simulated standing.
    pub auto_start_s: Option<f64>,
    /// The live Rerun stream (`rerun_log::live`), if any.
    pub rerun: Option<rerun::RecordingStream>,
    /// Record from the start to this file (name, path).
    pub record: Option<(String, std::path::PathBuf)>,
    pub tracing: Tracing,
    /// A recording does not start with less free space than this in its folder.
    pub min_free_bytes: u64,
}

/// Default of [`Options::min_free_bytes`]: a few minutes of recording at the default rates
/// (about 0.15 MB per simulated second).
pub const DEFAULT_MIN_FREE_BYTES: u64 = 64 << 20;

const RECENT: usize = 8;
const METRICS_SINCE_S: f64 = 2.0;

/// Where the metrics' window starts at time `t`: [`METRICS_SINCE_S`], or the start while the
/// run is not longer than that. One rule for the live metrics and the session's replay.
fn metrics_since(t: f64) -> f64 {
    if t > METRICS_SINCE_S {
        METRICS_SINCE_S
    } else {
        0.0
    }
}
/// Snapshots are published at most this often (wall time).
const PUBLISH_EVERY: Duration = Duration::from_millis(10);

fn leg_state(o: &felis_sim::Observation, l: usize) -> LegState {
    let leg = &o.legs[l];
    LegState {
        phase: leg.phase,
        synergies: SYNERGIES
            .iter()
            .zip(leg.synergies)
            .filter(|(_, on)| *on)
            .map(|(n, _)| *n)
            .collect(),
        contact: leg.contact,
        joints_deg: leg.joints.map(f64::to_degrees),
        activations: leg.muscles.map(|m| m.a),
        muscles: MUSCLES,
    }
}

/// What the loop publishes: its state, metrics and session.
fn snapshot(lp: &Loop) -> Snapshot {
    let sim = &lp.sim;
    let o = sim.observe();
    let g = sim.gait();
    let f = experiment::figures(sim, metrics_since(sim.time()), sim.time());
    let recent = |l: usize| {
        let s = g.steps(l);
        s[s.len().saturating_sub(RECENT)..].to_vec()
    };
    let state = State {
        t: o.t,
        step: o.step,
        psi: o.psi,
        rate: lp.rate,
        paused: lp.paused,
        recording: lp.recording(),
        fallen: sim.fallen(),
        status: o.status,
        support_x: o.support.x,
        support_speed: o.support_speed,
        params: sim.params().name.clone(),
        legs: Legs {
            left: leg_state(&o, 0),
            right: leg_state(&o, 1),
        },
        figure: Figure {
            support: [o.support.x, o.support.y],
            hip: o.hip,
            legs: Legs {
                left: o.legs[0].points,
                right: o.legs[1].points,
            },
            ground_y: 0.0,
        },
        perturbation: lp.perturbation.clone(),
        recording_stopped: lp.recording_stopped.clone(),
    };
    Snapshot {
        state_json: serde_json::to_string(&state)
            .expect("a state serialises")
            .into(),
        state,
        session: lp.session.clone(),
        metrics: Metrics {
            t: o.t,
            since_s: metrics_since(o.t),
            speed_m_s: f.speed_m_s,
            phase_lag: f.phase_lag,
            legs: Legs {
                left: f.legs.left,
                right: f.legs.right,
            },
            recent: Legs {
                left: recent(0),
                right: recent(1),
            },
            mechanics: sim.mechanics(),
        },
    }
}

impl Loop {
    /// The loop's state from its options: the simulation and its loggers.
    fn build(opts: &Options) -> anyhow::Result<Self> {
        let sim = new_sim(&opts.params, opts.psi)?;
        let session = Session::new(&sim, opts.params.clone());
        let live_log = match &opts.rerun {
            None => None,
            Some(rec) => Some(Logger::new(
                rec.clone(),
                sim.params(),
                sim.neuron_names(),
                opts.tracing,
                &live_about(),
            )?),
        };
        let file_log = match &opts.record {
            None => None,
            Some((name, path)) => Some(
                open_recording(name, path, &sim, opts.tracing, opts.min_free_bytes)
                    .map_err(|e| anyhow::anyhow!("{e}"))?,
            ),
        };
        Ok(Loop {
            sim,
            tracing: opts.tracing,
            live_log,
            file_log,
            session,
            rate: opts.rate,
            paused: false,
            auto_start_s: opts.auto_start_s,
            evoked: false,
            anchor: (Instant::now(), 0.0),
            min_free_bytes: opts.min_free_bytes,
            perturbation: None,
            recording_stopped: None,
            stopped: StoppedRecordings::default(),
            sdk_errors: re_log::add_log_msg_receiver(re_log::LevelFilter::ERROR),
            storage_checked: Instant::now(),
            impulses_queued: (0, 0),
            forces_until: Vec::new(),
        })
    }
}

/// Start the loop on its own thread. Join the handle after dropping every [`Live`] so
/// that recordings are flushed and closed before the process ends.
pub fn spawn(opts: Options) -> anyhow::Result<(Live, std::thread::JoinHandle<()>)> {
    let lp = Loop::build(&opts)?;
    let (cmd_tx, cmd_rx) = mpsc::channel(64);
    let (snap_tx, snap_rx) = watch::channel(Arc::new(lp.snapshot()));
    let (ev_tx, _) = broadcast::channel(1024);
    let events = ev_tx.clone();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let heartbeat = Arc::new(Heartbeat::new());
    let stopped = lp.stopped.clone();
    let ch = Channels {
        commands: cmd_rx,
        snapshots: snap_tx,
        events: ev_tx,
        stop: stop.clone(),
        heartbeat: heartbeat.clone(),
    };
    let handle = std::thread::Builder::new()
        .name("felis-sim".into())
        .spawn(move || run(lp, ch))?;
    Ok((
        Live {
            stop,
            commands: cmd_tx,
            snapshot: snap_rx,
            events,
            heartbeat,
            stopped,
        },
        handle,
    ))
}

/// The live stream's name in the viewer.
fn live_about() -> About {
    About {
        name: "felis serve (live)".into(),
        experiment: None,
    }
}

/// A recording made through the API or `--record`.
fn recording_about(name: &str) -> About {
    About {
        name: format!("felis serve: {name}"),
        experiment: None,
    }
}

/// An open recording: its name and its logger.
/// A recording in progress.
struct Recording {
    name: String,
    path: std::path::PathBuf,
    logger: Logger,
}

fn open_recording(
    name: &str,
    path: &std::path::Path,
    sim: &Simulation,
    tracing: Tracing,
    min_free_bytes: u64,
) -> Result<Recording, CommandError> {
    let fail = |e: &dyn std::fmt::Display| {
        CommandError::Storage(format!("cannot record to {}: {e}", path.display()))
    };
    if path.exists() {
        return Err(CommandError::Conflict(format!(
            "a recording named `{name}` exists already"
        )));
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| fail(&e))?;
        let free = free_bytes(dir).map_err(|e| fail(&e))?;
        if free < min_free_bytes {
            return Err(fail(&format!(
                "only {} MB free, {} MB needed to start a recording",
                free >> 20,
                min_free_bytes >> 20
            )));
        }
    }
    // Probe writability first: rerun's file sink reports I/O errors only on its own thread.
    std::fs::File::create(path).map_err(|e| fail(&e))?;
    let rec = rerun_log::file_stream(
        path,
        &format!("felis-live-{name}"),
        Some(RECORDING_FLUSH_EVERY),
    )
    .map_err(|e| fail(&e))?;
    let logger = Logger::new(
        rec,
        sim.params(),
        sim.neuron_names(),
        tracing,
        &recording_about(name),
    )
    .map_err(|e| fail(&e))?;
    Ok(Recording {
        name: name.to_string(),
        path: path.to_path_buf(),
        logger,
    })
}

/// Bytes available to this user on the file system holding `dir`.
fn free_bytes(dir: &std::path::Path) -> std::io::Result<u64> {
    let c = std::ffi::CString::new(dir.as_os_str().as_encoded_bytes())
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    // SAFETY: `c` is a valid NUL-terminated path and `st` a plain-old-data out value.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    if unsafe { libc::statvfs(c.as_ptr(), &mut st) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(st.f_bavail as u64 * st.f_frsize as u64)
}

/// A simulation for the live loop, which may run for ever: its gait log keeps the last
/// [`RECENT`] steps of each leg and the metrics' windows ([`metrics_since`]) as running
/// sums, so memory stays flat and a publication costs the same at any age of the run.
fn live_sim(params: &ParamSet) -> Result<Simulation, felis_sim::ParamError> {
    let mut sim = Simulation::new(params.clone())?;
    sim.bound_gait(RECENT, &[0.0, METRICS_SINCE_S]);
    Ok(sim)
}

fn new_sim(params: &ParamSet, psi: f64) -> Result<Simulation, felis_sim::ParamError> {
    let mut sim = live_sim(params)?;
    sim.set_psi(psi).map_err(|e| felis_sim::ParamError {
        path: "psi".into(),
        message: e.message,
    })?;
    Ok(sim)
}

struct Loop {
    sim: Simulation,
    tracing: Tracing,
    live_log: Option<Logger>,
    file_log: Option<Recording>,
    /// The one owner of the running parameter set and of the command log.
    session: Session,
    rate: Rate,
    paused: bool,
    auto_start_s: Option<f64>,
    evoked: bool,
    /// Wall time and sim time at the last change of pacing.
    anchor: (Instant, f64),
    min_free_bytes: u64,
    perturbation: Option<Perturbation>,
    recording_stopped: Option<RecordingStopped>,
    /// Every recording the server stopped by itself since it started, by name (shared
    /// with the API's list of recordings).
    stopped: StoppedRecordings,
    /// Errors logged by Rerun's SDK: its file sink reports a failed write only there.
    sdk_errors: re_log::Receiver<re_log::LogMsg>,
    /// When the recording's free space was last checked.
    storage_checked: Instant,
    /// Impulses queued for the next step: (the step they wait for, how many).
    impulses_queued: (u64, usize),
    /// When each force applied acts until (simulated s).
    forces_until: Vec<f64>,
}

impl Loop {
    fn apply(&mut self, cmd: Command) -> Reply {
        let step = self.sim.step_count();
        match cmd {
            Command::Input(input) => self.input(input)?,
            Command::Pause => self.paused = true,
            Command::Resume => {
                self.paused = false;
                self.reanchor();
            }
            Command::Reset(prepared) => {
                let Prepared { mut sim, params } = *prepared;
                // The Psi of this moment (a ramp may have moved it since the build).
                sim.set_psi(self.sim.psi())?;
                self.sim = sim;
                self.session = Session::new(&self.sim, params);
                self.impulses_queued = (0, 0);
                self.forces_until.clear();
                if let Some(l) = &mut self.live_log {
                    l.restart(&self.sim, &live_about());
                }
                if let Some(r) = &mut self.file_log {
                    r.logger.restart(&self.sim, &recording_about(&r.name));
                }
                self.evoked = false;
                self.perturbation = None;
                self.reanchor();
            }
            Command::SetRate(rate) => {
                self.rate = rate;
                self.reanchor();
            }
            Command::StartRecording { name, path } => {
                if let Some(current) = &self.file_log {
                    return Err(CommandError::Conflict(format!(
                        "already recording `{}`; stop it first",
                        current.name
                    )));
                }
                self.file_log = Some(open_recording(
                    &name,
                    &path,
                    &self.sim,
                    self.tracing,
                    self.min_free_bytes,
                )?);
                self.recording_stopped = None;
                self.stopped.lock().expect("not poisoned").remove(&name);
            }
            Command::StopRecording => {
                let Some(Recording { logger, .. }) = self.file_log.take() else {
                    return Err(CommandError::Conflict("no recording in progress".into()));
                };
                // Flushed, then closed (footer written) when the stream drops.
                logger.flush();
            }
        }
        Ok(step)
    }

    /// Apply an input now, and log it in the session at this step.
    fn input(&mut self, input: Input) -> Result<(), CommandError> {
        if let Input::Push { push, .. } = &input {
            self.check_in_flight(push)?;
        }
        self.sim.apply(&input)?;
        let t = self.sim.time();
        match &input {
            Input::Push {
                push: Push::Impulse { .. },
                ..
            } => self.impulses_queued.1 += 1,
            Input::Push {
                push: Push::Force { duration_s, .. },
                ..
            } => self.forces_until.push(t + duration_s),
            _ => {}
        }
        match &input {
            Input::FirstStep { .. } => self.evoked = true,
            Input::Push { body, push } => {
                self.perturbation = Some(self.applied(body.clone(), *push))
            }
            Input::Psi { .. } => {}
        }
        self.session.record(self.sim.step_count(), input);
        Ok(())
    }

    /// Refuse a push beyond [`bounds::MAX_QUEUED_IMPULSES`] impulses waiting for the next
    /// step or [`bounds::MAX_ACTIVE_FORCES`] forces acting.
    fn check_in_flight(&mut self, push: &Push) -> Result<(), CommandError> {
        let (step, t) = (self.sim.step_count(), self.sim.time());
        if self.impulses_queued.0 != step {
            self.impulses_queued = (step, 0);
        }
        // As the simulation drops them: a force acts while its end is after the time.
        self.forces_until.retain(|until| *until > t);
        let refuse =
            |field, message: String| Err(CommandError::TooMany(InputError { field, message }));
        match push {
            Push::Impulse { .. } if self.impulses_queued.1 >= bounds::MAX_QUEUED_IMPULSES => {
                refuse(
                    "impulse",
                    format!(
                        "{} impulses wait for the next step already (at most {}{})",
                        self.impulses_queued.1,
                        bounds::MAX_QUEUED_IMPULSES,
                        if self.paused {
                            "; the loop is paused"
                        } else {
                            ""
                        }
                    ),
                )
            }
            Push::Force { .. } if self.forces_until.len() >= bounds::MAX_ACTIVE_FORCES => refuse(
                "force",
                format!(
                    "{} forces act already (at most {}); the next ends at t = {} s",
                    self.forces_until.len(),
                    bounds::MAX_ACTIVE_FORCES,
                    self.forces_until
                        .iter()
                        .cloned()
                        .fold(f64::INFINITY, f64::min)
                ),
            ),
            _ => Ok(()),
        }
    }

    fn applied(&self, body: String, push: Push) -> Perturbation {
        let (kind, vector, duration_s) = match push {
            Push::Impulse { impulse } => ("impulse", impulse, None),
            Push::Force { force, duration_s } => ("force", force, Some(duration_s)),
        };
        Perturbation {
            // The body was checked when the command applied, so the point exists.
            at: self
                .sim
                .push_point(&body)
                .unwrap_or_else(|| self.sim.observe().hip),
            body,
            kind,
            vector,
            duration_s,
            t: self.sim.time(),
            step: self.sim.step_count(),
        }
    }

    /// Run `f` on each active Rerun logger (live stream, recording file).
    fn each_logger(&mut self, mut f: impl FnMut(&mut Logger, &Simulation)) {
        let sim = &self.sim;
        for logger in self
            .live_log
            .iter_mut()
            .chain(self.file_log.iter_mut().map(|r| &mut r.logger))
        {
            f(logger, sim);
        }
    }

    fn snapshot(&self) -> Snapshot {
        snapshot(self)
    }

    /// Publish the current snapshot; false once nobody can read it any more.
    fn publish(&self, snapshots: &watch::Sender<Arc<Snapshot>>) -> bool {
        snapshots.send(Arc::new(self.snapshot())).is_ok()
    }

    /// Step `n` times, or fewer once `budget` of wall time has passed (so that the loop
    /// sees its stop flag and commands every few ms however slow a step is): the automatic
    /// first step when due, events out, loggers fed. The steps taken.
    fn advance(&mut self, n: u64, events: &broadcast::Sender<LiveEvent>, budget: Duration) -> u64 {
        let start = Instant::now();
        for i in 0..n {
            if i > 0 && start.elapsed() >= budget {
                return i;
            }
            if let Some(at) = self.auto_start_s {
                if !self.evoked && self.sim.time() >= at {
                    // Accepted by construction.
                    let _ = self.input(Input::FirstStep {
                        first_step: Leg::Left,
                    });
                }
            }
            let evs = self.sim.step();
            for e in evs {
                // No subscribers is fine.
                let _ = events.send(LiveEvent::Sim(*e));
            }
            if self.live_log.is_some() || self.file_log.is_some() {
                let evs = evs.to_vec();
                self.each_logger(|l, sim| l.log(sim, &evs));
            }
        }
        n
    }

    /// Stop the recording if its file could not be written or its folder runs short of
    /// space (see [`STOP_RECORDING_FREE_SHARE`]); true if it did. The reason goes to
    /// stderr, the state, the event stream, the list of recordings and the file's
    /// properties.
    fn guard_storage(&mut self, events: &broadcast::Sender<LiveEvent>) -> bool {
        if self.file_log.is_none() || self.storage_checked.elapsed() < STORAGE_CHECK_EVERY {
            return false;
        }
        self.storage_checked = Instant::now();
        let Some(path) = self.file_log.as_ref().map(|r| r.path.clone()) else {
            return false;
        };
        // The file sink names its file in its messages; errors about other sinks (another
        // server's recording, the live stream) are not this recording's.
        let shown = path.display().to_string();
        let failed = self
            .sdk_errors
            .try_iter()
            .find(|m| m.message.contains(&shown));
        let reserve = self.min_free_bytes / STOP_RECORDING_FREE_SHARE;
        let dir = path.parent().unwrap_or(std::path::Path::new("."));
        let reason = match (failed, free_bytes(dir)) {
            (Some(m), _) => format!("writing the file failed: {}", m.message),
            (None, Ok(free)) if free >= reserve => return false,
            (None, Ok(free)) => format!(
                "the recordings folder is nearly full ({} kB free, the reserve is {} kB)",
                free >> 10,
                reserve >> 10
            ),
            (None, Err(e)) => format!("the recordings folder cannot be read: {e}"),
        };
        let Some(Recording { name, logger, .. }) = self.file_log.take() else {
            return false;
        };
        let stopped = RecordingStopped {
            name,
            reason,
            t: self.sim.time(),
            step: self.sim.step_count(),
        };
        eprintln!(
            "felis: recording `{}` stopped at t = {:.3} s: {}",
            stopped.name, stopped.t, stopped.reason
        );
        logger.mark_stopped(&stopped.reason, stopped.t, stopped.step);
        // Flushed, then closed (footer written) when the stream drops.
        logger.flush();
        drop(logger);
        let _ = events.send(LiveEvent::Server(ServerEvent::RecordingStopped(
            stopped.clone(),
        )));
        self.stopped
            .lock()
            .expect("not poisoned")
            .insert(stopped.name.clone(), stopped.clone());
        self.recording_stopped = Some(stopped);
        true
    }

    fn recording(&self) -> Option<String> {
        self.file_log.as_ref().map(|r| r.name.clone())
    }

    fn reanchor(&mut self) {
        self.anchor = (Instant::now(), self.sim.time());
    }

    /// Steps due now under the pacing (bounded; [`ADVANCE_BUDGET`] bounds their wall time).
    fn due(&self) -> u64 {
        const MAX_BATCH: u64 = 500;
        if self.paused || self.sim.fallen() {
            return 0;
        }
        match self.rate {
            Rate::Max => MAX_BATCH,
            Rate::Factor(r) => {
                let target = self.anchor.1 + r * self.anchor.0.elapsed().as_secs_f64();
                (((target - self.sim.time()) / self.sim.dt())
                    .floor()
                    .max(0.0) as u64)
                    .min(MAX_BATCH)
            }
        }
    }
}

/// A batch of steps stops after this much wall time: the loop sees its stop flag and its
/// commands at least this often (plus a publication).
pub const ADVANCE_BUDGET: Duration = Duration::from_millis(5);

/// The loop's ends of the channels.
struct Channels {
    commands: mpsc::Receiver<(Command, oneshot::Sender<Reply>)>,
    snapshots: watch::Sender<Arc<Snapshot>>,
    events: broadcast::Sender<LiveEvent>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    heartbeat: Arc<Heartbeat>,
}

fn run(mut lp: Loop, ch: Channels) {
    let Channels {
        mut commands,
        snapshots,
        events,
        stop,
        heartbeat,
    } = ch;
    let mut last_publish = Instant::now();
    // Steps taken since the last publish.
    let mut unpublished = false;
    loop {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            if let Some(Recording { logger, .. }) = lp.file_log.take() {
                logger.flush();
            }
            return;
        }
        loop {
            match commands.try_recv() {
                Ok((cmd, reply)) => {
                    let r = lp.apply(cmd);
                    // Publish before replying, so a client that reads the state after
                    // its command's reply sees the command's effect.
                    if !lp.publish(&snapshots) {
                        return;
                    }
                    // The client may have gone away; the command applied anyway.
                    let _ = reply.send(r);
                }
                Err(mpsc::error::TryRecvError::Empty) => break,
                Err(mpsc::error::TryRecvError::Disconnected) => {
                    stop.store(true, std::sync::atomic::Ordering::Relaxed);
                    break;
                }
            }
        }
        let n = lp.due();
        let n = lp.advance(n, &events, ADVANCE_BUDGET);
        // Progress: it stepped, or it has nothing to step. (Between steps at a low rate it
        // does neither, for at most a step's time.)
        let idle = lp.paused || lp.sim.fallen();
        if n > 0 || idle {
            heartbeat.beat_at(Instant::now(), !idle);
        }
        if lp.guard_storage(&events) && !lp.publish(&snapshots) {
            return;
        }
        // Commands published already; otherwise only new steps change the state. Steps
        // left unpublished are published once due even if no more follow (after a fall the
        // loop stops stepping, and the fallen state must still reach the clients).
        unpublished |= n > 0;
        if unpublished && last_publish.elapsed() >= PUBLISH_EVERY {
            if !lp.publish(&snapshots) {
                return;
            }
            last_publish = Instant::now();
            unpublished = false;
        }
        if n == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn options() -> Options {
        Options {
            params: ParamSet::named("tuned").unwrap(),
            psi: 0.25,
            rate: Rate::Max,
            auto_start_s: Some(experiment::DEFAULT_FIRST_STEP_AT),
            rerun: None,
            record: None,
            tracing: Tracing::default(),
            min_free_bytes: 0,
        }
    }

    /// A reset to the tests' set.
    fn reset() -> Command {
        Command::Reset(Box::new(Prepared::new(options().params).unwrap()))
    }

    /// Pushes in flight are capped: impulses queued for the next step (while paused), and
    /// forces acting; a step frees the impulses, a force's end frees it, a reset all.
    #[test]
    fn pushes_in_flight_are_capped() {
        let mut lp = Loop::build(&options()).unwrap();
        let (events, _) = broadcast::channel(1024);
        lp.apply(Command::Pause).unwrap();
        let push = |lp: &mut Loop, push: Push| {
            lp.apply(Command::Input(Input::Push {
                body: "pelvis".into(),
                push,
            }))
        };
        let impulse = Push::Impulse {
            impulse: [2.0, 0.0],
        };
        let force = |d: f64| Push::Force {
            force: [50.0, 0.0],
            duration_s: d,
        };
        for _ in 0..bounds::MAX_QUEUED_IMPULSES {
            push(&mut lp, impulse).unwrap();
        }
        let e = push(&mut lp, impulse).unwrap_err();
        assert!(
            matches!(&e, CommandError::TooMany(i) if i.field == "impulse"),
            "{e}"
        );
        lp.apply(Command::Resume).unwrap();
        lp.advance(1, &events, Duration::MAX);
        push(&mut lp, impulse).unwrap();
        push(&mut lp, force(0.01)).unwrap();
        for _ in 1..bounds::MAX_ACTIVE_FORCES {
            push(&mut lp, force(10.0)).unwrap();
        }
        let e = push(&mut lp, force(10.0)).unwrap_err();
        assert!(
            matches!(&e, CommandError::TooMany(i) if i.field == "force"),
            "{e}"
        );
        // 10 ms later the short one has ended.
        lp.advance(41, &events, Duration::MAX);
        push(&mut lp, force(10.0)).unwrap();
        assert!(push(&mut lp, force(10.0)).is_err());
        lp.apply(reset()).unwrap();
        push(&mut lp, force(10.0)).unwrap();
    }

    /// A batch stops after its wall-time budget, whatever is due.
    #[test]
    fn a_batch_keeps_to_its_wall_time_budget() {
        let mut lp = Loop::build(&options()).unwrap();
        let (events, _) = broadcast::channel(1024);
        let start = Instant::now();
        let n = lp.advance(u64::MAX, &events, ADVANCE_BUDGET);
        let took = start.elapsed();
        assert!(n >= 1 && lp.sim.step_count() == n, "{n}");
        assert!(took < ADVANCE_BUDGET * 4, "{took:?} for {n} steps");
        // Everything due, given time.
        assert_eq!(lp.advance(300, &events, Duration::MAX), 300);
    }

    /// The loop's health: stuck once no progress has shown for longer than STALE_AFTER,
    /// whether it was stepping or idle; otherwise stepping or idle as last told.
    #[test]
    fn a_loop_without_progress_is_stuck() {
        let h = Heartbeat::new();
        let t0 = h.base;
        assert_eq!(h.health_at(t0), LoopHealth::Stepping);
        h.beat_at(t0 + Duration::from_secs(10), true);
        let at = |s: f64| t0 + Duration::from_secs_f64(10.0 + s);
        assert_eq!(h.health_at(at(0.5)), LoopHealth::Stepping);
        assert_eq!(
            h.health_at(at(STALE_AFTER.as_secs_f64())),
            LoopHealth::Stepping
        );
        assert_eq!(
            h.health_at(at(STALE_AFTER.as_secs_f64() + 0.01)),
            LoopHealth::Stuck
        );
        h.beat_at(at(5.0), false);
        assert_eq!(h.health_at(at(6.0)), LoopHealth::Idle);
        assert_eq!(h.health_at(at(8.0)), LoopHealth::Stuck);
        // A clock read before the last beat is not stale.
        assert_eq!(h.health_at(at(1.0)), LoopHealth::Idle);
    }

    /// The session's experiment replays the loop: the same observation (every joint,
    /// muscle and neuron) and the same gait figures at the same step.
    fn assert_replays(lp: &Loop) {
        let e = lp.session.experiment(lp.sim.step_count()).unwrap();
        let e = Experiment::from_json(&e.to_json().to_string()).unwrap();
        let params = match &e.params {
            ParamsSource::Named(n) => ParamSet::named(n).unwrap(),
            ParamsSource::Inline(set) => (**set).clone(),
        };
        let (sim, report) = experiment::run(params, e.dt_s, &e.protocol, |_, _| ()).unwrap();
        assert_eq!(sim.step_count(), lp.sim.step_count());
        assert_eq!(
            serde_json::to_string(&sim.observe()).unwrap(),
            serde_json::to_string(&lp.sim.observe()).unwrap()
        );
        let live = lp.snapshot().metrics;
        assert_eq!(report.figures.speed_m_s, live.speed_m_s);
        assert_eq!(report.figures.phase_lag, live.phase_lag);
        assert_eq!(report.figures.legs.left, live.legs.left);
        assert_eq!(report.figures.legs.right, live.legs.right);
    }

    #[test]
    fn a_session_replays_bit_for_bit() {
        let mut lp = Loop::build(&options()).unwrap();
        let (events, _) = broadcast::channel(1024);
        let input = |lp: &mut Loop, i: Input| lp.apply(Command::Input(i)).unwrap();
        lp.advance(1500, &events, Duration::MAX);
        input(
            &mut lp,
            Input::Psi {
                psi: 0.4,
                ramp_s: 0.7,
            },
        );
        lp.advance(1234, &events, Duration::MAX);
        input(
            &mut lp,
            Input::Push {
                body: "pelvis".into(),
                push: Push::Impulse {
                    impulse: [0.3, 0.1],
                },
            },
        );
        lp.apply(Command::Pause).unwrap();
        input(
            &mut lp,
            Input::FirstStep {
                first_step: Leg::Right,
            },
        );
        lp.apply(Command::Resume).unwrap();
        lp.advance(2000, &events, Duration::MAX);
        input(
            &mut lp,
            Input::Psi {
                psi: 0.15,
                ramp_s: 0.0,
            },
        );
        input(
            &mut lp,
            Input::Push {
                body: "spine".into(),
                push: Push::Force {
                    force: [4.0, 0.0],
                    duration_s: 0.4,
                },
            },
        );
        lp.apply(Command::SetRate(Rate::Factor(2.0))).unwrap();
        lp.advance(2777, &events, Duration::MAX);
        assert!(lp.sim.gait().steps(0).len() > 4, "it walks");
        // Under METRICS_SINCE_S the figures are over the whole run, then from it on.
        assert!(lp.sim.time() < METRICS_SINCE_S);
        assert_replays(&lp);
        // After a reset to an inline set, the session starts again from it.
        let overlay = r#"{"name": "softer", "description": "d", "base": "tuned", "overrides": {"body.joints.damping": {"value": 0.03, "source": "gap"}}}"#;
        lp.apply(Command::Reset(Box::new(
            Prepared::new(ParamSet::from_json(overlay).unwrap()).unwrap(),
        )))
        .unwrap();
        lp.advance(3000, &events, Duration::MAX);
        input(
            &mut lp,
            Input::Psi {
                psi: 0.3,
                ramp_s: 1.0,
            },
        );
        lp.advance(6500, &events, Duration::MAX);
        assert!(lp.sim.time() > METRICS_SINCE_S, "{:?}", lp.sim.status());
        assert!(matches!(
            lp.session.experiment(lp.sim.step_count()).unwrap().params,
            ParamsSource::Inline(_)
        ));
        assert_replays(&lp);
    }

    /// The loop's gait log holds as much after a minute as after a few seconds, before and
    /// after a reset (which builds its simulation apart), and its metrics still replay.
    #[test]
    fn the_live_gait_log_stays_bounded() {
        let mut lp = Loop::build(&options()).unwrap();
        let (events, _) = broadcast::channel(1024);
        let walk = |lp: &mut Loop, secs: f64| {
            let mut held = Vec::new();
            let end = lp.sim.time() + secs;
            while lp.sim.time() < end && !lp.sim.fallen() {
                lp.advance(2000, &events, Duration::MAX);
                held.push(lp.sim.gait().stored());
            }
            assert!(!lp.sim.fallen(), "{:?}", lp.sim.status());
            held
        };
        let held = walk(&mut lp, 60.0);
        // The last RECENT steps and touch-downs of each leg, two support samples, and at
        // most a few entries the metrics' two windows wait on.
        let bound = 4 * RECENT + 2 + 2 * 3;
        assert!(held.iter().all(|&n| n <= bound), "{held:?}");
        assert!(lp.sim.gait().steps(0).len() == RECENT, "it walks");
        assert_replays(&lp);
        lp.apply(reset()).unwrap();
        let held = walk(&mut lp, 10.0);
        assert!(held.iter().all(|&n| n <= bound), "{held:?}");
    }

    /// One thing a client can do to the loop, or simulated time passing.
    #[derive(Debug, Clone)]
    enum Op {
        Cmd(Command),
        Advance(u64),
    }

    fn op() -> impl Strategy<Value = Op> {
        let body = prop::sample::select(felis_sim::sim::BODY_NAMES.to_vec());
        // Beyond the limits too: the loop must refuse those and go on.
        let comp = -3.0..3.0f64;
        let force = -70.0..70.0f64;
        prop_oneof![
            3 => (1u64..600).prop_map(Op::Advance),
            1 => (-0.5..1.5f64, prop_oneof![Just(0.0), 0.0..3.0f64]).prop_map(|(psi, ramp_s)| Op::Cmd(Command::Input(Input::Psi { psi, ramp_s }))),
            2 => (body.clone(), comp.clone(), comp).prop_map(|(b, x, y)| Op::Cmd(Command::Input(Input::Push {
                body: b.to_string(),
                push: Push::Impulse { impulse: [x, y] },
            }))),
            1 => (body.clone(), force.clone(), force, 0.0..2.0f64).prop_map(|(b, x, y, d)| Op::Cmd(Command::Input(Input::Push {
                body: b.to_string(),
                push: Push::Force { force: [x, y], duration_s: d },
            }))),
            1 => prop::bool::ANY.prop_map(|l| Op::Cmd(Command::Input(Input::FirstStep { first_step: if l { Leg::Left } else { Leg::Right } }))),
            1 => Just(Op::Cmd(Command::Pause)),
            1 => Just(Op::Cmd(Command::Resume)),
            1 => Just(Op::Cmd(reset())),
            // At the limits exactly: Psi jumps between its bounds, the largest impulse.
            1 => prop::bool::ANY.prop_map(|hi| Op::Cmd(Command::Input(Input::Psi { psi: if hi { 1.0 } else { 0.0 }, ramp_s: 0.0 }))),
            1 => (body, prop::sample::select(vec![-1.0, 0.0, 1.0]), prop::sample::select(vec![-1.0, 1.0])).prop_map(|(b, x, y)| {
                let m = felis_sim::sim::limits::MAX_IMPULSE;
                Op::Cmd(Command::Input(Input::Push { body: b.to_string(), push: Push::Impulse { impulse: [x * m, y * m] } }))
            }),
            1 => prop_oneof![Just(Rate::Max), (0.01..100.0f64).prop_map(Rate::Factor)].prop_map(|r| Op::Cmd(Command::SetRate(r))),
            // (The path is set in the case's own folder.)
            1 => prop::sample::select(vec!["a", "b"]).prop_map(|n| Op::Cmd(Command::StartRecording {
                name: n.to_string(),
                path: std::path::PathBuf::new(),
            })),
            1 => Just(Op::Cmd(Command::StopRecording)),
        ]
    }

    /// Every number of the observable state is finite, and the run has not diverged.
    fn finite_and_not_diverged(lp: &Loop) -> bool {
        lp.sim.observe().all_finite()
            && !matches!(
                lp.sim.status(),
                Status::Fallen {
                    reason: felis_sim::FallReason::Diverged,
                    ..
                }
            )
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

        #[test]
        fn random_command_sequences_never_break_the_loop(seq in prop::collection::vec(op(), 1..14)) {
            let dir = std::env::temp_dir().join(format!(
                "felis-prop-{}-{}",
                std::process::id(),
                std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap().as_nanos()
            ));
            std::fs::create_dir_all(&dir).unwrap();
            let mut lp = Loop::build(&options()).unwrap();
            let (events, _) = broadcast::channel(1024);
            for op in seq {
                match op {
                    Op::Cmd(Command::StartRecording { name, .. }) => {
                        let path = dir.join(format!("{name}.rrd"));
                        let _ = lp.apply(Command::StartRecording { name, path });
                    }
                    Op::Cmd(c) => {
                        let _ = lp.apply(c);
                    }
                    Op::Advance(n) => {
                        lp.advance(n, &events, Duration::MAX);
                    }
                }
                prop_assert!(finite_and_not_diverged(&lp), "non-finite or diverged at t = {}: {:?}", lp.sim.time(), lp.sim.status());
                // The state the API serves says whether the model has fallen.
                let snap = lp.snapshot();
                prop_assert_eq!(snap.state.fallen, lp.sim.fallen());
                prop_assert_eq!(snap.state.fallen, !matches!(snap.state.status, Status::Running));
            }
            // Whatever happened, a reset brings back a running model that steps.
            lp.apply(reset()).unwrap();
            lp.apply(Command::Input(Input::Psi { psi: 0.25, ramp_s: 0.0 })).unwrap();
            prop_assert!(!lp.sim.fallen() && lp.sim.time() == 0.0);
            lp.advance(2000, &events, Duration::MAX);
            lp.advance(1000, &events, Duration::MAX);
            prop_assert!(!lp.sim.fallen(), "fell after reset: {:?}", lp.sim.status());
            prop_assert!(!lp.sim.gait().steps(0).is_empty(), "no step within 1.5 s of a reset");
            drop(lp);
            let _ = std::fs::remove_dir_all(&dir);
        }
    }
}

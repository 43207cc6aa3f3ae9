//! The live simulation loop: one OS thread owns the [`Simulation`], steps it at a fixed dt
//! paced to wall time, applies commands at step boundaries (so a run driven by the API is
//! reproducible from its command log), publishes the latest snapshot (watch) and
//! broadcasts events.

use felis_sim::experiment::{self, Experiment, Legs, ParamsSource, Protocol, TimedInput};
use felis_sim::sim::InputError;
use felis_sim::{
    Event, Input, Leg, ParamSet, Phase, Push, Simulation, Status, Step, MUSCLES, SYNERGIES,
};
use serde::Serialize;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{mpsc, oneshot, watch};

use crate::output::channels::Tracing;
use crate::output::rerun_log::{self, About, Logger};
use crate::serve::bounds;
use rerun::external::re_log;

mod events;
mod recording;
mod session;
mod stepping;
mod view;

pub use events::*;
use recording::*;
pub use session::*;
use stepping::*;
pub use view::*;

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

/// The set a session runs and how it was chosen: a set (embedded, from a file or given
/// whole) and the `PATH=VALUE` overrides applied to it as `--set` applies them
/// ([`crate::catalog::apply_set`]).
#[derive(Debug, Clone)]
pub struct Chosen {
    /// The set the overrides apply to.
    pub base: ParamSet,
    pub set: Vec<String>,
    /// `base` with `set` applied: the set that runs.
    pub params: ParamSet,
}

impl Chosen {
    /// `base` with the overrides `set`; `origin` says where they were set (the values'
    /// `ref`).
    pub fn new(
        base: ParamSet,
        set: Vec<String>,
        origin: &str,
    ) -> Result<Self, crate::catalog::SetError> {
        let params = crate::catalog::apply_set(base.clone(), &set, origin)?;
        Ok(Chosen { base, set, params })
    }

    /// A set without overrides.
    #[cfg(test)]
    pub fn plain(params: ParamSet) -> Self {
        Chosen {
            base: params.clone(),
            set: Vec::new(),
            params,
        }
    }
}

/// A new simulation and its set, built before it reaches the loop ([`Command::Reset`]):
/// building (and probing) a set never holds up the loop.
#[derive(Clone)]
pub struct Prepared {
    sim: Simulation,
    chosen: Chosen,
}

impl std::fmt::Debug for Prepared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Prepared({})", self.chosen.params.name)
    }
}

impl Prepared {
    pub fn new(chosen: Chosen) -> Result<Self, felis_sim::ParamError> {
        Ok(Prepared {
            sim: live_sim(&chosen.params)?,
            chosen,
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

/// The handle the HTTP side holds.
#[derive(Clone)]
pub struct Live {
    /// Set to stop the loop (it closes any recording first).
    pub stop: Arc<std::sync::atomic::AtomicBool>,
    commands: mpsc::Sender<(Command, oneshot::Sender<Reply>)>,
    pub snapshot: watch::Receiver<Arc<Snapshot>>,
    /// Subscribe for gait, fall and server events (numbered, the recent ones kept).
    pub events: EventLog,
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
    /// The set to run, before the overrides `set`.
    pub params: ParamSet,
    /// `PATH=VALUE` overrides of `params`, as `--set` (the values' `ref` says so).
    pub set: Vec<String>,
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

/// Start the loop on its own thread. Join the handle after dropping every [`Live`] so
/// that recordings are flushed and closed before the process ends.
pub fn spawn(opts: Options) -> anyhow::Result<(Live, std::thread::JoinHandle<()>)> {
    let lp = Loop::build(&opts)?;
    let (cmd_tx, cmd_rx) = mpsc::channel(64);
    let (snap_tx, snap_rx) = watch::channel(Arc::new(lp.snapshot()));
    let ev_tx = EventLog::new();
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

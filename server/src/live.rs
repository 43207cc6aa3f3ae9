//! The live simulation loop: one OS thread owns the [`Simulation`], steps it at a fixed dt
//! paced to wall time, applies commands at step boundaries (so a run driven by the API is
//! reproducible from its command log), publishes the latest snapshot (watch) and
//! broadcasts events.

use felis_sim::experiment::{self, Legs};
use felis_sim::sim::InputError;
use felis_sim::{
    Event, Leg, LegSummary, ParamSet, Phase, Simulation, Status, Step, MUSCLES, SYNERGIES,
};
use serde::Serialize;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::{broadcast, mpsc, oneshot, watch};

use crate::rerun_log::{self, Logger};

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

/// Bounds of `Rate::Factor`.
pub const RATE_RANGE: (f64, f64) = (0.01, 100.0);

#[derive(Debug)]
pub enum Command {
    SetPsi {
        psi: f64,
        ramp_s: f64,
    },
    FirstStep(Leg),
    Impulse {
        body: String,
        impulse: [f64; 2],
    },
    Force {
        body: String,
        force: [f64; 2],
        duration_s: f64,
    },
    Pause,
    Resume,
    Reset(Option<Box<ParamSet>>),
    SetRate(Rate),
    /// Start recording to an `.rrd` file (`name` is its validated plain name).
    StartRecording {
        name: String,
        path: std::path::PathBuf,
    },
    StopRecording,
}

/// What a command answers: the step at which it applied, or why it was refused.
pub type Reply = Result<u64, InputError>;

/// One leg's state for the API.
#[derive(Debug, Clone, Serialize)]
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
#[derive(Debug, Clone, Serialize)]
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
}

/// The stick figure as the dashboard's canvas draws it (m, world: x forward, y up), the
/// same points the Rerun logger draws.
#[derive(Debug, Clone, Serialize)]
pub struct Figure {
    /// The front support's hinge, where the spine rides on its wheels.
    pub support: [f64; 2],
    /// The hip, at the back of the pelvis: the trunk is the line support -> hip.
    pub hip: [f64; 2],
    /// Hip, knee, ankle and toe of each leg.
    pub legs: Legs<[[f64; 2]; 4]>,
    /// The ground's height (the rig's frame puts it at y = 0).
    pub ground_y: f64,
}

/// A perturbation as applied, so clients (the dashboard's arrow, tests) can see it.
#[derive(Debug, Clone, Serialize)]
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
#[derive(Debug, Clone, Serialize)]
pub struct Metrics {
    pub t: f64,
    /// Figures over the whole run after the first 2 s.
    pub since_s: f64,
    pub speed_m_s: f64,
    pub phase_lag: Option<f64>,
    pub legs: Legs<LegSummary>,
    /// The last few completed steps of each leg.
    pub recent: Legs<Vec<Step>>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    pub state: State,
    pub metrics: Metrics,
}

/// The handle the HTTP side holds.
#[derive(Clone)]
pub struct Live {
    /// Set to stop the loop (it closes any recording first).
    pub stop: Arc<std::sync::atomic::AtomicBool>,
    commands: mpsc::Sender<(Command, oneshot::Sender<Reply>)>,
    pub snapshot: watch::Receiver<Arc<Snapshot>>,
    /// Subscribe for gait and fall events.
    pub events: broadcast::Sender<Event>,
}

impl Live {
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
    /// Serve the live Rerun stream on 127.0.0.1 at this port.
    pub rerun_port: Option<u16>,
    /// Record from the start to this file (name, path).
    pub record: Option<(String, std::path::PathBuf)>,
    pub trace_hz: f64,
}

const RECENT: usize = 8;
const METRICS_SINCE_S: f64 = 2.0;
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

fn snapshot(
    sim: &Simulation,
    rate: Rate,
    paused: bool,
    recording: Option<String>,
    perturbation: Option<Perturbation>,
) -> Snapshot {
    let o = sim.observe();
    let g = sim.gait();
    let f = experiment::figures(sim, METRICS_SINCE_S.min(sim.time()), sim.time());
    let recent = |l: usize| {
        let s = g.steps(l);
        s[s.len().saturating_sub(RECENT)..].to_vec()
    };
    Snapshot {
        state: State {
            t: o.t,
            step: o.step,
            psi: o.psi,
            rate,
            paused,
            recording,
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
            perturbation,
        },
        metrics: Metrics {
            t: o.t,
            since_s: METRICS_SINCE_S,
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
        },
    }
}

/// Start the loop on its own thread. Join the handle after dropping every [`Live`] so
/// that recordings are flushed and closed before the process ends.
pub fn spawn(opts: Options) -> anyhow::Result<(Live, std::thread::JoinHandle<()>)> {
    let sim = new_sim(&opts.params, opts.psi).map_err(|e| anyhow::anyhow!("{e}"))?;
    let live_log = match opts.rerun_port {
        None => None,
        Some(port) => {
            let rec = rerun::RecordingStreamBuilder::new("felis").serve_grpc_opts(
                "127.0.0.1",
                port,
                rerun::ServerOptions::default(),
            )?;
            Some(Logger::new(rec, &sim, opts.trace_hz)?)
        }
    };
    let file_log = match &opts.record {
        None => None,
        Some((name, path)) => Some(
            open_recording(name, path, &sim, opts.trace_hz).map_err(|e| anyhow::anyhow!("{e}"))?,
        ),
    };
    let (cmd_tx, cmd_rx) = mpsc::channel(64);
    let recording = opts.record.as_ref().map(|(n, _)| n.clone());
    let (snap_tx, snap_rx) =
        watch::channel(Arc::new(snapshot(&sim, opts.rate, false, recording, None)));
    let (ev_tx, _) = broadcast::channel(1024);
    let events = ev_tx.clone();
    let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let stop_flag = stop.clone();
    let lp = Loop {
        sim,
        trace_hz: opts.trace_hz,
        live_log,
        file_log,
        params: opts.params,
        rate: opts.rate,
        paused: false,
        auto_start_s: opts.auto_start_s,
        evoked: false,
        anchor: (Instant::now(), 0.0),
        perturbation: None,
    };
    let ch = Channels {
        commands: cmd_rx,
        snapshots: snap_tx,
        events: ev_tx,
        stop: stop_flag,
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
        },
        handle,
    ))
}

/// An open recording: its name and its logger.
type Recording = (String, Logger);

fn open_recording(
    name: &str,
    path: &std::path::Path,
    sim: &Simulation,
    trace_hz: f64,
) -> Result<Recording, InputError> {
    let fail = |e: &dyn std::fmt::Display| InputError {
        field: "name",
        message: format!("cannot record to {}: {e}", path.display()),
    };
    if path.exists() {
        return Err(InputError {
            field: "name",
            message: format!("a recording named `{name}` exists already"),
        });
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| fail(&e))?;
    }
    // Probe writability first: rerun's file sink reports I/O errors only on its own thread.
    std::fs::File::create(path).map_err(|e| fail(&e))?;
    let rec = rerun_log::file_stream(path, &format!("felis-live-{name}")).map_err(|e| fail(&e))?;
    let logger = Logger::new(rec, sim, trace_hz).map_err(|e| fail(&e))?;
    Ok((name.to_string(), logger))
}

fn new_sim(params: &ParamSet, psi: f64) -> Result<Simulation, felis_sim::ParamError> {
    let mut sim = Simulation::new(params.clone())?;
    sim.set_psi(psi).map_err(|e| felis_sim::ParamError {
        path: "psi".into(),
        message: e.message,
    })?;
    Ok(sim)
}

struct Loop {
    sim: Simulation,
    trace_hz: f64,
    live_log: Option<Logger>,
    file_log: Option<Recording>,
    params: ParamSet,
    rate: Rate,
    paused: bool,
    auto_start_s: Option<f64>,
    evoked: bool,
    /// Wall time and sim time at the last change of pacing.
    anchor: (Instant, f64),
    perturbation: Option<Perturbation>,
}

impl Loop {
    fn apply(&mut self, cmd: Command) -> Reply {
        let step = self.sim.step_count();
        match cmd {
            Command::SetPsi { psi, ramp_s } => self.sim.ramp_psi(psi, ramp_s)?,
            Command::FirstStep(leg) => {
                self.sim.first_step(leg);
                self.evoked = true;
            }
            Command::Impulse { body, impulse } => {
                self.sim.impulse(&body, impulse)?;
                self.each_logger(|l, sim| l.log_perturbation(sim, &body, impulse, None));
                self.perturbation = Some(self.applied(body, "impulse", impulse, None));
            }
            Command::Force {
                body,
                force,
                duration_s,
            } => {
                self.sim.force(&body, force, duration_s)?;
                self.each_logger(|l, sim| l.log_perturbation(sim, &body, force, Some(duration_s)));
                self.perturbation = Some(self.applied(body, "force", force, Some(duration_s)));
            }
            Command::Pause => self.paused = true,
            Command::Resume => {
                self.paused = false;
                self.reanchor();
            }
            Command::Reset(params) => {
                let params = params.map_or_else(|| self.params.clone(), |p| *p);
                let psi = self.sim.psi();
                self.sim = new_sim(&params, psi).map_err(|e| InputError {
                    field: "params",
                    message: e.to_string(),
                })?;
                self.params = params;
                self.evoked = false;
                self.perturbation = None;
                self.reanchor();
            }
            Command::SetRate(rate) => {
                self.rate = rate;
                self.reanchor();
            }
            Command::StartRecording { name, path } => {
                if let Some((current, _)) = &self.file_log {
                    return Err(InputError {
                        field: "name",
                        message: format!("already recording `{current}`; stop it first"),
                    });
                }
                self.file_log = Some(open_recording(&name, &path, &self.sim, self.trace_hz)?);
            }
            Command::StopRecording => {
                let Some((_, logger)) = self.file_log.take() else {
                    return Err(InputError {
                        field: "recording",
                        message: "no recording in progress".into(),
                    });
                };
                // Flushed, then closed (footer written) when the stream drops.
                logger.flush();
            }
        }
        Ok(step)
    }

    fn applied(
        &self,
        body: String,
        kind: &'static str,
        vector: [f64; 2],
        duration_s: Option<f64>,
    ) -> Perturbation {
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
            .chain(self.file_log.iter_mut().map(|(_, l)| l))
        {
            f(logger, sim);
        }
    }

    /// Publish the current snapshot; false once nobody can read it any more.
    fn publish(&self, snapshots: &watch::Sender<Arc<Snapshot>>) -> bool {
        let snap = snapshot(
            &self.sim,
            self.rate,
            self.paused,
            self.recording(),
            self.perturbation.clone(),
        );
        snapshots.send(Arc::new(snap)).is_ok()
    }

    fn recording(&self) -> Option<String> {
        self.file_log.as_ref().map(|(n, _)| n.clone())
    }

    fn reanchor(&mut self) {
        self.anchor = (Instant::now(), self.sim.time());
    }

    /// Steps due now under the pacing (bounded so commands stay responsive).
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

/// The loop's ends of the channels.
struct Channels {
    commands: mpsc::Receiver<(Command, oneshot::Sender<Reply>)>,
    snapshots: watch::Sender<Arc<Snapshot>>,
    events: broadcast::Sender<Event>,
    stop: Arc<std::sync::atomic::AtomicBool>,
}

fn run(mut lp: Loop, ch: Channels) {
    let Channels {
        mut commands,
        snapshots,
        events,
        stop,
    } = ch;
    let mut last_publish = Instant::now();
    // Steps taken since the last publish.
    let mut unpublished = false;
    loop {
        if stop.load(std::sync::atomic::Ordering::Relaxed) {
            if let Some((_, logger)) = lp.file_log.take() {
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
        for _ in 0..n {
            if let Some(at) = lp.auto_start_s {
                if !lp.evoked && lp.sim.time() >= at {
                    lp.sim.first_step(Leg::Left);
                    lp.evoked = true;
                }
            }
            let evs = lp.sim.step();
            for e in evs {
                // No subscribers is fine.
                let _ = events.send(*e);
            }
            if lp.live_log.is_some() || lp.file_log.is_some() {
                let evs = evs.to_vec();
                lp.each_logger(|l, sim| l.log(sim, &evs));
            }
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

//! The loop itself: the simulation, its pacing, commands at step boundaries, publication.

use super::*;

pub(super) const RECENT: usize = 8;
/// The live metrics' warm-up: the headless runs' default, so that the dashboard and
/// `felis run` give the same figures for the same walk.
pub(super) const METRICS_SINCE_S: f64 = felis_sim::experiment::DEFAULT_WARMUP_S;

/// Where the metrics' window starts at time `t`: [`METRICS_SINCE_S`], or the start while the
/// run is not longer than that. One rule for the live metrics and the session's replay.
pub(super) fn metrics_since(t: f64) -> f64 {
    if t > METRICS_SINCE_S {
        METRICS_SINCE_S
    } else {
        0.0
    }
}
/// Snapshots are published at most this often (wall time).
pub(super) const PUBLISH_EVERY: Duration = Duration::from_millis(10);

/// What the loop publishes: its state, metrics and session.
pub(super) fn snapshot(lp: &Loop) -> Snapshot {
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
        params_hash: lp.session.params_hash.to_string(),
        params_base: lp.session.base.name.clone(),
        set: lp.session.set.to_vec(),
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
            figures: f,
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
    pub(super) fn build(opts: &Options) -> anyhow::Result<Self> {
        let chosen = Chosen::new(
            opts.params.clone(),
            opts.set.clone(),
            crate::catalog::SET_ORIGIN,
        )
        .map_err(|e| anyhow::anyhow!("--set {e}"))?;
        let sim = new_sim(&chosen.params, opts.psi)?;
        let session = Session::new(&sim, chosen);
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

/// A simulation for the live loop, which may run for ever: its gait log keeps the last
/// [`RECENT`] steps of each leg and the metrics' windows ([`metrics_since`]) as running
/// sums, so memory stays flat and a publication costs the same at any age of the run.
pub(super) fn live_sim(params: &ParamSet) -> Result<Simulation, felis_sim::ParamError> {
    let mut sim = Simulation::new(params.clone())?;
    sim.bound_gait(RECENT, &[0.0, METRICS_SINCE_S]);
    Ok(sim)
}

pub(super) fn new_sim(params: &ParamSet, psi: f64) -> Result<Simulation, felis_sim::ParamError> {
    let mut sim = live_sim(params)?;
    sim.set_psi(psi).map_err(|e| felis_sim::ParamError {
        path: "psi".into(),
        message: e.message,
    })?;
    Ok(sim)
}

pub(super) struct Loop {
    pub(super) sim: Simulation,
    pub(super) tracing: Tracing,
    pub(super) live_log: Option<Logger>,
    pub(super) file_log: Option<Recording>,
    /// The one owner of the running parameter set and of the command log.
    pub(super) session: Session,
    pub(super) rate: Rate,
    pub(super) paused: bool,
    pub(super) auto_start_s: Option<f64>,
    pub(super) evoked: bool,
    /// Wall time and sim time at the last change of pacing.
    pub(super) anchor: (Instant, f64),
    pub(super) min_free_bytes: u64,
    pub(super) perturbation: Option<Perturbation>,
    pub(super) recording_stopped: Option<RecordingStopped>,
    /// Every recording the server stopped by itself since it started, by name (shared
    /// with the API's list of recordings).
    pub(super) stopped: StoppedRecordings,
    /// Errors logged by Rerun's SDK: its file sink reports a failed write only there.
    pub(super) sdk_errors: re_log::Receiver<re_log::LogMsg>,
    /// When the recording's free space was last checked.
    pub(super) storage_checked: Instant,
    /// Impulses queued for the next step: (the step they wait for, how many).
    pub(super) impulses_queued: (u64, usize),
    /// When each force applied acts until (simulated s).
    pub(super) forces_until: Vec<f64>,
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
                let Prepared { mut sim, chosen } = *prepared;
                // The Psi of this moment (a ramp may have moved it since the build).
                sim.set_psi(self.sim.psi())?;
                self.sim = sim;
                self.session = Session::new(&self.sim, chosen);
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

    pub(super) fn snapshot(&self) -> Snapshot {
        snapshot(self)
    }

    /// Publish the current snapshot; false once nobody can read it any more.
    fn publish(&self, snapshots: &watch::Sender<Arc<Snapshot>>) -> bool {
        snapshots.send(Arc::new(self.snapshot())).is_ok()
    }

    /// Step `n` times, or fewer once `budget` of wall time has passed (so that the loop
    /// sees its stop flag and commands every few ms however slow a step is): the automatic
    /// first step when due, events out, loggers fed. The steps taken.
    fn advance(&mut self, n: u64, events: &EventLog, budget: Duration) -> u64 {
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
                events.send(&LiveEvent::Sim(*e));
            }
            if self.live_log.is_some() || self.file_log.is_some() {
                let evs = evs.to_vec();
                self.each_logger(|l, sim| l.log(sim, &evs));
            }
        }
        n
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
pub(super) struct Channels {
    pub(super) commands: mpsc::Receiver<(Command, oneshot::Sender<Reply>)>,
    pub(super) snapshots: watch::Sender<Arc<Snapshot>>,
    pub(super) events: EventLog,
    pub(super) stop: Arc<std::sync::atomic::AtomicBool>,
    pub(super) heartbeat: Arc<Heartbeat>,
}

pub(super) fn run(mut lp: Loop, ch: Channels) {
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
            set: Vec::new(),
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
        Command::Reset(Box::new(
            Prepared::new(Chosen::plain(options().params)).unwrap(),
        ))
    }

    /// Pushes in flight are capped: impulses queued for the next step (while paused), and
    /// forces acting; a step frees the impulses, a force's end frees it, a reset all.
    #[test]
    fn pushes_in_flight_are_capped() {
        let mut lp = Loop::build(&options()).unwrap();
        let events = EventLog::new();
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
        let events = EventLog::new();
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
        assert_eq!(report.figures, live.figures);
    }

    #[test]
    fn a_session_replays_bit_for_bit() {
        let mut lp = Loop::build(&options()).unwrap();
        let events = EventLog::new();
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
            Prepared::new(Chosen::plain(ParamSet::from_json(overlay).unwrap())).unwrap(),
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
        lp.advance(19_000, &events, Duration::MAX);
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
        let events = EventLog::new();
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
            let events = EventLog::new();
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

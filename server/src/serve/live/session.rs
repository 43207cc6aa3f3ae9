//! The session: the set a run began with and every input with its step, replayable.

use super::*;

/// What ran since the start or the last reset, replayable: the parameter set, the Psi it
/// began with and every input with the step it applied at. The log is append-only and
/// shared; a snapshot sees its first `len` inputs, so a snapshot's state and log agree.
#[derive(Debug, Clone)]
pub struct Session {
    /// The set that runs.
    pub params: Arc<ParamSet>,
    /// How it was chosen: the set before its overrides, and the overrides.
    pub base: Arc<ParamSet>,
    pub set: Arc<[String]>,
    /// The set's fingerprint, as the provenance of `felis run` gives it.
    pub params_hash: Arc<str>,
    psi: f64,
    dt: f64,
    log: Arc<Mutex<Vec<(u64, Input)>>>,
    len: usize,
}

/// A session keeps at most this many inputs (about 10 MB); beyond, it cannot be replayed
/// (10 commands a second fill it in about 3 hours; a reset starts a new session).
pub const MAX_SESSION_INPUTS: usize = 100_000;

impl Session {
    /// A new session of `sim`, whose set is `chosen`'s.
    pub(super) fn new(sim: &Simulation, chosen: Chosen) -> Self {
        let Chosen { base, set, params } = chosen;
        let hash = params.hash();
        let params = Arc::new(params);
        Session {
            base: if set.is_empty() {
                params.clone()
            } else {
                Arc::new(base)
            },
            set: set.into(),
            // What `Provenance::of` gives as `params_hash`.
            params_hash: hash.into(),
            params,
            psi: sim.psi(),
            dt: sim.dt(),
            log: Arc::default(),
            len: 0,
        }
    }

    pub(super) fn record(&mut self, step: u64, input: Input) {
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

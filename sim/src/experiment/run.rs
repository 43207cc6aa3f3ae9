//! A protocol under way ([`Run`]), and a protocol run to its end with its report
//! ([`run`], [`Report`]).

use super::{figures, Figures, Protocol, TimedInput};
use crate::params::{ParamError, ParamSet};
use crate::sim::{Simulation, Status};
use serde::Serialize;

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
    /// Why the figures are null, when no leg completed a step after the warm-up.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub no_figures: Option<String>,
    /// Joint-limit shares and muscle loads over the same window as the figures.
    pub mechanics: crate::mechanics::MechanicsReport,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segments: Option<Vec<Segment>>,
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
            self.apply_due();
            let events = self.sim.step().to_vec();
            on_step(&self.sim, &events);
        }
    }

    /// Apply the timeline's inputs due by the coming step.
    fn apply_due(&mut self) {
        let due = self.sim.time() + 0.5 * self.sim.dt();
        while self.next < self.timeline.len() && self.timeline[self.next].t_s <= due {
            // Validated when the protocol was made; an invalid input is ignored.
            let _ = self.sim.apply(&self.timeline[self.next].input);
            self.next += 1;
        }
    }
}

/// Run a protocol to its end (or a fall). `on_step` sees the simulation and the step's
/// events at t = 0 (the initial state, with the inputs due at 0 applied, and no events)
/// and after every step (for progress, logging or traces).
pub fn run(
    params: ParamSet,
    dt: Option<f64>,
    protocol: &Protocol,
    mut on_step: impl FnMut(&Simulation, &[crate::Event]),
) -> Result<(Simulation, Report), ParamError> {
    let name = params.name.clone();
    let mut run = Run::start(params, dt, protocol)?;
    // The same inputs at the same state as the first step would apply them: nothing
    // changes but that a trace gets its t = 0 row.
    run.apply_due();
    on_step(&run.sim, &[]);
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
    let window = protocol.warmup_s.min(end);
    let figures = figures(&sim, window, end);
    let no_figures = (!figures.stepped()).then(|| match fall_time_s {
        Some(t) => format!(
            "no step of either leg completed between the warm-up ({window} s) and the fall at {t:.3} s"
        ),
        None => format!(
            "no step of either leg started and ended between the warm-up ({window} s) and the end ({end:.3} s)"
        ),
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
        figures,
        no_figures,
        mechanics: sim.mechanics(),
        segments,
    };
    Ok((sim, report))
}

#[cfg(test)]
mod tests {
    use super::super::TimedPush;
    use super::*;
    use crate::sim::Push;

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

    fn experiment_run(p: &Protocol, on_step: impl FnMut(&Simulation, &[crate::Event])) {
        run(ParamSet::named("tuned").unwrap(), None, p, on_step).unwrap();
    }
}

//! The simulation: two independent leg controllers on the rig, one fixed time step.
//!
//! Order within a step (so activations act one step after the sensors are read):
//! 1. apply queued inputs; read sensors s(t) (muscle x, v, f with a(t); contacts);
//! 2. apply muscle, passive and external torques/forces; step the physics to t + dt;
//! 3. step both controllers with s(t), giving a(t + dt); detect events and falls.
//!
//! Here the [`Simulation`] itself; its inputs and their limits in `input`, what it shows
//! (status, events, the observation) in `observation`, both re-exported here.

mod input;
mod observation;

pub use crate::anatomy::Leg;
pub use input::{
    body_names, check_dt, limits, psi_ok, Input, InputError, Push, BODY_NAMES, MAX_DT_S, PSI_RANGE,
};
pub use observation::{Event, FallReason, LegObs, Observation, Status};

use crate::anatomy::{BodyPart, Muscle, LEGS, LINKS, MUSCLES};
use crate::body::Body;
use crate::controller::{LegController, Phase};
use crate::gait::Gait;
use crate::mechanics::{LegSample, Mechanics, MechanicsReport};
use crate::muscle::{Fibres, MuscleSet, MuscleState};
use crate::network::{Sensors, Signal};
use crate::params::{ParamError, ParamSet};
use input::{check_psi, check_ramp};

#[derive(Debug, Clone)]
struct Force {
    body: BodyPart,
    f: [f64; 2],
    until: f64,
}

#[derive(Debug, Clone)]
struct PsiRamp {
    t0: f64,
    from: f64,
    t1: f64,
    to: f64,
}

#[derive(Clone)]
pub struct Simulation {
    params: ParamSet,
    dt: f64,
    body: Body,
    muscles: MuscleSet,
    /// The fibres' state with compliant tendons (unused with rigid ones).
    fibres: [Fibres; 2],
    lcs: [LegController; 2],
    acts: [[f64; 7]; 2],
    last: [[MuscleState; 7]; 2],
    last_limit: [[f64; 3]; 2],
    t: f64,
    step: u64,
    psi: f64,
    ramp: Option<PsiRamp>,
    stim_until: [f64; 2],
    stim_ms: f64,
    forces: Vec<Force>,
    impulses: Vec<(BodyPart, [f64; 2])>,
    /// Pushes accepted since the last step, reported as events of the next one.
    pushed: Vec<(&'static str, Push)>,
    contact: [bool; 2],
    phase: [Phase; 2],
    status: Status,
    events: Vec<Event>,
    gait: Gait,
    hip_min: f64,
    pitch_max: f64,
    stall_s: f64,
    /// Last touch-down per leg, from the first evoked step on (None before).
    last_touch_down: Option<[f64; 2]>,
    mn_clip: Option<f64>,
    /// Per muscle, the afferents' length offset and force gain (0 and 1: read as it is).
    afferents: [(f64, f64); 7],
    /// Controller steps per physics step.
    controller_substeps: usize,
    toe_radius: f64,
    mechanics: Mechanics,
    neuron_names: Vec<String>,
}

/// Both legs' neuron names (`LEG/NAME`), in the order of [`Observation::neurons`].
fn leg_neuron_names(lc: &LegController) -> Vec<String> {
    LEGS.iter()
        .flat_map(|leg| lc.neuron_names().iter().map(move |n| format!("{leg}/{n}")))
        .collect()
}

/// The neuron names a simulation of `params` has ([`Simulation::neuron_names`]), from
/// the controller alone: no body is built.
pub fn neuron_names(params: &ParamSet) -> Result<Vec<String>, ParamError> {
    let lc = LegController::new(&params.controller, params.sim.dt_ms.value * 1e-3)?;
    Ok(leg_neuron_names(&lc))
}

/// The controller as this body's sensors read it: an NPG length sensor with `relative_to`
/// has its threshold moved by what it reads at the neutral posture (the fibre's neutral
/// length plus its afferent offset) minus that reference. `validate` has checked that such
/// a sensor reads a length.
fn thresholds_on_body(
    c: &crate::params::ControllerParams,
    muscles: &MuscleSet,
    afferents: &[(f64, f64); 7],
) -> crate::params::ControllerParams {
    let mut c = c.clone();
    let neutral = muscles.neutral_lengths();
    for sn in c.npg.sensory.values_mut() {
        if let (Some(r), Some(Signal::Length(i))) = (&sn.relative_to, Signal::parse(&sn.signal)) {
            sn.s_off.value += neutral[i] + afferents[i].0 - r.value;
        }
    }
    c
}

/// How often the support position is sampled for speed (steps of 10 ms).
const TRACK_EVERY_S: f64 = 0.01;

impl Simulation {
    /// A new run from a parameter set, at its own time step.
    pub fn new(params: ParamSet) -> Result<Self, ParamError> {
        let dt = params.sim.dt_ms.value * 1e-3;
        Self::with_dt(params, dt)
    }

    /// A new run with an explicit time step (s).
    pub fn with_dt(params: ParamSet, dt: f64) -> Result<Self, ParamError> {
        check_dt(dt).map_err(|message| ParamError {
            path: "dt".into(),
            message,
        })?;
        params.validate()?;
        let substeps = params.sim.controller_substeps();
        let muscles = MuscleSet::from_params(&params.body);
        let afferents: [(f64, f64); 7] = std::array::from_fn(|i| {
            let a = params.controller.afferents.get(MUSCLES[i]);
            let v = |p: Option<&crate::params::P>, d: f64| p.map_or(d, |p| p.value);
            (
                v(a.and_then(|a| a.length_offset.as_ref()), 0.0),
                v(a.and_then(|a| a.force_gain.as_ref()), 1.0),
            )
        });
        let controller = thresholds_on_body(&params.controller, &muscles, &afferents);
        let mut lc = LegController::new(&controller, dt / substeps as f64)?;
        lc.start_in(Phase::E);
        let body = Body::new(
            &params.body,
            dt,
            params.sim.solver_iterations.value as usize,
        );
        let fibres = [0, 1].map(|leg| muscles.rest(&body.joints(leg).0));
        let neuron_names = leg_neuron_names(&lc);
        let mut sim = Self {
            dt,
            body,
            muscles,
            fibres,
            lcs: [lc.clone(), lc],
            acts: [[0.0; 7]; 2],
            last: [[MuscleState::default(); 7]; 2],
            last_limit: [[0.0; 3]; 2],
            t: 0.0,
            step: 0,
            psi: 0.0,
            ramp: None,
            stim_until: [f64::NEG_INFINITY; 2],
            stim_ms: params.controller.npg.first_step_ms.value,
            forces: Vec::new(),
            pushed: Vec::new(),
            impulses: Vec::new(),
            contact: [false; 2],
            phase: [Phase::E; 2],
            status: Status::Running,
            events: Vec::new(),
            gait: Gait::default(),
            hip_min: params.sim.fall.hip_height_min.value,
            pitch_max: params.sim.fall.pitch_max_deg.value.to_radians(),
            stall_s: params.sim.fall.stall_s.value,
            last_touch_down: None,
            mn_clip: params.controller.mn_clip.as_ref().map(|c| c.value),
            afferents,
            controller_substeps: substeps,
            toe_radius: params.body.toe_radius.value,
            mechanics: Mechanics::start(0.0),
            neuron_names,
            params,
        };
        sim.contact = [0, 1].map(|l| sim.body.contact(l));
        sim.gait.sample_support(0.0, sim.body.support_pose().x);
        Ok(sim)
    }

    pub fn params(&self) -> &ParamSet {
        &self.params
    }
    pub fn dt(&self) -> f64 {
        self.dt
    }
    pub fn time(&self) -> f64 {
        self.t
    }
    pub fn step_count(&self) -> u64 {
        self.step
    }
    pub fn psi(&self) -> f64 {
        self.psi
    }
    pub fn status(&self) -> Status {
        self.status
    }
    pub fn fallen(&self) -> bool {
        matches!(self.status, Status::Fallen { .. })
    }
    /// The rig, read-only (its mechanics for tests and measurements).
    pub fn body(&self) -> &Body {
        &self.body
    }
    pub fn gait(&self) -> &Gait {
        &self.gait
    }
    /// Keep a bounded gait log ([`Gait::bounded`]): the last `keep` steps of each leg, and
    /// the figures from each of `windows`' starts up to now as running sums, for a run
    /// that may last for ever. Only before the first step.
    pub fn bound_gait(&mut self, keep: usize, windows: &[f64]) {
        assert_eq!(self.step, 0, "a gait log is bounded before the run starts");
        self.gait = Gait::bounded(keep, windows);
        self.gait.sample_support(self.t, self.body.support_pose().x);
    }
    /// The touch sensor of a leg, as the controller sees it.
    pub fn contact(&self, leg: Leg) -> bool {
        self.contact[leg.index()]
    }
    pub fn controller(&self, leg: Leg) -> &LegController {
        &self.lcs[leg.index()]
    }
    /// Stable names of all neurons of both legs (`left/npg/E/H`, ...).
    pub fn neuron_names(&self) -> &[String] {
        &self.neuron_names
    }

    /// Set the descending drive Psi in [0, 1] (applies from the next step).
    pub fn set_psi(&mut self, psi: f64) -> Result<(), InputError> {
        check_psi(psi)?;
        self.ramp = None;
        self.psi = psi;
        Ok(())
    }

    /// Ramp Psi linearly to `psi` over `ramp_s` seconds.
    pub fn ramp_psi(&mut self, psi: f64, ramp_s: f64) -> Result<(), InputError> {
        check_psi(psi)?;
        check_ramp(ramp_s)?;
        if ramp_s == 0.0 {
            return self.set_psi(psi);
        }
        self.ramp = Some(PsiRamp {
            t0: self.t,
            from: self.psi,
            t1: self.t + ramp_s,
            to: psi,
        });
        Ok(())
    }

    /// Evoke the first step of a leg: a short stimulus exciting H of F and inhibiting Q of E.
    pub fn first_step(&mut self, leg: Leg) {
        self.stim_until[leg.index()] = self.t + self.stim_ms * 1e-3;
        // From now on the legs are expected to step.
        self.last_touch_down.get_or_insert([self.t; 2]);
    }

    /// The mechanics (joint-limit shares, muscle loads) since the window began.
    pub fn mechanics(&self) -> MechanicsReport {
        self.mechanics.report()
    }

    /// Begin a new mechanics window now (e.g. after a warm-up).
    pub fn start_mechanics(&mut self) {
        self.mechanics = Mechanics::start(self.t);
    }

    /// An impulse (N s) on a named body, applied at the next step boundary.
    pub fn impulse(&mut self, body: &str, j: [f64; 2]) -> Result<(), InputError> {
        self.push(body, Push::Impulse { impulse: j })
    }

    /// A constant force (N) on a named body for `duration_s`.
    pub fn force(&mut self, body: &str, f: [f64; 2], duration_s: f64) -> Result<(), InputError> {
        self.push(
            body,
            Push::Force {
                force: f,
                duration_s,
            },
        )
    }

    /// Apply a perturbation to a named body from the next step boundary.
    pub fn push(&mut self, body: &str, push: Push) -> Result<(), InputError> {
        let body = push.check(body)?;
        let part = BodyPart::parse(body).expect("every body name resolves");
        match push {
            Push::Impulse { impulse } => self.impulses.push((part, impulse)),
            Push::Force { force, duration_s } => self.forces.push(Force {
                body: part,
                f: force,
                until: self.t + duration_s,
            }),
        }
        // Reported as an event of the step at whose start it applies.
        self.pushed.push((body, push));
        Ok(())
    }

    /// Apply an input from the next step boundary.
    pub fn apply(&mut self, input: &Input) -> Result<(), InputError> {
        match input {
            Input::Psi { psi, ramp_s } => self.ramp_psi(*psi, *ramp_s),
            Input::FirstStep { first_step } => {
                self.first_step(*first_step);
                Ok(())
            }
            Input::Push { body, push } => self.push(body, *push),
        }
    }

    /// Where a push on a named body acts (world, m), or None for an unknown body.
    pub fn push_point(&self, body: &str) -> Option<[f64; 2]> {
        BodyPart::parse(body).map(|b| {
            let (_, p) = self.body.push_point(b);
            [p.x, p.y]
        })
    }

    fn sensors(&self, leg: usize, q: &[f64; 3], qd: &[f64; 3]) -> ([MuscleState; 7], Sensors) {
        let ms = self
            .muscles
            .states(q, qd, &self.acts[leg], &self.fibres[leg]);
        // x + 0 and 1 * f are exact: uncalibrated muscles read bit for bit what they are.
        let sensors = Sensors {
            x: std::array::from_fn(|i| ms[i].x + self.afferents[i].0),
            v: ms.map(|m| m.v),
            f: std::array::from_fn(|i| self.afferents[i].1 * ms[i].f),
            contact: self.contact[leg],
        };
        (ms, sensors)
    }

    /// Advance one time step. Returns the events of this step. After a fall this does
    /// nothing: the run has ended and the state stays as it was at the fall.
    pub fn step(&mut self) -> &[Event] {
        self.events.clear();
        if self.fallen() {
            return &self.events;
        }
        if let Some(r) = &self.ramp {
            // A ramp too short to move the clock (t + ramp_s == t) is a step: 0 / 0 would
            // give Psi NaN for one step.
            let span = r.t1 - r.t0;
            let s = if span > 0.0 {
                ((self.t - r.t0) / span).clamp(0.0, 1.0)
            } else {
                1.0
            };
            if s >= 1.0 {
                // The ramp's end is exactly its target.
                self.psi = r.to;
                self.ramp = None;
            } else {
                self.psi = r.from + (r.to - r.from) * s;
            }
        }
        for (body, push) in std::mem::take(&mut self.pushed) {
            self.events.push(Event::Push {
                t: self.t,
                body,
                push,
            });
        }
        self.body.begin_step();
        // An impulse is delivered as a force over this one step: rapier recomputes the
        // velocities of multibody links from the joint velocities, so a velocity change
        // applied to a link directly would be lost.
        for (part, j) in std::mem::take(&mut self.impulses) {
            self.body.add_force(part, [j[0] / self.dt, j[1] / self.dt]);
        }
        self.forces.retain(|f| f.until > self.t);
        for f in &self.forces {
            self.body.add_force(f.body, f.f);
        }
        let mut sensors = [Sensors::default(); 2];
        for leg in 0..2 {
            let (q, qd) = self.body.joints(leg);
            let (ms, s) = self.sensors(leg, &q, &qd);
            self.muscles.advance(&mut self.fibres[leg], &ms, self.dt);
            // Semi-implicit: the solver integrates each joint's damping (passive, and the
            // linearised force-velocity damping of its muscles) implicitly; the explicit
            // torque is the remainder, so the total at the current state is exact.
            let muscle = self.muscles.torques(&ms);
            let c_muscle = self.muscles.joint_damping(&ms);
            let passive = self.body.passive(&q);
            let mut tau = [0.0; 3];
            let mut limit = [0.0; 3];
            for j in 0..3 {
                let damping = passive[j].damping + c_muscle[j];
                let tau_passive = passive[j].torque(q[j], qd[j]);
                tau[j] = muscle[j] + tau_passive + damping * qd[j];
                // The joint stop's part: all of the passive torque but the viscous damping.
                limit[j] = tau_passive + self.body.joint_damping() * qd[j];
                self.body.set_damping(leg, j, damping);
            }
            let clip = self.mn_clip;
            let sample = LegSample {
                q,
                limit,
                muscle,
                force: std::array::from_fn(|i| ms[i].f / self.muscles.muscles[i].fmax),
                length: ms.map(|m| m.x),
                clipped: std::array::from_fn(|i| clip.is_some_and(|c| ms[i].a >= c - 1e-12)),
            };
            self.mechanics.add_leg(self.dt, &sample);
            self.body.apply_joint_torques(leg, &tau);
            self.last[leg] = ms;
            self.last_limit[leg] = limit;
            sensors[leg] = s;
        }
        self.mechanics.add_time(self.dt);
        self.body.step();
        self.t = (self.step + 1) as f64 * self.dt;
        self.step += 1;
        for leg in 0..2 {
            let stim = if self.t <= self.stim_until[leg] + 1e-12 {
                1.0
            } else {
                0.0
            };
            // Split-rate: the network's substeps see this physics step's sensors.
            for _ in 0..self.controller_substeps {
                self.lcs[leg].step(&sensors[leg], self.psi, stim);
            }
            self.acts[leg] = self.lcs[leg].activations();
        }
        self.detect_events();
        self.check_fall();
        &self.events
    }

    fn toe_rel_x(&self, leg: usize) -> f64 {
        self.body.toe(leg)[0] - self.body.hip()[0]
    }

    fn detect_events(&mut self) {
        let t = self.t;
        for (l, leg) in [Leg::Left, Leg::Right].into_iter().enumerate() {
            let c = self.body.contact(l);
            if c != self.contact[l] {
                let toe_rel_x = self.toe_rel_x(l);
                self.contact[l] = c;
                if c {
                    if let Some(td) = &mut self.last_touch_down {
                        td[l] = t;
                    }
                    self.gait.touch_down(l, t, toe_rel_x);
                    self.events.push(Event::TouchDown { leg, t, toe_rel_x });
                } else {
                    self.gait.lift_off(l, t, toe_rel_x);
                    self.events.push(Event::LiftOff { leg, t, toe_rel_x });
                }
            }
            let toe = self.body.toe(l)[1] - self.toe_radius;
            self.gait.toe_height(l, toe);
            let phase = self.lcs[l].phase();
            let sn = self.lcs[l].npg_sensors();
            self.mechanics.add_sensors(self.dt, phase, &sn);
            if phase != self.phase[l] {
                self.mechanics.add_sensor_switch(self.phase[l], &sn);
                self.phase[l] = phase;
                if phase == Phase::F {
                    self.gait.flexor_onset(l, t);
                }
                let x = self.last[l].map(|m| m.x);
                let other_down = self.body.contact(1 - l);
                self.mechanics.add_switch(
                    phase,
                    x[Muscle::IP.index()],
                    x[Muscle::AB.index()],
                    other_down,
                );
                self.events.push(Event::Phase { leg, t, phase });
            }
        }
        let samples = (TRACK_EVERY_S / self.dt).round().max(1.0) as u64;
        if self.step.is_multiple_of(samples) {
            self.gait.sample_support(t, self.body.support_pose().x);
        }
    }

    fn check_fall(&mut self) {
        let trunk = self.body.trunk_pose();
        let hip = self.body.hip();
        let finite = trunk.angle.is_finite()
            && hip.iter().all(|v| v.is_finite())
            && (0..2).all(|l| self.body.joints(l).0.iter().all(|q| q.is_finite()))
            && self.acts.iter().flatten().all(|a| a.is_finite());
        let reason = if !finite || self.body.diverged() {
            Some(FallReason::Diverged)
        } else if hip[1] < self.hip_min {
            Some(FallReason::HipTooLow)
        } else if trunk.angle.abs() > self.pitch_max {
            Some(FallReason::Pitch)
        } else if self
            .last_touch_down
            .is_some_and(|td| td.iter().any(|&t| self.t - t > self.stall_s))
        {
            Some(FallReason::Stalled)
        } else {
            None
        };
        if let Some(reason) = reason {
            self.status = Status::Fallen { t: self.t, reason };
            self.events.push(Event::Fall { t: self.t, reason });
        }
    }

    /// Run until `t_end` (s) or a fall; returns whether it is still running.
    pub fn run_until(&mut self, t_end: f64) -> bool {
        while self.t < t_end - 0.5 * self.dt && !self.fallen() {
            self.step();
        }
        !self.fallen()
    }

    /// The observable state now.
    pub fn observe(&self) -> Observation {
        let legs = [0, 1].map(|l| {
            let (q, qd) = self.body.joints(l);
            let lc = &self.lcs[l];
            LegObs {
                joints: q,
                joint_velocities: qd,
                muscles: self.last[l],
                phase: lc.phase(),
                synergies: lc.synergy_active(),
                contact: self.contact[l],
                points: self.body.leg_points(l),
                toe_rel_x: self.toe_rel_x(l),
                ground_force: self.body.ground_force(l),
                limit_torque: self.last_limit[l],
            }
        });
        let mut bodies = vec![
            ("support".to_string(), self.body.support_pose()),
            ("trunk".to_string(), self.body.trunk_pose()),
        ];
        for (l, leg) in LEGS.iter().enumerate() {
            for (k, link) in LINKS.iter().enumerate() {
                bodies.push((format!("{leg}/{link}"), self.body.link_pose(l, k)));
            }
        }
        Observation {
            t: self.t,
            step: self.step,
            psi: self.psi,
            status: self.status,
            support: self.body.support_pose(),
            support_speed: self.body.support_speed(),
            trunk: self.body.trunk_pose(),
            hip: self.body.hip(),
            com: self.body.centre_of_mass(),
            legs,
            bodies,
            neurons: self
                .lcs
                .iter()
                .flat_map(|lc| lc.outputs().iter().copied())
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_ramp_too_short_for_the_clock_is_a_step() {
        // Found by the API fuzz test: POST /api/psi with ramp_s 1e-300 once t > 0 gave
        // t1 == t0, and Psi NaN for one step.
        let mut sim =
            Simulation::new(ParamSet::named(crate::params::DEFAULT_SET).unwrap()).unwrap();
        sim.first_step(Leg::Left);
        for _ in 0..100 {
            sim.step();
        }
        for (psi, ramp_s) in [(0.4, 1e-300), (0.4, 1e-300), (0.1, f64::MIN_POSITIVE)] {
            sim.ramp_psi(psi, ramp_s).unwrap();
            sim.step();
            assert_eq!(sim.psi(), psi, "ramp_s {ramp_s:e}");
            sim.step();
            assert_eq!(sim.psi(), psi);
        }
        assert!(!sim.fallen());
    }

    #[test]
    fn neuron_names_without_a_body_are_the_simulations() {
        for name in ["spec", crate::params::DEFAULT_SET, "oscillator"] {
            let p = ParamSet::named(name).unwrap();
            let names = neuron_names(&p).unwrap();
            assert_eq!(names, Simulation::new(p).unwrap().neuron_names(), "{name}");
            assert!(names.iter().any(|n| n == "right/npg/E/H"));
        }
    }
}

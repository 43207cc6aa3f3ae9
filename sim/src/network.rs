//! A neural network as data: named neurons of the kinds in [`crate::neuron`] and weighted
//! synapses between them. The leg controller is built on this. It is stepped from flat
//! arrays compiled from the wiring (the `Plan`): no allocation, lookup or dispatch on a
//! neuron's kind in the step.
//!
//! Update rule per step: dynamic neurons (interneurons, sensory neurons) integrate the
//! outputs of the previous step (synchronous update); then the instantaneous neurons (IM,
//! VG, MN) are evaluated in dependency order on the fresh outputs.

use crate::neuron::{self, Interneuron, Sensory, State};

/// A sensor signal a sensory neuron reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Signal {
    /// Normalised length x_m (its derivative is the normalised speed v_m).
    Length(usize),
    /// Force f_m (N).
    Force(usize),
    /// Foot contact, 0 or 1.
    Contact,
}

impl Signal {
    /// `x_IP`, `f_Sol`, `contact`.
    pub fn parse(s: &str) -> Option<Self> {
        if s == "contact" {
            return Some(Signal::Contact);
        }
        let (kind, m) = s.split_once('_')?;
        let i = crate::Muscle::parse(m)?.index();
        match kind {
            "x" => Some(Signal::Length(i)),
            "f" => Some(Signal::Force(i)),
            _ => None,
        }
    }
}

/// What the sensory neurons read in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Sensors {
    pub x: [f64; 7],
    pub v: [f64; 7],
    pub f: [f64; 7],
    pub contact: bool,
}

impl Sensors {
    /// Signal value and its time derivative.
    pub fn read(&self, s: Signal) -> (f64, f64) {
        match s {
            Signal::Length(i) => (self.x[i], self.v[i]),
            Signal::Force(i) => (self.f[i], 0.0),
            Signal::Contact => (if self.contact { 1.0 } else { 0.0 }, 0.0),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Kind {
    /// Output set from outside (TI = 1, Psi, a stimulus).
    Source,
    Inter(Interneuron),
    Sensory(Sensory, Signal),
    /// Instantaneous linear neuron (IM).
    Instant {
        gamma: f64,
        theta: f64,
    },
    /// Variable-gain neuron: synapses tagged `ch2` form the gain channel.
    VariableGain,
    Motor {
        clip: Option<f64>,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Synapse {
    pub from: usize,
    pub weight: f64,
    /// Second channel of a variable-gain neuron.
    pub ch2: bool,
}

/// The most neurons a network holds. Neuron ids in the step are `u8` and the outputs and
/// states fixed-size arrays of this length, so the step's loads need no bounds checks.
pub const MAX_NEURONS: usize = 256;

type Id = u8;

/// One synapse as the step reads it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Input {
    from: Id,
    weight: f64,
}

/// A neuron's inputs of one sign or channel: `start..end` in [`Plan::inputs`].
#[derive(Debug, Clone, Copy, PartialEq)]
struct Span(u32, u32);

/// The network compiled for stepping (rebuilt on every change of its wiring): each kind's
/// neurons in one flat list, their synapses back to back in one array, split by sign or
/// channel at build time, in their order of connection. Every sum adds the same terms in
/// the same order as one loop over a neuron's synapses would: the step is bit-identical
/// to that reading of the update rule (test `the_compiled_step_equals_the_update_rule`).
#[derive(Debug, Clone, PartialEq, Default)]
struct Plan {
    inputs: Vec<Input>,
    /// Excitatory and inhibitory inputs.
    inter: Vec<(Id, Interneuron, Span, Span)>,
    /// Inhibitory inputs (a sensory neuron's drive is its signal).
    sensory: Vec<(Id, Sensory, Signal, Span)>,
    /// IM, then VG, then MN: the instantaneous kinds in dependency order.
    linear: Vec<(Id, f64, f64, Span, Span)>,
    gain: Vec<(Id, Span, Span)>,
    motor: Vec<(Id, Option<f64>, Span)>,
}

impl Plan {
    fn new(kinds: &[Kind], synapses: &[Vec<Synapse>]) -> Self {
        let mut plan = Plan::default();
        for (i, (kind, syn)) in kinds.iter().zip(synapses).enumerate() {
            let id = i as Id;
            let mut span = |keep: &dyn Fn(&Synapse) -> bool| {
                let start = plan.inputs.len() as u32;
                plan.inputs
                    .extend(syn.iter().filter(|s| keep(s)).map(|s| Input {
                        from: s.from as Id,
                        weight: s.weight,
                    }));
                Span(start, plan.inputs.len() as u32)
            };
            let exc = |s: &Synapse| s.weight >= 0.0;
            // (JSON carries no NaN: every weight is one or the other.)
            let inh = |s: &Synapse| s.weight < 0.0;
            match *kind {
                Kind::Source => {}
                Kind::Inter(n) => {
                    let e = span(&exc);
                    plan.inter.push((id, n, e, span(&inh)));
                }
                Kind::Sensory(n, sig) => plan.sensory.push((id, n, sig, span(&inh))),
                Kind::Instant { gamma, theta } => {
                    let e = span(&exc);
                    plan.linear.push((id, gamma, theta, e, span(&inh)));
                }
                Kind::VariableGain => {
                    let c1 = span(&|s| !s.ch2);
                    plan.gain.push((id, c1, span(&|s| s.ch2)));
                }
                Kind::Motor { clip } => plan.motor.push((id, clip, span(&|_| true))),
            }
        }
        plan
    }

    fn of(&self, span: Span) -> &[Input] {
        &self.inputs[span.0 as usize..span.1 as usize]
    }
}

/// The sum of a span's weighted outputs: `+=` for an excitatory one, `-=` (the magnitude)
/// for an inhibitory one, from 0 in connection order.
fn add_up(inputs: &[Input], out: &[f64; MAX_NEURONS]) -> f64 {
    let mut sum = 0.0;
    for s in inputs {
        sum += out[s.from as usize] * s.weight;
    }
    sum
}

fn magnitude(inputs: &[Input], out: &[f64; MAX_NEURONS]) -> f64 {
    let mut sum = 0.0;
    for s in inputs {
        sum -= out[s.from as usize] * s.weight;
    }
    sum
}

#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    names: Vec<String>,
    kinds: Vec<Kind>,
    inputs: Vec<Vec<Synapse>>,
    plan: Plan,
    state: Box<[State; MAX_NEURONS]>,
    out: Box<[f64; MAX_NEURONS]>,
    /// The outputs of the previous step, which the dynamic neurons read.
    prev: Box<[f64; MAX_NEURONS]>,
}

impl Default for Network {
    fn default() -> Self {
        Self::new()
    }
}

impl Network {
    pub fn new() -> Self {
        Self {
            names: Vec::new(),
            kinds: Vec::new(),
            inputs: Vec::new(),
            plan: Plan::default(),
            state: Box::new([State::default(); MAX_NEURONS]),
            out: Box::new([0.0; MAX_NEURONS]),
            prev: Box::new([0.0; MAX_NEURONS]),
        }
    }

    /// Add a neuron; names must be unique, at most [`MAX_NEURONS`].
    pub fn add(&mut self, name: impl Into<String>, kind: Kind) -> Result<usize, String> {
        let name = name.into();
        if self.index(&name).is_some() {
            return Err(format!("duplicate neuron `{name}`"));
        }
        if self.names.len() == MAX_NEURONS {
            return Err(format!(
                "`{name}`: a network holds at most {MAX_NEURONS} neurons"
            ));
        }
        self.names.push(name);
        self.kinds.push(kind);
        self.inputs.push(Vec::new());
        self.plan = Plan::new(&self.kinds, &self.inputs);
        Ok(self.names.len() - 1)
    }

    pub fn connect(&mut self, from: usize, to: usize, weight: f64, ch2: bool) {
        assert!(from < self.names.len(), "no neuron {from}");
        self.inputs[to].push(Synapse { from, weight, ch2 });
        self.plan = Plan::new(&self.kinds, &self.inputs);
    }

    /// Connect by name; an unknown name is an error naming it.
    pub fn connect_named(
        &mut self,
        from: &str,
        to: &str,
        weight: f64,
        ch2: bool,
    ) -> Result<(), String> {
        let f = self
            .index(from)
            .ok_or_else(|| format!("unknown neuron `{from}`"))?;
        let t = self
            .index(to)
            .ok_or_else(|| format!("unknown neuron `{to}`"))?;
        self.connect(f, t, weight, ch2);
        Ok(())
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    pub fn names(&self) -> &[String] {
        &self.names
    }

    pub fn outputs(&self) -> &[f64] {
        &self.out[..self.names.len()]
    }

    pub fn output(&self, i: usize) -> f64 {
        self.out[i]
    }

    pub fn state(&self, i: usize) -> State {
        self.state[i]
    }

    pub fn kind(&self, i: usize) -> Kind {
        self.kinds[i]
    }

    pub fn inputs(&self, i: usize) -> &[Synapse] {
        &self.inputs[i]
    }

    /// Overwrite a neuron's state and output (initial conditions).
    pub fn set_state(&mut self, i: usize, state: State) {
        self.state[i] = state;
        self.out[i] = match &self.kinds[i] {
            Kind::Inter(n) => n.output(&state),
            _ => self.out[i],
        };
    }

    pub fn set_source(&mut self, i: usize, value: f64) {
        debug_assert!(matches!(self.kinds[i], Kind::Source));
        self.out[i] = value;
    }

    /// One step with the given sensor readings.
    pub fn step(&mut self, sensors: &Sensors) {
        let n = self.names.len();
        self.prev[..n].copy_from_slice(&self.out[..n]);
        let (plan, prev, out, state) = (&self.plan, &*self.prev, &mut *self.out, &mut self.state);
        for &(i, ref neuron, exc, inh) in &plan.inter {
            let (exc, inh) = (add_up(plan.of(exc), prev), magnitude(plan.of(inh), prev));
            out[i as usize] = neuron.step(&mut state[i as usize], exc, inh);
        }
        for &(i, ref neuron, signal, inh) in &plan.sensory {
            let (s, ds) = sensors.read(signal);
            let inh = magnitude(plan.of(inh), prev);
            out[i as usize] = neuron.step(&mut state[i as usize], s, ds, inh);
        }
        for &(i, gamma, theta, exc, inh) in &plan.linear {
            let (exc, inh) = (add_up(plan.of(exc), out), magnitude(plan.of(inh), out));
            out[i as usize] = neuron::instant_linear(exc, inh, gamma, theta);
        }
        for &(i, c1, c2) in &plan.gain {
            let (c1, c2) = (add_up(plan.of(c1), out), add_up(plan.of(c2), out));
            out[i as usize] = neuron::variable_gain(c1, c2);
        }
        for &(i, clip, all) in &plan.motor {
            let sum: f64 = plan
                .of(all)
                .iter()
                .map(|s| out[s.from as usize] * s.weight)
                .sum();
            out[i as usize] = neuron::motor(sum, clip);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn synchronous_update_uses_previous_outputs() {
        let mut net = Network::new();
        let ti = net.add("TI", Kind::Source).unwrap();
        let n = Interneuron {
            gamma: 1.0,
            theta: 0.0,
            k: 1.0,
            linear: true,
        };
        let a = net.add("a", Kind::Inter(n)).unwrap();
        let b = net.add("b", Kind::Inter(n)).unwrap();
        net.connect(ti, a, 0.5, false);
        net.connect(a, b, 1.0, false);
        net.set_source(ti, 1.0);
        net.step(&Sensors::default());
        assert_eq!(net.output(a), 0.5);
        assert_eq!(net.output(b), 0.0, "b sees a's output of the previous step");
        net.step(&Sensors::default());
        assert_eq!(net.output(b), 0.5);
    }

    #[test]
    fn instantaneous_chain_and_channels() {
        let mut net = Network::new();
        let ti = net.add("TI", Kind::Source).unwrap();
        let mn = net.add("mn", Kind::Motor { clip: None }).unwrap();
        let vg = net.add("vg", Kind::VariableGain).unwrap();
        let im = net
            .add(
                "im",
                Kind::Instant {
                    gamma: 1.0,
                    theta: 0.0,
                },
            )
            .unwrap();
        net.connect(ti, im, 0.2, false);
        net.connect(ti, vg, 0.5, false);
        net.connect(ti, vg, 0.3, true);
        net.connect(im, mn, 1.0, false);
        net.connect(vg, mn, 1.0, false);
        net.set_source(ti, 1.0);
        net.step(&Sensors::default());
        // same step: IM 0.2, VG 0.5*0.3, MN their sum
        assert!((net.output(mn) - (0.2 + 0.15)).abs() < 1e-15);
    }

    #[test]
    fn duplicate_and_unknown_names_are_errors() {
        let mut net = Network::new();
        net.add("x", Kind::Source).unwrap();
        assert!(net.add("x", Kind::Source).is_err());
        assert!(net
            .connect_named("x", "y", 1.0, false)
            .unwrap_err()
            .contains("`y`"));
    }

    #[test]
    fn signals_parse() {
        assert_eq!(Signal::parse("x_IP"), Some(Signal::Length(0)));
        assert_eq!(Signal::parse("f_Sol"), Some(Signal::Force(6)));
        assert_eq!(Signal::parse("contact"), Some(Signal::Contact));
        assert_eq!(Signal::parse("v_IP"), None);
        assert_eq!(Signal::parse("x_XX"), None);
    }
}

//! A neural network as data: named neurons of the kinds in [`crate::neuron`] and weighted
//! synapses between them, stepped by one loop. The leg controller is built on this.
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

impl Kind {
    fn is_dynamic(&self) -> bool {
        matches!(self, Kind::Inter(_) | Kind::Sensory(..))
    }
    /// Evaluation order of the instantaneous kinds: IM before VG before MN.
    fn rank(&self) -> u8 {
        match self {
            Kind::Instant { .. } => 0,
            Kind::VariableGain => 1,
            Kind::Motor { .. } => 2,
            _ => 3,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Synapse {
    pub from: usize,
    pub weight: f64,
    /// Second channel of a variable-gain neuron.
    pub ch2: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    names: Vec<String>,
    kinds: Vec<Kind>,
    inputs: Vec<Vec<Synapse>>,
    state: Vec<State>,
    out: Vec<f64>,
    next: Vec<f64>,
    dynamic: Vec<usize>,
    instant: Vec<usize>,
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
            state: Vec::new(),
            out: Vec::new(),
            next: Vec::new(),
            dynamic: Vec::new(),
            instant: Vec::new(),
        }
    }

    /// Add a neuron; names must be unique.
    pub fn add(&mut self, name: impl Into<String>, kind: Kind) -> Result<usize, String> {
        let name = name.into();
        if self.index(&name).is_some() {
            return Err(format!("duplicate neuron `{name}`"));
        }
        let i = self.names.len();
        self.names.push(name);
        self.kinds.push(kind);
        self.inputs.push(Vec::new());
        self.state.push(State::default());
        self.out.push(0.0);
        self.next.push(0.0);
        if kind.is_dynamic() {
            self.dynamic.push(i);
        } else if kind.rank() < 3 {
            self.instant.push(i);
            let kinds = &self.kinds;
            self.instant.sort_by_key(|&j| (kinds[j].rank(), j));
        }
        Ok(i)
    }

    pub fn connect(&mut self, from: usize, to: usize, weight: f64, ch2: bool) {
        self.inputs[to].push(Synapse { from, weight, ch2 });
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
        &self.out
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

    fn sums(&self, i: usize) -> (f64, f64) {
        let (mut exc, mut inh) = (0.0, 0.0);
        for s in &self.inputs[i] {
            let x = self.out[s.from] * s.weight;
            if s.weight >= 0.0 {
                exc += x;
            } else {
                inh -= x;
            }
        }
        (exc, inh)
    }

    /// One step with the given sensor readings.
    pub fn step(&mut self, sensors: &Sensors) {
        for k in 0..self.dynamic.len() {
            let i = self.dynamic[k];
            let (exc, inh) = self.sums(i);
            let st = &mut self.state[i];
            self.next[i] = match &self.kinds[i] {
                Kind::Inter(n) => n.step(st, exc, inh),
                Kind::Sensory(n, sig) => {
                    let (s, ds) = sensors.read(*sig);
                    n.step(st, s, ds, inh)
                }
                _ => unreachable!("only dynamic kinds are listed"),
            };
        }
        for &i in &self.dynamic {
            self.out[i] = self.next[i];
        }
        for k in 0..self.instant.len() {
            let i = self.instant[k];
            self.out[i] = match self.kinds[i] {
                Kind::Instant { gamma, theta } => {
                    let (exc, inh) = self.sums(i);
                    neuron::instant_linear(exc, inh, gamma, theta)
                }
                Kind::VariableGain => {
                    let (mut c1, mut c2) = (0.0, 0.0);
                    for s in &self.inputs[i] {
                        let x = self.out[s.from] * s.weight;
                        if s.ch2 {
                            c2 += x
                        } else {
                            c1 += x
                        }
                    }
                    neuron::variable_gain(c1, c2)
                }
                Kind::Motor { clip } => {
                    let sum: f64 = self.inputs[i]
                        .iter()
                        .map(|s| self.out[s.from] * s.weight)
                        .sum();
                    neuron::motor(sum, clip)
                }
                _ => unreachable!("only instantaneous kinds are listed"),
            };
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

//! The observed time series of a leg, one vocabulary for every output: the Rerun traces
//! (`rerun_log`) and the trace tables (`felis run --trace`, `table`).

use felis_sim::{sim::LegObs, Phase, JOINTS, MUSCLES, SYNERGIES};

/// The traces' default rate: 5 ms, 20 steps of the default 0.25 ms.
pub const DEFAULT_TRACE_HZ: f64 = 200.0;

/// What the traces hold and how often, the same options wherever traces are made: the
/// trace table of `felis run --trace` and `felis record --trace`, and the Rerun traces of
/// `felis record` and `felis serve`.
#[derive(clap::Args, Debug, Clone, Copy)]
pub struct Tracing {
    /// Trace rows per simulated second. Rows fall at t = 0, 1/HZ, 2/HZ, ..., so 1/HZ must
    /// be a whole number of time steps (the default: 20 steps of 0.25 ms).
    #[arg(long = "trace-hz", value_name = "HZ", default_value_t = DEFAULT_TRACE_HZ)]
    pub hz: f64,
    /// Which neurons the traces hold: `npg` (each leg's 14 NPG neurons) or `all` (every
    /// neuron of both controllers: NPG, MOSS, PFCM and the motor neurons).
    #[arg(long, value_enum, default_value_t)]
    pub neurons: Neurons,
}

impl Default for Tracing {
    fn default() -> Self {
        Self {
            hz: DEFAULT_TRACE_HZ,
            neurons: Neurons::Npg,
        }
    }
}

impl Tracing {
    /// The rate checked against the time step `dt` (s): evenly spaced rows need a whole
    /// number of steps between them.
    pub fn check(&self, dt: f64) -> anyhow::Result<()> {
        let steps = 1.0 / (self.hz * dt);
        if !(self.hz.is_finite() && self.hz > 0.0 && steps >= 1.0 - 1e-9) {
            anyhow::bail!(
                "--trace-hz {}: must be > 0 and at most the step rate, {} Hz",
                self.hz,
                1.0 / dt
            );
        }
        if (steps - steps.round()).abs() > 1e-6 * steps {
            anyhow::bail!(
                "--trace-hz {}: 1/{} s is not a whole number of {} ms steps, so rows would be unevenly spaced; use a rate that divides {} Hz",
                self.hz,
                self.hz,
                dt * 1e3,
                1.0 / dt
            );
        }
        Ok(())
    }
}

/// Which neurons are traced: the NPG's (light, the default) or every neuron of both
/// controllers (NPG, MOSS, PFCM, motor neurons).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Neurons {
    #[default]
    Npg,
    All,
}

/// Samples at t = 0, P, 2P, ... of simulated time: due at the first step at or after each
/// multiple of the period P (one sample per multiple, however long a gap between calls).
pub struct Every {
    period_s: f64,
    next: u64,
}

impl Every {
    pub fn new(hz: f64) -> Self {
        Every {
            period_s: 1.0 / hz,
            next: 0,
        }
    }

    /// Whether a sample is due at `t`; if so, the next is due at the following multiple.
    pub fn due(&mut self, t: f64) -> bool {
        // A multiple computed, not summed, so that no drift builds up over a long run.
        let t = t + 1e-9;
        if t < self.next as f64 * self.period_s {
            return false;
        }
        self.next = (t / self.period_s).floor() as u64 + 1;
        true
    }

    /// Due again from t = 0 (a new run).
    pub fn restart(&mut self) {
        self.next = 0;
    }
}

/// A per-leg group of series: its path under the leg, the series' labels, their unit
/// ("" for a pure number), the values, and where its colours start in the palette
/// (entities sharing a plot start at different places).
pub struct Channel {
    pub path: &'static str,
    pub labels: &'static [&'static str],
    pub unit: &'static str,
    pub values: fn(&LegObs) -> Vec<f64>,
    pub colour_from: usize,
}

impl Channel {
    /// The series' display names: each label with its unit.
    pub fn names(&self) -> Vec<String> {
        self.labels
            .iter()
            .map(|l| match self.unit {
                "" => l.to_string(),
                u => format!("{l} ({u})"),
            })
            .collect()
    }
}

pub const CHANNELS: [Channel; 11] = [
    Channel {
        path: "synergies",
        labels: &SYNERGIES,
        unit: "",
        values: |l| l.synergies.map(|on| if on { 1.0 } else { 0.0 }).to_vec(),
        colour_from: 0,
    },
    Channel {
        path: "phase",
        // The NPG in F (flexor module active: swing).
        labels: &["F"],
        unit: "",
        values: |l| vec![if l.phase == Phase::F { 1.0 } else { 0.0 }],
        colour_from: SYNERGIES.len(),
    },
    Channel {
        path: "muscles/activation",
        labels: &MUSCLES,
        unit: "",
        values: |l| l.muscles.map(|m| m.a).to_vec(),
        colour_from: 0,
    },
    Channel {
        path: "muscles/force",
        labels: &MUSCLES,
        unit: "N",
        values: |l| l.muscles.map(|m| m.f).to_vec(),
        colour_from: 0,
    },
    Channel {
        path: "muscles/length",
        labels: &MUSCLES,
        unit: "L/L0",
        values: |l| l.muscles.map(|m| m.x).to_vec(),
        colour_from: 0,
    },
    Channel {
        path: "muscles/velocity",
        labels: &MUSCLES,
        unit: "L0/s",
        values: |l| l.muscles.map(|m| m.v).to_vec(),
        colour_from: 0,
    },
    Channel {
        path: "joints/angle",
        labels: &JOINTS,
        unit: "deg",
        values: |l| l.joints.map(f64::to_degrees).to_vec(),
        colour_from: 0,
    },
    Channel {
        path: "joints/velocity",
        labels: &JOINTS,
        unit: "deg/s",
        values: |l| l.joint_velocities.map(f64::to_degrees).to_vec(),
        colour_from: 0,
    },
    Channel {
        // The joint stops' torque: zero while a joint is inside its limits.
        path: "joints/limit_torque",
        labels: &JOINTS,
        unit: "N m",
        values: |l| l.limit_torque.to_vec(),
        colour_from: 0,
    },
    Channel {
        // The ground is flat: x is tangential (positive forward), y normal.
        path: "ground_force",
        labels: &["tangential", "normal"],
        unit: "N",
        values: |l| l.ground_force.to_vec(),
        colour_from: 0,
    },
    Channel {
        path: "toe_height",
        labels: &["height"],
        unit: "m",
        values: |l| vec![l.points[3][1]],
        colour_from: 0,
    },
];

/// The module that groups a leg's neurons named without one (`LEG/psi`, `LEG/stim`,
/// `LEG/TI`: the controller's inputs).
const INPUTS: &str = "inputs";

/// Traced neurons of one leg and module (`inputs`, `mn`, `moss`, `npg`, `pfcm`): the group's
/// path (`left/npg`), the neurons' indices in the network and their names within the group.
pub struct NeuronGroup {
    pub path: String,
    pub indices: Vec<usize>,
    pub series: Vec<String>,
}

/// The neuron groups of `names` (every neuron, or the NPG's only), sorted by path: one
/// order for the recording's entities and the trace table's columns.
pub fn neuron_groups(names: &[String], all: bool) -> Vec<NeuronGroup> {
    let mut groups: Vec<NeuronGroup> = Vec::new();
    for (i, n) in names.iter().enumerate() {
        let mut parts = n.splitn(3, '/');
        let (path, series) = match (parts.next(), parts.next(), parts.next()) {
            (Some(leg), Some(module), Some(rest)) => (format!("{leg}/{module}"), rest),
            (Some(leg), Some(name), None) => (format!("{leg}/{INPUTS}"), name),
            _ => continue,
        };
        if !all && !path.ends_with("/npg") {
            continue;
        }
        match groups.iter_mut().find(|g| g.path == path) {
            Some(g) => {
                g.indices.push(i);
                g.series.push(series.to_string());
            }
            None => groups.push(NeuronGroup {
                path,
                indices: vec![i],
                series: vec![series.to_string()],
            }),
        }
    }
    groups.sort_by(|a, b| a.path.cmp(&b.path));
    groups
}

/// A neuron's name from its group's path and its name there: the inverse of
/// [`neuron_groups`].
pub fn neuron_name(path: &str, series: &str) -> String {
    match path.strip_suffix(&format!("/{INPUTS}")) {
        Some(leg) => format!("{leg}/{series}"),
        None => format!("{path}/{series}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn neuron_groups_hold_every_neuron_once_and_name_it_back() {
        let sim = felis_sim::Simulation::new(felis_sim::ParamSet::named("spec").unwrap()).unwrap();
        let names = sim.neuron_names();
        let groups = neuron_groups(names, true);
        let mut seen: Vec<usize> = groups.iter().flat_map(|g| g.indices.clone()).collect();
        seen.sort();
        assert_eq!(seen, (0..names.len()).collect::<Vec<_>>());
        for g in &groups {
            for (&i, s) in g.indices.iter().zip(&g.series) {
                assert_eq!(neuron_name(&g.path, s), names[i]);
            }
        }
        assert!(groups.iter().any(|g| g.path == "left/inputs"));
        let npg = neuron_groups(names, false);
        assert_eq!(
            npg.iter().map(|g| g.path.as_str()).collect::<Vec<_>>(),
            ["left/npg", "right/npg"]
        );
    }
}

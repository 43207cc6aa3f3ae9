//! The observed time series of a leg, one vocabulary for every output: the Rerun traces
//! (`rerun_log`) and the trace tables (`felis run --trace`, `table`).

use felis_sim::{sim::LegObs, Phase, JOINTS, MUSCLES, SYNERGIES};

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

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

//! Whether the NPG's sensors mean what they say (issue 29): for each sensory neuron of
//! Table 3, how much of its module's phase it is silent, and what it reports when the
//! module hands over. A PEP sensor that never falls silent in stance has become a constant
//! drive, and the phase switch a timer.

use crate::controller::Phase;
use serde::Serialize;

/// The NPG's sensory neurons (Table 3): name, module, what it senses.
pub const NPG_SENSORS: [(&str, Phase, &str); 4] = [
    (
        "E/PF",
        Phase::E,
        "PEP: x_IP, the hip extended, promotes stance -> swing",
    ),
    (
        "E/NF",
        Phase::E,
        "load: f_Sol, holds stance while the leg carries weight",
    ),
    ("F/PF", Phase::F, "x_AB, promotes swing -> stance"),
    (
        "F/NF",
        Phase::F,
        "AEP: x_AB, holds swing until AB is stretched",
    ),
];

/// A sensory neuron counts as silent below this output (Eq. 7 output, 0..1).
pub const SILENT_BELOW: f64 = 0.5;

/// Running sums, both legs pooled.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct SensorSums {
    /// Per sensor: time in its module's phase, and silent within it (s).
    in_phase: [f64; 4],
    silent: [f64; 4],
    /// Per module: how often its phase ended (a switch away from it); per sensor: how many
    /// of those found it active, and the sum of its outputs there.
    ends_by: [usize; 2],
    active_at_end: [usize; 4],
    output_at_end: [f64; 4],
}

/// One sensor's report.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SensorReport {
    pub module: Phase,
    pub senses: &'static str,
    /// Share of its module's phase with the output below [`SILENT_BELOW`] (null without
    /// time in the phase).
    pub silent_share: Option<f64>,
    /// At the switches that end its module's phase: how many, the share with the sensor
    /// active (output at least [`SILENT_BELOW`]), and its mean output (null without one).
    pub switches: usize,
    pub active_at_switch_share: Option<f64>,
    pub mean_at_switch: Option<f64>,
}

impl SensorSums {
    /// One leg over one step: its phase and its sensors' outputs in [`NPG_SENSORS`] order.
    pub fn add(&mut self, dt: f64, phase: Phase, out: &[f64; 4]) {
        for (i, (_, module, _)) in NPG_SENSORS.iter().enumerate() {
            if *module == phase {
                self.in_phase[i] += dt;
                if out[i] < SILENT_BELOW {
                    self.silent[i] += dt;
                }
            }
        }
    }

    /// A leg's NPG left `from`, its sensors reading `out` (the step's outputs).
    pub fn add_switch(&mut self, from: Phase, out: &[f64; 4]) {
        self.ends_by[from as usize] += 1;
        for (i, (_, module, _)) in NPG_SENSORS.iter().enumerate() {
            if *module == from {
                self.output_at_end[i] += out[i];
                self.active_at_end[i] += usize::from(out[i] >= SILENT_BELOW);
            }
        }
    }

    pub fn report(&self) -> std::collections::BTreeMap<&'static str, SensorReport> {
        NPG_SENSORS
            .iter()
            .enumerate()
            .map(|(i, (name, module, senses))| {
                let n = self.ends_by[*module as usize];
                let per_switch = |x: f64| (n > 0).then(|| x / n as f64);
                (
                    *name,
                    SensorReport {
                        module: *module,
                        senses,
                        silent_share: (self.in_phase[i] > 0.0)
                            .then(|| self.silent[i] / self.in_phase[i]),
                        switches: n,
                        active_at_switch_share: per_switch(self.active_at_end[i] as f64),
                        mean_at_switch: per_switch(self.output_at_end[i]),
                    },
                )
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_by_hand() {
        let mut s = SensorSums::default();
        assert_eq!(s.report()["E/PF"].silent_share, None);
        // Stance: PF of E silent for 3 of 4 steps, then active at the switch to F.
        for out in [0.0, 0.2, 0.4, 0.9] {
            s.add(0.1, Phase::E, &[out, 1.0, 0.0, 0.0]);
        }
        s.add_switch(Phase::E, &[0.9, 0.3, 0.0, 0.0]);
        // Swing: F's sensors; E's sensors are not counted.
        s.add(0.1, Phase::F, &[0.0, 0.0, 0.6, 0.1]);
        s.add_switch(Phase::F, &[0.0, 0.0, 0.7, 0.2]);
        let r = s.report();
        assert!((r["E/PF"].silent_share.unwrap() - 0.75).abs() < 1e-12);
        assert_eq!(r["E/NF"].silent_share, Some(0.0));
        assert_eq!(r["F/NF"].silent_share, Some(1.0));
        assert_eq!(r["F/PF"].silent_share, Some(0.0));
        assert_eq!(r["E/PF"].switches, 1);
        assert_eq!(r["E/PF"].active_at_switch_share, Some(1.0));
        assert_eq!(r["E/NF"].active_at_switch_share, Some(0.0));
        assert_eq!(r["F/NF"].mean_at_switch, Some(0.2));
        assert_eq!(r["F/PF"].active_at_switch_share, Some(1.0));
    }
}

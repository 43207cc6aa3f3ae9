//! How the body carries the gait, measured in every run: whether the stance leg stands on
//! its muscles or on its joint stops, how hard the muscles work against their strength,
//! over which lengths their fibres work, how far each joint swings, how often a motor
//! neuron sits at its clip, and what the NPG's hip sensors read when it switches phase.

use crate::controller::Phase;
use crate::npg_sensors::{SensorReport, SensorSums};
use crate::{JOINTS, MUSCLES};
use serde::Serialize;
use std::collections::BTreeMap;

/// Running sums over a window of a run, both legs pooled.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Mechanics {
    /// Since when (s).
    pub from: f64,
    duration: f64,
    /// Per joint: integral of |joint-limit torque| and of |net muscle torque| (N m s).
    limit_impulse: [f64; 3],
    muscle_impulse: [f64; 3],
    /// Per joint: the smallest and largest angle seen (rad; None before the first step).
    angle: [Option<(f64, f64)>; 3],
    /// Per muscle: the largest force / fmax seen.
    peak_force: [f64; 7],
    /// Per muscle: time (s) with the activation at the clip (summed over both legs).
    at_clip: [f64; 7],
    /// Per muscle: the shortest and longest normalised fibre length x seen (None before
    /// the first step of the window).
    length: [Option<(f64, f64)>; 7],
    /// Per muscle: time (s) with the fibre outside `range` (both legs summed).
    outside: [f64; 7],
    /// The fibres' operating range (optimal lengths, `bounds.json` `operating_length`).
    range: (f64, f64),
    /// Per phase switched to (E, F).
    switches: [SwitchSums; 2],
    /// The NPG's sensors over the window.
    sensors: SensorSums,
}

/// Sums over one phase's switches.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct SwitchSums {
    x_ip: f64,
    x_ab: f64,
    count: usize,
    sole_support: usize,
}

/// What the NPG's hip sensors (Table 3: PF of E on x_IP, PF and NF of F on x_AB) read at
/// its switches to one phase, as means over the window's switches of both legs.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SwitchSensors {
    pub switches: usize,
    /// Mean x_IP and x_AB at the switch (optimal lengths); null without a switch.
    pub ip_length: Option<f64>,
    pub ab_length: Option<f64>,
    /// Switches made while the other foot was off the ground. For the switch to F: stances
    /// that ended while the leg still carried the body alone, where musculoskeletal.md s3
    /// has Sol's force (NF of E) fall below its threshold only as the leg unloads.
    pub sole_support: usize,
}

/// What one leg feeds the sums in one step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegSample {
    /// Joint angles (rad, extension positive).
    pub q: [f64; 3],
    /// Joint-limit and net muscle torque per joint (N m).
    pub limit: [f64; 3],
    pub muscle: [f64; 3],
    /// Per muscle: force / fmax, normalised fibre length x, activation at the clip.
    pub force: [f64; 7],
    pub length: [f64; 7],
    pub clipped: [bool; 7],
}

/// One joint's share of the torque carried by its limit, and its range of motion.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct JointMechanics {
    /// |limit torque| impulse / |muscle torque| impulse over the window.
    pub limit_share: f64,
    pub limit_impulse_n_m_s: f64,
    pub muscle_impulse_n_m_s: f64,
    /// The smallest and largest angle over the window (deg, the paper's convention:
    /// extension positive; both legs pooled), and their difference, the range of motion
    /// (null for an empty window). In steady walking the range is the cycle's.
    pub min_deg: Option<f64>,
    pub max_deg: Option<f64>,
    pub range_deg: Option<f64>,
}

/// One muscle's load.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MuscleMechanics {
    pub peak_force_over_fmax: f64,
    /// Share of the window's time (per leg) with the activation at the clip.
    pub at_clip_share: f64,
    /// The shortest and longest fibre length over the window, as a fraction of the
    /// optimal length (x of Eq. 1); null for an empty window.
    pub min_length: Option<f64>,
    pub max_length: Option<f64>,
    /// Share of the window's time (per leg) with the fibre outside the operating range
    /// (`bounds.json` `operating_length`).
    pub outside_range_share: f64,
}

/// What `felis run --json` reports as `mechanics`.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MechanicsReport {
    pub from_s: f64,
    pub duration_s: f64,
    pub joints: BTreeMap<&'static str, JointMechanics>,
    pub muscles: BTreeMap<&'static str, MuscleMechanics>,
    /// The largest joint-limit share, and the largest force / fmax, of all.
    pub worst_limit_share: f64,
    pub worst_force_over_fmax: f64,
    /// The shortest and longest fibre length of all muscles (fraction of optimal length).
    pub min_length: Option<f64>,
    pub max_length: Option<f64>,
    /// The hip sensors at the NPG's switches to E (swing ends) and to F (stance ends).
    pub switch_to_e: SwitchSensors,
    pub switch_to_f: SwitchSensors,
    /// Each NPG sensory neuron: the share of its phase it is silent, its state at the
    /// switches that end the phase (`npg_sensors`).
    pub npg_sensors: BTreeMap<&'static str, SensorReport>,
}

impl Mechanics {
    /// Start a new window at `t`.
    pub fn start(t: f64) -> Self {
        let op = crate::bounds::operating_length();
        Self {
            from: t,
            range: (op.lo, op.hi),
            ..Default::default()
        }
    }

    /// One leg over one step of `dt`.
    pub fn add_leg(&mut self, dt: f64, leg: &LegSample) {
        for j in 0..3 {
            self.limit_impulse[j] += leg.limit[j].abs() * dt;
            self.muscle_impulse[j] += leg.muscle[j].abs() * dt;
            widen(&mut self.angle[j], leg.q[j]);
        }
        for m in 0..7 {
            self.peak_force[m] = self.peak_force[m].max(leg.force[m]);
            widen(&mut self.length[m], leg.length[m]);
            if !(self.range.0..=self.range.1).contains(&leg.length[m]) {
                self.outside[m] += dt;
            }
            if leg.clipped[m] {
                self.at_clip[m] += dt;
            }
        }
    }

    /// A leg's NPG switched to `to`, with x_IP and x_AB (normalised lengths) at the switch
    /// and whether the other leg's foot was on the ground.
    pub fn add_switch(&mut self, to: Phase, x_ip: f64, x_ab: f64, other_down: bool) {
        let s = &mut self.switches[to as usize];
        s.x_ip += x_ip;
        s.x_ab += x_ab;
        s.count += 1;
        s.sole_support += usize::from(!other_down);
    }

    /// One leg's NPG phase and sensory neurons after a step (see [`SensorSums::add`]).
    pub fn add_sensors(&mut self, dt: f64, phase: Phase, out: &[f64; 4]) {
        self.sensors.add(dt, phase, out);
    }

    /// A leg's NPG left phase `from` with its sensors at `out`.
    pub fn add_sensor_switch(&mut self, from: Phase, out: &[f64; 4]) {
        self.sensors.add_switch(from, out);
    }

    /// The step is over (time accounting, once per step for both legs).
    pub fn add_time(&mut self, dt: f64) {
        self.duration += dt;
    }

    pub fn report(&self) -> MechanicsReport {
        let joints: BTreeMap<_, _> = JOINTS
            .iter()
            .enumerate()
            .map(|(j, name)| {
                let (l, m) = (self.limit_impulse[j], self.muscle_impulse[j]);
                let share = if m > 0.0 {
                    l / m
                } else if l > 0.0 {
                    f64::INFINITY
                } else {
                    0.0
                };
                (
                    *name,
                    JointMechanics {
                        limit_share: share,
                        limit_impulse_n_m_s: l,
                        muscle_impulse_n_m_s: m,
                        min_deg: self.angle[j].map(|a| a.0.to_degrees()),
                        max_deg: self.angle[j].map(|a| a.1.to_degrees()),
                        range_deg: self.angle[j].map(|a| (a.1 - a.0).to_degrees()),
                    },
                )
            })
            .collect();
        let muscles: BTreeMap<_, _> = MUSCLES
            .iter()
            .enumerate()
            .map(|(i, name)| {
                let per_leg = 2.0 * self.duration;
                let share = |t: f64| if per_leg > 0.0 { t / per_leg } else { 0.0 };
                (
                    *name,
                    MuscleMechanics {
                        peak_force_over_fmax: self.peak_force[i],
                        at_clip_share: share(self.at_clip[i]),
                        min_length: self.length[i].map(|l| l.0),
                        max_length: self.length[i].map(|l| l.1),
                        outside_range_share: share(self.outside[i]),
                    },
                )
            })
            .collect();
        let switch = |to: Phase| {
            let s = self.switches[to as usize];
            let mean = |sum: f64| (s.count > 0).then(|| sum / s.count as f64);
            SwitchSensors {
                switches: s.count,
                ip_length: mean(s.x_ip),
                ab_length: mean(s.x_ab),
                sole_support: s.sole_support,
            }
        };
        let mut r = MechanicsReport {
            from_s: self.from,
            duration_s: self.duration,
            worst_limit_share: joints.values().map(|j| j.limit_share).fold(0.0, f64::max),
            worst_force_over_fmax: self.peak_force.iter().copied().fold(0.0, f64::max),
            min_length: None,
            max_length: None,
            switch_to_e: switch(Phase::E),
            switch_to_f: switch(Phase::F),
            npg_sensors: self.sensors.report(),
            joints,
            muscles,
        };
        r.min_length = r.extreme_fibre(Fibre::Shortest).map(|f| f.1);
        r.max_length = r.extreme_fibre(Fibre::Longest).map(|f| f.1);
        r
    }
}

/// Widen a (smallest, largest) pair to hold `x`.
fn widen(range: &mut Option<(f64, f64)>, x: f64) {
    *range = Some(range.map_or((x, x), |(lo, hi)| (lo.min(x), hi.max(x))));
}

/// Which end of the fibres' lengths.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fibre {
    Shortest,
    Longest,
}

impl Fibre {
    /// Whether length `b` lies further towards this end than `a`.
    pub fn beyond(self, b: f64, a: f64) -> bool {
        match self {
            Fibre::Shortest => b < a,
            Fibre::Longest => b > a,
        }
    }
}

impl MechanicsReport {
    /// The muscle with the shortest or the longest fibre of the window, and that length
    /// (optimal lengths); None for an empty window.
    pub fn extreme_fibre(&self, end: Fibre) -> Option<(&'static str, f64)> {
        self.muscles
            .iter()
            .filter_map(|(name, m)| {
                let x = match end {
                    Fibre::Shortest => m.min_length,
                    Fibre::Longest => m.max_length,
                };
                Some((*name, x?))
            })
            .reduce(|a, b| if end.beyond(b.1, a.1) { b } else { a })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shares_and_peaks_by_hand() {
        let mut m = Mechanics::start(1.0);
        let f = [0.5, 0.2, 0.0, 1.2, 0.0, 0.0, 0.0];
        let clip = [false, false, false, true, false, false, false];
        assert_eq!(m.report().min_length, None);
        assert_eq!(m.report().joints["hip"].range_deg, None);
        assert_eq!(m.report().switch_to_f.ip_length, None);
        m.add_switch(Phase::F, 1.0, 0.5, true);
        m.add_switch(Phase::F, 0.8, 0.7, false);
        m.add_switch(Phase::E, 0.6, 0.9, true);
        let x = [1.0, 0.9, 1.1, 0.8, 1.0, 1.0, 1.0];
        m.add_leg(
            0.1,
            &LegSample {
                q: [1.0, 1.5, 2.0],
                limit: [0.0, -1.0, 0.0],
                muscle: [2.0, 4.0, 1.0],
                force: f,
                length: x,
                clipped: clip,
            },
        );
        m.add_leg(
            0.1,
            &LegSample {
                q: [1.5, 1.5, 1.0],
                limit: [0.0, 0.0, 0.5],
                muscle: [-2.0, 4.0, -1.0],
                force: [0.1; 7],
                length: [1.2; 7],
                clipped: [false; 7],
            },
        );
        m.add_time(0.1);
        let r = m.report();
        assert_eq!(r.muscles["VL"].min_length, Some(0.8));
        assert_eq!(r.muscles["VL"].max_length, Some(1.2));
        assert_eq!((r.min_length, r.max_length), (Some(0.8), Some(1.2)));
        assert_eq!(r.extreme_fibre(Fibre::Shortest), Some(("VL", 0.8)));
        assert_eq!(r.extreme_fibre(Fibre::Longest).map(|f| f.1), Some(1.2));
        assert!((r.joints["knee"].limit_share - 0.125).abs() < 1e-12);
        assert!((r.joints["ankle"].limit_share - 0.25).abs() < 1e-12);
        assert_eq!(r.joints["hip"].limit_share, 0.0);
        // Angles pooled over both legs, in degrees.
        assert_eq!(r.joints["hip"].min_deg, Some(1f64.to_degrees()));
        assert_eq!(r.joints["hip"].max_deg, Some(1.5f64.to_degrees()));
        assert!((r.joints["hip"].range_deg.unwrap() - 0.5f64.to_degrees()).abs() < 1e-12);
        assert_eq!(r.joints["knee"].range_deg, Some(0.0));
        assert!((r.joints["ankle"].range_deg.unwrap() - 1f64.to_degrees()).abs() < 1e-12);
        assert_eq!(r.worst_limit_share, 0.25);
        assert_eq!(r.worst_force_over_fmax, 1.2);
        assert_eq!(r.switch_to_f.switches, 2);
        assert_eq!(
            (r.switch_to_f.sole_support, r.switch_to_e.sole_support),
            (1, 0)
        );
        assert!((r.switch_to_f.ip_length.unwrap() - 0.9).abs() < 1e-12);
        assert!((r.switch_to_f.ab_length.unwrap() - 0.6).abs() < 1e-12);
        assert_eq!(
            (r.switch_to_e.ip_length, r.switch_to_e.ab_length),
            (Some(0.6), Some(0.9))
        );
        // VL at the clip in one leg of two for the whole window.
        assert!((r.muscles["VL"].at_clip_share - 0.5).abs() < 1e-12);
        // Fibres at 1.2 and 0.8 are inside the operating range; none went outside.
        assert_eq!(r.muscles["VL"].outside_range_share, 0.0);
        m.add_leg(
            0.1,
            &LegSample {
                length: [0.3, 1.0, 1.6, 1.0, 1.0, 1.0, 1.0],
                ..Default::default()
            },
        );
        m.add_time(0.1);
        let r = m.report();
        // One leg-step of 0.1 s outside, over 2 legs x 0.2 s.
        assert!((r.muscles["IP"].outside_range_share - 0.25).abs() < 1e-12);
        assert!((r.muscles["PB"].outside_range_share - 0.25).abs() < 1e-12);
        assert_eq!(r.muscles["AB"].outside_range_share, 0.0);
    }
}

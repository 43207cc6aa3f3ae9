//! Headless experiment protocols: a Psi schedule, the evoked first step, a warm-up, and the
//! gait report they produce. Pure: wall-clock figures are added by the caller.

use crate::gait::LegSummary;
use crate::params::{ParamError, ParamSet};
use crate::sim::{Leg, Simulation, Status};
use serde::Serialize;

/// When the first step is evoked by default (s). Our choice: early, before the stance
/// synergy has pushed both legs towards their PEP (evoked at 0.1 s, the start fails at
/// Psi 0.40 with the tuned set; at 0.02-0.05 s it starts at every Psi tested).
pub const DEFAULT_FIRST_STEP_AT: f64 = 0.05;

#[derive(Debug, Clone, PartialEq)]
pub struct Protocol {
    /// (time s, Psi) breakpoints, sorted by time; Psi is constant between them.
    pub psi_schedule: Vec<(f64, f64)>,
    /// Each change of Psi after t = 0 ramps linearly over this time (s); 0: steps.
    pub psi_ramp_s: f64,
    pub duration_s: f64,
    pub warmup_s: f64,
    pub first_leg: Leg,
    pub first_step_at_s: f64,
}

impl Protocol {
    pub fn constant(psi: f64, duration_s: f64) -> Self {
        Self {
            psi_schedule: vec![(0.0, psi)],
            psi_ramp_s: 0.0,
            duration_s,
            warmup_s: 5.0,
            first_leg: Leg::Left,
            first_step_at_s: DEFAULT_FIRST_STEP_AT,
        }
    }

    /// Parse `"0:0.1,10:0.4,20:0.1"`.
    pub fn parse_schedule(s: &str) -> Result<Vec<(f64, f64)>, String> {
        let mut out: Vec<(f64, f64)> = Vec::new();
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (t, psi) = part
                .split_once(':')
                .ok_or_else(|| format!("`{part}`: expected TIME:PSI"))?;
            let t: f64 = t
                .trim()
                .parse()
                .map_err(|_| format!("`{part}`: bad time"))?;
            let psi: f64 = psi
                .trim()
                .parse()
                .map_err(|_| format!("`{part}`: bad Psi"))?;
            if !(t.is_finite() && t >= 0.0) {
                return Err(format!("`{part}`: time must be >= 0"));
            }
            if !(0.0..=1.0).contains(&psi) {
                return Err(format!("`{part}`: Psi must be in [0, 1]"));
            }
            if out.last().is_some_and(|&(t0, _)| t <= t0) {
                return Err(format!("`{part}`: times must increase"));
            }
            out.push((t, psi));
        }
        match out.first() {
            None => Err("empty schedule".into()),
            Some(&(t0, _)) if t0 != 0.0 => Err("the schedule must start at time 0".into()),
            _ => Ok(out),
        }
    }

    /// Constant-Psi segments: (start, end, Psi).
    pub fn segments(&self) -> Vec<(f64, f64, f64)> {
        let mut v = Vec::new();
        for (i, &(t0, psi)) in self.psi_schedule.iter().enumerate() {
            let t1 = self
                .psi_schedule
                .get(i + 1)
                .map_or(self.duration_s, |n| n.0.min(self.duration_s));
            if t0 < t1 {
                v.push((t0, t1, psi));
            }
        }
        v
    }
}

/// Gait figures over one window of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Figures {
    pub speed_m_s: f64,
    pub phase_lag: Option<f64>,
    pub legs: Legs<LegSummary>,
}

/// One value per leg.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Legs<T> {
    pub left: T,
    pub right: T,
}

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
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segments: Option<Vec<Segment>>,
}

/// Figures over [t0, t1] of a run.
pub fn figures(sim: &Simulation, t0: f64, t1: f64) -> Figures {
    let g = sim.gait();
    Figures {
        speed_m_s: g.speed(t0, t1),
        phase_lag: g.phase_lag(t0, t1),
        legs: Legs {
            left: g.summary(0, t0, t1),
            right: g.summary(1, t0, t1),
        },
    }
}

/// Run a protocol to its end (or a fall). `on_step` sees the simulation and the step's
/// events after every step (for progress, logging or traces).
pub fn run(
    params: ParamSet,
    dt: Option<f64>,
    protocol: &Protocol,
    mut on_step: impl FnMut(&Simulation, &[crate::Event]),
) -> Result<(Simulation, Report), ParamError> {
    let name = params.name.clone();
    let mut sim = match dt {
        Some(dt) => Simulation::with_dt(params, dt)?,
        None => Simulation::new(params)?,
    };
    let mut next = 0;
    let mut evoked = false;
    let dt = sim.dt();
    while sim.time() < protocol.duration_s - 0.5 * dt && !sim.fallen() {
        while next < protocol.psi_schedule.len()
            && protocol.psi_schedule[next].0 <= sim.time() + 0.5 * dt
        {
            // Values were validated by parse_schedule; an invalid one is ignored.
            let (t, psi) = protocol.psi_schedule[next];
            let _ = if t > 0.0 && protocol.psi_ramp_s > 0.0 {
                sim.ramp_psi(psi, protocol.psi_ramp_s)
            } else {
                sim.set_psi(psi)
            };
            next += 1;
        }
        if !evoked && sim.time() + 0.5 * dt >= protocol.first_step_at_s {
            sim.first_step(protocol.first_leg);
            evoked = true;
        }
        let events = sim.step().to_vec();
        on_step(&sim, &events);
    }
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
    let report = Report {
        psi: protocol.psi_schedule[0].1,
        duration_s: protocol.duration_s,
        dt_s: dt,
        params: name,
        fallen,
        fall_time_s,
        fall_reason,
        steps_simulated: sim.step_count(),
        figures: figures(&sim, protocol.warmup_s.min(end), end),
        segments,
    };
    Ok((sim, report))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_parses_and_rejects() {
        assert_eq!(
            Protocol::parse_schedule("0:0.1, 10:0.4,20:0.1").unwrap(),
            vec![(0.0, 0.1), (10.0, 0.4), (20.0, 0.1)]
        );
        assert!(Protocol::parse_schedule("5:0.1").is_err());
        assert!(Protocol::parse_schedule("0:0.1,0:0.2").is_err());
        assert!(Protocol::parse_schedule("0:1.5").is_err());
        assert!(Protocol::parse_schedule("0:x").is_err());
        assert!(Protocol::parse_schedule("").is_err());
    }

    #[test]
    fn segments_cover_the_run() {
        let p = Protocol {
            psi_schedule: vec![(0.0, 0.1), (10.0, 0.4), (20.0, 0.1)],
            ..Protocol::constant(0.1, 30.0)
        };
        assert_eq!(
            p.segments(),
            vec![(0.0, 10.0, 0.1), (10.0, 20.0, 0.4), (20.0, 30.0, 0.1)]
        );
    }
}

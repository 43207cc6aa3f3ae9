//! Robustness of the gait: pushes on the pelvis at phases of the step cycle, and abrupt
//! Psi steps. Each case is an independent, deterministic run from t = 0, so cases can run
//! in parallel in any order and give the same outcome.

use crate::experiment::{self, Protocol, TimedPush};
use crate::params::{ParamError, ParamSet};
use crate::sim::{FallReason, Push};
use serde::Serialize;

/// How long after a push the legs have to be back in alternation (s), and over how long a
/// window the lag is then measured (s).
pub const RECOVER_S: f64 = 3.0;
/// The most phases of one cycle a scan (pushes or Psi steps) spreads its cases over.
pub const MAX_PHASES: usize = 24;
pub const LAG_WINDOW_S: f64 = 2.0;
pub use crate::study::LAG_TOLERANCE;

/// One push case.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PushCase {
    pub psi: f64,
    /// Fraction of the left leg's cycle (from its touch-down) at which the push comes.
    pub phase: f64,
    /// Horizontal impulse on the pelvis (N s; + forward).
    pub impulse: f64,
}

/// What became of a case.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Back to alternation within [`RECOVER_S`].
    Recovered,
    /// Stepping, but not in alternation (for example in phase).
    LostAlternation,
    Stalled,
    Fell,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PushResult {
    #[serde(flatten)]
    pub case: PushCase,
    pub t_push_s: f64,
    pub outcome: Outcome,
    pub phase_lag: Option<f64>,
}

/// The settled gait's cycle at a Psi: (a left touch-down time after `settle_s`, period).
pub fn cycle(
    params: &ParamSet,
    dt: Option<f64>,
    psi: f64,
    settle_s: f64,
) -> Result<Option<(f64, f64)>, ParamError> {
    let (sim, r) = experiment::run(
        params.clone(),
        dt,
        &Protocol::constant(psi, settle_s + 2.0),
        |_, _| {},
    )?;
    if r.fallen {
        return Ok(None);
    }
    let steps = sim.gait().steps(0);
    let step = steps.iter().find(|s| s.t_start >= settle_s);
    Ok(step.map(|s| (s.t_start, s.figures.period_s)))
}

fn outcome_of(fall: Option<FallReason>, lag: Option<f64>) -> Outcome {
    match fall {
        Some(FallReason::Stalled) => Outcome::Stalled,
        Some(_) => Outcome::Fell,
        None if crate::study::alternating(lag) => Outcome::Recovered,
        None => Outcome::LostAlternation,
    }
}

/// One push case: walk at `psi`, push at `t_push`, then judge the lag over
/// [t_push + RECOVER_S, + LAG_WINDOW_S].
pub fn push(
    params: &ParamSet,
    dt: Option<f64>,
    case: PushCase,
    t_push: f64,
) -> Result<PushResult, ParamError> {
    let t1 = t_push + RECOVER_S + LAG_WINDOW_S;
    let protocol = Protocol {
        perturbations: vec![TimedPush {
            t_s: t_push,
            body: "pelvis".into(),
            push: Push::Impulse {
                impulse: [case.impulse, 0.0],
            },
        }],
        ..Protocol::constant(case.psi, t1)
    };
    let (sim, r) = experiment::run(params.clone(), dt, &protocol, |_, _| {})?;
    let lag = sim.gait().phase_lag(t_push + RECOVER_S, t1);
    Ok(PushResult {
        case,
        t_push_s: t_push,
        outcome: outcome_of(r.fall_reason, lag),
        phase_lag: lag,
    })
}

/// The cases of a scan: `phases` evenly spread over one cycle, each impulse in both
/// directions, at each Psi.
pub fn push_cases(psis: &[f64], phases: usize, impulses: &[f64]) -> Vec<PushCase> {
    let mut v = Vec::new();
    for &psi in psis {
        for k in 0..phases {
            for &j in impulses {
                for sign in [1.0, -1.0] {
                    v.push(PushCase {
                        psi,
                        phase: k as f64 / phases as f64,
                        impulse: sign * j,
                    });
                }
            }
        }
    }
    v
}

/// One abrupt Psi step: walk at `from` until `t_step`, then `to` (no ramp) to `t_step +
/// hold`. The lag is judged over the last half of each segment.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PsiStepResult {
    pub from: f64,
    pub to: f64,
    /// When the step came (s).
    pub t_step_s: f64,
    pub outcome: Outcome,
    /// Lag over the last half of the segment before and after the step.
    pub lag_before: Option<f64>,
    pub lag_after: Option<f64>,
    pub speed_before_m_s: f64,
    pub speed_after_m_s: f64,
}

pub fn psi_step(
    params: &ParamSet,
    dt: Option<f64>,
    from: f64,
    to: f64,
    t_step: f64,
    hold: f64,
) -> Result<PsiStepResult, ParamError> {
    let end = t_step + hold;
    let protocol = Protocol {
        psi_schedule: vec![(0.0, from), (t_step, to)],
        ..Protocol::constant(from, end)
    };
    let (sim, r) = experiment::run(params.clone(), dt, &protocol, |_, _| {})?;
    let g = sim.gait();
    let before = (0.5 * t_step, t_step);
    let after = (t_step + 0.5 * hold, end);
    let (lag_before, lag_after) = (
        g.phase_lag(before.0, before.1),
        g.phase_lag(after.0, after.1),
    );
    let alternating = crate::study::alternating;
    let outcome = match outcome_of(r.fall_reason, lag_after) {
        Outcome::Recovered if !alternating(lag_before) => Outcome::LostAlternation,
        o => o,
    };
    Ok(PsiStepResult {
        from,
        to,
        t_step_s: t_step,
        outcome,
        lag_before,
        lag_after,
        speed_before_m_s: g.speed(before.0, before.1),
        speed_after_m_s: g.speed(after.0, after.1),
    })
}

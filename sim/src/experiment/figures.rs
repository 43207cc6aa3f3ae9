//! Gait figures over a window of a run, per leg ([`Legs`]), and how far one run's
//! figures are from a reference run's ([`Deviation`]).

use crate::gait::{LegSummary, StepFigures};
use crate::sim::Simulation;
use serde::Serialize;

/// Gait figures over one window of a run. A window in which neither leg completed a step
/// has no gait: its speed is null in JSON, as are the legs' means ([`LegSummary`]).
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq)]
pub struct Figures {
    /// The support's mean speed over the window (m/s); null without steps.
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub speed_m_s: f64,
    pub phase_lag: Option<f64>,
    pub legs: Legs<LegSummary>,
}

impl Serialize for Figures {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Json<'a> {
            speed_m_s: Option<f64>,
            phase_lag: Option<f64>,
            legs: &'a Legs<LegSummary>,
        }
        Json {
            speed_m_s: self.stepped().then_some(self.speed_m_s),
            phase_lag: self.phase_lag,
            legs: &self.legs,
        }
        .serialize(s)
    }
}

/// How far one run's gait figures are from a reference run's: each a fraction. Speed,
/// stance, swing, period and duty relative to the reference value; AEP and PEP relative
/// to the reference step length (AEP - PEP), since either may sit near zero; the phase
/// lag as the circular distance in cycles. Per leg, the worse leg counts.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Deviation {
    pub speed: f64,
    pub stance: f64,
    pub swing: f64,
    pub period: f64,
    pub duty: f64,
    pub aep: f64,
    pub pep: f64,
    pub phase_lag: f64,
}

impl Deviation {
    /// The largest of the figures' deviations, and its name.
    pub fn worst(&self) -> (&'static str, f64) {
        [
            ("speed", self.speed),
            ("stance", self.stance),
            ("swing", self.swing),
            ("period", self.period),
            ("duty", self.duty),
            ("aep", self.aep),
            ("pep", self.pep),
            ("phase_lag", self.phase_lag),
        ]
        .into_iter()
        .fold(("speed", f64::NEG_INFINITY), |w, d| {
            if d.1.is_nan() || d.1 > w.1 {
                d
            } else {
                w
            }
        })
    }
}

impl Figures {
    /// Whether either leg completed a step in the window: a gait to measure.
    pub fn stepped(&self) -> bool {
        self.legs.left.steps > 0 || self.legs.right.steps > 0
    }

    /// A step figure averaged over the two legs. A leg without steps has all-zero means
    /// (`LegSummary::default`) and counts as 0 here: see [`Self::stepped_mean_of_legs`].
    pub fn mean_of_legs(&self, f: impl Fn(&StepFigures) -> f64) -> f64 {
        0.5 * (f(&self.legs.left.mean) + f(&self.legs.right.mean))
    }

    /// The same mean, or None when a leg made no steps or the figure is missing (NaN:
    /// no step had it, as a lift-off after no switch to F).
    pub fn stepped_mean_of_legs(&self, f: impl Fn(&StepFigures) -> f64) -> Option<f64> {
        let v = self.mean_of_legs(f);
        (self.legs.left.steps > 0 && self.legs.right.steps > 0 && v.is_finite()).then_some(v)
    }

    /// The step-to-step SD of a figure over both legs: the legs' spreads pooled, each
    /// about its own mean (the SD that goes with [`Self::mean_of_legs`]), each weighted by
    /// its steps - 1 (for the lift-off delay, which a step may lack, an approximation).
    /// None while a leg has no spread for it (fewer than two steps with a value).
    pub fn pooled_sd(&self, f: impl Fn(&StepFigures) -> f64) -> Option<f64> {
        let (mut num, mut dof) = (0.0, 0.0);
        for leg in [&self.legs.left, &self.legs.right] {
            let sd = f(leg.sd.as_ref()?);
            if !sd.is_finite() {
                return None;
            }
            let k = (leg.steps - 1) as f64;
            num += k * sd * sd;
            dof += k;
        }
        Some((num / dof).sqrt())
    }

    /// This run's deviation from a reference run (see [`Deviation`]). A figure missing on
    /// either side (no steps, no lag) is infinitely far.
    pub fn deviation(&self, reference: &Figures) -> Deviation {
        let rel = |a: f64, b: f64| {
            if b != 0.0 {
                ((a - b) / b).abs()
            } else {
                f64::INFINITY
            }
        };
        let legs = [
            (&self.legs.left, &reference.legs.left),
            (&self.legs.right, &reference.legs.right),
        ];
        let per_leg = |f: &dyn Fn(&StepFigures, &StepFigures) -> f64| {
            legs.iter()
                .map(|(a, b)| {
                    if a.steps == 0 || b.steps == 0 {
                        f64::INFINITY
                    } else {
                        f(&a.mean, &b.mean)
                    }
                })
                .fold(0.0, f64::max)
        };
        let by_length = |a: f64, b: f64, r: &StepFigures| (a - b).abs() / r.support_length_m.abs();
        let phase_lag = match (self.phase_lag, reference.phase_lag) {
            (Some(a), Some(b)) => {
                let d = (a - b).rem_euclid(1.0);
                d.min(1.0 - d)
            }
            _ => f64::INFINITY,
        };
        Deviation {
            speed: rel(self.speed_m_s, reference.speed_m_s),
            stance: per_leg(&|a, b| rel(a.stance_s, b.stance_s)),
            swing: per_leg(&|a, b| rel(a.swing_s, b.swing_s)),
            period: per_leg(&|a, b| rel(a.period_s, b.period_s)),
            duty: per_leg(&|a, b| rel(a.duty, b.duty)),
            aep: per_leg(&|a, b| by_length(a.aep_m, b.aep_m, b)),
            pep: per_leg(&|a, b| by_length(a.pep_m, b.pep_m, b)),
            phase_lag,
        }
    }
}

/// One value per leg.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Legs<T> {
    pub left: T,
    pub right: T,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn figures_of(speed: f64, lag: f64, period: f64, aep: f64, pep: f64) -> Figures {
        let leg = LegSummary {
            steps: 10,
            mean: StepFigures {
                stance_s: 0.6 * period,
                swing_s: 0.4 * period,
                period_s: period,
                duty: 0.6,
                aep_m: aep,
                pep_m: pep,
                support_length_m: aep - pep,
                lift_delay_s: 0.01,
                clearance_m: 0.02,
            },
            sd: None,
        };
        Figures {
            speed_m_s: speed,
            phase_lag: Some(lag),
            legs: Legs {
                left: leg,
                right: leg,
            },
        }
    }

    #[test]
    fn the_legs_spreads_pool_by_their_degrees_of_freedom() {
        let mut f = figures_of(0.5, 0.5, 0.6, 0.05, -0.07);
        let sd = |stance_s| {
            Some(StepFigures {
                stance_s,
                ..StepFigures::default()
            })
        };
        (f.legs.left.steps, f.legs.left.sd) = (3, sd(0.1));
        (f.legs.right.steps, f.legs.right.sd) = (5, sd(0.2));
        let want = ((2.0 * 0.01 + 4.0 * 0.04) / 6.0f64).sqrt();
        assert!((f.pooled_sd(|s| s.stance_s).unwrap() - want).abs() < 1e-15);
        f.legs.right.sd = None;
        assert_eq!(f.pooled_sd(|s| s.stance_s), None);
    }

    #[test]
    fn deviation_by_hand() {
        let r = figures_of(0.5, 0.98, 0.5, 0.04, -0.12);
        let d = figures_of(0.51, 0.02, 0.5, 0.0416, -0.12).deviation(&r);
        assert!((d.speed - 0.02).abs() < 1e-12);
        // The lag wraps: 0.02 is 0.04 cycles from 0.98.
        assert!((d.phase_lag - 0.04).abs() < 1e-12);
        // AEP relative to the 16 cm step length.
        assert!((d.aep - 0.01).abs() < 1e-12);
        assert_eq!((d.period, d.pep), (0.0, 0.0));
        assert_eq!(d.worst().0, "phase_lag");
        let mut none = r.clone();
        none.legs.right.steps = 0;
        assert_eq!(none.deviation(&r).worst().1, f64::INFINITY);
    }
}

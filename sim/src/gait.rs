//! Gait metrics from touch-down and lift-off events, computed online.
//!
//! A step of one leg runs from a touch-down to the next: stance = lift-off - touch-down,
//! swing = next touch-down - lift-off. AEP and PEP are the toe's horizontal position
//! relative to the hip at touch-down and lift-off (m, positive rostral).

use serde::Serialize;

/// The figures of one step (or their means over several).
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct StepFigures {
    pub stance_s: f64,
    pub swing_s: f64,
    pub period_s: f64,
    pub duty: f64,
    pub aep_m: f64,
    pub pep_m: f64,
    /// AEP - PEP (m).
    pub support_length_m: f64,
    /// Lift-off minus the NPG's switch to F before it (s): how promptly the foot leaves
    /// the ground when the flexor phase begins. NaN (null in JSON) if the step had no
    /// switch to F.
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub lift_delay_s: f64,
    /// Highest toe height above the ground during the swing (m).
    pub clearance_m: f64,
}

/// One completed step of one leg.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Step {
    /// Touch-down that opened the step (s).
    pub t_start: f64,
    #[serde(flatten)]
    pub figures: StepFigures,
}

#[derive(Debug, Clone, Default, PartialEq)]
struct LegTrack {
    /// Last touch-down (t, AEP).
    td: Option<(f64, f64)>,
    /// Lift-off after that touch-down (t, PEP).
    lo: Option<(f64, f64)>,
    steps: Vec<Step>,
    touchdowns: Vec<f64>,
    /// Last switch of the NPG to F.
    f_onset: Option<f64>,
    /// This step's lift-off delay, and the toe's peak height in its swing so far.
    lift_delay: f64,
    peak_height: f64,
}

/// Means over a set of steps of one leg.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct LegSummary {
    pub steps: usize,
    #[serde(flatten)]
    pub mean: StepFigures,
}

/// The gait log of a run: both legs' steps and the support's position over time.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Gait {
    legs: [LegTrack; 2],
    /// (t, support x), sampled by the simulation.
    track: Vec<(f64, f64)>,
}

impl Gait {
    pub fn touch_down(&mut self, leg: usize, t: f64, toe_rel_x: f64) {
        let l = &mut self.legs[leg];
        if let (Some((t0, aep)), Some((t1, pep))) = (l.td, l.lo) {
            let period = t - t0;
            l.steps.push(Step {
                t_start: t0,
                figures: StepFigures {
                    stance_s: t1 - t0,
                    swing_s: t - t1,
                    period_s: period,
                    duty: (t1 - t0) / period,
                    aep_m: aep,
                    pep_m: pep,
                    support_length_m: aep - pep,
                    lift_delay_s: l.lift_delay,
                    clearance_m: l.peak_height,
                },
            });
        }
        l.td = Some((t, toe_rel_x));
        l.lo = None;
        l.touchdowns.push(t);
    }

    pub fn lift_off(&mut self, leg: usize, t: f64, toe_rel_x: f64) {
        let l = &mut self.legs[leg];
        if let Some((t0, _)) = l.td {
            l.lo = Some((t, toe_rel_x));
            // The switch to F of this step (after its touch-down), if there was one.
            l.lift_delay = l.f_onset.filter(|&f| f >= t0).map_or(f64::NAN, |f| t - f);
            l.peak_height = 0.0;
        }
    }

    /// The leg's NPG switched to its flexor phase F.
    pub fn flexor_onset(&mut self, leg: usize, t: f64) {
        self.legs[leg].f_onset = Some(t);
    }

    /// The toe's height above the ground now (m); counts during a swing.
    pub fn toe_height(&mut self, leg: usize, h: f64) {
        let l = &mut self.legs[leg];
        if l.lo.is_some() {
            l.peak_height = l.peak_height.max(h);
        }
    }

    pub fn sample_support(&mut self, t: f64, x: f64) {
        self.track.push((t, x));
    }

    pub fn steps(&self, leg: usize) -> &[Step] {
        &self.legs[leg].steps
    }

    /// Support x at time t (linear interpolation of the samples).
    fn support_x(&self, t: f64) -> Option<f64> {
        let i = self.track.partition_point(|&(ti, _)| ti < t);
        match (
            i.checked_sub(1).and_then(|j| self.track.get(j)),
            self.track.get(i),
        ) {
            (Some(&(t0, x0)), Some(&(t1, x1))) if t1 > t0 => {
                Some(x0 + (x1 - x0) * (t - t0) / (t1 - t0))
            }
            (_, Some(&(_, x))) | (Some(&(_, x)), None) => Some(x),
            _ => None,
        }
    }

    /// Mean forward speed of the support over [t0, t1] (m/s).
    pub fn speed(&self, t0: f64, t1: f64) -> f64 {
        match (self.support_x(t0), self.support_x(t1)) {
            (Some(a), Some(b)) if t1 > t0 => (b - a) / (t1 - t0),
            _ => 0.0,
        }
    }

    /// Means over the steps of a leg that start and end within [t0, t1].
    pub fn summary(&self, leg: usize, t0: f64, t1: f64) -> LegSummary {
        let steps: Vec<&StepFigures> = self.legs[leg]
            .steps
            .iter()
            .filter(|s| s.t_start >= t0 && s.t_start + s.figures.period_s <= t1)
            .map(|s| &s.figures)
            .collect();
        let n = steps.len();
        if n == 0 {
            return LegSummary::default();
        }
        let mean = |f: fn(&StepFigures) -> f64| steps.iter().map(|s| f(s)).sum::<f64>() / n as f64;
        // Over the steps where the figure exists.
        let mean_finite = |f: fn(&StepFigures) -> f64| {
            let v: Vec<f64> = steps
                .iter()
                .map(|s| f(s))
                .filter(|x| x.is_finite())
                .collect();
            if v.is_empty() {
                f64::NAN
            } else {
                v.iter().sum::<f64>() / v.len() as f64
            }
        };
        LegSummary {
            steps: n,
            mean: StepFigures {
                stance_s: mean(|s| s.stance_s),
                swing_s: mean(|s| s.swing_s),
                period_s: mean(|s| s.period_s),
                duty: mean(|s| s.duty),
                aep_m: mean(|s| s.aep_m),
                pep_m: mean(|s| s.pep_m),
                support_length_m: mean(|s| s.support_length_m),
                lift_delay_s: mean_finite(|s| s.lift_delay_s),
                clearance_m: mean(|s| s.clearance_m),
            },
        }
    }

    /// Left-right phase lag in [0, 1): where in the left leg's cycle the right leg touches
    /// down, as a circular mean over the cycles within [t0, t1]. None without data.
    pub fn phase_lag(&self, t0: f64, t1: f64) -> Option<f64> {
        let left = &self.legs[0].touchdowns;
        let (mut c, mut s, mut n) = (0.0, 0.0, 0);
        for &tr in &self.legs[1].touchdowns {
            if tr < t0 || tr > t1 {
                continue;
            }
            let i = left.partition_point(|&t| t <= tr);
            if i == 0 || i >= left.len() {
                continue;
            }
            let (a, b) = (left[i - 1], left[i]);
            let phi = std::f64::consts::TAU * (tr - a) / (b - a);
            c += phi.cos();
            s += phi.sin();
            n += 1;
        }
        (n > 0).then(|| s.atan2(c).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lift_delay_and_clearance_of_a_step() {
        let mut g = Gait::default();
        g.touch_down(0, 0.0, 0.05);
        g.toe_height(0, 0.5); // in stance: not a swing height
        g.flexor_onset(0, 0.58);
        g.lift_off(0, 0.6, -0.07);
        for h in [0.005, 0.021, 0.012] {
            g.toe_height(0, h);
        }
        g.touch_down(0, 1.0, 0.05);
        let f = g.steps(0)[0].figures;
        assert!((f.lift_delay_s - 0.02).abs() < 1e-12);
        assert_eq!(f.clearance_m, 0.021);
        // A switch to F before the step's touch-down is not this step's.
        g.lift_off(0, 1.5, -0.07);
        g.touch_down(0, 1.9, 0.05);
        assert!(g.steps(0)[1].figures.lift_delay_s.is_nan());
        let m = g.summary(0, 0.0, 2.0).mean;
        assert!(
            (m.lift_delay_s - 0.02).abs() < 1e-12,
            "NaN steps are left out"
        );
    }

    #[test]
    fn steps_from_events() {
        let mut g = Gait::default();
        // left: TD 0.0 (AEP 0.05), LO 0.6 (PEP -0.07), TD 1.0 ...
        for k in 0..4 {
            let t = k as f64;
            g.touch_down(0, t, 0.05);
            g.lift_off(0, t + 0.6, -0.07);
            g.touch_down(1, t + 0.5, 0.04);
            g.lift_off(1, t + 1.1, -0.06);
        }
        let s = g.steps(0);
        assert_eq!(s.len(), 3);
        let f = s[0].figures;
        assert!((f.stance_s - 0.6).abs() < 1e-12);
        assert!((f.swing_s - 0.4).abs() < 1e-12);
        assert!((f.duty - 0.6).abs() < 1e-12);
        assert!((f.support_length_m - 0.12).abs() < 1e-12);
        let sum = g.summary(0, 0.0, 10.0);
        assert_eq!(sum.steps, 3);
        assert!((sum.mean.period_s - 1.0).abs() < 1e-12);
        // only steps fully inside the window count
        assert_eq!(g.summary(0, 0.5, 10.0).steps, 2);
        let lag = g.phase_lag(0.0, 10.0).unwrap();
        assert!((lag - 0.5).abs() < 1e-12, "{lag}");
    }

    #[test]
    fn lift_off_without_touch_down_is_ignored() {
        let mut g = Gait::default();
        g.lift_off(0, 0.1, 0.0);
        g.touch_down(0, 0.5, 0.05);
        g.touch_down(0, 1.0, 0.05);
        assert!(g.steps(0).is_empty(), "no lift-off in between: no step");
    }

    #[test]
    fn phase_lag_wraps_circularly() {
        let mut g = Gait::default();
        for k in 0..5 {
            let t = k as f64;
            g.touch_down(0, t, 0.0);
            // alternately just before and just after the left touch-down
            g.touch_down(1, t + if k % 2 == 0 { 0.02 } else { 0.98 }, 0.0);
        }
        let lag = g.phase_lag(0.0, 10.0).unwrap();
        assert!(!(0.01..=0.99).contains(&lag), "{lag}");
    }

    #[test]
    fn speed_from_samples() {
        let mut g = Gait::default();
        for k in 0..=100 {
            let t = k as f64 * 0.01;
            g.sample_support(t, 0.5 * t);
        }
        assert!((g.speed(0.2, 0.805) - 0.5).abs() < 1e-9);
    }
}

//! Gait metrics from touch-down and lift-off events, computed online.
//!
//! A step of one leg runs from a touch-down to the next: stance = lift-off - touch-down,
//! swing = next touch-down - lift-off. AEP and PEP are the toe's horizontal position
//! relative to the hip at touch-down and lift-off (m, positive rostral).
//!
//! A log keeps the whole run (a headless run, at most an experiment's longest duration), or
//! is bounded ([`Gait::bounded`]) for a run that may last for ever (the live server): it
//! keeps the last few steps and, for windows opened at its start, running sums that give
//! the same figures as the whole log would, at O(1) per event and per query.

use serde::Serialize;

/// The figures of one step (or their means over several). In a summary of no steps each
/// is null in JSON (see [`LegSummary`]), hence the schema's nullable numbers.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Default)]
pub struct StepFigures {
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub stance_s: f64,
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub swing_s: f64,
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub period_s: f64,
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub duty: f64,
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub aep_m: f64,
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub pep_m: f64,
    /// AEP - PEP (m).
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub support_length_m: f64,
    /// Lift-off minus the NPG's switch to F before it (s): how promptly the foot leaves
    /// the ground when the flexor phase begins. NaN (null in JSON) if the step had no
    /// switch to F.
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub lift_delay_s: f64,
    /// Highest toe height above the ground during the swing (m).
    #[cfg_attr(feature = "schema", schema(value_type = Option<f64>))]
    pub clearance_m: f64,
}

impl StepFigures {
    /// The figures in one order, for what is done to each alike.
    fn to_array(self) -> [f64; 9] {
        [
            self.stance_s,
            self.swing_s,
            self.period_s,
            self.duty,
            self.aep_m,
            self.pep_m,
            self.support_length_m,
            self.lift_delay_s,
            self.clearance_m,
        ]
    }

    fn from_array(a: [f64; 9]) -> Self {
        let [stance_s, swing_s, period_s, duty, aep_m, pep_m, support_length_m, lift_delay_s, clearance_m] =
            a;
        StepFigures {
            stance_s,
            swing_s,
            period_s,
            duty,
            aep_m,
            pep_m,
            support_length_m,
            lift_delay_s,
            clearance_m,
        }
    }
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

/// Means over a set of steps of one leg, and their step-to-step spread. Without steps
/// the means are 0 here (so that sums over legs stay finite) but null in JSON: a leg that
/// made no step has no stance, not a stance of 0 s.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LegSummary {
    pub steps: usize,
    /// Flattened in JSON (the `Serialize` below), so in the schema too.
    #[cfg_attr(feature = "schema", serde(flatten))]
    pub mean: StepFigures,
    /// The sample standard deviation of each figure over the same steps (n - 1), as gait
    /// studies report it beside the mean; null with fewer than two steps (a figure's own
    /// null: fewer than two steps with a value).
    pub sd: Option<StepFigures>,
}

impl Serialize for LegSummary {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        #[derive(Serialize)]
        struct Json<'a> {
            steps: usize,
            #[serde(flatten)]
            mean: StepFigures,
            sd: &'a Option<StepFigures>,
        }
        Json {
            steps: self.steps,
            // serde_json writes a NaN as null.
            mean: if self.steps == 0 {
                StepFigures::from_array([f64::NAN; 9])
            } else {
                self.mean
            },
            sd: &self.sd,
        }
        .serialize(s)
    }
}

/// The gait log of a run: both legs' steps and the support's position over time.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Gait {
    legs: [LegTrack; 2],
    /// (t, support x), sampled by the simulation.
    track: Vec<(f64, f64)>,
    /// None: the log keeps the whole run. Some(n): it keeps the last n steps and
    /// touch-downs of each leg and the last two support samples.
    keep: Option<usize>,
    /// Running figures over [from, now], one per start given to [`Gait::bounded`].
    windows: Vec<Window>,
    /// The latest time an event or a sample reported (s).
    last_t: f64,
}

/// Support samples a bounded log keeps: the two around the present, all that the speed up
/// to now needs.
const KEEP_SAMPLES: usize = 2;

/// Push `x`, dropping the oldest entry first if `v` holds `keep` already (None: no bound).
fn push_bounded<T>(v: &mut Vec<T>, x: T, keep: Option<usize>) {
    match keep {
        None => v.push(x),
        Some(0) => {}
        Some(k) => {
            if v.len() >= k {
                v.remove(0);
            }
            v.push(x);
        }
    }
}

/// Support x at time t from the samples on either side of it: `before`, the last sample
/// earlier than t, and `after`, the first at or after t (linear interpolation).
fn interpolate(before: Option<(f64, f64)>, after: Option<(f64, f64)>, t: f64) -> Option<f64> {
    match (before, after) {
        (Some((t0, x0)), Some((t1, x1))) if t1 > t0 => Some(x0 + (x1 - x0) * (t - t0) / (t1 - t0)),
        (_, Some((_, x))) | (Some((_, x)), None) => Some(x),
        _ => None,
    }
}

/// Support x at time t from time-sorted samples.
fn support_x_in(track: &[(f64, f64)], t: f64) -> Option<f64> {
    let i = track.partition_point(|&(ti, _)| ti < t);
    interpolate(
        i.checked_sub(1).and_then(|j| track.get(j)).copied(),
        track.get(i).copied(),
        t,
    )
}

/// Sums over a leg's steps in order, for their means ([`Gait::summary`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct StepSums {
    n: usize,
    /// Each figure summed; `lift_delay_s` over the steps where it is finite.
    sum: StepFigures,
    delays: usize,
    /// Each figure's spread over its finite values, in the same order.
    spread: [Spread; 9],
}

/// Welford's running variance: stable where a sum of squares would cancel (a stance of
/// 0.4 s varies by milliseconds).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Spread {
    n: usize,
    mean: f64,
    m2: f64,
}

impl Spread {
    fn add(&mut self, x: f64) {
        if x.is_finite() {
            self.n += 1;
            let d = x - self.mean;
            self.mean += d / self.n as f64;
            self.m2 += d * (x - self.mean);
        }
    }

    /// The sample standard deviation; NaN (null in JSON) below two values.
    fn sd(&self) -> f64 {
        if self.n < 2 {
            f64::NAN
        } else {
            (self.m2 / (self.n - 1) as f64).sqrt()
        }
    }
}

impl StepSums {
    fn new() -> Self {
        // -0.0: the neutral element `Iterator::sum` of f64 starts from, so that the means
        // are bit for bit those of the per-figure sums the log took before.
        let z = -0.0;
        StepSums {
            n: 0,
            sum: StepFigures {
                stance_s: z,
                swing_s: z,
                period_s: z,
                duty: z,
                aep_m: z,
                pep_m: z,
                support_length_m: z,
                lift_delay_s: z,
                clearance_m: z,
            },
            delays: 0,
            spread: [Spread::default(); 9],
        }
    }

    fn add(&mut self, f: &StepFigures) {
        for (spread, x) in self.spread.iter_mut().zip(f.to_array()) {
            spread.add(x);
        }
        let s = &mut self.sum;
        self.n += 1;
        s.stance_s += f.stance_s;
        s.swing_s += f.swing_s;
        s.period_s += f.period_s;
        s.duty += f.duty;
        s.aep_m += f.aep_m;
        s.pep_m += f.pep_m;
        s.support_length_m += f.support_length_m;
        if f.lift_delay_s.is_finite() {
            s.lift_delay_s += f.lift_delay_s;
            self.delays += 1;
        }
        s.clearance_m += f.clearance_m;
    }

    fn summary(&self) -> LegSummary {
        let n = self.n;
        if n == 0 {
            return LegSummary::default();
        }
        let (s, k) = (&self.sum, n as f64);
        LegSummary {
            steps: n,
            mean: StepFigures {
                stance_s: s.stance_s / k,
                swing_s: s.swing_s / k,
                period_s: s.period_s / k,
                duty: s.duty / k,
                aep_m: s.aep_m / k,
                pep_m: s.pep_m / k,
                support_length_m: s.support_length_m / k,
                lift_delay_s: if self.delays == 0 {
                    f64::NAN
                } else {
                    s.lift_delay_s / self.delays as f64
                },
                clearance_m: s.clearance_m / k,
            },
            sd: (n >= 2).then(|| StepFigures::from_array(self.spread.map(|s| s.sd()))),
        }
    }
}

/// The end of a step, as [`Gait::summary`] compares it with a window's end.
fn step_end(s: &Step) -> f64 {
    s.t_start + s.figures.period_s
}

/// One leg's steps in a running window.
#[derive(Debug, Clone, PartialEq)]
struct WindowSteps {
    /// The steps that started in the window and end by the last event, summed in order.
    sums: StepSums,
    /// Steps that started in the window but end (by the sum t_start + period) after the
    /// last event: a query counts them once its end passes theirs. At most one or two.
    pending: Vec<Step>,
}

/// Figures over [from, now] kept up to date event by event: what [`Gait::speed`],
/// [`Gait::summary`] and [`Gait::phase_lag`] give over [from, t1] of the whole log, for
/// any t1 at or after the last event.
#[derive(Debug, Clone, PartialEq)]
struct Window {
    from: f64,
    /// The last support sample before `from`, and the first at or after it.
    before: Option<(f64, f64)>,
    after: Option<(f64, f64)>,
    legs: [WindowSteps; 2],
    /// The left leg's last touch-down.
    last_left: Option<f64>,
    /// Right touch-downs in the window that wait for the next left one, each with the
    /// left touch-down at or before it.
    waiting: Vec<(f64, Option<f64>)>,
    /// Sums of cos and sin of the phases, and their count.
    lag: (f64, f64, usize),
}

impl Window {
    fn new(from: f64) -> Self {
        let steps = WindowSteps {
            sums: StepSums::new(),
            pending: Vec::new(),
        };
        Window {
            from,
            before: None,
            after: None,
            legs: [steps.clone(), steps],
            last_left: None,
            waiting: Vec::new(),
            lag: (0.0, 0.0, 0),
        }
    }

    fn sample(&mut self, t: f64, x: f64) {
        if t < self.from {
            self.before = Some((t, x));
        } else if self.after.is_none() {
            self.after = Some((t, x));
        }
    }

    fn step(&mut self, leg: usize, step: Step) {
        if step.t_start >= self.from {
            self.legs[leg].pending.push(step);
        }
    }

    /// A touch-down at t (after any step it completed): steps that end by t are summed,
    /// and a left touch-down places the right ones that wait for it in its cycle.
    fn touch_down(&mut self, leg: usize, t: f64) {
        for l in &mut self.legs {
            let done = l.pending.partition_point(|s| step_end(s) <= t);
            for s in l.pending.drain(..done) {
                l.sums.add(&s.figures);
            }
        }
        if leg == 0 {
            let done = self.waiting.partition_point(|&(tr, _)| tr < t);
            for (tr, a) in self.waiting.drain(..done) {
                // The left cycle [a, t) that holds tr; none before the first left one.
                if let Some(a) = a {
                    let phi = std::f64::consts::TAU * (tr - a) / (t - a);
                    self.lag.0 += phi.cos();
                    self.lag.1 += phi.sin();
                    self.lag.2 += 1;
                }
            }
            // Right touch-downs at this very time: this one is at or before them.
            for w in &mut self.waiting {
                w.1 = Some(t);
            }
            self.last_left = Some(t);
        } else if t >= self.from {
            self.waiting.push((t, self.last_left));
        }
    }

    fn summary(&self, leg: usize, t1: f64) -> LegSummary {
        let l = &self.legs[leg];
        let mut sums = l.sums;
        for s in l.pending.iter().filter(|s| step_end(s) <= t1) {
            sums.add(&s.figures);
        }
        sums.summary()
    }

    fn speed(&self, t1: f64, now: &[(f64, f64)]) -> f64 {
        let t0 = self.from;
        match (
            interpolate(self.before, self.after, t0),
            support_x_in(now, t1),
        ) {
            (Some(a), Some(b)) if t1 > t0 => (b - a) / (t1 - t0),
            _ => 0.0,
        }
    }

    fn phase_lag(&self) -> Option<f64> {
        let (c, s, n) = self.lag;
        (n > 0).then(|| s.atan2(c).rem_euclid(std::f64::consts::TAU) / std::f64::consts::TAU)
    }

    fn stored(&self) -> usize {
        self.legs.iter().map(|l| l.pending.len()).sum::<usize>() + self.waiting.len()
    }
}

impl Gait {
    /// A bounded log: it keeps the last `keep` steps (and touch-downs) of each leg, and
    /// running figures over [from, now] for each of `windows`' starts, so that its memory
    /// does not grow with the run. [`Gait::speed`], [`Gait::summary`] and
    /// [`Gait::phase_lag`] answer from a running window when asked from its start up to now
    /// (t1 at or after the last event), as a whole log would; any other window only over
    /// what the log still holds.
    pub fn bounded(keep: usize, windows: &[f64]) -> Self {
        Gait {
            keep: Some(keep),
            windows: windows.iter().map(|&from| Window::new(from)).collect(),
            ..Gait::default()
        }
    }

    /// How many entries the log holds (steps, touch-downs, support samples and what its
    /// running windows wait on): bounded for a bounded log, growing with the run otherwise.
    pub fn stored(&self) -> usize {
        self.legs
            .iter()
            .map(|l| l.steps.len() + l.touchdowns.len())
            .sum::<usize>()
            + self.track.len()
            + self.windows.iter().map(Window::stored).sum::<usize>()
    }

    /// The running window from `t0`, if the log has one and t1 is not before the last event.
    fn window(&self, t0: f64, t1: f64) -> Option<&Window> {
        if t1 < self.last_t {
            return None;
        }
        self.windows.iter().find(|w| w.from == t0)
    }

    pub fn touch_down(&mut self, leg: usize, t: f64, toe_rel_x: f64) {
        self.last_t = self.last_t.max(t);
        let l = &mut self.legs[leg];
        if let (Some((t0, aep)), Some((t1, pep))) = (l.td, l.lo) {
            let period = t - t0;
            let step = Step {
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
            };
            for w in &mut self.windows {
                w.step(leg, step);
            }
            push_bounded(&mut l.steps, step, self.keep);
        }
        l.td = Some((t, toe_rel_x));
        l.lo = None;
        push_bounded(&mut l.touchdowns, t, self.keep);
        for w in &mut self.windows {
            w.touch_down(leg, t);
        }
    }

    pub fn lift_off(&mut self, leg: usize, t: f64, toe_rel_x: f64) {
        self.last_t = self.last_t.max(t);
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
        self.last_t = self.last_t.max(t);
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
        self.last_t = self.last_t.max(t);
        for w in &mut self.windows {
            w.sample(t, x);
        }
        push_bounded(&mut self.track, (t, x), self.keep.map(|_| KEEP_SAMPLES));
    }

    /// The leg's completed steps (a bounded log: the last ones it keeps).
    pub fn steps(&self, leg: usize) -> &[Step] {
        &self.legs[leg].steps
    }

    /// Support x at time t (linear interpolation of the samples).
    fn support_x(&self, t: f64) -> Option<f64> {
        support_x_in(&self.track, t)
    }

    /// Mean forward speed of the support over [t0, t1] (m/s).
    pub fn speed(&self, t0: f64, t1: f64) -> f64 {
        if let Some(w) = self.window(t0, t1) {
            // The samples around t1 are the last two.
            return w.speed(t1, &self.track[self.track.len().saturating_sub(2)..]);
        }
        match (self.support_x(t0), self.support_x(t1)) {
            (Some(a), Some(b)) if t1 > t0 => (b - a) / (t1 - t0),
            _ => 0.0,
        }
    }

    /// Means over the steps of a leg that start and end within [t0, t1].
    pub fn summary(&self, leg: usize, t0: f64, t1: f64) -> LegSummary {
        if let Some(w) = self.window(t0, t1) {
            return w.summary(leg, t1);
        }
        // The same sums a running window keeps, so both paths give the same bits.
        let mut sums = StepSums::new();
        for s in self.legs[leg]
            .steps
            .iter()
            .filter(|s| s.t_start >= t0 && step_end(s) <= t1)
        {
            sums.add(&s.figures);
        }
        sums.summary()
    }

    /// Left-right phase lag in [0, 1): where in the left leg's cycle the right leg touches
    /// down, as a circular mean over the cycles within [t0, t1]. None without data.
    pub fn phase_lag(&self, t0: f64, t1: f64) -> Option<f64> {
        if let Some(w) = self.window(t0, t1) {
            return w.phase_lag();
        }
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

    /// Beside each mean, the step-to-step sample SD, as a two-pass SD over the same steps
    /// gives it; none below two steps, and none for a figure with fewer than two values.
    #[test]
    fn the_spread_beside_each_mean_is_the_sample_sd_of_the_steps() {
        let stances = [0.60, 0.62, 0.57, 0.65, 0.61];
        // Five steps of one leg, each at its stance, one a second.
        let walk = |mut g: Gait| {
            let mut t = 0.0;
            for st in stances {
                g.touch_down(0, t, 0.05 + 0.1 * st);
                g.lift_off(0, t + st, -0.07);
                t += 1.0;
            }
            g.touch_down(0, t, 0.05);
            g
        };
        let g = walk(Gait::default());
        let sum = g.summary(0, 0.0, 10.0);
        assert_eq!(sum.steps, 5);
        let sd = sum.sd.expect("five steps");
        let mean = stances.iter().sum::<f64>() / 5.0;
        let want = (stances.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 4.0).sqrt();
        assert!(
            (sd.stance_s - want).abs() < 1e-12,
            "{} vs {want}",
            sd.stance_s
        );
        assert!((sd.aep_m - 0.1 * want).abs() < 1e-12, "{}", sd.aep_m);
        assert!(sd.period_s.abs() < 1e-12 && sd.pep_m.abs() < 1e-12);
        // No switch to F was logged: the lift-off delay has no value, and no spread.
        assert!(sd.lift_delay_s.is_nan());
        assert!(
            g.summary(0, 3.5, 10.0).sd.is_none(),
            "one step has no spread"
        );
        // The bounded log's running windows give the same spread, to the bit.
        let b = walk(Gait::bounded(4, &[0.0]));
        assert_eq!(format!("{:?}", b.summary(0, 0.0, 10.0)), format!("{sum:?}"));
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

    /// The figures of a log, bit for bit (NaN and -0.0 included).
    fn figures_of(g: &Gait, t0: f64, t1: f64) -> Vec<u64> {
        let mut v = vec![g.speed(t0, t1).to_bits()];
        v.extend(g.phase_lag(t0, t1).map(f64::to_bits));
        for leg in 0..2 {
            let s = g.summary(leg, t0, t1);
            let f = s.mean;
            v.push(s.steps as u64);
            v.extend(
                [
                    f.stance_s,
                    f.swing_s,
                    f.period_s,
                    f.duty,
                    f.aep_m,
                    f.pep_m,
                    f.support_length_m,
                    f.lift_delay_s,
                    f.clearance_m,
                ]
                .map(f64::to_bits),
            );
        }
        v
    }

    /// What [`walk_of_events`] saw: queries compared, events of both legs at one instant,
    /// steps that end (by t_start + period) after their touch-down.
    struct Seen {
        compared: usize,
        together: usize,
        late: usize,
    }

    /// Both logs fed the same pseudo-random walk of `n` ms from `seed`: each query (every
    /// `every` ms) of the bounded one from its windows' starts up to now equals the whole
    /// log's, bit for bit, and it holds a few entries however long the walk.
    fn walk_of_events(seed: u64, n: u64, every: u64) -> Seen {
        let windows = [0.0, 2.0, 3.3];
        let keep = 4;
        let mut full = Gait::default();
        let mut bounded = Gait::bounded(keep, &windows);
        let mut seed = seed;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let dt = 0.001;
        // Both feet up: the first touch-downs come early, so that the first steps are long
        // against their start and their end by t_start + period may miss their touch-down.
        let mut contact = [false, false];
        let mut next = [0.05 * rnd(), 0.05 * rnd()];
        let mut seen = Seen {
            compared: 0,
            together: 0,
            late: 0,
        };
        for k in 1..=n {
            let t = k as f64 * dt;
            for g in [&mut full, &mut bounded] {
                if k % 10 == 0 {
                    g.sample_support(t, 0.4 * t + 0.01 * (7.0 * t).sin());
                }
            }
            // Either leg first within an instant, and now and then the second touches down
            // or lifts off at the first's instant.
            let order = if rnd() < 0.5 { [0, 1] } else { [1, 0] };
            let mut first_now = false;
            for (i, leg) in order.into_iter().enumerate() {
                let due = t >= next[leg] || (i == 1 && first_now && rnd() < 0.1);
                if !due {
                    continue;
                }
                seen.together += usize::from(i == 1 && first_now);
                first_now = i == 0;
                contact[leg] = !contact[leg];
                let x = 0.1 * rnd() - 0.05;
                let onset = rnd() < 0.8;
                let h = 0.03 * rnd();
                for g in [&mut full, &mut bounded] {
                    if contact[leg] {
                        g.touch_down(leg, t, x);
                    } else {
                        if onset {
                            g.flexor_onset(leg, t - 0.01);
                        }
                        g.lift_off(leg, t, x);
                        g.toe_height(leg, h);
                    }
                }
                next[leg] = t + if contact[leg] { 0.3 } else { 0.2 } + 0.4 * rnd();
            }
            if k % every == 0 || k == 2000 || k == 3300 {
                for &from in &windows {
                    assert_eq!(
                        figures_of(&bounded, from, t),
                        figures_of(&full, from, t),
                        "from {from} to {t}"
                    );
                }
                assert!(bounded.stored() <= 4 * keep + KEEP_SAMPLES + 3 * windows.len());
                seen.compared += 1;
            }
        }
        seen.late = (0..2)
            .flat_map(|l| full.steps(l).windows(2))
            .filter(|w| step_end(&w[0]) > w[1].t_start)
            .count();
        if n > 100_000 {
            assert!(
                full.stored() > 20_000,
                "the whole log grows: {}",
                full.stored()
            );
        }
        let last = &full.steps(0)[full.steps(0).len().saturating_sub(keep)..];
        assert_eq!(format!("{:?}", bounded.steps(0)), format!("{last:?}"));
        seen
    }

    /// A bounded log holds a few entries however long the run, and its figures from its
    /// windows' starts up to now are those of the whole log, bit for bit: on walks with
    /// the edge cases (both legs at the same instant, steps without a switch to F, a step
    /// whose end by t_start + period is after its touch-down, a window's start on an event).
    #[test]
    fn a_bounded_log_stays_small_and_gives_the_whole_logs_figures() {
        let long = walk_of_events(0x2545_f491_4f6c_dd1d, 200_000, 97);
        assert!(long.compared > 2000 && long.together > 20);
        // Short walks queried at every ms: the late steps come among the first ones.
        let late: usize = (1..=1000u64)
            .map(|seed| walk_of_events(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15), 2500, 1).late)
            .sum();
        assert!(late >= 3, "{late}");
    }

    /// A simulated walk: the live loop's bounded log gives the figures of the whole log at
    /// every point, and holds as much after 40 s as after 5.
    #[test]
    fn a_bounded_log_of_a_walk_gives_the_same_figures() {
        use crate::experiment::figures;
        use crate::{Input, Leg, ParamSet, Simulation};
        let mut full = Simulation::new(ParamSet::named("tuned").unwrap()).unwrap();
        let mut bounded = full.clone();
        let windows = [0.0, 2.0];
        bounded.bound_gait(8, &windows);
        let mut held = Vec::new();
        for sim in [&mut full, &mut bounded] {
            sim.set_psi(0.25).unwrap();
        }
        while full.time() < 40.0 && !full.fallen() {
            for sim in [&mut full, &mut bounded] {
                if sim.step_count() == 200 {
                    sim.apply(&Input::FirstStep {
                        first_step: Leg::Left,
                    })
                    .unwrap();
                }
                if sim.step_count() == 60_000 {
                    sim.ramp_psi(0.4, 1.0).unwrap();
                }
                sim.step();
            }
            if full.step_count().is_multiple_of(1999) {
                let t = full.time();
                for from in windows {
                    let (a, b) = (figures(&bounded, from, t), figures(&full, from, t));
                    assert_eq!(format!("{a:?}"), format!("{b:?}"), "from {from} to {t}");
                }
                held.push(bounded.gait().stored());
            }
        }
        assert!(!full.fallen() && full.gait().steps(0).len() > 40);
        let most = held.iter().max().unwrap();
        assert!(
            *most <= 4 * 8 + KEEP_SAMPLES + 3 * windows.len(),
            "{held:?}"
        );
        assert!(full.gait().stored() > 4000, "{}", full.gait().stored());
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

//! `felis accept`: the acceptance checks of a physiological default set (issue 12), each
//! measured and judged: bounds, joint-limit share and forces, the speed range with
//! alternation, high Psi, pushes over the cycle, abrupt Psi steps, the swing of the foot,
//! dt halving and the other leg first. Prints every figure, pass or fail.

use anyhow::Result;
use felis_sim::experiment::{self, Protocol, Report};
use felis_sim::mechanics::Fibre;
use felis_sim::robustness::{self as rb, Outcome};
use felis_sim::{Leg, ParamSet};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::json;

/// The push scan, every case in parallel: the cases, and for each its result, or None
/// where the gait at its Psi never settled into a cycle (after `settle_s`) to push in.
/// Each Psi walks once to its latest push; the cases branch from that walk.
pub fn push_scan(
    params: &ParamSet,
    dt: Option<f64>,
    psis: &[f64],
    phases: usize,
    impulses: &[f64],
    settle_s: f64,
) -> Result<(Vec<rb::PushCase>, Vec<Option<rb::PushResult>>)> {
    let cases = rb::push_cases(psis, phases, impulses);
    let per_psi: Vec<Vec<rb::PushCase>> = psis
        .iter()
        .map(|&p| cases.iter().copied().filter(|c| c.psi == p).collect())
        .collect();
    // A walk per Psi, then a case per push.
    let bar = crate::output::tasks_bar("pushes", psis.len() + cases.len());
    let branches: Vec<Option<Vec<rb::PushBranch>>> = psis
        .par_iter()
        .zip(&per_psi)
        .map(|(&p, at)| {
            let b = rb::push_branches(params, dt, p, at, settle_s);
            bar.inc(1);
            b
        })
        .collect::<Result<_, _>>()?;
    // Back in the order of `cases` (grouped by Psi, as push_cases makes them).
    let results = branches
        .into_iter()
        .zip(&per_psi)
        .flat_map(|(b, at)| match b {
            Some(b) => b.into_iter().map(Some).collect(),
            None => vec![None; at.len()],
        })
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|b| {
            let r = b.map(rb::PushBranch::finish);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    Ok((cases, results))
}

/// Abrupt Psi steps between every two of `levels`, both ways, in parallel: from the first
/// value to the second at `phases` times spread evenly over one cycle of the first value's
/// gait from `t_step` s on (one phase: at `t_step` itself), then `hold` s at the second.
/// Each first value walks once to its latest step; the cases branch from that walk.
pub fn psi_steps(
    params: &ParamSet,
    dt: Option<f64>,
    levels: &[f64],
    t_step: f64,
    hold: f64,
    phases: usize,
) -> Result<Vec<rb::PsiStepResult>> {
    // A walk per first value, then a case per step (counted once the walks made them).
    let bar = crate::output::tasks_bar("Psi steps", levels.len());
    let branches: Vec<Vec<rb::PsiStepBranch>> = levels
        .par_iter()
        .map(|&a| {
            let tos: Vec<f64> = levels.iter().copied().filter(|&b| b != a).collect();
            let b = rb::psi_step_branches(params, dt, a, &tos, t_step, hold, phases);
            if let Ok(b) = &b {
                bar.inc_length(b.len() as u64);
            }
            bar.inc(1);
            b
        })
        .collect::<Result<_, _>>()?;
    let results = branches
        .into_iter()
        .flatten()
        .collect::<Vec<_>>()
        .into_par_iter()
        .map(|b| {
            let r = b.finish();
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    Ok(results)
}

/// One check: what was asked, what was measured, and whether it holds.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub check: String,
    pub measured: String,
    pub pass: bool,
}

fn check(check: impl Into<String>, measured: impl Into<String>, pass: bool) -> Check {
    Check {
        check: check.into(),
        measured: measured.into(),
        pass,
    }
}

const STUDY: [f64; 9] = [0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45];
const HIGH: [f64; 6] = [0.5, 0.6, 0.7, 0.8, 0.9, 1.0];
const SECS: f64 = 30.0;

fn run(params: &ParamSet, dt: Option<f64>, psi: f64, leg: Leg) -> Result<Report> {
    let p = Protocol {
        first_leg: leg,
        ..Protocol::constant(psi, SECS)
    };
    Ok(experiment::run(params.clone(), dt, &p, |_, _| {})?.1)
}

fn ended(r: &Report) -> Option<String> {
    r.fall_reason.map(|f| {
        format!(
            "{} at {:.1} s",
            serde_json::to_value(f).unwrap_or_default(),
            r.fall_time_s.unwrap_or(0.0)
        )
    })
}

/// Values as `x * scale` to `digits` decimals, "-" where missing, space-separated.
fn listed(v: impl IntoIterator<Item = Option<f64>>, scale: f64, digits: usize) -> String {
    v.into_iter()
        .map(|x| x.map_or("-".into(), |x| format!("{:.digits$}", scale * x)))
        .collect::<Vec<_>>()
        .join(" ")
}

/// Items joined by `sep`, or `none` for no items.
fn joined_or(items: &[String], sep: &str, none: &str) -> String {
    if items.is_empty() {
        none.to_string()
    } else {
        items.join(sep)
    }
}

/// The span of values to 2 decimals: "lo-hi", one value when they agree, "-" for none.
fn span(v: impl IntoIterator<Item = f64>) -> String {
    let v: Vec<f64> = v.into_iter().collect();
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
            (a.min(x), b.max(x))
        });
    match v.len() {
        0 => "-".to_string(),
        _ if hi - lo < 0.005 => format!("{lo:.2}"),
        _ => format!("{lo:.2}-{hi:.2}"),
    }
}

/// The 30 s runs the checks read, all made in parallel: the study's range and high Psi
/// (left leg first), and at Psi 0.05/0.25/0.45 half the time step and the right leg first.
struct Runs {
    jobs: Vec<(f64, Option<f64>, Leg)>,
    runs: Vec<Report>,
    /// The set's own time step (s).
    dt: f64,
}

/// Three Psi across the study's range: the dt-halving and other-leg runs, and the levels
/// of the abrupt Psi steps.
const ACROSS: [f64; 3] = [0.05, 0.25, 0.45];

impl Runs {
    fn new(params: &ParamSet) -> Result<Self> {
        let dt = params.sim.dt_ms.value * 1e-3;
        let mut jobs: Vec<(f64, Option<f64>, Leg)> = STUDY
            .iter()
            .chain(&HIGH)
            .map(|&psi| (psi, None, Leg::Left))
            .collect();
        for psi in ACROSS {
            jobs.push((psi, Some(dt / 2.0), Leg::Left));
            jobs.push((psi, None, Leg::Right));
        }
        let bar = crate::output::tasks_bar("runs", jobs.len());
        let runs = jobs
            .par_iter()
            .map(|&(psi, dt, leg)| {
                let r = run(params, dt, psi, leg);
                bar.inc(1);
                r
            })
            .collect::<Result<_>>()?;
        bar.finish_and_clear();
        Ok(Self { jobs, runs, dt })
    }

    fn find(&self, psi: f64, dt: Option<f64>, leg: Leg) -> &Report {
        let i = self
            .jobs
            .iter()
            .position(|j| j.0 == psi && j.1 == dt && j.2 == leg)
            .expect("a job");
        &self.runs[i]
    }

    /// The runs over the study's range at the set's time step, left leg first.
    fn study(&self) -> Vec<&Report> {
        STUDY
            .iter()
            .map(|&p| self.find(p, None, Leg::Left))
            .collect()
    }
}

/// Every check of the set, in the order.
pub fn checks(params: &ParamSet) -> Result<Vec<Check>> {
    let bounds = felis_sim::bounds::Bounds::embedded()?;
    let mut out = vec![bounds_check(params, &bounds)];
    let runs = Runs::new(params)?;
    let study = runs.study();
    out.extend(mechanics_checks(&study, &bounds.operating_length));
    out.push(sensor_check(params, &study));
    out.extend(speed_checks(&study));
    out.push(high_psi_check(&runs, study[8].figures.speed_m_s));
    out.extend(push_checks(params)?);
    out.push(psi_step_check(params)?);
    out.extend(swing_checks(&study));
    out.extend(numerics_checks(&runs));
    out.extend(cat_leg_checks(params, &bounds, &study));
    Ok(out)
}

/// The PEP sensor gates the stance (silent for part of it, active when it ends).
const PEP_SILENT_SHARE: f64 = 0.25;
const PEP_ACTIVE_AT_SWITCH: f64 = 0.80;
/// Each fibre inside its operating range this share of the time.
const FIBRE_IN_RANGE_SHARE: f64 = 0.95;
/// Ranges of motion at Psi 0.15-0.45 (deg): hip, knee, ankle.
const ROM_DEG: [(f64, f64); 3] = [(30.0, 60.0), (25.0, 65.0), (25.0, 65.0)];
/// "At the edge": within this share of the range's width of an end.
const EDGE_SHARE: f64 = 0.01;

/// Issue 29's checks of a cat's leg: the PEP sensor gates the stance, the fibres work
/// where fibres can, the joints sweep a cat's ranges, and no value sits at the edge of a
/// range no cat data defines.
fn cat_leg_checks(
    params: &ParamSet,
    bounds: &felis_sim::bounds::Bounds,
    study: &[&Report],
) -> [Check; 4] {
    let pep = |r: &Report| r.mechanics.npg_sensors.get("E/PF").cloned();
    let pep_ok = study.iter().all(|r| {
        ended(r).is_none()
            && pep(r).is_some_and(|s| {
                s.silent_share.is_some_and(|x| x >= PEP_SILENT_SHARE)
                    && s.active_at_switch_share
                        .is_some_and(|x| x >= PEP_ACTIVE_AT_SWITCH)
            })
    });
    let op = &bounds.operating_length;
    // The muscle that spends most time outside its range, per Psi.
    let worst_outside = |r: &Report| {
        r.mechanics
            .muscles
            .iter()
            .map(|(n, m)| (*n, m.outside_range_share))
            .fold(("-", 0.0), |a, b| if b.1 > a.1 { b } else { a })
    };
    // A run that fell or stalled has no walk to judge: it fails.
    let fibres_ok = study
        .iter()
        .all(|r| ended(r).is_none() && worst_outside(r).1 <= 1.0 - FIBRE_IN_RANGE_SHARE);
    let rom_study: Vec<&&Report> = study.iter().filter(|r| r.psi >= 0.15 - 1e-9).collect();
    let joints = ["hip", "knee", "ankle"];
    let rom_ok = rom_study.iter().all(|r| {
        ended(r).is_none()
            && joints.iter().zip(ROM_DEG).all(|(j, (lo, hi))| {
                r.mechanics.joints[j]
                    .range_deg
                    .is_some_and(|x| (lo..=hi).contains(&x))
            })
    });
    let edge = bounds.at_uncited_edge(params, EDGE_SHARE);
    [
        check(
            format!(
                "the PEP sensor (PF of E on x_IP) gates the stance, Psi 0.05-0.45: silent for at least {:.0} % of the extensor phase, active at {:.0} % or more of the switches to F",
                100.0 * PEP_SILENT_SHARE,
                100.0 * PEP_ACTIVE_AT_SWITCH
            ),
            format!(
                "silent {} %; active at the switch {} %",
                listed(study.iter().map(|r| pep(r).and_then(|s| s.silent_share)), 100.0, 0),
                listed(
                    study
                        .iter()
                        .map(|r| pep(r).and_then(|s| s.active_at_switch_share)),
                    100.0,
                    0
                ),
            ),
            pep_ok,
        ),
        check(
            format!(
                "every fibre within {}-{} of its optimal length at least {:.0} % of the time, Psi 0.05-0.45",
                op.lo,
                op.hi,
                100.0 * FIBRE_IN_RANGE_SHARE
            ),
            study
                .iter()
                .map(|r| match ended(r) {
                    Some(e) => format!("{}: {e}", r.psi),
                    None => {
                        let (n, x) = worst_outside(r);
                        format!("{}: {n} {:.0} % outside", r.psi, 100.0 * x)
                    }
                })
                .collect::<Vec<_>>()
                .join("; "),
            fibres_ok,
        ),
        check(
            "ranges of motion at Psi 0.15-0.45: hip 30-60 deg, knee and ankle 25-65 deg",
            rom_study
                .iter()
                .map(|r| {
                    format!(
                        "{}: {}{}",
                        r.psi,
                        listed(joints.iter().map(|j| r.mechanics.joints[j].range_deg), 1.0, 0),
                        ended(r).map_or(String::new(), |e| format!(" ({e})"))
                    )
                })
                .collect::<Vec<_>>()
                .join("; "),
            rom_ok,
        ),
        check(
            "no value at the edge of a range without a literature source",
            joined_or(&edge, ", ", "none"),
            edge.is_empty(),
        ),
    ]
}

fn bounds_check(params: &ParamSet, bounds: &felis_sim::bounds::Bounds) -> Check {
    let v = bounds.check(params);
    check(
        "every body value inside its physiological range",
        joined_or(
            &v.iter().map(|v| v.path.clone()).collect::<Vec<_>>(),
            ", ",
            "all inside",
        ),
        v.is_empty(),
    )
}

/// The shortest or the longest fibre of the study's runs: (muscle, x, Psi).
fn extreme_fibre(study: &[&Report], end: Fibre) -> Option<(&'static str, f64, f64)> {
    study
        .iter()
        .filter_map(|r| r.mechanics.extreme_fibre(end).map(|(n, x)| (n, x, r.psi)))
        .reduce(|a, b| if end.beyond(b.1, a.1) { b } else { a })
}

/// Joint-limit share, peak force and the fibres' operating lengths over the study's range.
fn mechanics_checks(study: &[&Report], op: &felis_sim::bounds::Range) -> [Check; 3] {
    let worst_share = study
        .iter()
        .map(|r| r.mechanics.worst_limit_share)
        .fold(0.0, f64::max);
    let worst_force = study
        .iter()
        .map(|r| r.mechanics.worst_force_over_fmax)
        .fold(0.0, f64::max);
    [
        check(
            "joint-limit torque share below 10 % at every joint, Psi 0.05-0.45",
            format!("worst {:.1} %", 100.0 * worst_share),
            worst_share < 0.10,
        ),
        check(
            "peak muscle force at most 1.5 fmax",
            format!("worst {worst_force:.2} fmax"),
            worst_force <= 1.5,
        ),
        {
            let name = format!(
                "every fibre within {}-{} of its optimal length while walking, Psi 0.05-0.45",
                op.lo, op.hi
            );
            match (
                extreme_fibre(study, Fibre::Shortest),
                extreme_fibre(study, Fibre::Longest),
            ) {
                (Some(lo), Some(hi)) => check(
                    name,
                    format!(
                        "shortest {:.2} ({} at Psi {}), longest {:.2} ({} at Psi {})",
                        lo.1, lo.0, lo.2, hi.1, hi.0, hi.2
                    ),
                    op.contains(lo.1) && op.contains(hi.1),
                ),
                _ => check(name, "no runs", false),
            }
        },
    ]
}

/// The NPG's hip sensors keep their meaning at every Psi of the study's range
/// (`felis_sim::study::sensor_shortfalls`): the ranges over Psi of the mean sensor
/// lengths at the switches.
fn sensor_check(params: &ParamSet, study: &[&Report]) -> Check {
    let range = |f: fn(&Report) -> Option<f64>| span(study.iter().filter_map(|r| f(r)));
    let kept = study
        .iter()
        .all(|r| felis_sim::study::sensors_kept(params, &r.mechanics));
    let (pep, aep) = felis_sim::study::sensor_thresholds(params).unwrap_or((f64::NAN, f64::NAN));
    check(
        format!(
            "the NPG's hip sensors keep their meaning (musculoskeletal.md s3), Psi 0.05-0.45: at the switch to E x_IP below {pep} and x_AB {aep}-{:.1}; at the switch to F x_IP at least {pep}",
            aep + felis_sim::study::AEP_SENSOR_NEAR
        ),
        format!(
            "switch to E: x_IP {}, x_AB {}; switch to F: x_IP {}",
            range(|r| r.mechanics.switch_to_e.ip_length),
            range(|r| r.mechanics.switch_to_e.ab_length),
            range(|r| r.mechanics.switch_to_f.ip_length),
        ),
        kept,
    )
}

/// No fall or stall, alternation, and the speed's trend and range over the study's Psi.
fn speed_checks(study: &[&Report]) -> [Check; 5] {
    let falls: Vec<String> = study
        .iter()
        .filter_map(|r| ended(r).map(|e| format!("Psi {}: {e}", r.psi)))
        .collect();
    let lags: Vec<Option<f64>> = study.iter().map(|r| r.figures.phase_lag).collect();
    let lag_ok = lags.iter().all(|&l| felis_sim::study::alternating(l));
    let speeds: Vec<f64> = study.iter().map(|r| r.figures.speed_m_s).collect();
    let rising = speeds.windows(2).all(|w| w[1] > w[0]);
    [
        check(
            "Psi 0.05-0.45: no fall or stall in 30 s",
            joined_or(&falls, "; ", "none"),
            falls.is_empty(),
        ),
        check(
            "phase lag 0.5 +/- 0.1 at every Psi",
            listed(lags.iter().copied(), 1.0, 2),
            lag_ok,
        ),
        check(
            "speed strictly rising with Psi",
            listed(speeds.iter().map(|&s| Some(s)), 1.0, 3),
            rising,
        ),
        check(
            "at most 0.15 m/s at Psi 0.05",
            format!("{:.3} m/s", speeds[0]),
            speeds[0] <= 0.15 && ended(study[0]).is_none(),
        ),
        check(
            "at least 0.80 m/s at Psi 0.45",
            format!("{:.3} m/s", speeds[8]),
            speeds[8] >= 0.80,
        ),
    ]
}

/// Above the study's range: no fall or stall, and the speed saturates or the gait slows.
fn high_psi_check(runs: &Runs, v45: f64) -> Check {
    let high: Vec<String> = HIGH
        .iter()
        .map(|&p| {
            let r = runs.find(p, None, Leg::Left);
            let ok = ended(r).is_none()
                && ((r.figures.speed_m_s - v45).abs() <= 0.1 * v45
                    || r.figures.mean_of_legs(|s| s.period_s) >= 0.3);
            format!(
                "{p}: {:.2} m/s, T {:.2} s, lag {}{}{}",
                r.figures.speed_m_s,
                r.figures.mean_of_legs(|s| s.period_s),
                r.figures
                    .phase_lag
                    .map_or("-".into(), |l| format!("{l:.2}")),
                ended(r).map_or(String::new(), |e| format!(", {e}")),
                if ok { "" } else { " (fails)" }
            )
        })
        .collect();
    check(
        "Psi 0.50-1.0: no fall or stall; speed within 10 % of Psi 0.45's, or a period of at least 0.3 s",
        high.join("; "),
        !high.iter().any(|h| h.ends_with("(fails)")),
    )
}

/// Pushes over the cycle.
fn push_checks(params: &ParamSet) -> Result<[Check; 2]> {
    let (cases, pushes) = push_scan(params, None, &[0.1, 0.3, 0.45], 12, &[0.5, 1.0], 5.0)?;
    let n = cases.len();
    let count = |f: &dyn Fn(&rb::PushResult) -> bool| {
        pushes.iter().filter(|p| p.as_ref().is_some_and(f)).count()
    };
    let recovered = count(&|p| p.outcome == Outcome::Recovered);
    let stalled = count(&|p| p.outcome == Outcome::Stalled);
    let fell_small = count(&|p| p.outcome == Outcome::Fell && p.case.impulse.abs() <= 0.5);
    let no_gait = pushes.iter().filter(|p| p.is_none()).count();
    Ok([
        check(
            "pushes of +/-0.5 and 1.0 N s at 12 phases, Psi 0.1/0.3/0.45: at least 90 % back to alternation within 3 s",
            format!(
                "{recovered} of {n} ({:.0} %){}",
                100.0 * recovered as f64 / n as f64,
                if no_gait > 0 {
                    format!("; {no_gait} without a settled gait")
                } else {
                    String::new()
                }
            ),
            recovered as f64 >= 0.9 * n as f64,
        ),
        check(
            "no stall after a push; no fall at 0.5 N s",
            format!("{stalled} stalled, {fell_small} fell at 0.5 N s"),
            stalled == 0 && fell_small == 0 && no_gait == 0,
        ),
    ])
}

/// Phases of the cycle at which each abrupt Psi step is made.
const PSI_STEP_PHASES: usize = 8;

/// Abrupt Psi steps, each pair at [`PSI_STEP_PHASES`] phases of the cycle.
fn psi_step_check(params: &ParamSet) -> Result<Check> {
    let steps = psi_steps(params, None, &ACROSS, 10.0, 10.0, PSI_STEP_PHASES)?;
    let step_ok = |s: &rb::PsiStepResult| {
        !matches!(s.outcome, Outcome::Fell | Outcome::Stalled)
            && [s.lag_before, s.lag_after]
                .iter()
                .all(|l| l.is_some_and(|l| (l - 0.5).abs() <= 0.15))
    };
    let per_pair: Vec<String> = steps
        .chunks(PSI_STEP_PHASES)
        .map(|c| {
            let bad: Vec<String> = c
                .iter()
                .filter(|s| !step_ok(s))
                .map(|s| format!("{:?} at {:.2} s", s.outcome, s.t_step_s))
                .collect();
            format!(
                "{}->{}: {} of {} kept, lag {}->{}{}",
                c[0].from,
                c[0].to,
                c.len() - bad.len(),
                c.len(),
                span(c.iter().filter_map(|s| s.lag_before)),
                span(c.iter().filter_map(|s| s.lag_after)),
                if bad.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", bad.join(", "))
                }
            )
        })
        .collect();
    Ok(check(
        format!(
            "abrupt Psi steps between 0.05, 0.25, 0.45 at {PSI_STEP_PHASES} phases of the cycle: no fall or stall, lag 0.5 +/- 0.15 in every segment"
        ),
        per_pair.join("; "),
        steps.iter().all(step_ok),
    ))
}

/// The swing of the foot, over the steps each run made (none: it fails).
fn swing_checks(study: &[&Report]) -> [Check; 2] {
    // "-" where a run made no step with the figure (it stalled or fell, or no lift-off
    // followed a switch to F): such a Psi fails.
    let per_psi = |f: fn(&felis_sim::StepFigures) -> f64| -> Vec<Option<f64>> {
        study
            .iter()
            .map(|r| r.figures.stepped_mean_of_legs(f))
            .collect()
    };
    let (delays, clear) = (per_psi(|s| s.lift_delay_s), per_psi(|s| s.clearance_m));
    [
        check(
            "the toe leaves the ground within 30 ms of the switch to F (mean per Psi)",
            listed(delays.iter().copied(), 1e3, 0) + " ms",
            delays.iter().all(|d| d.is_some_and(|d| d <= 0.030)),
        ),
        check(
            "toe clearance at least 1.5 cm at the swing's peak (mean per Psi)",
            listed(clear.iter().copied(), 1e2, 1) + " cm",
            clear.iter().all(|c| c.is_some_and(|c| c >= 0.015)),
        ),
    ]
}

/// Numerics and symmetry: half the time step, and the right leg first.
fn numerics_checks(runs: &Runs) -> [Check; 2] {
    let mut worst_dt: f64 = 0.0;
    let mut worst_leg: f64 = 0.0;
    // Psi at which one of the two runs made no steps to compare (infinitely far).
    let mut unmatched = Vec::new();
    for psi in ACROSS {
        let base = runs.find(psi, None, Leg::Left);
        let d = runs
            .find(psi, Some(runs.dt / 2.0), Leg::Left)
            .figures
            .deviation(&base.figures);
        let d = d.speed.max(d.period).max(d.duty);
        if d.is_finite() {
            worst_dt = worst_dt.max(d);
        } else {
            unmatched.push(format!("{psi}"));
        }
        let other = runs.find(psi, None, Leg::Right);
        let ok = ended(other).is_none() && felis_sim::study::alternating(other.figures.phase_lag);
        worst_leg = worst_leg.max(if ok { 0.0 } else { 1.0 });
    }
    [
        check(
            "halving dt changes speed, period and duty by under 5 %",
            match unmatched.len() {
                0 => format!("worst {:.1} %", 100.0 * worst_dt),
                n if n == ACROSS.len() => {
                    format!("no steps to compare at Psi {}", unmatched.join(" "))
                }
                _ => format!(
                    "worst {:.1} % where both runs stepped; no steps to compare at Psi {}",
                    100.0 * worst_dt,
                    unmatched.join(" ")
                ),
            },
            worst_dt < 0.05 && unmatched.is_empty(),
        ),
        check(
            "the right leg first walks as well (no fall, lag 0.5 +/- 0.1)",
            if worst_leg == 0.0 { "yes" } else { "no" },
            worst_leg == 0.0,
        ),
    ]
}

/// `felis accept`'s arguments.
#[derive(clap::Args)]
pub struct AcceptArgs {
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET, help = crate::catalog::PARAMS_HELP)]
    pub params: String,
    /// Print every check and its measured value as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

/// `felis accept`: every check of the set; exit status 1 if any fails.
pub fn main(a: AcceptArgs) -> Result<()> {
    if !print_checks(&crate::catalog::load_params(&a.params)?, a.json)? {
        std::process::exit(1);
    }
    Ok(())
}

/// Print the checks as a Markdown table, or JSON; exit status 1 if any fails.
pub fn print_checks(params: &ParamSet, as_json: bool) -> Result<bool> {
    let c = checks(params)?;
    let pass = c.iter().all(|c| c.pass);
    if as_json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &json!({"params": params.name, "pass": pass, "checks": c})
            )?
        );
    } else {
        println!("| check | measured | |\n|---|---|---|");
        for c in &c {
            println!(
                "| {} | {} | {} |",
                c.check,
                c.measured,
                if c.pass { "pass" } else { "FAIL" }
            );
        }
    }
    Ok(pass)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fibre check reads the runs' shortest and longest fibres: `tuned` keeps inside
    /// 0.5-1.5 in a short walk; one fibre moved outside either end fails it, by name.
    #[test]
    fn the_fibre_check_passes_inside_the_operating_range_and_names_a_fibre_outside() {
        let op = felis_sim::bounds::Bounds::embedded()
            .unwrap()
            .operating_length;
        let p = Protocol::constant(0.25, 8.0);
        let set = ParamSet::named("tuned").unwrap();
        let (_, r) = experiment::run(set, None, &p, |_, _| {}).unwrap();
        let fibre = |r: &Report| mechanics_checks(&[r], &op)[2].clone();
        let c = fibre(&r);
        assert!(
            c.pass && c.check.starts_with("every fibre within 0.5-1.5"),
            "{c:?}"
        );
        for (x, lo) in [(0.4, true), (1.6, false)] {
            let mut bad = r.clone();
            let ab = bad.mechanics.muscles.get_mut("AB").unwrap();
            if lo {
                ab.min_length = Some(x);
            } else {
                ab.max_length = Some(x);
            }
            let c = fibre(&bad);
            assert!(
                !c.pass && c.measured.contains(&format!("{x:.2} (AB at Psi 0.25)")),
                "{c:?}"
            );
        }
    }

    /// A Psi whose run made no steps (or no lift-off after a switch to F) shows "-" and
    /// fails the swing checks, and one whose half-dt run made no steps is named by the dt
    /// check, instead of a NaN, a 0 or "inf %".
    #[test]
    fn runs_without_steps_are_named_not_printed_as_numbers() {
        let (_, r) = experiment::run(
            ParamSet::named("tuned").unwrap(),
            None,
            &Protocol::constant(0.25, 8.0),
            |_, _| {},
        )
        .unwrap();
        let ok = swing_checks(&[&r]);
        assert!(
            !ok[0].measured.contains('-') && !ok[1].measured.contains('-'),
            "{ok:?}"
        );
        let mut none = r.clone();
        none.figures.legs.right.steps = 0;
        let mut no_lift = r.clone();
        no_lift.figures.legs.left.mean.lift_delay_s = f64::NAN;
        let second = |c: &Check| c.measured.split(' ').nth(1).unwrap().to_string();
        let c = swing_checks(&[&r, &none]);
        assert!(c.iter().all(|c| !c.pass && second(c) == "-"), "{c:?}");
        let c = swing_checks(&[&r, &no_lift]);
        assert!(
            !c[0].pass && second(&c[0]) == "-" && second(&c[1]) != "-",
            "{c:?}"
        );

        let dt = 0.0005;
        let mut jobs = vec![];
        for psi in ACROSS {
            jobs.extend([(psi, None, Leg::Left), (psi, Some(dt / 2.0), Leg::Left)]);
            jobs.push((psi, None, Leg::Right));
        }
        let mut runs = Runs {
            runs: vec![r.clone(); jobs.len()],
            jobs,
            dt,
        };
        assert!(numerics_checks(&runs)[0].pass);
        runs.runs[4] = none.clone();
        let c = &numerics_checks(&runs)[0];
        assert!(
            !c.pass
                && c.measured
                    .ends_with("% where both runs stepped; no steps to compare at Psi 0.25"),
            "{c:?}"
        );
        (runs.runs[1], runs.runs[7]) = (none.clone(), none);
        let c = &numerics_checks(&runs)[0];
        assert_eq!(c.measured, "no steps to compare at Psi 0.05 0.25 0.45");
    }

    /// The sensor check reads the hip sensors at the NPG's switches: `tuned` keeps their
    /// meaning in a short walk; a PEP sensor on when the swing ends, one off when the stance
    /// ends, or a swing ending far past or short of the AEP threshold fails it.
    #[test]
    fn the_sensor_check_holds_for_tuned_and_fails_each_way_the_meaning_is_lost() {
        let set = ParamSet::named("tuned").unwrap();
        let (_, r) =
            experiment::run(set.clone(), None, &Protocol::constant(0.25, 8.0), |_, _| {}).unwrap();
        let c = sensor_check(&set, &[&r]);
        assert!(c.pass, "{c:?}");
        type Edit = fn(&mut felis_sim::mechanics::MechanicsReport);
        let edits: [Edit; 4] = [
            |m| m.switch_to_e.ip_length = Some(0.85),
            |m| m.switch_to_f.ip_length = Some(0.75),
            |m| m.switch_to_e.ab_length = Some(1.05),
            |m| m.switch_to_e.ab_length = Some(0.85),
        ];
        for edit in edits {
            let mut bad = r.clone();
            edit(&mut bad.mechanics);
            assert!(!sensor_check(&set, &[&bad]).pass, "{:?}", bad.mechanics);
        }
    }

    /// Issue 29's checks judge what they measure: the PEP check passes a sensor silent for
    /// 30 % of stance and active at 90 % of the switches and fails one short either way;
    /// the fibre and range checks follow their shares and ranges; a fallen run fails all.
    #[test]
    fn the_cat_leg_checks_follow_their_measures() {
        let set = ParamSet::named(felis_sim::params::DEFAULT_SET).unwrap();
        let bounds = felis_sim::bounds::Bounds::embedded().unwrap();
        let (_, walk) =
            experiment::run(set.clone(), None, &Protocol::constant(0.25, 8.0), |_, _| {}).unwrap();
        let pass = |r: &Report| cat_leg_checks(&set, &bounds, &[r]).map(|c| c.pass);
        let mut good = walk.clone();
        {
            let m = &mut good.mechanics;
            let pep = m.npg_sensors.get_mut("E/PF").unwrap();
            pep.silent_share = Some(0.30);
            pep.active_at_switch_share = Some(0.90);
            for x in m.muscles.values_mut() {
                x.outside_range_share = 0.04;
            }
            for (j, range) in [("hip", 45.0), ("knee", 50.0), ("ankle", 50.0)] {
                m.joints.get_mut(j).unwrap().range_deg = Some(range);
            }
        }
        assert_eq!(pass(&good)[..3], [true; 3]);
        type Edit = fn(&mut felis_sim::mechanics::MechanicsReport);
        let edits: [(usize, Edit); 5] = [
            (0, |m| {
                m.npg_sensors.get_mut("E/PF").unwrap().silent_share = Some(0.2)
            }),
            (0, |m| {
                m.npg_sensors
                    .get_mut("E/PF")
                    .unwrap()
                    .active_at_switch_share = Some(0.7)
            }),
            (1, |m| {
                m.muscles.get_mut("AB").unwrap().outside_range_share = 0.06
            }),
            (2, |m| {
                m.joints.get_mut("hip").unwrap().range_deg = Some(62.0)
            }),
            (2, |m| {
                m.joints.get_mut("ankle").unwrap().range_deg = Some(20.0)
            }),
        ];
        for (k, edit) in edits {
            let mut bad = good.clone();
            edit(&mut bad.mechanics);
            assert!(!pass(&bad)[k], "check {k} passed {:?}", bad.mechanics);
        }
        let mut fell = good.clone();
        fell.fall_reason = Some(felis_sim::FallReason::HipTooLow);
        fell.fall_time_s = Some(1.0);
        assert_eq!(pass(&fell)[..3], [false; 3]);
    }

    /// The default set's acceptance, in CI: every check holds but the four it is known
    /// to fail (docs/default-set.md), which are listed so that they stay visible.
    #[test]
    fn the_default_set_passes_all_but_its_known_failures() {
        const KNOWN_FAILURES: [&str; 7] = [
            "every fibre within",
            "the NPG's hip sensors keep their meaning",
            "at most 0.15 m/s at Psi 0.05",
            "at least 0.80 m/s at Psi 0.45",
            // Issue 29's checks of a cat's leg, which physio-p10's body cannot pass.
            "the PEP sensor",
            "ranges of motion",
            "no value at the edge",
        ];
        let set = ParamSet::named(felis_sim::params::DEFAULT_SET).unwrap();
        let checks = checks(&set).unwrap();
        assert_eq!(checks.len(), 22);
        for c in &checks {
            let known = KNOWN_FAILURES.iter().any(|k| c.check.starts_with(k));
            assert!(c.pass || known, "{}: {}", c.check, c.measured);
            eprintln!(
                "{} {}: {}",
                if c.pass { "pass" } else { "FAIL (known)" },
                c.check,
                c.measured
            );
        }
        // A broken set fails the checks that hold for the default.
        let spec = checks_fail_count(&ParamSet::named("spec").unwrap());
        assert!(spec >= 12, "the spec set failed only {spec} checks");
    }

    fn checks_fail_count(set: &ParamSet) -> usize {
        checks(set).unwrap().iter().filter(|c| !c.pass).count()
    }
}

//! `felis report`: the study's experiments, run from their protocol files and written to
//! `docs/results/`: every run's figures as JSON, tables and a computed comparison with the
//! study and with cat data as Markdown, and one chart per figure of the study.
//!
//! Everything here is a function of the protocol files and parameter sets: no clocks, no
//! host names, so two runs write the same files.

use crate::study::plot::{self, Band, Chart, Panel, Series, Style};
use anyhow::{Context, Result};
use felis_sim::experiment::{self, Experiment, ParamsSource, Protocol, Report};
use felis_sim::study::{self, cat, STUDY_PSI, STUDY_SPEED};
use felis_sim::{Event, Gait, Leg, ParamSet, Phase, Simulation, Step, MUSCLES};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::json;
use std::fmt::Write as _;
use std::path::Path;

/// Rate of the traces the figures are drawn from (Hz of simulated time).
pub const TRACE_HZ: f64 = 200.0;

/// The NPG neurons of one module, in the order of Fig. 4.
pub const NPG_NEURONS: [&str; 7] = ["H", "Q", "T1", "T2", "IP", "PF", "NF"];

/// Time series of one run, sampled at [`TRACE_HZ`].
#[derive(Debug, Default, Clone)]
pub struct Trace {
    pub t: Vec<f64>,
    pub psi: Vec<f64>,
    pub support_x: Vec<f64>,
    /// Left leg's NPG: module E then F, each in [`NPG_NEURONS`] order.
    pub npg: Vec<[f64; 14]>,
    /// Per leg, the seven activations in `MUSCLES` order.
    pub act: Vec<[[f64; 7]; 2]>,
    /// Per leg, hip, knee, ankle and toe: x relative to the hip, y above the ground (m).
    pub legs: Vec<[[[f64; 2]; 4]; 2]>,
    /// Per leg, hip, knee and ankle angle (deg, extension positive).
    pub q: Vec<[[f64; 3]; 2]>,
    /// NPG phase changes: (t, leg, new phase).
    pub phases: Vec<(f64, Leg, Phase)>,
    /// Times of perturbations.
    pub pushes: Vec<f64>,
}

impl Trace {
    /// A recorder for `experiment::run`.
    fn recorder(sim_names: &[String]) -> (Self, impl FnMut(&mut Trace, &Simulation, &[Event])) {
        let npg: Vec<usize> = ["E", "F"]
            .iter()
            .flat_map(|m| NPG_NEURONS.iter().map(move |n| format!("left/npg/{m}/{n}")))
            .map(|name| {
                sim_names
                    .iter()
                    .position(|n| *n == name)
                    .expect("every NPG neuron is named")
            })
            .collect();
        let mut next = 0.0;
        let record = move |tr: &mut Trace, sim: &Simulation, events: &[Event]| {
            for e in events {
                match *e {
                    Event::Phase { leg, t, phase } => tr.phases.push((t, leg, phase)),
                    Event::Push { t, .. } => tr.pushes.push(t),
                    _ => {}
                }
            }
            if sim.time() + 1e-9 < next {
                return;
            }
            next += 1.0 / TRACE_HZ;
            let o = sim.observe();
            tr.t.push(o.t);
            tr.psi.push(o.psi);
            tr.support_x.push(o.support.x);
            let mut n = [0.0; 14];
            for (k, &i) in npg.iter().enumerate() {
                n[k] = o.neurons[i];
            }
            tr.npg.push(n);
            tr.act.push([0, 1].map(|l| o.legs[l].muscles.map(|m| m.a)));
            tr.legs
                .push([0, 1].map(|l| o.legs[l].points.map(|p| [p[0] - o.hip[0], p[1]])));
            tr.q.push([0, 1].map(|l| o.legs[l].joints.map(f64::to_degrees)));
        };
        (Self::default(), record)
    }

    /// Sample indices within [t0, t1].
    fn window(&self, t0: f64, t1: f64) -> std::ops::Range<usize> {
        self.t.partition_point(|&t| t < t0)..self.t.partition_point(|&t| t <= t1)
    }

    /// Mean forward speed over the `span` seconds before each sample (m/s).
    pub fn mean_speed(&self, span: f64) -> Vec<(f64, f64)> {
        let n = (span * TRACE_HZ).round() as usize;
        (n..self.t.len())
            .map(|i| {
                let (a, b) = (i - n, i);
                (
                    self.t[b],
                    (self.support_x[b] - self.support_x[a]) / (self.t[b] - self.t[a]),
                )
            })
            .collect()
    }
}

/// One finished run of an experiment.
#[derive(Debug, Clone)]
pub struct Run {
    pub protocol: Protocol,
    pub report: Report,
    pub trace: Trace,
    /// The run's gait log (steps, support track).
    pub gait: Gait,
}

/// Run protocols in parallel on all cores, with a progress bar in simulated seconds.
pub fn run_all(jobs: &[(ParamSet, Option<f64>, Protocol)], quiet: bool) -> Result<Vec<Run>> {
    let total: f64 = jobs.iter().map(|j| j.2.duration_s).sum();
    let bar = if quiet {
        indicatif::ProgressBar::hidden()
    } else {
        indicatif::ProgressBar::new(total.ceil() as u64)
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} simulated s ({eta} left)")
            .expect("valid template"),
    );
    let runs = jobs
        .par_iter()
        .map(|(params, dt, protocol)| {
            let names = felis_sim::sim::neuron_names(params)?;
            let (mut trace, mut record) = Trace::recorder(&names);
            let mut last = 0.0;
            let (sim, report) = experiment::run(params.clone(), *dt, protocol, |sim, ev| {
                record(&mut trace, sim, ev);
                if sim.time() - last >= 1.0 {
                    last = sim.time();
                    bar.inc(1);
                }
            })?;
            Ok(Run {
                protocol: protocol.clone(),
                report,
                trace,
                gait: sim.gait().clone(),
            })
        })
        .collect::<Result<Vec<_>>>();
    bar.finish_and_clear();
    runs
}

/// The jobs of an experiment: its runs with their parameter set.
pub fn jobs(e: &Experiment) -> Result<Vec<(ParamSet, Option<f64>, Protocol)>> {
    let params = crate::catalog::experiment_params(&e.params)?;
    Ok(e.runs()
        .into_iter()
        .map(|p| (params.clone(), e.dt_s, p))
        .collect())
}

// ----- Cat reference and the study's figures ---------------------------------------------

/// Halbertsma (1983): cat hind-limb phase durations as linear fits on cycle duration T.
/// Mean of both legs' figures of a run.
fn both(r: &Report, f: impl Fn(&felis_sim::StepFigures) -> f64) -> f64 {
    r.figures.mean_of_legs(f)
}

/// Sweep runs that walked.
fn walked(sweep: &[Run]) -> Vec<&Report> {
    sweep
        .iter()
        .map(|r| &r.report)
        .filter(|r| study::walking(r))
        .collect()
}

/// A reference line over [lo, hi], solid within the fit's range and dashed outside it.
fn reference(label: &str, f: fn(f64) -> f64, lo: f64, hi: f64, color: usize) -> Vec<Series> {
    let (a, b) = cat::T_RANGE;
    let line = |x0: f64, x1: f64| {
        (0..=20)
            .map(|i| x0 + (x1 - x0) * i as f64 / 20.0)
            .map(|x| (x, f(x)))
            .collect()
    };
    let mut out = Vec::new();
    if lo < a {
        out.push(Series::unlabelled(
            line(lo, a.min(hi)),
            Style::Dashed,
            color,
        ));
    }
    if hi > a {
        out.push(Series::new(
            label,
            line(a.max(lo), b.min(hi)),
            Style::Line,
            color,
        ));
    }
    out
}

/// The cycle durations the panels against T show (s): the cat data's range and below.
const CAT_AXIS_S: (f64, f64) = (0.4, 1.2);

/// One of Halbertsma's fits on a panel: its label, the fit of T, its colour.
type CatFit<'a> = (&'a str, fn(f64) -> f64, usize);

/// A panel against the cycle duration T with Halbertsma's fits drawn over
/// [`CAT_AXIS_S`], its x range.
fn with_cat_fits(mut p: Panel, fits: &[CatFit]) -> Panel {
    let (lo, hi) = CAT_AXIS_S;
    for &(label, f, color) in fits {
        p.series.extend(reference(label, f, lo, hi, color));
    }
    p.x_range = Some((lo, hi));
    p
}

pub fn fig11(sweep: &[Run]) -> Chart {
    let mut p = Panel::new(
        "Psi vs speed",
        "descending drive Psi",
        "forward speed (m/s)",
    );
    p.bands.push(Band {
        label: "study: 0.15-0.80 m/s over Psi 0.05-0.45".into(),
        x: STUDY_PSI,
        y: STUDY_SPEED,
        color: 7,
    });
    let pts = |keep: &dyn Fn(&Report) -> bool| {
        sweep
            .iter()
            .map(|r| &r.report)
            .filter(|r| keep(r))
            .map(|r| (r.psi, r.figures.speed_m_s))
            .collect::<Vec<_>>()
    };
    p = p.with(Series::new(
        "Felis, walking (30 s runs)",
        pts(&study::walking),
        Style::LineMarkers,
        0,
    ));
    for (label, keep, color) in [
        (
            "Felis, not alternating",
            &(|r: &Report| !r.fallen && !study::walking(r)) as &dyn Fn(&Report) -> bool,
            1,
        ),
        ("Felis, fell", &|r: &Report| r.fallen, 3),
    ] {
        let v = pts(keep);
        if !v.is_empty() {
            p = p.with(Series::new(label, v, Style::Markers, color));
        }
    }
    p.x_range = Some((0.0, 0.6));
    p.y_range = Some((0.0, 0.9));
    Chart {
        title: "Fig. 11: walking speed against Psi".into(),
        rows: 1,
        cols: 1,
        panels: vec![p],
        size: (800, 560),
    }
}

pub fn fig12(sweep: &[Run]) -> Chart {
    let w = walked(sweep);
    let by = |x: fn(&Report) -> f64, y: fn(&felis_sim::StepFigures) -> f64| -> Vec<(f64, f64)> {
        w.iter().map(|r| (x(r), both(r, y))).collect()
    };
    let speed = |r: &Report| r.figures.speed_m_s;
    let period = |r: &Report| both(r, |f| f.period_s);
    let a = Panel::new("(a) against speed", "forward speed (m/s)", "duration (s)")
        .with(Series::new(
            "stance",
            by(speed, |f| f.stance_s),
            Style::LineMarkers,
            0,
        ))
        .with(Series::new(
            "swing",
            by(speed, |f| f.swing_s),
            Style::LineMarkers,
            1,
        ));
    let b = with_cat_fits(
        Panel::new(
            "(b) against cycle duration T, with cat data",
            "cycle duration T (s)",
            "duration (s)",
        )
        .with(Series::new(
            "Felis stance",
            by(period, |f| f.stance_s),
            Style::Markers,
            0,
        ))
        .with(Series::new(
            "Felis swing",
            by(period, |f| f.swing_s),
            Style::Markers,
            1,
        )),
        &[
            ("cat stance (Halbertsma 1983)", cat::stance, 0),
            ("cat swing (Halbertsma 1983)", cat::swing, 1),
        ],
    );
    Chart {
        title:
            "Fig. 12: stance and swing durations (dashed: cat fit extrapolated below T = 0.57 s)"
                .into(),
        rows: 1,
        cols: 2,
        panels: vec![a, b],
        size: (1200, 520),
    }
}

pub fn fig13(sweep: &[Run]) -> Chart {
    let w = walked(sweep);
    let pts = |x: fn(&Report) -> f64, y: fn(&Report) -> f64| -> Vec<(f64, f64)> {
        w.iter().map(|r| (x(r), y(r))).collect()
    };
    let speed = |r: &Report| r.figures.speed_m_s;
    let period = |r: &Report| both(r, |f| f.period_s);
    let duty = |r: &Report| both(r, |f| f.duty);
    let a = Panel::new("(a) step period", "forward speed (m/s)", "period (s)").with(Series::new(
        "Felis",
        pts(speed, period),
        Style::LineMarkers,
        0,
    ));
    let b = Panel::new(
        "(b) duty ratio",
        "forward speed (m/s)",
        "duty ratio (stance / period)",
    )
    .with(Series::new(
        "Felis",
        pts(speed, duty),
        Style::LineMarkers,
        2,
    ));
    let c = with_cat_fits(
        Panel::new(
            "(c) duty ratio against T, with cat data",
            "cycle duration T (s)",
            "duty ratio",
        )
        .with(Series::new("Felis", pts(period, duty), Style::Markers, 2)),
        &[("cat (Halbertsma 1983)", cat::duty, 7)],
    );
    Chart {
        title: "Fig. 13: step period and duty ratio".into(),
        rows: 1,
        cols: 3,
        panels: vec![a, b, c],
        size: (1500, 500),
    }
}

pub fn fig14(sweep: &[Run]) -> Chart {
    let w = walked(sweep);
    let cm = |y: fn(&felis_sim::StepFigures) -> f64| -> Vec<(f64, f64)> {
        w.iter()
            .map(|r| (r.figures.speed_m_s, 100.0 * both(r, y)))
            .collect()
    };
    let p = Panel::new(
        "toe position relative to the hip",
        "forward speed (m/s)",
        "toe x relative to hip (cm, + rostral)",
    )
    .with(Series::new(
        "AEP (touch-down)",
        cm(|f| f.aep_m),
        Style::LineMarkers,
        0,
    ))
    .with(Series::new(
        "PEP (lift-off)",
        cm(|f| f.pep_m),
        Style::LineMarkers,
        3,
    ))
    .with(Series::new(
        "support length AEP - PEP",
        cm(|f| f.support_length_m),
        Style::Dashed,
        7,
    ));
    Chart {
        title: "Fig. 14: AEP and PEP against speed".into(),
        rows: 1,
        cols: 1,
        panels: vec![p],
        size: (800, 560),
    }
}

/// Speed over time with the Psi schedule (Fig. 9), or the perturbation run.
pub fn speed_chart(run: &Run, title: &str) -> Chart {
    let tr = &run.trace;
    let mut speed = Panel::new("forward speed", "time (s)", "speed (m/s)").with(Series::new(
        "mean over the last second",
        tr.mean_speed(1.0),
        Style::Line,
        0,
    ));
    let (_, (y0, y1)) = speed.ranges();
    for (i, &t) in tr.pushes.iter().enumerate() {
        let mark = vec![(t, y0), (t, y1)];
        speed.series.push(match i {
            0 => Series::new("perturbation", mark, Style::Dashed, 3),
            _ => Series::unlabelled(mark, Style::Dashed, 3),
        });
    }
    let mut psi = Panel::new("descending drive", "time (s)", "Psi").with(Series::new(
        "Psi",
        tr.t.iter().copied().zip(tr.psi.iter().copied()).collect(),
        Style::Line,
        1,
    ));
    psi.y_range = Some((0.0, 0.5));
    Chart {
        title: title.into(),
        rows: 2,
        cols: 1,
        panels: vec![speed, psi],
        size: (1000, 640),
    }
}

/// The left leg's first NPG cycle (E onset to the next E onset) starting after `after`.
pub fn npg_cycle(run: &Run, after: f64) -> Option<(f64, f64)> {
    let onsets: Vec<f64> = run
        .trace
        .phases
        .iter()
        .filter(|(t, leg, ph)| *leg == Leg::Left && *ph == Phase::E && *t >= after)
        .map(|p| p.0)
        .collect();
    (onsets.len() >= 2).then(|| (onsets[0], onsets[1]))
}

/// The left leg's first step (touch-down to touch-down) starting after `after`.
pub fn step_cycle(run: &Run, after: f64) -> Option<(f64, Step)> {
    run.gait
        .steps(0)
        .iter()
        .find(|s| s.t_start >= after)
        .map(|s| (s.t_start, *s))
}

/// The study's figures show a settled cycle: the first after this time (s).
pub const CYCLE_AFTER_S: f64 = 10.0;

pub fn fig4(run: &Run) -> Option<Chart> {
    fig4_after(run, CYCLE_AFTER_S)
}

fn fig4_after(run: &Run, after: f64) -> Option<Chart> {
    let (t0, t1) = npg_cycle(run, after)?;
    let tr = &run.trace;
    let idx = tr.window(t0, t1);
    let panel = |m: usize, name: &str| {
        let mut p = Panel::new(format!("module {name}"), "time from E onset (s)", "output");
        for (k, n) in NPG_NEURONS.iter().enumerate() {
            let pts = idx
                .clone()
                .map(|i| (tr.t[i] - t0, tr.npg[i][7 * m + k]))
                .collect();
            p.series.push(Series::new(*n, pts, Style::Line, k));
        }
        p.x_range = Some((0.0, t1 - t0));
        p
    };
    Some(Chart {
        title: format!(
            "Fig. 4: NPG activity of the left leg over one cycle (Psi {:.2}, {:.3} s)",
            run.report.psi,
            t1 - t0
        ),
        rows: 2,
        cols: 1,
        panels: vec![panel(0, "E (extensor)"), panel(1, "F (flexor)")],
        size: (1000, 760),
    })
}

/// Stick diagram every 20 ms of one step, and the seven activations below.
pub fn fig10(slow: &Run, fast: &Run) -> Option<Chart> {
    fig10_after(slow, fast, CYCLE_AFTER_S)
}

fn fig10_after(slow: &Run, fast: &Run, after: f64) -> Option<Chart> {
    let mut sticks = Vec::new();
    let mut acts = Vec::new();
    for run in [slow, fast] {
        let (t0, step) = step_cycle(run, after)?;
        let tr = &run.trace;
        let t_lo = t0 + step.figures.stance_s;
        let t1 = t0 + step.figures.period_s;
        let idx = tr.window(t0, t1);
        let title = format!(
            "Psi {:.2}, {:.2} m/s",
            run.report.psi, run.report.figures.speed_m_s
        );
        let mut p = Panel::new(
            format!("{title}: left leg every 20 ms"),
            "x relative to hip (m)",
            "height (m)",
        );
        let every = (0.02 * TRACE_HZ).round() as usize;
        let (mut first_st, mut first_sw) = (true, true);
        for i in idx.clone().step_by(every) {
            let pts: Vec<(f64, f64)> = tr.legs[i][0].iter().map(|q| (q[0], q[1])).collect();
            let stance = tr.t[i] < t_lo;
            let first = if stance { &mut first_st } else { &mut first_sw };
            let color = if stance { 0 } else { 1 };
            p.series.push(if std::mem::take(first) {
                Series::new(
                    if stance { "stance" } else { "swing" },
                    pts,
                    Style::Line,
                    color,
                )
            } else {
                Series::unlabelled(pts, Style::Line, color)
            });
        }
        // About equal metres per pixel on both axes at this chart size.
        p.x_range = Some((-0.17, 0.13));
        p.y_range = Some((-0.01, 0.21));
        sticks.push(p);
        let mut a = Panel::new(
            format!("{title}: activations"),
            "time from touch-down (s)",
            "activation",
        );
        for (k, m) in MUSCLES.iter().enumerate() {
            let pts = idx
                .clone()
                .map(|i| (tr.t[i] - t0, tr.act[i][0][k]))
                .collect();
            a.series.push(Series::new(*m, pts, Style::Line, k));
        }
        a.bands.push(Band {
            label: "stance".into(),
            x: (0.0, t_lo - t0),
            y: (0.0, 1.0),
            color: 7,
        });
        a.x_range = Some((0.0, t1 - t0));
        a.y_range = Some((0.0, 1.05));
        acts.push(a);
    }
    let mut panels = sticks;
    panels.extend(acts);
    Some(Chart {
        title: "Fig. 10: one step of the left leg, slow and fast".into(),
        rows: 2,
        cols: 2,
        panels,
        size: (1200, 900),
    })
}

/// NPG phase of both legs over time, with the oscillator-type NPG.
pub fn oscillator_chart(run: &Run) -> Chart {
    let tr = &run.trace;
    let mut p = Panel::new(
        "NPG phase (E = 1, F = 0; right leg offset by 1.5)",
        "time (s)",
        "phase",
    );
    for (leg, off, color) in [(Leg::Left, 0.0, 0), (Leg::Right, 1.5, 1)] {
        let mut pts = Vec::new();
        let mut level = off + 1.0; // both start in E
        pts.push((0.0, level));
        for &(t, l, ph) in &tr.phases {
            if l == leg {
                pts.push((t, level));
                level = off + if ph == Phase::E { 1.0 } else { 0.0 };
                pts.push((t, level));
            }
        }
        pts.push((
            run.report
                .duration_s
                .min(tr.t.last().copied().unwrap_or(0.0)),
            level,
        ));
        p.series
            .push(Series::new(leg.name(), pts, Style::Line, color));
    }
    p.y_range = Some((-0.2, 3.0));
    let speed = Panel::new("forward speed", "time (s)", "speed (m/s)").with(Series::new(
        "mean over the last second",
        tr.mean_speed(1.0),
        Style::Line,
        2,
    ));
    Chart {
        title: "Oscillator-type NPG without sensory feedback: rhythm and walking".into(),
        rows: 2,
        cols: 1,
        panels: vec![p, speed],
        size: (1000, 640),
    }
}

// ----- Derived measurements ---------------------------------------------------------------

/// The NPG rhythm of one leg over [t0, end]: phase durations between transitions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Rhythm {
    pub transitions: usize,
    pub mean_e_s: Option<f64>,
    pub mean_f_s: Option<f64>,
    pub period_s: Option<f64>,
}

pub fn rhythm(run: &Run, leg: Leg, t0: f64) -> Rhythm {
    let ts: Vec<(f64, Phase)> = run
        .trace
        .phases
        .iter()
        .filter(|p| p.1 == leg && p.0 >= t0)
        .map(|p| (p.0, p.2))
        .collect();
    let mean_of = |ph: Phase| {
        let d: Vec<f64> = ts
            .windows(2)
            .filter(|w| w[0].1 == ph)
            .map(|w| w[1].0 - w[0].0)
            .collect();
        (!d.is_empty()).then(|| d.iter().sum::<f64>() / d.len() as f64)
    };
    let (e, f) = (mean_of(Phase::E), mean_of(Phase::F));
    Rhythm {
        transitions: ts.len(),
        mean_e_s: e,
        mean_f_s: f,
        period_s: e.zip(f).map(|(e, f)| e + f),
    }
}

/// The oscillator experiment's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OscillatorResult {
    pub since_s: f64,
    pub left: Rhythm,
    pub right: Rhythm,
    /// Fraction of the time both legs' NPGs are in the same phase.
    pub same_phase_fraction: f64,
    pub fallen: bool,
    pub fall_time_s: Option<f64>,
    pub speed_m_s: f64,
}

pub fn oscillator_result(run: &Run) -> OscillatorResult {
    let since = 2.0;
    let end = run.trace.t.last().copied().unwrap_or(0.0);
    // Phase of each leg at time t from its transitions (both start in E).
    let phase_at = |leg: Leg, t: f64| {
        run.trace
            .phases
            .iter()
            .rev()
            .find(|p| p.1 == leg && p.0 <= t)
            .map_or(Phase::E, |p| p.2)
    };
    let samples: Vec<f64> = run
        .trace
        .t
        .iter()
        .copied()
        .filter(|&t| t >= since)
        .collect();
    let same = samples
        .iter()
        .filter(|&&t| phase_at(Leg::Left, t) == phase_at(Leg::Right, t))
        .count();
    OscillatorResult {
        since_s: since,
        left: rhythm(run, Leg::Left, since),
        right: rhythm(run, Leg::Right, since),
        same_phase_fraction: same as f64 / samples.len().max(1) as f64,
        fallen: run.report.fallen,
        fall_time_s: run.report.fall_time_s,
        speed_m_s: run.gait.speed(since.min(end), end),
    }
}

/// The response to one perturbation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PushResponse {
    pub t_s: f64,
    pub body: String,
    pub push: felis_sim::Push,
    /// Mean speed over the 5 s before (m/s).
    pub speed_before_m_s: f64,
    /// Extremes of the 1 s mean speed in the 3 s after.
    pub speed_after_min_m_s: f64,
    pub speed_after_max_m_s: f64,
    /// When the 1 s mean speed is back within 5% of the speed before, for good (s after the
    /// push); None: not within the run.
    pub recovery_s: Option<f64>,
    /// Phase lag over 2-8 s after the push.
    pub phase_lag_after: Option<f64>,
    pub fallen: bool,
}

pub fn push_responses(run: &Run) -> Vec<PushResponse> {
    let mean = run.trace.mean_speed(1.0);
    let end = run.trace.t.last().copied().unwrap_or(0.0);
    let pushes = &run.protocol.perturbations;
    pushes
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let t = p.t_s;
            let next = pushes.get(i + 1).map_or(end, |q| q.t_s).min(end);
            let before = run.gait.speed(t - 5.0, t);
            let after: Vec<f64> = mean
                .iter()
                .filter(|(s, _)| *s > t && *s <= t + 3.0)
                .map(|q| q.1)
                .collect();
            let off = |v: f64| (v - before).abs() > 0.05 * before.abs();
            let last_off = mean
                .iter()
                .rev()
                .find(|(s, v)| *s > t && *s < next && off(*v))
                .map(|q| q.0);
            let recovery_s = match last_off {
                None => Some(0.0),
                // Back for good only if it stays within for at least 2 s before the next push.
                Some(s) if s + 2.0 <= next => Some(s - t),
                Some(_) => None,
            };
            PushResponse {
                t_s: t,
                body: p.body.clone(),
                push: p.push,
                speed_before_m_s: before,
                speed_after_min_m_s: after.iter().copied().fold(f64::INFINITY, f64::min),
                speed_after_max_m_s: after.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                recovery_s,
                phase_lag_after: run.gait.phase_lag(t + 2.0, (t + 8.0).min(next)),
                fallen: run.report.fall_time_s.is_some_and(|f| f >= t && f < next),
            }
        })
        .collect()
}

/// One of the study's findings (spec section 6), checked against Felis's numbers.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Finding {
    pub finding: &'static str,
    pub felis: String,
    pub verdict: Verdict,
    /// The objective terms of a search that would fit this finding directly (see
    /// [`basis`]): a verdict on a fitted quantity is no evidence for the model.
    pub bears_on: &'static [&'static str],
}

/// How each shipped set was searched. A set made by `felis tune` names its shipped space,
/// whose objective's nonzero weights are what it fitted (`swing_floor` and `aep_floor`
/// stand for `steps` with `step_quality`: swing >= 0.12 s, AEP >= +2 cm); `tuned`, made
/// before `felis tune`, lists its terms by hand. docs/tuning.md and each set's search
/// report.
enum Search {
    Space(&'static str),
    Before(&'static str, &'static [&'static str]),
}

const SEARCHES: &[(&str, Search)] = &[
    (
        "tuned",
        Search::Before(
            "an evolution strategy before felis tune, docs/tuning.md",
            &[
                "alternation",
                "speed",
                "monotonic",
                "clearance",
                "swing_floor",
                "aep_floor",
            ],
        ),
    ),
    ("spec-tuned-s1", Search::Space("space")),
    ("spec-tuned-w1", Search::Space("space-walk")),
    ("physio-p1", Search::Space("space-physio")),
    ("physio-p3", Search::Space("space-physio3")),
    ("physio-p9", Search::Space("space-physio9")),
    ("physio-p10", Search::Space("space-physio10")),
];

impl Search {
    /// Where the set came from, and the objective terms it fitted.
    fn fitted(&self) -> (String, Vec<&'static str>) {
        match self {
            Search::Before(by, terms) => (by.to_string(), terms.to_vec()),
            Search::Space(name) => {
                let space = crate::tuning::tune::Space::load(Some(name))
                    .expect("every shipped space loads (a unit test of tune.rs)");
                let o = &space.objective;
                let mut terms: Vec<&str> = o
                    .weights
                    .named()
                    .filter(|(_, w)| *w > 0.0)
                    .map(|(n, _)| n)
                    .collect();
                if o.step_quality && terms.contains(&"steps") {
                    terms.extend(["swing_floor", "aep_floor"]);
                }
                (space.origin, terms)
            }
        }
    }
}

/// What each shipped set's search fitted, for results.md.
pub(crate) fn search_objectives_text() -> String {
    let sets: Vec<String> = SEARCHES
        .iter()
        .map(|(set, search)| {
            let (origin, terms) = search.fitted();
            format!("`{set}` ({origin}): {}", terms.join(", "))
        })
        .collect();
    format!(
        "The last column reads the objective of the search that made the set: a finding it bears on is fitted, not evidence for the model. What each shipped set's search fitted: {}. So the cat comparisons are fitted for `spec-tuned-s1` and `spec-tuned-w1` (their spaces weigh `cat`), the toe's swing height for `physio-p3`, `physio-p9` and `physio-p10` (`swing_height`), and for every set the toe's time on the ground in the flexor phase, which sets the lift-off (`clearance`; `physio-p10`'s search also weighs the lift-off itself, `lift_off`); the searches of `physio-p9` and `physio-p10` also weigh the fibres' operating range (`operating_length`) and the meaning of the NPG's hip sensors (`sensor_meaning`), two acceptance checks that are neither cat data nor a trend of the study; no search of the `physio` sets weighs the study's trends or cat data. The searches that made no shipped set weigh the objective of server/tune/space-physio2.json too, `swing_height` included: the relaxation study's (docs/relaxation/*.json, docs/relaxation.md) and the fourth to eighth physiological searches (server/tune/space-physio4.json, space-physio5.json, space-physio6.json, space-physio7.json and space-physio8.json, which also weigh `clearance` and `psi_steps` more, the fifth to seventh their Psi steps at 4 phases of the cycle and the eighth at 12, the sixth and seventh the fibres' operating range, the seventh the meaning of the NPG's hip sensors); `physio-p10`'s, the tenth (server/tune/space-physio10.json), is the ninth's objective from `physio-p9` with the lift-off after the switch to F weighed for itself and its Psi steps at 16 phases, stopped after 10 of its 30 generations; the first search on the cat's leg (server/tune/space-catleg1.json) weighs the tenth's objective on a lighter protocol, made no shipped set and was stopped after 19 generations (docs/cat-leg.md); a set from any of them has its toe's swing height and lift-off fitted.\n",
        sets.join("; ")
    )
}

/// Whether a finding was fitted by the search that made `set`, or emerged (held out).
pub fn basis(set: &str, f: &Finding) -> String {
    fitted_by(set, f.bears_on)
}

/// Whether the search that made `set` fitted any of the objective terms `bears_on`.
fn fitted_by(set: &str, bears_on: &[&str]) -> String {
    let Some((_, search)) = SEARCHES.iter().find(|(n, _)| *n == set) else {
        return "unknown (no record of the search that made this set)".into();
    };
    let (_, terms) = search.fitted();
    let fitted: Vec<&str> = bears_on
        .iter()
        .copied()
        .filter(|p| terms.contains(p))
        .collect();
    if fitted.is_empty() {
        "emergent (held out)".into()
    } else {
        format!("fitted ({})", fitted.join(", "))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Reproduced,
    Partly,
    NotReproduced,
}

impl Verdict {
    fn text(self) -> &'static str {
        match self {
            Verdict::Reproduced => "reproduced",
            Verdict::Partly => "partly reproduced",
            Verdict::NotReproduced => "not reproduced",
        }
    }
}

/// Relative change from the first to the last value.
fn rel_change(v: &[f64]) -> f64 {
    match (v.first(), v.last()) {
        (Some(a), Some(b)) if *a != 0.0 => (b - a) / a.abs(),
        _ => 0.0,
    }
}

/// Whether each value is below the previous one (`down`) or above it, allowing `tol`.
fn monotonic(v: &[f64], down: bool, tol: f64) -> bool {
    v.windows(2).all(|w| {
        if down {
            w[1] <= w[0] + tol
        } else {
            w[1] >= w[0] - tol
        }
    })
}

/// Sweep runs inside the study's Psi range.
fn in_study(sweep: &[Run]) -> Vec<&Run> {
    sweep
        .iter()
        .filter(|r| r.report.psi >= STUDY_PSI.0 - 1e-9 && r.report.psi <= STUDY_PSI.1 + 1e-9)
        .collect()
}

/// The sweep's runs inside the study's Psi range and their figures, in Psi order: what the
/// findings on the sweep read.
struct StudySweep<'a> {
    /// Every run inside the range, and those that did not fall.
    rep: Vec<&'a Report>,
    ok: Vec<&'a Report>,
    /// Per run that did not fall, the mean of both legs.
    speed: Vec<f64>,
    stance: Vec<f64>,
    swing: Vec<f64>,
    period: Vec<f64>,
    duty: Vec<f64>,
    aep: Vec<f64>,
    pep: Vec<f64>,
}

impl<'a> StudySweep<'a> {
    fn new(sweep: &'a [Run]) -> Self {
        let rep: Vec<&Report> = in_study(sweep).into_iter().map(|r| &r.report).collect();
        let ok: Vec<&Report> = rep.iter().copied().filter(|r| !r.fallen).collect();
        let f = |g: fn(&felis_sim::StepFigures) -> f64| ok.iter().map(|r| both(r, g)).collect();
        Self {
            speed: ok.iter().map(|r| r.figures.speed_m_s).collect(),
            stance: f(|s| s.stance_s),
            swing: f(|s| s.swing_s),
            period: f(|s| s.period_s),
            duty: f(|s| s.duty),
            aep: f(|s| s.aep_m),
            pep: f(|s| s.pep_m),
            rep,
            ok,
        }
    }

    /// The speed at the slowest and the fastest Psi that did not fall.
    fn speed_ends(&self) -> (f64, f64) {
        (
            self.speed.first().copied().unwrap_or(0.0),
            self.speed.last().copied().unwrap_or(0.0),
        )
    }
}

/// The study's findings, one function each, against the report's runs.
pub fn findings(sweep: &[Run], fig9: &Run, perturb: &[PushResponse]) -> Vec<Finding> {
    let s = StudySweep::new(sweep);
    [
        Some(alternation(&s)),
        Some(speed_range(&s)),
        saturation(sweep, &s),
        speed_follows_psi(fig9),
        Some(swing_constant(&s)),
        Some(stance_period_duty_fall(&s)),
        Some(aep_pep(&s)),
        cat_stance(&s),
        push_recovery(perturb),
    ]
    .into_iter()
    .flatten()
    .collect()
}

/// 1. Stable alternating stepping.
fn alternation(s: &StudySweep) -> Finding {
    let lags: Vec<f64> = s.ok.iter().filter_map(|r| r.figures.phase_lag).collect();
    let alternating = lags
        .iter()
        .filter(|l| study::alternating(Some(**l)))
        .count();
    Finding {
        bears_on: &["alternation"],
        finding: "stable alternating stepping, emergent (no inter-leg coupling)",
        felis: format!(
            "{} of {} runs over Psi {:.2}-{:.2} walked the whole {:.0} s without falling; phase lag {} (0.5 = alternation)",
            s.ok.len(),
            s.rep.len(),
            STUDY_PSI.0,
            STUDY_PSI.1,
            s.rep.first().map_or(0.0, |r| r.duration_s),
            span(&lags, 2),
        ),
        verdict: if s.ok.len() == s.rep.len() && alternating == s.rep.len() {
            Verdict::Reproduced
        } else if alternating > 0 {
            Verdict::Partly
        } else {
            Verdict::NotReproduced
        },
    }
}

/// 2. Speed range and trend.
fn speed_range(s: &StudySweep) -> Finding {
    let rising = monotonic(&s.speed, false, 0.0);
    let (v0, v1) = s.speed_ends();
    let in_range = (v0 - STUDY_SPEED.0).abs() <= 0.05 && (v1 - STUDY_SPEED.1).abs() <= 0.08;
    Finding {
        bears_on: &["speed", "monotonic"],
        finding: "Psi 0.05-0.45 gives about 0.15-0.80 m/s, rising with Psi",
        felis: format!(
            "{v0:.2} -> {v1:.2} m/s, {}; the span is {:.0}% of the study's",
            if rising {
                "strictly rising"
            } else {
                "not monotonic"
            },
            100.0 * (v1 - v0) / (STUDY_SPEED.1 - STUDY_SPEED.0)
        ),
        verdict: match (rising, in_range) {
            (true, true) => Verdict::Reproduced,
            (true, false) => Verdict::Partly,
            _ => Verdict::NotReproduced,
        },
    }
}

/// 3. Saturation above 0.45 (when the sweep goes beyond the study's range).
fn saturation(sweep: &[Run], s: &StudySweep) -> Option<Finding> {
    let beyond: Vec<&Report> = sweep
        .iter()
        .map(|r| &r.report)
        .filter(|r| r.psi > STUDY_PSI.1 + 1e-9)
        .collect();
    if beyond.is_empty() {
        return None;
    }
    let (v0, v1) = s.speed_ends();
    let mean_gain = (v1 - v0) / (STUDY_PSI.1 - STUDY_PSI.0);
    let fell: Vec<String> = beyond
        .iter()
        .filter(|r| r.fallen)
        .map(|r| format!("{:.2}", r.psi))
        .collect();
    let walked: Vec<&&Report> = beyond.iter().filter(|r| !r.fallen).collect();
    let gains: Vec<f64> = walked
        .iter()
        .map(|r| (r.figures.speed_m_s - v1) / (r.psi - STUDY_PSI.1))
        .collect();
    let saturates = !gains.is_empty() && gains.iter().all(|g| *g < 0.5 * mean_gain);
    Some(Finding {
        bears_on: &[],
        finding: "above Psi 0.45 the speed saturates slightly above 0.8 m/s",
        felis: format!(
            "{}{}; mean gain over the study's range {mean_gain:.2} m/s per unit Psi",
            walked
                .iter()
                .map(|r| {
                    let lag = r.figures.phase_lag.unwrap_or(f64::NAN);
                    let gait = if study::alternating(Some(lag)) {
                        "alternating"
                    } else {
                        "not alternating"
                    };
                    format!(
                        "Psi {:.2}: {:.2} m/s (phase lag {lag:.2}, {gait})",
                        r.psi, r.figures.speed_m_s
                    )
                })
                .collect::<Vec<_>>()
                .join(", "),
            if fell.is_empty() {
                String::new()
            } else {
                format!("; fell at Psi {}", fell.join(", "))
            },
        ),
        verdict: if saturates && fell.is_empty() && v1 > 0.75 {
            Verdict::Reproduced
        } else if saturates {
            Verdict::Partly
        } else {
            Verdict::NotReproduced
        },
    })
}

/// 4. Fig. 9: speed follows Psi up and down.
fn speed_follows_psi(fig9: &Run) -> Option<Finding> {
    let seg = fig9.report.segments.as_ref()?;
    let follows = seg.windows(2).all(|w| {
        let (dpsi, dv) = (
            w[1].psi - w[0].psi,
            w[1].figures.speed_m_s - w[0].figures.speed_m_s,
        );
        dpsi * dv > 0.0
    });
    Some(Finding {
        bears_on: &["speed", "monotonic"],
        finding: "raising or lowering Psi during a run raises or lowers the speed (Fig. 9)",
        felis: format!(
            "{}{}",
            seg.iter()
                .map(|s| format!("Psi {:.2}: {:.2} m/s", s.psi, s.figures.speed_m_s))
                .collect::<Vec<_>>()
                .join(", "),
            fig9.report
                .fall_time_s
                .map_or(String::new(), |t| format!("; fell at {t:.1} s"))
        ),
        verdict: if follows && !fig9.report.fallen {
            Verdict::Reproduced
        } else {
            Verdict::NotReproduced
        },
    })
}

/// 5. Swing about constant while stance changes.
fn swing_constant(s: &StudySweep) -> Finding {
    let (ds, dw) = (rel_change(&s.stance), rel_change(&s.swing));
    Finding {
        bears_on: &["swing_floor", "cat"],
        finding: "swing duration about constant with speed",
        felis: format!(
            "swing {} s ({:+.0}%) while stance changes {:+.0}%",
            span(&s.swing, 3),
            100.0 * dw,
            100.0 * ds
        ),
        verdict: if dw.abs() <= 0.2 && dw.abs() < 0.5 * ds.abs() {
            Verdict::Reproduced
        } else if dw.abs() < ds.abs() {
            Verdict::Partly
        } else {
            Verdict::NotReproduced
        },
    }
}

/// 6. Stance, period and duty fall as speed rises (Figs. 12-13).
fn stance_period_duty_fall(s: &StudySweep) -> Finding {
    let falls = |v: &[f64]| monotonic(v, true, 0.002) && rel_change(v) < 0.0;
    Finding {
        bears_on: &["cat", "short_period"],
        finding: "stance duration, step period and duty ratio fall as speed rises (Figs. 12-13)",
        felis: format!(
            "stance {} s, period {} s, duty {}",
            span(&s.stance, 3),
            span(&s.period, 3),
            span(&s.duty, 2)
        ),
        verdict: match [falls(&s.stance), falls(&s.period), falls(&s.duty)]
            .iter()
            .filter(|b| **b)
            .count()
        {
            3 => Verdict::Reproduced,
            0 => Verdict::NotReproduced,
            _ => Verdict::Partly,
        },
    }
}

/// 7. AEP about constant, PEP moving back (Fig. 14).
fn aep_pep(s: &StudySweep) -> Finding {
    let shift = |v: &[f64]| v.last().copied().unwrap_or(0.0) - v.first().copied().unwrap_or(0.0);
    let cm = |v: &[f64]| v.iter().map(|x| 100.0 * x).collect::<Vec<_>>();
    let (da, dp) = (shift(&s.aep), shift(&s.pep));
    Finding {
        bears_on: &["aep_floor", "cat"],
        finding: "AEP about constant; PEP moves backwards as speed rises, so the support length grows (Fig. 14)",
        felis: format!(
            "AEP {} cm ({:+.1} cm), PEP {} cm ({:+.1} cm)",
            span(&cm(&s.aep), 1),
            100.0 * da,
            span(&cm(&s.pep), 1),
            100.0 * dp
        ),
        verdict: if dp < 0.0 && da.abs() <= 0.3 * dp.abs() {
            Verdict::Reproduced
        } else if dp < 0.0 && da.abs() < dp.abs() {
            Verdict::Partly
        } else {
            Verdict::NotReproduced
        },
    }
}

/// 8. Against cats: the study's stance was shorter than the cats' at low speed.
fn cat_stance(s: &StudySweep) -> Option<Finding> {
    let (&t, &st) = (s.period.first()?, s.stance.first()?);
    let (t_fast, st_fast) = (*s.period.last()?, *s.stance.last()?);
    let cat_st = cat::stance(t);
    Some(Finding {
        bears_on: &["cat", "short_period"],
        finding: "known discrepancy: the simulated stance is shorter than in real cats at low speed",
        felis: format!(
            "at the slowest gait (T = {t:.2} s) stance {st:.3} s vs cat {cat_st:.3} s ({:+.0}%); at the fastest (T = {t_fast:.2} s) {st_fast:.3} s vs {:.3} s{}",
            100.0 * (st - cat_st) / cat_st,
            cat::stance(t_fast),
            if t < cat::T_RANGE.0 { " (cat fit extrapolated: Felis cycles are shorter than 0.57 s)" } else { "" }
        ),
        verdict: if st < cat_st { Verdict::Reproduced } else { Verdict::NotReproduced },
    })
}

/// 9. Pushes during steady walking (not a finding of the study; robustness).
fn push_recovery(perturb: &[PushResponse]) -> Option<Finding> {
    if perturb.is_empty() {
        return None;
    }
    let all_recover = perturb.iter().all(|p| !p.fallen && p.recovery_s.is_some());
    Some(Finding {
        bears_on: &["robustness"],
        finding: "(beyond the study) a push on the pelvis during steady walking: the gait recovers",
        felis: perturb
            .iter()
            .map(|p| {
                format!(
                    "{} at {:.0} s: speed {:.2} m/s before, {:.2}-{:.2} after, {}",
                    p.push,
                    p.t_s,
                    p.speed_before_m_s,
                    p.speed_after_min_m_s,
                    p.speed_after_max_m_s,
                    match (p.fallen, p.recovery_s) {
                        (true, _) => "fell".to_string(),
                        (_, Some(r)) => format!("back within 5% after {r:.1} s"),
                        (_, None) => "not back within 5% before the next push".to_string(),
                    }
                )
            })
            .collect::<Vec<_>>()
            .join("; "),
        verdict: if all_recover {
            Verdict::Reproduced
        } else {
            Verdict::NotReproduced
        },
    })
}

fn span(v: &[f64], digits: usize) -> String {
    match (v.first(), v.last()) {
        (Some(a), Some(b)) => format!("{a:.digits$} -> {b:.digits$}"),
        _ => "-".into(),
    }
}

// ----- Writing -----------------------------------------------------------------------------

/// Everything `felis report` computes.
pub struct Results {
    pub sweep: (Experiment, Vec<Run>),
    pub fig9: (Experiment, Run),
    pub perturb: (Experiment, Run),
    pub oscillator: (Experiment, Run),
}

/// Run the four shipped experiments. `params` (a set name or file) replaces the set of
/// every experiment that uses the default one; the oscillator experiment keeps its own,
/// a different NPG.
pub fn compute(quiet: bool, params: Option<ParamsSource>) -> Result<Results> {
    let exps: Vec<Experiment> = ["sweep", "fig9", "perturb", "oscillator"]
        .iter()
        .map(|n| {
            let mut e = crate::catalog::load_experiment(n)?;
            let default = ParamsSource::Named(felis_sim::params::DEFAULT_SET.into());
            if let Some(p) = params.as_ref().filter(|_| e.params == default) {
                e.params = p.clone();
            }
            Ok(e)
        })
        .collect::<Result<_>>()?;
    let mut all = Vec::new();
    let mut counts = Vec::new();
    for e in &exps {
        let j = jobs(e)?;
        counts.push(j.len());
        all.extend(j);
    }
    let mut runs = run_all(&all, quiet)?.into_iter();
    let mut take = |n: usize| runs.by_ref().take(n).collect::<Vec<_>>();
    let sweep = take(counts[0]);
    let mut one = || take(1).pop().expect("one run");
    let (fig9, perturb, oscillator) = (one(), one(), one());
    let mut e = exps.into_iter();
    let mut next = || e.next().expect("four experiments");
    Ok(Results {
        sweep: (next(), sweep),
        fig9: (next(), fig9),
        perturb: (next(), perturb),
        oscillator: (next(), oscillator),
    })
}

/// Write results.json, results.md and the figures into `dir`.
/// `provenance`: what made the report (its default set, overrides and command).
pub fn write(
    r: &Results,
    dir: &Path,
    provenance: &crate::output::provenance::Provenance,
) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let sweep = &r.sweep.1;
    let pushes = push_responses(&r.perturb.1);
    let osc = oscillator_result(&r.oscillator.1);
    let found = findings(sweep, &r.fig9.1, &pushes);
    let exp_json = |e: &Experiment, runs: Vec<&Run>| json!({"protocol": e, "runs": runs.iter().map(|x| &x.report).collect::<Vec<_>>()});
    let results = json!({
        "about": "felis report: every figure of every run; means over the steps after each protocol's warm-up (both legs listed). Regenerate with `felis report`.",
        "provenance": provenance,
        "experiments": {
            "sweep": exp_json(&r.sweep.0, sweep.iter().collect()),
            "fig9": exp_json(&r.fig9.0, vec![&r.fig9.1]),
            "perturb": {"protocol": &r.perturb.0, "runs": [&r.perturb.1.report], "responses": &pushes},
            "oscillator": {"protocol": &r.oscillator.0, "runs": [&r.oscillator.1.report], "rhythm": &osc},
        },
        "cat_reference": {
            "source": "Halbertsma (1983), linear fits on cycle duration T (s)",
            "swing_s": "0.168 + 0.0938 T", "stance_s": "-0.168 + 0.9062 T", "t_range_s": cat::T_RANGE,
        },
        "findings": &found,
    });
    std::fs::write(
        dir.join("results.json"),
        serde_json::to_string_pretty(&results)? + "\n",
    )?;
    std::fs::write(
        dir.join("results.md"),
        markdown(r, &found, &pushes, &osc, provenance),
    )?;
    let mut charts = vec![
        (
            "fig09_speed_psi",
            speed_chart(
                &r.fig9.1,
                "Fig. 9: speed follows Psi raised and lowered in steps",
            ),
        ),
        ("fig11_psi_speed", fig11(sweep)),
        ("fig12_stance_swing", fig12(sweep)),
        ("fig13_period_duty", fig13(sweep)),
        ("fig14_aep_pep", fig14(sweep)),
        (
            "perturb_speed",
            speed_chart(
                &r.perturb.1,
                "Perturbation: pushes on the pelvis at Psi 0.25",
            ),
        ),
        ("oscillator", oscillator_chart(&r.oscillator.1)),
        ("kinematics", super::kinematics::chart(sweep)),
    ];
    let at = |psi: f64| {
        sweep
            .iter()
            .find(|x| (x.report.psi - psi).abs() < 1e-9 && !x.report.fallen)
    };
    if let Some(c) = at(0.25).and_then(fig4) {
        charts.push(("fig04_npg", c));
    }
    let (slow, fast) = fig10_runs(sweep);
    if let Some(c) = slow.zip(fast).and_then(|(s, f)| fig10(s, f)) {
        charts.push(("fig10_stick", c));
    }
    for (stem, c) in &charts {
        plot::save(c, dir, stem)?;
    }
    Ok(())
}

/// The walking sweep runs closest to 0.2 and 0.6 m/s (the study's Fig. 10 speeds).
pub fn fig10_runs(sweep: &[Run]) -> (Option<&Run>, Option<&Run>) {
    let closest = |v: f64| {
        sweep.iter().filter(|r| !r.report.fallen).min_by(|a, b| {
            let d = |r: &Run| (r.report.figures.speed_m_s - v).abs();
            d(a).total_cmp(&d(b))
        })
    };
    (closest(0.2), closest(0.6))
}

fn markdown(
    r: &Results,
    found: &[Finding],
    pushes: &[PushResponse],
    osc: &OscillatorResult,
    provenance: &crate::output::provenance::Provenance,
) -> String {
    let mut m = String::new();
    md_comparison(&mut m, r, found, provenance);
    md_sweep(&mut m, r);
    md_mechanics(&mut m, &r.sweep.1);
    if let Ok(set) = crate::catalog::experiment_params(&r.sweep.0.params) {
        md_sensors(&mut m, &set, &r.sweep.1);
    }
    let _ = writeln!(m, "\n![Fig. 11](fig11_psi_speed.png)\n![Fig. 12](fig12_stance_swing.png)\n![Fig. 13](fig13_period_duty.png)\n![Fig. 14](fig14_aep_pep.png)\n");
    md_fig9(&mut m, r);
    let _ = writeln!(m, "## Figs. 4 and 10: one cycle\n\nFig. 4 shows the left leg's 14 NPG neurons over one NPG cycle at Psi 0.25 (the first E onset after 10 s); Fig. 10 one step (touch-down to touch-down, the first after 10 s) at the sweep runs closest to the study's 0.2 and 0.6 m/s.\n\n![Fig. 4](fig04_npg.png)\n![Fig. 10](fig10_stick.png)\n");
    super::kinematics::markdown(&mut m, &r.sweep.1);
    md_perturbation(&mut m, r, pushes);
    md_oscillator(&mut m, r, osc);
    m
}

/// The header, the provenance and the table of findings with their basis.
fn md_comparison(
    m: &mut String,
    r: &Results,
    found: &[Finding],
    provenance: &crate::output::provenance::Provenance,
) {
    let sweep = &r.sweep.1;
    let _ = writeln!(m, "# Felis results: the study's experiments\n");
    let _ = writeln!(
        m,
        "Made by felis {} (git {}) with `{}`; the default set's hash {}{}.\n",
        provenance.felis,
        provenance.git_revision,
        provenance.command_line.join(" "),
        provenance.params_hash,
        if provenance.set.is_empty() {
            String::new()
        } else {
            format!(", overrides {}", provenance.set.join(" "))
        }
    );
    let _ = writeln!(
        m,
        "Generated by `felis report` from `sim/experiments/*.json` with the `{}` parameter set; do not edit by hand. Figures are means over the steps after each protocol's warm-up, averaged over both legs; the JSON has every leg's figures. Cat reference: Halbertsma (1983), swing = 0.168 + 0.0938 T, stance = -0.168 + 0.9062 T (s), fitted over T in [0.57, 1.91] s.\n",
        r.sweep.0.params
    );
    let _ = writeln!(m, "## Comparison with the study (spec section 6)\n");
    let _ = writeln!(
        m,
        "| finding of the study | Felis | verdict | fitted or emergent |\n|---|---|---|---|"
    );
    for f in found {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} |",
            f.finding,
            f.felis,
            f.verdict.text(),
            basis(sweep.first().map_or("", |x| x.report.params.as_str()), f)
        );
    }
    let _ = writeln!(m, "\n{}", search_objectives_text());
}

/// The sweep's gait table beside the cat fits.
fn md_sweep(m: &mut String, r: &Results) {
    let sweep = &r.sweep.1;
    let _ = writeln!(m, "## Sweep (Figs. 11-14)\n\n{}\n", r.sweep.0.description);
    let _ = writeln!(
        m,
        "| Psi | speed (m/s) | phase lag | steps L/R | stance (s) | swing (s) | period (s) | duty | AEP (cm) | PEP (cm) | cat stance at this T (s) | cat swing (s) | fell at (s) |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for run in sweep {
        let x = &run.report;
        let g = |f: fn(&felis_sim::StepFigures) -> f64| both(x, f);
        let t = g(|s| s.period_s);
        let opt = |v: Option<f64>, d: usize| v.map_or("-".to_string(), |v| format!("{v:.d$}"));
        let _ = writeln!(
            m,
            "| {:.2} | {:.3} | {} | {}/{} | {:.3} | {:.3} | {:.3} | {:.2} | {:+.1} | {:+.1} | {:.3} | {:.3} | {} |",
            x.psi,
            x.figures.speed_m_s,
            opt(x.figures.phase_lag, 2),
            x.figures.legs.left.steps,
            x.figures.legs.right.steps,
            g(|s| s.stance_s),
            g(|s| s.swing_s),
            t,
            g(|s| s.duty),
            100.0 * g(|s| s.aep_m),
            100.0 * g(|s| s.pep_m),
            cat::stance(t),
            cat::swing(t),
            opt(x.fall_time_s, 1),
        );
    }
}

/// Joint-limit shares, peak forces and the swing's lift-off and clearance per Psi.
fn md_mechanics(m: &mut String, sweep: &[Run]) {
    let set = sweep.first().map_or("", |x| x.report.params.as_str());
    let (lift, height) = (
        fitted_by(set, &["clearance", "lift_off"]),
        fitted_by(set, &["swing_height"]),
    );
    let op = felis_sim::bounds::operating_length();
    let (op_lo, op_hi) = (op.lo, op.hi);
    let rom = felis_sim::study::cat::ROM_DEG.map(|(lo, hi)| format!("{lo:.0}-{hi:.0}"));
    let [rom_hip, rom_knee, rom_ankle] = &rom;
    let _ = writeln!(
        m,
        "\nMechanics over the same window (`mechanics` in the JSON): the joint-limit torque impulse as a share of the muscle torque impulse, per joint, the largest force / fmax with its muscle, and the shortest and longest fibre (as a fraction of its optimal length; the bounds file's operating range is {op_lo}-{op_hi}) with their muscles. A stance leg that stands on its joint stop, rather than on its muscles, shows here. Each joint's range of motion (largest minus smallest angle over the window, both legs) beside the cat's in walking: hip {rom_hip}, knee {rom_knee}, ankle {rom_ankle} deg (Prilutsky lab; Brown et al. 2018 at 0.73 m/s: docs/bounds-research.md S4, S6; held out, in no objective). The swing: lift-off after the NPG's switch to F, and the toe's highest point above the ground in the swing (means over both legs' steps). For `{set}` the lift-off is {lift} and the toe clearance {height}.\n\n| Psi | hip limit share | knee limit share | ankle limit share | peak force / fmax | shortest fibre | longest fibre | hip range (deg) | knee range (deg) | ankle range (deg) | lift-off after F onset (ms) | toe clearance (cm) |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for run in sweep {
        let mech = &run.report.mechanics;
        let share = |j: &str| mech.joints.get(j).map_or(0.0, |x| 100.0 * x.limit_share);
        let (worst, peak) = mech
            .muscles
            .iter()
            .map(|(n, x)| (*n, x.peak_force_over_fmax))
            .fold(("-", 0.0), |a, b| if b.1 > a.1 { b } else { a });
        let fibre = |end| {
            mech.extreme_fibre(end)
                .map_or("-".into(), |(n, x)| format!("{x:.2} ({n})"))
        };
        let range = |j: &str| {
            mech.joints
                .get(j)
                .and_then(|x| x.range_deg)
                .map_or("-".into(), |r| format!("{r:.0}"))
        };
        let swing = |f: fn(&felis_sim::StepFigures) -> f64| both(&run.report, f);
        let _ = writeln!(
            m,
            "| {:.2} | {:.0} % | {:.0} % | {:.0} % | {:.2} ({worst}) | {} | {} | {} | {} | {} | {:.0} | {:.1} |",
            run.report.psi,
            share("hip"),
            share("knee"),
            share("ankle"),
            peak,
            fibre(felis_sim::mechanics::Fibre::Shortest),
            fibre(felis_sim::mechanics::Fibre::Longest),
            range("hip"),
            range("knee"),
            range("ankle"),
            1e3 * swing(|s| s.lift_delay_s),
            1e2 * swing(|s| s.clearance_m),
        );
    }
}

/// The NPG's hip sensors at its switches, per Psi, against the meaning Table 3 gives them.
fn md_sensors(m: &mut String, set: &ParamSet, sweep: &[Run]) {
    let near = felis_sim::study::AEP_SENSOR_NEAR;
    let _ = writeln!(
        m,
        "\nThe NPG's hip sensors where it switches phase (`mechanics.switch_to_e`, `switch_to_f`; means over both legs' switches). Table 3 makes PF of E on x_IP a sensor of PEP proximity and NF of F on x_AB the one that ends the swing at the AEP; musculoskeletal.md s3 states what that asks of the body: x_AB reaches 0.9 near the anterior extreme, x_IP exceeds 0.8 and approaches 1.0 near the posterior one. Read here as: when the swing ends, x_IP below its threshold (a PEP sensor on at the AEP signals nothing) and x_AB within {near} above its own; when the stance ends, x_IP at or above its threshold (`felis accept` checks it; `kept` per Psi). The last column counts the stances that ended while the other foot was off the ground (`sole_support`): with the PEP sensor on, a stance ends when Sol's force (NF of E) falls below its threshold, which s3 has happen only as the leg unloads.\n\n| Psi | x_IP when the swing ends | x_AB when the swing ends | x_IP when the stance ends | kept | stances ended as the only support |\n|---|---|---|---|---|---|"
    );
    let opt = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.2}"));
    for run in sweep {
        let mech = &run.report.mechanics;
        let kept = felis_sim::study::sensors_kept(set, mech);
        let _ = writeln!(
            m,
            "| {:.2} | {} | {} | {} | {} | {} of {} |",
            run.report.psi,
            opt(mech.switch_to_e.ip_length),
            opt(mech.switch_to_e.ab_length),
            opt(mech.switch_to_f.ip_length),
            if kept { "yes" } else { "no" },
            mech.switch_to_f.sole_support,
            mech.switch_to_f.switches,
        );
    }
    // Issue 29: each NPG sensor's silent share of its phase, and its state at the switch.
    let names = felis_sim::npg_sensors::NPG_SENSORS.map(|(n, _, _)| n);
    let _ = write!(
        m,
        "\nEach NPG sensory neuron (`mechanics.npg_sensors`): the share of its module's phase it is silent (output below {}), and the share of the switches ending that phase at which it is active. A sensor never silent in its phase is a constant drive, not a sensor.\n\n| Psi |",
        felis_sim::npg_sensors::SILENT_BELOW
    );
    for n in names {
        let _ = write!(m, " {n} silent | {n} active at the switch |");
    }
    let _ = write!(m, "\n|---|{}\n", "---|".repeat(2 * names.len()));
    let pct = |v: Option<f64>| v.map_or("-".into(), |v| format!("{:.0} %", 100.0 * v));
    for run in sweep {
        let sn = &run.report.mechanics.npg_sensors;
        let _ = write!(m, "| {:.2} |", run.report.psi);
        for n in names {
            let s = sn.get(n);
            let _ = write!(
                m,
                " {} | {} |",
                pct(s.and_then(|s| s.silent_share)),
                pct(s.and_then(|s| s.active_at_switch_share))
            );
        }
        let _ = writeln!(m);
    }
}

/// Fig. 9's segments.
fn md_fig9(m: &mut String, r: &Results) {
    let _ = writeln!(m, "## Fig. 9\n\n{}\n", r.fig9.0.description);
    let _ = writeln!(m, "| segment (s) | Psi | speed (m/s) | phase lag | period L (s) | duty L |\n|---|---|---|---|---|---|");
    for s in r.fig9.1.report.segments.iter().flatten() {
        let _ = writeln!(
            m,
            "| {:.0}-{:.0} | {:.2} | {:.3} | {} | {:.3} | {:.2} |",
            s.t_start_s,
            s.t_end_s,
            s.psi,
            s.figures.speed_m_s,
            s.figures
                .phase_lag
                .map_or("-".into(), |l| format!("{l:.2}")),
            s.figures.legs.left.mean.period_s,
            s.figures.legs.left.mean.duty
        );
    }
    let _ = writeln!(m, "\n![Fig. 9](fig09_speed_psi.png)\n");
}

/// The pushes of the perturbation protocol.
fn md_perturbation(m: &mut String, r: &Results, pushes: &[PushResponse]) {
    let _ = writeln!(m, "## Perturbation\n\n{}\n", r.perturb.0.description);
    let _ = writeln!(m, "| push | at (s) | speed before (m/s) | 1 s mean speed in the 3 s after (m/s) | back within 5% after (s) | phase lag 2-8 s after | fell |\n|---|---|---|---|---|---|---|");
    for p in pushes {
        let _ = writeln!(
            m,
            "| {} on {} | {:.1} | {:.3} | {:.3}-{:.3} | {} | {} | {} |",
            p.push,
            p.body,
            p.t_s,
            p.speed_before_m_s,
            p.speed_after_min_m_s,
            p.speed_after_max_m_s,
            p.recovery_s
                .map_or("not within the run".into(), |s| format!("{s:.1}")),
            p.phase_lag_after.map_or("-".into(), |l| format!("{l:.2}")),
            p.fallen
        );
    }
    let _ = writeln!(m, "\n![perturbation](perturb_speed.png)\n");
}

/// The oscillator-type NPG's rhythm and its verdict.
fn md_oscillator(m: &mut String, r: &Results, osc: &OscillatorResult) {
    let _ = writeln!(
        m,
        "## Oscillator-type NPG\n\n{}\n",
        r.oscillator.0.description
    );
    let rh = |x: &Rhythm| {
        format!(
            "{} transitions, E {} s, F {} s, period {} s",
            x.transitions,
            x.mean_e_s.map_or("-".into(), |v| format!("{v:.3}")),
            x.mean_f_s.map_or("-".into(), |v| format!("{v:.3}")),
            x.period_s.map_or("-".into(), |v| format!("{v:.3}"))
        )
    };
    let persists = osc.left.transitions >= 4 && osc.right.transitions >= 4;
    let _ = writeln!(
        m,
        "Since {:.0} s: left {}; right {}. Both legs in the same NPG phase {:.0}% of the time (alternation would give about 0%, in-phase 100%). {} Forward speed {:.2} m/s.\n\nVerdict: {}\n\n![oscillator](oscillator.png)",
        osc.since_s,
        rh(&osc.left),
        rh(&osc.right),
        100.0 * osc.same_phase_fraction,
        match osc.fall_time_s {
            Some(t) => format!("The model fell at {t:.1} s (the traces stop there)."),
            None => "The model did not fall.".into(),
        },
        osc.speed_m_s,
        if persists {
            "a rhythm persists without sensory feedback to the NPG, as in deafferented cats (fictive locomotion)."
        } else {
            "no sustained rhythm without sensory feedback."
        }
    );
}

/// `felis report`'s arguments.
#[derive(clap::Args)]
pub struct ReportArgs {
    /// Output folder.
    #[arg(long, default_value = "docs/results")]
    pub out: std::path::PathBuf,
    /// Parameter set (name or file) for the experiments that use the default set
    /// (sweep, fig9, perturb); the oscillator experiment keeps its own.
    #[arg(long)]
    pub params: Option<String>,
    /// Overrides of that set (as `felis run --set`).
    #[command(flatten)]
    pub set: crate::catalog::SetArgs,
}

/// `felis report`: the shipped experiments with the set (and overrides) asked for,
/// written to `--out`.
pub fn main(a: ReportArgs) -> Result<()> {
    let ReportArgs { out, params, set } = a;
    let params = match (params, set.set.is_empty()) {
        (None, true) => None,
        (Some(name), true) => Some(experiment::ParamsSource::Named(name)),
        (name, false) => {
            let base = name.as_deref().unwrap_or(felis_sim::params::DEFAULT_SET);
            let set = set.apply(crate::catalog::load_params(base)?)?;
            Some(experiment::ParamsSource::Inline(Box::new(set)))
        }
    };
    let results = compute(false, params)?;
    let provenance = crate::output::provenance::Provenance::of(
        &crate::catalog::experiment_params(&results.sweep.0.params)?,
        &set.set,
    );
    write(&results, &out, &provenance)?;
    eprintln!("felis: wrote {}", out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What a set fitted is read from its search space's objective: its nonzero weights,
    /// and the step-quality floors where the space keeps `step_quality`.
    #[test]
    fn a_set_fitted_what_its_space_weighs() {
        assert_eq!(fitted_by("physio-p10", &["lift_off"]), "fitted (lift_off)");
        assert_eq!(
            fitted_by("physio-p9", &["lift_off", "cat"]),
            "emergent (held out)"
        );
        assert_eq!(
            fitted_by("spec-tuned-s1", &["swing_floor", "cat"]),
            "fitted (swing_floor, cat)"
        );
        assert_eq!(
            fitted_by("physio-p1", &["swing_floor"]),
            "emergent (held out)"
        );
        assert_eq!(fitted_by("tuned", &["aep_floor"]), "fitted (aep_floor)");
        assert!(fitted_by("nonesuch", &["speed"]).starts_with("unknown"));
        // The space named for a set is the one its search export names.
        for (set, search) in SEARCHES {
            let (origin, terms) = search.fitted();
            assert!(terms.contains(&"speed"), "{set}: {terms:?}");
            if let Search::Space(name) = search {
                assert_eq!(origin, format!("server/tune/{name}.json"));
                let file = format!("{}/../docs/searches/{set}.json", env!("CARGO_MANIFEST_DIR"));
                let desc = ParamSet::from_json(&std::fs::read_to_string(file).unwrap())
                    .unwrap()
                    .description;
                assert!(desc.contains(&format!("tune/{name}.json")), "{set}: {desc}");
            }
        }
    }

    /// Two short real runs, as a small sweep, plus one with a schedule and a push.
    fn small() -> (Vec<Run>, Run) {
        let params = ParamSet::named("tuned").unwrap();
        let short = |psi: f64| Protocol {
            warmup_s: 2.0,
            ..Protocol::constant(psi, 6.0)
        };
        let mut sched = Protocol {
            psi_schedule: vec![(0.0, 0.1), (3.0, 0.3)],
            ..short(0.1)
        };
        sched.perturbations.push(experiment::TimedPush {
            t_s: 4.0,
            body: "pelvis".into(),
            push: felis_sim::Push::Impulse {
                impulse: [0.3, 0.0],
            },
        });
        let jobs: Vec<_> = [short(0.1), short(0.3), sched]
            .into_iter()
            .map(|p| (params.clone(), None, p))
            .collect();
        let mut runs = run_all(&jobs, true).unwrap();
        let sched = runs.pop().unwrap();
        (runs, sched)
    }

    #[test]
    fn figure_data_follows_the_runs_and_the_references() {
        let (sweep, sched) = small();
        assert!(
            sweep.iter().all(|r| study::walking(&r.report)),
            "the short runs walk"
        );

        // Fig. 11: one point per run at (Psi, speed), the study's range as a band.
        let f11 = fig11(&sweep);
        let p = &f11.panels[0];
        let pts = &p.series("Felis, walking (30 s runs)").unwrap().points;
        assert_eq!(pts.len(), 2);
        for (pt, r) in pts.iter().zip(&sweep) {
            assert_eq!(*pt, (r.report.psi, r.report.figures.speed_m_s));
        }
        assert_eq!((p.bands[0].x, p.bands[0].y), (STUDY_PSI, STUDY_SPEED));

        // Fig. 12 (b): Felis at (T, stance); the cat lines are Halbertsma's fits, solid
        // over their range only.
        let f12 = fig12(&sweep);
        let b = &f12.panels[1];
        let st = &b.series("Felis stance").unwrap().points;
        let r0 = &sweep[0].report;
        assert_eq!(st[0], (both(r0, |f| f.period_s), both(r0, |f| f.stance_s)));
        let cat_st = b.series("cat stance (Halbertsma 1983)").unwrap();
        assert_eq!(cat_st.style, Style::Line);
        for &(t, v) in &cat_st.points {
            assert!(t >= cat::T_RANGE.0 - 1e-12 && (v - (-0.168 + 0.9062 * t)).abs() < 1e-12);
        }
        let cat_sw = b.series("cat swing (Halbertsma 1983)").unwrap();
        assert!((cat_sw.points[0].1 - (0.168 + 0.0938 * 0.57)).abs() < 1e-12);
        // Below 0.57 s the fit is extrapolated: an unlabelled dashed piece.
        assert!(b
            .series
            .iter()
            .any(|s| s.label.is_none() && s.style == Style::Dashed));

        // Fig. 13 (c): the cat's duty = stance / T.
        let f13 = fig13(&sweep);
        let duty = f13.panels[2].series("cat (Halbertsma 1983)").unwrap();
        for &(t, d) in &duty.points {
            assert!((d - cat::stance(t) / t).abs() < 1e-12);
        }
        // Fig. 14 in cm.
        let f14 = fig14(&sweep);
        let aep = &f14.panels[0].series("AEP (touch-down)").unwrap().points;
        assert!((aep[1].1 - 100.0 * both(&sweep[1].report, |f| f.aep_m)).abs() < 1e-9);

        // Fig. 9: Psi over time follows the schedule; the push is marked.
        let f9 = speed_chart(&sched, "t");
        let psi = &f9.panels[1].series("Psi").unwrap().points;
        // (Within a step of t = 3 s either value is right.)
        assert!(psi
            .iter()
            .filter(|(t, _)| (t - 3.0).abs() > 0.001)
            .all(|&(t, p)| if t < 3.0 { p == 0.1 } else { p == 0.3 }));
        assert_eq!(sched.trace.pushes, vec![4.0]);
        assert!(f9.panels[0].series("perturbation").is_some());
        let mean = sched.trace.mean_speed(1.0);
        assert_eq!(mean.len(), sched.trace.t.len() - TRACE_HZ as usize);

        // Fig. 4: 14 neurons, in two modules, over one NPG cycle; Fig. 10: 4-point sticks.
        let (t0, t1) = npg_cycle(&sweep[1], 2.0).unwrap();
        assert!(t1 > t0);
        let mut cycle = sweep[1].clone();
        cycle.trace.phases.retain(|p| p.0 >= 2.0);
        let f4 = fig4_after(&cycle, 2.0).unwrap();
        assert_eq!(f4.panels.iter().map(|p| p.series.len()).sum::<usize>(), 14);
        let f10 = fig10_after(&sweep[0], &sweep[1], 2.0).unwrap();
        assert_eq!(f10.panels.len(), 4);
        assert!(f10.panels[0].series.iter().all(|s| s.points.len() == 4));
        assert_eq!(f10.panels[2].series.len(), 7);
    }

    #[test]
    fn findings_report_a_trend_that_does_not_hold() {
        let (mut sweep, sched) = small();
        let f = findings(&sweep, &sched, &[]);
        let speed = f
            .iter()
            .find(|x| x.finding.starts_with("Psi 0.05"))
            .unwrap();
        // Two short runs: speed rises but nowhere near 0.15-0.80.
        assert_eq!(speed.verdict, Verdict::Partly);
        // Swap the speeds: now the trend itself fails.
        let (a, b) = (
            sweep[0].report.figures.speed_m_s,
            sweep[1].report.figures.speed_m_s,
        );
        sweep[0].report.figures.speed_m_s = b;
        sweep[1].report.figures.speed_m_s = a;
        let f = findings(&sweep, &sched, &[]);
        let speed = f
            .iter()
            .find(|x| x.finding.starts_with("Psi 0.05"))
            .unwrap();
        assert_eq!(speed.verdict, Verdict::NotReproduced);
        assert!(speed.felis.contains("not monotonic"));
    }

    #[test]
    fn halbertsma_fits_by_hand() {
        // At T = 1 s: swing 0.168 + 0.0938 = 0.2618 s, stance -0.168 + 0.9062 = 0.7382 s.
        assert!((cat::swing(1.0) - 0.2618).abs() < 1e-12);
        assert!((cat::stance(1.0) - 0.7382).abs() < 1e-12);
        assert!((cat::swing(1.0) + cat::stance(1.0) - 1.0).abs() < 1e-12);
        assert!((cat::duty(0.8) - (-0.168 + 0.9062 * 0.8) / 0.8).abs() < 1e-12);
    }
}

//! The study's figures as charts: Figs. 4 and 9-14 and the oscillator run, with the cat
//! reference (Halbertsma 1983) drawn over them.

use super::runs::{Run, NPG_NEURONS, TRACE_HZ};
use crate::study::plot::{Band, Chart, Panel, Series, Style};
use felis_sim::experiment::Report;
use felis_sim::study::{self, cat, STUDY_PSI, STUDY_SPEED};
use felis_sim::{Leg, Phase, Step, MUSCLES};

/// Halbertsma (1983): cat hind-limb phase durations as linear fits on cycle duration T.
/// Mean of both legs' figures of a run.
pub(super) fn both(r: &Report, f: impl Fn(&felis_sim::StepFigures) -> f64) -> f64 {
    r.figures.mean_of_legs(f)
}

/// The step-to-step SD of a figure in each run (both legs pooled), times `scale`; NaN
/// (no bar) where a leg has fewer than two steps.
fn sds(runs: &[&Report], f: fn(&felis_sim::StepFigures) -> f64, scale: f64) -> Vec<f64> {
    runs.iter()
        .map(|r| r.figures.pooled_sd(f).map_or(f64::NAN, |sd| scale * sd))
        .collect()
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
    let sd = |y: fn(&felis_sim::StepFigures) -> f64| sds(&w, y, 1.0);
    let speed = |r: &Report| r.figures.speed_m_s;
    let period = |r: &Report| both(r, |f| f.period_s);
    let a = Panel::new("(a) against speed", "forward speed (m/s)", "duration (s)")
        .with(
            Series::new("stance", by(speed, |f| f.stance_s), Style::LineMarkers, 0)
                .with_errors(sd(|f| f.stance_s)),
        )
        .with(
            Series::new("swing", by(speed, |f| f.swing_s), Style::LineMarkers, 1)
                .with_errors(sd(|f| f.swing_s)),
        );
    let b = with_cat_fits(
        Panel::new(
            "(b) against cycle duration T, with cat data",
            "cycle duration T (s)",
            "duration (s)",
        )
        .with(
            Series::new(
                "Felis stance",
                by(period, |f| f.stance_s),
                Style::Markers,
                0,
            )
            .with_errors(sd(|f| f.stance_s)),
        )
        .with(
            Series::new("Felis swing", by(period, |f| f.swing_s), Style::Markers, 1)
                .with_errors(sd(|f| f.swing_s)),
        ),
        &[
            ("cat stance (Halbertsma 1983)", cat::stance, 0),
            ("cat swing (Halbertsma 1983)", cat::swing, 1),
        ],
    );
    Chart {
        title:
            "Fig. 12: stance and swing durations, mean and step-to-step SD (dashed: cat fit extrapolated below T = 0.57 s)"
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
    let (sd_period, sd_duty) = (sds(&w, |f| f.period_s, 1.0), sds(&w, |f| f.duty, 1.0));
    let a = Panel::new("(a) step period", "forward speed (m/s)", "period (s)").with(
        Series::new("Felis", pts(speed, period), Style::LineMarkers, 0).with_errors(sd_period),
    );
    let b = Panel::new(
        "(b) duty ratio",
        "forward speed (m/s)",
        "duty ratio (stance / period)",
    )
    .with(
        Series::new("Felis", pts(speed, duty), Style::LineMarkers, 2).with_errors(sd_duty.clone()),
    );
    let c = with_cat_fits(
        Panel::new(
            "(c) duty ratio against T, with cat data",
            "cycle duration T (s)",
            "duty ratio",
        )
        .with(Series::new("Felis", pts(period, duty), Style::Markers, 2).with_errors(sd_duty)),
        &[("cat (Halbertsma 1983)", cat::duty, 7)],
    );
    Chart {
        title: "Fig. 13: step period and duty ratio, mean and step-to-step SD".into(),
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
    let p =
        Panel::new(
            "toe position relative to the hip",
            "forward speed (m/s)",
            "toe x relative to hip (cm, + rostral)",
        )
        .with(
            Series::new("AEP (touch-down)", cm(|f| f.aep_m), Style::LineMarkers, 0)
                .with_errors(sds(&w, |f| f.aep_m, 100.0)),
        )
        .with(
            Series::new("PEP (lift-off)", cm(|f| f.pep_m), Style::LineMarkers, 3).with_errors(sds(
                &w,
                |f| f.pep_m,
                100.0,
            )),
        )
        .with(Series::new(
            "support length AEP - PEP",
            cm(|f| f.support_length_m),
            Style::Dashed,
            7,
        ));
    Chart {
        title: "Fig. 14: AEP and PEP against speed, mean and step-to-step SD".into(),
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::report::runs::tests::small;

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
    fn halbertsma_fits_by_hand() {
        // At T = 1 s: swing 0.168 + 0.0938 = 0.2618 s, stance -0.168 + 0.9062 = 0.7382 s.
        assert!((cat::swing(1.0) - 0.2618).abs() < 1e-12);
        assert!((cat::stance(1.0) - 0.7382).abs() < 1e-12);
        assert!((cat::swing(1.0) + cat::stance(1.0) - 1.0).abs() < 1e-12);
        assert!((cat::duty(0.8) - (-0.168 + 0.9062 * 0.8) / 0.8).abs() < 1e-12);
    }
}

//! `felis bench --convergence`: the integration settings, a run at one, the study of the
//! gait figures against a reference, and its Markdown table.

use anyhow::{bail, Result};
use felis_sim::experiment::{self, Protocol, Report};
use felis_sim::ParamSet;
use rayon::prelude::*;
use serde_json::json;
use std::time::Instant;

/// One integration setting of the convergence study.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct Setting {
    pub dt_ms: f64,
    pub substeps: usize,
    /// Controller steps per physics step (split-rate integration; 1: none).
    pub controller_substeps: usize,
}

impl std::str::FromStr for Setting {
    type Err = anyhow::Error;
    /// `DT_MS:SUBSTEPS[:CONTROLLER_SUBSTEPS]`, e.g. `0.125:8` or `0.5:1:4`.
    fn from_str(s: &str) -> Result<Self> {
        let parts: Vec<&str> = s.split(':').map(str::trim).collect();
        let (dt, n, c) = match parts[..] {
            [dt, n] => (dt, n, "1"),
            [dt, n, c] => (dt, n, c),
            _ => bail!("expected DT_MS:SUBSTEPS[:CONTROLLER_SUBSTEPS], got `{s}`"),
        };
        let (dt_ms, substeps, controller_substeps): (f64, usize, usize) =
            (dt.parse()?, n.parse()?, c.parse()?);
        if !(dt_ms > 0.0
            && dt_ms <= 5.0
            && (1..=64).contains(&substeps)
            && (1..=16).contains(&controller_substeps))
        {
            bail!("dt must be in (0, 5] ms, substeps in 1..=64 and controller substeps in 1..=16, got `{s}`");
        }
        Ok(Self {
            dt_ms,
            substeps,
            controller_substeps,
        })
    }
}

/// The settings studied (issue 11): dt 0.25 / 0.5 / 1 ms by 1 / 2 / 4 solver substeps;
/// and split-rate (issue 31): dt 0.5 ms with the controllers at 0.25 and 0.125 ms, dt 1 ms
/// with them at 0.25 ms, one solver substep.
pub fn settings() -> Vec<Setting> {
    let mut v = Vec::new();
    for dt_ms in [0.25, 0.5, 1.0] {
        for substeps in [1, 2, 4] {
            v.push(Setting {
                dt_ms,
                substeps,
                controller_substeps: 1,
            });
        }
    }
    for (dt_ms, controller_substeps) in [(0.5, 2), (0.5, 4), (1.0, 4)] {
        v.push(Setting {
            dt_ms,
            substeps: 1,
            controller_substeps,
        });
    }
    v
}

/// A run at an integration setting, its first step evoked `delay_s` after the usual
/// time: its report and wall time (s).
pub(super) fn run_at(
    params: &ParamSet,
    s: Setting,
    psi: f64,
    secs: f64,
    delay_s: f64,
) -> Result<(Report, f64)> {
    let mut p = params.clone();
    p.sim.solver_iterations.value = s.substeps as f64;
    p.sim.controller_substeps = (s.controller_substeps > 1).then(|| {
        felis_sim::params::P::new(s.controller_substeps as f64, felis_sim::params::Source::Gap)
    });
    let protocol = Protocol {
        first_step_at_s: Some(experiment::DEFAULT_FIRST_STEP_AT + delay_s),
        ..Protocol::constant(psi, secs)
    };
    let start = Instant::now();
    let (_, r) = experiment::run(p, Some(s.dt_ms * 1e-3), &protocol, |_, _| {})?;
    Ok((r, start.elapsed().as_secs_f64()))
}

/// The first-step delays of the reference's spread runs: 10 ms apart.
fn spread_delays(spread: usize) -> impl Iterator<Item = f64> {
    (1..=spread).map(|k| 0.01 * k as f64)
}

/// `felis bench --convergence`: the gait figures at each setting against the reference,
/// per Psi; the cheapest setting within `tol` at every Psi is the one to use. `spread`
/// more reference runs, each with the first step 10 ms later, measure how far the figures
/// move with the start alone at the finest integration: a setting cannot be judged closer
/// to the reference than that.
pub fn convergence(
    params: &ParamSet,
    reference: Setting,
    psis: &[f64],
    secs: f64,
    tol: f64,
    spread: usize,
) -> Result<serde_json::Value> {
    let mut jobs: Vec<(Setting, f64, f64)> = Vec::new();
    for &psi in psis {
        jobs.push((reference, psi, 0.0));
        jobs.extend(spread_delays(spread).map(|d| (reference, psi, d)));
        jobs.extend(settings().into_iter().map(|s| (s, psi, 0.0)));
    }
    // The costliest runs first, so the parallel tail is short.
    let cost = |s: &Setting| (s.substeps as f64 + 0.2 * s.controller_substeps as f64) / s.dt_ms;
    jobs.sort_by(|a, b| cost(&b.0).total_cmp(&cost(&a.0)));
    eprintln!(
        "convergence: {} runs of {secs} s on {} threads...",
        jobs.len(),
        rayon::current_num_threads()
    );
    let bar = crate::output::tasks_bar("runs", jobs.len());
    let runs: Vec<(Setting, f64, f64, Report, f64)> = jobs
        .par_iter()
        .map(|&(s, psi, d)| {
            let r = run_at(params, s, psi, secs, d).map(|(r, w)| (s, psi, d, r, w));
            bar.inc(1);
            r
        })
        .collect::<Result<_>>()?;
    bar.finish_and_clear();
    let find = |s: Setting, psi: f64, delay: f64| {
        let (_, _, _, r, w) = runs
            .iter()
            .find(|r| {
                r.0.dt_ms == s.dt_ms
                    && r.0.substeps == s.substeps
                    && r.0.controller_substeps == s.controller_substeps
                    && r.1 == psi
                    && r.2 == delay
            })
            .expect("every job ran");
        (r, *w)
    };
    // How far a run is from the reference at its Psi: the deviations and the worst one.
    let against_reference = |r: &Report, psi: f64| {
        let (base, _) = find(reference, psi, 0.0);
        let d = (!r.fallen && !base.fallen).then(|| r.figures.deviation(&base.figures));
        let (what, dev) = d.as_ref().map_or(("fall", f64::INFINITY), |d| d.worst());
        (d, what, dev)
    };
    let mut rows = Vec::new();
    let mut chosen: Option<(Setting, f64)> = None;
    for s in settings() {
        let mut worst: f64 = 0.0;
        let mut per_psi = Vec::new();
        let (mut sim_s, mut wall_s) = (0.0, 0.0);
        for &psi in psis {
            let (r, w) = find(s, psi, 0.0);
            let (d, what, dev) = against_reference(r, psi);
            worst = worst.max(dev);
            sim_s += r.steps_simulated as f64 * r.dt_s;
            wall_s += w;
            per_psi.push(json!({"psi": psi, "fallen": r.fallen, "deviation": d, "worst": what, "worst_deviation": dev, "figures": r.figures}));
        }
        let rtf = sim_s / wall_s;
        let converged = worst <= tol;
        if converged && chosen.is_none_or(|c| rtf > c.1) {
            chosen = Some((s, rtf));
        }
        rows.push(json!({"setting": s, "realtime_factor": rtf, "worst_deviation": worst, "converged": converged, "runs": per_psi}));
    }
    let references: Vec<_> = psis
        .iter()
        .map(|&psi| {
            let (r, w) = find(reference, psi, 0.0);
            let spread: Vec<_> = spread_delays(spread)
                .map(|delay| {
                    let (d, what, dev) = against_reference(find(reference, psi, delay).0, psi);
                    json!({"first_step_later_s": delay, "deviation": d, "worst": what, "worst_deviation": dev})
                })
                .collect();
            json!({"psi": psi, "fallen": r.fallen, "figures": r.figures, "wall_s": w, "spread": spread})
        })
        .collect();
    Ok(json!({
        "bench": "convergence of the gait figures over the integration setting",
        "params": params.name, "duration_s": secs, "tolerance": tol, "reference": reference,
        "references": references, "settings": rows,
        "chosen": chosen.map(|c| json!({"setting": c.0, "realtime_factor": c.1})),
        "note": "deviations: speed, stance, swing, period, duty relative; AEP, PEP relative to the step length; phase lag in cycles; worse leg. `spread`: the reference setting with the first step evoked later, against the reference: the figures' sensitivity to the start alone. Real-time factors are from runs in parallel on all cores: for the machine-independent throughput use `felis bench`.",
    }))
}

/// A run's worst deviation and its figure as a table cell; a fall (or a figure missing,
/// which serialises as null) as "fall".
fn deviation_cell(run: &serde_json::Value) -> String {
    match run["worst_deviation"].as_f64() {
        Some(d) if d.is_finite() => format!(
            " {:.2} % ({}) |",
            100.0 * d,
            run["worst"].as_str().unwrap_or("")
        ),
        _ => " fall |".to_string(),
    }
}

/// The convergence study as a Markdown table (the README's).
pub fn convergence_table(v: &serde_json::Value) -> String {
    let psis: Vec<f64> = v["references"]
        .as_array()
        .map(|a| a.iter().filter_map(|r| r["psi"].as_f64()).collect())
        .unwrap_or_default();
    let mut out = String::from("| dt (ms) | substeps | controller substeps | real-time factor |");
    for psi in &psis {
        out += &format!(" worst deviation at Psi {psi} |");
    }
    out += "\n|---|---|---|---|";
    out += &"---|".repeat(psis.len());
    out += "\n";
    for row in v["settings"].as_array().into_iter().flatten() {
        let s = &row["setting"];
        out += &format!(
            "| {} | {} | {} | {:.1} |",
            s["dt_ms"],
            s["substeps"],
            s["controller_substeps"].as_u64().unwrap_or(1),
            row["realtime_factor"].as_f64().unwrap_or(0.0)
        );
        for r in row["runs"].as_array().into_iter().flatten() {
            out += &deviation_cell(r);
        }
        out += "\n";
    }
    // The reference with a later first step: how far the start alone moves the figures.
    let spread_runs = v["references"][0]["spread"].as_array().map_or(0, Vec::len);
    for k in 0..spread_runs {
        let delay = v["references"][0]["spread"][k]["first_step_later_s"]
            .as_f64()
            .unwrap_or(0.0);
        out += &format!(
            "| reference, first step {:.0} ms later | | | |",
            1e3 * delay
        );
        for r in v["references"].as_array().into_iter().flatten() {
            out += &deviation_cell(&r["spread"][k]);
        }
        out += "\n";
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_setting_equal_to_the_reference_deviates_by_nothing_and_the_spread_is_reported() {
        let params = ParamSet::named(felis_sim::params::DEFAULT_SET).unwrap();
        let reference = Setting {
            dt_ms: 0.25,
            substeps: 2,
            controller_substeps: 1,
        };
        let v = convergence(&params, reference, &[0.25], 6.5, 0.01, 1).unwrap();
        let rows = v["settings"].as_array().unwrap();
        assert_eq!(rows.len(), settings().len());
        let same = rows
            .iter()
            .find(|r| r["setting"]["dt_ms"] == 0.25 && r["setting"]["substeps"] == 2)
            .unwrap();
        // The same deterministic run: no deviation (a fall would be infinite, null here).
        assert_eq!(same["worst_deviation"].as_f64(), Some(0.0), "{same}");
        let spread = &v["references"][0]["spread"];
        assert_eq!(spread.as_array().unwrap().len(), 1);
        assert_eq!(spread[0]["first_step_later_s"], 0.01);
        let table = convergence_table(&v);
        assert_eq!(table.lines().count(), 2 + settings().len() + 1, "{table}");
        assert!(table.contains("| 0.25 | 2 |") && table.contains("first step 10 ms later"));
    }
}

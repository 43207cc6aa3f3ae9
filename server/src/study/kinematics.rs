//! Held-out cat kinematics (issue 29): hip, knee and ankle angle against the phase of the
//! step cycle, and the ranges of motion, beside one measured cycle of an intact cat
//! (sim/params/anatomy/cat-kinematics.json, in Felis's angles). No objective reads it.

use super::plot::{Chart, Panel, Series, Style};
use super::report::{Run, CYCLE_AFTER_S};
use std::fmt::Write as _;

const CAT_JSON: &str = include_str!("../../../sim/params/anatomy/cat-kinematics.json");
const JOINTS: [&str; 3] = ["hip", "knee", "ankle"];
/// The sweep's Psi drawn in the figure.
const DRAWN_PSI: [f64; 3] = [0.05, 0.25, 0.45];

/// The measured cycle: phase 0 at lift-off, as the source has it.
#[derive(Debug, Clone, PartialEq)]
pub struct CatCycle {
    pub trial: String,
    pub phase: Vec<f64>,
    /// Hip, knee, ankle (deg).
    pub angles: [Vec<f64>; 3],
    /// The phase of paw contact (the end of swing).
    pub contact_phase: f64,
    pub speed_m_s: f64,
    pub period_s: f64,
    pub duty: f64,
    pub rom_deg: [f64; 3],
}

pub fn cat_cycle() -> CatCycle {
    let v: serde_json::Value = serde_json::from_str(CAT_JSON).expect("the embedded file parses");
    let nums = |x: &serde_json::Value| -> Vec<f64> {
        x.as_array()
            .expect("an array")
            .iter()
            .map(|n| n.as_f64().expect("a number"))
            .collect()
    };
    let c = &v["cycle"];
    let trial = &v["trial"];
    CatCycle {
        trial: format!(
            "{} ({} kg, {})",
            trial["id"].as_str().unwrap_or("?"),
            trial["mass_kg"],
            trial["experimental_condition"].as_str().unwrap_or("?")
        ),
        phase: nums(&c["phase"]),
        angles: JOINTS.map(|j| nums(&c[format!("{j}_deg")])),
        contact_phase: v["swing_phase"][1].as_f64().expect("swing's end"),
        speed_m_s: v["speed_m_per_s"].as_f64().expect("speed"),
        period_s: v["period_s"].as_f64().expect("period"),
        duty: v["duty_factor"].as_f64().expect("duty"),
        rom_deg: JOINTS.map(|j| v["rom_deg"][j]["rom"].as_f64().expect("a range")),
    }
}

/// The left leg's first full cycle after [`CYCLE_AFTER_S`], from one lift-off to the next
/// (the cat cycle's origin): (phase, hip, knee, ankle in deg).
pub fn model_cycle(run: &Run) -> Option<Vec<(f64, [f64; 3])>> {
    let steps = run.gait.steps(0);
    let k = steps.iter().position(|s| s.t_start >= CYCLE_AFTER_S)?;
    let lift_off = |i: usize| steps.get(i).map(|s| s.t_start + s.figures.stance_s);
    let (t0, t1) = (lift_off(k)?, lift_off(k + 1)?);
    let tr = &run.trace;
    let idx = tr.t.partition_point(|&t| t < t0)..tr.t.partition_point(|&t| t <= t1);
    Some(
        idx.map(|i| ((tr.t[i] - t0) / (t1 - t0), tr.q[i][0]))
            .collect(),
    )
}

/// Three panels, one per joint: the cat's cycle and the model's at [`DRAWN_PSI`].
pub fn chart(sweep: &[Run]) -> Chart {
    let cat = cat_cycle();
    let panels = (0..3)
        .map(|j| {
            let mut p = Panel::new(
                format!(
                    "{} (cat paw contact at phase {:.2})",
                    JOINTS[j], cat.contact_phase
                ),
                "phase from lift-off",
                "angle (deg, extension +)",
            );
            p.series.push(Series::new(
                format!("cat {:.2} m/s", cat.speed_m_s),
                cat.phase
                    .iter()
                    .copied()
                    .zip(cat.angles[j].iter().copied())
                    .collect(),
                Style::Dashed,
                7,
            ));
            for (c, psi) in DRAWN_PSI.iter().enumerate() {
                let Some(run) = sweep.iter().find(|r| (r.report.psi - psi).abs() < 1e-9) else {
                    continue;
                };
                if let Some(cycle) = model_cycle(run) {
                    p.series.push(Series::new(
                        format!("Psi {psi} ({:.2} m/s)", run.report.figures.speed_m_s),
                        cycle.iter().map(|(ph, q)| (*ph, q[j])).collect(),
                        Style::Line,
                        c,
                    ));
                }
            }
            p.x_range = Some((0.0, 1.0));
            p
        })
        .collect();
    Chart {
        title: format!(
            "Joint angles, left leg, from a lift-off after {CYCLE_AFTER_S} s; cat held out"
        ),
        rows: 3,
        cols: 1,
        panels,
        size: (900, 1000),
    }
}

/// The Markdown section: the ranges of motion per Psi beside the cat's, and the figure.
pub fn markdown(m: &mut String, sweep: &[Run]) {
    let cat = cat_cycle();
    let _ = writeln!(
        m,
        "## Held out: joint kinematics against a measured cat\n\nOne cycle of an intact cat walking at {:.2} m/s (trial {}, period {:.3} s, duty {:.2}; Prilutsky lab, in Rahmati et al. 2025's data, `sim/params/anatomy/cat-kinematics.json`, converted to Felis's angles with the hip offset of docs/anatomy/README.md). No objective reads it. Ranges of motion (deg) over each run after its warm-up, both legs pooled:\n\n| Psi | speed (m/s) | hip | knee | ankle |\n|---|---|---|---|---|",
        cat.speed_m_s, cat.trial, cat.period_s, cat.duty
    );
    for r in sweep {
        let rom = |j: &str| {
            r.report.mechanics.joints[j]
                .range_deg
                .map_or("-".to_string(), |x| format!("{x:.0}"))
        };
        let _ = writeln!(
            m,
            "| {} | {:.3}{} | {} | {} | {} |",
            r.report.psi,
            r.report.figures.speed_m_s,
            if r.report.fallen { " (fell)" } else { "" },
            rom("hip"),
            rom("knee"),
            rom("ankle")
        );
    }
    let _ = writeln!(
        m,
        "| cat | {:.2} | {:.0} | {:.0} | {:.0} |\n\n![Joint angles against the cat](kinematics.png)\n",
        cat.speed_m_s, cat.rom_deg[0], cat.rom_deg[1], cat.rom_deg[2]
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cat_cycle_reads_as_documented() {
        let c = cat_cycle();
        assert_eq!(c.phase.len(), c.angles[0].len());
        assert_eq!(c.phase.first(), Some(&0.0));
        // docs/anatomy/README.md: ranges of motion 44.6, 48.8, 49.1 deg.
        for (j, want) in [44.6, 48.8, 49.1].iter().enumerate() {
            assert!((c.rom_deg[j] - want).abs() < 0.1, "{}", JOINTS[j]);
            let (lo, hi) = c.angles[j]
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                    (a.min(x), b.max(x))
                });
            assert!((hi - lo - c.rom_deg[j]).abs() < 0.1, "{}", JOINTS[j]);
        }
        assert!((c.duty - 0.66).abs() < 0.01 && (c.contact_phase - 0.34).abs() < 0.01);
    }
}

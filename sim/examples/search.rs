//! Development search for a walking body set: a (mu/mu, lambda) evolution strategy over
//! multiplicative factors on the body fallbacks and GAP values (never the paper's
//! controller values), evaluated in parallel. Writes the best overlay to stdout's last line.
//! `cargo run -p felis-sim --release --example search -- <base set> <generations> <seed>`
use felis_sim::{Leg, ParamSet, Simulation};
use rayon::prelude::*;
use serde_json::Value;

const PSIS: [f64; 4] = [0.05, 0.15, 0.3, 0.45];
const T: f64 = 10.0;
const T0: f64 = 3.0;

fn free_paths(set: &ParamSet) -> Vec<(String, f64)> {
    let mut v = Vec::new();
    for (path, p) in set.leaves() {
        let sigma = if path.ends_with(".x0") {
            0.03
        } else if path.starts_with("body.muscles.") || path.starts_with("body.joints.") {
            0.12
        } else {
            continue;
        };
        if p.source == felis_sim::params::Source::Paper {
            continue;
        }
        v.push((path, sigma));
    }
    v.push(("controller.moss.synergies.ST.feedforward.AB".into(), 0.15));
    v
}

fn leaf_mut<'a>(v: &'a mut Value, path: &str) -> &'a mut Value {
    let mut cur = v;
    for k in path.split('.') {
        cur = cur.get_mut(k).unwrap_or_else(|| panic!("{path}"));
    }
    cur
}

fn apply(base: &Value, paths: &[(String, f64)], z: &[f64]) -> (ParamSet, Vec<(String, f64)>) {
    let mut v = base.clone();
    let mut changes = Vec::new();
    for ((path, sigma), zi) in paths.iter().zip(z) {
        let leaf = leaf_mut(&mut v, path);
        let old = leaf["value"].as_f64().unwrap();
        let new = old * (zi * sigma).exp();
        leaf["value"] = Value::from(new);
        changes.push((path.clone(), new));
    }
    (serde_json::from_value(v).unwrap(), changes)
}

type Runs = Vec<Run>;
type Scored = (f64, Vec<f64>, Score, Runs);

#[derive(Debug, Clone, Copy, Default)]
struct Score {
    total: f64,
    fall: f64,
    steps: f64,
    lag: f64,
    speed: f64,
    air: f64,
    robust: f64,
}

/// Figures of one run: (speed, min steps, lag, air fraction, swing, aep, period, t_end).
#[derive(Debug, Clone, Copy)]
struct Run {
    psi: f64,
    v: f64,
    n: usize,
    lag: Option<f64>,
    air: f64,
    swing: f64,
    aep: f64,
    period: f64,
    t_end: f64,
}

fn run(set: &ParamSet, psi: f64, dt: f64, first: Leg) -> Run {
    let mut sim = Simulation::with_dt(set.clone(), dt).unwrap();
    sim.set_psi(psi).unwrap();
    sim.run_until(0.05);
    sim.first_step(first);
    let (mut f_steps, mut air_steps) = (0usize, 0usize);
    while sim.time() < T && !sim.fallen() {
        sim.step();
        if sim.time() > T0 {
            for leg in [Leg::Left, Leg::Right] {
                if sim.controller(leg).phase() == felis_sim::Phase::F {
                    f_steps += 1;
                    air_steps += usize::from(!sim.contact(leg));
                }
            }
        }
    }
    let t_end = sim.time();
    let g = sim.gait();
    let (l, r) = (g.summary(0, T0, t_end), g.summary(1, T0, t_end));
    Run {
        psi,
        v: g.speed(T0, t_end),
        n: l.steps.min(r.steps),
        lag: g.phase_lag(T0, t_end),
        air: if f_steps > 0 {
            air_steps as f64 / f_steps as f64
        } else {
            0.0
        },
        swing: l.mean.swing_s.min(r.mean.swing_s),
        aep: l.mean.aep_m.min(r.mean.aep_m),
        period: 0.5 * (l.mean.period_s + r.mean.period_s),
        t_end,
    }
}

fn evaluate(set: &ParamSet) -> (Score, Vec<Run>) {
    let mut s = Score::default();
    let mut runs = Vec::new();
    for &psi in &PSIS {
        let r = run(set, psi, 0.0005, Leg::Left);
        s.fall += 100.0 * (1.0 - r.t_end / T);
        // At least one step per second of the window, each a real swing with the toe
        // set down ahead of the hip (cat AEP about +3 to +6 cm).
        s.steps += 5.0 * ((T - T0) - r.n as f64).max(0.0);
        if r.n > 0 {
            s.steps += 20.0 * (0.12 - r.swing).max(0.0) / 0.12 + 100.0 * (0.02 - r.aep).max(0.0);
        }
        s.lag += r.lag.map_or(5.0, |l| 10.0 * (l - 0.5).abs());
        let target = 0.15 + 0.65 * (psi - 0.05) / 0.4;
        s.speed +=
            std::env::var("SPEED_W").map_or(10.0, |w| w.parse().unwrap()) * (r.v - target).abs();
        s.air += 10.0 * (1.0 - r.air);
        runs.push(r);
    }
    // Speed must rise with Psi.
    for w in runs.windows(2) {
        s.speed += 20.0 * (w[0].v - w[1].v + 0.02).max(0.0);
    }
    // Robustness: half the time step and the other leg first must give the same gait.
    let a = runs[2];
    let b = run(set, a.psi, 0.00025, Leg::Right);
    s.fall += 100.0 * (1.0 - b.t_end / T);
    s.robust = 20.0 * (b.v - a.v).abs() / a.v.abs().max(0.1)
        + 20.0 * (b.period - a.period).abs() / a.period.max(0.1)
        + 5.0 * ((T - T0) - b.n as f64).max(0.0);
    runs.push(b);
    s.total = s.fall + s.steps + s.lag + s.speed + s.air + s.robust;
    (s, runs)
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let base_name = args.get(1).map_or("tuned", |s| s.as_str());
    let gens: usize = args.get(2).map_or(30, |s| s.parse().unwrap());
    let seed: u64 = args.get(3).map_or(1, |s| s.parse().unwrap());
    let base_set = if base_name.ends_with(".json") {
        ParamSet::from_json(&std::fs::read_to_string(base_name).unwrap()).unwrap()
    } else {
        ParamSet::named(base_name).unwrap()
    };
    let base = serde_json::to_value(&base_set).unwrap();
    let paths = free_paths(&base_set);
    let n = paths.len();
    eprintln!("{n} free values");
    let mut rng = seed.wrapping_mul(0x9E3779B97F4A7C15) | 1;
    let mut gauss = move || {
        // xorshift + Box-Muller
        let mut u = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64
        };
        let (a, b) = (u().max(1e-12), u());
        (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
    };
    let lambda = 12;
    let mu = 4;
    let mut mean = vec![0.0; n];
    let mut step: f64 = std::env::var("STEP").map_or(1.0, |s| s.parse().unwrap());
    let (s0, r0) = evaluate(&base_set);
    eprintln!("base: {s0:?}");
    let mut best = (s0.total, mean.clone(), r0);
    let short = |r: &Runs| -> String {
        r.iter()
            .map(|x| {
                format!(
                    "[psi {} v {:.3} n {} lag {:.2} T {:.3} aep {:.3} t {:.1}]",
                    x.psi,
                    x.v,
                    x.n,
                    x.lag.unwrap_or(-1.0),
                    x.period,
                    x.aep,
                    x.t_end
                )
            })
            .collect()
    };
    for gen in 0..gens {
        let pop: Vec<Vec<f64>> = (0..lambda)
            .map(|_| mean.iter().map(|m| m + step * gauss()).collect())
            .collect();
        let mut scored: Vec<Scored> = pop
            .into_par_iter()
            .map(|z| {
                let (set, _) = apply(&base, &paths, &z);
                let (s, r) = evaluate(&set);
                (s.total, z, s, r)
            })
            .collect();
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        if scored[0].0 < best.0 {
            best = (scored[0].0, scored[0].1.clone(), scored[0].3.clone());
        }
        for (i, m) in mean.iter_mut().enumerate() {
            *m = scored[..mu].iter().map(|s| s.1[i]).sum::<f64>() / mu as f64;
        }
        step *= 0.97;
        let (set, _) = apply(&base, &paths, &best.1);
        std::fs::write(
            format!("/tmp/search-best-{seed}.json"),
            overlay(&set, seed, base_name),
        )
        .unwrap();
        eprintln!(
            "gen {gen}: best {:.2} ({:?}) {} | all-time {:.2}",
            scored[0].0,
            scored[0].2,
            short(&scored[0].3),
            best.0
        );
    }
    eprintln!("best {:.2} runs {}", best.0, short(&best.2));
}

/// The set as an overlay on `spec`: every value that differs from the spec's.
fn overlay(set: &ParamSet, seed: u64, base_name: &str) -> String {
    let spec = ParamSet::named("spec").unwrap();
    let mut overrides = serde_json::Map::new();
    let spec: std::collections::BTreeMap<_, _> = spec.leaves().into_iter().collect();
    for (path, p) in set.leaves() {
        if spec.get(&path).is_none_or(|q| q.value != p.value) {
            let reference = match p.reference.as_deref() {
                Some(r) if r.starts_with("tuned") || r.starts_with("examples/search") => {
                    format!("examples/search seed {seed} from {base_name}")
                }
                _ => format!(
                    "examples/search seed {seed} from {base_name}; was {:?}",
                    p.reference
                ),
            };
            overrides.insert(
                path,
                serde_json::json!({"value": (p.value * 1e4).round() / 1e4,
                "source": "tuned", "ref": reference}),
            );
        }
    }
    let doc = serde_json::json!({"name": "searched", "description": "search output",
        "base": "spec", "overrides": overrides});
    serde_json::to_string_pretty(&doc).unwrap()
}

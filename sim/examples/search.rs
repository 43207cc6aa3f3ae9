//! Development search for a walking body set: a (mu/mu, lambda) evolution strategy over
//! multiplicative factors on the body fallbacks and GAP values (never the paper's
//! controller values), evaluated in parallel. Writes the best overlay to stdout's last line.
//! `cargo run -p felis-sim --release --example search -- <base set> <generations> <seed>`
use felis_sim::{Leg, ParamSet, Simulation};
use rayon::prelude::*;
use serde_json::Value;

const PSIS: [f64; 3] = [0.05, 0.25, 0.45];
const T: f64 = 8.0;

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

type Runs = Vec<(f64, f64, usize, f64)>;
type Scored = (f64, Vec<f64>, Score, Runs);

#[derive(Debug, Clone, Copy, Default)]
struct Score {
    total: f64,
    fall: f64,
    steps: f64,
    lag: f64,
    speed: f64,
}

fn evaluate(set: &ParamSet) -> (Score, Vec<(f64, f64, usize, f64)>) {
    let mut s = Score::default();
    let mut runs = Vec::new();
    for &psi in &PSIS {
        let mut sim = Simulation::new(set.clone()).unwrap();
        sim.set_psi(psi).unwrap();
        sim.run_until(0.1);
        sim.first_step(Leg::Left);
        sim.run_until(T);
        let t_end = sim.time();
        if sim.fallen() {
            s.fall += 100.0 * (1.0 - t_end / T);
        }
        let g = sim.gait();
        let n = g
            .summary(0, 2.0, t_end)
            .steps
            .min(g.summary(1, 2.0, t_end).steps);
        s.steps += 5.0 * (8.0 - n as f64).max(0.0);
        s.lag += g
            .phase_lag(2.0, t_end)
            .map_or(5.0, |l| 10.0 * (l - 0.5).abs());
        let v = g.speed(2.0, t_end);
        let target = 0.15 + 0.65 * (psi - 0.05) / 0.4;
        s.speed += 10.0 * (v - target).abs();
        runs.push((psi, v, n, t_end));
    }
    s.total = s.fall + s.steps + s.lag + s.speed;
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
    let mut step = 1.0;
    let (s0, r0) = evaluate(&base_set);
    eprintln!("base: {s0:?} {r0:?}");
    let mut best = (s0.total, mean.clone(), r0);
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
        for i in 0..n {
            mean[i] = scored[..mu].iter().map(|s| s.1[i]).sum::<f64>() / mu as f64;
        }
        step *= 0.97;
        eprintln!(
            "gen {gen}: best {:.2} ({:?}) runs {:?} | all-time {:.2}",
            scored[0].0, scored[0].2, scored[0].3, best.0
        );
    }
    let (_, changes) = apply(&base, &paths, &best.1);
    let mut overrides = serde_json::Map::new();
    for (path, v) in changes {
        overrides.insert(
            path,
            serde_json::json!({"value": (v * 1e4).round() / 1e4, "source": "tuned", "ref": format!("examples/search seed {seed} from {base_name}")}),
        );
    }
    eprintln!("best {:.2} runs {:?}", best.0, best.2);
    println!(
        "{}",
        serde_json::to_string(&Value::Object(overrides)).unwrap()
    );
}

//! The cat-leg body's muscle paths against their source (issue 29): the lengths and moment
//! arms the shipped polynomial paths give, compared with the ones Model 3's own geometry
//! gives (sim/params/anatomy/lumped-7.json, written by docs/anatomy/derive_lumped.py) over
//! the cat's walking range of each joint.

use felis_sim::muscle::MuscleSet;
use felis_sim::{ParamSet, JOINTS, MUSCLES};
use serde_json::Value;

const LUMPED: &str = include_str!("../params/anatomy/lumped-7.json");

/// The joints' ranges in the measured cat cycle (deg, Felis's convention; docs/anatomy).
const WALKING_DEG: [(f64, f64); 3] = [(20.0, 70.0), (80.0, 135.0), (90.0, 145.0)];

/// Per muscle: the largest length error (m) and the RMS error of its moment arms over
/// their RMS size, over the source's table rows inside the walking range.
fn errors(set: &ParamSet) -> Vec<(&'static str, f64, f64)> {
    let lumped: Value = serde_json::from_str(LUMPED).unwrap();
    let muscles = MuscleSet::from_params(&set.body);
    let neutral = muscles.neutral;
    MUSCLES
        .iter()
        .enumerate()
        .map(|(i, name)| {
            let src = lumped["muscles"]
                .as_array()
                .unwrap()
                .iter()
                .find(|m| m["name"] == *name)
                .unwrap();
            let joints: Vec<usize> = src["geometry"]["joints"]
                .as_array()
                .unwrap()
                .iter()
                .map(|j| JOINTS.iter().position(|n| j == n).unwrap())
                .collect();
            let table = if joints.len() == 1 {
                &src["table_1d"][JOINTS[joints[0]]]
            } else {
                &src["table_2d"]
            };
            let cols: Vec<&str> = table["columns"]
                .as_array()
                .unwrap()
                .iter()
                .map(|c| c.as_str().unwrap())
                .collect();
            let col = |n: &str| cols.iter().position(|c| *c == n).unwrap();
            let (mut worst_l, mut err2, mut size2) = (0.0_f64, 0.0, 0.0);
            for row in table["rows"].as_array().unwrap() {
                let mut q = neutral;
                let mut inside = true;
                for (k, &j) in joints.iter().enumerate() {
                    let deg = row[k].as_f64().unwrap();
                    inside &= (WALKING_DEG[j].0..=WALKING_DEG[j].1).contains(&deg);
                    q[j] = deg.to_radians();
                }
                if !inside {
                    continue;
                }
                let (l, r) = muscles.path(&muscles.muscles[i], &q);
                worst_l = worst_l.max((l - row[col("l_mt_m")].as_f64().unwrap()).abs());
                for &j in &joints {
                    let want = row[col(&format!("r_{}_m", JOINTS[j]))].as_f64().unwrap();
                    err2 += (r[j] - want).powi(2);
                    size2 += want * want;
                }
            }
            (*name, worst_l, (err2 / size2).sqrt())
        })
        .collect()
}

#[test]
fn the_cat_legs_paths_follow_their_source() {
    let set = ParamSet::named("cat-leg").unwrap();
    for (name, dl, dr) in errors(&set) {
        eprintln!(
            "{name}: length within {:.3} mm, arms {:.2} % RMS",
            1e3 * dl,
            100.0 * dr
        );
        assert!(dl < 0.3e-3, "{name}: length off its source by {dl} m");
        assert!(dr < 0.05, "{name}: moment arms off their source by {dr}");
    }
}

#[test]
fn a_moment_arm_ten_percent_off_its_source_is_caught() {
    let set = ParamSet::named("cat-leg").unwrap();
    for (i, name) in MUSCLES.iter().enumerate() {
        // Every term but the constant scaled by 1.1: the same length at neutral, every
        // moment arm 10 % longer.
        let mut bad = set.clone();
        let m = &mut bad.body.muscles;
        let muscle = [
            &mut m.ip, &mut m.ab, &mut m.pb, &mut m.vl, &mut m.gas, &mut m.ta, &mut m.sol,
        ][i]
            .path
            .as_mut()
            .unwrap();
        for t in &mut muscle.terms {
            let n = t.len() - 1;
            if t[..n].iter().any(|e| *e > 0.0) {
                t[n] *= 1.1;
            }
        }
        let e = errors(&bad);
        assert!(
            e[i].2 >= 0.05,
            "{name}: a 10 % error went unseen ({})",
            e[i].2
        );
    }
}

#[test]
fn the_tendon_switch_is_not_ignored() {
    // The same body with rigid tendons walks differently: the fibres' lengths differ.
    use felis_sim::Simulation;
    let set = ParamSet::named("cat-leg").unwrap();
    let mut rigid = set.clone();
    rigid.body.muscle_model.tendon = None;
    let run = |p: ParamSet| {
        let mut sim = Simulation::new(p).unwrap();
        sim.set_psi(0.25).unwrap();
        for _ in 0..2000 {
            sim.step();
        }
        sim.observe().legs[0].muscles.map(|m| m.x)
    };
    let (a, b) = (run(set), run(rigid));
    let differ = a
        .iter()
        .zip(&b)
        .filter(|(x, y)| (*x - *y).abs() > 1e-3)
        .count();
    assert!(differ >= 3, "compliant {a:?} vs rigid {b:?}");
}

/// The left leg's PF of E (the PEP sensor) and its x_IP after each of `steps` steps at Psi
/// 0.25, from the start.
fn pf_e(p: ParamSet, steps: usize) -> Vec<(f64, f64)> {
    let mut sim = felis_sim::Simulation::new(p).unwrap();
    let k = sim
        .neuron_names()
        .iter()
        .position(|n| n == "left/npg/E/PF")
        .unwrap();
    sim.set_psi(0.25).unwrap();
    (0..steps)
        .map(|_| {
            sim.step();
            let o = sim.observe();
            (o.neurons[k], o.legs[0].muscles[0].x)
        })
        .collect()
}

#[test]
fn the_afferents_read_through_their_calibration() {
    // cat-leg-cal's IP offset (+0.15) lifts x_IP from about 0.70 to 0.85 for the sensory
    // neurons, past PF of E's offset 0.8: the PEP sensor fires in the first stance, while
    // on cat-leg (read as it is) it stays silent. The body is the same.
    let cal = ParamSet::named("cat-leg-cal").unwrap();
    let offset = cal.controller.afferents["IP"]
        .length_offset
        .as_ref()
        .unwrap()
        .value;
    assert!((offset - 0.149).abs() < 0.01, "{offset}");
    let mut plain = cal.clone();
    plain.controller.afferents.clear();
    let last = |p: ParamSet| *pf_e(p, 80).last().unwrap();
    let ((on, x_on), (off, x_off)) = (last(cal), last(plain));
    assert!(on > 0.05, "calibrated PF of E {on} at x_IP {x_on}");
    assert_eq!(off, 0.0, "uncalibrated PF of E {off} at x_IP {x_off}");
}

#[test]
fn the_pep_threshold_moves_with_ips_neutral_length() {
    // E/PF's relative_to r moves Table 3's s_off by the body's neutral x_IP (x0 on constant
    // arms) minus r: the same run as s_off moved by hand. Ignoring it leaves s_off at 0.8.
    use felis_sim::params::P;
    let base = ParamSet::named("physio-p10").unwrap();
    let x0 = base.body.muscles.as_array()[0].x0.as_ref().unwrap().value;
    let reference = P {
        value: 0.85,
        ..base.controller.npg.sensory["E/PF"].s_off.clone()
    };
    let mut relative = base.clone();
    relative
        .controller
        .npg
        .sensory
        .get_mut("E/PF")
        .unwrap()
        .relative_to = Some(reference);
    let mut by_hand = base.clone();
    by_hand
        .controller
        .npg
        .sensory
        .get_mut("E/PF")
        .unwrap()
        .s_off
        .value = 0.8 + x0 - 0.85;
    let trace = |p: ParamSet| {
        pf_e(p, 4000)
            .into_iter()
            .map(|(n, _)| n)
            .collect::<Vec<_>>()
    };
    let (r, h, b) = (trace(relative), trace(by_hand), trace(base));
    let worst = r
        .iter()
        .zip(&h)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-9,
        "relative_to and s_off by hand differ by {worst}"
    );
    assert!(r.iter().zip(&b).any(|(a, b)| (a - b).abs() > 0.1));

    let mut force = ParamSet::named("physio-p10").unwrap();
    let sn = force.controller.npg.sensory.get_mut("E/NF").unwrap();
    sn.relative_to = Some(sn.s_off.clone());
    let e = force.validate().unwrap_err();
    assert_eq!(e.path, "controller.npg.sensory.E/NF.relative_to", "{e}");
}

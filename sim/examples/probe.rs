//! Development probe: a short run with a trace of the trunk, contacts, phases, synergies,
//! joint angles and activations, to see why a run falls.
//! `cargo run -p felis-sim --release --example probe -- [set|file.json] [psi] [seconds]`
//! Environment: EVERY (print interval, s), FIRST (first-step time, s), EVENTS (print events).
use felis_sim::{Leg, ParamSet, Simulation};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let set = args.get(1).map_or("tuned", |s| s.as_str());
    let psi: f64 = args.get(2).map_or(0.25, |s| s.parse().unwrap());
    let secs: f64 = args.get(3).map_or(5.0, |s| s.parse().unwrap());
    let params = if set.ends_with(".json") {
        ParamSet::from_json(&std::fs::read_to_string(set).unwrap()).unwrap()
    } else {
        ParamSet::named(set).unwrap()
    };
    let mut sim = Simulation::new(params).unwrap();
    sim.set_psi(psi).unwrap();
    let mut next_print = 0.0;
    let mut started = false;
    while sim.time() < secs && !sim.fallen() {
        if !started && sim.time() >= std::env::var("FIRST").map_or(0.05, |s| s.parse().unwrap()) {
            sim.first_step(Leg::Left);
            started = true;
        }
        let ev = sim.step().to_vec();
        for e in ev {
            if std::env::var("EVENTS").is_ok() {
                println!("  {e:?}");
            }
        }
        if sim.time() >= next_print {
            next_print += std::env::var("EVERY").map_or(0.05, |s| s.parse().unwrap());
            let o = sim.observe();
            let l = &o.legs;
            println!(
                "t={:.3} x={:.3} v={:.2} hip_y={:.3} pitch={:5.1} | L {:?} c{} {:?} q={:.0?} a={:.2?} | R {:?} c{} {:?} q={:.0?} GRF_R={:.1?} toeY_L={:.4}",
                o.t, o.support.x, o.support_speed, o.hip[1], o.trunk.angle.to_degrees(),
                l[0].phase, l[0].contact as u8, l[0].synergies.map(|b| b as u8), l[0].joints.map(|q| q.to_degrees()),
                l[0].muscles.map(|m| m.a),
                l[1].phase, l[1].contact as u8, l[1].synergies.map(|b| b as u8), l[1].joints.map(|q| q.to_degrees()),
                l[1].ground_force, l[0].points[3][1],
            );
        }
    }
    println!("status {:?}", sim.status());
    let g = sim.gait();
    for leg in 0..2 {
        println!("leg {leg}: {:?}", g.summary(leg, 1.0, secs));
    }
    println!(
        "speed {:.3} lag {:?}",
        g.speed(1.0, sim.time()),
        g.phase_lag(1.0, secs)
    );
}

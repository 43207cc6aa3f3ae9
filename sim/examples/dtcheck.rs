//! Development check: the same run at several time steps, state printed side by side.
use felis_sim::{Leg, ParamSet, Simulation};
fn main() {
    let args: Vec<String> = std::env::args().collect();
    let set = ParamSet::from_json(&std::fs::read_to_string(&args[1]).unwrap()).unwrap();
    let first: f64 = args[2].parse().unwrap();
    for t_end in [0.1, 0.2, 0.3, 0.4, 0.6, 0.8] {
        for dt in [0.001, 0.0005, 0.00025, 0.000125] {
            let mut sim = Simulation::with_dt(set.clone(), dt).unwrap();
            sim.set_psi(0.3).unwrap();
            sim.run_until(first);
            sim.first_step(Leg::Left);
            sim.run_until(t_end);
            let o = sim.observe();
            println!("t={t_end} dt={dt:.6} x={:.4} hip={:.4} pitch={:.2} qL={:.1?} qR={:.1?} cL={} cR={} {:?} {:?} aL={:.2?}", o.support.x, o.hip[1], o.trunk.angle.to_degrees(),
              o.legs[0].joints.map(|q| q.to_degrees()), o.legs[1].joints.map(|q| q.to_degrees()), o.legs[0].contact as u8, o.legs[1].contact as u8, o.legs[0].phase, o.legs[1].phase, o.legs[0].muscles.map(|m| m.a));
        }
    }
}

//! Split-rate integration (issue 31, `sim.controller_substeps`): one substep is the plain
//! step, bit for bit; more substeps integrate the networks at dt / n.

use felis_sim::params::{Source, P};
use felis_sim::{Leg, ParamSet, Simulation};

fn walk(p: ParamSet, steps: usize) -> Simulation {
    let mut sim = Simulation::new(p).unwrap();
    sim.set_psi(0.3).unwrap();
    sim.first_step(Leg::Left);
    for _ in 0..steps {
        sim.step();
    }
    sim
}

fn with_substeps(mut p: ParamSet, dt_ms: f64, n: Option<f64>) -> ParamSet {
    p.sim.dt_ms.value = dt_ms;
    p.sim.controller_substeps = n.map(|n| P::new(n, Source::Gap));
    p
}

#[test]
fn one_controller_substep_is_the_plain_step() {
    let p = ParamSet::named("physio-p10").unwrap();
    let a = walk(with_substeps(p.clone(), 0.25, None), 3000).observe();
    let b = walk(with_substeps(p, 0.25, Some(1.0)), 3000).observe();
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}

#[test]
fn controller_substeps_integrate_the_networks_finer() {
    let p = ParamSet::named("physio-p10").unwrap();
    // 1 s at physics dt 0.5 ms: the networks at 0.5 ms, or at 0.125 ms.
    let coarse = walk(with_substeps(p.clone(), 0.5, None), 2000);
    let split = walk(with_substeps(p.clone(), 0.5, Some(4.0)), 2000);
    assert_eq!(coarse.time(), split.time());
    let (a, b) = (coarse.observe(), split.observe());
    assert_ne!(
        format!("{a:?}"),
        format!("{b:?}"),
        "the setting was ignored"
    );
    assert!(b.neurons.iter().all(|x| x.is_finite()));
    // Refused outside 1..=16 and for fractions, with the field named.
    for bad in [0.0, 2.5, 17.0] {
        let e = with_substeps(p.clone(), 0.5, Some(bad))
            .validate()
            .unwrap_err();
        assert_eq!(e.path, "sim.controller_substeps.value");
    }
}

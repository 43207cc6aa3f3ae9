//! The vendored rapier2d-f64 patch (sim/vendor/rapier2d-f64/FELIS-PATCH.md) against upstream's
//! generic multibody dynamics, which the patch keeps reachable through
//! `Multibody::set_generic_dynamics`: the Felis rig walking under its controllers must follow
//! the same trajectory either way. The patch claims bit-identical results; the test allows
//! rounding (1e-9 relative) and prints the largest difference it saw.
//!
//! The switch is per thread, and this file holds this one test (its own test binary).
use felis_sim::{Leg, ParamSet, Simulation};
use rapier2d_f64::prelude::Multibody;

/// Per step: both legs' joint angles and velocities, the support's x and speed, the trunk's
/// pose.
fn trajectory(generic: bool, seconds: f64) -> Vec<Vec<f64>> {
    Multibody::set_generic_dynamics(generic);
    let mut sim = Simulation::new(ParamSet::named("tuned").unwrap()).unwrap();
    sim.set_psi(0.3).unwrap();
    let mut started = false;
    let mut out = Vec::new();
    while sim.time() < seconds {
        if !started && sim.time() >= 0.05 {
            sim.first_step(Leg::Left);
            started = true;
        }
        sim.step();
        let b = sim.body();
        let mut row = Vec::with_capacity(16);
        for leg in 0..2 {
            let (q, qd) = b.joints(leg);
            row.extend(q);
            row.extend(qd);
        }
        let trunk = b.trunk_pose();
        row.extend([
            b.support_pose().x,
            b.support_speed(),
            trunk.x,
            trunk.y,
            trunk.angle,
        ]);
        out.push(row);
    }
    Multibody::set_generic_dynamics(false);
    assert!(
        !sim.fallen(),
        "generic {generic}: fell at {:.3} s",
        sim.time()
    );
    out
}

#[test]
fn patched_multibody_dynamics_match_upstream() {
    assert!(
        !Multibody::generic_dynamics(),
        "the patched path is the default"
    );
    let seconds = 2.5;
    let patched = trajectory(false, seconds);
    let generic = trajectory(true, seconds);
    assert_eq!(patched.len(), generic.len());
    assert!(patched.len() >= 4000);
    let mut worst: (f64, usize, usize) = (0.0, 0, 0);
    for (step, (p, g)) in patched.iter().zip(&generic).enumerate() {
        for (k, (&a, &b)) in p.iter().zip(g).enumerate() {
            assert!(a.is_finite() && b.is_finite());
            let rel = (a - b).abs() / a.abs().max(b.abs()).max(1.0);
            if rel > worst.0 {
                worst = (rel, step, k);
            }
            assert!(
                rel <= 1e-9,
                "step {step}, quantity {k}: patched {a:e}, generic {b:e} (relative {rel:e})"
            );
        }
    }
    println!(
        "largest relative difference {:e} (step {}, quantity {}) over {} steps",
        worst.0,
        worst.1,
        worst.2,
        patched.len()
    );
}

//! Closed-loop tests of the whole model on the rig. Short runs only; the 30 s acceptance
//! runs over the Psi range are `#[ignore]`d (run them with `cargo test -- --ignored`).
use felis_sim::experiment::{self, Protocol};
use felis_sim::{FallReason, Leg, Observation, ParamSet, Simulation, Status};

fn tuned() -> ParamSet {
    ParamSet::named("tuned").unwrap()
}

#[test]
fn rig_stands_at_neutral_with_physiological_loads() {
    // No Psi, no first step: the stance synergy holds the posture for a while.
    let mut sim = Simulation::new(tuned()).unwrap();
    sim.run_until(0.1);
    let o = sim.observe();
    assert_eq!(o.status, Status::Running);
    let total: f64 = o.legs.iter().map(|l| l.ground_force[1]).sum();
    // Trunk (2.2 kg, rear part carried by the legs) plus legs: about 25 N in all.
    assert!(
        (18.0..32.0).contains(&total),
        "vertical ground reaction {total:.1} N"
    );
    for l in &o.legs {
        assert!(l.contact);
        assert!(
            (8.0..16.0).contains(&l.ground_force[1]),
            "per leg {:.1} N",
            l.ground_force[1]
        );
    }
    assert!((o.hip[1] - 0.20).abs() < 0.01, "hip height {:.3}", o.hip[1]);
}

fn trace(seconds: f64) -> Vec<Observation> {
    let mut sim = Simulation::new(tuned()).unwrap();
    sim.set_psi(0.3).unwrap();
    let mut out = Vec::new();
    while sim.time() < seconds {
        if sim.step_count() == 100 {
            sim.first_step(Leg::Left);
        }
        if sim.step_count() == 1500 {
            sim.impulse("pelvis", [0.1, -0.05]).unwrap();
        }
        sim.step();
        out.push(sim.observe());
    }
    out
}

#[test]
fn same_inputs_give_bit_identical_traces() {
    let a = trace(1.5);
    let b = trace(1.5);
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        // PartialEq on f64 fields: bit-identical up to the sign of zero; compare bits too.
        assert_eq!(x, y, "diverged at t = {}", x.t);
        assert_eq!(
            serde_json::to_string(x).unwrap(),
            serde_json::to_string(y).unwrap()
        );
    }
}

#[test]
fn a_cloned_simulation_steps_on_bit_identically() {
    // Branch in mid-gait (contacts held, a push pending): the clone and the original see
    // the same inputs and must stay bit-identical, so a scan can branch its cases from one
    // shared lead-in instead of re-simulating it.
    let mut a = Simulation::new(ParamSet::named(felis_sim::params::DEFAULT_SET).unwrap()).unwrap();
    a.set_psi(0.3).unwrap();
    a.first_step(Leg::Left);
    a.run_until(2.0);
    a.impulse("pelvis", [0.5, 0.0]).unwrap();
    let mut b = a.clone();
    for k in 0..3000 {
        if k == 1000 {
            for s in [&mut a, &mut b] {
                s.set_psi(0.05).unwrap();
            }
        }
        a.step();
        b.step();
        let (x, y) = (a.observe(), b.observe());
        assert_eq!(x, y, "diverged at t = {}", x.t);
        assert_eq!(
            serde_json::to_string(&x).unwrap(),
            serde_json::to_string(&y).unwrap()
        );
    }
    assert_eq!(a.mechanics(), b.mechanics());
    // Debug text: a step without a lift-off has a NaN delay, which PartialEq would refuse.
    assert_eq!(format!("{:?}", a.gait()), format!("{:?}", b.gait()));
}

#[test]
fn bad_inputs_are_refused_and_change_nothing() {
    let mut sim = Simulation::new(tuned()).unwrap();
    sim.set_psi(0.2).unwrap();
    for bad in [f64::NAN, f64::INFINITY, -0.1, 1.5] {
        assert_eq!(sim.set_psi(bad).unwrap_err().field, "psi");
    }
    assert_eq!(sim.psi(), 0.2);
    assert_eq!(
        sim.impulse("pelvis", [1e9, 0.0]).unwrap_err().field,
        "impulse"
    );
    assert_eq!(
        sim.impulse("pelvis", [f64::NAN, 0.0]).unwrap_err().field,
        "impulse"
    );
    assert_eq!(sim.impulse("tail", [0.1, 0.0]).unwrap_err().field, "body");
    assert_eq!(
        sim.force("spine", [1.0, 0.0], -1.0).unwrap_err().field,
        "duration_s"
    );
    assert_eq!(sim.ramp_psi(0.3, f64::NAN).unwrap_err().field, "ramp_s");
    sim.run_until(0.2);
    assert!(!sim.fallen());
}

/// One accepted input at a point of the gait, on a walking model.
#[derive(Debug, Clone, Copy)]
enum Hit {
    Impulse(&'static str, [f64; 2]),
    Force(&'static str, [f64; 2], f64),
    /// Psi jumps between 0 and 1 every `period` s, five times.
    PsiJumps(f64),
}

/// The run after `hit` at `at` s: it stays finite at every step and ends walking, stalled
/// or fallen for a mechanical reason, never diverged. The error says how it failed.
fn survives(set: &str, hit: Hit, at: f64) -> Result<Status, String> {
    let mut sim = Simulation::new(ParamSet::named(set).unwrap()).unwrap();
    sim.set_psi(0.25).unwrap();
    sim.run_until(0.05);
    sim.first_step(Leg::Left);
    sim.run_until(at);
    let end = at + 1.5;
    match hit {
        Hit::Impulse(body, j) => sim.impulse(body, j).unwrap(),
        Hit::Force(body, f, d) => sim.force(body, f, d).unwrap(),
        Hit::PsiJumps(_) => {}
    }
    let mut k = 0;
    while sim.time() < end - 0.5 * sim.dt() && !sim.fallen() {
        if let Hit::PsiJumps(period) = hit {
            if k < 5 && sim.time() >= at + k as f64 * period {
                sim.set_psi(if k % 2 == 0 { 1.0 } else { 0.0 }).unwrap();
                k += 1;
            }
        }
        sim.step();
        // Every 10 ms (the fall check looks at the body's state at every step).
        if (sim.step_count().is_multiple_of(20) || sim.fallen()) && !sim.observe().all_finite() {
            return Err(format!("non-finite state at t = {}", sim.time()));
        }
    }
    if !sim.observe().all_finite() {
        return Err(format!("non-finite state at t = {}", sim.time()));
    }
    match sim.status() {
        Status::Fallen {
            reason: FallReason::Diverged,
            t,
        } => Err(format!("diverged at t = {t}")),
        s => Ok(s),
    }
}

#[test]
fn accepted_inputs_never_diverge() {
    // The largest inputs the API accepts, at many points of a step cycle, on the default
    // set and on `tuned`: impulses and forces with each component at its limit (or 0) on
    // every body, and Psi jumping between its bounds. No run may go non-finite or end
    // `diverged`: a divergence is a bug of the model, not an outcome.
    use felis_sim::sim::limits::{MAX_FORCE, MAX_IMPULSE};
    use felis_sim::sim::BODY_NAMES;
    use rayon::prelude::*;
    let corners: Vec<[f64; 2]> = [-1.0, 0.0, 1.0]
        .iter()
        .flat_map(|&x| [-1.0, 0.0, 1.0].map(|y| [x, y]))
        .filter(|v| *v != [0.0, 0.0])
        .collect();
    let mut cases = Vec::new();
    for set in [felis_sim::params::DEFAULT_SET, "tuned"] {
        for &body in &BODY_NAMES {
            for &[x, y] in &corners {
                for k in 0..4 {
                    let at = 2.0 + 0.17 * k as f64;
                    cases.push((
                        set,
                        Hit::Impulse(body, [x * MAX_IMPULSE, y * MAX_IMPULSE]),
                        at,
                    ));
                }
                cases.push((
                    set,
                    Hit::Force(body, [x * MAX_FORCE, y * MAX_FORCE], 1.0),
                    2.1,
                ));
            }
        }
        for period in [0.05, 0.2, 0.45] {
            cases.push((set, Hit::PsiJumps(period), 2.0));
        }
    }
    let outcomes: Vec<_> = cases
        .par_iter()
        .map(|&(set, hit, at)| (set, hit, at, survives(set, hit, at)))
        .collect();
    let bad: Vec<String> = outcomes
        .iter()
        .filter_map(|(set, hit, at, r)| {
            r.as_ref()
                .err()
                .map(|e| format!("{set} {hit:?} at {at} s: {e}"))
        })
        .collect();
    let falls = outcomes
        .iter()
        .filter(|o| matches!(o.3, Ok(Status::Fallen { .. })))
        .count();
    eprintln!(
        "{} runs: {falls} fell or stalled, {} broke",
        cases.len(),
        bad.len()
    );
    assert!(
        bad.is_empty(),
        "{} of {} runs broke:\n{}",
        bad.len(),
        cases.len(),
        bad.join("\n")
    );
    // After any of them, a reset (a new simulation from the same set) walks.
    let mut sim = Simulation::new(tuned()).unwrap();
    sim.set_psi(0.25).unwrap();
    sim.run_until(0.05);
    sim.first_step(Leg::Left);
    assert!(sim.run_until(4.0), "the reset model does not walk");
    assert!(sim.gait().steps(0).len() >= 4);
}

#[test]
fn short_walk_alternates() {
    let p = Protocol {
        warmup_s: 2.0,
        ..Protocol::constant(0.25, 8.0)
    };
    let (_, r) = experiment::run(tuned(), None, &p, |_, _| {}).unwrap();
    assert!(
        !r.fallen,
        "fell at {:?} ({:?})",
        r.fall_time_s, r.fall_reason
    );
    let lag = r.figures.phase_lag.expect("both legs stepped");
    assert!((0.4..=0.6).contains(&lag), "phase lag {lag}");
    assert!(
        r.figures.legs.left.steps >= 5 && r.figures.legs.right.steps >= 5,
        "{r:?}"
    );
    assert!(r.figures.speed_m_s > 0.1, "speed {}", r.figures.speed_m_s);
}

#[test]
fn a_fall_is_a_reported_state_not_a_panic() {
    // The spec's fallback body cannot carry the rig (musculoskeletal.md s6).
    let mut sim = Simulation::new(ParamSet::named("spec").unwrap()).unwrap();
    sim.set_psi(0.25).unwrap();
    sim.first_step(Leg::Left);
    assert!(!sim.run_until(3.0), "the spec set is expected to fall");
    let Status::Fallen { t, reason } = sim.status() else {
        panic!("not fallen")
    };
    assert!(t < 3.0);
    eprintln!("spec set fell at {t} s: {reason:?}");
    // Stepping after a fall changes nothing and reports nothing.
    let before = sim.observe();
    assert!(sim.step().is_empty());
    assert_eq!(sim.observe(), before);
    assert!(before.neurons.iter().all(|v| v.is_finite()));
}

#[test]
fn an_impulse_changes_the_forward_momentum() {
    // Two identical runs, one pushed forward on the pelvis at 0.6 s: just after the push
    // the support moves faster by about J / (total mass) (contacts absorb some).
    let run = |push: bool| {
        let mut sim = Simulation::new(tuned()).unwrap();
        sim.set_psi(0.3).unwrap();
        sim.run_until(0.05);
        sim.first_step(Leg::Left);
        sim.run_until(0.6);
        if push {
            sim.impulse("pelvis", [1.0, 0.0]).unwrap();
        }
        sim.step();
        sim.step();
        sim.observe().support_speed
    };
    let dv = run(true) - run(false);
    let b = tuned().body;
    let (t, s) = (&b.trunk, &b.segments);
    let mass = t.support_mass.value
        + t.spine_mass.value
        + t.pelvis_mass.value
        + 2.0 * (s.thigh.mass.value + s.shank.mass.value + s.foot.mass.value);
    assert!(
        dv > 0.3 / mass && dv < 1.5 / mass,
        "speed change {dv:.3} m/s for 1 N s on about {mass:.2} kg"
    );
}

#[test]
fn muscles_see_the_true_joint_velocities() {
    // rapier leaves the links' rigid-body velocities at the start of the last solver
    // substep; the muscles (force-velocity, semi-implicit damping) must read the
    // multibody's generalized velocities, the state the step ends with. Through a walk
    // with contacts (where the two differ most), the speed each muscle saw at step k must
    // be the one its geometry gives from the generalized velocities after step k - 1.
    let params = tuned();
    let muscles = felis_sim::muscle::MuscleSet::from_params(&params.body);
    let mut sim = Simulation::new(params).unwrap();
    sim.set_psi(0.3).unwrap();
    sim.first_step(Leg::Left);
    let mut worst: f64 = 0.0;
    while sim.time() < 1.5 {
        let before = [0, 1].map(|l| {
            let (q, _) = sim.body().joints(l);
            (q, sim.body().generalized_velocities(l))
        });
        sim.step();
        let o = sim.observe();
        for (l, (q, qd)) in before.iter().enumerate() {
            let expected = muscles.states(q, qd, &[0.0; 7], &Default::default());
            for (m, e) in o.legs[l].muscles.iter().zip(expected) {
                worst = worst.max((m.v - e.v).abs());
            }
        }
    }
    assert!(
        worst < 1e-9,
        "muscle speed off the true one by up to {worst:.3e} /s"
    );
}

#[test]
fn a_stall_ends_the_run_and_standing_before_the_first_step_is_not_one() {
    // With a stall time shorter than any swing, the first step itself stalls: the left
    // leg lifts off and cannot touch down again within 50 ms.
    let mut p = tuned();
    p.sim.fall.stall_s.value = 0.05;
    let mut sim = Simulation::new(p.clone()).unwrap();
    sim.set_psi(0.3).unwrap();
    // Standing, no first step evoked: the legs are not expected to step (0.3 s, six
    // stall times; standing much longer, the rig sinks).
    assert!(
        sim.run_until(0.3),
        "ended before the first step: {:?}",
        sim.status()
    );
    sim.first_step(Leg::Left);
    assert!(!sim.run_until(2.0));
    let Status::Fallen { t, reason } = sim.status() else {
        panic!("not ended")
    };
    assert_eq!(reason, felis_sim::FallReason::Stalled);
    // No earlier than 50 ms after the first step; a touch-down of the stance leg (its
    // contact chatters as the load shifts) restarts that leg's clock, so not at once.
    assert!((0.349..0.5).contains(&t), "stalled at {t}");
    // The default 1.5 s is far longer than the walking cycle: the walk never stalls.
    let (_, r) = experiment::run(tuned(), None, &Protocol::constant(0.3, 6.0), |_, _| {}).unwrap();
    assert!(!r.fallen, "{:?}", r.fall_reason);
}

/// The observed centre of mass lies within the cat (between hip and support, below the
/// trunk, above the ground) from the first step on: rapier has no mass properties before
/// its first step, so the observation computes it from the parameters.
#[test]
fn the_centre_of_mass_lies_within_the_cat() {
    let mut sim =
        Simulation::new(ParamSet::named(felis_sim::params::DEFAULT_SET).unwrap()).unwrap();
    for t_end in [0.0, 0.5, 2.0] {
        sim.run_until(t_end);
        let o = sim.observe();
        let [x, y] = o.com;
        assert!(
            o.hip[0] < x && x < o.support.x && 0.0 < y && y < o.hip[1].max(o.support.y),
            "t = {t_end}: com {:?}, hip {:?}, support ({}, {})",
            o.com,
            o.hip,
            o.support.x,
            o.support.y
        );
    }
}

/// The default set walking at Psi 0.05 for `seconds` with substep `dt` (s), one substep:
/// the support's position at `from` s and at the end, and the deepest the toes sank into
/// the ground in stance (m).
fn walk_at(dt: f64, from: f64, seconds: f64) -> (f64, f64, f64) {
    let params = ParamSet::named(felis_sim::params::DEFAULT_SET).unwrap();
    let toe_radius = params.body.toe_radius.value;
    let mut sink: f64 = 0.0;
    let mut at_from = None;
    let (sim, _) = experiment::run(
        params,
        Some(dt),
        &Protocol::constant(0.05, seconds),
        |sim, _| {
            let o = sim.observe();
            for l in o.legs.iter().filter(|l| l.contact) {
                sink = sink.max(toe_radius - l.points[3][1]);
            }
            if at_from.is_none() && sim.time() >= from - 1e-9 {
                at_from = Some(o.support.x);
            }
        },
    )
    .unwrap();
    (at_from.unwrap(), sim.observe().support.x, sink)
}

#[test]
fn the_ground_is_rigid_and_the_walk_converges_with_the_time_step() {
    // A soft contact whose depth depends on the substep moves the touch sensor's lift-off
    // with it (rapier's 60 Hz contact: 0.4-0.9 mm at dt 0.5 ms, 0.04 mm at 8 us), and the
    // gait with it. The ground must stay rigid at every step length, and the walk must
    // converge: halving dt from 1 ms to 0.125 ms, the distance walked from 4 to 12 s comes
    // closer to the 62.5 us run's at every halving, and the default 0.25 ms is within 1 %.
    // The window starts after the start-up: at Psi 0.05 `physio-p9`'s swinging toe grazes
    // the ground in its first steps at some substeps and not at others, so the first 2 s
    // differ by up to 6 % (README, "Physics").
    let dts = [1.0, 0.5, 0.25, 0.125, 0.0625];
    let runs: Vec<(f64, f64, f64)> = dts
        .iter()
        .map(|&ms| walk_at(ms * 1e-3, 4.0, 12.0))
        .collect();
    for (dt, (_, _, sink)) in dts.iter().zip(&runs) {
        assert!(
            *sink < 2e-5,
            "dt {dt} ms: the toe sank {:.3} mm",
            sink * 1e3
        );
    }
    let x: Vec<f64> = runs.iter().map(|r| r.1 - r.0).collect();
    let reference = x[4];
    assert!(reference > 1.5, "walked only {reference:.3} m in 8 s");
    let off: Vec<f64> = x[..4]
        .iter()
        .map(|x| (x - reference).abs() / reference)
        .collect();
    assert!(
        off.windows(2).all(|o| o[1] < o[0]),
        "distances {x:.5?} do not converge"
    );
    assert!(off[2] < 0.01, "dt 0.25 ms is {:.2} % off", off[2] * 100.0);
    eprintln!("distances from 4 to 12 s {x:.5?}, off {off:.5?}");
}

#[test]
fn a_scans_branches_give_each_cases_own_run() {
    // The scans branch their cases from one shared walk; each must end exactly as the
    // case run on its own from t = 0. Two pushes of opposite sign at the same phase, one at
    // another phase; abrupt Psi steps both ways, at two phases (0.45 -> 0.05 stalls at some).
    use felis_sim::robustness::{self as rb, PushCase};
    let p = ParamSet::named(felis_sim::params::DEFAULT_SET).unwrap();
    let cases: Vec<PushCase> = [(0.5, 1.0), (0.0, 1.0), (0.0, -1.0)]
        .map(|(phase, impulse)| PushCase {
            psi: 0.3,
            phase,
            impulse,
        })
        .into();
    let (t0, period) = rb::cycle(&p, None, 0.3, 4.0).unwrap().unwrap();
    let branches = rb::push_branches(&p, None, 0.3, &cases, 4.0)
        .unwrap()
        .unwrap();
    assert_eq!(branches.len(), cases.len());
    for (b, c) in branches.into_iter().zip(&cases) {
        let alone = rb::push(&p, None, *c, t0 + c.phase * period).unwrap();
        assert_eq!(format!("{:?}", b.finish()), format!("{alone:?}"));
    }
    let steps = rb::psi_step_branches(&p, None, 0.45, &[0.05, 0.25], 4.0, 4.0, 2).unwrap();
    assert_eq!(steps.len(), 4);
    for b in steps {
        let (to, t) = (b.to, b.t_step_s);
        let alone = rb::psi_step(&p, None, 0.45, to, t, 4.0).unwrap();
        assert_eq!(format!("{:?}", b.finish()), format!("{alone:?}"));
    }
}

#[test]
fn a_stance_that_ends_under_load_is_counted() {
    // Walking, a stance ends in double support. physio-p3's abrupt drop of Psi from 0.45
    // to 0.05 at 10.07 s (README, "Why the drop stalls") ends one at 10.11 s while the
    // other leg swings: Sol's force fell below NF of E's 5 N under load. (The default,
    // physio-p10, and physio-p9 before it, keep that drop.)
    let mut sim = Simulation::new(ParamSet::named("physio-p3").unwrap()).unwrap();
    sim.set_psi(0.45).unwrap();
    sim.first_step(Leg::Left);
    assert!(sim.run_until(5.0));
    sim.start_mechanics();
    assert!(sim.run_until(10.07));
    let walking = sim.mechanics().switch_to_f;
    assert!(walking.switches >= 12, "{walking:?}");
    assert_eq!(walking.sole_support, 0, "{walking:?}");
    sim.start_mechanics();
    sim.set_psi(0.05).unwrap();
    sim.run_until(10.3);
    let dropped = sim.mechanics().switch_to_f;
    assert!(dropped.sole_support >= 1, "{dropped:?}");
}

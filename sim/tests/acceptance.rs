//! The acceptance runs: 30 s at every Psi in 0.05..0.45, dt halving, Psi changes.
//! Long: `#[ignore]`d; run with `cargo test --release -p felis-sim --test acceptance -- --ignored`.
use felis_sim::experiment::{self, Protocol, Report};
use felis_sim::ParamSet;

const PSIS: [f64; 9] = [0.05, 0.10, 0.15, 0.20, 0.25, 0.30, 0.35, 0.40, 0.45];

fn run(psi: f64, dt: Option<f64>) -> Report {
    let p = Protocol::constant(psi, 30.0);
    experiment::run(ParamSet::named("tuned").unwrap(), dt, &p, |_, _| {})
        .unwrap()
        .1
}

fn sweep() -> Vec<Report> {
    std::thread::scope(|s| {
        let handles: Vec<_> = PSIS
            .iter()
            .map(|&psi| s.spawn(move || run(psi, None)))
            .collect();
        handles.into_iter().map(|h| h.join().unwrap()).collect()
    })
}

#[test]
#[ignore]
fn walks_30s_alternating_over_the_psi_range() {
    for r in sweep() {
        let f = &r.figures;
        eprintln!(
            "psi {:.2}: speed {:.3}, lag {:?}, steps {}/{}, stance {:.3}, swing {:.3}, duty {:.2}, AEP {:.3}, PEP {:.3}",
            r.psi, f.speed_m_s, f.phase_lag, f.legs.left.steps, f.legs.right.steps,
            f.legs.left.mean.stance_s, f.legs.left.mean.swing_s, f.legs.left.mean.duty, f.legs.left.mean.aep_m, f.legs.left.mean.pep_m
        );
        assert!(
            !r.fallen,
            "psi {}: fell at {:?} ({:?})",
            r.psi, r.fall_time_s, r.fall_reason
        );
        let lag = f.phase_lag.unwrap_or(f64::NAN);
        assert!((0.4..=0.6).contains(&lag), "psi {}: phase lag {lag}", r.psi);
        assert!(
            f.legs.left.steps >= 10 && f.legs.right.steps >= 10,
            "psi {}: steps",
            r.psi
        );
    }
}

#[test]
#[ignore]
fn speed_rises_with_psi() {
    let runs = sweep();
    for w in runs.windows(2) {
        assert!(
            w[1].figures.speed_m_s > w[0].figures.speed_m_s,
            "speed {:.3} at psi {} not above {:.3} at psi {}",
            w[1].figures.speed_m_s,
            w[1].psi,
            w[0].figures.speed_m_s,
            w[0].psi
        );
    }
}

#[test]
#[ignore]
fn halving_the_time_step_changes_the_gait_by_less_than_5_percent() {
    for psi in [0.05, 0.25, 0.45] {
        let (a, b) = std::thread::scope(|s| {
            let a = s.spawn(move || run(psi, Some(0.0005)));
            let b = s.spawn(move || run(psi, Some(0.00025)));
            (a.join().unwrap(), b.join().unwrap())
        });
        let rel = |x: f64, y: f64| (x - y).abs() / x.abs().max(1e-9);
        let (fa, fb) = (&a.figures, &b.figures);
        for (what, x, y) in [
            ("speed", fa.speed_m_s, fb.speed_m_s),
            (
                "period",
                fa.legs.left.mean.period_s,
                fb.legs.left.mean.period_s,
            ),
            ("duty", fa.legs.left.mean.duty, fb.legs.left.mean.duty),
        ] {
            eprintln!("psi {psi}: {what} {x:.4} vs {y:.4}");
            assert!(
                rel(x, y) < 0.05,
                "psi {psi}: {what} {x} at dt 0.5 ms vs {y} at 0.25 ms"
            );
        }
    }
}

fn schedule_speeds(schedule: Vec<(f64, f64)>, ramp: f64, duration: f64) -> Vec<f64> {
    let p = Protocol {
        psi_schedule: schedule,
        psi_ramp_s: ramp,
        ..Protocol::constant(0.1, duration)
    };
    let (_, r) = experiment::run(ParamSet::named("tuned").unwrap(), None, &p, |_, _| {}).unwrap();
    assert!(!r.fallen, "fell at {:?}", r.fall_time_s);
    let v: Vec<f64> = r
        .segments
        .unwrap()
        .iter()
        .map(|s| s.figures.speed_m_s)
        .collect();
    eprintln!("segment speeds {v:?}");
    v
}

#[test]
#[ignore]
fn raising_and_lowering_psi_in_steps_raises_and_lowers_speed() {
    // Fig. 9 style: a staircase up and down in one run.
    let v = schedule_speeds(
        vec![
            (0.0, 0.1),
            (10.0, 0.25),
            (20.0, 0.4),
            (30.0, 0.25),
            (40.0, 0.1),
        ],
        0.0,
        50.0,
    );
    assert!(
        v[0] < v[1] && v[1] < v[2] && v[2] > v[3] && v[3] > v[4],
        "{v:?}"
    );
    // and back to the same speeds: no hysteresis
    assert!(
        (v[0] - v[4]).abs() < 0.02 && (v[1] - v[3]).abs() < 0.02,
        "{v:?}"
    );
}

#[test]
#[ignore]
fn large_psi_changes_need_a_ramp() {
    // 0.1 -> 0.4 -> 0.1 as steps falls ~2.6 s after the drop (a finding, see README);
    // ramped over 2 s it walks and the speed follows Psi.
    let v = schedule_speeds(vec![(0.0, 0.1), (10.0, 0.4), (20.0, 0.1)], 2.0, 30.0);
    assert!(v[1] > v[0] + 0.1 && v[1] > v[2] + 0.1, "{v:?}");
}

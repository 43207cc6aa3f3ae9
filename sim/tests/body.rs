//! The rig's mechanics against hand-computed values.
use felis_sim::body::Body;
use felis_sim::ParamSet;

const DT: f64 = 0.0005;

/// The rig lifted clear of the ground, weightless.
fn floating() -> Body {
    let mut p = ParamSet::named("tuned").unwrap();
    p.body.trunk.hinge_height.value = 0.5;
    let mut b = Body::new(&p.body, DT, 4);
    b.set_gravity([0.0, 0.0]);
    b
}

fn drive(b: &mut Body, tau_hip: f64, damping: [f64; 3], steps: usize) -> ([f64; 3], [f64; 3]) {
    for _ in 0..steps {
        b.begin_step();
        for leg in 0..2 {
            for (j, &c) in damping.iter().enumerate() {
                b.set_damping(leg, j, c);
            }
        }
        b.apply_joint_torques(0, &[tau_hip, 0.0, 0.0]);
        b.step();
    }
    b.joints(0)
}

#[test]
fn starts_at_the_neutral_posture() {
    let b = floating();
    let (q, qd) = b.joints(0);
    for j in 0..3 {
        assert!((q[j] - b.neutral()[j]).abs() < 1e-9, "joint {j}: {q:?}");
        assert_eq!(qd[j], 0.0);
    }
    // Toe about 0.195 m below the hip and about 2 cm behind it (musculoskeletal.md s1).
    let pts = b.leg_points(0);
    assert!(((pts[0][1] - pts[3][1]) - 0.1954).abs() < 1e-3, "{pts:?}");
    assert!(((pts[3][0] - pts[0][0]) + 0.0234).abs() < 1e-3, "{pts:?}");
}

#[test]
fn joint_damping_is_exact_no_hidden_damping() {
    // A hip torque against the joint's damping only: terminal speed tau / c. (rapier adds
    // 0.1 N m s/rad to every angular multibody DoF by default; Body removes it.)
    let mut b = floating();
    let (_, qd) = drive(&mut b, -0.1, [0.2; 3], 800);
    assert!(
        (qd[0] + 0.5).abs() < 0.01,
        "hip speed {} rad/s, expected -0.5",
        qd[0]
    );
}

#[test]
fn free_hip_accelerates_as_its_inertia_says() {
    // Knee and ankle held by a very stiff (implicit) damping, so the leg turns as one rigid
    // body about the hip: I = sum of the link inertias about the hip at neutral.
    let mut b = floating();
    let (q0, _) = b.joints(0);
    let (q, _) = drive(&mut b, -0.01, [0.0, 1e4, 1e4], 20);
    let t: f64 = 20.0 * DT;
    let p = ParamSet::named("tuned").unwrap().body.segments;
    let pts = b.leg_points(0);
    let hip = pts[0];
    let mut inertia = 0.0;
    for (k, s) in [&p.thigh, &p.shank, &p.foot].iter().enumerate() {
        let (l, w, m) = (s.length.value, s.side.value, s.mass.value);
        let mid = [
            (pts[k][0] + pts[k + 1][0]) / 2.0,
            (pts[k][1] + pts[k + 1][1]) / 2.0,
        ];
        let d2 = (mid[0] - hip[0]).powi(2) + (mid[1] - hip[1]).powi(2);
        inertia += m * (l * l + w * w) / 12.0 + m * d2;
    }
    // The trunk recoils about its hinge (spine rod + pelvis point mass), adding to the joint
    // angle; symplectic Euler over n steps moves a (n + 1) / n times the continuous value.
    let tr = ParamSet::named("tuned").unwrap().body.trunk;
    let (l, m_sp, m_pe) = (
        tr.spine_length.value,
        tr.spine_mass.value,
        tr.pelvis_mass.value,
    );
    let trunk = m_sp * l * l / 3.0 + m_pe * l * l;
    let n = 20.0;
    let expected = 0.5 * 0.01 * (1.0 / inertia + 1.0 / trunk) * t * t * (n + 1.0) / n;
    let moved = q0[0] - q[0];
    // The support's freedom to slide is left out: within 5%.
    assert!(
        (moved / expected - 1.0).abs() < 0.05,
        "moved {moved:.3e} rad, expected {expected:.3e}"
    );
}

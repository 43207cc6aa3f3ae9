//! The leg controller alone, under synthetic sensory input (no body).
use felis_sim::network::{Kind, Network, Sensors};
use felis_sim::{LegController, Muscle, ParamSet, Phase};

const DT: f64 = 0.0005;

fn lc() -> LegController {
    let p = ParamSet::named("spec").unwrap();
    let mut lc = LegController::new(&p.controller, DT).unwrap();
    lc.start_in(Phase::E);
    lc
}

fn sensors(x_ip: f64, x_ab: f64, f_sol: f64, contact: bool) -> Sensors {
    let mut s = Sensors {
        x: [0.85; 7],
        contact,
        ..Default::default()
    };
    s.x[Muscle::IP.index()] = x_ip;
    s.x[Muscle::AB.index()] = x_ab;
    s.f[Muscle::Sol.index()] = f_sol;
    s
}

/// Step for `secs`; return the time of the first phase change (s), if any.
fn run(lc: &mut LegController, s: &Sensors, secs: f64) -> Option<f64> {
    let start = lc.phase();
    let mut switched = None;
    for k in 0..(secs / DT).round() as usize {
        lc.step(s, 0.2, 0.0);
        if switched.is_none() && lc.phase() != start {
            switched = Some((k + 1) as f64 * DT);
        }
    }
    switched
}

#[test]
fn npg_holds_stance_while_loaded_even_with_hip_extended() {
    let mut lc = lc();
    assert_eq!(run(&mut lc, &sensors(0.95, 0.7, 20.0, true), 1.0), None);
    assert_eq!(lc.phase(), Phase::E);
}

#[test]
fn npg_holds_stance_while_unloaded_if_hip_not_extended() {
    let mut lc = lc();
    // x_IP below PF_E's offset 0.8: T1 of E cannot reach threshold (H -> T1 alone is 1.0).
    assert_eq!(run(&mut lc, &sensors(0.78, 0.7, 0.0, false), 1.0), None);
}

#[test]
fn npg_switches_to_swing_when_unloaded_and_hip_extended_then_back_when_ab_stretched() {
    let mut lc = lc();
    run(&mut lc, &sensors(0.95, 0.7, 20.0, true), 0.3);
    let t = run(&mut lc, &sensors(0.95, 0.7, 0.0, false), 1.0).expect("E -> F");
    assert!(t < 0.3, "E -> F after {t} s");
    assert_eq!(lc.phase(), Phase::F);
    // AB not yet stretched to 0.9: NF of F holds the flexor phase.
    assert_eq!(run(&mut lc, &sensors(0.8, 0.85, 0.0, false), 1.0), None);
    assert_eq!(lc.phase(), Phase::F);
    let t = run(&mut lc, &sensors(0.8, 0.95, 0.0, false), 0.5).expect("F -> E");
    assert!(t < 0.1, "F -> E after {t} s");
    assert_eq!(lc.phase(), Phase::E);
}

#[test]
fn oscillator_configuration_alternates_without_feedback() {
    let p = ParamSet::named("oscillator").unwrap();
    let mut lc = LegController::new(&p.controller, DT).unwrap();
    lc.start_in(Phase::E);
    let s = sensors(0.8, 0.8, 0.0, false);
    let mut changes = 0;
    let mut last = lc.phase();
    for _ in 0..(2.0 / DT) as usize {
        lc.step(&s, 0.2, 0.0);
        if lc.phase() != last {
            changes += 1;
            last = lc.phase();
        }
    }
    assert!(changes >= 6, "only {changes} phase changes in 2 s");
}

/// Synergy on/off times relative to the start of the phase that allows it.
#[derive(Debug, Default)]
struct Timing {
    on: [Option<f64>; 4],
    off: [Option<f64>; 4],
}

fn timing(lc: &mut LegController, s: impl Fn(f64) -> Sensors, secs: f64) -> Timing {
    let mut t = Timing::default();
    let mut prev = lc.synergy_active();
    for k in 0..(secs / DT).round() as usize {
        let time = k as f64 * DT;
        lc.step(&s(time), 0.2, 0.0);
        let now = lc.synergy_active();
        for i in 0..4 {
            if now[i] && !prev[i] && t.on[i].is_none() {
                t.on[i] = Some(time + DT);
            }
            if !now[i] && prev[i] && t.off[i].is_none() {
                t.off[i] = Some(time + DT);
            }
        }
        prev = now;
    }
    t
}

fn within(actual: Option<f64>, expected: f64, what: &str) {
    let a = actual.unwrap_or_else(|| panic!("{what}: never happened"));
    assert!(
        (a - expected).abs() <= 0.005,
        "{what}: {:.1} ms, expected {:.1} ms +- 5",
        a * 1e3,
        expected * 1e3
    );
}

/// A controller that stood loaded for 0.3 s, then was unloaded with the hip extended:
/// returned at the first step of the flexor phase.
fn at_swing_onset() -> LegController {
    let mut lc = lc();
    run(&mut lc, &sensors(0.95, 0.7, 20.0, true), 0.3);
    let unloaded = sensors(0.95, 0.7, 0.0, false);
    while lc.phase() == Phase::E {
        lc.step(&unloaded, 0.2, 0.0);
    }
    lc
}

#[test]
fn moss_flexor_timing_lo_50ms_sw_from_20ms() {
    let mut lc = at_swing_onset();
    let t = timing(&mut lc, |_| sensors(0.8, 0.8, 0.0, false), 0.3);
    within(t.on[0], 0.0, "LO on");
    within(t.off[0], 0.050, "LO off");
    within(t.on[1], 0.020, "SW on");
    assert_eq!(t.off[1], None, "SW lasts while F lasts");
    assert_eq!((t.on[2], t.on[3]), (None, None), "no extensor synergy in F");
    // The stance synergy of the ending extensor phase stops within 10 ms (measured 8).
    assert!(
        t.off[3].is_some_and(|x| x <= 0.010),
        "ST off {:?}",
        t.off[3]
    );
}

#[test]
fn moss_extensor_timing_td_until_contact_st_from_contact() {
    let mut lc = at_swing_onset();
    run(&mut lc, &sensors(0.8, 0.8, 0.0, false), 0.2);
    let stretched = sensors(0.8, 0.95, 0.0, false);
    while lc.phase() == Phase::F {
        lc.step(&stretched, 0.2, 0.0);
    }
    // Touch-down 60 ms into the extensor phase; the foot bounces off at 150-170 ms.
    let contact = |t: f64| (0.060..0.150).contains(&t) || t >= 0.170;
    let t = timing(&mut lc, |t| sensors(0.8, 0.95, 10.0, contact(t)), 0.3);
    within(t.on[2], 0.0, "TD on");
    within(t.off[2], 0.060, "TD off at contact");
    within(t.on[3], 0.060, "ST on at contact");
    assert_eq!(t.off[3], None, "ST lasts while E lasts, bounce or not");
    assert!(
        !lc.synergy_active()[2],
        "TD does not restart after a bounce"
    );
    // The swing synergy of the ending flexor phase stops within 20 ms (measured 16).
    assert!(
        t.off[1].is_some_and(|x| x <= 0.020),
        "SW off {:?}",
        t.off[1]
    );
}

#[test]
fn neuron_names_are_stable() {
    let lc = lc();
    for name in [
        "npg/E/H",
        "npg/F/T1",
        "npg/E/NF",
        "moss/ST/pathway9",
        "moss/ST/pathway9/VG",
        "moss/LO/IM/PB",
        "moss/SW/IS",
        "pfcm/IN3",
        "mn/VL",
        "TI",
    ] {
        assert!(lc.output_of(name).is_some(), "{name}");
    }
    // 2 x 7 NPG neurons
    assert_eq!(
        lc.neuron_names()
            .iter()
            .filter(|n| n.starts_with("npg/"))
            .count(),
        14
    );
}

/// The update rule of `felis_sim::network` read as plainly as it is written: dynamic
/// neurons on the previous outputs, then IM, VG and MN in that order, each summing its
/// synapses in one loop in connection order. The compiled step must equal it bit for bit.
struct Reference {
    state: Vec<felis_sim::neuron::State>,
    out: Vec<f64>,
}

impl Reference {
    fn step(&mut self, net: &Network, sensors: &Sensors) {
        let sums = |out: &[f64], i: usize| {
            let (mut exc, mut inh) = (0.0, 0.0);
            for s in net.inputs(i) {
                let x = out[s.from] * s.weight;
                if s.weight >= 0.0 {
                    exc += x;
                } else {
                    inh -= x;
                }
            }
            (exc, inh)
        };
        let prev = self.out.clone();
        for i in 0..prev.len() {
            let (exc, inh) = sums(&prev, i);
            self.out[i] = match net.kind(i) {
                Kind::Inter(n) => n.step(&mut self.state[i], exc, inh),
                Kind::Sensory(n, sig) => {
                    let (s, ds) = sensors.read(sig);
                    n.step(&mut self.state[i], s, ds, inh)
                }
                _ => continue,
            };
        }
        for rank in 0..3 {
            for i in 0..prev.len() {
                self.out[i] = match (rank, net.kind(i)) {
                    (0, Kind::Instant { gamma, theta }) => {
                        let (exc, inh) = sums(&self.out, i);
                        felis_sim::neuron::instant_linear(exc, inh, gamma, theta)
                    }
                    (1, Kind::VariableGain) => {
                        let (mut c1, mut c2) = (0.0, 0.0);
                        for s in net.inputs(i) {
                            let x = self.out[s.from] * s.weight;
                            if s.ch2 {
                                c2 += x
                            } else {
                                c1 += x
                            }
                        }
                        c1 * c2
                    }
                    (2, Kind::Motor { clip }) => {
                        let sum: f64 = net
                            .inputs(i)
                            .iter()
                            .map(|s| self.out[s.from] * s.weight)
                            .sum();
                        felis_sim::neuron::motor(sum, clip)
                    }
                    _ => continue,
                };
            }
        }
    }
}

/// Both shipped controller sets, 40,000 steps of drifting synthetic sensors, Psi and the
/// stimulus: every output and state of the compiled network equals the reference's, bit for
/// bit, at every step (the step is a faster reading of the same rule, not a new rule).
#[test]
fn the_compiled_step_equals_the_update_rule() {
    for set in ["physio-p10", "spec"] {
        let p = ParamSet::named(set).unwrap();
        let mut lc = LegController::new(&p.controller, DT).unwrap();
        lc.start_in(Phase::E);
        let mut net = lc.network().clone();
        let n = net.names().len();
        let mut reference = Reference {
            state: (0..n).map(|i| net.state(i)).collect(),
            out: net.outputs().to_vec(),
        };
        let (ti, psi, stim) = (
            net.index("TI").unwrap(),
            net.index("psi").unwrap(),
            net.index("stim").unwrap(),
        );
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut noise = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut s = Sensors::default();
        for k in 0..40_000 {
            for m in 0..7 {
                let x = s.x[m];
                s.x[m] = (x + 0.02 * (noise() - 0.5)).clamp(0.3, 1.6);
                s.v[m] = (s.x[m] - x) / DT;
                s.f[m] = 60.0 * noise() * noise();
            }
            if k % 700 == 0 {
                s.contact = !s.contact;
            }
            let drive = [
                (ti, 1.0),
                (psi, 0.5 * noise()),
                (stim, f64::from(k % 5000 < 100)),
            ];
            for (i, v) in drive {
                net.set_source(i, v);
                reference.out[i] = v;
            }
            net.step(&s);
            reference.step(&net, &s);
            for i in 0..n {
                let (a, b) = (net.outputs()[i], reference.out[i]);
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{set}: step {k}, {}: {a} vs {b}",
                    net.names()[i]
                );
                assert_eq!(
                    net.state(i),
                    reference.state[i],
                    "{set}: step {k}, {}",
                    net.names()[i]
                );
            }
        }
    }
}

//! The Leg Controller (LC) of Maufroy et al. (2008): NPG, MOSS and PFCM, built as one
//! [`Network`] from the parameter set. Neuron names are stable (`npg/E/H`,
//! `moss/ST/pathway9`, `moss/ST/pathway9/VG`, `moss/LO/IM/PB`, `pfcm/IN1`, `mn/VL`).

use crate::network::{Kind, Network, Sensors, Signal};
use crate::neuron::{filter_gain, Interneuron, Sensory};
use crate::params::{ControllerParams, NeuronP, ParamError, SensoryP};
use crate::{Muscle, MUSCLES, SYNERGIES};

/// The NPG modules.
#[cfg_attr(feature = "schema", derive(utoipa::ToSchema))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Phase {
    /// Extensor module active (stance).
    E,
    /// Flexor module active (swing).
    F,
}

#[derive(Debug, Clone, PartialEq)]
pub struct LegController {
    net: Network,
    ti: usize,
    psi: usize,
    stim: usize,
    h: [usize; 2],
    ig: [usize; 4],
    /// |IG -> target| weight: the gate's inhibition is `min(w * u_IG, 1)`.
    gate_w: f64,
    mn: [usize; 7],
    /// The NPG's sensory neurons, in [`crate::npg_sensors::NPG_SENSORS`] order (None where
    /// a set has none of that name).
    npg_sn: [Option<usize>; 4],
}

fn perr(path: impl Into<String>, message: impl Into<String>) -> ParamError {
    ParamError {
        path: path.into(),
        message: message.into(),
    }
}

fn inter(p: &NeuronP, dt: f64, linear: bool) -> Kind {
    Kind::Inter(Interneuron {
        gamma: p.gamma.value,
        theta: p.theta.value,
        k: filter_gain(p.tau_ms.value * 1e-3, dt),
        linear,
    })
}

fn sensory(p: &SensoryP, tau_ms: f64, dt: f64, path: &str) -> Result<Kind, ParamError> {
    let sig = Signal::parse(&p.signal).ok_or_else(|| {
        perr(
            format!("{path}.signal"),
            format!("unknown signal `{}`", p.signal),
        )
    })?;
    if !matches!(sig, Signal::Length(_)) && p.kv.value != 0.0 {
        return Err(perr(
            format!("{path}.kv"),
            "Kv needs a length signal (its derivative is v_m)",
        ));
    }
    Ok(Kind::Sensory(
        Sensory {
            kp: p.kp.value,
            kv: p.kv.value,
            s_off: p.s_off.value,
            k: filter_gain(tau_ms * 1e-3, dt),
        },
        sig,
    ))
}

/// Split `"A -> B"`.
fn endpoints<'a>(key: &'a str, path: &str) -> Result<(&'a str, &'a str), ParamError> {
    key.split_once(" -> ")
        .map(|(a, b)| (a.trim(), b.trim()))
        .ok_or_else(|| perr(format!("{path}.{key}"), "synapse keys are `FROM -> TO`"))
}

fn wire(
    net: &mut Network,
    from: &str,
    to: &str,
    w: f64,
    ch2: bool,
    path: &str,
) -> Result<(), ParamError> {
    net.connect_named(from, to, w, ch2)
        .map_err(|m| perr(path, m))
}

/// Add a neuron; a duplicate name is an error at `path`.
fn add(net: &mut Network, name: String, kind: Kind, path: &str) -> Result<usize, ParamError> {
    net.add(name, kind).map_err(|m| perr(path, m))
}

/// NPG (Tables 3, 4): its interneurons, sensory neurons and synapses; returns E/H and F/H.
fn build_npg(net: &mut Network, p: &ControllerParams, dt: f64) -> Result<[usize; 2], ParamError> {
    let npg = &p.npg;
    for (name, n) in &npg.interneurons {
        add(
            net,
            format!("npg/{name}"),
            inter(n, dt, false),
            "controller.npg.interneurons",
        )?;
    }
    for (name, s) in &npg.sensory {
        let path = format!("controller.npg.sensory.{name}");
        let kind = sensory(s, s.tau_ms.value, dt, &path)?;
        add(net, format!("npg/{name}"), kind, &path)?;
    }
    let npg_name = |n: &str| match n {
        "TI" | "stim" | "psi" => n.to_string(),
        _ => format!("npg/{n}"),
    };
    for (key, w) in &npg.synapses {
        let path = format!("controller.npg.synapses.{key}");
        let (a, b) = endpoints(key, "controller.npg.synapses")?;
        wire(net, &npg_name(a), &npg_name(b), w.value, false, &path)?;
    }
    let h = [
        net.index("npg/E/H")
            .ok_or_else(|| perr("controller.npg.interneurons", "missing E/H"))?,
        net.index("npg/F/H")
            .ok_or_else(|| perr("controller.npg.interneurons", "missing F/H"))?,
    ];
    Ok(h)
}

/// MOSS (section 3): [A] IS/IE/IG per synergy with its feed-forward IMs, [B] the feedback
/// pathways (sensory neuron and VG each); returns each synergy's IG.
fn build_moss(net: &mut Network, p: &ControllerParams, dt: f64) -> Result<[usize; 4], ParamError> {
    let moss = &p.moss;
    let contact = sensory(
        &moss.contact_sn,
        moss.contact_sn.tau_ms.value,
        dt,
        "controller.moss.contact_sn",
    )?;
    add(
        net,
        "moss/contact".into(),
        contact,
        "controller.moss.contact_sn",
    )?;
    let gate = moss.gate_weight.value;
    let im_kind = Kind::Instant {
        gamma: moss.im.gamma.value,
        theta: moss.im.theta.value,
    };
    let mut ig = [0; 4];
    for (k, syn) in SYNERGIES.iter().enumerate() {
        ig[k] = build_synergy(net, moss, syn, gate, im_kind, dt)?;
    }
    for (no, pw) in &moss.pathways {
        build_pathway(net, moss, *no, pw, gate, dt)?;
    }
    Ok(ig)
}

/// One synergy's IS, IE and IG, its local synapses and its feed-forward IMs; returns IG.
fn build_synergy(
    net: &mut Network,
    moss: &crate::params::MossParams,
    syn: &str,
    gate: f64,
    im_kind: Kind,
    dt: f64,
) -> Result<usize, ParamError> {
    let path = format!("controller.moss.synergies.{syn}");
    let s = moss
        .synergies
        .get(syn)
        .ok_or_else(|| perr(&path, "missing synergy"))?;
    for (part, n) in [("IS", &s.is), ("IE", &s.ie), ("IG", &s.ig)] {
        add(
            net,
            format!("moss/{syn}/{part}"),
            inter(n, dt, false),
            &path,
        )?;
    }
    let local = |n: &str| match n {
        "IS" | "IE" | "IG" => Ok(format!("moss/{syn}/{n}")),
        "IP" => Ok(match s.module {
            Phase::E => "npg/E/IP".to_string(),
            Phase::F => "npg/F/IP".to_string(),
        }),
        "TI" => Ok("TI".to_string()),
        "contact" => Ok("moss/contact".to_string()),
        _ => Err(perr(
            format!("{path}.synapses"),
            format!("unknown local name `{n}`"),
        )),
    };
    for (key, w) in &s.synapses {
        let (a, b) = endpoints(key, &format!("{path}.synapses"))?;
        wire(
            net,
            &local(a)?,
            &local(b)?,
            w.value,
            false,
            &format!("{path}.synapses.{key}"),
        )?;
    }
    for (m, w) in &s.feedforward {
        let mpath = format!("{path}.feedforward.{m}");
        Muscle::parse(m).ok_or_else(|| perr(&mpath, "unknown muscle"))?;
        let name = format!("moss/{syn}/IM/{m}");
        add(net, name.clone(), im_kind, &mpath)?;
        wire(net, "TI", &name, w.value, false, &mpath)?;
        wire(net, &format!("moss/{syn}/IG"), &name, gate, false, &mpath)?;
    }
    Ok(net.index(&format!("moss/{syn}/IG")).expect("just added"))
}

/// One feedback pathway: its sensory neuron, gated by its synergy's IG, into a VG whose
/// gain channel is TI (and the PFCM's inputs, wired later).
fn build_pathway(
    net: &mut Network,
    moss: &crate::params::MossParams,
    no: u32,
    pw: &crate::params::PathwayP,
    gate: f64,
    dt: f64,
) -> Result<(), ParamError> {
    let path = format!("controller.moss.pathways.{no}");
    let sn_p = SensoryP {
        signal: pw.signal.clone(),
        s_off: pw.s_off.clone(),
        kp: pw.kp.clone(),
        kv: pw.kv.clone(),
        tau_ms: moss.sn_tau_ms.clone(),
        relative_to: None,
    };
    let sn = format!("moss/{}/pathway{no}", pw.synergy.name());
    let vg = format!("{sn}/VG");
    add(
        net,
        sn.clone(),
        sensory(&sn_p, moss.sn_tau_ms.value, dt, &path)?,
        &path,
    )?;
    add(net, vg.clone(), Kind::VariableGain, &path)?;
    wire(net, &sn, &vg, 1.0, false, &path)?;
    if let Some(g) = &pw.ti_gain {
        wire(net, "TI", &vg, g.value, true, &path)?;
    }
    wire(
        net,
        &format!("moss/{}/IG", pw.synergy.name()),
        &sn,
        gate,
        false,
        &path,
    )?;
    Ok(())
}

/// PFCM (Tables 7, 8): its neurons, driven by Psi, and their synapses onto MOSS.
fn build_pfcm(net: &mut Network, p: &ControllerParams, dt: f64) -> Result<(), ParamError> {
    for (name, n) in &p.pfcm.neurons {
        let pname = format!("pfcm/{name}");
        add(
            net,
            pname.clone(),
            inter(n, dt, true),
            "controller.pfcm.neurons",
        )?;
        wire(
            net,
            "psi",
            &pname,
            p.pfcm.psi_weight.value,
            false,
            "controller.pfcm.psi_weight",
        )?;
    }
    for (key, w) in &p.pfcm.synapses {
        let path = format!("controller.pfcm.synapses.{key}");
        let (a, b) = endpoints(key, "controller.pfcm.synapses")?;
        // A pathway target means the gain channel (CH2) of its VG neuron.
        let (to, ch2) = if b.contains("/pathway") {
            (format!("moss/{b}/VG"), true)
        } else {
            (format!("moss/{b}"), false)
        };
        wire(net, &format!("pfcm/{a}"), &to, w.value, ch2, &path)?;
    }
    Ok(())
}

/// Motor neurons: every IM and VG output of a muscle, weight 1 (Eqs. 8-9).
fn build_motor(net: &mut Network, p: &ControllerParams) -> Result<[usize; 7], ParamError> {
    let moss = &p.moss;
    let clip = p.mn_clip.as_ref().map(|c| c.value);
    let mut mn = [0; 7];
    for (i, m) in MUSCLES.iter().enumerate() {
        mn[i] = add(net, format!("mn/{m}"), Kind::Motor { clip }, "")?;
    }
    for (no, pw) in &moss.pathways {
        let i = pw.muscle.index();
        let vg = net
            .index(&format!("moss/{}/pathway{no}/VG", pw.synergy.name()))
            .expect("added");
        net.connect(vg, mn[i], 1.0, false);
    }
    for syn in SYNERGIES {
        for m in moss.synergies[syn].feedforward.keys() {
            let im = net.index(&format!("moss/{syn}/IM/{m}")).expect("added");
            let m = Muscle::parse(m).expect("checked");
            net.connect(im, mn[m.index()], 1.0, false);
        }
    }
    Ok(mn)
}

impl LegController {
    /// Build the network for one leg. `dt` in seconds. The order of the neurons is the
    /// order they are added in: sources, NPG, MOSS, PFCM, motor neurons.
    pub fn new(p: &ControllerParams, dt: f64) -> Result<Self, ParamError> {
        let mut net = Network::new();
        let ti = add(&mut net, "TI".into(), Kind::Source, "")?;
        let psi = add(&mut net, "psi".into(), Kind::Source, "")?;
        let stim = add(&mut net, "stim".into(), Kind::Source, "")?;
        net.set_source(ti, 1.0);
        let h = build_npg(&mut net, p, dt)?;
        let ig = build_moss(&mut net, p, dt)?;
        build_pfcm(&mut net, p, dt)?;
        let mn = build_motor(&mut net, p)?;
        let npg_sn =
            crate::npg_sensors::NPG_SENSORS.map(|(n, _, _)| net.index(&format!("npg/{n}")));
        Ok(Self {
            net,
            ti,
            psi,
            stim,
            h,
            ig,
            gate_w: p.moss.gate_weight.value.abs(),
            mn,
            npg_sn,
        })
    }

    /// Initial condition: one NPG module active. Its H starts at the self-sustained
    /// level (xi+ = 4, the H -> H weight); everything else at rest. (Our choice: the paper
    /// only says both LCs start in the extensor phase.)
    pub fn start_in(&mut self, phase: Phase) {
        let h = self.h[phase as usize];
        let w: f64 = self
            .net
            .inputs(h)
            .iter()
            .filter(|s| s.from == h)
            .map(|s| s.weight)
            .sum();
        self.net.set_state(
            h,
            crate::neuron::State {
                xi_p: w.max(1.0),
                xi_m: 0.0,
            },
        );
    }

    /// One step: `psi` is the descending drive, `stim` the first-step stimulus (0 or 1).
    pub fn step(&mut self, sensors: &Sensors, psi: f64, stim: f64) {
        self.net.set_source(self.ti, 1.0);
        self.net.set_source(self.psi, psi);
        self.net.set_source(self.stim, stim);
        self.net.step(sensors);
    }

    /// Motor neuron outputs = muscle activations, in [`MUSCLES`] order.
    pub fn activations(&self) -> [f64; 7] {
        self.mn.map(|i| self.net.output(i))
    }

    /// The NPG's sensory neurons' outputs, in [`crate::npg_sensors::NPG_SENSORS`] order.
    pub fn npg_sensors(&self) -> [f64; 4] {
        self.npg_sn.map(|i| i.map_or(0.0, |i| self.net.output(i)))
    }

    /// The active NPG module: the one whose H is more active.
    pub fn phase(&self) -> Phase {
        if self.net.output(self.h[0]) >= self.net.output(self.h[1]) {
            Phase::E
        } else {
            Phase::F
        }
    }

    /// A synergy is active while its gate passes more than half of its targets' input.
    pub fn synergy_active(&self) -> [bool; 4] {
        self.ig
            .map(|i| (self.gate_w * self.net.output(i)).min(1.0) < 0.5)
    }

    pub fn network(&self) -> &Network {
        &self.net
    }

    pub fn neuron_names(&self) -> &[String] {
        self.net.names()
    }

    pub fn outputs(&self) -> &[f64] {
        self.net.outputs()
    }

    /// Output of a neuron by name (for tests and tools; the hot path uses indices).
    pub fn output_of(&self, name: &str) -> Option<f64> {
        self.net.index(name).map(|i| self.net.output(i))
    }
}

//! The parameter set: every number of the controller and of the body, each with its source.
//!
//! A set is JSON. A *full* set spells out every value; an *overlay* names a `base` set and
//! replaces values at dotted paths (`"body.muscles.IP.fmax"`), so a tuned set lists exactly
//! what it changes and why. Unknown or missing fields are errors that name the field path.
//!
//! Here the schema (the types of a set); reading and writing set files, overlays and the
//! embedded sets in `file`; the checks serde cannot express in `validate`; units in `units`.

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub mod units;

/// Where a value comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// Stated by Maufroy et al. (2008) or Ekeberg & Pearson (2005) as restated in the spec.
    Paper,
    /// The paper is silent or damaged; our choice (marked GAP in the spec).
    Gap,
    /// A physiologically grounded stand-in for a value we could not read (musculoskeletal.md).
    Fallback,
    /// Changed from the spec so that the model walks.
    Tuned,
}

/// One number with its provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct P {
    pub value: f64,
    pub source: Source,
    #[serde(rename = "ref", default, skip_serializing_if = "Option::is_none")]
    pub reference: Option<String>,
}

impl P {
    pub fn new(value: f64, source: Source) -> Self {
        Self {
            value,
            source,
            reference: None,
        }
    }
}

/// A whole parameter set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParamSet {
    pub name: String,
    pub description: String,
    pub controller: ControllerParams,
    pub body: BodyParams,
    pub sim: SimParams,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerParams {
    pub npg: NpgParams,
    pub moss: MossParams,
    pub pfcm: PfcmParams,
    /// Upper clip of motor-neuron output (None: unclipped, as in the paper).
    pub mn_clip: Option<P>,
    /// How the sensory neurons read each muscle, keyed by muscle name (issue 29); a muscle
    /// left out is read as it is. Older sets have none, and their JSON and hash are as before.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub afferents: BTreeMap<String, AfferentP>,
}

/// The calibration of one muscle's afferents: the sensory neurons (NPG and MOSS alike) read
/// `x_m + length_offset` and `force_gain * f_m`. The paper's thresholds (Tables 3 and 5) are
/// relative to its body's fibre lengths at the neutral posture and to its muscles' newtons;
/// on constant-arm bodies the same freedom was `x0` and `fmax`. On a body whose fibre lengths
/// and strengths come from anatomy it is named here instead, one place for all pathways.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AfferentP {
    /// Added to the normalised length x_m (its speed v_m is unchanged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub length_offset: Option<P>,
    /// Multiplies the force f_m (N) the force sensors read.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub force_gain: Option<P>,
}

/// Interneuron parameters (Eq. 4 / Eq. 5).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeuronP {
    pub tau_ms: P,
    pub gamma: P,
    pub theta: P,
}

/// Sensory neuron parameters (Eq. 6) on a named sensor signal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensoryP {
    /// `x_<muscle>`, `f_<muscle>` or `contact`.
    pub signal: String,
    pub s_off: P,
    pub kp: P,
    pub kv: P,
    pub tau_ms: P,
    /// A length sensor's threshold taken relative to the body (issue 29): `s_off` is meant
    /// at this fibre length at the neutral posture, and moves with the body's own neutral
    /// length of the sensed muscle (`s_off + x_neutral - relative_to`). None: `s_off` as it
    /// is, the paper's form. Older sets have none, and their JSON and hash are as before.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub relative_to: Option<P>,
}

/// Synapses keyed `"FROM -> TO"`; names are resolved in the scope of the owning module.
pub type Synapses = BTreeMap<String, P>;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NpgParams {
    /// Table 3, interneurons, keyed `E/H`, `F/T1`, ...
    pub interneurons: BTreeMap<String, NeuronP>,
    /// Table 3, sensory neurons, keyed `E/PF`, `F/NF`, ...
    pub sensory: BTreeMap<String, SensoryP>,
    /// Table 4 plus TI -> IP and the first-step stimulus.
    pub synapses: Synapses,
    pub first_step_ms: P,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImP {
    pub theta: P,
    pub gamma: P,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MossParams {
    pub im: ImP,
    pub sn_tau_ms: P,
    /// The touch sensor as a sensory neuron (triggers TD end and ST start).
    pub contact_sn: SensoryP,
    /// IG -> IM and IG -> SN of the same synergy.
    pub gate_weight: P,
    pub synergies: BTreeMap<String, SynergyP>,
    /// Table 5, keyed by pathway number.
    pub pathways: BTreeMap<u32, PathwayP>,
}

/// One synergy: [A] initiation/termination (IS, IE, IG) and [B] feed-forward weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynergyP {
    /// NPG module that allows it: `E` or `F`.
    pub module: crate::Phase,
    #[serde(rename = "IS")]
    pub is: NeuronP,
    #[serde(rename = "IE")]
    pub ie: NeuronP,
    #[serde(rename = "IG")]
    pub ig: NeuronP,
    /// [A] wiring; local names IS, IE, IG, IP (the module's), TI, contact.
    pub synapses: Synapses,
    /// Table 6 (top): TI -> IM weight per muscle.
    pub feedforward: BTreeMap<String, P>,
}

/// One [C] feedback pathway (Table 5) with its TI gain (Table 6, bottom).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathwayP {
    pub synergy: crate::Synergy,
    pub signal: String,
    pub s_off: P,
    pub kp: P,
    pub kv: P,
    pub muscle: crate::Muscle,
    pub ti_gain: Option<P>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PfcmParams {
    /// Table 7: IN1..IN3, linear interneurons.
    pub neurons: BTreeMap<String, NeuronP>,
    pub psi_weight: P,
    /// Table 8: `IN2 -> LO/IM/PB`, `IN1 -> SW/pathway1`, ...
    pub synapses: Synapses,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentP {
    pub length: P,
    pub side: P,
    pub mass: P,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Segments {
    pub thigh: SegmentP,
    pub shank: SegmentP,
    pub foot: SegmentP,
}

/// One value per joint, in the order hip, knee, ankle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerJoint<T> {
    pub hip: T,
    pub knee: T,
    pub ankle: T,
}

impl<T> PerJoint<T> {
    pub fn as_array(&self) -> [&T; 3] {
        [&self.hip, &self.knee, &self.ankle]
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitP {
    /// Flexion limit relative to neutral (deg, negative).
    pub flex: P,
    /// Extension limit relative to neutral (deg, positive).
    pub extend: P,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointsP {
    pub damping: P,
    pub limit_stiffness: P,
    pub limit_damping: P,
    pub limits_deg: PerJoint<LimitP>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrunkP {
    pub pelvis_mass: P,
    pub spine_mass: P,
    pub spine_length: P,
    pub support_mass: P,
    pub hinge_height: P,
    pub wheel_damping: P,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundP {
    pub friction: P,
    /// rapier's soft-contact spring: natural frequency (Hz) and damping ratio.
    pub contact_hz: P,
    pub contact_damping_ratio: P,
}

/// Brown, Scott & Loeb (1996) curve constants, shared by all muscles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuscleModelP {
    pub beta: P,
    pub omega: P,
    pub rho: P,
    pub vmax: P,
    pub cv0: P,
    pub cv1: P,
    pub av0: P,
    pub av1: P,
    pub av2: P,
    pub bv: P,
    pub c1: P,
    pub k1: P,
    pub lr1: P,
    pub xmax: P,
    /// The physical end of the active force-length relation (issue 29). None: the BSL curve
    /// as written, with x clamped at 0, where it still gives 0.50 of isometric force (the
    /// older sets keep this, and their JSON and hash stay as they were).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fl_floor: Option<FlFloorP>,
    /// Series-elastic tendons (issue 29); none: rigid tendons, the paper's structure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tendon: Option<TendonModelP>,
}

/// The compliant tendon's constants (`crate::muscle::Tendons`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TendonModelP {
    /// Stiffness of the De Groote et al. (2016) tendon curve.
    pub kt: P,
    /// Fibre damping (normalised force per optimal length per second).
    pub fibre_damping: P,
}

/// Active force is zero below `x_min` optimal lengths and joins the BSL curve at
/// `x_min + width` through a smoothstep (C1: no kink for the integrator).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlFloorP {
    pub x_min: P,
    pub width: P,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    Extend,
    Flex,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmP {
    pub r: P,
    pub acts: Action,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MuscleP {
    pub fmax: P,
    /// Optimal fibre length (m).
    pub length: P,
    /// Normalised fibre length at the neutral posture, with constant lever arms (the
    /// paper's geometry); none with an anatomical `path`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x0: Option<P>,
    /// Constant lever arm per spanned joint (`hip`, `knee`, `ankle`); empty with a `path`.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub arms: BTreeMap<String, ArmP>,
    /// Tendon slack length (m): with an anatomical path or compliant tendons.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tendon_slack: Option<P>,
    /// Pennation angle (deg), constant (rigid pennation); none: 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pennation_deg: Option<P>,
    /// Musculotendon path from a cat hind-limb model's geometry (issue 29); none: the
    /// constant lever arms above.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub path: Option<crate::path::PathP>,
}

/// The seven muscles, in the canonical order of [`crate::MUSCLES`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Muscles {
    #[serde(rename = "IP")]
    pub ip: MuscleP,
    #[serde(rename = "AB")]
    pub ab: MuscleP,
    #[serde(rename = "PB")]
    pub pb: MuscleP,
    #[serde(rename = "VL")]
    pub vl: MuscleP,
    #[serde(rename = "Gas")]
    pub gas: MuscleP,
    #[serde(rename = "TA")]
    pub ta: MuscleP,
    #[serde(rename = "Sol")]
    pub sol: MuscleP,
}

impl Muscles {
    pub fn as_array(&self) -> [&MuscleP; 7] {
        [
            &self.ip, &self.ab, &self.pb, &self.vl, &self.gas, &self.ta, &self.sol,
        ]
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BodyParams {
    pub segments: Segments,
    pub neutral_deg: PerJoint<P>,
    pub joints: JointsP,
    pub trunk: TrunkP,
    pub ground: GroundP,
    pub toe_radius: P,
    /// The touch sensor reports contact within this distance of the ground (m).
    pub touch_distance: P,
    pub muscle_model: MuscleModelP,
    pub muscles: Muscles,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FallP {
    pub hip_height_min: P,
    pub pitch_max_deg: P,
    /// A leg without a touch-down for this long (s) ends the run as stalled.
    pub stall_s: P,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimParams {
    pub dt_ms: P,
    pub solver_iterations: P,
    pub fall: FallP,
    /// Split-rate integration (issue 31): the controllers step this many times per physics
    /// step, at dt / n, on the sensors of the physics step (held). None: once, at dt.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub controller_substeps: Option<P>,
}

impl SimParams {
    /// Controller steps per physics step (1 without split-rate integration).
    pub fn controller_substeps(&self) -> usize {
        self.controller_substeps
            .as_ref()
            .map_or(1, |p| p.value as usize)
    }
}

/// An error in a JSON input (a parameter set or an experiment file), naming the field path
/// (and the file, where the caller knows it).
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    pub path: String,
    pub message: String,
}

impl std::fmt::Display for ParamError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.path.is_empty() {
            write!(f, "{}", self.message)
        } else {
            write!(f, "at `{}`: {}", self.path, self.message)
        }
    }
}

impl std::error::Error for ParamError {}

pub(super) fn err(path: impl Into<String>, message: impl Into<String>) -> ParamError {
    ParamError {
        path: path.into(),
        message: message.into(),
    }
}

mod file;
mod validate;
use file::join;
pub use file::{field_path, fnv1a, parse_json, DEFAULT_SET, EMBEDDED};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn embedded_sets_load() {
        for (name, _) in EMBEDDED {
            let set = ParamSet::named(name).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(&set.name, name);
        }
    }

    #[test]
    fn spec_set_holds_paper_values() {
        let s = ParamSet::named("spec").unwrap();
        let h = &s.controller.npg.interneurons["E/T1"];
        assert_eq!(h.tau_ms.value, 100.0);
        assert_eq!(h.tau_ms.source, Source::Paper);
        assert_eq!(s.controller.npg.synapses["F/PF -> F/T1"].value, 2.0);
        assert_eq!(s.controller.moss.pathways[&9].kp.value, 2.0);
        assert!(s.controller.moss.pathways[&10].ti_gain.is_none());
        assert_eq!(s.body.muscles.pb.x0.as_ref().unwrap().source, Source::Paper);
        assert_eq!(s.body.muscles.ip.fmax.source, Source::Fallback);
    }

    #[test]
    fn unknown_field_is_named() {
        let mut v: serde_json::Value = serde_json::from_str(EMBEDDED[0].1).unwrap();
        v["body"]["trunk"]["pelvis_mas"] = serde_json::json!({"value": 1.0, "source": "paper"});
        let e = ParamSet::from_json(&v.to_string()).unwrap_err();
        assert_eq!(e.path, "body.trunk.pelvis_mas");
        assert!(e.message.contains("pelvis_mas"), "{e}");
    }

    #[test]
    fn missing_field_is_named() {
        let mut v: serde_json::Value = serde_json::from_str(EMBEDDED[0].1).unwrap();
        v["body"]["muscles"]["VL"]
            .as_object_mut()
            .unwrap()
            .remove("fmax");
        let e = ParamSet::from_json(&v.to_string()).unwrap_err();
        assert_eq!(e.path, "body.muscles.VL.fmax");
        assert!(e.message.contains("missing field `fmax`"), "{e}");
    }

    #[test]
    fn field_paths_from_serde_messages() {
        assert_eq!(field_path(".", "missing field `name`"), "name");
        assert_eq!(field_path("a.b", "missing field `c`"), "a.b.c");
        assert_eq!(field_path("a.c", "unknown field `c`, expected `d`"), "a.c");
        assert_eq!(field_path("a", "invalid type: string"), "a");
    }

    #[test]
    fn afferents_name_a_muscle_and_a_positive_gain() {
        let set = |a: &str| {
            ParamSet::from_json(&format!(
                r#"{{"name":"x","description":"d","base":"spec",
                "overrides":{{"controller.afferents":{a}}}}}"#
            ))
        };
        let ok = set(r#"{"IP":{"length_offset":{"value":0.1,"source":"gap"}}}"#).unwrap();
        assert_eq!(
            ok.controller.afferents["IP"]
                .length_offset
                .as_ref()
                .unwrap()
                .value,
            0.1
        );
        let e = set(r#"{"XX":{"force_gain":{"value":1,"source":"gap"}}}"#).unwrap_err();
        assert_eq!(e.path, "controller.afferents.XX", "{e}");
        let e = set(r#"{"Sol":{"force_gain":{"value":0,"source":"gap"}}}"#).unwrap_err();
        assert_eq!(e.path, "controller.afferents.Sol.force_gain.value", "{e}");
        // Older sets have none, so their JSON (and hash) stays as it was.
        let spec = serde_json::to_string(&ParamSet::named("spec").unwrap()).unwrap();
        assert!(!spec.contains("afferents"));
    }

    #[test]
    fn overlay_with_unknown_path_is_named() {
        let text = r#"{"name":"x","description":"d","base":"spec",
            "overrides":{"body.muscles.XX.fmax":{"value":1,"source":"tuned"}}}"#;
        let e = ParamSet::from_json(text).unwrap_err();
        assert_eq!(e.path, "overrides.body.muscles.XX.fmax");
    }

    #[test]
    fn overlay_adds_an_optional_field_and_names_a_misspelt_one() {
        let text = r#"{"name":"x","description":"d","base":"spec","overrides":{
            "body.muscle_model.fl_floor":{"x_min":{"value":0.5,"source":"gap"},
                                          "width":{"value":0.25,"source":"gap"}}}}"#;
        let s = ParamSet::from_json(text).unwrap();
        assert_eq!(s.body.muscle_model.fl_floor.unwrap().x_min.value, 0.5);
        // The older sets leave it out, so their JSON (and hash) are what they were.
        assert!(!ParamSet::named("spec")
            .unwrap()
            .to_json()
            .contains("fl_floor"));
        let text = r#"{"name":"x","description":"d","base":"spec","overrides":{
            "body.muscle_model.fl_flor":{"value":0.5,"source":"gap"}}}"#;
        let e = ParamSet::from_json(text).unwrap_err();
        assert_eq!(e.path, "body.muscle_model.fl_flor", "{e}");
        let text = r#"{"name":"x","description":"d","base":"spec","overrides":{
            "body.muscle_model.fl_floor":{"x_min":{"value":0.9,"source":"gap"},
                                          "width":{"value":0.25,"source":"gap"}}}}"#;
        let e = ParamSet::from_json(text).unwrap_err();
        assert_eq!(e.path, "body.muscle_model.fl_floor.width.value", "{e}");
    }

    #[test]
    fn overlay_replaces_one_value() {
        let text = r#"{"name":"x","description":"d","base":"spec",
            "overrides":{"body.muscles.IP.fmax":{"value":99,"source":"tuned","ref":"test"}}}"#;
        let s = ParamSet::from_json(text).unwrap();
        assert_eq!(s.body.muscles.ip.fmax.value, 99.0);
        assert_eq!(s.body.muscles.ip.fmax.source, Source::Tuned);
        assert_eq!(s.name, "x");
        let spec = ParamSet::named("spec").unwrap();
        let changed: Vec<_> = s
            .leaves()
            .into_iter()
            .zip(spec.leaves())
            .filter(|(a, b)| a != b)
            .map(|(a, _)| a.0)
            .collect();
        assert_eq!(changed, vec!["body.muscles.IP.fmax".to_string()]);
    }

    #[test]
    fn with_values_replaces_leaves_by_path() {
        let spec = ParamSet::named("spec").unwrap();
        let p = P::new(99.0, Source::Tuned);
        let s = spec
            .with_values(&[("body.muscles.IP.fmax".into(), p.clone())])
            .unwrap();
        assert_eq!(s.body.muscles.ip.fmax, p);
        assert_eq!(s.body.muscles.ab, spec.body.muscles.ab);
        let e = spec
            .with_values(&[("body.muscles.XX.fmax".into(), p)])
            .unwrap_err();
        assert_eq!(e.path, "body.muscles.XX.fmax");
    }

    #[test]
    fn non_positive_dt_is_an_error() {
        let text = r#"{"name":"x","description":"d","base":"spec",
            "overrides":{"sim.dt_ms":{"value":0,"source":"tuned"}}}"#;
        assert_eq!(
            ParamSet::from_json(text).unwrap_err().path,
            "sim.dt_ms.value"
        );
    }
}

//! The unit of every parameter, derived from its path (and, for a sensory neuron, from
//! the signal it reads), never stored: `felis params` prints it beside each value, and a
//! set file may carry it (`"unit"` beside `"value"`), where it must agree.
//!
//! Units: SI, angles in degrees, times in ms where the name says `_ms`; `L0` is a
//! muscle's optimal length (normalised lengths and speeds, Eq. 1), `fmax` its peak
//! isometric force; "" is a pure number (weights, gains, thresholds of neuron activity).

use serde_json::Value;

/// The unit of the parameter at `path` (dotted, as `ParamSet::leaves` names it) in the
/// resolved set `set` (its JSON); None for a path with no parameter this knows.
pub fn of(set: &Value, path: &str) -> Option<&'static str> {
    let parts: Vec<&str> = path.split('.').collect();
    let (&last, parents) = parts.split_last()?;
    let under = |name: &str| parents.contains(&name);
    // The sensory neurons of Eq. 6 (NPG Table 3, MOSS pathways of Table 5, the touch
    // sensor): Kp (s - s_off) + Kv ds/dt, in the units of their signal s.
    if under("sensory") || under("pathways") || under("contact_sn") {
        if matches!(last, "s_off" | "kp" | "kv" | "relative_to") {
            let parent = parents.iter().try_fold(set, |v, k| v.get(*k));
            let signal = parent?.get("signal")?.as_str()?;
            let s = match signal.split_once('_') {
                Some(("x", _)) => "L0",
                Some(("f", _)) => "N",
                _ if signal == "contact" => "",
                _ => return None,
            };
            return Some(match (last, s) {
                ("s_off" | "relative_to", s) => s,
                ("kp", "") => "",
                ("kp", "L0") => "1/L0",
                ("kp", _) => "1/N",
                (_, "") => "s",
                (_, "L0") => "s/L0",
                _ => "s/N",
            });
        }
        if last == "ti_gain" {
            return Some("");
        }
    }
    if last.ends_with("_ms") {
        return Some("ms");
    }
    if last.ends_with("_deg") || under("limits_deg") || under("neutral_deg") {
        return Some("deg");
    }
    if under("synapses") || under("feedforward") {
        return Some("");
    }
    Some(match last {
        "gamma" | "theta" | "gate_weight" | "psi_weight" | "mn_clip" => "",
        "stall_s" => "s",
        "contact_hz" => "Hz",
        "friction" | "contact_damping_ratio" | "solver_iterations" | "controller_substeps" => "",
        // Segments, trunk, toe and muscle geometry.
        "length" | "side" | "r" | "tendon_slack" | "spine_length" | "hinge_height"
        | "toe_radius" | "touch_distance" | "hip_height_min" => "m",
        "mass" | "pelvis_mass" | "spine_mass" | "support_mass" => "kg",
        "damping" | "limit_damping" => "N m s/rad",
        "limit_stiffness" => "N m/rad",
        "wheel_damping" => "N s/m",
        "fmax" => "N",
        "x0" | "xmax" | "x_min" | "width" | "length_offset" => "L0",
        "force_gain" => "",
        // Brown, Scott & Loeb (1996): speeds in L0/s, the rest pure numbers.
        "vmax" | "bv" => "L0/s",
        "beta" | "omega" | "rho" | "cv0" | "cv1" | "av0" | "av1" | "av2" | "c1" | "k1" | "lr1" => {
            ""
        }
        // De Groote et al. (2016): the tendon curve's stiffness, and the fibre's damping in
        // normalised force per normalised speed.
        "kt" => "",
        "fibre_damping" => "fmax s/L0",
        _ => return None,
    })
}

/// `set`'s JSON with each value's unit beside it (`"unit"` in every leaf).
pub fn annotate(set: &Value) -> Value {
    let mut out = set.clone();
    let _ = each_leaf::<()>(&mut out, String::new(), &mut |path, leaf| {
        if let Some(u) = of(set, path) {
            leaf.insert("unit".into(), u.into());
        }
        Ok(())
    });
    out
}

/// Remove every leaf's `"unit"` from the resolved set `v`, each checked against the unit
/// of its path: Err((path of the unit, message)) for the first that disagrees.
pub fn strip(v: &mut Value) -> Result<(), (String, String)> {
    let set = v.clone();
    each_leaf(v, String::new(), &mut |path, leaf| {
        let Some(given) = leaf.remove("unit") else {
            return Ok(());
        };
        let want = of(&set, path);
        if given.as_str() == want {
            return Ok(());
        }
        let want = want.map_or("none known".to_string(), |w| format!("`{w}`"));
        Err((
            format!("{path}.unit"),
            format!("is {given}, but this value's unit is {want}"),
        ))
    })
}

/// `f` on every parameter (an object with `value` and `source`) under `v`, with its path.
fn each_leaf<E>(
    v: &mut Value,
    path: String,
    f: &mut impl FnMut(&str, &mut serde_json::Map<String, Value>) -> Result<(), E>,
) -> Result<(), E> {
    let Value::Object(map) = v else {
        return Ok(());
    };
    if map.contains_key("value") && map.contains_key("source") {
        return f(&path, map);
    }
    for (k, child) in map.iter_mut() {
        let p = if path.is_empty() {
            k.clone()
        } else {
            format!("{path}.{k}")
        };
        each_leaf(child, p, f)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::params::{ParamSet, EMBEDDED};

    /// Every value of every embedded set has a unit, the printed set reads back as the
    /// same set (same hash), and a wrong unit is refused by its path.
    #[test]
    fn every_value_has_a_unit_that_reads_back() {
        for (name, _) in EMBEDDED {
            let set = ParamSet::named(name).unwrap();
            let v = serde_json::to_value(&set).unwrap();
            for (path, _) in set.leaves() {
                assert!(super::of(&v, &path).is_some(), "{name}: {path} has no unit");
            }
            let printed = set.to_json_with_units();
            let back = ParamSet::from_json(&printed).unwrap();
            assert_eq!(back.hash(), set.hash(), "{name}");
        }
        let spec = ParamSet::named("spec").unwrap().to_json_with_units();
        let v: serde_json::Value = serde_json::from_str(&spec).unwrap();
        let units = |path: &str| -> String {
            let mut x = &v;
            for k in path.split('.') {
                x = &x[k];
            }
            x["unit"].as_str().unwrap().to_string()
        };
        assert_eq!(units("sim.dt_ms"), "ms");
        assert_eq!(units("body.muscles.IP.fmax"), "N");
        // Table 3: PF of E reads IP's length, NF of E soleus' force.
        assert_eq!(units("controller.npg.sensory.E/PF.s_off"), "L0");
        assert_eq!(units("controller.npg.sensory.E/PF.kp"), "1/L0");
        assert_eq!(units("controller.npg.sensory.E/NF.s_off"), "N");
        assert_eq!(units("controller.npg.sensory.E/NF.kp"), "1/N");
        assert_eq!(units("controller.moss.pathways.1.kv"), "s/L0");
        let wrong = spec.replacen("\"unit\": \"N\"", "\"unit\": \"kg\"", 1);
        let e = ParamSet::from_json(&wrong).unwrap_err();
        assert!(
            e.path.ends_with(".unit") && e.message.contains("`N`"),
            "{e:?}"
        );
    }
}

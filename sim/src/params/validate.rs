//! The checks of a set that serde cannot express.

use super::{err, join, ParamError, ParamSet, P};

impl ParamSet {
    /// Checks that serde cannot express: finite numbers, positive time constants, known
    /// names. The network builder checks names of neurons and synapses.
    pub fn validate(&self) -> Result<(), ParamError> {
        let value = serde_json::to_value(self).expect("serialises");
        check_finite(&value, String::new())?;
        let positive = |p: &P, path: &str| {
            if p.value > 0.0 {
                Ok(())
            } else {
                Err(err(path, format!("must be > 0, got {}", p.value)))
            }
        };
        positive(&self.sim.dt_ms, "sim.dt_ms.value")?;
        positive(&self.sim.solver_iterations, "sim.solver_iterations.value")?;
        for (name, s) in [
            ("thigh", &self.body.segments.thigh),
            ("shank", &self.body.segments.shank),
            ("foot", &self.body.segments.foot),
        ] {
            positive(&s.length, &format!("body.segments.{name}.length.value"))?;
            positive(&s.side, &format!("body.segments.{name}.side.value"))?;
            positive(&s.mass, &format!("body.segments.{name}.mass.value"))?;
        }
        positive(&self.sim.fall.stall_s, "sim.fall.stall_s.value")?;
        if let Some(n) = &self.sim.controller_substeps {
            if !(n.value.fract() == 0.0 && (1.0..=16.0).contains(&n.value)) {
                return Err(err(
                    "sim.controller_substeps.value",
                    format!("a whole number in 1..=16, got {}", n.value),
                ));
            }
        }
        for (name, a) in &self.controller.afferents {
            let path = format!("controller.afferents.{name}");
            if crate::Muscle::parse(name).is_none() {
                return Err(err(
                    path,
                    "unknown muscle (expected IP, AB, PB, VL, Gas, TA or Sol)",
                ));
            }
            if let Some(g) = &a.force_gain {
                positive(g, &format!("{path}.force_gain.value"))?;
            }
        }
        for (key, sn) in &self.controller.npg.sensory {
            if sn.relative_to.is_some() && !sn.signal.starts_with("x_") {
                return Err(err(
                    format!("controller.npg.sensory.{key}.relative_to"),
                    format!("needs a length signal x_<muscle>, got `{}`", sn.signal),
                ));
            }
        }
        if let Some(f) = &self.body.muscle_model.fl_floor {
            let path = "body.muscle_model.fl_floor";
            if !(0.0..1.0).contains(&f.x_min.value) {
                return Err(err(format!("{path}.x_min.value"), "must be in [0, 1)"));
            }
            positive(&f.width, &format!("{path}.width.value"))?;
            if f.x_min.value + f.width.value > 1.0 {
                return Err(err(
                    format!("{path}.width.value"),
                    "x_min + width must not pass the optimal length 1",
                ));
            }
        }
        positive(&self.body.ground.contact_hz, "body.ground.contact_hz.value")?;
        positive(
            &self.body.ground.contact_damping_ratio,
            "body.ground.contact_damping_ratio.value",
        )?;
        for (name, m) in crate::MUSCLES.iter().zip(self.body.muscles.as_array()) {
            positive(&m.fmax, &format!("body.muscles.{name}.fmax.value"))?;
            positive(&m.length, &format!("body.muscles.{name}.length.value"))?;
            let tendon_needed = m.path.is_some() || self.body.muscle_model.tendon.is_some();
            match (&m.path, &m.x0, m.arms.is_empty()) {
                (Some(_), None, true) | (None, Some(_), _) => {}
                (Some(_), ..) => {
                    return Err(err(
                        format!("body.muscles.{name}.path"),
                        "a muscle with a path has no x0 and no constant arms",
                    ))
                }
                (None, None, _) => {
                    return Err(err(
                        format!("body.muscles.{name}.x0"),
                        "needed with constant lever arms (or give a path)",
                    ))
                }
            }
            match &m.tendon_slack {
                Some(t) => positive(t, &format!("body.muscles.{name}.tendon_slack.value"))?,
                None if tendon_needed => {
                    return Err(err(
                        format!("body.muscles.{name}.tendon_slack"),
                        "needed with a path or compliant tendons",
                    ))
                }
                None => {}
            }
            if let Some(p) = &m.pennation_deg {
                if !(0.0..60.0).contains(&p.value) {
                    return Err(err(
                        format!("body.muscles.{name}.pennation_deg.value"),
                        "must be in [0, 60) deg",
                    ));
                }
            }
            if let Some(p) = &m.path {
                p.validate(&format!("body.muscles.{name}.path"))?;
            }
            for joint in m.arms.keys() {
                if !crate::JOINTS.contains(&joint.as_str()) {
                    return Err(err(
                        format!("body.muscles.{name}.arms.{joint}"),
                        "unknown joint (expected hip, knee or ankle)",
                    ));
                }
            }
        }
        Ok(())
    }
}

fn check_finite(v: &serde_json::Value, path: String) -> Result<(), ParamError> {
    match v {
        serde_json::Value::Null if path.ends_with(".value") => {
            Err(err(path, "must be a finite number"))
        }
        serde_json::Value::Object(map) => {
            for (k, child) in map {
                check_finite(child, join(&path, k))?;
            }
            Ok(())
        }
        _ => Ok(()),
    }
}

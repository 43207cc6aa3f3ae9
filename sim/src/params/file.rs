//! Set files: the embedded sets, overlays resolved onto their base, JSON in and out with
//! errors that name the field, dotted paths and the fingerprint of a set.

use super::units;
use super::{err, ParamError, ParamSet, P};

/// The named sets embedded in the library; [`DEFAULT_SET`] is the default of every command.
pub const EMBEDDED: &[(&str, &str)] = &[
    ("spec", include_str!("../../params/spec.json")),
    ("tuned", include_str!("../../params/tuned.json")),
    // Found by felis tune inside the physiological bounds (params/physio-p1.json, with its
    // search report and checkpoint; this is a copy, checked identical by a test).
    ("physio-p1", include_str!("../../params/physio-p1.json")),
    // Its refinement (params/physio-p3.json, an overlay on physio-p1; a copy likewise).
    ("physio-p3", include_str!("../../params/physio-p3.json")),
    // physio-p3 refined for abrupt Psi steps and pushes at Psi 0.45 (params/physio-p9.json,
    // an overlay on physio-p3; a copy likewise).
    ("physio-p9", include_str!("../../params/physio-p9.json")),
    // physio-p9 refined for the lift-off at Psi 0.05 (params/physio-p10.json, an overlay on
    // physio-p9; a copy likewise).
    ("physio-p10", include_str!("../../params/physio-p10.json")),
    ("oscillator", include_str!("../../params/oscillator.json")),
    // The cat's leg (issue 29): Model 3's muscles, paths and tendons under physio-p10's
    // controller, untuned (written by docs/anatomy/fit_paths.py).
    ("cat-leg", include_str!("../../params/cat-leg.json")),
    // cat-leg with its afferents calibrated by one rule, untuned (fit_paths.py likewise).
    ("cat-leg-cal", include_str!("../../params/cat-leg-cal.json")),
    // cat-leg-cal with the load sensor on f_Gas (a named departure from Table 3).
    (
        "cat-leg-load",
        include_str!("../../params/cat-leg-load.json"),
    ),
    // physio-p10 with the force-length floor alone (issue 29 step 1; fit_paths.py likewise).
    ("floor-p10", include_str!("../../params/floor-p10.json")),
    // floor-1's point on tendons with the PEP sensor relative to IP's neutral length: the
    // fifth cat-leg search's start (composed from floor-1.json and tendons-p10.json).
    (
        "floor-tendons",
        include_str!("../../params/floor-tendons.json"),
    ),
];

/// The default set's name: a body inside the physiological bounds (docs/tuning.md).
pub const DEFAULT_SET: &str = "physio-p10";

/// FNV-1a (64 bit) of a text, as 16 hex digits: a short, stable fingerprint of a file or a
/// parameter set (not a cryptographic hash).
pub fn fnv1a(text: &str) -> String {
    let mut h: u64 = 0xcbf29ce484222325;
    for b in text.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x100000001b3);
    }
    format!("{h:016x}")
}

impl ParamSet {
    /// Fingerprint of the resolved set (its JSON serialisation): equal sets, equal hashes.
    pub fn hash(&self) -> String {
        fnv1a(&serde_json::to_string(self).expect("a parameter set serialises"))
    }

    /// An embedded set by name.
    pub fn named(name: &str) -> Result<Self, ParamError> {
        let text = EMBEDDED
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(_, t)| *t)
            .ok_or_else(|| {
                let names: Vec<_> = EMBEDDED.iter().map(|(n, _)| *n).collect();
                err(
                    "",
                    format!("no parameter set named `{name}` (embedded: {names:?})"),
                )
            })?;
        Self::from_json(text)
    }

    /// Parse a full set or an overlay (`{"name", "description", "base", "overrides"}`).
    /// An overlay's base is an embedded set name.
    pub fn from_json(text: &str) -> Result<Self, ParamError> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| err("", format!("invalid JSON: {e}")))?;
        let mut value = resolve_overlay(value, 0)?;
        // Units are derived, not kept: a file may state them (as `felis params` prints
        // them), and they must agree; the set and its hash are the same without them.
        units::strip(&mut value).map_err(|(path, message)| err(path, message))?;
        let set: ParamSet = from_value(value)?;
        set.validate()?;
        Ok(set)
    }

    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a ParamSet always serialises")
    }

    /// The set as JSON with each value's unit (`units::of`) beside it: what `felis
    /// params` prints, and reads back as the same set.
    pub fn to_json_with_units(&self) -> String {
        let v = serde_json::to_value(self).expect("a ParamSet always serialises");
        serde_json::to_string_pretty(&units::annotate(&v)).expect("serialises")
    }
    /// The set with the leaves at the given dotted paths replaced, checked as a file would
    /// be (for searches that build many candidate sets from one base).
    pub fn with_values(&self, values: &[(String, P)]) -> Result<Self, ParamError> {
        let mut v = serde_json::to_value(self).expect("serialises");
        for (path, p) in values {
            let slot =
                lookup_mut(&mut v, path).ok_or_else(|| err(path.clone(), "no such parameter"))?;
            *slot = serde_json::to_value(p).expect("serialises");
        }
        let set: ParamSet = from_value(v)?;
        set.validate()?;
        Ok(set)
    }

    /// Every leaf value with its dotted path, for reports and diffs.
    pub fn leaves(&self) -> Vec<(String, P)> {
        let mut out = Vec::new();
        collect_leaves(
            &serde_json::to_value(self).expect("serialises"),
            String::new(),
            &mut out,
        );
        out
    }
}

/// The full path of the field a serde error is about. `path` is serde_path_to_error's
/// (`.` at the top); serde names an unknown or missing field only in its message
/// ("unknown field `x`, expected ...", "missing field `x`"), and the path of a missing
/// field is its parent's.
/// Deserialize JSON text; an error names the offending field's path.
pub fn parse_json<T: serde::de::DeserializeOwned>(text: &str) -> Result<T, ParamError> {
    let value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| err("", format!("invalid JSON: {e}")))?;
    from_value(value)
}

fn from_value<T: serde::de::DeserializeOwned>(value: serde_json::Value) -> Result<T, ParamError> {
    serde_path_to_error::deserialize(value).map_err(|e| {
        let path = e.path().to_string();
        let message = e.into_inner().to_string();
        err(field_path(&path, &message), message)
    })
}

pub fn field_path(path: &str, message: &str) -> String {
    let path = if path == "." { "" } else { path };
    let named = message
        .strip_prefix("unknown field `")
        .or_else(|| message.strip_prefix("missing field `"))
        .and_then(|rest| rest.split_once('`'))
        .map(|(f, _)| f);
    match named {
        Some(n) if path == n || path.ends_with(&format!(".{n}")) => path.to_string(),
        Some(n) if path.is_empty() => n.to_string(),
        Some(n) => format!("{path}.{n}"),
        None => path.to_string(),
    }
}

fn collect_leaves(v: &serde_json::Value, path: String, out: &mut Vec<(String, P)>) {
    if let Ok(p) = serde_json::from_value::<P>(v.clone()) {
        out.push((path, p));
        return;
    }
    if let serde_json::Value::Object(map) = v {
        for (k, child) in map {
            collect_leaves(child, join(&path, k), out);
        }
    }
}

pub(super) fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

/// Overlay keys: `base` names an embedded set; `overrides` maps dotted paths to new values.
fn resolve_overlay(
    value: serde_json::Value,
    depth: usize,
) -> Result<serde_json::Value, ParamError> {
    let serde_json::Value::Object(mut map) = value else {
        return Err(err("", "a parameter set must be a JSON object"));
    };
    let Some(base) = map.remove("base") else {
        return Ok(serde_json::Value::Object(map));
    };
    if depth > 8 {
        return Err(err("base", "overlay chain too deep"));
    }
    let base_name = base
        .as_str()
        .ok_or_else(|| err("base", "must be the name of an embedded set"))?;
    let text = EMBEDDED
        .iter()
        .find(|(n, _)| *n == base_name)
        .map(|(_, t)| *t)
        .ok_or_else(|| err("base", format!("no embedded set named `{base_name}`")))?;
    let base_value: serde_json::Value =
        serde_json::from_str(text).map_err(|e| err("base", format!("invalid JSON: {e}")))?;
    let mut out = resolve_overlay(base_value, depth + 1)?;
    let overrides = match map.remove("overrides") {
        None => serde_json::Map::new(),
        Some(serde_json::Value::Object(o)) => o,
        Some(_) => return Err(err("overrides", "must be an object of path -> value")),
    };
    for key in map.keys() {
        if !["name", "description"].contains(&key.as_str()) {
            return Err(err(
                key.clone(),
                "unknown field in an overlay (expected name, description, base, overrides)",
            ));
        }
    }
    for (path, new) in overrides {
        insert_optional(&mut out, &path);
        let slot = lookup_mut(&mut out, &path).ok_or_else(|| {
            err(
                format!("overrides.{path}"),
                "no such parameter in the base set",
            )
        })?;
        *slot = new;
    }
    let obj = out.as_object_mut().expect("base is an object");
    for key in ["name", "description"] {
        let v = map
            .remove(key)
            .ok_or_else(|| err(key, format!("missing field `{key}`")))?;
        obj.insert(key.to_string(), v);
    }
    Ok(out)
}

/// Make room for a field the base set leaves out (an optional one, skipped when none), so
/// that an overlay can set it; a name the set does not have is refused when it is read.
fn insert_optional(v: &mut serde_json::Value, path: &str) {
    let Some((parent, key)) = path.rsplit_once('.') else {
        return;
    };
    if let Some(obj) = lookup_mut(v, parent).and_then(|p| p.as_object_mut()) {
        obj.entry(key).or_insert(serde_json::Value::Null);
    }
}

/// Walk a dotted path; keys may themselves contain `/` and ` -> ` but not `.`.
fn lookup_mut<'a>(v: &'a mut serde_json::Value, path: &str) -> Option<&'a mut serde_json::Value> {
    let mut cur = v;
    for key in path.split('.') {
        cur = cur.as_object_mut()?.get_mut(key)?;
    }
    Some(cur)
}

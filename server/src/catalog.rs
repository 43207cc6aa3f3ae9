//! "An embedded name or a file", one rule for the parameter sets and the experiment
//! protocols every command takes: a name ending in `.json`, or naming an existing file,
//! is read from disk; anything else is looked up among the embedded ones.

use anyhow::{Context, Result};
use clap::Args;
use felis_sim::experiment;
use felis_sim::ParamSet;

/// The file's text if `name` names a file (the error says which could not be read);
/// None for an embedded name.
pub fn file_text(name: &str) -> Result<Option<String>> {
    if name.ends_with(".json") || std::path::Path::new(name).is_file() {
        let text = std::fs::read_to_string(name).with_context(|| format!("reading {name}"))?;
        Ok(Some(text))
    } else {
        Ok(None)
    }
}

/// The help of every `--params`: the embedded sets by name (a test keeps the list whole).
pub const PARAMS_HELP: &str = "Parameter set: a JSON file, or an embedded name: physio-p10 (the default), physio-p9, physio-p3, physio-p1, spec (the paper's values), tuned, oscillator, cat-leg, cat-leg-cal, cat-leg-load, floor-p10, floor-tendons (`felis params --params NAME` prints one)";

/// A parameter set by embedded name or file.
pub fn load_params(name: &str) -> Result<ParamSet> {
    match file_text(name)? {
        Some(text) => ParamSet::from_json(&text).map_err(|e| anyhow::anyhow!("{name}: {e}")),
        None => Ok(ParamSet::named(name)?),
    }
}

/// An experiment's parameter set: inline, embedded or from a file.
pub fn experiment_params(source: &experiment::ParamsSource) -> Result<ParamSet> {
    match source {
        experiment::ParamsSource::Named(name) => load_params(name),
        experiment::ParamsSource::Inline(set) => Ok((**set).clone()),
    }
}

/// The text of `name` by the catalog's rule: a file's, or else the shipped entry's of that
/// name (`kind` names what is looked up in the error; the shipped files live in `folder`).
/// Returns where it came from and the text.
pub fn resolve(
    kind: &str,
    name: &str,
    shipped: &[(&str, &str)],
    folder: &str,
) -> Result<(String, String)> {
    if let Some(text) = file_text(name)? {
        return Ok((name.to_string(), text));
    }
    let (_, text) = shipped.iter().find(|(n, _)| *n == name).ok_or_else(|| {
        let names: Vec<_> = shipped.iter().map(|(n, _)| *n).collect();
        anyhow::anyhow!("no {kind} named `{name}` (embedded: {names:?}; or give a .json file)")
    })?;
    Ok((format!("{folder}/{name}.json"), text.to_string()))
}

/// A protocol by embedded name or file path. Errors name the file and the field.
pub fn load_experiment(name: &str) -> Result<experiment::Experiment> {
    let (origin, text) = resolve("experiment", name, &experiment::EMBEDDED, "sim/experiments")?;
    experiment::Experiment::from_json(&text).map_err(|e| anyhow::anyhow!("{origin}: {e}"))
}

/// Parameter overrides from the command line.
#[derive(Args, Clone, Default)]
pub struct SetArgs {
    /// Override one value of the parameter set, PATH=VALUE (the dotted paths `felis params`
    /// shows, without `.value`; repeatable). The value keeps its source; its `ref` says it
    /// was set here. The set is checked as a file would be.
    #[arg(long = "set", value_name = "PATH=VALUE")]
    pub set: Vec<String>,
}

/// What the `ref` of an overridden value says, wherever it was set (`--set`, a reset's
/// `set`): one text, so that the same overrides give the same set and hash by either way.
pub const SET_ORIGIN: &str = "an override PATH=VALUE (--set or POST /api/reset's set)";

impl SetArgs {
    /// `params` with the overrides.
    pub fn apply(&self, params: ParamSet) -> Result<ParamSet> {
        apply_set(params, &self.set, SET_ORIGIN).map_err(|e| anyhow::anyhow!("--set {e}"))
    }
}

/// An override [`apply_set`] refused: which one (its index, None if the set they make is
/// refused as a whole) and why, the path or the override first.
#[derive(Debug, Clone, PartialEq)]
pub struct SetError {
    pub index: Option<usize>,
    pub message: String,
}

impl std::fmt::Display for SetError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.message)
    }
}

/// An override's path (trimmed, without `.value`) and its value's text; None without `=`.
pub fn split_set(s: &str) -> Option<(&str, &str)> {
    let (path, value) = s.split_once('=')?;
    Some((path.trim().trim_end_matches(".value"), value))
}

/// `params` with the `PATH=VALUE` overrides of `--set` (and of the API's `set`), in order:
/// each value keeps its source and its `ref` says where it was set (`origin`) and what it
/// was; the set is checked as a file would be and is named `NAME+set`. No overrides: the
/// set as it is.
pub fn apply_set(
    params: ParamSet,
    set: &[String],
    origin: &str,
) -> std::result::Result<ParamSet, SetError> {
    if set.is_empty() {
        return Ok(params);
    }
    let leaves: std::collections::BTreeMap<String, felis_sim::params::P> =
        params.leaves().into_iter().collect();
    let refused = |i: usize, message: String| SetError {
        index: Some(i),
        message,
    };
    let mut values = Vec::new();
    let mut paths = Vec::new();
    for (i, s) in set.iter().enumerate() {
        let (path, value) =
            split_set(s).ok_or_else(|| refused(i, format!("{s}: expected PATH=VALUE")))?;
        let old = leaves.get(path).ok_or_else(|| {
            refused(
                i,
                format!("{path}: no such parameter (`felis params` lists them)"),
            )
        })?;
        let value: f64 = value
            .trim()
            .parse()
            .map_err(|_| refused(i, format!("{path}: `{value}` is not a number")))?;
        let mut p = old.clone();
        p.reference = Some(format!("{origin} (was {})", old.value));
        p.value = value;
        values.push((path.to_string(), p));
        paths.push(path);
    }
    // Named for what it is: not the set it was made from.
    let name = format!("{}+set", params.name);
    let mut out = params.with_values(&values).map_err(|e| {
        let path = e.path.trim_end_matches(".value");
        SetError {
            // The last override of that path is the one that took.
            index: paths.iter().rposition(|p| *p == path),
            message: format!("{path}: {}", e.message),
        }
    })?;
    out.name = name;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_protocol_file_names_the_file_and_the_field() {
        let dir = std::env::temp_dir().join(format!("felis-proto-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.json");
        std::fs::write(
            &path,
            r#"{"name": "bad", "version": 1, "description": "d", "duration_s": 10, "psi_schedule": [[0, 0.2], [1, 7]]}"#,
        )
        .unwrap();
        let e = load_experiment(path.to_str().unwrap())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.json") && e.contains("psi_schedule[1]"),
            "{e}"
        );
        let e = load_experiment("nonesuch").unwrap_err().to_string();
        assert!(e.contains("nonesuch") && e.contains("fig9"), "{e}");
        for (name, _) in experiment::EMBEDDED {
            assert_eq!(load_experiment(name).unwrap().name, name);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }

    /// Overrides apply in order (the last of a path takes), each `ref` says where and what
    /// it was, and a refusal names the override at fault by its index.
    #[test]
    fn overrides_apply_in_order_and_a_refusal_names_the_one() {
        let base = ParamSet::named("tuned").unwrap();
        let was = base
            .leaves()
            .into_iter()
            .find(|(p, _)| p == "body.muscles.PB.fmax");
        let was = was.unwrap().1.value;
        let set = |s: &[&str]| s.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        let out = apply_set(
            base.clone(),
            &set(&[
                " body.muscles.PB.fmax.value = 61 ",
                "body.muscles.PB.fmax=62",
            ]),
            "here",
        )
        .unwrap();
        assert_eq!(out.name, "tuned+set");
        let p = &out.body.muscles.pb.fmax;
        assert_eq!(p.value, 62.0);
        assert_eq!(p.reference.as_deref(), Some(&*format!("here (was {was})")));
        assert_eq!(apply_set(base.clone(), &[], "here").unwrap(), base);
        for (s, index, says) in [
            (
                vec!["body.muscles.PB.fmax=1", "x"],
                Some(1),
                "x: expected PATH=VALUE",
            ),
            (
                vec!["body.muscles.PB.fmaxx=1"],
                Some(0),
                "body.muscles.PB.fmaxx: no such",
            ),
            (
                vec!["body.muscles.PB.fmax=big"],
                Some(0),
                "`big` is not a number",
            ),
            (
                vec!["body.muscles.PB.fmax=-5", "sim.dt_ms=0.5"],
                Some(0),
                "body.muscles.PB.fmax",
            ),
        ] {
            let e = apply_set(base.clone(), &set(&s), "here").unwrap_err();
            assert_eq!(e.index, index, "{s:?}: {e}");
            assert!(e.message.contains(says), "{s:?}: {e}");
        }
    }

    /// `--params`' help names every embedded set, and the default first.
    #[test]
    fn the_params_help_names_every_embedded_set() {
        for (name, _) in felis_sim::params::EMBEDDED {
            assert!(
                super::PARAMS_HELP.contains(&format!(" {name}")),
                "--params' help leaves out {name}"
            );
        }
        assert!(super::PARAMS_HELP.contains(&format!(
            "name: {} (the default)",
            felis_sim::params::DEFAULT_SET
        )));
    }
}

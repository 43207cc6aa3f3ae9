//! "An embedded name or a file", one rule for the parameter sets and the experiment
//! protocols every command takes: a name ending in `.json`, or naming an existing file,
//! is read from disk; anything else is looked up among the embedded ones.

use anyhow::{Context, Result};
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

/// A parameter set by embedded name or file.
pub fn load_params(name: &str) -> Result<ParamSet> {
    match file_text(name)? {
        Some(text) => ParamSet::from_json(&text).map_err(|e| anyhow::anyhow!("{name}: {e}")),
        None => ParamSet::named(name).map_err(|e| anyhow::anyhow!("{e}")),
    }
}

/// An experiment's parameter set: inline, embedded or from a file.
pub fn experiment_params(source: &experiment::ParamsSource) -> Result<ParamSet> {
    match source {
        experiment::ParamsSource::Named(name) => load_params(name),
        experiment::ParamsSource::Inline(set) => Ok((**set).clone()),
    }
}

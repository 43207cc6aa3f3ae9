//! "An embedded name or a file", one rule for the parameter sets and the experiment
//! protocols every command takes: a name ending in `.json`, or naming an existing file,
//! is read from disk; anything else is looked up among the embedded ones.

use anyhow::{Context, Result};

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

//! What made an output: on run JSON, trace tables, the study report, search reports and
//! (without the output's own path) recordings.

use felis_sim::ParamSet;
use serde::Serialize;

/// Felis's version and the git revision it was built from (build.rs).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
pub const GIT_REVISION: &str = env!("FELIS_GIT_REVISION");

/// Felis's version and git revision, the parameter set (name, FNV-1a hash of the resolved
/// set, `--set` overrides) and the command line.
#[derive(Debug, Serialize, Clone)]
pub struct Provenance {
    pub felis: &'static str,
    pub git_revision: &'static str,
    pub params: String,
    pub params_hash: String,
    pub set: Vec<String>,
    pub command_line: Vec<String>,
}

impl Provenance {
    pub fn of(params: &ParamSet, set: &[String]) -> Self {
        Provenance {
            felis: VERSION,
            git_revision: GIT_REVISION,
            params: params.name.clone(),
            params_hash: params.hash(),
            set: set.to_vec(),
            command_line: std::env::args().collect(),
        }
    }
}

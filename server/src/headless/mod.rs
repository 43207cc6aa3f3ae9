//! The headless commands: one run (`felis run`, `record`, `export`), sweeps over Psi and
//! any parameter (`sweep`), the robustness scan (`robustness`) and the parameter sets
//! (`params`, `diff`). Each module owns its command-line arguments.
pub mod robustness;
pub mod run;
pub mod sets;
pub mod sweep;

//! The parameter sets: `felis params` (a set resolved, or checked against the
//! physiological bounds) and `felis diff` (where two sets differ).

use crate::catalog::load_params;
use anyhow::Result;
use clap::Args;
use felis_sim::ParamSet;

#[derive(Args)]
pub struct ParamsArgs {
    #[arg(long, default_value = felis_sim::params::DEFAULT_SET, help = crate::catalog::PARAMS_HELP)]
    pub params: String,
    /// Instead, check the set (a name or a file) against the physiological bounds
    /// (sim/params/bounds.json): list every value outside its range; exit status 1 if any.
    #[arg(long, value_name = "NAME|FILE", conflicts_with = "params")]
    pub check: Option<String>,
}

#[derive(Args)]
pub struct DiffArgs {
    /// Set A, the one compared against (a name or a file).
    #[arg(default_value = "spec")]
    pub a: String,
    /// Set B: its values that differ from A's are listed (a name or a file).
    #[arg(default_value = felis_sim::params::DEFAULT_SET)]
    pub b: String,
}

/// `felis params`: the set as JSON, or with `--check` its values outside their ranges
/// (exit status 1 if any).
pub fn params(a: ParamsArgs) -> Result<()> {
    let Some(set) = a.check else {
        println!("{}", load_params(&a.params)?.to_json_with_units());
        return Ok(());
    };
    let bounds = felis_sim::bounds::Bounds::embedded()?;
    let set = load_params(&set)?;
    let v = bounds.check(&set);
    if v.is_empty() {
        println!("{}: every value inside its physiological range", set.name);
        return Ok(());
    }
    println!("{}: {} values outside their range\n", set.name, v.len());
    println!("| parameter | value | range | source | rule |\n|---|---|---|---|---|");
    for v in &v {
        let source = serde_json::to_value(v.source)?;
        println!(
            "| `{}` | {} | [{}, {}] | {} | {} |",
            v.path,
            v.value,
            v.lo,
            v.hi,
            source.as_str().unwrap_or(""),
            v.rule
        );
    }
    std::process::exit(1);
}

/// `felis diff`: the Markdown table of the values in which set B differs from set A.
pub fn diff(a: DiffArgs) -> Result<()> {
    print!("{}", diff_table(&load_params(&a.a)?, &load_params(&a.b)?));
    Ok(())
}

fn diff_table(a: &ParamSet, b: &ParamSet) -> String {
    let old: std::collections::BTreeMap<_, _> = a.leaves().into_iter().collect();
    let mut out = format!(
        "| parameter | {} | {} | source | note |\n|---|---|---|---|---|\n",
        a.name, b.name
    );
    for (path, p) in b.leaves() {
        let was = old.get(&path);
        if was.is_some_and(|q| q.value == p.value) {
            continue;
        }
        let was = was.map_or("none".to_string(), |q| format!("{}", q.value));
        let source = serde_json::to_value(p.source).expect("serialises");
        let note = p.reference.clone().unwrap_or_default();
        out += &format!(
            "| `{path}` | {was} | {} | {} | {note} |\n",
            p.value,
            source.as_str().unwrap_or("")
        );
    }
    out
}

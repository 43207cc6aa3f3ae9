//! The search loop over generations, and where a generation is evaluated: on this
//! machine's cores or as a Slurm job array.

use super::checkpoint::{Best, Checkpoint, Generation};
use super::evaluation::{evaluate, Evaluation};
use super::objective::Part;
use super::space::{outside, Space};
use crate::tuning::cmaes::Cmaes;
use crate::tuning::slurm;
use anyhow::{bail, Context, Result};
use felis_sim::params::parse_json;
use felis_sim::ParamSet;
use rayon::prelude::*;

/// Run generations until the next would exceed `budget` evaluations. `eval` maps a
/// generation's number and its candidates (search coordinates, unclamped) to their
/// evaluations in candidate order ([`on_cores`], or a cluster's job array), so the result
/// does not depend on where or in what order they ran. `after` sees the checkpoint after
/// every generation (to save it, show progress).
pub fn search(
    ck: &mut Checkpoint,
    budget: usize,
    mut eval: impl FnMut(u64, &[Vec<f64>]) -> Result<Vec<Evaluation>>,
    mut after: impl FnMut(&Checkpoint) -> Result<()>,
) -> Result<()> {
    let mut es = Cmaes::from_state(ck.es.clone());
    while ck.evaluations + es.k.lambda <= budget {
        let xs = es.ask();
        let evals = eval(es.state.generation + 1, &xs)?;
        if evals.len() != xs.len() {
            bail!("{} evaluations for {} candidates", evals.len(), xs.len());
        }
        let fs: Vec<f64> = evals.iter().map(|e| e.parts.total).collect();
        es.tell(&xs, &fs);
        ck.evaluations += xs.len();
        // The first of equal values, so ties never depend on timing.
        let i = (0..fs.len()).fold(0, |b, i| if fs[i] < fs[b] { i } else { b });
        if fs[i] < ck.best.f {
            ck.best = Best {
                f: fs[i],
                x: xs[i].clone(),
                evaluation: Some(evals[i].clone()),
                generation: es.state.generation,
            };
        }
        ck.es = es.state.clone();
        ck.history.push(Generation {
            generation: es.state.generation,
            evaluations: ck.evaluations,
            best_of_generation: fs[i],
            best_so_far: ck.best.f,
            sigma: es.state.sigma,
        });
        after(ck)?;
    }
    Ok(())
}

/// A generation evaluated on this machine's cores, gathered in candidate order.
pub fn on_cores(
    eval: impl Fn(&[f64]) -> Result<Evaluation> + Sync,
) -> impl FnMut(u64, &[Vec<f64>]) -> Result<Vec<Evaluation>> {
    move |_, xs| xs.par_iter().map(|x| eval(x)).collect()
}

/// A candidate's parameter set: its values clamped into the box.
fn candidate(space: &Space, u: &[f64]) -> Result<ParamSet> {
    space.params(&space.values(u), None)
}

/// A candidate's objective: its set's evaluation plus the bounds penalty of its point.
fn with_bounds(space: &Space, u: &[f64], mut e: Evaluation) -> Evaluation {
    e.parts[Part::Bounds] = space.objective.weights[Part::Bounds] * outside(u);
    e.parts.sum();
    e
}

pub(super) fn eval_point(space: &Space, u: &[f64]) -> Result<Evaluation> {
    Ok(with_bounds(
        space,
        u,
        evaluate(&candidate(space, u)?, &space.objective)?,
    ))
}

/// A generation as a Slurm job array: each candidate's set is written to the work folder
/// and evaluated by `felis tune [--space S] --evaluate FILE` (the same function as
/// [`eval_point`] runs here; the numbers come back exactly through JSON).
pub(super) fn on_cluster(
    slurm: &slurm::Slurm,
    space: &Space,
    space_arg: Option<&str>,
    generation: u64,
    xs: &[Vec<f64>],
) -> Result<Vec<Evaluation>> {
    let sets: Vec<String> = xs
        .iter()
        .map(|u| Ok(candidate(space, u)?.to_json()))
        .collect::<Result<_>>()?;
    // The work: the space (its objective) and the candidates. A generation's folder left
    // by the same work (an interrupted search, resumed) keeps its finished evaluations.
    let work = format!("space {} {space_arg:?}\n{}", space.hash, sets.join("\n"));
    let dir = slurm.folder(&format!("gen-{generation:04}"), &work)?;
    let mut tasks = Vec::new();
    for (i, set) in sets.iter().enumerate() {
        let file = dir.join(format!("candidate-{i}.json"));
        std::fs::write(&file, set).with_context(|| format!("writing {}", file.display()))?;
        let mut t = vec!["tune".to_string()];
        if let Some(s) = space_arg {
            t.extend(["--space".into(), s.to_string()]);
        }
        t.extend(["--evaluate".into(), file.display().to_string()]);
        tasks.push(t);
    }
    let evals = slurm.run(&dir, &format!("tune-gen-{generation}"), &tasks, |text| {
        Ok(parse_json::<Evaluation>(text)?)
    })?;
    Ok(evals
        .into_iter()
        .zip(xs)
        .map(|(e, u)| with_bounds(space, u, e))
        .collect())
}

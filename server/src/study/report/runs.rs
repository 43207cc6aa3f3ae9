//! The report's runs: jobs of an experiment, run in parallel with a progress bar, each
//! with its trace sampled for the figures.

use anyhow::Result;
use felis_sim::experiment::{self, Experiment, Protocol, Report};
use felis_sim::{Event, Gait, Leg, ParamSet, Phase, Simulation};
use rayon::prelude::*;

/// Rate of the traces the figures are drawn from (Hz of simulated time).
pub const TRACE_HZ: f64 = 200.0;

/// The NPG neurons of one module, in the order of Fig. 4.
pub const NPG_NEURONS: [&str; 7] = ["H", "Q", "T1", "T2", "IP", "PF", "NF"];

/// Time series of one run, sampled at [`TRACE_HZ`].
#[derive(Debug, Default, Clone)]
pub struct Trace {
    pub t: Vec<f64>,
    pub psi: Vec<f64>,
    pub support_x: Vec<f64>,
    /// Left leg's NPG: module E then F, each in [`NPG_NEURONS`] order.
    pub npg: Vec<[f64; 14]>,
    /// Per leg, the seven activations in `MUSCLES` order.
    pub act: Vec<[[f64; 7]; 2]>,
    /// Per leg, hip, knee, ankle and toe: x relative to the hip, y above the ground (m).
    pub legs: Vec<[[[f64; 2]; 4]; 2]>,
    /// Per leg, hip, knee and ankle angle (deg, extension positive).
    pub q: Vec<[[f64; 3]; 2]>,
    /// NPG phase changes: (t, leg, new phase).
    pub phases: Vec<(f64, Leg, Phase)>,
    /// Times of perturbations.
    pub pushes: Vec<f64>,
}

impl Trace {
    /// A recorder for `experiment::run`.
    fn recorder(sim_names: &[String]) -> (Self, impl FnMut(&mut Trace, &Simulation, &[Event])) {
        let npg: Vec<usize> = ["E", "F"]
            .iter()
            .flat_map(|m| NPG_NEURONS.iter().map(move |n| format!("left/npg/{m}/{n}")))
            .map(|name| {
                sim_names
                    .iter()
                    .position(|n| *n == name)
                    .expect("every NPG neuron is named")
            })
            .collect();
        let mut every = crate::output::channels::Every::new(TRACE_HZ);
        let record = move |tr: &mut Trace, sim: &Simulation, events: &[Event]| {
            for e in events {
                match *e {
                    Event::Phase { leg, t, phase } => tr.phases.push((t, leg, phase)),
                    Event::Push { t, .. } => tr.pushes.push(t),
                    _ => {}
                }
            }
            if !every.due(sim.time()) {
                return;
            }
            let o = sim.observe();
            tr.t.push(o.t);
            tr.psi.push(o.psi);
            tr.support_x.push(o.support.x);
            let mut n = [0.0; 14];
            for (k, &i) in npg.iter().enumerate() {
                n[k] = o.neurons[i];
            }
            tr.npg.push(n);
            tr.act.push([0, 1].map(|l| o.legs[l].muscles.map(|m| m.a)));
            tr.legs
                .push([0, 1].map(|l| o.legs[l].points.map(|p| [p[0] - o.hip[0], p[1]])));
            tr.q.push([0, 1].map(|l| o.legs[l].joints.map(f64::to_degrees)));
        };
        (Self::default(), record)
    }

    /// Sample indices within [t0, t1].
    pub(super) fn window(&self, t0: f64, t1: f64) -> std::ops::Range<usize> {
        self.t.partition_point(|&t| t < t0)..self.t.partition_point(|&t| t <= t1)
    }

    /// Mean forward speed over the `span` seconds before each sample (m/s).
    pub fn mean_speed(&self, span: f64) -> Vec<(f64, f64)> {
        let n = (span * TRACE_HZ).round() as usize;
        (n..self.t.len())
            .map(|i| {
                let (a, b) = (i - n, i);
                (
                    self.t[b],
                    (self.support_x[b] - self.support_x[a]) / (self.t[b] - self.t[a]),
                )
            })
            .collect()
    }
}

/// One finished run of an experiment.
#[derive(Debug, Clone)]
pub struct Run {
    pub protocol: Protocol,
    pub report: Report,
    pub trace: Trace,
    /// The run's gait log (steps, support track).
    pub gait: Gait,
}

/// Run protocols in parallel on all cores, with a progress bar in simulated seconds.
pub fn run_all(jobs: &[(ParamSet, Option<f64>, Protocol)], quiet: bool) -> Result<Vec<Run>> {
    let total: f64 = jobs.iter().map(|j| j.2.duration_s).sum();
    let bar = crate::output::simulated_seconds_bar(total, quiet);
    let runs = jobs
        .par_iter()
        .map(|(params, dt, protocol)| {
            let names = felis_sim::sim::neuron_names(params)?;
            let (mut trace, mut record) = Trace::recorder(&names);
            let mut seconds = crate::output::Seconds::of(&bar);
            let (sim, report) = experiment::run(params.clone(), *dt, protocol, |sim, ev| {
                record(&mut trace, sim, ev);
                seconds.tick(sim.time());
            })?;
            Ok(Run {
                protocol: protocol.clone(),
                report,
                trace,
                gait: sim.gait().clone(),
            })
        })
        .collect::<Result<Vec<_>>>();
    bar.finish_and_clear();
    runs
}

/// The jobs of an experiment: its runs with their parameter set.
pub fn jobs(e: &Experiment) -> Result<Vec<(ParamSet, Option<f64>, Protocol)>> {
    let params = crate::catalog::experiment_params(&e.params)?;
    Ok(e.runs()
        .into_iter()
        .map(|p| (params.clone(), e.dt_s, p))
        .collect())
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// Two short real runs, as a small sweep, plus one with a schedule and a push.
    pub(in crate::study::report) fn small() -> (Vec<Run>, Run) {
        let params = ParamSet::named("tuned").unwrap();
        let short = |psi: f64| Protocol {
            warmup_s: 2.0,
            ..Protocol::constant(psi, 6.0)
        };
        let mut sched = Protocol {
            psi_schedule: vec![(0.0, 0.1), (3.0, 0.3)],
            ..short(0.1)
        };
        sched.perturbations.push(experiment::TimedPush {
            t_s: 4.0,
            body: "pelvis".into(),
            push: felis_sim::Push::Impulse {
                impulse: [0.3, 0.0],
            },
        });
        let jobs: Vec<_> = [short(0.1), short(0.3), sched]
            .into_iter()
            .map(|p| (params.clone(), None, p))
            .collect();
        let mut runs = run_all(&jobs, true).unwrap();
        let sched = runs.pop().unwrap();
        (runs, sched)
    }
}

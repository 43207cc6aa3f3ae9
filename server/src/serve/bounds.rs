//! What the live loop can run in real time: the one table of bounds on values that arrive
//! over the network beyond the simulation's own input limits (`felis_sim::sim::limits`),
//! served as they are by `GET /api/limits`.
//!
//! - A reset's parameter set: its `sim` section within [`PARAM_BOUNDS`] (a solver that
//!   iterates 1e8 times a step, or a nanosecond step, never finishes a batch), then a
//!   probe: a copy steps for up to [`PROBE_BUDGET`] of wall time and must run at least
//!   [`PROBE_MIN_FACTOR`] times real time.
//! - A Psi ramp lasts at most [`RAMP_S_MAX`] (the longest experiment); a force at least
//!   [`FORCE_DURATION_S_MIN`] (shorter would still act for a whole step).
//! - Pushes in flight: at most [`MAX_QUEUED_IMPULSES`] impulses wait for the next step
//!   (a paused loop queues them) and [`MAX_ACTIVE_FORCES`] forces act at once; beyond,
//!   429.

use felis_sim::params::SimParams;
use felis_sim::{ParamSet, Simulation};
use std::time::{Duration, Instant};

/// A bound on one value of a parameter set's `sim` section.
pub struct ParamBound {
    /// The value's path in the set (without `.value`).
    pub path: &'static str,
    pub min: f64,
    pub max: f64,
    /// A whole number.
    pub integer: bool,
    /// Why these bounds.
    pub why: &'static str,
    get: fn(&SimParams) -> f64,
}

/// The `sim` section's bounds. The shipped sets use a 0.25 ms step, 1 solver iteration,
/// fall limits 8 cm / 40 deg / 1.5 s; the convergence study's reference is 0.125 ms with 8
/// iterations.
pub const PARAM_BOUNDS: &[ParamBound] = &[
    ParamBound {
        path: "sim.solver_iterations",
        min: 1.0,
        max: 16.0,
        integer: true,
        why: "the shipped sets use 1, the convergence reference 8",
        get: |s| s.solver_iterations.value,
    },
    ParamBound {
        path: "sim.dt_ms",
        min: 0.05,
        max: felis_sim::sim::MAX_DT_S * 1e3,
        integer: false,
        why: "the shipped sets use 0.25 ms, the convergence reference 0.125 ms; above, the simulation's own limit",
        get: |s| s.dt_ms.value,
    },
    ParamBound {
        path: "sim.fall.hip_height_min",
        min: 0.0,
        max: 0.3,
        integer: false,
        why: "m: from the ground to about the leg's length (0.25 m)",
        get: |s| s.fall.hip_height_min.value,
    },
    ParamBound {
        path: "sim.fall.pitch_max_deg",
        min: 1.0,
        max: 90.0,
        integer: false,
        why: "deg: past 90 the trunk is upside down",
        get: |s| s.fall.pitch_max_deg.value,
    },
    ParamBound {
        path: "sim.fall.stall_s",
        min: 0.1,
        max: 60.0,
        integer: false,
        why: "s: a step cycle lasts 0.3-1.5 s",
        get: |s| s.fall.stall_s.value,
    },
];

/// The longest Psi ramp (s): the longest experiment (a session longer cannot be replayed).
pub const RAMP_S_MAX: f64 = felis_sim::experiment::MAX_DURATION_S;
/// The shortest force (s): 4 steps of the shipped 0.25 ms step.
pub const FORCE_DURATION_S_MIN: f64 = 1e-3;
/// Impulses waiting for the next step at most (each up to 2 N s).
pub const MAX_QUEUED_IMPULSES: usize = 4;
/// Forces acting at once at most (each up to 50 N).
pub const MAX_ACTIVE_FORCES: usize = 4;

/// How long (wall time) a reset's probe steps a copy of the new simulation at most.
pub const PROBE_BUDGET: Duration = Duration::from_millis(100);
/// The probe stops early once this much simulated time has run.
pub const PROBE_SIM_S: f64 = 0.1;
/// A reset takes at most this many `set` overrides ...
pub const MAX_SET_OVERRIDES: usize = 64;
/// ... of at most this many characters each (the longest path is under 80).
pub const MAX_SET_CHARS: usize = 256;

/// A reset is refused if its simulation steps slower than this many times real time.
pub const PROBE_MIN_FACTOR: f64 = 1.0;

/// The first value of `p`'s `sim` section outside [`PARAM_BOUNDS`]: its path (with
/// `.value`, as the set's own errors name it) and why.
pub fn check_params(p: &ParamSet) -> Result<(), (String, String)> {
    for b in PARAM_BOUNDS {
        let v = (b.get)(&p.sim);
        let whole = !b.integer || v.fract() == 0.0;
        if !(v >= b.min && v <= b.max && whole) {
            let kind = if b.integer {
                "a whole number"
            } else {
                "a number"
            };
            return Err((
                format!("{}.value", b.path),
                format!(
                    "must be {kind} in [{}, {}] for the live loop ({}), got {v}",
                    b.min, b.max, b.why
                ),
            ));
        }
    }
    Ok(())
}

/// Simulated seconds per second of this thread's CPU time of a copy of `sim` stepped for
/// up to [`PROBE_BUDGET`] of wall time (or [`PROBE_SIM_S`] simulated); infinite if it could
/// not step (it has fallen: the loop will not step it either). CPU time, not wall time:
/// what the set costs a core, not what another program's load leaves of it at the moment
/// (a busy machine made wall time refuse the default set at 0.86 x real time).
pub fn probe(sim: &Simulation) -> f64 {
    let mut s = sim.clone();
    let start = Instant::now();
    let cpu0 = thread_cpu_s();
    let mut steps = 0u64;
    while !s.fallen() && s.time() < PROBE_SIM_S && start.elapsed() < PROBE_BUDGET {
        s.step();
        steps += 1;
    }
    if steps == 0 {
        return f64::INFINITY;
    }
    steps as f64 * s.dt() / (thread_cpu_s() - cpu0).max(1e-9)
}

/// The calling thread's CPU time (s).
fn thread_cpu_s() -> f64 {
    let mut t = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid pointer to a timespec this function owns.
    let ok = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut t) } == 0;
    assert!(ok, "CLOCK_THREAD_CPUTIME_ID is available on Linux");
    t.tv_sec as f64 + t.tv_nsec as f64 * 1e-9
}

/// `GET /api/limits`' view of [`PARAM_BOUNDS`]: path -> [min, max].
pub fn param_bounds_json() -> serde_json::Value {
    PARAM_BOUNDS
        .iter()
        .map(|b| (b.path.to_string(), serde_json::json!([b.min, b.max])))
        .collect::<serde_json::Map<_, _>>()
        .into()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every shipped set is within the bounds, and runs in real time by the probe.
    #[test]
    fn the_shipped_sets_are_within_the_live_bounds() {
        for (name, _) in felis_sim::params::EMBEDDED {
            let p = ParamSet::named(name).unwrap();
            assert_eq!(check_params(&p), Ok(()), "{name}");
        }
        let sim =
            Simulation::new(ParamSet::named(felis_sim::params::DEFAULT_SET).unwrap()).unwrap();
        let factor = probe(&sim);
        assert!(factor > PROBE_MIN_FACTOR, "{factor}");
    }

    #[test]
    fn values_outside_are_named() {
        let mut p = ParamSet::named("tuned").unwrap();
        p.sim.solver_iterations.value = 1e8;
        let (field, msg) = check_params(&p).unwrap_err();
        assert_eq!(field, "sim.solver_iterations.value");
        assert!(msg.contains("[1, 16]"), "{msg}");
        p.sim.solver_iterations.value = 2.5;
        assert!(check_params(&p).is_err());
        p.sim.solver_iterations.value = 2.0;
        p.sim.dt_ms.value = 1e-6;
        assert_eq!(check_params(&p).unwrap_err().0, "sim.dt_ms.value");
        p.sim.dt_ms.value = 0.25;
        p.sim.fall.pitch_max_deg.value = f64::NAN;
        assert_eq!(
            check_params(&p).unwrap_err().0,
            "sim.fall.pitch_max_deg.value"
        );
    }
}

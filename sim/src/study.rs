//! What the results are judged against: the study's reported speed range, the cat data
//! (Halbertsma 1983), and the one definition of alternation and of a walking run.

use crate::experiment::Report;

/// The study's reported speed range over its Psi range (spec section 6).
pub const STUDY_PSI: (f64, f64) = (0.05, 0.45);
pub const STUDY_SPEED: (f64, f64) = (0.15, 0.80);

/// Halbertsma (1983): linear fits of swing and stance on the cycle duration T (s).
pub mod cat {
    /// Range of cycle durations the fits cover (s).
    pub const T_RANGE: (f64, f64) = (0.57, 1.91);
    pub fn swing(t: f64) -> f64 {
        0.168 + 0.0938 * t
    }
    pub fn stance(t: f64) -> f64 {
        -0.168 + 0.9062 * t
    }
    pub fn duty(t: f64) -> f64 {
        stance(t) / t
    }
}

/// Alternation: the left-right phase lag within this of one half (issue 12: 0.5 +/- 0.1).
pub const LAG_TOLERANCE: f64 = 0.1;

/// Whether a phase lag is alternation (none measured is not).
pub fn alternating(lag: Option<f64>) -> bool {
    lag.is_some_and(|l| (l - 0.5).abs() <= LAG_TOLERANCE)
}

/// Whether a run walked: no fall, both legs stepping, in alternation (in-phase hopping is
/// not walking).
pub fn walking(r: &Report) -> bool {
    !r.fallen
        && r.figures.legs.left.steps > 0
        && r.figures.legs.right.steps > 0
        && alternating(r.figures.phase_lag)
}

//! The neuron models of Maufroy et al. (2008), Eqs. 4-10. Rate neurons, output in [0, 1]
//! unless noted. Each model is one small, pure update; the network owns the wiring.
//!
//! Integration is exponential Euler: `xi += (input - xi) * (1 - exp(-dt/tau))`, exact for a
//! constant input over the step, so a time constant of 1 ms stays stable at any `dt`.

/// A leaky first-order state with separate excitatory and inhibitory integration.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    /// Excitatory state xi+.
    pub xi_p: f64,
    /// Inhibitory state xi- (saturated at 1).
    pub xi_m: f64,
}

/// The per-step decay factor of a first-order filter, precomputed once per network.
pub fn filter_gain(tau_s: f64, dt_s: f64) -> f64 {
    1.0 - (-dt_s / tau_s).exp()
}

/// Parameters of an interneuron (Eq. 4) or a linear interneuron (Eq. 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interneuron {
    pub gamma: f64,
    pub theta: f64,
    /// `filter_gain(tau, dt)`.
    pub k: f64,
    /// Linear output (Eq. 5) instead of the exponential one (Eq. 4).
    pub linear: bool,
}

impl Interneuron {
    /// One step with summed excitatory input `exc` and summed inhibitory magnitude `inh`.
    /// xi- saturates at 1; a fully inhibited neuron has its excitatory state reset to 0.
    pub fn step(&self, s: &mut State, exc: f64, inh: f64) -> f64 {
        s.xi_p += (exc - s.xi_p) * self.k;
        s.xi_m += (inh - s.xi_m) * self.k;
        if s.xi_m >= 1.0 {
            s.xi_m = 1.0;
            s.xi_p = 0.0;
        }
        self.output(s)
    }

    pub fn output(&self, s: &State) -> f64 {
        let u = if self.linear {
            ((s.xi_p - self.theta) * self.gamma).min(1.0) - s.xi_m
        } else if s.xi_p > self.theta {
            1.0 - ((self.theta - s.xi_p) * self.gamma).exp() - s.xi_m
        } else {
            // Below threshold Eq. 4 is negative: the neuron is silent.
            0.0
        };
        u.max(0.0)
    }
}

/// A sensory neuron (Eqs. 6-7) on a signal `s` with derivative `ds`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensory {
    pub kp: f64,
    pub kv: f64,
    pub s_off: f64,
    pub k: f64,
}

impl Sensory {
    /// Choice (not the paper's): inhibition saturates but does not reset xi+, because xi+
    /// is a filter of the sensor, not a memory of the network.
    pub fn step(&self, st: &mut State, s: f64, ds: f64, inh: f64) -> f64 {
        let drive = self.kp * (s - self.s_off) + self.kv * ds;
        st.xi_p += (drive - st.xi_p) * self.k;
        st.xi_m = (st.xi_m + (inh - st.xi_m) * self.k).min(1.0);
        (st.xi_p.min(1.0) - st.xi_m).max(0.0)
    }
}

/// Motor neuron (Eqs. 8-9): rectified weighted sum, optionally clipped.
pub fn motor(sum: f64, clip: Option<f64>) -> f64 {
    let a = sum.max(0.0);
    clip.map_or(a, |c| a.min(c))
}

/// Variable-gain neuron (Eq. 10): product of its two channels' sums.
pub fn variable_gain(ch1: f64, ch2: f64) -> f64 {
    ch1 * ch2
}

/// Instantaneous linear neuron (the MOSS's IM, GAP: linear, Theta 0, Gamma 1 by default):
/// Eq. 5 with states equal to their inputs, the inhibitory one saturated at 1.
pub fn instant_linear(exc: f64, inh: f64, gamma: f64, theta: f64) -> f64 {
    (((exc - theta) * gamma).min(1.0) - inh.min(1.0)).max(0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.0005;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b} (tol {tol})");
    }

    #[test]
    fn filter_gain_matches_exponential() {
        close(filter_gain(0.010, DT), 1.0 - (-0.05f64).exp(), 1e-15);
    }

    #[test]
    fn interneuron_steady_state_output() {
        // H of the NPG: Theta 0.1, Gamma 1; constant input 1 -> xi+ -> 1,
        // u = 1 - exp(0.1 - 1) = 0.59343.
        let n = Interneuron {
            gamma: 1.0,
            theta: 0.1,
            k: filter_gain(0.010, DT),
            linear: false,
        };
        let mut s = State::default();
        let mut u = 0.0;
        for _ in 0..2000 {
            u = n.step(&mut s, 1.0, 0.0);
        }
        close(u, 1.0 - (-0.9f64).exp(), 1e-9);
    }

    #[test]
    fn interneuron_first_step_is_exponential_euler() {
        let n = Interneuron {
            gamma: 2.0,
            theta: 0.0,
            k: 0.25,
            linear: false,
        };
        let mut s = State::default();
        // xi+ = 0.25 * 2 = 0.5, u = 1 - exp(-0.5 * 2) = 0.63212
        let u = n.step(&mut s, 2.0, 0.0);
        close(s.xi_p, 0.5, 1e-15);
        close(u, 1.0 - (-1.0f64).exp(), 1e-12);
    }

    #[test]
    fn interneuron_below_threshold_is_silent() {
        let n = Interneuron {
            gamma: 1.0,
            theta: 0.5,
            k: 1.0,
            linear: false,
        };
        let mut s = State::default();
        assert_eq!(n.step(&mut s, 0.4, 0.0), 0.0);
    }

    #[test]
    fn inhibition_subtracts_then_saturates_and_resets() {
        let n = Interneuron {
            gamma: 1.0,
            theta: 0.0,
            k: 1.0,
            linear: false,
        };
        let mut s = State::default();
        // exc 2, inh 0.3: u = 1 - exp(-2) - 0.3
        close(n.step(&mut s, 2.0, 0.3), 1.0 - (-2.0f64).exp() - 0.3, 1e-12);
        // inh 5 saturates xi- at 1 and resets xi+ to 0
        assert_eq!(n.step(&mut s, 2.0, 5.0), 0.0);
        assert_eq!(s.xi_m, 1.0);
        assert_eq!(s.xi_p, 0.0);
    }

    #[test]
    fn reset_holds_while_saturated_and_releases_after() {
        let n = Interneuron {
            gamma: 1.0,
            theta: 0.1,
            k: 0.5,
            linear: false,
        };
        let mut s = State::default();
        for _ in 0..10 {
            n.step(&mut s, 1.0, 3.0);
        }
        assert_eq!((s.xi_p, s.xi_m), (0.0, 1.0));
        // inhibition gone: xi- decays 1 -> 0.5, xi+ integrates 0 -> 0.5
        let u = n.step(&mut s, 1.0, 0.0);
        close(s.xi_m, 0.5, 1e-15);
        close(s.xi_p, 0.5, 1e-15);
        close(u, (1.0 - (-0.4f64).exp() - 0.5).max(0.0), 1e-15);
    }

    #[test]
    fn linear_interneuron_eq5() {
        // IN2 of the PFCM: Theta 0.1, Gamma 1; Psi 0.3 -> u = 0.2
        let n = Interneuron {
            gamma: 1.0,
            theta: 0.1,
            k: 1.0,
            linear: true,
        };
        let mut s = State::default();
        close(n.step(&mut s, 0.3, 0.0), 0.2, 1e-15);
        assert_eq!(n.step(&mut s, 0.05, 0.0), 0.0);
        close(n.step(&mut s, 5.0, 0.0), 1.0, 1e-15);
        close(n.step(&mut s, 5.0, 0.25), 0.75, 1e-15);
    }

    #[test]
    fn sensory_neuron_eq6_7() {
        // PF of E: Kp 5 on x_IP, offset 0.8. x = 0.9 -> drive 0.5.
        let n = Sensory {
            kp: 5.0,
            kv: 0.0,
            s_off: 0.8,
            k: 1.0,
        };
        let mut s = State::default();
        close(n.step(&mut s, 0.9, 0.0, 0.0), 0.5, 1e-12);
        // saturates at 1
        close(n.step(&mut s, 1.2, 0.0, 0.0), 1.0, 1e-12);
        // inhibited: output 1 - 0.4; xi+ is not reset
        close(n.step(&mut s, 1.2, 0.0, 0.4), 0.6, 1e-12);
        n.step(&mut s, 1.2, 0.0, 3.0);
        assert_eq!(s.xi_m, 1.0);
        close(s.xi_p, 2.0, 1e-12);
        // velocity term: pathway 1, Kv 0.2 on v_PB = 2 -> 0.4
        let v = Sensory {
            kp: 0.0,
            kv: 0.2,
            s_off: 0.0,
            k: 1.0,
        };
        close(v.step(&mut State::default(), 0.85, 2.0, 0.0), 0.4, 1e-12);
        // negative drive is silent
        assert_eq!(n.step(&mut State::default(), 0.5, 0.0, 0.0), 0.0);
    }

    #[test]
    fn sensory_filter_time_constant() {
        let n = Sensory {
            kp: 1.0,
            kv: 0.0,
            s_off: 0.0,
            k: filter_gain(0.005, DT),
        };
        let mut s = State::default();
        for _ in 0..10 {
            n.step(&mut s, 0.5, 0.0, 0.0);
        }
        // after one tau (5 ms = 10 steps): 0.5 (1 - e^-1)
        close(s.xi_p, 0.5 * (1.0 - (-1.0f64).exp()), 1e-12);
    }

    #[test]
    fn motor_and_variable_gain() {
        assert_eq!(motor(-0.3, None), 0.0);
        assert_eq!(motor(1.6, None), 1.6);
        assert_eq!(motor(1.6, Some(1.0)), 1.0);
        close(variable_gain(0.5, 0.3 + 0.3 * 0.2), 0.18, 1e-15);
    }

    #[test]
    fn instant_linear_im() {
        close(instant_linear(0.25, 0.0, 1.0, 0.0), 0.25, 1e-15);
        assert_eq!(instant_linear(0.25, 2.95, 1.0, 0.0), 0.0);
        close(instant_linear(2.0, 0.1, 1.0, 0.0), 0.9, 1e-15);
    }
}
